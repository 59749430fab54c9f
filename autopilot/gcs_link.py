"""GCS and API links (SPEC §2, §10): MAVLink 2 over UDP to ground stations and APIs.

Each :class:`MavlinkEndpoint` is one UDP socket, as PX4's mavlink instances: it binds a local
port (18570 GCS / 14580 API, + instance), streams to a default remote port (14550 / 14540)
and answers every peer that sends to it. pymavlink's generated codec encodes and decodes
every byte. :class:`GroundLinks` holds the endpoints and implements the microservices:
heartbeat, telemetry streams (rates settable with MAV_CMD_SET_MESSAGE_INTERVAL, on simulated
time), the parameter protocol, commands, offboard set-points and an FTP NAK.
"""

from __future__ import annotations

import math
import os
import socket
import struct
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from autopilot.commander import (ACCEPTED, DENIED, FAILED, TEMPORARILY_REJECTED,
                                 UNSUPPORTED, OffboardTarget, mode_from_px4)
from autopilot import signing
from autopilot.mission_link import MissionService
from autopilot.control import wrap_pi
from autopilot.param_store import (ParamError, ParamStore, UnknownParamError,
                                   decode_mavlink_value, encode_mavlink_value, load_file,
                                   save_atomic)
from simlink.dynamics import euler_to_quaternion, quaternion_to_euler
from simlink.geodesy import geodetic_e7_to_ned, ned_to_geodetic_e7

GCS_BIND_PORT, GCS_REMOTE_PORT = 18570, 14550
API_BIND_PORT, API_REMOTE_PORT = 14580, 14540
PEER_TIMEOUT_S = 5.0        # a peer silent this long (5 missed 1 Hz heartbeats) is dropped
SIGNING_REPORT_PERIOD_S = 5.0
PARAM_BURST = 25           # PARAM_VALUEs per loop pass while a list download runs
MAX_DATAGRAMS_PER_POLL = 64   # a flood on one link cannot starve the sim link (lockstep)
DROP_REPORT_PERIOD_S = 5.0    # at most one "dropped datagrams" STATUSTEXT per this period
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 255   # 0.1.0, FIRMWARE_VERSION_TYPE_OFFICIAL

# commands whose COMMAND_INT x, y, z are a position (the rest take x, y as plain params)
POSITION_COMMANDS = frozenset((mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LAND,
                               mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_CMD_DO_SET_HOME))
GLOBAL_FRAMES = frozenset((mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT,
                           mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                           mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT))
RELATIVE_ALT_FRAMES = frozenset((mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                 mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT))
INT32_MAX = 2**31 - 1
LAND_HERE_M = 1.0            # NAV_LAND at a location this close to the vehicle lands here

CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                # fence and rally lists are stored and served (not enforced: see mission.py)
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)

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
}

# SET_POSITION_TARGET_* type_mask: ax, ay, az ignored (PX4 refuses force whenever an
# acceleration is used; we fly no acceleration at all)
TYPEMASK_ACCELERATION = 64 | 128 | 256
REFUSAL_REPEAT_S = 2.0        # a refused set-point stream is reported once, again after this gap

STREAM_SLOT_US = 1000
STREAM_SLOTS = {msg_id: i for i, msg_id in enumerate(DEFAULT_RATES_HZ)}


@dataclass(frozen=True)
class CommandLocation:
    """A command's position: degrees, metres AMSL; None where the command gives none."""

    latitude_deg: float | None
    longitude_deg: float | None
    altitude_amsl_m: float | None


@dataclass
class Peer:
    address: tuple[str, int]
    last_seen_wall: float


@dataclass
class LinkCounters:
    received: int = 0
    sent: int = 0
    bad_datagrams: int = 0       # datagrams holding no valid MAVLink message: dropped
    rejected_signature: int = 0
    failed_messages: int = 0     # valid messages whose handler raised (dropped, reported)


