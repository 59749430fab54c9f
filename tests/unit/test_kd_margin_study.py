"""tools/kd_margin_study.py: the D-term filter, not the gain, is what bounds roll Kd on the
sensor loop (docs/estimation.md, "Gain limits from the loop")."""

from __future__ import annotations

import math

from tools import kd_margin_study as study


def test_the_20_hz_d_term_filter_turns_a_kd_the_state_model_damps_into_an_oscillation():
    on_sensors = study.hover_rate_rms("roll", 0.5, 20.0)
    on_state = study.hover_rate_rms("roll", 0.5, None)
    assert on_state < 0.02                                   # damped: no filter lag
    assert math.isinf(on_sensors) or on_sensors > 10 * study.OSCILLATION_RAD_S


def test_largest_damped_is_the_edge_of_the_first_damped_run():
    kds = [0.3, 0.4, 0.5, 0.6]
    assert study.largest_damped(kds, [0.01, 0.02, 0.5, 0.01]) == 0.4    # stops at the first
    assert study.largest_damped(kds, [math.inf] * 4) is None
    assert study.largest_damped(kds, [0.01] * 4) == 0.6
