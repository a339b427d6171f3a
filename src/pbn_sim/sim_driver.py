"""`SimDriver`: the needle plant behind the actuator-driver API, so that the simulation is one
driver among others (`pbn_drivers.driver_node` with `driver: pbn_sim.sim_driver:SimDriver`).

Ideal segment servos (a written target is the realised offset at once; the driver node already
limits the rate), the insertion stage at the commanded speed, the plant of eq. (1) with the
disturbances integrated in `update(dt)` with RK4 steps of at most `sim.dt`. With insertion speed
0 the tip does not move (every term of eq. (1) scales with v1). The lockstep simulation stays
in `pbn_sim.node`; this driver runs in real time under `--clock wall`.
"""

from __future__ import annotations

import dataclasses
import math

from pbn_interfaces_py.needle import project

from .disturbance import Disturbance
from pbn_drivers.driver import ActuatorDriver, Offsets
from pbn_interfaces_py.needle import NeedleParams
from pbn_interfaces_py.rotations import rotation

from .config import SimConfig
from .plant import NeedlePlant


class SimDriver(ActuatorDriver):
    def __init__(self, needle: NeedleParams | None = None, disturbance: Disturbance | None = None,
                 initial_state=(0.0,) * 6, initial_offsets: Offsets = (0.0,) * 4, dt: float = 0.001, **params):
        super().__init__(**params)
        self.needle = needle or NeedleParams()
        self.disturbance = disturbance or Disturbance()
        self.x = tuple(float(v) for v in initial_state)
        self.S: Offsets = tuple(float(v) for v in initial_offsets)  # type: ignore[assignment]
        self.dt = dt
        self.t = 0.0
        self.v = 0.0
        self.enabled = False
        self._plants: dict[float, NeedlePlant] = {}

    @classmethod
    def from_graph(cls, context, **params) -> "SimDriver":
        """Built from the sim role's config sections (needle, disturbance, sim) and initial_state,
        read through the driver node's `GraphContext`."""
        sim = context.config("sim", SimConfig)
        return cls(context.config("needle", NeedleParams), context.config("disturbance", Disturbance),
                   context.step.initial_state, sim.initial_offsets, sim.dt, **params)

    def connect(self) -> None:
        pass

    def enable(self) -> None:
        self.enabled = True

    def write_targets(self, S: Offsets) -> None:
        if self.enabled:
            self.S = tuple(S)  # type: ignore[assignment]

    def set_insertion_speed(self, v: float) -> None:
        self.v = max(0.0, float(v)) if self.enabled else 0.0

    def read_positions(self) -> Offsets:
        return self.S

    def stop(self) -> None:
        self.v = 0.0

    def disable(self) -> None:
        self.stop()
        self.enabled = False

    def _plant(self) -> NeedlePlant:
        p = self._plants.get(self.v)
        if p is None:
            p = self._plants[self.v] = NeedlePlant(dataclasses.replace(self.needle, v1=self.v), self.disturbance)
        return p

    def update(self, dt: float) -> None:
        """Advance the plant by dt (s) with the offsets held."""
        if dt <= 0:
            return
        if self.v > 0:
            dy, dz = project(self.S, self.needle.offset_ref)
            n = max(1, math.ceil(dt / self.dt - 1e-9))
            h = dt / n
            plant = self._plant()
            for i in range(n):
                self.x = plant.step(self.t + i * h, self.x, dy, dz, h)
        self.t += dt

    def tip_pose(self):
        return self.x[:3], rotation(*self.x[3:6])
