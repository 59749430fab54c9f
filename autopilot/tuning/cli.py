"""``quad-tune``: offline gain tuning on the batched closed loop (docs/smesc.md).

    quad-tune pso [--scenario paper-step] [--swarm 30] [--iters 50] [--seed 1]
                  [--out FILE] [--bounds-from params|FILE] [--params FILE] ...
    quad-tune smesc [--connect URL] [--axes roll,pitch,yaw,altitude] [--duration S]
                    [--map native|px4_rate|FILE] [--on-exit best|original] [--signing-key FILE]
                    --out DIR

``smesc`` tunes a flying vehicle from the ground over standard MAVLink
(:mod:`autopilot.tuning.ground_tuner`); the rest of this docstring is about ``pso``.

Runs the Clerc–Kennedy PSO of :mod:`autopilot.tuning.pso` (one swarm per axis, all particles
flown together by :mod:`autopilot.tuning.batch_eval`, on the scenario's loop: the sensors, as the
vehicle flies, unless the scenario says ``sensors: false`` or ``--state`` asks for the paper's
measured-state model), shows a progress bar on stderr, prints the
per-axis best ISE and gains, and writes a QGroundControl ``.params`` file holding every
param -- the base values (declared defaults, or ``--params``) with the tuned gains -- that
``quad-autopilot --params FILE`` and ``quad-sitl --tuner fixed --params FILE`` load.

``--bounds-from FILE``: a YAML (or JSON) mapping of gain param names to ``[low, high]``,
e.g. ``{ATT_ROLL_KP: [0.05, 1.5]}``; gains it does not name keep the default bounds
(``params``: [max(min, default/10), min(max, default·10)] of each declaration).

Exit codes: 0 done, 1 the run failed (bad scenario, params or bounds file), 2 bad usage.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import TextIO

import numpy as np
import yaml

from autopilot.core.control import AXES
from autopilot.tuning import ground_cli
from autopilot.tuning.executors import open_executor
from autopilot.tuning.pso import PsoConfig, TuneResult, apply_gains, gain_bounds, tune_gains
from params.names import GAIN_PARAMS
from params.schema import ParamError, ParamSchema
from params.store import ParamStore, load_file, save_atomic
from simlink.contract.scenario import Scenario, ScenarioError, load_scenario

DEFAULT_OUT = "pso_tuned.params"


class ProgressBar:
    """A plain-text progress line on a stream, redrawn with ``\\r`` (no dependency)."""

    def __init__(self, stream: TextIO, axes: tuple[str, ...], width: int = 30):
        self.stream = stream
        self.axes = axes
        self.width = width
        self.started = time.perf_counter()

    def __call__(self, done: int, total: int, best: np.ndarray) -> None:
        filled = round(self.width * done / total)
        elapsed = time.perf_counter() - self.started
        eta = elapsed / done * (total - done)
        costs = " ".join(f"{axis[:3]} {cost:.4g}" for axis, cost in zip(self.axes, best))
        self.stream.write(f"\r[{'#' * filled}{'.' * (self.width - filled)}] {done}/{total} "
                          f"{elapsed:5.1f}s eta {eta:5.1f}s | best ISE {costs}  ")
        if done == total:
            self.stream.write("\n")
        self.stream.flush()


def build_arg_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="quad-tune", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="method", required=True)
    pso = sub.add_parser("pso", help="Clerc–Kennedy constriction PSO (paper §4.2)",
                         description="Tune the roll/pitch/yaw/altitude PID gains by PSO on "
                                     "the batched closed loop; write a .params file.")
    pso.add_argument("--scenario", default="paper-step",
                     help="shipped scenario name or YAML path (attitude mode; default paper-step)")
    pso.add_argument("--swarm", type=int, default=30, help="particles per axis swarm (30)")
    pso.add_argument("--iters", type=int, default=50,
                     help="swarm evaluations, the initial one included (50)")
    pso.add_argument("--seed", type=int, default=1,
                     help="seed of the swarm and of the per-iteration noise seeds (1)")
    pso.add_argument("--out", default=DEFAULT_OUT, help=f"output .params file ({DEFAULT_OUT})")
    pso.add_argument("--bounds-from", default="params", metavar="params|FILE",
                     help="gain bounds: 'params' (declared min/max, narrowed to a decade "
                          "around the default) or a YAML/JSON file NAME: [low, high]")
    pso.add_argument("--params", "--base-params", dest="params", default=None,
                     help="QGroundControl .params file with the base values (start gains, "
                          "ATT_TILT_MAX, ...); default: the declared defaults")
    pso.add_argument("--axes", default=",".join(AXES),
                     help=f"comma-separated axes to tune (default {','.join(AXES)})")
    pso.add_argument("--duration", type=float, default=None,
                     help="override the scenario's duration, s (short runs for smoke tests)")
    pso.add_argument("--workers", type=int, default=1,
                     help="processes per batch (1; 0 = all CPUs; pays off for large swarms)")
    pso.add_argument("--executor", default=None, metavar="local|dask://HOST:PORT",
                     help="run each iteration's batch on a local process pool or a Dask "
                          "cluster (split in --workers parts; default: in this process)")
    pso.add_argument("--json", default=None, metavar="FILE",
                     help="also write the result (gains, ISE, history) as JSON")
    pso.add_argument("--quiet", action="store_true", help="no progress bar")
    pso.add_argument("--state", action="store_true",
                     help="tune on the paper's measured-state model (its §4.1) instead of the "
                          "scenario's loop (the sensors, as the vehicle flies, unless it says "
                          "sensors: false)")
    smesc = sub.add_parser("smesc", help="SMESC on a flying MAVLink vehicle's gains, from the ground",
                           description="Tune a running vehicle's PID gains by SMESC over "
                                       "standard MAVLink (offboard steps, telemetry, PARAM_SET); "
                                       "see docs/ground_tuner.md.")
    ground_cli.add_arguments(smesc)
    return parser


def _load_bounds_file(path: str) -> dict[str, tuple[float, float]]:
    text = Path(path).read_text(encoding="utf-8")
    raw = yaml.safe_load(text)            # YAML is a superset of JSON
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: expected a mapping NAME: [low, high]")
    out = {}
    for name, pair in raw.items():
        if (not isinstance(pair, (list, tuple)) or len(pair) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in pair)):
            raise ValueError(f"{path}: {name} must be [low, high], got {pair!r}")
        out[str(name)] = (float(pair[0]), float(pair[1]))
    return out


def _format_gains(values) -> str:
    return ", ".join(f"{v:.5g}" for v in values)


def base_store(base_params: str | Path | None) -> ParamStore:
    """The declared defaults, with a QGroundControl ``.params`` file's values if given."""
    store = ParamStore(ParamSchema.load())
    if base_params:
        load_file(store, base_params)
    return store


