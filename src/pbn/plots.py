"""Figures of a run, equivalent to the paper's Fig. 5-12 (PNG, matplotlib Agg; no display needed).

    path_3d.png      Fig. 5:  reference path vs needle tip in 3D
    errors.png       Fig. 6:  position and angle error over time (log scale, zoom on t >= 20 s)
    commands.png     Fig. 7/8/10/11: v_y, v_z vs references, with the disturbances f_y, f_z
    segments.png     Fig. 9/12: segment offsets S_1..S_4 with the bounds

`write_figures(result, out)` draws one run; `write_overlay_figures(results, labels, out)` draws
two or more runs in the same four figures, one colour per run. A column that is all NaN (not
recorded, e.g. no realised commands in a rig bag) is left out; `result.path` may be None (no
reference path known), then the 3D figure shows the tip only.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .metrics import tracking_errors

FIGURES = ("path_3d.png", "errors.png", "commands.png", "segments.png")
ESTIMATE_FIGURE = "estimate.png"


def _decimate(log: dict, n: int = 4000) -> dict:
    step = max(1, len(log["t"]) // n)
    return {k: v[::step] for k, v in log.items()}


def _has(a: np.ndarray) -> bool:
    """True if the column holds at least one finite value (was recorded)."""
    return bool(np.any(np.isfinite(a)))


def _errors(result, log: dict) -> tuple[np.ndarray, np.ndarray]:
    """(position error mm, angle error rad) of the (decimated) log."""
    if "pos_err" in log:
        return log["pos_err"], log["ang_err"]
    return tracking_errors(result.path, log)


def _reference(ax, path, style: str, lw: float, label: str | None, **kw) -> None:
    if path is not None:
        ref = path.points(0.0, path.length)
        ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], style, lw=lw, label=label, **kw)


def _tip(ax, log: dict, color: str, label: str, start: bool) -> None:
    if _has(log["x"]):
        ax.plot(log["x"], log["y"], log["z"], color=color, lw=1.2, label=label)
        if start:
            ax.scatter([log["x"][0]], [log["y"][0]], [log["z"][0]], c="C3", s=20, label="tip start")


def _not_recorded(ax, what: str) -> None:
    text = getattr(ax, "text2D", ax.text)  # 3D axes place axes-fraction text with text2D
    text(0.5, 0.5, f"{what}: not recorded", transform=ax.transAxes, ha="center", va="center", color="0.4")


def _error_axes(axs, t: np.ndarray, pos: np.ndarray, ang: np.ndarray, colors: tuple[str, str],
                label: str | None) -> bool:
    """Plot the errors on the two axes; False if there are none."""
    if not _has(pos):
        return False
    axs[0].semilogy(t, np.maximum(pos, 1e-6), color=colors[0], label=label)
    axs[1].semilogy(t, np.maximum(ang, 1e-7), color=colors[1], label=label)
    return True


def _finish_errors(fig, axs, metrics_after: float, title: str, any_data: bool, legend: bool) -> None:
    axs[0].axvline(metrics_after, color="0.6", ls=":", lw=1)
    axs[0].set_ylabel("position error |r| [mm]")
    axs[1].set_ylabel("angle error [rad]"), axs[1].set_xlabel("t [s]")
    axs[0].set_title(title + ": tracking error")
    if not any_data:
        _not_recorded(axs[0], "tracking error")
    for a in axs:
        a.grid(True, which="both", alpha=0.3)
        if legend and any_data:
            a.legend(loc="upper right", fontsize=8)


def _path_figure(result, log: dict, title: str):
    fig = plt.figure(figsize=(7, 5.5))
    ax = fig.add_subplot(projection="3d")
    _reference(ax, result.path, "k--", 1.5, "reference path")
    _tip(ax, log, "C0", "needle tip", start=True)
    ax.set_xlabel("x [mm]"), ax.set_ylabel("y [mm]"), ax.set_zlabel("z [mm]")
    ax.set_title(title)
    if ax.lines:
        ax.legend(loc="upper left")
    else:
        _not_recorded(ax, "tip pose")
    return fig


def _errors_figure(result, log: dict, title: str):
    pos, ang = _errors(result, log)
    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ok = _error_axes(axs, log["t"], pos, ang, ("C0", "C1"), None)
    _finish_errors(fig, axs, result.config.sim.metrics_after, title, ok, legend=False)
    return fig


def _finish_commands(axs, title: str, fontsize: int | None = None, legend_size: int = 8) -> None:
    for a, ch in zip(axs, ("y", "z")):
        a.set_ylabel(f"$v_{ch}$ [rad/s]"), a.grid(True, alpha=0.3)
        if a.lines:
            a.legend(loc="upper right", fontsize=legend_size)
        else:
            _not_recorded(a, "commands")
    axs[1].set_xlabel("t [s]")
    axs[0].set_title(title + ": commands vs references", **({"fontsize": fontsize} if fontsize else {}))


def _commands_figure(result, log: dict, title: str):
    fig, axs = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    t = log["t"]
    for a, ch in zip(axs, ("y", "z")):
        if _has(log[f"v{ch}_ref"]):
            a.plot(t, log[f"v{ch}_ref"], "k--", lw=1.2, label=f"$v_{ch}$ reference (HLC)")
        if _has(log[f"v{ch}"]):
            a.plot(t, log[f"v{ch}"], "C0", lw=1.0, label=f"$v_{ch}$ realised")
        if _has(log[f"f{ch}"]):
            a.plot(t, log[f"f{ch}"] * result.config.needle.v1, "C3", lw=0.8, alpha=0.7,
                   label=f"$f(\\omega)_{ch}\\,v_1$ disturbance")
    _finish_commands(axs, title)
    return fig


def _segments_figure(result, log: dict, title: str):
    fig, ax = plt.subplots(figsize=(8, 4))
    for i in range(1, 5):
        if _has(log[f"S{i}"]):
            ax.plot(log["t"], log[f"S{i}"], lw=1.2, label=f"$S_{i}$")
    data = bool(ax.lines)
    _bounds(ax, result.config)
    ax.set_xlabel("t [s]"), ax.set_ylabel("segment offset [mm]"), ax.grid(True, alpha=0.3)
    ax.set_title(title + ": segment offsets")
    if data:
        ax.legend(ncol=4, fontsize=8)
    else:
        _not_recorded(ax, "segment offsets")
    return fig


def _estimate_figure(result, log: dict, title: str):
    """The tip-state estimate against the truth: its position error with 3 sigma, and the realised
    commands it estimated against the realised ones."""
    fig, axs = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    t = log["t"]
    axs[0].plot(t, log["est_err"], "C0", lw=0.8, label="|estimate - true tip|")
    axs[0].plot(t, 3.0 * log["est_sd"], "k--", lw=0.8, label="3 sigma (the filter's own)")
    axs[0].set_ylabel("position [mm]"), axs[0].set_yscale("log"), axs[0].legend(loc="upper right", fontsize=8)
    for a, ch in zip(axs[1:], ("y", "z")):
        if _has(log[f"v{ch}"]):
            a.plot(t, log[f"v{ch}"], "C0", lw=1.0, label=f"$v_{ch}$ realised")
        a.plot(t, log[f"v{ch}_est"], "C1", lw=0.8, label=f"$v_{ch}$ estimated")
        a.set_ylabel(f"$v_{ch}$ [rad/s]"), a.legend(loc="upper right", fontsize=8)
    for a in axs:
        a.grid(True, alpha=0.3)
    axs[-1].set_xlabel("t [s]")
    axs[0].set_title(title + ": tip-state estimate vs truth")
    return fig


def write_figures(result, out: Path) -> list[Path]:
    """Write the PNG figures of `result` (a pbn.loop.RunResult) into `out` (the four of FIGURES,
    and estimate.png when the run had the estimator and a ground truth); returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    log = _decimate(result.log)
    title = f"{result.config.name} — LLC {result.config.llc.mode}"
    draw = (_path_figure, _errors_figure, _commands_figure, _segments_figure)
    paths = [_save(f(result, log, title), out / name) for f, name in zip(draw, FIGURES)]
    if "est_err" in log and _has(log["est_err"]):
        paths.append(_save(_estimate_figure(result, log, title), out / ESTIMATE_FIGURE))
    return paths


