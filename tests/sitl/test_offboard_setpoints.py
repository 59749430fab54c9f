"""Offboard SET_POSITION_TARGET_LOCAL_NED as PX4 reads it (issue 13, unsafe bug 1): a velocity
set-point flies that velocity, not back to an old hold point; what the vehicle cannot fly is
refused once and never flown as something else."""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil

from autopilot.testing.live_vehicle import LiveVehicle

MAV = mavutil.mavlink
IGNORE_POSITION = 1 | 2 | 4
IGNORE_VELOCITY = 8 | 16 | 32
IGNORE_ACCELERATION = 64 | 128 | 256
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048
# what MAVSDK's offboard.set_velocity_ned sends: velocity and yaw used
VELOCITY_AND_YAW = IGNORE_POSITION | IGNORE_ACCELERATION | IGNORE_YAW_RATE
POSITION_AND_YAW = IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW_RATE


def airborne(vehicle: LiveVehicle) -> None:
    vehicle.take_off(timeout_s=30)


def send_target(vehicle: LiveVehicle, mask: int, position=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0),
                acceleration=(0.0, 0.0, 0.0), yaw: float = 0.0, yaw_rate: float = 0.0) -> None:
    vehicle.gcs.mav.set_position_target_local_ned_send(0, 1, 1, MAV.MAV_FRAME_LOCAL_NED, mask,
                                                       *position, *velocity, *acceleration,
                                                       yaw, yaw_rate)


def fly(vehicle: LiveVehicle, duration_s: float, send, timed: bool = False) -> list:
    """Keep streaming ``send()`` (``send(t_s)``, simulated seconds since the first sample, if
    ``timed``) while collecting LOCAL_POSITION_NED for ``duration_s`` of simulated time
    (time_boot_ms is the simulator's clock)."""
    samples = []
    start_ms = None
    elapsed_s = 0.0
    for _ in range(100_000):
        send(elapsed_s) if timed else send()
        msg = vehicle.recv("LOCAL_POSITION_NED", 0.05)
        if msg is None:
            continue
        start_ms = msg.time_boot_ms if start_ms is None else start_ms
        samples.append(msg)
        elapsed_s = (msg.time_boot_ms - start_ms) * 1e-3
        if elapsed_s >= duration_s:
            return samples
    raise AssertionError("no simulated time went by")


def enter_offboard(vehicle: LiveVehicle, send) -> None:
    send()
    ack = vehicle.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
    assert ack is not None and ack.result == MAV.MAV_RESULT_ACCEPTED
    for _ in range(200):
        send()
        if vehicle.recv("HEARTBEAT", 0.05, lambda m: (m.custom_mode >> 16) & 0xFF == 6):
            return
    raise AssertionError("never in OFFBOARD")


def slope(samples, attr: str) -> float:
    """Least-squares rate of change of ``attr`` over the samples, per simulated second."""
    ts = [m.time_boot_ms * 1e-3 for m in samples]
    ys = [getattr(m, attr) for m in samples]
    t_mean, y_mean = sum(ts) / len(ts), sum(ys) / len(ys)
    num = sum((t - t_mean) * (y - y_mean) for t, y in zip(ts, ys))
    return num / sum((t - t_mean) ** 2 for t in ts)


def test_velocity_setpoint_flies_east_at_1_m_s(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=3.0)
    airborne(vehicle)
    # first fly to (2, 0, -2.5) by position: the hold point (0, 0) is now an old one, which
    # a velocity stream must not fly back to
    def to_position():
        send_target(vehicle, POSITION_AND_YAW, position=(2.0, 0.0, -2.5))
    enter_offboard(vehicle, to_position)
    settled = fly(vehicle, 8.0, to_position)[-1]
    assert abs(settled.x - 2.0) < 0.3 and abs(settled.y) < 0.3, settled
    # velocity only, (0, +1, 0) m/s north/east/down, yaw 0 (MAVSDK's set_velocity_ned)
    samples = fly(vehicle, 9.0, lambda: send_target(vehicle, VELOCITY_AND_YAW,
                                                    velocity=(0.0, 1.0, 0.0)))
    start = samples[0]
    # after 3 s of acceleration (the position loop's carrot dynamics) the speed is 1 m/s
    steady = [m for m in samples if (m.time_boot_ms - start.time_boot_ms) * 1e-3 >= 3.0]
    assert len(steady) > 30
    east_speed = slope(steady, "y")
    assert abs(east_speed - 1.0) <= 0.1, east_speed
    assert all(abs(m.vy - 1.0) <= 0.2 for m in steady), [round(m.vy, 2) for m in steady]
    assert steady[-1].y - start.y > 6.0             # it went east, 1 m/s for ~9 s
    # north and altitude stay where they were
    assert max(abs(m.x - settled.x) for m in samples) < 0.3
    assert max(abs(m.z - settled.z) for m in samples) < 0.3
    assert abs(slope(steady, "x")) < 0.05 and abs(slope(steady, "z")) < 0.05
    # velocity zero: it stops (near where it is, not back at a hold point)
    stop = fly(vehicle, 5.0, lambda: send_target(vehicle, VELOCITY_AND_YAW))
    assert abs(stop[-1].vy) < 0.15
    assert stop[-1].y > steady[-1].y - 0.5


