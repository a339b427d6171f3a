"""Adaptive low-level controller: PD + Gaussian-RBF adaptive term (eqs. 10-12)."""

from .config import LLCConfig
from .estimator import CommandEstimator, body_rates
from .llc import AdaptiveLLC, LLCCommand, LLCObservation
from .rbf import GaussianRBF

__all__ = ["LLCConfig", "CommandEstimator", "body_rates", "AdaptiveLLC", "LLCCommand", "LLCObservation",
           "GaussianRBF"]
