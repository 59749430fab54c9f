"""Fast MAVLink 2 codec for the three hot sim-link messages.

Every simulated 1 ms lockstep step the simulator sends ONE UDP datagram holding two
MAVLink 2 frames, ``HIL_STATE_QUATERNION`` (id 115) followed by ``HIL_SENSOR``
(id 107), and the autopilot answers with one ``HIL_ACTUATOR_CONTROLS`` (id 93) frame.
pymavlink's generic ``pack()`` / ``parse_buffer()`` spends most of its time in
per-message object construction, header objects, generic field re-ordering and
buffer management, which makes the codec a large share of every lockstep step.
This module is a specialised replacement for exactly those three messages that is
proven byte-identical to pymavlink by ``tests/unit/test_wire.py``; measure the
speed-up with ``tools/bench_codec.py``.

* ``Mavlink2Encoder`` -> ``bytes`` frames; ``encode_sim_datagram`` builds the
  two-frame sim datagram in one call.
* ``FrameParser.parse(datagram)`` -> ``list[ParsedFrame]``.

Implementation notes:

* Payloads are packed/unpacked with precompiled :class:`struct.Struct` objects
  whose formats are the MAVLink wire order (fields sorted by type size, extension
  fields last), i.e. the same formats as pymavlink's ``unpacker`` attributes.
* The checksum is CRC-16/MCRF4XX (X.25) via ``fastcrc.crc16.mcrf4xx`` -- the same
  function pymavlink uses when fastcrc is installed -- over ``header[1:] + payload``
  followed by the message's ``CRC_EXTRA`` byte.  The CRC of the 9 header bytes is
  cached per ``(payload length, sequence)``; the final CRC_EXTRA byte is folded in
  with one table lookup instead of a second CRC call.
* MAVLink 2 trailing-zero payload truncation is done exactly like pymavlink
  (``while plen > 1 and payload[plen-1] == 0: plen -= 1`` -- at least one byte is
  always sent).  On receive, truncated payloads are zero-extended to the full
  struct size before unpacking; longer-than-known payloads are cut, like pymavlink.
* Each :class:`Mavlink2Encoder` owns an 8-bit sequence counter shared by all its
  ``encode_*`` methods (like pymavlink's ``MAVLink.seq``), wrapping at 256.

Receive side (:class:`FrameParser`):

* A datagram is scanned for start markers 0xFD (MAVLink 2) and 0xFE (MAVLink 1).
  A MAVLink 2 candidate needs 10 header bytes + ``len`` payload bytes + 2 CRC bytes
  (+13 signature bytes if ``incompat_flags & 0x01``).
* Candidates with incompat flags other than 0x01, with a length running past the
  end of the datagram, with a message id for which no CRC_EXTRA is known (the hot
  ids plus everything in ``pymavlink.dialects.v20.common.mavlink_map``), or with a
  bad CRC are rejected: the respective counter is bumped and the scan resumes at
  the next start marker *after the start byte*, so a real frame hidden behind a
  garbage 0xFD is never lost.
* Valid frames of the three hot ids are decoded to the NamedTuples below; every
  other valid frame is returned raw (``message=None``) so the caller can hand
  ``raw`` to pymavlink.
* MAVLink 1 frames (0xFE) are parsed and CRC-verified with the MAVLink 1 layout
  (6-byte header, 8-bit id, no truncation, no signing) and are ALWAYS returned raw
  with ``message=None`` -- even for the hot ids -- and counted in
  ``mavlink1_frames`` (they also count in ``frames_ok``).
* Signatures are NOT verified (no key handling here): a signed frame is returned
  with the 13 signature bytes included in ``raw``, counted in ``signed_frames`` and
  flagged by ``ParsedFrame.signed``.  Verify with pymavlink if you need to.
* ``parse`` never raises for any bytes-like input (``bytes`` is used as is, other
  buffers are copied once).  Every input byte ends up either
  in exactly one returned frame's ``raw`` or in ``bytes_skipped``, i.e.
  ``sum(len(f.raw)) + delta(bytes_skipped) == len(datagram)`` for every call.

Encoders do not range-check: out-of-range integers raise :class:`struct.error`
exactly where pymavlink's ``pack`` would, and floats that overflow float32 raise
:class:`OverflowError`, as in pymavlink.
"""

