"""The simulation: the needle plant (kinematics eq. 1 with the EFM eq. 16 and the disturbances of
Sec. III-B), the tracker model, `SimConfig`, the sim and tracker nodes, and the plant as a driver."""

from .disturbance import Disturbance, DisturbanceTerm
from .config import SimConfig
from .plant import NeedlePlant, dynamics, kinematics, realised_commands

__all__ = ["Disturbance", "DisturbanceTerm", "NeedlePlant", "SimConfig", "dynamics", "kinematics", "realised_commands"]
