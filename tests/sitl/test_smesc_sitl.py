"""SMESC through the real processes (docs/smesc.md, issue: SMESC online gain adaptation)."""

from __future__ import annotations

import json
import math
import struct
import subprocess
import sys

import pytest
from pymavlink import mavutil

from autopilot.core.control import AXES
from autopilot.sitl.inprocess import fly_in_process
from autopilot.testing.live_vehicle import LiveVehicle
from autopilot.tuning.report import axis_metrics
from params.qgc_file import import_qgc
from params.schema import ParamSchema
from params.store import ParamStore
from simlink.contract.scenario import load_scenario

MAV = mavutil.mavlink


@pytest.mark.heavy(60)
def test_smesc_tuned_gains_beat_the_defaults_on_a_fresh_seed(procs, tmp_path):
    """The main job: a 60 s SMESC tuning flight, then paper-step flown with the tuned gains.
    Flown again *fixed* on a seed neither flight used (99), they must give a lower ISE than
    the default gains on at least three of the four axes."""
    tuned_run = tmp_path / "smesc"
    rc, stdout, stderr = procs.run_sitl([], tuned_run, timeout_s=300)
    assert rc == 0, stderr
    metrics = json.loads((tuned_run / "metrics.json").read_text())
    assert metrics["tuner"] == "smesc" and metrics["smesc_tuning"]["duration_s"] == 60.0
    assert metrics["smesc_tuning"]["real_time_factor"] > 0.0     # the SMESC-on lockstep speed
    assert "with SMESC on" in stdout
    for axis in AXES:
        entry = metrics["smesc"][axis]
        # every window is measured but for the excursion guard's: 1 s roll/pitch, 1.5 s yaw
        # windows and 6 s altitude climbs-and-returns (60, 40, 9 in 60 s); on the sensors the
        # guard discards more roll/pitch windows than on the paper's state model (34-42 kept
        # against 42-44, README)
        assert len(entry["cost_history"]) >= {"roll": 30, "pitch": 30, "yaw": 25, "altitude": 8}[axis]
        assert len(entry["gains_initial"]) == len(entry["gains_final"]) == 3
    assert "| roll |" in stdout and "J best" in stdout
    tuned = tuned_run / "tuned.params"
    store = ParamStore(ParamSchema.load())
    import_qgc(store, tuned)                                 # loadable, every value valid
    assert store.get("SMESC_EN") == 0

    # the validation flights in-process: quad-sitl's exact code path without the sockets
    # (bit-identical to the two-process flight, tests/sitl/test_sitl_flight.py), since the
    # claim here is the tuned gains, and the processes flew the main job above
    ise = {}
    scenario = load_scenario("paper-step", seed=99)
    for label, params_file in (("default", None), ("tuned", tuned)):
        params = ParamStore(ParamSchema.load())
        if params_file is not None:
            import_qgc(params, params_file)
        sim, _ = fly_in_process(scenario, params)
        ise[label] = {axis: m["ise"] for axis, m in axis_metrics(sim.record, scenario).items()}
    better = [axis for axis in AXES if ise["tuned"][axis] < ise["default"][axis]]
    print("validation ISE (seed 99):", ise)
    assert len(better) >= 3 and {"roll", "pitch", "yaw"} <= set(better), ise
    # the cost curve descends visibly: the best roll/pitch window costs at most 70 % of the
    # first (measured 0.56-0.60 on the sensors since the schedule keeps other axes out of the
    # roll/pitch tails, 0.62-0.63 before; 0.45-0.47 on the paper's state model: the
    # defaults start about 2x above PSO's ISE, so no more than ~0.5 is there to gain, and in
    # 60 s SMESC gets less far on the sensors, README)
    for axis in ("roll", "pitch"):
        entry = metrics["smesc"][axis]
        assert entry["best_cost"] <= 0.7 * entry["cost_history"][0], entry["cost_history"][:5]


def test_autotune_command_changes_live_params_a_gcs_sees(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=4.0)
    ack = vehicle.command(MAV.MAV_CMD_DO_AUTOTUNE_ENABLE, 1)
    assert ack.result == MAV.MAV_RESULT_TEMPORARILY_REJECTED     # on the ground
    assert vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.command(MAV.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)).result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.wait_altitude(2.5, 0.2, 20) is not None
    ack = vehicle.command(MAV.MAV_CMD_DO_AUTOTUNE_ENABLE, 1, 1)    # roll only
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    enabled = vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "SMESC_EN")
    assert enabled is not None and struct.unpack("<i", struct.pack("<f", enabled.param_value))[0] == 1
    # the tuner's live outputs: J/g/S per update, and the adapted gains as PARAM_VALUEs
    cost = vehicle.recv("NAMED_VALUE_FLOAT", 20, lambda m: m.name == "SM_R_J")
    assert cost is not None and cost.value > 0.0
    gain = vehicle.recv("PARAM_VALUE", 20, lambda m: m.param_id in ("ATT_ROLL_KP", "ATT_ROLL_KI",
                                                                   "ATT_ROLL_KD"))
    assert gain is not None
    # `quad-gcs watch` shows the tuner's J, g, S beside the live gains
    watch = subprocess.run([sys.executable, "-m", "autopilot.gcs.cli", "--connect",
                            f"udpout:127.0.0.1:{vehicle.gcs_port}", "watch", "--count", "8",
                            "--interval", "0.5"], capture_output=True, text=True, timeout=60)
    assert watch.returncode == 0, watch.stderr
    assert "smesc" in watch.stdout and "R_J=" in watch.stdout and "roll=" in watch.stdout
    vehicle.drain()     # telemetry queued while quad-gcs ran would hide the next COMMAND_ACK
    ack = vehicle.command(MAV.MAV_CMD_DO_AUTOTUNE_ENABLE, 1, 1)
    # no update cap (SMESC_N_UPD = 0): the progress is unknown, UINT8_MAX as MAVLink defines it
    assert ack.result == MAV.MAV_RESULT_IN_PROGRESS and ack.progress == 255
    assert vehicle.command(MAV.MAV_CMD_DO_AUTOTUNE_ENABLE, 0).result == MAV.MAV_RESULT_ACCEPTED
    stopped = vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "SMESC_EN"
                           and struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 0)
    assert stopped is not None
    # only the roll gains were adapted (SMESC_AXES = 1)
    vehicle.gcs.mav.param_request_read_send(1, 1, b"ATT_PITCH_KP", -1)
    pitch = vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "ATT_PITCH_KP")
    assert abs(pitch.param_value - 1.0) < 1e-6       # the default
