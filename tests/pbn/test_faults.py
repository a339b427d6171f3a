"""Fault injection through the real graph (the faults issue): each test checks, from the bag,
that no unsafe command reached the actuator, and that the bag is complete."""

from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

from graph_helpers import config
from pbn.run import GraphError, run_graph
from pbn_interfaces_py import topics as tp
from pbn_ros.bag import decoded
from pbn_ros import msgs
from pbn_record.reader import open_bag


def faulty(duration: float, safety: dict | None = None, **faults):
    cfg = config(duration)
    return dataclasses.replace(cfg, faults=dataclasses.replace(cfg.faults, **faults),
                               safety=dataclasses.replace(cfg.safety, **(safety or {})))


def run(cfg, tmp_path, clock: str = "sim", expect: str | None = None):
    bag = tmp_path / "f.mcap"
    if expect is None:
        gr = run_graph(cfg, out=tmp_path / "out", quiet=True, figures=False, clock=clock, record=bag)
        err = None
    else:
        with pytest.raises(GraphError, match=expect) as ei:
            run_graph(cfg, out=tmp_path / "out", quiet=True, figures=False, clock=clock, record=bag)
        gr, err = None, str(ei.value)
    b = open_bag(bag)
    assert b.scan.complete, "the bag must be finalised (indexed) even after a fault"
    return gr, err, b


