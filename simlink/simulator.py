"""One simulated vehicle: physics, sensors, disturbances and the flight record. No I/O.

The sim-link server (:mod:`simlink.server`) wraps this in UDP; the in-process runner uses it
directly. Everything here is a function of the scenario and its seed, so the same inputs
give a bit-identical trajectory.
"""

from __future__ import annotations

import hashlib
import math
from array import array
from typing import NamedTuple

import numpy as np

from simlink import dynamics
from simlink.contract import frames, geodesy
from simlink.contract.airframe import NOMINAL, QuadrotorParams
from simlink.contract.geodesy import Home, ned_to_geodetic_e7
from simlink.contract.scenario import PlantChange, Scenario
from simlink.contract.wire import HilSensor, HilStateQuaternion
from simlink.dynamics import PlantConstants

GRAVITY_STD_M_S2 = 9.80665             # MAVLink's "mG" unit uses standard gravity
EARTH_FIELD_NED_GAUSS = (0.21, 0.015, 0.43)  # roughly Zurich, for the magnetometer
HIL_SENSOR_ALL_FIELDS = 0x1FFF        # acc, gyro, mag (3 each), abs/diff pressure, p-alt, temp
MG_PER_M_S2 = 1000.0 / GRAVITY_STD_M_S2
NOISE_BLOCK_STEPS = 32
NOISE_CHANNELS = 15                   # pos 3, euler 3, vel 3, gyro 3, accel 3

RECORD_COLUMNS = (["t_s"]
                  + ["north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s",
                     "roll_rad", "pitch_rad", "yaw_rad",
                     "roll_rate_rad_s", "pitch_rate_rad_s", "yaw_rate_rad_s",
                     "rotor1_rad_s", "rotor2_rad_s", "rotor3_rad_s", "rotor4_rad_s"]
                  + ["motor1", "motor2", "motor3", "motor4", "armed"]
                  + ["dist_thrust_n", "dist_roll_nm", "dist_pitch_nm", "dist_yaw_nm"])


def plant_constants(airframe: QuadrotorParams, change: PlantChange) -> PlantConstants:
    return PlantConstants.from_params(airframe.with_variation(
        change.mass_scale, change.inertia_scale, change.motor_efficiency))


def _int16(value: float) -> int:
    """``value`` rounded and clamped to int16 (the HIL message fields)."""
    if value != value:  # NaN: cannot happen for a finite state, but never crash the encoder
        return 0
    r = round(value)
    return -32768 if r < -32768 else (32767 if r > 32767 else r)


class SensorSample(NamedTuple):
    """One sensor reading in plain floats (SI units, NED/FRD), before the MAVLink field types:
    what :meth:`Simulator.sample` measures and :func:`quantize` puts on the wire."""

    time_usec: int
    roll_rad: float            # attitude: truth + noise
    pitch_rad: float
    yaw_rad: float
    p_rad_s: float             # gyro: true body rates + noise
    q_rad_s: float
    r_rad_s: float
    north_m: float             # position: truth + noise
    east_m: float
    down_m: float
    vn_m_s: float              # velocity: truth + noise
    ve_m_s: float
    vd_m_s: float
    ax_m_s2: float             # specific force, FRD, + noise
    ay_m_s2: float
    az_m_s2: float
    mx_gauss: float            # magnetometer (noise-free)
    my_gauss: float
    mz_gauss: float
    alt_amsl_m: float          # barometer: true altitude AMSL and its pressure
    pressure_hpa: float


