"""The onboard logger, as PX4's logger module: samples the flight stack on simulated time at
PX4-like rates and writes a ULog (:mod:`autopilot.logger.ulog`) into the log directory's
current file (:mod:`autopilot.logger.log_directory`).

The process calls :meth:`FlightLogger.on_step` after every sim step, once the step's answer
is out and its bookkeeping done (off the lockstep's critical path, as the telemetry
streams). Between samples that is one comparison; every :data:`TICK_US` of simulated time
(50 Hz) it samples (:mod:`autopilot.logger.topics`):

=========================================================================  ===============
vehicle_attitude, _attitude_setpoint, _angular_velocity, _rates_setpoint,  every tick, 50 Hz
actuator_outputs, actuator_motors
vehicle_local_position, _local_position_setpoint                           every 2nd, 25 Hz
vehicle_global_position, battery_status                                    every 10th, 5 Hz
vehicle_status                                                             on change, else 2 Hz
smesc_status                                                               on an update, else 2 Hz
=========================================================================  ===============

PX4's defaults are slower (attitude 20 Hz, local position 10 Hz: logged_topics.cpp). Every
timestamp is the simulator's ``time_usec``; the log starts at the first sim frame, with the
params as they are then; each accepted param change is logged (``P``) at the next tick,
each STATUSTEXT the vehicle sends as a logged text (``L``, :meth:`FlightLogger.log_text`).
A simulator restart (time going backwards) is a new flight: the log is archived and a new
one started, so timestamps never go backwards within a log. Nothing here feeds the flight.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from typing import TYPE_CHECKING

from autopilot.core.control import AXES
from autopilot.logger import topics
from autopilot.logger.log_directory import LogDirectory, UlogFile
from autopilot.logger.ulog import (
    COMPAT_DEFAULT_PARAMETERS,
    file_header,
    flag_bits,
    info_message,
    logging_message,
    parameter_default_message,
    parameter_message,
    sync_message,
)
from autopilot.vehicle.autotune import AXIS_BITS
from autopilot.vehicle.battery import CELLS
from params.names import GAIN_PARAMS
from params.schema import ParamType
from simlink.contract.frames import euler_rates_to_body_rates, euler_to_quaternion
from simlink.contract.geodesy import ned_to_geodetic_e7
from simlink.contract.px4 import SEV_ERROR, px4_custom_mode

if TYPE_CHECKING:
    from autopilot.vehicle.flight_stack import FlightStack
    from params.store import ParamStore

TICK_US = 20_000                 # the base sample period: 50 Hz of simulated time
POSITION_EVERY = 2               # ticks: 25 Hz
SLOW_EVERY = 10                  # ticks: 5 Hz
STATUS_EVERY = 25                # ticks: 2 Hz (and on a change)
FLUSH_PERIOD_US = 1_000_000      # on disk (with a sync marker) every second of simulated time
MAX_EARLY_TEXTS = 64             # texts kept from before the first sim frame
_NAN = math.nan
_UNUSED_MOTORS = (_NAN,) * 8     # actuator_motors has 12 controls; NaN: not a motor
_BATTERY_WARNING = {"ok": 0, "low": 1, "critical": 2, "emergency": 3}


def _typed(defn, value) -> int | float:
    """A param's value as ULog types it: int32_t for INT32, float for FLOAT."""
    return float(value) if defn.type is ParamType.FLOAT else int(value)


def _exp(value: float) -> float:
    """e^value, NaN for a non-finite or overflowing value (SMESC's target e^g)."""
    return math.exp(value) if math.isfinite(value) and value < 700.0 else _NAN


