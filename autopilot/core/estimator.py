"""Turns the simulator's HIL messages into a :class:`VehicleEstimate`. Pure.

This is the ``state`` estimate source (``SYS_EST_SRC`` = 0, the default; the vehicle's own
estimator on its sensors is :mod:`autopilot.core.sensor_estimator`).

Like PX4 SITL with ground-truth-based estimation: attitude from HIL_STATE_QUATERNION's
(noisy) quaternion, body rates from HIL_SENSOR's gyro, position and velocity from the
(noisy) geodetic position and NED velocity. No filtering: the noise the paper adds reaches
the controllers, as in its §4.1.

:func:`estimate_from_hil` runs on the lockstep's critical path every step, so it writes out
:func:`simlink.contract.frames.quaternion_to_euler`, :func:`~simlink.contract.frames.body_rates_to_euler_rates`
and :func:`simlink.contract.geodesy.geodetic_e7_to_ned` with the same expressions in the same order
(bit-identical: ``tests/unit/test_fast_paths.py`` holds it to those helpers).
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.core.control import VehicleEstimate
from autopilot.core.sensor_estimator import (
    EST_ATTITUDE,
    EST_POS_HORIZ_ABS,
    EST_POS_HORIZ_REL,
    EST_POS_VERT_ABS,
    EST_VELOCITY_HORIZ,
    EST_VELOCITY_VERT,
    EstimatorStatus,
)
from simlink.contract.geodesy import EARTH_RADIUS_M, Home
from simlink.contract.wire import HilSensor, HilStateQuaternion

_tnew = tuple.__new__


def estimate_from_hil(state: HilStateQuaternion, sensor: HilSensor | None,
                      home: Home, _atan2=math.atan2, _asin=math.asin, _sin=math.sin,
                      _cos=math.cos, _radians=math.radians, _earth=EARTH_RADIUS_M,
                      _estimate=VehicleEstimate) -> VehicleEstimate:
    """Estimate at ``state.time_usec``; gyro from ``sensor`` when present, else the state's rates."""
    qw, qx, qy, qz = state.attitude_quaternion
    # quaternion_to_euler (min/max written as comparisons: the same results, NaN included)
    roll = _atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    sin_pitch = 2.0 * (qw * qy - qz * qx)
    sin_pitch = sin_pitch if sin_pitch < 1.0 else 1.0
    pitch = _asin(sin_pitch if sin_pitch > -1.0 else -1.0)
    yaw = _atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    if sensor is not None:
        p, q, r = sensor.xgyro, sensor.ygyro, sensor.zgyro
    else:
        p, q, r = state.rollspeed, state.pitchspeed, state.yawspeed
    # body_rates_to_euler_rates
    sphi, cphi = _sin(roll), _cos(roll)
    cth = _cos(pitch)
    tth = _sin(pitch) / cth
    # geodetic_e7_to_ned
    north = _radians(state.lat * 1e-7 - home.latitude_deg) * _earth
    east = _radians(state.lon * 1e-7 - home.longitude_deg) * _earth * home.cos_latitude
    down = home.altitude_amsl_m - state.alt * 1e-3
    return _tnew(_estimate, (state.time_usec, (north, east, down),
                             (state.vx * 0.01, state.vy * 0.01, state.vz * 0.01),
                             (roll, pitch, yaw),
                             (p + (q * sphi + r * cphi) * tth, q * cphi - r * sphi,
                              (q * sphi + r * cphi) / cth)))


STATE_FLAGS = (EST_ATTITUDE | EST_VELOCITY_HORIZ | EST_VELOCITY_VERT | EST_POS_HORIZ_REL
               | EST_POS_HORIZ_ABS | EST_POS_VERT_ABS)


def state_status(time_usec: int, valid: bool) -> EstimatorStatus:
    """ESTIMATOR_STATUS for the state source: every solution valid once a frame came, no
    innovations (nothing is fused), no faults."""
    return EstimatorStatus(time_usec, STATE_FLAGS if valid else 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                           frozenset(), (0.0, 0.0, 0.0))


class BatchEstimator:
    """:func:`estimate_from_hil`'s Euler rates for N vehicles: the gyro's body rates converted
    with the *measured* roll and pitch (:func:`simlink.contract.frames.body_rates_to_euler_rates`,
    same expressions and order, bit-identical per column). Bound to its arrays once (the
    batch loop calls :meth:`update` every step): measured (φ, θ) ``angles`` (2, N), ``gyro``
    (3, N) in, Euler rates ``out`` (3, N); the measured angles' cosines stay on
    ``cos_angles`` for the cascade's tilt compensation."""

    def __init__(self, angles: np.ndarray, gyro: np.ndarray, out: np.ndarray):
        n = angles.shape[1]
        self.sin_angles, self.cos_angles = np.empty((2, n)), np.empty((2, n))
        self._angles, self._gyro, self._out = angles, tuple(gyro), tuple(out)
        self._sin, self._cos = tuple(self.sin_angles), tuple(self.cos_angles)
        self._q_sphi_r_cphi, self._tmp = np.empty(n), np.empty(n)

    def update(self) -> None:
        mul, add = np.multiply, np.add
        (s0, s1), (c0, c1), tmp = self._sin, self._cos, self._tmp
        p, q, r = self._gyro
        roll_rate, pitch_rate, yaw_rate = self._out
        np.sin(self._angles, self.sin_angles)
        np.cos(self._angles, self.cos_angles)
        qs_rc = self._q_sphi_r_cphi
        mul(q, s0, qs_rc)
        mul(r, c0, tmp)
        add(qs_rc, tmp, qs_rc)                        # q sφ + r cφ
        np.divide(s1, c1, tmp)                        # tan θ
        mul(qs_rc, tmp, tmp)
        add(p, tmp, roll_rate)
        mul(q, c0, pitch_rate)
        mul(r, s0, tmp)
        np.subtract(pitch_rate, tmp, pitch_rate)
        np.divide(qs_rc, c1, yaw_rate)
