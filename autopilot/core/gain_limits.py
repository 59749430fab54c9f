"""Where the PID loops lose their stability margin: the physics behind the gains' bounds.

Pure (numpy only). Each loop is modelled as the vehicle sees it at hover, linearised:

* attitude: torque → angle is 1/(I s²) (I the axis inertia), the motors a first-order lag
  1/(τ s + 1) (τ = ``motor_time_constant_s``, 20 ms), the 1 kHz loop a delay of 1.5 ms
  (a step of computation plus half a step of zero-order hold);
* altitude: the PID commands an acceleration, so the plant is 1/s² with the same lag.

The controller is the PD part of the PID, C(s) = Kp + Kd s (the integrator, a decade or
more below crossover, costs a few degrees). :func:`max_phase_margin_deg` is the best phase
margin any Kd gives for a Kp; the declared max of each Kp (params/att_control.yaml) is
where that falls to ``MIN_PHASE_MARGIN_DEG``, and Kd's max is where a D-only loop does.
Beyond them the loop is stiffer on paper (the step ISE keeps falling: the optimum of a pure
ISE would sit at the highest gain allowed) but a motor a little slower than modelled, or
a little more delay, turns it oscillatory. ``tests/unit/test_gain_limits.py`` checks the
declared bounds against these numbers and the margins against python-control.
"""

from __future__ import annotations

import numpy as np

MIN_PHASE_MARGIN_DEG = 30.0     # the usual lower limit of an acceptable design
LOOP_DELAY_S = 1.5e-3
_OMEGA = np.logspace(-1, 4, 8000)


def phase_margin_deg(inertia: float, kp: float, kd: float, tau_s: float = 0.02,
                     delay_s: float = LOOP_DELAY_S) -> float:
    """Phase margin of (Kp + Kd s) e^(−s T) / (I s² (τ s + 1)) at its (first) crossover."""
    s = 1j * _OMEGA
    loop = (kp + kd * s) * np.exp(-s * delay_s) / (inertia * s * s * (tau_s * s + 1.0))
    mag = np.abs(loop)
    crossing = np.nonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))[0]
    if len(crossing) == 0:
        return float("nan")
    w = _OMEGA[crossing[0]]
    # the phase, term by term (no unwrapping): PD lead, double integrator, motor lag, delay
    phase = np.arctan2(kd * w, kp) - np.pi - np.arctan(tau_s * w) - w * delay_s
    return float(np.degrees(phase) + 180.0)


def max_phase_margin_deg(inertia: float, kp: float, tau_s: float = 0.02) -> tuple[float, float]:
    """(best phase margin, the Kd that gives it) for this Kp, over Kd."""
    best = (-np.inf, float("nan"))
    for kd in np.geomspace(1e-3, 100.0, 150) * np.sqrt(kp * inertia):
        pm = phase_margin_deg(inertia, kp, kd, tau_s)
        if pm > best[0]:
            best = (pm, float(kd))
    return best
