"""The commander on its own (pure: simulated time and estimates in, set-points out)."""

from __future__ import annotations

import math

import pytest

from autopilot.core.control import VehicleEstimate
from autopilot.vehicle.commander import (
    ACCEPTED,
    DENIED,
    OFFBOARD_LEASH_XY_M,
    OFFBOARD_LEASH_Z_M,
    TEMPORARILY_REJECTED,
    Commander,
    OffboardTarget,
)
from params.schema import ParamSchema
from params.store import ParamStore

DT_US = 1000


def estimate(t_us, north=0.0, east=0.0, altitude=3.0, yaw=0.0, velocity=(0.0, 0.0, 0.0)):
    return VehicleEstimate(t_us, (north, east, -altitude), velocity, (0.0, 0.0, yaw),
                           (0.0, 0.0, 0.0))


@pytest.fixture
def flying():
    """A commander armed and holding at (0, 0, 3 m), with the events it reported."""
    events = []
    commander = Commander(ParamStore(ParamSchema.load()), None,
                          lambda sev, text: events.append(text))
    commander.update(0, estimate(0))
    assert commander.arm() == ACCEPTED
    commander.update(DT_US, estimate(DT_US))
    return commander, events


def enter_offboard(commander, target: OffboardTarget) -> int:
    t_us = commander.now_us + DT_US
    commander.on_offboard_target(target)
    commander.update(t_us, estimate(t_us))
    assert commander.set_mode("offboard") == ACCEPTED
    return t_us


def test_velocity_moves_the_carrot_and_is_fed_forward(flying):
    commander, _ = flying
    t_us = enter_offboard(commander, OffboardTarget(DT_US, east_m_s=1.0, yaw_rad=0.0))
    # the vehicle follows exactly: the carrot moves 1 m per simulated second, from where the
    # vehicle was when offboard started (not from an old hold point), north and altitude held
    for k in range(1, 1001):
        now = t_us + k * DT_US
        commander.on_offboard_target(OffboardTarget(now, east_m_s=1.0, yaw_rad=0.0))
        sp = commander.update(now, estimate(now, east=k * 1e-3))
    assert sp.mode == "position"
    assert sp.east_m == pytest.approx(1.0, abs=1e-9)
    assert (sp.north_m, sp.altitude_m) == (0.0, 3.0)
    assert (sp.north_m_s, sp.east_m_s, sp.up_m_s) == (0.0, 1.0, 0.0)


def test_carrot_stays_on_its_leash_when_the_vehicle_cannot_follow(flying):
    commander, _ = flying
    t_us = enter_offboard(commander, OffboardTarget(DT_US, north_m_s=5.0, up_m_s=-1.0))
    for k in range(1, 3001):       # 3 s with the vehicle not moving at all
        now = t_us + k * DT_US
        commander.on_offboard_target(OffboardTarget(now, north_m_s=5.0, up_m_s=-1.0))
        sp = commander.update(now, estimate(now))
    assert commander.mode == "offboard" and commander.failsafe is None
    assert sp.north_m == pytest.approx(OFFBOARD_LEASH_XY_M)
    assert sp.altitude_m == pytest.approx(3.0 - OFFBOARD_LEASH_Z_M)
    assert sp.north_m_s == 5.0 and sp.up_m_s == -1.0


def test_position_with_velocity_tracks_the_position_and_feeds_the_velocity(flying):
    commander, _ = flying
    t_us = enter_offboard(commander, OffboardTarget(DT_US, north_m=4.0, east_m=-1.0,
                                                    altitude_m=5.0, north_m_s=0.5))
    sp = commander.update(t_us + DT_US, estimate(t_us + DT_US))
    assert (sp.north_m, sp.east_m, sp.altitude_m) == (4.0, -1.0, 5.0)
    assert (sp.north_m_s, sp.east_m_s) == (0.5, 0.0)


def test_yaw_rate_turns_the_heading_set_point(flying):
    commander, _ = flying
    t_us = enter_offboard(commander, OffboardTarget(DT_US, yaw_rate_rad_s=0.2))
    for k in range(1, 501):       # 0.5 s; the vehicle turns with the set-point
        sp = commander.update(t_us + k * DT_US, estimate(t_us + k * DT_US, yaw=0.2 * k * 1e-3))
    assert sp.yaw_rad == pytest.approx(0.1, abs=1e-9) and sp.yaw_rate_rad_s == 0.2


