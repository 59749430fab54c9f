"""Where the flight logs live, as PX4's log directory, and the thin file sink of the ULog.

* ``OUT/flight.ulg`` — this run's ULog, beside ``OUT/flight.tlog``;
* ``OUT/log/flight-NNNN.ulg`` — earlier runs' ULogs: a ``flight.ulg`` found at start (the
  previous run's) or closed by a simulator restart (a new flight) is moved there with the
  next number; the newest :data:`KEPT_LOGS` are kept (0: all), older ones deleted (PX4 bounds its
  log directory too: SDLOG_DIRS_MAX, and the free-space check).

The MAVLink log protocol lists them oldest first (ids 0, 1, ...), this run's last, so a
log keeps its id when a new flight archives it (:mod:`autopilot.mavlink.log_transfer`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

CURRENT_NAME = "flight.ulg"
ARCHIVE_DIR = "log"
KEPT_LOGS = 10
_ARCHIVED = re.compile(r"flight-(\d{4,})\.ulg\Z")


@dataclass(frozen=True)
class LogEntry:
    """One log as the log protocol lists it."""

    path: Path
    size_bytes: int
    time_utc_s: int          # the file's modification time, as PX4 lists it
    current: bool            # this run's log, still being written


class UlogFile:
    """The sink: whole ULog messages appended to a file. :attr:`size` counts the bytes
    written; after :meth:`flush` that many bytes are on disk, and they end on a message
    boundary (every :meth:`write` is whole messages), so a reader of the first
    :attr:`size` bytes sees a complete log."""

    def __init__(self, path: Path):
        self.path = path
        self._file = open(path, "wb", buffering=1 << 16)
        self.size = 0

    @property
    def closed(self) -> bool:
        return self._file.closed

    def write(self, data: bytes) -> None:
        self._file.write(data)
        self.size += len(data)

    def flush(self) -> int:
        """Put everything written on disk; returns the size there."""
        if not self._file.closed:
            self._file.flush()
        return self.size

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


class LogDirectory:
    """``OUT/flight.ulg`` and the archive ``OUT/log/`` (see the module docstring)."""

    def __init__(self, out_dir: Path | str, kept: int = KEPT_LOGS):
        self.out_dir = Path(out_dir)
        self.archive_dir = self.out_dir / ARCHIVE_DIR
        self.kept = kept
        self.current: UlogFile | None = None
        # bumped whenever a log moves or goes: a listing taken before may name other files
        self.generation = 0

    @property
    def current_path(self) -> Path:
        return self.out_dir / CURRENT_NAME

    def open_current(self) -> UlogFile:
        """Start this flight's log (archiving the one before, if any)."""
        self.archive_current()
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.current = UlogFile(self.current_path)
        self.generation += 1
        return self.current

    def archive_current(self) -> Path | None:
        """Close ``flight.ulg`` and move it to ``log/`` under the next number (an empty one is
        deleted); drop the oldest archived logs beyond :attr:`kept`. Returns the new path."""
        if self.current is not None:
            self.current.close()
            self.current = None
        path = self.current_path
        if not path.is_file():
            return None
        self.generation += 1
        if path.stat().st_size == 0:
            path.unlink()
            return None
        self.archive_dir.mkdir(parents=True, exist_ok=True)
        archived = self._archived()
        number = archived[-1][0] + 1 if archived else 1
        target = self.archive_dir / f"flight-{number:04d}.ulg"
        path.replace(target)
        archived = self._archived()
        if self.kept > 0:                      # 0: keep every log
            for _, old in archived[:max(len(archived) - self.kept, 0)]:
                old.unlink(missing_ok=True)
        return target

    def _archived(self) -> list[tuple[int, Path]]:
        if not self.archive_dir.is_dir():
            return []
        found = []
        for path in self.archive_dir.iterdir():
            match = _ARCHIVED.match(path.name)
            if match and path.is_file():
                found.append((int(match.group(1)), path))
        return sorted(found)

    def entries(self) -> list[LogEntry]:
        """Every log, oldest first; this run's last, at its flushed size (a prefix of whole
        messages). A file that vanished meanwhile is left out."""
        out = []
        for _, path in self._archived():
            try:
                stat = path.stat()
            except OSError:
                continue
            out.append(LogEntry(path, stat.st_size, int(stat.st_mtime), False))
        current = self.current
        if current is not None and not current.closed:
            size = current.flush()
            if size > 0:
                try:
                    mtime = int(current.path.stat().st_mtime)
                except OSError:
                    mtime = 0
                out.append(LogEntry(current.path, size, mtime, True))
        return out

    def erase(self) -> int:
        """Delete the earlier flights' logs (LOG_ERASE); this run's log, still being written,
        stays. Returns how many were deleted."""
        erased = 0
        for _, path in self._archived():
            try:
                path.unlink()
                erased += 1
            except OSError:
                pass
        self.generation += 1
        return erased

    def close(self) -> None:
        if self.current is not None:
            self.current.close()
