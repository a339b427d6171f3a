"""`pbn report`: metrics, the paper's figures and one self-contained HTML page from recorded bags.

A bag written by `pbn run --record` carries the run's resolved config (metadata record `pbn`);
its messages are paired by stamp exactly as the live monitor pairs them (pbn.monitor.rows_to_log),
so the report's metrics equal those `pbn run` printed. Any other bag the recorder wrote (a rig:
no ground truth, no realised commands, maybe no `pbn` metadata) gives what its topics allow, and
every gap is listed as a "missing" note (printed, in metrics.json and on the HTML page).

Output in `out/`: metrics.json (one run: the compute_metrics dict plus "bag"; several: {"runs":
[...]}), path_3d.png, errors.png, commands.png, segments.png (several runs: overlaid) and
report.html (figures embedded as data URIs). Units as in pbn.metrics: mm, rad, rad/s, s.
"""

from __future__ import annotations

import base64
import html
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from pbn_interfaces_py import topics as tp
from pbn_ros import msgs
from pbn_interfaces_py.errors import PbnError

from .config import RunConfig, build_path, parse_config
from .loop import RunResult
from .metrics import compute_metrics, flatten, format_table
from .monitor import ROW_TOPICS, rows_to_log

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


@dataclass
class ReportResult:
    """What `report` wrote: per-bag metrics (as in metrics.json), figures, the page, the gaps."""

    metrics: list[dict]
    figures: list[Path]
    html: Path | None
    missing: list[list[str]]
    metrics_json: Path
    runs: list[Run] = field(default_factory=list)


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
        for _, msg in bag.decoded(ROW_TOPICS[key].name):
            rows.setdefault(msgs.stamp_to_ns(msg.header.stamp), {})[key] = msg
    return rows


def _rebase(rows: dict[int, dict]) -> tuple[dict[int, dict], int]:
    """Stamps relative to the first one if they are wall-clock times (a rig); sim time is kept."""
    t0 = min(rows) if rows else 0
    if t0 < WALL_STAMP_NS:
        return rows, 0
    return {ns - t0: d for ns, d in rows.items()}, t0


def insertion_wall_s(bag, topic: str) -> float:
    """Wall time (s) between the first and last message of `topic`, from their publish (source)
    times: the insertion's duration, not `pbn run`'s total with start-up."""
    pub = [m.publish_time for m in bag.raw(topic)]
    return (max(pub) - min(pub)) * 1e-9 if len(pub) > 1 else float("nan")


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
    recorded = bag.decoded(tp.REFERENCE_PATH.name)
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


def load_run(path: Path) -> Run:
    """Open one bag and compute its log and metrics (raises BagError / PbnError)."""
    from pbn_record.reader import open_bag

    bag = open_bag(path)
    missing: list[str] = []
    if not bag.scan.complete:
        missing.append(f"the bag was not finalised ({bag.scan.stopped or 'no footer'}): read up to where it "
                       f"breaks; `pbn bag recover {path}` rewrites it with its index")
    cfg, cfg_yaml, prov, from_bag = bag_config(bag, missing)
    present = _present(bag)
    if "true" in present:
        present.pop("meas", None)  # the ground truth gives the tip path; the measured pose is not needed
    if not present:
        raise PbnError(f"{path}: none of the topics a report needs: "
                       + ", ".join(ROW_TOPICS[k].name for k in NEEDED)
                       + f" (the bag has: {', '.join(sorted(bag.topics)) or 'no topics'})")
    _gaps(present, missing)
    rows, t0 = _rebase(collect_rows(bag, list(present)))
    if t0:
        missing.append(f"wall-clock stamps: t is relative to the first step (stamp {t0 * 1e-9:.3f} s)")
    log = rows_to_log(cfg, rows, require=tuple(present), disturbance="true" in present)
    if not from_bag:
        cfg = step_config(cfg, log["t"], missing)
    if len(log["t"]) == 0:
        raise PbnError(f"{path}: no control step has all of "
                       + ", ".join(ROW_TOPICS[k].name for k in present) + " with one stamp")
    missing += step_gaps(cfg, rows, tuple(present), log["t"], sim_clock=not t0 and from_bag)
    result = RunResult(cfg, reference_path(cfg, bag, from_bag, missing), log,
                       insertion_wall_s(bag, ROW_TOPICS[next(iter(present))].name),
                       count_steps(cfg, float(log["t"][-1])))
    metrics = _mask(compute_metrics(result), present)
    metrics["bag"] = {"path": str(path), "missing": list(missing), "provenance": dict(prov)}
    return Run(Path(path), cfg, prov, cfg_yaml, result, metrics, missing)


# ------------------------------------------------------------------ the report
def labels(runs: list[Run]) -> list[str]:
    """Legend labels: config/LLC, or the bag stems if those clash."""
    lab = [r.label for r in runs]
    if len(set(lab)) == len(lab):
        return lab
    stems = [r.bag.stem for r in runs]
    return stems if len(set(stems)) == len(stems) else [str(r.bag) for r in runs]


