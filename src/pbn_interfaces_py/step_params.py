"""`StepParams`: the parameters every pbn node gets from `pbn run` beside its config sections
(the `step.*` ROS parameters), derived once from the run config by `pbn.graph.node_params`.

Declared, typed and bounded like the config sections (pbn_ros.ros_params.declare_config), so a
bad value stops a node with a message naming `step.<key>`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .schema import spec
from .sync import PAIRINGS

CLOCK_MODES = ("sim", "wall")


@dataclass(frozen=True)
class StepParams:
    control_period: float = field(default=0.01, metadata=spec(1e-5, 10.0, lo_open=True, unit="s", doc=(
        "the controllers' period: one tracker sample (sim.dt x control_every)")))
    clock_mode: str = field(default="sim", metadata=spec(choices=CLOCK_MODES, doc=(
        "sim: deterministic lockstep; wall: real time")))
    joints_pairing: str = field(default="stamp", metadata=spec(choices=PAIRINGS, doc=(
        "how joint states pair with a step's other inputs: by stamp (lockstep) or the newest (real time)")))
    duration: float = field(default=120.0, metadata=spec(0.0, 1e5, lo_open=True, unit="s", doc=(
        "the insertion's length (sim.duration)")))
    base_dir: str = field(default=".", metadata=spec(doc="the config's directory (relative path files)"))
    use_estimate: bool = field(default=False, metadata=spec(doc=(
        "the HLC and the LLC read the estimator's /pbn/tip_state instead of the tracker's /pbn/tip_pose")))
    live_gains: bool = field(default=True, metadata=spec(doc=(
        "the controllers accept live changes of their gains (graph.live_gains)")))
    initial_state: tuple[float, ...] = field(default=(0.0,) * 6, metadata=spec(
        -1e4, 1e4, length=6, unit="mm, mm, mm, rad, rad, rad", doc="the sim's start: x, y, z, phi, theta, psi"))

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in self.initial_state):
            raise ValueError("step.initial_state must be finite")
