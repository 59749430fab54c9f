"""Unit tests for simlink.contract.wire: byte-identity with pymavlink, decoding, robustness."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavcommon

from simlink.contract import wire
from simlink.contract.wire import (
    FrameParser,
    HilActuatorControls,
    HilSensor,
    HilStateQuaternion,
    Mavlink2Encoder,
    ParsedFrame,
)

# Deterministic property tests: fixed derandomized search, no example database.
PROP = settings(
    derandomize=True,
    database=None,
    deadline=None,
    max_examples=300,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
PROP_FEW = settings(PROP, max_examples=120)

MSG_CLASSES = {
    wire.MSG_ID_HIL_STATE_QUATERNION: (HilStateQuaternion, mavcommon.MAVLink_hil_state_quaternion_message),
    wire.MSG_ID_HIL_SENSOR: (HilSensor, mavcommon.MAVLink_hil_sensor_message),
    wire.MSG_ID_HIL_ACTUATOR_CONTROLS: (HilActuatorControls, mavcommon.MAVLink_hil_actuator_controls_message),
}
KEY = bytes(range(32))

# --------------------------------------------------------------------------- strategies


def _ints(bits: int, signed: bool) -> st.SearchStrategy[int]:
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    # half the draws are zero so trailing-zero truncation is exercised a lot
    return st.one_of(st.just(0), st.sampled_from([lo, hi, 1, -1 if signed else 2]), st.integers(lo, hi))


u8, u16, u32, u64 = (_ints(b, False) for b in (8, 16, 32, 64))
i16, i32 = _ints(16, True), _ints(32, True)

FLT_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]
FLOAT_SPECIALS = [
    0.0, -0.0, math.nan, -math.nan, math.inf, -math.inf, 1.0, -1.0,
    FLT_MAX, -FLT_MAX,
    struct.unpack("<f", b"\x01\x00\x00\x00")[0],  # smallest float32 subnormal
    struct.unpack("<f", b"\xff\xff\x7f\x00")[0],  # largest float32 subnormal
    -struct.unpack("<f", b"\x01\x00\x00\x00")[0],
    5e-324,  # float64 subnormal, rounds to 0 in float32
    -5e-324,
    struct.unpack("<f", b"\x01\x00\x80\x7f")[0],  # signalling-NaN bit pattern
    struct.unpack("<f", b"\x00\x00\xc0\xff")[0],  # negative quiet NaN
]
f32 = st.one_of(
    st.just(0.0),
    st.sampled_from(FLOAT_SPECIALS),
    st.floats(width=32),
    st.floats(min_value=-3.4e38, max_value=3.4e38),  # float64 values -> rounded by struct
    st.binary(min_size=4, max_size=4).map(lambda b: struct.unpack("<f", b)[0]),  # any bits
)
quat = st.one_of(st.just((0.0, 0.0, 0.0, 0.0)), st.tuples(f32, f32, f32, f32))
controls16 = st.one_of(st.just((0.0,) * 16), st.tuples(*([f32] * 16)))

# Wire order (field index into the NamedTuple) for zeroing a random payload tail.
WIRE_ORDER = {
    HilStateQuaternion: list(range(16)),
    HilSensor: list(range(16)),
    HilActuatorControls: [0, 3, 1, 2],  # time_usec, flags, controls, mode
}


def _zero_like(v):
    if isinstance(v, tuple):
        return tuple(0.0 for _ in v)
    return 0.0 if isinstance(v, float) else 0


@st.composite
def _with_zero_tail(draw, base):
    """Draw a message and zero the last k fields in wire order (payload truncation)."""
    msg = draw(base)
    order = WIRE_ORDER[type(msg)]
    k = draw(st.integers(0, len(order)))
    vals = list(msg)
    for idx in order[len(order) - k:]:
        vals[idx] = _zero_like(vals[idx])
    return type(msg)(*vals)


hsq_msgs = _with_zero_tail(st.builds(
    HilStateQuaternion, u64, quat, f32, f32, f32, i32, i32, i32, i16, i16, i16,
    u16, u16, i16, i16, i16,
))
sensor_msgs = _with_zero_tail(st.builds(
    HilSensor, u64, *([f32] * 13), u32, u8,
))
act_msgs = _with_zero_tail(st.builds(HilActuatorControls, u64, controls16, u8, u64))
hot_msgs = st.one_of(hsq_msgs, sensor_msgs, act_msgs)

# --------------------------------------------------------------------------- helpers


def _pm_args(msg) -> list:
    return [list(v) if isinstance(v, tuple) else v for v in msg]


def pm_message(mav: mavcommon.MAVLink, msg):
    if isinstance(msg, HilStateQuaternion):
        return mav.hil_state_quaternion_encode(*_pm_args(msg))
    if isinstance(msg, HilSensor):
        return mav.hil_sensor_encode(*_pm_args(msg))
    return mav.hil_actuator_controls_encode(*_pm_args(msg))


def pm_send(mav: mavcommon.MAVLink, msg, force_mavlink1: bool = False) -> bytes:
    """pymavlink's bytes for ``msg`` plus the seq increment ``MAVLink.send`` does."""
    buf = pm_message(mav, msg).pack(mav, force_mavlink1=force_mavlink1)
    mav.seq = (mav.seq + 1) % 256
    return buf


