"""Tests for autopilot.core.metrics.

Shape metrics (rise/settling/overshoot) are cross-checked against
``control.step_info`` on the step-relative signal, which is the definition
the spec adopts:  step_info(y_w - y0, t_w - t_step, yfinal=reference - y0)
where ``t_w, y_w`` are the samples at or after the step.  Error integrals
are checked against closed-form values.
"""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.core.metrics import StepMetrics, normalized_ise, step_metrics

SHAPE_KEYS = (
    ("rise_time_s", "RiseTime"),
    ("settling_time_s", "SettlingTime"),
    ("overshoot_pct", "Overshoot"),
)


# --------------------------------------------------------------------------- helpers
def second_order_unit_step(t, wn, zeta):
    """Closed-form unit step of wn^2 / (s^2 + 2 zeta wn s + wn^2), t >= 0."""
    t = np.asarray(t, dtype=float)
    if abs(zeta - 1.0) < 1e-6:
        return 1.0 - np.exp(-wn * t) * (1.0 + wn * t)
    if zeta < 1.0:
        wd = wn * math.sqrt(1.0 - zeta**2)
        return 1.0 - np.exp(-zeta * wn * t) * (
            np.cos(wd * t) + zeta / math.sqrt(1.0 - zeta**2) * np.sin(wd * t)
        )
    root = math.sqrt(zeta**2 - 1.0)
    p1, p2 = wn * (zeta - root), wn * (zeta + root)  # slow, fast pole
    return 1.0 - (p2 * np.exp(-p1 * t) - p1 * np.exp(-p2 * t)) / (p2 - p1)


def step_info_reference(t, y, reference, *, step_time_s=0.0, initial_value=None):
    """step_info on exactly the signal the spec says step_metrics must use."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    w = t >= step_time_s
    y0 = y[w][0] if initial_value is None else initial_value
    return control.step_info(y[w] - y0, t[w] - step_time_s, yfinal=reference - y0)


def assert_shape_matches(m: StepMetrics, info: dict):
    """Rise/settling/overshoot equal step_info's (same samples, same formulas)."""
    for ours, theirs in SHAPE_KEYS:
        a, b = getattr(m, ours), info[theirs]
        if math.isnan(b):
            assert math.isnan(a), f"{ours}: expected nan like step_info, got {a}"
        else:
            assert a == pytest.approx(b, rel=1e-12, abs=1e-12), f"{ours}: {a} != {b}"


# ------------------------------------------------------- cross-checks vs step_info
def test_underdamped_second_order_matches_step_info():
    # wn = 10 rad/s, zeta = 0.4, simulated by python-control itself.
    sys = control.tf([100.0], [1.0, 8.0, 100.0])
    t = np.arange(3001) / 1000.0  # 0..3 s at 1 kHz
    resp = control.step_response(sys, t)
    y = 5.0 * np.squeeze(resp.outputs)  # 0 -> 5 m
    m = step_metrics(t, y, 5.0)
    assert_shape_matches(m, step_info_reference(t, y, 5.0))
    # Sanity against theory: Mp = exp(-pi zeta / sqrt(1 - zeta^2)) = 25.38 %;
    # the sampled peak is within a hair of it at 1 kHz.
    assert m.overshoot_pct == pytest.approx(
        100 * math.exp(-math.pi * 0.4 / math.sqrt(1 - 0.4**2)), rel=1e-3
    )
    # 2 % settling ~ 4 / (zeta wn) = 1 s (envelope rule of thumb, loose).
    assert 0.5 < m.settling_time_s < 1.2


def test_closed_form_helper_matches_control_step_response():
    # The hypothesis test below uses the closed form for speed; check it once.
    t = np.linspace(0, 4, 801)
    for zeta in (0.3, 1.0, 1.7):
        sys = control.tf([49.0], [1.0, 2 * zeta * 7.0, 49.0])
        ref = np.squeeze(control.step_response(sys, t).outputs)
        np.testing.assert_allclose(second_order_unit_step(t, 7.0, zeta), ref, atol=1e-9)


def test_overdamped_matches_step_info_and_has_no_overshoot():
    t = np.arange(8001) / 1000.0  # 8 s
    y = 5.0 * second_order_unit_step(t, wn=4.0, zeta=1.8)
    m = step_metrics(t, y, 5.0)
    assert_shape_matches(m, step_info_reference(t, y, 5.0))
    assert m.overshoot_pct == 0.0  # monotone response never exceeds the target


