"""The simulated vehicle's sensors: IMU, magnetometer, barometer and GPS, written once for every
simulator link (the PX4 TCP link of ``quad-sim --px4``; our own UDP link's sensor mode,
``quad-sim``'s default, :mod:`simlink.hil_sensors`, SPEC §14). Pure: no I/O; every draw comes
from the numpy Generator a model is given, so the same seed gives the same readings.

Each model takes the truth (specific force and body rates in FRD, the attitude quaternion, the
position and velocity in NED, the altitude AMSL) and returns what the sensor reports, in SI
units and the frames its name says; the links put those on the wire (HIL_SENSOR, HIL_GPS).

PX4 SITL's typical magnitudes, the defaults of the parameter dataclasses below (a unit test
checks that this table and the defaults agree):

| sensor | parameter | default | unit | mirrors |
|---|---|---|---|---|
| gyro | noise density | 8.7266e-4 | rad/s/√Hz | Gazebo `gazebo_imu_plugin` default (IIM-42653), iris's IMU [1] |
| gyro | turn-on bias σ | 4.0e-4 | rad/s | ours: the residual of PX4's gyro calibration at rest before arming [5] |
| gyro | bias random walk | 3.8785e-5 | rad/s²/√Hz | Gazebo's former default (ADIS16448) |
| gyro | bias correlation time | 1000 | s | Gazebo `gazebo_imu_plugin` |
| accel | noise density | 6.37e-3 | m/s²/√Hz | Gazebo `gazebo_imu_plugin` default (IIM-42653) [1] |
| accel | turn-on bias σ | 0.01 | m/s² | ours: a calibrated sensor's residual (1 mg) [2] |
| accel | bias random walk | 6.0e-3 | m/s³/√Hz | Gazebo's former default (ADIS16448) |
| accel | bias correlation time | 300 | s | Gazebo `gazebo_imu_plugin` |
| mag | declination | 3.4 | deg | PX4's WMM table at PX4 SITL's home [3] |
| mag | inclination | 63.2 | deg | PX4's WMM table at that home |
| mag | field strength | 0.482 | gauss | PX4's WMM table at that home |
| mag | rate | 50 | Hz | PX4 `sensor_mag_sim` (Gazebo iris: 100) |
| mag | noise density | 4.0e-4 | gauss/√Hz | Gazebo `gazebo_magnetometer_plugin` (iris.sdf) |
| mag | turn-on bias σ | 0.0 | gauss | calibrated: no hard-iron residual, as Gazebo `gazebo_magnetometer_plugin` [6] |
| mag | bias random walk | 6.4e-6 | gauss/s/√Hz | Gazebo `gazebo_magnetometer_plugin` (iris.sdf) |
| mag | bias correlation time | 600 | s | Gazebo `gazebo_magnetometer_plugin` (iris.sdf) |
| baro | rate | 50 | Hz | Gazebo `gazebo_barometer_plugin` (iris.sdf; PX4 `sensor_baro_sim`: 20) |
| baro | pressure noise σ | 1.0 | Pa | Gazebo `gazebo_barometer_plugin` and PX4 `sensor_baro_sim` (1 Pa rms) |
| baro | drift random walk | 0.1 | Pa/√s | ours (Gazebo's `baroDriftPaPerSec` is 0): ≈ 6 cm of altitude in 60 s |
| baro | differential pressure noise σ | 0.1 | Pa | `px4_simlink.tlog`; unflagged: no airspeed sensor |
| gps | rate | 10 | Hz | `px4_simlink.tlog` (PX4 `sensor_gps_sim`: 8 Hz) |
| gps | latency | 0.12 | s | Gazebo `gazebo_gps_plugin` (`gps_delay`) [4] |
| gps | horizontal position noise σ | 0.2 | m | PX4 `sensor_gps_sim` |
| gps | vertical position noise σ | 0.5 | m | PX4 `sensor_gps_sim` |
| gps | velocity noise σ (N, E, D) | 0.06, 0.077, 0.158 | m/s | PX4 `sensor_gps_sim` |
| gps | reported eph, epv | 0.9, 1.78 | m | PX4 `sensor_gps_sim` |
| gps | satellites, fix type | 10, 3 | | PX4 `sensor_gps_sim` (SIM_GPS_USED), 3D fix |

[1] Gazebo classic = PX4-SITL_gazebo-classic (`include/gazebo_*_plugin.h`, `models/iris/iris.sdf.jinja`);
its IMU defaults became IIM-42653 figures without bias walk in 2025; the bias figures are its
former ADIS16448 defaults. [2] Gazebo's former 0.196 m/s² is an uncalibrated sensor's and
reaches EKF2_ABL_LIM (0.4 m/s²) at 2σ; PX4 calibrates the accelerometer before flight (six
orientations at rest, each averaged over seconds, and the level-horizon calibration), so what
is left is the sensor's stability, about 1 mg for a consumer MEMS IMU. No estimator sees a
horizontal accelerometer bias in a flight that does not yaw: it reads as a tilt of |b| / g.
[3] PX4's `geo_magnetic_tables.hpp`, interpolated at
47.397742°N 8.545594°E (simlink.contract.geodesy.Home); another home needs its own field. [4] PX4's
`px4-rc.simulator` sets EKF2_GPS_DELAY to 10 ms when it starts `simulator_mavlink`: set it to
120 ms to match (docs/px4_sim.md). [5] Gazebo iris's gyro has a 0.5 °/s (8.7e-3 rad/s)
turn-on bias; PX4 learns it on the ground before arming (the `gyro_calibration` module at rest,
EKF2's bias states): the residual is the mean of the gyro's noise over that time, 8.7e-4 rad/s/√Hz
over about 5 s. The scenarios arm at t = 0, so the simulator serves the calibrated gyro rather
than a pre-flight period (docs/estimation.md). [6] PX4-SITL_gazebo-classic's magnetometer adds
noise and a bias walk, no turn-on (hard-iron) offset; a real one's is removed by PX4's
magnetometer calibration.

White noise given as a density N is drawn per sample with σ = N / √dt, so the average of the
samples over an interval T has σ = N / √T whatever the sample rate (the IMU is sampled at the
physics rate and averaged to the HIL_SENSOR rate). A bias is its constant turn-on value plus a
first-order Gauss–Markov walk b ← φ b + σ_d n with φ = exp(−dt/τ) and
σ_d = σ_w √(τ/2 · (1 − exp(−2 dt/τ))) (the exact discretization Gazebo's IMU plugin uses; for
dt ≪ τ it is a random walk of σ_w √dt per step). PX4 rejects constant or noise-free sensors at
arming, so :meth:`SensorParams.check_noisy` refuses a parameter set without white noise.
(Unlike Gazebo's plugin, the turn-on bias is kept apart from the walk, so it stays constant
instead of decaying over τ.)
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, fields, replace
from typing import NamedTuple

import numpy as np

from simlink.contract.geodesy import Home, ned_to_geodetic_e7

# ISA troposphere (the barometer): p = P0 (1 − k h)^n, T = T0 − L h
ISA_SEA_LEVEL_PRESSURE_PA = 101325.0
ISA_SEA_LEVEL_TEMPERATURE_C = 15.0
ISA_LAPSE_RATE_K_M = 0.0065
ISA_K_PER_M = 2.25577e-5            # L / T0
ISA_EXPONENT = 5.25588              # g M / (R L)
ISA_TROPOPAUSE_TEMPERATURE_C = -56.5

NORMAL_BLOCK_ROWS = 64              # rows drawn at a time (the stream does not depend on it)
SENSOR_STREAM_KEY = 0x5E5           # the sensors' seed stream, apart from the paper noise's


# --------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class ImuParams:
    """Gyro and accelerometer noise (module table)."""

    gyro_noise_density_rad_s_rt_hz: float = 8.7266e-4
    gyro_bias_turn_on_sigma_rad_s: float = 4.0e-4
    gyro_bias_random_walk_rad_s2_rt_hz: float = 3.8785e-5
    gyro_bias_correlation_time_s: float = 1000.0
    accel_noise_density_m_s2_rt_hz: float = 6.37e-3
    accel_bias_turn_on_sigma_m_s2: float = 0.01
    accel_bias_random_walk_m_s3_rt_hz: float = 6.0e-3
    accel_bias_correlation_time_s: float = 300.0


@dataclass(frozen=True)
class MagParams:
    """The Earth's field at home (fixed declination, inclination, strength) and the sensor's noise."""

    declination_deg: float = 3.4
    inclination_deg: float = 63.2
    field_strength_gauss: float = 0.482
    rate_hz: float = 50.0
    noise_density_gauss_rt_hz: float = 4.0e-4
    bias_turn_on_sigma_gauss: float = 0.0
    bias_random_walk_gauss_s_rt_hz: float = 6.4e-6
    bias_correlation_time_s: float = 600.0

    @property
    def field_ned_gauss(self) -> tuple[float, float, float]:
        """The field vector in NED: horizontal part towards the declination, dipping down."""
        dec, inc = math.radians(self.declination_deg), math.radians(self.inclination_deg)
        horizontal = self.field_strength_gauss * math.cos(inc)
        return (horizontal * math.cos(dec), horizontal * math.sin(dec),
                self.field_strength_gauss * math.sin(inc))


@dataclass(frozen=True)
class BaroParams:
    """Barometer: white pressure noise per sample and a slow random-walk drift."""

    rate_hz: float = 50.0
    pressure_noise_pa: float = 1.0
    drift_random_walk_pa_rt_s: float = 0.1
    diff_pressure_noise_pa: float = 0.1


@dataclass(frozen=True)
class GpsParams:
    """GPS receiver: rate, latency (a delay line), white noise and what it reports."""

    rate_hz: float = 10.0
    delay_s: float = 0.12
    horizontal_noise_m: float = 0.2
    vertical_noise_m: float = 0.5
    velocity_noise_ned_m_s: tuple[float, float, float] = (0.06, 0.077, 0.158)
    eph_m: float = 0.9
    epv_m: float = 1.78
    satellites: int = 10
    fix_type: int = 3


@dataclass(frozen=True)
class SensorParams:
    """Every sensor's parameters; the defaults are the module table's."""

    imu: ImuParams = field(default_factory=ImuParams)
    mag: MagParams = field(default_factory=MagParams)
    baro: BaroParams = field(default_factory=BaroParams)
    gps: GpsParams = field(default_factory=GpsParams)

    def check_noisy(self) -> None:
        """Raise ValueError if a sensor has no white noise: PX4's preflight checks reject constant
        readings, and a simulator that served them would look broken only at arming."""
        white = {"gyro": self.imu.gyro_noise_density_rad_s_rt_hz,
                 "accel": self.imu.accel_noise_density_m_s2_rt_hz,
                 "mag": self.mag.noise_density_gauss_rt_hz, "baro": self.baro.pressure_noise_pa,
                 "gps position": min(self.gps.horizontal_noise_m, self.gps.vertical_noise_m),
                 "gps velocity": min(self.gps.velocity_noise_ned_m_s)}
        silent = [name for name, sigma in white.items() if not sigma > 0.0]
        if silent:
            raise ValueError(f"sensors without noise: {', '.join(silent)} (PX4 rejects constant sensors)")


def noise_free(params: SensorParams = SensorParams()) -> SensorParams:
    """``params`` with every noise, bias and walk zero (the latency and rates kept): for tests that
    check a model's deterministic part. Never served to PX4 (:meth:`SensorParams.check_noisy`)."""
    def zeroed(section):
        values = {}
        for f in fields(section):
            name = f.name
            if any(word in name for word in ("noise", "sigma", "random_walk")):
                value = getattr(section, name)
                values[name] = tuple(0.0 for _ in value) if isinstance(value, tuple) else 0.0
        return replace(section, **values)
    return SensorParams(zeroed(params.imu), zeroed(params.mag), zeroed(params.baro), zeroed(params.gps))


