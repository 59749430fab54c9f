"""Who may take quad-sim's lockstep over (simlink/server.py, step 5): a restarted autopilot of
this vehicle (its system id, component 1) once the peer is silent; never a ground station or a
stranger, however long the peer has been silent (the fuzz campaign's spoofed HEARTBEATs come
from 255/190: a loaded machine once stalled the live autopilot past the silence and they took
the lockstep)."""

from __future__ import annotations

import socket
import sys
import time

from pymavlink.dialects.v20 import common as mavlink

from autopilot.testing.procs import read_ready_port
from simlink.server import PEER_SWITCH_SILENCE_S


def heartbeat(system_id: int, component_id: int) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    return mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0).pack(mav)


def udp(timeout_s: float) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(timeout_s)
    return sock


def test_only_the_vehicles_own_autopilot_takes_a_silent_lockstep_over(procs, tmp_path):
    sim = procs.start([sys.executable, "-m", "simlink.server", "--port", "0", "--duration", "5",
                       "--out", str(tmp_path / "run")], tmp_path / "sim.log",
                      stdout=__import__("subprocess").PIPE)
    port = read_ready_port(sim)
    first, stranger, restarted = udp(5.0), udp(0.05), udp(5.0)
    try:
        first.sendto(heartbeat(1, 1), ("127.0.0.1", port))
        first.recvfrom(65535)                              # the peer: step 0 is served to it
        first.close()                                      # ... and falls silent
        # past the silence (a wall-clock rule of the server, not simulated time)
        deadline = time.monotonic() + 2 * PEER_SWITCH_SILENCE_S
        while time.monotonic() < deadline:
            stranger.sendto(heartbeat(255, 190), ("127.0.0.1", port))   # a GCS's id
            stranger.sendto(heartbeat(1, 191), ("127.0.0.1", port))     # another component
            try:
                stranger.recvfrom(65535)
                raise AssertionError("a stranger's HEARTBEAT took the lockstep over")
            except TimeoutError:
                pass
        restarted.sendto(heartbeat(1, 1), ("127.0.0.1", port))
        data, _ = restarted.recvfrom(65535)
        kinds = [m.get_type() for m in mavlink.MAVLink(None).parse_buffer(data)]
        assert "HIL_SENSOR" in kinds                       # step 0 re-sent to the new peer
    finally:
        for sock in (stranger, restarted):
            sock.close()
    log = (tmp_path / "sim.log").read_text()
    assert log.count("autopilot now at") == 1, log
