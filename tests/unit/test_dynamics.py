"""Tests for simlink.dynamics (and the Simulator's determinism).

Accuracy: RK4 at dt = 1 ms is compared with scipy's DOP853 at rtol = 1e-11 / atol = 1e-12
integrating the same right-hand side (``state_derivative``) with the same zero-order-hold
rotor command, segment by segment. Error bounds per component class are stated with each
case; the reasoning is in ``test_rk4_matches_solve_ivp``.

Everything is deterministic: explicit dt, fixed seeds, derandomized hypothesis searches.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from simlink import dynamics as dyn
from simlink.contract import frames
from simlink.contract.airframe import NOMINAL
from simlink.contract.scenario import load_scenario
from simlink.dynamics import PlantConstants
from simlink.simulator import RECORD_COLUMNS, Simulator

PROP = settings(derandomize=True, database=None, deadline=None, max_examples=200)

DT = 1e-3
C = PlantConstants.from_params(NOMINAL)
# hover rotor speed: 4 b Ω² = m g  ->  Ω = sqrt(9.81 / (4 * 3.13e-5)) ≈ 280 rad/s
W_HOVER = math.sqrt(C.m * C.g / (4.0 * C.b))
CLASSES = {"position": slice(0, 3), "velocity": slice(3, 6), "euler": slice(6, 9),
           "euler_rate": slice(9, 12), "rotor": slice(12, 16)}


# --------------------------------------------------------------------------- helpers
def run_rk4(state0, command_at, steps, const=C, dt=DT):
    """RK4 trajectory, one row per step (steps + 1 rows); command_at(k) is held over step k."""
    s = list(state0)
    rows = [list(s)]
    for k in range(steps):
        s = dyn.rk4_step(s, command_at(k), const, dt)
        rows.append(s)
    return np.array(rows)


def run_reference(state0, command_at, steps, hold_steps, const=C, dt=DT):
    """DOP853 (rtol 1e-11, atol 1e-12) of the same ODE, the command held piecewise constant.

    The command may only change every ``hold_steps`` steps (checked), so each constant
    segment is integrated as one continuous ODE and sampled at every 1 ms step (the
    system is autonomous, so each segment starts at t = 0).
    """
    y = np.array(state0, dtype=float)
    rows = [y]
    for k0 in range(0, steps, hold_steps):
        cmd = command_at(k0)
        assert all(command_at(k) == cmd for k in range(k0, min(k0 + hold_steps, steps)))
        n = min(hold_steps, steps - k0)
        t_eval = np.arange(1, n + 1) * dt
        sol = solve_ivp(lambda _t, yy, cmd=cmd: dyn.state_derivative(list(yy), cmd, const),
                        (0.0, n * dt), y, method="DOP853", rtol=1e-11, atol=1e-12, t_eval=t_eval)
        assert sol.success
        rows.extend(sol.y.T)
        y = sol.y[:, -1]
    return np.array(rows)


def class_errors(a, b):
    return {name: float(np.max(np.abs(a[:, sl] - b[:, sl]))) for name, sl in CLASSES.items()}


def steady(rotors):
    """Command = current rotor speeds: no motor-lag transient."""
    return lambda _k: tuple(rotors)


def at_rest(altitude_m, rotors):
    s = dyn.hover_state(altitude_m)
    s[12:16] = list(rotors)
    return s


# Differential rotor speeds that keep the total thrust at m g. With e = 300 rad²/s²:
#   roll  : Ω4² = Ωh² + e, Ω2² = Ωh² - e  -> l b (Ω4² - Ω2²) = 0.25·3.13e-5·600 = 4.7e-3 N m,
#           no pitch/yaw torque; φ̈ = 4.7e-3 / 7.5e-3 = 0.63 rad/s²  (φ(1.5 s) ≈ 0.7 rad)
#   pitch : the same on Ω1/Ω3
#   yaw   : Ω2² = Ω4² = Ωh² + E, Ω1² = Ω3² = Ωh² - E, E = 1000 -> d·4E = 3e-3 N m,
#           ψ̈ = 3e-3 / 1.3e-2 = 0.23 rad/s²; Ω_r = 2(Ω2 - Ω1) ≈ 14 rad/s (gyro term non-zero
#           but multiplied by zero roll/pitch rates)
E_RP, E_YAW = 300.0, 1000.0
WH2 = W_HOVER ** 2
ROLL_ROTORS = (W_HOVER, math.sqrt(WH2 - E_RP), W_HOVER, math.sqrt(WH2 + E_RP))
PITCH_ROTORS = (math.sqrt(WH2 + E_RP), W_HOVER, math.sqrt(WH2 - E_RP), W_HOVER)
YAW_ROTORS = (math.sqrt(WH2 - E_YAW), math.sqrt(WH2 + E_YAW), math.sqrt(WH2 - E_YAW),
              math.sqrt(WH2 + E_YAW))


def coupled_command(k):
    """Rotor commands around hover, changing every 100 ms (a zero-order hold)."""
    j = k // 100
    return (W_HOVER + 30.0 * math.sin(j), W_HOVER + 25.0 * math.cos(1.3 * j),
            W_HOVER - 20.0 * math.sin(0.7 * j), W_HOVER + 15.0 * math.cos(2.1 * j))


COUPLED_STATE = [1.0, -2.0, -10.0, 0.5, -0.3, 0.2,           # position, velocity
                 0.2, -0.15, 0.7, 0.3, -0.4, 0.5,            # roll/pitch/yaw and rates
                 300.0, 260.0, 290.0, 250.0]                 # rotors off their command


# --------------------------------------------------------------------------- RK4 vs DOP853
# Bounds (max abs error over the whole run, per component class).
# Steady-rotor cases: the rotor speeds equal their command (no lag transient), so the
# forcing is constant and the motion is (nearly) polynomial in t; RK4 is exact for
# polynomials up to degree 4, so only rounding, the slowly tilting thrust of the roll/pitch
# steps and DOP853's own 1e-11 tolerance remain: 1e-9 everywhere (measured: < 5e-13 for
# hover/free fall/yaw step; roll/pitch steps 8e-11 on position, 1e-11 on velocity, 1e-15
# on angles and rates).
# Coupled case: the motor lag has the stiffest pole, λ = 1/τ = 50 /s, λh = 0.05. RK4's
# global error on that mode is about |ΔΩ|·(λh)⁴/120·max(λt e^-λt) ≈ 50·6e-6/120·0.37 ≈ 1e-6
# rad/s for a 50 rad/s command jump, and the rigid-body states, driven through b Ω², inherit
# ~1e-8. Bounds: rotor 1e-5 rad/s, others 1e-7 (measured: rotor 9e-7, rates 2e-8,
# position/velocity 2e-8, angles 9e-9) — a 10x margin that still fails for a mis-weighted
# RK4 stage (error then O(h²) ~ 1e-3).
STEADY_BOUND = {name: 1e-9 for name in CLASSES}
COUPLED_BOUND = {"position": 1e-7, "velocity": 1e-7, "euler": 1e-7, "euler_rate": 1e-7,
                 "rotor": 1e-5}
CASES = {
    "hover": (at_rest(10.0, (W_HOVER,) * 4), steady((W_HOVER,) * 4), 2000, 2000, STEADY_BOUND),
    "free_fall": (at_rest(100.0, (0.0,) * 4), steady((0.0,) * 4), 2000, 2000, STEADY_BOUND),
    "roll_step": (at_rest(10.0, ROLL_ROTORS), steady(ROLL_ROTORS), 1500, 1500, STEADY_BOUND),
    "pitch_step": (at_rest(10.0, PITCH_ROTORS), steady(PITCH_ROTORS), 1500, 1500, STEADY_BOUND),
    "yaw_step": (at_rest(10.0, YAW_ROTORS), steady(YAW_ROTORS), 2000, 2000, STEADY_BOUND),
    "coupled": (COUPLED_STATE, coupled_command, 2000, 100, COUPLED_BOUND),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_rk4_matches_solve_ivp(case):
    state0, command_at, steps, hold, bound = CASES[case]
    ours = run_rk4(state0, command_at, steps)
    ref = run_reference(state0, command_at, steps, hold)
    errors = class_errors(ours, ref)
    for name, err in errors.items():
        assert err < bound[name], f"{case}: {name} error {err:.3e} >= {bound[name]:.0e}"


def test_rk4_is_fourth_order_on_the_coupled_case():
    # Halving dt must divide the error by ~2⁴ = 16 (a 2nd-order scheme would give 4).
    # Same ZOH pattern (command changes every 100 ms) at dt = 1 ms and 0.5 ms.
    def command_half(k):
        return coupled_command(k // 2)

    fine_ref = run_reference(COUPLED_STATE, command_half, 2000, 200, dt=0.5e-3)
    coarse = run_rk4(COUPLED_STATE, coupled_command, 1000)
    fine = run_rk4(COUPLED_STATE, command_half, 2000, dt=0.5e-3)
    e_coarse = np.max(np.abs(coarse[-1, 12:16] - fine_ref[-1, 12:16]))
    e_fine = np.max(np.abs(fine[-1, 12:16] - fine_ref[-1, 12:16]))
    assert 10.0 < e_coarse / e_fine < 25.0, (e_coarse, e_fine)


def test_hover_stays_put_analytically():
    # At Ω = sqrt(m g / 4b) thrust equals weight exactly (up to one ulp) and every torque
    # and the gyro residual are zero: the state is an equilibrium. 2 s later the position
    # moved by less than an ulp-level force integrated twice (< 1e-12 m).
    s0 = at_rest(10.0, (W_HOVER,) * 4)
    s0[8] = 0.4  # any yaw is an equilibrium too
    out = run_rk4(s0, steady((W_HOVER,) * 4), 2000)
    assert np.max(np.abs(out - np.array(s0))) < 1e-12


def test_free_fall_is_exact_parabola():
    # Rotors off and commanded off: no thrust, no lag dynamics (0 -> 0). z̈ = g, and RK4 is
    # exact for a quadratic, so z(t) = z0 + v0 t + g t²/2 to rounding (z moves 19.6 m in
    # 2 s; 2000 steps of 1e-15 rounding -> < 1e-10 m).
    s0 = at_rest(100.0, (0.0,) * 4)
    s0[5] = -1.5  # moving up at 1.5 m/s
    out = run_rk4(s0, steady((0.0,) * 4), 2000)
    t = np.arange(2001) * DT
    np.testing.assert_allclose(out[:, 2], -100.0 - 1.5 * t + 0.5 * 9.81 * t ** 2, rtol=0, atol=1e-10)
    np.testing.assert_allclose(out[:, 5], -1.5 + 9.81 * t, rtol=0, atol=1e-10)
    assert np.all(out[:, [0, 1, 3, 4, 6, 7, 8, 9, 10, 11]] == 0.0)
    assert np.all(out[:, 12:16] == 0.0)


@pytest.mark.parametrize("axis, rotors, torque", [
    (0, ROLL_ROTORS, C.l * C.b * 2 * E_RP),     # l b (Ω4² - Ω2²), eq. (9)
    (1, PITCH_ROTORS, C.l * C.b * 2 * E_RP),    # l b (Ω1² - Ω3²), eq. (10)
    (2, YAW_ROTORS, C.d * 4 * E_YAW),           # d (-Ω1² + Ω2² - Ω3² + Ω4²), eq. (11)
])
def test_torque_step_gives_constant_angular_acceleration(axis, rotors, torque):
    # From rest with constant differential rotor speeds, only the stepped axis accelerates:
    # angle = ½ (torque / I) t², exactly for RK4 (quadratic). The other two axes stay
    # nearly level: the inertia cross terms need two non-zero rates, and the only coupling
    # is the gyroscopic term Jr·rate·Ω_r. For the roll/pitch steps Ω_r ≈ -e²/(4Ωh³)
    # ≈ -1e-3 rad/s, so the cross angle is Jr|Ω_r|·α t³/(6 I) ≈ 2.9e-6 rad at 1.5 s
    # (bounded at 1.5x that); for the yaw step the roll/pitch rates are zero, so exactly 0.
    steps = 1500
    out = run_rk4(at_rest(10.0, rotors), steady(rotors), steps)
    inertia = (C.ixx, C.iyy, C.izz)[axis]
    t = steps * DT
    expected = 0.5 * torque / inertia * t ** 2
    assert expected > 0.2  # a real rotation, not a rounding residue
    assert out[-1, 6 + axis] == pytest.approx(expected, rel=1e-9)
    others = [6 + a for a in range(3) if a != axis]
    omega_r = -rotors[0] + rotors[1] - rotors[2] + rotors[3]
    alpha = torque / inertia
    cross = C.jr * abs(omega_r) * alpha * t ** 3 / (6 * C.iyy) if axis < 2 else 0.0
    assert np.max(np.abs(out[:, others])) <= 1.5 * cross + 1e-12
    if axis < 2:  # the coupling is really there (and of the predicted size)
        assert np.max(np.abs(out[:, others])) > 0.5 * cross


# --------------------------------------------------------------------------- batch == scalar
VARIANTS = [
    (1.0, 1.0, (1.0, 1.0, 1.0, 1.0)),
    (1.3, 0.8, (0.7, 1.0, 1.0, 1.0)),
    (0.8, 1.2, (1.0, 0.9, 0.85, 1.0)),
    (1.1, 1.0, (1.0, 1.0, 1.0, 0.75)),
    (0.9, 0.9, (0.95, 0.95, 0.95, 0.95)),
    (1.5, 1.4, (1.0, 1.0, 1.0, 1.0)),
]


def test_plant_constants_stack_per_vehicle_columns():
    params = [NOMINAL.with_variation(m, i, e) for m, i, e in VARIANTS]
    batch = PlantConstants.stack(params)
    for field in PlantConstants._fields:
        column = getattr(batch, field)
        assert isinstance(column, np.ndarray) and column.shape == (len(VARIANTS),)
        for i, p in enumerate(params):
            assert column[i] == getattr(PlantConstants.from_params(p), field)
    # spot values: masses scale, inertias scale, rotor speed limit is the nominal hardware's
    np.testing.assert_array_equal(batch.m, [v[0] for v in VARIANTS])
    np.testing.assert_allclose(batch.izz, [1.3e-2 * v[1] for v in VARIANTS], rtol=1e-15)
    np.testing.assert_array_equal(batch.eff1, [v[2][0] for v in VARIANTS])
    np.testing.assert_array_equal(batch.eff4, [v[2][3] for v in VARIANTS])
    np.testing.assert_allclose(batch.omega_max, NOMINAL.rotor_speed_max_rad_s, rtol=1e-15)


def test_batch_matches_scalar_per_vehicle():
    # (16, N) arrays with xp=numpy vs the math path per vehicle, 300 steps with per-vehicle
    # constants, states and motor commands. Bit identity is not required (numpy's sin/cos
    # may differ from libm's by an ulp), so allclose at rtol 1e-12.
    rng = np.random.default_rng(20240611)
    params = [NOMINAL.with_variation(m, i, e) for m, i, e in VARIANTS]
    n = len(params)
    batch_const = PlantConstants.stack(params)
    scalar_const = [PlantConstants.from_params(p) for p in params]
    s = np.empty((16, n))
    s[0:3] = rng.uniform(-5, 5, (3, n))
    s[3:6] = rng.uniform(-2, 2, (3, n))
    s[6:8] = rng.uniform(-0.5, 0.5, (2, n))
    s[8] = rng.uniform(-3, 3, n)
    s[9:12] = rng.uniform(-1, 1, (3, n))
    s[12:16] = rng.uniform(200, 380, (4, n))
    commands = rng.uniform(-0.1, 1.1, (300, 4, n))  # some outside [0, 1]: saturated
    wrench = (0.3, 0.01, -0.02, 0.005)

    # one derivative evaluation first
    d_batch = np.array(dyn.state_derivative(s, dyn.rotor_speed_command(tuple(commands[0]), batch_const, xp=np),
                                            batch_const, wrench, xp=np))
    for i in range(n):
        cmd = dyn.rotor_speed_command(tuple(commands[0][:, i]), scalar_const[i])
        d_scalar = dyn.state_derivative(list(s[:, i]), cmd, scalar_const[i], wrench)
        np.testing.assert_allclose(d_batch[:, i], d_scalar, rtol=1e-12, atol=1e-12)

    batch = s.copy()
    scalar = [list(s[:, i]) for i in range(n)]
    for k in range(300):
        cmd_b = dyn.rotor_speed_command(tuple(commands[k]), batch_const, xp=np)
        batch = dyn.rk4_step(batch, cmd_b, batch_const, DT, wrench, xp=np)
        assert isinstance(batch, np.ndarray) and batch.shape == (16, n)
        for i in range(n):
            cmd_s = dyn.rotor_speed_command(tuple(commands[k][:, i]), scalar_const[i])
            scalar[i] = dyn.rk4_step(scalar[i], cmd_s, scalar_const[i], DT, wrench)
    np.testing.assert_allclose(batch, np.array(scalar).T, rtol=1e-12, atol=1e-12)
    # the vehicles really differ (different masses/efficiencies -> different trajectories)
    assert np.ptp(batch[2]) > 1e-3


# --------------------------------------------------------------------------- physics sanity
def test_roll_and_pitch_signs_ned_frd():
    # Positive roll (right wing down) tilts thrust to the right: at yaw 0 that is +y (east),
    # ÿ = sin(φ)·g at hover thrust (corrected eq. 3). Positive pitch (nose up) tilts it back:
    # ẍ = -sin(θ)·g.
    s = at_rest(10.0, (W_HOVER,) * 4)
    s[6] = 0.1
    d = dyn.state_derivative(s, (W_HOVER,) * 4, C)
    assert d[4] == pytest.approx(math.sin(0.1) * 9.81, rel=1e-12) and d[4] > 0
    assert d[3] == pytest.approx(0.0, abs=1e-15)
    s = at_rest(10.0, (W_HOVER,) * 4)
    s[7] = 0.1
    d = dyn.state_derivative(s, (W_HOVER,) * 4, C)
    assert d[3] == pytest.approx(-math.sin(0.1) * 9.81, rel=1e-12) and d[3] < 0
    assert d[4] == pytest.approx(0.0, abs=1e-15)
    # at yaw 90° (facing east) a positive roll pushes to the vehicle's right = south (-x)
    s = at_rest(10.0, (W_HOVER,) * 4)
    s[6], s[8] = 0.1, math.pi / 2
    d = dyn.state_derivative(s, (W_HOVER,) * 4, C)
    assert d[3] == pytest.approx(-math.sin(0.1) * 9.81, rel=1e-12)


@PROP
@given(st.floats(-3.0, 3.0), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1), st.floats(0.0, 390.0))
def test_translational_acceleration_is_rotated_thrust(phi, theta, psi, w):
    # Independent check of eqs. (2)-(4): a = R_ZYX(ψ, θ, φ) · (0, 0, -T/m) + (0, 0, g), with
    # scipy's rotation matrix (body FRD -> world NED), T = 4 b Ω².
    s = at_rest(10.0, (w,) * 4)
    s[6:9] = [phi, theta, psi]
    d = dyn.state_derivative(s, (w,) * 4, C)
    rot = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()
    expected = rot @ np.array([0.0, 0.0, -4.0 * C.b * w * w / C.m]) + np.array([0.0, 0.0, C.g])
    np.testing.assert_allclose(d[3:6], expected, rtol=0, atol=1e-12)


def test_rotor_torques_are_arm_cross_thrust():
    # Independent check of eqs. (9)-(10): rotor i at r_i (FRD: 1 front +x, 2 right +y,
    # 3 back -x, 4 left -y) with thrust F_i = (0, 0, -b Ω_i²) gives torque Σ r_i × F_i.
    # At zero rates φ̈ = τx/Ix and θ̈ = τy/Iy.
    rotors = (250.0, 300.0, 270.0, 320.0)
    s = at_rest(10.0, rotors)
    d = dyn.state_derivative(s, rotors, C)
    arms = np.array([[C.l, 0, 0], [0, C.l, 0], [-C.l, 0, 0], [0, -C.l, 0]])
    torque = sum(np.cross(r, [0.0, 0.0, -C.b * w * w]) for r, w in zip(arms, rotors))
    assert d[9] == pytest.approx(torque[0] / C.ixx, rel=1e-12)
    assert d[10] == pytest.approx(torque[1] / C.iyy, rel=1e-12)


def test_gyroscopic_term_matches_newton_euler():
    # Spin direction s_i (+1 = rotor angular velocity along +z_FRD, i.e. CW seen from above)
    # from the model's own yaw reaction: yaw torque of rotor i = -s_i d Ω_i².
    # Rotor angular momentum H = Jr Σ s_i Ω_i e_z. Newton-Euler at level attitude, one body
    # rate at a time (there Euler-angle rates = body rates and their derivatives coincide):
    #   Ix ṗ = τx - (ω × H)_x = τx - q H_z      Iy q̇ = τy - (ω × H)_y = τy + p H_z
    rotors = (W_HOVER,) * 4
    spins = []
    for i in range(4):
        r = list(rotors)
        r[i] += 10.0
        yaw_acc = dyn.state_derivative(at_rest(10.0, r), r, C)[11]
        spins.append(-math.copysign(1.0, yaw_acc))
    assert spins == [1.0, -1.0, 1.0, -1.0]
    spinning = (W_HOVER - 40.0, W_HOVER + 40.0, W_HOVER - 40.0, W_HOVER + 40.0)  # Ω_r = 160 rad/s
    h_z = C.jr * sum(si * w for si, w in zip(spins, spinning))
    q_rate = 0.5
    s = at_rest(10.0, spinning)
    s[10] = q_rate  # pitch rate only: cross-inertia terms vanish
    assert dyn.state_derivative(s, spinning, C)[9] == pytest.approx(-q_rate * h_z / C.ixx, rel=1e-9)
    p_rate = 0.5
    s = at_rest(10.0, spinning)
    s[9] = p_rate
    assert dyn.state_derivative(s, spinning, C)[10] == pytest.approx(p_rate * h_z / C.iyy, rel=1e-9)


def test_thrust_to_weight_two_at_full_command():
    # Ω_max = sqrt(T/W · m g / (4 b)) = sqrt(2 · 9.81 / 1.252e-4) = 395.86 rad/s; at full
    # command the thrust is twice the weight, so the vehicle accelerates up at 1 g.
    assert NOMINAL.rotor_speed_max_rad_s == pytest.approx(395.86, abs=0.01)
    cmd = dyn.rotor_speed_command((1.0, 1.0, 1.0, 1.0), C)
    assert cmd == pytest.approx((NOMINAL.rotor_speed_max_rad_s,) * 4, rel=1e-15)
    assert 4 * C.b * cmd[0] ** 2 / (C.m * C.g) == pytest.approx(2.0, rel=1e-12)
    d = dyn.state_derivative(at_rest(10.0, cmd), cmd, C)
    assert d[5] == pytest.approx(-9.81, rel=1e-12)
    # the ESC saturates out-of-range commands: 1.5 -> full, -0.2 -> off (both paths)
    assert dyn.rotor_speed_command((1.5, -0.2, 0.0, 1.0), C) == (cmd[0], 0.0, 0.0, cmd[0])
    batch = dyn.rotor_speed_command(tuple(np.array([[1.5], [-0.2], [0.0], [1.0]])), C, xp=np)
    np.testing.assert_array_equal(np.concatenate(batch), [cmd[0], 0.0, 0.0, cmd[0]])


def test_motor_lag_reaches_63_percent_after_tau():
    # Ω̇ = (Ω_cmd - Ω)/τ from rest: Ω(τ) = (1 - e^-1) Ω_cmd = 63.2 %. RK4 multiplies the
    # error by R(z) = 1 + z + z²/2 + z³/6 + z⁴/24 per step (z = -h/τ = -0.05), so after
    # 20 steps Ω = Ω_cmd (1 - R(z)^20) exactly, and |R(z)^20 - e^-1| ≈ 20·|z|⁵/120·e^-1 ≈ 2e-8.
    tau = NOMINAL.motor_time_constant_s
    assert tau == 0.02
    cmd = dyn.rotor_speed_command((0.5,) * 4, C)
    s = at_rest(10.0, (0.0,) * 4)
    for _ in range(int(round(tau / DT))):
        s = dyn.rk4_step(s, cmd, C, DT)
    z = -DT / tau
    r = 1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24
    for w, c in zip(s[12:16], cmd):
        assert w / c == pytest.approx(1.0 - r ** 20, rel=1e-13)
        assert w / c == pytest.approx(1.0 - math.exp(-1.0), abs=1e-7)


def test_motor_efficiency_scales_thrust():
    # Ω_cmd = Ω_max sqrt(η u): a motor with η = 0.7 gives 70 % of the thrust of a healthy
    # one at the same command, both in the command map and once the lag has settled
    # (0.5 s = 25 τ, residual e^-25 ≈ 1e-11).
    const = PlantConstants.from_params(NOMINAL.with_variation(motor_efficiency=(0.7, 1.0, 1.0, 1.0)))
    u = 0.6
    cmd = dyn.rotor_speed_command((u,) * 4, const)
    t_max = NOMINAL.rotor_thrust_max_n
    assert const.b * cmd[0] ** 2 == pytest.approx(0.7 * u * t_max, rel=1e-12)
    assert const.b * cmd[1] ** 2 == pytest.approx(u * t_max, rel=1e-12)
    s = at_rest(10.0, (0.0,) * 4)
    for _ in range(500):
        s = dyn.rk4_step(s, cmd, const, DT)
    assert (s[12] / s[13]) ** 2 == pytest.approx(0.7, rel=1e-9)


@PROP
@given(st.floats(-3.0, 3.0), st.floats(-1.5, 1.5), st.floats(-3.0, 3.0))
def test_euler_quaternion_round_trip(phi, theta, psi):
    # Unit quaternion, equal (up to sign) to scipy's ZYX body->world rotation, and back to
    # the same angles. Tolerance 1e-9: asin near |θ| = 1.5 amplifies rounding by 1/cos θ ≈ 14.
    q = frames.euler_to_quaternion(phi, theta, psi)
    assert math.fsum(c * c for c in q) == pytest.approx(1.0, abs=1e-14)
    x, y, z, w = Rotation.from_euler("ZYX", [psi, theta, phi]).as_quat()
    ref = np.array([w, x, y, z])
    sign = 1.0 if np.dot(ref, q) >= 0 else -1.0
    np.testing.assert_allclose(q, sign * ref, rtol=0, atol=1e-12)
    assert frames.quaternion_to_euler(*q) == pytest.approx((phi, theta, psi), abs=1e-9)


@PROP
@given(st.floats(-3.0, 3.0), st.floats(-1.4, 1.4), st.floats(-3.0, 3.0),
       st.floats(-5.0, 5.0), st.floats(-5.0, 5.0), st.floats(-5.0, 5.0))
def test_euler_rates_body_rates_round_trip(phi, theta, psi, dphi, dtheta, dpsi):
    # Both directions invert each other (|θ| <= 1.4 keeps 1/cos θ <= 6, away from the
    # singularity), and the body rates are those of scipy's rotation: R(t-h)ᵀ R(t+h) =
    # exp(2h [ω]x) + O(h³) for angles moving at the given rates (h = 1e-4 -> rel. error ~1e-8).
    pqr = frames.euler_rates_to_body_rates(phi, theta, dphi, dtheta, dpsi)
    back = frames.body_rates_to_euler_rates(phi, theta, *pqr)
    assert back == pytest.approx((dphi, dtheta, dpsi), abs=1e-10)
    h = 1e-4
    rate = np.array([dpsi, dtheta, dphi])
    ang = np.array([psi, theta, phi])
    before = Rotation.from_euler("ZYX", ang - h * rate)
    after = Rotation.from_euler("ZYX", ang + h * rate)
    omega = (before.inv() * after).as_rotvec() / (2 * h)
    np.testing.assert_allclose(pqr, omega, rtol=0, atol=1e-6)


def test_ground_drop_from_one_meter():
    # Dropped from 1 m (z = -1 NED), rotors off, slightly tilted and spinning: free fall for
    # sqrt(2·1/9.81) = 0.4515 s, then the contact projects the vehicle onto z = 0 and stops
    # it (level, no rates). It is never below the ground (z > 0) at any step and ends at rest.
    s = at_rest(1.0, (0.0,) * 4)
    s[3], s[6], s[7], s[9], s[11] = 0.3, 0.05, -0.04, 0.2, 0.1
    first_contact = None
    for k in range(1000):
        s = dyn.rk4_step(s, (0.0,) * 4, C, DT)
        contact = dyn.apply_ground_contact(s)
        assert s[2] <= 0.0
        if contact and first_contact is None:
            first_contact = (k + 1) * DT
    assert first_contact == pytest.approx(math.sqrt(2.0 / 9.81), abs=1.5 * DT)
    assert s[2] == 0.0
    assert s[3:6] == [0.0, 0.0, 0.0] and s[9:12] == [0.0, 0.0, 0.0]
    assert s[6] == 0.0 and s[7] == 0.0
    assert dyn.apply_ground_contact(s)  # still resting


def test_ground_contact_batch_agrees_with_scalar():
    # Edge cases on the contact rule: above ground (z < 0), exactly on it moving up / at
    # rest / down, below it, and -0.0; plus random states.
    rng = np.random.default_rng(7)
    zs = [-1.0, 0.0, 0.0, 0.0, 0.2, -0.0, -0.0, 1e-300, -1e-300]
    vzs = [1.0, -1.0, 0.0, 1.0, -2.0, -1.0, 0.5, -3.0, 3.0]
    n_rand = 40
    s = rng.uniform(-1, 1, (16, len(zs) + n_rand))
    s[2, :len(zs)] = zs
    s[5, :len(zs)] = vzs
    s[2, len(zs):] = rng.choice([-0.5, 0.0, 0.5], n_rand)
    batch = s.copy()
    mask = dyn.apply_ground_contact_batch(batch)
    for i in range(s.shape[1]):
        col = list(s[:, i])
        assert dyn.apply_ground_contact(col) == bool(mask[i])
        np.testing.assert_array_equal(batch[:, i], col)
    # the rule itself: on the ground moving up (vz < 0) is a lift-off, not a contact
    assert list(mask[:len(zs)]) == [False, False, True, True, True, False, True, True, False]


# --------------------------------------------------------------------------- Simulator
def _motor_sequence(steps, seed=99):
    rng = np.random.default_rng(seed)
    return [tuple(0.5 + 0.02 * rng.standard_normal(4)) for _ in range(steps)]


def _fly(sim, motors, measure=True):
    measurements = []
    for m in motors:
        if measure:
            measurements.append(sim.measure())
        sim.step(m, armed=True)
    return measurements


STEPS = 2200  # past the first disturbance (2.0-2.1 s) of paper-step


def test_simulator_same_seed_bit_identical():
    motors = _motor_sequence(STEPS)
    a, b = Simulator(load_scenario("paper-step")), Simulator(load_scenario("paper-step"))
    ma, mb = _fly(a, motors), _fly(b, motors)
    assert a.record.shape == (STEPS, len(RECORD_COLUMNS))
    assert np.array_equal(a.record, b.record)
    assert a.flight_sha256() == b.flight_sha256()
    assert ma == mb
    # the record holds the state at t_k and the inputs over [t_k, t_k+1): the first
    # disturbance (0.8 N, 0.1, 0.1, 0.02 N m) is in the rows of t = 2.0 .. 2.099 s only
    wrench_rows = np.flatnonzero(np.any(a.record[:, -4:] != 0.0, axis=1))
    assert wrench_rows[0] == 2000 and wrench_rows[-1] == 2099 and len(wrench_rows) == 100
    np.testing.assert_array_equal(a.record[2000, -4:], [0.8, 0.1, 0.1, 0.02])
    # a different command sequence gives a different hash
    c = Simulator(load_scenario("paper-step"))
    _fly(c, _motor_sequence(STEPS, seed=100), measure=False)
    assert c.flight_sha256() != a.flight_sha256()


def test_simulator_seed_changes_noise_not_truth():
    # Noise only enters measure(): with open-loop identical commands the truth trajectory
    # is bit-identical whatever the seed (and whether measure() is called at all), while
    # the measurements differ.
    motors = _motor_sequence(STEPS)
    a = Simulator(load_scenario("paper-step"))
    b = Simulator(load_scenario("paper-step", seed=2))
    c = Simulator(load_scenario("paper-step", seed=2))
    ma, mb = _fly(a, motors), _fly(b, motors)
    _fly(c, motors, measure=False)
    assert np.array_equal(a.record, b.record)
    assert a.flight_sha256() == b.flight_sha256() == c.flight_sha256()
    differing = sum(1 for x, y in zip(ma, mb) if x != y)
    assert differing == STEPS
    # the noise has the scenario's magnitude: attitude σ = 0.1° on roll
    roll_noise = [frames.quaternion_to_euler(*hsq.attitude_quaternion)[0] - s
                  for (hsq, _), s in zip(ma, a.record[:, 7])]
    assert np.std(roll_noise) == pytest.approx(math.radians(0.1), rel=0.1)
