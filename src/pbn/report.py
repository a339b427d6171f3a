"""`pbn report`: metrics, the paper's figures and one self-contained HTML page from recorded bags.

Each bag is analysed by pbn.analysis (its config, log, metrics and gaps); the folder is written
by pbn.outputs as for `pbn simulate` and `pbn run`; the page is pbn.report_html.

Output in `out/`: metrics.json (one run: the compute_metrics dict plus "bag"; several: {"runs":
[...]}), one run's log.npz (pbn.load), the figures of pbn.plots as PNG and PDF (several runs:
overlaid) and report.html (interactive figures with plotly when installed, the PNGs embedded as
data URIs). Units as in pbn.metrics: mm, rad, rad/s, s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from pbn_interfaces_py.errors import PbnError

from .analysis import WALL_STAMP_NS, Run, bag_config, count_steps, labels, load_run, path_from_message
from .outputs import show, write_outputs
from .report_html import write_html


@dataclass
class ReportResult:
    """What `report` wrote: per-bag metrics (as in metrics.json), figures, the page, the gaps."""

    metrics: list[dict]
    figures: list[Path]
    html: Path | None
    missing: list[list[str]]
    metrics_json: Path
    runs: list[Run] = field(default_factory=list)


def gap_notes(runs: list[Run], names: list[str]) -> list[str]:
    """Per bag: a line saying whether it is complete, then one line per missing item and per n/a
    metric (with why)."""
    from .report_html import na_metrics

    notes = []
    for r, name in zip(runs, names):
        gaps = r.missing + na_metrics(r)
        notes.append(f"[pbn] {name} ({r.bag}): " + ("complete" if not gaps else "missing:"))
        notes += [f"        - {note}" for note in gaps]
    return notes


def report(bags: list[Path], out: Path, html: bool = True) -> ReportResult:
    """Analyse `bags` and write metrics.json, the four figures (overlaid for 2+ bags) and, with
    `html`, report.html into `out`; prints the metrics table and each bag's gaps."""
    if not bags:
        raise PbnError("pbn report needs at least one bag")
    runs = [load_run(Path(b)) for b in bags]
    metrics = [r.metrics for r in runs]
    names = labels(runs)
    done = write_outputs(out, metrics, [r.result for r in runs], labels=names, html_runs=runs if html else ())
    show(metrics if len(runs) > 1 else metrics[0], done, gap_notes(runs, names))
    return ReportResult(metrics, done.figures, done.html, [r.missing for r in runs], done.metrics_json, runs)


__all__ = ["WALL_STAMP_NS", "ReportResult", "Run", "bag_config", "count_steps", "labels", "load_run",
           "path_from_message", "report", "write_html"]
