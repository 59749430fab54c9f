"""The MAVLink param value codec: ``param_value`` of PARAM_SET / PARAM_VALUE, both ways.

One codec for both ends of the link: the vehicle (:mod:`autopilot.mavlink.gcs_link`,
which knows each param's :class:`~params.schema.ParamDef`) and the ground station
(:mod:`autopilot.gcs.client`, which knows only the MAV_PARAM_TYPE the vehicle sent).

``param_value`` is a float32 field. FLOAT params are the float32 itself; integer params
travel bytewise, as PX4 does (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``): the
integer's little-endian bytes, zero-padded to four, reinterpreted as the float32. Such a
float is often a denormal or a NaN, so compare the bytes, never the float. Every value
is exact, including the int32 bit patterns that are float32 signalling NaNs
(-8388607..-4194305 and 2139095041..2143289343), as long as the bytes are handled: plain
pymavlink packing goes through a C float conversion that quietens signalling NaNs, which
is why :class:`ParamSetExact` writes the bytes itself and :func:`raw_param_value` reads
them from the received frame.

Errors are the store's: :class:`~params.schema.ParamTypeError` for a value that is not of
the type (or a type this codec does not carry), :class:`~params.schema.ParamRangeError`
for one that does not fit it.
"""

from __future__ import annotations

import numbers
import struct
from typing import Any

from pymavlink.dialects.v20 import common as _mav

from params.float32 import f32_bytes_to_float, float_to_f32_bytes, shortest_text
from params.schema import ParamDef, ParamRangeError, ParamTypeError, check_param_type

__all__ = [
    "INT_FORMATS",
    "FLOAT_TYPES",
    "coerce_wire_value",
    "pack_param_value",
    "unpack_param_value",
    "raw_param_value",
    "format_param_value",
    "ParamSetExact",
    "encode_mavlink_bytes",
    "encode_mavlink_value",
    "decode_mavlink_value",
]

#: MAV_PARAM_TYPE -> struct format of the integer types carried bytewise
INT_FORMATS: dict[int, str] = {
    _mav.MAV_PARAM_TYPE_UINT8: "<B", _mav.MAV_PARAM_TYPE_INT8: "<b",
    _mav.MAV_PARAM_TYPE_UINT16: "<H", _mav.MAV_PARAM_TYPE_INT16: "<h",
    _mav.MAV_PARAM_TYPE_UINT32: "<I", _mav.MAV_PARAM_TYPE_INT32: "<i",
}
#: MAV_PARAM_TYPE values that are floats (only REAL32 fits ``param_value``)
FLOAT_TYPES = frozenset((_mav.MAV_PARAM_TYPE_REAL32, _mav.MAV_PARAM_TYPE_REAL64))


def coerce_wire_value(value: Any, param_type: int, name: str = "value") -> int | float:
    """A number (or its text, as a user types it) as a value of MAV_PARAM_TYPE ``param_type``.

    Integer types take integers, integral floats and integer text (``"3"``, ``"0x10"``,
    ``"3.0"``); REAL32 takes any real number or number text (``"nan"`` included).
    Raises :class:`ParamTypeError` if ``value`` is not one, :class:`ParamRangeError` if a
    number is too large to be a float.
    """
    if isinstance(value, bool):
        raise ParamTypeError(f"{name}: {value!r} is not a number", name, value)
    if param_type in INT_FORMATS:
        if isinstance(value, str):
            text = value.strip()
            try:
                value = int(text, 0)
            except ValueError:
                try:
                    value = float(text)
                except ValueError:
                    raise ParamTypeError(f"{name} is an integer parameter; {text!r} is not an integer",
                                         name, value) from None
        if isinstance(value, numbers.Integral):
            return int(value)
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, numbers.Real):
            raise ParamTypeError(f"{name} is an integer parameter; {value!r} is not an integer",
                                 name, value)
        raise ParamTypeError(f"{name}: {value!r} is not an integer", name, value)
    if param_type == _mav.MAV_PARAM_TYPE_REAL32:
        if not isinstance(value, (str, numbers.Real)):
            raise ParamTypeError(f"{name} is a float parameter; {value!r} is not a number", name, value)
        try:
            return float(value.strip() if isinstance(value, str) else value)
        except ValueError:
            raise ParamTypeError(f"{name} is a float parameter; {value!r} is not a number",
                                 name, value) from None
        except OverflowError:
            raise ParamRangeError(f"{name}: {value!r} is outside the float32 range", name, value) from None
    raise ParamTypeError(f"{name}: MAV_PARAM_TYPE {param_type} is not supported", name, value)


