"""`StepChain`: one needle's control chain, tracker pose -> [tip-state estimator] -> HLC -> LLC ->
allocator -> segment targets, composed from the per-role steppers on plain values (Fig. 1).

The nodes run the same steppers, one per process, and convert messages at the ROS boundary;
the in-process loop (`pbn simulate`, `pbn sweep`) and `pbn replay` run them through this chain,
so each per-step rule exists once. Inputs arrive as they would at the nodes: a tip pose
(`on_pose`: to the estimator, or straight to the HLC, then its command and the pose to the LLC)
and the joint states (`on_joints`: to the estimator, the LLC and the allocator); each estimate
goes on to the HLC and the LLC. `step()` is one lockstep control step.

Units: the cores' (mm, rad, rad/s, s; stamps in ns). With llc.mode = ideal only the HLC runs:
the plant is to realise v = v_ref itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pbn_allocator.stepper import AllocatorStepper
from pbn_estimator.stepper import EstimateOutput, EstimatorStepper
from pbn_hlc import ReferencePath
from pbn_hlc.stepper import HLCOutput, HLCStepper
from pbn_interfaces_py.units import through_metres
from pbn_llc.stepper import LLCOutput, LLCStepper

from .config import RunConfig

Offsets = tuple[float, ...]


@dataclass
class ChainOutputs:
    """What one input produced, in the order the nodes would publish it."""

    estimates: list[EstimateOutput] = field(default_factory=list)  # /pbn/tip_state
    commands: list[HLCOutput] = field(default_factory=list)   # /pbn/command_ref
    offsets: list[LLCOutput] = field(default_factory=list)    # /pbn/projected_offset_cmd
    targets: list[tuple[int, Offsets]] = field(default_factory=list)  # /pbn/segment_targets (ns, S mm)

    def extend(self, other: ChainOutputs) -> ChainOutputs:
        self.estimates += other.estimates
        self.commands += other.commands
        self.offsets += other.offsets
        self.targets += other.targets
        return self


class StepChain:
    def __init__(self, cfg: RunConfig, path: ReferencePath, pairing: str = "stamp"):
        dt, nd = cfg.sim.control_period, cfg.needle
        self.ideal = cfg.llc.mode == "ideal"
        self.hlc = HLCStepper(cfg.hlc, path, nd.v1, nd.kmax, cfg.safety, dt)
        self.llc = LLCStepper(nd, cfg.llc, cfg.safety, dt, pairing)
        self.alloc = AllocatorStepper(nd, cfg.allocator, dt, pairing, safety=cfg.safety)
        self.est = EstimatorStepper(cfg.estimator, nd, cfg.safety, pairing) if cfg.estimator.enabled else None

    def on_halt(self, halted: bool) -> None:
        for stepper in (self.est, self.hlc, self.llc, self.alloc):
            if stepper is not None:
                stepper.on_halt(halted)

    def on_pose(self, ns: int, p_mm, q) -> ChainOutputs:
        """A tracker pose of stamp ns: position p_mm (mm), quaternion q (x, y, z, w); with the
        estimator, p_mm None is a missing sample (its step is a prediction)."""
        out = ChainOutputs()
        if self.est is not None:
            for o in self.est.add("pose", ns, None if p_mm is None else (p_mm, q)):
                self._estimate(o, out)
            return out
        return self._to_controllers(ns, p_mm, q, None, out)

    def _estimate(self, o: EstimateOutput, out: ChainOutputs) -> None:
        """An estimate to the controllers, its position as the nodes read it from /pbn/tip_state."""
        out.estimates.append(o)
        self._to_controllers(o.ns, through_metres(o.state.p), o.state.q, o.state.v, out)

    def _to_controllers(self, ns: int, p_mm, q, v, out: ChainOutputs) -> ChainOutputs:
        """A tip pose (measured, or estimated with its realised commands v) to the HLC and the LLC."""
        cmd = self.hlc.on_pose(ns, p_mm, q)
        if cmd is not None:
            out.commands.append(cmd)
        if self.ideal:
            return out
        if cmd is not None:
            self._to_llc("ref", cmd.ns, (cmd.vy, cmd.vz), out)
        self._to_llc("pose", ns, (p_mm, q) if v is None else (p_mm, q, v), out)
        return out

    def on_joints(self, ns: int, S: Offsets) -> ChainOutputs:
        """The segment offsets S (mm) measured at stamp ns."""
        out = ChainOutputs()
        if self.est is not None:
            for o in self.est.add("joints", ns, S):
                self._estimate(o, out)
        if not self.ideal:
            self._to_llc("joints", ns, S, out)
            self._to_alloc("joints", ns, S, out)
        return out

    def step(self, ns: int, pose, S: Offsets) -> ChainOutputs:
        """One lockstep control step: the pose ((p_mm, q), or None when the tracker sent none)
        and the joint states S of stamp ns, in the order the sim publishes them."""
        if pose is not None or self.est is not None:
            out = self.on_pose(ns, *(pose or (None, None)))
        else:
            out = ChainOutputs()
        return out.extend(self.on_joints(ns, S))

    def _to_llc(self, key: str, ns: int, value, out: ChainOutputs) -> None:
        for o in self.llc.add(key, ns, value):
            out.offsets.append(o)
            self._to_alloc("cmd", o.ns, (o.dy, o.dz), out)

    def _to_alloc(self, key: str, ns: int, value, out: ChainOutputs) -> None:
        out.targets += self.alloc.add(key, ns, value)
