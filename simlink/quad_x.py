"""PX4's quadrotor-x on the dynamics' "+" rotor layout: motor order, spin directions and frames.

PX4's quad-x airframes (4001 ``quad_x``, 10016 ``none_iris``: ``CA_ROTORn_PX/PY/KM``, KM > 0
counter-clockwise seen from above) number their motors

    motor 1 front-right CCW    motor 2 rear-left CCW    motor 3 front-left CW    motor 4 rear-right CW

The dynamics (:mod:`simlink.contract.airframe`) number a "+" layout: rotor 1 on +x (CW), 2 on +y (CCW),
3 on −x (CW), 4 on −y (CCW). An X quadrotor with equal arms and Ix = Iy is exactly that "+"
vehicle in a frame P yawed by −45° from the X body frame B: P's +x points front-left, +y
front-right. So PX4's motors drive the dynamics' rotors as

    rotor 1 (+x_P, front-left, CW)  <- motor 3        rotor 2 (+y_P, front-right, CCW) <- motor 1
    rotor 3 (−x_P, rear-right, CW)  <- motor 4        rotor 4 (−y_P, rear-left, CCW)   <- motor 2

and vectors turn between the frames by a fixed yaw: v_B = Rz(−45°) v_P, q_B = q_P ⊗ q_z(+45°).
Everything the PX4 link reports (sensors, ground truth, the truth record) is in B and PX4's
motor order; the scenario's torques, initial attitude and per-motor efficiencies are read in
B too and turned into P here. Pure: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from simlink.contract import frames
from simlink.contract.scenario import Disturbance, PlantChange, Scenario

#: 0-based: ROTOR_OF_MOTOR[m] is the dynamics rotor PX4 motor m + 1 drives
ROTOR_OF_MOTOR = (1, 3, 0, 2)
#: 0-based: MOTOR_OF_ROTOR[r] is the PX4 motor that drives dynamics rotor r + 1
MOTOR_OF_ROTOR = (2, 0, 3, 1)

_C = COS_45 = math.cos(math.pi / 4.0)      # = sin(45°)
#: q_z(+45°): the rotation from B to P, as MAVLink's (w, x, y, z)
Q_P_FROM_B = (math.cos(math.pi / 8.0), 0.0, 0.0, math.sin(math.pi / 8.0))


def rotor_commands(controls) -> tuple[float, float, float, float]:
    """The dynamics' four rotor commands from PX4's outputs ``controls[0..3]`` (motors 1-4)."""
    return controls[2], controls[0], controls[3], controls[1]


def body_from_dynamics(x_p: float, y_p: float, z_p: float) -> tuple[float, float, float]:
    """A vector in P expressed in B: Rz(−45°) v."""
    return _C * (x_p + y_p), _C * (y_p - x_p), z_p


def dynamics_from_body(x_b: float, y_b: float, z_b: float) -> tuple[float, float, float]:
    """A vector in B expressed in P: Rz(+45°) v."""
    return _C * (x_b - y_b), _C * (x_b + y_b), z_b


def quaternion_multiply(a, b) -> tuple[float, float, float, float]:
    """Hamilton product a ⊗ b of (w, x, y, z) quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def body_quaternion(roll_p: float, pitch_p: float, yaw_p: float) -> tuple[float, float, float, float]:
    """B's attitude (body-to-NED quaternion) from P's ZYX Euler angles."""
    return quaternion_multiply(frames.euler_to_quaternion(roll_p, pitch_p, yaw_p), Q_P_FROM_B)


def dynamics_euler(roll_b: float, pitch_b: float, yaw_b: float) -> tuple[float, float, float]:
    """P's ZYX Euler angles for B's attitude given as Euler angles."""
    w, x, y, z = Q_P_FROM_B
    q_p = quaternion_multiply(frames.euler_to_quaternion(roll_b, pitch_b, yaw_b), (w, -x, -y, -z))
    return frames.quaternion_to_euler(*q_p)


def scenario_in_dynamics_frame(scenario: Scenario) -> Scenario:
    """``scenario`` as written for the X vehicle (B, PX4's motor order) turned into what the
    dynamics integrate (P, rotor order): disturbance torques rotated, the initial attitude
    converted, per-motor efficiencies re-ordered."""
    def torques(d: Disturbance) -> Disturbance:
        roll, pitch, yaw = dynamics_from_body(d.roll_nm, d.pitch_nm, d.yaw_nm)
        return replace(d, roll_nm=roll, pitch_nm=pitch, yaw_nm=yaw)

    def motors(change: PlantChange) -> PlantChange:
        eff = change.motor_efficiency
        return replace(change, motor_efficiency=tuple(eff[m] for m in MOTOR_OF_ROTOR))

    return replace(scenario,
                   disturbances=tuple(torques(d) for d in scenario.disturbances),
                   initial_euler_rad=dynamics_euler(*scenario.initial_euler_rad),
                   plant=tuple(motors(c) for c in scenario.plant))


def _quaternion_to_euler_batch(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`simlink.contract.frames.quaternion_to_euler` on a (4, N) array."""
    w, x, y, z = q
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def record_in_body_frame(record: np.ndarray) -> np.ndarray:
    """The simulator's truth record (:data:`simlink.simulator.RECORD_COLUMNS`, P frame, rotor
    order) as the X vehicle's: attitude and Euler rates of B (yaw unwrapped), rotor speeds and
    motor commands in PX4's motor order, disturbance torques in B. Other columns unchanged."""
    out = np.array(record, dtype=float, copy=True)
    if len(out) == 0:
        return out
    phi, theta, psi = record[:, 7], record[:, 8], record[:, 9]
    q_p = np.array(frames.euler_to_quaternion(phi, theta, psi, xp=np))
    q_b = np.array(quaternion_multiply(q_p, Q_P_FROM_B))
    roll, pitch, yaw = _quaternion_to_euler_batch(q_b)
    out[:, 7], out[:, 8], out[:, 9] = roll, pitch, np.unwrap(yaw)
    p, q, r = frames.euler_rates_to_body_rates(phi, theta, record[:, 10], record[:, 11], record[:, 12], xp=np)
    p, q, r = body_from_dynamics(p, q, r)
    out[:, 10], out[:, 11], out[:, 12] = frames.body_rates_to_euler_rates(roll, pitch, p, q, r, xp=np)
    for motor in range(4):
        rotor = ROTOR_OF_MOTOR[motor]
        out[:, 13 + motor] = record[:, 13 + rotor]          # rotor speeds
        out[:, 17 + motor] = record[:, 17 + rotor]          # motor commands
    roll_nm, pitch_nm, _ = body_from_dynamics(record[:, 23], record[:, 24], 0.0)
    out[:, 23], out[:, 24] = roll_nm, pitch_nm
    return out
