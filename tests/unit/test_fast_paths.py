"""The single-vehicle fast paths are bit-identical to the reference code they replace.

The lockstep SITL's speed comes partly from hand-unrolled scalar code (``ScalarRk4``'s rotor
command, the simulator's ``measure`` with shared trigonometry, the cached geodesy terms).
These tests hold them to the references in the library (``simlink.simulator.reference_measure``,
``simlink.contract.geodesy.reference_*``) exactly — equal floats, equal MAVLink bytes — not approximately: the SITL's
determinism and its bit-identity with the in-process runner rest on it. The PID, mixer,
plant step and controller cascade are checked reference × scalar × batch in
``test_equivalence.py``.
"""

from __future__ import annotations

import math
import struct
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simlink import dynamics as dyn
from simlink.contract import frames
from simlink.contract.airframe import NOMINAL, QuadrotorParams
from simlink.contract.geodesy import (
    Home,
    geodetic_e7_to_ned,
    ned_to_geodetic_e7,
    reference_geodetic_e7_to_ned,
    reference_ned_to_geodetic_e7,
)
from simlink.contract.scenario import load_scenario
from simlink.contract.wire import HilSensor, HilStateQuaternion, Mavlink2Encoder
from simlink.dynamics import PlantConstants, ScalarRk4
from simlink.simulator import Simulator, _int16, _reference_clamp_int, reference_measure

PROP = settings(derandomize=True, database=None, deadline=None, max_examples=300)


def _bits(values):
    """Floats as their bit patterns (NaN == NaN, -0.0 != 0.0), recursively."""
    if isinstance(values, (tuple, list)):
        return tuple(_bits(v) for v in values)
    if isinstance(values, float):
        return struct.pack("<d", values)
    return values
AIRFRAMES = [NOMINAL, QuadrotorParams(inertia_yy_kg_m2=8.1e-3, mass_kg=0.9),
             NOMINAL.with_variation(1.3, 0.7, (0.8, 1.0, 1.0, 0.9))]

finite = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)
angle = st.floats(-3.2, 3.2, allow_nan=False, allow_infinity=False)
rotor = st.floats(0.0, 400.0, allow_nan=False, allow_infinity=False)


# --------------------------------------------------------------------------- ScalarRk4
@PROP
@given(pos=st.lists(finite, min_size=6, max_size=6), att=st.lists(angle, min_size=3, max_size=3),
       rates=st.lists(finite, min_size=3, max_size=3),
       rotors=st.lists(rotor, min_size=4, max_size=4), cmd=st.lists(rotor, min_size=4, max_size=4),
       wrench=st.lists(st.floats(-2.0, 2.0), min_size=4, max_size=4),
       airframe=st.sampled_from(AIRFRAMES), dt=st.sampled_from([1e-3, 2e-3, 5e-4]))
def test_scalar_rk4_is_bit_identical_to_rk4_step(pos, att, rates, rotors, cmd, wrench,
                                                airframe, dt):
    state = pos + att + rates + rotors
    const = PlantConstants.from_params(airframe)
    expected = dyn.rk4_step(list(state), tuple(cmd), const, dt, tuple(wrench))
    rk4 = ScalarRk4(const)
    got = rk4.step(state, tuple(cmd), dt, tuple(wrench))
    assert got == expected            # float ==, element by element: bit-identical
    assert [math.copysign(1.0, v) for v in got] == [math.copysign(1.0, v) for v in expected]
    # with the first stage computed ahead (the simulator's background work)
    ahead = rk4.step(state, tuple(cmd), dt, tuple(wrench), rk4.first_stage(state, dt, tuple(wrench)))
    assert [math.copysign(1.0, v) for v in ahead] == [math.copysign(1.0, v) for v in expected]
    assert ahead == expected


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
    from simlink.contract.scenario import PlantChange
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


# --------------------------------------------------------------------------- estimator
def reference_estimate(state, sensor, home):
    """``estimate_from_hil`` as first written, on the generic helpers (the reference)."""
    from autopilot.core.control import VehicleEstimate
    roll, pitch, yaw = frames.quaternion_to_euler(*state.attitude_quaternion)
    if sensor is not None:
        p, q, r = sensor.xgyro, sensor.ygyro, sensor.zgyro
    else:
        p, q, r = state.rollspeed, state.pitchspeed, state.yawspeed
    rates = frames.body_rates_to_euler_rates(roll, pitch, p, q, r)
    position = geodetic_e7_to_ned(state.lat, state.lon, state.alt, home)
    velocity = (state.vx * 0.01, state.vy * 0.01, state.vz * 0.01)
    return VehicleEstimate(state.time_usec, position, velocity, (roll, pitch, yaw), rates)


