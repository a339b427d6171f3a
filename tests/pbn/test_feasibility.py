"""pbn.feasibility: a true needle that cannot bend as much as the path asks is infeasible (issue 14)."""

from __future__ import annotations

import dataclasses

import pytest

from pbn.config import build_path, load_config
from pbn.feasibility import feasibility
from pbn_sim.plant_config import CurvatureLayer

from graph_helpers import ROOT

CFG = load_config(ROOT / "config/case1.yaml")
PATH = build_path(CFG)


def _plant(**kw):
    return dataclasses.replace(CFG, plant=dataclasses.replace(CFG.plant, **kw))


def test_the_model_itself_is_feasible_with_the_margin_check_curvature_leaves():
    f = feasibility(CFG, PATH)
    K, at = PATH.max_curvature()
    assert f["feasible"] and f["curvature_demand"] == pytest.approx(K / CFG.needle.kmax)
    assert f["at_mm"] == pytest.approx(at)


@pytest.mark.parametrize("scale, feasible", [(0.96, True), (0.94, False)])
def test_a_weaker_true_kmax_is_infeasible_below_the_paths_need(scale, feasible):
    assert feasibility(_plant(kmax_scale=scale), PATH)["feasible"] is feasible


def test_a_soft_layer_counts_only_where_it_lies():
    deep = feasibility(_plant(layers=(CurvatureLayer(110.0, 0.9),)), PATH)  # after the peaks
    early = feasibility(_plant(layers=(CurvatureLayer(20.0, 0.9),)), PATH)  # over the s = 30 mm peak
    assert deep["feasible"] and not early["feasible"] and 20.0 <= early["at_mm"] <= 40.0


def test_the_isotropic_shape_has_only_the_mean_gradient():
    f = feasibility(_plant(efm_shape="isotropic"), PATH)
    assert f["curvature_demand"] == pytest.approx(PATH.max_curvature()[0] / CFG.needle.efm.mean)


# ---------------------------------------------------------------- the segments' reach, disturbance included
import math  # noqa: E402

import numpy as np  # noqa: E402

from pbn.feasibility import reach  # noqa: E402
from pbn_interfaces_py.needle import B  # noqa: E402
from pbn_sim import Disturbance  # noqa: E402


def _case1_run():
    import pbn_fast
    return pbn_fast.run(CFG)


def test_the_offsets_a_follower_needs_are_the_nominal_runs_own():
    """Once the approach is over (~55 s), the nominal Case 1 run's realised projected offsets are
    the ones the reach asks at the tip's depth, to 0.02 (of |delta| ~ 0.5-1), up to 110 s (from
    there the segments reach their bounds and the tip lags the path: 0.04 at 115 s)."""
    from pbn.feasibility import body_curvatures, offsets_needed
    res = _case1_run()
    log, plant = res.log, CFG.plant.plant(CFG.needle, CFG.disturbance)
    S = np.stack([log[f"S{i}"] for i in range(1, 5)])
    real = B @ S / CFG.needle.offset_ref
    for t in np.arange(55.0, 110.1, 5.0):
        i = int(np.searchsorted(log["t"], t))
        s = float(log["s"][i])
        k1, k2 = np.interp(s, PATH.s, PATH.k1), np.interp(s, PATH.s, PATH.k2)
        dy, dz = offsets_needed(CFG, plant, s, *body_curvatures(CFG, k1, k2))
        assert abs(dy - real[0, i]) <= 0.02 and abs(dz - real[1, i]) <= 0.02, (t, (dy, dz), real[:, i])


def test_without_a_disturbance_the_reach_is_the_isotropic_gradients():
    """Isotropic K, no disturbance, no roll error: delta = k / K, so the demand is
    max (|k1| + |k2|) offset_ref / (K sqrt(2) (b_upper - b_lower))."""
    sim = dataclasses.replace(CFG.sim, initial_error=(0.0,) * 6)
    cfg = dataclasses.replace(_plant(efm_shape="isotropic"), disturbance=Disturbance(), sim=sim)
    r = reach(cfg, PATH)
    s = np.arange(0.0, PATH.length + 1e-9, 0.5)
    k = np.abs(np.interp(s, PATH.s, PATH.k1)) + np.abs(np.interp(s, PATH.s, PATH.k2))
    span = math.sqrt(2.0) * (CFG.allocator.b_upper - CFG.allocator.b_lower)
    want = float(np.max(k)) * CFG.needle.offset_ref / (CFG.needle.efm.mean * span)
    assert r.demand == pytest.approx(want, rel=1e-12) and (r.demand <= 1.0) == (r.shortfall_mm == 0.0)


def test_a_larger_disturbance_asks_more_reach_and_leaves_a_larger_shortfall():
    got = [reach(dataclasses.replace(CFG, disturbance=dataclasses.replace(CFG.disturbance, scale=x)), PATH)
           for x in (0.5, 1.0, 1.5, 2.0)]
    assert all(a.demand < b.demand and a.shortfall_mm < b.shortfall_mm for a, b in zip(got, got[1:]))
    assert got[0].demand <= 1.0 and got[0].shortfall_mm == 0.0 and got[-1].shortfall_mm > 0.1


def test_a_gradient_the_disturbance_cancels_is_out_of_reach_without_an_error():
    """f_y = -K everywhere: the y channel cannot bend at all; the demand is infinite, the shortfall finite."""
    from pbn_sim.disturbance import DisturbanceTerm
    cfg = dataclasses.replace(_plant(efm_shape="isotropic"),
                              disturbance=Disturbance((DisturbanceTerm("y", "const", -CFG.needle.efm.mean),)))
    r = reach(cfg, PATH)
    assert math.isinf(r.demand) and math.isfinite(r.shortfall_mm) and r.shortfall_mm > 0.1
