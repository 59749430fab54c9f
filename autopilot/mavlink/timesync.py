"""TIMESYNC and PING: the vehicle's side of the time-synchronisation handshakes.
"""

from __future__ import annotations


class TimesyncService:
    """Mixed into :class:`autopilot.mavlink.gcs_link.GroundLinks`, whose state it uses."""

    def _timesync(self, endpoint, msg, addr) -> None:
        """TIMESYNC as PX4 answers it: a request (tc1 = 0) gets tc1 = our time in ns and its
        own ts1 back, so the peer can estimate the offset and round trip. Our time is the
        simulated time since boot, the clock of every time_boot_ms we send. (A reply with
        tc1 ≠ 0 would be the answer to a request of ours: we make none.)"""
        if msg.tc1 != 0:
            return
        now_ns = int(self.stack.last_time_us or 0) * 1000
        # tc1 = 0 would read as another request: before the first sim frame, say 1 ns
        endpoint.send(self.mav.timesync_encode(max(now_ns, 1), msg.ts1), addr)

    def _ping(self, endpoint, msg, addr) -> None:
        """PING as PX4 answers it: a request (target 0/0) is echoed with its time_usec and seq,
        addressed to the sender; a PING addressed to us answers one of ours (none)."""
        if msg.target_system != 0 or msg.target_component != 0:
            return
        endpoint.send(self.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                           msg.get_srcComponent()), addr)
