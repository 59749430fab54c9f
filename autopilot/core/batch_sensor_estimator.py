"""The batch twin of :class:`autopilot.core.sensor_estimator.SensorEstimator` (and of its
:class:`~autopilot.core.ins_filter.InsFilter`): N vehicles' estimators, one column each, for the
batch evaluator's sensor loop (:mod:`autopilot.tuning.batch_sensors`, docs/estimation.md). Pure.

Every operation is the scalar estimator's, on (N,) arrays in the same order, so a column is
the scalar estimator fed the same readings, bit for bit (``tests/unit/test_batch_sensors.py``):
the IMU checks (range, the bridge of a dropped sample), the quaternion with the alignment's
correction, the two ``LowPassFilter2p`` stages, the 10 ms strapdown and its ring of delayed
predictions, the 40 ms covariance (``np.matmul`` on the (N, 13, 13) stack: numpy calls the
same BLAS kernel per slice as for one matrix), the GPS's four gated scalar fusions on delayed
data, the magnetometer's heading and the barometer's complementary filter. The timing (which
step navigates, predicts, fuses) is the same for every column: the scalar's decisions that
depend on a vehicle's data (a gate, a rejected sample, a reset after rejections) are masks.

What is not batched, because it changes the flight's commander (a failsafe landing the batch
does not fly): a fault. A column whose estimator would raise one (``imu``: no usable IMU
sample for 50 ms; ``gps``: no fused fix for 1 s; ``baro``: the barometer rejected for 0.5 s)
is flagged in :attr:`BatchSensorEstimator.faulted` and the evaluator scores it as diverged.
The stuck-IMU check (ten exactly repeated float32 readings, which the noise never produces)
is left out.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.core import ins_filter as ins
from autopilot.core import sensor_estimator as se
from autopilot.core.ins_filter import BA, BG, BM, PN, PREDICT_PERIOD_US, STATES, TH, VN
from simlink.contract.geodesy import EARTH_RADIUS_M
from simlink.contract.wire import HilSensor

_tnew = tuple.__new__


class BatchInsFilter:
    """:class:`InsFilter` on N columns: ``P`` (N, 13, 13), ``dx`` (N, 13)."""

    def __init__(self, n: int):
        one = ins.InsFilter()
        self.P = np.broadcast_to(one.P, (n, STATES, STATES)).copy()
        self.dx = np.zeros((n, STATES))
        self._eye = one._eye
        self._q_rate = one._q_rate
        self._F = np.broadcast_to(one._F, (n, STATES, STATES)).copy()
        self._diag = np.diag_indices(STATES)

    def predict(self, r, force_ned, period_s: float) -> None:
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r
        fn, fe, fd = force_ned
        F = self._F
        F[:, 0, 7], F[:, 0, 8], F[:, 0, 9] = -r00, -r01, -r02
        F[:, 1, 7], F[:, 1, 8], F[:, 1, 9] = -r10, -r11, -r12
        F[:, 2, 7], F[:, 2, 8], F[:, 2, 9] = -r20, -r21, -r22
        F[:, 3, 0], F[:, 3, 1], F[:, 3, 2] = 0.0, fd, -fe
        F[:, 4, 0], F[:, 4, 1], F[:, 4, 2] = -fd, 0.0, fn
        F[:, 3, 10], F[:, 3, 11] = -r00, -r01
        F[:, 4, 10], F[:, 4, 11] = -r10, -r11
        ft = F * period_s
        phi = self._eye + ft + 0.5 * (ft @ ft)
        P = phi @ self.P @ phi.transpose(0, 2, 1)
        P[:, self._diag[0], self._diag[1]] += self._q_rate * period_s
        self.P = 0.5 * (P + P.transpose(0, 2, 1))

    def fuse(self, h, innovation, noise_var: float, active=None) -> np.ndarray:
        """:meth:`InsFilter.fuse` per column: ``h`` a state index, or ``"heading"`` (the
        magnetometer's row: +1 on the heading error, −1 on b_ψ; with exactly two ±1 entries the
        BLAS products are these differences, bit for bit). Columns where ``active`` is False
        (or the gate rejects) change nothing. Returns the test ratios (N,)."""
        P, dx = self.P, self.dx
        if h == "heading":
            ph = P[:, :, TH + 2] - P[:, :, BM]
            s = (ph[:, TH + 2] - ph[:, BM]) + noise_var
            y = innovation - (dx[:, TH + 2] - dx[:, BM])
        else:
            ph = P[:, :, h].copy()
            s = ph[:, h] + noise_var
            y = innovation - dx[:, h]
        ratio = np.abs(y) / (ins.GATE_SIGMA * np.sqrt(s))
        ok = ratio <= 1.0
        if active is not None:
            ok &= active
        k = ph / s[:, None]
        new_dx = dx + k * y[:, None]
        new_p = P - k[:, :, None] * ph[:, None, :]
        new_p = 0.5 * (new_p + new_p.transpose(0, 2, 1))
        if ok.all():
            self.dx, self.P = new_dx, new_p
        elif ok.any():
            self.dx = np.where(ok[:, None], new_dx, dx)
            self.P = np.where(ok[:, None, None], new_p, P)
        return ratio

    def take(self) -> np.ndarray:
        dx = self.dx
        self.dx = np.zeros_like(dx)
        return dx


# the quaternion's propagation as stacks: rows w, x, y, z of q ⊗ (0, ω) are a + b ± c with
# a = q[_QA]·ω[_WA], b = q[_QB]·ω[_WB], c = q[_QC]·ω[_WC]
_QA, _WA = np.array([1, 0, 0, 0]), np.array([0, 0, 1, 2])
_QB, _WB = np.array([2, 2, 3, 1]), np.array([1, 2, 0, 1])
_QC, _WC = np.array([3, 3, 1, 2]), np.array([2, 1, 2, 0])
_SIGN_C = np.array([1.0, -1.0, -1.0, -1.0])[:, None]
_SIGN_Q = np.array([-1.0, 1.0, 1.0, 1.0])[:, None]


def _wrap(angle):
    return np.remainder(angle + math.pi, 2.0 * math.pi) - math.pi


class BatchSensorEstimator:
    """N estimators; :meth:`update` once per step with the step's readings (float32 values, as
    the wire carries them). The controllers' inputs are on ``measured`` (4, N: down, roll,
    pitch, yaw), ``rates`` (4, N: vd and the Euler rates) and ``cos_angles`` (2, N: cos of the
    estimated roll and pitch), overwritten by the next update."""

    def __init__(self, config: se.EstimatorConfig, n: int):
        self.config, self.n = config, n
        self.measured, self.rates, self.cos_angles = np.empty((4, n)), np.empty((4, n)), np.empty((2, n))
        self.faulted = np.zeros(n, dtype=bool)
        self._t_us = None
        z = np.zeros
        self._aligning = True
        self.gyro_bias = z((3, n))
        self.accel_bias = z((2, n))
        self._corr = z((3, n))
        self.position, self.velocity = z((3, n)), z((3, n))
        self._acc_corr_d = z(n)
        self._force_int = z((3, n))
        self._offset = z((5, n))
        self._ring_t: list[int | None] = [None] * se.RING_STEPS
        self._ring: list[np.ndarray | None] = [None] * se.RING_STEPS
        self._ring_i = 0
        self._acc_sum = z((3, n))
        self._aux = None
        self._mag_sum = z((3, n))
        self._mag_count = 0
        self._mag_fused_us = None
        self._last_baro_us = None
        self._baro_rejected_since = np.full(n, -1.0)    # -1: not rejected
        self._gps_started = False
        self._gps_good_us = np.zeros(n)
        self._gps_rejections = np.zeros(n, dtype=int)
        self.gps_glitches = np.zeros(n, dtype=int)
        self.imu_rejected = np.zeros(n, dtype=int)
        self.ins: BatchInsFilter | None = None

    # -- the start -------------------------------------------------------------------------
    def _initialize(self, t_us, imu, mag, pressure_alt) -> None:
        """The scalar estimator's start, column by column (its own code: once per flight)."""
        n = self.n
        q, pos, lpf = np.empty((4, n)), np.empty(n), np.empty((12, n))
        for i in range(n):
            one = se.SensorEstimator(self.config)
            a = imu[:, i].tolist()
            m = mag[:, i].tolist()
            sensor = _tnew(HilSensor, (t_us, *a, *m, 0.0, 0.0, float(pressure_alt[i]), 0.0, 0x1FFF, 0))
            if not one._initialize(sensor):
                raise ValueError("batch sensor estimator: an unusable first IMU sample")
            q[:, i], pos[i], lpf[:, i] = one.q, one.position[2], one._lpf
            self._filters = one._filters
        self.q = q                                     # (4, N): w, x, y, z, body to NED
        self.position[2] = pos
        self._position_out = self.position.copy()
        self._velocity_out = np.zeros((3, n))
        self._t0_us = self._nav_us = t_us
        self._imu_good_us = np.full(n, float(t_us))
        self._last_accel = imu[0:3].copy()
        self._last_rates = np.zeros((3, n))
        self._lpf = (lpf[0::2][0:3], lpf[1::2][0:3], lpf[0::2][3:6], lpf[1::2][3:6])

    # -- the step --------------------------------------------------------------------------
    def update(self, t_us: int, imu: np.ndarray, fields: int, mag: np.ndarray,
               pressure_alt: np.ndarray, gps: dict | None = None) -> None:
        """``imu`` (6, N): accel then gyro (FRD); ``mag`` (3, N) and ``pressure_alt`` (N,) the
        last magnetometer and barometer readings (fresh when ``fields`` has their bits);
        ``gps``: ``lat``, ``lon``, ``alt``, ``vn``, ``ve`` (N,) of a fix due this step."""
        last = self._t_us
        if last is None:
            self._initialize(t_us, imu, mag, pressure_alt)
            dt = 0.0
        else:
            dt = (t_us - last) * 1e-6
            dt = 1e-5 if dt < 1e-5 else (0.05 if dt > 0.05 else dt)
        self._t_us = t_us
        ax, ay, az, gx, gy, gz = imu
        good = ((gx * gx + gy * gy + gz * gz < se.GYRO_RANGE_RAD_S ** 2)
                & (ax * ax + ay * ay + az * az < se.ACCEL_RANGE_M_S2 ** 2))
        good_all = bool(good.all())
        if good_all:
            self._last_accel = imu[0:3].copy()
            self._imu_good_us[:] = t_us
        else:
            bad = ~good
            self.imu_rejected += bad
            lr, bias = self._last_rates, self.gyro_bias
            gx, gy, gz = (np.where(bad, lr[i] + bias[i], g) for i, g in enumerate((gx, gy, gz)))
            la = self._last_accel
            ax, ay, az = (np.where(bad, la[i], a) for i, a in enumerate((ax, ay, az)))
            self._last_accel = np.where(bad, la, imu[0:3])
            self._imu_good_us[good] = t_us
            self.faulted |= t_us - self._imu_good_us > se.IMU_TIMEOUT_US

        rate = (imu[3:6] if good_all else np.stack((gx, gy, gz))) - self.gyro_bias
        w = rate + self._corr if self._aligning else rate
        # q ← q ⊗ (1, ω dt/2), the scalar's four sums of three products on (4, N) stacks:
        # (a + b) ± c with the sign as an exact factor, q ± h·sum likewise
        q = self.q
        total = q[_QA] * w[_WA]
        total += q[_QB] * w[_WB]
        total += _SIGN_C * (q[_QC] * w[_WC])
        total *= 0.5 * dt
        total *= _SIGN_Q
        self.q = q = q + total
        if good_all:
            self._acc_sum = self._acc_sum + imu[0:3] * dt
        else:
            self._acc_sum = self._acc_sum + np.stack((ax, ay, az)) * dt
        if fields & 0x1FC0:
            self._aux = (fields, pressure_alt.copy())
            if fields & 0x1C0:
                self._mag_sum = self._mag_sum + mag
                self._mag_count += 1
        if gps is not None or t_us - self._nav_us >= se.NAV_PERIOD_US or self._aligning:
            self._navigate(t_us, ax, ay, az, gps)
            q = self.q
        qw, qx, qy, qz = q

        # the two filters on the three axes at once (rows of (3, N): the same operations)
        b0, a1, a2, d0, e1, e2 = self._filters
        f0, f1, f2, f3 = self._lpf                     # delay lines d1, d2 of each filter
        if b0:
            k = rate - a1 * f0 - a2 * f1
            rate = b0 * (k + f0 + f0 + f1)
        else:
            k = f0
        if d0:
            j = rate - e1 * f2 - e2 * f3
            rate = d0 * (j + f2 + f2 + f3)
        else:
            j = f2
        self._lpf = (k, f0, j, f2)
        self._last_rates = rate
        p, qr, r = rate
        xx, yy = qx * qx, qy * qy
        r20 = 2.0 * (qx * qz - qw * qy)
        r21 = 2.0 * (qy * qz + qw * qx)
        r22 = 1.0 - 2.0 * (xx + yy)
        r20 = np.maximum(np.minimum(r20, 1.0), -1.0)
        cos2 = r21 * r21 + r22 * r22
        qs_rc = qr * r21 + r * r22
        m, rates = self.measured, self.rates
        m[0] = self._position_out[2]
        np.arctan2(r21, r22, m[1])
        np.arcsin(-r20, m[2])
        np.arctan2(2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (yy + qz * qz), m[3])
        rates[0] = self._velocity_out[2]
        rates[1] = p - qs_rc * r20 / cos2
        rates[2] = (qr * r22 - r * r21) / np.sqrt(cos2)
        rates[3] = qs_rc / cos2
        np.cos(m[1:3], self.cos_angles)

    def _navigate(self, t_us, ax, ay, az, gps) -> None:
        aux = self._aux
        self._aux = None
        fields = aux[0] if aux is not None else 0
        qw, qx, qy, qz = self.q
        nq = 1.0 / np.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        self.q = self.q * nq
        qw, qx, qy, qz = self.q
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = se.rotation_body_to_ned(qw, qx, qy, qz)
        period_s = (t_us - self._nav_us) * 1e-6
        self._nav_us = t_us
        sx, sy, sz = self._acc_sum
        self._acc_sum = np.zeros_like(self._acc_sum)
        ba = self.accel_bias
        sx = sx - ba[0] * period_s
        sy = sy - ba[1] * period_s
        dvn = r00 * sx + r01 * sy + r02 * sz
        dve = r10 * sx + r11 * sy + r12 * sz
        dvd = r20 * sx + r21 * sy + r22 * sz
        fi = self._force_int
        fi[0] += dvn
        fi[1] += dve
        fi[2] += dvd
        pos, vel = self.position, self.velocity
        vn, ve, vd = vel.copy()
        dvd = dvd + (self.config.gravity_m_s2 + self._acc_corr_d) * period_s
        pos[0] += (vn + 0.5 * dvn) * period_s
        pos[1] += (ve + 0.5 * dve) * period_s
        pos[2] += (vd + 0.5 * dvd) * period_s
        vel[0], vel[1], vel[2] = vn + dvn, ve + dve, vd + dvd
        off = self._offset
        i = self._ring_i = (self._ring_i + 1) % se.RING_STEPS
        self._ring_t[i] = t_us
        self._ring[i] = np.stack((pos[0] - off[0], pos[1] - off[1], pos[2] - off[2],
                                  vel[0] - off[3], vel[1] - off[4]))
        if self._aligning:
            if t_us - self._t0_us < se.ALIGN_S * 1e6:
                self._level(ax, ay, az, r20, r21, r22, t_us)
            else:
                self._aligning = False
                self._corr[...] = 0.0
                self.ins = BatchInsFilter(self.n)
                self._predicted = (t_us, fi.copy())
        else:
            if t_us - self._predicted[0] >= PREDICT_PERIOD_US:
                t0, f0 = self._predicted
                ps = (t_us - t0) * 1e-6
                self.ins.predict(((r00, r01, r02), (r10, r11, r12), (r20, r21, r22)),
                                 ((fi[0] - f0[0]) / ps, (fi[1] - f0[1]) / ps, (fi[2] - f0[2]) / ps), ps)
                self._predicted = (t_us, fi.copy())
            fused = None                       # per column, or None: none
            if gps is not None:
                fused = self._fuse_gps(gps, t_us)
            if self._mag_count and (self._mag_fused_us is None
                                    or t_us - self._mag_fused_us >= se.MAG_PERIOD_US):
                self._fuse_mag(t_us, r00, r01, r02, r10, r11, r12)
                fused = True
            if fused is True or (fused is not None and fused.all()):
                self._inject(None)
            elif fused is not None and fused.any():
                self._inject(fused)
        if fields & 0x1E00:
            self._fuse_baro(aux[1], t_us)
        if self._gps_started:
            self.faulted |= t_us - self._gps_good_us > se.GPS_TIMEOUT_S * 1e6
        self._position_out = pos.copy()
        self._velocity_out = vel.copy()

    def _level(self, ax, ay, az, r20, r21, r22, t_us) -> None:
        norm = np.sqrt(ax * ax + ay * ay + az * az)
        dx, dy, dz = -ax / norm, -ay / norm, -az / norm
        steps = max((t_us - self._t0_us) / 1000.0, 1.0)
        gain = 1.0 / (steps * 1e-3)
        new = np.stack((gain * (dy * r22 - dz * r21), gain * (dz * r20 - dx * r22),
                        gain * (dx * r21 - dy * r20)))
        self._corr = np.where(norm < 1.0, self._corr, new)

    def _fuse_mag(self, t_us, r00, r01, r02, r10, r11, r12) -> None:
        self._mag_fused_us = t_us
        count = self._mag_count
        mx, my, mz = self._mag_sum / count
        self._mag_sum = np.zeros_like(self._mag_sum)
        self._mag_count = 0
        mn = r00 * mx + r01 * my + r02 * mz
        me = r10 * mx + r11 * my + r12 * mz
        err = _wrap(self.config.mag_declination_rad - np.arctan2(me, mn))
        self.ins.fuse("heading", err, ins.MAG_HEADING_NOISE_RAD ** 2, mn * mn + me * me >= 1e-6)

    def _fuse_baro(self, pressure_alt, t_us: int) -> None:
        last = self._last_baro_us
        self._last_baro_us = t_us
        if last is None:
            return
        err = (self.config.home.altitude_amsl_m - pressure_alt) - self.position[2]
        rejected = np.abs(err) > se.BARO_GATE_M
        since = self._baro_rejected_since
        if rejected.any():
            self.faulted |= rejected & (since >= 0) & (t_us - since > se.BARO_FAULT_S * 1e6)
            self._baro_rejected_since = np.where(rejected & (since < 0), float(t_us), since)
        ok = ~rejected
        self._baro_rejected_since[ok] = -1.0
        self._vertical_correction(err, (t_us - last) * 1e-6, se.BARO_TAU_S, None if ok.all() else ok)

    def _vertical_correction(self, err, step_s: float, tau_s: float, mask) -> None:
        k1, k2, k3 = 3.0 / tau_s, 3.0 / (tau_s * tau_s), 1.0 / (tau_s * tau_s * tau_s)
        dp, dv = k1 * err * step_s, k2 * err * step_s
        pos2, vel2, off2 = self.position[2] + dp, self.velocity[2] + dv, self._offset[2] + dp
        acc = self._acc_corr_d + k3 * err * step_s
        if mask is not None:
            pos2, vel2 = np.where(mask, pos2, self.position[2]), np.where(mask, vel2, self.velocity[2])
            off2, acc = np.where(mask, off2, self._offset[2]), np.where(mask, acc, self._acc_corr_d)
        self.position[2], self.velocity[2], self._offset[2], self._acc_corr_d = pos2, vel2, off2, acc

    def _fuse_gps(self, gps: dict, t_us: int):
        """Per column: True where the fix was fused (gated), False where it was taken as it is
        (the first fix, or after ``GPS_RESET_REJECTIONS`` rejections in a row)."""
        home = self.config.home
        north = np.radians(gps["lat"] * 1e-7 - home.latitude_deg) * EARTH_RADIUS_M
        east = np.radians(gps["lon"] * 1e-7 - home.longitude_deg) * EARTH_RADIUS_M * home.cos_latitude
        vn_gps, ve_gps = gps["vn"] * 0.01, gps["ve"] * 0.01
        pn, pe, _, vn, ve = self._delayed(t_us - int(round(self.config.gps_delay_s * 1e6)))
        off = self._offset
        y = (vn_gps - (vn + off[3]), ve_gps - (ve + off[4]), north - (pn + off[0]), east - (pe + off[1]))
        if not self._gps_started:
            reset = np.ones(self.n, dtype=bool)
            self._gps_started = True
        else:
            reset = self._gps_rejections >= se.GPS_RESET_REJECTIONS
        if reset.any():
            self._shift_horizontal(y[2], y[3], y[0], y[1], None if reset.all() else reset)
            self._gps_good_us[reset] = t_us
            self._gps_rejections[reset] = 0
        active = ~reset
        if not active.any():
            return active
        f = self.ins.fuse
        vel_var, pos_var = ins.GPS_VEL_NOISE_M_S ** 2, ins.GPS_POS_NOISE_M ** 2
        ratios = (f(VN, y[0], vel_var, active), f(VN + 1, y[1], vel_var, active),
                  f(PN, y[2], pos_var, active), f(PN + 1, y[3], pos_var, active))
        glitch = active & (np.maximum(np.maximum(ratios[0], ratios[1]),
                                      np.maximum(ratios[2], ratios[3])) > 1.0)
        clean = active & ~glitch
        self.gps_glitches += glitch
        self._gps_rejections[glitch] += 1
        self._gps_rejections[clean] = 0
        self._gps_good_us[clean] = t_us
        return active

    def _shift_horizontal(self, dpn, dpe, dvn, dve, mask=None) -> None:
        if mask is not None:
            dpn, dpe, dvn, dve = (np.where(mask, d, 0.0) for d in (dpn, dpe, dvn, dve))
            keep = (self.position.copy(), self.velocity.copy(), self._offset.copy())
        pos, vel, off = self.position, self.velocity, self._offset
        se.shift_horizontal(pos, vel, off, dpn, dpe, dvn, dve)
        if mask is not None:           # (x + 0.0 is x but for the sign of a zero: keep it exact)
            for now, was in zip((pos, vel, off), keep):
                now[...] = np.where(mask, now, was)

    def _inject(self, mask) -> None:
        """The error estimate into the state (all columns, or those of ``mask``)."""
        dx = self.ins.take().T
        if mask is not None:
            keep = (self.q, self.position.copy(), self.velocity.copy(), self._offset.copy(),
                    self.gyro_bias.copy(), self.accel_bias.copy())
        dn, de, dd = 0.5 * dx[TH], 0.5 * dx[TH + 1], 0.5 * dx[TH + 2]
        qw, qx, qy, qz = self.q
        qw, qx, qy, qz = (qw - dn * qx - de * qy - dd * qz, qx + dn * qw + de * qz - dd * qy,
                          qy - dn * qz + de * qw + dd * qx, qz + dn * qy - de * qx + dd * qw)
        nq = 1.0 / np.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        self.q = np.stack((qw, qx, qy, qz)) * nq
        self._shift_horizontal(dx[PN], dx[PN + 1], dx[VN], dx[VN + 1])
        gmax, amax = se.GYRO_BIAS_MAX_RAD_S, se.ACCEL_BIAS_MAX_M_S2
        self.gyro_bias = np.clip(self.gyro_bias + dx[BG:BG + 3], -gmax, gmax)
        self.accel_bias = np.clip(self.accel_bias + dx[BA:BA + 2], -amax, amax)
        if mask is not None:
            q0, pos, vel, off, bg, ba = keep
            self.q = np.where(mask, self.q, q0)
            for now, was in zip((self.position, self.velocity, self._offset), (pos, vel, off)):
                now[...] = np.where(mask, now, was)
            self.gyro_bias = np.where(mask, self.gyro_bias, bg)
            self.accel_bias = np.where(mask, self.accel_bias, ba)

    def _delayed(self, t_us: int) -> np.ndarray:
        """:meth:`SensorEstimator._delayed` on the ring's times (the same for every column)."""
        times, ring, i = self._ring_t, self._ring, self._ring_i
        size = se.RING_STEPS
        newest = times[i]
        back = 0
        if newest > t_us and times[(i - 1) % size] is not None:
            step_us = newest - times[(i - 1) % size]
            back = min(int((newest - t_us) // max(step_us, 1)), size - 1)
        oldest = i
        while True:
            j = (i - back) % size
            if times[j] is None or back >= size:
                return ring[oldest]
            if times[j] <= t_us:
                later = times[(i - back + 1) % size]
                if back > 0 and later is not None and later <= t_us:
                    back -= 1
                    continue
                return ring[j]
            oldest = j
            back += 1
