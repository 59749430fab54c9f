"""The one process supervisor: ``quad-sitl``'s launcher, the tests and the tools start their
processes through it.

A child is started by argv in a session (process group) of its own, with its output in a log
file; its ``READY`` line is read with :mod:`simlink.contract.ready_line`; the PIDs another
process reports (quad-sitl's ``sim_pid``/``autopilot_pid``) are adopted. However the
supervisor ends, every child is stopped by PID (SIGTERM, then SIGKILL of its process group)
and every adopted PID is killed.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from simlink.contract.ready_line import parse_ready_lines, read_ready, ready_fields

STOP_TIMEOUT_S = 5.0


def kill_pid(pid: int) -> None:
    """SIGKILL a process if it still exists."""
    try:
        os.kill(pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def pid_alive(pid: int) -> bool:
    """Whether a process of that PID exists (signal 0)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class Child(subprocess.Popen):
    """A supervised process: a :class:`subprocess.Popen` (text mode, its own session) with a
    name, stderr (and stdout unless piped) in ``log_path``, and a stop that always ends it."""

    def __init__(self, argv: list[str], log_path: Path, name: str | None = None, stdout=None,
                 **kwargs):
        self.name = name or Path(argv[0]).name
        self.log_path = Path(log_path)
        self._log = open(self.log_path, "w")    # noqa: SIM115 (closed in stop())
        super().__init__(argv, stdout=self._log if stdout is None else stdout, stderr=self._log,
                         text=True, start_new_session=True, **kwargs)

    def ready(self, timeout_s: float) -> list[str]:
        """The words after ``READY`` on stdout (``stdout=subprocess.PIPE``); raises
        :class:`simlink.contract.ready_line.ReadyTimeout` if it exits or prints none in time."""
        return read_ready(self, timeout_s)

    def ready_fields(self, timeout_s: float) -> dict[str, int]:
        """The READY line's ``NAME VALUE`` pairs (quad-autopilot's and quad-sitl's lines)."""
        return ready_fields(self.ready(timeout_s))

    def stop(self, timeout_s: float = STOP_TIMEOUT_S, first_signal: int = signal.SIGTERM) -> int | None:
        """``first_signal`` (SIGTERM; SIGINT for a graceful quad-sitl), wait up to ``timeout_s``,
        then SIGKILL its process group (itself if it ignored the signal, and whatever it started
        there): the child is gone when this returns."""
        if self.poll() is None:
            try:
                self.send_signal(first_signal)
            except ProcessLookupError:
                pass
            try:
                self.wait(timeout_s)
            except subprocess.TimeoutExpired:
                pass
            try:
                os.killpg(self.pid, signal.SIGKILL)     # its session's group: only its own processes
            except (ProcessLookupError, PermissionError):
                pass
            self.wait()
        self._log.close()
        return self.returncode

    def tail(self, lines: int = 15) -> str:
        """The last lines of its log."""
        try:
            return "\n".join(self.log_path.read_text().splitlines()[-lines:])
        except OSError:
            return ""


class Supervisor:
    """Every process started (``children``) or reported (``pids``), stopped by :meth:`cleanup`."""

    def __init__(self):
        self.children: list[Child] = []
        self.pids: set[int] = set()

    def start(self, argv: list[str], log_path: Path, name: str | None = None, stdout=None,
              **kwargs) -> Child:
        child = Child(argv, log_path, name=name, stdout=stdout, **kwargs)
        self.children.append(child)
        self.pids.add(child.pid)
        return child

    def adopt(self, *pids: int) -> None:
        """PIDs another process started (and reported): killed at cleanup."""
        self.pids.update(pids)

    def adopt_ready(self, fields: dict[str, int]) -> None:
        """The ``*_pid`` fields of a READY line."""
        self.adopt(*(value for key, value in fields.items() if key.endswith("_pid")))

    def run_sitl(self, args: list[str], out: Path, timeout_s: float = 120.0):
        """Run ``quad-sitl`` on ephemeral ports to completion; returns (returncode, stdout,
        stderr). The PIDs of its READY line are adopted."""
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
            self.adopt_ready(fields)
        return proc.returncode, stdout, stderr

    def stop_all(self, timeout_s: float = STOP_TIMEOUT_S) -> None:
        """Stop the children, the last started first, within ``timeout_s`` in all (at least
        0.5 s each), then SIGKILL every adopted PID."""
        deadline = time.monotonic() + timeout_s
        for child in reversed(self.children):
            child.stop(max(0.5, deadline - time.monotonic()))
        for pid in self.pids - {child.pid for child in self.children}:     # those are reaped
            kill_pid(pid)

    def cleanup(self) -> None:
        """Teardown of whatever a test or tool started, even if it failed."""
        self.stop_all(3.0)

    def __enter__(self) -> Supervisor:
        return self

    def __exit__(self, *exc) -> None:
        self.cleanup()
