"""The study tools behind the SMESC notes: tools/altitude_step_size.py, tools/yaw_step_size.py,
tools/coupling_oracle.py, tools/mass_jump_phases.py, tools/default_gains_tradeoff.py."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from autopilot.tuning.batch_eval import evaluate
from simlink.contract.scenario import load_scenario
from tools import (
    altitude_step_size,
    coupling_oracle,
    default_gains_tradeoff,
    mass_jump_phases,
    sensor_calibration_study,
    yaw_step_size,
)


def test_small_altitude_steps_prefer_less_damping_than_the_evaluation_climb():
    tool = altitude_step_size
    gains = np.array([[20.0, 1.5, 5.0], [20.0, 1.5, 8.0]])          # Kd 5 and 8
    # three windows, two measured (one down, one up): the ranking is the same as over the
    # tool's eleven (small 0.0364 vs 0.0389, large 0.0767 vs 0.0634 here)
    small = tool.window_costs(gains, 1.5, 3.0, 3, seed=3)
    large = tool.window_costs(gains, 5.0, 3.0, 3, seed=3)
    evaluation = tool.eval_ise(gains)
    assert small[0] < small[1]                  # 1.5 m steps: Kd 5 scores better
    assert large[1] < large[0]                  # 5 m steps: Kd 8, as the 5 m climb itself
    assert evaluation[1] < evaluation[0]
    # the windows flip around the hover altitude, one per window
    scenario = tool.window_scenario(4.0, 3.0, 3)
    assert [sp.altitude_m for sp in scenario.setpoints] == [5.0, 7.0, 3.0, 7.0]


@pytest.mark.heavy
def test_yaw_windows_rank_like_the_evaluation_at_10_degrees_not_at_30():
    tool = altitude_step_size
    # the defaults, PSO's nominal yaw gains, a softer set
    gains = np.array([[0.15, 0.02, 0.06], [8.0, 0.11, 0.57], [2.0, 0.05, 0.3]])
    evaluation = tool.eval_ise(gains, "yaw")
    assert list(np.argsort(evaluation)) == [1, 2, 0]
    # three windows, two measured (ten: 0.0417, 0.0094, 0.0108; thirty: 0.0167 vs 0.0155 here)
    ten = tool.window_costs(gains, math.radians(10.0), 1.5, 3, seed=3, axis="yaw")
    thirty = tool.window_costs(gains, math.radians(30.0), 1.5, 3, seed=3, axis="yaw")
    assert list(np.argsort(ten)) == [1, 2, 0]
    assert thirty[2] < thirty[1]                # saturated steps prefer the softer set
    # the yaw set-point flips around the hover heading; the altitude stays
    scenario = tool.window_scenario(0.2, 1.5, 3, "yaw")
    assert [sp.yaw_rad for sp in scenario.setpoints] == [0.0, 0.1, -0.1, 0.1]
    assert {sp.altitude_m for sp in scenario.setpoints} == {5.0}
    rows = yaw_step_size.study([10.0], 12, 1.5, 2, seed=3, noise_seeds=8)
    assert len(rows) == 1 and rows[0][0] == 10.0 and rows[0][3] >= 1.0
    assert 0.0 < rows[0][4] < 0.05              # ln J noise of one window: far below β


def test_coupling_oracle_search_never_ends_above_its_start():
    tool = coupling_oracle
    # the evaluation flight cut to its first 3 s (the 5 deg yaw step settles within them): the
    # claims hold by construction whatever the flight, so a short one tests them as well
    scenario = replace(load_scenario("paper-step-nodist", seed=7), duration_s=3.0)
    others = {"roll": [5.0, 0.5, 0.3], "pitch": [5.0, 0.5, 0.3], "yaw": [0.15, 0.02, 0.06],
              "altitude": [20.0, 1.5, 8.0]}
    start = (others["yaw"],)
    best_ise, best = tool.best_for_axis(scenario, 7, others, "yaw", 4, np.random.default_rng(1), start)
    # the returned gains and the start flown again, side by side (a batch row does not depend
    # on its neighbours)
    flown, start_ise = evaluate(scenario, {a: np.asarray([best if a == "yaw" else others[a], others[a]],
                                                         dtype=float) for a in others},
                                seeds=7).ise["yaw"]
    assert best_ise == flown                    # the gains it returns are the ones it scored
    assert best_ise <= start_ise                # the start is a candidate
    lo, hi = tool.log_bounds("yaw")
    assert np.all(np.log(best) >= lo - 1e-12) and np.all(np.log(best) <= hi + 1e-12)


def test_climb_excitation_climbs_and_never_goes_below_the_held_altitude():
    tool = mass_jump_phases
    # no mass change (the "jump" at 0 s, flown 8 s: the first 6 s climb cycle from 1.25 s and the
    # start of the next; lowest 4.85 m, highest 9.80 m, 9.96 m over 16 s): the session's 4 m
    # climbs from 5 m, and returns to 5 m, not below it
    _, low, high = tool.fly((1, 4.0, 6.0, 1.0, 0.0, 11))
    assert 5.0 + 0.9 * 4.0 < high < 5.0 + 4.0 + 2.0
    assert low > 4.5
    # the ±0.75 m square wave goes at least its half step below it (3.95 m, as over 16 s)
    _, low, high = tool.fly((0, 1.5, 3.0, 1.0, 0.0, 11))
    assert low < 5.0 - 0.75 and high < 6.5


def test_shipped_defaults_survive_a_motor_loss_that_the_old_ones_do_not():
    tool = default_gains_tradeoff
    gains = np.array([tool.OLD_DEFAULTS, [1.0, 0.2, 0.15]])
    # 4.5 s flights: the worst tilt comes 0.64 s after the loss at 2 s, the lowest altitude 1.86 s
    # after it (the same figures as the tool's 8 s)
    tilt, low = tool.motor_loss(gains, 0.3, flight_s=4.5)
    assert not np.isfinite(tilt[0]) or tilt[0] > 80.0        # the old defaults tip over
    assert tilt[1] < 25.0 and low[1] > 4.5                    # the shipped ones hold (14.8°)


def test_the_calibration_study_flies_the_default_sensors_in_its_last_row():
    """tools/sensor_calibration_study.py: its last row is the shipped sensor loop (the default
    SensorParams, the filter's default priors, 0.414° on paper-step seed 1 as quad-sitl), and the
    first increment's raw turn-on biases fly a worse attitude (docs/estimation.md)."""
    study = sensor_calibration_study
    label, sigmas, first_priors = study.ROWS[-1]
    assert not first_priors and study.sensor_params(sigmas) == study.SensorParams()
    calibrated = study.fly("paper-step", 1, study.sensor_params(sigmas))
    raw = study.fly("paper-step", 1, study.sensor_params(study.RAW))
    assert calibrated["attitude_rms_deg"] == pytest.approx(0.414, abs=5e-4)
    assert raw["attitude_rms_deg"] > 2.0 * calibrated["attitude_rms_deg"]
