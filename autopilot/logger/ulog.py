"""ULog, PX4's log format, encoded by hand: records in, bytes out. Pure (no file, no clock).

The format (https://docs.px4.io/main/en/dev_log/ulog_file_format.html), little-endian and
packed: a 16-byte file header (magic, version 1, the start time in µs), then messages, each
a 3-byte header (``uint16`` size of the payload, ``uint8`` type) and its payload:

* definitions: ``B`` flag bits (the first message), ``F`` formats, ``I`` info, ``P`` the
  params as they are at the start, ``Q`` their declared defaults;
* data: ``A`` a subscription (a ``msg_id`` for a format), ``D`` one sample of a subscription,
  ``L`` a logged text, ``P`` a param changed in flight, ``S`` a sync marker.

A format's first field is its ``uint64_t timestamp`` (µs); the vehicle writes simulated
time there, never the wall clock (:mod:`autopilot.logger.flight_log`). pyulog, Flight Review
and PlotJuggler read the result (tests/unit/test_ulog.py holds the encoder to pyulog).
"""

from __future__ import annotations

import re
import struct
from collections.abc import Callable, Sequence
from functools import partial

MAGIC = b"ULog\x01\x12\x35"
FILE_VERSION = 1
SYNC_MAGIC = bytes((0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12))
#: compat_flags[0] bit 0: the log holds ``Q`` (param default) messages
COMPAT_DEFAULT_PARAMETERS = 0x01
#: ``Q`` default_types bits: the system default, the current setup's default
DEFAULT_SYSTEM, DEFAULT_CURRENT_SETUP = 0x01, 0x02
MAX_TEXT_BYTES = 1024          # a logged text longer than this is cut (PX4 cuts at 127)

#: ULog's C types and their :mod:`struct` codes
TYPE_CODES = {"int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i",
              "uint32_t": "I", "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d",
              "bool": "?", "char": "c"}

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_FIELD_TYPE = re.compile(r"([a-z0-9_]+)(?:\[([1-9][0-9]*)\])?\Z")
_MESSAGE_HEADER = struct.Struct("<HB")
_U64 = struct.Struct("<Q")


class UlogFormatError(ValueError):
    """A name, type or value ULog cannot carry."""


def _message(kind: str, payload: bytes) -> bytes:
    if len(payload) > 0xFFFF:
        raise UlogFormatError(f"a {kind!r} message of {len(payload)} bytes (at most 65535)")
    return _MESSAGE_HEADER.pack(len(payload), ord(kind)) + payload


def _checked_name(name: str, what: str) -> str:
    if not _NAME.match(name):
        raise UlogFormatError(f"{what} {name!r} is not a C identifier")
    return name


def file_header(start_us: int) -> bytes:
    """The 16-byte file header: magic, version, the log's start time (µs)."""
    return MAGIC + bytes((FILE_VERSION,)) + _U64.pack(start_us)


def flag_bits(compat: int = 0, incompat: int = 0) -> bytes:
    """The ``B`` message (the first after the header): flags byte 0, no appended data."""
    return _message("B", bytes((compat,)) + bytes(7) + bytes((incompat,)) + bytes(7) + bytes(24))


