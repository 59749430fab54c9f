"""Stick flight (issue 18): MANUAL_CONTROL read as PX4 reads it, the stick modes' set-points,
and the manual-control-loss failsafe (pure; the process flights are in
tests/sitl/test_manual_control_sitl.py)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from autopilot.core.control import VehicleEstimate
from autopilot.vehicle import manual_control as mc
from autopilot.vehicle.commander import ACCEPTED, TEMPORARILY_REJECTED, Commander
from autopilot.vehicle.manual_control import Sticks, sticks_from_message
from params.schema import ParamSchema
from params.store import ParamStore

DT_US = 4000
DEFAULTS = ParamStore(ParamSchema.load()).values()


@given(st.integers(-32768, 32767), st.integers(-32768, 32767), st.integers(-32768, 32767),
       st.integers(-32768, 32767))
def test_every_axis_is_clamped_into_range(x, y, z, r):
    sticks = sticks_from_message(0, x, y, z, r)
    for value in sticks[1:]:
        assert -1.0 <= value <= 1.0
    assert sticks.pitch == (0.0 if x == mc.AXIS_UNUSED else max(-1000, min(1000, x)) / 1000)


def test_pxs_axis_mapping():
    s = sticks_from_message(7, 1000, -500, 1000, 250)
    assert s == Sticks(7, 1.0, -0.5, 1.0, 0.25)
    assert sticks_from_message(0, 0, 0, 500, 0).throttle == 0.0       # the centre
    assert sticks_from_message(0, 0, 0, 0, 0).throttle == -1.0
    unused = sticks_from_message(0, mc.AXIS_UNUSED, mc.AXIS_UNUSED, mc.AXIS_UNUSED, mc.AXIS_UNUSED)
    assert unused[1:] == (0.0, 0.0, 0.0, 0.0)


def test_deadzone_and_expo_as_pxs_math():
    assert mc.deadzone(0.05, 0.1) == 0.0
    assert mc.deadzone(1.0, 0.1) == 1.0 and mc.deadzone(-1.0, 0.1) == -1.0
    assert mc.deadzone(0.55, 0.1) == pytest.approx(0.5)
    assert mc.expo(0.5, 0.6) == pytest.approx(0.4 * 0.5 + 0.6 * 0.125)
    assert mc.expo(1.0, 0.6) == 1.0


def test_sticks_to_velocity_tilt_climb_and_thrust():
    full_forward = Sticks(0, 1.0, 0.0, 0.0, 0.0)
    # forward in the heading frame: north when facing north, east when facing east
    assert mc.velocity_ne_m_s(full_forward, 0.0, DEFAULTS) == pytest.approx((10.0, 0.0))
    assert mc.velocity_ne_m_s(full_forward, math.pi / 2, DEFAULTS) == pytest.approx((0.0, 10.0), abs=1e-9)
    diagonal = mc.velocity_ne_m_s(Sticks(0, 1.0, 1.0, 0.0, 0.0), 0.0, DEFAULTS)
    assert math.hypot(*diagonal) == pytest.approx(10.0)       # the stick vector at most 1 long
    roll, pitch = mc.tilt_rad(full_forward, DEFAULTS)
    assert roll == 0.0 and pitch == pytest.approx(-math.radians(35.0))   # nose down
    assert mc.climb_rate_m_s(Sticks(0, 0, 0, 1.0, 0), DEFAULTS) == DEFAULTS["MPC_Z_VEL_MAX_UP"]
    assert mc.climb_rate_m_s(Sticks(0, 0, 0, -1.0, 0), DEFAULTS) == -DEFAULTS["MPC_Z_VEL_MAX_DN"]
    assert mc.climb_rate_m_s(Sticks(0, 0, 0, 0.05, 0), DEFAULTS) == 0.0
    assert mc.yaw_rate_rad_s(Sticks(0, 0, 0, 0, 1.0), DEFAULTS) == pytest.approx(math.radians(150))
    # stabilized throttle: bottom MPC_MANTHR_MIN, centre the hover thrust, top MPC_THR_MAX
    for throttle, expected in ((-1.0, 0.08), (0.0, 0.4), (1.0, 1.0), (-0.5, 0.24)):
        assert mc.thrust_fraction(Sticks(0, 0, 0, throttle, 0), 0.4, DEFAULTS) == pytest.approx(expected)


# -- the commander flying them ------------------------------------------------------------
def estimate(t_us, north=0.0, east=0.0, altitude=3.0, yaw=0.0):
    return VehicleEstimate(t_us, (north, east, -altitude), (0.0, 0.0, 0.0), (0.0, 0.0, yaw),
                           (0.0, 0.0, 0.0))


def flying(mode, **params):
    events = []
    store = ParamStore(ParamSchema.load())
    for name, value in params.items():
        store.set(name, value)
    commander = Commander(store, None, lambda sev, text: events.append(text))
    commander.thrust_limits_n = (15.0, 40.0)
    commander.update(0, estimate(0))
    commander.on_manual_control(Sticks(0, 0.0, 0.0, 0.0, 0.0))
    assert commander.arm() == ACCEPTED
    assert commander.set_mode(mode) == ACCEPTED
    commander.update(DT_US, estimate(DT_US))
    return commander, events


def steps(commander, sticks, n, **where):
    sp = None
    for _ in range(n):
        now = commander.now_us + DT_US
        commander.on_manual_control(sticks._replace(t_us=now))
        sp = commander.update(now, estimate(now, **where))
    return sp


def test_posctl_flies_the_velocity_and_holds_when_centred():
    commander, _ = flying("position")
    sp = steps(commander, Sticks(0, 1.0, 0.0, 0.0, 0.0), 50)
    assert sp.mode == "position" and sp.north_m_s == pytest.approx(10.0)
    assert sp.north_m == pytest.approx(0.25)           # on its leash of the (still) vehicle
    sp = steps(commander, Sticks(0, 0.0, 0.0, 0.0, 0.0), 50, north=0.25)
    assert (sp.north_m_s, sp.east_m_s, sp.up_m_s) == (0.0, 0.0, 0.0)
    assert sp.north_m == pytest.approx(0.25) and sp.altitude_m == pytest.approx(3.0)


def test_altctl_flies_the_tilt_and_the_climb_rate():
    commander, _ = flying("altctl")
    sp = steps(commander, Sticks(0, 0.0, 0.5, 1.0, 0.0), 25)
    assert sp.mode == "attitude" and sp.thrust_n is None
    assert sp.roll_rad == pytest.approx(0.5 * math.radians(35.0))
    assert sp.up_m_s == DEFAULTS["MPC_Z_VEL_MAX_UP"] and sp.altitude_m > 3.0


def test_stabilized_flies_the_tilt_and_the_thrust():
    commander, _ = flying("stabilized")
    sp = steps(commander, Sticks(0, -1.0, 0.0, 1.0, 0.0), 5)
    assert sp.mode == "attitude" and sp.pitch_rad == pytest.approx(math.radians(35.0))
    assert sp.thrust_n == pytest.approx(40.0)
    sp = steps(commander, Sticks(0, 0.0, 0.0, 0.0, 0.0), 5)
    assert sp.thrust_n == pytest.approx(15.0)            # the centre: hover


def test_manual_modes_need_the_sticks():
    events = []
    commander = Commander(ParamStore(ParamSchema.load()), None, lambda sev, text: events.append(text))
    commander.update(0, estimate(0))
    assert commander.set_mode("altctl") == TEMPORARILY_REJECTED
    assert events[-1] == "Altctl mode rejected: no manual control"
    assert commander.set_mode("position") == ACCEPTED    # (holds without sticks, as before)


@pytest.mark.parametrize("action, mode", [(1, "hold"), (2, "rtl"), (3, "land")])
def test_a_loss_of_sticks_takes_nav_rcl_act(action, mode):
    commander, events = flying("altctl", NAV_RCL_ACT=action)
    steps(commander, Sticks(0, 0.0, 0.0, 0.0, 0.0), 10)
    last = commander.now_us
    for k in range(1, 200):             # 0.8 s without MANUAL_CONTROL (COM_RC_LOSS_T 0.5 s)
        commander.update(last + k * DT_US, estimate(last + k * DT_US))
        if commander.failsafe:
            break
    assert commander.failsafe == "manual control lost" and commander.mode == mode
    assert 0.5e6 < commander.now_us - last <= 0.5e6 + DT_US
    assert any(e.startswith("Failsafe: manual control lost") for e in events)
    steps(commander, Sticks(0, 0.0, 0.0, 0.0, 0.0), 1)
    assert commander.failsafe is None and "Manual control regained" in events


def test_no_failsafe_without_sticks_at_arming_or_when_excepted():
    commander = Commander(ParamStore(ParamSchema.load()), None, lambda *a: None)
    commander.update(0, estimate(0))
    assert commander.arm() == ACCEPTED               # no sticks ever: they are optional
    for k in range(1, 500):
        commander.update(k * DT_US, estimate(k * DT_US))
    assert commander.failsafe is None
    commander, _ = flying("position", COM_RCL_EXCEPT=2)
    assert commander.set_mode("hold") == ACCEPTED
    last = commander.now_us
    for k in range(1, 300):
        commander.update(last + k * DT_US, estimate(last + k * DT_US))
    assert commander.failsafe is None and commander.mode == "hold"
