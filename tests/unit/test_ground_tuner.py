"""Tests for autopilot.tuning.ground_session (the pure session), the ground tuner's CLI checks
and autopilot.tuning.tuning_map.

A fake vehicle stands in for the link: each axis is a first-order loop y' = (target − y)/τ
(or, with ``damping``, a second-order one) integrated at 1 ms; it streams ATTITUDE and
ATTITUDE_TARGET every 4 ms (250 Hz, in slots 1 ms apart as our autopilot does) and
LOCAL_POSITION_NED every 20 ms, all stamped with its own clock, and applies a set-point
``delay_ms`` after the session hands it out (the uplink). Its exact normalized ISE,
integrated at 1 ms from the true step instant, is what the session's cost must match.
"""

from __future__ import annotations

import math
import statistics

import pytest

from autopilot.core.control import wrap_pi
from autopilot.tuning import ground_tuner
from autopilot.tuning.ground_session import GroundSession, SessionConfig, Target, phases
from autopilot.tuning.tuning_map import MapError, load_map, native_map, parse_map
from autopilot.vehicle.autotune import (
    COST_HORIZON_S,
    STEP_OFFSETS,
    excursion,
    predicted_step_cost,
    span_bounds,
)
from params.schema import ParamSchema

SCHEMA = ParamSchema.load()
NATIVE = native_map(SCHEMA)
DEFAULT_GAINS = {e.axis: tuple(float(SCHEMA[n].default) for n in e.params) for e in NATIVE.axes}
START_MS = 10_000
BASE = Target(0.0, 0.0, 0.3, 5.0)


class FakeVehicle:
    """First-order loops driven by the session's targets (see the module docstring)."""

    def __init__(self, session: GroundSession, tau_s: dict[str, float], delay_ms: int = 3,
                 verify=True, damping: float | None = None):
        self.session = session
        self.tau_s = tau_s
        self.delay_ms = delay_ms
        self.verify = verify
        self.damping = damping
        self.rate = {"roll": 0.0, "pitch": 0.0, "yaw": 0.0, "altitude": 0.0}
        self.t_ms = START_MS
        base = {"roll": BASE.roll_rad, "pitch": BASE.pitch_rad, "yaw": BASE.yaw_rad,
                "altitude": BASE.altitude_m}
        self.y = dict(base)
        self.applied = dict(base)
        self.pending: list[tuple[int, dict]] = []
        self.writes: list[tuple[int, str, tuple]] = []
        self.steps: dict[str, list[int]] = {a: [] for a in base}   # true step instants
        self.exact: dict[str, list[tuple[int, float]]] = {a: [] for a in base}  # (t, e²) at 1 ms

    def _hand_out(self) -> None:
        target = self.session.target()
        self.pending.append((self.t_ms + self.delay_ms, {
            "roll": target.roll_rad, "pitch": target.pitch_rad, "yaw": target.yaw_rad,
            "altitude": target.altitude_m}))
        for axis, gains in self.session.take_writes().items():
            self.writes.append((self.t_ms, axis, gains))
            if self.verify:
                self.session.gains_written(axis)

    def run(self, until_ms: int) -> None:
        session = self.session
        while self.t_ms < until_ms and session.fault is None:
            self.t_ms += 1
            while self.pending and self.pending[0][0] <= self.t_ms:
                _, values = self.pending.pop(0)
                for axis, value in values.items():
                    if abs(value - self.applied[axis]) > 1e-9:
                        self.steps[axis].append(self.t_ms)
                    self.applied[axis] = value
            for axis, tau in self.tau_s.items():
                diff = self.applied[axis] - self.y[axis]
                if axis == "yaw":
                    diff = wrap_pi(diff)
                if self.damping is None:                  # first order, time constant τ
                    self.y[axis] += diff * 1e-3 / tau
                else:                                     # second order, ω = 1/τ
                    omega = 1.0 / tau
                    accel = omega * omega * diff - 2.0 * self.damping * omega * self.rate[axis]
                    self.rate[axis] += accel * 1e-3
                    self.y[axis] += self.rate[axis] * 1e-3
                amplitude = session.config.amplitude[axis]
                diff = self.applied[axis] - self.y[axis]
                if axis == "yaw":
                    diff = wrap_pi(diff)
                self.exact[axis].append((self.t_ms, (diff / amplitude) ** 2))
            t = self.t_ms
            if t % 4 == 0:
                session.on_attitude(t, self.y["roll"], self.y["pitch"], self.y["yaw"])
                self._hand_out()
            if t % 4 == 1:
                session.on_attitude_target(t, self.applied["roll"], self.applied["pitch"],
                                           self.applied["yaw"], 0.5)
                self._hand_out()
            if t % 20 == 2:
                session.on_position(t, self.y["altitude"])
                self._hand_out()

    def exact_cost(self, axis: str, start_ms: int, end_ms: int, tail_from_ms: float) -> float:
        """The cost of one window from the 1 ms truth, as onboard would integrate it."""
        rows = [(t, sq) for t, sq in self.exact[axis] if start_ms < t <= end_ms]
        total = sum(sq for _, sq in rows) * 1e-3
        tail = [sq for t, sq in rows if t > tail_from_ms]
        return predicted_step_cost(total, len(rows) * 1e-3, sum(tail) * 1e-3, len(tail) * 1e-3)


