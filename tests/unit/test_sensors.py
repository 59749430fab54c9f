"""simlink.sensors: the statistics of each model, its deterministic part, and the one table.

Tolerances: an estimate of a standard deviation from N independent samples has a relative
standard error of about 1/sqrt(2N); each check allows several of those (stated per test), so a
seeded run passes with margin and a wrong formula (a missing sqrt(dt), a wrong unit) fails by
far more.
"""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from simlink import sensors
from simlink.contract.geodesy import Home, ned_to_geodetic_e7
from simlink.sensors import (
    BaroModel,
    BaroParams,
    GpsModel,
    GpsParams,
    ImuModel,
    ImuParams,
    MagModel,
    MagParams,
    SensorParams,
    gauss_markov,
    noise_free,
)

DT = 0.001
STILL_ACCEL = (0.0, 0.0, -9.80665)
STILL_GYRO = (0.0, 0.0, 0.0)


def rng(seed: int = 1) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(seed))


def white_only(params: ImuParams) -> ImuParams:
    return replace(params, gyro_bias_turn_on_sigma_rad_s=0.0, accel_bias_turn_on_sigma_m_s2=0.0,
                   gyro_bias_random_walk_rad_s2_rt_hz=0.0, accel_bias_random_walk_m_s3_rt_hz=0.0)


def imu_readings(model: ImuModel, readings: int, samples_per_reading: int) -> np.ndarray:
    """(readings, 6): accel xyz, gyro xyz, the vehicle at rest."""
    out = np.empty((readings, 6))
    for i in range(readings):
        for _ in range(samples_per_reading):
            model.add(STILL_ACCEL, STILL_GYRO)
        r = model.read()
        out[i, :3], out[i, 3:] = r.accel_frd_m_s2, r.gyro_frd_rad_s
    return out


# --------------------------------------------------------------------------- the table
def test_the_module_table_is_the_dataclass_defaults():
    rows = [line for line in sensors.__doc__.splitlines() if re.match(r"\| (gyro|accel|mag|baro|gps) \|", line)]
    table = [(cells[0], cells[1], tuple(float(v) for v in cells[2].split(",")))
             for cells in ([c.strip() for c in row.strip("|").split("|")] for row in rows)]
    assert table == sensors.table_values()


def test_the_docs_show_the_same_table():
    docs = (Path(__file__).resolve().parents[2] / "docs" / "px4_sim.md").read_text().splitlines()
    rows = [line for line in sensors.__doc__.splitlines() if line.startswith("| ")]
    assert len(rows) == 28 and all(row in docs for row in rows)


def test_noise_free_sensors_are_refused():
    SensorParams().check_noisy()
    with pytest.raises(ValueError, match="gyro, accel, mag, baro, gps position, gps velocity"):
        noise_free().check_noisy()
    with pytest.raises(ValueError, match="baro"):
        replace(SensorParams(), baro=replace(BaroParams(), pressure_noise_pa=0.0)).check_noisy()


# --------------------------------------------------------------------------- IMU
def test_imu_white_noise_follows_its_density_at_any_averaging():
    """σ of a reading averaging n samples of dt is N/sqrt(n dt): 1 ms samples, averaged 1 (the
    sample itself), 4 (PX4's 250 Hz) and 16 at a time; 4000 readings each, ±5 % (≈ 4.5 standard
    errors). The slope of log σ against log averaging time is the white-noise −1/2 (Allan)."""
    params = white_only(ImuParams())
    sigmas = []
    for n in (1, 4, 16):
        readings = imu_readings(ImuModel(params, rng(n), DT), 4000, n)
        accel_sigma = readings[:, :3].std(axis=0)
        gyro_sigma = readings[:, 3:].std(axis=0)
        expected_accel = params.accel_noise_density_m_s2_rt_hz / math.sqrt(n * DT)
        expected_gyro = params.gyro_noise_density_rad_s_rt_hz / math.sqrt(n * DT)
        np.testing.assert_allclose(accel_sigma, expected_accel, rtol=0.05)
        np.testing.assert_allclose(gyro_sigma, expected_gyro, rtol=0.05)
        np.testing.assert_allclose(readings[:, :3].mean(axis=0), STILL_ACCEL, atol=5 * expected_accel / 60)
        sigmas.append(gyro_sigma.mean())
    slope = np.polyfit(np.log([1, 4, 16]), np.log(sigmas), 1)[0]
    assert slope == pytest.approx(-0.5, abs=0.03)


