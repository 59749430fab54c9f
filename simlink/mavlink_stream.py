"""MAVLink frames from a byte stream (TCP), for the PX4 simulator link. Pure: no I/O.

A datagram holds whole frames; a TCP stream does not: a frame may arrive in pieces, several
in one read, or behind garbage. :class:`StreamFramer` keeps the bytes of an incomplete frame
until the rest arrives, and hands every complete candidate to :class:`simlink.wire.FrameParser`
(which checks the CRC and decodes the hot HIL messages). A candidate that is not a valid frame
(bad CRC, unknown id, bad flags) costs one byte: the scan resumes after its start marker, so a
real frame behind a garbage 0xFD/0xFE is never lost. Bytes that cannot start a frame are
discarded at once; a partial frame is held at most until its declared length has arrived
(≤ 280 bytes), so a peer cannot make the buffer grow.
"""

from __future__ import annotations

from dataclasses import dataclass

from simlink.wire import (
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


@dataclass
class StreamCounters:
    frames: int = 0
    bytes_discarded: int = 0       # garbage and the start bytes of rejected candidates
    bad_candidates: int = 0        # complete-looking frames that failed the CRC or the id check
    mavlink1_frames: int = 0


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
            if stx == MAVLINK2_STX and data[pos + 2] & MAVLINK_IFLAG_SIGNED:
                length += SIGNATURE_LEN
            if n - pos < length:
                break                                # wait for the rest of this candidate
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
