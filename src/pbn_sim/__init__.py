"""Needle plant: kinematics eq. (1), EFM eq. (16), disturbances of Sec. III-B."""

from .disturbance import Disturbance, DisturbanceTerm
from .efm import ExperimentalFittingModel
from .plant import NeedleParams, NeedlePlant, dynamics, euler_zyx, kinematics, realised_commands, rotation

__all__ = ["Disturbance", "DisturbanceTerm", "ExperimentalFittingModel", "NeedleParams", "NeedlePlant",
           "dynamics", "euler_zyx", "kinematics", "realised_commands", "rotation"]
