"""quad-sitl end to end: two real processes, lockstep over UDP MAVLink on loopback."""

from __future__ import annotations

import json
import math

import pytest

from autopilot.sitl.inprocess import fly_in_process
from autopilot.sitl.launcher import SitlConfig, build_arg_parser, run_sitl
from autopilot.testing.procs import flight_outputs
from params.names import GAIN_PARAMS
from params.qgc_file import import_qgc
from params.schema import ParamSchema
from params.store import ParamStore
from simlink.contract.airframe import NOMINAL
from simlink.contract.scenario import load_scenario
from simlink.simulator import RECORD_COLUMNS, trajectory_sha256

COL = {name: i for i, name in enumerate(RECORD_COLUMNS)}


def test_paper_step_tracks_and_reports(procs, tmp_path):
    """The default job: paper-step for 10 s, Table 3 printed, every output written."""
    out = tmp_path / "run"
    rc, stdout, stderr = procs.run_sitl(["--tuner", "fixed"], out, plots=True)
    assert rc == 0, stderr
    metrics, truth = flight_outputs(out)
    assert metrics["scenario"] == "paper-step" and metrics["tuner"] == "fixed"
    assert metrics["duration_s"] == 10.0 and metrics["dt_s"] == 0.001
    assert len(truth) == 10_000 and metrics["steps"] == 10_000
    assert metrics["real_time_factor"] > 0.0      # reported (its speed is tools/bench.py's job)
    # steady state (last 0.5 s of the flight, after the last disturbance at 6 s): the
    # issue's bounds, 5 cm in altitude and 0.01 rad on each angle
    axes = metrics["axes"]
    assert axes["altitude"]["sse"] < 0.05
    for axis in ("roll", "pitch", "yaw"):
        assert axes[axis]["sse"] < 0.01, (axis, axes[axis])
    for axis in axes.values():
        assert set(axis) == {"rise_time_s", "settling_time_s", "overshoot_pct", "sse", "rmse",
                             "iae", "ise", "max_effort"}
    # the vehicle actually got there (truth, not the autopilot's word for it)
    assert abs(-truth[-1, COL["down_m"]] - 5.0) < 0.05
    assert abs(truth[-1, COL["roll_rad"]] - math.radians(5.0)) < 0.01
    # every rotor command within [0, 1], rotor speeds within the physical limit
    motors = truth[:, COL["motor1"]:COL["motor4"] + 1]
    assert motors.min() >= 0.0 and motors.max() <= 1.0
    rotors = truth[:, COL["rotor1_rad_s"]:COL["rotor4_rad_s"] + 1]
    assert rotors.max() <= NOMINAL.rotor_speed_max_rad_s + 1e-9
    assert (truth[:, COL["armed"]] == 1.0).all()
    # the Table 3 printout and the figure
    assert "| Altitude z (m) |" in stdout and "real-time factor" in stdout
    assert (out / "responses.png").stat().st_size > 10_000
    # nothing lost on the link: a re-send only after a step slower than the 50 ms timeout (a
    # stall of the machine), whose late answer then arrives too, as a stale reply
    assert metrics["link"]["resends"] == metrics["link"]["stale_replies"] <= 3


def test_run_sitl_api_flies_what_the_cli_flies(procs, tmp_path):
    """``run_sitl(SitlConfig(...))`` is ``quad-sitl`` with the same options."""
    options = {action.dest for action in build_arg_parser()._actions if action.dest != "help"}
    assert options == {f.name for f in SitlConfig.__dataclass_fields__.values()}
    doc = run_sitl(SitlConfig(tuner="fixed", seed=3, duration=1.0, out=tmp_path / "api",
                              sim_port=0, gcs_port=0, api_port=0, plots=False))
    rc, _, stderr = procs.run_sitl(["--tuner", "fixed", "--seed", "3", "--duration", "1"], tmp_path / "cli")
    assert rc == 0, stderr
    metrics, _ = flight_outputs(tmp_path / "cli")
    assert doc["flight_sha256"] == metrics["flight_sha256"]
    assert doc["seed"] == 3 and doc["tuner"] == "fixed"


