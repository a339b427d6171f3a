"""A run's output folder, written alike by `pbn simulate`, `pbn run` and `pbn report`.

`write_outputs(out, metrics, results)` writes metrics.json (atomically: a temporary file, then
os.replace, so a reader never sees half a file), one run's log (log.npz, for pbn.load), the paper's figures (one run, or several
overlaid) and, for runs analysed from bags, report.html. `show(metrics, outputs)` prints the
metrics table, any notes, and one line naming what was written.

`default_out(cfg, kind)` is the default folder of a command and `refuse_overwrite(out)` the
check that a default folder holding a previous run's metrics.json is not silently replaced.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pbn_interfaces_py.errors import ConfigError, PbnError

from .metrics import format_table

METRICS_JSON = "metrics.json"


class OutputError(PbnError):
    """An output file that could not be written (no space, read-only folder, ...)."""


def write_text(path: Path, text: str) -> Path:
    """Write `text` to `path` atomically: a temporary file beside it, then os.replace, so `path`
    is either the old file or the whole new one (never a 0-byte or half file, e.g. on ENOSPC).
    OutputError naming the file and the reason if it cannot be written."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(f"could not write {path}: {exc.strerror or exc} (nothing was replaced; free space, "
                          "or choose another --out)") from exc
    finally:
        tmp.unlink(missing_ok=True)
    return path


LOG_FILE = "log.npz"  # one run's log, read by pbn.load (pbn.frames.read_log)
LOG_FORMAT = 1
LOG_META = ("_format", "_config_yaml", "_config_name", "_wall_time_s", "_steps")


def write_log(path: Path, result) -> Path:
    """A RunResult's log as `path` (log.npz: every column, the resolved config YAML, the wall time
    and step count), written atomically (a temporary file, then os.replace)."""
    import io

    import numpy as np
    import yaml

    from pbn_interfaces_py.schema import to_dict

    arrays = {k: np.asarray(v, dtype=float) for k, v in result.log.items()}
    arrays.update(_format=np.array(LOG_FORMAT), _config_yaml=np.array(yaml.safe_dump(to_dict(result.config),
                                                                                    sort_keys=False)),
                  _config_name=np.array(result.config.name), _wall_time_s=np.array(float(result.wall_time_s)),
                  _steps=np.array(int(result.steps)))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(buf.getvalue())
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(f"could not write {path}: {exc.strerror or exc} (free space, or choose another --out)") from exc
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_json(path: Path, data) -> Path:
    """Write `data` as indented JSON to `path` atomically (`write_text`)."""
    return write_text(path, json.dumps(data, indent=2) + "\n")


def make_dir(out: Path, option: str = "--out") -> Path:
    """Create the output folder `out` (and its parents); ConfigError naming `option` if it cannot
    be (a file in the way, no permission) or is not writable. Call it before anything starts."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise ConfigError(option, str(out), f"a folder; {_in_the_way(out)} is a file") from None
    except OSError as exc:
        raise ConfigError(option, str(out), f"a folder that can be created ({exc.strerror or exc})") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise ConfigError(option, str(out), "a writable folder (this one is read-only: choose another)")
    return out


def check_dir(out: Path, option: str = "--out") -> Path:
    """ConfigError naming `option` unless the folder `out` exists and is writable, or could be
    created (its first existing ancestor is a writable folder); nothing is created. Call it before
    anything starts; `make_dir` creates the folder when the outputs are written."""
    first = next((p for p in (out, *out.parents) if p.exists()), Path("."))
    if not first.is_dir():
        raise ConfigError(option, str(out), f"a folder; {_in_the_way(out)} is a file")
    if not os.access(first, os.W_OK | os.X_OK):
        raise ConfigError(option, str(out), "a writable folder (" + ("this one is read-only" if first == out else
                          f"{first} is read-only") + ": choose another)")
    return out


def _in_the_way(out: Path) -> Path:
    """The first existing non-folder on the way to `out`."""
    for p in (*reversed(out.parents), out):
        if p.exists() and not p.is_dir():
            return p
    return out


def _moved(files: Sequence[Path], out: Path) -> list[Path]:
    """Move `files` (written into a temporary folder) into `out` (os.replace: each whole or not at all)."""
    done = []
    for f in files:
        dst = out / f.name
        try:
            os.replace(f, dst)
        except OSError as exc:
            raise OutputError(f"could not write {dst}: {exc.strerror or exc}") from exc
        done.append(dst)
    return done


@dataclass
class Outputs:
    """What `write_outputs` wrote into `out`."""

    out: Path
    metrics_json: Path
    figures: list[Path] = field(default_factory=list)
    html: Path | None = None
    log: Path | None = None  # log.npz (pbn.load): one run's log

    def line(self) -> str:
        """`[pbn] wrote ...`: the files and the figure count."""
        files = ", ".join(str(p) for p in (self.metrics_json, self.log, self.html) if p is not None)
        figs = f" and {len(self.figures)} figures" if self.figures else ""
        return f"[pbn] wrote {files}{figs} in {self.out}"


def write_outputs(out: Path, metrics: dict | list[dict], results: Sequence, *, labels: Sequence[str] = (),
                  figures: bool = True, html_runs: Sequence = ()) -> Outputs:
    """metrics.json (one run's dict, or {"runs": [...]} for several), the four figures of
    `results` (pbn.loop.RunResult; overlaid with `labels` if several) unless not `figures`, and
    report.html of `html_runs` (pbn.analysis.Run, analysed from bags) if any and `figures`."""
    make_dir(out)
    runs = metrics if isinstance(metrics, list) else [metrics]
    done = Outputs(out, write_json(out / METRICS_JSON, runs[0] if len(runs) == 1 else {"runs": runs}))
    if len(results) == 1:  # the run's log, for pbn.load (numpy only)
        done.log = write_log(out / LOG_FILE, results[0])
    if not figures:
        return done
    try:
        with tempfile.TemporaryDirectory(dir=out, prefix=".pbn-figures-") as tmp:
            _write_figures(done, Path(tmp), results, labels, html_runs)
    except OSError as exc:
        raise OutputError(f"could not write the figures into {out}: {exc.strerror or exc} (free space, or "
                          "choose another --out)") from exc
    return done


def _write_figures(done: Outputs, tmp: Path, results: Sequence, labels: Sequence[str], html_runs: Sequence) -> None:
    """The figures (and report.html) written into `tmp`, then moved into done.out one by one."""
    from .plots import write_figures, write_overlay_figures

    if len(results) == 1:
        figs = write_figures(results[0], tmp)
    else:
        figs = write_overlay_figures(list(results), list(labels), tmp)
    html = None
    if html_runs:
        from .report_html import write_html

        html = write_html(list(html_runs), list(labels), figs, tmp / "report.html")
    done.figures = _moved(figs, done.out)
    if html is not None:
        done.html = _moved([html], done.out)[0]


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


def refuse_existing_bag(bag: Path, option: str) -> None:
    """ConfigError naming `option` if the bag file `bag` exists (a bag is never overwritten without --force)."""
    if bag.exists():
        raise ConfigError(option, str(bag), "a new bag file; it exists: pass --force to overwrite it, or choose "
                          "another name")
