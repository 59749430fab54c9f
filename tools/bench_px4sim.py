#!/usr/bin/env python3
"""How fast ``quad-sim --px4`` runs free (``--speed-factor 0``) in lockstep, in multiples of
real time. Not a test: it prints what it measured on this machine.

    python -m tools.bench_px4sim                  # the scripted PX4 client (autopilot.testing.px4_sim_client), 3 runs
    python -m tools.bench_px4sim --steps 5000 --runs 5 --json
    python -m tools.bench_px4sim --real-px4 -i 0 --duration 60
        # serves a real PX4 SITL on TCP 4560 + i for 60 simulated seconds; start PX4 yourself
        # (docs/px4_sim.md), e.g. `PX4_SIM_MODEL=none_iris make px4_sitl none_iris`
    python -m tools.bench_px4sim --sih udpin:127.0.0.1:14550 [--real-px4 ...]
        # first PX4 SIH's own speed: a running PX4 SIH (`PX4_SIM_SPEED_FACTOR=F make px4_sitl
        # sihsim_quadx`), timed by its clock (ATTITUDE.time_boot_ms) on its GCS link over the wall
        # clock; then (stop SIH, start PX4 none_iris when asked) quad-sim's figure beside it
    python -m tools.bench_px4sim --real-px4 --dt 0.004
        # quad-sim --dt 0.004: one physics step per lockstep step (Gazebo's 4 ms), faster

The scripted client answers every HIL_SENSOR at once (armed, hover thrust), so its figure is the
simulator's and the link's ceiling; with a real PX4 the lockstep also waits for PX4's work per
step. Both figures come from the simulator's own count: simulated seconds stepped in lockstep
over the wall time they took (``sim_result.json``, ``real_time_factor``), with quad-sim's own
CPU time per lockstep step; the scripted run also prints the client's view. The lockstep is
serial (PX4's step, then quad-sim's), so with a real PX4 the figure is bounded by both and by
the machine's other load: docs/px4_sim.md, "Speed".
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

from autopilot.sitl.supervisor import Child, Supervisor
from autopilot.testing.px4_sim_client import Px4Peer
from simlink.contract.airframe import IRIS

HOVER = 1.0 / IRIS.thrust_to_weight


def start_server(supervisor: Supervisor, out: Path, duration_s: float, port: str | None, instance: int,
                 scenario: str, dt_s: float | None = None) -> Child:
    """``quad-sim --px4`` free-running, through the one supervisor (its log in ``out``)."""
    argv = [sys.executable, "-m", "simlink.server", "--px4", "--speed-factor", "0", "-i", str(instance),
            "--scenario", scenario, "--duration", f"{duration_s:g}", "--out", str(out)]
    if port is not None:
        argv += ["--port", port]
    if dt_s is not None:
        argv += ["--dt", f"{dt_s:g}"]
    return supervisor.start(argv, out / "quad-sim.log", name="quad-sim", stdout=subprocess.PIPE)


def finish(proc: Child, out: Path, timeout_s: float) -> dict:
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.stop()
        raise SystemExit(f"quad-sim did not finish in {timeout_s:g} s") from None
    return json.loads((out / "sim_result.json").read_text())


def scripted_run(steps: int, scenario: str, dt_s: float | None = None) -> dict:
    out = Path(tempfile.mkdtemp(prefix="bench-px4sim-"))
    with Supervisor() as supervisor:
        proc = start_server(supervisor, out, steps * 0.004, "0", 0, scenario, dt_s)
        host, port = proc.ready(30.0)
        peer = Px4Peer(host, int(port))
        peer.hello()
        t0 = time.perf_counter()
        flown = peer.fly(None, lambda step: ((HOVER,) * 4, True))
        wall = time.perf_counter() - t0
        peer.close()
        result = finish(proc, out, 60.0)
    return {"client_real_time_factor": len(flown) * 0.004 / wall,
            "server_real_time_factor": result["real_time_factor"], "lockstep_steps": len(flown),
            "server_cpu_us_per_step": result["cpu_us_per_lockstep_step"]}


def real_px4_run(instance: int, duration_s: float, scenario: str, dt_s: float | None = None) -> dict:
    out = Path(tempfile.mkdtemp(prefix="bench-px4sim-real-"))
    with Supervisor() as supervisor:
        proc = start_server(supervisor, out, duration_s, None, instance, scenario, dt_s)
        host, port = proc.ready(30.0)
        print(f"quad-sim --px4 listens on TCP {host}:{port}: start PX4 SITL (airframe 10016 none_iris, "
              f"instance {instance}) now; it runs {duration_s:g} simulated seconds", file=sys.stderr)
        result = finish(proc, out, 3600.0)
    return {"server_real_time_factor": result["real_time_factor"],
            "lockstep_steps": result["px4_link"]["lockstep_steps"],
            "server_cpu_us_per_step": result["cpu_us_per_lockstep_step"], "out": str(out)}


def sih_speed(url: str, seconds: float, skip_s: float = 3.0) -> dict:
    """A running PX4's own speed: its clock (ATTITUDE.time_boot_ms on its GCS link) over the wall
    clock, for ``seconds`` after ``skip_s`` (its boot). A ground station's HEARTBEAT at 2 Hz."""
    from pymavlink import mavutil

    link = mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="common")
    points, start, beat = [], time.monotonic(), 0.0
    try:
        while time.monotonic() - start < skip_s + seconds:
            if time.monotonic() - beat > 0.5:
                link.mav.heartbeat_send(6, 8, 0, 0, 0)            # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
                beat = time.monotonic()
            msg = link.recv_match(type="ATTITUDE", blocking=True, timeout=0.5)
            if msg is not None and time.monotonic() - start >= skip_s:
                points.append((time.monotonic(), msg.time_boot_ms))
    finally:
        link.close()
    if len(points) < 2:
        raise SystemExit(f"no ATTITUDE from a PX4 on {url} in {skip_s + seconds:g} s")
    (w0, b0), (w1, b1) = points[0], points[-1]
    return {"url": url, "px4_seconds": (b1 - b0) / 1000.0, "wall_seconds": w1 - w0,
            "real_time_factor": (b1 - b0) / 1000.0 / (w1 - w0)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=2500, help="lockstep steps per run (4 ms each)")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--real-px4", action="store_true", help="serve a real PX4 instead of the scripted client")
    parser.add_argument("-i", "--instance", type=int, default=0, help="--real-px4: PX4's instance (port 4560 + i)")
    parser.add_argument("--duration", type=float, default=60.0, help="--real-px4: simulated seconds")
    parser.add_argument("--scenario", default="ground-idle",
                        help="scenario name or YAML (its dt_s sets the physics substeps per 4 ms step)")
    parser.add_argument("--dt", type=float, default=None,
                        help="quad-sim --dt: physics step (default the scenario's; 0.004: one per lockstep step)")
    parser.add_argument("--sih", metavar="URL", default=None,
                        help="first time a running PX4 SIH by its clock on this GCS link (udpin:HOST:PORT)")
    parser.add_argument("--sih-seconds", type=float, default=10.0, help="--sih: wall seconds to time it")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    sih = None
    if args.sih:
        sih = sih_speed(args.sih, args.sih_seconds)
        print(f"PX4 SIH on {args.sih}: {sih['real_time_factor']:.1f}x real time "
              f"({sih['px4_seconds']:.1f} s of its clock in {sih['wall_seconds']:.1f} s)", file=sys.stderr)
        if not args.real_px4:
            print(json.dumps({"sih": sih}, indent=2) if args.json else
                  f"PX4 SIH's own speed: {sih['real_time_factor']:.1f}x real time")
            return 0
        print("stop PX4 SIH now", file=sys.stderr)
    if args.real_px4:
        runs = [real_px4_run(args.instance, args.duration, args.scenario, args.dt)]
        label = "real PX4 SITL"
    else:
        runs = [scripted_run(args.steps, args.scenario, args.dt) for _ in range(args.runs)]
        label = "scripted PX4 client"
    factors = [r["server_real_time_factor"] for r in runs if r["server_real_time_factor"]]
    summary = {"client": label, "scenario": args.scenario, "dt_s": args.dt, "runs": runs,
               "median_real_time_factor": statistics.median(factors), "sih": sih}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        for i, run in enumerate(runs, 1):
            view = run.get("client_real_time_factor")
            client = f", client's view {view:.1f}x" if view else ""
            cpu = run.get("server_cpu_us_per_step")
            cpu = f", quad-sim's CPU {cpu:.0f} µs per 4 ms step" if cpu else ""
            print(f"run {i}: {run['lockstep_steps']} lockstep steps, {run['server_real_time_factor']:.1f}x real "
                  f"time{client}{cpu}")
        print(f"quad-sim --px4 free-running lockstep with the {label}: {summary['median_real_time_factor']:.1f}x "
              f"real time (median of {len(runs)})")
        if sih is not None:
            print(f"PX4 SIH's own speed, beside it: {sih['real_time_factor']:.1f}x real time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
