"""Scenarios: what a SITL flight does, declared in YAML and shared by both processes.

The simulator reads the physical side (initial state, ground plane, vehicle variation,
noise, disturbances, duration, step); the autopilot reads the set-point schedule, the way a
PX4 mission is uploaded before a flight. Both evaluate it on simulated time only.

Shipped scenarios live in ``simlink/scenarios/*.yaml``; a path to any YAML file works too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "scenarios"

SETPOINT_MODES = ("attitude", "position")
#: sensor faults a scenario can inject in the sensor mode (docs/estimation.md): what each does
SENSOR_FAULTS = {
    ("imu", "nan"): "gyro and accelerometer read NaN",
    ("imu", "stuck"): "gyro and accelerometer repeat the reading of the fault's start",
    ("imu", "saturate"): "gyro and accelerometer read their full scale (±2000 °/s, ±16 g)",
    ("gps", "loss"): "no HIL_GPS",
    ("baro", "step"): "the barometer's altitude jumps by value_m",
}


class ScenarioError(ValueError):
    """A scenario file is missing, malformed or out of range."""


@dataclass(frozen=True)
class Reference:
    """What the cascade is asked to hold (a scenario's set-point, the vehicle's own).

    ``attitude`` mode: roll/pitch/yaw angles and altitude are commanded directly (the x/y
    loops are off, as in the paper's step experiments). ``position`` mode: north/east and
    altitude are held by the outer loops, which produce the roll/pitch set-points.
    """

    mode: str = "attitude"
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    altitude_m: float = 0.0
    north_m: float = 0.0
    east_m: float = 0.0


@dataclass(frozen=True)
class Setpoint(Reference):
    """A piecewise-constant :class:`Reference`, active from ``t_s`` until the next one."""

    t_s: float = 0.0


@dataclass(frozen=True)
class Disturbance:
    """An additive input disturbance (paper §4.3), active on [t_s, t_s + duration_s).

    With ``repeat_s`` > 0 it recurs every ``repeat_s`` seconds from ``t_s`` on (a train of
    gusts, e.g. one per SMESC evaluation window).
    """

    t_s: float
    duration_s: float
    thrust_n: float = 0.0
    roll_nm: float = 0.0
    pitch_nm: float = 0.0
    yaw_nm: float = 0.0
    repeat_s: float = 0.0

    def active(self, t_s: float) -> bool:
        if t_s < self.t_s:
            return False
        if self.repeat_s <= 0.0:
            return t_s < self.t_s + self.duration_s
        return math.fmod(t_s - self.t_s, self.repeat_s) < self.duration_s


@dataclass(frozen=True)
class SensorFault:
    """A sensor failure of the sensor mode on [t_s, t_s + duration_s) (``SENSOR_FAULTS``)."""

    t_s: float
    sensor: str
    kind: str
    duration_s: float = math.inf
    value_m: float = 0.0

    def active(self, t_s: float) -> bool:
        return self.t_s <= t_s < self.t_s + self.duration_s


@dataclass(frozen=True)
class NoiseModel:
    """Zero-mean Gaussian measurement noise, standard deviations (paper §4.1)."""

    position_m: float = 0.01
    attitude_rad: float = math.radians(0.1)
    velocity_m_s: float = 0.02
    rate_rad_s: float = 0.005
    accel_m_s2: float = 0.05


@dataclass(frozen=True)
class PlantChange:
    """A change of the vehicle's physical parameters from ``t_s`` on (relative to nominal)."""

    t_s: float
    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    motor_efficiency: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str = ""
    duration_s: float = 10.0
    dt_s: float = 0.001
    seed: int = 1
    ground: bool = True
    airborne: bool = False          # start in the air with the rotors at hover speed
    auto_arm: bool = True           # the autopilot arms at t = 0 (a scripted flight)
    # the simulator serves the sensor models (HIL_SENSOR from simlink.sensors, HIL_GPS), as PX4
    # flies; false: the paper's noisy state (HIL_STATE_QUATERNION, its §4.1): docs/estimation.md
    sensors: bool = True
    sensor_faults: tuple[SensorFault, ...] = ()
    initial_position_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_euler_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    setpoints: tuple[Setpoint, ...] = ()
    disturbances: tuple[Disturbance, ...] = ()
    noise: NoiseModel = field(default_factory=NoiseModel)
    plant: tuple[PlantChange, ...] = (PlantChange(0.0),)
    source: str = ""

    @property
    def dt_us(self) -> int:
        return int(round(self.dt_s * 1e6))

    @property
    def step_count(self) -> int:
        return int(round(self.duration_s / self.dt_s))

    def setpoint_at(self, t_s: float) -> Setpoint | None:
        """The set-point in force at ``t_s`` (None before the first one)."""
        current = None
        for sp in self.setpoints:
            if sp.t_s <= t_s + 1e-12:
                current = sp
            else:
                break
        return current

    def wrench_at(self, t_s: float) -> tuple[float, float, float, float]:
        """Sum of the disturbances active at ``t_s`` (thrust N, roll/pitch/yaw N m)."""
        thrust = roll = pitch = yaw = 0.0
        for dist in self.disturbances:
            if dist.active(t_s):
                thrust += dist.thrust_n
                roll += dist.roll_nm
                pitch += dist.pitch_nm
                yaw += dist.yaw_nm
        return thrust, roll, pitch, yaw

    def plant_at(self, t_s: float) -> PlantChange:
        current = self.plant[0]
        for change in self.plant:
            if change.t_s <= t_s + 1e-12:
                current = change
        return current


def _number(raw: dict, key: str, default: float, where: str, lo: float = -math.inf,
            hi: float = math.inf) -> float:
    value = raw.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{where}: '{key}' must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or not lo <= value <= hi:
        raise ScenarioError(f"{where}: '{key}' = {value} is outside [{lo}, {hi}]")
    return value


def _angle(raw: dict, key: str, where: str) -> float:
    """Angles are written in degrees in YAML (``roll_deg``) and kept in radians."""
    return math.radians(_number(raw, key, 0.0, where, -180.0, 180.0))


def _check_keys(raw: dict, allowed: set[str], where: str) -> None:
    unknown = set(raw) - allowed
    if unknown:
        raise ScenarioError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(allowed)}")


