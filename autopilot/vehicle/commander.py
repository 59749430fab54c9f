"""Commander and navigator: arming, flight modes, set-point source, failsafes (docs/protocol.md).

Pure: it is told the simulated time and the estimate every step, and it is handed the
commands the links received. Every timeout is in simulated time. Modes and their PX4
``custom_mode`` encoding (main mode << 16 | sub mode << 24), so PX4-aware clients
(QGroundControl, MAVSDK, MAVProxy) show and set them by name:

=========  ==================  ===========================================================
mode       PX4 (main, sub)     set-point
=========  ==================  ===========================================================
hold       AUTO.LOITER (4, 3)  position and yaw captured on entry
takeoff    AUTO.TAKEOFF (4, 2) climb above the entry point, then hold
land       AUTO.LAND (4, 6)    descend at MPC_LAND_SPEED, disarm COM_DISARM_LAND after touchdown
mission    AUTO.MISSION (4, 4) the scenario's schedule (a scripted flight), else the uploaded
                               mission (:mod:`autopilot.vehicle.mission`)
rtl        AUTO.RTL (4, 5)     climb to RTL_RETURN_ALT, fly home, descend to RTL_DESCEND_ALT, land
offboard   OFFBOARD (6, 0)     SET_ATTITUDE_TARGET / SET_POSITION_TARGET_LOCAL_NED
position   POSCTL (3, 0)       the sticks' velocity (MANUAL_CONTROL); hold without sticks
altctl     ALTCTL (2, 0)       the sticks' tilt, climb rate and yaw rate (needs sticks)
stabilized STABILIZED (7, 0)   the sticks' tilt, thrust and yaw rate (needs sticks)
=========  ==================  ===========================================================

Sticks (:mod:`autopilot.vehicle.manual_control`): a loss of MANUAL_CONTROL for COM_RC_LOSS_T,
once sticks were seen while armed, takes NAV_RCL_ACT (PX4's manual-control-loss failsafe;
COM_RCL_EXCEPT excepts mission, hold and offboard). The geofence
(:mod:`autopilot.vehicle.geofence`) is checked in every mode.

Offboard position and velocity set-points (as PX4's, per axis): a position is tracked as
given; a velocity moves a position "carrot" at that velocity in simulated time and is fed
forward to the loop's derivative, so the vehicle flies the velocity and the position loop
takes out the drift. The carrot is kept within a leash of the vehicle (it cannot wind up
when the vehicle cannot follow). Position and velocity together: the position is tracked
with the velocity as feed-forward. An axis given neither keeps its last carrot.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from autopilot.core.control import FlightSetpoint, VehicleEstimate, wrap_pi
from autopilot.vehicle import geofence
from autopilot.vehicle import manual_control as sticks_mod
from autopilot.vehicle.geofence import Fence
from autopilot.vehicle.manual_control import STICK_MODES, Sticks
from autopilot.vehicle.mission import NavStep
from simlink.px4 import (  # noqa: F401  (re-exported for the links)
    ACCEPTED,
    DENIED,
    FAILED,
    MODES,
    SEV_CRITICAL,
    SEV_INFO,
    SEV_NOTICE,
    SEV_WARNING,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    mode_from_px4,
    px4_custom_mode,
)
from simlink.scenario import Scenario

LANDED_ALTITUDE_M = 0.08
LANDED_SPEED_M_S = 0.15
TAKEOFF_REACHED_M = 0.15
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
# the navigator's carrot (reposition, return): it approaches its goal at the cruise speed and
# brakes at NAV_ACC_M_S2 before it; it may lead the vehicle by NAV_LEASH_M per axis (as the
# offboard carrot, and for the same reason: what it leads by comes back as overshoot)
NAV_ACC_M_S2 = 1.5
NAV_LEASH_M = 0.25
NAV_REACHED_M = 0.3          # the vehicle is this close to a carrot that stopped: arrived
MAX_NAV_DISTANCE_M = 10_000.0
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
# MAV_CMD of the mission items the navigator flies
CMD_WAYPOINT, CMD_LOITER_TIME, CMD_RTL, CMD_LAND, CMD_TAKEOFF = 16, 19, 20, 21, 22
CMD_CHANGE_SPEED = 178
# MISSION_STATE (MISSION_CURRENT.mission_state)
MISSION_STATE_NO_MISSION, MISSION_STATE_NOT_STARTED, MISSION_STATE_ACTIVE = 1, 2, 3
MISSION_STATE_COMPLETE = 5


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


def _leash(value: float, centre: float, leash: float) -> float:
    return min(max(value, centre - leash), centre + leash)


class Commander:
    """Decides the mode, the set-point and whether the motors may run."""

    def __init__(self, params, scenario: Scenario | None,
                 report: Callable[[int, str], None]):
        self.params = params
        self._param_version = -1          # the param-store version _param_values were copied at
        self._param_values: dict[str, float] = {}
        self.scenario = scenario
        self.report = report
        self.armed = False
        self.mode = "mission" if scenario is not None and scenario.setpoints else "hold"
        self.user_mode = self.mode            # the mode the user chose (a failsafe may differ)
        self.sim_link_alive = False
        self.now_us = 0
        self.estimate: VehicleEstimate | None = None
        self.setpoint: FlightSetpoint | None = None
        self._hold: FlightSetpoint | None = None
        self._takeoff_alt_m = 0.0
        self._land_start: tuple[int, float] | None = None
        self._landed_since_us: int | None = None
        self.offboard: OffboardTarget | None = None
        self.gcs_heartbeat_us: int | None = None
        self.failsafe: str | None = None
        self._failsafe_since_us = 0
        self._scenario_sp = None
        self._carrot: tuple[float, float, float, float] | None = None   # n, e, alt, yaw
        self._carrot_us = 0
        self.home_ned_m = (0.0, 0.0, 0.0)     # home in the local frame (DO_SET_HOME moves it)
        self._goal: tuple[float, float, float] | None = None    # where hold is heading
        self._goal_us = 0
        self.speed_override_m_s: float | None = None     # DO_CHANGE_SPEED (this flight)
        self.rtl_phase: str | None = None     # climb, return, descend, loiter, land
        self.scripted = scenario is not None and bool(scenario.setpoints)
        self.mission_plan: tuple[NavStep, ...] = ()
        self.mission_seq = 0                  # the current item (MISSION_CURRENT)
        self.mission_reached: list[int] = []  # MISSION_ITEM_REACHED to send
        self.mission_phase: str | None = None  # takeoff, goto, hold, land; None: not flying it
        self.mission_started = False
        self.mission_finished = False
        self._mission_hold_until_us = 0
        self.battery_level = "ok"             # ok, low, critical, emergency (PX4's warnings)
        self._rtl_loiter_us = 0
        self.sticks: Sticks | None = None     # the last MANUAL_CONTROL
        # no failsafe on a loss of sticks: armed without them (as PX4), or this loss handled
        self._sticks_optional = True
        self.thrust_limits_n = (0.0, 0.0)     # hover and full collective (the flight stack's)
        self.fence = Fence()                  # the uploaded fence (GF_* params bound it too)
        self.fence_breached: str | None = None    # why the last check found the vehicle outside
        self._fence_check_us: int | None = None

    # -- queries ----------------------------------------------------------------------
    @property
    def custom_mode(self) -> int:
        return px4_custom_mode(self.mode)

    def _param(self, name: str) -> float:
        """A param's value in effect. The commander reads some every step (failsafe actions and
        timeouts), so the values are copied once per param-store version, taken with it
        atomically (``snapshot``), instead of locking the store for every read."""
        params = self.params
        if params.version != self._param_version:
            snapshot = params.snapshot()
            self._param_values = dict(snapshot.values)
            self._param_version = snapshot.version
        return self._param_values[name]

    def landed(self) -> bool:
        est = self.estimate
        return (est is not None and est.altitude_m < LANDED_ALTITUDE_M
                and abs(est.velocity_ned_m_s[2]) < LANDED_SPEED_M_S)

    # -- commands (return MAV_RESULT) ---------------------------------------------------
    def arm(self) -> int:
        if self.armed:
            return ACCEPTED
        if not self.sim_link_alive or self.estimate is None:
            self.report(SEV_CRITICAL, "Arming denied: no live simulator link")
            return TEMPORARILY_REJECTED
        if self.mode == "offboard" and not self._offboard_streaming():
            self.report(SEV_CRITICAL, "Arming denied: offboard mode without set-points")
            return TEMPORARILY_REJECTED
        if self.battery_level in ("critical", "emergency"):
            self.report(SEV_CRITICAL, f"Arming denied: battery {self.battery_level}")
            return TEMPORARILY_REJECTED
        est = self.estimate
        outside = self._fence_violation(est.position_ned_m[0], est.position_ned_m[1],
                                        est.altitude_m, ignore=(geofence.ACTION_NONE,))
        if outside is not None:
            self.report(SEV_CRITICAL, f"Arming denied: Geofence violation: {outside}")
            return TEMPORARILY_REJECTED
        if self.mode == "mission" and not self.scripted and not self._mission_inside_fence():
            return TEMPORARILY_REJECTED
        if self.mode in ("altctl", "stabilized") and self._sticks_lost():
            self.report(SEV_CRITICAL, "Arming denied: manual control lost")
            return TEMPORARILY_REJECTED
        self.armed = True
        self._sticks_optional = self._sticks_lost()
        self._landed_since_us = None
        if self.mode in ("hold", "position"):
            self._capture_hold()
        if self.mode == "offboard" or self.mode in STICK_MODES:
            self._reset_carrot()
        self.report(SEV_INFO, f"Armed ({self.mode})")
        if self.mode == "mission" and not self.scripted:
            self._start_mission()
        return ACCEPTED

    def disarm(self, force: bool = False) -> int:
        if not self.armed:
            return ACCEPTED
        if not force and not self.landed():
            self.report(SEV_CRITICAL, "Disarming denied: not landed (use force)")
            return TEMPORARILY_REJECTED
        self._disarmed("Disarmed")
        return ACCEPTED

    def _disarmed(self, text: str) -> None:
        """Every disarm, by the user or after landing, ends the flight's failsafe (as PX4's
        failsafe state machine, which clears on disarm) and leaves no land or take-off mode
        behind that the next arming would resume: the vehicle waits in hold."""
        self.armed = False
        self.speed_override_m_s = None
        self.report(SEV_INFO, text)
        if self.mode == "mission" and self.mission_phase == "land":
            self._item_reached()             # a mission's landing ends with the disarm
            self._mission_done()
        self.mission_phase = None
        if self.failsafe is not None:
            self.report(SEV_INFO, f"Failsafe cleared ({self.failsafe}): disarmed")
            self.failsafe = None
        if self.mode in ("land", "takeoff", "rtl") or (self.mode == "mission"
                                                      and not self.scripted):
            self._enter("hold")

    def takeoff(self, altitude_amsl_m: float, home_amsl_m: float) -> int:
        if not self.armed:
            self.report(SEV_CRITICAL, "Takeoff denied: not armed")
            return TEMPORARILY_REJECTED
        minimum = self._param("MIS_TAKEOFF_ALT")
        if altitude_amsl_m is None or not math.isfinite(altitude_amsl_m):
            rel = minimum
        else:
            rel = altitude_amsl_m - home_amsl_m
            # as PX4's navigator: a target below home + MIS_TAKEOFF_ALT is raised to it (MAVProxy's
            # ``takeoff 2`` sends 2 m AMSL)
            if rel < minimum - 0.1:
                self.report(SEV_CRITICAL, f"Using minimum takeoff altitude: {minimum:.2f} m")
            rel = max(rel, minimum)
        if not 0.2 <= rel <= 500.0:
            self.report(SEV_CRITICAL, f"Takeoff denied: altitude {rel:.1f} m above home out of range")
            return DENIED
        self._takeoff_alt_m = rel
        self._user_choice("takeoff")
        self._enter("takeoff")
        return ACCEPTED

    def land(self) -> int:
        if not self.armed:
            self.report(SEV_WARNING, "Land rejected: not armed")
            return TEMPORARILY_REJECTED
        self._user_choice("land")
        self._enter("land")
        return ACCEPTED

    def return_to_launch(self) -> int:
        """MAV_CMD_NAV_RETURN_TO_LAUNCH, or AUTO.RTL selected: PX4's multicopter Return."""
        if not self.armed:
            self.report(SEV_WARNING, "Return rejected: not armed")
            return TEMPORARILY_REJECTED
        if self.landed():
            self.report(SEV_WARNING, "Return rejected: landed")
            return TEMPORARILY_REJECTED
        self._user_choice("rtl")
        self._enter("rtl")
        return ACCEPTED

    def set_mode(self, mode: str) -> int:
        """A mode the user chose (SET_MODE, MAV_CMD_DO_SET_MODE)."""
        if mode not in MODES:
            return UNSUPPORTED
        if mode == "rtl":
            return self.return_to_launch()
        if mode == "mission" and not self.scripted and not self.mission_plan:
            self.report(SEV_CRITICAL, "Mission mode rejected: no mission uploaded")
            return TEMPORARILY_REJECTED
        if mode == "mission" and not self.scripted and not self._mission_inside_fence():
            return TEMPORARILY_REJECTED
        if mode == "offboard" and not self._offboard_streaming():
            self.report(SEV_CRITICAL, "Offboard mode rejected: no recent offboard set-point")
            return TEMPORARILY_REJECTED
        if mode in ("altctl", "stabilized") and self._sticks_lost():
            self.report(SEV_CRITICAL, f"{mode.capitalize()} mode rejected: no manual control")
            return TEMPORARILY_REJECTED
        if mode == "takeoff":
            return self.takeoff(float("nan"), 0.0)
        if mode == "land" and not self.armed:
            self.report(SEV_WARNING, "Land rejected: not armed")
            return TEMPORARILY_REJECTED
        self._user_choice(mode)
        self._enter(mode)
        return ACCEPTED

    def _user_choice(self, mode: str) -> None:
        """The user's explicit choice supersedes a failsafe whose cause no longer applies: an
        offboard loss does not apply outside offboard, and offboard is only (re-)entered on
        fresh set-points. A geofence breach is cleared by a mode change, as PX4's (so the user
        can fly back in; it triggers again only on a new breach). (A GCS link loss clears with
        the link's next HEARTBEAT.)"""
        self.user_mode = mode
        if self.failsafe in ("offboard lost", "geofence"):
            self.report(SEV_INFO, f"Failsafe cleared ({self.failsafe}): {mode} selected")
            self.failsafe = None

    def reposition(self, north_m: float | None, east_m: float | None,
                   altitude_m: float | None, yaw_rad: float | None, change_mode: bool,
                   speed_m_s: float | None = None) -> int:
        """MAV_CMD_DO_REPOSITION: fly to a point in hold (AUTO.LOITER), as PX4's navigator. None
        keeps the current coordinate; ``change_mode`` (MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)
        switches to hold, without it the vehicle must already be in hold."""
        if not self.armed or self.landed():
            self.report(SEV_WARNING, "Reposition rejected: not flying")
            return TEMPORARILY_REJECTED
        if not change_mode and self.mode not in ("hold", "position"):
            self.report(SEV_WARNING, "Reposition rejected: not in hold (no change-mode flag)")
            return DENIED
        est = self.estimate
        north = est.position_ned_m[0] if north_m is None else north_m
        east = est.position_ned_m[1] if east_m is None else east_m
        altitude = est.altitude_m if altitude_m is None else altitude_m
        distance = math.hypot(north - est.position_ned_m[0], east - est.position_ned_m[1])
        if distance > MAX_NAV_DISTANCE_M:
            self.report(SEV_WARNING, f"Reposition rejected: {distance / 1000:.0f} km away")
            return DENIED
        home_alt = -self.home_ned_m[2]
        if not 0.5 <= altitude - home_alt <= 500.0:
            self.report(SEV_WARNING, f"Reposition rejected: {altitude - home_alt:.1f} m above home")
            return DENIED
        if self._fence_violation(north, east, altitude) is not None:
            # as PX4: the command is taken (commander acks it, the mode changes) but the
            # navigator keeps the vehicle where it is
            self.report(SEV_CRITICAL, "Reposition is outside geofence")
            if self.mode != "hold":
                self._user_choice("hold")
                self._enter("hold")
            return ACCEPTED
        if speed_m_s is not None and speed_m_s > 0.0:
            self.speed_override_m_s = min(speed_m_s, self._param("MPC_XY_VEL_MAX"))
        self._user_choice("hold")
        if self.mode != "hold":
            self._enter("hold")
        if yaw_rad is not None:
            self._hold = replace(self._hold_setpoint(), yaw_rad=wrap_pi(yaw_rad))
        self._set_goal((north, east, altitude))
        self.report(SEV_INFO, f"Reposition to {north:.1f}, {east:.1f} m N/E, {altitude:.1f} m")
        return ACCEPTED

    def set_home(self, north_m: float, east_m: float, down_m: float) -> int:
        """MAV_CMD_DO_SET_HOME: where return flies to (the local frame stays where it is)."""
        if not all(math.isfinite(v) for v in (north_m, east_m, down_m)):
            return DENIED
        if math.hypot(north_m, east_m) > MAX_NAV_DISTANCE_M or abs(down_m) > 1000.0:
            self.report(SEV_WARNING, "Set home rejected: too far from the origin")
            return DENIED
        self.home_ned_m = (north_m, east_m, down_m)
        self.report(SEV_INFO, f"Home set to {north_m:.1f}, {east_m:.1f}, {down_m:.1f} m NED")
        return ACCEPTED

    def change_speed(self, speed_type: int, speed_m_s: float) -> int:
        """MAV_CMD_DO_CHANGE_SPEED for a multicopter, as PX4: ground speed (types 0 and 1) of
        the navigator's flights; −1 keeps it, −2 (or 0) goes back to MPC_XY_CRUISE."""
        if speed_type not in (0, 1):
            self.report(SEV_WARNING, f"Change speed rejected: speed type {speed_type}")
            return DENIED
        if speed_m_s == -1.0:
            return ACCEPTED
        if speed_m_s == -2.0 or speed_m_s == 0.0:
            self.speed_override_m_s = None
            return ACCEPTED
        limit = self._param("MPC_XY_VEL_MAX")
        if not (math.isfinite(speed_m_s) and 0.0 < speed_m_s <= limit):
            self.report(SEV_WARNING, f"Change speed rejected: not in (0, {limit:.1f}] m/s")
            return DENIED
        self.speed_override_m_s = speed_m_s
        self.report(SEV_INFO, f"Speed set to {speed_m_s:.1f} m/s")
        return ACCEPTED

    def cruise_speed_m_s(self) -> float:
        override = self.speed_override_m_s
        return self._param("MPC_XY_CRUISE") if override is None else override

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

    def on_gcs_heartbeat(self) -> None:
        self.gcs_heartbeat_us = self.now_us
        if self.failsafe == "gcs link lost":
            self.report(SEV_INFO, "GCS link regained")
            self.failsafe = None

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

    # -- per step -----------------------------------------------------------------------
    def update(self, t_us: int, est: VehicleEstimate) -> FlightSetpoint:
        self.now_us = t_us
        self.estimate = est
        self.sim_link_alive = True
        self._check_failsafes(t_us)
        if self._fence_check_us is None or t_us - self._fence_check_us >= geofence.CHECK_INTERVAL_US:
            self._fence_check_us = t_us
            self._check_geofence(est)
        sp = self._mode_setpoint(t_us, est)
        self.setpoint = sp
        if self.armed and self._landing():
            self._land_detector(t_us)
        return sp

    def _landing(self) -> bool:
        return (self.mode == "land" or (self.mode == "rtl" and self.rtl_phase == "land")
                or (self.mode == "mission" and self.mission_phase == "land")
                or (self.mode in STICK_MODES and self.sticks is not None
                    and sticks_mod.wants_descent(self._live_sticks(), self.mode,
                                                 self._param_values)))

    # -- the mission (AUTO.MISSION without a scenario) -------------------------------------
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

    def _enter(self, mode: str) -> None:
        if mode == self.mode and mode != "takeoff":
            return
        self.mode = mode
        self._goal = None
        if mode in ("hold", "position", "takeoff", "land", "rtl") or (
                mode == "mission" and not self.scripted):
            # (land, return and a mission start from where the vehicle is, never from an old
            # hold point)
            self._capture_hold()
        if mode == "land":
            self._start_descent()
        if mode == "offboard" or mode in STICK_MODES:
            self._reset_carrot()
        self.rtl_phase = None
        self.mission_phase = None
        if mode == "rtl":
            self._start_return()
        self.report(SEV_INFO, f"Mode: {mode}")
        if mode == "mission" and not self.scripted and self.armed:
            self._start_mission()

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

    def _mode_setpoint(self, t_us: int, est: VehicleEstimate) -> FlightSetpoint:
        mode = self.mode
        if mode == "mission" and not self.scripted:
            return self._mission_setpoint(t_us, est)
        if mode == "mission":
            sp = self.scenario.setpoint_at(t_us * 1e-6)
            if sp is None:
                return self._hold_setpoint()
            if sp is not self._scenario_sp or self.setpoint is None:
                self._scenario_sp = sp
                return FlightSetpoint(sp.mode, sp.roll_rad, sp.pitch_rad, sp.yaw_rad,
                                      sp.altitude_m, sp.north_m, sp.east_m)
            return self.setpoint
        if mode == "takeoff":
            hold = self._hold_setpoint()
            if est.altitude_m >= self._takeoff_alt_m - TAKEOFF_REACHED_M:
                self._hold = replace(hold, altitude_m=self._takeoff_alt_m)
                self.mode = "hold"
                self.report(SEV_INFO, f"Takeoff complete at {self._takeoff_alt_m:.1f} m: holding")
                return self._hold
            return replace(hold, altitude_m=self._takeoff_alt_m)
        if mode == "land":
            return self._descent_setpoint(t_us, est)
        if mode == "rtl":
            return self._return_setpoint(t_us, est)
        if mode == "offboard":
            return self._offboard_setpoint(est)
        if mode in STICK_MODES and (mode != "position" or self.sticks is not None):
            return self._stick_setpoint(est)
        if self._goal is not None:
            return self._approach_goal(t_us, est)
        return self._hold_setpoint()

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
        north = _leash(north, est_n, NAV_LEASH_M)
        east = _leash(east, est_e, NAV_LEASH_M)
        altitude = _leash(altitude, est.altitude_m, NAV_LEASH_M)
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
            north = _leash(north + vn * dt_s, est_n, OFFBOARD_LEASH_XY_M)
        if target.east_m is not None:
            east = target.east_m
        elif ve is not None:
            east = _leash(east + ve * dt_s, est_e, OFFBOARD_LEASH_XY_M)
        if target.altitude_m is not None:
            altitude = target.altitude_m
        elif vu is not None:
            altitude = _leash(altitude + vu * dt_s, est.altitude_m, OFFBOARD_LEASH_Z_M)
        if target.yaw_rad is not None:
            yaw = target.yaw_rad
        elif vyaw is not None:
            est_yaw = est.euler_rad[2]
            lead = _leash(wrap_pi(yaw + vyaw * dt_s - est_yaw), 0.0, OFFBOARD_LEASH_YAW_RAD)
            yaw = wrap_pi(est_yaw + lead)
        self._carrot = (north, east, altitude, yaw)
        return self._carrot

    # -- stick flight (POSCTL, ALTCTL, STABILIZED) --------------------------------------------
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

    def _land_detector(self, t_us: int) -> None:
        if not self.landed():
            self._landed_since_us = None
            return
        if self._landed_since_us is None:
            self._landed_since_us = t_us
            self.report(SEV_INFO, "Landing detected")
        elif t_us - self._landed_since_us >= self._param("COM_DISARM_LAND") * 1e6:
            self._disarmed("Disarmed after landing")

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
            dll_action = DLL_ACTIONS.get(int(self._param("NAV_DLL_ACT")))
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

    # -- the geofence (PX4's navigator geofence_breach_check and the commander's failsafe) ----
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
