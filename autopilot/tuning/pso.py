"""Offline PSO baseline (paper §4.2, docs/smesc.md): Clerc–Kennedy constriction PSO, pure and seeded.

Two layers:

* :func:`minimize` -- a generic constriction PSO over several independent swarms evaluated
  together: ``objective(positions (swarms, S, D), iteration, seed) -> costs (swarms, S)``.
  Velocity update (Clerc & Kennedy 2002, type 1'')::

      v ← χ (v + c1 r1 (pbest − x) + c2 r2 (gbest − x)),   χ = 0.7298, c1 = c2 = 2.05
      x ← x + v

  with r1, r2 ~ U(0, 1) per component, |v| clamped to ``velocity_clamp`` × (upper − lower)
  per dimension, and boundary handling "clip and stop": a component that leaves the box is
  put back on the bound and its velocity zeroed. Initial positions are uniform in the box
  (optionally one given particle per swarm, e.g. the current gains, so the search never
  returns worse than its start), initial velocities (U(box) − x0) / 2, clamped (SPSO 2011).
  NaN costs count as +inf. All randomness comes from ``SeedSequence(seed)``: one child
  stream drives the swarm, another gives one noise seed per iteration for the objective.

* :func:`tune_gains` -- the gain tuner: one swarm per axis (roll, pitch, yaw, altitude),
  each particle a (Kp, Ki, Kd) in log-gain space, particle i of every swarm flown in the same
  simulated vehicle i of one :func:`autopilot.tuning.batch_eval.evaluate` batch (the axes are
  near-decoupled in attitude mode; each swarm's pbest/gbest use its own axis' normalized
  ISE). A vehicle that diverges costs inf on every axis -- the price of flying the swarms
  together. Every particle of an iteration flies the same noise seed (common random
  numbers: particles are compared on the same noise, not on their luck); each iteration
  draws a fresh seed, so the search does not over-fit one noise realization. The final
  gains are rounded to float32 (what the param store holds) and flown once more, with the
  defaults, on the scenario's own seed for the report.

Bounds (:func:`gain_bounds`) default to each gain param's declared [min, max], narrowed to
[max(min, default/10), min(max, default·10)]: the declared min is 0 for every gain (no
log-space bound), and two decades around a stable default is where a tuned gain lives.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from autopilot.tuning.batch_eval import AXES, default_gains, evaluate, scored_axes
from params.names import GAIN_PARAMS
from simlink.contract.scenario import Scenario

__all__ = [
    "C1",
    "C2",
    "CHI",
    "PsoConfig",
    "PsoResult",
    "TuneResult",
    "apply_gains",
    "gain_bounds",
    "iteration_seeds",
    "log_uniform_sample",
    "minimize",
    "tune_gains",
]

CHI = 0.7298        # Clerc–Kennedy constriction factor for φ = c1 + c2 = 4.1
C1 = 2.05           # cognitive acceleration
C2 = 2.05           # social acceleration
BOUND_DECADE = 10.0  # default lower gain bound: default / 10 (within min/max)

ProgressFn = Callable[[int, int, np.ndarray], None]


@dataclass(frozen=True)
class PsoConfig:
    """Swarm parameters (docs/smesc.md: χ = 0.7298, c1 = c2 = 2.05; size, iterations, seed free)."""

    swarm_size: int = 30
    iterations: int = 50          # swarm evaluations, the initial one included
    chi: float = CHI
    c1: float = C1
    c2: float = C2
    velocity_clamp: float = 0.5   # |v| <= this × (upper − lower), per dimension
    seed: int = 1

    def __post_init__(self):
        if self.swarm_size < 2 or self.iterations < 1:
            raise ValueError("need swarm_size >= 2 and iterations >= 1")
        if not 0.0 < self.velocity_clamp <= 1.0:
            raise ValueError("velocity_clamp must be in (0, 1]")
        if self.seed < 0:
            raise ValueError("seed must be non-negative")


@dataclass(frozen=True)
class PsoResult:
    """Outcome of :func:`minimize`, per swarm."""

    best_position: np.ndarray     # (swarms, D)
    best_cost: np.ndarray         # (swarms,)
    history: np.ndarray           # (iterations, swarms): gbest cost after each iteration
    iteration_seeds: np.ndarray   # (iterations,): the noise seed handed to each evaluation
    evaluations: int              # particle evaluations per swarm


def iteration_seeds(seed: int, iterations: int) -> np.ndarray:
    """The per-iteration noise seeds :func:`minimize` uses for ``seed``."""
    _, noise = np.random.SeedSequence(seed).spawn(2)
    return noise.generate_state(iterations, dtype=np.uint32)


def minimize(objective: Callable[[np.ndarray, int, int], np.ndarray], lower, upper,
             config: PsoConfig = PsoConfig(), initial=None,
             progress: ProgressFn | None = None, swarms: int | None = None) -> PsoResult:
    """Minimize with one constriction PSO per swarm, all swarms evaluated in one call.

    Parameters
    ----------
    objective : callable
        ``objective(x, iteration, seed) -> costs``; ``x`` is (swarms, S, D), costs (swarms, S).
    lower, upper : array_like, (D,) or (swarms, D)
        Search box per swarm (finite, lower < upper).
    config : PsoConfig
    initial : array_like (swarms, D), optional
        A position every swarm starts one particle at (clipped into the box).
    progress : callable, optional
        ``progress(done, total, gbest_costs)`` after every evaluation.
    swarms : int, optional
        Number of swarms when the bounds are shared (default: the bounds' leading size).
    """
    lower = np.atleast_2d(np.asarray(lower, dtype=float))
    upper = np.atleast_2d(np.asarray(upper, dtype=float))
    lower, upper = np.broadcast_arrays(lower, upper)
    if swarms is not None:
        lower = np.broadcast_to(lower, (swarms, lower.shape[1]))
        upper = np.broadcast_to(upper, (swarms, upper.shape[1]))
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower < upper)):
        raise ValueError("bounds must be finite with lower < upper")
    swarms, dims = lower.shape
    size = config.swarm_size
    lo, hi = lower[:, None, :], upper[:, None, :]
    width = hi - lo
    v_max = config.velocity_clamp * width
    swarm_seq, _ = np.random.SeedSequence(config.seed).spawn(2)
    rng = np.random.Generator(np.random.PCG64(swarm_seq))
    seeds = iteration_seeds(config.seed, config.iterations)

    x = lo + rng.random((swarms, size, dims)) * width
    if initial is not None:
        x[:, 0, :] = np.clip(np.broadcast_to(np.asarray(initial, dtype=float), (swarms, dims)),
                             lower, upper)
    v = np.clip((lo + rng.random((swarms, size, dims)) * width - x) / 2.0, -v_max, v_max)

    def cost_of(positions, iteration):
        costs = np.asarray(objective(positions.copy(), iteration, int(seeds[iteration])),
                           dtype=float)
        if costs.shape != (swarms, size):
            raise ValueError(f"objective returned shape {costs.shape}, expected {(swarms, size)}")
        return np.where(np.isnan(costs), np.inf, costs)

    cost = cost_of(x, 0)
    p_best, p_cost = x.copy(), cost.copy()
    rows = np.arange(swarms)
    best = np.argmin(p_cost, axis=1)
    g_best, g_cost = p_best[rows, best].copy(), p_cost[rows, best].copy()
    history = np.empty((config.iterations, swarms))
    history[0] = g_cost
    if progress is not None:
        progress(1, config.iterations, g_cost.copy())
    for iteration in range(1, config.iterations):
        r1 = rng.random((swarms, size, dims))
        r2 = rng.random((swarms, size, dims))
        v = config.chi * (v + config.c1 * r1 * (p_best - x) + config.c2 * r2 * (g_best[:, None] - x))
        v = np.clip(v, -v_max, v_max)
        x = x + v
        outside = (x < lo) | (x > hi)
        x = np.clip(x, lo, hi)
        v[outside] = 0.0                       # clip and stop at the bound
        cost = cost_of(x, iteration)
        improved = cost < p_cost
        p_best[improved] = x[improved]
        p_cost[improved] = cost[improved]
        best = np.argmin(p_cost, axis=1)
        better = p_cost[rows, best] < g_cost
        g_best[better] = p_best[rows, best][better]
        g_cost[better] = p_cost[rows, best][better]
        history[iteration] = g_cost
        if progress is not None:
            progress(iteration + 1, config.iterations, g_cost.copy())
    return PsoResult(g_best, g_cost, history, seeds, size * config.iterations)


# ---------------------------------------------------------------------------------------
# PID gain tuning on the batched closed loop
# ---------------------------------------------------------------------------------------

def gain_bounds(schema, overrides: Mapping[str, tuple[float, float]] | None = None,
                axes: Sequence[str] = AXES) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(low, high) of (Kp, Ki, Kd) per axis, linear units, all > 0 (searched in log space).

    Default per gain param: [max(min, default/10), max] of its declaration (docs/smesc.md: the
    params' bounds, which are set from the loops' stability margins; a default of 0 falls
    back to [max/1000, max]). ``overrides`` maps param names to
    explicit (low, high), which must lie inside the declared [min, max] and be > 0.
    """
    overrides = dict(overrides or {})
    unknown = set(overrides) - {name for names in GAIN_PARAMS.values() for name in names}
    if unknown:
        raise ValueError(f"bounds for unknown or non-gain params: {sorted(unknown)}")
    out = {}
    for axis in axes:
        lows, highs = [], []
        for name in GAIN_PARAMS[axis]:
            defn = schema[name]
            if name in overrides:
                low, high = (float(v) for v in overrides[name])
                if not (defn.min <= low < high <= defn.max and low > 0.0):
                    raise ValueError(f"{name}: bounds [{low}, {high}] must satisfy "
                                     f"0 < low < high within [{defn.min}, {defn.max}]")
            elif defn.default > 0.0:
                low = max(defn.min, defn.default / BOUND_DECADE)
                high = defn.max
            else:
                low, high = max(defn.min, defn.max / 1000.0), defn.max
            if not 0.0 < low < high:
                raise ValueError(f"{name}: no positive search range in [{defn.min}, {defn.max}]")
            lows.append(low)
            highs.append(high)
        out[axis] = (np.array(lows), np.array(highs))
    return out


@dataclass(frozen=True)
class TuneResult:
    """Outcome of :func:`tune_gains`; gains are (Kp, Ki, Kd), float32-rounded."""

    axes: tuple[str, ...]
    gains: dict[str, np.ndarray]
    best_ise: dict[str, float]            # gbest cost of the search (its iteration's noise)
    validation_ise: dict[str, float]      # tuned gains flown on the scenario's own seed
    default_ise: dict[str, float]         # the base gains on the same flight
    bounds: dict[str, tuple[np.ndarray, np.ndarray]]
    history: dict[str, np.ndarray]        # gbest ISE after each iteration, per axis
    config: PsoConfig
    flights: int
    wall_time_s: float
    extra: dict = field(default_factory=dict)


def _float32(values, low, high) -> np.ndarray:
    """Round to float32 (the param store's precision) without leaving [low, high]."""
    out = []
    for value, lo, hi in zip(np.asarray(values, dtype=float), low, high):
        rounded = np.float32(value)
        if float(rounded) > hi:
            rounded = np.nextafter(np.float32(hi), np.float32(-np.inf))
            rounded = rounded if float(rounded) >= lo else np.float32(value)
        elif float(rounded) < lo:
            rounded = np.nextafter(np.float32(lo), np.float32(np.inf))
        out.append(float(rounded))
    return np.array(out)


def tune_gains(scenario: Scenario, base_params: Mapping[str, float],
               bounds: Mapping[str, tuple[np.ndarray, np.ndarray]],
               config: PsoConfig = PsoConfig(), axes: Sequence[str] | None = None,
               workers: int = 1, progress: ProgressFn | None = None,
               executor=None, sensors: bool | None = None) -> TuneResult:
    """PSO of the PID gains of ``axes`` (default: the axes ``bounds`` covers) on ``scenario``.

    ``base_params`` holds every other param and the starting gains (particle 0 of each
    swarm); the result's gains are what a ``.params`` file should carry. ``executor`` (a
    ``concurrent.futures`` executor from :func:`autopilot.tuning.executors.open_executor`) runs each
    iteration's batch split in ``workers`` parts on a local pool or a Dask cluster.
    ``sensors``: the loop the particles fly (:func:`autopilot.tuning.batch_eval.evaluate`):
    None, the scenario's own (the sensors unless it says ``sensors: false``), as the vehicle
    flies it; False the paper's measured-state model.
    """
    sensors = bool(scenario.sensors if sensors is None else sensors)
    started = time.perf_counter()
    axes = tuple(bounds) if axes is None else tuple(axes)
    if not axes or any(a not in AXES for a in axes):
        raise ValueError(f"axes must be a non-empty subset of {AXES}")
    base = dict(base_params)
    start = default_gains(base)
    missing = [a for a in axes if a not in scored_axes(scenario)]
    if missing:
        raise ValueError(f"{scenario.name} has no step on {missing}: nothing to tune there")
    log_lo = np.log(np.stack([bounds[a][0] for a in axes]))
    log_hi = np.log(np.stack([bounds[a][1] for a in axes]))
    initial = np.log(np.stack([np.clip(start[a], bounds[a][0], bounds[a][1]) for a in axes]))

    def objective(log_gains: np.ndarray, iteration: int, seed: int) -> np.ndarray:
        flown = {axis: np.exp(log_gains[j]) for j, axis in enumerate(axes)}
        result = evaluate(scenario, flown, base, seeds=seed, workers=workers, executor=executor,
                          sensors=sensors)
        return np.stack([result.ise[axis] for axis in axes])

    found = minimize(objective, log_lo, log_hi, config, initial=initial, progress=progress)
    tuned = {axis: _float32(np.exp(found.best_position[j]), *bounds[axis])
             for j, axis in enumerate(axes)}
    final = evaluate(scenario, {a: np.stack([tuned.get(a, start[a]), start[a]]) for a in AXES},
                     base, seeds=scenario.seed, sensors=sensors)
    return TuneResult(
        axes=axes, gains=tuned,
        best_ise={axis: float(found.best_cost[j]) for j, axis in enumerate(axes)},
        validation_ise={axis: float(final.ise[axis][0]) for axis in axes},
        default_ise={axis: float(final.ise[axis][1]) for axis in axes},
        bounds={axis: bounds[axis] for axis in axes},
        history={axis: found.history[:, j].copy() for j, axis in enumerate(axes)},
        config=config, flights=found.evaluations + 2,
        wall_time_s=time.perf_counter() - started,
        extra={"iteration_seeds": found.iteration_seeds.tolist(),
               "loop": "sensors" if sensors else "state"})


def apply_gains(store, gains: Mapping[str, np.ndarray]) -> None:
    """Write tuned (Kp, Ki, Kd) per axis into a :class:`params.store.ParamStore`."""
    for axis, values in gains.items():
        for name, value in zip(GAIN_PARAMS[axis], values):
            store.set(name, float(value))


def log_uniform_sample(bounds: Mapping[str, tuple[np.ndarray, np.ndarray]], n: int,
                       seed: int) -> dict[str, np.ndarray]:
    """N gain sets drawn log-uniformly within ``bounds`` (e.g. a Monte Carlo of gains)."""
    rng = np.random.Generator(np.random.PCG64(seed))
    return {axis: np.exp(rng.uniform(np.log(lo), np.log(hi), (n, 3)))
            for axis, (lo, hi) in bounds.items()}
