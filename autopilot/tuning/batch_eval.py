"""Closed-loop evaluation of thousands of gain sets at once (PSO, Monte Carlo; SPEC §7, §13).

:func:`evaluate` flies N simulated vehicles through one scenario in lockstep, each with its own
(Kp, Ki, Kd) per axis, and scores every vehicle with the normalized ISE of eq. (15) exactly
as :func:`autopilot.tuning.report.axis_metrics` scores a SITL flight: same flight window
(from the first set-point to the next set-point change or the end), same initial value (the
truth at the step), same signals (truth roll/pitch/yaw angles, altitude up), trapezoid rule.

What is flown, per vehicle, is a vectorised copy of the SITL's code path
(:mod:`autopilot.sitl.inprocess`) in attitude mode (every experiment of the paper):

* **sensors** -- the simulator's noise model (:class:`simlink.simulator.Simulator`): the
  measured attitude is truth plus noise, the gyro is the truth body rate plus noise, converted
  back to Euler rates with the *measured* angles (as :mod:`autopilot.core.estimator`), altitude and
  vertical velocity are truth plus noise. There is no MAVLink in between, so none of its
  quantization (float32 quaternion/gyro, 1 mm altitude, 1 cm/s velocity, float32 motor
  commands): the batch is not bit-identical to the SITL. ``tests/unit/test_batch_eval.py``
  measures the difference of the per-axis ISE: a few 1e-6 relative on paper-step's attitude
  axes, 1.3e-4 on its altitude, up to 3e-4 on a take-off from the ground (the noise is the same, see below, so only the
  quantization separates the two);
* **controller** -- :class:`autopilot.core.control.FlightController`'s attitude/altitude cascade:
  :class:`BatchPid` (derivative on the measured rate, stored I term, clamped output, AC_PID
  anti-windup from the output clamp and the previous step's mixer flags), gravity
  feed-forward with tilt compensation (``MIN_TILT_COSINE``), and :func:`mix_batch`, the
  mixer's saturation policy (roll/pitch first, collective moved, yaw last, flags). Both are
  elementwise numpy; the tests check them against the scalar ``Pid`` and ``QuadMixer``
  bit for bit;
* **plant** -- the equations of :func:`simlink.dynamics.state_derivative` integrated by the
  same classical RK4 as :func:`simlink.dynamics.rk4_step`, restricted to the 12 states the
  attitude-mode loop and the metrics depend on (the horizontal position and velocity feed
  nothing back and cost two of the three trigonometric pairs), with every expression in
  the reference's operation order, so the retained states are bit-identical to
  ``dynamics.rk4_step(..., xp=numpy)`` (tested); ``integrator="reference"`` calls
  ``dynamics.rk4_step`` itself on the full (16, N) state instead (slower, same numbers).
  Disturbances come from ``scenario.wrench_at``, the plant from ``scenario.plant`` (mid-flight
  ``vehicle_changes`` included) times an optional per-vehicle :class:`PlantVariation`, the
  ground from ``apply_ground_contact`` when the scenario has one. The controller always
  assumes the nominal ``airframe`` (as the SITL's flight stack does).

Noise streams. Vehicle i draws its noise from ``np.random.Generator(PCG64(seeds[i]))`` in
exactly the simulator's order and scaling (15 channels per step), so a batch row sees the
very noise samples the SITL would see with ``--seed seeds[i]``. ``seeds`` may be one int
(every vehicle the same stream: common random numbers, what PSO uses to compare particles
fairly) or an (N,) array; :func:`independent_seeds` derives N distinct seeds from one base
seed with ``SeedSequence(base).generate_state`` (Monte Carlo). Vehicles sharing a seed
share one generator, so the result of a vehicle depends only on its own gains, seed and
plant: N copies of the same inputs give identical rows, and a row equals a batch of one.

Speed (2-core runner, numpy 2.4, one process): a 10 s paper-step flight at dt = 1 ms takes
about 1 s for N = 30 (numpy's per-call cost dominates: every step is ~350 array operations
on preallocated buffers, see :class:`_FusedRk4`) and 6 s for N = 1000 (~170 runs/s; ~250
runs/s when all vehicles share one noise seed, as PSO's do: drawing 1000 independent
noise streams costs ~2 s). ``workers`` splits a batch over processes.

Divergence. A vehicle whose truth goes non-finite, tilts beyond 1 rad in roll or pitch,
strays more than 1 rad from its yaw set-point or 20 m from its altitude set-point is marked
``diverged`` (checked every ``DIVERGENCE_CHECK_STEPS`` steps, which is far faster than the
physics can produce an overflow); its ISE is ``inf`` and it is parked at its initial state
with fresh integrators for the rest of the flight, so it costs nothing and warns nothing.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from autopilot.core.control import MIN_TILT_COSINE
from autopilot.tuning.report import flight_windows
from params.names import ALT_ACC_MAX, ATT_TILT_MAX, GAIN_PARAMS
from simlink import dynamics
from simlink.airframe import NOMINAL, QuadrotorParams
from simlink.dynamics import PlantConstants
from simlink.scenario import Scenario
from simlink.simulator import NOISE_CHANNELS

__all__ = [
    "AXES",
    "BatchMixer",
    "BatchPid",
    "BatchResult",
    "MixerScales",
    "PlantVariation",
    "default_gains",
    "evaluate",
    "independent_seeds",
    "mix_batch",
    "scored_axes",
    "wrap_pi_batch",
]

AXES = ("roll", "pitch", "yaw", "altitude")
DIVERGED_ANGLE_RAD = 1.0
DIVERGED_ALTITUDE_M = 20.0
DIVERGENCE_CHECK_STEPS = 10
NOISE_CHUNK_MAX_STEPS = 512      # noise drawn per stream at most this many steps at a time,
NOISE_CHUNK_SAMPLES = 1 << 21    # and about this many samples per draw over all streams
MAX_RECORD_BYTES = 1 << 30       # record=True refuses to allocate more (use record_every)
DT_MIN_S, DT_MAX_S = 1e-5, 0.05  # the flight stack's dt clamp

# Row layout of the fused state X (12, N); FULL_ROWS maps each row to simlink.dynamics'
# 16-component state. Rows 0-3 are what the loops measure and the metrics score (down,
# roll, pitch, yaw), rows 4-7 their rates, so "X[0:4] + noise" is the whole measurement.
_Z, _PHI, _THETA, _PSI, _VZ, _DPHI, _DTHETA, _DPSI = range(8)
FULL_ROWS = (2, 6, 7, 8, 5, 9, 10, 11, 12, 13, 14, 15)
# Simulator noise channels (pos 3, euler 3, vel 3, gyro 3, accel 3) the loops use, in the
# order they are added: down, roll, pitch, yaw | vd | p, q, r
_NOISE_USED = np.array([2, 3, 4, 5, 8, 9, 10, 11])
# Controller row layout (PID rows): altitude, roll, pitch, yaw. The altitude loop runs in
# the down frame (measurement = measured down, set-point = −altitude): every term is then
# exactly the negative of the SITL's altitude-up loop (negation is exact in IEEE arithmetic
# and the loop is odd-symmetric), so the measurement needs no reordering.


# ---------------------------------------------------------------------------------------
# controller pieces (vectorised copies of autopilot.core.pid.Pid and autopilot.core.mixer.QuadMixer)
# ---------------------------------------------------------------------------------------

def wrap_pi_batch(angle):
    """:func:`autopilot.core.control.wrap_pi` elementwise: angles wrapped to [−π, π)."""
    wrapped = np.remainder(angle + math.pi, 2.0 * math.pi) - math.pi
    return np.where(wrapped >= math.pi, -math.pi, wrapped)


def _wrap_pi_inplace(angle: np.ndarray, mask: np.ndarray) -> None:
    """:func:`wrap_pi_batch` into ``angle`` itself (``mask``: a bool scratch array)."""
    np.add(angle, math.pi, angle)
    np.remainder(angle, 2.0 * math.pi, angle)
    np.subtract(angle, math.pi, angle)
    np.greater_equal(angle, math.pi, mask)
    np.copyto(angle, -math.pi, where=mask)


def _full(value, shape) -> np.ndarray:
    """A contiguous float array of ``shape`` (same-shape operands are numpy's fastest path)."""
    return np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=float), shape))


