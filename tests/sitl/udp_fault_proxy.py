"""A fault-injecting UDP proxy for the sim link (tests only, loopback only).

autopilot  <-->  front socket [proxy] back socket  <-->  simulator

Faults are deterministic (every n-th datagram per direction), so a failing test reproduces.
"""

from __future__ import annotations

import select
import socket
import threading
from dataclasses import dataclass, field


@dataclass
class FaultPlan:
    drop_every: int = 0        # drop datagram k when k % drop_every == drop_every - 1
    duplicate_every: int = 0   # send datagram k twice when k % duplicate_every == 0 (k > 0)


@dataclass
class DirectionStats:
    seen: int = 0
    dropped: int = 0
    duplicated: int = 0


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

    def _forward(self, data: bytes, sock: socket.socket, dest, plan: FaultPlan,
                 stats: DirectionStats) -> None:
        k = stats.seen
        stats.seen += 1
        if plan.drop_every and k % plan.drop_every == plan.drop_every - 1:
            stats.dropped += 1
            return
        sock.sendto(data, dest)
        if plan.duplicate_every and k > 0 and k % plan.duplicate_every == 0:
            stats.duplicated += 1
            sock.sendto(data, dest)

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self.front:
                    self._autopilot = addr
                    self._forward(data, self.back, self.sim_address, self.plans["to_sim"],
                                  self.stats.to_sim)
                elif self._autopilot is not None:
                    self._forward(data, self.front, self._autopilot, self.plans["to_autopilot"],
                                  self.stats.to_autopilot)
