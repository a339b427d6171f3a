"""Bags analysed: one bag -> its config, provenance, log (pbn.loop.COLUMNS + pos_err/ang_err),
RunResult and metrics, and every gap (`Run.missing`).

A bag written by `pbn run --record` carries the run's resolved config (metadata record `pbn`);
its messages are paired by stamp exactly as the live monitor pairs them (pbn.steplog.rows_to_log),
so the metrics equal those `pbn run` printed. Any other bag the recorder wrote (a rig: no ground
truth, no realised commands, maybe no `pbn` metadata) gives what its topics allow, and every gap
is listed as a "missing" note. Units as in pbn.metrics: mm, rad, rad/s, s.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.errors import PbnError
from pbn_interfaces_py.topics import NODE_NAMES
from pbn_ros import msgs

from .config import RunConfig, build_path, parse_config
from .loop import ESTIMATOR_KEYS, RunResult
from .metrics import compute_metrics
from .steplog import ROW_TOPICS, WALL_TIME_KEY, insertion_wall_time_s, number, rows_to_log

WALL_STAMP_NS = 86_400 * 10**9  # stamps later than one day are wall-clock (epoch) times, not sim time
NEEDED = ("err", "true", "meas", "ref", "real", "joints")  # any one of these makes a report


@dataclass
class Run:
    """One bag, analysed: its config, log (pbn.loop.COLUMNS + pos_err/ang_err), metrics and gaps."""

    bag: Path
    config: RunConfig
    provenance: dict[str, str]  # the bag's `pbn` metadata record ({} without one)
    config_yaml: str
    result: RunResult
    metrics: dict  # compute_metrics(result) with absent data as NaN/None, plus "bag"
    missing: list[str] = field(default_factory=list)

    @property
    def label(self) -> str:
        return f"{self.config.name}/{self.config.llc.mode}"


# ------------------------------------------------------------------ decoding, checked
def decoded(bag, topic: tp.Topic) -> list[tuple[int, object]]:
    """(log time ns, message) of `topic` in the bag, in file order ([] if absent); PbnError naming
    the bag and the topic if the bag gives it another type than the contract's, its type is not
    installed, or a message does not decode (junk CDR)."""
    from rclpy.serialization import deserialize_message

    typ = bag.topics.get(topic.name)
    if typ is None:
        return []
    if typ != topic.type:
        raise PbnError(f"{bag.path}: topic {topic.name} has type {typ}, pbn's is {topic.type} (a bag of "
                       "another graph? pbn report reads bags of pbn run --record or pbn record)")
    try:
        cls = msgs.msg_class(topic)
    except (ImportError, AttributeError, ValueError) as exc:
        raise PbnError(f"{bag.path}: the message type {typ} of {topic.name} is not installed ({exc})") from None
    out = []
    for i, m in enumerate(bag.raw(topic.name)):
        try:
            out.append((m.log_time, deserialize_message(m.data, cls)))
        except Exception as exc:  # noqa: BLE001 - rclpy raises its own RMWError on bad CDR
            raise PbnError(f"{bag.path}: message {i + 1} of {topic.name} (log time {m.log_time * 1e-9:.3f} s) does "
                           f"not decode as {typ}: the bag is corrupt ({type(exc).__name__})") from None
    return out


# ------------------------------------------------------------------ config and provenance
def bag_config(bag, missing: list[str]) -> tuple[RunConfig, str, dict[str, str], bool]:
    """(config, its YAML, provenance, True if the config is the bag's) from the bag's `pbn` metadata;
    without it (or if it does not parse) the default config `parse_config({})` named after the bag,
    with a note in `missing`."""
    import yaml

    md = dict(bag.metadata.get("pbn", {}))
    text = md.get("config_yaml", "")
    if text:
        try:
            data = yaml.safe_load(text)
            cfg = parse_config(data, name=md.get("config_name") or (data or {}).get("name", "run"))
            return cfg, text, md, True
        except (yaml.YAMLError, PbnError, ValueError, TypeError) as exc:
            missing.append(f"the bag's recorded config does not parse ({exc}): the default config is used "
                           "for dt, bounds and the metrics window")
    else:
        missing.append("no 'pbn' metadata (not recorded by `pbn run --record`): the default config is used "
                       "for dt, bounds and the metrics window; no provenance")
    cfg = parse_config({}, name=bag.path.stem)
    from .provenance import config_yaml

    return cfg, config_yaml(cfg), md, False


# ------------------------------------------------------------------ messages -> log
def _present(bag) -> dict[str, int]:
    """Message count of every row key's topic that the bag holds (absent topics omitted)."""
    counts = bag.scan.counts()
    return {k: counts[t.name] for k, t in ROW_TOPICS.items() if counts.get(t.name, 0) > 0}


def collect_rows(bag, keys: list[str]) -> dict[int, dict]:
    """{stamp ns: {key: message}} of the bag's step topics (ROW_TOPICS), paired by header stamp."""
    rows: dict[int, dict] = {}
    for key in keys:
        for _, msg in decoded(bag, ROW_TOPICS[key]):
            rows.setdefault(msgs.stamp_to_ns(msg.header.stamp), {})[key] = msg
    return rows


def _rebase(rows: dict[int, dict]) -> tuple[dict[int, dict], int]:
    """Stamps relative to the first one if they are wall-clock times (a rig); sim time is kept."""
    t0 = min(rows) if rows else 0
    if t0 < WALL_STAMP_NS:
        return rows, 0
    return {ns - t0: d for ns, d in rows.items()}, t0


def bag_insertion_wall_time_s(bag, present: dict[str, int]) -> float:
    """The insertion's wall time (pbn.steplog.insertion_wall_time_s) from the publish times of
    /pbn/tracking_error, or of the first step topic the bag has if it lacks that one."""
    key = WALL_TIME_KEY if WALL_TIME_KEY in present else next(iter(present))
    return insertion_wall_time_s(m.publish_time for m in bag.raw(ROW_TOPICS[key].name))


def count_steps(cfg: RunConfig, t_last: float) -> int:
    """Plant steps of the run, as `pbn run` counts them: a finished run (last control step within
    one control period of sim.duration) counts sim.duration / dt; a stopped one up to t_last + dt."""
    dt = cfg.sim.dt
    finished = t_last >= cfg.sim.duration - dt * cfg.sim.control_every * 1.5
    if finished:
        return max(round(t_last / dt), round(cfg.sim.duration / dt))
    return round((t_last + dt) / dt)


def step_config(cfg: RunConfig, t: np.ndarray, missing: list[str]) -> RunConfig:
    """The default config with sim.dt = the median spacing (s) of the logged steps and the tracker
    at every step, so that rates and step counts use the bag's control period."""
    from pbn_interfaces_py.schema import build, to_dict

    from pbn_sim.config import SimConfig

    if len(t) < 2:
        return cfg
    dt = round(float(np.median(np.diff(t))), 9)
    try:
        sim = build(SimConfig, {**to_dict(cfg.sim), "dt": dt, "tracker_rate": 0.0}, "sim")
    except PbnError:
        return cfg
    missing.append(f"control period from the stamps: {dt:g} s (used for segment rates and step counts)")
    return replace(cfg, sim=sim)


# ------------------------------------------------------------------ reference path
def path_from_message(msg, name: str = "recorded /pbn/reference_path"):
    """A ReferencePath (for plotting) from a nav_msgs/Path: its poses (m -> mm) on a uniform arc
    length grid of their mean spacing; curvatures are not recorded and set to 0."""
    from pbn_hlc import ReferencePath

    poses = [msgs.read_pose(ps) for ps in msg.poses]
    if len(poses) < 2:
        return None
    p = np.array([q[0] for q in poses], dtype=float)
    R = np.array([q[1] for q in poses], dtype=float).reshape(-1, 3, 3)
    chord = float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))
    if chord <= 0:
        return None
    s = np.linspace(0.0, chord, len(p))
    z = np.zeros(len(p))
    return ReferencePath(s, p, R, z, z, chord, name)


