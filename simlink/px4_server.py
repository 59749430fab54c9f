"""``quad-sim --px4``: the simulator PX4's ``simulator_mavlink`` connects to (docs/px4_sim.md).

PX4's side of the contract (PX4 ``src/modules/simulation/simulator_mavlink``, and what
``px4_simlink.tlog`` shows a real PX4 v1.16 doing):

* PX4 is the TCP client: it connects to 127.0.0.1:4560 + instance (``PX4_SIM_HOSTNAME`` for
  another host), retrying until a simulator accepts, as it does with Gazebo's plugin.
* On connect it sends COMMAND_LONG SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, 5000 µs) (it
  logs the simulator's ground truth) and one HEARTBEAT, "to initiate the simulator to start
  sending sensor data". This server waits for that HEARTBEAT, then steps.
* Every HIL_SENSOR (id 0) sets PX4's clock to its ``time_usec``; PX4 runs its modules up to
  that time and answers with HIL_ACTUATOR_CONTROLS stamped with the same time (``flags`` 1 =
  lockstep, ``mode`` 128 = armed | 1). It does not answer its first few sensor messages while
  it boots (15 in the capture).

So the server, per connection: waits for the HEARTBEAT; then, until PX4's first
HIL_ACTUATOR_CONTROLS, steps with the motors off paced at real time (× the speed factor if one
is set; PX4 is booting); from the first answer on, in lockstep: it advances one 4 ms step only
when the answer for the last HIL_SENSOR's ``time_usec`` has arrived, holding PX4's motor outputs
over the step, paced at real time × ``speed_factor`` (0: free-running, as fast as the lockstep
allows). HIL_GPS goes out at 10 Hz, HIL_STATE_QUATERNION (ground truth) at the interval PX4
asked for, HEARTBEAT every simulated second. Between connections the simulation is paused; a
new PX4 (a restart) continues the same flight at the same time.

Bad input is logged, never fatal: a client that sends nothing for ``peer_timeout_s`` (wall
clock), or never sends its HEARTBEAT, is dropped; garbage, truncated and corrupted frames are
skipped and counted; other message types are ignored (logged once per id); a second client
while one is served gets a STATUSTEXT saying so and is closed. Wall-clock time is used only
for those timeouts and for pacing; the vehicle sees simulated time only.
"""

from __future__ import annotations

import math
import os
import select
import socket
import struct
import sys
import time
from dataclasses import replace

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from simlink.contract.counters import Counters
from simlink.contract.ports import SIM_PORT_BASE
from simlink.contract.wire import (
    MAV_MODE_FLAG_SAFETY_ARMED,
    MSG_ID_HEARTBEAT,
    MSG_ID_HIL_ACTUATOR_CONTROLS,
    MSG_ID_HIL_STATE_QUATERNION,
    HilSensor,
    HilStateQuaternion,
    Mavlink2Encoder,
)
from simlink.mavlink_stream import StreamFramer
from simlink.px4_vehicle import HIL_PERIOD_US, Px4Vehicle
from simlink.sensors import GpsFix
from simlink.sim_process import announce_ready, close_and_write
from simlink.simulator import RECORD_COLUMNS

PEER_TIMEOUT_S = 10.0            # wall seconds of silence after which a client is dropped
PX4_RECORD_S = 600.0             # truth record kept without --duration (simulated seconds)
SIM_COMPONENT_ID = 0             # as our UDP link (simlink.server)
MSG_ID_COMMAND_LONG = 76
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_SEVERITY_ERROR = 3
MAV_TYPE_GENERIC, MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE = 0, 8, 4
HEARTBEAT_PERIOD_US = 1_000_000
LATE_BOOT_WIRE_US = 2_000_000    # PX4's commander reports health only from its clock's 2 s on
RECV_BYTES = 65536
ZERO_CONTROLS = (0.0,) * 16


class Disconnected(Exception):
    """The client closed the connection, reset it, or went silent."""


class Px4LinkCounters(Counters):
    """``warmup_steps``: steps before PX4's first answer (motors off); ``ignored_frames``: the
    frames of each other message type PX4 sent, by name."""

    __slots__ = ("connections", "refused_clients", "disconnects", "silent_drops", "hil_sensor_sent",
                 "hil_gps_sent", "ground_truth_sent", "heartbeats_sent", "answers", "stale_answers",
                 "warmup_steps", "lockstep_steps", "ignored_frames")

    def __init__(self, **counts) -> None:
        super().__init__(**{"ignored_frames": {}, **counts})


