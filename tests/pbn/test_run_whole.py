"""A finished run whose log lost its end is an error, not short metrics (CI: two graphs on two
cores, a bag that held 1.231 s of a 2 s run, written as that run's metrics); and a node that
finished waits, bounded, for its readers to have its last messages (pbn_ros.node._wait_acked)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pbn.config import load_config
from pbn.processes import GraphError
from pbn.run import GraphRun
from pbn_ros.node import _wait_acked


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


class _Pub:
    """Acknowledged from the `after`-th look on (never with after=None)."""

    def __init__(self, after):
        self.after, self.looks = after, 0

    def wait_for_all_acked(self, timeout) -> bool:
        assert timeout.nanoseconds == 0  # a look, not a wait: the spin goes on between looks
        self.looks += 1
        return self.after is not None and self.looks >= self.after


class _Node:
    def __init__(self, pubs):
        self.publishers = pubs


class _Executor:
    def __init__(self):
        self.spins = 0

    def spin_once(self, timeout_sec):
        self.spins += 1


def test_waiting_for_acks_spins_between_looks_until_all_are_acknowledged():
    a, b, c = _Pub(1), _Pub(3), _Pub(2)
    ex = _Executor()
    assert _wait_acked([_Node([a, b]), _Node([c])], ex, 5.0)
    assert (a.looks, b.looks, c.looks, ex.spins) == (1, 3, 2, 2)


def test_waiting_for_acks_gives_up_after_its_timeout():
    ex = _Executor()
    assert not _wait_acked([_Node([_Pub(None)])], ex, 0.05) and ex.spins >= 1
