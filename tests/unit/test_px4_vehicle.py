"""simlink.quad_x and simlink.px4_vehicle: PX4's quad-x motor order and frames on the "+"
dynamics, and what the vehicle reports to PX4 (no sockets: the TCP link is tested in
tests/sitl/test_px4_link.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from simlink import quad_x
from simlink.contract import frames
from simlink.contract.airframe import IRIS
from simlink.contract.scenario import Disturbance, PlantChange, load_scenario
from simlink.px4_vehicle import FIELDS_BARO, FIELDS_DIFF_PRESSURE, FIELDS_IMU, FIELDS_MAG, Px4Vehicle
from simlink.sensors import SensorParams, isa_pressure_pa, noise_free
from simlink.simulator import RECORD_COLUMNS

GROUND = load_scenario("ground-idle")
HOVER = replace(GROUND, ground=False, airborne=True, initial_position_ned_m=(0.0, 0.0, -10.0))
HOVER_CMD = 1.0 / IRIS.thrust_to_weight          # thrust-linear command that holds 1 g
COL = {name: i for i, name in enumerate(RECORD_COLUMNS)}


def test_iris_numbers():
    """Gazebo's iris: 1100 rad/s at full command gives 4 · 5.84e-6 · 1100² = 28.3 N, T/W 1.92."""
    assert IRIS.rotor_speed_max_rad_s == pytest.approx(1100.0)
    assert 4 * IRIS.rotor_thrust_max_n == pytest.approx(28.27, abs=0.01)
    assert HOVER_CMD == pytest.approx(0.52, abs=0.005)
    assert IRIS.drag_coeff_nm_s2 / IRIS.thrust_coeff_n_s2 == pytest.approx(0.06)


def test_motor_order_is_a_permutation_and_its_inverse():
    assert sorted(quad_x.ROTOR_OF_MOTOR) == [0, 1, 2, 3]
    assert all(quad_x.MOTOR_OF_ROTOR[quad_x.ROTOR_OF_MOTOR[m]] == m for m in range(4))
    assert quad_x.rotor_commands((0.1, 0.2, 0.3, 0.4)) == (0.3, 0.1, 0.4, 0.2)


def test_frame_rotations_are_inverse_and_yaw_45_degrees():
    v = (0.3, -1.2, 0.7)
    assert quad_x.body_from_dynamics(*quad_x.dynamics_from_body(*v)) == pytest.approx(v)
    # P's +x (rotor 1, driven by PX4's motor 3) is the front-left arm of the X
    fx, fy, _ = quad_x.body_from_dynamics(1.0, 0.0, 0.0)
    assert math.degrees(math.atan2(fy, fx)) == pytest.approx(-45.0)
    for euler in [(0.0, 0.0, 0.0), (0.2, -0.1, 1.0), (-0.4, 0.3, -2.5)]:
        q_b = quad_x.body_quaternion(*quad_x.dynamics_euler(*euler))
        assert frames.quaternion_to_euler(*q_b) == pytest.approx(euler)
    assert quad_x.dynamics_euler(0.0, 0.0, 0.0)[2] == pytest.approx(-math.pi / 4)


def body_rates_after(motor_deltas, steps=5):
    """True body rates (FRD) of the hovering X after ``steps`` lockstep steps with PX4's
    motors at hover + ``motor_deltas``."""
    vehicle = Px4Vehicle(HOVER)
    cmd = [HOVER_CMD + d for d in motor_deltas]
    for _ in range(steps):
        vehicle.advance(cmd, True)
    truth = vehicle.ground_truth()
    return np.array([truth.rollspeed, truth.pitchspeed, truth.yawspeed])


@pytest.mark.parametrize("axis, deltas", [
    # roll right: the left motors (2 rear-left, 3 front-left) up, the right ones down
    (0, (-0.05, +0.05, +0.05, -0.05)),
    # pitch up: the front motors (1, 3) up
    (1, (+0.05, -0.05, +0.05, -0.05)),
    # yaw right: the counter-clockwise motors (1, 2) up: their drag turns the body clockwise
    (2, (+0.05, +0.05, -0.05, -0.05)),
])
def test_px4_motor_patterns_turn_the_body_about_the_right_axis(axis, deltas):
    rates = body_rates_after(deltas)
    assert rates[axis] > 0.01
    others = np.delete(rates, axis)
    assert np.abs(others).max() < 1e-3 * rates[axis]


