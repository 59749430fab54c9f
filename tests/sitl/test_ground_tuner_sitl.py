"""``quad-tune smesc --connect``: a ground-side session against real SITL processes (issue 12).

Every vehicle is ``quad-sitl --keep-running`` (or quad-sim + quad-autopilot for signing) on
ephemeral loopback ports, hovering at 5 m on ``smesc-tune`` with the default gains, paced at
4x real time; the tuner runs as its own process, as a user runs it. Every PID is killed at
teardown, whatever the outcome.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from autopilot.gcs.client import GcsClient
from autopilot.sitl.inprocess import fly_in_process
from autopilot.testing.fault_proxy import FaultPlan, UdpFaultProxy
from autopilot.testing.live_vehicle import LiveVehicle
from autopilot.tuning.ground_tuner import (
    EXIT_ABORTED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_REFUSED,
)
from autopilot.tuning.report import axis_metrics
from params.qgc_file import import_qgc
from params.schema import ParamSchema
from params.store import ParamStore
from simlink.contract.scenario import load_scenario

# the measurement tool's vehicle and tuner runners
from tools.ground_vs_onboard import SitlVehicle, gains_from_params, tune_from_ground

SPEED = 4.0
SCHEMA = ParamSchema.load()
ATTITUDE_GAINS = ("ATT_ROLL_KP", "ATT_ROLL_KI", "ATT_ROLL_KD",
                  "ATT_PITCH_KP", "ATT_PITCH_KI", "ATT_PITCH_KD")
MONITOR_SYSTEM_ID = 250     # a second ground station watching the vehicle directly


def default(name: str) -> float:
    return float(SCHEMA[name].default)


def tuner_argv(url: str, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "autopilot.tuning.cli", "smesc", "--connect", url,
            "--out", str(out), "--quiet", *extra]


def wait_until(condition, timeout_s: float, poll) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        poll()
    return condition()


def first_update_seen(monitor: GcsClient, name: str = "ATT_ROLL_KI") -> bool:
    """The tuner's first update moves Ki (at S = 0 the second switching function is
    sin(π/3) > 0): the vehicle's PARAM_VALUE announcement of it."""
    param = monitor.params.get(name)
    return param is not None and param.value != default(name)


@pytest.mark.heavy(50)
def test_ground_session_beats_the_defaults_on_every_attitude_axis(procs, tmp_path):
    # paced at 3x, not 4x: a loaded machine delays the tuner's gain writes in wall time, and
    # a slower vehicle loses less of its time to them (fewer steps skipped for late gains).
    # A minute, as the issue measures it: paper-step-nodist steps roll, pitch and yaw at once,
    # and stiffer roll/pitch gains take the motor headroom yaw needs at the step (default yaw
    # gains: ISE 0.0325 with the default roll/pitch gains, 0.0359 with PSO's), so yaw must
    # improve by more than that coupling costs it; 30 s on a loaded CI machine once did not.
    with SitlVehicle(tmp_path / "vehicle", seed=101, speed_factor=3.0,
                     supervisor=procs) as vehicle:
        # the claim is the tuning, not the link watchdog (its own tests below): a loaded
        # machine running the suite's other flights beside it has stalled telemetry 0.5 s
        rc, stdout, stderr = tune_from_ground(vehicle.url, tmp_path / "tune", 60.0,
                                              extra=("--link-timeout", "2"), timeout_s=240)
        assert rc == EXIT_OK, stdout + stderr
        with GcsClient(vehicle.url, source_system=MONITOR_SYSTEM_ID) as monitor:
            tuned = gains_from_params(tmp_path / "tune" / "tuned.params")
            names = {a: ([f"ATT_{a.upper()}_K{t}" for t in "PID"] if a != "altitude"
                         else ["ALT_KP", "ALT_KI", "ALT_KD"]) for a in tuned}
            # the session ended on its best gains, verified, and left the vehicle holding
            for axis, gains in tuned.items():
                assert [monitor.param_get(n).value for n in names[axis]] == pytest.approx(gains)
            assert monitor.mode == "hold"
    doc = json.loads((tmp_path / "tune" / "smesc.json").read_text())
    assert doc["end"]["verified"] and doc["end"]["on_exit"] == "best"
    assert (tmp_path / "tune" / "smesc_cost.png").stat().st_size > 0
    for name, rate in doc["telemetry_rates_hz"]["measured"].items():
        assert rate >= 0.8 * doc["telemetry_rates_hz"]["requested"][name]
    assert all(entry["updates"] >= 5 for entry in doc["smesc"].values())

    # the scripted step flight of the evaluation with the tuned gains and with the defaults,
    # in-process: the SITL's exact code path without the sockets (bit-identical to the
    # two-process flight, tests/sitl/test_sitl_flight.py, and 5x quicker on a loaded machine)
    scenario = load_scenario("paper-step-nodist")
    tuned_params = ParamStore(SCHEMA)
    import_qgc(tuned_params, tmp_path / "tune" / "tuned.params")
    sim, _ = fly_in_process(scenario, tuned_params)
    tuned_ise = {axis: m["ise"] for axis, m in axis_metrics(sim.record, scenario).items()
                 if axis in tuned}
    sim, _ = fly_in_process(scenario, ParamStore(SCHEMA))
    defaults_ise = {axis: m["ise"] for axis, m in axis_metrics(sim.record, scenario).items()}
    print("paper-step-nodist ISE, tuned:", tuned_ise, "defaults:", defaults_ise)
    for axis in ("roll", "pitch", "yaw"):
        assert tuned_ise[axis] < defaults_ise[axis], axis
    # altitude from the ground is tuned on +-0.75 m steps (its return ramp needs a climb-rate
    # feed-forward another autopilot may not honour), which prefer less damping than the 5 m
    # climb it is judged on (docs/smesc.md's step-size table): on the sensors six runs ended
    # 0.0671-0.0792 against the defaults' 0.0791 (docs/ground_tuner.md), a margin within the
    # runs' spread. So it must not end worse than the defaults beyond that spread; a session
    # that detunes altitude (e.g. 1.1x) still fails here
    assert tuned_ise["altitude"] < 1.02 * defaults_ise["altitude"], "altitude"