def run_beside(script: str, seconds: float, cfg, tmp_path, clock: str = "sim"):
    """run(cfg) with a second process on the graph's domain running `script` (argv[1] = seconds)."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, ROS_DOMAIN_ID=str(cfg.graph.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    intruder = subprocess.Popen([sys.executable, "-c", script, str(seconds)], env=env)
    try:
        return run(cfg, tmp_path, clock=clock)
    finally:
        intruder.kill()
        intruder.wait()


def assert_actuator_commands_safe(cfg, b) -> None:
    """Every segment command in the bag is finite, within the offset bounds and (stamped targets)
    within the rate bound of the previous one."""
    ac = cfg.allocator
    dt_c = cfg.sim.dt * 10
    prev = None
    for _t, m in decoded(b, tp.SEGMENT_TARGETS.name):
        S, ns = np.array(msgs.joint_positions_mm(m)), msgs.stamp_to_ns(m.header.stamp)
        assert np.all(np.isfinite(S)) and np.all(S >= ac.b_lower - 1e-9) and np.all(S <= ac.b_upper + 1e-9), S
        if prev is not None:  # over the steps between them (none were sent while halted or without a pose)
            periods = max(1, round((ns - prev[1]) * 1e-9 / dt_c))
            assert np.all(np.abs(S - prev[0]) <= ac.rate_max * dt_c * periods * (1 + 1e-6) + 1e-9), (prev, S, ns)
        prev = (S, ns)
    for _t, m in decoded(b, tp.SEGMENT_COMMANDS.name):
        assert all(math.isfinite(v) and ac.b_lower - 1e-9 <= v * 1000.0 <= ac.b_upper + 1e-9 for v in m.data)


def halts(b) -> list[tuple[int, bool]]:
    """(publish time ns, data) of every /pbn/halt message."""
    from rclpy.serialization import deserialize_message

    cls = msgs.msg_class(tp.HALT)
    return [(m.publish_time, deserialize_message(m.data, cls).data) for m in b.raw(tp.HALT.name)]


@pytest.mark.graph
def test_tracker_loss_halts_within_a_control_period_and_stays_halted(tmp_path):
    cfg = faulty(5.0, tracker_dropout_at=2.0, tracker_dropout_for=0.5)
    _, err, b = run(cfg, tmp_path, clock="wall", expect="ended HALTED.*tracker loss")
    on = [t for t, h in halts(b) if h]
    assert on, "a halt was commanded"
    t_halt = on[0]
    last_pose = max(m.publish_time for m in b.raw(tp.TIP_POSE.name) if m.publish_time < t_halt)
    # detected within the pose timeout plus one supervisor tick and one control period
    assert t_halt - last_pose <= (cfg.safety.pose_timeout + 0.01 + 0.01) * 1e9 + 5e6
    assert not any(not h for t, h in halts(b) if t > t_halt), "manual resume: stays halted"
    # the allocator sends nothing after the halt (one control period for what was in flight)
    late = [m for m in b.raw(tp.SEGMENT_TARGETS.name) if m.publish_time > t_halt + 10_000_000]
    assert not late, f"{len(late)} segment targets after the halt"
    # the segments hold: every joint state published after the halt (+ 1 period) has the same offsets
    from rclpy.serialization import deserialize_message

    js = [deserialize_message(r.data, msgs.msg_class(tp.JOINT_STATES)) for r in b.raw(tp.JOINT_STATES.name)
          if r.publish_time > t_halt + 10_000_000]
    assert len(js) > 100  # time went on (2.5 s at 100 Hz)
    held = {tuple(round(v, 12) for v in msgs.joint_positions_mm(m)) for m in js}
    assert len(held) == 1, f"segments moved during the halt: {sorted(held)[:3]}"
    # the tip did not move either
    poses = [msgs.read_pose(m)[0] for t, m in decoded(b, tp.TIP_POSE_TRUE.name)][-50:]
    assert max(math.dist(poses[0], p) for p in poses) < 1e-9
    # reported as an ERROR on /diagnostics
    levels = [st.level for _t, arr in decoded(b, tp.DIAGNOSTICS.name) for st in arr.status if st.name == "safety"]
    assert any((lv[0] if isinstance(lv, bytes) else lv) == 2 for lv in levels)
    assert_actuator_commands_safe(cfg, b)


@pytest.mark.graph
def test_with_resume_auto_the_insertion_goes_on_when_poses_return(tmp_path):
    cfg = faulty(5.0, {"resume": "auto"}, tracker_dropout_at=2.0, tracker_dropout_for=0.3)
    gr, _, b = run(cfg, tmp_path, clock="wall")
    seq = [h for _t, h in halts(b)]
    assert seq[:1] == [False] and True in seq and seq[-1] is False  # running, halted, running again
    t_resume = [t for t, h in halts(b) if not h][-1]
    after = [m for m in b.raw(tp.SEGMENT_TARGETS.name) if m.publish_time > t_resume]
    assert len(after) > 100  # commanding again
    assert_actuator_commands_safe(cfg, b)
    assert gr.metrics["bound_violations"] == 0


@pytest.mark.graph
@pytest.mark.parametrize("role", ["llc", "tracker"])
def test_a_hung_node_is_named_and_the_graph_stops_safely(tmp_path, role):
    cfg = faulty(30.0, {"heartbeat_timeout": 2.0}, hang_role=role, hang_at=1.0)
    import time

    t0 = time.monotonic()
    _, err, b = run(cfg, tmp_path, expect=f"node '{role}' hung: no heartbeat")
    assert any(h for _t, h in halts(b)), "a safe stop (/pbn/halt = true) was commanded"
    assert time.monotonic() - t0 < 25  # start-up + 1 s + 2 s timeout + the ordered stop, not the 30 s run
    assert_actuator_commands_safe(cfg, b)


@pytest.mark.graph
def test_a_crashed_node_is_named_and_the_graph_stops_safely(tmp_path):
    cfg = faulty(30.0, crash_role="allocator", crash_at=1.0)
    _, err, b = run(cfg, tmp_path, expect="node 'allocator' died with exit code -6")
    assert any(h for _t, h in halts(b))
    assert_actuator_commands_safe(cfg, b)


def test_tracker_dropout_in_lockstep_is_a_config_error(tmp_path):
    from pbn_interfaces_py.errors import ConfigError

    with pytest.raises(ConfigError, match="faults.tracker_dropout_at.*--clock wall"):
        run_graph(faulty(2.0, tracker_dropout_at=1.0), out=tmp_path, quiet=True, figures=False)


UNSIGNED_RESUME = """
import time, rclpy
from std_msgs.msg import String
from pbn_interfaces_py import topics as tp
from pbn_ros import msgs
rclpy.init()
n = rclpy.create_node("intruder")
pub = n.create_publisher(String, tp.RESUME.name, msgs.qos(tp.RESUME))
while pub.get_subscription_count() < 2:  # (the supervisor's reader matched, not only the recorder's)
    rclpy.spin_once(n, timeout_sec=0.05)