def test_velocity_set_points_are_limited_as_px4_limits_them(flying):
    commander, _ = flying
    commander.on_offboard_target(OffboardTarget(0, north_m_s=30.0, east_m_s=40.0, up_m_s=-9.0))
    target = commander.offboard
    limit = commander.params.get("MPC_XY_VEL_MAX")
    assert math.hypot(target.north_m_s, target.east_m_s) == pytest.approx(limit)
    assert target.north_m_s / target.east_m_s == pytest.approx(0.75)       # direction kept
    assert target.up_m_s == -commander.params.get("MPC_Z_VEL_MAX_DN")
    commander.on_offboard_target(OffboardTarget(0, up_m_s=9.0))
    assert commander.offboard.up_m_s == commander.params.get("MPC_Z_VEL_MAX_UP")


def test_offboard_needs_a_setpoint_stream_of_at_least_2_hz(flying):
    """PX4's proof of life: OFFBOARD is selected only while set-points stream at >= 2 Hz; one
    set-point 0.7 s old (inside COM_OF_LOSS_T = 1 s, which the old rule took) is no stream."""
    commander, events = flying
    assert commander.params.get("COM_OF_LOSS_T") == 1.0
    commander.on_offboard_target(OffboardTarget(commander.now_us, altitude_m=3.0))
    run(commander, 0.7)
    assert commander.set_mode("offboard") != ACCEPTED
    assert commander.mode == "hold" and "no recent offboard set-point" in events[-1]
    run(commander, 0.3, offboard_target=lambda t: OffboardTarget(t, altitude_m=3.0))
    assert commander.set_mode("offboard") == ACCEPTED


def test_an_attitude_target_flies_its_own_thrust_and_holds_no_altitude(flying):
    """The last set-point defines what is controlled: an attitude target after an altitude
    target flies the attitude and its thrust (zero when the GCS ignored the thrust, as PX4),
    never the earlier altitude; the next position target starts from where the vehicle is."""
    commander, _ = flying
    t_us = enter_offboard(commander, OffboardTarget(DT_US, altitude_m=5.0))
    commander.on_offboard_target(OffboardTarget(t_us, 0.1, 0.0, 0.0, 0.0))
    sp = commander.update(t_us + DT_US, estimate(t_us + DT_US, altitude=2.0))
    assert (sp.mode, sp.roll_rad, sp.thrust_n) == ("attitude", 0.1, 0.0)
    commander.on_offboard_target(OffboardTarget(t_us + DT_US, north_m_s=0.0, east_m_s=0.0))
    sp = commander.update(t_us + 2 * DT_US, estimate(t_us + 2 * DT_US, altitude=2.0))
    assert (sp.mode, sp.thrust_n, sp.altitude_m) == ("position", None, 2.0)


def test_smesc_excitation_keeps_the_velocity_feed_forward():
    """SMESC's excitation moves the references and keeps the velocity feed-forward."""
    from autopilot.vehicle.autotune import SmescAutotune
    from autopilot.vehicle.flight_stack import FlightStack
    from simlink.contract.wire import HilStateQuaternion

    store = ParamStore(ParamSchema.load())
    store.set("SYS_EST_SRC", 0)          # the state source: HIL_STATE_QUATERNION frames below
    stack = FlightStack(store)
    flown = []
    controller_update = stack.controller.update
    stack.controller.update = lambda est, sp, dt: (flown.append(sp), controller_update(est, sp, dt))[1]
    state = HilStateQuaternion(0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 473977420, 85455940,
                               488000, 0, 0, 0, 0, 0, 0, 0, 0)      # at home, on the ground
    stack.control_step(state, None)
    stack.autotune = SmescAutotune(stack.params, 0)
    stack.commander.arm()
    stack.commander.on_offboard_target(OffboardTarget(0, east_m_s=1.0))
    assert stack.commander.set_mode("offboard") == ACCEPTED
    stack.control_step(state._replace(time_usec=1000), None)
    assert flown[-1].east_m_s == 1.0
    # roll steps first (+A/2 in its first window); altitude is not excited before its offset
    assert flown[-1].roll_rad == pytest.approx(stack.commander.setpoint.roll_rad
                                               + 0.5 * math.radians(stack.params.get("SMESC_EXC_ATT")))
    assert flown[-1].altitude_m == stack.commander.setpoint.altitude_m