def test_imu_turn_on_bias_is_constant_without_walk_and_has_its_sigma_across_seeds():
    params = replace(ImuParams(), gyro_bias_random_walk_rad_s2_rt_hz=0.0, accel_bias_random_walk_m_s3_rt_hz=0.0)
    biases = []
    for seed in range(300):
        model = ImuModel(params, rng(seed), DT)
        biases.append(model.gyro_bias_frd_rad_s + model.accel_bias_frd_m_s2)   # (the walk is 0)
    biases = np.array(biases)
    # 900 draws per sensor: σ within ±10 % (≈ 4 standard errors)
    assert biases[:, :3].std() == pytest.approx(params.gyro_bias_turn_on_sigma_rad_s, rel=0.1)
    assert biases[:, 3:].std() == pytest.approx(params.accel_bias_turn_on_sigma_m_s2, rel=0.1)
    model = ImuModel(params, rng(7), DT)
    start = model.gyro_bias_frd_rad_s
    readings = imu_readings(model, 500, 4)
    assert model.gyro_bias_frd_rad_s == start
    # the readings sit on the bias: the mean of 500 readings is within 4 σ/sqrt(500) of it
    sigma = params.gyro_noise_density_rad_s_rt_hz / math.sqrt(4 * DT)
    np.testing.assert_allclose(readings[:, 3:].mean(axis=0), start, atol=4 * sigma / math.sqrt(500))


def test_imu_bias_walk_grows_as_a_random_walk_and_settles_as_gauss_markov():
    """Walk only, at dt = 10 ms: the increments b[k+1] − φ b[k] have σ_d (from 20 000 steps,
    ±3 %), which for t ≪ τ is σ_w sqrt(dt); with a short τ = 2 s the walk is stationary with
    variance σ_w² τ / 2 (±15 %: 20 000 steps are 100 correlation times)."""
    dt = 0.01
    for tau in (300.0, 2.0):
        params = replace(white_only(ImuParams()), accel_noise_density_m_s2_rt_hz=0.0,
                         gyro_noise_density_rad_s_rt_hz=0.0, accel_bias_random_walk_m_s3_rt_hz=6e-3,
                         accel_bias_correlation_time_s=tau)
        model = ImuModel(params, rng(3), dt)
        walk = np.empty((20000, 3))
        for k in range(len(walk)):
            model.add(STILL_ACCEL, STILL_GYRO)
            walk[k] = model.accel_walk_frd_m_s2
        phi, sigma_d = gauss_markov(6e-3, tau, dt)
        increments = walk[1:] - phi * walk[:-1]
        assert increments.std() == pytest.approx(sigma_d, rel=0.03)
        if tau == 300.0:
            assert sigma_d == pytest.approx(6e-3 * math.sqrt(dt), rel=1e-4)
        else:
            assert walk[2000:].std() == pytest.approx(6e-3 * math.sqrt(tau / 2.0), rel=0.15)
    assert gauss_markov(1.0, math.inf, 0.04) == (1.0, 0.2)


def test_imu_read_needs_a_sample():
    model = ImuModel(ImuParams(), rng(), DT)
    with pytest.raises(ValueError):
        model.read()
    model.add(STILL_ACCEL, STILL_GYRO)
    assert model.read().sample_count == 1


# --------------------------------------------------------------------------- magnetometer
def test_mag_field_is_the_wmm_field_at_home_rotated_into_the_body():
    mag = MagModel(noise_free().mag, rng(), 0.004)
    level = mag.read((1.0, 0.0, 0.0, 0.0))
    north, east, down = level
    assert math.hypot(north, east, down) == pytest.approx(0.482)
    assert math.degrees(math.atan2(down, math.hypot(north, east))) == pytest.approx(63.2)
    assert math.degrees(math.atan2(east, north)) == pytest.approx(3.4)
    # yawed 90° right: the field's north component points along −y of the body
    c = math.cos(math.pi / 4)
    x, y, z = mag.read((c, 0.0, 0.0, c))
    assert (x, y, z) == pytest.approx((east, -north, down))


@pytest.mark.parametrize("hard_iron_gauss", [5.0e-3, 0.0])
def test_mag_noise_and_bias(hard_iron_gauss):
    """A hard-iron offset when one is configured; the default (calibrated, as Gazebo's) has
    none: its bias is the walk alone, σ_w √T ≈ 5e-5 G after the 20 s read here."""
    params = replace(MagParams(), bias_turn_on_sigma_gauss=hard_iron_gauss)
    assert MagParams().bias_turn_on_sigma_gauss == 0.0
    mag = MagModel(params, rng(5), 0.004)
    readings = np.array([mag.read((1.0, 0.0, 0.0, 0.0)) for _ in range(5000)])
    sigma = params.noise_density_gauss_rt_hz / math.sqrt(0.004)
    np.testing.assert_allclose(readings.std(axis=0), sigma, rtol=0.06)   # 5000 readings: ±6 % ≈ 6 s.e.
    bias = np.array(mag.bias_frd_gauss)
    walk_sigma = params.bias_random_walk_gauss_s_rt_hz * math.sqrt(5000 * 0.004)
    assert 0.0 < np.abs(bias).max() < 5 * max(params.bias_turn_on_sigma_gauss, walk_sigma)
    assert (np.abs(bias).max() > 5 * walk_sigma) == (hard_iron_gauss > 0.0)
    np.testing.assert_allclose(readings.mean(axis=0) - bias, params.field_ned_gauss, atol=5 * sigma / math.sqrt(5000))


