"""MAVLink microservices a PX4 user's ground station relies on (issue 13): TIMESYNC, PING,
COMMAND_INT, home, RTL, ... answered as PX4 answers them, through real processes."""

from __future__ import annotations

from pymavlink import mavutil

from gcs_vehicle import Vehicle

MAV = mavutil.mavlink


def test_timesync_request_is_answered_with_our_time_and_its_ts1(procs, tmp_path):
    vehicle = Vehicle(procs, tmp_path / "v")
    att = vehicle.recv("ATTITUDE", 5)
    vehicle.gcs.mav.timesync_send(0, 123456789)
    reply = vehicle.recv("TIMESYNC", 5)
    assert reply is not None and reply.ts1 == 123456789
    after = vehicle.recv("ATTITUDE", 5)
    # tc1: the vehicle's clock (simulated time since boot, the clock of time_boot_ms) in ns
    assert att.time_boot_ms * 1_000_000 - 100_000_000 <= reply.tc1
    assert reply.tc1 <= after.time_boot_ms * 1_000_000 + 100_000_000
    # a TIMESYNC with tc1 set is somebody's answer, not a request: not answered
    vehicle.gcs.mav.timesync_send(42, 7)
    assert vehicle.recv("TIMESYNC", 1.0) is None


def test_ping_request_is_echoed_to_the_sender(procs, tmp_path):
    vehicle = Vehicle(procs, tmp_path / "v")
    vehicle.gcs.mav.ping_send(1_700_000_000_000_000, 77, 0, 0)
    reply = vehicle.recv("PING", 5)
    assert reply is not None
    assert (reply.time_usec, reply.seq) == (1_700_000_000_000_000, 77)
    assert (reply.target_system, reply.target_component) == (255, 190)      # the sender
    assert reply.get_srcSystem() == 1
    # a PING addressed to a system is a reply to that system's ping: not answered
    vehicle.gcs.mav.ping_send(5, 78, 1, 1)
    assert vehicle.recv("PING", 1.0) is None
