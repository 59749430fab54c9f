"""Parameter store: schema, validation, MAVLink encoding and persistence.

Every parameter is declared once, in ``params/*.yaml`` (PX4 ``module.yaml``
layout). :class:`ParamSchema` loads and checks those declarations loudly;
:class:`ParamStore` holds the values in effect and is the only thing that
changes them. Everything here is pure Python: no sockets, no threads of its
own.

Setting a parameter (``ParamStore.set``) follows the MAVLink parameter
protocol's error model. Each rejected change raises a :class:`ParamError`
subclass whose ``mav_error`` is the ``MAV_PARAM_ERROR`` to send back, and
never changes anything:

=========================  ============================  ==================
condition                  exception                     mav_error
=========================  ============================  ==================
unknown name               :class:`UnknownParamError`    DOES_NOT_EXIST
NaN, Inf, outside min/max  :class:`ParamRangeError`      VALUE_OUT_OF_RANGE
wrong type                 :class:`ParamTypeError`       TYPE_MISMATCH
read-only parameter        :class:`ReadOnlyParamError`   READ_ONLY
=========================  ============================  ==================

Control loops must not read the store at random points. Once per cycle, at
their safe point, they call :meth:`ParamStore.snapshot` (or compare
:attr:`ParamStore.version`, then call :meth:`ParamStore.changed_since`) and
use those values for the whole cycle.

FLOAT values are rounded to float32 before they are range-checked and stored,
so the value echoed in PARAM_VALUE is the value in effect. INT32 values travel
over MAVLink bytewise (the int32's four little-endian bytes reinterpreted as
the float32 ``param_value`` field), as PX4 does; see
:func:`encode_mavlink_value` / :func:`decode_mavlink_value`.

Persistence uses QGroundControl's ``.params`` text format.
:func:`save_atomic` writes a complete snapshot to a temporary file in the
same folder, fsyncs it, renames it over the target and fsyncs the folder.
An interrupted save leaves the previous file intact.
"""

from __future__ import annotations

import dataclasses
import enum
import glob
import math
import numbers
import os
import re
import struct
import tempfile
import threading
import types
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, NamedTuple, Union

import yaml
from pymavlink.dialects.v20 import common as _mav

__all__ = [
    "ParamType",
    "ParamDef",
    "ParamSchema",
    "ParamDeclarationError",
    "ParamError",
    "UnknownParamError",
    "ParamRangeError",
    "ParamTypeError",
    "ReadOnlyParamError",
    "ParamStore",
    "ParamSnapshot",
    "encode_mavlink_value",
    "encode_mavlink_bytes",
    "decode_mavlink_value",
    "round_float32",
    "format_qgc",
    "format_qgc_entries",
    "parse_qgc_entries",
    "QgcEntry",
    "export_qgc",
    "import_qgc",
    "ImportReport",
    "ImportProblem",
    "ParamFileError",
    "save_atomic",
    "discard_interrupted_saves",
    "load_file",
    "NAME_MAX_LEN",
]

PathLike = Union[str, "os.PathLike[str]"]

#: MAVLink ``param_id`` is char[16]; a name of exactly 16 chars has no NUL.
NAME_MAX_LEN = 16
_NAME_RE = re.compile(r"^[A-Z][A-Z0-9_]*$")
_MODULE_RE = re.compile(r"^[a-z][a-z0-9_]*$")

_INT32_MIN = -(2**31)
_INT32_MAX = 2**31 - 1


# ---------------------------------------------------------------------------
# MAVLink enums
# ---------------------------------------------------------------------------

class ParamType(enum.IntEnum):
    """Parameter value type; the values are MAVLink ``MAV_PARAM_TYPE``."""

    INT32 = _mav.MAV_PARAM_TYPE_INT32  # 6
    FLOAT = _mav.MAV_PARAM_TYPE_REAL32  # 9


_YAML_TYPES = {"float": ParamType.FLOAT, "int32": ParamType.INT32}

# MAV_PARAM_ERROR values, looked up in pymavlink. TYPE_MISMATCH (7 in
# MAVLink's common.xml) is newer than some pymavlink releases (2.4.50 stops at
# READ_ONLY = 5), so it falls back to the value from the XML.
MAV_PARAM_ERROR_DOES_NOT_EXIST: int = _mav.MAV_PARAM_ERROR_DOES_NOT_EXIST
MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE: int = _mav.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
MAV_PARAM_ERROR_READ_ONLY: int = _mav.MAV_PARAM_ERROR_READ_ONLY
MAV_PARAM_ERROR_TYPE_MISMATCH: int = getattr(_mav, "MAV_PARAM_ERROR_TYPE_MISMATCH", 7)