def quantize(sample: SensorSample, home: Home) -> tuple[HilStateQuaternion, HilSensor]:
    """The MAVLink step of the sensor model: ``sample`` in HIL_STATE_QUATERNION's and
    HIL_SENSOR's field types. Attitude as a quaternion, position in degE7 / mm (int32),
    velocity in cm/s and acceleration in mG (int16, rounded half to even and clamped); the
    float fields stay Python floats here and become float32 when the wire encodes them
    (:mod:`simlink.contract.wire`), which :func:`quantize_batch` reproduces for the batch."""
    (t, roll, pitch, yaw, p, q, r, north, east, down, vn, ve, vd, fx, fy, fz, mx, my, mz,
     alt_amsl, pressure_hpa) = sample
    lat_e7, lon_e7, alt_mm = ned_to_geodetic_e7(north, east, down, home)
    hsq = HilStateQuaternion(
        t, frames.euler_to_quaternion(roll, pitch, yaw), p, q, r, lat_e7, lon_e7, alt_mm,
        _int16(vn * 100.0), _int16(ve * 100.0), _int16(vd * 100.0), 0, 0,
        _int16(fx * MG_PER_M_S2), _int16(fy * MG_PER_M_S2), _int16(fz * MG_PER_M_S2))
    sensor = HilSensor(t, fx, fy, fz, p, q, r, mx, my, mz, pressure_hpa, 0.0, alt_amsl,
                       15.0 - 0.0065 * alt_amsl, HIL_SENSOR_ALL_FIELDS, 0)
    return hsq, sensor


