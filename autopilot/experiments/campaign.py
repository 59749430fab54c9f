"""``quad-experiment smesc-campaign``: how well SMESC tunes, over seeds, durations and vehicles.

Every tuning session is an in-process flight (:func:`autopilot.sitl.inprocess.fly_in_process`:
the simulator, the MAVLink bytes and the flight stack of the SITL, without sockets), so the
SMESC that is measured is the one the autopilot runs. What a session produces is judged
the way the paper's Table 4 judges gains: the normalized ISE (eq. 15) per axis on
``paper-step-nodist``, flown on an evaluation seed that no tuning flight and no PSO search
used, on the same vehicle the gains were tuned on (:func:`autopilot.tuning.batch_eval.evaluate`,
the batched copy of the same closed loop).

The reference is PSO (paper §4.2), run offline on the same vehicle (``paper-step``, its own
seeds) within the same gain bounds (the params' min/max): ratio = ISE(SMESC) / ISE(PSO),
below 1 where SMESC is better. An optimum with a gain on its bound is flagged (``*``):
there the bound, not the vehicle, decides what "optimal" means.

The loop: the vehicle's sensors and estimator by default (``SYS_EST_SRC`` 1, the batch
evaluator's sensor twin, PSO on it too); ``state=True`` (``--state``) the paper's
measured-state model (its §4.1) for all three. ``campaign.json`` and ``campaign.md`` say which.

Robustness (the question the paper raises but does not test), per changed vehicle:
(a) PSO's nominal gains fixed, (b) SMESC re-tuning online from PSO's nominal gains (warm
start), (c) SMESC from the defaults, (d) PSO re-run on the changed vehicle (the oracle).
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from autopilot.core.control import AXES
from autopilot.sitl.inprocess import fly_in_process, on_the_state_loop
from autopilot.tuning.batch_eval import evaluate
from autopilot.tuning.pso import PsoConfig, gain_bounds, tune_gains
from params.names import GAIN_PARAMS
from params.schema import ParamSchema
from params.store import ParamStore
from simlink.contract.scenario import PlantChange, Scenario, load_scenario

TUNE_SCENARIO = "smesc-tune"
EVAL_SCENARIO = "paper-step-nodist"
PSO_SCENARIO = "paper-step"
EVAL_SEED = 7            # the evaluation flight's noise (as quad-experiment paper)
TUNE_SEED_BASE = 101     # tuning seeds 101, 102, ...: disjoint from EVAL_SEED and PSO's
PSO_SEED = 1007

# the changed vehicles of docs/results/robustness.md
VEHICLES: dict[str, PlantChange] = {
    "nominal": PlantChange(0.0),
    "mass+30": PlantChange(0.0, mass_scale=1.3),
    "mass-30": PlantChange(0.0, mass_scale=0.7),
    "inertia+30": PlantChange(0.0, inertia_scale=1.3),
    "inertia-30": PlantChange(0.0, inertia_scale=0.7),
    "motors-20": PlantChange(0.0, motor_efficiency=(0.8, 0.8, 0.8, 0.8)),
}


class CampaignError(ValueError):
    pass


@dataclass(frozen=True)
class TuningJob:
    vehicle: str
    seed: int
    duration_s: float
    start: str = "defaults"                        # "defaults" | "pso" (warm start)
    start_gains: tuple[tuple[str, float], ...] = ()   # param name -> value (warm start)
    params: tuple[tuple[str, float], ...] = ()        # extra param values (SMESC settings)
    state: bool = False                               # the paper's measured-state loop


def loop_name(state: bool) -> str:
    return "state" if state else "sensors"


def _on_vehicle(scenario: Scenario, vehicle: str) -> Scenario:
    return replace(scenario, plant=(VEHICLES[vehicle],))


def run_tuning(job: TuningJob) -> dict:
    """One SMESC session in flight: the gains it ends on and its history."""
    scenario = load_scenario(TUNE_SCENARIO, seed=job.seed)
    scenario = replace(_on_vehicle(scenario, job.vehicle), duration_s=job.duration_s)
    store = ParamStore(ParamSchema.load())
    for name, value in job.start_gains + job.params:
        store.set(name, value)
    store.set("SMESC_EN", 1)
    # PSO's loop, the ratios' reference: the sensors (the scenario's and SYS_EST_SRC's
    # default) or the paper's measured state
    scenario = on_the_state_loop(scenario, store) if job.state else replace(scenario, sensors=True)
    started = time.perf_counter()
    _, stack = fly_in_process(scenario, store)
    session = stack.autotune_session()
    summary = session.summary() if session is not None else {}
    gains = {axis: [float(store.get(n)) for n in names] for axis, names in GAIN_PARAMS.items()}
    return {"vehicle": job.vehicle, "seed": job.seed, "duration_s": job.duration_s,
            "start": job.start, "gains": gains, "wall_s": time.perf_counter() - started,
            "updates": {axis: len(s["cost_history"]) for axis, s in summary.items()},
            "summary": summary}


def run_pso(vehicle: str, swarm: int, iters: int, workers: int, state: bool = False) -> dict:
    """PSO on the changed vehicle, within the params' bounds (the reference of the ratios),
    on the campaign's loop."""
    schema = ParamSchema.load()
    base = ParamStore(schema).values()
    scenario = _on_vehicle(load_scenario(PSO_SCENARIO, seed=PSO_SEED), vehicle)
    bounds = gain_bounds(schema)
    result = tune_gains(scenario, base, bounds, PsoConfig(swarm_size=swarm, iterations=iters,
                                                          seed=PSO_SEED), workers=workers,
                        sensors=not state)
    on_bound = {}
    for axis in result.axes:
        lo, hi = bounds[axis]
        g = result.gains[axis]
        on_bound[axis] = [bool(g[i] <= lo[i] * 1.01 or g[i] >= hi[i] * 0.99) for i in range(3)]
    return {"gains": {a: result.gains[a].tolist() for a in result.axes},
            "on_bound": on_bound, "wall_s": result.wall_time_s,
            "bounds": {a: [bounds[a][0].tolist(), bounds[a][1].tolist()] for a in result.axes}}


