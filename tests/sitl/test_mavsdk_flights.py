"""MAVSDK-Python 4.x (native binding) on the API link, unmodified, as a PX4 user flies
(issue 13): a mission uploaded, downloaded back equal, flown to is_mission_finished;
goto_location; offboard velocity; the battery falling; return_to_launch landing at home."""

from __future__ import annotations

import asyncio
import math
import time

import pytest
from pymavlink import mavutil
from test_clients import first, mavsdk_autopilot, mavsdk_vehicle

from autopilot.testing.live_vehicle import LiveVehicle
from simlink.contract.geodesy import Home, geodetic_e7_to_ned, ned_to_geodetic_e7

MAV = mavutil.mavlink
SPEED_FACTOR = 4.0


def set_param(vehicle: LiveVehicle, name: str, value: float) -> None:
    vehicle.param_set(name, value)
    assert vehicle.recv("PARAM_VALUE", 3, lambda m: m.param_id == name) is not None


def degrees_of(north_m: float, east_m: float) -> tuple[float, float]:
    lat, lon, _ = ned_to_geodetic_e7(north_m, east_m, 0.0, Home())
    return lat * 1e-7, lon * 1e-7


def local_of(lat_deg: float, lon_deg: float) -> tuple[float, float]:
    north, east, _ = geodetic_e7_to_ned(round(lat_deg * 1e7), round(lon_deg * 1e7), 0, Home())
    return north, east


@pytest.mark.heavy
def test_mavsdk_mission_goto_offboard_battery_and_return(procs, tmp_path):
    sdk, port, vehicle = mavsdk_vehicle(procs, tmp_path / "vehicle", speed_factor=SPEED_FACTOR)
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.mission import MissionItem, MissionPlan
    from mavsdk.plugins.offboard import VelocityNedYaw

    for name, value in (("RTL_RETURN_ALT", 5.0), ("RTL_DESCEND_ALT", 3.0),
                        ("SIM_BAT_DRAIN", 120.0), ("MPC_XY_CRUISE", 4.0)):
        set_param(vehicle, name, value)

    def waypoint(north: float, east: float) -> MissionItem:
        lat, lon = degrees_of(north, east)
        return MissionItem(
            latitude_deg=lat, longitude_deg=lon, relative_altitude_m=3.0, speed_m_s=math.nan,
            is_fly_through=False, gimbal_pitch_deg=math.nan, gimbal_yaw_deg=math.nan,
            camera_action=MissionItem.CameraAction.NONE, loiter_time_s=math.nan,
            camera_photo_interval_s=math.nan, acceptance_radius_m=1.0, yaw_deg=math.nan,
            camera_photo_distance_m=math.nan, vehicle_action=MissionItem.VehicleAction.NONE)

    async def fly():
        async with mavsdk_autopilot(sdk, port) as system:
            action, mission = ActionAsync(system), MissionAsync(system)
            offboard, telemetry = OffboardAsync(system), TelemetryAsync(system)
            await first(telemetry.subscribe_health(),
                        lambda h: h.is_global_position_ok and h.is_home_position_ok
                        and h.is_armable, 10, "healthy, armable state")
            home = await first(telemetry.subscribe_home(), lambda h: True, 5, "home")
            full = await first(telemetry.subscribe_battery(), lambda b: True, 5, "battery")
            assert full.remaining_percent == pytest.approx(100.0)

            # a 3-item mission: up, back equal, flown to the end
            plan = [waypoint(6.0, 0.0), waypoint(6.0, 6.0), waypoint(0.0, 6.0)]
            await mission.upload_mission(MissionPlan(plan))
            back = (await mission.download_mission()).mission_items
            assert len(back) == 3
            for sent, got in zip(plan, back):
                assert got.latitude_deg == pytest.approx(sent.latitude_deg, abs=2e-7)
                assert got.longitude_deg == pytest.approx(sent.longitude_deg, abs=2e-7)
                assert got.relative_altitude_m == pytest.approx(3.0)
                assert got.acceptance_radius_m == pytest.approx(1.0)
                assert got.is_fly_through == sent.is_fly_through
            await action.arm()
            await mission.start_mission()
            deadline = time.monotonic() + 45
            while not await mission.is_mission_finished():
                assert time.monotonic() < deadline, "mission not finished"
                await asyncio.sleep(0.2)
            end = await telemetry.position_velocity_ned()
            assert math.hypot(end.position.north_m - 0.0, end.position.east_m - 6.0) < 1.2

            # goto_location (DO_REPOSITION in a COMMAND_INT): arrives within 1 m
            lat, lon = degrees_of(-4.0, 2.0)
            await action.goto_location(lat, lon, home.absolute_altitude_m + 4.0, 0.0)
            there = await first(telemetry.subscribe_position_velocity_ned(),
                                lambda p: math.hypot(p.position.north_m + 4.0,
                                                     p.position.east_m - 2.0) < 1.0
                                and abs(-p.position.down_m - 4.0) < 1.0
                                and math.hypot(p.velocity.north_m_s, p.velocity.east_m_s) < 0.2,
                                30, "arrival at the goto location")
            assert there is not None

            # offboard velocity (0, 1, 0): east at 1 m/s, nowhere else
            await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            await offboard.start()
            await offboard.set_velocity_ned(VelocityNedYaw(0.0, 1.0, 0.0, 0.0))
            samples = []
            t0 = time.monotonic()
            async for pv in telemetry.subscribe_position_velocity_ned():
                samples.append((time.monotonic() - t0, pv))
                if time.monotonic() - t0 > 8.0 / SPEED_FACTOR:
                    break
            steady = [pv for t, pv in samples if t > 3.5 / SPEED_FACTOR]
            assert len(steady) > 5
            mean_east = sum(pv.velocity.east_m_s for pv in steady) / len(steady)
            assert abs(mean_east - 1.0) <= 0.1, mean_east
            assert all(abs(pv.velocity.north_m_s) < 0.15 and abs(pv.velocity.down_m_s) < 0.15
                       for pv in steady)
            assert abs(steady[-1].position.north_m - samples[0][1].position.north_m) < 0.3
            await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            await offboard.stop()

            # the battery fell during the flight
            now = await first(telemetry.subscribe_battery(), lambda b: True, 5, "battery")
            assert now.remaining_percent < full.remaining_percent - 5.0
            assert now.voltage_v < full.voltage_v

            # return to launch: lands within 2 m of home and disarms
            await action.return_to_launch()
            await first(telemetry.subscribe_armed(), lambda armed: not armed, 60,
                        "disarm after the return")
            landed = await telemetry.position_velocity_ned()
            assert math.hypot(landed.position.north_m, landed.position.east_m) < 2.0
            assert -landed.position.down_m < 0.2

    asyncio.run(asyncio.wait_for(fly(), 120))


