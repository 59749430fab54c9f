"""One UDP MAVLink socket with its peers, as a PX4 mavlink instance: it binds a local port,
streams to a default remote port, answers every peer that sends to it, and parses each
datagram on its own (a partial frame from one peer cannot swallow another's).
"""

from __future__ import annotations

import socket
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink import signing
from simlink.contract.counters import Counters

PEER_TIMEOUT_S = 5.0        # a peer silent this long (5 missed 1 Hz heartbeats) is dropped


MAX_DATAGRAMS_PER_POLL = 64   # a flood on one link cannot starve the sim link (lockstep)


@dataclass
class Peer:
    address: tuple[str, int]
    last_seen_wall: float


class EndpointCounters(Counters):
    """``bad_datagrams``: datagrams holding no valid MAVLink message (dropped);
    ``failed_messages``: valid messages whose handler raised (dropped, reported)."""

    __slots__ = ("received", "sent", "bad_datagrams", "rejected_signature", "failed_messages")


class MavlinkEndpoint:
    """One UDP MAVLink socket with its peers (every address that sent to us)."""

    def __init__(self, name: str, bind: tuple[str, int], remote: tuple[str, int] | None,
                 system_id: int, component_id: int = 1, tlog=None,
                 signing_key: bytes | None = None, link_id: int = 0):
        self.name = name
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self.remote = remote
        self.peers: dict[tuple[str, int], Peer] = {}
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.link_id = link_id
        signing.configure(self.mav, signing_key, link_id)
        self.counters = EndpointCounters()
        self.tlog = tlog

    @property
    def signing_counters(self) -> signing.SigningCounters:
        return self.mav.signing_counters

    @property
    def signed(self) -> bool:
        return self.mav.signing.secret_key is not None

    def close(self) -> None:
        self.sock.close()

    def destinations(self) -> list[tuple[str, int]]:
        dests = list(self.peers)
        if self.remote is not None and self.remote not in self.peers:
            dests.append(self.remote)
        return dests

    def send(self, msg, address: tuple[str, int] | None = None) -> None:
        """Encode once (the sequence number advances per message, as pymavlink's
        ``MAVLink.send`` does) and send to ``address``, or to every peer and the remote."""
        mav = self.mav
        data = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        for dest in ([address] if address is not None else self.destinations()):
            try:
                self.sock.sendto(data, dest)
                self.counters.sent += 1
            except OSError:
                pass    # nobody listening on the default port: UDP, that is fine
        if self.tlog is not None:
            self.tlog.write(data)

    def receive(self, now_wall: float) -> list[tuple[object, tuple[str, int]]]:
        """Messages of up to MAX_DATAGRAMS_PER_POLL queued datagrams, with their sources."""
        out = []
        mav = self.mav
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            # every datagram is parsed on its own: a partial frame left by one peer's datagram
            # must not swallow the start of the next datagram (maybe another peer's)
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = mavlink.HEADER_LEN_V1 + 2
            try:
                msgs = mav.parse_buffer(data) or []
            except Exception:    # a malformed datagram never reaches the vehicle logic
                msgs = []
            good = [m for m in msgs if m.get_type() != "BAD_DATA"]
            if not good:
                self.counters.bad_datagrams += 1
                continue
            peer = self.peers.get(addr)
            if peer is None:
                self.peers[addr] = Peer(addr, now_wall)
            else:
                peer.last_seen_wall = now_wall
            if self.tlog is not None:
                for m in good:
                    self.tlog.write(m.get_msgbuf())
            self.counters.received += len(good)
            out.extend((m, addr) for m in good)
        for addr in [a for a, p in self.peers.items() if now_wall - p.last_seen_wall > PEER_TIMEOUT_S]:
            del self.peers[addr]
        return out
