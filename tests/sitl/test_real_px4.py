"""Optional: a real PX4 SITL flies in ``quad-sim --px4`` (skipped, with the reason, unless
``PX4_BUILD`` names a PX4 build: ``<PX4-Autopilot>/build/px4_sitl_default``; CI has no PX4).

PX4 10016 none_iris, instance ``PX4_TEST_INSTANCE`` (default 8: simulator TCP 4568, MAVLink
system 9), from a copy of the build's ``etc/`` in which its GCS link sends to UDP
``PX4_TEST_GCS_PORT`` (default 14650 + instance) instead of 14550, so that a ground station on
the machine is left alone; saved parameters start empty (a fresh working directory). quad-sim
runs free (``--speed-factor 0``), PX4's timeouts scaled by ``PX4_SIM_SPEED_FACTOR``. The tests
listen there as a ground station does (pymavlink ``udpin``) and check issue 20's targets:
PX4 boots in lockstep, EKF2 initialises, arming is accepted with no preflight failure; it
takes off to 5 m and holds 20 s within 0.5 m vertically and 1 m horizontally (PX4's estimate
and quad-sim's truth record); it flies a 4-waypoint mission, returns and lands. Nothing of PX4
is in this repository.
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from autopilot.sitl.supervisor import Supervisor
from autopilot.testing.procs import read_ready_port, wait_exit
from simlink.simulator import RECORD_COLUMNS

PX4_BUILD = os.environ.get("PX4_BUILD")
GCS_START_LINE = "mavlink start -x -u $udp_gcs_port_local -r 4000000 -f"
RC_RECEIVER = 0x10000                      # MAV_SYS_STATUS_SENSOR_RC_RECEIVER
SPEED = 10                                 # PX4_SIM_SPEED_FACTOR (its timeouts); quad-sim free-running
TIME_OFFSET_S = 1.0                        # PX4's clock is quad-sim's simulated time + 1 s
COL = {name: i for i, name in enumerate(RECORD_COLUMNS)}
LOITER, MISSION = (4, 3), (4, 4)           # PX4 (main, sub) modes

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


class Gcs:
    """A ground station on PX4's GCS link: the latest of each message, every STATUSTEXT."""

    def __init__(self, port: int, system: int):
        from pymavlink import mavutil

        self.system = system
        self.link = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                               source_component=190, dialect="common")
        self.last: dict = {}
        self.texts: list[str] = []
        self.reached: set[int] = set()
        self.mission_requests: list[int] = []
        self.positions: list[tuple] = []       # LOCAL_POSITION_NED (time_boot_ms, x, y, z)
        self._beat = 0.0

    def pump(self, seconds: float = 0.05) -> None:
        end = time.monotonic() + seconds
        while True:
            if time.monotonic() - self._beat > 0.5:
                self.link.mav.heartbeat_send(6, 8, 0, 0, 0)            # a GCS, 2 Hz
                self._beat = time.monotonic()
            msg = self.link.recv_match(blocking=True, timeout=max(0.0, end - time.monotonic()))
            if msg is not None and msg.get_srcSystem() == self.system:
                kind = msg.get_type()
                self.last[kind] = msg
                if kind == "STATUSTEXT":
                    self.texts.append(msg.text)
                elif kind == "MISSION_ITEM_REACHED":
                    self.reached.add(msg.seq)
                elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                    self.mission_requests.append(msg.seq)
                elif kind == "LOCAL_POSITION_NED":
                    self.positions.append((msg.time_boot_ms, msg.x, msg.y, msg.z))
            if time.monotonic() >= end:
                return

    def wait(self, condition, what: str, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            assert time.monotonic() < deadline, f"no {what}; PX4 said {self.texts}"
            self.pump()

    def command(self, command: int, *params: float) -> int | None:
        """COMMAND_LONG; its COMMAND_ACK result (None: no answer in 2 s)."""
        self.last.pop("COMMAND_ACK", None)
        self.link.mav.command_long_send(self.system, 1, command, 0, *params, *[0.0] * (7 - len(params)))
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            self.pump()
            ack = self.last.get("COMMAND_ACK")
            if ack is not None and ack.command == command:
                return ack.result
        return None

    @property
    def armed(self) -> bool:
        beat = self.last.get("HEARTBEAT")
        return beat is not None and bool(beat.base_mode & 128)

    @property
    def mode(self) -> tuple[int, int] | None:
        beat = self.last.get("HEARTBEAT")
        return None if beat is None else ((beat.custom_mode >> 16) & 0xFF, beat.custom_mode >> 24)

    @property
    def unhealthy(self) -> int | None:
        status = self.last.get("SYS_STATUS")
        if status is None:
            return None
        return status.onboard_control_sensors_enabled & ~status.onboard_control_sensors_health

    @property
    def time_s(self) -> float:
        """PX4's clock (its latest LOCAL_POSITION_NED)."""
        return self.positions[-1][0] / 1000.0 if self.positions else 0.0

    def arm_when_healthy(self) -> None:
        """Arm once the only unhealthy subsystem is the RC receiver (there is none), as a ground
        station that waits for PX4's health does."""
        self.wait(lambda: self.unhealthy is not None and self.unhealthy & ~RC_RECEIVER == 0 and self.positions,
                  "healthy SYS_STATUS and a local position", 90.0)
        assert self.command(400, 1) == 0, self.texts                 # MAV_CMD_COMPONENT_ARM_DISARM
        self.wait(lambda: self.armed, "armed HEARTBEAT", 10.0)

    def set_param(self, name: str, value: float) -> None:
        """PARAM_SET (REAL32), again each second until PX4 echoes it."""
        deadline = time.monotonic() + 20.0
        while getattr(self.last.get("PARAM_VALUE"), "param_id", None) != name:
            assert time.monotonic() < deadline, f"no {name} echo; PX4 said {self.texts}"
            self.link.mav.param_set_send(self.system, 1, name.encode(), value, 9)
            self.pump(1.0)
        assert self.last["PARAM_VALUE"].param_value == value

    def upload_mission(self, waypoints_ne_m, altitude_m: float) -> None:
        """MISSION_COUNT, a MISSION_ITEM_INT per request, MISSION_ACK (the mission protocol)."""
        home = self.last["HOME_POSITION"]
        lat0, lon0 = home.latitude * 1e-7, home.longitude * 1e-7
        items = [(round((lat0 + math.degrees(n / 6378137.0)) * 1e7),
                  round((lon0 + math.degrees(e / (6378137.0 * math.cos(math.radians(lat0))))) * 1e7))
                 for n, e in waypoints_ne_m]
        self.last.pop("MISSION_ACK", None)
        self.mission_requests.clear()
        self.link.mav.mission_count_send(self.system, 1, len(items), 0)
        deadline = time.monotonic() + 20.0
        while "MISSION_ACK" not in self.last:
            assert time.monotonic() < deadline, f"mission upload stalled; PX4 said {self.texts}"
            self.pump()
            while self.mission_requests:
                seq = self.mission_requests.pop(0)
                lat, lon = items[seq]
                self.link.mav.mission_item_int_send(self.system, 1, seq, 3, 16, 0, 1, 0, 1.0, 0, math.nan,
                                                    lat, lon, altitude_m, 0)   # GLOBAL_RELATIVE_ALT, WAYPOINT
        assert self.last["MISSION_ACK"].type == 0                      # MAV_MISSION_ACCEPTED

    def close(self) -> None:
        self.link.close()


class Run:
    """quad-sim and PX4 running, a ground station on PX4's GCS link."""

    def __init__(self, gcs: Gcs, out: Path, procs: list):
        self.gcs, self.out, self.procs = gcs, out, procs

    def stop(self) -> None:
        """PX4, then quad-sim, by SIGTERM: quad-sim writes its truth record as it stops."""
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                wait_exit(proc, 15)

    def truth(self) -> np.ndarray:
        self.stop()
        with np.load(self.out / "sim" / "trajectory.npz") as data:
            return data["record"]


@pytest.fixture
def px4_in_quad_sim(tmp_path):
    """quad-sim --px4 -i N (free-running, its truth record in tmp_path/sim) and PX4 N."""
    build = Path(PX4_BUILD)
    instance = int(os.environ.get("PX4_TEST_INSTANCE", "8"))
    gcs_port = int(os.environ.get("PX4_TEST_GCS_PORT", str(14650 + instance)))
    etc = px4_etc_with_gcs_port(build, tmp_path, gcs_port)
    wd = tmp_path / "wd"
    wd.mkdir()
    registry = Supervisor()
    gcs = Gcs(gcs_port, instance + 1)
    run = None
    try:
        sim = registry.start([sys.executable, "-m", "simlink.server", "--px4", "-i", str(instance),
                              "--speed-factor", "0", "--out", str(tmp_path / "sim")], tmp_path / "quad-sim.log",
                             stdout=subprocess.PIPE)
        assert read_ready_port(sim) == 4560 + instance
        px4 = registry.start([str(build / "bin" / "px4"), "-i", str(instance), "-d", "-w", str(wd), str(etc)],
                             tmp_path / "px4.log", cwd=wd, stdin=subprocess.DEVNULL,
                             env=dict(os.environ, PX4_SIM_MODEL="none_iris", PX4_SIM_HOST_ADDR="127.0.0.1",
                                      PX4_SIM_SPEED_FACTOR=str(SPEED)))
        run = Run(gcs, tmp_path, [px4, sim])
        yield run
    finally:
        gcs.close()
        if run is not None:
            run.stop()
        registry.cleanup()


def test_a_real_px4_boots_arms_with_no_preflight_failure(px4_in_quad_sim):
    gcs, out = px4_in_quad_sim.gcs, px4_in_quad_sim.out
    gcs.arm_when_healthy()
    assert not [t for t in gcs.texts if "preflight fail" in t.lower() or "denied" in t.lower()], gcs.texts
    assert "Armed by external command" in (out / "px4.log").read_text()


def test_a_real_px4_takes_off_holds_flies_a_mission_and_returns(px4_in_quad_sim):
    gcs = px4_in_quad_sim.gcs
    gcs.wait(lambda: gcs.positions, "LOCAL_POSITION_NED", 90.0)
    gcs.set_param("MIS_TAKEOFF_ALT", 5.0)
    gcs.arm_when_healthy()
    z_ground = gcs.positions[-1][3]
    assert gcs.command(22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0      # NAV_TAKEOFF
    gcs.wait(lambda: gcs.mode == LOITER and abs(z_ground - gcs.positions[-1][3] - 5.0) < 0.5,
             "LOITER at 5 m", 60.0)
    settled = gcs.time_s + 5.0
    gcs.wait(lambda: gcs.time_s >= settled + 20.0, "a 20 s hold", 60.0)
    hold = np.array([p for p in gcs.positions if settled * 1000 <= p[0] <= (settled + 20.0) * 1000])
    assert len(hold) > 500                                             # LOCAL_POSITION_NED at ~50 Hz
    assert np.abs(z_ground - hold[:, 3] - 5.0).max() < 0.5
    assert np.hypot(hold[:, 1] - hold[0, 1], hold[:, 2] - hold[0, 2]).max() < 1.0

    gcs.upload_mission([(20.0, 0.0), (20.0, 20.0), (0.0, 20.0), (-10.0, -10.0)], 5.0)
    assert gcs.command(176, 1, 4, 4) == 0                              # DO_SET_MODE AUTO.MISSION
    gcs.wait(lambda: 3 in gcs.reached, "the 4th waypoint", 120.0)
    assert gcs.reached == {0, 1, 2, 3}
    assert gcs.command(20) == 0                                        # NAV_RETURN_TO_LAUNCH
    gcs.wait(lambda: not gcs.armed and getattr(gcs.last.get("EXTENDED_SYS_STATE"), "landed_state", 0) == 1,
             "landed and disarmed", 180.0)

    # the truth: the hold within 0.5 m / 1 m of 5 m above the ground, home again at the end
    record = px4_in_quad_sim.truth()
    t = record[:, COL["t_s"]] + TIME_OFFSET_S
    window = record[(t >= settled) & (t <= settled + 20.0)]
    assert len(window) > 19_000                                        # 1 ms rows
    assert np.abs(-window[:, COL["down_m"]] - 5.0).max() < 0.5
    north, east = window[:, COL["north_m"]], window[:, COL["east_m"]]
    assert np.hypot(north - north[0], east - east[0]).max() < 1.0
    assert np.hypot(record[:, COL["north_m"]], record[:, COL["east_m"]]).max() > 20.0     # it flew the mission
    end = record[-1]
    assert end[COL["armed"]] == 0.0 and end[COL["down_m"]] == 0.0
    assert math.hypot(end[COL["north_m"]], end[COL["east_m"]]) < 1.0

