"""The ground tuner's session (``quad-tune smesc --connect``), pure: no I/O, no clock.

The onboard session (:mod:`autopilot.vehicle.autotune`), moved to the ground: the same SMESC
law (:class:`autopilot.core.smesc.SmescAxis`, the K, β, ρ of params/smesc.yaml), the same
staggered step offsets (``STEP_OFFSETS``), the same cost (the normalized ISE of a step response
with its tail extrapolated to 10 s, :func:`autopilot.vehicle.autotune.predicted_step_cost`), the
same excursion guard and warm-up windows. It is fed the vehicle's telemetry (each sample placed
by its ``time_boot_ms``: vehicle time) and says what to command and which gains to write.

What it excites (docs/ground_tuner.md, "Excitation"):

* **attitude steps** (``excitation="attitude"``): ±A/2 square waves of roll, pitch and yaw
  angle, the error from ATTITUDE's angles; for a map of attitude PIDs (``native``);
* **body-rate steps** (``excitation="rate"``): ±R/2 square waves of the body rates (the
  SET_ATTITUDE_TARGET of PX4's rate mode: attitude ignored), the error from ATTITUDE's body
  rates; for a map of rate-loop gains (PX4's MC_*RATE_P/I/D). No attitude is held meanwhile:
  each window's rate is chosen so that the angle swings between the turning points of a
  triangle centred on the start (the first window is half as long), and what the last window
  left off is corrected by half in the next one; an axis not tuned is levelled by a slow P on
  its angle;
* **altitude steps** (a phase of their own): ±A/2 of altitude, flown by the vehicle's own
  altitude loop through position set-points (the error from LOCAL_POSITION_NED).

Where each step happened, in vehicle time: an attitude step where the vehicle's ATTITUDE_TARGET
first echoes it (PX4 stamps it with the time it took the set-point, ``echo_stamp="receipt"``;
a vehicle that samples its set-point into the stream, as ours, puts the step between the echo
and the sample before it, ``"sample"``); a rate or altitude step, whose set-point no standard
stream echoes, at the vehicle time it was sent (the newest telemetry stamp then) plus
``step_latency_ms``.

Gains whose value on the vehicle is zero (PX4 ships MC_YAWRATE_D = 0 and MPC_Z_VEL_D_ACC = 0)
are **held at zero**: SMESC adapts log-gains, which cannot leave zero, and a zero D is the
vendor's choice, not a starting point; the axis is tuned on its other gains.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from dataclasses import dataclass, field

from autopilot.core.control import AXES, wrap_pi
from autopilot.core.smesc import SmescAxis, SmescConfig
from autopilot.tuning.tuning_map import TuningMap
from autopilot.vehicle.autotune import (
    EXCURSION_MAX,
    STEP_OFFSETS,
    TAIL_FRACTION,
    WINDOW_PARAMS,
    predicted_step_cost,
    span_bounds,
)
from params.schema import ParamSchema

EXCITATIONS = ("attitude", "rate")
ECHO_STAMPS = ("sample", "receipt")
ATTITUDE_AXES = ("roll", "pitch", "yaw")
CLOSE_LEAD_MS = 60             # time to write and verify the gains before the next step
STEP_LATE_MS = 60              # a step this late (gains not yet verified) is skipped
ECHO_TOLERANCE = 0.1           # echo matches the new target within this fraction of the step
TILT_MAX_DEG = 20.0            # envelope: |roll|, |pitch| from ATTITUDE
ALTITUDE_BAND_M = 2.0          # envelope: altitude within this of the session's start
# Altitude flies the square wave of ±A/2 steps on the ground too, not the onboard session's
# climb-and-return (SMESC_ALT_SHAPE): a return ramp needs a climb-rate feed-forward that
# the standard position target of another autopilot may not honour. So the steps stay the
# 1.5 m in 3 s windows that keep a vehicle inside the envelope above (docs/ground_tuner.md).
ALTITUDE_STEP_M = 1.5
ALTITUDE_WINDOW_S = 3.0
# body-rate steps: the rate loop settles in ~0.15 s (PX4's defaults), so half-second windows
# score it with twice the updates of the attitude windows; ±20 °/s swings the angle ±5° (yaw:
# a slower loop on rotor drag, ±10 °/s for 1 s)
RATE_WINDOW_S = {"roll": 0.5, "pitch": 0.5, "yaw": 1.0}
RATE_STEP_DEG_S = {"roll": 40.0, "pitch": 40.0, "yaw": 20.0}
RATE_CORRECTION_GAIN = 0.5     # of the angle a rate window left off its turning point
RATE_CORRECTION_MAX = 0.25     # of the step size
LEVEL_GAIN_S = 2.0             # rad/s per rad: an untuned axis held level in rate mode
# The excursion guard reverts to the best gains when a window overshoots by more than
# EXCURSION_MAX steps (as onboard) and by more than the best gains' own excursion plus this
# margin: PX4's default yaw overshoots a 10° step by 19-35 % on SIH (window to window), so a
# fixed 25 % discarded nearly every yaw window and the axis was never tuned
EXCURSION_MARGIN = 0.15
# The gains a session ends on are chosen on the median cost of SMOOTH_WINDOWS consecutive
# scored windows (the gains move by at most K per update, so neighbours fly nearly the same
# gains), not on one window's: on PX4 SIH one window's J varies by ~25 % at fixed gains, and the
# single cheapest window was a lucky one (its gains flew worse than the defaults, measured)
SMOOTH_WINDOWS = 3
SATURATION_FRACTION_MAX = 0.5  # as onboard (autotune.SATURATION_FRACTION_MAX)
THRUST_LIMIT = 0.01            # ATTITUDE_TARGET.thrust within this of 0 or 1: saturated


@dataclass(frozen=True)
class SessionConfig:
    """What the session flies; defaults from params/smesc.yaml (the onboard session's)."""

    axes: tuple[str, ...]
    duration_s: float
    window_s: dict[str, float]
    amplitude: dict[str, float]          # step sizes: rad or rad/s (roll, pitch, yaw), m
    smesc: SmescConfig
    span: float
    tilt_max_rad: float = math.radians(TILT_MAX_DEG)
    altitude_band_m: float = ALTITUDE_BAND_M
    excitation: str = "attitude"
    echo_stamp: str = "sample"
    step_latency_ms: float = 0.0

    def __post_init__(self):
        if self.excitation not in EXCITATIONS:
            raise ValueError(f"excitation must be one of {EXCITATIONS}, got {self.excitation!r}")
        if self.echo_stamp not in ECHO_STAMPS:
            raise ValueError(f"echo_stamp must be one of {ECHO_STAMPS}, got {self.echo_stamp!r}")

    @classmethod
    def from_schema(cls, axes, duration_s: float, schema: ParamSchema | None = None,
                    tilt_max_deg: float = TILT_MAX_DEG, altitude_band_m: float = ALTITUDE_BAND_M,
                    excitation: str = "attitude", echo_stamp: str = "sample",
                    step_latency_ms: float = 0.0) -> SessionConfig:
        values = {d.name: float(d.default) for d in (schema or ParamSchema.load())}
        smesc = SmescConfig(gain_k=values["SMESC_K"], beta=values["SMESC_BETA"],
                            rho=values["SMESC_RHO"], boundary_eps=values["SMESC_EPS"],
                            divergence_ratio=values["SMESC_DIV_RAT"])
        if excitation == "rate":
            window = dict(RATE_WINDOW_S)
            amplitude = {a: math.radians(v) for a, v in RATE_STEP_DEG_S.items()}
        else:
            window = {axis: values[WINDOW_PARAMS[axis]] for axis in ATTITUDE_AXES}
            amplitude = {"roll": math.radians(values["SMESC_EXC_ATT"]),
                         "pitch": math.radians(values["SMESC_EXC_ATT"]),
                         "yaw": math.radians(values["SMESC_EXC_YAW"])}
        window["altitude"] = ALTITUDE_WINDOW_S
        amplitude["altitude"] = ALTITUDE_STEP_M
        return cls(tuple(axes), float(duration_s), window, amplitude, smesc,
                   values["SMESC_SPAN"], math.radians(tilt_max_deg), float(altitude_band_m),
                   excitation, echo_stamp, float(step_latency_ms))

    @property
    def rate_steps(self) -> bool:
        """The attitude axes are excited by body-rate steps (never in the altitude phase)."""
        return self.excitation == "rate" and "altitude" not in self.axes


@dataclass(frozen=True)
class Target:
    """The set-point the tuner commands (NED yaw, altitude up)."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    altitude_m: float


@dataclass(frozen=True)
class Rates:
    """Body-rate set-points (FRD), for rate-step sessions."""

    roll_rad_s: float
    pitch_rad_s: float
    yaw_rad_s: float


@dataclass
class AxisRecord:
    """What an axis did (smesc.json): the onboard session's record, in vehicle time."""

    params: tuple[str, str, str]
    gains_initial: tuple[float, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    held: tuple[str, ...] = ()
    cost_history: list[float] = field(default_factory=list)
    time_s: list[float] = field(default_factory=list)
    g_history: list[float] = field(default_factory=list)
    s_history: list[float] = field(default_factory=list)
    gains_history: list[tuple[float, ...]] = field(default_factory=list)
    reverts: int = 0
    discarded: int = 0


class _Axis:
    """One axis's schedule, its window's running integral and its gains' state."""

    def __init__(self, name: str, smesc: SmescAxis, tuned: tuple[int, ...],
                 gains: tuple[float, ...], first_ms: int, period_ms: int, amplitude: float,
                 base: float, half_first: bool):
        self.name = name
        self.smesc = smesc
        self.tuned = tuned                  # indices of the gains SMESC adapts (others held)
        self.gains = gains                  # the full (P, I, D) as on the vehicle
        self.first_ms = first_ms
        self.period_ms = period_ms
        self.amplitude = amplitude
        self.base = base                    # attitude steps and altitude: the centre; rates: 0
        self.half_first = half_first        # rate steps: the first window half a period
        self.commanded = base
        self.slot = 0                       # index of the next step slot in the schedule
        self.flips = 0                      # steps made (the sign of the next one)
        self.phase = "idle"                 # idle | echo | open | closed
        self.sent_ms = 0
        self.ready = True                   # the gains to fly are verified on the vehicle
        self.requested_ms = 0               # when the gains being written were handed out
        self.skip = 1                       # windows still to discard (warm-up)
        self.reference_excursion: float | None = None   # what the best gains overshoot by
        self.flown: list[tuple[tuple[float, ...], float]] = []   # (gains, J) per scored window
        self.history: deque[tuple[int, float]] = deque(maxlen=256)   # (t_ms, measurement)
        self.reset()

    @property
    def excursion_limit(self) -> float:
        """How far a window may overshoot (in steps) before the guard reverts it."""
        return max(EXCURSION_MAX, (self.reference_excursion or 0.0) + EXCURSION_MARGIN)

    def slot_ms(self, slot: int) -> int:
        if self.half_first and slot > 0:
            return self.first_ms + slot * self.period_ms - self.period_ms // 2
        return self.first_ms + slot * self.period_ms

    @property
    def next_step_ms(self) -> int:
        return self.slot_ms(self.slot)

    def full_gains(self, tuned_gains) -> tuple[float, ...]:
        """The (P, I, D) to write: SMESC's gains with the held ones put back."""
        full = list(self.gains)
        for index, value in zip(self.tuned, tuned_gains):
            full[index] = value
        return tuple(full)

    def reset(self) -> None:
        self.step_ms = 0
        self.close_ms = 0.0
        self.tail_ms = 0.0
        self.last: tuple[int, float] | None = None    # last integrated (t_ms, e)
        self.sum_sq = 0.0
        self.duration_s = 0.0
        self.tail_sum_sq = 0.0
        self.tail_s = 0.0
        self.direction = 0.0
        self.tripped = False
        self.excursion = 0.0                # the window's largest overshoot or run-away, in steps
        self.step_size = 1.0                # |e| at the step (the first window's is a half step)
        self.samples = 0
        self.saturated = 0
        self.max_gap_ms = 0.0

    def error(self, measured: float) -> float:
        """(target − measurement) / A, the normalized error of eq. (15)."""
        diff = self.commanded - measured
        if self.name == "yaw" and not self.half_first:
            diff = wrap_pi(diff)
        return diff / self.amplitude


class GroundSession:
    """SMESC on the axes of ``config``, fed with the vehicle's telemetry. Pure: no I/O.

    Feed every sample (:meth:`on_attitude`, :meth:`on_attitude_target`, :meth:`on_position`);
    after each one, :meth:`target` (or, for rate steps, :meth:`rates`) is the set-point to
    stream and :meth:`take_writes` the gains to write (PARAM_SET, the full P, I, D). Report each
    verified write with :meth:`gains_written`: an axis steps again only then. :attr:`fault` says
    why the session must stop, :attr:`finished` that its duration is flown.
    """

    def __init__(self, config: SessionConfig, tuning_map: TuningMap,
                 initial_gains: dict[str, tuple[float, ...]], start_ms: int, base: Target):
        if "altitude" in config.axes and len(config.axes) > 1:
            raise ValueError("altitude is tuned in a phase of its own (position set-points): "
                             "a session per phase (see phases())")
        self.config = config
        self.start_ms = int(start_ms)
        self.end_ms = self.start_ms + round(config.duration_s * 1000)
        self.base = base
        self.now_ms = self.start_ms
        self.fault: str | None = None
        self.finished = False
        self.stopped = False
        self.updates = 0
        self.records: dict[str, AxisRecord] = {}
        self.events: list[dict] = []            # excursions and discarded windows, why
        self.windows: list[dict] = []           # every closed window: timing and sampling
        self._axes: dict[str, _Axis] = {}
        self._writes: dict[str, tuple[float, ...]] = {}
        self._echo_delays_ms: deque[float] = deque(maxlen=16)
        self.write_ms: list[float] = []      # each gain write, request to verified (vehicle ms)
        self._last_echo_ms: int | None = None
        self._changed = False
        self._attitude = (base.roll_rad, base.pitch_rad, base.yaw_rad)   # last measured
        self._trim: dict[str, float] = {}                   # set_trim()
        roll_window_ms = round(config.window_s["roll"] * 1000)
        base_values = {"roll": base.roll_rad, "pitch": base.pitch_rad, "yaw": base.yaw_rad,
                       "altitude": base.altitude_m}
        for axis in config.axes:
            entry = tuning_map.axis(axis)
            gains = tuple(float(g) for g in initial_gains[axis])
            entry.check_gains(gains)
            tuned = tuple(i for i, g in enumerate(gains) if g != 0.0)
            if not tuned:
                raise ValueError(f"every gain of {axis} is zero on the vehicle: nothing to tune")
            bounds = [span_bounds(gains[i], entry.lower[i], entry.upper[i], config.span)
                      for i in tuned]
            lower, upper = tuple(b[0] for b in bounds), tuple(b[1] for b in bounds)
            smesc = SmescAxis(config.smesc, tuple(gains[i] for i in tuned), lower, upper)
            first = self.start_ms + round(STEP_OFFSETS[axis] * roll_window_ms)
            period = round(config.window_s[axis] * 1000)
            rate = config.rate_steps and axis != "altitude"
            self._axes[axis] = _Axis(axis, smesc, tuned, gains, first, period,
                                     config.amplitude[axis], 0.0 if rate else base_values[axis],
                                     rate)
            held = tuple(entry.params[i] for i in range(3) if i not in tuned)
            self.records[axis] = AxisRecord(entry.params, gains, lower, upper, held)

    # -- outputs ------------------------------------------------------------------------
    def target(self) -> Target:
        """The attitude (attitude steps) and altitude (the altitude phase) to command."""
        if self.stopped:
            return self.base

        def value(axis: str, base: float) -> float:
            state = self._axes.get(axis)
            if state is None:
                return base + self._trim.get(axis, 0.0)
            return base if state.half_first else state.commanded

        return Target(value("roll", self.base.roll_rad), value("pitch", self.base.pitch_rad),
                      wrap_pi(value("yaw", self.base.yaw_rad)),
                      value("altitude", self.base.altitude_m))

    def rates(self) -> Rates:
        """The body rates to command in a rate-step session: each tuned axis its window's
        step, the others (and every axis once stopped) levelled on their angle."""
        out = []
        for axis, angle, base in zip(ATTITUDE_AXES, self._attitude,
                                     (self.base.roll_rad, self.base.pitch_rad, self.base.yaw_rad)):
            state = self._axes.get(axis)
            if state is not None and not self.stopped:
                out.append(state.commanded)
            else:
                out.append(LEVEL_GAIN_S * wrap_pi(base - angle))
        return Rates(*out)

    def set_trim(self, roll_rad: float, pitch_rad: float) -> None:
        """A roll and pitch added to the base (a ground-side horizontal hold): at once on an
        axis not tuned here, from the next step on a tuned one (its window keeps its target)."""
        self._trim = {"roll": roll_rad, "pitch": pitch_rad}

    def target_changed(self) -> bool:
        """True once after a step (the set-point must go out now, not at the next period)."""
        changed, self._changed = self._changed, False
        return changed

    def take_writes(self) -> dict[str, tuple[float, ...]]:
        writes, self._writes = self._writes, {}
        return writes

    def gains_written(self, axis: str) -> None:
        """The gains handed out for ``axis`` are verified on the vehicle."""
        state = self._axes[axis]
        state.ready = True
        self.write_ms.append(self.now_ms - state.requested_ms)
        self._advance()

    def window_ms(self, axis: str) -> int:
        """How long each of the axis's windows is measured, from its step."""
        return self._axes[axis].period_ms - CLOSE_LEAD_MS - STEP_LATE_MS

    def best_gains(self) -> dict[str, tuple[float, ...]]:
        """Per axis the full (P, I, D) to end on (held gains included): the gains flown in the
        window whose median cost over SMOOTH_WINDOWS consecutive scored windows is lowest,
        SMESC's own best (one window's) until there are that many."""
        return {axis: self._best(state)[0] for axis, state in self._axes.items()}

    def _best(self, state: _Axis) -> tuple[tuple[float, ...], float]:
        """(gains, smoothed cost) of :meth:`best_gains` for one axis."""
        flown = state.flown
        if len(flown) < SMOOTH_WINDOWS:
            return state.full_gains(state.smesc.best_gains), state.smesc.best_cost
        half = SMOOTH_WINDOWS // 2
        scored = [(statistics.median(c for _, c in flown[k - half:k + half + 1]), k)
                  for k in range(half, len(flown) - half)]
        cost, k = min(scored)
        return flown[k][0], cost

    def live_costs(self) -> dict[str, tuple[float, float]]:
        """Per axis (last J, best J) for the progress bar (NaN before the first)."""
        out = {}
        for axis, record in self.records.items():
            last = record.cost_history[-1] if record.cost_history else math.nan
            out[axis] = (last, self._axes[axis].smesc.best_cost)
        return out

    def echo_waits(self) -> list[tuple[str, int]]:
        """(axis, step number) of the attitude steps the vehicle has not echoed yet."""
        return [(a, s.flips) for a, s in self._axes.items() if s.phase == "echo"]

    def stop(self) -> None:
        """Stop exciting: the targets go back to the base set-point (rates: level)."""
        self.stopped = True
        self._changed = True

    # -- inputs -------------------------------------------------------------------------
    def _clock(self, t_ms: int) -> bool:
        """Advance the vehicle clock; False (and a fault) if it went backwards."""
        if t_ms + 1000 < self.now_ms:
            self._fail(f"vehicle time went back from {self.now_ms} to {t_ms} ms "
                       "(the vehicle rebooted?)")
            return False
        self.now_ms = max(self.now_ms, t_ms)
        return True

    def on_attitude(self, t_ms: int, roll_rad: float, pitch_rad: float, yaw_rad: float,
                    rates_rad_s: tuple[float, float, float] | None = None) -> None:
        """ATTITUDE: the angles and (for rate steps, required) the body rates."""
        if not self._clock(t_ms):
            return
        self._attitude = (roll_rad, pitch_rad, yaw_rad)
        if self.stopped:
            return
        tilt = max(abs(roll_rad), abs(pitch_rad))
        if not math.isfinite(tilt) or tilt > self.config.tilt_max_rad:
            self._fail(f"envelope: tilt {math.degrees(tilt):.1f} deg beyond "
                       f"{math.degrees(self.config.tilt_max_rad):g} deg")
            return
        values = rates_rad_s if self.config.rate_steps else (roll_rad, pitch_rad, yaw_rad)
        for axis, value in zip(ATTITUDE_AXES, values):
            if axis in self._axes:
                self._measure(self._axes[axis], t_ms, value)
        self._advance()

    def on_position(self, t_ms: int, altitude_m: float) -> None:
        if self.stopped or not self._clock(t_ms):
            return
        off = altitude_m - self.base.altitude_m
        if not (math.isfinite(off) and abs(off) <= self.config.altitude_band_m):
            self._fail(f"envelope: altitude {altitude_m:.2f} m, more than "
                       f"{self.config.altitude_band_m:g} m from the start's {self.base.altitude_m:.2f} m")
            return
        if "altitude" in self._axes:
            self._measure(self._axes["altitude"], t_ms, altitude_m)
        self._advance()

    def on_attitude_target(self, t_ms: int, roll_rad: float, pitch_rad: float, yaw_rad: float,
                           thrust: float) -> None:
        """The vehicle's echo of the set-point it tracks: where each attitude step happened.
        Its time does not advance the session's clock: PX4 stamps it with the set-point's own
        time, which in rate mode is the last attitude set-point's, seconds old."""
        if self.stopped:
            return
        previous, self._last_echo_ms = self._last_echo_ms, t_ms
        for axis, value in (("roll", roll_rad), ("pitch", pitch_rad), ("yaw", yaw_rad)):
            state = self._axes.get(axis)
            if state is None or state.phase != "echo" or t_ms < state.sent_ms:
                continue
            diff = value - state.commanded
            if axis == "yaw":
                diff = wrap_pi(diff)
            if abs(diff) <= ECHO_TOLERANCE * state.amplitude:
                if self.config.echo_stamp == "receipt":
                    step_ms = float(t_ms)            # stamped when the vehicle took it
                else:
                    before = previous if previous is not None else t_ms
                    step_ms = max(float(state.sent_ms), 0.5 * (before + t_ms))
                self._echo_delays_ms.append(step_ms - state.sent_ms)
                self._open(state, step_ms)
        altitude = self._axes.get("altitude")
        if altitude is not None and altitude.phase == "open" and t_ms >= altitude.step_ms:
            altitude.saturated += thrust <= THRUST_LIMIT or thrust >= 1.0 - THRUST_LIMIT
        self._advance()

    # -- the schedule -------------------------------------------------------------------
    def _advance(self) -> None:
        if self.fault is not None or self.stopped:
            return
        now = self.now_ms
        for state in self._axes.values():
            if state.phase == "open" and now >= state.close_ms:
                self._close(state)
            if state.phase in ("idle", "closed") and now >= state.next_step_ms:
                if now > state.next_step_ms + STEP_LATE_MS:
                    # the gains were not verified in time: skip this slot rather than step
                    # late into another axis's step (the staggering is what keeps each
                    # window one axis's response)
                    while state.next_step_ms + STEP_LATE_MS < now:
                        state.slot += 1
                    self.events.append({"t_s": now * 1e-3, "axis": state.name,
                                        "event": "step skipped (gains not verified in time)"})
                elif state.ready and now < self.end_ms:
                    self._step(state)
        if now >= self.end_ms:
            # as onboard at the flight's end: a window still open is not scored
            self.finished = True

    def _step(self, state: _Axis) -> None:
        """Send the axis's next step: ±A/2 alternately (the first, from the base, is A/2)."""
        sign = 0.5 if state.flips % 2 == 0 else -0.5
        state.flips += 1
        length_ms = state.slot_ms(state.slot + 1) - state.slot_ms(state.slot)
        state.slot += 1
        if state.half_first:
            state.commanded = sign * state.amplitude + self._rate_correction(state, sign, length_ms)
        elif state.name == "yaw":
            state.commanded = wrap_pi(state.base + sign * state.amplitude)
        else:
            state.commanded = state.base + self._trim.get(state.name, 0.0) + sign * state.amplitude
        state.sent_ms = self.now_ms
        self._changed = True
        if state.name == "altitude" or state.half_first:
            # no echo of an altitude or rate set-point in the standard streams: sent plus the
            # link's delay (measured on attitude echoes, else the configured one)
            delay = (statistics.median(self._echo_delays_ms) if self._echo_delays_ms
                     else self.config.step_latency_ms)
            self._open(state, state.sent_ms + delay)
        else:
            state.phase = "echo"

    def _rate_correction(self, state: _Axis, sign: float, length_ms: int) -> float:
        """The rate that brings the angle, from where it is, part of the way back onto the
        triangle whose turning points are base ± R·T/4 (the window starts at the turning
        point opposite its sign; the first one, half as long, at the centre)."""
        index = ATTITUDE_AXES.index(state.name)
        base = (self.base.roll_rad, self.base.pitch_rad, self.base.yaw_rad)[index]
        full_s = state.period_ms * 1e-3
        start = base if state.flips == 1 else base - sign * state.amplitude * full_s / 2.0
        off = wrap_pi(start - self._attitude[index])
        limit = RATE_CORRECTION_MAX * state.amplitude
        return min(max(RATE_CORRECTION_GAIN * off / (length_ms * 1e-3), -limit), limit)

    def _open(self, state: _Axis, step_ms: float) -> None:
        state.reset()
        state.phase = "open"
        state.step_ms = step_ms
        # the same length for every window of the axis (a rate axis's half first window:
        # its own), its tail the last TAIL_FRACTION
        period = state.slot_ms(state.slot) - state.slot_ms(state.slot - 1)
        length = period - CLOSE_LEAD_MS - STEP_LATE_MS
        state.close_ms = step_ms + length
        state.tail_ms = state.close_ms - TAIL_FRACTION * length
        before = [s for s in state.history if s[0] <= step_ms]
        after = [s for s in state.history if s[0] > step_ms]
        if before:
            # at the step the measurement has not moved yet: the error jumps by the step
            state.last = (step_ms, state.error(before[-1][1]))
        for t_ms, value in after:
            self._integrate(state, t_ms, value)

    def _measure(self, state: _Axis, t_ms: int, value: float) -> None:
        state.history.append((t_ms, value))
        if state.phase == "open" and t_ms > state.step_ms:
            self._integrate(state, t_ms, value)

    def _integrate(self, state: _Axis, t_ms: int, value: float) -> None:
        e = state.error(value)
        if state.last is None:
            state.last = (state.step_ms, e)
        t0, e0 = state.last
        if t_ms <= t0:
            return
        dt_s = (t_ms - t0) * 1e-3
        state.max_gap_ms = max(state.max_gap_ms, t_ms - t0)
        sq = 0.5 * (e0 * e0 + e * e) * dt_s          # trapezoid rule on e²
        state.sum_sq += sq
        state.duration_s += dt_s
        if 0.5 * (t0 + t_ms) >= state.tail_ms:
            state.tail_sum_sq += sq
            state.tail_s += dt_s
        state.last = (t_ms, e)
        state.samples += 1
        if state.direction == 0.0:
            state.direction = 1.0 if e >= 0.0 else -1.0
            state.step_size = max(abs(e), 0.1)
            return
        # as autotune.excursion: overshot beyond the set-point, or run away from it, in units
        # of the step taken (A for every window but the first half step)
        size = state.step_size
        state.excursion = max(state.excursion, -e * state.direction / size, abs(e) / size - 1.0)
        # (a warm-up window flies the best gains already: nothing to revert to, it measures
        # how far they overshoot when the axis has no reference yet)
        warming = state.skip and state.reference_excursion is None
        if not state.tripped and not warming and state.excursion > state.excursion_limit:
            self._excursion(state, e)

    def _excursion(self, state: _Axis, error: float) -> None:
        """As onboard: back to the best gains at once, the window discarded, a warm-up next."""
        self.events.append({"t_s": self.now_ms * 1e-3, "axis": state.name, "event": "excursion",
                            "error": error, "step_s": state.step_ms * 1e-3})
        state.tripped = True
        gains = state.smesc.revert()
        self.records[state.name].reverts += 1
        self._request(state, gains)

    def _close(self, state: _Axis) -> None:
        """Score the window, hand out the next gains (written before the next step)."""
        state.phase = "closed"
        record = self.records[state.name]
        self.windows.append({"axis": state.name, "sent_s": state.sent_ms * 1e-3,
                             "step_s": state.step_ms * 1e-3, "samples": state.samples,
                             "duration_s": state.duration_s, "max_gap_ms": state.max_gap_ms,
                             "tripped": state.tripped, "warm_up": bool(state.skip),
                             "excursion": state.excursion})
        if state.tripped:
            state.skip = 1
            record.discarded += 1
            return
        if state.skip:
            state.skip -= 1
            if state.reference_excursion is None:
                state.reference_excursion = state.excursion
            return
        if (state.samples == 0
                or (state.name == "altitude"
                    and state.saturated > SATURATION_FRACTION_MAX * state.samples)):
            record.discarded += 1
            self.events.append({"t_s": self.now_ms * 1e-3, "axis": state.name,
                                "event": "saturated" if state.samples else "no samples"})
            return
        cost = predicted_step_cost(state.sum_sq, state.duration_s, state.tail_sum_sq,
                                   state.tail_s)
        self.windows[-1]["cost"] = cost if math.isfinite(cost) else None
        best_before = state.smesc.best_cost
        if math.isfinite(cost):
            state.flown.append((state.full_gains(state.smesc.gains), cost))
        gains = state.smesc.update(cost)
        step = state.smesc.last
        if state.smesc.best_cost < best_before:
            state.reference_excursion = state.excursion     # the new best gains' own
        record.cost_history.append(cost)
        record.time_s.append(self.now_ms * 1e-3)
        record.g_history.append(math.exp(step.g) if math.isfinite(step.g) else math.nan)
        record.s_history.append(step.s)
        record.gains_history.append(state.full_gains(gains))
        if step.reverted:
            record.reverts += 1
        self.updates += 1
        self._request(state, gains)

    def _request(self, state: _Axis, gains) -> None:
        state.ready = False
        state.requested_ms = self.now_ms
        self._writes[state.name] = state.full_gains(gains)

    def _fail(self, reason: str) -> None:
        if self.fault is None:
            self.fault = reason

    def summary(self) -> dict:
        """Per axis: the record, the best gains and cost (smesc.json; strict JSON)."""
        def clean(values):
            return [v if isinstance(v, float) and math.isfinite(v) else None for v in values]

        out = {}
        for axis, record in self.records.items():
            state = self._axes[axis]
            smesc = state.smesc
            out[axis] = {
                "params": list(record.params),
                "held": list(record.held),
                "gains_initial": list(record.gains_initial),
                "bounds": [list(record.lower), list(record.upper)],
                "cost_history": clean(record.cost_history),
                "time_s": record.time_s,
                "g_history": clean(record.g_history),
                "s_history": clean(record.s_history),
                "gains_history": [list(g) for g in record.gains_history],
                "best_gains": list(self._best(state)[0]),
                "best_cost": self._best(state)[1] if math.isfinite(self._best(state)[1]) else None,
                "single_window_best": {"gains": list(state.full_gains(smesc.best_gains)),
                                       "cost": smesc.best_cost if math.isfinite(smesc.best_cost)
                                       else None},
                "updates": len(record.cost_history),
                "reverts": record.reverts,
                "discarded_windows": record.discarded,
            }
        return out


def phases(axes, groups=None) -> list[tuple[str, ...]]:
    """The session's phases: the attitude axes together, or in the map's ``groups`` (an axis
    in no group flies with the first), then altitude on its own."""
    attitude = tuple(a for a in AXES if a in axes and a != "altitude")
    out = [flown for flown in (tuple(a for a in attitude if a in g) for g in groups or ()) if flown]
    rest = [a for a in attitude if not any(a in flown for flown in out)]
    if rest:
        first = set(out[0]) if out else set()
        out[:1] = [tuple(a for a in attitude if a in first or a in rest)]
    if "altitude" in axes:
        out.append(("altitude",))
    return out
