"""Lost and duplicated sim-link datagrams neither deadlock nor double-step (docs/protocol.md)."""

from __future__ import annotations

from autopilot.testing.fault_proxy import FaultPlan, fly_through_proxy


def fly(procs, tmp_path, name, to_sim: FaultPlan | None, to_ap: FaultPlan | None,
        duration_s: float = 2.0):
    return fly_through_proxy(procs, tmp_path / name, to_sim or FaultPlan(), to_ap or FaultPlan(),
                             duration_s, seed=3)


def test_drops_and_duplicates_change_nothing(procs, tmp_path):
    clean, clean_ap, _ = fly(procs, tmp_path, "clean", None, None)
    assert clean["steps"] == 2000
    # a clean link loses nothing (a machine stall over the 50 ms timeout may re-send; its late
    # answer arrives as a stale reply)
    assert clean["link"]["resends"] == clean["link"]["stale_replies"] <= 3

    # lose 1 in 97 frames and 1 in 89 replies; duplicate 1 in 53 frames and 1 in 61 replies
    faulty, faulty_ap, stats = fly(procs, tmp_path, "faulty",
                                   FaultPlan(drop_every=89, duplicate_every=61),
                                   FaultPlan(drop_every=97, duplicate_every=53))
    assert stats.to_autopilot.dropped > 10 and stats.to_sim.dropped > 10
    assert stats.to_autopilot.duplicated > 10 and stats.to_sim.duplicated > 10
    # no deadlock: every step was flown, lost datagrams were re-sent
    assert faulty["steps"] == 2000
    assert faulty["link"]["resends"] >= stats.to_autopilot.dropped + stats.to_sim.dropped - 1
    # duplicates were recognised: the autopilot re-answered repeated frames without
    # stepping, the simulator ignored stale replies
    assert faulty_ap["repeated_frames_answered"] >= stats.to_autopilot.duplicated
    assert faulty["link"]["stale_replies"] > 0
    assert faulty_ap["steps"] == clean_ap["steps"]
    # and no step was integrated twice or skipped: the trajectory is bit-identical
    assert faulty["flight_sha256"] == clean["flight_sha256"]
