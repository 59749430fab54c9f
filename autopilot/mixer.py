"""Quad "+" mixer: inverse of the paper's eqs. (8)–(11) with attitude-first desaturation.

Inputs are physical (collective thrust in N, body torques in N m); outputs are normalized
motor commands in [0, 1], thrust-linear (the simulator maps u to Ω = Ω_max √u, so thrust =
u · T_max per rotor). Rotor layout and spin directions: see :mod:`simlink.vehicle`.

In normalized units, with c the collective, r/p/y the roll/pitch/yaw contributions::

    u1 = c + p − y      (front)        u2 = c − r + y      (right)
    u3 = c − p − y      (back)         u4 = c + r + y      (left)

Saturation policy (the order PX4's and ArduPilot's mixers use): roll and pitch first —
scaled down together only if they alone exceed the motor range; then the collective is
moved into the range that leaves roll/pitch intact (attitude authority beats altitude);
yaw gets what headroom remains. The per-axis flags feed the PIDs' anti-windup.
"""

from __future__ import annotations

from typing import NamedTuple

from simlink.vehicle import QuadrotorParams

_tnew = tuple.__new__    # a NamedTuple built without its Python-level __new__ (one per step)


class MixerStatus(NamedTuple):
    """Which demands were cut on the last mix (for anti-windup and telemetry; one per step)."""

    roll_pitch_limited: bool = False
    yaw_limited: bool = False
    thrust_limited_high: bool = False
    thrust_limited_low: bool = False


class QuadMixer:
    """Maps (thrust N, roll/pitch/yaw torque N m) to four motor commands in [0, 1]."""

    def __init__(self, airframe: QuadrotorParams):
        t_max = airframe.rotor_thrust_max_n
        self._thrust_scale = 1.0 / (4.0 * t_max)
        self._roll_pitch_scale = 1.0 / (2.0 * airframe.arm_length_m * t_max)
        # yaw torque per newton of rotor thrust is d/b (eqs. 8 and 11)
        self._yaw_scale = airframe.thrust_coeff_n_s2 / (4.0 * airframe.drag_coeff_nm_s2 * t_max)
        self.rotor_thrust_max_n = t_max
        self.status = MixerStatus()

    def mix(self, thrust_n: float, roll_nm: float, pitch_nm: float,
            yaw_nm: float) -> tuple[float, float, float, float]:
        c = thrust_n * self._thrust_scale
        r = roll_nm * self._roll_pitch_scale
        p = pitch_nm * self._roll_pitch_scale
        y = yaw_nm * self._yaw_scale

        # 1. roll/pitch alone must fit in a motor's range: |r|, |p| <= 0.5
        spread = max(abs(r), abs(p))
        roll_pitch_limited = spread > 0.5
        if roll_pitch_limited:
            scale = 0.5 / spread
            r *= scale
            p *= scale
            spread = 0.5
        # 2. collective into [spread, 1 - spread] so roll/pitch stay intact
        thrust_high = c > 1.0 - spread
        thrust_low = c < spread
        if thrust_high:
            c = 1.0 - spread
        elif thrust_low:
            c = spread
        # 3. yaw within the remaining headroom of both motor pairs
        ar, ap = abs(r), abs(p)
        if y >= 0.0:
            y_max = min(1.0 - (c + ar), c - ap)
            yaw_limited = y > y_max
            if yaw_limited:
                y = max(y_max, 0.0)
        else:
            y_max = min(1.0 - (c + ap), c - ar)
            yaw_limited = -y > y_max
            if yaw_limited:
                y = -max(y_max, 0.0)
        self.status = _tnew(MixerStatus, (roll_pitch_limited, yaw_limited, thrust_high, thrust_low))
        u1 = c + p - y
        u2 = c - r + y
        u3 = c - p - y
        u4 = c + r + y
        # numerical guard only: the policy above already keeps every motor in range
        # (comparisons rather than min/max calls: the same results, NaN included, and cheaper)
        return (0.0 if u1 < 0.0 else (1.0 if u1 > 1.0 else u1),
                0.0 if u2 < 0.0 else (1.0 if u2 > 1.0 else u2),
                0.0 if u3 < 0.0 else (1.0 if u3 > 1.0 else u3),
                0.0 if u4 < 0.0 else (1.0 if u4 > 1.0 else u4))

    def thrust_n(self, motors: tuple[float, float, float, float]) -> float:
        """Collective thrust the commands produce on the nominal airframe (for logs)."""
        return sum(motors) * self.rotor_thrust_max_n
