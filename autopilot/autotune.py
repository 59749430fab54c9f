"""SMESC in flight: excitation, cost windows, safety envelope, gains through the param store.

Pure (no I/O): :meth:`SmescAutotune.step` is called by the flight stack once per control
step with simulated time. It sits beside the PID (STYLE §7): it reads the loops' status
records, adds a documented excitation to the set-points, and writes gains only through the
param store, so every adapted gain is a live param the GCS sees change, and switching the
tuner off leaves the PIDs untouched.

Timeline per axis (all enabled axes in parallel), windows of ``SMESC_WIN_T``:

    [settle][measure] → update → [settle][measure] → update → ...

Each window opens with one excitation step of size A — the set-point sits at +A/2 in odd
windows and −A/2 in even ones, holding for the whole window — so every window is a small
step response (the normalized error e/A makes J dimensionless). The *settle* window lets the
last gain change's transient die out; the *measure* window's normalized ISE (eq. 15) is the
cost J handed to :class:`autopilot.smesc.SmescAxis`. A measured window in which the axis
saturated the motors (mixer flags) for more than 5 % of its steps is discarded (adaptation
pauses while saturated); so is any window during which the vehicle was disarmed, landed or
in a failsafe — those pause the session.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from autopilot.control import FlightController, FlightSetpoint, wrap_pi
from autopilot.smesc import SmescAxis, SmescConfig

AXIS_BITS = {"roll": 1, "pitch": 2, "yaw": 4, "altitude": 8}
GAIN_PARAMS = {"roll": ("ATT_ROLL_KP", "ATT_ROLL_KI", "ATT_ROLL_KD"),
               "pitch": ("ATT_PITCH_KP", "ATT_PITCH_KI", "ATT_PITCH_KD"),
               "yaw": ("ATT_YAW_KP", "ATT_YAW_KI", "ATT_YAW_KD"),
               "altitude": ("ALT_KP", "ALT_KI", "ALT_KD")}
TELEMETRY_PREFIX = {"roll": "SM_R", "pitch": "SM_P", "yaw": "SM_Y", "altitude": "SM_A"}
SATURATION_FRACTION_MAX = 0.05
LAW_BY_PARAM = {0: "classic", 1: "paper-eq20"}


@dataclass
class AxisRecord:
    """What an axis did during the session (for metrics.json and plots)."""

    gains_initial: tuple[float, float, float]
    cost_history: list[float] = field(default_factory=list)
    time_history_s: list[float] = field(default_factory=list)
    g_history: list[float] = field(default_factory=list)
    s_history: list[float] = field(default_factory=list)
    gains_history: list[tuple[float, float, float]] = field(default_factory=list)
    reverts: int = 0
    discarded: int = 0


@dataclass(frozen=True)
class TelemetryValue:
    """One NAMED_VALUE_FLOAT for the links (name ≤ 10 chars)."""

    t_us: int
    name: str
    value: float


class _AxisWindow:
    def __init__(self):
        self.sum_sq = 0.0
        self.duration_s = 0.0
        self.steps = 0
        self.saturated_steps = 0

    def add(self, normalized_error: float, dt_s: float, saturated: bool) -> None:
        self.sum_sq += normalized_error * normalized_error * dt_s
        self.duration_s += dt_s
        self.steps += 1
        self.saturated_steps += saturated

    def cost(self) -> float:
        """Eq. (15): J = 1/(t_f − t_0) ∫ (e/A)² dt over the window."""
        return self.sum_sq / self.duration_s if self.duration_s > 0 else math.nan


class SmescAutotune:
    """One adaptation session over the axes of ``SMESC_AXES``."""

    def __init__(self, store, start_us: int, report=None):
        self.store = store
        self.report = report or (lambda severity, text: None)
        values = store.values()
        self.window_us = int(round(values["SMESC_WIN_T"] * 1e6))
        self.max_updates = int(values["SMESC_N_UPD"])
        self.amplitude = {"roll": math.radians(values["SMESC_EXC_ATT"]),
                          "pitch": math.radians(values["SMESC_EXC_ATT"]),
                          "yaw": math.radians(values["SMESC_EXC_ATT"]),
                          "altitude": values["SMESC_EXC_ALT"]}
        config = SmescConfig(gain_k=values["SMESC_K"], beta=values["SMESC_BETA"],
                             rho=values["SMESC_RHO"], boundary_eps=values["SMESC_EPS"],
                             law=LAW_BY_PARAM[int(values["SMESC_LAW"])],
                             divergence_ratio=values["SMESC_DIV_RAT"])
        span = values["SMESC_SPAN"]
        mask = int(values["SMESC_AXES"])
        self.axes: dict[str, SmescAxis] = {}
        self.records: dict[str, AxisRecord] = {}
        for axis, names in GAIN_PARAMS.items():
            if not mask & AXIS_BITS[axis]:
                continue
            initial, lower, upper = [], [], []
            for name in names:
                defn = store.schema[name]
                value = max(float(values[name]), float(defn.increment))   # log needs > 0
                lo = max(value / span, float(defn.min), float(defn.increment) * 0.1)
                hi = min(value * span, float(defn.max))
                initial.append(value)
                lower.append(min(lo, value))
                upper.append(max(hi, value))
            self.axes[axis] = SmescAxis(config, tuple(initial), tuple(lower), tuple(upper))
            self.records[axis] = AxisRecord(tuple(float(values[n]) for n in names))
        self.start_us = start_us
        self._window_index = -1
        self._measuring = False
        self._windows = {axis: _AxisWindow() for axis in self.axes}
        self._paused_window = False
        self.telemetry: list[TelemetryValue] = []
        self._excited: tuple | None = None   # (set-point, sign, excited set-point) of the last step
        self.finished = False
        self.updates = 0

    # -- queries ----------------------------------------------------------------------
    @property
    def progress_pct(self) -> int:
        return min(100, int(100 * self.updates / max(self.max_updates, 1)))

    def best_gains(self) -> dict[str, tuple[float, ...]]:
        return {axis: smesc.best_gains for axis, smesc in self.axes.items()}

    # -- the step ---------------------------------------------------------------------
    def excite(self, t_us: int, sp: FlightSetpoint) -> FlightSetpoint:
        """The set-point with this window's excitation: +A/2 in odd windows, −A/2 in even ones.

        Every window opens with one step of size A and holds it to its end, so each window is
        a small step response; a sluggish loop cannot hide by sitting half-way, as it could
        under a square wave faster than the window. Zero mean: the tilt excitation does not
        make the vehicle run away sideways in attitude mode.
        """
        if self.finished or t_us < self.start_us:
            return sp
        sign = 0.5 if ((t_us - self.start_us) // self.window_us) % 2 else -0.5
        cached = self._excited
        if cached is not None and cached[0] is sp and cached[1] == sign:
            return cached[2]        # same set-point, same half-window: the same (frozen) result
        a = self.amplitude
        axes = self.axes
        excited = FlightSetpoint(
            sp.mode,
            sp.roll_rad + (sign * a["roll"] if "roll" in axes else 0.0),
            sp.pitch_rad + (sign * a["pitch"] if "pitch" in axes else 0.0),
            wrap_pi(sp.yaw_rad + (sign * a["yaw"] if "yaw" in axes else 0.0)),
            sp.altitude_m + (sign * a["altitude"] if "altitude" in axes else 0.0),
            sp.north_m, sp.east_m, sp.thrust_n)
        self._excited = (sp, sign, excited)
        return excited

    def observe(self, t_us: int, dt_s: float, controller: FlightController, active: bool) -> None:
        """Account this step's tracking errors; update the gains at window boundaries."""
        if self.finished or t_us < self.start_us:
            return
        index = (t_us - self.start_us) // self.window_us
        if index != self._window_index:
            if self._window_index >= 0:
                self._close_window(t_us)
            self._window_index = index
            self._windows = {axis: _AxisWindow() for axis in self.axes}
            self._paused_window = False
        if not active:
            self._paused_window = True
            return
        mixer = controller.mixer.status
        saturated = {"roll": mixer.roll_pitch_limited, "pitch": mixer.roll_pitch_limited,
                     "yaw": mixer.yaw_limited,
                     "altitude": mixer.thrust_limited_high or mixer.thrust_limited_low}
        for axis, window in self._windows.items():
            error = controller.axis_status(axis).error
            window.add(error / self.amplitude[axis], dt_s, saturated[axis])

    def _close_window(self, t_us: int) -> None:
        if self._paused_window:
            self._measuring = False      # start over with a settle window
            return
        if not self._measuring:
            self._measuring = True       # the settle window is done; measure the next
            return
        self._measuring = False
        new_values: dict[str, float] = {}
        for axis, smesc in self.axes.items():
            window = self._windows[axis]
            record = self.records[axis]
            if window.steps == 0 or window.saturated_steps > SATURATION_FRACTION_MAX * window.steps:
                record.discarded += 1
                continue
            cost = window.cost()
            gains = smesc.update(cost)
            step = smesc.last
            record.cost_history.append(cost)
            record.time_history_s.append(t_us * 1e-6)
            record.g_history.append(step.g)
            record.s_history.append(step.s)
            record.gains_history.append(tuple(gains))
            if step.reverted:
                record.reverts += 1
                self.report(4, f"SMESC {axis}: cost {cost:.3g} diverged, best gains restored")
            prefix = TELEMETRY_PREFIX[axis]
            self.telemetry += [TelemetryValue(t_us, f"{prefix}_J", cost),
                               TelemetryValue(t_us, f"{prefix}_G", math.exp(step.g)),
                               TelemetryValue(t_us, f"{prefix}_S", step.s)]
            for name, value in zip(GAIN_PARAMS[axis], gains):
                new_values[name] = value
        if not new_values:
            return                       # every axis discarded: no update happened
        self.updates += 1
        self._write_gains(new_values)
        if self.updates >= self.max_updates:
            self.finish()

    def _write_gains(self, values: dict[str, float]) -> None:
        for name, value in values.items():
            defn = self.store.schema[name]
            value = min(max(value, float(defn.min)), float(defn.max))
            self.store.set(name, value)

    def finish(self) -> None:
        """End the session on the best gains seen (they become the live params)."""
        if self.finished:
            return
        self.finished = True
        best = {}
        for axis, gains in self.best_gains().items():
            best.update(zip(GAIN_PARAMS[axis], gains))
        self._write_gains(best)
        self.report(5, f"SMESC done after {self.updates} updates: best gains applied")

    def summary(self) -> dict:
        """The ``smesc`` object of metrics.json (non-finite numbers become None: strict JSON)."""
        def clean(values):
            return [v if math.isfinite(v) else None for v in values]

        out = {}
        for axis, record in self.records.items():
            out[axis] = {
                "gains_initial": list(record.gains_initial),
                "gains_final": [float(self.store.get(n)) for n in GAIN_PARAMS[axis]],
                "cost_history": clean(record.cost_history),
                "time_s": record.time_history_s,
                "g_history": clean([math.exp(g) if math.isfinite(g) else math.nan
                                    for g in record.g_history]),
                "s_history": clean(record.s_history),
                "gains_history": [list(g) for g in record.gains_history],
                "best_cost": self.axes[axis].best_cost if math.isfinite(self.axes[axis].best_cost) else None,
                "reverts": record.reverts,
                "discarded_windows": record.discarded,
            }
        return out
