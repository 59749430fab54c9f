"""The vehicle's own estimator (``SYS_EST_SRC`` = 1, sensors; docs/estimation.md). Pure.

It turns HIL_SENSOR (IMU every step, magnetometer and barometer at their rate) and HIL_GPS
(10 Hz, ``EKF2_GPS_DELAY`` late) into a :class:`VehicleEstimate`, one step at a time, in the
structure PX4's EKF2 has (a delayed fusion, an output at the IMU rate), kept cheap enough
for the lockstep's critical path:

* **every IMU sample** (plain Python): the quaternion is propagated with the gyro minus its
  estimated bias, and the horizontal velocity and position with the specific force rotated
  to NED minus the accelerometer's estimated bias (strapdown); each step's prediction goes
  into a ring, for the delayed GPS;
* **attitude, horizontal velocity and position, gyro and accelerometer biases**: corrected by
  the error-state Kalman filter of :mod:`autopilot.core.ins_filter`: its covariance at 50 Hz,
  the GPS's velocity and position (compared with the ring's prediction of ``EKF2_GPS_DELAY``
  earlier, the correction applied now) at 10 Hz, and the magnetometer's heading at 10 Hz;
  tilt is observable only through the GPS velocity (a multicopter's accelerometer reads its
  thrust, not gravity, in flight). For the first ``ALIGN_S`` the accelerometer is taken as
  gravity (at rest or in hover at start: the vehicle's attitude from the mean of its first
  samples);
* **altitude and vertical velocity**: a third-order complementary filter of the barometer's
  altitude and the vertical acceleration (its integral state is the accelerometer's vertical
  bias);
* **the controllers' rates**: gyro minus bias through PX4's two second-order Butterworth
  filters, IMU_GYRO_CUTOFF then IMU_DGYRO_CUTOFF (the D terms act on the rate in this cascade).

Bad input never reaches the state: a non-finite or saturated IMU sample is dropped (the last
good one is held), an IMU that repeats itself exactly is stuck (real noise never does), a GPS
fix without a 3D fix or with non-finite fields is dropped, a barometer altitude outside the
innovation gate is rejected. Persisting, each becomes a fault in :class:`EstimatorStatus`
(the commander's failsafe, :meth:`autopilot.vehicle.commander.Commander.on_estimator_faults`):
``imu`` (attitude invalid), ``gps`` (position invalid) and ``baro`` (height from the GPS from
then on).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from autopilot.core.control import VehicleEstimate
from autopilot.core.filters import Butterworth2
from autopilot.core.ins_filter import BA, BG, BM, PN, PREDICT_PERIOD_US, STATES, TH, VN, InsFilter
from autopilot.core.ins_filter import GPS_POS_NOISE_M as _GPS_POS_NOISE_M
from autopilot.core.ins_filter import GPS_VEL_NOISE_M_S as _GPS_VEL_NOISE_M_S
from autopilot.core.ins_filter import MAG_HEADING_NOISE_RAD as _MAG_NOISE_RAD
from simlink.contract.geodesy import Home, geodetic_e7_to_ned
from simlink.contract.wire import HilSensor

# -- the filter's constants (docs/estimation.md says where each comes from) ----------------
ALIGN_S = 0.03                 # accelerometer taken as gravity for this long after the start
NAV_PERIOD_US = 10_000         # navigation, barometer and filter at 100 Hz (the IMU's every sample)
MAG_PERIOD_US = 100_000        # heading fusion at 10 Hz
GYRO_BIAS_MAX_RAD_S = 0.05     # PX4's ATT_BIAS_MAX
ACCEL_BIAS_MAX_M_S2 = 0.4      # PX4's EKF2_ABL_LIM
BARO_TAU_S = 1.0               # vertical filter's time constant (triple pole at -1/τ)
GPS_HEIGHT_TAU_S = 3.0         # vertical filter's time constant on GPS height (baro fault)
# -- the checks ---------------------------------------------------------------------------
GYRO_RANGE_RAD_S = math.radians(2000.0)   # a typical MEMS gyro's full scale (±2000 °/s)
ACCEL_RANGE_M_S2 = 16.0 * 9.80665         # ... and accelerometer's (±16 g)
IMU_TIMEOUT_S = 0.05           # no usable IMU sample for this long: imu fault
IMU_TIMEOUT_US = int(IMU_TIMEOUT_S * 1e6)
IMU_STUCK_SAMPLES = 10         # identical consecutive readings: stuck
GPS_TIMEOUT_S = 1.0            # no usable fix for this long: gps fault (PX4's COM_POS_FS_DELAY)
GPS_RESET_REJECTIONS = 10      # fixes rejected in a row (1 s): a glitch that lasts, reset to GPS
BARO_GATE_M = 2.0              # a barometer altitude this far from the estimate is rejected
BARO_FAULT_S = 0.5             # rejected for this long: baro fault
RING_STEPS = 512               # predictions kept for the delayed GPS (≥ delay + GPS period)

# ESTIMATOR_STATUS flags (MAVLink ESTIMATOR_STATUS_FLAGS)
EST_ATTITUDE = 1
EST_VELOCITY_HORIZ = 2
EST_VELOCITY_VERT = 4
EST_POS_HORIZ_REL = 8
EST_POS_HORIZ_ABS = 16
EST_POS_VERT_ABS = 32
EST_GPS_GLITCH = 1024
EST_ACCEL_ERROR = 2048

_tnew = tuple.__new__


class GpsReading(NamedTuple):
    """A HIL_GPS message's fields, in its units (degE7, mm AMSL, cm/s)."""

    time_usec: int
    fix_type: int
    lat: int
    lon: int
    alt: int
    vn: int
    ve: int
    vd: int
    satellites_visible: int


