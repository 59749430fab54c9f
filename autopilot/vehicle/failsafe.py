"""Failsafes, as PX4's commander/failsafe (mixed into
:class:`autopilot.vehicle.commander.Commander`, whose state it uses): GCS link loss
(NAV_DLL_ACT), offboard loss (COM_OBL_ACT), manual control loss (NAV_RCL_ACT), the battery
levels (COM_LOW_BAT_ACT), the geofence (GF_ACTION) and the estimator's faults (a failed IMU,
a lost GPS, a failed barometer: docs/estimation.md), each in simulated time."""

from __future__ import annotations

import math
from dataclasses import replace

from autopilot.core.control import FlightSetpoint, VehicleEstimate
from autopilot.vehicle import geofence
from autopilot.vehicle.geofence import Fence
from autopilot.vehicle.navigator import CMD_LAND, NAV_ACC_M_S2
from simlink.contract.px4 import (
    SEV_CRITICAL,
    SEV_INFO,
    SEV_WARNING,
)

# the geofence's prediction (GF_PREDICT) models a stop as the navigator flies one: at most
# NAV_ACC_M_S2, reached at PX4's default MPC_JERK_AUTO (the vehicle lags its carrot)
FENCE_BRAKE_JERK_M_S3 = 4.0
# failsafe actions, by PX4's param values: NAV_DLL_ACT (0 disabled) and COM_OBL_ACT
DLL_ACTIONS = {1: "hold", 2: "rtl", 3: "land"}
RCL_ACTIONS = DLL_ACTIONS                 # NAV_RCL_ACT, the same values
# COM_RCL_EXCEPT bits: the modes (the user's choice) in which a manual control loss is ignored
RCL_EXCEPT_BITS = {"mission": 1, "hold": 2, "takeoff": 2, "offboard": 4}
OBL_ACTIONS = {0: "land", 1: "hold", 2: "rtl"}
ACTION_BY_GF = {geofence.ACTION_HOLD: "hold", geofence.ACTION_RTL: "rtl", geofence.ACTION_LAND: "land"}
# the estimator's faults (autopilot.core.sensor_estimator), what they mean and the failsafe
ESTIMATOR_FAULTS = {
    "imu": ("IMU failure: attitude estimate invalid", "imu failure"),
    "gps": ("GPS lost: position estimate invalid", "gps lost"),
    "baro": ("Baro fault: height from GPS", None),
}


