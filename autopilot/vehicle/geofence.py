"""The geofence, as PX4's navigator keeps it (navigator/geofence.cpp, GeofenceBreachAvoidance).
Pure: the fence is built from the uploaded fence items, and asked about points in the local frame.

What it holds:

* the uploaded fence (``mission_type`` 1): inclusion and exclusion circles
  (NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION, radius in param1) and polygons
  (NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION: consecutive vertices of one command whose
  param1 is the polygon's vertex count, as QGroundControl and MAVSDK upload them);
* GF_MAX_HOR_DIST and GF_MAX_VER_DIST: the largest horizontal distance from home and height
  above home (0 disables each).

A point is inside the uploaded fence when it is inside at least one inclusion shape (if there
is any) and outside every exclusion shape, as PX4's ``isInsidePolygonOrCircle``. Fence item
altitudes are not used (PX4 neither: GF_MAX_VER_DIST bounds the height).

With GF_PREDICT the commander checks, instead of the position, the point the vehicle would stop
at if it braked now (:func:`braking_distance_m`, PX4's ``computeBrakingDistanceMultirotor``:
a jerk-limited stop plus one check interval of travel), so it acts before the breach.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from autopilot.vehicle.mission import MissionItem
from simlink.contract.geodesy import Home, geodetic_e7_to_ned

CIRCLE_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
POLYGON_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLYGON_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
RETURN_POINT = mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT
POLYGONS = (POLYGON_INCLUSION, POLYGON_EXCLUSION)
CIRCLES = (CIRCLE_INCLUSION, CIRCLE_EXCLUSION)

CHECK_INTERVAL_US = 200_000      # PX4's GEOFENCE_CHECK_INTERVAL_US
#: GF_ACTION values (PX4's geofence_violation_action)
ACTION_NONE, ACTION_WARN, ACTION_HOLD, ACTION_RTL, ACTION_TERMINATE, ACTION_LAND = range(6)
ACTION_NAMES = {ACTION_WARN: "warning", ACTION_HOLD: "hold", ACTION_RTL: "rtl",
                ACTION_TERMINATE: "terminate", ACTION_LAND: "land"}


@dataclass(frozen=True)
class Circle:
    north_m: float
    east_m: float
    radius_m: float

    def contains(self, north_m: float, east_m: float) -> bool:
        return math.hypot(north_m - self.north_m, east_m - self.east_m) <= self.radius_m


@dataclass(frozen=True)
class Polygon:
    vertices: tuple[tuple[float, float], ...]     # (north, east), in upload order

    def contains(self, north_m: float, east_m: float) -> bool:
        """Even-odd rule (a ray towards +east), as PX4's ``insidePolygon``."""
        inside = False
        vertices = self.vertices
        n_prev, e_prev = vertices[-1]
        for n_i, e_i in vertices:
            if (n_i > north_m) != (n_prev > north_m):
                e_cross = e_i + (north_m - n_i) * (e_prev - e_i) / (n_prev - n_i)
                if east_m < e_cross:
                    inside = not inside
            n_prev, e_prev = n_i, e_i
        return inside


@dataclass(frozen=True)
class Fence:
    """The uploaded shapes in the local frame (empty: no uploaded fence)."""

    inclusions: tuple[Circle | Polygon, ...] = ()
    exclusions: tuple[Circle | Polygon, ...] = ()

    @property
    def empty(self) -> bool:
        return not self.inclusions and not self.exclusions

    def contains(self, north_m: float, east_m: float) -> bool:
        if self.inclusions and not any(s.contains(north_m, east_m) for s in self.inclusions):
            return False
        return not any(s.contains(north_m, east_m) for s in self.exclusions)


def fence_from_items(items: Iterable[MissionItem], origin: Home) -> Fence:
    """The shapes of checked fence items (:func:`autopilot.vehicle.mission.check_fence`), in
    the local frame."""
    items = tuple(items)
    inclusions: list[Circle | Polygon] = []
    exclusions: list[Circle | Polygon] = []
    index = 0
    while index < len(items):
        item = items[index]
        north, east, _ = geodetic_e7_to_ned(item.x, item.y, 0, origin)
        if item.command in CIRCLES:
            shape: Circle | Polygon = Circle(north, east, item.param1)
            step = 1
        elif item.command in POLYGONS:
            step = int(item.param1)
            shape = Polygon(tuple(geodetic_e7_to_ned(v.x, v.y, 0, origin)[:2]
                                  for v in items[index:index + step]))
        else:                                   # a return point: not a boundary
            index += 1
            continue
        (inclusions if item.command in (CIRCLE_INCLUSION, POLYGON_INCLUSION)
         else exclusions).append(shape)
        index += step
    return Fence(tuple(inclusions), tuple(exclusions))


def braking_distance_m(speed_m_s: float, accel_m_s2: float, jerk_m_s3: float,
                       interval_s: float = CHECK_INTERVAL_US * 1e-6) -> float:
    """How far a vehicle at ``speed_m_s`` travels until it stops, braking with at most
    ``accel_m_s2`` reached at ``jerk_m_s3``, plus one check interval of travel (PX4's
    ``computeBrakingDistanceMultirotor``). The velocity profile of a jerk-limited stop from
    rest acceleration is symmetric about its midpoint, so the distance is the speed's half
    times the stop's duration: v/a + a/j when the acceleration limit is reached, 2·sqrt(v/j)
    when it is not."""
    speed = abs(speed_m_s)
    if speed <= 0.0:
        return 0.0
    if speed >= accel_m_s2 * accel_m_s2 / jerk_m_s3:
        duration = speed / accel_m_s2 + accel_m_s2 / jerk_m_s3
    else:
        duration = 2.0 * math.sqrt(speed / jerk_m_s3)
    return 0.5 * speed * duration + interval_s * speed


@dataclass(frozen=True)
class Limits:
    """The params the check reads (GF_*), copied per param version."""

    action: int
    max_hor_dist_m: float
    max_ver_dist_m: float
    predict: bool


def violation(fence: Fence, limits: Limits, north_m: float, east_m: float, height_m: float,
              home_ned_m: tuple[float, float, float]) -> str | None:
    """Why the point (local north/east, ``height_m`` above home) is outside, or None. The
    reasons are PX4's arming-check texts."""
    if limits.max_hor_dist_m > 0.0 and math.hypot(
            north_m - home_ned_m[0], east_m - home_ned_m[1]) > limits.max_hor_dist_m:
        return "exceeding maximum distance to Home"
    if limits.max_ver_dist_m > 0.0 and height_m > limits.max_ver_dist_m:
        return "exceeding maximum altitude above Home"
    if not fence.contains(north_m, east_m):
        return "approaching or outside geofence"
    return None
