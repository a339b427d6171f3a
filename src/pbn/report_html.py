"""The `pbn report` page: one self-contained HTML file (figures as data URIs, no scripts, no
links) with each run's provenance, the metrics (a column per run), what is missing, the figures
and each run's config. Runs are pbn.analysis.Run (bags analysed)."""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path

from .metrics import flatten

PROVENANCE_KEYS = (("config_name", "config"), ("llc", "LLC"), ("clock_mode", "clock"),
                   ("git_revision", "git revision"), ("pbn_version", "pbn version"), ("created", "created"),
                   ("command_line", "command line"), ("ros_distro", "ROS"), ("python", "Python"))

STYLE = """body { font-family: sans-serif; margin: 2em; max-width: 1100px; }
table { border-collapse: collapse; margin-bottom: 1.5em; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: left; font-size: 0.9em; }
td { font-family: monospace; }
img { max-width: 100%; }
figure { margin: 1em 0; }
pre { background: #f6f6f6; padding: 1em; overflow-x: auto; }"""

PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
{style}
</style></head><body>
<h1>{title}</h1>
<h2>Provenance</h2>
<table><tr><th></th>{head}</tr>{provenance}</table>
<h2>Metrics</h2>
<p>Units: mm, rad, rad/s, s. RMS and max over t &ge; sim.metrics_after; errors are the HLC's
(/pbn/tracking_error, from the measured pose); insertion_wall_time_s is the insertion's wall
time: from the first to the last control step's /pbn/tracking_error, by their publish times.</p>
<table><tr><th>metric</th>{head}</tr>{metrics}</table>
<h2>Missing</h2>
{gaps}
<h2>Figures</h2>
{figures}
<h2>Configuration</h2>
{configs}
</body></html>
"""

e = html.escape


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


def _provenance_row(r, key: str) -> str:
    if key == "llc":
        return r.config.llc.mode
    if key == "config_name":
        return r.config.name
    v = r.provenance.get(key, "")
    return _command_line(v) if key == "command_line" and v else (v or "—")


def _row(title: str, cells) -> str:
    return f"<tr><th>{e(title)}</th>" + "".join(f"<td>{e(c)}</td>" for c in cells) + "</tr>"


def _provenance(runs: list) -> str:
    rows = [_row(title, [_provenance_row(r, k) for r in runs]) for k, title in PROVENANCE_KEYS]
    return "".join(rows) + _row("bag", [str(r.bag) for r in runs])


def _metrics(runs: list) -> str:
    flat = [flatten(r.metrics, skip=("bag",)) for r in runs]
    keys = dict.fromkeys(k for f in flat for k in f)
    return "".join(_row(k, [_cell(f.get(k)) for f in flat]) for k in keys)


def _gaps(runs: list, labels: list[str]) -> str:
    def one(r) -> str:
        if not r.missing:
            return "<p>nothing missing: every metric and figure is from the recorded data</p>"
        return "<ul>" + "".join(f"<li>{e(n)}</li>" for n in r.missing) + "</ul>"

    return "".join(f"<h3>{e(lab)}</h3>" + one(r) for r, lab in zip(runs, labels))


def _figures(figures: list[Path]) -> str:
    return "".join(f'<figure><img alt="{e(f.stem)}" src="data:image/png;base64,'
                   f'{base64.b64encode(f.read_bytes()).decode()}"><figcaption>{e(f.name)}</figcaption></figure>'
                   for f in figures)


def _configs(runs: list, labels: list[str]) -> str:
    return "".join(f"<details><summary>config of {e(lab)}</summary><pre>{e(r.config_yaml)}</pre></details>"
                   for r, lab in zip(runs, labels))


def write_html(runs: list, labels: list[str], figures: list[Path], dest: Path) -> Path:
    """One self-contained page: provenance, metrics (a column per run), gaps, figures (data URIs)
    and each run's config YAML."""
    dest.write_text(PAGE.format(
        title=e("pbn report: " + ", ".join(labels)), style=STYLE, head="".join(f"<th>{e(lab)}</th>" for lab in labels),
        provenance=_provenance(runs), metrics=_metrics(runs), gaps=_gaps(runs, labels), figures=_figures(figures),
        configs=_configs(runs, labels)))
    return dest
