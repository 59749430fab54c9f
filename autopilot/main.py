"""``quad-autopilot``: the flight-stack process (docs/architecture.md, docs/protocol.md, docs/model.md).

One thread, one readiness loop (epoll/poll, :mod:`simlink.contract.poller`): the sim link is served
first on every wake-up (it is the lockstep's critical path), and each frame is answered before
its bookkeeping is done; link supervision (heartbeats, stall detection) runs on the wall clock,
which never reaches the controllers.
"""

from __future__ import annotations

import argparse
import platform
import signal
import sys
import time
from pathlib import Path

import numpy as np

from autopilot.logger.flight_log import FlightLogger
from autopilot.logger.log_directory import LogDirectory
from autopilot.mavlink.commands import FLIGHT_SW_VERSION, MIDDLEWARE_SW_VERSION
from autopilot.mavlink.endpoint import MavlinkEndpoint
from autopilot.mavlink.gcs_link import GroundLinks
from autopilot.mavlink.signing import SigningKeyError, load_key
from autopilot.mavlink.simlink_client import SimLinkClient
from autopilot.mavlink.tlog import TelemetryLog
from autopilot.vehicle import mission as missions
from autopilot.vehicle.flight_stack import ESTIMATE_LOG_COLUMNS, LOG_COLUMNS, FlightStack
from params.schema import ParamError, ParamSchema
from params.store import ParamStore, load_file, save_atomic
from simlink.contract.atomic_io import discard_interrupted_writes, write_json_atomic
from simlink.contract.geodesy import Home
from simlink.contract.poller import Poller
from simlink.contract.ports import API_BIND_PORT, API_REMOTE_PORT, GCS_BIND_PORT, GCS_REMOTE_PORT, SIM_PORT_BASE
from simlink.contract.px4 import SEV_ERROR
from simlink.contract.scenario import ScenarioError, load_scenario

MAV_SEVERITY_NAMES = ("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE", "INFO",
                      "DEBUG")


def build_arg_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="quad-autopilot",
        description="Quadrotor flight stack: PID cascade (SMESC-tunable) on a lockstep MAVLink sim link.")
    parser.add_argument("--scenario", default=None,
                        help="fly this scenario's set-point schedule (shipped name or YAML file); "
                             "without it the vehicle waits on the ground, disarmed")
    parser.add_argument("--params", default=None,
                        help="QGroundControl .params file overriding the declared defaults")
    parser.add_argument("-i", "--instance", type=int, default=0,
                        help="instance N: adds N to every port and to the system id")
    parser.add_argument("--sim-host", default="127.0.0.1", help="simulator address (loopback)")
    parser.add_argument("--sim-port", type=int, default=None,
                        help=f"simulator UDP port (default {SIM_PORT_BASE} + instance)")
    parser.add_argument("--home", default=None, help="home LAT,LON,ALT (deg, deg, m AMSL)")
    parser.add_argument("--out", default=None,
                        help="folder for the flight logs: flight.ulg (ULog), flight.tlog, "
                             "autopilot_log.npz; earlier runs' ULogs move to OUT/log/")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="set a param at start-up, after --param-file and --params "
                             "(repeatable), like `param set` in PX4's start-up scripts")
    parser.add_argument("--param-file", default=None,
                        help="persistent params (QGC format): loaded at start if present, "
                             "rewritten atomically after every accepted PARAM_SET")
    parser.add_argument("--mission-file", default=None,
                        help="persistent missions, fences and rally points (JSON; default: "
                             "missions.json beside --param-file): loaded at start, rewritten "
                             "atomically after every accepted upload or clear")
    parser.add_argument("--busy-poll-ms", type=float, default=0.0,
                        help="poll the sim link this long for the next frame before sleeping in "
                             "a blocking wait (default 0: always block); trades a core for lockstep speed — "
                             "quad-sitl sets 1 ms for unpaced scripted flights")
    parser.add_argument("--signing-key", default=None,
                        help="MAVLink 2 signing key file (32 raw bytes or 64 hex chars): "
                             "unsigned/wrongly signed/replayed messages are then dropped "
                             "(HEARTBEAT excepted); SETUP_SIGNING key rotations are saved to it")
    parser.add_argument("--gcs-port", type=int, default=None,
                        help=f"GCS link bind port (default {GCS_BIND_PORT} + instance; 0 = any)")
    parser.add_argument("--gcs-remote-port", type=int, default=GCS_REMOTE_PORT,
                        help=f"GCS link default destination on 127.0.0.1 (default {GCS_REMOTE_PORT})")
    parser.add_argument("--api-port", type=int, default=None,
                        help=f"API link bind port (default {API_BIND_PORT} + instance; 0 = any)")
    parser.add_argument("--api-remote-port", type=int, default=None,
                        help=f"API link default destination (default {API_REMOTE_PORT} + instance)")
    return parser


