"""Nonlinear quadrotor dynamics of the paper's §2, corrected (docs/model.md), one code path for
one vehicle or a batch of thousands.

Frames are MAVLink's: world NED, body FRD, ZYX Euler angles (roll φ, pitch θ, yaw ψ).
The paper writes the model with z up; expressed in NED the same equations read

    ẍ = −(cφ sθ cψ + sφ sψ) U1/m                      eq. (2)
    ÿ = −(cφ sθ sψ − sφ cψ) U1/m                      eq. (3), corrected (docs/model.md)
    z̈ =  g − cφ cθ U1/m                               eq. (4)
    φ̈ = ((Iy − Iz) θ̇ ψ̇ + Jr θ̇ Ω_r + l U2) / Ix       eq. (5), U2 = b(Ω4² − Ω2²)
    θ̈ = ((Iz − Ix) φ̇ ψ̇ − Jr φ̇ Ω_r + l U3) / Iy       eq. (6), U3 = b(Ω1² − Ω3²)
    ψ̈ = ((Ix − Iy) φ̇ θ̇ + U4) / Iz                    eq. (7), U4 = d(−Ω1² + Ω2² − Ω3² + Ω4²)

with the gyroscopic residual Ω_r = −Ω1 + Ω2 − Ω3 + Ω4 (rotor speeds, eq. 12 corrected) and
the gyroscopic terms' signs flipped from the paper's z-up writing: in FRD, rotors 1/3
(clockwise seen from above) spin about +z, so the rotor momentum is h = −Jr Ω_r ẑ and the
torque −ω × h = (+Jr q Ω_r, −Jr p Ω_r, 0) (Newton–Euler, checked in the tests), and
the thrust U1 = b ΣΩi² (eq. 8). The rotors follow their commanded speed with a first-order
lag, Ω̇i = (Ω_cmd,i − Ωi)/τ_m. External disturbances enter additively on the input channels
(paper §4.3): a force along the thrust axis (added to U1) and body torques.

State layout (``STATE_SIZE`` = 16 components), each component a float (one vehicle) or a
numpy array of shape (N,) (a batch; the state is then a (16, N) array):

    0-2  position_ned_m     3-5  velocity_ned_m_s     6-8  euler_rad (roll, pitch, yaw)
    9-11 euler_rate_rad_s   12-15 rotor_speed_rad_s

The same functions serve both: they take an ``xp`` namespace providing ``sin`` and ``cos``
(``math`` for floats, ``numpy`` for arrays) and only use arithmetic that both support.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from simlink import plant_codegen
from simlink.contract.airframe import QuadrotorParams

STATE_SIZE = 16
POS = slice(0, 3)
VEL = slice(3, 6)
EULER = slice(6, 9)
EULER_RATE = slice(9, 12)
ROTOR = slice(12, 16)


class PlantConstants(NamedTuple):
    """Flattened model constants; each a float, or an (N,) array for a batch."""

    b: float | np.ndarray      # thrust coefficient, N s²
    d: float | np.ndarray      # drag-torque coefficient, N m s²
    l: float | np.ndarray      # arm length, m
    m: float | np.ndarray      # mass, kg
    g: float | np.ndarray      # gravity, m/s²
    ixx: float | np.ndarray    # inertias, kg m²
    iyy: float | np.ndarray
    izz: float | np.ndarray
    jr: float | np.ndarray     # rotor inertia, kg m²
    tau_m: float | np.ndarray  # motor time constant, s
    omega_max: float | np.ndarray  # rotor speed at full command, rad/s
    eff1: float | np.ndarray   # per-motor efficiency (scales the commanded speed²)
    eff2: float | np.ndarray
    eff3: float | np.ndarray
    eff4: float | np.ndarray

    @classmethod
    def from_params(cls, params: QuadrotorParams) -> PlantConstants:
        e1, e2, e3, e4 = params.motor_efficiency
        return cls(params.thrust_coeff_n_s2, params.drag_coeff_nm_s2, params.arm_length_m,
                   params.mass_kg, params.gravity_m_s2, params.inertia_xx_kg_m2,
                   params.inertia_yy_kg_m2, params.inertia_zz_kg_m2, params.rotor_inertia_kg_m2,
                   params.motor_time_constant_s, params.rotor_speed_max_rad_s,
                   float(e1), float(e2), float(e3), float(e4))

    @classmethod
    def stack(cls, params: Sequence[QuadrotorParams]) -> PlantConstants:
        """Batch constants, one column per vehicle."""
        rows = [cls.from_params(p) for p in params]
        return cls(*(np.array(column, dtype=float) for column in zip(*rows)))


def rotor_speed_command(motor_cmd, const: PlantConstants, xp=math):
    """Commanded rotor speeds from normalized motor commands in [0, 1].

    Thrust is linear in the command (Ω_cmd = Ω_max √(η u)), so the mixer's inverse of
    eqs. (8)–(11) is linear too; a weaker motor (η < 1) spins slower at the same command.
    Commands outside [0, 1] are saturated here, as an ESC would.
    """
    u1, u2, u3, u4 = motor_cmd
    if xp is math:
        u1 = min(max(u1, 0.0), 1.0)
        u2 = min(max(u2, 0.0), 1.0)
        u3 = min(max(u3, 0.0), 1.0)
        u4 = min(max(u4, 0.0), 1.0)
    else:
        u1, u2, u3, u4 = (np.clip(u, 0.0, 1.0) for u in (u1, u2, u3, u4))
    w = const.omega_max
    sqrt = xp.sqrt
    return (w * sqrt(const.eff1 * u1), w * sqrt(const.eff2 * u2),
            w * sqrt(const.eff3 * u3), w * sqrt(const.eff4 * u4))


def state_derivative(state, rotor_cmd, const: PlantConstants, wrench=(0.0, 0.0, 0.0, 0.0), xp=math):
    """Time derivative of the 16-component state (eqs. 2–12 corrected, plus motor lag).

    Parameters
    ----------
    state : sequence of 16 floats or (N,) arrays
    rotor_cmd : 4 commanded rotor speeds, rad/s (held constant over the step)
    const : PlantConstants
    wrench : (thrust_force_n, roll_torque_nm, pitch_torque_nm, yaw_torque_nm) added to the
        inputs (paper §4.3 disturbances)
    xp : namespace with sin/cos (``math`` or ``numpy``)
    """
    (_x, _y, _z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi, w1, w2, w3, w4) = state
    b = const.b
    w1s, w2s, w3s, w4s = w1 * w1, w2 * w2, w3 * w3, w4 * w4
    u1 = b * (w1s + w2s + w3s + w4s) + wrench[0]                  # eq. (8)
    roll_torque = const.l * b * (w4s - w2s) + wrench[1]          # l·U2, eq. (9)
    pitch_torque = const.l * b * (w1s - w3s) + wrench[2]         # l·U3, eq. (10)
    yaw_torque = const.d * (-w1s + w2s - w3s + w4s) + wrench[3]  # U4, eq. (11)
    omega_r = -w1 + w2 - w3 + w4                                 # eq. (12), speeds

    sphi, cphi = xp.sin(phi), xp.cos(phi)
    sth, cth = xp.sin(theta), xp.cos(theta)
    spsi, cpsi = xp.sin(psi), xp.cos(psi)
    thrust_acc = u1 / const.m
    ax = -(cphi * sth * cpsi + sphi * spsi) * thrust_acc          # eq. (2)
    ay = -(cphi * sth * spsi - sphi * cpsi) * thrust_acc          # eq. (3) corrected
    az = const.g - cphi * cth * thrust_acc                        # eq. (4)

    ixx, iyy, izz, jr = const.ixx, const.iyy, const.izz, const.jr
    ddphi = ((iyy - izz) * dtheta * dpsi + jr * dtheta * omega_r + roll_torque) / ixx   # eq. (5), FRD
    ddtheta = ((izz - ixx) * dphi * dpsi - jr * dphi * omega_r + pitch_torque) / iyy  # eq. (6), FRD
    ddpsi = ((ixx - iyy) * dphi * dtheta + yaw_torque) / izz                           # eq. (7)

    inv_tau = 1.0 / const.tau_m
    c1, c2, c3, c4 = rotor_cmd
    return (vx, vy, vz, ax, ay, az, dphi, dtheta, dpsi, ddphi, ddtheta, ddpsi,
            (c1 - w1) * inv_tau, (c2 - w2) * inv_tau, (c3 - w3) * inv_tau, (c4 - w4) * inv_tau)


def rk4_step(state, rotor_cmd, const: PlantConstants, dt_s: float,
             wrench=(0.0, 0.0, 0.0, 0.0), xp=math):
    """One classical Runge–Kutta 4 step with the inputs held over [t, t + dt].

    Works on a list of 16 floats (``xp=math``) or a (16, N) array (``xp=numpy``), returning
    the same kind.
    """
    new = _rk4_components(state, rotor_cmd, const, dt_s, wrench, xp)
    if xp is math:
        return new
    return np.stack(new)


def _rk4_components(state, rotor_cmd, const, dt_s, wrench, xp, derivative=None):
    """:func:`rk4_step`'s arithmetic: the next state as a list of its 16 components (also what
    :mod:`simlink.plant_codegen` traces into :class:`ScalarRk4`); ``derivative``: the right-hand
    side, :func:`state_derivative` unless given."""
    f = state_derivative if derivative is None else derivative
    half = 0.5 * dt_s
    k1 = f(state, rotor_cmd, const, wrench, xp)
    s2 = [s + half * k for s, k in zip(state, k1)]
    k2 = f(s2, rotor_cmd, const, wrench, xp)
    s3 = [s + half * k for s, k in zip(state, k2)]
    k3 = f(s3, rotor_cmd, const, wrench, xp)
    s4 = [s + dt_s * k for s, k in zip(state, k3)]
    k4 = f(s4, rotor_cmd, const, wrench, xp)
    sixth = dt_s / 6.0
    return [s + sixth * (a + 2.0 * bb + 2.0 * c + dd)
            for s, a, bb, c, dd in zip(state, k1, k2, k3, k4)]


#: names of the 16 state components in the generated kernels
STATE_NAMES = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "dphi", "dtheta", "dpsi",
               "w1", "w2", "w3", "w4")
#: :func:`rk4_step` for one vehicle, generated from it (``python -m simlink.plant_codegen``)
SCALAR_RK4_SOURCE = plant_codegen.scalar_rk4_source(_rk4_components, PlantConstants._fields,
                                                    STATE_NAMES)
_build_scalar_rk4 = plant_codegen.compile_source(SCALAR_RK4_SOURCE, "simlink.dynamics.ScalarRk4")["build"]


class ScalarRk4:
    """:func:`rk4_step` for one vehicle (``xp=math``), generated from it, bit-identical and
    about twice as fast.

    The lockstep SITL steps a single vehicle through Python floats, where the generic code
    pays for attribute look-ups, tuples and list comprehensions more than for arithmetic.
    :mod:`simlink.plant_codegen` traces :func:`rk4_step` of :func:`state_derivative` into one
    straight-line function (the same operations on the same operands, so the same IEEE-754
    results; tested against :func:`rk4_step`), with the products of constants only (``l * b``,
    ``Iy - Iz``, ``1 / tau``) computed once per plant phase. A change to the plant is an edit
    of :func:`state_derivative` alone.

    ``first_stage(state, dt_s, wrench)``: the part of the step that does not need the rotor
    command (RK4's first-stage accelerations; the second and third stages' attitudes with their
    sines and cosines): the simulator computes it while it waits for the command, then passes
    it to ``step(state, rotor_cmd, dt_s, wrench, ahead=None)``, which returns the next state as
    a list.
    """

    __slots__ = ("_rotor", "const", "first_stage", "step")

    def __init__(self, const: PlantConstants):
        self.const = const
        self._rotor = (const.omega_max, const.eff1, const.eff2, const.eff3, const.eff4)
        self.first_stage, self.step = _build_scalar_rk4(const)

    def rotor_command(self, motor_cmd, _sqrt=math.sqrt) -> tuple[float, float, float, float]:
        """:func:`rotor_speed_command` for floats (the same saturation and expressions)."""
        w, e1, e2, e3, e4 = self._rotor
        u1, u2, u3, u4 = motor_cmd
        # min(max(u, 0), 1) as comparisons: equal results, NaN and -0.0 included
        u1 = 0.0 if u1 < 0.0 else (1.0 if u1 > 1.0 else u1)
        u2 = 0.0 if u2 < 0.0 else (1.0 if u2 > 1.0 else u2)
        u3 = 0.0 if u3 < 0.0 else (1.0 if u3 > 1.0 else u3)
        u4 = 0.0 if u4 < 0.0 else (1.0 if u4 > 1.0 else u4)
        return w * _sqrt(e1 * u1), w * _sqrt(e2 * u2), w * _sqrt(e3 * u3), w * _sqrt(e4 * u4)


def apply_ground_contact(state: list) -> bool:
    """Resting contact with a flat ground at z_ned = 0 (one vehicle, in place).

    The vehicle cannot go below the ground: when it touches it with a downward velocity it
    stops there, level, with no rates (a rigid, high-friction contact; no tunnelling at any
    speed because the position is projected, not pushed by a spring). Returns True when in
    contact.
    """
    if state[2] < 0.0 or (state[2] == 0.0 and state[5] < 0.0):
        return False
    state[2] = 0.0
    state[3] = state[4] = state[5] = 0.0
    state[6] = state[7] = 0.0
    state[9] = state[10] = state[11] = 0.0
    return True


#: state components the ground zeroes on contact (z, velocity, roll, pitch, the Euler rates)
GROUND_ZEROED = (2, 3, 4, 5, 6, 7, 9, 10, 11)


def apply_ground_contact_batch(state: np.ndarray, rows: Sequence[int] | None = None) -> np.ndarray:
    """Batch version of :func:`apply_ground_contact` on a (16, N) array, in place; returns the
    contact mask. ``rows``: the state component each row holds when ``state`` has only some
    of them (the fused layout, :data:`FUSED_ROWS`); components it lacks are skipped."""
    index = (range(STATE_SIZE) if rows is None else rows).index
    z, vz = state[index(2)], state[index(5)]
    contact = (z > 0.0) | ((z == 0.0) & (vz >= 0.0))
    if contact.any():
        held = range(STATE_SIZE) if rows is None else rows
        for component in GROUND_ZEROED:
            if component in held:
                state[index(component), contact] = 0.0
    return contact


def hover_state(altitude_m: float = 0.0, const: PlantConstants | None = None) -> list[float]:
    """A state at rest at ``altitude_m`` (up) with the rotors at hover speed (if ``const``)."""
    state = [0.0] * STATE_SIZE
    state[2] = -altitude_m
    if const is not None:
        w_hover = math.sqrt(const.m * const.g / (4.0 * const.b))
        state[12:16] = [w_hover] * 4
    return state


# ---------------------------------------------------------------------------------------
# the batch kernel (autopilot.tuning.batch_eval): 12 fused rows, preallocated buffers
# ---------------------------------------------------------------------------------------

# Row layout of the fused state X (12, N) of the batched closed loop: the 12 states the
# attitude-mode loop and the metrics depend on (the horizontal position and velocity feed
# nothing back). FUSED_ROWS maps each row to the 16-component state. Rows 0-3 are what the
# loops measure and the metrics score (down, roll, pitch, yaw), rows 4-7 their rates.
F_Z, F_PHI, F_THETA, F_PSI, F_VZ, F_DPHI, F_DTHETA, F_DPSI = range(8)
FUSED_ROWS = (2, 6, 7, 8, 5, 9, 10, 11, 12, 13, 14, 15)


def _full(value, shape) -> np.ndarray:
    """A contiguous float array of ``shape`` (same-shape operands are numpy's fastest path)."""
    return np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=float), shape))


