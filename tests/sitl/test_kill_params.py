"""No lost or corrupt params (params/README.md): the autopilot SIGKILLed at random moments while a GCS
sets params back to back; the file always loads strictly, holds the old or the new value of
every param, and the autopilot restarts from it serving the same values. ``tools/kill_params.py``
runs the same loop 100+ times; the checks are in :func:`param_kill_loop.run_kills`."""

from __future__ import annotations

from autopilot.testing.param_kill_loop import run_kills


def test_kill_9_while_setting_params_loses_nothing(procs, tmp_path):
    report = run_kills(procs, tmp_path / "vehicle", kills=10, seed=1)
    print("\n" + report.table())
    assert not report.problems, report.table()
    assert report.kills == report.survived == report.restarts_served == 10
    assert report.sets_echoed >= 10              # a busy param writer was being killed
    assert report.kills_with_set_in_flight >= 3
    assert report.stale_temp_files == 0          # interrupted saves' temp files are discarded
