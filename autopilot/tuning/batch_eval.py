"""Closed-loop evaluation of thousands of gain sets at once (PSO, Monte Carlo; docs/smesc.md, docs/performance.md).

:func:`evaluate` flies N simulated vehicles through one scenario in lockstep, each with its own
(Kp, Ki, Kd) per axis, and scores every vehicle with the normalized ISE of eq. (15) exactly
as :func:`autopilot.tuning.report.axis_metrics` scores a SITL flight: same flight window
(from the first set-point to the next set-point change or the end), same initial value (the
truth at the step), same signals (truth roll/pitch/yaw angles, altitude up), trapezoid rule.

What is flown, per vehicle, is the SITL's code path (:mod:`autopilot.sitl.inprocess`) in
attitude mode (every experiment of the paper), composed of the batch twins that sit next to
their scalar versions (one source per algorithm; ``tests/unit/test_equivalence.py`` holds
reference, scalar and batch to the same numbers, bit for bit):

* **sensors** -- :class:`simlink.simulator.BatchSensors`, the simulator's noise model
  (:meth:`Simulator.sample`) on the channels the loop reads: attitude, altitude and vertical
  velocity are truth plus noise, the gyro the true body rates plus noise;
* **MAVLink** -- by default none, so none of its quantization (float32 quaternion/gyro, 1 mm
  altitude, 1 cm/s velocity, float32 motor commands): ``tests/unit/test_batch_eval.py``
  measures the difference of the per-axis ISE to the in-process SITL: a few 1e-6 relative on
  paper-step's attitude axes, 1.3e-4 on its altitude, up to 3e-4 on a take-off from the
  ground (the noise is the same, see below, so only the quantization separates the two).
  ``quantize=True`` applies it as the SITL does (:func:`simlink.simulator.quantize_batch`,
  float32 motors; slow, for validation): a batch of one is then the in-process flight, bit
  for bit;
* **estimator** -- :class:`autopilot.core.estimator.BatchEstimator`: the gyro converted to
  Euler rates with the *measured* angles;
* **controller** -- :class:`autopilot.core.control.BatchCascade`, the attitude/altitude
  cascade of ``FlightController`` on :class:`autopilot.core.pid.BatchPid` and
  :class:`autopilot.core.mixer.BatchMixer` (gravity feed-forward with tilt compensation,
  AC_PID anti-windup from the previous step's mixer flags);
* **plant** -- :class:`simlink.dynamics.FusedRk4`: the RK4 of
  :func:`simlink.dynamics.state_derivative` on the 12 states the attitude-mode loop and the
  metrics depend on (the horizontal position and velocity feed nothing back), bit-identical
  to ``dynamics.rk4_step(..., xp=numpy)``; ``integrator="reference"`` runs
  :class:`simlink.dynamics.ReferenceRk4` (``rk4_step`` itself on the full (16, N) state;
  slower, same numbers). Disturbances come from ``scenario.wrench_at``, the plant from
  ``scenario.plant`` (mid-flight ``vehicle_changes`` included) times an optional per-vehicle
  :class:`PlantVariation`, the ground from ``dynamics.apply_ground_contact_batch`` when the
  scenario has one. The controller always assumes the nominal ``airframe`` (as the SITL's
  flight stack does).

The sensor loop. ``sensors=True`` (or None on a scenario that flies its sensors, the
default scenario's choice) flies instead the loop the vehicle flies by default: the sensor
models, the vehicle's estimator and its filters, all 16 states (:mod:`autopilot.tuning.batch_sensors`,
:mod:`autopilot.core.batch_sensor_estimator`); a batch of one is the in-process sensor
flight bit for bit (``tests/unit/test_batch_sensors.py``). The default stays the state loop
(the campaigns' and the published figures' loop); PSO passes the scenario's.

Noise streams. Vehicle i draws its noise from ``np.random.Generator(PCG64(seeds[i]))`` in
exactly the simulator's order and scaling (15 channels per step), so a batch row sees the
very noise samples the SITL would see with ``--seed seeds[i]``. ``seeds`` may be one int
(every vehicle the same stream: common random numbers, what PSO uses to compare particles
fairly) or an (N,) array; :func:`independent_seeds` derives N distinct seeds from one base
seed with ``SeedSequence(base).generate_state`` (Monte Carlo). Vehicles sharing a seed
share one generator, so the result of a vehicle depends only on its own gains, seed and
plant: N copies of the same inputs give identical rows, and a row equals a batch of one.

Speed (2-core runner, numpy 2.4, one process): a 10 s paper-step flight at dt = 1 ms takes
about 1 s for N = 30 (numpy's per-call cost dominates: every step is ~350 array operations
on preallocated buffers, see :class:`simlink.dynamics.FusedRk4`) and 6 s for N = 1000 (~170 runs/s; ~250
runs/s when all vehicles share one noise seed, as PSO's do: drawing 1000 independent
noise streams costs ~2 s). ``workers`` splits a batch over processes.

Divergence. A vehicle whose truth goes non-finite, tilts beyond 1 rad in roll or pitch,
strays more than 1 rad from its yaw set-point or 20 m from its altitude set-point is marked
``diverged`` (checked every ``DIVERGENCE_CHECK_STEPS`` steps, which is far faster than the
physics can produce an overflow); its ISE is ``inf`` and it is parked at its initial state
with fresh integrators for the rest of the flight, so it costs nothing and warns nothing.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from autopilot.core.control import AXES, BATCH_ROWS, BatchCascade
from autopilot.core.estimator import BatchEstimator
from autopilot.tuning.report import flight_windows
from autopilot.vehicle.flight_stack import DT_MAX_S, DT_MIN_S
from params.names import ALT_ACC_MAX, ATT_TILT_MAX, GAIN_PARAMS
from simlink import dynamics
from simlink.contract.airframe import NOMINAL, QuadrotorParams
from simlink.contract.scenario import Scenario
from simlink.dynamics import F_PHI, F_PSI, F_Z, PlantConstants
from simlink.simulator import BATCH_NOISE_CHANNELS, NOISE_CHANNELS, BatchSensors, quantize_batch

__all__ = [
    "AXES",
    "BatchResult",
    "PlantVariation",
    "default_gains",
    "evaluate",
    "independent_seeds",
    "scored_axes",
]

DIVERGED_ANGLE_RAD = 1.0
DIVERGED_ALTITUDE_M = 20.0
DIVERGENCE_CHECK_STEPS = 10
NOISE_CHUNK_MAX_STEPS = 512      # noise drawn per stream at most this many steps at a time,
NOISE_CHUNK_SAMPLES = 1 << 21    # and about this many samples per draw over all streams
MAX_RECORD_BYTES = 1 << 30       # record=True refuses to allocate more (use record_every)

_NOISE_USED = np.array(BATCH_NOISE_CHANNELS)   # of the simulator's NOISE_CHANNELS


# ---------------------------------------------------------------------------------------
# plant
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PlantVariation:
    """Per-vehicle physical variation, relative to the scenario's plant (docs/model.md).

    Vehicle i's plant at any time is the scenario's (``vehicle`` / ``vehicle_changes``) with
    mass and inertia further scaled by ``mass_scale[i]``, ``inertia_scale[i]`` and motor
    efficiencies multiplied by ``motor_efficiency[i]`` (as ``QuadrotorParams.with_variation``:
    same rotors, so a heavier vehicle has less thrust margin). The controller does not know.
    """

    mass_scale: np.ndarray                  # (N,)
    inertia_scale: np.ndarray               # (N,)
    motor_efficiency: np.ndarray            # (N, 4)

    def __post_init__(self):
        mass = np.atleast_1d(np.asarray(self.mass_scale, dtype=float))
        inertia = np.atleast_1d(np.asarray(self.inertia_scale, dtype=float))
        eff = np.asarray(self.motor_efficiency, dtype=float)
        n = max(len(mass), len(inertia), len(np.atleast_2d(eff)))
        mass = np.broadcast_to(mass, (n,)).copy()
        inertia = np.broadcast_to(inertia, (n,)).copy()
        eff = np.broadcast_to(eff, (n, 4)).copy()
        for label, values in (("mass_scale", mass), ("inertia_scale", inertia),
                              ("motor_efficiency", eff)):
            if not np.all(np.isfinite(values)) or np.any(values <= 0.0):
                raise ValueError(f"PlantVariation.{label} must be finite and positive")
        object.__setattr__(self, "mass_scale", mass)
        object.__setattr__(self, "inertia_scale", inertia)
        object.__setattr__(self, "motor_efficiency", eff)

    def __len__(self) -> int:
        return len(self.mass_scale)

    @classmethod
    def nominal(cls, n: int) -> PlantVariation:
        return cls(np.ones(n), np.ones(n), np.ones((n, 4)))

    @classmethod
    def uniform(cls, n: int, seed: int, mass=(1.0, 1.0), inertia=(1.0, 1.0),
                motor_efficiency=(1.0, 1.0)) -> PlantVariation:
        """N vehicles with scales drawn uniformly from the given (low, high) ranges, seeded."""
        rng = np.random.Generator(np.random.PCG64(seed))
        return cls(rng.uniform(*mass, size=n), rng.uniform(*inertia, size=n),
                   rng.uniform(*motor_efficiency, size=(n, 4)))

    def take(self, index) -> PlantVariation:
        return PlantVariation(self.mass_scale[index], self.inertia_scale[index],
                              self.motor_efficiency[index])


# ---------------------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------------------

@dataclass
class BatchResult:
    """Per-vehicle outcome of :func:`evaluate`.

    ``ise[axis]`` is the normalized ISE of eq. (15) of each vehicle, (N,): ``inf`` where the
    vehicle diverged, ``nan`` for an axis the scenario does not step (``axis_metrics``
    reports ``None`` there). ``responses`` (with ``record=True``) holds the truth responses
    per axis, (T, N), altitude up in m, angles in rad, sampled at ``time_s``; NaN after a
    vehicle diverged.
    """

    ise: dict[str, np.ndarray]
    diverged: np.ndarray
    diverged_at_s: np.ndarray
    seeds: np.ndarray
    gains: dict[str, np.ndarray]
    step_axes: tuple[str, ...]
    duration_s: float
    wall_time_s: float
    time_s: np.ndarray | None = None
    responses: dict[str, np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self.diverged)

    def total_ise(self, axes: Sequence[str] | None = None) -> np.ndarray:
        """Sum of the per-axis ISE over ``axes`` (default: every stepped axis), (N,)."""
        axes = self.step_axes if axes is None else axes
        return np.sum([self.ise[a] for a in axes], axis=0)

    @property
    def runs_per_second(self) -> float:
        return len(self) / self.wall_time_s if self.wall_time_s > 0 else math.inf


def default_gains(base_params: Mapping[str, float]) -> dict[str, np.ndarray]:
    """(Kp, Ki, Kd) per axis from param values."""
    return {axis: np.array([float(base_params[name]) for name in names])
            for axis, names in GAIN_PARAMS.items()}


def independent_seeds(base_seed: int, n: int) -> np.ndarray:
    """N distinct noise seeds derived from one (``SeedSequence(base).generate_state``)."""
    seeds = np.random.SeedSequence(int(base_seed)).generate_state(n, dtype=np.uint64)
    if len(np.unique(seeds)) != n:      # 64-bit collision: astronomically unlikely
        raise RuntimeError("seed collision; use another base seed")
    return seeds


def scored_axes(scenario: Scenario) -> tuple[str, ...]:
    """The axes :func:`evaluate` scores: those the first set-point steps (``axis_metrics``
    reports None for the others), checking the scenario's windows as it does."""
    _check_scenario(scenario)
    x0 = _initial_state(scenario, dynamics.FusedPlant(
        PlantConstants.from_params(NOMINAL.with_variation(scenario.plant[0].mass_scale)), 1))
    return _scored_axes(scenario, x0)


