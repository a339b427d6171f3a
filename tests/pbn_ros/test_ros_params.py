"""Config sections as ROS parameters (pbn_ros.ros_params): declared once, typed, bounded; live
gains writable through rclpy's own parameter API, everything else refused with its reason."""

from __future__ import annotations

import os

import pytest

from graph_helpers import next_domain


@pytest.fixture
def rclpy_node(monkeypatch):
    import rclpy

    monkeypatch.setitem(os.environ, "ROS_DOMAIN_ID", str(next_domain()))
    monkeypatch.setitem(os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("params_test", context=ctx)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


@pytest.mark.graph
def test_declared_config_parameters_refuse_changes_at_run_time(rclpy_node):
    """A node reads its config once: setting `limits.rate_max` (or any config parameter that is
    not live) on a running node is refused with a reason instead of silently doing nothing (or,
    from an outsider, loosening the last line)."""
    from rclpy.parameter import Parameter

    from pbn_drivers.limits import LastLineLimits
    from pbn_ros.ros_params import declare_config

    node = rclpy_node
    cfg = declare_config(node, "limits", LastLineLimits)
    (res,) = node.set_parameters([Parameter("limits.rate_max", value=1000.0)])
    assert not res.successful and "limits.rate_max is read-only" in res.reason, res
    assert "read once when the node starts" in res.reason  # why, and what to do instead
    assert node.get_parameter("limits.rate_max").value == cfg.rate_max


@pytest.mark.graph
def test_a_live_gain_set_through_rclpy_is_validated_stored_and_handed_over(rclpy_node):
    from rclpy.parameter import Parameter

    from pbn_hlc.config import HLCConfig
    from pbn_ros.ros_params import declare_config

    node, handed = rclpy_node, []
    declare_config(node, "hlc", HLCConfig, on_change=handed.append)
    (ok,) = node.set_parameters([Parameter("hlc.kb", value=2.0)])
    assert ok.successful and node.get_parameter("hlc.kb").value == 2.0 and handed == [HLCConfig(kb=2.0)]
    (bad,) = node.set_parameters([Parameter("hlc.kb", value=-1.0)])
    assert not bad.successful and bad.reason == "config key 'hlc.kb': got -1.0; allowed: 0 < value 1/s"
    (typed,) = node.set_parameters([Parameter("hlc.kb", value=2)])  # an integer: rclpy's own type check
    assert not typed.successful and "type" in typed.reason.lower()
    assert node.get_parameter("hlc.kb").value == 2.0 and len(handed) == 1
    (fixed,) = node.set_parameters([Parameter("hlc.printed_signs", value=True)])
    assert not fixed.successful and "hlc.printed_signs is read-only" in fixed.reason
