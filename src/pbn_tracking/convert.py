"""Sensor transform (tracker frame, mm) -> world tip pose (p in mm, row-major R): pure, no rclpy.

    T_world_tip = T_world_tracker @ T_tracker_sensor @ T_sensor_tip

T_tracker_sensor is what PLUS / 3D Slicer (OpenIGTLink TRANSFORM) and NDI give: a 4x4
homogeneous matrix, translation in mm. `tracking.registration` is T_world_tracker and
`tracking.tip_offset` T_sensor_tip (16 numbers each, row-major, mm). The result is in the cores'
units (mm); `topics.fill_pose` turns it into metres on the wire.

A frame that is not finite or whose rotation is not orthonormal within `tracking.orthonormal_tol`
(max |R^T R - I|, det > 0) raises `BadFrame`: the source counts it and publishes nothing (a
dropout, never a NaN pose). An accepted rotation is replaced by its nearest rotation (SVD polar
factor), so the published quaternion has unit norm even from float32 OpenIGTLink matrices.

5-DOF sensors (`tracking.five_dof`): only the needle axis (column 0 of the tip rotation, which
tip_offset maps onto the coil axis) and the position (tip_offset's translation lies on the coil
axis, so it does not depend on the roll) are used; the roll comes from `five_dof.RollTransport`
(omega_x = 0 from tracking.roll_reference). Its docstring says what the controllers need of the
orientation, why this is enough and what is lost.
"""

from __future__ import annotations

import math

import numpy as np

from .config import TrackerSourceConfig
from .five_dof import BadFrame, RollTransport

__all__ = ["BadFrame", "TipConverter", "check_transform", "matrix16", "nearest_rotation"]


def matrix16(values) -> np.ndarray:
    """4x4 float matrix of 16 row-major numbers (or of a 4x4 array-like)."""
    return np.asarray(values, dtype=float).reshape(4, 4)


def check_transform(T, tol: float) -> np.ndarray:
    """T (4x4) as float64 if it is finite and rigid within tol; else BadFrame (reason nan / not_rigid)."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise BadFrame("shape", f"expected a 4x4 matrix, got shape {T.shape}")
    if not np.isfinite(T).all():
        raise BadFrame("nan", "NaN or Inf in the sensor transform")
    R = T[:3, :3]
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > tol or np.linalg.det(R) <= 0 or np.abs(T[3] - (0.0, 0.0, 0.0, 1.0)).max() > tol:
        raise BadFrame("not_rigid", f"|R^T R - I| = {err:.3g} (tol {tol:g}), det {np.linalg.det(R):.3g}, "
                                    f"last row {T[3].tolist()}")
    return T


def nearest_rotation(R) -> np.ndarray:
    """The proper rotation closest to R in the Frobenius norm (polar factor by SVD)."""
    U, _, Vt = np.linalg.svd(R)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


class TipConverter:
    """convert(T_tracker_sensor) -> (p_mm, R_rowmajor) of the tip in the world frame; BadFrame if unusable.

    Holds the 5-DOF roll state (reset() forgets it)."""

    def __init__(self, cfg: TrackerSourceConfig):
        self.cfg = cfg
        self._Twt = cfg.T_world_tracker
        self._Tst = cfg.T_sensor_tip
        self.roll = RollTransport(cfg.roll_reference) if cfg.five_dof else None

    def reset(self) -> None:
        if self.roll is not None:
            self.roll.reset()

    def convert(self, T_tracker_sensor) -> tuple[tuple[float, float, float], tuple[float, ...]]:
        Tts = check_transform(T_tracker_sensor, self.cfg.orthonormal_tol)
        Tts = Tts.copy()
        Tts[:3, :3] = nearest_rotation(Tts[:3, :3])
        Tts[3] = (0.0, 0.0, 0.0, 1.0)
        T = self._Twt @ Tts @ self._Tst
        R = T[:3, :3]
        if self.roll is not None:
            R = self.roll.frame(R[:, 0])
        p = T[:3, 3]
        if not (np.isfinite(p).all() and np.isfinite(R).all()):  # cannot happen after the checks; never publish NaN
            raise BadFrame("nan", "non-finite tip pose")
        return (float(p[0]), float(p[1]), float(p[2])), tuple(float(v) for v in R.reshape(9))


def rotation_deg(axis: str, deg: float) -> np.ndarray:
    """4x4 rotation about x, y or z by deg degrees (for configs and tests)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    T = np.eye(4)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    T[i, i], T[i, j], T[j, i], T[j, j] = c, -s, s, c
    return T
