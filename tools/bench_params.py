#!/usr/bin/env python3
"""Param protocol timings on loopback: full PARAM_REQUEST_LIST download and PARAM_SET round trip.

Starts a simulator + autopilot (ephemeral ports, ground-idle), talks to it as a pymavlink GCS,
and prints median/max wall times. Usage: python -m tools.bench_params [--sets N] [--lists N]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from autopilot.sitl.supervisor import Supervisor
from autopilot.testing.live_vehicle import LiveVehicle  # the same process harness the tests use)
from params.schema import ParamSchema


class ParamBenchError(RuntimeError):
    """An echo or a list download was lost: the timing would mean nothing."""


def param_set_times(vehicle: LiveVehicle, sets: int) -> list[float]:
    """Wall seconds of each PARAM_SET -> PARAM_VALUE echo round trip (ATT_ROLL_KP)."""
    times = []
    for i in range(sets):
        value = 0.25 + 0.001 * (i % 10 + 1)
        t0 = time.perf_counter()
        vehicle.param_set("ATT_ROLL_KP", value)
        echo = vehicle.recv("PARAM_VALUE", 2, lambda m, v=value: m.param_id == "ATT_ROLL_KP"
                            and abs(m.param_value - v) < 1e-6, heartbeat=False)
        if echo is None:
            raise ParamBenchError("PARAM_SET echo lost")
        times.append(time.perf_counter() - t0)
    return times


def param_list_times(vehicle: LiveVehicle, lists: int, count: int) -> list[float]:
    """Wall seconds of each full PARAM_REQUEST_LIST download (``count`` params)."""
    times = []
    for _ in range(lists):
        vehicle.drain()
        t0 = time.perf_counter()
        vehicle.gcs.mav.param_request_list_send(1, 1)
        seen = set()
        while len(seen) < count:
            msg = vehicle.recv("PARAM_VALUE", 2, heartbeat=False)
            if msg is None:
                raise ParamBenchError(f"list download incomplete: {len(seen)}/{count}")
            seen.add(msg.param_index)
        times.append(time.perf_counter() - t0)
    return times


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=50)
    parser.add_argument("--lists", type=int, default=5)
    args = parser.parse_args()
    count = len(ParamSchema.load())
    registry = Supervisor()
    try:
        vehicle = LiveVehicle(registry, Path(tempfile.mkdtemp(prefix="bench-params-")))
        try:
            set_times = param_set_times(vehicle, args.sets)
            list_times = param_list_times(vehicle, args.lists, count)
        except ParamBenchError as exc:
            print(exc, file=sys.stderr)
            return 1
        print(f"| benchmark | median | max | runs |\n|---|---|---|---|\n"
              f"| PARAM_REQUEST_LIST ({count} params) | {statistics.median(list_times) * 1e3:.1f} ms "
              f"| {max(list_times) * 1e3:.1f} ms | {args.lists} |\n"
              f"| PARAM_SET → PARAM_VALUE echo | {statistics.median(set_times) * 1e3:.2f} ms "
              f"| {max(set_times) * 1e3:.2f} ms | {args.sets} |")
    finally:
        registry.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