class Px4LinkEncoder:
    """The frames this link sends, on one sequence counter: the fast codec for the per-step
    messages, pymavlink's generated ``MAVLink`` class for the rest."""

    def __init__(self, system_id: int, component_id: int = SIM_COMPONENT_ID):
        self.fast = Mavlink2Encoder(system_id, component_id)
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)

    def hil_sensor(self, msg: HilSensor) -> bytes:
        return self.fast.encode_hil_sensor(msg)

    def hil_state_quaternion(self, msg: HilStateQuaternion) -> bytes:
        return self.fast.encode_hil_state_quaternion(msg)

    def _pack(self, message) -> bytes:
        return self.fast.pack_pymavlink(message, self.mav)

    def hil_gps(self, fix: GpsFix) -> bytes:
        return self._pack(self.mav.hil_gps_encode(*fix))

    def heartbeat(self) -> bytes:
        return self._pack(self.mav.heartbeat_encode(MAV_TYPE_GENERIC, MAV_AUTOPILOT_INVALID, 0, 0,
                                                    MAV_STATE_ACTIVE))

    def statustext(self, severity: int, text: str) -> bytes:
        return self._pack(self.mav.statustext_encode(severity, text.encode()[:50]))


class Px4SimServer:
    """TCP lockstep server around a :class:`Px4Vehicle` (module docstring)."""

    def __init__(self, vehicle: Px4Vehicle, bind: tuple[str, int], system_id: int = 1,
                 speed_factor: float = 1.0, duration_s: float | None = None,
                 peer_timeout_s: float = PEER_TIMEOUT_S, log=None):
        self.vehicle = vehicle
        self.speed_factor = speed_factor
        self.duration_s = duration_s
        self.peer_timeout_s = peer_timeout_s
        self.encoder = Px4LinkEncoder(system_id)
        self.framer = StreamFramer()
        self.counters = Px4LinkCounters()
        self.log = log or (lambda text: print(f"quad-sim: {text}", file=sys.stderr, flush=True))
        self.stop_requested = False
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(bind)
        self.listener.listen(4)
        self.listener.setblocking(False)
        self.address = self.listener.getsockname()
        self._mav_decoder = mavlink2.MAVLink(None)
        self._conn: socket.socket | None = None
        self._peer = ""
        self._poller = None
        self._last_heard = 0.0
        self._heartbeat_seen = False
        self._answers: list = []
        self._answered = False           # PX4 answered on this connection: lockstep
        self._ground_truth_interval_us = 0
        self._next_ground_truth_us = 0
        self._pending_truth: bytes | None = None     # the last step's HIL_STATE_QUATERNION
        self._next_heartbeat_us = 0
        self._last_discard_log = -math.inf
        self._discarded_logged = 0
        self.lockstep_wall_s = 0.0
        self.lockstep_sim_s = 0.0
        self.lockstep_cpu_s = 0.0        # this process's CPU time in lockstep (the link's own cost)

    # -- life cycle -----------------------------------------------------------------------
    def finished(self) -> bool:
        return self.duration_s is not None and self.vehicle.sim_time_s >= self.duration_s - 1e-9

    def close(self) -> None:
        self._drop()
        self.listener.close()

    def run(self) -> None:
        """Serve one client after another until stopped or the duration is simulated."""
        poller = select.poll()
        poller.register(self.listener.fileno(), select.POLLIN)
        while not self.stop_requested and not self.finished():
            if not poller.poll(200):
                continue
            try:
                conn, addr = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                continue
            except OSError as exc:
                self.log(f"accept failed: {exc}")
                continue
            self._start(conn, addr)
            try:
                self._serve()
            except Disconnected as exc:
                self.counters.disconnects += 1
                self.log(f"{exc}; waiting for PX4 to connect again (the flight continues at "
                         f"t = {self.vehicle.sim_time_s:.3f} s)")
            finally:
                self._drop()

    def _start(self, conn: socket.socket, addr) -> None:
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._conn, self._peer = conn, f"{addr[0]}:{addr[1]}"
        self._poller = select.poll()
        self._poller.register(conn.fileno(), select.POLLIN)
        self._poller.register(self.listener.fileno(), select.POLLIN)
        self.framer.reset()
        self._heartbeat_seen = False
        self._answers = []
        self._answered = False
        self._ground_truth_interval_us = 0
        self._pending_truth = None
        self._last_heard = time.monotonic()
        self.counters.connections += 1
        self.log(f"PX4 connected from {self._peer}")
        if self.vehicle.time_usec > LATE_BOOT_WIRE_US:
            self.log(f"a PX4 that boots now starts its clock at {self.vehicle.time_usec * 1e-6:.3f} s, the "
                     f"flight's, not near 0: it holds its health reports back only for its clock's first 2 s, "
                     f"so it shows its boot-time failures (e.g. 'Preflight Fail: system power unavailable') "
                     f"at once; restart quad-sim with PX4 for a clean boot")

    def _drop(self) -> None:
        if self._conn is None:
            return
        if self.framer.pending:
            self.log(f"dropped {self.framer.pending} bytes of an incomplete frame from {self._peer}")
            self.framer.reset()
        try:
            self._conn.close()
        except OSError:
            pass
        self._conn = None
        self._poller = None

    # -- receiving ------------------------------------------------------------------------
    def _wait(self, timeout_s: float, silence_allowed: bool = False) -> None:
        """Wait up to ``timeout_s`` for the client's bytes (handled as they come) or a second
        client (refused); raises :class:`Disconnected`, also after ``peer_timeout_s`` of the
        client's silence unless ``silence_allowed``."""
        events = self._poller.poll(max(0.0, timeout_s) * 1000.0)
        listener = self.listener.fileno()
        if len(events) == 1 and events[0][0] != listener:
            self._receive()                      # the usual wake-up: PX4's answer
        else:
            # the client's bytes first: if it has just closed, a new client is not a second one
            for fd, _ in sorted(events, key=lambda event: event[0] == listener):
                if fd == listener:
                    self._refuse_second_client()
                else:
                    self._receive()
        if not silence_allowed and time.monotonic() - self._last_heard > self.peer_timeout_s:
            self.counters.silent_drops += 1
            raise Disconnected(f"PX4 at {self._peer} sent nothing for {self.peer_timeout_s:g} s "
                               f"(wall clock): dropping the connection")

    def _receive(self) -> None:
        try:
            data = self._conn.recv(RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            raise Disconnected(f"PX4 at {self._peer}: {exc}") from None
        if not data:
            raise Disconnected(f"PX4 at {self._peer} closed the connection")
        self._last_heard = time.monotonic()
        discarded = self.framer.counters.bytes_discarded
        for frame in self.framer.feed(data):
            self._handle(frame)
        if self.framer.counters.bytes_discarded != discarded:
            self._log_discarded()

    def _handle(self, frame) -> None:
        msg_id = frame.msg_id
        if frame.mavlink_version == 1:
            self._ignore(f"MAVLink 1 frame (id {msg_id})")
        elif msg_id == MSG_ID_HIL_ACTUATOR_CONTROLS:
            self._answers.append(frame.message)
        elif msg_id == MSG_ID_HEARTBEAT:
            if not self._heartbeat_seen:
                self._heartbeat_seen = True
                self.log(f"HEARTBEAT from {self._peer} (system {frame.system_id})")
        elif msg_id == MSG_ID_COMMAND_LONG:
            self._command(frame)
        else:
            self._ignore(self._name(frame))

    def _name(self, frame) -> str:
        try:
            return self._mav_decoder.decode(bytearray(frame.raw)).get_type()
        except Exception:    # pymavlink raises its own and struct errors on odd payloads
            return f"id {frame.msg_id}"

    def _command(self, frame) -> None:
        try:
            cmd = self._mav_decoder.decode(bytearray(frame.raw))
        except Exception:
            self._ignore("undecodable COMMAND_LONG")
            return
        if cmd.command == MAV_CMD_SET_MESSAGE_INTERVAL and cmd.param1 == MSG_ID_HIL_STATE_QUATERNION:
            interval = cmd.param2               # µs; 0: the default (every step); -1: off
            if not interval >= 0 or not math.isfinite(interval):
                self._ground_truth_interval_us = 0
            else:
                self._ground_truth_interval_us = max(int(interval), self.vehicle.hil_period_us)
            self._next_ground_truth_us = 0
            self.log(f"ground truth (HIL_STATE_QUATERNION) every {self._ground_truth_interval_us} µs, "
                     f"as {self._peer} asked" if self._ground_truth_interval_us else
                     "ground truth (HIL_STATE_QUATERNION) off, as asked")
        else:
            self._ignore(f"COMMAND_LONG {cmd.command}")

    def _ignore(self, what: str) -> None:
        ignored = self.counters.ignored_frames
        if what not in ignored:
            self.log(f"ignoring {what} from {self._peer} (not part of PX4's simulator link)")
        ignored[what] = ignored.get(what, 0) + 1

    def _log_discarded(self) -> None:
        now = time.monotonic()
        c = self.framer.counters
        if now - self._last_discard_log >= 1.0:
            self._last_discard_log = now
            self.log(f"skipped {c.bytes_discarded - self._discarded_logged} bytes from {self._peer} "
                     f"that are no valid MAVLink frame ({c.bad_candidates} corrupt frames so far)")
            self._discarded_logged = c.bytes_discarded

    def _refuse_second_client(self) -> None:
        try:
            if self._conn.recv(1, socket.MSG_PEEK) == b"":
                raise Disconnected(f"PX4 at {self._peer} closed the connection")
        except (BlockingIOError, InterruptedError):
            pass                                 # alive, nothing to read
        except OSError as exc:
            raise Disconnected(f"PX4 at {self._peer}: {exc}") from None
        try:
            conn, addr = self.listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return
        self.counters.refused_clients += 1
        self.log(f"refused a second client from {addr[0]}:{addr[1]}: already serving PX4 at {self._peer}")
        try:
            conn.settimeout(0.1)
            conn.sendall(self.encoder.statustext(
                MAV_SEVERITY_ERROR, f"quad-sim busy: serving {self._peer}"))
            conn.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        finally:
            conn.close()

    # -- sending --------------------------------------------------------------------------
    def _send(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                sent = self._conn.send(view)
            except (BlockingIOError, InterruptedError):
                sent = 0
            except OSError as exc:
                raise Disconnected(f"PX4 at {self._peer}: {exc}") from None
            view = view[sent:]
            if view:
                out = select.poll()
                out.register(self._conn.fileno(), select.POLLOUT)
                if not out.poll(self.peer_timeout_s * 1000.0):
                    self.counters.silent_drops += 1
                    raise Disconnected(f"PX4 at {self._peer} read nothing for {self.peer_timeout_s:g} s")

    def _send_step(self) -> None:
        """The messages of the current time: HIL_SENSOR, and what is due of the rest; the
        ground truth of the last step (:meth:`_prepare_truth`) goes out first."""
        vehicle, enc, c = self.vehicle, self.encoder, self.counters
        t = vehicle.time_usec
        parts = []
        if self._pending_truth is not None:
            parts.append(self._pending_truth)
            self._pending_truth = None
            c.ground_truth_sent += 1
        if t >= self._next_heartbeat_us:
            parts.append(enc.heartbeat())
            c.heartbeats_sent += 1
            self._next_heartbeat_us = (t // HEARTBEAT_PERIOD_US + 1) * HEARTBEAT_PERIOD_US
        fix = vehicle.gps_fix()
        if fix is not None:
            parts.append(enc.hil_gps(fix))
            c.hil_gps_sent += 1
        # HIL_SENSOR last: PX4 steps its clock on it, so the rest of the step is there first
        parts.append(enc.hil_sensor(vehicle.hil_sensor()))
        c.hil_sensor_sent += 1
        self._send(b"".join(parts))

    def _prepare_truth(self) -> None:
        """The ground truth of the current time, if due, encoded while PX4 computes and sent
        with the next step's messages. PX4 stamps HIL_STATE_QUATERNION with its clock when it
        arrives (``hrt_absolute_time()`` in ``simulator_mavlink``): before the next HIL_SENSOR
        its clock is this step's time, the state's own; sent before this step's HIL_SENSOR it
        read the step before's. It only feeds PX4's ground-truth topics (the log), so it need
        not wait on the lockstep's critical path."""
        interval = self._ground_truth_interval_us
        t = self.vehicle.time_usec
        if interval and t >= self._next_ground_truth_us:
            self._pending_truth = self.encoder.hil_state_quaternion(self.vehicle.ground_truth())
            self._next_ground_truth_us = (t // interval + 1) * interval

    # -- the lockstep loop ----------------------------------------------------------------
    def _serve(self) -> None:
        deadline = time.monotonic() + self.peer_timeout_s
        while not self._heartbeat_seen:
            if self.stop_requested:
                return
            if time.monotonic() > deadline:
                raise Disconnected(f"no HEARTBEAT from {self._peer} in {self.peer_timeout_s:g} s: "
                                   f"not PX4's simulator_mavlink?")
            self._wait(min(0.2, deadline - time.monotonic()), silence_allowed=True)
        self._next_heartbeat_us = 0
        self._step_until_stopped()

    def _step_until_stopped(self) -> None:
        """Warm-up, then lockstep (module docstring), until stopped, done or disconnected."""
        vehicle, c = self.vehicle, self.counters
        controls, armed = ZERO_CONTROLS, False
        lockstep = False
        warmup_factor = self.speed_factor if self.speed_factor > 0.0 else 1.0
        origin_wall, origin_sim = time.monotonic(), vehicle.sim_time_s
        origin_cpu = time.process_time()
        try:
            while not self.stop_requested and not self.finished():
                vehicle.advance(controls, armed)
                stamp = vehicle.time_usec
                factor = self.speed_factor if lockstep else warmup_factor
                if factor > 0.0:
                    delay = origin_wall + (vehicle.sim_time_s - origin_sim) / factor - time.monotonic()
                    if delay > 0.0:
                        time.sleep(delay)
                self._send_step()
                vehicle.prepare()
                self._prepare_truth()
                if lockstep:
                    c.lockstep_steps += 1
                    answer = self._answer_for(stamp, None)
                else:
                    c.warmup_steps += 1
                    next_due = origin_wall + (vehicle.sim_time_s + vehicle.hil_period_us * 1e-6
                                              - origin_sim) / factor
                    answer = self._answer_for(stamp, next_due)
                    if self._answered:
                        lockstep = True
                        origin_wall, origin_sim = time.monotonic(), vehicle.sim_time_s
                        origin_cpu = time.process_time()
                        self.log(f"lockstep with PX4 from t = {vehicle.sim_time_s:.3f} s (after "
                                 f"{c.warmup_steps} steps with the motors off while it started)")
                        if answer is None:
                            answer = self._answer_for(stamp, None)
                if answer is None:            # warm-up without an answer, or stopped
                    controls, armed = ZERO_CONTROLS, False
                else:
                    controls = answer.controls
                    armed = bool(answer.mode & MAV_MODE_FLAG_SAFETY_ARMED)
        finally:
            if lockstep:
                self.lockstep_wall_s += time.monotonic() - origin_wall
                self.lockstep_sim_s += vehicle.sim_time_s - origin_sim
                self.lockstep_cpu_s += time.process_time() - origin_cpu

    def _answer_for(self, stamp: int, until: float | None):
        """PX4's HIL_ACTUATOR_CONTROLS for ``stamp``: waits for it (``until`` None), or, in the
        warm-up, until the wall time ``until`` or PX4's first answer of any time (None if that
        was not the one). Answers for other times are stale. None if stopped."""
        while True:
            answers, self._answers = self._answers, []
            for i, answer in enumerate(answers):
                self._answered = True
                if answer.time_usec == stamp:
                    self.counters.answers += 1
                    self.counters.stale_answers += len(answers) - i - 1
                    return answer
                self.counters.stale_answers += 1
            if self.stop_requested:
                return None
            if until is None:
                self._wait(0.2)
                continue
            remaining = until - time.monotonic()
            if remaining <= 0.0 or self._answered:
                return None
            self._wait(min(remaining, 0.2))

    # -- results --------------------------------------------------------------------------
    def result(self) -> dict:
        v = self.vehicle
        record = v.record
        return {
            "link": "px4",
            "scenario": v.scenario.name,
            "seed": v.scenario.seed,
            "dt_s": v.sim.dt_s,
            "lockstep_period_us": v.hil_period_us,
            "steps": v.sim.step_index,
            "sim_time_s": v.sim_time_s,
            "lockstep_sim_time_s": self.lockstep_sim_s,
            "lockstep_wall_time_s": self.lockstep_wall_s,
            "real_time_factor": self.lockstep_sim_s / self.lockstep_wall_s if self.lockstep_wall_s > 0 else None,
            "lockstep_cpu_time_s": self.lockstep_cpu_s,
            "cpu_us_per_lockstep_step": (1e6 * self.lockstep_cpu_s / self.counters.lockstep_steps
                                         if self.counters.lockstep_steps else None),
            "flight_sha256": v.flight_sha256(),
            "truth": truth_summary(record, v.sim.dt_s),
            "px4_link": self.counters.as_dict() | {"stream": self.framer.counters.as_dict()},
        }


def truth_summary(record: np.ndarray, dt_s: float) -> dict:
    """A few numbers of the truth record (the X body, simlink.quad_x) to read a PX4 flight by."""
    if len(record) == 0:
        return {}
    col = {name: i for i, name in enumerate(RECORD_COLUMNS)}
    altitude = -record[:, col["down_m"]]
    horizontal = np.hypot(record[:, col["north_m"]], record[:, col["east_m"]])
    tilt = np.degrees(np.arccos(np.clip(np.cos(record[:, col["roll_rad"]]) * np.cos(record[:, col["pitch_rad"]]),
                                        -1.0, 1.0)))
    return {"max_altitude_m": float(altitude.max()), "max_horizontal_distance_m": float(horizontal.max()),
            "max_tilt_deg": float(tilt.max()), "armed_s": float(record[:, col["armed"]].sum() * dt_s),
            "final_position_ned_m": [float(v) for v in record[-1, col["north_m"]:col["down_m"] + 1]]}


def main_px4(args, scenario, home, airframe) -> int:
    """``quad-sim --px4`` (the arguments of :func:`simlink.server.build_arg_parser`)."""
    speed = args.speed_factor
    if speed is None:
        env = os.environ.get("PX4_SIM_SPEED_FACTOR")
        try:
            speed = float(env) if env else 1.0
        except ValueError:
            print(f"quad-sim: PX4_SIM_SPEED_FACTOR={env!r} is not a number", file=sys.stderr)
            return 2
    if not (speed >= 0.0 and math.isfinite(speed)):
        print("quad-sim: --speed-factor must be >= 0", file=sys.stderr)
        return 2
    if not args.peer_timeout > 0.0:
        print("quad-sim: --peer-timeout must be > 0", file=sys.stderr)
        return 2
    if args.dt is not None:
        if not 1e-4 <= args.dt <= HIL_PERIOD_US * 1e-6:
            print(f"quad-sim: --dt must be in [0.0001, {HIL_PERIOD_US * 1e-6:g}] s", file=sys.stderr)
            return 2
        scenario = replace(scenario, dt_s=args.dt)
    record_s = args.duration if args.duration is not None else PX4_RECORD_S
    try:
        vehicle = Px4Vehicle(scenario, airframe=airframe, home=home,
                             record_steps=int(round(record_s / scenario.dt_s)))
    except ValueError as exc:
        print(f"quad-sim: {exc}", file=sys.stderr)
        return 2
    port = args.port if args.port is not None else SIM_PORT_BASE + args.instance
    try:
        server = Px4SimServer(vehicle, (args.host, port), system_id=1 + args.instance, speed_factor=speed,
                              duration_s=args.duration, peer_timeout_s=args.peer_timeout)
    except OSError as exc:
        print(f"quad-sim: cannot listen on TCP {args.host}:{port}: {exc}", file=sys.stderr)
        return 1

    announce_ready(server)
    pace = "free-running" if speed == 0.0 else f"paced at {speed:g}x real time"
    until = f"{args.duration:g} s" if args.duration is not None else "until stopped"
    server.log(f"PX4 simulator link on TCP {server.address[0]}:{server.address[1]}, scenario {scenario.name}, "
               f"seed {scenario.seed}, {pace}, {until}; start PX4 SITL with airframe 10016 (none_iris)")
    code = 0
    try:
        server.run()
    except (ArithmeticError, ValueError, struct.error) as exc:
        # a state no message can carry (a fly-away past every field's range): say so, keep the record
        server.log(f"stopped at t = {vehicle.sim_time_s:.3f} s: the simulation left what the messages "
                   f"can carry ({type(exc).__name__}: {exc})")
        code = 1
    finally:
        close_and_write(server, args.out, vehicle.record)
    c = server.counters
    server.log(f"done: t = {vehicle.sim_time_s:.3f} s, {c.lockstep_steps} lockstep steps, {c.connections} "
               f"connections, {c.refused_clients} refused, {c.stale_answers} stale answers")
    return code