class BatchPid:
    """:class:`autopilot.core.pid.Pid` on arrays: every element is an independent loop.

    The loops' shape is that of the gains broadcast together (e.g. (k, N): k axes of N
    vehicles); limits broadcast to it. Same algebra in the same operation order as the scalar
    PID, so each element is bit-identical to a scalar ``Pid`` fed the same inputs: derivative
    on the measured rate, I term stored (bumpless gain changes), output clamped to ±limit,
    and AC_PID anti-windup -- while the output clamps or ``limit`` (the mixer's flag of the
    previous cycle) is set, the integrator may only shrink.

    ``update`` computes into preallocated buffers (the batch loop calls it every step): the
    array it returns is overwritten by the next call; copy it to keep it.
    """

    def __init__(self, kp, ki, kd, output_limit, integrator_limit=None):
        shape = np.broadcast_shapes(np.shape(kp), np.shape(ki), np.shape(kd))
        self.shape = shape
        self.kp = _full(kp, shape)
        self.ki = _full(ki, shape)
        self._neg_kd = -_full(kd, shape)
        self.output_limit = _full(output_limit, shape)
        if np.any(~(self.output_limit > 0.0)):
            raise ValueError("output_limit must be positive")
        self.integrator_limit = (self.output_limit.copy() if integrator_limit is None
                                 else _full(integrator_limit, shape))
        self._neg_lim = -self.output_limit
        self._neg_lim_i = -self.integrator_limit
        self.integrator = np.zeros(shape)
        self._candidate = np.empty(shape)
        self._err = np.empty(shape)
        self._p_d = np.empty(shape)
        self._tmp = np.empty(shape)
        self._tmp2 = np.empty(shape)
        self._out = np.empty(shape)
        self._sat = np.zeros(shape, dtype=bool)
        self._grow = np.empty(shape, dtype=bool)
        self._hold = np.empty(shape, dtype=bool)
        self._limit = False
        self._last_measurement = None

    @property
    def kd(self) -> np.ndarray:
        return -self._neg_kd

    @property
    def saturated(self) -> np.ndarray:
        """Output clamped or actuator limit reported on the last update (``PidStatus``)."""
        return self._sat | self._limit

    def reset(self, mask=None) -> None:
        """Forget history: every loop, or those where ``mask`` (broadcastable) is True."""
        if mask is None:
            self.integrator[...] = 0.0
            self._last_measurement = None
        else:
            np.copyto(self.integrator, 0.0, where=np.broadcast_to(mask, self.shape))

    def update(self, measurement, setpoint, dt_s: float, measurement_rate=None, limit=False,
               error=None) -> np.ndarray:
        """Advance every loop by ``dt_s``; returns the clamped outputs (see ``Pid.update``)."""
        mul, add = np.multiply, np.add
        if error is None:
            error = np.subtract(setpoint, measurement, self._err)
        if measurement_rate is None:
            last = self._last_measurement
            measurement_rate = (np.zeros(self.shape) if last is None
                                else (measurement - last) / dt_s)
            self._last_measurement = np.array(measurement, dtype=float, copy=True)
        p_d, tmp, cand = self._p_d, self._tmp, self._candidate
        mul(self.kp, error, p_d)                          # P = Kp e
        mul(self._neg_kd, measurement_rate, tmp)          # D = −Kd ẏ
        add(p_d, tmp, p_d)
        mul(self.ki, error, cand)                         # I + Ki e dt, clamped
        mul(cand, dt_s, cand)
        add(self.integrator, cand, cand)
        np.maximum(cand, self._neg_lim_i, out=cand)
        np.minimum(cand, self.integrator_limit, out=cand)
        add(p_d, cand, tmp)                               # would the output clamp?
        np.abs(tmp, tmp)
        np.greater(tmp, self.output_limit, self._sat)
        np.abs(cand, tmp)                                 # anti-windup: only shrink while
        np.abs(self.integrator, self._tmp2)               # clamped or the mixer saturated
        np.greater(tmp, self._tmp2, self._grow)
        np.logical_or(self._sat, limit, self._hold)
        np.logical_and(self._hold, self._grow, self._hold)
        np.copyto(cand, self.integrator, where=self._hold)
        self._candidate, self.integrator = self.integrator, cand
        self._limit = limit
        out = self._out
        add(p_d, cand, out)
        np.maximum(out, self._neg_lim, out=out)
        np.minimum(out, self.output_limit, out=out)
        return out


@dataclass(frozen=True)
class MixerScales:
    """Physical → normalized factors of :class:`autopilot.core.mixer.QuadMixer` (same formulas)."""

    thrust: float
    roll_pitch: float
    yaw: float

    @classmethod
    def for_airframe(cls, airframe: QuadrotorParams) -> MixerScales:
        t_max = airframe.rotor_thrust_max_n
        return cls(1.0 / (4.0 * t_max), 1.0 / (2.0 * airframe.arm_length_m * t_max),
                   airframe.thrust_coeff_n_s2 / (4.0 * airframe.drag_coeff_nm_s2 * t_max))


