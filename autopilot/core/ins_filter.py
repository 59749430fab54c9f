"""The error-state Kalman filter that aids the sensor estimator's inertial navigation
(:mod:`autopilot.core.sensor_estimator`, docs/estimation.md). Pure.

The estimator propagates the nominal state (attitude, horizontal velocity and position, gyro
and accelerometer biases) every IMU sample in plain Python; this filter keeps the covariance
of its errors and turns the GPS's velocity and position and the magnetometer's heading into
corrections, as a loosely coupled GPS/INS (Solà, "Quaternion kinematics for the error-state
Kalman filter", 2017, §5 and §7, with the attitude error in the world frame):

    δx = (δθ_N, δθ_E, δθ_D, δv_N, δv_E, δp_N, δp_E, δb_gx, δb_gy, δb_gz, δb_ax, δb_ay, b_ψ)

    δθ̇ = −R δb_g               (true attitude = Exp(δθ) · estimated, NED frame)
    δv̇ = −[f×] δθ − R δb_a      (f: specific force in NED; horizontal rows)
    δṗ = δv

A multicopter's accelerometer reads its thrust along body z in flight, so tilt is observable
only through the velocity the GPS sees (−[f×] δθ = g (−δθ_E, δθ_N) for f = (0, 0, −g)); the
filter's gain for it starts high while the gyro bias is unknown and settles as the
covariance shrinks, which a fixed-gain complementary filter cannot do. The horizontal
accelerometer bias looks exactly like a tilt unless the vehicle yaws: the filter carries it
so as not to be overconfident, but the tilt it settles on is off by about |b_a,xy| / g (the
"floor" of docs/estimation.md; for the calibrated accelerometer's 0.01 m/s² residual, 0.06°
at 1σ). Likewise a magnetometer's hard-iron offset turns its heading by a constant b_ψ that
only the GPS (when the vehicle accelerates) can tell from a heading error: the state is
carried, but with a calibrated magnetometer (no hard-iron residual, as PX4 SITL's Gazebo
magnetometer) its prior is small, so the heading is what the magnetometer says.

The priors are those of a vehicle calibrated on the ground as PX4's (the gyro's offset at
rest, the accelerometer and magnetometer calibrations): a loose gyro-bias prior (the raw
turn-on σ) lets the filter chase the GPS velocity's noise with the bias, which doubled the
attitude error (docs/estimation.md, "the second increment").

The covariance is propagated every ``PREDICT_PERIOD_US`` (with Φ = I + FT + (FT)²/2), the
measurements are fused one scalar at a time (H selects a state, or a row for the heading),
each gated at ``GATE_SIGMA`` standard deviations. After a fusion the caller injects the
error estimate into the nominal state and the error state is zero again.
"""

from __future__ import annotations

import math

import numpy as np

STATES = 13
TH, VN, PN, BG, BA, BM = 0, 3, 5, 7, 10, 12   # first index of each block
PREDICT_PERIOD_US = 40_000                # covariance propagation at 25 Hz
GATE_SIGMA = 5.0

# noise (1σ), from simlink.sensors' magnitudes with margins for what the model leaves out
GYRO_NOISE_RAD_S_RT_HZ = 1.0e-3          # IMU 8.7e-4
ACCEL_NOISE_M_S2_RT_HZ = 0.05             # IMU 6.4e-3, plus the unmodelled (first-order integration)
GYRO_BIAS_WALK_RAD_S2_RT_HZ = 1.0e-4      # IMU 3.9e-5
ACCEL_BIAS_WALK_M_S3_RT_HZ = 1e-6
GPS_VEL_NOISE_M_S = 0.1                   # GPS 0.06-0.08 horizontal
GPS_POS_NOISE_M = 0.3                     # GPS 0.2
MAG_HEADING_NOISE_RAD = 0.01              # 0.029 per sample at 250 Hz, 0.006 over 25 (the bias is b_ψ)
MAG_HEADING_BIAS_RAD = 1e-3               # calibrated: no hard-iron residual (simlink.sensors)
MAG_HEADING_BIAS_WALK_RAD_S_RT_HZ = 1e-4
# initial uncertainty (after the alignment on the accelerometer and the magnetometer)
INIT_TILT_RAD = 4e-3                      # 30 ms of accelerometer: σ 0.037 m/s² over g
INIT_HEADING_RAD = 0.035                  # one magnetometer sample: σ 0.029 rad
INIT_VEL_M_S = 0.3
INIT_POS_M = 1.0
INIT_GYRO_BIAS_RAD_S = 1e-3               # calibrated at rest: turn-on residual σ 4e-4
INIT_ACCEL_BIAS_M_S2 = 1e-4