def run(commander, seconds: float, altitude=3.0, offboard_target=None, **est):
    """Step the commander ``seconds`` of simulated time; the estimate held at ``altitude``."""
    t_us = commander.now_us
    for _ in range(int(seconds * 1e6) // DT_US):
        t_us += DT_US
        if offboard_target is not None:
            commander.on_offboard_target(offboard_target(t_us))
        commander.update(t_us, estimate(t_us, altitude=altitude, **est))


def test_a_manual_disarm_ends_the_failsafe_and_the_next_flight_has_none(flying):
    """Issue 13, unsafe bug 2: offboard loss → hold → land; the user disarms on touchdown
    before COM_DISARM_LAND; the re-armed vehicle must not resume the old failsafe."""
    commander, events = flying
    params = commander.params
    params.set("COM_FS_HOLD_T", 1.0)
    params.set("COM_DISARM_LAND", 10.0)
    run(commander, 0.5, offboard_target=lambda t: OffboardTarget(t, north_m=0.0, east_m=0.0,
                                                                 altitude_m=3.0))
    assert commander.set_mode("offboard") == ACCEPTED
    run(commander, 1.5)                        # set-points stop: offboard lost after 1 s
    assert commander.failsafe == "offboard lost" and commander.mode == "hold"
    run(commander, 1.0)                        # COM_FS_HOLD_T later: landing
    assert commander.mode == "land"
    run(commander, 0.5, altitude=0.0)          # touchdown: landed, not yet auto-disarmed
    assert commander.armed and "Landing detected" in events
    assert commander.disarm() == ACCEPTED
    assert commander.failsafe is None and commander.mode == "hold"
    events.clear()
    assert commander.arm() == ACCEPTED and commander.mode == "hold"
    assert commander.takeoff(float("nan"), 0.0) == ACCEPTED
    run(commander, 0.1, altitude=2.5)         # climbed: take-off complete, holding
    assert commander.mode == "hold"
    run(commander, 10.0, altitude=2.5)        # far longer than COM_FS_HOLD_T
    assert commander.mode == "hold" and commander.failsafe is None
    assert not [e for e in events if "Failsafe" in e], events


def lose_offboard(commander, after_s: float) -> None:
    """Offboard set-points for 0.5 s, OFFBOARD selected, then ``after_s`` with none."""
    run(commander, 0.5, offboard_target=lambda t: OffboardTarget(t, altitude_m=3.0))
    assert commander.set_mode("offboard") == ACCEPTED
    run(commander, after_s)


def test_auto_disarm_after_a_failsafe_landing_leaves_hold(flying):
    commander, events = flying
    commander.params.set("COM_FS_HOLD_T", 0.0)
    lose_offboard(commander, 1.5)
    assert commander.mode == "land"
    run(commander, 2.0, altitude=0.0)         # COM_DISARM_LAND (1 s) after touchdown
    assert not commander.armed and commander.failsafe is None and commander.mode == "hold"


def test_a_mode_the_user_selects_supersedes_an_offboard_loss(flying):
    commander, events = flying
    commander.params.set("COM_FS_HOLD_T", 2.0)
    lose_offboard(commander, 1.5)
    assert commander.failsafe == "offboard lost"
    assert commander.set_mode("position") == ACCEPTED      # the user takes over
    assert commander.failsafe is None
    run(commander, 5.0)                                    # no escalation to land
    assert commander.mode == "position"
    # a GCS link loss is not superseded by a mode change: it clears with the link
    commander.params.set("NAV_DLL_ACT", 1)
    commander.on_gcs_heartbeat()
    run(commander, commander.params.get("COM_DL_LOSS_T") + 0.5)
    assert commander.failsafe == "gcs link lost"
    assert commander.set_mode("hold") == ACCEPTED and commander.failsafe == "gcs link lost"
    commander.on_gcs_heartbeat()
    assert commander.failsafe is None


def follow(commander, seconds: float, start=None):
    """Step ``seconds`` with a vehicle that is exactly where its last set-point was (a perfect
    follower), starting at ``start`` (north, east, altitude); returns the path flown."""
    t_us = commander.now_us
    north, east, altitude = start if start is not None else (0.0, 0.0, 3.0)
    path = []
    for _ in range(int(seconds * 1e6) // DT_US):
        t_us += DT_US
        sp = commander.update(t_us, estimate(t_us, north, east, altitude))
        if not commander.armed:
            break
        north, east, altitude = sp.north_m, sp.east_m, max(sp.altitude_m, 0.0)
        path.append((commander.rtl_phase, north, east, altitude))
    return path


def test_return_climbs_flies_home_at_return_altitude_descends_and_lands(flying):
    commander, events = flying
    params = commander.params
    params.set("RTL_RETURN_ALT", 8.0)
    params.set("RTL_DESCEND_ALT", 4.0)
    params.set("RTL_LAND_DELAY", 1.0)
    commander.update(commander.now_us + DT_US, estimate(commander.now_us + DT_US, 12.0, 5.0))
    assert commander.return_to_launch() == ACCEPTED and commander.mode == "rtl"
    path = follow(commander, 60.0, start=(12.0, 5.0, 3.0))
    phases = [p[0] for p in path]
    assert [ph for i, ph in enumerate(phases) if i == 0 or phases[i - 1] != ph] == [
        "climb", "return", "descend", "loiter", "land"]
    climb = [p for p in path if p[0] == "climb"]
    assert all(math.hypot(n - 12.0, e - 5.0) < 1e-9 for _, n, e, _ in climb)   # straight up
    home_leg = [p for p in path if p[0] == "return"]
    assert all(abs(a - 8.0) < 0.3 for *_, a in home_leg)              # at RTL_RETURN_ALT
    assert math.hypot(home_leg[-1][1], home_leg[-1][2]) < 0.3
    loiter = [p for p in path if p[0] == "loiter"]
    assert all(abs(a - 4.0) < 0.3 for *_, a in loiter)                # at RTL_DESCEND_ALT
    assert 0.9 < len(loiter) * DT_US * 1e-6 < 1.1                       # RTL_LAND_DELAY
    assert not commander.armed and commander.mode == "hold"          # landed, disarmed
    assert "Disarmed after landing" in events


def test_return_from_above_the_return_altitude_does_not_descend_first(flying):
    commander, _ = flying
    commander.params.set("RTL_RETURN_ALT", 5.0)
    commander.params.set("RTL_DESCEND_ALT", 30.0)       # capped to the return altitude
    commander.update(commander.now_us + DT_US, estimate(commander.now_us + DT_US, altitude=9.0))
    assert commander.return_to_launch() == ACCEPTED
    path = follow(commander, 30.0, start=(0.0, 0.0, 9.0))
    assert max(a for *_, a in path) < 9.0 + 1e-6
    assert all(abs(a - 9.0) < 0.3 for ph, *_, a in path if ph in ("climb", "return"))
    assert any(abs(a - 5.0) < 0.3 for ph, *_, a in path if ph == "loiter")


def test_return_is_refused_on_the_ground_and_disarmed():
    commander = Commander(ParamStore(ParamSchema.load()), None, lambda sev, text: None)
    commander.update(0, estimate(0, altitude=0.0))
    assert commander.return_to_launch() != ACCEPTED          # disarmed
    assert commander.arm() == ACCEPTED
    assert commander.return_to_launch() != ACCEPTED          # landed
    assert commander.mode == "hold"


@pytest.mark.parametrize("param, value, mode", [
    ("NAV_DLL_ACT", 1, "hold"), ("NAV_DLL_ACT", 2, "rtl"), ("NAV_DLL_ACT", 3, "land"),
    ("COM_OBL_ACT", 0, "land"), ("COM_OBL_ACT", 1, "hold"), ("COM_OBL_ACT", 2, "rtl")])
def test_failsafe_actions_have_px4s_values(flying, param, value, mode):
    commander, events = flying
    commander.params.set(param, value)
    if param == "NAV_DLL_ACT":
        commander.on_gcs_heartbeat()
        run(commander, commander.params.get("COM_DL_LOSS_T") + 0.1)
    else:
        lose_offboard(commander, 1.1)
    assert commander.failsafe is not None and commander.mode == mode, events


@pytest.mark.parametrize("action, at_critical, at_emergency", [
    (0, "hold", "hold"), (2, "land", "land"), (3, "rtl", "land")])
def test_low_battery_failsafe_has_px4s_levels_and_actions(flying, action, at_critical,
                                                          at_emergency):
    commander, events = flying
    commander.params.set("COM_LOW_BAT_ACT", action)
    commander.on_battery(0.14)                         # below BAT_LOW_THR: a warning only
    assert commander.battery_level == "low" and commander.mode == "hold"
    commander.on_battery(0.06)                         # critical
    assert commander.battery_level == "critical" and commander.mode == at_critical
    commander.on_battery(0.04)                         # emergency
    assert commander.mode == at_emergency
    assert sum("Battery" in e for e in events) == 3    # each level said once
    run(commander, 2.0, altitude=0.0)                  # down: disarmed
    assert not commander.armed or action == 0
    commander.disarm(force=True)
    assert commander.arm() != ACCEPTED                 # no arming on a critical battery


def test_simulated_battery_drains_with_thrust_and_stops_at_its_minimum():
    from autopilot.vehicle.battery import SimulatedBattery
    battery = SimulatedBattery()
    battery.update(1.0, 1.0, False, 60.0, 0.5)
    assert battery.remaining == 1.0                    # disarmed: no drain
    battery.update(6.0, 1.0, True, 60.0, 0.0)          # hover for 6 s of 60: 10 %
    assert battery.remaining == pytest.approx(0.9)
    battery.update(6.0, 2.0, True, 60.0, 0.0)          # twice the thrust, twice the drain
    assert battery.remaining == pytest.approx(0.7)
    before = battery.state.voltage_v
    battery.update(600.0, 1.0, True, 60.0, 0.5)
    assert battery.remaining == 0.5 and battery.state.voltage_v < before


def test_cached_params_follow_every_param_change(flying):
    """The commander copies the params once per param-store version: every read after a
    change sees the new value, exactly the store's."""
    commander, _ = flying
    store = commander.params
    names = [d.name for d in store.schema]
    for _k, (name, value) in enumerate((("COM_DL_LOSS_T", 7.5), ("NAV_DLL_ACT", 2),
                                       ("MPC_XY_CRUISE", 3.25), ("COM_DL_LOSS_T", 2.0))):
        store.set(name, value)
        assert commander._param(name) == store.get(name) == value
        assert all(commander._param(n) == store.get(n) for n in names)
    # and the failsafe timing reads the new value: a GCS heartbeat, then silence
    t_us = commander.now_us + DT_US
    commander.on_gcs_heartbeat()
    store.set("COM_DL_LOSS_T", 1.0)
    while commander.failsafe is None and t_us < 5_000_000:
        commander.update(t_us, estimate(t_us))
        t_us += DT_US
    assert commander.failsafe == "gcs link lost"
    assert 1_000_000 < t_us - DT_US - commander.gcs_heartbeat_us <= 1_000_000 + 2 * DT_US


# -- Return's cone and the staged landing, as PX4's (issue 18) ------------------------------
@pytest.mark.parametrize("distance, expected", [
    (0.0, 0.0), (3.0, 6.0), (10.0, 20.0),     # within NAV_ACC_RAD (10 m): twice the distance
    (17.0, 60.0), (100.0, 60.0)])             # beyond RTL_MIN_DIST (10 m): RTL_RETURN_ALT
def test_return_height_follows_pxs_cone_rules(distance, expected):
    commander = Commander(ParamStore(ParamSchema.load()), None, lambda *a: None)
    assert commander._return_height_m(distance) == pytest.approx(expected)


def test_return_cone_inside_rtl_min_dist():
    store = ParamStore(ParamSchema.load())
    store.set("NAV_ACC_RAD", 2.0)
    store.set("RTL_MIN_DIST", 20.0)
    commander = Commander(store, None, lambda *a: None)
    assert commander._return_height_m(15.0) == pytest.approx(15.0)          # 45°: the distance
    assert commander._return_height_m(3.0) == pytest.approx(4.0)            # ≥ 2·NAV_ACC_RAD
    assert commander._return_height_m(25.0) == pytest.approx(60.0)
    store.set("RTL_CONE_ANG", 0)
    assert commander._return_height_m(3.0) == pytest.approx(60.0)           # no cone


def test_landing_descends_fast_high_up_and_slowly_near_the_ground(flying):
    commander, _ = flying
    assert commander._landing_speed_m_s(30.0) == commander._param("MPC_Z_VEL_MAX_DN")
    assert commander._landing_speed_m_s(7.5) == pytest.approx(
        (commander._param("MPC_Z_VEL_MAX_DN") + 0.7) / 2)
    assert commander._landing_speed_m_s(3.0) == pytest.approx(0.7)
    # the set-point from 20 m: 10 m at the fast rate, then slower
    t_us = commander.now_us
    commander.update(t_us, estimate(t_us, altitude=20.0))
    assert commander.land() == ACCEPTED
    for k in range(1, 4001):
        now = t_us + k * DT_US
        sp = commander.update(now, estimate(now, altitude=20.0))
    fast = commander._param("MPC_Z_VEL_MAX_DN")
    assert sp.altitude_m == pytest.approx(20.0 - fast * 4.0, abs=1e-6)


# -- DO_ORBIT ---------------------------------------------------------------------------------
def test_orbit_turns_counter_clockwise_then_holds(flying):
    commander, events = flying
    assert commander.start_orbit(0.0, 0.0, 3.0, 0.5, 2.0, 0, 1) == DENIED       # < 1 m
    assert commander.start_orbit(0.0, 0.0, 3.0, -4.0, 2.0, 9, 1) == DENIED      # yaw mode
    # a vehicle that is wherever it is told: around a centre 4 m south, once, counter-clockwise
    commander.update(commander.now_us + DT_US, estimate(commander.now_us + DT_US, north=0.0))
    assert commander.start_orbit(-4.0, 0.0, 3.0, -4.0, 2.0, 0, 1) == ACCEPTED
    assert commander.mode == "orbit" and commander.orbit.direction == -1
    north, east = 0.0, 0.0
    bearings = []
    start_us = commander.now_us
    for _ in range(20_000):
        now = commander.now_us + DT_US
        sp = commander.update(now, estimate(now, north=north, east=east, yaw=0.0))
        if commander.mode != "orbit":
            break
        north, east = sp.north_m, sp.east_m
        bearings.append(math.atan2(east, north + 4.0))
    assert commander.mode == "hold" and "Orbit complete (1 turns): holding" in events
    turned = sum(math.remainder(b - a, 2 * math.pi) for a, b in zip(bearings, bearings[1:]))
    assert turned == pytest.approx(-2 * math.pi, abs=0.05)
    # one turn of 2π·4 m at 2 m/s: 12.6 s
    assert (commander.now_us - start_us) * 1e-6 == pytest.approx(2 * math.pi * 4 / 2.0, rel=0.05)


def test_orbit_is_refused_outside_the_fence_and_on_the_ground():
    from autopilot.vehicle.geofence import Circle, Fence
    events = []
    commander = Commander(ParamStore(ParamSchema.load()), None, lambda sev, text: events.append(text))
    commander.update(0, estimate(0, altitude=0.0))
    assert commander.start_orbit(None, None, None, 5.0, None, None, None) == TEMPORARILY_REJECTED
    commander.update(DT_US, estimate(DT_US))
    assert commander.arm() == ACCEPTED
    commander.set_fence(Fence(inclusions=(Circle(0.0, 0.0, 8.0),)))
    assert commander.start_orbit(5.0, 0.0, 3.0, 5.0, None, None, None) == DENIED
    assert events[-1] == "Orbit is outside geofence"
    assert commander.start_orbit(0.0, 0.0, 3.0, 5.0, None, None, None) == ACCEPTED
    assert commander.set_mode("orbit") == DENIED          # only DO_ORBIT gives it its circle


def test_landed_latches_through_touchdown_noise_and_releases_on_a_climb(flying):
    """The land detector latches (as PX4's): the estimate's noise at touchdown (9 cm, 0.2 m/s:
    outside the 8 cm / 0.15 m/s entry) does not turn a landed vehicle back into a flying one,
    so a disarm sent on the ON_GROUND a ground station saw is accepted; a climb releases it."""
    commander, _ = flying
    run(commander, 0.2, altitude=0.3)
    assert not commander.landed()
    run(commander, 0.2, altitude=0.0)
    assert commander.landed()
    run(commander, 0.05, altitude=0.09, velocity=(0.0, 0.0, 0.2))     # the noise at touchdown
    assert commander.landed()
    assert commander.disarm() == ACCEPTED
    assert commander.arm() == ACCEPTED
    run(commander, 0.05, altitude=0.3, velocity=(0.0, 0.0, -0.5))     # climbing away
    assert not commander.landed()
    run(commander, 0.05, altitude=0.09, velocity=(0.0, 0.0, 0.2))     # not low and still yet
    assert not commander.landed()
