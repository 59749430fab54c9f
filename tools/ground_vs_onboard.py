#!/usr/bin/env python3
"""Ground-side vs onboard SMESC, same flight time, judged the same way (issue 12's measure).

For each seed: a real ``quad-sitl --keep-running`` vehicle (``smesc-tune``: hovering at 5 m
in calm air with the paper's sensor noise, default gains, paced at ``--speed-factor``) is
tuned by ``quad-tune smesc --connect`` for ``--duration`` seconds of flight; the onboard
session flies the same scenario and seed for the same time in-process
(:func:`autopilot.campaign.run_tuning`, what ``quad-experiment smesc-campaign`` runs). Both
gain sets and the defaults are judged like the campaign does: the ISE per axis on
paper-step-nodist, evaluation seed 7 (:func:`autopilot.campaign.evaluate_gains`).

    python -m tools.ground_vs_onboard --seeds 3 --duration 60 --out ground-vs-onboard

Writes OUT/ground_vs_onboard.json and OUT/ground_vs_onboard.md, and each session's
tuned.params / smesc.json / smesc_cost.png under OUT/ground-SEED/.
"""

from __future__ import annotations

import argparse
import json
import signal
import statistics
import subprocess
import sys
from pathlib import Path

from autopilot.core.control import AXES
from autopilot.experiments.campaign import (
    EVAL_SCENARIO,
    EVAL_SEED,
    TUNE_SCENARIO,
    TUNE_SEED_BASE,
    TuningJob,
    _defaults,
    evaluate_gains,
    run_tuning,
)
from autopilot.sitl.supervisor import Supervisor, kill_pid
from autopilot.tuning.tuning_map import native_map
from params.qgc_file import parse_qgc_entries
from simlink.contract.ready_line import ReadyTimeout

TARGET_RATIO = 1.3


class SitlVehicle:
    """``quad-sitl --keep-running`` on ephemeral loopback ports, through the supervisor
    (``supervisor``: the test's ``procs``, else one of its own); stopped with SIGINT as a user
    does, then by PID."""

    def __init__(self, out: Path, seed: int, speed_factor: float = 4.0,
                 scenario: str = TUNE_SCENARIO, supervisor: Supervisor | None = None,
                 timeout_s: float = 30.0):
        out.mkdir(parents=True, exist_ok=True)
        self.supervisor = supervisor if supervisor is not None else Supervisor()
        self._own_supervisor = supervisor is None
        argv = [sys.executable, "-m", "autopilot.sitl", "--keep-running", "--scenario", scenario,
                "--tuner", "fixed", "--seed", str(seed), "--speed-factor", str(speed_factor),
                "--sim-port", "0", "--gcs-port", "0", "--api-port", "0", "--out", str(out / "sitl")]
        self.proc = self.supervisor.start(argv, out / "quad-sitl.stderr.log", stdout=subprocess.PIPE)
        try:
            fields = self.proc.ready_fields(timeout_s)
        except ReadyTimeout as exc:
            self.stop()
            raise RuntimeError(f"quad-sitl did not start ({exc}):\n{self.proc.tail(40)}") from exc
        self.supervisor.adopt_ready(fields)
        self.pids = [self.proc.pid, fields["sim_pid"], fields["autopilot_pid"]]
        self.gcs_port = fields["gcs"]
        self.url = f"udpout:127.0.0.1:{self.gcs_port}"

    def stop(self) -> None:
        self.proc.stop(10.0, first_signal=signal.SIGINT)
        for pid in self.pids[1:]:
            kill_pid(pid)
        if self._own_supervisor:
            self.supervisor.cleanup()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def tune_from_ground(url: str, out: Path, duration_s: float, extra=(), timeout_s: float = 600.0):
    """``quad-tune smesc`` as a user runs it; (returncode, stdout, stderr)."""
    argv = [sys.executable, "-m", "autopilot.tuning.cli", "smesc", "--connect", url,
            "--duration", str(duration_s), "--out", str(out), "--quiet", *extra]
    done = subprocess.run(argv, check=False, capture_output=True, text=True, timeout=timeout_s)
    return done.returncode, done.stdout, done.stderr


def gains_from_params(path: Path) -> dict[str, list[float]]:
    values = {entry.name: float(entry.value) for entry in parse_qgc_entries(path)}
    return {entry.axis: [values[n] for n in entry.params] for entry in native_map().axes}