class BatchMixer:
    """:meth:`autopilot.core.mixer.QuadMixer.mix` on arrays of ``shape`` (preallocated buffers).

    Same saturation policy, elementwise: roll/pitch scaled together only if they alone
    exceed the motor range, then the collective moved into the range that keeps them,
    yaw last with the headroom left. After :meth:`mix`, the flags of
    :class:`autopilot.core.mixer.MixerStatus` are boolean arrays on this object.
    """

    def __init__(self, airframe: QuadrotorParams, shape: tuple[int, ...]):
        scales = MixerScales.for_airframe(airframe)
        two, four = (2,) + tuple(shape), (4,) + tuple(shape)
        self._thrust_scale = _full(scales.thrust, shape)
        self._rp_scale = _full(scales.roll_pitch, two)
        self._yaw_scale = _full(scales.yaw, shape)
        self._half, self._zero = _full(0.5, shape), _full(0.0, shape)
        self._one, self._one2 = _full(1.0, shape), _full(1.0, two)
        self._zero4, self._one4 = _full(0.0, four), _full(1.0, four)
        self._c, self._y = np.empty(shape), np.empty(shape)
        self._rp, self._abs_rp = np.empty(two), np.empty(two)
        self._spread, self._tmp, self._one_minus = (np.empty(shape) for _ in range(3))
        self._up, self._down_reversed, self._y_max2 = (np.empty(two) for _ in range(3))
        self._y_max, self._y_cut, self._y_signed = (np.empty(shape) for _ in range(3))
        self.motors = np.empty(four)
        self._positive = np.empty(shape, dtype=bool)
        self.roll_pitch_limited = np.zeros(shape, dtype=bool)
        self.yaw_limited = np.zeros(shape, dtype=bool)
        self.thrust_limited_high = np.zeros(shape, dtype=bool)
        self.thrust_limited_low = np.zeros(shape, dtype=bool)
        # views used every call (numpy is fastest on contiguous, same-shape operands)
        self._r, self._p = self._rp
        self._abs_r, self._abs_p = self._abs_rp
        self._up_r, self._up_p = self._up
        self._down_p, self._down_r = self._down_reversed
        self._y_max_positive, self._y_max_negative = self._y_max2
        self._u = tuple(self.motors)

    def mix(self, thrust_n, roll_pitch_nm, yaw_nm) -> np.ndarray:
        """Motor commands (4, ...) in [0, 1] for thrust (N), the (2, ...) stack of roll and
        pitch torques and the yaw torque (N m). The result is overwritten by the next call."""
        mul, add, sub = np.multiply, np.add, np.subtract
        c, rp, y, abs_rp = self._c, self._rp, self._y, self._abs_rp
        r, p, abs_r, abs_p = self._r, self._p, self._abs_r, self._abs_p
        spread, tmp, half = self._spread, self._tmp, self._half
        mul(thrust_n, self._thrust_scale, c)
        mul(roll_pitch_nm, self._rp_scale, rp)
        mul(yaw_nm, self._yaw_scale, y)
        # 1. roll/pitch alone must fit in a motor's range: |r|, |p| <= 0.5
        np.abs(rp, abs_rp)
        np.maximum(abs_r, abs_p, out=spread)
        np.greater(spread, half, self.roll_pitch_limited)
        np.maximum(spread, half, out=tmp)
        np.divide(half, tmp, tmp)                  # 0.5 / spread, exactly 1.0 when not limited
        mul(r, tmp, r)
        mul(p, tmp, p)
        np.minimum(spread, half, out=spread)
        # 2. collective into [spread, 1 − spread] so roll/pitch stay intact
        one_minus = self._one_minus
        sub(self._one, spread, one_minus)
        np.greater(c, one_minus, self.thrust_limited_high)
        np.less(c, spread, self.thrust_limited_low)
        np.maximum(c, spread, out=c)
        np.minimum(c, one_minus, out=c)
        # 3. yaw within the remaining headroom of both motor pairs
        np.abs(rp, abs_rp)
        up, y_max2, y_max = self._up, self._y_max2, self._y_max
        add(c, abs_r, self._up_r)
        add(c, abs_p, self._up_p)
        sub(self._one2, up, up)                    # [1 − (c + |r|), 1 − (c + |p|)]
        sub(c, abs_p, self._down_p)
        sub(c, abs_r, self._down_r)                # [c − |p|, c − |r|]
        np.minimum(up, self._down_reversed, out=y_max2)   # [y_max for y >= 0, for y < 0]
        positive = self._positive
        np.greater_equal(y, self._zero, positive)
        y_max[...] = self._y_max_negative
        np.copyto(y_max, self._y_max_positive, where=positive)
        np.abs(y, tmp)
        np.greater(tmp, y_max, self.yaw_limited)
        y_cut, y_signed = self._y_cut, self._y_signed
        np.maximum(y_max, self._zero, out=y_cut)
        np.negative(y_cut, y_signed)
        np.copyto(y_signed, y_cut, where=positive)
        np.copyto(y, y_signed, where=self.yaw_limited)
        u1, u2, u3, u4 = self._u
        add(c, p, u1)
        sub(u1, y, u1)                             # u1 = c + p − y
        sub(c, r, u2)
        add(u2, y, u2)                             # u2 = c − r + y
        sub(c, p, u3)
        sub(u3, y, u3)                             # u3 = c − p − y
        add(c, r, u4)
        add(u4, y, u4)                             # u4 = c + r + y
        # numerical guard only, as in the scalar mixer
        motors = self.motors
        np.maximum(motors, self._zero4, out=motors)
        np.minimum(motors, self._one4, out=motors)
        return motors


def mix_batch(thrust_n, roll_nm, pitch_nm, yaw_nm, airframe: QuadrotorParams = NOMINAL):
    """:meth:`autopilot.core.mixer.QuadMixer.mix` elementwise (a one-off :class:`BatchMixer`).

    Returns ``(motors, flags)``: motors a (4, ...) array (u1..u4 in [0, 1]) and flags a dict
    of boolean arrays named as :class:`autopilot.core.mixer.MixerStatus`' fields.
    """
    thrust_n, roll_nm, pitch_nm, yaw_nm = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (thrust_n, roll_nm, pitch_nm, yaw_nm)))
    mixer = BatchMixer(airframe, thrust_n.shape)
    motors = mixer.mix(thrust_n, np.stack((roll_nm, pitch_nm)), yaw_nm).copy()
    return motors, {name: getattr(mixer, name).copy() for name in
                    ("roll_pitch_limited", "yaw_limited", "thrust_limited_high",
                     "thrust_limited_low")}


# ---------------------------------------------------------------------------------------
# plant
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PlantVariation:
    """Per-vehicle physical variation, relative to the scenario's plant (SPEC §4).

    Vehicle i's plant at any time is the scenario's (``vehicle`` / ``vehicle_changes``) with
    mass and inertia further scaled by ``mass_scale[i]``, ``inertia_scale[i]`` and motor
    efficiencies multiplied by ``motor_efficiency[i]`` (as ``QuadrotorParams.with_variation``:
    same rotors, so a heavier vehicle has less thrust margin). The controller does not know.
    """

    mass_scale: np.ndarray                  # (N,)
    inertia_scale: np.ndarray               # (N,)
    motor_efficiency: np.ndarray            # (N, 4)

    def __post_init__(self):
        mass = np.atleast_1d(np.asarray(self.mass_scale, dtype=float))
        inertia = np.atleast_1d(np.asarray(self.inertia_scale, dtype=float))
        eff = np.asarray(self.motor_efficiency, dtype=float)
        n = max(len(mass), len(inertia), len(np.atleast_2d(eff)))
        mass = np.broadcast_to(mass, (n,)).copy()
        inertia = np.broadcast_to(inertia, (n,)).copy()
        eff = np.broadcast_to(eff, (n, 4)).copy()
        for label, values in (("mass_scale", mass), ("inertia_scale", inertia),
                              ("motor_efficiency", eff)):
            if not np.all(np.isfinite(values)) or np.any(values <= 0.0):
                raise ValueError(f"PlantVariation.{label} must be finite and positive")
        object.__setattr__(self, "mass_scale", mass)
        object.__setattr__(self, "inertia_scale", inertia)
        object.__setattr__(self, "motor_efficiency", eff)

    def __len__(self) -> int:
        return len(self.mass_scale)

    @classmethod
    def nominal(cls, n: int) -> PlantVariation:
        return cls(np.ones(n), np.ones(n), np.ones((n, 4)))

    @classmethod
    def uniform(cls, n: int, seed: int, mass=(1.0, 1.0), inertia=(1.0, 1.0),
                motor_efficiency=(1.0, 1.0)) -> PlantVariation:
        """N vehicles with scales drawn uniformly from the given (low, high) ranges, seeded."""
        rng = np.random.Generator(np.random.PCG64(seed))
        return cls(rng.uniform(*mass, size=n), rng.uniform(*inertia, size=n),
                   rng.uniform(*motor_efficiency, size=(n, 4)))

    def take(self, index) -> PlantVariation:
        return PlantVariation(self.mass_scale[index], self.inertia_scale[index],
                              self.motor_efficiency[index])


