"""How low a sudden loss of thrust takes the vehicle while SMESC excites altitude.

Flies ``smesc-tune`` in-process (the SITL's code path, no sockets) with SMESC on, and makes the
vehicle ``--mass`` times heavier at ``--phases`` evenly spaced phases of the altitude
excitation's cycle (the second cycle, so the session is past its first window). Prints the
lowest and highest altitude of each run and the lowest of all. The default is the shipped
excitation, 4 m climbs with a ramp return in 6 s windows; ``--shape 0 --size 1.5 --window 3``
is the ±0.75 m square wave it replaced.

    python -m tools.mass_jump_phases [--shape 1 --size 4 --window 6] [--phases 16] [--mass 1.5]
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from autopilot.sitl.inprocess import fly_in_process
from autopilot.tuning.executors import open_executor
from autopilot.vehicle.autotune import STEP_OFFSETS
from params.schema import ParamSchema
from params.store import ParamStore
from simlink.contract.scenario import PlantChange, load_scenario
from simlink.simulator import RECORD_COLUMNS

DOWN = RECORD_COLUMNS.index("down_m")
AFTER_S = 8.0          # simulated time flown after the jump


def fly(job: tuple) -> tuple[float, float, float]:
    shape, size_m, window_s, mass, jump_s, seed = job
    scenario = load_scenario("smesc-tune", seed=seed)
    scenario = replace(scenario, duration_s=jump_s + AFTER_S,
                       plant=(PlantChange(0.0), PlantChange(jump_s, mass_scale=mass)))
    store = ParamStore(ParamSchema.load())
    for name, value in (("SMESC_EN", 1), ("SMESC_ALT_SHAPE", shape), ("SMESC_EXC_ALT", size_m),
                        ("SMESC_WIN_ALT", window_s)):
        store.set(name, value)
    sim, _ = fly_in_process(scenario, store)
    altitude = -sim.record[int(1.0 / scenario.dt_s):, DOWN]
    return jump_s, float(np.min(altitude)), float(np.max(altitude))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--shape", type=int, choices=(0, 1), default=1, help="SMESC_ALT_SHAPE")
    parser.add_argument("--size", type=float, default=4.0, help="SMESC_EXC_ALT (m)")
    parser.add_argument("--window", type=float, default=6.0, help="SMESC_WIN_ALT (s)")
    parser.add_argument("--mass", type=float, default=1.5, help="mass scale after the jump")
    parser.add_argument("--phases", type=int, default=16)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    if args.phases < 1 or args.workers < 1 or not (0.2 <= args.mass <= 5.0):
        parser.error("need --phases >= 1, --workers >= 1 and --mass in [0.2, 5]")
    first_s = STEP_OFFSETS["altitude"] * float(ParamSchema.load()["SMESC_WIN_T"].default)
    jobs = [(args.shape, args.size, args.window, args.mass,
             first_s + args.window * (1.0 + k / args.phases), args.seed) for k in range(args.phases)]
    with open_executor("local", args.workers) as pool:
        rows = list(pool.map(fly, jobs))
    print(f"smesc-tune (hover 5 m), SMESC on, SMESC_ALT_SHAPE {args.shape}, {args.size:g} m, "
          f"{args.window:g} s windows; mass x{args.mass:g} at:")
    print()
    print("| jump at (s) | phase in the cycle (s) | lowest altitude (m) | highest (m) |")
    print("|---|---|---|---|")
    for jump_s, low, high in rows:
        print(f"| {jump_s:.2f} | {(jump_s - first_s) % args.window:.2f} | {low:.2f} | {high:.2f} |")
    print()
    print(f"lowest of all: {min(r[1] for r in rows):.2f} m; highest: {max(r[2] for r in rows):.2f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
