"""The faults of issue 17's table, each on a recorded wall-clock Case 1 run, each read from the bag:
how long after the fault the graph halted, and how far the tip moved after the fault (inserted
blind). Expected: halt <= 0.5 s, <= 0.5 mm (README "Safety: what happens when…")."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fault_figures import record
from graph_helpers import gone, pids, read_until, start_pbn_run
from pbn.processes import DomainBusy, DomainLock, claim_domain
from pbn_interfaces_py import topics as tp
from pbn_record.reader import open_bag
from pbn_ros import msgs
from pbn_ros.bag import decoded

from test_faults import faulty, halts, run, run_beside

HALT_WITHIN_S, BLIND_MM = 0.5, 0.5


def tip_path(b, after_ns: int) -> float:
    """Path length (mm) of the true tip after `after_ns` (publish time, ns)."""
    p = np.array([msgs.read_pose(m)[0] for t, m in decoded(b, tp.TIP_POSE_TRUE.name) if t > after_ns])
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


def first_halt_after(b, t_ns: int) -> int | None:
    return next((t for t, h in halts(b) if h and t >= t_ns), None)


def last_publish(b, topic: str, before_ns: int | None = None) -> int:
    ts = [m.publish_time for m in b.raw(topic) if before_ns is None or m.publish_time < before_ns]
    return max(ts)


def assert_halted_fast(b, t_fault: int, what: str) -> tuple[float, float]:
    """The halt came within HALT_WITHIN_S of t_fault and the tip moved <= BLIND_MM after it."""
    t_halt = first_halt_after(b, t_fault)
    assert t_halt is not None, f"{what}: no halt after the fault"
    latency, travel = (t_halt - t_fault) * 1e-9, tip_path(b, t_fault)
    print(f"{what}: halt {latency * 1e3:.0f} ms after the fault, {travel:.3f} mm of tip travel after it")
    record(what, halt_s=latency, travel_mm=travel)
    assert latency <= HALT_WITHIN_S, f"{what}: halted {latency:.3f} s after the fault"
    assert travel <= BLIND_MM, f"{what}: {travel:.3f} mm inserted after the fault"
    return latency, travel


OUTPUT_OF = {"hlc": tp.COMMAND_REF, "llc": tp.OFFSET_CMD, "allocator": tp.SEGMENT_TARGETS}


@pytest.mark.graph
@pytest.mark.parametrize("role", ["hlc", "llc", "allocator"])
def test_a_frozen_controller_halts_the_insertion_within_half_a_second(tmp_path, role):
    """SIGSTOP of a controller in real time: the actuator's targets deadline
    (safety.targets_timeout) halts, then pbn run names the hung node."""
    cfg = faulty(6.0, {"heartbeat_timeout": 2.0}, hang_role=role, hang_at=1.5)
    _, err, b = run(cfg, tmp_path, clock="wall", expect=f"node '{role}' hung")
    t_halt = first_halt_after(b, 0)
    t_fault = last_publish(b, OUTPUT_OF[role].name, before_ns=t_halt)  # its last output: when it froze
    assert_halted_fast(b, t_fault, f"SIGSTOP {role}")


def test_two_runs_never_share_a_domain():
    a = DomainLock(77)
    try:
        with pytest.raises(DomainBusy, match="ROS_DOMAIN_ID=77 is in use by another pbn run.*graph.domain_id"):
            DomainLock(77)
        cfg = faulty(1.0)
        auto = claim_domain(dataclasses.replace(cfg, graph=dataclasses.replace(cfg.graph, domain_id=-1)))
        assert auto.domain != 77 and 1 <= auto.domain <= 100
        auto.release()
    finally:
        a.release()
    DomainLock(77).release()  # free again


NODE_NAMED_HLC = """
import sys, time, rclpy
rclpy.init()
n = rclpy.create_node("hlc")
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    rclpy.spin_once(n, timeout_sec=0.1)
"""


@pytest.mark.graph
def test_a_domain_that_already_has_pbn_nodes_is_refused(tmp_path):
    from pbn.run import GraphError, run_graph

    cfg = faulty(2.0)
    env = dict(os.environ, ROS_DOMAIN_ID=str(cfg.graph.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    other = subprocess.Popen([sys.executable, "-c", NODE_NAMED_HLC, "60"], env=env)
    try:
        time.sleep(2.0)
        with pytest.raises(GraphError, match=r"already has pbn nodes \(hlc\)|two nodes named hlc"):
            run_graph(cfg, out=tmp_path / "out", quiet=True, figures=False)
    finally:
        other.kill()
        other.wait()


FALSE_AFTER_HALT = """
import sys, time, rclpy
from std_msgs.msg import Bool
from pbn_interfaces_py import topics as tp
from pbn_ros import msgs
rclpy.init()
n = rclpy.create_node("intruder")
pub = n.create_publisher(Bool, tp.HALT.name, msgs.qos(tp.HALT))
seen = []
n.create_subscription(Bool, tp.HALT.name, lambda m: m.data and not seen and seen.append(time.monotonic()), msgs.qos(tp.HALT))
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    rclpy.spin_once(n, timeout_sec=0.05)
    if seen and time.monotonic() > seen[0] + 1.0:
        pub.publish(Bool(data=False))  # "resume", 20 times a second
