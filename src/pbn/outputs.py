"""A run's output folder, written alike by `pbn simulate`, `pbn run` and `pbn report`.

`write_outputs(out, metrics, results)` writes metrics.json (atomically: a temporary file, then
os.replace, so a reader never sees half a file), the paper's figures (one run, or several
overlaid) and, for runs analysed from bags, report.html. `show(metrics, outputs)` prints the
metrics table, any notes, and one line naming what was written.

`default_out(cfg, kind)` is the default folder of a command and `refuse_overwrite(out)` the
check that a default folder holding a previous run's metrics.json is not silently replaced.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pbn_interfaces_py.errors import ConfigError

from .metrics import format_table

METRICS_JSON = "metrics.json"


def write_json(path: Path, data) -> Path:
    """Write `data` as indented JSON to `path` atomically (temporary file beside it, then os.replace)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(json.dumps(data, indent=2) + "\n")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


@dataclass
class Outputs:
    """What `write_outputs` wrote into `out`."""

    out: Path
    metrics_json: Path
    figures: list[Path] = field(default_factory=list)
    html: Path | None = None

    def line(self) -> str:
        """`[pbn] wrote ...`: the files and the figure count."""
        files = ", ".join(str(p) for p in (self.metrics_json, self.html) if p is not None)
        figs = f" and {len(self.figures)} figures" if self.figures else ""
        return f"[pbn] wrote {files}{figs} in {self.out}"


def write_outputs(out: Path, metrics: dict | list[dict], results: Sequence, *, labels: Sequence[str] = (),
                  figures: bool = True, html_runs: Sequence = ()) -> Outputs:
    """metrics.json (one run's dict, or {"runs": [...]} for several), the four figures of
    `results` (pbn.loop.RunResult; overlaid with `labels` if several) unless not `figures`, and
    report.html of `html_runs` (pbn.analysis.Run, analysed from bags) if any and `figures`."""
    out.mkdir(parents=True, exist_ok=True)
    runs = metrics if isinstance(metrics, list) else [metrics]
    done = Outputs(out, write_json(out / METRICS_JSON, runs[0] if len(runs) == 1 else {"runs": runs}))
    if not figures:
        return done
    from .plots import write_figures, write_overlay_figures

    if len(results) == 1:
        done.figures = write_figures(results[0], out)
    else:
        done.figures = write_overlay_figures(list(results), list(labels), out)
    if html_runs:
        from .report_html import write_html

        done.html = write_html(list(html_runs), list(labels), done.figures, out / "report.html")
    return done


def show(metrics: dict | list[dict], outputs: Outputs, notes: Sequence[str] = ()) -> None:
    """Print the metrics table, the notes (one line each) and the line naming what was written."""
    print(format_table(metrics))
    for note in notes:
        print(note)
    print(outputs.line(), flush=True)


def default_out(name: str, kind: str, llc_mode: str) -> Path:
    """The default output folder: runs/<config>-<llc> (simulate), runs/<config>-graph-<llc> (run)."""
    return Path("runs") / "-".join(p for p in (name, kind, llc_mode) if p)


def refuse_overwrite(out: Path, option: str = "--out") -> None:
    """ConfigError if `out` already holds a previous run's metrics.json (naming --out and --force)."""
    if (out / METRICS_JSON).is_file():
        raise ConfigError(option, str(out), f"a folder without a previous run: {out / METRICS_JSON} exists; "
                          f"pass {option} DIR for another folder, or --force to replace it")
