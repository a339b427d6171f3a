"""The `pbn report` page: one self-contained HTML file (no links, nothing fetched) with each run's
provenance, the metrics (a column per run, human labels with units), what is missing and why
(every n/a metric is listed with its reason), interactive figures (plotly, its library inlined:
zoom, hover, click a run in a legend to hide or show it) and the static figures (PNG data URIs;
the PNG and PDF files stay beside the page), and each run's config. Runs are pbn.analysis.Run.

Without plotly (the `report` extra: pip install 'pbn[report]') the page has the static figures
only, and says so.
"""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path

import numpy as np

from .metrics import flatten

PROVENANCE_KEYS = (("config_name", "config"), ("llc", "LLC"), ("clock_mode", "clock"),
                   ("git_revision", "git revision"), ("pbn_version", "pbn version"), ("created", "created"),
                   ("command_line", "command line"), ("ros_distro", "ROS"), ("python", "Python"))

STYLE = """body { font-family: sans-serif; margin: 2em; max-width: 1200px; }
table { border-collapse: collapse; margin-bottom: 1.5em; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: left; font-size: 0.9em; }
td { font-family: monospace; }
td.na { color: #a33; }
img { max-width: 100%; }
figure { margin: 1em 0; }
.plot { width: 100%; min-height: 420px; }
pre { background: #f6f6f6; padding: 1em; overflow-x: auto; }
#js-errors:empty { display: none; }
#js-errors { color: #a00; }"""

PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
{style}
</style>
<script>
window.pbnErrors = [];
window.addEventListener("error", function (ev) {{
  window.pbnErrors.push(String(ev.message));
  var el = document.getElementById("js-errors");
  if (el) {{ el.textContent += "JavaScript error: " + ev.message + "\\n"; }}
}});
</script>
{plotly}
</head><body>
<pre id="js-errors"></pre>
<h1>{title}</h1>
<h2>Provenance</h2>
<table><tr><th></th>{head}</tr>{provenance}</table>
<h2>Metrics</h2>
<p>{metrics_note}</p>
<table><tr><th>metric</th>{head}</tr>{metrics}</table>
{window}
<h2>Missing</h2>
{gaps}
<h2>Figures</h2>
{interactive}
<details><summary>Static figures (the PNG files; PDF beside this page)</summary>
{figures}
</details>
<h2>Configuration</h2>
{configs}
<script>
document.body.setAttribute("data-plots", String(document.querySelectorAll(".js-plotly-plot").length));
document.body.setAttribute("data-js-errors", String(window.pbnErrors.length));
</script>
</body></html>
"""

e = html.escape

# ------------------------------------------------------------------ metric labels
FIXED_LABELS = {
    "dt_s": "plant time step [s]",
    "segments.min_offset_mm": "segment offset, minimum [mm]",
    "segments.max_offset_mm": "segment offset, maximum [mm]",
    "segments.max_rate_mm_s": "segment rate, maximum |dS/dt| [mm/s]",
    "bound_violations": "bound violations (steps outside the offset bounds or over the rate bound)",
    "hlc_saturated_fraction": "HLC saturated [share of steps]",
    "allocator_limited_fraction": "allocator limited [share of steps]",
    "final_arc_length_mm": "virtual target s at the end [mm]",
    "steps": "plant steps",
    "sim_time_s": "simulated time [s]",
    "insertion_wall_time_s": "insertion wall time [s]",
    "real_time_factor": "real-time factor (simulated / wall time)",
    "estimator.updates": "estimator: pose updates",
    "estimator.rejected_gate": "estimator: poses rejected by its gate",
    "estimator.rejected_stale": "estimator: stale poses rejected",
    "estimator.predicted_only": "estimator: steps predicted only",
    "estimator.rejected_poses": "estimator: poses rejected by the pose gate",
    "estimator.nis_in_95": "estimator: NIS inside its 95 % band [share]",
    "estimator.position_error_mm.rms": "estimator: position error RMS, t ≥ {after} s [mm]",
    "estimator.position_error_mm.max": "estimator: position error max, t ≥ {after} s [mm]",
    "estimator.within_3_sigma": "estimator: error within 3 sigma [share of steps]",
    "stability_eq6.c_max": "eq. (6) stability: largest c",
    "stability_eq6.v0": "eq. (6) stability: V(0)",
    "stability_eq6.certifies_start": "eq. (6) stability: certifies the start",
}
STAT = {"initial": "initial", "final": "final", "rms": "RMS, t ≥ {after} s", "max": "maximum, t ≥ {after} s"}
GROUPS = {"position_error_mm": ("position error |r|", "mm"), "angle_error_rad": ("tangent angle error", "rad")}
COMMANDS = {"rms_vy": "RMS of v_y − v_y,ref", "rms_vz": "RMS of v_z − v_z,ref", "max_vy": "maximum |v_y − v_y,ref|",
            "max_vz": "maximum |v_z − v_z,ref|"}
SUFFIXES = (("_mm_s", "mm/s"), ("_rad_s", "rad/s"), ("_mm", "mm"), ("_rad", "rad"), ("_s", "s"))
SKIP_KEYS = ("config", "llc")  # in the provenance table


def metric_label(key: str, after: float = 20.0) -> str:
    """A human label with its unit for a flattened metrics key ("position_error_mm.rms" ->
    "position error |r|, RMS, t ≥ 20 s [mm]"); never the dotted key itself."""
    a = f"{after:g}"
    if key in FIXED_LABELS:
        return FIXED_LABELS[key].format(after=a)
    head, _, tail = key.partition(".")
    if head in GROUPS and tail in STAT:
        name, unit = GROUPS[head]
        return f"{name}, {STAT[tail].format(after=a)} [{unit}]"
    if head == "command_error" and tail in COMMANDS:
        return f"command error: {COMMANDS[tail]}, t ≥ {a} s [rad/s]"
    words = []
    unit = ""
    for part in key.split("."):
        for suf, u in SUFFIXES:
            if part.endswith(suf):
                part, unit = part[: -len(suf)], u
                break
        words.append(part.replace("_", " "))
    return ": ".join(w for w in words if w) + (f" [{unit}]" if unit else "")


# ------------------------------------------------------------------ why a metric is n/a
def _na(v) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def na_reason(run, key: str) -> str:
    """Why the metric `key` of `run` (pbn.analysis.Run) is n/a, from what its log lacks."""
    log, cfg = run.result.log, run.config
    t = log["t"]
    t_end = float(t[-1]) if len(t) else 0.0
    after = cfg.sim.metrics_after

    def none(col):
        return col not in log or not np.any(np.isfinite(log[col]))

    windowed = key.endswith((".rms", ".max")) or key.startswith("command_error.")
    if windowed and t_end < after:
        return f"the run ends at t = {t_end:.3g} s, before the metrics window starts (t ≥ {after:g} s)"
    if key.startswith("command_error."):
        return ("no realised commands (/pbn/realised_command)" if none("vy") else
                "no reference commands (/pbn/command_ref)")
    if key.startswith(("position_error_mm", "angle_error_rad")):
        return "no tracking error (/pbn/tracking_error, or the true tip and /pbn/virtual_target)"
    if key.startswith("segments.") or key == "bound_violations":
        return "no segment offsets (/joint_states)"
    if key == "hlc_saturated_fraction":
        return "no reference commands (/pbn/command_ref)"
    if key == "allocator_limited_fraction":
        return ("no allocator requests and targets (/pbn/projected_offset_cmd, /pbn/segment_targets)"
                if none("alloc_limited") else "not known at some steps")
    if key == "final_arc_length_mm":
        return "no virtual target s (/pbn/virtual_target on the reference path)"
    if key in ("real_time_factor", "insertion_wall_time_s"):
        return "no wall time (fewer than two /pbn/tracking_error messages)"
    if key.startswith("estimator."):
        return "no estimate against a ground truth (/pbn/tip_state and /pbn/tip_pose_true)"
    return "not computable from what the bag recorded (see the notes above)"


# ------------------------------------------------------------------ tables
def _cell(v) -> str:
    if _na(v):
        return "n/a"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _command_line(v: str) -> str:
    try:
        return " ".join(json.loads(v))
    except (ValueError, TypeError):
        return v


def _provenance_row(r, key: str) -> str:
    if key == "llc":
        return r.config.llc.mode
    if key == "config_name":
        return r.config.name
    v = r.provenance.get(key, "")
    return _command_line(v) if key == "command_line" and v else (v or "—")


def _row(title: str, cells, key: str = "", na: tuple = ()) -> str:
    attr = f' data-key="{e(key)}"' if key else ""
    return (f"<tr{attr}><th>{e(title)}</th>"
            + "".join(f'<td class="na">{e(c)}</td>' if i in na else f"<td>{e(c)}</td>" for i, c in enumerate(cells))
            + "</tr>")


def _provenance(runs: list) -> str:
    rows = [_row(title, [_provenance_row(r, k) for r in runs]) for k, title in PROVENANCE_KEYS]
    return "".join(rows) + _row("bag", [str(r.bag) for r in runs])


def _flat(r) -> dict:
    return {k: v for k, v in flatten(r.metrics, skip=("bag", "graph")).items() if k not in SKIP_KEYS}


def _metrics(runs: list) -> str:
    flat = [_flat(r) for r in runs]
    keys = dict.fromkeys(k for f in flat for k in f)
    after = runs[0].config.sim.metrics_after
    out = []
    for k in keys:
        cells = [_cell(f.get(k)) for f in flat]
        out.append(_row(metric_label(k, after), cells, k, tuple(i for i, c in enumerate(cells) if c == "n/a")))
    return "".join(out)


def _window(runs: list) -> str:
    """Several runs: their RMS errors over the common window, said to be so when they differ in duration."""
    if len(runs) < 2:
        return ""
    from .plots import common_window, durations_differ, window_rms

    results = [r.result for r in runs]
    t0, t1 = common_window(results)
    rms = [window_rms(res, t0, t1) for res in results]
    ends = ", ".join(f"{float(res.log['t'][-1]):.4g} s" for res in results)
    why = (f"The runs end at different times ({ends}): the RMS errors of the table above are over each run's own "
           f"window; these are over the window all runs share, t = {t0:.4g} … {t1:.4g} s."
           if durations_differ(results) else f"The runs' RMS errors over t = {t0:.4g} … {t1:.4g} s.")
    rows = _row(f"position error |r|, RMS, t = {t0:.4g} … {t1:.4g} s [mm]",
                [_cell(x["position_error_mm"]) for x in rms])
    rows += _row(f"tangent angle error, RMS, t = {t0:.4g} … {t1:.4g} s [rad]", [_cell(x["angle_error_rad"]) for x in rms])
    head = "".join(f"<th>{e(r.label)}</th>" for r in runs)
    return f'<h3>Over a common window</h3><p>{e(why)}</p><table class="window"><tr><th>metric</th>{head}</tr>{rows}</table>'


def na_metrics(run) -> list[str]:
    """'<label>: n/a (<why>)' for every metric of `run` (pbn.analysis.Run) that is n/a."""
    after = run.config.sim.metrics_after
    return [f"{metric_label(k, after)}: n/a ({na_reason(run, k)})" for k, v in _flat(run).items() if _na(v)]


def _gaps(runs: list, labels: list[str]) -> str:
    def one(r) -> str:
        na = na_metrics(r)
        if not r.missing and not na:
            return "<p>nothing missing: every metric and figure is from the recorded data</p>"
        return "<ul>" + "".join(f"<li>{e(n)}</li>" for n in r.missing + na) + "</ul>"

    return "".join(f"<h3>{e(lab)}</h3>" + one(r) for r, lab in zip(runs, labels))


def _figures(figures: list[Path]) -> str:
    return "".join(f'<figure><img alt="{e(f.stem)}" src="data:image/png;base64,'
                   f'{base64.b64encode(f.read_bytes()).decode()}"><figcaption>{e(f.name)} (also {e(f.stem)}.pdf)'
                   "</figcaption></figure>" for f in figures if f.suffix == ".png")


def _configs(runs: list, labels: list[str]) -> str:
    return "".join(f"<details><summary>config of {e(lab)}</summary><pre>{e(r.config_yaml)}</pre></details>"
                   for r, lab in zip(runs, labels))


# ------------------------------------------------------------------ interactive figures
def _interactive(runs: list, labels: list[str]) -> tuple[str, str]:
    """(the plotly library as an inline script, the figures' divs); without plotly a note."""
    try:
        import plotly
        from plotly.offline import get_plotlyjs
    except ImportError:
        return "", ("<p>Interactive figures need plotly, which is not installed (pip install 'pbn[report]'); "
                    "the static figures follow.</p>")
    from . import report_plotly

    del plotly
    figs = report_plotly.figures(runs, labels)
    divs = "".join(f"<h3>{e(title)}</h3>{report_plotly.to_div(fig, i)}" for i, (title, fig) in enumerate(figs))
    note = ("<p>Zoom by dragging, double-click to reset; hover for values with units; click a run in a legend to "
            "hide or show all its curves. Shaded: where the HLC saturated and where the allocator limited.</p>")
    return f"<script>{get_plotlyjs()}</script>", note + divs


def write_html(runs: list, labels: list[str], figures: list[Path], dest: Path) -> Path:
    """One self-contained page: provenance, metrics (a column per run), the common window of
    several runs, what is missing (and why each n/a metric is), interactive and static figures
    (data URIs) and each run's config YAML."""
    after = runs[0].config.sim.metrics_after
    lib, interactive = _interactive(runs, labels)
    note = (f"RMS and maximum over t ≥ {after:g} s (the config's metrics window); errors are the true tip's "
            "against the virtual target {P}(s) when the bag has both, else the HLC's own (/pbn/tracking_error, of "
            "the pose it was given); the insertion wall time is from the first to the last control step's "
            "/pbn/tracking_error, by their publish times.")
    dest.write_text(PAGE.format(
        title=e("pbn report: " + ", ".join(labels)), style=STYLE, plotly=lib,
        head="".join(f"<th>{e(lab)}</th>" for lab in labels), provenance=_provenance(runs), metrics_note=e(note),
        metrics=_metrics(runs), window=_window(runs), gaps=_gaps(runs, labels), interactive=interactive,
        figures=_figures(figures), configs=_configs(runs, labels)))
    return dest
