"""Metrics of a run (the keys of metrics.json). Units: mm, rad, rad/s, s.

Errors are those of the TRUE tip pose w.r.t. the virtual target {P}(s) the HLC was tracking,
resolved in {P}. "rms" and "max" are over t >= sim.metrics_after (20 s by default: the
transient from the initial error is excluded); "final" is the last sample; "initial" the first.
"""

from __future__ import annotations

import math

import numpy as np

from pbn_hlc import ReferencePath

from .feasibility import feasibility

TOL = 1e-9


def tracking_errors(path: ReferencePath, log: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(position error |r| in mm, angle between tip and path tangents in rad) for every row.

    One path.lookup per row (the table's one source, pbn_hlc.path); the columns are read as
    Python floats first: the same doubles and operations as on numpy's scalars (x ** 2 is libm's
    pow either way), at a fraction of their cost (a study computes this for every run)."""
    lookup, sqrt, cos, sin, acos = path.lookup, math.sqrt, math.cos, math.sin, math.acos
    pos, ang = [], []
    for x, y, z, th, ps, s in zip(*(log[c].tolist() for c in ("x", "y", "z", "theta", "psi", "s"))):
        p, R, _, _ = lookup(s)
        pos.append(sqrt((x - p[0]) ** 2 + (y - p[1]) ** 2 + (z - p[2]) ** 2))
        # tip tangent = column 0 of Rz Ry Rx (independent of phi)
        ct = cos(th)
        tx, ty, tz = ct * cos(ps), ct * sin(ps), -sin(th)
        c = tx * R[0] + ty * R[3] + tz * R[6]
        ang.append(acos(max(-1.0, min(1.0, c))))
    return np.array(pos, dtype=float), np.array(ang, dtype=float)


def flatten(d: dict, prefix: str = "", skip: tuple[str, ...] = ()) -> dict[str, object]:
    """{"a.b": value} of a nested metrics dict, leaving out the top-level keys in `skip`."""
    out: dict[str, object] = {}
    for k, v in d.items():
        if k in skip and not prefix:
            continue
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a ** 2))) if len(a) else float("nan")


def compute_metrics(result) -> dict:
    """metrics.json content for a RunResult. insertion_wall_time_s is result.wall_time_s, the wall
    time of the insertion alone (the in-process loop's run, or a graph's first to last control
    step: pbn.steplog.insertion_wall_time_s)."""
    cfg, log = result.config, result.log
    t = log["t"]
    if "pos_err" in log:  # measured by the graph's monitor from /pbn/tracking_error
        pos, ang = log["pos_err"], log["ang_err"]
    else:
        pos, ang = tracking_errors(result.path, log)
    w = t >= cfg.sim.metrics_after
    S = np.stack([log[f"S{i}"] for i in range(1, 5)], axis=1)
    dt = cfg.sim.dt
    dt_c = dt * cfg.sim.control_every  # S changes once per control period
    # over the time between logged steps: a graph's log has no rows while no pose came (a dropout)
    gaps = np.maximum(np.diff(t), dt_c)[:, None] if len(S) > 1 else np.zeros((0, 1))
    rate = np.abs(np.diff(S, axis=0)) / gaps if len(S) > 1 else np.zeros((0, 4))
    ac = cfg.allocator
    ideal = cfg.llc.mode == "ideal"
    if ideal:
        violations = 0
    else:
        out_box = np.any((S < ac.b_lower - TOL) | (S > ac.b_upper + TOL), axis=1)
        fast = np.any(rate > ac.rate_max * (1 + 1e-6) + TOL, axis=1)
        violations = int(out_box.sum() + fast.sum())
    ey, ez = log["vy"] - log["vy_ref"], log["vz"] - log["vz_ref"]
    return {
        "config": cfg.name,
        "llc": cfg.llc.mode,
        "dt_s": dt,
        "position_error_mm": {"initial": float(pos[0]), "final": float(pos[-1]), "rms": _rms(pos[w]),
                              "max": float(pos[w].max()) if w.any() else float("nan")},
        "angle_error_rad": {"initial": float(ang[0]), "final": float(ang[-1]), "rms": _rms(ang[w]),
                            "max": float(ang[w].max()) if w.any() else float("nan")},
        "command_error": {"rms_vy": _rms(ey[w]), "rms_vz": _rms(ez[w]),
                          "max_vy": float(np.abs(ey[w]).max()) if w.any() else float("nan"),
                          "max_vz": float(np.abs(ez[w]).max()) if w.any() else float("nan")},
        "segments": {"min_offset_mm": float(S.min()), "max_offset_mm": float(S.max()),
                     "max_rate_mm_s": float(rate.max()) if len(rate) else 0.0},
        "bound_violations": violations,
        "hlc_saturated_fraction": float(np.mean(log["hlc_sat"])),
        "allocator_limited_fraction": float(np.mean(log["alloc_limited"])),
        "final_arc_length_mm": float(log["s"][-1]),
        "feasibility": feasibility(cfg, result.path),
        "steps": int(result.steps),
        "sim_time_s": float(result.steps * dt),
        "insertion_wall_time_s": float(result.wall_time_s),
        "real_time_factor": float(result.steps * dt / result.wall_time_s) if result.wall_time_s > 0 else None,
        **_estimator_metrics(result, w),
    }


def _estimator_metrics(result, w: np.ndarray) -> dict:
    """{"estimator": the filter's summary and its position error against the truth (t >= metrics_after):
    rms, max, and the share of steps inside 3 sigma} when the run had the estimator, else {}."""
    summary = dict(getattr(result, "estimator", None) or {})
    err, sd = result.log.get("est_err"), result.log.get("est_sd")
    if err is not None and np.isfinite(err[w]).any():
        e, s = err[w], sd[w]
        ok = np.isfinite(e)
        summary["position_error_mm"] = {"rms": _rms(e[ok]), "max": float(e[ok].max())}
        summary["within_3_sigma"] = float(np.mean(e[ok] <= 3.0 * s[ok]))
    return {"estimator": summary} if summary else {}


def format_table(metrics: dict | list[dict]) -> str:
    """Plain-text table of the headline metrics; several runs become columns."""
    runs = metrics if isinstance(metrics, list) else [metrics]
    rows = [
        ("position error final [mm]", lambda m: m["position_error_mm"]["final"]),
        ("position error RMS t>=20s [mm]", lambda m: m["position_error_mm"]["rms"]),
        ("position error max t>=20s [mm]", lambda m: m["position_error_mm"]["max"]),
        ("angle error final [rad]", lambda m: m["angle_error_rad"]["final"]),
        ("angle error RMS [rad]", lambda m: m["angle_error_rad"]["rms"]),
        ("command error RMS v_y [rad/s]", lambda m: m["command_error"]["rms_vy"]),
        ("command error RMS v_z [rad/s]", lambda m: m["command_error"]["rms_vz"]),
        ("segment offset min [mm]", lambda m: m["segments"]["min_offset_mm"]),
        ("segment offset max [mm]", lambda m: m["segments"]["max_offset_mm"]),
        ("segment rate max [mm/s]", lambda m: m["segments"]["max_rate_mm_s"]),
        ("bound violations", lambda m: m["bound_violations"]),
        ("HLC saturated [fraction]", lambda m: m["hlc_saturated_fraction"]),
        ("steps", lambda m: m["steps"]),
        ("sim time [s]", lambda m: m["sim_time_s"]),
        ("insertion wall time [s]", lambda m: m["insertion_wall_time_s"]),
    ]
    head = ["metric"] + [f"{m['config']}/{m['llc']}" for m in runs]
    body = [[name] + [_fmt(f(m)) for m in runs] for name, f in rows]
    widths = [max(len(r[i]) for r in [head] + body) for i in range(len(head))]
    line = lambda r: "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))
    sep = "  ".join("-" * w for w in widths)
    return "\n".join([line(head), sep] + [line(r) for r in body])


def _fmt(v) -> str:
    if isinstance(v, bool) or isinstance(v, int):
        return str(v)
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return f"{v:.4g}"