def test_climb_rate_setpoint_and_position_with_velocity_feed_forward(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=3.0)
    airborne(vehicle)
    hold = fly(vehicle, 5.0, lambda: None)[-1]        # let the take-off settle in hold
    # climb at 0.5 m/s (vz = -0.5 NED), horizontal velocity zero: straight up
    up = IGNORE_POSITION | IGNORE_ACCELERATION | IGNORE_YAW
    enter_offboard(vehicle, lambda: send_target(vehicle, up, velocity=(0.0, 0.0, -0.5)))
    samples = fly(vehicle, 5.0, lambda: send_target(vehicle, up, velocity=(0.0, 0.0, -0.5)))
    steady = [m for m in samples if m.time_boot_ms - samples[0].time_boot_ms >= 1500]
    climb = -slope(steady, "z")
    assert abs(climb - 0.5) <= 0.05, climb
    assert max(math.hypot(m.x - hold.x, m.y - hold.y) for m in samples) < 0.3
    # position + velocity (feed-forward) moving together along north at 0.5 m/s: tracked
    top = samples[-1]

    def moving(t_s: float) -> None:
        send_target(vehicle, IGNORE_ACCELERATION | IGNORE_YAW | IGNORE_YAW_RATE,
                    position=(hold.x + 0.5 * t_s, hold.y, top.z), velocity=(0.5, 0.0, 0.0))
    track = fly(vehicle, 6.0, moving, timed=True)
    late = [m for m in track if m.time_boot_ms - track[0].time_boot_ms >= 3000]
    assert abs(slope(late, "x") - 0.5) <= 0.05
    assert abs(late[-1].z - top.z) < 0.2


def test_yaw_rate_setpoint_turns_in_place(procs, tmp_path):
    """Position held, yaw ignored, yaw rate 0.4 rad/s: the heading turns at 0.4 rad/s."""
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=3.0)
    airborne(vehicle)
    hold = fly(vehicle, 3.0, lambda: None)[-1]
    turn = IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW

    def send() -> None:
        send_target(vehicle, turn, position=(hold.x, hold.y, hold.z), yaw_rate=0.4)
    enter_offboard(vehicle, send)
    headings, positions = [], []
    while len(headings) < 2 or headings[-1][0] - headings[0][0] < 6.0:
        send()
        msg = vehicle.recv(["ATTITUDE", "LOCAL_POSITION_NED"], 0.05)
        if msg is not None and msg.get_type() == "ATTITUDE":
            headings.append((msg.time_boot_ms * 1e-3, msg.yaw))
        elif msg is not None:
            positions.append(msg)
    unwrapped = [headings[0][1]]
    for (_, prev), (_, yaw) in zip(headings, headings[1:]):
        unwrapped.append(unwrapped[-1] + math.remainder(yaw - prev, 2 * math.pi))
    steady = [(t, y) for (t, _), y in zip(headings, unwrapped) if t - headings[0][0] >= 2.0]
    t_mean = sum(t for t, _ in steady) / len(steady)
    y_mean = sum(y for _, y in steady) / len(steady)
    rate = (sum((t - t_mean) * (y - y_mean) for t, y in steady)
            / sum((t - t_mean) ** 2 for t, _ in steady))
    assert abs(rate - 0.4) <= 0.04, rate
    assert max(math.hypot(m.x - hold.x, m.y - hold.y) for m in positions) < 0.3
    assert max(abs(m.z - hold.z) for m in positions) < 0.3


def test_unsupported_setpoints_are_refused_once_and_not_flown(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=3.0)
    airborne(vehicle)
    before = vehicle.recv("LOCAL_POSITION_NED", 5)
    refusals = {"acceleration": 0, "frame": 0}
    # 2 s of wall time at 20 Hz: acceleration set-points, then a body frame
    for i in range(80):
        if i < 40:
            send_target(vehicle, IGNORE_POSITION | IGNORE_VELOCITY | IGNORE_YAW | IGNORE_YAW_RATE,
                        acceleration=(0.0, 2.0, 0.0))
        else:
            vehicle.gcs.mav.set_position_target_local_ned_send(
                0, 1, 1, 200, VELOCITY_AND_YAW, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0)
        msg = vehicle.recv("STATUSTEXT", 0.05)
        if msg is not None and "SET_POSITION_TARGET_LOCAL_NED" in msg.text:
            refusals["acceleration" if "acceleration" in msg.text else "frame"] += 1
    for _ in range(10):
        msg = vehicle.recv("STATUSTEXT", 0.05)
        if msg is not None and "SET_POSITION_TARGET_LOCAL_NED" in msg.text:
            refusals["acceleration" if "acceleration" in msg.text else "frame"] += 1
    assert refusals == {"acceleration": 1, "frame": 1}
    # refused set-points are not set-points: offboard cannot be entered on them, the vehicle
    # holds where it was
    ack = vehicle.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
    assert ack.result == MAV.MAV_RESULT_TEMPORARILY_REJECTED
    after = vehicle.recv("LOCAL_POSITION_NED", 5)
    assert math.hypot(after.x - before.x, after.y - before.y) < 0.3


