"""Live parameters on the ROS side (pbn_ros.ros_params.LiveSections), on a stand-in node: a set of
a live gain is validated like a config file and handed over; out-of-range values, read-only
fields and sections without a consumer are refused with a reason; nothing else is touched.
No DDS: the callback is what the node's /set_parameters service runs."""

from __future__ import annotations

import pytest
from rclpy.parameter import Parameter

from pbn_allocator.config import AllocatorConfig
from pbn_hlc.config import HLCConfig
from pbn_llc.config import LLCConfig
from pbn_interfaces_py.step_params import StepParams
from pbn_ros.ros_params import LOCKED_WHY, LiveSections, declare_config, live_if


class _Logger:
    def __init__(self):
        self.lines: list[str] = []

    def info(self, text: str) -> None:
        self.lines.append(text)


class FakeNode:
    """What declare_config uses of an rclpy node: parameters, the on-set callbacks, a logger."""

    def __init__(self):
        self.params: dict = {}
        self.descriptors: dict = {}
        self.callbacks: list = []
        self.logger = _Logger()

    def declare_parameter(self, name, value, desc):
        for cb in self.callbacks:  # rclpy runs the on-set callbacks on a declaration too
            assert cb([Parameter(name, value=value)]).successful
        self.params[name], self.descriptors[name] = value, desc
        return Parameter(name, value=value)

    def add_on_set_parameters_callback(self, cb):
        self.callbacks.append(cb)

    def set(self, name, value):
        (cb,) = self.callbacks
        res = cb([Parameter(name, value=value)])
        if res.successful:
            self.params[name] = value
        return res

    def get_logger(self):
        return self.logger

    def get_name(self):
        return "fake"


@pytest.fixture
def node():
    n = FakeNode()
    n.handed = []
    n.hlc = declare_config(n, "hlc", HLCConfig, on_change=n.handed.append)
    n.llc = declare_config(n, "llc", LLCConfig)  # no consumer: every llc.* is read-only here
    return n


def test_one_callback_for_every_section_and_live_descriptors_say_so(node):
    assert len(node.callbacks) == 1 and isinstance(getattr(node, LiveSections.ATTR), LiveSections)
    assert "live" in node.descriptors["hlc.kb"].additional_constraints
    assert "read-only" in node.descriptors["hlc.saturate"].additional_constraints
    assert "read-only" in node.descriptors["llc.kp"].additional_constraints  # no consumer on this node


def test_a_live_gain_is_validated_handed_over_and_logged_old_to_new(node):
    res = node.set("hlc.kb", 2.0)
    assert res.successful, res.reason
    (cfg,) = node.handed
    assert cfg == HLCConfig(kb=2.0) and cfg.kc == node.hlc.kc
    assert any("hlc.kb 15.0 -> 2.0" in line for line in node.logger.lines)
    assert node.set("hlc.kb", 2.0).successful and len(node.handed) == 1  # the same value: nothing new
    assert node.set("hlc.kc", 3.0).successful
    assert node.handed[-1] == HLCConfig(kb=2.0, kc=3.0)  # merged into the current section, not the start


def test_an_out_of_range_value_is_refused_with_the_config_files_message(node):
    res = node.set("hlc.kb", -1.0)
    assert not res.successful
    assert "hlc.kb" in res.reason and "0 < value 1/s" in res.reason  # schema.describe_range, as in a config
    assert node.handed == []


def test_a_read_only_field_is_refused_saying_why(node):
    res = node.set("hlc.saturate", False)
    assert not res.successful and "hlc.saturate is read-only" in res.reason
    assert "read once when the node starts" in res.reason and "set it in the config" in res.reason
    res = node.set("llc.kp", 1.0)  # live in the config, but this node applies no llc.* change
    assert not res.successful and "llc.kp is read-only" in res.reason and "does not apply changes" in res.reason
    assert node.handed == []


def test_a_live_parameters_range_is_checked_by_the_schema_with_its_message():
    n = FakeNode()
    declare_config(n, "llc", LLCConfig, on_change=lambda c: None)
    assert not n.descriptors["llc.deriv_tau"].floating_point_range  # (rclpy would refuse first, in its words)
    assert "0 <= value <= 10 s" in n.descriptors["llc.deriv_tau"].additional_constraints
    res = n.set("llc.deriv_tau", 20.0)
    assert not res.successful and res.reason == "config key 'llc.deriv_tau': got 20.0; allowed: 0 <= value <= 10 s"
    assert n.descriptors["llc.n_rbf"].integer_range[0].to_value == 1000  # read-only ones keep theirs


def test_cross_field_checks_hold_at_run_time_too():
    n = FakeNode()
    handed = []
    declare_config(n, "allocator", AllocatorConfig, on_change=handed.append)
    res = n.set("allocator.neutral", 50.0)  # in its own range, outside [b_lower, b_upper] = [0, 35]
    assert not res.successful and "allocator.neutral (50.0) must lie in [b_lower, b_upper]" in res.reason
    res = n.set("allocator.weights", [1.0, 2.0, 1.0, 1.0])
    assert res.successful and handed[-1].weights == (1.0, 2.0, 1.0, 1.0)
    res = n.set("allocator.weights", [1.0, 2.0])
    assert not res.successful and "exactly 4 items" in res.reason


def test_unknown_names_pass_untouched(node):
    (cb,) = node.callbacks
    assert cb([Parameter("use_sim_time", value=True)]).successful


def test_a_run_that_locks_its_gains_refuses_a_live_gain_saying_why():
    n = FakeNode()
    handed = []
    for live_gains in (False,):
        cb = live_if(n, StepParams(live_gains=live_gains), handed.append)
        assert cb is None
    declare_config(n, "hlc", HLCConfig, on_change=cb)
    res = n.set("hlc.kb", 2.0)
    assert not res.successful and "graph.live_gains: false" in res.reason and LOCKED_WHY in res.reason
    assert handed == [] and n.params["hlc.kb"] == HLCConfig().kb


def test_a_run_with_live_gains_hands_the_callback_through():
    n = FakeNode()
    cb = live_if(n, StepParams(), print)
    assert cb is print and LiveSections.of(n).locked == ""
