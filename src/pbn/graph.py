"""Launch specs of the node graph: one process per role, its command line and its parameters.

No rclpy here: this is what `pbn run` starts, computed from the RunConfig.
"""

from __future__ import annotations

import importlib.util
import shlex
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import yaml

from pbn_hlc import ReferencePath
from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.step_params import StepParams
from pbn_ros.ros_params import params_for

from pbn_interfaces_py.topics import NODE_NAMES, ROLES

from .config import RunConfig, build_path
from .loop import initial_state


@dataclass(frozen=True)
class NodeSpec:
    """One process of the graph: `role` names it (`hlc+llc+allocator` for a composed one), `roles`
    are the roles it plays, `params` the ROS parameters of each role."""

    role: str
    argv: tuple[str, ...]
    params: dict
    roles: tuple[str, ...] = ()

    def plays(self, role: str) -> bool:
        return role in (self.roles or (self.role,))


def _is_module(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        return False


def command_for(role: str, value: str) -> list[str]:
    """argv for a role's configured process: `python -m MODULE [ARGS]` when the first word is an
    importable module (e.g. `my_lab.driver --ros-args -p port:=/dev/ttyUSB0`), else the command line."""
    words = shlex.split(value)
    first = words[0] if words else ""
    if first and "/" not in first:
        if _is_module(first):
            return [sys.executable, "-u", "-m", first, *words[1:]]
        if shutil.which(first) is not None:  # a console script or program on PATH
            return words
    elif first and Path(first).is_file():
        return words
    raise ConfigError(f"graph.{role}", value, "an importable Python module (e.g. pbn_sim.node), optionally followed "
                      "by arguments, or a command line whose program exists")


# the config sections each role's node reads (the real tracker sources of pbn_tracking read
# tracking/igtl/ndi, the sim's tracker sim/faults); every role also gets the `step` parameters
SECTIONS = {"sim": ("needle", "plant", "sim", "disturbance", "safety"), "tracker": ("sim", "faults", "tracking", "igtl", "ndi"),
            "estimator": ("needle", "estimator", "safety"),
            "hlc": ("needle", "path", "hlc", "safety"), "llc": ("needle", "llc", "safety"),
            "allocator": ("needle", "allocator", "safety"), "safety": ("safety",)}


def node_params(cfg: RunConfig, role: str, clock: str = "sim", path: ReferencePath | None = None) -> dict:
    """The ROS parameters of a role (flat `section.key` names); `path`: the run's reference path
    if the caller has built it already."""
    p: dict = {}
    for sec in SECTIONS[role]:
        p.update(params_for(sec, getattr(cfg, sec)))
    start = initial_state(cfg, path or build_path(cfg)) if role == "sim" else (0.0,) * 6
    p.update(params_for("step", StepParams(
        control_period=cfg.sim.control_period, clock_mode=clock, joints_pairing="stamp" if clock == "sim" else "latest",
        duration=cfg.sim.duration, base_dir=cfg.base_dir, use_estimate=cfg.estimator.enabled,
        live_gains=cfg.graph.live_gains,
        initial_state=tuple(float(v) for v in start))))
    if role == "sim":  # the driver node's last-line limits: the allocator's bounds
        p.update(params_for("limits", cfg.limits))
    return p


def pbn_statuses(cfg: RunConfig) -> tuple[str, ...]:
    """Status names of the roles `pbn run` starts with pbn's own node (a lab's driver need not
    publish pbn diagnostics)."""
    from .config import GraphConfig

    default = GraphConfig()
    return tuple(NODE_NAMES[r] for r in ROLES
                 if r not in cfg.graph.external and r not in cfg.absent_roles
                 and getattr(cfg.graph, r) == getattr(default, r))


def write_params(param_dir: Path, name: str, params: dict) -> Path:
    """param_dir/NAME.yaml, a ROS params file giving `params` to whatever node reads it."""
    f = param_dir / f"{name}.yaml"
    f.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}, sort_keys=False))
    return f


def namespace_args(namespace: str) -> list[str]:
    """The ROS arguments (after a `--ros-args`) that put a node under the graph's namespace
    (graph.namespace, '/rig_a' form): `-r __ns:=/rig_a`; none without one. Every process pbn run
    starts gets them (the recorder and a composed container too)."""
    return ["-r", f"__ns:={namespace}"] if namespace else []


def node_specs(cfg: RunConfig, param_dir: Path, clock: str = "sim", path: ReferencePath | None = None) -> list[NodeSpec]:
    """Specs of the roles pbn run starts, writing each role's params YAML into param_dir; every
    process under graph.namespace (namespace_args)."""
    ns = namespace_args(cfg.graph.namespace)
    if cfg.llc.mode == "ideal":
        raise ConfigError("llc.mode", "ideal", "adaptive or pd for `pbn run` (ideal bypasses the segments)")
    if clock == "sim" and cfg.sim.tracker_dropout > 0:
        raise ConfigError("sim.tracker_dropout", cfg.sim.tracker_dropout,
                          "0 for the lockstep graph (--clock sim): a missing sample leaves its step without a "
                          "command and the lockstep waits; use pbn simulate, or --clock wall")
    specs = []
    for roles in cfg.graph.processes(cfg.absent_roles):
        params = {role: node_params(cfg, role, clock, path) for role in roles}
        files = {role: write_params(param_dir, role, params[role]) for role in roles}
        if len(roles) == 1:
            role = roles[0]
            argv = command_for(role, getattr(cfg.graph, role)) + ["--ros-args", "--params-file", str(files[role]), *ns]
            specs.append(NodeSpec(role, tuple(argv), params[role], roles))
            continue
        name = "+".join(roles)
        args = []
        for role in roles:
            module = getattr(cfg.graph, role)
            if len(shlex.split(module)) != 1 or "/" in module or not _is_module(module):
                raise ConfigError("graph.compose", name, f"roles run by a Python node module; graph.{role} is "
                                  f"'{module}' (a command line or arguments cannot be composed: run it as its own process)")
            args.append(f"{module}={files[role]}")
        tail = ("--ros-args", *ns) if ns else ()
        specs.append(NodeSpec(name, (sys.executable, "-u", "-m", "pbn_ros.container", *args, *tail), params, roles))
    if cfg.graph.slicer:  # a viewer beside the graph: not a role, nothing waits for it
        params = params_for("slicer", cfg.slicer)
        f = write_params(param_dir, "slicer", params)
        specs.append(NodeSpec("slicer", (sys.executable, "-u", "-m", "pbn_tracking.slicer_node", "--ros-args",
                                         "--params-file", str(f), *ns), params))
    return specs
