"""The single-vehicle fast paths are bit-identical to the reference code they replace.

The lockstep SITL's speed comes partly from hand-unrolled scalar code (``ScalarRk4``, the
simulator's ``measure`` with shared trigonometry). These tests hold them to the generic
code exactly — equal floats, equal MAVLink bytes — not approximately: the SITL's
determinism and its bit-identity with the in-process runner rest on it.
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
from simlink.dynamics import PlantConstants, ScalarRk4
from simlink.geodesy import EARTH_RADIUS_M, Home, geodetic_e7_to_ned, ned_to_geodetic_e7
from simlink.scenario import load_scenario
from simlink.simulator import (EARTH_FIELD_NED_GAUSS, GRAVITY_STD_M_S2, HIL_SENSOR_ALL_FIELDS,
                               Simulator, _int16)
from simlink.vehicle import NOMINAL, QuadrotorParams
from simlink.wire import HilSensor, HilStateQuaternion, Mavlink2Encoder

PROP = settings(derandomize=True, database=None, deadline=None, max_examples=300)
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
    ahead = rk4.step(state, tuple(cmd), dt, tuple(wrench), rk4.first_stage(state, tuple(wrench)))
    assert [math.copysign(1.0, v) for v in ahead] == [math.copysign(1.0, v) for v in expected]
    assert ahead == expected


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


def test_scalar_rk4_over_a_long_trajectory():
    # 5000 chained steps with a varying command: any difference would compound
    const = PlantConstants.from_params(NOMINAL)
    fast = ScalarRk4(const)
    rng = np.random.default_rng(3)
    a = b = dyn.hover_state(2.0, const)
    for k in range(5000):
        cmd = tuple(float(v) for v in rng.uniform(250.0, 320.0, 4))
        wrench = (0.8, 0.1, 0.1, 0.02) if 2000 <= k < 2100 else (0.0, 0.0, 0.0, 0.0)
        a = dyn.rk4_step(a, cmd, const, 1e-3, wrench)
        b = fast.step(b, cmd, 1e-3, wrench)
    assert a == b


# --------------------------------------------------------------------------- measure()
def _clamp_int(value, lo, hi):
    """The reference integer clamp (NaN reads as 0)."""
    if value != value:
        return 0
    return int(max(lo, min(hi, round(value))))


def reference_ned_to_geodetic_e7(north_m, east_m, down_m, home):
    lat = home.latitude_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = home.longitude_deg + math.degrees(
        east_m / (EARTH_RADIUS_M * math.cos(math.radians(home.latitude_deg))))
    return (int(round(lat * 1e7)), int(round(lon * 1e7)),
            int(round((home.altitude_amsl_m - down_m) * 1000.0)))


def reference_geodetic_e7_to_ned(lat_e7, lon_e7, alt_mm, home):
    north = math.radians(lat_e7 * 1e-7 - home.latitude_deg) * EARTH_RADIUS_M
    east = (math.radians(lon_e7 * 1e-7 - home.longitude_deg)
            * EARTH_RADIUS_M * math.cos(math.radians(home.latitude_deg)))
    return north, east, home.altitude_amsl_m - alt_mm * 1e-3


@PROP
@given(value=st.one_of(st.floats(allow_infinity=False), st.sampled_from(
    [-32768.5, -32767.5, 32766.5, 32767.5, -0.0, 0.5, -0.5, 1.5])))
def test_int16_clamp_matches_the_reference(value):
    assert _int16(value) == _clamp_int(value, -32768, 32767)
    assert type(_int16(value)) is int


@PROP
@given(ned=st.tuples(st.floats(-5e4, 5e4), st.floats(-5e4, 5e4), st.floats(-1e4, 1e4)),
       home=st.sampled_from([Home(), Home(-33.9, 151.2, 5.0), Home(64.1, -21.9, 30.0)]))
def test_geodesy_with_cached_home_terms_matches_the_reference(ned, home):
    e7 = ned_to_geodetic_e7(*ned, home)
    assert e7 == reference_ned_to_geodetic_e7(*ned, home)
    assert all(type(v) is int for v in e7)
    assert geodetic_e7_to_ned(*e7, home) == reference_geodetic_e7_to_ned(*e7, home)


def reference_measure(sim: Simulator):
    """``Simulator.measure`` as first written, on the generic helpers (the reference)."""
    def rotate_ned_to_body(vn, ve, vd):
        phi, theta, psi = sim.state[6], sim.state[7], sim.state[8]
        sphi, cphi = math.sin(phi), math.cos(phi)
        sth, cth = math.sin(theta), math.cos(theta)
        spsi, cpsi = math.sin(psi), math.cos(psi)
        x = cth * cpsi * vn + cth * spsi * ve - sth * vd
        y = ((sphi * sth * cpsi - cphi * spsi) * vn + (sphi * sth * spsi + cphi * cpsi) * ve
             + sphi * cth * vd)
        z = ((cphi * sth * cpsi + sphi * spsi) * vn + (cphi * sth * spsi - sphi * cpsi) * ve
             + cphi * cth * vd)
        return x, y, z

    s = sim.state
    n = sim._noise()
    roll, pitch, yaw = s[6] + n[3], s[7] + n[4], s[8] + n[5]
    quat = dyn.euler_to_quaternion(roll, pitch, yaw)
    p, q, r = dyn.euler_rates_to_body_rates(s[6], s[7], s[9], s[10], s[11])
    p, q, r = p + n[9], q + n[10], r + n[11]
    lat_e7, lon_e7, alt_mm = reference_ned_to_geodetic_e7(s[0] + n[0], s[1] + n[1], s[2] + n[2],
                                                          sim.home)
    if sim.in_contact:
        fx, fy, fz = rotate_ned_to_body(0.0, 0.0, -sim.const.g)
    else:
        thrust = (sim.const.b * (s[12] ** 2 + s[13] ** 2 + s[14] ** 2 + s[15] ** 2)
                  + sim._last_wrench[0])
        fx, fy, fz = 0.0, 0.0, -thrust / sim.const.m
    fx, fy, fz = fx + n[12], fy + n[13], fz + n[14]
    mx, my, mz = rotate_ned_to_body(*EARTH_FIELD_NED_GAUSS)
    alt_amsl = sim.home.altitude_amsl_m - s[2]
    pressure_hpa = 1013.25 * (1.0 - 2.25577e-5 * alt_amsl) ** 5.25588
    mg = 1000.0 / GRAVITY_STD_M_S2
    t = sim.time_usec
    hsq = HilStateQuaternion(
        t, quat, p, q, r, lat_e7, lon_e7, alt_mm,
        _clamp_int((s[3] + n[6]) * 100.0, -32768, 32767),
        _clamp_int((s[4] + n[7]) * 100.0, -32768, 32767),
        _clamp_int((s[5] + n[8]) * 100.0, -32768, 32767),
        0, 0,
        _clamp_int(fx * mg, -32768, 32767), _clamp_int(fy * mg, -32768, 32767),
        _clamp_int(fz * mg, -32768, 32767))
    sensor = HilSensor(t, fx, fy, fz, p, q, r, mx, my, mz, pressure_hpa, 0.0, alt_amsl,
                       15.0 - 0.0065 * alt_amsl, HIL_SENSOR_ALL_FIELDS, 0)
    return hsq, sensor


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


# --------------------------------------------------------------------------- controller
def reference_mix(mixer, thrust_n, roll_nm, pitch_nm, yaw_nm):
    """QuadMixer.mix as first written (min/max clamps); returns (motors, status)."""
    from autopilot.mixer import MixerStatus
    c = thrust_n * mixer._thrust_scale
    r = roll_nm * mixer._roll_pitch_scale
    p = pitch_nm * mixer._roll_pitch_scale
    y = yaw_nm * mixer._yaw_scale
    spread = max(abs(r), abs(p))
    roll_pitch_limited = spread > 0.5
    if roll_pitch_limited:
        scale = 0.5 / spread
        r *= scale
        p *= scale
        spread = 0.5
    thrust_high = c > 1.0 - spread
    thrust_low = c < spread
    if thrust_high:
        c = 1.0 - spread
    elif thrust_low:
        c = spread
    ar, ap = abs(r), abs(p)
    if y >= 0.0:
        y_max = min(1.0 - (c + ar), c - ap)
        yaw_limited = y > y_max
        if yaw_limited:
            y = max(y_max, 0.0)
    else:
        y_max = min(1.0 - (c + ap), c - ar)
        yaw_limited = -y > y_max
        if yaw_limited:
            y = -max(y_max, 0.0)
    status = MixerStatus(roll_pitch_limited, yaw_limited, thrust_high, thrust_low)
    u = (c + p - y, c - r + y, c - p - y, c + r + y)
    return tuple(min(max(v, 0.0), 1.0) for v in u), status


def reference_update(ctl, est, sp, dt_s):
    """FlightController.update as first written (keyword PID calls, min/max clamps), plus the
    velocity feed-forward: the derivative acts on ``v − v_sp``."""
    from autopilot.control import MIN_TILT_COSINE, ControlOutput, wrap_pi
    roll, pitch, yaw = est.euler_rad
    droll, dpitch, dyaw = est.euler_rate_rad_s
    mixer_status = ctl._mixer_status
    if sp.mode == "position":
        ctl._position_loop(est, sp)
        roll_sp, pitch_sp = ctl._tilt_sp
    else:
        tilt_max = ctl.gains.tilt_max_rad
        roll_sp = max(-tilt_max, min(tilt_max, sp.roll_rad))
        pitch_sp = max(-tilt_max, min(tilt_max, sp.pitch_rad))
        ctl._last_position_us = None
    acc_up = ctl.altitude.update(
        est.altitude_m, sp.altitude_m, dt_s, measurement_rate=-est.velocity_ned_m_s[2] - sp.up_m_s,
        limit=mixer_status.thrust_limited_high or mixer_status.thrust_limited_low)
    if sp.thrust_n is not None:
        thrust_n = sp.thrust_n
    else:
        tilt_cos = max(math.cos(roll) * math.cos(pitch), MIN_TILT_COSINE)
        thrust_n = ctl.airframe.mass_kg * (ctl.airframe.gravity_m_s2 + acc_up) / tilt_cos
    rp_limited = mixer_status.roll_pitch_limited
    torque_roll = ctl.roll.update(roll, roll_sp, dt_s, measurement_rate=droll, limit=rp_limited)
    torque_pitch = ctl.pitch.update(pitch, pitch_sp, dt_s, measurement_rate=dpitch,
                                    limit=rp_limited)
    torque_yaw = ctl.yaw.update(yaw, sp.yaw_rad, dt_s, measurement_rate=dyaw - sp.yaw_rate_rad_s,
                                limit=mixer_status.yaw_limited, error=wrap_pi(sp.yaw_rad - yaw))
    motors, status = reference_mix(ctl.mixer, thrust_n, torque_roll, torque_pitch, torque_yaw)
    ctl.mixer.status = status
    ctl._mixer_status = status
    return ControlOutput(motors, thrust_n, (torque_roll, torque_pitch, torque_yaw),
                         (roll_sp, pitch_sp, sp.yaw_rad), sp.altitude_m, status)


def _bits(values):
    """Floats as their bit patterns (NaN == NaN, -0.0 != 0.0), recursively."""
    if isinstance(values, (tuple, list)):
        return tuple(_bits(v) for v in values)
    if isinstance(values, float):
        return struct.pack("<d", values)
    return values


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_controller_update_equals_the_reference(seed):
    from autopilot.control import ControllerGains, FlightController, FlightSetpoint, VehicleEstimate
    from autopilot.param_store import ParamSchema, ParamStore
    gains = ControllerGains.from_params(ParamStore(ParamSchema.load()).values())
    fast, ref = FlightController(gains, NOMINAL), FlightController(gains, NOMINAL)
    rng = np.random.default_rng(seed)
    specials = [math.nan, -0.0, 0.0, 1.0, -1.0, 3.0, -3.0]
    for k in range(3000):
        def draw(scale):
            return float(specials[rng.integers(len(specials))]) if rng.random() < 0.03 \
                else float(rng.normal(0.0, scale))
        est = VehicleEstimate(k * 1000, (draw(2.0), draw(2.0), -abs(draw(5.0))),
                              (draw(1.0), draw(1.0), draw(1.0)),
                              (draw(0.3), draw(0.3), draw(2.0)), (draw(1.0), draw(1.0), draw(1.0)))
        mode = "position" if (k // 500) % 2 else "attitude"
        thrust = None if rng.random() < 0.8 else abs(draw(10.0))
        # a velocity feed-forward in a third of the steps (offboard velocity set-points)
        ff = (0.0,) * 4 if rng.random() < 0.67 else tuple(draw(1.0) for _ in range(4))
        sp = FlightSetpoint(mode, draw(0.5), draw(0.5), draw(2.0), abs(draw(5.0)), draw(3.0),
                            draw(3.0), thrust, *ff)
        a = fast.update(est, sp, 1e-3)
        b = reference_update(ref, est, sp, 1e-3)
        assert _bits(tuple(a)) == _bits(tuple(b)), k
        assert _bits([p.integrator for p in fast.pids()]) == _bits([p.integrator for p in ref.pids()])
        assert _bits([tuple(p.status) for p in fast.pids()]) == \
            _bits([tuple(p.status) for p in ref.pids()])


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


# --------------------------------------------------------------------------- estimator
def reference_estimate(state, sensor, home):
    """``estimate_from_hil`` as first written, on the generic helpers (the reference)."""
    from autopilot.control import VehicleEstimate
    roll, pitch, yaw = dyn.quaternion_to_euler(*state.attitude_quaternion)
    if sensor is not None:
        p, q, r = sensor.xgyro, sensor.ygyro, sensor.zgyro
    else:
        p, q, r = state.rollspeed, state.pitchspeed, state.yawspeed
    rates = dyn.body_rates_to_euler_rates(roll, pitch, p, q, r)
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
    from autopilot.estimator import estimate_from_hil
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
    from autopilot.flight_stack import LOG_COLUMNS, FlightStack
    from autopilot.param_store import ParamSchema, ParamStore
    scenario = replace(load_scenario("paper-step"), duration_s=0.05)
    stack = FlightStack(ParamStore(ParamSchema.load()), scenario, log_steps=scenario.step_count)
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