def sensor_generators(seed: int) -> list[np.random.Generator]:
    """The four generators (IMU, magnetometer, barometer, GPS) of a flight with ``seed``, the
    same for every link: spawned from ``(seed, SENSOR_STREAM_KEY)``, so the sensors' draws are
    independent of the paper noise's (seeded with ``seed`` alone) and of each other."""
    return [np.random.Generator(np.random.PCG64(s))
            for s in np.random.SeedSequence([seed, SENSOR_STREAM_KEY]).spawn(4)]


# --------------------------------------------------------------------------- readings
class ImuSample(NamedTuple):
    """The IMU averaged over the samples since the last reading (FRD)."""

    accel_frd_m_s2: tuple[float, float, float]
    gyro_frd_rad_s: tuple[float, float, float]
    sample_count: int


class BaroSample(NamedTuple):
    abs_pressure_hpa: float
    diff_pressure_hpa: float
    pressure_altitude_m: float     # ISA altitude of the measured pressure
    temperature_c: float


class GpsFix(NamedTuple):
    """A HIL_GPS message's fields, in its units: degE7, mm AMSL, cm, cm/s, cdeg."""

    time_usec: int
    fix_type: int
    lat: int
    lon: int
    alt: int
    eph: int
    epv: int
    vel: int                       # ground speed, cm/s
    vn: int
    ve: int
    vd: int
    cog: int                       # course over ground, cdeg in [0, 35999]; 65535 unknown
    satellites_visible: int


