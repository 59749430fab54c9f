"""Stick flight through real processes (issue 18): MANUAL_CONTROL in POSCTL, ALTCTL and
STABILIZED, the manual-control-loss failsafe, and MAVSDK's ManualControl plugin."""

from __future__ import annotations

import asyncio
import math

from pymavlink import mavutil
from test_clients import mavsdk_autopilot, mavsdk_vehicle
from test_return_to_launch import set_params

from autopilot.testing.live_vehicle import LiveVehicle

MAV = mavutil.mavlink
POSCTL, ALTCTL, STABILIZED = 3 << 16, 2 << 16, 7 << 16
RTL = (4 << 16) | (5 << 24)


def fly_sticks(vehicle, x, y, z, r, sim_s):
    """Send the sticks with every LOCAL_POSITION_NED (10 Hz of simulated time) for ``sim_s``
    of simulated time; returns the first and last positions."""
    first = last = None
    while True:
        vehicle.gcs.mav.manual_control_send(1, x, y, z, r, 0)
        msg = vehicle.recv("LOCAL_POSITION_NED", 5)
        assert msg is not None
        first = first or msg
        last = msg
        if last.time_boot_ms - first.time_boot_ms >= sim_s * 1000:
            return first, last


def select(vehicle, custom_mode):
    main = (custom_mode >> 16) & 0xFF
    ack = vehicle.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, 0)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    assert vehicle.recv("HEARTBEAT", 3, lambda m: m.custom_mode == custom_mode) is not None


def test_posctl_altctl_and_stabilized_fly_the_sticks(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=2.0)
    set_params(vehicle, COM_RC_LOSS_T=3.0)        # (a loaded machine must not look like a loss)
    vehicle.take_off()
    # POSCTL: pitch stick forward for 4 s of simulated time
    fly_sticks(vehicle, 0, 0, 500, 0, 0.5)
    select(vehicle, POSCTL)
    start, end = fly_sticks(vehicle, 1000, 0, 500, 0, 4.0)
    # north, within 6 degrees (the stick is in the body frame: the heading estimate's error
    # on the sensors turns the track; at MPC_VEL_MANUAL's pace 4 s can cover 30 m)
    assert end.x - start.x >= 2.0 and abs(end.y - start.y) < max(1.0, 0.1 * (end.x - start.x))
    assert abs(end.z - start.z) < 0.5                           # centred throttle: altitude held
    _, stopped = fly_sticks(vehicle, 0, 0, 500, 0, 4.0)          # centred: it stops and holds
    assert math.hypot(stopped.vx, stopped.vy) < 0.5
    # ALTCTL: full throttle climbs, roll stick right moves it east
    select(vehicle, ALTCTL)
    start, end = fly_sticks(vehicle, 0, 300, 1000, 0, 2.0)
    assert -end.z > -start.z + 1.0 and end.vy > 0.3
    fly_sticks(vehicle, 0, 0, 500, 0, 3.0)
    # STABILIZED: the throttle's centre is the hover thrust, a pitch stick back moves it south
    select(vehicle, STABILIZED)
    start, end = fly_sticks(vehicle, -200, 0, 520, 0, 2.0)
    assert end.vx < -0.3 and abs(end.z - start.z) < 2.0
    fly_sticks(vehicle, 0, 0, 500, 0, 1.0)
    select(vehicle, POSCTL)
    fly_sticks(vehicle, 0, 0, 500, 0, 2.0)
    assert vehicle.recv("HEARTBEAT", 3).base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED


def test_a_loss_of_sticks_returns(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=2.0)
    set_params(vehicle, RTL_RETURN_ALT=4.0, RTL_DESCEND_ALT=3.0, COM_RC_LOSS_T=3.0)
    vehicle.take_off()
    fly_sticks(vehicle, 0, 0, 500, 0, 0.5)
    select(vehicle, POSCTL)
    fly_sticks(vehicle, 600, 0, 500, 0, 1.0)
    vehicle.gcs.mav.manual_control_send(1, 600, 0, 500, 0, 0)
    set_params(vehicle, COM_RC_LOSS_T=0.5)
    # the sticks stop: NAV_RCL_ACT 2, Return, after COM_RC_LOSS_T
    texts = []
    while not any(t.startswith("Failsafe: manual control lost") for t in texts):
        msg = vehicle.recv("STATUSTEXT", 10)
        assert msg is not None, texts
        texts.append(msg.text)
    assert vehicle.recv("HEARTBEAT", 3, lambda m: m.custom_mode == RTL) is not None


def test_mavsdk_manual_control(procs, tmp_path):
    sdk, port, vehicle = mavsdk_vehicle(procs, tmp_path / "v", speed_factor=2.0)
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.manual_control import ManualControlAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    set_params(vehicle, COM_RC_LOSS_T=3.0)

    async def run():
        async with mavsdk_autopilot(sdk, port) as system:
            action, manual = ActionAsync(system), ManualControlAsync(system)
            telemetry = TelemetryAsync(system)
            async for health in telemetry.subscribe_health():
                if health.is_armable:
                    break
            await manual.set_manual_control_input(0.0, 0.0, 0.5, 0.0)
            await action.arm()
            await action.takeoff()
            async for position in telemetry.subscribe_position():
                if position.relative_altitude_m > 2.2:
                    break
            await manual.set_manual_control_input(0.0, 0.0, 0.5, 0.0)
            await manual.start_position_control()
            start = None
            async for odometry in telemetry.subscribe_position_velocity_ned():
                # MAVSDK sends the last input only when told: feed it as PX4 users do
                await manual.set_manual_control_input(0.8, 0.0, 0.5, 0.0)
                start = start or odometry.position
                if odometry.position.north_m - start.north_m >= 2.0:
                    break
            await manual.set_manual_control_input(0.0, 0.0, 0.5, 0.0)
            await manual.start_altitude_control()
            async for flight_mode in telemetry.subscribe_flight_mode():
                if flight_mode.name == "ALTCTL":
                    break

    asyncio.run(asyncio.wait_for(run(), 90))
