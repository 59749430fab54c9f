"""Param declarations: types, the error model, loading ``params/*.yaml``, value checks.

Every parameter is declared once, in ``params/*.yaml`` (PX4 ``module.yaml`` layout).
:class:`ParamSchema` loads and checks those declarations loudly (a bad declaration raises
:class:`ParamDeclarationError` naming the file and the parameter). :func:`coerce_value`
checks a value against one :class:`ParamDef` and returns it as it would be stored.

A rejected value raises a :class:`ParamError` subclass whose ``mav_error`` is the
``MAV_PARAM_ERROR`` to send back:

=========================  ============================  ==================
condition                  exception                     mav_error
=========================  ============================  ==================
unknown name               :class:`UnknownParamError`    DOES_NOT_EXIST
NaN, Inf, outside min/max  :class:`ParamRangeError`      VALUE_OUT_OF_RANGE
wrong type                 :class:`ParamTypeError`       TYPE_MISMATCH
read-only parameter        :class:`ReadOnlyParamError`   READ_ONLY
=========================  ============================  ==================

FLOAT values are rounded to float32 before they are range-checked, so the value echoed
in PARAM_VALUE is the value in effect.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import numbers
import os
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Union

import yaml
from pymavlink.dialects.v20 import common as _mav

from params.float32 import round_float32, shortest_text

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
    "check_param_type",
    "coerce_value",
    "NAME_MAX_LEN",
    "NAME_RE",
]

PathLike = Union[str, "os.PathLike[str]"]

#: MAVLink ``param_id`` is char[16]; a name of exactly 16 chars has no NUL.
NAME_MAX_LEN = 16
NAME_RE = re.compile(r"^[A-Z][A-Z0-9_]*$")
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
        return shortest_text(float(value))


class _UniqueKeyLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """SafeLoader that refuses duplicate mapping keys (PyYAML keeps the last). On libyaml's
    parser where PyYAML has it (its wheels do): 7x faster than the pure-Python one, and every
    process and most tests load all the declarations."""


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
    if not NAME_RE.match(name):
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
# Value validation
# ---------------------------------------------------------------------------

def check_param_type(defn: ParamDef, param_type: Any) -> None:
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


def coerce_value(defn: ParamDef, value: Any, param_type: Any = None) -> int | float:
    """Validate ``value`` for ``defn``; return it as it would be stored.

    Does not check read-only (the store does that first).
    """
    check_param_type(defn, param_type)
    name = defn.name
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParamTypeError(
            f"{name} needs a number ({defn.type.name}), got {type(value).__name__} {value!r}", name, value)

    if defn.type is ParamType.FLOAT:
        try:
            x = float(value)
        except OverflowError:
            raise ParamRangeError(
                f"{name}: value {value!r} is outside [{shortest_text(defn.min)}, {shortest_text(defn.max)}]",
                name, value) from None
        if not math.isfinite(x):
            raise ParamRangeError(f"{name}: value {x!r} is not a finite number", name, value)
        try:
            x32 = round_float32(x)
        except OverflowError:
            raise ParamRangeError(
                f"{name}: value {x!r} is outside the float32 range (and [{shortest_text(defn.min)}, "
                f"{shortest_text(defn.max)}])", name, value) from None
        if not defn.min <= x32 <= defn.max:
            shown = repr(x) if x32 == x else f"{x!r} (float32 {x32!r})"
            raise ParamRangeError(
                f"{name}: value {shown} is outside [{shortest_text(defn.min)}, {shortest_text(defn.max)}]",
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


