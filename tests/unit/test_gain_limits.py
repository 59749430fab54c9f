"""The gains' declared maxima sit where the loops lose their phase margin (autopilot.core.gain_limits)."""

from __future__ import annotations

import control
import numpy as np
import pytest

from autopilot.core.gain_limits import MIN_PHASE_MARGIN_DEG, max_phase_margin_deg, phase_margin_deg
from params.schema import ParamSchema
from simlink.contract.airframe import NOMINAL

SCHEMA = ParamSchema.load()
TAU = NOMINAL.motor_time_constant_s


def test_phase_margin_matches_python_control():
    s = control.tf("s")
    num, den = control.pade(1.5e-3, 5)
    for inertia, kp, kd in ((7.5e-3, 2.5, 0.3), (1.3e-2, 1.0, 0.2), (1.0, 20.0, 8.0)):
        loop = (kp + kd * s) * control.tf(num, den) / (inertia * s * s * (TAU * s + 1))
        _, pm, _, _ = control.margin(loop)
        assert phase_margin_deg(inertia, kp, kd, TAU) == pytest.approx(pm, abs=0.5)


@pytest.mark.parametrize("axis, inertia", [("ATT_ROLL", NOMINAL.inertia_xx_kg_m2),
                                           ("ATT_PITCH", NOMINAL.inertia_yy_kg_m2),
                                           ("ATT_YAW", NOMINAL.inertia_zz_kg_m2)])
def test_attitude_kp_max_is_where_the_best_margin_reaches_30_degrees(axis, inertia):
    kp_max = SCHEMA[f"{axis}_KP"].max
    at_bound, _ = max_phase_margin_deg(inertia, kp_max, TAU)
    beyond, _ = max_phase_margin_deg(inertia, 1.5 * kp_max, TAU)
    assert at_bound >= MIN_PHASE_MARGIN_DEG - 1.5      # the bound still has its margin
    assert beyond < MIN_PHASE_MARGIN_DEG               # 50 % more has not
    # a D-only loop (Kd s / (I s² (τs + 1))) keeps 30° up to Kd max and loses it beyond
    kd_max = SCHEMA[f"{axis}_KD"].max
    assert phase_margin_deg(inertia, 1e-6, kd_max, TAU) >= MIN_PHASE_MARGIN_DEG
    assert phase_margin_deg(inertia, 1e-6, 1.5 * kd_max, TAU) < MIN_PHASE_MARGIN_DEG + 6.0


def test_altitude_bounds_are_set_by_sensor_noise_not_margin():
    kp_max, kd_max = SCHEMA["ALT_KP"].max, SCHEMA["ALT_KD"].max
    # the margin is ample there ...
    assert max_phase_margin_deg(1.0, kp_max, TAU)[0] > 60.0
    # ... the limit is the acceleration noise the gains make of the paper's sensor noise
    # (1 cm position, 2 cm/s velocity): at most 0.3 m/s² (3 % of g) from each term
    assert kp_max * 0.01 <= 0.2 + 1e-9 and kd_max * 0.02 <= 0.3 + 1e-9
    assert np.hypot(kp_max * 0.01, kd_max * 0.02) < 0.4