class Simulator:
    """Physics and sensors of one vehicle stepping at the scenario's ``dt_s``."""

    def __init__(self, scenario: Scenario, airframe: QuadrotorParams = NOMINAL,
                 home: Home = Home(), record_steps: int | None = None):
        self.scenario = scenario
        self.airframe = airframe
        self.home = home
        self.dt_s = scenario.dt_s
        self.dt_us = scenario.dt_us
        self._plant_index = -1
        self.const = plant_constants(airframe, scenario.plant[0])
        self._rk4 = dynamics.ScalarRk4(self.const)
        self.step_index = 0
        self.state = dynamics.hover_state(0.0, self.const if scenario.airborne else None)
        self.state[0:3] = list(scenario.initial_position_ned_m)
        self.state[6:9] = list(scenario.initial_euler_rad)
        self.in_contact = False
        if scenario.ground:
            self.in_contact = dynamics.apply_ground_contact(self.state)
        self._rng = np.random.Generator(np.random.PCG64(scenario.seed))
        self._noise_block: list[list[float]] = []   # rows of floats: no per-step conversion
        self._noise_row = 0
        self._noise_scale = np.array(
            [scenario.noise.position_m] * 3 + [scenario.noise.attitude_rad] * 3
            + [scenario.noise.velocity_m_s] * 3 + [scenario.noise.rate_rad_s] * 3
            + [scenario.noise.accel_m_s2] * 3)
        # the record grows row by row in a flat float64 array (an append is far cheaper
        # than a numpy row assignment), up to its capacity
        self._record_capacity = scenario.step_count if record_steps is None else record_steps
        self._record = array("d")
        self._record_len = 0
        self._pending_row = None     # (t_s, state, motors, armed, wrench) not yet in _record
        self._prepared = None        # (step index, wrench, RK4 first stage) from prepare_step
        self._last_wrench = (0.0, 0.0, 0.0, 0.0)

    # -- time ------------------------------------------------------------------------
    @property
    def time_usec(self) -> int:
        return self.step_index * self.dt_us

    @property
    def time_s(self) -> float:
        return self.step_index * self.dt_s

    # -- sensors ---------------------------------------------------------------------
    def _refill_noise(self) -> None:
        # small blocks, so that a refill fits in the wait for the autopilot's answer; the
        # stream does not depend on the block size (the generator fills row after row)
        self._noise_block = (self._rng.standard_normal((NOISE_BLOCK_STEPS, NOISE_CHANNELS))
                             * self._noise_scale).tolist()
        self._noise_row = 0

    def _noise(self) -> list[float]:
        if self._noise_row >= len(self._noise_block):
            self._refill_noise()
        row = self._noise_block[self._noise_row]
        self._noise_row += 1
        return row

    def measure(self) -> tuple[HilStateQuaternion, HilSensor]:
        """Measured state at the current time as the two HIL messages: :meth:`sample`, then
        :func:`quantize` (the MAVLink field types)."""
        return quantize(self._sample(), self.home)

    def sample(self) -> SensorSample:
        """Measured state at the current time in plain floats: truth plus the seeded noise
        model (§4), before any MAVLink field type. Draws one noise row."""
        return SensorSample._make(self._sample())

    def true_imu(self) -> tuple[float, float, float, float, float, float]:
        """The true specific force (m/s², FRD) and body rates (rad/s, FRD) at the current time,
        what :meth:`sample` measures before its noise (the same model: thrust, plus the thrust
        disturbance, along −z; the ground's reaction when resting on it). For the sensor models
        of :mod:`simlink.sensors`; draws no noise."""
        s = self.state
        phi, theta = s[6], s[7]
        sphi, cphi = math.sin(phi), math.cos(phi)
        sth, cth = math.sin(theta), math.cos(theta)
        if self.in_contact:
            g = self.const.g
            fx, fy, fz = sth * g, -sphi * cth * g, -cphi * cth * g
        else:
            thrust = self.const.b * (s[12] ** 2 + s[13] ** 2 + s[14] ** 2 + s[15] ** 2) + self._last_wrench[0]
            fx, fy, fz = 0.0, 0.0, -thrust / self.const.m
        # frames.euler_rates_to_body_rates, with the trig above
        dphi, dtheta, dpsi = s[9], s[10], s[11]
        return (fx, fy, fz, dphi - sth * dpsi, cphi * dtheta + sphi * cth * dpsi,
                -sphi * dtheta + cphi * cth * dpsi)

    def _sample(self, _sin=math.sin, _cos=math.cos) -> tuple:
        """:meth:`sample` as a plain tuple (the per-step path: no NamedTuple to build)."""
        s = self.state
        n = self._noise()
        # the true attitude's sines and cosines, shared by the body rates and both rotations
        phi, theta, psi = s[6], s[7], s[8]
        sphi, cphi = _sin(phi), _cos(phi)
        sth, cth = _sin(theta), _cos(theta)
        spsi, cpsi = _sin(psi), _cos(psi)
        dphi, dtheta, dpsi = s[9], s[10], s[11]
        # R^T v for the true attitude (ZYX Euler), the expressions of the rotation matrix's
        # rows written out so that a zero component keeps its sign
        r00, r01 = cth * cpsi, cth * spsi
        r10 = sphi * sth * cpsi - cphi * spsi
        r11 = sphi * sth * spsi + cphi * cpsi
        r12 = sphi * cth
        r20 = cphi * sth * cpsi + sphi * spsi
        r21 = cphi * sth * spsi - sphi * cpsi
        r22 = cphi * cth
        # specific force in FRD: thrust (+ disturbance) along -z body; the ground's reaction
        # when resting on it
        if self.in_contact:
            up = -self.const.g
            fx = r00 * 0.0 + r01 * 0.0 - sth * up
            fy = r10 * 0.0 + r11 * 0.0 + r12 * up
            fz = r20 * 0.0 + r21 * 0.0 + r22 * up
        else:
            b = self.const.b
            thrust = b * (s[12] ** 2 + s[13] ** 2 + s[14] ** 2 + s[15] ** 2) + self._last_wrench[0]
            fx, fy, fz = 0.0, 0.0, -thrust / self.const.m
        en, ee, ed = EARTH_FIELD_NED_GAUSS
        alt_amsl = self.home.altitude_amsl_m - s[2]
        return (
            self.step_index * self.dt_us,
            s[6] + n[3], s[7] + n[4], s[8] + n[5],
            # frames.euler_rates_to_body_rates, with the trig above
            dphi - sth * dpsi + n[9], cphi * dtheta + sphi * cth * dpsi + n[10],
            -sphi * dtheta + cphi * cth * dpsi + n[11],
            s[0] + n[0], s[1] + n[1], s[2] + n[2], s[3] + n[6], s[4] + n[7], s[5] + n[8],
            fx + n[12], fy + n[13], fz + n[14],
            r00 * en + r01 * ee - sth * ed, r10 * en + r11 * ee + r12 * ed,
            r20 * en + r21 * ee + r22 * ed,
            alt_amsl, 1013.25 * (1.0 - 2.25577e-5 * alt_amsl) ** 5.25588)

    # -- physics ---------------------------------------------------------------------
    def _plant_for(self, t_s: float) -> None:
        """Switch the plant constants at a scheduled vehicle change."""
        scenario = self.scenario
        if len(scenario.plant) > 1:        # vehicle changes mid-flight
            change = scenario.plant_at(t_s)
            if change is not scenario.plant[self._plant_index]:
                self._plant_index = scenario.plant.index(change)
                self.const = plant_constants(self.airframe, change)
                self._rk4 = dynamics.ScalarRk4(self.const)

    def prepare_step(self) -> None:
        """The part of the next :meth:`step` that does not need the motor commands: the
        plant and disturbances at t_k and RK4's first-stage accelerations. The sim-link
        server calls this while the autopilot computes the commands; :meth:`step` uses it
        (or does it itself), with the same results either way."""
        t_s = self.step_index * self.dt_s
        self._plant_for(t_s)
        wrench = self.scenario.wrench_at(t_s)
        self._prepared = (self.step_index, wrench, self._rk4.first_stage(self.state, self.dt_s, wrench))

    def step(self, motors: tuple[float, float, float, float], armed: bool) -> None:
        """Hold ``motors`` (normalized, [0, 1]) over [t_k, t_k + dt] and advance to t_k+1."""
        t_s = self.step_index * self.dt_s
        prepared = self._prepared
        if prepared is not None and prepared[0] == self.step_index:
            _, wrench, first_stage = prepared
        else:
            self._plant_for(t_s)
            wrench = self.scenario.wrench_at(t_s)
            first_stage = None
        self._prepared = None
        if not armed:
            motors = (0.0, 0.0, 0.0, 0.0)
        else:
            # a NaN command (never sent by a sane autopilot) reads as motor off
            m1, m2, m3, m4 = motors
            motors = (0.0 if m1 != m1 else m1, 0.0 if m2 != m2 else m2,
                      0.0 if m3 != m3 else m3, 0.0 if m4 != m4 else m4)
        self._last_wrench = wrench
        if self._pending_row is not None:
            self.commit_record()
        self._pending_row = (t_s, self.state, motors, float(armed), wrench)
        rk4 = self._rk4
        self.state = rk4.step(self.state, rk4.rotor_command(motors), self.dt_s, wrench,
                              first_stage)
        if self.scenario.ground:
            self.in_contact = dynamics.apply_ground_contact(self.state)
        self.step_index += 1

    def background(self) -> None:
        """Everything of the next step that can run before the autopilot answers (the
        sim-link server calls this right after sending a frame): the last record row, a
        new noise block when this one is used up, and :meth:`prepare_step`."""
        self.commit_record()
        if self._noise_row >= len(self._noise_block):
            self._refill_noise()
        self.prepare_step()

    # -- record ----------------------------------------------------------------------
    def commit_record(self) -> None:
        """Append the last step's row to the record (the sim-link server calls this while
        the autopilot computes, off the lockstep's critical path; otherwise the next step
        or reading the record does it)."""
        row = self._pending_row
        if row is None:
            return
        self._pending_row = None
        if self._record_len < self._record_capacity:
            t_s, state, motors, armed, wrench = row
            record = self._record
            record.append(t_s)
            record.extend(state)       # the list that was the state: rk4 returns a new one
            record.extend(motors)
            record.append(armed)
            record.extend(wrench)
            self._record_len += 1

    @property
    def record(self) -> np.ndarray:
        """(steps, len(RECORD_COLUMNS)) truth trajectory: state at t_k and inputs over the step."""
        self.commit_record()
        return np.frombuffer(self._record, dtype=np.float64).reshape(
            self._record_len, len(RECORD_COLUMNS)).copy()

    def flight_sha256(self) -> str:
        return trajectory_sha256(self.record)


