"""``quad-experiment paper --out DIR``: the paper's experiments, through the two-process SITL.

Every flight is a real ``quad-sitl`` run (simulator + autopilot processes over UDP MAVLink);
PSO runs offline on the batched dynamics (``quad-tune pso``), as the paper's baseline does.

What is flown (seed ``--seed`` for every evaluation flight, never used by a tuning flight):

* ``default``  — the baseline gains of ``params/*.yaml``;
* ``smesc``    — a 60 s SMESC tuning flight (``smesc-tune``), then the scenario with the tuned
  gains fixed;
* ``pso``      — ``quad-tune pso`` on ``paper-step`` (the evaluation scenario with its
  disturbances: PSO optimizes exactly the reported cost, SMESC never sees it), then flown;
* ``smesc_long`` — the same with 5 minutes of tuning instead of 60 s;
* ``smesc_eq20`` — the same SMESC flight with the paper's literal eq. (20) (``SMESC_LAW=1``);
* Tables 3–4 and Figs. 6–8 on ``paper-step-nodist`` (noise, no disturbance: the paper's
  comparative study), Fig. 9 on ``paper-step`` (the §4.3 disturbances);
* robustness (what the paper lacks): mass ±30 %, inertia ±30 %, motor efficiency −20 %, with
  the paper's disturbances — PSO's nominal gains fixed vs SMESC re-tuning online on the
  changed vehicle (its tuning flight flies the changed vehicle too).

Outputs: ``table3.md``, ``table4.md``, ``robustness.md``, ``results.json`` and
``fig5_cost.png`` … ``fig9_disturbance.png``. Nothing is tuned to the report: every number is
what the flights measured.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from autopilot.experiments.campaign import VEHICLES, CampaignError, run_campaign
from autopilot.sitl.launcher import SitlConfig, SitlError, run_sitl
from autopilot.tuning.cli import ProgressBar, pso_report, tune_params_file
from autopilot.tuning.pso import PsoConfig
from autopilot.tuning.report import AXES, EFFORT_UNITS, axis_signals, markdown_table, plot_smesc_costs
from params.names import GAIN_PARAMS
from params.schema import ParamSchema
from params.store import ParamStore, load_file, save_atomic
from simlink.contract.scenario import load_scenario, resolve_scenario_path

VARIANTS = {
    "mass +30 %": {"mass_scale": 1.3},
    "mass -30 %": {"mass_scale": 0.7},
    "inertia +30 %": {"inertia_scale": 1.3},
    "inertia -30 %": {"inertia_scale": 0.7},
    "motor efficiency -20 %": {"motor_efficiency": [0.8, 0.8, 0.8, 0.8]},
}
LABELS = {"roll": "Roll φ", "pitch": "Pitch θ", "yaw": "Yaw ψ", "altitude": "Altitude z"}


class ExperimentError(RuntimeError):
    pass


def _sitl(out: Path, **options) -> dict:
    """One ``quad-sitl --state`` run on ephemeral ports (``options``: :class:`SitlConfig`
    fields): the paper's experiments fly its measured-state model (§4.1: truth plus noise,
    SYS_EST_SRC 0), not the vehicle's sensors, and PSO's batch evaluation flies the same loop."""
    shown = " ".join(f"{k}={v}" for k, v in options.items() if k != "plots")
    print(f"quad-experiment: flying (the paper's measured-state model) {shown}", file=sys.stderr, flush=True)
    return run_sitl(SitlConfig(out=out, sim_port=0, gcs_port=0, api_port=0, state=True, **options))


def _variant_scenario(base: str, variant: dict, folder: Path, name: str) -> Path:
    """A copy of a shipped scenario with a vehicle variation (mass/inertia/motors)."""
    raw = yaml.safe_load(resolve_scenario_path(base).read_text())
    raw["name"] = f"{raw['name']}-{name}"
    raw["vehicle"] = dict(raw.get("vehicle") or {}, **variant)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{raw['name']}.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def _params_file(path: Path, **values) -> Path:
    store = ParamStore(ParamSchema.load())
    for name, value in values.items():
        store.set(name, value)
    save_atomic(store, path)
    return path


def _run_pso(out: Path, scenario: str, seed: int, swarm: int, iters: int, duration: float | None) -> Path:
    target = out / "pso.params"
    print(f"quad-experiment: PSO {swarm} particles x {iters} iterations on {scenario}",
          file=sys.stderr, flush=True)
    flown = load_scenario(resolve_scenario_path(scenario))
    if duration is not None:
        flown = replace(flown, duration_s=duration)
    config = PsoConfig(swarm_size=swarm, iterations=iters, seed=seed)
    # the paper's measured-state model (its §4.1), as every flight of quad-experiment paper
    result = tune_params_file(flown, None, target, config, progress=ProgressBar(sys.stderr, AXES),
                              sensors=False)
    (out / "pso.txt").write_text(pso_report(result, flown, config, None, target) + "\n")
    return target


def _improvement(smesc: float | None, pso: float | None) -> str:
    if smesc is None or pso is None or pso == 0:
        return "—"
    return f"{100.0 * (pso - smesc) / pso:+.0f} %"


def _fmt(value, digits=3) -> str:
    return "—" if value is None else f"{value:.{digits}g}"


def table4(smesc_axes: dict, pso_axes: dict) -> str:
    lines = ["| Variable | Method | Rise time (s) | Settling time (s) | Overshoot (%) | ISE "
             "| Rise time improvement | Settling time improvement | Overshoot improvement "
             "| ISE improvement |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for axis in AXES:
        s, p = smesc_axes.get(axis), pso_axes.get(axis)
        if s is None or p is None:
            continue
        lines.append(f"| {LABELS[axis]} | SMESC | {_fmt(s['rise_time_s'])} | {_fmt(s['settling_time_s'])} "
                     f"| {_fmt(s['overshoot_pct'])} | {_fmt(s['ise'])} "
                     f"| {_improvement(s['rise_time_s'], p['rise_time_s'])} "
                     f"| {_improvement(s['settling_time_s'], p['settling_time_s'])} "
                     f"| {_improvement(s['overshoot_pct'], p['overshoot_pct'])} "
                     f"| {_improvement(s['ise'], p['ise'])} |")
        lines.append(f"| | PSO | {_fmt(p['rise_time_s'])} | {_fmt(p['settling_time_s'])} "
                     f"| {_fmt(p['overshoot_pct'])} | {_fmt(p['ise'])} | | | | |")
    lines += ["", "Improvement = (PSO − SMESC) / PSO: positive means SMESC is better (shorter, "
              "smaller). The paper claims ≈ +40 % rise time, ≈ +30 % settling time and > +60 % "
              "overshoot."]
    return "\n".join(lines)


def bound_flags(params_files: dict[str, Path]) -> str:
    """Which tuned gains sit on their param's bound (within 1 %): there the bound, not the
    vehicle, decides what "optimal" means (params/README.md says where the bounds come from)."""
    lines = []
    for label, path in params_files.items():
        store = ParamStore(ParamSchema.load())
        load_file(store, path)
        hits = []
        for names in GAIN_PARAMS.values():
            for name in names:
                defn, value = store.schema[name], float(store.get(name))
                if value >= 0.99 * defn.max:
                    hits.append(f"{name} = {value:.4g} (max)")
                elif defn.min > 0 and value <= 1.01 * defn.min:
                    hits.append(f"{name} = {value:.4g} (min)")
        lines.append(f"* {label}: " + (", ".join(hits) if hits else "no gain on a bound"))
    return "Gains on a bound:\n\n" + "\n".join(lines)


def robustness_table(results: dict) -> str:
    lines = ["| Vehicle | Axis | ISE default | ISE PSO (nominal gains) | ISE SMESC (re-tuned online) "
             "| best |", "|---|---|---|---|---|---|"]
    for variant, entry in results.items():
        for axis in AXES:
            values = {k: (entry[k]["axes"].get(axis) or {}).get("ise") for k in ("default", "pso", "smesc")}
            finite = {k: v for k, v in values.items() if v is not None}
            best = min(finite, key=finite.get) if finite else "—"
            lines.append(f"| {variant} | {axis} | {_fmt(values['default'])} | {_fmt(values['pso'])} "
                         f"| {_fmt(values['smesc'])} | {best} |")
    wins = sum(1 for entry in results.values() for axis in AXES
               if (entry["smesc"]["axes"].get(axis) or {}).get("ise", math.inf)
               < (entry["pso"]["axes"].get(axis) or {}).get("ise", math.inf))
    total = len(results) * len(AXES)
    lines += ["", f"SMESC has the lower ISE than PSO's fixed gains in {wins} of {total} "
              "(vehicle, axis) cases. All flights with the paper's disturbances (paper-step)."]
    return "\n".join(lines)


def _load_truth(out: Path) -> np.ndarray:
    with np.load(out / "timeseries.npz") as data:
        return data["truth"]


def _plot_overlay(runs: dict[str, Path], path: Path, title: str, efforts: bool = False) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for label, out in runs.items():
        record = _load_truth(out)
        signals = axis_signals(record)
        for ax, axis in zip(axes.flat, AXES):
            response, effort = signals[axis]
            if efforts:
                ax.plot(record[:, 0], effort, label=label)
                ax.set_ylabel(f"{axis} effort ({EFFORT_UNITS[axis]})")
            else:
                scale = 1.0 if axis == "altitude" else 180.0 / math.pi
                ax.plot(record[:, 0], response * scale, label=label)
                ax.set_ylabel(f"{axis} ({'m' if axis == 'altitude' else 'deg'})")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    axes[0, 0].legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_paper(out: Path, seed: int, swarm: int, iters: int, quick: bool) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    flights = out / "flights"
    # --quick: a smoke run of every output, not results. 6 s of tuning measures a few windows of
    # every attitude axis (1 s / 1.5 s windows; altitude's 6 s window is not reached); 2.5 s
    # evaluation flights hold the steps and paper-step's first gust (at 2 s)
    tune = {"tune_duration": 6.0} if quick else {}
    eval_duration = {"duration": 2.5} if quick else {}
    results: dict = {}

    # --quick: no per-flight responses.png / smesc_cost.png (a second of CPU each; the
    # experiment's own figures come from the flights' timeseries.npz and smesc.json)
    plots = {"plots": False} if quick else {}

    def fly(name, **options):
        doc = _sitl(flights / name, **options, **plots)
        results[name] = doc
        return doc

    # the comparative study: no disturbances (Tables 3-4, Figs. 6-8)
    nodist = {"scenario": "paper-step-nodist", "seed": seed, **eval_duration}
    fly("default", tuner="fixed", **nodist)
    fly("smesc", tuner="smesc", **nodist, **tune)
    pso_params = _run_pso(out, "paper-step", seed + 1000, swarm, iters, 2.5 if quick else None)
    fly("pso", tuner="fixed", params=pso_params, **nodist)
    fly("smesc_long", tuner="smesc", tune_duration=9.0 if quick else 300.0, **nodist)
    eq20 = _params_file(out / "eq20.params", SMESC_LAW=1)
    fly("smesc_eq20", tuner="smesc", params=eq20, **nodist, **tune)
    # disturbance rejection (Fig. 9)
    disturbance = {}
    for name, params in (("default", None), ("smesc", flights / "smesc" / "tuned.params"),
                         ("pso", pso_params)):
        disturbance[name] = _sitl(flights / f"disturbance-{name}", tuner="fixed", params=params,
                                  scenario="paper-step", seed=seed, **eval_duration, **plots)
    # robustness: changed vehicles, with the paper's disturbances
    robustness = {}
    variants = dict(list(VARIANTS.items())[:1]) if quick else VARIANTS
    for index, (variant, change) in enumerate(variants.items()):
        tag = f"v{index}"
        step = _variant_scenario("paper-step", change, out / "scenarios", tag)
        tune_scn = _variant_scenario("smesc-tune", change, out / "scenarios", tag)
        entry = {}
        flight = {"scenario": str(step), "seed": seed, **eval_duration, **plots}
        entry["default"] = _sitl(flights / f"{tag}-default", tuner="fixed", **flight)
        entry["pso"] = _sitl(flights / f"{tag}-pso", tuner="fixed", params=pso_params, **flight)
        entry["smesc"] = _sitl(flights / f"{tag}-smesc", tuner="smesc", tune_scenario=str(tune_scn),
                               **flight, **tune)
        robustness[variant] = entry

    # reports
    (out / "table3.md").write_text(
        markdown_table(results["smesc"]["axes"], "Table 3 — SMESC-tuned PID on paper-step-nodist "
                       f"(seed {seed})") + "\n\n"
        + markdown_table(results["default"]["axes"], "For reference: the default gains") + "\n")
    (out / "table4.md").write_text(
        f"**Table 4 — SMESC (60 s of online tuning) vs PSO (paper-step-nodist, seed {seed})**\n\n"
        + table4(results["smesc"]["axes"], results["pso"]["axes"]) + "\n\n"
        + "**The same with 5 min of online tuning**\n\n"
        + table4(results["smesc_long"]["axes"], results["pso"]["axes"]) + "\n\n"
        + bound_flags({"SMESC (60 s)": flights / "smesc" / "tuned.params",
                       "SMESC (5 min)": flights / "smesc_long" / "tuned.params",
                       "PSO": pso_params}) + "\n")
    (out / "robustness.md").write_text("**Robustness — changed vehicles, paper disturbances (seed "
                                       f"{seed})**\n\n" + robustness_table(robustness) + "\n")
    plot_smesc_costs(results["smesc"]["smesc"], out / "fig5_cost.png")
    plot_smesc_costs(results["smesc_eq20"]["smesc"], out / "fig5_cost_eq20.png")
    _plot_overlay({"SMESC": flights / "smesc"}, out / "fig6_responses.png",
                  "Fig. 6 — SMESC-tuned responses (paper-step-nodist)")
    _plot_overlay({"SMESC": flights / "smesc"}, out / "fig7_controls.png",
                  "Fig. 7 — control efforts (paper-step-nodist)", efforts=True)
    _plot_overlay({"SMESC": flights / "smesc", "PSO": flights / "pso", "default": flights / "default"},
                  out / "fig8_smesc_vs_pso.png", "Fig. 8 — SMESC vs PSO (paper-step-nodist)")
    _plot_overlay({"SMESC": flights / "disturbance-smesc", "PSO": flights / "disturbance-pso",
                   "default": flights / "disturbance-default"}, out / "fig9_disturbance.png",
                  "Fig. 9 — disturbance rejection (paper-step: gusts at 2, 4, 6 s)")
    summary = {name: doc["axes"] for name, doc in results.items()}
    summary["disturbance"] = {name: doc["axes"] for name, doc in disturbance.items()}
    summary["robustness"] = {variant: {k: v["axes"] for k, v in entry.items()}
                             for variant, entry in robustness.items()}
    summary["smesc_tuning"] = {name: results[name]["smesc"]
                               for name in ("smesc", "smesc_long", "smesc_eq20")}
    summary["settings"] = {"seed": seed, "pso_swarm": swarm, "pso_iters": iters, "quick": quick}
    (out / "results.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="quad-experiment", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="experiment", required=True)
    paper = sub.add_parser("paper", help="Tables 3-4, robustness, Figs. 5-9")
    paper.add_argument("--out", required=True, help="output folder")
    paper.add_argument("--seed", type=int, default=7, help="seed of every evaluation flight")
    paper.add_argument("--swarm", type=int, default=30, help="PSO particles")
    paper.add_argument("--iters", type=int, default=50, help="PSO iterations")
    paper.add_argument("--quick", action="store_true",
                       help="short flights and fewer variants (a smoke run, not the results)")
    campaign = sub.add_parser("smesc-campaign", help="SMESC tuning over seeds, durations and "
                              "vehicles, judged against PSO (campaign.md, campaign.json)")
    campaign.add_argument("--out", required=True, help="output folder")
    campaign.add_argument("--seeds", type=int, default=5, help="tuning seeds (101, 102, ...)")
    campaign.add_argument("--durations", default="60,180",
                          help="tuning flight durations in s, comma-separated")
    campaign.add_argument("--vehicles", default="nominal",
                          help="comma-separated: " + ", ".join(VEHICLES) + " (robustness: any "
                               "but nominal)")
    campaign.add_argument("--workers", type=int, default=2, help="parallel tuning flights")
    campaign.add_argument("--swarm", type=int, default=30, help="PSO particles")
    campaign.add_argument("--iters", type=int, default=50, help="PSO iterations")
    campaign.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                          help="a param value for every tuning flight (repeatable)")
    campaign.add_argument("--state", action="store_true",
                          help="fly the paper's measured-state model (its §4.1, SYS_EST_SRC 0) "
                               "instead of the sensors, for SMESC, PSO and the evaluation")
    args = parser.parse_args(argv)
    if args.experiment == "smesc-campaign":
        return _campaign_main(args)
    try:
        run_paper(Path(args.out), args.seed, args.swarm, args.iters, args.quick)
    except (ExperimentError, SitlError, OSError, ValueError) as exc:
        print(f"quad-experiment: error: {exc}", file=sys.stderr)
        return 1
    for name in ("table3.md", "table4.md", "robustness.md"):
        print((Path(args.out) / name).read_text())
    print(f"results in {Path(args.out).resolve()}/")
    return 0


def _campaign_main(args) -> int:
    try:
        durations = tuple(float(d) for d in args.durations.split(",") if d.strip())
        vehicles = tuple(v.strip() for v in args.vehicles.split(",") if v.strip())
        params = {}
        for assignment in args.param:
            name, sep, value = assignment.partition("=")
            if not sep:
                raise CampaignError(f"--param {assignment!r}: expected NAME=VALUE")
            params[name.strip()] = float(value)
        doc = run_campaign(Path(args.out), args.seeds, durations, vehicles, args.workers,
                           args.swarm, args.iters, params, state=args.state)
    except (CampaignError, ValueError, OSError) as exc:
        print(f"quad-experiment: error: {exc}", file=sys.stderr)
        return 1
    print((Path(args.out) / "campaign.md").read_text())
    print(f"results in {Path(args.out).resolve()}/ ({doc['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
