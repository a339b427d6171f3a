"""The true plant apart from the model (the `plant` section, pbn_sim.plant_config): each kernel
against its core on random inputs, bit for bit, and whole runs (config/case2_mismatch.yaml, each
plant field alone) against pbn.loop.run, every log column to 1e-9 (bit for bit but where the
LLC's RBFs meet numpy's SIMD exp, which differs from libm's in the last bit for ~5 % of
arguments on AVX-512 machines: test_fast_runs.test_llc_readings_case2_mismatch)."""

from __future__ import annotations

import random
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import pbn_fast
from pbn.config import load_config
from pbn.loop import COLUMNS, run as loop_run
from pbn_fast import kernels as K
from pbn_fast import layout as L
from pbn_fast.pack import _sim, pack_layers, pack_terms
from pbn_hlc.path import paper_path
from pbn_sim.plant_config import CurvatureLayer, PlantConfig

from test_fast_runs import TOL, assert_same_run, case

CONFIG = Path(__file__).resolve().parents[2] / "config"
CFG = load_config(CONFIG / "case2.yaml")
PATH = paper_path(120.0)
SETTINGS = settings(max_examples=150, deadline=None)
floats = lambda lo, hi: st.floats(lo, hi, allow_nan=False, allow_infinity=False)  # noqa: E731
state = st.tuples(floats(-50, 150), floats(-20, 20), floats(-20, 20), floats(-0.5, 0.5), floats(-1.2, 1.2),
                  floats(-1.2, 1.2))

LAYERS = (CurvatureLayer(20.0, 0.8), CurvatureLayer(40.0, 1.3), CurvatureLayer(70.5, 0.6))
PLANTS = {
    "kmin_scale": {"kmin_scale": 0.9},
    "kmax_scale": {"kmax_scale": 1.2},
    "offset_ref_scale": {"offset_ref_scale": 1.25},
    "isotropic": {"efm_shape": "isotropic"},
    "layers": {"layers": LAYERS},
    "actuator_tau": {"actuator_tau": 0.05},
    "actuator_backlash": {"actuator_backlash": 0.2},
    "actuator_delay": {"actuator_delay": 0.012},
}


def with_plant(cfg, **plant):
    return replace(cfg, plant=replace(cfg.plant, **plant))


def sp_of(cfg) -> np.ndarray:
    return _sim(cfg, PATH)


# ---------------------------------------------------------------- components
@SETTINGS
@given(st.lists(floats(0.0, 130.0), min_size=0, max_size=5, unique=True), floats(-10.0, 140.0),
       st.randoms(use_true_random=False))
def test_layer_scale(depths, depth, rnd):
    depths = sorted(depths)
    pc = PlantConfig(layers=tuple(CurvatureLayer(d, rnd.uniform(0.1, 3.0)) for d in depths))
    lay = pack_layers(replace(CFG, plant=pc))
    assert K.layer_scale(lay, depth) == pc.curvature_scale(depth)
    for d in depths:  # on a layer's boundary: the layer (bisect_right)
        assert K.layer_scale(lay, d) == pc.curvature_scale(d)


@pytest.mark.parametrize("plant", [{}, *PLANTS.values(), {"kmin_scale": 1.1, "kmax_scale": 1.3, "layers": LAYERS,
                                                          "efm_shape": "isotropic"}],
                         ids=["model", *PLANTS, "all"])
@settings(max_examples=60, deadline=None)
@given(x=state, dy=floats(-1.0, 1.0), dz=floats(-1.0, 1.0), t=floats(0.0, 120.0),
       h=st.sampled_from([1e-3, 1e-2]))
