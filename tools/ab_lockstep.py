#!/usr/bin/env python3
"""Lockstep speed of two git revisions side by side: alternating `quad-sitl` runs, so both
see the same machine load (on a shared VM a figure measured minutes apart means little).

    python tools/ab_lockstep.py 7d20e38 HEAD            # --tuner fixed, 4 runs each
    python tools/ab_lockstep.py 7d20e38 HEAD --smesc    # the SMESC-on tuning flight (10 s)

Each revision is checked out in a temporary git worktree and run from it (PYTHONPATH), with
the installed dependencies of this environment. Prints the median real-time factor and the
runs of each.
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


def run_once(tree: Path, smesc: bool) -> float:
    out = Path(tempfile.mkdtemp(prefix="ab-sitl-"))
    argv = [sys.executable, "-m", "autopilot.sitl", "--out", str(out), "--sim-port", "0",
            "--gcs-port", "0", "--api-port", "0"]
    argv += ["--tune-duration", "10", "--duration", "1"] if smesc else ["--tuner", "fixed"]
    # cwd outside both trees: `python -m` puts the cwd first on sys.path
    subprocess.run(argv, env=dict(os.environ, PYTHONPATH=str(tree)), cwd=out, check=True,
                   capture_output=True)
    result = out / "smesc-tune" / "sim_result.json" if smesc else out / "sim_result.json"
    return json.loads(result.read_text())["real_time_factor"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("revisions", nargs=2, help="two git revisions (e.g. 7d20e38 HEAD)")
    parser.add_argument("--runs", type=int, default=4, help="runs of each (default 4)")
    parser.add_argument("--smesc", action="store_true",
                        help="measure the SMESC tuning flight instead of --tuner fixed")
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
            for _ in range(args.runs):
                for i, tree in enumerate(trees):
                    results[i].append(run_once(tree, args.smesc))
        finally:
            for tree in trees:
                subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force",
                                str(tree)], check=False)
    flight = "SMESC tuning flight" if args.smesc else "quad-sitl --tuner fixed"
    for rev, values in zip(args.revisions, results):
        print(f"{rev}: {flight} median {statistics.median(values):.1f}x  "
              f"({', '.join(f'{v:.1f}' for v in values)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
