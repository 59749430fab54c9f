"""Commands (COMMAND_LONG and COMMAND_INT, as PX4's mavlink_receiver and commander answer
them): every command gets one COMMAND_ACK; positions of COMMAND_INT in any global frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink import modes
from params.schema import ParamError
from params.store import load_file, save_atomic
from simlink.contract.geodesy import geodetic_e7_to_ned
from simlink.contract.px4 import (
    ACCEPTED,
    DENIED,
    FAILED,
    SEV_ERROR,
    SEV_NOTICE,
    SEV_WARNING,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    mode_from_px4,
)

INT32_MAX = 2**31 - 1         # COMMAND_INT x, y: not given
# commands whose COMMAND_INT x, y, z are a position (the rest take x, y as plain params)
POSITION_COMMANDS = frozenset((mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LAND,
                               mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_CMD_DO_SET_HOME,
                               mavlink.MAV_CMD_DO_ORBIT))


GLOBAL_FRAMES = frozenset((mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT,
                           mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                           mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT))


RELATIVE_ALT_FRAMES = frozenset((mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                 mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT))


LAND_HERE_M = 1.0            # NAV_LAND at a location this close to the vehicle lands here


CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                # fence (enforced: autopilot/vehicle/geofence.py) and rally lists
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)


# AUTOPILOT_VERSION says which PX4 the vehicle mirrors, as clients (QGroundControl, MAVSDK)
# gate features on it: v1.16.0-dev, the PX4 whose behaviour was captured and matched
# (shared/px4-captures; type byte 0 = FIRMWARE_VERSION_TYPE_DEV, as that PX4 sends). This
# project's own version is the middleware version, its name the custom version bytes.
FLIGHT_SW_VERSION = (1 << 24) | (16 << 16) | (0 << 8) | mavlink.FIRMWARE_VERSION_TYPE_DEV
MIDDLEWARE_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL
FLIGHT_CUSTOM_VERSION = list(b"smesc-ap")


@dataclass(frozen=True)
class CommandLocation:
    """A command's position: degrees, metres AMSL; None where the command gives none."""

    latitude_deg: float | None
    longitude_deg: float | None
    altitude_amsl_m: float | None