def _cached_pso(out: Path, vehicle: str, swarm: int, iters: int, workers: int, log,
                state: bool = False) -> dict:
    """PSO for a vehicle, reused from ``out/pso-VEHICLE.json`` when the same search (swarm,
    iterations, seed, bounds) already ran there: SMESC settings can be compared against one
    reference without paying for PSO each time."""
    path = out / f"pso-{vehicle}.json"
    key = {"swarm": swarm, "iterations": iters, "seed": PSO_SEED, "scenario": PSO_SCENARIO,
           "bounds": {a: [b[0].tolist(), b[1].tolist()]
                      for a, b in gain_bounds(ParamSchema.load()).items()}}
    if not state:
        key["loop"] = "sensors"       # a key without a loop: the state loop (the files before it)
    if path.is_file():
        cached = json.loads(path.read_text())
        if cached.get("key") == key:
            log(f"smesc-campaign: PSO ({vehicle}) reused from {path}")
            return cached["result"]
    log(f"smesc-campaign: PSO {swarm} x {iters} on {PSO_SCENARIO} ({vehicle}, "
        f"{loop_name(state)} loop)")
    result = run_pso(vehicle, swarm, iters, workers, state)
    path.write_text(json.dumps({"key": key, "result": result}, indent=1) + "\n")
    return result


def evaluate_gains(vehicle: str, gain_sets: list[dict], seed: int = EVAL_SEED,
                   state: bool = False) -> list[dict]:
    """ISE per axis of each gain set on paper-step-nodist (the vehicle, the evaluation seed),
    on the sensor loop or (``state``) the paper's measured state."""
    scenario = _on_vehicle(load_scenario(EVAL_SCENARIO, seed=seed), vehicle)
    gains = {axis: np.array([g[axis] for g in gain_sets], dtype=float) for axis in AXES}
    result = evaluate(scenario, gains, seeds=seed, sensors=not state)
    return [{axis: float(result.ise[axis][i]) for axis in AXES} for i in range(len(gain_sets))]


def _defaults() -> dict[str, list[float]]:
    store = ParamStore(ParamSchema.load())
    return {axis: [float(store.get(n)) for n in names] for axis, names in GAIN_PARAMS.items()}


