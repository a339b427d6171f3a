"""sweep_<param>.png: per varied parameter (binned), the success rate and boxes of the success
metric, one series per LLC mode side by side."""

from __future__ import annotations

import math
from pathlib import Path

from .spec import Param, SweepSpec
from .summary import mode_column, number


def _bins(rows: list[dict], p: Param):
    """(bin index of each row, bin labels): 6 equal bins of a numeric parameter with more than
    8 values, else one bin per value."""
    import numpy as np

    raw = [r.get(p.column) for r in rows]
    num = [number(v) for v in raw]
    numeric = all(math.isfinite(v) for v in num)
    uniq = sorted(set(num if numeric else raw), key=lambda v: (str(type(v)), v))
    if numeric and len(uniq) > 8:
        edges = np.linspace(min(num), max(num), 7)
        idx = np.clip(np.searchsorted(edges, num, side="right") - 1, 0, 5)
        return idx, [f"{(edges[i] + edges[i + 1]) / 2:.3g}" for i in range(6)]
    pos = {v: i for i, v in enumerate(uniq)}
    idx = np.array([pos[v if not numeric else number(v)] for v in raw])
    return idx, [f"{v:.3g}" if isinstance(v, float) else str(v) for v in uniq]


def _series(rows: list[dict], sel: list[int], idx, nb: int, sp: SweepSpec):
    """(success rate per bin, the metric's finite values per bin) of the rows `sel`."""
    rate, boxes = [], []
    for b in range(nb):
        rs = [rows[i] for i in sel if idx[i] == b]
        ok = [number(r.get(sp.metric)) for r in rs if r["status"] == "ok"]
        rate.append(sum(sp.succeeded(v) for v in ok) / len(rs) if rs else float("nan"))
        boxes.append([v for v in ok if math.isfinite(v)])
    return rate, boxes


def _draw_mode(a1, a2, j: int, n_modes: int, label: str, rate: list, boxes: list) -> None:
    import numpy as np

    width = 0.8 / n_modes
    a1.plot(range(len(rate)), rate, "o-", label=label)
    xs = np.arange(len(boxes)) + (j - (n_modes - 1) / 2) * width
    keep = [(x, b) for x, b in zip(xs, boxes) if b]
    if keep:
        bp = a2.boxplot([b for _, b in keep], positions=[x for x, _ in keep], widths=width * 0.9,
                        patch_artist=True, manage_ticks=False, showfliers=True)
        for patch in bp["boxes"]:
            patch.set_facecolor(f"C{j}")
            patch.set_alpha(0.6)
        a2.plot([], [], "s", color=f"C{j}", label=label)


def _finish(fig, a1, a2, p: Param, labels: list[str], rows: list[dict], sp: SweepSpec, by_mode: bool) -> None:
    for a in (a1, a2):
        a.set_xticks(range(len(labels)))
        a.set_xticklabels(labels, rotation=30)
        a.set_xlabel(p.column + (" (factor of base value)" if p.relative else ""))
        a.grid(alpha=0.3)
    thr = sp.below if sp.below is not None else sp.above
    a1.set_ylabel(f"success rate ({sp.metric} {'<' if sp.below is not None else '>'} {thr:g})")
    a1.set_ylim(-0.05, 1.05)
    a1.legend(title="llc.mode" if by_mode else None)
    a2.set_ylabel(sp.metric)
    a2.axhline(thr, color="k", ls="--", lw=0.8)
    if any(number(r.get(sp.metric)) > 0 for r in rows if r["status"] == "ok"):
        a2.set_yscale("log")
    a2.legend(title="llc.mode" if by_mode else None)
    fig.suptitle(f"sweep: {p.column}")
    fig.tight_layout()


def _figure(rows: list[dict], sp: SweepSpec, p: Param, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    col = mode_column(sp)
    modes = sorted({r.get(col) for r in rows}) if col else [None]
    idx, labels = _bins(rows, p)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    for j, m in enumerate(modes):
        sel = [i for i, r in enumerate(rows) if col is None or r.get(col) == m]
        rate, boxes = _series(rows, sel, idx, len(labels), sp)
        _draw_mode(a1, a2, j, len(modes), str(m if m is not None else "all"), rate, boxes)
    _finish(fig, a1, a2, p, labels, rows, sp, col is not None)
    f = out / f"sweep_{p.column.replace('[rel]', '_rel').replace('.', '_')}.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    return f


def write_figures(rows: list[dict], sp: SweepSpec, out: Path) -> list[Path]:
    """Per varied parameter but llc.mode: success rate and metric boxes vs the parameter (binned),
    one series per LLC mode side by side."""
    col = mode_column(sp)
    return [_figure(rows, sp, p, out) for p in sp.params if p.column != col]