from __future__ import annotations

import re
import struct
from typing import NamedTuple

from fastcrc.crc16 import mcrf4xx as _mcrf4xx

__all__ = [
    "CRC_EXTRA",
    "FrameParser",
    "HilActuatorControls",
    "HilSensor",
    "HilStateQuaternion",
    "Mavlink2Encoder",
    "MSG_ID_HIL_ACTUATOR_CONTROLS",
    "MSG_ID_HIL_SENSOR",
    "MSG_ID_HIL_STATE_QUATERNION",
    "ParsedFrame",
    "crc_extra_for",
]

# --------------------------------------------------------------------------- constants

MAVLINK2_STX = 0xFD
MAVLINK1_STX = 0xFE
MAVLINK_IFLAG_SIGNED = 0x01
HEADER_LEN_V2 = 10
HEADER_LEN_V1 = 6
SIGNATURE_LEN = 13

MSG_ID_HEARTBEAT = 0
MSG_ID_HIL_ACTUATOR_CONTROLS = 93
MSG_ID_HIL_SENSOR = 107
MSG_ID_HIL_STATE_QUATERNION = 115

# sim-link protocol values (docs/protocol.md): HIL_ACTUATOR_CONTROLS.mode bit and flags bit
MAV_MODE_FLAG_SAFETY_ARMED = 128
HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP = 1

#: CRC_EXTRA of the hot messages (checked against pymavlink in the unit tests).
CRC_EXTRA = {
    MSG_ID_HIL_ACTUATOR_CONTROLS: 47,
    MSG_ID_HIL_SENSOR: 108,
    MSG_ID_HIL_STATE_QUATERNION: 4,
}

# Wire-order payload layouts (identical to pymavlink's ``unpacker`` formats).
# HIL_STATE_QUATERNION: time_usec, attitude_quaternion[4], rollspeed, pitchspeed,
#   yawspeed, lat, lon, alt, vx, vy, vz, ind_airspeed, true_airspeed, xacc, yacc, zacc
_S_HSQ = struct.Struct("<Q4ffffiiihhhHHhhh")
# HIL_SENSOR: time_usec, xacc..zmag, abs_pressure, diff_pressure, pressure_alt,
#   temperature, fields_updated, id (extension)
_S_SENS = struct.Struct("<QfffffffffffffIB")
# HIL_ACTUATOR_CONTROLS: time_usec, flags, controls[16], mode
_S_ACT = struct.Struct("<QQ16fB")

_LEN_HSQ = _S_HSQ.size
_LEN_SENS = _S_SENS.size
_LEN_ACT = _S_ACT.size
# The payload decoders use these sizes as literals (faster than global lookups).
if (_LEN_HSQ, _LEN_SENS, _LEN_ACT) != (64, 65, 81):  # pragma: no cover
    raise ImportError("unexpected MAVLink payload sizes")

_CRC_PACK = struct.Struct("<H").pack
_HDR_V2 = struct.Struct("<BBBBBBBHB")

# CRC-16/MCRF4XX (reflected poly 0x8408) byte table, used to fold in CRC_EXTRA.
_CRC_TABLE = []
for _i in range(256):
    _c = _i
    for _ in range(8):
        _c = (_c >> 1) ^ 0x8408 if _c & 1 else _c >> 1
    _CRC_TABLE.append(_c)
del _i, _c


def _extra_table(extra: int) -> tuple[int, ...]:
    """Table T with ``crc' = (crc >> 8) ^ T[crc & 0xFF]`` == accumulate(crc, extra)."""
    return tuple(_CRC_TABLE[x ^ extra] for x in range(256))


_EXTRA_TABLES = tuple(_extra_table(e) for e in range(256))


