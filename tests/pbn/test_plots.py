"""The paper's figures (pbn.plots): equal axes in 3D and in the projections, a magnified view of
the deviation, every error component, labelled bounds with the legend outside the axes, the
segment rates against +-rate_max, shading where the HLC saturates and the allocator limits, PNG
at >= 200 dpi plus PDF, and overlays of runs of different durations said to be so, their RMS
over the common window.

The runs are short in-process Case 1 insertions (dt = 0.01 s, 22 s and 30 s, so that t >= 20 s
is in both); the figures are inspected as matplotlib objects (pbn.plots._save is spied on)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import PolyCollection

from pbn import plots
from pbn.config import load_config
from pbn.loop import run

REPO = Path(__file__).resolve().parents[2]


def case1(duration: float, **llc):
    cfg = load_config(REPO / "config" / "case1.yaml")
    return dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, duration=duration, dt=0.01),
                               llc=dataclasses.replace(cfg.llc, **llc))


@pytest.fixture(scope="module")
def short():
    return run(case1(30.0))  # (the HLC saturates from ~22 s on: where the path takes the curvature)


@pytest.fixture(scope="module")
def longer():
    return run(case1(40.0, mode="pd"))


@pytest.fixture
def drawn(monkeypatch):
    """{figure name: the Figure} of what write_figures / write_overlay_figures draw (not saved)."""
    figs: dict = {}

    def keep(fig, path):
        figs[path.name] = fig
        fig.canvas.draw()  # lay it out, as saving would
        return [path, path.with_suffix(".pdf")]

    monkeypatch.setattr(plots, "_save", keep)
    yield figs
    import matplotlib.pyplot as plt

    for f in figs.values():
        plt.close(f)


def texts(fig) -> str:
    out = [t.get_text() for t in fig.texts]
    for ax in fig.axes:
        out += [ax.get_title(), ax.get_xlabel(), ax.get_ylabel()] + [t.get_text() for t in ax.texts]
        out += [line.get_label() for line in ax.lines]
        leg = ax.get_legend()
        if leg is not None:
            out += [t.get_text() for t in leg.get_texts()]
    if fig._suptitle is not None:
        out.append(fig._suptitle.get_text())
    return " | ".join(out)


def shaded(ax) -> list[str]:
    return [c.get_label() for c in ax.collections if isinstance(c, PolyCollection)]


def test_the_3d_axes_are_equal(short, drawn, tmp_path):
    plots.write_figures(short, tmp_path)
    ax = drawn["path_3d.png"].axes[0]
    spans = np.array([np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim()), np.ptp(ax.get_zlim())])
    box = np.array(ax.get_box_aspect())
    assert np.allclose(box / box.max(), spans / spans.max(), rtol=1e-9)  # one mm is as long on every axis
    assert spans.max() > 100  # the whole 120 mm path


def test_projections_are_equal_and_the_deviation_is_magnified(short, drawn, tmp_path):
    plots.write_figures(short, tmp_path)
    fig = drawn["projections.png"]
    axes = [a for a in fig.axes if a.get_title()]
    assert len(axes) == 6
    for a in axes:
        assert a.get_aspect() == 1.0, a.get_title()
    t = texts(fig)
    assert "x-y, true scale" in t and "x-z, true scale" in t and "y-z, true scale" in t
    mag = [a.get_title() for a in axes if "deviation" in a.get_title()]
    assert len(mag) == 2 and all("x" in m for m in mag)
    factor = float(mag[0].rsplit("x", 1)[1])
    assert factor > 1  # the 0.1 mm-level errors after 20 s are magnified
    assert "cross-track error" in t and "$y_e$ [mm]" in t and "$z_e$ [mm]" in t


def test_every_error_component_is_plotted_with_shading(short, drawn, tmp_path):
    plots.write_figures(short, tmp_path)
    fig = drawn["errors.png"]
    assert len(fig.axes) == 8
    t = texts(fig)
    for name in ("$x_e$", "$y_e$", "$z_e$", r"$\phi_e$", r"$\theta_e$", r"$\psi_e$", "|r| [mm]", "tangent angle [rad]"):
        assert name in t, name
    assert "t $\\geq$ 20 s" in t
    # the components are the HLC's: |(x_e, y_e, z_e)| is the plotted |r|
    full = fig.axes[0::2]
    r = full[0].lines[0].get_ydata()
    comp = np.array([line.get_ydata() for line in full[1].lines if line.get_label().startswith("$")])
    assert comp.shape[0] == 3 and np.allclose(np.linalg.norm(comp, axis=0), r, rtol=1e-12)
    assert "HLC saturated (|v_ref| = Kmax v1)" in shaded(full[0])  # Case 1 saturates after ~22 s
    assert short.log["hlc_sat"].any()


def test_bounds_are_labelled_and_the_legend_is_outside(short, drawn, tmp_path):
    plots.write_figures(short, tmp_path)
    fig = drawn["segments.png"]
    ax = fig.axes[0]
    t = texts(fig)
    assert "$b_{upper}$ = 35 mm" in t and "$b_{lower}$ = 0 mm" in t and "bounds [0, 35] mm" in t
    leg = ax.get_legend()
    renderer = fig.canvas.get_renderer()
    assert leg.get_window_extent(renderer).x0 >= ax.get_window_extent(renderer).x1  # never over the 35 mm line
    assert {f"$S_{i}$" for i in range(1, 5)} <= {line.get_label() for line in ax.lines}
    assert "allocator limited (request not realised)" in shaded(ax) or not np.nansum(short.log["alloc_limited"])


def test_segment_rates_against_the_rate_bound(short, drawn, tmp_path):
    plots.write_figures(short, tmp_path)
    fig = drawn["rates.png"]
    ax = fig.axes[0]
    ys = sorted(line.get_ydata()[0] for line in ax.lines if line.get_linestyle() == ":")
    assert ys == [-2.0, 2.0]
    assert "$\\pm$rate_max = 2 mm/s" in texts(fig)
    rates = [line.get_ydata() for line in ax.lines if line.get_label().startswith("$dS")]
    assert len(rates) == 4 and max(np.nanmax(np.abs(r)) for r in rates) <= 2.0 * (1 + 1e-6)
    cmd = drawn["commands.png"]
    assert "$\\pm K_{max} v_1$ = 0.015 rad/s (HLC bound)" in texts(cmd)
    assert "HLC saturated (|v_ref| = Kmax v1)" in shaded(cmd.axes[0])


def test_png_at_200_dpi_and_pdf(short, tmp_path):
    from PIL import Image

    paths = plots.write_figures(short, tmp_path)
    names = [p.name for p in paths]
    for stem in [f.removesuffix(".png") for f in plots.FIGURES] + ["estimate"]:
        assert f"{stem}.png" in names and f"{stem}.pdf" in names, stem
    for p in paths:
        if p.suffix == ".png":
            dpi = Image.open(p).info["dpi"]
            assert min(dpi) >= 199.5, (p.name, dpi)
        else:
            assert p.read_bytes()[:5] == b"%PDF-", p.name


def test_an_overlay_of_different_durations_says_so_and_uses_a_common_window(short, longer, drawn, tmp_path):
    assert plots.durations_differ([short, longer])
    t0, t1 = plots.common_window([short, longer])
    assert t0 == 20.0 and t1 == pytest.approx(short.log["t"][-1])
    plots.write_overlay_figures([longer, short], ["long", "short"], tmp_path)
    fig = drawn["errors.png"]
    t = texts(fig)
    assert "runs of different durations" in t and "common window [20, 29.99] s" in t
    for r, lab in ((short, "short"), (longer, "long")):
        rms = plots.window_rms(r, t0, t1)["position_error_mm"]
        w = (r.log["t"] >= t0) & (r.log["t"] <= t1 + 1e-9)
        pos, _ = plots._errors(r, r.log)
        assert rms == pytest.approx(np.sqrt(np.mean(pos[w] ** 2)), rel=1e-12)
        assert f"{lab} (RMS |r| {rms:.3g} mm over [20, 29.99] s)" in t
    # the shorter run drawn last (on top), and each run's end marked
    first = fig.axes[0]
    runs = [line for line in first.lines if line.get_label().startswith(("long", "short"))]
    assert [line.get_label().split()[0] for line in runs] == ["long", "short"]
    ends = sorted(line.get_xdata()[0] for line in first.lines if line.get_linestyle() == ":")
    assert ends == pytest.approx([short.log["t"][-1], longer.log["t"][-1]])
    # the shading of several runs: bands at the bottom, not the whole height
    bands = [c for c in first.collections if isinstance(c, PolyCollection)]
    assert bands and all(np.max(p.vertices[:, 1]) < 0.2 for c in bands for p in c.get_paths())


def test_the_same_durations_are_not_flagged(short):
    assert not plots.durations_differ([short, short])
