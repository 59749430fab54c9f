"""Tests for autopilot.vehicle.autotune: the in-flight SMESC session (excitation, windows, param store).

A fake controller stands in for the cascade: its tracking error is constant over a window and
chosen so that the window's normalized ISE equals a static cost map of the gains currently in
the store, J = (e/A)² = J_map(gains). So every measured window has a known cost and the
session's bookkeeping can be checked exactly (a constant error makes the tail-extrapolated
cost equal the window's mean). Time runs at 200 Hz; every axis's window is 0.5 s (100 steps),
and the axes step at their staggered offsets (STEP_OFFSETS × SMESC_WIN_T).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from autopilot.core.control import FlightSetpoint, wrap_pi
from autopilot.core.mixer import MixerStatus
from autopilot.vehicle.autotune import (
    CLIMB_REST,
    CLIMB_SCORED,
    COST_HORIZON_S,
    GAIN_PARAMS,
    PROGRESS_UNKNOWN,
    RAMP_TICK_US,
    SATURATION_FRACTION_MAX,
    STEP_OFFSETS,
    TAIL_FRACTION,
    TELEMETRY_PREFIX,
    SmescAutotune,
    _AxisClock,
)
from params.float32 import round_float32
from params.schema import ParamSchema
from params.store import ParamStore

START_US = 3_000_000
DT_US = 5_000
DT_S = DT_US * 1e-6
WIN_T_S = 0.5
WINDOW_US = 500_000
STEPS_PER_WINDOW = WINDOW_US // DT_US      # 100
NAMED_VALUE_FLOAT_NAME_MAX = 10            # MAVLink NAMED_VALUE_FLOAT.name is char[10]
AXES = tuple(GAIN_PARAMS)


def make_store(**values) -> ParamStore:
    # every axis on the square wave of ±A/2 steps (the climb-and-return altitude shape has
    # tests of its own below)
    settings = {"SMESC_WIN_T": WIN_T_S, "SMESC_WIN_YAW": WIN_T_S, "SMESC_WIN_ALT": WIN_T_S,
                "SMESC_N_UPD": 50, "SMESC_AXES": 15, "SMESC_ALT_SHAPE": 0}
    settings.update(values)
    store = ParamStore(ParamSchema.load())
    for name, value in settings.items():
        store.set(name, value)
    return store


def amplitudes(store) -> dict[str, float]:
    att = math.radians(store.get("SMESC_EXC_ATT"))
    return {"roll": att, "pitch": att, "yaw": math.radians(store.get("SMESC_EXC_YAW")),
            "altitude": store.get("SMESC_EXC_ALT")}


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
    """What SmescAutotune reads: ``.mixer.status`` flags and ``axis_error(axis)``
    (``axis_status(axis).error``)."""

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

    def axis_error(self, axis):
        return self.axis_status(axis).error


def first_step(axis: str) -> int:
    return START_US + int(round(STEP_OFFSETS[axis] * WINDOW_US))


def window_start(axis: str, k: int) -> int:
    """Start of the axis's window k (window 0 opens with its first step)."""
    return first_step(axis) + k * WINDOW_US


def fly(session, ctrl, until_us: int, active=lambda t: True, saturate=None, t0=START_US):
    """Step ``observe`` every DT from ``t0`` up to and including ``until_us``.
    ``saturate(t)`` gives the MixerStatus of the step at t."""
    t = t0
    while t <= until_us:
        ctrl.mixer.status = saturate(t) if saturate is not None else MixerStatus()
        session.observe(t, DT_S, ctrl, active(t))
        if session.finished:
            return t
        t += DT_US
    return t


def store_gains(store, axis):
    return tuple(float(store.get(n)) for n in GAIN_PARAMS[axis])


def stored(value: float) -> float:
    return round_float32(value)


# ---------------------------------------------------------------------------------------------


