"""The Monte Carlo tool's building blocks: seeded plant changes and one flown run."""

from __future__ import annotations

import sys
from pathlib import Path

import autopilot.experiments.monte_carlo as monte_carlo


def test_plant_change_is_seeded_and_in_range():
    assert monte_carlo.plant_change(5, 3.0) == monte_carlo.plant_change(5, 3.0)
    for seed in range(50):
        change, label = monte_carlo.plant_change(seed, 3.0)
        assert change.t_s == 3.0
        assert 1.0 <= change.mass_scale <= 1.5
        assert all(0.7 <= e <= 1.0 for e in change.motor_efficiency)
        assert label


def test_one_adversarial_run_keeps_gains_in_bounds():
    result = monte_carlo.fly_one((1001, 10.0, True, True))
    assert result["gains_in_bounds"]
    assert result["smesc"] and isinstance(result["violation"], bool)


def test_small_campaign_reports_violation_rates_side_by_side():
    """The CI-sized campaign: the tool runs end to end and prints both rates (2 runs of 8 s: the
    plant change at 4 s, and SMESC's attitude windows adapting before and after it)."""
    import subprocess

    done = subprocess.run([sys.executable, "-m", "tools.monte_carlo", "--runs", "2", "--duration", "8",
                           "--workers", "1"], capture_output=True, text=True, timeout=300,
                          cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 0, done.stderr
    assert "SMESC off: envelope violations" in done.stdout
    row = [line for line in done.stdout.splitlines() if line.startswith("| 2 × 8 s")]
    assert row and "| all |" in row[0]          # adapted gains stayed within bounds


def test_envelope_top_follows_the_altitude_excitation():
    from params.schema import ParamSchema
    from params.store import ParamStore
    store = ParamStore(ParamSchema.load())
    assert monte_carlo.excitation_above_hover(store) == 4.0        # the shipped 4 m climbs
    store.set("SMESC_ALT_SHAPE", 0)
    store.set("SMESC_EXC_ALT", 1.5)
    assert monte_carlo.excitation_above_hover(store) == 0.75       # ±A/2 steps
    store.set("SMESC_AXES", 7)                                     # altitude not tuned
    assert monte_carlo.excitation_above_hover(store) == 0.0
