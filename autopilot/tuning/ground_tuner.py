"""``quad-tune smesc --connect URL``: SMESC on a flying vehicle's gains, from the ground.

Standard MAVLink only, so any vehicle that exposes its PID gains as params can be tuned; PX4
and this autopilot are told apart (:mod:`autopilot.tuning.ground_link`). This module runs a
session (:class:`GroundTuner`); the session's law and schedule are in
:mod:`autopilot.tuning.ground_session` (pure), the link and the set-points in
:mod:`autopilot.tuning.ground_link`, the command line in :mod:`autopilot.tuning.ground_cli`.

* **telemetry:** ATTITUDE, ATTITUDE_TARGET and LOCAL_POSITION_NED, asked for with
  MAV_CMD_SET_MESSAGE_INTERVAL at :data:`STREAM_RATES_HZ`. ATTITUDE (the cost's samples) and
  LOCAL_POSITION_NED (the altitude hold) must reach :data:`RATE_TOLERANCE` of the rates asked
  for, measured in the vehicle's own time. ATTITUDE_TARGET has no floor: PX4 sends it only when
  its set-point changes (125 Hz from its own controllers, once per set-point in OFFBOARD);
  where it comes it places the attitude steps and shows the hover thrust;
* **phases:** the attitude axes together (attitude or body-rate steps, by the map), or in the
  map's groups (``phases``: yaw apart on PX4), then altitude on its own (position
  set-points), each for ``--duration`` of flight, in OFFBOARD;
* **thrust:** PX4 flies an attitude target's thrust as given and an ignored thrust as zero,
  so in the attitude phase every set-point carries the thrust of a ground-side altitude hold
  (:class:`autopilot.gcs.thrust_hold.ThrustHold`) around the vehicle's hover thrust (the
  ATTITUDE_TARGET thrust it reports in its hover, else MPC_THR_HOVER), tilt-compensated; no
  position target is ever mixed in. The altitude phase flies position set-points only;
* **gains:** read with PARAM_REQUEST_READ (REAL32 only), written with verified PARAM_SETs (an
  axis's three at once), zero gains held at zero.

Safety: a tilt and altitude envelope from telemetry; a breach, link loss (no telemetry for
``link_timeout_s`` of wall time), a rejected PARAM_SET, the vehicle leaving OFFBOARD or
disarming, or Ctrl-C/SIGTERM stop the excitation, restore the chosen gains with verified
PARAM_SETs, command HOLD and read every tuned param back.
"""

from __future__ import annotations

import math
import signal
import statistics
import struct
import time
from dataclasses import dataclass, replace
from typing import TextIO

from pymavlink.dialects.v20 import common as mavlink

from autopilot.gcs.client import PX4_MAIN_MODE_OFFBOARD, GcsClient, GcsError, GcsTimeout, Param, ParamRejected
from autopilot.gcs.drift_hold import DriftHold
from autopilot.gcs.thrust_hold import ThrustHold
from autopilot.tuning.ground_link import (
    NATIVE,
    LinkLost,
    LinkWatchdog,
    Setpoints,
    TunerError,
    VehicleProfile,
)
from autopilot.tuning.ground_session import GroundSession, SessionConfig, Target, phases
from autopilot.tuning.tuning_map import MapError, TuningMap
from simlink.contract.frames import quaternion_to_euler

# telemetry the session needs, Hz of vehicle time: the attitude loops' step responses rise in
# ~0.1 s (a rate step in ~0.05 s), so 250 Hz puts ~25 (~12) samples on the rise and the
# trapezoid ISE within a few % of the 1 kHz onboard integral; altitude rises in ~1 s and the
# ground-side altitude hold runs on LOCAL_POSITION_NED
STREAM_RATES_HZ = {mavlink.MAVLINK_MSG_ID_ATTITUDE: 250.0,
                   mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 250.0,
                   mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0}
