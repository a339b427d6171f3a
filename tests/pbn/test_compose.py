"""graph.compose (several roles in one process) and graph.realtime_priority (SCHED_FIFO)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from pbn.config import GraphConfig
from pbn.graph import node_specs
from pbn.loop import run
from pbn.metrics import tracking_errors
from pbn.run import check_realtime, run_graph
from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import build

from graph_helpers import config, gone, pids, read_until, start_pbn_run


@pytest.mark.parametrize(("compose", "why"), [
    (("hlc",), "groups of 2 or more roles"),
    (("hlc+planner",), "among sim, tracker"),
    (("hlc+llc", "llc+allocator"), "'llc' is in two"),
    (("hlc+hlc",), "'hlc' is in two"),
])
def test_compose_groups_are_validated(compose, why):
    with pytest.raises(ConfigError, match="graph.compose") as e:
        GraphConfig(compose=compose)
    assert why in str(e.value)


def test_an_external_role_cannot_be_composed():
    with pytest.raises(ConfigError, match="'sim' is in graph.external"):
        GraphConfig(compose=("sim+tracker",), external=("sim",))


def test_processes_group_roles_in_start_order():
    g = GraphConfig(compose=("allocator + hlc+llc",), external=("safety",))
    assert g.processes(skip=("estimator",)) == [("sim",), ("tracker",), ("hlc", "llc", "allocator")]
    assert g.processes() == [("sim",), ("tracker",), ("estimator",), ("hlc", "llc", "allocator")]
    assert GraphConfig().processes() == [(r,) for r in ("sim", "tracker", "estimator", "hlc", "llc", "allocator",
                                                       "safety")]


def test_a_composed_process_is_the_container_with_each_role_s_own_params(tmp_path):
    cfg = config(1.0, compose=("hlc+llc+allocator",))
    specs = node_specs(cfg, tmp_path)
    assert [s.role for s in specs] == ["sim", "tracker", "estimator", "hlc+llc+allocator", "safety"]
    c = specs[3]
    assert c.argv[1:4] == ("-u", "-m", "pbn_ros.container")
    assert c.argv[4:] == tuple(f"pbn_{r}.node={tmp_path / (r + '.yaml')}" for r in ("hlc", "llc", "allocator"))
    assert set(c.params) == {"hlc", "llc", "allocator"} and c.plays("llc") and not c.plays("sim")
    assert "path.kind" in c.params["hlc"] and "path.kind" not in c.params["llc"]


def test_a_command_line_role_cannot_be_composed(tmp_path):
    cfg = config(1.0, compose=("hlc+llc",), llc=f"{sys.executable} -c pass")
    with pytest.raises(ConfigError, match="graph.compose") as e:
        node_specs(cfg, tmp_path)
    assert "graph.llc" in str(e.value) and "its own process" in str(e.value)


@pytest.mark.graph
def test_the_container_rejects_a_module_without_node_and_bad_arguments():
    for args, msg in ((["pbn_hlc.config=x.yaml"], "sets NODE ="), (["pbn_hlc.node"], "MODULE=PARAMS.yaml"),
                      (["no_such_module_xyz=x.yaml"], "an importable node module")):
        p = subprocess.run([sys.executable, "-m", "pbn_ros.container", *args], capture_output=True,
                           text=True, timeout=60)
        assert p.returncode == 2, p.stderr
        assert msg in p.stderr and "Traceback" not in p.stderr


@pytest.mark.graph
def test_composed_controllers_give_the_same_trajectory_as_the_in_process_loop(tmp_path):
    cfg = config(5.0, compose=("sim+tracker", "hlc+llc+allocator"))
    gr = run_graph(cfg, out=tmp_path, quiet=True, figures=False)
    glog = gr.result.log
    assert gr.metrics["graph"]["control_steps"] == 500 and gr.metrics["bound_violations"] == 0
    d = gr.metrics["graph"]["diagnostics"]
    assert {"needle_sim", "em_tracker", "hlc", "llc", "allocator", "safety"} <= set(d)  # every node's own status
    assert d["needle_sim"]["step_wall_p50_ms"] > 0
    r = run(cfg)
    pos, _ = tracking_errors(r.path, r.log)
    assert np.max(np.abs(pos - glog["pos_err"])) < 1e-6
    for i in range(1, 5):
        assert np.max(np.abs(r.log[f"S{i}"] - glog[f"S{i}"])) < 1e-6


@pytest.mark.graph
def test_a_killed_composed_process_stops_the_run_and_is_named(tmp_path):
    p = start_pbn_run(tmp_path, sections={"graph": {"compose": ["hlc+llc+allocator"]}})
    head = read_until(p, "insertion starts")
    pid = pids(head.replace("hlc+llc+allocator", "controllers"))
    time.sleep(1.0)
    os.kill(pid["controllers"], signal.SIGKILL)
    out, _ = p.communicate(timeout=30)
    assert p.returncode == 1, head + out
    assert "node 'hlc+llc+allocator' died with exit code -9" in out
    assert all(gone(p_) for p_ in pid.values())


def test_realtime_priority_needs_permission_and_the_error_names_the_fix(monkeypatch):
    def refuse(pid, policy, param):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with pytest.raises(ConfigError, match="graph.realtime_priority") as e:
        check_realtime(20)
    assert "rtprio" in str(e.value) and "0, or" in str(e.value)
    with pytest.raises(ConfigError, match="graph.realtime_priority") as e:
        build(GraphConfig, {"realtime_priority": 100}, "graph")
    assert "0" in str(e.value) and "99" in str(e.value)


def _may_use_fifo() -> bool:
    try:
        check_realtime(1)
        return True
    except ConfigError:
        return False


@pytest.mark.graph
@pytest.mark.skipif(not _may_use_fifo(), reason="this user may not use SCHED_FIFO")
def test_realtime_priority_puts_the_control_chain_under_sched_fifo(tmp_path):
    p = start_pbn_run(tmp_path, "--clock", "wall", duration=3.0,
                      sections={"graph": {"realtime_priority": 10, "compose": ["hlc+llc+allocator"]}})
    head = read_until(p, "insertion starts")

    def ended_early():  # the run ended before, or just after, the insertion started: show why
        pytest.fail(head + p.communicate(timeout=60)[0])

    if "insertion starts" not in head:
        ended_early()
    pid = pids(head.replace("hlc+llc+allocator", "controllers"))
    try:
        policies = {role: os.sched_getscheduler(q) for role, q in pid.items()}
        prio = {role: os.sched_getparam(q).sched_priority for role, q in pid.items()}
        threads = {os.sched_getscheduler(int(t)) for t in os.listdir(f"/proc/{pid['controllers']}/task")}
    except (ProcessLookupError, FileNotFoundError):
        ended_early()
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 0, head + out
    assert "SCHED_FIFO 10 on the control chain" in head
    for role in ("sim", "tracker", "controllers", "safety"):  # the chain and its watchdog
        assert policies[role] == os.SCHED_FIFO and prio[role] == 10, (role, policies, prio)
    assert threads == {os.SCHED_FIFO}  # DDS's threads too


def test_the_timing_line_reports_lockstep_steps_or_real_time_lateness():
    from pbn.run import timing_line

    assert timing_line("sim", {"step_wall_p50_ms": 1.5, "step_wall_p99_ms": 3.25}) == \
        "[pbn] lockstep: 1.50 / 3.25 ms per control step (p50 / p99)"
    line = timing_line("wall", {"late_periods": 2, "latency_p50_ms": 1.0, "latency_p99_ms": 2.0,
                                "latency_max_ms": float("nan")})
    assert "2 late periods" in line and "1.00 / 2.00 / n/a ms" in line
    assert timing_line("wall", {}) == ""  # a lab's driver without pbn's diagnostics
