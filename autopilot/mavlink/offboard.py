"""Offboard set-points (SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED and _GLOBAL_INT), as
PX4 reads their frames and type masks; a combination it does not fly is refused once, clearly.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from autopilot.core.control import wrap_pi
from autopilot.vehicle.commander import OffboardTarget
from simlink.frames import quaternion_to_euler
from simlink.geodesy import geodetic_e7_to_ned
from simlink.px4 import (
    SEV_WARNING,
)

# SET_POSITION_TARGET_* type_mask: ax, ay, az ignored (PX4 refuses force whenever an
# acceleration is used; we fly no acceleration at all)
TYPEMASK_ACCELERATION = 64 | 128 | 256


REFUSAL_REPEAT_S = 2.0        # a refused set-point stream is reported once, again after this gap


class OffboardService:
    """Mixed into :class:`autopilot.mavlink.gcs_link.GroundLinks`, whose state it uses."""

    def _refuse_setpoint(self, text: str) -> None:
        """Report a refused offboard set-point once per stream, not at the stream's rate: the
        same refusal is said again only after REFUSAL_REPEAT_S without it."""
        now = self._now_wall
        last = self._setpoint_refusals.get(text)
        self._setpoint_refusals[text] = now
        if last is None or now - last > REFUSAL_REPEAT_S:
            self.stack.report(SEV_WARNING, text)

    def _attitude_target(self, msg) -> None:
        q = tuple(msg.q)
        if not all(math.isfinite(v) for v in q) or not 0.5 < math.sqrt(sum(v * v for v in q)) < 1.5:
            self._refuse_setpoint("SET_ATTITUDE_TARGET: invalid quaternion ignored")
            return
        ignore_thrust = bool(msg.type_mask & 64)
        ignore_attitude = bool(msg.type_mask & 128)
        if ignore_attitude:
            return
        roll, pitch, yaw = quaternion_to_euler(*q)
        thrust_n = None
        if not ignore_thrust:
            if not math.isfinite(msg.thrust) or not 0.0 <= msg.thrust <= 1.0:
                self._refuse_setpoint("SET_ATTITUDE_TARGET: thrust outside [0, 1] ignored")
                return
            thrust_n = msg.thrust * 4.0 * self.stack.controller.mixer.rotor_thrust_max_n
        previous = self.stack.commander.offboard
        altitude = climb = None
        if previous is not None:
            altitude, climb = previous.altitude_m, previous.up_m_s
        self.stack.commander.on_offboard_target(OffboardTarget(
            int(self.stack.last_time_us or 0), roll, pitch, wrap_pi(yaw), thrust_n, altitude,
            up_m_s=climb))

    def _position_target(self, msg) -> None:
        """SET_POSITION_TARGET_LOCAL_NED as PX4 reads it: per axis a position, a velocity or
        both (position tracked, velocity fed forward); yaw and/or yaw rate. Frames as PX4's
        mavlink receiver: LOCAL_NED; LOCAL_OFFSET_NED (the position an offset from where the
        vehicle is when the set-point arrives, velocities NED); BODY_NED and BODY_OFFSET_NED
        (the position an offset from the vehicle rotated by its heading, velocities in the
        heading frame: forward, right, down). Yaw is a NED heading in every frame.
        Accelerations and forces are not flown here: such a set-point is refused, never flown
        as another."""
        name = "SET_POSITION_TARGET_LOCAL_NED"
        frame = msg.coordinate_frame
        if frame not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
                         mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED):
            self._refuse_setpoint(f"{name}: frame {frame} not supported")
            return
        position = (msg.x, msg.y, msg.z)
        velocity = (msg.vx, msg.vy, msg.vz)
        if frame != mavlink.MAV_FRAME_LOCAL_NED:
            est = self.stack.last_estimate
            if est is None:
                self._refuse_setpoint(f"{name}: frame {frame} needs a position estimate")
                return
            x, y, z = position
            if frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED):
                cos_yaw, sin_yaw = math.cos(est.euler_rad[2]), math.sin(est.euler_rad[2])
                x, y = cos_yaw * x - sin_yaw * y, sin_yaw * x + cos_yaw * y
                vx, vy, vz = velocity
                velocity = (cos_yaw * vx - sin_yaw * vy, sin_yaw * vx + cos_yaw * vy, vz)
            n, e, d = est.position_ned_m
            position = (n + x, e + y, d + z)
        self._offboard_target(name, msg.type_mask, position, velocity, msg.yaw, msg.yaw_rate)

    def _position_target_global(self, msg) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT (what MAVSDK's and QGC's global offboard and
        follow-me send): lat/lon in degE7, the altitude AMSL (GLOBAL_INT) or above home
        (GLOBAL_RELATIVE_ALT_INT); velocities NED. Terrain-relative altitudes need a terrain
        model: refused."""
        name = "SET_POSITION_TARGET_GLOBAL_INT"
        frame = msg.coordinate_frame
        if frame not in (mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            # (one STATUSTEXT, under 50 characters)
            what = "no terrain alt" if frame == mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT \
                else f"frame {frame} refused"
            self._refuse_setpoint(f"{name}: {what}")
            return
        mask = msg.type_mask
        if bool(mask & 1) != bool(mask & 2):
            self._refuse_setpoint(f"{name}: latitude without longitude")
            return
        north = east = 0.0
        if not mask & 1:
            if not (-900_000_000 <= msg.lat_int <= 900_000_000
                    and -1_800_000_000 <= msg.lon_int <= 1_800_000_000):
                self._refuse_setpoint(f"{name}: latitude/longitude out of range")
                return
            north, east, _ = geodetic_e7_to_ned(msg.lat_int, msg.lon_int, 0, self.stack.home)
            if math.hypot(north, east) > 10_000.0:
                self._refuse_setpoint(f"{name}: more than 10 km away")
                return
        altitude = msg.alt
        if math.isfinite(altitude):
            altitude = (altitude + self._home_amsl_m() if frame ==
                        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT else altitude)
            altitude -= self.stack.home.altitude_amsl_m
        self._offboard_target(name, mask, (north, east, -altitude), (msg.vx, msg.vy, msg.vz),
                              msg.yaw, msg.yaw_rate)

    def _offboard_target(self, name: str, mask: int, position_ned, velocity_ned, yaw: float,
                         yaw_rate: float) -> None:
        """A position/velocity offboard set-point in the local NED frame, per axis as PX4."""
        if (mask & TYPEMASK_ACCELERATION) != TYPEMASK_ACCELERATION:
            self._refuse_setpoint(f"{name}: acceleration/force not supported")
            return
        x, y, z = position_ned
        vx, vy, vz = velocity_ned
        north = None if mask & 1 else x
        east = None if mask & 2 else y
        altitude = None if mask & 4 else -z
        vn = None if mask & 8 else vx
        ve = None if mask & 16 else vy
        vu = None if mask & 32 else -vz
        yaw = None if mask & 1024 else yaw
        yaw_rate = None if mask & 2048 else yaw_rate
        values = (north, east, altitude, vn, ve, vu, yaw, yaw_rate)
        if not all(math.isfinite(v) for v in values if v is not None):
            self._refuse_setpoint(f"{name}: non-finite value ignored")
            return
        previous = self.stack.commander.offboard
        horizontal = (north, east, vn, ve) != (None,) * 4
        keep_attitude = previous is not None and previous.roll_rad is not None and not horizontal
        self.stack.commander.on_offboard_target(OffboardTarget(
            int(self.stack.last_time_us or 0),
            previous.roll_rad if keep_attitude else None,
            previous.pitch_rad if keep_attitude else None,
            None if yaw is None else wrap_pi(yaw),
            previous.thrust_n if keep_attitude else None,
            altitude, north, east, vn, ve, vu, yaw_rate))