def _bounds(ax, cfg) -> None:
    ac = cfg.allocator
    for b in (ac.b_lower, ac.b_upper):
        ax.axhline(b, color="0.5", ls=":", lw=1)


def _overlay_path(runs: list, title: str):
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    for r, log, c, lab in runs:
        _reference(ax, r.path, "--", 1.0, None, color=c, alpha=0.6)
        _tip(ax, log, c, lab, start=False)
    ax.plot([], [], "k--", lw=1.0, label="reference path (dashed)")
    ax.set_xlabel("x [mm]"), ax.set_ylabel("y [mm]"), ax.set_zlabel("z [mm]")
    ax.set_title(title, fontsize=9), ax.legend(loc="upper left", fontsize=8)
    return fig


def _overlay_errors(runs: list, title: str):
    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ok = False
    for r, log, c, lab in runs:
        pos, ang = _errors(r, log)
        ok = _error_axes(axs, log["t"], pos, ang, (c, c), lab) or ok
    _finish_errors(fig, axs, runs[0][0].config.sim.metrics_after, title, ok, legend=True)
    return fig


def _overlay_commands(runs: list, title: str):
    fig, axs = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for a, ch in zip(axs, ("y", "z")):
        for r, log, c, lab in runs:
            t = log["t"]
            if _has(log[f"v{ch}_ref"]):
                a.plot(t, log[f"v{ch}_ref"], "--", color=c, lw=1.0, alpha=0.8, label=f"{lab}: reference")
            if _has(log[f"v{ch}"]):
                a.plot(t, log[f"v{ch}"], "-", color=c, lw=0.9, label=f"{lab}: realised")
            if _has(log[f"f{ch}"]):
                a.plot(t, log[f"f{ch}"] * r.config.needle.v1, ":", color=c, lw=0.8, alpha=0.7,
                       label=f"{lab}: $f(\\omega)_{ch}\\,v_1$")
    _finish_commands(axs, title, fontsize=9, legend_size=7)
    return fig


