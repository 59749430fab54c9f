"""A scripted PX4-like peer for CI, which has no PX4: PX4's GCS link as the capture in
``../shared/px4-captures`` (PX4 v1.16.0-dev, SIH quadrotor) shows it, on loopback UDP, in a
thread of the test process. Built from what PX4 does (mavlink_receiver.cpp, mavlink_main.cpp,
the ATTITUDE_TARGET stream, the capture), never from what a client would like:

* **its GCS link binds to its first UDP partner.** It sends to ``127.0.0.1:remote_port`` (PX4:
  14550) until the first datagram from a loopback address arrives; from then on everything
  goes to that address only. Datagrams from others are still read and acted on (PX4 does), but
  their answers go to the partner: a second client hears nothing;
* **params as PX4 has them** (autopilot/testing/px4_sih_params.json, from the capture): REAL32 and
  INT32, INT32 sent bytewise; zero defaults (MC_YAWRATE_D, MPC_Z_VEL_D_ACC); a PARAM_SET of an
  unknown name is not answered; NaN is accepted;
* **ATTITUDE at the interval asked for** (up to 250 Hz), **ATTITUDE_TARGET only when the
  attitude set-point changes** (125 Hz from its own controllers in a hold, once per received
  SET_ATTITUDE_TARGET in OFFBOARD, none for rate set-points but the stale attitude after
  500 ms), stamped with the set-point's own time, as PX4's stream;
* **OFFBOARD as PX4's receiver and commander**: the last set-point message type defines what
  is controlled; an ignored thrust is zero thrust (the vehicle falls); set-points are flown
  only in OFFBOARD but count as its proof of life before; OFFBOARD is accepted only within
  COM_OF_LOSS_T of the last set-point; after COM_OF_LOSS_T without one, "Failsafe activated"
  and POSCTL (COM_OBL_RC_ACT = 0);
* the flight model of :mod:`px4_peer_model`, run in simulated time paced at ``speed_factor``
  times the wall clock; ``time_boot_ms`` is that time.

Test knobs (not PX4 behaviour, for the fault paths): :meth:`Px4Peer.cut_link`,
``reject_params`` (a PARAM_SET of these is echoed with the old value), :meth:`Px4Peer.kick`.
"""

from __future__ import annotations

import json
import math
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from autopilot.testing.px4_peer_model import CONTROL_DT_S, FlightModel, Setpoint
from simlink.contract.frames import euler_to_quaternion, quaternion_to_euler

PARAMS_FILE = Path(__file__).with_name("px4_sih_params.json")
REAL32, INT32 = mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT32
# PX4's custom_mode (main << 16 | sub << 24) and HEARTBEAT base_mode (armed, custom, ...)
MODE_LOITER, MODE_POSCTL, MODE_OFFBOARD = (4 << 16) | (3 << 24), 3 << 16, 6 << 16
BASE_MODE = {MODE_LOITER: 157, MODE_POSCTL: 209, MODE_OFFBOARD: 145}
DEFAULT_INTERVAL_US = {mavlink.MAVLINK_MSG_ID_ATTITUDE: 20_000,
                       mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 20_000,
                       mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 33_333,
                       mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1_000_000,
                       mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1_000_000}
HOLD_SETPOINT_PERIOD_US = 8_000      # PX4's controllers publish the attitude set-point at 125 Hz
STALE_ATTITUDE_TARGET_US = 500_000   # the ATTITUDE_TARGET stream's fallback to the rate set-point


def load_px4_params() -> dict[str, tuple[int, float]]:
    """name -> (MAV_PARAM_TYPE, value), as the captured PX4 listed them."""
    doc = json.loads(PARAMS_FILE.read_text())
    return {name: (int(t), v) for name, (t, v) in doc["params"].items()}


def _wire_value(value, param_type: int) -> float:
    """The PARAM_VALUE float field: INT32 bytewise (its bits), REAL32 as float32."""
    if param_type == INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def _from_wire(value: float, param_type: int):
    if param_type == INT32:
        return struct.unpack("<i", struct.pack("<f", value))[0]
    return struct.unpack("<f", struct.pack("<f", value))[0]


@dataclass
class ControlMode:
    """PX4's offboard_control_mode: what the last set-point message asked for, and when."""

    kind: str                     # "attitude" | "rates" | "position"
    t_us: int