def _parse_setpoint(raw: Any, where: str) -> Setpoint:
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: a set-point must be a mapping")
    _check_keys(raw, {"t_s", "mode", "roll_deg", "pitch_deg", "yaw_deg", "altitude_m",
                      "north_m", "east_m"}, where)
    mode = raw.get("mode", "attitude")
    if mode not in SETPOINT_MODES:
        raise ScenarioError(f"{where}: mode must be one of {SETPOINT_MODES}, got {mode!r}")
    return Setpoint(
        t_s=_number(raw, "t_s", 0.0, where, 0.0),
        mode=mode,
        roll_rad=_angle(raw, "roll_deg", where),
        pitch_rad=_angle(raw, "pitch_deg", where),
        yaw_rad=_angle(raw, "yaw_deg", where),
        altitude_m=_number(raw, "altitude_m", 0.0, where, -1000.0, 10000.0),
        north_m=_number(raw, "north_m", 0.0, where, -1e5, 1e5),
        east_m=_number(raw, "east_m", 0.0, where, -1e5, 1e5),
    )


def _parse_disturbance(raw: Any, where: str) -> Disturbance:
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: a disturbance must be a mapping")
    _check_keys(raw, {"t_s", "duration_s", "thrust_n", "roll_nm", "pitch_nm", "yaw_nm",
                      "repeat_s"}, where)
    dist = Disturbance(
        t_s=_number(raw, "t_s", 0.0, where, 0.0),
        duration_s=_number(raw, "duration_s", 0.1, where, 0.0, 1e4),
        thrust_n=_number(raw, "thrust_n", 0.0, where, -100.0, 100.0),
        roll_nm=_number(raw, "roll_nm", 0.0, where, -10.0, 10.0),
        pitch_nm=_number(raw, "pitch_nm", 0.0, where, -10.0, 10.0),
        yaw_nm=_number(raw, "yaw_nm", 0.0, where, -10.0, 10.0),
        repeat_s=_number(raw, "repeat_s", 0.0, where, 0.0, 1e4),
    )
    if 0.0 < dist.repeat_s < dist.duration_s:
        raise ScenarioError(f"{where}: repeat_s {dist.repeat_s} is shorter than duration_s")
    return dist


