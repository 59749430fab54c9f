"""Collective thrust from the ground: the altitude hold behind offboard attitude set-points.

PX4 flies the thrust of a SET_ATTITUDE_TARGET as given, and an ignored thrust is zero thrust
(mavlink_receiver.cpp): a ground station that commands attitudes must close the vertical loop
itself and put a thrust in every attitude set-point. Pure (no I/O, no clock): time is the
vehicle's, from its telemetry.

The loop is a PID on altitude with the climb rate as its derivative (both from
LOCAL_POSITION_NED), giving a vertical acceleration ``a`` (up), turned into a normalized
collective thrust around the hover thrust ``T_h`` with the tilt compensated::

    a = Kp (h_sp - h) + Kd (v_sp - v) + Ki ∫(h_sp - h) dt          (limited to ±a_max)
    T = T_h (1 + a / g) / (cos φ cos θ)                               (within [T_min, T_max])

``T_h`` is the vehicle's own hover thrust (PX4's MPC_THR_HOVER, or the ATTITUDE_TARGET thrust it
reports in a hover); the integral takes out what it is off by. The gains are those of a slow
loop (ω ≈ 1.4 rad/s, ζ ≈ 0.9) that stays stable with the ground link's latency (telemetry at
50 Hz plus a few ms each way, the motors' lag): it holds the altitude within centimetres in a
hover and within a few decimetres through the tuner's attitude steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

GRAVITY_M_S2 = 9.81
MIN_TILT_COSINE = 0.7        # no tilt compensation beyond ~45°: the thrust would run away
DT_MAX_S = 0.1               # a gap in the telemetry is not integrated as one long step


@dataclass(frozen=True)
class ThrustHoldGains:
    """The vertical loop's gains and limits (units in the names)."""

    kp_s2: float = 2.0              # (m/s²) per m of altitude error
    kd_s: float = 2.5               # (m/s²) per m/s of climb-rate error
    ki_s3: float = 0.5              # (m/s²) per m·s
    accel_max_m_s2: float = 3.0
    integral_max_m_s2: float = 2.0  # the hover thrust may be off by ~20 %
    thrust_min: float = 0.1
    thrust_max: float = 0.9         # PX4's offboard clamp in the capture's client, too


class ThrustHold:
    """Holds an altitude with the collective thrust of attitude set-points (see the module
    docstring). Feed each altitude sample to :meth:`update`; :meth:`thrust` is the thrust to
    send with the attitude measured last."""

    def __init__(self, hover_thrust: float, gains: ThrustHoldGains | None = None):
        if not (math.isfinite(hover_thrust) and 0.05 <= hover_thrust <= 0.95):
            raise ValueError(f"hover thrust must be within [0.05, 0.95], got {hover_thrust!r}")
        self.hover_thrust = float(hover_thrust)
        self.gains = gains or ThrustHoldGains()
        self.integral_m_s2 = 0.0
        self.accel_m_s2 = 0.0           # the last acceleration demand (up)
        self._last_t_s: float | None = None
        self._accel_limited = 0         # +1 / -1 while the demand is clamped high / low
        self._thrust_limited = 0        # +1 / -1 while the thrust is clamped high / low

    def update(self, t_s: float, altitude_m: float, up_m_s: float, altitude_sp_m: float,
               up_sp_m_s: float = 0.0) -> float:
        """A new altitude sample (vehicle time ``t_s``); returns the acceleration demand."""
        g = self.gains
        error = altitude_sp_m - altitude_m
        if not (math.isfinite(error) and math.isfinite(up_m_s)):
            return self.accel_m_s2                        # a bad sample changes nothing
        if self._last_t_s is not None:
            dt = min(max(t_s - self._last_t_s, 0.0), DT_MAX_S)
            # anti-windup: no integration further into a clamped demand or thrust
            limited = self._accel_limited or self._thrust_limited
            if not (limited > 0 and error > 0) and not (limited < 0 and error < 0):
                self.integral_m_s2 += g.ki_s3 * error * dt
                self.integral_m_s2 = min(max(self.integral_m_s2, -g.integral_max_m_s2),
                                         g.integral_max_m_s2)
        self._last_t_s = t_s
        accel = g.kp_s2 * error + g.kd_s * (up_sp_m_s - up_m_s) + self.integral_m_s2
        self.accel_m_s2 = min(max(accel, -g.accel_max_m_s2), g.accel_max_m_s2)
        self._accel_limited = (1 if accel > g.accel_max_m_s2
                               else (-1 if accel < -g.accel_max_m_s2 else 0))
        return self.accel_m_s2

    def thrust(self, roll_rad: float, pitch_rad: float) -> float:
        """The normalized collective thrust for the last demand at this attitude."""
        g = self.gains
        tilt_cos = math.cos(roll_rad) * math.cos(pitch_rad)
        if not math.isfinite(tilt_cos) or tilt_cos < MIN_TILT_COSINE:
            tilt_cos = MIN_TILT_COSINE
        wanted = self.hover_thrust * (1.0 + self.accel_m_s2 / GRAVITY_M_S2) / tilt_cos
        thrust = min(max(wanted, g.thrust_min), g.thrust_max)
        self._thrust_limited = 1 if wanted > g.thrust_max else (-1 if wanted < g.thrust_min else 0)
        return thrust