@pytest.mark.heavy
def test_tuner_pso_tunes_offline_then_flies_the_tuned_gains(procs, tmp_path):
    out = tmp_path / "pso"
    rc, stdout, stderr = procs.run_sitl(["--tuner", "pso", "--pso-swarm", "4", "--pso-iters", "2",
                                         "--duration", "1"], out, timeout_s=240)
    assert rc == 0, stderr
    assert "PSO on paper-step" in stdout and f"wrote {out / 'pso.params'}" in stdout
    tuned = ParamStore(ParamSchema.load())
    import_qgc(tuned, out / "pso.params")
    defaults = ParamStore(ParamSchema.load())
    names = [name for axis in GAIN_PARAMS.values() for name in axis]
    assert any(tuned.get(n) != defaults.get(n) for n in names)
    # the flight loaded them: the autopilot's saved params hold the tuned gains
    flown = ParamStore(ParamSchema.load())
    import_qgc(flown, out / "params.params")
    assert all(flown.get(n) == tuned.get(n) for n in names)
    metrics, _ = flight_outputs(out)
    assert metrics["tuner"] == "pso"


@pytest.mark.heavy(20)
def test_same_seed_same_trajectory_other_seed_differs(procs, tmp_path):
    """Same seed, same trajectory, whether the processes spin for their peer's datagram
    (quad-sitl's own default for a scripted flight) or sleep for it (the suite's mode)."""
    shas = []
    for run, (seed, busy_poll_ms) in enumerate(((7, "1"), (7, "0"), (8, "0"))):
        out = tmp_path / f"run{run}"
        # (1 s: two seeds part within the first steps; the runs' length is no part of it)
        rc, _, stderr = procs.run_sitl(["--tuner", "fixed", "--seed", str(seed), "--duration", "1",
                                       "--busy-poll-ms", busy_poll_ms], out)
        assert rc == 0, stderr
        metrics, truth = flight_outputs(out)
        assert json.loads((out / "sim_result.json").read_text())["busy_poll_ms"] == float(busy_poll_ms)
        assert metrics["seed"] == seed
        assert metrics["flight_sha256"] == trajectory_sha256(truth)
        shas.append(metrics["flight_sha256"])
    assert shas[0] == shas[1]
    assert shas[0] != shas[2]


def test_two_process_flight_is_bit_identical_to_in_process(procs, tmp_path):
    """The lockstep makes the UDP flight exactly the in-process one (same code, same bytes)."""
    out = tmp_path / "run"
    rc, _, stderr = procs.run_sitl(["--tuner", "fixed", "--scenario", "takeoff-hold",
                                    "--duration", "2"], out)
    assert rc == 0, stderr
    metrics, truth = flight_outputs(out)
    scenario = load_scenario("takeoff-hold")
    from dataclasses import replace
    scenario = replace(scenario, duration_s=2.0)
    sim, _ = fly_in_process(scenario, ParamStore(ParamSchema.load()))
    assert metrics["flight_sha256"] == sim.flight_sha256()


@pytest.mark.parametrize("instance", [3])
def test_instances_offset_ports_and_system_id(procs, tmp_path, instance):
    """-i N: sim port 4560+N and system id 1+N, so several SITLs run side by side."""
    import socket
    import sys

    from pymavlink.dialects.v20 import common as mavlink

    from autopilot.testing.procs import read_ready_port, wait_exit
    # the default is the sensor mode (HIL_SENSOR, and HIL_GPS: a fix is due at t = 0); --state
    # the paper's measured state
    for mode, expected in (([], ["HIL_SENSOR", "HIL_GPS"]), (["--state"], ["HIL_STATE_QUATERNION", "HIL_SENSOR"])):
        out = tmp_path / f"run{len(mode)}"
        sim = procs.start([sys.executable, "-m", "simlink.server", "-i", str(instance), *mode,
                           "--duration", "0.05", "--out", str(out)], tmp_path / f"sim{len(mode)}.log",
                          stdout=__import__("subprocess").PIPE)
        assert read_ready_port(sim) == 4560 + instance
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.settimeout(5.0)
        mav = mavlink.MAVLink(None, srcSystem=1 + instance, srcComponent=1)
        sock.sendto(mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav), ("127.0.0.1", 4560 + instance))
        data, _ = sock.recvfrom(65535)
        parser = mavlink.MAVLink(None)
        msgs = parser.parse_buffer(data)
        assert [m.get_type() for m in msgs] == expected
        assert all(m.get_srcSystem() == 1 + instance for m in msgs)
        assert msgs[0].time_usec == 0 and msgs[1].time_usec == 0
        sim.terminate()
        wait_exit(sim, 10)
        sock.close()