def _reference_clamp_int(value: float, lo: int, hi: int) -> int:
    """The reference integer clamp (NaN reads as 0) of :func:`_int16`."""
    if value != value:
        return 0
    return int(max(lo, min(hi, round(value))))


def reference_measure(sim: Simulator) -> tuple[HilStateQuaternion, HilSensor]:
    """:meth:`Simulator.measure` as first written, on the generic helpers (:mod:`simlink.contract.frames`,
    the plain geodesy, a plain integer clamp): the reference the fast path is tested against.
    Draws the simulator's next noise row, as ``measure`` does."""
    def rotate_ned_to_body(vn, ve, vd):
        phi, theta, psi = sim.state[6], sim.state[7], sim.state[8]
        sphi, cphi = math.sin(phi), math.cos(phi)
        sth, cth = math.sin(theta), math.cos(theta)
        spsi, cpsi = math.sin(psi), math.cos(psi)
        x = cth * cpsi * vn + cth * spsi * ve - sth * vd
        y = ((sphi * sth * cpsi - cphi * spsi) * vn + (sphi * sth * spsi + cphi * cpsi) * ve
             + sphi * cth * vd)
        z = ((cphi * sth * cpsi + sphi * spsi) * vn + (cphi * sth * spsi - sphi * cpsi) * ve
             + cphi * cth * vd)
        return x, y, z

    s = sim.state
    n = sim._noise()
    roll, pitch, yaw = s[6] + n[3], s[7] + n[4], s[8] + n[5]
    quat = frames.euler_to_quaternion(roll, pitch, yaw)
    p, q, r = frames.euler_rates_to_body_rates(s[6], s[7], s[9], s[10], s[11])
    p, q, r = p + n[9], q + n[10], r + n[11]
    lat_e7, lon_e7, alt_mm = geodesy.reference_ned_to_geodetic_e7(s[0] + n[0], s[1] + n[1], s[2] + n[2],
                                                          sim.home)
    if sim.in_contact:
        fx, fy, fz = rotate_ned_to_body(0.0, 0.0, -sim.const.g)
    else:
        thrust = (sim.const.b * (s[12] ** 2 + s[13] ** 2 + s[14] ** 2 + s[15] ** 2)
                  + sim._last_wrench[0])
        fx, fy, fz = 0.0, 0.0, -thrust / sim.const.m
    fx, fy, fz = fx + n[12], fy + n[13], fz + n[14]
    mx, my, mz = rotate_ned_to_body(*EARTH_FIELD_NED_GAUSS)
    alt_amsl = sim.home.altitude_amsl_m - s[2]
    pressure_hpa = 1013.25 * (1.0 - 2.25577e-5 * alt_amsl) ** 5.25588
    mg = 1000.0 / GRAVITY_STD_M_S2
    t = sim.time_usec
    hsq = HilStateQuaternion(
        t, quat, p, q, r, lat_e7, lon_e7, alt_mm,
        _reference_clamp_int((s[3] + n[6]) * 100.0, -32768, 32767),
        _reference_clamp_int((s[4] + n[7]) * 100.0, -32768, 32767),
        _reference_clamp_int((s[5] + n[8]) * 100.0, -32768, 32767),
        0, 0,
        _reference_clamp_int(fx * mg, -32768, 32767), _reference_clamp_int(fy * mg, -32768, 32767),
        _reference_clamp_int(fz * mg, -32768, 32767))
    sensor = HilSensor(t, fx, fy, fz, p, q, r, mx, my, mz, pressure_hpa, 0.0, alt_amsl,
                       15.0 - 0.0065 * alt_amsl, HIL_SENSOR_ALL_FIELDS, 0)
    return hsq, sensor


