#!/usr/bin/env python3
"""Issue 19's step measurement on a flying vehicle (PX4 or this autopilot), over MAVLink:
±6° OFFBOARD attitude square waves, one axis at a time, each set-point carrying the thrust of
the ground-side altitude hold (PX4 flies an ignored thrust as zero) and the roll/pitch trim of
the tuner's horizontal hold (:mod:`autopilot.gcs.drift_hold`: frozen in a stepped axis's
target, each step measured from where it was sent); per axis the normalized
ISE of ATTITUDE against the target (the tuner's cost: 1 s windows, the tail extrapolated to
10 s, :func:`autopilot.vehicle.autotune.predicted_step_cost`), the overshoot and the 10-90 %
rise time, medians over the steps. Each step is placed where ATTITUDE_TARGET echoes it.

    python -m tools.attitude_steps --connect udpin:127.0.0.1:14657 --out steps.json

The vehicle must hover (LOITER); it is left in LOITER. Prints one Markdown row per axis.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from autopilot.gcs.client import GcsClient, euler_to_quaternion
from autopilot.gcs.drift_hold import DriftHold
from autopilot.gcs.thrust_hold import ThrustHold
from autopilot.vehicle.autotune import predicted_step_cost
from simlink.contract.frames import quaternion_to_euler

AXES = ("roll", "pitch", "yaw")
PATTERN_DEG = (6.0, -6.0, 6.0, -6.0, 6.0, -6.0, 6.0)    # from level: the first is a half step
WINDOW_S = 1.0


class Flight:
    """Streams attitude + thrust set-points and records ATTITUDE / ATTITUDE_TARGET."""

    def __init__(self, client: GcsClient, hover: float):
        self.client = client
        self.hold = ThrustHold(hover)
        pos, att = client.state.local_position, client.state.attitude
        self.altitude_m, self.yaw = -pos.z, att.yaw
        self.target = [0.0, 0.0, self.yaw]
        self.drift = DriftHold()                 # the tuner's horizontal hold, as a trim
        self.measuring: int | None = None        # the axis whose target is frozen (its step)
        self.tilt = (0.0, 0.0)
        self.attitude: list[tuple[int, tuple[float, float, float]]] = []
        self.echoes: list[tuple[int, tuple[float, float, float]]] = []
        client.subscribe(self._on, ("ATTITUDE", "ATTITUDE_TARGET", "LOCAL_POSITION_NED"))
        client.add_poll_hook(self.send, 0.02)

    def _on(self, msg) -> None:
        kind = msg.get_type()
        if kind == "ATTITUDE":
            self.tilt = (msg.roll, msg.pitch)
            self.attitude.append((msg.time_boot_ms, (msg.roll, msg.pitch, msg.yaw)))
        elif kind == "LOCAL_POSITION_NED":
            self.hold.update(msg.time_boot_ms * 1e-3, -msg.z, -msg.vz, self.altitude_m)
            self.drift.update(msg.time_boot_ms * 1e-3, msg.x, msg.y, msg.vx, msg.vy, self.target[2])
        else:
            self.echoes.append((msg.time_boot_ms, quaternion_to_euler(*msg.q)))

    def trimmed(self, index: int) -> float:
        """An axis's target with the horizontal hold's trim (roll, pitch): live, but frozen in
        the target of the axis being stepped (its step is measured from where it was sent)."""
        if index == 2 or index == self.measuring:
            return self.target[index]
        return self.target[index] + self.drift.trim[index]

    def send(self) -> None:
        c = self.client
        c.send(c.conn.mav.set_attitude_target_encode(
            c.time_boot_ms(), c.target_system, c.target_component, 0b0000_0111,
            euler_to_quaternion(*(self.trimmed(i) for i in range(3))), 0.0, 0.0, 0.0,
            self.hold.thrust(*self.tilt)))

    def fly(self, seconds: float) -> None:
        """``seconds`` of vehicle time (ATTITUDE's clock)."""
        self.client.poll(0.05)
        start = self.attitude[-1][0]
        while self.attitude[-1][0] - start < seconds * 1000:
            self.client.poll(0.02)


def measure_axis(flight: Flight, axis: str) -> dict:
    index = AXES.index(axis)
    base = flight.target[index]
    costs, overshoots, rises = [], [], []
    previous = flight.trimmed(index)
    flight.measuring = index
    for k, step_deg in enumerate(PATTERN_DEG):
        goal = base + math.radians(step_deg) + (flight.drift.trim[index] if index < 2 else 0.0)
        flight.target[index] = goal
        sent = len(flight.echoes)
        flight.fly(WINDOW_S)
        echo = next((t for t, e in flight.echoes[sent:]
                     if abs(math.remainder(e[index] - goal, 2 * math.pi)) < math.radians(0.5)), None)
        if k == 0 or echo is None:
            previous = goal
            continue
        samples = [(t, a[index]) for t, a in flight.attitude if echo < t <= echo + WINDOW_S * 1000]
        size = goal - previous
        frac = [math.remainder(a - previous, 2 * math.pi) / size for _, a in samples]
        errors = [1.0 - f for f in frac]
        dt = [(b[0] - a[0]) * 1e-3 for a, b in zip(samples, samples[1:])]
        sq = [0.5 * (x * x + y * y) * d for x, y, d in zip(errors, errors[1:], dt)]
        tail = int(0.75 * len(sq))
        costs.append(predicted_step_cost(sum(sq), sum(dt), sum(sq[tail:]), sum(dt[tail:])))
        overshoots.append(max(0.0, (max(frac) - 1.0) * 100.0))
        t10 = next((t for (t, _), f in zip(samples, frac) if f >= 0.1), None)
        t90 = next((t for (t, _), f in zip(samples, frac) if f >= 0.9), None)
        if t10 is not None and t90 is not None:
            rises.append(t90 - t10)
        previous = goal
    flight.target[index] = base
    flight.measuring = None
    flight.fly(1.0)
    return {"ise": statistics.median(costs), "overshoot_pct": statistics.median(overshoots),
            "rise_ms": statistics.median(rises) if rises else None, "steps": len(costs)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--connect", default="udpin:0.0.0.0:14550")
    parser.add_argument("--axes", default=",".join(AXES))
    parser.add_argument("--label", default="")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    with GcsClient(args.connect) as client:
        for msg_id, interval in ((mavlink.MAVLINK_MSG_ID_ATTITUDE, 4000),
                                 (mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET, 4000),
                                 (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000)):
            client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval)
        thrusts = []
        sub = client.subscribe(lambda m: thrusts.append(m.thrust), ("ATTITUDE_TARGET",))
        client.poll(1.0)
        client.unsubscribe(sub)
        flight = Flight(client, statistics.median(t for t in thrusts if 0.05 < t < 0.95))
        flight.fly(0.5)
        client.set_mode("offboard")
        flight.fly(1.0)
        results = {}
        for axis in args.axes.split(","):
            results[axis] = measure_axis(flight, axis)
        client.set_mode("hold")
        time.sleep(0.5)
        for msg_id in (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET,
                       mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
            client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 0)
    for axis, r in results.items():
        rise = "—" if r["rise_ms"] is None else f"{r['rise_ms']:.0f} ms"
        print(f"| {args.label} | {axis} | {r['ise']:.4f} | {r['overshoot_pct']:.1f} % | {rise} |")
    if args.out is not None:
        args.out.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
