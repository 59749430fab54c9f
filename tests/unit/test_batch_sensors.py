"""The batch evaluator's sensor loop (autopilot.tuning.batch_sensors) against the vehicle's.

A batch of one on the sensor loop is the in-process sensor flight (fly_in_process, the
sensor mode: simlink.hil_sensors, the SensorEstimator, the IMU_GYRO_CUTOFF/IMU_DGYRO_CUTOFF
filters) bit for bit: the same truth at every step. Every numpy operation of the twin is the
scalar code's on the same operands (numpy's sin, cos, atan2, asin and pow give libm's results
on this platform, a Python ``x ** 2`` is taken as ``np.power`` with an array exponent, not
``x * x``, and the covariance's stacked matmul calls the same BLAS kernel per slice).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_batch_eval import takeoff_scenario

from autopilot.sitl.inprocess import fly_in_process
from autopilot.tuning import batch_eval as be
from autopilot.tuning.report import axis_metrics
from params.schema import ParamSchema
from params.store import ParamStore
from simlink.contract.scenario import load_scenario, parse_scenario
from simlink.simulator import RECORD_COLUMNS

PARAMS = ParamStore(ParamSchema.load()).values()
# the step, the first GPS fusions and covariance steps, the first gust (at 2 s)
PAPER = replace(load_scenario("paper-step"), duration_s=2.2)
# a take-off from the ground with a gust and a mid-flight plant change (the IMU on the ground)
TAKEOFF = takeoff_scenario(duration_s=1.5, gust_t_s=0.8, change_t_s=1.0)
AXES_RECORD = (("roll", "roll_rad", 1.0), ("pitch", "pitch_rad", 1.0), ("yaw", "yaw_rad", 1.0),
               ("altitude", "down_m", -1.0))


@pytest.mark.parametrize("scenario", [PAPER, TAKEOFF], ids=lambda s: s.name)
def test_a_batch_of_one_on_the_sensor_loop_is_the_in_process_sensor_flight(scenario):
    """Bit for bit: the truth of every step (the ISE then to the summation order's last bits)."""
    assert scenario.sensors                       # the scenario's own loop is the sensors'
    store = ParamStore(ParamSchema.load())
    sim, stack = fly_in_process(scenario, store)
    assert stack.estimate_source == "sensors"
    batch = be.evaluate(scenario, base_params=PARAMS, record=True, sensors=None)
    record = sim.record
    column = {name: i for i, name in enumerate(RECORD_COLUMNS)}
    for axis, name, sign in AXES_RECORD:
        assert np.array_equal(batch.responses[axis][:, 0], sign * record[:, column[name]]), axis
    sitl = {axis: m["ise"] for axis, m in axis_metrics(record, scenario).items()}
    for axis in batch.step_axes:
        assert batch.ise[axis][0] == pytest.approx(sitl[axis], rel=1e-13, abs=0.0), axis
    # and it is another loop than the state model's
    state = be.evaluate(scenario, base_params=PARAMS, record=True, sensors=False)
    assert not np.array_equal(state.responses["roll"], batch.responses["roll"])


def test_member_k_of_a_batch_is_the_batch_of_one_with_its_gains_and_seed():
    """No column feeds another: the shared timing and draws, per-column masks for the gates."""
    scenario = replace(PAPER, duration_s=1.3)
    rng = np.random.default_rng(3)
    defaults = be.default_gains(PARAMS)
    gains = {axis: defaults[axis] * rng.uniform(0.6, 1.6, size=(4, 3)) for axis in ("roll", "yaw")}
    seeds = np.array([1, 7, 1, 2])               # shared seeds share the draws
    batch = be.evaluate(scenario, gains, base_params=PARAMS, seeds=seeds, record=True, sensors=True)
    for k in (0, 1, 3):
        one = be.evaluate(scenario, {a: g[k] for a, g in gains.items()}, base_params=PARAMS,
                          seeds=int(seeds[k]), record=True, sensors=True)
        for axis in be.AXES:
            assert np.array_equal(batch.responses[axis][:, k], one.responses[axis][:, 0]), (k, axis)
            assert np.array_equal(batch.ise[axis][k], one.ise[axis][0], equal_nan=True)


def test_the_sensor_loop_refuses_sensor_faults():
    faulted = replace(PAPER, sensor_faults=parse_scenario({
        "name": "f", "duration_s": 1.0, "setpoints": [{"t_s": 0.0, "mode": "attitude"}],
        "sensor_faults": [{"t_s": 0.5, "sensor": "gps", "kind": "loss"}]}).sensor_faults)
    with pytest.raises(ValueError, match="sensor_faults"):
        be.evaluate(faulted, base_params=PARAMS, sensors=True)
    be.evaluate(replace(faulted, duration_s=0.05), base_params=PARAMS, sensors=False)   # the state loop flies it


def test_pso_tunes_on_the_scenarios_loop():
    """tune_gains flies the scenario's own loop (the sensors by default), or the state model
    when asked: its report is the tuned gains flown on that loop."""
    from autopilot.tuning import pso

    scenario = replace(PAPER, duration_s=0.8)
    schema = ParamSchema.load()
    bounds = pso.gain_bounds(schema, axes=("roll",))
    config = pso.PsoConfig(swarm_size=3, iterations=1, seed=2)
    for sensors, loop in ((None, "sensors"), (False, "state")):
        result = pso.tune_gains(scenario, PARAMS, bounds, config, sensors=sensors)
        assert result.extra["loop"] == loop
        flown = be.evaluate(scenario, {"roll": result.gains["roll"]}, PARAMS, seeds=scenario.seed,
                            sensors=loop == "sensors")
        assert result.validation_ise["roll"] == flown.ise["roll"][0]


def test_the_batch_estimator_is_the_scalar_one_on_bad_samples_glitches_and_baro_steps():
    """Column by column, the estimates of the scalar estimator fed each column's readings, bit
    for bit, where the columns' own decisions differ: a saturated IMU bridged for 20 ms
    (column 1), a GPS fix 5 m off (rejected: a glitch) and a barometer step outside the gate
    for 0.2 s (rejected, then taken again) in column 2."""
    import math

    from autopilot.core.batch_sensor_estimator import BatchSensorEstimator
    from autopilot.core.sensor_estimator import SensorEstimator
    from autopilot.vehicle.flight_stack import FlightStack
    from simlink.contract.geodesy import EARTH_RADIUS_M

    scenario = replace(PAPER, duration_s=1.2)
    store = ParamStore(ParamSchema.load())
    stack = FlightStack(store, scenario, log_steps=0)
    inputs, update = [], stack.estimator.update

    def recording(sensor, gps=None):
        inputs.append((sensor, gps))
        return update(sensor, gps)
    stack.estimator.update = recording
    fly_in_process(scenario, store, stack=stack)
    config = stack.estimator.config
    glitch_lat = round(5.0 / EARTH_RADIUS_M * 180.0 / math.pi * 1e7)

    def column(c, k, sensor, gps):
        if c == 1 and 300 <= k < 320:
            sensor = sensor._replace(xgyro=40.0)                    # beyond ±2000 °/s
        if c == 2 and 500 <= k < 700:
            sensor = sensor._replace(pressure_alt=sensor.pressure_alt + 3.0)
        if c == 2 and gps is not None and gps.time_usec == 800_000:
            gps = gps._replace(lat=gps.lat + glitch_lat)
        return sensor, gps
    scalars = [SensorEstimator(config) for _ in range(3)]
    batch = BatchSensorEstimator(config, 3)
    for k, (sensor, gps) in enumerate(inputs):
        cols = [column(c, k, sensor, gps) for c in range(3)]
        ests = [est.update(s, g) for est, (s, g) in zip(scalars, cols)]
        sensors = [s for s, _ in cols]
        imu = np.array([[s.xacc, s.yacc, s.zacc, s.xgyro, s.ygyro, s.zgyro] for s in sensors]).T
        mag = np.array([[s.xmag, s.ymag, s.zmag] for s in sensors]).T
        fix = None
        if gps is not None:
            fix = {name: np.array([float(getattr(g, name)) for _, g in cols])
                   for name in ("lat", "lon", "alt", "vn", "ve")}
        batch.update(sensor.time_usec, imu, sensor.fields_updated, mag,
                     np.array([s.pressure_alt for s in sensors]), fix)
        for c, est in enumerate(ests):
            expected = (est.position_ned_m[2], *est.euler_rad, est.velocity_ned_m_s[2], *est.euler_rate_rad_s)
            got = (*batch.measured[:, c], *batch.rates[:, c])
            assert got == expected, (k, c)
    assert [s.imu_rejected for s in scalars] == [0, 20, 0] == batch.imu_rejected.tolist()
    assert [s.gps_glitches for s in scalars] == [0, 0, 1] == batch.gps_glitches.tolist()
    assert not any(s.faults for s in scalars) and not batch.faulted.any()