# --------------------------------------------------------------------------- helpers
def gauss_markov(random_walk: float, correlation_time_s: float, dt_s: float) -> tuple[float, float]:
    """(φ, σ_d) of the discrete first-order Gauss–Markov bias (module docstring); an infinite
    correlation time is a pure random walk (φ = 1, σ_d = σ_w √dt)."""
    if math.isinf(correlation_time_s):
        return 1.0, random_walk * math.sqrt(dt_s)
    phi = math.exp(-dt_s / correlation_time_s)
    return phi, random_walk * math.sqrt(0.5 * correlation_time_s * (1.0 - math.exp(-2.0 * dt_s / correlation_time_s)))


class NormalStream:
    """Standard normal rows of ``width`` values from ``rng``, drawn a block at a time (one numpy
    call per block, plain floats per row); the values do not depend on the block size."""

    def __init__(self, rng: np.random.Generator, width: int, block_rows: int = NORMAL_BLOCK_ROWS):
        self._rng, self._width, self._rows = rng, width, block_rows
        self._block: list[list[float]] = []
        self._next = 0

    def row(self) -> list[float]:
        if self._next >= len(self._block):
            self._block = self._rng.standard_normal((self._rows, self._width)).tolist()
            self._next = 0
        row = self._block[self._next]
        self._next += 1
        return row