class Autopilot:
    """The process: param store, flight stack and links, driven by :meth:`run`."""

    def __init__(self, stack: FlightStack, sim_link: SimLinkClient, links: GroundLinks,
                 busy_poll_s: float = 0.0):
        self.busy_poll_s = busy_poll_s
        self.stack = stack
        self.sim_link = sim_link
        self.links = links
        self.stop_requested = False

    def _drain_events(self) -> None:
        for event in self.stack.events:
            name = MAV_SEVERITY_NAMES[min(max(event.severity, 0), 7)]
            print(f"quad-autopilot: [{name}] {event.text}", file=sys.stderr, flush=True)
            self.links.statustext(event.severity, event.text)
        self.stack.events.clear()

    def run(self) -> None:
        sim_sock = self.sim_link.sock
        sim_fd = sim_sock.fileno()
        on_sim = self.sim_link.on_readable
        endpoints = {e.sock.fileno(): e for e in self.links.endpoints}
        readiness = Poller([sim_sock, *(e.sock for e in self.links.endpoints)])
        spin, wait_ready = readiness.spin, readiness.ready
        monotonic = time.monotonic
        last_idle = 0.0
        perf = time.perf_counter
        spin_s = self.busy_poll_s
        active = self.sim_link.active
        try:
            while not self.stop_requested:
                ready = None
                if spin_s > 0.0 and active():
                    # lockstep at full speed: wait for the next datagram by polling for up to
                    # spin_s (a wake-up from a blocking wait costs more than a whole step)
                    ready = spin(perf() + spin_s)
                if not ready:
                    ready = wait_ready(0.02)
                now = monotonic()
                if sim_fd in ready:
                    on_sim()              # the lockstep's critical path first
                for fd in ready:
                    if fd != sim_fd:
                        self.links.poll(endpoints[fd], now)
                if now - last_idle >= 0.01 or not ready:
                    last_idle = now
                    self.sim_link.on_idle(now)
                    if self.stack.events:
                        self._drain_events()
                    self.links.on_idle(now)
        finally:
            readiness.close()
        self._drain_events()


def log_info(system_id: int) -> list[tuple[str, object, str | None]]:
    """The ULog's info messages: the PX4 whose behaviour the vehicle mirrors (as
    AUTOPILOT_VERSION says it), this project's version as ver_sw, and the platform."""
    ours = MIDDLEWARE_SW_VERSION
    return [("sys_name", "PX4", None), ("ver_hw", "PX4_SITL", None),
            ("ver_sw", f"smesc-ap-{ours >> 24}.{ours >> 16 & 0xFF}.{ours >> 8 & 0xFF}", None),
            ("ver_sw_release", FLIGHT_SW_VERSION, "uint32_t"),
            ("sys_os_name", platform.system(), None), ("sys_toolchain", "CPython", None),
            ("sys_toolchain_ver", platform.python_version(), None),
            ("sys_uuid", f"smesc-sitl-sys{system_id}", None),
            ("ver_data_format", 2, "uint32_t"), ("time_ref_utc", 0, "int32_t")]


