"""Which params a ground-side tuner writes, per axis, and the bounds it keeps them in.

Pure (no I/O beyond reading the map file). ``quad-tune smesc --map native|FILE`` tunes three
params per axis -- the loop's P, I and D gains, in that order -- and never writes a value
outside the map's bounds. Two sources:

* ``native``: this autopilot's attitude and altitude PIDs (``ATT_ROLL_KP`` ...,
  ``ALT_KP`` ...), the bounds their declarations' min/max (params/att_control.yaml,
  params/alt_control.yaml), a zero min raised to a tenth of the param's increment
  (SMESC adapts log-gains, which need a positive lower bound -- as the onboard session).
* a YAML file, for any vehicle that exposes its gains as params::

      name: px4-rate                    # optional, shown in the output
      description: free text            # optional
      autopilot: px4                    # optional: px4 | native (default: detected)
      excitation: rate                  # optional: attitude (default) | rate
      default_axes: [roll, pitch, yaw]  # optional: what --axes defaults to (default: all)
      phases: [[roll, pitch], [yaw]]    # optional: attitude axes tuned apart (default: together)
      axes:                             # any of roll, pitch, yaw, altitude
        roll:
          params: [MC_ROLLRATE_P, MC_ROLLRATE_I, MC_ROLLRATE_D]    # P, I, D
          bounds: [[0.05, 0.5], [0.02, 0.5], [0.0005, 0.01]]       # [low, high] each

  ``excitation`` says what the attitude axes' gains shape: ``attitude`` steps for attitude
  PIDs (the native map), ``rate`` steps (body rates, the cost on the body rates) for a
  rate loop's gains (PX4's MC_*RATE_*): docs/ground_tuner.md, "Excitation".

  ``phases`` groups the attitude axes into phases flown one after the other (each for
  ``--duration``); an attitude axis in no group is flown with the first; altitude always has
  a phase of its own. Apart, one axis's steps cannot disturb another's windows: on a vehicle
  whose control allocation leaks yaw torque into roll (PX4 none_iris's rotor geometry on
  another frame), yaw steps inside roll windows trip roll's excursion guard
  (docs/px4_sim.md, "Tuning").

  Every bound is a pair of finite numbers with 0 < low < high (log scale); a gain that is
  zero on the vehicle is held at zero (PX4's MC_YAWRATE_D, MPC_Z_VEL_D_ACC). A map cannot
  know a foreign vehicle's own limits: a bound beyond them shows up in flight as a
  rejected PARAM_SET, which ends the session with the gains restored.
  ``params/maps/px4_rate.yaml`` is an example for PX4's rate controller.

Unknown keys are errors (a typo must not silently drop a bound).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from autopilot.core.control import AXES
from params.names import GAIN_PARAMS
from params.schema import ParamSchema

TERMS = ("P", "I", "D")
NATIVE = "native"
AUTOPILOTS = ("px4", "native")
EXCITATIONS = ("attitude", "rate")


class MapError(ValueError):
    """A map that names the wrong things or gives bounds that cannot be used."""


@dataclass(frozen=True)
class AxisMap:
    """The three params (P, I, D) of one axis and their bounds."""

    axis: str
    params: tuple[str, str, str]
    lower: tuple[float, float, float]
    upper: tuple[float, float, float]

    def check_gains(self, gains) -> None:
        """MapError if a gain (as read from the vehicle) lies outside this map's bounds. A
        gain of exactly zero is allowed: the tuner holds it at zero (PX4 ships
        MC_YAWRATE_D = 0 and MPC_Z_VEL_D_ACC = 0), but not all three of an axis."""
        if all(value == 0.0 for value in gains):
            raise MapError(f"{', '.join(self.params)} are all zero on the vehicle: nothing to "
                           f"tune on {self.axis}")
        for name, value, lo, hi in zip(self.params, gains, self.lower, self.upper):
            if value == 0.0:
                continue
            if not (math.isfinite(value) and lo <= value <= hi):
                raise MapError(f"{name} = {value:g} on the vehicle is outside the map's bounds "
                               f"[{lo:g}, {hi:g}]: widen the bounds or set the gain inside them")


@dataclass(frozen=True)
class TuningMap:
    name: str
    axes: tuple[AxisMap, ...]
    description: str = ""
    autopilot: str | None = None          # None: detected from the vehicle
    excitation: str = "attitude"
    default_axes: tuple[str, ...] | None = None
    phases: tuple[tuple[str, ...], ...] | None = None    # attitude axes flown apart

    def axis(self, name: str) -> AxisMap:
        for entry in self.axes:
            if entry.axis == name:
                return entry
        raise MapError(f"the map {self.name!r} has no axis {name!r} "
                       f"(it maps {', '.join(a.axis for a in self.axes)})")

    @property
    def axis_names(self) -> tuple[str, ...]:
        return tuple(a.axis for a in self.axes)

    def select(self, axes) -> TuningMap:
        """The map restricted to ``axes`` (each must be mapped)."""
        return TuningMap(self.name, tuple(self.axis(a) for a in axes), self.description,
                         self.autopilot, self.excitation, self.default_axes, self.phases)


def native_map(schema: ParamSchema | None = None) -> TuningMap:
    """This autopilot's gains with their declared bounds."""
    schema = schema or ParamSchema.load()
    entries = []
    for axis in AXES:
        names = GAIN_PARAMS[axis]
        lower, upper = [], []
        for name in names:
            defn = schema[name]
            lower.append(max(float(defn.min), float(defn.increment) * 0.1))
            upper.append(float(defn.max))
        entries.append(AxisMap(axis, tuple(names), tuple(lower), tuple(upper)))
    return TuningMap(NATIVE, tuple(entries), "this autopilot's attitude and altitude PIDs",
                     autopilot="native")


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MapError(f"{where}: {value!r} is not a number")
    value = float(value)
    if not math.isfinite(value):
        raise MapError(f"{where}: {value!r} is not finite")
    return value


