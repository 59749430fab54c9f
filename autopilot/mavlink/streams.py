"""Telemetry streams: HEARTBEAT and every periodic message, on simulated time, at rates a
ground station sets with MAV_CMD_SET_MESSAGE_INTERVAL (as PX4's mavlink_main streams).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink import modes
from simlink.contract.frames import euler_to_quaternion
from simlink.contract.geodesy import ned_to_geodetic_e7
from simlink.contract.px4 import (
    ACCEPTED,
    DENIED,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
)

# default streams, Hz (PX4's "normal" mavlink mode, roughly)
DEFAULT_RATES_HZ = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 2.0,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    modes.MSG_ID_CURRENT_MODE: 0.5,
    mavlink.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS: 2.0,     # (while orbiting)
    mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 1.0,
}
#: streams sent only in some states (the others are sent at their rate whatever the state)
CONDITIONAL_STREAMS = frozenset((mavlink.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS,))


STREAM_SLOT_US = 1000


STREAM_SLOTS = {msg_id: i for i, msg_id in enumerate(DEFAULT_RATES_HZ)}


@dataclass
class Streams:
    intervals_us: dict[int, int] = field(default_factory=dict)
    next_due_us: dict[int, int] = field(default_factory=dict)


class TelemetryStreams:
    """Mixed into :class:`autopilot.mavlink.gcs_link.GroundLinks`, whose state it uses."""

    def _time_boot_ms(self) -> int:
        return int(self.stack.last_time_us or 0) // 1000 & 0xFFFFFFFF

    # -- outgoing ---------------------------------------------------------------------
    def heartbeat(self):
        commander = self.stack.commander
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if commander.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        state = mavlink.MAV_STATE_ACTIVE if commander.armed else mavlink.MAV_STATE_STANDBY
        if commander.failsafe:
            state = mavlink.MAV_STATE_CRITICAL
        return self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                         base, commander.custom_mode, state)

    def _stream_message(self, msg_id: int):
        stack = self.stack
        est = stack.last_estimate
        t_ms = self._time_boot_ms()
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat()
        if msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
                       | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                       | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
            health = sensors
            faults = stack.commander.estimator_faults
            if faults:
                # the sensor estimator's faults, as PX4 reports its sensors' health
                for fault, bits in (("imu", mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
                                     | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL),
                                    ("gps", mavlink.MAV_SYS_STATUS_SENSOR_GPS),
                                    ("baro", mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)):
                    if fault in faults:
                        health &= ~bits
            commander = stack.commander
            if not (commander.sim_link_alive and commander.estimate is not None):
                health &= ~mavlink.MAV_SYS_STATUS_PREARM_CHECK    # as PX4: arming would be denied
            drops, received = self.dropped_datagrams()
            # drop_rate_comm in c% of all datagrams received, errors_comm the count
            rate = 10000 * drops // max(drops + received, 1)
            battery = stack.battery.state
            return self.mav.sys_status_encode(sensors, sensors, health, 0,
                                              int(battery.voltage_v * 1000),
                                              -1, int(battery.remaining * 100), rate,
                                              min(drops, 65535), 0, 0, 0, 0)
        if msg_id == mavlink.MAVLINK_MSG_ID_BATTERY_STATUS:
            battery = stack.battery.state
            cell_mv = int(battery.voltage_v * 1000 / 4)
            charge = {"ok": mavlink.MAV_BATTERY_CHARGE_STATE_OK,
                      "low": mavlink.MAV_BATTERY_CHARGE_STATE_LOW,
                      "critical": mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL,
                      "emergency": mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY}[
                          stack.commander.battery_level]
            return self.mav.battery_status_encode(
                0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 2500,
                [cell_mv] * 4 + [65535] * 6, -1, -1, -1, int(battery.remaining * 100), 0,
                charge,
                [0] * 4, 0, 0)
        if msg_id == mavlink.MAVLINK_MSG_ID_SYSTEM_TIME:
            sim_us = int(stack.last_time_us or 0)
            return self.mav.system_time_encode(self.unix_time_at_boot_us + sim_us, t_ms)
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            home_n, home_e, home_d = stack.commander.home_ned_m
            lat, lon, alt = ned_to_geodetic_e7(home_n, home_e, home_d, stack.home)
            return self.mav.home_position_encode(lat, lon, alt, home_n, home_e, home_d,
                                                 [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
        if msg_id == mavlink.MAVLINK_MSG_ID_MISSION_CURRENT:
            return self.missions.mission_current()
        if msg_id == mavlink.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS:
            orbit = stack.commander.orbit
            if stack.commander.mode != "orbit" or orbit is None:
                return None
            lat, lon, _ = ned_to_geodetic_e7(orbit.north_m, orbit.east_m, 0.0, stack.home)
            return self.mav.orbit_execution_status_encode(
                int(stack.last_time_us or 0), orbit.radius_m * orbit.direction,
                mavlink.MAV_FRAME_GLOBAL, lat, lon, stack.home.altitude_amsl_m + orbit.altitude_m)
        if msg_id == modes.MSG_ID_CURRENT_MODE:
            return modes.current_mode(stack.commander.mode, stack.commander.user_mode)
        if msg_id == mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS:
            st = stack.estimator_status()
            return self.mav.estimator_status_encode(
                st.time_usec, st.flags, st.vel_ratio, st.pos_horiz_ratio, st.pos_vert_ratio,
                st.mag_ratio, 0.0, 0.0, st.pos_horiz_accuracy_m, st.pos_vert_accuracy_m)
        if msg_id == mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return self.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED,
                                                      self._landed_state())
        if est is None:
            return None
        roll, pitch, yaw = est.euler_rad
        rates = est.euler_rate_rad_s
        if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            return self.mav.attitude_encode(t_ms, roll, pitch, yaw, *rates)
        if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            return self.mav.attitude_quaternion_encode(t_ms, *euler_to_quaternion(roll, pitch, yaw),
                                                       *rates)
        if msg_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return self.mav.local_position_ned_encode(t_ms, *est.position_ned_m, *est.velocity_ned_m_s)
        if msg_id == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            n, e, d = est.position_ned_m
            lat, lon, alt = ned_to_geodetic_e7(n, e, d, stack.home)
            vn, ve, vd = (int(max(-32768, min(32767, v * 100))) for v in est.velocity_ned_m_s)
            hdg = int(math.degrees(yaw) % 360.0 * 100) % 36000
            return self.mav.global_position_int_encode(t_ms, lat, lon, alt, int(-d * 1000),
                                                       vn, ve, vd, hdg)
        if msg_id == mavlink.MAVLINK_MSG_ID_VFR_HUD:
            vn, ve, vd = est.velocity_ned_m_s
            ctl = stack.last_control
            throttle = 0
            if ctl is not None and stack.commander.armed:
                throttle = round(min(max(ctl.thrust_n / (
                    4.0 * stack.controller.mixer.rotor_thrust_max_n), 0.0), 1.0) * 100)
            speed = math.hypot(vn, ve)
            return self.mav.vfr_hud_encode(speed, speed, int(math.degrees(yaw) % 360.0) % 360,
                                           throttle, stack.home.altitude_amsl_m
                                           - est.position_ned_m[2], -vd)
        if msg_id == mavlink.MAVLINK_MSG_ID_ALTITUDE:
            amsl = stack.home.altitude_amsl_m - est.position_ned_m[2]
            return self.mav.altitude_encode(int(stack.last_time_us or 0), amsl, amsl,
                                            -est.position_ned_m[2],
                                            amsl - self._home_amsl_m(), math.nan, math.nan)
        if msg_id == mavlink.MAVLINK_MSG_ID_GPS_RAW_INT:
            # the simulated receiver: the position estimate with a 3D fix (what MAVSDK's and
            # QGroundControl's GPS indicators read)
            n, e, d = est.position_ned_m
            lat, lon, alt = ned_to_geodetic_e7(n, e, d, stack.home)
            vn, ve, _ = est.velocity_ned_m_s
            cog = int(math.degrees(math.atan2(ve, vn)) % 360.0 * 100) % 36000
            return self.mav.gps_raw_int_encode(int(stack.last_time_us or 0),
                                               mavlink.GPS_FIX_TYPE_3D_FIX, lat, lon, alt, 100,
                                               100, int(min(math.hypot(vn, ve) * 100, 65534)),
                                               cog, 10)
        if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET:
            sp = stack.commander.setpoint
            ctl = stack.last_control
            if sp is None:
                return None
            att = ctl.attitude_setpoint_rad if ctl is not None else (sp.roll_rad, sp.pitch_rad, sp.yaw_rad)
            thrust = 0.0
            if ctl is not None:
                thrust = min(max(ctl.thrust_n / (4.0 * stack.controller.mixer.rotor_thrust_max_n), 0.0), 1.0)
            return self.mav.attitude_target_encode(t_ms, 0b00000111, euler_to_quaternion(*att),
                                                   0.0, 0.0, 0.0, thrust)
        return None

    def _landed_state(self) -> int:
        commander = self.stack.commander
        if not commander.armed:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if commander.mode == "takeoff":
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        if commander.landed():
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if commander.mode == "land" or (commander.mode == "rtl" and commander.rtl_phase == "land"):
            return mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_LANDED_STATE_IN_AIR

    def _set_interval(self, msg_id: float, interval_us: float) -> int:
        if not (math.isfinite(msg_id) and math.isfinite(interval_us)):
            return DENIED
        msg_id = int(msg_id)
        if msg_id not in DEFAULT_RATES_HZ:
            return UNSUPPORTED
        if interval_us < 0:         # -1: stop the stream
            self.streams.intervals_us[msg_id] = 0
        elif interval_us == 0:      # 0: default rate
            self.streams.intervals_us[msg_id] = int(1e6 / DEFAULT_RATES_HZ[msg_id])
        else:
            self.streams.intervals_us[msg_id] = max(int(interval_us), 1000)
        self.streams.next_due_us.pop(msg_id, None)
        self._streams_quiet = None       # on_sim_step looks at every stream again
        return ACCEPTED

    def _request_message(self, endpoint, addr, msg_id: float, param2: float = 0.0) -> int:
        if not math.isfinite(msg_id):
            return DENIED
        msg_id = int(msg_id)
        if msg_id == modes.MSG_ID_AVAILABLE_MODES:
            # param2: the 1-based mode index, 0 for all (as PX4)
            index = round(param2) if math.isfinite(param2) else -1
            answers = modes.available_modes(index)
            if not answers:
                return DENIED
            for answer in answers:
                endpoint.send(answer, addr)
            return ACCEPTED
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            msg = self._autopilot_version()
        elif msg_id == modes.MSG_ID_AVAILABLE_MODES_MONITOR:
            msg = modes.available_modes_monitor()
        elif msg_id in DEFAULT_RATES_HZ:
            msg = self._stream_message(msg_id)
        else:
            return UNSUPPORTED
        if msg is None:
            return TEMPORARILY_REJECTED
        endpoint.send(msg, addr)
        return ACCEPTED

    def _send_due_streams(self, t_us: int) -> tuple[float, float]:
        """Send the streams due at ``t_us``; returns the interval of simulated time
        ``[since, until)`` in which none will be due, with the intervals as they are: a
        stream is skipped while ``next_due - interval <= t < next_due``, so until the
        earliest next due time and back to the latest of those lower bounds (time can go
        backwards: a restarted simulator). :meth:`on_sim_step` skips the loop inside that
        interval; changing a stream's rate (:meth:`_set_interval`) ends it."""
        due = self.streams.next_due_us
        since, until = -math.inf, math.inf
        for msg_id, interval in self.streams.intervals_us.items():
            if interval <= 0:
                continue
            next_t = due.get(msg_id)
            if next_t is None:
                # a new (or re-rated) stream starts in its own 1 ms slot: the default streams'
                # intervals are multiples of 50 ms, so no two of them fall on the same step and
                # the lockstep never waits for a burst of telemetry
                next_t = due[msg_id] = t_us + STREAM_SLOT_US * STREAM_SLOTS.get(msg_id, 0)
            if not (t_us < next_t and next_t - t_us <= interval):
                next_t = due[msg_id] = t_us + interval
                try:
                    msg = self._stream_message(msg_id)
                except (ValueError, OverflowError, struct.error):
                    # a non-finite estimate (a NaN in a sim frame) has no integer encoding:
                    # skip this sample rather than take the process, and the lockstep, down
                    msg = None
                if msg is not None:
                    self._broadcast(msg)
            lower = next_t - interval
            since = lower if lower > since else since
            until = next_t if next_t < until else until
        return since, until
