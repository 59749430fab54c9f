"""MAVLink microservices a PX4 user's ground station relies on (issue 13): TIMESYNC, PING,
COMMAND_INT, home, RTL, ... answered as PX4 answers them, through real processes."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink import mavutil

from autopilot.testing.live_vehicle import GROUND_PACE, LiveVehicle
from simlink.contract.geodesy import Home, ned_to_geodetic_e7

MAV = mavutil.mavlink


def test_timesync_request_is_answered_with_our_time_and_its_ts1(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=GROUND_PACE)
    att = vehicle.recv("ATTITUDE", 5)
    vehicle.gcs.mav.timesync_send(0, 123456789)
    reply = vehicle.recv("TIMESYNC", 5)
    assert reply is not None and reply.ts1 == 123456789
    after = vehicle.recv("ATTITUDE", 5)
    # tc1: the vehicle's clock (simulated time since boot, the clock of time_boot_ms) in ns
    assert att.time_boot_ms * 1_000_000 - 100_000_000 <= reply.tc1
    assert reply.tc1 <= after.time_boot_ms * 1_000_000 + 100_000_000
    # a TIMESYNC with tc1 set is somebody's answer, not a request: not answered
    vehicle.gcs.mav.timesync_send(42, 7)
    assert vehicle.recv("TIMESYNC", 1.0) is None


def test_ping_request_is_echoed_to_the_sender(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=GROUND_PACE)
    vehicle.gcs.mav.ping_send(1_700_000_000_000_000, 77, 0, 0)
    reply = vehicle.recv("PING", 5)
    assert reply is not None
    assert (reply.time_usec, reply.seq) == (1_700_000_000_000_000, 77)
    assert (reply.target_system, reply.target_component) == (255, 190)      # the sender
    assert reply.get_srcSystem() == 1
    # a PING addressed to a system is a reply to that system's ping: not answered
    vehicle.gcs.mav.ping_send(5, 78, 1, 1)
    assert vehicle.recv("PING", 1.0) is None


def command_int(vehicle: LiveVehicle, command: int, frame: int = MAV.MAV_FRAME_GLOBAL_INT,
                params=(0.0, 0.0, 0.0, 0.0), x: int = 0, y: int = 0, z: float = 0.0):
    """COMMAND_INT to system 1 / component 1; returns its COMMAND_ACK (or None)."""
    vehicle.gcs.mav.command_int_send(1, 1, frame, command, 0, 0, *params, x, y, z)
    return vehicle.recv("COMMAND_ACK", 5, lambda m: m.command == command)


def global_of(north_m: float, east_m: float) -> tuple[int, int]:
    """degE7 of a local point (the vehicle's default origin: PX4 SITL's Zurich, 488 m)."""
    lat, lon, _ = ned_to_geodetic_e7(north_m, east_m, 0.0, Home())
    return lat, lon


def test_command_int_goes_where_command_long_goes(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=GROUND_PACE)
    # the same answers as COMMAND_LONG for commands without a position
    vehicle.gcs.mav.command_int_send(1, 1, 0, MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0, 0,
                                     1, 0, 0, 0, 0, 0, 0)
    version = vehicle.recv("AUTOPILOT_VERSION", 5)      # (sent before its COMMAND_ACK)
    ack = vehicle.recv("COMMAND_ACK", 5)
    assert ack.command == MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    assert version.capabilities & MAV.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    # the PX4 it mirrors (QGC and MAVSDK gate features on it): at least 1.14
    major, minor = version.flight_sw_version >> 24, (version.flight_sw_version >> 16) & 0xFF
    assert (major, minor) >= (1, 14)
    assert bytes(version.flight_custom_version) == b"smesc-ap"
    # and exactly what is implemented: the mission protocol (with fence and rally lists), no
    # FTP, no float MISSION_ITEM downloads, no terrain
    for present in (MAV.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
                    MAV.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
                    MAV.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
                    MAV.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT):
        assert version.capabilities & present
    for missing in (MAV.MAV_PROTOCOL_CAPABILITY_FTP, MAV.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT,
                    MAV.MAV_PROTOCOL_CAPABILITY_TERRAIN):
        assert not version.capabilities & missing
    ack = command_int(vehicle, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, params=(
        MAV.MAVLINK_MSG_ID_HOME_POSITION, 100_000, 0, 0))
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    assert command_int(vehicle, MAV.MAV_CMD_DO_SET_MODE, params=(
        MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3, 0)).result == MAV.MAV_RESULT_ACCEPTED
    assert command_int(vehicle, 31999).result == MAV.MAV_RESULT_UNSUPPORTED
    # a position in a frame the vehicle does not fly is refused, not read as another frame
    ack = command_int(vehicle, MAV.MAV_CMD_DO_SET_HOME, frame=MAV.MAV_FRAME_LOCAL_NED,
                      x=1, y=1, z=0)
    assert ack.result == MAV.MAV_RESULT_DENIED
    assert vehicle.recv("STATUSTEXT", 3, lambda m: "frame 1 not supported" in m.text)
    # not flying: a reposition is refused
    lat, lon = global_of(5.0, 0.0)
    ack = command_int(vehicle, MAV.MAV_CMD_DO_REPOSITION, params=(-1, 1, 0, math.nan),
                      x=lat, y=lon, z=491.0)
    assert ack.result == MAV.MAV_RESULT_TEMPORARILY_REJECTED


def test_home_commands(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v")
    assert vehicle.command(MAV.MAV_CMD_GET_HOME_POSITION).result == MAV.MAV_RESULT_ACCEPTED
    home = vehicle.recv("HOME_POSITION", 3)
    assert home is not None and (home.latitude, home.longitude) == global_of(0.0, 0.0)
    # DO_SET_HOME at a location (COMMAND_INT, relative altitude frame): 20 m N, 10 m E
    lat, lon = global_of(20.0, 10.0)
    ack = command_int(vehicle, MAV.MAV_CMD_DO_SET_HOME, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                      x=lat, y=lon, z=2.0)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    assert command_int(vehicle, MAV.MAV_CMD_GET_HOME_POSITION).result == MAV.MAV_RESULT_ACCEPTED
    home = vehicle.recv("HOME_POSITION", 3, lambda m: m.latitude == lat)
    assert home is not None and home.longitude == lon
    assert abs(home.x - 20.0) < 0.02 and abs(home.y - 10.0) < 0.02 and abs(home.z + 2.0) < 1e-3
    assert home.altitude == 490_000
    # bad input changes nothing: NaN latitude in COMMAND_LONG without param1 = 1
    ack = vehicle.command(MAV.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, math.nan, math.nan, math.nan)
    assert ack.result == MAV.MAV_RESULT_DENIED
    # param1 = 1: here, the vehicle's position estimate (on the sensors it wanders by the
    # GPS's noise on the ground, 0.1-0.3 m in the first second: compare with the estimate)
    assert vehicle.command(MAV.MAV_CMD_DO_SET_HOME, 1).result == MAV.MAV_RESULT_ACCEPTED
    here = vehicle.recv("LOCAL_POSITION_NED", 3)
    vehicle.command(MAV.MAV_CMD_GET_HOME_POSITION)
    home = vehicle.recv("HOME_POSITION", 3, lambda m: math.hypot(m.x - 20.0, m.y - 10.0) > 5.0)
    assert home is not None and here is not None
    assert abs(home.x - here.x) < 0.1 and abs(home.y - here.y) < 0.1


@pytest.mark.heavy
def test_takeoff_reposition_and_change_speed_by_command_int(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=4.0)
    assert vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == MAV.MAV_RESULT_ACCEPTED
    # take off to 4 m above home (relative-altitude frame; x, y not used: INT32_MAX)
    ack = command_int(vehicle, MAV.MAV_CMD_NAV_TAKEOFF, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                      params=(0, 0, 0, math.nan), x=2**31 - 1, y=2**31 - 1, z=4.0)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.wait_altitude(4.0, 0.15, 30) is not None
    # go to 12 m N, 6 m E at 5 m AMSL-relative 493 m (MAVSDK's goto_location: GLOBAL_INT)
    lat, lon = global_of(12.0, 6.0)
    ack = command_int(vehicle, MAV.MAV_CMD_DO_REPOSITION, params=(-1, 1, 0, math.nan),
                      x=lat, y=lon, z=493.0)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    arrived = vehicle.recv("LOCAL_POSITION_NED", 40, lambda m: math.hypot(
        m.x - 12.0, m.y - 6.0) < 1.0 and abs(-m.z - 5.0) < 1.0 and math.hypot(m.vx, m.vy) < 0.2)
    assert arrived is not None
    hb = vehicle.recv("HEARTBEAT", 3)
    assert (hb.custom_mode >> 16) & 0xFF == 4 and (hb.custom_mode >> 24) & 0xFF == 3   # LOITER
    # it stays there
    later = vehicle.recv("LOCAL_POSITION_NED", 10, lambda m: m.time_boot_ms
                         > arrived.time_boot_ms + 3000)
    assert math.hypot(later.x - 12.0, later.y - 6.0) < 1.0
    # DO_CHANGE_SPEED 2 m/s, then back to 0, 0: the ground speed stays near 2 m/s
    assert vehicle.command(MAV.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0, -1).result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.command(MAV.MAV_CMD_DO_CHANGE_SPEED, 1, 99.0, -1).result == MAV.MAV_RESULT_DENIED
    lat, lon = global_of(0.0, 0.0)
    ack = command_int(vehicle, MAV.MAV_CMD_DO_REPOSITION, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                      params=(-1, 1, 0, math.nan), x=lat, y=lon, z=5.0)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    speeds = []
    back = None
    for _ in range(2000):
        msg = vehicle.recv("LOCAL_POSITION_NED", 1.0)
        if msg is None:
            continue
        speeds.append(math.hypot(msg.vx, msg.vy))
        if math.hypot(msg.x, msg.y) < 1.0 and speeds[-1] < 0.2:
            back = msg
            break
    assert back is not None
    assert 1.7 < max(speeds) < 2.4, max(speeds)       # (the carrot's catch-up overshoot)
    # NAV_LAND by COMMAND_INT with a location far away: refused, not flown as "land here"
    lat, lon = global_of(50.0, 0.0)
    ack = command_int(vehicle, MAV.MAV_CMD_NAV_LAND, params=(0, 0, 0, math.nan), x=lat, y=lon,
                      z=math.nan)
    assert ack.result == MAV.MAV_RESULT_DENIED
    ack = command_int(vehicle, MAV.MAV_CMD_NAV_LAND, params=(0, 0, 0, math.nan),
                      x=2**31 - 1, y=2**31 - 1, z=math.nan)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.recv("STATUSTEXT", 30, lambda m: m.text == "Landing detected") is not None


def test_preflight_storage_and_reboot(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=GROUND_PACE)
    vehicle.param_set("MPC_XY_CRUISE", 7.0)
    assert vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "MPC_XY_CRUISE") is not None
    # write: already saved by the PARAM_SET; the file holds it
    assert vehicle.command(MAV.MAV_CMD_PREFLIGHT_STORAGE, 1, -1).result == MAV.MAV_RESULT_ACCEPTED
    assert "MPC_XY_CRUISE\t7" in vehicle.param_file.read_text()
    # mission storage: every accepted upload is saved already (write confirms); reset refused
    assert vehicle.command(MAV.MAV_CMD_PREFLIGHT_STORAGE, 1, 1).result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.command(MAV.MAV_CMD_PREFLIGHT_STORAGE, 1, 2).result == MAV.MAV_RESULT_DENIED
    # reset to defaults: announced by PARAM_VALUE and saved
    vehicle.gcs.mav.command_long_send(1, 1, MAV.MAV_CMD_PREFLIGHT_STORAGE, 0, 2, -1, 0, 0, 0, 0, 0)
    reset = vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "MPC_XY_CRUISE")
    assert reset is not None and reset.param_value == 5.0        # (sent before the ack)
    ack = vehicle.recv("COMMAND_ACK", 3)
    assert ack.command == MAV.MAV_CMD_PREFLIGHT_STORAGE and ack.result == MAV.MAV_RESULT_ACCEPTED
    assert "MPC_XY_CRUISE" not in vehicle.param_file.read_text() or \
        "MPC_XY_CRUISE\t5" in vehicle.param_file.read_text()
    # reboot: refused while armed, accepted on the ground, and the vehicle is usable after it
    assert vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.command(MAV.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1).result == MAV.MAV_RESULT_DENIED
    assert vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.command(MAV.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 2).result == \
        MAV.MAV_RESULT_UNSUPPORTED
    assert vehicle.command(MAV.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1).result == \
        MAV.MAV_RESULT_ACCEPTED
    assert vehicle.recv("STATUSTEXT", 3, lambda m: m.text.startswith("Rebooted")) is not None
    assert vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == MAV.MAV_RESULT_ACCEPTED


def test_new_streams_vfr_hud_battery_altitude_system_time_mission_current(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=4.0)
    vehicle.param_set("SIM_BAT_DRAIN", 20.0)
    assert vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "SIM_BAT_DRAIN") is not None
    # past the estimator's start (its first barometer sample is the altitude until the filter
    # has averaged it: up to 0.3 m for the first 0.5 s, docs/estimation.md), in simulated time
    assert vehicle.recv("ATTITUDE", 10, lambda m: m.time_boot_ms >= 1000) is not None
    got = {}
    for kind in ("VFR_HUD", "BATTERY_STATUS", "ALTITUDE", "SYSTEM_TIME", "MISSION_CURRENT",
                 "SYS_STATUS"):
        got[kind] = vehicle.recv(kind, 5)
        assert got[kind] is not None, kind
    assert got["SYS_STATUS"].battery_remaining == 100
    assert got["BATTERY_STATUS"].battery_remaining == 100
    assert got["BATTERY_STATUS"].voltages[0] == 4050 and got["BATTERY_STATUS"].voltages[4] == 65535
    assert abs(got["ALTITUDE"].altitude_amsl - 488.0) < 0.2
    assert abs(got["VFR_HUD"].alt - 488.0) < 0.2 and got["VFR_HUD"].throttle == 0
    assert got["SYSTEM_TIME"].time_unix_usec > 1_600_000_000 * 10**6
    assert got["MISSION_CURRENT"].total == 0 and got["MISSION_CURRENT"].mission_state == 1
    # a flight drains it (20 s of hover empties it to SIM_BAT_MIN_PCT, 50 %)
    assert vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.command(MAV.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)).result == \
        MAV.MAV_RESULT_ACCEPTED
    hud = vehicle.recv("VFR_HUD", 10, lambda m: m.throttle > 20 and m.alt > 489.0)
    assert hud is not None
    low = vehicle.recv("BATTERY_STATUS", 30, lambda m: m.battery_remaining <= 80)
    assert low is not None and low.voltages[0] < 4050
    assert vehicle.recv("SYS_STATUS", 5, lambda m: m.battery_remaining <= 80) is not None


def test_standard_modes_protocol(procs, tmp_path):
    """AVAILABLE_MODES (all, and one by index), CURRENT_MODE streamed, AVAILABLE_MODES_MONITOR
    on request, and MAV_CMD_DO_SET_STANDARD_MODE, read with the development dialect (as QGC)."""
    vehicle = LiveVehicle(procs, tmp_path / "v")
    dev = mavutil.mavlink_connection(f"udpout:127.0.0.1:{vehicle.gcs_port}", source_system=254,
                                     source_component=190, dialect="development")
    try:
        from pymavlink.dialects.v20 import development as DEV
        dev.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)

        def recv(kind, condition=lambda m: True, timeout_s=5.0):
            return _first(dev, kind, condition, timeout_s)

        def request(msg_id, param2=0.0):
            dev.mav.command_long_send(1, 1, MAV.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, param2,
                                      0, 0, 0, 0, 0)

        request(DEV.MAVLINK_MSG_ID_AVAILABLE_MODES)
        got = {}
        while len(got) < 10:
            msg = recv("AVAILABLE_MODES")
            assert msg is not None, f"only {sorted(got)}"
            got[msg.mode_index] = msg
        assert {m.number_modes for m in got.values()} == {10}
        by_custom = {m.custom_mode: m for m in got.values()}
        position = by_custom[3 << 16]
        assert position.standard_mode == DEV.MAV_STANDARD_MODE_POSITION_HOLD
        assert by_custom[(4 << 16) | (5 << 24)].standard_mode == DEV.MAV_STANDARD_MODE_SAFE_RECOVERY
        hold = by_custom[(4 << 16) | (3 << 24)]
        assert hold.standard_mode == DEV.MAV_STANDARD_MODE_NON_STANDARD and hold.mode_name == "Hold"
        assert recv("COMMAND_ACK").result == MAV.MAV_RESULT_ACCEPTED     # (after the answers)
        request(DEV.MAVLINK_MSG_ID_AVAILABLE_MODES, hold.mode_index)
        one = recv("AVAILABLE_MODES")
        assert recv("COMMAND_ACK").result == MAV.MAV_RESULT_ACCEPTED
        assert one.mode_index == hold.mode_index and one.custom_mode == hold.custom_mode
        request(DEV.MAVLINK_MSG_ID_AVAILABLE_MODES, 99)
        assert recv("COMMAND_ACK").result == MAV.MAV_RESULT_DENIED
        request(DEV.MAVLINK_MSG_ID_AVAILABLE_MODES_MONITOR)
        assert recv("AVAILABLE_MODES_MONITOR").seq == 0
        current = recv("CURRENT_MODE", timeout_s=10)
        assert current.custom_mode == hold.custom_mode
        # a standard mode selects its mode: LAND needs an armed vehicle, POSITION_HOLD does not
        dev.mav.command_long_send(1, 1, MAV.MAV_CMD_DO_SET_STANDARD_MODE, 0,
                                  DEV.MAV_STANDARD_MODE_POSITION_HOLD, 0, 0, 0, 0, 0, 0)
        ack = recv("COMMAND_ACK", lambda m: m.command == MAV.MAV_CMD_DO_SET_STANDARD_MODE)
        assert ack.result == MAV.MAV_RESULT_ACCEPTED
        assert recv("CURRENT_MODE", lambda m: m.custom_mode == 3 << 16, 10) is not None
        dev.mav.command_long_send(1, 1, MAV.MAV_CMD_DO_SET_STANDARD_MODE, 0, 77, 0, 0, 0, 0, 0, 0)
        ack = recv("COMMAND_ACK", lambda m: m.command == MAV.MAV_CMD_DO_SET_STANDARD_MODE)
        assert ack.result == MAV.MAV_RESULT_UNSUPPORTED
    finally:
        dev.close()


def _first(connection, kind, condition, timeout_s):
    """The first ``kind`` message meeting ``condition`` (None after ``timeout_s`` of silence
    on it): a wait for a message, not for time to pass."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = connection.recv_match(type=kind, blocking=True, timeout=0.2)
        if msg is not None and condition(msg):
            return msg
    return None


