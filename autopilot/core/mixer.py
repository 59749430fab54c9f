"""Quad "+" mixer: inverse of the paper's eqs. (8)–(11) with attitude-first desaturation.

Inputs are physical (collective thrust in N, body torques in N m); outputs are normalized
motor commands in [0, 1], thrust-linear (the simulator maps u to Ω = Ω_max √u, so thrust =
u · T_max per rotor). Rotor layout and spin directions: see :mod:`simlink.contract.airframe`.

In normalized units, with c the collective, r/p/y the roll/pitch/yaw contributions::

    u1 = c + p − y      (front)        u2 = c − r + y      (right)
    u3 = c − p − y      (back)         u4 = c + r + y      (left)

Saturation policy (the order PX4's and ArduPilot's mixers use): roll and pitch first —
scaled down together only if they alone exceed the motor range; then the collective is
moved into the range that leaves roll/pitch intact (attitude authority beats altitude);
yaw gets the headroom that remains, and at the top of the range the collective gives up
to ``YAW_THRUST_MARGIN`` of the motor range for yaw, as PX4's ``mixYaw`` does
(``MINIMUM_YAW_MARGIN``): it moves down toward the level that balances the headroom of the
rising and the falling motor pair, only as far as yaw needs. At the bottom of the range yaw
is cut: the collective is never raised for yaw (PX4 reduces thrust only). The per-axis
flags feed the PIDs' anti-windup; the thrust flags compare the delivered collective with
the demand, so the altitude loop also stops integrating while yaw holds the collective
down.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from simlink.contract.airframe import NOMINAL, QuadrotorParams

_tnew = tuple.__new__    # a NamedTuple built without its Python-level __new__ (one per step)
YAW_THRUST_MARGIN = 0.15  # the collective given up for yaw at most (PX4: MINIMUM_YAW_MARGIN)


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
        c_demand = c
        if c > 1.0 - spread:
            c = 1.0 - spread
        elif c < spread:
            c = spread
        # 3. yaw within the headroom of the motor pair it raises (up) and the one it
        #    lowers (down); short of room up, the collective gives up to YAW_THRUST_MARGIN
        ar, ap = abs(r), abs(p)
        positive = y >= 0.0
        if positive:
            ay, up, down = y, 1.0 - (c + ar), c - ap
        else:
            ay, up, down = -y, 1.0 - (c + ap), c - ar
        if ay > up:
            give = ay - up
            if give > YAW_THRUST_MARGIN:
                give = YAW_THRUST_MARGIN
            balance = 0.5 * (down - up)
            if give > balance:
                give = balance
            if give > 0.0:
                c -= give
                if positive:
                    up, down = 1.0 - (c + ar), c - ap
                else:
                    up, down = 1.0 - (c + ap), c - ar
        y_max = down if down < up else up        # min(up, down), NaN included
        yaw_limited = ay > y_max
        if yaw_limited:
            cut = y_max if y_max > 0.0 else 0.0
            y = cut if positive else -cut
        thrust_high = c < c_demand
        thrust_low = c > c_demand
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
    c_demand = c
    c = min(max(c, spread), 1.0 - spread)

    def headroom(c):
        if y >= 0.0:
            return 1.0 - (c + abs(r)), c - abs(p)
        return 1.0 - (c + abs(p)), c - abs(r)

    up, down = headroom(c)
    if abs(y) > up:
        give = min(abs(y) - up, YAW_THRUST_MARGIN, 0.5 * (down - up))
        if give > 0.0:
            c -= give
            up, down = headroom(c)
    y_max = min(up, down)
    yaw_limited = abs(y) > y_max
    if yaw_limited:
        y = max(y_max, 0.0) if y >= 0.0 else -max(y_max, 0.0)
    thrust_high, thrust_low = c < c_demand, c > c_demand
    motors = (c + p - y, c - r + y, c - p - y, c + r + y)
    return (tuple(min(max(u, 0.0), 1.0) for u in motors),
            MixerStatus(roll_pitch_limited, yaw_limited, thrust_high, thrust_low))


class BatchMixer:
    """:meth:`autopilot.core.mixer.QuadMixer.mix` on arrays of ``shape`` (preallocated buffers).

    Same saturation policy, elementwise: roll/pitch scaled together only if they alone
    exceed the motor range, then the collective moved into the range that keeps them,
    yaw last with the headroom left (the collective giving up to ``YAW_THRUST_MARGIN``). After :meth:`mix`, the flags of
    :class:`autopilot.core.mixer.MixerStatus` are boolean arrays on this object.
    """

    def __init__(self, airframe: QuadrotorParams, shape: tuple[int, ...]):
        scales = MixerScales.for_airframe(airframe)
        two, four = (2,) + tuple(shape), (4,) + tuple(shape)
        self._thrust_scale = np.full(shape, scales.thrust)
        self._rp_scale = np.full(two, scales.roll_pitch)
        self._yaw_scale = np.full(shape, scales.yaw)
        self._half, self._zero = np.full(shape, 0.5), np.full(shape, 0.0)
        self._one = np.full(shape, 1.0)
        self._zero4, self._one4 = np.full(four, 0.0), np.full(four, 1.0)
        self._c, self._y = np.empty(shape), np.empty(shape)
        self._rp, self._abs_rp = np.empty(two), np.empty(two)
        self._spread, self._tmp, self._one_minus = (np.empty(shape) for _ in range(3))
        self._margin = np.full(shape, YAW_THRUST_MARGIN)
        self._c_demand, self._ay, self._give = (np.empty(shape) for _ in range(3))
        self._a_up, self._a_down, self._up, self._down = (np.empty(shape) for _ in range(4))
        self._y_max, self._y_cut, self._y_signed = (np.empty(shape) for _ in range(3))
        self._giving = np.empty(shape, dtype=bool)
        self.motors = np.empty(four)
        self._positive = np.empty(shape, dtype=bool)
        self.roll_pitch_limited = np.zeros(shape, dtype=bool)
        self.yaw_limited = np.zeros(shape, dtype=bool)
        self.thrust_limited_high = np.zeros(shape, dtype=bool)
        self.thrust_limited_low = np.zeros(shape, dtype=bool)
        # views used every call (numpy is fastest on contiguous, same-shape operands)
        self._r, self._p = self._rp
        self._abs_r, self._abs_p = self._abs_rp
        self._u = tuple(self.motors)

    def _headroom(self, c, up, down) -> None:
        """up = 1 − (c + |raised pair's share|), down = c − |lowered pair's share|."""
        np.add(c, self._a_up, up)
        np.subtract(self._one, up, up)
        np.subtract(c, self._a_down, down)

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
        one_minus, c_demand = self._one_minus, self._c_demand
        c_demand[...] = c
        sub(self._one, spread, one_minus)
        np.maximum(c, spread, out=c)
        np.minimum(c, one_minus, out=c)
        # 3. yaw within the headroom of the motor pair it raises (up) and the one it
        #    lowers (down); short of room up, the collective gives up to YAW_THRUST_MARGIN
        np.abs(rp, abs_rp)
        positive, a_up, a_down = self._positive, self._a_up, self._a_down
        np.greater_equal(y, self._zero, positive)
        a_up[...] = abs_p
        np.copyto(a_up, abs_r, where=positive)     # the raised pair's roll/pitch share
        a_down[...] = abs_r
        np.copyto(a_down, abs_p, where=positive)   # the lowered pair's
        ay, up, down, give = self._ay, self._up, self._down, self._give
        np.abs(y, ay)
        self._headroom(c, up, down)
        sub(ay, up, give)
        np.minimum(give, self._margin, out=give)
        sub(down, up, tmp)
        mul(tmp, half, tmp)
        np.minimum(give, tmp, out=give)
        giving = self._giving
        np.greater(give, self._zero, giving)
        if giving.any():
            np.subtract(c, give, out=c, where=giving)
            self._headroom(c, up, down)
        y_max = self._y_max
        np.minimum(up, down, out=y_max)
        np.greater(ay, y_max, self.yaw_limited)
        y_cut, y_signed = self._y_cut, self._y_signed
        np.maximum(y_max, self._zero, out=y_cut)
        np.negative(y_cut, y_signed)
        np.copyto(y_signed, y_cut, where=positive)
        np.copyto(y, y_signed, where=self.yaw_limited)
        np.less(c, c_demand, self.thrust_limited_high)
        np.greater(c, c_demand, self.thrust_limited_low)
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
