"""The log protocol (autopilot/mavlink/log_handler.py) through GroundLinks' dispatch, with a
recording endpoint: listing, download in 90-byte LOG_DATA, the log being written, ranges,
a missing id, bad offsets, requests during a download, LOG_REQUEST_END, LOG_ERASE."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.logger.log_directory import LogDirectory
from autopilot.mavlink.gcs_link import GroundLinks
from autopilot.mavlink.log_handler import LOG_DATA_BURST
from autopilot.vehicle.flight_stack import FlightStack
from params.schema import ParamSchema
from params.store import ParamStore

GCS = ("127.0.0.1", 14550)
FLIGHTS = (bytes(range(256)) * 3, b"second flight" * 40)      # 768 and 520 bytes


class RecordingEndpoint:
    """An endpoint that keeps what the links send and hands them what a GCS sent."""

    def __init__(self, name: str = "gcs"):
        self.name = name
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.sent: list = []
        self.inbox: list = []
        self._gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self._parser = mavlink.MAVLink(None)

    def send(self, msg, address=None) -> None:
        # through the wire format, as a GCS would see it
        self.sent += self._parser.parse_buffer(msg.pack(self.mav)) or []

    def receive(self, now_wall):
        out, self.inbox = self.inbox, []
        return out

    def request(self, msg) -> None:
        self.inbox += [(m, GCS) for m in self._gcs.parse_buffer(msg.pack(self._gcs)) or []]

    def take(self, kind: str) -> list:
        found = [m for m in self.sent if m.get_type() == kind]
        self.sent = [m for m in self.sent if m.get_type() != kind]
        return found


@pytest.fixture
def vehicle(tmp_path):
    """Links over a log directory with two earlier flights and this run's log being written."""
    directory = LogDirectory(tmp_path)
    for payload in FLIGHTS:
        directory.open_current().write(payload)
        directory.close()
    directory.open_current().write(b"now" * 100)
    store = ParamStore(ParamSchema.load())
    endpoint = RecordingEndpoint()
    links = GroundLinks(FlightStack(store), store, [endpoint], 1)
    links.log_directory = directory
    yield links, endpoint, directory
    directory.close()


def ask(links, endpoint, msg, now: float = 0.0) -> None:
    endpoint.request(msg)
    links.poll(endpoint, now)


def download(links, endpoint, log_id: int, ofs: int = 0, count: int = 0xFFFFFFFF) -> bytes:
    ask(links, endpoint, endpoint.mav.log_request_data_encode(1, 1, log_id, ofs, count))
    for _ in range(1000):
        if not links._log_transfers:
            break
        links._serve_log_transfers()
    chunks = endpoint.take("LOG_DATA")
    assert all(c.id == log_id and c.count <= 90 for c in chunks)
    assert [c.ofs for c in chunks] == list(range(ofs, ofs + 90 * len(chunks), 90))
    return b"".join(bytes(c.data[:c.count]) for c in chunks)


def test_the_list_is_oldest_first_with_this_run_last(vehicle):
    links, endpoint, _ = vehicle
    ask(links, endpoint, endpoint.mav.log_request_list_encode(1, 1, 0, 0xFFFF))
    entries = endpoint.take("LOG_ENTRY")
    assert [(e.id, e.num_logs, e.last_log_num, e.size) for e in entries] == [
        (0, 3, 2, 768), (1, 3, 2, 520), (2, 3, 2, 300)]
    assert all(e.time_utc > 0 for e in entries)


def test_a_range_is_clamped_to_the_logs_there_are(vehicle):
    links, endpoint, _ = vehicle
    ask(links, endpoint, endpoint.mav.log_request_list_encode(1, 1, 1, 1))
    assert [(e.id, e.last_log_num) for e in endpoint.take("LOG_ENTRY")] == [(1, 1)]
    ask(links, endpoint, endpoint.mav.log_request_list_encode(1, 1, 7, 9))
    assert [e.id for e in endpoint.take("LOG_ENTRY")] == [2]


def test_no_logs_is_one_entry_saying_none(tmp_path):
    store = ParamStore(ParamSchema.load())
    endpoint = RecordingEndpoint()
    links = GroundLinks(FlightStack(store), store, [endpoint], 1)     # no log directory
    ask(links, endpoint, endpoint.mav.log_request_list_encode(1, 1, 0, 0xFFFF))
    assert [(e.id, e.num_logs, e.size) for e in endpoint.take("LOG_ENTRY")] == [(0, 0, 0)]
    links.log_directory = LogDirectory(tmp_path)                          # an empty one
    ask(links, endpoint, endpoint.mav.log_request_list_encode(1, 1, 0, 0xFFFF))
    assert [e.num_logs for e in endpoint.take("LOG_ENTRY")] == [0]


