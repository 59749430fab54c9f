"""tools/bench.py runs end to end in its smoke mode (benchmarks are not timed tests: the
figures are only printed; this checks the tool works and reports every row)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.heavy
def test_bench_quick_json_has_every_row():
    done = subprocess.run([sys.executable, "-m", "tools.bench", "--quick", "--json"], capture_output=True,
                          text=True, timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = json.loads(done.stdout)
    names = " ".join(r["benchmark"] for r in rows)
    for expected in ("lockstep SITL", "on the sensors", "sensor estimator", "codec", "batch", "PSO",
                     "param list", "PARAM_SET", "RSS"):
        assert expected in names
    assert all(r["figure"] not in (None, "") for r in rows)
