"""`pbn run --record` through the real graph: every message in the bag, in rosbag2's layout,
read by independent readers; Ctrl-C leaves an indexed bag; SIGKILL loses at most a second."""

from __future__ import annotations

import collections
import json
import os
import signal
import subprocess
import sys
import time

import pytest
import yaml
from mcap.reader import make_reader

from graph_helpers import config, pids, read_until, start_pbn_run
from pbn.config import parse_config
from pbn.run import GraphError, run_graph
from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.schema import to_dict
from pbn_record.msgdefs import full_text, type_hash
from pbn_record.reader import open_bag, scan

UNCOUNTED = {tp.ROSOUT.name, tp.PARAMETER_EVENTS.name}  # rclpy's own publishers (log, parameter events): not counted by pbn's


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A 4 s Case 1 run, recorded, with every node's publication counts."""
    tmp = tmp_path_factory.mktemp("rec")
    counts_dir = tmp / "counts"
    counts_dir.mkdir()
    os.environ["PBN_PUBLISH_COUNTS_DIR"] = str(counts_dir)
    try:
        cfg = config(4.0)
        gr = run_graph(cfg, out=tmp / "out", quiet=True, figures=False, record=tmp / "run.mcap",
                       argv=["pbn", "run", "--record", "run.mcap"])
    finally:
        del os.environ["PBN_PUBLISH_COUNTS_DIR"]
    published: collections.Counter = collections.Counter()
    for f in counts_dir.glob("*.json"):
        published.update(json.loads(f.read_text()))
    return cfg, gr, tmp / "run.mcap", published, sorted(f.stem for f in counts_dir.glob("*.json"))


def recorder_statuses(bag) -> int:
    """/diagnostics messages of the bag whose status is the recorder's own heartbeat."""
    from pbn_record.reader import open_bag
    from pbn_ros.bag import decoded

    return sum(1 for _t, m in decoded(open_bag(bag), tp.DIAGNOSTICS.name)
               if any(st.name == "pbn_recorder" for st in m.status))


@pytest.mark.graph
def test_every_published_message_is_in_the_bag(recorded):
    cfg, gr, bag, published, nodes = recorded
    assert nodes == ["allocator", "em_tracker", "estimator", "hlc", "llc", "needle_sim", "safety"]
    counts = scan(bag).counts()
    expected = {t: n for t, n in published.items() if n > 0}
    expected[tp.START.name] = 1  # published by pbn run itself
    # /diagnostics (1 Hz per node, from the node's start) are the only messages published before
    # the graph is connected, when a writer may not have matched the recorder yet: those few may
    # be missing; everything published from the start of the insertion is in the bag
    diag = tp.DIAGNOSTICS.name
    own = recorder_statuses(bag)  # the recorder's heartbeat (it is not one of the counted nodes)
    assert 0 <= expected.pop(diag) - (counts[diag] - own) <= 2 * len(nodes)
    auth = tp.AUTHORITY.name  # pbn run's own heartbeat (20 Hz), not counted by the nodes
    assert counts[auth] > 0
    assert {t: n for t, n in counts.items() if t not in UNCOUNTED and n > 0 and t not in (diag, auth)} == expected
    # every control step's pose (+ the final state; the sim re-sends a step whose reply is lost)
    assert counts[tp.TIP_POSE_TRUE.name] >= gr.metrics["graph"]["control_steps"] + 1
    assert set(counts) == {t.name for t in tp.RECORDED}  # every contract topic has its channel


@pytest.mark.graph
def test_rosbags_decodes_every_message_of_every_topic(recorded):
    from rosbags.highlevel import AnyReader

    _, _, bag, _, _ = recorded
    n = collections.Counter()
    with AnyReader([bag]) as r:
        for conn, _t, raw in r.messages():
            r.deserialize(raw, conn.msgtype)
            n[conn.topic] += 1
    assert dict(n) == {t: c for t, c in scan(bag).counts().items() if c}


@pytest.mark.graph
def test_mcap_ros2_decodes_every_message(recorded):
    from mcap_ros2.decoder import DecoderFactory

    _, _, bag, _, _ = recorded
    with open(bag, "rb") as f:
        rd = make_reader(f, decoder_factories=[DecoderFactory()])
        n = sum(1 for _ in rd.iter_decoded_messages())
    assert n == sum(scan(bag).counts().values())


@pytest.mark.graph
def test_the_bag_has_rosbag2s_layout(recorded):
    _, _, bag, _, _ = recorded
    with open(bag, "rb") as f:
        rd = make_reader(f)
        header, summary = rd.get_header(), rd.get_summary()
        meta = {m.name: m.metadata for m in rd.iter_metadata()}
    assert header.profile == "ros2" and summary.chunk_indexes and summary.statistics.message_count > 0
    assert {ci.compression for ci in summary.chunk_indexes} == {"zstd"}
    by_topic = {c.topic: c for c in summary.channels.values()}
    for topic in tp.RECORDED:
        ch = by_topic[topic.name]
        sc = summary.schemas[ch.schema_id]
        assert (sc.name, sc.encoding, ch.message_encoding) == (topic.type, "ros2msg", "cdr")
        assert sc.data.decode() == full_text(topic.type)
        assert ch.metadata["topic_type_hash"] == type_hash(topic.type)
        offered = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        if topic == tp.RESUME:  # subscribed, never published in this run: no offer to record
            assert not offered
            continue
        assert offered and all(q["reliability"] == "reliable" for q in offered), topic.name
        want = "transient_local" if topic.latched else "volatile"
        assert all(q["durability"] == want for q in offered), topic.name
    bm = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])
    assert bm["version"] == 9 and bm["message_count"] == summary.statistics.message_count
    assert {t["topic_metadata"]["name"] for t in bm["topics_with_message_count"]} == set(by_topic)