class _PlantArrays:
    """Constants of one plant phase, as full-shape arrays for the fused integrator."""

    def __init__(self, const: PlantConstants, n: int):
        def row(v, rows=None):
            return _full(v, (n,) if rows is None else (rows, n))
        self.const = const
        ixx, iyy, izz, jr = const.ixx, const.iyy, const.izz, const.jr
        self.b = row(const.b)
        self.lb2 = row(const.l * const.b, 2)
        self.d = row(const.d)
        self.m = row(const.m)
        self.g = row(const.g)
        self.coupling = np.stack([row(iyy - izz), row(izz - ixx)])   # eqs. (5), (6)
        self.gyro = np.stack([row(jr), -row(jr)])
        self.inertia_rp = np.stack([row(ixx), row(iyy)])
        self.ixx_minus_iyy = row(ixx - iyy)
        self.yaw_coupling = bool(np.any(self.ixx_minus_iyy != 0.0))
        self.izz = row(izz)
        self.inv_tau = row(1.0 / const.tau_m, 4)
        self.omega_max = row(const.omega_max, 4)
        self.efficiency = np.stack([row(const.eff1), row(const.eff2), row(const.eff3),
                                    row(const.eff4)])


class _FusedRk4:
    """``dynamics.rk4_step`` of ``dynamics.state_derivative`` on the 12 fused rows, in place.

    Every expression is the reference's, in the reference's operation order, so the result
    is bit-identical to ``dynamics.rk4_step(..., xp=numpy)`` on these rows (tested); the
    buffers and views are allocated once (a 10 s flight is 10 000 steps).
    """

    def __init__(self, x: np.ndarray, dt_s: float):
        shape = x.shape
        n = shape[1]
        self.x = x
        self._s = np.empty(shape)
        self._k = [np.empty(shape) for _ in range(4)]
        self._acc, self._tmp = np.empty(shape), np.empty(shape)
        self._half = _full(0.5 * dt_s, shape)
        self._dt = _full(dt_s, shape)
        self._two = _full(2.0, shape)
        self._sixth = _full(dt_s / 6.0, shape)
        self._xv, self._sv = self._state_views(x), self._state_views(self._s)
        self._kv = [self._k_views(k) for k in self._k]
        self._ws = np.empty((4, n))                      # Ω²
        self._ws_rows = tuple(self._ws)
        self._u1, self._yaw_torque, self._omega_r, self._t1, self._t2, self._t3 = (
            np.empty(n) for _ in range(6))
        self._torque_rp, self._rates_swapped, self._a2, self._b2, self._cos = (
            np.empty((2, n)) for _ in range(5))
        self._a2_rows, self._b2_rows = tuple(self._a2), tuple(self._b2)
        self._torque_rows = tuple(self._torque_rp)
        self._w4 = np.empty((4, n))

    @staticmethod
    def _state_views(a):
        return a[8:12], tuple(a[8:12]), a[1:3], a[_DPHI], a[_DTHETA], a[_DPSI], a[4:8]

    @staticmethod
    def _k_views(a):
        return a[0:4], a[_VZ], a[5:7], a[_DPSI], a[8:12]

    def _derivative(self, sv, kv, rotor_cmd, plant: _PlantArrays, wrench, cos):
        # Contiguous 1-D operands where a 2-D one would be strided or broadcast: numpy's
        # per-call cost then dominates less at small N.
        mul, add, sub, div, neg = np.multiply, np.add, np.subtract, np.divide, np.negative
        w, (w1, w2, w3, w4), angles, dphi, dtheta, dpsi, velocities = sv
        k_pos, k_vz, k_rp, k_dpsi, k_w = kv
        ws = self._ws
        ws1, ws2, ws3, ws4 = self._ws_rows
        mul(w, w, ws)
        u1 = self._u1
        add(ws1, ws2, u1)
        add(u1, ws3, u1)
        add(u1, ws4, u1)
        mul(plant.b, u1, u1)                                    # U1 = b ΣΩ², eq. (8)
        torque_rp = self._torque_rp
        roll_torque, pitch_torque = self._torque_rows
        sub(ws4, ws2, roll_torque)
        sub(ws1, ws3, pitch_torque)
        mul(plant.lb2, torque_rp, torque_rp)                    # l·U2, l·U3, eqs. (9)-(10)
        yaw_torque = self._yaw_torque
        neg(ws1, yaw_torque)
        add(yaw_torque, ws2, yaw_torque)
        sub(yaw_torque, ws3, yaw_torque)
        add(yaw_torque, ws4, yaw_torque)
        mul(plant.d, yaw_torque, yaw_torque)                    # U4, eq. (11)
        omega_r = self._omega_r
        neg(w1, omega_r)
        add(omega_r, w2, omega_r)
        sub(omega_r, w3, omega_r)
        add(omega_r, w4, omega_r)                               # Ω_r, eq. (12), speeds
        if wrench is not None:                                  # paper §4.3 disturbances
            add(u1, wrench[0], u1)
            add(roll_torque, wrench[1], roll_torque)
            add(pitch_torque, wrench[2], pitch_torque)
            add(yaw_torque, wrench[3], yaw_torque)
        if cos is None:
            cos = np.cos(angles, self._cos)
        t1, t2 = self._t1, self._t2
        mul(cos[0], cos[1], t1)
        div(u1, plant.m, t2)
        mul(t1, t2, t1)
        sub(plant.g, t1, k_vz)                                  # eq. (4)
        rates_swapped = self._rates_swapped                     # (dθ, dφ)
        rates_swapped[0] = dtheta
        rates_swapped[1] = dphi
        a2, b2 = self._a2, self._b2
        a_roll, a_pitch = self._a2_rows
        b_roll, b_pitch = self._b2_rows
        mul(plant.coupling, rates_swapped, a2)                  # (Iy − Iz) dθ, (Iz − Ix) dφ
        mul(a_roll, dpsi, a_roll)
        mul(a_pitch, dpsi, a_pitch)
        mul(plant.gyro, rates_swapped, b2)                      # Jr dθ, −Jr dφ
        mul(b_roll, omega_r, b_roll)
        mul(b_pitch, omega_r, b_pitch)
        add(a2, b2, a2)
        add(a2, torque_rp, a2)
        div(a2, plant.inertia_rp, k_rp)                         # eqs. (5)-(6), FRD
        if plant.yaw_coupling:
            t3 = self._t3
            mul(plant.ixx_minus_iyy, dphi, t3)
            mul(t3, dtheta, t3)
            add(t3, yaw_torque, yaw_torque)
        # else (Ix = Iy) the coupling term is an exact zero: skipping it changes no value
        div(yaw_torque, plant.izz, k_dpsi)                      # eq. (7)
        sub(rotor_cmd, w, self._w4)
        mul(self._w4, plant.inv_tau, k_w)                       # motor lag
        k_pos[...] = velocities

    def step(self, rotor_cmd, plant: _PlantArrays, wrench, cos_angles=None) -> np.ndarray:
        """Advance ``x`` by one step in place; ``cos_angles``: cos(φ, θ) of ``x`` if known."""
        x, s, tmp, acc = self.x, self._s, self._tmp, self._acc
        k1, k2, k3, k4 = self._k
        mul, add = np.multiply, np.add
        self._derivative(self._xv, self._kv[0], rotor_cmd, plant, wrench, cos_angles)
        mul(k1, self._half, tmp)
        add(x, tmp, s)
        self._derivative(self._sv, self._kv[1], rotor_cmd, plant, wrench, None)
        mul(k2, self._half, tmp)
        add(x, tmp, s)
        self._derivative(self._sv, self._kv[2], rotor_cmd, plant, wrench, None)
        mul(k3, self._dt, tmp)
        add(x, tmp, s)
        self._derivative(self._sv, self._kv[3], rotor_cmd, plant, wrench, None)
        mul(k2, self._two, acc)                       # x + dt/6 (k1 + 2 k2 + 2 k3 + k4)
        add(k1, acc, acc)
        mul(k3, self._two, tmp)
        add(acc, tmp, acc)
        add(acc, k4, acc)
        mul(acc, self._sixth, acc)
        add(x, acc, x)
        return x


