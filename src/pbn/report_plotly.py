"""The interactive figures of `pbn report`'s page (plotly, the `report` extra): the path in 3D with
equal axes, the errors (|r|, x_e, y_e, z_e, the tangent angle, phi_e, theta_e, psi_e), the
commands, the segment offsets and their rates with the bounds, and shading where the HLC
saturated and where the allocator limited. Each run is one legend group: clicking it hides or
shows all its curves; hover gives the values with their units.
"""

from __future__ import annotations

import numpy as np

from .plots import _components, _decimate, _errors, _has, _rates

MAX_POINTS = 2500  # per trace
MAX_SPANS = 150  # shaded spans per run and kind (short gaps merged beyond that)
COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
DASH = ("solid", "dash", "dot")


def _list(a) -> list:
    """A float column as a JSON-able list (NaN -> None: plotly leaves a gap)."""
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, dtype=float)]


class _R:
    def __init__(self, run, label: str, i: int):
        res = run.result
        self.res, self.cfg, self.path, self.label = res, res.config, res.path, label
        self.log = _decimate(res.log, MAX_POINTS)
        self.t = self.log["t"]
        self.pos, self.ang = _errors(res, self.log)
        self.e = _components(res, self.log)
        self.rate = _rates(res, self.log)
        self.color = COLORS[i % len(COLORS)]


