#!/usr/bin/env python3
"""Every performance benchmark in one table, each figure beside its target and the comparison
measured in the same run (issue "Performance and scale").

    python -m tools.bench            # the full run (~2 min; PSO 30 x 50 alone is ~50 s)
    python -m tools.bench --quick    # a smoke run: tiny sizes, figures not meaningful
    python -m tools.bench --json     # machine-readable

Rows: lockstep SITL real-time factor (two processes over UDP, SMESC adapting, as ``quad-sitl``
reports it) with the per-step split between simulator, autopilot and link, vs the same code
in-process and a bare UDP ping-pong; the same on the vehicle's sensors (``quad-sitl --sensors``,
issue 21) as a fraction of that ping-pong ceiling; the sensor estimator's cost per step
in-process, beside the state source's; the Python work per step on each side's critical path;
MAVLink codec fast path vs pymavlink; batch closed-loop runs/s vs the same runs one at a time,
and 1 vs 2 workers; PSO 30 x 50 wall time; param list download and PARAM_SET round trip;
peak RSS of the simulator and the autopilot during a flight. These are measurements on the
machine that runs them, not assertions: the "met" column compares them to the targets.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from autopilot.sitl.inprocess import fly_in_process
from autopilot.testing.procs import loopback_udp_pair
from autopilot.tuning import batch_eval
from params.schema import ParamSchema
from params.store import ParamStore
from simlink.contract.poller import Poller
from simlink.contract.scenario import load_scenario
from tools import bench_codec, bench_params
from tools.lockstep_split import critical_path


def run_sitl(args: list[str], out: Path, timeout_s: float = 3600.0) -> dict:
    """``quad-sitl ARGS`` on ephemeral ports to completion through the one supervisor (its
    processes stopped by PID whatever happens); its ``metrics.json``."""
    from autopilot.sitl.supervisor import Supervisor

    with Supervisor() as supervisor:
        # (no PNGs: they are rendered after the timed flights and cost only the bench's time)
        code, _, stderr = supervisor.run_sitl([*args, "--no-plots"], out, timeout_s)
    if code != 0:
        raise RuntimeError(f"quad-sitl {' '.join(args)} exited with {code}: {stderr[-2000:]}")
    return json.loads((out / "metrics.json").read_text())


def lockstep(duration_s: float, runs: int, ceiling_steps: int) -> dict:
    """``quad-sitl`` as users run it (SMESC tuning flight, then the tuned flight), ``runs``
    times, each run right after a bare UDP ping-pong of ``ceiling_steps`` (busy-polling, the
    ceiling) so the two see the same load; the median real-time factor of each flight, of the
    ceiling and of the in-process runner, and the per-run ratio to the ceiling. (``--no-plots``:
    the PNGs are rendered after the flights, outside what is timed; skipping them only saves
    the bench's time.)"""
    import statistics

    tuning, fixed, breakdown, ap_answer, ceilings = [], [], [], [], []
    for _ in range(runs):
        ceilings.append(udp_ceiling(ceiling_steps, busy_poll=True))
        out = Path(tempfile.mkdtemp(prefix="bench-sitl-"))
        metrics = run_sitl(["--tune-duration", str(duration_s), "--duration", str(duration_s)], out)
        tuning.append(metrics["smesc_tuning"]["real_time_factor"])
        fixed.append(metrics["real_time_factor"])
        sim_result = json.loads((out / "smesc-tune" / "sim_result.json").read_text())
        breakdown.append(sim_result["step_wall_us"])
        ap_answer.append(json.loads((out / "smesc-tune" / "autopilot_result.json").read_text())
                         ["answer_wall_us"])
    scenario = replace(load_scenario("paper-step"), duration_s=duration_s)
    t0 = time.perf_counter()
    fly_in_process(scenario, ParamStore(ParamSchema.load()))
    rtf_inproc = duration_s / (time.perf_counter() - t0)
    sim_us = statistics.median(b["simulator"] for b in breakdown)
    wait_us = statistics.median(b["waiting_for_autopilot"] for b in breakdown)
    ap_us = statistics.median(ap_answer)
    return {"smesc_on": statistics.median(tuning), "smesc_on_runs": tuning,
            "ceiling": statistics.median(ceilings), "ceiling_runs": ceilings,
            "ratio_runs": [t / c for t, c in zip(tuning, ceilings)],
            "fixed": statistics.median(fixed), "inprocess": rtf_inproc,
            "sim_us": sim_us, "autopilot_us": ap_us, "link_us": wait_us - ap_us}


def lockstep_sensors(duration_s: float, runs: int) -> dict:
    """``quad-sitl --tuner fixed`` (paper-step on the sensors, the default: HIL_SENSOR/HIL_GPS
    and the estimator), ``runs`` times, beside the same flight on the state source
    (``--state``), alternating so both see the same load; the median real-time factors."""
    import statistics

    def fly(extra):
        out = Path(tempfile.mkdtemp(prefix="bench-sensors-"))
        return run_sitl(["--tuner", "fixed", "--duration", str(duration_s), *extra], out)["real_time_factor"]

    sensors, state = [], []
    for _ in range(runs):
        sensors.append(fly([]))
        state.append(fly(["--state"]))
    return {"sensors": statistics.median(sensors), "sensors_runs": sensors,
            "state": statistics.median(state)}


def estimator_cost(duration_s: float, repeats: int) -> dict:
    """The sensor estimator's work per step, in-process: the HIL_SENSOR/HIL_GPS inputs of a
    takeoff-hold flight on the sensors recorded, then fed to a fresh estimator ``repeats``
    times (the fastest pass: the cost of the code, not of the machine's other work); beside
    it the state source's estimate (``estimate_from_hil``) on paper-step frames."""
    from autopilot.core.estimator import estimate_from_hil
    from autopilot.core.sensor_estimator import SensorEstimator
    from autopilot.vehicle.flight_stack import FlightStack
    from simlink.contract.geodesy import Home
    from simlink.simulator import Simulator

    scenario = replace(load_scenario("takeoff-hold"), duration_s=duration_s)
    store = ParamStore(ParamSchema.load())
    store.set("SYS_EST_SRC", 1)
    stack = FlightStack(store, scenario, log_steps=0)
    inputs = []
    update = stack.estimator.update

    def recording(sensor, gps=None):
        inputs.append((sensor, gps))
        return update(sensor, gps)
    stack.estimator.update = recording
    fly_in_process(scenario, store, stack=stack, sensors=True)
    config = stack.estimator.config
    perf = time.perf_counter
    best = math.inf
    for _ in range(repeats):
        step = SensorEstimator(config).update
        t0 = perf()
        for sensor, gps in inputs:
            step(sensor, gps)
        best = min(best, (perf() - t0) / len(inputs))
    sim, home = Simulator(load_scenario("paper-step")), Home()
    frames = [sim.measure() for _ in range(len(inputs))]
    state_best = math.inf
    for _ in range(repeats):
        t0 = perf()
        for state, sensor in frames:
            estimate_from_hil(state, sensor, home)
        state_best = min(state_best, (perf() - t0) / len(frames))
    return {"sensors_us": best * 1e6, "state_us": state_best * 1e6, "steps": len(inputs),
            "gps_fixes": sum(gps is not None for _, gps in inputs)}


def udp_ceiling(steps: int, busy_poll: bool) -> float:
    """Raw UDP ping-pong between two processes, sim-link sizes, waiting like the SITL (select,
    or epoll busy-polling as quad-sitl does): the real-time factor a two-process lockstep that
    did no work at all would reach on this machine."""
    import os
    import select

    a, b = loopback_udp_pair()

    def waiter(sock):
        if not busy_poll:
            return lambda: select.select([sock], [], [], 2.0)
        readiness = Poller([sock])        # the SITL's own busy-poll
        return lambda: readiness.spin(math.inf)

    pid = os.fork()
    if pid == 0:
        try:
            wait = waiter(b)
            for _ in range(steps):
                wait()
                data, _addr = b.recvfrom(2048)
                b.sendto(data[:93], a.getsockname())
        finally:
            os._exit(0)
    wait = waiter(a)
    frame = b"x" * 152            # HIL_STATE_QUATERNION + HIL_SENSOR; the reply is 93 bytes
    t0 = time.perf_counter()
    for _ in range(steps):
        a.sendto(frame, b.getsockname())
        wait()
        a.recvfrom(2048)
    elapsed = time.perf_counter() - t0
    os.waitpid(pid, 0)
    a.close()
    b.close()
    return steps * 1e-3 / elapsed


def peak_rss(duration_s: float) -> dict:
    """VmHWM of both processes, read from /proc just before the flight ends."""
    from autopilot.sitl.supervisor import Supervisor

    out = Path(tempfile.mkdtemp(prefix="bench-rss-"))
    with Supervisor() as supervisor:
        sim = supervisor.start([sys.executable, "-m", "simlink.server", "--port", "0", "--duration",
                                str(duration_s), "--out", str(out)], out / "quad-sim.log", name="quad-sim",
                               stdout=subprocess.PIPE)
        port = int(sim.ready(30.0)[1])
        ap = supervisor.start([sys.executable, "-m", "autopilot.main", "--scenario", "paper-step",
                               "--sim-port", str(port), "--gcs-port", "0", "--api-port", "0"],
                              out / "quad-autopilot.log", name="quad-autopilot", stdout=subprocess.DEVNULL)
        peaks = {"sim": 0, "autopilot": 0}
        while sim.poll() is None:
            for name, proc in (("sim", sim), ("autopilot", ap)):
                try:
                    for line in Path(f"/proc/{proc.pid}/status").read_text().splitlines():
                        if line.startswith("VmHWM:"):
                            peaks[name] = max(peaks[name], int(line.split()[1]) // 1024)
                except OSError:
                    pass
            time.sleep(0.05)
    return peaks


def batch(n: int, scalar_runs: int, duration_s: float) -> dict:
    scenario = replace(load_scenario("paper-step"), duration_s=duration_s)
    seeds = batch_eval.independent_seeds(1, n)
    result = batch_eval.evaluate(scenario, seeds=seeds)
    batch_rate = n / result.wall_time_s
    result2 = batch_eval.evaluate(scenario, seeds=seeds, workers=2)
    two_rate = n / result2.wall_time_s
    t0 = time.perf_counter()
    for i in range(scalar_runs):
        batch_eval.evaluate(scenario, seeds=seeds[i:i + 1])
    scalar_rate = scalar_runs / (time.perf_counter() - t0)
    scale = 10.0 / duration_s        # express as 10 s runs per second
    return {"batch": batch_rate / scale, "scalar": scalar_rate / scale, "two_workers": two_rate / scale}


def batch_sensors(n: int, duration_s: float) -> dict:
    """The sensor loop's batch twin (autopilot.tuning.batch_sensors), as :func:`batch`: N
    independent seeds, and N vehicles on one seed (PSO's common random numbers)."""
    scenario = replace(load_scenario("paper-step"), duration_s=duration_s)
    scale = 10.0 / duration_s
    independent = batch_eval.evaluate(scenario, seeds=batch_eval.independent_seeds(1, n), sensors=True)
    gains = {axis: np.tile(g, (n, 1)) for axis, g in
             batch_eval.default_gains(batch_eval._param_defaults()).items()}
    shared = batch_eval.evaluate(scenario, gains, seeds=1, sensors=True)
    state_shared = batch_eval.evaluate(scenario, gains, seeds=1)
    return {"independent": n / independent.wall_time_s / scale, "shared": n / shared.wall_time_s / scale,
            "state_shared": n / state_shared.wall_time_s / scale}


def pso(swarm: int, iters: int, duration_s: float | None, state: bool = False) -> float:
    target = Path(tempfile.mkdtemp(prefix="bench-pso-")) / "pso.params"
    argv = [sys.executable, "-m", "autopilot.tuning.cli", "pso", "--swarm", str(swarm), "--iters",
            str(iters), "--out", str(target), "--quiet"] + (["--state"] if state else [])
    if duration_s is not None:
        argv += ["--duration", str(duration_s)]
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True)
    return time.perf_counter() - t0


def params(sets: int, lists: int) -> dict:
    import statistics

    from autopilot.sitl.supervisor import Supervisor
    from autopilot.testing.live_vehicle import LiveVehicle

    count = len(ParamSchema.load())
    registry = Supervisor()
    try:
        vehicle = LiveVehicle(registry, Path(tempfile.mkdtemp(prefix="bench-params-")))
        set_times = bench_params.param_set_times(vehicle, sets)
        list_times = bench_params.param_list_times(vehicle, lists, count)
        return {"set_ms": statistics.median(set_times) * 1e3,
                "list_ms": statistics.median(list_times) * 1e3, "count": count}
    finally:
        registry.cleanup()


def codec(quick: bool) -> dict:
    cases, _, _ = bench_codec.build_cases()
    target, repeats = (0.01, 3) if quick else (0.2, 5)
    pm = fast = 0.0
    for name, pm_fn, fast_fn, _frames in cases:
        if name in ("sim datagram enc+dec", "actuator enc+dec"):
            pm += bench_codec.measure(pm_fn, target, repeats)
            fast += bench_codec.measure(fast_fn, target, repeats)
    return {"pymavlink_us": pm * 1e6, "fast_us": fast * 1e6}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: tiny sizes")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    parser.add_argument("--lockstep", action="store_true",
                        help="only the lockstep row beside the UDP ceiling (and their ratio)")
    parser.add_argument("--runs", type=int, default=None,
                        help="quad-sitl runs of the lockstep row (default 3, --quick 1)")
    args = parser.parse_args(argv)
    q = args.quick
    rows = []

    def row(name, figure, unit, target, met, comparison):
        rows.append({"benchmark": name, "figure": figure, "unit": unit, "target": target,
                     "met": met, "comparison": comparison})

    runs = args.runs or (1 if q else 3)
    ls = lockstep(1.0 if q else 10.0, runs, 1000 if q else 10000)
    ceiling = ls["ceiling"]
    ceiling_select = udp_ceiling(1000 if q else 10000, busy_poll=False)
    ratio = ls["smesc_on"] / ceiling
    row("lockstep SITL, dt 1 ms, 2 processes, SMESC on", round(ls["smesc_on"], 1), "x real time",
        ">= 0.25 of the UDP ceiling", ratio >= 0.25,
        f"{ratio:.3f} of the raw UDP ping-pong ceiling (per run: "
        f"{', '.join(f'{v:.3f}' for v in ls['ratio_runs'])}); median of "
        f"{len(ls['smesc_on_runs'])} quad-sitl runs "
        f"({', '.join(f'{v:.1f}' for v in ls['smesc_on_runs'])}), each right after a ceiling run "
        f"({', '.join(f'{v:.1f}' for v in ls['ceiling_runs'])}); per step: simulator "
        f"{ls['sim_us']:.1f} us, autopilot {ls['autopilot_us']:.1f} us, link {ls['link_us']:.1f} us; "
        f"same run, tuned gains fixed: {ls['fixed']:.1f}x ({ls['fixed'] / ceiling:.3f} of the "
        f"ceiling); in-process, same code: {ls['inprocess']:.1f}x; raw UDP ping-pong of the same "
        f"sizes, no work (the ceiling here): {ceiling:.1f}x busy-polling, {ceiling_select:.1f}x "
        "with select")
    cp = critical_path(1000 if q else 20000, 1 if q else 3)
    row("lockstep step, Python work (in-process)", round(cp["sim_us"] + cp["autopilot_us"], 1),
        "us per step", "(lever)", None,
        f"smesc-tune on the sensors, SMESC on, each step's fastest of {1 if q else 3} identical "
        f"flights; critical path: simulator {cp['sim_us']:.1f} us + autopilot "
        f"{cp['autopilot_us']:.1f} us (parse, compute, encode); overlapped with the peer: "
        f"simulator {cp['sim_background_us']:.1f} us, autopilot "
        f"{cp['autopilot_background_us']:.1f} us (of which the flight log "
        f"{cp['flight_log_us']:.2f} us)")
    if args.lockstep:
        return _print(rows, args.json, q)
    lss = lockstep_sensors(1.0 if q else 10.0, 1 if q else 3)
    fraction = lss["sensors"] / ceiling
    row("lockstep SITL on the sensors, dt 1 ms, 2 processes, gains fixed", round(lss["sensors"], 1),
        "x real time", ">= 0.16 of the UDP ceiling", fraction >= 0.16,
        f"{fraction:.2f} of the raw UDP ping-pong ceiling ({ceiling:.1f}x busy-polling, measured "
        f"above); median of {len(lss['sensors_runs'])} quad-sitl --sensors runs "
        f"({', '.join(f'{v:.1f}' for v in lss['sensors_runs'])}); the same flights on the state "
        f"source, alternating: {lss['state']:.1f}x ({lss['state'] / ceiling:.2f} of the ceiling)")
    ec = estimator_cost(1.0 if q else 10.0, 2 if q else 7)
    row("sensor estimator per step (in-process)", round(ec["sensors_us"], 2), "us", "<= 10",
        ec["sensors_us"] <= 10.0,
        f"fastest of the passes over a takeoff-hold flight's {ec['steps']} HIL_SENSOR and "
        f"{ec['gps_fixes']} HIL_GPS inputs (filter, GPS and magnetometer fusions included); the state "
        f"source's estimate: {ec['state_us']:.2f} us")
    cd = codec(q)
    row("sim-link codec per step (enc+dec)", round(cd["fast_us"], 2), "us", "(lever)",
        None, f"pymavlink: {cd['pymavlink_us']:.1f} us ({cd['pymavlink_us'] / cd['fast_us']:.1f}x)")
    b = batch(64 if q else 1000, 2 if q else 20, 1.0 if q else 10.0)
    row("batch closed-loop 10 s runs", round(b["batch"], 1), "runs/s", ">= 100", b["batch"] >= 100,
        f"one at a time: {b['scalar']:.1f} runs/s ({b['batch'] / b['scalar']:.0f}x; target >= 20x); "
        f"2 workers: {b['two_workers']:.1f} runs/s")
    bs = batch_sensors(64 if q else 1000, 1.0 if q else 10.0)
    row("batch closed-loop 10 s runs on the sensor loop", round(bs["independent"], 1), "runs/s", "(lever)",
        None, f"independent seeds, as the row above ({bs['independent'] / b['batch']:.2f} of the state "
        f"loop's {b['batch']:.1f}); one seed for all (PSO): {bs['shared']:.1f} runs/s, the state loop "
        f"{bs['state_shared']:.1f} ({bs['shared'] / bs['state_shared']:.2f})")
    t_pso = pso(6 if q else 30, 2 if q else 50, 1.0 if q else None)
    t_pso_state = pso(6 if q else 30, 2 if q else 50, 1.0 if q else None, state=True)
    row(f"PSO {'6 x 2 (1 s flights)' if q else '30 x 50'} on paper-step", round(t_pso, 1), "s",
        "< 60", t_pso < 60, f"on the sensor loop (quad-tune pso's default since the batch twin); "
        f"on the state loop (--state): {t_pso_state:.1f} s")
    pr = params(5 if q else 50, 2 if q else 5)
    row(f"param list download ({pr['count']} params)", round(pr["list_ms"], 1), "ms", "< 100",
        pr["list_ms"] < 100, "")
    row("PARAM_SET round trip", round(pr["set_ms"], 2), "ms", "< 5", pr["set_ms"] < 5, "median")
    rss = peak_rss(2.0 if q else 10.0)
    row("peak RSS during a flight", f"sim {rss['sim']}, autopilot {rss['autopilot']}", "MB",
        "< 150 each", max(rss.values()) < 150, "")
    return _print(rows, args.json, q)


def _print(rows: list[dict], as_json: bool, quick: bool) -> int:
    """The rows as a Markdown table (or JSON)."""
    if as_json:
        print(json.dumps(rows, indent=2))
    else:
        print("| benchmark | figure | unit | target | met | measured beside it |")
        print("|---|---|---|---|---|---|")
        for r in rows:
            met = "—" if r["met"] is None else ("yes" if r["met"] else "NO")
            print(f"| {r['benchmark']} | {r['figure']} | {r['unit']} | {r['target']} | {met} "
                  f"| {r['comparison']} |")
        if quick:
            print("\n(--quick: smoke sizes; the figures are not the benchmark)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
