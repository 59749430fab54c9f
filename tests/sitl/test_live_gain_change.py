"""A gain set by a GCS mid-flight reaches the running loops: the same attitude step flies
measurably differently before and after the PARAM_SET (params/README.md)."""

from __future__ import annotations

import math

from pymavlink import mavutil

from autopilot.gcs.thrust_hold import ThrustHold
from autopilot.testing.live_vehicle import LiveVehicle
from simlink.contract.frames import euler_to_quaternion, quaternion_to_euler

MAV = mavutil.mavlink
ATTITUDE_AND_THRUST = 0b0000_0111               # body rates ignored (1|2|4), thrust used
HOVER_THRUST = 0.5                              # thrust-to-weight 2 (docs/model.md)
HOLD_ALTITUDE_M = 2.5


class Pilot:
    """Offboard attitude targets, each with its thrust from a ground-side altitude hold (PX4's
    rule: an ignored thrust is zero thrust, so no GCS may rely on an altitude target)."""

    def __init__(self, vehicle: LiveVehicle):
        self.vehicle = vehicle
        self.hold = ThrustHold(HOVER_THRUST)
        self.tilt = (0.0, 0.0)

    def recv(self, timeout_s: float):
        """The next ATTITUDE (the altitude hold fed with what comes meanwhile), or None."""
        msg = self.vehicle.recv(["ATTITUDE", "LOCAL_POSITION_NED"], timeout_s)
        if msg is not None and msg.get_type() == "LOCAL_POSITION_NED":
            self.hold.update(msg.time_boot_ms * 1e-3, -msg.z, -msg.vz, HOLD_ALTITUDE_M)
            return None
        if msg is not None:
            self.tilt = (msg.roll, msg.pitch)
        return msg

    def send(self, roll_rad: float) -> None:
        self.vehicle.gcs.mav.set_attitude_target_send(
            0, 1, 1, ATTITUDE_AND_THRUST, euler_to_quaternion(roll_rad, 0.0, 0.0), 0, 0, 0,
            self.hold.thrust(*self.tilt))


def fly_roll_step(pilot: Pilot, step_rad: float, hold_s: float) -> list[tuple[float, float]]:
    """Command roll 0 → step for ``hold_s`` of simulated time; (t_s, roll) from ATTITUDE."""
    samples = []
    start_ms = None
    while True:
        pilot.send(step_rad)
        msg = pilot.recv(1.0)
        if msg is None:
            continue
        start_ms = msg.time_boot_ms if start_ms is None else start_ms
        t = (msg.time_boot_ms - start_ms) * 1e-3
        samples.append((t, msg.roll))
        if t >= hold_s:
            break
    level_out(pilot)
    return samples


def level_out(pilot: Pilot) -> None:
    """Command level flight until 1.5 s of simulated time passed and the roll is < 0.5 deg."""
    t_end = None
    while True:
        pilot.send(0.0)
        msg = pilot.recv(1.0)
        if msg is None:
            continue
        t_end = msg.time_boot_ms if t_end is None else t_end
        if (msg.time_boot_ms - t_end) * 1e-3 > 1.5 and abs(msg.roll) < math.radians(0.5):
            return


def time_to_fraction(samples, step_rad: float, fraction: float) -> float:
    for t, roll in samples:
        if roll >= fraction * step_rad:
            return t
    return math.inf


def test_param_set_mid_flight_changes_the_response(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=2.0)
    ack = vehicle.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_ATTITUDE, 5000)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED                   # 200 Hz of simulated time
    assert vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.command(MAV.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)).result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.wait_altitude(HOLD_ALTITUDE_M, 0.2, 20) is not None
    pilot = Pilot(vehicle)
    for _ in range(5):
        pilot.send(0.0)
    assert vehicle.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                           6).result == MAV.MAV_RESULT_ACCEPTED
    step = math.radians(10.0)
    before = time_to_fraction(fly_roll_step(pilot, step, 1.0), step, 0.63)
    # ATTITUDE_TARGET echoes what is being tracked (offboard attitude, the thrust sent)
    for _ in range(3):
        pilot.send(step)
    target = vehicle.recv("ATTITUDE_TARGET", 3, lambda m: abs(
        quaternion_to_euler(*m.q)[0] - step) < 1e-3)
    assert target is not None and 0.2 < target.thrust < 0.8
    level_out(pilot)

    vehicle.param_set("ATT_ROLL_KP", 0.06)       # from the default 1.0: a much softer loop
    echo = vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == "ATT_ROLL_KP")
    assert echo is not None and abs(echo.param_value - 0.06) < 1e-6
    after = time_to_fraction(fly_roll_step(pilot, step, 1.0), step, 0.63)

    # Kp/Ix drops from 133 to 8 s^-2, so the loop's natural frequency falls 4x: the 63 % time
    # of the same step (timed from the first sample after the command, set-point latency
    # included) grows by well over 1.3x (measured 0.28 s before, 0.69 s after)
    print(f"63 % of a 10 deg roll step: {before:.3f} s before, {after:.3f} s after")
    assert math.isfinite(before) and before < 0.5
    assert after > 1.3 * before, (before, after)
