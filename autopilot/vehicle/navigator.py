"""The navigator, as PX4's navigator/ (mixed into :class:`autopilot.vehicle.commander.Commander`,
whose state it uses): the uploaded mission (AUTO.MISSION), Return (AUTO.RTL, with PX4's return
cone), the carrot that flies reposition and return legs at the cruise speed and brakes before
its goal, hold, and the staged landing descent."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from autopilot.core.control import FlightSetpoint, VehicleEstimate, wrap_pi
from autopilot.vehicle.mission import NavStep
from simlink.contract.px4 import (
    SEV_INFO,
    SEV_WARNING,
)

# the navigator's carrot (reposition, return): it approaches its goal at the cruise speed and
# brakes at NAV_ACC_M_S2 before it; it may lead the vehicle by NAV_LEASH_M per axis (as the
# offboard carrot, and for the same reason: what it leads by comes back as overshoot)
NAV_ACC_M_S2 = 1.5
NAV_LEASH_M = 0.25
NAV_REACHED_M = 0.3          # the vehicle is this close to a carrot that stopped: arrived
MAX_NAV_DISTANCE_M = 10_000.0
# MAV_CMD of the mission items the navigator flies
CMD_WAYPOINT, CMD_LOITER_TIME, CMD_RTL, CMD_LAND, CMD_TAKEOFF = 16, 19, 20, 21, 22
CMD_CHANGE_SPEED = 178
# MISSION_STATE (MISSION_CURRENT.mission_state)
MISSION_STATE_NO_MISSION, MISSION_STATE_NOT_STARTED, MISSION_STATE_ACTIVE = 1, 2, 3
MISSION_STATE_COMPLETE = 5


# ORBIT_YAW_BEHAVIOUR
YAW_TO_CENTRE, YAW_INITIAL, YAW_UNCONTROLLED, YAW_TANGENT, YAW_RC = range(5)
ORBIT_RADIUS_MIN_M = 1.0          # PX4's FlightTaskOrbit bounds (MC_ORBIT_RAD_MAX: 1000 m)
ORBIT_RADIUS_MAX_M = 1000.0
ORBIT_SPEED_DEFAULT_M_S = 1.0     # PX4's default tangential speed
ORBIT_ACC_MAX_M_S2 = 3.0          # centripetal acceleration bound on the speed (MPC_ACC_HOR)
GRAVITY_M_S2 = 9.81


@dataclass
class Orbit:
    """A DO_ORBIT being flown: the circle (local frame), clockwise = +1 seen from above."""

    north_m: float
    east_m: float
    altitude_m: float
    radius_m: float
    direction: int
    speed_m_s: float
    yaw_mode: int
    turns: float                   # 0: forever
    initial_yaw_rad: float
    angle_rad: float = 0.0         # bearing of the orbit point from the centre
    travelled_rad: float = 0.0
    last_us: int = 0


def leash(value: float, centre: float, leash: float) -> float:
    return min(max(value, centre - leash), centre + leash)


class Navigator:
    """Mixed into :class:`~autopilot.vehicle.commander.Commander`, whose state it uses."""

    def cruise_speed_m_s(self) -> float:
        override = self.speed_override_m_s
        return self._param("MPC_XY_CRUISE") if override is None else override

    @property
    def mission_state(self) -> int:
        if not self.mission_plan:
            return MISSION_STATE_NO_MISSION
        if self.mission_finished:
            return MISSION_STATE_COMPLETE
        return MISSION_STATE_ACTIVE if self.mission_phase is not None else MISSION_STATE_NOT_STARTED

    def set_mission(self, plan: tuple[NavStep, ...], current_seq: int = 0) -> None:
        """A new mission (upload, clear, or the stored one at boot). One being flown is
        replaced: the vehicle flies the new one from ``current_seq``, or holds if it is empty."""
        self.mission_plan = tuple(plan)
        self.mission_seq = current_seq if 0 <= current_seq < len(plan) else 0
        self.mission_finished = False
        self.mission_started = False
        if self.mode == "mission" and not self.scripted:
            if not plan:
                self.report(SEV_WARNING, "Mission cleared: holding")
                self._enter("hold")
            elif self.armed:
                self._start_mission()

    def set_mission_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT: continue at item ``seq`` (at once when it is being flown)."""
        if not 0 <= seq < len(self.mission_plan):
            return False
        self.mission_seq = seq
        self.mission_finished = False
        if self.mode == "mission" and not self.scripted and self.armed:
            self._start_mission()
        return True

    def _start_mission(self) -> None:
        if self.mission_finished:         # flown to the end: flying it again starts over
            self.mission_seq = 0
            self.mission_finished = False
        self.mission_started = True
        self._begin_item()

    def _altitude_of(self, step: NavStep, est: VehicleEstimate) -> float:
        if step.altitude_m is None:
            return est.altitude_m
        return self._home_altitude_m() + step.altitude_m if step.altitude_relative \
            else step.altitude_m

    def _begin_item(self) -> None:
        """Start the current item; items that take no flight (speed change) are done at once."""
        est = self.estimate
        while self.mission_seq < len(self.mission_plan):
            step = self.mission_plan[self.mission_seq]
            if step.command == CMD_CHANGE_SPEED:
                self.change_speed(step.speed_type, step.speed_m_s)
                self._item_reached()
                self.mission_seq += 1
                continue
            if step.command == CMD_RTL:
                self._item_reached()
                self.mission_phase = None
                if self.landed():
                    self._mission_done()
                else:
                    self.report(SEV_INFO, "Mission: returning to launch")
                    self._enter("rtl")
                return
            if step.yaw_rad is not None:
                self._hold = replace(self._hold, yaw_rad=wrap_pi(step.yaw_rad))
            north = est.position_ned_m[0] if step.north_m is None else step.north_m
            east = est.position_ned_m[1] if step.east_m is None else step.east_m
            altitude = self._altitude_of(step, est)
            if step.command == CMD_TAKEOFF:
                self.mission_phase = "goto"
                self._set_goal((est.position_ned_m[0], est.position_ned_m[1], altitude))
            elif step.command == CMD_LAND:
                self.mission_phase = "goto"
                self._set_goal((north, east, max(est.altitude_m, self._home_altitude_m() + 0.5)))
            elif self.landed():
                # on the ground: take off where it is first, as PX4 does before a waypoint
                self.mission_phase = "takeoff"
                self._set_goal((est.position_ned_m[0], est.position_ned_m[1],
                                max(altitude, self._home_altitude_m()
                                    + self._param("MIS_TAKEOFF_ALT"))))
            else:
                self.mission_phase = "goto"
                self._set_goal((north, east, altitude))
            self.report(SEV_INFO, f"Mission: item {step.seq}")
            return
        self._mission_done()

    def _item_reached(self) -> None:
        if self.mission_seq < len(self.mission_plan):
            self.mission_reached.append(self.mission_plan[self.mission_seq].seq)

    def _mission_done(self) -> None:
        self.mission_phase = None
        self.mission_finished = True
        self.mission_seq = max(len(self.mission_plan) - 1, 0)
        self.report(SEV_INFO, "Mission finished")

    def _mission_setpoint(self, t_us: int, est: VehicleEstimate) -> FlightSetpoint:
        phase = self.mission_phase
        if phase is None:
            return self._hold_setpoint()
        step = self.mission_plan[self.mission_seq]
        if phase == "land":
            return self._descent_setpoint(t_us, est)
        if phase == "hold":
            if t_us >= self._mission_hold_until_us:
                self._item_reached()
                self.mission_seq += 1
                self._begin_item()
            return self._hold_setpoint()
        sp = self._approach_goal(t_us, est) if self._goal is not None else self._hold_setpoint()
        goal = self._goal
        if goal is not None and step.acceptance_m > NAV_REACHED_M \
                and (sp.north_m, sp.east_m, sp.altitude_m) == goal \
                and math.hypot(goal[0] - est.position_ned_m[0], goal[1] - est.position_ned_m[1]) \
                < step.acceptance_m and abs(goal[2] - est.altitude_m) < NAV_REACHED_M * 3:
            self._goal = None                # inside the item's acceptance radius
        if self._goal is None:
            if phase == "takeoff":
                self._begin_item_after_takeoff(step, est)
            elif step.command == CMD_LAND:
                self.mission_phase = "land"
                self._start_descent()
            elif step.command == CMD_TAKEOFF:
                self._item_reached()
                self.mission_seq += 1
                self._begin_item()
            else:
                self.mission_phase = "hold"
                self._mission_hold_until_us = t_us + int(step.hold_s * 1e6)
        return sp

    def _begin_item_after_takeoff(self, step: NavStep, est: VehicleEstimate) -> None:
        north = est.position_ned_m[0] if step.north_m is None else step.north_m
        east = est.position_ned_m[1] if step.east_m is None else step.east_m
        self.mission_phase = "goto"
        self._set_goal((north, east, self._altitude_of(step, est)))

    def _start_descent(self) -> None:
        est = self.estimate
        self._land_start = (self.now_us, est.altitude_m if est else 0.0)
        self._landed_since_us = None

    def _landing_speed_m_s(self, height_m: float) -> float:
        """PX4's staged landing: MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1, MPC_LAND_SPEED below
        MPC_LAND_ALT2, linear between (heights above home)."""
        slow, fast = self._param("MPC_LAND_SPEED"), self._param("MPC_Z_VEL_MAX_DN")
        alt1, alt2 = self._param("MPC_LAND_ALT1"), self._param("MPC_LAND_ALT2")
        if fast <= slow or height_m <= alt2:
            return slow
        if height_m >= alt1 or alt1 <= alt2:
            return fast
        return slow + (fast - slow) * (height_m - alt2) / (alt1 - alt2)

    def _home_altitude_m(self) -> float:
        return -self.home_ned_m[2]

    def _start_return(self) -> None:
        """Return, as PX4's for a multicopter: climb (where it is) to RTL_RETURN_ALT above
        home unless already higher; fly home at that altitude; descend to RTL_DESCEND_ALT;
        wait RTL_LAND_DELAY; land. Each leg is the navigator's carrot (as reposition)."""
        est = self.estimate
        if est is None or self.landed():
            self.rtl_phase = "land"
            self._start_descent()
            return
        north, east, _ = est.position_ned_m
        altitude = self._home_altitude_m() + self._return_height_m(
            math.hypot(north - self.home_ned_m[0], east - self.home_ned_m[1]))
        altitude = max(est.altitude_m, altitude)          # (never down before flying home)
        self.rtl_phase = "climb"
        self._set_goal((north, east, altitude))
        self.report(SEV_INFO, f"Return: climbing to {altitude - self._home_altitude_m():.1f} m "
                              "above home")

    def _return_height_m(self, distance_m: float) -> float:
        """The return height above home, as PX4's RTL (calculate_return_alt_from_cone_half_
        angle): twice the distance within NAV_ACC_RAD; within RTL_MIN_DIST the cone's height
        (distance / tan RTL_CONE_ANG) but at least twice NAV_ACC_RAD; RTL_RETURN_ALT at most
        and beyond."""
        full = self._param("RTL_RETURN_ALT")
        cone = int(self._param("RTL_CONE_ANG"))
        if cone <= 0:
            return full
        acceptance = self._param("NAV_ACC_RAD")
        if distance_m <= acceptance:
            return min(2.0 * distance_m, full)
        height = full
        if distance_m <= self._param("RTL_MIN_DIST"):
            height = min(distance_m / math.tan(math.radians(min(max(cone, 1), 89))), full)
        return min(max(height, 2.0 * acceptance), full)

    def _return_setpoint(self, t_us: int, est: VehicleEstimate) -> FlightSetpoint:
        phase = self.rtl_phase
        if phase == "land":
            return self._descent_setpoint(t_us, est)
        if phase == "loiter":
            delay = self._param("RTL_LAND_DELAY")
            if delay >= 0.0 and t_us - self._rtl_loiter_us >= delay * 1e6:
                self.rtl_phase = "land"
                self._start_descent()
                self.report(SEV_INFO, "Return: landing")
                return self._descent_setpoint(t_us, est)
            return self._hold_setpoint()
        sp = self._approach_goal(t_us, est) if self._goal is not None else self._hold_setpoint()
        if self._goal is None:          # this leg is done: the next one
            home_n, home_e, _ = self.home_ned_m
            if phase == "climb":
                self.rtl_phase = "return"
                self._set_goal((home_n, home_e, sp.altitude_m))
                self.report(SEV_INFO, "Return: flying home")
            elif phase == "return":
                self.rtl_phase = "descend"
                descend = min(self._param("RTL_DESCEND_ALT"), self._param("RTL_RETURN_ALT"))
                self._set_goal((home_n, home_e,
                                min(sp.altitude_m, self._home_altitude_m() + descend)))
            elif phase == "descend":
                self.rtl_phase = "loiter"
                self._rtl_loiter_us = t_us
        return sp

    def _capture_hold(self) -> None:
        est = self.estimate
        if est is None:
            self._hold = FlightSetpoint("position")
            return
        north, east, _ = est.position_ned_m
        self._hold = FlightSetpoint("position", yaw_rad=est.euler_rad[2],
                                    altitude_m=max(est.altitude_m, 0.0), north_m=north, east_m=east)

    def _descent_setpoint(self, t_us: int, est: VehicleEstimate) -> FlightSetpoint:
        """Land where the vehicle is: the altitude set-point moves down at MPC_LAND_SPEED."""
        last_us, altitude = self._land_start or (t_us, est.altitude_m)
        speed = self._landing_speed_m_s(altitude - self._home_altitude_m())
        altitude = max(altitude - speed * max(t_us - last_us, 0) * 1e-6, -0.5)
        self._land_start = (t_us, altitude)
        hold = self._hold_setpoint()
        return replace(hold, altitude_m=altitude, north_m_s=0.0, east_m_s=0.0, up_m_s=0.0)

    def _set_goal(self, goal: tuple[float, float, float]) -> None:
        self._goal = goal
        self._goal_us = self.now_us

    def goal_reached(self) -> bool:
        return self._goal is None

    def _approach_goal(self, t_us: int, est: VehicleEstimate) -> FlightSetpoint:
        """Move the hold set-point towards the goal at the cruise speed (vertically at
        MPC_Z_VEL_MAX_UP/DN), braking before it, with the velocity fed forward, on a leash of
        the vehicle; once it is there and the vehicle with it, hold there."""
        hold = self._hold_setpoint()
        dt_s = (t_us - self._goal_us) * 1e-6
        self._goal_us = t_us
        goal_n, goal_e, goal_alt = self._goal
        north, east, altitude = hold.north_m, hold.east_m, hold.altitude_m
        d_n, d_e = goal_n - north, goal_e - east
        distance = math.hypot(d_n, d_e)
        v_n = v_e = v_up = 0.0
        if distance > 0.0:
            speed = min(self.cruise_speed_m_s(), math.sqrt(2.0 * NAV_ACC_M_S2 * distance))
            step = speed * dt_s
            if step >= distance:
                north, east = goal_n, goal_e
            else:
                v_n, v_e = speed * d_n / distance, speed * d_e / distance
                north += v_n * dt_s
                east += v_e * dt_s
        d_alt = goal_alt - altitude
        if d_alt != 0.0:
            limit = self._param("MPC_Z_VEL_MAX_UP" if d_alt > 0 else "MPC_Z_VEL_MAX_DN")
            speed = min(limit, math.sqrt(2.0 * NAV_ACC_M_S2 * abs(d_alt)))
            if speed * dt_s >= abs(d_alt):
                altitude = goal_alt
            else:
                v_up = math.copysign(speed, d_alt)
                altitude += v_up * dt_s
        est_n, est_e, _ = est.position_ned_m
        north = leash(north, est_n, NAV_LEASH_M)
        east = leash(east, est_e, NAV_LEASH_M)
        altitude = leash(altitude, est.altitude_m, NAV_LEASH_M)
        sp = FlightSetpoint("position", 0.0, 0.0, hold.yaw_rad, altitude, north, east, None,
                            v_n, v_e, v_up, 0.0)
        self._hold = sp
        if (north, east, altitude) == self._goal and math.hypot(
                goal_n - est_n, goal_e - est_e) < NAV_REACHED_M \
                and abs(goal_alt - est.altitude_m) < NAV_REACHED_M:
            self._goal = None
            self._hold = replace(sp, north_m_s=0.0, east_m_s=0.0, up_m_s=0.0)
        return self._hold

    def _hold_setpoint(self) -> FlightSetpoint:
        if self._hold is None:
            self._capture_hold()
        return self._hold

    # -- orbit (MAV_CMD_DO_ORBIT, PX4's FlightTaskOrbit) -------------------------------------
    def _orbit_setpoint(self, t_us: int, est: VehicleEstimate) -> FlightSetpoint:
        """Fly to the circle's nearest point first (the carrot), then around it: the point on
        the circle moves at the orbit's speed, its tangent velocity fed forward, on the
        carrot's leash of the vehicle; the yaw as the orbit's yaw behaviour says."""
        orbit = self.orbit
        if self._goal is not None:
            sp = self._approach_goal(t_us, est)
            if self._goal is not None:
                return replace(sp, yaw_rad=self._orbit_yaw(orbit, est, sp.north_m, sp.east_m))
            orbit.last_us = t_us
        dt_s = max(t_us - orbit.last_us, 0) * 1e-6
        orbit.last_us = t_us
        rate = orbit.direction * orbit.speed_m_s / orbit.radius_m
        est_n, est_e, _ = est.position_ned_m
        # the orbit point leads the vehicle's own bearing by at most NAV_LEASH_M along the
        # circle (it cannot run away when the vehicle lags, so the velocity fed forward stays
        # the tangent where the vehicle is)
        bearing = math.atan2(est_e - orbit.east_m, est_n - orbit.north_m)
        lead = wrap_pi(orbit.angle_rad + rate * dt_s - bearing) * orbit.direction
        lead = min(max(lead, -NAV_LEASH_M / orbit.radius_m), NAV_LEASH_M / orbit.radius_m)
        angle = wrap_pi(bearing + orbit.direction * lead)
        orbit.travelled_rad += max(wrap_pi(angle - orbit.angle_rad) * orbit.direction, 0.0)
        orbit.angle_rad = angle
        if orbit.turns > 0 and orbit.travelled_rad >= 2.0 * math.pi * orbit.turns:
            self.report(SEV_INFO, f"Orbit complete ({orbit.turns:g} turns): holding")
            self._enter("hold")
            return self._hold_setpoint()
        cos_a, sin_a = math.cos(orbit.angle_rad), math.sin(orbit.angle_rad)
        # the centripetal acceleration v²/r comes from the position loop's tilt, POS_KP per
        # metre of error: the point is placed that much inside the circle, so the vehicle
        # flies on it (the set-point carries no acceleration to feed forward)
        gain = self._param("POS_KP")
        inward = min(orbit.speed_m_s ** 2 / (orbit.radius_m * GRAVITY_M_S2 * gain),
                     0.5 * orbit.radius_m) if gain > 0.0 else 0.0
        north = orbit.north_m + (orbit.radius_m - inward) * cos_a
        east = orbit.east_m + (orbit.radius_m - inward) * sin_a
        v_n = -orbit.direction * orbit.speed_m_s * sin_a
        v_e = orbit.direction * orbit.speed_m_s * cos_a
        altitude = leash(orbit.altitude_m, est.altitude_m, NAV_LEASH_M)
        yaw = self._orbit_yaw(orbit, est, north, east)
        sp = FlightSetpoint("position", 0.0, 0.0, yaw, altitude, north, east, None, v_n, v_e,
                            0.0, rate if orbit.yaw_mode in (YAW_TO_CENTRE, YAW_TANGENT) else 0.0)
        self._hold = replace(sp, north_m_s=0.0, east_m_s=0.0, yaw_rate_rad_s=0.0)
        return sp

    @staticmethod
    def _orbit_yaw(orbit: Orbit, est: VehicleEstimate, north: float, east: float) -> float:
        if orbit.yaw_mode == YAW_TO_CENTRE:
            return math.atan2(orbit.east_m - east, orbit.north_m - north)
        if orbit.yaw_mode == YAW_TANGENT:
            return wrap_pi(math.atan2(east - orbit.east_m, north - orbit.north_m)
                           + orbit.direction * math.pi / 2)
        return orbit.initial_yaw_rad