def rotate_ned_to_frd(q_wxyz, v_ned) -> tuple[float, float, float]:
    """``v_ned`` in the body frame of the attitude ``q_wxyz`` (MAVLink's body-to-NED quaternion):
    Rᵀ v."""
    w, x, y, z = q_wxyz
    vx, vy, vz = v_ned
    # rows of R(q)ᵀ = columns of R(q)
    return ((1.0 - 2.0 * (y * y + z * z)) * vx + 2.0 * (x * y + w * z) * vy + 2.0 * (x * z - w * y) * vz,
            2.0 * (x * y - w * z) * vx + (1.0 - 2.0 * (x * x + z * z)) * vy + 2.0 * (y * z + w * x) * vz,
            2.0 * (x * z + w * y) * vx + 2.0 * (y * z - w * x) * vy + (1.0 - 2.0 * (x * x + y * y)) * vz)


def isa_pressure_pa(altitude_amsl_m: float) -> float:
    """ISA pressure; above the formula's reach (≈ 44 km, a fly-away) a vacuum, never complex."""
    return ISA_SEA_LEVEL_PRESSURE_PA * max(1.0 - ISA_K_PER_M * altitude_amsl_m, 0.0) ** ISA_EXPONENT


def isa_altitude_m(pressure_pa: float) -> float:
    """Inverse of :func:`isa_pressure_pa` (the pressure altitude)."""
    return (1.0 - (max(pressure_pa, 0.0) / ISA_SEA_LEVEL_PRESSURE_PA) ** (1.0 / ISA_EXPONENT)) / ISA_K_PER_M