def fast_encode(enc: Mavlink2Encoder, msg) -> bytes:
    if isinstance(msg, HilStateQuaternion):
        return enc.encode_hil_state_quaternion(msg)
    if isinstance(msg, HilSensor):
        return enc.encode_hil_sensor(msg)
    return enc.encode_hil_actuator_controls(msg)


def _same_value(a, b) -> bool:
    if isinstance(a, (tuple, list)) or isinstance(b, (tuple, list)):
        return len(a) == len(b) and all(_same_value(x, y) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        return isinstance(a, float) and struct.pack("<f", a) == struct.pack("<f", b)
    return type(a) is int and a == b


def assert_matches_pymavlink(ours, pm) -> None:
    assert list(ours._fields) == list(pm.fieldnames)
    for name in ours._fields:
        a, b = getattr(ours, name), getattr(pm, name)
        assert _same_value(a, b), (name, a, b)
    for name, v in zip(ours._fields, ours):
        if name in ("attitude_quaternion", "controls"):
            assert type(v) is tuple


def pm_decode(raw: bytes):
    return mavcommon.MAVLink(None).decode(bytearray(raw))


def check_invariants(parser: FrameParser, data: bytes) -> list[ParsedFrame]:
    before = parser.counters()
    frames = parser.parse(data)
    after = parser.counters()
    delta = {k: after[k] - before[k] for k in after}
    assert sum(len(f.raw) for f in frames) + delta["bytes_skipped"] == len(data)
    assert delta["frames_ok"] == len(frames)
    pos = 0
    for f in frames:
        assert isinstance(f, ParsedFrame) and isinstance(f.raw, bytes)
        i = data.find(f.raw, pos)
        assert i >= 0  # frames are disjoint, in order
        pos = i + len(f.raw)
        # every frame we accept is accepted by pymavlink too (CRC, length, layout)
        pm = pm_decode(f.raw)
        assert pm.get_msgId() == f.msg_id
        assert (pm.get_srcSystem(), pm.get_srcComponent(), pm.get_seq()) == (
            f.system_id, f.component_id, f.seq)
        if f.message is not None:
            assert f.msg_id in MSG_CLASSES and f.mavlink_version == 2
            assert_matches_pymavlink(f.message, pm)
        else:
            assert f.msg_id not in MSG_CLASSES or f.mavlink_version == 1
    return frames


# --------------------------------------------------------------------------- constants


@pytest.mark.parametrize("msg_id", sorted(MSG_CLASSES))
def test_layout_matches_pymavlink(msg_id):
    ours, pm = MSG_CLASSES[msg_id]
    assert pm.id == msg_id
    assert wire.CRC_EXTRA[msg_id] == pm.crc_extra == wire.crc_extra_for(msg_id)
    assert list(ours._fields) == pm.fieldnames
    struct_ = {115: wire._S_HSQ, 107: wire._S_SENS, 93: wire._S_ACT}[msg_id]
    assert struct_.format == pm.unpacker.format


def test_crc_extra_table_covers_common_dialect():
    for msg_id, cls in mavcommon.mavlink_map.items():
        assert wire.crc_extra_for(msg_id) == cls.crc_extra
    assert wire.crc_extra_for(0xFFFFFF) is None


def test_crc_table_fold_matches_fastcrc():
    from fastcrc.crc16 import mcrf4xx

    for crc in (0, 0xFFFF, 0x1234, 0xBEEF):
        for extra in (0, 4, 47, 108, 255):
            tab = wire._EXTRA_TABLES[extra]
            assert (crc >> 8) ^ tab[crc & 0xFF] == mcrf4xx(bytes([extra]), crc)


# --------------------------------------------------------------------------- encode


@PROP
@given(msg=hot_msgs, sysid=u8, compid=u8, seq=st.integers(0, 255))
def test_encode_byte_identical_to_pymavlink(msg, sysid, compid, seq):
    mav = mavcommon.MAVLink(file=None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    enc = Mavlink2Encoder(sysid, compid)
    enc.seq = seq
    ours = fast_encode(enc, msg)
    assert isinstance(ours, bytes)
    assert ours == pm_message(mav, msg).pack(mav, force_mavlink1=False)
    assert enc.seq == (seq + 1) % 256


@PROP_FEW
@given(msgs=st.lists(hot_msgs, min_size=1, max_size=8), sysid=u8, compid=u8,
       seq=st.one_of(st.integers(248, 255), st.integers(0, 255)))
def test_encode_sequence_shared_and_wraps(msgs, sysid, compid, seq):
    mav = mavcommon.MAVLink(file=None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    enc = Mavlink2Encoder(sysid, compid)
    enc.seq = seq
    for msg in msgs:
        assert fast_encode(enc, msg) == pm_send(mav, msg)
        assert enc.seq == mav.seq
    assert enc.seq == (seq + len(msgs)) % 256


def test_sequence_wraps_at_256():
    enc = Mavlink2Encoder(1, 1)
    enc.seq = 254
    msg = HilActuatorControls(1, (0.0,) * 16, 0, 0)
    seqs = [FrameParser().parse(enc.encode_hil_actuator_controls(msg))[0].seq for _ in range(4)]
    assert seqs == [254, 255, 0, 1]


@PROP_FEW
@given(state=hsq_msgs, sensor=sensor_msgs, seq=st.integers(0, 255))
def test_encode_sim_datagram_equals_two_frames(state, sensor, seq):
    a, b = Mavlink2Encoder(7, 200), Mavlink2Encoder(7, 200)
    a.seq = b.seq = seq
    assert a.encode_sim_datagram(state, sensor) == (
        b.encode_hil_state_quaternion(state) + b.encode_hil_sensor(sensor))
    assert a.seq == b.seq


def test_all_zero_payload_keeps_one_byte():
    enc = Mavlink2Encoder(1, 1)
    frame = enc.encode_hil_actuator_controls(HilActuatorControls(0, (0.0,) * 16, 0, 0))
    assert frame[1] == 1 and len(frame) == 13
    mav = mavcommon.MAVLink(None, 1, 1)
    assert frame == mav.hil_actuator_controls_encode(0, [0.0] * 16, 0, 0).pack(mav)


def test_encoder_rejects_bad_ids_and_values_like_pymavlink():
    with pytest.raises(ValueError):
        Mavlink2Encoder(256, 1)
    enc = Mavlink2Encoder(1, 1)
    bad = HilActuatorControls(-1, (0.0,) * 16, 0, 0)
    with pytest.raises(struct.error):
        enc.encode_hil_actuator_controls(bad)
    mav = mavcommon.MAVLink(None, 1, 1)
    with pytest.raises(struct.error):
        pm_message(mav, bad).pack(mav)


# --------------------------------------------------------------------------- decode


@PROP
@given(msg=hot_msgs, sysid=u8, compid=u8, seq=st.integers(0, 255))
def test_decode_matches_pymavlink(msg, sysid, compid, seq):
    mav = mavcommon.MAVLink(file=None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    frame = pm_message(mav, msg).pack(mav)
    parser = FrameParser()
    frames = parser.parse(frame)
    assert len(frames) == 1
    f = frames[0]
    assert (f.msg_id, f.system_id, f.component_id, f.seq) == (msg_id_of(msg), sysid, compid, seq)
    assert f.raw == frame and not f.signed and f.mavlink_version == 2
    assert type(f.message) is type(msg)
    assert_matches_pymavlink(f.message, pm_decode(frame))
    assert parser.frames_ok == 1 and parser.bytes_skipped == 0 and parser.crc_errors == 0


def msg_id_of(msg) -> int:
    return {HilStateQuaternion: 115, HilSensor: 107, HilActuatorControls: 93}[type(msg)]


@PROP_FEW
@given(msg=hot_msgs)
def test_decode_roundtrip_of_own_encoding(msg):
    frame = fast_encode(Mavlink2Encoder(1, 1), msg)
    (f,) = FrameParser().parse(frame)
    # equal after float32 rounding, NaN-safe: compare the re-encoded bytes
    assert fast_encode(Mavlink2Encoder(1, 1), f.message) == frame


def test_decode_payload_longer_than_known_is_cut_like_pymavlink():
    # a (future) sender with extra extension bytes: pymavlink ignores the tail
    msg = HilSensor(5, *([1.5] * 13), 3, 9)
    payload = wire._S_SENS.pack(*msg) + b"\x07\x08"
    frame = _make_v2_frame(107, payload, seq=3, sysid=2, compid=3)
    (f,) = FrameParser().parse(frame)
    assert f.message == msg
    assert_matches_pymavlink(f.message, pm_decode(frame))


@PROP_FEW
@given(state=hsq_msgs, sensor=sensor_msgs, seq=st.integers(0, 255))
def test_sim_datagram_parses_to_two_frames_in_order(state, sensor, seq):
    mav = mavcommon.MAVLink(None, srcSystem=1, srcComponent=200)
    mav.seq = seq
    datagram = pm_send(mav, state) + pm_send(mav, sensor)
    parser = FrameParser()
    frames = parser.parse(datagram)
    assert [f.msg_id for f in frames] == [115, 107]
    assert [f.seq for f in frames] == [seq, (seq + 1) % 256]
    assert frames[0].raw + frames[1].raw == datagram
    pm_msgs = mavcommon.MAVLink(None).parse_buffer(datagram)
    for f, pm in zip(frames, pm_msgs):
        assert_matches_pymavlink(f.message, pm)
    assert parser.frames_ok == 2 and parser.bytes_skipped == 0


def test_heartbeat_returned_raw_and_accepted_by_pymavlink():
    mav = mavcommon.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = mav.heartbeat_encode(
        mavcommon.MAV_TYPE_QUADROTOR, mavcommon.MAV_AUTOPILOT_PX4, 0x81, 0, mavcommon.MAV_STATE_ACTIVE
    ).pack(mav)
    mav.seq += 1
    act = pm_send(mav, HilActuatorControls(10, (0.5,) * 4 + (0.0,) * 12, 0x81, 0))
    frames = FrameParser().parse(hb + act)
    assert [(f.msg_id, f.message is None) for f in frames] == [(0, True), (93, False)]
    assert frames[0].raw == hb
    msgs = mavcommon.MAVLink(None).parse_buffer(frames[0].raw)
    assert len(msgs) == 1 and msgs[0].get_type() == "HEARTBEAT"
    assert msgs[0].type == mavcommon.MAV_TYPE_QUADROTOR and msgs[0].base_mode == 0x81


def _signing_mav(sysid=1, compid=1) -> mavcommon.MAVLink:
    mav = mavcommon.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key = KEY
    mav.signing.link_id = 5
    mav.signing.timestamp = 123_456_789
    mav.signing.sign_outgoing = True
    return mav


@PROP_FEW
@given(msg=hot_msgs)
def test_signed_frames_parse_and_are_flagged(msg):
    mav = _signing_mav()
    frame = pm_message(mav, msg).pack(mav)
    assert frame[2] & 0x01
    parser = FrameParser()
    (f,) = parser.parse(frame)
    assert f.signed and f.raw == frame and len(frame) == 12 + frame[1] + 13
    assert parser.signed_frames == 1 and parser.frames_ok == 1
    assert_matches_pymavlink(f.message, pm_decode(frame))
    rx = mavcommon.MAVLink(None)
    rx.signing.secret_key = KEY
    (pm,) = rx.parse_buffer(f.raw)  # raises MAVError on a bad signature
    assert rx.signing.goodsig_count == 1 and pm.get_msgId() == f.msg_id


def test_signed_heartbeat_raw():
    mav = _signing_mav()
    hb = mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav)
    parser = FrameParser()
    (f,) = parser.parse(hb + b"\x00\x01")
    assert f.signed and f.message is None and f.raw == hb and parser.bytes_skipped == 2


def test_corrupted_crc_counted_and_skipped():
    mav = mavcommon.MAVLink(None, 1, 200)
    s = HilSensor(1, *([2.0] * 13), 0x1FFF, 0)
    q = HilStateQuaternion(1, (1.0, 0.0, 0.0, 0.0), 0.1, 0.2, 0.3, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11)
    f1, f2 = pm_send(mav, q), pm_send(mav, s)
    for i in [12, len(f1) - 1, len(f1) - 2, 3]:  # payload, crc hi, crc lo, seq
        bad = bytearray(f1)
        bad[i] ^= 0x10
        parser = FrameParser()
        frames = parser.parse(bytes(bad) + f2)
        assert [f.msg_id for f in frames] == [107], i
        assert parser.crc_errors >= 1 and parser.bytes_skipped == len(f1)
    # corrupted second frame: first still decoded
    bad2 = bytearray(f2)
    bad2[20] ^= 0x01
    parser = FrameParser()
    assert [f.msg_id for f in parser.parse(f1 + bytes(bad2))] == [115]
    assert parser.crc_errors == 1


def _make_v2_frame(msg_id, payload, seq=0, sysid=1, compid=1, iflags=0, extra=None):
    extra = wire.crc_extra_for(msg_id) if extra is None else extra
    hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), iflags, 0, seq, sysid, compid,
                      msg_id & 0xFFFF, msg_id >> 16)
    from fastcrc.crc16 import mcrf4xx
    crc = mcrf4xx(hdr[1:] + payload + bytes([extra]), 0xFFFF)
    return hdr + payload + struct.pack("<H", crc)


def test_unknown_msg_id_and_bad_incompat_flags_skipped():
    good = fast_encode(Mavlink2Encoder(1, 1), HilActuatorControls(3, (1.0,) * 16, 1, 2))
    unknown = _make_v2_frame(0xABCDE, b"\x01\x02\x03", extra=77)
    badflags = _make_v2_frame(0, b"\x01" * 9, iflags=0x02)
    parser = FrameParser()
    frames = parser.parse(unknown + badflags + good)
    assert [f.msg_id for f in frames] == [93]
    assert parser.unknown_msg_ids == 1 and parser.bad_incompat_flags == 1
    assert parser.bytes_skipped == len(unknown) + len(badflags)


def test_mavlink1_frames_returned_raw():
    mav = mavcommon.MAVLink(None, srcSystem=3, srcComponent=4)
    hb1 = mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav, force_mavlink1=True)
    mav.seq = 9
    sens1 = pm_message(mav, HilSensor(1, *([1.0] * 13), 7, 0)).pack(mav, force_mavlink1=True)
    assert hb1[0] == 0xFE and sens1[0] == 0xFE
    parser = FrameParser()
    frames = parser.parse(hb1 + sens1)
    assert [(f.msg_id, f.seq, f.message, f.mavlink_version) for f in frames] == [
        (0, 0, None, 1), (107, 9, None, 1)]
    assert (frames[0].system_id, frames[0].component_id) == (3, 4)
    assert parser.mavlink1_frames == 2 and parser.frames_ok == 2
    assert not frames[0].signed
    assert mavcommon.MAVLink(None).parse_buffer(frames[1].raw)[0].get_type() == "HIL_SENSOR"


