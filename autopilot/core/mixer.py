"""Quad "+" mixer: inverse of the paper's eqs. (8)–(11) with attitude-first desaturation.

Inputs are physical (collective thrust in N, body torques in N m); outputs are normalized
motor commands in [0, 1], thrust-linear (the simulator maps u to Ω = Ω_max √u, so thrust =
u · T_max per rotor). Rotor layout and spin directions: see :mod:`simlink.airframe`.

In normalized units, with c the collective, r/p/y the roll/pitch/yaw contributions::

    u1 = c + p − y      (front)        u2 = c − r + y      (right)
    u3 = c − p − y      (back)         u4 = c + r + y      (left)

Saturation policy (the order PX4's and ArduPilot's mixers use): roll and pitch first —
scaled down together only if they alone exceed the motor range; then the collective is
moved into the range that leaves roll/pitch intact (attitude authority beats altitude);
yaw gets what headroom remains. The per-axis flags feed the PIDs' anti-windup.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from simlink.airframe import NOMINAL, QuadrotorParams

_tnew = tuple.__new__    # a NamedTuple built without its Python-level __new__ (one per step)


class MixerStatus(NamedTuple):
    """Which demands were cut on the last mix (for anti-windup and telemetry; one per step)."""

    roll_pitch_limited: bool = False
    yaw_limited: bool = False
    thrust_limited_high: bool = False
    thrust_limited_low: bool = False


@dataclass(frozen=True)
class MixerScales:
    """Physical → normalized factors of :class:`autopilot.core.mixer.QuadMixer` (same formulas)."""

    thrust: float
    roll_pitch: float
    yaw: float

    @classmethod
    def for_airframe(cls, airframe: QuadrotorParams) -> MixerScales:
        t_max = airframe.rotor_thrust_max_n
        # yaw torque per newton of rotor thrust is d/b (eqs. 8 and 11)
        return cls(1.0 / (4.0 * t_max), 1.0 / (2.0 * airframe.arm_length_m * t_max),
                   airframe.thrust_coeff_n_s2 / (4.0 * airframe.drag_coeff_nm_s2 * t_max))


def torque_limits(airframe: QuadrotorParams) -> tuple[float, float]:
    """(roll/pitch, yaw) torque the mixer can deliver, N m: the PIDs' output limits.

    Roll/pitch: one rotor pair at full thrust difference, l·T_max; yaw: 2 d/b T_max (eq. 11).
    """
    t_max = airframe.rotor_thrust_max_n
    return (airframe.arm_length_m * t_max,
            2.0 * airframe.drag_coeff_nm_s2 / airframe.thrust_coeff_n_s2 * t_max)


class QuadMixer:
    """Maps (thrust N, roll/pitch/yaw torque N m) to four motor commands in [0, 1]."""

    def __init__(self, airframe: QuadrotorParams):
        scales = MixerScales.for_airframe(airframe)
        self._thrust_scale = scales.thrust
        self._roll_pitch_scale = scales.roll_pitch
        self._yaw_scale = scales.yaw
        self.rotor_thrust_max_n = airframe.rotor_thrust_max_n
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


def reference_mix(scales: MixerScales, thrust_n: float, roll_nm: float, pitch_nm: float,
                  yaw_nm: float) -> tuple[tuple[float, float, float, float], MixerStatus]:
    """The mixer written plainly (min/max clamps; the reference :class:`QuadMixer` and
    :class:`BatchMixer` are tested against): returns ``(motors, status)``."""
    c, r, p, y = (thrust_n * scales.thrust, roll_nm * scales.roll_pitch,
                  pitch_nm * scales.roll_pitch, yaw_nm * scales.yaw)
    spread = max(abs(r), abs(p))
    roll_pitch_limited = spread > 0.5
    if roll_pitch_limited:
        r, p, spread = r * (0.5 / spread), p * (0.5 / spread), 0.5
    thrust_high, thrust_low = c > 1.0 - spread, c < spread
    c = min(max(c, spread), 1.0 - spread)
    if y >= 0.0:
        y_max = min(1.0 - (c + abs(r)), c - abs(p))
        yaw_limited = y > y_max
        y = max(y_max, 0.0) if yaw_limited else y
    else:
        y_max = min(1.0 - (c + abs(p)), c - abs(r))
        yaw_limited = -y > y_max
        y = -max(y_max, 0.0) if yaw_limited else y
    motors = (c + p - y, c - r + y, c - p - y, c + r + y)
    return (tuple(min(max(u, 0.0), 1.0) for u in motors),
            MixerStatus(roll_pitch_limited, yaw_limited, thrust_high, thrust_low))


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
        self._thrust_scale = np.full(shape, scales.thrust)
        self._rp_scale = np.full(two, scales.roll_pitch)
        self._yaw_scale = np.full(shape, scales.yaw)
        self._half, self._zero = np.full(shape, 0.5), np.full(shape, 0.0)
        self._one, self._one2 = np.full(shape, 1.0), np.full(two, 1.0)
        self._zero4, self._one4 = np.full(four, 0.0), np.full(four, 1.0)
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


def mix_batch(thrust_n, roll_nm, pitch_nm, yaw_nm, airframe: QuadrotorParams | None = None):
    """:meth:`autopilot.core.mixer.QuadMixer.mix` elementwise (a one-off :class:`BatchMixer`).

    Returns ``(motors, flags)``: motors a (4, ...) array (u1..u4 in [0, 1]) and flags a dict
    of boolean arrays named as :class:`autopilot.core.mixer.MixerStatus`' fields.
    """
    thrust_n, roll_nm, pitch_nm, yaw_nm = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (thrust_n, roll_nm, pitch_nm, yaw_nm)))
    mixer = BatchMixer(NOMINAL if airframe is None else airframe, thrust_n.shape)
    motors = mixer.mix(thrust_n, np.stack((roll_nm, pitch_nm)), yaw_nm).copy()
    return motors, {name: getattr(mixer, name).copy() for name in
                    ("roll_pitch_limited", "yaw_limited", "thrust_limited_high",
                     "thrust_limited_low")}
