"""``quad-autopilot``: the flight-stack process (SPEC §1–3, §5).

One thread, one ``select`` loop: the sim link is served first on every wake-up (it is the
lockstep's critical path); link supervision (heartbeats, stall detection) runs on the
wall clock, which never reaches the controllers.
"""

from __future__ import annotations

import argparse
import select
import signal
import sys
import time
from pathlib import Path

import numpy as np

from autopilot.flight_stack import LOG_COLUMNS, FlightStack
from autopilot.param_store import ParamError, ParamSchema, ParamStore, load_file
from autopilot.simlink_client import SimLinkClient
from simlink.atomic_io import write_json_atomic
from simlink.geodesy import Home
from simlink.scenario import ScenarioError, load_scenario

SIM_PORT_BASE = 4560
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
    parser.add_argument("--out", default=None, help="folder for the flight log (autopilot_log.npz)")
    return parser


class Autopilot:
    """The process: param store, flight stack and links, driven by :meth:`run`."""

    def __init__(self, stack: FlightStack, sim_link: SimLinkClient):
        self.stack = stack
        self.sim_link = sim_link
        self.stop_requested = False

    def _drain_events(self) -> None:
        for event in self.stack.events:
            name = MAV_SEVERITY_NAMES[min(max(event.severity, 0), 7)]
            print(f"quad-autopilot: [{name}] {event.text}", file=sys.stderr, flush=True)
        self.stack.events.clear()

    def run(self) -> None:
        sim_sock = self.sim_link.sock
        on_sim = self.sim_link.on_readable
        readers = [sim_sock]
        monotonic = time.monotonic
        last_idle = 0.0
        while not self.stop_requested:
            ready, _, _ = select.select(readers, [], [], 0.1)
            if ready:
                on_sim()
            now = monotonic()
            if now - last_idle >= 0.05 or not ready:
                last_idle = now
                self.sim_link.on_idle(now)
                if self.stack.events:
                    self._drain_events()
        self._drain_events()


def main(argv: list[str] | None = None) -> int:
    args = build_arg_parser().parse_args(argv)
    if not 0 <= args.instance <= 200:
        print("quad-autopilot: --instance must be in [0, 200]", file=sys.stderr)
        return 2
    try:
        scenario = load_scenario(args.scenario) if args.scenario else None
        home = Home.parse(args.home) if args.home else Home()
        store = ParamStore(ParamSchema.load())
        if args.params:
            load_file(store, args.params)
    except (ScenarioError, ParamError, ValueError, OSError) as exc:
        print(f"quad-autopilot: {exc}", file=sys.stderr)
        return 2
    system_id = 1 + args.instance
    log_steps = scenario.step_count if scenario is not None else 0
    stack = FlightStack(store, scenario, home=home, log_steps=log_steps)
    sim_port = args.sim_port if args.sim_port is not None else SIM_PORT_BASE + args.instance
    sim_link = SimLinkClient(stack, (args.sim_host, sim_port), system_id)
    app = Autopilot(stack, sim_link)

    def request_stop(_signum, _frame):
        app.stop_requested = True

    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    print(f"quad-autopilot: system {system_id}, sim link to {args.sim_host}:{sim_port}, "
          f"{len(store.values())} params", file=sys.stderr, flush=True)
    try:
        app.run()
    finally:
        sim_link.close()
        if args.out:
            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            np.savez(out / "autopilot_log.npz", log=stack.log, columns=np.array(LOG_COLUMNS))
            write_json_atomic(out / "autopilot_result.json", {
                "steps": stack.steps, "repeated_frames_answered": stack.duplicates,
                "restarts": stack.restarts, "sim_link": vars(sim_link.counters),
                "parser": sim_link.parser.counters()})
    print(f"quad-autopilot: stopped after {stack.steps} steps "
          f"({stack.duplicates} repeated frames answered, {stack.restarts} restarts)",
          file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
