"""`PlantConfig`: the true needle the simulation integrates, apart from the model (the `needle`
section) that every controller uses. The defaults are the model itself, so a config without a
`plant` section runs as before, bit for bit.

* `kmin_scale`, `kmax_scale`, `offset_ref_scale`: the true Kmin, Kmax of eq. (16) and the true
  offset_ref of eq. (9) as multipliers of needle.kmin, needle.kmax, needle.offset_ref (they sweep
  as factors; 1 = the model's). v1 stays the model's: it is the insertion stage's commanded speed.
* `efm_shape`: the true gradient's dependence on the steering plane, "sin2" (eq. 16,
  K = Kmin + (Kmax - Kmin) sin^2(2 theta)) or "isotropic" (K = (Kmin + Kmax)/2 on every plane,
  the constant K_i of eq. (10), footnote 1).
* `layers`: tissue layers, [{from_mm, scale}, ...] by depth: from the insertion depth from_mm on
  (the arc length the tip has travelled, v1 t while it inserts), the true K is multiplied by
  scale, until the next layer; a step, not a blend. Before the first layer, 1. f (Sec. III-B) is
  added to the scaled K unscaled (eq. 10).
* `actuator_tau`, `actuator_backlash`, `actuator_delay`: the segments' drives between the
  accepted targets and the offsets they hold (`pbn_sim.actuator`); 0 = none.
"""

from __future__ import annotations

import bisect
import dataclasses
from dataclasses import dataclass, field

from pbn_interfaces_py.efm import ExperimentalFittingModel
from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.needle import NeedleParams
from pbn_interfaces_py.schema import spec

from .actuator import SegmentActuator, delay_steps
from .disturbance import Disturbance
from .plant import NeedlePlant

EFM_SHAPES = ("sin2", "isotropic")


@dataclass(frozen=True)
class CurvatureLayer:
    """A tissue layer: from insertion depth from_mm on, the true K times scale."""

    from_mm: float = field(default=0.0, metadata=spec(0.0, 1e5, unit="mm", doc="insertion depth where it starts"))
    scale: float = field(default=1.0, metadata=spec(0.0, 10.0, lo_open=True, doc="multiplier of the true K"))

    def __str__(self) -> str:  # (as in YAML: docs/config.md lists a config's layers so)
        return f"{{from_mm: {self.from_mm:g}, scale: {self.scale:g}}}"


@dataclass(frozen=True)
class IsotropicGain:
    """K = (Kmin + Kmax)/2 on every steering plane: eq. (10)'s constant K_i (footnote 1)."""

    efm: ExperimentalFittingModel

    def gain_of_offset(self, dy: float, dz: float) -> float:
        return self.efm.mean


@dataclass(frozen=True)
class PlantConfig:
    """The true needle the sim integrates; the controllers keep the needle section (the model)."""

    kmin_scale: float = field(default=1.0, metadata=spec(0.0, 10.0, lo_open=True, doc=(
        "true Kmin = needle.kmin x this (eq. 16)")))
    kmax_scale: float = field(default=1.0, metadata=spec(0.0, 10.0, lo_open=True, doc=(
        "true Kmax = needle.kmax x this (eq. 16)")))
    offset_ref_scale: float = field(default=1.0, metadata=spec(0.0, 10.0, lo_open=True, doc=(
        "true offset_ref = needle.offset_ref x this: > 1, the same offsets bend the needle less (eq. 9)")))
    efm_shape: str = field(default="sin2", metadata=spec(choices=EFM_SHAPES, doc=(
        "the true K(theta): sin2 = eq. (16); isotropic = (Kmin + Kmax)/2 on every plane")))
    layers: tuple[CurvatureLayer, ...] = field(default=(), metadata=spec(doc=(
        "tissue layers [{from_mm (mm of insertion depth), scale}], by depth: from from_mm on the true K "
        "is scaled, until the next layer (a step)")))
    actuator_tau: float = field(default=0.0, metadata=spec(0.0, 10.0, unit="s", doc=(
        "first-order lag of the segments behind their targets; 0 = none")))
    actuator_backlash: float = field(default=0.0, metadata=spec(0.0, 100.0, unit="mm", doc=(
        "play between drive and segment: a reversal moves the drive this far before the segment follows; 0 = none")))
    actuator_delay: float = field(default=0.0, metadata=spec(0.0, 10.0, unit="s", doc=(
        "pure delay of the targets, in whole plant steps (sim.dt); 0 = none")))

    def __post_init__(self) -> None:
        depths = tuple(ly.from_mm for ly in self.layers)
        if any(b <= a for a, b in zip(depths, depths[1:])):
            raise ConfigError("plant.layers", [dataclasses.asdict(ly) for ly in self.layers],
                              "layers in order of depth, each from_mm deeper than the one before")
        object.__setattr__(self, "_depths", depths)
        object.__setattr__(self, "_scales", tuple(ly.scale for ly in self.layers))

    def curvature_scale(self, depth: float) -> float:
        """The layers' multiplier of K at insertion depth `depth` (mm): 1 before the first."""
        i = bisect.bisect_right(self._depths, depth)  # type: ignore[attr-defined]
        return self._scales[i - 1] if i else 1.0  # type: ignore[attr-defined]

    def true_needle(self, needle: NeedleParams) -> NeedleParams:
        """The true NeedleParams: the model's with kmin, kmax, offset_ref scaled (itself if all 1)."""
        if self.kmin_scale == self.kmax_scale == self.offset_ref_scale == 1.0:
            return needle
        kmin, kmax = needle.kmin * self.kmin_scale, needle.kmax * self.kmax_scale
        if kmin > kmax:
            raise ConfigError("plant.kmin_scale", self.kmin_scale, (
                f"a scale with the true Kmin <= the true Kmax (eq. 16): needle.kmin x plant.kmin_scale = {kmin:g} "
                f"> needle.kmax x plant.kmax_scale = {kmax:g} 1/mm; lower plant.kmin_scale or raise plant.kmax_scale"))
        return dataclasses.replace(needle, kmin=kmin, kmax=kmax, offset_ref=needle.offset_ref * self.offset_ref_scale)

    def check(self, needle: NeedleParams, dt: float) -> None:
        """ConfigError if this plant does not fit the model `needle` and the plant step `dt` (s)."""
        self.true_needle(needle)
        if self.actuator_delay > 0 and delay_steps(self.actuator_delay, dt) == 0:
            raise ConfigError("plant.actuator_delay", self.actuator_delay, (
                f"0 or at least half a plant step (sim.dt = {dt:g} s): the delay counts whole plant steps"))

    def plant(self, needle: NeedleParams, disturbance: Disturbance | None = None) -> NeedlePlant:
        """The NeedlePlant of the true needle for the model `needle`."""
        true = self.true_needle(needle)
        gain = true.efm if self.efm_shape == "sin2" else IsotropicGain(true.efm)
        return NeedlePlant(true, disturbance, gain=gain,
                           curvature_scale=self.curvature_scale if self.layers else None)

    def actuator(self, dt: float, initial) -> SegmentActuator:
        """The segments' drives, stepped every plant step of dt (s), at rest at `initial` (mm)."""
        return SegmentActuator(dt, self.actuator_tau, self.actuator_backlash, self.actuator_delay, initial)
