"""``quad-tune smesc`` against a scripted PX4-like peer (issue 19): CI has no PX4, so
:mod:`px4_peer` plays PX4's GCS link as the capture in ../shared/px4-captures shows it. Each of
the issue's four failures against a real PX4 is a test here:

1. PX4 binds its GCS link to its first UDP partner: a second ``udpout:`` client hears nothing,
   and the tuner must say to listen (``udpin:``, as QGroundControl) instead;
2. PX4's zero default gains (MC_YAWRATE_D, MPC_Z_VEL_D_ACC) must not stop a session;
3. PX4 sends ATTITUDE_TARGET only when its set-point changes (125 Hz in a hold): no rate floor;
4. an ignored thrust is zero thrust and the last set-point type wins: the session must never
   free-fall the vehicle.

The tuner runs as its own process, as a user runs it; the peer is a thread of this process
on ephemeral loopback ports, paced at 4x real time. Every PID is killed at teardown.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from autopilot.gcs.client import GcsClient
from autopilot.testing.procs import free_udp_port
from autopilot.testing.px4_gcs_peer import MODE_LOITER, Px4Peer

SPEED = 4.0
EXIT_OK, EXIT_REFUSED, EXIT_ABORTED, EXIT_INTERRUPTED = 0, 1, 3, 130
RATE_GAINS = {"roll": ("MC_ROLLRATE_P", "MC_ROLLRATE_I", "MC_ROLLRATE_D"),
              "pitch": ("MC_PITCHRATE_P", "MC_PITCHRATE_I", "MC_PITCHRATE_D"),
              "yaw": ("MC_YAWRATE_P", "MC_YAWRATE_I", "MC_YAWRATE_D"),
              "altitude": ("MPC_Z_VEL_P_ACC", "MPC_Z_VEL_I_ACC", "MPC_Z_VEL_D_ACC")}


@pytest.fixture
def peer():
    """A PX4-like vehicle hovering at 10 m in LOITER; it sends to a free loopback port (its
    14550), where the tuner listens."""
    with Px4Peer(free_udp_port(), speed_factor=SPEED) as vehicle:
        yield vehicle


def tuner_argv(url: str, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "autopilot.tuning.cli", "smesc", "--connect", url,
            "--map", "px4_rate", "--out", str(out), "--quiet", *extra]


def run_tuner(procs, argv: list[str], log: Path, timeout_s: float = 120.0) -> tuple[int, str]:
    proc = procs.start(argv, log)
    try:
        code = proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError(f"quad-tune did not finish in {timeout_s} s:\n{log.read_text()}") from None
    return code, log.read_text()


def listen_url(peer: Px4Peer) -> str:
    return f"udpin:127.0.0.1:{peer.remote[1]}"


def original_gains(peer: Px4Peer, axes) -> dict[str, float]:
    return {name: peer.value(name) for axis in axes for name in RATE_GAINS[axis]}


# -- the four failures --------------------------------------------------------------

def test_a_second_client_is_ignored_and_told_to_listen_with_udpin(procs, peer, tmp_path):
    """Issue 19, failure 1: another ground station talked to PX4 first; ``udpout:`` then gets
    no HEARTBEAT. The tuner must refuse with the exact fix (listen with udpin:)."""
    with GcsClient(f"udpout:127.0.0.1:{peer.port}", timeout_s=0.5) as first:
        assert first.target_system == peer.system_id
        code, log = run_tuner(procs, tuner_argv(f"udpout:127.0.0.1:{peer.port}", tmp_path / "t",
                                                "--timeout", "0.5"), tmp_path / "tuner.log")
    assert peer.partner is not None and peer.ignored_senders      # PX4 kept its first partner
    assert code == EXIT_REFUSED, log
    assert "udpin:" in log and "first ground station" in log, log
    assert not (tmp_path / "t" / "smesc.json").exists()


def test_zero_default_gains_do_not_stop_a_session(procs, peer, tmp_path):
    """Issue 19, failure 2: MC_YAWRATE_D = 0 is PX4's default; the session starts without any
    hand edit, and a zero gain is held at zero (log-scale SMESC cannot move it)."""
    assert peer.value("MC_YAWRATE_D") == 0.0
    before = original_gains(peer, ("yaw",))
    code, log = run_tuner(procs, tuner_argv(listen_url(peer), tmp_path / "t", "--axes", "yaw",
                                            "--duration", "8"), tmp_path / "tuner.log")
    assert code == EXIT_OK, log
    assert peer.value("MC_YAWRATE_D") == 0.0
    assert all(value == 0.0 for name, value in peer.record.param_sets if name == "MC_YAWRATE_D")
    doc = json.loads((tmp_path / "t" / "smesc.json").read_text())
    assert doc["smesc"]["yaw"]["held"] == ["MC_YAWRATE_D"]
    assert doc["smesc"]["yaw"]["updates"] >= 1
    tuned = {n: peer.value(n) for n in RATE_GAINS["yaw"][:2]}
    assert tuned != {n: before[n] for n in RATE_GAINS["yaw"][:2]}        # P, I tuned


def test_attitude_target_sent_only_on_change_is_no_reason_to_refuse(procs, peer, tmp_path):
    """Issue 19, failure 3: PX4 streams ATTITUDE_TARGET at 125 Hz in a hold (its set-point
    rate), whatever interval is asked for; ATTITUDE comes at ~250 Hz. Timing comes from
    ATTITUDE and the time each set-point was sent."""
    code, log = run_tuner(procs, tuner_argv(listen_url(peer), tmp_path / "t", "--axes", "roll",
                                            "--duration", "8"), tmp_path / "tuner.log")
    assert code == EXIT_OK, log
    doc = json.loads((tmp_path / "t" / "smesc.json").read_text())
    assert doc["telemetry_rates_hz"]["measured"]["ATTITUDE"] >= 200
    assert doc["smesc"]["roll"]["updates"] >= 3


@pytest.mark.parametrize("excitation", ["attitude", "rate"])
def test_the_session_never_free_falls_the_vehicle(procs, peer, tmp_path, excitation):
    """Issue 19, failure 4: an ignored thrust is zero thrust and PX4 never combines a position
    target with an attitude target: every attitude (or body-rate) set-point must carry its
    thrust (from the tuner's altitude hold), and no position target is mixed in. Altitude
    within 1 m."""
    peer.mark()
    start = peer.altitude_m
    map_file = tmp_path / "px4_rate.yaml"
    map_file.write_text((Path(__file__).parents[2] / "params" / "maps" / "px4_rate.yaml")
                        .read_text().replace("excitation: attitude", f"excitation: {excitation}"))
    argv = tuner_argv(listen_url(peer), tmp_path / "t", "--axes", "roll,pitch", "--duration", "10")
    argv[argv.index("px4_rate")] = str(map_file)
    code, log = run_tuner(procs, argv, tmp_path / "tuner.log")
    assert code == EXIT_OK, log
    record = peer.record
    kind = "rates" if excitation == "rate" else "attitude"
    assert record.setpoints.get(kind, 0) > 100, record.setpoints
    assert record.thrust_ignored == 0 and "position" not in record.setpoints, record.setpoints
    assert start - 1.0 < record.altitude_min_m and record.altitude_max_m < start + 1.0, \
        (start, record.altitude_min_m, record.altitude_max_m)
    assert record.failsafes == 0 and peer.mode == MODE_LOITER


@pytest.mark.heavy(20)
def test_yaw_apart_keeps_an_allocation_leak_out_of_the_roll_windows(procs, tmp_path):
    """PX4 none_iris flying in quad-sim: its allocation (CA_ROTOR*, front arms wider than the
    rear ones) turns yaw torque into roll torque on quad-sim's square X (-0.47 of roll's unit),
    so with yaw stepping in the roll and pitch phase the roll windows that a yaw step falls into
    overshoot and trip the excursion guard: on the real PX4, 18 of 23 roll windows discarded in
    60 s and roll left on its defaults. The shipped map tunes yaw in a phase of its own; the same
    map without it (one phase) reproduces the failure on the peer with that leak."""
    shipped = Path(__file__).parents[2] / "params" / "maps" / "px4_rate.yaml"
    one_phase = tmp_path / "one_phase.yaml"
    text = shipped.read_text()
    assert "\nphases: [[roll, pitch], [yaw]]\n" in text
    one_phase.write_text(text.replace("\nphases: [[roll, pitch], [yaw]]\n", "\n"))
    roll = {}
    for name, map_arg in (("one phase", str(one_phase)), ("shipped", "px4_rate")):
        with Px4Peer(free_udp_port(), speed_factor=SPEED, yaw_to_roll_leak=-0.47) as leaky:
            argv = tuner_argv(listen_url(leaky), tmp_path / name, "--duration", "20")
            argv[argv.index("px4_rate")] = map_arg
            code, log = run_tuner(procs, argv, tmp_path / f"{name}.log")
            assert code == EXIT_OK, log
        doc = json.loads((tmp_path / name / "smesc.json").read_text())
        roll[name] = doc["smesc"]["roll"]
        assert [p["axes"] for p in doc["phases"]] == (
            [["roll", "pitch", "yaw"]] if name == "one phase" else [["roll", "pitch"], ["yaw"]])
        assert doc["smesc"]["pitch"]["discarded_windows"] == 0          # no leak into pitch
    # (measured: one phase 7-19 of roll's windows discarded, 5-9 updates; apart 0, 19-28)
    assert roll["one phase"]["discarded_windows"] >= 4, roll["one phase"]
    assert roll["shipped"]["discarded_windows"] <= 1, roll["shipped"]
    assert roll["one phase"]["updates"] < 0.7 * roll["shipped"]["updates"], roll
    assert roll["shipped"]["updates"] >= 15
    assert roll["shipped"]["best_cost"] < 0.8 * roll["shipped"]["cost_history"][0]


# -- the rest of PX4 mode -------------------------------------------------------------------

def test_altitude_is_tuned_in_its_own_session_with_position_setpoints_only(procs, peer, tmp_path):
    """MPC_Z_VEL_D_ACC = 0 (PX4's default) is held; the vertical loop is PX4's own, flown by
    position set-points, never an attitude target with or without thrust."""
    peer.mark()
    start = peer.altitude_m
    code, log = run_tuner(procs, tuner_argv(listen_url(peer), tmp_path / "t", "--axes",
                                            "altitude", "--duration", "12"), tmp_path / "tuner.log")
    assert code == EXIT_OK, log
    assert set(peer.record.setpoints) == {"position"}, peer.record.setpoints
    assert peer.value("MPC_Z_VEL_D_ACC") == 0.0
    assert start - 1.0 < peer.record.altitude_min_m and peer.record.altitude_max_m < start + 1.0
    doc = json.loads((tmp_path / "t" / "smesc.json").read_text())
    assert doc["smesc"]["altitude"]["held"] == ["MPC_Z_VEL_D_ACC"]


FAULTS = {
    "link cut": lambda peer: peer.cut_link(1.5),
    "envelope": lambda peer: peer.kick(0, math.radians(30.0)),
    "Ctrl-C": None,
    # (the vehicle keeps MC_ROLLRATE_I as it is and echoes that: the first roll update fails)
    "PARAM_SET rejected": None,
}


@pytest.mark.parametrize("fault", FAULTS)
def test_every_fault_leaves_verified_original_gains_and_a_held_vehicle(procs, peer, tmp_path,
                                                                       fault):
    before = original_gains(peer, ("roll", "pitch"))
    if fault == "PARAM_SET rejected":
        peer.reject_params.add("MC_ROLLRATE_I")
    peer.mark()
    start = peer.altitude_m
    log_path = tmp_path / "tuner.log"
    proc = procs.start(tuner_argv(listen_url(peer), tmp_path / "t", "--axes", "roll,pitch",
                                  "--duration", "120"), log_path)
    # the first gain write (the vehicle's PARAM_SET log) means the session is under way
    assert peer.wait_for(lambda: len(peer.record.param_sets) >= 1, 60), log_path.read_text()
    if fault == "Ctrl-C":
        proc.send_signal(signal.SIGINT)
    elif FAULTS[fault] is not None:
        FAULTS[fault](peer)
    code = proc.wait(60)
    log = log_path.read_text()
    assert code == (EXIT_INTERRUPTED if fault == "Ctrl-C" else EXIT_ABORTED), log
    peer.reject_params.clear()
    assert original_gains(peer, ("roll", "pitch")) == before, log
    assert peer.wait_for(lambda: peer.mode == MODE_LOITER, 5), peer.mode
    end = json.loads((tmp_path / "t" / "smesc.json").read_text())["end"]
    assert end["verified"] and end["held"] and end["on_exit"] == "original"
    if fault != "envelope":                       # (the kick itself tilts it 30 degrees)
        assert start - 1.0 < peer.record.altitude_min_m < peer.record.altitude_max_m < start + 1.0
