"""The single-vehicle fast paths are bit-identical to the reference code they replace.

The lockstep SITL's speed comes partly from hand-unrolled scalar code (``ScalarRk4``'s rotor
command, the simulator's ``measure`` with shared trigonometry, the cached geodesy terms).
These tests hold them to the references in the library (``simlink.simulator.reference_measure``,
``simlink.geodesy.reference_*``) exactly — equal floats, equal MAVLink bytes — not approximately: the SITL's
determinism and its bit-identity with the in-process runner rest on it. The PID, mixer,
plant step and controller cascade are checked reference × scalar × batch in
``test_equivalence.py``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simlink import dynamics as dyn
from simlink.airframe import NOMINAL, QuadrotorParams
from simlink.dynamics import PlantConstants, ScalarRk4
from simlink.geodesy import (
    Home,
    geodetic_e7_to_ned,
    ned_to_geodetic_e7,
    reference_geodetic_e7_to_ned,
    reference_ned_to_geodetic_e7,
)
from simlink.scenario import load_scenario
from simlink.simulator import Simulator, _int16, _reference_clamp_int, reference_measure
from simlink.wire import Mavlink2Encoder

PROP = settings(derandomize=True, database=None, deadline=None, max_examples=300)
AIRFRAMES = [NOMINAL, QuadrotorParams(inertia_yy_kg_m2=8.1e-3, mass_kg=0.9),
             NOMINAL.with_variation(1.3, 0.7, (0.8, 1.0, 1.0, 0.9))]


# --------------------------------------------------------------------------- rotor command
@PROP
@given(motors=st.lists(st.one_of(st.floats(-0.5, 1.5), st.sampled_from([-0.0, 0.0, 1.0])),
                       min_size=4, max_size=4),
       airframe=st.sampled_from(AIRFRAMES))
def test_scalar_rotor_command_is_bit_identical(motors, airframe):
    const = PlantConstants.from_params(airframe)
    got = ScalarRk4(const).rotor_command(tuple(motors))
    expected = dyn.rotor_speed_command(tuple(motors), const)
    assert got == expected
    assert [math.copysign(1.0, v) for v in got] == [math.copysign(1.0, v) for v in expected]


# --------------------------------------------------------------------------- measure()
@PROP
@given(value=st.one_of(st.floats(allow_infinity=False), st.sampled_from(
    [-32768.5, -32767.5, 32766.5, 32767.5, -0.0, 0.5, -0.5, 1.5])))
def test_int16_clamp_matches_the_reference(value):
    assert _int16(value) == _reference_clamp_int(value, -32768, 32767)
    assert type(_int16(value)) is int


@PROP
@given(ned=st.tuples(st.floats(-5e4, 5e4), st.floats(-5e4, 5e4), st.floats(-1e4, 1e4)),
       home=st.sampled_from([Home(), Home(-33.9, 151.2, 5.0), Home(64.1, -21.9, 30.0)]))
def test_geodesy_with_cached_home_terms_matches_the_reference(ned, home):
    e7 = ned_to_geodetic_e7(*ned, home)
    assert e7 == reference_ned_to_geodetic_e7(*ned, home)
    assert all(type(v) is int for v in e7)
    assert geodetic_e7_to_ned(*e7, home) == reference_geodetic_e7_to_ned(*e7, home)


def _pair(scenario):
    return Simulator(scenario), Simulator(scenario)


def _same(a, b):
    """Equal values and equal MAVLink bytes (so -0.0 vs 0.0 would show)."""
    ma, mb = a, b
    assert ma == mb
    enc_a, enc_b = Mavlink2Encoder(1, 0), Mavlink2Encoder(1, 0)
    assert enc_a.encode_sim_datagram(*ma) == enc_b.encode_sim_datagram(*mb)


@pytest.mark.parametrize("name", ["paper-step", "takeoff-hold", "ground-idle"])
@pytest.mark.parametrize("noise", [True, False], ids=["noisy", "noise-free"])
def test_measure_is_bit_identical_to_the_reference(name, noise):
    scenario = load_scenario(name)
    if not noise:
        scenario = replace(scenario, noise=replace(scenario.noise, position_m=0.0,
                                                   attitude_rad=0.0, velocity_m_s=0.0,
                                                   rate_rad_s=0.0, accel_m_s2=0.0))
    fast, ref = _pair(scenario)
    rng = np.random.default_rng(5)
    in_contact_seen = airborne_seen = 0
    for k in range(1500):
        _same(fast.measure(), reference_measure(ref))
        in_contact_seen += fast.in_contact
        airborne_seen += not fast.in_contact
        # a command sequence that rests on the ground, lifts off and tilts
        base = 0.0 if k < 300 else (0.62 if k < 900 else 0.5)
        motors = tuple(float(min(max(base + 0.05 * v, 0.0), 1.0)) for v in rng.standard_normal(4))
        fast.step(motors, armed=True)
        ref.step(motors, armed=True)
    assert np.array_equal(fast.record, ref.record)
    if scenario.ground:
        assert in_contact_seen > 0      # the ground-contact branch was compared too
    assert airborne_seen > 0


# --------------------------------------------------------------------------- background work
@pytest.mark.parametrize("name", ["paper-step", "smesc-tune", "takeoff-hold"])
def test_background_work_between_frames_changes_nothing(name):
    """The server runs ``background()`` (record row, noise refill, RK4's first stage) while
    it waits for the autopilot; a simulator stepped without it must give the same frames and
    the same record, bit for bit — here with a mid-flight vehicle change too."""
    from simlink.scenario import PlantChange
    scenario = load_scenario(name)
    scenario = replace(scenario, duration_s=1.5, plant=scenario.plant + (
        PlantChange(0.7, mass_scale=1.2, inertia_scale=0.9, motor_efficiency=(0.8, 1, 1, 1)),))
    served, plain = Simulator(scenario), Simulator(scenario)
    rng = np.random.default_rng(11)
    for k in range(scenario.step_count):
        frame = served.measure()
        served.background()
        _same(frame, plain.measure())
        base = 0.0 if (not scenario.airborne and k < 200) else 0.55
        motors = tuple(float(min(max(base + 0.05 * v, 0.0), 1.0)) for v in rng.standard_normal(4))
        armed = k % 700 != 5            # a disarmed step now and then
        served.step(motors, armed)
        plain.step(motors, armed)
    assert np.array_equal(served.record, plain.record)
    assert served.state == plain.state