quat_part = st.one_of(st.floats(-1.2, 1.2), st.sampled_from([-0.0, 0.0, 1.0, -1.0, math.nan,
                                                             math.sqrt(0.5), -math.sqrt(0.5)]))
gyro = st.one_of(st.floats(-20.0, 20.0), st.sampled_from([-0.0, 0.0, math.nan]))
int16 = st.integers(-32768, 32767)


@PROP
@given(quat=st.tuples(quat_part, quat_part, quat_part, quat_part),
       rates=st.tuples(gyro, gyro, gyro), gyros=st.none() | st.tuples(gyro, gyro, gyro),
       lat=st.integers(-900_000_000, 900_000_000), lon=st.integers(-1_800_000_000, 1_800_000_000),
       alt=st.integers(-2**31, 2**31 - 1), vel=st.tuples(int16, int16, int16),
       home=st.sampled_from([Home(), Home(-33.9, 151.2, 5.0), Home(64.1, -21.9, 30.0)]))
def test_estimate_from_hil_is_bit_identical_to_the_helpers(quat, rates, gyros, lat, lon, alt,
                                                           vel, home):
    from autopilot.core.estimator import estimate_from_hil
    state = HilStateQuaternion(123_000, quat, *rates, lat, lon, alt, *vel, 0, 0, 0, 0, 0)
    sensor = None if gyros is None else HilSensor(123_000, 0.0, 0.0, -9.8, *gyros, 0.2, 0.0, 0.4,
                                                  950.0, 0.0, 490.0, 12.0, 0x1FFF)
    try:
        expected = reference_estimate(state, sensor, home)
    except ZeroDivisionError:         # cos(pitch) == 0 exactly: both must raise
        with pytest.raises(ZeroDivisionError):
            estimate_from_hil(state, sensor, home)
        return
    got = estimate_from_hil(state, sensor, home)
    assert type(got) is type(expected)
    assert _bits(tuple(got)) == _bits(tuple(expected))


def test_flight_log_rows_are_the_steps_outputs():
    """The flight stack's log (a flat array grown row by row) holds each step's outputs in
    LOG_COLUMNS order, disarmed steps included, and stops at its capacity."""
    from autopilot.vehicle.flight_stack import LOG_COLUMNS, FlightStack
    from params.schema import ParamSchema
    from params.store import ParamStore
    scenario = replace(load_scenario("paper-step"), duration_s=0.05)
    store = ParamStore(ParamSchema.load())
    store.set("SYS_EST_SRC", 0)          # the state source: sim.measure()'s frames below
    stack = FlightStack(store, scenario, log_steps=scenario.step_count)
    sim = Simulator(scenario)
    expected = []
    for k in range(scenario.step_count + 5):
        state, sensor = sim.measure()
        reply = stack.handle_sim_frame(state, sensor)
        out, sp = stack.last_control, stack.commander.setpoint
        if k % 17 == 3:
            stack.commander.disarm(force=True)     # a disarmed step: zeros but set-points
        elif k % 17 == 4:
            stack.commander.arm()
        if reply.mode:
            expected.append((state.time_usec * 1e-6, *out.attitude_setpoint_rad,
                             out.altitude_setpoint_m, out.thrust_n, *out.torque_frd_nm,
                             *reply.controls[:4], 1.0))
        else:
            expected.append((state.time_usec * 1e-6, sp.roll_rad, sp.pitch_rad, sp.yaw_rad,
                             sp.altitude_m) + (0.0,) * 8 + (0.0,))
        sim.step(reply.controls[:4], bool(reply.mode))
    log = stack.log
    assert log.shape == (scenario.step_count, len(LOG_COLUMNS)) and log.dtype == np.float64
    assert _bits([tuple(map(float, row)) for row in log]) == \
        _bits([tuple(map(float, row)) for row in expected[:scenario.step_count]])
