"""``quad-tune smesc`` against a real PX4 SITL (SIH quadrotor), where one is built: the
environment variable ``PX4_BUILD`` names the build folder (the one holding ``bin/px4`` and
``etc/``). Skipped, visibly, everywhere else: CI has no PX4, and none of PX4's code, binaries
or build scripts enter this repository.

PX4 runs as instance ``PX4_INSTANCE`` (default 7: MAVLink system id 8, its UDP ports 18577 and
up) on loopback, from a copy of its ``etc/`` whose GCS ``mavlink start`` line sends to an
ephemeral port (``-o PORT``) where the tuner listens (udpin), with every saved param wiped (a
fresh working folder). It is killed by PID at teardown, whatever the outcome.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from autopilot.gcs.client import CommandRejected, GcsClient
from autopilot.testing.procs import free_udp_port

BUILD = os.environ.get("PX4_BUILD")
INSTANCE = int(os.environ.get("PX4_INSTANCE", "7"))
GCS_LINE = "mavlink start -x -u $udp_gcs_port_local -r 4000000 -f"

pytestmark = pytest.mark.skipif(not BUILD, reason="PX4_BUILD is not set (no PX4 SITL build here)")


def start_px4(procs, run: Path, gcs_port: int):
    build = Path(BUILD)
    etc = run / "etc"
    shutil.copytree(build / "etc", etc, symlinks=True)
    rc = etc / "init.d-posix" / "px4-rc.mavlink"
    text = rc.read_text()
    assert GCS_LINE in text, f"{rc}: no GCS mavlink start line to move"
    rc.write_text(text.replace(GCS_LINE, f"{GCS_LINE} -o {gcs_port}", 1))
    (run / "wd").mkdir()
    env = dict(os.environ, PX4_SIM_MODEL="sihsim_quadx", PX4_SIM_SPEED_FACTOR="1")
    return procs.start([str(build / "bin" / "px4"), "-i", str(INSTANCE), "-d", "-w",
                        str(run / "wd"), str(etc)], run / "px4.log", env=env,
                       stdin=subprocess.DEVNULL, cwd=run / "wd")


def take_off(url: str, altitude_m: float = 5.0) -> None:
    """Arm (retried while PX4's pre-flight checks settle) and take off; LOITER at altitude."""
    with GcsClient(url, timeout_s=1.0, retries=20) as gcs:
        deadline = time.monotonic() + 30.0
        while True:
            try:
                gcs.arm()
                break
            except CommandRejected:
                if time.monotonic() > deadline:
                    raise
                gcs.poll(1.0)
        gcs.takeoff(altitude_m)
        deadline = time.monotonic() + 40.0
        while time.monotonic() < deadline:
            gcs.poll(0.5)
            pos = gcs.state.local_position
            if pos is not None and -pos.z > 0.9 * altitude_m and gcs.mode == "hold":
                gcs.poll(3.0)                 # settle in LOITER
                return
        raise AssertionError("PX4 did not take off")


def test_quad_tune_tunes_an_unedited_px4_sitl(procs, tmp_path):
    gcs_port = free_udp_port()
    start_px4(procs, tmp_path / "px4", gcs_port)
    url = f"udpin:127.0.0.1:{gcs_port}"
    take_off(url)
    out = tmp_path / "tuned"
    done = subprocess.run([sys.executable, "-m", "autopilot.tuning.cli", "smesc", "--connect", url,
                           "--map", "px4_rate", "--duration", "20", "--out", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stdout + done.stderr + (tmp_path / "px4" / "px4.log").read_text()
    doc = json.loads((out / "smesc.json").read_text())
    assert doc["vehicle"]["autopilot"] == "px4" and doc["end"]["verified"]
    assert doc["smesc"]["yaw"]["held"] == ["MC_YAWRATE_D"]
    assert all(entry["updates"] >= 5 for entry in doc["smesc"].values())