def make_session(axes=("roll", "pitch", "yaw"), duration_s=20.0, **overrides):
    config = SessionConfig.from_schema(axes, duration_s, SCHEMA)
    if overrides:
        from dataclasses import replace
        config = replace(config, **overrides)
    return GroundSession(config, NATIVE.select(axes), DEFAULT_GAINS, START_MS, BASE)


# -- the cost -----------------------------------------------------------------------------

def test_window_cost_matches_the_onboard_1khz_integral():
    session = make_session(axes=("roll",), duration_s=6.0)
    vehicle = FakeVehicle(session, {"roll": 0.08, "pitch": 0.08, "yaw": 0.2, "altitude": 0.6})
    vehicle.run(START_MS + 6_000)
    record = session.records["roll"]
    # window 0 is the warm-up half step; the first scored window is window 1
    assert len(record.cost_history) >= 3
    steps = vehicle.steps["roll"]
    for i, cost in enumerate(record.cost_history[:3]):
        step = steps[i + 1]
        end = step + session.window_ms("roll")              # 880 ms of each 1 s window
        exact = vehicle.exact_cost("roll", step, end, end - 0.25 * session.window_ms("roll"))
        # first order, τ = 80 ms: ∫e² = τ/2 = 0.04 s over a 10 s horizon, J ≈ 0.004; the
        # ground-side integral (250 Hz trapezoid, step placed within ±2 ms) is within 5 %
        assert exact == pytest.approx(0.004, rel=0.05)
        assert cost == pytest.approx(exact, rel=0.05), (i, cost, exact)


@pytest.mark.parametrize("axes", [("roll", "pitch", "yaw"), ("altitude",)])
def test_steps_follow_the_onboard_schedule_in_vehicle_time(axes):
    """The attitude axes in one phase, altitude in its own (position set-points)."""
    session = make_session(axes=axes, duration_s=8.0)
    vehicle = FakeVehicle(session, {"roll": 0.08, "pitch": 0.08, "yaw": 0.2, "altitude": 0.6})
    vehicle.run(START_MS + 8_000)
    for axis in axes:
        first = START_MS + STEP_OFFSETS[axis] * 1000
        # handed out at the first ATTITUDE sample at or after the due time, applied after
        # the uplink delay (3 ms): within 8 ms of the schedule
        assert first <= vehicle.steps[axis][0] <= first + 8, axis
    periods = {"roll": 1000, "pitch": 1000, "yaw": 1500, "altitude": 3000}
    for axis in axes:
        gaps = [b - a for a, b in zip(vehicle.steps[axis], vehicle.steps[axis][1:])]
        assert gaps and all(abs(g - periods[axis]) <= 8 for g in gaps), (axis, gaps)


