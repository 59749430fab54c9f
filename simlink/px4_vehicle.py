"""The vehicle PX4's ``simulator_mavlink`` flies: the simulator's plant (:class:`Simulator`, the
same physics, scenarios, disturbances and truth record as our own link) as PX4's quad-x
(:mod:`simlink.quad_x`), with the sensor models of :mod:`simlink.sensors`, stepped at PX4's
lockstep rate. Pure: no I/O; the TCP shell is :mod:`simlink.px4_server`.

One lockstep step (``HIL_PERIOD_US`` = 4 ms, PX4's 250 Hz as in ``px4_simlink.tlog``):
:meth:`Px4Vehicle.advance` holds PX4's motor outputs over ``substeps`` physics steps of the
scenario's dt (1 ms: 4 substeps), sampling the IMU after each one; then :meth:`hil_sensor`
returns the averaged IMU, the magnetometer and the barometer stamped with the new time,
:meth:`gps_fix` a HIL_GPS fix when one is due (10 Hz) and :meth:`ground_truth` the true state
as HIL_STATE_QUATERNION. Wire time is simulated time plus ``TIME_OFFSET_US`` (1 s), so the first
HIL_SENSOR is stamped 1 004 000 µs, as in the capture: PX4's clock takes that time, and 0 is
its "no timestamp".
"""

from __future__ import annotations

import numpy as np

from simlink import quad_x
from simlink.airframe import IRIS, QuadrotorParams
from simlink.geodesy import Home, ned_to_geodetic_e7
from simlink.scenario import Scenario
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
from simlink.simulator import GRAVITY_STD_M_S2, HIL_SENSOR_ALL_FIELDS, Simulator, trajectory_sha256
from simlink.wire import HilSensor, HilStateQuaternion

HIL_PERIOD_US = 4000
TIME_OFFSET_US = 1_000_000
MG_PER_M_S2 = 1000.0 / GRAVITY_STD_M_S2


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
        period_s = hil_period_us * 1e-6
        self.imu = ImuModel(sensors.imu, streams[0], self.sim.dt_s)
        self.mag = MagModel(sensors.mag, streams[1], period_s)
        self.baro = BaroModel(sensors.baro, streams[2], period_s)
        self.gps = GpsModel(sensors.gps, streams[3], home)
        self.steps = 0                                 # lockstep steps taken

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
        sim, imu = self.sim, self.imu
        rotors = quad_x.rotor_commands(controls)
        to_body = quad_x.body_from_dynamics
        for _ in range(self.substeps):
            sim.step(rotors, armed)
            fx, fy, fz, p, q, r = sim.true_imu()
            imu.add(to_body(fx, fy, fz), to_body(p, q, r))
        s = sim.state
        self.gps.push(self.time_usec, s[0:3], s[3:6])
        self.steps += 1

    def prepare(self) -> None:
        """The next step's work that needs no command (the record row, RK4's first stage): for
        the server to do while PX4 computes."""
        self.sim.commit_record()
        self.sim.prepare_step()

    # -- what PX4 receives --------------------------------------------------------------
    def attitude(self) -> tuple[float, float, float, float]:
        """The true attitude of the X body, MAVLink's body-to-NED quaternion."""
        s = self.sim.state
        return quad_x.body_quaternion(s[6], s[7], s[8])

    def hil_sensor(self) -> HilSensor:
        """IMU (averaged since the last call), magnetometer and barometer at the current time."""
        imu = self.imu.read()
        (ax, ay, az), (gx, gy, gz) = imu.accel_frd_m_s2, imu.gyro_frd_rad_s
        mx, my, mz = self.mag.read(self.attitude())
        baro = self.baro.read(self.home.altitude_amsl_m - self.sim.state[2])
        return HilSensor(self.time_usec, ax, ay, az, gx, gy, gz, mx, my, mz, baro.abs_pressure_hpa,
                         baro.diff_pressure_hpa, baro.pressure_altitude_m, baro.temperature_c,
                         HIL_SENSOR_ALL_FIELDS, 0)

    def gps_fix(self) -> GpsFix | None:
        """A HIL_GPS fix if one is due now (``GpsParams.rate_hz``), else None."""
        t = self.time_usec
        return self.gps.read(t) if self.gps.due(t) else None

    def ground_truth(self) -> HilStateQuaternion:
        """The true state as HIL_STATE_QUATERNION (no noise): what PX4 logs as ground truth."""
        s = self.sim.state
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
