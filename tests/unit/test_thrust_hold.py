"""The ground-side altitude hold behind offboard attitude set-points (autopilot.gcs.thrust_hold).

The closed loop here: a vertical axis whose thrust is linear in the normalized command
(``a_up = g (T cos φ cos θ / T_hover − 1)``), the command through a 50 ms first-order motor lag,
the altitude sampled at 50 Hz and seen 10 ms late (a ground link), integrated at 1 ms.
"""

from __future__ import annotations

import math

import pytest

from autopilot.gcs.thrust_hold import GRAVITY_M_S2, ThrustHold


def fly(hold: ThrustHold, seconds: float, true_hover: float, altitude_sp: float = 10.0,
        tilt_rad=lambda t: 0.0, altitude: float = 10.0) -> list[tuple[float, float]]:
    """(t, altitude) at 1 ms; the hold sees the altitude at 50 Hz, 10 ms late."""
    climb, collective, out, seen = 0.0, true_hover, [], []
    for k in range(int(seconds * 1000)):
        t = k * 1e-3
        if k % 20 == 0:
            seen.append((t, altitude, climb))
        while seen and seen[0][0] <= t - 0.010:
            t_s, h, v = seen.pop(0)
            hold.update(t_s, h, v, altitude_sp)
        roll = tilt_rad(t)
        command = hold.thrust(roll, 0.0)
        collective += (command - collective) * 1e-3 / 0.05
        accel = GRAVITY_M_S2 * (collective * math.cos(roll) / true_hover - 1.0)
        climb += accel * 1e-3
        altitude += climb * 1e-3
        out.append((t, altitude))
    return out


def test_at_rest_on_the_set_point_it_commands_the_hover_thrust():
    hold = ThrustHold(0.49)
    hold.update(0.0, 10.0, 0.0, 10.0)
    assert hold.thrust(0.0, 0.0) == pytest.approx(0.49)
    # tilted 20° in roll: the vertical share of the thrust is kept, T / cos(20°)
    assert hold.thrust(math.radians(20.0), 0.0) == pytest.approx(0.49 / math.cos(math.radians(20.0)))


def test_a_wrong_hover_thrust_is_taken_out_by_the_integral():
    """Told 0.50 for a vehicle that hovers at 0.46 (PX4's MPC_THR_HOVER default against SIH's
    0.49 is 2 % off; 8 % here): it sags, then holds within 3 cm after 10 s."""
    track = fly(ThrustHold(0.50), 15.0, true_hover=0.46)
    assert max(h for _, h in track) - 10.0 < 0.5
    assert all(abs(h - 10.0) < 0.03 for t, h in track if t > 10.0)


def test_attitude_steps_cost_little_altitude_with_the_tilt_compensated():
    """±6° roll steps every second (the tuner's attitude excitation): within 5 cm."""
    track = fly(ThrustHold(0.49), 8.0, true_hover=0.49,
                tilt_rad=lambda t: math.radians(6.0 if int(t) % 2 else -6.0))
    assert max(abs(h - 10.0) for _, h in track) < 0.05


def test_the_demand_stays_in_its_limits_and_the_integral_does_not_wind_up():
    hold = ThrustHold(0.5)
    for k in range(500):                       # 10 s, 50 m below the set-point: clamped high
        hold.update(k * 0.02, -40.0, 0.0, 10.0)
        assert hold.accel_m_s2 == hold.gains.accel_max_m_s2
    assert hold.integral_m_s2 == 0.0           # no integration into the clamp
    assert hold.thrust(0.0, 0.0) == pytest.approx(0.5 * (1 + 3.0 / GRAVITY_M_S2))
    assert hold.thrust(math.radians(80.0), 0.0) == hold.gains.thrust_max
    with pytest.raises(ValueError):
        ThrustHold(0.0)