def test_an_axis_steps_again_only_once_its_gains_are_verified():
    session = make_session(axes=("roll",), duration_s=10.0)
    vehicle = FakeVehicle(session, {"roll": 0.08}, verify=False)
    vehicle.run(START_MS + 2_030)
    # steps at 0 and 1 s; window 1 scored at 2 s − lead; its gains not confirmed yet
    assert len(vehicle.writes) == 1 and len(vehicle.steps["roll"]) == 2
    session.gains_written("roll")                    # 30 ms late: within STEP_LATE_MS
    vehicle.run(START_MS + 2_100)
    assert len(vehicle.steps["roll"]) == 3
    assert START_MS + 2_030 <= vehicle.steps["roll"][2] <= START_MS + 2_040


def test_a_step_whose_gains_come_too_late_is_skipped():
    session = make_session(axes=("roll", "pitch"), duration_s=10.0)
    vehicle = FakeVehicle(session, {"roll": 0.08, "pitch": 0.08}, verify=False)
    vehicle.run(START_MS + 3_200)
    # roll's 2 s and 3 s slots pass without verified gains: skipped, not stepped late
    # (a late roll step would land on pitch's steps at 2.5 s, 3.5 s)
    assert len(vehicle.steps["roll"]) == 2
    skipped = [e for e in session.events if e["axis"] == "roll" and "skipped" in e["event"]]
    assert len(skipped) == 2
    session.gains_written("roll")
    vehicle.run(START_MS + 4_100)
    assert len(vehicle.steps["roll"]) == 3
    assert START_MS + 4_000 <= vehicle.steps["roll"][2] <= START_MS + 4_008    # on its slot
    assert session._axes["roll"].commanded == pytest.approx(BASE.roll_rad + 0.5
                                                            * session.config.amplitude["roll"])


def test_gains_stay_inside_the_map_and_span_bounds():
    axes = ("roll", "yaw")
    session = make_session(axes=axes, duration_s=40.0)
    vehicle = FakeVehicle(session, {"roll": 0.08, "yaw": 0.2})
    vehicle.run(START_MS + 40_000)
    assert vehicle.writes
    for _, axis, gains in vehicle.writes:
        entry = NATIVE.axis(axis)
        for g, g0, lo, hi in zip(gains, DEFAULT_GAINS[axis], entry.lower, entry.upper):
            assert lo <= g <= hi
            assert g0 / session.config.span * (1 - 1e-9) <= g <= g0 * session.config.span * (1 + 1e-9)
    assert session.finished


def test_a_runaway_response_reverts_at_once():
    """Gains that make the loop ring (ζ = 0.05: ~85 % overshoot, far beyond EXCURSION_MAX)
    after well-damped windows: reverted to the best gains at once, the window discarded."""
    session = make_session(axes=("roll",), duration_s=6.0)
    vehicle = FakeVehicle(session, {"roll": 0.05}, damping=0.7)
    vehicle.run(START_MS + 2_500)                       # the warm-up and one scored window
    scored = len(session.records["roll"].cost_history)
    assert scored >= 1 and session.records["roll"].reverts == 0
    vehicle.damping = 0.05
    vehicle.run(START_MS + 4_000)
    assert session.records["roll"].reverts >= 1
    assert any(e["event"] == "excursion" for e in session.events)
    assert vehicle.writes[-1][2] == session.best_gains()["roll"]    # back to the best


def test_an_axis_that_overshoots_from_the_start_is_still_tuned():
    """PX4's default yaw overshoots a 10° step by ~25 % on SIH: the guard measures what the
    starting gains overshoot by (the warm-up window) and trips only well beyond that, so the
    axis is tuned instead of every window being discarded."""
    session = make_session(axes=("roll",), duration_s=8.0)
    vehicle = FakeVehicle(session, {"roll": 0.05}, damping=0.3)     # ~37 % overshoot
    vehicle.run(START_MS + 8_000)
    record = session.records["roll"]
    assert len(record.cost_history) >= 4 and record.reverts == 0
    assert 0.25 < session._axes["roll"].reference_excursion < 0.5


