"""The flight log over MAVLink from the running processes (issue 18), as a ground station
downloads it: LOG_REQUEST_LIST / LOG_REQUEST_DATA on the GCS link, the bytes read with
pyulog; an earlier run's log listed beside this run's; a missing id answered with an error;
MAVSDK-Python's LogFiles plugin listing, downloading and erasing on the API link."""

from __future__ import annotations

import asyncio
import io
import time

import numpy as np
import pytest
from pymavlink import mavutil
from test_clients import mavsdk_autopilot, mavsdk_vehicle

from autopilot.logger import topics
from autopilot.testing.live_vehicle import LiveVehicle

pyulog = pytest.importorskip("pyulog", reason="pyulog (the [test] extra) reads the logs")

MAV = mavutil.mavlink
SPEED_FACTOR = 4.0          # simulated seconds per wall second
LOG_DATA_BYTES = 90


def list_logs(vehicle: LiveVehicle) -> list:
    """LOG_REQUEST_LIST → the LOG_ENTRYs, by id (re-asked once if one went missing)."""
    for _ in range(2):
        vehicle.drain()
        vehicle.gcs.mav.log_request_list_send(1, 1, 0, 0xFFFF)
        entries = {}
        while True:
            entry = vehicle.recv("LOG_ENTRY", 3)
            if entry is None:
                break
            entries[entry.id] = entry
            if len(entries) >= entry.num_logs:
                return [entries[i] for i in sorted(entries)]
    raise AssertionError(f"incomplete log list: {sorted(entries)}")


def download(vehicle: LiveVehicle, entry, timeout_s: float = 30.0) -> bytes:
    """The log's ``entry.size`` bytes by LOG_REQUEST_DATA, re-asking for any gap (UDP)."""
    size = entry.size
    data = bytearray(size)
    missing = set(range(0, size, LOG_DATA_BYTES))
    deadline = time.monotonic() + timeout_s
    while missing:
        assert time.monotonic() < deadline, f"{len(missing)} chunks of log {entry.id} missing"
        first = min(missing)
        vehicle.gcs.mav.log_request_data_send(1, 1, entry.id, first, size - first)
        while missing:
            chunk = vehicle.recv("LOG_DATA", 1.0, lambda m: m.id == entry.id)
            if chunk is None:
                break                       # a gap: ask again from the first missing byte
            if chunk.ofs in missing and chunk.count > 0:
                data[chunk.ofs:chunk.ofs + chunk.count] = bytes(chunk.data[:chunk.count])
                missing.discard(chunk.ofs)
    vehicle.gcs.mav.log_request_end_send(1, 1)
    return bytes(data)


def check_flight_log(log, minimum_s: float) -> None:
    """Every topic there with PX4's fields, simulated-time stamps rising, params present."""
    assert not log.file_corruption
    assert {d.name for d in log.data_list} == {t.name for t in topics.TOPICS}
    for data in log.data_list:
        stamps = data.data["timestamp"].astype(np.int64)
        assert np.all(np.diff(stamps) > 0), data.name
    assert log.last_timestamp - log.start_timestamp >= minimum_s * 1e6
    assert {"ATT_ROLL_KP", "MPC_XY_CRUISE", "SMESC_EN"} <= set(log.initial_parameters)
    assert log.msg_info_dict["sys_name"] == "PX4"


def test_a_flight_log_downloads_over_mavlink_and_parses(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "vehicle", speed_factor=SPEED_FACTOR)
    # an earlier run: a few simulated seconds on the ground, then the autopilot restarts
    assert vehicle.recv("ATTITUDE", 10, lambda m: m.time_boot_ms >= 1000) is not None
    vehicle.stop_autopilot()
    vehicle.start_autopilot()
    assert (tmp_path / "vehicle" / "log" / "flight-0001.ulg").is_file()

    # this run: a param change, a take-off, the log downloaded in flight
    vehicle.param_set("MPC_XY_CRUISE", 4.5)
    assert vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "MPC_XY_CRUISE") is not None
    vehicle.take_off()
    entries = list_logs(vehicle)
    assert [e.id for e in entries] == [0, 1] and all(e.num_logs == 2 for e in entries)
    assert entries[1].last_log_num == 1 and entries[0].size > 0

    log = pyulog.ULog(io.BytesIO(download(vehicle, entries[1])))
    check_flight_log(log, minimum_s=1.0)
    status = log.get_dataset("vehicle_status").data
    assert topics.ARMING_STATE_ARMED in set(status["arming_state"])
    assert 17 in set(status["nav_state"])                       # AUTO.TAKEOFF was flown
    position = log.get_dataset("vehicle_local_position").data
    assert position["z"].min() < -2.0                           # up to MIS_TAKEOFF_ALT 2.5 m
    assert "MPC_XY_CRUISE" in {name for _, name, _ in log.changed_parameters}
    assert any(m.message.startswith("Armed") for m in log.logged_messages)

    # the earlier run's log: whole (it was closed), as it is on disk
    earlier = download(vehicle, entries[0])
    assert earlier == (tmp_path / "vehicle" / "log" / "flight-0001.ulg").read_bytes()
    check_flight_log(pyulog.ULog(io.BytesIO(earlier)), minimum_s=0.5)

    # a log that is not there: an error, not silence
    vehicle.drain()
    vehicle.gcs.mav.log_request_data_send(1, 1, 5, 0, 90)
    answer = vehicle.recv("LOG_DATA", 3, lambda m: m.id == 5)
    assert answer is not None and answer.count == 0
    assert vehicle.recv("STATUSTEXT", 3, lambda m: "no log 5" in m.text) is not None
    assert vehicle.autopilot.poll() is None                     # and still running


def test_mavsdk_log_files_lists_downloads_and_erases(procs, tmp_path):
    sdk, port, vehicle = mavsdk_vehicle(procs, tmp_path / "vehicle", speed_factor=SPEED_FACTOR)
    from mavsdk.asyncio.plugins.log_files import LogFilesAsync
    from mavsdk.plugins.log_files import LogFilesResult

    assert vehicle.recv("ATTITUDE", 10, lambda m: m.time_boot_ms >= 1000) is not None
    vehicle.stop_autopilot()
    vehicle.start_autopilot()            # the first run's log is now an earlier flight's
    archived = (tmp_path / "vehicle" / "log" / "flight-0001.ulg").read_bytes()

    async def session():
        async with mavsdk_autopilot(sdk, port) as system:
            log_files = LogFilesAsync(system)
            entries = await log_files.get_entries()
            assert [e.id for e in entries] == [0, 1]
            assert entries[0].size_bytes == len(archived)
            for entry in entries:
                target = tmp_path / f"mavsdk-{entry.id}.ulg"
                results = [result async for result, _ in log_files.download_log_file(entry, str(target))]
                assert results[-1] == LogFilesResult.SUCCESS
                assert target.stat().st_size == entry.size_bytes
                check_flight_log(pyulog.ULog(str(target)), minimum_s=0.2)
            assert (tmp_path / "mavsdk-0.ulg").read_bytes() == archived
            await log_files.erase_all_log_files()
            # the earlier flight's log is gone; this run's, still being written, stays
            return [e.id for e in await log_files.get_entries()]

    assert asyncio.run(asyncio.wait_for(session(), 90)) == [0]
    assert not (tmp_path / "vehicle" / "log" / "flight-0001.ulg").exists()