#: :func:`state_derivative` on the fused rows, generated from it (``python -m simlink.plant_codegen``):
#: with the disturbance inputs, and without them (a step with no wrench adds nothing)
FUSED_DERIVATIVE_SOURCE, _FUSED_SCRATCH = plant_codegen.batch_derivative_source(
    state_derivative, PlantConstants._fields, STATE_NAMES, FUSED_ROWS, wrench=True)
_FUSED_FREE_SOURCE, _FUSED_FREE_SCRATCH = plant_codegen.batch_derivative_source(
    state_derivative, PlantConstants._fields, STATE_NAMES, FUSED_ROWS, wrench=False)
_build_fused = plant_codegen.compile_source(FUSED_DERIVATIVE_SOURCE, "simlink.dynamics.FusedRk4")["build"]
_build_fused_free = plant_codegen.compile_source(_FUSED_FREE_SOURCE,
                                                 "simlink.dynamics.FusedRk4 (no wrench)")["build"]


class FusedPlant:
    """Constants of one plant phase, as full-shape (N,) arrays for :class:`FusedRk4` (same-shape
    operands are numpy's fastest path), with the generated derivative bound to them."""

    def __init__(self, const: PlantConstants, n: int):
        self.const = const
        for name, value in zip(PlantConstants._fields, const):
            setattr(self, name, _full(value, (n,)))
        # the generated kernels also store their constants-only products here (h0, h1...)
        self.derivative, self.derivative_free = _build_fused(self), _build_fused_free(self)
        # for the rotor command (rotor_speed_command), on the (4, N) motor commands
        self.omega_max = _full(const.omega_max, (4, n))
        self.efficiency = np.stack([self.eff1, self.eff2, self.eff3, self.eff4])


