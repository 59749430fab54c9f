"""Tests for autopilot.core.pid: terms, derivative on measurement, bumpless gains, anti-windup."""

from __future__ import annotations

import math

import pytest

from autopilot.core.pid import Pid, PidGains, PidStatus

DT = 0.01


def test_p_term():
    # u = kp (r - y) = 2 · (3 - 1) = 4
    pid = Pid(PidGains(2.0, 0.0, 0.0))
    assert pid.update(1.0, 3.0, DT) == 4.0
    assert pid.status == PidStatus(error=2.0, p_term=4.0, i_term=0.0, d_term=0.0, output=4.0,
                                   saturated=False)


def test_i_term_accumulates_ki_error_dt():
    # constant error 2 for 10 steps of 10 ms with ki = 0.5: I = 0.5 · 2 · 0.01 · 10 = 0.1;
    # the output of the last step is P + I = 0 + 0.1 (kp = 0)
    pid = Pid(PidGains(0.0, 0.5, 0.0))
    for _ in range(10):
        out = pid.update(0.0, 2.0, DT)
    assert pid.integrator == pytest.approx(0.1, rel=1e-12)
    assert out == pytest.approx(0.1, rel=1e-12)
    assert pid.status.i_term == pid.integrator


def test_d_term_finite_difference_of_measurement():
    # No history on the first update -> D = 0. Then y goes 0 -> 0.05 in 10 ms: ẏ = 5,
    # D = -kd ẏ = -0.2 · 5 = -1.0 (sign opposes the motion).
    pid = Pid(PidGains(0.0, 0.0, 0.2))
    assert pid.update(0.0, 1.0, DT) == 0.0
    assert pid.update(0.05, 1.0, DT) == pytest.approx(-1.0, rel=1e-12)
    assert pid.status.d_term == pytest.approx(-1.0, rel=1e-12)


def test_setpoint_step_does_not_kick_derivative():
    # Derivative on measurement: the measurement is constant, so D stays 0 across a
    # set-point step 0 -> 10 and the output jumps by kp·10 = 10 only. (Derivative on error
    # would add kd·10/dt = 50.)
    pid = Pid(PidGains(1.0, 0.0, 0.5))
    outputs = []
    for k in range(10):
        sp = 0.0 if k < 5 else 10.0
        outputs.append(pid.update(2.0, sp, DT))
        assert pid.status.d_term == 0.0
    assert outputs[5] - outputs[4] == pytest.approx(10.0, rel=1e-12)


def test_measurement_rate_overrides_finite_difference():
    # With a measured rate the D term is exactly -kd·rate = -0.2 · 3 = -0.6, whatever the
    # finite difference of the measurements would say (here (1 - 0)/0.01 = 100).
    pid = Pid(PidGains(0.0, 0.0, 0.2))
    pid.update(0.0, 0.0, DT)
    pid.update(1.0, 0.0, DT, measurement_rate=3.0)
    assert pid.status.d_term == pytest.approx(-0.6, rel=1e-15)
    assert pid.status.output == pytest.approx(-0.6, rel=1e-15)


def test_changing_ki_mid_run_is_bumpless():
    # The integrator stores the I *term*. After 10 steps at error 1 with ki = 2 it holds
    # 2 · 1 · 0.01 · 10 = 0.2. At zero error the output is 0.2 before and after ki -> 10
    # (had it stored ∫e = 0.1, the output would jump to 1.0). The next step integrates
    # with the new ki: 0.2 + 10 · 1 · 0.01 = 0.3, output kp·1 + 0.3 = 1.3.
    pid = Pid(PidGains(1.0, 2.0, 0.0))
    for _ in range(10):
        pid.update(0.0, 1.0, DT)
    before = pid.update(1.0, 1.0, DT)
    pid.gains = PidGains(1.0, 10.0, 0.0)
    after = pid.update(1.0, 1.0, DT)
    assert before == pytest.approx(0.2, rel=1e-12)
    assert after == before
    assert pid.update(0.0, 1.0, DT) == pytest.approx(1.3, rel=1e-12)


def test_output_clamp_both_sides():
    # kp·e = ±10 clamped to ±1; saturated flag set
    pid = Pid(PidGains(10.0, 0.0, 0.0), output_limit=1.0)
    assert pid.update(0.0, 1.0, DT) == 1.0
    assert pid.status.saturated and pid.status.p_term == 10.0
    assert pid.update(0.0, -1.0, DT) == -1.0
    assert pid.status.saturated
    assert pid.update(0.0, 0.05, DT) == pytest.approx(0.5)
    assert not pid.status.saturated


def test_output_limit_must_be_positive():
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match="output_limit"):
            Pid(PidGains(1.0, 0.0, 0.0), output_limit=bad)


def test_integrator_frozen_while_output_saturated():
    # kp·e = 10 > limit 1: 100 steps at error 1 would integrate 1·1·0.01·100 = 1.0 without
    # anti-windup; it must stay 0, so the loop recovers at once when the error reverses.
    pid = Pid(PidGains(10.0, 1.0, 0.0), output_limit=1.0)
    for _ in range(100):
        assert pid.update(0.0, 1.0, DT) == 1.0
    assert pid.integrator == 0.0
    # the same loop without an output limit does integrate: 1 · 1 · 0.01 · 100 = 1.0
    free = Pid(PidGains(10.0, 1.0, 0.0))
    for _ in range(100):
        free.update(0.0, 1.0, DT)
    assert free.integrator == pytest.approx(1.0, rel=1e-12)


