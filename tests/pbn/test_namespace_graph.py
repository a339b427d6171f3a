"""Two rigs on one ROS domain (issue 16): two `pbn run` graphs at once in ONE domain, under two
namespaces, run side by side without crosstalk. Each gives the metrics a solo run of the same
config gives, and each bag holds only its own graph's topics and messages.

pbn.load and pbn replay read each namespaced bag as they read its solo's (pbn run's own metrics
come from the bag, as `pbn report`'s do). The two graphs differ (Case 1 with the adaptive LLC, Case 2 with PD and its controllers composed
in one process), so a message of one reaching the other changes its metrics and shows in its
bag; the test checks first that the two solo runs' messages do differ. The
domain of the pair comes from an exported ROS_DOMAIN_ID (what the banner must say), the solos'
from `--domain` and from graph.domain_id.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from pbn.processes import domain_in_use
from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.namespace import GLOBAL
from pbn_record.reader import open_bag, scan

from graph_helpers import ROOT, next_domain

pytestmark = pytest.mark.graph

DURATION = 2.0  # s of insertion: 200 lockstep steps
WALL_KEYS = ("insertion_wall_time_s", "real_time_factor", "bag", "graph")  # what may differ run to run
STEP_TOPICS = (tp.TIP_POSE_TRUE, tp.TIP_POSE, tp.COMMAND_REF, tp.OFFSET_CMD, tp.SEGMENT_TARGETS, tp.JOINT_STATES,
               tp.TRACKING_ERROR)


def _config(tmp_path: Path, name: str, case: str, graph: dict) -> Path:
    """config/<case>.yaml, DURATION long, with `graph`, as tmp_path/name/<case>.yaml (the metrics
    name the config by its file's stem: a run and its solo must share it)."""
    data = yaml.safe_load((ROOT / f"config/{case}.yaml").read_text())
    data.pop("extends", None)
    data.setdefault("sim", {})["duration"] = DURATION
    data["graph"] = {**data.get("graph", {}), **graph}
    f = tmp_path / name / f"{case}.yaml"
    f.parent.mkdir()
    f.write_text(yaml.safe_dump(data))
    return f


def _start(tmp_path: Path, name: str, case: str, graph: dict, *extra: str, env: dict) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "pbn.cli", "run", "--config", str(_config(tmp_path, name, case, graph)),
           "--out", str(tmp_path / name / "out"), "--record", str(tmp_path / f"{name}.mcap"), "--quiet",
           "--no-figures", *extra]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                         start_new_session=True)
    p.name = name
    return p


def _finish(*procs: subprocess.Popen) -> dict[str, str]:
    """Wait for every run; their output, each asserted to have exited 0."""
    out = {}
    for p in procs:
        try:
            text, _ = p.communicate(timeout=300)
        except subprocess.TimeoutExpired:
            p.kill()
            text, _ = p.communicate()
        assert p.returncode == 0, f"{p.name} exited {p.returncode}:\n{text[-4000:]}"
        out[p.name] = text
    return out


def _metrics(tmp_path: Path, name: str) -> dict:
    m = json.loads((tmp_path / name / "out" / "metrics.json").read_text())
    return {k: v for k, v in m.items() if k not in WALL_KEYS}


def _log(tmp_path: Path, name: str) -> dict:
    with np.load(tmp_path / name / "out" / "log.npz") as z:
        return {k: z[k] for k in z.files}


def _step_messages(path: Path) -> dict[str, set[bytes]]:
    """{contract topic: the distinct CDR payloads} of the step topics (a lockstep re-send repeats a payload)."""
    bag = open_bag(path)
    return {t.name: {m.data for m in bag.raw(t.name)} for t in STEP_TOPICS}


def _env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    return {**env, "PYTHONUNBUFFERED": "1", **extra}


