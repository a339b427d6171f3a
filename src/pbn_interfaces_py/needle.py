"""Needle geometry shared by the plant, the allocator and the nodes (eq. 9).

Segment i steers on the plane beta_i = pi/4 + (i-1) pi/2 of the cross-section (angle from the
needle's +y axis towards +z). The projected offset (mm) of segment offsets S (mm) is d = B S with

    B = [[cos b1, cos b2, cos b3, cos b4],
         [sin b1, sin b2, sin b3, sin b4]]

and the dimensionless projected offset of eqs. (7), (10) is delta_pr = d / offset_ref.
"""

from __future__ import annotations

import math

import numpy as np

N_SEGMENTS = 4
JOINT_NAMES = tuple(f"segment_{i}" for i in range(1, N_SEGMENTS + 1))
SEGMENT_ANGLES = tuple(math.pi / 4 + i * math.pi / 2 for i in range(N_SEGMENTS))  # rad, eq. (9)
B = np.array([[math.cos(b) for b in SEGMENT_ANGLES], [math.sin(b) for b in SEGMENT_ANGLES]])
_B = B.tolist()


def project(S, offset_ref: float) -> tuple[float, float]:
    """Dimensionless projected offset (delta_y, delta_z) of segment offsets S (mm), eq. (9)."""
    s0, s1, s2, s3 = S
    r0, r1 = _B
    return ((r0[0] * s0 + r0[1] * s1 + r0[2] * s2 + r0[3] * s3) / offset_ref,
            (r1[0] * s0 + r1[1] * s1 + r1[2] * s2 + r1[3] * s3) / offset_ref)