class MavlinkEndpoint:
    """One UDP MAVLink socket with its peers (every address that sent to us)."""

    def __init__(self, name: str, bind: tuple[str, int], remote: tuple[str, int] | None,
                 system_id: int, component_id: int = 1, tlog=None,
                 signing_key: bytes | None = None, link_id: int = 0):
        self.name = name
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self.remote = remote
        self.peers: dict[tuple[str, int], Peer] = {}
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.link_id = link_id
        signing.configure(self.mav, signing_key, link_id)
        self.counters = LinkCounters()
        self.tlog = tlog

    @property
    def signing_counters(self) -> signing.SigningCounters:
        return self.mav.signing_counters

    @property
    def signed(self) -> bool:
        return self.mav.signing.secret_key is not None

    def close(self) -> None:
        self.sock.close()

    def destinations(self) -> list[tuple[str, int]]:
        dests = list(self.peers)
        if self.remote is not None and self.remote not in self.peers:
            dests.append(self.remote)
        return dests

    def send(self, msg, address: tuple[str, int] | None = None) -> None:
        data = msg.pack(self.mav)
        for dest in ([address] if address is not None else self.destinations()):
            try:
                self.sock.sendto(data, dest)
                self.counters.sent += 1
            except OSError:
                pass    # nobody listening on the default port: UDP, that is fine
        if self.tlog is not None:
            self.tlog.write(data)

    def receive(self, now_wall: float) -> list[tuple[object, tuple[str, int]]]:
        """Messages of up to MAX_DATAGRAMS_PER_POLL queued datagrams, with their sources."""
        out = []
        mav = self.mav
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            # every datagram is parsed on its own: a partial frame left by one peer's datagram
            # must not swallow the start of the next datagram (maybe another peer's)
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = mavlink.HEADER_LEN_V1 + 2
            try:
                msgs = mav.parse_buffer(data) or []
            except Exception:    # a malformed datagram never reaches the vehicle logic
                msgs = []
            good = [m for m in msgs if m.get_type() != "BAD_DATA"]
            if not good:
                self.counters.bad_datagrams += 1
                continue
            peer = self.peers.get(addr)
            if peer is None:
                self.peers[addr] = Peer(addr, now_wall)
            else:
                peer.last_seen_wall = now_wall
            if self.tlog is not None:
                for m in good:
                    self.tlog.write(m.get_msgbuf())
            self.counters.received += len(good)
            out.extend((m, addr) for m in good)
        for addr in [a for a, p in self.peers.items() if now_wall - p.last_seen_wall > PEER_TIMEOUT_S]:
            del self.peers[addr]
        return out


@dataclass
class ParamDownload:
    endpoint: MavlinkEndpoint
    address: tuple[str, int]
    next_index: int = 0


@dataclass
class Streams:
    intervals_us: dict[int, int] = field(default_factory=dict)
    next_due_us: dict[int, int] = field(default_factory=dict)