def parse_map(raw, source: str = "map") -> TuningMap:
    """A :class:`TuningMap` from the parsed YAML document (see the module docstring)."""
    if not isinstance(raw, dict):
        raise MapError(f"{source}: expected a mapping with an 'axes' key")
    keys = ("name", "description", "autopilot", "excitation", "default_axes", "phases", "axes")
    unknown = set(raw) - set(keys)
    if unknown:
        raise MapError(f"{source}: unknown keys {sorted(unknown)} ({', '.join(keys)})")
    axes_raw = raw.get("axes")
    if not isinstance(axes_raw, dict) or not axes_raw:
        raise MapError(f"{source}: 'axes' must map at least one of {', '.join(AXES)}")
    entries = []
    seen: dict[str, str] = {}
    for axis, spec in axes_raw.items():
        where = f"{source}: axes.{axis}"
        if axis not in AXES:
            raise MapError(f"{where}: unknown axis (choose from {', '.join(AXES)})")
        if not isinstance(spec, dict) or set(spec) != {"params", "bounds"}:
            raise MapError(f"{where}: needs exactly 'params' and 'bounds'")
        params, bounds = spec["params"], spec["bounds"]
        if not isinstance(params, list) or len(params) != 3:
            raise MapError(f"{where}.params: three names, P, I and D")
        names = []
        for name in params:
            if (not isinstance(name, str) or not 0 < len(name) <= 16 or not name.isascii()
                    or not name.strip() == name):
                raise MapError(f"{where}.params: {name!r} is not a MAVLink param name "
                               "(1 to 16 ASCII characters)")
            if name in seen:
                raise MapError(f"{where}.params: {name} is already mapped on {seen[name]}")
            seen[name] = axis
            names.append(name)
        if not isinstance(bounds, list) or len(bounds) != 3:
            raise MapError(f"{where}.bounds: three [low, high] pairs, one per param")
        lower, upper = [], []
        for name, pair in zip(names, bounds):
            if not isinstance(pair, list) or len(pair) != 2:
                raise MapError(f"{where}.bounds: {name} needs [low, high], got {pair!r}")
            lo, hi = (_number(v, f"{where}.bounds ({name})") for v in pair)
            if not 0.0 < lo < hi:
                raise MapError(f"{where}.bounds: {name} [{lo:g}, {hi:g}] must have "
                               "0 < low < high (gains are tuned on a log scale)")
            lower.append(lo)
            upper.append(hi)
        entries.append(AxisMap(axis, tuple(names), tuple(lower), tuple(upper)))
    name = raw.get("name", source)
    description = raw.get("description", "")
    if not isinstance(name, str) or not isinstance(description, str):
        raise MapError(f"{source}: name and description must be text")
    autopilot = raw.get("autopilot")
    if autopilot is not None and autopilot not in AUTOPILOTS:
        raise MapError(f"{source}: autopilot {autopilot!r}: choose from {', '.join(AUTOPILOTS)}")
    excitation = raw.get("excitation", "attitude")
    if excitation not in EXCITATIONS:
        raise MapError(f"{source}: excitation {excitation!r}: choose from {', '.join(EXCITATIONS)}")
    default_axes = raw.get("default_axes")
    if default_axes is not None:
        if (not isinstance(default_axes, list) or not default_axes
                or any(a not in axes_raw for a in default_axes)):
            raise MapError(f"{source}: default_axes must list axes the map maps")
        default_axes = tuple(a for a in AXES if a in default_axes)
    order = {a: i for i, a in enumerate(AXES)}
    return TuningMap(name, tuple(sorted(entries, key=lambda e: order[e.axis])), description,
                     autopilot, excitation, default_axes, _phases(raw.get("phases"), axes_raw, source))


