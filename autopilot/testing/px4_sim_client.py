"""A scripted PX4 ``simulator_mavlink`` (tests and tools only, loopback only): the TCP client
that ``quad-sim --px4`` serves, built from what a real PX4 does on that link
(``px4_simlink.tlog`` in the team's PX4 captures; PX4's SimulatorMavlink.cpp):

* it connects (retrying until the simulator listens) and sends COMMAND_LONG 511
  SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION 115, 5000 µs), then one HEARTBEAT (type 0,
  autopilot 12 = PX4, base_mode 0, custom_mode 0), from system 1 + instance, component 1;
* it answers each HIL_SENSOR with one HIL_ACTUATOR_CONTROLS of the same ``time_usec``,
  ``flags`` 1 (lockstep), ``mode`` 1 disarmed or 129 armed, 16 controls (0 when disarmed);
* it sends nothing else (no periodic HEARTBEAT), and may leave its first sensor messages
  unanswered while it "boots" (PX4 left 15).

:func:`captured_px4_frames` reads PX4's own frames from a capture, to replay them byte for byte.
"""

from __future__ import annotations

import select
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

from simlink.contract.wire import (
    MSG_ID_HIL_SENSOR,
    HilActuatorControls,
    HilSensor,
    Mavlink2Encoder,
    ParsedFrame,
)
from simlink.mavlink_stream import StreamFramer

PX4_COMPONENT_ID = 1
MODE_DISARMED, MODE_ARMED = 1, 129           # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | SAFETY_ARMED
LOCKSTEP_FLAG = 1
MSG_ID_HIL_GPS = 113


@dataclass
class Step:
    """What the simulator sent up to and including one HIL_SENSOR."""

    sensor: HilSensor
    frames: list[ParsedFrame] = field(default_factory=list)   # everything, the sensor's frame last

    def of(self, msg_id: int) -> list[ParsedFrame]:
        return [f for f in self.frames if f.msg_id == msg_id]


class Px4Peer:
    """One connection to ``quad-sim --px4`` behaving as PX4 does (module docstring)."""

    def __init__(self, host: str, port: int, system_id: int = 1, connect_timeout_s: float = 10.0):
        self.system_id = system_id
        self.sock = self._connect(host, port, connect_timeout_s)
        self.framer = StreamFramer()
        self.encoder = Mavlink2Encoder(system_id, PX4_COMPONENT_ID)
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=PX4_COMPONENT_ID)
        self._frames: list[ParsedFrame] = []
        self.received = bytearray()          # every byte the simulator sent, in order
        self.closed_by_server = False

    @staticmethod
    def _connect(host: str, port: int, timeout_s: float) -> socket.socket:
        deadline = time.monotonic() + timeout_s
        while True:
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            try:
                sock.connect((host, port))
                return sock
            except OSError:
                sock.close()
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.01)

    def close(self) -> None:
        self.sock.close()

    # -- sending -----------------------------------------------------------------------
    def _pymavlink(self, message) -> bytes:
        return self.encoder.pack_pymavlink(message, self.mav)

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def hello(self) -> None:
        """PX4's first two frames, in its order."""
        self.send(self._pymavlink(self.mav.command_long_encode(0, 0, 511, 0, 115.0, 5000.0, 0, 0, 0, 0, 0)))
        self.send(self._pymavlink(self.mav.heartbeat_encode(0, 12, 0, 0, 0, 3)))

    def answer(self, time_usec: int, motors=(0.0, 0.0, 0.0, 0.0), armed: bool = False) -> None:
        """HIL_ACTUATOR_CONTROLS for ``time_usec``: motors 1-4 (0..1), zero when disarmed."""
        controls = tuple(float(m) for m in motors) + (0.0,) * (16 - len(motors)) if armed else (0.0,) * 16
        self.send(self.encoder.encode_hil_actuator_controls(HilActuatorControls(
            time_usec, controls, MODE_ARMED if armed else MODE_DISARMED, LOCKSTEP_FLAG)))

    # -- receiving ---------------------------------------------------------------------
    def read_frames(self, timeout_s: float) -> list[ParsedFrame]:
        """Frames that arrive within ``timeout_s`` (at least one read); [] on EOF (then
        ``closed_by_server``)."""
        ready, _, _ = select.select([self.sock], [], [], timeout_s)
        if not ready:
            return []
        try:
            data = self.sock.recv(65536)
        except ConnectionResetError:
            data = b""
        if not data:
            self.closed_by_server = True
            return []
        self.received += data
        return self.framer.feed(data)

    def next_step(self, timeout_s: float = 10.0) -> Step:
        """Frames up to the next HIL_SENSOR (what PX4 steps its clock on)."""
        deadline = time.monotonic() + timeout_s
        while True:
            for i, frame in enumerate(self._frames):
                if frame.msg_id == MSG_ID_HIL_SENSOR and frame.message is not None:
                    taken, self._frames = self._frames[:i + 1], self._frames[i + 1:]
                    return Step(frame.message, taken)
            remaining = deadline - time.monotonic()
            if remaining <= 0 or self.closed_by_server:
                raise TimeoutError("no HIL_SENSOR from the simulator" +
                                   (" (it closed the connection)" if self.closed_by_server else ""))
            self._frames += self.read_frames(min(remaining, 0.5))

    def fly(self, steps: int | None, controller: Callable[[Step], tuple] | None = None,
            unanswered: int = 0) -> list[Step]:
        """Answer ``steps`` sensor messages (None: until the simulator closes the connection),
        after leaving the first ``unanswered`` without an answer, as PX4 does while it boots;
        ``controller(step) -> (motors, armed)``, default disarmed. Returns every step received."""
        out = []
        for _ in range(unanswered):
            out.append(self.next_step())
        while steps is None or len(out) < unanswered + steps:
            try:
                step = self.next_step()
            except TimeoutError:
                if steps is None and self.closed_by_server:
                    break
                raise
            motors, armed = controller(step) if controller else ((0.0,) * 4, False)
            self.answer(step.sensor.time_usec, motors, armed)
            out.append(step)
        return out


def captured_px4_frames(tlog: Path, px4_system_id: int = 8) -> list[bytes]:
    """PX4's frames (source system ``px4_system_id``) of a simulator-link capture, byte for byte,
    in their order (a .tlog: 8-byte big-endian timestamp, then one whole frame, per record)."""
    data = Path(tlog).read_bytes()
    framer = StreamFramer()
    frames = []
    pos = 0
    while pos + 8 < len(data):
        frame_start = pos + 8
        length = (10 + data[frame_start + 1] + 2 + (13 if data[frame_start + 2] & 1 else 0)
                  if data[frame_start] == 0xFD else 6 + data[frame_start + 1] + 2)
        raw = data[frame_start:frame_start + length]
        pos = frame_start + length
        parsed = framer.feed(raw)
        if len(parsed) == 1 and parsed[0].system_id == px4_system_id:
            frames.append(raw)
    return frames


def replay_answers(frames: list[bytes]) -> tuple[list[bytes], dict[int, bytes]]:
    """Split captured PX4 frames into the hello (what came before the first actuator answer)
    and the HIL_ACTUATOR_CONTROLS by their ``time_usec``."""
    framer = StreamFramer()
    hello, answers = [], {}
    for raw in frames:
        (frame,) = framer.feed(raw)
        if frame.message is not None and isinstance(frame.message, HilActuatorControls):
            answers[frame.message.time_usec] = raw
        elif not answers:
            hello.append(raw)
    return hello, answers
