"""The geofence through real processes (issue 18): uploaded with the mission protocol, enforced
on reposition and offboard flight, malformed fences refused, and MAVSDK's Geofence plugin."""

from __future__ import annotations

import asyncio
import math

import pytest
from pymavlink import mavutil
from test_clients import first, mavsdk_autopilot, mavsdk_vehicle
from test_gcs_services import command_int, global_of
from test_mission_protocol import download, item, upload
from test_return_to_launch import set_params

from autopilot.testing.live_vehicle import GROUND_PACE, LiveVehicle

MAV = mavutil.mavlink
FENCE = MAV.MAV_MISSION_TYPE_FENCE
GLOBAL = MAV.MAV_FRAME_GLOBAL_INT


def circle(seq, north, east, radius, command=MAV.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION):
    lat, lon = global_of(north, east)
    return item(seq, command, lat, lon, 0.0, (radius, 0.0, 0.0, 0.0), GLOBAL, FENCE)


class Texts:
    """STATUSTEXTs as a GCS shows them: a long text's chunks (same id) joined."""

    def __init__(self):
        self.done: list[str] = []
        self._parts: dict[int, str] = {}

    def add(self, msg) -> str | None:
        """The whole text this message completes, if it does."""
        if msg.id == 0:
            self.done.append(msg.text)
            return msg.text
        text = self._parts.pop(msg.id, "") + msg.text
        if len(msg.text) < 50:
            self.done.append(text)
            return text
        self._parts[msg.id] = text
        return None


def statustexts(vehicle, until, timeout_s=10.0):
    """STATUSTEXTs until one satisfies ``until`` (the texts seen, the last one matching)."""
    texts = Texts()
    while True:
        msg = vehicle.recv("STATUSTEXT", timeout_s)
        assert msg is not None, f"no STATUSTEXT matching; saw {texts.done}"
        text = texts.add(msg)
        if text is not None and until(text):
            return texts.done


def farthest_for(vehicle, sim_s: float) -> float:
    """The largest horizontal distance from the origin over ``sim_s`` of simulated time."""
    start = vehicle.recv("LOCAL_POSITION_NED", 5)
    farthest = math.hypot(start.x, start.y)
    while True:
        msg = vehicle.recv("LOCAL_POSITION_NED", 5)
        assert msg is not None, "the vehicle stopped streaming"
        farthest = max(farthest, math.hypot(msg.x, msg.y))
        if msg.time_boot_ms - start.time_boot_ms >= sim_s * 1000:
            return farthest


@pytest.mark.parametrize("predict, closest, farthest_allowed", [
    # predicted: it brakes before the fence (measured 8.14 m)
    (1, 6.0, 9.0),
    # PX4's default: the breach is found at the next 0.2 s check, and the hold brakes from
    # there at 1.5 m/s², 3 m at 3 m/s, with the vehicle's lag behind its carrot (12.5 m)
    (0, 8.0, 13.0)])
