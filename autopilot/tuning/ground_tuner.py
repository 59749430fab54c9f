"""``quad-tune smesc --connect URL``: SMESC on a flying vehicle's gains, from the ground.

Standard MAVLink only, so any vehicle that exposes its PID gains as params can be tuned:

* telemetry: ATTITUDE, ATTITUDE_TARGET and LOCAL_POSITION_NED, asked for with
  MAV_CMD_SET_MESSAGE_INTERVAL at :data:`STREAM_RATES_HZ` and checked (the rates received,
  in the vehicle's own time, must reach :data:`RATE_TOLERANCE` of those asked for);
* excitation: OFFBOARD, SET_ATTITUDE_TARGET (roll, pitch, yaw; thrust ignored) and a z-only
  SET_POSITION_TARGET_LOCAL_NED (altitude), streamed every :data:`STREAM_PERIOD_MS` of
  vehicle time and at every step;
* gains: PARAM_REQUEST_READ to read them, PARAM_SET to write them, each write checked
  against its PARAM_VALUE echo (:class:`autopilot.gcs_client.GcsClient`).

The session is the onboard one's (:mod:`autopilot.vehicle.autotune`), moved to the ground: the same
SMESC law (:class:`autopilot.smesc.SmescAxis`, the same K, β, ρ from params/smesc.yaml),
the same per-axis windows (SMESC_WIN_T / _YAW / _ALT) and step sizes (SMESC_EXC_*), the
same staggered step offsets (``STEP_OFFSETS``), the same cost (the normalized ISE of a step
response with its tail extrapolated to 10 s, :func:`autopilot.vehicle.autotune.predicted_step_cost`),
the same excursion guard and warm-up windows. What changes is where the numbers come from:

* **Vehicle time.** Every sample is placed by its ``time_boot_ms``; the schedule, the
  windows and the cost run on it, so link latency and jitter (and a SITL paced faster than
  real time) do not enter the cost. Wall-clock time is used only for the link-loss
  timeout and the PARAM_SET / COMMAND retries.
* **The step's instant** is where the vehicle reports it: the first ATTITUDE_TARGET that
  carries the new attitude target (the step lies between it and the one before it; the
  midpoint is taken). Altitude has no target echo in the standard streams; its step is
  placed at the vehicle time the target was sent plus the median of the attitude echoes'
  delays (the altitude loop is slow: a few ms of error there is under 1 % of its cost).
* **The error** is the target sent minus the vehicle's telemetry (ATTITUDE angles,
  LOCAL_POSITION_NED altitude), over the step size, integrated by the trapezoid rule
  between samples (from the step, where the measurement has not moved yet).
* **Gains change between windows:** every window is measured for the same time from its
  step, its axis's period less :data:`CLOSE_LEAD_MS` + :data:`STEP_LATE_MS` (so windows
  of one axis are comparable, and the gains can be written before the next step even after
  a late step); then its gains are written (the three PARAM_SETs at once) and verified, and
  the next step is sent only once they are: every measured window flies gains the vehicle
  has confirmed. A step whose gains are not verified within :data:`STEP_LATE_MS` of its
  slot is skipped, so the axes' steps stay staggered on a slow link.
* **Saturation** is not in the standard telemetry, except the collective
  (ATTITUDE_TARGET.thrust): an altitude window with the collective at a limit for more
  than half its samples is discarded, as onboard.

Safety: a tilt and altitude envelope from telemetry; a breach, link loss (no telemetry for
``link_timeout_s`` of wall time), a rejected PARAM_SET, the vehicle leaving OFFBOARD or
landing, or Ctrl-C/SIGTERM stop the excitation, restore the chosen gains with verified
PARAM_SETs, command HOLD and read every tuned param back. The pure part
(:class:`GroundSession`) has no I/O; :class:`GroundTuner` is the shell around it.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import socket
import statistics
import sys
import time
import warnings
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from pymavlink.dialects.v20 import common as mavlink

from autopilot.core.control import AXES, wrap_pi
from autopilot.core.smesc import SmescAxis, SmescConfig
from autopilot.gcs.client import (
    ATTITUDE_TYPE_MASK,
    POSITION_Z_ONLY_MASK,
    PX4_MAIN_MODE_OFFBOARD,
    GcsClient,
    GcsError,
    GcsTimeout,
    Param,
    ParamRejected,
    euler_to_quaternion,
    values_equal,
)
from autopilot.mavlink.signing import SigningKeyError, load_key
from autopilot.tuning.tuning_map import MapError, TuningMap, load_map
from autopilot.vehicle.autotune import (
    STEP_OFFSETS,
    TAIL_FRACTION,
    WINDOW_PARAMS,
    excursion,
    predicted_step_cost,
    span_bounds,
)
from params.mavlink_codec import ParamSetExact, pack_param_value, unpack_param_value
from params.qgc_file import format_qgc_entries
from params.schema import ParamSchema
from simlink.frames import quaternion_to_euler

# telemetry the cost needs, Hz of vehicle time: the attitude loops' step responses rise in
# ~0.1 s, so 250 Hz puts ~25 samples on the rise (the trapezoid ISE is then within ~1 % of
# the 1 kHz onboard integral) and places a step within ±2 ms; altitude rises in ~1 s
STREAM_RATES_HZ = {mavlink.MAVLINK_MSG_ID_ATTITUDE: 250.0,
                   mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 250.0,
                   mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0}
STREAM_NAMES = {mavlink.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
                mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: "ATTITUDE_TARGET",
                mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED"}
RATE_TOLERANCE = 0.8           # a stream below 80 % of the rate asked for is refused
RATE_CHECK_S = 0.5             # vehicle seconds of telemetry the rates are measured on
STREAM_PERIOD_MS = 50          # offboard set-points every 50 ms of vehicle time (PX4: > 2 Hz)
CLOSE_LEAD_MS = 60             # time to write and verify the gains before the next step
STEP_LATE_MS = 60              # a step this late (gains not yet verified) is skipped
ECHO_TIMEOUT_S = 1.0           # an attitude step not echoed by ATTITUDE_TARGET after this
                               # long (wall clock: a busy ground station reads telemetry late,
                               # so vehicle time cannot tell a lost step from a late read): fault
ECHO_TOLERANCE = 0.1           # echo matches the new target within this fraction of the step
LINK_TIMEOUT_S = 0.5           # no telemetry for this long (wall clock): link lost
RECOVERY_S = 15.0              # how long restoring the gains is retried after a fault
TILT_MAX_DEG = 20.0            # envelope: |roll|, |pitch| from ATTITUDE
ALTITUDE_BAND_M = 2.0          # envelope: altitude within this of the session's start
# Altitude flies the square wave of ±A/2 steps on the ground too, not the onboard session's
# climb-and-return (SMESC_ALT_SHAPE): a return ramp needs a climb-rate feed-forward that
# the standard position target of another autopilot may not honour. So the steps stay the
# 1.5 m in 3 s windows that keep a vehicle inside the envelope above (docs/ground_tuner.md).
ALTITUDE_STEP_M = 1.5
ALTITUDE_WINDOW_S = 3.0
SATURATION_FRACTION_MAX = 0.5  # as onboard (autotune.SATURATION_FRACTION_MAX)
THRUST_LIMIT = 0.01            # ATTITUDE_TARGET.thrust within this of 0 or 1: saturated
URL_SCHEMES = ("udp:", "udpin:", "udpout:", "udpbcast:", "tcp:", "tcpin:")

EXIT_OK, EXIT_REFUSED, EXIT_USAGE, EXIT_ABORTED, EXIT_UNVERIFIED = 0, 1, 2, 3, 4
EXIT_INTERRUPTED = 130


class TunerError(Exception):
    """The session could not start (nothing was written to the vehicle)."""


# ---------------------------------------------------------------------------
# the pure session
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class SessionConfig:
    """What the session flies; defaults from params/smesc.yaml (the onboard session's)."""

    axes: tuple[str, ...]
    duration_s: float
    window_s: dict[str, float]
    amplitude: dict[str, float]          # step sizes: rad (roll, pitch, yaw), m (altitude)
    smesc: SmescConfig
    span: float
    tilt_max_rad: float = math.radians(TILT_MAX_DEG)
    altitude_band_m: float = ALTITUDE_BAND_M

    @classmethod
    def from_schema(cls, axes, duration_s: float, schema: ParamSchema | None = None,
                    tilt_max_deg: float = TILT_MAX_DEG,
                    altitude_band_m: float = ALTITUDE_BAND_M) -> SessionConfig:
        values = {d.name: float(d.default) for d in (schema or ParamSchema.load())}
        smesc = SmescConfig(gain_k=values["SMESC_K"], beta=values["SMESC_BETA"],
                            rho=values["SMESC_RHO"], boundary_eps=values["SMESC_EPS"],
                            divergence_ratio=values["SMESC_DIV_RAT"])
        window = {axis: values[WINDOW_PARAMS[axis]] for axis in AXES}
        window["altitude"] = ALTITUDE_WINDOW_S
        amplitude = {"roll": math.radians(values["SMESC_EXC_ATT"]),
                     "pitch": math.radians(values["SMESC_EXC_ATT"]),
                     "yaw": math.radians(values["SMESC_EXC_YAW"]),
                     "altitude": ALTITUDE_STEP_M}
        return cls(tuple(axes), float(duration_s), window, amplitude, smesc,
                   values["SMESC_SPAN"], math.radians(tilt_max_deg), float(altitude_band_m))


@dataclass(frozen=True)
class Target:
    """The set-point the tuner commands (NED yaw, altitude up)."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    altitude_m: float


@dataclass
class AxisRecord:
    """What an axis did (smesc.json): the onboard session's record, in vehicle time."""

    params: tuple[str, str, str]
    gains_initial: tuple[float, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    cost_history: list[float] = field(default_factory=list)
    time_s: list[float] = field(default_factory=list)
    g_history: list[float] = field(default_factory=list)
    s_history: list[float] = field(default_factory=list)
    gains_history: list[tuple[float, ...]] = field(default_factory=list)
    reverts: int = 0
    discarded: int = 0


class _Axis:
    """One axis's schedule, its window's running integral and its gains' state."""

    def __init__(self, name: str, smesc: SmescAxis, first_ms: int, period_ms: int,
                 amplitude: float, base: float):
        self.name = name
        self.smesc = smesc
        self.first_ms = first_ms
        self.period_ms = period_ms
        self.amplitude = amplitude
        self.base = base
        self.commanded = base
        self.slot = 0                    # index of the next step slot in the schedule
        self.flips = 0                   # steps made (the sign of the next one)
        self.phase = "idle"              # idle | echo | open | closed
        self.sent_ms = 0
        self.ready = True                # the gains to fly are verified on the vehicle
        self.requested_ms = 0            # when the gains being written were handed out
        self.skip = 1                    # windows still to discard (warm-up)
        self.history: deque[tuple[int, float]] = deque(maxlen=256)   # (t_ms, measurement)
        self.reset()

    @property
    def next_step_ms(self) -> int:
        return self.first_ms + self.slot * self.period_ms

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
        self.samples = 0
        self.saturated = 0
        self.max_gap_ms = 0.0

    def error(self, measured: float) -> float:
        """(target − measurement) / A, the normalized error of eq. (15)."""
        diff = self.commanded - measured
        if self.name == "yaw":
            diff = wrap_pi(diff)
        return diff / self.amplitude


class GroundSession:
    """SMESC on the axes of ``config``, fed with the vehicle's telemetry. Pure: no I/O.

    Feed every sample (:meth:`on_attitude`, :meth:`on_attitude_target`,
    :meth:`on_position`); after each one, :meth:`target` is the set-point to stream and
    :meth:`take_writes` the gains to write (PARAM_SET). Report each verified write with
    :meth:`gains_written`: an axis steps again only then. :attr:`fault` says why the
    session must stop, :attr:`finished` that its duration is flown.
    """

    def __init__(self, config: SessionConfig, tuning_map: TuningMap,
                 initial_gains: dict[str, tuple[float, ...]], start_ms: int, base: Target):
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
        roll_window_ms = round(config.window_s["roll"] * 1000)
        base_values = {"roll": base.roll_rad, "pitch": base.pitch_rad, "yaw": base.yaw_rad,
                       "altitude": base.altitude_m}
        for axis in config.axes:
            entry = tuning_map.axis(axis)
            gains = tuple(float(g) for g in initial_gains[axis])
            entry.check_gains(gains)
            bounds = [span_bounds(g, lo, hi, config.span)
                      for g, lo, hi in zip(gains, entry.lower, entry.upper)]
            lower, upper = tuple(b[0] for b in bounds), tuple(b[1] for b in bounds)
            smesc = SmescAxis(config.smesc, gains, lower, upper)
            first = self.start_ms + round(STEP_OFFSETS[axis] * roll_window_ms)
            period = round(config.window_s[axis] * 1000)
            self._axes[axis] = _Axis(axis, smesc, first, period, config.amplitude[axis],
                                     base_values[axis])
            self.records[axis] = AxisRecord(entry.params, gains, lower, upper)

    # -- outputs ------------------------------------------------------------------------
    def target(self) -> Target:
        if self.stopped:
            return self.base

        def value(axis: str, base: float) -> float:
            state = self._axes.get(axis)
            return base if state is None or self.stopped else state.commanded

        return Target(value("roll", self.base.roll_rad), value("pitch", self.base.pitch_rad),
                      wrap_pi(value("yaw", self.base.yaw_rad)),
                      value("altitude", self.base.altitude_m))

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
        return {axis: state.smesc.best_gains for axis, state in self._axes.items()}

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
        """Stop exciting: the targets go back to the base set-point."""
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

    def on_attitude(self, t_ms: int, roll_rad: float, pitch_rad: float, yaw_rad: float) -> None:
        if self.stopped or not self._clock(t_ms):
            return
        tilt = max(abs(roll_rad), abs(pitch_rad))
        if not math.isfinite(tilt) or tilt > self.config.tilt_max_rad:
            self._fail(f"envelope: tilt {math.degrees(tilt):.1f} deg beyond "
                       f"{math.degrees(self.config.tilt_max_rad):g} deg")
            return
        for axis, value in (("roll", roll_rad), ("pitch", pitch_rad), ("yaw", yaw_rad)):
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
        """The vehicle's echo of the set-point it tracks: where each attitude step happened."""
        if self.stopped or not self._clock(t_ms):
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
                    state.slot += (now - state.next_step_ms) // state.period_ms + 1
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
        state.slot += 1
        if state.name == "yaw":
            state.commanded = wrap_pi(state.base + sign * state.amplitude)
        else:
            state.commanded = state.base + sign * state.amplitude
        state.sent_ms = self.now_ms
        self._changed = True
        if state.name == "altitude":
            # no echo of the altitude target in the standard streams: sent + the link delay
            # the attitude echoes measured
            delay = statistics.median(self._echo_delays_ms) if self._echo_delays_ms else 0.0
            self._open(state, state.sent_ms + delay)
        else:
            state.phase = "echo"

    def _open(self, state: _Axis, step_ms: float) -> None:
        state.reset()
        state.phase = "open"
        state.step_ms = step_ms
        # the same length for every window of the axis, its tail the last TAIL_FRACTION
        length = state.period_ms - CLOSE_LEAD_MS - STEP_LATE_MS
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
        elif not state.tripped and excursion(e, state.direction):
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
                             "tripped": state.tripped, "warm_up": bool(state.skip)})
        if state.tripped:
            state.skip = 1
            record.discarded += 1
            return
        if state.skip:
            state.skip -= 1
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
        gains = state.smesc.update(cost)
        step = state.smesc.last
        record.cost_history.append(cost)
        record.time_s.append(self.now_ms * 1e-3)
        record.g_history.append(math.exp(step.g) if math.isfinite(step.g) else math.nan)
        record.s_history.append(step.s)
        record.gains_history.append(tuple(gains))
        if step.reverted:
            record.reverts += 1
        self.updates += 1
        self._request(state, gains)

    def _request(self, state: _Axis, gains) -> None:
        state.ready = False
        state.requested_ms = self.now_ms
        self._writes[state.name] = tuple(gains)

    def _fail(self, reason: str) -> None:
        if self.fault is None:
            self.fault = reason

    def summary(self) -> dict:
        """Per axis: the record, the best gains and cost (smesc.json; strict JSON)."""
        def clean(values):
            return [v if isinstance(v, float) and math.isfinite(v) else None for v in values]

        out = {}
        for axis, record in self.records.items():
            smesc = self._axes[axis].smesc
            out[axis] = {
                "params": list(record.params),
                "gains_initial": list(record.gains_initial),
                "bounds": [list(record.lower), list(record.upper)],
                "cost_history": clean(record.cost_history),
                "time_s": record.time_s,
                "g_history": clean(record.g_history),
                "s_history": clean(record.s_history),
                "gains_history": [list(g) for g in record.gains_history],
                "best_gains": list(smesc.best_gains),
                "best_cost": smesc.best_cost if math.isfinite(smesc.best_cost) else None,
                "updates": len(record.cost_history),
                "reverts": record.reverts,
                "discarded_windows": record.discarded,
            }
        return out


