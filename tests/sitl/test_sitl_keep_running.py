"""`quad-sitl --keep-running` without a scenario behaves like `make px4_sitl`: on the ground,
disarmed, waiting for a GCS to arm, take off and land; Ctrl-C stops both processes."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

from pymavlink import mavutil

from autopilot.sitl.supervisor import kill_pid, pid_alive

MAV = mavutil.mavlink


def recv(conn, kind, timeout_s, condition=lambda m: True):
    deadline = time.monotonic() + timeout_s
    next_hb = 0.0
    while time.monotonic() < deadline:
        if time.monotonic() > next_hb:
            conn.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            next_hb = time.monotonic() + 0.5
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.1)
        if msg is not None and condition(msg):
            return msg
    return None


def command(conn, cmd, *params):
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, 1, cmd, 0, *p)
    return recv(conn, "COMMAND_ACK", 5, lambda m: m.command == cmd)


def test_keep_running_waits_on_the_ground_for_a_gcs(procs, tmp_path):
    log = tmp_path / "sitl.log"
    sitl = procs.start([sys.executable, "-m", "autopilot.sitl", "--keep-running", "--sim-port", "0",
                        "--gcs-port", "0", "--api-port", "0", "--speed-factor", "3",
                        "--out", str(tmp_path / "out")], log, stdout=subprocess.PIPE)
    fields = sitl.ready_fields(30)
    procs.adopt_ready(fields)
    sim_pid, ap_pid, gcs_port = fields["sim_pid"], fields["autopilot_pid"], fields["gcs"]
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{gcs_port}", source_system=255,
                                      source_component=190)
    try:
        hb = recv(conn, "HEARTBEAT", 10)
        assert hb is not None and not hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
        # on the ground, past the estimator's start in simulated time (its first barometer
        # sample is the altitude until the filter has averaged it: up to 0.3 m for 0.5 s)
        pos = recv(conn, "LOCAL_POSITION_NED", 10, lambda m: m.time_boot_ms >= 1000)
        assert pos is not None and abs(pos.z) < 0.1
        assert command(conn, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == MAV.MAV_RESULT_ACCEPTED
        assert command(conn, MAV.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)).result == MAV.MAV_RESULT_ACCEPTED
        assert recv(conn, "LOCAL_POSITION_NED", 20, lambda m: -m.z > 2.3) is not None
        assert command(conn, MAV.MAV_CMD_NAV_LAND).result == MAV.MAV_RESULT_ACCEPTED
        assert recv(conn, "HEARTBEAT", 40,
                    lambda m: not m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED) is not None
    finally:
        conn.close()
    # Ctrl-C: quad-sitl stops both children by PID and exits 0
    os.kill(sitl.pid, signal.SIGINT)
    assert sitl.wait(20) == 0
    survivors = [pid for pid in (sim_pid, ap_pid) if pid_alive(pid)]
    for pid in survivors:
        kill_pid(pid)
    assert not survivors, f"children {survivors} survived quad-sitl"


def test_ctrl_c_stops_a_long_flight_with_its_outputs(procs, tmp_path):
    """Ctrl-C during a flight: both processes stop, what was flown is on disk, and quad-sitl
    says so and exits 130 (128 + SIGINT), without a report of an unfinished flight."""
    log = tmp_path / "sitl.log"
    out = tmp_path / "out"
    sitl = procs.start([sys.executable, "-m", "autopilot.sitl", "--tuner", "fixed", "--duration",
                        "3000", "--speed-factor", "0", "--sim-port", "0", "--gcs-port", "0",
                        "--api-port", "0", "--out", str(out)], log, stdout=subprocess.PIPE)
    fields = sitl.ready_fields(30)
    procs.adopt_ready(fields)
    sim_pid, ap_pid = fields["sim_pid"], fields["autopilot_pid"]
    os.kill(sitl.pid, signal.SIGINT)
    assert sitl.wait(timeout=60) == 130
    text = log.read_text()
    assert "interrupted: the processes stopped" in text and "Traceback" not in text
    still = [pid for pid in (sim_pid, ap_pid) if pid_alive(pid)]
    assert not still, f"pids {still} still running"
    assert (out / "trajectory.npz").is_file() and (out / "flight.tlog").is_file()
    assert not (out / "metrics.json").exists()
