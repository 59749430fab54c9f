"""Sliding Mode Extremum Seeking Control of PID gains (docs/smesc.md). Pure: no I/O, no clock.

One :class:`SmescAxis` tunes one loop's θ = (Kp, Ki, Kd). It is stepped once per measured
evaluation window with that window's cost J (the normalized ISE of eq. 15) and returns the
gains to fly next. It works on log-gains and on log J, so ρ and β are scale-free ("J falls
ρ·100 % per window") and the paper's single parameter set (K = 0.1, β = 0.05, ρ = 0.02)
serves every axis.

The law (discrete, one update per window; docs/smesc.md):

    z_k = ln J_k                      cost of the window just measured
    g_k = g_{k-1} − ρ                 eq. (18), the falling target (g_0 = z_0)
    S_k = z_k − g_k                   eq. (17), the sliding variable
    θ_i ← θ_i + K · σ(sin(π S_k / β + (i − 1) π / n)),   σ(x) = sat(x / ε)

The n = 3 phase-shifted switching functions give sign vectors that span every direction, so
while ∇J ≠ 0 some phase of S descends; the ramp g forces S through the phases until the
descending one holds S ≈ const (sliding: K·|∇J| > ρ). The boundary layer ε removes chattering.

The paper's eq. (20), θ̇ = K·sat(S/β) with a positive diagonal K, moves every gain along one
fixed ray; it is kept as ``law="paper-eq20"`` so the experiments can show what it does (it
cannot turn around when "all gains up" stops being downhill, and S grows while the gains run
to their bounds).

Practical safeguards (what a flight stack needs on top of the law):

* **re-sync** — when S runs far above the band (S > ``resync_beta``·β) the ramp has fallen
  below the reachable cost; g is reset to z − β so the law keeps working instead of
  saturating in one phase;
* **best gains** — the lowest-cost gains seen are remembered;
* **divergence guard** — a window costing more than ``divergence_ratio`` × the best cost
  reverts to the best gains (and re-syncs g);
* **bounds** — log-gains are clamped to the bounds given (the params' min/max, narrowed to a
  factor of the initial gains).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

LAWS = ("classic", "paper-eq20")


@dataclass(frozen=True)
class SmescConfig:
    """Tuning of the tuner. Units: log-gain per window (K), log-cost (β, ρ)."""

    gain_k: float = 0.15            # K (SMESC_K; the paper's Table 2 has 0.1)
    beta: float = 0.3               # β (SMESC_BETA; paper: 0.05)
    rho: float = 0.05               # ρ (SMESC_RHO; paper: 0.02)
    boundary_eps: float = 0.3       # ε of σ(x) = sat(x/ε) (SMESC_EPS default)
    law: str = "classic"
    resync: bool = True
    resync_beta: float = 4.0        # re-sync g when S > resync_beta · β
    divergence_ratio: float = 2.0   # revert to the best gains when J > ratio · J_best

    def __post_init__(self):
        if self.law not in LAWS:
            raise ValueError(f"law must be one of {LAWS}, got {self.law!r}")
        for name in ("gain_k", "beta", "rho", "boundary_eps", "resync_beta"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if self.resync_beta < 3.0:
            # below 3β a re-sync can fire on every update (and below 1 it would raise S)
            raise ValueError(f"resync_beta must be >= 3, got {self.resync_beta!r}")
        if not (math.isfinite(self.divergence_ratio) and self.divergence_ratio > 1.0):
            raise ValueError(f"divergence_ratio must be > 1, got {self.divergence_ratio!r}")


def saturate(x: float) -> float:
    return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)


@dataclass(frozen=True)
class SmescStep:
    """What one update saw and did (for telemetry and the cost history)."""

    cost: float
    g: float                 # in log-cost units
    s: float                 # S = ln J − g
    gains: tuple[float, ...]
    reverted: bool = False
    resynced: bool = False


@dataclass
class SmescAxis:
    """SMESC on one PID loop's gains."""

    config: SmescConfig
    initial_gains: tuple[float, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    theta: list[float] = field(init=False)
    g: float | None = field(init=False, default=None)
    best_cost: float = field(init=False, default=math.inf)
    best_theta: list[float] = field(init=False)
    updates: int = field(init=False, default=0)
    last: SmescStep | None = field(init=False, default=None)

    def __post_init__(self):
        n = len(self.initial_gains)
        if not (len(self.lower) == len(self.upper) == n) or n == 0:
            raise ValueError("gains and bounds must have the same, non-zero length")
        for value, lo, hi in zip(self.initial_gains, self.lower, self.upper):
            if not (0.0 < lo <= value <= hi and math.isfinite(hi)):
                raise ValueError(f"need 0 < lower <= gain <= upper, got {lo}, {value}, {hi}")
        self._log_lo = [math.log(v) for v in self.lower]
        self._log_hi = [math.log(v) for v in self.upper]
        self.theta = [math.log(v) for v in self.initial_gains]
        self.best_theta = list(self.theta)

    @property
    def gains(self) -> tuple[float, ...]:
        return self._to_gains(self.theta)

    @property
    def best_gains(self) -> tuple[float, ...]:
        return self._to_gains(self.best_theta)

    def _to_gains(self, theta: list[float]) -> tuple[float, ...]:
        # exp(log(x)) can differ from x by an ulp: clamp so a gain on its bound stays inside
        return tuple(min(max(math.exp(t), lo), hi) for t, lo, hi in zip(theta, self.lower, self.upper))

    def _clamp(self) -> None:
        self.theta = [min(max(t, lo), hi) for t, lo, hi in zip(self.theta, self._log_lo, self._log_hi)]

    def update(self, cost: float) -> tuple[float, ...]:
        """Take the cost J (> 0) of the window flown with :attr:`gains`; return the next gains.

        A non-finite or non-positive cost (a diverged window) counts as divergence.
        """
        cfg = self.config
        self.updates += 1
        if not (math.isfinite(cost) and cost > 0.0):
            return self._revert(cost)
        z = math.log(cost)
        if cost < self.best_cost:
            self.best_cost = cost
            self.best_theta = list(self.theta)
        elif cost > cfg.divergence_ratio * self.best_cost:
            return self._revert(cost)
        resynced = False
        if self.g is None:
            self.g = z                                    # eq. (18): g(0) = J(θ0)
        else:
            self.g -= cfg.rho                             # ġ = −ρ
        s = z - self.g                                    # eq. (17)
        if cfg.resync and s > cfg.resync_beta * cfg.beta:
            # the ramp fell out of reach: pull g back up by whole periods 2β of the switching
            # functions, so the phase (the search direction) is kept and g stays near z
            periods = math.floor((s - cfg.beta) / (2.0 * cfg.beta))
            self.g += periods * 2.0 * cfg.beta
            s = z - self.g
            resynced = True
        n = len(self.theta)
        if cfg.law == "classic":
            phase = math.pi * s / cfg.beta
            for i in range(n):
                switch = math.sin(phase + i * math.pi / n)
                self.theta[i] += cfg.gain_k * saturate(switch / cfg.boundary_eps)
        else:   # the paper's literal eq. (20): every gain along K·sat(S/β)
            step = cfg.gain_k * saturate(s / cfg.beta)
            for i in range(n):
                self.theta[i] += step
        self._clamp()
        self.last = SmescStep(cost, self.g, s, self.gains, resynced=resynced)
        return self.gains

    def revert(self) -> tuple[float, ...]:
        """Back to the best gains seen, now (the session's excursion guard)."""
        return self._revert(math.nan)

    def rebase(self) -> None:
        """Forget the costs seen so far (they were measured on another excitation or
        another vehicle): the ramp restarts and the best-gains memory starts from the gains
        flown now, at the next update's cost."""
        self.g = None
        self.best_cost = math.inf
        self.best_theta = list(self.theta)

    def _revert(self, cost: float) -> tuple[float, ...]:
        """Divergence guard: back to the best gains seen, ramp restarted from their cost."""
        self.theta = list(self.best_theta)
        if math.isfinite(self.best_cost):
            self.g = math.log(self.best_cost)
        self.last = SmescStep(cost, self.g if self.g is not None else math.nan, math.nan,
                              self.gains, reverted=True)
        return self.gains
