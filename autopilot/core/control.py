"""The six-loop PID cascade of the paper's §2.2 (docs/model.md). Pure: no I/O, no clock.

    x, y  (50 Hz)  --PID-->  roll/pitch set-points (rad)       position mode only
    z     (1 kHz)  --PID-->  vertical acceleration (m/s²) --> thrust, gravity feed-forward,
                                                             tilt compensation
    roll, pitch, yaw (1 kHz) --PID-->  body torques (N m)  --> mixer --> motors [0, 1]

The derivative of every loop is taken on the measured rate (Euler-angle rates from the
gyro, vertical and horizontal velocity), the paper's ref. [17]. A set-point may carry a
velocity (yaw rate) feed-forward: the derivative then acts on the rate error, D = Kd·(v_sp − v),
i.e. the PID sees ``measurement_rate = v − v_sp`` (with v_sp = 0, as in every scripted flight,
the subtraction is exact and the loops are bit-identical to the plain derivative on
measurement). The mixer's saturation flags of the previous cycle drive the integrators'
anti-windup.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from autopilot.core.mixer import BatchMixer, MixerScales, MixerStatus, QuadMixer, reference_mix, torque_limits
from autopilot.core.pid import BatchPid, Pid, PidGains, PidStatus, reference_pid_step
from params.names import ALT_ACC_MAX, ATT_TILT_MAX, GAIN_PARAMS, POS_GAIN_PARAMS
from simlink.contract.airframe import QuadrotorParams
from simlink.contract.scenario import Reference

POSITION_LOOP_PERIOD_US = 20_000   # 50 Hz outer loop (paper §4.1)
#: the tuned axes, in the order every table, gain vector and report uses (defined here only)
AXES = ("roll", "pitch", "yaw", "altitude")


class VehicleEstimate(NamedTuple):
    """What the controllers see (NED/FRD, SI units). One per step, hence a NamedTuple."""

    timestamp_us: int
    position_ned_m: tuple[float, float, float]
    velocity_ned_m_s: tuple[float, float, float]
    euler_rad: tuple[float, float, float]
    euler_rate_rad_s: tuple[float, float, float]

    @property
    def altitude_m(self) -> float:
        return -self.position_ned_m[2]


@dataclass(frozen=True)
class FlightSetpoint(Reference):
    """A reference for the cascade: a :class:`simlink.contract.scenario.Reference` (mode
    "attitude" or "position", angles, altitude, north/east) and what the vehicle's own modes add.
    """

    thrust_n: float | None = None   # offboard attitude + thrust: bypasses the altitude loop
    # velocity feed-forward (offboard velocity set-points): D acts on v_sp − v
    north_m_s: float = 0.0
    east_m_s: float = 0.0
    up_m_s: float = 0.0             # climb rate, up positive like ``altitude_m``
    yaw_rate_rad_s: float = 0.0


@dataclass(frozen=True)
class ControllerGains:
    roll: PidGains
    pitch: PidGains
    yaw: PidGains
    altitude: PidGains
    position: PidGains
    tilt_max_rad: float = math.radians(35.0)
    altitude_acc_max_m_s2: float = 8.0

    @classmethod
    def from_params(cls, values: Mapping[str, float]) -> ControllerGains:
        """Gains from the param store's values (names of ``params/*.yaml``)."""
        def gains(names: tuple[str, str, str]) -> PidGains:
            kp, ki, kd = names
            return PidGains(float(values[kp]), float(values[ki]), float(values[kd]))
        return cls(gains(GAIN_PARAMS["roll"]), gains(GAIN_PARAMS["pitch"]), gains(GAIN_PARAMS["yaw"]),
                   gains(GAIN_PARAMS["altitude"]), gains(POS_GAIN_PARAMS),
                   math.radians(float(values[ATT_TILT_MAX])), float(values[ALT_ACC_MAX]))

    def for_axis(self, axis: str) -> PidGains:
        return getattr(self, axis)