end = time.monotonic() + 1.5
while time.monotonic() < end:
    pub.publish(String(data="please resume"))
    rclpy.spin_once(n, timeout_sec=0.1)
"""


@pytest.mark.graph
def test_pbn_resume_leaves_a_manual_halt_once_poses_are_back(tmp_path):
    """A tracker-loss halt stays (manual); an unsigned request on /pbn/resume is refused; `pbn
    resume` (which signs with the key pbn run left for its domain) resumes."""
    import os
    import subprocess
    import sys

    from graph_helpers import read_until, start_pbn_run

    bag = tmp_path / "r.mcap"
    # (the orchestrator's heartbeat and the segment targets' deadlines are not what this test is about:
    # at 0.5 s / 0.2 s a 2-core machine running the graph, its recorder and pbn resume's start-up
    # starved pbn run or the controllers past them after the resume, seen in CI; test_fault_table's
    # pbn-run-dies and test_faults' hung-node cases hold those deadlines; the tracker loss's stays)
    p = start_pbn_run(tmp_path, "--clock", "wall", "--record", str(bag), duration=14.0,  # (room for pbn resume)
                      sections={"faults": {"tracker_dropout_at": 2.0, "tracker_dropout_for": 0.3},
                                "safety": {"orchestrator_timeout": 2.0, "targets_timeout": 2.0}})
    head = read_until(p, "HALT: tracker loss")
    assert "HALT: tracker loss" in head, head
    import time

    time.sleep(0.5)  # poses are back after 0.3 s; still halted (manual)
    env = dict(os.environ, ROS_DOMAIN_ID=str(p.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    subprocess.run([sys.executable, "-c", UNSIGNED_RESUME], env=env, timeout=60, check=True)  # refused
    r = subprocess.run([sys.executable, "-m", "pbn.cli", "resume", "--domain", str(p.domain_id)],
                       capture_output=True, text=True, timeout=60)
    out, _ = p.communicate(timeout=60)
    assert "resume request: refused, not signed" in out, out
    assert r.returncode == 0 and "resumed: the insertion goes on" in r.stdout, r.stdout + r.stderr
    assert "RESUME: resumed by the user" in out, out
    if p.returncode == 0:
        return  # the insertion went on to its end
    # The only other correct outcome: a second tracker loss that really happened. On a loaded
    # 2-core machine a process of the graph can stall for longer than pose_timeout (0.15 s)
    # (seen twice in ~6 full suites, never alone); then halting again is right. The bag tells.
    assert "ended HALTED" in out and "tracker loss" in out, out
    b = open_bag(bag)
    seq = halts(b)
    t_resume = next(t for t, h in seq[1:] if not h)
    t_halt2 = next(t for t, h in seq if h and t > t_resume)
    last = max(m.publish_time for m in b.raw(tp.TIP_POSE.name) if m.publish_time < t_halt2)
    assert t_halt2 - last >= 0.15e9, (f"halted again {(t_halt2 - t_resume) / 1e6:.0f} ms after the resume, but a "
                                      f"tip pose was published {(t_halt2 - last) / 1e6:.0f} ms before: a false halt")


@pytest.mark.graph
def test_pbn_resume_says_when_the_supervisor_refuses(tmp_path):
    import os
    import signal
    import subprocess
    import sys

    from graph_helpers import read_until, start_pbn_run

    p = start_pbn_run(tmp_path, "--clock", "wall", duration=30.0,
                      sections={"faults": {"tracker_dropout_at": 1.0, "tracker_dropout_for": 100.0}})
    try:
        head = read_until(p, "HALT: tracker loss")
        assert "HALT: tracker loss" in head, head
        r = subprocess.run([sys.executable, "-m", "pbn.cli", "resume", "--domain", str(p.domain_id), "--timeout", "5"],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 1, r.stdout + r.stderr
        assert "not resumed" in r.stderr and "no fresh tip pose" in r.stderr, r.stderr
    finally:
        os.killpg(p.pid, signal.SIGINT)
        p.communicate(timeout=60)


@pytest.mark.graph
def test_pbn_resume_without_a_graph_says_so():
    import subprocess
    import sys

    from pbn_interfaces_py.authority import new_key

    r = subprocess.run([sys.executable, "-m", "pbn.cli", "resume", "--domain", "99", "--timeout", "0.5"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no key to sign the request" in r.stderr and "--key-file" in r.stderr, r.stderr
    key = Path(tempfile.mkdtemp()) / "key"
    key.write_text(new_key())
    r = subprocess.run([sys.executable, "-m", "pbn.cli", "resume", "--domain", "99", "--timeout", "0.5",
                        "--key-file", str(key)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "no safety supervisor" in r.stderr


@pytest.mark.graph
@pytest.mark.parametrize("estimator", [False, True])
def test_bad_samples_are_rejected_held_over_and_never_reach_the_actuator(tmp_path, estimator):
    """NaN, a non-unit quaternion, a 10 mm jump and a pose outside the workspace, one each, in
    lockstep: each is rejected by the pose gate of every node that reads raw poses and counted.
    Without the estimator (the HLC and the LLC gate them) the step holds the last command
    (zero-order hold); with it, the estimator predicts through the bad sample and the controllers
    step on its state. Either way the insertion goes on to its end."""
    cfg = faulty(4.0, tracker_nan_at=1.0, tracker_bad_quaternion_at=1.5, tracker_jump_at=2.0,
                 tracker_outside_at=2.5)
    cfg = dataclasses.replace(cfg, estimator=dataclasses.replace(cfg.estimator, enabled=estimator))
    gr, _, b = run(cfg, tmp_path)
    d = gr.metrics["graph"]["diagnostics"]
    for node in ("estimator",) if estimator else ("hlc", "llc"):
        for reason in ("nan", "quaternion", "jump", "workspace"):
            assert d[node][f"rejected_{reason}"] == 1, (node, reason, d[node])
    if estimator:
        assert d["estimator"]["predicted_only"] == 4 and d["hlc"]["held_steps"] == d["llc"]["held_steps"] == 0
    else:
        assert d["hlc"]["held_steps"] == d["llc"]["held_steps"] == 4
    # every control step still got its targets (the lockstep never stalled), all of them safe;
    # held steps have no tracking error (the HLC did not step), so their rows are absent
    assert d["needle_sim"]["step"] == d["needle_sim"]["steps"] == 4000
    n = b.scan.counts()
    assert n[tp.SEGMENT_TARGETS.name] == n[tp.TIP_POSE_TRUE.name] == 401  # (the final state is answered too)
    assert gr.metrics["graph"]["control_steps"] == (400 if estimator else 400 - 4)
    assert_actuator_commands_safe(cfg, b)
    # the controllers never saw the bad samples: their commands stay finite and close to the neighbours'
    refs = [msgs.read_command(m) for _t, m in decoded(b, tp.COMMAND_REF.name)]
    assert all(math.isfinite(v) for r in refs for v in r)
    assert gr.metrics["position_error_mm"]["final"] < gr.metrics["position_error_mm"]["initial"]


def test_discovery_is_localhost_only_unless_the_config_opts_into_a_network(monkeypatch):
    from pbn.run import environment

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")  # an inherited setting does not widen it
    cfg = config(1.0)
    assert environment(cfg)["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert "ROS_STATIC_PEERS" not in environment(cfg) or environment(cfg)["ROS_STATIC_PEERS"] == \
        __import__("os").environ.get("ROS_STATIC_PEERS")
    net = dataclasses.replace(cfg, graph=dataclasses.replace(cfg.graph, discovery="subnet",
                                                             static_peers=("rig-pc", "192.168.1.20")))
    env = environment(net)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET" and env["ROS_STATIC_PEERS"] == "rig-pc;192.168.1.20"
    assert env["ROS_DOMAIN_ID"] == str(cfg.graph.domain_id)


ROGUE = """
import math, os, sys, time
import rclpy
from std_msgs.msg import Float64MultiArray
from pbn_interfaces_py import topics as tp
from pbn_ros import msgs
rclpy.init()
n = rclpy.create_node("rogue")
pub = n.create_publisher(Float64MultiArray, tp.SEGMENT_COMMANDS.name, msgs.qos(tp.SEGMENT_COMMANDS))
end = time.monotonic() + float(sys.argv[1])
k = 0
while time.monotonic() < end:
    bad = [[0.1, 0.1, 0.1, 0.1], [-0.05, 0.0, 0.0, 0.0], [math.nan, 0.0, 0.0, 0.0], [0.01]][k % 4]
    pub.publish(Float64MultiArray(data=bad))  # 100 mm, -50 mm, NaN, wrong length
    k += 1
    time.sleep(0.05)
