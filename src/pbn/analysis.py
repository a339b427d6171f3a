"""Bags analysed: one bag -> its config, provenance, log (pbn.loop.COLUMNS + pos_err/ang_err, and
the HLC's published error components hlc_xe ... hlc_psi_e), RunResult and metrics, and every gap
(`Run.missing`).

The log's `s` (the virtual target's arc length) is the arc length of the recorded
/pbn/virtual_target pose on the reference path (`target_arc_length`), and `alloc_limited` is
whether the allocator realised the projected offsets it was asked for (/pbn/projected_offset_cmd
against B S of /pbn/segment_targets, `pbn_allocator.is_limited`), so the bag's
final_arc_length_mm and allocator_limited_fraction are those the in-process loop reports.
`error_components(result)` gives (x_e, y_e, z_e, phi_e, theta_e, psi_e) of a log, computed by the
HLC's own error function (pbn_hlc.PathFollowingHLC.errors).

A bag written by `pbn run --record` carries the run's resolved config (metadata record `pbn`);
its messages are paired by stamp exactly as the live monitor pairs them (pbn.steplog.rows_to_log),
so the metrics equal those `pbn run` printed. Any other bag the recorder wrote (a rig: no ground
truth, no realised commands, maybe no `pbn` metadata) gives what its topics allow, and every gap
is listed as a "missing" note. Units as in pbn.metrics: mm, rad, rad/s, s.
"""

from __future__ import annotations

import math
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
ERROR_KEYS = ("xe", "ye", "ze", "phi_e", "theta_e", "psi_e")  # the HLC's error components (mm, mm, mm, rad x 3)
HLC_ERROR_COLUMNS = tuple(f"hlc_{k}" for k in ERROR_KEYS)  # as published on /pbn/tracking_error
ARC_LENGTH_TOL_MM = 1e-6  # a virtual target farther than this from the path: not on it (s is NaN)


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
    return cfg, config_text(cfg), md, False


def config_text(cfg: RunConfig) -> str:
    """The resolved config as YAML, as pbn.provenance.config_yaml writes it (not imported: it
    imports the package for its version, and the package exports pbn.load)."""
    import yaml

    from pbn_interfaces_py.schema import to_dict

    return yaml.safe_dump(to_dict(cfg), sort_keys=False)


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
    """(rows by stamp, log, the first stamp ns if the stamps were wall-clock times and are now
    relative to it, else 0)."""
    rows, t0 = _rebase(collect_rows(bag, list(present)))
    if t0:
        missing.append(f"wall-clock stamps: t is relative to the first step (stamp {t0 * 1e-9:.3f} s)")
    log = rows_to_log(cfg, rows, require=tuple(present), disturbance="true" in present)
    if len(log["t"]) == 0:
        raise PbnError(f"{path}: no control step has all of "
                       + ", ".join(ROW_TOPICS[k].name for k in present) + " with one stamp")
    return rows, log, t0


# ------------------------------------------------------------------ what rows_to_log leaves NaN
def target_arc_length(path, points, orientations=None) -> np.ndarray:
    """The arc length s (mm) of each point of `points` (N x 3, mm) on `path`: the virtual target
    {P}(s) the HLC published is path.lookup(s), so s is found back by Gauss-Newton on the path's
    own interpolation, from the previous point's s (the target moves little between steps), else
    from the nearest tabulated points (with the x axes of `orientations`, N x 9 row-major, to tell
    apart parts of the path that pass close to each other). NaN where no s within [s_min, s_max]
    puts the path within ARC_LENGTH_TOL_MM of the point."""
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    R = None if orientations is None else np.asarray(orientations, dtype=float).reshape(-1, 9)
    out = np.full(len(pts), np.nan)
    lo, hi = path.s_min, path.s_max
    tree = None

    def solve(p, r, s: float) -> tuple[float, float]:
        for _ in range(10):
            q, Rq, _, _ = path.lookup(s)
            step = (p[0] - q[0]) * Rq[0] + (p[1] - q[1]) * Rq[3] + (p[2] - q[2]) * Rq[6]
            s = min(max(s + step, lo), hi)
            if abs(step) < 1e-10:
                break
        q, Rq, _, _ = path.lookup(s)
        d = math.dist(p, q)
        if r is not None and np.isfinite(r[0]):  # the tangents must agree too (a path that passes close by)
            d += abs(1.0 - (r[0] * Rq[0] + r[3] * Rq[3] + r[6] * Rq[6]))
        return d, s

    prev = math.nan
    for j, p in enumerate(pts):
        if not np.all(np.isfinite(p)):
            continue
        r = None if R is None else R[j]
        d, s = solve(p, r, prev) if math.isfinite(prev) else (math.inf, math.nan)
        if d > ARC_LENGTH_TOL_MM:
            tree = tree or cKDTree(path.p)
            _, idx = tree.query(p, k=min(8, len(path.s)))
            for i in np.atleast_1d(idx):
                d_i, s_i = solve(p, r, float(path.s[i]))
                if d_i < d:
                    d, s = d_i, s_i
                if d <= ARC_LENGTH_TOL_MM:
                    break
        if d <= ARC_LENGTH_TOL_MM:
            out[j] = prev = s
    return out