class ControlOutput(NamedTuple):
    """The cascade's result for one step."""

    motors: tuple[float, float, float, float]
    thrust_n: float
    torque_frd_nm: tuple[float, float, float]
    attitude_setpoint_rad: tuple[float, float, float]
    altitude_setpoint_m: float
    mixer: MixerStatus


def wrap_pi(angle: float) -> float:
    """Angle wrapped to [−π, π)."""
    wrapped = (angle + math.pi) % (2.0 * math.pi) - math.pi
    # the modulo rounds up to 2π for angles within an ulp below −π: keep the interval half-open
    return -math.pi if wrapped >= math.pi else wrapped


_tnew = tuple.__new__    # a NamedTuple built without its Python-level __new__ (per-step records)

MIN_TILT_COSINE = 0.5   # tilt compensation stops at 60°: beyond that thrust would explode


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


class FlightController:
    """Attitude/altitude at every call, x/y every 20 ms of simulated time."""

    def __init__(self, gains: ControllerGains, airframe: QuadrotorParams):
        self.airframe = airframe
        self.mixer = QuadMixer(airframe)
        roll_pitch_torque_max, yaw_torque_max = torque_limits(airframe)
        self.roll = Pid(gains.roll, roll_pitch_torque_max)
        self.pitch = Pid(gains.pitch, roll_pitch_torque_max)
        self.yaw = Pid(gains.yaw, yaw_torque_max)
        self.altitude = Pid(gains.altitude, gains.altitude_acc_max_m_s2)
        self.north = Pid(gains.position, gains.tilt_max_rad)
        self.east = Pid(gains.position, gains.tilt_max_rad)
        self.gains = gains
        self._last_position_us: int | None = None
        self._tilt_sp = (0.0, 0.0)          # roll, pitch set-points from the position loop
        self._mixer_status = MixerStatus()

    def set_gains(self, gains: ControllerGains) -> None:
        """Apply new gains (called at the loop's one safe point; bumpless, see :mod:`pid`)."""
        self.gains = gains
        self.roll.gains, self.pitch.gains, self.yaw.gains = gains.roll, gains.pitch, gains.yaw
        self.altitude.gains = gains.altitude
        self.altitude.output_limit = self.altitude.integrator_limit = gains.altitude_acc_max_m_s2
        self.north.gains = self.east.gains = gains.position
        for pid in (self.north, self.east):
            pid.output_limit = pid.integrator_limit = gains.tilt_max_rad

    def reset(self) -> None:
        for pid in self.pids():
            pid.reset()
        self._last_position_us = None
        self._tilt_sp = (0.0, 0.0)
        self._mixer_status = MixerStatus()

    def pids(self) -> tuple[Pid, ...]:
        return (self.roll, self.pitch, self.yaw, self.altitude, self.north, self.east)

    def axis_status(self, axis: str) -> PidStatus:
        return getattr(self, axis).status

    def axis_error(self, axis: str) -> float:
        """``axis_status(axis).error`` without building the status record (SMESC reads it
        for every tuned axis at every step)."""
        return getattr(self, axis).last_error

    def update(self, est: VehicleEstimate, sp: FlightSetpoint, dt_s: float) -> ControlOutput:
        # (the per-step hot path: PID arguments are passed by position, clamps are written
        # as comparisons; both only for speed)
        roll, pitch, yaw = est.euler_rad
        droll, dpitch, dyaw = est.euler_rate_rad_s
        mixer_status = self._mixer_status

        if sp.mode == "position":
            self._position_loop(est, sp)
            roll_sp, pitch_sp = self._tilt_sp
        else:
            tilt_max = self.gains.tilt_max_rad
            # max(-tilt_max, min(tilt_max, sp)) written out (a NaN set-point gives tilt_max)
            roll_sp, pitch_sp = sp.roll_rad, sp.pitch_rad
            roll_sp = roll_sp if roll_sp < tilt_max else tilt_max
            roll_sp = roll_sp if roll_sp > -tilt_max else -tilt_max
            pitch_sp = pitch_sp if pitch_sp < tilt_max else tilt_max
            pitch_sp = pitch_sp if pitch_sp > -tilt_max else -tilt_max
            self._last_position_us = None

        # altitude: PID gives a vertical acceleration (up), then eq. (4) inverted
        acc_up = self.altitude.update(
            -est.position_ned_m[2], sp.altitude_m, dt_s, -est.velocity_ned_m_s[2] - sp.up_m_s,
            mixer_status.thrust_limited_high or mixer_status.thrust_limited_low)
        if sp.thrust_n is not None:
            thrust_n = sp.thrust_n
        else:
            tilt_cos = math.cos(roll) * math.cos(pitch)
            if tilt_cos < MIN_TILT_COSINE:
                tilt_cos = MIN_TILT_COSINE
            thrust_n = self.airframe.mass_kg * (self.airframe.gravity_m_s2 + acc_up) / tilt_cos

        rp_limited = mixer_status.roll_pitch_limited
        torque_roll = self.roll.update(roll, roll_sp, dt_s, droll, rp_limited)
        torque_pitch = self.pitch.update(pitch, pitch_sp, dt_s, dpitch, rp_limited)
        yaw_sp = sp.yaw_rad
        torque_yaw = self.yaw.update(yaw, yaw_sp, dt_s, dyaw - sp.yaw_rate_rad_s,
                                     mixer_status.yaw_limited,
                                     wrap_pi(yaw_sp - yaw))

        mixer = self.mixer
        motors = mixer.mix(thrust_n, torque_roll, torque_pitch, torque_yaw)
        self._mixer_status = status = mixer.status
        return _tnew(ControlOutput, (motors, thrust_n, (torque_roll, torque_pitch, torque_yaw),
                                     (roll_sp, pitch_sp, yaw_sp), sp.altitude_m, status))

    def _position_loop(self, est: VehicleEstimate, sp: FlightSetpoint) -> None:
        """North/east PIDs → tilt set-points, rotated into the heading frame, every 20 ms."""
        now = est.timestamp_us
        last = self._last_position_us
        if last is not None and now - last < POSITION_LOOP_PERIOD_US:
            return
        dt_s = POSITION_LOOP_PERIOD_US * 1e-6 if last is None else (now - last) * 1e-6
        self._last_position_us = now
        north, east, _ = est.position_ned_m
        vn, ve, _ = est.velocity_ned_m_s
        # tilt towards the target: a positive "north tilt" accelerates north
        tilt_n = self.north.update(north, sp.north_m, dt_s, measurement_rate=vn - sp.north_m_s)
        tilt_e = self.east.update(east, sp.east_m, dt_s, measurement_rate=ve - sp.east_m_s)
        yaw = est.euler_rad[2]
        c, s = math.cos(yaw), math.sin(yaw)
        # in the heading frame: forward accel needs nose down (negative pitch), right accel
        # needs right wing down (positive roll) — from eqs. (2)–(3) in NED
        forward = c * tilt_n + s * tilt_e
        right = -s * tilt_n + c * tilt_e
        tilt_max = self.gains.tilt_max_rad
        self._tilt_sp = (max(-tilt_max, min(tilt_max, right)),
                         max(-tilt_max, min(tilt_max, -forward)))