class CommandService:
    """Mixed into :class:`autopilot.mavlink.gcs_link.GroundLinks`, whose state it uses."""

    def _ack(self, endpoint, msg, addr, command: int, result: int, progress: int = 0) -> None:
        endpoint.send(self.mav.command_ack_encode(command, result, progress, 0,
                                                  msg.get_srcSystem(), msg.get_srcComponent()), addr)

    def _set_mode(self, base_mode: float, custom_mode: int) -> int:
        if not int(base_mode) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return UNSUPPORTED
        mode = mode_from_px4(int(custom_mode))
        if mode is None:
            self.stack.report(SEV_WARNING, f"Mode {custom_mode:#x} not supported")
            return UNSUPPORTED
        return self.stack.commander.set_mode(mode)

    def _command(self, endpoint, msg, addr) -> None:
        """COMMAND_LONG: a position is param5/6 in degrees and param7 in metres AMSL."""
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        location = CommandLocation(None if math.isnan(p[4]) else p[4],
                                   None if math.isnan(p[5]) else p[5],
                                   None if math.isnan(p[6]) else p[6])
        self._run_command(endpoint, msg, addr, msg.command, p, location)

    def _command_int(self, endpoint, msg, addr) -> None:
        """COMMAND_INT: the same commands and answers as COMMAND_LONG (as PX4); a position is
        x, y in degE7 (INT32_MAX: not given) and z in the frame's altitude (AMSL for the
        global frames, above home for the relative ones). Other frames are refused for the
        commands that take a position, and ignored by the others."""
        cmd = msg.command
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        location = None
        if cmd in POSITION_COMMANDS:
            frame = msg.frame
            if frame not in GLOBAL_FRAMES:
                self.stack.report(SEV_WARNING, f"COMMAND_INT {cmd}: frame {frame} not supported")
                self._ack(endpoint, msg, addr, cmd, DENIED)
                return
            lat = None if msg.x == INT32_MAX else msg.x * 1e-7
            lon = None if msg.y == INT32_MAX else msg.y * 1e-7
            alt = None if math.isnan(msg.z) else msg.z
            if alt is not None and frame in RELATIVE_ALT_FRAMES:
                alt += self._home_amsl_m()
            location = CommandLocation(lat, lon, alt)
        self._run_command(endpoint, msg, addr, cmd, p, location)

    def _home_amsl_m(self) -> float:
        return self.stack.home.altitude_amsl_m - self.stack.commander.home_ned_m[2]

    def _to_local(self, location: CommandLocation) -> tuple[float | None, float | None,
                                                                float | None]:
        """(north, east, altitude up) in the local frame; None where not given. Raises
        ValueError for a non-finite or impossible coordinate."""
        origin = self.stack.home
        north = east = altitude = None
        if (location.latitude_deg is None) != (location.longitude_deg is None):
            raise ValueError("latitude without longitude")
        if location.latitude_deg is not None:
            lat, lon = location.latitude_deg, location.longitude_deg
            if not (math.isfinite(lat) and math.isfinite(lon)
                    and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                raise ValueError("latitude/longitude out of range")
            north, east, _ = geodetic_e7_to_ned(round(lat * 1e7), round(lon * 1e7), 0, origin)
        if location.altitude_amsl_m is not None:
            if not math.isfinite(location.altitude_amsl_m):
                raise ValueError("altitude not finite")
            altitude = location.altitude_amsl_m - origin.altitude_amsl_m
        return north, east, altitude

    def _run_command(self, endpoint, msg, addr, cmd: int, p: tuple, location) -> None:
        commander = self.stack.commander
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            force = abs(p[1] - 21196.0) < 0.5
            if not (math.isfinite(p[0]) and round(p[0]) in (0, 1)):
                result = DENIED        # as PX4: param1 must be 0 (disarm) or 1 (arm)
            else:
                result = commander.arm() if round(p[0]) == 1 else commander.disarm(force)
        elif cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            # climbs where it is (as PX4 for a multicopter): param7 / z is the altitude
            altitude = location.altitude_amsl_m if location is not None else None
            result = commander.takeoff(math.nan if altitude is None else altitude,
                                       self._home_amsl_m())
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            result = self._land(location)
        elif cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result = commander.return_to_launch()
        elif cmd == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = p[0]
            result = DENIED
            if math.isfinite(seq) and seq == int(seq) and commander.set_mission_current(int(seq)):
                self.missions.set_current_seq(int(seq))
                result = ACCEPTED
        elif cmd == mavlink.MAV_CMD_DO_REPOSITION:
            result = self._reposition(p, location)
        elif cmd == mavlink.MAV_CMD_DO_ORBIT:
            result = self._orbit(p, location)
        elif cmd == mavlink.MAV_CMD_DO_SET_HOME:
            result = self._set_home(p, location)
        elif cmd == mavlink.MAV_CMD_GET_HOME_POSITION:
            endpoint.send(self._stream_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION), addr)
            result = ACCEPTED
        elif cmd == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if not (math.isfinite(p[0]) and math.isfinite(p[1]) and p[0] == int(p[0])):
                result = DENIED
            else:
                result = commander.change_speed(int(p[0]), p[1])
        elif cmd == mavlink.MAV_CMD_PREFLIGHT_STORAGE:
            result = self._preflight_storage(p[0], p[1])
        elif cmd == mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            result = self._reboot(p[0])
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if not math.isfinite(p[0]) or not all(math.isnan(v) or 0 <= v < 256 for v in p[1:3]):
                result = DENIED
            else:
                main = 0 if math.isnan(p[1]) else int(p[1])
                sub = 0 if math.isnan(p[2]) else int(p[2])
                result = self._set_mode(p[0], (main << 16) | (sub << 24))
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(p[0], p[1])
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            result = self._request_message(endpoint, addr, p[0], p[1])
        elif cmd == mavlink.MAV_CMD_DO_SET_STANDARD_MODE:
            mode = modes.MODE_BY_STANDARD.get(int(p[0])) if math.isfinite(p[0]) else None
            result = UNSUPPORTED if mode is None else self.stack.commander.set_mode(mode)
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            endpoint.send(self._autopilot_version(), addr)
            result = ACCEPTED
        elif cmd == mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE:
            result, progress = self._autotune(p[0], p[1])
            self._ack(endpoint, msg, addr, cmd, result, progress)
            return
        else:
            result = UNSUPPORTED
        self._ack(endpoint, msg, addr, cmd, result)

    def _land(self, location) -> int:
        """NAV_LAND lands where the vehicle is; a location (other than none, or 0/0 as MAVProxy
        and QGC send it) elsewhere is refused, not flown as "land here"."""
        commander = self.stack.commander
        if location is not None and location.latitude_deg is not None \
                and (location.latitude_deg, location.longitude_deg) != (0.0, 0.0):
            try:
                north, east, _ = self._to_local(location)
            except ValueError:
                return DENIED
            est = commander.estimate
            if est is None or math.hypot(north - est.position_ned_m[0],
                                         east - est.position_ned_m[1]) > LAND_HERE_M:
                self.stack.report(SEV_WARNING, "Land rejected: landing elsewhere not supported")
                return DENIED
        return commander.land()

    def _reposition(self, p: tuple, location) -> int:
        """MAV_CMD_DO_REPOSITION (MAVSDK's goto_location, QGC's "go to location"): param1 ground
        speed (−1: default), param2 flags (1: change mode to hold), param4 yaw in radians (as
        PX4 reads it; NaN keeps the heading), the position."""
        try:
            north, east, altitude = self._to_local(location)
        except ValueError as exc:
            self.stack.report(SEV_WARNING, f"Reposition rejected: {exc}")
            return DENIED
        flags = p[1]
        if not math.isfinite(flags) or flags < 0:
            return DENIED
        speed = p[0] if math.isfinite(p[0]) and p[0] > 0 else None
        yaw = p[3] if math.isfinite(p[3]) else None
        change_mode = bool(int(flags) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)
        return self.stack.commander.reposition(north, east, altitude, yaw, change_mode, speed)

    def _orbit(self, p: tuple, location) -> int:
        """MAV_CMD_DO_ORBIT: param1 radius (m, positive clockwise), param2 tangential speed,
        param3 ORBIT_YAW_BEHAVIOUR, param4 turns (0: forever), the centre (NaN / INT32_MAX:
        defaults, as the command defines)."""
        try:
            north, east, altitude = self._to_local(location)
        except ValueError as exc:
            self.stack.report(SEV_WARNING, f"Orbit rejected: {exc}")
            return DENIED
        def given(value):
            return value if math.isfinite(value) else None
        radius, speed, yaw, turns = (given(v) for v in p[:4])
        if any(math.isinf(v) for v in p[:4]):
            return DENIED
        return self.stack.commander.start_orbit(north, east, altitude, radius, speed,
                                                None if yaw is None else int(yaw), turns)

    def _set_home(self, p: tuple, location) -> int:
        """MAV_CMD_DO_SET_HOME: param1 = 1 the current position, else the given one."""
        commander = self.stack.commander
        if p[0] == 1.0:
            est = commander.estimate
            if est is None:
                return TEMPORARILY_REJECTED
            return commander.set_home(*est.position_ned_m)
        try:
            north, east, altitude = self._to_local(location)
        except ValueError as exc:
            self.stack.report(SEV_WARNING, f"Set home rejected: {exc}")
            return DENIED
        if north is None or altitude is None:
            self.stack.report(SEV_WARNING, "Set home rejected: no position given")
            return DENIED
        return commander.set_home(north, east, -altitude)

    def _preflight_storage(self, param_action: float, mission_action: float) -> int:
        """MAV_CMD_PREFLIGHT_STORAGE, param storage: 0 read the param file, 1 write it, 2 reset
        every param to its default (disarmed only, as PX4). Every accepted PARAM_SET is already
        saved, so 1 only confirms. Mission storage (param2): every accepted upload or clear is
        already saved and what is in effect is what the file holds, so 0 (read) and 1 (write)
        are answered as done; 2 (reset) and anything else is refused."""
        if not (math.isfinite(param_action) and param_action in (0.0, 1.0, 2.0)):
            return DENIED
        if math.isfinite(mission_action) and mission_action not in (-1.0, 0.0, 1.0):
            return DENIED
        if param_action == 0.0:
            if self.param_file is None or not Path(self.param_file).is_file():
                return FAILED
            if self.stack.commander.armed:
                return TEMPORARILY_REJECTED
            load_file(self.store, self.param_file)
        elif param_action == 2.0:
            if self.stack.commander.armed:
                self.stack.report(SEV_WARNING, "Param reset rejected: armed")
                return TEMPORARILY_REJECTED
            self.store.reset_all()
            self.stack.report(SEV_NOTICE, "Params reset to defaults")
        if self.param_file is not None:
            try:
                save_atomic(self.store, self.param_file, self.system_id, self.component_id)
            except OSError as exc:
                self.stack.report(SEV_ERROR, f"Param save failed: {exc}"[:50])
                return FAILED
        self._announce_param_changes()
        return ACCEPTED

    def _reboot(self, action: float) -> int:
        """MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN for the autopilot (param1): 0 nothing; 1 reboot,
        which in this SITL restarts the flight stack's state (commander, controllers, SMESC)
        in place with the params as saved, the links staying up; shutdown and bootloader are
        refused (stop the process instead). Refused while armed, as PX4."""
        if not math.isfinite(action) or action not in (0.0, 1.0, 2.0, 3.0):
            return DENIED
        if action == 0.0:
            return ACCEPTED
        if self.stack.commander.armed:
            self.stack.report(SEV_WARNING, "Reboot rejected: armed")
            return DENIED
        if action != 1.0:
            self.stack.report(SEV_WARNING, "Shutdown not supported in SITL: stop the process")
            return UNSUPPORTED
        self.stack.reboot()
        return ACCEPTED

    def _autotune(self, enable: float, axes: float) -> tuple[int, int]:
        """MAV_CMD_DO_AUTOTUNE_ENABLE: param1 1/0 starts/stops SMESC; param2 an axis bitmask
        (roll 1, pitch 2, yaw 4, altitude 8; 0 or NaN keeps SMESC_AXES). Goes through the
        params (SMESC_EN, SMESC_AXES), the one source of truth. While a session runs, a repeated
        enable answers IN_PROGRESS with the session's progress in percent."""
        if not (math.isfinite(enable) and round(enable) in (0, 1)):
            return DENIED, 0
        session = self.stack.autotune
        if enable < 0.5:
            if self.store.get("SMESC_EN"):
                self.store.set("SMESC_EN", 0)
            return ACCEPTED, 100 if session is not None else 0
        if session is not None:
            return mavlink.MAV_RESULT_IN_PROGRESS, session.progress_pct
        commander = self.stack.commander
        if not commander.armed or commander.landed():
            self.stack.report(SEV_WARNING, "Autotune rejected: not flying")
            return TEMPORARILY_REJECTED, 0
        if math.isinf(axes):
            return DENIED, 0
        try:
            if not math.isnan(axes) and int(axes) != 0:
                self.store.set("SMESC_AXES", int(axes))
            self.store.set("SMESC_EN", 1)
        except (ParamError, ValueError, OverflowError) as exc:
            self.stack.report(SEV_WARNING, f"Autotune rejected: {exc}"[:50])
            return DENIED, 0
        return ACCEPTED, 0

    def _autopilot_version(self):
        return self.mav.autopilot_version_encode(CAPABILITIES, FLIGHT_SW_VERSION,
                                                 MIDDLEWARE_SW_VERSION, 0, 0,
                                                 FLIGHT_CUSTOM_VERSION, [0] * 8, [0] * 8, 0, 0,
                                                 self.system_id)