def reference_path(cfg: RunConfig, bag, from_config: bool, missing: list[str]):
    """The run's reference path: rebuilt from the config if it came from the bag and still builds
    (a csv under base_dir may be absent here), else the recorded /pbn/reference_path, else None."""
    notes = []
    if from_config:
        try:
            return build_path(cfg)
        except PbnError as exc:
            notes.append(f"the config's path does not build here ({exc})")
    recorded = decoded(bag, tp.REFERENCE_PATH)
    if recorded:
        path = path_from_message(recorded[-1][1])
        if path is not None:
            if notes:
                missing.append(notes[0] + ": the recorded /pbn/reference_path is drawn instead")
            return path
    missing.append("; ".join(notes + [f"no {tp.REFERENCE_PATH.name}: the 3D figure has no reference path"]))
    return None


# ------------------------------------------------------------------ one bag
def _gaps(present: dict[str, int], missing: list[str]) -> None:
    """Notes on which metrics and figures the absent step topics remove."""
    name = {k: t.name for k, t in ROW_TOPICS.items()}
    if "true" not in present:
        if "meas" in present:
            missing.append(f"no ground truth ({name['true']}): the 3D tip path is the measured pose "
                           f"{name['meas']}; no disturbance f(omega) is drawn")
        else:
            missing.append(f"no tip pose ({name['true']} or {name['meas']}): no 3D tip path")
    if "err" not in present:
        missing.append(f"no {name['err']}: position and angle errors (metrics and errors.png) are absent")
    if "ref" not in present:
        missing.append(f"no {name['ref']}: reference commands, command errors and HLC saturation are absent")
    if "real" not in present:
        missing.append(f"no {name['real']}: realised commands and command errors are absent "
                       "(commands.png shows the references only)")
    if "joints" not in present:
        missing.append(f"no {name['joints']}: segment offsets, rates and bound violations are absent")