"""


@pytest.mark.graph
def test_a_stray_false_on_the_halt_topic_does_not_resume(tmp_path):
    """A tracker-loss halt, then an outsider publishes /pbn/halt = false from 1 s after it: every
    node stays halted (the tip does not move again), the false is counted, and pbn run reports
    the halt."""
    from pbn.run import GraphError

    cfg = faulty(5.0, tracker_dropout_at=2.0, tracker_dropout_for=0.3)
    with pytest.raises(GraphError, match="ended HALTED"):
        run_beside(FALSE_AFTER_HALT, 60.0, cfg, tmp_path, clock="wall")
    b = open_bag(tmp_path / "f.mcap")
    seq = halts(b)
    t_halt = next(t for t, h in seq if h)
    assert any(t > t_halt + 1e9 and not h for t, h in seq), "the intruder's false is in the bag"
    travel = tip_path(b, t_halt)
    record("stray false on /pbn/halt", travel_mm=travel)
    assert travel <= 0.05, f"the tip moved {travel:.3f} mm after the halt"
    sim = json.loads((tmp_path / "out" / "metrics.json").read_text())["graph"]["diagnostics"]["needle_sim"]
    assert sim["halted"] == 1 and sim["ignored_clears"] > 0 and sim["resumes"] == 0, sim


SPOOF_LLC = """
import sys, time, rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from pbn_interfaces_py import topics as tp
from pbn_ros import msgs
rclpy.init()
n = rclpy.create_node("spoofer")
pub = n.create_publisher(DiagnosticArray, tp.DIAGNOSTICS.name, msgs.qos(tp.DIAGNOSTICS))
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    a = DiagnosticArray()
    a.status = [DiagnosticStatus(level=bytes([0]), name="llc", message="fine")]
    pub.publish(a)
    time.sleep(0.5)
"""


@pytest.mark.graph
def test_a_heartbeat_forged_under_a_nodes_name_does_not_hide_its_hang(tmp_path):
    """An outsider publishes /diagnostics statuses named `llc` at 2 Hz; then the llc freezes. The
    forged statuses are not signed with the run's key: ignored and counted; the hang halts the
    insertion within 0.5 s and pbn run names the llc."""
    cfg = faulty(6.0, {"heartbeat_timeout": 2.0}, hang_role="llc", hang_at=1.5)
    from pbn.run import GraphError

    with pytest.raises(GraphError, match="node 'llc' hung"):
        run_beside(SPOOF_LLC, 60.0, cfg, tmp_path, clock="wall")
    b = open_bag(tmp_path / "f.mcap")
    t_fault = last_publish(b, tp.OFFSET_CMD.name, before_ns=first_halt_after(b, 0))
    assert_halted_fast(b, t_fault, "spoofed llc heartbeat + SIGSTOP llc")
    forged = json.loads((tmp_path / "out" / "metrics.json").read_text())["graph"]["forged_statuses"]
    record("forged llc heartbeat", forged=forged.get("llc", 0))
    assert forged.get("llc", 0) >= 2, forged


FLOOD = """
import sys, time, rclpy
from geometry_msgs.msg import PoseStamped
from pbn_interfaces_py import topics as tp
from pbn_ros import msgs
rclpy.init()
n = rclpy.create_node("flood")
pub = n.create_publisher(PoseStamped, tp.TIP_POSE.name, msgs.qos(tp.TIP_POSE))
from std_msgs.msg import Empty
started = []
n.create_subscription(Empty, tp.START.name, lambda m: started.append(1), msgs.qos(tp.START))
while not started:
    rclpy.spin_once(n, timeout_sec=0.05)
