"""Our UDP link's sensor mode (simlink/hil_sensors.py, issue 21): HIL_SENSOR from the sensor
models every step, the magnetometer and barometer at 250 Hz, HIL_GPS at 10 Hz; the scenario's
sensor faults; the datagram as the autopilot decodes it; the estimator's failsafes in the
commander."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.simlink_client import decode_sim_datagram
from autopilot.sitl.inprocess import fly_in_process
from autopilot.vehicle.flight_stack import FlightStack
from params.schema import ParamSchema
from params.store import ParamStore
from simlink.contract.scenario import ScenarioError, load_scenario, parse_scenario
from simlink.contract.wire import FrameParser, Mavlink2Encoder
from simlink.hil_sensors import BARO_FIELDS, IMU_FIELDS, MAG_FIELDS, SensorFrames
from simlink.sensors import isa_altitude_m
from simlink.simulator import Simulator


def resting(**extra):
    scenario = parse_scenario({"name": "rest", "sensors": True, "duration_s": 10.0, **extra})
    sim = Simulator(scenario)
    return sim, SensorFrames(sim)


def test_rates_and_fields_of_the_sensor_mode():
    """IMU every step; magnetometer and barometer every 4 ms (their fields_updated bits only
    then); a GPS fix on every multiple of 100 ms."""
    sim, frames = resting()
    fields, fixes = [], []
    for _ in range(400):
        sensor, fix = frames.read()
        fields.append(sensor.fields_updated)
        if fix is not None:
            fixes.append(fix.time_usec)
        sim.step((0.0,) * 4, False)
    assert all(f & IMU_FIELDS == IMU_FIELDS for f in fields)
    assert [k for k, f in enumerate(fields) if f & (MAG_FIELDS | BARO_FIELDS)] == list(range(0, 400, 4))
    assert fixes == [0, 100_000, 200_000, 300_000]


def test_at_rest_the_sensors_read_gravity_the_field_and_home():
    sim, frames = resting()
    sensor, fix = frames.read()
    assert math.hypot(sensor.xacc, sensor.yacc, sensor.zacc) == pytest.approx(9.81, abs=0.5)
    assert sensor.zacc < -9.0
    assert math.hypot(sensor.xmag, sensor.ymag, sensor.zmag) == pytest.approx(0.482, abs=0.03)
    assert sensor.pressure_alt == pytest.approx(sim.home.altitude_amsl_m, abs=0.5)
    assert isa_altitude_m(sensor.abs_pressure * 100.0) == pytest.approx(sensor.pressure_alt, abs=1e-6)
    assert fix.fix_type == 3 and abs(fix.alt - 488_000) < 3000


def test_one_sample_reading_is_add_then_read():
    """ImuModel.sample (the sensor mode's one reading per step) gives what add() then read()
    give, draw for draw."""
    from simlink.sensors import ImuModel, ImuParams, sensor_generators
    a, b = (ImuModel(ImuParams(), sensor_generators(5)[0], 0.001) for _ in range(2))
    for k in range(300):
        accel, gyro = (0.1 * k, -9.8, 0.01 * k), (0.001 * k, -0.2, 0.3)
        b.add(accel, gyro)
        reading = b.read()
        assert a.sample(accel, gyro) == reading.accel_frd_m_s2 + reading.gyro_frd_rad_s
    b.add(accel, gyro)
    with pytest.raises(ValueError, match="pending"):
        b.sample(accel, gyro)


def test_same_seed_same_readings():
    reads = []
    for seed in (7, 7, 8):
        sim, frames = resting(seed=seed)
        out = []
        for _ in range(50):
            out.append(frames.read())
            sim.step((0.0,) * 4, False)
        reads.append(out)
    assert reads[0] == reads[1] and reads[0] != reads[2]


@pytest.mark.parametrize("fault, check", [
    ({"sensor": "imu", "kind": "nan"}, lambda s, f, s0: math.isnan(s.xgyro) and math.isnan(s.zacc)),
    ({"sensor": "imu", "kind": "stuck"}, lambda s, f, s0: (s.xacc, s.zgyro) == (s0.xacc, s0.zgyro)),
    ({"sensor": "imu", "kind": "saturate"},
     lambda s, f, s0: abs(s.xgyro) == math.radians(2000.0) and abs(s.zacc) == 16.0 * 9.80665),
    ({"sensor": "gps", "kind": "loss"}, lambda s, f, s0: f is None),
    ({"sensor": "baro", "kind": "step", "value_m": 5.0},
     lambda s, f, s0: s.pressure_alt - s0.pressure_alt > 4.5),
])
def test_sensor_faults_of_the_scenario(fault, check):
    """Each fault from its t_s for its duration_s, on what the link reports."""
    sim, frames = resting(sensor_faults=[{"t_s": 0.2, "duration_s": 0.3, **fault}])
    seen = {}
    for _ in range(700):
        t = sim.time_s
        sensor, fix = frames.read()
        if abs(t - 0.2) < 1e-9:
            seen["first"] = (sensor, fix)
        if t < 0.2 and sensor.fields_updated & BARO_FIELDS:
            seen["before"] = sensor
        if abs(t - 0.3) < 1e-9 or abs(t - 0.4) < 1e-9:
            assert check(sensor, fix, seen["first"][0] if fault["kind"] == "stuck" else seen["before"])
        if abs(t - 0.6) < 1e-9:
            assert math.isfinite(sensor.xgyro) and fix is not None            # over
        sim.step((0.0,) * 4, False)


def test_sensor_faults_are_validated():
    with pytest.raises(ScenarioError, match="unknown sensor fault"):
        parse_scenario({"name": "x", "sensor_faults": [{"t_s": 1, "sensor": "gps", "kind": "nan"}]})
    with pytest.raises(ScenarioError, match="unknown key"):
        parse_scenario({"name": "x", "sensor_faults": [{"t_s": 1, "sensor": "gps", "kind": "loss", "x": 1}]})
    fault = parse_scenario({"name": "x", "sensor_faults": [{"t_s": 1, "sensor": "gps", "kind": "loss"}]}
                           ).sensor_faults[0]
    assert fault.active(1e6) and not fault.active(0.5)        # no duration: to the end


def test_the_datagram_decodes_to_what_was_read():
    """HIL_SENSOR alone most steps (the direct decoder), with HIL_GPS when a fix is due (the
    general parser and pymavlink); the GPS reading has the fix's fields."""
    sim, frames = resting()
    enc, parser = Mavlink2Encoder(1, 0), FrameParser()
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    # (the fix is drawn by read(): a twin with the same seed reads the same)
    twin_sim, twin = resting()
    for _ in range(101):
        state, sensor, gps, other = decode_sim_datagram(parser, frames.datagram(enc), mav)
        expected, fix = twin.read()
        assert state is None and other == 0
        assert sensor.time_usec == expected.time_usec
        assert sensor.xgyro == pytest.approx(expected.xgyro, rel=1e-6)       # float32 on the wire
        if fix is None:
            assert gps is None
        else:
            assert (gps.lat, gps.lon, gps.alt, gps.vn, gps.ve, gps.vd, gps.fix_type) == (
                fix.lat, fix.lon, fix.alt, fix.vn, fix.ve, fix.vd, fix.fix_type)
        sim.step((0.0,) * 4, False)
        twin_sim.step((0.0,) * 4, False)
    assert enc.seq == 101 + 2          # one sequence number per frame (HIL_GPS at 0 and 100 ms)


@pytest.mark.parametrize("faults", [[], [{"t_s": 0.15, "duration_s": 0.1, "sensor": "gps", "kind": "loss"},
                                      {"t_s": 0.05, "duration_s": 0.1, "sensor": "imu", "kind": "stuck"}]])
def test_background_work_gives_the_same_datagrams(faults):
    """The server's background() between a step's datagram and the step (the next readings'
    noise, the GPS truth and the next fix, its HIL_GPS frame packed ahead) changes no byte of
    any datagram, the reports after the flight included; a flight moving on its motors."""
    def fly(ahead):
        scenario = parse_scenario({"name": "climb", "sensors": True, "airborne": True,
                                   "duration_s": 1.0, "sensor_faults": faults})
        sim = Simulator(scenario)
        frames, enc = SensorFrames(sim), Mavlink2Encoder(1, 0)
        out = []
        for k in range(450):
            out.append(frames.datagram(enc))
            if ahead:
                frames.background(enc)
                sim.background()
            sim.step((0.6 + 0.001 * (k % 7), 0.62, 0.6, 0.61), True)
        return out, frames.truth_biases(), frames.gps_fixes, sim.flight_sha256()
    plain, ahead = fly(False), fly(True)
    assert plain[0] == ahead[0]
    assert plain[1:] == ahead[1:]
    assert sum(len(d) > 100 for d in plain[0]) == 5 - bool(faults)     # HIL_GPS at 0..400 ms


def test_sensor_flight_is_deterministic_and_the_state_flight_unchanged():
    """In process, 0.3 s of takeoff-hold on the sensors: the same seed flies the same
    trajectory, another seed another; the state source is untouched by the sensor mode."""
    def fly(seed, sensors):
        scenario = replace(load_scenario("takeoff-hold", seed=seed), duration_s=0.3)
        store = ParamStore(ParamSchema.load())
        store.set("SYS_EST_SRC", int(sensors))
        sim, stack = fly_in_process(scenario, store, sensors=sensors)
        return sim.flight_sha256(), stack
    a, stack = fly(3, True)
    assert stack.estimate_source == "sensors" and stack.estimator.estimate is not None
    assert a == fly(3, True)[0] and a != fly(4, True)[0]
    assert fly(3, False)[0] != a


# -- the commander's side --------------------------------------------------------------------

def _flying_stack():
    store = ParamStore(ParamSchema.load())
    store.set("SYS_EST_SRC", 1)
    scenario = parse_scenario({"name": "hover", "sensors": True, "airborne": True, "duration_s": 0.3,
                               "initial": {"position_ned_m": [0, 0, -3.0]},
                               "setpoints": [{"t_s": 0.0, "mode": "position", "altitude_m": 3.0}]})
    sim, stack = fly_in_process(scenario, store)
    return stack


@pytest.mark.parametrize("fault, cause", [("gps", "gps lost"), ("imu", "imu failure")])
def test_a_position_or_attitude_fault_in_flight_lands_level(fault, cause):
    stack = _flying_stack()
    commander = stack.commander
    assert commander.armed and commander.failsafe is None
    commander.on_estimator_faults(frozenset({fault}))
    assert commander.failsafe == cause and commander.mode == "land"
    sp = commander.update(commander.now_us + 1000, stack.last_estimate)
    assert sp.mode == "attitude" and (sp.roll_rad, sp.pitch_rad) == (0.0, 0.0)
    assert sp.altitude_m < stack.last_estimate.altitude_m + 0.01           # coming down
    texts = [e.text for e in stack.events]
    assert any(t.startswith(("GPS lost", "IMU failure")) for t in texts)


def test_a_baro_fault_warns_and_arming_is_denied_while_a_fault_lasts():
    stack = _flying_stack()
    commander = stack.commander
    commander.on_estimator_faults(frozenset({"baro"}))
    assert commander.failsafe is None and commander.mode == "mission"
    assert "Baro fault: height from GPS" in [e.text for e in stack.events]
    commander.disarm(force=True)
    assert commander.arm() != 0 and not commander.armed
    commander.on_estimator_faults(frozenset())
    assert commander.arm() == 0


def test_state_source_with_sensor_frames_says_why_it_cannot_fly():
    """SYS_EST_SRC 0 while the simulator serves its sensor mode: motors off, and why."""
    store = ParamStore(ParamSchema.load())
    store.set("SYS_EST_SRC", 0)
    stack = FlightStack(store, load_scenario("takeoff-hold"))
    sim, frames = resting()
    sensor, _ = frames.read()
    reply = stack.handle_sim_frame(None, sensor)
    assert reply.controls[:4] == (0.0,) * 4 and reply.mode == 0
    assert "SYS_EST_SRC is 0 (state)" in stack.events[-1].text