def _load_crc_extras() -> dict[int, int]:
    extras: dict[int, int] = {}
    try:
        from pymavlink.dialects.v20 import common as _common
    except Exception:  # pragma: no cover - pymavlink is a project dependency
        _common = None
    if _common is not None:
        for msg_id, cls in _common.mavlink_map.items():
            try:
                extras[int(msg_id)] = int(cls.crc_extra) & 0xFF
            except Exception:  # pragma: no cover - defensive
                pass
    extras.update(CRC_EXTRA)
    return extras


#: msg id -> CRC_EXTRA for every id the parser can verify.
_ALL_CRC_EXTRA: dict[int, int] = _load_crc_extras()
_ALL_EXTRA_TABLES: dict[int, tuple[int, ...]] = {
    k: _EXTRA_TABLES[v] for k, v in _ALL_CRC_EXTRA.items()
}


def crc_extra_for(msg_id: int) -> int | None:
    """CRC_EXTRA for ``msg_id`` (hot ids + pymavlink common dialect), or None."""
    return _ALL_CRC_EXTRA.get(msg_id)


# --------------------------------------------------------------------------- messages


class HilStateQuaternion(NamedTuple):
    time_usec: int
    attitude_quaternion: tuple[float, float, float, float]
    rollspeed: float
    pitchspeed: float
    yawspeed: float
    lat: int
    lon: int
    alt: int
    vx: int
    vy: int
    vz: int
    ind_airspeed: int
    true_airspeed: int
    xacc: int
    yacc: int
    zacc: int


class HilSensor(NamedTuple):
    time_usec: int
    xacc: float
    yacc: float
    zacc: float
    xgyro: float
    ygyro: float
    zgyro: float
    xmag: float
    ymag: float
    zmag: float
    abs_pressure: float
    diff_pressure: float
    pressure_alt: float
    temperature: float
    fields_updated: int
    id: int = 0


class HilActuatorControls(NamedTuple):
    time_usec: int
    controls: tuple[float, ...]  # exactly 16 floats
    mode: int
    flags: int


class ParsedFrame(NamedTuple):
    """One valid frame.  ``message`` is the decoded NamedTuple for the three hot ids
    (MAVLink 2 only), else None; ``raw`` is the complete frame for pymavlink."""

    msg_id: int
    system_id: int
    component_id: int
    seq: int
    message: NamedTuple | None
    raw: bytes  # whole frame: header .. crc [.. signature]

    @property
    def mavlink_version(self) -> int:
        return 2 if self.raw[0] == MAVLINK2_STX else 1

    @property
    def signed(self) -> bool:
        raw = self.raw
        return raw[0] == MAVLINK2_STX and bool(raw[2] & MAVLINK_IFLAG_SIGNED)


_tnew = tuple.__new__


def _hsq_payload(msg: HilStateQuaternion, _pack=_S_HSQ.pack) -> bytes:
    """HIL_STATE_QUATERNION's MAVLink 2 payload (trailing zeros cut)."""
    t, q, rs, ps, ys, lat, lon, alt, vx, vy, vz, ias, tas, xa, ya, za = msg
    q0, q1, q2, q3 = q
    return _pack(
        t, q0, q1, q2, q3, rs, ps, ys, lat, lon, alt, vx, vy, vz, ias, tas, xa, ya, za
    ).rstrip(b"\x00") or b"\x00"

# --------------------------------------------------------------------------- encoder


