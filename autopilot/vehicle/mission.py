"""Missions, geofences and rally points: the items, their checks, their storage, and the
plan the navigator flies (issue 13). Pure, apart from :func:`save_atomic` / :func:`load`.

The wire protocol (MISSION_COUNT / MISSION_REQUEST_INT / MISSION_ITEM_INT / MISSION_ACK ...)
lives in :mod:`autopilot.mavlink.gcs_link`; this module decides what an item means and whether it is
accepted, with the MAV_MISSION_RESULT PX4 answers. Items are kept exactly as uploaded (the
download gives them back unchanged, with ``current`` set on the current item, as PX4).

What is flown: the mission type; the fence is enforced by the commander
(:mod:`autopilot.vehicle.geofence`); rally items are stored and returned. Mission items:
NAV_WAYPOINT (hold time, acceptance radius, yaw), NAV_LOITER_TIME, NAV_TAKEOFF
(climbs where the vehicle is, as a multicopter does), NAV_LAND (at the item's position,
or here for 0/0), NAV_RETURN_TO_LAUNCH (Return mode takes over), DO_CHANGE_SPEED.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink

from simlink.contract.atomic_io import write_json_atomic
from simlink.contract.geodesy import Home, geodetic_e7_to_ned

MISSION, FENCE, RALLY = (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE,
                         mavlink.MAV_MISSION_TYPE_RALLY)
MISSION_TYPES = (MISSION, FENCE, RALLY)
TYPE_NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally"}
MAX_ITEMS = {MISSION: 500, FENCE: 64, RALLY: 16}

NAV_COMMANDS = frozenset((mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME,
                          mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LAND))
MISSION_COMMANDS = NAV_COMMANDS | {mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                                   mavlink.MAV_CMD_DO_CHANGE_SPEED}
FENCE_COMMANDS = frozenset((mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT,
                            mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                            mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                            mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                            mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION))
FENCE_POLYGONS = (mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                  mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
RALLY_COMMANDS = frozenset((mavlink.MAV_CMD_NAV_RALLY_POINT,))
COMMANDS = {MISSION: MISSION_COMMANDS, FENCE: FENCE_COMMANDS, RALLY: RALLY_COMMANDS}
# positions: AMSL or relative to home (terrain frames need a terrain model: refused)
GLOBAL_FRAMES = frozenset((mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT))
RELATIVE_FRAMES = frozenset((mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                             mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT))
POSITION_FRAMES = GLOBAL_FRAMES | RELATIVE_FRAMES
MAX_DISTANCE_M = 10_000.0        # an item farther than this from the origin is refused
MAX_ALTITUDE_M = 500.0           # above home

ACCEPTED = mavlink.MAV_MISSION_ACCEPTED


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT as uploaded (x, y in degE7; z in metres of the frame)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = MISSION

    @classmethod
    def from_message(cls, msg) -> MissionItem:
        return cls(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1,
                   msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z, msg.mission_type)


class ItemRejected(ValueError):
    """An item the vehicle does not take; ``result`` is the MAV_MISSION_RESULT to answer."""

    def __init__(self, result: int, text: str):
        super().__init__(text)
        self.result = result


def check_item(item: MissionItem, mission_type: int) -> None:
    """Raise :class:`ItemRejected` (with PX4's MAV_MISSION_RESULT) unless ``item`` can be
    stored for ``mission_type``. Every field a client sends is checked: nothing non-finite,
    out of range or meant for another frame is stored."""
    if item.mission_type != mission_type:
        raise ItemRejected(mavlink.MAV_MISSION_ERROR,
                           f"item of type {item.mission_type} in a {TYPE_NAMES[mission_type]} upload")
    command = item.command
    if command not in COMMANDS[mission_type]:
        raise ItemRejected(mavlink.MAV_MISSION_UNSUPPORTED,
                           f"{TYPE_NAMES[mission_type]} item {item.seq}: command {command} "
                           "not supported")
    positional = command in NAV_COMMANDS or mission_type != MISSION
    if positional and item.frame not in POSITION_FRAMES:
        raise ItemRejected(mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
                           f"item {item.seq}: frame {item.frame} not supported")
    for index, value in enumerate((item.param1, item.param2, item.param3)):
        if not math.isfinite(value):
            raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM1 + index,
                               f"item {item.seq}: param{index + 1} not finite")
    if math.isinf(item.param4):
        raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM4, f"item {item.seq}: param4 infinite")
    if command in (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME) \
            and item.param1 < 0.0:
        raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM1,
                           f"item {item.seq}: negative hold time")
    if command == mavlink.MAV_CMD_NAV_WAYPOINT and item.param2 < 0.0:
        raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM2,
                           f"item {item.seq}: negative acceptance radius")
    if command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
        if item.param1 not in (0.0, 1.0):       # ground or air speed (the same here)
            raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM1,
                               f"item {item.seq}: speed type {item.param1:g}")
        if not (item.param2 > 0.0 or item.param2 in (-1.0, -2.0)):
            raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM2,
                               f"item {item.seq}: speed {item.param2:g}")
    if command in (mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                   mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION) and item.param1 <= 0.0:
        raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM1, f"item {item.seq}: radius")
    if positional:
        if not -900_000_000 <= item.x <= 900_000_000:
            raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM5_X, f"item {item.seq}: latitude")
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM6_Y, f"item {item.seq}: longitude")
        if not math.isfinite(item.z) or abs(item.z) > 10_000.0:
            raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM7, f"item {item.seq}: altitude")


def check_plan(items: tuple[MissionItem, ...], origin: Home, home_altitude_amsl_m: float) -> None:
    """The whole mission's feasibility (PX4's MissionFeasibility, simplified): every position
    within MAX_DISTANCE_M of the origin and between home and MAX_ALTITUDE_M above it."""
    for step in plan_from_items(items, origin):
        if step.north_m is not None and math.hypot(step.north_m, step.east_m) > MAX_DISTANCE_M:
            raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM5_X,
                               f"item {step.seq}: more than {MAX_DISTANCE_M / 1000:.0f} km away")
        if step.altitude_m is None or step.command == mavlink.MAV_CMD_NAV_LAND:
            continue
        above_home = step.altitude_m if step.altitude_relative else (
            step.altitude_m + origin.altitude_amsl_m - home_altitude_amsl_m)
        if not 0.0 <= above_home <= MAX_ALTITUDE_M:
            raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM7,
                               f"item {step.seq}: {above_home:.1f} m above home")


def check_fence(items: Sequence[MissionItem]) -> None:
    """Raise :class:`ItemRejected` unless the fence items form whole shapes: every polygon has
    at least 3 vertices, and exactly as many consecutive items as its vertex count (param1).
    (Each item was already checked alone: finite fields, a positive circle radius.)"""
    index = 0
    while index < len(items):
        item = items[index]
        if item.command not in FENCE_POLYGONS:
            index += 1
            continue
        count = item.param1
        if count != int(count) or count < 3:
            raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM1,
                               f"fence item {item.seq}: polygon of {count:g} vertices (at least 3)")
        count = int(count)
        group = items[index:index + count]
        if len(group) < count or any(v.command != item.command or v.param1 != item.param1
                                     for v in group):
            raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM1,
                               f"fence item {item.seq}: polygon of {count} vertices is incomplete")
        index += count


class NavStep(NamedTuple):
    """A mission item as the navigator flies it: positions in the local frame (None: where the
    vehicle is), the altitude either above home (``altitude_relative``) or local (up)."""

    seq: int
    command: int
    north_m: float | None
    east_m: float | None
    altitude_m: float | None
    altitude_relative: bool
    hold_s: float
    acceptance_m: float
    yaw_rad: float | None
    speed_type: int
    speed_m_s: float


def plan_from_items(items: Iterable[MissionItem], origin: Home) -> tuple[NavStep, ...]:
    """The navigator's steps for the stored mission items (geodesy to the local frame)."""
    steps = []
    for item in items:
        north = east = altitude = None
        relative = item.frame in RELATIVE_FRAMES
        if item.command in NAV_COMMANDS:
            if (item.x, item.y) != (0, 0):
                north, east, _ = geodetic_e7_to_ned(item.x, item.y, 0, origin)
            altitude = item.z if relative else item.z - origin.altitude_amsl_m
        yaw = math.radians(item.param4) if math.isfinite(item.param4) else None
        hold = item.param1 if item.command in (mavlink.MAV_CMD_NAV_WAYPOINT,
                                               mavlink.MAV_CMD_NAV_LOITER_TIME) else 0.0
        acceptance = item.param2 if item.command == mavlink.MAV_CMD_NAV_WAYPOINT else 0.0
        steps.append(NavStep(item.seq, item.command, north, east, altitude, relative, hold,
                             acceptance, yaw, int(item.param1), item.param2))
    return tuple(steps)