def test_two_graphs_in_one_domain_under_two_namespaces_run_side_by_side_without_crosstalk(tmp_path):
    s1, s2 = next_domain(), next_domain()
    solos = _finish(_start(tmp_path, "solo_a", "case1", {}, "--domain", str(s1), env=_env()),
                    _start(tmp_path, "solo_b", "case2", {"domain_id": s2}, "--llc", "pd", env=_env()))
    assert f"ROS_DOMAIN_ID={s1} (from --domain), no namespace" in solos["solo_a"]
    assert f"ROS_DOMAIN_ID={s2} (from graph.domain_id), no namespace" in solos["solo_b"]
    for name, text in solos.items():  # the sim's last steps acknowledged before it exits (pbn_ros.node._linger)
        assert "not every reader acknowledged" not in text, (name, text[-2000:])
    solo_a, solo_b = (_step_messages(tmp_path / f"{n}.mcap") for n in ("solo_a", "solo_b"))
    for t in (tp.TIP_POSE_TRUE, tp.TRACKING_ERROR):  # the two graphs' messages tell them apart: crosstalk would show
        assert len(solo_a[t.name] - solo_b[t.name]) >= 100 and len(solo_b[t.name] - solo_a[t.name]) >= 100, t.name

    d = next(d for d in (next_domain() for _ in range(90)) if not domain_in_use(d, "/rig_a")
             and not domain_in_use(d, "/rig_b"))
    env = _env(ROS_DOMAIN_ID=str(d))  # the pair's domain: the exported one
    pair = _finish(_start(tmp_path, "rig_a", "case1", {}, "--namespace", "rig_a", env=env),
                   _start(tmp_path, "rig_b", "case2", {"namespace": "rig_b", "compose": ["hlc+llc+allocator"]},
                          "--llc", "pd", env=env))
    assert f"ROS_DOMAIN_ID={d} (from the environment's ROS_DOMAIN_ID), namespace /rig_a" in pair["rig_a"]
    assert f"ROS_DOMAIN_ID={d} (from the environment's ROS_DOMAIN_ID), namespace /rig_b" in pair["rig_b"]

    # each run's metrics and per-step log are its solo's (rig_b composed: the same results, README)
    for name, solo in (("rig_a", "solo_a"), ("rig_b", "solo_b")):
        g = json.loads((tmp_path / name / "out" / "metrics.json").read_text())["graph"]
        assert g["forged_statuses"] == {} and "not signed with this run's key" not in pair[name]  # (no other
        # graph's status on its /diagnostics: each has its own key, so the other's would be counted as forged)
        assert json.dumps(_metrics(tmp_path, name), sort_keys=True) == json.dumps(_metrics(tmp_path, solo),
                                                                                  sort_keys=True), (
            f"{name}'s metrics are not its solo run's; its output:\n{pair[name][-3000:]}")
        got, want = _log(tmp_path, name), _log(tmp_path, solo)
        assert got.keys() == want.keys()
        numeric = [k for k in want if not k.startswith("_")]  # (not the run's own: its wall time, its config's text)
        assert len(numeric) >= 10
        for k in numeric:
            np.testing.assert_array_equal(got[k], want[k], err_msg=f"{name}: log column {k}")

    # each bag: only its namespace's topics (and the global ones, with its own nodes' messages only)
    for ns, other, solo in (("/rig_a", "/rig_b", "solo_a"), ("/rig_b", "/rig_a", "solo_b")):
        bag_path = tmp_path / f"{ns[1:]}.mcap"
        s = scan(bag_path)
        topics = set(s.topic_types())
        assert all(t.startswith(ns + "/") or t in GLOBAL for t in topics), sorted(topics)
        assert not any(t.startswith(other) for t in topics)
        assert {ns + t.name for t in STEP_TOPICS} <= topics and s.metadata["pbn"]["namespace"] == ns
        _only_own_global_messages(bag_path, ns)
        # the step messages are exactly the solo run's (a message of the other graph would add its own)
        assert _step_messages(bag_path) == _step_messages(tmp_path / f"{solo}.mcap"), ns
        _readers_agree(bag_path, tmp_path / f"{solo}.mcap")


