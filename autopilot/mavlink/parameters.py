"""The parameter protocol (as PX4's mavlink_parameters): PARAM_REQUEST_LIST served in bursts,
PARAM_REQUEST_READ, PARAM_SET answered with the value in effect, and a PARAM_VALUE for
every change, whoever made it.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.endpoint import MavlinkEndpoint
from params.mavlink_codec import decode_mavlink_value, encode_mavlink_value
from params.schema import ParamError, UnknownParamError
from params.store import save_atomic
from simlink.contract.px4 import (
    SEV_ERROR,
    SEV_WARNING,
)

PARAM_BURST = 25           # PARAM_VALUEs per loop pass while a list download runs


@dataclass
class ParamDownload:
    endpoint: MavlinkEndpoint
    address: tuple[str, int]
    next_index: int = 0


class ParameterService:
    """Mixed into :class:`autopilot.mavlink.gcs_link.GroundLinks`, whose state it uses."""

    def _param_value_msg(self, name: str):
        defn = self.store.schema[name]
        value = encode_mavlink_value(defn, self.store.get(name))
        return self.mav.param_value_encode(name.encode(), value, int(defn.type),
                                           len(self.store.schema), defn.index)

    def _announce_param_changes(self) -> frozenset[str]:
        """A PARAM_VALUE to every GCS for each param changed since the last announcement;
        returns their names."""
        version = self.store.version
        if version == self._announced_version:
            return frozenset()
        changed = frozenset(self.store.changed_since(self._announced_version))
        for name in changed:
            self._broadcast(self._param_value_msg(name))
        self._announced_version = version
        return changed

    def _serve_param_downloads(self) -> None:
        if not self._downloads:
            return
        schema = self.store.schema
        for download in list(self._downloads):
            end = min(download.next_index + PARAM_BURST, len(schema))
            for index in range(download.next_index, end):
                download.endpoint.send(self._param_value_msg(schema.by_index(index).name),
                                       download.address)
            download.next_index = end
            if end >= len(schema):
                self._downloads.remove(download)

    def _param_read(self, endpoint, msg, addr) -> None:
        schema = self.store.schema
        try:
            if msg.param_index >= 0:
                name = schema.by_index(msg.param_index).name
            else:
                name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
                schema[name.rstrip("\x00")]
                name = name.rstrip("\x00")
        except (UnknownParamError, KeyError, UnicodeDecodeError):
            pid = msg.param_id.encode() if isinstance(msg.param_id, str) else msg.param_id
            endpoint.send(self.mav.param_error_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                                      pid[:16], msg.param_index,
                                                      mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST), addr)
            return
        endpoint.send(self._param_value_msg(name), addr)

    def _param_set(self, endpoint, msg, addr) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")
        name = name.rstrip("\x00")
        try:
            defn = self.store.schema[name]
            value = decode_mavlink_value(defn, msg.param_value, msg.param_type)
            self.store.set(name, value, msg.param_type)
        except ParamError as exc:
            endpoint.send(self.mav.param_error_encode(
                msg.get_srcSystem(), msg.get_srcComponent(), name.encode()[:16], -1,
                exc.mav_error), addr)
            self.stack.report(SEV_WARNING, f"PARAM_SET {name} rejected: {exc}"[:50])
            if name in self.store.schema:
                endpoint.send(self._param_value_msg(name), addr)
            return
        if self.param_file is not None:
            try:
                save_atomic(self.store, self.param_file, self.system_id, self.component_id)
            except OSError as exc:
                self.stack.report(SEV_ERROR, f"Param save failed: {exc}"[:50])
        # the echo of the value in effect: once, to every GCS with the change (as PX4 does),
        # or to the sender alone when the value did not change
        announced = self._announce_param_changes()
        if name not in announced or addr not in endpoint.destinations():
            endpoint.send(self._param_value_msg(name), addr)
