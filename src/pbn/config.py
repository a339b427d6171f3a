"""The run configuration: one YAML file with a section per component.

    path:        pbn_hlc.path_config.PathConfig (paper, straight, helix, csv)
    needle:      pbn_interfaces_py.needle.NeedleParams (the model every controller uses)
    plant:       pbn_sim.plant_config.PlantConfig (the true needle the sim integrates: scales of
                 needle's kmin, kmax, offset_ref, the EFM's shape, tissue layers, an actuator model;
                 by default the model itself)
    disturbance: pbn_sim.Disturbance (terms of f(omega))
    hlc:         pbn_hlc.HLCConfig
    estimator:   pbn_estimator.EstimatorConfig (the tip-state filter; off unless enabled)
    llc:         pbn_llc.LLCConfig
    allocator:   pbn_allocator.AllocatorConfig
    sim:         pbn_sim.config.SimConfig (time step, duration, tracker sampling, initial error)
    safety:      pbn_safety.SafetyConfig (pose gate, tracker-loss and heartbeat timeouts, resume)
    faults:      pbn_sim.faults.FaultConfig (fault injection for tests and drills; off by default)
    tracking, igtl, ndi: pbn_tracking configs of the real EM-tracker sources (used when graph.tracker is one)
    slicer:      the 3D Slicer sink (pbn_tracking.slicer_node), started when graph.slicer is true
    graph:       GraphConfig (which process plays each role)

`load_config(path)` validates everything (unknown keys, types, ranges) into frozen dataclasses;
cores never read files.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from pbn_allocator import AllocatorConfig
from pbn_drivers.limits import LastLineLimits
from pbn_estimator.config import EstimatorConfig
from pbn_hlc import HLCConfig, ReferencePath
from pbn_hlc.path_config import PathConfig, make_path
from pbn_hlc.stability import check_eq6
from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.namespace import validate_namespace
from pbn_interfaces_py.needle import NeedleParams
from pbn_interfaces_py.schema import build, spec, to_dict
from pbn_interfaces_py.topics import ROLES
from pbn_llc import LLCConfig
from pbn_safety.config import SafetyConfig
from pbn_sim import Disturbance
from pbn_sim.config import SimConfig
from pbn_sim.faults import FaultConfig
from pbn_sim.plant_config import PlantConfig
from pbn_tracking.config import IGTLConfig, NDIConfig, TrackerSourceConfig
from pbn_tracking.slicer_config import SlicerSinkConfig


@dataclass(frozen=True)
class GraphConfig:
    """The node graph of `pbn run`: which process plays each role.

    A value with no space or slash is a Python module run as `python -m MODULE`; anything else
    is a command line (e.g. a console script of a lab's driver package). Roles listed in
    `external` are already running elsewhere and are not started (their topics are still waited for).
    """

    sim: str = field(default="pbn_sim.node", metadata=spec(doc="needle sim or actuator driver"))
    tracker: str = field(default="pbn_sim.tracker_node", metadata=spec(doc="EM tracker source"))
    estimator: str = field(default="pbn_estimator.node", metadata=spec(
        doc="the tip-state estimator (started when estimator.enabled)"))
    hlc: str = field(default="pbn_hlc.node", metadata=spec())
    llc: str = field(default="pbn_llc.node", metadata=spec())
    allocator: str = field(default="pbn_allocator.node", metadata=spec())
    safety: str = field(default="pbn_safety.node", metadata=spec(doc="the safety supervisor (halts on tracker loss)"))
    external: tuple[str, ...] = field(default=(), metadata=spec(doc="roles not started by pbn run"))
    compose: tuple[str, ...] = field(default=(), metadata=spec(
        doc="groups of roles that share one process, e.g. [hlc+llc+allocator]: their messages to each "
            "other take Fast DDS's intra-process path (~30 us instead of ~300 us a hop), at the price "
            "of isolation (docs/design.md, Composition)"))
    slicer: bool = field(default=False, metadata=spec(
        doc="also start pbn_tracking.slicer_node: the tip pose and the path to 3D Slicer over OpenIGTLink "
            "(section slicer; README 'Showing the run in 3D Slicer')"))
    realtime_priority: int = field(default=0, metadata=spec(0, 99, doc=(
        "--clock wall: SCHED_FIFO priority of the control-chain processes (sim/driver, tracker, hlc, llc, "
        "allocator); 0 = the normal scheduler. Needs root or an rtprio limit (README 'Real-time priority')")))
    domain_id: int = field(default=-1, metadata=spec(-1, 101, doc="ROS_DOMAIN_ID (0-101 on Linux); -1 = an exported ROS_DOMAIN_ID, else one picked per run; `pbn run --domain` wins"))
    namespace: str = field(default="", metadata=spec(doc=(
        "ROS namespace of the whole graph (e.g. rig_a): every node, topic and service of the run under it, so "
        "two rigs can share a domain; '' = none; `pbn run --namespace` wins (README 'Domains and namespaces')")))
    live_gains: bool = field(default=True, metadata=spec(doc=(
        "the controllers' gains (spec live=True) may be changed while the run goes on (ros2 param set); "
        "false: every parameter is read-only, e.g. on a rig whose domain others can reach (README "
        "'Changing gains while it runs')")))
    discovery: str = field(default="localhost", metadata=spec(choices=("localhost", "subnet"),
                           doc="ROS_AUTOMATIC_DISCOVERY_RANGE: localhost (default, nothing leaves the machine) "
                               "or subnet (controller PC + rig PC; see README 'Across machines')"))
    static_peers: tuple[str, ...] = field(default=(), metadata=spec(
        doc="ROS_STATIC_PEERS: host names or IPs to reach even with localhost discovery"))
    connect_timeout: float = field(default=30.0, metadata=spec(0.0, 600.0, lo_open=True, unit="s"))
    stall_timeout: float = field(default=10.0, metadata=spec(0.0, 600.0, lo_open=True, unit="s",
                                 doc="lockstep: no progress for this long is a failure"))

    def __post_init__(self) -> None:
        object.__setattr__(self, "namespace", validate_namespace(self.namespace))  # ('/rig_a' form, '' for none)
        bad = [r for r in self.external if r not in ROLES]
        if bad:
            raise ConfigError("graph.external", list(self.external), f"a list of roles among {', '.join(ROLES)}")
        seen: set[str] = set()
        for group in self.compose:
            roles = self.group_roles(group)
            if len(roles) < 2 or any(r not in ROLES for r in roles):
                raise ConfigError("graph.compose", list(self.compose),
                                  f"groups of 2 or more roles joined by '+' (e.g. hlc+llc+allocator), among {', '.join(ROLES)}")
            twice = [r for r in roles if r in seen or roles.count(r) > 1]
            if twice:
                raise ConfigError("graph.compose", list(self.compose), f"each role in at most one group ('{twice[0]}' is in two)")
            ext = [r for r in roles if r in self.external]
            if ext:
                raise ConfigError("graph.compose", list(self.compose),
                                  f"roles pbn run starts ('{ext[0]}' is in graph.external)")
            seen.update(roles)

    @staticmethod
    def group_roles(group: str) -> tuple[str, ...]:
        return tuple(r.strip() for r in group.split("+"))

    def processes(self, skip: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
        """The roles pbn run starts, grouped by process, in start order (ROLES order; a group
        starts where its first role would); `skip`: roles the run does not have."""
        groups = [self.group_roles(g) for g in self.compose]
        out: list[tuple[str, ...]] = []
        for role in ROLES:
            if role in self.external or role in skip or any(role in g for g in out):
                continue
            out.append(next((tuple(r for r in ROLES if r in g) for g in groups if role in g), (role,)))
        return out


@dataclass(frozen=True)
class RunConfig:
    """Everything one run needs; `name` is the config file's stem."""

    path: PathConfig = field(default_factory=PathConfig)
    needle: NeedleParams = field(default_factory=NeedleParams)
    plant: PlantConfig = field(default_factory=PlantConfig)
    disturbance: Disturbance = field(default_factory=Disturbance)
    hlc: HLCConfig = field(default_factory=HLCConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    llc: LLCConfig = field(default_factory=LLCConfig)
    allocator: AllocatorConfig = field(default_factory=AllocatorConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    faults: FaultConfig = field(default_factory=FaultConfig)
    tracking: TrackerSourceConfig = field(default_factory=TrackerSourceConfig)
    igtl: IGTLConfig = field(default_factory=IGTLConfig)
    ndi: NDIConfig = field(default_factory=NDIConfig)
    slicer: SlicerSinkConfig = field(default_factory=SlicerSinkConfig)
    graph: GraphConfig = field(default_factory=GraphConfig)
    name: str = field(default="run", metadata=spec())
    description: str = field(default="", metadata=spec())
    base_dir: str = field(default=".", metadata=spec(doc="set by the loader: directory of the file"))

    @property
    def limits(self) -> LastLineLimits:
        """The last-line limits of the actuator side (the sim, a driver): the allocator's bounds."""
        a = self.allocator
        return LastLineLimits(a.b_lower, a.b_upper, a.rate_max)

    @property
    def absent_roles(self) -> tuple[str, ...]:
        """Roles this run does not have: the estimator unless estimator.enabled."""
        return () if self.estimator.enabled else ("estimator",)

    def with_overrides(self, *, llc_mode: str | None = None, dt: float | None = None) -> RunConfig:
        """A copy with the CLI's overrides applied (re-validated)."""
        return self.with_values({**({"llc.mode": llc_mode} if llc_mode is not None else {}),
                                 **({"sim.dt": dt} if dt is not None else {})})

    def with_values(self, values: dict[str, Any]) -> RunConfig:
        """A copy with dotted keys (`hlc.kb`) replaced, each section changed re-validated."""
        sections: dict[str, dict[str, Any]] = {}
        for key, v in values.items():
            sec, _, name = key.partition(".")
            sections.setdefault(sec, {})[name] = v
        cfg = self
        for sec, vals in sections.items():
            part = getattr(cfg, sec)
            cfg = replace(cfg, **{sec: build(type(part), {**to_dict(part), **vals}, sec)})
        return cfg


def parse_config(data: Any, *, name: str = "run", base_dir: str = ".") -> RunConfig:
    """Validate a plain dict (e.g. from YAML) into a RunConfig."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError("<root>", data, "a mapping with sections path, needle, disturbance, hlc, llc, allocator, sim")
    data = dict(data)
    data.setdefault("name", name)
    data.setdefault("base_dir", base_dir)
    cfg = build(RunConfig, data)
    check_eq6(cfg.hlc)
    cfg.plant.check(cfg.needle, cfg.sim.dt)
    grouped = [r for g in cfg.graph.compose for r in cfg.graph.group_roles(g) if r in cfg.absent_roles]
    if grouped:
        raise ConfigError("graph.compose", list(cfg.graph.compose), f"roles this run has ('{grouped[0]}' is "
                          "not started: estimator.enabled is false)")
    return cfg


def load_config(path: str | Path) -> RunConfig:
    """Read and validate a run configuration YAML file (with its `extends` chain resolved)."""
    p = Path(path)
    return parse_config(resolve_extends(p), name=p.stem, base_dir=str(p.parent.resolve()))


def resolve_extends(path: Path, _seen: tuple[Path, ...] = ()) -> dict:
    """The YAML mapping at `path`, merged onto the file its `extends:` names (relative to it).

    Sections merge key by key, the extending file winning; lists and values are replaced whole.
    A csv path (`path.file`) of the extended file stays relative to that file. The result has no
    `extends` key: the resolved config is what runs, and what a bag's provenance records."""
    key = "--config" if not _seen else "extends"
    data = read_yaml(path, key, "an existing YAML file (see config/)")
    if data is None:
        raise ConfigError(key, str(path), "a config with at least one section; this file is empty (it would run "
                          "every default): write e.g. `extends: case1.yaml`, or `{}` to run the defaults on purpose")
    if not isinstance(data, dict):
        if _seen:  # e.g. extends: /etc/passwd, a YAML scalar
            raise ConfigError(key, str(path), f"a run config YAML file (a mapping of sections); it holds a "
                              f"{type(data).__name__}")
        return data  # parse_config names the problem
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str) or not parent:
        raise ConfigError("extends", parent, "the file name of the config this one changes, e.g. case1.yaml")
    ppath = (path.parent / parent).resolve()
    chain = (*_seen, path.resolve())
    if ppath in chain:
        raise ConfigError("extends", parent, "a file not already in the chain "
                          + " -> ".join(q.name for q in (*chain, ppath)))
    base = resolve_extends(ppath, chain)
    pfile = (base.get("path") or {}).get("file") if isinstance(base.get("path"), dict) else None
    if pfile and not Path(pfile).is_absolute():
        base["path"] = {**base["path"], "file": str((ppath.parent / pfile).resolve())}
    for key, value in data.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            base[key] = {**base[key], **value}
        else:
            base[key] = value
    return base


class ConfigLoader(yaml.SafeLoader):
    """yaml.SafeLoader with YAML 1.2 numbers (`1e-3` is a float, not the string PyYAML's YAML 1.1
    makes of it) and duplicate keys refused (the later one would silently win)."""


ConfigLoader.add_implicit_resolver("tag:yaml.org,2002:float", re.compile(
    r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"), list("-+0123456789"))


def _mapping(loader: ConfigLoader, node: yaml.MappingNode) -> dict:
    seen: dict = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in seen:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key '{key}' (also on line "
                                                    f"{seen[key] + 1})", key_node.start_mark)
        seen[key] = key_node.start_mark.line
    return loader.construct_mapping(node, deep=True)


ConfigLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping)


def read_yaml(path: Path, key: str, what: str) -> Any:
    """The parsed YAML file at `path`; ConfigError(key, path, what) if it is missing, unreadable,
    not UTF-8 text or invalid YAML."""
    if not path.is_file():
        raise ConfigError(key, str(path), what)
    try:
        return yaml.load(read_text(path, key), Loader=ConfigLoader)  # noqa: S506 - a SafeLoader
    except yaml.YAMLError as exc:
        raise ConfigError(key, str(path), f"valid YAML ({exc})") from exc


def read_text(path: Path, key: str) -> str:
    """The UTF-8 text of `path` (a BOM allowed); ConfigError naming `key` if it cannot be read or
    is not UTF-8 text (binary, or UTF-16: the message says which)."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(key, str(path), f"a readable file ({exc.strerror or exc})") from exc
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise ConfigError(key, str(path), "a UTF-8 text file; this one is UTF-16: save it as UTF-8")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(key, str(path), f"a UTF-8 text file; byte {exc.start} is not UTF-8 "
                          "(a binary file?)") from None
    if "\x00" in text:
        raise ConfigError(key, str(path), "a text file; it holds NUL bytes (a binary file?)")
    return text


def build_path(cfg: RunConfig) -> ReferencePath:
    """The reference path of a run, checked against the needle's Kmax, and the run checked
    against it (`check_insertion`: not past the path's end, a log that fits in memory)."""
    path = make_path(cfg.path, cfg.needle.kmax, cfg.base_dir)
    check_insertion(cfg, path)
    return path


# a control step's log row while a run is in memory: 26 Python floats in a tuple (the loop) or in
# lists (the graph's monitor), then the numpy row they become (measured: ~1.1 kB)
LOG_BYTES_PER_STEP = 1100


def memory_limit_bytes() -> int:
    """The most a run's log may take: half of this machine's physical memory."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2
    except (ValueError, OSError, AttributeError):
        return 4 << 30


def longest_insertion(cfg: RunConfig, path: ReferencePath) -> float:
    """The longest sim.duration (s) on `path`: the path's length at needle.v1, plus the time the
    tip needs to make up its initial offset from {P}(0) (|sim.initial_error[:3]|), so that the
    HLC's virtual target can reach the end. Past the end the HLC follows a straight extension
    of path.s_max - path.length mm (30), then its target stops while the needle goes on."""
    offset = math.sqrt(sum(e * e for e in cfg.sim.initial_error[:3]))
    return (path.length + offset) / cfg.needle.v1


def check_insertion(cfg: RunConfig, path: ReferencePath) -> None:
    """ConfigError naming sim.duration if the insertion runs past the path's end
    (`longest_insertion`) or if the run's log would not fit in memory (`memory_limit_bytes`)."""
    sc, longest = cfg.sim, longest_insertion(cfg, path)
    if sc.duration > longest * (1 + 1e-9) + sc.dt:
        raise ConfigError("sim.duration", sc.duration, f"<= {math.floor(longest * 1000) / 1000:g} s: the "
                          f"{path.length:g} mm path ends after {path.length / cfg.needle.v1:g} s at needle.v1 = "
                          f"{cfg.needle.v1:g} mm/s, plus {longest - path.length / cfg.needle.v1:.3g} s for the tip's "
                          "initial offset |sim.initial_error[:3]|; beyond, the needle would leave the path (the "
                          "virtual target stops at its straight extension). Shorten sim.duration (or --duration), "
                          "or lengthen the path")
    steps = -(-sc.steps // sc.control_every)
    need, limit = steps * LOG_BYTES_PER_STEP, memory_limit_bytes()
    if need > limit:
        raise ConfigError("sim.duration", sc.duration, f"a run whose log fits in memory: {steps:.3g} control steps "
                          f"(sim.duration / the control period {sc.control_period:g} s) log ~{need / 1e9:.3g} GB, "
                          f"more than the limit of {limit / 1e9:.3g} GB (half this machine's memory). Shorten "
                          "sim.duration, or lengthen the control period (sim.tracker_rate, sim.dt)")