"""


@pytest.mark.graph
def test_rogue_segment_commands_are_stopped_at_the_last_line(tmp_path):
    """A second publisher on /segment_controller/commands sends out-of-range, NaN and malformed
    targets during a run on the driver node: the driver's offsets stay within the offset and
    rate bounds, and the clamped/rejected commands are counted on /diagnostics."""
    cfg = faulty(6.0)
    cfg = dataclasses.replace(cfg, graph=dataclasses.replace(cfg.graph, sim="pbn_drivers.driver_node"))
    gr, _, b = run_beside(ROGUE, 20.0, cfg, tmp_path, clock="wall")
    d = gr.metrics["graph"]["diagnostics"]["needle_sim"]
    assert d["clamped"] > 10 and d["rejected"] > 10, d
    ac = cfg.allocator
    S = np.array([msgs.joint_positions_mm(m) for _t, m in decoded(b, tp.JOINT_STATES.name)])
    assert len(S) > 300
    assert S.min() >= ac.b_lower - 1e-9 and S.max() <= ac.b_upper + 1e-9
    assert np.max(np.abs(np.diff(S, axis=0))) <= ac.rate_max * cfg.sim.dt * 10 * (1 + 1e-6) + 1e-9
    assert gr.metrics["bound_violations"] == 0


ROGUE_TARGETS = """
import itertools, math, sys, time
import rclpy
from sensor_msgs.msg import JointState
from pbn_interfaces_py import topics as tp
from pbn_ros import msgs
rclpy.init()
n = rclpy.create_node("rogue_targets")
pub = n.create_publisher(JointState, tp.SEGMENT_TARGETS.name, msgs.qos(tp.SEGMENT_TARGETS))
bad = itertools.cycle([[100.0] * 4, [-50.0, 0.0, 0.0, 0.0], [math.nan, 0.0, 0.0, 0.0]])
def on_state(m):  # a target for the step just published, with its stamp: 100 mm, -50 mm, NaN
    pub.publish(msgs.fill_joint_state(JointState(), next(bad), msgs.stamp_to_ns(m.header.stamp)))
