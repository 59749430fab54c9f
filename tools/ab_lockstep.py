#!/usr/bin/env python3
"""Lockstep speed of two git revisions side by side: alternating `quad-sitl` runs, so both
see the same machine load (on a shared VM a figure measured minutes apart means little).

    python -m tools.ab_lockstep 7d20e38 HEAD            # --tuner fixed, 4 runs each
    python -m tools.ab_lockstep 7d20e38 HEAD --smesc    # the SMESC-on tuning flight (10 s)
    python -m tools.ab_lockstep b5428a8 HEAD --inprocess  # per-step work, no sockets
    python -m tools.ab_lockstep 3f160ce HEAD --split      # each side's critical path, no sockets

Each revision is checked out in a temporary git worktree and run from it (PYTHONPATH), with
the installed dependencies of this environment. Prints the median real-time factor and the
runs of each, and the median per-step split (simulator, autopilot, link). ``--inprocess``
flies paper-step (10 s, default gains) in one process with each revision's in-process runner
instead, best of 3 per run, and prints microseconds per step:
the Python work of the simulator and the autopilot together, without the link and the
scheduling noise of two processes. ``--split`` splits that work as the two processes do
(smesc-tune on the sensors, SMESC on): each side's critical path and background.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run_once(tree: Path, smesc: bool) -> tuple[float, tuple[float, float, float]]:
    """One flight: its real-time factor and its per-step split (simulator, autopilot, link;
    microseconds: ``sim_result.json["step_wall_us"]`` and the autopilot's ``answer_wall_us``)."""
    out = Path(tempfile.mkdtemp(prefix="ab-sitl-"))
    argv = [sys.executable, "-m", "autopilot.sitl", "--out", str(out), "--sim-port", "0",
            "--gcs-port", "0", "--api-port", "0"]
    argv += ["--tune-duration", "10", "--duration", "1"] if smesc else ["--tuner", "fixed"]
    # cwd outside both trees: `python -m` puts the cwd first on sys.path
    subprocess.run(argv, env=dict(os.environ, PYTHONPATH=str(tree)), cwd=out, check=True,
                   capture_output=True)
    flight = out / "smesc-tune" if smesc else out
    result = json.loads((flight / "sim_result.json").read_text())
    split = result["step_wall_us"]
    answer = json.loads((flight / "autopilot_result.json").read_text())["answer_wall_us"]
    return result["real_time_factor"], (split["simulator"], answer,
                                        split["waiting_for_autopilot"] - answer)


# runs inside the revision's tree: the layout before the restructure (autopilot/inprocess.py,
# autopilot/param_store.py) and after it (autopilot/sitl/inprocess.py, params/store.py)
INPROCESS = """
import time
from dataclasses import replace
try:
    from autopilot.sitl.inprocess import fly_in_process
    from params.schema import ParamSchema
    from params.store import ParamStore
except ImportError:
    from autopilot.inprocess import fly_in_process
    from autopilot.param_store import ParamSchema, ParamStore
from simlink.contract.scenario import load_scenario
scenario = replace(load_scenario("paper-step"), duration_s=10.0)
best = float("inf")
for _ in range(3):
    t0 = time.perf_counter()
    fly_in_process(scenario, ParamStore(ParamSchema.load()))
    best = min(best, time.perf_counter() - t0)
print(best / scenario.step_count * 1e6)
"""


def run_split(tree: Path, steps: int = 20000) -> tuple[float, float, float, float]:
    """Microseconds per step: simulator critical path and background, autopilot critical
    path and background (:func:`tools.lockstep_split.critical_path`, this tree's kernel, run
    on the revision's product code, without the flight log)."""
    # (run_path: the kernel file as __main__, with the revision's tree, not this tools/, on
    # the import path)
    path = str(REPO / "tools" / "lockstep_split.py")
    kernel = f"import runpy, sys; sys.argv[1:] = ['{steps}']; runpy.run_path({path!r}, run_name='__main__')"
    done = subprocess.run([sys.executable, "-c", kernel], env=dict(os.environ, PYTHONPATH=str(tree)),
                          cwd=tempfile.gettempdir(), check=True, capture_output=True, text=True)
    split = json.loads(done.stdout.splitlines()[-1])
    return (split["sim_us"], split["sim_background_us"], split["autopilot_us"],
            split["autopilot_background_us"])


def run_inprocess(tree: Path) -> float:
    done = subprocess.run([sys.executable, "-c", INPROCESS], env=dict(os.environ, PYTHONPATH=str(tree)),
                          cwd=tempfile.gettempdir(), check=True, capture_output=True, text=True)
    return float(done.stdout.split()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("revisions", nargs=2, help="two git revisions (e.g. 7d20e38 HEAD)")
    parser.add_argument("--runs", type=int, default=4, help="runs of each (default 4)")
    parser.add_argument("--smesc", action="store_true",
                        help="measure the SMESC tuning flight instead of --tuner fixed")
    parser.add_argument("--inprocess", action="store_true",
                        help="measure the per-step work in one process (us per step)")
    parser.add_argument("--split", action="store_true",
                        help="measure each side's critical path and background work in one process "
                             "(smesc-tune on the sensors, SMESC on; us per step)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="ab-trees-") as root:
        trees = []
        for i, rev in enumerate(args.revisions):
            tree = Path(root) / f"tree{i}"
            subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-q",
                            str(tree), rev], check=True)
            trees.append(tree)
        try:
            results: list[list[float]] = [[], []]
            splits: list[list[tuple]] = [[], []]
            for _ in range(args.runs):
                for i, tree in enumerate(trees):
                    if args.inprocess:
                        results[i].append(run_inprocess(tree))
                        continue
                    if args.split:
                        sim, sim_bg, ap, ap_bg = run_split(tree)
                        results[i].append(sim + ap)
                        splits[i].append((sim, sim_bg, ap, ap_bg))
                        continue
                    rtf, split = run_once(tree, args.smesc)
                    results[i].append(rtf)
                    splits[i].append(split)
        finally:
            for tree in trees:
                subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force",
                                str(tree)], check=False)
    if args.inprocess:
        flight, unit = "in-process paper-step, us per step:", " us"
    elif args.split:
        flight, unit = "in-process smesc-tune (SMESC on), critical path us per step:", " us"
    else:
        flight = "SMESC tuning flight" if args.smesc else "quad-sitl --tuner fixed"
        unit = "x"
    for rev, values, split in zip(args.revisions, results, splits):
        per_step = ""
        if split and args.split:
            sim, sim_bg, ap, ap_bg = (statistics.median(s[j] for s in split) for j in range(4))
            per_step = (f"; simulator {sim:.1f} us (background {sim_bg:.1f}), autopilot {ap:.1f} us "
                        f"(background {ap_bg:.1f})")
        elif split:
            sim, ap, link = (statistics.median(s[j] for s in split) for j in range(3))
            per_step = f"; per step (medians): simulator {sim:.1f} us, autopilot {ap:.1f} us, link {link:.1f} us"
        print(f"{rev}: {flight} median {statistics.median(values):.1f}{unit}  "
              f"({', '.join(f'{v:.1f}' for v in values)}){per_step}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