def test_each_log_downloads_whole_in_90_byte_chunks(vehicle):
    links, endpoint, _ = vehicle
    ask(links, endpoint, endpoint.mav.log_request_list_encode(1, 1, 0, 0xFFFF))
    assert download(links, endpoint, 0) == FLIGHTS[0]
    assert download(links, endpoint, 1) == FLIGHTS[1]
    assert download(links, endpoint, 2) == b"now" * 100
    # a part: from an offset, for a count (not a multiple of 90)
    assert download(links, endpoint, 0, ofs=180, count=100) == FLIGHTS[0][180:280]


def test_the_log_being_written_is_served_as_far_as_it_is_written(vehicle):
    links, endpoint, directory = vehicle
    ask(links, endpoint, endpoint.mav.log_request_list_encode(1, 1, 0, 0xFFFF))
    directory.current.write(b"more" * 10)       # after the listing, not flushed yet
    assert download(links, endpoint, 2) == b"now" * 100 + b"more" * 10


def test_data_before_any_list_is_served(vehicle):
    links, endpoint, _ = vehicle
    assert download(links, endpoint, 1) == FLIGHTS[1]


def test_a_missing_log_gets_an_error_not_silence(vehicle):
    links, endpoint, _ = vehicle
    ask(links, endpoint, endpoint.mav.log_request_data_encode(1, 1, 7, 0, 90))
    answer = endpoint.take("LOG_DATA")
    assert [(m.id, m.ofs, m.count) for m in answer] == [(7, 0, 0)]
    assert any("no log 7" in e.text for e in links.stack.events)
    # a flood of them: one STATUSTEXT a second, every request answered
    links.stack.events.clear()
    for k in range(20):
        ask(links, endpoint, endpoint.mav.log_request_data_encode(1, 1, 0xFFFF, k, 90), now=0.5)
    assert len(endpoint.take("LOG_DATA")) == 20
    assert len(links.stack.events) == 0


@pytest.mark.parametrize("ofs, count", [(768, 90), (0xFFFFFFFF, 0xFFFFFFFF), (5000, 1), (0, 0)])
def test_an_offset_past_the_end_or_no_count_is_the_end_of_the_log(vehicle, ofs, count):
    links, endpoint, _ = vehicle
    ask(links, endpoint, endpoint.mav.log_request_data_encode(1, 1, 0, ofs, count))
    assert [(m.id, m.ofs, m.count) for m in endpoint.take("LOG_DATA")] == [(0, ofs, 0)]
    assert not links._log_transfers


def test_a_new_request_replaces_the_download_and_end_stops_it(vehicle):
    links, endpoint, directory = vehicle
    directory.current.write(b"x" * (90 * LOG_DATA_BURST * 3))      # a long log: 3 bursts
    ask(links, endpoint, endpoint.mav.log_request_data_encode(1, 1, 2, 0, 0xFFFFFFFF))
    assert len(endpoint.take("LOG_DATA")) == LOG_DATA_BURST        # the first burst, at once
    assert download(links, endpoint, 1) == FLIGHTS[1]             # log 2's transfer is gone
    # a list request during a download is answered and leaves the download going
    ask(links, endpoint, endpoint.mav.log_request_data_encode(1, 1, 2, 0, 0xFFFFFFFF))
    ask(links, endpoint, endpoint.mav.log_request_list_encode(1, 1, 0, 0xFFFF))
    assert len(endpoint.take("LOG_ENTRY")) == 3 and links._log_transfers
    ask(links, endpoint, endpoint.mav.log_request_end_encode(1, 1))
    assert not links._log_transfers
    assert len(endpoint.take("LOG_DATA")) == LOG_DATA_BURST
    links._serve_log_transfers()
    assert endpoint.take("LOG_DATA") == []


def test_erase_deletes_the_earlier_logs_and_keeps_this_one(vehicle):
    links, endpoint, directory = vehicle
    ask(links, endpoint, endpoint.mav.log_request_data_encode(1, 1, 0, 0, 0xFFFFFFFF))
    ask(links, endpoint, endpoint.mav.log_erase_encode(1, 1))
    assert not links._log_transfers
    endpoint.take("LOG_DATA")
    ask(links, endpoint, endpoint.mav.log_request_list_encode(1, 1, 0, 0xFFFF))
    assert [(e.id, e.num_logs, e.size) for e in endpoint.take("LOG_ENTRY")] == [(0, 1, 300)]
    assert download(links, endpoint, 0) == b"now" * 100
    assert not (directory.archive_dir / "flight-0001.ulg").exists()


def test_a_log_gone_from_disk_is_an_error_not_a_crash(vehicle):
    links, endpoint, directory = vehicle
    ask(links, endpoint, endpoint.mav.log_request_list_encode(1, 1, 0, 0xFFFF))
    endpoint.take("LOG_ENTRY")
    (directory.archive_dir / "flight-0001.ulg").unlink()     # behind the vehicle's back
    ask(links, endpoint, endpoint.mav.log_request_data_encode(1, 1, 0, 0, 90))
    assert [(m.id, m.count) for m in endpoint.take("LOG_DATA")] == [(0, 0)]
    assert any("unreadable" in e.text for e in links.stack.events)