# ---------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------

class ParamDeclarationError(ValueError):
    """A declaration in ``params/*.yaml`` is invalid (raised at load time)."""

    def __init__(self, message: str, file: PathLike | None = None, name: str | None = None):
        self.file = None if file is None else Path(file)
        self.name = name
        where = []
        if file is not None:
            where.append(str(file))
        if name is not None:
            where.append(name)
        self.message = message
        super().__init__(f"{': '.join(where)}: {message}" if where else message)


class ParamError(Exception):
    """A parameter change or lookup was rejected; nothing was changed.

    ``mav_error`` is the ``MAV_PARAM_ERROR`` value for the PARAM_ERROR reply.
    """

    mav_error: int = 0

    def __init__(self, message: str, name: str | None = None, value: Any = None):
        super().__init__(message)
        self.message = message
        self.name = name
        self.value = value

    def __str__(self) -> str:  # KeyError would otherwise repr() the message
        return self.message


class UnknownParamError(ParamError, KeyError):
    """No parameter of that name (or index)."""

    mav_error = MAV_PARAM_ERROR_DOES_NOT_EXIST


class ParamRangeError(ParamError, ValueError):
    """Value is NaN, infinite, or outside the declared [min, max]."""

    mav_error = MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE


class ParamTypeError(ParamError, TypeError):
    """Value or declared wire type does not match the parameter's type."""

    mav_error = MAV_PARAM_ERROR_TYPE_MISMATCH


class ReadOnlyParamError(ParamError):
    """The parameter is declared read-only."""

    mav_error = MAV_PARAM_ERROR_READ_ONLY


# ---------------------------------------------------------------------------
# float32 helpers
# ---------------------------------------------------------------------------

def round_float32(x: float) -> float:
    """Round ``x`` to the nearest float32 (returned as a Python float).

    Raises OverflowError if a finite ``x`` is beyond the float32 range.
    NaN and +/-Inf pass through.
    """
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _f32_bytes_to_float(raw: bytes) -> float:
    """Reinterpret 4 little-endian bytes as float32, keeping NaN payload bits.

    ``struct.unpack('<f')`` goes through a C float->double conversion that
    quietens signalling NaNs (it sets the quiet bit), which would corrupt
    INT32 values whose bytes happen to be a signalling NaN. NaNs are therefore
    widened by hand: the float32 payload goes into the top payload bits of the
    double, which plain Python float objects carry unchanged.
    """
    (bits,) = struct.unpack("<I", raw)
    if (bits & 0x7F800000) == 0x7F800000 and (bits & 0x007FFFFF):
        sign = bits >> 31
        payload = bits & 0x007FFFFF
        dbits = (sign << 63) | (0x7FF << 52) | (payload << 29)
        return struct.unpack("<d", struct.pack("<Q", dbits))[0]
    return struct.unpack("<f", raw)[0]


def _float_to_f32_bytes(x: float) -> bytes:
    """Inverse of :func:`_f32_bytes_to_float` (NaN payload bits preserved)."""
    x = float(x)
    if math.isnan(x):
        (dbits,) = struct.unpack("<Q", struct.pack("<d", x))
        sign = dbits >> 63
        payload = (dbits >> 29) & 0x007FFFFF
        if payload == 0:  # payload only in the low bits: keep it a NaN
            payload = 0x00400000
        return struct.pack("<I", (sign << 31) | 0x7F800000 | payload)
    return struct.pack("<f", x)


def _fmt_float(x: float) -> str:
    """Shortest text that reads back as the same float32 (for messages/docs)."""
    if not math.isfinite(x):
        return repr(x)
    for digits in range(1, 10):
        shortest = float(f"{x:.{digits}g}")
        if round_float32(shortest) == x:
            return repr(shortest)
    return repr(x)  # pragma: no cover - 9 significant digits always suffice


