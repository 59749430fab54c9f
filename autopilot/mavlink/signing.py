"""MAVLink 2 message signing for the GCS/API links (docs/protocol.md).

With a 32-byte key configured, every incoming message must carry a valid signature with a
timestamp newer than the last one seen on its (link id, system, component) stream;
unsigned, wrongly signed and replayed messages are dropped and counted. HEARTBEAT is the
one exception (as the MAVLink signing guide allows), so a GCS without the key still sees
the vehicle and the vehicle still sees it. Outgoing messages are signed.

pymavlink does the framing; its ``check_signature`` is replaced on our instances by
:func:`check_signature_strict`, which verifies the hash *before* it believes the timestamp:
pymavlink's version records a stream's timestamp first, so one forged frame with a far
future timestamp would make every genuine frame of that stream look like a replay.
"""

from __future__ import annotations

import hashlib
import struct
import time
import types
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from simlink.contract.atomic_io import write_atomic
from simlink.contract.counters import Counters
from simlink.contract.px4 import SEV_NOTICE, SEV_WARNING

KEY_BYTES = 32
MAVLINK_EPOCH_UNIX_S = 1420070400          # 2015-01-01, the signing timestamp's epoch
_TIMESTAMP = struct.Struct("<IH")
NEW_STREAM_TOLERANCE = 6000 * 1000          # 1 minute in 10 µs units (MAVLink guide)


class SigningKeyError(ValueError):
    """The key file is missing or not 32 bytes (raw) / 64 hex characters."""


def load_key(path: str | Path) -> bytes:
    """A key file holds 32 raw bytes or 64 hexadecimal characters (whitespace ignored)."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"cannot read signing key {path}: {exc.strerror}") from exc
    if len(raw) == KEY_BYTES:
        return raw
    text = raw.decode("ascii", "replace").strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise SigningKeyError(f"signing key {path} must be {KEY_BYTES} raw bytes or "
                              f"{2 * KEY_BYTES} hex characters")
    return key


def now_timestamp() -> int:
    """Signing timestamp (10 µs units since 2015) from the wall clock, as the protocol says."""
    return int((time.time() - MAVLINK_EPOCH_UNIX_S) * 100_000)


class SigningCounters(Counters):
    __slots__ = ("accepted", "unsigned_rejected", "bad_signature", "replayed")

    @property
    def rejected(self) -> int:
        return self.unsigned_rejected + self.bad_signature + self.replayed


def check_signature_strict(self, msgbuf, src_system: int, src_component: int) -> bool:
    """Bound to a pymavlink MAVLink instance: hash first, then the timestamp rules."""
    signing = self.signing
    counters: SigningCounters = self.signing_counters
    digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if digest != bytes(msgbuf[-6:]):
        counters.bad_signature += 1
        self.signing_last_failed = True
        return False
    low, high = _TIMESTAMP.unpack(bytes(msgbuf[-12:-6]))
    timestamp = low + (high << 32)
    stream = (msgbuf[-13], src_system, src_component)
    last = signing.stream_timestamps.get(stream)
    if last is not None:
        if timestamp <= last:
            counters.replayed += 1
            self.signing_last_failed = True
            return False
    elif timestamp + NEW_STREAM_TOLERANCE < signing.timestamp:
        counters.replayed += 1           # a "new" stream from the past: a replay too
        self.signing_last_failed = True
        return False
    signing.stream_timestamps[stream] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    counters.accepted += 1
    return True


def _allow_unsigned(mav, msg_id: int) -> bool:
    """pymavlink asks this for unsigned frames and for frames whose signature failed."""
    failed_signature = mav.signing_last_failed
    mav.signing_last_failed = False
    if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
        return True
    if not failed_signature:
        mav.signing_counters.unsigned_rejected += 1   # (a failed one is already counted)
    return False


def configure(mav, key: bytes | None, link_id: int) -> None:
    """Enable (or, with None, disable) signing on a pymavlink ``MAVLink`` instance."""
    if not hasattr(mav, "signing_counters"):
        mav.signing_counters = SigningCounters()
        mav.signing_last_failed = False
    signing = mav.signing
    if key is None:
        signing.secret_key = None
        signing.sign_outgoing = False
        signing.allow_unsigned_callback = None
        return
    if len(key) != KEY_BYTES:
        raise SigningKeyError(f"a signing key is {KEY_BYTES} bytes, got {len(key)}")
    signing.secret_key = bytes(key)
    signing.link_id = link_id
    signing.sign_outgoing = True
    signing.timestamp = max(getattr(signing, "timestamp", 0), now_timestamp())
    signing.stream_timestamps = {}
    signing.allow_unsigned_callback = _allow_unsigned
    mav.check_signature = types.MethodType(check_signature_strict, mav)


SIGNING_REPORT_PERIOD_S = 5.0


class SigningService:
    """Mixed into :class:`autopilot.mavlink.gcs_link.GroundLinks`, whose state it uses."""

    def signing_rejections(self) -> dict[str, int]:
        totals = {"unsigned_rejected": 0, "bad_signature": 0, "replayed": 0, "accepted": 0}
        for endpoint in self.endpoints:
            for key in totals:
                totals[key] += getattr(endpoint.signing_counters, key)
        return totals

    def _report_signing(self, now_wall: float) -> None:
        """Rate-limited STATUSTEXT (every 5 s at most) when messages were dropped."""
        if now_wall - self._last_rejection_report < SIGNING_REPORT_PERIOD_S:
            return
        totals = self.signing_rejections()
        rejected = totals["unsigned_rejected"] + totals["bad_signature"] + totals["replayed"]
        if rejected > self._reported_rejections:
            self._last_rejection_report = now_wall
            self._reported_rejections = rejected
            self.statustext(SEV_WARNING, f"Signing: dropped {totals['unsigned_rejected']} unsigned, "
                               f"{totals['bad_signature']} bad, {totals['replayed']} replayed")

    def _setup_signing(self, endpoint, msg) -> None:
        """A key set up, rotated or removed by SETUP_SIGNING.

        With a key configured, only over a link authenticated by it (a signed SETUP_SIGNING).
        Without one, the first key is taken only while the vehicle is disarmed: the bench
        setup ArduPilot allows over USB (this vehicle has no USB; its links are loopback
        UDP), never in flight. An all-zero key with a zero timestamp disables signing, as the
        message definition says.
        """
        if endpoint.signed:
            if not msg.get_signed():
                self.stack.report(SEV_WARNING, "SETUP_SIGNING refused: link not authenticated")
                return
        elif self.stack.armed:
            self.stack.report(SEV_WARNING, "SETUP_SIGNING refused: armed (set the first key "
                                           "on the ground)")
            return
        key = bytes(msg.secret_key)
        new_key = None if not any(key) and msg.initial_timestamp == 0 else key
        for each in self.endpoints:
            configure(each.mav, new_key, each.link_id)
            if new_key is not None:
                each.mav.signing.timestamp = max(each.mav.signing.timestamp, msg.initial_timestamp)
        saved = ""
        if self.signing_key_file is not None and new_key is not None:
            write_atomic(self.signing_key_file, new_key, mode=0o600)   # owner-only
        elif new_key is not None:
            saved = " (this run only: no --signing-key file to keep it)"
        self.stack.report(SEV_NOTICE, ("Signing key updated" + saved) if new_key
                          else "Signing disabled")