def test_do_orbit_flies_the_circle(procs, tmp_path):
    """MAV_CMD_DO_ORBIT (QGC's "Orbit at location"): to the circle, then around it clockwise at
    the radius, ORBIT_EXECUTION_STATUS streamed, PX4's orbit mode in the HEARTBEAT; hold ends it."""
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=4.0)
    vehicle.take_off()
    lat, lon = global_of(6.0, 0.0)
    # bad input first: a radius below 1 m, an infinite speed
    ack = command_int(vehicle, MAV.MAV_CMD_DO_ORBIT, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                      params=(0.2, 2.0, 0, 0), x=lat, y=lon, z=2.5)
    assert ack.result == MAV.MAV_RESULT_DENIED
    ack = command_int(vehicle, MAV.MAV_CMD_DO_ORBIT, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                      params=(5.0, math.inf, 0, 0), x=lat, y=lon, z=2.5)
    assert ack.result == MAV.MAV_RESULT_DENIED
    ack = command_int(vehicle, MAV.MAV_CMD_DO_ORBIT, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                      params=(5.0, 2.0, 0, 0), x=lat, y=lon, z=3.0)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.recv("HEARTBEAT", 3, lambda m: m.custom_mode == (3 << 16) | (1 << 24))
    status = vehicle.recv("ORBIT_EXECUTION_STATUS", 5)
    assert status.radius == pytest.approx(5.0) and (status.x, status.y) == (lat, lon)
    # on the circle (the vehicle starts at its centre: it flies out first), then around it
    assert vehicle.recv("LOCAL_POSITION_NED", 30, lambda m: abs(math.hypot(m.x - 6, m.y) - 5) < 0.5
                        and math.hypot(m.vx, m.vy) > 1.5)
    bearings, radii = [], []
    start = None
    while True:
        m = vehicle.recv("LOCAL_POSITION_NED", 5)
        start = start or m.time_boot_ms
        radii.append(math.hypot(m.x - 6.0, m.y))
        bearings.append(math.atan2(m.y, m.x - 6.0))
        if m.time_boot_ms - start > 8000:
            break
    assert max(abs(r - 5.0) for r in radii) < 0.6
    turned = sum(math.remainder(b - a, 2 * math.pi) for a, b in zip(bearings, bearings[1:]))
    assert turned == pytest.approx(2.0 * 8.0 / 5.0, rel=0.3)     # clockwise, at 2 m/s
    ack = vehicle.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.recv("HEARTBEAT", 3, lambda m: m.custom_mode == (4 << 16) | (3 << 24))
