"""Step-response metrics for the per-axis tables and the tuner cost.

Pure numpy: no I/O, no printing, no state.  Two entry points:

* :func:`step_metrics` -- the per-axis row of the paper's Table 3/4 (rise
  time, settling time, overshoot, steady-state error, RMSE, IAE, normalized
  ISE, max control effort) for one logged step response.
* :func:`normalized_ise` -- the tuner cost of the paper's eq. (15),
  vectorised over runs so a batch of perturbed SMESC runs can be scored in
  one call.

Definitions of rise time, settling time and overshoot are those of
``control.step_info`` (python-control 0.10) applied to the step-relative
signal, i.e. ``step_metrics(t, y, r, step_time_s=t0, initial_value=y0)``
reports the same numbers as::

    w = t >= t0
    control.step_info(y[w] - y0, t[w] - t0, yfinal=r - y0)

The final value is the *reference*, not the last sample: the table reports
how well the loop tracks the command, so a loop that settles to the wrong
value must not be credited with a fast settling time.

Deviations from ``step_info`` (all in cases where ``step_info`` raises or
returns a meaningless number):

* If the response never reaches the lower or upper rise limit,
  ``step_info`` raises ``IndexError``; here the rise time is ``nan``.
* Overshoot is ``max(sign * y_rel) - |r_rel|`` clipped at 0, whereas
  ``step_info`` uses ``|max(sign * y_rel)| - |r_rel|``.  Whenever
  ``step_info`` returns at all the 10 % level was reached, so
  ``max(sign * y_rel) > 0`` and the two are identical.  They would differ
  only for a response that stays on the wrong side of its initial value
  (where ``step_info`` raises, and its formula would read a spurious
  overshoot); here that is 0 %.
* Non-finite samples (NaN or +/-inf) in the response make every
  response-derived metric ``nan`` rather than whatever partial comparison
  results ``step_info`` would produce; a diverged run is not a number.
* A zero step size raises ``ValueError`` (``step_info`` silently falls back
  to the last sample because it tests ``if yfinal``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["StepMetrics", "step_metrics", "normalized_ise"]


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one step response, one row of the paper's Table 3/4.

    Response-derived fields are ``nan`` if the response contains a
    non-finite sample in the analysed window.  Units are SI units of the
    response (m for altitude, rad or deg for attitude -- whatever the caller
    passed in).

    Attributes
    ----------
    rise_time_s : float
        Time from the first sample at or beyond 10 % of the step to the
        first sample at or beyond 90 % (``step_info`` ``RiseTime``, no
        interpolation, so resolution is one sample).  ``nan`` if either
        limit is never reached.
    settling_time_s : float
        Time, measured from the step start, of the first sample after the
        last one outside the 2 % band around the reference (``step_info``
        ``SettlingTime``).  ``nan`` if the last sample is still outside the
        band (never settled within the record).
    overshoot_pct : float
        Peak excursion beyond the reference in percent of the step size,
        ``>= 0`` (``step_info`` ``Overshoot``).
    sse : float
        Steady-state error ``|reference - mean(response over the last
        sse_window_s)|``, in response units.
    rmse : float
        Root-mean-square tracking error ``sqrt(mean(e**2))`` over the
        samples of the window, in response units.  This is a sample mean,
        so on a non-uniform time grid densely sampled stretches weigh more.
    iae : float
        Integral of absolute error, ``integral |e| dt`` by the trapezoid
        rule, in response units times seconds.
    ise : float
        Normalized ISE of eq. (15), ``1/(tf - t0) * integral (e/step)**2
        dt`` -- dimensionless, comparable across axes (see
        :func:`normalized_ise`).
    max_effort : float
        ``max |effort|`` over the window in the effort's units; ``nan`` if
        no effort signal was given.
    """

    rise_time_s: float
    settling_time_s: float
    overshoot_pct: float
    sse: float
    rmse: float
    iae: float
    ise: float
    max_effort: float

    def as_dict(self) -> dict[str, float]:
        """Return the metrics as ``{field name: value}``.

        Returns
        -------
        dict of str to float
            Keys are exactly the dataclass field names, in declaration
            order, so table writers can rely on a fixed column order.
        """
        return {k: float(v) for k, v in asdict(self).items()}


