"""Lost and duplicated sim-link datagrams neither deadlock nor double-step (SPEC §3)."""

from __future__ import annotations

import json
import subprocess
import sys

from procs import read_ready_port, wait_exit
from udp_fault_proxy import FaultPlan, UdpFaultProxy


def fly(procs, tmp_path, name, to_sim: FaultPlan | None, to_ap: FaultPlan | None,
        duration_s: float = 2.0):
    out = tmp_path / name
    out.mkdir()
    sim = procs.start([sys.executable, "-m", "simlink.server", "--port", "0", "--duration",
                       str(duration_s), "--seed", "3", "--out", str(out)],
                      out / "sim.log", stdout=subprocess.PIPE)
    port = read_ready_port(sim)
    proxy = UdpFaultProxy(("127.0.0.1", port), to_sim or FaultPlan(), to_ap or FaultPlan())
    with proxy:
        ap = procs.start([sys.executable, "-m", "autopilot.main", "--scenario", "paper-step",
                          "--sim-port", str(proxy.port), "--gcs-port", "0", "--api-port", "0",
                          "--out", str(out)], out / "ap.log")
        assert wait_exit(sim, 60) == 0
        ap.terminate()
        assert wait_exit(ap, 10) == 0
    sim_result = json.loads((out / "sim_result.json").read_text())
    ap_result = json.loads((out / "autopilot_result.json").read_text())
    return sim_result, ap_result, proxy.stats


def test_drops_and_duplicates_change_nothing(procs, tmp_path):
    clean, clean_ap, _ = fly(procs, tmp_path, "clean", None, None)
    assert clean["steps"] == 2000 and clean["link"]["resends"] == 0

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
