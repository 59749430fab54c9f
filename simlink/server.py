"""``quad-sim``: the lockstep simulator process (docs/protocol.md), like PX4's simulator_mavlink peer.

Protocol, per physics step k (t_k = k·dt):

1. The simulator binds UDP 127.0.0.1:4560 (+ instance) and waits for the autopilot's
   first MAVLink frame (a HEARTBEAT); it then answers to that source address.
2. It sends one datagram: in the sensor mode (the default), HIL_SENSOR from the sensor
   models and, when a fix is due, HIL_GPS (:mod:`simlink.hil_sensors`; ground truth stays in
   the truth record); or, in the state mode (``--state``, or a scenario with ``sensors:
   false``: the paper's measured state), HIL_STATE_QUATERNION + HIL_SENSOR, both stamped t_k.
3. It waits for HIL_ACTUATOR_CONTROLS with ``time_usec == t_k``, applies it over
   [t_k, t_k+1) and advances. Replies for other times are stale duplicates and are ignored.
4. If no answer arrives within the re-send timeout (wall clock), it re-sends the same
   datagram (the autopilot answers a repeated t_k without stepping twice), so a lost
   datagram never deadlocks. The re-send timer is a wall-clock deadline, so a flood of
   foreign datagrams cannot postpone it.
5. Datagrams from any other address are counted (``foreign_datagrams``) and ignored, except a
   HEARTBEAT from the vehicle's own autopilot (this system's id, component 1) at a new address
   once the peer has been silent for ``PEER_SWITCH_SILENCE_S`` (an autopilot restart): that
   switches the peer. A live autopilot cannot be displaced, nor a silent one by a stranger.

Wall-clock time is used only for those timeouts and for optional real-time pacing
(``--speed-factor``); the physics sees simulated time only.
"""

from __future__ import annotations

import argparse
import functools
import socket
import sys
import time

from simlink.contract.airframe import AIRFRAMES
from simlink.contract.counters import Counters
from simlink.contract.geodesy import Home
from simlink.contract.poller import Poller
from simlink.contract.ports import SIM_PORT_BASE
from simlink.contract.scenario import ScenarioError, load_scenario
from simlink.contract.wire import (
    MAV_MODE_FLAG_SAFETY_ARMED,
    MSG_ID_HEARTBEAT,
    MSG_ID_HIL_ACTUATOR_CONTROLS,
    FrameParser,
    Mavlink2Encoder,
)
from simlink.hil_sensors import SensorFrames
from simlink.px4_server import PEER_TIMEOUT_S, main_px4
from simlink.sim_process import announce_ready, close_and_write
from simlink.simulator import Simulator

RESEND_TIMEOUT_S = 0.05
RESEND_TIMEOUT_MAX_S = 1.0   # back off while no autopilot answers at all
SIM_COMPONENT_ID = 0         # PX4's simulator_mavlink talks to component 0 of its system
AUTOPILOT_COMPONENT_ID = 1   # MAV_COMP_ID_AUTOPILOT1: the only component that may claim the lockstep
PEER_SWITCH_SILENCE_S = 0.5  # a HEARTBEAT from elsewhere takes over only after this much silence


class LockstepCounters(Counters):
    """``foreign_datagrams``: from an address other than the peer (ignored);
    ``refused_peer_claims``: HEARTBEATs from elsewhere while the peer was live."""

    __slots__ = ("datagrams_sent", "resends", "stale_replies", "foreign_frames", "bad_datagrams",
                 "peer_changes", "foreign_datagrams", "refused_peer_claims")