def measure(out: Path, seeds: int, duration_s: float, speed_factor: float, log) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for i in range(seeds):
        seed = TUNE_SEED_BASE + i
        session_dir = out / f"ground-{seed}"
        log(f"ground: seed {seed}, {duration_s:g} s at {speed_factor:g}x")
        with SitlVehicle(session_dir / "vehicle", seed, speed_factor) as vehicle:
            rc, stdout, stderr = tune_from_ground(vehicle.url, session_dir, duration_s)
        if rc != 0:
            raise RuntimeError(f"quad-tune smesc failed (exit {rc}):\n{stdout}\n{stderr}")
        doc = json.loads((session_dir / "smesc.json").read_text())
        log(f"onboard: seed {seed}, {duration_s:g} s")
        onboard = run_tuning(TuningJob("nominal", seed, duration_s))
        rows.append({"seed": seed, "ground": gains_from_params(session_dir / "tuned.params"),
                     "onboard": onboard["gains"],
                     "ground_updates": {a: e["updates"] for a, e in doc["smesc"].items()},
                     "onboard_updates": onboard["updates"],
                     "rates_hz": doc["telemetry_rates_hz"]["measured"],
                     "ground_flight_s": doc["flight_s"], "ground_wall_s": doc["wall_s"]})
    sets = [r["ground"] for r in rows] + [r["onboard"] for r in rows] + [_defaults()]
    scores = evaluate_gains("nominal", sets)
    defaults = scores[-1]
    for i, row in enumerate(rows):
        row["ise_ground"] = scores[i]
        row["ise_onboard"] = scores[len(rows) + i]
        row["ratio"] = {a: row["ise_ground"][a] / row["ise_onboard"][a] for a in AXES}
    median = {a: statistics.median(r["ratio"][a] for r in rows) for a in AXES}
    worst = {a: max(r["ratio"][a] for r in rows) for a in AXES}
    return {"settings": {"seeds": [r["seed"] for r in rows], "duration_s": duration_s,
                         "speed_factor": speed_factor, "tune_scenario": TUNE_SCENARIO,
                         "eval_scenario": EVAL_SCENARIO, "eval_seed": EVAL_SEED,
                         "target_ratio": TARGET_RATIO},
            "defaults_ise": defaults, "sessions": rows, "median_ratio": median,
            "worst_ratio": worst}


def markdown(doc: dict) -> str:
    s = doc["settings"]
    lines = [(f"# Ground-side vs onboard SMESC, {s['duration_s']:g} s of tuning on "
              f"{s['tune_scenario']}, judged on {s['eval_scenario']} (seed {s['eval_seed']})"), "",
             f"ISE per axis; ratio = ground / onboard (target <= {s['target_ratio']:g}).", "",
             "| seed | " + " | ".join(f"{a} ground | {a} onboard | ratio" for a in AXES) + " |",
             "|---|" + "---|---|---|" * len(AXES)]
    for r in doc["sessions"]:
        lines.append(f"| {r['seed']} | " + " | ".join(
            f"{r['ise_ground'][a]:.4g} | {r['ise_onboard'][a]:.4g} | {r['ratio'][a]:.2f}"
            for a in AXES) + " |")
    lines += ["", "| | " + " | ".join(AXES) + " |", "|---|" + "---|" * len(AXES),
              "| defaults ISE | " + " | ".join(f"{doc['defaults_ise'][a]:.4g}" for a in AXES) + " |",
              "| median ratio | " + " | ".join(f"{doc['median_ratio'][a]:.2f}" for a in AXES) + " |",
              "| worst ratio | " + " | ".join(f"{doc['worst_ratio'][a]:.2f}" for a in AXES) + " |",
              "", "Telemetry received (Hz of vehicle time): " + "; ".join(
                  f"seed {r['seed']}: " + ", ".join(f"{k} {v:.0f}" for k, v in r["rates_hz"].items())
                  for r in doc["sessions"]), ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=3, help="tuning seeds 101, 102, ... (3)")
    parser.add_argument("--duration", type=float, default=60.0, help="seconds of tuning (60)")
    parser.add_argument("--speed-factor", type=float, default=4.0,
                        help="pace of the ground session's SITL, x real time (4)")
    parser.add_argument("--out", default="out/ground-vs-onboard",
                        help="output folder (default out/ground-vs-onboard: out/ is git-ignored)")
    args = parser.parse_args(argv)
    if args.seeds < 1 or not args.duration > 0 or not args.speed_factor > 0:
        parser.error("need --seeds >= 1, --duration > 0, --speed-factor > 0")
    out = Path(args.out)
    doc = measure(out, args.seeds, args.duration, args.speed_factor,
                  lambda text: print(text, file=sys.stderr, flush=True))
    (out / "ground_vs_onboard.json").write_text(json.dumps(doc, indent=1) + "\n")
    text = markdown(doc)
    (out / "ground_vs_onboard.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