@pytest.mark.heavy(20)
def test_offset_body_and_global_frames_as_px4_reads_them(procs, tmp_path):
    from test_gcs_services import global_of
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=4.0)
    # an offset set-point is sent once (streamed, it would move the target every time, as in
    # PX4): allow 10 s between set-points
    vehicle.param_set("COM_OF_LOSS_T", 10.0)
    assert vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "COM_OF_LOSS_T") is not None
    airborne(vehicle)
    start = fly(vehicle, 2.0, lambda: None)[-1]
    # LOCAL_OFFSET_NED: 3 m north of where the vehicle is
    vehicle.gcs.mav.set_position_target_local_ned_send(
        0, 1, 1, MAV.MAV_FRAME_LOCAL_OFFSET_NED, POSITION_AND_YAW, 3.0, 0.0, 0.0,
        0, 0, 0, 0, 0, 0, 0.0, 0.0)
    enter_offboard(vehicle, lambda: None)
    offset = fly(vehicle, 6.0, lambda: None)[-1]
    assert abs(offset.x - (start.x + 3.0)) < 0.3 and abs(offset.y - start.y) < 0.3
    # turn to yaw 90° (east), then BODY_NED velocity forward 1 m/s: it flies east
    hold = (offset.x, offset.y, offset.z)
    fly(vehicle, 4.0, lambda: send_target(vehicle, POSITION_AND_YAW, position=hold,
                                          yaw=math.pi / 2))
    body = fly(vehicle, 6.0, lambda: vehicle.gcs.mav.set_position_target_local_ned_send(
        0, 1, 1, MAV.MAV_FRAME_BODY_NED, VELOCITY_AND_YAW, 0, 0, 0, 1.0, 0, 0, 0, 0, 0,
        math.pi / 2, 0))
    steady = [m for m in body if m.time_boot_ms - body[0].time_boot_ms >= 3000]
    assert abs(slope(steady, "y") - 1.0) < 0.1 and abs(slope(steady, "x")) < 0.1
    # SET_POSITION_TARGET_GLOBAL_INT, relative altitude: to (2, 2) at 4 m above home
    lat, lon = global_of(2.0, 2.0)

    def to_global():
        vehicle.gcs.mav.set_position_target_global_int_send(
            0, 1, 1, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, POSITION_AND_YAW, lat, lon, 4.0,
            0, 0, 0, 0, 0, 0, 0.0, 0.0)
    there = fly(vehicle, 12.0, to_global)[-1]
    assert math.hypot(there.x - 2.0, there.y - 2.0) < 0.3 and abs(-there.z - 4.0) < 0.3
    # a terrain-relative altitude is refused once, clearly, and not flown as another frame
    texts = []
    for _ in range(30):
        vehicle.gcs.mav.set_position_target_global_int_send(
            0, 1, 1, MAV.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, POSITION_AND_YAW, lat, lon, 9.0,
            0, 0, 0, 0, 0, 0, 0.0, 0.0)
        to_global()
        msg = vehicle.recv("STATUSTEXT", 0.05)
        if msg is not None and "GLOBAL_INT" in msg.text:
            texts.append(msg.text)
    assert texts == ["SET_POSITION_TARGET_GLOBAL_INT: no terrain alt"]
    after = vehicle.recv("LOCAL_POSITION_NED", 3)
    assert abs(-after.z - 4.0) < 0.3


def test_an_ignored_thrust_is_zero_thrust_whatever_came_before(procs, tmp_path):
    """Issue 19: PX4 never combines set-points; the last one defines what is controlled, and
    an attitude target with the thrust-ignore bit commands zero thrust. The GCS script that
    streamed a z-only position target before each such attitude target (what quad-tune and
    quad-gcs attitude once sent) must free-fall here as it does on PX4 (1.13 m lost in 0.4 s
    there, px4-captures), or the bundled tests cannot catch it."""
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=3.0)
    airborne(vehicle)
    start = fly(vehicle, 1.0, lambda: None)[-1]
    z_only = IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW | IGNORE_YAW_RATE | 1 | 2

    def hold() -> None:
        send_target(vehicle, z_only, position=(0.0, 0.0, start.z))

    def hold_then_attitude_without_thrust() -> None:
        hold()
        vehicle.gcs.mav.set_attitude_target_send(0, 1, 1, 0b0100_0111, (1.0, 0.0, 0.0, 0.0),
                                                 0, 0, 0, 0.5)
    enter_offboard(vehicle, hold)
    fall = fly(vehicle, 0.4, hold_then_attitude_without_thrust)
    recovered = fly(vehicle, 4.0, hold)
    # 0.4 s without thrust: ~1.4 m lost before the position target alone catches it (1.13 m
    # on PX4's SIH); holding the altitude, it would lose nothing
    lost_m = max(m.z for m in fall + recovered) - start.z
    assert lost_m > 0.5, lost_m
    # the position target alone holds again (its altitude loop overshoots the rebound, ~0.7 m)
    assert abs(recovered[-1].z - start.z) < 0.8
