"""The needle as every package sees it: its parameters (`NeedleParams`, with the EFM of eq. 16)
and its segment geometry (eq. 9), shared by the plant, the controllers and the nodes.

Segment i steers on the plane beta_i = pi/4 + (i-1) pi/2 of the cross-section (angle from the
needle's +y axis towards +z). The projected offset (mm) of segment offsets S (mm) is d = B S with

    B = [[cos b1, cos b2, cos b3, cos b4],
         [sin b1, sin b2, sin b3, sin b4]]

and the dimensionless projected offset of eqs. (7), (10) is delta_pr = d / offset_ref.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from .efm import ExperimentalFittingModel
from .schema import spec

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


@dataclass(frozen=True)
class NeedleParams:
    """Physical parameters of the needle in tissue."""

    v1: float = field(default=1.0, metadata=spec(0.0, 20.0, lo_open=True, unit="mm/s",
                                                  doc="insertion speed"))
    kmin: float = field(default=0.0125, metadata=spec(0.0, 0.1, lo_open=True, unit="1/mm",
                                                       doc="EFM curvature, two forward segments"))
    kmax: float = field(default=0.015, metadata=spec(0.0, 0.1, lo_open=True, unit="1/mm",
                                                      doc="EFM curvature, one forward segment"))
    offset_ref: float = field(default=35.0, metadata=spec(0.0, 1000.0, lo_open=True, unit="mm",
                                                           doc="projected offset giving delta_pr = 1"))

    def __post_init__(self) -> None:
        if self.kmin > self.kmax:
            raise ValueError(f"needle.kmin ({self.kmin}) must be <= needle.kmax ({self.kmax})")

    @functools.cached_property
    def efm(self) -> ExperimentalFittingModel:
        return ExperimentalFittingModel(self.kmin, self.kmax)