# ---------------------------------------------------------------------------
# the link and the shell
# ---------------------------------------------------------------------------

class LinkLost(GcsTimeout):
    """No telemetry for the link-loss timeout."""


class TuningLink(GcsClient):
    """A :class:`GcsClient` that hands every message from the vehicle to ``on_message``,
    also those that arrive while it waits for a PARAM_VALUE or COMMAND_ACK: the telemetry
    the cost is measured on is never dropped by a wait. ``watchdog`` runs at least every
    50 ms of every wait (the link-loss check, the set-point stream's wall-clock fallback)."""

    on_message = None
    watchdog = None
    RECEIVE_BUFFER_BYTES = 1 << 22      # 250 Hz x 2 streams: ride out a busy ground station

    def connect(self) -> TuningLink:
        super().connect()
        sock = getattr(self.conn, "port", None)
        if isinstance(sock, socket.socket):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self.RECEIVE_BUFFER_BYTES)
        return self

    def _next_message(self, deadline: float):
        while True:
            msg = super()._next_message(min(deadline, time.monotonic() + 0.05))
            if msg is not None:
                return msg
            if self.watchdog is not None:
                self.watchdog()
            if time.monotonic() >= deadline:
                return None

    def _dispatch(self, msg) -> None:
        super()._dispatch(msg)
        if self.on_message is not None:
            self.on_message(msg)

    def poll(self, timeout_s: float) -> None:
        """Receive (and dispatch) what arrives within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while self._next_message(deadline) is not None:
            if time.monotonic() >= deadline:
                break

    def send(self, msg) -> None:
        self._send(msg)

    def write_params(self, writes: list[tuple[Param, float]]) -> dict[str, Param]:
        """Several PARAM_SETs sent together, each verified by its PARAM_VALUE echo (one
        round trip instead of one per param); the same rules as :meth:`GcsClient.param_set`:
        a PARAM_ERROR raises :class:`ParamRejected`, an echo of another value after every
        attempt too, no echo :class:`GcsTimeout`."""
        wanted = {}
        for current, value in writes:
            raw = pack_param_value(value, current.param_type, current.name)
            wanted[current.name] = (current, raw, unpack_param_value(raw, current.param_type))
        done: dict[str, Param] = {}
        other: dict[str, float] = {}
        ts, tc = self.target_system, self.target_component

        def answer(m) -> bool:
            return (self._from_vehicle(m) and m.get_type() in ("PARAM_VALUE", "PARAM_ERROR")
                    and m.param_id in wanted and m.param_id not in done)

        for _ in range(self.attempts):
            for name, (current, raw, _) in wanted.items():
                if name not in done:
                    self._send(ParamSetExact(raw, ts, tc, name.encode("ascii"),
                                              current.param_type))
            deadline = time.monotonic() + self.timeout_s
            while len(done) < len(wanted):
                msg = self._wait(answer, max(0.0, deadline - time.monotonic()))
                if msg is None:
                    break
                name = msg.param_id
                current, _, requested = wanted[name]
                if msg.get_type() == "PARAM_ERROR":
                    raise ParamRejected(msg.error, None, name, requested, current.param_type)
                echoed = self._param_from(msg)
                if values_equal(echoed.value, requested):
                    done[name] = echoed
                else:
                    other[name] = echoed.value       # an older value still in flight
            if len(done) == len(wanted):
                return done
        missing = [n for n in wanted if n not in done]
        for name in missing:
            if name in other:
                current, _, requested = wanted[name]
                raise ParamRejected(None, other[name], name, requested, current.param_type)
        raise self._timeout(f"no PARAM_VALUE echo for {', '.join(missing)} after "
                            f"{self.attempts} attempts")


def _float32(value: float) -> float:
    import struct
    return struct.unpack("<f", struct.pack("<f", float(value)))[0]


def _write_stats(write_ms: list[float]) -> dict:
    """Median and largest gain-write time (request to verified echo, vehicle ms)."""
    if not write_ms:
        return {"count": 0, "median": None, "max": None}
    return {"count": len(write_ms), "median": statistics.median(write_ms), "max": max(write_ms)}


@dataclass
class SessionResult:
    exit_code: int
    reason: str
    doc: dict


class GroundTuner:
    """Runs one session on a connected :class:`TuningLink` (see the module docstring)."""

    def __init__(self, link: TuningLink, tuning_map: TuningMap, config: SessionConfig,
                 on_exit: str | None = None, link_timeout_s: float = LINK_TIMEOUT_S,
                 progress: TextIO | None = None, log: TextIO | None = None):
        self.link = link
        self.map = tuning_map.select(config.axes)
        self.config = config
        self.on_exit = on_exit
        self.link_timeout_s = link_timeout_s
        self.progress = progress
        self.log = log
        self.session: GroundSession | None = None
        self.params: dict[str, Param] = {}          # the tuned params, as last verified
        self.original: dict[str, tuple[float, ...]] = {}
        self._base: Target | None = None
        self._last_sent_ms: int | None = None
        self._last_sent_wall = 0.0
        self._last_telemetry_wall = time.monotonic()
        self._telemetry_ms = 0
        self._counts: dict[str, list[int]] = {}     # name -> [count, first_ms, last_ms]
        self._landed_state: int | None = None
        self._last_progress = 0.0
        self._streaming = False
        self._echo_since: dict[tuple[str, int], float] = {}
        self.rates_hz: dict[str, float] = {}
        self._watch_link = False
        link.on_message = self._on_message
        link.watchdog = self._watchdog

    # -- messages -------------------------------------------------------------------------
    def _on_message(self, msg) -> None:
        kind = msg.get_type()
        if kind in ("ATTITUDE", "ATTITUDE_TARGET", "LOCAL_POSITION_NED"):
            self._last_telemetry_wall = time.monotonic()
            t_ms = msg.time_boot_ms
            self._telemetry_ms = max(self._telemetry_ms, t_ms)
            count = self._counts.setdefault(kind, [0, t_ms, t_ms])
            count[0] += 1
            count[2] = t_ms
            session = self.session
            if session is not None:
                if kind == "ATTITUDE":
                    session.on_attitude(t_ms, msg.roll, msg.pitch, msg.yaw)
                elif kind == "LOCAL_POSITION_NED":
                    session.on_position(t_ms, -msg.z)
                else:
                    roll, pitch, yaw = quaternion_to_euler(*msg.q)
                    session.on_attitude_target(t_ms, roll, pitch, yaw, msg.thrust)
            self._stream()
        elif kind == "EXTENDED_SYS_STATE":
            self._landed_state = msg.landed_state

    def _stream(self, force: bool = False) -> None:
        """The offboard set-points: every STREAM_PERIOD_MS of vehicle time, at once after a
        step, and (while the vehicle's clock stalls) every STREAM_PERIOD_MS of wall time."""
        if not self._streaming or self._base is None:
            return
        target = self.session.target() if self.session is not None else self._base
        changed = self.session is not None and self.session.target_changed()
        now_wall = time.monotonic()
        due = (self._last_sent_ms is None
               or self._telemetry_ms - self._last_sent_ms >= STREAM_PERIOD_MS
               or now_wall - self._last_sent_wall >= STREAM_PERIOD_MS * 1e-3)
        if not (force or changed or due):
            return
        self._last_sent_ms = self._telemetry_ms
        self._last_sent_wall = now_wall
        link = self.link
        mav = link.conn.mav
        ts, tc = link.target_system, link.target_component
        t_ms = link._time_boot_ms()
        q = euler_to_quaternion(target.roll_rad, target.pitch_rad, target.yaw_rad)
        # the z-only position target first: a position target that ignores yaw drops the
        # attitude target's yaw on this autopilot (the attitude target keeps the altitude)
        link.send(mav.set_position_target_local_ned_encode(
            t_ms, ts, tc, mavlink.MAV_FRAME_LOCAL_NED, POSITION_Z_ONLY_MASK,
            0.0, 0.0, -target.altitude_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        link.send(mav.set_attitude_target_encode(t_ms, ts, tc, ATTITUDE_TYPE_MASK, q,
                                                 0.0, 0.0, 0.0, 0.0))

    def _tick(self) -> None:
        self._stream()

    def _watchdog(self) -> None:
        """In every wait: keep the set-points going; link loss ends the session."""
        self._stream()
        silent = time.monotonic() - self._last_telemetry_wall
        if self._watch_link and silent > self.link_timeout_s:
            self._watch_link = False          # once: the restore that follows must not trip it
            raise LinkLost(f"link lost: no telemetry for {self.link_timeout_s:g} s")

    # -- set-up -----------------------------------------------------------------------------
    def _read_gains(self) -> None:
        for entry in self.map.axes:
            gains = []
            for name in entry.params:
                try:
                    param = self.link.param_get(name)
                except ParamRejected as exc:
                    raise TunerError(f"the map names {name} (axis {entry.axis}), but the "
                                     f"vehicle has no such parameter ({exc})") from None
                if param.param_type not in (mavlink.MAV_PARAM_TYPE_REAL32,
                                            mavlink.MAV_PARAM_TYPE_REAL64):
                    raise TunerError(f"{name} is not a float param on the vehicle "
                                     f"(MAV_PARAM_TYPE {param.param_type}): not a gain")
                self.params[name] = param
                gains.append(float(param.value))
            try:
                entry.check_gains(gains)
            except MapError as exc:
                raise TunerError(str(exc)) from None
            self.original[entry.axis] = tuple(gains)

    def _check_flying(self) -> None:
        link = self.link
        if not link.armed:
            raise TunerError("the vehicle is not armed: arm it and take off (it must be "
                             "airborne) before tuning")
        link.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
        deadline = time.monotonic() + link.timeout_s
        while self._landed_state is None and time.monotonic() < deadline:
            link.poll(0.05)
        if self._landed_state is None:
            raise TunerError("the vehicle did not report EXTENDED_SYS_STATE: cannot tell "
                             "whether it is airborne")
        if self._landed_state != mavlink.MAV_LANDED_STATE_IN_AIR:
            raise TunerError(f"the vehicle is not airborne (landed state "
                             f"{self._landed_state}); take off first")

    def _request_streams(self) -> None:
        for msg_id, rate in STREAM_RATES_HZ.items():
            result = self.link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id,
                                       1e6 / rate)
            if result != mavlink.MAV_RESULT_ACCEPTED:
                raise TunerError(f"the vehicle refused {STREAM_NAMES[msg_id]} at {rate:g} Hz "
                                 f"(MAV_CMD_SET_MESSAGE_INTERVAL: result {result})")

    def _measure_rates(self) -> None:
        """The rates received, in vehicle time, over RATE_CHECK_S (after a settle)."""
        self.link.poll(0.1)
        self._counts.clear()
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            self.link.poll(0.05)
            spans = [c[2] - c[1] for c in self._counts.values()]
            if len(self._counts) == len(STREAM_RATES_HZ) and min(spans) >= RATE_CHECK_S * 1000:
                break
        for msg_id, wanted in STREAM_RATES_HZ.items():
            name = STREAM_NAMES[msg_id]
            count = self._counts.get(name)
            if count is None or count[2] <= count[1]:
                raise TunerError(f"no {name} telemetry from the vehicle")
            got = (count[0] - 1) / ((count[2] - count[1]) * 1e-3)
            self.rates_hz[name] = got
            if got < RATE_TOLERANCE * wanted:
                raise TunerError(f"the vehicle streams {name} at {got:.0f} Hz; the cost needs "
                                 f"{wanted:g} Hz (at least {RATE_TOLERANCE * wanted:.0f}) -- a "
                                 "slow link or a vehicle that caps the rate")

    def _capture_base(self) -> Target:
        state = self.link.state
        att, pos = state.attitude, state.local_position
        if att is None or pos is None:
            raise TunerError("no ATTITUDE / LOCAL_POSITION_NED from the vehicle")
        return Target(0.0, 0.0, att.yaw, -pos.z)

    def _enter_offboard(self) -> None:
        self._streaming = True
        end = time.monotonic() + 0.3                  # a set-point stream before OFFBOARD
        while time.monotonic() < end:
            self._stream()
            self.link.poll(0.02)
        self.link.set_mode("offboard", tick=self._tick)
        deadline = time.monotonic() + 3.0      # the mode shows in the next HEARTBEAT
        while not self._in_offboard():
            if time.monotonic() > deadline:
                raise TunerError("the vehicle accepted OFFBOARD but its HEARTBEAT does not show it")
            self.link.poll(0.05)

    def _in_offboard(self) -> bool:
        cm = self.link.state.custom_mode
        return cm is not None and (cm >> 16) & 0xFF == PX4_MAIN_MODE_OFFBOARD

    # -- the run ----------------------------------------------------------------------------
    def run(self) -> SessionResult:
        """Tune; always end on verified gains (or say which could not be verified)."""
        self._read_gains()
        self._check_flying()
        try:
            self._request_streams()
            self._measure_rates()
            self._base = self._capture_base()
        except BaseException:
            self._reset_streams()          # refused: leave the vehicle's telemetry as it was
            raise
        started_wall = time.monotonic()
        reason, fault = "done", False
        try:
            self._enter_offboard()
            self.session = GroundSession(self.config, self.map, self.original,
                                         self._telemetry_ms, self._base)
            self._watch_link = True
            reason, fault = self._loop()
        except KeyboardInterrupt:
            reason, fault = "interrupted (Ctrl-C / SIGTERM)", True
        except ParamRejected as exc:
            reason, fault = f"rejected PARAM_SET: {exc}", True
        except LinkLost as exc:
            reason, fault = str(exc), True
        except TunerError as exc:
            reason, fault = str(exc), True
        except GcsTimeout as exc:
            reason, fault = f"link: {exc}", True
        except GcsError as exc:
            reason, fault = f"vehicle: {exc}", True
        return self._finish(reason, fault, started_wall)

    def _loop(self) -> tuple[str, bool]:
        session = self.session
        link = self.link
        while True:
            link.poll(0.02)
            if time.monotonic() - self._last_telemetry_wall > self.link_timeout_s:
                return f"link lost: no telemetry for {self.link_timeout_s:g} s", True
            if session.fault is not None:
                return session.fault, True
            if not self._in_offboard():
                return f"the vehicle left OFFBOARD (mode {link.mode})", True
            if not link.armed:
                return "the vehicle disarmed", True
            now = time.monotonic()
            waits = session.echo_waits()
            self._echo_since = {w: self._echo_since.get(w, now) for w in waits}
            for (axis, _), since in self._echo_since.items():
                if now - since > ECHO_TIMEOUT_S:
                    return (f"the vehicle does not fly the offboard {axis} target (no "
                            f"ATTITUDE_TARGET echo {ECHO_TIMEOUT_S:g} s after the step)"), True
            for axis, gains in session.take_writes().items():
                self._write_axis(axis, gains)
                session.gains_written(axis)
            self._draw_progress()
            if session.finished:
                return "done", False

    def _write_axis(self, axis: str, gains) -> None:
        writes = [(self.params[name], value)
                  for name, value in zip(self.map.axis(axis).params, gains)
                  if _float32(value) != self.params[name].value]
        if writes:
            self.params.update(self.link.write_params(writes))

    def _exit_gains(self, fault: bool) -> tuple[str, dict[str, tuple[float, ...]]]:
        choice = self.on_exit or ("original" if fault else "best")
        if choice == "best" and self.session is not None:
            return choice, self.session.best_gains()
        return "original", dict(self.original)

    def _finish(self, reason: str, fault: bool, started_wall: float) -> SessionResult:
        """Stop exciting, restore, hold, read back; the result document."""
        previous = {sig: signal.signal(sig, signal.SIG_IGN)
                    for sig in (signal.SIGINT, signal.SIGTERM)}   # a restore is not interrupted
        self._watch_link = False
        try:
            if self.session is not None:
                self.session.stop()
            self._stream(force=True)
            choice, gains = self._exit_gains(fault)
            problems = self._restore(gains)
            held = self._hold()
            self._reset_streams()
            readback = self._read_back(gains)
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        verified = not problems and all(entry["verified"] for entry in readback.values())
        if verified:
            code = EXIT_ABORTED if fault else EXIT_OK
            if reason.startswith("interrupted"):
                code = EXIT_INTERRUPTED
        else:
            code = EXIT_UNVERIFIED
        self._draw_progress(final=True)
        doc = {
            "vehicle": {"url": self.link.url, "system_id": self.link.target_system,
                        "component_id": self.link.target_component},
            "map": self.map.name,
            "axes": list(self.config.axes),
            "duration_s": self.config.duration_s,
            "telemetry_rates_hz": {"requested": {STREAM_NAMES[k]: v
                                                 for k, v in STREAM_RATES_HZ.items()},
                                   "measured": self.rates_hz},
            "settings": {"K": self.config.smesc.gain_k, "beta": self.config.smesc.beta,
                         "rho": self.config.smesc.rho, "eps": self.config.smesc.boundary_eps,
                         "span": self.config.span, "window_s": self.config.window_s,
                         "step": self.config.amplitude,
                         "tilt_max_deg": math.degrees(self.config.tilt_max_rad),
                         "altitude_band_m": self.config.altitude_band_m},
            "end": {"reason": reason, "fault": fault, "on_exit": choice, "held": held,
                    "verified": verified, "problems": problems,
                    "exit_gains": {a: list(g) for a, g in gains.items()}, "readback": readback},
            "flight_s": (self.session.now_ms - self.session.start_ms) * 1e-3
            if self.session is not None else 0.0,
            "wall_s": time.monotonic() - started_wall,
            "updates": self.session.updates if self.session is not None else 0,
            "events": self.session.events if self.session is not None else [],
            "windows": self.session.windows if self.session is not None else [],
            "gain_write_ms": _write_stats(self.session.write_ms if self.session else []),
            "smesc": self.session.summary() if self.session is not None else {},
        }
        return SessionResult(code, reason, doc)

    def _restore(self, gains: dict[str, tuple[float, ...]]) -> list[str]:
        """Verified PARAM_SETs of ``gains``, retried for RECOVERY_S; what failed."""
        wanted = {name: value for axis, values in gains.items()
                  for name, value in zip(self.map.axis(axis).params, values)}
        pending = dict(wanted)
        deadline = time.monotonic() + RECOVERY_S
        problems: dict[str, str] = {}
        while pending and time.monotonic() < deadline:
            # all of them in each round trip (a PARAM_SET is idempotent: resending one the
            # vehicle already took, whose echo was lost, is harmless)
            try:
                verified = self.link.write_params([(self.params[n], v) for n, v in pending.items()])
            except ParamRejected as exc:
                problems[exc.name] = str(exc)
                pending.pop(exc.name, None)          # the vehicle said no: retrying will not help
                continue
            except GcsTimeout as exc:
                for name in pending:
                    problems[name] = str(exc)
                continue
            self.params.update(verified)
            for name in verified:
                pending.pop(name, None)
                problems.pop(name, None)
        for name in pending:
            problems.setdefault(name, "not verified before the recovery deadline")
        return [f"{name}: {text}" for name, text in problems.items()]

    def _hold(self) -> bool:
        try:
            self.link.set_mode("hold", tick=self._tick)
            return True
        except (GcsError, ValueError):
            return False
        finally:
            self._streaming = False

    def _reset_streams(self) -> None:
        """Telemetry back to the vehicle's default rates (interval 0)."""
        for msg_id in STREAM_RATES_HZ:
            try:
                self.link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 0)
            except GcsError:
                pass

    def _read_back(self, gains: dict[str, tuple[float, ...]]) -> dict[str, dict]:
        """Every tuned param read again (PARAM_REQUEST_READ) against what it should be."""
        out = {}
        for axis, values in gains.items():
            for name, value in zip(self.map.axis(axis).params, values):
                try:
                    got = self.link.param_get(name).value
                except GcsError as exc:
                    out[name] = {"wanted": _float32(value), "vehicle": None, "verified": False,
                                 "error": str(exc)}
                    continue
                out[name] = {"wanted": _float32(value), "vehicle": got,
                             "verified": got == _float32(value)}
        return out

    def _draw_progress(self, final: bool = False) -> None:
        stream = self.progress
        session = self.session
        if stream is None or session is None:
            return
        now = time.monotonic()
        if not final and now - self._last_progress < 0.25:
            return
        self._last_progress = now
        width = 24
        flown = (session.now_ms - session.start_ms) * 1e-3
        frac = min(max(flown / self.config.duration_s, 0.0), 1.0)
        filled = round(width * frac)
        costs = " ".join(f"{axis[:3]} J {last:.3g} (best {best:.3g})"
                         for axis, (last, best) in session.live_costs().items())
        stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {flown:5.1f}/"
                     f"{self.config.duration_s:g} s {session.updates:3d} upd | {costs}  ")
        if final:
            stream.write("\n")
        stream.flush()