def step_gaps(cfg: RunConfig, rows: dict[int, dict], keys: tuple[str, ...], t: np.ndarray,
              sim_clock: bool) -> list[str]:
    """Notes on control steps the log leaves out: stamps up to the last logged step that lack some
    of the step topics `keys`, and (sim clock, config from the bag: one step every control period
    from t = 0) steps that no topic recorded. t: the log's times (s)."""
    from collections import Counter

    last = round(float(t[-1]) * 1e9)
    lacking: Counter[str] = Counter()
    partial = sorted(ns for ns, d in rows.items() if ns <= last and not set(keys) <= d.keys())
    for ns in partial:
        lacking.update(k for k in keys if k not in rows[ns])
    notes = []
    if partial:
        notes.append(f"{len(partial)} control step(s) up to t = {t[-1]:.3f} s lack some topics and are left out "
                     f"(first at t = {partial[0] * 1e-9:.3f} s; "
                     + ", ".join(f"{ROW_TOPICS[k].name} absent {n}x" for k, n in lacking.items()) + ")")
    if sim_clock:
        dt_c = cfg.sim.control_period
        expected = round(float(t[-1]) / dt_c) + 1
        unseen = expected - len(t) - len(partial)
        if unseen > 0:
            notes.append(f"{unseen} of {expected} control steps up to t = {t[-1]:.3f} s are on no step topic")
        if t[0] > 0.5 * dt_c:
            notes.append(f"the log starts at t = {t[0]:.3f} s, not 0: the 'initial' errors are those at t = {t[0]:.3f} s")
    return notes


def _mask(metrics: dict, present: dict[str, int]) -> dict:
    """Metrics that the absent topics make meaningless -> NaN / None (compute_metrics sees NaN columns)."""
    if "joints" not in present:
        metrics["segments"] = dict.fromkeys(metrics["segments"], float("nan"))
        metrics["bound_violations"] = None
    return metrics


def _step_topics(bag, path: Path) -> dict[str, int]:
    """The row keys of the step topics the bag holds (the measured pose only without ground truth)."""
    present = _present(bag)
    if "true" in present:
        present.pop("meas", None)  # the ground truth gives the tip path; the measured pose is not needed
    if not present:
        raise PbnError(f"{path}: none of the topics a report needs: "
                       + ", ".join(ROW_TOPICS[k].name for k in NEEDED)
                       + f" (the bag has: {', '.join(sorted(bag.topics)) or 'no topics'})")
    return present


def _step_log(bag, path: Path, cfg: RunConfig, present: dict[str, int], missing: list[str]):
    """(rows by stamp, log, True if the stamps were wall-clock times and are now relative)."""
    rows, t0 = _rebase(collect_rows(bag, list(present)))
    if t0:
        missing.append(f"wall-clock stamps: t is relative to the first step (stamp {t0 * 1e-9:.3f} s)")
    log = rows_to_log(cfg, rows, require=tuple(present), disturbance="true" in present)
    if len(log["t"]) == 0:
        raise PbnError(f"{path}: no control step has all of "
                       + ", ".join(ROW_TOPICS[k].name for k in present) + " with one stamp")
    return rows, log, bool(t0)