# ---------------------------------------------------------------------------
# Declarations
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class ParamDef:
    """One declared parameter. FLOAT default/min/max are float32-exact."""

    name: str
    type: ParamType
    default: int | float
    min: int | float
    max: int | float
    unit: str
    decimal: int
    increment: int | float
    short_desc: str
    long_desc: str
    reboot_required: bool
    read_only: bool
    group: str
    module: str
    index: int
    values: tuple[tuple[int, str], ...] = ()   # allowed int32 values (empty: any in range)
    # values an older release saved with another meaning -> today's value (applied when a
    # saved file is loaded, so a renumbered enum never makes the vehicle lose its params)
    legacy_values: tuple[tuple[int, int], ...] = ()

    def format_value(self, value: int | float) -> str:
        """Human-readable value (shortest float32 text for FLOAT)."""
        if self.type is ParamType.INT32:
            return str(int(value))
        return _fmt_float(float(value))


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate mapping keys (PyYAML keeps the last)."""


def _construct_unique_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False):
    loader.flatten_mapping(node)
    seen: dict[Any, yaml.Node] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping", node.start_mark,
                f"found duplicate key {key!r} (first defined at line {seen[key].start_mark.line + 1})",
                key_node.start_mark,
            )
        seen[key] = key_node
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_unique_mapping)

_REQUIRED_KEYS = ("description", "type", "default", "min", "max", "unit", "decimal", "increment")
_OPTIONAL_KEYS = ("reboot_required", "read_only")
_ENUM_KEY = "values"   # PX4 module.yaml: allowed int32 values and their labels
_LEGACY_KEY = "legacy_values"   # old saved value -> today's value (renumbered enums)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _parse_definition(file: Path, module: str, group: str, name: Any, body: Any) -> ParamDef:
    def fail(msg: str) -> ParamDeclarationError:
        return ParamDeclarationError(msg, file, name if isinstance(name, str) else repr(name))

    if not isinstance(name, str):
        raise fail(f"parameter name must be a string, got {type(name).__name__}")
    if len(name) > NAME_MAX_LEN:
        raise fail(f"name is {len(name)} characters; MAVLink allows at most {NAME_MAX_LEN}")
    if not _NAME_RE.match(name):
        raise fail("name must match ^[A-Z][A-Z0-9_]*$ (upper case, digits, underscores)")
    if not isinstance(body, dict):
        raise fail(f"definition must be a mapping, got {type(body).__name__}")

    missing = [k for k in _REQUIRED_KEYS if k not in body]
    if missing:
        raise fail(f"missing required field(s): {', '.join(missing)}")
    unknown = sorted(str(k) for k in body if k not in _REQUIRED_KEYS + _OPTIONAL_KEYS + (_ENUM_KEY, _LEGACY_KEY))
    if unknown:
        allowed = _REQUIRED_KEYS + _OPTIONAL_KEYS + (_ENUM_KEY, _LEGACY_KEY)
        raise fail(f"unknown field(s): {', '.join(unknown)} (allowed: {', '.join(allowed)})")

    desc = body["description"]
    if not isinstance(desc, dict):
        raise fail("description must be a mapping with 'short' and 'long'")
    for key in ("short", "long"):
        if key not in desc:
            raise fail(f"missing required field: description.{key}")
        if not isinstance(desc[key], str) or not desc[key].strip():
            raise fail(f"description.{key} must be a non-empty string")
    extra = sorted(str(k) for k in desc if k not in ("short", "long"))
    if extra:
        raise fail(f"unknown field(s) in description: {', '.join(extra)}")

    type_name = body["type"]
    if not isinstance(type_name, str) or type_name.lower() not in _YAML_TYPES:
        raise fail(f"unknown type {type_name!r} (expected one of: {', '.join(_YAML_TYPES)})")
    ptype = _YAML_TYPES[type_name.lower()]

    numbers_: dict[str, int | float] = {}
    for key in ("default", "min", "max"):
        v = body[key]
        if not _is_number(v):
            raise fail(f"{key} must be a number, got {type(v).__name__} {v!r}"
                       + (" (YAML needs a dot in exponent floats, e.g. 1.0e-3)" if isinstance(v, str) else ""))
        if ptype is ParamType.INT32:
            if not isinstance(v, int):
                raise fail(f"int32 parameter needs an integer {key}, got {v!r}")
            if not _INT32_MIN <= v <= _INT32_MAX:
                raise fail(f"{key} {v} does not fit in int32")
        else:
            if not math.isfinite(v):
                raise fail(f"{key} must be finite, got {v!r}")
            try:
                v = round_float32(float(v))
            except OverflowError:
                raise fail(f"{key} {v!r} is outside the float32 range") from None
        numbers_[key] = v
    lo, hi, default = numbers_["min"], numbers_["max"], numbers_["default"]
    if lo > hi:
        raise fail(f"min {lo!r} is greater than max {hi!r}")
    if not lo <= default <= hi:
        raise fail(f"default {default!r} is outside [min, max] = [{lo!r}, {hi!r}]")

    unit = body["unit"]
    if not isinstance(unit, str):
        raise fail(f"unit must be a string (use \"\" for dimensionless), got {unit!r}")
    decimal = body["decimal"]
    if not isinstance(decimal, int) or isinstance(decimal, bool) or not 0 <= decimal <= 9:
        raise fail(f"decimal must be an integer in [0, 9], got {decimal!r}")
    increment = body["increment"]
    if not _is_number(increment) or not math.isfinite(increment) or increment <= 0:
        raise fail(f"increment must be a positive number, got {increment!r}")
    if ptype is ParamType.INT32 and not isinstance(increment, int):
        raise fail(f"int32 parameter needs an integer increment, got {increment!r}")

    enum: tuple[tuple[int, str], ...] = ()
    if _ENUM_KEY in body:
        raw = body[_ENUM_KEY]
        if ptype is not ParamType.INT32 or not isinstance(raw, dict) or not raw:
            raise fail("values must be a non-empty mapping of int32 value -> label (int32 params only)")
        for value, label in raw.items():
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise fail(f"values: {value!r} is not an integer in [{lo}, {hi}]")
            if not isinstance(label, str) or not label:
                raise fail(f"values: label of {value} must be a non-empty string")
        if default not in raw:
            raise fail(f"default {default} is not one of values {sorted(raw)}")
        enum = tuple(sorted(raw.items()))

    legacy: tuple[tuple[int, int], ...] = ()
    if _LEGACY_KEY in body:
        raw = body[_LEGACY_KEY]
        if not enum or not isinstance(raw, dict) or not raw:
            raise fail("legacy_values must be a non-empty mapping old -> new (enum params only)")
        for old, new in raw.items():
            if isinstance(old, bool) or not isinstance(old, int) or old in dict(enum) \
                    or new not in dict(enum):
                raise fail(f"legacy_values: {old!r} -> {new!r} must map a value that is no "
                           "longer allowed to an allowed one")
        legacy = tuple(sorted(raw.items()))

    flags = {}
    for key in _OPTIONAL_KEYS:
        v = body.get(key, False)
        if not isinstance(v, bool):
            raise fail(f"{key} must be true or false, got {v!r}")
        flags[key] = v

    return ParamDef(
        name=name, type=ptype, default=default, min=lo, max=hi, unit=unit,
        decimal=decimal, increment=increment,
        short_desc=" ".join(desc["short"].split()), long_desc=" ".join(desc["long"].split()),
        reboot_required=flags["reboot_required"], read_only=flags["read_only"],
        group=group, module=module, index=-1, values=enum, legacy_values=legacy,
    )


def _parse_file(file: Path) -> list[ParamDef]:
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParamDeclarationError(f"cannot read declaration file: {exc}", file) from exc
    try:
        doc = yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as exc:
        raise ParamDeclarationError(f"invalid YAML: {exc}", file) from exc
    if not isinstance(doc, dict):
        raise ParamDeclarationError("top level must be a mapping with module_name and parameters", file)
    unknown = sorted(str(k) for k in doc if k not in ("module_name", "parameters"))
    if unknown:
        raise ParamDeclarationError(f"unknown top-level field(s): {', '.join(unknown)}", file)
    module = doc.get("module_name")
    if not isinstance(module, str) or not _MODULE_RE.match(module):
        raise ParamDeclarationError(f"module_name must be a lower_snake_case string, got {module!r}", file)
    groups = doc.get("parameters")
    if not isinstance(groups, list) or not groups:
        raise ParamDeclarationError("parameters must be a non-empty list of {group, definitions}", file)
    defs: list[ParamDef] = []
    for i, entry in enumerate(groups):
        if not isinstance(entry, dict) or set(entry) != {"group", "definitions"}:
            raise ParamDeclarationError(
                f"parameters[{i}] must be a mapping with exactly 'group' and 'definitions'", file)
        group = entry["group"]
        if not isinstance(group, str) or not group.strip():
            raise ParamDeclarationError(f"parameters[{i}].group must be a non-empty string", file)
        definitions = entry["definitions"]
        if not isinstance(definitions, dict) or not definitions:
            raise ParamDeclarationError(f"parameters[{i}].definitions must be a non-empty mapping", file)
        for name, body in definitions.items():
            defs.append(_parse_definition(file, module, group.strip(), name, body))
    return defs


class ParamSchema:
    """The declared parameters, indexed by name in alphabetical order (as PX4).

    The index (``ParamDef.index``, ``by_index``) is the MAVLink
    ``param_index``; it is stable for a given set of declarations.
    """

    def __init__(self, definitions: Iterable[ParamDef], files: Iterable[PathLike] = ()):
        ordered = sorted(definitions, key=lambda d: d.name)
        for a, b in zip(ordered, ordered[1:]):
            if a.name == b.name:
                raise ParamDeclarationError("declared more than once", None, a.name)
        self._defs: tuple[ParamDef, ...] = tuple(
            dataclasses.replace(d, index=i) for i, d in enumerate(ordered))
        self._by_name: dict[str, ParamDef] = {d.name: d for d in self._defs}
        self.files: tuple[Path, ...] = tuple(Path(f) for f in files)

    @classmethod
    def load(cls, files: Iterable[PathLike] | None = None) -> ParamSchema:
        """Load and validate declarations (default: ``params.declaration_files()``).

        Raises :class:`ParamDeclarationError` naming the file and parameter.
        """
        if files is None:
            import params

            files = params.declaration_files()
            if not files:
                raise ParamDeclarationError(f"no *.yaml declarations found in {params.DECLARATION_DIR}")
        paths = [Path(f) for f in files]
        defs: list[ParamDef] = []
        origin: dict[str, Path] = {}
        for path in paths:
            for d in _parse_file(path):
                if d.name in origin:
                    raise ParamDeclarationError(
                        f"duplicate parameter name (already declared in {origin[d.name]})", path, d.name)
                origin[d.name] = path
                defs.append(d)
        return cls(defs, paths)

    def __len__(self) -> int:
        return len(self._defs)

    def __iter__(self) -> Iterator[ParamDef]:
        return iter(self._defs)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def __getitem__(self, name: str) -> ParamDef:
        try:
            return self._by_name[name]
        except (KeyError, TypeError):
            raise UnknownParamError(f"unknown parameter {name!r}", name) from None

    def by_index(self, index: int) -> ParamDef:
        """Definition at MAVLink ``param_index`` (no negative indexing)."""
        if isinstance(index, bool) or not isinstance(index, numbers.Integral) or not 0 <= index < len(self._defs):
            raise UnknownParamError(
                f"no parameter at index {index!r} (valid: 0..{len(self._defs) - 1})", None, index)
        return self._defs[int(index)]

    def names(self) -> tuple[str, ...]:
        return tuple(d.name for d in self._defs)

    def groups(self) -> dict[str, tuple[ParamDef, ...]]:
        """Definitions by group (groups sorted by name, params by index)."""
        out: dict[str, list[ParamDef]] = {}
        for d in self._defs:
            out.setdefault(d.group, []).append(d)
        return {g: tuple(out[g]) for g in sorted(out)}

    def defaults(self) -> dict[str, int | float]:
        return {d.name: d.default for d in self._defs}


# ---------------------------------------------------------------------------
# Value validation
# ---------------------------------------------------------------------------

def _check_param_type(defn: ParamDef, param_type: Any) -> None:
    if param_type is None:
        return
    if (isinstance(param_type, bool) or not isinstance(param_type, numbers.Integral)
            or int(param_type) != int(defn.type)):
        got = param_type
        if isinstance(param_type, numbers.Integral) and not isinstance(param_type, bool):
            try:
                got = ParamType(int(param_type)).name
            except ValueError:
                got = f"MAV_PARAM_TYPE {int(param_type)}"
        raise ParamTypeError(
            f"{defn.name} is {defn.type.name} (MAV_PARAM_TYPE {int(defn.type)}), got type {got}",
            defn.name, param_type)


def _coerce(defn: ParamDef, value: Any, param_type: Any = None) -> int | float:
    """Validate ``value`` for ``defn``; return it as it would be stored.

    Does not check read-only (the store does that first).
    """
    _check_param_type(defn, param_type)
    name = defn.name
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParamTypeError(
            f"{name} needs a number ({defn.type.name}), got {type(value).__name__} {value!r}", name, value)

    if defn.type is ParamType.FLOAT:
        try:
            x = float(value)
        except OverflowError:
            raise ParamRangeError(
                f"{name}: value {value!r} is outside [{_fmt_float(defn.min)}, {_fmt_float(defn.max)}]",
                name, value) from None
        if not math.isfinite(x):
            raise ParamRangeError(f"{name}: value {x!r} is not a finite number", name, value)
        try:
            x32 = round_float32(x)
        except OverflowError:
            raise ParamRangeError(
                f"{name}: value {x!r} is outside the float32 range (and [{_fmt_float(defn.min)}, "
                f"{_fmt_float(defn.max)}])", name, value) from None
        if not defn.min <= x32 <= defn.max:
            shown = repr(x) if x32 == x else f"{x!r} (float32 {x32!r})"
            raise ParamRangeError(
                f"{name}: value {shown} is outside [{_fmt_float(defn.min)}, {_fmt_float(defn.max)}]",
                name, value)
        return x32 + 0.0  # turns -0.0 into 0.0

    # INT32
    if isinstance(value, numbers.Integral):
        i = int(value)
    else:
        if param_type is not None:
            raise ParamTypeError(
                f"{name} is INT32 but got non-integer {type(value).__name__} {value!r}", name, value)
        x = float(value)
        if not math.isfinite(x):
            raise ParamRangeError(f"{name}: value {x!r} is not a finite number", name, value)
        if not x.is_integer():
            raise ParamTypeError(f"{name} is INT32 but got non-integral value {value!r}", name, value)
        i = int(x)
    if not defn.min <= i <= defn.max:
        raise ParamRangeError(f"{name}: value {i} is outside [{defn.min}, {defn.max}]", name, value)
    if defn.values and i not in dict(defn.values):
        allowed = ", ".join(f"{v} ({label})" for v, label in defn.values)
        raise ParamRangeError(f"{name}: value {i} is not one of {allowed}", name, value)
    return i


# ---------------------------------------------------------------------------
# Store
# ---------------------------------------------------------------------------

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
                    v: int | float | None = _coerce(defn, value)
                except ParamError:
                    v = None
                if v != defn.default:
                    raise ReadOnlyParamError(
                        f"{name} is read-only (fixed at {defn.format_value(defn.default)})", name, value)
                continue
            self._values[name] = _coerce(defn, value)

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
        return _coerce(defn, value, param_type)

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
# MAVLink value encoding
# ---------------------------------------------------------------------------

def _as_defn(defn_or_name: ParamDef) -> ParamDef:
    if not isinstance(defn_or_name, ParamDef):
        raise TypeError(f"expected a ParamDef, got {type(defn_or_name).__name__}")
    return defn_or_name


def encode_mavlink_bytes(defn: ParamDef, value: Any) -> bytes:
    """The 4 little-endian bytes of the ``param_value`` field.

    FLOAT: the float32. INT32: the int32 itself (bytewise, as PX4 does).
    Exact for every int32, including bit patterns that are signalling NaNs.
    """
    defn = _as_defn(defn)
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParamTypeError(f"{defn.name}: cannot encode {type(value).__name__} {value!r}", defn.name, value)
    if defn.type is ParamType.INT32:
        if not isinstance(value, numbers.Integral):
            if not (isinstance(value, float) and value.is_integer()):
                raise ParamTypeError(f"{defn.name} is INT32, cannot encode {value!r}", defn.name, value)
        i = int(value)
        if not _INT32_MIN <= i <= _INT32_MAX:
            raise ParamRangeError(f"{defn.name}: {i} does not fit in int32", defn.name, value)
        return struct.pack("<i", i)
    try:
        return _float_to_f32_bytes(float(value))
    except OverflowError:
        raise ParamRangeError(f"{defn.name}: {value!r} is outside the float32 range", defn.name, value) from None


def encode_mavlink_value(defn: ParamDef, value: Any) -> float:
    """``param_value`` for PARAM_VALUE / PARAM_SET.

    FLOAT: the value (float32-rounded). INT32: the int32's 4 little-endian
    bytes reinterpreted as a float32 (PX4's bytewise encoding); often a
    denormal or a NaN, so compare the bytes, never the float.

    Caveat: when pymavlink packs or unpacks a float32 it goes through a C
    conversion that quietens signalling NaNs, so INT32 values whose bytes are
    a signalling NaN (-8388607..-4194305 and 2139095041..2143289343) reach
    the wire intact only if the MAVLink layer writes
    :func:`encode_mavlink_bytes` into the payload itself.
    """
    return _f32_bytes_to_float(encode_mavlink_bytes(defn, value))


def decode_mavlink_value(defn: ParamDef, wire_float: Any, wire_type: Any) -> int | float:
    """Inverse of :func:`encode_mavlink_value`.

    ``wire_float`` is the received ``param_value``: a float, or its raw 4
    bytes, which stay exact even for signalling-NaN patterns.
    ``param_value`` is the first payload field of PARAM_SET and PARAM_VALUE,
    so for a pymavlink MAVLink 2 message the raw bytes are
    ``msg.get_msgbuf()[10:14]``. Note that pymavlink's ``get_payload()``
    starts 4 bytes early for MAVLink 2. ``wire_type`` must equal the declared
    type, otherwise :class:`ParamTypeError`. The result is not range-checked;
    pass it to :meth:`ParamStore.set`.
    """
    defn = _as_defn(defn)
    if wire_type is None:
        raise ParamTypeError(f"{defn.name}: wire type missing", defn.name, wire_float)
    _check_param_type(defn, wire_type)
    if isinstance(wire_float, (bytes, bytearray, memoryview)):
        raw = bytes(wire_float)
        if len(raw) != 4:
            raise ValueError(f"{defn.name}: param_value must be 4 bytes, got {len(raw)}")
    elif isinstance(wire_float, bool) or not isinstance(wire_float, numbers.Real):
        raise ParamTypeError(
            f"{defn.name}: param_value must be a float or 4 bytes, got {type(wire_float).__name__}",
            defn.name, wire_float)
    else:
        try:
            raw = _float_to_f32_bytes(float(wire_float))
        except OverflowError:
            raise ParamRangeError(
                f"{defn.name}: param_value {wire_float!r} is not a float32", defn.name, wire_float) from None
    if defn.type is ParamType.INT32:
        return struct.unpack("<i", raw)[0]
    return _f32_bytes_to_float(raw)


# ---------------------------------------------------------------------------
# QGroundControl .params files
# ---------------------------------------------------------------------------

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


def parse_qgc_entries(path_or_file: PathLike | IO[str] | IO[bytes]) -> list[QgcEntry]:
    """Read a ``.params`` file without a schema; every line is checked for form only.

    Raises :class:`ParamFileError` listing every bad line (wrong field count, ids outside
    0..255, a bad name, a type that is not a MAV_PARAM_TYPE this format carries, a value
    that is not of that type, a name listed twice). Whether the names exist and the values
    are in range is for the vehicle (or :func:`import_qgc`) to say.
    """
    text, source = _read_text(path_or_file)
    entries: list[QgcEntry] = []
    problems: list[ImportProblem] = []
    seen: dict[str, int] = {}
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        try:
            if len(fields) != 5:
                raise ValueError(f"expected 5 fields (Vehicle-Id Component-Id Name Value Type), "
                                 f"got {len(fields)}")
            sys_text, comp_text, name, value_text, type_text = fields
            for label, field_text in (("Vehicle-Id", sys_text), ("Component-Id", comp_text)):
                if not field_text.isdigit() or not 0 <= int(field_text) <= 255:
                    raise ValueError(f"{label} {field_text!r} is not an integer in 0..255")
            if len(name) > NAME_MAX_LEN:
                raise ValueError(f"name {name!r} is longer than {NAME_MAX_LEN} characters")
            if not type_text.isdigit() or int(type_text) not in _QGC_INT_TYPES | _QGC_FLOAT_TYPES:
                raise ValueError(f"Type {type_text!r} is not a MAV_PARAM_TYPE")
            param_type = int(type_text)
            if param_type in _QGC_INT_TYPES:
                try:
                    value: int | float = int(value_text)
                except ValueError:
                    raise ValueError(f"{name} has integer type {param_type} but value "
                                     f"{value_text!r} is not an integer") from None
            else:
                try:
                    value = float(value_text)
                except ValueError:
                    raise ValueError(f"{name} is a float but value {value_text!r} is not a number") from None
            if name in seen:
                raise ValueError(f"{name} already set on line {seen[name]}")
            seen[name] = lineno
            entries.append(QgcEntry(int(sys_text), int(comp_text), name, value, param_type, lineno))
        except ValueError as exc:
            problems.append(ImportProblem(lineno, raw, str(exc)))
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


def _parse_qgc_line(store: ParamStore, line: str) -> tuple[str, int | float, bool]:
    """Parse and validate one data line -> (name, value, settable).

    ``settable`` is False for a read-only parameter already at the file's
    value (accepted, nothing to set). Raises ParamError / ValueError.
    """
    fields = line.split()
    if len(fields) != 5:
        raise ValueError(f"expected 5 fields (Vehicle-Id Component-Id Name Value Type), got {len(fields)}")
    sys_text, comp_text, name, value_text, type_text = fields
    for label, text in (("Vehicle-Id", sys_text), ("Component-Id", comp_text)):
        if not text.isdigit() or not 0 <= int(text) <= 255:
            raise ValueError(f"{label} {text!r} is not an integer in 0..255")
    try:
        wire_type = int(type_text)
    except ValueError:
        raise ValueError(f"Type {type_text!r} is not an integer MAV_PARAM_TYPE") from None
    defn = store.schema[name]  # UnknownParamError
    _check_param_type(defn, wire_type)
    if defn.type is ParamType.INT32:
        try:
            value: int | float = int(value_text)
        except ValueError:
            raise ParamTypeError(f"{name} is INT32 but value {value_text!r} is not an integer",
                                 name, value_text) from None
        value = dict(defn.legacy_values).get(value, value)
    else:
        try:
            value = float(value_text)
        except ValueError:
            raise ParamTypeError(f"{name} is FLOAT but value {value_text!r} is not a number",
                                 name, value_text) from None
    if defn.read_only:
        try:
            coerced: int | float | None = _coerce(defn, value, wire_type)
        except ParamError:
            coerced = None
        if coerced is not None and coerced == store.get(name):
            return name, coerced, False  # already in effect: accepted, nothing to set
    return name, store.validate(name, value, wire_type), True  # read-only -> ReadOnlyParamError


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
    text, source = _read_text(path_or_file)
    with store._lock:  # validate and apply against the same state
        accepted: list[tuple[str, int | float, bool]] = []
        problems: list[ImportProblem] = []
        seen: dict[str, int] = {}
        for lineno, raw in enumerate(text.splitlines(), start=1):
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            try:
                name, value, settable = _parse_qgc_line(store, line)
                if name in seen:
                    raise ValueError(f"{name} already set on line {seen[name]}")
                seen[name] = lineno
                accepted.append((name, value, settable))
            except (ParamError, ValueError) as exc:
                problems.append(ImportProblem(lineno, raw, str(exc), exc if isinstance(exc, ParamError) else None))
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


# ---------------------------------------------------------------------------
# Persistence
# ---------------------------------------------------------------------------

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


def save_atomic(store: ParamStore, path: PathLike, system_id: int = 1, component_id: int = 1) -> None:
    """Persist every parameter (a complete snapshot) to ``path``, atomically.

    The snapshot is written to a temporary file in the same folder, flushed
    and fsynced, renamed over ``path`` with ``os.replace`` and the folder is
    fsynced. If the process or machine dies at any point, ``path`` holds
    either the complete old file or the complete new one. An interrupted
    save leaves the old file intact (and this function removes its temp
    file if it is still running).
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    text = format_qgc(store, system_id, component_id)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        try:
            os.fchmod(fd, 0o644)
        except (AttributeError, OSError):  # pragma: no cover - non-POSIX
            pass
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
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


def discard_interrupted_saves(path: PathLike) -> int:
    """Remove the temporary files of interrupted :func:`save_atomic` calls for ``path``.

    A process killed mid-save (SIGKILL, power loss) cannot remove its own temp file; ``path``
    itself is intact either way. Call at start-up, before anything saves. Returns how many
    were removed.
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


def load_file(store: ParamStore, path: PathLike) -> ImportReport:
    """Load a file written by :func:`save_atomic` (strict :func:`import_qgc`).

    Raises FileNotFoundError if there is no file yet (keep the defaults) and
    :class:`ParamFileError` if any line is bad (nothing is applied).
    """
    return import_qgc(store, path, strict=True)