def test_an_inclusion_circle_stops_reposition_and_offboard_flight(procs, tmp_path, predict,
                                                                  closest, farthest_allowed):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=4.0)
    set_params(vehicle, GF_PREDICT=predict)
    assert upload(vehicle, [circle(0, 0.0, 0.0, 8.0)], FENCE) == MAV.MAV_MISSION_ACCEPTED
    vehicle.take_off()
    # DO_REPOSITION 25 m north: taken, not flown, and the vehicle says why (as PX4's navigator)
    lat, lon = global_of(25.0, 0.0)
    ack = command_int(vehicle, MAV.MAV_CMD_DO_REPOSITION, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                      params=(-1, 1, 0, math.nan), x=lat, y=lon, z=2.5)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    statustexts(vehicle, lambda t: t == "Reposition is outside geofence")
    assert farthest_for(vehicle, 6.0) < 11.0
    # offboard velocity north at 3 m/s: the breach is found and the vehicle holds
    def velocity_target():
        vehicle.gcs.mav.set_position_target_local_ned_send(
            0, 1, 1, MAV.MAV_FRAME_LOCAL_NED, 0b0000_1111_1100_0111, 0, 0, 0, 3.0, 0, 0,
            0, 0, 0, 0, 0)
    for _ in range(5):
        velocity_target()
        assert vehicle.recv("LOCAL_POSITION_NED", 5) is not None
    ack = vehicle.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    farthest, texts = 0.0, Texts()
    start = None
    while True:
        velocity_target()        # the set-points keep coming: the fence, not their loss, stops it
        msg = vehicle.recv(["LOCAL_POSITION_NED", "STATUSTEXT"], 5)
        assert msg is not None
        if msg.get_type() == "STATUSTEXT":
            texts.add(msg)
            continue
        start = start or msg.time_boot_ms
        farthest = max(farthest, math.hypot(msg.x, msg.y))
        if msg.time_boot_ms - start > 12_000:
            break
    assert "Failsafe: geofence (approaching or outside geofence), holding position" in texts.done
    assert closest < farthest < farthest_allowed
    heartbeat = vehicle.recv("HEARTBEAT", 3)
    assert heartbeat.custom_mode == (4 << 16) | (3 << 24)        # AUTO.LOITER
    # it holds where it stopped
    assert farthest_for(vehicle, 3.0) < farthest_allowed


def test_a_malformed_fence_is_refused_and_the_old_one_kept(procs, tmp_path):
    vehicle = LiveVehicle(procs, tmp_path / "v", speed_factor=GROUND_PACE)
    good = [circle(0, 0.0, 0.0, 30.0)]
    assert upload(vehicle, good, FENCE) == MAV.MAV_MISSION_ACCEPTED
    # a polygon of 2 vertices
    two = [item(i, MAV.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, *global_of(n, e), 0.0,
                (2.0, 0.0, 0.0, 0.0), GLOBAL, FENCE) for i, (n, e) in enumerate(((0, 0), (5, 5)))]
    assert upload(vehicle, two, FENCE) == MAV.MAV_MISSION_INVALID_PARAM1
    # a NaN radius
    assert upload(vehicle, [circle(0, 0.0, 0.0, math.nan)], FENCE) == MAV.MAV_MISSION_INVALID_PARAM1
    back = download(vehicle, FENCE)
    assert len(back) == 1 and back[0][5] == 30.0           # param1: the radius


def test_mavsdk_geofence_upload_refuses_arming_outside(procs, tmp_path):
    sdk, port, vehicle = mavsdk_vehicle(procs, tmp_path / "v")
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.geofence import GeofenceAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.action import ActionError
    from mavsdk.plugins.geofence import Circle, FenceType, GeofenceData, Point, Polygon

    def point(north, east):
        lat, lon = global_of(north, east)
        return Point(latitude_deg=lat * 1e-7, longitude_deg=lon * 1e-7)

    async def run():
        async with mavsdk_autopilot(sdk, port) as system:
            geofence, action = GeofenceAsync(system), ActionAsync(system)
            telemetry = TelemetryAsync(system)
            await first(telemetry.subscribe_health(), lambda h: h.is_armable, 10, "armable")
            # a square 20-40 m north of home: home is outside it
            away = Polygon(points=[point(20, -10), point(20, 10), point(40, 10), point(40, -10)],
                           fence_type=FenceType.INCLUSION)
            await geofence.upload_geofence(GeofenceData(polygons=[away], circles=[]))
            with pytest.raises(ActionError):
                await action.arm()
            # a circle around home: arming is allowed again
            here = Circle(point=point(0, 0), radius=15.0, fence_type=FenceType.INCLUSION)
            await geofence.upload_geofence(GeofenceData(polygons=[], circles=[here]))
            await action.arm()
            await action.disarm()
            await geofence.clear_geofence()

    asyncio.run(asyncio.wait_for(run(), 60))
    texts = Texts()
    while (msg := vehicle.recv("STATUSTEXT", 0.5)) is not None:
        texts.add(msg)
    assert "Arming denied: Geofence violation: approaching or outside geofence" in texts.done
    assert download(vehicle, FENCE) == []
