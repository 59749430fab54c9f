"""The vehicle PX4's ``simulator_mavlink`` flies: the simulator's plant (:class:`Simulator`, the
same physics, scenarios, disturbances and truth record as our own link) as PX4's quad-x
(:mod:`simlink.quad_x`), with the sensor models of :mod:`simlink.sensors`, stepped at PX4's
lockstep rate. Pure: no I/O; the TCP shell is :mod:`simlink.px4_server`.

One lockstep step (``HIL_PERIOD_US`` = 4 ms, PX4's 250 Hz as in ``px4_simlink.tlog``):
:meth:`Px4Vehicle.advance` holds PX4's motor outputs over ``substeps`` physics steps of the
scenario's dt (1 ms: 4 substeps), sampling the IMU after each one; then :meth:`hil_sensor`
returns the averaged IMU stamped with the new time, and the magnetometer and the barometer
when they are due (``MagParams.rate_hz``, ``BaroParams.rate_hz``: 50 Hz, on multiples of their
period; ``fields_updated`` says which, as Gazebo's plugin does; the other fields repeat the
last reading; no differential pressure: a multicopter has no airspeed sensor),
:meth:`gps_fix` a HIL_GPS fix when one is due (10 Hz) and :meth:`ground_truth` the true state
as HIL_STATE_QUATERNION. Wire time is simulated time plus ``TIME_OFFSET_US`` (1 s), so the first
HIL_SENSOR is stamped 1 004 000 µs, as in the capture: PX4's clock takes that time, and 0 is
its "no timestamp".
"""

from __future__ import annotations

import numpy as np

from simlink import quad_x
from simlink.contract.airframe import IRIS, QuadrotorParams
from simlink.contract.geodesy import Home, ned_to_geodetic_e7
from simlink.contract.scenario import Scenario
from simlink.contract.wire import HilSensor, HilStateQuaternion
from simlink.sensors import (
    BaroModel,
    GpsFix,
    GpsModel,
    ImuModel,
    MagModel,
    SensorParams,
    clamp_int32,
    sensor_generators,
)
from simlink.simulator import GRAVITY_STD_M_S2, Simulator, trajectory_sha256

HIL_PERIOD_US = 4000
TIME_OFFSET_US = 1_000_000
MG_PER_M_S2 = 1000.0 / GRAVITY_STD_M_S2
# HIL_SENSOR fields_updated bits (PX4 simulator_mavlink's SensorSource)
FIELDS_IMU = 0b111111                 # accel, gyro
FIELDS_MAG = 0b111000000
FIELDS_BARO = 0b1101000000000         # abs pressure, pressure altitude, temperature
FIELDS_DIFF_PRESSURE = 0b10000000000  # never set: no airspeed sensor


def _int16(value: float) -> int:
    r = round(value)
    return -32768 if r < -32768 else (32767 if r > 32767 else r)


