"""Tests for autopilot.core.smesc: the SMESC law on static cost maps, the paper's eq. (20), safeguards.

Everything is deterministic: static maps J(θ) evaluated at θ = ln(axis.gains), seeded numpy
noise, hypothesis with ``derandomize=True, database=None``.

The expected numbers below were measured with the law as written (autopilot/core/smesc.py at the
time of writing) and are stated next to each tolerance. Each tolerance leaves a margin over the
measured value and sits well below what a broken law reaches (the phase shifts removed, ε ≥ 1,
the one-ray eq. (20)); those "broken" numbers are computed in closed form in the comments.

Notes on the discrete law (one update per measured window), found while measuring:

* A full-switching step moves ln J by about K·|∇ln J|. When that is comparable to the period
  2β of the switching functions the phase of S is aliased from one update to the next, and the
  law wanders instead of sliding. With the default K = 0.1, β = 0.05 the 1-D maps below are
  therefore chosen with |d ln J / d ln k| ≈ 0.35 at the start: K·|∇ln J| ≈ 0.035 lies between
  ρ = 0.02 (the sliding condition K·|∇ln J| > ρ) and β = 0.05 (no aliasing). On steeper 1-D
  maps (e.g. w = 0.5, 1) the default config often did not get within 0.05 of k* in 150 updates.
* The default set has 2β/ρ = 5, an integer: on a noise-free map a 5-update cycle with no net
  gain change (e.g. +K, −K, −K, +K, 0) advances S by exactly one period 2β and so repeats
  for ever (re-sync shifts g by whole periods and keeps it exact). Measured on the 1-D map with
  k* = k0/3 · e^d, d ∈ [−0.1, 0.1]: 16 of 41 starts were still stuck after 60 updates (none with
  β = 0.0513 or ρ = 0.0193). Noise breaks these cycles, which is why the 3-D test uses noise;
  the noise-free 3-D map stalls at J/J_init = 0.42 (optimum 0.305).
* Reversing the sign of the update is *not* observable in the long run for the classic law:
  −σ(sin(πS/β + φ)) = σ(sin(π(S + β)/β + φ)), i.e. it is the same law with g shifted by β. So
  the sign convention is pinned by the first updates (test_first_updates_pin_phase_and_sign),
  not by convergence.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from autopilot.core.smesc import LAWS, SmescAxis, SmescConfig, saturate
from params.schema import ParamSchema

PROP = settings(derandomize=True, database=None, deadline=None, max_examples=300,
                suppress_health_check=[HealthCheck.too_slow])

# The paper's Table 2 set with the SMESC_EPS default (params/smesc.yaml). NB: the dataclass
# default of boundary_eps is 0.5, the param default 0.3; the flight stack always passes the param.
DEFAULT = SmescConfig(gain_k=0.1, beta=0.05, rho=0.02, boundary_eps=0.3)
# Five times smaller steps and ramp, same ρ/K.
SMALL = SmescConfig(gain_k=0.02, beta=0.05, rho=0.004, boundary_eps=0.3)

K0_3D = (0.25, 0.05, 0.05)      # ATT_ROLL_KP/KI/KD defaults
SPAN = 10.0                     # bounds: [k0 / 10, k0 · 10], ±2.30 in log units


def make_axis(config: SmescConfig, k0, span: float = SPAN) -> SmescAxis:
    k0 = tuple(k0)
    return SmescAxis(config, k0, tuple(k / span for k in k0), tuple(k * span for k in k0))


def log_gains(axis: SmescAxis) -> np.ndarray:
    return np.log(np.array(axis.gains))


def test_default_config_matches_params():
    # SmescConfig's defaults are the shipped params' (chosen from the sliding conditions,
    # params/README.md); the law tests below use the paper's Table 2 set (DEFAULT), for
    # which their tolerances were measured.
    d = ParamSchema.load().defaults()
    shipped = SmescConfig()
    assert d["SMESC_K"] == pytest.approx(shipped.gain_k, rel=1e-6)
    assert d["SMESC_BETA"] == pytest.approx(shipped.beta, rel=1e-6)
    assert d["SMESC_RHO"] == pytest.approx(shipped.rho, rel=1e-6)
    assert d["SMESC_EPS"] == pytest.approx(shipped.boundary_eps, rel=1e-6)
    assert d["SMESC_DIV_RAT"] == pytest.approx(shipped.divergence_ratio, rel=1e-6)
    assert (DEFAULT.gain_k, DEFAULT.beta, DEFAULT.rho) == (0.1, 0.05, 0.02)   # paper Table 2
    assert d["SMESC_LAW"] == 0 and LAWS[0] == "classic"


# ---------------------------------------------------------------------------------------------
# 1-D static map J(k) = J0 · (1 + w (ln k − ln k*)²)
# ---------------------------------------------------------------------------------------------

W_1D = 0.2      # at |ln k0 − ln k*| = ln 3 = 1.10: d ln J/d ln k = 2·0.2·1.10 / 1.24 = 0.35
J0_1D = 0.37    # any scale: the law works on ln J


def run_1d(config: SmescConfig, factor: float, updates: int, k0: float = 0.25):
    """Fly ``updates`` windows on the 1-D map; return (best, current) log errors per update."""
    k_star = k0 * factor
    axis = make_axis(config, (k0,))
    best_err, cur_err = [], []
    for _ in range(updates):
        (k,) = axis.gains
        axis.update(J0_1D * (1.0 + W_1D * (math.log(k) - math.log(k_star)) ** 2))
        best_err.append(abs(math.log(axis.best_gains[0] / k_star)))
        cur_err.append(abs(math.log(axis.gains[0] / k_star)))
    return best_err, cur_err


@pytest.mark.parametrize("factor", [3.0, 1.0 / 3.0], ids=["k*=3k0", "k*=k0/3"])
def test_1d_default_config_converges(factor):
    # Measured (default config, w = 0.2, start ln 3 = 1.10 away from k*):
    #   best |ln k − ln k*| after 60 updates: 0.0146 (k* = 3 k0), 0.0131 (k* = k0/3);
    #   first below 0.05 at update 15 / 17; then the current gains chatter around k* with
    #   amplitude ≤ 0.183 (about 2 steps K) over updates 30..60.
    best_err, cur_err = run_1d(DEFAULT, factor, 60)
    assert best_err[0] == pytest.approx(math.log(3.0))
    assert best_err[-1] < 0.05
    assert max(cur_err[30:]) < 0.25
    # and it got there within 30 updates (measured 15 / 17)
    assert min(best_err[:30]) < 0.05


@pytest.mark.parametrize("factor", [3.0, 1.0 / 3.0], ids=["k*=3k0", "k*=k0/3"])
def test_1d_smaller_steps_converge_tighter(factor):
    # K = 0.02, ρ = 0.004 (same ρ/K): K·|∇ln J| = 0.007 > ρ, far below β — the
    # quasi-continuous regime. Measured: best error after 200 updates 0.0034 (k* = 3 k0),
    # 0.0007 (k* = k0/3), first below 0.01 at update 90 / 102; current gains chatter ≤ 0.121
    # over updates 150..200 (vs 0.183 for K = 0.1); best error after 30 updates 0.74 / 0.91.
    best_err, cur_err = run_1d(SMALL, factor, 200)
    assert best_err[-1] < 0.01
    assert max(cur_err[150:]) < 0.15
    # it is slower: five times smaller steps cannot cover ln 3 in 30 updates
    assert min(best_err[:30]) > 0.5


def test_first_updates_pin_phase_and_sign():
    # Update 1: g0 = z0, S = 0: phases 0, π/3, 2π/3 → sin = 0, 0.866, 0.866 → σ = sat(sin/0.3)
    # = 0, 1, 1: θ moves by K·(0, 1, 1) = (0, 0.1, 0.1) on any cost.
    # Update 2 with the same cost: S = ρ = 0.02, πS/β = 0.4π: sin(0.4π) = 0.951,
    # sin(0.4π + π/3) = 0.743, sin(0.4π + 2π/3) = −0.208 → σ = 1, 1, −0.693.
    axis = make_axis(DEFAULT, K0_3D)
    theta0 = log_gains(axis)
    axis.update(1.0)
    assert axis.last.s == 0.0
    np.testing.assert_allclose(log_gains(axis) - theta0, [0.0, 0.1, 0.1], atol=1e-12)
    axis.update(1.0)
    assert axis.last.s == pytest.approx(0.02, abs=1e-12)
    expected = [saturate(math.sin(0.4 * math.pi + i * math.pi / 3) / 0.3) for i in range(3)]
    assert expected[2] == pytest.approx(-0.6930, abs=1e-4)
    np.testing.assert_allclose(log_gains(axis) - theta0,
                               [0.1 * expected[0], 0.1 + 0.1 * expected[1], 0.1 + 0.1 * expected[2]],
                               atol=1e-12)


# ---------------------------------------------------------------------------------------------
# 3-D static map J(θ) = 1 + Σ w_i (θ_i − θ*_i)², θ relative to ln k0
# ---------------------------------------------------------------------------------------------

STAR_3D = np.array([0.8, -0.6, 0.4])   # Kp up, Ki down, Kd up: off every axis and off (1,1,1)
W_3D = np.array([2.0, 1.0, 4.0])       # different curvatures
NOISE = 0.03                           # J · (1 + 0.03 u), u uniform in [−1, 1], seeded
SEEDS = range(8)
UPDATES_3D = 800


def j3(rel_theta) -> float:
    return float(1.0 + np.sum(W_3D * (np.asarray(rel_theta) - STAR_3D) ** 2))


J_INIT_3D = j3([0.0, 0.0, 0.0])        # 1 + 2·0.64 + 0.36 + 4·0.16 = 3.28
J_OPT_RATIO = 1.0 / J_INIT_3D          # 0.305: the best any law can do

# Best J reachable along the ray t·(1, 1, 1) (all gains moved together, as eq. (20) and a law
# without phase shifts do): t* = Σ w s / Σ w = 2.6/7 = 0.371, J = 1 + 1.314 → ratio 0.706.
_T_RAY = float(np.sum(W_3D * STAR_3D) / np.sum(W_3D))
J_RAY_RATIO = j3([_T_RAY] * 3) / J_INIT_3D
# Best J on the plane θ1 − θ2 + θ3 = 0 (the reach of ε = 1, see below): with n = (1, −1, 1),
# excess = (n·θ*)² / (nᵀ W⁻¹ n) = 1.8² / 1.75 = 1.851 → J = 2.851, ratio 0.8693.
_N_PLANE = np.array([1.0, -1.0, 1.0])
J_PLANE_RATIO = (1.0 + float(_N_PLANE @ STAR_3D) ** 2 / float(np.sum(_N_PLANE ** 2 / W_3D))) / J_INIT_3D


def run_3d(config: SmescConfig, seed: int | None, updates: int = UPDATES_3D, on_step=None):
    axis = make_axis(config, K0_3D)
    theta0 = log_gains(axis)
    rng = np.random.default_rng(seed) if seed is not None else None
    for _ in range(updates):
        before = log_gains(axis)
        cost = j3(before - theta0)
        if rng is not None:
            cost *= 1.0 + NOISE * rng.uniform(-1.0, 1.0)
        axis.update(cost)
        if on_step is not None:
            on_step(before - theta0, log_gains(axis) - theta0)
    best_rel = np.log(np.array(axis.best_gains)) - theta0
    return axis, best_rel


def test_3d_reference_numbers():
    assert J_INIT_3D == pytest.approx(3.28)
    assert J_OPT_RATIO == pytest.approx(0.3049, abs=1e-4)
    assert J_RAY_RATIO == pytest.approx(0.7055, abs=1e-4)
    assert J_PLANE_RATIO == pytest.approx(0.8693, abs=1e-4)


@pytest.mark.parametrize("seed", SEEDS)
def test_3d_classic_reaches_minimum_off_every_axis(seed):
    # Default config, ±3 % uniform noise, 800 updates. Measured over seeds 0..7: true
    # J(best θ)/J_init ≤ 0.311 (optimum 0.305), max_i |best θ_i − θ*_i| ≤ 0.108; over 100 seeds
    # ≤ 0.312 and ≤ 0.120. Without the phase shifts the gains move along (1,1,1) and cannot go
    # below 0.706; with ε = 1 they stay on a plane and cannot go below 0.869.
    # The law is slow and chaotic here: after 600 updates the worst of 100 seeds was at 0.338,
    # after 300 the worst of 20 seeds at 0.71; a last-ulp change in the arithmetic changes individual runs, hence
    # tolerances set from 100 seeds rather than from the 8 run here.
    axis, best_rel = run_3d(DEFAULT, seed)
    assert j3(best_rel) / J_INIT_3D < 0.33
    assert np.max(np.abs(best_rel - STAR_3D)) < 0.2
    # the recorded best cost is the noisy one: within 3 % of the true cost at the best gains
    assert axis.best_cost == pytest.approx(j3(best_rel), rel=NOISE + 1e-9)


@pytest.mark.parametrize("seed", SEEDS)
def test_3d_eps_1_stays_on_a_plane(seed):
    # With ε ≥ 1, σ(x) = sat(x/ε) = x/ε on [−1, 1]: the updates are K/ε · sin(φ + (i−1)π/3),
    # and sin(φ + 2π/3) = sin(φ + π/3) − sin(φ), so Δθ1 − Δθ2 + Δθ3 = 0 on every update: θ
    # stays on the plane n·θ = n·θ0 with n = (1, −1, 1) (reverts go back to a best θ on that
    # plane; the bounds, ±2.3, are not reached). θ* has n·θ* = 1.8, so J can only fall to the
    # plane's minimum, 0.8693 J_init (measured J(best)/J_init: 0.8694 .. 0.8742 over the
    # seeds), whereas ε = 0.3 (test above, same seeds and noise) reaches ≤ 0.311.
    eps1 = SmescConfig(gain_k=0.1, beta=0.05, rho=0.02, boundary_eps=1.0)

    def check(before, after):
        assert abs(_N_PLANE @ (after - before)) < 1e-9

    _, best_rel = run_3d(eps1, seed, on_step=check)
    assert abs(_N_PLANE @ best_rel) < 1e-9
    assert j3(best_rel) / J_INIT_3D >= J_PLANE_RATIO - 1e-9
    assert j3(best_rel) / J_INIT_3D > 0.85


def test_sinusoids_are_linearly_dependent():
    # The identity behind the plane: sin(φ + 2π/3) = sin(φ + π/3) − sin(φ) for every φ, whereas
    # the saturated σ(sin(·)/0.3) functions are not related that way.
    phi = np.linspace(0.0, 2.0 * np.pi, 721)
    s0, s1, s2 = (np.sin(phi + i * np.pi / 3) for i in range(3))
    np.testing.assert_allclose(s2, s1 - s0, atol=1e-12)
    sat = np.vectorize(lambda x: saturate(x / 0.3))
    assert np.max(np.abs(sat(s2) - (sat(s1) - sat(s0)))) > 0.5


# ---------------------------------------------------------------------------------------------
# the paper's literal eq. (20): θ̇ = K·sat(S/β) on every gain
# ---------------------------------------------------------------------------------------------

EQ20 = SmescConfig(gain_k=0.1, beta=0.05, rho=0.02, boundary_eps=0.3, law="paper-eq20")


@pytest.mark.parametrize("seed", [None, 0, 1, 2])
def test_eq20_moves_along_one_ray_and_cannot_reach_mixed_minimum(seed):
    # Same 3-D map: Kp and Kd should go up, Ki down. Every eq. (20) update adds the same
    # K·sat(S/β) to all log-gains (the bounds are symmetric in log units, so even clamping keeps
    # them equal), so the best J is at least the ray minimum 0.706 J_init, while the classic law
    # reaches ≤ 0.33 J_init on the same map. Measured: 0.7061 noise-free, 0.7056 .. 0.7138 with
    # noise; Ki stays 0.96 .. 1.03 (log units) from its optimum.
    def check(before, after):
        d = after - before
        assert np.max(d) - np.min(d) < 1e-12

    _, best_rel = run_3d(EQ20, seed, on_step=check)
    assert np.max(best_rel) - np.min(best_rel) < 1e-12
    assert j3(best_rel) / J_INIT_3D >= J_RAY_RATIO - 1e-9
    assert np.max(np.abs(best_rel - STAR_3D)) > 0.5


STAR_UP = np.array([0.6, 0.3, 0.9])    # "all gains up" is downhill from the start


def j_up(rel_theta) -> float:
    # J = 1 + Σ (θ_i − θ*_i)²: J_init = 1 + 0.36 + 0.09 + 0.81 = 2.26; along the ray t·(1,1,1)
    # the minimum is at t = 0.6 with J = 1.18 (ratio 0.522).
    return float(1.0 + np.sum((np.asarray(rel_theta) - STAR_UP) ** 2))


def test_eq20_improves_then_runs_to_the_bounds():
    # The bare law (no re-sync, no divergence guard). Measured: J falls from 2.26 to 1.18 (best
    # 1.1818 at update 35, t = 0.575); past the ray minimum z rises with every step up, S = z − g
    # grows, sat(S/β) = 1 and every gain climbs by K per update until all reach the upper bound
    # ln 5 = 1.609 at update 46; from there z is constant and S grows by exactly ρ per update
    # (1.5485 at update 47, 1.8085 at update 60, without bound).
    bare = SmescConfig(gain_k=0.1, beta=0.05, rho=0.02, boundary_eps=0.3, law="paper-eq20",
                       resync=False, divergence_ratio=100.0)
    axis = make_axis(bare, K0_3D, span=5.0)
    theta0 = log_gains(axis)
    costs, s = [], []
    for _ in range(100):
        cost = j_up(log_gains(axis) - theta0)
        axis.update(cost)
        costs.append(cost)
        s.append(axis.last.s)
    assert costs[0] == pytest.approx(2.26)
    # it improves at first: the best cost is close to the ray minimum 1.18
    assert axis.best_cost < 1.2
    best_at = int(np.argmin(costs))
    assert 20 < best_at < 50
    # ... and then runs to the bounds
    np.testing.assert_allclose(axis.gains, axis.upper, rtol=1e-12)
    assert costs[-1] == pytest.approx(j_up([math.log(5.0)] * 3))     # 4.24: worse than the start
    # S grows without bound: constant cost at the bound ⇒ S_k − S_{k−1} = ρ exactly
    at_bound = [k for k in range(1, 100) if costs[k] == costs[k - 1] == costs[-1]]
    assert len(at_bound) > 40
    for k in at_bound:
        assert s[k] - s[k - 1] == pytest.approx(0.02, abs=1e-9)
    assert s[-1] > 2.5      # 50 β


def test_eq20_with_safeguards_cycles_between_best_and_divergence():
    # With the default re-sync and divergence guard the run-up is cut off when J exceeds 2×best
    # (measured: at J = 2.40, update 41), the best gains are restored, and the same run-up
    # repeats (every 8 updates after the first, each cycle ends in a revert; re-sync keeps S in
    # the band, between 0.02 and 0.17, so sat(S/β) stays > 0 and the gains keep climbing).
    # The best cost stays ≈ 1.18: the safeguards contain eq. (20) but cannot make it optimize.
    axis = make_axis(EQ20, K0_3D, span=5.0)
    theta0 = log_gains(axis)
    reverts = []
    for k in range(200):
        axis.update(j_up(log_gains(axis) - theta0))
        if axis.last.reverted:
            reverts.append(k)
            np.testing.assert_allclose(axis.gains, axis.best_gains, rtol=0, atol=0)
    assert axis.best_cost < 1.2         # measured 1.1807
    assert reverts[0] == 41
    assert set(np.diff(reverts[1:])) == {8}     # a limit cycle: it never settles
    assert len(reverts) >= 15                   # measured 20 in 200 updates


def test_resync_keeps_the_phase():
    # A cost floor (J = 1 whatever the gains): g falls ρ = 0.02 per update, so S_k = 0.02 k.
    # At k = 11, S = 0.22 > resync_beta·β = 0.2: g is pulled up by floor((0.22 − 0.05)/0.1) = 1
    # period 2β = 0.1, S = 0.12 — the same phase πS/β mod 2π, so the search direction is kept.
    axis = make_axis(DEFAULT, K0_3D)
    s = []
    for k in range(12):
        axis.update(1.0)
        s.append(axis.last.s)
        assert axis.last.resynced == (k == 11)
    np.testing.assert_allclose(s[:11], [0.02 * k for k in range(11)], atol=1e-12)
    assert s[11] == pytest.approx(0.12, abs=1e-12)
    assert math.sin(math.pi * s[11] / 0.05) == pytest.approx(math.sin(math.pi * 0.22 / 0.05), abs=1e-9)
    no_resync = make_axis(SmescConfig(gain_k=0.1, beta=0.05, rho=0.02, boundary_eps=0.3,
                                      resync=False), K0_3D)
    for _ in range(12):
        no_resync.update(1.0)
    assert no_resync.last.s == pytest.approx(0.22, abs=1e-12)


# ---------------------------------------------------------------------------------------------
# properties
# ---------------------------------------------------------------------------------------------

BAD_COSTS = [math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0, -1e300]

costs_st = st.one_of(
    st.floats(min_value=1e-300, max_value=1e300, allow_nan=False, allow_infinity=False),
    st.floats(min_value=0.5, max_value=5.0),          # the realistic range, revisited often
    st.sampled_from(BAD_COSTS),
    st.floats(max_value=0.0, allow_nan=False),
)

configs_st = st.builds(
    SmescConfig,
    gain_k=st.one_of(st.floats(0.001, 1.0), st.just(1.0)),          # SMESC_K range; large K
    beta=st.one_of(st.floats(0.001, 2.0), st.just(0.001)),          # SMESC_BETA; tiny β
    rho=st.floats(0.0001, 1.0),                                     # SMESC_RHO
    boundary_eps=st.floats(0.01, 1.0),                              # SMESC_EPS
    law=st.sampled_from(LAWS),
    resync=st.booleans(),
    resync_beta=st.floats(3.0, 20.0),
    divergence_ratio=st.floats(1.05, 100.0),                        # SMESC_DIV_RAT
)


@st.composite
def axes_st(draw):
    n = draw(st.integers(1, 4))
    gains, lower, upper = [], [], []
    for _ in range(n):
        g = draw(st.floats(1e-3, 1e3))
        # factor 1 puts the gain exactly on its bound
        lo_f = draw(st.one_of(st.just(1.0), st.floats(1.0, 100.0)))
        hi_f = draw(st.one_of(st.just(1.0), st.floats(1.0, 100.0)))
        gains.append(g)
        lower.append(min(g / lo_f, g))
        upper.append(max(g * hi_f, g))
    return draw(configs_st), tuple(gains), tuple(lower), tuple(upper)


@PROP
@given(axes_st(), st.lists(costs_st, min_size=1, max_size=60))
def test_safeguards_hold_for_any_costs(setup, costs):
    config, gains0, lower, upper = setup
    axis = SmescAxis(config, gains0, lower, upper)
    finite = []
    best_flown = axis.gains            # the gains flown when the best cost was measured
    for cost in costs:
        flown = axis.gains
        best_before = axis.best_cost
        best_gains_before = axis.best_gains
        theta_before = list(axis.theta)
        out = axis.update(cost)
        last = axis.last
        assert out == axis.gains == last.gains
        # bounds, on the gains and on the log-gains the law keeps
        for g, lo, hi in zip(out, lower, upper):
            assert lo <= g <= hi
        for t, lo, hi in zip(axis.theta, lower, upper):
            assert math.log(lo) <= t <= math.log(hi)
        # best cost = min of the finite positive costs; best gains = the gains that flew it
        if math.isfinite(cost) and cost > 0.0:
            finite.append(cost)
            if cost < best_before:
                best_flown = flown
        assert axis.best_cost == (min(finite) if finite else math.inf)
        assert axis.best_gains == best_flown
        # divergence guard
        bad = not (math.isfinite(cost) and cost > 0.0)
        diverged = not bad and cost >= best_before and cost > config.divergence_ratio * best_before
        if bad or diverged:
            assert last.reverted
            assert out == axis.best_gains == best_gains_before
            assert math.isnan(last.s)
        else:
            assert not last.reverted
            # one update moves each log-gain by at most K
            for t0, t1 in zip(theta_before, axis.theta):
                assert abs(t1 - t0) <= config.gain_k * (1 + 1e-12) + 1e-12
            assert math.isfinite(last.s)
            assert last.s == pytest.approx(math.log(cost) - last.g, abs=1e-9 * (1 + abs(last.g)))
            if last.resynced:
                # g was pulled up by whole periods 2β: S lands in [β, 3β)
                tol = 1e-9 * (1 + abs(last.g))
                assert config.beta - tol <= last.s < 3 * config.beta + tol
            elif config.resync:
                assert last.s <= config.resync_beta * config.beta + 1e-9 * (1 + abs(last.g))


@settings(PROP, max_examples=150)
@given(axes_st(), st.lists(st.floats(0.01, 100.0), min_size=2, max_size=40), st.floats(1.0001, 50.0))
def test_cost_above_divergence_ratio_reverts(setup, costs, factor):
    config, gains0, lower, upper = setup
    axis = SmescAxis(config, gains0, lower, upper)
    for cost in costs:
        axis.update(cost)
    best = axis.best_cost
    best_gains = axis.best_gains
    spike = best * config.divergence_ratio * factor
    axis.update(spike)
    assert axis.last.reverted
    assert axis.gains == best_gains == axis.best_gains
    assert axis.best_cost == best
    # the ramp restarts from the best cost
    assert axis.g == pytest.approx(math.log(best), abs=1e-12)


@settings(PROP, max_examples=60)
@given(axes_st(), st.sampled_from(BAD_COSTS))
def test_bad_first_cost_keeps_initial_gains(setup, cost):
    config, gains0, lower, upper = setup
    axis = SmescAxis(config, gains0, lower, upper)
    initial = axis.gains
    axis.update(cost)
    assert axis.last.reverted
    assert axis.gains == initial == axis.best_gains
    assert axis.best_cost == math.inf and axis.g is None


@pytest.mark.parametrize("field", ["gain_k", "beta", "rho", "boundary_eps", "resync_beta"])
@pytest.mark.parametrize("value", [0.0, -0.1, math.nan, math.inf, -math.inf])
def test_config_rejects_non_positive_or_non_finite(field, value):
    with pytest.raises(ValueError):
        SmescConfig(**{field: value})


@pytest.mark.parametrize("value", [1.0, 0.5, 0.0, -2.0, math.nan, math.inf])
def test_config_rejects_divergence_ratio(value):
    with pytest.raises(ValueError):
        SmescConfig(divergence_ratio=value)


def test_config_rejects_unknown_law():
    with pytest.raises(ValueError):
        SmescConfig(law="eq20")
    for law in LAWS:
        SmescConfig(law=law)


@PROP
@given(field=st.sampled_from(["gain_k", "beta", "rho", "boundary_eps", "resync_beta"]),
       value=st.one_of(st.floats(max_value=0.0), st.just(math.nan), st.just(math.inf)))
def test_config_rejects_invalid_property(field, value):
    with pytest.raises(ValueError):
        SmescConfig(**{field: value})


@pytest.mark.parametrize("gains, lower, upper", [
    ((), (), ()),                                # empty
    ((1.0,), (0.5, 0.5), (2.0,)),                # length mismatch
    ((1.0,), (0.0,), (2.0,)),                    # lower must be > 0 (log)
    ((1.0,), (1.5,), (2.0,)),                    # gain below lower
    ((3.0,), (0.5,), (2.0,)),                    # gain above upper
    ((1.0,), (0.5,), (math.inf,)),               # infinite upper
    ((math.nan,), (0.5,), (2.0,)),
])
def test_axis_rejects_invalid_bounds(gains, lower, upper):
    with pytest.raises(ValueError):
        SmescAxis(DEFAULT, gains, lower, upper)


def test_resync_below_three_beta_is_rejected():
    """Below 3β a re-sync could fire on every update (below 1 it would even raise S)."""
    with pytest.raises(ValueError, match="resync_beta must be >= 3"):
        SmescConfig(resync_beta=2.9)
