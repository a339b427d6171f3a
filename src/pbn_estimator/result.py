"""`TipState`, the estimator's output record, and its construction from the filter state.

Covariances are row-major tuples. `cov` is the 8x8 error-state covariance in the filter's own
order (dp world mm, dtheta in the tip frame rad, df 1/mm). `pose_cov` is the 6x6 pose block in
the order and axes of nav_msgs/Odometry's pose covariance: (x, y, z, rotation about the world
X, Y, Z axes), i.e. the tip-frame rotation block turned into world axes, R P_theta R^T (mm^2,
mm rad, rad^2: a ROS node scales the position rows and columns by 1e-3 for metres).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from pbn_interfaces_py.rotations import rotation_to_quaternion

from .history import Record


class Counts(NamedTuple):
    updates: int = 0          # measurements applied
    rejected_gate: int = 0    # rejected by the NIS gate (outliers)
    rejected_stale: int = 0   # sampled before the history (too late to apply)


class TipState(NamedTuple):
    """The filtered tip at time t. Units: mm, rad, s, rad/s, 1/mm."""

    t: float
    p: tuple[float, float, float]
    R: tuple[float, ...]                   # row-major 3x3, tip frame in the world
    q: tuple[float, float, float, float]   # (x, y, z, w) of R
    v: tuple[float, float]                 # realised (v_y, v_z), eq. (10), for the current input
    v_cov: tuple[float, ...]               # 2x2 covariance of v, (rad/s)^2
    f: tuple[float, float]                 # tissue disturbance (f_y, f_z)
    f_cov: tuple[float, ...]               # 2x2 covariance of f, (1/mm)^2
    pose_cov: tuple[float, ...]            # 6x6, (x, y, z, rot X, rot Y, rot Z) in world axes
    cov: tuple[float, ...]                 # 8x8 error-state covariance (dp, dtheta, df)
    nis: float                             # NIS of the latest measurement (NaN before any)
    accepted: bool | None                  # the update(s) since the last predict all accepted; None: none
    counts: Counts


def _flat(M: np.ndarray) -> tuple[float, ...]:
    return tuple(M.ravel().tolist())


def world_pose_covariance(rec: Record) -> np.ndarray:
    """The 6x6 pose covariance with the rotation block in world axes: T P T^T, T = diag(I, R)."""
    T = np.eye(6)
    T[3:6, 3:6] = rec.R
    return T @ rec.P[0:6, 0:6] @ T.T


def tip_state(rec: Record, v: tuple[float, float], dv: np.ndarray, nis: float,
              accepted: bool | None, counts: Counts) -> TipState:
    """The output record of `rec`; v the realised commands, dv = d v / d f (2x2, diagonal)."""
    R = _flat(rec.R)
    Pf = rec.P[6:8, 6:8]
    return TipState(
        t=rec.t, p=tuple(rec.p.tolist()), R=R, q=rotation_to_quaternion(R), v=v,
        v_cov=_flat(dv @ Pf @ dv.T), f=tuple(rec.f.tolist()), f_cov=_flat(Pf),
        pose_cov=_flat(world_pose_covariance(rec)), cov=_flat(rec.P),
        nis=nis if nis is not None else math.nan, accepted=accepted, counts=counts)
