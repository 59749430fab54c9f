"""A horizontal hold from the ground: the roll and pitch trim behind offboard attitude set-points.

An attitude set-point holds no position: the vehicle flies level by its own attitude estimate,
and a tilt that estimate is off by (an accelerometer bias EKF2 has not separated from the
tilt: 0.5° is 0.09 m/s²) accelerates it sideways for as long as the set-points last. Measured
with PX4 none_iris in quad-sim: 5 m/s and 200 m in a minute of yaw steps, then a hard stop
when the tuner handed back to HOLD. The vehicle's velocity estimate (LOCAL_POSITION_NED, GPS
aided) does see the drift, so the ground closes a slow loop on it: a PD on the horizontal
position (from where the hold started) and velocity, as a tilt::

    a_N = −Kp (x_N − x_N0) − Kd v_N,   a_E likewise                    (|a| limited)
    pitch = −(a_N cos ψ + a_E sin ψ) / g,   roll = (−a_N sin ψ + a_E cos ψ) / g

The velocity is the mean over the last ``AVERAGE_S`` (2 s: the displacement over that time):
the tuner's own ±A/2 steps swing the vehicle sideways at a 2 s period (roll and pitch), and a
damping term that saw those swings moved the trim by ~0.6° from window to window, a tenth of
a step (measured: the steps' J rose by a third). The mean over one period has none of them.
The loop is slow (ω ≈ 0.22 rad/s, ζ ≈ 1.1; the mean's 1 s lag costs ~13° of phase there): its
trim moves by hundredths of a degree over a tuning window, against steps of a few degrees, and
the tuner adds it to the base of each step (the step is measured from where it was
commanded). Pure (no I/O, no clock: time is the vehicle's).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

GRAVITY_M_S2 = 9.81
AVERAGE_S = 2.0                      # the velocity's averaging time (the steps' period)


@dataclass(frozen=True)
class DriftHoldGains:
    kp_s2: float = 0.05              # (m/s²) per m from the start
    kd_s: float = 0.5                # (m/s²) per m/s
    accel_max_m_s2: float = 0.5      # ≈ 3° of tilt


class DriftHold:
    """Feed each LOCAL_POSITION_NED to :meth:`update`; :attr:`trim` is the (roll, pitch) to add
    to the attitude set-points, for the heading given."""

    def __init__(self, gains: DriftHoldGains | None = None):
        self.gains = gains or DriftHoldGains()
        self.origin: tuple[float, float] | None = None
        self.trim = (0.0, 0.0)
        self._track: deque[tuple[float, float, float]] = deque()    # (t, north, east)

    def update(self, t_s: float, north_m: float, east_m: float, vn_m_s: float, ve_m_s: float,
               yaw_rad: float) -> tuple[float, float]:
        """A LOCAL_POSITION_NED sample at vehicle time ``t_s``; its velocity is used only until
        ``AVERAGE_S`` of positions are there."""
        if not all(math.isfinite(v) for v in (t_s, north_m, east_m, vn_m_s, ve_m_s, yaw_rad)):
            return self.trim                              # a bad sample changes nothing
        if self.origin is None:
            self.origin = (north_m, east_m)
        track = self._track
        if track and t_s <= track[-1][0]:
            return self.trim                              # old or repeated: nothing new
        track.append((t_s, north_m, east_m))
        while len(track) > 2 and track[1][0] <= t_s - AVERAGE_S:
            track.popleft()
        t0, north0, east0 = track[0]
        if t_s - t0 >= AVERAGE_S * 0.99:
            vn_m_s, ve_m_s = (north_m - north0) / (t_s - t0), (east_m - east0) / (t_s - t0)
        g = self.gains
        a_n = -g.kp_s2 * (north_m - self.origin[0]) - g.kd_s * vn_m_s
        a_e = -g.kp_s2 * (east_m - self.origin[1]) - g.kd_s * ve_m_s
        size = math.hypot(a_n, a_e)
        if size > g.accel_max_m_s2:
            a_n, a_e = a_n * g.accel_max_m_s2 / size, a_e * g.accel_max_m_s2 / size
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        self.trim = ((-a_n * s + a_e * c) / GRAVITY_M_S2, -(a_n * c + a_e * s) / GRAVITY_M_S2)
        return self.trim