# --------------------------------------------------------------------------- models
class ImuModel:
    """Gyro and accelerometer sampled at ``sample_dt_s`` (the physics step): truth + turn-on bias
    + Gauss–Markov bias walk + white noise; :meth:`read` averages the samples since the last
    reading (the decimation to the HIL_SENSOR rate)."""

    def __init__(self, params: ImuParams, rng: np.random.Generator, sample_dt_s: float):
        self.params = params
        self.sample_dt_s = sample_dt_s
        turn_on = rng.standard_normal(6)
        self.gyro_turn_on_frd_rad_s = tuple(float(v) * params.gyro_bias_turn_on_sigma_rad_s for v in turn_on[:3])
        self.accel_turn_on_frd_m_s2 = tuple(float(v) * params.accel_bias_turn_on_sigma_m_s2 for v in turn_on[3:])
        self.gyro_walk_frd_rad_s = [0.0, 0.0, 0.0]
        self.accel_walk_frd_m_s2 = [0.0, 0.0, 0.0]
        self._normals = NormalStream(rng, 12)
        root_dt = math.sqrt(sample_dt_s)
        self._gyro_sigma = params.gyro_noise_density_rad_s_rt_hz / root_dt
        self._accel_sigma = params.accel_noise_density_m_s2_rt_hz / root_dt
        self._gyro_phi, self._gyro_walk = gauss_markov(
            params.gyro_bias_random_walk_rad_s2_rt_hz, params.gyro_bias_correlation_time_s, sample_dt_s)
        self._accel_phi, self._accel_walk = gauss_markov(
            params.accel_bias_random_walk_m_s3_rt_hz, params.accel_bias_correlation_time_s, sample_dt_s)
        self._sum = [0.0] * 6
        self._count = 0
        self._ahead = None         # the next sample's noise, drawn by prepare()

    def add(self, accel_frd_m_s2, gyro_frd_rad_s) -> None:
        """One sample of the true specific force (m/s²) and body rates (rad/s), FRD."""
        self.add_frd(*accel_frd_m_s2, *gyro_frd_rad_s)

    def add_frd(self, ax: float, ay: float, az: float, gx: float, gy: float, gz: float) -> None:
        """:meth:`add` with the six components as floats (the per-physics-step path)."""
        if self._ahead is not None:
            raise ValueError("prepare() drew a sample() ahead: take it with sample()")
        n0, n1, n2, n3, n4, n5, n6, n7, n8, n9, n10, n11 = self._normals.row()
        gb, ab = self.gyro_walk_frd_rad_s, self.accel_walk_frd_m_s2
        g0, a0 = self.gyro_turn_on_frd_rad_s, self.accel_turn_on_frd_m_s2
        gphi, gwalk, aphi, awalk = self._gyro_phi, self._gyro_walk, self._accel_phi, self._accel_walk
        gs, acs = self._gyro_sigma, self._accel_sigma
        gb[0], gb[1], gb[2] = gphi * gb[0] + gwalk * n0, gphi * gb[1] + gwalk * n1, gphi * gb[2] + gwalk * n2
        ab[0], ab[1], ab[2] = aphi * ab[0] + awalk * n3, aphi * ab[1] + awalk * n4, aphi * ab[2] + awalk * n5
        s = self._sum
        s[0] += ax + a0[0] + ab[0] + acs * n6
        s[1] += ay + a0[1] + ab[1] + acs * n7
        s[2] += az + a0[2] + ab[2] + acs * n8
        s[3] += gx + g0[0] + gb[0] + gs * n9
        s[4] += gy + g0[1] + gb[1] + gs * n10
        s[5] += gz + g0[2] + gb[2] + gs * n11
        self._count += 1

    def sample(self, accel_frd_m_s2, gyro_frd_rad_s) -> tuple[float, float, float, float, float, float]:
        """:meth:`add` then :meth:`read` of that one sample (a reading per physics step, as our
        UDP link's sensor mode takes them): accel then gyro, the values the pair gives (the
        sum of one sample is the sample), without the sums; nothing may be pending."""
        if self._count:
            raise ValueError("samples pending: read() them first")
        ahead = self._ahead
        if ahead is None:
            ahead = self._draw()
        self._ahead = None
        gb0, gb1, gb2, ab0, ab1, ab2, na0, na1, na2, ng0, ng1, ng2 = ahead
        self.gyro_walk_frd_rad_s = [gb0, gb1, gb2]
        self.accel_walk_frd_m_s2 = [ab0, ab1, ab2]
        g0, a0 = self.gyro_turn_on_frd_rad_s, self.accel_turn_on_frd_m_s2
        ax, ay, az = accel_frd_m_s2
        gx, gy, gz = gyro_frd_rad_s
        return (ax + a0[0] + ab0 + na0, ay + a0[1] + ab1 + na1, az + a0[2] + ab2 + na2,
                gx + g0[0] + gb0 + ng0, gy + g0[1] + gb1 + ng1, gz + g0[2] + gb2 + ng2)

    def prepare(self) -> None:
        """Draw the next :meth:`sample`'s noise now (the bias walk's next values and the white
        noise, which need no truth): the sim-link server calls this while the autopilot
        computes. The sample is the same either way; the walk becomes the sample's at it."""
        if self._ahead is None:
            self._ahead = self._draw()

    def _draw(self) -> tuple:
        """The next sample's bias walk (gyro, accel) and white noise (accel, gyro), uncommitted."""
        n0, n1, n2, n3, n4, n5, n6, n7, n8, n9, n10, n11 = self._normals.row()
        gb, ab = self.gyro_walk_frd_rad_s, self.accel_walk_frd_m_s2
        gphi, gwalk, aphi, awalk = self._gyro_phi, self._gyro_walk, self._accel_phi, self._accel_walk
        gs, acs = self._gyro_sigma, self._accel_sigma
        return (gphi * gb[0] + gwalk * n0, gphi * gb[1] + gwalk * n1, gphi * gb[2] + gwalk * n2,
                aphi * ab[0] + awalk * n3, aphi * ab[1] + awalk * n4, aphi * ab[2] + awalk * n5,
                acs * n6, acs * n7, acs * n8, gs * n9, gs * n10, gs * n11)

    @property
    def gyro_bias_frd_rad_s(self) -> tuple[float, float, float]:
        """The gyro's bias now: turn-on value plus walk."""
        return tuple(a + b for a, b in zip(self.gyro_turn_on_frd_rad_s, self.gyro_walk_frd_rad_s))

    @property
    def accel_bias_frd_m_s2(self) -> tuple[float, float, float]:
        """The accelerometer's bias now: turn-on value plus walk."""
        return tuple(a + b for a, b in zip(self.accel_turn_on_frd_m_s2, self.accel_walk_frd_m_s2))

    def read(self) -> ImuSample:
        """The mean of the samples since the last reading (at least one is needed)."""
        count = self._count
        if count == 0:
            raise ValueError("no IMU sample since the last reading")
        s = self._sum
        inv = 1.0 / count
        sample = ImuSample((s[0] * inv, s[1] * inv, s[2] * inv), (s[3] * inv, s[4] * inv, s[5] * inv), count)
        self._sum = [0.0] * 6
        self._count = 0
        return sample


