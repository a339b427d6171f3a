"""A finished run whose log lost its end is an error, not short metrics (CI: two graphs on two
cores, a bag that held 1.231 s of a 2 s run, written as that run's metrics)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pbn.config import load_config
from pbn.processes import GraphError
from pbn.run import GraphRun


def _run(record=None, failure=None) -> GraphRun:
    run = object.__new__(GraphRun)
    run.cfg, run.record, run.failure, run.interrupted = load_config("config/case1.yaml"), record, failure, False
    return run


def test_a_log_without_its_end_is_refused_naming_where_and_how_far_it_goes():
    with pytest.raises(GraphError, match=r"the bag r\.mcap holds the steps up to t = 1\.231 s only"):
        _run(Path("r.mcap"))._check_whole({"sim_time_s": 1.231})
    with pytest.raises(GraphError, match="pbn run's monitor holds"):
        _run()._check_whole({"sim_time_s": 119.0})


def test_a_whole_log_and_a_failed_run_pass():
    period = load_config("config/case1.yaml").sim.control_period
    _run()._check_whole({"sim_time_s": 120.0})
    _run()._check_whole({"sim_time_s": 120.0 - period})  # the last period may be cut at sim.duration
    _run(failure="node 'llc' hung")._check_whole({"sim_time_s": 3.0})  # said already, and what ran is written
