"""The vehicle on its sensors through the real link (issue 21): quad-sim's sensor mode and the
autopilot's estimator in two processes, free-running, a few simulated seconds each."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest
import yaml
from pymavlink import mavutil

from autopilot.sitl.inprocess import fly_in_process, on_the_state_loop
from autopilot.testing.procs import flight_outputs
from params.schema import ParamSchema
from params.store import ParamStore
from simlink.contract.scenario import load_scenario
from simlink.simulator import RECORD_COLUMNS

COL = {name: i for i, name in enumerate(RECORD_COLUMNS)}


def test_sensor_flight_is_the_in_process_one_and_reports_its_estimator(procs, tmp_path):
    """quad-sitl --sensors: HIL_SENSOR/HIL_GPS over UDP fly bit for bit the in-process sensor
    flight; metrics.json's estimator report compares the estimate with the truth;
    ESTIMATOR_STATUS is on the GCS link (the tlog)."""
    out = tmp_path / "run"
    rc, stdout, stderr = procs.run_sitl(["--tuner", "fixed", "--sensors", "--scenario", "takeoff-hold",
                                         "--duration", "1.5"], out)
    assert rc == 0, stderr
    metrics, truth = flight_outputs(out)
    scenario = replace(load_scenario("takeoff-hold"), duration_s=1.5)
    store = ParamStore(ParamSchema.load())
    store.set("SYS_EST_SRC", 1)
    sim, _ = fly_in_process(scenario, store, sensors=True)
    assert metrics["flight_sha256"] == sim.flight_sha256()
    est = metrics["estimator"]
    assert est["source"] == "sensors" and est["faults"] == [] and est["steps"] == 1500
    # the first seconds, gyro biases still being learned: loose bounds (docs/estimation.md)
    assert 0.0 < est["tilt_rms_deg"] < 2.0 and 0.0 < est["attitude_rms_deg"] < 5.0
    assert 0.0 < est["altitude_rms_m"] < 0.2 and 0.0 < est["position_rms_m"] < 0.5
    assert set(est["floors"]) == {"tilt_deg", "heading_deg"}
    assert "estimator (sensors): attitude RMS" in stdout
    assert -truth[-1, COL["down_m"]] > 0.8                     # it took off
    log = mavutil.mavlink_connection(str(out / "flight.tlog"))
    statuses = []
    while (msg := log.recv_match(type="ESTIMATOR_STATUS")) is not None:
        statuses.append(msg)
    assert len(statuses) >= 1 and all(m.flags & 1 for m in statuses)       # attitude valid


@pytest.mark.parametrize("scenario, attitude_target_deg", [("takeoff-hold", 0.3), ("paper-step", 1.0)])
@pytest.mark.heavy
def test_the_issue_targets_on_the_sensors(procs, tmp_path, scenario, attitude_target_deg):
    """Issue 21's targets, `quad-sitl --sensors --tuner fixed --seed 1` over the whole flight:
    attitude RMS ≤ 0.3° on takeoff-hold and ≤ 1.0° on paper-step, altitude RMS ≤ 0.15 m, against
    the truth (measured 0.274° / 0.414°, 0.031 m / 0.036 m: docs/estimation.md). The tilt sits at
    the calibrated accelerometer's floor |b_a,xy| / g (0.13° and 0.08° for seed 1) within 0.1°."""
    out = tmp_path / "run"
    rc, _, stderr = procs.run_sitl(["--tuner", "fixed", "--sensors", "--seed", "1", "--scenario", scenario],
                                   out, timeout_s=300.0)
    assert rc == 0, stderr
    est = json.loads((out / "metrics.json").read_text())["estimator"]
    assert est["source"] == "sensors" and est["faults"] == []
    assert 0.0 < est["attitude_rms_deg"] <= attitude_target_deg
    assert 0.0 < est["altitude_rms_m"] <= 0.15
    assert est["tilt_rms_deg"] < est["floors"]["tilt_deg"] + 0.1


def test_state_flag_flies_the_papers_measured_state_model(procs, tmp_path):
    """quad-sitl --state: quad-sim serves HIL_STATE_QUATERNION (the paper's §4.1 model), the
    autopilot's SYS_EST_SRC is 0, and the flight is the in-process state-loop flight bit for
    bit (what quad-experiment paper, the campaigns and PSO fly); --state with --sensors is
    refused with a clear message and nothing started."""
    out = tmp_path / "run"
    rc, _, stderr = procs.run_sitl(["--tuner", "fixed", "--state", "--duration", "1.5"], out)
    assert rc == 0, stderr
    metrics, _ = flight_outputs(out)
    store = ParamStore(ParamSchema.load())
    scenario = on_the_state_loop(replace(load_scenario("paper-step"), duration_s=1.5), store)
    sim, _ = fly_in_process(scenario, store)
    assert metrics["flight_sha256"] == sim.flight_sha256()
    assert metrics["estimator"]["source"] == "state" and "floors" not in metrics["estimator"]
    rc, _, stderr = procs.run_sitl(["--tuner", "fixed", "--state", "--sensors"], tmp_path / "both")
    assert rc != 0 and "--sensors and --state exclude each other" in stderr
    assert not (tmp_path / "both" / "metrics.json").exists()


def test_gps_loss_through_the_link_lands_level(procs, tmp_path):
    """The GPS goes silent 0.5 s into a hover at 3 m: after GPS_TIMEOUT_S the estimator's fault,
    the commander's failsafe (STATUSTEXT), a level descent on the barometer; no climb, no
    run-away, the processes answer to the end."""
    scenario = {"name": "hover-gps-loss", "duration_s": 2.6, "sensors": True, "airborne": True,
                "initial": {"position_ned_m": [0.0, 0.0, -3.0]},
                "setpoints": [{"t_s": 0.0, "mode": "position", "altitude_m": 3.0}],
                "sensor_faults": [{"t_s": 0.5, "sensor": "gps", "kind": "loss"}]}
    path = tmp_path / "hover-gps-loss.yaml"
    path.write_text(yaml.safe_dump(scenario))
    out = tmp_path / "run"
    rc, _, stderr = procs.run_sitl(["--tuner", "fixed", "--scenario", str(path)], out)
    assert rc == 0, stderr
    metrics, truth = flight_outputs(out)
    log = (out / "quad-autopilot.stderr.log").read_text()
    assert "GPS lost: position estimate invalid" in log and "Failsafe: gps lost, landing" in log
    assert metrics["estimator"]["faults"] == ["gps"] and metrics["steps"] == 2600
    altitude = -truth[:, COL["down_m"]]
    t = truth[:, COL["t_s"]]
    assert altitude.max() < 3.2 and altitude[-1] < altitude[t <= 1.5][-1] - 0.3   # it comes down
    drift = math.hypot(truth[-1, COL["north_m"]], truth[-1, COL["east_m"]])
    assert drift < 1.5
    assert (truth[:, COL["armed"]] == 1.0).all()
