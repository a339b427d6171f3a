"""Real time (`--clock wall`) gives the lockstep result: Case 1 through the graph on the wall
clock ends within 0.05 mm of the same graph in lockstep (`--clock sim`).

The wall-clock run holds the last targets through a late period and pairs each pose with the
newest joint state, so the two are not equal step by step; with few late periods their final
errors agree far inside 0.05 mm. The layout is the one recommended for real time
(docs/design.md, "Real time": the world and the controllers composed), under SCHED_FIFO when
this user may set it (as graph.realtime_priority does on a rig). No timing is asserted here:
late periods and round trips are figures of benchmarks/bench_graph.py --realtime.
"""

from __future__ import annotations

import dataclasses

import pytest

from pbn.processes import check_realtime
from pbn.run import run_graph
from pbn_interfaces_py.errors import ConfigError

from graph_helpers import config

LAYOUT = ("sim+tracker", "estimator+hlc+llc+allocator")


def _fifo() -> int:
    try:
        check_realtime(20)
        return 20
    except ConfigError:
        return 0


@pytest.mark.graph
@pytest.mark.parametrize("duration", [10.0, pytest.param(120.0, marks=pytest.mark.slow)])
def test_wall_clock_case1_ends_where_lockstep_does(tmp_path, duration):
    cfg = config(duration, compose=LAYOUT)
    lock = run_graph(cfg, out=tmp_path / "sim", quiet=True, figures=False).metrics
    wall_cfg = dataclasses.replace(cfg, graph=dataclasses.replace(cfg.graph, realtime_priority=_fifo()))
    wall = run_graph(wall_cfg, out=tmp_path / "wall", quiet=True, figures=False, clock="wall").metrics
    sim = wall["graph"]["diagnostics"]["needle_sim"]
    assert wall["graph"]["failure"] is None and sim["halted"] == 0
    assert sim["step"] == sim["steps"] == round(duration / cfg.sim.dt)  # every period ran
    assert wall["bound_violations"] == 0
    final_wall, final_lock = wall["position_error_mm"]["final"], lock["position_error_mm"]["final"]
    assert abs(final_wall - final_lock) <= 0.05, (final_wall, final_lock, sim["late_periods"])