class InsFilter:
    """The error covariance and its updates; the caller owns the nominal state."""

    def __init__(self):
        self.P = np.diag(np.array([INIT_TILT_RAD] * 2 + [INIT_HEADING_RAD] + [INIT_VEL_M_S] * 2
                                  + [INIT_POS_M] * 2 + [INIT_GYRO_BIAS_RAD_S] * 3
                                  + [INIT_ACCEL_BIAS_M_S2] * 2 + [MAG_HEADING_BIAS_RAD]) ** 2)
        self.dx = np.zeros(STATES)
        self._eye = np.eye(STATES)
        self._F = np.zeros((STATES, STATES))
        self._F[PN, VN] = self._F[PN + 1, VN + 1] = 1.0
        self._q_rate = np.array([GYRO_NOISE_RAD_S_RT_HZ] * 3 + [ACCEL_NOISE_M_S2_RT_HZ] * 2 + [0.0] * 2
                                + [GYRO_BIAS_WALK_RAD_S2_RT_HZ] * 3 + [ACCEL_BIAS_WALK_M_S3_RT_HZ] * 2
                                + [MAG_HEADING_BIAS_WALK_RAD_S_RT_HZ]) ** 2
        self.rejected = 0

    def predict(self, rotation, force_ned, period_s: float) -> None:
        """Propagate the covariance over ``period_s`` with the body-to-NED ``rotation`` (rows)
        and the mean specific force ``force_ned`` of that period."""
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation
        fn, fe, fd = force_ned
        F = self._F
        # δθ̇ = −R δb_g
        F[0, 7], F[0, 8], F[0, 9] = -r00, -r01, -r02
        F[1, 7], F[1, 8], F[1, 9] = -r10, -r11, -r12
        F[2, 7], F[2, 8], F[2, 9] = -r20, -r21, -r22
        # δv̇ = −[f×] δθ − R δb_a (rows N, E; [f×] = [[0, −fd, fe], [fd, 0, −fn], [−fe, fn, 0]])
        F[3, 0], F[3, 1], F[3, 2] = 0.0, fd, -fe
        F[4, 0], F[4, 1], F[4, 2] = -fd, 0.0, fn
        F[3, 10], F[3, 11] = -r00, -r01
        F[4, 10], F[4, 11] = -r10, -r11
        ft = F * period_s
        phi = self._eye + ft + 0.5 * (ft @ ft)
        P = phi @ self.P @ phi.T
        P[np.diag_indices(STATES)] += self._q_rate * period_s
        self.P = 0.5 * (P + P.T)

    def fuse(self, h: np.ndarray | int, innovation: float, noise_var: float) -> float:
        """Fuse one scalar measurement with Jacobian ``h`` (a row, or the index of the one
        state it measures) and ``innovation`` (measured − predicted); returns the test ratio
        |y| / (GATE_SIGMA σ_y) (> 1: rejected, nothing changes)."""
        P = self.P
        if isinstance(h, int):
            ph = P[:, h].copy()
            s = float(ph[h]) + noise_var
            y = innovation - float(self.dx[h])
        else:
            ph = P @ h
            s = float(h @ ph) + noise_var
            y = innovation - float(h @ self.dx)
        ratio = float(abs(y) / (GATE_SIGMA * math.sqrt(s)))
        if not ratio <= 1.0:           # (also a NaN innovation)
            self.rejected += 1
            return ratio
        k = ph / s
        self.dx += k * y
        P -= np.outer(k, ph)
        self.P = 0.5 * (P + P.T)
        return ratio

    def take(self) -> np.ndarray:
        """The error estimate, for the caller to inject; the error state is zero again."""
        dx = self.dx
        self.dx = np.zeros(STATES)
        return dx

    def std(self, index: int) -> float:
        return math.sqrt(max(float(self.P[index, index]), 0.0))