class SimLinkServer:
    """UDP lockstep server around a :class:`Simulator`."""

    def __init__(self, sim: Simulator, bind: tuple[str, int], system_id: int = 1,
                 duration_s: float | None = None, speed_factor: float = 0.0,
                 resend_timeout_s: float = RESEND_TIMEOUT_S, log=None,
                 busy_poll_s: float = 0.0, sensors: bool = False):
        self.sim = sim
        # the sensor mode: HIL_SENSOR from the sensor models and HIL_GPS (None: the state mode)
        self.sensor_frames = SensorFrames(sim) if sensors else None
        self.busy_poll_s = busy_poll_s   # poll this long for the answer before blocking
        self.duration_steps = None if duration_s is None else int(round(duration_s / sim.dt_s))
        self.speed_factor = speed_factor
        self.resend_timeout_s = resend_timeout_s
        self.system_id = system_id
        self.encoder = Mavlink2Encoder(system_id, SIM_COMPONENT_ID)
        self.parser = FrameParser()
        self.counters = LockstepCounters()
        self.peer: tuple[str, int] | None = None
        self.stop_requested = False
        self.log = log or (lambda text: print(f"quad-sim: {text}", file=sys.stderr, flush=True))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self.readiness = Poller([self.sock])
        self.wall_start: float | None = None
        self.wait_s = 0.0     # wall time spent waiting for the autopilot's answers
        self.wall_end: float | None = None

    def close(self) -> None:
        self.readiness.close()
        self.sock.close()

    # -- receiving ---------------------------------------------------------------------
    def _receive(self, timeout_s: float):
        """One datagram's frames and its source, or (None, None) on timeout."""
        if not self.readiness.ready(timeout_s):
            return None, None
        try:
            data, addr = self.sock.recvfrom(65535)
        except OSError:
            return None, None
        frames = self.parser.parse(data)
        if not frames:
            self.counters.bad_datagrams += 1
        return frames, addr

    def wait_for_autopilot(self) -> bool:
        """Block until a HEARTBEAT arrives; its source becomes the peer."""
        while not self.stop_requested:
            frames, addr = self._receive(0.2)
            if frames and any(f.msg_id == MSG_ID_HEARTBEAT for f in frames):
                self.peer = addr
                self.log(f"autopilot connected from {addr[0]}:{addr[1]}")
                return True
        return False

    # -- the lockstep loop -------------------------------------------------------------
    def run(self) -> None:
        if not self.wait_for_autopilot():
            return
        sim = self.sim
        counters = self.counters
        sock = self.sock
        parse = self.parser.parse
        parse_answer = self.parser.parse_actuator_controls
        spin, wait_ready = self.readiness.spin, self.readiness.ready
        perf = time.perf_counter
        measure, encode, step = sim.measure, self.encoder.encode_sim_datagram, sim.step
        background = sim.background
        sensor_datagram = None
        if self.sensor_frames is not None:
            sensor_datagram = functools.partial(self.sensor_frames.datagram, self.encoder)
            sensor_background = functools.partial(self.sensor_frames.background, self.encoder)

            def background(_sim=sim.background, _sensors=sensor_background):
                _sim()
                _sensors()
        self.wall_start = perf()
        peer_heard = self.wall_start     # wall time of the peer's last frame
        pacing = self.speed_factor > 0.0
        end_step = self.duration_steps
        wait_s = 0.0
        while not self.stop_requested:
            if end_step is not None and sim.step_index >= end_step:
                break
            t_us = sim.time_usec
            if pacing:
                due = self.wall_start + sim.time_s / self.speed_factor
                delay = due - perf()
                if delay > 0.0:
                    time.sleep(delay)
            datagram = encode(*measure()) if sensor_datagram is None else sensor_datagram()
            sock.sendto(datagram, self.peer)
            sent_at = perf()
            counters.datagrams_sent += 1
            background()          # the next step's work that needs no answer, meanwhile
            reply = None
            timeout = self.resend_timeout_s
            now = perf()
            resend_at = now + timeout
            spin_end = now + self.busy_poll_s
            while reply is None and not self.stop_requested:
                if spin_end > now:
                    # poll for the answer: a wake-up from a blocking wait costs more than a step
                    spin(spin_end)
                try:
                    data, addr = sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    now = perf()
                    if now >= resend_at:
                        counters.resends += 1
                        sock.sendto(datagram, self.peer)
                        timeout = min(timeout * 2.0, RESEND_TIMEOUT_MAX_S)
                        resend_at = now + timeout
                    wait_ready(max(resend_at - now, 1e-4))
                    now = perf()
                    continue
                except OSError:
                    continue
                if addr != self.peer:
                    counters.foreign_datagrams += 1
                    if self._peer_claim(parse(data), addr, peer_heard):
                        sock.sendto(datagram, self.peer)   # re-send this step to the new peer
                        peer_heard = perf()
                    continue
                answer = parse_answer(data)       # the usual datagram, decoded directly
                if answer is not None:
                    answers = (answer,)
                else:
                    answers = []
                    for frame in parse(data):
                        if frame.msg_id == MSG_ID_HIL_ACTUATOR_CONTROLS and frame.message is not None:
                            answers.append(frame.message)
                        elif frame.msg_id != MSG_ID_HEARTBEAT:
                            counters.foreign_frames += 1
                for answer in answers:
                    peer_heard = perf()
                    if answer.time_usec == t_us:
                        reply = answer
                    else:
                        counters.stale_replies += 1
            if reply is None:
                break
            wait_s += peer_heard - sent_at
            step(reply.controls[:4], bool(reply.mode & MAV_MODE_FLAG_SAFETY_ARMED))
        self.wait_s += wait_s
        self.wall_end = time.perf_counter()

    def _peer_claim(self, frames, addr, peer_heard: float) -> bool:
        """A HEARTBEAT from ``addr`` while the peer is silent: a restarted autopilot, switch.
        Only the vehicle's own autopilot may claim (this system's id, component 1): a ground
        station's or a stranger's HEARTBEAT never takes the lockstep, however long the peer is
        silent (a loaded machine can stall a live autopilot past the silence)."""
        if not any(f.msg_id == MSG_ID_HEARTBEAT and f.system_id == self.system_id
                   and f.component_id == AUTOPILOT_COMPONENT_ID for f in frames):
            return False
        if time.perf_counter() - peer_heard < PEER_SWITCH_SILENCE_S:
            self.counters.refused_peer_claims += 1
            return False
        self.peer = addr
        self.counters.peer_changes += 1
        self.log(f"autopilot now at {addr[0]}:{addr[1]}")
        return True

    def result(self) -> dict:
        wall = (self.wall_end or time.perf_counter()) - (self.wall_start or time.perf_counter())
        sim_s = self.sim.step_index * self.sim.dt_s
        return {
            "scenario": self.sim.scenario.name,
            "seed": self.sim.scenario.seed,
            "dt_s": self.sim.dt_s,
            "steps": self.sim.step_index,
            "sim_time_s": sim_s,
            "wall_time_s": wall,
            "real_time_factor": sim_s / wall if wall > 0 else None,
            "busy_poll_ms": self.busy_poll_s * 1e3,    # 0: it slept in epoll for each answer
            # where a step's wall time goes: the simulator's critical path (answer in ->
            # next frame sent) vs waiting for the answer (the autopilot's work plus both
            # link hops; the simulator's background work for the next step overlaps it)
            "step_wall_us": {
                "simulator": 1e6 * (wall - self.wait_s) / max(self.sim.step_index, 1),
                "waiting_for_autopilot": 1e6 * self.wait_s / max(self.sim.step_index, 1)},
            "flight_sha256": self.sim.flight_sha256(),
            "link": self.counters.as_dict() | {"parser": self.parser.counters()},
            "sensors": self._sensor_report(),
        }

    def _sensor_report(self) -> dict:
        """What the link served: the mode, and in the sensor mode the GPS fixes sent and the
        sensors' biases at the end (the floors no estimator can see through)."""
        frames = self.sensor_frames
        if frames is None:
            return {"mode": "state"}
        return {"mode": "sensors", "gps_fixes": frames.gps_fixes, **frames.truth_biases(),
                "floors": frames.floors()}