def _readers_agree(bag: Path, solo: Path) -> None:
    """pbn.load (a DataFrame) and pbn replay read a namespaced bag as they read its solo run's."""
    import pandas as pd

    import pbn
    from pbn.replay import replay_bag

    got, want = pbn.load(bag), pbn.load(solo)
    assert len(want) >= 100 and list(got.columns) == list(want.columns)
    pd.testing.assert_frame_equal(got.select_dtypes("number"), want.select_dtypes("number"))
    assert got.attrs["missing"] == want.attrs["missing"] and got.attrs["metrics"]["steps"] == want.attrs["metrics"]["steps"]
    r_got, r_want = replay_bag(bag), replay_bag(solo)
    assert r_want.recorded and r_got.recorded == r_want.recorded and r_got.replayed == r_want.replayed
    same = {k: v for k, v in r_want.summary.items() if k != "bag"}  # (the bag's own path)
    assert json.dumps({k: r_got.summary[k] for k in same}, sort_keys=True, default=str) == json.dumps(
        same, sort_keys=True, default=str) and r_got.summary.keys() == r_want.summary.keys()


def _only_own_global_messages(path: Path, ns: str) -> None:
    from rcl_interfaces.msg import Log, ParameterEvent
    from rclpy.serialization import deserialize_message

    bag = open_bag(path)
    assert bag.namespace == ns
    logs = [deserialize_message(m.data, Log).name for m in bag.raw(tp.ROSOUT.name)]
    assert logs and all(n.startswith(ns[1:] + ".") for n in logs), sorted(set(logs))
    events = [deserialize_message(m.data, ParameterEvent).node for m in bag.raw("/parameter_events")]
    assert all(n.startswith(ns + "/") for n in events), sorted(set(events))


def test_pbn_record_under_a_namespace_records_that_graph_only(tmp_path):
    """`pbn record --namespace rig_c` (every topic) records rig_c's graph, under its wire names with
    the namespace in the metadata, and pbn.load reads it; a recorder under rig_d, on the same
    domain, records nothing of rig_c's (not even its /rosout lines)."""
    import signal
    import time

    import pbn

    d = next(d for d in (next_domain() for _ in range(90)) if not domain_in_use(d, "/rig_c"))
    env = _env(ROS_DOMAIN_ID=str(d))
    recs = {ns: subprocess.Popen([sys.executable, "-m", "pbn.cli", "record", "--namespace", ns, "-o",
                                  str(tmp_path / f"{ns}.mcap")], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                 text=True, env=env, start_new_session=True) for ns in ("rig_c", "rig_d")}
    try:
        time.sleep(3.0)  # (both recorders discovering before the graph starts)
        run = _start(tmp_path, "run", "case1", {}, "--namespace", "rig_c", env=env)
        # (the run records its own bag too: compared below)
        _finish(run)
    finally:
        for p in recs.values():
            p.send_signal(signal.SIGINT)
        out = {ns: p.communicate(timeout=30)[0] for ns, p in recs.items()}
    assert all(p.returncode == 0 for p in recs.values()), out

    c = scan(tmp_path / "rig_c.mcap")
    assert c.metadata["pbn"]["namespace"] == "/rig_c"
    assert {"/rig_c" + t.name for t in STEP_TOPICS} <= set(c.topic_types())
    assert all(t.startswith("/rig_c/") or t in GLOBAL for t in c.topic_types()), sorted(c.topic_types())
    _only_own_global_messages(tmp_path / "rig_c.mcap", "/rig_c")
    assert _step_messages(tmp_path / "rig_c.mcap") == _step_messages(tmp_path / "run.mcap")  # every step, as pbn run's
    assert len(pbn.load(tmp_path / "rig_c.mcap")) == len(pbn.load(tmp_path / "run.mcap")) >= 100

    dd = scan(tmp_path / "rig_d.mcap")
    assert dd.metadata["pbn"]["namespace"] == "/rig_d"
    assert not any(t.startswith("/rig_c") for t in dd.topic_types()), sorted(dd.topic_types())
    assert not any(m.topic.startswith("/rig_c") for m in dd.messages)
    _only_own_global_messages(tmp_path / "rig_d.mcap", "/rig_d")
