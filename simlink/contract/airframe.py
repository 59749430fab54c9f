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


# PX4's iris (airframe 10016 none_iris) as Gazebo classic models it (PX4-SITL_gazebo-classic,
# models/iris/iris.sdf.jinja): base link 1.5 kg with inertia (0.029125, 0.029125, 0.055225);
# four gazebo_motor_model rotors with motorConstant 5.84e-6 N s² (thrust = k ω²), momentConstant
# 0.06 m (drag torque = 0.06 · thrust), maxRotVelocity 1100 rad/s, timeConstantUp 0.0125 s
# (timeConstantDown 0.025 s: one lag here, the faster), rotor link izz 2.74e-4 kg m². Its rotors
# sit at (±0.13, ±0.22) and (±0.13, ±0.20) m (0.24-0.26 m from the centre); here a square X of
# 0.25 m arms (simlink.quad_x maps PX4's quad-x motors onto the "+" layout above). Thrust is
# linear in the command (PX4's THR_MDL_FAC = 0 assumption; hover at 1 / thrust-to-weight ≈ 0.52),
# where Gazebo maps the command linearly to rotor speed (100 + 1000 u rad/s). Not modelled: the
# rotor drag (rotorDragCoefficient 1.75e-4) and rolling moment of Gazebo's motor model.
IRIS_MAX_ROTOR_SPEED_RAD_S = 1100.0
IRIS_MASS_KG = 1.5
IRIS_THRUST_COEFF_N_S2 = 5.84e-6
IRIS = QuadrotorParams(
    mass_kg=IRIS_MASS_KG,
    gravity_m_s2=9.80665,            # PX4's CONSTANTS_ONE_G: the accelerometer reads it at rest
    arm_length_m=0.25,
    inertia_xx_kg_m2=0.029125,
    inertia_yy_kg_m2=0.029125,
    inertia_zz_kg_m2=0.055225,
    rotor_inertia_kg_m2=2.74e-4,
    thrust_coeff_n_s2=IRIS_THRUST_COEFF_N_S2,
    drag_coeff_nm_s2=0.06 * IRIS_THRUST_COEFF_N_S2,
    thrust_to_weight=(ROTOR_COUNT * IRIS_THRUST_COEFF_N_S2 * IRIS_MAX_ROTOR_SPEED_RAD_S ** 2
                      / (IRIS_MASS_KG * 9.80665)),
    motor_time_constant_s=0.0125,
)
AIRFRAMES = {"paper": NOMINAL, "iris": IRIS}
