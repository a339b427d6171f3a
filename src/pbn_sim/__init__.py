"""Needle plant: kinematics eq. (1), EFM eq. (16), disturbances of Sec. III-B."""

from .disturbance import Disturbance, DisturbanceTerm
from .config import SimConfig
from .plant import NeedlePlant, dynamics, kinematics, realised_commands

__all__ = ["Disturbance", "DisturbanceTerm", "NeedlePlant", "SimConfig", "dynamics", "kinematics", "realised_commands"]