def load_run(path: Path) -> Run:
    """Open one bag and compute its log and metrics (raises BagError / PbnError)."""
    from pbn_record.reader import open_bag

    bag = open_bag(path)
    missing: list[str] = []
    if not bag.scan.complete:
        missing.append(f"the bag was not finalised ({bag.scan.stopped or 'no footer'}): read up to where it "
                       f"breaks; `pbn bag recover {path}` rewrites it with its index")
    cfg, cfg_yaml, prov, from_bag = bag_config(bag, missing)
    present = _step_topics(bag, path)
    _gaps(present, missing)
    rows, log, rebased = _step_log(bag, path, cfg, present, missing)
    if not from_bag:
        cfg = step_config(cfg, log["t"], missing)
    missing += step_gaps(cfg, rows, tuple(present), log["t"], sim_clock=not rebased and from_bag)
    result = RunResult(cfg, reference_path(cfg, bag, from_bag, missing), log,
                       bag_insertion_wall_time_s(bag, present), count_steps(cfg, float(log["t"][-1])),
                       estimator_status(bag))
    metrics = _mask(compute_metrics(result), present)
    metrics["bag"] = {"path": str(path), "missing": list(missing), "provenance": dict(prov)}
    return Run(Path(path), cfg, prov, cfg_yaml, result, metrics, missing)


def estimator_status(bag) -> dict | None:
    """The estimator's counters (ESTIMATOR_KEYS) from its last recorded /diagnostics, as `pbn run` reports them."""
    last = None
    for _, msg in decoded(bag, tp.DIAGNOSTICS):
        last = next((st for st in msg.status if st.name == NODE_NAMES["estimator"]), last)
    if last is None:
        return None
    values = {kv.key: number(kv.value) for kv in last.values}
    return {k: values[k] for k in ESTIMATOR_KEYS if k in values} or None


def labels(runs: list[Run]) -> list[str]:
    """Legend labels: config/LLC, or the bag stems if those clash."""
    lab = [r.label for r in runs]
    if len(set(lab)) == len(lab):
        return lab
    stems = [r.bag.stem for r in runs]
    return stems if len(set(stems)) == len(stems) else [str(r.bag) for r in runs]



# ------------------------------------------------------------------ a run without control steps
GATE_KNOBS = {"jump": "safety.max_jump_mm / safety.max_jump_rad", "workspace": "safety.workspace_min / workspace_max",
              "quaternion": "safety.quaternion_tol", "nan": "the tracker (it sends NaN or Inf)"}


def no_steps_reason(cfg: RunConfig, diagnostics: dict[str, dict]) -> str:
    """Why a graph run logged no control step, from the nodes' last /diagnostics: the pose gate's
    counts (the estimator's and the HLC's, per reason) and the knob each reason answers to, or
    the nodes' step counts if no pose was rejected."""
    from pbn_safety.gate import REASONS

    parts, knobs = [], []
    for role in ("estimator", "hlc"):
        d = diagnostics.get(NODE_NAMES.get(role, role)) or diagnostics.get(role) or {}
        counts = {r: d.get(f"rejected_{r}", 0) for r in REASONS}
        counts = dict(sorted(((r, n) for r, n in counts.items() if isinstance(n, (int, float)) and n > 0),
                             key=lambda rn: -rn[1]))
        if counts:
            parts.append(f"the {role}'s pose gate rejected " + ", ".join(f"{int(n)} ({r})" for r, n in counts.items())
                         + f" and took {d.get('steps', '?')} steps")
            knobs += [GATE_KNOBS[r] for r in counts if GATE_KNOBS[r] not in knobs]
    if parts:
        noise = cfg.sim.tracker_noise_mm
        hint = f"; the tracker's noise (sim.tracker_noise_mm = {noise:g} mm) may be why; " if noise > 0 else "; "
        return ("the run produced no control steps: " + "; ".join(parts) + hint
                + "check the tracker or widen the gate: " + ", ".join(knobs))
    steps = ", ".join(f"{r} {(diagnostics.get(NODE_NAMES.get(r, r)) or {}).get('steps', '?')}"
                      for r in ("estimator", "hlc", "llc", "allocator") if r not in cfg.absent_roles)
    return f"the run produced no control steps (steps per node: {steps}); see the nodes' log lines above"