def test_envelope_breach_and_a_vehicle_reboot_are_faults():
    session = make_session(axes=("roll",))
    session.on_attitude(START_MS + 4, math.radians(25.0), 0.0, 0.0)
    assert session.fault is not None and "tilt" in session.fault
    session = make_session(axes=("roll",))
    session.on_position(START_MS + 4, BASE.altitude_m - 2.5)
    assert session.fault is not None and "altitude" in session.fault
    session = make_session(axes=("roll",))
    session.on_attitude(START_MS + 5_000, 0.0, 0.0, 0.0)
    session.on_attitude(100, 0.0, 0.0, 0.0)
    assert session.fault is not None and "went back" in session.fault


def test_a_step_the_vehicle_does_not_echo_stays_pending():
    session = make_session(axes=("roll",))
    for t in range(START_MS, START_MS + 1_000, 4):
        session.on_attitude(t, 0.0, 0.0, 0.0)
        session.on_attitude_target(t + 1, 0.0, 0.0, 0.0, 0.5)     # never the new target
    # no window opens on an unconfirmed step; the shell times the wait (wall clock) and
    # ends the session after ECHO_TIMEOUT_S
    assert session.echo_waits() == [("roll", 1)]
    assert session.records["roll"].cost_history == [] and session.fault is None


@pytest.mark.parametrize("axes", [("roll",), ("altitude",)])
def test_stop_returns_the_targets_to_the_base_set_point(axes):
    session = make_session(axes=axes)
    vehicle = FakeVehicle(session, {"roll": 0.08, "altitude": 0.6})
    vehicle.run(START_MS + 2_000)
    assert session.target() != BASE
    session.stop()
    assert session.target() == BASE


def test_yaw_error_wraps_across_pi():
    session = GroundSession(SessionConfig.from_schema(("yaw",), 5.0, SCHEMA),
                            NATIVE.select(("yaw",)), DEFAULT_GAINS, START_MS,
                            Target(0.0, 0.0, math.pi - 0.01, 5.0))
    vehicle = FakeVehicle(session, {"yaw": 0.2})
    vehicle.y["yaw"] = vehicle.applied["yaw"] = math.pi - 0.01
    vehicle.run(START_MS + 4_000)
    # the +2.5 deg step crosses +pi: without wrapping the error would be ~2 pi / A
    assert session.fault is None
    assert session.records["yaw"].cost_history
    assert all(c < 0.1 for c in session.records["yaw"].cost_history)


# -- the onboard session's pure helpers (shared, unchanged behaviour) ----------------------

def test_predicted_step_cost_extrapolates_the_tail_to_the_horizon():
    # 1 s window, ∫e² = 0.2, last 0.25 s mean e² = 0.04: J = (0.2 + 9 × 0.04) / 10
    assert predicted_step_cost(0.2, 1.0, 0.01, 0.25) == pytest.approx(0.056)
    assert predicted_step_cost(0.2, 12.0, 0.01, 0.25) == pytest.approx(0.2 / 12.0)
    assert math.isnan(predicted_step_cost(0.0, 0.0, 0.0, 0.0))
    assert COST_HORIZON_S == 10.0


def test_excursion_and_span_bounds():
    assert not excursion(0.5, 1.0) and excursion(-0.3, 1.0) and excursion(1.3, 1.0)
    assert span_bounds(1.0, 0.0005, 5.0, 30.0) == (1.0 / 30.0, 5.0)
    assert span_bounds(0.001, 0.01, 5.0, 30.0) == (0.001, 0.03)     # the value stays inside


# -- maps -----------------------------------------------------------------------------------

