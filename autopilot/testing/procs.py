"""Process helpers for SITL tests: real processes on loopback, always cleaned up by PID."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from simlink.contract.ready_line import parse_ready_lines, read_ready


def kill_pid(pid: int) -> None:
    """SIGKILL a process if it still exists (teardown of anything a test started)."""
    try:
        os.kill(pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


class ProcessRegistry:
    """Every process a test starts, killed by PID at teardown even if the test failed."""

    def __init__(self):
        self.pids: set[int] = set()
        self.procs: list[subprocess.Popen] = []

    def start(self, argv: list[str], log_path: Path, **kwargs) -> subprocess.Popen:
        log = open(log_path, "w")
        proc = subprocess.Popen(argv, stdout=kwargs.pop("stdout", log), stderr=log,
                                text=True, start_new_session=True, **kwargs)
        self.procs.append(proc)
        self.pids.add(proc.pid)
        return proc

    def run_sitl(self, args: list[str], out: Path, timeout_s: float = 120.0):
        """Run ``quad-sitl`` to completion; returns (returncode, stdout, stderr)."""
        argv = [sys.executable, "-m", "autopilot.sitl", "--sim-port", "0", "--gcs-port", "0",
                "--api-port", "0", "--out", str(out), *args]
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
        self.pids.add(proc.pid)
        try:
            stdout, stderr = proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            kill_pid(proc.pid)
            stdout, stderr = proc.communicate()
        for fields in parse_ready_lines(stdout):
            self.pids.update((fields["sim_pid"], fields["autopilot_pid"]))
        return proc.returncode, stdout, stderr

    def cleanup(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.terminate()
        deadline = time.monotonic() + 3.0
        for proc in self.procs:
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for pid in self.pids:
            kill_pid(pid)
        for proc in self.procs:
            try:
                proc.wait(1.0)
            except subprocess.TimeoutExpired:
                pass


def read_ready_port(proc: subprocess.Popen, timeout_s: float = 20.0) -> int:
    """quad-sim prints ``READY host port`` on stdout once bound."""
    return int(read_ready(proc, timeout_s)[1])


def wait_exit(proc: subprocess.Popen, timeout_s: float) -> int:
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"process {proc.pid} did not finish in {timeout_s} s "
                             "(lockstep deadlock?)") from exc