def test_excitation_staggered_per_axis_and_off_outside_the_session():
    store = make_store(SMESC_N_UPD=1)
    session = SmescAutotune(store, START_US)
    a = amplitudes(store)
    base = FlightSetpoint("attitude", 0.01, -0.02, 3.1, 1.5, 4.0, -5.0, None)
    field = {"roll": "roll_rad", "pitch": "pitch_rad", "yaw": "yaw_rad", "altitude": "altitude_m"}
    assert session.excite(START_US - 1, base) == base          # before the start: untouched
    for axis in AXES:
        # before the axis's first step its set-point is untouched
        if first_step(axis) > START_US:
            assert getattr(session.excite(first_step(axis) - 1, base), field[axis]) == \
                pytest.approx(getattr(base, field[axis]), abs=1e-12)
        for k in range(4):
            # +A/2 in even windows (the first one), −A/2 in odd ones, held for the whole window
            sign = -0.5 if k % 2 else 0.5
            for t in (window_start(axis, k), window_start(axis, k) + WINDOW_US // 2,
                      window_start(axis, k + 1) - 1):
                sp = session.excite(t, base)
                expected = getattr(base, field[axis]) + sign * a[axis]
                if axis == "yaw":
                    expected = wrap_pi(expected)
                assert getattr(sp, field[axis]) == pytest.approx(expected, abs=1e-12)
                assert (sp.mode, sp.north_m, sp.east_m, sp.thrust_n) == ("attitude", 4.0, -5.0, None)
    # A = SMESC_EXC_ATT = 5° → ±2.5°; SMESC_EXC_YAW = 10°: yaw 3.1 + 5° wraps past π
    assert session.excite(window_start("yaw", 0), base).yaw_rad < 0
    assert a["roll"] == pytest.approx(math.radians(5.0)) and a["altitude"] == pytest.approx(4.0)
    assert a["yaw"] == pytest.approx(math.radians(10.0))
    # after the session: untouched
    end = fly(session, FakeController(store), window_start("altitude", 3))
    assert session.finished
    assert session.excite(end + DT_US, base) == base


