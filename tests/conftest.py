"""Shared test setup: `tests/` is on sys.path so test modules can import graph_helpers.

Lanes (markers declared in pyproject.toml): `bash tools/test.sh` runs the unit lane,
`-m "not graph and not slow"`; `bash tools/test.sh --all` runs everything (CI).
- `graph`: the test starts OS processes (`pbn run`, node processes, `python -m ...`), an rclpy
  graph that needs DDS discovery, or a dask cluster.
- `slow`: in-process closed loops of the full 120 s insertion.
A module that is wholly one or the other says so with `pytestmark`, a test with
`@pytest.mark.graph` / `@pytest.mark.slow`; a test asking for its own ROS domain (`ros_domain`) is a
graph test.
A test not marked `graph` that starts a Python process or calls rclpy.init fails, naming the fix.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

GRAPH_FIXTURES = {"ros_domain"}


@pytest.hookimpl(tryfirst=True)  # before -m deselects
def pytest_collection_modifyitems(config, items):
    """A test asking for its own ROS domain is a graph test."""
    for item in items:
        if GRAPH_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.graph)


_BIN = os.path.dirname(os.path.abspath(sys.executable))


@pytest.fixture(autouse=True)
def _unit_tests_start_no_graph(request, monkeypatch):
    """Outside the graph lane: no Python (node, `pbn`, dask worker) process, no fork, no rclpy.init."""
    if request.node.get_closest_marker("graph"):
        return

    def refuse(what):
        raise RuntimeError(f"{request.node.nodeid} {what}: mark it graph (@pytest.mark.graph, or pytestmark for a module)")

    real_fork_exec = subprocess._fork_exec

    def fork_exec(args, *rest, **kw):
        exe = os.fsdecode(args[0]) if args else ""
        if os.path.basename(exe).startswith("python") or os.path.dirname(os.path.abspath(exe)) == _BIN:
            refuse(f"starts a process ({' '.join(map(os.fsdecode, args))})")
        return real_fork_exec(args, *rest, **kw)

    import _posixsubprocess
    import rclpy

    monkeypatch.setattr(subprocess, "_fork_exec", fork_exec)
    monkeypatch.setattr(_posixsubprocess, "fork_exec", fork_exec)  # multiprocessing's spawn
    monkeypatch.setattr(os, "fork", lambda: refuse("forks"))
    monkeypatch.setattr(rclpy, "init", lambda *a, **k: refuse("calls rclpy.init (a DDS participant)"))


@pytest.fixture
def ros_domain(monkeypatch):
    """A ROS_DOMAIN_ID of this test's own, localhost discovery only (for tests that start nodes)."""
    from graph_helpers import next_domain

    d = next_domain()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(d))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return d
