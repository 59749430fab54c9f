"""simlink.contract.poller: the busy-poll primitive of both lockstep processes, on both backends."""

from __future__ import annotations

import select
import time

import pytest

from autopilot.testing.procs import loopback_udp_pair
from simlink.contract import poller
from simlink.contract.poller import Poller


@pytest.fixture(params=["epoll", "poll"])
def backend(request, monkeypatch):
    if request.param == "poll":
        monkeypatch.delattr(select, "epoll", raising=False)    # as on macOS
    elif not hasattr(select, "epoll"):
        pytest.skip("no epoll on this OS")
    return request.param


@pytest.fixture
def pair():
    a, b = loopback_udp_pair()
    yield a, b
    a.close()
    b.close()


def test_ready_and_spin_report_readable_sockets(backend, pair):
    a, b = pair
    r = Poller([a, b])
    try:
        assert r.ready(0.0) == []
        t0 = time.perf_counter()
        assert r.spin(t0 + 0.01) == []                  # nothing: gives up at the deadline
        assert time.perf_counter() - t0 >= 0.01
        b.sendto(b"x", a.getsockname())
        assert r.spin(time.perf_counter() + 1.0) == [a.fileno()]
        assert r.ready(0.0) == [a.fileno()]             # level-triggered until read
        a.recvfrom(16)
        assert r.ready(0.0) == []
        t0 = time.perf_counter()
        assert r.ready(0.05) == []                      # blocks up to the timeout
        assert time.perf_counter() - t0 >= 0.04
        a.sendto(b"y", b.getsockname())
        assert r.ready(1.0) == [b.fileno()]
    finally:
        r.close()


def test_poll_backend_is_used_without_epoll(monkeypatch, pair):
    monkeypatch.delattr(select, "epoll", raising=False)
    r = poller.Poller([pair[0]])
    try:
        assert isinstance(r._poller, type(select.poll()))
    finally:
        r.close()
