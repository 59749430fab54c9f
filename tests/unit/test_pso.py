"""Tests for autopilot.tuning.pso (constriction PSO, gain tuner) and the quad-tune CLI."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autopilot.tuning import pso
from params.names import GAIN_PARAMS
from params.schema import ParamSchema
from params.store import ParamStore, load_file
from simlink.contract.scenario import load_scenario

SCHEMA = ParamSchema.load()


def sphere(x, iteration, seed):
    return np.sum(x * x, axis=-1)


def rosenbrock(x, iteration, seed):
    return np.sum(100.0 * (x[..., 1:] - x[..., :-1] ** 2) ** 2 + (1.0 - x[..., :-1]) ** 2,
                  axis=-1)


def test_constriction_constants():
    # Clerc & Kennedy (2002): χ = 2 / |2 − φ − sqrt(φ² − 4φ)| with φ = c1 + c2 = 4.1
    phi = pso.C1 + pso.C2
    assert (pso.C1, pso.C2) == (2.05, 2.05)
    assert pso.CHI == 0.7298
    assert 2.0 / abs(2.0 - phi - math.sqrt(phi * phi - 4.0 * phi)) == pytest.approx(pso.CHI,
                                                                                     abs=1e-4)
    config = pso.PsoConfig()
    assert (config.chi, config.c1, config.c2, config.swarm_size, config.iterations) == (
        0.7298, 2.05, 2.05, 30, 50)


def test_sphere_in_3d_converges():
    result = pso.minimize(sphere, [-5.0] * 3, [5.0] * 3, pso.PsoConfig(swarm_size=20,
                                                                       iterations=100, seed=3))
    assert result.best_cost[0] < 1e-6
    assert np.all(np.abs(result.best_position[0]) < 1e-3)
    assert np.all(np.diff(result.history[:, 0]) <= 0.0)      # gbest never gets worse
    assert result.evaluations == 2000


def test_rosenbrock_in_3d_converges():
    # the curved valley is slow for a gbest swarm: 600 iterations reach ~1e-4 (seeds 0-3)
    result = pso.minimize(rosenbrock, [-2.0] * 3, [2.0] * 3,
                          pso.PsoConfig(swarm_size=30, iterations=600, seed=1))
    assert result.best_cost[0] < 1e-3
    np.testing.assert_allclose(result.best_position[0], [1.0, 1.0, 1.0], atol=0.05)


def test_swarms_are_independent_and_seeded():
    # three swarms, three shifted spheres: each finds its own centre
    centres = np.array([[1.0, -2.0, 0.5], [-3.0, 0.0, 2.0], [0.0, 0.0, 0.0]])

    def shifted(x, iteration, seed):
        return np.sum((x - centres[:, None, :]) ** 2, axis=-1)

    config = pso.PsoConfig(swarm_size=15, iterations=80, seed=7)
    first = pso.minimize(shifted, [-5.0] * 3, [5.0] * 3, config, swarms=3)
    np.testing.assert_allclose(first.best_position, centres, atol=1e-2)
    again = pso.minimize(shifted, [-5.0] * 3, [5.0] * 3, config, swarms=3)
    assert np.array_equal(first.best_position, again.best_position)
    assert np.array_equal(first.history, again.history)
    other = pso.minimize(shifted, [-5.0] * 3, [5.0] * 3,
                         pso.PsoConfig(swarm_size=15, iterations=80, seed=8), swarms=3)
    assert not np.array_equal(first.best_position, other.best_position)
    # the per-iteration noise seeds depend on the seed only
    assert np.array_equal(first.iteration_seeds, pso.iteration_seeds(7, 80))
    assert len(set(first.iteration_seeds.tolist())) == 80


def test_bounds_respected_and_clip_and_stop():
    lower, upper = np.array([-1.0, 0.0, 2.0]), np.array([1.0, 0.5, 3.0])
    seen = []

    def far_away(x, iteration, seed):          # optimum outside the box, at +10
        seen.append(x.copy())
        return np.sum((x - 10.0) ** 2, axis=-1)

    result = pso.minimize(far_away, lower, upper, pso.PsoConfig(swarm_size=8, iterations=30,
                                                                seed=2))
    positions = np.concatenate(seen, axis=1)[0]
    assert np.all(positions >= lower) and np.all(positions <= upper)
    assert np.array_equal(result.best_position[0], upper)    # pinned on the bound
    steps = np.abs(np.diff(np.stack(seen)[:, 0], axis=0))    # |x_{t+1} − x_t| <= v_max
    assert np.all(steps <= 0.5 * (upper - lower) + 1e-12)


def test_initial_particle_nan_costs_and_bad_shapes():
    calls = []

    def objective(x, iteration, seed):
        calls.append((iteration, seed, x[0, 0].copy()))
        cost = np.sum(x * x, axis=-1)
        cost[:, 1] = np.nan                     # NaN reads as +inf, never as a best
        return cost

    result = pso.minimize(objective, [-1.0] * 2, [1.0] * 2,
                          pso.PsoConfig(swarm_size=4, iterations=3, seed=1), initial=[0.0, 0.0])
    assert np.array_equal(calls[0][2], [0.0, 0.0])          # particle 0 starts at `initial`
    assert result.best_cost[0] == 0.0 and np.isfinite(result.history).all()
    assert [c[0] for c in calls] == [0, 1, 2]
    with pytest.raises(ValueError, match="shape"):
        pso.minimize(lambda x, i, s: np.zeros(3), [0.0], [1.0], pso.PsoConfig(iterations=1))
    with pytest.raises(ValueError, match="lower < upper"):
        pso.minimize(sphere, [1.0], [1.0])


def test_gain_bounds_default_to_a_tenth_of_the_default_up_to_the_declared_max():
    bounds = pso.gain_bounds(SCHEMA)
    for axis, names in GAIN_PARAMS.items():
        low, high = bounds[axis]
        for j, name in enumerate(names):
            d = SCHEMA[name]
            assert low[j] == max(d.min, d.default / 10.0) > 0.0
            assert high[j] == d.max          # the margin-derived bound (params/README.md)
    assert bounds["roll"][0][0] == pytest.approx(0.1)        # ATT_ROLL_KP 1.0, max 5.0
    assert bounds["roll"][1][0] == pytest.approx(5.0)
    custom = pso.gain_bounds(SCHEMA, {"ALT_KP": (1.0, 8.0)}, axes=("altitude",))
    assert list(custom) == ["altitude"] and custom["altitude"][0][0] == 1.0
    for bad in ({"ALT_KP": (0.0, 8.0)}, {"ALT_KP": (1.0, 99.0)}, {"ATT_TILT_MAX": (1.0, 2.0)}):
        with pytest.raises(ValueError):
            pso.gain_bounds(SCHEMA, bad)


def test_tune_gains_refuses_an_axis_the_scenario_does_not_step():
    hover = load_scenario("smesc-tune")          # holds 0 deg roll: no roll step to score
    with pytest.raises(ValueError, match="no step"):
        pso.tune_gains(hover, ParamStore(SCHEMA).values(), pso.gain_bounds(SCHEMA, axes=("roll",)))


def quad_tune_command() -> list[str]:
    exe = shutil.which("quad-tune")
    return [exe] if exe else [sys.executable, "-m", "autopilot.tuning.cli"]


def test_cli_small_run_writes_a_loadable_params_file(tmp_path: Path):
    out = tmp_path / "tuned.params"
    doc_path = tmp_path / "tuned.json"
    proc = subprocess.run(
        quad_tune_command() + ["pso", "--scenario", "paper-step", "--swarm", "6", "--iters", "3",
                               "--seed", "4", "--duration", "1.5", "--out", str(out),
                               "--json", str(doc_path)],
        capture_output=True, text=True, timeout=120, cwd=tmp_path, check=False,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    assert proc.returncode == 0, proc.stderr
    assert "3/3" in proc.stderr                                # the progress bar ran
    assert "| roll |" in proc.stdout and "wrote" in proc.stdout
    store = ParamStore(SCHEMA)
    report = load_file(store, out)                             # what quad-autopilot --params does
    assert report.ok
    defaults = ParamStore(SCHEMA)
    bounds = pso.gain_bounds(SCHEMA)
    doc = json.loads(doc_path.read_text())
    changed = 0
    for axis, names in GAIN_PARAMS.items():
        low, high = bounds[axis]
        for j, name in enumerate(names):
            value = store.get(name)
            assert low[j] <= value <= high[j], name
            assert doc["axes"][axis]["params"][name] == value
            changed += value != defaults.get(name)
        assert math.isfinite(doc["axes"][axis]["best_ise"])
    assert changed >= 6                   # the search moved most gains off their defaults
    non_gains = set(SCHEMA.names()) - {n for names in GAIN_PARAMS.values() for n in names}
    assert all(store.get(name) == defaults.get(name) for name in non_gains)


def test_cli_reports_bad_input_with_exit_codes(tmp_path: Path):
    bounds = tmp_path / "bounds.yaml"
    bounds.write_text("ATT_ROLL_KP: [0.0, 1.0]\n")             # log space needs low > 0
    run = [*quad_tune_command(), "pso", "--swarm", "2", "--iters", "1", "--duration", "0.5",
           "--out", str(tmp_path / "x.params")]
    bad_bounds = subprocess.run(run + ["--bounds-from", str(bounds)], capture_output=True,
                                text=True, timeout=60, check=False)
    assert bad_bounds.returncode == 1 and "ATT_ROLL_KP" in bad_bounds.stderr
    bad_axis = subprocess.run(run + ["--axes", "roll,heave"], capture_output=True, text=True,
                              timeout=60, check=False)
    assert bad_axis.returncode == 1 and "heave" in bad_axis.stderr
    usage = subprocess.run(run + ["--swarm", "1"], capture_output=True, text=True, timeout=60,
                           check=False)
    assert usage.returncode == 2
    assert not (tmp_path / "x.params").exists()
