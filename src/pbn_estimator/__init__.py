"""Tip-state estimation: an error-state EKF of the needle tip on its own kinematics.

Pure numerical core (numpy/scipy, no ROS): `TipStateEstimator` filters tracker poses (6-DOF or
5-DOF, late, uneven, with outliers) into the tip pose, the realised commands v = (v_y, v_z) of
eq. (10) and the tissue disturbance f, with their covariances. See docs/derivation.md,
"Tip-state estimation (error-state EKF)".
"""

from .config import EstimatorConfig
from .eskf import TipStateEstimator
from .result import Counts, TipState

__all__ = ["Counts", "EstimatorConfig", "TipState", "TipStateEstimator"]
