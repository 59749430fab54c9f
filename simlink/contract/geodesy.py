"""Local NED <-> WGS-84 conversion around a home point, shared by simulator and autopilot.

A flat-earth (equirectangular) projection is exact enough for SITL flights of a few km, and,
more importantly, both processes use this one function so the round trip is consistent.
The default home is PX4 SITL's (Zurich, 488 m AMSL).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

EARTH_RADIUS_M = 6_371_000.0


@dataclass(frozen=True)
class Home:
    latitude_deg: float = 47.397742
    longitude_deg: float = 8.545594
    altitude_amsl_m: float = 488.0

    @classmethod
    def parse(cls, text: str) -> Home:
        """``"LAT,LON,ALT"`` in degrees and metres AMSL."""
        try:
            lat, lon, alt = (float(part) for part in text.split(","))
        except ValueError as exc:
            raise ValueError(f"home must be LAT,LON,ALT, got {text!r}") from exc
        if not (-89.0 <= lat <= 89.0 and -180.0 <= lon <= 180.0 and -500.0 <= alt <= 9000.0):
            raise ValueError(f"home out of range: {text!r}")
        return cls(lat, lon, alt)

    # computed once per home, not per sample (the same expressions: bit-identical results)
    @cached_property
    def cos_latitude(self) -> float:
        return math.cos(math.radians(self.latitude_deg))

    @cached_property
    def east_m_per_rad(self) -> float:
        """Metres of easting per radian of longitude at home."""
        return EARTH_RADIUS_M * self.cos_latitude


def ned_to_geodetic_e7(north_m: float, east_m: float, down_m: float,
                       home: Home) -> tuple[int, int, int]:
    """(lat degE7, lon degE7, alt mm AMSL), the integer units of MAVLink position fields."""
    lat = home.latitude_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = home.longitude_deg + math.degrees(east_m / home.east_m_per_rad)
    return (round(lat * 1e7), round(lon * 1e7),            # round() of a float is an int
            round((home.altitude_amsl_m - down_m) * 1000.0))


def geodetic_e7_to_ned(lat_e7: int, lon_e7: int, alt_mm: int,
                       home: Home) -> tuple[float, float, float]:
    """Inverse of :func:`ned_to_geodetic_e7` (to the 1e-7 deg / 1 mm resolution of the wire)."""
    north = math.radians(lat_e7 * 1e-7 - home.latitude_deg) * EARTH_RADIUS_M
    east = math.radians(lon_e7 * 1e-7 - home.longitude_deg) * EARTH_RADIUS_M * home.cos_latitude
    down = home.altitude_amsl_m - alt_mm * 1e-3
    return north, east, down


def reference_ned_to_geodetic_e7(north_m: float, east_m: float, down_m: float,
                                 home: Home) -> tuple[int, int, int]:
    """:func:`ned_to_geodetic_e7` written plainly (no cached home terms): its reference."""
    lat = home.latitude_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = home.longitude_deg + math.degrees(
        east_m / (EARTH_RADIUS_M * math.cos(math.radians(home.latitude_deg))))
    return (int(round(lat * 1e7)), int(round(lon * 1e7)),
            int(round((home.altitude_amsl_m - down_m) * 1000.0)))


def reference_geodetic_e7_to_ned(lat_e7: int, lon_e7: int, alt_mm: int,
                                 home: Home) -> tuple[float, float, float]:
    """:func:`geodetic_e7_to_ned` written plainly (no cached home terms): its reference."""
    north = math.radians(lat_e7 * 1e-7 - home.latitude_deg) * EARTH_RADIUS_M
    east = (math.radians(lon_e7 * 1e-7 - home.longitude_deg)
            * EARTH_RADIUS_M * math.cos(math.radians(home.latitude_deg)))
    return north, east, home.altitude_amsl_m - alt_mm * 1e-3