class EstimatorStatus(NamedTuple):
    """What ESTIMATOR_STATUS reports, and the faults (a set of names: ``imu``, ``gps``,
    ``baro``) the commander acts on. Ratios are innovations over their gates (> 1: rejected)."""

    time_usec: int
    flags: int
    vel_ratio: float
    pos_horiz_ratio: float
    pos_vert_ratio: float
    mag_ratio: float
    pos_horiz_accuracy_m: float
    pos_vert_accuracy_m: float
    faults: frozenset[str]
    gyro_bias_frd_rad_s: tuple[float, float, float]


@dataclass(frozen=True)
class EstimatorConfig:
    """The params the estimator reads (names of params/estimator.yaml) and the vehicle."""

    gyro_cutoff_hz: float = 40.0          # IMU_GYRO_CUTOFF
    dgyro_cutoff_hz: float = 20.0         # IMU_DGYRO_CUTOFF
    gps_delay_s: float = 0.12             # EKF2_GPS_DELAY
    mag_declination_rad: float = math.radians(3.4)   # EKF2_MAG_DECL
    gravity_m_s2: float = 9.81
    home: Home = Home()
    # the airframe's, for coasting on the dynamics when the IMU fails
    inertia_frd_kg_m2: tuple[float, float, float] = (7.5e-3, 7.5e-3, 1.3e-2)
    motor_time_constant_s: float = 0.02


def rotation_body_to_ned(qw, qx, qy, qz) -> tuple:
    """The rotation matrix of the unit quaternion (w, x, y, z), row by row (r00, r01, .., r22):
    floats here, (N,) arrays in the batch twin (the same products and sums)."""
    xx, yy, zz = qx * qx, qy * qy, qz * qz
    xy, xz, yz, wx2, wy2, wz2 = qx * qy, qx * qz, qy * qz, qw * qx, qw * qy, qw * qz
    return (1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz2), 2.0 * (xz + wy2),
            2.0 * (xy + wz2), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx2),
            2.0 * (xz - wy2), 2.0 * (yz + wx2), 1.0 - 2.0 * (xx + yy))


def shift_horizontal(pos, vel, off, dpn, dpe, dvn, dve) -> None:
    """A horizontal position/velocity correction applied to the navigation state and to the
    output predictor's offsets (north, east of position; north, east of velocity), in place:
    lists of floats here, rows of (3, N) arrays in the batch twin (the same additions)."""
    pos[0] += dpn
    pos[1] += dpe
    vel[0] += dvn
    vel[1] += dve
    off[0] += dpn
    off[1] += dpe
    off[3] += dvn
    off[4] += dve

