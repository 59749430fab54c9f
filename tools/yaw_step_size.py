"""How the size of SMESC's yaw excitation decides which gains its windows prefer.

Yaw torque comes from rotor drag only, so the yaw loop saturates early: a large yaw step is
flown partly at the torque limit (and the mixer's yaw headroom), where the window cost ranks
gains by how they behave saturated, while the evaluation's yaw step (paper-step-nodist) is
flown during the 5 m climb. A small step stays linear but its cost sits closer to the noise.
This tool measures the trade: it flies the session's yaw windows (hover at 5 m in
smesc-tune's noise, the yaw set-point flipping by ±A/2 every ``--window`` seconds, as the
session's excitation does) for random yaw gain sets inside the params' bounds, scores each
window with the session's own cost (:func:`autopilot.vehicle.autotune.predicted_step_cost`),
and flies paper-step-nodist (seed 7) with the same gains. Per step size A it prints the rank
correlation of window cost and evaluation ISE, over all sets and over the evaluation's best
quarter (where the tuner ends up), what the set the windows prefer costs on the
evaluation relative to the best set, and the noise of ln J: its standard deviation over
``--noise-seeds`` noise seeds, one window each, at the evaluation's best set (what β must
exceed, params/NOTES.md). The other axes fly their default gains. Batched: the
same controller and physics as the SITL (``autopilot.tuning.batch_eval``).

    python -m tools.yaw_step_size [--sizes 5,10,15,20,30] [--random 200] [--window 1.5]
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from scipy.stats import spearmanr

from autopilot.tuning.batch_eval import independent_seeds
from tools.altitude_step_size import eval_ise, random_gains, window_costs


def study(sizes_deg: list[float], n: int, window_s: float, windows: int, seed: int,
          noise_seeds: int = 40) -> list[tuple]:
    """Rows (A deg, rank corr. all, rank corr. best quarter, preferred set's eval / best,
    std of ln J over ``noise_seeds`` single windows at the best set)."""
    gains = random_gains(n, seed, "yaw")
    ev = eval_ise(gains, "yaw")
    best_quarter = np.argsort(ev)[: max(3, n // 4)]
    best = np.tile(gains[int(np.nanargmin(ev))], (noise_seeds, 1))
    seeds = independent_seeds(seed, noise_seeds)
    rows = []
    for size in sizes_deg:
        cost = window_costs(gains, math.radians(size), window_s, windows, seed, "yaw")
        ok = np.isfinite(cost) & np.isfinite(ev)
        rho_all = float(spearmanr(cost[ok], ev[ok]).statistic)
        q = best_quarter[ok[best_quarter]]
        rho_best = float(spearmanr(cost[q], ev[q]).statistic)
        pick = int(np.nanargmin(cost))
        noise = float(np.std(np.log(window_costs(best, math.radians(size), window_s, 2, seeds, "yaw"))))
        rows.append((size, rho_all, rho_best, float(ev[pick] / np.nanmin(ev)), noise))
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="5,10,15,20,30", help="step sizes A (deg)")
    parser.add_argument("--window", type=float, default=1.5, help="window length (s), SMESC_WIN_YAW")
    parser.add_argument("--windows", type=int, default=9)
    parser.add_argument("--random", type=int, default=200, help="random yaw gain sets")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--noise-seeds", type=int, default=40, help="noise seeds for the ln J noise")
    args = parser.parse_args(argv)
    sizes = [float(v) for v in args.sizes.split(",")]
    if (args.windows < 2 or args.random < 12 or args.noise_seeds < 2
            or not all(s > 0 and math.isfinite(s) for s in sizes)):
        parser.error("need --windows >= 2, --random >= 12, --noise-seeds >= 2 and positive step sizes")
    rows = study(sizes, args.random, args.window, args.windows, args.seed, args.noise_seeds)
    print(f"| step A | rank corr., {args.random} sets | rank corr., best quarter | "
          f"preferred set's eval ISE / best | ln J noise, {args.noise_seeds} seeds |")
    print("|---|---|---|---|---|")
    for size, rho_all, rho_best, ratio, noise in rows:
        print(f"| {size:g}° | {rho_all:.3f} | {rho_best:.3f} | {ratio:.3f}× | {noise:.4f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
