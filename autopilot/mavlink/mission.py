"""The MAVLink mission protocol as PX4's mavlink_mission.cpp serves it (issue 13).

Mission, fence and rally lists (``mission_type`` 0, 1, 2):

* download: MISSION_REQUEST_LIST → MISSION_COUNT; each MISSION_REQUEST_INT (or the older
  MISSION_REQUEST) → MISSION_ITEM_INT; a sequence number out of range → MISSION_ACK
  INVALID_SEQUENCE. Stateless, so a client may re-request any item at any time.
* upload: MISSION_COUNT → MISSION_REQUEST_INT 0, 1, ... each MISSION_ITEM_INT (or MISSION_ITEM)
  → the next request, the last → MISSION_ACK. A request unanswered for RETRY_S is sent again
  (PX4's 250 ms retry); a transfer with no progress for TIMEOUT_S is abandoned (PX4's 5 s
  protocol timeout) with MISSION_ACK OPERATION_CANCELLED. An item the vehicle does not take
  ends the transfer with PX4's MAV_MISSION_RESULT (UNSUPPORTED, UNSUPPORTED_FRAME,
  INVALID_PARAMn, ...); the stored list is replaced only when every item was accepted and
  the new lists were saved (atomic write), so a failed or abandoned upload changes nothing.
  A second client's upload while one runs is DENIED; the same client re-sending
  MISSION_COUNT restarts its transfer.
* MISSION_CLEAR_ALL (type 255: all three lists), MISSION_SET_CURRENT (answered with
  MISSION_CURRENT), MISSION_ACK from a downloading client (nothing to do).

Link timeouts are on the wall clock, as every link timeout here (wall time only for
link supervision); nothing of it reaches the flight.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from autopilot.vehicle import mission as missions
from autopilot.vehicle.mission import (
    ItemRejected,
    MissionItem,
    MissionStore,
    check_fence,
    check_item,
    check_plan,
)
from simlink.contract.px4 import SEV_ERROR, SEV_INFO, SEV_WARNING

RETRY_S = 0.25
TIMEOUT_S = 5.0
ALL_TYPES = mavlink.MAV_MISSION_TYPE_ALL


@dataclass
class Upload:
    endpoint: object
    address: tuple[str, int]
    system_id: int
    component_id: int
    mission_type: int
    count: int
    items: list = field(default_factory=list)
    last_progress_wall: float = 0.0
    last_request_wall: float = 0.0


class MissionService:
    """Serves the protocol for :class:`autopilot.mavlink.gcs_link.GroundLinks` (``links``)."""

    def __init__(self, links, mission_file=None):
        self.links = links
        self.mission_file = Path(mission_file) if mission_file is not None else None
        self.upload: Upload | None = None

    @property
    def stack(self):
        return self.links.stack

    @property
    def mav(self):
        return self.links.mav

    def _ack(self, endpoint, msg, addr, result: int, mission_type: int) -> None:
        endpoint.send(self.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                                  result, mission_type), addr)

    # -- download -----------------------------------------------------------------------
    def request_list(self, endpoint, msg, addr) -> None:
        if msg.mission_type not in missions.MISSION_TYPES:
            self._ack(endpoint, msg, addr, mavlink.MAV_MISSION_UNSUPPORTED, msg.mission_type)
            return
        count = len(self.stack.missions.items[msg.mission_type])
        endpoint.send(self.mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                                    count, msg.mission_type), addr)

    def request_item(self, endpoint, msg, addr) -> None:
        mission_type = msg.mission_type
        if mission_type not in missions.MISSION_TYPES:
            self._ack(endpoint, msg, addr, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        store = self.stack.missions
        items = store.items[mission_type]
        if not 0 <= msg.seq < len(items):
            self._ack(endpoint, msg, addr, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)
            return
        item = items[msg.seq]
        current = int(mission_type == missions.MISSION and msg.seq == store.current_seq)
        endpoint.send(self.mav.mission_item_int_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), item.seq, item.frame, item.command,
            current, item.autocontinue, item.param1, item.param2, item.param3, item.param4,
            item.x, item.y, item.z, mission_type), addr)

    # -- upload -------------------------------------------------------------------------
    def count(self, endpoint, msg, addr, now_wall: float) -> None:
        mission_type = msg.mission_type
        if mission_type not in missions.MISSION_TYPES:
            self._ack(endpoint, msg, addr, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        upload = self.upload
        if upload is not None and upload.address != addr:
            self.stack.report(SEV_WARNING, "Mission upload denied: another transfer is running")
            self._ack(endpoint, msg, addr, mavlink.MAV_MISSION_DENIED, mission_type)
            return
        self.upload = None
        if msg.count > missions.MAX_ITEMS[mission_type]:
            self.stack.report(SEV_WARNING, f"Mission upload rejected: {msg.count} items, at most "
                                 f"{missions.MAX_ITEMS[mission_type]}")
            self._ack(endpoint, msg, addr, mavlink.MAV_MISSION_NO_SPACE, mission_type)
            return
        if msg.count == 0:
            result = self._store(mission_type, ())
            self._ack(endpoint, msg, addr, result, mission_type)
            return
        self.upload = Upload(endpoint, addr, msg.get_srcSystem(), msg.get_srcComponent(),
                             mission_type, msg.count, [], now_wall, now_wall)
        self._request_next()

    def _request_next(self) -> None:
        upload = self.upload
        upload.endpoint.send(self.mav.mission_request_int_encode(
            upload.system_id, upload.component_id, len(upload.items), upload.mission_type),
            upload.address)

    def item(self, endpoint, msg, addr, now_wall: float) -> None:
        """MISSION_ITEM_INT, or MISSION_ITEM (degrees as floats, converted to degE7)."""
        upload = self.upload
        if upload is None or upload.address != addr:
            return                           # not in a transfer with this client (as PX4)
        if msg.get_type() == "MISSION_ITEM":
            item = MissionItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                               msg.param1, msg.param2, msg.param3, msg.param4,
                               _deg_e7(msg.x), _deg_e7(msg.y), msg.z, msg.mission_type)
        else:
            item = MissionItem.from_message(msg)
        expected = len(upload.items)
        if item.seq != expected:
            # a duplicate or one ahead: ask again for the one needed (PX4 re-requests too)
            upload.last_request_wall = now_wall
            self._request_next()
            return
        try:
            check_item(item, upload.mission_type)
        except ItemRejected as exc:
            self._abort(exc.result, f"Mission rejected: {exc}")
            return
        upload.items.append(item)
        upload.last_progress_wall = upload.last_request_wall = now_wall
        if len(upload.items) < upload.count:
            self._request_next()
            return
        self.upload = None
        result = self._store(upload.mission_type, tuple(upload.items))
        upload.endpoint.send(self.mav.mission_ack_encode(
            upload.system_id, upload.component_id, result, upload.mission_type), upload.address)

    def _abort(self, result: int, text: str) -> None:
        upload = self.upload
        self.upload = None
        self.stack.report(SEV_WARNING, text[:100])
        upload.endpoint.send(self.mav.mission_ack_encode(
            upload.system_id, upload.component_id, result, upload.mission_type), upload.address)

    def _store(self, mission_type: int, items: tuple) -> int:
        """Check, save, then apply the new list (in that order: nothing changes on failure)."""
        stack = self.stack
        try:
            if mission_type == missions.MISSION:
                check_plan(items, stack.home, self.links._home_amsl_m())
            elif mission_type == missions.FENCE:
                check_fence(items)
        except ItemRejected as exc:
            stack.report(SEV_WARNING, f"{missions.TYPE_NAMES[mission_type].capitalize()} "
                                      f"rejected: {exc}"[:100])
            return exc.result
        new = MissionStore()
        new.items = dict(stack.missions.items)
        new.current_seq = stack.missions.current_seq
        new.replace(mission_type, items)
        if self.mission_file is not None:
            try:
                missions.save_atomic(new, self.mission_file)
            except OSError as exc:
                stack.report(SEV_ERROR, f"Mission save failed: {exc}"[:100])
                return mavlink.MAV_MISSION_ERROR
        stack.set_missions(new, mission_changed=mission_type == missions.MISSION)
        name = missions.TYPE_NAMES[mission_type]
        stack.report(SEV_INFO, f"{name.capitalize()} stored: {len(items)} items" if items
                     else f"{name.capitalize()} cleared")
        return mavlink.MAV_MISSION_ACCEPTED

    def on_idle(self, now_wall: float) -> None:
        upload = self.upload
        if upload is None:
            return
        if now_wall - upload.last_progress_wall > TIMEOUT_S:
            self._abort(mavlink.MAV_MISSION_OPERATION_CANCELLED,
                        f"Mission upload timed out at item {len(upload.items)}")
        elif now_wall - upload.last_request_wall > RETRY_S:
            upload.last_request_wall = now_wall
            self._request_next()

    # -- the rest -----------------------------------------------------------------------
    def clear_all(self, endpoint, msg, addr) -> None:
        mission_type = msg.mission_type
        types = missions.MISSION_TYPES if mission_type == ALL_TYPES else (mission_type,)
        if not set(types) <= set(missions.MISSION_TYPES):
            self._ack(endpoint, msg, addr, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        result = mavlink.MAV_MISSION_ACCEPTED
        for each in types:
            if result == mavlink.MAV_MISSION_ACCEPTED:
                result = self._store(each, ())
        self._ack(endpoint, msg, addr, result, mission_type)

    def set_current(self, endpoint, msg, addr) -> None:
        seq = msg.seq
        if not self.stack.commander.set_mission_current(seq):
            self.stack.report(SEV_WARNING, f"Mission item {seq} does not exist")
        else:
            self.set_current_seq(seq)
        endpoint.send(self.mission_current(), addr)

    def set_current_seq(self, seq: int) -> None:
        """Keep the current item in the store (and its file: a restart continues there)."""
        self.stack.missions.current_seq = seq
        if self.mission_file is not None:
            try:
                missions.save_atomic(self.stack.missions, self.mission_file)
            except OSError as exc:
                self.stack.report(SEV_ERROR, f"Mission save failed: {exc}"[:100])

    def mission_current(self):
        commander = self.stack.commander
        return self.mav.mission_current_encode(commander.mission_seq,
                                               len(commander.mission_plan),
                                               commander.mission_state, 0)


def _deg_e7(degrees: float) -> int:
    """MISSION_ITEM degrees to degE7; a non-finite or huge value becomes one the checks refuse."""
    if not abs(degrees) <= 1000.0:          # (NaN too)
        return 2**31 - 1
    return round(degrees * 1e7)