class _ReferenceRk4:
    """``dynamics.rk4_step`` itself on the full 16-component state (for validation)."""

    def __init__(self, x: np.ndarray, dt_s: float):
        self.x = x
        self._dt_s = dt_s
        self._full = np.zeros((dynamics.STATE_SIZE, x.shape[1]))

    def step(self, rotor_cmd, plant: _PlantArrays, wrench, cos_angles=None) -> np.ndarray:
        full = self._full
        full[list(FULL_ROWS)] = self.x        # horizontal states stay zero: they feed nothing back
        new = dynamics.rk4_step(full, tuple(rotor_cmd), plant.const, self._dt_s,
                                (0.0, 0.0, 0.0, 0.0) if wrench is None else tuple(wrench), xp=np)
        self.x[...] = new[list(FULL_ROWS)]
        return self.x


def _ground_contact(x) -> None:
    """``dynamics.apply_ground_contact_batch`` on the fused rows (in place)."""
    contact = (x[_Z] > 0.0) | ((x[_Z] == 0.0) & (x[_VZ] >= 0.0))
    if contact.any():
        for row in (_Z, _VZ, _PHI, _THETA, _DPHI, _DTHETA, _DPSI):
            x[row, contact] = 0.0


# ---------------------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------------------

@dataclass
class BatchResult:
    """Per-vehicle outcome of :func:`evaluate`.

    ``ise[axis]`` is the normalized ISE of eq. (15) of each vehicle, (N,): ``inf`` where the
    vehicle diverged, ``nan`` for an axis the scenario does not step (``axis_metrics``
    reports ``None`` there). ``responses`` (with ``record=True``) holds the truth responses
    per axis, (T, N), altitude up in m, angles in rad, sampled at ``time_s``; NaN after a
    vehicle diverged.
    """

    ise: dict[str, np.ndarray]
    diverged: np.ndarray
    diverged_at_s: np.ndarray
    seeds: np.ndarray
    gains: dict[str, np.ndarray]
    step_axes: tuple[str, ...]
    duration_s: float
    wall_time_s: float
    time_s: np.ndarray | None = None
    responses: dict[str, np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self.diverged)

    def total_ise(self, axes: Sequence[str] | None = None) -> np.ndarray:
        """Sum of the per-axis ISE over ``axes`` (default: every stepped axis), (N,)."""
        axes = self.step_axes if axes is None else axes
        return np.sum([self.ise[a] for a in axes], axis=0)

    @property
    def runs_per_second(self) -> float:
        return len(self) / self.wall_time_s if self.wall_time_s > 0 else math.inf


def default_gains(base_params: Mapping[str, float]) -> dict[str, np.ndarray]:
    """(Kp, Ki, Kd) per axis from param values."""
    return {axis: np.array([float(base_params[name]) for name in names])
            for axis, names in GAIN_PARAMS.items()}


def independent_seeds(base_seed: int, n: int) -> np.ndarray:
    """N distinct noise seeds derived from one (``SeedSequence(base).generate_state``)."""
    seeds = np.random.SeedSequence(int(base_seed)).generate_state(n, dtype=np.uint64)
    if len(np.unique(seeds)) != n:      # 64-bit collision: astronomically unlikely
        raise RuntimeError("seed collision; use another base seed")
    return seeds


def scored_axes(scenario: Scenario) -> tuple[str, ...]:
    """The axes :func:`evaluate` scores: those the first set-point steps (``axis_metrics``
    reports None for the others), checking the scenario's windows as it does."""
    _check_scenario(scenario)
    x0 = _initial_state(scenario, _PlantArrays(
        PlantConstants.from_params(NOMINAL.with_variation(scenario.plant[0].mass_scale)), 1))
    return _scored_axes(scenario, x0)


def _scored_axes(scenario: Scenario, x0: np.ndarray) -> tuple[str, ...]:
    steps, dt_s = scenario.step_count, scenario.dt_s
    time_s = np.arange(steps) * dt_s
    t_step, t_transient, t_end = flight_windows(scenario, float(time_s[-1]) + dt_s)
    flight = int(np.sum((time_s >= t_step) & (time_s < t_end)))
    transient = int(np.sum((time_s >= t_step) & (time_s < t_transient)))
    if flight < 2 or transient < 2:
        return ()
    step_size = _metric_reference(scenario) - x0[0:4, :1]
    return tuple(axis for axis in AXES if abs(step_size[_METRIC_ROW[axis], 0]) >= 1e-9)


_METRIC_ROW = {"altitude": 0, "roll": 1, "pitch": 2, "yaw": 3}   # rows of x[0:4]


def _metric_reference(scenario: Scenario) -> np.ndarray:
    """The first set-point in the rows of x[0:4] (down, roll, pitch, yaw), (4, 1)."""
    first = scenario.setpoints[0]
    return np.array([-first.altitude_m, first.roll_rad, first.pitch_rad, first.yaw_rad])[:, None]


def _initial_state(scenario: Scenario, plant: _PlantArrays) -> np.ndarray:
    """The simulator's initial state in the fused rows (hover rotor speeds if airborne)."""
    n = len(plant.m)
    x = np.zeros((12, n))
    if scenario.airborne:
        x[8:12] = np.sqrt(plant.m * plant.g / (4.0 * plant.b))
    x[_Z] = scenario.initial_position_ned_m[2]
    x[_PHI:_PSI + 1] = np.array(scenario.initial_euler_rad)[:, None]
    if scenario.ground:
        _ground_contact(x)
    return x


