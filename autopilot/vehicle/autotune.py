"""SMESC in flight: excitation, cost windows, safety envelope, gains through the param store.

Pure (no I/O): the flight stack calls :meth:`SmescAutotune.excite` and
:meth:`SmescAutotune.observe` once per control step with simulated time. It sits beside the
PID: it reads the loops' status records, adds a documented excitation to the
set-points, and writes gains only through the param store, so every adapted gain is a live
param the GCS sees change, and switching the tuner off leaves the PIDs untouched.

The schedule (every axis has its own clock; all enabled axes run in parallel)::

    roll      |step      |step      |step      |step  ...   window T = SMESC_WIN_T
    pitch          |step      |step      |step         ...   (offset T/2)
    yaw         |step                |step             ...   SMESC_WIN_YAW (offset T/4)
    altitude          |step                |step       ...   SMESC_WIN_ALT (offset 5T/4)

* **Every window is a step response, and every window is measured.** An axis's set-point
  sits at +A/2 in its even windows and −A/2 in its odd ones, so each window opens with one
  step of size A and holds it to the window's end. The gains the tuner hands back take
  effect at that step (the PIDs are bumpless), so the window that follows measures them —
  there is no separate settle window. Only an axis's first window (a half step from the
  un-excited set-point) and the window after a pause are warm-ups.
* **Altitude climbs and returns** (SMESC_ALT_SHAPE = 1, the default). Its window opens with
  a climb of A from the held altitude, scored for the window's first half; the set-point
  then ramps back (its climb rate fed forward) and rests before the next climb. The
  altitude loop is acceleration-limited, so the gains a window prefers depend on its step:
  the climb is as large as the climbs the gains are for (4 m; docs/smesc.md), and a ramp
  descent is one a vehicle short of thrust can still brake. The first climb starts from
  hover and is measured.
* **No step lands in another axis's tail.** A window's cost extrapolates its last quarter
  (the tail) over the rest of a 10 s step, about 36 times its weight (roll/pitch), so a
  transient there that another axis caused is the window's noise. Roll steps at 0 and
  pitch at T/2 (never together: they cross-couple through the Euler kinematics and the
  shared motors), so their tails are [3T/4, T) and [T/4, T/2); yaw steps with them, at 0
  and T/2 alternately (1.5 s windows), and altitude's climbs, the starts and the ends of
  its return ramps all fall on roll or pitch steps. Yaw stays 0.5 s or more from a climb
  (a climb takes the collective near its limits and leaves yaw no headroom). Measured on
  the sensor loop at PSO's gains: with yaw at T/4 (its steps at the start of the roll and
  pitch tails) and the ramp ending at T/4, roll's ln J noise was 0.36, pitch's 0.37;
  docs/smesc.md.
* **The cost predicts the evaluation cost.** J is the normalized ISE of eq. (15) over the
  whole window, from the step to the next one, so what a gain set does after the rise —
  overshoot, the slow integral tail — is in its cost. Windows are long enough for that
  (an attitude loop settles in well under SMESC_WIN_T; altitude gets longer windows), and
  the error is divided by A, so J is dimensionless.
* **Saturation is part of the response.** A high-gain loop saturates the motors for a few
  tens of milliseconds at each step, exactly as it does in the step it is judged on, so
  such windows count. A window saturated for more than half its steps has no authority
  left to measure anything: it is discarded and adaptation pauses (docs/smesc.md).
* **Pauses.** A window in which the vehicle was disarmed, landed, below the tuning altitude
  or in a failsafe is discarded, and so is the next (the state it starts from is not a
  step response of these gains).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from autopilot.core.control import FlightController, FlightSetpoint, wrap_pi
from autopilot.core.smesc import SmescAxis, SmescConfig
from params.names import ALT_ACC_MAX, GAIN_PARAMS
from simlink.contract.airframe import NOMINAL
from simlink.contract.px4 import SEV_NOTICE, SEV_WARNING

AXIS_BITS = {"roll": 1, "pitch": 2, "yaw": 4, "altitude": 8}
TELEMETRY_PREFIX = {"roll": "SM_R", "pitch": "SM_P", "yaw": "SM_Y", "altitude": "SM_A"}
SATURATION_FRACTION_MAX = 0.5   # a window saturated longer than this measures nothing
EXCURSION_MAX = 0.25            # overshoot beyond the set-point, or a run-away, in steps A
COST_HORIZON_S = 10.0           # the step response a window's cost predicts (paper-step: 10 s)
TAIL_FRACTION = 0.25            # the last quarter of a window estimates the settled error
LAW_BY_PARAM = {0: "classic", 1: "paper-eq20"}
PROGRESS_UNKNOWN = 255          # COMMAND_ACK.progress when there is no update cap
# when each axis first steps, in roll/pitch windows (SMESC_WIN_T) after the session start:
# with the default windows (1 s roll/pitch, 1.5 s yaw, 6 s altitude) every step, climb and
# ramp start/end falls on a roll or pitch step, never in a roll/pitch window's tail (its
# last quarter, which the cost extrapolates), roll and pitch never step together, and yaw
# steps at least 0.5 s from a climb (which takes the collective near its limits)
STEP_OFFSETS = {"roll": 0.0, "pitch": 0.5, "yaw": 0.0, "altitude": 1.0}
CLIMB_SCORED = 0.5              # a climb window: the climb held and scored for this fraction,
CLIMB_REST = 1 / 12             # then the ramp back, ending this fraction before the next climb
#                                 (0.5 s of 6 s: the ramp ends on a pitch step)
RAMP_TICK_US = 20_000           # the return ramp's staircase tick (50 Hz)
WINDOW_PARAMS = {"roll": "SMESC_WIN_T", "pitch": "SMESC_WIN_T", "yaw": "SMESC_WIN_YAW",
                 "altitude": "SMESC_WIN_ALT"}


def predicted_step_cost(sum_sq: float, duration_s: float, tail_sum_sq: float,
                        tail_s: float) -> float:
    """The normalized ISE (eq. 15) of a step held for ``COST_HORIZON_S``, predicted from
    one window: the window's ∫(e/A)² dt (``sum_sq`` over ``duration_s``), plus its tail's
    mean (e/A)² (``tail_sum_sq`` over ``tail_s``) for the rest of the horizon, all over
    the horizon. NaN when the window or its tail is empty.

    A loop that has settled by the window's end adds only its noise floor; one that is
    still ringing or creeping back on a slow integral mode pays for it as if it kept
    on for the horizon — the way a 10 s step response (paper-step) pays for it. Without
    the tail, a lightly damped loop whose oscillation period is near the window length
    can look as good as a well-damped one (measured: yaw with ζ ≈ 0.14 scored like
    PSO's gains in 1 s windows, and was 3.9x worse on paper-step-nodist).

    Pure: the onboard session (:class:`SmescAutotune`) and the ground-side tuner
    (:mod:`autopilot.ground_tuner`) score their windows with it.
    """
    if duration_s <= 0.0 or tail_s <= 0.0:
        return math.nan
    rest_s = max(COST_HORIZON_S - duration_s, 0.0)
    return (sum_sq + rest_s * tail_sum_sq / tail_s) / max(COST_HORIZON_S, duration_s)


def excursion(error: float, direction: float) -> bool:
    """The excursion guard's test on one normalized error sample (e / A): the response has
    overshot its set-point by more than ``EXCURSION_MAX`` steps (``direction`` is the sign
    of the error at the window's step) or runs away from it."""
    return error * direction < -EXCURSION_MAX or abs(error) > 1.0 + EXCURSION_MAX


def span_bounds(value: float, lower: float, upper: float, span: float) -> tuple[float, float]:
    """The bounds a tuned gain ``value`` moves in: [value / span, value · span] inside the
    hard [lower, upper], and always containing ``value`` itself."""
    lo = max(value / span, lower)
    hi = min(value * span, upper)
    return min(lo, value), max(hi, value)


@dataclass
class AxisRecord:
    """What an axis did during the session (for metrics.json and plots)."""

    gains_initial: tuple[float, float, float]
    cost_history: list[float] = field(default_factory=list)
    time_history_s: list[float] = field(default_factory=list)
    g_history: list[float] = field(default_factory=list)
    s_history: list[float] = field(default_factory=list)
    gains_history: list[tuple[float, float, float]] = field(default_factory=list)
    reverts: int = 0
    discarded: int = 0


@dataclass(frozen=True)
class TelemetryValue:
    """One NAMED_VALUE_FLOAT for the links (name ≤ 10 chars)."""

    t_us: int
    name: str
    value: float


class _AxisClock:
    """One axis's windows: its step times, the running integral, the pause state.

    ``shape`` is how the set-point moves in a window (in units of the step A):

    * ``"square"`` — +1/2 in even windows, −1/2 in odd ones: every window is a step of A
      and the whole window is scored;
    * ``"climb"`` — a step of +A from the base at the window's start, held for the scored
      first ``CLIMB_SCORED`` of the window, then a ramp back to the base that ends
      ``CLIMB_REST`` before the next climb (the altitude excitation, SMESC_ALT_SHAPE = 1:
      a climb is braked by gravity, a ramp descent needs little braking, so steps as
      large as a real climb are safe even for a vehicle that cannot stop a fast descent).
    """

    __slots__ = ("axis", "first_us", "period_us", "shape", "score_us", "index", "next_us",
                 "score_end_us", "tail_us", "sum_sq", "duration_s", "tail_sum_sq", "tail_s",
                 "collective_s", "steps", "saturated_steps", "paused", "skip", "direction",
                 "tripped")

    def __init__(self, axis: str, first_us: int, period_us: int, shape: str = "square"):
        self.axis = axis
        self.first_us = first_us        # the axis's first step
        self.period_us = period_us
        self.shape = shape
        # the part of each window that is scored, from its step
        self.score_us = period_us if shape == "square" else int(CLIMB_SCORED * period_us)
        self.index = -1                 # window index (−1: before the first step)
        self.next_us = first_us         # the next step (window boundary)
        self.score_end_us = first_us    # the end of the window's scored part
        self.tail_us = first_us         # where the window's tail starts
        # windows still to skip (warm-up): a square wave's first window is a half step; a
        # climb starts from the base, where the vehicle hovers on the gains it measures
        self.skip = 1 if shape == "square" else 0
        self.reset()

    def reset(self) -> None:
        self.sum_sq = 0.0
        self.duration_s = 0.0
        self.tail_sum_sq = 0.0
        self.tail_s = 0.0
        self.collective_s = 0.0         # ∫ collective motor command dt (altitude only)
        self.direction = 0.0            # sign of the error at the window's step
        self.tripped = False            # the excursion guard fired in this window
        self.steps = 0
        self.saturated_steps = 0
        self.paused = False

    def level(self, t_us: int) -> tuple[float, float, float, float]:
        """The excitation at ``t_us`` in units of A, its rate (A per second: the velocity
        feed-forward of a ramp), and the interval ``[since, until)`` of simulated time
        around ``t_us`` in which both hold (0 before the first step)."""
        first, period = self.first_us, self.period_us
        if t_us < first:
            return 0.0, 0.0, -math.inf, first
        index = (t_us - first) // period
        start = first + index * period
        if self.shape == "square":
            return (-0.5 if index % 2 else 0.5), 0.0, start, start + period
        into = t_us - start
        ramp_from = self.score_us
        ramp_to = period - int(CLIMB_REST * period)
        if into < ramp_from:
            return 1.0, 0.0, start, start + ramp_from
        if into >= ramp_to:
            return 0.0, 0.0, start + ramp_to, start + period
        # the return: a linear ramp (its speed is the lowest that covers A in the time, and
        # a sudden loss of thrust during it costs the least height: a vehicle made 50 %
        # heavier at any of 16 phases of a 4 m climb's 6 s cycle stays above 2.91 m, 2.90 m
        # with the old ±0.75 m steps, tools/mass_jump_phases.py; a smoothstep's faster
        # middle went down to 2.58 m), as a staircase of
        # RAMP_TICK_US (the set-point is constant between ticks, so the session's
        # excitation is computed once per tick, not per step), with its velocity as
        # feed-forward (the altitude loop's D term acts on v − v_sp: it does not brake
        # against the ramp)
        ramp_us = ramp_to - ramp_from
        tick = (into - ramp_from) // RAMP_TICK_US
        since = start + ramp_from + tick * RAMP_TICK_US
        x = min(1.0, (tick + 1) * RAMP_TICK_US / ramp_us)
        level = 1.0 - x
        rate = -1e6 / ramp_us if x < 1.0 else 0.0
        return level, rate, since, min(since + RAMP_TICK_US, start + ramp_to)

    def cost(self) -> float:
        """The window's predicted step cost (:func:`predicted_step_cost`)."""
        return predicted_step_cost(self.sum_sq, self.duration_s, self.tail_sum_sq, self.tail_s)


class SmescAutotune:
    """One adaptation session over the axes of ``SMESC_AXES``."""

    def __init__(self, store, start_us: int, report=None):
        self.store = store
        self.report = report or (lambda severity, text: None)
        values = store.values()
        window_att_us = int(round(values["SMESC_WIN_T"] * 1e6))
        self.max_updates = int(values["SMESC_N_UPD"])      # 0: no cap
        self.amplitude = {"roll": math.radians(values["SMESC_EXC_ATT"]),
                          "pitch": math.radians(values["SMESC_EXC_ATT"]),
                          "yaw": math.radians(values["SMESC_EXC_YAW"]),
                          "altitude": values["SMESC_EXC_ALT"]}
        law = LAW_BY_PARAM[int(values["SMESC_LAW"])]
        span = values["SMESC_SPAN"]
        mask = int(values["SMESC_AXES"])
        self.axes: dict[str, SmescAxis] = {}
        self.records: dict[str, AxisRecord] = {}
        self._clocks: list[_AxisClock] = []
        for axis, names in GAIN_PARAMS.items():
            if not mask & AXIS_BITS[axis]:
                continue
            config = SmescConfig(gain_k=values["SMESC_K"], beta=values["SMESC_BETA"],
                                 rho=values["SMESC_RHO"], boundary_eps=values["SMESC_EPS"],
                                 law=law, divergence_ratio=values["SMESC_DIV_RAT"])
            initial, lower, upper = [], [], []
            for name in names:
                defn = store.schema[name]
                value = max(float(values[name]), float(defn.increment))   # log needs > 0
                lo, hi = span_bounds(value, max(float(defn.min), float(defn.increment) * 0.1),
                                     float(defn.max), span)
                initial.append(value)
                lower.append(lo)
                upper.append(hi)
            self.axes[axis] = SmescAxis(config, tuple(initial), tuple(lower), tuple(upper))
            self.records[axis] = AxisRecord(tuple(float(values[n]) for n in names))
            period = int(round(values[WINDOW_PARAMS[axis]] * 1e6))
            offset = int(round(STEP_OFFSETS[axis] * window_att_us))
            shape = ("climb" if axis == "altitude" and int(values["SMESC_ALT_SHAPE"]) == 1
                     else "square")
            self._clocks.append(_AxisClock(axis, start_us + offset, period, shape))
        self.start_us = start_us
        self._altitude_amplitude = self.amplitude["altitude"]     # SMESC_EXC_ALT
        self._altitude_scale = 1.0
        self._gravity = NOMINAL.gravity_m_s2     # the airframe the controller assumes
        self._acc_max = float(values[ALT_ACC_MAX])
        self.telemetry: list[TelemetryValue] = []
        # (set-point, signs, excited set-point, since, until) of the last step: the signs hold
        # for t in [since, until)
        self._excited: tuple | None = None
        self.finished = False
        self.updates = 0                     # gain updates, all axes together

    # -- queries ----------------------------------------------------------------------
    @property
    def progress_pct(self) -> int:
        """Percent of the update cap done by the slowest axis; 255 (unknown) without a cap."""
        if self.max_updates <= 0:
            return PROGRESS_UNKNOWN
        done = min((smesc.updates for smesc in self.axes.values()), default=0)
        return min(100, int(100 * done / self.max_updates))

    def best_gains(self) -> dict[str, tuple[float, ...]]:
        return {axis: smesc.best_gains for axis, smesc in self.axes.items()}

    # -- the step ---------------------------------------------------------------------
    def excite(self, t_us: int, sp: FlightSetpoint) -> FlightSetpoint:
        """The set-point with each axis's excitation (±A/2, flipping at its window starts).

        Each window opens with one step of size A and holds it to its end, so each window is
        a small step response. Zero mean: the tilt excitation does not make the vehicle run
        away sideways in attitude mode.
        """
        if self.finished or t_us < self.start_us:
            return sp
        cached = self._excited
        if cached is not None and cached[0] is sp and cached[3] <= t_us < cached[4]:
            return cached[2]        # same set-point, inside the same level interval of every axis
        signs, since_us, until_us = self._levels(t_us)
        if cached is not None and cached[0] is sp and cached[1] == signs:
            # same set-point, same levels: the same (frozen) result
            self._excited = (sp, signs, cached[2], since_us, until_us)
            return cached[2]
        offset = {clock.axis: level * self.amplitude[clock.axis]
                  for clock, (level, _) in zip(self._clocks, signs)}
        climb_rate = sum(rate * self.amplitude[clock.axis]
                         for clock, (_, rate) in zip(self._clocks, signs) if clock.axis == "altitude")
        # only the references move (and a return ramp's climb rate is fed forward): every
        # other field (thrust, the horizontal set-points) is kept
        excited = replace(sp, roll_rad=sp.roll_rad + offset.get("roll", 0.0),
                          pitch_rad=sp.pitch_rad + offset.get("pitch", 0.0),
                          yaw_rad=wrap_pi(sp.yaw_rad + offset.get("yaw", 0.0)),
                          altitude_m=sp.altitude_m + offset.get("altitude", 0.0),
                          up_m_s=sp.up_m_s + climb_rate)
        self._excited = (sp, signs, excited, since_us, until_us)
        return excited

    def _levels(self, t_us: int) -> tuple[tuple[float, ...], float, float]:
        """Every axis's :meth:`_AxisClock.level` at ``t_us``, and the interval of simulated
        time ``[since, until)`` around ``t_us`` in which none of them changes:
        :meth:`excite` computes the excitation once per interval instead of once per step."""
        levels = []
        since, until = -math.inf, math.inf
        for clock in self._clocks:
            level, rate, lo, hi = clock.level(t_us)
            levels.append((level, rate))
            since = lo if lo > since else since
            until = hi if hi < until else until
        return tuple(levels), since, until

    def observe(self, t_us: int, dt_s: float, controller: FlightController, active: bool,
                collective: float = math.nan) -> None:
        """Account this step's tracking errors; update an axis's gains at its window's end.

        ``collective`` is the mean motor command of the step (0..1): over an altitude window,
        which starts and ends at rest, its mean is the hover collective, hence the vehicle's
        thrust-to-weight ratio, which bounds the altitude excitation (see
        :meth:`_rescale_altitude`).
        """
        if self.finished or t_us < self.start_us:
            return
        mixer = None
        for clock in self._clocks:
            if t_us >= clock.next_us:
                self._close_window(clock, t_us)
                if self.finished:
                    return
            if clock.index < 0:
                continue
            if not active:
                clock.paused = True
                continue
            if mixer is None:
                mixer = controller.mixer.status
            axis = clock.axis
            if axis == "roll" or axis == "pitch":
                saturated = mixer.roll_pitch_limited
            elif axis == "yaw":
                saturated = mixer.yaw_limited
            else:
                saturated = mixer.thrust_limited_high or mixer.thrust_limited_low
            error = controller.axis_error(axis) / self.amplitude[axis]
            if t_us >= clock.score_end_us:
                # a climb's return: not scored, and guarded against a run-away only (the
                # set-point ramps down past a vehicle still above it, which is no overshoot)
                if not clock.tripped and abs(error) > 1.0 + EXCURSION_MAX:
                    self._excursion(clock, t_us)
                continue
            if clock.direction == 0.0:
                clock.direction = 1.0 if error >= 0.0 else -1.0
            elif not clock.tripped and excursion(error, clock.direction):
                self._excursion(clock, t_us)
            sq = error * error * dt_s
            clock.sum_sq += sq
            clock.duration_s += dt_s
            if t_us >= clock.tail_us:
                clock.tail_sum_sq += sq
                clock.tail_s += dt_s
            clock.steps += 1
            clock.saturated_steps += saturated
            if axis == "altitude":
                clock.collective_s += collective * dt_s

    def _close_window(self, clock: _AxisClock, t_us: int) -> None:
        """The window ends at the axis's next step: score it, hand back the next gains."""
        measured = clock.index >= 0
        clock.index = (t_us - clock.first_us) // clock.period_us
        clock.next_us = clock.first_us + (clock.index + 1) * clock.period_us
        clock.score_end_us = clock.next_us - clock.period_us + clock.score_us
        clock.tail_us = clock.score_end_us - int(TAIL_FRACTION * clock.score_us)
        axis = clock.axis
        record = self.records[axis]
        if not measured:
            clock.reset()
            return
        if axis == "altitude" and not clock.paused and self._rescale_altitude(clock):
            clock.skip = 1                   # this window and the next had the old amplitude
            clock.reset()
            return
        if clock.tripped:
            clock.skip = 1                   # the excursion guard fired: discard, warm up
            clock.reset()
            record.discarded += 1
            return
        if clock.paused:
            clock.skip = 1                   # the next window starts from a paused state
            clock.reset()
            record.discarded += 1
            return
        if clock.skip:
            clock.skip -= 1
            clock.reset()
            return
        if clock.steps == 0 or clock.saturated_steps > SATURATION_FRACTION_MAX * clock.steps:
            record.discarded += 1
            clock.reset()
            return
        cost = clock.cost()
        clock.reset()
        smesc = self.axes[axis]
        gains = smesc.update(cost)
        step = smesc.last
        record.cost_history.append(cost)
        record.time_history_s.append(t_us * 1e-6)
        record.g_history.append(step.g)
        record.s_history.append(step.s)
        record.gains_history.append(tuple(gains))
        if step.reverted:
            record.reverts += 1
            self.report(SEV_WARNING, f"SMESC {axis}: cost {cost:.3g} diverged, best gains restored")
        prefix = TELEMETRY_PREFIX[axis]
        self.telemetry += [TelemetryValue(t_us, f"{prefix}_J", cost),
                           TelemetryValue(t_us, f"{prefix}_G", math.exp(step.g)),
                           TelemetryValue(t_us, f"{prefix}_S", step.s)]
        self.updates += 1
        self._write_gains(dict(zip(GAIN_PARAMS[axis], gains)))
        if self.max_updates > 0 and all(s.updates >= self.max_updates for s in self.axes.values()):
            self.finish()

    def _excursion(self, clock: _AxisClock, t_us: int) -> None:
        """The excursion guard: a response that overshoots its set-point by more than
        EXCURSION_MAX steps, or runs away from it, is not waited for: the axis goes back to
        its best gains at once (a window's cost would come too late to keep the vehicle in
        its envelope), the window is discarded and the next is a warm-up."""
        clock.tripped = True
        axis = clock.axis
        smesc = self.axes[axis]
        gains = smesc.revert()
        self.records[axis].reverts += 1
        self._write_gains(dict(zip(GAIN_PARAMS[axis], gains)))
        self.report(SEV_WARNING, f"SMESC {axis}: excursion beyond {EXCURSION_MAX:g} step, best gains restored")

    def _rescale_altitude(self, clock: _AxisClock) -> bool:
        """Bound the altitude excitation by the braking the vehicle has; True if it changed.

        The loop may command ALT_ACC_MAX downwards, but upwards it gets only g·(T/W − 1),
        with T/W = 1 / hover collective measured over the window (it starts and ends at
        rest). A square wave's down step is safe only if the vehicle can stop the descent
        it starts: its stopping distance goes with v²/a, so the step is scaled by
        (g·(T/W − 1) / ALT_ACC_MAX)² (one 50 % heavier, T/W ≈ 1.3, gets a sixth of it).
        A climb returns on a ramp whose speed goes with the climb A: scaled by the ratio
        itself, the stopping distance at the ramp's end (∝ A²/braking) shrinks with the
        braking. Capped at 1 and quantized to tenths; the nominal vehicle (T/W ≈ 2) keeps
        SMESC_EXC_ALT. A change restarts the axis's ramp and best-gains memory: those costs
        were measured on another vehicle or another step size.
        """
        if clock.duration_s <= 0.0 or not clock.collective_s > 0.0:
            return False
        hover = clock.collective_s / clock.duration_s
        braking = self._gravity * (1.0 / hover - 1.0)
        ratio = max(braking, 0.0) / self._acc_max
        if clock.shape == "square":
            ratio *= ratio
        scale = max(0.1, math.floor(min(1.0, ratio) * 10.0 + 1e-9) / 10.0)
        if scale == self._altitude_scale:
            return False
        self._altitude_scale = scale
        self.amplitude["altitude"] = self._altitude_amplitude * scale
        self._excited = None
        self.axes["altitude"].rebase()
        self.report(SEV_NOTICE, f"SMESC altitude: excitation {self.amplitude['altitude']:.2f} m "
                       f"(thrust-to-weight {1.0 / hover:.2f})")
        return True

    def _write_gains(self, values: dict[str, float]) -> None:
        for name, value in values.items():
            defn = self.store.schema[name]
            value = min(max(value, float(defn.min)), float(defn.max))
            self.store.set(name, value)

    def finish(self) -> None:
        """End the session on the best gains seen (they become the live params)."""
        if self.finished:
            return
        self.finished = True
        best = {}
        for axis, gains in self.best_gains().items():
            best.update(zip(GAIN_PARAMS[axis], gains))
        self._write_gains(best)
        self.report(SEV_NOTICE, f"SMESC done after {self.updates} updates: best gains applied")

    def summary(self) -> dict:
        """The ``smesc`` object of metrics.json (non-finite numbers become None: strict JSON)."""
        def clean(values):
            return [v if math.isfinite(v) else None for v in values]

        out = {}
        for axis, record in self.records.items():
            out[axis] = {
                "gains_initial": list(record.gains_initial),
                "gains_final": [float(self.store.get(n)) for n in GAIN_PARAMS[axis]],
                "cost_history": clean(record.cost_history),
                "time_s": record.time_history_s,
                "g_history": clean([math.exp(g) if math.isfinite(g) else math.nan
                                    for g in record.g_history]),
                "s_history": clean(record.s_history),
                "gains_history": [list(g) for g in record.gains_history],
                "best_cost": self.axes[axis].best_cost if math.isfinite(self.axes[axis].best_cost) else None,
                "reverts": record.reverts,
                "discarded_windows": record.discarded,
            }
        return out
