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
from dataclasses import replace

from autopilot.core.control import FlightSetpoint, VehicleEstimate, wrap_pi
from autopilot.vehicle import geofence
from autopilot.vehicle.failsafe import (  # noqa: F401  (re-exported)
    ACTION_BY_GF,
    DLL_ACTIONS,
    OBL_ACTIONS,
    RCL_ACTIONS,
    Failsafes,
)
from autopilot.vehicle.geofence import Fence
from autopilot.vehicle.land_detector import LandDetector
from autopilot.vehicle.manual_control import STICK_MODES, Sticks
from autopilot.vehicle.mission import NavStep
from autopilot.vehicle.navigator import (  # noqa: F401  (re-exported)
    CMD_CHANGE_SPEED,
    CMD_LAND,
    CMD_LOITER_TIME,
    CMD_RTL,
    CMD_TAKEOFF,
    CMD_WAYPOINT,
    MAX_NAV_DISTANCE_M,
    MISSION_STATE_ACTIVE,
    MISSION_STATE_COMPLETE,
    MISSION_STATE_NO_MISSION,
    MISSION_STATE_NOT_STARTED,
    NAV_ACC_M_S2,
    NAV_LEASH_M,
    NAV_REACHED_M,
    ORBIT_ACC_MAX_M_S2,
    ORBIT_RADIUS_MAX_M,
    ORBIT_RADIUS_MIN_M,
    ORBIT_SPEED_DEFAULT_M_S,
    YAW_INITIAL,
    YAW_RC,
    YAW_TANGENT,
    YAW_TO_CENTRE,
    YAW_UNCONTROLLED,
    Navigator,
    Orbit,
)
from autopilot.vehicle.setpoint_sources import (  # noqa: F401  (re-exported)
    OFFBOARD_LEASH_XY_M,
    OFFBOARD_LEASH_YAW_RAD,
    OFFBOARD_LEASH_Z_M,
    OFFBOARD_PROOF_OF_LIFE_S,
    OffboardTarget,
    SetpointSources,
)
from simlink.contract.px4 import (  # noqa: F401  (re-exported for the links)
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
from simlink.contract.scenario import Scenario

TAKEOFF_REACHED_M = 0.15


class Commander(Navigator, SetpointSources, Failsafes, LandDetector):
    """Decides the mode, the set-point and whether the motors may run. The navigator, the
    set-point sources (offboard, sticks), the failsafes and the land detector are its
    mixins, one module each, as PX4 splits navigator/, commander/failsafe and land_detector/."""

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
        self.estimator_faults: frozenset[str] = frozenset()   # the sensor estimator's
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
        self.orbit: Orbit | None = None       # the DO_ORBIT being flown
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
        if self.estimator_faults:
            self.report(SEV_CRITICAL, f"Arming denied: estimator fault ({', '.join(sorted(self.estimator_faults))})")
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
        return self._select("takeoff")

    def land(self) -> int:
        return self.set_mode("land")

    def return_to_launch(self) -> int:
        """MAV_CMD_NAV_RETURN_TO_LAUNCH, or AUTO.RTL selected: PX4's multicopter Return."""
        if not self.armed:
            self.report(SEV_WARNING, "Return rejected: not armed")
            return TEMPORARILY_REJECTED
        if self.landed():
            self.report(SEV_WARNING, "Return rejected: landed")
            return TEMPORARILY_REJECTED
        return self._select("rtl")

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
        if mode == "orbit":
            self.report(SEV_WARNING, "Orbit mode rejected: start it with MAV_CMD_DO_ORBIT")
            return DENIED
        if mode in ("altctl", "stabilized") and self._sticks_lost():
            self.report(SEV_CRITICAL, f"{mode.capitalize()} mode rejected: no manual control")
            return TEMPORARILY_REJECTED
        if mode == "takeoff":
            return self.takeoff(float("nan"), 0.0)
        if mode == "land" and not self.armed:
            self.report(SEV_WARNING, "Land rejected: not armed")
            return TEMPORARILY_REJECTED
        return self._select(mode)

    def _select(self, mode: str) -> int:
        """The user chose ``mode`` and it is accepted: enter it."""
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

    def start_orbit(self, north_m: float | None, east_m: float | None, altitude_m: float | None,
                    radius_m: float | None, speed_m_s: float | None, yaw_mode: int | None,
                    turns: float | None) -> int:
        """MAV_CMD_DO_ORBIT, as PX4's Orbit: around the centre (None: where the vehicle is) at
        ``|radius_m|`` (positive clockwise; None keeps the last orbit's, else
        ORBIT_RADIUS_MIN_M), at ``speed_m_s`` tangentially (None: 1 m/s; at most
        MPC_XY_VEL_MAX and what ORBIT_ACC_MAX_M_S2 allows on the radius), ``turns`` times
        (0 or None: until another mode is chosen). The vehicle flies to the circle first."""
        if not self.armed or self.landed():
            self.report(SEV_WARNING, "Orbit rejected: not flying")
            return TEMPORARILY_REJECTED
        est = self.estimate
        last = self.orbit
        if radius_m is None:
            radius_m = last.radius_m * last.direction if last else ORBIT_RADIUS_MIN_M
        if not ORBIT_RADIUS_MIN_M <= abs(radius_m) <= ORBIT_RADIUS_MAX_M:
            self.report(SEV_WARNING, f"Orbit rejected: radius {abs(radius_m):g} m not in "
                                     f"[{ORBIT_RADIUS_MIN_M:g}, {ORBIT_RADIUS_MAX_M:g}]")
            return DENIED
        if yaw_mode is None:
            yaw_mode = YAW_TO_CENTRE
        if yaw_mode not in (YAW_TO_CENTRE, YAW_INITIAL, YAW_UNCONTROLLED, YAW_TANGENT, YAW_RC):
            self.report(SEV_WARNING, f"Orbit rejected: yaw behaviour {yaw_mode}")
            return DENIED
        if turns is not None and turns < 0:
            return DENIED
        north = est.position_ned_m[0] if north_m is None else north_m
        east = est.position_ned_m[1] if east_m is None else east_m
        altitude = est.altitude_m if altitude_m is None else altitude_m
        if math.hypot(north - est.position_ned_m[0], east - est.position_ned_m[1]) \
                > MAX_NAV_DISTANCE_M or not 0.5 <= altitude - self._home_altitude_m() <= 500.0:
            self.report(SEV_WARNING, "Orbit rejected: centre out of range")
            return DENIED
        radius = abs(radius_m)
        speed = ORBIT_SPEED_DEFAULT_M_S if speed_m_s is None else abs(speed_m_s)
        speed = min(speed, self._param("MPC_XY_VEL_MAX"), math.sqrt(ORBIT_ACC_MAX_M_S2 * radius))
        # the whole circle inside the fence (PX4 checks its centre; a circle that leaves the
        # fence would only be stopped at the breach)
        for k in range(8):
            a = k * math.pi / 4
            if self._fence_violation(north + radius * math.cos(a), east + radius * math.sin(a),
                                     altitude) is not None:
                self.report(SEV_CRITICAL, "Orbit is outside geofence")
                return DENIED
        self._user_choice("orbit")
        if self.mode != "orbit":
            self._enter("orbit")
        d_n, d_e = est.position_ned_m[0] - north, est.position_ned_m[1] - east
        angle = math.atan2(d_e, d_n) if math.hypot(d_n, d_e) > 1e-3 else est.euler_rad[2]
        self.orbit = Orbit(north, east, altitude, radius, 1 if radius_m > 0 else -1, speed,
                           yaw_mode, float(turns or 0.0), est.euler_rad[2], angle, 0.0,
                           self.now_us)
        self._capture_hold()
        self._set_goal((north + radius * math.cos(angle), east + radius * math.sin(angle),
                        altitude))
        turning = "clockwise" if radius_m > 0 else "counter-clockwise"
        self.report(SEV_INFO, f"Orbit: {radius:g} m {turning} at {speed:.1f} m/s around "
                              f"{north:.1f}, {east:.1f} m N/E")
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
        if self.estimator_faults:
            sp = self._degraded_setpoint(sp, est)
        self.setpoint = sp
        if self.armed and self._landing():
            self._land_detector(t_us)
        return sp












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
        if mode == "orbit":
            return self._orbit_setpoint(t_us, est)
        if mode in STICK_MODES and (mode != "position" or self.sticks is not None):
            return self._stick_setpoint(est)
        if self._goal is not None:
            return self._approach_goal(t_us, est)
        return self._hold_setpoint()





















