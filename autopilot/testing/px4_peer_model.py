"""The flight model of the scripted PX4-like peer (:mod:`px4_peer`): PX4's multicopter control
chain, crudely, around a crude SIH-like airframe. Pure: the peer steps it in simulated time.

Built from what PX4 does (src/lib/rate_control, mc_att_control, mc_pos_control, SIH's
parameters as the capture lists them), not from what a tuner would like:

* per axis (roll, pitch, yaw) a P attitude loop (MC_ROLL_P ...) giving a rate set-point, limited
  to MC_*RATE_MAX, and PX4's rate PID (RateControl::update: ``K·(P·e + ∫I·e − D·ω̇)`` with the
  integral limited to MC_*_INT_LIM, its I-term factor and the saturation anti-windup), on the
  gyro filtered at IMU_GYRO_CUTOFF and its derivative at IMU_DGYRO_CUTOFF, at 250 Hz;
* the normalized torque through a first-order motor lag (SIH_T_TAU) into an angular
  acceleration (``TORQUE_GAIN_RAD_S2`` per unit torque, chosen so that PX4's default gains give
  the capture's roll steps: about 10 % overshoot, about 170 ms rise);
* the vertical axis: PX4's altitude cascade (MPC_Z_P, then MPC_Z_VEL_P/I/D_ACC around
  MPC_THR_HOVER) in the modes that hold an altitude, the offboard thrust as sent in the
  attitude and rate modes, through the same motor lag into ``4·SIH_T_MAX·c·cosφcosθ − m·g``:
  an attitude target without thrust free-falls, as on PX4;
* no horizontal motion (a tilt only costs vertical thrust).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

G = 9.81
CONTROL_DT_S = 0.004             # PX4 SIH: the controllers and the estimate at 250 Hz
PHYSICS_SUBSTEPS = 4             # 1 ms physics steps
# angular acceleration per unit normalized torque (after the motor lag), rad/s²: roll and
# pitch of the order of SIH's arm and rotor thrust (2 · L · T_MAX / I = 80), set to 100 so
# that PX4's default gains fly the capture's ±6° roll steps (12 % overshoot, 172 ms 10-90 %
# rise; the capture: −7.18° … +7.34°, the issue: 10 %, 171 ms); yaw from the rotor drag,
# slower (a 5° yaw step rises in ~0.5 s on the defaults)
TORQUE_GAIN_RAD_S2 = (100.0, 100.0, 20.0)
# a constant torque (normalized: a centre of gravity off the middle, a weaker motor) that the
# rate loops' integrators hold; without it the I gains would have nothing to do
TORQUE_BIAS = (0.01, -0.01, 0.005)
GYRO_NOISE_RAD_S = 0.004         # per 250 Hz sample, after the filter
ATTITUDE_NOISE_RAD = math.radians(0.03)
ALTITUDE_NOISE_M = 0.005


def _lowpass_alpha(cutoff_hz: float, dt_s: float) -> float:
    if not cutoff_hz > 0:
        return 1.0
    rc = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt_s / (rc + dt_s)


def wrap_pi(angle: float) -> float:
    return math.remainder(angle, 2.0 * math.pi)


@dataclass
class AxisState:
    angle_rad: float = 0.0
    rate_rad_s: float = 0.0
    torque: float = 0.0              # normalized torque after the motor lag
    gyro_rad_s: float = 0.0          # filtered gyro (what ATTITUDE reports)
    accel_rad_s2: float = 0.0        # filtered derivative of the gyro (the D term's input)
    integral: float = 0.0
    command: float = 0.0             # the rate controller's output, [-1, 1]
    saturated: int = 0


@dataclass
class Setpoint:
    """What the controllers are asked for this step. ``attitude_rad`` or ``rates_rad_s``
    (the other None); ``thrust`` (normalized collective) or, with None, ``altitude_m`` /
    ``climb_m_s`` for the altitude cascade."""

    attitude_rad: tuple[float, float, float] | None = None
    rates_rad_s: tuple[float | None, float | None, float | None] | None = None
    thrust: float | None = None
    altitude_m: float | None = None
    climb_m_s: float | None = None


@dataclass
class Airframe:
    state: list[AxisState] = field(default_factory=lambda: [AxisState() for _ in range(3)])
    altitude_m: float = 10.0
    climb_m_s: float = 0.0
    collective: float = 0.49         # normalized thrust after the motor lag
    thrust_command: float = 0.49
    velocity_integral: float = 0.0
    climb_sp_prev: float = 0.0
    climb_prev_m_s: float = 0.0
    rate_setpoint: tuple[float, float, float] = (0.0, 0.0, 0.0)


class FlightModel:
    """PX4's control chain around the crude airframe (see the module docstring)."""

    def __init__(self, params: dict[str, float], altitude_m: float = 10.0, seed: int = 1,
                 yaw_to_roll_leak: float = 0.0):
        self.params = params               # live: the peer's param table (values by name)
        # roll torque per unit yaw torque command: an allocation whose rotor geometry is not
        # the airframe's (PX4 none_iris's CA_ROTOR* on quad-sim's square X: -0.47 of the roll
        # command's unit, B_plant · pinv(B_px4)); 0: SIH, whose allocation is its airframe
        self.yaw_to_roll_leak = yaw_to_roll_leak
        self.air = Airframe(altitude_m=altitude_m)
        self.rng = random.Random(seed)
        self.air.collective = self.air.thrust_command = self._hover_collective()

    def _p(self, name: str) -> float:
        return float(self.params[name])

    def _hover_collective(self) -> float:
        return self._p("SIH_MASS") * G / (4.0 * self._p("SIH_T_MAX"))

    # -- sensors --------------------------------------------------------------------------
    def attitude(self) -> tuple[float, float, float]:
        return tuple(wrap_pi(s.angle_rad + self.rng.gauss(0.0, ATTITUDE_NOISE_RAD))
                     for s in self.air.state)

    def gyro(self) -> tuple[float, float, float]:
        return tuple(s.gyro_rad_s for s in self.air.state)

    def altitude(self) -> tuple[float, float]:
        return self.air.altitude_m + self.rng.gauss(0.0, ALTITUDE_NOISE_M), self.air.climb_m_s

    # -- one 250 Hz step -------------------------------------------------------------------
    def step(self, sp: Setpoint) -> None:
        air = self.air
        dt = CONTROL_DT_S
        gyro_alpha = _lowpass_alpha(self._p("IMU_GYRO_CUTOFF"), dt)
        dgyro_alpha = _lowpass_alpha(self._p("IMU_DGYRO_CUTOFF"), dt)
        for s in air.state:
            measured = s.rate_rad_s + self.rng.gauss(0.0, GYRO_NOISE_RAD_S)
            previous = s.gyro_rad_s
            s.gyro_rad_s += gyro_alpha * (measured - s.gyro_rad_s)
            s.accel_rad_s2 += dgyro_alpha * ((s.gyro_rad_s - previous) / dt - s.accel_rad_s2)
        rates = self._rate_setpoint(sp)
        air.rate_setpoint = rates
        for axis, (s, rate_sp) in enumerate(zip(air.state, rates)):
            self._rate_control(axis, s, rate_sp, dt)
        air.thrust_command = self._thrust(sp, dt)
        for _ in range(PHYSICS_SUBSTEPS):
            self._physics(dt / PHYSICS_SUBSTEPS)

    def _rate_setpoint(self, sp: Setpoint) -> tuple[float, float, float]:
        air = self.air
        names = (("MC_ROLL_P", "MC_ROLLRATE_MAX"), ("MC_PITCH_P", "MC_PITCHRATE_MAX"),
                 ("MC_YAW_P", "MC_YAWRATE_MAX"))
        if sp.rates_rad_s is not None:
            # PX4's offboard rates; an ignored (None) yaw rate holds no heading: zero rate
            return tuple(0.0 if r is None else r for r in sp.rates_rad_s)
        target = sp.attitude_rad or (0.0, 0.0, air.state[2].angle_rad)
        out = []
        for s, goal, (gain, limit) in zip(air.state, target, names):
            rate = self._p(gain) * wrap_pi(goal - s.angle_rad)
            limit_rad_s = math.radians(self._p(limit))
            out.append(min(max(rate, -limit_rad_s), limit_rad_s))
        return tuple(out)

    def _rate_control(self, axis: int, s: AxisState, rate_sp: float, dt: float) -> None:
        """PX4's RateControl::update and updateIntegral for one axis."""
        prefix = ("MC_ROLLRATE", "MC_PITCHRATE", "MC_YAWRATE")[axis]
        limit = ("MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM")[axis]
        k = self._p(prefix + "_K")
        p, i, d = (k * self._p(f"{prefix}_{t}") for t in "PID")
        error = rate_sp - s.gyro_rad_s
        s.command = p * error + s.integral - d * s.accel_rad_s2 + self._p(prefix + "_FF") * rate_sp
        integrate = error
        if s.saturated > 0:
            integrate = min(integrate, 0.0)
        elif s.saturated < 0:
            integrate = max(integrate, 0.0)
        factor = max(0.0, 1.0 - (integrate / math.radians(400.0)) ** 2)
        value = s.integral + factor * i * integrate * dt
        if math.isfinite(value):
            lim = self._p(limit)
            s.integral = min(max(value, -lim), lim)
        s.saturated = 1 if s.command > 1.0 else (-1 if s.command < -1.0 else 0)
        s.command = min(max(s.command, -1.0), 1.0)

    def _thrust(self, sp: Setpoint, dt: float) -> float:
        """The offboard thrust as sent, or PX4's altitude cascade (position P, velocity PID)."""
        air = self.air
        if sp.thrust is not None:
            return min(max(sp.thrust, 0.0), 1.0)
        climb_sp = sp.climb_m_s or 0.0
        if sp.altitude_m is not None:
            climb_sp += self._p("MPC_Z_P") * (sp.altitude_m - air.altitude_m)
        climb_sp = min(max(climb_sp, -self._p("MPC_Z_VEL_MAX_DN")), self._p("MPC_Z_VEL_MAX_UP"))
        error = climb_sp - air.climb_m_s
        accel_meas = (air.climb_m_s - air.climb_prev_m_s) / dt
        air.climb_prev_m_s = air.climb_m_s
        accel = (self._p("MPC_Z_VEL_P_ACC") * error + air.velocity_integral
                 - self._p("MPC_Z_VEL_D_ACC") * accel_meas)
        hover = self._p("MPC_THR_HOVER")
        tilt = math.cos(air.state[0].angle_rad) * math.cos(air.state[1].angle_rad)
        collective = hover * (1.0 + accel / G) / max(tilt, 0.5)
        low, high = self._p("MPC_THR_MIN"), self._p("MPC_THR_MAX")
        if low < collective < high or (collective >= high and error < 0) or (
                collective <= low and error > 0):
            air.velocity_integral += self._p("MPC_Z_VEL_I_ACC") * error * dt
        return min(max(collective, low), high)

    def _physics(self, dt: float) -> None:
        air = self.air
        tau = max(self._p("SIH_T_TAU"), 1e-3)
        for s in air.state:
            s.torque += (s.command - s.torque) * dt / tau
        leak = (self.yaw_to_roll_leak * air.state[2].torque, 0.0, 0.0)
        for axis, s in enumerate(air.state):
            damping = self._p("SIH_KDW") / (self._p("SIH_IXX") if axis < 2 else self._p("SIH_IZZ"))
            accel = (TORQUE_GAIN_RAD_S2[axis] * (s.torque + TORQUE_BIAS[axis] + leak[axis])
                     - damping * s.rate_rad_s)
            s.rate_rad_s += accel * dt
            s.angle_rad += s.rate_rad_s * dt
        air.collective += (air.thrust_command - air.collective) * dt / tau
        tilt = math.cos(air.state[0].angle_rad) * math.cos(air.state[1].angle_rad)
        mass = self._p("SIH_MASS")
        force = 4.0 * self._p("SIH_T_MAX") * air.collective * tilt - mass * G
        accel = force / mass - self._p("SIH_KDV") * air.climb_m_s / mass
        air.climb_m_s += accel * dt
        air.altitude_m += air.climb_m_s * dt
        if air.altitude_m < 0.0:               # the ground
            air.altitude_m, air.climb_m_s = 0.0, max(air.climb_m_s, 0.0)

    def kick(self, axis: int, angle_rad: float) -> None:
        """A disturbance: the axis's angle moved at once (a gust)."""
        self.air.state[axis].angle_rad += angle_rad
