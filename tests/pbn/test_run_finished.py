"""pbn run's end of an insertion (GraphRun._finished): the sim exiting 0 is the end, even when it
exits between the two looks at the processes (seen in CI: 'node sim died with exit code 0' at the
last step); any other exit is a death, named with its code."""

from __future__ import annotations

import pytest

from pbn.config import load_config
from pbn.processes import GraphError
from pbn.run import GraphRun


class _Popen:
    """poll() answers None for the first `running_polls` looks, then the exit code."""

    def __init__(self, code: int, running_polls: int):
        self.code, self.left = code, running_polls
        self.returncode = None

    def poll(self):
        if self.left > 0:
            self.left -= 1
            return None
        self.returncode = self.code
        return self.code


class _Proc:
    def __init__(self, role: str, popen: _Popen):
        self.p, self.role = popen, role
        self.spec = type("Spec", (), {"role": role, "plays": lambda _s, r: r == role})()


def _run(procs) -> GraphRun:
    run = object.__new__(GraphRun)
    run.cfg, run.procs, run.last_t = load_config("config/case1.yaml"), procs, 2.0
    run.sim_proc = procs[0]
    return run


def test_a_sim_that_exits_0_between_the_two_looks_has_finished():
    run = _run([_Proc("sim", _Popen(0, running_polls=1)), _Proc("hlc", _Popen(0, running_polls=99))])
    assert run._finished() is True


def test_a_sim_that_exits_0_has_finished_and_a_running_graph_has_not():
    assert _run([_Proc("sim", _Popen(0, running_polls=0))])._finished() is True
    assert _run([_Proc("sim", _Popen(0, running_polls=99)), _Proc("hlc", _Popen(0, running_polls=99))])._finished() is False


@pytest.mark.parametrize("role, code", [("sim", 1), ("hlc", 0), ("hlc", 1)])
def test_any_other_exit_is_a_death_named_with_its_code(role, code):
    procs = [_Proc("sim", _Popen(code if role == "sim" else 0, running_polls=0 if role == "sim" else 99))]
    if role != "sim":
        procs.append(_Proc(role, _Popen(code, running_polls=0)))
    with pytest.raises(GraphError, match=f"node '{role}' died with exit code {code}"):
        _run(procs)._finished()
