"""Tests for autopilot.core.control: the PID cascade on the NOMINAL airframe."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.core.control import (
    MIN_TILT_COSINE,
    POSITION_LOOP_PERIOD_US,
    ControllerGains,
    FlightController,
    FlightSetpoint,
    VehicleEstimate,
    wrap_pi,
)
from autopilot.core.mixer import MixerStatus
from autopilot.core.pid import PidGains
from params.schema import ParamSchema
from simlink import dynamics as dyn
from simlink.contract.airframe import NOMINAL
from simlink.dynamics import PlantConstants

PROP = settings(derandomize=True, database=None, deadline=None, max_examples=300)
DT = 0.001
ATT = PidGains(0.25, 0.05, 0.05)
GAINS = ControllerGains(roll=ATT, pitch=ATT, yaw=PidGains(0.15, 0.02, 0.06),
                        altitude=PidGains(4.0, 1.5, 4.0), position=PidGains(0.1, 0.5, 0.0))


def estimate(t_us=0, pos=(0.0, 0.0, -5.0), vel=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0),
             rates=(0.0, 0.0, 0.0)):
    return VehicleEstimate(t_us, pos, vel, euler, rates)


def test_hover_gives_hover_command():
    # At the set-point, at rest, level: every PID term is 0, thrust = m g = 9.81 N, and
    # the mixer gives c = m g / (4 T_max) = 9.81 / 19.62 = 0.5 per motor (T/W = 2).
    fc = FlightController(GAINS, NOMINAL)
    out = fc.update(estimate(), FlightSetpoint(altitude_m=5.0), DT)
    assert out.thrust_n == pytest.approx(9.81, rel=1e-12)
    assert out.torque_frd_nm == (0.0, 0.0, 0.0)
    assert out.motors == pytest.approx((0.5,) * 4, rel=1e-12)
    assert out.mixer == MixerStatus()
    assert out.altitude_setpoint_m == 5.0
    # the same in position mode at the target, and with the shipped default gains
    fc = FlightController(ControllerGains.from_params(ParamSchema.load().defaults()), NOMINAL)
    out = fc.update(estimate(pos=(2.0, -1.0, -5.0)),
                    FlightSetpoint(mode="position", altitude_m=5.0, north_m=2.0, east_m=-1.0), DT)
    assert out.motors == pytest.approx((0.5,) * 4, rel=1e-12)
    assert out.attitude_setpoint_rad == (0.0, 0.0, 0.0)


def test_altitude_error_raises_thrust_with_tilt_compensation():
    # 1 m below the set-point: acc_up = kp·1 + ki·1·dt = 4 + 0.0015 m/s², thrust =
    # m (g + acc_up). Tilted by 0.3 rad in roll (set-point too, so no torque) the thrust is
    # divided by cos 0.3; beyond 60° (cos < 0.5) the compensation stops at 1/0.5.
    fc = FlightController(GAINS, NOMINAL)
    out = fc.update(estimate(pos=(0.0, 0.0, -4.0)), FlightSetpoint(altitude_m=5.0), DT)
    assert out.thrust_n == pytest.approx(9.81 + 4.0 + 1.5 * DT, rel=1e-12)
    assert min(out.motors) > 0.5
    fc = FlightController(GAINS, NOMINAL)
    out = fc.update(estimate(euler=(0.3, 0.0, 0.0)), FlightSetpoint(roll_rad=0.3, altitude_m=5.0), DT)
    assert out.thrust_n == pytest.approx(9.81 / math.cos(0.3), rel=1e-12)
    fc = FlightController(GAINS, NOMINAL)
    out = fc.update(estimate(euler=(1.2, 0.0, 0.0)), FlightSetpoint(altitude_m=5.0), DT)
    assert out.thrust_n == pytest.approx(9.81 / MIN_TILT_COSINE, rel=1e-12)


def test_attitude_error_gives_torque_of_right_sign():
    # roll set-point 0.1 rad above the estimate: torque = kp·0.1 + ki·0.1·dt > 0, which
    # the mixer turns into u4 (left) > u2 (right): positive roll (right wing down).
    fc = FlightController(GAINS, NOMINAL)
    out = fc.update(estimate(), FlightSetpoint(roll_rad=0.1, altitude_m=5.0), DT)
    assert out.torque_frd_nm[0] == pytest.approx(0.25 * 0.1 + 0.05 * 0.1 * DT, rel=1e-12)
    assert out.motors[3] > out.motors[1]
    # attitude set-points are clamped to the tilt limit (35°)
    out = fc.update(estimate(), FlightSetpoint(pitch_rad=-1.0, altitude_m=5.0), DT)
    assert out.attitude_setpoint_rad[1] == pytest.approx(-math.radians(35.0))


def test_position_loop_runs_every_20_ms_of_timestamp():
    # Position gains kp = 0.1 rad/m, ki = 0.5 rad/(m s), kd = 0. The outer loop runs at the
    # first position-mode call (dt taken as 20 ms) and then only once 20 ms of *timestamp*
    # have elapsed, with dt = the elapsed time:
    #   t = 0      err 1: I = 0.5·1·0.02 = 0.01,        tilt_n = 0.1 + 0.01 = 0.11
    #   t < 20 ms  err 2: not run, set-point stays -0.11 (pitch; target north, yaw 0)
    #   t = 20 ms  err 2: I = 0.01 + 0.5·2·0.02 = 0.03,  tilt_n = 0.2 + 0.03 = 0.23
    #   t = 30, 39.999 ms: not run
    #   t = 45 ms  err 2: I = 0.03 + 0.5·2·0.025 = 0.055, tilt_n = 0.255
    assert POSITION_LOOP_PERIOD_US == 20_000
    fc = FlightController(GAINS, NOMINAL)
    sp = FlightSetpoint(mode="position", altitude_m=5.0, north_m=1.0)

    def pitch_sp(t_us, north):
        return fc.update(estimate(t_us, pos=(north, 0.0, -5.0)), sp, DT).attitude_setpoint_rad[1]

    assert pitch_sp(0, 0.0) == pytest.approx(-0.11, rel=1e-12)
    for t_us in range(1000, 20_000, 1000):
        assert pitch_sp(t_us, -1.0) == pytest.approx(-0.11, rel=1e-12)
    assert fc.north.integrator == pytest.approx(0.01, rel=1e-12)
    assert pitch_sp(20_000, -1.0) == pytest.approx(-0.23, rel=1e-12)
    assert pitch_sp(30_000, -1.0) == pytest.approx(-0.23, rel=1e-12)
    assert pitch_sp(39_999, -1.0) == pytest.approx(-0.23, rel=1e-12)
    assert pitch_sp(45_000, -1.0) == pytest.approx(-0.255, rel=1e-12)
    # leaving position mode forgets the loop's phase: back in position mode it runs at once
    fc.update(estimate(46_000), FlightSetpoint(altitude_m=5.0), DT)
    assert pitch_sp(47_000, -1.0) == pytest.approx(-(0.2 + 0.055 + 0.5 * 2 * 0.02), rel=1e-12)


@pytest.mark.parametrize("yaw, target, expected_roll_sign, expected_pitch_sign", [
    (0.0, (1.0, 0.0), 0, -1),            # target north, facing north: nose down
    (0.0, (0.0, 1.0), +1, 0),            # target east, facing north: right wing down
    (0.0, (-1.0, 0.0), 0, +1),           # target south: nose up
    (math.pi / 2, (1.0, 0.0), -1, 0),    # target north, facing east: it is on the left
    (math.pi / 2, (0.0, 1.0), 0, -1),    # target east, facing east: nose down
])
def test_position_loop_tilt_signs(yaw, target, expected_roll_sign, expected_pitch_sign):
    # P only (kp = 0.1 rad/m, ki = 0 here) so the magnitude is 0.1 rad per metre of error.
    gains = ControllerGains(ATT, ATT, ATT, GAINS.altitude, PidGains(0.1, 0.0, 0.0))
    fc = FlightController(gains, NOMINAL)
    sp = FlightSetpoint(mode="position", altitude_m=5.0, north_m=target[0], east_m=target[1],
                        yaw_rad=yaw)
    roll_sp, pitch_sp, _ = fc.update(estimate(euler=(0.0, 0.0, yaw)), sp, DT).attitude_setpoint_rad
    for value, sign in ((roll_sp, expected_roll_sign), (pitch_sp, expected_pitch_sign)):
        if sign == 0:
            assert value == pytest.approx(0.0, abs=1e-15)
        else:
            assert value == pytest.approx(sign * 0.1, rel=1e-12)


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5, math.pi])
def test_position_tilt_accelerates_towards_target(yaw):
    # Close the loop through the plant: at the commanded tilt (hover thrust over the tilt
    # cosine, as the altitude loop commands) the horizontal acceleration of eqs. (2)-(3)
    # points at the target (cosine > 0.999: exact to first order in the small tilt).
    gains = ControllerGains(ATT, ATT, ATT, GAINS.altitude, PidGains(0.02, 0.0, 0.0))
    fc = FlightController(gains, NOMINAL)
    target = np.array([3.0, -2.0])
    sp = FlightSetpoint(mode="position", altitude_m=5.0, north_m=3.0, east_m=-2.0, yaw_rad=yaw)
    roll_sp, pitch_sp, _ = fc.update(estimate(euler=(0.0, 0.0, yaw)), sp, DT).attitude_setpoint_rad
    const = PlantConstants.from_params(NOMINAL)
    w = math.sqrt(const.m * const.g / (4 * const.b * math.cos(roll_sp) * math.cos(pitch_sp)))
    s = dyn.hover_state(5.0)
    s[6:9] = [roll_sp, pitch_sp, yaw]
    s[12:16] = [w] * 4
    d = dyn.state_derivative(s, (w,) * 4, const)
    acc = np.array(d[3:5])
    assert np.dot(acc, target) / (np.linalg.norm(acc) * np.linalg.norm(target)) > 0.999
    assert d[5] == pytest.approx(0.0, abs=1e-12)  # altitude held


def test_set_gains_changes_the_loops():
    fc = FlightController(GAINS, NOMINAL)
    err = estimate(euler=(-0.1, 0.0, 0.0))
    sp = FlightSetpoint(altitude_m=5.0)
    before = fc.update(err, sp, DT).torque_frd_nm[0]
    fc.reset()
    new = ControllerGains(roll=PidGains(0.5, 0.0, 0.05), pitch=ATT, yaw=GAINS.yaw,
                          altitude=PidGains(10.0, 0.0, 0.0), position=PidGains(1.0, 0.0, 0.0),
                          tilt_max_rad=math.radians(10.0), altitude_acc_max_m_s2=4.0)
    fc.set_gains(new)
    assert fc.gains is new
    assert (fc.roll.gains, fc.altitude.gains, fc.north.gains, fc.east.gains) == (
        new.roll, new.altitude, new.position, new.position)
    # roll: kp 0.25 -> 0.5, ki 0.05 -> 0: torque 0.025 + 5e-6 -> 0.05
    assert before == pytest.approx(0.25 * 0.1 + 0.05 * 0.1 * DT, rel=1e-12)
    assert fc.update(err, sp, DT).torque_frd_nm[0] == pytest.approx(0.05, rel=1e-12)
    # altitude: 10 m low with kp = 10 asks 100 m/s², clamped to the new 4 m/s² limit
    out = fc.update(estimate(pos=(0.0, 0.0, 5.0)), FlightSetpoint(altitude_m=5.0), DT)
    assert out.thrust_n == pytest.approx(9.81 + 4.0, rel=1e-12)
    # position: 5 m error with kp = 1 asks 5 rad of tilt, clamped to the new 10°
    fc.reset()
    out = fc.update(estimate(), FlightSetpoint(mode="position", altitude_m=5.0, north_m=5.0), DT)
    assert out.attitude_setpoint_rad[1] == pytest.approx(-math.radians(10.0), rel=1e-12)


def test_reset_clears_integrators_and_phase():
    fc = FlightController(GAINS, NOMINAL)
    sp = FlightSetpoint(mode="position", altitude_m=5.0, north_m=1.0, roll_rad=0.0)
    for k in range(30):
        fc.update(estimate(k * 1000, pos=(0.0, 0.0, -4.0)), sp, DT)
    assert fc.altitude.integrator != 0.0 and fc.north.integrator != 0.0
    fc.reset()
    assert all(pid.integrator == 0.0 for pid in fc.pids())
    # first call after reset runs the position loop even though t did not advance 20 ms
    fc.update(estimate(29_500, pos=(0.0, 0.0, -5.0)), sp, DT)
    assert fc.north.integrator == pytest.approx(0.5 * 1.0 * 0.02, rel=1e-12)


@pytest.mark.parametrize("angle, expected", [
    (0.0, 0.0), (1.0, 1.0), (-1.0, -1.0), (math.pi, -math.pi), (-math.pi, -math.pi),
    (1.5 * math.pi, -0.5 * math.pi), (-1.5 * math.pi, 0.5 * math.pi), (2 * math.pi, 0.0),
    (7.0, 7.0 - 2 * math.pi), (-7.0, -7.0 + 2 * math.pi), (100.0, 100.0 - 32 * math.pi),
])
def test_wrap_pi_values(angle, expected):
    assert wrap_pi(angle) == pytest.approx(expected, abs=1e-12)


def test_wrap_pi_half_open_at_the_ulp_below_minus_pi():
    # (x + π) % 2π rounds to 2π for the float just below -π; the result must still be in
    # [-π, π) (it used to return +π).
    just_below = math.nextafter(-math.pi, -4.0)
    assert -math.pi <= wrap_pi(just_below) < math.pi


@PROP
@given(st.floats(-1e3, 1e3))
def test_wrap_pi_range_and_equivalence(angle):
    # result in [-π, π) and differs from the input by a whole number of turns
    w = wrap_pi(angle)
    assert -math.pi <= w < math.pi
    turns = (angle - w) / (2 * math.pi)
    assert turns == pytest.approx(round(turns), abs=1e-9)
