"""``quad-sitl``: start the simulator and the autopilot, fly, report (like ``make px4_sitl``).

With no arguments it flies ``paper-step`` for 10 s in lockstep, as fast as the two
processes allow, then prints the paper's Table 3 for the flight and writes, in ``--out``:
``metrics.json``, ``timeseries.npz`` (truth record + autopilot log), ``responses.png``,
and the processes' own outputs. ``--keep-running`` keeps both up afterwards (paced at real
time) until Ctrl-C; without ``--scenario`` it starts the vehicle on the ground, disarmed,
waiting for a ground station.

Supervision: if either process dies, the other is stopped and the exit code says so. Every
child is stopped by PID (SIGTERM, then SIGKILL) however this process ends.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from autopilot.mavlink.signing import SigningKeyError, load_key
from autopilot.sitl.supervisor import STOP_TIMEOUT_S, Child, Supervisor
from autopilot.tuning.report import (
    axis_metrics,
    estimator_metrics,
    markdown_table,
    plot_responses,
    plot_smesc_costs,
    smesc_table,
)
from params.schema import ParamError
from simlink.contract.ports import SIM_PORT_BASE
from simlink.contract.ready_line import ReadyTimeout
from simlink.contract.scenario import ScenarioError, load_scenario, resolve_scenario_path
from simlink.simulator import trajectory_sha256

TUNERS = ("smesc", "pso", "fixed")
STARTUP_TIMEOUT_S = 30.0
BUSY_POLL_ENV = "QUAD_SITL_BUSY_POLL_MS"


class SitlError(RuntimeError):
    """The SITL could not start, or a process died during the flight."""


@dataclass(frozen=True)
class SitlConfig:
    """What to fly: the options of ``quad-sitl``, one field each (None: the default).

    ``run_sitl(SitlConfig(scenario="paper-step-nodist", tuner="fixed", seed=7, out=...))``
    is ``quad-sitl --scenario paper-step-nodist --tuner fixed --seed 7 --out ...``.
    """

    scenario: str | None = None
    duration: float | None = None
    tuner: str | None = None
    pso_swarm: int = 30
    pso_iters: int = 50
    tune_scenario: str = "smesc-tune"
    tune_duration: float | None = None
    seed: int | None = None
    params: str | Path | None = None
    out: str | Path = "sitl-out"
    keep_running: bool = False
    instance: int = 0
    sim_port: int | None = None
    gcs_port: int | None = None
    api_port: int | None = None
    speed_factor: float | None = None
    signing_key: str | Path | None = None
    sensors: bool = False          # force the sensor mode (the default unless the scenario says not)
    state: bool = False            # force the paper's measured-state model (quad-sim --state, SYS_EST_SRC 0)
    busy_poll_ms: float | None = None
    plots: bool = True             # responses.png (and smesc_cost.png); --no-plots: none

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> SitlConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in vars(args).items() if k in names})

    def resolved(self) -> SitlConfig:
        """The defaults that depend on other options filled in."""
        tuner = self.tuner
        if tuner is None:
            tuner = "fixed" if self.keep_running and self.scenario is None else "smesc"
        scenario = self.scenario
        if scenario is None:
            scenario = "ground-idle" if self.keep_running else "paper-step"
        if tuner not in TUNERS:
            raise SitlError(f"unknown tuner {tuner!r} (choose from {', '.join(TUNERS)})")
        if self.sensors and self.state:
            raise SitlError("--sensors and --state exclude each other")
        return replace(self, tuner=tuner, scenario=scenario)


def build_arg_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="quad-sitl",
        description="Run the lockstep quadrotor SITL: simulator + autopilot processes over UDP MAVLink.")
    parser.add_argument("--scenario", default=None,
                        help="shipped scenario name or YAML file (default: paper-step; with "
                             "--keep-running and no scenario: ground-idle)")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds (default: the scenario's)")
    parser.add_argument("--tuner", choices=TUNERS, default=None,
                        help="where the gains come from: smesc (the default for a scripted "
                             "flight: a SMESC tuning flight first, then the scenario flown with "
                             "the tuned gains, written to OUT/tuned.params), pso (quad-tune pso "
                             "offline on the scenario first, gains in OUT/pso.params) or fixed "
                             "(the params as loaded; the default for --keep-running without "
                             "--scenario)")
    parser.add_argument("--pso-swarm", type=int, default=30, help="PSO particles (--tuner pso)")
    parser.add_argument("--pso-iters", type=int, default=50, help="PSO iterations (--tuner pso)")
    parser.add_argument("--tune-scenario", default="smesc-tune",
                        help="scenario of the SMESC tuning flight (default: smesc-tune)")
    parser.add_argument("--tune-duration", type=float, default=None,
                        help="simulated seconds of the SMESC tuning flight (default: the tuning "
                             "scenario's, 60 s)")
    parser.add_argument("--seed", type=int, default=None, help="noise seed (default: the scenario's)")
    parser.add_argument("--params", default=None, help="QGroundControl .params file for the autopilot")
    parser.add_argument("--out", default="sitl-out", help="output folder (default: ./sitl-out)")
    parser.add_argument("--signing-key", default=None,
                        help="MAVLink 2 signing key file for the vehicle's GCS and API links "
                             "(32 raw bytes or 64 hex characters), as quad-autopilot's")
    parser.add_argument("--keep-running", action="store_true",
                        help="keep both processes up after the scenario, until Ctrl-C")
    parser.add_argument("-i", "--instance", type=int, default=0,
                        help="instance N: adds N to every port and to the system id")
    parser.add_argument("--sim-port", type=int, default=None,
                        help=f"simulator UDP port (default {SIM_PORT_BASE} + instance; 0 = any free port)")
    parser.add_argument("--gcs-port", type=int, default=None,
                        help="autopilot GCS link port (default 18570 + instance; 0 = any free port)")
    parser.add_argument("--api-port", type=int, default=None,
                        help="autopilot API link port (default 14580 + instance; 0 = any free port)")
    parser.add_argument("--speed-factor", type=float, default=None,
                        help="simulated/real time pacing (default: as fast as possible; 1 with --keep-running)")
    parser.add_argument("--sensors", action="store_true",
                        help="fly on the vehicle's sensors (the default): quad-sim serves HIL_SENSOR and "
                             "HIL_GPS from its sensor models and the autopilot estimates (SYS_EST_SRC 1); "
                             "forces it for a scenario with sensors: false (docs/estimation.md)")
    parser.add_argument("--state", action="store_true",
                        help="fly the paper's measured-state model instead (its §4.1: truth plus noise as "
                             "HIL_STATE_QUATERNION, SYS_EST_SRC 0), as quad-experiment paper does")
    parser.add_argument("--busy-poll-ms", type=float, default=None,
                        help="how long each process polls for its peer's datagram before sleeping in "
                             "epoll (default: $QUAD_SITL_BUSY_POLL_MS, else 1 for an unpaced scripted "
                             "flight and 0 otherwise; 0 = always sleep, best when flights share the cores)")
    parser.add_argument("--no-plots", dest="plots", action="store_false",
                        help="write no responses.png / smesc_cost.png (rendering them costs about a "
                             "second of CPU per flight; metrics.json and timeseries.npz as usual)")
    return parser


def _ready_words(child: Child) -> list[str]:
    try:
        return child.ready(STARTUP_TIMEOUT_S)
    except ReadyTimeout as exc:
        raise SitlError(f"{child.name} did not start ({exc}):\n{child.tail()}") from exc


def run_sitl(config: SitlConfig) -> dict:
    """Run the requested tuner's flights; returns the metrics document of the last flight."""
    args = config.resolved()
    if args.signing_key is not None:
        load_key(args.signing_key)          # a bad key file fails here, with its reason
    scenario_path = resolve_scenario_path(args.scenario)
    scenario = load_scenario(scenario_path, seed=args.seed)
    duration = args.duration if args.duration is not None else scenario.duration_s
    if duration <= 0.0:
        raise SitlError("--duration must be positive")
    _busy_poll_ms(args.busy_poll_ms, 0.0, False)      # a bad value fails before anything starts
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    params = args.params
    smesc_doc = None
    if args.tuner == "smesc":
        # 1. the tuning flight: SMESC adapts online on its own scenario (excitation + gusts)
        tune_path = resolve_scenario_path(args.tune_scenario)
        tune_scenario = load_scenario(tune_path)
        tune_duration = args.tune_duration if args.tune_duration is not None else tune_scenario.duration_s
        tune_out = out / "smesc-tune"
        print(f"quad-sitl: SMESC tuning flight: {tune_scenario.name} "
              f"(seed {tune_scenario.seed}, {tune_duration:g} s)", file=sys.stderr, flush=True)
        _fly(args, tune_path, tune_scenario, tune_duration, tune_out, params,
             ["SMESC_EN=1"], keep_running=False, speed=0.0)
        smesc_doc = json.loads((tune_out / "smesc.json").read_text())
        shutil.copyfile(tune_out / "tuned.params", out / "tuned.params")
        params = out / "tuned.params"
        if args.plots:
            plot_smesc_costs(smesc_doc, out / "smesc_cost.png")
    elif args.tuner == "pso":
        # offline PSO on the batched dynamics, same scenario and cost; seeds disjoint from
        # the evaluation flight's
        target = out / "pso.params"
        print(f"quad-sitl: PSO {args.pso_swarm} x {args.pso_iters} on {scenario.name}",
              file=sys.stderr, flush=True)
        pso_scenario = load_scenario(scenario_path)
        # (imported here: the batch evaluator and PSO are a sixth of quad-sitl's start-up,
        # and only --tuner pso needs them)
        from autopilot.core.control import AXES
        from autopilot.tuning.cli import ProgressBar, pso_report, tune_params_file
        from autopilot.tuning.pso import PsoConfig
        config = PsoConfig(swarm_size=args.pso_swarm, iterations=args.pso_iters,
                           seed=scenario.seed + 1000)
        # on the loop the flight flies: the sensors unless --state (or the scenario says so)
        result = tune_params_file(pso_scenario, args.params, target, config,
                                  progress=ProgressBar(sys.stderr, AXES),
                                  sensors=bool(args.sensors or (pso_scenario.sensors and not args.state)))
        print(pso_report(result, pso_scenario, config, args.params, target))
        params = target
    # 2. the flight itself, with the gains the tuner produced (fixed: as loaded)
    speed = args.speed_factor if args.speed_factor is not None else (1.0 if args.keep_running else 0.0)
    _fly(args, scenario_path, scenario, duration, out, params, [], args.keep_running, speed)
    doc = write_report(out, scenario, duration, args.tuner, plots=args.plots)
    if smesc_doc is not None:
        doc["smesc"] = smesc_doc
        tune_result = json.loads((tune_out / "sim_result.json").read_text())
        doc["smesc_tuning"] = {"scenario": tune_scenario.name, "seed": tune_scenario.seed,
                               "duration_s": tune_duration,
                               # the lockstep speed with SMESC adapting (the flight above has
                               # the tuned gains fixed)
                               "real_time_factor": tune_result.get("real_time_factor"),
                               "flight_sha256": tune_result.get("flight_sha256")}
        (out / "metrics.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    return doc


def _busy_poll_ms(requested: float | None, speed: float, keep_running: bool) -> float:
    """The processes' ``--busy-poll-ms``: the option, else ``$QUAD_SITL_BUSY_POLL_MS`` (the test
    suite sets 0: its flights run side by side, and a spinning process takes the core its peer
    needs), else 1 ms for an unpaced scripted flight."""
    if requested is None:
        env = os.environ.get(BUSY_POLL_ENV)
        if env is not None:
            try:
                requested = float(env)
            except ValueError:
                raise SitlError(f"{BUSY_POLL_ENV}={env!r} is not a number of milliseconds") from None
    if requested is not None:
        if not (math.isfinite(requested) and requested >= 0.0):
            raise SitlError(f"--busy-poll-ms must be a finite number >= 0, not {requested:g}")
        return requested
    return 1.0 if speed == 0.0 and not keep_running else 0.0


def _fly(args, scenario_path: Path, scenario, duration: float, out: Path, params,
         param_sets: list[str], keep_running: bool, speed: float) -> None:
    """Start, supervise and stop both processes for one flight, outputs in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    sim_port = args.sim_port if args.sim_port is not None else SIM_PORT_BASE + args.instance
    param_file = out / "params.params"
    if not keep_running and param_file.exists():
        param_file.unlink()    # a scripted flight starts from the declared defaults (+ --params)
    missions_file = out / "missions.json"
    if not keep_running and missions_file.exists():
        missions_file.unlink()    # ... and with no uploaded mission
    sim_argv = [sys.executable, "-m", "simlink.server", "--scenario", str(scenario_path),
                "--seed", str(scenario.seed), "--duration", str(duration), "-i", str(args.instance),
                "--port", str(sim_port), "--speed-factor", str(speed), "--out", str(out)]
    if keep_running:
        sim_argv.append("--keep-running")
    if args.sensors or (scenario.sensors and not args.state):
        # the simulator's sensor mode and the estimator that reads it (the default)
        sim_argv.append("--sensors")
        param_sets = [*param_sets, "SYS_EST_SRC=1"]
    else:
        # the paper's measured-state model (its §4.1), HIL_STATE_QUATERNION
        sim_argv.append("--state")
        param_sets = [*param_sets, "SYS_EST_SRC=0"]
    # an unpaced scripted flight is CPU-bound lockstep: poll for the peer's datagram instead
    # of sleeping in select (a wake-up costs more than a step here); paced or GCS sessions
    # sleep, leaving the cores to the ground stations
    busy_poll_ms = _busy_poll_ms(args.busy_poll_ms, speed, keep_running)
    busy_poll = ["--busy-poll-ms", f"{busy_poll_ms:g}"] if busy_poll_ms > 0.0 else []
    sim_argv += busy_poll
    supervisor = Supervisor()
    interrupted = False

    def on_signal(_signum, _frame):
        nonlocal interrupted
        interrupted = True

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        sim = supervisor.start(sim_argv, out / "quad-sim.stderr.log", name="quad-sim",
                               stdout=subprocess.PIPE)
        port = int(_ready_words(sim)[1])
        ap_argv = [sys.executable, "-m", "autopilot.main", "--scenario", str(scenario_path),
                   "-i", str(args.instance), "--sim-port", str(port), "--out", str(out),
                   "--param-file", str(param_file)]
        if params:
            ap_argv += ["--params", str(params)]
        for assignment in param_sets:
            ap_argv += ["--param", assignment]
        ap_argv += busy_poll
        for flag, value in (("--gcs-port", args.gcs_port), ("--api-port", args.api_port),
                            ("--signing-key", args.signing_key)):
            if value is not None:
                ap_argv += [flag, str(value)]
        autopilot = supervisor.start(ap_argv, out / "quad-autopilot.stderr.log", name="quad-autopilot",
                                     stdout=subprocess.PIPE)
        words = _ready_words(autopilot)
        gcs_port, api_port = int(words[1]), int(words[3])
        print(f"quad-sitl: {scenario.name} (seed {scenario.seed}, {duration:g} s), "
              f"sim pid {sim.pid} on 127.0.0.1:{port}, autopilot pid {autopilot.pid} "
              f"(GCS link udp 127.0.0.1:{gcs_port}, API link udp 127.0.0.1:{api_port})",
              file=sys.stderr, flush=True)
        # the machine-readable form, for supervisors (simlink.contract.ready_line.parse_ready_lines)
        print(f"READY sim {port} gcs {gcs_port} api {api_port} sim_pid {sim.pid} "
              f"autopilot_pid {autopilot.pid}", flush=True)
        wall_limit = time.monotonic() + STARTUP_TIMEOUT_S + (
            duration / speed * 2.0 if speed > 0 else 10.0 * duration)
        while True:
            if interrupted:
                break
            sim_rc = sim.poll()
            if sim_rc is not None:
                if sim_rc != 0:
                    raise SitlError(f"quad-sim exited with {sim_rc}:\n{sim.tail()}")
                break
            if autopilot.poll() is not None:
                raise SitlError(f"quad-autopilot exited with {autopilot.poll()} during the "
                                f"flight:\n{autopilot.tail()}")
            if not keep_running and time.monotonic() > wall_limit:
                raise SitlError("the flight did not finish in time (lockstep stalled?)\n"
                                f"sim: {sim.tail(5)}\nautopilot: {autopilot.tail(5)}")
            time.sleep(0.02)
    finally:
        supervisor.stop_all(2 * STOP_TIMEOUT_S)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if interrupted and not keep_running:
        raise Interrupted(f"interrupted: the processes stopped and wrote what they flew "
                          f"(trajectory.npz, flight.tlog, autopilot_log.npz) in {out}/; no "
                          "report for an unfinished flight")


class Interrupted(SitlError):
    """Ctrl-C (SIGINT) or SIGTERM during a flight."""


def write_report(out: Path, scenario, duration: float, tuner: str, plots: bool = True) -> dict:
    """metrics.json, timeseries.npz and (``plots``) responses.png from the processes' outputs."""
    result_path = out / "sim_result.json"
    if not result_path.is_file():
        raise SitlError(f"the simulator wrote no result in {out}")
    sim_result = json.loads(result_path.read_text())
    with np.load(out / "trajectory.npz") as data:
        record = data["record"]
        columns = [str(c) for c in data["columns"]]
    log_path = out / "autopilot_log.npz"
    ap_log, ap_columns = np.zeros((0, 0)), []
    est_log, est_columns = np.zeros((0, 0)), []
    if log_path.is_file():
        with np.load(log_path) as data:
            ap_log = data["log"]
            ap_columns = [str(c) for c in data["columns"]]
            if "estimate" in data:
                est_log = data["estimate"]
                est_columns = [str(c) for c in data["estimate_columns"]]
    ap_result_path = out / "autopilot_result.json"
    ap_result = json.loads(ap_result_path.read_text()) if ap_result_path.is_file() else {}
    axes = axis_metrics(record, scenario)
    estimator = {"source": ap_result.get("estimator", {}).get("source")}
    if est_columns:
        estimator |= estimator_metrics(record, est_log, est_columns)
    estimator |= {k: v for k, v in ap_result.get("estimator", {}).items() if k != "source"}
    sensor_report = sim_result.get("sensors", {})
    if sensor_report.get("mode") == "sensors":
        estimator["floors"] = sensor_report.get("floors")
    doc = {
        "scenario": scenario.name,
        "tuner": tuner,
        "seed": scenario.seed,
        "duration_s": duration,
        "dt_s": scenario.dt_s,
        "real_time_factor": sim_result.get("real_time_factor"),
        "flight_sha256": trajectory_sha256(record),
        "axes": axes,
        "steps": int(len(record)),
        "link": sim_result.get("link"),
        "estimator": estimator,
    }
    np.savez_compressed(out / "timeseries.npz", truth=record, truth_columns=np.array(columns),
                        autopilot=ap_log, autopilot_columns=np.array(ap_columns),
                        estimate=est_log, estimate_columns=np.array(est_columns))
    (out / "metrics.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    if plots and len(record) > 1:
        plot_responses(record, scenario, out / "responses.png")
    return doc


def main(argv: list[str] | None = None) -> int:
    args = build_arg_parser().parse_args(argv)
    if not 0 <= args.instance <= 200:
        print("quad-sitl: --instance must be in [0, 200]", file=sys.stderr)
        return 2
    try:
        doc = run_sitl(SitlConfig.from_args(args))
    except Interrupted as exc:
        print(f"quad-sitl: {exc}", file=sys.stderr)
        return 130                              # (128 + SIGINT, as a shell reports it)
    except (ScenarioError, SitlError, ParamError, SigningKeyError, OSError) as exc:
        print(f"quad-sitl: error: {exc}", file=sys.stderr)
        return 1
    title = (f"{doc['scenario']} — tuner {doc['tuner']}, seed {doc['seed']}, "
             f"{doc['duration_s']:g} s at dt {doc['dt_s'] * 1000:g} ms")
    if "smesc" in doc:
        tuning = doc["smesc_tuning"]
        rtf_note = (f", real-time factor {tuning['real_time_factor']:.1f}x with SMESC on"
                    if tuning.get("real_time_factor") else "")
        print(f"**SMESC tuning flight — {tuning['scenario']}, seed {tuning['seed']}, "
              f"{tuning['duration_s']:g} s** (gains in tuned.params, costs in smesc_cost.png"
              f"{rtf_note})\n")
        print(smesc_table(doc["smesc"]) + "\n")
    print(markdown_table(doc["axes"], title))
    rtf = doc["real_time_factor"]
    print(f"\nreal-time factor: {rtf:.1f}x   flight_sha256: {doc['flight_sha256'][:16]}…"
          if rtf else f"\nflight_sha256: {doc['flight_sha256'][:16]}…")
    est = doc.get("estimator") or {}
    if est.get("attitude_rms_deg") is not None:
        print(f"estimator ({est['source']}): attitude RMS {est['attitude_rms_deg']:.3f}° (tilt "
              f"{est['tilt_rms_deg']:.3f}°), altitude RMS {est['altitude_rms_m']:.3f} m, position RMS "
              f"{est['position_rms_m']:.3f} m, against the truth")
    print(f"results in {Path(args.out).resolve()}/ (metrics.json, timeseries.npz"
          f"{', responses.png' if args.plots else ''})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
