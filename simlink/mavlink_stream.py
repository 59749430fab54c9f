"""MAVLink frames from a byte stream (TCP), for the PX4 simulator link. Pure: no I/O.

A datagram holds whole frames; a TCP stream does not: a frame may arrive in pieces, several
in one read, or behind garbage. :class:`StreamFramer` keeps the bytes of an incomplete frame
until the rest arrives, and hands every complete candidate to :class:`simlink.contract.wire.FrameParser`
(which checks the CRC and decodes the hot HIL messages). A candidate that is not a valid frame
(bad CRC, unknown id, bad flags) costs one byte: the scan resumes after its start marker, so a
real frame behind a garbage 0xFD/0xFE is never lost. Bytes that cannot start a frame are
discarded at once; a partial frame is held at most until its declared length has arrived
(≤ 280 bytes), so a peer cannot make the buffer grow, and not at all when a whole valid frame
ends the data read after it (a garbage start byte must not hold back the frame behind it).
"""

from __future__ import annotations

from simlink.contract.counters import Counters
from simlink.contract.wire import (
    HEADER_LEN_V1,
    HEADER_LEN_V2,
    MAVLINK1_STX,
    MAVLINK2_STX,
    MAVLINK_IFLAG_SIGNED,
    SIGNATURE_LEN,
    FrameParser,
    ParsedFrame,
)

_MARKERS = (MAVLINK2_STX, MAVLINK1_STX)


class StreamCounters(Counters):
    """``bytes_discarded``: garbage and the start bytes of rejected candidates; ``bad_candidates``:
    complete-looking frames that failed the CRC or the id check."""

    __slots__ = ("frames", "bytes_discarded", "bad_candidates", "mavlink1_frames")


class StreamFramer:
    """Splits a MAVLink byte stream into frames (:meth:`feed`), across reads."""

    def __init__(self, parser: FrameParser | None = None):
        self.parser = parser or FrameParser()
        self.counters = StreamCounters()
        self._buf = b""

    @property
    def pending(self) -> int:
        """Bytes held for a frame not yet complete."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget a partial frame (a new connection starts clean)."""
        self._buf = b""

    def feed(self, data: bytes) -> list[ParsedFrame]:
        """The complete frames that ``data`` (appended to what was held) contains."""
        if self._buf:
            data = self._buf + data
        elif len(data) > HEADER_LEN_V2 and data[0] == MAVLINK2_STX and not data[2] \
                and len(data) == HEADER_LEN_V2 + data[1] + 2:
            # the usual read: exactly one unsigned MAVLink 2 frame
            frames = self.parser.parse(data)
            if len(frames) == 1 and len(frames[0].raw) == len(data):
                self.counters.frames += 1
                return frames
        out: list[ParsedFrame] = []
        pos, n = 0, len(data)
        parse = self.parser.parse
        counters = self.counters
        while pos < n:
            stx = data[pos]
            if stx not in _MARKERS:
                nxt = min((i for i in (data.find(MAVLINK2_STX, pos), data.find(MAVLINK1_STX, pos)) if i >= 0),
                          default=n)
                counters.bytes_discarded += nxt - pos
                pos = nxt
                continue
            header = HEADER_LEN_V2 if stx == MAVLINK2_STX else HEADER_LEN_V1
            if n - pos < 3:
                break                                # the length byte and flags not here yet
            length = header + data[pos + 1] + 2
            if stx == MAVLINK2_STX:
                flags = data[pos + 2]
                if flags & ~MAVLINK_IFLAG_SIGNED:    # no such MAVLink 2 frame: skip at once
                    counters.bad_candidates += 1
                    counters.bytes_discarded += 1
                    pos += 1
                    continue
                if flags:
                    length += SIGNATURE_LEN
            if n - pos < length:
                resync = self._frame_after(data, pos)
                if resync is None:
                    break                            # wait for the rest of this candidate
                counters.bad_candidates += 1
                counters.bytes_discarded += resync - pos
                pos = resync
                continue
            candidate = data[pos:pos + length]
            frames = parse(candidate)
            if len(frames) == 1 and len(frames[0].raw) == length:
                out.append(frames[0])
                counters.frames += 1
                if stx == MAVLINK1_STX:
                    counters.mavlink1_frames += 1
                pos += length
            else:
                counters.bad_candidates += 1
                counters.bytes_discarded += 1
                pos += 1
        self._buf = data[pos:]
        return out

    def _frame_after(self, data: bytes, pos: int) -> int | None:
        """Where, after ``pos``, a chain of valid frames starts that ends exactly at the end of
        ``data``, if one does. A peer writes whole frames (PX4 one per send): an incomplete
        candidate followed by such frames is garbage, and waiting for its declared length
        would stall the lockstep until the peer's next frame, which comes only after our answer."""
        q = pos + 1
        while True:
            q = min((i for i in (data.find(MAVLINK2_STX, q), data.find(MAVLINK1_STX, q)) if i >= 0), default=-1)
            if q < 0:
                return None
            if self._chain_ends_at_end(data, q):
                return q
            q += 1

    def _chain_ends_at_end(self, data: bytes, q: int) -> bool:
        n = len(data)
        while q < n:
            if n - q < 3:
                return False
            signed = data[q] == MAVLINK2_STX and data[q + 2] & MAVLINK_IFLAG_SIGNED
            length = ((HEADER_LEN_V2 if data[q] == MAVLINK2_STX else HEADER_LEN_V1) + data[q + 1] + 2
                      + (SIGNATURE_LEN if signed else 0))
            frames = self.parser.parse(data[q:q + length]) if q + length <= n else []
            if len(frames) != 1 or len(frames[0].raw) != length:
                return False
            q += length
        return True