def test_at_rest_the_sensors_read_gravity_home_pressure_and_the_earth_field():
    vehicle = Px4Vehicle(GROUND)
    sensors = []
    for _ in range(250):                               # 1 s
        vehicle.advance((0.0,) * 16, False)
        sensors.append(vehicle.hil_sensor())
    acc = np.array([(s.xacc, s.yacc, s.zacc) for s in sensors])
    gyro = np.array([(s.xgyro, s.ygyro, s.zgyro) for s in sensors])
    # the readings average to truth + the current bias (its walk moves it by ~0.006 m/s² in 1 s)
    np.testing.assert_allclose(acc.mean(axis=0) - vehicle.imu.accel_bias_frd_m_s2, (0.0, 0.0, -9.80665), atol=0.02)
    np.testing.assert_allclose(gyro.mean(axis=0) - vehicle.imu.gyro_bias_frd_rad_s, 0.0, atol=3e-3)
    assert np.linalg.norm(acc.mean(axis=0)) == pytest.approx(9.80665, abs=0.5)
    assert acc.std(axis=0).min() > 0.05               # never constant: PX4 rejects that
    assert np.mean([s.pressure_alt for s in sensors]) == pytest.approx(488.0, abs=0.1)
    assert np.mean([s.abs_pressure for s in sensors]) == pytest.approx(isa_pressure_pa(488.0) / 100.0, abs=0.01)
    mag = np.array([(s.xmag, s.ymag, s.zmag) for s in sensors]).mean(axis=0)
    assert np.linalg.norm(mag) == pytest.approx(0.482, abs=0.02)
    assert [s.time_usec for s in sensors[:3]] == [1_004_000, 1_008_000, 1_012_000]


def test_imu_every_step_mag_and_baro_at_50_hz_no_airspeed():
    """PX4 publishes what fields_updated flags: the IMU every step, mag and baro at 50 Hz (as
    PX4's own sim sensors and Gazebo's iris: not 250 Hz, which costs PX4 work per step for
    nothing), the first message everything; never differential pressure (no airspeed sensor)."""
    vehicle = Px4Vehicle(GROUND)
    sensors = []
    for _ in range(250):
        vehicle.advance((0.0,) * 16, False)
        sensors.append(vehicle.hil_sensor())
    full = FIELDS_IMU | FIELDS_MAG | FIELDS_BARO
    assert (FIELDS_IMU, FIELDS_MAG, FIELDS_BARO) == (0x3F, 0x1C0, 0x1A00)
    assert {s.fields_updated for s in sensors} == {FIELDS_IMU, full}
    flagged = [s.time_usec for s in sensors if s.fields_updated == full]
    assert flagged == [1_004_000] + list(range(1_020_000, 2_000_001, 20_000))
    assert not any(s.fields_updated & FIELDS_DIFF_PRESSURE for s in sensors)
    # an unflagged message repeats the last reading
    assert (sensors[1].xmag, sensors[1].abs_pressure) == (sensors[0].xmag, sensors[0].abs_pressure)
    assert sensors[4].xmag != sensors[3].xmag                      # 1 020 000: a new reading
    with pytest.raises(ValueError, match="whole number"):
        Px4Vehicle(GROUND, sensors=SensorParams(mag=replace(SensorParams().mag, rate_hz=100.0)))


def test_gps_at_10_hz_near_home():
    vehicle = Px4Vehicle(GROUND)
    fixes = []
    for _ in range(500):                               # 2 s
        vehicle.advance((0.0,) * 16, False)
        fix = vehicle.gps_fix()
        if fix is not None:
            fixes.append(fix)
    assert [f.time_usec for f in fixes] == list(range(1_100_000, 3_000_001, 100_000))
    assert all(abs(f.lat - 473977420) < 200 and abs(f.lon - 85455940) < 300 for f in fixes)  # < 2.3 m
    assert all(abs(f.alt - 488000) < 3000 for f in fixes)


def test_noise_free_sensors_are_never_served():
    with pytest.raises(ValueError, match="PX4 rejects constant sensors"):
        Px4Vehicle(GROUND, sensors=noise_free())
    with pytest.raises(ValueError, match="not a multiple"):
        Px4Vehicle(GROUND, hil_period_us=4500)