STREAM_NAMES = {mavlink.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
                mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: "ATTITUDE_TARGET",
                mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED"}
RATE_FLOORED = ("ATTITUDE", "LOCAL_POSITION_NED")   # ATTITUDE_TARGET: no floor (PX4: on change)
RATE_TOLERANCE = 0.8           # a floored stream below 80 % of the rate asked for is refused
RATE_CHECK_S = 0.5             # vehicle seconds of telemetry the rates are measured on
STREAM_PERIOD_MS = 20          # offboard set-points every 20 ms of vehicle time (PX4: > 2 Hz),
                               # each with the altitude hold's thrust
ECHO_TIMEOUT_S = 1.0           # an attitude step not echoed by ATTITUDE_TARGET after this
                               # long (wall clock: a busy ground station reads telemetry late,
                               # so vehicle time cannot tell a lost step from a late read): fault
LINK_TIMEOUT_S = 0.5           # no telemetry for this long (wall clock): link lost
RECOVERY_S = 15.0              # how long restoring the gains is retried after a fault
HOVER_SAMPLES_MIN = 3          # ATTITUDE_TARGET thrusts that make a hover-thrust estimate
PRESTREAM_S = 0.3              # set-points streamed (wall) before OFFBOARD is selected
# where a rate or altitude step happens after it is sent (no stream echoes those set-points):
# the tuner sends right after reading an ATTITUDE sample, which is on average half its 4 ms
# period old; the link adds well under 1 ms on one machine. A constant, so it does not depend
# on the gains (SMESC compares windows); a slow radio link would add its own
STEP_LATENCY_MS = 2.0

EXIT_OK, EXIT_REFUSED, EXIT_USAGE, EXIT_ABORTED, EXIT_UNVERIFIED = 0, 1, 2, 3, 4
EXIT_INTERRUPTED = 130


def _float32(value: float) -> float:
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
    """Runs one session on a connected :class:`~autopilot.gcs.client.GcsClient` (see the
    module docstring): the phases of ``config.axes``, each a :class:`GroundSession`."""

    def __init__(self, link: GcsClient, tuning_map: TuningMap, config: SessionConfig,
                 on_exit: str | None = None, link_timeout_s: float = LINK_TIMEOUT_S,
                 progress: TextIO | None = None, profile: VehicleProfile = NATIVE):
        self.link = link
        self.map = tuning_map.select(config.axes)
        self.config = config
        self.on_exit = on_exit
        self.link_timeout_s = link_timeout_s
        self.progress = progress
        self.profile = profile
        self.setpoints = Setpoints(link)
        self.session: GroundSession | None = None    # the phase flying now
        self.finished: list[GroundSession] = []      # the phases flown before it
        self.params: dict[str, Param] = {}          # the tuned params, as last verified
        self.original: dict[str, tuple[float, ...]] = {}
        self.hold: ThrustHold | None = None
        self.hover: dict = {}
        self._base: Target | None = None
        self._origin_ne = (0.0, 0.0)                 # the altitude phase's horizontal hold
        self._last_sent_ms: int | None = None
        self._last_sent_wall = 0.0
        self._telemetry_ms = 0
        self._counts: dict[str, list[int]] = {}     # name -> [count, first_ms, last_ms]
        self._hover_samples: list[float] | None = None
        self._landed_state: int | None = None
        self._last_progress = 0.0
        self._streaming = False
        self._attitude = (0.0, 0.0)
        self._yaw = 0.0
        self.drift = DriftHold() if profile.drift_hold else None
        self.drift_range = {"max_trim_deg": 0.0, "max_distance_m": 0.0}
        self._echo_since: dict[tuple[str, int], float] = {}
        self.rates_hz: dict[str, float] = {}
        self.altitude_range_m = [math.inf, -math.inf]    # flown while set-points streamed
        self._start_altitude_m: float | None = None
        self._subscription = link.subscribe(
            self._on_message, ("ATTITUDE", "ATTITUDE_TARGET", "LOCAL_POSITION_NED",
                               "EXTENDED_SYS_STATE"))
        self.watchdog = LinkWatchdog(link, link_timeout_s, self._stream)

    def close(self) -> None:
        self.watchdog.close()
        self.link.unsubscribe(self._subscription)

    # -- messages -------------------------------------------------------------------------
    def _on_message(self, msg) -> None:
        kind = msg.get_type()
        if kind == "EXTENDED_SYS_STATE":
            self._landed_state = msg.landed_state
            return
        self.watchdog.heard()
        t_ms = msg.time_boot_ms
        if kind != "ATTITUDE_TARGET":          # (PX4 stamps it with its set-point's time)
            self._telemetry_ms = max(self._telemetry_ms, t_ms)
        count = self._counts.setdefault(kind, [0, t_ms, t_ms])
        count[0] += 1
        count[2] = t_ms
        session = self.session
        if kind == "ATTITUDE":
            self._attitude, self._yaw = (msg.roll, msg.pitch), msg.yaw
            if session is not None:
                session.on_attitude(t_ms, msg.roll, msg.pitch, msg.yaw,
                                    (msg.rollspeed, msg.pitchspeed, msg.yawspeed))
        elif kind == "LOCAL_POSITION_NED":
            if self._streaming:
                self.altitude_range_m = [min(self.altitude_range_m[0], -msg.z),
                                         max(self.altitude_range_m[1], -msg.z)]
            if self.hold is not None and self._base is not None:
                self.hold.update(t_ms * 1e-3, -msg.z, -msg.vz, self._base.altitude_m)
            if session is not None:
                self._hold_drift(session, msg)
                session.on_position(t_ms, -msg.z)
        else:
            if self._hover_samples is not None:
                self._hover_samples.append(msg.thrust)
            if session is not None:
                roll, pitch, yaw = quaternion_to_euler(*msg.q)
                session.on_attitude_target(t_ms, roll, pitch, yaw, msg.thrust)
        self._stream()

    def _hold_drift(self, session: GroundSession, msg) -> None:
        """The horizontal hold's trim (:mod:`autopilot.gcs.drift_hold`) into the attitude
        set-points (not the altitude phase's position ones, nor body-rate steps)."""
        if self.drift is None or "altitude" in session.config.axes or session.config.rate_steps:
            return
        roll, pitch = self.drift.update(msg.time_boot_ms * 1e-3, msg.x, msg.y, msg.vx, msg.vy, self._yaw)
        session.set_trim(roll, pitch)
        north0, east0 = self.drift.origin
        r = self.drift_range
        r["max_trim_deg"] = max(r["max_trim_deg"], math.degrees(math.hypot(roll, pitch)))
        r["max_distance_m"] = max(r["max_distance_m"], math.hypot(msg.x - north0, msg.y - east0))

    def _altitude_phase(self) -> bool:
        """Position set-points: in the altitude phase, and before a session that starts with
        it (the vehicle never flies an attitude target it does not need)."""
        if self.session is None:
            return phases(self.config.axes, self.map.phases)[0] == ("altitude",)
        return "altitude" in self.session.config.axes

    def _stream(self, force: bool = False) -> None:
        """The offboard set-points: every STREAM_PERIOD_MS of vehicle time, at once after a
        step, and (while the vehicle's clock stalls) every STREAM_PERIOD_MS of wall time."""
        if not self._streaming or self._base is None:
            return
        session = self.session
        changed = session is not None and session.target_changed()
        now_wall = time.monotonic()
        due = (self._last_sent_ms is None
               or self._telemetry_ms - self._last_sent_ms >= STREAM_PERIOD_MS
               or now_wall - self._last_sent_wall >= STREAM_PERIOD_MS * 1e-3)
        if not (force or changed or due):
            return
        self._last_sent_ms = self._telemetry_ms
        self._last_sent_wall = now_wall
        if self._altitude_phase():
            # the vehicle's own altitude loop, by position set-points only
            target = session.target() if session is not None else self._base
            self.setpoints.position(*self._origin_ne, target.altitude_m, target.yaw_rad)
            return
        thrust = self.hold.thrust(*self._attitude)
        if session is not None and session.config.rate_steps:
            rates = session.rates()
            self.setpoints.rates(rates.roll_rad_s, rates.pitch_rad_s, rates.yaw_rad_s, thrust)
            return
        target = session.target() if session is not None else self._base
        self.setpoints.attitude(target.roll_rad, target.pitch_rad, target.yaw_rad, thrust)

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
                except GcsTimeout as exc:
                    # PX4 does not answer a read of a param it does not have
                    raise TunerError(f"the map names {name} (axis {entry.axis}), but the "
                                     f"vehicle did not answer a read of it (no such "
                                     f"parameter?): {exc}") from None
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
            result = self.link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate)
            if result != mavlink.MAV_RESULT_ACCEPTED:
                raise TunerError(f"the vehicle refused {STREAM_NAMES[msg_id]} at {rate:g} Hz "
                                 f"(MAV_CMD_SET_MESSAGE_INTERVAL: result {result})")

    def _measure_rates(self) -> None:
        """The rates received, in vehicle time, over RATE_CHECK_S (after a settle); the
        ATTITUDE_TARGET thrusts of the hover meanwhile."""
        self.link.poll(0.1)
        self._counts.clear()
        self._hover_samples = []
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            self.link.poll(0.05)
            spans = [self._counts[n][2] - self._counts[n][1] for n in RATE_FLOORED
                     if n in self._counts]
            if len(spans) == len(RATE_FLOORED) and min(spans) >= RATE_CHECK_S * 1000:
                break
        for msg_id, wanted in STREAM_RATES_HZ.items():
            name = STREAM_NAMES[msg_id]
            count = self._counts.get(name)
            got = (0.0 if count is None or count[2] <= count[1]
                   else (count[0] - 1) / ((count[2] - count[1]) * 1e-3))
            self.rates_hz[name] = got
            if name in RATE_FLOORED and got < RATE_TOLERANCE * wanted:
                raise TunerError(f"the vehicle streams {name} at {got:.0f} Hz; the session "
                                 f"needs {wanted:g} Hz (at least {RATE_TOLERANCE * wanted:.0f}) "
                                 "-- a slow link or a vehicle that caps the rate")

    def _hover_thrust(self) -> float:
        """The hover thrust: the median ATTITUDE_TARGET thrust of the hover just measured,
        else the vehicle's hover-thrust param (PX4: MPC_THR_HOVER)."""
        samples = [t for t in (self._hover_samples or []) if 0.05 <= t <= 0.95]
        self._hover_samples = None
        if len(samples) >= HOVER_SAMPLES_MIN:
            self.hover = {"thrust": statistics.median(samples), "source": "ATTITUDE_TARGET",
                          "samples": len(samples)}
            return self.hover["thrust"]
        name = self.profile.hover_param
        if name is not None:
            try:
                value = float(self.link.param_get(name).value)
            except (ParamRejected, GcsTimeout):
                value = math.nan
            if 0.05 <= value <= 0.95:
                self.hover = {"thrust": value, "source": name, "samples": 0}
                return value
        raise TunerError("cannot tell the vehicle's hover thrust (no ATTITUDE_TARGET thrust "
                         "in its hover" + (f", no {name}" if name else "") + "): every "
                         "attitude set-point needs one (an ignored thrust is zero thrust)")

    def _capture_base(self) -> Target:
        state = self.link.state
        att, pos = state.attitude, state.local_position
        if att is None or pos is None:
            raise TunerError("no ATTITUDE / LOCAL_POSITION_NED from the vehicle")
        self._origin_ne = (pos.x, pos.y)
        return Target(0.0, 0.0, att.yaw, -pos.z)

    def _enter_offboard(self) -> None:
        self._streaming = True
        end = time.monotonic() + PRESTREAM_S          # a set-point stream before OFFBOARD
        while time.monotonic() < end:
            self._stream()
            self.link.poll(0.02)
        self.link.set_mode("offboard")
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
            self.hold = ThrustHold(self._hover_thrust())
            self._base = self._capture_base()
            self._start_altitude_m = self._base.altitude_m
        except BaseException:
            self._reset_streams()          # refused: leave the vehicle's telemetry as it was
            raise
        started_wall = time.monotonic()
        reason, fault = "done", False
        try:
            self._enter_offboard()
            for axes in phases(self.config.axes, self.map.phases):
                reason, fault = self._phase(axes)
                if fault:
                    break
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

    def _phase(self, axes: tuple[str, ...]) -> tuple[str, bool]:
        """One phase: a session on ``axes`` from where the vehicle is now."""
        if self.session is not None:
            self.finished.append(self.session)
            self.session = None
        state = self.link.state
        base = self._base
        if "altitude" in axes and state.local_position is not None:
            pos = state.local_position
            self._origin_ne = (pos.x, pos.y)
            base = replace(base, altitude_m=-pos.z)
            self._base = base
        config = replace(self.config, axes=axes)
        self.session = GroundSession(config, self.map.select(axes), self.original,
                                     self._telemetry_ms, base)
        self.watchdog.armed = True
        return self._loop()

    def _loop(self) -> tuple[str, bool]:
        session = self.session
        link = self.link
        while True:
            link.poll(0.02)
            if self.watchdog.silent_s() > self.link_timeout_s:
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
            self.params.update(self.link.param_set_many(writes))

    def sessions(self) -> list[GroundSession]:
        return self.finished + ([self.session] if self.session is not None else [])

    def best_gains(self) -> dict[str, tuple[float, ...]]:
        """Per axis the best gains of the phase that tuned it, else the original ones."""
        best = dict(self.original)
        for session in self.sessions():
            best.update(session.best_gains())
        return best

    def _exit_gains(self, fault: bool) -> tuple[str, dict[str, tuple[float, ...]]]:
        choice = self.on_exit or ("original" if fault else "best")
        if choice == "best" and self.sessions():
            return choice, self.best_gains()
        return "original", dict(self.original)

    def _finish(self, reason: str, fault: bool, started_wall: float) -> SessionResult:
        """Stop exciting, restore, hold, read back; the result document."""
        previous = {sig: signal.signal(sig, signal.SIG_IGN)
                    for sig in (signal.SIGINT, signal.SIGTERM)}   # a restore is not interrupted
        self.watchdog.armed = False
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
        return SessionResult(code, reason, self._document(reason, fault, choice, held, verified,
                                                          problems, gains, readback, started_wall))

    def _document(self, reason, fault, choice, held, verified, problems, gains, readback,
                  started_wall) -> dict:
        sessions = self.sessions()
        cfg = self.config
        smesc, events, windows, write_ms, phase_docs = {}, [], [], [], []
        for session in sessions:
            smesc.update(session.summary())
            events += session.events
            windows += session.windows
            write_ms += session.write_ms
            phase_docs.append({"axes": list(session.config.axes),
                               "excitation": ("altitude" if "altitude" in session.config.axes
                                              else session.config.excitation),
                               "flight_s": (session.now_ms - session.start_ms) * 1e-3,
                               "updates": session.updates})
        return {
            "vehicle": {"url": self.link.url, "system_id": self.link.target_system,
                        "component_id": self.link.target_component,
                        "autopilot": self.profile.name},
            "map": self.map.name,
            "axes": list(cfg.axes),
            "duration_s": cfg.duration_s,
            "phases": phase_docs,
            "telemetry_rates_hz": {"requested": {STREAM_NAMES[k]: v
                                                 for k, v in STREAM_RATES_HZ.items()},
                                   "measured": self.rates_hz},
            "hover_thrust": self.hover,
            "drift_hold": (self.drift_range | {"origin_ne_m": list(self.drift.origin or ())}
                           if self.drift is not None else None),
            "altitude_m": {"start": self._start_altitude_m,      # (LOCAL_POSITION_NED, up)
                           **{k: v if math.isfinite(v) else None
                              for k, v in zip(("min", "max"), self.altitude_range_m)}},
            "settings": {"K": cfg.smesc.gain_k, "beta": cfg.smesc.beta, "rho": cfg.smesc.rho,
                         "eps": cfg.smesc.boundary_eps, "span": cfg.span,
                         "excitation": cfg.excitation, "window_s": cfg.window_s,
                         "step": cfg.amplitude, "tilt_max_deg": math.degrees(cfg.tilt_max_rad),
                         "altitude_band_m": cfg.altitude_band_m,
                         "step_latency_ms": cfg.step_latency_ms},
            "end": {"reason": reason, "fault": fault, "on_exit": choice, "held": held,
                    "verified": verified, "problems": problems,
                    "exit_gains": {a: list(g) for a, g in gains.items()}, "readback": readback},
            "flight_s": sum(p["flight_s"] for p in phase_docs),
            "wall_s": time.monotonic() - started_wall,
            "updates": sum(p["updates"] for p in phase_docs),
            "events": events,
            "windows": windows,
            "gain_write_ms": _write_stats(write_ms),
            "smesc": smesc,
        }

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
                verified = self.link.param_set_many([(self.params[n], v) for n, v in pending.items()])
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
            self.link.set_mode("hold")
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