def _parse_sensor_fault(raw: Any, where: str) -> SensorFault:
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: a sensor fault must be a mapping")
    _check_keys(raw, {"t_s", "duration_s", "sensor", "kind", "value_m"}, where)
    key = (raw.get("sensor"), raw.get("kind"))
    if key not in SENSOR_FAULTS:
        raise ScenarioError(f"{where}: unknown sensor fault {key!r}; known: "
                            f"{', '.join(f'{s} {k}' for s, k in SENSOR_FAULTS)}")
    return SensorFault(t_s=_number(raw, "t_s", 0.0, where, 0.0), sensor=key[0], kind=key[1],
                       duration_s=(_number(raw, "duration_s", 0.0, where, 0.0, 1e6)
                                   if "duration_s" in raw else math.inf),
                       value_m=_number(raw, "value_m", 0.0, where, -1e4, 1e4))


def _parse_plant(raw: Any, where: str) -> PlantChange:
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: a vehicle variation must be a mapping")
    _check_keys(raw, {"t_s", "mass_scale", "inertia_scale", "motor_efficiency"}, where)
    eff = raw.get("motor_efficiency", [1.0, 1.0, 1.0, 1.0])
    if (not isinstance(eff, (list, tuple)) or len(eff) != 4
            or not all(isinstance(e, (int, float)) and not isinstance(e, bool)
                       and 0.1 <= e <= 1.5 for e in eff)):
        raise ScenarioError(f"{where}: motor_efficiency must be 4 numbers in [0.1, 1.5], got {eff!r}")
    return PlantChange(
        t_s=_number(raw, "t_s", 0.0, where, 0.0),
        mass_scale=_number(raw, "mass_scale", 1.0, where, 0.2, 5.0),
        inertia_scale=_number(raw, "inertia_scale", 1.0, where, 0.2, 5.0),
        motor_efficiency=tuple(float(e) for e in eff),
    )


