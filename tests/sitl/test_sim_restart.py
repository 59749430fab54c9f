"""The simulator killed mid-flight, then restarted on the same port (docs/protocol.md).

The autopilot reports the stall (STATUSTEXT "Simulator stalled"), keeps serving its GCS link
meanwhile (HEARTBEAT on the wall clock, PARAM_REQUEST_READ and commands answered), finds the
new simulator (its heartbeat, sent while stalled, is what a new quad-sim waits for), sees the
simulated time start again from 0, resets ("Simulator restarted", "Simulator link restored")
and flies again.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

from pymavlink import mavutil

from autopilot.testing.live_vehicle import LiveVehicle
from autopilot.testing.procs import read_ready_port

MAV = mavutil.mavlink


def take_off(vehicle: LiveVehicle) -> None:
    ack = vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == MAV.MAV_RESULT_ACCEPTED, ack
    ack = vehicle.command(MAV.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7))
    assert ack is not None and ack.result == MAV.MAV_RESULT_ACCEPTED, ack
    assert vehicle.recv("STATUSTEXT", 20, lambda m: "Takeoff complete" in m.text) is not None


def test_killed_simulator_is_reported_and_a_new_one_is_flown(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=4.0)
    take_off(vehicle)
    port = vehicle.sim_port
    os.kill(vehicle.sim.pid, signal.SIGKILL)
    vehicle.sim.wait(5)

    stalled = vehicle.recv("STATUSTEXT", 6, lambda m: "Simulator stalled" in m.text)
    assert stalled is not None and stalled.severity == MAV.MAV_SEVERITY_WARNING
    # the GCS link stays up without a simulator: heartbeats on the wall clock, params served
    start = time.monotonic()
    beats = 0
    while time.monotonic() - start < 2.5:
        if vehicle.recv("HEARTBEAT", 1, lambda m: m.get_srcSystem() == 1) is not None:
            beats += 1
    assert beats >= 2
    vehicle.gcs.mav.param_request_read_send(1, 1, b"ALT_KP", -1)
    assert vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "ALT_KP") is not None
    ack = vehicle.command(MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack is not None and ack.result == MAV.MAV_RESULT_ACCEPTED

    # a new simulator on the same port: the autopilot finds it, resets, says so
    vehicle.sim = procs.start(
        [sys.executable, "-m", "simlink.server", "--scenario", "ground-idle", "--port", str(port),
         "--keep-running", "--speed-factor", "4"],
        tmp_path / "v" / "sim2.log", stdout=subprocess.PIPE)
    assert read_ready_port(vehicle.sim) == port
    texts = []
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and not (
            any("restarted" in t for t in texts) and any("restored" in t for t in texts)):
        msg = vehicle.recv("STATUSTEXT", 1)
        if msg is not None:
            texts.append(msg.text)
    assert any("Simulator restarted" in t for t in texts), texts
    assert any("Simulator link restored" in t for t in texts), texts
    # a clean reset: simulated time from 0, disarmed on the ground, and it flies again
    att = vehicle.recv("ATTITUDE", 5)
    assert att is not None and att.time_boot_ms < 20_000
    hb = vehicle.recv("HEARTBEAT", 3, lambda m: m.get_srcSystem() == 1)
    assert hb is not None and not hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
    take_off(vehicle)
    assert vehicle.wait_altitude(2.5, 0.3, 20) is not None
    assert vehicle.autopilot.poll() is None
