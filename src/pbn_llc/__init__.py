"""Adaptive low-level controller: PD + Gaussian-RBF adaptive term (eqs. 10-15), in the readings of
docs/derivation.md ("LLC")."""

from .config import LLCConfig
from .estimator import CommandEstimator, body_rates
from .llc import AdaptiveLLC, LLCCommand, LLCObservation
from .rbf import GaussianRBF, GaussianRBFGrid

__all__ = ["LLCConfig", "CommandEstimator", "body_rates", "AdaptiveLLC", "LLCCommand", "LLCObservation",
           "GaussianRBF", "GaussianRBFGrid"]