def _phases(raw, axes_raw, source: str) -> tuple[tuple[str, ...], ...] | None:
    """The ``phases`` key: lists of mapped attitude axes, each axis in one list at most."""
    if raw is None:
        return None
    where = f"{source}: phases"
    if not isinstance(raw, list) or not raw or not all(isinstance(g, list) and g for g in raw):
        raise MapError(f"{where} must be a list of non-empty lists of axes")
    flat = [a for group in raw for a in group]
    if any(a not in axes_raw or a == "altitude" for a in flat):
        raise MapError(f"{where}: only the map's attitude axes (altitude has a phase of its own)")
    if len(set(flat)) != len(flat):
        raise MapError(f"{where}: each axis in one phase only")
    return tuple(tuple(a for a in AXES if a in group) for group in raw)


def check_against_schema(tuning_map: TuningMap, schema: ParamSchema) -> None:
    """For a map of this autopilot's own params: every name declared, every bound inside
    the declared [min, max] (an out-of-range bound is an error here, before any flight)."""
    for entry in tuning_map.axes:
        for name, lo, hi in zip(entry.params, entry.lower, entry.upper):
            if name not in schema:
                raise MapError(f"{name} (axis {entry.axis}) is not a param of this autopilot")
            defn = schema[name]
            if lo < float(defn.min) or hi > float(defn.max):
                raise MapError(f"{name} bounds [{lo:g}, {hi:g}] leave the param's declared "
                               f"range [{float(defn.min):g}, {float(defn.max):g}]")


def load_map(spec: str, schema: ParamSchema | None = None) -> TuningMap:
    """``native``, a file path, or the name of a shipped map (``px4_rate``)."""
    if spec == NATIVE:
        return native_map(schema)
    import params

    path = Path(spec)
    shipped = Path(params.DECLARATION_DIR) / "maps" / f"{spec}.yaml"
    if not path.is_file() and shipped.is_file():
        path = shipped
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise MapError(f"cannot read the map {spec!r}: {exc.strerror or exc}") from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise MapError(f"{path}: not YAML ({exc})") from None
    return parse_map(raw, str(path))
