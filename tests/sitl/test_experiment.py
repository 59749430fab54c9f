"""`quad-experiment paper` produces every file it promises (a quick smoke run through the
real SITL: 2.5 s evaluation flights after 6-9 s tuning flights, one changed vehicle, a tiny PSO —
the figures are not the results, the plumbing is)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from autopilot.sitl.supervisor import kill_pid


@pytest.mark.heavy(30)
def test_quick_paper_experiment_writes_every_output(tmp_path):
    out = tmp_path / "exp"
    proc = subprocess.Popen([sys.executable, "-m", "autopilot.experiments.cli", "paper", "--quick",
                             "--swarm", "4", "--iters", "2", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=400)
    finally:
        kill_pid(proc.pid)
    assert proc.returncode == 0, stderr[-3000:]
    for name in ("table3.md", "table4.md", "robustness.md", "results.json", "fig5_cost.png",
                 "fig5_cost_eq20.png", "fig6_responses.png", "fig7_controls.png",
                 "fig8_smesc_vs_pso.png", "fig9_disturbance.png", "pso.params"):
        assert (out / name).is_file() and (out / name).stat().st_size > 100, name
    results = json.loads((out / "results.json").read_text())
    for key in ("default", "smesc", "pso", "smesc_eq20", "disturbance", "robustness"):
        assert key in results, key
    for flight in ("default", "smesc", "pso"):
        assert set(results[flight]) == {"roll", "pitch", "yaw", "altitude"}
        assert results[flight]["roll"]["ise"] > 0
    # --quick flies the first changed vehicle only (its default, PSO and re-tuned SMESC flights)
    assert list(results["robustness"]) == ["mass +30 %"]
    assert set(results["robustness"]["mass +30 %"]) == {"default", "pso", "smesc"}
    assert "| Roll φ | SMESC |" in (out / "table4.md").read_text()
    assert "Table 3" in stdout
