"""``quad-sim --px4`` served to a scripted PX4 ``simulator_mavlink`` (autopilot.testing.px4_sim_client,
built from the capture px4_simlink.tlog) and to PX4's own captured frames, replayed byte for
byte: the protocol, the lockstep, the sensors, and bad clients.

The simulator runs free (``--speed-factor 0``) on an ephemeral port; every process is killed
by the registry, also when a test fails. Nothing here assumes simulated time advances with the
wall clock: tests wait for conditions (a frame, a log line, an exit), and the only wall-clock
waits check that nothing happens (no step without an answer) or are the server's own
``--peer-timeout``.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.sitl.supervisor import Supervisor
from autopilot.testing.procs import read_ready_port, wait_exit
from autopilot.testing.px4_sim_client import Px4Peer, Step, captured_px4_frames, replay_answers
from simlink import server as sim_server
from simlink.contract.wire import MSG_ID_HEARTBEAT, MSG_ID_HIL_STATE_QUATERNION, HilActuatorControls
from simlink.simulator import RECORD_COLUMNS

CAPTURE = Path(__file__).resolve().parents[1] / "data" / "px4_simlink_px4_frames.tlog"
MSG_ID_HIL_GPS, MSG_ID_STATUSTEXT = 113, 253
COL = {name: i for i, name in enumerate(RECORD_COLUMNS)}
PEER_TIMEOUT_S = 1.5          # the shared simulator's --peer-timeout (wall clock)


@dataclass
class Sim:
    proc: subprocess.Popen
    port: int
    log: Path

    def peer(self, **kwargs) -> Px4Peer:
        return Px4Peer("127.0.0.1", self.port, **kwargs)

    def mark(self) -> int:
        """Where the log ends now: :meth:`wait_log` ``since`` it looks only at what follows."""
        return len(self.log.read_text())

    def wait_log(self, text: str, timeout_s: float = 20.0, since: int = 0) -> str:
        deadline = time.monotonic() + timeout_s
        while True:
            content = self.log.read_text()[since:]
            if text in content:
                return content
            if time.monotonic() > deadline or self.proc.poll() is not None:
                raise AssertionError(f"{text!r} not logged; the log:\n{content[-3000:]}")
            time.sleep(0.02)


def start_sim(registry: Supervisor, out: Path, *args: str) -> Sim:
    out.mkdir(parents=True, exist_ok=True)
    log = out / "quad-sim.log"
    proc = registry.start([sys.executable, "-m", "simlink.server", "--px4", "--port", "0",
                           "--speed-factor", "0", "--out", str(out), *args], log, stdout=subprocess.PIPE)
    return Sim(proc, read_ready_port(proc), log)


@pytest.fixture(scope="module")
def shared_sim(tmp_path_factory):
    """One simulator for the tests that only need a live server (each connects anew); after
    them all it is still serving and has logged no traceback."""
    registry = Supervisor()
    try:
        sim = start_sim(registry, tmp_path_factory.mktemp("px4-shared"), "--peer-timeout", str(PEER_TIMEOUT_S))
        yield sim
        assert sim.proc.poll() is None, sim.log.read_text()[-3000:]
        assert "Traceback" not in sim.log.read_text()
    finally:
        registry.cleanup()


def connected(sim: Sim) -> Px4Peer:
    peer = sim.peer()
    peer.hello()
    return peer


# --------------------------------------------------------------------------- protocol
def test_lockstep_one_sensor_per_answer_4000_us_apart_with_gps_truth_and_heartbeat(shared_sim):
    peer = connected(shared_sim)
    steps = peer.fly(500)
    times = [s.sensor.time_usec for s in steps]
    assert times == list(range(times[0], times[0] + 4000 * 500, 4000))
    assert all(len(s.of(107)) == 1 and s.frames[-1].msg_id == 107 for s in steps)   # HIL_SENSOR last
    # HIL_GPS at 10 Hz on multiples of 100 ms, stamped with its step's time
    gps = [(s.sensor.time_usec, f) for s in steps for f in s.of(MSG_ID_HIL_GPS)]
    assert len(gps) == 20 and all(t % 100_000 == 0 for t, _ in gps)
    decoder = mavlink2.MAVLink(None)
    fix = decoder.decode(bytearray(gps[-1][1].raw))
    assert (fix.fix_type, fix.satellites_visible) == (3, 10)
    assert abs(fix.lat - 473977420) < 300 and abs(fix.lon - 85455940) < 400 and abs(fix.alt - 488000) < 3000
    # ground truth at the 5000 µs PX4 asked for (400 in 2 s), HEARTBEAT every simulated second
    truth = [f.message for s in steps for f in s.of(MSG_ID_HIL_STATE_QUATERNION)]
    assert 399 <= len(truth) <= 401
    # ... each the state of the step before, first in its step's messages: PX4 stamps it with
    # its clock on arrival, which is then that step's time (encoded while PX4 computed)
    with_truth = [s for s in steps if s.of(MSG_ID_HIL_STATE_QUATERNION)]
    assert all(s.frames[0].msg_id == MSG_ID_HIL_STATE_QUATERNION for s in with_truth)
    assert all(s.of(MSG_ID_HIL_STATE_QUATERNION)[0].message.time_usec == s.sensor.time_usec - 4000
               for s in with_truth)
    assert truth[0].zacc == -1000 and truth[0].attitude_quaternion == pytest.approx((1.0, 0.0, 0.0, 0.0))
    assert 2 <= sum(len(s.of(MSG_ID_HEARTBEAT)) for s in steps) <= 3
    # the sensors at rest: gravity on the accelerometer, home's pressure altitude, the field
    sensors = [s.sensor for s in steps]
    assert np.mean([s.zacc for s in sensors]) == pytest.approx(-9.80665, abs=0.5)
    assert np.std([s.zacc for s in sensors]) > 0.05
    assert np.mean([s.pressure_alt for s in sensors]) == pytest.approx(488.0, abs=0.3)
    assert np.mean([s.xmag for s in sensors]) == pytest.approx(0.217, abs=0.03)
    # IMU every step, mag and baro at 50 Hz (the first message all of them), no airspeed
    assert sensors[0].fields_updated == 0x1FFF & ~0x400
    assert {s.fields_updated for s in sensors} == {0x3F, 0x1FFF & ~0x400}
    assert sum(s.fields_updated == 0x1BFF for s in sensors) in (100, 101)

    # no step without the answer for the current time: a stale answer changes nothing
    last = peer.next_step()
    assert peer.read_frames(0.3) == []
    peer.answer(last.sensor.time_usec - 4000)
    assert peer.read_frames(0.3) == []
    peer.answer(last.sensor.time_usec)
    assert peer.next_step().sensor.time_usec == last.sensor.time_usec + 4000
    peer.close()


def test_px4_boot_warm_up_then_lockstep(shared_sim):
    """PX4 leaves its first sensor messages unanswered while it starts (15 in the capture)."""
    mark = shared_sim.mark()
    peer = connected(shared_sim)
    steps = peer.fly(40, unanswered=15)
    times = [s.sensor.time_usec for s in steps]
    assert times == list(range(times[0], times[0] + 4000 * len(times), 4000))
    assert "lockstep with PX4" in shared_sim.wait_log("steps with the motors off while it started", since=mark)
    peer.close()


def test_armed_thrust_climbs_and_the_sensors_follow(shared_sim):
    """PX4's motors 1-4 at 0.65 (hover is 0.52), mode 129: the X climbs; the barometer and GPS
    see it. Disarmed (mode 1), nothing turns."""
    peer = connected(shared_sim)
    ground = peer.fly(10)
    climb = peer.fly(250, lambda s: ((0.65,) * 4, True))
    rise = np.mean([s.sensor.pressure_alt for s in climb[-10:]]) - np.mean([s.sensor.pressure_alt for s in ground])
    # 1 s at (0.65 · 1.92 − 1) g ≈ 2.4 m/s²: ≈ 1.2 m
    assert 0.7 < rise < 1.8
    assert np.mean([s.sensor.zacc for s in climb[-50:]]) == pytest.approx(-0.65 * 1.9215 * 9.80665, abs=0.3)
    peer.close()


# --------------------------------------------------------------------------- bad clients
def test_a_reconnecting_px4_continues_the_flight(shared_sim):
    """A new PX4 continues the flight at its time; past 2 s of PX4's clock, quad-sim says that
    a PX4 booting this late shows its boot-time health failures at once (seen with PX4 v1.16)."""
    first = connected(shared_sim)
    before = first.fly(300)                     # past 1.2 s: the wire time is past 2 s
    mark = shared_sim.mark()
    first.close()
    shared_sim.wait_log("waiting for PX4 to connect again", since=mark)   # closed, or reset
    second = connected(shared_sim)
    shared_sim.wait_log("restart quad-sim with PX4 for a clean boot", since=mark)
    after = second.fly(50)
    gap = after[0].sensor.time_usec - before[-1].sensor.time_usec
    assert gap in (4000, 8000)                  # the step sent to the first PX4 may be lost with it
    second.close()


def test_vanishing_and_silent_clients_are_dropped_and_the_server_keeps_serving(shared_sim):
    mark = shared_sim.mark()
    with socket.create_connection(("127.0.0.1", shared_sim.port)):
        pass                                    # connects and vanishes at once
    shared_sim.wait_log("closed the connection", since=mark)
    mark = shared_sim.mark()
    silent = socket.create_connection(("127.0.0.1", shared_sim.port))   # connects, says nothing
    shared_sim.wait_log("no HEARTBEAT from", since=mark)
    silent.close()
    stuck = connected(shared_sim)               # flies, then stops answering
    stuck.fly(20)
    mark = shared_sim.mark()
    shared_sim.wait_log(f"sent nothing for {PEER_TIMEOUT_S:g} s (wall clock): dropping the connection", since=mark)
    with pytest.raises(TimeoutError, match="closed the connection"):
        for _ in range(100):
            stuck.next_step(timeout_s=5.0)
    stuck.close()
    fine = connected(shared_sim)
    assert len(fine.fly(20)) == 20
    fine.close()


def test_malformed_frames_and_other_messages_are_skipped(shared_sim):
    mark = shared_sim.mark()
    peer = shared_sim.peer()
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    heartbeat = mav.heartbeat_encode(0, 12, 0, 0, 0, 3).pack(mav)
    corrupt = bytearray(heartbeat)
    corrupt[12] ^= 0x55
    mav1 = mavlink1.MAVLink(None, srcSystem=1, srcComponent=1)
    peer.send(b"GET / HTTP/1.0\r\n\r\n" + bytes(corrupt) + heartbeat[:7])         # garbage, bad CRC, a cut frame
    peer.send(mav1.heartbeat_encode(0, 12, 0, 0, 0, 3).pack(mav1))               # MAVLink 1
    peer.send(mav.param_request_list_encode(1, 1).pack(mav))                     # another message set
    nan = float("nan")
    peer.send(mav.command_long_encode(0, 0, 511, 0, nan, float("inf"), nan, 0, 0, 0, 0).pack(mav))
    peer.send(mav.command_long_encode(0, 0, 511, 0, 115.0, nan, 0, 0, 0, 0, 0).pack(mav))
    peer.hello()
    steps = peer.fly(20)
    # answers with NaN outputs, armed, and one from the far future: motors off, stale
    steps += peer.fly(5, lambda s: ((nan,) * 4, True))
    future = peer.next_step()
    peer.answer(2**63, (0.5,) * 4, True)
    peer.answer(future.sensor.time_usec)
    # mid-lockstep: garbage before an answer, then a corrupted answer, then the right one
    step = peer.next_step()
    peer.send(b"\x00\xfd\x01" + peer.encoder.encode_hil_actuator_controls(
        HilActuatorControls(step.sensor.time_usec, (0.0,) * 16, 1, 1)))
    step = peer.next_step()
    good = peer.encoder.encode_hil_actuator_controls(HilActuatorControls(step.sensor.time_usec, (0.0,) * 16, 1, 1))
    bad = bytearray(good)
    bad[-1] ^= 0xFF
    peer.send(bytes(bad))
    assert peer.read_frames(0.3) == []
    peer.send(good)
    assert peer.next_step().sensor.time_usec == step.sensor.time_usec + 4000
    assert len(steps) == 25
    log = shared_sim.wait_log("ignoring PARAM_REQUEST_LIST", since=mark)
    assert "ignoring MAVLink 1 frame" in log and "no valid MAVLink frame" in log
    peer.close()


def test_a_second_client_is_refused_with_a_message(shared_sim):
    first = connected(shared_sim)
    first.fly(10)
    mark = shared_sim.mark()
    second = shared_sim.peer()
    frames = []
    while not second.closed_by_server:
        frames += second.read_frames(5.0)
    (text,) = [mavlink2.MAVLink(None).decode(bytearray(f.raw)).text for f in frames if f.msg_id == MSG_ID_STATUSTEXT]
    assert text.startswith("quad-sim busy: serving")
    second.close()
    assert len(first.fly(10)) == 10             # the first one flies on
    shared_sim.wait_log("refused a second client", since=mark)
    first.close()


# --------------------------------------------------------------------------- determinism
BOOT_STEPS = 25                # the stand-in's first 100 ms: disarmed, motors off, as PX4 boots


def climb_and_hold(step: Step):
    """A deterministic PX4 stand-in: disarmed for BOOT_STEPS, then full hover plus a slow thrust
    wave, armed. Disarmed first, so that the flight does not depend on when its first answer
    comes: the server's warm-up steps with the motors off until then, at real time (one more
    step if the stand-in misses a 4 ms deadline on a loaded machine), and so does a disarmed
    answer."""
    k = (step.sensor.time_usec - 1_000_000) // 4000
    if k <= BOOT_STEPS:
        return (0.0,) * 4, False
    return (0.55 + 0.05 * np.sin(0.05 * k),) * 4, True


def test_same_seed_same_bytes_and_trajectory(tmp_path):
    registry = Supervisor()
    try:
        runs = []
        for name, seed in (("a", "5"), ("b", "5"), ("c", "6")):
            sim = start_sim(registry, tmp_path / name, "--seed", seed, "--duration", "1.0")
            peer = connected(sim)
            steps = peer.fly(None, climb_and_hold)
            peer.close()
            assert wait_exit(sim.proc, 20) == 0
            result = json.loads((tmp_path / name / "sim_result.json").read_text())
            runs.append((bytes(peer.received), result, len(steps)))
        (a, result_a, n_a), (b, result_b, _), (c, result_c, _) = runs
        link = result_a["px4_link"]
        assert n_a == 250 and result_a["steps"] == 1000
        assert link["warmup_steps"] + link["lockstep_steps"] == 250 and 1 <= link["warmup_steps"] <= BOOT_STEPS
        assert a == b and result_a["flight_sha256"] == result_b["flight_sha256"]
        assert a != c                                        # other sensor noise
        assert result_c["flight_sha256"] == result_a["flight_sha256"]   # same plant, same commands
        with np.load(tmp_path / "a" / "trajectory.npz") as data:
            record = data["record"]
        assert record[-1, COL["down_m"]] < -0.1 and record[-1, COL["armed"]] == 1.0
        assert result_a["truth"]["max_altitude_m"] == pytest.approx(-record[:, COL["down_m"]].min())
        assert result_a["truth"]["armed_s"] == pytest.approx(1.0 - 0.004 * (BOOT_STEPS + 1), abs=0.005)
    finally:
        registry.cleanup()


# --------------------------------------------------------------------------- PX4's own frames
def test_replaying_px4s_captured_frames_holds_lockstep(tmp_path):
    """PX4's hello and its 885 HIL_ACTUATOR_CONTROLS from px4_simlink.tlog, byte for byte, each
    sent when the HIL_SENSOR of its time arrives (none for the first 15, as PX4 did): the
    server follows them into lockstep, and the truth record shows PX4's arming at wire time
    4.132 s (simulated 3.132 s) with its idle outputs, on the ground."""
    hello, answers = replay_answers(captured_px4_frames(CAPTURE))
    assert len(hello) == 2 and len(answers) == 885 and min(answers) == 1_064_000
    registry = Supervisor()
    try:
        sim = start_sim(registry, tmp_path, "--duration", str((max(answers) - 1_000_000) * 1e-6))
        peer = sim.peer()
        for raw in hello:
            peer.send(raw)
        answered = 0
        while True:
            try:
                step = peer.next_step()
            except TimeoutError:
                assert peer.closed_by_server
                break
            raw = answers.get(step.sensor.time_usec)
            if raw is not None:
                peer.send(raw)
                answered += 1
        peer.close()
        assert wait_exit(sim.proc, 20) == 0
    finally:
        registry.cleanup()
    result = json.loads((tmp_path / "sim_result.json").read_text())
    link = result["px4_link"]
    # lockstep from PX4's first answer (one step later for each 4 ms deadline the replay misses on
    # a loaded machine; its first answers are disarmed, so the flight is the same)
    assert answered == 885 and link["warmup_steps"] + link["lockstep_steps"] == 900
    assert link["warmup_steps"] >= 15 and link["answers"] + link["stale_answers"] == 885
    assert link["hil_sensor_sent"] == 15 + 885 and link["ground_truth_sent"] > 0
    with np.load(tmp_path / "trajectory.npz") as data:
        record = data["record"]
    armed_from = record[np.argmax(record[:, COL["armed"]] > 0), COL["t_s"]]
    assert armed_from == pytest.approx(3.132)
    armed = record[:, COL["armed"]] > 0
    assert 0.0 < record[armed, COL["motor1"]].max() < 0.0021    # PX4's idle output (float32 0.002)
    assert np.all(record[:, COL["down_m"]] == 0.0)               # it never took off


def test_dt_option_one_physics_step_per_lockstep_step(tmp_path, capsys):
    """--dt 0.004: one physics step (one record row) per 4 ms lockstep step, as Gazebo classic's
    PX4 worlds; a step that does not divide 4 ms, or is out of range, is refused."""
    registry = Supervisor()
    try:
        sim = start_sim(registry, tmp_path, "--dt", "0.004", "--duration", "0.4")
        peer = connected(sim)
        steps = peer.fly(None, climb_and_hold)
        peer.close()
        assert wait_exit(sim.proc, 20) == 0
    finally:
        registry.cleanup()
    result = json.loads((tmp_path / "sim_result.json").read_text())
    assert (len(steps), result["steps"], result["dt_s"]) == (100, 100, 0.004)
    with np.load(tmp_path / "trajectory.npz") as data:
        assert np.diff(data["record"][:, COL["t_s"]]) == pytest.approx(0.004)
    for bad in ("0.003", "0.02", "0"):
        assert sim_server.main(["--px4", "--port", "0", "--dt", bad]) == 2
    assert "--dt" in capsys.readouterr().err


def test_cli_rejects_bad_speed_factors(capsys, monkeypatch):
    assert sim_server.main(["--px4", "--speed-factor", "-1", "--port", "0"]) == 2
    monkeypatch.setitem(os.environ, "PX4_SIM_SPEED_FACTOR", "fast")
    assert sim_server.main(["--px4", "--port", "0"]) == 2
    assert "PX4_SIM_SPEED_FACTOR" in capsys.readouterr().err


def test_the_bench_tool_runs():
    """tools/bench_px4sim.py (not a test: this only checks that it works and reports)."""
    done = subprocess.run([sys.executable, "-m", "tools.bench_px4sim", "--steps", "50", "--runs", "1", "--dt", "0.004",
                           "--json"], capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads(done.stdout)
    assert summary["median_real_time_factor"] > 0 and summary["runs"][0]["lockstep_steps"] == 50
    assert summary["dt_s"] == 0.004