class MagModel:
    """Magnetometer read at ``sample_dt_s``: the Earth's field in FRD + bias + white noise."""

    def __init__(self, params: MagParams, rng: np.random.Generator, sample_dt_s: float):
        self.params = params
        self.field_ned_gauss = params.field_ned_gauss
        self.turn_on_frd_gauss = tuple(float(v) * params.bias_turn_on_sigma_gauss for v in rng.standard_normal(3))
        self.walk_frd_gauss = [0.0, 0.0, 0.0]
        self._normals = NormalStream(rng, 6)
        self._sigma = params.noise_density_gauss_rt_hz / math.sqrt(sample_dt_s)
        self._phi, self._walk = gauss_markov(params.bias_random_walk_gauss_s_rt_hz,
                                             params.bias_correlation_time_s, sample_dt_s)
        self._ahead = None

    def read(self, q_wxyz) -> tuple[float, float, float]:
        """The field (gauss, FRD) for the true attitude ``q_wxyz`` (body to NED)."""
        ahead = self._ahead
        if ahead is None:
            ahead = self._draw()
        self._ahead = None
        b0w, b1w, b2w, n0, n1, n2 = ahead
        self.walk_frd_gauss = [b0w, b1w, b2w]
        t0, t1, t2 = rotate_ned_to_frd(q_wxyz, self.field_ned_gauss)
        b0 = self.turn_on_frd_gauss
        return t0 + b0[0] + b0w + n0, t1 + b0[1] + b1w + n1, t2 + b0[2] + b2w + n2

    def prepare(self) -> None:
        """Draw the next :meth:`read`'s noise now (the bias walk's next value and the white
        noise, which need no attitude; see :meth:`ImuModel.prepare`)."""
        if self._ahead is None:
            self._ahead = self._draw()

    def _draw(self) -> tuple:
        n = self._normals.row()
        b, phi, walk, sigma = self.walk_frd_gauss, self._phi, self._walk, self._sigma
        return (phi * b[0] + walk * n[0], phi * b[1] + walk * n[1], phi * b[2] + walk * n[2],
                sigma * n[3], sigma * n[4], sigma * n[5])

    @property
    def bias_frd_gauss(self) -> tuple[float, float, float]:
        """The bias now: turn-on value plus walk."""
        return tuple(a + b for a, b in zip(self.turn_on_frd_gauss, self.walk_frd_gauss))


