"""The in-process loop on a true plant apart from the model (the `plant` section), and `pbn sweep`
over its keys."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from pbn.chain import StepChain
from pbn.config import load_config, parse_config
from pbn.loop import COLUMNS, run
from pbn.sweep import parse_spec, plan
from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.needle import project
from pbn_interfaces_py.units import through_metres
from pbn_sim.actuator import SegmentActuator
from pbn_sim.plant_config import CurvatureLayer, PlantConfig

CASE2 = Path(__file__).resolve().parents[2] / "config" / "case2.yaml"


def _cfg(duration: float = 6.0, **plant):
    cfg = load_config(CASE2)
    return dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, duration=duration), plant=PlantConfig(**plant))


def test_a_plant_equal_to_the_model_changes_nothing_bit_for_bit():
    base = run(_cfg()).log
    # every part present but neutral: a layer of scale 1 from 0 mm, the scales 1, no actuator
    same = run(_cfg(layers=(CurvatureLayer(0.0, 1.0),), kmax_scale=1.0)).log
    assert set(base) == set(COLUMNS)
    for c in COLUMNS:
        assert np.array_equal(base[c], same[c], equal_nan=True), c


def test_the_loop_integrates_the_true_curvature_and_the_controllers_keep_the_model():
    cfg = _cfg(kmin_scale=1.15, kmax_scale=1.15, layers=(CurvatureLayer(3.0, 0.85),))
    log = run(cfg).log
    nd = cfg.needle
    efm = nd.efm
    # row k: the realised v at t_k of the offsets held over the period (the logged S, no actuator)
    for k in (50, 250, 400, 550):
        t, S = log["t"][k], [log[f"S{i}"][k] for i in range(1, 5)]
        dy, dz = project(S, nd.offset_ref)
        K = 1.15 * efm.gain_of_offset(dy, dz) * (0.85 if nd.v1 * t >= 3.0 else 1.0)
        assert log["vy"][k] == pytest.approx((K + log["fy"][k]) * dy * nd.v1, rel=1e-12, abs=1e-15)
        assert log["vz"][k] == pytest.approx((K + log["fz"][k]) * dz * nd.v1, rel=1e-12, abs=1e-15)
    # the layer from its depth on: until 3 mm the run is that of the scaled needle alone
    scaled = run(_cfg(kmin_scale=1.15, kmax_scale=1.15)).log
    before, after = log["t"] <= 3.0, log["t"] > 3.0 + 1e-9
    for c in ("x", "y", "z", "psi", "theta", "S1", "S3"):
        assert np.array_equal(log[c][before], scaled[c][before]), c
    moving = after & (np.abs(scaled["vy"]) > 1e-9)
    assert moving.sum() > 200 and np.all(log["vy"][moving] != scaled["vy"][moving])
    assert not np.array_equal(scaled["x"], run(_cfg()).log["x"])  # and the scales made a difference


def test_with_a_lag_the_log_holds_the_realised_offsets_of_the_accepted_targets():
    cfg = _cfg(duration=3.0, actuator_tau=0.05)
    sent = []
    orig = StepChain.step

    def step(self, ns, pose, S):
        out = orig(self, ns, pose, S)
        sent.append(through_metres(out.targets[-1][1]) if out.targets else None)
        return out

    StepChain.step = step
    try:
        log = run(cfg).log
    finally:
        StepChain.step = orig
    sc = cfg.sim
    act = SegmentActuator(sc.dt, tau=0.05, initial=sc.initial_offsets)
    target = tuple(sc.initial_offsets)
    for k, cmd in enumerate(sent):
        if cmd is not None:  # the sim's last line, relative to the last accepted targets
            target = cfg.limits.apply(cmd, target, sc.control_period)[0] or target
        for _ in range(sc.control_every):
            S = act.step(target)
        assert tuple(log[f"S{i}"][k] for i in range(1, 5)) == S
    lagging = [abs(log["S1"][k] - (sent[k] or (0,))[0]) for k in range(len(sent)) if sent[k]]
    assert max(lagging) > 1e-3  # the segments trail the targets


def test_sweep_varies_keys_of_the_plant_section():
    cfg = load_config(CASE2)
    spec = parse_spec({"fixed": {"sim.duration": 2.0, "plant.actuator_tau": 0.02},
                       "grid": {"plant.kmax_scale": [1.0, 1.15], "plant.kmin_scale": {"values": [1.0, 1.1]}},
                       "random": {"n": 2, "seed": 3, "params": {
                           "plant.offset_ref_scale": {"dist": "uniform", "low": 0.9, "high": 1.1}}}})
    runs, invalid = plan(cfg, spec)
    assert len(runs) == 8 and not invalid
    built = [parse_config(r.config) for r in runs]
    assert {(b.plant.kmax_scale, b.plant.kmin_scale) for b in built} == {(1.0, 1.0), (1.0, 1.1), (1.15, 1.0), (1.15, 1.1)}
    assert all(b.plant.actuator_tau == 0.02 and 0.9 <= b.plant.offset_ref_scale <= 1.1 for b in built)
    assert all(b.needle == cfg.needle for b in built)  # the model stays
    # into a layer of a base config that has one, by index
    mm = load_config(CASE2.with_name("case2_mismatch.yaml"))
    runs, _ = plan(mm, parse_spec({"grid": {"plant.layers.0.scale": [0.8, 0.9]}}))
    assert sorted(parse_config(r.config).plant.layers[0].scale for r in runs) == [0.8, 0.9]
    with pytest.raises(ConfigError, match="known keys of 'plant'"):
        plan(cfg, parse_spec({"grid": {"plant.kmax": [0.01]}}))
    # an invalid combination names the spec key
    with pytest.raises(ConfigError) as exc:
        plan(cfg, parse_spec({"grid": {"plant.kmin_scale": [1.5]}}))
    assert exc.value.key == "grid.plant.kmin_scale"


@pytest.mark.graph
def test_the_graph_sim_node_integrates_the_same_true_plant_as_the_loop(tmp_path):
    from graph_helpers import config

    from pbn.run import run_graph

    cfg = config(5.0)
    cfg = dataclasses.replace(cfg, plant=PlantConfig(
        kmin_scale=1.1, kmax_scale=1.15, offset_ref_scale=1.05, layers=(CurvatureLayer(2.0, 0.85),),
        actuator_tau=0.05, actuator_backlash=0.01, actuator_delay=0.005))
    gr = run_graph(cfg, out=tmp_path, quiet=True, figures=False)
    glog = gr.result.log
    assert gr.metrics["graph"]["control_steps"] == 500
    r = run(cfg)
    assert np.array_equal(np.round(r.log["t"] * 1e6), np.round(glog["t"] * 1e6))
    for c in ("x", "y", "z", "S1", "S2", "S3", "S4", "dy", "dz"):
        assert np.max(np.abs(r.log[c] - glog[c])) < 1e-6, c
    for c in ("vy", "vz"):
        assert np.max(np.abs(r.log[c] - glog[c])) < 1e-9, c
    model = run(config(5.0)).log
    # the plant made a difference: to the offsets the segments hold (lag, backlash, delay) and to the
    # tip (far above the 1e-6 mm of the graph's equality above)
    assert min(np.max(np.abs(r.log[c] - model[c])) for c in ("S1", "S2", "S3", "S4")) > 0.1
    assert np.max(np.abs(r.log["z"] - model["z"])) > 1e-3
