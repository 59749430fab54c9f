"""The shipped roll/pitch defaults' trade: surviving a sudden motor loss against how far
above the optimum the tuning flight starts.

A tuning flight's J best / first on roll and pitch cannot fall below the window cost of the
best gains over the window cost of the gains it starts from. Weak defaults leave a long way
down (a steep cost curve) but may not hold the vehicle when a motor suddenly loses thrust;
stiff defaults hold it and leave less to gain. This tool measures both for the old defaults
(0.25, 0.05, 0.05), for the shipped ones scaled along their ray, and for the campaign's PSO
gains:

* **motor loss**: smesc-tune's hover at 5 m (its noise, SMESC off), one motor's thrust cut by
  ``--loss`` at 2 s, each of the four motors in turn; the worst tilt acos(cos φ cos θ) and the
  lowest altitude over the four, 8 s in all ("lost" if the vehicle tips past 90° or diverges);
* **window cost**: the tuner's roll windows (5° steps every 1 s from smesc-tune's hover,
  scored with the session's own cost), the mean over 10 windows, and its ratio to PSO's
  gains' on the same windows: the lowest J best / first a tuning flight from these
  defaults can show on roll if it ends at PSO's optimum;
* **evaluation**: roll's ISE on paper-step-nodist (seed 7) relative to PSO's roll gains.

Batched: the same controller and physics as the SITL (``autopilot.tuning.batch_eval``).

    python -m tools.default_gains_tradeoff [--pso docs/results/campaign-state/pso-nominal.json]
                                           [--scales 0.25,0.4,0.5,0.6,0.75,1,1.5] [--loss 0.3]
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from autopilot.tuning.batch_eval import evaluate
from params.names import GAIN_PARAMS
from params.schema import ParamSchema
from simlink.contract.scenario import PlantChange, load_scenario
from tools.altitude_step_size import eval_ise, window_costs

OLD_DEFAULTS = (0.25, 0.05, 0.05)       # the roll/pitch defaults before issue 10
LOSS_AT_S = 2.0
FLIGHT_S = 8.0
WINDOW_S = 1.0                          # SMESC_WIN_T
STEP_RAD = math.radians(5.0)            # SMESC_EXC_ATT


def motor_loss(gains: np.ndarray, loss: float, seed: int = 11,
               flight_s: float = FLIGHT_S) -> tuple[np.ndarray, np.ndarray]:
    """(worst tilt in deg, lowest altitude in m) over the four motors, per gain set (roll and
    pitch both flying the set), the motor losing ``loss`` at 2 s of a ``flight_s`` flight;
    inf / -inf where the vehicle was lost."""
    base = replace(load_scenario("smesc-tune", seed=seed), duration_s=flight_s)
    tilt = np.zeros(len(gains))
    low = np.full(len(gains), np.inf)
    for motor in range(4):
        efficiency = [1.0] * 4
        efficiency[motor] = 1.0 - loss
        scenario = replace(base, plant=(PlantChange(0.0), PlantChange(LOSS_AT_S, motor_efficiency=tuple(efficiency))))
        result = evaluate(scenario, {"roll": gains, "pitch": gains}, seeds=seed, record=True, record_every=5)
        roll, pitch = result.responses["roll"], result.responses["pitch"]
        with np.errstate(invalid="ignore"):
            t = np.degrees(np.arccos(np.clip(np.cos(roll) * np.cos(pitch), -1.0, 1.0)))
        lost = result.diverged | ~np.all(np.isfinite(t), axis=0)
        worst = np.where(lost, np.inf, np.nanmax(np.where(np.isfinite(t), t, 0.0), axis=0))
        lowest = np.where(lost, -np.inf, np.nanmin(result.responses["altitude"], axis=0))
        tilt = np.maximum(tilt, worst)
        low = np.minimum(low, lowest)
    return tilt, low


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pso", type=Path, default=Path("docs/results/campaign-state/pso-nominal.json"),
                        help="the campaign's PSO result (its roll gains are the optimum)")
    parser.add_argument("--scales", default="0.25,0.4,0.5,0.6,0.75,1,1.5",
                        help="multiples of the shipped roll/pitch defaults")
    parser.add_argument("--loss", type=float, default=0.3, help="thrust lost by one motor (0..1)")
    parser.add_argument("--seed", type=int, default=3, help="noise seed of the window flights")
    args = parser.parse_args(argv)
    if not 0.0 < args.loss < 1.0:
        parser.error("--loss must be in (0, 1)")
    scales = [float(v) for v in args.scales.split(",")]
    schema = ParamSchema.load()
    shipped = np.array([float(schema[n].default) for n in GAIN_PARAMS["roll"]])
    pso = np.array(json.loads(args.pso.read_text())["result"]["gains"]["roll"], dtype=float)
    labels = ["old defaults"] + [f"{s:g} x shipped" for s in scales] + ["PSO"]
    gains = np.vstack([OLD_DEFAULTS] + [s * shipped for s in scales] + [pso])
    tilt, low = motor_loss(gains, args.loss)
    window = window_costs(gains, STEP_RAD, WINDOW_S, 11, args.seed, "roll")
    ev = eval_ise(gains, "roll")
    print(f"| roll/pitch Kp, Ki, Kd | worst tilt, {args.loss:.0%} loss of one motor | lowest altitude "
          "| roll window cost | PSO's window cost / this (floor of J best / first) | eval ISE / PSO's |")
    print("|---|---|---|---|---|---|")
    for i, label in enumerate(labels):
        kp, ki, kd = gains[i]
        lost = not math.isfinite(tilt[i]) or tilt[i] >= 90.0
        tilt_text = "lost" if lost else f"{tilt[i]:.1f}°"
        low_text = "—" if lost else f"{low[i]:.2f} m"
        print(f"| {label}: {kp:.4g}, {ki:.4g}, {kd:.4g} | {tilt_text} | {low_text} | {window[i]:.4g} "
              f"| {window[-1] / window[i]:.2f} | {ev[i] / ev[-1]:.2f}× |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
