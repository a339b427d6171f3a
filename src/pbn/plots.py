"""Figures of a run, equivalent to the paper's Fig. 5-12 (PNG, matplotlib Agg; no display needed).

    path_3d.png      Fig. 5:  reference path vs needle tip in 3D
    errors.png       Fig. 6:  position and angle error over time (log scale, zoom on t >= 20 s)
    commands.png     Fig. 7/8/10/11: v_y, v_z vs references, with the disturbances f_y, f_z
    segments.png     Fig. 9/12: segment offsets S_1..S_4 with the bounds
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .metrics import tracking_errors  # noqa: E402


def _decimate(log: dict, n: int = 4000) -> dict:
    step = max(1, len(log["t"]) // n)
    return {k: v[::step] for k, v in log.items()}


def write_figures(result, out: Path) -> list[Path]:
    """Write the four PNG figures of `result` into `out`; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    cfg, path = result.config, result.path
    log = _decimate(result.log)
    t = log["t"]
    title = f"{cfg.name} — LLC {cfg.llc.mode}"
    files = []

    fig = plt.figure(figsize=(7, 5.5))
    ax = fig.add_subplot(projection="3d")
    ref = path.points(0.0, path.length)
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=1.5, label="reference path")
    ax.plot(log["x"], log["y"], log["z"], "C0", lw=1.2, label="needle tip")
    ax.scatter([log["x"][0]], [log["y"][0]], [log["z"][0]], c="C3", s=20, label="tip start")
    ax.set_xlabel("x [mm]"), ax.set_ylabel("y [mm]"), ax.set_zlabel("z [mm]")
    ax.set_title(title), ax.legend(loc="upper left")
    files.append(_save(fig, out / "path_3d.png"))

    pos, ang = (log["pos_err"], log["ang_err"]) if "pos_err" in log else tracking_errors(path, log)
    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    axs[0].semilogy(t, np.maximum(pos, 1e-6), "C0")
    axs[0].axvline(cfg.sim.metrics_after, color="0.6", ls=":", lw=1)
    axs[0].set_ylabel("position error |r| [mm]")
    axs[1].semilogy(t, np.maximum(ang, 1e-7), "C1")
    axs[1].set_ylabel("angle error [rad]"), axs[1].set_xlabel("t [s]")
    axs[0].set_title(title + ": tracking error")
    for a in axs:
        a.grid(True, which="both", alpha=0.3)
    files.append(_save(fig, out / "errors.png"))

    fig, axs = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for a, ch in zip(axs, ("y", "z")):
        a.plot(t, log[f"v{ch}_ref"], "k--", lw=1.2, label=f"$v_{ch}$ reference (HLC)")
        a.plot(t, log[f"v{ch}"], "C0", lw=1.0, label=f"$v_{ch}$ realised")
        a.plot(t, log[f"f{ch}"] * cfg.needle.v1, "C3", lw=0.8, alpha=0.7,
               label=f"$f(\\omega)_{ch}\\,v_1$ disturbance")
        a.set_ylabel(f"$v_{ch}$ [rad/s]"), a.grid(True, alpha=0.3), a.legend(loc="upper right", fontsize=8)
    axs[1].set_xlabel("t [s]"), axs[0].set_title(title + ": commands vs references")
    files.append(_save(fig, out / "commands.png"))

    fig, ax = plt.subplots(figsize=(8, 4))
    for i in range(1, 5):
        ax.plot(t, log[f"S{i}"], lw=1.2, label=f"$S_{i}$")
    ac = cfg.allocator
    for b in (ac.b_lower, ac.b_upper):
        ax.axhline(b, color="0.5", ls=":", lw=1)
    ax.set_xlabel("t [s]"), ax.set_ylabel("segment offset [mm]"), ax.grid(True, alpha=0.3)
    ax.set_title(title + ": segment offsets"), ax.legend(ncol=4, fontsize=8)
    files.append(_save(fig, out / "segments.png"))
    return files


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
