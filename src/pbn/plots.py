"""Figures of a run, equivalent to the paper's Fig. 5-12 (matplotlib Agg; no display needed).

Each figure is written as PNG (DPI = 200) and PDF (vector) under the same stem:

    path_3d         Fig. 5:  reference path vs needle tip in 3D, equal axes (no curvature distortion)
    projections     Fig. 5 in 2D: the x-y, x-z, y-z projections at true scale (equal axes); below,
                    the same with the tip's deviation from {P}(s) magnified (the factor is in the
                    titles: at 0.02 mm the path and the needle cannot be told apart at true scale),
                    and the tip's cross-track position (y_e, z_e) in the path's normal plane
    errors          Fig. 6:  |r| and the tangent angle (log), x_e, y_e, z_e and phi_e, theta_e,
                    psi_e (as the HLC computes them: pbn.analysis.error_components) over the whole
                    run (left) and magnified over t >= sim.metrics_after (right)
    commands        Fig. 7/8/10/11: v_y, v_z vs references, with the disturbances f_y, f_z and
                    the HLC's saturation bound +-Kmax v1
    segments        Fig. 9/12: segment offsets S_1..S_4 with the bounds b_lower, b_upper labelled
    rates           the segment rates dS_i/dt against +-allocator.rate_max

Where the HLC saturated and where the allocator limited is shaded (errors, commands, segments,
rates). Legends are outside the axes, so they never hide a bound or a curve.

`write_figures(result, out)` draws one run; `write_overlay_figures(results, labels, out)` draws
two or more runs in the same figures, one colour per run. Runs of different durations are said
to be so (in the title, with each run's end marked) and their RMS errors are computed over the
common window (`common_window`, `window_rms`), which each legend entry states. A column that is
all NaN (not recorded, e.g. no realised commands in a rig bag) is left out; `result.path` may be
None (no reference path known), then the path figures show the tip only.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .metrics import tracking_errors

FIGURES = ("path_3d.png", "projections.png", "errors.png", "commands.png", "segments.png", "rates.png")
ESTIMATE_FIGURE = "estimate.png"
FORMATS = (".png", ".pdf")
DPI = 200
SAT_STYLE = {"color": "tab:orange", "alpha": 0.18, "label": "HLC saturated (|v_ref| = Kmax v1)"}
LIM_STYLE = {"color": "tab:purple", "alpha": 0.12, "label": "allocator limited (request not realised)"}
COMPONENTS = (("xe", "$x_e$", "-"), ("ye", "$y_e$", "--"), ("ze", "$z_e$", ":"))
ANGLES = (("phi_e", r"$\phi_e$", "-"), ("theta_e", r"$\theta_e$", "--"), ("psi_e", r"$\psi_e$", ":"))


def _decimate(log: dict, n: int = 4000) -> dict:
    step = max(1, len(log["t"]) // n)
    return {k: v[::step] for k, v in log.items()}


def _has(a) -> bool:
    """True if the column holds at least one finite value (was recorded)."""
    return a is not None and bool(np.any(np.isfinite(a)))


def _errors(result, log: dict) -> tuple[np.ndarray, np.ndarray]:
    """(position error mm, angle error rad) of the (decimated) log."""
    if "pos_err" in log:
        return log["pos_err"], log["ang_err"]
    if result.path is None or not _has(log.get("s")):
        n = len(log["t"])
        return np.full(n, np.nan), np.full(n, np.nan)
    return tracking_errors(result.path, log)


def _components(result, log: dict) -> dict[str, np.ndarray]:
    from .analysis import error_components

    return error_components(SimpleNamespace(config=result.config, path=result.path, log=log))


def _rates(result, log: dict) -> dict[str, np.ndarray]:
    from .analysis import segment_rates

    return segment_rates(SimpleNamespace(config=result.config, log=log))


class _Run:
    """One run prepared for drawing: decimated log, errors, components, rates, colour, label."""

    def __init__(self, result, color: str = "C0", label: str = ""):
        self.result, self.cfg, self.path = result, result.config, result.path
        self.log = _decimate(result.log)
        self.t = self.log["t"]
        self.pos, self.ang = _errors(result, self.log)
        self.e = _components(result, self.log)
        self.rate = _rates(result, self.log)
        self.color, self.label = color, label
        self.band: int | None = None  # several runs: the index of this run's shading bands
        self.t_end = float(result.log["t"][-1]) if len(result.log["t"]) else 0.0


# ------------------------------------------------------------------ windows of several runs
def common_window(results) -> tuple[float, float]:
    """The window over which the runs' RMS errors are comparable: [metrics_after, the earliest
    end], or [0, the earliest end] if a run ends before metrics_after."""
    ends = [float(r.log["t"][-1]) for r in results]
    t0 = max(r.config.sim.metrics_after for r in results)
    t1 = min(ends)
    return (t0, t1) if t1 > t0 else (0.0, t1)


def window_rms(result, t0: float, t1: float) -> dict[str, float]:
    """RMS of |r| (mm) and of the tangent angle (rad) over t0 <= t <= t1 (NaN if no step there)."""
    log = result.log
    pos, ang = _errors(result, log)
    w = (log["t"] >= t0) & (log["t"] <= t1 + 1e-9)
    rms = (lambda a: float(np.sqrt(np.nanmean(a[w] ** 2))) if w.any() and _has(a[w]) else float("nan"))
    return {"position_error_mm": rms(pos), "angle_error_rad": rms(ang), "t0": t0, "t1": t1}


def durations_differ(results) -> bool:
    """True if the runs end more than one control period apart."""
    ends = [float(r.log["t"][-1]) for r in results]
    tol = max(r.config.sim.control_period for r in results)
    return max(ends) - min(ends) > 1.5 * tol


# ------------------------------------------------------------------ small pieces
def _not_recorded(ax, what: str) -> None:
    text = getattr(ax, "text2D", ax.text)  # 3D axes place axes-fraction text with text2D
    text(0.5, 0.5, f"{what}: not recorded", transform=ax.transAxes, ha="center", va="center", color="0.4")


def _shade(ax, t: np.ndarray, mask, style: dict, label: bool = True, band: tuple[float, float] = (0.0, 1.0)):
    """Shade the spans where `mask` (0/1, NaN = unknown) is 1, over the height `band` of `ax`
    (axes fraction; the whole height by default) as a PolyCollection; None if it never is."""
    if mask is None or not _has(mask):
        return None
    on = np.nan_to_num(np.asarray(mask, dtype=float)) > 0.5
    if not on.any():
        return None
    kw = {k: v for k, v in style.items() if k != "label"}
    if band != (0.0, 1.0):
        kw["alpha"] = min(1.0, 3 * kw["alpha"])
    return ax.fill_between(t, band[0], band[1], where=on, step="post", transform=ax.get_xaxis_transform(), lw=0,
                           label=style["label"] if label else None, zorder=0, **kw)


def _shade_run(ax, run: _Run, label: bool = True, mask=slice(None)) -> None:
    """The run's HLC saturation and allocator limits: over the whole height for one run; for the
    i-th of several, two thin bands at the bottom (i = run.band)."""
    if run.band is None:
        bands = ((0.0, 1.0), (0.0, 1.0))
    else:
        y = 0.065 * run.band
        bands = ((y, y + 0.028), (y + 0.032, y + 0.06))
    for key, style, band in (("hlc_sat", SAT_STYLE, bands[0]), ("alloc_limited", LIM_STYLE, bands[1])):
        m = run.log.get(key)
        lab = dict(style, label=style["label"] + ("" if run.band is None else " (bands at the bottom, one pair "
                                                  "per run, in legend order)"))
        _shade(ax, run.t[mask], None if m is None else m[mask], lab, label, band)


def _legend_outside(ax, fontsize: int = 8, **kw):
    """The legend to the right of the axes (never over a curve or a bound); None without entries."""
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return None
    return ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                     fontsize=fontsize, **kw)


def _hline(ax, y: float, text: str, label: str | None, *, above: bool = True) -> None:
    """A labelled horizontal bound: a dotted line, its value written at its right end."""
    ax.axhline(y, color="0.35", ls=":", lw=1.1, label=label)
    ax.annotate(text, xy=(1.0, y), xycoords=("axes fraction", "data"), xytext=(-3, 2 if above else -2),
                textcoords="offset points", ha="right", va="bottom" if above else "top", fontsize=7, color="0.25")


def _bounds(ax, cfg, label: bool = True) -> None:
    ac = cfg.allocator
    _hline(ax, ac.b_upper, f"$b_{{upper}}$ = {ac.b_upper:g} mm", f"bounds [{ac.b_lower:g}, {ac.b_upper:g}] mm"
           if label else None, above=False)
    _hline(ax, ac.b_lower, f"$b_{{lower}}$ = {ac.b_lower:g} mm", None, above=True)


def _rate_bounds(ax, cfg, label: bool = True) -> None:
    r = cfg.allocator.rate_max
    _hline(ax, r, f"+rate_max = {r:g} mm/s", f"$\\pm$rate_max = {r:g} mm/s" if label else None, above=False)
    _hline(ax, -r, f"$-$rate_max = {-r:g} mm/s", None, above=True)


def _metrics_after(ax, cfg) -> None:
    ax.axvline(cfg.sim.metrics_after, color="0.6", ls="-.", lw=0.9)


# ------------------------------------------------------------------ 3D and projections
def _points(runs: list[_Run]) -> np.ndarray:
    pts = [r.path.points(0.0, r.path.length) for r in runs if r.path is not None]
    pts += [np.stack([r.log["x"], r.log["y"], r.log["z"]], axis=1) for r in runs if _has(r.log["x"])]
    pts = [p[np.all(np.isfinite(p), axis=1)] for p in pts]
    pts = [p for p in pts if len(p)]
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def equal_limits(pts: np.ndarray, pad: float = 0.04) -> list[tuple[float, float]]:
    """(lo, hi) per axis around the points, padded; an axis with (almost) no extent gets 5 % of
    the largest so that the path is not drawn on a sliver."""
    if not len(pts):
        return [(-1.0, 1.0)] * pts.shape[1] if pts.ndim == 2 else [(-1.0, 1.0)] * 3
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = hi - lo
    big = max(float(span.max()), 1e-6)
    half = np.maximum(span, 0.05 * big) * (0.5 + pad)
    mid = 0.5 * (lo + hi)
    return [(float(m - h), float(m + h)) for m, h in zip(mid, half)]


def _equal_3d(ax, pts: np.ndarray) -> None:
    """Equal scale on the three axes: limits around the data and a box of the same proportions."""
    lims = equal_limits(pts)
    ax.set_xlim(*lims[0]), ax.set_ylim(*lims[1]), ax.set_zlim(*lims[2])
    ax.set_box_aspect([hi - lo for lo, hi in lims])


def _path_figure_of(runs: list[_Run], title: str):
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    single = len(runs) == 1
    for r in runs:
        if r.path is not None:
            ref = r.path.points(0.0, r.path.length)
            ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "--", color="k" if single else r.color, lw=1.3 if single else 1.0,
                    alpha=1.0 if single else 0.6, label="reference path" if single else None)
        if _has(r.log["x"]):
            ax.plot(r.log["x"], r.log["y"], r.log["z"], color=r.color, lw=1.2, label="needle tip" if single else r.label)
            if single:
                ax.scatter([r.log["x"][0]], [r.log["y"][0]], [r.log["z"][0]], c="C3", s=20, label="tip start")
    if not single:
        ax.plot([], [], "k--", lw=1.0, label="reference path (dashed)")
    _equal_3d(ax, _points(runs))
    ax.set_xlabel("x [mm]"), ax.set_ylabel("y [mm]"), ax.set_zlabel("z [mm]")
    ax.set_title(title + "\n(equal axes)", fontsize=9 if not single else 10)
    if any(_has(r.log["x"]) for r in runs):
        ax.legend(loc="upper left", fontsize=8)
    else:
        _not_recorded(ax, "tip pose")
    return fig


def _deviation(run: _Run) -> np.ndarray | None:
    """p_tip - p_P(s) (world, mm) of every (decimated) row, None without s or a path."""
    if run.path is None or not _has(run.log.get("s")) or not _has(run.log["x"]):
        return None
    d = np.full((len(run.t), 3), np.nan)
    for i, s in enumerate(run.log["s"]):
        if math.isfinite(s):
            p = run.path.lookup(float(s))[0]
            d[i] = (run.log["x"][i] - p[0], run.log["y"][i] - p[1], run.log["z"][i] - p[2])
    return d


def magnification(runs: list[_Run], extent: float) -> float:
    """A 1-2-5 factor that makes the largest deviation after metrics_after ~5 % of `extent`."""
    dev = []
    for r in runs:
        w = r.t >= min(r.cfg.sim.metrics_after, r.t_end * 0.5)
        if _has(r.pos[w]):
            dev.append(float(np.nanmax(r.pos[w])))
    if not dev or max(dev) <= 0 or extent <= 0:
        return 1.0
    m = 0.05 * extent / max(dev)
    if m <= 1.0:
        return 1.0
    e = 10.0 ** math.floor(math.log10(m))
    return float(max(f * e for f in (1, 2, 5) if f * e <= m))


PLANES = ((0, 1, "x", "y"), (0, 2, "x", "z"), (1, 2, "y", "z"))


def _projections_figure_of(runs: list[_Run], title: str):
    fig, axs = plt.subplots(2, 3, figsize=(14, 8), layout="constrained")
    single = len(runs) == 1
    pts = _points(runs)
    lims = equal_limits(pts)
    extent = max((hi - lo for lo, hi in lims), default=1.0)
    mag = magnification(runs, extent)
    devs = [_deviation(r) for r in runs]
    for col, (i, j, a, b) in enumerate(PLANES):
        for row in range(2):
            ax = axs[row, col]
            if row == 1 and col == 2:
                continue
            for r, dev in zip(runs, devs):
                if r.path is not None:
                    ref = r.path.points(0.0, r.path.length)
                    ax.plot(ref[:, i], ref[:, j], "--", color="k" if single else r.color, lw=1.0,
                            alpha=1.0 if single else 0.6, label="reference path" if single else None)
                if not _has(r.log["x"]):
                    continue
                xyz = np.stack([r.log["x"], r.log["y"], r.log["z"]], axis=1)
                if row == 1:
                    if dev is None:
                        continue
                    xyz = xyz - dev + mag * dev  # p_P(s) + mag (p_tip - p_P(s))
                ax.plot(xyz[:, i], xyz[:, j], color=r.color, lw=1.0,
                        label=("needle tip" if row == 0 else f"tip, deviation x{mag:g}") if single else r.label)
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_xlabel(f"{a} [mm]"), ax.set_ylabel(f"{b} [mm]"), ax.grid(True, alpha=0.3)
            ax.set_title(f"{a}-{b}, true scale" if row == 0 else f"{a}-{b}, tip deviation from {{P}}(s) x{mag:g}",
                         fontsize=9)
            if row == 1 and all(d is None for d in devs):
                _not_recorded(ax, "virtual target s")
    _cross_section(axs[1, 2], runs)
    _legend_outside(axs[0, 2])
    _legend_outside(axs[1, 2])
    fig.suptitle(title + ": projections (equal axes)", fontsize=10)
    return fig


def _cross_section(ax, runs: list[_Run]) -> None:
    """(y_e, z_e): the tip in the path's normal plane, after metrics_after (the approach from
    the initial error is off this scale), equal axes."""
    any_data = False
    for r in runs:
        ye, ze = r.e["ye"], r.e["ze"]
        w = r.t >= r.cfg.sim.metrics_after
        if not w.any():
            w = np.ones(len(r.t), bool)
        if _has(ye[w]):
            ax.plot(ye[w], ze[w], color=r.color, lw=0.8, label=r.label or "tip in {P}(s)")
            ax.plot(ye[w][-1:], ze[w][-1:], "o", color=r.color, ms=4)
            any_data = True
    ax.plot([0], [0], "k+", ms=10, label="path (y_e = z_e = 0)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("$y_e$ [mm]"), ax.set_ylabel("$z_e$ [mm]"), ax.grid(True, alpha=0.3)
    t0 = max(r.cfg.sim.metrics_after for r in runs)
    ax.set_title(f"cross-track error in {{P}}(s), t $\\geq$ {t0:g} s (o: end)", fontsize=9)
    if not any_data:
        _not_recorded(ax, "error components")


# ------------------------------------------------------------------ errors (Fig. 6)
def _errors_figure_of(runs: list[_Run], title: str):
    fig, axs = plt.subplots(4, 2, figsize=(13, 11), sharex="col", layout="constrained")
    single = len(runs) == 1
    t_after = max(r.cfg.sim.metrics_after for r in runs)
    zoom_ok = any(r.t_end > t_after for r in runs)
    any_data = False
    for col in range(2):
        for r in runs:
            w = (r.t >= t_after) if col == 1 else np.ones(len(r.t), bool)
            if col == 1 and not w.any():
                continue
            t = r.t[w]
            lab = r.label if not single else None
            if _has(r.pos):
                any_data = True
                axs[0, col].plot(t, r.pos[w], color=r.color, lw=1.0, label=lab or "|r|")
                axs[2, col].plot(t, r.ang[w], color=r.color, lw=1.0, label=lab or "tangent angle")
            for k, name, ls in COMPONENTS:
                if _has(r.e[k]):
                    axs[1, col].plot(t, r.e[k][w], ls=ls, color=r.color if not single else None, lw=1.0,
                                     label=f"{name}" + (f" {r.label}" if not single else ""))
            for k, name, ls in ANGLES:
                if _has(r.e[k]):
                    axs[3, col].plot(t, r.e[k][w], ls=ls, color=r.color if not single else None, lw=1.0,
                                     label=f"{name}" + (f" {r.label}" if not single else ""))
            for a in axs[:, col]:
                _shade_run(a, r, label=r is runs[0], mask=w)
    for a in axs[:, 0]:
        _metrics_after(a, runs[0].cfg)
        for r in runs if not single and durations_differ([r.result for r in runs]) else ():
            a.axvline(r.t_end, color=r.color, ls=":", lw=0.9)
    for row, attr in ((0, "pos"), (2, "ang")):  # log scale where there is something positive to show
        if any(np.any(getattr(r, attr) > 0) for r in runs):
            axs[row, 0].set_yscale("log")
    for row in (1, 3):
        axs[row, 0].set_yscale("symlog", linthresh=1e-2 if row == 1 else 1e-3)
    ylabels = ("|r| [mm]", "$x_e, y_e, z_e$ [mm]", "tangent angle [rad]", r"$\phi_e, \theta_e, \psi_e$ [rad]")
    for row, lab in enumerate(ylabels):
        axs[row, 0].set_ylabel(lab)
        for a in axs[row]:
            a.grid(True, which="both", alpha=0.3)
    axs[-1, 0].set_xlabel("t [s]"), axs[-1, 1].set_xlabel("t [s]")
    axs[0, 0].set_title("whole run (log / symlog scale; dash-dot: metrics_after)", fontsize=9)
    axs[0, 1].set_title(f"t $\\geq$ {t_after:g} s, linear (magnified)", fontsize=9)
    if not zoom_ok:
        for a in axs[:, 1]:
            a.text(0.5, 0.5, f"the run ends before t = {t_after:g} s", transform=a.transAxes, ha="center",
                   va="center", color="0.4")
    if not any_data and not any(_has(r.e["xe"]) for r in runs):
        _not_recorded(axs[0, 0], "tracking error")
    for row in range(4):
        _legend_outside(axs[row, 1], fontsize=7)
    fig.suptitle(title + ": tracking error" + _window_note(runs), fontsize=10)
    return fig


def _window_note(runs: list[_Run]) -> str:
    if len(runs) < 2:
        return ""
    results = [r.result for r in runs]
    t0, t1 = common_window(results)
    if durations_differ(results):
        ends = ", ".join(f"{r.label.split(' (RMS')[0]} {r.t_end:.4g} s" for r in runs)
        return (f"\nruns of different durations ({ends}; dotted: each run's end): RMS over the common window "
                f"[{t0:.4g}, {t1:.4g}] s")
    return f"\nRMS over [{t0:.4g}, {t1:.4g}] s"


# ------------------------------------------------------------------ commands (Fig. 7/8/10/11)
def _commands_figure_of(runs: list[_Run], title: str):
    fig, axs = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True, layout="constrained")
    single = len(runs) == 1
    for a, ch in zip(axs, ("y", "z")):
        for r in runs:
            log, t = r.log, r.t
            pre = "" if single else f"{r.label}: "
            if _has(log[f"v{ch}_ref"]):
                a.plot(t, log[f"v{ch}_ref"], "--", color="k" if single else r.color, lw=1.1,
                       label=f"{pre}$v_{ch}$ reference (HLC)")
            if _has(log[f"v{ch}"]):
                a.plot(t, log[f"v{ch}"], "-", color="C0" if single else r.color, lw=0.9, label=f"{pre}$v_{ch}$ realised")
            if _has(log[f"f{ch}"]):
                a.plot(t, log[f"f{ch}"] * r.cfg.needle.v1, ":", color="C3" if single else r.color, lw=0.8, alpha=0.8,
                       label=f"{pre}$f(\\omega)_{ch}\\,v_1$ disturbance")
            _shade_run(a, r, label=r is runs[0])
        nd = runs[0].cfg.needle
        vmax = nd.kmax * nd.v1
        if a.lines:
            _hline(a, vmax, f"+Kmax v1 = {vmax:g} rad/s", f"$\\pm K_{{max}} v_1$ = {vmax:g} rad/s (HLC bound)", above=False)
            _hline(a, -vmax, "$-$Kmax v1", None, above=True)
        a.set_ylabel(f"$v_{ch}$ [rad/s]"), a.grid(True, alpha=0.3)
        if not a.lines:
            _not_recorded(a, "commands")
        _legend_outside(a, fontsize=7)
    axs[1].set_xlabel("t [s]")
    axs[0].set_title(title + ": commands vs references", fontsize=10)
    return fig


# ------------------------------------------------------------------ segments (Fig. 9/12) and rates
def _segment_axes(single: bool):
    """(figure, one axes per segment): one shared axes for a single run, a 2 x 2 grid for several."""
    if single:
        fig, ax = plt.subplots(figsize=(11, 4.5), layout="constrained")
        return fig, [ax] * 4
    fig, grid = plt.subplots(2, 2, figsize=(12, 6.5), sharex=True, layout="constrained")
    return fig, list(grid.flat)


def _segments_figure_of(runs: list[_Run], title: str):
    single = len(runs) == 1
    fig, axs = _segment_axes(single)
    r0 = runs[0]
    for i, a in enumerate(axs, start=1):
        for r in runs:
            if _has(r.log[f"S{i}"]):
                a.plot(r.t, r.log[f"S{i}"], lw=1.2, color=None if single else r.color,
                       label=f"$S_{i}$" if single else r.label)
        if single and i < 4:
            continue
        _bounds(a, r0.cfg, label=a is axs[0 if single else 1])
        for r in runs:
            _shade_run(a, r, label=(a is axs[0 if single else 1]) and r is runs[0])
        a.grid(True, alpha=0.3)
        if not single:
            a.set_title(f"$S_{i}$", fontsize=9)
    for a in set(axs):
        a.set_ylabel("segment offset [mm]"), a.set_xlabel("t [s]")
        if not any(line.get_label().startswith(("$S", *[r.label for r in runs if r.label])) for line in a.lines):
            _not_recorded(a, "segment offsets")
    _legend_outside(axs[0 if single else 1], ncol=1)
    fig.suptitle(title + ": segment offsets", fontsize=10)
    return fig


def _rates_figure_of(runs: list[_Run], title: str):
    single = len(runs) == 1
    fig, axs = _segment_axes(single)
    for i, a in enumerate(axs, start=1):
        for r in runs:
            if _has(r.rate[f"S{i}_rate"]):
                a.plot(r.t, r.rate[f"S{i}_rate"], lw=0.9, color=None if single else r.color,
                       label=f"$dS_{i}/dt$" if single else r.label)
        if single and i < 4:
            continue
        _rate_bounds(a, runs[0].cfg, label=a is axs[0 if single else 1])
        for r in runs:
            _shade_run(a, r, label=(a is axs[0 if single else 1]) and r is runs[0])
        a.grid(True, alpha=0.3)
        if not single:
            a.set_title(f"$dS_{i}/dt$", fontsize=9)
    for a in set(axs):
        a.set_ylabel("segment rate [mm/s]"), a.set_xlabel("t [s]")
        if not any(_has(r.rate[f"S{i}_rate"]) for r in runs for i in range(1, 5)):
            _not_recorded(a, "segment offsets")
    _legend_outside(axs[0 if single else 1])
    fig.suptitle(title + ": segment rates against the allocator's rate bound", fontsize=10)
    return fig


# ------------------------------------------------------------------ the estimate
def _estimate_figure(result, log: dict, title: str):
    """The tip-state estimate against the truth: its position error with 3 sigma, and the realised
    commands it estimated against the realised ones."""
    fig, axs = plt.subplots(3, 1, figsize=(9, 8), sharex=True, layout="constrained")
    t = log["t"]
    axs[0].plot(t, log["est_err"], "C0", lw=0.8, label="|estimate - true tip|")
    axs[0].plot(t, 3.0 * log["est_sd"], "k--", lw=0.8, label="3 sigma (the filter's own)")
    axs[0].set_ylabel("position [mm]"), axs[0].set_yscale("log")
    for a, ch in zip(axs[1:], ("y", "z")):
        if _has(log[f"v{ch}"]):
            a.plot(t, log[f"v{ch}"], "C0", lw=1.0, label=f"$v_{ch}$ realised")
        a.plot(t, log[f"v{ch}_est"], "C1", lw=0.8, label=f"$v_{ch}$ estimated")
        a.set_ylabel(f"$v_{ch}$ [rad/s]")
    for a in axs:
        a.grid(True, alpha=0.3)
        _legend_outside(a)
    axs[-1].set_xlabel("t [s]")
    axs[0].set_title(title + ": tip-state estimate vs truth")
    return fig


# ------------------------------------------------------------------ writing
DRAW = (_path_figure_of, _projections_figure_of, _errors_figure_of, _commands_figure_of, _segments_figure_of,
        _rates_figure_of)


def write_figures(result, out: Path) -> list[Path]:
    """Write the figures of `result` (a pbn.loop.RunResult) into `out`: each of FIGURES as PNG and
    PDF, and estimate.png/.pdf when the run had the estimator and a ground truth; returns their
    paths (each PNG followed by its PDF)."""
    out.mkdir(parents=True, exist_ok=True)
    run = _Run(result)
    title = f"{result.config.name} — LLC {result.config.llc.mode}"
    paths = [p for f, name in zip(DRAW, FIGURES) for p in _save(f([run], title), out / name)]
    if "est_err" in run.log and _has(run.log["est_err"]):
        paths += _save(_estimate_figure(result, run.log, title), out / ESTIMATE_FIGURE)
    return paths


def write_overlay_figures(results: list, labels: list[str], out: Path) -> list[Path]:
    """The figures with every run of `results` (pbn.loop.RunResult) overlaid, one colour per run
    (legend: `labels`, with each run's RMS errors over the common window); written into `out`
    under the same names as write_figures."""
    if len(results) != len(labels):
        raise ValueError("one label per run")
    out.mkdir(parents=True, exist_ok=True)
    t0, t1 = common_window(results)
    runs = []
    for i, (r, lab) in enumerate(zip(results, labels)):
        rms = window_rms(r, t0, t1)
        note = f" (RMS |r| {rms['position_error_mm']:.3g} mm over [{t0:.4g}, {t1:.4g}] s)" if math.isfinite(
            rms["position_error_mm"]) else ""
        runs.append(_Run(r, f"C{i % 10}", lab + note))
    # the shorter runs on top: a 40 s run drawn over a 120 s one, not hidden under it
    order = sorted(range(len(runs)), key=lambda i: -runs[i].t_end)
    runs = [runs[i] for i in order]
    for i, r in enumerate(runs):
        r.band = i
    title = " vs ".join(labels)
    return [p for f, name in zip(DRAW, FIGURES) for p in _save(f(runs, title), out / name)]


def _save(fig, path: Path) -> list[Path]:
    """`path` as PNG (DPI) and its .pdf twin; the figure closed."""
    out = []
    for ext in FORMATS:
        p = path.with_suffix(ext)
        fig.savefig(p, dpi=DPI, bbox_inches="tight")
        out.append(p)
    plt.close(fig)
    return out
