"""Frame conventions both sides share: NED world, FRD body, ZYX Euler angles, MAVLink's
(w, x, y, z) quaternion rotating body vectors into NED.

Every function takes plain floats (or, with ``xp=numpy``, arrays of them).
"""

from __future__ import annotations

import math


def euler_rates_to_body_rates(phi, theta, dphi, dtheta, dpsi, xp=math):
    """Body rates (p, q, r) in FRD from ZYX Euler angle rates."""
    sphi, cphi = xp.sin(phi), xp.cos(phi)
    sth, cth = xp.sin(theta), xp.cos(theta)
    return (dphi - sth * dpsi,
            cphi * dtheta + sphi * cth * dpsi,
            -sphi * dtheta + cphi * cth * dpsi)


def body_rates_to_euler_rates(phi, theta, p, q, r, xp=math):
    """ZYX Euler angle rates from FRD body rates (singular at θ = ±90°, never flown)."""
    sphi, cphi = xp.sin(phi), xp.cos(phi)
    cth = xp.cos(theta)
    tth = xp.sin(theta) / cth
    return (p + (q * sphi + r * cphi) * tth,
            q * cphi - r * sphi,
            (q * sphi + r * cphi) / cth)


def euler_to_quaternion(phi, theta, psi, xp=math):
    """Quaternion (w, x, y, z) rotating FRD body vectors into NED (MAVLink convention)."""
    cr, sr = xp.cos(0.5 * phi), xp.sin(0.5 * phi)
    cp, sp = xp.cos(0.5 * theta), xp.sin(0.5 * theta)
    cy, sy = xp.cos(0.5 * psi), xp.sin(0.5 * psi)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def quaternion_to_euler(qw, qx, qy, qz):
    """ZYX Euler angles (roll, pitch, yaw) from a unit quaternion (w, x, y, z), one vehicle."""
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    sin_pitch = 2.0 * (qw * qy - qz * qx)
    pitch = math.asin(max(-1.0, min(1.0, sin_pitch)))
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return roll, pitch, yaw
