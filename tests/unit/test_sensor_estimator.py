"""The sensor estimator (SYS_EST_SRC 1, autopilot/core/sensor_estimator.py): its filters, its
convergence on a vehicle at rest, and the checks that turn bad sensor input into faults
(docs/estimation.md). Pure: the simulator's sensor frames (simlink/hil_sensors.py) are fed
to the estimator directly, no controller, no link."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from autopilot.core import sensor_estimator as se
from autopilot.core.sensor_estimator import (
    EST_ACCEL_ERROR,
    EST_ATTITUDE,
    EST_POS_HORIZ_ABS,
    Butterworth2,
    EstimatorConfig,
    GpsReading,
    SensorEstimator,
)
from params.schema import ParamSchema
from simlink.contract.scenario import parse_scenario
from simlink.hil_sensors import SensorFrames
from simlink.sensors import GpsParams, MagParams
from simlink.simulator import Simulator


def grounded(seed: int = 1, faults=()):
    """A disarmed vehicle resting on the ground in the sensor mode, and its sensors."""
    scenario = parse_scenario({"name": "rest", "sensors": True, "duration_s": 60.0, "seed": seed,
                               "sensor_faults": list(faults)})
    sim = Simulator(scenario)
    return sim, SensorFrames(sim)


def gps_reading(fix):
    return None if fix is None else GpsReading(fix.time_usec, fix.fix_type, fix.lat, fix.lon, fix.alt,
                                               fix.vn, fix.ve, fix.vd, fix.satellites_visible)


def run(sim, frames, est, steps, mangle=None):
    """``steps`` steps of the resting vehicle through ``est``; ``mangle(k, sensor, gps)`` may
    replace what the estimator is given. Returns the last estimate."""
    out = None
    for _ in range(steps):
        sensor, fix = frames.read()
        gps = gps_reading(fix)
        if mangle is not None:
            sensor, gps = mangle(sim.step_index, sensor, gps)
        out = est.update(sensor, gps)
        sim.step((0.0, 0.0, 0.0, 0.0), False)
    return out


# -- the filters ------------------------------------------------------------------------------

@pytest.mark.parametrize("cutoff_hz", [40.0, 20.0, 5.0])
def test_butterworth_is_scipys_second_order_butterworth(cutoff_hz):
    """PX4's LowPassFilter2p is the bilinear second-order Butterworth: scipy's butter(2, fc)
    on the same samples, started at the first sample's steady state (lfilter_zi)."""
    rng = np.random.default_rng(3)
    x = 0.3 + 0.1 * rng.standard_normal(500)
    b, a = signal.butter(2, cutoff_hz, fs=1000.0)
    expected, _ = signal.lfilter(b, a, x, zi=signal.lfilter_zi(b, a) * x[0])
    got = Butterworth2(1000.0, cutoff_hz).run(list(x))
    assert np.allclose(got, expected, rtol=0, atol=1e-12)


def test_zero_cutoff_passes_through():
    assert Butterworth2(1000.0, 0.0).run([1.0, -2.0, 3.0]) == [1.0, -2.0, 3.0]
    assert not Butterworth2(1000.0, 600.0).enabled        # above Nyquist: off, as PX4


def test_rate_filters_follow_the_params():
    """With both cutoffs 0 the controllers' rates are the gyro minus the bias, sample by sample."""
    sim, frames = grounded()
    est = SensorEstimator(EstimatorConfig(gyro_cutoff_hz=0.0, dgyro_cutoff_hz=0.0))
    for _ in range(5):
        sensor, fix = frames.read()
        out = est.update(sensor, gps_reading(fix))
        sim.step((0.0,) * 4, False)
    bias = est.gyro_bias
    roll, pitch, _ = out.euler_rad
    rates = (sensor.xgyro - bias[0], sensor.ygyro - bias[1], sensor.zgyro - bias[2])
    # body_rates_to_euler_rates of the unfiltered rates
    from simlink.contract.frames import body_rates_to_euler_rates
    assert out.euler_rate_rad_s == pytest.approx(body_rates_to_euler_rates(roll, pitch, *rates), abs=1e-12)


# -- convergence at rest ----------------------------------------------------------------------

