"""One simulated vehicle: physics, sensors, disturbances and the flight record. No I/O.

The sim-link server (:mod:`simlink.server`) wraps this in UDP; the in-process runner uses it
directly. Everything here is a function of the scenario and its seed, so the same inputs
give a bit-identical trajectory.
"""

from __future__ import annotations

import hashlib
import math
from array import array

import numpy as np

from simlink import dynamics
from simlink.dynamics import PlantConstants
from simlink.geodesy import EARTH_RADIUS_M, Home
from simlink.scenario import PlantChange, Scenario
from simlink.vehicle import NOMINAL, QuadrotorParams
from simlink.wire import HilSensor, HilStateQuaternion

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

    def measure(self, _sin=math.sin, _cos=math.cos, _degrees=math.degrees, _round=round,
                _tnew=tuple.__new__, _earth=EARTH_RADIUS_M) -> tuple[HilStateQuaternion, HilSensor]:
        """Measured state at the current time: truth plus the seeded noise model (§4).

        On the lockstep's critical path: :meth:`_noise`, :func:`dynamics.euler_to_quaternion`,
        :func:`ned_to_geodetic_e7` and :func:`_int16` are written out here with the same
        expressions (``tests/unit/test_fast_paths.py`` holds this to the generic helpers)."""
        s = self.state
        # self._noise()
        block = self._noise_block
        row = self._noise_row
        if row >= len(block):
            self._refill_noise()
            block, row = self._noise_block, 0
        n = block[row]
        self._noise_row = row + 1
        # dynamics.euler_to_quaternion of the measured attitude
        roll, pitch, yaw = s[6] + n[3], s[7] + n[4], s[8] + n[5]
        cr, sr = _cos(0.5 * roll), _sin(0.5 * roll)
        cp, sp = _cos(0.5 * pitch), _sin(0.5 * pitch)
        cy, sy = _cos(0.5 * yaw), _sin(0.5 * yaw)
        quat = (cr * cp * cy + sr * sp * sy,
                sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy,
                cr * cp * sy - sr * sp * cy)
        # the true attitude's sines and cosines, shared by the body rates and both rotations
        phi, theta, psi = s[6], s[7], s[8]
        sphi, cphi = _sin(phi), _cos(phi)
        sth, cth = _sin(theta), _cos(theta)
        spsi, cpsi = _sin(psi), _cos(psi)
        dphi, dtheta, dpsi = s[9], s[10], s[11]
        # dynamics.euler_rates_to_body_rates, with the trig above
        p = dphi - sth * dpsi + n[9]
        q = cphi * dtheta + sphi * cth * dpsi + n[10]
        r = -sphi * dtheta + cphi * cth * dpsi + n[11]
        # ned_to_geodetic_e7
        home = self.home
        lat_e7 = _round((home.latitude_deg + _degrees((s[0] + n[0]) / _earth)) * 1e7)
        lon_e7 = _round((home.longitude_deg + _degrees((s[1] + n[1]) / home.east_m_per_rad))
                        * 1e7)
        alt_mm = _round((home.altitude_amsl_m - (s[2] + n[2])) * 1000.0)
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
            const = self.const
            thrust = const.b * (s[12] ** 2 + s[13] ** 2 + s[14] ** 2 + s[15] ** 2) \
                + self._last_wrench[0]
            fx, fy, fz = 0.0, 0.0, -thrust / const.m
        fx, fy, fz = fx + n[12], fy + n[13], fz + n[14]
        en, ee, ed = EARTH_FIELD_NED_GAUSS
        mx = r00 * en + r01 * ee - sth * ed
        my = r10 * en + r11 * ee + r12 * ed
        mz = r20 * en + r21 * ee + r22 * ed
        alt_amsl = home.altitude_amsl_m - s[2]
        pressure_hpa = 1013.25 * (1.0 - 2.25577e-5 * alt_amsl) ** 5.25588
        t = self.step_index * self.dt_us
        # _int16 of the velocities (cm/s) and accelerations (mG): NaN reads 0, then rounded
        # and clamped to int16
        vx = (s[3] + n[6]) * 100.0
        vx = 0 if vx != vx else _round(vx)
        vx = -32768 if vx < -32768 else (32767 if vx > 32767 else vx)
        vy = (s[4] + n[7]) * 100.0
        vy = 0 if vy != vy else _round(vy)
        vy = -32768 if vy < -32768 else (32767 if vy > 32767 else vy)
        vz = (s[5] + n[8]) * 100.0
        vz = 0 if vz != vz else _round(vz)
        vz = -32768 if vz < -32768 else (32767 if vz > 32767 else vz)
        ax = fx * MG_PER_M_S2
        ax = 0 if ax != ax else _round(ax)
        ax = -32768 if ax < -32768 else (32767 if ax > 32767 else ax)
        ay = fy * MG_PER_M_S2
        ay = 0 if ay != ay else _round(ay)
        ay = -32768 if ay < -32768 else (32767 if ay > 32767 else ay)
        az = fz * MG_PER_M_S2
        az = 0 if az != az else _round(az)
        az = -32768 if az < -32768 else (32767 if az > 32767 else az)
        hsq = _tnew(HilStateQuaternion, (
            t, quat, p, q, r, lat_e7, lon_e7, alt_mm, vx, vy, vz, 0, 0, ax, ay, az))
        sensor = _tnew(HilSensor, (
            t, fx, fy, fz, p, q, r, mx, my, mz, pressure_hpa, 0.0, alt_amsl,
            15.0 - 0.0065 * alt_amsl, HIL_SENSOR_ALL_FIELDS, 0))
        return hsq, sensor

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
        self._prepared = (self.step_index, wrench, self._rk4.first_stage(self.state, wrench))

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


def trajectory_sha256(record: np.ndarray) -> str:
    """Hash of the recorded trajectory (float64, C order): equal iff bit-identical."""
    return hashlib.sha256(np.ascontiguousarray(record, dtype=np.float64).tobytes()).hexdigest()