def main(argv: list[str] | None = None) -> int:
    args = build_arg_parser().parse_args(argv)
    if not 0 <= args.instance <= 200:
        print("quad-autopilot: --instance must be in [0, 200]", file=sys.stderr)
        return 2
    try:
        scenario = load_scenario(args.scenario) if args.scenario else None
        home = Home.parse(args.home) if args.home else Home()
        signing_key = load_key(args.signing_key) if args.signing_key else None
        store = ParamStore(ParamSchema.load())
        if args.param_file:
            discard_interrupted_writes(args.param_file)    # left by a kill mid-save
        if args.param_file and Path(args.param_file).is_file():
            load_file(store, args.param_file)
        if args.params:
            load_file(store, args.params)
        for assignment in args.param:
            name, sep, text = assignment.partition("=")
            if not sep:
                raise ValueError(f"--param needs NAME=VALUE, got {assignment!r}")
            value = float(text)
            store.set(name.strip(), int(value) if value.is_integer() and
                      store.schema[name.strip()].type.name == "INT32" else value)
        # like PX4's rcS for instance N: the system id follows the instance
        store.set("MAV_SYS_ID", 1 + args.instance)
    except (ScenarioError, ParamError, SigningKeyError, ValueError, OSError) as exc:
        print(f"quad-autopilot: {exc}", file=sys.stderr)
        return 2
    system_id = 1 + args.instance
    log_steps = scenario.step_count if scenario is not None else 0
    stack = FlightStack(store, scenario, home=home, log_steps=log_steps)
    mission_file = args.mission_file
    if mission_file is None and args.param_file:
        mission_file = str(Path(args.param_file).with_name("missions.json"))
    if mission_file is not None:
        try:
            stack.set_missions(missions.load(mission_file))
        except FileNotFoundError:
            pass                      # none saved yet
        except (ValueError, OSError) as exc:
            # kept on disk untouched (nothing is overwritten until the next accepted upload)
            stack.report(SEV_ERROR, f"Stored missions not loaded: {exc}"[:100])
    sim_port = args.sim_port if args.sim_port is not None else SIM_PORT_BASE + args.instance
    try:
        tlog = TelemetryLog(Path(args.out) / "flight.tlog", stack) if args.out else None
        gcs = MavlinkEndpoint("gcs", ("127.0.0.1", GCS_BIND_PORT + args.instance
                                      if args.gcs_port is None else args.gcs_port),
                              ("127.0.0.1", args.gcs_remote_port), system_id, tlog=tlog,
                              signing_key=signing_key, link_id=0)
        api = MavlinkEndpoint("api", ("127.0.0.1", API_BIND_PORT + args.instance
                                      if args.api_port is None else args.api_port),
                              ("127.0.0.1", API_REMOTE_PORT + args.instance
                               if args.api_remote_port is None else args.api_remote_port),
                              system_id, signing_key=signing_key, link_id=1)
    except OSError as exc:
        print(f"quad-autopilot: cannot bind the GCS/API links: {exc}", file=sys.stderr)
        return 1
    links = GroundLinks(stack, store, [gcs, api], system_id, param_file=args.param_file,
                        mission_file=mission_file)
    links.signing_key_file = args.signing_key
    # SYSTEM_TIME's Unix time: the wall clock read once, plus the simulated time since boot
    links.unix_time_at_boot_us = int(time.time() * 1e6)
    flight_log = None
    after_step = links.on_sim_step
    if args.out:
        log_directory = LogDirectory(args.out)
        try:
            log_directory.archive_current()      # the previous run's flight.ulg -> OUT/log/
        except OSError as exc:
            stack.report(SEV_ERROR, f"Earlier log not archived: {exc}"[:100])
        flight_log = FlightLogger(stack, store, log_directory, log_info(system_id), system_id)
        links.log_directory = log_directory
        links.statustext_log = flight_log.log_text

        def after_step(t_us: int, _streams=links.on_sim_step, _log=flight_log.on_step) -> None:
            _streams(t_us)
            _log(t_us)
    sim_link = SimLinkClient(stack, (args.sim_host, sim_port), system_id,
                             after_step=after_step)
    stack.sim_link_active = sim_link.active
    links.sim_link = sim_link
    app = Autopilot(stack, sim_link, links, busy_poll_s=args.busy_poll_ms * 1e-3)
    # machine-readable for supervisors and tests that asked for ephemeral ports (and the
    # sim-link socket's own ephemeral port, for tests that fuzz it)
    print(f"READY gcs {gcs.address[1]} api {api.address[1]} sim {sim_link.sock.getsockname()[1]}",
          flush=True)

    def request_stop(_signum, _frame):
        app.stop_requested = True

    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    print(f"quad-autopilot: system {system_id}, sim link to {args.sim_host}:{sim_port}, "
          f"{len(store.values())} params", file=sys.stderr, flush=True)
    try:
        app.run()
    finally:
        stack.end_autotune()          # a session cut short keeps its best gains
        if args.param_file:
            try:
                save_atomic(store, args.param_file, system_id, 1)
            except OSError as exc:
                print(f"quad-autopilot: cannot save params: {exc}", file=sys.stderr)
        sim_link.close()
        for endpoint in links.endpoints:
            endpoint.close()
        if tlog is not None:
            tlog.close()
        if flight_log is not None:
            flight_log.close()
        if args.out:
            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            np.savez(out / "autopilot_log.npz", log=stack.log, columns=np.array(LOG_COLUMNS),
                     estimate=stack.estimate_log, estimate_columns=np.array(ESTIMATE_LOG_COLUMNS))
            session = stack.autotune_session()
            if session is not None:
                write_json_atomic(out / "smesc.json", session.summary())
                save_atomic(store, out / "tuned.params", system_id, 1)
            write_json_atomic(out / "autopilot_result.json", {
                "steps": stack.steps, "repeated_frames_answered": stack.duplicates,
                "restarts": stack.restarts, "sim_link": sim_link.counters.as_dict(),
                # the autopilot's share of a lockstep step: frame received -> answer sent
                "answer_wall_us": 1e6 * sim_link.answer_s / max(sim_link.counters.replies, 1),
                "signing": links.signing_rejections(),
                "links": {e.name: e.counters.as_dict() for e in links.endpoints},
                "parser": sim_link.parser.counters(),
                "ulog": None if flight_log is None else {
                    "logs_started": flight_log.logs_started, "bytes": flight_log.flush(),
                    "dropped_ticks": flight_log.dropped_ticks},
                "estimator": stack.estimator_report()})
    print(f"quad-autopilot: stopped after {stack.steps} steps "
          f"({stack.duplicates} repeated frames answered, {stack.restarts} restarts)",
          file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