def spans(t: np.ndarray, mask, max_spans: int = MAX_SPANS) -> list[tuple[float, float]]:
    """[(t0, t1)] where mask (0/1, NaN unknown) is 1, step-wise (a step lasts to the next one);
    the shortest gaps merged until at most max_spans remain."""
    if mask is None or len(t) == 0:
        return []
    on = np.nan_to_num(np.asarray(mask, dtype=float)) > 0.5
    if not on.any():
        return []
    edges = np.diff(np.concatenate([[0], on.astype(int), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    t_next = np.concatenate([t[1:], [t[-1] + (t[-1] - t[-2] if len(t) > 1 else 0.0)]])
    out = [(float(t[a]), float(t_next[b - 1])) for a, b in zip(starts, ends)]
    while len(out) > max_spans:
        gaps = [out[i + 1][0] - out[i][1] for i in range(len(out) - 1)]
        i = int(np.argmin(gaps))
        out[i:i + 2] = [(out[i][0], out[i + 1][1])]
    return out


SHADES = (("hlc_sat", "rgba(255,127,14,0.13)", "HLC saturated"),
          ("alloc_limited", "rgba(148,103,189,0.10)", "allocator limited"))


def _shade(fig, rs: list[_R]) -> None:
    """Shade, over the whole height (every row), where each run's HLC saturated and its allocator
    limited: one rectangle per span, set at once (plotly's add_vrect is quadratic in the count)."""
    shapes = list(fig.layout.shapes or ())
    for r in rs:
        for key, color, name in SHADES:
            shapes += [{"type": "rect", "xref": "x", "yref": "paper", "x0": a, "x1": b, "y0": 0, "y1": 1,
                        "fillcolor": color, "line": {"width": 0}, "layer": "below", "name": f"{r.label}: {name}"}
                       for a, b in spans(r.t, r.log.get(key))]
    fig.update_layout(shapes=shapes)


def _line(fig, r: _R, x, y, name: str, unit: str, row: int | None = None, dash: str = "solid", show: bool = True,
          color: str | None = None, col: int | None = None):
    import plotly.graph_objects as go

    tr = go.Scatter(x=_list(x), y=_list(y), mode="lines", name=name, legendgroup=r.label, legendgrouptitle_text=r.label,
                    line={"color": color or r.color, "dash": dash, "width": 1.3}, showlegend=show,
                    hovertemplate=f"{name}<br>t = %{{x:.3f}} s<br>%{{y:.5g}} {unit}<extra>{r.label}</extra>")
    if row is None:
        fig.add_trace(tr)
    else:
        fig.add_trace(tr, row=row, col=col or 1)


def _hbound(fig, y: float, text: str, row: int | None = None, col: int | None = None) -> None:
    kw = {} if row is None else {"row": row, "col": col or 1}
    fig.add_hline(y=y, line_dash="dot", line_color="#555", annotation_text=text, annotation_position="top right",
                  annotation_font_size=10, **kw)


def _path(rs: list[_R]):
    import plotly.graph_objects as go

    fig = go.Figure()
    for r in rs:
        if r.path is not None:
            ref = r.path.points(0.0, r.path.length)[::5]
            fig.add_trace(go.Scatter3d(x=_list(ref[:, 0]), y=_list(ref[:, 1]), z=_list(ref[:, 2]), mode="lines",
                                       name="reference path", legendgroup=r.label, legendgrouptitle_text=r.label,
                                       line={"color": "black", "dash": "dash", "width": 3},
                                       hovertemplate="reference<br>x %{x:.3f} mm<br>y %{y:.3f} mm<br>z %{z:.3f} mm"
                                       f"<extra>{r.label}</extra>"))
        if _has(r.log["x"]):
            fig.add_trace(go.Scatter3d(x=_list(r.log["x"]), y=_list(r.log["y"]), z=_list(r.log["z"]), mode="lines",
                                       name="needle tip", legendgroup=r.label, legendgrouptitle_text=r.label,
                                       line={"color": r.color, "width": 4}, customdata=_list(r.t),
                                       hovertemplate="tip at t = %{customdata:.3f} s<br>x %{x:.3f} mm<br>"
                                       f"y %{{y:.3f}} mm<br>z %{{z:.3f}} mm<extra>{r.label}</extra>"))
    fig.update_layout(scene={"aspectmode": "data", "xaxis_title": "x [mm]", "yaxis_title": "y [mm]",
                             "zaxis_title": "z [mm]"}, height=600, margin={"l": 0, "r": 0, "t": 30, "b": 0})
    return fig


def _errors_fig(rs: list[_R]):
    from plotly.subplots import make_subplots

    fig = make_subplots(rows=4, cols=1, shared_xaxes=True, vertical_spacing=0.04)
    for r in rs:
        if _has(r.pos):
            _line(fig, r, r.t, r.pos, "|r|", "mm", 1)
            _line(fig, r, r.t, r.ang, "tangent angle", "rad", 3)
        for (k, name), dash in zip((("xe", "x_e"), ("ye", "y_e"), ("ze", "z_e")), DASH):
            if _has(r.e[k]):
                _line(fig, r, r.t, r.e[k], name, "mm", 2, dash)
        for (k, name), dash in zip((("phi_e", "phi_e"), ("theta_e", "theta_e"), ("psi_e", "psi_e")), DASH):
            if _has(r.e[k]):
                _line(fig, r, r.t, r.e[k], name, "rad", 4, dash)
    _shade(fig, rs)
    after = rs[0].cfg.sim.metrics_after
    for row in range(1, 5):
        fig.add_vline(x=after, line_dash="dashdot", line_color="#999", row=row, col=1)
    fig.update_yaxes(type="log", title_text="|r| [mm]", row=1, col=1)
    fig.update_yaxes(title_text="x_e, y_e, z_e [mm]", row=2, col=1)
    fig.update_yaxes(type="log", title_text="tangent angle [rad]", row=3, col=1)
    fig.update_yaxes(title_text="φ_e, θ_e, ψ_e [rad]", row=4, col=1)
    fig.update_xaxes(title_text="t [s]", row=4, col=1)
    fig.update_layout(height=900, legend={"groupclick": "togglegroup"}, margin={"t": 30})
    return fig


def _commands_fig(rs: list[_R]):
    from plotly.subplots import make_subplots

    fig = make_subplots(rows=2, cols=1, shared_xaxes=True, vertical_spacing=0.06)
    for r in rs:
        for row, ch in ((1, "y"), (2, "z")):
            if _has(r.log[f"v{ch}_ref"]):
                _line(fig, r, r.t, r.log[f"v{ch}_ref"], f"v_{ch} reference (HLC)", "rad/s", row, "dash")
            if _has(r.log[f"v{ch}"]):
                _line(fig, r, r.t, r.log[f"v{ch}"], f"v_{ch} realised", "rad/s", row)
            if _has(r.log[f"f{ch}"]):
                _line(fig, r, r.t, r.log[f"f{ch}"] * r.cfg.needle.v1, f"f(ω)_{ch} v1 disturbance", "rad/s", row, "dot")
    _shade(fig, rs)
    nd = rs[0].cfg.needle
    vmax = nd.kmax * nd.v1
    for row in (1, 2):
        _hbound(fig, vmax, f"+Kmax v1 = {vmax:g} rad/s", row)
        _hbound(fig, -vmax, f"−Kmax v1 = {-vmax:g} rad/s", row)
    fig.update_yaxes(title_text="v_y [rad/s]", row=1, col=1)
    fig.update_yaxes(title_text="v_z [rad/s]", row=2, col=1)
    fig.update_xaxes(title_text="t [s]", row=2, col=1)
    fig.update_layout(height=600, legend={"groupclick": "togglegroup"}, margin={"t": 30})
    return fig


def _segments_fig(rs: list[_R], rates: bool):
    import plotly.graph_objects as go

    fig = go.Figure()
    for r in rs:
        for i, dash in zip(range(1, 5), ("solid", "dash", "dot", "dashdot")):
            y = r.rate[f"S{i}_rate"] if rates else r.log[f"S{i}"]
            if _has(y):
                _line(fig, r, r.t, y, f"dS_{i}/dt" if rates else f"S_{i}", "mm/s" if rates else "mm",
                      dash=dash, color=None if len(rs) > 1 else COLORS[i - 1])
    _shade(fig, rs)
    ac = rs[0].cfg.allocator
    if rates:
        _hbound(fig, ac.rate_max, f"+rate_max = {ac.rate_max:g} mm/s")
        _hbound(fig, -ac.rate_max, f"−rate_max = {-ac.rate_max:g} mm/s")
    else:
        _hbound(fig, ac.b_upper, f"b_upper = {ac.b_upper:g} mm")
        _hbound(fig, ac.b_lower, f"b_lower = {ac.b_lower:g} mm")
    fig.update_layout(height=450, xaxis_title="t [s]", yaxis_title="segment rate [mm/s]" if rates else
                      "segment offset [mm]", legend={"groupclick": "togglegroup"}, margin={"t": 30})
    return fig


def figures(runs: list, labels: list[str]) -> list[tuple[str, object]]:
    """[(title, plotly Figure)] of the runs (pbn.analysis.Run), one legend group per run."""
    rs = [_R(r, lab, i) for i, (r, lab) in enumerate(zip(runs, labels))]
    return [("Path (equal axes)", _path(rs)), ("Tracking error", _errors_fig(rs)),
            ("Commands vs references", _commands_fig(rs)), ("Segment offsets", _segments_fig(rs, rates=False)),
            ("Segment rates", _segments_fig(rs, rates=True))]


def to_div(fig, i: int) -> str:
    """The figure as a <div> and the script that draws it (the library is on the page once)."""
    import plotly.io as pio

    return pio.to_html(fig, full_html=False, include_plotlyjs=False, div_id=f"pbn-plot-{i}",
                       config={"displaylogo": False, "responsive": True})
