#!/usr/bin/env python3
"""Attitude steps against body-rate steps for PX4's rate-loop map, on the scripted PX4-like
peer (autopilot/testing/px4_gcs_peer.py; CI has no PX4): which excitation should ``quad-tune smesc
--map px4_rate`` fly (issue 19)?

For each seed and each excitation, ``quad-tune smesc`` (a process, as a user runs it) tunes the
peer's roll, pitch and yaw rate gains from PX4's defaults for ``--duration`` seconds of flight;
then every gain set (PX4's defaults, each tuner's) is judged in-process on the peer's flight
model, the same way for all:

* the issue's measure: ±6° attitude square waves (1 s per step), per step the normalized ISE
  (:func:`autopilot.vehicle.autotune.predicted_step_cost` of the 1 s window, the tuner's own
  cost), the overshoot and the 10-90 % rise time, medians over the steps;
* the rate loop's own: ±20 °/s body-rate square waves (0.5 s), the same ISE on the body rate;
* what a cost on step responses cannot see: the RMS of the rate controllers' output in a
  hover (gyro noise through P and D to the motors).

    python -m tools.px4_excitation_study --seeds 3 --duration 60 --out px4-excitation

Writes OUT/px4_excitation.json and OUT/px4_excitation.md. The peer is crude (docs/
ground_tuner.md, "Excitation"): its numbers rank the two excitations on a model built from
PX4's control chain, they are not PX4's.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
from pathlib import Path

from autopilot.testing.procs import free_udp_port
from autopilot.testing.px4_gcs_peer import Px4Peer, load_px4_params
from autopilot.testing.px4_peer_model import FlightModel, Setpoint
from autopilot.vehicle.autotune import predicted_step_cost
from params.qgc_file import parse_qgc_entries

ROOT = Path(__file__).resolve().parents[1]

AXES = ("roll", "pitch", "yaw")
PREFIX = {"roll": "MC_ROLLRATE", "pitch": "MC_PITCHRATE", "yaw": "MC_YAWRATE"}
STEP_DEG = 6.0
RATE_STEP_DEG_S = 20.0


def _window_cost(errors: list[float], dt: float) -> float:
    sq = [e * e for e in errors]
    tail = sq[int(0.75 * len(sq)):]
    return predicted_step_cost(sum(sq) * dt, len(sq) * dt, sum(tail) * dt, len(tail) * dt)


def judge(gains: dict[str, float], seed: int = 7) -> dict:
    """The measures of the module docstring for one gain set, per axis."""
    params = {name: value for name, (_, value) in load_px4_params().items()}
    params.update(gains)
    out = {}
    for index, axis in enumerate(AXES):
        model = FlightModel(params, seed=seed)
        attitude = [0.0, 0.0, 0.0]
        costs, overshoots, rises = [], [], []
        for step in range(7):
            sign = 1.0 if step % 2 == 0 else -1.0
            start = math.radians(attitude[index])
            attitude[index] = sign * STEP_DEG
            goal = math.radians(attitude[index])
            angles = []
            for _ in range(250):                           # 1 s at 250 Hz
                model.step(Setpoint(attitude_rad=tuple(math.radians(a) for a in attitude),
                                    altitude_m=10.0))
                angles.append(model.air.state[index].angle_rad)
            if step == 0:
                continue                                   # from level: a half step
            size = goal - start
            frac = [(a - start) / size for a in angles]
            costs.append(_window_cost([(goal - a) / abs(size) for a in angles], 0.004))
            overshoots.append(max(0.0, (max(frac) - 1.0) * 100.0))
            t10 = next((i for i, f in enumerate(frac) if f >= 0.1), len(frac)) * 4
            t90 = next((i for i, f in enumerate(frac) if f >= 0.9), len(frac)) * 4
            rises.append(t90 - t10)
        model = FlightModel(params, seed=seed)
        rates = [0.0, 0.0, 0.0]
        rate_costs = []
        for step in range(7):
            rates[index] = math.radians(RATE_STEP_DEG_S / 2 * (1 if step % 2 == 0 else -1))
            measured = []
            for _ in range(125):                           # 0.5 s
                model.step(Setpoint(rates_rad_s=tuple(rates), thrust=0.49))
                measured.append(model.air.state[index].gyro_rad_s)
            if step >= 1:
                rate_costs.append(_window_cost(
                    [(rates[index] - m) / math.radians(RATE_STEP_DEG_S) for m in measured], 0.004))
        model = FlightModel(params, seed=seed)
        commands = []
        for _ in range(500):                               # 2 s of hover
            model.step(Setpoint(altitude_m=10.0))
            commands.append(model.air.state[index].command)
        mean = statistics.fmean(commands)
        out[axis] = {"ise": statistics.median(costs), "overshoot_pct": statistics.median(overshoots),
                     "rise_ms": statistics.median(rises), "rate_ise": statistics.median(rate_costs),
                     "torque_noise_rms": math.sqrt(statistics.fmean((c - mean) ** 2 for c in commands))}
    return out


def tune(excitation: str, seed: int, duration_s: float, out: Path, speed: float) -> dict:
    """One ``quad-tune smesc`` session on a fresh peer; the tuned gains."""
    out.mkdir(parents=True, exist_ok=True)
    source = (ROOT / "params" / "maps" / "px4_rate.yaml").read_text()
    map_file = out / f"px4_rate_{excitation}.yaml"
    map_file.write_text(source.replace("excitation: attitude", f"excitation: {excitation}"))
    with Px4Peer(free_udp_port(), speed_factor=speed, seed=seed) as peer:
        peer.mark()
        start = peer.altitude_m
        argv = [sys.executable, "-m", "autopilot.tuning.cli", "smesc", "--connect",
                f"udpin:127.0.0.1:{peer.remote[1]}", "--map", str(map_file), "--axes",
                ",".join(AXES), "--duration", str(duration_s), "--out", str(out), "--quiet"]
        done = subprocess.run(argv, capture_output=True, text=True, timeout=60 + 4 * duration_s)
        altitude = (peer.record.altitude_min_m - start, peer.record.altitude_max_m - start)
    if done.returncode != 0:
        raise RuntimeError(f"quad-tune failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
    doc = json.loads((out / "smesc.json").read_text())
    gains = {e.name: float(e.value) for e in parse_qgc_entries(out / "tuned.params")}
    return {"gains": gains, "updates": {a: doc["smesc"][a]["updates"] for a in AXES},
            "altitude_band_m": altitude, "flight_s": doc["flight_s"]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--speed-factor", type=float, default=4.0)
    parser.add_argument("--out", type=Path, default=Path("px4-excitation"))
    args = parser.parse_args(argv)
    defaults = {f"{PREFIX[a]}_{t}": v for a in AXES for t in "PID"
                for v in [load_px4_params()[f"{PREFIX[a]}_{t}"][1]]}
    rows = [{"label": "PX4 defaults", "seed": None, "gains": defaults, "judged": judge(defaults)}]
    for seed in range(1, args.seeds + 1):
        for excitation in ("attitude", "rate"):
            print(f"seed {seed}: {excitation} steps, {args.duration:g} s", file=sys.stderr, flush=True)
            result = tune(excitation, seed, args.duration, args.out / f"{excitation}-{seed}",
                          args.speed_factor)
            rows.append({"label": f"{excitation} steps", "seed": seed, **result,
                         "judged": judge(result["gains"])})
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "px4_excitation.json").write_text(json.dumps(rows, indent=1) + "\n")
    lines = ["| gains | seed | roll ISE | pitch ISE | yaw ISE | roll/pitch overshoot % | roll rise ms "
             "| roll rate ISE | roll torque noise | roll P / I / D | updates r/p/y | altitude band m |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        j = row["judged"]
        gains = row["gains"]
        pid = " / ".join(f"{gains[f'MC_ROLLRATE_{t}']:.4g}" for t in "PID")
        upd = "/".join(str(row["updates"][a]) for a in AXES) if "updates" in row else "—"
        band = ("{:+.2f} … {:+.2f}".format(*row["altitude_band_m"]) if "altitude_band_m" in row
                else "—")
        lines.append(f"| {row['label']} | {row['seed'] or '—'} | {j['roll']['ise']:.4f} | "
                     f"{j['pitch']['ise']:.4f} | {j['yaw']['ise']:.4f} | "
                     f"{j['roll']['overshoot_pct']:.1f} / {j['pitch']['overshoot_pct']:.1f} | "
                     f"{j['roll']['rise_ms']:.0f} | {j['roll']['rate_ise']:.4f} | "
                     f"{j['roll']['torque_noise_rms']:.4f} | {pid} | {upd} | {band} |")
    (args.out / "px4_excitation.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