def test_plant_gain_and_step(plant, x, dy, dz, t, h):
    cfg = with_plant(CFG, **plant)
    ref = cfg.plant.plant(cfg.needle, cfg.disturbance)
    sp, lay, terms = sp_of(cfg), pack_layers(cfg), pack_terms(cfg)
    Kg = K.plant_gain(sp, lay, t, dy, dz)
    assert Kg == ref.gain(t, dy, dz)
    fy, fz = K.disturbance(terms, t)
    assert (fy, fz) == cfg.disturbance(t)
    try:
        want = ref.step(t, x, dy, dz, h)
    except Exception:  # noqa: BLE001 - the pitch limit: the kernel's caller checks it
        return
    assert K.plant_step_k(sp[L.V_V1], Kg, terms, t, x, dy, dz, h, fy, fz) == want


@pytest.mark.parametrize("act", [{}, {"actuator_tau": 0.05}, {"actuator_backlash": 0.3},
                                 {"actuator_delay": 0.004}, {"actuator_delay": 0.001},
                                 {"actuator_tau": 0.02, "actuator_backlash": 0.1, "actuator_delay": 0.003}],
                         ids=["ideal", "tau", "backlash", "delay4", "delay1", "all"])
def test_actuator_step(act):
    """SegmentActuator.step over a random walk of targets with reversals, step for step."""
    cfg = with_plant(CFG, **act)
    sp = sp_of(cfg)
    S0 = (17.5, 16.0, 18.0, 17.0)
    ref = cfg.plant.actuator(cfg.sim.dt, S0)
    line, state = np.zeros((max(1, int(sp[L.U_DELAY])), 4)), np.zeros(9)
    K.actuator_reset(line, state, S0)
    rnd = random.Random(3)
    targets = list(S0)
    for _ in range(2000):
        targets = [v + rnd.uniform(-0.02, 0.02) for v in targets]
        T = tuple(targets)
        assert K.actuator_step(sp, line, state, T) == ref.step(T)


# ---------------------------------------------------------------- whole runs
def test_case2_mismatch_20s():
    cfg = load_config(CONFIG / "case2_mismatch.yaml")
    assert_same_run(replace(cfg, estimator=replace(cfg.estimator, enabled=False),
                            sim=replace(cfg.sim, duration=60.0)), tol=TOL)


@pytest.mark.parametrize("plant", list(PLANTS.values()), ids=list(PLANTS))
def test_each_plant_field_alone(plant):
    assert_same_run(with_plant(case("case2", 45.0), **plant), tol=TOL)


def test_plant_with_ideal_llc_and_noise():
    """llc.mode ideal (the actuator still steps toward the initial targets), a noisy tracker."""
    cfg = with_plant(case("case1", 10.0, tracker_noise_mm=0.01, seed=5), actuator_tau=0.05, actuator_delay=0.002,
                     kmax_scale=1.1)
    assert_same_run(cfg, tol=TOL)
    assert_same_run(replace(cfg, llc=replace(cfg.llc, mode="ideal")), tol=TOL)


def test_a_bad_true_plant_raises_as_the_loop_does():
    """The true Kmin above the true Kmax: ConfigError in both (a batch returns it)."""
    cfg = with_plant(case("case1", 1.0), kmin_scale=1.5)
    with pytest.raises(Exception) as ref:
        loop_run(cfg)
    with pytest.raises(type(ref.value)):
        pbn_fast.run(cfg)
    got = pbn_fast.run_batch([cfg, case("case1", 1.0)], errors="return")
    assert isinstance(got[0], type(ref.value)) and got[1].log["t"].shape == (100,)


def test_batch_of_plants_equals_the_loop():
    """Needles on different true plants (layers of different lengths) in one batch."""
    cfgs = [with_plant(case("case2", 8.0), **p) for p in PLANTS.values()]
    for cfg, got in zip(cfgs, pbn_fast.run_batch(cfgs, threads=2)):
        ref = loop_run(cfg)
        for c in COLUMNS[:24]:
            assert np.array_equal(got.log[c], ref.log[c]), (cfg.plant, c)


@pytest.mark.slow
def test_case2_mismatch_full_length():
    cfg = load_config(CONFIG / "case2_mismatch.yaml")
    assert_same_run(replace(cfg, estimator=replace(cfg.estimator, enabled=False)), tol=TOL)