class GroundLinks:
    """The vehicle's MAVLink microservices on the GCS and API endpoints."""

    def __init__(self, stack, store: ParamStore, endpoints: list[MavlinkEndpoint],
                 system_id: int, param_file=None, component_id: int = 1, mission_file=None):
        self.stack = stack
        self.store = store
        self.endpoints = endpoints
        self.system_id = system_id
        self.component_id = component_id
        self.param_file = param_file
        self.streams = Streams({mid: int(1e6 / hz) for mid, hz in DEFAULT_RATES_HZ.items()})
        self._downloads: list[ParamDownload] = []
        self._boot_wall: float | None = None
        self._announced_version = store.version
        self._last_wall_heartbeat = -1e9
        self._reported_rejections = 0
        self._statustext_id = 0
        self._last_rejection_report = -1e9
        self._reported_drops = 0
        self._last_drop_report = -1e9
        self.signing_key_file = None      # where SETUP_SIGNING persists a rotated key
        self.sim_link = None              # the SimLinkClient, whose dropped datagrams count too
        self._now_wall = 0.0              # wall time of the poll being handled (link timeouts)
        self._setpoint_refusals: dict[str, float] = {}
        self.missions = MissionService(self, mission_file)
        self._mission_current_sent = None
        self.unix_time_at_boot_us = 0     # SYSTEM_TIME: set by the process (wall clock once)
        # simulated time [since, until) in which no stream is due (see _send_due_streams);
        # None: not known, every stream is looked at on the next step
        self._streams_quiet: tuple[float, float] | None = None

    # -- helpers ------------------------------------------------------------------------
    @property
    def mav(self):
        return self.endpoints[0].mav

    def _broadcast(self, msg) -> None:
        for endpoint in self.endpoints:
            endpoint.send(msg)

    def _time_boot_ms(self) -> int:
        return int(self.stack.last_time_us or 0) // 1000 & 0xFFFFFFFF

    def _param_value_msg(self, name: str):
        defn = self.store.schema[name]
        value = encode_mavlink_value(defn, self.store.get(name))
        return self.mav.param_value_encode(name.encode(), value, int(defn.type),
                                           len(self.store.schema), defn.index)

    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT; a text over 50 bytes goes out in chunks (MAVLink 2 ``id``/``chunk_seq``)."""
        data = text.encode("utf-8", "replace")
        if len(data) <= 50:
            self._broadcast(self.mav.statustext_encode(severity, data))
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [data[i:i + 50] for i in range(0, len(data), 50)]
        if len(data) % 50 == 0:
            chunks.append(b"")        # an exact multiple of 50 ends with an empty chunk
        for seq, chunk in enumerate(chunks):
            self._broadcast(self.mav.statustext_encode(severity, chunk, self._statustext_id, seq))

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

    def on_sim_step(self, t_us: int) -> None:
        """Streams due at this simulated time (called after every sim frame)."""
        session = self.stack.autotune_session()
        if session is not None and session.telemetry:
            # SMESC's per-axis J, g, S after each update, for live convergence plots
            for value in session.telemetry:
                self._broadcast(self.mav.named_value_float_encode(
                    value.t_us // 1000 & 0xFFFFFFFF, value.name.encode(), value.value))
            session.telemetry.clear()
        commander = self.stack.commander
        if commander.mission_reached:
            for seq in commander.mission_reached:
                self._broadcast(self.mav.mission_item_reached_encode(seq))
            commander.mission_reached.clear()
        current = (commander.mission_seq, len(commander.mission_plan), commander.mission_state)
        if current != self._mission_current_sent:
            # as PX4: MISSION_CURRENT at once when the item or the mission's state changes
            # (the first one goes out in its stream slot)
            if self._mission_current_sent is not None:
                self._broadcast(self.missions.mission_current())
            self._mission_current_sent = current
        quiet = self._streams_quiet
        if quiet is None or not quiet[0] <= t_us < quiet[1]:
            self._streams_quiet = self._send_due_streams(t_us)
        if self.store.version != self._announced_version:
            self._announce_param_changes()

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

    def _announce_param_changes(self) -> None:
        version = self.store.version
        if version != self._announced_version:
            for name in self.store.changed_since(self._announced_version):
                self._broadcast(self._param_value_msg(name))
            self._announced_version = version

    def on_idle(self, now_wall: float) -> None:
        """Wall-clock duties: a heartbeat while the sim is not stepping; param downloads."""
        sim_link = getattr(self.stack, "sim_link_active", None)
        if (sim_link is None or not sim_link()) and now_wall - self._last_wall_heartbeat >= 1.0:
            self._last_wall_heartbeat = now_wall
            self._broadcast(self.heartbeat())
        self._serve_param_downloads()
        self.missions.on_idle(now_wall)
        self._report_signing(now_wall)
        self._report_drops(now_wall)
        while self.stack.events:
            event = self.stack.events.pop(0)
            self.statustext(event.severity, event.text)

    def signing_rejections(self) -> dict[str, int]:
        totals = {"unsigned_rejected": 0, "bad_signature": 0, "replayed": 0, "accepted": 0}
        for endpoint in self.endpoints:
            for key in totals:
                totals[key] += getattr(endpoint.signing_counters, key)
        return totals

    def _report_signing(self, now_wall: float) -> None:
        """Rate-limited STATUSTEXT (every 5 s at most) when messages were dropped."""
        if now_wall - self._last_rejection_report < SIGNING_REPORT_PERIOD_S:
            return
        totals = self.signing_rejections()
        rejected = totals["unsigned_rejected"] + totals["bad_signature"] + totals["replayed"]
        if rejected > self._reported_rejections:
            self._last_rejection_report = now_wall
            self._reported_rejections = rejected
            self.statustext(4, f"Signing: dropped {totals['unsigned_rejected']} unsigned, "
                               f"{totals['bad_signature']} bad, {totals['replayed']} replayed")

    def dropped_datagrams(self) -> tuple[int, int]:
        """(datagrams dropped, datagrams used) over the GCS/API links and the sim link."""
        drops = sum(e.counters.bad_datagrams for e in self.endpoints)
        used = sum(e.counters.received for e in self.endpoints)
        if self.sim_link is not None:
            drops += self.sim_link.counters.dropped_datagrams
            used += self.sim_link.counters.frames
        return drops, used

    def drop_summary(self) -> str:
        """``Drops: gcs N api N sim N fail N`` (one STATUSTEXT, up to 6-digit counts)."""
        parts = [f"{e.name} {e.counters.bad_datagrams}" for e in self.endpoints]
        if self.sim_link is not None:
            parts.append(f"sim {self.sim_link.counters.dropped_datagrams}")
        failed = sum(e.counters.failed_messages for e in self.endpoints)
        return f"Drops: {' '.join(parts)} fail {failed}"

    def _report_drops(self, now_wall: float) -> None:
        """Rate-limited STATUSTEXT (every 5 s at most) when datagrams were dropped."""
        if now_wall - self._last_drop_report < DROP_REPORT_PERIOD_S:
            return
        drops = self.dropped_datagrams()[0] + sum(e.counters.failed_messages
                                                  for e in self.endpoints)
        if drops > self._reported_drops:
            self._last_drop_report = now_wall
            self._reported_drops = drops
            self.statustext(4, self.drop_summary())

    def _serve_param_downloads(self) -> None:
        if not self._downloads:
            return
        schema = self.store.schema
        for download in list(self._downloads):
            end = min(download.next_index + PARAM_BURST, len(schema))
            for index in range(download.next_index, end):
                download.endpoint.send(self._param_value_msg(schema.by_index(index).name),
                                       download.address)
            download.next_index = end
            if end >= len(schema):
                self._downloads.remove(download)

    # -- incoming ---------------------------------------------------------------------
    def poll(self, endpoint: MavlinkEndpoint, now_wall: float) -> None:
        self._now_wall = now_wall
        for msg, addr in endpoint.receive(now_wall):
            try:
                self._handle(endpoint, msg, addr)
            except Exception as exc:     # one bad message must not take the vehicle down
                endpoint.counters.failed_messages += 1
                self.stack.report(3, f"Dropped {msg.get_type()}: {type(exc).__name__}")

    def _for_us(self, msg) -> bool:
        target_system = getattr(msg, "target_system", 0)
        target_component = getattr(msg, "target_component", 0)
        return (target_system in (0, self.system_id)
                and target_component in (0, self.component_id, mavlink.MAV_COMP_ID_ALL))

    def _handle(self, endpoint: MavlinkEndpoint, msg, addr) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS or msg.get_srcComponent() != self.component_id:
                self.stack.commander.on_gcs_heartbeat()
            return
        if not self._for_us(msg):
            return
        if kind == "PARAM_REQUEST_LIST":
            self._downloads = [d for d in self._downloads if d.address != addr]
            self._downloads.append(ParamDownload(endpoint, addr))
            self._serve_param_downloads()
        elif kind == "PARAM_REQUEST_READ":
            self._param_read(endpoint, msg, addr)
        elif kind == "PARAM_SET":
            self._param_set(endpoint, msg, addr)
        elif kind == "COMMAND_LONG":
            self._command(endpoint, msg, addr)
        elif kind == "COMMAND_INT":
            self._command_int(endpoint, msg, addr)
        elif kind == "SET_MODE":
            result = self._set_mode(msg.base_mode, msg.custom_mode)
            if result != ACCEPTED:
                self.stack.report(4, "SET_MODE rejected")
        elif kind == "SET_ATTITUDE_TARGET":
            self._attitude_target(msg)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._position_target(msg)
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            self._position_target_global(msg)
        elif kind == "MISSION_REQUEST_LIST":
            self.missions.request_list(endpoint, msg, addr)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self.missions.request_item(endpoint, msg, addr)
        elif kind == "MISSION_COUNT":
            self.missions.count(endpoint, msg, addr, self._now_wall)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self.missions.item(endpoint, msg, addr, self._now_wall)
        elif kind == "MISSION_CLEAR_ALL":
            self.missions.clear_all(endpoint, msg, addr)
        elif kind == "MISSION_SET_CURRENT":
            self.missions.set_current(endpoint, msg, addr)
        elif kind == "TIMESYNC":
            self._timesync(endpoint, msg, addr)
        elif kind == "PING":
            self._ping(endpoint, msg, addr)
        elif kind == "FILE_TRANSFER_PROTOCOL":
            self._ftp_nak(endpoint, msg, addr)
        elif kind == "SETUP_SIGNING":
            self._setup_signing(endpoint, msg)

    def _param_read(self, endpoint, msg, addr) -> None:
        schema = self.store.schema
        try:
            if msg.param_index >= 0:
                name = schema.by_index(msg.param_index).name
            else:
                name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
                schema[name.rstrip("\x00")]
                name = name.rstrip("\x00")
        except (UnknownParamError, KeyError, UnicodeDecodeError):
            pid = msg.param_id.encode() if isinstance(msg.param_id, str) else msg.param_id
            endpoint.send(self.mav.param_error_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                                      pid[:16], msg.param_index,
                                                      mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST), addr)
            return
        endpoint.send(self._param_value_msg(name), addr)

    def _param_set(self, endpoint, msg, addr) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")
        name = name.rstrip("\x00")
        try:
            defn = self.store.schema[name]
            value = decode_mavlink_value(defn, msg.param_value, msg.param_type)
            self.store.set(name, value, msg.param_type)
        except ParamError as exc:
            endpoint.send(self.mav.param_error_encode(
                msg.get_srcSystem(), msg.get_srcComponent(), name.encode()[:16], -1,
                exc.mav_error), addr)
            self.stack.report(4, f"PARAM_SET {name} rejected: {exc}"[:50])
            if name in self.store.schema:
                endpoint.send(self._param_value_msg(name), addr)
            return
        if self.param_file is not None:
            try:
                save_atomic(self.store, self.param_file, self.system_id, self.component_id)
            except OSError as exc:
                self.stack.report(3, f"Param save failed: {exc}"[:50])
        # the echo of the value in effect, to every GCS (as PX4 does)
        self._announce_param_changes()
        endpoint.send(self._param_value_msg(name), addr)

    def _ack(self, endpoint, msg, addr, command: int, result: int, progress: int = 0) -> None:
        endpoint.send(self.mav.command_ack_encode(command, result, progress, 0,
                                                  msg.get_srcSystem(), msg.get_srcComponent()), addr)

    def _set_mode(self, base_mode: float, custom_mode: int) -> int:
        if not int(base_mode) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return UNSUPPORTED
        mode = mode_from_px4(int(custom_mode))
        if mode is None:
            self.stack.report(4, f"Mode {custom_mode:#x} not supported")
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
                self.stack.report(4, f"COMMAND_INT {cmd}: frame {frame} not supported")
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

    def _to_local(self, location: "CommandLocation") -> tuple[float | None, float | None,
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
            result = self._request_message(endpoint, addr, p[0])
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
                self.stack.report(4, "Land rejected: landing elsewhere not supported")
                return DENIED
        return commander.land()

    def _reposition(self, p: tuple, location) -> int:
        """MAV_CMD_DO_REPOSITION (MAVSDK's goto_location, QGC's "go to location"): param1 ground
        speed (−1: default), param2 flags (1: change mode to hold), param4 yaw in radians (as
        PX4 reads it; NaN keeps the heading), the position."""
        try:
            north, east, altitude = self._to_local(location)
        except ValueError as exc:
            self.stack.report(4, f"Reposition rejected: {exc}")
            return DENIED
        flags = p[1]
        if not math.isfinite(flags) or flags < 0:
            return DENIED
        speed = p[0] if math.isfinite(p[0]) and p[0] > 0 else None
        yaw = p[3] if math.isfinite(p[3]) else None
        change_mode = bool(int(flags) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)
        return self.stack.commander.reposition(north, east, altitude, yaw, change_mode, speed)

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
            self.stack.report(4, f"Set home rejected: {exc}")
            return DENIED
        if north is None or altitude is None:
            self.stack.report(4, "Set home rejected: no position given")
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
                self.stack.report(4, "Param reset rejected: armed")
                return TEMPORARILY_REJECTED
            self.store.reset_all()
            self.stack.report(5, "Params reset to defaults")
        if self.param_file is not None:
            try:
                save_atomic(self.store, self.param_file, self.system_id, self.component_id)
            except OSError as exc:
                self.stack.report(3, f"Param save failed: {exc}"[:50])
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
            self.stack.report(4, "Reboot rejected: armed")
            return DENIED
        if action != 1.0:
            self.stack.report(4, "Shutdown not supported in SITL: stop the process")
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
            self.stack.report(4, "Autotune rejected: not flying")
            return TEMPORARILY_REJECTED, 0
        if math.isinf(axes):
            return DENIED, 0
        try:
            if not math.isnan(axes) and int(axes) != 0:
                self.store.set("SMESC_AXES", int(axes))
            self.store.set("SMESC_EN", 1)
        except (ParamError, ValueError, OverflowError) as exc:
            self.stack.report(4, f"Autotune rejected: {exc}"[:50])
            return DENIED, 0
        return ACCEPTED, 0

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

    def _autopilot_version(self):
        return self.mav.autopilot_version_encode(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0,
                                                 [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                                 self.system_id)

    def _request_message(self, endpoint, addr, msg_id: float) -> int:
        if not math.isfinite(msg_id):
            return DENIED
        msg_id = int(msg_id)
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            msg = self._autopilot_version()
        elif msg_id in DEFAULT_RATES_HZ:
            msg = self._stream_message(msg_id)
        else:
            return UNSUPPORTED
        if msg is None:
            return TEMPORARILY_REJECTED
        endpoint.send(msg, addr)
        return ACCEPTED

    def _refuse_setpoint(self, text: str) -> None:
        """Report a refused offboard set-point once per stream, not at the stream's rate: the
        same refusal is said again only after REFUSAL_REPEAT_S without it."""
        now = self._now_wall
        last = self._setpoint_refusals.get(text)
        self._setpoint_refusals[text] = now
        if last is None or now - last > REFUSAL_REPEAT_S:
            self.stack.report(4, text)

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

    def _setup_signing(self, endpoint, msg) -> None:
        """Key rotation: accepted only over a link already authenticated by the current key.

        Without a configured key anybody on the network could install one, so the message
        is refused then (ArduPilot accepts it only over USB, for the same reason). An all-zero
        key with a zero timestamp disables signing, as the message definition says.
        """
        if not endpoint.signed or not msg.get_signed():
            self.stack.report(4, "SETUP_SIGNING refused: link not authenticated")
            return
        key = bytes(msg.secret_key)
        new_key = None if not any(key) and msg.initial_timestamp == 0 else key
        for each in self.endpoints:
            signing.configure(each.mav, new_key, each.link_id)
            if new_key is not None:
                each.mav.signing.timestamp = max(each.mav.signing.timestamp, msg.initial_timestamp)
        if self.signing_key_file is not None and new_key is not None:
            write_key_atomic(self.signing_key_file, new_key)
        self.stack.report(5, "Signing key updated" if new_key else "Signing disabled")

    def _timesync(self, endpoint, msg, addr) -> None:
        """TIMESYNC as PX4 answers it: a request (tc1 = 0) gets tc1 = our time in ns and its
        own ts1 back, so the peer can estimate the offset and round trip. Our time is the
        simulated time since boot, the clock of every time_boot_ms we send. (A reply with
        tc1 ≠ 0 would be the answer to a request of ours: we make none.)"""
        if msg.tc1 != 0:
            return
        now_ns = int(self.stack.last_time_us or 0) * 1000
        # tc1 = 0 would read as another request: before the first sim frame, say 1 ns
        endpoint.send(self.mav.timesync_encode(max(now_ns, 1), msg.ts1), addr)

    def _ping(self, endpoint, msg, addr) -> None:
        """PING as PX4 answers it: a request (target 0/0) is echoed with its time_usec and seq,
        addressed to the sender; a PING addressed to us answers one of ours (none)."""
        if msg.target_system != 0 or msg.target_component != 0:
            return
        endpoint.send(self.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                           msg.get_srcComponent()), addr)

    def _ftp_nak(self, endpoint, msg, addr) -> None:
        """No FTP server: NAK every request (error 1 FAIL) so clients fall back at once."""
        payload = bytes(msg.payload)
        if len(payload) < 12:
            return
        seq = struct.unpack_from("<H", payload, 0)[0]
        session = payload[2]
        opcode = payload[3]
        reply = bytearray(251)
        struct.pack_into("<HBBBBB", reply, 0, (seq + 1) & 0xFFFF, session, 129, 1, opcode, 0)
        reply[12] = 1     # ERR_FAIL: the protocol is not supported here
        endpoint.send(self.mav.file_transfer_protocol_encode(0, msg.get_srcSystem(),
                                                             msg.get_srcComponent(), reply), addr)


def write_key_atomic(path, key: bytes) -> None:
    """Persist a signing key (temp file, fsync, rename; owner-only permissions)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.write(fd, key)
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)
