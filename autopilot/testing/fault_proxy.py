"""A fault-injecting UDP proxy for the sim link (tests only, loopback only).

autopilot  <-->  front socket [proxy] back socket  <-->  simulator

Faults are deterministic, so a failing test reproduces: every n-th datagram per direction
(``drop_every``, ``duplicate_every``), or random with a seeded generator per direction
(``loss``, ``duplicate``, ``reorder``, ``delay`` probabilities). A reordered datagram is held
back and sent right after the next datagram of its direction (or after ``REORDER_HOLD_S`` if
none comes); a delayed one is sent after a uniform random delay in ``delay_s``, so later
datagrams overtake it. Which datagrams are hit is a function of the seed and the datagram's
index only; when a held or delayed one leaves depends on the wall clock.
"""

from __future__ import annotations

import heapq
import itertools
import random
import select
import socket
import threading
import time
from dataclasses import dataclass, field

from simlink.contract.counters import Counters

REORDER_HOLD_S = 0.2


@dataclass
class FaultPlan:
    drop_every: int = 0        # drop datagram k when k % drop_every == drop_every - 1
    duplicate_every: int = 0   # send datagram k twice when k % duplicate_every == 0 (k > 0)
    loss: float = 0.0          # probability a datagram is dropped
    duplicate: float = 0.0     # probability a datagram is sent twice
    reorder: float = 0.0       # probability a datagram swaps places with the next one
    delay: float = 0.0         # probability a datagram is delayed by uniform(*delay_s)
    delay_s: tuple[float, float] = (0.0, 0.0)
    seed: int = 0


class DirectionStats(Counters):
    __slots__ = ("seen", "dropped", "duplicated", "reordered", "delayed")


@dataclass
class ProxyStats:
    to_sim: DirectionStats = field(default_factory=DirectionStats)
    to_autopilot: DirectionStats = field(default_factory=DirectionStats)


class UdpFaultProxy:
    def __init__(self, sim_address: tuple[str, int], to_sim: FaultPlan, to_autopilot: FaultPlan):
        self.sim_address = sim_address
        self.plans = {"to_sim": to_sim, "to_autopilot": to_autopilot}
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.stats = ProxyStats()
        self._rng = {"to_sim": random.Random(to_sim.seed * 2 + 1),
                     "to_autopilot": random.Random(to_autopilot.seed * 2 + 2)}
        self._later: list = []          # heap of (due, tie, data, sock, dest, direction)
        self._held: dict[str, tuple] = {}
        self._tie = itertools.count()
        self._autopilot: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(2.0)
        self.front.close()
        self.back.close()

    @staticmethod
    def _send(sock: socket.socket, data: bytes, dest) -> None:
        try:
            sock.sendto(data, dest)
        except OSError:
            pass       # the peer is gone (a killed process): UDP, that datagram is lost

    def _forward(self, data: bytes, sock: socket.socket, dest, plan: FaultPlan,
                 stats: DirectionStats, direction: str) -> None:
        k = stats.seen
        stats.seen += 1
        # one draw per fault and datagram, always in this order: the faults that hit datagram
        # k depend on the seed and k only
        rng = self._rng[direction]
        lose, dup, swap, late = (rng.random() for _ in range(4))
        lateness = rng.uniform(*plan.delay_s)
        if (plan.drop_every and k % plan.drop_every == plan.drop_every - 1) or lose < plan.loss:
            stats.dropped += 1
            return
        copies = 2 if ((plan.duplicate_every and k > 0 and k % plan.duplicate_every == 0)
                       or dup < plan.duplicate) else 1
        stats.duplicated += copies - 1
        if late < plan.delay:
            stats.delayed += 1
            for _ in range(copies):
                heapq.heappush(self._later, (time.monotonic() + lateness, next(self._tie), data,
                                             sock, dest, direction))
            return
        held = self._held.pop(direction, None)
        if swap < plan.reorder and held is None:
            stats.reordered += 1
            self._held[direction] = (time.monotonic() + REORDER_HOLD_S, data, sock, dest, copies)
            return
        for _ in range(copies):
            self._send(sock, data, dest)
        if held is not None:                 # the one held back goes right after this one
            for _ in range(held[4]):
                self._send(held[2], held[1], held[3])

    def _release_due(self) -> float:
        """Send what is due; returns the seconds until the next one is."""
        now = time.monotonic()
        while self._later and self._later[0][0] <= now:
            _, _, data, sock, dest, _ = heapq.heappop(self._later)
            self._send(sock, data, dest)
        for direction, (due, data, sock, dest, copies) in list(self._held.items()):
            if due <= now:
                del self._held[direction]
                for _ in range(copies):
                    self._send(sock, data, dest)
        dues = [entry[0] for entry in self._held.values()]
        if self._later:
            dues.append(self._later[0][0])
        return max(0.0, min(dues) - now) if dues else 0.05

    def _run(self) -> None:
        while not self._stop.is_set():
            timeout = min(self._release_due(), 0.05)
            ready, _, _ = select.select([self.front, self.back], [], [], timeout)
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self.front:
                    self._autopilot = addr
                    self._forward(data, self.back, self.sim_address, self.plans["to_sim"],
                                  self.stats.to_sim, "to_sim")
                elif self._autopilot is not None:
                    self._forward(data, self.front, self._autopilot, self.plans["to_autopilot"],
                                  self.stats.to_autopilot, "to_autopilot")


def fly_through_proxy(procs, out, to_sim: FaultPlan, to_ap: FaultPlan, duration_s: float,
                      seed: int, resend_timeout_s: float | None = None):
    """quad-sim + quad-autopilot (paper-step) with this proxy between them; both results."""
    import json
    import subprocess
    import sys

    from autopilot.testing.procs import read_ready_port, wait_exit

    out.mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, "-m", "simlink.server", "--scenario", "paper-step", "--port", "0",
            "--duration", str(duration_s), "--seed", str(seed), "--out", str(out)]
    if resend_timeout_s is not None:
        argv += ["--resend-timeout", str(resend_timeout_s)]
    sim = procs.start(argv, out / "sim.log", stdout=subprocess.PIPE)
    port = read_ready_port(sim)
    with UdpFaultProxy(("127.0.0.1", port), to_sim, to_ap) as proxy:
        ap = procs.start([sys.executable, "-m", "autopilot.main", "--scenario", "paper-step",
                          "--sim-port", str(proxy.port), "--gcs-port", "0", "--api-port", "0",
                          "--out", str(out)], out / "ap.log")
        assert wait_exit(sim, 60) == 0
        ap.terminate()
        assert wait_exit(ap, 10) == 0
    sim_result = json.loads((out / "sim_result.json").read_text())
    ap_result = json.loads((out / "autopilot_result.json").read_text())
    return sim_result, ap_result, proxy.stats