class Mavlink2Encoder:
    """Encodes the three hot messages to unsigned MAVLink 2 frames.

    ``seq`` is the next sequence number (0..255); it is shared by all ``encode_*``
    methods of one encoder and may be assigned, like pymavlink's ``MAVLink.seq``.
    """

    __slots__ = ("system_id", "component_id", "seq", "_hc_hsq", "_hc_sens", "_hc_act")

    def __init__(self, system_id: int, component_id: int) -> None:
        if not (0 <= system_id <= 255 and 0 <= component_id <= 255):
            raise ValueError("system_id and component_id must be in 0..255")
        self.system_id = system_id
        self.component_id = component_id
        self.seq = 0
        # Per message: (plen << 8 | seq) -> (10 header bytes, CRC of header[1:]).
        # Bounded: at most 256 * (max payload length) entries per message.
        self._hc_hsq: dict[int, tuple[bytes, int]] = {}
        self._hc_sens: dict[int, tuple[bytes, int]] = {}
        self._hc_act: dict[int, tuple[bytes, int]] = {}

    def _header(self, cache: dict, msg_id: int, key: int) -> tuple[bytes, int]:
        hdr = _HDR_V2.pack(
            MAVLINK2_STX, key >> 8, 0, 0, key & 0xFF, self.system_id, self.component_id,
            msg_id & 0xFFFF, msg_id >> 16,
        )
        entry = cache[key] = (hdr, _mcrf4xx(hdr[1:], 0xFFFF))
        return entry

    def pack_pymavlink(self, message, mav) -> bytes:
        """A pymavlink ``message`` packed by ``mav`` in this encoder's sequence: a link that
        sends both kinds keeps one sequence number stream."""
        mav.seq = self.seq
        data = message.pack(mav)
        self.seq = (self.seq + 1) & 0xFF
        return data

    def _frame(
        self, cache: dict, msg_id: int, tab, payload: bytes, _crc=_mcrf4xx, _crcpack=_CRC_PACK,
    ) -> bytes:
        """One frame of ``payload`` (trailing zeros cut): the header cached per (length,
        seq), then the CRC; consumes one sequence number."""
        seq = self.seq
        self.seq = (seq + 1) & 0xFF
        key = len(payload) << 8 | seq
        try:
            hdr, crc = cache[key]
        except KeyError:
            hdr, crc = self._header(cache, msg_id, key)
        crc = _crc(payload, crc)
        return hdr + payload + _crcpack((crc >> 8) ^ tab[crc & 0xFF])

    def encode_hil_state_quaternion(
        self, msg: HilStateQuaternion, _tab=_EXTRA_TABLES[CRC_EXTRA[MSG_ID_HIL_STATE_QUATERNION]],
    ) -> bytes:
        return self._frame(self._hc_hsq, MSG_ID_HIL_STATE_QUATERNION, _tab, _hsq_payload(msg))

    def encode_hil_sensor(
        self, msg: HilSensor, _pack=_S_SENS.pack,
        _tab=_EXTRA_TABLES[CRC_EXTRA[MSG_ID_HIL_SENSOR]],
    ) -> bytes:
        payload = _pack(*msg[:]).rstrip(b"\x00") or b"\x00"  # msg[:] -> exact tuple: faster *-call
        return self._frame(self._hc_sens, MSG_ID_HIL_SENSOR, _tab, payload)

    def encode_hil_actuator_controls(
        self,
        msg: HilActuatorControls,
        _pack=_S_ACT.pack,
        _tab=_EXTRA_TABLES[CRC_EXTRA[MSG_ID_HIL_ACTUATOR_CONTROLS]],
    ) -> bytes:
        t, c, mode, flags = msg
        c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11, c12, c13, c14, c15 = c
        payload = _pack(
            t, flags, c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11, c12, c13, c14, c15,
            mode,
        ).rstrip(b"\x00") or b"\x00"
        return self._frame(self._hc_act, MSG_ID_HIL_ACTUATOR_CONTROLS, _tab, payload)

    def encode_sim_datagram(
        self,
        state: HilStateQuaternion,
        sensor: HilSensor,
        _pack_sens=_S_SENS.pack,
        _tab_hsq=_EXTRA_TABLES[CRC_EXTRA[MSG_ID_HIL_STATE_QUATERNION]],
        _tab_sens=_EXTRA_TABLES[CRC_EXTRA[MSG_ID_HIL_SENSOR]],
    ) -> bytes:
        """The per-step sim datagram: HIL_STATE_QUATERNION then HIL_SENSOR.

        Identical to ``encode_hil_state_quaternion(state) + encode_hil_sensor(sensor)``
        (consumes two sequence numbers), just with less call overhead.
        """
        frame = self._frame
        return (
            frame(self._hc_hsq, MSG_ID_HIL_STATE_QUATERNION, _tab_hsq, _hsq_payload(state))
            + frame(self._hc_sens, MSG_ID_HIL_SENSOR, _tab_sens,
                    _pack_sens(*sensor[:]).rstrip(b"\x00") or b"\x00")
        )