def test_native_map_is_the_declared_gains_with_positive_lower_bounds():
    roll = NATIVE.axis("roll")
    assert roll.params == ("ATT_ROLL_KP", "ATT_ROLL_KI", "ATT_ROLL_KD")
    assert roll.upper == tuple(float(SCHEMA[n].max) for n in roll.params)
    assert all(lo > 0 for e in NATIVE.axes for lo in e.lower)
    assert NATIVE.axis("altitude").params == ("ALT_KP", "ALT_KI", "ALT_KD")


def test_px4_example_map_loads():
    px4 = load_map("px4_rate")
    assert px4.axis("roll").params == ("MC_ROLLRATE_P", "MC_ROLLRATE_I", "MC_ROLLRATE_D")
    assert px4.axis_names == ("roll", "pitch", "yaw", "altitude")


@pytest.mark.parametrize("doc, words", [
    ({"axes": {"rol": {"params": ["A", "B", "C"], "bounds": [[1, 2]] * 3}}}, "unknown axis"),
    ({"axes": {"roll": {"params": ["A", "B"], "bounds": [[1, 2]] * 3}}}, "three names"),
    ({"axes": {"roll": {"params": ["A", "B", "C"], "bounds": [[0, 2]] * 3}}}, "0 < low < high"),
    ({"axes": {"roll": {"params": ["A", "B", "C"], "bounds": [[2, 1]] * 3}}}, "0 < low < high"),
    ({"axes": {"roll": {"params": ["A", "B", "C"], "bounds": [[1, "x"]] * 3}}}, "not a number"),
    ({"axes": {"roll": {"params": ["A", "B", "C"], "bounds": [[1, 2]] * 3},
               "pitch": {"params": ["A", "E", "F"], "bounds": [[1, 2]] * 3}}}, "already mapped"),
    ({"axes": {"roll": {"params": ["A", "B", "C"], "bound": [[1, 2]] * 3}}}, "exactly"),
    ({"axes": {"roll": {"params": ["A" * 17, "B", "C"], "bounds": [[1, 2]] * 3}}}, "1 to 16"),
    ({"axis": {}}, "unknown keys"),
])
def test_bad_maps_are_refused_with_the_reason(doc, words):
    with pytest.raises(MapError, match=words):
        parse_map(doc)


def test_a_vehicle_gain_outside_the_map_is_refused():
    with pytest.raises(MapError, match="outside the map's bounds"):
        NATIVE.axis("roll").check_gains((9.0, 0.2, 0.15))


# -- the CLI's checks before any link is opened ----------------------------------------------

@pytest.mark.parametrize("argv, words", [
    (["--connect", "foo"], "bad URL"),
    (["--connect", "udpout:127.0.0.1"], "bad URL"),
    (["--connect", "udpout:127.0.0.1:99999"], "bad URL"),
    (["--connect", "udpout:127.0.0.1:9", "--axes", "roll,spin"], "--axes"),
    (["--connect", "udpout:127.0.0.1:9", "--duration", "0"], "--duration"),
    (["--connect", "udpout:127.0.0.1:9", "--map", "/nonexistent/map.yaml"], "cannot read the map"),
])
def test_cli_refuses_bad_input_before_connecting(argv, words, tmp_path, capsys):
    from autopilot.tuning.cli import main
    assert main(["smesc", *argv, "--out", str(tmp_path)]) == ground_tuner.EXIT_REFUSED
    assert words in capsys.readouterr().err
    assert not (tmp_path / "smesc.json").exists()


# -- what the shell leaves on the vehicle ---------------------------------------------------

class _Link:
    """Stands in for the client where only the choice of exit gains is exercised."""

    def subscribe(self, callback, kinds=None):
        return callback

    def add_poll_hook(self, callback, period_s=0.05):
        return callback


@pytest.mark.parametrize("on_exit, fault, expected", [
    (None, True, "original"), (None, False, "best"),
    ("best", True, "best"), ("original", False, "original")])
