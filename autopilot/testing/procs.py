"""Process helpers for SITL tests: real processes on loopback, started and cleaned up by PID
through the one supervisor (:class:`autopilot.sitl.supervisor.Supervisor`, the tests' ``procs``
fixture)."""

from __future__ import annotations

import subprocess

from simlink.contract.ready_line import read_ready


def read_ready_port(proc: subprocess.Popen, timeout_s: float = 20.0) -> int:
    """quad-sim prints ``READY host port`` on stdout once bound."""
    return int(read_ready(proc, timeout_s)[1])


def wait_exit(proc: subprocess.Popen, timeout_s: float) -> int:
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"process {proc.pid} did not finish in {timeout_s} s "
                             "(lockstep deadlock?)") from exc
