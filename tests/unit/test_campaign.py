"""``quad-experiment smesc-campaign``: tuning flights, evaluation, PSO reference, reports."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from autopilot.experiments import campaign
from autopilot.experiments import cli as experiment
from autopilot.experiments.campaign import AXES, EVAL_SEED, TUNE_SEED_BASE, evaluate_gains
from simlink.contract.scenario import load_scenario


@pytest.mark.heavy(20)
def test_small_campaign_writes_tables_with_ratios_to_pso(tmp_path):
    # on the paper's measured state (--state: the cheaper loop); the sensor loop, the
    # default, in the test below
    out = tmp_path / "camp"
    # PSO's smallest search (4 particles, the initial swarm only: the references' plumbing, not
    # an optimum); each 10 s evaluation flight is most of this test's time
    rc = experiment.main(["smesc-campaign", "--out", str(out), "--seeds", "2", "--durations", "6",
                          "--vehicles", "nominal,mass+30", "--workers", "1", "--swarm", "4",
                          "--iters", "1", "--state"])
    assert rc == 0
    doc = json.loads((out / "campaign.json").read_text())
    md = (out / "campaign.md").read_text()
    assert "| 6 s | 101 |" in md and "median ratio" in md and "Robustness" in md
    nominal = [s for s in doc["sessions"] if s["vehicle"] == "nominal"]
    assert [s["seed"] for s in nominal] == [TUNE_SEED_BASE, TUNE_SEED_BASE + 1]
    assert EVAL_SEED not in [s["seed"] for s in doc["sessions"]]     # no tuning flight on it
    for session in doc["sessions"]:
        ref = doc["references"][session["vehicle"]]
        for axis in AXES:
            assert session["ratio"][axis] == session["ise"][axis] / ref["pso"][axis]
        assert session["updates"]["roll"] >= 4          # 1 s windows, every one measured
    # each axis's own gains, judged with PSO's gains on the other three axes
    assert "axis alone" in md
    session = nominal[0]
    pso = doc["pso"]["nominal"]["gains"]
    # (one batch here, another in the campaign: a batch run does not depend on its neighbours)
    *alones, reference = evaluate_gains(
        "nominal", [{**pso, axis: session["gains"][axis]} for axis in AXES] + [pso], state=True)
    for axis, alone in zip(AXES, alones):
        assert session["ise_alone"][axis] == alone[axis]
        assert session["ratio_alone"][axis] == alone[axis] / doc["references"]["nominal"]["pso"][axis]
    assert reference == doc["references"]["nominal"]["pso"]
    # the changed vehicle is tuned cold and warm (from PSO's nominal gains)
    changed = [s for s in doc["sessions"] if s["vehicle"] == "mass+30"]
    assert sorted(s["start"] for s in changed) == ["defaults", "defaults", "pso", "pso"]
    # same seeds, same numbers: a second run reproduces the tuned gains exactly (with 2 workers;
    # PSO's nominal result reused from the first run's cache, as the campaign does)
    (tmp_path / "again").mkdir()
    (tmp_path / "again" / "pso-nominal.json").write_bytes((out / "pso-nominal.json").read_bytes())
    rc = experiment.main(["smesc-campaign", "--out", str(tmp_path / "again"), "--seeds", "2",
                          "--durations", "6", "--workers", "2", "--swarm", "4", "--iters", "1", "--state"])
    again = json.loads((tmp_path / "again" / "campaign.json").read_text())
    assert rc == 0
    assert [s["gains"] for s in again["sessions"]] == [s["gains"] for s in nominal]
    # the loop is recorded
    assert doc["settings"]["loop"] == "state" and "measured-state model" in md
    assert "loop" not in json.loads((out / "pso-nominal.json").read_text())["key"]   # as before


def test_the_campaign_flies_the_sensors_by_default(tmp_path, monkeypatch):
    # PSO's and the evaluation's 10 s flights cut to 2 s: the sensor twin is the slower loop
    def short(name, **kw):
        scenario = load_scenario(name, **kw)
        return replace(scenario, duration_s=min(scenario.duration_s, 2.0))
    monkeypatch.setattr(campaign, "load_scenario", short)
    rc = experiment.main(["smesc-campaign", "--out", str(tmp_path), "--seeds", "1", "--durations", "4",
                          "--workers", "1", "--swarm", "2", "--iters", "1"])
    assert rc == 0
    doc = json.loads((tmp_path / "campaign.json").read_text())
    assert doc["settings"]["loop"] == "sensors"
    assert "Loop: **the sensors**" in (tmp_path / "campaign.md").read_text()
    assert json.loads((tmp_path / "pso-nominal.json").read_text())["key"]["loop"] == "sensors"
    (session,) = doc["sessions"]
    assert [session["ise"]] == evaluate_gains("nominal", [session["gains"]])     # the sensor twin


def test_campaign_rejects_unknown_vehicle(tmp_path):
    assert experiment.main(["smesc-campaign", "--out", str(tmp_path), "--vehicles", "boat"]) == 1
