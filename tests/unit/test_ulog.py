"""The ULog encoder (autopilot/logger/ulog.py) read back by pyulog, the parser Flight Review
and the PX4 tools use: every topic and field, info, params, defaults, logged texts."""

from __future__ import annotations

import io
import math
import struct

import numpy as np
import pytest

from autopilot.logger import topics, ulog

pyulog = pytest.importorskip("pyulog", reason="pyulog (the [test] extra) reads the logs")

START_US = 1_000


def parse(data: bytes):
    return pyulog.ULog(io.BytesIO(data))


def field_names(topic: ulog.Topic) -> list[str]:
    """The columns pyulog makes of a topic: arrays spelled out as ``name[i]``."""
    names = []
    for type_text, name in topic.fields:
        count = int(type_text.split("[")[1][:-1]) if "[" in type_text else 0
        names += [f"{name}[{i}]" for i in range(count)] if count else [name]
    return names


def sample_values(topic: ulog.Topic, k: int) -> list:
    """Distinct, exactly representable values for every field but the timestamp (sample k)."""
    values = []
    for index, (type_text, _name) in enumerate(topic.fields[1:], start=1):
        base = type_text.split("[")[0]
        count = int(type_text.split("[")[1][:-1]) if "[" in type_text else 1
        for i in range(count):
            seed = 7 * k + 3 * index + i
            if base == "float":
                values.append(seed * 0.25 - 4.0)          # exact in float32
            elif base == "double":
                values.append(47.397742 + seed * 1e-9)     # needs double precision
            elif base == "bool":
                values.append(seed % 2 == 1)
            elif base.startswith("uint"):
                values.append(seed % 200)
            else:
                values.append(seed % 100 - 50)
    return values


def log_of_every_topic(samples: int = 3) -> bytes:
    parts = [ulog.file_header(START_US), ulog.flag_bits()]
    parts += [topic.format_message() for topic in topics.TOPICS]
    parts += [topic.subscription(msg_id) for msg_id, topic in enumerate(topics.TOPICS)]
    for k in range(samples):
        for msg_id, topic in enumerate(topics.TOPICS):
            parts.append(topic.packer(msg_id)(START_US + 1000 * k, *sample_values(topic, k)))
    return b"".join(parts)


def test_the_header_is_ulog_version_1_with_the_start_time():
    header = ulog.file_header(123_456)
    assert header[:7] == b"ULog\x01\x12\x35" and header[7] == 1
    assert struct.unpack("<Q", header[8:]) == (123_456,)
    log = parse(log_of_every_topic())
    assert log.start_timestamp == START_US
    assert not log.file_corruption


def test_every_topic_and_field_reads_back():
    log = parse(log_of_every_topic(samples=3))
    assert sorted(d.name for d in log.data_list) == sorted(t.name for t in topics.TOPICS)
    for topic in topics.TOPICS:
        data = log.get_dataset(topic.name).data
        assert list(data) == field_names(topic), topic.name
        assert list(data["timestamp"]) == [START_US, START_US + 1000, START_US + 2000]
        for k in range(3):
            got = [data[name][k] for name in field_names(topic)[1:]]
            want = sample_values(topic, k)
            for name, g, w in zip(field_names(topic)[1:], got, want):
                if isinstance(w, float):
                    assert g == pytest.approx(w, rel=1e-15, abs=0), (topic.name, name)
                else:
                    assert g == w, (topic.name, name)


def test_floats_are_float32_and_nan_survives():
    topic = ulog.Topic("probe", (("uint64_t", "timestamp"), ("float", "x"), ("double", "y")))
    data = b"".join([ulog.file_header(0), ulog.flag_bits(), topic.format_message(),
                     topic.subscription(0), topic.packer(0)(5, 0.1, 0.1),
                     topic.packer(0)(6, math.nan, -math.inf)])
    column = parse(data).get_dataset("probe").data
    assert column["x"][0] == np.float32(0.1) and column["y"][0] == 0.1
    assert math.isnan(column["x"][1]) and column["y"][1] == -math.inf


def test_info_messages_strings_and_numbers():
    data = b"".join([ulog.file_header(0), ulog.flag_bits(),
                     ulog.info_message("sys_name", "PX4"),
                     ulog.info_message("sys_uuid", "Zürich-1"),
                     ulog.info_message("ver_sw_release", 0x01100000, "uint32_t"),
                     ulog.info_message("time_ref_utc", -3600, "int32_t")])
    info = parse(data).msg_info_dict
    assert info == {"sys_name": "PX4", "sys_uuid": "Zürich-1", "ver_sw_release": 0x01100000,
                    "time_ref_utc": -3600}
    assert parse(data).get_version_info() == (1, 16, 0, 0)


