#!/usr/bin/env python3
"""How fast ``quad-sim --px4`` runs free (``--speed-factor 0``) in lockstep, in multiples of
real time. Not a test: it prints what it measured on this machine.

    python tools/bench_px4sim.py                  # the scripted PX4 client (autopilot.sitl.px4_peer), 3 runs
    python tools/bench_px4sim.py --steps 5000 --runs 5 --json
    python tools/bench_px4sim.py --real-px4 -i 0 --duration 60
        # serves a real PX4 SITL on TCP 4560 + i for 60 simulated seconds; start PX4 yourself
        # (docs/px4_sim.md), e.g. `PX4_SIM_MODEL=none_iris make px4_sitl none_iris`; compare with
        # PX4 SIH's figure from `make px4_sitl sihsim_quadx` if you have one

The scripted client answers every HIL_SENSOR at once (armed, hover thrust), so its figure is the
simulator's and the link's ceiling; with a real PX4 the lockstep also waits for PX4's work per
step. Both figures come from the simulator's own count: simulated seconds stepped in lockstep
over the wall time they took (``sim_result.json``, ``real_time_factor``); the scripted run
also prints the client's view.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from autopilot.sitl.px4_peer import Px4Peer
from simlink.airframe import IRIS
from simlink.ready_line import read_ready

HOVER = 1.0 / IRIS.thrust_to_weight


def start_server(out: Path, duration_s: float, port: str | None, instance: int, scenario: str) -> subprocess.Popen:
    argv = [sys.executable, "-m", "simlink.server", "--px4", "--speed-factor", "0", "-i", str(instance),
            "--scenario", scenario, "--duration", f"{duration_s:g}", "--out", str(out)]
    if port is not None:
        argv += ["--port", port]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def finish(proc: subprocess.Popen, out: Path, timeout_s: float) -> dict:
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise SystemExit(f"quad-sim did not finish in {timeout_s:g} s") from None
    return json.loads((out / "sim_result.json").read_text())


def scripted_run(steps: int, scenario: str) -> dict:
    out = Path(tempfile.mkdtemp(prefix="bench-px4sim-"))
    proc = start_server(out, steps * 0.004, "0", 0, scenario)
    try:
        host, port = read_ready(proc, 30.0)
        peer = Px4Peer(host, int(port))
        peer.hello()
        t0 = time.perf_counter()
        flown = peer.fly(None, lambda step: ((HOVER,) * 4, True))
        wall = time.perf_counter() - t0
        peer.close()
        result = finish(proc, out, 60.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    return {"client_real_time_factor": len(flown) * 0.004 / wall,
            "server_real_time_factor": result["real_time_factor"], "lockstep_steps": len(flown)}


def real_px4_run(instance: int, duration_s: float, scenario: str) -> dict:
    out = Path(tempfile.mkdtemp(prefix="bench-px4sim-real-"))
    proc = start_server(out, duration_s, None, instance, scenario)
    try:
        host, port = read_ready(proc, 30.0)
        print(f"quad-sim --px4 listens on TCP {host}:{port}: start PX4 SITL (airframe 10016 none_iris, "
              f"instance {instance}) now; it runs {duration_s:g} simulated seconds", file=sys.stderr)
        result = finish(proc, out, 3600.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    return {"server_real_time_factor": result["real_time_factor"],
            "lockstep_steps": result["px4_link"]["lockstep_steps"], "out": str(out)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=2500, help="lockstep steps per run (4 ms each)")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--real-px4", action="store_true", help="serve a real PX4 instead of the scripted client")
    parser.add_argument("-i", "--instance", type=int, default=0, help="--real-px4: PX4's instance (port 4560 + i)")
    parser.add_argument("--duration", type=float, default=60.0, help="--real-px4: simulated seconds")
    parser.add_argument("--scenario", default="ground-idle",
                        help="scenario name or YAML (its dt_s sets the physics substeps per 4 ms step)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.real_px4:
        runs = [real_px4_run(args.instance, args.duration, args.scenario)]
        label = "real PX4 SITL"
    else:
        runs = [scripted_run(args.steps, args.scenario) for _ in range(args.runs)]
        label = "scripted PX4 client"
    factors = [r["server_real_time_factor"] for r in runs if r["server_real_time_factor"]]
    summary = {"client": label, "scenario": args.scenario, "runs": runs,
               "median_real_time_factor": statistics.median(factors)}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        for i, run in enumerate(runs, 1):
            view = run.get("client_real_time_factor")
            client = f", client's view {view:.1f}x" if view else ""
            print(f"run {i}: {run['lockstep_steps']} lockstep steps, {run['server_real_time_factor']:.1f}x real "
                  f"time{client}")
        print(f"quad-sim --px4 free-running lockstep with the {label}: {summary['median_real_time_factor']:.1f}x "
              f"real time (median of {len(runs)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