def _as_params(gains: dict[str, list[float]]) -> tuple[tuple[str, float], ...]:
    return tuple((name, float(value)) for axis, names in GAIN_PARAMS.items()
                 for name, value in zip(names, gains[axis]))


def run_campaign(out: Path, seeds: int = 5, durations=(60.0, 180.0), vehicles=("nominal",),
                 workers: int = 2, pso_swarm: int = 30, pso_iters: int = 50,
                 params: dict[str, float] | None = None, log=None, state: bool = False) -> dict:
    """Tune, evaluate, compare; writes ``out/campaign.json`` and ``out/campaign.md``.
    ``state``: fly the paper's measured-state model instead of the sensors."""
    log = log or (lambda text: print(text, file=sys.stderr, flush=True))
    unknown = [v for v in vehicles if v not in VEHICLES]
    if unknown:
        raise CampaignError(f"unknown vehicles {unknown}; choose from {', '.join(VEHICLES)}")
    if seeds < 1 or not durations or any(not (d > 0 and math.isfinite(d)) for d in durations):
        raise CampaignError("need --seeds >= 1 and positive durations")
    started = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    extra = tuple(sorted((params or {}).items()))
    defaults = _defaults()
    pso: dict[str, dict] = {}
    needed = set(vehicles) | ({"nominal"} if set(vehicles) - {"nominal"} else set())
    for vehicle in [v for v in VEHICLES if v in needed]:
        pso[vehicle] = _cached_pso(out, vehicle, pso_swarm, pso_iters, workers, log, state)
    tune_seeds = [TUNE_SEED_BASE + i for i in range(seeds)]
    jobs = [TuningJob("nominal", s, d, params=extra, state=state)
            for d in durations for s in tune_seeds] if "nominal" in vehicles else []
    robust_duration = durations[0]
    for vehicle in vehicles:
        if vehicle == "nominal":
            continue
        for s in tune_seeds:
            jobs.append(TuningJob(vehicle, s, robust_duration, params=extra, state=state))
            jobs.append(TuningJob(vehicle, s, robust_duration, "pso",
                                  _as_params(pso["nominal"]["gains"]), extra, state))
    log(f"smesc-campaign: {len(jobs)} tuning flights "
        f"({sum(j.duration_s for j in jobs):g} s of flight, {loop_name(state)} loop) "
        f"on {workers} workers")
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            sessions = list(pool.map(run_tuning, jobs))
    else:
        sessions = [run_tuning(job) for job in jobs]

    # evaluation: every gain set of a vehicle in one batch, on the evaluation seed (the sessions'
    # gains, the references, and each session's axes alone; a row does not depend on the others)
    by_vehicle: dict[str, list] = {}
    for session in sessions:
        by_vehicle.setdefault(session["vehicle"], []).append(session)
    references: dict[str, dict] = {}
    for vehicle, group in by_vehicle.items():
        sets = [s["gains"] for s in group] + [defaults, pso[vehicle]["gains"], pso["nominal"]["gains"]]
        # the others on PSO's nominal gains: on a changed vehicle those are reference (a)
        alone = _alone_sets(group, pso["nominal"]["gains"])
        scores = evaluate_gains(vehicle, sets + alone, state=state)
        scores, alone_scores = scores[:len(sets)], scores[len(sets):]
        for session, score in zip(group, scores):
            session["ise"] = score
        references[vehicle] = {"defaults": scores[-3], "pso": scores[-2], "pso_nominal": scores[-1]}
        _axis_alone(group, alone_scores, references[vehicle]["pso_nominal"])
    for session in sessions:
        ref = references[session["vehicle"]]
        session["ratio"] = {a: session["ise"][a] / ref["pso"][a] for a in AXES}
        session["worse_than_defaults"] = [a for a in AXES if session["ise"][a] > ref["defaults"][a]]

    doc = {"settings": {"loop": loop_name(state), "seeds": tune_seeds, "durations_s": list(durations),
                        "vehicles": list(vehicles), "eval_scenario": EVAL_SCENARIO,
                        "eval_seed": EVAL_SEED, "tune_scenario": TUNE_SCENARIO,
                        "pso": {"scenario": PSO_SCENARIO, "seed": PSO_SEED, "swarm": pso_swarm,
                                "iterations": pso_iters}, "params": dict(extra)},
           "pso": pso, "references": references,
           "sessions": [{k: v for k, v in s.items() if k != "summary"} for s in sessions],
           "cost_histories": [{"vehicle": s["vehicle"], "seed": s["seed"],
                               "duration_s": s["duration_s"], "start": s["start"],
                               "cost": {a: s["summary"].get(a, {}).get("cost_history", [])
                                        for a in AXES}} for s in sessions]}
    doc["wall_s"] = time.perf_counter() - started
    (out / "campaign.json").write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    (out / "campaign.md").write_text(campaign_markdown(doc))
    return doc