# --------------------------------------------------------------------------- barometer
def test_baro_pressure_altitude_and_temperature_at_home():
    baro = BaroModel(noise_free().baro, rng(), 0.004)
    home = baro.read(488.0)
    assert home.abs_pressure_hpa == pytest.approx(955.9, abs=0.1)        # ISA at 488 m
    assert home.pressure_altitude_m == pytest.approx(488.0, abs=1e-6)
    assert home.temperature_c == pytest.approx(15.0 - 0.0065 * 488.0)
    assert baro.read(0.0).abs_pressure_hpa == pytest.approx(1013.25)
    # 1 m up is about 0.11 hPa less
    assert home.abs_pressure_hpa - baro.read(489.0).abs_pressure_hpa == pytest.approx(0.113, abs=0.003)


def test_baro_noise_and_drift():
    params = BaroParams()
    baro = BaroModel(replace(params, drift_random_walk_pa_rt_s=0.0), rng(2), 0.004)
    pressures = np.array([baro.read(488.0).abs_pressure_hpa for _ in range(5000)]) * 100.0
    assert pressures.std() == pytest.approx(params.pressure_noise_pa, rel=0.06)
    # the drift alone: 300 independent 60 s walks have σ = 0.1 Pa/√s · √60 (±15 %)
    ends = []
    for seed in range(300):
        drift = BaroModel(replace(params, pressure_noise_pa=0.0), rng(seed), 0.1)
        for _ in range(600):
            drift.read(488.0)
        ends.append(drift.drift_pa)
    assert np.std(ends) == pytest.approx(params.drift_random_walk_pa_rt_s * math.sqrt(60.0), rel=0.15)


# --------------------------------------------------------------------------- GPS
def moving_east(gps: GpsModel, until_us: int, step_us: int = 4000, speed_m_s: float = 3.0):
    """Push a vehicle flying east at ``speed_m_s`` (and 1 m/s up) from t = 1 s; the fixes."""
    fixes = []
    for t in range(1_000_000 + step_us, until_us + 1, step_us):
        age = (t - 1_000_000) * 1e-6
        gps.push(t, (0.0, speed_m_s * age, -1.0 * age), (0.0, speed_m_s, -1.0))
        if gps.due(t):
            fixes.append(gps.read(t))
    return fixes


def test_gps_rate_and_latency_are_exactly_as_configured():
    home = Home()
    for delay_s in (0.12, 0.2):
        gps = GpsModel(replace(noise_free().gps, delay_s=delay_s), rng(), home)
        fixes = moving_east(gps, 3_000_000)
        assert [f.time_usec for f in fixes] == list(range(1_100_000, 3_000_001, 100_000))   # 10 Hz
        for fix in fixes[3:]:
            age = (fix.time_usec - 1_000_000) * 1e-6 - delay_s         # the truth delay_s earlier
            assert (fix.lat, fix.lon, fix.alt) == ned_to_geodetic_e7(0.0, 3.0 * age, -age, home)
        assert (fixes[-1].vn, fixes[-1].ve, fixes[-1].vd, fixes[-1].vel) == (0, 300, -100, 300)
        assert fixes[-1].cog == 9000                                   # east
        assert (fixes[0].fix_type, fixes[0].satellites_visible, fixes[0].eph, fixes[0].epv) == (3, 10, 90, 178)


def test_gps_noise():
    params = GpsParams()
    gps = GpsModel(params, rng(4), Home())
    fixes = []
    for k in range(3000):
        t = 1_000_000 + 100_000 * (k + 1)
        gps.push(t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        fixes.append(gps.read(t))
    lat = np.array([f.lat for f in fixes]) * 1e-7
    north_m = np.radians(lat - Home().latitude_deg) * 6_371_000.0
    assert north_m.std() == pytest.approx(params.horizontal_noise_m, rel=0.07)
    assert np.std([f.alt for f in fixes]) * 1e-3 == pytest.approx(params.vertical_noise_m, rel=0.07)
    assert np.std([f.vd for f in fixes]) * 1e-2 == pytest.approx(params.velocity_noise_ned_m_s[2], rel=0.07)
    assert {f.cog for f in fixes if f.vel < 10} == {65535}             # no course when (nearly) still


# --------------------------------------------------------------------------- determinism
def test_same_seed_same_readings_other_seed_other_readings():
    def run(seed):
        imu = ImuModel(ImuParams(), rng(seed), DT)
        mag, baro = MagModel(MagParams(), rng(seed + 100), 0.004), BaroModel(BaroParams(), rng(seed + 200), 0.004)
        out = [imu_readings(imu, 50, 4).tobytes()]
        out += [mag.read((1.0, 0.0, 0.0, 0.0)) + tuple(baro.read(488.0)) for _ in range(50)]
        return out
    assert run(1) == run(1)
    assert run(1) != run(2)


def test_the_normal_stream_does_not_depend_on_the_block_size():
    a, b = sensors.NormalStream(rng(9), 5, block_rows=3), sensors.NormalStream(rng(9), 5, block_rows=64)
    assert [a.row() for _ in range(20)] == [b.row() for _ in range(20)]
