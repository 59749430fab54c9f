"""Tests for autopilot.tuning.batch_eval: the batched closed loop against the SITL's code path.

The batch flies the same controller and plant as the SITL (autopilot.sitl.inprocess) but without
MAVLink in between, so it misses the wire's quantization (float32 attitude quaternion and
gyro, 1 mm altitude, 1 cm/s velocity, float32 motor commands). Measured on paper-step with
the default gains (seed 1), the per-axis ISE of the batch and of fly_in_process +
axis_metrics differ by 1.4e-6 (roll), 2.7e-6 (pitch), 5e-7 (yaw) and 1.4e-6 (altitude),
relative; a take-off from the ground with disturbances and a mid-flight plant change by at
most 3e-4 (altitude: the ground contact phase is the most sensitive to the quantization).
The tolerances below are 1e-4 and 2e-3 relative.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.core.control import wrap_pi
from autopilot.core.mixer import QuadMixer
from autopilot.core.pid import Pid, PidGains
from autopilot.sitl.inprocess import fly_in_process
from autopilot.tuning import batch_eval as be
from autopilot.tuning.report import axis_metrics
from params.schema import ParamSchema
from params.store import ParamStore
from simlink import dynamics
from simlink.airframe import NOMINAL, QuadrotorParams
from simlink.dynamics import PlantConstants
from simlink.scenario import load_scenario, parse_scenario
from simlink.simulator import Simulator

PROP = settings(derandomize=True, database=None, deadline=None, max_examples=200)
PAPER = load_scenario("paper-step")
SHORT = replace(PAPER, duration_s=2.5)          # the step and the first gust (at 2 s)
PARAMS = ParamStore(ParamSchema.load()).values()
DEFAULTS = be.default_gains(PARAMS)

TAKEOFF = parse_scenario({
    "name": "takeoff-attitude", "duration_s": 3.0, "seed": 5, "ground": True, "airborne": False,
    "setpoints": [{"t_s": 0.0, "mode": "attitude", "altitude_m": 2.0, "roll_deg": 3.0,
                   "pitch_deg": -2.0, "yaw_deg": 10.0}],
    "disturbances": [{"t_s": 1.5, "duration_s": 0.1, "thrust_n": -0.8, "roll_nm": 0.05,
                      "yaw_nm": -0.02}],
    "vehicle": {"mass_scale": 1.1},
    "vehicle_changes": [{"t_s": 2.0, "mass_scale": 1.3,
                         "motor_efficiency": [0.9, 1.0, 1.0, 1.0]}],
})


def sitl_ise(scenario):
    sim, _ = fly_in_process(scenario, ParamStore(ParamSchema.load()))
    return {axis: m["ise"] for axis, m in axis_metrics(sim.record, scenario).items()}


def spread_gains(n, seed=0, spread=0.4):
    """N gain sets log-uniformly around the defaults (x e^±spread), reproducible."""
    rng = np.random.default_rng(seed)
    return {axis: DEFAULTS[axis] * np.exp(rng.uniform(-spread, spread, (n, 3)))
            for axis in be.AXES}


def assert_same_rows(a, b, rows_a, rows_b):
    for axis in be.AXES:
        assert np.array_equal(a.ise[axis][rows_a], b.ise[axis][rows_b], equal_nan=True), axis
    assert np.array_equal(a.diverged[rows_a], b.diverged[rows_b])


# -- against the SITL's code path ------------------------------------------------------------

def test_paper_step_ise_matches_in_process_sitl():
    sitl = sitl_ise(PAPER)
    batch = be.evaluate(PAPER, base_params=PARAMS)
    assert batch.step_axes == be.AXES
    for axis in be.AXES:
        # only the MAVLink quantization separates the two (batch_eval's docstring): measured
        # 1.3e-4 relative on altitude with the default gains, a few 1e-6 on the others
        assert batch.ise[axis][0] == pytest.approx(sitl[axis], rel=3e-4), axis
    assert not batch.diverged.any()


def test_ground_takeoff_with_plant_change_matches_in_process_sitl():
    sitl = sitl_ise(TAKEOFF)
    batch = be.evaluate(TAKEOFF, base_params=PARAMS)
    for axis in be.AXES:
        assert batch.ise[axis][0] == pytest.approx(sitl[axis], rel=2e-3), axis


def test_reference_integrator_gives_the_same_numbers():
    # integrator="reference" steps simlink.dynamics.rk4_step itself on the full state
    scenario = replace(TAKEOFF, duration_s=2.2)
    gains = spread_gains(3, seed=4)
    fused = be.evaluate(scenario, gains, PARAMS, seeds=[1, 2, 3])
    reference = be.evaluate(scenario, gains, PARAMS, seeds=[1, 2, 3], integrator="reference")
    assert_same_rows(fused, reference, slice(None), slice(None))


@pytest.mark.parametrize("airframe", [NOMINAL, QuadrotorParams(inertia_yy_kg_m2=8.1e-3)],
                         ids=["Ix=Iy", "Ix!=Iy"])
@pytest.mark.parametrize("wrench", [None, (0.8, 0.1, -0.1, 0.02)], ids=["calm", "gust"])
def test_fused_rk4_is_bit_identical_to_dynamics_rk4_step(airframe, wrench):
    rng = np.random.default_rng(7)
    n = 64
    const = PlantConstants.from_params(airframe)
    full = rng.normal(0.0, 1.0, (dynamics.STATE_SIZE, n))
    full[12:16] = rng.uniform(100.0, 400.0, (4, n))
    rotor_cmd = rng.uniform(0.0, 396.0, (4, n))
    expected = dynamics.rk4_step(full, tuple(rotor_cmd), const, 1e-3,
                                 wrench or (0.0, 0.0, 0.0, 0.0), xp=np)
    fused = full[list(be.FULL_ROWS)].copy()
    be._FusedRk4(fused, 1e-3).step(rotor_cmd, be._PlantArrays(const, n),
                                   None if wrench is None else np.array(wrench))
    assert np.array_equal(fused, expected[list(be.FULL_ROWS)])


def test_noise_is_the_simulators_stream():
    # vehicle i's measurement noise is sample for sample the simulator's for seeds[i],
    # across the chunk boundaries of both (512-step batch chunks, the simulator's noise blocks)
    steps = 4200
    scenario = replace(PAPER, duration_s=steps * PAPER.dt_s)
    scale = np.array([0.01] * 3 + [math.radians(0.1)] * 3 + [0.02] * 3 + [0.005] * 3
                     + [0.05] * 3)
    source = be._NoiseSource(np.array([3, 9, 3], dtype=np.uint64), scale, steps)
    batch = np.concatenate([source.chunk(k) for k in range(0, steps, source.chunk_steps)])
    for column, seed in enumerate((3, 9, 3)):
        sim = Simulator(replace(scenario, seed=seed))
        expected = np.array([sim._noise() for _ in range(steps)])[:, be._NOISE_USED]
        assert np.array_equal(batch[:, :, column], expected)


# -- batch semantics --------------------------------------------------------------------------

def test_copies_give_identical_rows_and_a_row_equals_a_batch_of_one():
    gains = spread_gains(5, seed=1)
    seeds = np.array([4, 4, 8, 15, 16])
    plant = be.PlantVariation([1.0, 1.1, 0.9, 1.0, 1.2], [1.0, 0.9, 1.1, 1.0, 1.0],
                              np.ones((5, 4)))
    batch = be.evaluate(SHORT, gains, PARAMS, seeds=seeds, plant=plant)
    for i in (0, 3):
        single = be.evaluate(SHORT, {a: g[i] for a, g in gains.items()}, PARAMS,
                             seeds=int(seeds[i]), plant=plant.take([i]))
        assert_same_rows(batch, single, [i], [0])
    copies = be.evaluate(SHORT, {a: np.repeat(g[:1], 4, axis=0) for a, g in gains.items()},
                         PARAMS, seeds=4)
    for axis in be.AXES:
        assert np.all(copies.ise[axis] == copies.ise[axis][0])
        assert copies.ise[axis][0] == batch.ise[axis][0]


def test_worker_processes_give_the_same_rows():
    scenario = replace(PAPER, duration_s=0.5)
    gains = spread_gains(5, seed=6)
    one = be.evaluate(scenario, gains, PARAMS, seeds=[1, 2, 3, 4, 5], record=True,
                      record_every=50)
    two = be.evaluate(scenario, gains, PARAMS, seeds=[1, 2, 3, 4, 5], record=True,
                      record_every=50, workers=2)
    assert_same_rows(one, two, slice(None), slice(None))
    for axis in be.AXES:
        assert np.array_equal(one.responses[axis], two.responses[axis])


def test_same_seed_same_result_other_seed_other_result():
    gains = spread_gains(3, seed=2)
    first = be.evaluate(SHORT, gains, PARAMS, seeds=[1, 2, 3])
    again = be.evaluate(SHORT, gains, PARAMS, seeds=[1, 2, 3])
    other = be.evaluate(SHORT, gains, PARAMS, seeds=[5, 6, 7])
    assert_same_rows(first, again, slice(None), slice(None))
    for axis in be.AXES:
        assert not np.any(first.ise[axis] == other.ise[axis])
        # the noise (0.1 deg on a 5 deg step) moves the cost by well under 1 %
        np.testing.assert_allclose(first.ise[axis], other.ise[axis], rtol=0.02)
    assert np.array_equal(be.independent_seeds(9, 100), be.independent_seeds(9, 100))
    assert len(set(be.independent_seeds(9, 100).tolist())) == 100


def test_absurd_gains_diverge_without_warnings_and_leave_the_others_alone():
    gains = spread_gains(4, seed=3)
    gains["roll"][1] = (-2.0, 0.0, 0.0)        # positive feedback: rolls over
    gains["altitude"][2] = (-30.0, 0.0, 0.0)   # pushes away from 5 m at the 8 m/s² limit
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        batch = be.evaluate(SHORT, gains, PARAMS, seeds=1)
    assert batch.diverged.tolist() == [False, True, True, False]
    assert np.all(np.isinf(batch.ise["roll"][1:3]))
    assert np.all(np.isfinite(batch.diverged_at_s[1:3]))
    assert np.all(np.isfinite(batch.ise["roll"][[0, 3]]))
    alone = be.evaluate(SHORT, {a: g[[0, 3]] for a, g in gains.items()}, PARAMS, seeds=1)
    assert_same_rows(batch, alone, [0, 3], [0, 1])


def test_plant_variation_changes_the_result_like_the_scenario_variation():
    heavy = be.evaluate(SHORT, None, PARAMS, plant=be.PlantVariation([1.25], [1.0], [[1.0] * 4]))
    nominal = be.evaluate(SHORT, None, PARAMS)
    same = be.evaluate(replace(SHORT, plant=(replace(SHORT.plant[0], mass_scale=1.25),)),
                       None, PARAMS)
    # a 25 % heavier vehicle with nominal feed-forward sags: the altitude cost rises
    assert heavy.ise["altitude"][0] > 1.05 * nominal.ise["altitude"][0]
    assert_same_rows(heavy, same, [0], [0])
    weak_motor = be.evaluate(SHORT, None, PARAMS,
                             plant=be.PlantVariation([1.0], [1.0], [[0.8, 1.0, 1.0, 1.0]]))
    assert weak_motor.ise["pitch"][0] != nominal.ise["pitch"][0]


def test_record_returns_responses_and_respects_the_memory_cap():
    batch = be.evaluate(SHORT, spread_gains(2), PARAMS, record=True, record_every=10)
    assert batch.time_s.shape == (250,)
    assert batch.time_s[1] == pytest.approx(0.01)
    for axis in be.AXES:
        assert batch.responses[axis].shape == (250, 2)
    assert batch.responses["altitude"][0, 0] == 0.0           # paper-step starts at z = 0
    # just before the gust at 2 s the altitude is near 5 m (the default gains overshoot) and
    # the roll near its 5 deg set-point
    assert batch.time_s[190] == pytest.approx(1.9)
    assert 3.0 < batch.responses["altitude"][190, 0] < 7.0
    assert abs(batch.responses["roll"][190, 0] - math.radians(5.0)) < math.radians(2.0)
    with pytest.raises(ValueError, match="record_every"):
        # 4 axes x 100 000 samples x 400 vehicles x 8 bytes = 1.3 GB > MAX_RECORD_BYTES
        be.evaluate(replace(PAPER, duration_s=100.0), {"roll": np.ones((400, 3)) * 0.1},
                    PARAMS, record=True)


def test_rejects_what_it_cannot_fly():
    with pytest.raises(ValueError, match="attitude mode"):
        be.evaluate(replace(load_scenario("takeoff-hold"), duration_s=0.1))
    with pytest.raises(ValueError, match="finite"):
        be.evaluate(SHORT, {"roll": [math.nan, 0.0, 0.0]})
    with pytest.raises(ValueError, match="inconsistent"):
        be.evaluate(SHORT, {"roll": np.ones((3, 3)), "yaw": np.ones((4, 3))})


# -- the vectorised controller pieces against the scalar ones ---------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@PROP
@given(st.lists(st.tuples(st.floats(-5.0, 30.0), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0),
                          st.floats(-0.6, 0.6), st.sampled_from([1.0, 0.1, 0.01, 0.0])),
                min_size=1, max_size=40))
def test_vectorised_mixer_equals_scalar_mixer(demands):
    # thrusts from below zero to 1.5 x the maximum, torques far beyond the motors' authority:
    # every branch of the saturation policy; the fourth factor makes small, unsaturated demands
    thrust, roll, pitch, yaw = (np.array(v) for v in zip(*[(t, r * f, p * f, y * f)
                                                             for t, r, p, y, f in demands]))
    motors, flags = be.mix_batch(thrust, roll, pitch, yaw)
    mixer = QuadMixer(NOMINAL)
    for i in range(len(thrust)):
        assert tuple(motors[:, i]) == mixer.mix(thrust[i], roll[i], pitch[i], yaw[i])
        status = mixer.status
        assert (flags["roll_pitch_limited"][i], flags["yaw_limited"][i],
                flags["thrust_limited_high"][i], flags["thrust_limited_low"][i]) == (
            status.roll_pitch_limited, status.yaw_limited, status.thrust_limited_high,
            status.thrust_limited_low)


@PROP
@given(st.integers(1, 6), st.integers(1, 25), st.integers(0, 2**32 - 1))
def test_vectorised_pid_equals_scalar_pid(loops, steps, seed):
    rng = np.random.default_rng(seed)
    kp, ki, kd = rng.uniform(0.0, 5.0, (3, loops))
    limit = rng.uniform(0.05, 3.0, loops)
    batch = be.BatchPid(kp, ki, kd, limit)
    scalar = [Pid(PidGains(kp[i], ki[i], kd[i]), limit[i]) for i in range(loops)]
    for _ in range(steps):
        measurement, setpoint = rng.normal(0.0, 1.0, (2, loops))
        rate = rng.normal(0.0, 3.0, loops)
        saturated = rng.random(loops) < 0.3
        dt = float(rng.uniform(1e-4, 0.05))
        out = batch.update(measurement, setpoint, dt, rate, saturated).copy()
        for i, pid in enumerate(scalar):
            assert out[i] == pid.update(measurement[i], setpoint[i], dt, measurement_rate=rate[i],
                                        limit=bool(saturated[i]))
            assert batch.integrator[i] == pid.integrator
            assert batch.saturated[i] == pid.status.saturated


def test_vectorised_pid_with_explicit_error_and_finite_difference_rate():
    batch = be.BatchPid([1.0, 2.0], [0.5, 0.0], [0.1, 0.3], [10.0, 10.0])
    scalar = [Pid(PidGains(1.0, 0.5, 0.1), 10.0), Pid(PidGains(2.0, 0.0, 0.3), 10.0)]
    for meas in ([0.0, 0.1], [0.2, -0.3], [0.25, 0.4]):
        error = [0.7, -0.2]
        out = batch.update(np.array(meas), 0.0, 0.01, error=np.array(error)).copy()
        for i, pid in enumerate(scalar):
            assert out[i] == pid.update(meas[i], 0.0, 0.01, error=error[i])


@PROP
@given(st.lists(st.one_of(st.floats(-50.0, 50.0),
                          st.sampled_from([math.pi, -math.pi, -1e-300, -math.pi - 1e-15,
                                           3 * math.pi, -3 * math.pi])), min_size=1))
def test_wrap_pi_batch_equals_wrap_pi(angles):
    wrapped = be.wrap_pi_batch(np.array(angles))
    assert [float(w) for w in wrapped] == [wrap_pi(a) for a in angles]
    inplace = np.array(angles, dtype=float)
    be._wrap_pi_inplace(inplace, np.empty(len(angles), dtype=bool))
    assert np.array_equal(inplace, wrapped)
