"""Random sim-link faults (docs/protocol.md): loss, duplication, reordering and delay are invisible.

paper-step (10 s, seed 1, default gains: what ``quad-sitl --tuner fixed`` flies) through the
fault proxy. Lockstep means the simulator never steps without the answer for the current step,
so faults can only cost wall time: the trajectory must be bit-identical to the fault-free run
and the steady state within the issue's bounds (SSE < 0.05 m altitude, < 0.01 rad per angle).

The fault-free reference is the same flight in-process (the SITL's code and bytes without
sockets: bit-identical to the two-process flight, tests/sitl/test_sitl_flight.py; that a clean
proxied link loses nothing and re-sends nothing is tests/sitl/test_lockstep_faults.py's claim),
so only the faulty flights pay for processes. The steady state needs the whole 10 s (the 5 m
climb: altitude SSE 0.40 m at 6 s, 0.029 m at 10 s); the faulty flights' SSE is the reference's,
their trajectories being bit-identical, and is checked on them too.

The faulty flights run the simulator with a 2 ms re-send timeout (``--resend-timeout``) so
the ~1100 re-sends of each cost about 2 s of waiting, not the 55 s they would at the default
50 ms (5.5 s at 5 ms: half of such a flight's wall time). At 2 ms a slow step of a loaded
machine is re-sent needlessly now and then, which is harmless: the autopilot answers a
repeated frame without stepping, and the simulator drops the stale reply.

Delay is the interesting fault: a datagram held longer than the re-send timeout arrives after
the simulator has re-sent it, been answered and moved on, so the autopilot sees a frame older
than its last step. That once read as a simulator restart (controllers reset, commander reset,
disarmed in flight); the sim-link client now drops such late frames while the link is live
(counted as ``late``) and treats a backwards time as a restart only after a stall.
"""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.sitl.inprocess import fly_in_process
from autopilot.testing.fault_proxy import FaultPlan, fly_through_proxy
from autopilot.tuning.report import axis_metrics
from params.schema import ParamSchema
from params.store import ParamStore
from simlink.contract.scenario import load_scenario

DURATION_S = 10.0
BOUNDS = {"altitude": 0.05, "roll": 0.01, "pitch": 0.01, "yaw": 0.01}


def fly(procs, tmp_path, name, to_sim: FaultPlan, to_ap: FaultPlan, resend_timeout_s=0.002):
    out = tmp_path / name
    sim_result, ap_result, stats = fly_through_proxy(procs, out, to_sim, to_ap, DURATION_S, seed=1,
                                                     resend_timeout_s=resend_timeout_s)
    with np.load(out / "trajectory.npz") as data:
        axes = axis_metrics(data["record"], load_scenario("paper-step"))
    print(f"\n{name}: proxy {stats}\n  sim link {sim_result['link']}\n  autopilot "
          f"{ap_result['sim_link']}, restarts {ap_result['restarts']}, repeated frames answered "
          f"{ap_result['repeated_frames_answered']}\n  SSE " +
          ", ".join(f"{axis} {axes[axis]['sse']:.3g}" for axis in BOUNDS) +
          f"\n  wall {sim_result['wall_time_s']:.1f} s, sha256 {sim_result['flight_sha256'][:16]}")
    return sim_result, ap_result, axes, stats


def check(result, ap_result, axes, clean_sha):
    assert result["steps"] == int(DURATION_S * 1000)
    for axis, bound in BOUNDS.items():
        assert axes[axis]["sse"] < bound, (axis, axes[axis])
    assert ap_result["restarts"] == 0
    assert result["flight_sha256"] == clean_sha


@pytest.mark.heavy
def test_random_faults_are_invisible_to_the_flight(procs, tmp_path):
    # the fault-free flight: paper-step, seed 1, the default params and sensors, as the
    # processes below fly it, in-process
    sim, _ = fly_in_process(load_scenario("paper-step", seed=1), ParamStore(ParamSchema.load()))
    clean_sha = sim.flight_sha256()
    clean_axes = axis_metrics(sim.record, load_scenario("paper-step"))
    assert len(sim.record) == int(DURATION_S * 1000)
    for axis, bound in BOUNDS.items():
        assert clean_axes[axis]["sse"] < bound, (axis, clean_axes[axis])

    # 5 % loss each way (seeded): ~1000 re-sends, the same flight
    lossy, lossy_ap, lossy_axes, stats = fly(procs, tmp_path, "loss5",
                                             FaultPlan(loss=0.05, seed=11),
                                             FaultPlan(loss=0.05, seed=12))
    assert stats.to_sim.dropped > 300 and stats.to_autopilot.dropped > 300
    assert lossy["link"]["resends"] >= stats.to_sim.dropped + stats.to_autopilot.dropped - 1
    check(lossy, lossy_ap, lossy_axes, clean_sha)

    # everything at once: loss, duplicates, reordering, and delays of up to 15x the re-send
    # timeout (late frames: older than the autopilot's last step when they arrive)
    plan = dict(loss=0.02, duplicate=0.03, reorder=0.03, delay=0.02, delay_s=(0.001, 0.03))
    mixed, mixed_ap, mixed_axes, stats = fly(procs, tmp_path, "mixed",
                                             FaultPlan(seed=21, **plan), FaultPlan(seed=22, **plan))
    for direction in (stats.to_sim, stats.to_autopilot):
        assert direction.dropped > 100 and direction.duplicated > 100
        assert direction.reordered > 100 and direction.delayed > 100
    assert mixed_ap["sim_link"]["late"] > 0           # delayed frames did arrive late
    assert mixed["link"]["stale_replies"] > 0         # and duplicated / delayed replies too
    check(mixed, mixed_ap, mixed_axes, clean_sha)
