"""Process and loopback-socket helpers for SITL tests and tools: real processes on loopback,
started and cleaned up by PID through the one supervisor
(:class:`autopilot.sitl.supervisor.Supervisor`, the tests' ``procs`` fixture), and what a
flight wrote."""

from __future__ import annotations

import json
import socket
import subprocess
from pathlib import Path

import numpy as np

from simlink.contract.ready_line import read_ready


def free_udp_port() -> int:
    """A loopback UDP port free just now (bound and released), for a child to be told to use."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def loopback_udp_pair() -> tuple[socket.socket, socket.socket]:
    """Two non-blocking UDP sockets bound to ephemeral loopback ports (the caller closes them)."""
    pair = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for sock in pair:
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
    return pair


def read_ready_port(proc: subprocess.Popen, timeout_s: float = 20.0) -> int:
    """quad-sim prints ``READY host port`` on stdout once bound."""
    return int(read_ready(proc, timeout_s)[1])


def wait_exit(proc: subprocess.Popen, timeout_s: float) -> int:
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"process {proc.pid} did not finish in {timeout_s} s "
                             "(lockstep deadlock?)") from exc


def flight_outputs(out: Path) -> tuple[dict, np.ndarray]:
    """What a quad-sitl flight wrote to ``out``: metrics.json and the truth record."""
    metrics = json.loads((out / "metrics.json").read_text())
    with np.load(out / "timeseries.npz") as data:
        truth = data["truth"]
    return metrics, truth
