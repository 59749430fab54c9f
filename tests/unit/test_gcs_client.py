"""quad-gcs pieces that need no vehicle: value encoding, .params text, modes, CLI usage errors."""

from __future__ import annotations

import io
import math
import os
import socket
import struct
import subprocess
import sys
import threading
import time

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from autopilot.gcs import cli as gcs_cli
from autopilot.gcs.client import GcsClient, GcsTimeout, Telemetry, euler_to_quaternion, resolve_mode
from params.mavlink_codec import (
    ParamSetExact,
    coerce_wire_value,
    decode_mavlink_value,
    encode_mavlink_bytes,
    format_param_value,
    pack_param_value,
    raw_param_value,
    unpack_param_value,
)
from params.qgc_file import ParamFileError, format_qgc, format_qgc_entries, import_qgc, parse_qgc_entries
from params.schema import ParamError, ParamSchema
from params.store import ParamStore
from simlink.contract.frames import euler_to_quaternion as sim_euler_to_quaternion
from simlink.contract.frames import quaternion_to_euler

INT32, REAL32 = mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_REAL32


@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))
def test_quaternion_is_the_vehicles_convention(roll, pitch, yaw):
    q = euler_to_quaternion(roll, pitch, yaw)
    assert q == pytest.approx(sim_euler_to_quaternion(roll, pitch, yaw), abs=1e-12)
    assert quaternion_to_euler(*q) == pytest.approx((roll, pitch, yaw), abs=1e-9)


@given(st.integers(-2**31, 2**31 - 1))
def test_int32_param_set_bytes_are_exact_on_the_wire(value):
    """Even the int32 patterns that are signalling NaNs as a float32 reach the wire intact."""
    sender = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    raw = pack_param_value(value, INT32)
    frame = ParamSetExact(raw, 1, 1, b"NAV_DLL_ACT", INT32).pack(sender)
    msg = mavlink.MAVLink(None).decode(bytearray(frame))
    assert msg.get_type() == "PARAM_SET" and msg.param_id == "NAV_DLL_ACT"
    assert unpack_param_value(raw_param_value(msg), msg.param_type) == value


def test_signalling_nan_pattern_explicitly():
    value = -8388607                              # 0xFF800001: a float32 signalling NaN
    raw = pack_param_value(value, INT32)
    assert raw == struct.pack("<i", value)
    frame = ParamSetExact(raw, 1, 1, b"X", INT32).pack(mavlink.MAVLink(None))
    assert raw in frame


def test_float_values_and_text():
    assert unpack_param_value(pack_param_value("0.31", REAL32), REAL32) == struct.unpack(
        "<f", struct.pack("<f", 0.31))[0]
    assert format_param_value(struct.unpack("<f", struct.pack("<f", 0.31))[0], REAL32) == "0.31"
    assert format_param_value(3, INT32) == "3"
    assert format_param_value(float("nan"), REAL32) == "nan"
    assert math.isnan(unpack_param_value(pack_param_value("nan", REAL32), REAL32))


@pytest.mark.parametrize("value, ptype, message", [
    ("abc", REAL32, "is not a number"),
    ("1.5", INT32, "is not an integer"),
    ("x", INT32, "is not an integer"),
    (True, INT32, "is not a number"),
    (2**31, INT32, "does not fit"),
    ("1e39", REAL32, "outside the float32 range"),
])
def test_bad_values_are_rejected_by_the_codec(value, ptype, message):
    """The shared codec raises the store's errors (the client turns them into ValueError)."""
    with pytest.raises(ParamError, match=message) as info:
        pack_param_value(value, ptype, "P")
    assert info.value.mav_error in (mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE, 7)   # 7: TYPE_MISMATCH


def test_integer_text_forms():
    assert coerce_wire_value("3", INT32) == 3
    assert coerce_wire_value("3.0", INT32) == 3
    assert coerce_wire_value("0x10", INT32) == 16
    assert coerce_wire_value(" -2 ", INT32) == -2


def test_qgc_entries_round_trip_the_vehicles_format():
    store = ParamStore(ParamSchema.load())
    text = format_qgc(store, 3, 1)
    entries = parse_qgc_entries(io.StringIO(text))
    assert [(e.name, e.value, e.param_type) for e in entries] == [
        (d.name, store.get(d.name), int(d.type)) for d in store.schema]
    assert all(e.system_id == 3 and e.component_id == 1 for e in entries)
    assert format_qgc_entries(((e.name, e.value, e.param_type) for e in entries), 3, 1) == text