class Px4Vehicle:
    """One simulated quad-x vehicle stepped by PX4's HIL_ACTUATOR_CONTROLS."""

    def __init__(self, scenario: Scenario, airframe: QuadrotorParams = IRIS, home: Home = Home(),
                 sensors: SensorParams = SensorParams(), hil_period_us: int = HIL_PERIOD_US,
                 record_steps: int | None = None):
        sensors.check_noisy()
        self.scenario = scenario
        self.home = home
        self.sim = Simulator(quad_x.scenario_in_dynamics_frame(scenario), airframe, home, record_steps)
        if hil_period_us <= 0 or hil_period_us % self.sim.dt_us:
            raise ValueError(f"the lockstep period {hil_period_us} µs is not a multiple of the "
                             f"scenario's step {self.sim.dt_us} µs")
        self.hil_period_us = hil_period_us
        self.substeps = hil_period_us // self.sim.dt_us
        streams = sensor_generators(scenario.seed)
        self.mag_period_us = self._sensor_period_us("magnetometer", sensors.mag.rate_hz)
        self.baro_period_us = self._sensor_period_us("barometer", sensors.baro.rate_hz)
        self.imu = ImuModel(sensors.imu, streams[0], self.sim.dt_s)
        self.mag = MagModel(sensors.mag, streams[1], self.mag_period_us * 1e-6)
        self.baro = BaroModel(sensors.baro, streams[2], self.baro_period_us * 1e-6)
        self.gps = GpsModel(sensors.gps, streams[3], home)
        self._mag_due_us: int | None = None            # None: read at the first HIL_SENSOR
        self._baro_due_us: int | None = None
        self._mag_reading = (0.0, 0.0, 0.0)
        self._baro_reading = None
        self._true_imu = None                          # (step index, true IMU in P) after advance
        self._gps_truth = None                         # this step's truth for the GPS, not yet pushed
        self.steps = 0                                 # lockstep steps taken

    def _sensor_period_us(self, name: str, rate_hz: float) -> int:
        period_us = round(1e6 / rate_hz) if rate_hz > 0.0 else 0
        if period_us <= 0 or period_us % self.hil_period_us:
            raise ValueError(f"the {name} rate {rate_hz:g} Hz is not the lockstep rate "
                             f"{1e6 / self.hil_period_us:g} Hz divided by a whole number")
        return period_us

    # -- time ---------------------------------------------------------------------------
    @property
    def time_usec(self) -> int:
        """Wire time of the current state: simulated time + ``TIME_OFFSET_US``."""
        return TIME_OFFSET_US + self.sim.time_usec

    @property
    def sim_time_s(self) -> float:
        return self.sim.time_s

    # -- stepping -----------------------------------------------------------------------
    def advance(self, controls, armed: bool) -> None:
        """Hold PX4's outputs ``controls[0..3]`` (motors 1-4, normalized [0, 1]) over one lockstep
        period; motors off unless ``armed``."""
        sim, add, c = self.sim, self.imu.add_frd, quad_x.COS_45
        step, true_imu = sim.step, sim.true_imu
        rotors = quad_x.rotor_commands(controls)
        for _ in range(self.substeps):
            step(rotors, armed)
            fx, fy, fz, p, q, r = true_imu()
            # quad_x.body_from_dynamics of both vectors, written out (the per-substep path)
            add(c * (fx + fy), c * (fy - fx), fz, c * (p + q), c * (q - p), r)
        self._true_imu = (sim.step_index, fx, fy, fz, p, q, r)
        if self._gps_truth is not None:
            self._push_gps_truth()
        s = sim.state
        self._gps_truth = (self.time_usec, s[0], s[1], s[2], s[3], s[4], s[5])
        self.steps += 1

    def _push_gps_truth(self) -> None:
        self.gps.push_ned(*self._gps_truth)
        self._gps_truth = None

    def prepare(self) -> None:
        """The next step's work that needs no command (the record row, RK4's first stage, the
        GPS receiver's truth of this step, which no fix reads before the GPS latency has
        passed): for the server to do while PX4 computes."""
        if self._gps_truth is not None:
            self._push_gps_truth()
        self.sim.commit_record()
        self.sim.prepare_step()

    # -- what PX4 receives --------------------------------------------------------------
    def attitude(self) -> tuple[float, float, float, float]:
        """The true attitude of the X body, MAVLink's body-to-NED quaternion."""
        s = self.sim.state
        return quad_x.body_quaternion(s[6], s[7], s[8])

    def hil_sensor(self) -> HilSensor:
        """The IMU (averaged since the last call) at the current time, the magnetometer and the
        barometer if due (else their last readings, not flagged in ``fields_updated``)."""
        t = self.time_usec
        imu = self.imu.read()
        (ax, ay, az), (gx, gy, gz) = imu.accel_frd_m_s2, imu.gyro_frd_rad_s
        fields = FIELDS_IMU
        due = self._mag_due_us
        if due is None or t >= due:
            self._mag_reading = self.mag.read(self.attitude())
            self._mag_due_us = (t // self.mag_period_us + 1) * self.mag_period_us
            fields |= FIELDS_MAG
        due = self._baro_due_us
        if due is None or t >= due:
            self._baro_reading = self.baro.read(self.home.altitude_amsl_m - self.sim.state[2])
            self._baro_due_us = (t // self.baro_period_us + 1) * self.baro_period_us
            fields |= FIELDS_BARO
        mx, my, mz = self._mag_reading
        baro = self._baro_reading
        return HilSensor(t, ax, ay, az, gx, gy, gz, mx, my, mz, baro.abs_pressure_hpa,
                         baro.diff_pressure_hpa, baro.pressure_altitude_m, baro.temperature_c, fields, 0)

    def gps_fix(self) -> GpsFix | None:
        """A HIL_GPS fix if one is due now (``GpsParams.rate_hz``), else None."""
        t = self.time_usec
        if not self.gps.due(t):
            return None
        if self._gps_truth is not None and self.gps.delay_us < self.hil_period_us:
            self._push_gps_truth()                     # a latency under a step reads this one
        return self.gps.read(t)

    def ground_truth(self) -> HilStateQuaternion:
        """The true state as HIL_STATE_QUATERNION (no noise): what PX4 logs as ground truth."""
        s = self.sim.state
        cached = self._true_imu
        if cached is not None and cached[0] == self.sim.step_index:
            _, fx, fy, fz, p, q, r = cached                # the last substep's: the current state
        else:
            fx, fy, fz, p, q, r = self.sim.true_imu()
        p, q, r = quad_x.body_from_dynamics(p, q, r)
        fx, fy, fz = quad_x.body_from_dynamics(fx, fy, fz)
        lat, lon, alt = (clamp_int32(v) for v in ned_to_geodetic_e7(s[0], s[1], s[2], self.home))
        return HilStateQuaternion(
            self.time_usec, self.attitude(), p, q, r, lat, lon, alt,
            _int16(s[3] * 100.0), _int16(s[4] * 100.0), _int16(s[5] * 100.0), 0, 0,
            _int16(fx * MG_PER_M_S2), _int16(fy * MG_PER_M_S2), _int16(fz * MG_PER_M_S2))

    # -- the truth record ---------------------------------------------------------------
    @property
    def record(self) -> np.ndarray:
        """The truth record (:data:`simlink.simulator.RECORD_COLUMNS`, one row per physics
        step) of the X vehicle: B frame, PX4's motor order (:func:`quad_x.record_in_body_frame`)."""
        return quad_x.record_in_body_frame(self.sim.record)

    def flight_sha256(self) -> str:
        return trajectory_sha256(self.record)