def test_truncated_datagram_every_cut():
    mav = mavcommon.MAVLink(None, 1, 1)
    frame = pm_send(mav, HilSensor(1, *([-3.25] * 13), 0xFF, 1))
    for cut in range(len(frame)):
        parser = FrameParser()
        assert parser.parse(frame[:cut]) == []
        assert parser.bytes_skipped == cut


def test_accepts_bytearray_and_memoryview():
    frame = fast_encode(Mavlink2Encoder(1, 1), HilActuatorControls(3, (1.0,) * 16, 1, 2))
    for data in (bytearray(frame), memoryview(frame)):
        (f,) = FrameParser().parse(data)
        assert f.raw == frame and type(f.raw) is bytes


# --------------------------------------------------------------------------- robustness


@PROP
@given(data=st.binary(max_size=400))
def test_garbage_never_raises(data):
    check_invariants(FrameParser(), data)


# bytes that look like frame starts, to stress resynchronisation
marker_heavy = st.lists(st.sampled_from([0xFD, 0xFE, 0x00, 0x01, 0xFF, 0x09]), max_size=300).map(bytes)


@PROP_FEW
@given(data=marker_heavy)
def test_marker_heavy_garbage_never_raises(data):
    check_invariants(FrameParser(), data)


@st.composite
def valid_frames(draw):
    """A list of valid frames: hot messages (some signed) and HEARTBEATs, v2 and v1."""
    kinds = draw(st.lists(st.sampled_from(["hot", "hot", "signed", "hb", "hb1"]), min_size=1, max_size=5))
    mav = mavcommon.MAVLink(None, srcSystem=draw(u8), srcComponent=draw(u8))
    smav = _signing_mav()
    out = []
    for k in kinds:
        if k == "hot":
            out.append(pm_send(mav, draw(hot_msgs)))
        elif k == "signed":
            out.append(pm_message(smav, draw(hot_msgs)).pack(smav))
        else:
            out.append(mav.heartbeat_encode(2, 12, draw(u8), draw(u32), 4).pack(
                mav, force_mavlink1=(k == "hb1")))
    return out


