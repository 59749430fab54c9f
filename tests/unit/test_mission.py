"""Mission items, their checks and their storage (autopilot/vehicle/mission.py), on their own."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.vehicle import mission
from autopilot.vehicle.mission import ItemRejected, MissionItem, MissionStore, check_item
from simlink.contract.geodesy import Home, ned_to_geodetic_e7

REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def waypoint(seq=0, north=10.0, east=0.0, alt=5.0, **changes):
    lat, lon, _ = ned_to_geodetic_e7(north, east, 0.0, Home())
    fields = dict(seq=seq, frame=REL, command=mavlink.MAV_CMD_NAV_WAYPOINT, current=0,
                  autocontinue=1, param1=0.0, param2=0.0, param3=0.0, param4=math.nan,
                  x=lat, y=lon, z=alt)
    fields.update(changes)
    return MissionItem(**fields)


def test_plan_is_in_the_local_frame():
    (step,) = mission.plan_from_items([waypoint(north=10.0, east=-4.0, alt=5.0)], Home())
    assert step.north_m == pytest.approx(10.0, abs=0.02)
    assert step.east_m == pytest.approx(-4.0, abs=0.02)
    assert step.altitude_m == 5.0 and step.altitude_relative and step.yaw_rad is None


@pytest.mark.parametrize("changes, result", [
    (dict(command=mavlink.MAV_CMD_NAV_LOITER_TURNS), mavlink.MAV_MISSION_UNSUPPORTED),
    (dict(frame=mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
    (dict(frame=mavlink.MAV_FRAME_LOCAL_NED), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
    (dict(param1=-1.0), mavlink.MAV_MISSION_INVALID_PARAM1),
    (dict(param2=math.inf), mavlink.MAV_MISSION_INVALID_PARAM2),
    (dict(param4=math.inf), mavlink.MAV_MISSION_INVALID_PARAM4),
    (dict(x=-900_000_001), mavlink.MAV_MISSION_INVALID_PARAM5_X),
    (dict(y=1_800_000_001), mavlink.MAV_MISSION_INVALID_PARAM6_Y),
    (dict(z=math.nan), mavlink.MAV_MISSION_INVALID_PARAM7),
    (dict(mission_type=mavlink.MAV_MISSION_TYPE_FENCE), mavlink.MAV_MISSION_ERROR),
    (dict(command=mavlink.MAV_CMD_DO_CHANGE_SPEED, param1=2.0), mavlink.MAV_MISSION_INVALID_PARAM1),
    (dict(command=mavlink.MAV_CMD_DO_CHANGE_SPEED, param1=1.0, param2=-5.0),
     mavlink.MAV_MISSION_INVALID_PARAM2),
])
def test_bad_items_are_rejected_with_px4s_result(changes, result):
    with pytest.raises(ItemRejected) as err:
        check_item(waypoint(**changes), mavlink.MAV_MISSION_TYPE_MISSION)
    assert err.value.result == result


def test_plan_feasibility_refuses_underground_and_far_items():
    home = Home()
    with pytest.raises(ItemRejected):
        mission.check_plan((waypoint(alt=-3.0),), home, home.altitude_amsl_m)
    with pytest.raises(ItemRejected):
        mission.check_plan((waypoint(north=20_000.0),), home, home.altitude_amsl_m)
    mission.check_plan((waypoint(),), home, home.altitude_amsl_m)


def test_store_round_trips_through_its_file_and_refuses_a_damaged_one(tmp_path):
    store = MissionStore()
    store.replace(mavlink.MAV_MISSION_TYPE_MISSION, (waypoint(0), waypoint(1, north=3.0)))
    store.current_seq = 1
    path = tmp_path / "missions.json"
    mission.save_atomic(store, path)
    again = mission.load(path)
    assert again.items[0][1].x == store.items[0][1].x and again.current_seq == 1
    assert math.isnan(again.items[0][0].param4)
    text = path.read_text()
    for damaged in (text[:-20], text.replace('"command": 16', '"command": 31', 1),
                    text.replace('"seq": 1', '"seq": 7', 1), "[]"):
        path.write_text(damaged)
        with pytest.raises(ValueError):
            mission.load(path)