def test_negative_step_matches_step_info():
    # NED z: 0 -> -5 m.  step_info handles the sign via sgn(yfinal).
    t = np.arange(3001) / 1000.0
    y = -5.0 * second_order_unit_step(t, wn=10.0, zeta=0.4)
    m = step_metrics(t, y, -5.0)
    assert_shape_matches(m, step_info_reference(t, y, -5.0))
    assert m.overshoot_pct > 20.0  # same ~25 % overshoot as the positive step


def test_negative_step_is_mirror_of_positive_step():
    # Every metric is invariant under y -> -y, r -> -r (errors flip sign only).
    t = np.arange(3001) / 1000.0
    y = 5.0 * second_order_unit_step(t, wn=10.0, zeta=0.4)
    u = np.gradient(y, t)
    pos = step_metrics(t, y, 5.0, effort=u).as_dict()
    neg = step_metrics(t, -y, -5.0, effort=-u).as_dict()
    for k in pos:
        assert neg[k] == pytest.approx(pos[k], rel=1e-12, abs=1e-15), k


def test_delayed_step_from_nonzero_initial_value_matches_step_info():
    # Step at t = 1.2345 s (between samples) from 2 m to 7 m; before the step
    # the signal is noise that must be ignored.
    t = np.arange(6001) / 1000.0
    t_step, y0, r = 1.2345, 2.0, 7.0
    rng = np.random.default_rng(0)
    y = y0 + 0.3 * rng.standard_normal(t.size)  # junk before the step
    after = t >= t_step
    y[after] = y0 + (r - y0) * second_order_unit_step(t[after] - t_step, wn=8.0, zeta=0.5)
    m = step_metrics(t, y, r, step_time_s=t_step, initial_value=y0)
    assert_shape_matches(m, step_info_reference(t, y, r, step_time_s=t_step, initial_value=y0))
    # Default initial value = first sample at/after the step.
    m_def = step_metrics(t, y, r, step_time_s=t_step)
    assert_shape_matches(m_def, step_info_reference(t, y, r, step_time_s=t_step))
    # Shifting the whole record in time must not change anything: times are
    # measured from the step start.
    m_shift = step_metrics(t + 10.0, y, r, step_time_s=t_step + 10.0, initial_value=y0)
    for k, v in m.as_dict().items():
        assert m_shift.as_dict()[k] == pytest.approx(v, rel=1e-9, abs=1e-12, nan_ok=True), k


@pytest.mark.parametrize(
    ("gain", "settles"),
    [
        (0.99, True),  # 1 % SSE: inside the 2 % band, settles
        (0.95, False),  # 5 % SSE: never enters the 2 % band around the reference
    ],
)
def test_response_with_steady_state_error(gain, settles):
    # Final value is gain * 5 while the reference is 5: the tracking view uses
    # the reference, so step_info gets yfinal = reference - y0.
    t = np.arange(5001) / 1000.0
    y = gain * 5.0 * second_order_unit_step(t, wn=10.0, zeta=0.7)
    m = step_metrics(t, y, 5.0)
    assert_shape_matches(m, step_info_reference(t, y, 5.0))
    assert math.isnan(m.settling_time_s) != settles
    # SSE = |5 - 5 gain| (response fully converged over the last 0.5 s).
    assert m.sse == pytest.approx(5.0 * (1 - gain), rel=1e-6)


def test_never_settles_is_nan_like_step_info():
    # Undamped oscillation 0..10 around the target 5: always leaves the band.
    t = np.arange(2001) / 1000.0
    y = 5.0 * (1 - np.cos(2 * np.pi * 3 * t))
    m = step_metrics(t, y, 5.0)
    info = step_info_reference(t, y, 5.0)
    assert math.isnan(info["SettlingTime"])
    assert_shape_matches(m, info)


def test_never_reaches_rise_limit_is_nan_where_step_info_raises():
    # Documented deviation: step_info raises IndexError when the 90 % level
    # is never reached; we report nan.
    t = np.arange(2001) / 1000.0
    y = 5.0 * 0.8 * (1 - np.exp(-t / 0.1))  # tops out at 80 % of the step
    with pytest.raises(IndexError):
        step_info_reference(t, y, 5.0)
    m = step_metrics(t, y, 5.0)
    assert math.isnan(m.rise_time_s)
    assert math.isnan(m.settling_time_s)  # 20 % off, never in the band
    assert m.overshoot_pct == 0.0


