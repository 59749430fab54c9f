"""GCS and API links (docs/protocol.md): MAVLink 2 over UDP to ground stations and APIs.

:class:`GroundLinks` is the router of the vehicle's MAVLink services, as PX4's mavlink module
is: it holds the endpoints (:mod:`autopilot.mavlink.endpoint`, one UDP socket each: GCS
18570 → 14550, API 14580 → 14540, + instance), reads every datagram they receive, and hands
each message to the service that implements it. One module per service:

===============================  =============================================================
:mod:`~autopilot.mavlink.streams`     HEARTBEAT and the telemetry streams, on simulated time
:mod:`~autopilot.mavlink.parameters`  the parameter protocol
:mod:`~autopilot.mavlink.commands`    COMMAND_LONG / COMMAND_INT and SET_MODE
:mod:`~autopilot.mavlink.offboard`    offboard attitude and position set-points
:mod:`~autopilot.mavlink.mission`     the mission protocol (mission, fence, rally)
:mod:`~autopilot.mavlink.signing`     message signing and SETUP_SIGNING
:mod:`~autopilot.mavlink.timesync`    TIMESYNC and PING
:mod:`~autopilot.mavlink.ftp`         MAVLink FTP (answered with a NAK)
:mod:`~autopilot.mavlink.log_handler` the log protocol (the flight logs' list and download)
===============================  =============================================================

The services are mixed into :class:`GroundLinks` (the mission service is a member), so they
share its state: the flight stack, the param store, the endpoints and their encoder.
pymavlink's generated codec encodes and decodes every byte.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.commands import CommandService
from autopilot.mavlink.endpoint import MavlinkEndpoint
from autopilot.mavlink.ftp import FtpService
from autopilot.mavlink.log_handler import LogService
from autopilot.mavlink.mission import MissionService
from autopilot.mavlink.offboard import OffboardService
from autopilot.mavlink.parameters import ParamDownload, ParameterService
from autopilot.mavlink.signing import SigningService
from autopilot.mavlink.streams import DEFAULT_RATES_HZ, Streams, TelemetryStreams
from autopilot.mavlink.timesync import TimesyncService
from autopilot.vehicle.manual_control import sticks_from_message
from params.store import ParamStore
from simlink.contract.px4 import ACCEPTED, SEV_ERROR, SEV_WARNING

DROP_REPORT_PERIOD_S = 5.0    # at most one "dropped datagrams" STATUSTEXT per this period


class GroundLinks(TelemetryStreams, ParameterService, CommandService, OffboardService,
                  SigningService, TimesyncService, FtpService, LogService):
    """The vehicle's MAVLink services on the GCS and API endpoints."""

    def __init__(self, stack, store: ParamStore, endpoints: list[MavlinkEndpoint],
                 system_id: int, param_file=None, component_id: int = 1, mission_file=None):
        # the router's own state
        self.stack = stack
        self.store = store
        self.endpoints = endpoints
        self.system_id = system_id
        self.component_id = component_id
        self.sim_link = None              # the SimLinkClient, whose dropped datagrams count too
        self._now_wall = 0.0              # wall time of the poll being handled (link timeouts)
        self._statustext_id = 0
        self._last_wall_heartbeat = -1e9
        self._reported_drops = 0
        self._last_drop_report = -1e9
        # streams
        self.streams = Streams({mid: int(1e6 / hz) for mid, hz in DEFAULT_RATES_HZ.items()})
        self.unix_time_at_boot_us = 0     # SYSTEM_TIME: set by the process (wall clock once)
        # simulated time [since, until) in which no stream is due (see _send_due_streams);
        # None: not known, every stream is looked at on the next step
        self._streams_quiet: tuple[float, float] | None = None
        # parameters
        self.param_file = param_file
        self._downloads: list[ParamDownload] = []
        self._announced_version = store.version
        # signing
        self.signing_key_file = None      # where SETUP_SIGNING persists a rotated key
        self._reported_rejections = 0
        self._last_rejection_report = -1e9
        # offboard
        self._setpoint_refusals: dict[str, float] = {}
        # missions (a member service)
        self.missions = MissionService(self, mission_file)
        self._mission_current_sent = None
        # logs (the log protocol); every STATUSTEXT also goes to statustext_log (the flight
        # log's logged texts, as PX4's mavlink_log messages reach both)
        self._init_log_service()
        self.statustext_log = None

    # -- helpers ------------------------------------------------------------------------
    @property
    def mav(self):
        return self.endpoints[0].mav

    def _broadcast(self, msg) -> None:
        for endpoint in self.endpoints:
            endpoint.send(msg)

    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT; a text over 50 bytes goes out in chunks (MAVLink 2 ``id``/``chunk_seq``)."""
        if self.statustext_log is not None:
            self.statustext_log(severity, text)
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

    def on_idle(self, now_wall: float) -> None:
        """Wall-clock duties: a heartbeat while the sim is not stepping; param downloads."""
        sim_link = getattr(self.stack, "sim_link_active", None)
        if (sim_link is None or not sim_link()) and now_wall - self._last_wall_heartbeat >= 1.0:
            self._last_wall_heartbeat = now_wall
            self._broadcast(self.heartbeat())
        self._serve_param_downloads()
        self._serve_log_transfers()
        self.missions.on_idle(now_wall)
        self._report_signing(now_wall)
        self._report_drops(now_wall)
        while self.stack.events:
            event = self.stack.events.pop(0)
            self.statustext(event.severity, event.text)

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
            self.statustext(SEV_WARNING, self.drop_summary())

    # -- incoming ---------------------------------------------------------------------
    def poll(self, endpoint: MavlinkEndpoint, now_wall: float) -> None:
        self._now_wall = now_wall
        for msg, addr in endpoint.receive(now_wall):
            try:
                self._handle(endpoint, msg, addr)
            except Exception as exc:     # one bad message must not take the vehicle down
                endpoint.counters.failed_messages += 1
                self.stack.report(SEV_ERROR, f"Dropped {msg.get_type()}: {type(exc).__name__}")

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
        if kind == "MANUAL_CONTROL":
            if msg.target in (0, self.system_id):          # (its own target field, as PX4)
                self.stack.commander.on_manual_control(sticks_from_message(
                    int(self.stack.last_time_us or 0), msg.x, msg.y, msg.z, msg.r))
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
                self.stack.report(SEV_WARNING, "SET_MODE rejected")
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
        elif kind == "LOG_REQUEST_LIST":
            self._log_request_list(endpoint, msg, addr)
        elif kind == "LOG_REQUEST_DATA":
            self._log_request_data(endpoint, msg, addr)
        elif kind == "LOG_REQUEST_END":
            self._log_request_end(endpoint, msg, addr)
        elif kind == "LOG_ERASE":
            self._log_erase(endpoint, msg, addr)
        elif kind == "SETUP_SIGNING":
            self._setup_signing(endpoint, msg)
