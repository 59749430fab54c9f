"""The vehicle's per-step logic, between the sim link and the controllers. No sockets.

:meth:`FlightStack.handle_sim_frame` is called once per received simulator frame and
returns the HIL_ACTUATOR_CONTROLS to answer with. It owns the lockstep rules of docs/protocol.md:

* the only clock is the frame's ``time_usec``;
* a repeated ``time_usec`` (the simulator re-sent a frame whose answer was lost) is
  answered with the same output, without integrating anything twice;
* ``time_usec`` going backwards means the simulator restarted: controllers reset, and the
  event is reported.

Accepted param changes are applied here, at the start of a new step — the loop's one safe
point (params/README.md).
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from autopilot.core.control import ControllerGains, FlightController
from autopilot.core.estimator import estimate_from_hil, state_status
from autopilot.core.sensor_estimator import EstimatorConfig, EstimatorStatus, GpsReading, SensorEstimator
from autopilot.vehicle.autotune import SmescAutotune
from autopilot.vehicle.battery import SimulatedBattery
from autopilot.vehicle.commander import Commander
from autopilot.vehicle.geofence import fence_from_items
from autopilot.vehicle.mission import FENCE, MISSION, MissionStore, plan_from_items
from simlink.contract.airframe import NOMINAL, QuadrotorParams
from simlink.contract.geodesy import Home
from simlink.contract.px4 import SEV_CRITICAL, SEV_NOTICE, SEV_WARNING
from simlink.contract.scenario import Scenario
from simlink.contract.wire import (
    HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP,
    MAV_MODE_FLAG_SAFETY_ARMED,
    HilActuatorControls,
    HilSensor,
    HilStateQuaternion,
)

AUTOTUNE_MIN_ALTITUDE_M = 0.5   # SMESC pauses below this (take-off, landing, on the ground)
DT_MIN_S = 1e-5
DT_MAX_S = 0.05
ZERO_CONTROLS = (0.0,) * 16
UNUSED_CONTROLS = ZERO_CONTROLS[4:]   # HIL_ACTUATOR_CONTROLS has 16 channels; 4 motors
_isfinite = math.isfinite
_tnew = tuple.__new__     # NamedTuple construction without the Python-level __new__ frame

LOG_COLUMNS = ("t_s", "roll_sp_rad", "pitch_sp_rad", "yaw_sp_rad", "altitude_sp_m",
               "thrust_n", "torque_roll_nm", "torque_pitch_nm", "torque_yaw_nm",
               "motor1", "motor2", "motor3", "motor4", "armed")
#: the estimate the controllers saw, one row per step (the estimator report of metrics.json)
ESTIMATE_LOG_COLUMNS = ("t_s", "north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s",
                        "roll_rad", "pitch_rad", "yaw_rad")
#: SYS_EST_SRC values
EST_SOURCES = {0: "state", 1: "sensors"}

if TYPE_CHECKING:
    from params.store import ParamStore


@dataclass(frozen=True)
class StackEvent:
    """Something the GCS should hear about (sent as STATUSTEXT by the link layer)."""

    severity: int      # MAV_SEVERITY
    text: str


class FlightStack:
    """Estimator → commander (set-point) → PID cascade → mixer, one simulator step at a time."""

    def __init__(self, params: ParamStore, scenario: Scenario | None = None,
                 airframe: QuadrotorParams = NOMINAL, home: Home = Home(),
                 log_steps: int = 0):
        self.params = params
        self.scenario = scenario
        self.home = home
        self.airframe = airframe
        self.controller = FlightController(ControllerGains.from_params(params.values()), airframe)
        self._applied_version = -1     # the first step applies the params as loaded
        self.events: list[StackEvent] = []
        self.missions = MissionStore()   # uploaded missions, fences, rally points
        self.battery = SimulatedBattery()
        self._battery_drain_s = 60.0
        self._battery_min = 0.5
        self._battery_low = 0.15       # the commander hears about the charge below this
        self._hover_thrust_n = airframe.mass_kg * airframe.gravity_m_s2
        self.commander = self._new_commander()
        self.last_time_us: int | None = None
        self._last_output = HilActuatorControls(0, ZERO_CONTROLS, 0,
                                                HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP)
        self.last_estimate = None
        self.last_control = None
        self.last_setpoint = None      # the set-point flown at the last step (SMESC's included)
        self.steps = 0
        self.duplicates = 0
        self.restarts = 0
        self._was_armed = False
        self.sim_link_active = None    # set by the process: callable -> bool (link supervision)
        self.autotune: SmescAutotune | None = None
        self.finished_autotune: SmescAutotune | None = None   # the last session, for reports
        # the log grows row by row in a flat float64 array (an append is far cheaper than a
        # numpy row assignment), up to log_steps rows
        self._log = array("d") if log_steps else None
        self._estimate_log = array("d") if log_steps else None
        self._log_capacity = log_steps
        self._log_len = 0
        self._pending = None           # the last step's finish_step work, not yet done
        # where the estimate comes from (SYS_EST_SRC, read at boot): the paper's measured
        # state, or the sensor estimator (docs/estimation.md)
        self.estimator: SensorEstimator | None = None
        self.estimate_source = "state"
        self._estimator_faults: frozenset[str] = frozenset()
        self._source_warning: str | None = None
        self._start_estimator()

    def _start_estimator(self) -> None:
        """The estimator of SYS_EST_SRC, configured by its params (at boot and at a reboot)."""
        values = self.params.values()
        self.estimate_source = EST_SOURCES[int(values["SYS_EST_SRC"])]
        self._estimator_faults = frozenset()
        self._source_warning = None
        if self.estimate_source == "sensors":
            airframe = self.airframe
            self.estimator = SensorEstimator(EstimatorConfig(
                gyro_cutoff_hz=float(values["IMU_GYRO_CUTOFF"]),
                dgyro_cutoff_hz=float(values["IMU_DGYRO_CUTOFF"]),
                gps_delay_s=float(values["EKF2_GPS_DELAY"]) * 1e-3,
                mag_declination_rad=math.radians(float(values["EKF2_MAG_DECL"])),
                gravity_m_s2=airframe.gravity_m_s2, home=self.home,
                inertia_frd_kg_m2=(airframe.inertia_xx_kg_m2, airframe.inertia_yy_kg_m2,
                                   airframe.inertia_zz_kg_m2),
                motor_time_constant_s=airframe.motor_time_constant_s))
        else:
            self.estimator = None

    def estimator_report(self) -> dict:
        """The estimator's side of metrics.json's ``estimator`` report: the source and what it
        saw (faults, rejected samples, the biases it settled on)."""
        doc = {"source": self.estimate_source, "faults": sorted(self._estimator_faults)}
        estimator = self.estimator
        if estimator is not None:
            doc |= {"imu_rejected": estimator.imu_rejected, "gps_glitches": estimator.gps_glitches,
                    "gyro_bias_frd_rad_s": list(estimator.gyro_bias),
                    "accel_bias_frd_m_s2": list(estimator.accel_bias)}
        return doc

    def estimator_status(self) -> EstimatorStatus:
        """ESTIMATOR_STATUS's content: the sensor estimator's, or the state source's."""
        if self.estimator is not None:
            return self.estimator.status()
        return state_status(self.last_time_us or 0, self.last_estimate is not None)

    @property
    def armed(self) -> bool:
        return self.commander.armed

    @property
    def last_reply(self) -> HilActuatorControls:
        """The HIL_ACTUATOR_CONTROLS of the last step (what the motors were told)."""
        return self._last_output

    def report(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT-worthy event (MAV_SEVERITY, text) for the link layer."""
        self.events.append(StackEvent(severity, text))

    def _new_commander(self) -> Commander:
        """A commander as after boot, with the stored mission loaded into its navigator."""
        commander = Commander(self.params, self.scenario, self.report)
        commander.set_mission(self.mission_plan(), self.missions.current_seq)
        commander.set_fence(fence_from_items(self.missions.items[FENCE], self.home))
        commander.thrust_limits_n = (self._hover_thrust_n,
                                     4.0 * self.controller.mixer.rotor_thrust_max_n)
        return commander

    def mission_plan(self):
        return plan_from_items(self.missions.items[MISSION], self.home)

    def set_missions(self, missions: MissionStore, mission_changed: bool = True) -> None:
        """Take a new mission store (an upload or a clear was accepted); a changed mission
        goes to the navigator at once."""
        self.missions = missions
        if mission_changed:
            self.commander.set_mission(self.mission_plan(), missions.current_seq)
        self.commander.set_fence(fence_from_items(missions.items[FENCE], self.home))

    def _apply_params(self, t_us: int) -> None:
        """The loop's safe point: take every accepted param change at once."""
        snapshot = self.params.snapshot()
        if snapshot.version == self._applied_version:
            return
        self._applied_version = snapshot.version
        enabled = bool(snapshot.values["SMESC_EN"])
        if enabled and self.autotune is None:
            self.autotune = SmescAutotune(self.params, t_us, self.report)
            self.report(SEV_NOTICE, f"SMESC started on {', '.join(self.autotune.axes)}")
        elif not enabled and self.autotune is not None:
            self._end_autotune()
        snapshot = self.params.snapshot()     # the tuner may have written gains
        self.controller.set_gains(ControllerGains.from_params(snapshot.values))
        self._battery_drain_s = float(snapshot.values["SIM_BAT_DRAIN"])
        self._battery_min = float(snapshot.values["SIM_BAT_MIN_PCT"]) * 0.01
        self._battery_low = float(snapshot.values["BAT_LOW_THR"])
        self._applied_version = snapshot.version

    def end_autotune(self) -> None:
        """Stop a running session on its best gains (at shutdown, or SMESC_EN = 0)."""
        self.finish_step()
        if self.autotune is not None:
            self._end_autotune()

    def _end_autotune(self) -> None:
        self.autotune.finish()
        self.finished_autotune = self.autotune
        self.autotune = None
        if self.params.get("SMESC_EN"):
            self.params.set("SMESC_EN", 0)

    def autotune_session(self) -> SmescAutotune | None:
        return self.autotune or self.finished_autotune

    def _reset_for_restart(self) -> None:
        self.controller.reset()
        self.last_time_us = None
        self.restarts += 1
        self.commander = self._new_commander()
        self._start_estimator()
        self.report(SEV_WARNING, "Simulator restarted (time went backwards): controllers reset")

    def reboot(self) -> None:
        """MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN in SITL (disarmed only): the flight stack starts
        over as after boot (commander, controllers, SMESC session) with the params in effect,
        which are the saved ones; the simulated clock and the links go on."""
        self.finish_step()
        if self.autotune is not None:
            self._end_autotune()
        self.controller.reset()
        self.commander = self._new_commander()
        self._start_estimator()
        self._applied_version = -1
        self._was_armed = False
        self.report(SEV_NOTICE, "Rebooted: flight stack state reset")

    # -- the step ---------------------------------------------------------------------
    def handle_sim_frame(self, state: HilStateQuaternion | None, sensor: HilSensor | None,
                         gps: GpsReading | None = None) -> HilActuatorControls:
        """One lockstep step: the answer to this frame, with the step's bookkeeping done."""
        reply = self.control_step(state, sensor, gps)
        self.finish_step()
        return reply

    def control_step(self, state: HilStateQuaternion | None, sensor: HilSensor | None,
                     gps: GpsReading | None = None) -> HilActuatorControls:
        """The lockstep's critical path: estimate → set-point → cascade → motor commands.

        The process sends the answer right away and calls :meth:`finish_step` while the
        simulator integrates (logging, SMESC's cost accounting and gain updates), so that
        work overlaps with the simulator's instead of adding to every step. Nothing of
        ``finish_step`` feeds this step's answer, and it always runs before the next frame
        is handled, so the results are those of :meth:`handle_sim_frame`.

        A frame is the simulator's state mode (HIL_STATE_QUATERNION and HIL_SENSOR) or its
        sensor mode (HIL_SENSOR, and HIL_GPS when a fix is due); the step's time is the
        first message's.
        """
        if self._pending is not None:
            self.finish_step()
        t_us = state.time_usec if state is not None else sensor.time_usec
        last = self.last_time_us
        if last is not None:
            if t_us == last:
                self.duplicates += 1
                return self._last_output
            if t_us < last:
                self._reset_for_restart()
                last = None
        if last is None:
            dt_s = self.scenario.dt_s if self.scenario is not None else 0.001
        else:
            dt_s = (t_us - last) * 1e-6      # clamped to [DT_MIN_S, DT_MAX_S] (finite: ints)
            dt_s = DT_MIN_S if dt_s < DT_MIN_S else (DT_MAX_S if dt_s > DT_MAX_S else dt_s)
        self.last_time_us = t_us
        self.steps += 1
        if self.params.version != self._applied_version:
            self._apply_params(t_us)

        estimator = self.estimator
        if estimator is not None:
            est = estimator.update(sensor, gps) if sensor is not None else None
            if estimator.faults != self._estimator_faults:
                self._on_estimator_faults(frozenset(estimator.faults))
        elif state is not None:
            est = estimate_from_hil(state, sensor, self.home)
        else:
            est = None
        if est is None:
            return self._no_estimate(t_us, state, sensor)
        self.last_estimate = est
        commander = self.commander
        setpoint = commander.update(t_us, est)
        if last is None and self.scenario is not None and self.scenario.auto_arm and t_us == 0:
            commander.arm()
            setpoint = commander.update(t_us, est)
        if commander.armed != self._was_armed:
            self.controller.reset()      # fresh integrators at every arming
            self._was_armed = commander.armed
        tuner = self.autotune
        if tuner is not None:
            setpoint = tuner.excite(t_us, setpoint)
        if commander.armed:
            out = self.controller.update(est, setpoint, dt_s)
            self.last_control = out
            if estimator is not None and "imu" in self._estimator_faults:
                estimator.coast(out.torque_frd_nm, dt_s)      # the attitude on the dynamics
            motors = out.motors
            m1, m2, m3, m4 = motors
            if not (_isfinite(m1) and _isfinite(m2) and _isfinite(m3) and _isfinite(m4)):
                # never hand a NaN to the motors; report it (cannot happen with finite input)
                motors = (0.0, 0.0, 0.0, 0.0)
                self.report(SEV_CRITICAL, "Controller produced a non-finite output: motors cut")
            controls = motors + UNUSED_CONTROLS
            mode = MAV_MODE_FLAG_SAFETY_ARMED
            self._pending = (t_us, dt_s, est, setpoint, out, motors)
        else:
            controls = ZERO_CONTROLS
            mode = 0
            self._pending = (t_us, dt_s, est, setpoint, None, None)
        self._last_output = reply = _tnew(HilActuatorControls, (
            t_us, controls, mode, HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP))
        return reply

    def _on_estimator_faults(self, faults: frozenset[str]) -> None:
        """The commander hears of every change (its failsafes)."""
        self._estimator_faults = faults
        self.commander.on_estimator_faults(faults)

    def _no_estimate(self, t_us: int, state, sensor) -> HilActuatorControls:
        """No estimate this step (the source's messages missing, the estimator not started):
        motors off, and why, said once."""
        if self.estimate_source == "state" and state is None:
            why = ("SYS_EST_SRC is 0 (state) but the simulator sends no HIL_STATE_QUATERNION "
                   "(its sensor mode): set SYS_EST_SRC 1")
        elif sensor is None:
            why = "SYS_EST_SRC is 1 (sensors) but the simulator sends no HIL_SENSOR"
        else:
            why = "Estimator not started: waiting for a usable IMU sample"
        if why != self._source_warning:
            self._source_warning = why
            self.report(SEV_CRITICAL, why)
        self._last_output = reply = _tnew(HilActuatorControls, (
            t_us, ZERO_CONTROLS, 0, HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP))
        return reply

    def finish_step(self) -> None:
        """The step's work off the critical path: the estimator's (its covariance), the log
        row, SMESC's observation."""
        pending = self._pending
        if pending is None:
            return
        self._pending = None
        if self.estimator is not None:
            self.estimator.background()
        t_us, dt_s, est, setpoint, out, motors = pending
        self.last_setpoint = setpoint
        est_log = self._estimate_log
        if est_log is not None and self._log_len < self._log_capacity:
            est_log.append(t_us * 1e-6)
            est_log.extend(est.position_ned_m)
            est_log.extend(est.velocity_ned_m_s)
            est_log.extend(est.euler_rad)
        battery = self.battery
        before = battery.remaining
        battery.update(dt_s, 0.0 if out is None else out.thrust_n / self._hover_thrust_n,
                       out is not None, self._battery_drain_s, self._battery_min)
        if battery.remaining != before and battery.remaining <= self._battery_low:
            self.commander.on_battery(battery.remaining)
        if out is None:
            self._log_row(t_us, (setpoint.roll_rad, setpoint.pitch_rad, setpoint.yaw_rad),
                          setpoint.altitude_m, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), 0.0)
            return
        self._log_row(t_us, out.attitude_setpoint_rad, out.altitude_setpoint_m,
                      out.thrust_n, out.torque_frd_nm, motors, 1.0)
        tuner = self.autotune
        if tuner is not None:
            commander = self.commander
            flying = (commander.failsafe is None and not commander.landed()
                      and est.altitude_m > AUTOTUNE_MIN_ALTITUDE_M)
            tuner.observe(t_us, dt_s, self.controller, flying, sum(motors) * 0.25)
            if tuner.finished:
                self._end_autotune()

    def _log_row(self, t_us, att_sp, alt_sp, thrust, torques, motors, armed) -> None:
        log = self._log
        if log is not None and self._log_len < self._log_capacity:
            log.append(t_us * 1e-6)
            log.extend(att_sp)
            log.append(alt_sp)
            log.append(thrust)
            log.extend(torques)
            log.extend(motors)
            log.append(armed)
            self._log_len += 1

    @property
    def log(self) -> np.ndarray:
        if self._log is None:
            return np.zeros((0, len(LOG_COLUMNS)))
        return np.frombuffer(self._log, dtype=np.float64).reshape(
            self._log_len, len(LOG_COLUMNS)).copy()

    @property
    def estimate_log(self) -> np.ndarray:
        """(steps, ESTIMATE_LOG_COLUMNS): the estimate of every logged step."""
        if self._estimate_log is None:
            return np.zeros((0, len(ESTIMATE_LOG_COLUMNS)))
        return np.frombuffer(self._estimate_log, dtype=np.float64).reshape(
            -1, len(ESTIMATE_LOG_COLUMNS))[:self._log_len].copy()
