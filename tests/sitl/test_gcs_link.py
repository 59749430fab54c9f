"""The autopilot as a MAVLink vehicle for ground stations: real processes, pymavlink GCS."""

from __future__ import annotations

import math
import struct
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

from autopilot.sitl.supervisor import Supervisor
from autopilot.testing.live_vehicle import LiveVehicle
from params.qgc_file import import_qgc
from params.schema import ParamSchema
from params.store import ParamStore

MAV = mavutil.mavlink
N_PARAMS = len(ParamSchema.load())


@pytest.fixture
def vehicle(procs, tmp_path):
    return LiveVehicle(procs, tmp_path / "vehicle")


@pytest.fixture(scope="module")
def _ground_vehicle(tmp_path_factory):
    """One vehicle on the ground for the tests that only read it or are refused (a refused
    PARAM_SET changes nothing, which those tests check): a process pair per worker for the
    module, not one per test. Its PIDs are killed at the module's end, whatever the outcome."""
    registry = Supervisor()
    try:
        # paced at real time: it idles between its tests, and a free-running lockstep would
        # spend a core on that
        yield LiveVehicle(registry, tmp_path_factory.mktemp("ground-vehicle"), speed_factor=1.0)
    finally:
        registry.cleanup()


@pytest.fixture
def ground_vehicle(_ground_vehicle):
    """The module's ground vehicle, with what earlier tests left unread discarded."""
    _ground_vehicle.drain()
    return _ground_vehicle


def test_heartbeat_declares_px4_quadrotor(ground_vehicle):
    vehicle = ground_vehicle
    hb = vehicle.recv("HEARTBEAT", 5, lambda m: m.get_srcSystem() == 1)
    assert hb is not None
    assert hb.get_srcComponent() == 1
    assert hb.autopilot == MAV.MAV_AUTOPILOT_PX4 and hb.type == MAV.MAV_TYPE_QUADROTOR
    assert hb.base_mode & MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
    # PX4 custom_mode: AUTO (4) / LOITER (3) — on the ground, disarmed, waiting
    assert (hb.custom_mode >> 16) & 0xFF == 4 and (hb.custom_mode >> 24) & 0xFF == 3


def test_param_list_is_complete_and_indexed(ground_vehicle):
    vehicle = ground_vehicle
    assert vehicle.recv("HEARTBEAT", 5) is not None
    t0 = time.perf_counter()
    vehicle.gcs.mav.param_request_list_send(1, 1)
    seen = {}
    while len(seen) < N_PARAMS:
        msg = vehicle.recv("PARAM_VALUE", 3, heartbeat=False)
        assert msg is not None, f"only {len(seen)} of {N_PARAMS} params arrived"
        assert msg.param_count == N_PARAMS
        seen[msg.param_index] = msg.param_id
    elapsed = time.perf_counter() - t0
    assert sorted(seen) == list(range(N_PARAMS))
    assert list(seen[i] for i in range(N_PARAMS)) == sorted(seen.values())  # PX4: sorted names
    print(f"param list: {N_PARAMS} params in {elapsed * 1000:.1f} ms")


def test_param_read_by_name_and_index_int_bytewise(ground_vehicle):
    vehicle = ground_vehicle
    vehicle.gcs.mav.param_request_read_send(1, 1, b"ALT_KP", -1)
    msg = vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "ALT_KP")
    assert msg is not None and msg.param_type == MAV.MAV_PARAM_TYPE_REAL32
    index = msg.param_index
    vehicle.gcs.mav.param_request_read_send(1, 1, b"", index)
    again = vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_index == index)
    assert again.param_id == "ALT_KP" and again.param_value == msg.param_value
    # INT32 is bytewise-encoded in the float field (PX4 convention, declared in capabilities)
    vehicle.gcs.mav.param_request_read_send(1, 1, b"MAV_SYS_ID", -1)
    sysid = vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "MAV_SYS_ID")
    assert sysid.param_type == MAV.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", sysid.param_value))[0] == 1
    vehicle.gcs.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    err = vehicle.recv("PARAM_ERROR", 3)
    assert err is not None and err.error == MAV.MAV_PARAM_ERROR_DOES_NOT_EXIST


def _value(vehicle, name):
    vehicle.gcs.mav.param_request_read_send(1, 1, name.encode(), -1)
    return vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == name).param_value