def test_mavsdk_failsafe_landing_then_manual_disarm_then_a_clean_flight(procs, tmp_path):
    """Issue 13, unsafe bug 2, as MAVSDK users meet it: an offboard app dies mid-flight (its
    set-point stream stops) → hold → land; on touchdown the user disarms with MAVSDK before
    COM_DISARM_LAND; then arms and takes off again: the vehicle holds, with no failsafe."""
    sdk, port, vehicle = mavsdk_vehicle(procs, tmp_path / "vehicle", speed_factor=SPEED_FACTOR)
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.offboard import PositionNedYaw
    from mavsdk.plugins.telemetry import FlightMode, LandedState

    for name, value in (("COM_FS_HOLD_T", 1.0), ("COM_DISARM_LAND", 15.0)):
        set_param(vehicle, name, value)

    async def offboard_app_that_dies():
        async with mavsdk_autopilot(sdk, port) as system:   # leaving it: the app is gone
            await offboard_app(ActionAsync(system), OffboardAsync(system), TelemetryAsync(system))

    async def offboard_app(action, offboard, telemetry):
        await first(telemetry.subscribe_health(), lambda h: h.is_armable, 10, "armable state")
        await action.arm()
        await action.takeoff()
        await first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 2.3, 20,
                    "take-off to 2.5 m")
        await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -2.5, 0.0))
        await offboard.start()
        await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 5,
                    "offboard mode")                 # and no offboard.stop()

    async def the_user():
        async with mavsdk_autopilot(sdk, port) as system:
            await user_flights(ActionAsync(system), TelemetryAsync(system))

    async def user_flights(action, telemetry):
        await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.LAND, 15,
                    "the failsafe's landing")
        await first(telemetry.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 30,
                    "touchdown")
        await action.disarm()                          # long before COM_DISARM_LAND (15 s)
        await first(telemetry.subscribe_armed(), lambda armed: not armed, 5, "disarmed")
        assert await telemetry.flight_mode() == FlightMode.HOLD
        texts = []

        async def record():
            async for text in telemetry.subscribe_status_text():
                texts.append(text.text)
        recorder = asyncio.ensure_future(record())
        await action.arm()
        await action.takeoff()
        await first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 2.3, 20,
                    "the second take-off")
        # hold for longer than COM_OF_LOSS_T + COM_FS_HOLD_T, in simulated time (ATTITUDE's
        # time_boot_ms: the vehicle's simulated clock)
        start = await first(telemetry.subscribe_attitude_euler(), lambda a: True, 5, "attitude")
        await first(telemetry.subscribe_attitude_euler(),
                    lambda a: a.timestamp_us - start.timestamp_us >= 6_000_000, 60,
                    "6 s of simulated time")
        assert await telemetry.flight_mode() == FlightMode.HOLD
        assert (await telemetry.position()).relative_altitude_m > 2.0
        recorder.cancel()
        assert not [t for t in texts if "ailsafe" in t], texts
        await action.land()

    async def fly():
        await offboard_app_that_dies()
        await the_user()

    asyncio.run(asyncio.wait_for(fly(), 120))