def parse_scenario(raw: Any, source: str = "<memory>") -> Scenario:
    """Validate a scenario mapping (as loaded from YAML) into a :class:`Scenario`."""
    if not isinstance(raw, dict):
        raise ScenarioError(f"{source}: a scenario must be a YAML mapping")
    _check_keys(raw, {"name", "description", "duration_s", "dt_s", "seed", "ground", "airborne",
                      "auto_arm", "sensors", "sensor_faults", "initial", "setpoints", "disturbances",
                      "noise", "vehicle", "vehicle_changes"}, source)
    name = raw.get("name")
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"{source}: 'name' (a non-empty string) is required")
    initial = raw.get("initial", {}) or {}
    if not isinstance(initial, dict):
        raise ScenarioError(f"{source}: 'initial' must be a mapping")
    _check_keys(initial, {"position_ned_m", "euler_deg"}, f"{source}: initial")
    pos = initial.get("position_ned_m", [0.0, 0.0, 0.0])
    euler = initial.get("euler_deg", [0.0, 0.0, 0.0])
    for label, vec in (("position_ned_m", pos), ("euler_deg", euler)):
        if (not isinstance(vec, (list, tuple)) or len(vec) != 3
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                           and math.isfinite(v) for v in vec)):
            raise ScenarioError(f"{source}: initial.{label} must be 3 finite numbers")
    noise_raw = raw.get("noise", {}) or {}
    if not isinstance(noise_raw, dict):
        raise ScenarioError(f"{source}: 'noise' must be a mapping")
    _check_keys(noise_raw, {"position_m", "attitude_deg", "velocity_m_s", "rate_rad_s",
                            "accel_m_s2"}, f"{source}: noise")
    default_noise = NoiseModel()
    noise = NoiseModel(
        position_m=_number(noise_raw, "position_m", default_noise.position_m, source, 0.0, 10.0),
        attitude_rad=math.radians(_number(noise_raw, "attitude_deg",
                                          math.degrees(default_noise.attitude_rad), source, 0.0, 10.0)),
        velocity_m_s=_number(noise_raw, "velocity_m_s", default_noise.velocity_m_s, source, 0.0, 10.0),
        rate_rad_s=_number(noise_raw, "rate_rad_s", default_noise.rate_rad_s, source, 0.0, 10.0),
        accel_m_s2=_number(noise_raw, "accel_m_s2", default_noise.accel_m_s2, source, 0.0, 10.0),
    )
    dt_s = _number(raw, "dt_s", 0.001, source, 1e-4, 0.01)
    seed = raw.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"{source}: 'seed' must be a non-negative integer")
    setpoints = raw.get("setpoints", []) or []
    disturbances = raw.get("disturbances", []) or []
    if not isinstance(setpoints, list) or not isinstance(disturbances, list):
        raise ScenarioError(f"{source}: 'setpoints' and 'disturbances' must be lists")
    parsed_sp = tuple(sorted((_parse_setpoint(sp, f"{source}: setpoints[{i}]")
                              for i, sp in enumerate(setpoints)), key=lambda s: s.t_s))
    vehicle = raw.get("vehicle", {}) or {}
    if not isinstance(vehicle, dict):
        raise ScenarioError(f"{source}: vehicle: a vehicle variation must be a mapping")
    plant = [_parse_plant(dict(vehicle, t_s=0.0), f"{source}: vehicle")]
    changes = raw.get("vehicle_changes", []) or []
    if not isinstance(changes, list):
        raise ScenarioError(f"{source}: 'vehicle_changes' must be a list")
    plant += [_parse_plant(c, f"{source}: vehicle_changes[{i}]") for i, c in enumerate(changes)]
    faults = raw.get("sensor_faults", []) or []
    if not isinstance(faults, list):
        raise ScenarioError(f"{source}: 'sensor_faults' must be a list")
    for flag in ("ground", "airborne", "auto_arm", "sensors"):
        if flag in raw and not isinstance(raw[flag], bool):
            raise ScenarioError(f"{source}: '{flag}' must be true or false")
    return Scenario(
        name=name,
        description=str(raw.get("description", "")),
        duration_s=_number(raw, "duration_s", 10.0, source, dt_s, 1e6),
        dt_s=dt_s,
        seed=seed,
        ground=raw.get("ground", True),
        airborne=raw.get("airborne", False),
        auto_arm=raw.get("auto_arm", True),
        sensors=raw.get("sensors", True),
        sensor_faults=tuple(_parse_sensor_fault(f, f"{source}: sensor_faults[{i}]")
                            for i, f in enumerate(faults)),
        initial_position_ned_m=tuple(float(v) for v in pos),
        initial_euler_rad=tuple(math.radians(float(v)) for v in euler),
        setpoints=parsed_sp,
        disturbances=tuple(_parse_disturbance(d, f"{source}: disturbances[{i}]")
                           for i, d in enumerate(disturbances)),
        noise=noise,
        plant=tuple(sorted(plant, key=lambda c: c.t_s)),
        source=source,
    )


def available_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """A shipped scenario name (``paper-step``) or a path to a YAML file."""
    candidate = Path(name_or_path)
    if candidate.suffix in (".yaml", ".yml") or candidate.exists():
        if not candidate.is_file():
            raise ScenarioError(f"scenario file not found: {candidate}")
        return candidate
    shipped = SCENARIO_DIR / f"{name_or_path}.yaml"
    if not shipped.is_file():
        raise ScenarioError(f"unknown scenario {str(name_or_path)!r}; shipped: "
                            f"{', '.join(available_scenarios())}, or give a path to a YAML file")
    return shipped


def load_scenario(name_or_path: str | Path, seed: int | None = None) -> Scenario:
    """Load and validate a scenario; ``seed`` overrides the file's seed."""
    path = resolve_scenario_path(name_or_path)
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: not valid YAML: {exc}") from exc
    scenario = parse_scenario(raw, str(path))
    if seed is not None:
        if seed < 0:
            raise ScenarioError("seed must be a non-negative integer")
        scenario = replace(scenario, seed=seed)
    return scenario