@pytest.mark.parametrize("name, value, ptype, error", [
    ("NO_SUCH_PARAM", 1.0, 9, "DOES_NOT_EXIST"),
    ("ALT_KP", float("nan"), 9, "VALUE_OUT_OF_RANGE"),
    ("ALT_KP", float("inf"), 9, "VALUE_OUT_OF_RANGE"),
    ("ALT_KP", 1e6, 9, "VALUE_OUT_OF_RANGE"),
    ("ALT_KP", -1.0, 9, "VALUE_OUT_OF_RANGE"),
    ("ALT_KP", 3.0, 6, "TYPE_MISMATCH"),
    ("SYS_PARAM_VER", struct.unpack("<f", struct.pack("<i", 2))[0], 6, "READ_ONLY"),
    ("NAV_DLL_ACT", struct.unpack("<f", struct.pack("<i", 4))[0], 6, "VALUE_OUT_OF_RANGE"),
])
def test_param_set_errors_change_nothing(ground_vehicle, name, value, ptype, error):
    vehicle = ground_vehicle
    before = None if name == "NO_SUCH_PARAM" else _value(vehicle, name)
    vehicle.param_set(name, value, ptype)
    err = vehicle.recv("PARAM_ERROR", 3, lambda m: m.param_id == name)
    assert err is not None
    code = getattr(MAV, f"MAV_PARAM_ERROR_{error}", 7)   # TYPE_MISMATCH (7) is newer than pymavlink
    assert err.error == code
    if before is not None:
        # the unchanged value is re-sent, and it really is unchanged
        echo = vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == name)
        assert struct.pack("<f", echo.param_value) == struct.pack("<f", before)
        assert struct.pack("<f", _value(vehicle, name)) == struct.pack("<f", before)
    # the vehicle is still alive and flying its loop
    assert vehicle.recv("HEARTBEAT", 3) is not None


def echoes_of_set(vehicle, name: str, value: float) -> list:
    """The PARAM_VALUEs of ``name`` a PARAM_SET brings back: everything before the answer to a
    PARAM_REQUEST_READ of another param sent right after it (one sender, one socket: the
    vehicle answers in order)."""
    vehicle.drain()
    vehicle.param_set(name, value)
    vehicle.gcs.mav.param_request_read_send(1, 1, b"SYS_PARAM_VER", -1)
    echoes = []
    while True:
        msg = vehicle.recv("PARAM_VALUE", 3)
        assert msg is not None, "no answer to the read"
        if msg.param_id == "SYS_PARAM_VER":
            return echoes
        if msg.param_id == name:
            echoes.append(msg)


def test_param_set_echoes_once_and_persists_across_restart(vehicle):
    (echo,) = echoes_of_set(vehicle, "ATT_ROLL_KP", 0.31)
    assert echo.param_value == pytest.approx(0.31, abs=1e-7)
    # the same value again: still exactly one echo (nothing changed, so it goes to the sender)
    (again,) = echoes_of_set(vehicle, "ATT_ROLL_KP", 0.31)
    assert again.param_value == echo.param_value
    store = ParamStore(ParamSchema.load())
    import_qgc(store, vehicle.param_file)
    assert store.get("ATT_ROLL_KP") == pytest.approx(0.31, abs=1e-7)
    vehicle.stop_autopilot()
    vehicle.start_autopilot()
    assert _value(vehicle, "ATT_ROLL_KP") == pytest.approx(0.31, abs=1e-7)


def test_commands_arm_takeoff_land(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=3.0)
    assert vehicle.recv("HEARTBEAT", 5) is not None
    ack = vehicle.command(MAV.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7))
    assert ack.result == MAV.MAV_RESULT_TEMPORARILY_REJECTED      # not armed yet
    assert vehicle.command(12345).result == MAV.MAV_RESULT_UNSUPPORTED
    assert vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == MAV.MAV_RESULT_ACCEPTED
    hb = vehicle.recv("HEARTBEAT", 3, lambda m: m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb is not None
    # NaN altitude = MIS_TAKEOFF_ALT (2.5 m), as MAVSDK sends it
    assert vehicle.command(MAV.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)).result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.wait_altitude(2.5, 0.2, 20) is not None
    assert vehicle.command(MAV.MAV_CMD_NAV_LAND).result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.recv("STATUSTEXT", 30, lambda m: m.text == "Landing detected") is not None
    landed = vehicle.recv("HEARTBEAT", 30,
                          lambda m: not m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)
    assert landed is not None, "did not disarm after landing"


