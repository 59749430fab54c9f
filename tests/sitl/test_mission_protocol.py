"""The mission protocol as PX4 serves it (issue 13, point 3), through real processes with
pymavlink's codec: upload, download, rejections with PX4's MISSION_ACK types, timeouts and
retries, persistence across a restart, fence and rally lists, and a mission flown in
AUTO.MISSION with MISSION_CURRENT and MISSION_ITEM_REACHED."""

from __future__ import annotations

import math
import time

from pymavlink import mavutil
from test_gcs_services import global_of

from autopilot.testing.live_vehicle import GROUND_PACE, LiveVehicle

MAV = mavutil.mavlink
REL = MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def item(seq, command, x=0, y=0, z=0.0, params=(0.0, 0.0, 0.0, math.nan), frame=REL,
         mission_type=MAV.MAV_MISSION_TYPE_MISSION):
    current = int(seq == 0 and mission_type == MAV.MAV_MISSION_TYPE_MISSION)
    return (seq, frame, command, current, 1, *params, x, y, z, mission_type)


def upload(vehicle: LiveVehicle, items, mission_type=MAV.MAV_MISSION_TYPE_MISSION):
    """The client side of an upload; returns the MISSION_ACK type (None: no ACK)."""
    vehicle.gcs.mav.mission_count_send(1, 1, len(items), mission_type)
    for _ in range(4 * len(items) + 4):
        msg = vehicle.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], 3)
        if msg is None:
            return None
        if msg.get_type() == "MISSION_ACK":
            assert msg.mission_type == mission_type
            return msg.type
        assert msg.mission_type == mission_type
        vehicle.gcs.mav.mission_item_int_send(1, 1, *items[msg.seq])
    raise AssertionError("upload did not end")


def download(vehicle: LiveVehicle, mission_type=MAV.MAV_MISSION_TYPE_MISSION):
    vehicle.gcs.mav.mission_request_list_send(1, 1, mission_type)
    count = vehicle.recv("MISSION_COUNT", 3, lambda m: m.mission_type == mission_type)
    assert count is not None, f"no MISSION_COUNT for type {mission_type}"
    got = []
    for seq in range(count.count):
        vehicle.gcs.mav.mission_request_int_send(1, 1, seq, mission_type)
        msg = vehicle.recv("MISSION_ITEM_INT", 3, lambda m, s=seq: m.seq == s)
        assert msg is not None
        got.append((msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1,
                    msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z, msg.mission_type))
    vehicle.gcs.mav.mission_ack_send(1, 1, MAV.MAV_MISSION_ACCEPTED, mission_type)
    return got


def same(a, b) -> bool:
    """Items equal field by field (NaN equal to NaN, floats as float32 on the wire)."""
    def norm(v):
        return "nan" if isinstance(v, float) and math.isnan(v) else v
    return [tuple(map(norm, x)) for x in a] == [tuple(map(norm, x)) for x in b]


def three_items():
    lat, lon = global_of(6.0, 3.0)
    return [item(0, MAV.MAV_CMD_NAV_TAKEOFF, z=3.0),
            item(1, MAV.MAV_CMD_NAV_WAYPOINT, lat, lon, 3.0, (1.0, 0.0, 0.0, math.nan)),
            item(2, MAV.MAV_CMD_DO_CHANGE_SPEED, params=(1.0, 2.0, -1.0, 0.0),
                 frame=MAV.MAV_FRAME_MISSION)]