class SensorEstimator:
    """One vehicle's estimator; :meth:`update` once per HIL_SENSOR (the lockstep step)."""

    def __init__(self, config: EstimatorConfig = EstimatorConfig()):
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Back to before the first sample (a simulator restart)."""
        self._t_us: int | None = None
        self._t0_us = 0
        self._aligning = True
        self.q = (1.0, 0.0, 0.0, 0.0)       # body to NED
        self.gyro_bias = [0.0, 0.0, 0.0]
        self.accel_bias = [0.0, 0.0]         # body x, y (the vertical one is _acc_corr_d's)
        self._corr = [0.0, 0.0, 0.0]         # alignment's correction rates (body, rad/s)
        self.position = [0.0, 0.0, 0.0]      # NED
        self.velocity = [0.0, 0.0, 0.0]
        self._acc_corr_d = 0.0               # vertical filter's integral state (m/s²)
        self._force_int = [0.0, 0.0, 0.0]    # ∫ R f dt (NED): the filter's mean specific force
        self._predicted = None               # (t_us, ∫ R f dt) at the last covariance step
        self._covariance_due = None          # that step's InsFilter.predict arguments, not yet run
        self._offset = [0.0] * 5             # corrections since start: pn, pe, pd, vn, ve
        self._ring: list[tuple | None] = [None] * RING_STEPS
        self._ring_i = 0
        self._last_imu = (0.0, 0.0, 0.0, 0.0, 0.0, -self.config.gravity_m_s2)   # gyro, accel
        self._imu_repeats = 0
        self._acc_sum = (0.0, 0.0, 0.0)      # ∫ f dt in the body frame since _nav_us
        self._nav_us = 0
        self._aux: HilSensor | None = None
        self._position_out = (0.0, 0.0, 0.0)
        self._velocity_out = (0.0, 0.0, 0.0)
        self._imu_good_us = 0
        self._filters = (0.0,) * 6
        self._lpf = (0.0,) * 12
        self.ins: InsFilter | None = None
        self._mag_sum = [0.0, 0.0, 0.0]      # the magnetometer's samples since the last fusion (body)
        self._mag_count = 0
        self._mag_h = np.zeros(STATES)       # the heading's Jacobian: heading error and b_ψ
        self._mag_h[TH + 2], self._mag_h[BM] = 1.0, -1.0
        self._mag_fused_us: int | None = None
        self._last_rates = (0.0, 0.0, 0.0)   # the controllers' body rates at the last good step
        self._coast: list[float] | None = None   # body rates and lagged torques, IMU failed
        self._coast_us = 0
        self._gps_good_us: int | None = None
        self._gps_rejections = 0
        self._baro_rejected_since_us: int | None = None
        self._last_baro_us: int | None = None
        self.faults: set[str] = set()
        self.gps_glitches = 0
        self.imu_rejected = 0
        self._ratios = [0.0, 0.0, 0.0, 0.0]  # vel, pos horiz, pos vert, mag
        self._accuracy = [0.0, 0.0]          # EMA of the squared innovations: horizontal, vertical
        self.estimate: VehicleEstimate | None = None

    # -- the step ------------------------------------------------------------------------
    def update(self, sensor: HilSensor, gps: GpsReading | None = None, _atan2=math.atan2,
               _asin=math.asin, _sqrt=math.sqrt, _gr2=GYRO_RANGE_RAD_S ** 2,
               _ar2=ACCEL_RANGE_M_S2 ** 2, _estimate=VehicleEstimate) -> VehicleEstimate | None:
        """The estimate at ``sensor.time_usec`` (None until the first usable IMU sample).

        Every sample: the IMU checks, the attitude, the controllers' rates; every
        ``NAV_PERIOD_US`` (:meth:`_navigate`): the navigation, the barometer, the filter."""
        t_us, ax, ay, az, gx, gy, gz, _, _, _, _, _, _, _, fields, _ = sensor
        last = self._t_us
        if last is None:
            if not self._initialize(sensor):
                return None
            dt = 0.0
        else:
            dt = (t_us - last) * 1e-6
            dt = 1e-5 if dt < 1e-5 else (0.05 if dt > 0.05 else dt)
        self._t_us = t_us
        # the IMU checks: a NaN fails every comparison, so it fails the range test (the norm's:
        # any axis at full scale puts the norm there); noise never repeats a float exactly, so
        # a reading equal to the last one is suspect (_repeated counts how long)
        if gx * gx + gy * gy + gz * gz < _gr2 and ax * ax + ay * ay + az * az < _ar2:
            lg = self._last_imu
            self._last_imu = (gx, gy, gz, ax, ay, az)
            if gx == lg[0] or ax == lg[3]:
                self._repeated(gx, gy, gz, ax, ay, az, lg)
            elif self._imu_repeats:
                self._imu_repeats = 0
            if self._imu_repeats < IMU_STUCK_SAMPLES:
                self._imu_good_us = t_us
            else:
                self.imu_rejected += 1
        else:
            # bridged: the rates as last filtered (a held raw sample would carry its noise for
            # the whole gap), the accelerometer as last read
            self.imu_rejected += 1
            lr, bias = self._last_rates, self.gyro_bias
            gx, gy, gz = lr[0] + bias[0], lr[1] + bias[1], lr[2] + bias[2]
            ax, ay, az = self._last_imu[3:6]
        if t_us - self._imu_good_us > IMU_TIMEOUT_US:
            self.faults.add("imu")
            return self._frozen(t_us, sensor)

        qw, qx, qy, qz = self.q
        bgx, bgy, bgz = self.gyro_bias
        p, qr, r = gx - bgx, gy - bgy, gz - bgz
        if self._aligning:
            c = self._corr
            wx, wy, wz = p + c[0], qr + c[1], r + c[2]
        else:
            wx, wy, wz = p, qr, r
        # q ← q ⊗ (1, ω dt/2) (first order: at 1 kHz the error is ~1e-9 rad a step; the
        # norm is restored every NAV_PERIOD_US)
        h = 0.5 * dt
        self.q = qw, qx, qy, qz = (
            qw - h * (qx * wx + qy * wy + qz * wz), qx + h * (qw * wx + qy * wz - qz * wy),
            qy + h * (qw * wy + qz * wx - qx * wz), qz + h * (qw * wz + qx * wy - qy * wx))
        # the specific force, for the navigation (body, bias not yet removed; rotated every
        # NAV_PERIOD_US)
        s0, s1, s2 = self._acc_sum
        self._acc_sum = (s0 + ax * dt, s1 + ay * dt, s2 + az * dt)
        if fields & 0x1FC0:
            self._aux = sensor               # a magnetometer or barometer reading, for _navigate
            if fields & 0x1C0:
                self._mag_sample(sensor)
        if gps is not None or t_us - self._nav_us >= NAV_PERIOD_US or self._aligning:
            self._navigate(t_us, ax, ay, az, gps)
            qw, qx, qy, qz = self.q

        # the controllers' rates: PX4's gyro filter, then the D-term filter (direct form II,
        # b1 = 2 b0, b2 = b0 for a Butterworth low-pass)
        b0, a1, a2, d0, e1, e2 = self._filters
        f0, f1, f2, f3, f4, f5, f6, f7, f8, f9, f10, f11 = self._lpf
        if b0:
            k0 = p - a1 * f0 - a2 * f1
            k1 = qr - a1 * f2 - a2 * f3
            k2 = r - a1 * f4 - a2 * f5
            p = b0 * (k0 + f0 + f0 + f1)
            qr = b0 * (k1 + f2 + f2 + f3)
            r = b0 * (k2 + f4 + f4 + f5)
        else:
            k0, k1, k2 = f0, f2, f4
        if d0:
            j0 = p - e1 * f6 - e2 * f7
            j1 = qr - e1 * f8 - e2 * f9
            j2 = r - e1 * f10 - e2 * f11
            p = d0 * (j0 + f6 + f6 + f7)
            qr = d0 * (j1 + f8 + f8 + f9)
            r = d0 * (j2 + f10 + f10 + f11)
        else:
            j0, j1, j2 = f6, f8, f10
        self._lpf = (k0, f0, k1, f2, k2, f4, j0, f6, j1, f8, j2, f10)
        self._last_rates = (p, qr, r)
        # Euler angles and rates from the rotation (quaternion_to_euler, body_rates_to_euler_rates,
        # with sφ cθ = r21, cφ cθ = r22, sθ = −r20)
        xx, yy = qx * qx, qy * qy
        r20 = 2.0 * (qx * qz - qw * qy)
        r21 = 2.0 * (qy * qz + qw * qx)
        r22 = 1.0 - 2.0 * (xx + yy)
        r20 = r20 if r20 < 1.0 else 1.0
        r20 = r20 if r20 > -1.0 else -1.0
        cos2 = r21 * r21 + r22 * r22              # cos²θ
        qs_rc = qr * r21 + r * r22                # (q sφ + r cφ) cθ
        est = self.estimate = _tnew(_estimate, (
            t_us, self._position_out, self._velocity_out,
            (_atan2(r21, r22), _asin(-r20), _atan2(2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (yy + qz * qz))),
            (p - qs_rc * r20 / cos2, (qr * r22 - r * r21) / _sqrt(cos2), qs_rc / cos2)))
        return est

    def _repeated(self, gx, gy, gz, ax, ay, az, last) -> None:
        """A reading that may repeat the last one: counted if the gyro or the accelerometer
        repeats all three axes (a stuck sensor), else the count starts over."""
        if (gx == last[0] and gy == last[1] and gz == last[2]) or (ax == last[3] and ay == last[4]
                                                                  and az == last[5]):
            self._imu_repeats += 1
        else:
            self._imu_repeats = 0

    def _navigate(self, t_us, ax, ay, az, gps) -> None:
        """Every NAV_PERIOD_US (and at a GPS fix): the quaternion's norm, the strapdown
        navigation over the period (the summed specific force rotated with the attitude now),
        the ring, the barometer, the filter's covariance and its fusions."""
        aux = self._aux
        self._aux = None
        fields = aux.fields_updated if aux is not None else 0
        qw, qx, qy, qz = self.q
        n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        self.q = qw, qx, qy, qz = qw * n, qx * n, qy * n, qz * n
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_body_to_ned(qw, qx, qy, qz)
        period_s = (t_us - self._nav_us) * 1e-6
        self._nav_us = t_us
        sx, sy, sz = self._acc_sum
        self._acc_sum = (0.0, 0.0, 0.0)
        ba = self.accel_bias
        sx -= ba[0] * period_s
        sy -= ba[1] * period_s
        dvn = r00 * sx + r01 * sy + r02 * sz
        dve = r10 * sx + r11 * sy + r12 * sz
        dvd = r20 * sx + r21 * sy + r22 * sz
        fi = self._force_int
        fi[0] += dvn
        fi[1] += dve
        fi[2] += dvd
        pos, vel = self.position, self.velocity
        vn, ve, vd = vel
        dvd += (self.config.gravity_m_s2 + self._acc_corr_d) * period_s
        # (trapezoidal position: the velocity change spread over the period)
        pos[0] += (vn + 0.5 * dvn) * period_s
        pos[1] += (ve + 0.5 * dve) * period_s
        pos[2] += (vd + 0.5 * dvd) * period_s
        vel[0], vel[1], vel[2] = vn + dvn, ve + dve, vd + dvd
        off = self._offset
        i = self._ring_i = (self._ring_i + 1) % RING_STEPS
        self._ring[i] = (t_us, pos[0] - off[0], pos[1] - off[1], pos[2] - off[2], vel[0] - off[3],
                         vel[1] - off[4])
        if self._aligning:
            if t_us - self._t0_us < ALIGN_S * 1e6:
                self._level(ax, ay, az, r20, r21, r22, t_us)
            else:
                self._aligning = False
                c = self._corr
                c[0] = c[1] = c[2] = 0.0
                self.ins = InsFilter()
                self._predicted = (t_us, (fi[0], fi[1], fi[2]))
        else:
            if t_us - self._predicted[0] >= PREDICT_PERIOD_US:
                self._predict(t_us, ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22)))
            fused = False
            if gps is not None:
                self.background()           # the covariance first
                fused = self._fuse_gps(gps, t_us)
            if self._mag_count and (self._mag_fused_us is None
                                    or t_us - self._mag_fused_us >= MAG_PERIOD_US):
                self.background()
                self._fuse_mag(t_us, r00, r01, r02, r10, r11, r12, r20, r21, r22)
                fused = True
            if fused:
                self._inject()
        if fields & 0x1E00:
            self._fuse_baro(aux.pressure_alt, t_us)
        if self._gps_good_us is not None and t_us - self._gps_good_us > GPS_TIMEOUT_S * 1e6:
            self.faults.add("gps")
        self._position_out = (pos[0], pos[1], pos[2])
        self._velocity_out = (vel[0], vel[1], vel[2])

    # -- start and the frozen estimate ---------------------------------------------------
    def _initialize(self, sensor: HilSensor) -> bool:
        """Attitude from the first usable sample: tilt from the accelerometer (gravity at
        rest or in hover), heading from the magnetometer; altitude from the barometer."""
        ax, ay, az = sensor.xacc, sensor.yacc, sensor.zacc
        values = (ax, ay, az, sensor.xgyro, sensor.ygyro, sensor.zgyro, sensor.xmag, sensor.ymag,
                  sensor.zmag, sensor.pressure_alt)
        if not all(math.isfinite(v) for v in values) or ax * ax + ay * ay + az * az < 1.0:
            return False
        roll = math.atan2(-ay, -az)
        pitch = math.atan2(ax, math.hypot(ay, az))
        # the field in the heading frame (roll and pitch undone), its heading vs the declination
        sr, cr, sp, cp = math.sin(roll), math.cos(roll), math.sin(pitch), math.cos(pitch)
        mx, my, mz = sensor.xmag, sensor.ymag, sensor.zmag
        hx = cp * mx + sp * sr * my + sp * cr * mz
        hy = cr * my - sr * mz
        yaw = _wrap(self.config.mag_declination_rad - math.atan2(hy, hx))
        cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
        cp2, sp2 = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
        cr2, sr2 = math.cos(0.5 * roll), math.sin(0.5 * roll)
        self.q = (cr2 * cp2 * cy + sr2 * sp2 * sy, sr2 * cp2 * cy - cr2 * sp2 * sy,
                  cr2 * sp2 * cy + sr2 * cp2 * sy, cr2 * cp2 * sy - sr2 * sp2 * cy)
        self.position = [0.0, 0.0, self.config.home.altitude_amsl_m - sensor.pressure_alt]
        self._position_out = tuple(self.position)
        self._t0_us = self._imu_good_us = self._nav_us = sensor.time_usec
        self._last_imu = (sensor.xgyro, sensor.ygyro, sensor.zgyro, ax, ay, az)
        sample_hz = 1000.0      # the IMU's rate on our link (one HIL_SENSOR per 1 ms step)
        gyro = Butterworth2(sample_hz, self.config.gyro_cutoff_hz)
        dgyro = Butterworth2(sample_hz, self.config.dgyro_cutoff_hz)
        self._filters = (gyro.b0, gyro.a1, gyro.a2, dgyro.b0, dgyro.a1, dgyro.a2)
        lpf = []
        for flt in (gyro, dgyro):
            for rate in (sensor.xgyro, sensor.ygyro, sensor.zgyro):
                lpf += [flt.steady_state(rate)] * 2
        self._lpf = tuple(lpf)
        return True

    def _frozen(self, t_us: int, sensor: HilSensor) -> VehicleEstimate | None:
        """With the IMU failed, a best effort for a descent: the attitude coasts on the rigid
        body's dynamics (:meth:`coast`: the last body rates, changed by the torques the
        controllers command), the altitude is the barometer's alone, the horizontal position
        and velocity are as last estimated."""
        est = self.estimate
        if est is None:
            return None
        if self._coast is None:                       # the failure's first step
            self._coast = [self._last_rates[0], self._last_rates[1], self._last_rates[2], 0.0, 0.0, 0.0]
            self._coast_us = t_us
        p, qr, r = self._coast[0:3]
        dt = min((t_us - self._coast_us) * 1e-6, 0.05)
        self._coast_us = t_us
        qw, qx, qy, qz = self.q
        h = 0.5 * dt
        qw, qx, qy, qz = (qw - h * (qx * p + qy * qr + qz * r), qx + h * (qw * p + qy * r - qz * qr),
                          qy + h * (qw * qr + qz * p - qx * r), qz + h * (qw * r + qx * qr - qy * p))
        n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        self.q = qw, qx, qy, qz = qw * n, qx * n, qy * n, qz * n
        pos, vel = self.position, self.velocity
        if sensor.fields_updated & 0x1E00 and math.isfinite(sensor.pressure_alt):
            down = self.config.home.altitude_amsl_m - sensor.pressure_alt
            last = self._last_baro_us
            if last is not None and t_us > last:
                step_s = (t_us - last) * 1e-6
                gain = step_s / (step_s + 0.2)         # 0.2 s: smooths the baro noise
                new_down = pos[2] + gain * (down - pos[2])
                vel[2] += gain * ((new_down - pos[2]) / step_s - vel[2])
                pos[2] = new_down
            self._last_baro_us = t_us
        self._position_out = (pos[0], pos[1], pos[2])
        self._velocity_out = (0.0, 0.0, vel[2])
        roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
        pitch = math.asin(max(-1.0, min(1.0, 2.0 * (qw * qy - qz * qx))))
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        sr, cr, cp = math.sin(roll), math.cos(roll), math.cos(pitch)
        rates = (p + (qr * sr + r * cr) * math.tan(pitch), qr * cr - r * sr, (qr * sr + r * cr) / cp)
        est = self.estimate = _tnew(VehicleEstimate, (t_us, self._position_out, self._velocity_out,
                                                      (roll, pitch, yaw), rates))
        return est

    def coast(self, torque_frd_nm, dt_s: float) -> None:
        """The torques the controllers commanded this step (with the IMU failed): the body rates
        of :meth:`_frozen` follow them through the motors' lag (ω̇ = τ / I, gyroscopic terms
        left out)."""
        coast = self._coast
        if coast is None:
            return
        lag = min(dt_s / self.config.motor_time_constant_s, 1.0)
        inertia = self.config.inertia_frd_kg_m2
        for i in range(3):
            coast[3 + i] += (torque_frd_nm[i] - coast[3 + i]) * lag
            coast[i] += coast[3 + i] / inertia[i] * dt_s

    # -- corrections ---------------------------------------------------------------------
    def _level(self, ax, ay, az, r20, r21, r22, t_us) -> None:
        """Alignment: the accelerometer's direction as gravity's (Mahony), with the gain of a
        running mean (1/n per sample), so the start is the mean of the first samples."""
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        if norm < 1.0:
            return
        # measured down (−f/|f|) × estimated down (R's third row), body frame
        dx, dy, dz = -ax / norm, -ay / norm, -az / norm
        # (called every sample while aligning)
        steps = max((t_us - self._t0_us) / 1000.0, 1.0)
        gain = 1.0 / (steps * 1e-3)
        c = self._corr
        c[0], c[1], c[2] = (gain * (dy * r22 - dz * r21), gain * (dz * r20 - dx * r22),
                            gain * (dx * r21 - dy * r20))

    def _predict(self, t_us: int, rotation) -> None:
        """The filter's covariance over the time since its last step, with the mean specific
        force of that time: its arguments now, the propagation itself before the covariance
        is next used (a fusion) or in :meth:`background`, whichever comes first. Nothing of
        this step's estimate needs it, so the vehicle runs it after its answer is sent; the
        filter sees the same operations in the same order either way."""
        self.background()
        t0, f0 = self._predicted
        fi = self._force_int
        period_s = (t_us - t0) * 1e-6
        self._covariance_due = (rotation, ((fi[0] - f0[0]) / period_s, (fi[1] - f0[1]) / period_s,
                                           (fi[2] - f0[2]) / period_s), period_s)
        self._predicted = (t_us, (fi[0], fi[1], fi[2]))

    def background(self) -> None:
        """The work of the last :meth:`update` that its estimate did not need (the covariance
        propagation): the flight stack calls this after the step's answer is sent."""
        due = self._covariance_due
        if due is not None:
            self._covariance_due = None
            self.ins.predict(*due)

    def _mag_sample(self, sensor: HilSensor) -> None:
        mx, my, mz = sensor.xmag, sensor.ymag, sensor.zmag
        if math.isfinite(mx) and math.isfinite(my) and math.isfinite(mz):
            acc = self._mag_sum
            acc[0] += mx
            acc[1] += my
            acc[2] += mz
            self._mag_count += 1

    def _fuse_mag(self, t_us, r00, r01, r02, r10, r11, r12, r20, r21, r22) -> None:
        """The heading of the magnetometer's field, rotated to NED with the estimate, against
        the declination, as EKF2's heading fusion (the mean of the samples since the last
        fusion, 25 at 250 Hz: a fifth of one sample's noise): it observes the heading error (and the
        hard-iron offset b_ψ), never the tilt, so a biased magnetometer cannot tilt the
        estimate (a tilt error does turn the tilt-compensated field, by tan(inclination) ≈ 2
        times itself: the GPS keeps the tilt small)."""
        self._mag_fused_us = t_us
        acc, count = self._mag_sum, self._mag_count
        mx, my, mz = acc[0] / count, acc[1] / count, acc[2] / count     # their mean: 25 samples
        acc[0] = acc[1] = acc[2] = 0.0
        self._mag_count = 0
        mn = r00 * mx + r01 * my + r02 * mz
        me = r10 * mx + r11 * my + r12 * mz
        if mn * mn + me * me < 1e-6:
            return
        err = _wrap(self.config.mag_declination_rad - math.atan2(me, mn))
        self._ratios[3] = self.ins.fuse(self._mag_h, err, _MAG_NOISE_RAD ** 2)

    def _fuse_baro(self, pressure_alt_m: float, t_us: int) -> None:
        last = self._last_baro_us
        self._last_baro_us = t_us
        if last is None or not math.isfinite(pressure_alt_m) or "baro" in self.faults:
            return
        err = (self.config.home.altitude_amsl_m - pressure_alt_m) - self.position[2]
        self._ratios[2] = abs(err) / BARO_GATE_M
        if abs(err) > BARO_GATE_M:
            if self._baro_rejected_since_us is None:
                self._baro_rejected_since_us = t_us
            elif t_us - self._baro_rejected_since_us > BARO_FAULT_S * 1e6:
                self.faults.add("baro")
            return
        self._baro_rejected_since_us = None
        self._vertical_correction(err, (t_us - last) * 1e-6, BARO_TAU_S)
        self._accuracy[1] += 0.01 * (err * err - self._accuracy[1])

    def _vertical_correction(self, err: float, step_s: float, tau_s: float) -> None:
        """The third-order complementary filter's correction for a height innovation ``err``
        (measured down − estimated down) over ``step_s``: a triple pole at −1/τ."""
        k1, k2, k3 = 3.0 / tau_s, 3.0 / (tau_s * tau_s), 1.0 / (tau_s * tau_s * tau_s)
        dp, dv = k1 * err * step_s, k2 * err * step_s
        self.position[2] += dp
        self.velocity[2] += dv
        self._offset[2] += dp
        self._acc_corr_d += k3 * err * step_s

    def _fuse_gps(self, gps: GpsReading, t_us: int) -> bool:
        """The fix against the prediction of EKF2_GPS_DELAY ago; True if it was fused."""
        if gps.fix_type < 3:
            return False
        north, east, down = geodetic_e7_to_ned(gps.lat, gps.lon, gps.alt, self.config.home)
        vn_gps, ve_gps = gps.vn * 0.01, gps.ve * 0.01
        if not all(math.isfinite(v) for v in (north, east, down, vn_gps, ve_gps)):
            return False
        entry = self._delayed(t_us - int(round(self.config.gps_delay_s * 1e6)))
        off = self._offset
        _, pn, pe, pd, vn, ve = entry
        y = (vn_gps - (vn + off[3]), ve_gps - (ve + off[4]), north - (pn + off[0]), east - (pe + off[1]))
        if self._gps_good_us is None or self._gps_rejections >= GPS_RESET_REJECTIONS:
            # the first fix, or one after a glitch that lasted: taken as it is
            self._shift_horizontal(y[2], y[3], y[0], y[1])
            self._gps_good_us = t_us
            self._gps_rejections = 0
            self.faults.discard("gps")
            return False
        ins = self.ins
        ratios = [ins.fuse(VN, y[0], _GPS_VEL_NOISE_M_S ** 2), ins.fuse(VN + 1, y[1], _GPS_VEL_NOISE_M_S ** 2),
                  ins.fuse(PN, y[2], _GPS_POS_NOISE_M ** 2), ins.fuse(PN + 1, y[3], _GPS_POS_NOISE_M ** 2)]
        self._ratios[0], self._ratios[1] = max(ratios[0:2]), max(ratios[2:4])
        if max(ratios) > 1.0:
            self.gps_glitches += 1
            self._gps_rejections += 1
        else:
            self._gps_rejections = 0
            self._gps_good_us = t_us
            self.faults.discard("gps")
        self._accuracy[0] += 0.05 * (y[2] * y[2] + y[3] * y[3] - self._accuracy[0])
        if "baro" in self.faults:
            self._vertical_correction(down - (pd + off[2]), 0.1, GPS_HEIGHT_TAU_S)
        return True

    def _shift_horizontal(self, dpn: float, dpe: float, dvn: float, dve: float) -> None:
        shift_horizontal(self.position, self.velocity, self._offset, dpn, dpe, dvn, dve)

    def _inject(self) -> None:
        """The filter's error estimate into the state: the attitude rotated by δθ (NED), the
        velocity, position and biases shifted."""
        dx = self.ins.take().tolist()       # Python floats: numpy scalars would slow every step
        dn, de, dd = 0.5 * dx[TH], 0.5 * dx[TH + 1], 0.5 * dx[TH + 2]
        qw, qx, qy, qz = self.q
        qw, qx, qy, qz = (qw - dn * qx - de * qy - dd * qz, qx + dn * qw + de * qz - dd * qy,
                          qy - dn * qz + de * qw + dd * qx, qz + dn * qy - de * qx + dd * qw)
        n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        self.q = (qw * n, qx * n, qy * n, qz * n)
        self._shift_horizontal(dx[PN], dx[PN + 1], dx[VN], dx[VN + 1])
        bias = self.gyro_bias
        for i in range(3):
            bias[i] = _clamp(bias[i] + dx[BG + i], GYRO_BIAS_MAX_RAD_S)
        ba = self.accel_bias
        for i in range(2):
            ba[i] = _clamp(ba[i] + dx[BA + i], ACCEL_BIAS_MAX_M_S2)

    def _delayed(self, t_us: int):
        """The ring's prediction at ``t_us`` (the latest at or before it; the oldest kept if
        none is that old: before the start the vehicle was where it started)."""
        ring, i = self._ring, self._ring_i
        newest = ring[i]
        back = 0
        if newest[0] > t_us and ring[(i - 1) % RING_STEPS] is not None:
            step_us = newest[0] - ring[(i - 1) % RING_STEPS][0]
            back = min(int((newest[0] - t_us) // max(step_us, 1)), RING_STEPS - 1)
        oldest = newest
        # the jump assumes a steady step; walk from there to the exact entry
        while True:
            entry = ring[(i - back) % RING_STEPS]
            if entry is None or back >= RING_STEPS:
                return oldest
            if entry[0] <= t_us:
                later = ring[(i - back + 1) % RING_STEPS]
                if back > 0 and later is not None and later[0] <= t_us:
                    back -= 1
                    continue
                return entry
            oldest = entry
            back += 1

    # -- reports -------------------------------------------------------------------------
    def status(self) -> EstimatorStatus:
        faults = frozenset(self.faults)
        flags = 0
        if "imu" not in faults and self.estimate is not None:
            flags |= EST_ATTITUDE | EST_VELOCITY_VERT | EST_POS_VERT_ABS
            if "gps" not in faults and self._gps_good_us is not None:
                flags |= EST_VELOCITY_HORIZ | EST_POS_HORIZ_REL | EST_POS_HORIZ_ABS
        if self._ratios[1] > 1.0 or self._ratios[0] > 1.0:
            flags |= EST_GPS_GLITCH
        if "imu" in faults:
            flags |= EST_ACCEL_ERROR
        vel, pos_h, pos_v, mag = self._ratios
        return EstimatorStatus(self._t_us or 0, flags, vel, pos_h, pos_v, mag,
                               math.sqrt(self._accuracy[0]), math.sqrt(self._accuracy[1]), faults,
                               (self.gyro_bias[0], self.gyro_bias[1], self.gyro_bias[2]))


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _clamp(value: float, limit: float) -> float:
    return limit if value > limit else (-limit if value < -limit else value)
