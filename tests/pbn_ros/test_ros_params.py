"""Config sections as ROS parameters (pbn_ros.ros_params): declared once, typed, bounded, read-only."""

from __future__ import annotations

import os

import pytest

from graph_helpers import next_domain


@pytest.mark.graph
def test_declared_config_parameters_refuse_changes_at_run_time(monkeypatch):
    """A node reads its config once: setting `limits.rate_max` (or any config parameter) on a
    running node is refused with a reason instead of silently doing nothing (or, from an
    outsider, loosening the last line)."""
    import rclpy
    from rclpy.parameter import Parameter

    from pbn_drivers.limits import LastLineLimits
    from pbn_ros.ros_params import declare_config

    monkeypatch.setitem(os.environ, "ROS_DOMAIN_ID", str(next_domain()))
    monkeypatch.setitem(os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("params_test", context=ctx)
        cfg = declare_config(node, "limits", LastLineLimits)
        (res,) = node.set_parameters([Parameter("limits.rate_max", value=1000.0)])
        assert not res.successful and "read-only" in res.reason.lower(), res
        assert node.get_parameter("limits.rate_max").value == cfg.rate_max
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