def _alone_sets(sessions: list[dict], pso_gains: dict) -> list[dict]:
    """Each session's gains on one axis, PSO's nominal gains on the other three (session-major,
    axes in ``AXES`` order): what :func:`_axis_alone` scores."""
    return [{**pso_gains, axis: s["gains"][axis]} for s in sessions for axis in AXES]


def _axis_alone(sessions: list[dict], scores: list[dict], pso_ise: dict) -> None:
    """Each session's gains on one axis, PSO's nominal gains on the other three (``scores``: the
    ISE of :func:`_alone_sets` on the session's vehicle): the ISE of that axis.

    paper-step-nodist steps roll, pitch, yaw and the 5 m climb at once, so an axis's ISE
    there depends on the other axes' gains too (the climb and the roll/pitch step take the
    motor headroom yaw needs). ``ise_alone[a] / PSO's ISE[a]`` is what axis a's own gains
    are worth, with the coupling held at PSO's; ``ratio`` is the full, coupled comparison.
    """
    for i, session in enumerate(sessions):
        session["ise_alone"] = {a: scores[i * len(AXES) + j][a] for j, a in enumerate(AXES)}
        session["ratio_alone"] = {a: session["ise_alone"][a] / pso_ise[a] for a in AXES}


def _ratio_statistics(group: list[dict], duration: float, key: str, label: str) -> list[str]:
    """The median and worst rows of one duration's ratios (``key``: ratio or ratio_alone)."""
    return [f"| {duration:g} s | {name}{label} | " + " | ".join(
                f"{fn([s[key][a] for s in group]):.2f}×" for a in AXES) + " |"
            for name, fn in (("median ratio", statistics.median), ("worst ratio", max))]


LOOP_LINE = {
    "sensors": "Loop: **the sensors** (SYS_EST_SRC 1: the vehicle's IMU, magnetometer, barometer "
               "and GPS through its estimator and filters; SMESC's flights, PSO and the "
               "evaluation all fly it; `--state` for the paper's measured-state model).",
    "state": "Loop: **the paper's measured-state model** (its §4.1, SYS_EST_SRC 0: truth plus "
             "noise, no estimator or filters; `--state`) for SMESC's flights, PSO and the "
             "evaluation."}


def _g(value: float) -> str:
    return f"{value:.3g}"


