"""Telemetry logs (``.tlog``): the GCS link as a ground station on it records it — every
MAVLink frame the vehicle sent on that link and every frame it received there, each once —
in the format MAVProxy and QGroundControl write (an 8-byte big-endian timestamp in
microseconds before each frame), stamped with *simulated* time, so the log lines up with the
flight. pymavlink's ``mavlogdump.py`` and ``mavutil.mavlink_connection(path)`` read it.

Only the GCS link is logged: the streams go out on both links, and a log of both would hold
every telemetry message twice (with the same ``time_boot_ms``), as a ground station never sees
it. The API link's traffic (MAVSDK, offboard) is the API client's to log.
"""

from __future__ import annotations

import struct
from pathlib import Path

_STAMP = struct.Struct(">Q")


class TelemetryLog:
    def __init__(self, path: Path, stack):
        path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(path, "wb", buffering=1 << 16)
        self._stack = stack
        self.path = path

    def write(self, data: bytes) -> None:
        """Log one datagram's bytes at the current simulated time."""
        if self._file.closed:
            return
        self._file.write(_STAMP.pack(int(self._stack.last_time_us or 0)))
        self._file.write(data)

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()