def test_integrator_frozen_when_caller_reports_limit():
    # The output (0.1) is not clamped, but the mixer saturated downstream (limit=True):
    # the integrator may not grow.
    pid = Pid(PidGains(0.1, 1.0, 0.0), output_limit=1.0)
    for _ in range(50):
        out = pid.update(0.0, 1.0, DT, limit=True)
    assert pid.integrator == 0.0
    assert out == pytest.approx(0.1)
    assert pid.status.saturated  # reported to telemetry as saturated


def test_integrator_may_shrink_while_saturated():
    # Integrator at 0.5; error -1 with kp = 10 saturates the output low (-10 + 0.5 < -1),
    # but the integration moves it towards 0: 0.5 - 1 · 1 · 0.01 = 0.49 is accepted.
    # With limit=True and a positive error it cannot grow (stays 0.49); with a negative
    # error it shrinks again (0.48).
    pid = Pid(PidGains(10.0, 1.0, 0.0), output_limit=1.0)
    pid.reset(0.5)
    assert pid.update(0.0, -1.0, DT) == -1.0
    assert pid.integrator == pytest.approx(0.49, rel=1e-12)
    pid.gains = PidGains(0.1, 1.0, 0.0)
    pid.update(0.0, 1.0, DT, limit=True)
    assert pid.integrator == pytest.approx(0.49, rel=1e-12)
    pid.update(0.0, -1.0, DT, limit=True)
    assert pid.integrator == pytest.approx(0.48, rel=1e-12)


def test_integrator_limit():
    # 100 steps at error 1, ki = 1 would give 1.0; the integrator limit 0.2 caps it, and
    # output = kp·e + I = 0.5 + 0.2 (the output limit 10 is not reached).
    pid = Pid(PidGains(0.5, 1.0, 0.0), output_limit=10.0, integrator_limit=0.2)
    for _ in range(100):
        out = pid.update(0.0, 1.0, DT)
    assert pid.integrator == 0.2
    assert out == pytest.approx(0.7)
    # by default the integrator limit is the output limit
    assert Pid(PidGains(1, 1, 1), output_limit=3.0).integrator_limit == 3.0


def test_reset_forgets_history():
    pid = Pid(PidGains(1.0, 1.0, 1.0))
    for k in range(10):
        pid.update(0.1 * k, 1.0, DT)
    assert pid.integrator != 0.0
    pid.reset()
    assert pid.integrator == 0.0 and pid.status == PidStatus()
    # no last measurement: a jump of the measurement right after reset gives no D kick
    pid.update(5.0, 5.0, DT)
    assert pid.status.d_term == 0.0 and pid.status.output == 0.0
    # reset to a given integrator value (e.g. a hover-thrust prior): output starts there
    pid.reset(0.3)
    assert pid.integrator == 0.3
    assert pid.update(1.0, 1.0, DT) == pytest.approx(0.3)


def test_yaw_error_override():
    # Heading 3.1 rad, set-point -3.1 rad: setpoint - measurement = -6.2, but the shortest
    # way is +(2π - 6.2) = +0.0832 rad. With the wrapped error passed in, P uses it.
    pid = Pid(PidGains(1.0, 1.0, 0.0))
    wrapped = 2 * math.pi - 6.2
    out = pid.update(3.1, -3.1, DT, error=wrapped)
    assert pid.status.error == wrapped
    assert pid.status.p_term == pytest.approx(wrapped, rel=1e-15)
    assert pid.integrator == pytest.approx(wrapped * DT, rel=1e-12)
    assert out == pytest.approx(wrapped * (1 + DT), rel=1e-12)


def test_closed_loop_double_integrator_converges():
    # Plant ẍ = u + w with a constant disturbance w = -1 m/s² (like an unmodelled weight),
    # simulated exactly over each 1 ms step with u held (ZOH). Gains put the continuous
    # closed loop s³ + kd s² + kp s + ki at (s + 2)³: kd = 6, kp = 12, ki = 8. The slowest
    # mode decays like t² e^{-2t} (≈ 2e-7 at 10 s), and the integrator must end up
    # cancelling the disturbance (I → +1). Tolerances: |x - 1| < 1e-4, |v| < 1e-4,
    # |I - 1| < 1e-4 at t = 10 s; and the loop does settle early: |x - 1| < 2 % after 5 s.
    dt = 1e-3
    pid = Pid(PidGains(12.0, 8.0, 6.0))
    x = v = 0.0
    w = -1.0
    for k in range(10_000):
        u = pid.update(x, 1.0, dt, measurement_rate=v)
        a = u + w
        x += v * dt + 0.5 * a * dt * dt
        v += a * dt
        if k == 4999:
            assert abs(x - 1.0) < 0.02
    assert abs(x - 1.0) < 1e-4
    assert abs(v) < 1e-4
    assert pid.integrator == pytest.approx(1.0, abs=1e-4)