class Topic:
    """One message format (``F``) and the packer of its samples (``D``).

    ``fields`` are ``(type, name)`` pairs in wire order, ``type`` a ULog C type, optionally an
    array (``"float[4]"``); the first is ``("uint64_t", "timestamp")``. A sample's values are
    passed flat, arrays spelled out, in field order.
    """

    __slots__ = ("name", "fields", "codes", "size", "value_count")

    def __init__(self, name: str, fields: Sequence[tuple[str, str]]):
        self.name = _checked_name(name, "topic")
        if not fields or tuple(fields[0]) != ("uint64_t", "timestamp"):
            raise UlogFormatError(f"{name}: the first field must be uint64_t timestamp")
        codes = []
        seen = set()
        for type_text, field in fields:
            _checked_name(field, f"{name} field")
            if field in seen:
                raise UlogFormatError(f"{name}: field {field!r} twice")
            seen.add(field)
            match = _FIELD_TYPE.match(type_text)
            if match is None or match.group(1) not in TYPE_CODES:
                raise UlogFormatError(f"{name}.{field}: unknown type {type_text!r}")
            count = int(match.group(2) or 1)
            codes.append(f"{count}{TYPE_CODES[match.group(1)]}" if count > 1 else
                         TYPE_CODES[match.group(1)])
        self.fields = tuple((str(t), str(f)) for t, f in fields)
        self.codes = "".join(codes)
        self.size = struct.calcsize("<" + self.codes)
        self.value_count = len(struct.unpack("<" + self.codes, bytes(self.size)))

    def format_message(self) -> bytes:
        """``F``: ``name:type field;type field;...``."""
        text = self.name + ":" + "".join(f"{t} {f};" for t, f in self.fields)
        return _message("F", text.encode("ascii"))

    def subscription(self, msg_id: int, multi_id: int = 0) -> bytes:
        """``A``: samples tagged ``msg_id`` are this topic's (instance ``multi_id``)."""
        return _message("A", struct.pack("<BH", multi_id, msg_id) + self.name.encode("ascii"))

    def packer(self, msg_id: int) -> Callable[..., bytes]:
        """``pack(timestamp_us, *values) -> bytes``: one whole ``D`` message of this topic
        (one :meth:`struct.Struct.pack` call: it runs at the log's sample rates)."""
        layout = struct.Struct("<HBH" + self.codes)
        return partial(layout.pack, 2 + self.size, ord("D"), msg_id)


def _key_value(type_name: str, key: str, value) -> bytes:
    """The ``type key`` text and the value bytes shared by ``I``, ``P`` and ``Q``."""
    if type_name.startswith("char["):
        data = value
    else:
        try:
            data = struct.pack("<" + TYPE_CODES[type_name], value)
        except (KeyError, struct.error) as exc:
            raise UlogFormatError(f"{key}: {value!r} is no {type_name}") from exc
    key_text = f"{type_name} {_checked_name(key, 'key')}".encode("ascii")
    if len(key_text) > 255:
        raise UlogFormatError(f"key {key!r} is too long")
    return bytes((len(key_text),)) + key_text + data


def info_message(key: str, value: str | int | float, type_name: str | None = None) -> bytes:
    """``I``: a string (``char[len]``, UTF-8) or a number of the given C type."""
    if isinstance(value, str):
        data = value.encode("utf-8")
        return _message("I", _key_value(f"char[{len(data)}]", key, data))
    if type_name is None or type_name == "char":
        raise UlogFormatError(f"info {key}: a number needs its C type")
    return _message("I", _key_value(type_name, key, value))


def _param_type(value: int | float) -> str:
    # ULog params are PX4's: INT32 or FLOAT (bool is an int here, as in Python)
    return "int32_t" if isinstance(value, int) else "float"


def parameter_message(name: str, value: int | float) -> bytes:
    """``P``: a param's value (``int32_t`` for an int, ``float`` otherwise). In the
    definitions it is the value at the start; in the data, a change at the last sample's
    time."""
    return _message("P", _key_value(_param_type(value), name, value))


def parameter_default_message(name: str, value: int | float,
                              default_types: int = DEFAULT_SYSTEM) -> bytes:
    """``Q``: a param's default (``default_types``: :data:`DEFAULT_SYSTEM` and/or
    :data:`DEFAULT_CURRENT_SETUP`)."""
    return _message("Q", bytes((default_types,)) + _key_value(_param_type(value), name, value))


def logging_message(severity: int, timestamp_us: int, text: str) -> bytes:
    """``L``: a text at ``timestamp_us`` with its MAV_SEVERITY / syslog level 0..7 (ULog
    stores the level as the ASCII digit, ``'0'`` EMERGENCY to ``'7'`` DEBUG)."""
    level = ord("0") + min(max(int(severity), 0), 7)
    # cut at a character boundary
    data = text.encode("utf-8", "replace")[:MAX_TEXT_BYTES].decode("utf-8", "ignore").encode()
    return _message("L", struct.pack("<BQ", level, timestamp_us) + data)


def sync_message() -> bytes:
    """``S``: the sync marker a reader re-synchronises on after a damaged stretch."""
    return _message("S", SYNC_MAGIC)
