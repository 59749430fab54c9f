"""Our UDP link's sensor mode (SPEC §14, docs/estimation.md): what the vehicle's sensors report,
from the models of :mod:`simlink.sensors` (the ones ``quad-sim --px4`` serves), as HIL_SENSOR
every physics step and HIL_GPS at the GPS rate. Pure: no I/O.

Per physics step k (t_k = k·dt):

* the IMU is sampled once, at t_k, from the true specific force and body rates
  (:meth:`Simulator.true_imu`): truth + turn-on bias + bias walk + white noise, the gyro and
  accelerometer of every HIL_SENSOR (1 kHz at dt = 1 ms);
* the magnetometer and the barometer are read every ``MAG_BARO_PERIOD_US`` (4 ms: 250 Hz, the
  rate the PX4 link reads them at); between readings HIL_SENSOR repeats the last values and
  ``fields_updated`` leaves their bits out, as PX4's ``simulator_mavlink`` expects;
* the GPS receiver sees the truth of every step and reports, at 10 Hz on multiples of 100 ms,
  the truth of 120 ms earlier plus noise (:class:`simlink.sensors.GpsModel`);
* the scenario's ``sensor_faults`` (:data:`simlink.contract.scenario.SENSOR_FAULTS`) are applied to
  what is reported (the models run on underneath, so their draws do not depend on a fault).

Ground truth never reaches the vehicle in this mode: it stays in the simulator's truth record.
The draws come from :func:`simlink.sensors.sensor_generators` (the flight's seed), so the same
seed gives the same readings.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from simlink.contract.frames import euler_to_quaternion
from simlink.contract.wire import HilSensor, Mavlink2Encoder
from simlink.sensors import (
    BaroModel,
    GpsFix,
    GpsModel,
    ImuModel,
    MagModel,
    SensorParams,
    isa_pressure_pa,
    sensor_generators,
)
from simlink.simulator import Simulator

_tnew = tuple.__new__      # a NamedTuple built without its Python-level __new__ (every step)
MAG_BARO_PERIOD_US = 4000
GYRO_FULL_SCALE_RAD_S = math.radians(2000.0)    # what a saturated IMU reads
ACCEL_FULL_SCALE_M_S2 = 16.0 * 9.80665
# HIL_SENSOR fields_updated bits (MAVLink HIL_SENSOR_UPDATED_FLAGS)
IMU_FIELDS = 0x3F          # xacc .. zgyro
MAG_FIELDS = 0x1C0         # xmag, ymag, zmag
BARO_FIELDS = 0x1E00       # abs_pressure, diff_pressure, pressure_alt, temperature


class SensorFrames:
    """The sensors of one :class:`Simulator`'s vehicle ("+" frame, FRD), read once per step."""

    def __init__(self, sim: Simulator, sensors: SensorParams = SensorParams()):
        sensors.check_noisy()
        self.sim = sim
        self.params = sensors
        imu_rng, mag_rng, baro_rng, gps_rng = sensor_generators(sim.scenario.seed)
        period_s = MAG_BARO_PERIOD_US * 1e-6
        self.imu = ImuModel(sensors.imu, imu_rng, sim.dt_s)
        self.mag = MagModel(sensors.mag, mag_rng, period_s)
        self.baro = BaroModel(sensors.baro, baro_rng, period_s)
        self.gps = GpsModel(sensors.gps, gps_rng, sim.home)
        self._mag_baro = None      # (mag, baro) of the last reading
        self._gps_mav = None       # pymavlink's encoder for HIL_GPS
        self._stuck = None         # the IMU reading a stuck IMU repeats
        self.gps_fixes = 0
        self._pushed_us = None     # the time of the last truth pushed to the GPS
        self._ahead = False        # background() is in use
        self._fix_ahead = None     # (time, fix or None) of the next step, by background()
        self._gps_frame_ahead = None   # (time, sequence number, HIL_GPS frame) of that fix

    def read(self) -> tuple[HilSensor, GpsFix | None]:
        """The sensors at the simulator's current time: HIL_SENSOR, and a HIL_GPS fix if one is
        due (else None). Call once per step, before :meth:`Simulator.step`."""
        sim = self.sim
        t_us = sim.time_usec
        fx, fy, fz, p, q, r = sim.true_imu()
        ax, ay, az, gx, gy, gz = self.imu.sample((fx, fy, fz), (p, q, r))
        fields = IMU_FIELDS
        if self._mag_baro is None or t_us % MAG_BARO_PERIOD_US == 0:
            s = sim.state
            self._mag_baro = (self.mag.read(euler_to_quaternion(s[6], s[7], s[8])),
                              self.baro.read(sim.home.altitude_amsl_m - s[2]))
            fields |= MAG_FIELDS | BARO_FIELDS
        (mx, my, mz), baro = self._mag_baro
        pressure_alt, pressure_hpa = baro.pressure_altitude_m, baro.abs_pressure_hpa
        s = sim.state
        gps = self.gps
        ahead = self._fix_ahead
        if ahead is not None:
            self._fix_ahead = None
            if ahead[0] != t_us:
                raise RuntimeError("background() must be followed by exactly one Simulator.step")
            fix = ahead[1]
        else:
            # (with background() in use, it pushes this step's truth after the datagram is
            # sent: a fix reads truth at least a step old)
            if self._pushed_us != t_us and (self._pushed_us is None or not self._ahead
                                            or gps.delay_us < sim.dt_us):
                self._pushed_us = t_us
                gps.push_ned(t_us, s[0], s[1], s[2], s[3], s[4], s[5])
            fix = gps.read(t_us) if gps.due(t_us) else None
        faults = sim.scenario.sensor_faults
        if faults:
            t_s = sim.time_s
            for fault in faults:
                if not fault.active(t_s):
                    continue
                kind = (fault.sensor, fault.kind)
                if kind == ("imu", "nan"):
                    ax = ay = az = gx = gy = gz = math.nan
                elif kind == ("imu", "stuck"):
                    if self._stuck is None:
                        self._stuck = (ax, ay, az, gx, gy, gz)
                    ax, ay, az, gx, gy, gz = self._stuck
                elif kind == ("imu", "saturate"):
                    ax, ay, az = (math.copysign(ACCEL_FULL_SCALE_M_S2, v) for v in (ax, ay, az))
                    gx, gy, gz = (math.copysign(GYRO_FULL_SCALE_RAD_S, v) for v in (gx, gy, gz))
                elif kind == ("gps", "loss"):
                    fix = None
                elif kind == ("baro", "step"):
                    pressure_alt += fault.value_m
                    pressure_hpa = isa_pressure_pa(pressure_alt) * 0.01
        if fix is not None:
            self.gps_fixes += 1
        sensor = _tnew(HilSensor, (t_us, ax, ay, az, gx, gy, gz, mx, my, mz, pressure_hpa,
                                   baro.diff_pressure_hpa, pressure_alt, baro.temperature_c, fields, 0))
        return sensor, fix

    def background(self, encoder: Mavlink2Encoder | None = None) -> None:
        """The next step's sensor work that needs no answer, done while the autopilot computes
        (the sim-link server calls it after sending a step's datagram and before
        :meth:`Simulator.step`): this step's truth into the GPS's delay line, the next IMU,
        magnetometer and barometer readings' noise, and the next step's GPS fix when one is
        due (its truth is ``delay`` old, so already pushed), packed as HIL_GPS for
        ``encoder``'s next datagram. The readings are the same with or without it (the
        models draw the same numbers in the same order); exactly one :meth:`Simulator.step`
        must follow before the next :meth:`read`."""
        self._ahead = True
        sim = self.sim
        t_us = sim.time_usec
        gps = self.gps
        if self._pushed_us != t_us:
            self._pushed_us = t_us
            s = sim.state
            gps.push_ned(t_us, s[0], s[1], s[2], s[3], s[4], s[5])
        self.imu.prepare()
        next_us = t_us + sim.dt_us
        if next_us % MAG_BARO_PERIOD_US == 0:
            self.mag.prepare()
            self.baro.prepare()
        if self._fix_ahead is None and gps.delay_us >= sim.dt_us:
            # the next step's fix, or None when none is due (read() then asks no more)
            fix = gps.read(next_us) if gps.due(next_us) else None
            self._fix_ahead = (next_us, fix)
            if encoder is not None and fix is not None:
                seq = (encoder.seq + 1) & 0xFF          # after the next HIL_SENSOR's
                self._gps_frame_ahead = (next_us, seq, self._pack_gps(fix, encoder, seq))

    def _pack_gps(self, fix: GpsFix, encoder: Mavlink2Encoder, seq: int) -> bytes:
        """HIL_GPS for ``fix``, by pymavlink's encoder, with sequence number ``seq``."""
        mav = self._gps_mav
        if mav is None or mav.srcSystem != encoder.system_id or mav.srcComponent != encoder.component_id:
            mav = self._gps_mav = mavlink.MAVLink(None, srcSystem=encoder.system_id,
                                                  srcComponent=encoder.component_id)
        mav.seq = seq          # (pack() uses the number, send() would count it)
        return mavlink.MAVLink_hil_gps_message(*fix).pack(mav)

    def datagram(self, encoder: Mavlink2Encoder) -> bytes:
        """The sensor mode's datagram for the current step (:meth:`read`): HIL_SENSOR, then
        HIL_GPS when a fix is due (pymavlink's encoder: ten times a second), one sequence
        number each from ``encoder``'s counter, as the state mode's two-frame datagram."""
        sensor, fix = self.read()
        datagram = encoder.encode_hil_sensor(sensor)
        if fix is not None:
            seq = encoder.seq
            ahead = self._gps_frame_ahead
            if (ahead is not None and ahead[0] == sensor.time_usec and ahead[1] == seq
                    and self._gps_mav.srcSystem == encoder.system_id
                    and self._gps_mav.srcComponent == encoder.component_id):
                datagram += ahead[2]
            else:
                datagram += self._pack_gps(fix, encoder, seq)
            encoder.seq = (seq + 1) & 0xFF
        self._gps_frame_ahead = None
        return datagram

    def floors(self) -> dict:
        """What no estimator can see through in a flight without rotation, from the biases now
        (docs/estimation.md): the tilt that makes the biased accelerometer read a level
        specific force, |b_a,xy| / g, and the heading by which the hard-iron bias turns the
        horizontal field at the vehicle's heading now (level)."""
        ba = self.imu.accel_bias_frd_m_s2
        bm = self.mag.bias_frd_gauss
        north, east, _ = self.mag.field_ned_gauss
        yaw = self.sim.state[8]
        fx = north * math.cos(yaw) + east * math.sin(yaw)      # the field in the heading frame
        fy = -north * math.sin(yaw) + east * math.cos(yaw)
        horizontal2 = fx * fx + fy * fy
        return {"tilt_deg": math.degrees(math.hypot(ba[0], ba[1]) / self.sim.const.g),
                "heading_deg": math.degrees(abs(fx * bm[1] - fy * bm[0]) / horizontal2)}

    def truth_biases(self) -> dict:
        """The sensors' biases now (turn-on + walk), for reports: what no estimator can tell
        from a flight without rotation (docs/estimation.md, "floors")."""
        return {"gyro_bias_frd_rad_s": list(self.imu.gyro_bias_frd_rad_s),
                "accel_bias_frd_m_s2": list(self.imu.accel_bias_frd_m_s2),
                "mag_bias_frd_gauss": list(self.mag.bias_frd_gauss),
                "baro_drift_pa": self.baro.drift_pa}