def _scored_axes(scenario: Scenario, x0: np.ndarray) -> tuple[str, ...]:
    steps, dt_s = scenario.step_count, scenario.dt_s
    time_s = np.arange(steps) * dt_s
    t_step, t_transient, t_end = flight_windows(scenario, float(time_s[-1]) + dt_s)
    flight = int(np.sum((time_s >= t_step) & (time_s < t_end)))
    transient = int(np.sum((time_s >= t_step) & (time_s < t_transient)))
    if flight < 2 or transient < 2:
        return ()
    step_size = _metric_reference(scenario) - x0[0:4, :1]
    return tuple(axis for axis in AXES if abs(step_size[_METRIC_ROW[axis], 0]) >= 1e-9)


_METRIC_ROW = {"altitude": 0, "roll": 1, "pitch": 2, "yaw": 3}   # rows of x[0:4]


def _metric_reference(scenario: Scenario) -> np.ndarray:
    """The first set-point in the rows of x[0:4] (down, roll, pitch, yaw), (4, 1)."""
    first = scenario.setpoints[0]
    return np.array([-first.altitude_m, first.roll_rad, first.pitch_rad, first.yaw_rad])[:, None]


def _initial_state(scenario: Scenario, plant: dynamics.FusedPlant) -> np.ndarray:
    """The simulator's initial state in the fused rows (hover rotor speeds if airborne)."""
    n = len(plant.m)
    x = np.zeros((12, n))
    if scenario.airborne:
        x[8:12] = np.sqrt(plant.m * plant.g / (4.0 * plant.b))
    x[F_Z] = scenario.initial_position_ned_m[2]
    x[F_PHI:F_PSI + 1] = np.array(scenario.initial_euler_rad)[:, None]
    if scenario.ground:
        dynamics.apply_ground_contact_batch(x, dynamics.FUSED_ROWS)
    return x