def test_telemetry_cut_mid_session_restores_the_original_gains_and_holds(procs, tmp_path):
    with SitlVehicle(tmp_path / "vehicle", seed=102, speed_factor=SPEED,
                     supervisor=procs) as vehicle, \
            UdpFaultProxy(("127.0.0.1", vehicle.gcs_port), FaultPlan(), FaultPlan()) as proxy, \
            GcsClient(vehicle.url, source_system=MONITOR_SYSTEM_ID) as monitor:
        # the proxy's "to_autopilot" direction is vehicle -> tuner here: the telemetry
        tuner = procs.start(tuner_argv(f"udpout:127.0.0.1:{proxy.port}", tmp_path / "tune",
                                       "--axes", "roll,pitch", "--duration", "300"),
                            tmp_path / "tuner.log")
        assert wait_until(lambda: first_update_seen(monitor), 60, lambda: monitor.poll(0.1)), \
            (tmp_path / "tuner.log").read_text()
        proxy.plans["to_autopilot"].loss = 1.0
        # cut for 2 s of wall time: the tuner declares link loss after 0.5 s and restores the
        # originals (its PARAM_SETs still reach the vehicle; their echoes do not, so it
        # retries until the link is back and it can verify them)
        monitor.poll(2.0)
        proxy.plans["to_autopilot"].loss = 0.0
        assert tuner.wait(60) == EXIT_ABORTED, (tmp_path / "tuner.log").read_text()
        for name in ATTITUDE_GAINS:
            assert monitor.param_get(name).value == pytest.approx(default(name)), name
        monitor.poll(1.5)                                   # a fresh HEARTBEAT
        assert monitor.mode == "hold"
        assert proxy.stats.to_autopilot.dropped > 0
    end = json.loads((tmp_path / "tune" / "smesc.json").read_text())["end"]
    assert end["reason"].startswith("link lost") and end["fault"]
    assert end["on_exit"] == "original" and end["verified"] and end["held"]


