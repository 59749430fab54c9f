"""Optional: a real PX4 SITL flies against ``quad-sim --px4`` (skipped, with the reason, unless
``PX4_BUILD`` names a PX4 build: ``<PX4-Autopilot>/build/px4_sitl_default``; CI has no PX4).

PX4 10016 none_iris, instance ``PX4_TEST_INSTANCE`` (default 8: simulator TCP 4568, MAVLink
system 9), from a copy of the build's ``etc/`` in which its GCS link sends to UDP
``PX4_TEST_GCS_PORT`` (default 14650 + instance) instead of 14550, so that a ground station on
the machine is left alone; saved parameters start empty (a fresh working directory). The
test listens there as a ground station does (pymavlink ``udpin``): PX4 boots in lockstep,
EKF2 initialises and, once the only unhealthy subsystem is the RC receiver (there is none),
arming is accepted at once, with no preflight failure or denial on the way. Nothing of PX4 is in this repository.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from autopilot.sitl.procs import ProcessRegistry, read_ready_port

PX4_BUILD = os.environ.get("PX4_BUILD")
GCS_START_LINE = "mavlink start -x -u $udp_gcs_port_local -r 4000000 -f"
RC_RECEIVER = 0x10000                      # MAV_SYS_STATUS_SENSOR_RC_RECEIVER
SPEED = 10                                 # PX4_SIM_SPEED_FACTOR (its timeouts); quad-sim free-running

pytestmark = pytest.mark.skipif(
    not PX4_BUILD, reason="a real PX4 SITL needs PX4_BUILD=<PX4-Autopilot>/build/px4_sitl_default "
                          "(never run in CI: no PX4 there)")


def px4_etc_with_gcs_port(build: Path, dest: Path, port: int) -> Path:
    """A copy of PX4's ``etc/`` whose GCS link sends to ``port`` (PX4's rc, one line changed)."""
    etc = dest / "etc"
    shutil.copytree(build / "etc", etc)
    rc = etc / "init.d-posix" / "px4-rc.mavlink"
    lines = rc.read_text().splitlines()
    assert GCS_START_LINE in lines, f"{rc}: no GCS link line to move off 14550"
    rc.write_text("\n".join(f"{line} -o {port}" if line == GCS_START_LINE else line for line in lines) + "\n")
    return etc


def test_a_real_px4_boots_arms_with_no_preflight_failure(tmp_path):
    from pymavlink import mavutil

    build = Path(PX4_BUILD)
    instance = int(os.environ.get("PX4_TEST_INSTANCE", "8"))
    gcs_port = int(os.environ.get("PX4_TEST_GCS_PORT", str(14650 + instance)))
    etc = px4_etc_with_gcs_port(build, tmp_path, gcs_port)
    wd = tmp_path / "wd"
    wd.mkdir()
    registry = ProcessRegistry()
    px4 = None
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190,
                                     dialect="common")
    try:
        sim = registry.start([sys.executable, "-m", "simlink.server", "--px4", "-i", str(instance),
                              "--speed-factor", "0", "--out", str(tmp_path / "sim")], tmp_path / "quad-sim.log",
                             stdout=subprocess.PIPE)
        assert read_ready_port(sim) == 4560 + instance
        px4 = registry.start([str(build / "bin" / "px4"), "-i", str(instance), "-d", "-w", str(wd), str(etc)],
                             tmp_path / "px4.log", cwd=wd, stdin=subprocess.DEVNULL,
                             env=dict(os.environ, PX4_SIM_MODEL="none_iris", PX4_SIM_HOST_ADDR="127.0.0.1",
                                      PX4_SIM_SPEED_FACTOR=str(SPEED)))
        texts, health, accepted = [], None, False
        deadline = time.monotonic() + 90.0
        last_try = last_beat = 0.0
        while not accepted:
            assert time.monotonic() < deadline, (texts, (tmp_path / "px4.log").read_text()[-3000:])
            now = time.monotonic()
            if now - last_beat > 0.5:
                gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
                last_beat = now
            if health is not None and health & ~RC_RECEIVER == 0 and now - last_try > 1.0:
                gcs.mav.command_long_send(instance + 1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)   # arm
                last_try = now
            msg = gcs.recv_match(blocking=True, timeout=0.2)
            if msg is None or msg.get_srcSystem() != instance + 1:
                continue
            kind = msg.get_type()
            if kind == "STATUSTEXT":
                texts.append(msg.text)
            elif kind == "SYS_STATUS":
                health = msg.onboard_control_sensors_enabled & ~msg.onboard_control_sensors_health
            elif kind == "COMMAND_ACK" and msg.command == 400 and msg.result == 0:
                accepted = True
        assert health is not None and health & ~RC_RECEIVER == 0, f"unhealthy: {health:#x}"
        assert not [t for t in texts if "preflight fail" in t.lower() or "denied" in t.lower()], texts
        assert "Armed by external command" in (tmp_path / "px4.log").read_text()
    finally:
        gcs.close()
        if px4 is not None and px4.poll() is None:
            px4.send_signal(signal.SIGTERM)
            try:
                px4.wait(15)
            except subprocess.TimeoutExpired:
                pass
        registry.cleanup()