def test_qgc_parse_lists_every_bad_line():
    text = ("# comment\n1\t1\tA\t1.0\t9\n1\t1\tB\t1.5\t6\n1 1 C 2\n1\t1\tA\t2.0\t9\n"
            "300\t1\tD\t1\t6\n1\t1\tE\t1\t99\n")
    with pytest.raises(ParamFileError) as info:
        parse_qgc_entries(io.StringIO(text))
    assert [p.lineno for p in info.value.problems] == [3, 4, 5, 6, 7]


def test_modes_by_our_name_and_px4s():
    assert resolve_mode("hold") == "hold"
    assert resolve_mode("AUTO.LOITER") == "hold"
    assert resolve_mode("Offboard") == "offboard"
    assert resolve_mode("POSCTL") == "position"
    with pytest.raises(ValueError, match="unknown mode 'bogus'"):
        resolve_mode("bogus")


def test_telemetry_line_groups_gains():
    t = Telemetry(12.5, "hold", True, 1.0, -2.0, 90.0, 0.5, -0.25, -2.0,
                  {"ATT_ROLL_KP": 0.25, "ATT_ROLL_KI": 0.05, "ATT_ROLL_KD": 0.05, "ALT_KP": 4.0})
    line = t.line()
    assert line.startswith("t=12.50s mode=hold ARMED roll=  +1.00 pitch=  -2.00 yaw= +90.00 deg")
    assert "alt=  +2.00 m" in line
    assert "gains(P/I/D) roll=0.25/0.05/0.05 alt=4.0/-/-" in line


@pytest.mark.parametrize("argv", [
    ["mode", "bogus"],
    ["--timeout", "0", "arm"],
    ["takeoff", "nan"],
    ["attitude", "--roll", "95", "--pitch", "0", "--yaw", "0"],
    ["watch", "--count", "0"],
    ["param", "set", "ALT_KP"],
    ["fly"],
])
def test_cli_usage_errors_exit_2_before_connecting(argv, capsys):
    assert gcs_cli.main(["--connect", "udpout:127.0.0.1:9", *argv]) == 2
    assert capsys.readouterr().err.strip()


def test_cli_help_exits_0(capsys):
    assert gcs_cli.main(["--help"]) == 0
    assert "param list" in gcs_cli.__doc__ and "quad-gcs" in capsys.readouterr().out