def test_initial_and_changed_params_and_their_defaults():
    topic = topics.VEHICLE_STATUS
    data = b"".join([
        ulog.file_header(0), ulog.flag_bits(compat=ulog.COMPAT_DEFAULT_PARAMETERS),
        topic.format_message(),
        ulog.parameter_message("MAV_SYS_ID", 3), ulog.parameter_message("ATT_ROLL_KP", 0.3),
        ulog.parameter_default_message("MAV_SYS_ID", 1),
        ulog.parameter_default_message("ATT_ROLL_KP", 1.0, ulog.DEFAULT_SYSTEM | ulog.DEFAULT_CURRENT_SETUP),
        topic.subscription(0), topic.packer(0)(2_000_000, *sample_values(topic, 0)),
        ulog.parameter_message("ATT_ROLL_KP", 0.45)])
    log = parse(data)
    assert log.initial_parameters["MAV_SYS_ID"] == 3
    assert isinstance(log.initial_parameters["MAV_SYS_ID"], int)
    assert log.initial_parameters["ATT_ROLL_KP"] == pytest.approx(0.3, rel=1e-7)
    # a change is stamped with the last sample's time
    assert [(t, n) for t, n, _ in log.changed_parameters] == [(2_000_000, "ATT_ROLL_KP")]
    assert log.changed_parameters[0][2] == pytest.approx(0.45, rel=1e-7)
    assert log.get_default_parameters(0) == {"MAV_SYS_ID": 1, "ATT_ROLL_KP": 1.0}
    assert log.get_default_parameters(1) == {"ATT_ROLL_KP": 1.0}


def test_logged_texts_keep_level_time_and_text():
    data = b"".join([ulog.file_header(0), ulog.flag_bits(),
                     ulog.logging_message(6, 1500, "Armed (hold)"),
                     ulog.logging_message(2, 2500, "Failsafe: geofence"),
                     ulog.logging_message(99, 2600, "clamped"),
                     ulog.logging_message(4, 2700, "é" * 600),        # 1200 bytes of UTF-8
                     ulog.sync_message()])
    log = parse(data)
    texts = [(m.log_level_str(), m.timestamp, m.message) for m in log.logged_messages]
    assert texts[:3] == [("INFO", 1500, "Armed (hold)"), ("CRITICAL", 2500, "Failsafe: geofence"),
                         ("DEBUG", 2600, "clamped")]
    assert texts[3][2] == "é" * (ulog.MAX_TEXT_BYTES // 2)     # cut at a character boundary
    assert not log.file_corruption


def test_a_log_cut_after_any_whole_message_parses():
    """What the log protocol serves of a log being written: its first N whole messages."""
    data = log_of_every_topic(samples=2)
    boundaries, offset = [], 16
    while offset < len(data):
        offset += 3 + struct.unpack_from("<H", data, offset)[0]
        boundaries.append(offset)
    for cut in boundaries[len(topics.TOPICS) * 2:]:     # past the definitions
        log = parse(data[:cut])
        assert not log.file_corruption, cut


@pytest.mark.parametrize("name, fields", [
    ("bad name", (("uint64_t", "timestamp"),)),
    ("probe", (("float", "x"), ("uint64_t", "timestamp"))),          # timestamp not first
    ("probe", (("uint64_t", "timestamp"), ("float64", "x"))),        # not a ULog type
    ("probe", (("uint64_t", "timestamp"), ("float[0]", "x"))),
    ("probe", (("uint64_t", "timestamp"), ("float", "x;y"))),
    ("probe", (("uint64_t", "timestamp"), ("float", "x"), ("bool", "x"))),
])
def test_formats_ulog_cannot_carry_are_refused(name, fields):
    with pytest.raises(ulog.UlogFormatError):
        ulog.Topic(name, fields)


def test_bad_info_and_param_values_are_refused():
    with pytest.raises(ulog.UlogFormatError):
        ulog.info_message("ver_sw_release", 7)                   # a number needs its type
    with pytest.raises(ulog.UlogFormatError):
        ulog.info_message("time_ref_utc", 2**40, "int32_t")
    with pytest.raises(ulog.UlogFormatError):
        ulog.parameter_message("NOT A NAME", 1)
