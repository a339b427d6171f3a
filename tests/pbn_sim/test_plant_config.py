"""The true plant apart from the model (pbn_sim/plant_config.py, the `plant` section)."""

from __future__ import annotations

import math

import pytest

from pbn.config import RunConfig, parse_config
from pbn.graph import node_params
from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.needle import NeedleParams
from pbn_ros.ros_params import declare_config
from pbn_sim import Disturbance, DisturbanceTerm, NeedlePlant, realised_commands
from pbn_sim.plant_config import CurvatureLayer, IsotropicGain, PlantConfig

NEEDLE = NeedleParams(v1=1.0, kmin=0.0125, kmax=0.015, offset_ref=35.0)
ON_SEGMENT = (0.3, 0.3)   # delta on a segment plane, theta = pi/4: K = Kmax (eq. 16)
ON_AXIS = (0.4, 0.0)      # on an axis plane, theta = 0: K = Kmin


def test_the_defaults_are_the_model_itself():
    pc = PlantConfig()
    assert RunConfig().plant == pc and parse_config({}).plant == pc
    assert pc.true_needle(NEEDLE) is NEEDLE
    plant = pc.plant(NEEDLE)
    assert plant.params is NEEDLE and plant.curvature_scale is None
    f = Disturbance((DisturbanceTerm(channel="z", kind="sin", amp=0.002, omega=0.3),))
    old, new = NeedlePlant(NEEDLE, f), pc.plant(NEEDLE, f)
    x = (1.0, 2.0, -0.5, 0.01, 0.02, 0.03)
    assert new.commands(3.0, 0.2, -0.1) == old.commands(3.0, 0.2, -0.1) == realised_commands(3.0, (0.2, -0.1), NEEDLE, f)
    assert new.step(3.0, x, 0.2, -0.1, 0.001) == old.step(3.0, x, 0.2, -0.1, 0.001)
    assert pc.actuator(0.001, (17.5,) * 4).ideal
    # a section with every default written out is the same config
    explicit = {"kmin_scale": 1.0, "kmax_scale": 1.0, "offset_ref_scale": 1.0, "efm_shape": "sin2", "layers": [],
                "actuator_tau": 0.0, "actuator_backlash": 0.0, "actuator_delay": 0.0}
    assert parse_config({"plant": explicit}) == parse_config({})


def test_kmax_scale_scales_v_on_the_segment_planes_only():
    model = PlantConfig().plant(NEEDLE)
    true = PlantConfig(kmax_scale=1.15).plant(NEEDLE)
    for (vm, vt) in zip(model.commands(0.0, *ON_SEGMENT), true.commands(0.0, *ON_SEGMENT)):
        assert vt == pytest.approx(1.15 * vm, rel=1e-12)
    assert true.commands(0.0, *ON_AXIS) == pytest.approx(model.commands(0.0, *ON_AXIS), rel=1e-15)
    both = PlantConfig(kmin_scale=1.15, kmax_scale=1.15).plant(NEEDLE)
    assert both.commands(0.0, 0.2, -0.3) == pytest.approx([1.15 * v for v in model.commands(0.0, 0.2, -0.3)], rel=1e-12)
    assert both.params.v1 == NEEDLE.v1  # the insertion speed is the stage's, not the tissue's


def test_offset_ref_scale_is_the_true_projection():
    true = PlantConfig(offset_ref_scale=1.25).true_needle(NEEDLE)
    assert true.offset_ref == pytest.approx(43.75) and true.kmax == NEEDLE.kmax


def test_the_isotropic_shape_has_the_mean_gradient_on_every_plane():
    plant = PlantConfig(efm_shape="isotropic", kmax_scale=1.2).plant(NEEDLE)
    assert isinstance(plant._efm, IsotropicGain)
    mean = 0.5 * (NEEDLE.kmin + 1.2 * NEEDLE.kmax)
    for d in (ON_SEGMENT, ON_AXIS, (0.1, 0.5)):
        assert plant.gain(0.0, *d) == pytest.approx(mean, rel=1e-15)