def error_components(result) -> dict[str, np.ndarray]:
    """(x_e, y_e, z_e mm, phi_e, theta_e, psi_e rad) of every log row, keyed by ERROR_KEYS: the tip
    pose of the log (x..psi: the true tip in simulation and in a simulated graph's bag) in
    {P}(s), s the virtual target, by the HLC's own error function (PathFollowingHLC.errors, as
    the HLC computes them). Where the log has no s or no tip pose, the errors the HLC published
    (hlc_xe ..., of the pose it was given) if the log has them; else NaN."""
    from pbn_hlc import PathFollowingHLC
    from pbn_hlc.hlc import TipPose
    from pbn_interfaces_py.rotations import rotation

    log, cfg = result.log, result.config
    n = len(log["t"])
    out = {k: np.full(n, np.nan) for k in ERROR_KEYS}
    s = log.get("s", np.full(n, np.nan))
    pose = np.stack([log[c] for c in ("x", "y", "z", "phi", "theta", "psi")], axis=1)
    mine = np.isfinite(s) & np.all(np.isfinite(pose), axis=1) if result.path is not None else np.zeros(n, bool)
    if mine.any():
        hlc = PathFollowingHLC(cfg.hlc, result.path, cfg.needle.v1, cfg.needle.kmax)
        for i in np.flatnonzero(mine):
            hlc.s = float(s[i])
            x, y, z, ph, th, ps = pose[i]
            e = hlc.errors(TipPose((x, y, z), rotation(ph, th, ps)))
            for k, v in zip(ERROR_KEYS, e):
                out[k][i] = v
    if all(c in log for c in HLC_ERROR_COLUMNS):
        rest = ~mine
        for k, c in zip(ERROR_KEYS, HLC_ERROR_COLUMNS):
            out[k][rest] = log[c][rest]
    return out


def error_source(result) -> str:
    """What error_components(result) measured: the tip pose of the log against {P}(s), or the
    HLC's published errors, or nothing."""
    log = result.log
    if result.path is not None and np.isfinite(log.get("s", np.array([np.nan]))).any() and np.isfinite(log["x"]).any():
        return "the logged tip pose (x..psi) in {P}(s), by the HLC's error function"
    if any(np.isfinite(log.get(c, np.array([np.nan]))).any() for c in HLC_ERROR_COLUMNS):
        return "the HLC's own errors (/pbn/tracking_error: of the pose it was given)"
    return "none (no virtual target s and no /pbn/tracking_error)"


def segment_rates(result) -> dict[str, np.ndarray]:
    """dS_i/dt (mm/s, signed) at each logged step, over the time since the previous one (at least
    one control period), as pbn.metrics counts rate violations; NaN at the first step. Keys
    S1_rate .. S4_rate."""
    log, sim = result.log, result.config.sim
    t = np.asarray(log["t"], dtype=float)
    gaps = np.maximum(np.diff(t), sim.dt * sim.control_every) if len(t) > 1 else np.zeros(0)
    out = {}
    for i in range(1, 5):
        S = np.asarray(log[f"S{i}"], dtype=float)
        out[f"S{i}_rate"] = np.concatenate([[np.nan], np.diff(S) / gaps]) if len(S) else S
    return out


