"""Tests for simlink.contract.scenario: shipped scenarios, schedule semantics, validation."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from simlink.contract.scenario import (
    SCENARIO_DIR,
    Disturbance,
    NoiseModel,
    PlantChange,
    Scenario,
    ScenarioError,
    Setpoint,
    available_scenarios,
    load_scenario,
    parse_scenario,
)


def test_shipped_scenarios_load():
    names = available_scenarios()
    assert {"paper-step", "takeoff-hold", "ground-idle"} <= set(names)
    assert names == sorted(names)
    for name in names:
        sc = load_scenario(name)
        assert sc.name == name  # file stem and declared name agree
        assert sc.source == str(SCENARIO_DIR / f"{name}.yaml")
        assert sc.step_count * sc.dt_s == pytest.approx(sc.duration_s)
    # a path works as well as a name
    assert load_scenario(SCENARIO_DIR / "paper-step.yaml") == load_scenario("paper-step")


def test_scenarios_fly_the_sensors_unless_they_say_sensors_false():
    """Issue 21: the vehicle flies its sensors by default (every shipped scenario); a scenario
    with sensors: false flies the paper's measured-state model; anything else is an error."""
    assert all(load_scenario(name).sensors for name in available_scenarios())
    assert parse_scenario({"name": "s"}).sensors is True
    assert parse_scenario({"name": "s", "sensors": False}).sensors is False
    with pytest.raises(ScenarioError, match="sensors"):
        parse_scenario({"name": "s", "sensors": "state"})


def test_paper_step_matches_the_paper():
    # Paper §4.1/§4.3: from rest at the origin, step at t = 0 to altitude 5 m and 5° on
    # roll, pitch and yaw (attitude mode: x/y loops off); disturbances at 2, 4, 6 s lasting
    # 0.1 s; noise σ = 1 cm on position and 0.1° on attitude; 10 s at 1 ms; no ground.
    sc = load_scenario("paper-step")
    assert (sc.duration_s, sc.dt_s, sc.dt_us, sc.step_count) == (10.0, 0.001, 1000, 10_000)
    assert sc.ground is False and sc.airborne is True and sc.auto_arm is True
    assert sc.initial_position_ned_m == (0.0, 0.0, 0.0)
    assert sc.initial_euler_rad == (0.0, 0.0, 0.0)
    five = math.radians(5.0)
    assert sc.setpoints == (Setpoint(t_s=0.0, mode="attitude", roll_rad=five, pitch_rad=five,
                                     yaw_rad=five, altitude_m=5.0),)
    assert [d.t_s for d in sc.disturbances] == [2.0, 4.0, 6.0]
    assert all(d.duration_s == 0.1 for d in sc.disturbances)
    # ~8 % of the nominal inputs (m g = 9.81 N -> 0.8 N), alternating sign
    assert [d.thrust_n for d in sc.disturbances] == [0.8, -0.8, 0.8]
    assert sc.noise.position_m == 0.01
    assert sc.noise.attitude_rad == pytest.approx(math.radians(0.1), rel=1e-15)
    assert sc.plant == (PlantChange(0.0),)
    # at 1 ms, each disturbance covers exactly 100 steps: 300 steps in total
    active = [k for k in range(sc.step_count) if sc.wrench_at(k * sc.dt_s) != (0.0, 0.0, 0.0, 0.0)]
    assert len(active) == 300
    assert active[:1] == [2000] and active[99] == 2099 and 2100 not in active


SCHEDULE = {
    "name": "schedule",
    "setpoints": [  # deliberately out of order: they are sorted by time
        {"t_s": 3.0, "mode": "position", "altitude_m": 2.0, "north_m": 1.0, "east_m": -1.0},
        {"t_s": 1.0, "altitude_m": 1.0, "roll_deg": 10.0},
    ],
    "disturbances": [
        {"t_s": 1.0, "duration_s": 0.5, "thrust_n": 1.0, "yaw_nm": 0.1},
        {"t_s": 1.25, "duration_s": 0.5, "thrust_n": 2.0, "roll_nm": -0.2},
    ],
    "vehicle": {"mass_scale": 1.2},
    "vehicle_changes": [{"t_s": 5.0, "mass_scale": 1.5, "motor_efficiency": [0.7, 1, 1, 1]}],
}


