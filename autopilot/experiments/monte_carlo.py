#!/usr/bin/env python3
"""Monte Carlo: can SMESC adaptation crash the vehicle? (issue "Hardening", guarantee 5)

Each run flies ``smesc-tune`` in-process (the SITL's exact code path, no sockets) with a
sudden plant change part-way through the adaptation — mass ×U(1.0, 1.5) or one random motor at
efficiency U(0.7, 1.0) — once with SMESC off and once with SMESC on, optionally with adversarial
SMESC settings (the largest K and smallest β the params allow). A run violates the envelope
when |roll| or |pitch| exceeds 45° or the altitude goes more than 2 m below the 5 m it holds
or more than 2 m above the highest altitude commanded (5 m; with SMESC on, 5 m plus the
altitude excitation: SMESC_EXC_ALT for its climbs, half of it for ±A/2 steps). Seeded: run i uses seed
base + i for the scenario noise
and for its plant change. Prints the violation rates side by side and, for SMESC on, whether
every adapted gain stayed inside its bounds. The runs fly the vehicle's sensors and
estimator (SYS_EST_SRC 1) by default, the paper's measured-state model with ``--state``.

    python -m tools.monte_carlo --runs 200 --workers 2 --state    # the published soak figure
    python -m tools.monte_carlo --runs 4 --duration 12 --json -   # a smoke run
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace

import numpy as np

from autopilot.sitl.inprocess import fly_in_process, on_the_state_loop
from autopilot.tuning.executors import open_executor
from autopilot.vehicle.autotune import AXIS_BITS
from params.names import GAIN_PARAMS
from params.schema import ParamSchema
from params.store import ParamStore
from simlink.contract.scenario import PlantChange, load_scenario
from simlink.simulator import RECORD_COLUMNS

COL = {name: i for i, name in enumerate(RECORD_COLUMNS)}
TILT_LIMIT_RAD = math.radians(45.0)
ALTITUDE_BAND_M = 2.0
HOVER_M = 5.0                     # smesc-tune's altitude


def excitation_above_hover(store: ParamStore) -> float:
    """How far above the held altitude SMESC's altitude excitation commands (m): the whole
    climb, or half a ±A/2 step; 0 when altitude is not tuned."""
    if not int(store.get("SMESC_AXES")) & AXIS_BITS["altitude"]:
        return 0.0
    size = float(store.get("SMESC_EXC_ALT"))
    return size if int(store.get("SMESC_ALT_SHAPE")) == 1 else 0.5 * size


def plant_change(seed: int, at_s: float) -> tuple[PlantChange, str]:
    rng = np.random.default_rng(seed)
    if rng.random() < 0.5:
        scale = float(rng.uniform(1.0, 1.5))
        return PlantChange(at_s, mass_scale=scale), f"mass x{scale:.2f}"
    motor = int(rng.integers(4))
    efficiency = [1.0] * 4
    efficiency[motor] = float(rng.uniform(0.7, 1.0))
    return (PlantChange(at_s, motor_efficiency=tuple(efficiency)),
            f"motor {motor + 1} at {efficiency[motor]:.2f}")


def fly_one(job: tuple) -> dict:
    """One run; ``job`` is (seed, duration_s, smesc_on, adversarial[, state]), ``state``
    (default False: the sensors) the paper's measured-state loop."""
    seed, duration_s, smesc_on, adversarial, *rest = job
    state = bool(rest[0]) if rest else False
    scenario = load_scenario("smesc-tune", seed=seed)
    change, label = plant_change(seed, duration_s / 2.0)
    scenario = replace(scenario, duration_s=duration_s, plant=(PlantChange(0.0), change))
    store = ParamStore(ParamSchema.load())
    if smesc_on:
        store.set("SMESC_EN", 1)
        if adversarial:
            # the most aggressive settings the params allow
            store.set("SMESC_K", float(store.schema["SMESC_K"].max))
            store.set("SMESC_BETA", float(store.schema["SMESC_BETA"].min))
    scenario = on_the_state_loop(scenario, store) if state else replace(scenario, sensors=True)
    sim, stack = fly_in_process(scenario, store)
    record = sim.record
    tilt = np.maximum(np.abs(record[:, COL["roll_rad"]]), np.abs(record[:, COL["pitch_rad"]]))
    altitude = -record[:, COL["down_m"]]
    finite = bool(np.isfinite(record).all())
    highest = HOVER_M + (excitation_above_hover(store) if smesc_on else 0.0)
    violation = (not finite or float(np.nanmax(tilt)) > TILT_LIMIT_RAD
                 or float(np.nanmin(altitude)) < HOVER_M - ALTITUDE_BAND_M
                 or float(np.nanmax(altitude)) > highest + ALTITUDE_BAND_M)
    in_bounds, reverts = True, 0
    session = stack.autotune_session()
    if session is not None:
        for axis, smesc in session.axes.items():
            for record_gains in session.records[axis].gains_history:
                in_bounds &= all(lo - 1e-12 <= g <= hi + 1e-12
                                 for g, lo, hi in zip(record_gains, smesc.lower, smesc.upper))
            reverts += session.records[axis].reverts
        for names in GAIN_PARAMS.values():
            for name in names:
                defn = store.schema[name]
                in_bounds &= defn.min <= store.get(name) <= defn.max
    return {"seed": seed, "change": label, "smesc": smesc_on, "loop": "state" if state else "sensors",
            "violation": violation,
            "max_tilt_deg": math.degrees(float(np.nanmax(tilt))) if finite else None,
            "altitude_range_m": [float(np.nanmin(altitude)), float(np.nanmax(altitude))] if finite else None,
            "gains_in_bounds": in_bounds, "reverts": reverts}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--duration", type=float, default=30.0, help="simulated s per run")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--executor", default="local", metavar="local|dask://HOST:PORT",
                        help="where the runs fly: a local process pool or a Dask cluster")
    parser.add_argument("--adversarial", action="store_true", default=True,
                        help="SMESC_K and SMESC_BETA at their most aggressive bounds (default)")
    parser.add_argument("--paper-settings", dest="adversarial", action="store_false",
                        help="SMESC with its default settings instead")
    parser.add_argument("--state", action="store_true",
                        help="fly the paper's measured-state model (SYS_EST_SRC 0) instead of the sensors")
    parser.add_argument("--json", default=None, help="write the runs as JSON (- for stdout)")
    args = parser.parse_args(argv)
    if args.runs < 1 or args.duration <= 4.0 or args.workers < 1:
        parser.error("need --runs >= 1, --duration > 4 and --workers >= 1")
    jobs = [(args.seed + i, args.duration, on, args.adversarial, args.state)
            for i in range(args.runs) for on in (False, True)]
    t0 = time.perf_counter()
    with open_executor(args.executor, args.workers) as pool:
        results = list(pool.map(fly_one, jobs))
    wall = time.perf_counter() - t0
    off = [r for r in results if not r["smesc"]]
    on = [r for r in results if r["smesc"]]
    rate = lambda rows: sum(r["violation"] for r in rows) / len(rows)   # noqa: E731
    both = sum(a["violation"] and b["violation"] for a, b in zip(off, on))
    loop = "the paper's measured state (--state)" if args.state else "the sensors"
    print(f"loop: {loop}")
    print(f"| runs | SMESC off: envelope violations | SMESC on ({'adversarial' if args.adversarial else 'default'} "
          f"settings) | violated only with SMESC on | only with SMESC off | gains in bounds | reverts | wall |")
    print("|---|---|---|---|---|---|---|---|")
    print(f"| {args.runs} × {args.duration:g} s | {sum(r['violation'] for r in off)} ({100 * rate(off):.1f} %) "
          f"| {sum(r['violation'] for r in on)} ({100 * rate(on):.1f} %) "
          f"| {sum(b['violation'] and not a['violation'] for a, b in zip(off, on))} "
          f"| {sum(a['violation'] and not b['violation'] for a, b in zip(off, on))} "
          f"| {'all' if all(r['gains_in_bounds'] for r in on) else 'NO'} "
          f"| {sum(r['reverts'] for r in on)} | {wall:.0f} s |")
    print(f"(both violated in {both} runs)")
    for label, rows in (("off", off), ("on", on)):
        ranges = [r["altitude_range_m"] for r in rows if r["altitude_range_m"] is not None]
        if ranges:
            print(f"altitude, SMESC {label}: lowest {min(lo for lo, _ in ranges):.2f} m, "
                  f"highest {max(hi for _, hi in ranges):.2f} m (hover at {HOVER_M:g} m)")
    if args.json:
        text = json.dumps({"settings": vars(args), "runs": results}, indent=1)
        if args.json == "-":
            print(text)
        else:
            with open(args.json, "w") as handle:
                handle.write(text)
    return 0 if all(r["gains_in_bounds"] for r in on) else 1


if __name__ == "__main__":
    sys.exit(main())
