"""PSO and Monte Carlo campaigns on a local Dask cluster started by the test give exactly the
results of the local executor for the same seeds (docs/performance.md)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from autopilot.experiments import monte_carlo
from autopilot.tuning import batch_eval
from autopilot.tuning.executors import ExecutorError, open_executor, parse_spec
from autopilot.tuning.pso import PsoConfig, gain_bounds, tune_gains
from params.schema import ParamSchema
from params.store import ParamStore
from simlink.contract.scenario import load_scenario

distributed = pytest.importorskip("distributed", reason="dask.distributed not installed "
                                  '(pip install -e ".[dask]")')


@pytest.fixture(scope="module")
def dask_address():
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address=None,
                                       scheduler_port=0)
    try:
        yield "dask://" + cluster.scheduler_address.replace("tcp://", "")
    finally:
        cluster.close()


def test_specs_are_validated():
    assert parse_spec(None) == parse_spec("local") == "local"
    with pytest.raises(ExecutorError):
        parse_spec("ray://somewhere")
    with pytest.raises(ExecutorError):
        parse_spec("dask://no-port")


def test_batch_on_dask_equals_local(dask_address):
    scenario = replace(load_scenario("paper-step"), duration_s=1.0)
    seeds = batch_eval.independent_seeds(3, 8)
    gains = {"roll": np.linspace(0.1, 0.5, 8)[:, None] * np.array([1.0, 0.2, 0.2])}
    with open_executor("local", 2) as pool:
        local = batch_eval.evaluate(scenario, gains, seeds=seeds, workers=2, executor=pool)
    with open_executor(dask_address) as client:
        remote = batch_eval.evaluate(scenario, gains, seeds=seeds, workers=2, executor=client)
    for axis in ("roll", "pitch", "yaw", "altitude"):
        assert np.array_equal(local.ise[axis], remote.ise[axis]), axis


def test_small_pso_campaign_on_dask_equals_local(dask_address):
    scenario = replace(load_scenario("paper-step"), duration_s=1.0)
    store = ParamStore(ParamSchema.load())
    bounds = gain_bounds(store.schema, None, ("roll", "altitude"))
    config = PsoConfig(swarm_size=4, iterations=2, seed=5)
    with open_executor("local", 2) as pool:
        local = tune_gains(scenario, store.values(), bounds, config, ("roll", "altitude"), 2,
                           executor=pool)
    with open_executor(dask_address) as client:
        remote = tune_gains(scenario, store.values(), bounds, config, ("roll", "altitude"), 2,
                            executor=client)
    for axis in ("roll", "altitude"):
        assert np.array_equal(local.gains[axis], remote.gains[axis])
        assert local.best_ise[axis] == remote.best_ise[axis]


def test_monte_carlo_tool_runs_on_dask(dask_address, capsys):
    # the tool's main in this process (its `python -m tools.monte_carlo` entry runs in
    # test_monte_carlo_tool.py): the runs fly in the local pool's or the cluster's processes
    outputs = []
    for executor in ("local", dask_address):
        assert monte_carlo.main(["--runs", "2", "--duration", "6", "--executor", executor]) == 0
        stdout = capsys.readouterr().out
        outputs.append([line for line in stdout.splitlines() if line.startswith("| 2 ×")][0])
    strip_wall = [row.rsplit("|", 2)[0] for row in outputs]     # the wall time differs
    assert strip_wall[0] == strip_wall[1]