class BaroModel:
    """Barometer read at ``sample_dt_s``: ISA pressure of the true altitude + drift + noise."""

    def __init__(self, params: BaroParams, rng: np.random.Generator, sample_dt_s: float):
        self.params = params
        self.drift_pa = 0.0
        self._normals = NormalStream(rng, 3)
        self._drift_step = params.drift_random_walk_pa_rt_s * math.sqrt(sample_dt_s)
        self._ahead = None

    def read(self, altitude_amsl_m: float) -> BaroSample:
        ahead = self._ahead
        if ahead is None:
            ahead = self._draw()
        self._ahead = None
        self.drift_pa, noise_pa, diff_hpa = ahead
        pressure_pa = max(isa_pressure_pa(altitude_amsl_m) + self.drift_pa + noise_pa, 0.0)
        return BaroSample(pressure_pa * 0.01, diff_hpa, isa_altitude_m(pressure_pa),
                          max(ISA_SEA_LEVEL_TEMPERATURE_C - ISA_LAPSE_RATE_K_M * altitude_amsl_m,
                              ISA_TROPOPAUSE_TEMPERATURE_C))

    def prepare(self) -> None:
        """Draw the next :meth:`read`'s noise now (the drift's next value, the white noise;
        see :meth:`ImuModel.prepare`)."""
        if self._ahead is None:
            self._ahead = self._draw()

    def _draw(self) -> tuple:
        n = self._normals.row()
        return (self.drift_pa + self._drift_step * n[0], self.params.pressure_noise_pa * n[1],
                self.params.diff_pressure_noise_pa * n[2] * 0.01)


def _int16(value: float) -> int:
    r = round(value)
    return -32768 if r < -32768 else (32767 if r > 32767 else r)


def clamp_int32(value: int) -> int:
    """An int32 field's value, clamped (a fly-away's position must not crash the encoder)."""
    return -2**31 if value < -2**31 else (2**31 - 1 if value > 2**31 - 1 else value)