def instance_port(base: int, instance: int) -> int:
    return base + instance


def build_arg_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="quad-sim", description="Lockstep quadrotor simulator speaking MAVLink HIL over UDP "
                                     "(our autopilot) or TCP (--px4: PX4's simulator_mavlink).")
    parser.add_argument("--px4", action="store_true",
                        help="serve PX4 SITL's simulator_mavlink on TCP 4560 + instance instead of our "
                             "UDP link (docs/px4_sim.md)")
    parser.add_argument("--scenario", default=None,
                        help="shipped scenario name or YAML file (default: paper-step; with --px4: "
                             "ground-idle)")
    parser.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds to run (default: the scenario's duration)")
    parser.add_argument("--keep-running", action="store_true",
                        help="keep stepping after the scenario's duration until stopped")
    parser.add_argument("-i", "--instance", type=int, default=0,
                        help="instance N: adds N to the port and the system id")
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (loopback)")
    parser.add_argument("--port", type=int, default=None,
                        help=f"UDP port to bind (default {SIM_PORT_BASE} + instance)")
    parser.add_argument("--speed-factor", type=float, default=None,
                        help="pace simulated time at this multiple of real time (0: as fast as "
                             "the lockstep allows; default 0, with --px4 PX4_SIM_SPEED_FACTOR or 1)")
    parser.add_argument("--home", default=None, help="home LAT,LON,ALT (deg, deg, m AMSL)")
    parser.add_argument("--sensors", action="store_true",
                        help="serve the sensor models (HIL_SENSOR, HIL_GPS at 10 Hz): the default, "
                             "this forces it for a scenario with sensors: false (the autopilot's "
                             "SYS_EST_SRC 1; docs/estimation.md)")
    parser.add_argument("--state", action="store_true",
                        help="serve the paper's measured state (HIL_STATE_QUATERNION: truth plus its "
                             "§4.1 noise) instead of the sensor models (the autopilot then needs "
                             "SYS_EST_SRC 0)")
    parser.add_argument("--resend-timeout", type=float, default=RESEND_TIMEOUT_S,
                        help=f"wall seconds without an answer before a frame is re-sent "
                             f"(default {RESEND_TIMEOUT_S:g}; doubles up to {RESEND_TIMEOUT_MAX_S:g})")
    parser.add_argument("--busy-poll-ms", type=float, default=0.0,
                        help="poll for the autopilot's answer this long before sleeping in "
                             "a blocking wait (default 0: always block); trades a core for lockstep speed — "
                             "quad-sitl sets 1 ms for unpaced scripted flights")
    parser.add_argument("--out", default=None, help="folder for trajectory.npz and sim_result.json")
    px4 = parser.add_argument_group("--px4 only")
    px4.add_argument("--airframe", choices=sorted(AIRFRAMES), default="iris",
                     help="the vehicle PX4 flies (default iris: PX4's none_iris, 10016)")
    px4.add_argument("--dt", type=float, default=None,
                     help="physics step in s, a divisor of PX4's 4 ms lockstep period (default: the "
                          "scenario's dt_s, 1 ms for the shipped ones); 0.004 steps once per lockstep "
                          "step, as Gazebo classic's PX4 worlds do, and runs faster (docs/px4_sim.md)")
    px4.add_argument("--peer-timeout", type=float, default=PEER_TIMEOUT_S,
                     help=f"wall seconds without a byte from PX4 before its connection is dropped "
                          f"(default {PEER_TIMEOUT_S:g})")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_arg_parser().parse_args(argv)
    if args.instance < 0 or args.instance > 200:
        print("quad-sim: --instance must be in [0, 200]", file=sys.stderr)
        return 2
    if not 0.0 < args.resend_timeout <= RESEND_TIMEOUT_MAX_S:
        print(f"quad-sim: --resend-timeout must be in (0, {RESEND_TIMEOUT_MAX_S:g}]", file=sys.stderr)
        return 2
    if args.scenario is None:
        args.scenario = "ground-idle" if args.px4 else "paper-step"
    try:
        scenario = load_scenario(args.scenario, seed=args.seed)
        home = Home.parse(args.home) if args.home else Home()
    except (ScenarioError, ValueError) as exc:
        print(f"quad-sim: {exc}", file=sys.stderr)
        return 2
    if args.px4:
        return main_px4(args, scenario, home, AIRFRAMES[args.airframe])
    if args.state and args.sensors:
        print("quad-sim: --state and --sensors exclude each other", file=sys.stderr)
        return 2
    if args.speed_factor is None:
        args.speed_factor = 0.0
    duration = args.duration if args.duration is not None else scenario.duration_s
    record_steps = int(round(duration / scenario.dt_s))
    sim = Simulator(scenario, home=home, record_steps=record_steps)
    port = args.port if args.port is not None else instance_port(SIM_PORT_BASE, args.instance)
    try:
        server = SimLinkServer(sim, (args.host, port), system_id=1 + args.instance,
                               duration_s=None if args.keep_running else duration,
                               speed_factor=args.speed_factor,
                               resend_timeout_s=args.resend_timeout,
                               busy_poll_s=args.busy_poll_ms * 1e-3,
                               sensors=args.sensors or (scenario.sensors and not args.state))
    except OSError as exc:
        print(f"quad-sim: cannot bind {args.host}:{port}: {exc}", file=sys.stderr)
        return 1

    announce_ready(server)
    server.log(f"listening on {server.address[0]}:{server.address[1]}, scenario "
               f"{scenario.name}, seed {scenario.seed}, {duration:g} s at dt {scenario.dt_s:g} s, "
               f"{'sensor' if server.sensor_frames is not None else 'state'} mode")
    try:
        server.run()
    finally:
        close_and_write(server, args.out, sim.record)
    c = server.counters
    server.log(f"done: {sim.step_index} steps, {c.resends} re-sends, {c.stale_replies} stale "
               f"replies, {c.foreign_datagrams} foreign datagrams ignored")
    return 0


if __name__ == "__main__":
    sys.exit(main())
