"""Tests for autopilot.core.mixer: exact inverse of eqs. (8)-(11) and the saturation policy.

Normalized units used in the comments (NOMINAL airframe, T_max = b Ω_max² = 4.905 N):
collective c = T / (4 T_max), roll r = τx / (2 l T_max), pitch p = τy / (2 l T_max),
yaw y = τz b / (4 d T_max); motors u1 = c + p - y, u2 = c - r + y, u3 = c - p - y,
u4 = c + r + y.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.core.mixer import YAW_THRUST_MARGIN, MixerStatus, QuadMixer
from simlink import dynamics as dyn
from simlink.contract.airframe import NOMINAL
from simlink.dynamics import PlantConstants

PROP = settings(derandomize=True, database=None, deadline=None, max_examples=500)

T_MAX = NOMINAL.rotor_thrust_max_n
L = NOMINAL.arm_length_m
D_OVER_B = NOMINAL.drag_coeff_nm_s2 / NOMINAL.thrust_coeff_n_s2


def physical(c, r, p, y):
    """(thrust N, roll, pitch, yaw N m) whose normalized demands are (c, r, p, y)."""
    return 4 * T_MAX * c, 2 * L * T_MAX * r, 2 * L * T_MAX * p, 4 * D_OVER_B * T_MAX * y


def realized(motors):
    """Thrust and torques the motor commands produce, T_i = u_i T_max, eqs. (8)-(11)."""
    t1, t2, t3, t4 = (u * T_MAX for u in motors)
    return (t1 + t2 + t3 + t4, L * (t4 - t2), L * (t1 - t3), D_OVER_B * (-t1 + t2 - t3 + t4))


def normalized(motors):
    u1, u2, u3, u4 = motors
    return ((u1 + u2 + u3 + u4) / 4, (u4 - u2) / 2, (u1 - u3) / 2, (-u1 + u2 - u3 + u4) / 4)


def test_hover_is_half_command():
    # m g = 9.81 N = 2 T_max (thrust-to-weight 2): c = 0.5 on every motor, no flags
    mixer = QuadMixer(NOMINAL)
    assert T_MAX == pytest.approx(4.905, rel=1e-12)
    assert mixer.mix(9.81, 0.0, 0.0, 0.0) == pytest.approx((0.5,) * 4, rel=1e-14)
    assert mixer.status == MixerStatus()


def test_unsaturated_mix_inverts_equations_exactly():
    # A demand well inside the envelope: the motors reproduce it exactly (rel. 1e-12)
    mixer = QuadMixer(NOMINAL)
    demand = (10.5, 0.12, -0.08, 0.01)
    motors = mixer.mix(*demand)
    assert realized(motors) == pytest.approx(demand, rel=1e-12)
    assert mixer.status == MixerStatus()
    assert mixer.thrust_n(motors) == pytest.approx(10.5, rel=1e-12)


@PROP
@given(st.floats(0.3, 0.7), st.floats(-0.1, 0.1), st.floats(-0.1, 0.1), st.floats(-0.1, 0.1))
def test_unsaturated_region_is_exact(c, r, p, y):
    # |r|, |p|, |y| <= 0.1 and c in [0.3, 0.7]: every motor in [0.1, 0.9], nothing limited
    mixer = QuadMixer(NOMINAL)
    demand = physical(c, r, p, y)
    motors = mixer.mix(*demand)
    assert mixer.status == MixerStatus()
    assert realized(motors) == pytest.approx(demand, rel=1e-12, abs=1e-14)


def test_mixer_and_plant_agree():
    # The plant maps u to Ω = Ω_max sqrt(u), so b Ω² = u T_max; feeding the mixed commands
    # to state_derivative (rotors at their commanded speed, zero rates, level) must give
    # back the demanded thrust and torques: m (g - z̈), Ix φ̈, Iy θ̈, Iz ψ̈.
    mixer = QuadMixer(NOMINAL)
    const = PlantConstants.from_params(NOMINAL)
    demand = (11.0, 0.2, -0.15, 0.02)
    rotors = dyn.rotor_speed_command(mixer.mix(*demand), const)
    s = dyn.hover_state(10.0)
    s[12:16] = list(rotors)
    d = dyn.state_derivative(s, rotors, const)
    got = (const.m * (const.g - d[5]), const.ixx * d[9], const.iyy * d[10], const.izz * d[11])
    assert got == pytest.approx(demand, rel=1e-12)


WIDE = st.one_of(st.floats(-1e9, 1e9), st.sampled_from([0.0, -0.0, 1e-300, 1e300, -1e300]))


@PROP
@given(WIDE, WIDE, WIDE, WIDE)
def test_policy_invariants_over_wide_range(thrust, roll, pitch, yaw):
    # For any finite demand: every motor in [0, 1], and what the motors realize obeys the
    # policy — roll/pitch exact unless flagged (then scaled together to |.| = 0.5 with
    # their ratio kept); the collective placed at the nearest value that keeps roll/pitch,
    # then lowered for yaw only (never raised, by at most YAW_THRUST_MARGIN, only when yaw
    # lacks room in the pair it raises); the thrust flags say whether the delivered
    # collective is below or above the demand; yaw exact unless flagged (then cut to the
    # remaining headroom, same sign). Tolerance 1e-12 in normalized units (O(1) commands).
    mixer = QuadMixer(NOMINAL)
    motors = mixer.mix(thrust, roll, pitch, yaw)
    st_ = mixer.status
    assert all(0.0 <= u <= 1.0 for u in motors)
    c0 = thrust / (4 * T_MAX)
    r0, p0 = roll / (2 * L * T_MAX), pitch / (2 * L * T_MAX)
    y0 = yaw / (4 * D_OVER_B * T_MAX)
    c, r, p, y = normalized(motors)
    tol = 1e-12
    spread0 = max(abs(r0), abs(p0))
    assert st_.roll_pitch_limited == (spread0 > 0.5)
    if st_.roll_pitch_limited:
        k = 0.5 / spread0
        assert r == pytest.approx(r0 * k, abs=tol) and p == pytest.approx(p0 * k, abs=tol)
    else:
        assert r == pytest.approx(r0, abs=tol) and p == pytest.approx(p0, abs=tol)
    spread = max(abs(r), abs(p))
    c_rp = min(max(c0, spread), 1 - spread)           # where roll/pitch alone put it
    assert c_rp - YAW_THRUST_MARGIN - tol <= c <= c_rp + tol
    if c < c_rp - tol:                                # lowered: yaw had no room going up
        raised = abs(r) if y0 >= 0 else abs(p)
        assert abs(y0) > 1 - (c_rp + raised) and c_rp - c <= abs(y0) + tol
    assert not (st_.thrust_limited_high and st_.thrust_limited_low)
    if st_.thrust_limited_high:
        assert c <= c0 + tol
    elif st_.thrust_limited_low:
        assert c >= c0 - tol
    else:
        assert c == pytest.approx(c0, abs=tol)
    if st_.yaw_limited:
        assert abs(y) <= abs(y0) + tol and y * math.copysign(1.0, y0) >= -tol
        # the cut yaw uses the whole headroom: some motor sits at a bound
        assert min(motors) < tol or max(motors) > 1 - tol
    else:
        assert y == pytest.approx(y0, abs=tol)


def test_collective_moves_to_keep_roll():
    # c = 1 (thrust 4 T_max) with r = 0.2: c is lowered to 0.8 so roll is intact;
    # u4 = 0.8 + 0.2 = 1, u2 = 0.8 - 0.2 = 0.6, u1 = u3 = 0.8.
    mixer = QuadMixer(NOMINAL)
    motors = mixer.mix(*physical(1.0, 0.2, 0.0, 0.0))
    assert motors == pytest.approx((0.8, 0.6, 0.8, 1.0), abs=1e-12)
    assert mixer.status == MixerStatus(thrust_limited_high=True)
    # c = 0 with p = 0.1: c raised to 0.1 so pitch is intact; u1 = 0.2, u3 = 0
    motors = mixer.mix(*physical(0.0, 0.0, 0.1, 0.0))
    assert motors == pytest.approx((0.2, 0.1, 0.0, 0.1), abs=1e-12)
    assert mixer.status == MixerStatus(thrust_limited_low=True)
    # negative thrust is a low limit too (motors cannot push)
    mixer.mix(-5.0, 0.0, 0.0, 0.0)
    assert mixer.status.thrust_limited_low


def test_yaw_takes_the_collective_margin_at_the_top():
    # c = 0.5, r = 0.3, y = +0.4: u2/u4 rise with yaw, and u4 has 1 - (0.5 + 0.3) = 0.2
    # of room. The collective gives the margin, 0.15 (here also the balance point
    # (0.5 - 0.2) / 2): c = 0.35, y = min(0.2 + 0.15, 0.5 - 0.15) = 0.35 (PX4's mixYaw
    # gives the same: yaw cut to u4 = 1.15, then thrust reduced by 0.15).
    mixer = QuadMixer(NOMINAL)
    demand = physical(0.5, 0.3, 0.0, 0.4)
    motors = mixer.mix(*demand)
    assert motors == pytest.approx((0.0, 0.4, 0.0, 1.0), abs=1e-12)
    assert mixer.status == MixerStatus(yaw_limited=True, thrust_limited_high=True)
    thrust, roll, pitch, yaw = realized(motors)
    assert roll == pytest.approx(demand[1], rel=1e-12)          # roll intact
    assert thrust == pytest.approx(demand[0] * 0.35 / 0.5, rel=1e-12)
    assert yaw == pytest.approx(demand[3] * 0.35 / 0.4, rel=1e-12)
    # negative yaw raises u1/u3: with pitch 0.3 the same, mirrored
    motors = mixer.mix(*physical(0.5, 0.0, 0.3, -0.4))
    assert motors == pytest.approx((1.0, 0.0, 0.4, 0.0), abs=1e-12)
    assert mixer.status == MixerStatus(yaw_limited=True, thrust_limited_high=True)


def test_margin_used_only_as_far_as_yaw_needs():
    # y = 0.25 with 0.2 of room: the collective gives 0.05, yaw is exact
    mixer = QuadMixer(NOMINAL)
    motors = mixer.mix(*physical(0.5, 0.3, 0.0, 0.25))
    assert normalized(motors) == pytest.approx((0.45, 0.3, 0.0, 0.25), abs=1e-12)
    assert motors == pytest.approx((0.2, 0.4, 0.2, 1.0), abs=1e-12)
    assert mixer.status == MixerStatus(thrust_limited_high=True)
    # room enough: nothing moves
    motors = mixer.mix(*physical(0.5, 0.3, 0.0, 0.15))
    assert normalized(motors) == pytest.approx((0.5, 0.3, 0.0, 0.15), abs=1e-12)
    assert mixer.status == MixerStatus()


# One mix each, normalized command (c, r, p, y) -> the motors and/or the normalized output, and
# the status. The arithmetic per case:
SATURATION_CASES = {
    # room up 1 - 0.85 = 0.15, down 0.45 - 0.2 = 0.25; lowering c past (0.25 - 0.15) / 2 = 0.05
    # would take more room down than it gives up: c = 0.4, y = 0.2, u = (0.4, 0.2, 0.0, 1.0)
    "the margin stops at the balance point": (
        (0.45, 0.4, 0.2, 0.5), (0.4, 0.2, 0.0, 1.0), (0.4, 0.4, 0.2, 0.2),
        MixerStatus(yaw_limited=True, thrust_limited_high=True)),
    # c = 1 with r = 0.5: roll puts c at 0.5 (u4 = 1, u2 = 0). Without the margin yaw had no
    # room at all; the collective now gives 0.1 and yaw 0.1 passes exactly
    "full throttle full roll still yaws": (
        (1.0, 0.5, 0.0, 0.1), None, (0.4, 0.5, 0.0, 0.1), MixerStatus(thrust_limited_high=True)),
    # more yaw than the margin allows: cut at 0.15, the collective at 0.35
    "full throttle full roll, yaw cut at the margin": (
        (1.0, 0.5, 0.0, 0.3), None, (0.35, 0.5, 0.0, 0.15),
        MixerStatus(yaw_limited=True, thrust_limited_high=True)),
    # c = 0.1, y = 0.3: u1/u3 would go below 0. The collective is never raised for yaw (PX4
    # reduces thrust only): y is cut to 0.1 and c stays 0.1
    "yaw is cut at the bottom": (
        (0.1, 0.0, 0.0, 0.3), (0.0, 0.2, 0.0, 0.2), None, MixerStatus(yaw_limited=True)),
    # raised for roll (c = 0 -> 0.3 with r = 0.3): yaw still cannot raise it further; room down
    # is 0.3 - 0 = 0.3, up 1 - 0.6 = 0.4: y = 0.3, c = 0.3
    "yaw is cut at the bottom after roll raised the collective": (
        (0.0, 0.3, 0.0, 0.5), None, (0.3, 0.3, 0.0, 0.3),
        MixerStatus(yaw_limited=True, thrust_limited_low=True)),
}


@pytest.mark.parametrize("case", list(SATURATION_CASES))
def test_saturation(case):
    command, motors_expected, normalized_expected, status = SATURATION_CASES[case]
    mixer = QuadMixer(NOMINAL)
    motors = mixer.mix(*physical(*command))
    if motors_expected is not None:
        assert motors == pytest.approx(motors_expected, abs=1e-12)
    if normalized_expected is not None:
        assert normalized(motors) == pytest.approx(normalized_expected, abs=1e-12)
    assert mixer.status == status


def test_roll_pitch_scaled_together_preserving_ratio():
    # r = 0.8, p = 0.4 exceed the ±0.5 a motor pair can give: both scaled by 0.5/0.8,
    # r = 0.5, p = 0.25 (ratio 2:1 kept); the collective must then be exactly 0.5.
    mixer = QuadMixer(NOMINAL)
    motors = mixer.mix(*physical(0.5, 0.8, 0.4, 0.0))
    c, r, p, y = normalized(motors)
    assert (c, r, p, y) == pytest.approx((0.5, 0.5, 0.25, 0.0), abs=1e-12)
    assert r / p == pytest.approx(2.0, rel=1e-12)
    assert motors == pytest.approx((0.75, 0.0, 0.25, 1.0), abs=1e-12)
    assert mixer.status.roll_pitch_limited and not mixer.status.thrust_limited_high
    # with a collective above 0.5 it is also flagged as limited (moved down to 0.5)
    mixer.mix(*physical(0.7, -0.4, 1.2, 0.0))
    assert mixer.status.roll_pitch_limited and mixer.status.thrust_limited_high
    c, r, p, _ = normalized(mixer.mix(*physical(0.7, -0.4, 1.2, 0.0)))
    assert (c, r, p) == pytest.approx((0.5, -0.4 * 0.5 / 1.2, 0.5), abs=1e-12)


def test_status_is_per_mix():
    # flags describe the last mix only
    mixer = QuadMixer(NOMINAL)
    mixer.mix(*physical(0.5, 0.0, 0.0, 1.0))
    assert mixer.status.yaw_limited
    mixer.mix(9.81, 0.0, 0.0, 0.0)
    assert mixer.status == MixerStatus()
    assert math.isclose(sum(mixer.mix(9.81, 0, 0, 0)), 2.0)