no_marker_garbage = st.binary(max_size=20).map(lambda b: b.replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x01"))


@PROP_FEW
@given(frames=valid_frames(), gaps=st.lists(no_marker_garbage, min_size=6, max_size=6))
def test_concatenated_frames_with_garbage_all_recovered(frames, gaps):
    data = b"".join(g + f for g, f in zip(gaps, frames)) + gaps[-1]
    parser = FrameParser()
    got = check_invariants(parser, data)
    assert [f.raw for f in got] == frames
    assert parser.bytes_skipped == sum(len(g) for g in gaps[: len(frames)]) + len(gaps[-1])
    assert parser.signed_frames == sum(1 for f in frames if f[0] == 0xFD and f[2] & 1)


@PROP
@given(frames=valid_frames(), flips=st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 7)), max_size=4),
       cut=st.one_of(st.none(), st.integers(0, 10_000)))
def test_bit_flips_and_truncation_never_raise(frames, flips, cut):
    data = bytearray(b"".join(frames))
    for pos, bit in flips:
        data[pos % len(data)] ^= 1 << bit
    if cut is not None:
        del data[cut % (len(data) + 1):]
    data = bytes(data)
    got = check_invariants(FrameParser(), data)
    if not flips and cut is None:
        assert [f.raw for f in got] == frames


