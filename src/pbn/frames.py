"""Runs as pandas DataFrames, for notebooks: `pbn.load(path)` and `pbn.load_sweep(dir)` (this
module, exported by the package; named `frames` so that `pbn.load` stays the function).

    import pbn
    df = pbn.load("runs/case1-adaptive")        # a `pbn simulate` / `pbn run` / `pbn report` folder
    df = pbn.load("runs/case1.mcap")            # or a bag (`pbn run --record`, `pbn record`)
    df[["x_e_mm", "y_e_mm", "z_e_mm"]].plot()   # index: t_s, the control steps' time [s]
    df.attrs["units"]["vy_rad_s"], df.attrs["metrics"]["position_error_mm"]["rms"]
    sw = pbn.load_sweep("runs/sweep")           # runs.csv, one row per run, typed

A run's frame has one row per control step, indexed by `t_s` (s), and every column's unit in
its name and in `df.attrs["units"]` (COLUMNS below): the tip pose, the virtual target s, the
error components as the HLC computes them (pbn.analysis.error_components: x_e, y_e, z_e mm and
phi_e, theta_e, psi_e rad of the tip in {P}(s)), |r| and the tangent angle, the reference,
realised and estimated commands, the disturbance f(omega), the projected and segment offsets and
their rates, where the HLC saturated and where the allocator limited. `df.attrs` also holds the
run's config (a dict, and its YAML), its metrics (as metrics.json), what is missing and why,
where the errors come from, and the source. A column the run did not record is NaN (see
attrs["missing"]); a bag's frame adds the errors the HLC published (hlc_x_e_mm ...).

A `pbn simulate` folder holds its log as log.npz (LOG_FILE, written with metrics.json by
pbn.outputs.write_log; `read_log` here): numpy only, so that pandas is needed only to load.
pandas is the `pandas` extra (pip install 'pbn[pandas]'); without it load() says so.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from pbn_interfaces_py.errors import PbnError

from ._optional import require

from .outputs import LOG_FILE, LOG_FORMAT, LOG_META

# log column -> (frame column, unit); the index t -> t_s
COLUMNS = {
    "x": ("x_mm", "mm"), "y": ("y_mm", "mm"), "z": ("z_mm", "mm"),
    "phi": ("phi_rad", "rad"), "theta": ("theta_rad", "rad"), "psi": ("psi_rad", "rad"),
    "s": ("s_mm", "mm"),
    "xe": ("x_e_mm", "mm"), "ye": ("y_e_mm", "mm"), "ze": ("z_e_mm", "mm"),
    "phi_e": ("phi_e_rad", "rad"), "theta_e": ("theta_e_rad", "rad"), "psi_e": ("psi_e_rad", "rad"),
    "pos_err": ("pos_err_mm", "mm"), "ang_err": ("ang_err_rad", "rad"),
    "vy_ref": ("vy_ref_rad_s", "rad/s"), "vz_ref": ("vz_ref_rad_s", "rad/s"),
    "vy": ("vy_rad_s", "rad/s"), "vz": ("vz_rad_s", "rad/s"),
    "vy_est": ("vy_est_rad_s", "rad/s"), "vz_est": ("vz_est_rad_s", "rad/s"),
    "fy": ("fy_1_mm", "1/mm"), "fz": ("fz_1_mm", "1/mm"),
    "dy": ("dy", "1"), "dz": ("dz", "1"),
    **{f"S{i}": (f"S{i}_mm", "mm") for i in range(1, 5)},
    **{f"S{i}_rate": (f"S{i}_rate_mm_s", "mm/s") for i in range(1, 5)},
    "hlc_sat": ("hlc_saturated", "bool"), "alloc_limited": ("allocator_limited", "bool"),
    "est_err": ("est_err_mm", "mm"), "est_sd": ("est_sd_mm", "mm"),
    "hlc_xe": ("hlc_x_e_mm", "mm"), "hlc_ye": ("hlc_y_e_mm", "mm"), "hlc_ze": ("hlc_z_e_mm", "mm"),
    "hlc_phi_e": ("hlc_phi_e_rad", "rad"), "hlc_theta_e": ("hlc_theta_e_rad", "rad"),
    "hlc_psi_e": ("hlc_psi_e_rad", "rad"),
}
DESCRIPTIONS = {
    "t_s": "time of the control step (sim time; a rig bag: relative to its first step)",
    "x_mm": "tip position (the true tip in simulation; the measured pose on a rig)",
    "phi_rad": "tip orientation, ZYX Euler angles (phi, theta, psi)",
    "s_mm": "arc length of the virtual target {P}(s) the HLC compared the pose with",
    "x_e_mm": "tip position in {P}(s) (x_e, y_e, z_e), by the HLC's error function",
    "phi_e_rad": "tip orientation in {P}(s) (phi_e, theta_e, psi_e, ZYX), by the HLC's error function",
    "pos_err_mm": "|r| = |p_tip - p_P(s)|", "ang_err_rad": "angle between the tip's and the path's tangents",
    "vy_ref_rad_s": "HLC reference commands", "vy_rad_s": "realised commands", "vy_est_rad_s": "estimated commands",
    "fy_1_mm": "disturbance f(omega), added to the curvature gradient K (eq. 10)",
    "dy": "projected offsets delta_y, delta_z (eq. 9)", "S1_mm": "segment offsets S_1..S_4",
    "S1_rate_mm_s": "segment rates dS/dt between logged steps (bounds: +-allocator.rate_max)",
    "hlc_saturated": "the HLC's commands were clipped to Kmax v1",
    "allocator_limited": "the allocator could not realise the projected offsets asked (bounds or rate)",
    "est_err_mm": "|estimate - true tip| and its 1-sigma radius (est_sd_mm)",
    "hlc_x_e_mm": "the errors the HLC published on /pbn/tracking_error (of the pose it was given)",
}
BOOL_COLUMNS = ("hlc_saturated", "allocator_limited")


def _pandas():
    return require("pandas", "pandas", "pbn.load (a run as a pandas DataFrame)")


# ------------------------------------------------------------------ the simulate log (pbn.outputs.write_log)
def read_log(path: Path, metrics: dict | None = None):
    """The RunResult of a log.npz (the path rebuilt from its config: None if it no longer builds,
    e.g. a csv path moved) and notes on what is missing."""
    import yaml

    from .config import build_path, parse_config
    from .loop import ESTIMATOR_KEYS, RunResult

    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise PbnError(f"{path}: not a pbn log ({exc})") from None
    if int(data.get("_format", -1)) != LOG_FORMAT:
        raise PbnError(f"{path}: log format {data.get('_format')!r}, this pbn reads {LOG_FORMAT}")
    cfg = parse_config(yaml.safe_load(str(data["_config_yaml"])), name=str(data["_config_name"]))
    notes: list[str] = []
    try:
        ref = build_path(cfg)
    except PbnError as exc:
        ref = None
        notes.append(f"the config's path does not build here ({exc}): no error components")
    log = {k: v for k, v in data.items() if k not in LOG_META}
    est = (metrics or {}).get("estimator")
    result = RunResult(cfg, ref, log, float(data["_wall_time_s"]), int(data["_steps"]),
                       {k: est[k] for k in ESTIMATOR_KEYS if k in est} if est else None)
    return result, str(data["_config_yaml"]), notes


# ------------------------------------------------------------------ a run -> DataFrame
def frame(result, *, metrics: dict | None = None, config_yaml: str | None = None, missing=(),
          source: dict | None = None, provenance: dict | None = None):
    """The DataFrame of a RunResult (pbn.loop.run's, or pbn.analysis.Run.result), as load() gives
    it: one row per control step, index t_s, units in the names and in attrs (see the module)."""
    pd = _pandas()
    from pbn_interfaces_py.schema import to_dict

    from .analysis import config_text, error_components, error_source, segment_rates
    from .metrics import compute_metrics, tracking_errors

    log = dict(result.log)
    if "pos_err" not in log:
        if result.path is not None and np.isfinite(log["s"]).any():
            log["pos_err"], log["ang_err"] = tracking_errors(result.path, log)
        else:
            log["pos_err"] = log["ang_err"] = np.full(len(log["t"]), np.nan)
    log.update(error_components(result))
    log.update(segment_rates(result))
    cols, units = {}, {"t_s": "s"}
    for k, (name, unit) in COLUMNS.items():
        if k in log:
            cols[name] = np.asarray(log[k], dtype=float)
            units[name] = unit
    df = pd.DataFrame(cols, index=pd.Index(np.asarray(log["t"], dtype=float), name="t_s"))
    for c in BOOL_COLUMNS:
        if c in df:
            v = df[c].to_numpy()
            df[c] = pd.array([None if math.isnan(x) else bool(x) for x in v], dtype="boolean")
    cfg = result.config
    df.attrs.update(
        units=units, descriptions={k: v for k, v in DESCRIPTIONS.items() if k in units},
        config=to_dict(cfg), config_yaml=config_yaml or config_text(cfg), config_name=cfg.name, llc=cfg.llc.mode,
        metrics=metrics if metrics is not None else compute_metrics(result), missing=list(missing),
        errors=error_source(result), metrics_after_s=cfg.sim.metrics_after,
        source=source or {"kind": "in-process"}, provenance=dict(provenance or {}))
    return df


def load(path: str | os.PathLike):
    """A run as a DataFrame (see the module): `path` a bag (.mcap) or an output folder of `pbn
    simulate`, `pbn run` or `pbn report` (its log.npz, else its one bag). PbnError saying what is
    there if it is neither; MissingExtraError (pip install 'pbn[pandas]') without pandas."""
    _pandas()
    p = Path(path)
    if p.is_dir():
        if (p / LOG_FILE).is_file():
            return _load_log(p)
        bags = sorted(p.glob("*.mcap"))
        if len(bags) == 1:
            return _load_bag(bags[0])
        has = ", ".join(sorted(f.name for f in p.iterdir())[:12]) or "nothing"
        why = f"{len(bags)} bags (pass one)" if bags else f"no {LOG_FILE} and no bag"
        hint = (" (written before pbn saved its log: run `pbn simulate` again, or `pbn report BAG`)"
                if (p / "metrics.json").is_file() and not bags else "")
        raise PbnError(f"{p}: {why}{hint}; it holds: {has}")
    if p.suffix == ".npz":
        return _load_log(p.parent, p)
    if not p.exists():
        raise PbnError(f"no run at {p}: give a bag (.mcap) or the output folder of pbn simulate / run / report")
    return _load_bag(p)


def _load_log(folder: Path, file: Path | None = None):
    file = file or folder / LOG_FILE
    mj = folder / "metrics.json"
    metrics = json.loads(mj.read_text()) if mj.is_file() else None
    result, cfg_yaml, notes = read_log(file, metrics)
    if metrics is None:
        notes.append(f"no {mj.name} beside {file.name}: the metrics are recomputed from the log")
    missing = list((metrics or {}).get("bag", {}).get("missing", [])) + notes
    return frame(result, metrics=metrics, config_yaml=cfg_yaml, missing=missing,
                 source={"kind": "log", "path": str(file)}, provenance=(metrics or {}).get("bag", {}).get("provenance"))


def _load_bag(bag: Path):
    from .analysis import load_run

    run = load_run(bag)
    return frame(run.result, metrics=run.metrics, config_yaml=run.config_yaml, missing=run.missing,
                 source={"kind": "bag", "path": str(bag)}, provenance=run.provenance)


# ------------------------------------------------------------------ a sweep -> DataFrame
def _typed(pd, s):
    """A runs.csv column (strings) as numbers, booleans, tuples or text ('' -> missing)."""
    v = s.replace("", None)
    present = v.dropna()
    if present.empty:
        return pd.to_numeric(v, errors="coerce")
    if present.isin(("True", "False")).all():
        return v.map({"True": True, "False": False}).astype("boolean")
    num = pd.to_numeric(present, errors="coerce")
    if (num.notna() | present.str.lower().isin(("nan", "inf", "-inf"))).all():
        out = pd.to_numeric(v, errors="coerce")
        if not present.str.contains(r"[.eEnN]", regex=True).any():  # written as integers
            return out.astype("Int64")
        return out
    if present.str.match(r"^[\[(].*[\])]$").all():
        import ast

        try:
            return v.map(lambda x: None if x is None else tuple(ast.literal_eval(x)))
        except (ValueError, SyntaxError):
            pass
    return v.astype("string")


def load_sweep(path: str | os.PathLike):
    """A sweep's runs.csv as a DataFrame indexed by run_id: status a category, the parameters and
    metrics typed (numbers, booleans, tuples, text; '' -> missing); attrs: the resolved spec
    (spec.resolved.json), the summary (summary.json) if written, the units the column names say."""
    pd = _pandas()
    p = Path(path)
    csv = p if p.is_file() else p / "runs.csv"
    if not csv.is_file():
        raise PbnError(f"no runs.csv at {p}: give the --out folder of `pbn sweep`")
    raw = pd.read_csv(csv, dtype=str, keep_default_na=False)
    df = pd.DataFrame({c: (raw[c].replace("", None).astype("string") if c in ("run_id", "error") else _typed(pd, raw[c]))
                       for c in raw.columns})
    if "status" in df:
        df["status"] = df["status"].astype("category")
    if "run_id" in df:
        df = df.set_index("run_id")
    folder = csv.parent
    attrs = {"path": str(csv), "units": {c: u for c in df.columns if (u := unit_of(c))}}
    for key, name in (("spec", "spec.resolved.json"), ("summary", "summary.json")):
        f = folder / name
        attrs[key] = json.loads(f.read_text()) if f.is_file() else None
    df.attrs.update(attrs)
    return df


UNIT_SUFFIXES = (("_mm_s", "mm/s"), ("_rad_s", "rad/s"), ("_mm", "mm"), ("_rad", "rad"), ("_s", "s"))


def unit_of(column: str) -> str | None:
    """The unit a metric's name says (position_error_mm.rms -> mm), or None."""
    parts = column.split(".")
    if parts[0] == "command_error":
        return "rad/s"
    for part in reversed(parts):
        for suf, unit in UNIT_SUFFIXES:
            if part.endswith(suf):
                return unit
        if part.endswith("fraction") or part.startswith("within"):
            return "1"
    if column in ("wall_s",):
        return "s"
    return None
