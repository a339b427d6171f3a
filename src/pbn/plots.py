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


def write_figures(result, out: Path) -> list[Path]:
    """Write the four PNG figures of `result` (a pbn.loop.RunResult) into `out`; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    cfg, path = result.config, result.path
    log = _decimate(result.log)
    t = log["t"]
    title = f"{cfg.name} — LLC {cfg.llc.mode}"
    files = []

    fig = plt.figure(figsize=(7, 5.5))
    ax = fig.add_subplot(projection="3d")
    _reference(ax, path, "k--", 1.5, "reference path")
    _tip(ax, log, "C0", "needle tip", start=True)
    ax.set_xlabel("x [mm]"), ax.set_ylabel("y [mm]"), ax.set_zlabel("z [mm]")
    ax.set_title(title)
    if ax.lines:
        ax.legend(loc="upper left")
    else:
        _not_recorded(ax, "tip pose")
    files.append(_save(fig, out / "path_3d.png"))

    pos, ang = _errors(result, log)
    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ok = _error_axes(axs, t, pos, ang, ("C0", "C1"), None)
    _finish_errors(fig, axs, cfg.sim.metrics_after, title, ok, legend=False)
    files.append(_save(fig, out / "errors.png"))

    fig, axs = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for a, ch in zip(axs, ("y", "z")):
        if _has(log[f"v{ch}_ref"]):
            a.plot(t, log[f"v{ch}_ref"], "k--", lw=1.2, label=f"$v_{ch}$ reference (HLC)")
        if _has(log[f"v{ch}"]):
            a.plot(t, log[f"v{ch}"], "C0", lw=1.0, label=f"$v_{ch}$ realised")
        if _has(log[f"f{ch}"]):
            a.plot(t, log[f"f{ch}"] * cfg.needle.v1, "C3", lw=0.8, alpha=0.7,
                   label=f"$f(\\omega)_{ch}\\,v_1$ disturbance")
        a.set_ylabel(f"$v_{ch}$ [rad/s]"), a.grid(True, alpha=0.3)
        if a.lines:
            a.legend(loc="upper right", fontsize=8)
        else:
            _not_recorded(a, "commands")
    axs[1].set_xlabel("t [s]"), axs[0].set_title(title + ": commands vs references")
    files.append(_save(fig, out / "commands.png"))

    fig, ax = plt.subplots(figsize=(8, 4))
    for i in range(1, 5):
        if _has(log[f"S{i}"]):
            ax.plot(t, log[f"S{i}"], lw=1.2, label=f"$S_{i}$")
    data = bool(ax.lines)
    _bounds(ax, cfg)
    ax.set_xlabel("t [s]"), ax.set_ylabel("segment offset [mm]"), ax.grid(True, alpha=0.3)
    ax.set_title(title + ": segment offsets")
    if data:
        ax.legend(ncol=4, fontsize=8)
    else:
        _not_recorded(ax, "segment offsets")
    files.append(_save(fig, out / "segments.png"))
    return files


def _bounds(ax, cfg) -> None:
    ac = cfg.allocator
    for b in (ac.b_lower, ac.b_upper):
        ax.axhline(b, color="0.5", ls=":", lw=1)


def write_overlay_figures(results: list, labels: list[str], out: Path) -> list[Path]:
    """The four figures with every run of `results` (pbn.loop.RunResult) overlaid, one colour per
    run (legend: `labels`); written into `out` under the same names as write_figures."""
    if len(results) != len(labels):
        raise ValueError("one label per run")
    out.mkdir(parents=True, exist_ok=True)
    logs = [_decimate(r.log) for r in results]
    colors = [f"C{i % 10}" for i in range(len(results))]
    title = " vs ".join(labels)
    files = []

    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    for r, log, c, lab in zip(results, logs, colors, labels):
        _reference(ax, r.path, "--", 1.0, None, color=c, alpha=0.6)
        _tip(ax, log, c, lab, start=False)
    ax.plot([], [], "k--", lw=1.0, label="reference path (dashed)")
    ax.set_xlabel("x [mm]"), ax.set_ylabel("y [mm]"), ax.set_zlabel("z [mm]")
    ax.set_title(title, fontsize=9), ax.legend(loc="upper left", fontsize=8)
    files.append(_save(fig, out / "path_3d.png"))

    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ok = False
    for r, log, c, lab in zip(results, logs, colors, labels):
        pos, ang = _errors(r, log)
        ok = _error_axes(axs, log["t"], pos, ang, (c, c), lab) or ok
    _finish_errors(fig, axs, results[0].config.sim.metrics_after, title, ok, legend=True)
    files.append(_save(fig, out / "errors.png"))

    fig, axs = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for a, ch in zip(axs, ("y", "z")):
        for r, log, c, lab in zip(results, logs, colors, labels):
            t = log["t"]
            if _has(log[f"v{ch}_ref"]):
                a.plot(t, log[f"v{ch}_ref"], "--", color=c, lw=1.0, alpha=0.8, label=f"{lab}: reference")
            if _has(log[f"v{ch}"]):
                a.plot(t, log[f"v{ch}"], "-", color=c, lw=0.9, label=f"{lab}: realised")
            if _has(log[f"f{ch}"]):
                a.plot(t, log[f"f{ch}"] * r.config.needle.v1, ":", color=c, lw=0.8, alpha=0.7,
                       label=f"{lab}: $f(\\omega)_{ch}\\,v_1$")
        a.set_ylabel(f"$v_{ch}$ [rad/s]"), a.grid(True, alpha=0.3)
        if a.lines:
            a.legend(loc="upper right", fontsize=7)
        else:
            _not_recorded(a, "commands")
    axs[1].set_xlabel("t [s]"), axs[0].set_title(title + ": commands vs references", fontsize=9)
    files.append(_save(fig, out / "commands.png"))

    fig, axs = plt.subplots(2, 2, figsize=(9, 6), sharex=True)
    for i, a in enumerate(axs.flat, start=1):
        for log, c, lab in zip(logs, colors, labels):
            if _has(log[f"S{i}"]):
                a.plot(log["t"], log[f"S{i}"], color=c, lw=1.0, label=lab)
        data = bool(a.lines)
        _bounds(a, results[0].config)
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
    files.append(_save(fig, out / "segments.png"))
    return files


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