@dataclass
class PeerRecord:
    """What the peer saw and did, for a test's assertions."""

    altitude_min_m: float = math.inf
    altitude_max_m: float = -math.inf
    offboard_entries: int = 0
    failsafes: int = 0
    setpoints: dict[str, int] = field(default_factory=dict)
    thrust_ignored: int = 0
    param_sets: list[tuple[str, float]] = field(default_factory=list)
    modes: list[int] = field(default_factory=list)


class Px4Peer:
    """The peer (see the module docstring). ``with Px4Peer(remote_port) as peer: ...``"""

    def __init__(self, remote_port: int, speed_factor: float = 4.0, seed: int = 1,
                 system_id: int = 8, altitude_m: float = 10.0, yaw_to_roll_leak: float = 0.0):
        self.system_id = system_id
        self.speed_factor = float(speed_factor)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.remote = ("127.0.0.1", remote_port)
        self.partner: tuple[str, int] | None = None
        self.ignored_senders: set[tuple[str, int]] = set()
        self.params: dict[str, tuple[int, float]] = load_px4_params()
        self.names = sorted(self.params)
        self.reject_params: set[str] = set()
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.parser = mavlink.MAVLink(None)
        self.lock = threading.RLock()
        self.record = PeerRecord()
        self.model = FlightModel(_Values(self.params), altitude_m=altitude_m, seed=seed,
                                 yaw_to_roll_leak=yaw_to_roll_leak)
        self.t_us = 1_000_000
        self.mode = MODE_LOITER
        self.hold_altitude_m = altitude_m
        self.hold_yaw_rad = 0.0
        self.control: ControlMode | None = None
        self.offboard: dict = {}                      # the set-point flown in OFFBOARD
        self.pending: dict = {}                       # the last set-point received
        self.intervals_us = dict(DEFAULT_INTERVAL_US)
        self.last_sent_us: dict[int, int] = {}
        self.attitude_sp: dict = {"t_us": 0, "q": (1.0, 0.0, 0.0, 0.0), "thrust": 0.49}
        self.attitude_sp_sent_us = -1
        self.rates_sp: dict = {"t_us": 0, "rates": (0.0, 0.0, 0.0)}
        self.rates_sp_sent_us = -1
        self.cut_until_wall = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="px4-peer")
        for _ in range(750):                          # 3 s of hover: the integrators settle
            self.model.step(Setpoint(altitude_m=altitude_m))

    # -- lifetime --------------------------------------------------------------------------
    def __enter__(self) -> Px4Peer:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5.0)
        self.sock.close()

    # -- test knobs and views --------------------------------------------------------------
    def value(self, name: str):
        with self.lock:
            return self.params[name][1]

    def cut_link(self, wall_s: float) -> None:
        """Drop every datagram, both ways, for ``wall_s`` of wall time (a radio cut)."""
        self.cut_until_wall = time.monotonic() + wall_s

    def kick(self, axis: int, angle_rad: float) -> None:
        with self.lock:
            self.model.kick(axis, angle_rad)

    @property
    def altitude_m(self) -> float:
        return self.model.air.altitude_m

    def mark(self) -> None:
        """Restart the altitude extremes from here."""
        with self.lock:
            self.record.altitude_min_m = self.record.altitude_max_m = self.altitude_m

    def wait_for(self, condition, timeout_s: float) -> bool:
        """Wait (wall clock) until ``condition()`` holds; polls, never assumes a rate."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                if condition():
                    return True
            time.sleep(0.01)
        with self.lock:
            return bool(condition())

    # -- the loop ---------------------------------------------------------------------------
    def _run(self) -> None:
        wall0, sim0 = time.monotonic(), self.t_us
        step_us = round(CONTROL_DT_S * 1e6)
        while not self._stop.is_set():
            self._receive()
            due_us = sim0 + (time.monotonic() - wall0) * self.speed_factor * 1e6
            if self.t_us + step_us <= due_us:
                with self.lock:
                    self._step(step_us)
                if due_us - self.t_us > 50_000:        # fell far behind: do not burst
                    wall0, sim0 = time.monotonic(), self.t_us
                continue
            wait_s = (self.t_us + step_us - due_us) * 1e-6 / self.speed_factor
            try:
                select.select([self.sock], [], [], max(0.0, min(wait_s, 0.01)))
            except (OSError, ValueError):
                return

    def _receive(self) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if time.monotonic() < self.cut_until_wall:
                continue
            if self.partner is None and addr[0] == "127.0.0.1":
                self.partner = addr                  # mavlink_receiver.cpp: the first partner
            elif addr != self.partner:
                self.ignored_senders.add(addr)       # read and acted on, but never answered
            try:
                messages = self.parser.parse_buffer(data) or []
            except mavlink.MAVError:
                continue
            with self.lock:
                for msg in messages:
                    self._handle(msg)

    def _send(self, msg) -> None:
        if time.monotonic() < self.cut_until_wall:
            return
        try:
            self.sock.sendto(msg.pack(self.mav), self.partner or self.remote)
        except OSError:
            pass

    # -- one 250 Hz step --------------------------------------------------------------------
    def _step(self, step_us: int) -> None:
        self.t_us += step_us
        self._failsafe_check()
        self.model.step(self._setpoint())
        altitude = self.model.air.altitude_m
        self.record.altitude_min_m = min(self.record.altitude_min_m, altitude)
        self.record.altitude_max_m = max(self.record.altitude_max_m, altitude)
        if self.mode != MODE_OFFBOARD and self.t_us % HOLD_SETPOINT_PERIOD_US < step_us:
            # its own controllers publish the attitude set-point (125 Hz)
            self.attitude_sp = {"t_us": self.t_us, "q": euler_to_quaternion(0.0, 0.0, self.hold_yaw_rad),
                                "thrust": self.model.air.thrust_command}
        self._streams()

    def _setpoint(self) -> Setpoint:
        if self.mode != MODE_OFFBOARD:
            return Setpoint(attitude_rad=(0.0, 0.0, self.hold_yaw_rad),
                            altitude_m=self.hold_altitude_m)
        sp = self.offboard
        if sp["kind"] == "attitude":
            return Setpoint(attitude_rad=sp["attitude"], thrust=sp["thrust"])
        if sp["kind"] == "rates":
            return Setpoint(rates_rad_s=sp["rates"], thrust=sp["thrust"])
        return Setpoint(attitude_rad=(0.0, 0.0, sp["yaw"]), altitude_m=sp["altitude"],
                        climb_m_s=sp["climb"])

    def _failsafe_check(self) -> None:
        if self.mode != MODE_OFFBOARD:
            return
        loss_us = self.params["COM_OF_LOSS_T"][1] * 1e6
        if self.control is None or self.t_us - self.control.t_us > loss_us:
            self.record.failsafes += 1
            self._statustext(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe activated\t")
            self._enter(MODE_POSCTL)                  # COM_OBL_RC_ACT = 0: position mode

    def _enter(self, mode: int) -> None:
        if mode != MODE_OFFBOARD:
            self.hold_altitude_m = self.model.air.altitude_m
            self.hold_yaw_rad = self.model.air.state[2].angle_rad
        else:
            self.record.offboard_entries += 1
        self.mode = mode                              # (the next 1 Hz HEARTBEAT shows it)
        self.record.modes.append(mode)

    # -- streams ----------------------------------------------------------------------------
    def _due(self, msg_id: int) -> bool:
        interval = self.intervals_us.get(msg_id, -1)
        if interval <= 0:
            return False
        last = self.last_sent_us.get(msg_id)
        if last is not None and self.t_us - last < interval - 500:
            return False
        self.last_sent_us[msg_id] = self.t_us
        return True

    def _streams(self) -> None:
        t_ms = self.t_us // 1000
        model = self.model
        if self._due(mavlink.MAVLINK_MSG_ID_HEARTBEAT):
            self._heartbeat()
        if self._due(mavlink.MAVLINK_MSG_ID_ATTITUDE):
            roll, pitch, yaw = model.attitude()
            self._send(self.mav.attitude_encode(t_ms, roll, pitch, yaw, *model.gyro()))
        if self._attitude_target_due():
            sp = self.attitude_sp
            rates = self.rates_sp["rates"]
            self._send(self.mav.attitude_target_encode(
                sp["t_us"] // 1000, 0, sp["q"], *(0.0 if r is None else r for r in rates),
                abs(sp["thrust"])))
        if self._due(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
            altitude, climb = model.altitude()
            self._send(self.mav.local_position_ned_encode(t_ms, 0.0, 0.0, -altitude,
                                                          0.0, 0.0, -climb))
        if self._due(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE):
            self._extended_sys_state()

    def _attitude_target_due(self) -> bool:
        """PX4's ATTITUDE_TARGET stream: only on a new attitude set-point (or, 500 ms after
        the last one, on a new rate set-point), at most once per interval."""
        msg_id = mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET
        interval = self.intervals_us.get(msg_id, -1)
        last = self.last_sent_us.get(msg_id)
        if interval <= 0 or (last is not None and self.t_us - last < interval - 500):
            return False
        fresh = self.attitude_sp["t_us"] != self.attitude_sp_sent_us
        if not fresh and self.t_us - self.attitude_sp["t_us"] > STALE_ATTITUDE_TARGET_US:
            fresh = self.rates_sp["t_us"] != self.rates_sp_sent_us
        if not fresh:
            return False
        self.attitude_sp_sent_us = self.attitude_sp["t_us"]
        self.rates_sp_sent_us = self.rates_sp["t_us"]
        self.last_sent_us[msg_id] = self.t_us
        return True

    def _heartbeat(self) -> None:
        status = mavlink.MAV_STATE_CRITICAL if self.mode == MODE_POSCTL and self.record.failsafes \
            else mavlink.MAV_STATE_ACTIVE
        self._send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                             BASE_MODE[self.mode], self.mode, status))

    def _extended_sys_state(self) -> None:
        self._send(self.mav.extended_sys_state_encode(0, mavlink.MAV_LANDED_STATE_IN_AIR))

    def _statustext(self, severity: int, text: str) -> None:
        self._send(self.mav.statustext_encode(severity, text.encode()))

    # -- incoming ---------------------------------------------------------------------------
    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            for index, name in enumerate(self.names):
                self._param_value(name, index)
        elif kind == "PARAM_REQUEST_READ":
            name = msg.param_id if msg.param_index < 0 else (
                self.names[msg.param_index] if msg.param_index < len(self.names) else None)
            if name in self.params:
                self._param_value(name)
        elif kind == "PARAM_SET":
            self._param_set(msg)
        elif kind == "COMMAND_LONG":
            self._command(msg)
        elif kind == "SET_ATTITUDE_TARGET":
            self._attitude_target(msg)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._position_target(msg)

    def _param_value(self, name: str, index: int | None = None) -> None:
        param_type, value = self.params[name]
        self._send(self.mav.param_value_encode(
            name.encode(), _wire_value(value, param_type), param_type, len(self.names),
            self.names.index(name) if index is None else index))

    def _param_set(self, msg) -> None:
        name = msg.param_id
        if name not in self.params:
            return                                  # PX4: "unknown param", nothing on MAVLink
        param_type = self.params[name][0]
        value = _from_wire(msg.param_value, param_type)
        self.record.param_sets.append((name, value))
        if name not in self.reject_params:
            self.params[name] = (param_type, value)   # NaN included: PX4 accepts it
        self._param_value(name)

    def _ack(self, command: int, result: int) -> None:
        self._send(self.mav.command_ack_encode(command, result))

    def _command(self, msg) -> None:
        command = msg.command
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval = int(msg.param1), msg.param2
            self.intervals_us[msg_id] = (DEFAULT_INTERVAL_US.get(msg_id, -1) if interval == 0
                                         else int(interval))
            self._ack(command, mavlink.MAV_RESULT_ACCEPTED)
        elif command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            requested = int(msg.param1)
            if requested == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                self._heartbeat()
            elif requested == mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
                self._extended_sys_state()
            self._ack(command, mavlink.MAV_RESULT_ACCEPTED)
        elif command == mavlink.MAV_CMD_DO_SET_MODE:
            self._set_mode(int(msg.param2), int(msg.param3))
        elif command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self._ack(command, mavlink.MAV_RESULT_ACCEPTED if msg.param1 == 1
                      else mavlink.MAV_RESULT_DENIED)
        else:
            self._ack(command, mavlink.MAV_RESULT_UNSUPPORTED)

    def _set_mode(self, main: int, sub: int) -> None:
        command = mavlink.MAV_CMD_DO_SET_MODE
        if main == 6:
            loss_us = self.params["COM_OF_LOSS_T"][1] * 1e6
            if self.control is None or self.t_us - self.control.t_us > loss_us:
                self._ack(command, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
                return
            self._ack(command, mavlink.MAV_RESULT_ACCEPTED)
            if self.mode != MODE_OFFBOARD:
                self._apply_control()
                self._enter(MODE_OFFBOARD)
            return
        mode = {(4, 3): MODE_LOITER, (3, 0): MODE_POSCTL}.get((main, sub))
        if mode is None:
            self._ack(command, mavlink.MAV_RESULT_UNSUPPORTED)
            return
        self._ack(command, mavlink.MAV_RESULT_ACCEPTED)
        if mode != self.mode:
            self._enter(mode)

    def _attitude_target(self, msg) -> None:
        """handle_message_set_attitude_target: an attitude, or body rates (roll and pitch
        rates both given), with the thrust copied only if THROTTLE_IGNORE is clear."""
        mask = msg.type_mask
        attitude = not mask & 128
        rates = not mask & 1 and not mask & 2
        if not (attitude or rates):
            return                                    # no offboard_control_mode published
        thrust = 0.0 if mask & 64 else msg.thrust     # an ignored thrust is zero thrust
        self.record.thrust_ignored += bool(mask & 64)
        kind = "attitude" if attitude else "rates"
        self.record.setpoints[kind] = self.record.setpoints.get(kind, 0) + 1
        self.control = ControlMode(kind, self.t_us)
        if attitude:
            self.pending = {"kind": "attitude", "attitude": quaternion_to_euler(*msg.q), "thrust": thrust}
        else:
            self.pending = {"kind": "rates", "thrust": thrust,
                            "rates": (msg.body_roll_rate, msg.body_pitch_rate,
                                      None if mask & 4 else msg.body_yaw_rate)}
        if self.mode == MODE_OFFBOARD:                # set-points are flown in OFFBOARD only
            self._apply_control()

    def _position_target(self, msg) -> None:
        """handle_message_set_position_target_local_ned (LOCAL_NED; the crude model flies z,
        vz and yaw only, x and y are not modelled)."""
        if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            return
        mask = msg.type_mask
        position = [None if mask & bit else v for bit, v in ((1, msg.x), (2, msg.y), (4, msg.z))]
        velocity = [None if mask & bit else v for bit, v in ((8, msg.vx), (16, msg.vy), (32, msg.vz))]
        if all(v is None for v in position + velocity):
            return                                    # (accelerations are not modelled)
        self.record.setpoints["position"] = self.record.setpoints.get("position", 0) + 1
        self.control = ControlMode("position", self.t_us)
        yaw = self.model.air.state[2].angle_rad if mask & 1024 else msg.yaw
        self.pending = {"kind": "position", "yaw": yaw,
                        "altitude": None if position[2] is None else -position[2],
                        "climb": None if velocity[2] is None else -velocity[2]}
        if self.mode == MODE_OFFBOARD:
            self._apply_control()

    def _apply_control(self) -> None:
        """The last set-point received becomes what OFFBOARD flies (replacing the earlier
        one whole: PX4 never combines set-point messages)."""
        sp = dict(self.pending)
        if sp["kind"] == "position" and sp["altitude"] is None and sp["climb"] is None:
            sp["climb"] = 0.0                         # PX4's failsafe set-point: no vertical speed
        self.offboard = sp
        if sp["kind"] == "attitude":
            roll, pitch, yaw = sp["attitude"]
            self.attitude_sp = {"t_us": self.t_us, "q": euler_to_quaternion(roll, pitch, yaw),
                                "thrust": sp["thrust"]}
        elif sp["kind"] == "rates":
            self.rates_sp = {"t_us": self.t_us, "rates": sp["rates"]}


class _Values(dict):
    """The model's view of the param table: name -> value."""

    def __init__(self, params: dict[str, tuple[int, float]]):
        super().__init__()
        self._params = params

    def __getitem__(self, name: str) -> float:
        return self._params[name][1]