time.sleep(1.0)  # the insertion is under way
m = msgs.fill_pose(PoseStamped(), (0.0, 0.0, 0.0), (1, 0, 0, 0, 1, 0, 0, 0, 1), 0)
with open(sys.argv[2], "w") as f:
    f.write(str(time.time_ns()))
end = time.monotonic() + float(sys.argv[1])
k = 0
while time.monotonic() < end:
    pub.publish(m)
    k += 1
"""


def windows_short_of_answers(b, window: int, fraction: float) -> list[tuple[float, int]]:
    """(t, answered) of every window of `window` consecutive inserting control steps (the tip moved
    at each) in which fewer than (1 - fraction) x window of the states got segment targets
    answering them: by stamps, so the recorder's own lag under a flood cannot enter."""
    rows = sorted((msgs.stamp_to_ns(m.header.stamp), msgs.read_pose(m)[0]) for _t, m in decoded(b, tp.TIP_POSE_TRUE.name))
    stamps = np.array([r[0] for r in rows])
    moved = np.linalg.norm(np.diff(np.array([r[1] for r in rows]), axis=0), axis=1) > 0  # step i -> i+1
    answered = {msgs.stamp_to_ns(m.header.stamp) for _t, m in decoded(b, tp.SEGMENT_TARGETS.name)}
    got = np.array([s in answered for s in stamps[:-1]], dtype=int)
    need = window - int(np.floor(fraction * window))
    short = []
    for k in range(window - 1, len(got)):
        lo = k - window + 1
        if moved[lo:k + 1].all() and got[lo:k + 1].sum() < need:
            short.append((stamps[k] * 1e-9, int(got[lo:k + 1].sum())))
    return short


@pytest.mark.graph
def test_a_flood_of_poses_keeps_the_graph_live_or_halts_it_fast(tmp_path):
    """A second publisher floods /pbn/tip_pose as fast as it can (~10 kHz here) with a pose the
    gates reject (the controllers' inputs are keep-last, so the flood costs callbacks, not an
    unbounded queue). While the needle inserts, every window of safety.max_late_periods control
    steps (0.5 s) has more than half of its states answered by segment targets; a chain that falls
    under that halts (safety.max_late_fraction; a silent one at safety.targets_timeout), and then
    the tip moved <= 0.5 mm after the state the last targets answered."""
    import textwrap

    cfg = faulty(10.0, {"heartbeat_timeout": 5.0})
    start_file = tmp_path / "flood_start"
    script = textwrap.dedent(FLOOD).replace("sys.argv[2]", repr(str(start_file)))
    from pbn.run import GraphError

    try:
        run_beside(script, 60.0, cfg, tmp_path, clock="wall")
    except GraphError as exc:
        print("graph error:", exc)
    b = open_bag(tmp_path / "f.mcap")
    t0 = int(start_file.read_text())
    t_halt = first_halt_after(b, t0)
    t_end = t_halt if t_halt is not None else last_publish(b, tp.TIP_POSE_TRUE.name)
    ts = [m.publish_time for m in b.raw(tp.SEGMENT_TARGETS.name) if t0 < m.publish_time <= t_end]
    rate = len(ts) / ((t_end - t0) * 1e-9)
    print(f"flood: segment targets at {rate:.1f} Hz for {(t_end - t0) * 1e-9:.2f} s of flood"
          + (", then a halt" if t_halt is not None else ", no halt"))
    record("pose flood", targets_hz=rate, halted=t_halt is not None)
    short = windows_short_of_answers(b, cfg.safety.max_late_periods, cfg.safety.max_late_fraction)
    assert not short, f"inserting through {len(short)} windows with too few answered states (t, answered): {short[:5]}"
    if t_halt is not None:  # and when the chain fell behind, the halt came fast after its last targets
        # (by stamps: the recorder is flooded too, so its reception times of the tip lag)
        answered = max(msgs.stamp_to_ns(m.header.stamp) for t, m in decoded(b, tp.SEGMENT_TARGETS.name) if t <= t_halt)
        p = np.array([msgs.read_pose(m)[0] for _t, m in decoded(b, tp.TIP_POSE_TRUE.name)
                      if msgs.stamp_to_ns(m.header.stamp) >= answered])
        travel = float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0
        print(f"flood: {travel:.3f} mm of tip travel after the state the last targets answered")
        record("pose flood, halted", travel_mm=travel)
        assert travel <= BLIND_MM, travel