def report(bags: list[Path], out: Path, html: bool = True) -> ReportResult:
    """Analyse `bags` and write metrics.json, the four figures (overlaid for 2+ bags) and, with
    `html`, report.html into `out`; prints the metrics table and each bag's gaps."""
    if not bags:
        raise PbnError("pbn report needs at least one bag")
    runs = [load_run(Path(b)) for b in bags]
    out.mkdir(parents=True, exist_ok=True)
    metrics = [r.metrics for r in runs]
    mj = out / "metrics.json"
    mj.write_text(json.dumps(metrics[0] if len(runs) == 1 else {"runs": metrics}, indent=2) + "\n")
    from .plots import write_figures, write_overlay_figures

    lab = labels(runs)
    if len(runs) == 1:
        figures = write_figures(runs[0].result, out)
    else:
        figures = write_overlay_figures([r.result for r in runs], lab, out)
    page = write_html(runs, lab, figures, out / "report.html") if html else None
    print(format_table(metrics if len(runs) > 1 else metrics[0]))
    for r, name in zip(runs, lab):
        print(f"[pbn] {name} ({r.bag}): " + ("complete" if not r.missing else "missing:"))
        for note in r.missing:
            print(f"        - {note}")
    print(f"[pbn] wrote {mj}" + (f", {page}" if page else "") + f" and {len(figures)} figures in {out}")
    return ReportResult(metrics, figures, page, [r.missing for r in runs], mj, runs)


# ------------------------------------------------------------------ HTML
PROVENANCE_KEYS = (("config_name", "config"), ("llc", "LLC"), ("clock_mode", "clock"),
                   ("git_revision", "git revision"), ("pbn_version", "pbn version"), ("created", "created"),
                   ("command_line", "command line"), ("ros_distro", "ROS"), ("python", "Python"))


def _cell(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _command_line(v: str) -> str:
    try:
        return " ".join(json.loads(v))
    except (ValueError, TypeError):
        return v


def _provenance_row(r: Run, key: str) -> str:
    if key == "llc":
        return r.config.llc.mode
    if key == "config_name":
        return r.config.name
    v = r.provenance.get(key, "")
    return _command_line(v) if key == "command_line" and v else (v or "—")


def write_html(runs: list[Run], labels_: list[str], figures: list[Path], dest: Path) -> Path:
    """One self-contained page: provenance, metrics (a column per run), gaps, figures (data URIs)
    and each run's config YAML."""
    e = html.escape
    head = "".join(f"<th>{e(lab)}</th>" for lab in labels_)
    prov = "".join(f"<tr><th>{e(title)}</th>" + "".join(f"<td>{e(_provenance_row(r, k))}</td>" for r in runs)
                   + "</tr>" for k, title in PROVENANCE_KEYS)
    prov += "<tr><th>bag</th>" + "".join(f"<td>{e(str(r.bag))}</td>" for r in runs) + "</tr>"
    flat = [flatten(r.metrics, skip=("bag",)) for r in runs]
    keys = list(dict.fromkeys(k for f in flat for k in f))
    table = "".join(f"<tr><th>{e(k)}</th>" + "".join(f"<td>{e(_cell(f.get(k)))}</td>" for f in flat) + "</tr>"
                    for k in keys)
    gaps = "".join(f"<h3>{e(lab)}</h3>" + (
        "<ul>" + "".join(f"<li>{e(n)}</li>" for n in r.missing) + "</ul>" if r.missing
        else "<p>nothing missing: every metric and figure is from the recorded data</p>")
        for r, lab in zip(runs, labels_))
    figs = "".join(f'<figure><img alt="{e(f.stem)}" src="data:image/png;base64,'
                   f'{base64.b64encode(f.read_bytes()).decode()}"><figcaption>{e(f.name)}</figcaption></figure>'
                   for f in figures)
    cfgs = "".join(f"<details><summary>config of {e(lab)}</summary><pre>{e(r.config_yaml)}</pre></details>"
                   for r, lab in zip(runs, labels_))
    title = "pbn report: " + ", ".join(labels_)
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{e(title)}</title>
<style>
body {{ font-family: sans-serif; margin: 2em; max-width: 1100px; }}
table {{ border-collapse: collapse; margin-bottom: 1.5em; }}
th, td {{ border: 1px solid #ccc; padding: 3px 8px; text-align: left; font-size: 0.9em; }}
td {{ font-family: monospace; }}
img {{ max-width: 100%; }}
figure {{ margin: 1em 0; }}
pre {{ background: #f6f6f6; padding: 1em; overflow-x: auto; }}
</style></head><body>
<h1>{e(title)}</h1>
<h2>Provenance</h2>
<table><tr><th></th>{head}</tr>{prov}</table>
<h2>Metrics</h2>
<p>Units: mm, rad, rad/s, s. RMS and max over t &ge; sim.metrics_after; errors are the HLC's
(/pbn/tracking_error, from the measured pose); wall_time_s is the insertion's wall time from
the messages' publish times.</p>
<table><tr><th>metric</th>{head}</tr>{table}</table>
<h2>Missing</h2>
{gaps}
<h2>Figures</h2>
{figs}
<h2>Configuration</h2>
{cfgs}
</body></html>
"""
    dest.write_text(page)
    return dest


__all__ = ["ReportResult", "Run", "count_steps", "load_run", "path_from_message", "report", "write_html"]
