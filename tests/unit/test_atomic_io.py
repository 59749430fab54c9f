"""simlink.contract.atomic_io.write_atomic: the one crash-safe writer (params, missions, keys, results)."""

from __future__ import annotations

import json
import os
import stat

import pytest

from simlink.contract import atomic_io
from simlink.contract.atomic_io import discard_interrupted_writes, write_atomic, write_json_atomic


def test_replaces_the_file_and_leaves_no_temp(tmp_path):
    path = tmp_path / "f.txt"
    path.write_text("old")
    write_atomic(path, "new ü")
    assert path.read_bytes() == "new ü".encode()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.txt"]


def test_mode(tmp_path):
    write_atomic(tmp_path / "key", b"\x01" * 32, mode=0o600)
    write_atomic(tmp_path / "p.params", "x")
    assert stat.S_IMODE(os.stat(tmp_path / "key").st_mode) == 0o600
    assert stat.S_IMODE(os.stat(tmp_path / "p.params").st_mode) == 0o644


@pytest.mark.parametrize("victim", ["replace", "fsync"])
def test_a_failed_write_keeps_the_old_file(tmp_path, monkeypatch, victim):
    path = tmp_path / "f.json"
    write_json_atomic(path, {"a": 1})
    monkeypatch.setattr(os, victim, lambda *a, **k: (_ for _ in ()).throw(OSError("power loss")))
    with pytest.raises(OSError, match="power loss"):
        write_json_atomic(path, {"a": 2})
    monkeypatch.undo()
    assert json.loads(path.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["f.json"]


def test_the_folder_is_fsynced_after_the_rename(tmp_path, monkeypatch):
    synced = []
    real = atomic_io._fsync_dir
    monkeypatch.setattr(atomic_io, "_fsync_dir", lambda d: (synced.append(d), real(d)))
    write_atomic(tmp_path / "f", "x")
    assert synced == [tmp_path]


def test_json_layout(tmp_path):
    write_json_atomic(tmp_path / "a.json", {"b": 1, "a": [1]})
    write_json_atomic(tmp_path / "b.json", {"b": 1, "a": [1]}, indent=1, sort_keys=False)
    assert (tmp_path / "a.json").read_text() == json.dumps({"b": 1, "a": [1]}, indent=2, sort_keys=True)
    assert (tmp_path / "b.json").read_text() == json.dumps({"b": 1, "a": [1]}, indent=1)


def test_discard_interrupted_writes(tmp_path):
    path = tmp_path / "m.json"
    (tmp_path / ".m.json.abc.tmp").write_text("half")
    (tmp_path / ".n.json.abc.tmp").write_text("other")
    assert discard_interrupted_writes(path) == 1
    assert [p.name for p in tmp_path.iterdir()] == [".n.json.abc.tmp"]
