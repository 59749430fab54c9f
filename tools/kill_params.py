#!/usr/bin/env python3
"""kill -9 the autopilot at random moments while a GCS sets params; count the kills survived.

Each kill: the autopilot (loopback, ephemeral ports, its --param-file) gets PARAM_SETs back to
back and is SIGKILLed after a random 20-400 ms; the params file must load with the strict
importer, hold the old or the new value of every param, and the restarted autopilot must serve
those values (autopilot/testing/param_kill_loop.py). Prints the figures; exit status 1 on any problem.

Usage: python -m tools.kill_params [--kills N] [--seed S] [--keep]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

from autopilot.sitl.supervisor import Supervisor
from autopilot.testing.param_kill_loop import run_kills  # the same loop the CI test runs


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=100, help="kills (default 100)")
    parser.add_argument("--seed", type=int, default=1, help="seed of params, values, delays")
    parser.add_argument("--min-delay", type=float, default=0.02, help="seconds (default 0.02)")
    parser.add_argument("--max-delay", type=float, default=0.4, help="seconds (default 0.4)")
    parser.add_argument("--keep", action="store_true", help="keep the work folder")
    args = parser.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix="kill-params-"))
    registry = Supervisor()

    def progress(report) -> None:
        if report.kills % 10 == 0:
            print(f"  {report.kills} kills, {report.survived} survived", file=sys.stderr,
                  flush=True)

    try:
        report = run_kills(registry, workdir / "vehicle", args.kills, seed=args.seed,
                           min_delay_s=args.min_delay, max_delay_s=args.max_delay,
                           progress=progress)
    finally:
        registry.cleanup()
    print(report.table())
    for problem in report.problems:
        print(f"problem: {problem}", file=sys.stderr)
    if args.keep:
        print(f"logs and params in {workdir}", file=sys.stderr)
    else:
        shutil.rmtree(workdir, ignore_errors=True)
    return 1 if report.problems or report.survived != report.kills else 0


if __name__ == "__main__":
    sys.exit(main())