def tune_params_file(scenario: Scenario, base_params: str | Path | None, out: str | Path,
                     config: PsoConfig, axes: tuple[str, ...] = AXES,
                     bounds_overrides: dict[str, tuple[float, float]] | None = None,
                     workers: int = 1, executor=None, progress=None,
                     sensors: bool | None = None) -> TuneResult:
    """PSO on ``scenario`` from the base params; the base params with the tuned gains are
    written to ``out`` (QGroundControl format, every param). The library call behind
    ``quad-tune pso``, ``quad-sitl --tuner pso`` and the experiments."""
    store = base_store(base_params)
    bounds = gain_bounds(store.schema, bounds_overrides, axes)
    result = tune_gains(scenario, store.values(), bounds, config, axes, workers, progress,
                        executor=executor, sensors=sensors)
    apply_gains(store, result.gains)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_atomic(store, out)
    return result


def pso_report(result: TuneResult, scenario: Scenario, config: PsoConfig,
               base_params: str | Path | None, out: str | Path) -> str:
    """The per-axis table ``quad-tune pso`` prints."""
    lines = [f"PSO on {scenario.name}: {result.flights} flights of {scenario.duration_s:g} s in "
             f"{result.wall_time_s:.1f} s (seed {config.seed})",
             "| axis | best ISE (search) | ISE tuned (scenario seed) | ISE base | Kp, Ki, Kd tuned "
             "| Kp, Ki, Kd base |",
             "|---|---|---|---|---|---|"]
    base_values = base_store(base_params)
    for axis in result.axes:
        base = [base_values.get(name) for name in GAIN_PARAMS[axis]]
        lines.append(f"| {axis} | {result.best_ise[axis]:.5g} | {result.validation_ise[axis]:.5g} "
                     f"| {result.default_ise[axis]:.5g} | {_format_gains(result.gains[axis])} "
                     f"| {_format_gains(base)} |")
    lines.append(f"wrote {out}")
    return "\n".join(lines)