def test_setpoint_at_semantics():
    sc = parse_scenario(SCHEDULE)
    assert [sp.t_s for sp in sc.setpoints] == [1.0, 3.0]
    assert sc.setpoint_at(0.0) is None and sc.setpoint_at(0.999) is None  # before the first
    first, second = sc.setpoints
    assert first.roll_rad == pytest.approx(math.radians(10.0)) and first.mode == "attitude"
    assert sc.setpoint_at(1.0) is first  # active from its own time on
    assert sc.setpoint_at(1.0 - 1e-13) is first  # 1e-12 s tolerance for float time
    assert sc.setpoint_at(2.999) is first
    assert sc.setpoint_at(3.0) is second and sc.setpoint_at(1e6) is second
    assert (second.mode, second.north_m, second.east_m) == ("position", 1.0, -1.0)


def test_wrench_at_semantics():
    # active on [t, t + duration); overlapping disturbances add up
    sc = parse_scenario(SCHEDULE)
    assert sc.wrench_at(0.999) == (0.0, 0.0, 0.0, 0.0)
    assert sc.wrench_at(1.0) == (1.0, 0.0, 0.0, 0.1)
    assert sc.wrench_at(1.3) == (3.0, -0.2, 0.0, 0.1)  # both
    assert sc.wrench_at(1.5) == (2.0, -0.2, 0.0, 0.0)  # first ended at 1.5 (exclusive)
    assert sc.wrench_at(1.75) == (0.0, 0.0, 0.0, 0.0)


def test_plant_at_semantics():
    # the 'vehicle' section is the change at t = 0; vehicle_changes take over at their time
    sc = parse_scenario(SCHEDULE)
    assert sc.plant_at(0.0) == PlantChange(0.0, mass_scale=1.2)
    assert sc.plant_at(4.999) == PlantChange(0.0, mass_scale=1.2)
    assert sc.plant_at(5.0) == PlantChange(5.0, 1.5, 1.0, (0.7, 1.0, 1.0, 1.0))
    assert sc.plant_at(100.0).mass_scale == 1.5
    # no vehicle section: nominal throughout
    assert parse_scenario({"name": "n"}).plant_at(3.0) == PlantChange(0.0)


def test_defaults():
    sc = parse_scenario({"name": "minimal"})
    assert sc == Scenario(name="minimal", source="<memory>")
    assert sc.noise == NoiseModel() and sc.ground and not sc.airborne and sc.auto_arm
    assert sc.setpoints == () and sc.disturbances == ()
    assert sc.disturbances == () and Disturbance(0.0, 0.1).thrust_n == 0.0


def test_seed_override():
    base = load_scenario("paper-step")
    other = load_scenario("paper-step", seed=7)
    assert base.seed == 1 and other.seed == 7
    assert replace(other, seed=1) == base  # nothing else changes
    with pytest.raises(ScenarioError, match="seed"):
        load_scenario("paper-step", seed=-1)


def _bad(**changes):
    raw = {"name": "bad"}
    raw.update(changes)
    return raw