def test_length_fields_past_end_do_not_hide_following_frame():
    good = fast_encode(Mavlink2Encoder(1, 1), HilActuatorControls(3, (1.0,) * 16, 1, 2))
    # a fake 0xFD header claiming 255 bytes of payload, then a real frame
    data = b"\xfd\xff\x00\x00\x00\x01\x01\x00\x00\x00" + good
    parser = FrameParser()
    assert [f.raw for f in parser.parse(data)] == [good]
    assert parser.bytes_skipped == 10


# --------------------------------------------------------------------------- lockstep fast paths
_mutation = st.one_of(
    st.none(),
    st.tuples(st.just("flip"), st.integers(0, 10_000), st.integers(0, 7)),
    st.tuples(st.just("cut"), st.integers(0, 10_000)),
    st.tuples(st.just("append"), st.binary(min_size=1, max_size=20)),
    st.tuples(st.just("prepend"), st.binary(min_size=1, max_size=20)),
    st.tuples(st.just("sign"), st.integers(0, 1)),
)


def _mutate(data: bytes, mutation) -> bytes:
    if mutation is None:
        return data
    d = bytearray(data)
    kind = mutation[0]
    if kind == "flip":
        d[mutation[1] % len(d)] ^= 1 << mutation[2]
    elif kind == "cut":
        del d[mutation[1] % (len(d) + 1):]
    elif kind == "append":
        d += mutation[1]
    elif kind == "prepend":
        d[:0] = mutation[1]
    else:   # mark frame 0 or 1 as signed without a signature
        start = 0 if mutation[1] == 0 or d[0] != 0xFD else 12 + d[1]
        if start < len(d):
            d[start + 2 if start + 2 < len(d) else start] |= 1
    return bytes(d)


