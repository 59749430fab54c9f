"""The six-loop PID cascade of the paper's §2.2 (SPEC §5). Pure: no I/O, no clock.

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
from dataclasses import dataclass
from typing import Mapping, NamedTuple

from autopilot.mixer import MixerStatus, QuadMixer
from autopilot.pid import Pid, PidGains, PidStatus
from simlink.vehicle import QuadrotorParams

POSITION_LOOP_PERIOD_US = 20_000   # 50 Hz outer loop (paper §4.1)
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
class FlightSetpoint:
    """A reference for the cascade (same meaning as :class:`simlink.scenario.Setpoint`)."""

    mode: str = "attitude"          # "attitude" | "position"
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    altitude_m: float = 0.0
    north_m: float = 0.0
    east_m: float = 0.0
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
    def from_params(cls, values: Mapping[str, float]) -> "ControllerGains":
        """Gains from the param store's values (names of ``params/*.yaml``)."""
        def gains(prefix: str) -> PidGains:
            return PidGains(float(values[f"{prefix}_KP"]), float(values[f"{prefix}_KI"]),
                            float(values[f"{prefix}_KD"]))
        return cls(gains("ATT_ROLL"), gains("ATT_PITCH"), gains("ATT_YAW"), gains("ALT"),
                   gains("POS"), math.radians(float(values["ATT_TILT_MAX"])),
                   float(values["ALT_ACC_MAX"]))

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


class FlightController:
    """Attitude/altitude at every call, x/y every 20 ms of simulated time."""

    def __init__(self, gains: ControllerGains, airframe: QuadrotorParams):
        self.airframe = airframe
        self.mixer = QuadMixer(airframe)
        t_max = self.mixer.rotor_thrust_max_n
        roll_pitch_torque_max = airframe.arm_length_m * t_max
        yaw_torque_max = 2.0 * airframe.drag_coeff_nm_s2 / airframe.thrust_coeff_n_s2 * t_max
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