@pytest.mark.parametrize("raw, message", [
    (_bad(colour="red"), r"unknown key\(s\) \['colour'\]"),
    (_bad(setpoints=[{"t_s": 0, "rol_deg": 5}]), r"setpoints\[0\].*unknown key\(s\) \['rol_deg'\]"),
    (_bad(initial={"euler": [0, 0, 0]}), r"initial.*unknown key"),
    (_bad(noise={"pos_m": 0.1}), r"noise.*unknown key"),
    (_bad(setpoints=[{"mode": "velocity"}]), r"mode must be one of \('attitude', 'position'\)"),
    (_bad(setpoints=[{"altitude_m": float("nan")}]), r"'altitude_m' = nan is outside"),
    (_bad(dt_s=float("nan")), r"'dt_s' = nan"),
    (_bad(duration_s=float("inf")), r"'duration_s' = inf is outside"),
    (_bad(setpoints=[{"roll_deg": 200}]), r"'roll_deg' = 200.0 is outside \[-180.0, 180.0\]"),
    (_bad(dt_s=0.5), r"'dt_s' = 0.5 is outside \[0.0001, 0.01\]"),
    (_bad(setpoints=[{"t_s": -1}]), r"'t_s' = -1.0 is outside"),
    (_bad(disturbances=[{"roll_nm": 50}]), r"disturbances\[0\].*'roll_nm' = 50.0"),
    (_bad(vehicle={"mass_scale": 10}), r"vehicle.*'mass_scale' = 10.0 is outside \[0.2, 5.0\]"),
    (_bad(noise={"position_m": -0.1}), r"'position_m' = -0.1 is outside"),
    (_bad(setpoints=[{"altitude_m": "high"}]), r"'altitude_m' must be a number, got 'high'"),
    (_bad(setpoints=[{"altitude_m": True}]), r"'altitude_m' must be a number, got True"),
    (_bad(vehicle={"motor_efficiency": [1, 1, 1]}), r"motor_efficiency must be 4 numbers in \[0.1, 1.5\]"),
    (_bad(vehicle={"motor_efficiency": [1, 1, 1, 2.0]}), r"motor_efficiency must be 4 numbers"),
    (_bad(vehicle={"motor_efficiency": [1, 1, 1, True]}), r"motor_efficiency must be 4 numbers"),
    (_bad(vehicle={"motor_efficiency": [1, 1, 1, float("nan")]}), r"motor_efficiency must be 4 numbers"),
    (_bad(vehicle_changes=[{"t_s": 1, "motor_efficiency": "weak"}]),
     r"vehicle_changes\[0\].*motor_efficiency must be 4 numbers"),
    (_bad(ground="yes"), r"'ground' must be true or false"),
    (_bad(airborne=1), r"'airborne' must be true or false"),
    (_bad(auto_arm=None), r"'auto_arm' must be true or false"),
    ({"description": "no name"}, r"'name' \(a non-empty string\) is required"),
    (_bad(name=""), r"'name' \(a non-empty string\) is required"),
    (_bad(name=5), r"'name' \(a non-empty string\) is required"),
    (["name", "x"], r"a scenario must be a YAML mapping"),
    (_bad(seed=-3), r"'seed' must be a non-negative integer"),
    (_bad(seed=1.5), r"'seed' must be a non-negative integer"),
    (_bad(seed=True), r"'seed' must be a non-negative integer"),
    (_bad(setpoints={"t_s": 0}), r"'setpoints' and 'disturbances' must be lists"),
    (_bad(setpoints=[5]), r"setpoints\[0\]: a set-point must be a mapping"),
    (_bad(disturbances=["kick"]), r"disturbances\[0\]: a disturbance must be a mapping"),
    (_bad(vehicle_changes={"t_s": 1}), r"'vehicle_changes' must be a list"),
    (_bad(vehicle_changes=[3]), r"vehicle_changes\[0\]: a vehicle variation must be a mapping"),
    (_bad(vehicle=[1, 2]), r"vehicle: a vehicle variation must be a mapping"),
    (_bad(vehicle="heavy"), r"vehicle: a vehicle variation must be a mapping"),
    (_bad(initial=[0, 0, 0]), r"'initial' must be a mapping"),
    (_bad(initial={"position_ned_m": [0, 0]}), r"initial.position_ned_m must be 3 finite numbers"),
    (_bad(initial={"euler_deg": [0, 0, float("inf")]}), r"initial.euler_deg must be 3 finite numbers"),
    (_bad(noise=[0.1]), r"'noise' must be a mapping"),
])
def test_validation_errors(raw, message):
    with pytest.raises(ScenarioError, match=message) as info:
        parse_scenario(raw, "test.yaml")
    assert str(info.value).startswith("test.yaml")  # says which file
    assert isinstance(info.value, ValueError)


def test_unknown_scenario_name_lists_the_shipped_ones():
    with pytest.raises(ScenarioError, match=r"unknown scenario 'no-such-flight'.*paper-step"):
        load_scenario("no-such-flight")


def test_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="scenario file not found"):
        load_scenario(tmp_path / "absent.yaml")


def test_invalid_yaml_file(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("name: broken\nsetpoints: [ {t_s: 0, altitude_m: 5\n")
    with pytest.raises(ScenarioError, match=r"broken.yaml: not valid YAML"):
        load_scenario(path)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(ScenarioError, match="must be a YAML mapping"):
        load_scenario(empty)


def test_yaml_file_in_tmp_path_round_trip(tmp_path):
    # a user file: degrees in YAML, radians in the Scenario; validation errors name the path
    path = tmp_path / "mine.yaml"
    path.write_text("name: mine\nseed: 3\ninitial: {position_ned_m: [1, 2, -3], euler_deg: [0, 0, 90]}\n"
                    "setpoints:\n  - {t_s: 0.5, yaw_deg: -90, altitude_m: 2}\n")
    sc = load_scenario(path)
    assert sc.seed == 3 and sc.initial_position_ned_m == (1.0, 2.0, -3.0)
    assert sc.initial_euler_rad[2] == pytest.approx(math.pi / 2)
    assert sc.setpoints[0].yaw_rad == pytest.approx(-math.pi / 2)
    path.write_text("name: mine\nground: maybe\n")
    with pytest.raises(ScenarioError, match=r"mine.yaml: 'ground' must be true or false"):
        load_scenario(path)