# ---------------------------------------------------------------------------
# outputs
# ---------------------------------------------------------------------------

def write_outputs(out: Path, result: SessionResult, tuned: dict[str, float], types: dict[str, int],
                  system_id: int, component_id: int) -> None:
    """DIR/tuned.params (QGroundControl), DIR/smesc.json, DIR/smesc_cost.png."""
    from autopilot.tuning.report import plot_smesc_costs

    out.mkdir(parents=True, exist_ok=True)
    text = format_qgc_entries(((name, _float32(value), types[name]) for name, value in tuned.items()),
                              system_id, component_id)
    tmp = out / ".tuned.params.tmp"
    tmp.write_text(text, encoding="utf-8", newline="\n")
    tmp.replace(out / "tuned.params")
    (out / "smesc.json").write_text(json.dumps(result.doc, indent=1, allow_nan=False) + "\n",
                                    encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")         # a session ended before any update: no lines
        plot_smesc_costs(result.doc["smesc"], out / "smesc_cost.png")


# ---------------------------------------------------------------------------
# the CLI (registered as ``quad-tune smesc`` in autopilot.tuning.cli)
# ---------------------------------------------------------------------------

def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--connect", required=True, metavar="URL",
                        help="the vehicle's MAVLink link as pymavlink spells it, e.g. "
                             "udpout:127.0.0.1:18570 (quad-sitl's GCS link) or udpin:0.0.0.0:14550")
    parser.add_argument("--axes", default=",".join(AXES),
                        help=f"comma-separated axes to tune (default {','.join(AXES)})")
    parser.add_argument("--duration", type=float, default=60.0,
                        help="seconds of flight (vehicle time) to tune for (60)")
    parser.add_argument("--map", default="native", metavar="native|FILE",
                        help="which params to tune and their bounds: 'native' (this "
                             "autopilot) or a YAML map (e.g. params/maps/px4_rate.yaml)")
    parser.add_argument("--on-exit", choices=("best", "original"), default=None,
                        help="gains to leave on the vehicle (default: best on a normal end, "
                             "original on a fault or Ctrl-C)")
    parser.add_argument("--signing-key", default=None, metavar="FILE",
                        help="MAVLink 2 signing key (32 raw bytes or 64 hex characters)")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output folder: tuned.params, smesc.json, smesc_cost.png")
    parser.add_argument("--link-timeout", type=float, default=LINK_TIMEOUT_S,
                        help=f"telemetry silence (wall s) that counts as link loss ({LINK_TIMEOUT_S:g})")
    parser.add_argument("--max-tilt", type=float, default=TILT_MAX_DEG,
                        help=f"envelope: largest roll/pitch, deg ({TILT_MAX_DEG:g})")
    parser.add_argument("--max-alt-dev", type=float, default=ALTITUDE_BAND_M,
                        help=f"envelope: largest altitude change from the start, m ({ALTITUDE_BAND_M:g})")
    parser.add_argument("--timeout", type=float, default=1.0,
                        help="per-attempt wait for a PARAM_VALUE / COMMAND_ACK, s (1)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _check_url(url: str) -> None:
    if url.startswith(URL_SCHEMES):
        scheme, _, rest = url.partition(":")
        host, sep, port = rest.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise TunerError(f"bad URL {url!r}: expected {scheme}:HOST:PORT")
        return
    if url.startswith(("/dev/", "COM")):
        return                                        # a serial device (pymavlink's spelling)
    raise TunerError(f"bad URL {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, "
                     "tcp:HOST:PORT or a serial device")


def run_cli(args, stdout: TextIO, stderr: TextIO) -> int:
    """``quad-tune smesc``: exit codes 0 done (best gains on the vehicle, verified), 1 refused
    before anything was written, 3 stopped by a fault (the --on-exit gains restored and
    verified), 4 stopped and the gains could NOT all be verified, 130 Ctrl-C (restored)."""
    axes = tuple(a.strip() for a in args.axes.split(",") if a.strip())
    try:
        unknown = [a for a in axes if a not in AXES]
        if unknown or not axes or len(set(axes)) != len(axes):
            raise TunerError(f"--axes: {args.axes!r}; choose from {','.join(AXES)}")
        if not (math.isfinite(args.duration) and args.duration > 0):
            raise TunerError("--duration must be a positive number of seconds")
        for flag, value in (("--link-timeout", args.link_timeout), ("--max-tilt", args.max_tilt),
                            ("--max-alt-dev", args.max_alt_dev), ("--timeout", args.timeout)):
            if not (math.isfinite(value) and value > 0):
                raise TunerError(f"{flag} must be a positive number")
        _check_url(args.connect)
        tuning_map = load_map(args.map).select(axes)
        key = load_key(args.signing_key) if args.signing_key else None
        config = SessionConfig.from_schema(axes, args.duration, tilt_max_deg=args.max_tilt,
                                           altitude_band_m=args.max_alt_dev)
    except (TunerError, MapError, SigningKeyError, OSError) as exc:
        print(f"quad-tune smesc: {exc}", file=stderr)
        return EXIT_REFUSED
    out = Path(args.out)
    try:
        link = TuningLink(args.connect, signing_key=key, timeout_s=args.timeout)
        link.connect()
    except (GcsError, ValueError, OSError) as exc:
        print(f"quad-tune smesc: cannot reach a vehicle on {args.connect}: {exc}", file=stderr)
        return EXIT_REFUSED
    def on_term(_signum, _frame):
        raise KeyboardInterrupt

    # Ctrl-C must always stop the session (and restore the gains): a process started in the
    # background by a shell (``cmd &``, CI runners) inherits SIGINT ignored, and Python then
    # installs no KeyboardInterrupt handler, so the handler is installed here for the session
    previous = {signal.SIGTERM: signal.signal(signal.SIGTERM, on_term),
                signal.SIGINT: signal.signal(signal.SIGINT, signal.default_int_handler)}
    try:
        tuner = GroundTuner(link, tuning_map, config, args.on_exit, args.link_timeout,
                            progress=None if args.quiet else stderr)
        print(f"quad-tune smesc: vehicle {link.target_system}/{link.target_component} on "
              f"{args.connect}, map {tuning_map.name}, axes {','.join(axes)}, "
              f"{args.duration:g} s", file=stderr, flush=True)
        try:
            result = tuner.run()
        except TunerError as exc:
            print(f"quad-tune smesc: {exc} (nothing was written)", file=stderr)
            return EXIT_REFUSED
        except GcsError as exc:
            print(f"quad-tune smesc: {exc} (nothing was written)", file=stderr)
            return EXIT_REFUSED
        except KeyboardInterrupt:
            print("\nquad-tune smesc: interrupted before the session started (nothing was "
                  "written)", file=stderr)
            return EXIT_INTERRUPTED
        best = tuner.session.best_gains() if tuner.session is not None else tuner.original
        tuned = {name: value for axis, gains in best.items()
                 for name, value in zip(tuning_map.axis(axis).params, gains)}
        types = {name: p.param_type for name, p in tuner.params.items()}
        write_outputs(out, result, tuned, types, link.target_system, link.target_component)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        link.close()
    end = result.doc["end"]
    rates = ", ".join(f"{k} {v:.0f} Hz" for k, v in result.doc["telemetry_rates_hz"]["measured"].items())
    print(f"quad-tune smesc: {result.reason}; {result.doc['updates']} updates in "
          f"{result.doc['flight_s']:.1f} s of flight (telemetry {rates})", file=stdout)
    for axis, entry in result.doc["smesc"].items():
        best = entry["best_cost"]
        first = next((c for c in entry["cost_history"] if c is not None), None)
        print(f"  {axis}: J first {first if first is None else f'{first:.4g}'}, best "
              f"{best if best is None else f'{best:.4g}'}; best gains "
              + ", ".join(f"{n}={v:.5g}" for n, v in zip(entry["params"], entry["best_gains"])),
              file=stdout)
    state = "verified" if end["verified"] else "NOT VERIFIED"
    print(f"  on the vehicle now: the {end['on_exit']} gains ({state}); "
          f"{'holding' if end['held'] else 'HOLD not confirmed'}", file=stdout)
    for problem in end["problems"]:
        print(f"  problem: {problem}", file=stderr)
    print(f"  wrote {out / 'tuned.params'}, {out / 'smesc.json'}, {out / 'smesc_cost.png'}",
          file=stdout)
    if result.exit_code == EXIT_UNVERIFIED:
        print("quad-tune smesc: the gains on the vehicle could not all be verified: check "
              "them before flying on (the readback in smesc.json says which)", file=stderr)
    elif result.exit_code != EXIT_OK:
        print(f"quad-tune smesc: stopped: {result.reason}", file=stderr)
    return result.exit_code


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="quad-tune smesc", description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    return run_cli(parser.parse_args(argv), sys.stdout, sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
