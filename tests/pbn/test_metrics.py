"""pbn.metrics.tracking_errors: every row as the per-row definition computes it, bit for bit."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from pbn.config import build_path, load_config
from pbn.loop import run as loop_run
from pbn.metrics import tracking_errors

CONFIG = Path(__file__).resolve().parents[2] / "config"


def per_row(path, log):
    """The definition, one row at a time on the log's own numpy scalars."""
    pos, ang = [], []
    for x, y, z, th, ps, s in zip(log["x"], log["y"], log["z"], log["theta"], log["psi"], log["s"]):
        p, R, _, _ = path.lookup(s)
        pos.append(math.sqrt((x - p[0]) ** 2 + (y - p[1]) ** 2 + (z - p[2]) ** 2))
        tx, ty, tz = math.cos(th) * math.cos(ps), math.cos(th) * math.sin(ps), -math.sin(th)
        ang.append(math.acos(max(-1.0, min(1.0, tx * R[0] + ty * R[3] + tz * R[6]))))
    return np.array(pos), np.array(ang)


def test_a_runs_errors_are_the_definitions():
    cfg = load_config(CONFIG / "case2.yaml")
    cfg = replace(cfg, estimator=replace(cfg.estimator, enabled=False), sim=replace(cfg.sim, duration=5.0))
    res = loop_run(cfg)
    got, want = tracking_errors(res.path, res.log), per_row(res.path, res.log)
    for g, w in zip(got, want):
        assert g.dtype == np.float64 and g.shape == w.shape and np.array_equal(g, w)


def test_random_rows_and_the_clamped_ends():
    """Rows anywhere (before the path's start and past its end too) and the empty log."""
    cfg = load_config(CONFIG / "case1.yaml")
    path = build_path(cfg)
    rng = np.random.default_rng(3)
    n = 4000
    log = {"x": rng.uniform(-10, 130, n), "y": rng.uniform(-30, 30, n), "z": rng.uniform(-30, 30, n),
           "theta": rng.uniform(-1.5, 1.5, n), "psi": rng.uniform(-3, 3, n),
           "s": rng.uniform(path.s_min - 20.0, path.s_max + 20.0, n)}
    for g, w in zip(tracking_errors(path, log), per_row(path, log)):
        assert np.array_equal(g, w)
    empty = {k: np.zeros(0) for k in log}
    assert all(a.shape == (0,) and a.dtype == np.float64 for a in tracking_errors(path, empty))