def _as_time_vector(time_s) -> np.ndarray:
    """Validate and return a 1-D, finite, non-decreasing time vector."""
    t = np.asarray(time_s, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"time_s must be 1-D, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("time_s must be finite")
    # Non-decreasing rather than strictly increasing: logs can repeat a
    # timestamp, which the trapezoid rule handles (zero-width panel).
    if np.any(np.diff(t) < 0):
        raise ValueError("time_s must be non-decreasing")
    return t


def normalized_ise(time_s, response, reference, initial_value, *, axis=-1):
    """Normalized integral of squared error, the tuner cost of eq. (15).

    ``J = 1/(tf - t0) * integral_{t0}^{tf} (e(t) / step)**2 dt`` with
    ``e = reference - response`` and ``step = reference - initial_value``.
    Dividing the error by the step size makes ``J`` dimensionless, so an
    altitude cost (m) and an attitude cost (rad) can be compared or summed;
    dividing by the duration makes it independent of the record length.
    ``J = 1`` for a response that never leaves its initial value, ``J = 0``
    for perfect tracking.

    Parameters
    ----------
    time_s : array_like, shape (T,)
        Sample times in seconds, non-decreasing, not necessarily uniform.
        ``t0`` and ``tf`` are its first and last entries; pass only the
        samples from the step start on.
    response : array_like, shape (..., T, ...)
        Measured output; time runs along ``axis``.  Typically ``(T,)`` for
        one run or ``(N, T)`` for ``N`` runs at once.
    reference : float or array_like
        Step target.  Scalar, or broadcastable to ``response`` with the time
        axis removed (e.g. shape ``(N,)`` for an ``(N, T)`` response).
    initial_value : float or array_like
        Value before the step, same broadcasting rules as ``reference``.
    axis : int, optional
        Time axis of ``response`` (default: last).

    Returns
    -------
    float or numpy.ndarray
        ``J`` -- a Python float if the result is scalar, otherwise an array
        of the broadcast shape of ``response`` without the time axis.
        NaN anywhere in a run's response gives ``nan`` for that run (and
        ``inf`` gives ``inf``): numpy propagation, never a silent 0.

    Raises
    ------
    ValueError
        If any step size ``reference - initial_value`` is zero (the
        normalisation is undefined), if ``time_s`` does not match the time
        axis, or if the record spans zero time.
    """
    t = _as_time_vector(time_s)
    y = np.moveaxis(np.asarray(response, dtype=float), axis, -1)
    if y.shape[-1] != t.size:
        raise ValueError(
            f"time_s has {t.size} samples but response has {y.shape[-1]} "
            f"along axis {axis}"
        )
    duration_s = t[-1] - t[0] if t.size else 0.0
    if not duration_s > 0:
        raise ValueError("time_s must span a positive duration (>= 2 distinct samples)")
    r = np.asarray(reference, dtype=float)
    step = r - np.asarray(initial_value, dtype=float)
    # Only exact zeros are rejected: a tiny but nonzero step is legitimate
    # (if ill-conditioned) and NaN steps propagate to a NaN cost.
    if np.any(step == 0):
        raise ValueError(
            "zero step size (reference == initial_value): the normalized ISE "
            "divides the error by the step size and is undefined"
        )
    # Trailing None puts the per-run scalars against the time axis.
    e_norm = (r[..., None] - y) / step[..., None]
    j = np.trapezoid(e_norm**2, t, axis=-1) / duration_s
    return float(j) if np.ndim(j) == 0 else j


def step_metrics(
    time_s,
    response,
    reference,
    *,
    step_time_s=0.0,
    initial_value=None,
    effort=None,
    settling_band=0.02,
    rise_limits=(0.1, 0.9),
    sse_window_s=0.5,
) -> StepMetrics:
    """Compute the Table 3/4 metrics of one step response.

    Only samples with ``time_s >= step_time_s`` are used, and times are
    measured from ``step_time_s``, so a step commanded mid-flight is scored
    from its own start and initial value.  Rise time, settling time and
    overshoot equal those of
    ``control.step_info(y_w - y0, t_w - step_time_s, yfinal=reference - y0)``
    on the windowed samples ``t_w, y_w`` (see the module docstring for the
    few deliberate deviations).  Negative steps are handled as in
    ``step_info``, by working on the sign-normalised response.

    Parameters
    ----------
    time_s : array_like, shape (T,)
        Sample times in seconds, non-decreasing, uniform or not.
    response : array_like, shape (T,)
        Measured output of the axis.
    reference : float
        Step target (the commanded final value).  It -- not the last sample
        -- is the final value for rise/settling/overshoot, so steady-state
        error shows up as a slow or missing settling time.
    step_time_s : float, optional
        Time at which the step was commanded (default 0).
    initial_value : float, optional
        Output value the step starts from.  Defaults to the response at the
        first sample with ``time_s >= step_time_s``.
    effort : array_like, shape (T,), optional
        Control effort of the axis (e.g. thrust or torque command), windowed
        like the response; only its peak magnitude is reported.
    settling_band : float, optional
        Settling band as a fraction of the step size (default 0.02 = 2 %).
    rise_limits : tuple of float, optional
        Lower and upper rise-time thresholds as fractions of the step
        (default ``(0.1, 0.9)``).
    sse_window_s : float, optional
        Length of the tail of the record averaged for the steady-state error
        (default 0.5 s).  At least the last sample is always used.

    Returns
    -------
    StepMetrics
        The metrics.  If the windowed response (or the initial value or
        reference) is not finite, every response-derived field is ``nan``;
        ``max_effort`` depends only on ``effort`` (``nan`` if it is absent
        or contains NaN).

    Raises
    ------
    ValueError
        On a zero step size, mismatched lengths, a non-1-D input, or fewer
        than two samples at or after ``step_time_s`` spanning positive time.
    """
    t = _as_time_vector(time_s)
    y = np.asarray(response, dtype=float)
    if y.shape != t.shape:
        raise ValueError(f"response shape {y.shape} does not match time_s shape {t.shape}")
    r = float(reference)
    lo_frac, hi_frac = (float(v) for v in rise_limits)

    window = t >= step_time_s
    t_rel = t[window] - step_time_s
    y_w = y[window]
    if t_rel.size < 2 or not t_rel[-1] > t_rel[0]:
        raise ValueError(
            "need at least two samples at or after step_time_s spanning a positive duration"
        )

    if effort is None:
        max_effort = np.nan
    else:
        u = np.asarray(effort, dtype=float)
        if u.shape != t.shape:
            raise ValueError(f"effort shape {u.shape} does not match time_s shape {t.shape}")
        # np.max propagates NaN, so a corrupt effort log cannot read as 0.
        max_effort = float(np.max(np.abs(u[window])))

    y0 = float(y_w[0]) if initial_value is None else float(initial_value)
    step = r - y0
    # Checked before the finiteness guard so a zero step is always reported,
    # but a NaN initial value (NaN != 0) falls through to the NaN result.
    if step == 0:
        raise ValueError(
            "zero step size (reference == initial value): rise/settling/"
            "overshoot and the normalized ISE are defined relative to the step"
        )

    if not (np.all(np.isfinite(y_w)) and np.isfinite(step)):
        nan = float("nan")
        return StepMetrics(nan, nan, nan, nan, nan, nan, nan, max_effort)

    # --- step_info quantities on the step-relative signal -------------------
    # Same expressions as control.step_info (sgnInf, `>= 0` comparisons,
    # `abs(y/yfinal - 1) >= threshold`) so results agree bit for bit on the
    # same samples; no interpolation between samples.
    y_rel = y_w - y0
    sgn = np.sign(step)

    lo_hits = np.nonzero(sgn * (y_rel - lo_frac * step) >= 0)[0]
    hi_hits = np.nonzero(sgn * (y_rel - hi_frac * step) >= 0)[0]
    # step_info raises IndexError here; nan reads better in a table.
    if lo_hits.size and hi_hits.size:
        rise_time_s = float(t_rel[hi_hits[0]] - t_rel[lo_hits[0]])
    else:
        rise_time_s = float("nan")

    outside = np.nonzero(np.abs(y_rel / step - 1) >= settling_band)[0]
    settled_idx = 0 if outside.size == 0 else outside[-1] + 1
    # Still outside the band at the last sample: not settled within the
    # record, nan as in step_info (not the record length, which would look
    # like a real, if slow, settling time).
    settling_time_s = float(t_rel[settled_idx]) if settled_idx < t_rel.size else float("nan")

    # Peak of the sign-normalised response beyond the step.  step_info takes
    # abs() of the peak first; identical whenever the 10 % level is reached,
    # and dropping it keeps a wrong-way response from reading as overshoot.
    peak_excess = float(np.max(sgn * y_rel)) - abs(step)
    overshoot_pct = 100.0 * peak_excess / abs(step) if peak_excess > 0 else 0.0

    # --- error integrals ------------------------------------------------------
    e = r - y_w
    tail = t_rel >= t_rel[-1] - sse_window_s  # always contains the last sample
    sse = abs(r - float(np.mean(y_w[tail])))
    rmse = float(np.sqrt(np.mean(e**2)))
    iae = float(np.trapezoid(np.abs(e), t_rel))
    ise = normalized_ise(t_rel, y_w, r, y0)

    return StepMetrics(
        rise_time_s=rise_time_s,
        settling_time_s=settling_time_s,
        overshoot_pct=float(overshoot_pct),
        sse=float(sse),
        rmse=rmse,
        iae=iae,
        ise=float(ise),
        max_effort=max_effort,
    )