# --------------------------------------------------------------------------- parser

_MARKER_SEARCH = re.compile(b"[\xfd\xfe]").search
_HDR_V2_UNPACK_FROM = struct.Struct("<BBBxBBBHB").unpack_from
_HSQ_UNPACK = _S_HSQ.unpack
_HSQ_UNPACK_FROM = _S_HSQ.unpack_from
_SENS_UNPACK = _S_SENS.unpack
_SENS_UNPACK_FROM = _S_SENS.unpack_from
_ACT_UNPACK = _S_ACT.unpack
_ACT_UNPACK_FROM = _S_ACT.unpack_from


def _decode_hil_state_quaternion(d: bytes, start: int, end: int) -> HilStateQuaternion:
    """The HIL_STATE_QUATERNION in ``d[start:end]`` (a MAVLink 2 payload, trailing zeros
    possibly cut); the one layout decoder, shared by :meth:`FrameParser.parse` and the fast
    paths."""
    t = (_HSQ_UNPACK(d[start:end].ljust(64, b"\x00")) if end - start < 64
         else _HSQ_UNPACK_FROM(d, start))
    return _tnew(HilStateQuaternion, (
        t[0], t[1:5], t[5], t[6], t[7], t[8], t[9], t[10], t[11], t[12],
        t[13], t[14], t[15], t[16], t[17], t[18],
    ))


def _decode_hil_sensor(d: bytes, start: int, end: int) -> HilSensor:
    """The HIL_SENSOR in ``d[start:end]`` (see :func:`_decode_hil_state_quaternion`)."""
    if end - start < 65:
        return _tnew(HilSensor, _SENS_UNPACK(d[start:end].ljust(65, b"\x00")))
    return _tnew(HilSensor, _SENS_UNPACK_FROM(d, start))


def _decode_hil_actuator_controls(d: bytes, start: int, end: int) -> HilActuatorControls:
    """The HIL_ACTUATOR_CONTROLS in ``d[start:end]`` (see :func:`_decode_hil_state_quaternion`)."""
    t = (_ACT_UNPACK(d[start:end].ljust(81, b"\x00")) if end - start < 81
         else _ACT_UNPACK_FROM(d, start))
    return _tnew(HilActuatorControls, (t[0], t[2:18], t[18], t[1]))


def _plain_frame_crc_at(d: bytes, s: int, n: int, msg_id: int, tab, last: bool,
                        _crc=_mcrf4xx) -> int | None:
    """The lockstep fast paths' frame check: an unsigned MAVLink 2 frame of ``msg_id``
    (< 256) with a valid CRC starting at ``d[s]`` (and, if ``last``, ending at ``n``):
    the offset of its CRC; else None."""
    if n < s + 12 or d[s] != 0xFD or d[s + 2] or d[s + 7] != msg_id or d[s + 8] or d[s + 9]:
        return None
    c = s + 10 + d[s + 1]
    if (c + 2 != n) if last else (c + 2 > n):
        return None
    crc = _crc(d[s + 1:c], 0xFFFF)
    if (crc >> 8) ^ tab[crc & 0xFF] != d[c] | d[c + 1] << 8:
        return None
    return c


