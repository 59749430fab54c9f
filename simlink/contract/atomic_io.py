"""Crash-safe file writes: a reader sees the old file or the new one, never a torn one.

The one atomic writer of the tree: the param file, the mission store, the signing key,
the ground station's saved ``.params`` and the result JSON files all go through
:func:`write_atomic`. It lives here, a leaf module that imports only the standard
library, because both the simulator (its result file) and the vehicle side (params,
missions, keys) write files this way; importing it pulls in nothing of the simulator.
"""

from __future__ import annotations

import glob
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Union

__all__ = ["write_atomic", "write_json_atomic", "discard_interrupted_writes"]

PathLike = Union[str, "os.PathLike[str]"]


def _fsync_dir(directory: Path) -> None:
    flags = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0)
    try:
        fd = os.open(directory, flags)
    except OSError:  # e.g. Windows cannot open directories
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some filesystems do not support fsync on directories
    finally:
        os.close(fd)


def write_atomic(path: PathLike, data: bytes | str, mode: int = 0o644) -> None:
    """Replace ``path`` with ``data`` (str is written as UTF-8), atomically and durably.

    ``data`` goes to a temporary file ``.<name>.<random>.tmp`` in the same folder, which
    is flushed, fsynced and given permissions ``mode``, then renamed over ``path`` with
    ``os.replace``; then the folder is fsynced, so the rename itself survives a power
    loss. If the process or machine dies at any point, ``path`` holds either the complete
    old file or the complete new one. On an error the temporary file is removed; one left
    by a killed process is removed by :func:`discard_interrupted_writes`.
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        try:
            os.fchmod(fd, mode)
        except (AttributeError, OSError):  # pragma: no cover - non-POSIX
            pass
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp_name, path)
    except BaseException:
        try:
            os.unlink(tmp_name)
        except OSError:
            pass
        raise
    _fsync_dir(directory)


def write_json_atomic(path: PathLike, data: Any, *, indent: int = 2, sort_keys: bool = True) -> None:
    """:func:`write_atomic` of ``data`` as JSON."""
    write_atomic(path, json.dumps(data, indent=indent, sort_keys=sort_keys))


def discard_interrupted_writes(path: PathLike) -> int:
    """Remove the temporary files of interrupted :func:`write_atomic` calls for ``path``.

    A process killed mid-write (SIGKILL, power loss) cannot remove its own temp file; ``path``
    itself is intact either way. Call at start-up, before anything writes ``path``. Returns
    how many were removed.
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    removed = 0
    for tmp in directory.glob(f".{glob.escape(path.name)}.*.tmp"):
        try:
            tmp.unlink()
            removed += 1
        except OSError:
            pass
    return removed