@pytest.mark.graph
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGHUP])
def test_when_pbn_run_dies_the_rig_stops_and_no_node_outlives_it(tmp_path, sig):
    """kill -9 (or SIGHUP) of `pbn run` during a wall-clock insertion: every node is gone within
    3 s (PR_SET_PDEATHSIG; SIGHUP: the ordered stop) and the tip moved <= 0.5 mm after it."""
    bag = tmp_path / "k.mcap"
    p = start_pbn_run(tmp_path, "--clock", "wall", "--record", str(bag), duration=20.0)
    head = read_until(p, "insertion starts")
    assert "insertion starts" in head, head
    children = pids(head)
    time.sleep(2.0)
    t_kill = time.time_ns()
    os.kill(p.pid, sig)
    try:
        p.communicate(timeout=30)
    finally:
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and not all(gone(q) for q in children.values()):
            time.sleep(0.05)
        alive = [r for r, q in children.items() if not gone(q)]
        for q in children.values():
            if not gone(q):
                os.kill(q, signal.SIGKILL)
    assert not alive, f"still running 3 s after pbn run died: {alive}"
    if not open_bag(bag).scan.complete:  # (kill -9: the recorder got SIGTERM and finished, normally)
        subprocess.run([sys.executable, "-m", "pbn.cli", "bag", "recover", str(bag), "-o", str(tmp_path / "r.mcap")],
                       check=True, capture_output=True)
        bag = tmp_path / "r.mcap"
    travel = tip_path(open_bag(bag), t_kill)
    print(f"pbn run killed ({sig.name}): {travel:.3f} mm of tip travel after it")
    record(f"pbn run {sig.name}", travel_mm=travel, orphans=len(alive))
    assert travel <= BLIND_MM


@pytest.mark.graph
@pytest.mark.parametrize("clock", ["sim", pytest.param("wall", marks=pytest.mark.xfail(strict=False, reason=(
    "open (issue 17 note): a frozen recorder's full readers block the keep-all writers of every node, so in "
    "real time the chain may stall into a tracker-loss halt (safe, stopped) before the recorder's heartbeat "
    "timeout names it")))])
def test_a_frozen_recorder_is_named_like_any_hung_node(tmp_path, clock):
    """SIGSTOP of the recorder: its heartbeat (/diagnostics `pbn_recorder`) goes silent, pbn run
    stops the graph safely and names it, instead of blaming the tracker or exiting 0 with a bag
    that covers a fraction of the run; what it wrote is recoverable."""
    from pbn.run import GraphError, run_graph

    cfg = faulty(8.0, {"heartbeat_timeout": 2.0}, hang_role="recorder", hang_at=1.0)
    with pytest.raises(GraphError, match="node 'recorder' hung"):
        run_graph(cfg, out=tmp_path / "out", quiet=True, figures=False, clock=clock, record=tmp_path / "f.mcap")
    r = subprocess.run([sys.executable, "-m", "pbn.cli", "bag", "recover", str(tmp_path / "f.mcap"),
                        "-o", str(tmp_path / "r.mcap")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


@pytest.mark.graph
def test_a_loop_that_cannot_keep_its_period_halts_and_says_why(tmp_path):
    """The controllers at 1 kHz (a 1 ms period no Python graph keeps on this machine): late periods
    are WARNed, and after safety.max_late_periods in a row (or more than safety.max_late_fraction
    of that many) the sim halts, saying why; the tip moved at most those periods' worth."""
    from pbn.run import GraphError

    cfg = faulty(4.0, {"max_late_periods": 20})
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, tracker_rate=1000.0))
    with pytest.raises(GraphError, match="ended HALTED.*missed (20 consecutive|\\d+ of the last 20) control periods.*max_late_periods"):
        run(cfg, tmp_path, clock="wall")
    b = open_bag(tmp_path / "f.mcap")
    # the whole run's tip travel, in stamp order (at 1 kHz the recorder receives late, so its
    # reception times are no clock here): the loop was late from its first targets on
    rows = sorted((msgs.stamp_to_ns(m.header.stamp), msgs.read_pose(m)[0]) for _t, m in decoded(b, tp.TIP_POSE_TRUE.name))
    p = np.array([r[1] for r in rows])
    travel = float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
    record("loop cannot keep its period", travel_mm=travel)
    assert travel <= BLIND_MM, travel


def test_pbn_run_leaves_its_key_for_pbn_resume_readable_only_by_its_user():
    import stat

    lock = DomainLock(78)
    try:
        assert lock.write_key("ab" * 32)
        f = lock.key_file()
        assert f.read_text().strip() == "ab" * 32
        assert stat.S_IMODE(f.stat().st_mode) == 0o600
    finally:
        lock.release()
    assert not f.exists()