@pytest.mark.graph
def test_the_bag_says_how_it_was_made(recorded):
    cfg, _, bag, _, _ = recorded
    md = open_bag(bag).metadata["pbn"]
    assert to_dict(parse_config(yaml.safe_load(md["config_yaml"]))) == to_dict(cfg)
    assert json.loads(md["command_line"]) == ["pbn", "run", "--record", "run.mcap"]
    assert md["clock_mode"] == "sim" and md["pbn_version"]
    assert "git_revision" in md


@pytest.mark.graph
def test_sim_clock_log_times_are_sim_time(recorded):
    cfg, _, bag, _, _ = recorded
    s = scan(bag)
    poses = [m for m in s.messages if m.topic == tp.TIP_POSE_TRUE.name]
    # a pose stamped t is logged at the sim time the recorder had seen when it took the message:
    # about t (one control period early or late, depending on which subscription it took first)
    import numpy as np

    from pbn_record.recorder import cdr_time_ns

    dt_c = round(cfg.sim.dt * 1e9 * 10)
    lag = np.array([cdr_time_ns(m.data) - m.log_time for m in poses])
    assert np.median(np.abs(lag)) <= dt_c and np.abs(lag).max() <= 10 * dt_c, (np.median(lag), lag.min(), lag.max())
    assert max(m.log_time for m in s.messages) == pytest.approx(cfg.sim.duration * 1e9, abs=10 * dt_c)


@pytest.mark.graph
def test_ctrl_c_leaves_a_complete_indexed_bag(tmp_path):
    bag = tmp_path / "c.mcap"
    p = start_pbn_run(tmp_path, "--record", str(bag))
    head = read_until(p, "insertion starts")
    time.sleep(2.0)
    os.killpg(p.pid, signal.SIGINT)
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 0, head + out
    s = scan(bag)
    assert s.complete and not s.stopped, head + out
    assert s.counts()[tp.TIP_POSE_TRUE.name] > 50
    with open(bag, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == len(s.messages)


@pytest.mark.graph
def test_a_killed_recorder_loses_at_most_a_second_and_the_bag_recovers(tmp_path):
    from rosbags.highlevel import AnyReader

    bag = tmp_path / "k.mcap"
    p = start_pbn_run(tmp_path, "--record", str(bag), duration=60.0)
    head = read_until(p, "insertion starts")
    time.sleep(3.0)
    t_kill = time.time_ns()
    os.kill(pids(head)["recorder"], signal.SIGKILL)
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 1 and "node 'recorder' died" in out, head + out
    broken = scan(bag)
    assert not broken.complete  # no index: the recorder never closed it
    r = subprocess.run([sys.executable, "-m", "pbn.cli", "bag", "recover", str(bag), "-o", str(tmp_path / "r.mcap")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    rec = scan(tmp_path / "r.mcap")
    assert rec.complete and len(rec.messages) == len(broken.messages) > 0
    last_published = max(m.publish_time for m in rec.messages)
    assert t_kill - last_published <= 1_000_000_000, (t_kill - last_published) / 1e9  # lost <= 1 s
    with AnyReader([tmp_path / "r.mcap"]) as ar:
        assert sum(1 for c, _t, raw in ar.messages() if ar.deserialize(raw, c.msgtype) is not None) == len(rec.messages)


def test_record_needs_an_mcap_name(tmp_path):
    from pbn_interfaces_py.errors import ConfigError

    with pytest.raises(ConfigError, match="--record"):
        run_graph(config(1.0), out=tmp_path, quiet=True, figures=False, record=tmp_path / "x.bag")


def test_graph_error_type_is_exported():
    assert issubclass(GraphError, Exception)


@pytest.mark.graph
def test_pbn_record_beside_a_running_graph_records_every_topic_it_discovers(tmp_path):
    """The standalone recorder (`pbn record`, no topic list) on the graph's domain: it discovers
    the topics, records them with their types, and Ctrl-C leaves a complete bag."""
    cfg = config(3.0)
    bag = tmp_path / "side.mcap"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    rec = subprocess.Popen([sys.executable, "-m", "pbn.cli", "record", "-o", str(bag), "--domain",
                            str(cfg.graph.domain_id)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           text=True)
    try:
        time.sleep(1.0)
        run_graph(cfg, out=tmp_path / "out", quiet=True, figures=False)
    finally:
        rec.send_signal(signal.SIGINT)
        out, _ = rec.communicate(timeout=30)
    assert rec.returncode == 0, out
    s = scan(bag)
    assert s.complete, out
    types = s.topic_types()
    for t in (tp.TIP_POSE_TRUE, tp.TIP_POSE, tp.COMMAND_REF, tp.SEGMENT_COMMANDS, tp.JOINT_STATES, tp.ROSOUT):
        assert types.get(t.name) == t.type
    counts = s.counts()
    # discovered after the graph came up, so the first samples may precede its subscriptions; the
    # 300 control steps of the run are (nearly) all there
    assert counts[tp.TIP_POSE_TRUE.name] >= 250 and counts[tp.SEGMENT_COMMANDS.name] >= 250