def test_exit_gains_default_to_original_on_a_fault_and_best_on_a_normal_end(on_exit, fault,
                                                                             expected):
    config = SessionConfig.from_schema(("roll",), 10.0, SCHEMA)
    tuner = ground_tuner.GroundTuner(_Link(), NATIVE, config, on_exit)
    tuner.original = {"roll": DEFAULT_GAINS["roll"]}
    tuner.session = make_session(axes=("roll",), duration_s=10.0)
    vehicle = FakeVehicle(tuner.session, {"roll": 0.08})
    vehicle.run(START_MS + 5_000)
    best = tuner.session.best_gains()
    assert best["roll"] != DEFAULT_GAINS["roll"]          # the session has moved on
    choice, gains = tuner._exit_gains(fault)
    assert choice == expected
    assert gains == ({"roll": DEFAULT_GAINS["roll"]} if expected == "original" else best)


# -- issue 19: PX4's zero gains, body-rate steps, receipt-stamped echoes, phases ------------

def test_a_zero_gain_is_held_at_zero_and_the_others_tuned():
    """PX4 ships MC_YAWRATE_D = 0: a log-scale law cannot move a zero gain, and a zero D is
    the vendor's choice; the axis is tuned on P and I, every write keeps D at 0."""
    config = SessionConfig.from_schema(("roll",), 10.0, SCHEMA)
    gains = dict(DEFAULT_GAINS, roll=DEFAULT_GAINS["roll"][:2] + (0.0,))
    session = GroundSession(config, NATIVE.select(("roll",)), gains, START_MS, BASE)
    vehicle = FakeVehicle(session, {"roll": 0.08})
    vehicle.run(START_MS + 10_000)
    assert session.records["roll"].held == ("ATT_ROLL_KD",)
    assert vehicle.writes and all(g[2] == 0.0 for _, _, g in vehicle.writes)
    assert any(g[:2] != gains["roll"][:2] for _, _, g in vehicle.writes)
    assert session.best_gains()["roll"][2] == 0.0
    assert session.summary()["roll"]["held"] == ["ATT_ROLL_KD"]
    with pytest.raises(MapError, match="all zero"):
        GroundSession(config, NATIVE.select(("roll",)), dict(DEFAULT_GAINS, roll=(0.0, 0.0, 0.0)),
                      START_MS, BASE)


class FakeRateVehicle:
    """A rate loop, rate' = (rate_sp − rate)/τ, under rate-step sessions: ATTITUDE every 4 ms
    with the integrated angles and the body rates, the set-point applied ``delay_ms`` after
    the session hands it out (which is what ``step_latency_ms`` stands for)."""

    def __init__(self, session: GroundSession, tau_s: float = 0.04, delay_ms: int = 2):
        self.session = session
        self.tau_s = tau_s
        self.delay_ms = delay_ms
        self.t_ms = START_MS
        self.rate = [0.0, 0.0, 0.0]
        self.angle = [BASE.roll_rad, BASE.pitch_rad, BASE.yaw_rad]
        self.applied = [0.0, 0.0, 0.0]
        self.pending: list[tuple[int, tuple]] = []
        self.angles: list[tuple[float, ...]] = []
        self.exact: list[tuple[int, float]] = []         # (t, e²) of roll at 1 ms

    def run(self, until_ms: int) -> None:
        session = self.session
        while self.t_ms < until_ms and session.fault is None:
            self.t_ms += 1
            while self.pending and self.pending[0][0] <= self.t_ms:
                self.applied = list(self.pending.pop(0)[1])
            for i in range(3):
                self.rate[i] += (self.applied[i] - self.rate[i]) * 1e-3 / self.tau_s
                self.angle[i] += self.rate[i] * 1e-3
            amplitude = session.config.amplitude["roll"]
            self.exact.append((self.t_ms, ((self.applied[0] - self.rate[0]) / amplitude) ** 2))
            if self.t_ms % 4 == 0:
                session.on_attitude(self.t_ms, *self.angle, tuple(self.rate))
                rates = session.rates()
                self.pending.append((self.t_ms + self.delay_ms,
                                     (rates.roll_rad_s, rates.pitch_rad_s, rates.yaw_rad_s)))
                for axis in session.take_writes():
                    session.gains_written(axis)
                self.angles.append(tuple(self.angle))