def campaign_markdown(doc: dict) -> str:
    """The campaign's tables: per seed and duration, then medians; robustness if flown."""
    settings = doc["settings"]
    pso = doc["pso"]
    lines = [f"# SMESC campaign — tuned on {settings['tune_scenario']}, judged on "
             f"{settings['eval_scenario']} (seed {settings['eval_seed']})", "",
             LOOP_LINE[settings.get("loop", "state")], ""]
    nominal = [s for s in doc["sessions"] if s["vehicle"] == "nominal"]
    ref = doc["references"].get("nominal")
    if nominal and ref:
        flags = pso["nominal"]["on_bound"]
        lines += ["ISE per axis; in brackets the ratio to PSO's ISE (below 1: SMESC better). "
                  "`*` marks a PSO gain on its bound (Kp, Ki, Kd).", "",
                  "| duration | seed | " + " | ".join(AXES) + " |",
                  "|---|---|" + "---|" * len(AXES)]
        lines.append("| — | defaults | " + " | ".join(
            f"{_g(ref['defaults'][a])} ({ref['defaults'][a] / ref['pso'][a]:.2f}×)" for a in AXES) + " |")
        lines.append("| — | PSO | " + " | ".join(
            f"{_g(ref['pso'][a])}{' *' + ''.join('PID'[i] for i in range(3) if flags[a][i]) if any(flags[a]) else ''}"
            for a in AXES) + " |")
        for s in sorted(nominal, key=lambda s: (s["duration_s"], s["seed"])):
            lines.append(f"| {s['duration_s']:g} s | {s['seed']} | " + " | ".join(
                f"{_g(s['ise'][a])} ({s['ratio'][a]:.2f}×)" for a in AXES) + " |")
        lines += ["", "| duration | statistic | " + " | ".join(AXES) + " |",
                  "|---|---|" + "---|" * len(AXES)]
        for duration in settings["durations_s"]:
            group = [s for s in nominal if s["duration_s"] == duration]
            lines += _ratio_statistics(group, duration, "ratio", "")
            worse = sum(1 for s in group if s["worse_than_defaults"])
            lines.append(f"| {duration:g} s | seeds worse than defaults on some axis | "
                         + f"{worse} of {len(group)} |" + " |" * (len(AXES) - 1))
        lines.append("")
        if all("ratio_alone" in s for s in nominal):
            lines += ["Each axis's own gains, the other three axes on PSO's gains (paper-step-nodist "
                      "steps every axis at once, so the ratios above include what the other axes' "
                      "gains do to an axis): ratio to PSO's ISE.", "",
                      "| duration | statistic | " + " | ".join(AXES) + " |",
                      "|---|---|" + "---|" * len(AXES)]
            for duration in settings["durations_s"]:
                group = [s for s in nominal if s["duration_s"] == duration]
                lines += _ratio_statistics(group, duration, "ratio_alone", ", axis alone")
            lines.append("")
        lines += ["PSO gains (nominal): " + "; ".join(
            f"{a} " + ", ".join(f"{v:.4g}" for v in pso['nominal']['gains'][a]) for a in AXES), ""]
    changed = [v for v in settings["vehicles"] if v != "nominal"]
    if changed:
        lines += [f"## Robustness — changed vehicles, {settings['durations_s'][0]:g} s of tuning, "
                  f"median over {len(settings['seeds'])} seeds", "",
                  "(a) PSO's nominal gains fixed, (b) SMESC warm-started from them, (c) SMESC from "
                  "the defaults, (d) PSO re-run on the changed vehicle (oracle). ISE; (b)/(a) and "
                  "(b)/(d) ratios; last, (b)/(a) with SMESC's gains on that axis only (PSO's nominal "
                  "gains on the other three).", "",
                  "| vehicle | axis | (a) PSO nominal | (b) SMESC warm | (c) SMESC cold | (d) PSO oracle "
                  "| (b)/(a) | (b)/(d) | (b)/(a), axis alone |", "|---|---|---|---|---|---|---|---|---|"]
        wins = cases = 0
        worst_vs_a = 0.0
        vs_oracle = []
        for vehicle in changed:
            ref = doc["references"][vehicle]
            group = [s for s in doc["sessions"] if s["vehicle"] == vehicle]
            for a in AXES:
                warm = statistics.median(s["ise"][a] for s in group if s["start"] == "pso")
                cold = statistics.median(s["ise"][a] for s in group if s["start"] == "defaults")
                worst_warm = max(s["ise"][a] for s in group if s["start"] == "pso")
                ra, rd = warm / ref["pso_nominal"][a], warm / ref["pso"][a]
                worst_vs_a = max(worst_vs_a, worst_warm / ref["pso_nominal"][a])
                vs_oracle.append(rd)
                cases += 1
                wins += warm < ref["pso_nominal"][a]
                alone = statistics.median(s["ratio_alone"][a] for s in group if s["start"] == "pso")
                lines.append(f"| {vehicle} | {a} | {_g(ref['pso_nominal'][a])} | {_g(warm)} | {_g(cold)} "
                             f"| {_g(ref['pso'][a])} | {ra:.2f}× | {rd:.2f}× | {alone:.2f}× |")
        lines += ["", f"Warm-started SMESC beats PSO's fixed nominal gains in {wins} of {cases} "
                  f"(vehicle, axis) cases (median over seeds); worst single seed vs (a): "
                  f"{worst_vs_a:.2f}×; median of (b)/(d): {statistics.median(vs_oracle):.2f}×.", ""]
    lines.append(f"Campaign wall time: {doc['wall_s']:.0f} s.")
    return "\n".join(lines) + "\n"
