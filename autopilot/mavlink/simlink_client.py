"""The autopilot's end of the lockstep sim link (docs/protocol.md), like PX4's simulator_mavlink.

The autopilot sends HEARTBEAT to the simulator's port until frames arrive (the simulator
answers to that source address); each frame — one datagram with HIL_STATE_QUATERNION and
HIL_SENSOR (the simulator's state mode), or HIL_SENSOR and, when a fix is due, HIL_GPS (its
sensor mode) — is handed to the :class:`FlightStack`, whose answer goes back as
HIL_ACTUATOR_CONTROLS. No frame for ``stall_timeout_s`` of wall-clock time is a stalled
simulator: reported once, heartbeats resume so a restarted simulator finds us again, and
the GCS links keep being served by the caller's loop meanwhile.

Only datagrams from the simulator's address are sim frames; anything else reaching this
socket is counted (``foreign_source``) and dropped. While the link is live, a frame older
than the last step is a late (delayed or reordered) datagram and is dropped (``late``): the
simulator is not waiting for it. A simulator restart always goes through a stall first (a
new simulator waits for our heartbeat, which we send only while stalled), so a backwards
``time_usec`` after a stall is a restart and reaches the flight stack, which resets.
"""

from __future__ import annotations

import socket
import time

from pymavlink.dialects.v20 import common as mavlink

from autopilot.core.sensor_estimator import GpsReading
from autopilot.vehicle.flight_stack import FlightStack
from simlink.contract.counters import Counters
from simlink.contract.px4 import SEV_INFO, SEV_WARNING
from simlink.contract.wire import MSG_ID_HIL_SENSOR, MSG_ID_HIL_STATE_QUATERNION, FrameParser, Mavlink2Encoder

MSG_ID_HIL_GPS = mavlink.MAVLINK_MSG_ID_HIL_GPS

HEARTBEAT_PERIOD_S = 1.0
STALL_TIMEOUT_S = 2.0
MAX_DATAGRAMS_PER_WAKEUP = 64   # a flood on this socket cannot starve the GCS links


class SimLinkCounters(Counters):
    """``foreign_source``: datagrams from an address other than the simulator's; ``late``: frames
    older than the last step while the link was live."""

    __slots__ = ("frames", "replies", "incomplete", "foreign", "stalls", "foreign_source", "late")

    @property
    def dropped_datagrams(self) -> int:
        return self.incomplete + self.foreign_source + self.late


def decode_sim_datagram(parser: FrameParser, data: bytes, mav: mavlink.MAVLink):
    """A sim-link datagram's (HIL_STATE_QUATERNION, HIL_SENSOR, GpsReading, other frames):
    the usual shapes by the direct decoders, anything else by the general parser (HIL_GPS, 10
    times a second, by pymavlink). Messages a datagram lacks are None; a HIL_SENSOR or HIL_GPS
    of another time than the step's (its first message's) is dropped."""
    sensor = parser.parse_sensor_frame(data)      # (the sensor mode's, the default, first)
    if sensor is not None:
        return None, sensor, None, 0
    pair = parser.parse_sim_frame(data)
    if pair is not None:
        return pair[0], pair[1], None, 0
    state = sensor = gps = None
    other = 0
    for frame in parser.parse(data):
        if frame.msg_id == MSG_ID_HIL_STATE_QUATERNION:
            state = frame.message
        elif frame.msg_id == MSG_ID_HIL_SENSOR:
            sensor = frame.message
        elif frame.msg_id == MSG_ID_HIL_GPS:
            try:
                msg = mav.decode(bytearray(frame.raw))
            except mavlink.MAVError:
                other += 1
                continue
            gps = GpsReading(msg.time_usec, msg.fix_type, msg.lat, msg.lon, msg.alt, msg.vn, msg.ve,
                             msg.vd, msg.satellites_visible)
        else:
            other += 1
    t_us = state.time_usec if state is not None else (sensor.time_usec if sensor is not None else None)
    if sensor is not None and sensor.time_usec != t_us:
        sensor = None
    if gps is not None and gps.time_usec != t_us:
        gps = None
    return state, sensor, gps, other