def test_no_step_lands_in_another_axis_tail_with_the_default_windows():
    """A window's tail (its last quarter) is extrapolated over the 10 s horizon: no other
    axis's step, climb or ramp start/end may fall inside a roll/pitch/yaw tail (measured on
    the sensor loop: with yaw steps at the tails' starts, roll's ln J noise was 0.36)."""
    store = ParamStore(ParamSchema.load())
    session = SmescAutotune(store, 0)
    horizon = 30_000_000
    events, tails = {}, {}
    for clock in session._clocks:
        starts = [clock.first_us + k * clock.period_us for k in range(60)
                  if clock.first_us + k * clock.period_us < horizon]
        events[clock.axis] = set(starts)
        if clock.axis == "altitude":
            scored = int(CLIMB_SCORED * clock.period_us)
            events["altitude"] |= {t + scored for t in starts}        # the ramp starts
            events["altitude"] |= {t + clock.period_us - int(CLIMB_REST * clock.period_us)
                                   for t in starts}                   # the ramp ends
        else:
            tails[clock.axis] = [(t + clock.period_us - clock.period_us // 4, t + clock.period_us)
                                 for t in starts]
    for x, spans in tails.items():
        for y, times in events.items():
            if y == x:
                continue
            assert not any(lo < t < hi for lo, hi in spans for t in times), (x, y)
    # roll and pitch never step together (they cross-couple through the Euler kinematics)
    assert not events["roll"] & events["pitch"]
    # yaw never steps within 0.5 s of a climb (the collective takes yaw's headroom)
    alt = next(clock for clock in session._clocks if clock.axis == "altitude")
    climbs = {alt.first_us + k * alt.period_us for k in range(6)}
    gap = min(abs(p - q) for p in events["yaw"] for q in climbs if q < horizon)
    assert gap >= 0.5e6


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
    # e.g. ATT_ROLL_KP = 1.0: [0.2, 5.0]; ALT_KI = 1.5 with max 5: [0.3, 5.0]
    assert session.axes["roll"].lower[0] == pytest.approx(0.2)
    assert session.axes["roll"].upper[0] == pytest.approx(5.0)
    assert session.axes["altitude"].upper[1] == pytest.approx(5.0)
    # the default span reaches the params' own bounds (set from the loops' margins)
    wide = SmescAutotune(ParamStore(ParamSchema.load()), 0)
    assert wide.axes["roll"].upper[0] == float(store.schema["ATT_ROLL_KP"].max)


def test_warm_up_window_then_every_window_updates_the_store():
    store = make_store()
    session = SmescAutotune(store, START_US)
    ctrl = FakeController(store)
    initial = {axis: store_gains(store, axis) for axis in AXES}
    expected_cost = {axis: ctrl.cost(axis) for axis in AXES}
    session.observe(START_US - DT_US, DT_S, ctrl, True)     # before the start: nothing
    for axis in AXES:
        # window 0 (a half step from the un-excited set-point) is a warm-up: no update
        fly(session, ctrl, window_start(axis, 1), t0=START_US)
        assert session.axes[axis].updates == 0
        assert store_gains(store, axis) == initial[axis]
        session = SmescAutotune(store, START_US)
    assert session.telemetry == []
    # window 1 is measured: its end (the axis's next step) updates that axis once
    for axis in AXES:
        store = make_store()
        session = SmescAutotune(store, START_US)
        ctrl = FakeController(store)
        fly(session, ctrl, window_start(axis, 2))
        smesc = session.axes[axis]
        record = session.records[axis]
        assert smesc.updates == 1
        assert record.cost_history == [pytest.approx(expected_cost[axis], rel=1e-9)]
        assert record.time_history_s == [pytest.approx(window_start(axis, 2) * 1e-6)]
        new = store_gains(store, axis)
        # first classic update: S = 0, so θ moves by K·(0, 1, 1): Kp stays, Ki and Kd grow by e^K
        k = store.get("SMESC_K")
        assert new == tuple(stored(g) for g in smesc.gains)
        assert new[0] == initial[axis][0]
        for g_new, g_old in zip(new[1:], initial[axis][1:]):
            assert g_new == pytest.approx(g_old * math.exp(k), rel=1e-6)
    # and from then on every window is measured: no settle windows in between
    store = make_store()
    session = SmescAutotune(store, START_US)
    fly(session, FakeController(store), window_start("altitude", 7))
    for axis in AXES:
        assert len(session.records[axis].cost_history) >= 5
        assert session.records[axis].discarded == 0


def test_telemetry_names_and_values():
    store = make_store()
    session = SmescAutotune(store, START_US)
    fly(session, FakeController(store), window_start("altitude", 2))
    names = [v.name for v in session.telemetry]
    # three values per update and axis (roll, stepping first, has had more updates)
    assert len(names) == 3 * sum(s.updates for s in session.axes.values())
    assert all(len(n) <= NAMED_VALUE_FLOAT_NAME_MAX for n in names)
    assert set(names) == {f"{TELEMETRY_PREFIX[a]}_{q}" for a in AXES for q in "JGS"}
    by_name = {v.name: v for v in session.telemetry}      # the latest of each name
    for axis in AXES:
        p = TELEMETRY_PREFIX[axis]
        step = session.axes[axis].last
        assert by_name[f"{p}_J"].value == step.cost
        assert by_name[f"{p}_G"].value == pytest.approx(math.exp(step.g))
        assert by_name[f"{p}_S"].value == step.s
        assert by_name[f"{p}_J"].t_us == window_start(axis, session.axes[axis].updates + 1)


@pytest.mark.parametrize("fraction, discarded", [(0.4, False), (0.6, True)])
def test_saturation_counts_until_it_takes_most_of_the_window(fraction, discarded):
    """A step response may saturate briefly (it is part of the response the evaluation sees);
    a window saturated for more than SATURATION_FRACTION_MAX of its steps is discarded."""
    assert SATURATION_FRACTION_MAX == 0.5
    store = make_store()
    session = SmescAutotune(store, START_US)

    def saturate(t):
        k = (t - first_step("roll")) // WINDOW_US
        phase = (t - first_step("roll")) % WINDOW_US
        hit = k == 1 and phase < fraction * WINDOW_US
        return MixerStatus(roll_pitch_limited=hit)

    fly(session, FakeController(store), window_start("roll", 2), saturate=saturate)
    for axis in ("roll", "pitch"):
        assert session.records[axis].discarded == (1 if discarded and axis == "roll" else 0)
    assert session.axes["roll"].updates == (0 if discarded else 1)


def test_paused_window_is_discarded_and_the_next_is_a_warm_up():
    store = make_store()
    session = SmescAutotune(store, START_US)
    pause_at = window_start("roll", 1) + 10 * DT_US
    fly(session, FakeController(store), window_start("roll", 4), active=lambda t: t != pause_at)
    record = session.records["roll"]
    assert record.discarded == 1                 # window 1 (paused)
    # window 2 skipped as a warm-up, window 3 measured: one update at the start of window 4
    assert session.axes["roll"].updates == 1
    assert record.time_history_s == [pytest.approx(window_start("roll", 4) * 1e-6)]


def test_update_cap_ends_on_best_gains_and_no_cap_runs_on():
    store = make_store(SMESC_N_UPD=3)
    session = SmescAutotune(store, START_US)
    fly(session, FakeController(store), window_start("altitude", 10))
    assert session.finished
    assert all(s.updates >= 3 for s in session.axes.values())
    for axis in AXES:
        assert store_gains(store, axis) == tuple(stored(g) for g in session.axes[axis].best_gains)
    assert session.progress_pct == 100
    store = make_store(SMESC_N_UPD=0)
    session = SmescAutotune(store, START_US)
    fly(session, FakeController(store), window_start("altitude", 30))
    assert not session.finished and session.axes["roll"].updates > 25
    assert session.progress_pct == PROGRESS_UNKNOWN


def test_cost_charges_an_unsettled_tail_for_the_rest_of_the_horizon():
    clock = _AxisClock("roll", 0, 1_000_000)
    # a settled window: e² = 0.01 throughout → J = 0.01 whatever the horizon
    clock.sum_sq, clock.duration_s, clock.tail_sum_sq, clock.tail_s = 0.01, 1.0, 0.0025, 0.25
    assert clock.cost() == pytest.approx(0.01)
    # the same integral, but all of it still in the tail (a ringing loop): charged for 9 s more
    clock.sum_sq, clock.tail_sum_sq = 0.01, 0.01
    assert clock.cost() == pytest.approx((0.01 + (COST_HORIZON_S - 1.0) * 0.04) / COST_HORIZON_S)
    assert TAIL_FRACTION == 0.25


@pytest.mark.parametrize("shape", [0, 1])
def test_excite_cached_per_half_window_equals_excite_computed_every_step(shape):
    """excite() computes the axes' levels once per interval in which none changes (a
    half-window, a tick of the climb's return ramp); a session made to recompute them at
    every step gives equal set-points at every step, with time stepping forwards, jumping
    back (a restarted simulator) and set-point changes."""
    store = make_store(SMESC_ALT_SHAPE=shape)
    cached = SmescAutotune(store, START_US)
    fresh = SmescAutotune(store, START_US)
    sps = [FlightSetpoint("attitude", 0.01, -0.02, 0.3, 5.0),
           FlightSetpoint("position", 0.0, 0.0, 3.1, 2.0, 1.0, -1.0, None, 0.5, 0.0, 0.1, 0.2)]
    times = list(range(0, START_US + 5 * WINDOW_US, DT_US))
    times += list(range(START_US + WINDOW_US // 3, START_US + 3 * WINDOW_US, 1000))   # back
    times += [START_US - 1, START_US, first_step("yaw") - 1, first_step("yaw"),
              first_step("altitude") + WINDOW_US - 1, first_step("altitude") + WINDOW_US]
    changes = 0
    for k, t in enumerate(times):
        sp = sps[(k // 37) % 2]
        fresh._excited = None                  # the reference: no cache at all
        got, want = cached.excite(t, sp), fresh.excite(t, sp)
        assert got == want, t
        changes += got != sp
    assert changes > len(times) // 2           # the excitation was on for most steps


# -- the climb-and-return altitude excitation (SMESC_ALT_SHAPE = 1, the default) ----------------

CLIMB_WINDOW_US = 6_000_000


def climb_store(**values) -> ParamStore:
    """The shipped windows (1 s roll/pitch, 6 s altitude), altitude only, climbs of 4 m."""
    settings = {"SMESC_AXES": 8, "SMESC_ALT_SHAPE": 1, "SMESC_WIN_ALT": CLIMB_WINDOW_US * 1e-6,
                "SMESC_EXC_ALT": 4.0, "SMESC_WIN_T": 1.0}
    settings.update(values)
    store = ParamStore(ParamSchema.load())
    for name, value in settings.items():
        store.set(name, value)
    return store


def climb_start(k: int) -> int:
    return START_US + int(round(STEP_OFFSETS["altitude"] * 1_000_000)) + k * CLIMB_WINDOW_US


def test_climb_excitation_climbs_holds_returns_on_a_fed_forward_ramp_and_rests():
    store = climb_store()
    session = SmescAutotune(store, START_US)
    base = FlightSetpoint("attitude", 0.0, 0.0, 0.0, 5.0)
    assert session.excite(climb_start(0) - 1, base).altitude_m == 5.0
    for k in range(2):
        t0 = climb_start(k)
        # the climb: A above the held altitude, for the scored first half of the window
        for t in (t0, t0 + 1_000_000, t0 + CLIMB_SCORED * CLIMB_WINDOW_US - 1):
            sp = session.excite(int(t), base)
            assert (sp.altitude_m, sp.up_m_s) == (9.0, 0.0)
        # the return: falls monotonically from A to 0, its climb rate fed forward, and the
        # fed-forward rate integrates to the descent (a smoothstep in 20 ms ticks)
        ramp_from = t0 + int(CLIMB_SCORED * CLIMB_WINDOW_US)
        ramp_to = t0 + CLIMB_WINDOW_US - int(CLIMB_REST * CLIMB_WINDOW_US)
        levels, travelled = [], 0.0
        for t in range(ramp_from, ramp_to, 1000):
            sp = session.excite(t, base)
            levels.append(sp.altitude_m)
            travelled += sp.up_m_s * 1e-3
            assert sp.up_m_s <= 0.0
        assert all(a >= b for a, b in zip(levels, levels[1:]))
        assert 5.0 <= levels[-1] < levels[0] < 9.0
        assert travelled == pytest.approx(-4.0, rel=0.02)
        # the rest: back at the held altitude before the next climb
        for t in (ramp_to, t0 + CLIMB_WINDOW_US - 1):
            sp = session.excite(t, base)
            assert (sp.altitude_m, sp.up_m_s) == (5.0, 0.0)
    assert RAMP_TICK_US == 20_000
    # the shipped defaults are this shape: climbs of 4 m in 6 s windows
    shipped = SmescAutotune(ParamStore(ParamSchema.load()), 0)
    (clock,) = [c for c in shipped._clocks if c.axis == "altitude"]
    assert (clock.shape, clock.period_us, shipped.amplitude["altitude"]) == ("climb", 6_000_000, 4.0)


class _ScriptedAltitude(FakeController):
    """Altitude error (in m) from a function of simulated time."""

    def __init__(self, store, error_at):
        super().__init__(store)
        self.error_at = error_at
        self.t_us = 0

    def axis_error(self, axis):
        return self.error_at(self.t_us)


def fly_scripted(session, ctrl, until_us, collective=math.nan):
    t = START_US
    while t <= until_us:
        ctrl.t_us = t
        session.observe(t, DT_S, ctrl, True, collective)
        t += DT_US


def test_climb_scores_the_climb_only_and_its_first_window_counts():
    store = climb_store()
    session = SmescAutotune(store, START_US)
    t0 = climb_start(0)
    half = int(CLIMB_SCORED * CLIMB_WINDOW_US)

    def error(t):
        into = (t - t0) % CLIMB_WINDOW_US
        # 0.4 m during the climb, 3 m (the vehicle far above the falling ramp, no run-away)
        # during the return and the rest
        return 0.4 if into < half else -3.0
    ctrl = _ScriptedAltitude(store, error)
    fly_scripted(session, ctrl, climb_start(1))
    record = session.records["altitude"]
    # the very first climb starts from the held altitude: measured, no warm-up window; its
    # cost is (0.4 / 4)² whatever the return did, and the return's error tripped nothing
    assert record.cost_history == [pytest.approx(0.01, rel=1e-9)]
    assert record.reverts == 0 and record.discarded == 0


def test_climb_return_is_guarded_against_a_run_away():
    store = climb_store()
    session = SmescAutotune(store, START_US)
    t0 = climb_start(0)
    half = int(CLIMB_SCORED * CLIMB_WINDOW_US)
    gains = store_gains(store, "altitude")
    # a run-away in the return: beyond (1 + EXCURSION_MAX)·A = 5 m from the set-point
    ctrl = _ScriptedAltitude(store, lambda t: 0.4 if (t - t0) % CLIMB_WINDOW_US < half else 5.5)
    fly_scripted(session, ctrl, climb_start(1))
    record = session.records["altitude"]
    assert record.reverts == 1                    # best gains restored at once
    assert record.cost_history == []              # and the window discarded
    assert store_gains(store, "altitude") == gains


@pytest.mark.parametrize("shape, expected_m", [(1, 3.2), (0, 2.4)])
def test_altitude_excitation_scaled_by_the_measured_thrust_to_weight(shape, expected_m):
    """Hover collective 0.6 (T/W 1.67): braking g·0.67 = 6.5 m/s² of ALT_ACC_MAX's 8 → ratio
    0.82. A climb (its return ramp's speed goes with A) is scaled by the ratio: 4 m → 3.2 m;
    a square wave's down step (stopping distance ∝ v²/a) by its square, 0.67 → 0.6."""
    store = climb_store(SMESC_ALT_SHAPE=shape)
    session = SmescAutotune(store, START_US)
    ctrl = _ScriptedAltitude(store, lambda t: 0.1)
    fly_scripted(session, ctrl, climb_start(1), collective=0.6)
    assert session.amplitude["altitude"] == pytest.approx(expected_m)
