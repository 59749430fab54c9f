"""What both ``quad-sim`` servers (the UDP lockstep peer and PX4's TCP one) do as a process:
stop on SIGTERM/SIGINT, print the ``READY HOST PORT`` line (simlink.contract.ready_line) once
bound, and write the run's outputs."""

from __future__ import annotations

import signal
from pathlib import Path

import numpy as np

from simlink.contract.atomic_io import write_json_atomic
from simlink.simulator import RECORD_COLUMNS


def announce_ready(server) -> None:
    """Route SIGTERM and SIGINT to ``server.stop_requested`` and print the READY line, machine-
    readable for supervisors (quad-sitl, the tests) that asked for an ephemeral port."""

    def request_stop(_signum, _frame):
        server.stop_requested = True

    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    print(f"READY {server.address[0]} {server.address[1]}", flush=True)


def close_and_write(server, out: str | None, record: np.ndarray) -> None:
    """Close the server's sockets, then write ``OUT/trajectory.npz`` (the truth record) and
    ``OUT/sim_result.json`` (``server.result()``); nothing without OUT."""
    server.close()
    if not out:
        return
    result = server.result()
    path = Path(out)
    path.mkdir(parents=True, exist_ok=True)
    np.savez(path / "trajectory.npz", record=record, columns=np.array(RECORD_COLUMNS))
    write_json_atomic(path / "sim_result.json", result)