def _generic_sim_pair(parser: FrameParser, data: bytes):
    """What the autopilot extracts from a sim datagram through the generic parse()."""
    state = sensor = None
    for f in parser.parse(data):
        if f.msg_id == wire.MSG_ID_HIL_STATE_QUATERNION:
            state = f.message
        elif f.msg_id == wire.MSG_ID_HIL_SENSOR:
            sensor = f.message
    return state, sensor


@PROP
@given(state=hsq_msgs, sensor=sensor_msgs, seq=st.integers(0, 255), mutation=_mutation)
def test_parse_sim_frame_equals_the_generic_parse(state, sensor, seq, mutation):
    enc = Mavlink2Encoder(1, 0)
    enc.seq = seq
    data = _mutate(enc.encode_sim_datagram(state, sensor), mutation)
    fast, generic = FrameParser(), FrameParser()
    got = fast.parse_sim_frame(data)
    if mutation is None:
        assert got is not None           # the datagram the simulator sends takes the fast path
    if got is None:
        assert fast.counters() == FrameParser().counters()   # nothing counted: parse() will
        return
    frames = generic.parse(data)
    assert [f.msg_id for f in frames] == [wire.MSG_ID_HIL_STATE_QUATERNION, wire.MSG_ID_HIL_SENSOR]
    assert sum(len(f.raw) for f in frames) == len(data)
    expected = _generic_sim_pair(FrameParser(), data)
    assert _same_value(tuple(got[0]), tuple(expected[0])) and type(got[0]) is HilStateQuaternion
    assert _same_value(tuple(got[1]), tuple(expected[1])) and type(got[1]) is HilSensor
    assert type(got[0].attitude_quaternion) is tuple
    assert fast.counters() == generic.counters()