def _stamped(bag, topic: tp.Topic, t0: int) -> dict[int, object]:
    """{header stamp ns - t0: message} of a topic of the bag ({} if absent)."""
    return {msgs.stamp_to_ns(m.header.stamp) - t0: m for _, m in decoded(bag, topic)}


def complete_log(bag, cfg: RunConfig, path, rows: dict[int, dict], log: dict[str, np.ndarray], t0: int,
                 missing: list[str]) -> None:
    """Fill what rows_to_log leaves NaN, in place: s (from /pbn/virtual_target on `path`),
    alloc_limited (from /pbn/projected_offset_cmd and /pbn/segment_targets), and add the HLC's
    published error components hlc_xe ... hlc_psi_e (from /pbn/tracking_error); a note in
    `missing` for each that the bag cannot give."""
    from pbn_allocator import is_limited
    from pbn_interfaces_py.needle import project
    from pbn_interfaces_py.rotations import euler_zyx

    ns = [round(float(t) * 1e9) for t in log["t"]]
    n = len(ns)
    vt = [rows.get(k, {}).get("vt") for k in ns]
    if path is None or not any(m is not None for m in vt):
        why = "no reference path" if path is None else f"no {tp.VIRTUAL_TARGET.name}"
        missing.append(f"{why}: the virtual target s (final_arc_length_mm) and the error components of the tip "
                       "pose are absent")
    else:
        pts = np.full((n, 3), np.nan)
        Rs = np.full((n, 9), np.nan)
        for i, m in enumerate(vt):
            if m is not None:
                p, R = msgs.read_pose(m)
                pts[i], Rs[i] = p, R
        log["s"] = target_arc_length(path, pts, Rs)
        off = int(np.sum(np.isfinite(pts[:, 0]) & ~np.isfinite(log["s"])))
        if off:
            missing.append(f"{off} recorded virtual target(s) are not on the reference path (farther than "
                           f"{ARC_LENGTH_TOL_MM:g} mm): their s is NaN (another path than the run's?)")
    err = [rows.get(k, {}).get("err") for k in ns]
    cols = {c: np.full(n, np.nan) for c in HLC_ERROR_COLUMNS}
    for i, m in enumerate(err):
        if m is not None:
            r, Re = msgs.read_pose(m)
            for c, v in zip(HLC_ERROR_COLUMNS, (*r, *euler_zyx(Re))):
                cols[c][i] = v
    log.update(cols)
    cmd, targets = _stamped(bag, tp.OFFSET_CMD, t0), _stamped(bag, tp.SEGMENT_TARGETS, t0)
    if not cmd or not targets:
        absent = [t.name for t, d in ((tp.OFFSET_CMD, cmd), (tp.SEGMENT_TARGETS, targets)) if not d]
        missing.append(f"no {' or '.join(absent)}: where the allocator limited (allocator_limited_fraction) is "
                       "absent")
        return
    lim = np.full(n, np.nan)
    off = cfg.needle.offset_ref
    for i, k in enumerate(ns):
        c, s_t = cmd.get(k), targets.get(k)
        if c is not None and s_t is not None:
            S = msgs.joint_positions_mm(s_t)
            lim[i] = float(is_limited((c.vector.y * off, c.vector.z * off), project(S, 1.0)))
    log["alloc_limited"] = lim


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
    rows, log, t0 = _step_log(bag, path, cfg, present, missing)
    if not from_bag:
        cfg = step_config(cfg, log["t"], missing)
    missing += step_gaps(cfg, rows, tuple(present), log["t"], sim_clock=not t0 and from_bag)
    ref = reference_path(cfg, bag, from_bag, missing)
    complete_log(bag, cfg, ref, rows, log, t0, missing)
    result = RunResult(cfg, ref, log, bag_insertion_wall_time_s(bag, present), count_steps(cfg, float(log["t"][-1])),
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
