"""Shared test setup: `tests/` is on sys.path so test modules can import graph_helpers."""

import pytest


@pytest.fixture
def ros_domain(monkeypatch):
    """A ROS_DOMAIN_ID of this test's own, localhost discovery only (for tests that start nodes)."""
    from graph_helpers import next_domain

    d = next_domain()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(d))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return d
