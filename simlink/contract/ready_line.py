"""The ``READY ...`` start-up line: how a supervisor learns the ports a child actually bound.

``quad-sim`` prints ``READY HOST PORT``; ``quad-autopilot`` prints ``READY gcs PORT api PORT
sim PORT`` (the last: its sim-link socket's ephemeral port) on stdout once bound (ports may be
ephemeral, ``0`` on the command line); ``quad-sitl`` prints ``READY sim PORT gcs PORT api PORT
sim_pid PID autopilot_pid PID`` once both of a flight's processes are up (one line per
flight: the SMESC tuning flight and the evaluation flight each print theirs). The supervisor
(``quad-sitl``, the tests) reads that line with a real timeout, never blocking on a child
that hangs before printing it.
"""

from __future__ import annotations

import select
import subprocess
import time


class ReadyTimeout(RuntimeError):
    """The child exited, or printed no READY line in time."""


def read_ready(proc: subprocess.Popen, timeout_s: float) -> list[str]:
    """Words after ``READY`` on the child's stdout (opened in text mode, line buffered)."""
    deadline = time.monotonic() + timeout_s
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise ReadyTimeout(f"pid {proc.pid} printed no READY line in {timeout_s:g} s")
        readable, _, _ = select.select([proc.stdout], [], [], min(remaining, 0.2))
        if readable:
            line = proc.stdout.readline()
            if line.startswith("READY "):
                return line.split()[1:]
            if not line:
                proc.wait(5)
                raise ReadyTimeout(f"pid {proc.pid} exited with {proc.returncode} before READY")
        elif proc.poll() is not None:
            raise ReadyTimeout(f"pid {proc.pid} exited with {proc.returncode} before READY")


def ready_fields(words: list[str]) -> dict[str, int]:
    """``NAME VALUE`` pairs of a READY line's words as integers (quad-autopilot's and
    quad-sitl's lines): ``ready_fields(["gcs", "18570", "api", "14580"])`` is
    ``{"gcs": 18570, "api": 14580}``."""
    if len(words) % 2:
        raise ValueError(f"READY line not in NAME VALUE pairs: {' '.join(words)!r}")
    return {words[i]: int(words[i + 1]) for i in range(0, len(words), 2)}


def parse_ready_lines(text: str) -> list[dict[str, int]]:
    """Every ``READY NAME VALUE ...`` line of a captured output, as :func:`ready_fields`."""
    return [ready_fields(line.split()[1:]) for line in text.splitlines()
            if line.startswith("READY ")]
