"""Set-points from outside (mixed into :class:`autopilot.vehicle.commander.Commander`, whose
state it uses): offboard targets (SET_ATTITUDE_TARGET / SET_POSITION_TARGET_*, per PX4's
offboard rules) and the sticks (MANUAL_CONTROL in POSCTL, ALTCTL, STABILIZED), both flown by a
carrot that leads the vehicle on a leash."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from autopilot.core.control import FlightSetpoint, VehicleEstimate, wrap_pi
from autopilot.vehicle import manual_control as sticks_mod
from autopilot.vehicle.manual_control import Sticks
from autopilot.vehicle.navigator import leash
from simlink.contract.px4 import (
    SEV_INFO,
)

# how far an offboard velocity carrot may lead the vehicle, per axis. The carrot is the
# position loop's integral action on the velocity error (it takes out drift); what it leads by
# while the vehicle accelerates must be caught up later, as overshoot: 2 m of leash gave a
# 1 m/s step 29 % overshoot, 0.25 m gives 13 % (the P term then adds at most POS_KP·0.25 m =
# 0.02 rad of tilt to the feed-forward); ALT_KP·0.5 m = 2 m/s² vertically; yaw 0.5 rad
OFFBOARD_LEASH_XY_M = 0.25
OFFBOARD_LEASH_Z_M = 0.5
OFFBOARD_LEASH_YAW_RAD = 0.5
# PX4 needs a set-point stream of at least 2 Hz before OFFBOARD is selected ("proof of life")
OFFBOARD_PROOF_OF_LIFE_S = 0.5


@dataclass(frozen=True)
class OffboardTarget:
    """Latest offboard set-point; an axis with neither a position nor a velocity keeps its
    last value (the carrot). Velocities are up positive like ``altitude_m``."""

    t_us: int
    roll_rad: float | None = None
    pitch_rad: float | None = None
    yaw_rad: float | None = None
    thrust_n: float | None = None
    altitude_m: float | None = None
    north_m: float | None = None
    east_m: float | None = None
    north_m_s: float | None = None
    east_m_s: float | None = None
    up_m_s: float | None = None
    yaw_rate_rad_s: float | None = None


class SetpointSources:
    """Mixed into :class:`~autopilot.vehicle.commander.Commander`, whose state it uses."""

    def on_offboard_target(self, target: OffboardTarget) -> None:
        self.offboard = self._limit_velocity(target)
        if self.failsafe == "offboard lost" and self.mode == "offboard":
            self.failsafe = None

    def _limit_velocity(self, target: OffboardTarget) -> OffboardTarget:
        """Velocity set-points within MPC_XY_VEL_MAX (horizontal norm, direction kept) and
        MPC_Z_VEL_MAX_UP / MPC_Z_VEL_MAX_DN, as PX4's position controller constrains them."""
        vn, ve, vu = target.north_m_s, target.east_m_s, target.up_m_s
        changes = {}
        if vn is not None or ve is not None:
            limit = self._param("MPC_XY_VEL_MAX")
            speed = math.hypot(vn or 0.0, ve or 0.0)
            if speed > limit:
                scale = limit / speed
                changes.update(north_m_s=None if vn is None else vn * scale,
                               east_m_s=None if ve is None else ve * scale)
        if vu is not None:
            limited = min(max(vu, -self._param("MPC_Z_VEL_MAX_DN")), self._param("MPC_Z_VEL_MAX_UP"))
            if limited != vu:
                changes["up_m_s"] = limited
        return replace(target, **changes) if changes else target

    def _offboard_fresh(self) -> bool:
        """The offboard set-points have not stopped (COM_OF_LOSS_T: the loss failsafe)."""
        target = self.offboard
        return (target is not None
                and self.now_us - target.t_us <= self._param("COM_OF_LOSS_T") * 1e6)

    def _offboard_streaming(self) -> bool:
        """OFFBOARD may be selected (or armed in): set-points are streaming, the newest no
        older than PX4's proof of life allows (a stream of at least 2 Hz, and never beyond
        COM_OF_LOSS_T)."""
        target = self.offboard
        limit_s = min(OFFBOARD_PROOF_OF_LIFE_S, self._param("COM_OF_LOSS_T"))
        return target is not None and self.now_us - target.t_us <= limit_s * 1e6

    def _reset_carrot(self) -> None:
        """Offboard starts from where the vehicle is (never from an old hold point)."""
        self._capture_hold()
        hold = self._hold
        self._carrot = (hold.north_m, hold.east_m, hold.altitude_m, hold.yaw_rad)
        self._carrot_us = self.now_us

    def _offboard_setpoint(self, est: VehicleEstimate) -> FlightSetpoint:
        target = self.offboard
        if target is None:
            return self._hold_setpoint()
        north, east, altitude, yaw = self._move_carrot(target, est)
        est_n, est_e, _ = est.position_ned_m
        vn, ve, vu, vyaw = target.north_m_s, target.east_m_s, target.up_m_s, target.yaw_rate_rad_s
        ff_up = vu or 0.0
        ff_yaw = vyaw or 0.0
        if target.roll_rad is not None:
            # attitude and thrust (PX4: an ignored thrust is zero): no altitude is held. The
            # carrot follows the vehicle, so a position target that comes next starts where
            # the vehicle is (and the altitude loop does not wind up meanwhile)
            self._carrot = (est_n, est_e, est.altitude_m, target.yaw_rad)
            return FlightSetpoint("attitude", target.roll_rad, target.pitch_rad or 0.0,
                                  target.yaw_rad, est.altitude_m, thrust_n=target.thrust_n)
        return FlightSetpoint("position", 0.0, 0.0, yaw, altitude, north, east, None,
                              vn or 0.0, ve or 0.0, ff_up, ff_yaw)

    def _move_carrot(self, target: OffboardTarget, est: VehicleEstimate
                     ) -> tuple[float, float, float, float]:
        """The carrot (north, east, altitude, yaw) one step on: per axis, a position is the
        set-point, else a velocity moves it on a leash of the vehicle, else it stays."""
        if self._carrot is None:
            self._reset_carrot()
        t_us = self.now_us
        dt_s = (t_us - self._carrot_us) * 1e-6
        self._carrot_us = t_us
        north, east, altitude, yaw = self._carrot
        est_n, est_e, _ = est.position_ned_m
        # per axis: a position is the set-point; else a velocity moves the carrot on a leash
        vn, ve, vu, vyaw = target.north_m_s, target.east_m_s, target.up_m_s, target.yaw_rate_rad_s
        if target.north_m is not None:
            north = target.north_m
        elif vn is not None:
            north = leash(north + vn * dt_s, est_n, OFFBOARD_LEASH_XY_M)
        if target.east_m is not None:
            east = target.east_m
        elif ve is not None:
            east = leash(east + ve * dt_s, est_e, OFFBOARD_LEASH_XY_M)
        if target.altitude_m is not None:
            altitude = target.altitude_m
        elif vu is not None:
            altitude = leash(altitude + vu * dt_s, est.altitude_m, OFFBOARD_LEASH_Z_M)
        if target.yaw_rad is not None:
            yaw = target.yaw_rad
        elif vyaw is not None:
            est_yaw = est.euler_rad[2]
            lead = leash(wrap_pi(yaw + vyaw * dt_s - est_yaw), 0.0, OFFBOARD_LEASH_YAW_RAD)
            yaw = wrap_pi(est_yaw + lead)
        self._carrot = (north, east, altitude, yaw)
        return self._carrot

    def on_manual_control(self, sticks: Sticks) -> None:
        """A MANUAL_CONTROL (already clamped by :func:`manual_control.sticks_from_message`)."""
        self.sticks = sticks
        self._sticks_optional = False
        if self.failsafe == "manual control lost":
            self.report(SEV_INFO, "Manual control regained")
            self.failsafe = None

    def _sticks_lost(self) -> bool:
        sticks = self.sticks
        return sticks is None or self.now_us - sticks.t_us > self._param("COM_RC_LOSS_T") * 1e6

    def _live_sticks(self) -> Sticks:
        """The sticks in effect: centred once they are lost (the failsafe acts on the loss)."""
        if self._sticks_lost():
            return Sticks(self.now_us, 0.0, 0.0, 0.0, 0.0)
        return self.sticks

    def _stick_setpoint(self, est: VehicleEstimate) -> FlightSetpoint:
        self._param("COM_RC_LOSS_T")                  # (the copy of the values is current)
        values = self._param_values
        sticks = self._live_sticks()
        climb = sticks_mod.climb_rate_m_s(sticks, values)
        yaw_rate = sticks_mod.yaw_rate_rad_s(sticks, values)
        mode = self.mode
        if mode == "position":
            vn, ve = sticks_mod.velocity_ne_m_s(sticks, est.euler_rad[2], values)
            speed = math.hypot(vn, ve)
            limit = values["MPC_XY_VEL_MAX"]
            if speed > limit:
                vn, ve = vn * limit / speed, ve * limit / speed
            target = OffboardTarget(self.now_us, north_m_s=vn, east_m_s=ve, up_m_s=climb,
                                    yaw_rate_rad_s=yaw_rate)
            north, east, altitude, yaw = self._move_carrot(target, est)
            return FlightSetpoint("position", 0.0, 0.0, yaw, altitude, north, east, None,
                                  vn, ve, climb, yaw_rate)
        roll, pitch = sticks_mod.tilt_rad(sticks, values)
        if mode == "altctl":
            target = OffboardTarget(self.now_us, up_m_s=climb, yaw_rate_rad_s=yaw_rate)
            _, _, altitude, yaw = self._move_carrot(target, est)
            return FlightSetpoint("attitude", roll, pitch, yaw, altitude, up_m_s=climb,
                                  yaw_rate_rad_s=yaw_rate)
        # stabilized: the throttle is the thrust; the altitude carrot follows the vehicle
        hover_n, full_n = self.thrust_limits_n
        fraction = sticks_mod.thrust_fraction(sticks, hover_n / full_n if full_n else 0.5, values)
        target = OffboardTarget(self.now_us, yaw_rate_rad_s=yaw_rate)
        _, _, _, yaw = self._move_carrot(target, est)
        est_n, est_e, _ = est.position_ned_m
        self._carrot = (est_n, est_e, est.altitude_m, yaw)
        return FlightSetpoint("attitude", roll, pitch, yaw, est.altitude_m,
                              thrust_n=fraction * full_n, yaw_rate_rad_s=yaw_rate)