def pack_param_value(value: Any, param_type: int, name: str = "value") -> bytes:
    """The 4 bytes of ``param_value`` for ``value`` (see :func:`coerce_wire_value`)."""
    value = coerce_wire_value(value, param_type, name)
    if param_type in INT_FORMATS:
        try:
            return struct.pack(INT_FORMATS[param_type], value).ljust(4, b"\0")
        except struct.error:
            raise ParamRangeError(f"{name}: {value} does not fit MAV_PARAM_TYPE {param_type}",
                                  name, value) from None
    try:
        return float_to_f32_bytes(value)
    except OverflowError:
        raise ParamRangeError(f"{name}: {value!r} is outside the float32 range", name, value) from None


def unpack_param_value(raw: bytes, param_type: int) -> int | float:
    """Inverse of :func:`pack_param_value`; any type that is not an integer reads as float32."""
    if param_type in INT_FORMATS:
        fmt = INT_FORMATS[param_type]
        return struct.unpack(fmt, raw[:struct.calcsize(fmt)])[0]
    return f32_bytes_to_float(raw)


def raw_param_value(msg) -> bytes:
    """``param_value``'s 4 bytes as received (PARAM_VALUE / PARAM_SET: the first field),
    exact even for INT32 bit patterns that are float NaNs."""
    buf = bytes(msg.get_msgbuf())
    offset = 10 if buf[0] == _mav.PROTOCOL_MARKER_V2 else 6
    return buf[offset:offset + 4].ljust(4, b"\0")


def format_param_value(value, param_type: int | None = None) -> str:
    """Integers as integers, floats as the shortest text that reads back as the same float32."""
    if value is None:
        return "?"
    if param_type is not None and param_type not in FLOAT_TYPES:
        return str(int(value))
    x = float(value)
    if param_type == _mav.MAV_PARAM_TYPE_REAL64:
        return repr(x)
    return shortest_text(x)


class ParamSetExact(_mav.MAVLink_param_set_message):
    """PARAM_SET whose ``param_value`` bytes are written as given: pymavlink's float packing
    would quieten the INT32 bit patterns that happen to be signalling NaNs."""

    def __init__(self, raw: bytes, target_system: int, target_component: int, name: bytes,
                 param_type: int):
        super().__init__(target_system, target_component, name, struct.unpack("<f", raw)[0],
                         param_type)
        self._raw_value = raw

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        payload = self._raw_value + struct.pack("<BB16sB", self.target_system,
                                                self.target_component, self._param_id_raw,
                                                self.param_type)
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


# ---------------------------------------------------------------------------
# With a declaration (the vehicle's side)
# ---------------------------------------------------------------------------

def _as_defn(defn: ParamDef) -> ParamDef:
    if not isinstance(defn, ParamDef):
        raise TypeError(f"expected a ParamDef, got {type(defn).__name__}")
    return defn


def encode_mavlink_bytes(defn: ParamDef, value: Any) -> bytes:
    """The 4 little-endian bytes of the ``param_value`` field for a value of ``defn``.

    FLOAT: the float32. INT32: the int32 itself (bytewise, as PX4 does).
    Exact for every int32, including bit patterns that are signalling NaNs.
    """
    defn = _as_defn(defn)
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParamTypeError(f"{defn.name}: cannot encode {type(value).__name__} {value!r}", defn.name, value)
    return pack_param_value(value, int(defn.type), defn.name)


def encode_mavlink_value(defn: ParamDef, value: Any) -> float:
    """``param_value`` for PARAM_VALUE / PARAM_SET, as the float pymavlink packs.

    FLOAT: the value (float32-rounded). INT32: the int32's 4 little-endian bytes
    reinterpreted as a float32 (PX4's bytewise encoding). INT32 values whose bytes are a
    signalling NaN reach the wire intact only if the MAVLink layer writes
    :func:`encode_mavlink_bytes` into the payload itself (see :class:`ParamSetExact`).
    """
    return f32_bytes_to_float(encode_mavlink_bytes(defn, value))


def decode_mavlink_value(defn: ParamDef, wire_float: Any, wire_type: Any) -> int | float:
    """Inverse of :func:`encode_mavlink_value`.

    ``wire_float`` is the received ``param_value``: a float, or its raw 4 bytes
    (:func:`raw_param_value`), which stay exact even for signalling-NaN patterns.
    ``wire_type`` must equal the declared type, otherwise :class:`ParamTypeError`. The
    result is not range-checked; pass it to :meth:`~params.store.ParamStore.set`.
    """
    defn = _as_defn(defn)
    if wire_type is None:
        raise ParamTypeError(f"{defn.name}: wire type missing", defn.name, wire_float)
    check_param_type(defn, wire_type)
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
            raw = float_to_f32_bytes(float(wire_float))
        except OverflowError:
            raise ParamRangeError(
                f"{defn.name}: param_value {wire_float!r} is not a float32", defn.name, wire_float) from None
    return unpack_param_value(raw, int(defn.type))
