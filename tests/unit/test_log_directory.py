"""The log directory (autopilot/logger/log_directory.py): this run's flight.ulg, the earlier
runs' logs archived in log/ under increasing numbers, the newest kept, erase, listing."""

from __future__ import annotations

from autopilot.logger.log_directory import LogDirectory


def run(directory: LogDirectory, payload: bytes) -> None:
    """One process run: its log opened, written, closed."""
    log = directory.open_current()
    log.write(payload)
    directory.close()


def test_each_run_archives_the_one_before(tmp_path):
    directory = LogDirectory(tmp_path)
    for k in range(3):
        run(directory, bytes([k]) * (10 + k))
    assert (tmp_path / "flight.ulg").read_bytes() == bytes([2]) * 12
    assert (tmp_path / "log" / "flight-0001.ulg").read_bytes() == bytes([0]) * 10
    assert (tmp_path / "log" / "flight-0002.ulg").read_bytes() == bytes([1]) * 11
    # a new process finds the last run's log and archives it at start
    fresh = LogDirectory(tmp_path)
    assert fresh.archive_current() == tmp_path / "log" / "flight-0003.ulg"
    assert not (tmp_path / "flight.ulg").exists()


def test_only_the_newest_are_kept_and_an_empty_log_is_dropped(tmp_path):
    directory = LogDirectory(tmp_path, kept=2)
    for k in range(5):
        run(directory, bytes([k]))
    directory.archive_current()
    names = sorted(p.name for p in (tmp_path / "log").iterdir())
    assert names == ["flight-0004.ulg", "flight-0005.ulg"]
    directory.open_current()          # nothing written
    directory.close()
    assert directory.archive_current() is None and not (tmp_path / "flight.ulg").exists()


def test_entries_list_oldest_first_with_this_run_last_at_its_flushed_size(tmp_path):
    directory = LogDirectory(tmp_path)
    run(directory, b"a" * 5)
    run(directory, b"b" * 7)
    current = directory.open_current()
    current.write(b"c" * 3)           # still in the file's buffer until listed
    entries = directory.entries()
    assert [(e.path.name, e.size_bytes, e.current) for e in entries] == [
        ("flight-0001.ulg", 5, False), ("flight-0002.ulg", 7, False), ("flight.ulg", 3, True)]
    assert (tmp_path / "flight.ulg").read_bytes() == b"ccc"     # the listing flushed it
    assert all(e.time_utc_s > 0 for e in entries)


def test_erase_keeps_the_log_being_written(tmp_path):
    directory = LogDirectory(tmp_path)
    run(directory, b"a")
    run(directory, b"b")
    directory.open_current().write(b"c")
    generation = directory.generation
    assert directory.erase() == 2
    assert directory.generation > generation      # listings taken before are stale
    assert [e.path.name for e in directory.entries()] == ["flight.ulg"]
    directory.close()


def test_stray_files_in_the_archive_are_ignored(tmp_path):
    (tmp_path / "log").mkdir()
    (tmp_path / "log" / "notes.txt").write_text("x")
    (tmp_path / "log" / "flight-12.ulg").write_bytes(b"x")      # not 4 digits
    (tmp_path / "log" / "flight-0007.ulg").mkdir()               # not a file
    directory = LogDirectory(tmp_path)
    assert directory.entries() == []
    run(directory, b"z")
    assert directory.archive_current() == tmp_path / "log" / "flight-0001.ulg"