class ReferenceController:
    """:class:`FlightController` written plainly, on :func:`autopilot.core.pid.reference_pid_step`
    and :func:`autopilot.core.mixer.reference_mix` (min/max clamps, keyword arithmetic, its own
    position loop): the reference the fast cascades are tested against. Slow; tests only."""

    LOOPS = ("roll", "pitch", "yaw", "altitude", "north", "east")

    def __init__(self, gains: ControllerGains, airframe: QuadrotorParams):
        self.gains, self.airframe = gains, airframe
        self.scales = MixerScales.for_airframe(airframe)
        rp_max, yaw_max = torque_limits(airframe)
        self.limits = {"roll": rp_max, "pitch": rp_max, "yaw": yaw_max,
                       "altitude": gains.altitude_acc_max_m_s2,
                       "north": gains.tilt_max_rad, "east": gains.tilt_max_rad}
        self.integrators = dict.fromkeys(self.LOOPS, 0.0)
        self.saturated = dict.fromkeys(self.LOOPS, False)
        self.last_position_us: int | None = None
        self.tilt_sp = (0.0, 0.0)
        self.mixer_status = MixerStatus()

    def _pid(self, loop: str, err: float, rate: float, dt_s: float, limit: bool = False) -> float:
        gains = self.gains.position if loop in ("north", "east") else getattr(self.gains, loop)
        lim = self.limits[loop]
        out, self.integrators[loop], self.saturated[loop] = reference_pid_step(
            gains, lim, lim, self.integrators[loop], err, rate, dt_s, limit)
        return out

    def update(self, est: VehicleEstimate, sp: FlightSetpoint, dt_s: float) -> ControlOutput:
        roll, pitch, yaw = est.euler_rad
        droll, dpitch, dyaw = est.euler_rate_rad_s
        north, east, down = est.position_ned_m
        vn, ve, vd = est.velocity_ned_m_s
        status = self.mixer_status
        tilt_max = self.gains.tilt_max_rad
        if sp.mode == "position":          # 50 Hz: north/east → tilt in the heading frame
            last = self.last_position_us
            if last is None or est.timestamp_us - last >= POSITION_LOOP_PERIOD_US:
                dt_pos = (POSITION_LOOP_PERIOD_US if last is None
                          else est.timestamp_us - last) * 1e-6
                self.last_position_us = est.timestamp_us
                tilt_n = self._pid("north", sp.north_m - north, vn - sp.north_m_s, dt_pos)
                tilt_e = self._pid("east", sp.east_m - east, ve - sp.east_m_s, dt_pos)
                forward = math.cos(yaw) * tilt_n + math.sin(yaw) * tilt_e
                right = -math.sin(yaw) * tilt_n + math.cos(yaw) * tilt_e
                self.tilt_sp = (max(-tilt_max, min(tilt_max, right)),
                                max(-tilt_max, min(tilt_max, -forward)))
            roll_sp, pitch_sp = self.tilt_sp
        else:
            roll_sp = max(-tilt_max, min(tilt_max, sp.roll_rad))
            pitch_sp = max(-tilt_max, min(tilt_max, sp.pitch_rad))
            self.last_position_us = None
        acc_up = self._pid("altitude", sp.altitude_m - (-down), -vd - sp.up_m_s, dt_s,
                           status.thrust_limited_high or status.thrust_limited_low)
        if sp.thrust_n is not None:
            thrust_n = sp.thrust_n
        else:
            tilt_cos = max(math.cos(roll) * math.cos(pitch), MIN_TILT_COSINE)
            thrust_n = self.airframe.mass_kg * (self.airframe.gravity_m_s2 + acc_up) / tilt_cos
        torques = (self._pid("roll", roll_sp - roll, droll, dt_s, status.roll_pitch_limited),
                   self._pid("pitch", pitch_sp - pitch, dpitch, dt_s, status.roll_pitch_limited),
                   self._pid("yaw", wrap_pi(sp.yaw_rad - yaw), dyaw - sp.yaw_rate_rad_s, dt_s,
                             status.yaw_limited))
        motors, self.mixer_status = reference_mix(self.scales, thrust_n, *torques)
        return ControlOutput(motors, thrust_n, torques, (roll_sp, pitch_sp, sp.yaw_rad),
                             sp.altitude_m, self.mixer_status)