class FusedRk4:
    """The batch twin of :class:`ScalarRk4`: :func:`rk4_step` of :func:`state_derivative` on the
    12 fused rows (:data:`FUSED_ROWS`), in place, for the batched closed loop.

    The derivative is generated from :func:`state_derivative` (:mod:`simlink.plant_codegen`:
    one numpy call per operation of the readable source, on the rows the fused state keeps);
    the RK4 combinations are :func:`rk4_step`'s on whole (12, N) arrays. The result is
    bit-identical to ``rk4_step(..., xp=numpy)`` on these rows (tested); the buffers and views
    are allocated once (a 10 s flight is 10 000 steps).
    """

    def __init__(self, x: np.ndarray, dt_s: float):
        shape = x.shape
        n = shape[1]
        self.x = x
        self._s = np.empty(shape)
        self._k = [np.empty(shape) for _ in range(4)]
        self._k_rows = [tuple(k) for k in self._k]
        self._acc, self._tmp = np.empty(shape), np.empty(shape)
        self._half = _full(0.5 * dt_s, shape)
        self._dt = _full(dt_s, shape)
        self._two = _full(2.0, shape)
        self._sixth = _full(dt_s / 6.0, shape)
        self._x_rows, self._s_rows = tuple(x), tuple(self._s)
        self._scratch = tuple(np.empty((max(_FUSED_SCRATCH, _FUSED_FREE_SCRATCH), n)))
        self._cos = np.empty((2, n))

    def step(self, rotor_cmd, plant: FusedPlant, wrench, cos_angles=None) -> np.ndarray:
        """Advance ``x`` by one step in place; ``cos_angles``: cos(φ, θ) of ``x`` if known."""
        x, s, tmp, acc = self.x, self._s, self._tmp, self._acc
        k1, k2, k3, k4 = self._k
        kr1, kr2, kr3, kr4 = self._k_rows
        xr, sr, t, cos_out = self._x_rows, self._s_rows, self._scratch, self._cos
        cmd = tuple(rotor_cmd)
        derivative = plant.derivative_free if wrench is None else plant.derivative
        mul, add = np.multiply, np.add
        derivative(x, xr, kr1, cmd, wrench, t, cos_angles, cos_out)
        mul(k1, self._half, tmp)
        add(x, tmp, s)
        derivative(s, sr, kr2, cmd, wrench, t, None, cos_out)
        mul(k2, self._half, tmp)
        add(x, tmp, s)
        derivative(s, sr, kr3, cmd, wrench, t, None, cos_out)
        mul(k3, self._dt, tmp)
        add(x, tmp, s)
        derivative(s, sr, kr4, cmd, wrench, t, None, cos_out)
        mul(k2, self._two, acc)                       # x + dt/6 (k1 + 2 k2 + 2 k3 + k4)
        add(k1, acc, acc)
        mul(k3, self._two, tmp)
        add(acc, tmp, acc)
        add(acc, k4, acc)
        mul(acc, self._sixth, acc)
        add(x, acc, x)
        return x


class ReferenceRk4:
    """:class:`FusedRk4`'s interface on :func:`rk4_step` itself (the full 16-component state;
    the horizontal states stay zero: they feed nothing back). For validation."""

    def __init__(self, x: np.ndarray, dt_s: float):
        self.x = x
        self._dt_s = dt_s
        self._full = np.zeros((STATE_SIZE, x.shape[1]))

    def step(self, rotor_cmd, plant: FusedPlant, wrench, cos_angles=None) -> np.ndarray:
        full = self._full
        full[list(FUSED_ROWS)] = self.x        # horizontal states stay zero: they feed nothing back
        new = rk4_step(full, tuple(rotor_cmd), plant.const, self._dt_s,
                                (0.0, 0.0, 0.0, 0.0) if wrench is None else tuple(wrench), xp=np)
        self.x[...] = new[list(FUSED_ROWS)]
        return self.x
