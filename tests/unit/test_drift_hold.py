"""The ground-side horizontal hold (autopilot.gcs.drift_hold) and how the session carries its
trim: signs by heading, the limit, bad samples, and a trim that never moves a window's target."""

from __future__ import annotations

import math

import pytest

from autopilot.gcs.drift_hold import GRAVITY_M_S2, DriftHold, DriftHoldGains
from autopilot.tuning.ground_session import GroundSession, SessionConfig, Target
from autopilot.tuning.tuning_map import native_map
from params.schema import ParamSchema

G = DriftHoldGains()


def test_it_tilts_against_the_drift_by_heading():
    hold = DriftHold()
    hold.update(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)                  # the origin
    roll, pitch = hold.update(0.02, 0.0, 0.0, 0.4, 0.0, 0.0)      # moving north, nose north
    assert pitch == pytest.approx(G.kd_s * 0.4 / GRAVITY_M_S2) and roll == pytest.approx(0.0)
    roll, pitch = hold.update(0.04, 0.0, 0.0, 0.4, 0.0, math.pi / 2)   # north is left: roll right
    assert roll == pytest.approx(G.kd_s * 0.4 / GRAVITY_M_S2) and abs(pitch) < 1e-12
    roll, pitch = hold.update(0.06, 0.0, 2.0, 0.0, 0.0, 0.0)      # 2 m east of the origin: roll left
    assert roll == pytest.approx(-G.kp_s2 * 2.0 / GRAVITY_M_S2) and abs(pitch) < 1e-12


def test_the_velocity_is_the_mean_over_the_steps_period():
    """A sway at the steps' 2 s period moves no trim once 2 s of positions are there; a steady
    drift does (the reported velocity is used only until then)."""
    hold = DriftHold()
    sway = [(k * 0.02, 0.0, 0.1 * math.sin(math.pi * k * 0.02), 0.1 * math.pi * math.cos(math.pi * k * 0.02))
            for k in range(400)]                                  # 8 s, east sway ±0.1 m
    trims = [hold.update(t, 0.0, e, 0.0, ve, 0.0) for t, e, ve in ((s[0], s[2], s[3]) for s in sway)]
    assert abs(trims[10][0]) > 0.01                                 # before 2 s: the raw velocity
    assert max(abs(r) for r, _ in trims[150:]) < 0.002              # after: only kp x (<= 0.1 m)
    drift = DriftHold()
    for k in range(200):
        roll, pitch = drift.update(k * 0.02, 0.3 * k * 0.02, 0.0, 0.0, 0.0, 0.0)   # 0.3 m/s north
    assert pitch > 0.5 * G.kd_s * 0.3 / GRAVITY_M_S2


def test_the_tilt_is_limited_and_a_bad_sample_changes_nothing():
    hold = DriftHold()
    hold.update(0.0, 5.0, 5.0, 0.0, 0.0, 0.0)
    trim = hold.update(0.02, 500.0, -300.0, 20.0, -20.0, 0.3)
    assert math.hypot(*trim) * GRAVITY_M_S2 == pytest.approx(G.accel_max_m_s2)
    assert hold.update(0.04, math.nan, 0.0, 0.0, 0.0, 0.0) == trim
    assert hold.update(0.01, 0.0, 0.0, 0.0, 0.0, 0.0) == trim        # older than the last
    assert hold.origin == (5.0, 5.0)


def test_a_tuned_axis_takes_the_trim_at_its_next_step_the_others_at_once():
    schema = ParamSchema.load()
    tuning_map = native_map(schema).select(("roll",))
    gains = {"roll": tuple(float(schema[n].default) for n in tuning_map.axis("roll").params)}
    session = GroundSession(SessionConfig.from_schema(("roll",), 10.0, schema), tuning_map, gains,
                            1000, Target(0.0, 0.0, 0.5, 10.0))
    clock = [1000]

    def fly_until(condition) -> None:
        """A vehicle that flies every target at once (and echoes it) until ``condition``."""
        for _ in range(5000):
            if condition():
                return
            clock[0] += 4
            target = session.target()
            session.on_attitude(clock[0], target.roll_rad, target.pitch_rad, target.yaw_rad, (0.0,) * 3)
            session.on_attitude_target(clock[0], target.roll_rad, target.pitch_rad, target.yaw_rad, 0.5)
            for axis in session.take_writes():
                session.gains_written(axis)
        raise AssertionError("the condition never came")

    fly_until(lambda: session.target().roll_rad != 0.0)     # the first step, +A/2
    first = session.target().roll_rad
    session.set_trim(0.01, -0.02)
    assert session.target().roll_rad == first                # the window keeps its target
    assert session.target().pitch_rad == -0.02               # not tuned here: at once
    fly_until(lambda: session.target().roll_rad != first)
    assert session.target().roll_rad == pytest.approx(0.01 - first)    # -A/2 about the trim
