"""How the size of SMESC's altitude excitation decides which gains its windows prefer.

The altitude loop is acceleration-limited (``ALT_ACC_MAX``): a large step is flown mostly
at the limit, and how early the loop brakes (Kd against the climb rate) decides its overshoot,
while a small step stays near the linear regime, where less damping gives a lower ISE. So the
gains that minimise a window's cost depend on the step the window flies, and only windows with
steps as large as the evaluation's 5 m climb prefer the gains that minimise its ISE.

This tool measures that. It flies the tuner's altitude windows (hover at 5 m in smesc-tune's
noise; the set-point flips between 5 ± A/2 every ``--window`` seconds, as the session's
excitation does) for a sweep of Kd at fixed Kp and Ki, scores each window with the session's
own cost (:func:`autopilot.vehicle.autotune.predicted_step_cost`), and flies paper-step-nodist
(seed 7) with the same gains. It prints, per step size A, the Kd the windows prefer, what that
Kd costs on the evaluation, and the rank correlation of window cost and evaluation ISE over
random altitude gains inside the params' bounds. Batched: the same controller and physics as
the SITL (``autopilot.tuning.batch_eval``).

    python -m tools.altitude_step_size [--kp 20 --ki 1.5] [--sizes 1.5,2,3,4,5] [--random 64]
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

import numpy as np
from scipy.stats import spearmanr

from autopilot.tuning.batch_eval import evaluate
from autopilot.vehicle.autotune import TAIL_FRACTION, predicted_step_cost
from params.names import GAIN_PARAMS
from params.schema import ParamSchema
from simlink.contract.scenario import load_scenario

FIRST_STEP_S = 1.0
EVAL_SEED = 7


def _setpoint_field(axis: str) -> str:
    return "altitude_m" if axis == "altitude" else f"{axis}_rad"


def window_scenario(size: float, window_s: float, windows: int, axis: str = "altitude"):
    """smesc-tune's hover with one axis's set-point flipping by ±size/2 around its hover
    value every ``window_s`` (``altitude`` in m, ``yaw`` in rad)."""
    base = load_scenario("smesc-tune")
    first = base.setpoints[0]
    field = _setpoint_field(axis)
    setpoints = [first]
    for i in range(windows):
        sign = 0.5 if i % 2 == 0 else -0.5
        setpoints.append(replace(first, t_s=FIRST_STEP_S + i * window_s,
                                 **{field: getattr(first, field) + sign * size}))
    return replace(base, setpoints=tuple(setpoints),
                   duration_s=FIRST_STEP_S + windows * window_s)


def window_costs(gains: np.ndarray, size: float, window_s: float, windows: int,
                 seed: int, axis: str = "altitude") -> np.ndarray:
    """Mean predicted step cost of the measured windows (the first, a half step, is a warm-up),
    one per gain set (rows of ``gains``: Kp, Ki, Kd of ``axis``)."""
    scenario = window_scenario(size, window_s, windows, axis)
    every = 10
    result = evaluate(scenario, {axis: gains}, seeds=seed, record=True, record_every=every)
    t = result.time_s
    response = result.responses[axis]
    dt = scenario.dt_s * every
    hover = getattr(scenario.setpoints[0], _setpoint_field(axis))
    costs = []
    for i in range(1, windows):
        t0 = FIRST_STEP_S + i * window_s
        inside = (t >= t0) & (t < t0 + window_s)
        reference = hover + (0.5 if i % 2 == 0 else -0.5) * size
        error = (reference - response[inside]) / size
        tail = t[inside] >= t0 + window_s * (1.0 - TAIL_FRACTION)
        costs.append([predicted_step_cost(float(np.sum(error[:, j] ** 2) * dt), inside.sum() * dt,
                                          float(np.sum(error[tail, j] ** 2) * dt), tail.sum() * dt)
                      for j in range(len(gains))])
    return np.mean(costs, axis=0)


def eval_ise(gains: np.ndarray, axis: str = "altitude") -> np.ndarray:
    scenario = load_scenario("paper-step-nodist", seed=EVAL_SEED)
    return evaluate(scenario, {axis: gains}, seeds=EVAL_SEED).ise[axis]


def random_gains(n: int, seed: int, axis: str = "altitude") -> np.ndarray:
    """Log-uniform gains of ``axis`` inside the params' bounds."""
    schema = ParamSchema.load()
    rng = np.random.default_rng(seed)
    lo = np.log([max(float(schema[p].min), 0.1 * float(schema[p].default)) for p in GAIN_PARAMS[axis]])
    hi = np.log([float(schema[p].max) for p in GAIN_PARAMS[axis]])
    return np.exp(rng.uniform(lo, hi, size=(n, 3)))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kp", type=float, default=20.0)
    parser.add_argument("--ki", type=float, default=1.5)
    parser.add_argument("--kd", default="3,4,5,6,7,8,9,10,12,14")
    parser.add_argument("--sizes", default="1.5,2,3,4,5", help="step sizes A (m)")
    parser.add_argument("--window", type=float, default=3.0, help="window length (s), SMESC_WIN_ALT")
    parser.add_argument("--windows", type=int, default=11)
    parser.add_argument("--random", type=int, default=64, help="random gain sets for the rank correlation")
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args(argv)
    kd = np.array([float(v) for v in args.kd.split(",")])
    sweep = np.stack([np.full(len(kd), args.kp), np.full(len(kd), args.ki), kd], axis=1)
    sizes = [float(v) for v in args.sizes.split(",")]
    if args.windows < 2 or not all(s > 0 and math.isfinite(s) for s in sizes):
        parser.error("need --windows >= 2 and positive step sizes")

    ev = eval_ise(sweep)
    best = int(np.argmin(ev))
    print(f"paper-step-nodist (5 m climb), Kp {args.kp:g}, Ki {args.ki:g}: ISE lowest at Kd {kd[best]:g} "
          f"({ev[best]:.4g}); relative to it, per Kd:")
    print("  Kd      " + " ".join(f"{v:6g}" for v in kd))
    print("  eval    " + " ".join(f"{v / ev[best]:6.3f}" for v in ev))
    rand = random_gains(args.random, args.seed) if args.random >= 3 else None
    rand_ev = eval_ise(rand) if rand is not None else None
    rows = []
    for size in sizes:
        cost = window_costs(sweep, size, args.window, args.windows, args.seed)
        pick = int(np.argmin(cost))
        print(f"  A {size:<4g}  " + " ".join(f"{v / cost[pick]:6.3f}" for v in cost))
        rho = math.nan
        if rand is not None:
            rand_cost = window_costs(rand, size, args.window, args.windows, args.seed)
            ok = np.isfinite(rand_cost) & np.isfinite(rand_ev)
            rho = float(spearmanr(rand_cost[ok], rand_ev[ok]).statistic)
        rows.append((size, kd[pick], ev[pick] / ev[best], rho))
    print()
    print(f"| step A (m) | Kd the windows prefer | its eval ISE / best | rank corr., {args.random} random gain sets |")
    print("|---|---|---|---|")
    for size, pick_kd, ratio, rho in rows:
        print(f"| {size:g} | {pick_kd:g} | {ratio:.3f}× | {rho:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
