"""Param store: the values in effect, their versions, and their persistence.

:class:`ParamStore` holds the value in effect for every param declared in
``params/*.yaml`` (:class:`~params.schema.ParamSchema`) and is the only thing that
changes them. Everything here is pure Python: no sockets, no threads of its own.

Setting a parameter (``ParamStore.set``) follows the MAVLink parameter protocol's error
model (see :mod:`params.schema`): each rejected change raises a
:class:`~params.schema.ParamError` whose ``mav_error`` is the ``MAV_PARAM_ERROR`` to send
back, and never changes anything.

Control loops must not read the store at random points. Once per cycle, at
their safe point, they call :meth:`ParamStore.snapshot` (or compare
:attr:`ParamStore.version`, then call :meth:`ParamStore.changed_since`) and
use those values for the whole cycle.

Persistence uses QGroundControl's ``.params`` text format (:mod:`params.qgc_file`).
:func:`save_atomic` writes a complete snapshot with :func:`simlink.contract.atomic_io.write_atomic`
(temporary file in the same folder, fsync, rename, fsync of the folder); an interrupted
save leaves the previous file intact.
"""

from __future__ import annotations

import os
import threading
import types
from collections.abc import Mapping
from typing import Any, NamedTuple, Union

from params.qgc_file import ImportReport, format_qgc, import_qgc
from params.schema import ParamError, ParamSchema, ReadOnlyParamError, coerce_value
from simlink.contract.atomic_io import write_atomic

__all__ = [
    "ParamStore",
    "ParamSnapshot",
    "save_atomic",
    "load_file",
]

PathLike = Union[str, "os.PathLike[str]"]


class ParamSnapshot(NamedTuple):
    """Values in effect at one version (taken atomically)."""

    version: int
    values: Mapping[str, int | float]


class ParamStore:
    """Values in effect for every declared parameter.

    All methods are thread-safe (one internal lock), so a MAVLink thread may
    call :meth:`set` while the control loop reads :meth:`snapshot` once per
    cycle at its safe point.

    ``values`` optionally gives initial values (validated like :meth:`set`;
    a read-only parameter may only be given its default). Initial values do
    not count as changes: ``version`` starts at 0.
    """

    def __init__(self, schema: ParamSchema, values: Mapping[str, Any] | None = None):
        self.schema = schema
        self._lock = threading.RLock()
        self._values: dict[str, int | float] = {d.name: d.default for d in schema}
        self._changed_at: dict[str, int] = {}
        self._version = 0
        for name, value in (values or {}).items():
            defn = schema[name]
            if defn.read_only:
                try:
                    v: int | float | None = coerce_value(defn, value)
                except ParamError:
                    v = None
                if v != defn.default:
                    raise ReadOnlyParamError(
                        f"{name} is read-only (fixed at {defn.format_value(defn.default)})", name, value)
                continue
            self._values[name] = coerce_value(defn, value)

    # -- reading -----------------------------------------------------------

    @property
    def version(self) -> int:
        """Incremented by one for every change that took effect."""
        return self._version

    def get(self, name: str) -> int | float:
        defn = self.schema[name]
        with self._lock:
            return self._values[defn.name]

    def values(self) -> Mapping[str, int | float]:
        """Read-only copy of every value in effect, in index order."""
        with self._lock:
            return types.MappingProxyType(dict(self._values))

    def snapshot(self) -> ParamSnapshot:
        """``(version, values)`` taken together; use this at the safe point."""
        with self._lock:
            return ParamSnapshot(self._version, types.MappingProxyType(dict(self._values)))

    def changed_since(self, version: int) -> tuple[str, ...]:
        """Names whose value changed after ``version`` (index order)."""
        with self._lock:
            return tuple(n for n in self._values if self._changed_at.get(n, 0) > version)

    def non_default(self) -> dict[str, int | float]:
        """Parameters whose value differs from the declared default."""
        with self._lock:
            return {d.name: self._values[d.name] for d in self.schema if self._values[d.name] != d.default}

    # -- changing ----------------------------------------------------------

    def validate(self, name: str, value: Any, param_type: Any = None) -> int | float:
        """The value :meth:`set` would store, or the error it would raise."""
        defn = self.schema[name]
        if defn.read_only:
            raise ReadOnlyParamError(
                f"{name} is read-only (fixed at {defn.format_value(defn.default)})", name, value)
        return coerce_value(defn, value, param_type)

    def set(self, name: str, value: Any, param_type: Any = None) -> int | float:
        """Validate, then apply. Returns the value in effect.

        ``param_type`` (a :class:`ParamType` or ``MAV_PARAM_TYPE`` int), if
        given, must match the declaration, and then an INT32 value must be an
        integer type. Without it an integral float such as ``3.0`` is accepted
        for INT32. FLOAT values are rounded to float32 before the range check.
        On any error a :class:`ParamError` is raised and nothing changes.
        """
        with self._lock:
            v = self.validate(name, value, param_type)
            self._apply(name, v)
            return v

    def reset(self, name: str) -> int | float:
        """Restore the declared default; returns it."""
        defn = self.schema[name]
        with self._lock:
            self._apply(defn.name, defn.default)
            return defn.default

    def reset_all(self) -> tuple[str, ...]:
        """Restore every default; returns the names that changed."""
        with self._lock:
            before = self._version
            for d in self.schema:
                self._apply(d.name, d.default)
            return self.changed_since(before)

    def _apply(self, name: str, v: int | float) -> None:
        if self._values[name] == v:
            return
        self._version += 1
        self._values[name] = v
        self._changed_at[name] = self._version

    def __repr__(self) -> str:
        return f"<ParamStore {len(self.schema)} params, version {self._version}, {len(self.non_default())} non-default>"


# ---------------------------------------------------------------------------


# ---------------------------------------------------------------------------
# Persistence
# ---------------------------------------------------------------------------

def save_atomic(store: ParamStore, path: PathLike, system_id: int = 1, component_id: int = 1) -> None:
    """Persist every parameter (a complete snapshot) to ``path``, atomically.

    The snapshot is written with :func:`simlink.contract.atomic_io.write_atomic`: if the process or
    machine dies at any point, ``path`` holds either the complete old file or the complete
    new one. Temporary files left by a killed process are removed by
    :func:`simlink.contract.atomic_io.discard_interrupted_writes`.
    """
    write_atomic(path, format_qgc(store, system_id, component_id))


def load_file(store: ParamStore, path: PathLike) -> ImportReport:
    """Load a file written by :func:`save_atomic` (strict :func:`import_qgc`).

    Raises FileNotFoundError if there is no file yet (keep the defaults) and
    :class:`ParamFileError` if any line is bad (nothing is applied).
    """
    return import_qgc(store, path, strict=True)