class FrameParser:
    """Splits a datagram into MAVLink 2 frames; decodes the three hot ids to the
    NamedTuples; returns other valid frames raw.

    Counters (cumulative over all ``parse`` calls):

    ``frames_ok``          valid frames returned (MAVLink 1 and 2)
    ``crc_errors``         candidates rejected for a bad CRC
    ``bytes_skipped``      input bytes not returned in any frame (garbage, truncated
                           tails, rejected candidates)
    ``signed_frames``      returned MAVLink 2 frames carrying a signature (not verified)
    ``mavlink1_frames``    returned MAVLink 1 frames (always raw, message None)
    ``unknown_msg_ids``    candidates skipped because no CRC_EXTRA is known for the id
    ``bad_incompat_flags`` candidates skipped for incompat flags other than 0x01
    ``truncated_frames``   candidates whose length runs past the end of the datagram
    """

    __slots__ = (
        "frames_ok", "crc_errors", "bytes_skipped", "signed_frames", "mavlink1_frames",
        "unknown_msg_ids", "bad_incompat_flags", "truncated_frames",
    )

    def __init__(self) -> None:
        self.reset_counters()

    def reset_counters(self) -> None:
        self.frames_ok = 0
        self.crc_errors = 0
        self.bytes_skipped = 0
        self.signed_frames = 0
        self.mavlink1_frames = 0
        self.unknown_msg_ids = 0
        self.bad_incompat_flags = 0
        self.truncated_frames = 0

    def counters(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in self.__slots__}

    def parse(
        self,
        datagram: bytes,
        _hdr=_HDR_V2_UNPACK_FROM,
        _crc=_mcrf4xx,
        _tables=_ALL_EXTRA_TABLES,
        _tnew=_tnew,
        _bytes=bytes,
    ) -> list[ParsedFrame]:
        """Split ``datagram`` into frames (see the module docstring). Never raises."""
        d = datagram if type(datagram) is _bytes else _bytes(datagram)
        n = len(d)
        out: list[ParsedFrame] = []
        pos = 0
        while pos < n:
            if n - pos >= 12:
                stx, plen, iflags, seq, sysid, compid, id_lo, id_hi = _hdr(d, pos)
                if stx == 0xFD:
                    # ------------------------------------------------ MAVLink 2
                    cend = pos + 10 + plen  # offset of the CRC
                    end = cend + 2
                    if iflags:
                        if iflags != MAVLINK_IFLAG_SIGNED:
                            self._reject("bad_incompat_flags")
                            pos += 1
                            continue
                        end += SIGNATURE_LEN
                    if end > n:
                        self._reject("truncated_frames")
                        pos += 1
                        continue
                    msg_id = id_lo | id_hi << 16
                    tab = _tables.get(msg_id)
                    if tab is None:
                        self._reject("unknown_msg_ids")
                        pos += 1
                        continue
                    crc = _crc(d[pos + 1:cend], 0xFFFF)
                    if (crc >> 8) ^ tab[crc & 0xFF] != d[cend] | d[cend + 1] << 8:
                        self._reject("crc_errors")
                        pos += 1
                        continue
                    if msg_id == 107:
                        msg = _decode_hil_sensor(d, pos + 10, cend)
                    elif msg_id == 115:
                        msg = _decode_hil_state_quaternion(d, pos + 10, cend)
                    elif msg_id == 93:
                        msg = _decode_hil_actuator_controls(d, pos + 10, cend)
                    else:
                        msg = None
                    if iflags:
                        self.signed_frames += 1
                    out.append(_tnew(ParsedFrame, (msg_id, sysid, compid, seq, msg, d[pos:end])))
                    pos = end
                    continue
            # ---- not a complete-looking MAVLink 2 header: MAVLink 1, garbage, short tail
            pos = self._slow(d, pos, n, out)
        self.frames_ok += len(out)
        return out

    # -- the lockstep's fast paths ---------------------------------------------------
    # One sim-link datagram per step has a fixed shape. These decode exactly that shape and
    # return None for anything else, changing no counter then: the caller falls back to
    # parse(), which does all the checking and counting. On success they count what parse()
    # would (frames_ok) and return the same messages (property tests check both).

    def parse_sim_frame(
        self,
        d: bytes,
        _tab_hsq=_EXTRA_TABLES[CRC_EXTRA[MSG_ID_HIL_STATE_QUATERNION]],
        _tab_sens=_EXTRA_TABLES[CRC_EXTRA[MSG_ID_HIL_SENSOR]],
        _bytes=bytes,
    ) -> tuple[HilStateQuaternion, HilSensor] | None:
        """A datagram of exactly one unsigned HIL_STATE_QUATERNION and one unsigned
        HIL_SENSOR, both valid: the two messages; anything else: None."""
        if type(d) is not _bytes:
            return None
        n = len(d)
        if n < 24:
            return None
        c1 = _plain_frame_crc_at(d, 0, n, 115, _tab_hsq, False)
        if c1 is None:
            return None
        c2 = _plain_frame_crc_at(d, c1 + 2, n, 107, _tab_sens, True)
        if c2 is None:
            return None
        hsq = _decode_hil_state_quaternion(d, 10, c1)
        sensor = _decode_hil_sensor(d, c1 + 12, c2)
        self.frames_ok += 2
        return hsq, sensor

    # (the lockstep's one-frame paths, one call per step on each side; tested against parse())
    def parse_sensor_frame(
        self, d: bytes, _tab=_EXTRA_TABLES[CRC_EXTRA[MSG_ID_HIL_SENSOR]], _decode=_decode_hil_sensor,
    ) -> HilSensor | None:
        """A datagram of exactly one unsigned, valid HIL_SENSOR (the sensor mode's usual
        frame): the message; anything else: None."""
        return self._one_frame(d, MSG_ID_HIL_SENSOR, _tab, _decode)

    def parse_actuator_controls(
        self, d: bytes, _tab=_EXTRA_TABLES[CRC_EXTRA[MSG_ID_HIL_ACTUATOR_CONTROLS]],
        _decode=_decode_hil_actuator_controls,
    ) -> HilActuatorControls | None:
        """A datagram of exactly one unsigned, valid HIL_ACTUATOR_CONTROLS: the message;
        anything else: None."""
        return self._one_frame(d, MSG_ID_HIL_ACTUATOR_CONTROLS, _tab, _decode)

    def _one_frame(self, d: bytes, msg_id: int, tab, decode, _bytes=bytes, _check=_plain_frame_crc_at):
        """``decode`` of the payload of ``d`` if ``d`` is exactly one unsigned, valid frame of
        ``msg_id`` (< 256); else None."""
        if type(d) is not _bytes:
            return None
        c = _check(d, 0, len(d), msg_id, tab, True)
        if c is None:
            return None
        self.frames_ok += 1
        return decode(d, 10, c)

    def _reject(self, counter: str) -> None:
        setattr(self, counter, getattr(self, counter) + 1)
        self.bytes_skipped += 1

    def _slow(self, d: bytes, pos: int, n: int, out: list) -> int:
        """Handle the byte at ``pos`` when it does not start a full MAVLink 2 header.

        Returns the new scan position.  Appends a MAVLink 1 frame to ``out`` if one
        starts at ``pos``.
        """
        b0 = d[pos]
        if b0 == 0xFE:
            # ---------------------------------------------------------- MAVLink 1
            if n - pos < 8:
                self._reject("truncated_frames")
                return pos + 1
            plen = d[pos + 1]
            cend = pos + 6 + plen
            end = cend + 2
            if end > n:
                self._reject("truncated_frames")
                return pos + 1
            msg_id = d[pos + 5]
            tab = _ALL_EXTRA_TABLES.get(msg_id)
            if tab is None:
                self._reject("unknown_msg_ids")
                return pos + 1
            crc = _mcrf4xx(d[pos + 1:cend], 0xFFFF)
            if (crc >> 8) ^ tab[crc & 0xFF] != d[cend] | d[cend + 1] << 8:
                self._reject("crc_errors")
                return pos + 1
            out.append(_tnew(ParsedFrame, (
                msg_id, d[pos + 3], d[pos + 4], d[pos + 2], None, d[pos:end],
            )))
            self.mavlink1_frames += 1
            return end
        if b0 == 0xFD:
            # MAVLink 2 start byte with fewer than 12 bytes left: cannot be a frame
            self._reject("truncated_frames")
            return pos + 1
        # garbage: jump to the next start marker of either version (the regex stops
        # at the nearest one, so scanning stays linear in the datagram length)
        m = _MARKER_SEARCH(d, pos + 1)
        nxt = m.start() if m is not None else n
        self.bytes_skipped += nxt - pos
        return nxt