def _param_defaults() -> dict[str, float]:
    from params.schema import ParamSchema
    from params.store import ParamStore
    return dict(ParamStore(ParamSchema.load()).values())


def evaluate(scenario: Scenario, gains: Mapping[str, np.ndarray] | None = None,
             base_params: Mapping[str, float] | None = None,
             seeds: int | Sequence[int] | np.ndarray | None = None,
             plant: PlantVariation | None = None, *, airframe: QuadrotorParams = NOMINAL,
             record: bool = False, record_every: int = 1, integrator: str = "fused",
             workers: int = 1, executor=None, quantize: bool = False,
             sensors: bool | None = False) -> BatchResult:
    """Fly N vehicles through ``scenario`` and score each with the normalized ISE (eq. 15).

    Parameters
    ----------
    scenario : Scenario
        Attitude-mode set-points starting at t = 0, ``auto_arm`` (a scripted flight).
    gains : {axis: array (N, 3) or (3,)}
        (Kp, Ki, Kd) per vehicle for the axes ``roll``, ``pitch``, ``yaw``, ``altitude``;
        a missing axis flies ``base_params``' gains. Finite values.
    base_params : mapping, optional
        Param values for everything else (``ATT_TILT_MAX``, ``ALT_ACC_MAX``, default gains);
        default: the declared defaults as the param store holds them (float32-rounded).
    seeds : int or array (N,), optional
        Noise seed per vehicle (one int: all vehicles the same stream); default the
        scenario's seed. Vehicle i's noise is the simulator's for that seed.
    plant : PlantVariation, optional
        Per-vehicle mass/inertia/motor variation on top of the scenario's plant schedule.
    airframe : QuadrotorParams
        Nominal vehicle: the controller's model and the base of the plant.
    record : bool
        Also return the truth responses (T, N) per axis, every ``record_every`` steps.
    integrator : "fused" | "reference"
        Fused 12-state RK4 (default) or ``simlink.dynamics.rk4_step`` itself (same numbers).
    workers : int
        Split the vehicles over this many processes (results identical; 0 = all CPUs).
    quantize : bool
        Put each measurement and motor command through the MAVLink field types as the SITL
        does (:func:`simlink.simulator.quantize_batch`, float32 motor commands): a batch of
        one is then the in-process flight itself (tested bit for bit). Slow: for validation.
        (The sensor loop always applies the wire's types: they cost little there.)
    sensors : bool, optional
        Fly the sensor loop (:mod:`autopilot.tuning.batch_sensors`: the sensor models, the
        vehicle's estimator and filters, as ``quad-sitl`` flies by default) or the paper's
        measured-state model (False, the default: the loop PSO's published figures and the
        campaigns fly); None: the scenario's own ``sensors`` (true unless it says otherwise). The
        sensor loop refuses ``sensor_faults`` and ignores ``integrator`` and ``quantize``.

    Returns
    -------
    BatchResult
    """
    started = time.perf_counter()
    base = _param_defaults() if base_params is None else dict(base_params)
    gains = {} if gains is None else dict(gains)
    unknown = set(gains) - set(AXES)
    if unknown:
        raise ValueError(f"unknown axes {sorted(unknown)}; expected {AXES}")
    sizes = {np.atleast_2d(np.asarray(g)).shape[0] for g in gains.values()}
    seed_array = None if seeds is None or np.ndim(seeds) == 0 else np.asarray(seeds)
    if seed_array is not None:
        sizes.add(len(seed_array))
    if plant is not None:
        sizes.add(len(plant))
    sizes.discard(1)
    if len(sizes) > 1:
        raise ValueError(f"inconsistent batch sizes {sorted(sizes)}")
    n = sizes.pop() if sizes else 1
    full_gains = {}
    defaults = default_gains(base)
    for axis in AXES:
        g = np.atleast_2d(np.asarray(gains.get(axis, defaults[axis]), dtype=float))
        if g.shape[1] != 3:
            raise ValueError(f"gains[{axis!r}] must be (N, 3) = (Kp, Ki, Kd), got {g.shape}")
        if not np.all(np.isfinite(g)):
            raise ValueError(f"gains[{axis!r}] must be finite")
        full_gains[axis] = np.broadcast_to(g, (n, 3)).copy()
    if seeds is None:
        seed_vec = np.full(n, scenario.seed, dtype=np.uint64)
    elif seed_array is None:
        seed_vec = np.full(n, int(seeds), dtype=np.uint64)
    else:
        if np.any(seed_array < 0):
            raise ValueError("seeds must be non-negative")
        seed_vec = np.broadcast_to(seed_array.astype(np.uint64), (n,)).copy()
    if plant is not None and len(plant) == 1 and n > 1:
        plant = plant.take(np.zeros(n, dtype=int))
    if integrator not in ("fused", "reference"):
        raise ValueError(f"integrator must be 'fused' or 'reference', got {integrator!r}")
    _check_scenario(scenario)
    sensors = bool(scenario.sensors if sensors is None else sensors)
    if sensors and scenario.sensor_faults:
        raise ValueError(f"{scenario.name}: the batch sensor loop does not model sensor_faults "
                         "(fly them with fly_in_process or quad-sitl, or evaluate(sensors=False))")
    if record_every < 1:
        raise ValueError("record_every must be >= 1")
    record_bytes = 4 * (-(-scenario.step_count // record_every)) * n * 8 if record else 0
    if record_bytes > MAX_RECORD_BYTES:
        raise ValueError(f"record=True would need {record_bytes / 2**30:.1f} GiB "
                         f"(> {MAX_RECORD_BYTES / 2**30:.1f}); raise record_every")

    workers = (os.cpu_count() or 1) if workers == 0 else int(workers)
    if (workers > 1 or executor is not None) and n > 1:
        parts = np.array_split(np.arange(n), min(max(workers, 1), n))
        jobs = [(scenario, {a: full_gains[a][p] for a in AXES}, base, seed_vec[p],
                 None if plant is None else plant.take(p), airframe, record, record_every,
                 integrator, quantize, sensors) for p in parts]
        if executor is not None:        # a local pool or a Dask cluster (autopilot.tuning.executors)
            results = list(executor.map(_evaluate_job, jobs))
        else:
            with ProcessPoolExecutor(len(jobs)) as pool:
                results = list(pool.map(_evaluate_job, jobs))
        result = _concatenate(results)
    else:
        result = _simulate(scenario, full_gains, base, seed_vec, plant, airframe, record,
                           record_every, integrator, quantize, sensors)
    result.wall_time_s = time.perf_counter() - started
    return result


def _evaluate_job(job) -> BatchResult:
    return _simulate(*job)


def _concatenate(parts: list[BatchResult]) -> BatchResult:
    first = parts[0]
    return BatchResult(
        ise={a: np.concatenate([p.ise[a] for p in parts]) for a in AXES},
        diverged=np.concatenate([p.diverged for p in parts]),
        diverged_at_s=np.concatenate([p.diverged_at_s for p in parts]),
        seeds=np.concatenate([p.seeds for p in parts]),
        gains={a: np.concatenate([p.gains[a] for p in parts]) for a in AXES},
        step_axes=first.step_axes, duration_s=first.duration_s, wall_time_s=0.0,
        time_s=first.time_s,
        responses=None if first.responses is None else
        {a: np.concatenate([p.responses[a] for p in parts], axis=1) for a in AXES})


def _check_scenario(scenario: Scenario) -> None:
    if not scenario.setpoints or scenario.setpoints[0].t_s > 0.0:
        raise ValueError(f"{scenario.name}: batch evaluation needs a set-point at t = 0")
    if any(sp.mode != "attitude" for sp in scenario.setpoints):
        raise ValueError(f"{scenario.name}: batch evaluation flies attitude mode only")
    if not scenario.auto_arm:
        raise ValueError(f"{scenario.name}: batch evaluation flies scripted (auto_arm) flights")


def _plant_phases(scenario: Scenario, airframe: QuadrotorParams, plant: PlantVariation | None,
                  n: int) -> dict[int, dynamics.FusedPlant]:
    """{first step: constants} of every phase of the plant schedule, switched where the
    simulator switches: at the first step k with ``plant_at(k·dt)`` a new change."""
    arrays: dict[int, dynamics.FusedPlant] = {}
    by_change: dict[int, dynamics.FusedPlant] = {}
    previous = None
    for k in range(scenario.step_count):
        change = scenario.plant_at(k * scenario.dt_s)
        if change is previous:
            continue
        previous = change
        if id(change) not in by_change:
            if plant is None:
                const = PlantConstants.from_params(airframe.with_variation(
                    change.mass_scale, change.inertia_scale, change.motor_efficiency))
            else:
                const = PlantConstants.stack([airframe.with_variation(
                    change.mass_scale * plant.mass_scale[i],
                    change.inertia_scale * plant.inertia_scale[i],
                    tuple(np.asarray(change.motor_efficiency) * plant.motor_efficiency[i]))
                    for i in range(n)])
            by_change[id(change)] = dynamics.FusedPlant(const, n)
        arrays[k] = by_change[id(change)]
    return arrays


class _NoiseSource:
    """Per-vehicle simulator noise, drawn ``chunk_steps`` at a time (the same samples as the
    simulator's 4096-step blocks: PCG64's normal stream does not depend on the chunking).
    Vehicles sharing a seed share one generator."""

    def __init__(self, seeds: np.ndarray, scale: np.ndarray, steps: int):
        unique, inverse = np.unique(seeds, return_inverse=True)
        self._rngs = [np.random.Generator(np.random.PCG64(int(s))) for s in unique]
        self._inverse = inverse.reshape(-1)
        self._scale = scale
        self._steps = steps
        per_step = NOISE_CHANNELS * len(unique) + len(_NOISE_USED) * len(seeds)
        self.chunk_steps = int(np.clip(NOISE_CHUNK_SAMPLES // per_step, 64,
                                       NOISE_CHUNK_MAX_STEPS))

    def chunk(self, start: int) -> np.ndarray:
        """(chunk, 8, N) noise of steps [start, start + chunk), used channels only."""
        count = min(self.chunk_steps, self._steps - start)
        raw = np.stack([rng.standard_normal((count, NOISE_CHANNELS)) for rng in self._rngs])
        raw = raw * self._scale                                   # as the simulator: block·σ
        used = raw[:, :, _NOISE_USED].transpose(1, 2, 0)          # (chunk, 8, U)
        # materialized per vehicle: same-shape operands are numpy's fastest path
        return np.ascontiguousarray(used[:, :, self._inverse])


def _simulate(scenario: Scenario, gains: dict[str, np.ndarray], base: Mapping[str, float],
              seeds: np.ndarray, plant: PlantVariation | None, airframe: QuadrotorParams,
              record: bool, record_every: int, integrator: str,
              quantized: bool = False, sensors: bool = False) -> BatchResult:
    if sensors:
        from autopilot.tuning.batch_sensors import simulate_sensor_loop
        return simulate_sensor_loop(scenario, gains, base, seeds, plant, airframe, record,
                                    record_every)
    started = time.perf_counter()
    n = len(seeds)
    steps = scenario.step_count
    dt_s = scenario.dt_s
    dt_loop_s = min(max(scenario.dt_us * 1e-6, DT_MIN_S), DT_MAX_S)   # flight stack's dt

    # --- plant schedule, disturbances, initial state (as simlink.simulator.Simulator) -----
    phase_steps = _plant_phases(scenario, airframe, plant, n)
    plant_now = phase_steps[0]
    wrench_by_step = {}
    for k in range(steps):
        w = scenario.wrench_at(k * dt_s)
        if any(w):
            wrench_by_step[k] = np.array(w, dtype=float)
    x = _initial_state(scenario, plant_now)
    x0 = x.copy()
    plant_step = (dynamics.FusedRk4 if integrator == "fused" else dynamics.ReferenceRk4)(x, dt_s)

    # --- controller (autopilot.core.control.FlightController, attitude mode) -------------
    cascade = BatchCascade(*(np.stack([gains[a][:, c] for a in BATCH_ROWS]) for c in range(3)),
                           airframe, float(base[ALT_ACC_MAX]),
                           math.radians(float(base[ATT_TILT_MAX])), n)

    def controller_setpoint(sp):
        return cascade.setpoint(sp.altitude_m, sp.roll_rad, sp.pitch_rad, sp.yaw_rad)
    setpoint_steps = {}                 # the commander reads the schedule at time_usec
    previous = None
    for k in range(steps):
        sp = scenario.setpoint_at(k * scenario.dt_us * 1e-6)
        if sp is not previous:
            setpoint_steps[k] = (sp, controller_setpoint(sp))
            previous = sp

    # --- metrics window and weights (autopilot.tuning.report.axis_metrics) -------------------
    score = _Scoring(scenario, x0, n, record, record_every)
    reference = score.reference
    ise_sum, weight_list, responses = score.ise_sum, score.weight_list, score.responses

    noise_scale = np.array([scenario.noise.position_m] * 3 + [scenario.noise.attitude_rad] * 3
                           + [scenario.noise.velocity_m_s] * 3 + [scenario.noise.rate_rad_s] * 3
                           + [scenario.noise.accel_m_s2] * 3)
    noise = _NoiseSource(seeds, noise_scale, steps)
    noise_block = None
    chunk_steps = noise.chunk_steps
    diverged = np.zeros(n, dtype=bool)
    diverged_at = np.full(n, np.nan)
    check_ref = np.zeros((4, 1))
    check_lim = np.array([DIVERGED_ALTITUDE_M] + [DIVERGED_ANGLE_RAD] * 3)[:, None]
    sp_ctrl = None

    # the loop's pieces, each the batch twin of the SITL's (buffers allocated once)
    rates = np.empty((4, n))                                   # vd, Euler rates
    sensors = BatchSensors(x, rates[0])                        # simulator.sample
    measured = sensors.measured
    estimator = BatchEstimator(measured[1:3], sensors.gyro, rates[1:4])   # estimate_from_hil
    motors32 = np.empty((4, n), dtype=np.float32)
    rotor_cmd = np.empty((4, n))
    ise_tmp = np.empty((4, n))
    x_meas = x[0:4]
    mul, add, sub = np.multiply, np.add, np.subtract
    ground_rows = dynamics.FUSED_ROWS if scenario.ground else None

    with np.errstate(all="ignore"):
        for k in range(steps):
            if k % chunk_steps == 0:
                noise_block = noise.chunk(k)
            if k in setpoint_steps:
                sp, sp_ctrl = setpoint_steps[k]
                check_ref = np.array([-sp.altitude_m, 0.0, 0.0, sp.yaw_rad])[:, None]
            if k in phase_steps:
                plant_now = phase_steps[k]
            # metrics on the truth at t_k (the simulator records the state before the step)
            w_k = weight_list[k]
            if w_k:
                sub(reference, x_meas, ise_tmp)
                mul(ise_tmp, ise_tmp, ise_tmp)
                mul(ise_tmp, w_k, ise_tmp)
                add(ise_sum, ise_tmp, ise_sum)
            if record and k % record_every == 0:
                responses[k // record_every] = x_meas

            # -- sensors, [the MAVLink round trip,] estimator, cascade
            sensors.sample(noise_block[k % chunk_steps])
            if quantized:
                quantize_batch(sensors)
            estimator.update()
            motors = cascade.update(measured, rates, estimator.cos_angles, sp_ctrl,
                                    dt_s if k == 0 else dt_loop_s)
            if quantized:                                      # HIL_ACTUATOR_CONTROLS: float32
                motors32[...] = motors
                motors[...] = motors32

            # -- physics over [t_k, t_k+1] (dynamics.rotor_speed_command, then rk4_step)
            mul(plant_now.efficiency, motors, rotor_cmd)
            np.sqrt(rotor_cmd, rotor_cmd)
            mul(plant_now.omega_max, rotor_cmd, rotor_cmd)
            plant_step.step(rotor_cmd, plant_now, wrench_by_step.get(k), sensors.cos_true)
            if ground_rows is not None:
                dynamics.apply_ground_contact_batch(x, ground_rows)

            if k % DIVERGENCE_CHECK_STEPS == DIVERGENCE_CHECK_STEPS - 1 or k == steps - 1:
                ok = np.all(np.abs(x_meas - check_ref) <= check_lim, axis=0)
                bad = ~ok & ~diverged
                if bad.any():
                    diverged |= bad
                    diverged_at[bad] = (k + 1) * dt_s
                    x[:, bad] = x0[:, bad]                  # park it: no NaN, no overflow
                    cascade.reset(bad)

    return score.result(diverged, diverged_at, seeds, gains, started)


class _Scoring:
    """The metrics of :func:`autopilot.tuning.report.axis_metrics` for the batch loops: the
    flight window, the trapezoid weights per step, the (4, N) ISE sums on the truth rows
    x[0:4] (down, roll, pitch, yaw), the recorded responses; :meth:`result` the BatchResult."""

    def __init__(self, scenario: Scenario, x0: np.ndarray, n: int, record: bool, record_every: int):
        steps, dt_s = scenario.step_count, scenario.dt_s
        self.steps, self.dt_s, self.record, self.record_every = steps, dt_s, record, record_every
        self.time_s = time_s = np.arange(steps) * dt_s
        t_step, _, t_end = flight_windows(scenario, float(time_s[-1]) + dt_s)
        window = np.nonzero((time_s >= t_step) & (time_s < t_end))[0]
        self.reference = _metric_reference(scenario)                 # rows as x[0:4]
        self.step_size = self.reference - x0[0:4]                    # (4, N): truth at the step
        self.step_axes = _scored_axes(scenario, x0)
        weights = np.zeros(steps)
        self.duration = 0.0
        if self.step_axes:
            t_rel = time_s[window] - t_step
            panel = np.diff(t_rel)
            weights[window[:-1]] += 0.5 * panel                   # trapezoid rule
            weights[window[1:]] += 0.5 * panel
            self.duration = float(t_rel[-1] - t_rel[0])
        self.ise_sum = np.zeros((4, n))
        self.weight_list = weights.tolist()
        self.rec_index = np.arange(0, steps, record_every) if record else None
        self.responses = np.empty((len(self.rec_index), 4, n)) if record else None

    def result(self, diverged, diverged_at, seeds, gains, started) -> BatchResult:
        n = len(seeds)
        ise = {}
        for axis in AXES:
            row = _METRIC_ROW[axis]
            if axis not in self.step_axes:
                ise[axis] = np.full(n, np.nan)
                continue
            value = self.ise_sum[row] / (self.step_size[row] ** 2) / self.duration      # eq. (15)
            value[diverged] = np.inf
            ise[axis] = value
        result_responses = None
        time_s, rec_index = self.time_s, self.rec_index
        if self.record:
            result_responses = {}
            dead = diverged_at[None, :] <= time_s[rec_index][:, None]
            for axis in AXES:
                r = self.responses[:, _METRIC_ROW[axis], :]
                r = -r if axis == "altitude" else r.copy()
                r[dead] = np.nan
                result_responses[axis] = r
        return BatchResult(ise=ise, diverged=diverged, diverged_at_s=diverged_at, seeds=seeds,
                           gains=gains, step_axes=self.step_axes, duration_s=self.steps * self.dt_s,
                           wall_time_s=time.perf_counter() - started,
                           time_s=time_s[rec_index] if self.record else None,
                           responses=result_responses)
