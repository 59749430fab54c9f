#!/usr/bin/env python3
"""Soak fuzz: a flying vehicle gets hundreds of thousands of fuzz datagrams on every port.

Starts quad-sim + quad-autopilot (ephemeral loopback ports), arms, takes off to 2.5 m and holds,
then sends seeded fuzz datagrams (autopilot/testing/fuzz.py: a mutator of valid pymavlink
frames of every message the vehicle handles, valid-CRC frames with absurd contents, spoofed sim
frames, raw garbage, floods) round robin to the GCS and API links, the autopilot's sim-link
socket and the simulator's port. Then checks, as the CI test does (autopilot/testing/fuzz_campaign.py):
both processes alive, simulated time advancing, altitude 2.5 ± 0.3 m, armed in hold, the whole
param list byte-identical, drops counted and reported. Prints the figures; exit status 1 if
anything was out of place.

Usage: python -m tools.fuzz_links [--datagrams N] [--seed S] [--rate HZ] [--rounds R] [--kinds]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from autopilot.sitl.supervisor import Supervisor
from autopilot.testing.fuzz_campaign import run_campaign  # the same harness the CI test uses


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datagrams", type=int, default=200_000,
                        help="fuzz datagrams per round (default 200000)")
    parser.add_argument("--seed", type=int, default=1, help="first round's seed (default 1)")
    parser.add_argument("--rounds", type=int, default=1,
                        help="rounds, each a fresh vehicle and the next seed (default 1)")
    parser.add_argument("--rate", type=float, default=4000.0,
                        help="paced datagrams per second between floods (default 4000)")
    parser.add_argument("--burst-every", type=int, default=1000,
                        help="a flood (unpaced) starts every this many datagrams (default 1000)")
    parser.add_argument("--burst-size", type=int, default=200, help="datagrams per flood")
    parser.add_argument("--speed-factor", type=float, default=4.0,
                        help="simulator speed factor (default 4)")
    parser.add_argument("--kinds", action="store_true", help="also print datagrams by kind")
    parser.add_argument("--keep", action="store_true", help="keep the work folder (logs)")
    args = parser.parse_args()
    failed = 0
    total = 0
    started = time.monotonic()
    for round_index in range(args.rounds):
        seed = args.seed + round_index
        workdir = Path(tempfile.mkdtemp(prefix=f"fuzz-links-{seed}-"))
        registry = Supervisor()
        last = [time.monotonic()]

        def progress(i: int, last=last, seed=seed) -> None:
            if time.monotonic() - last[0] >= 10.0:
                last[0] = time.monotonic()
                print(f"  seed {seed}: {i} datagrams sent", file=sys.stderr, flush=True)

        try:
            report = run_campaign(registry, workdir / "vehicle", args.datagrams, seed=seed,
                                  rate_hz=args.rate, burst_every=args.burst_every,
                                  burst_size=args.burst_size, speed_factor=args.speed_factor,
                                  wait_summary=True, progress=progress)
        finally:
            registry.cleanup()
        total += report.datagrams
        print(f"\n## round {round_index + 1}/{args.rounds}: seed {seed}, {report.datagrams} "
              f"datagrams ({report.redrawn} chance-valid mutations redrawn, {report.send_errors} "
              f"send errors), logs in {workdir if args.keep else '(removed)'}\n")
        print(report.table())
        if args.kinds:
            print()
            print(report.kinds_table())
        if report.problems:
            failed += 1
        if not args.keep:
            for path in sorted(workdir.rglob("*"), reverse=True):
                path.unlink() if path.is_file() else path.rmdir()
            workdir.rmdir()
    print(f"\n| rounds | datagrams tried | rounds with problems | wall time |\n|---|---|---|---|\n"
          f"| {args.rounds} | {total} | {failed} | {time.monotonic() - started:.0f} s |")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
