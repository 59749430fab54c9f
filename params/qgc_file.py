"""QGroundControl ``.params`` files: the one reader and the one writer.

The format (one line a param: ``Vehicle-Id Component-Id Name Value Type``, tab or space
separated, ``#`` comments) is what QGroundControl saves and loads, and what the vehicle
persists its params in (:func:`params.store.save_atomic`). The ground station reads and
writes it without a schema (:func:`parse_qgc_entries`, :func:`format_qgc_entries`); the
vehicle applies it to its store (:func:`import_qgc`). Both go through the same line
parser, so a file one side accepts the other reads the same way.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Union

from pymavlink.dialects.v20 import common as _mav

from params.schema import (
    NAME_MAX_LEN,
    ParamError,
    ParamType,
    ParamTypeError,
    check_param_type,
    coerce_value,
)

if TYPE_CHECKING:
    from params.store import ParamStore

__all__ = [
    "QgcEntry",
    "format_qgc",
    "format_qgc_entries",
    "parse_qgc_entries",
    "export_qgc",
    "import_qgc",
    "ImportReport",
    "ImportProblem",
    "ParamFileError",
]

PathLike = Union[str, "os.PathLike[str]"]

_QGC_COLUMNS = "# Vehicle-Id Component-Id Name Value Type"


def _firmware_version() -> str:
    try:
        from importlib.metadata import PackageNotFoundError, version
    except ImportError:  # pragma: no cover
        return "0.0.0"
    try:
        return version("smesc-autopilot")
    except PackageNotFoundError:
        return "0.1.0"



def format_qgc(store: ParamStore, system_id: int = 1, component_id: int = 1) -> str:
    """Every value in effect as QGroundControl ``.params`` text."""
    values = store.values()
    return format_qgc_entries(((d.name, values[d.name], int(d.type)) for d in store.schema),
                              system_id, component_id)


#: MAV_PARAM_TYPE values whose ``.params`` text is an integer (UINT8 .. INT64)
_QGC_INT_TYPES = frozenset(range(1, 9))
#: MAV_PARAM_TYPE REAL32, REAL64
_QGC_FLOAT_TYPES = frozenset((9, 10))


@dataclass(frozen=True)
class QgcEntry:
    """One data line of a ``.params`` file, read without a schema (a ground station's view)."""

    system_id: int
    component_id: int
    name: str
    value: int | float
    param_type: int    #: MAV_PARAM_TYPE
    lineno: int = 0


def format_qgc_entries(entries: Iterable[tuple[str, int | float, int]], system_id: int = 1,
                       component_id: int = 1, version: str | None = None) -> str:
    """``.params`` text from ``(name, value, MAV_PARAM_TYPE)`` rows, no schema needed.

    :func:`format_qgc` is this over a store's schema; a ground station uses it directly
    on the values a vehicle sent. FLOAT values are written as the repr of the float32
    widened to double, so reading the text back gives the same float32.
    """
    for label, v in (("system_id", system_id), ("component_id", component_id)):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 255:
            raise ValueError(f"{label} must be an integer in 0..255, got {v!r}")
    lines = [
        f"# Onboard parameters for Vehicle {system_id}",
        "#",
        "# Stack: PX4 Pro",
        "# Vehicle: Multi-Rotor",
        f"# Version: {_firmware_version() if version is None else version}",
        "#",
        _QGC_COLUMNS,
    ]
    for name, value, param_type in entries:
        param_type = int(param_type)
        if param_type in _QGC_INT_TYPES:
            text = str(int(value))
        elif param_type in _QGC_FLOAT_TYPES:
            text = repr(float(value))
        else:
            raise ValueError(f"{name}: unsupported MAV_PARAM_TYPE {param_type}")
        lines.append(f"{system_id}\t{component_id}\t{name}\t{text}\t{param_type}")
    return "\n".join(lines) + "\n"



def _type_name(param_type: int) -> str:
    entry = _mav.enums["MAV_PARAM_TYPE"].get(param_type)
    return entry.name.removeprefix("MAV_PARAM_TYPE_") if entry is not None else str(param_type)


def _parse_line(line: str, lineno: int,
                check: Callable[[str, int], Any] | None = None) -> QgcEntry:
    """One data line -> :class:`QgcEntry`, checked for form; ``check(name, type)`` (the
    vehicle's schema) runs between reading the type and reading the value.

    Raises ValueError (bad form) or :class:`ParamError` (from ``check``; a value that is
    not of its type: :class:`ParamTypeError`).
    """
    fields = line.split()
    if len(fields) != 5:
        raise ValueError(f"expected 5 fields (Vehicle-Id Component-Id Name Value Type), got {len(fields)}")
    sys_text, comp_text, name, value_text, type_text = fields
    for label, field_text in (("Vehicle-Id", sys_text), ("Component-Id", comp_text)):
        if not field_text.isdigit() or not 0 <= int(field_text) <= 255:
            raise ValueError(f"{label} {field_text!r} is not an integer in 0..255")
    if len(name) > NAME_MAX_LEN:
        raise ValueError(f"name {name!r} is longer than {NAME_MAX_LEN} characters")
    if not type_text.isdigit() or int(type_text) not in _QGC_INT_TYPES | _QGC_FLOAT_TYPES:
        raise ValueError(f"Type {type_text!r} is not a MAV_PARAM_TYPE")
    param_type = int(type_text)
    if check is not None:
        check(name, param_type)
    if param_type in _QGC_INT_TYPES:
        try:
            value: int | float = int(value_text)
        except ValueError:
            raise ParamTypeError(f"{name} is {_type_name(param_type)} but value {value_text!r} "
                                 "is not an integer", name, value_text) from None
    else:
        try:
            value = float(value_text)
        except ValueError:
            raise ParamTypeError(f"{name} is {_type_name(param_type)} but value {value_text!r} "
                                 "is not a number", name, value_text) from None
    return QgcEntry(int(sys_text), int(comp_text), name, value, param_type, lineno)


def _read(path_or_file: PathLike | IO[str] | IO[bytes], check: Callable[[str, int], Any] | None = None,
          convert: Callable[[QgcEntry], Any] = lambda entry: entry,
          ) -> tuple[str, list[Any], list[ImportProblem]]:
    """Every data line of a ``.params`` file: ``(source, [convert(entry)], [problems])``.

    Comment (``#``) and blank lines are skipped; a name listed twice is a bad line (a line
    that ``convert`` rejects does not count as listing it).
    """
    text, source = _read_text(path_or_file)
    accepted: list[Any] = []
    problems: list[ImportProblem] = []
    seen: dict[str, int] = {}
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        try:
            entry = _parse_line(line, lineno, check)
            result = convert(entry)
            if entry.name in seen:
                raise ValueError(f"{entry.name} already set on line {seen[entry.name]}")
            seen[entry.name] = lineno
            accepted.append(result)
        except (ParamError, ValueError) as exc:
            problems.append(ImportProblem(lineno, raw, str(exc), exc if isinstance(exc, ParamError) else None))
    return source, accepted, problems


def parse_qgc_entries(path_or_file: PathLike | IO[str] | IO[bytes]) -> list[QgcEntry]:
    """Read a ``.params`` file without a schema; every line is checked for form only.

    Raises :class:`ParamFileError` listing every bad line (wrong field count, ids outside
    0..255, a bad name, a type that is not a MAV_PARAM_TYPE this format carries, a value
    that is not of that type, a name listed twice). Whether the names exist and the values
    are in range is for the vehicle (or :func:`import_qgc`) to say.
    """
    source, entries, problems = _read(path_or_file)
    if problems:
        raise ParamFileError(source, problems)
    return entries


def export_qgc(store: ParamStore, path_or_file: PathLike | IO[str], system_id: int = 1,
               component_id: int = 1) -> None:
    """Write every parameter in QGroundControl ``.params`` format.

    Writing to a path here is not atomic; use :func:`save_atomic` to persist.
    """
    text = format_qgc(store, system_id, component_id)
    if hasattr(path_or_file, "write"):
        path_or_file.write(text)
    else:
        with open(path_or_file, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)


@dataclass(frozen=True)
class ImportProblem:
    """One line of a ``.params`` file that could not be applied."""

    lineno: int
    line: str
    reason: str
    error: ParamError | None = None

    def __str__(self) -> str:
        return f"line {self.lineno}: {self.reason}"


@dataclass(frozen=True)
class ImportReport:
    """Outcome of :func:`import_qgc`."""

    changed: tuple[str, ...]    #: params whose value changed
    unchanged: tuple[str, ...]  #: params in the file already at that value
    skipped: tuple[ImportProblem, ...] = ()  #: bad lines (strict=False only)

    @property
    def ok(self) -> bool:
        return not self.skipped


class ParamFileError(ValueError):
    """A ``.params`` file had bad lines (strict import); nothing was applied."""

    def __init__(self, source: str, problems: Iterable[ImportProblem]):
        self.source = source
        self.problems = tuple(problems)
        listed = "\n".join(f"  {source}: {p}" for p in self.problems)
        super().__init__(f"{len(self.problems)} bad line(s) in {source}; nothing applied:\n{listed}")

    @property
    def lineno(self) -> int:
        """Line number of the first bad line."""
        return self.problems[0].lineno


def _read_text(path_or_file: PathLike | IO[str] | IO[bytes]) -> tuple[str, str]:
    if hasattr(path_or_file, "read"):
        data = path_or_file.read()
        if isinstance(data, bytes):
            data = data.decode("utf-8")
        name = getattr(path_or_file, "name", None)
        return data, name if isinstance(name, str) else "<stream>"
    path = Path(path_or_file)
    return path.read_text(encoding="utf-8"), str(path)


def import_qgc(store: ParamStore, path_or_file: PathLike | IO[str], strict: bool = True) -> ImportReport:
    """Apply a QGroundControl ``.params`` file through :meth:`ParamStore.set`.

    Comment (``#``) and blank lines are ignored; fields may be separated by
    tabs or spaces. Vehicle-Id and Component-Id are checked for form but
    otherwise ignored. A read-only parameter may appear if its value equals
    the one in effect. A parameter listed twice is a bad line.

    ``strict=True``: if any line is bad, raise :class:`ParamFileError`
    (listing every bad line with its number) and apply nothing.
    ``strict=False``: apply the good lines, list the bad ones in
    ``ImportReport.skipped``.
    """
    def check(name: str, param_type: int) -> None:
        check_param_type(store.schema[name], param_type)  # UnknownParamError, ParamTypeError

    def convert(entry: QgcEntry) -> tuple[str, int | float, bool]:
        """-> (name, value, settable); settable is False for a read-only parameter already
        at the file's value (accepted, nothing to set)."""
        defn = store.schema[entry.name]
        value = entry.value
        if defn.type is ParamType.INT32:
            value = dict(defn.legacy_values).get(value, value)
        if defn.read_only:
            try:
                coerced: int | float | None = coerce_value(defn, value, entry.param_type)
            except ParamError:
                coerced = None
            if coerced is not None and coerced == store.get(entry.name):
                return entry.name, coerced, False
        return entry.name, store.validate(entry.name, value, entry.param_type), True  # ReadOnlyParamError

    with store._lock:  # validate and apply against the same state
        source, accepted, problems = _read(path_or_file, check, convert)
        if strict and problems:
            raise ParamFileError(source, problems)
        changed: list[str] = []
        unchanged: list[str] = []
        for name, value, settable in accepted:
            if settable and store.get(name) != value:
                store.set(name, value)
                changed.append(name)
            else:
                unchanged.append(name)
        return ImportReport(tuple(changed), tuple(unchanged), tuple(problems))
