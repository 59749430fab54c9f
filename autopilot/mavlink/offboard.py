"""Offboard set-points (SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED and _GLOBAL_INT), as
PX4 reads their frames and type masks; a combination it does not fly is refused once, clearly.

PX4's rules (mavlink_receiver.cpp, ``handle_message_set_attitude_target`` and
``handle_message_set_position_target_local_ned``), which a script that works here must meet on
PX4 too:

* **the last set-point message defines what is controlled.** Each message replaces the
  offboard target whole (PX4 publishes a new ``offboard_control_mode`` with every one): an
  attitude target after a position target flies attitude and thrust only, a position target
  after an attitude target flies position/velocity only. Nothing of the earlier message is
  kept;
* **an ignored thrust is zero thrust.** PX4 fills a zeroed ``vehicle_attitude_setpoint`` and
  copies the thrust only when ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE is clear: an attitude
  target with the bit set commands zero collective thrust (the vehicle falls), it does not hold
  an altitude;
* a message that sets nothing PX4 flies (attitude and body rates both ignored, or every
  position, velocity and acceleration field ignored) publishes no control mode: it is not a
  set-point and does not keep OFFBOARD alive. Body rates without an attitude (PX4's rate
  mode) are not flown by this autopilot, which has no rate loop: refused, never flown as
  something else.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from autopilot.core.control import wrap_pi
from autopilot.vehicle.commander import OffboardTarget
from simlink.contract.frames import quaternion_to_euler
from simlink.contract.geodesy import geodetic_e7_to_ned
from simlink.contract.px4 import (
    SEV_WARNING,
)

# SET_POSITION_TARGET_* type_mask: ax, ay, az ignored (PX4 refuses force whenever an
# acceleration is used; we fly no acceleration at all)
TYPEMASK_ACCELERATION = 64 | 128 | 256
# SET_ATTITUDE_TARGET type_mask (ATTITUDE_TARGET_TYPEMASK)
BODY_ROLL_RATE_IGNORE, BODY_PITCH_RATE_IGNORE = 1, 2
THRUST_IGNORE, ATTITUDE_IGNORE = 64, 128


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
        """SET_ATTITUDE_TARGET as PX4 reads it: the quaternion and the thrust (zero when the
        thrust-ignore bit is set); it replaces any earlier offboard target."""
        name = "SET_ATTITUDE_TARGET"
        mask = msg.type_mask
        ignore_attitude = bool(mask & ATTITUDE_IGNORE)
        body_rates = not mask & (BODY_ROLL_RATE_IGNORE | BODY_PITCH_RATE_IGNORE)
        if ignore_attitude:
            self._refuse_setpoint(f"{name}: body rates not supported" if body_rates
                                  else f"{name}: attitude and rates ignored")
            return
        q = tuple(msg.q)
        if not all(math.isfinite(v) for v in q) or not 0.5 < math.sqrt(sum(v * v for v in q)) < 1.5:
            self._refuse_setpoint(f"{name}: invalid quaternion ignored")
            return
        roll, pitch, yaw = quaternion_to_euler(*q)
        thrust = 0.0                       # PX4: an ignored thrust is zero thrust
        if not mask & THRUST_IGNORE:
            if not math.isfinite(msg.thrust) or not 0.0 <= msg.thrust <= 1.0:
                self._refuse_setpoint(f"{name}: thrust outside [0, 1] ignored")
                return
            thrust = msg.thrust
        self.stack.commander.on_offboard_target(OffboardTarget(
            int(self.stack.last_time_us or 0), roll, pitch, wrap_pi(yaw),
            thrust * 4.0 * self.stack.controller.mixer.rotor_thrust_max_n))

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
        if values[:6] == (None,) * 6:
            # no position, velocity or acceleration: PX4 publishes no offboard control mode
            # for it (a yaw alone included), so it is not a set-point
            self._refuse_setpoint(f"{name}: nothing to fly")
            return
        # the last set-point message defines what is controlled: no attitude or thrust of
        # an earlier attitude target is kept (PX4 never combines the two)
        self.stack.commander.on_offboard_target(OffboardTarget(
            int(self.stack.last_time_us or 0), None, None,
            None if yaw is None else wrap_pi(yaw), None,
            altitude, north, east, vn, ve, vu, yaw_rate))
