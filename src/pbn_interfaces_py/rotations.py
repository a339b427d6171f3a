"""Rotations as plain tuples: row-major 3x3 matrices, ZYX Euler angles and unit quaternions.

The one place these conversions are written; the plant, the controllers, the tracker model and
the ROS message conversions (pbn_ros.msgs) all use them.
"""

from __future__ import annotations

import math


def rotation(phi: float, theta: float, psi: float) -> tuple[float, ...]:
    """Row-major 3x3 R = Rz(psi) Ry(theta) Rx(phi): columns are the tip axes in the world."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return (cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf,
            sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf,
            -st, ct * sf, ct * cf)


def euler_zyx(R) -> tuple[float, float, float]:
    """(phi, theta, psi) of a row-major 3x3 rotation R = Rz(psi) Ry(theta) Rx(phi)."""
    theta = -math.asin(max(-1.0, min(1.0, R[6])))
    return math.atan2(R[7], R[8]), theta, math.atan2(R[3], R[0])


def rotation_to_quaternion(R) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a row-major 3x3 rotation (Shepperd's method)."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = R
    tr = m00 + m11 + m22
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        return ((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s)
    if m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        return (0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    if m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        return ((m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s)
    s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
    return ((m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s)


def quaternion_to_rotation(x: float, y: float, z: float, w: float) -> tuple[float, ...]:
    """Row-major 3x3 rotation of a quaternion (normalised first)."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return (1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y))
