"""simlink.mavlink_stream: frames out of a TCP byte stream, however it is cut and whatever
garbage it carries."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2

from simlink.contract.wire import HilActuatorControls, HilSensor, Mavlink2Encoder
from simlink.mavlink_stream import StreamFramer

PROP = settings(derandomize=True, database=None, deadline=None, max_examples=150)
ENC = Mavlink2Encoder(8, 1)
ACT = ENC.encode_hil_actuator_controls(HilActuatorControls(1_064_000, (0.5,) * 4 + (0.0,) * 12, 129, 1))
SENS = ENC.encode_hil_sensor(HilSensor(1_004_000, 0.1, -0.2, -9.8, 0.01, 0.0, 0.0, 0.2, 0.0, 0.4, 955.0,
                                       0.0, 488.0, 11.8, 0x1FFF, 0))
_mav = mavlink2.MAVLink(None, srcSystem=8, srcComponent=1)
HEARTBEAT = _mav.heartbeat_encode(0, 12, 0, 0, 0, 3).pack(_mav)
FRAMES = [ACT, SENS, HEARTBEAT]


def feed_in_pieces(data: bytes, cuts: list[int]) -> tuple[list[bytes], StreamFramer]:
    framer = StreamFramer()
    out, start = [], 0
    for cut in sorted(set(cuts)) + [len(data)]:
        out += [f.raw for f in framer.feed(data[start:cut])]
        start = cut
    return out, framer


def test_one_frame_per_read_is_decoded():
    framer = StreamFramer()
    (frame,) = framer.feed(ACT)
    assert frame.message.time_usec == 1_064_000 and frame.message.mode == 129
    assert framer.pending == 0 and framer.counters.frames == 1


def test_a_frame_cut_at_every_byte_comes_out_whole():
    data = b"".join(FRAMES)
    for cut in range(1, len(data)):
        assert feed_in_pieces(data, [cut])[0] == FRAMES
    one_byte_at_a_time, framer = feed_in_pieces(data, list(range(len(data))))
    assert one_byte_at_a_time == FRAMES and framer.pending == 0


def test_garbage_corrupt_and_truncated_frames_are_skipped_and_counted():
    corrupt = bytearray(ACT)
    corrupt[15] ^= 0xFF                               # a payload byte: the CRC no longer matches
    truncated = SENS[:20]                             # a frame's start, then the next frame
    fake_marker = b"\xfd\x05\x00"                     # garbage that looks like a header
    data = b"hello" + ACT + bytes(corrupt) + truncated + fake_marker + SENS + b"\x00\xff" + HEARTBEAT
    frames, framer = feed_in_pieces(data, [7, 50, 51, 120])
    assert frames == [ACT, SENS, HEARTBEAT]
    assert framer.counters.bad_candidates >= 2 and framer.counters.bytes_discarded > 0
    assert framer.pending == 0


def test_a_garbage_start_byte_does_not_hold_back_the_frames_behind_it():
    """0xFD then a frame whose first bytes read as a long, plausible header: the frames that end
    the read are taken at once (waiting would stall the lockstep: the peer writes again only
    after our answer)."""
    plausible = b"\xfd\xfd\x00\x00"                   # STX, length 253, flags 0: a valid-looking start
    framer = StreamFramer()
    assert [f.raw for f in framer.feed(plausible + HEARTBEAT + ACT)] == [HEARTBEAT, ACT]
    assert framer.pending == 0


def test_mavlink1_and_signed_frames_are_framed():
    mav1 = mavlink1.MAVLink(None, srcSystem=8, srcComponent=1)
    v1 = mav1.heartbeat_encode(0, 12, 0, 0, 0, 3).pack(mav1)
    signer = mavlink2.MAVLink(None, srcSystem=8, srcComponent=1)
    signer.signing.secret_key, signer.signing.sign_outgoing = bytes(32), True
    signer.signing.timestamp, signer.signing.link_id = 1, 0
    signed = signer.heartbeat_encode(0, 12, 0, 0, 0, 3).pack(signer)
    assert len(signed) == len(HEARTBEAT) + 13
    data = v1 + signed + ACT
    frames, framer = feed_in_pieces(data, [3, 30])
    assert frames == [v1, signed, ACT]
    assert framer.counters.mavlink1_frames == 1


def test_a_partial_frame_never_holds_more_than_one_frame():
    framer = StreamFramer()
    for _ in range(1000):
        framer.feed(b"\xfd\xff\x00\x00" + bytes(range(200)))
        assert framer.pending <= 10 + 255 + 2 + 13
    framer.reset()
    assert framer.feed(ACT)[0].raw == ACT


@PROP
@given(st.lists(st.sampled_from(FRAMES + [b"\x01\x02", b"\xfd", b"\xfe\x09", b"\xfd\x10\x00\x00junk"]),
                max_size=12),
       st.lists(st.integers(0, 2000), max_size=8))
def test_every_frame_survives_any_cutting_and_garbage(pieces, cuts):
    data = b"".join(pieces)
    expected = [p for p in pieces if p in FRAMES]
    frames, _ = feed_in_pieces(data, [c for c in cuts if c < len(data)])
    # a garbage marker right before a frame can swallow it only as a candidate that then fails:
    # the frame itself is always found after the one-byte skip
    assert frames == expected