def trajectory_sha256(record: np.ndarray) -> str:
    """Hash of the recorded trajectory (float64, C order): equal iff bit-identical."""
    return hashlib.sha256(np.ascontiguousarray(record, dtype=np.float64).tobytes()).hexdigest()


# ---------------------------------------------------------------------------------------
# the batch twins (autopilot.tuning.batch_eval): the channels the attitude-mode loop uses
# ---------------------------------------------------------------------------------------

#: noise channels (of NOISE_CHANNELS) :class:`BatchSensors` uses, in its order:
#: down, roll, pitch, yaw | vd | p, q, r
BATCH_NOISE_CHANNELS = (2, 3, 4, 5, 8, 9, 10, 11)


class BatchSensors:
    """:meth:`Simulator.sample` on the fused state ``x`` (12, N; :data:`simlink.dynamics.FUSED_ROWS`)
    of N vehicles, for the channels the attitude-mode loop reads: down, roll, pitch, yaw, vd
    and the gyro. Same expressions in the same order (bit-identical per column, tested). The
    outputs are buffers on this object (``measured``: down, roll, pitch, yaw; ``vd``; ``gyro``:
    p, q, r), overwritten by the next :meth:`sample`; ``vd`` may be given (a row of the
    caller's rate array)."""

    def __init__(self, x: np.ndarray, vd: np.ndarray | None = None):
        n = x.shape[1]
        self.sin_true, self.cos_true = np.empty((2, n)), np.empty((2, n))
        self.measured = np.empty((4, n))
        self.vd = np.empty(n) if vd is None else vd
        self.gyro = np.empty((3, n))
        self._tmp = np.empty(n)
        # views used every step (numpy's per-call cost dominates at small N)
        self._x_meas, self._x_angles, self._x_vd = x[0:4], x[1:3], x[4]
        self._dphi, self._dtheta, self._dpsi = x[5], x[6], x[7]
        self._s0, self._s1 = self.sin_true
        self._c0, self._c1 = self.cos_true
        self._p, self._q, self._r = self.gyro

    def sample(self, noise: np.ndarray) -> None:
        """Measure the state with ``noise`` (8, N) in :data:`BATCH_NOISE_CHANNELS`' order."""
        mul, add, sub = np.multiply, np.add, np.subtract
        s0, s1, c0, c1, tmp = self._s0, self._s1, self._c0, self._c1, self._tmp
        dphi, dtheta, dpsi = self._dphi, self._dtheta, self._dpsi
        p, q, r = self._p, self._q, self._r
        np.sin(self._x_angles, self.sin_true)
        np.cos(self._x_angles, self.cos_true)
        mul(s1, dpsi, tmp)
        sub(dphi, tmp, p)                          # p = φ̇ − sθ ψ̇
        mul(c0, dtheta, q)
        mul(s0, c1, tmp)
        mul(tmp, dpsi, tmp)
        add(q, tmp, q)                             # q = cφ θ̇ + sφ cθ ψ̇
        np.negative(s0, r)
        mul(r, dtheta, r)
        mul(c0, c1, tmp)
        mul(tmp, dpsi, tmp)
        add(r, tmp, r)                             # r = −sφ θ̇ + cφ cθ ψ̇
        add(self.gyro, noise[5:8], self.gyro)
        add(self._x_meas, noise[0:4], self.measured)
        add(self._x_vd, noise[4], self.vd)


