"""A running simulator + autopilot pair and a pymavlink GCS connection to it, for tests."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

from pymavlink import mavutil

from autopilot.sitl.supervisor import Supervisor
from autopilot.testing.procs import read_ready_port
from simlink.contract.ready_line import read_ready


def read_autopilot_ports(proc: subprocess.Popen, timeout_s: float = 20.0) -> tuple[int, int, int]:
    """quad-autopilot prints ``READY gcs PORT api PORT sim PORT`` once its sockets are bound
    (the last is its own sim-link socket's ephemeral port)."""
    words = read_ready(proc, timeout_s)
    return int(words[1]), int(words[3]), int(words[5])


#: the pace for a vehicle that mostly waits on the ground for a test's messages: a
#: free-running lockstep (speed 0) spends a core stepping a vehicle nobody flies while the test
#: waits for a reply, a subprocess or a timeout; at 2x real time that idling costs a fifth of it
GROUND_PACE = 2.0


class LiveVehicle:
    """quad-sim (keep running) + quad-autopilot on ephemeral ports; ``gcs`` is a mavutil link."""

    def __init__(self, procs: Supervisor, workdir: Path, scenario: str = "ground-idle",
                 speed_factor: float = 0.0, with_sim: bool = True, extra_ap_args=(),
                 api_remote_port: int | None = None):
        self.procs = procs
        self.workdir = workdir
        workdir.mkdir(parents=True, exist_ok=True)
        self.param_file = workdir / "params.params"
        self.scenario = scenario
        self.sim = None
        self.sim_port = 9   # discard port: nothing answers there
        if with_sim:
            self.start_sim(speed_factor)
        self.extra_ap_args = list(extra_ap_args)
        if api_remote_port is not None:
            # where the API link streams (PX4: 14540 + N, MAVSDK's udpin port)
            self.extra_ap_args += ["--api-remote-port", str(api_remote_port)]
        self.start_autopilot()

    def start_sim(self, speed_factor: float = 0.0) -> None:
        self.sim = self.procs.start(
            [sys.executable, "-m", "simlink.server", "--scenario", self.scenario, "--port", "0",
             "--keep-running", "--speed-factor", str(speed_factor)],
            self.workdir / "sim.log", stdout=subprocess.PIPE)
        self.sim_port = read_ready_port(self.sim)

    def start_autopilot(self) -> None:
        self.autopilot = self.procs.start(
            [sys.executable, "-m", "autopilot.main", "--sim-port", str(self.sim_port),
             "--gcs-port", "0", "--api-port", "0", "--param-file", str(self.param_file),
             "--out", str(self.workdir), *self.extra_ap_args],
            self.workdir / "ap.log", stdout=subprocess.PIPE)
        self.gcs_port, self.api_port, self.ap_sim_port = read_autopilot_ports(self.autopilot)
        self.gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{self.gcs_port}",
                                              source_system=255, source_component=190,
                                              dialect="common")
        self.gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                    mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        if self.sim is not None:
            # telemetry streams run on simulated time: ATTITUDE means the sim link is live
            assert self.recv("ATTITUDE", 20) is not None, "sim link did not come up"

    def stop_autopilot(self) -> None:
        self.gcs.close()
        self.autopilot.terminate()
        self.autopilot.wait(10)

    def drain(self) -> None:
        """Discard what queued up while nobody read this socket (e.g. during a subprocess)."""
        while self.gcs.recv_match(blocking=False) is not None:
            pass

    def heartbeat(self) -> None:
        self.gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                    mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def recv(self, kind, timeout_s: float = 5.0, condition=None, heartbeat: bool = True):
        """Next message of ``kind`` (str or list) satisfying ``condition``, or None."""
        deadline = time.monotonic() + timeout_s
        next_hb = 0.0
        while time.monotonic() < deadline:
            if heartbeat and time.monotonic() >= next_hb:
                self.heartbeat()
                next_hb = time.monotonic() + 0.5
            msg = self.gcs.recv_match(type=kind, blocking=True, timeout=0.1)
            if msg is not None and (condition is None or condition(msg)):
                return msg
        return None

    def command(self, command: int, *params, timeout_s: float = 5.0):
        """COMMAND_LONG to system 1 / component 1; returns the COMMAND_ACK."""
        p = list(params) + [0.0] * (7 - len(params))
        self.gcs.mav.command_long_send(1, 1, command, 0, *p)
        return self.recv("COMMAND_ACK", timeout_s, lambda m: m.command == command)

    def param_set(self, name: str, value: float, param_type: int = 9):
        self.gcs.mav.param_set_send(1, 1, name.encode(), value, param_type)

    def param_value(self, name: str, timeout_s: float = 2.0) -> float:
        """The vehicle's value of ``name`` (the raw PARAM_VALUE float), read with up to three
        PARAM_REQUEST_READs on this harness link."""
        for _ in range(3):
            self.gcs.mav.param_request_read_send(1, 1, name.encode(), -1)
            msg = self.recv("PARAM_VALUE", timeout_s, lambda m: m.param_id == name)
            if msg is not None:
                return msg.param_value
        raise AssertionError(f"no PARAM_VALUE for {name}")

    def take_off(self, timeout_s: float = 30.0) -> None:
        """Arm, MAV_CMD_NAV_TAKEOFF to MIS_TAKEOFF_ALT (NaN altitude, as MAVSDK sends it), and
        wait until the vehicle is there (2.5 m ± 0.2 by default)."""
        mav = mavutil.mavlink
        ack = self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, ack
        ack = self.command(mav.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7))
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, ack
        assert self.wait_altitude(2.5, 0.2, timeout_s) is not None, "take-off did not reach 2.5 m"

    def wait_altitude(self, altitude_m: float, tol_m: float, timeout_s: float) -> float | None:
        msg = self.recv("LOCAL_POSITION_NED", timeout_s, lambda m: abs(-m.z - altitude_m) < tol_m)
        return None if msg is None else -msg.z