def test_same_seed_same_flight_other_seed_other_sensors():
    def fly(seed):
        vehicle = Px4Vehicle(replace(HOVER, seed=seed))
        out = []
        for k in range(100):
            vehicle.advance([HOVER_CMD + 0.01 * math.sin(0.1 * k)] * 4, True)
            out.append(tuple(vehicle.hil_sensor()))
        return out, vehicle.flight_sha256()
    first, again, other = fly(1), fly(1), fly(2)
    assert first == again
    assert first[0] != other[0]
    assert first[1] == other[1]                        # the plant has no noise: same trajectory


def test_scenario_torques_efficiencies_and_attitude_are_read_in_the_x_body_frame():
    """A roll-torque pulse written for the X vehicle rolls it (not pitch); the truth record is
    the X body's, in PX4's motor order."""
    scenario = replace(HOVER, disturbances=(Disturbance(t_s=0.0, duration_s=0.05, roll_nm=0.2),),
                       initial_euler_rad=(0.0, 0.0, 0.3))
    vehicle = Px4Vehicle(scenario)
    for _ in range(25):
        vehicle.advance([HOVER_CMD] * 4, True)
    record = vehicle.record
    assert record[0, COL["yaw_rad"]] == pytest.approx(0.3)
    assert record[-1, COL["roll_rad"]] > 1e-3
    # the dynamics integrate Euler angles (the paper's model): the cross-coupling is second order
    assert abs(record[-1, COL["pitch_rad"]]) < 1e-3 * record[-1, COL["roll_rad"]]
    assert record[0, COL["dist_roll_nm"]] == pytest.approx(0.2)
    assert record[0, COL["dist_pitch_nm"]] == pytest.approx(0.0, abs=1e-12)
    # PX4's motor 1 weaker: the dynamics' rotor 2 gets the efficiency
    weak = replace(HOVER, plant=(PlantChange(0.0, motor_efficiency=(0.5, 1.0, 1.0, 1.0)),))
    assert quad_x.scenario_in_dynamics_frame(weak).plant[0].motor_efficiency == (1.0, 0.5, 1.0, 1.0)
    weak_vehicle = Px4Vehicle(weak)
    weak_vehicle.advance([HOVER_CMD] * 4, True)
    rotors = weak_vehicle.record[-1, COL["rotor1_rad_s"]:COL["rotor4_rad_s"] + 1]
    assert rotors[0] < rotors[1] == pytest.approx(rotors[2])


def test_record_in_body_frame_keeps_body_rates():
    """Euler rates of the converted record are B's: a pure P-frame roll rate shows as equal
    roll and negative pitch rates of B (P's x is B's front-left axis)."""
    record = np.zeros((1, len(RECORD_COLUMNS)))
    record[0, COL["yaw_rad"]] = -math.pi / 4              # the X level, heading north
    record[0, COL["roll_rate_rad_s"]] = 1.0
    out = quad_x.record_in_body_frame(record)
    assert out[0, COL["yaw_rad"]] == pytest.approx(0.0, abs=1e-12)
    assert out[0, COL["roll_rate_rad_s"]] == pytest.approx(math.sqrt(0.5))
    assert out[0, COL["pitch_rate_rad_s"]] == pytest.approx(-math.sqrt(0.5))
    assert SensorParams().gps.delay_s == 0.12


def test_a_fly_away_stays_encodable():
    """60 km up, 3000 km away, 400 m/s: past ISA's reach and int32 degE7/mm ranges; every
    message is still encodable (clamped), the barometer reads a vacuum, nothing raises."""
    from simlink.px4_server import Px4LinkEncoder

    vehicle = Px4Vehicle(HOVER)
    vehicle.sim.state[0:6] = [3.0e6, -3.0e6, -6.0e6, 400.0, 0.0, -400.0]
    vehicle.advance([1.0] * 4, True)
    encoder = Px4LinkEncoder(1)
    sensor = vehicle.hil_sensor()
    assert 0.0 <= sensor.abs_pressure < 0.1 and math.isfinite(sensor.pressure_alt)
    assert sensor.temperature == -56.5
    encoder.hil_sensor(sensor)
    encoder.hil_state_quaternion(vehicle.ground_truth())
    while (fix := vehicle.gps_fix()) is None:
        vehicle.advance([1.0] * 4, True)
    assert fix.alt == 2**31 - 1
    encoder.hil_gps(fix)