def test_importing_the_client_leaves_the_environment_alone():
    code = ("import os, autopilot.gcs.client, autopilot.gcs.cli\n"
            "print('MAVLINK20' in os.environ)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          env={k: v for k, v in os.environ.items() if k != "MAVLINK20"}, check=True)
    assert done.stdout.strip() == "False"


def test_deadlines_follow_the_injected_clock():
    """A simulated clock times the discovery: nobody answers, and the client gives up after
    attempts × timeout of *its* clock, not of the wall clock."""
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    now = [1000.0]
    slept = []

    def clock() -> float:
        now[0] += 0.25          # every look at the clock costs a quarter second
        return now[0]

    client = GcsClient(f"udpout:127.0.0.1:{silent.getsockname()[1]}", timeout_s=2.0, retries=1,
                       clock=clock, sleep=slept.append)
    started = time.monotonic()
    try:
        with pytest.raises(GcsTimeout, match="after 4 s"):
            client.connect()
    finally:
        client.close()
        silent.close()
    assert now[0] - 1000.0 >= 4.0
    assert time.monotonic() - started < 3.0        # far less than the 4 s it waited in its time
    assert client.conn is None
@given(st.integers(-2**31, 2**31 - 1))
def test_the_vehicle_decodes_what_the_ground_station_sends(value):
    """One codec at both ends: a GCS PARAM_SET frame decodes on the vehicle to the value sent."""
    defn = ParamSchema.load()["MAV_SYS_ID"]       # INT32
    raw = pack_param_value(value, INT32)
    assert raw == encode_mavlink_bytes(defn, value)
    msg = mavlink.MAVLink(None).decode(bytearray(ParamSetExact(raw, 1, 1, b"MAV_SYS_ID", INT32)
                                                 .pack(mavlink.MAVLink(None))))
    assert decode_mavlink_value(defn, raw_param_value(msg), msg.param_type) == value


def test_ground_station_and_vehicle_read_a_params_file_alike():
    """One line parser: the GCS (no schema) and the vehicle's importer reject the same form errors."""
    text = "1\t1\tALT_KP\t4.0\t9\n1 1 POS_KP\n300\t1\tPOS_KD\t0.5\t9\n1\t1\tALT_KI\tx\t9\n1\t1\tALT_KP\t4.5\t9\n"
    with pytest.raises(ParamFileError) as gcs:
        parse_qgc_entries(io.StringIO(text))
    with pytest.raises(ParamFileError) as vehicle:
        import_qgc(ParamStore(ParamSchema.load()), io.StringIO(text))
    assert [p.lineno for p in gcs.value.problems] == [p.lineno for p in vehicle.value.problems] == [2, 3, 4, 5]
    assert [p.reason for p in gcs.value.problems] == [p.reason for p in vehicle.value.problems]


class _StreamingVehicle:
    """A vehicle on a loopback socket that streams ATTITUDE every 5 ms and answers a
    PARAM_REQUEST_READ only after 0.2 s (a slow param server): enough to watch what a
    subscriber sees while the client waits."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.005)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.stop = False
        self.thread = threading.Thread(target=self.run, daemon=True)

    def run(self) -> None:
        peer, reply_at, t_ms = None, None, 0
        parser = mavlink.MAVLink(None)
        while not self.stop:
            try:
                data, peer = self.sock.recvfrom(65535)
                for msg in parser.parse_buffer(data) or []:
                    if msg.get_type() == "PARAM_REQUEST_READ" and reply_at is None:
                        reply_at = time.monotonic() + 0.2
            except (TimeoutError, OSError):
                pass
            if peer is None:
                continue
            t_ms += 5
            frames = [self.mav.heartbeat_encode(2, 12, 157, 0, 4),
                      self.mav.attitude_encode(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)]
            if reply_at is not None and time.monotonic() >= reply_at:
                frames.append(self.mav.param_value_encode(b"MC_ROLLRATE_P", 0.15, 9, 1, 0))
                reply_at = math.inf
            for frame in frames:
                self.sock.sendto(frame.pack(self.mav), peer)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop = True
        self.thread.join(2.0)
        self.sock.close()


def test_subscribers_see_the_telemetry_that_arrives_while_a_request_waits():
    """The public subscription API (what the ground tuner builds on instead of overriding the
    client's private receive path): every ATTITUDE reaches the subscriber during the 0.2 s a
    PARAM_REQUEST_READ waits, and the poll hook runs at its period throughout."""
    seen, hooks = [], []
    with _StreamingVehicle() as vehicle, \
            GcsClient(f"udpout:127.0.0.1:{vehicle.port}", timeout_s=1.0) as client:
        subscription = client.subscribe(lambda m: seen.append(m.time_boot_ms), ("ATTITUDE",))
        hook = client.add_poll_hook(lambda: hooks.append(time.monotonic()), 0.02)
        assert client.param_get("MC_ROLLRATE_P").value == pytest.approx(0.15)
        during = len(seen)
        client.unsubscribe(subscription)
        client.remove_poll_hook(hook)
        client.poll(0.05)
    assert during >= 20 and seen == sorted(seen)            # ~40 in 0.2 s, none lost to the wait
    assert len(seen) == during                              # none after unsubscribe
    assert len(hooks) >= 5 and max(b - a for a, b in zip(hooks, hooks[1:])) < 0.1


def test_a_poll_hook_that_raises_ends_the_wait():
    with _StreamingVehicle() as vehicle, \
            GcsClient(f"udpout:127.0.0.1:{vehicle.port}", timeout_s=1.0) as client:
        def watchdog():
            raise KeyboardInterrupt
        client.add_poll_hook(watchdog, 0.01)
        with pytest.raises(KeyboardInterrupt):
            client.param_get("MC_ROLLRATE_P")


def test_udpout_discovery_timeout_says_to_listen_instead():
    """PX4 answers only its first UDP partner: the error names the fix (issue 19)."""
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    client = GcsClient(f"udpout:127.0.0.1:{silent.getsockname()[1]}", timeout_s=0.1, retries=0)
    try:
        with pytest.raises(GcsTimeout, match="udpin:0.0.0.0:14550"):
            client.connect()
    finally:
        client.close()
        silent.close()
