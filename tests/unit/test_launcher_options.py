"""quad-sitl's wait mode for the lockstep peers: --busy-poll-ms, $QUAD_SITL_BUSY_POLL_MS, the
default for each kind of flight, and bad values refused before anything starts."""

from __future__ import annotations

import math

import pytest

from autopilot.sitl.launcher import BUSY_POLL_ENV, SitlError, _busy_poll_ms, main


@pytest.fixture
def no_env(monkeypatch):
    monkeypatch.delenv(BUSY_POLL_ENV, raising=False)
    return monkeypatch


def test_unpaced_scripted_flights_spin_paced_and_gcs_sessions_sleep(no_env):
    assert _busy_poll_ms(None, speed=0.0, keep_running=False) == 1.0
    assert _busy_poll_ms(None, speed=1.0, keep_running=False) == 0.0
    assert _busy_poll_ms(None, speed=0.0, keep_running=True) == 0.0


def test_the_option_wins_over_the_environment_which_wins_over_the_default(no_env):
    no_env.setenv(BUSY_POLL_ENV, "0")
    assert _busy_poll_ms(None, speed=0.0, keep_running=False) == 0.0
    assert _busy_poll_ms(2.5, speed=0.0, keep_running=False) == 2.5
    no_env.setenv(BUSY_POLL_ENV, "0.5")
    assert _busy_poll_ms(None, speed=1.0, keep_running=True) == 0.5


@pytest.mark.parametrize("value", [-1.0, math.nan, math.inf])
def test_bad_values_are_refused_with_the_option_named(no_env, value):
    with pytest.raises(SitlError, match="--busy-poll-ms must be a finite number >= 0"):
        _busy_poll_ms(value, speed=0.0, keep_running=False)


def test_a_bad_environment_value_names_the_variable(no_env):
    no_env.setenv(BUSY_POLL_ENV, "fast")
    with pytest.raises(SitlError, match=f"{BUSY_POLL_ENV}='fast' is not a number"):
        _busy_poll_ms(None, speed=0.0, keep_running=False)


def test_the_cli_refuses_a_negative_value_before_starting_anything(no_env, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["--tuner", "fixed", "--busy-poll-ms", "-1", "--out", str(out)]) == 1
    assert "--busy-poll-ms must be a finite number >= 0" in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())      # no flight, no outputs
