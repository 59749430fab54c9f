"""The best an axis's own gains can do, given the other axes' gains: is a campaign ratio the
tuner's or the coupling's?

paper-step-nodist steps roll, pitch, yaw and the 5 m climb at once, so an axis's ISE there
depends on the other axes' gains too (the climb and the roll/pitch steps take the motor
headroom yaw needs at its step). For each session of a ``quad-experiment smesc-campaign``
result, this tool keeps the session's gains on every other axis and searches the axis's own
(Kp, Ki, Kd) on the evaluation flight itself (paper-step-nodist, the campaign's evaluation
seed): seeded random search in log-gain space inside the params' bounds, then a local
refinement around the best. It prints, per session, the session's ratio to PSO's ISE, the
ratio with PSO's gains on that axis, and the best ratio any gains on that axis reach. When the
best is above a target, no tuning of that axis alone can reach it. It flies the campaign's
loop (``settings.loop`` of campaign.json: the sensors, or the paper's measured state).

    python -m tools.coupling_oracle docs/results/campaign-state [--axes yaw] [--duration 180]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from autopilot.tuning.batch_eval import evaluate
from params.names import GAIN_PARAMS
from params.schema import ParamSchema
from simlink.contract.scenario import load_scenario

AXES = tuple(GAIN_PARAMS)


def log_bounds(axis: str) -> tuple[np.ndarray, np.ndarray]:
    """The campaign's PSO bounds: [max(min, default/10), max] per gain."""
    schema = ParamSchema.load()
    names = GAIN_PARAMS[axis]
    lo = [max(float(schema[n].min), 0.1 * float(schema[n].default)) for n in names]
    hi = [float(schema[n].max) for n in names]
    return np.log(lo), np.log(hi)


def best_for_axis(scenario, seed: int, others: dict, axis: str, samples: int,
                  rng: np.random.Generator, start=(), sensors: bool = False) -> tuple[float, np.ndarray]:
    """Lowest ISE on ``axis`` over its gains (``start``: gain sets tried first), the other
    axes on ``others``; ``sensors``: on the sensor loop (else the paper's measured state)."""
    lo, hi = log_bounds(axis)
    fixed = {a: np.tile(np.asarray(others[a], dtype=float), (samples, 1)) for a in AXES if a != axis}
    candidates = np.exp(rng.uniform(lo, hi, size=(samples, 3)))
    for i, gains in enumerate(start):
        candidates[i] = gains
    best_ise, best = math.inf, None
    for spread in (None, 0.3, 0.1):
        if spread is not None:
            candidates = best * np.exp(rng.normal(0.0, spread, size=(samples, 3)))
            candidates = np.clip(candidates, np.exp(lo), np.exp(hi))
            candidates[0] = best
        ise = evaluate(scenario, {**fixed, axis: candidates}, seeds=seed, sensors=sensors).ise[axis]
        k = int(np.nanargmin(ise))
        if ise[k] < best_ise:
            best_ise, best = float(ise[k]), candidates[k].copy()
    return best_ise, best


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("campaign", type=Path, help="a smesc-campaign output folder")
    parser.add_argument("--axes", default="yaw")
    parser.add_argument("--duration", type=float, default=None, help="only sessions of this length (s)")
    parser.add_argument("--samples", type=int, default=200, help="gain sets per search round")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    axes = [a.strip() for a in args.axes.split(",")]
    if any(a not in AXES for a in axes) or args.samples < 2:
        parser.error(f"--axes from {', '.join(AXES)}; --samples >= 2")
    doc = json.loads((args.campaign / "campaign.json").read_text())
    settings = doc["settings"]
    seed = int(settings["eval_seed"])
    sensors = settings.get("loop", "state") == "sensors"      # the campaign's loop
    scenario = load_scenario(settings["eval_scenario"], seed=seed)
    pso = doc["pso"]["nominal"]["gains"]
    pso_ise = doc["references"]["nominal"]["pso"]
    rng = np.random.default_rng(args.seed)
    sessions = [s for s in doc["sessions"] if s["vehicle"] == "nominal" and s["start"] == "defaults"
                and (args.duration is None or s["duration_s"] == args.duration)]
    print(f"{settings['eval_scenario']} (seed {seed}): ratio to PSO's ISE; the other axes on the session's gains")
    print()
    print("| duration | seed | axis | session | PSO's gains on the axis | best gains on the axis | best (Kp, Ki, Kd) |")
    print("|---|---|---|---|---|---|---|")
    for session in sessions:
        for axis in axes:
            (with_pso,) = [evaluate(scenario, {a: np.asarray([session["gains"][a] if a != axis else pso[a]],
                                                             dtype=float) for a in AXES},
                                    seeds=seed, sensors=sensors).ise[axis]]
            best_ise, best = best_for_axis(scenario, seed, session["gains"], axis, args.samples, rng,
                                           start=(session["gains"][axis], pso[axis]), sensors=sensors)
            print(f"| {session['duration_s']:g} s | {session['seed']} | {axis} "
                  f"| {session['ise'][axis] / pso_ise[axis]:.2f}× | {float(with_pso[0]) / pso_ise[axis]:.2f}× "
                  f"| {best_ise / pso_ise[axis]:.2f}× | {', '.join(f'{v:.3g}' for v in best)} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
