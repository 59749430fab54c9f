"""Turns the simulator's HIL messages into a :class:`VehicleEstimate`. Pure.

Like PX4 SITL with ground-truth-based estimation: attitude from HIL_STATE_QUATERNION's
(noisy) quaternion, body rates from HIL_SENSOR's gyro, position and velocity from the
(noisy) geodetic position and NED velocity. No filtering: the noise the paper adds reaches
the controllers, as in its §4.1.
"""

from __future__ import annotations

from autopilot.core.control import VehicleEstimate
from simlink.frames import body_rates_to_euler_rates, quaternion_to_euler
from simlink.geodesy import Home, geodetic_e7_to_ned
from simlink.wire import HilSensor, HilStateQuaternion


def estimate_from_hil(state: HilStateQuaternion, sensor: HilSensor | None,
                      home: Home) -> VehicleEstimate:
    """Estimate at ``state.time_usec``; gyro from ``sensor`` when present, else the state's rates."""
    qw, qx, qy, qz = state.attitude_quaternion
    roll, pitch, yaw = quaternion_to_euler(qw, qx, qy, qz)
    if sensor is not None:
        p, q, r = sensor.xgyro, sensor.ygyro, sensor.zgyro
    else:
        p, q, r = state.rollspeed, state.pitchspeed, state.yawspeed
    euler_rates = body_rates_to_euler_rates(roll, pitch, p, q, r)
    position = geodetic_e7_to_ned(state.lat, state.lon, state.alt, home)
    velocity = (state.vx * 0.01, state.vy * 0.01, state.vz * 0.01)
    return VehicleEstimate(state.time_usec, position, velocity, (roll, pitch, yaw), euler_rates)