class SimLinkClient:
    """Non-blocking: the owner selects on :attr:`sock` and calls :meth:`on_readable`."""

    def __init__(self, stack: FlightStack, sim_address: tuple[str, int], system_id: int,
                 component_id: int = 1, stall_timeout_s: float = STALL_TIMEOUT_S,
                 after_step=None):
        self.stack = stack
        self.after_step = after_step   # called with time_usec after every answered frame
        # numeric, as recvfrom reports it (sim frames are accepted from this address only)
        try:
            host = socket.gethostbyname(sim_address[0])
        except OSError:
            host = sim_address[0]
        self.sim_address = (host, int(sim_address[1]))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.encoder = Mavlink2Encoder(system_id, component_id)
        self.parser = FrameParser()
        self._mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.counters = SimLinkCounters()
        self.stall_timeout_s = stall_timeout_s
        self.connected = False
        self.stalled = False
        self._last_frame_wall = 0.0
        self.answer_s = 0.0      # wall time from receiving frames to sending their answers
        self._last_heartbeat_wall = -1e9

    def close(self) -> None:
        self.sock.close()

    def _send_heartbeat(self, now: float) -> None:
        msg = self._mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                         0, 0, mavlink.MAV_STATE_STANDBY)
        try:
            self.sock.sendto(msg.pack(self._mav), self.sim_address)
        except OSError:
            pass   # simulator not up yet: the next heartbeat retries
        self._last_heartbeat_wall = now

    def on_idle(self, now: float) -> None:
        """Heartbeats while unconnected, and stall detection (wall clock: link supervision)."""
        if self.connected and not self.stalled and now - self._last_frame_wall > self.stall_timeout_s:
            self.stalled = True
            self.counters.stalls += 1
            self.stack.commander.sim_link_alive = False
            self.stack.report(SEV_WARNING, "Simulator stalled: no sim frame for "
                                 f"{self.stall_timeout_s:g} s, waiting for it")
        if (not self.connected or self.stalled) and now - self._last_heartbeat_wall >= HEARTBEAT_PERIOD_S:
            self._send_heartbeat(now)

    def on_readable(self) -> int:
        """Read the socket up to the first complete sim frame and answer it (dropping what is
        foreign, incomplete or late on the way, at most ``MAX_DATAGRAMS_PER_WAKEUP``); returns
        how many were answered (0 or 1). One frame per wake-up: the lockstep never has two
        waiting, and a re-sent one is read at the next wake-up, so the step's bookkeeping ends
        without another read that would find the socket empty (an exception per step)."""
        before = self.counters.replies
        perf = time.perf_counter
        sock = self.sock
        parser, mav, decode = self.parser, self._mav, decode_sim_datagram
        stack = self.stack
        counters = self.counters
        encode = self.encoder.encode_hil_actuator_controls
        for _ in range(MAX_DATAGRAMS_PER_WAKEUP):
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return self.counters.replies - before
            except OSError:
                return self.counters.replies - before
            received_at = perf()
            if addr != self.sim_address:
                counters.foreign_source += 1
                continue
            state, sensor, gps, other = decode(parser, data, mav)
            counters.foreign += other
            if state is None and sensor is None:
                self.counters.incomplete += 1
                continue
            t_us = state.time_usec if state is not None else sensor.time_usec
            last = stack.last_time_us
            if not self.stalled and last is not None and t_us < last:
                counters.late += 1
                continue
            counters.frames += 1
            if not self.connected or self.stalled:
                if self.stalled:
                    stack.report(SEV_INFO, "Simulator link restored")
                self.connected = True
                self.stalled = False
            reply = stack.control_step(state, sensor, gps)
            try:
                sock.sendto(encode(reply), addr)
                counters.replies += 1
            except OSError:
                pass
            self.answer_s += perf() - received_at
            # (the stall detector's clock, read once the answer is out)
            self._last_frame_wall = time.monotonic()
            # the simulator is integrating now: do the step's bookkeeping meanwhile
            stack.finish_step()
            if self.after_step is not None:
                self.after_step(t_us)
            break
        return self.counters.replies - before

    def active(self) -> bool:
        return self.connected and not self.stalled
