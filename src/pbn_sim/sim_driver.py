"""`SimDriver`: the needle plant behind the actuator-driver API, so that the simulation is one
driver among others (`pbn_drivers.driver_node` with `driver: pbn_sim.sim_driver:SimDriver`).

Ideal segment servos by default (a written target is the realised offset at once; the driver
node already limits the rate), the insertion stage at the commanded speed, the plant of eq. (1)
with the disturbances integrated in `update(dt)` with RK4 steps of at most `sim.dt`. With
insertion speed 0 the tip does not move (every term of eq. (1) scales with v1). The lockstep
simulation stays in `pbn_sim.node`; this driver runs in real time under `--clock wall`.

The `plant` section (`pbn_sim.plant_config`) makes the needle another than the model, as in the
sim node: the true needle, its layers by the depth inserted, and an actuator model the segments
follow in `update`, one step per RK4 substep (taken as sim.dt long: it is when the driver period
is a multiple of sim.dt, as under `pbn run`).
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
from .plant_config import PlantConfig


class SimDriver(ActuatorDriver):
    def __init__(self, needle: NeedleParams | None = None, disturbance: Disturbance | None = None,
                 initial_state=(0.0,) * 6, initial_offsets: Offsets = (0.0,) * 4, dt: float = 0.001,
                 plant: PlantConfig | None = None, **params):
        super().__init__(**params)
        self.needle = needle or NeedleParams()
        self.disturbance = disturbance or Disturbance()
        self.truth = plant or PlantConfig()
        self.truth.check(self.needle, dt)
        self.x = tuple(float(v) for v in initial_state)
        self.S: Offsets = tuple(float(v) for v in initial_offsets)  # type: ignore[assignment]
        self.targets: Offsets = self.S
        self.actuator = self.truth.actuator(dt, self.S)
        self.depth = 0.0  # mm inserted
        self.dt = dt
        self.t = 0.0
        self.v = 0.0
        self.enabled = False
        self._plants: dict[float, NeedlePlant] = {}

    @classmethod
    def from_graph(cls, context, **params) -> "SimDriver":
        """Built from the sim role's config sections (needle, plant, disturbance, sim) and
        initial_state, read through the driver node's `GraphContext`."""
        sim = context.config("sim", SimConfig)
        return cls(context.config("needle", NeedleParams), context.config("disturbance", Disturbance),
                   context.step.initial_state, sim.initial_offsets, sim.dt,
                   plant=context.config("plant", PlantConfig), **params)

    def connect(self) -> None:
        pass

    def enable(self) -> None:
        self.enabled = True

    def write_targets(self, S: Offsets) -> None:
        if self.enabled:
            self.targets = tuple(S)  # type: ignore[assignment]
            if self.actuator.ideal:
                self.S = self.targets

    def set_insertion_speed(self, v: float) -> None:
        self.v = max(0.0, float(v)) if self.enabled else 0.0

    def read_positions(self) -> Offsets:
        return self.S

    def stop(self) -> None:
        self.v = 0.0
        self.targets = self.S  # (the segments hold where they are)
        self.actuator.reset(self.S)

    def disable(self) -> None:
        self.stop()
        self.enabled = False

    def _plant(self) -> NeedlePlant:
        p = self._plants.get(self.v)
        if p is None:
            p = self._plants[self.v] = self.truth.plant(dataclasses.replace(self.needle, v1=self.v), self.disturbance)
        return p

    def update(self, dt: float) -> None:
        """Advance the plant by dt (s), the segments following their targets (held offsets with
        an ideal actuator)."""
        if dt <= 0:
            return
        moving = self.enabled and not self.actuator.ideal
        if self.v > 0 or moving:
            n = max(1, math.ceil(dt / self.dt - 1e-9))
            h = dt / n
            plant = self._plant() if self.v > 0 else None
            for i in range(n):
                if moving:
                    self.S = self.actuator.step(self.targets)
                if plant is not None:
                    dy, dz = project(self.S, plant.params.offset_ref)
                    self.x = plant.step(self.t + i * h, self.x, dy, dz, h, depth=self.depth)
                    self.depth += self.v * h
        self.t += dt

    def tip_pose(self):
        return self.x[:3], rotation(*self.x[3:6])
