"""SafetyConfig and FaultConfig: validation, and the ROS-parameter round trip the nodes use.

(Named test_safety_config.py, not test_config.py: tests/ has no __init__.py files, so two test
modules with the same basename would collide with tests/pbn/test_config.py.)
"""

from __future__ import annotations

import dataclasses

import pytest

from pbn.config import parse_config
from pbn.graph import node_params
from pbn_interfaces_py.errors import ConfigError
from pbn_ros.ros_params import declare_config, params_for
from pbn_interfaces_py.schema import build
from pbn_safety.config import SafetyConfig
from pbn_sim.faults import FaultConfig


def test_defaults():
    s, f = SafetyConfig(), FaultConfig()
    assert s.max_jump_mm == 2.0 and s.quaternion_tol == 1e-3 and s.resume == "manual"
    assert all(lo < hi for lo, hi in zip(s.workspace_min, s.workspace_max))
    assert not f.any
    cfg = parse_config(None)
    assert cfg.safety == s and cfg.faults == f


@pytest.mark.parametrize("cls, section, data, key, text", [
    (SafetyConfig, "safety", {"pose_timout": 0.05}, "safety.pose_timout", "known keys"),
    (SafetyConfig, "safety", {"pose_timeout": 0}, "safety.pose_timeout", "0 < value <= 10"),
    (SafetyConfig, "safety", {"max_jump_mm": "two"}, "safety.max_jump_mm", "a number"),
    (SafetyConfig, "safety", {"max_jump_rad": -0.1}, "safety.max_jump_rad", "0 < value"),
    (SafetyConfig, "safety", {"workspace_min": [0.0, 0.0]}, "safety.workspace_min", "3 items"),
    (SafetyConfig, "safety", {"resume": "sometimes"}, "safety.resume", "manual"),
    (SafetyConfig, "safety", {"workspace_min": [0, 0, 0], "workspace_max": [1, 1, 0]}, "safety.workspace_max",
     "above safety.workspace_min"),
    (FaultConfig, "faults", {"tracker_nan_at": -2.0}, "faults.tracker_nan_at", "-1 <= value"),
    (FaultConfig, "faults", {"tracker_dropout_for": "long"}, "faults.tracker_dropout_for", "a number"),
    (FaultConfig, "faults", {"hang_role": "planner"}, "faults.hang_role", "one of"),
    (FaultConfig, "faults", {"tracker_nan": 1.0}, "faults.tracker_nan", "known keys"),
])
def test_bad_values_name_the_key(cls, section, data, key, text):
    for where in (lambda: build(cls, data, section), lambda: parse_config({section: data})):
        with pytest.raises(ConfigError) as exc:
            where()
        assert exc.value.key == key and text in str(exc.value), str(exc.value)


def test_fault_config_any():
    assert FaultConfig(tracker_jump_at=3.0).any
    assert FaultConfig(tracker_dropout_at=0.0).any
    assert not FaultConfig(tracker_jump_mm=50.0).any


class FakeNode:
    """declare_parameter as rclpy does it with a params file: the file's value wins over the default."""

    def __init__(self, params: dict):
        self.params, self.declared = params, {}

    def declare_parameter(self, name, default, desc):
        self.declared[name] = desc
        return type("P", (), {"value": self.params.get(name, default)})()

    def add_on_set_parameters_callback(self, callback):  # (live parameters: pbn_ros.ros_params)
        self.on_set = callback


@pytest.mark.parametrize("role, section", [("hlc", "safety"), ("llc", "safety"), ("tracker", "faults")])
def test_nodes_receive_their_section_as_ros_params(role, section):
    cfg = parse_config({"safety": {"max_jump_mm": 3.5, "workspace_max": [300.0, 90.0, 80.0]},
                        "faults": {"tracker_jump_at": 2.0, "tracker_jump_mm": 7.0}})
    p = node_params(cfg, role)
    assert params_for(section, getattr(cfg, section)).items() <= p.items()
    node = FakeNode(p)
    got = declare_config(node, section, type(getattr(cfg, section)))
    assert got == getattr(cfg, section)
    assert f"{section}.{dataclasses.fields(got)[0].name}" in node.declared


def test_tracker_gets_no_safety_and_controllers_no_faults():
    cfg = parse_config(None)
    assert not any(k.startswith("faults.") for r in ("hlc", "llc") for k in node_params(cfg, r))
    assert not any(k.startswith("safety.") for k in node_params(cfg, "tracker"))