class FlightLogger:
    """Writes this run's ULog: ``info`` is ``(key, value, C type or None for a string)``
    triples for the ``I`` messages (sys_name, ver_sw, sys_uuid ... : the process's identity)."""

    def __init__(self, stack: FlightStack, store: ParamStore, directory: LogDirectory,
                 info: Sequence[tuple[str, object, str | None]], system_id: int,
                 component_id: int = 1):
        self.stack = stack
        self.store = store
        self.directory = directory
        self.info = tuple(info)
        self.system_id = system_id
        self.component_id = component_id
        self.file: UlogFile | None = None
        self.enabled = True
        self.dropped_ticks = 0           # ticks whose samples could not be encoded
        self.logs_started = 0
        self._tick_us = -1               # the last tick; on_step returns at once until
        self._next_us = -1               # the next one is due
        self._ticks = 0
        self._restarts = stack.restarts
        self._early_texts: list[tuple[int, int, str]] = []
        self._status = None              # (armed, mode, user mode, failsafe) last logged
        self._armed_time_us = 0
        self._nav_state_us = 0
        self._smesc_updates = -1
        self._param_version = 0
        self._last_flush_us = 0
        self._pack = {}

    # -- the per-step entry -------------------------------------------------------------
    def on_step(self, t_us: int) -> None:
        """After the sim step at ``t_us``: sample if a tick is due."""
        if self._tick_us <= t_us < self._next_us:
            return
        if not self.enabled:
            self._tick_us, self._next_us = t_us, t_us + (1 << 62)
            return
        try:
            self._tick(t_us)
        except OSError as exc:           # a full disk must not take the vehicle down
            self._fail(exc)

    def log_text(self, severity: int, text: str) -> None:
        """A STATUSTEXT the vehicle sent, as a logged text (``L``) at the last sim time."""
        stamp = max(int(self.stack.last_time_us or 0), self._tick_us, 0)
        if self.file is None:
            if self.enabled and len(self._early_texts) < MAX_EARLY_TEXTS:
                self._early_texts.append((severity, stamp, text))
            return
        try:
            self.file.write(logging_message(severity, stamp, text))
        except OSError as exc:
            self._fail(exc)

    def flush(self) -> int:
        """Everything logged so far on disk; returns the log's size."""
        return self.file.flush() if self.file is not None else 0

    def close(self) -> None:
        if self.file is not None:
            try:
                self.file.write(sync_message())
                self.file.close()
            except OSError as exc:
                self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        """The log cannot be written (a full disk): logging stops, the flight goes on."""
        self.enabled = False
        self.stack.report(SEV_ERROR, f"Logging stopped: {exc}"[:100])
        file, self.file = self.file, None
        if file is not None:
            try:
                file.close()
            except OSError:
                pass

    # -- the log's start ----------------------------------------------------------------
    def _start(self, t_us: int) -> None:
        """Open a new log at ``t_us``: header, definitions, subscriptions, early texts."""
        self.file = self.directory.open_current()
        self.logs_started += 1
        store = self.store
        values = {d.name: _typed(d, store.get(d.name)) for d in store.schema}
        defaults = {d.name: _typed(d, d.default) for d in store.schema
                    if values[d.name] != _typed(d, d.default)}
        parts = [file_header(t_us), flag_bits(compat=COMPAT_DEFAULT_PARAMETERS if defaults else 0)]
        parts += [topic.format_message() for topic in topics.TOPICS]
        parts += [info_message(key, value, ctype) for key, value, ctype in self.info]
        parts += [parameter_message(name, value) for name, value in values.items()]
        parts += [parameter_default_message(name, value) for name, value in defaults.items()]
        parts += [topic.subscription(msg_id) for msg_id, topic in enumerate(topics.TOPICS)]
        self._pack = {topic.name: topic.packer(msg_id) for msg_id, topic in enumerate(topics.TOPICS)}
        parts += [logging_message(sev, max(stamp, t_us), text) for sev, stamp, text in self._early_texts]
        self._early_texts.clear()
        self.file.write(b"".join(parts))
        self.file.flush()
        self._param_version = store.version
        self._restarts = self.stack.restarts
        self._ticks = 0
        self._status = None
        self._smesc_updates = -1
        self._last_flush_us = t_us

    # -- one tick -----------------------------------------------------------------------
    def _tick(self, t_us: int) -> None:
        stack = self.stack
        if self.file is None or t_us < self._tick_us or stack.restarts != self._restarts:
            self._start(t_us)            # the first frame, or a simulator restart
        self._tick_us = t_us
        self._next_us = t_us - t_us % TICK_US + TICK_US
        tick = self._ticks
        self._ticks = tick + 1
        try:
            parts = self._samples(t_us, tick)
        except (struct.error, ValueError, OverflowError):
            # a non-finite or out-of-range value some field cannot hold (a diverged
            # simulation): this tick's samples are dropped, the log goes on
            self.dropped_ticks += 1
            parts = []
        version = self.store.version
        if version != self._param_version:
            # after this tick's samples: a reader stamps a change with the last sample's time
            store = self.store
            schema = store.schema
            parts += [parameter_message(name, _typed(schema[name], store.get(name)))
                      for name in store.changed_since(self._param_version)]
            self._param_version = version
        if parts:
            self.file.write(b"".join(parts))
        if t_us - self._last_flush_us >= FLUSH_PERIOD_US:
            self._last_flush_us = t_us
            self.file.write(sync_message())
            self.file.flush()

    def _samples(self, t_us: int, tick: int) -> list[bytes]:
        stack = self.stack
        pack = self._pack
        parts = []
        est = stack.last_estimate
        sp = stack.last_setpoint
        commander = stack.commander
        if est is not None:
            sample_us = est.timestamp_us
            roll, pitch, yaw = est.euler_rad
            parts.append(pack["vehicle_attitude"](t_us, sample_us, *euler_to_quaternion(roll, pitch, yaw)))
            parts.append(pack["vehicle_angular_velocity"](
                t_us, sample_us, *euler_rates_to_body_rates(roll, pitch, *est.euler_rate_rad_s)))
            if sp is not None:
                parts += self._setpoints(t_us, roll, pitch, sp)
            if tick % POSITION_EVERY == 0:
                parts += self._position(t_us, sample_us, est, sp)
            if tick % SLOW_EVERY == 0:
                parts.append(self._global_position(t_us, sample_us, est))
        controls = stack.last_reply.controls
        armed = commander.armed
        parts.append(pack["actuator_outputs"](t_us, 4, *controls))
        motors = controls[:4] if armed else (_NAN,) * 4
        parts.append(pack["actuator_motors"](t_us, t_us, 0, *motors, *_UNUSED_MOTORS))
        if tick % SLOW_EVERY == 0:
            battery = stack.battery.state
            parts.append(pack["battery_status"](
                t_us, battery.voltage_v, -1.0, -1.0, battery.remaining, CELLS, True, 1,
                _BATTERY_WARNING.get(commander.battery_level, 0)))
        status = self._vehicle_status(t_us, tick)
        if status is not None:
            parts.append(status)
        smesc = self._smesc_status(t_us, tick)
        if smesc is not None:
            parts.append(smesc)
        return parts

    def _setpoints(self, t_us: int, roll: float, pitch: float, sp) -> list[bytes]:
        """vehicle_attitude_setpoint and vehicle_rates_setpoint. The cascade has no rate loop
        (the angle PIDs give torques, paper §2.2): the rates set-point is what the angle
        loops' derivative terms track, the set-point's yaw-rate feed-forward (0 for a hold),
        in body axes."""
        stack = self.stack
        out = stack.last_control if stack.commander.armed else None
        if out is not None:
            att_sp = out.attitude_setpoint_rad
            thrust_max = 4.0 * stack.controller.mixer.rotor_thrust_max_n
            thrust = min(max(out.thrust_n / thrust_max, 0.0), 1.0)
        else:
            att_sp = (sp.roll_rad, sp.pitch_rad, sp.yaw_rad)
            thrust = 0.0
        yaw_rate = sp.yaw_rate_rad_s
        pack = self._pack
        return [pack["vehicle_attitude_setpoint"](t_us, yaw_rate, *euler_to_quaternion(*att_sp),
                                                  0.0, 0.0, -thrust),
                pack["vehicle_rates_setpoint"](
                    t_us, *euler_rates_to_body_rates(roll, pitch, 0.0, 0.0, yaw_rate),
                    0.0, 0.0, -thrust)]

    def _position(self, t_us: int, sample_us: int, est, sp) -> list[bytes]:
        """vehicle_local_position, and the set-point flown: NaN where it controls nothing
        (no horizontal position in attitude mode, no altitude under an offboard thrust)."""
        home = self.stack.home
        north, east, down = est.position_ned_m
        parts = [self._pack["vehicle_local_position"](
            t_us, sample_us, north, east, down, *est.velocity_ned_m_s, est.euler_rad[2],
            home.latitude_deg, home.longitude_deg, home.altitude_amsl_m,
            True, True, True, True, True, True)]
        if sp is not None:
            horizontal = sp.mode == "position"
            vertical = sp.thrust_n is None
            parts.append(self._pack["vehicle_local_position_setpoint"](
                t_us, sp.north_m if horizontal else _NAN, sp.east_m if horizontal else _NAN,
                -sp.altitude_m if vertical else _NAN, sp.north_m_s if horizontal else _NAN,
                sp.east_m_s if horizontal else _NAN, -sp.up_m_s if vertical else _NAN,
                sp.yaw_rad, sp.yaw_rate_rad_s))
        return parts

    def _global_position(self, t_us: int, sample_us: int, est) -> bytes:
        lat_e7, lon_e7, alt_mm = ned_to_geodetic_e7(*est.position_ned_m, self.stack.home)
        return self._pack["vehicle_global_position"](t_us, sample_us, lat_e7 * 1e-7,
                                                     lon_e7 * 1e-7, alt_mm * 1e-3, True, True)

    def _vehicle_status(self, t_us: int, tick: int) -> bytes | None:
        commander = self.stack.commander
        state = (commander.armed, commander.mode, commander.user_mode, commander.failsafe is not None)
        last = self._status
        if state == last and tick % STATUS_EVERY:
            return None                  # (the common case: compared before any encoding)
        armed, mode, user_mode, failsafe = state
        if last is None or mode != last[1]:
            self._nav_state_us = t_us
        if armed and (last is None or not last[0]):
            self._armed_time_us = t_us
        self._status = state
        custom_mode = commander.custom_mode
        try:
            user_custom_mode = px4_custom_mode(user_mode)
        except KeyError:
            user_custom_mode = custom_mode
        return self._pack["vehicle_status"](
            t_us, self._armed_time_us, self._nav_state_us,
            topics.ARMING_STATE_ARMED if armed else topics.ARMING_STATE_DISARMED,
            topics.nav_state(custom_mode), topics.nav_state(user_custom_mode), failsafe,
            topics.VEHICLE_TYPE_ROTARY_WING, False, topics.MAV_TYPE_QUADROTOR, self.system_id,
            self.component_id)

    def _smesc_status(self, t_us: int, tick: int) -> bytes | None:
        stack = self.stack
        session = stack.autotune_session()
        updates = session.updates if session is not None else 0
        if updates == self._smesc_updates and tick % STATUS_EVERY:
            return None
        self._smesc_updates = updates
        store = self.store
        gains = [[float(store.get(name)) for name in GAIN_PARAMS[axis]] for axis in AXES]
        cost, target, sliding, counts = [], [], [], []
        for axis in AXES:
            record = session.records.get(axis) if session is not None else None
            if record is not None and record.cost_history:
                cost.append(record.cost_history[-1])
                target.append(_exp(record.g_history[-1]))
                sliding.append(record.s_history[-1])
                counts.append(min(len(record.cost_history), 0xFFFF))
            else:
                cost.append(_NAN)
                target.append(_NAN)
                sliding.append(_NAN)
                counts.append(0)
        mask = sum(AXIS_BITS[axis] for axis in session.axes) if session is not None else 0
        return self._pack["smesc_status"](
            t_us, *(g[0] for g in gains), *(g[1] for g in gains), *(g[2] for g in gains),
            *cost, *target, *sliding, *counts, int(stack.autotune is not None), mask)