class GpsModel:
    """GPS receiver: :meth:`push` the truth every step; :meth:`due` says when a fix is due (every
    1/rate, on multiples of the period); :meth:`read` returns the truth of ``delay_s`` earlier
    (a delay line, exact to the push interval) plus white noise, in HIL_GPS units."""

    def __init__(self, params: GpsParams, rng: np.random.Generator, home: Home = Home()):
        self.params = params
        self.home = home
        self.period_us = int(round(1e6 / params.rate_hz))
        self.delay_us = int(round(params.delay_s * 1e6))
        self._normals = NormalStream(rng, 6)
        self._history: deque[tuple] = deque()
        self._next_due_us: int | None = None

    def push(self, time_us: int, position_ned_m, velocity_ned_m_s) -> None:
        """The true position and velocity at ``time_us`` (pushed in increasing time)."""
        self.push_ned(time_us, *position_ned_m, *velocity_ned_m_s)

    def push_ned(self, time_us: int, north: float, east: float, down: float,
                 vn: float, ve: float, vd: float) -> None:
        """:meth:`push` with the components as floats."""
        history = self._history
        history.append((time_us, north, east, down, vn, ve, vd))
        oldest_needed = time_us - self.delay_us
        while len(history) > 1 and history[1][0] <= oldest_needed:
            history.popleft()

    def due(self, time_us: int) -> bool:
        if self._next_due_us is None:
            self._next_due_us = -(-time_us // self.period_us) * self.period_us
        return time_us >= self._next_due_us

    def read(self, time_us: int) -> GpsFix:
        """The fix stamped ``time_us``: the latest truth pushed at or before ``time_us − delay``
        (the oldest one if none is that old yet), with noise."""
        self._next_due_us = (time_us // self.period_us + 1) * self.period_us
        target = time_us - self.delay_us
        history = self._history
        while len(history) > 1 and history[1][0] <= target:
            history.popleft()
        if not history:
            raise ValueError("no GPS truth pushed yet")
        _, north, east, down, vn, ve, vd = history[0]
        p = self.params
        n = self._normals.row()
        north += p.horizontal_noise_m * n[0]
        east += p.horizontal_noise_m * n[1]
        down += p.vertical_noise_m * n[2]
        sn, se, sd = p.velocity_noise_ned_m_s
        vn, ve, vd = vn + sn * n[3], ve + se * n[4], vd + sd * n[5]
        lat, lon, alt = ned_to_geodetic_e7(north, east, down, self.home)
        speed = math.hypot(vn, ve)
        cog = 65535 if speed < 0.1 else round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100.0) % 36000
        return GpsFix(time_us, p.fix_type, clamp_int32(lat), clamp_int32(lon), clamp_int32(alt),
                      round(p.eph_m * 100.0), round(p.epv_m * 100.0),
                      min(round(speed * 100.0), 65534), _int16(vn * 100.0), _int16(ve * 100.0),
                      _int16(vd * 100.0), cog, p.satellites)


# --------------------------------------------------------------------------- the table
TABLE_ROWS = (
    # (sensor, parameter, value(s) from the dataclasses, unit) in the module table's order
    ("gyro", "noise density", lambda s: s.imu.gyro_noise_density_rad_s_rt_hz),
    ("gyro", "turn-on bias σ", lambda s: s.imu.gyro_bias_turn_on_sigma_rad_s),
    ("gyro", "bias random walk", lambda s: s.imu.gyro_bias_random_walk_rad_s2_rt_hz),
    ("gyro", "bias correlation time", lambda s: s.imu.gyro_bias_correlation_time_s),
    ("accel", "noise density", lambda s: s.imu.accel_noise_density_m_s2_rt_hz),
    ("accel", "turn-on bias σ", lambda s: s.imu.accel_bias_turn_on_sigma_m_s2),
    ("accel", "bias random walk", lambda s: s.imu.accel_bias_random_walk_m_s3_rt_hz),
    ("accel", "bias correlation time", lambda s: s.imu.accel_bias_correlation_time_s),
    ("mag", "declination", lambda s: s.mag.declination_deg),
    ("mag", "inclination", lambda s: s.mag.inclination_deg),
    ("mag", "field strength", lambda s: s.mag.field_strength_gauss),
    ("mag", "rate", lambda s: s.mag.rate_hz),
    ("mag", "noise density", lambda s: s.mag.noise_density_gauss_rt_hz),
    ("mag", "turn-on bias σ", lambda s: s.mag.bias_turn_on_sigma_gauss),
    ("mag", "bias random walk", lambda s: s.mag.bias_random_walk_gauss_s_rt_hz),
    ("mag", "bias correlation time", lambda s: s.mag.bias_correlation_time_s),
    ("baro", "rate", lambda s: s.baro.rate_hz),
    ("baro", "pressure noise σ", lambda s: s.baro.pressure_noise_pa),
    ("baro", "drift random walk", lambda s: s.baro.drift_random_walk_pa_rt_s),
    ("baro", "differential pressure noise σ", lambda s: s.baro.diff_pressure_noise_pa),
    ("gps", "rate", lambda s: s.gps.rate_hz),
    ("gps", "latency", lambda s: s.gps.delay_s),
    ("gps", "horizontal position noise σ", lambda s: s.gps.horizontal_noise_m),
    ("gps", "vertical position noise σ", lambda s: s.gps.vertical_noise_m),
    ("gps", "velocity noise σ (N, E, D)", lambda s: s.gps.velocity_noise_ned_m_s),
    ("gps", "reported eph, epv", lambda s: (s.gps.eph_m, s.gps.epv_m)),
    ("gps", "satellites, fix type", lambda s: (s.gps.satellites, s.gps.fix_type)),
)


def table_values(params: SensorParams = SensorParams()) -> list[tuple[str, str, tuple[float, ...]]]:
    """(sensor, parameter, values) of the module table, taken from ``params``."""
    out = []
    for sensor, name, get in TABLE_ROWS:
        value = get(params)
        out.append((sensor, name, tuple(float(v) for v in value) if isinstance(value, tuple) else (float(value),)))
    return out