#: rows of :class:`BatchCascade`'s loops: altitude (in the down frame), roll, pitch, yaw
BATCH_ROWS = ("altitude", "roll", "pitch", "yaw")


class BatchCascade:
    """:meth:`FlightController.update` in attitude mode on N vehicles (one column each).

    The altitude loop runs in the down frame (measurement = measured down, set-point =
    −altitude): every term is then exactly the negative of the scalar altitude-up loop
    (negation is exact in IEEE arithmetic and the loop is odd-symmetric). Rows of the
    measurement, rate and set-point arrays (4, N): down, roll, pitch, yaw (``BATCH_ROWS``).
    Same operations in the same order as the scalar cascade, so each column is bit-identical
    to a :class:`FlightController` fed the same estimates (tested). The returned motors are
    overwritten by the next call.
    """

    def __init__(self, kp, ki, kd, airframe: QuadrotorParams, altitude_acc_max_m_s2: float,
                 tilt_max_rad: float, n: int):
        rp_max, yaw_max = torque_limits(airframe)
        self.pid = BatchPid(kp, ki, kd, np.array([altitude_acc_max_m_s2, rp_max, rp_max,
                                                  yaw_max])[:, None])
        self.mixer = BatchMixer(airframe, (n,))
        self.tilt_max_rad = tilt_max_rad
        self._mass, self._gravity = np.full(n, airframe.mass_kg), np.full(n, airframe.gravity_m_s2)
        self._min_tilt_cos = np.full(n, MIN_TILT_COSINE)
        self.limit = np.zeros((4, n), dtype=bool)          # mixer flags of the last cycle
        self._limit_thrust, self._limit_rp, self._limit_yaw = (self.limit[0], self.limit[1:3],
                                                               self.limit[3])
        self._error = np.empty((4, n))
        self._yaw_error = self._error[3]
        self._wrap_mask = np.empty(n, dtype=bool)
        self._tilt_cos, self._thrust_n = np.empty(n), np.empty(n)

    def setpoint(self, altitude_m: float, roll_rad: float, pitch_rad: float,
                 yaw_rad: float) -> np.ndarray:
        """The (4, N) set-point rows of an attitude set-point (tilt clamped as the scalar)."""
        tilt = self.tilt_max_rad
        rows = np.array([-altitude_m, max(-tilt, min(tilt, roll_rad)),
                         max(-tilt, min(tilt, pitch_rad)), yaw_rad])[:, None]
        return np.ascontiguousarray(np.broadcast_to(rows, self._error.shape))

    def reset(self, mask) -> None:
        """Fresh integrators and flags for the vehicles where ``mask`` (N,) is True."""
        self.pid.integrator[:, mask] = 0.0
        self.limit[:, mask] = False

    def update(self, measured: np.ndarray, rates: np.ndarray, cos_angles: np.ndarray,
               setpoint: np.ndarray, dt_s: float) -> np.ndarray:
        """Motor commands (4, N); ``cos_angles``: cos of the measured roll and pitch (2, N)."""
        error = np.subtract(setpoint, measured, self._error)
        _wrap_pi_inplace(self._yaw_error, self._wrap_mask)
        out = self.pid.update(measured, setpoint, dt_s, rates, self.limit, error)
        tilt_cos, thrust_n = self._tilt_cos, self._thrust_n
        np.multiply(cos_angles[0], cos_angles[1], tilt_cos)
        np.maximum(tilt_cos, self._min_tilt_cos, out=tilt_cos)
        np.subtract(self._gravity, out[0], thrust_n)        # g + a_up (a_up = −a_down)
        np.multiply(self._mass, thrust_n, thrust_n)
        np.divide(thrust_n, tilt_cos, thrust_n)             # gravity feed-forward, tilt comp.
        mixer = self.mixer
        motors = mixer.mix(thrust_n, out[1:3], out[3])
        np.logical_or(mixer.thrust_limited_high, mixer.thrust_limited_low, self._limit_thrust)
        self._limit_rp[...] = mixer.roll_pitch_limited
        self._limit_yaw[...] = mixer.yaw_limited
        return motors