def quantize_batch(sensors: BatchSensors, home: Home = Home()) -> None:
    """:func:`quantize`, the wire (float32) and the estimator's decoding
    (:func:`autopilot.core.estimator.estimate_from_hil`) applied to :class:`BatchSensors`'
    outputs in place, the same way the SITL applies them: attitude through a float32
    quaternion and back (the scalar :mod:`simlink.contract.frames` functions, column by column:
    numpy's atan2/asin may differ from libm's in the last bit), gyro to float32, altitude
    to integer mm and vd to integer cm/s (rounded half to even, clamped to int16). For
    validation: a Python loop over the vehicles."""
    measured = sensors.measured
    for i in range(measured.shape[1]):
        quat = frames.euler_to_quaternion(*(float(v) for v in measured[1:4, i]))
        quat32 = np.array(quat, dtype=np.float32).astype(float).tolist()
        measured[1:4, i] = frames.quaternion_to_euler(*quat32)
    sensors.gyro[...] = sensors.gyro.astype(np.float32)
    alt_mm = np.rint((home.altitude_amsl_m - measured[0]) * 1000.0)
    measured[0] = home.altitude_amsl_m - alt_mm * 1e-3
    vd_cm_s = np.nan_to_num(np.clip(np.rint(sensors.vd * 100.0), -32768, 32767), nan=0.0)
    sensors.vd[...] = vd_cm_s * 0.01