n.create_subscription(JointState, tp.JOINT_STATES.name, on_state, msgs.qos(tp.JOINT_STATES))
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    rclpy.spin_once(n, timeout_sec=0.05)
"""


@pytest.mark.graph
def test_rogue_stamped_targets_to_the_sim_are_stopped_at_the_last_line(tmp_path):
    """A second publisher answers every step on /pbn/segment_targets with 100 mm, -50 mm or NaN
    targets carrying the step's stamp, racing the allocator: the sim node applies the driver
    node's last-line limits, so the offsets it realises (its /joint_states) stay within the
    bounds and the rate, the NaN ones are refused, and both are counted on /diagnostics."""
    cfg = faulty(4.0)
    gr, _, b = run_beside(ROGUE_TARGETS, 60.0, cfg, tmp_path)
    d = gr.metrics["graph"]["diagnostics"]["needle_sim"]
    assert d["clamped_targets"] > 0 and d["rejected_targets"] > 0, d
    ac = cfg.allocator
    S = np.array([msgs.joint_positions_mm(m) for _t, m in decoded(b, tp.JOINT_STATES.name)])
    assert np.all(np.isfinite(S)) and S.min() >= ac.b_lower - 1e-9 and S.max() <= ac.b_upper + 1e-9
    assert np.max(np.abs(np.diff(S, axis=0))) <= ac.rate_max * cfg.sim.control_period * (1 + 1e-6) + 1e-9