def test_a_layer_scales_the_realised_curvature_from_its_depth_on():
    pc = PlantConfig(layers=(CurvatureLayer(40.0, 0.85), CurvatureLayer(80.0, 1.1)))
    assert [pc.curvature_scale(d) for d in (0.0, 39.999, 40.0, 79.9, 80.0, 500.0)] == [1, 1, 0.85, 0.85, 1.1, 1.1]
    f = Disturbance((DisturbanceTerm(channel="y", kind="const", amp=0.001),))
    model, true = PlantConfig().plant(NEEDLE, f), pc.plant(NEEDLE, f)
    dy, dz = ON_AXIS
    for t in (10.0, 39.99, 40.0, 60.0, 85.0):  # depth = v1 t
        vm, vt = model.commands(t, dy, dz), true.commands(t, dy, dz)
        K = NEEDLE.kmin * pc.curvature_scale(NEEDLE.v1 * t)
        assert vt[0] == pytest.approx((K + 0.001) * dy * NEEDLE.v1, rel=1e-12)  # f is added unscaled (eq. 10)
        assert (vt[0] == vm[0]) == (t < 40.0)
    # the integrated turn rate: psi' = v_y on a flat arc, K scaled from 40 mm of depth on
    x0 = (0.0,) * 6
    for depth, s in ((30.0, 1.0), (45.0, 0.85)):
        x1 = true.step(depth, x0, dy, dz, 0.001)
        assert x1[5] / 0.001 == pytest.approx(s * NEEDLE.kmin * dy * NEEDLE.v1 + 0.001 * dy, rel=1e-6)
    # a caller that halted gives its own depth (the sim node: the arc length inserted)
    assert true.commands(60.0, dy, dz, depth=10.0) == model.commands(60.0, dy, dz)


@pytest.mark.parametrize("section, key, says", [
    ({"layers": [{"from_mm": 50.0, "scale": 0.9}, {"from_mm": 40.0, "scale": 0.8}]}, "plant.layers", "order of depth"),
    ({"layers": [{"from_mm": 40.0, "scale": 0.0}]}, "plant.layers[0].scale", "0 < value <= 10"),
    ({"layers": [{"depth": 40.0}]}, "plant.layers[0].depth", "from_mm, scale"),
    ({"kmin_scale": 1.3}, "plant.kmin_scale", "lower plant.kmin_scale or raise plant.kmax_scale"),
    ({"kmax_scal": 1.1}, "plant.kmax_scal", "known keys of 'plant'"),
    ({"efm_shape": "cosine"}, "plant.efm_shape", "'sin2', 'isotropic'"),
    ({"actuator_tau": -0.1}, "plant.actuator_tau", "0 <= value <= 10 s"),
    ({"actuator_delay": 0.0001}, "plant.actuator_delay", "at least half a plant step"),
])
def test_validation_names_the_key_and_the_fix(section, key, says):
    with pytest.raises(ConfigError) as exc:
        parse_config({"plant": section})
    assert exc.value.key == key and says in str(exc.value), str(exc.value)


class FakeNode:
    """declare_parameter as rclpy does with a params file: the file's value wins."""

    def __init__(self, params: dict):
        self.params = params

    def declare_parameter(self, name, default, desc):
        return type("P", (), {"value": self.params.get(name, default)})()

    def add_on_set_parameters_callback(self, callback):  # (live parameters: pbn_ros.ros_params)
        self.on_set = callback


def test_the_sim_node_gets_the_same_plant_as_ros_parameters():
    cfg = parse_config({"plant": {"kmax_scale": 1.15, "efm_shape": "isotropic", "actuator_tau": 0.05,
                                  "layers": [{"from_mm": 40.0, "scale": 0.85}, {"from_mm": 90.0, "scale": 1.05}]}})
    p = node_params(cfg, "sim")
    assert "plant.layers_yaml" in p and "plant.actuator_tau" in p
    assert declare_config(FakeNode(p), "plant", PlantConfig) == cfg.plant
    assert not any(k.startswith("plant.") for r in ("hlc", "llc", "allocator", "estimator") for k in node_params(cfg, r))


def test_the_mismatch_scenario_loads():
    from pbn.config import load_config
    from pathlib import Path

    cfg = load_config(Path(__file__).resolve().parents[2] / "config" / "case2_mismatch.yaml")
    base = load_config(Path(__file__).resolve().parents[2] / "config" / "case2.yaml")
    assert cfg.needle == base.needle and cfg.hlc == base.hlc and cfg.llc == base.llc  # the controllers' model
    true = cfg.plant.true_needle(cfg.needle)
    assert true.kmax == pytest.approx(1.15 * base.needle.kmax) and true.kmin == pytest.approx(1.15 * base.needle.kmin)
    assert cfg.plant.curvature_scale(40.0) == 0.85 and cfg.plant.actuator_tau == 0.05
    assert math.isclose(cfg.plant.curvature_scale(39.0), 1.0)
