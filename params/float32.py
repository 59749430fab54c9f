"""float32 arithmetic for param values: rounding, bit-exact bytes, shortest text.

MAVLink carries every param value in a float32 field, so FLOAT params are float32 values
and INT32 params travel as the int32's bytes reinterpreted as a float32. These helpers
keep such values exact, including the NaN bit patterns a plain ``struct`` round trip
would change.
"""

from __future__ import annotations

import math
import struct

__all__ = ["round_float32", "f32_bytes_to_float", "float_to_f32_bytes", "shortest_text"]


def round_float32(x: float) -> float:
    """Round ``x`` to the nearest float32 (returned as a Python float).

    Raises OverflowError if a finite ``x`` is beyond the float32 range.
    NaN and +/-Inf pass through.
    """
    return struct.unpack("<f", struct.pack("<f", x))[0]


def f32_bytes_to_float(raw: bytes) -> float:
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


def float_to_f32_bytes(x: float) -> bytes:
    """Inverse of :func:`f32_bytes_to_float` (NaN payload bits preserved)."""
    x = float(x)
    if math.isnan(x):
        (dbits,) = struct.unpack("<Q", struct.pack("<d", x))
        sign = dbits >> 63
        payload = (dbits >> 29) & 0x007FFFFF
        if payload == 0:  # payload only in the low bits: keep it a NaN
            payload = 0x00400000
        return struct.pack("<I", (sign << 31) | 0x7F800000 | payload)
    return struct.pack("<f", x)


def shortest_text(x: float) -> str:
    """Shortest text that reads back as the same float32 (for messages/docs)."""
    if not math.isfinite(x):
        return repr(x)
    for digits in range(1, 10):
        shortest = float(f"{x:.{digits}g}")
        if round_float32(shortest) == x:
            return repr(shortest)
    return repr(x)  # pragma: no cover - 9 significant digits always suffice