def test_unknown_param_and_rejected_param_set_leave_verified_original_gains(procs, tmp_path):
    with SitlVehicle(tmp_path / "vehicle", seed=103, speed_factor=SPEED,
                     supervisor=procs) as vehicle, \
            GcsClient(vehicle.url, source_system=MONITOR_SYSTEM_ID) as monitor:
        unknown = tmp_path / "unknown.yaml"
        unknown.write_text("axes:\n  roll:\n    params: [ATT_ROLL_KP, ATT_ROLL_KX, ATT_ROLL_KD]\n"
                           "    bounds: [[0.05, 5.0], [0.01, 0.5], [0.01, 0.6]]\n")
        rc, _, stderr = tune_from_ground(vehicle.url, tmp_path / "unknown", 10.0,
                                         extra=["--map", str(unknown), "--axes", "roll"])
        assert rc == EXIT_REFUSED and "ATT_ROLL_KX" in stderr and "no such parameter" in stderr

        # a map whose Ki bound exceeds the vehicle's own max (0.5), from Ki = 0.45: the first
        # update moves each gain by e^(+-K) (K = 0.15), Ki = 0.523 is refused
        # (VALUE_OUT_OF_RANGE) -- and the gains it set before must go back too. (Not Kd near its
        # max: on the sensors, behind IMU_DGYRO_CUTOFF's 20 Hz filter, roll Kd >= 0.45 is a rate
        # oscillation and 0.58 loses the vehicle, docs/estimation.md)
        ki = monitor.param_set("ATT_ROLL_KI", 0.45).value
        wide = tmp_path / "wide.yaml"
        wide.write_text("axes:\n  roll:\n    params: [ATT_ROLL_KP, ATT_ROLL_KI, ATT_ROLL_KD]\n"
                        "    bounds: [[0.05, 5.0], [0.01, 2.0], [0.01, 0.6]]\n")
        rc, stdout, stderr = tune_from_ground(vehicle.url, tmp_path / "rejected", 30.0,
                                              extra=["--map", str(wide), "--axes", "roll"])
        assert rc == EXIT_ABORTED, stdout + stderr
        assert "VALUE_OUT_OF_RANGE" in stderr
        assert monitor.param_get("ATT_ROLL_KP").value == pytest.approx(default("ATT_ROLL_KP"))
        assert monitor.param_get("ATT_ROLL_KI").value == ki
        assert monitor.param_get("ATT_ROLL_KD").value == pytest.approx(default("ATT_ROLL_KD"))
        monitor.poll(1.5)
        assert monitor.mode == "hold"
    end = json.loads((tmp_path / "rejected" / "smesc.json").read_text())["end"]
    assert end["reason"].startswith("rejected PARAM_SET") and end["verified"]
    assert end["readback"]["ATT_ROLL_KI"]["vehicle"] == pytest.approx(ki)
    assert end["readback"]["ATT_ROLL_KP"]["vehicle"] == pytest.approx(default("ATT_ROLL_KP"))


def test_signing_key_needed_and_ctrl_c_restores_the_original_gains(procs, tmp_path):
    key_file = tmp_path / "signing.key"
    key_file.write_text(os.urandom(32).hex() + "\n")
    vehicle = LiveVehicle(procs, tmp_path / "v", scenario="smesc-tune", speed_factor=SPEED,
                      extra_ap_args=["--scenario", "smesc-tune", "--signing-key", str(key_file)])
    url = f"udpout:127.0.0.1:{vehicle.gcs_port}"
    # without the key the vehicle ignores every request: refused, nothing written
    done = subprocess.run(tuner_argv(url, tmp_path / "unsigned", "--axes", "roll",
                                     "--timeout", "0.5"),
                          check=False, capture_output=True, text=True, timeout=60)
    assert done.returncode == EXIT_REFUSED
    assert "signing-key" in done.stderr and "nothing was written" in done.stderr

    # started with SIGINT ignored, as a shell's background job (or a CI runner) starts it:
    # Ctrl-C must still stop it
    tuner = procs.start(tuner_argv(url, tmp_path / "signed", "--axes", "roll", "--duration",
                                   "300", "--signing-key", str(key_file)),
                        tmp_path / "tuner.log",
                        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    latest: dict[str, float] = {}

    def watch() -> None:
        # the vehicle announces every param change to every ground station (signed frames,
        # readable without the key)
        msg = vehicle.recv("PARAM_VALUE", 0.2)
        if msg is not None:
            latest[msg.param_id] = msg.param_value

    assert wait_until(lambda: latest.get("ATT_ROLL_KI", default("ATT_ROLL_KI"))
                      != pytest.approx(default("ATT_ROLL_KI")), 60, watch), \
        (tmp_path / "tuner.log").read_text()
    tuner.send_signal(signal.SIGINT)
    assert tuner.wait(60) == EXIT_INTERRUPTED, (tmp_path / "tuner.log").read_text()
    end_watch = time.monotonic() + 1.0
    while time.monotonic() < end_watch:
        watch()
    for name in ("ATT_ROLL_KP", "ATT_ROLL_KI", "ATT_ROLL_KD"):
        assert math.isclose(latest.get(name, default(name)), default(name), rel_tol=1e-6), name
    doc = json.loads((tmp_path / "signed" / "smesc.json").read_text())
    assert doc["updates"] >= 1
    assert doc["end"]["on_exit"] == "original" and doc["end"]["verified"]
    assert doc["end"]["reason"].startswith("interrupted")