def test_response_on_wrong_side_reports_no_overshoot():
    # Explicit initial value 0, reference 5, response stuck at -7.  step_info
    # raises (10 % never reached); had it got as far, its |max(y)| - |r| would
    # read 7 - 5 -> 40 % "overshoot".  We clip to the step direction: 0 %.
    t = np.arange(101) / 100.0
    y = np.full_like(t, -7.0)
    with pytest.raises(IndexError):
        step_info_reference(t, y, 5.0, initial_value=0.0)
    m = step_metrics(t, y, 5.0, initial_value=0.0)
    assert m.overshoot_pct == 0.0
    assert math.isnan(m.rise_time_s) and math.isnan(m.settling_time_s)
    assert m.sse == pytest.approx(12.0)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    wn=st.floats(1.0, 30.0),
    zeta=st.floats(0.1, 2.5),
    step=st.one_of(st.floats(-20.0, -0.05), st.floats(0.05, 20.0)),
    y0=st.floats(-10.0, 10.0),
    gain=st.floats(0.97, 1.03),  # final value within +-3 % of the reference
    t_step=st.floats(0.0, 2.0),
)
def test_property_matches_step_info(wn, zeta, step, y0, gain, t_step):
    # Record long enough for the slowest pole to decay ~12 time constants.
    slow_pole = zeta * wn if zeta < 1 else wn * (zeta - math.sqrt(max(zeta**2 - 1, 0.0)))
    duration = 12.0 / slow_pole
    t = t_step + np.linspace(0.0, duration, 1500)
    t = np.concatenate([np.linspace(0.0, t_step, 50, endpoint=False), t])
    y = np.full(t.size, y0 - 3.0 * step)  # pre-step junk, must be ignored
    after = t >= t_step
    y[after] = y0 + gain * step * second_order_unit_step(t[after] - t_step, wn, zeta)
    r = y0 + step
    m = step_metrics(t, y, r, step_time_s=t_step, initial_value=y0)
    assert_shape_matches(m, step_info_reference(t, y, r, step_time_s=t_step, initial_value=y0))
    assert m.overshoot_pct >= 0.0
    assert m.ise >= 0.0 and m.iae >= 0.0 and m.rmse >= 0.0


# ------------------------------------------------------------ analytic error checks
def test_constant_error():
    # y = 4.5 over 10 s, reference 5, initial 0: e = 0.5 everywhere.
    #   rmse = 0.5, iae = 0.5 * 10 = 5, sse = 0.5,
    #   ise = (1/10) * integral (0.5/5)^2 dt = 0.01.
    t = np.arange(1001) / 100.0
    y = np.full_like(t, 4.5)
    m = step_metrics(t, y, 5.0, initial_value=0.0)
    assert m.rmse == pytest.approx(0.5, rel=1e-12)
    assert m.iae == pytest.approx(5.0, rel=1e-12)
    assert m.sse == pytest.approx(0.5, rel=1e-12)
    assert m.ise == pytest.approx(0.01, rel=1e-12)


def test_response_stuck_at_initial_value_has_unit_ise():
    # e / step = 1 for all t, so J = 1 regardless of axis, units or duration.
    t = np.arange(501) / 100.0
    assert normalized_ise(t, np.zeros_like(t), 0.087, 0.0) == pytest.approx(1.0)
    assert normalized_ise(t, np.full_like(t, 3.0), -2.0, 3.0) == pytest.approx(1.0)


def test_first_order_exponential_closed_forms():
    # y = r (1 - exp(-t/tau)), r = 2, tau = 0.5, T = 5 s at 1 kHz; e = r exp(-t/tau).
    r, tau, T, fs = 2.0, 0.5, 5.0, 1000
    t = np.arange(int(T * fs) + 1) / fs
    y = r * (1 - np.exp(-t / tau))
    m = step_metrics(t, y, r)
    # iae = integral r e^{-t/tau} = r tau (1 - e^{-T/tau}); trapezoid error O(dt^2).
    assert m.iae == pytest.approx(r * tau * (1 - math.exp(-T / tau)), rel=1e-6)
    # ise = (1/T) integral e^{-2t/tau} = tau / (2T) (1 - e^{-2T/tau}).
    # Trapezoid error ~ dt^2/12 * |f'(0)| / integral f = 1e-6/12 * 4 / 0.25 = 1.3e-6.
    ise_exact = tau / (2 * T) * (1 - math.exp(-2 * T / tau))
    assert m.ise == pytest.approx(ise_exact, rel=1e-5)
    # rmse^2 = sample mean of e^2 ~ (1/T) integral e^2 = r^2 * ise; the sample
    # mean over-weights the end points by ~ e(0)^2 dt / (2 integral) = 0.2 %.
    assert m.rmse == pytest.approx(r * math.sqrt(ise_exact), rel=5e-3)
    # sse = mean of e over the last 0.5 s ~ r tau (e^{-4.5/tau} - e^{-5/tau}) / 0.5.
    sse_exact = r * tau * (math.exp(-4.5 / tau) - math.exp(-5.0 / tau)) / 0.5
    assert m.sse == pytest.approx(sse_exact, rel=1e-2)
    # Rise 10 -> 90 %: tau ln 9; 2 % settling: tau ln 50; both quantised to 1 ms.
    assert m.rise_time_s == pytest.approx(tau * math.log(9), abs=1.5 / fs)
    assert m.settling_time_s == pytest.approx(tau * math.log(50), abs=1.5 / fs)
    assert m.overshoot_pct == 0.0