class MissionStore:
    """The three item lists (mission, fence, rally) and the mission's current item."""

    def __init__(self):
        self.items: dict[int, tuple[MissionItem, ...]] = {t: () for t in MISSION_TYPES}
        self.current_seq = 0

    def replace(self, mission_type: int, items: tuple[MissionItem, ...]) -> None:
        self.items[mission_type] = tuple(items)
        if mission_type == MISSION:
            self.current_seq = 0

    def clear(self, mission_type: int) -> None:
        self.replace(mission_type, ())

    def to_json(self) -> dict:
        return {"version": 1, "current_seq": self.current_seq,
                **{TYPE_NAMES[t]: [asdict(i) for i in self.items[t]] for t in MISSION_TYPES}}

    @classmethod
    def from_json(cls, doc: dict) -> MissionStore:
        """Raises ValueError for a document this code did not write (nothing is half-loaded)."""
        if not isinstance(doc, dict) or doc.get("version") != 1:
            raise ValueError("not a version 1 mission file")
        store = cls()
        for mission_type in MISSION_TYPES:
            raw = doc.get(TYPE_NAMES[mission_type], [])
            items = []
            for seq, fields in enumerate(raw):
                try:
                    item = MissionItem(**fields)
                except TypeError as exc:
                    raise ValueError(f"{TYPE_NAMES[mission_type]} item {seq}: {exc}") from None
                if item.seq != seq:
                    raise ValueError(f"{TYPE_NAMES[mission_type]} item {seq}: seq {item.seq}")
                try:
                    check_item(item, mission_type)
                except ItemRejected as exc:
                    raise ValueError(str(exc)) from None
                items.append(item)
            if mission_type == FENCE:
                try:
                    check_fence(items)
                except ItemRejected as exc:
                    raise ValueError(str(exc)) from None
            store.items[mission_type] = tuple(items)
        current = doc.get("current_seq", 0)
        store.current_seq = current if isinstance(current, int) and \
            0 <= current < max(len(store.items[MISSION]), 1) else 0
        return store


def save_atomic(store: MissionStore, path: os.PathLike | str) -> None:
    """Persist the store as JSON with :func:`simlink.contract.atomic_io.write_atomic` (the old file
    or the new one, never a torn one), like the param file."""
    write_json_atomic(path, store.to_json(), indent=1, sort_keys=False)


def load(path: os.PathLike | str) -> MissionStore:
    """The stored missions; FileNotFoundError if none was saved, ValueError if unreadable."""
    text = Path(path).read_text(encoding="utf-8")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return MissionStore.from_json(doc)
