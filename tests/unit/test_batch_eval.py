"""Tests for autopilot.tuning.batch_eval: the batched closed loop against the SITL's code path.

With ``quantize=True`` the batch applies the MAVLink field types as the SITL does, and a batch
of one is the in-process flight bit for bit (test_quantized_batch_of_one_is_the_in_process_flight).
By default (what PSO and the campaigns fly) it skips them, so it misses the wire's
quantization (float32 attitude quaternion and gyro, 1 mm altitude, 1 cm/s velocity, float32
motor commands). Measured on paper-step with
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

from autopilot.core.control import _wrap_pi_inplace, wrap_pi, wrap_pi_batch
from autopilot.core.pid import BatchPid, Pid, PidGains
from autopilot.sitl.inprocess import fly_in_process, on_the_state_loop
from autopilot.tuning import batch_eval as be
from autopilot.tuning.report import axis_metrics
from params.schema import ParamSchema
from params.store import ParamStore
from simlink.contract.scenario import load_scenario, parse_scenario
from simlink.simulator import RECORD_COLUMNS, Simulator

PROP = settings(derandomize=True, database=None, deadline=None, max_examples=200)
PAPER = load_scenario("paper-step")
SHORT = replace(PAPER, duration_s=2.5)          # the step and the first gust (at 2 s)
PARAMS = ParamStore(ParamSchema.load()).values()
DEFAULTS = be.default_gains(PARAMS)

def takeoff_scenario(duration_s: float = 3.0, gust_t_s: float = 1.5, change_t_s: float = 2.0):
    """A take-off from the ground in attitude mode with a gust and a mid-flight plant change
    (also tests/unit/test_batch_sensors.py's, shorter)."""
    return parse_scenario({
        "name": "takeoff-attitude", "duration_s": duration_s, "seed": 5, "ground": True,
        "airborne": False,
        "setpoints": [{"t_s": 0.0, "mode": "attitude", "altitude_m": 2.0, "roll_deg": 3.0,
                       "pitch_deg": -2.0, "yaw_deg": 10.0}],
        "disturbances": [{"t_s": gust_t_s, "duration_s": 0.1, "thrust_n": -0.8, "roll_nm": 0.05,
                          "yaw_nm": -0.02}],
        "vehicle": {"mass_scale": 1.1},
        "vehicle_changes": [{"t_s": change_t_s, "mass_scale": 1.3,
                             "motor_efficiency": [0.9, 1.0, 1.0, 1.0]}],
    })


TAKEOFF = takeoff_scenario()


def state_loop_flight(scenario):
    """The in-process flight of the loop the batch twins: the paper's measured state
    (SYS_EST_SRC 0; the default flies the sensors: tests/unit/test_batch_sensors.py)."""
    store = ParamStore(ParamSchema.load())
    return fly_in_process(on_the_state_loop(scenario, store), store)


def sitl_ise(scenario):
    sim, _ = state_loop_flight(scenario)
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


@pytest.mark.parametrize("scenario", [replace(PAPER, duration_s=3.0), TAKEOFF],
                         ids=["paper-step", "takeoff-plant-change"])
def test_quantized_batch_of_one_is_the_in_process_flight(scenario):
    """With the MAVLink field types applied as the SITL applies them (quantize=True), an
    N = 1 batch flies the in-process flight itself: the same truth, bit for bit, at every
    step (the ground, the gust and the plant change included). The ISE then agrees to the
    last few bits: the batch sums it step by step, axis_metrics with a trapezoid over the
    record (another summation order), hence 1e-13 relative (measured: up to 2.5e-15)."""
    sim, _ = state_loop_flight(scenario)
    batch = be.evaluate(scenario, base_params=PARAMS, record=True, quantize=True)
    record = sim.record
    column = {name: i for i, name in enumerate(RECORD_COLUMNS)}
    for axis, name, sign in (("roll", "roll_rad", 1.0), ("pitch", "pitch_rad", 1.0),
                             ("yaw", "yaw_rad", 1.0), ("altitude", "down_m", -1.0)):
        assert np.array_equal(batch.responses[axis][:, 0], sign * record[:, column[name]]), axis
    sitl = {axis: m["ise"] for axis, m in axis_metrics(record, scenario).items()}
    for axis in batch.step_axes:
        assert batch.ise[axis][0] == pytest.approx(sitl[axis], rel=1e-13, abs=0.0), axis
    # and without the quantization it is another flight (what the tolerances above measure)
    plain = be.evaluate(scenario, base_params=PARAMS, record=True)
    assert not np.array_equal(plain.responses["roll"], batch.responses["roll"])


def test_reference_integrator_gives_the_same_numbers():
    # integrator="reference" steps simlink.dynamics.rk4_step itself on the full state
    scenario = replace(TAKEOFF, duration_s=2.2)
    gains = spread_gains(3, seed=4)
    fused = be.evaluate(scenario, gains, PARAMS, seeds=[1, 2, 3])
    reference = be.evaluate(scenario, gains, PARAMS, seeds=[1, 2, 3], integrator="reference")
    assert_same_rows(fused, reference, slice(None), slice(None))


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


# -- the vectorised controller pieces (the rest: reference x scalar x batch, test_equivalence.py)

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


def test_vectorised_pid_with_explicit_error_and_finite_difference_rate():
    batch = BatchPid([1.0, 2.0], [0.5, 0.0], [0.1, 0.3], [10.0, 10.0])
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
    wrapped = wrap_pi_batch(np.array(angles))
    assert [float(w) for w in wrapped] == [wrap_pi(a) for a in angles]
    inplace = np.array(angles, dtype=float)
    _wrap_pi_inplace(inplace, np.empty(len(angles), dtype=bool))
    assert np.array_equal(inplace, wrapped)