def run_pso(args, stderr: TextIO, stdout: TextIO) -> int:
    axes = tuple(a.strip() for a in args.axes.split(",") if a.strip())
    unknown = [a for a in axes if a not in AXES]
    if unknown or not axes:
        raise ValueError(f"--axes: unknown {unknown}; choose from {','.join(AXES)}")
    scenario = load_scenario(args.scenario, seed=None)
    if args.duration is not None:
        if not args.duration > 0.0 or not math.isfinite(args.duration):
            raise ValueError("--duration must be a positive number of seconds")
        scenario = replace(scenario, duration_s=args.duration)
    overrides = None if args.bounds_from == "params" else _load_bounds_file(args.bounds_from)
    config = PsoConfig(swarm_size=args.swarm, iterations=args.iters, seed=args.seed)
    sensors = False if args.state else None
    progress = None if args.quiet else ProgressBar(stderr, axes)
    if progress is not None:
        stderr.write(f"quad-tune pso: {scenario.name} ({scenario.duration_s:g} s), swarm "
                     f"{config.swarm_size} x {config.iterations} iterations, axes "
                     f"{', '.join(axes)}, on the "
                     f"{'sensor' if scenario.sensors and not args.state else 'state'} loop\n")
    out = Path(args.out)
    if args.executor is None:
        result = tune_params_file(scenario, args.params, out, config, axes, overrides,
                                  args.workers, progress=progress, sensors=sensors)
    else:
        with open_executor(args.executor, max(args.workers, 1)) as executor:
            result = tune_params_file(scenario, args.params, out, config, axes, overrides,
                                      max(args.workers, 1), executor, progress, sensors)
    print(pso_report(result, scenario, config, args.params, out), file=stdout)
    if args.json:
        doc = {
            "scenario": scenario.name, "duration_s": scenario.duration_s,
            "swarm": config.swarm_size, "iterations": config.iterations, "seed": config.seed,
            "chi": config.chi, "c1": config.c1, "c2": config.c2,
            "wall_time_s": result.wall_time_s, "flights": result.flights,
            "params_file": str(out),
            "axes": {axis: {
                "gains": result.gains[axis].tolist(),
                "params": dict(zip(GAIN_PARAMS[axis], result.gains[axis].tolist())),
                "best_ise": result.best_ise[axis],
                "validation_ise": result.validation_ise[axis],
                "base_ise": result.default_ise[axis],
                "bounds": [result.bounds[axis][0].tolist(), result.bounds[axis][1].tolist()],
                "history": result.history[axis].tolist(),
            } for axis in result.axes},
            "iteration_seeds": result.extra.get("iteration_seeds", []),
        }
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_arg_parser()
    args = parser.parse_args(argv)
    if args.method == "smesc":
        return ground_cli.run_cli(args, sys.stdout, sys.stderr)
    if args.method == "pso":
        if args.swarm < 2 or args.iters < 1:
            parser.error("--swarm must be >= 2 and --iters >= 1")
        if args.seed < 0:
            parser.error("--seed must be non-negative")
        try:
            return run_pso(args, sys.stderr, sys.stdout)
        except (ScenarioError, ParamError, ValueError, OSError) as exc:
            print(f"quad-tune: {exc}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print("\nquad-tune: interrupted", file=sys.stderr)
            return 130
    parser.error(f"unknown method {args.method}")
    return 2


if __name__ == "__main__":
    sys.exit(main())
