"""Physical parameters of the simulated quadrotor (docs/model.md).

The paper's Table 1 gives m, g, l and the 1 ms step; the inertias, rotor inertia and the
thrust/drag coefficients are Bouabdallah's OS4 values. Real actuators are added: a rotor
speed limit giving thrust-to-weight ≈ 2 and a first-order motor lag.

Rotor layout (FRD body frame, "+" configuration, numbered clockwise seen from above):
rotor 1 front (+x), rotor 2 right (+y), rotor 3 back (−x), rotor 4 left (−y).
Rotors 1 and 3 spin clockwise seen from above, 2 and 4 counter-clockwise, so that the
paper's eqs. (9)–(11) hold literally in FRD:

    roll torque  = l · b (Ω4² − Ω2²)        (eq. 9 times l, see docs/model.md)
    pitch torque = l · b (Ω1² − Ω3²)        (eq. 10 times l)
    yaw torque   = d (−Ω1² + Ω2² − Ω3² + Ω4²)  (eq. 11)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

ROTOR_COUNT = 4


@dataclass(frozen=True)
class QuadrotorParams:
    """Rigid-body and actuator parameters, SI units.

    Every field may also be a numpy array of shape ``(N,)`` to describe a batch of
    vehicles that differ (mass, inertia, motor efficiency); the dynamics broadcast.
    """

    mass_kg: float = 1.0
    gravity_m_s2: float = 9.81
    arm_length_m: float = 0.25
    inertia_xx_kg_m2: float = 7.5e-3
    inertia_yy_kg_m2: float = 7.5e-3
    inertia_zz_kg_m2: float = 1.3e-2
    rotor_inertia_kg_m2: float = 6.0e-5
    thrust_coeff_n_s2: float = 3.13e-5
    drag_coeff_nm_s2: float = 7.5e-7
    thrust_to_weight: float = 2.0
    motor_time_constant_s: float = 0.02
    motor_efficiency: tuple[float, float, float, float] = field(default=(1.0, 1.0, 1.0, 1.0))

    @property
    def rotor_speed_max_rad_s(self) -> float:
        """Rotor speed at full command: 4 b Ω_max² = (T/W) m g  (≈ 396 rad/s nominal)."""
        return math.sqrt(self.thrust_to_weight * self.mass_kg * self.gravity_m_s2
                         / (ROTOR_COUNT * self.thrust_coeff_n_s2))

    @property
    def rotor_thrust_max_n(self) -> float:
        """Thrust of one nominal rotor at full command."""
        return self.thrust_coeff_n_s2 * self.rotor_speed_max_rad_s ** 2

    def with_variation(self, mass_scale: float = 1.0, inertia_scale: float = 1.0,
                       motor_efficiency: tuple[float, ...] | None = None) -> QuadrotorParams:
        """A vehicle whose mass/inertia/motors differ from this one, with the rotors unchanged.

        The rotor speed limit stays that of the nominal vehicle (the motors are the same
        hardware), so a heavier vehicle has a lower thrust-to-weight ratio.
        """
        omega_max = self.rotor_speed_max_rad_s
        mass = self.mass_kg * mass_scale
        thrust_to_weight = (ROTOR_COUNT * self.thrust_coeff_n_s2 * omega_max ** 2
                            / (mass * self.gravity_m_s2))
        return replace(
            self,
            mass_kg=mass,
            thrust_to_weight=thrust_to_weight,
            inertia_xx_kg_m2=self.inertia_xx_kg_m2 * inertia_scale,
            inertia_yy_kg_m2=self.inertia_yy_kg_m2 * inertia_scale,
            inertia_zz_kg_m2=self.inertia_zz_kg_m2 * inertia_scale,
            motor_efficiency=tuple(motor_efficiency) if motor_efficiency is not None
            else self.motor_efficiency,
        )


NOMINAL = QuadrotorParams()
