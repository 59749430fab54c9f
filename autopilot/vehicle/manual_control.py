"""Stick flight: MANUAL_CONTROL as PX4 reads it, and what each manual mode makes of the sticks
(PX4's mavlink_receiver ``handle_message_manual_control`` and the flight tasks ManualPosition,
ManualAltitude and ManualStabilized). Pure.

Axes (PX4's ``manual_control_setpoint``): pitch ``x`` forward positive, roll ``y`` right
positive, yaw ``r`` clockwise positive, each -1000..1000 on the wire to -1..1; throttle ``z``
0..1000 to -1..1 (500 is the centre, where POSCTL and ALTCTL hold their altitude). A value out
of range is clamped (PX4 drops such an axis to 0, its centre); INT16_MAX marks an axis as
unused (MAVLink), which reads as the centre.

=============  ==========================================================================
mode           sticks
=============  ==========================================================================
position       (POSCTL) velocity: pitch/roll in the heading frame × MPC_VEL_MANUAL,
               throttle the climb rate (MPC_Z_VEL_MAX_UP / _DN), yaw the yaw rate
               (MPC_MAN_Y_MAX); centred sticks hold the position
altctl         (ALTCTL) attitude: pitch/roll tilt up to MPC_MAN_TILT_MAX; throttle the climb
               rate (the altitude held when centred); yaw the yaw rate
stabilized     (STABILIZED) attitude as ALTCTL; throttle the collective thrust, from
               MPC_MANTHR_MIN through the hover thrust at the centre to MPC_THR_MAX
=============  ==========================================================================

The velocity and climb-rate sticks go through PX4's deadzone (MPC_HOLD_DZ) and expo
(MPC_XY_MAN_EXPO, MPC_Z_MAN_EXPO, MPC_YAW_EXPO).
"""

from __future__ import annotations

import math
from typing import NamedTuple

AXIS_UNUSED = 32767          # INT16_MAX: "this axis is invalid" (MAVLink MANUAL_CONTROL)
STICK_MODES = ("position", "altctl", "stabilized")


class Sticks(NamedTuple):
    """One MANUAL_CONTROL, normalized as PX4's manual_control_setpoint (each in -1..1)."""

    t_us: int
    pitch: float
    roll: float
    throttle: float
    yaw: float


def _axis(raw: int, low: int = -1000, high: int = 1000) -> float:
    if raw == AXIS_UNUSED:
        return 0.0 if low < 0 else 0.5
    return min(max(raw, low), high) / 1000.0


def sticks_from_message(t_us: int, x: int, y: int, z: int, r: int) -> Sticks:
    """The axes of a MANUAL_CONTROL (clamped: see the module docstring)."""
    return Sticks(t_us, _axis(x), _axis(y), _axis(z, 0, 1000) * 2.0 - 1.0, _axis(r))


def deadzone(value: float, dz: float) -> float:
    """PX4's math::deadzone: 0 inside ±dz, rescaled to reach ±1 at the ends."""
    if abs(value) <= dz:
        return 0.0
    return (value - math.copysign(dz, value)) / (1.0 - dz)


def expo(value: float, e: float) -> float:
    """PX4's math::expo: (1 − e)·v + e·v³ (finer control near the centre)."""
    value = min(max(value, -1.0), 1.0)
    return (1.0 - e) * value + e * value * value * value


def expo_deadzone(value: float, e: float, dz: float) -> float:
    return expo(deadzone(value, dz), e)


def climb_rate_m_s(sticks: Sticks, values) -> float:
    """Up positive: the throttle stick above or below its centre."""
    stick = expo_deadzone(sticks.throttle, values["MPC_Z_MAN_EXPO"], values["MPC_HOLD_DZ"])
    return stick * (values["MPC_Z_VEL_MAX_UP"] if stick > 0.0 else values["MPC_Z_VEL_MAX_DN"])


def yaw_rate_rad_s(sticks: Sticks, values) -> float:
    stick = expo_deadzone(sticks.yaw, values["MPC_YAW_EXPO"], values["MPC_HOLD_DZ"])
    return stick * math.radians(values["MPC_MAN_Y_MAX"])


def tilt_rad(sticks: Sticks, values) -> tuple[float, float]:
    """Roll and pitch set-points: the stick vector (its length at most 1) times
    MPC_MAN_TILT_MAX; pitch forward is nose down."""
    roll, pitch = sticks.roll, sticks.pitch
    length = math.hypot(roll, pitch)
    if length > 1.0:
        roll, pitch = roll / length, pitch / length
    tilt_max = math.radians(values["MPC_MAN_TILT_MAX"])
    return roll * tilt_max, -pitch * tilt_max


def velocity_ne_m_s(sticks: Sticks, yaw_rad: float, values) -> tuple[float, float]:
    """North and east velocities: the pitch/roll sticks in the heading frame, the stick vector
    at most 1 long, times MPC_VEL_MANUAL."""
    dz, e = values["MPC_HOLD_DZ"], values["MPC_XY_MAN_EXPO"]
    forward = expo_deadzone(sticks.pitch, e, dz)
    right = expo_deadzone(sticks.roll, e, dz)
    length = math.hypot(forward, right)
    if length > 1.0:
        forward, right = forward / length, right / length
    speed = values["MPC_VEL_MANUAL"]
    cos_y, sin_y = math.cos(yaw_rad), math.sin(yaw_rad)
    return (speed * (forward * cos_y - right * sin_y), speed * (forward * sin_y + right * cos_y))


def thrust_fraction(sticks: Sticks, hover_fraction: float, values) -> float:
    """Stabilized throttle (PX4's MPC_THR_CURVE 0, "rescale to hover thrust"): the lower half
    of the stick from MPC_MANTHR_MIN to the hover thrust, the upper half on to MPC_THR_MAX."""
    low, high = values["MPC_MANTHR_MIN"], values["MPC_THR_MAX"]
    hover = min(max(hover_fraction, low), high)
    t01 = (sticks.throttle + 1.0) * 0.5
    if t01 < 0.5:
        return low + (hover - low) * t01 * 2.0
    return hover + (high - hover) * (t01 - 0.5) * 2.0


def wants_descent(sticks: Sticks, mode: str, values) -> bool:
    """The sticks ask to go down (the land detector may then disarm the vehicle on the ground,
    as PX4's does in the manual modes)."""
    if mode == "stabilized":
        return (sticks.throttle + 1.0) * 0.5 < 0.1
    return climb_rate_m_s(sticks, values) < 0.0