def test_non_uniform_time_grid():
    # Linear error e = 1 - 0.25 t on a random non-uniform grid over [0, 2];
    # the trapezoid rule is exact for a linear integrand, so
    # iae = integral (1 - 0.25 t) dt = 2 - 0.5 = 1.5 exactly.
    rng = np.random.default_rng(1)
    t = np.sort(np.concatenate([[0.0, 2.0], rng.uniform(0, 2, 3000)]))
    e = 1 - 0.25 * t
    r = 3.0
    m = step_metrics(t, r - e, r, initial_value=0.0)
    assert m.iae == pytest.approx(1.5, rel=1e-12)
    # ise = (1/2) integral (e/3)^2 dt = (1/18) * (1 - 0.5^3) / 0.75 = 0.875 / 13.5.
    assert m.ise == pytest.approx(0.875 / 13.5, rel=1e-5)


def test_sse_window():
    # Tracks perfectly except the last 0.5 s where it sits 0.1 above: the
    # default window sees only the offset tail.  A 2 s window averages the
    # offset samples with the perfect ones.
    t = np.arange(1001) / 100.0  # exact decimal times, so t >= 9.5 is exact
    y = np.full_like(t, 5.0)
    tail = t >= 9.5
    y[tail] += 0.1
    assert step_metrics(t, y, 5.0, initial_value=0.0).sse == pytest.approx(0.1, rel=1e-12)
    wide = step_metrics(t, y, 5.0, initial_value=0.0, sse_window_s=2.0)
    assert wide.sse == pytest.approx(0.1 * tail.sum() / (t >= 8.0).sum(), rel=1e-12)
    # Zero window degenerates to the last sample, never to an empty mean.
    assert step_metrics(t, y, 5.0, initial_value=0.0, sse_window_s=0.0).sse == pytest.approx(0.1)


def test_max_effort_uses_window_only():
    t = np.arange(2001) / 1000.0
    y = 5.0 * second_order_unit_step(t - 0.5, 10.0, 0.7) * (t >= 0.5)
    u = 2.0 * np.sin(2 * np.pi * t)
    u[t < 0.5] = 100.0  # pre-step spike must be ignored
    m = step_metrics(t, y, 5.0, step_time_s=0.5, effort=u)
    # |2 sin(2 pi t)| peaks at 2 for t = 0.75 s and 1.25 s (on the 1 ms grid).
    assert m.max_effort == pytest.approx(2.0, rel=1e-9)
    assert math.isnan(step_metrics(t, y, 5.0, step_time_s=0.5).max_effort)


# ------------------------------------------------------------ normalized_ise
def test_normalized_ise_batched_equals_loop():
    rng = np.random.default_rng(2)
    n_runs, n_t = 6, 400
    t = np.sort(rng.uniform(0, 3, n_t))
    ys = rng.standard_normal((n_runs, n_t))
    refs = rng.uniform(1, 5, n_runs) * rng.choice([-1, 1], n_runs)
    y0s = rng.uniform(-0.5, 0.5, n_runs)
    batched = normalized_ise(t, ys, refs, y0s)
    looped = [normalized_ise(t, ys[i], refs[i], y0s[i]) for i in range(n_runs)]
    assert batched.shape == (n_runs,)
    np.testing.assert_allclose(batched, looped, rtol=1e-13)
    # Scalar reference / initial value broadcast over the runs.
    np.testing.assert_allclose(
        normalized_ise(t, ys, 2.0, 0.0),
        [normalized_ise(t, ys[i], 2.0, 0.0) for i in range(n_runs)],
        rtol=1e-13,
    )
    # Time on axis 0 gives the same answer.
    np.testing.assert_allclose(normalized_ise(t, ys.T, refs, y0s, axis=0), batched, rtol=1e-13)
    # 1-D input returns a plain float.
    assert isinstance(looped[0], float)