def _overlay_segments(runs: list, title: str):
    fig, axs = plt.subplots(2, 2, figsize=(9, 6), sharex=True)
    for i, a in enumerate(axs.flat, start=1):
        for _r, log, c, lab in runs:
            if _has(log[f"S{i}"]):
                a.plot(log["t"], log[f"S{i}"], color=c, lw=1.0, label=lab)
        data = bool(a.lines)
        _bounds(a, runs[0][0].config)
        a.set_title(f"$S_{i}$", fontsize=9), a.grid(True, alpha=0.3)
        if i % 2:
            a.set_ylabel("segment offset [mm]")
        if not data:
            _not_recorded(a, f"S_{i}")
        elif i == 1:
            a.legend(fontsize=7)
    for a in axs[1]:
        a.set_xlabel("t [s]")
    fig.suptitle(title + ": segment offsets", fontsize=10)
    return fig


def write_overlay_figures(results: list, labels: list[str], out: Path) -> list[Path]:
    """The four figures with every run of `results` (pbn.loop.RunResult) overlaid, one colour per
    run (legend: `labels`); written into `out` under the same names as write_figures."""
    if len(results) != len(labels):
        raise ValueError("one label per run")
    out.mkdir(parents=True, exist_ok=True)
    runs = [(r, _decimate(r.log), f"C{i % 10}", lab) for i, (r, lab) in enumerate(zip(results, labels))]
    title = " vs ".join(labels)
    draw = (_overlay_path, _overlay_errors, _overlay_commands, _overlay_segments)
    return [_save(f(runs, title), out / name) for f, name in zip(draw, FIGURES)]


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
