"""Tests for autopilot.autotune: the in-flight SMESC session (excitation, windows, param store).

A fake controller stands in for the cascade: its tracking error is constant over a window and
chosen so that the window's normalized ISE equals a static cost map of the gains currently in
the store, J = (e/A)² = J_map(gains). So every measured window has a known cost and the
session's bookkeeping can be checked exactly. Time runs at 100 Hz with SMESC_WIN_T = 0.5 s,
i.e. 50 steps per window.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from autopilot.autotune import (
    AXIS_BITS,
    GAIN_PARAMS,
    SATURATION_FRACTION_MAX,
    TELEMETRY_PREFIX,
    SmescAutotune,
)
from autopilot.control import FlightSetpoint, wrap_pi
from autopilot.mixer import MixerStatus
from autopilot.param_store import ParamSchema, ParamStore, round_float32

START_US = 3_000_000
DT_US = 10_000
DT_S = DT_US * 1e-6
WIN_T_S = 0.5
WINDOW_US = 500_000
STEPS_PER_WINDOW = WINDOW_US // DT_US      # 50
NAMED_VALUE_FLOAT_NAME_MAX = 10            # MAVLink NAMED_VALUE_FLOAT.name is char[10]
AXES = tuple(GAIN_PARAMS)


def make_store(**values) -> ParamStore:
    settings = {"SMESC_WIN_T": WIN_T_S, "SMESC_N_UPD": 50, "SMESC_AXES": 15}
    settings.update(values)
    store = ParamStore(ParamSchema.load())
    for name, value in settings.items():
        store.set(name, value)
    return store


def amplitudes(store) -> dict[str, float]:
    att = math.radians(store.get("SMESC_EXC_ATT"))
    return {"roll": att, "pitch": att, "yaw": att, "altitude": store.get("SMESC_EXC_ALT")}


_DEFAULTS = ParamSchema.load().defaults()
_SCALE = {"roll": 0.20, "pitch": 0.25, "yaw": 0.30, "altitude": 0.10}


def cost_map(axis: str, gains) -> float:
    # J = c·(1 + Σ (ln k_i − ln k*_i)²) with k* = 2× the default gains: the defaults cost
    # c·(1 + 3 ln²2) = 2.44 c.
    return _SCALE[axis] * (1.0 + sum((math.log(k) - math.log(2.0 * float(_DEFAULTS[n]))) ** 2
                                     for k, n in zip(gains, GAIN_PARAMS[axis])))


@dataclass
class _Status:
    error: float


class _Mixer:
    def __init__(self):
        self.status = MixerStatus()


class FakeController:
    """What SmescAutotune reads: ``.mixer.status`` flags and ``axis_status(axis).error``."""

    def __init__(self, store: ParamStore, scale: float = 1.0):
        self.store = store
        self.mixer = _Mixer()
        self.amplitude = amplitudes(store)
        self.scale = {axis: scale for axis in AXES}     # multiplies the error (J by scale²)

    def gains(self, axis):
        return tuple(float(self.store.get(n)) for n in GAIN_PARAMS[axis])

    def cost(self, axis):
        return cost_map(axis, self.gains(axis)) * self.scale[axis] ** 2

    def axis_status(self, axis):
        return _Status(self.amplitude[axis] * self.scale[axis] * math.sqrt(cost_map(axis, self.gains(axis))))


def window_start(k: int) -> int:
    return START_US + k * WINDOW_US


def fly(session, ctrl, windows: range, active=lambda t: True, saturate=None):
    """Step ``observe`` over the given windows, then one step into the next window (which
    closes the last one). ``saturate(k, i)`` returns the MixerStatus of step i of window k."""
    for k in windows:
        for i in range(STEPS_PER_WINDOW):
            t = window_start(k) + i * DT_US
            if saturate is not None:
                ctrl.mixer.status = saturate(k, i)
            session.observe(t, DT_S, ctrl, active(t))
    ctrl.mixer.status = MixerStatus()
    session.observe(window_start(windows.stop), DT_S, ctrl, active(window_start(windows.stop)))


def store_gains(store, axis):
    return tuple(float(store.get(n)) for n in GAIN_PARAMS[axis])


def stored(value: float) -> float:
    return round_float32(value)


# ---------------------------------------------------------------------------------------------


def test_excitation_alternates_and_is_off_outside_the_session():
    store = make_store(SMESC_N_UPD=1)
    session = SmescAutotune(store, START_US)
    a = amplitudes(store)
    base = FlightSetpoint("attitude", 0.01, -0.02, 3.1, 1.5, 4.0, -5.0, None)
    # before the start: untouched
    assert session.excite(START_US - 1, base) == base
    for k in range(4):
        # −A/2 in even windows (the first one), +A/2 in odd ones, held for the whole window
        sign = 0.5 if k % 2 else -0.5
        for t in (window_start(k), window_start(k) + WINDOW_US // 2, window_start(k + 1) - 1):
            sp = session.excite(t, base)
            assert sp.roll_rad == pytest.approx(base.roll_rad + sign * a["roll"], abs=1e-12)
            assert sp.pitch_rad == pytest.approx(base.pitch_rad + sign * a["pitch"], abs=1e-12)
            assert sp.yaw_rad == pytest.approx(wrap_pi(base.yaw_rad + sign * a["yaw"]), abs=1e-12)
            assert sp.altitude_m == pytest.approx(base.altitude_m + sign * a["altitude"], abs=1e-12)
            assert (sp.mode, sp.north_m, sp.east_m, sp.thrust_n) == ("attitude", 4.0, -5.0, None)
    # A = SMESC_EXC_ATT = 5° → ±2.5°; yaw 3.1 + 2.5° wraps past π
    assert session.excite(window_start(1), base).yaw_rad < 0
    assert a["roll"] == pytest.approx(math.radians(5.0)) and a["altitude"] == pytest.approx(0.5)
    # after the session: untouched
    ctrl = FakeController(store)
    fly(session, ctrl, range(2))
    assert session.finished
    assert session.excite(window_start(2), base) == base
    assert session.excite(window_start(3), base) == base


def test_bounds_from_span_and_param_limits():
    store = make_store(SMESC_SPAN=5.0)
    session = SmescAutotune(store, START_US)
    for axis, names in GAIN_PARAMS.items():
        smesc = session.axes[axis]
        for i, name in enumerate(names):
            defn = store.schema[name]
            v = float(store.get(name))
            assert smesc.initial_gains[i] == v
            assert smesc.lower[i] == max(v / 5.0, float(defn.min), float(defn.increment) * 0.1)
            assert smesc.upper[i] == min(v * 5.0, float(defn.max))
            assert float(defn.min) <= smesc.lower[i] <= v <= smesc.upper[i] <= float(defn.max)
    # e.g. ATT_ROLL_KP = 0.25: [0.05, 1.25]; ALT_KI = 1.5 with max 5: [0.3, 5.0]
    assert session.axes["roll"].lower[0] == pytest.approx(0.05)
    assert session.axes["roll"].upper[0] == pytest.approx(1.25)
    assert session.axes["altitude"].upper[1] == pytest.approx(5.0)


def test_settle_window_then_measured_window_updates_the_store():
    store = make_store()
    session = SmescAutotune(store, START_US)
    ctrl = FakeController(store)
    initial = {axis: store_gains(store, axis) for axis in AXES}
    expected_cost = {axis: ctrl.cost(axis) for axis in AXES}

    # before the start nothing is accounted
    session.observe(START_US - DT_US, DT_S, ctrl, True)
    # window 0 is the settle window: closing it updates nothing
    fly(session, ctrl, range(1))
    assert session.updates == 0
    for axis in AXES:
        assert session.axes[axis].updates == 0
        assert session.records[axis].cost_history == []
        assert store_gains(store, axis) == initial[axis]
    assert session.telemetry == []

    # window 1 is measured: closing it updates every axis once and writes the new gains
    fly(session, ctrl, range(1, 2))
    assert session.updates == 1
    for axis in AXES:
        smesc = session.axes[axis]
        record = session.records[axis]
        assert smesc.updates == 1
        # J = mean (e/A)² over the window = the map's cost at the gains flown
        assert record.cost_history == [pytest.approx(expected_cost[axis], rel=1e-9)]
        assert record.time_history_s == [pytest.approx(window_start(2) * 1e-6)]
        new = store_gains(store, axis)
        # first classic update: S = 0, so θ moves by K·(0, 1, 1): Kp stays, Ki and Kd grow by e^0.1
        assert new == tuple(stored(g) for g in smesc.gains)
        assert new[0] == initial[axis][0]
        for g_new, g_old in zip(new[1:], initial[axis][1:]):
            assert g_new == pytest.approx(g_old * math.exp(0.1), rel=1e-6)
        for g, lo, hi, name in zip(new, smesc.lower, smesc.upper, GAIN_PARAMS[axis]):
            defn = store.schema[name]
            assert stored(lo) <= g <= stored(hi)
            assert float(defn.min) <= g <= float(defn.max)

    # window 2 settles again (no update), window 3 is measured
    fly(session, ctrl, range(2, 3))
    assert session.updates == 1
    fly(session, ctrl, range(3, 4))
    assert session.updates == 2
    assert all(len(session.records[axis].cost_history) == 2 for axis in AXES)


def test_telemetry_names_and_values():
    store = make_store()
    session = SmescAutotune(store, START_US)
    ctrl = FakeController(store)
    fly(session, ctrl, range(2))
    names = [tv.name for tv in session.telemetry]
    assert len(names) == 3 * len(AXES)
    assert all(len(n) <= NAMED_VALUE_FLOAT_NAME_MAX for n in names)
    assert set(names) == {f"{TELEMETRY_PREFIX[a]}_{q}" for a in AXES for q in "JGS"}
    by_name = {tv.name: tv for tv in session.telemetry}
    for axis in AXES:
        p = TELEMETRY_PREFIX[axis]
        step = session.axes[axis].last
        assert by_name[f"{p}_J"].value == step.cost
        assert by_name[f"{p}_G"].value == pytest.approx(math.exp(step.g))
        assert by_name[f"{p}_S"].value == step.s
        assert by_name[f"{p}_J"].t_us == window_start(2)


@pytest.mark.parametrize("saturated_steps, discarded", [
    (2, False),     # 2/50 = 4 % ≤ 5 %: kept
    (3, True),      # 3/50 = 6 % > 5 %: discarded
    (50, True),
])
@pytest.mark.parametrize("flag, axes_hit", [
    ("roll_pitch_limited", {"roll", "pitch"}),
    ("yaw_limited", {"yaw"}),
    ("thrust_limited_high", {"altitude"}),
    ("thrust_limited_low", {"altitude"}),
])
def test_saturated_window_is_discarded(saturated_steps, discarded, flag, axes_hit):
    assert SATURATION_FRACTION_MAX == 0.05
    store = make_store()
    session = SmescAutotune(store, START_US)
    ctrl = FakeController(store)
    initial = {axis: store_gains(store, axis) for axis in AXES}

    def saturate(k, i):
        # the measured window 1, its first `saturated_steps` steps
        return MixerStatus()._replace(**{flag: k == 1 and i < saturated_steps})

    fly(session, ctrl, range(2), saturate=saturate)
    summary = session.summary()
    for axis in AXES:
        hit = discarded and axis in axes_hit
        smesc = session.axes[axis]
        assert smesc.updates == (0 if hit else 1)
        assert len(summary[axis]["cost_history"]) == (0 if hit else 1)
        assert summary[axis]["discarded_windows"] == (1 if hit else 0)
        assert (store_gains(store, axis) == initial[axis]) == hit
        has_telemetry = any(tv.name.startswith(TELEMETRY_PREFIX[axis] + "_") for tv in session.telemetry)
        assert has_telemetry == (not hit)
    # saturation during the settle window does not matter
    store2 = make_store()
    session2 = SmescAutotune(store2, START_US)
    fly(session2, FakeController(store2), range(2),
        saturate=lambda k, i: MixerStatus()._replace(**{flag: k == 0}))
    assert all(session2.axes[a].updates == 1 for a in AXES)


@pytest.mark.parametrize("paused_window, updates_after", [
    # session.updates after windows 0..5 have closed; without a pause: [0, 1, 1, 2, 2, 3]
    (0, [0, 0, 1, 1, 2, 2]),    # pause in the settle window: window 1 settles again, 2 measured
    (1, [0, 0, 0, 1, 1, 2]),    # pause in the measured window: no update; 2 settles, 3 measured
    (None, [0, 1, 1, 2, 2, 3]),
])
def test_paused_window_restarts_settle_measure(paused_window, updates_after):
    store = make_store()
    session = SmescAutotune(store, START_US)
    ctrl = FakeController(store)
    initial = {axis: store_gains(store, axis) for axis in AXES}
    # inactive (disarmed / landed / failsafe) for 5 steps in the middle of the window
    pause_from = window_start(paused_window if paused_window is not None else 99) + 20 * DT_US
    pause_to = pause_from + 5 * DT_US

    def active(t):
        return not (pause_from <= t < pause_to)

    seen = []
    for k in range(6):
        fly(session, ctrl, range(k, k + 1), active=active)
        seen.append(session.updates)
    assert seen == updates_after
    assert all(session.records[a].discarded == 0 for a in AXES)
    # the paused window's partial data was not used: the first cost is the initial gains' cost
    for axis in AXES:
        assert session.records[axis].cost_history[0] == pytest.approx(cost_map(axis, initial[axis]),
                                                                      rel=1e-9)


def test_session_finishes_after_n_updates_on_best_gains():
    n_upd = 6
    store = make_store(SMESC_N_UPD=n_upd)
    reports = []
    session = SmescAutotune(store, START_US, report=lambda sev, text: reports.append((sev, text)))
    ctrl = FakeController(store)
    defaults = {axis: store_gains(store, axis) for axis in AXES}
    for k in range(2 * n_upd):
        assert not session.finished
        fly(session, ctrl, range(k, k + 1))
    # 2 windows per update: finished when window 2N − 1 closes
    assert session.finished
    assert session.updates == n_upd
    assert session.progress_pct == 100
    assert any(sev == 5 and "done" in text for sev, text in reports)
    summary = session.summary()
    best = session.best_gains()
    some_last_differs = False
    for axis in AXES:
        smesc = session.axes[axis]
        assert smesc.updates == n_upd
        # the store holds the best gains, not the last ones
        assert store_gains(store, axis) == tuple(stored(g) for g in best[axis])
        some_last_differs |= best[axis] != smesc.gains
        s = summary[axis]
        assert s["gains_initial"] == list(defaults[axis])
        assert s["gains_final"] == list(store_gains(store, axis))
        assert len(s["cost_history"]) == n_upd
        assert s["best_cost"] == min(s["cost_history"])
        # each recorded cost is the map's cost at the gains flown in that window
        flown = [defaults[axis]] + [tuple(stored(g) for g in gs) for gs in s["gains_history"][:-1]]
        for cost, gains in zip(s["cost_history"], flown):
            assert cost == pytest.approx(cost_map(axis, gains), rel=1e-9)
        for key in ("time_s", "g_history", "s_history", "gains_history"):
            assert len(s[key]) == n_upd
        assert s["reverts"] == 0 and s["discarded_windows"] == 0
    assert some_last_differs     # so "holds the best gains" is not trivially "holds the last"
    # nothing happens after the end
    version = store.version
    fly(session, ctrl, range(2 * n_upd, 2 * n_upd + 4))
    assert session.updates == n_upd and store.version == version
    assert len(session.telemetry) == 3 * len(AXES) * n_upd


def test_diverged_window_reverts_to_best_and_reports():
    store = make_store()
    reports = []
    session = SmescAutotune(store, START_US, report=lambda sev, text: reports.append((sev, text)))
    ctrl = FakeController(store)
    initial = {axis: store_gains(store, axis) for axis in AXES}
    fly(session, ctrl, range(2))            # update 1 at the initial gains (the best so far)
    ctrl.scale["roll"] = 3.0                    # the next measured roll window costs 9× more
    fly(session, ctrl, range(2, 4))
    assert session.records["roll"].reverts == 1
    assert session.axes["roll"].last.reverted
    assert store_gains(store, "roll") == initial["roll"]
    assert any(sev == 4 and "roll" in text for sev, text in reports)
    for axis in ("pitch", "yaw", "altitude"):
        assert session.records[axis].reverts == 0


@pytest.mark.parametrize("mask", [1, 2, 4, 8, 5, 10, 15])
def test_axes_bitmask_selects_axes(mask):
    store = make_store(SMESC_AXES=mask)
    session = SmescAutotune(store, START_US)
    ctrl = FakeController(store)
    chosen = {axis for axis, bit in AXIS_BITS.items() if mask & bit}
    assert set(session.axes) == chosen == set(session.records)
    initial = {axis: store_gains(store, axis) for axis in AXES}
    a = amplitudes(store)
    sp = session.excite(window_start(1), FlightSetpoint())
    assert sp.roll_rad == pytest.approx(0.5 * a["roll"] if "roll" in chosen else 0.0)
    assert sp.pitch_rad == pytest.approx(0.5 * a["pitch"] if "pitch" in chosen else 0.0)
    assert sp.yaw_rad == pytest.approx(0.5 * a["yaw"] if "yaw" in chosen else 0.0)
    assert sp.altitude_m == pytest.approx(0.5 * a["altitude"] if "altitude" in chosen else 0.0)
    fly(session, ctrl, range(2))
    assert set(session.summary()) == chosen
    assert {tv.name[:4] for tv in session.telemetry} == {TELEMETRY_PREFIX[x] for x in chosen}
    for axis in AXES:
        assert (store_gains(store, axis) != initial[axis]) == (axis in chosen)