class Failsafes:
    """Mixed into :class:`~autopilot.vehicle.commander.Commander`, whose state it uses."""

    def on_battery(self, remaining: float) -> None:
        """The battery's charge (0..1): PX4's low / critical / emergency levels against
        BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR, each reported once as it is crossed; at
        critical COM_LOW_BAT_ACT 2 lands, 3 returns (and lands at emergency)."""
        if remaining <= self._param("BAT_EMERGEN_THR"):
            level = "emergency"
        elif remaining <= self._param("BAT_CRIT_THR"):
            level = "critical"
        elif remaining <= self._param("BAT_LOW_THR"):
            level = "low"
        else:
            level = "ok"
        order = ("ok", "low", "critical", "emergency")
        if order.index(level) <= order.index(self.battery_level):
            return                      # (a battery does not recharge in flight)
        self.battery_level = level
        self.report(SEV_CRITICAL if level != "low" else SEV_WARNING,
                    f"Battery {level}: {remaining * 100:.0f} % remaining")
        action = int(self._param("COM_LOW_BAT_ACT"))
        if not self.armed or self.landed() or level == "low" or action == 0:
            return
        if action == 3 and level == "critical":
            self._trigger("battery critical", "rtl", self.now_us)
        elif self.mode != "land":
            self._trigger(f"battery {level}", "land", self.now_us)

    def on_estimator_faults(self, faults: frozenset[str]) -> None:
        """The estimator's faults changed. A new IMU failure or GPS loss in flight lands, as
        PX4's descend without a position: the set-point becomes level attitude while the
        altitude comes down on the barometer (:meth:`_degraded_setpoint`; with the IMU failed
        the attitude coasts on the dynamics, a best effort for the seconds of a descent). A barometer
        fault only warns: the
        estimator flies on GPS height. Arming is denied while any fault lasts."""
        new = faults - self.estimator_faults
        for fault in sorted(faults - self.estimator_faults):
            self.report(SEV_CRITICAL, ESTIMATOR_FAULTS[fault][0])
        for fault in sorted(self.estimator_faults - faults):
            self.report(SEV_INFO, f"Estimator: {fault} recovered")
        self.estimator_faults = faults
        cause = next((ESTIMATOR_FAULTS[f][1] for f in ("imu", "gps") if f in new), None)
        if cause is not None and self.armed and not self.landed():
            self._trigger(cause, "land", self.now_us)

    def _degraded_setpoint(self, sp: FlightSetpoint, est: VehicleEstimate) -> FlightSetpoint:
        """The set-point with a failed IMU or lost GPS: level, no horizontal position loop."""
        if sp.mode == "position" and ("imu" in self.estimator_faults or "gps" in self.estimator_faults):
            return replace(sp, mode="attitude", roll_rad=0.0, pitch_rad=0.0)
        return sp

    def on_gcs_heartbeat(self) -> None:
        self.gcs_heartbeat_us = self.now_us
        if self.failsafe == "gcs link lost":
            self.report(SEV_INFO, "GCS link regained")
            self.failsafe = None

    def _trigger(self, cause: str, action: str, t_us: int, detail: str | None = None) -> None:
        """Take a failsafe action: "hold", "land" or "rtl" (from the action param's value)."""
        self.failsafe = cause
        self._failsafe_since_us = t_us
        text = {"land": "landing", "rtl": "returning", "hold": "holding position"}[action]
        why = cause if detail is None else f"{cause} ({detail})"
        self.report(SEV_CRITICAL, f"Failsafe: {why}, {text}")
        if action == "rtl" and self.mode == "rtl":
            return        # already returning: keep the leg it is on
        self._enter(action)

    def _check_failsafes(self, t_us: int) -> None:
        if not self.armed:
            return
        if self.failsafe is None:
            last_hb = self.gcs_heartbeat_us
            # (the action is looked up only once a GCS has been heard: every step otherwise)
            dll_action = None if last_hb is None else DLL_ACTIONS.get(int(self._param("NAV_DLL_ACT")))
            if (dll_action is not None and last_hb is not None
                    and t_us - last_hb > self._param("COM_DL_LOSS_T") * 1e6):
                self._trigger("gcs link lost", dll_action, t_us)
            elif self.mode == "offboard" and not self._offboard_fresh():
                self._trigger("offboard lost", OBL_ACTIONS[int(self._param("COM_OBL_ACT"))], t_us)
            elif self.sticks is not None and not self._sticks_optional \
                    and self._sticks_lost():
                rcl_action = RCL_ACTIONS.get(int(self._param("NAV_RCL_ACT")))
                excepted = int(self._param("COM_RCL_EXCEPT")) & RCL_EXCEPT_BITS.get(
                    self.user_mode, 0)
                self._sticks_optional = True           # (one failsafe per loss)
                if rcl_action is not None and not excepted:
                    self._trigger("manual control lost", rcl_action, t_us)
        elif self.mode == "hold" and self.failsafe != "geofence" \
                and t_us - self._failsafe_since_us > self._param("COM_FS_HOLD_T") * 1e6:
            self.report(SEV_CRITICAL, f"Failsafe: {self.failsafe} for too long, landing")
            self._enter("land")

    def set_fence(self, fence: Fence) -> None:
        """A new uploaded fence (or none): checked at the next interval."""
        self.fence = fence
        self._fence_check_us = None

    def _fence_limits(self) -> geofence.Limits:
        return geofence.Limits(int(self._param("GF_ACTION")), self._param("GF_MAX_HOR_DIST"),
                               self._param("GF_MAX_VER_DIST"), bool(self._param("GF_PREDICT")))

    def _fence_violation(self, north_m: float, east_m: float, altitude_m: float,
                         ignore: tuple[int, ...] = (geofence.ACTION_NONE, geofence.ACTION_WARN)
                         ) -> str | None:
        """Why the local point is outside the fence, or None (also when GF_ACTION is in
        ``ignore``: as PX4, a target is checked unless the action is None or Warning, arming
        unless it is None)."""
        limits = self._fence_limits()
        if limits.action in ignore:
            return None
        return geofence.violation(self.fence, limits, north_m, east_m,
                                  altitude_m - self._home_altitude_m(), self.home_ned_m)

    def _mission_inside_fence(self) -> bool:
        """PX4's mission feasibility check against the fence: every positioned item inside."""
        est = self.estimate
        for step in self.mission_plan:
            if step.north_m is None and step.altitude_m is None:
                continue
            north = step.north_m if step.north_m is not None else est.position_ned_m[0]
            east = step.east_m if step.east_m is not None else est.position_ned_m[1]
            height = 0.0
            if step.altitude_m is not None and step.command != CMD_LAND:
                height = step.altitude_m if step.altitude_relative else \
                    step.altitude_m - self._home_altitude_m()
            if self._fence_violation(north, east, height + self._home_altitude_m()) is not None:
                self.report(SEV_CRITICAL, f"Geofence violation for waypoint {step.seq + 1}")
                return False
        return True

    def _check_geofence(self, est: VehicleEstimate) -> None:
        """Every CHECK_INTERVAL_US: the position (with GF_PREDICT, the point the vehicle would
        stop at) against the fence. A new breach takes GF_ACTION once; the vehicle must come
        back inside before another breach acts again."""
        limits = self._fence_limits()
        if not self.armed or limits.action == geofence.ACTION_NONE:
            self.fence_breached = None
            return
        north, east, _ = est.position_ned_m
        v_n, v_e, v_d = est.velocity_ned_m_s
        altitude = est.altitude_m
        if limits.predict:
            speed = math.hypot(v_n, v_e)
            if speed > 0.0:
                reach = geofence.braking_distance_m(speed, NAV_ACC_M_S2, FENCE_BRAKE_JERK_M_S3)
                north += v_n / speed * reach
                east += v_e / speed * reach
            if v_d < 0.0:                  # climbing (descending cannot breach a ceiling)
                altitude += geofence.braking_distance_m(-v_d, NAV_ACC_M_S2, FENCE_BRAKE_JERK_M_S3)
        reason = geofence.violation(self.fence, limits, north, east,
                                    altitude - self._home_altitude_m(), self.home_ned_m)
        was = self.fence_breached
        self.fence_breached = reason
        if reason is None or was is not None:
            return
        action = limits.action
        if action == geofence.ACTION_WARN:
            self.report(SEV_CRITICAL, f"Geofence violation: {reason}")
            return
        if action == geofence.ACTION_TERMINATE:
            self.report(SEV_CRITICAL, f"Geofence violation: {reason}: flight termination")
            self._disarmed("Flight termination: motors stopped")
            return
        self._trigger("geofence", ACTION_BY_GF[action], self.now_us, detail=reason)
        if action == geofence.ACTION_HOLD:
            self._stop_here(est)

    def _stop_here(self, est: VehicleEstimate) -> None:
        """Hold where the vehicle can stop: the navigator's carrot starts where the vehicle
        is and brakes to a halt at NAV_ACC_M_S2 along its velocity (a hold point captured
        at the position would be overshot by the braking distance)."""
        self._capture_hold()
        north, east, altitude = est.position_ned_m[0], est.position_ned_m[1], est.altitude_m
        v_n, v_e, v_d = est.velocity_ned_m_s
        speed = math.hypot(v_n, v_e)
        if speed > 0.0:
            stop = speed * speed / (2.0 * NAV_ACC_M_S2)
            north += v_n / speed * stop
            east += v_e / speed * stop
        if v_d < 0.0:
            altitude += v_d * v_d / (2.0 * NAV_ACC_M_S2)
        self._set_goal((north, east, altitude))