def rate_session(axes=("roll",), duration_s=12.0) -> GroundSession:
    config = SessionConfig.from_schema(axes, duration_s, SCHEMA, excitation="rate",
                                       step_latency_ms=2.0)
    return GroundSession(config, NATIVE.select(axes), DEFAULT_GAINS, START_MS, BASE)


def test_rate_steps_swing_the_angle_around_the_start_and_hold_the_rest_level():
    """±20 °/s for 0.5 s (the first window half as long): the roll angle swings ±5° around
    the start, it does not drift away; pitch and yaw, not tuned, are held where they were."""
    session = rate_session()
    vehicle = FakeRateVehicle(session)
    vehicle.angle[1] = BASE.pitch_rad + 0.05               # pitch starts off by 3°
    vehicle.run(START_MS + 12_000)
    assert session.fault is None and session.records["roll"].cost_history
    swing = math.radians(5.0)
    late = vehicle.angles[len(vehicle.angles) // 2:]
    assert max(abs(a[0] - BASE.roll_rad) for a in vehicle.angles) < swing + math.radians(1.5)
    assert abs(statistics.fmean(a[0] for a in late) - BASE.roll_rad) < math.radians(1.0)
    assert all(abs(a[1] - BASE.pitch_rad) < 0.005 and abs(a[2] - BASE.yaw_rad) < 0.005
               for a in late)


def test_a_rate_window_costs_what_the_1khz_truth_says():
    """Placed at sent + step_latency_ms (the delay the vehicle really had), the 250 Hz
    trapezoid cost of each window is within 10 % of the exact one (τ = 40 ms)."""
    session = rate_session(duration_s=4.0)
    vehicle = FakeRateVehicle(session)
    vehicle.run(START_MS + 4_000)
    windows = [w for w in session.windows if w.get("cost") is not None]
    assert len(windows) >= 3
    length = session.window_ms("roll")
    for window in windows:
        step = round(window["step_s"] * 1000)
        rows = [sq for t, sq in vehicle.exact if step < t <= step + length]
        tail = rows[int(0.75 * len(rows)):]
        exact = predicted_step_cost(sum(rows) * 1e-3, len(rows) * 1e-3, sum(tail) * 1e-3,
                                    len(tail) * 1e-3)
        assert window["cost"] == pytest.approx(exact, rel=0.1), (window, exact)


def test_receipt_stamped_echoes_place_the_step_at_their_own_time():
    """PX4's ATTITUDE_TARGET comes only when its set-point changes and carries the time it
    took the set-point: the step is there, not halfway back to the previous echo 20 ms
    earlier; and its (possibly old) stamp does not move the session's clock."""
    config = SessionConfig.from_schema(("roll",), 10.0, SCHEMA, echo_stamp="receipt")
    session = GroundSession(config, NATIVE.select(("roll",)), DEFAULT_GAINS, START_MS, BASE)
    session.on_attitude_target(START_MS - 20, 0.0, 0.0, BASE.yaw_rad, 0.5)
    session.on_attitude(START_MS + 4, 0.0, 0.0, BASE.yaw_rad)          # the first step is sent
    assert session.echo_waits() == [("roll", 1)]
    step = session.target().roll_rad
    session.on_attitude_target(START_MS + 7, step, 0.0, BASE.yaw_rad, 0.5)
    assert session.windows == [] and session._axes["roll"].step_ms == START_MS + 7
    session.on_attitude_target(START_MS - 5_000, 0.0, 0.0, BASE.yaw_rad, 0.5)   # a stale stamp
    assert session.fault is None and session.now_ms == START_MS + 4


def test_phases_put_altitude_on_its_own():
    assert phases(("roll", "altitude", "yaw")) == [("roll", "yaw"), ("altitude",)]
    assert phases(("altitude",)) == [("altitude",)]
    with pytest.raises(ValueError, match="phase of its own"):
        make_session(axes=("roll", "altitude"))


def test_a_map_flies_its_attitude_axes_in_the_phases_it_groups():
    groups = (("roll", "pitch"), ("yaw",))
    assert phases(("roll", "pitch", "yaw", "altitude"), groups) == [("roll", "pitch"), ("yaw",), ("altitude",)]
    assert phases(("yaw",), groups) == [("yaw",)]
    assert phases(("pitch", "yaw"), groups) == [("pitch",), ("yaw",)]
    assert phases(("roll", "yaw"), (("yaw",),)) == [("roll", "yaw")]       # ungrouped: with the first
    assert load_map("px4_rate").phases == groups
    assert load_map("px4_rate").select(("roll", "yaw")).phases == groups
    assert NATIVE.phases is None
    axes = {a: {"params": [f"{a}P", f"{a}I", f"{a}D"], "bounds": [[1, 2]] * 3}
            for a in ("roll", "yaw", "altitude")}
    assert parse_map({"phases": [["yaw"], ["roll"]], "axes": axes}).phases == (("yaw",), ("roll",))
    for bad, words in (([["roll"], ["roll"]], "one phase only"), ([["altitude"]], "attitude axes"),
                       ([["pitch"]], "attitude axes"), ([[]], "non-empty"), ("roll", "non-empty")):
        with pytest.raises(MapError, match=words):
            parse_map({"phases": bad, "axes": axes})


def test_the_px4_map_says_what_it_tunes_and_how():
    px4 = load_map("px4_rate")
    assert (px4.autopilot, px4.excitation, px4.default_axes) == ("px4", "attitude", ("roll", "pitch", "yaw"))
    assert NATIVE.autopilot == "native" and NATIVE.excitation == "attitude"
    axes = {"roll": {"params": ["A", "B", "C"], "bounds": [[1, 2]] * 3}}
    with pytest.raises(MapError, match="excitation"):
        parse_map({"excitation": "wiggle", "axes": axes})
    with pytest.raises(MapError, match="autopilot"):
        parse_map({"autopilot": "ardupilot", "axes": axes})
    with pytest.raises(MapError, match="default_axes"):
        parse_map({"default_axes": ["yaw"], "axes": axes})


def test_the_tuner_listens_as_qgroundcontrol_does_by_default():
    """Issue 19: PX4 binds its GCS link to its first partner, so the default is to listen
    where it sends (udpin), as QGroundControl does; the map gives the default axes."""
    import argparse

    from autopilot.tuning import ground_cli
    parser = argparse.ArgumentParser()
    ground_cli.add_arguments(parser)
    args = parser.parse_args(["--out", "x", "--map", "px4_rate"])
    assert args.connect == "udpin:0.0.0.0:14550"
    assert ground_cli._axes(args, load_map("px4_rate")) == ("roll", "pitch", "yaw")
    assert ground_cli._axes(args, NATIVE) == ("roll", "pitch", "yaw", "altitude")


def test_the_session_ends_on_gains_that_were_good_for_several_windows_not_one_lucky_one():
    """On PX4 SIH one window's J varies by ~25 % at fixed gains; the single cheapest window
    was a lucky one (its gains flew worse than the defaults). The gains to end on are those
    with the lowest median over 3 consecutive windows."""
    session = make_session(axes=("roll",))
    state = session._axes["roll"]
    costs = (0.010, 0.005, 0.011, 0.0072, 0.0070, 0.0071)
    state.flown = [((1.0 + k, 0.2, 0.15), c) for k, c in enumerate(costs)]
    assert session.best_gains()["roll"] == (5.0, 0.2, 0.15)       # not 2.0 (the 0.005)
    assert session.summary()["roll"]["best_cost"] == pytest.approx(0.0071)