def test_at_rest_the_estimate_converges_to_the_floors():
    """10 s on the ground: the tilt error ends within the accelerometer-bias floor |b_a,xy|/g
    (+0.2°), the heading within the hard-iron floor (+1°), the position within 0.3 m, the
    gyro bias of roll and pitch within 1e-3 rad/s of the truth (yaw: 3e-3, from the
    magnetometer alone)."""
    sim, frames = grounded(seed=2)
    est = SensorEstimator(EstimatorConfig())
    out = run(sim, frames, est, 10_000)
    floors = frames.floors()
    s = sim.state
    roll, pitch, yaw = out.euler_rad
    tilt_err = math.degrees(math.hypot(roll - s[6], pitch - s[7]))
    assert tilt_err < floors["tilt_deg"] + 0.2, (tilt_err, floors)
    assert abs(math.degrees(se._wrap(yaw - s[8]))) < floors["heading_deg"] + 1.0
    assert math.dist(out.position_ned_m[:2], s[0:2]) < 0.3
    assert abs(out.position_ned_m[2] - s[2]) < 0.15
    true_bias = frames.imu.gyro_bias_frd_rad_s
    assert abs(est.gyro_bias[0] - true_bias[0]) < 1e-3 and abs(est.gyro_bias[1] - true_bias[1]) < 1e-3
    assert abs(est.gyro_bias[2] - true_bias[2]) < 3e-3
    status = est.status()
    assert status.flags & EST_ATTITUDE and status.flags & EST_POS_HORIZ_ABS and not status.faults
    assert max(status.vel_ratio, status.pos_horiz_ratio, status.pos_vert_ratio, status.mag_ratio) < 1.0


def test_same_readings_same_estimate():
    """Deterministic: two estimators on the same seed's readings agree bit for bit; another
    seed's readings differ."""
    outs = []
    for seed in (4, 4, 5):
        sim, frames = grounded(seed)
        outs.append(run(sim, frames, SensorEstimator(EstimatorConfig()), 600))
    assert outs[0] == outs[1] and outs[0] != outs[2]


# -- the checks: bad input is a fault, never a NaN in the estimate -----------------------------

def _finite(est) -> bool:
    return all(math.isfinite(v) for part in est[1:] for v in part)


def _aligned():
    sim, frames = grounded(seed=3)
    est = SensorEstimator(EstimatorConfig())
    run(sim, frames, est, 2000)
    return sim, frames, est


def test_a_short_imu_dropout_is_bridged():
    """20 ms of NaN IMU samples (below IMU_TIMEOUT_S): no fault, a finite estimate within
    0.1° and 2 cm of a twin's that saw the real samples (at rest, holding the last filtered
    rates is what the gyro would have said)."""
    nan = float("nan")
    twins = []
    for mangle in (None, lambda k, s, g: (s._replace(xacc=nan, ygyro=nan), g)):
        sim, frames, est = _aligned()
        out = run(sim, frames, est, 20, mangle)
        twins.append((est, out))
    (_, clean), (est, out) = twins
    assert not est.faults and _finite(out) and est.imu_rejected == 20
    assert max(abs(a - b) for a, b in zip(out.euler_rad, clean.euler_rad)) < math.radians(0.1)
    assert math.dist(out.position_ned_m, clean.position_ned_m) < 0.02


@pytest.mark.parametrize("kind", ["nan", "stuck", "saturate"])
def test_a_failed_imu_is_a_fault_and_the_estimate_stays_finite(kind):
    """NaN, a stuck IMU (the same reading repeated) and a saturated one (full scale): the
    fault ``imu`` after IMU_TIMEOUT_S (plus IMU_STUCK_SAMPLES for a stuck one), ESTIMATOR_STATUS
    without the attitude flag and with ACCEL_ERROR, and a finite (coasting) estimate."""
    sim, frames, est = _aligned()
    stuck = {}

    def mangle(k, s, g):
        if kind == "nan":
            return s._replace(xgyro=float("nan"), zacc=float("nan")), g
        if kind == "stuck":
            stuck.setdefault("s", s)
            return stuck["s"]._replace(time_usec=s.time_usec, fields_updated=s.fields_updated), g
        return s._replace(xgyro=math.radians(2000.0), yacc=16.0 * 9.80665), g

    out = run(sim, frames, est, 40, mangle)
    assert not est.faults                       # within the timeout: bridged
    out = run(sim, frames, est, 40, mangle)
    assert est.faults == {"imu"} and _finite(out)
    status = est.status()
    assert not status.flags & EST_ATTITUDE and status.flags & EST_ACCEL_ERROR
    assert out.euler_rate_rad_s == pytest.approx((0.0, 0.0, 0.0), abs=0.05)


