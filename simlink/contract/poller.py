"""Waiting for datagrams the way a lockstep peer needs: a cheap zero-timeout check to spin
on, and a blocking wait with a timeout. Shared by ``quad-sim`` and ``quad-autopilot``.

At full lockstep speed a step takes tens of microseconds, less than one sleep/wake-up of
``select()``; the processes then busy-poll for the peer's next datagram (``--busy-poll-ms``).
A failed non-blocking ``recvfrom`` costs about 1.4 µs here (it raises), ``select()`` with a
zero timeout about 0.9 µs, and ``epoll.poll(0)`` about 0.3 µs, so :meth:`Poller.spin` uses epoll where
the OS has it (Linux) and ``poll`` elsewhere. Either way this only reports readiness; the
caller still reads with a non-blocking ``recvfrom``.
"""

from __future__ import annotations

import select
import socket
import time


class Poller:
    """Poller of a fixed set of sockets, by file descriptor."""

    def __init__(self, socks: list[socket.socket]):
        fds = [s.fileno() for s in socks]
        if hasattr(select, "epoll"):
            self._poller = select.epoll()
            for fd in fds:
                self._poller.register(fd, select.EPOLLIN)
            self._poll = self._poller.poll          # timeout in seconds, -1 = forever
            self._scale = 1.0
        else:
            self._poller = select.poll()
            for fd in fds:
                self._poller.register(fd, select.POLLIN)
            self._poll = self._poller.poll          # timeout in milliseconds
            self._scale = 1000.0

    def ready(self, timeout_s: float = 0.0) -> list[int]:
        """File descriptors readable now, or within ``timeout_s`` (0: do not wait)."""
        if timeout_s > 0.0:
            events = self._poll(timeout_s * self._scale)
        else:
            events = self._poll(0)
        return [fd for fd, _ in events] if events else []

    def spin(self, until: float, _perf=time.perf_counter) -> list[int]:
        """Poll with a zero timeout until something is readable or ``perf_counter()``
        reaches ``until``; the readable descriptors (empty when the time ran out)."""
        poll = self._poll
        while True:
            events = poll(0)
            if events:
                return [fd for fd, _ in events]
            if _perf() >= until:
                return []

    def close(self) -> None:
        if hasattr(self._poller, "close"):
            self._poller.close()