def test_upload_download_rejections_and_persistence(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=GROUND_PACE)
    # QGC asks for all three lists on connect: each is answered (empty for now)
    for mission_type in (0, 1, 2):
        assert download(vehicle, mission_type) == []
    items = three_items()
    assert upload(vehicle, items) == MAV.MAV_MISSION_ACCEPTED
    assert same(download(vehicle), items)
    lat, lon = global_of(1.0, 1.0)
    # rejected uploads answer PX4's MISSION_ACK type and leave the stored mission as it was
    for bad, result in (
            (item(1, MAV.MAV_CMD_NAV_LOITER_TURNS, lat, lon, 3.0), MAV.MAV_MISSION_UNSUPPORTED),
            (item(1, MAV.MAV_CMD_NAV_WAYPOINT, lat, lon, 3.0,
                  frame=MAV.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT), MAV.MAV_MISSION_UNSUPPORTED_FRAME),
            (item(1, MAV.MAV_CMD_NAV_WAYPOINT, lat, lon, 3.0, (math.nan, 0, 0, 0)),
             MAV.MAV_MISSION_INVALID_PARAM1),
            (item(1, MAV.MAV_CMD_NAV_WAYPOINT, 950_000_000, lon, 3.0),
             MAV.MAV_MISSION_INVALID_PARAM5_X),
            (item(1, MAV.MAV_CMD_NAV_WAYPOINT, lat, lon, -20.0), MAV.MAV_MISSION_INVALID_PARAM7),
            (item(1, MAV.MAV_CMD_NAV_RALLY_POINT, lat, lon, 3.0), MAV.MAV_MISSION_UNSUPPORTED)):
        assert upload(vehicle, [items[0], bad]) == result, bad
        assert same(download(vehicle), items)
    vehicle.gcs.mav.mission_count_send(1, 1, 10_000, 0)
    assert vehicle.recv("MISSION_ACK", 3).type == MAV.MAV_MISSION_NO_SPACE
    vehicle.gcs.mav.mission_request_int_send(1, 1, 3, 0)           # past the end
    assert vehicle.recv("MISSION_ACK", 3).type == MAV.MAV_MISSION_INVALID_SEQUENCE
    # fence and rally lists: stored and given back
    fence = [item(i, MAV.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, *global_of(*corner), 0.0,
                  (3.0, 0.0, 0.0, 0.0), frame=MAV.MAV_FRAME_GLOBAL_INT, mission_type=1)
             for i, corner in enumerate(((50, -50), (50, 50), (-50, 0)))]
    rally = [item(0, MAV.MAV_CMD_NAV_RALLY_POINT, *global_of(20, 20), 5.0, (0, 0, 0, 0),
                  mission_type=2)]
    assert upload(vehicle, fence, 1) == MAV.MAV_MISSION_ACCEPTED
    assert upload(vehicle, rally, 2) == MAV.MAV_MISSION_ACCEPTED
    # an upload the client abandons: the request is re-sent every 250 ms, and after 5 s the
    # transfer is cancelled; nothing changed
    vehicle.gcs.mav.mission_count_send(1, 1, 2, 0)
    t0 = time.monotonic()
    requests = []
    ack = None
    while time.monotonic() - t0 < 8.0 and ack is None:
        msg = vehicle.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], 1.0)
        if msg is not None and msg.get_type() == "MISSION_ACK":
            ack = msg
        elif msg is not None:
            requests.append(time.monotonic() - t0)
    assert ack is not None and ack.type == MAV.MAV_MISSION_OPERATION_CANCELLED
    assert 4.5 < time.monotonic() - t0 < 7.0 and len(requests) >= 10
    assert same(download(vehicle), items)
    # MISSION_SET_CURRENT: answered by MISSION_CURRENT
    vehicle.gcs.mav.mission_set_current_send(1, 1, 1)
    current = vehicle.recv("MISSION_CURRENT", 3, lambda m: m.seq == 1)
    assert current is not None and current.total == 3
    # a restart keeps all three lists (stored atomically, like the params)
    vehicle.stop_autopilot()
    vehicle.start_autopilot()
    assert same(download(vehicle), [items[0][:3] + (0,) + items[0][4:],
                                    items[1][:3] + (1,) + items[1][4:], items[2]])
    assert same(download(vehicle, 1), fence) and same(download(vehicle, 2), rally)
    vehicle.gcs.mav.mission_clear_all_send(1, 1, MAV.MAV_MISSION_TYPE_ALL)
    assert vehicle.recv("MISSION_ACK", 3).type == MAV.MAV_MISSION_ACCEPTED
    assert download(vehicle) == [] and download(vehicle, 1) == [] and download(vehicle, 2) == []
    # a damaged file is never loaded as a mission, the vehicle still starts, and the file is
    # left as it was for a human to look at
    vehicle.stop_autopilot()
    mission_file = vehicle.param_file.with_name("missions.json")
    mission_file.write_text('{"version": 1, "mission": [{"seq": 0, "frame": 6, "command": 31')
    vehicle.start_autopilot()
    assert download(vehicle) == []
    assert mission_file.read_text().endswith('"command": 31')


def test_mission_flown_in_auto_mission_with_current_and_reached(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=4.0)
    lat1, lon1 = global_of(5.0, 0.0)
    lat2, lon2 = global_of(5.0, 5.0)
    items = [item(0, MAV.MAV_CMD_NAV_TAKEOFF, z=3.0),
             item(1, MAV.MAV_CMD_DO_CHANGE_SPEED, params=(1.0, 3.0, -1.0, 0.0),
                  frame=MAV.MAV_FRAME_MISSION),
             item(2, MAV.MAV_CMD_NAV_WAYPOINT, lat1, lon1, 4.0, (1.0, 0.0, 0.0, math.nan)),
             item(3, MAV.MAV_CMD_NAV_LOITER_TIME, lat2, lon2, 4.0, (2.0, 0.0, 0.0, math.nan)),
             item(4, MAV.MAV_CMD_NAV_LAND, lat2, lon2, 0.0)]
    assert upload(vehicle, items) == MAV.MAV_MISSION_ACCEPTED
    assert vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == MAV.MAV_RESULT_ACCEPTED
    ack = vehicle.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 4)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    reached, currents, positions = [], [], []
    disarmed = None
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and disarmed is None:
        msg = vehicle.recv(["MISSION_ITEM_REACHED", "MISSION_CURRENT", "LOCAL_POSITION_NED",
                            "HEARTBEAT"], 1.0)
        if msg is None:
            continue
        kind = msg.get_type()
        if kind == "MISSION_ITEM_REACHED":
            reached.append((msg.seq, positions[-1] if positions else None))
        elif kind == "MISSION_CURRENT":
            currents.append(msg.seq)
        elif kind == "LOCAL_POSITION_NED":
            positions.append(msg)
        elif reached and not msg.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED:
            disarmed = msg
    assert disarmed is not None, reached
    assert [seq for seq, _ in reached] == [0, 1, 2, 3, 4]
    # (item 1, the speed change, is done within the step it starts: never current for long)
    assert set(currents) >= {0, 2, 3, 4} and currents == sorted(currents)
    at = {seq: pos for seq, pos in reached}
    assert abs(-at[0].z - 3.0) < 0.3
    assert math.hypot(at[2].x - 5.0, at[2].y) < 0.6 and abs(-at[2].z - 4.0) < 0.4
    assert math.hypot(at[3].x - 5.0, at[3].y - 5.0) < 0.6
    assert math.hypot(at[4].x - 5.0, at[4].y - 5.0) < 0.6 and -at[4].z < 0.1
    # DO_CHANGE_SPEED 3 m/s: the waypoint legs fly at up to about 3 m/s
    assert 2.5 < max(math.hypot(m.vx, m.vy) for m in positions) < 3.6
