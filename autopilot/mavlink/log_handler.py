"""The MAVLink log protocol, as PX4's mavlink_log_handler serves it: the flight logs of
:mod:`autopilot.logger.log_directory` listed and downloaded by a ground station.

* LOG_REQUEST_LIST (start, end) → one LOG_ENTRY per log in the range (clamped to the logs
  there are), ids from 0, oldest first, this run's log last: ``id``, ``num_logs``,
  ``last_log_num`` (the range's last id), ``time_utc`` (the file's modification time, as
  PX4), ``size``. No logs: one LOG_ENTRY with ``num_logs`` 0 (MAVSDK reads it as "no log
  files"). Both as PX4's handler before its rewrite (PX4-Autopilot#23421), which sends
  ``last_log_num`` = ``num_logs`` and nothing without a log directory.
* LOG_REQUEST_DATA (id, ofs, count) → LOG_DATA of 90 bytes each (the last may be shorter)
  from ``ofs`` for ``count`` bytes, up to the log's end, sent in bursts of
  :data:`LOG_DATA_BURST` per loop pass. This run's log is served up to what is on disk at
  the request, which ends on a message boundary: a download during the flight parses.
  An offset at or past the end → one LOG_DATA with ``count`` 0 (the end of the log, as
  PX4's handler before the rewrite; the rewritten one is silent). A request replaces the
  link's transfer under way, as in PX4 (one per link).
* LOG_REQUEST_END stops the link's transfer; LOG_ERASE deletes the earlier flights' logs
  (PX4 deletes every log; this run's, still being written, stays here) and stops transfers.

Where PX4 is silent, this answers: a LOG_REQUEST_DATA for an id that is not there (or a log
that cannot be read) gets a LOG_DATA with ``count`` 0 at the requested offset and a
STATUSTEXT (at most one a second); PX4 drops it without a word, and its client waits for a
timeout. A LOG_REQUEST_DATA before any LOG_REQUEST_LIST is served from a fresh listing (PX4
ignores it), and a LOG_REQUEST_LIST during a download is answered without stopping it.
Nothing a client sends can raise past this module: file errors end the transfer with a
STATUSTEXT.
"""

from __future__ import annotations

from dataclasses import dataclass

from autopilot.logger.log_directory import LogEntry
from simlink.contract.px4 import SEV_WARNING

LOG_DATA_BYTES = 90          # LOG_DATA.data
LOG_DATA_BURST = 64          # LOG_DATA per endpoint per loop pass (≈ 0.6 MB/s at 100 passes)
ERROR_REPORT_PERIOD_S = 1.0  # at most one STATUSTEXT a second about bad log requests
_PADDING = bytes(LOG_DATA_BYTES)


@dataclass
class LogTransfer:
    """One LOG_REQUEST_DATA being answered."""

    endpoint: object
    address: tuple[str, int]
    log_id: int
    file: object             # the log, open for reading at ``offset``
    offset: int
    end: int


class LogService:
    """Mixed into :class:`autopilot.mavlink.gcs_link.GroundLinks`, whose state it uses."""

    def _init_log_service(self) -> None:
        self.log_directory = None        # the process's LogDirectory; None: no logs kept
        self._log_listing: tuple[int, list[LogEntry]] | None = None   # (generation, entries)
        self._log_transfers: dict[str, LogTransfer] = {}            # by endpoint name
        self._last_log_error_wall = -1e9

    def _list_logs(self) -> list[LogEntry]:
        directory = self.log_directory
        entries: list[LogEntry] = []
        if directory is not None:
            try:
                entries = directory.entries()
            except OSError as exc:
                self._log_error(f"Log list failed: {exc}")
            self._log_listing = (directory.generation, entries)
        return entries

    def _log_error(self, text: str) -> None:
        if self._now_wall - self._last_log_error_wall >= ERROR_REPORT_PERIOD_S:
            self._last_log_error_wall = self._now_wall
            self.stack.report(SEV_WARNING, text[:100])

    def _log_request_list(self, endpoint, msg, addr) -> None:
        entries = self._list_logs()
        if not entries:
            endpoint.send(self.mav.log_entry_encode(0, 0, 0, 0, 0), addr)
            return
        last_id = len(entries) - 1
        first = min(msg.start, last_id)
        last = max(first, min(msg.end, last_id))
        for log_id in range(first, last + 1):
            entry = entries[log_id]
            endpoint.send(self.mav.log_entry_encode(
                log_id, len(entries), last, entry.time_utc_s & 0xFFFFFFFF,
                min(entry.size_bytes, 0xFFFFFFFF)), addr)

    def _log_request_data(self, endpoint, msg, addr) -> None:
        self._end_log_transfer(endpoint.name)
        directory = self.log_directory
        listing = self._log_listing
        if listing is not None and directory is not None and listing[0] == directory.generation:
            entries = listing[1]
        else:
            entries = self._list_logs()      # none yet, or the logs moved since
        log_id, offset = msg.id, msg.ofs
        if not 0 <= log_id < len(entries):
            self._log_data_end(endpoint, addr, log_id, offset)
            self._log_error(f"Log request: no log {log_id} ({len(entries)} logs)")
            return
        entry = entries[log_id]
        size = entry.size_bytes
        if entry.current and directory.current is not None and directory.current.path == entry.path:
            size = directory.current.flush()        # this run's log as it is now, on disk
        end = min(offset + msg.count, size)
        if offset >= end:
            self._log_data_end(endpoint, addr, log_id, offset)     # at or past the end
            return
        try:
            file = open(entry.path, "rb")
            file.seek(offset)
        except OSError as exc:
            self._log_data_end(endpoint, addr, log_id, offset)
            self._log_error(f"Log {log_id} unreadable: {exc}")
            return
        self._log_transfers[endpoint.name] = LogTransfer(endpoint, addr, log_id, file, offset, end)
        self._serve_log_transfers()

    def _log_data_end(self, endpoint, addr, log_id: int, offset: int) -> None:
        """LOG_DATA with count 0: nothing (more) at this offset of this log."""
        endpoint.send(self.mav.log_data_encode(log_id & 0xFFFF, offset & 0xFFFFFFFF, 0, _PADDING), addr)

    def _log_request_end(self, endpoint, msg, addr) -> None:
        self._end_log_transfer(endpoint.name)

    def _log_erase(self, endpoint, msg, addr) -> None:
        for name in list(self._log_transfers):
            self._end_log_transfer(name)
        self._log_listing = None
        if self.log_directory is not None:
            self.log_directory.erase()

    def _end_log_transfer(self, name: str) -> None:
        transfer = self._log_transfers.pop(name, None)
        if transfer is not None:
            transfer.file.close()

    def _serve_log_transfers(self) -> None:
        """The next burst of every transfer under way (called from the loop's idle pass)."""
        for name, transfer in list(self._log_transfers.items()):
            try:
                for _ in range(LOG_DATA_BURST):
                    data = transfer.file.read(min(LOG_DATA_BYTES, transfer.end - transfer.offset))
                    if not data:                 # the file got shorter: nothing more to send
                        self._end_log_transfer(name)
                        break
                    transfer.endpoint.send(self.mav.log_data_encode(
                        transfer.log_id, transfer.offset, len(data),
                        data + _PADDING[len(data):]), transfer.address)
                    transfer.offset += len(data)
                    if transfer.offset >= transfer.end:
                        self._end_log_transfer(name)
                        break
            except OSError as exc:
                self._end_log_transfer(name)
                self._log_error(f"Log {transfer.log_id} download failed: {exc}")