def test_step_metrics_ise_is_normalized_ise_of_window():
    t = np.arange(3001) / 1000.0
    y = np.where(t >= 1.0, 5.0 * second_order_unit_step(t - 1.0, 6.0, 0.3), 0.0)
    m = step_metrics(t, y, 5.0, step_time_s=1.0, initial_value=0.0)
    w = t >= 1.0
    assert m.ise == normalized_ise(t[w], y[w], 5.0, 0.0)


def test_normalized_ise_is_dimensionless():
    # Same normalised error shape in m and in deg -> same cost.
    t = np.arange(1001) / 500.0
    shape = second_order_unit_step(t, 5.0, 0.5)
    j_alt = normalized_ise(t, 5.0 * shape, 5.0, 0.0)
    j_deg = normalized_ise(t, 2.0 + 0.087 * shape, 2.087, 2.0)
    assert j_alt == pytest.approx(j_deg, rel=1e-9)


# ------------------------------------------------------------ errors and NaN
def test_zero_step_raises():
    t = np.arange(101) / 100.0
    y = np.full_like(t, 5.0)
    with pytest.raises(ValueError, match="zero step"):
        step_metrics(t, y, 5.0)  # default initial value = response = reference
    with pytest.raises(ValueError, match="zero step"):
        step_metrics(t, y, 5.0, initial_value=5.0)
    with pytest.raises(ValueError, match="zero step"):
        normalized_ise(t, y, 5.0, 5.0)
    with pytest.raises(ValueError, match="zero step"):
        # One zero step in a batch poisons the batch: refuse rather than inf.
        normalized_ise(t, np.vstack([y, y]), np.array([5.0, 6.0]), np.array([1.0, 6.0]))


def test_nan_in_response_propagates():
    t = np.arange(2001) / 1000.0
    y = 5.0 * second_order_unit_step(t, 10.0, 0.5)
    u = np.ones_like(t)
    y[1000] = np.nan
    m = step_metrics(t, y, 5.0, effort=u)
    d = m.as_dict()
    for k, v in d.items():
        if k == "max_effort":
            assert v == 1.0  # effort is independent of the response
        else:
            assert math.isnan(v), f"{k} should be nan, got {v}"
    # Batched cost: only the corrupted run is nan.
    clean = 5.0 * second_order_unit_step(t, 10.0, 0.5)
    j = normalized_ise(t, np.vstack([clean, y]), 5.0, 0.0)
    assert np.isfinite(j[0]) and np.isnan(j[1])
    # NaN in the effort gives a nan max_effort, not a max over the rest.
    u[5] = np.nan
    assert math.isnan(step_metrics(t, clean, 5.0, effort=u).max_effort)


def test_nan_before_step_is_ignored():
    t = np.arange(2001) / 1000.0
    y = np.where(t >= 0.5, 5.0 * second_order_unit_step(t - 0.5, 10.0, 0.5), np.nan)
    m = step_metrics(t, y, 5.0, step_time_s=0.5, initial_value=0.0)
    assert all(math.isfinite(v) for k, v in m.as_dict().items() if k != "max_effort")


def test_input_validation():
    t = np.arange(101) / 100.0
    y = np.linspace(0, 5, 101)
    with pytest.raises(ValueError):
        step_metrics(t, y[:-1], 5.0)
    with pytest.raises(ValueError):
        step_metrics(t, y, 5.0, effort=y[:-1])
    with pytest.raises(ValueError):
        step_metrics(t, y, 5.0, step_time_s=1.0)  # only the last sample remains
    with pytest.raises(ValueError):
        step_metrics(t[::-1], y, 5.0)
    with pytest.raises(ValueError):
        normalized_ise(t, np.zeros((3, 50)), 1.0, 0.0)


def test_as_dict_keys_are_field_names():
    t = np.arange(1001) / 1000.0
    m = step_metrics(t, 5.0 * second_order_unit_step(t, 10.0, 0.7), 5.0)
    d = m.as_dict()
    assert list(d) == [f.name for f in dataclasses.fields(StepMetrics)]
    assert list(d) == [
        "rise_time_s",
        "settling_time_s",
        "overshoot_pct",
        "sse",
        "rmse",
        "iae",
        "ise",
        "max_effort",
    ]
    assert all(isinstance(v, float) for v in d.values())
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.rmse = 0.0  # type: ignore[misc]