def test_gps_loss_is_a_fault_and_a_returning_gps_clears_it():
    """No fix for GPS_TIMEOUT_S: fault ``gps`` (position invalid in ESTIMATOR_STATUS); the
    fixes come back: taken at once (a reset), the fault clears."""
    sim, frames, est = _aligned()
    run(sim, frames, est, 900, lambda k, s, g: (s, None))
    assert not est.faults                       # 0.9 s: not yet
    run(sim, frames, est, 200, lambda k, s, g: (s, None))
    assert est.faults == {"gps"} and not est.status().flags & EST_POS_HORIZ_ABS
    out = run(sim, frames, est, 200)
    assert not est.faults and math.dist(out.position_ned_m[:2], sim.state[0:2]) < 0.5


def test_a_gps_glitch_is_rejected():
    """Fixes 50 m off for 0.5 s: rejected (gps_glitches counted, GPS_GLITCH flag on), the
    estimate does not move."""
    sim, frames, est = _aligned()
    before = est.estimate.position_ned_m

    def glitch(k, s, g):
        return s, None if g is None else g._replace(lat=g.lat + 4500)     # ≈ 50 m north
    out = run(sim, frames, est, 500, glitch)
    assert est.gps_glitches == 5 and not est.faults
    assert est.status().flags & se.EST_GPS_GLITCH
    assert math.dist(out.position_ned_m, before) < 0.3


def test_a_fix_without_3d_or_with_nan_is_dropped():
    sim, frames, est = _aligned()
    before = est.estimate.position_ned_m
    out = run(sim, frames, est, 300, lambda k, s, g: (s, None if g is None else g._replace(fix_type=1)))
    out = run(sim, frames, est, 300, lambda k, s, g: (s, None if g is None else g._replace(vn=float("nan"))))
    assert _finite(out) and math.dist(out.position_ned_m, before) < 0.3 and est.gps_glitches == 0


def test_a_baro_step_is_rejected_and_the_height_comes_from_the_gps():
    """The barometer jumps 5 m up (beyond BARO_GATE_M): rejected, fault ``baro`` after
    BARO_FAULT_S, the height then from the GPS; the altitude estimate never follows the step."""
    sim, frames, est = _aligned()
    truth_down = sim.state[2]

    def step(k, s, g):
        return s._replace(pressure_alt=s.pressure_alt + 5.0), g
    downs = []
    for _ in range(30):
        out = run(sim, frames, est, 100, step)
        downs.append(out.position_ned_m[2])
    assert est.faults == {"baro"}
    assert max(abs(d - truth_down) for d in downs) < 0.5
    assert est.status().pos_vert_ratio > 1.0


def test_a_small_baro_step_inside_the_gate_is_followed_slowly():
    """A 0.5 m step is a plausible reading (inside the gate): followed, over the vertical
    filter's time constant, not at once."""
    sim, frames, est = _aligned()
    start = est.estimate.position_ned_m[2]
    out = run(sim, frames, est, 100, lambda k, s, g: (s._replace(pressure_alt=s.pressure_alt + 0.5), g))
    assert not est.faults
    assert -0.45 < out.position_ned_m[2] - start < -0.05


def test_no_estimate_before_a_usable_first_sample():
    sim, frames = grounded()
    est = SensorEstimator(EstimatorConfig())
    sensor, _ = frames.read()
    assert est.update(sensor._replace(xacc=float("nan"))) is None
    assert est.update(sensor) is not None


# -- the params ------------------------------------------------------------------------------

def test_estimator_param_defaults_match_the_simulator():
    """EKF2_MAG_DECL is the declination quad-sim serves at the default home, EKF2_GPS_DELAY
    its GPS latency; the filters default to PX4's (IMU_GYRO_CUTOFF 40 Hz, IMU_DGYRO_CUTOFF
    20 Hz since v1.17) and the source to the sensors (issue 21: as PX4 flies)."""
    schema = ParamSchema.load()
    assert schema["EKF2_MAG_DECL"].default == pytest.approx(MagParams().declination_deg)
    assert schema["EKF2_GPS_DELAY"].default == pytest.approx(GpsParams().delay_s * 1000.0)
    assert (schema["IMU_GYRO_CUTOFF"].default, schema["IMU_DGYRO_CUTOFF"].default) == (40.0, 20.0)
    assert schema["SYS_EST_SRC"].default == 1 and dict(schema["SYS_EST_SRC"].values) == {0: "State",
                                                                                          1: "Sensors"}
    config = EstimatorConfig()
    assert (config.gyro_cutoff_hz, config.dgyro_cutoff_hz) == (40.0, 20.0)
    assert config.gps_delay_s == pytest.approx(GpsParams().delay_s)
