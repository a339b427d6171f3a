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