def test_arming_refused_without_sim_link(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", with_sim=False)
    ack = vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == MAV.MAV_RESULT_TEMPORARILY_REJECTED
    text = vehicle.recv("STATUSTEXT", 3, lambda m: "Arming denied" in m.text)
    assert text is not None and text.severity == MAV.MAV_SEVERITY_CRITICAL


def test_message_interval_request_message_and_capabilities(vehicle):
    # the requested message comes first, then the COMMAND_ACK
    vehicle.gcs.mav.command_long_send(1, 1, MAV.MAV_CMD_REQUEST_MESSAGE, 0,
                                      MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    version = vehicle.recv("AUTOPILOT_VERSION", 3)
    ack = vehicle.recv("COMMAND_ACK", 3)
    assert ack.command == MAV.MAV_CMD_REQUEST_MESSAGE and ack.result == MAV.MAV_RESULT_ACCEPTED
    for cap in (MAV.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
                MAV.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
                MAV.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET):
        assert version.capabilities & cap
    assert vehicle.command(MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1).result == MAV.MAV_RESULT_ACCEPTED
    # stop ATTITUDE, then it no longer arrives; restore it at 50 Hz
    ack = vehicle.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_ATTITUDE, -1)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    # none for 1 s of simulated time (LOCAL_POSITION_NED's clock), once the ones already sent
    # before the change are read
    first = vehicle.recv("LOCAL_POSITION_NED", 3)
    late = []
    while True:
        msg = vehicle.recv(["ATTITUDE", "LOCAL_POSITION_NED"], 3)
        assert msg is not None
        if msg.get_type() == "ATTITUDE":
            late.append(msg)
        elif msg.time_boot_ms - first.time_boot_ms >= 1000:
            break
    assert not [m for m in late if m.time_boot_ms > first.time_boot_ms], "ATTITUDE still streamed"
    ack = vehicle.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_ATTITUDE, 20000)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.recv("ATTITUDE", 3) is not None
    assert vehicle.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, 99999, 1000).result == MAV.MAV_RESULT_UNSUPPORTED


def test_ftp_is_answered_with_nak(ground_vehicle):
    vehicle = ground_vehicle
    payload = bytearray(251)
    struct.pack_into("<HBBBBB", payload, 0, 7, 0, 15, 0, 0, 0)   # OpenFileRO
    vehicle.gcs.mav.file_transfer_protocol_send(0, 1, 1, payload)
    reply = vehicle.recv("FILE_TRANSFER_PROTOCOL", 3)
    assert reply is not None
    seq, _session, opcode, _size, req_opcode = struct.unpack_from("<HBBBB", bytes(reply.payload))
    assert seq == 8 and opcode == 129 and req_opcode == 15     # NAK of OpenFileRO


def test_tlog_is_readable_by_mavlogdump(vehicle):
    assert vehicle.recv("ATTITUDE", 5) is not None
    vehicle.stop_autopilot()
    tlog = vehicle.workdir / "flight.tlog"
    out = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types",
                          "HEARTBEAT,ATTITUDE", str(tlog)],
                         capture_output=True, text=True, timeout=60)
    if out.returncode != 0 or not out.stdout:
        pytest.fail(f"mavlogdump failed: {out.stderr[-500:]}")
    assert "HEARTBEAT" in out.stdout and "ATTITUDE" in out.stdout


def test_tlog_holds_each_message_once(vehicle):
    """The .tlog is the GCS link's record: every ATTITUDE once, at the stream's 20 Hz."""
    vehicle.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_ATTITUDE, 50_000)
    first = vehicle.recv("ATTITUDE", 5)
    assert first is not None
    assert vehicle.recv("ATTITUDE", 10, lambda m: m.time_boot_ms >= first.time_boot_ms + 3000) is not None
    vehicle.stop_autopilot()
    log = mavutil.mavlink_connection(str(vehicle.workdir / "flight.tlog"))
    stamps = []
    while (m := log.recv_match(type="ATTITUDE")) is not None:
        stamps.append(m.time_boot_ms)
    assert len(stamps) == len(set(stamps)), "an ATTITUDE is logged more than once"
    assert stamps == sorted(stamps)
    span_s = (stamps[-1] - stamps[0]) / 1000.0
    assert span_s >= 3.0
    assert abs(len(stamps) - (20.0 * span_s + 1)) <= 0.1 * 20.0 * span_s + 2


def test_long_statustext_is_sent_in_chunks(procs, tmp_path):
    """Texts over 50 bytes are split with MAVLink 2 id/chunk_seq (as PX4 does), not cut."""
    vehicle = LiveVehicle(procs, tmp_path / "v")
    expected = "Offboard mode rejected: no recent offboard set-point"      # 52 bytes
    ack = vehicle.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
    assert ack.result == MAV.MAV_RESULT_TEMPORARILY_REJECTED
    first = vehicle.recv("STATUSTEXT", 5, lambda m: m.text == expected[:50])
    assert first is not None and first.id != 0 and first.chunk_seq == 0
    rest = vehicle.recv("STATUSTEXT", 3, lambda m: m.id == first.id and m.chunk_seq == 1)
    assert rest is not None and first.text + rest.text == expected
