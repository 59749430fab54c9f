"""The geofence (issue 18): its shapes, its checks, and the commander enforcing it (pure: the
process-level flights are in tests/sitl/test_geofence_sitl.py)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from autopilot.core.control import VehicleEstimate
from autopilot.vehicle import geofence
from autopilot.vehicle.commander import ACCEPTED, TEMPORARILY_REJECTED, Commander, OffboardTarget
from autopilot.vehicle.geofence import Circle, Fence, Polygon, braking_distance_m, fence_from_items
from autopilot.vehicle.mission import FENCE, ItemRejected, MissionItem, MissionStore, check_fence
from params.schema import ParamSchema
from params.store import ParamStore
from simlink.contract.geodesy import Home, ned_to_geodetic_e7

HOME = Home()
DT_US = 4000
CIRCLE_IN = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_OUT = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
POLY_IN = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLY_OUT = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION


def item(seq, command, north, east, param1):
    lat, lon, _ = ned_to_geodetic_e7(north, east, 0.0, HOME)
    return MissionItem(seq, mavlink.MAV_FRAME_GLOBAL_INT, command, 0, 1, param1, 0.0, 0.0, 0.0,
                       lat, lon, 0.0, FENCE)


def polygon_items(command, corners, first_seq=0):
    return [item(first_seq + i, command, n, e, len(corners)) for i, (n, e) in enumerate(corners)]


SQUARE = [(-10.0, -10.0), (-10.0, 10.0), (10.0, 10.0), (10.0, -10.0)]


# -- shapes -------------------------------------------------------------------------------
def test_polygon_contains_by_the_even_odd_rule():
    square = Polygon(tuple(SQUARE))
    assert square.contains(0.0, 0.0) and square.contains(9.9, -9.9)
    assert not square.contains(10.1, 0.0) and not square.contains(0.0, -10.5)
    # a concave "L": the notch is outside
    ell = Polygon(((0, 0), (0, 10), (4, 10), (4, 4), (10, 4), (10, 0)))
    assert ell.contains(2, 8) and ell.contains(8, 2)
    assert not ell.contains(8, 8)


@given(st.floats(-30, 30), st.floats(-30, 30))
def test_a_square_polygon_and_its_box_agree(north, east):
    inside = Polygon(tuple(SQUARE)).contains(north, east)
    if abs(abs(north) - 10.0) > 1e-9 and abs(abs(east) - 10.0) > 1e-9:
        assert inside == (abs(north) < 10.0 and abs(east) < 10.0)


def test_inclusions_union_and_exclusions_cut_out():
    fence = Fence(inclusions=(Circle(0, 0, 8), Circle(20, 0, 5)), exclusions=(Circle(0, 0, 2),))
    assert fence.contains(5, 0) and fence.contains(22, 0)
    assert not fence.contains(12, 0)          # between the two inclusion circles
    assert not fence.contains(1, 1)           # inside the exclusion
    only_out = Fence(exclusions=(Polygon(tuple(SQUARE)),))
    assert only_out.contains(50, 50) and not only_out.contains(0, 0)
    assert Fence().empty and Fence().contains(1e4, 1e4)


def test_fence_from_items_places_the_shapes_in_the_local_frame():
    items = ([item(0, CIRCLE_IN, 3.0, 4.0, 8.0)] + polygon_items(POLY_OUT, SQUARE, 1)
             + [item(5, mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT, 1.0, 1.0, 0.0)])
    fence = fence_from_items(items, HOME)
    (circle,), (square,) = fence.inclusions, fence.exclusions
    assert (circle.north_m, circle.east_m, circle.radius_m) == pytest.approx((3.0, 4.0, 8.0), abs=0.02)
    assert [c for v in square.vertices for c in v] == pytest.approx([c for v in SQUARE for c in v], abs=0.02)


@pytest.mark.parametrize("items, text", [
    (polygon_items(POLY_IN, SQUARE[:2]), "at least 3"),
    (polygon_items(POLY_IN, SQUARE)[:3], "incomplete"),
    ([item(i, POLY_IN, n, e, 3.0) for i, (n, e) in enumerate(SQUARE)], "at least 3|incomplete"),
    (polygon_items(POLY_IN, SQUARE[:3])[:2] + polygon_items(POLY_OUT, SQUARE[:3], 2), "incomplete"),
])
def test_malformed_polygons_are_rejected(items, text):
    with pytest.raises(ItemRejected, match=text) as info:
        check_fence(items)
    assert info.value.result == mavlink.MAV_MISSION_INVALID_PARAM1


def test_whole_shapes_pass_and_a_stored_malformed_fence_does_not_load():
    good = polygon_items(POLY_IN, SQUARE) + [item(4, CIRCLE_OUT, 0, 0, 2.0)]
    check_fence(good)
    store = MissionStore()
    store.replace(FENCE, tuple(polygon_items(POLY_IN, SQUARE[:2])))
    with pytest.raises(ValueError, match="at least 3"):
        MissionStore.from_json(store.to_json())


def test_braking_distance_is_the_jerk_limited_stop_plus_one_interval():
    # trapezoidal deceleration: v²/2a + v·a/2j; then 0.2 s of travel
    assert braking_distance_m(3.0, 1.5, 4.0) == pytest.approx(9 / 3 + 3 * 1.5 / 8 + 0.6)
    # too slow to reach the acceleration limit: a triangle of duration 2·sqrt(v/j)
    assert braking_distance_m(0.25, 1.5, 4.0) == pytest.approx(0.25 * math.sqrt(0.25 / 4) + 0.05)
    assert braking_distance_m(0.0, 1.5, 4.0) == 0.0
    # continuous where the two cases meet
    edge = 1.5 * 1.5 / 4.0
    assert braking_distance_m(edge * (1 + 1e-9), 1.5, 4.0) == pytest.approx(
        braking_distance_m(edge * (1 - 1e-9), 1.5, 4.0))


def test_violation_reasons_are_pxs_texts():
    limits = geofence.Limits(geofence.ACTION_HOLD, 15.0, 20.0, False)
    home = (0.0, 0.0, 0.0)
    assert geofence.violation(Fence(), limits, 10, 10, 5, home) is None
    assert "maximum distance" in geofence.violation(Fence(), limits, 12, 12, 5, home)
    assert "maximum altitude" in geofence.violation(Fence(), limits, 0, 0, 21, home)
    fence = Fence(inclusions=(Circle(0, 0, 8),))
    assert "outside geofence" in geofence.violation(fence, limits, 9, 0, 5, home)
    # the distance is from home, wherever DO_SET_HOME put it
    assert geofence.violation(Fence(), limits, 20, 0, 5, (10.0, 0.0, 0.0)) is None


# -- the commander enforcing it -------------------------------------------------------------
def estimate(t_us, north=0.0, east=0.0, altitude=3.0, velocity=(0.0, 0.0, 0.0)):
    return VehicleEstimate(t_us, (north, east, -altitude), velocity, (0.0, 0.0, 0.0),
                           (0.0, 0.0, 0.0))


def commander_with(fence: Fence, **params):
    events = []
    store = ParamStore(ParamSchema.load())
    for name, value in params.items():
        store.set(name, value)
    commander = Commander(store, None, lambda sev, text: events.append(text))
    commander.set_fence(fence)
    return commander, events


def fly_north(commander, speed, until_s, start_north=0.0):
    """The vehicle flies north at ``speed`` whatever it is told (the commander only watches);
    returns where it was when the commander left offboard (None: it never did)."""
    t0 = commander.now_us
    for k in range(1, int(until_s * 1e6 / DT_US)):
        now = t0 + k * DT_US
        north = start_north + speed * k * DT_US * 1e-6
        commander.on_offboard_target(OffboardTarget(now, north_m_s=speed))
        commander.update(now, estimate(now, north, velocity=(speed, 0.0, 0.0)))
        if commander.mode != "offboard":
            return north
    return None


def armed_in_offboard(fence, **params):
    commander, events = commander_with(fence, **params)
    commander.update(0, estimate(0))
    assert commander.arm() == ACCEPTED
    commander.on_offboard_target(OffboardTarget(DT_US, north_m_s=0.0))
    commander.update(DT_US, estimate(DT_US))
    assert commander.set_mode("offboard") == ACCEPTED
    return commander, events


def test_a_breach_holds_and_says_why():
    commander, events = armed_in_offboard(Fence(inclusions=(Circle(0, 0, 8),)))
    left_at = fly_north(commander, 3.0, 5.0)
    # found at the first 0.2 s check past the fence
    assert 8.0 < left_at <= 8.0 + 3.0 * 0.2 + 1e-6
    assert commander.mode == "hold" and commander.failsafe == "geofence"
    assert any("Failsafe: geofence (approaching or outside geofence), holding" in e for e in events)
    # the hold brakes along the velocity (the carrot's goal is the stopping point)
    assert commander._goal[0] == pytest.approx(left_at + 9.0 / (2 * 1.5), abs=0.02)


def test_prediction_acts_a_braking_distance_before_the_fence():
    commander, _ = armed_in_offboard(Fence(inclusions=(Circle(0, 0, 8),)), GF_PREDICT=1)
    left_at = fly_north(commander, 3.0, 5.0)
    reach = braking_distance_m(3.0, 1.5, 4.0)
    assert 8.0 - reach < left_at <= 8.0 - reach + 3.0 * 0.2 + 1e-6
    assert left_at + 9.0 / (2 * 1.5) < 8.0       # it comes to a stop inside


def test_each_breach_acts_once_and_a_mode_change_clears_it():
    commander, events = armed_in_offboard(Fence(inclusions=(Circle(0, 0, 8),)))
    left_at = fly_north(commander, 3.0, 5.0)
    # the user takes over (PX4: a mode switch escapes the geofence hold) while still outside
    commander.on_offboard_target(OffboardTarget(commander.now_us, north_m_s=-1.0))
    assert commander.set_mode("offboard") == ACCEPTED and commander.failsafe is None
    t0 = commander.now_us
    for k in range(1, 200):        # 0.8 s further out, no new action: the breach is not new
        now = t0 + k * DT_US
        commander.on_offboard_target(OffboardTarget(now, north_m_s=1.0))
        commander.update(now, estimate(now, left_at + 0.5))
    assert commander.mode == "offboard"
    breaches = sum("geofence" in e for e in events)
    # back inside, then out again: a new breach
    commander.update(commander.now_us + 250_000, estimate(commander.now_us + 250_000, 0.0))
    assert commander.fence_breached is None
    assert fly_north(commander, 3.0, 5.0) is not None
    assert sum("geofence" in e for e in events) == breaches + 1


@pytest.mark.parametrize("action, mode", [(geofence.ACTION_RTL, "rtl"), (geofence.ACTION_LAND, "land")])
def test_return_and_land_actions(action, mode):
    commander, _ = armed_in_offboard(Fence(), GF_ACTION=action, GF_MAX_HOR_DIST=5.0)
    assert fly_north(commander, 2.0, 5.0) == pytest.approx(5.0, abs=0.45)
    assert commander.mode == mode


def test_warning_only_reports_and_none_does_nothing():
    commander, events = armed_in_offboard(Fence(), GF_ACTION=geofence.ACTION_WARN, GF_MAX_HOR_DIST=5.0)
    assert fly_north(commander, 2.0, 4.0) is None
    assert any("Geofence violation: exceeding maximum distance to Home" in e for e in events)
    commander, events = armed_in_offboard(Fence(), GF_ACTION=geofence.ACTION_NONE, GF_MAX_HOR_DIST=5.0)
    assert fly_north(commander, 2.0, 4.0) is None
    assert not any("eofence" in e for e in events)


def test_terminate_stops_the_motors():
    commander, events = armed_in_offboard(Fence(), GF_ACTION=geofence.ACTION_TERMINATE,
                                          GF_MAX_VER_DIST=10.0)
    now = commander.now_us + 250_000
    commander.update(now, estimate(now, altitude=10.5))
    assert not commander.armed
    assert any("flight termination" in e for e in events)


def test_the_ceiling_is_predicted_when_climbing():
    commander, _ = armed_in_offboard(Fence(), GF_MAX_VER_DIST=10.0, GF_PREDICT=1)
    now = commander.now_us + 250_000
    commander.update(now, estimate(now, altitude=6.0, velocity=(0.0, 0.0, -3.0)))
    assert commander.mode == "hold"
    now += 250_000                 # a fresh breach cannot come from descending under it
    commander2, _ = armed_in_offboard(Fence(), GF_MAX_VER_DIST=10.0, GF_PREDICT=1)
    commander2.update(now, estimate(now, altitude=9.5, velocity=(0.0, 0.0, 3.0)))
    assert commander2.mode == "offboard"


def test_arming_outside_an_inclusion_fence_is_refused():
    commander, events = commander_with(Fence(inclusions=(Circle(20, 0, 5),)))
    commander.update(0, estimate(0, altitude=0.0))
    assert commander.arm() == TEMPORARILY_REJECTED
    assert events[-1] == "Arming denied: Geofence violation: approaching or outside geofence"
    commander.update(DT_US, estimate(DT_US, north=20.0, altitude=0.0))
    assert commander.arm() == ACCEPTED
    # GF_ACTION 0 disables the check (as PX4)
    commander, _ = commander_with(Fence(inclusions=(Circle(20, 0, 5),)), GF_ACTION=0)
    commander.update(0, estimate(0, altitude=0.0))
    assert commander.arm() == ACCEPTED


def test_a_reposition_outside_is_taken_but_not_flown():
    commander, events = commander_with(Fence(inclusions=(Circle(0, 0, 8),)))
    commander.update(0, estimate(0))
    assert commander.arm() == ACCEPTED
    commander.update(DT_US, estimate(DT_US))
    assert commander.reposition(25.0, 0.0, None, None, True) == ACCEPTED
    assert events[-1] == "Reposition is outside geofence"
    assert commander.goal_reached() and commander.mode == "hold"
    assert commander.reposition(5.0, 0.0, None, None, True) == ACCEPTED
    assert commander._goal == (5.0, 0.0, 3.0)


def test_a_mission_with_a_waypoint_outside_is_not_started():
    from autopilot.vehicle.mission import NavStep
    step = NavStep(0, 16, 25.0, 0.0, 5.0, True, 0.0, 0.0, None, 0, 0.0)
    commander, events = commander_with(Fence(inclusions=(Circle(0, 0, 8),)))
    commander.set_mission((step,))
    commander.update(0, estimate(0, altitude=0.0))
    assert commander.set_mode("mission") == TEMPORARILY_REJECTED
    assert events[-1] == "Geofence violation for waypoint 1"
    commander.set_fence(Fence(inclusions=(Circle(0, 0, 30),)))
    assert commander.set_mode("mission") == ACCEPTED


def test_the_fence_holds_a_vehicle_flown_on_the_sticks():
    from autopilot.vehicle.manual_control import Sticks
    commander, events = commander_with(Fence(inclusions=(Circle(0, 0, 8),)), GF_PREDICT=1)
    commander.update(0, estimate(0))
    commander.on_manual_control(Sticks(0, 0.0, 0.0, 0.0, 0.0))
    assert commander.arm() == ACCEPTED and commander.set_mode("position") == ACCEPTED
    t0 = commander.now_us
    for k in range(1, 2000):                    # full pitch stick: the vehicle flies north
        now = t0 + k * DT_US
        commander.on_manual_control(Sticks(now, 1.0, 0.0, 0.0, 0.0))
        commander.update(now, estimate(now, north=3.0 * k * DT_US * 1e-6,
                                       velocity=(3.0, 0.0, 0.0)))
        if commander.mode != "position":
            break
    assert commander.mode == "hold" and commander.failsafe == "geofence"
    assert any("Failsafe: geofence" in e for e in events)