# the one-frame fast paths: (messages, component id, encoder, fast parser, message id, type)
_ONE_FRAME_PATHS = {
    "actuator_controls": (act_msgs, 1, "encode_hil_actuator_controls", "parse_actuator_controls",
                          wire.MSG_ID_HIL_ACTUATOR_CONTROLS, HilActuatorControls),
    # the sensor mode's usual datagram (one HIL_SENSOR) by its direct decoder (issue 21)
    "sensor_frame": (sensor_msgs, 0, "encode_hil_sensor", "parse_sensor_frame",
                     wire.MSG_ID_HIL_SENSOR, HilSensor),
}


@pytest.mark.parametrize("path", sorted(_ONE_FRAME_PATHS))
@PROP
@given(data=st.data(), seq=st.integers(0, 255), mutation=_mutation)
def test_one_frame_fast_path_equals_the_generic_parse(path, data, seq, mutation):
    msgs, component, encode, parse_fast, msg_id, msg_type = _ONE_FRAME_PATHS[path]
    enc = Mavlink2Encoder(1, component)
    enc.seq = seq
    datagram = _mutate(getattr(enc, encode)(data.draw(msgs)), mutation)
    fast, generic = FrameParser(), FrameParser()
    got = getattr(fast, parse_fast)(datagram)
    if mutation is None:
        assert got is not None
    if got is None:
        assert fast.counters() == FrameParser().counters()
        return
    (frame,) = generic.parse(datagram)
    assert frame.msg_id == msg_id and len(frame.raw) == len(datagram)
    assert _same_value(tuple(got), tuple(frame.message)) and type(got) is msg_type
    assert all(type(v) in (int, float, tuple) for v in got)   # controls: a tuple, not a list
    assert fast.counters() == generic.counters()


def test_fast_paths_decline_other_shapes():
    enc = Mavlink2Encoder(1, 0)
    state = HilStateQuaternion(1, (1.0, 0.0, 0.0, 0.0), *([0.0] * 3), *([0] * 11))
    sensor = HilSensor(1, *([0.5] * 13), 0x1FFF, 0)
    act = HilActuatorControls(1, (0.5,) * 16, 128, 1)
    parser = FrameParser()
    hsq_only = enc.encode_hil_state_quaternion(state)
    swapped = enc.encode_hil_sensor(sensor) + enc.encode_hil_state_quaternion(state)
    two_answers = enc.encode_hil_actuator_controls(act) * 2
    assert parser.parse_sim_frame(hsq_only) is None
    assert parser.parse_sim_frame(swapped) is None
    assert parser.parse_sim_frame(bytearray(enc.encode_sim_datagram(state, sensor))) is None
    assert parser.parse_actuator_controls(two_answers) is None
    assert parser.parse_actuator_controls(hsq_only) is None
    assert parser.parse_sensor_frame(hsq_only) is None
    assert parser.parse_sensor_frame(enc.encode_sim_datagram(state, sensor)) is None
    assert parser.parse_sensor_frame(enc.encode_hil_sensor(sensor) * 2) is None
    assert parser.counters() == FrameParser().counters()