def _param_defaults() -> dict[str, float]:
    from params.schema import ParamSchema
    from params.store import ParamStore
    return dict(ParamStore(ParamSchema.load()).values())


def evaluate(scenario: Scenario, gains: Mapping[str, np.ndarray] | None = None,
             base_params: Mapping[str, float] | None = None,
             seeds: int | Sequence[int] | np.ndarray | None = None,
             plant: PlantVariation | None = None, *, airframe: QuadrotorParams = NOMINAL,
             record: bool = False, record_every: int = 1, integrator: str = "fused",
             workers: int = 1, executor=None) -> BatchResult:
    """Fly N vehicles through ``scenario`` and score each with the normalized ISE (eq. 15).

    Parameters
    ----------
    scenario : Scenario
        Attitude-mode set-points starting at t = 0, ``auto_arm`` (a scripted flight).
    gains : {axis: array (N, 3) or (3,)}
        (Kp, Ki, Kd) per vehicle for the axes ``roll``, ``pitch``, ``yaw``, ``altitude``;
        a missing axis flies ``base_params``' gains. Finite values.
    base_params : mapping, optional
        Param values for everything else (``ATT_TILT_MAX``, ``ALT_ACC_MAX``, default gains);
        default: the declared defaults as the param store holds them (float32-rounded).
    seeds : int or array (N,), optional
        Noise seed per vehicle (one int: all vehicles the same stream); default the
        scenario's seed. Vehicle i's noise is the simulator's for that seed.
    plant : PlantVariation, optional
        Per-vehicle mass/inertia/motor variation on top of the scenario's plant schedule.
    airframe : QuadrotorParams
        Nominal vehicle: the controller's model and the base of the plant.
    record : bool
        Also return the truth responses (T, N) per axis, every ``record_every`` steps.
    integrator : "fused" | "reference"
        Fused 12-state RK4 (default) or ``simlink.dynamics.rk4_step`` itself (same numbers).
    workers : int
        Split the vehicles over this many processes (results identical; 0 = all CPUs).

    Returns
    -------
    BatchResult
    """
    started = time.perf_counter()
    base = _param_defaults() if base_params is None else dict(base_params)
    gains = {} if gains is None else dict(gains)
    unknown = set(gains) - set(AXES)
    if unknown:
        raise ValueError(f"unknown axes {sorted(unknown)}; expected {AXES}")
    sizes = {np.atleast_2d(np.asarray(g)).shape[0] for g in gains.values()}
    seed_array = None if seeds is None or np.ndim(seeds) == 0 else np.asarray(seeds)
    if seed_array is not None:
        sizes.add(len(seed_array))
    if plant is not None:
        sizes.add(len(plant))
    sizes.discard(1)
    if len(sizes) > 1:
        raise ValueError(f"inconsistent batch sizes {sorted(sizes)}")
    n = sizes.pop() if sizes else 1
    full_gains = {}
    defaults = default_gains(base)
    for axis in AXES:
        g = np.atleast_2d(np.asarray(gains.get(axis, defaults[axis]), dtype=float))
        if g.shape[1] != 3:
            raise ValueError(f"gains[{axis!r}] must be (N, 3) = (Kp, Ki, Kd), got {g.shape}")
        if not np.all(np.isfinite(g)):
            raise ValueError(f"gains[{axis!r}] must be finite")
        full_gains[axis] = np.broadcast_to(g, (n, 3)).copy()
    if seeds is None:
        seed_vec = np.full(n, scenario.seed, dtype=np.uint64)
    elif seed_array is None:
        seed_vec = np.full(n, int(seeds), dtype=np.uint64)
    else:
        if np.any(seed_array < 0):
            raise ValueError("seeds must be non-negative")
        seed_vec = np.broadcast_to(seed_array.astype(np.uint64), (n,)).copy()
    if plant is not None and len(plant) == 1 and n > 1:
        plant = plant.take(np.zeros(n, dtype=int))
    if integrator not in ("fused", "reference"):
        raise ValueError(f"integrator must be 'fused' or 'reference', got {integrator!r}")
    _check_scenario(scenario)
    if record_every < 1:
        raise ValueError("record_every must be >= 1")
    record_bytes = 4 * (-(-scenario.step_count // record_every)) * n * 8 if record else 0
    if record_bytes > MAX_RECORD_BYTES:
        raise ValueError(f"record=True would need {record_bytes / 2**30:.1f} GiB "
                         f"(> {MAX_RECORD_BYTES / 2**30:.1f}); raise record_every")

    workers = (os.cpu_count() or 1) if workers == 0 else int(workers)
    if (workers > 1 or executor is not None) and n > 1:
        parts = np.array_split(np.arange(n), min(max(workers, 1), n))
        jobs = [(scenario, {a: full_gains[a][p] for a in AXES}, base, seed_vec[p],
                 None if plant is None else plant.take(p), airframe, record, record_every,
                 integrator) for p in parts]
        if executor is not None:        # a local pool or a Dask cluster (autopilot.tuning.executors)
            results = list(executor.map(_evaluate_job, jobs))
        else:
            with ProcessPoolExecutor(len(jobs)) as pool:
                results = list(pool.map(_evaluate_job, jobs))
        result = _concatenate(results)
    else:
        result = _simulate(scenario, full_gains, base, seed_vec, plant, airframe, record,
                           record_every, integrator)
    result.wall_time_s = time.perf_counter() - started
    return result


def _evaluate_job(job) -> BatchResult:
    return _simulate(*job)


def _concatenate(parts: list[BatchResult]) -> BatchResult:
    first = parts[0]
    return BatchResult(
        ise={a: np.concatenate([p.ise[a] for p in parts]) for a in AXES},
        diverged=np.concatenate([p.diverged for p in parts]),
        diverged_at_s=np.concatenate([p.diverged_at_s for p in parts]),
        seeds=np.concatenate([p.seeds for p in parts]),
        gains={a: np.concatenate([p.gains[a] for p in parts]) for a in AXES},
        step_axes=first.step_axes, duration_s=first.duration_s, wall_time_s=0.0,
        time_s=first.time_s,
        responses=None if first.responses is None else
        {a: np.concatenate([p.responses[a] for p in parts], axis=1) for a in AXES})


def _check_scenario(scenario: Scenario) -> None:
    if not scenario.setpoints or scenario.setpoints[0].t_s > 0.0:
        raise ValueError(f"{scenario.name}: batch evaluation needs a set-point at t = 0")
    if any(sp.mode != "attitude" for sp in scenario.setpoints):
        raise ValueError(f"{scenario.name}: batch evaluation flies attitude mode only")
    if not scenario.auto_arm:
        raise ValueError(f"{scenario.name}: batch evaluation flies scripted (auto_arm) flights")


def _plant_phases(scenario: Scenario, airframe: QuadrotorParams, plant: PlantVariation | None,
                  n: int) -> dict[int, _PlantArrays]:
    """{first step: constants} of every phase of the plant schedule, switched where the
    simulator switches: at the first step k with ``plant_at(k·dt)`` a new change."""
    arrays: dict[int, _PlantArrays] = {}
    by_change: dict[int, _PlantArrays] = {}
    previous = None
    for k in range(scenario.step_count):
        change = scenario.plant_at(k * scenario.dt_s)
        if change is previous:
            continue
        previous = change
        if id(change) not in by_change:
            if plant is None:
                const = PlantConstants.from_params(airframe.with_variation(
                    change.mass_scale, change.inertia_scale, change.motor_efficiency))
            else:
                const = PlantConstants.stack([airframe.with_variation(
                    change.mass_scale * plant.mass_scale[i],
                    change.inertia_scale * plant.inertia_scale[i],
                    tuple(np.asarray(change.motor_efficiency) * plant.motor_efficiency[i]))
                    for i in range(n)])
            by_change[id(change)] = _PlantArrays(const, n)
        arrays[k] = by_change[id(change)]
    return arrays


class _NoiseSource:
    """Per-vehicle simulator noise, drawn ``chunk_steps`` at a time (the same samples as the
    simulator's 4096-step blocks: PCG64's normal stream does not depend on the chunking).
    Vehicles sharing a seed share one generator."""

    def __init__(self, seeds: np.ndarray, scale: np.ndarray, steps: int):
        unique, inverse = np.unique(seeds, return_inverse=True)
        self._rngs = [np.random.Generator(np.random.PCG64(int(s))) for s in unique]
        self._inverse = inverse.reshape(-1)
        self._scale = scale
        self._steps = steps
        per_step = NOISE_CHANNELS * len(unique) + len(_NOISE_USED) * len(seeds)
        self.chunk_steps = int(np.clip(NOISE_CHUNK_SAMPLES // per_step, 64,
                                       NOISE_CHUNK_MAX_STEPS))

    def chunk(self, start: int) -> np.ndarray:
        """(chunk, 8, N) noise of steps [start, start + chunk), used channels only."""
        count = min(self.chunk_steps, self._steps - start)
        raw = np.stack([rng.standard_normal((count, NOISE_CHANNELS)) for rng in self._rngs])
        raw = raw * self._scale                                   # as the simulator: block·σ
        used = raw[:, :, _NOISE_USED].transpose(1, 2, 0)          # (chunk, 8, U)
        # materialized per vehicle: same-shape operands are numpy's fastest path
        return np.ascontiguousarray(used[:, :, self._inverse])


def _simulate(scenario: Scenario, gains: dict[str, np.ndarray], base: Mapping[str, float],
              seeds: np.ndarray, plant: PlantVariation | None, airframe: QuadrotorParams,
              record: bool, record_every: int, integrator: str) -> BatchResult:
    started = time.perf_counter()
    n = len(seeds)
    steps = scenario.step_count
    dt_s = scenario.dt_s
    dt_loop_s = min(max(scenario.dt_us * 1e-6, DT_MIN_S), DT_MAX_S)   # flight stack's dt

    # --- plant schedule, disturbances, initial state (as simlink.simulator.Simulator) -----
    phase_steps = _plant_phases(scenario, airframe, plant, n)
    plant_now = phase_steps[0]
    wrench_by_step = {}
    for k in range(steps):
        w = scenario.wrench_at(k * dt_s)
        if any(w):
            wrench_by_step[k] = np.array(w, dtype=float)
    x = _initial_state(scenario, plant_now)
    x0 = x.copy()
    plant_step = (_FusedRk4 if integrator == "fused" else _ReferenceRk4)(x, dt_s)

    # --- controller (autopilot.core.control.FlightController, attitude mode) ----------------------
    t_max = airframe.rotor_thrust_max_n
    rp_torque_max = airframe.arm_length_m * t_max
    yaw_torque_max = 2.0 * airframe.drag_coeff_nm_s2 / airframe.thrust_coeff_n_s2 * t_max
    tilt_max = math.radians(float(base[ATT_TILT_MAX]))
    order = ("altitude", "roll", "pitch", "yaw")             # PID rows
    pid = BatchPid(np.stack([gains[a][:, 0] for a in order]),
                   np.stack([gains[a][:, 1] for a in order]),
                   np.stack([gains[a][:, 2] for a in order]),
                   np.array([float(base[ALT_ACC_MAX]), rp_torque_max, rp_torque_max,
                             yaw_torque_max])[:, None])
    mixer = BatchMixer(airframe, (n,))
    mass_kg, gravity = _full(airframe.mass_kg, (n,)), _full(airframe.gravity_m_s2, (n,))
    min_tilt_cos = _full(MIN_TILT_COSINE, (n,))
    limit = np.zeros((4, n), dtype=bool)                       # mixer flags of the last cycle

    def controller_setpoint(sp):
        return _full(np.array([-sp.altitude_m, max(-tilt_max, min(tilt_max, sp.roll_rad)),
                               max(-tilt_max, min(tilt_max, sp.pitch_rad)),
                               sp.yaw_rad])[:, None], (4, n))
    setpoint_steps = {}                 # the commander reads the schedule at time_usec
    previous = None
    for k in range(steps):
        sp = scenario.setpoint_at(k * scenario.dt_us * 1e-6)
        if sp is not previous:
            setpoint_steps[k] = (sp, controller_setpoint(sp))
            previous = sp

    # --- metrics window and weights (autopilot.tuning.report.axis_metrics) -------------------
    time_s = np.arange(steps) * dt_s
    t_step, _, t_end = flight_windows(scenario, float(time_s[-1]) + dt_s)
    window = np.nonzero((time_s >= t_step) & (time_s < t_end))[0]
    reference = _metric_reference(scenario)                     # rows as x[0:4]
    step_size = reference - x0[0:4]                             # (4, N): truth at the step
    step_axes = _scored_axes(scenario, x0)
    weights = np.zeros(steps)
    duration = 0.0
    if step_axes:
        t_rel = time_s[window] - t_step
        panel = np.diff(t_rel)
        weights[window[:-1]] += 0.5 * panel                   # trapezoid rule
        weights[window[1:]] += 0.5 * panel
        duration = float(t_rel[-1] - t_rel[0])
    ise_sum = np.zeros((4, n))
    weight_list = weights.tolist()

    rec_index = np.arange(0, steps, record_every) if record else None
    responses = None
    if record:
        responses = np.empty((len(rec_index), 4, n))

    noise_scale = np.array([scenario.noise.position_m] * 3 + [scenario.noise.attitude_rad] * 3
                           + [scenario.noise.velocity_m_s] * 3 + [scenario.noise.rate_rad_s] * 3
                           + [scenario.noise.accel_m_s2] * 3)
    noise = _NoiseSource(seeds, noise_scale, steps)
    noise_block = None
    chunk_steps = noise.chunk_steps
    diverged = np.zeros(n, dtype=bool)
    diverged_at = np.full(n, np.nan)
    check_ref = np.zeros((4, 1))
    check_lim = np.array([DIVERGED_ALTITUDE_M] + [DIVERGED_ANGLE_RAD] * 3)[:, None]
    sp_ctrl = None

    # buffers and views of the per-step arithmetic (allocated once; see _FusedRk4)
    mul, add, sub, div = np.multiply, np.add, np.subtract, np.divide
    sin, cos = np.sin, np.cos
    x_meas, x_angles, x_vz = x[0:4], x[1:3], x[_VZ]
    dphi, dtheta, dpsi = x[_DPHI], x[_DTHETA], x[_DPSI]
    sin_t, cos_t, sin_m, cos_m = (np.empty((2, n)) for _ in range(4))
    sin_t0, sin_t1, cos_t0, cos_t1 = sin_t[0], sin_t[1], cos_t[0], cos_t[1]
    sin_m0, sin_m1, cos_m0, cos_m1 = sin_m[0], sin_m[1], cos_m[0], cos_m[1]
    gyro = np.empty((3, n))
    gyro_p, gyro_q, gyro_r = gyro
    measured = np.empty((4, n))                                # down, roll, pitch, yaw
    measured_angles = measured[1:3]
    rates = np.empty((4, n))
    rate_vz, rate_roll, rate_pitch, rate_yaw = rates
    error = np.empty((4, n))
    yaw_error = error[3]
    wrap_mask = np.empty(n, dtype=bool)
    q_sphi_r_cphi, tmp, tilt_cos, thrust_n = (np.empty(n) for _ in range(4))
    rotor_cmd = np.empty((4, n))
    ise_tmp = np.empty((4, n))
    limit_thrust, limit_roll_pitch, limit_yaw = limit[0], limit[1:3], limit[3]
    ground = scenario.ground

    with np.errstate(all="ignore"):
        for k in range(steps):
            if k % chunk_steps == 0:
                noise_block = noise.chunk(k)
            nz = noise_block[k % chunk_steps]
            if k in setpoint_steps:
                sp, sp_ctrl = setpoint_steps[k]
                check_ref = np.array([-sp.altitude_m, 0.0, 0.0, sp.yaw_rad])[:, None]
            if k in phase_steps:
                plant_now = phase_steps[k]
            # metrics on the truth at t_k (the simulator records the state before the step)
            w_k = weight_list[k]
            if w_k:
                sub(reference, x_meas, ise_tmp)
                mul(ise_tmp, ise_tmp, ise_tmp)
                mul(ise_tmp, w_k, ise_tmp)
                add(ise_sum, ise_tmp, ise_sum)
            if record and k % record_every == 0:
                responses[k // record_every] = x_meas

            # -- sensors (simulator.measure) and estimator (estimator.estimate_from_hil):
            # angles, down, vd = truth + noise; gyro = truth body rates (euler_rates_to_body_rates)
            # + noise, back to Euler rates with the measured angles (body_rates_to_euler_rates)
            sin(x_angles, sin_t)
            cos(x_angles, cos_t)
            mul(sin_t1, dpsi, tmp)
            sub(dphi, tmp, gyro_p)                     # p = φ̇ − sθ ψ̇
            mul(cos_t0, dtheta, gyro_q)
            mul(sin_t0, cos_t1, tmp)
            mul(tmp, dpsi, tmp)
            add(gyro_q, tmp, gyro_q)                   # q = cφ θ̇ + sφ cθ ψ̇
            np.negative(sin_t0, gyro_r)
            mul(gyro_r, dtheta, gyro_r)
            mul(cos_t0, cos_t1, tmp)
            mul(tmp, dpsi, tmp)
            add(gyro_r, tmp, gyro_r)                   # r = −sφ θ̇ + cφ cθ ψ̇
            add(gyro, nz[5:8], gyro)
            add(x_meas, nz[0:4], measured)
            sin(measured_angles, sin_m)
            cos(measured_angles, cos_m)
            mul(gyro_q, sin_m0, q_sphi_r_cphi)
            mul(gyro_r, cos_m0, tmp)
            add(q_sphi_r_cphi, tmp, q_sphi_r_cphi)
            add(x_vz, nz[4], rate_vz)
            div(sin_m1, cos_m1, tmp)
            mul(q_sphi_r_cphi, tmp, tmp)
            add(gyro_p, tmp, rate_roll)
            mul(gyro_q, cos_m0, rate_pitch)
            mul(gyro_r, sin_m0, tmp)
            sub(rate_pitch, tmp, rate_pitch)
            div(q_sphi_r_cphi, cos_m1, rate_yaw)

            # -- the cascade: altitude (down frame), roll, pitch, yaw (wrapped error)
            sub(sp_ctrl, measured, error)
            _wrap_pi_inplace(yaw_error, wrap_mask)
            out = pid.update(measured, sp_ctrl, dt_s if k == 0 else dt_loop_s, rates, limit,
                             error)
            mul(cos_m0, cos_m1, tilt_cos)
            np.maximum(tilt_cos, min_tilt_cos, out=tilt_cos)
            sub(gravity, out[0], thrust_n)             # g + a_up (a_up = −a_down)
            mul(mass_kg, thrust_n, thrust_n)
            div(thrust_n, tilt_cos, thrust_n)          # gravity feed-forward, tilt compensation
            motors = mixer.mix(thrust_n, out[1:3], out[3])
            np.logical_or(mixer.thrust_limited_high, mixer.thrust_limited_low, limit_thrust)
            limit_roll_pitch[...] = mixer.roll_pitch_limited
            limit_yaw[...] = mixer.yaw_limited

            # -- physics over [t_k, t_k+1] (dynamics.rotor_speed_command, then rk4_step)
            mul(plant_now.efficiency, motors, rotor_cmd)
            np.sqrt(rotor_cmd, rotor_cmd)
            mul(plant_now.omega_max, rotor_cmd, rotor_cmd)
            plant_step.step(rotor_cmd, plant_now, wrench_by_step.get(k), cos_t)
            if ground:
                _ground_contact(x)

            if k % DIVERGENCE_CHECK_STEPS == DIVERGENCE_CHECK_STEPS - 1 or k == steps - 1:
                ok = np.all(np.abs(x_meas - check_ref) <= check_lim, axis=0)
                bad = ~ok & ~diverged
                if bad.any():
                    diverged |= bad
                    diverged_at[bad] = (k + 1) * dt_s
                    x[:, bad] = x0[:, bad]                  # park it: no NaN, no overflow
                    pid.integrator[:, bad] = 0.0
                    limit[:, bad] = False

    ise = {}
    for axis in AXES:
        row = _METRIC_ROW[axis]
        if axis not in step_axes:
            ise[axis] = np.full(n, np.nan)
            continue
        value = ise_sum[row] / (step_size[row] ** 2) / duration      # eq. (15)
        value[diverged] = np.inf
        ise[axis] = value
    result_responses = None
    if record:
        result_responses = {}
        dead = diverged_at[None, :] <= time_s[rec_index][:, None]
        for axis in AXES:
            r = responses[:, _METRIC_ROW[axis], :]
            r = -r if axis == "altitude" else r.copy()
            r[dead] = np.nan
            result_responses[axis] = r
    return BatchResult(ise=ise, diverged=diverged, diverged_at_s=diverged_at, seeds=seeds,
                       gains=gains, step_axes=step_axes, duration_s=steps * dt_s,
                       wall_time_s=time.perf_counter() - started,
                       time_s=time_s[rec_index] if record else None,
                       responses=result_responses)
