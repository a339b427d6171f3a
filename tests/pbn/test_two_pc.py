"""The two-PC recipe (README "Across machines") for real: two network namespaces joined by a veth
pair stand for the controller PC ("a", 10.77.0.1) and the rig PC ("b", 10.77.0.2); see
tests/netns_helpers.py.

- Discovery across the link: SUBNET multicast, and LOCALHOST with ROS_STATIC_PEERS; LOCALHOST
  alone does not cross (each namespace has its own loopback); nothing crosses a cut link.
- The rig rehearsal (slow): on the rig side the example serial driver under the driver node
  against the fake rig on a pty, the OpenIGTLink tracker source reading a pyigtl server fed by
  the needle plant with the Aurora-like tracker model (tests/rig_world.py), and a recorder; on
  the controller side `pbn run` with graph.external: [sim, tracker] (estimator, HLC, LLC,
  allocator, safety). The insertion converges; then the cable is pulled and the rig stops
  inserting by itself (the driver node's command_timeout), read from what the device did.
- The link cut with the simulated driver (SimDriver) as the rig, read from the rig's bag.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from graph_helpers import ROOT, free_port, next_domain
from fault_figures import record
from netns_helpers import PYTHON, NetnsPair, netns_pair, ros_env  # noqa: F401 - netns_pair: the fixture

pytestmark = pytest.mark.graph

TALK = """
import sys, time, rclpy
from std_msgs.msg import String
rclpy.init()
n = rclpy.create_node("two_pc_" + sys.argv[1])
got = []
if sys.argv[1] == "talk":
    pub = n.create_publisher(String, "/two_pc", 10)
else:
    n.create_subscription(String, "/two_pc", lambda m: got.append(m.data), 10)
end = time.monotonic() + float(sys.argv[2])
i, matched = 0, None
while time.monotonic() < end and len(got) < 5:
    if sys.argv[1] == "talk":
        pub.publish(String(data=f"m{i}")); i += 1
        if matched is None and pub.get_subscription_count():
            matched = time.monotonic()
        if matched is not None and time.monotonic() > matched + 3.0:
            break  # (the listener has had 30 messages' time)
    rclpy.spin_once(n, timeout_sec=0.1)
print(len(got), flush=True)
"""


def talk_listen(pair: NetnsPair, env_a: dict, env_b: dict, seconds: float = 8.0) -> int:
    """Messages a listener in b got from a talker in a (it stops at 5)."""
    lis = pair.popen("b", [PYTHON, "-c", TALK, "listen", seconds], env=env_b, stdout=subprocess.PIPE, text=True)
    tlk = pair.popen("a", [PYTHON, "-c", TALK, "talk", seconds], env=env_a, stdout=subprocess.DEVNULL)
    out, _ = lis.communicate(timeout=seconds + 60)
    tlk.wait(seconds + 60)
    return int(out.strip() or 0)


@pytest.mark.parametrize("mode", ["subnet", "static_peers", "localhost"])
def test_discovery_across_the_link(netns_pair, mode):
    d = next_domain()
    if mode == "subnet":
        ea, eb = ros_env("SUBNET", d), ros_env("SUBNET", d)
    elif mode == "static_peers":
        ea, eb = (ros_env("LOCALHOST", d, peers=netns_pair.addr["b"]),
                  ros_env("LOCALHOST", d, peers=netns_pair.addr["a"]))
    else:
        ea, eb = ros_env("LOCALHOST", d), ros_env("LOCALHOST", d)
    got = talk_listen(netns_pair, ea, eb, 6.0 if mode == "localhost" else 20.0)
    if mode == "localhost":
        assert got == 0, "localhost discovery must not reach the other host"
        return
    assert got == 5
    netns_pair.cut()
    assert talk_listen(netns_pair, ea, eb, 6.0) == 0, "a cut link carries nothing (no shared-memory path)"


# --------------------------------------------------------------------------------------------- the rig
DEVICE = "NeedleToTracker"
# safety.pose_timeout for the rehearsals: 0.15 s (the shipped value, for a dedicated rig PC) halted
# two rehearsals of three here at 5-6 s, on a 2-core machine shared with other test runs (load
# average 7-10); the halt is what it should do then, but it is not what these tests are about
POSE_TIMEOUT = 0.5
# [mm] the true position error at the cut (RMS of its last second, 45 s into Case 1): the in-process
# loop of case1_aurora (seed 1) is at 0.06 mm at 40 s and below 0.1 mm from 40 to 60 s;
# docs/tracker_study.md's goal for the Aurora-like runs is RMS <= 0.3 mm (worst of ten seeds 0.19
# mm, final 0.028 mm at 120 s). Real time on a loaded machine adds jitter: the goal, 0.3 mm, not 0.1
FINAL_ERROR_MM = 0.3
SERIAL = "pbn_drivers.serial_driver:SerialLineDriver"


def tail_json(path: Path, key: str) -> dict | None:
    """The last JSON line of a log that has `key` (None if none yet)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            f.seek(max(0, f.tell() - 4096))
            lines = f.read().decode(errors="replace").splitlines()[1:]
    except OSError:
        return None
    for line in reversed(lines):
        try:
            d = json.loads(line)
        except ValueError:
            continue
        if key in d:
            return d
    return None


def wait_for(cond, timeout: float, what: str, logs=()):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}\n"
                         + "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in logs if p.exists()))


class TwoPC:
    """The controller PC (namespace a: `pbn run`, graph.external: [sim, tracker]) and the rig PC
    (namespace b: the driver node, the tracker, a recorder of every topic), on one config."""

    def __init__(self, pair: NetnsPair, tmp: Path, base: str, discovery: str, duration: float, **sections):
        self.pair, self.tmp = pair, tmp
        self.domain = next_domain()
        self.discovery = discovery
        # the rig template's layout (config/rig_example.yaml): composed controllers under SCHED_FIFO
        graph = {"domain_id": self.domain, "external": ["sim", "tracker"], "realtime_priority": 20,
                 "compose": ["estimator+hlc+llc+allocator"]}
        if discovery == "subnet":
            graph["discovery"] = "subnet"
        else:  # localhost discovery and the other host as a static peer (the controller's config)
            graph["static_peers"] = [pair.addr["b"]]
        data = {"extends": str(ROOT / "config" / base), "sim": {"duration": duration}, "graph": graph}
        for k, v in sections.items():
            data.setdefault(k, {}).update(v)
        self.cfg_file = tmp / "cfg.yaml"
        self.cfg_file.write_text(yaml.safe_dump(data))
        from pbn.config import load_config

        self.cfg = load_config(self.cfg_file)
        self.logs: dict[str, Path] = {}
        self.procs: dict[str, subprocess.Popen] = {}

    def env(self, side: str) -> dict:
        """What pbn run sets for its nodes (pbn.processes.environment), on side a; the same on the
        rig with the controller as its static peer."""
        if self.discovery == "subnet":
            return ros_env("SUBNET", self.domain)
        return ros_env("LOCALHOST", self.domain, peers=self.pair.addr["b" if side == "a" else "a"])

    def start(self, name: str, side: str, argv: list, **kw) -> subprocess.Popen:
        log = self.logs[name] = self.tmp / f"{name}.log"
        p = self.pair.popen(side, argv, env=kw.pop("env", None) or self.env(side), stdout=open(log, "w"),
                            stderr=subprocess.STDOUT, **kw)
        self.procs[name] = p
        return p

    def role_params(self, role: str) -> Path:
        """The params file pbn run would give `role` (pbn.graph.node_params, --clock wall)."""
        from pbn.graph import node_params, write_params

        return write_params(self.tmp, role, node_params(self.cfg, role, "wall"))

    def start_rig(self, driver_args: list[str], tracker: bool = True, rt: int = 20) -> None:
        """The recorder, the driver node and the tracker source on the rig; the driver and the
        tracker under SCHED_FIFO `rt` (what graph.realtime_priority gives the chain on the
        controller side, and what a rig PC would do; 0 = normal)."""
        fifo = ["chrt", "-f", str(rt)] if rt else []
        self.start("recorder", "b", [PYTHON, "-m", "pbn.cli", "record", "-o", self.tmp / "rig.mcap"])
        wait_for(lambda: "recording" in self.logs["recorder"].read_text(), 60, "the rig's recorder",
                 [self.logs["recorder"]])
        self.start("driver", "b", [*fifo, PYTHON, "-u", "-m", "pbn_drivers.driver_node", "--ros-args", "--params-file",
                                   self.role_params("sim"), *driver_args])
        if tracker:
            self.start("tracker", "b", [*fifo, PYTHON, "-u", "-m", "pbn_tracking.igtl_node", "--ros-args",
                                        "--params-file", self.role_params("tracker")])

    def start_controllers(self) -> None:
        self.start("pbn_run", "a", [PYTHON, "-m", "pbn.cli", "run", "--config", self.cfg_file, "--clock", "wall",
                                    "--record", self.tmp / "ctl.mcap", "--out", self.tmp / "out", "--quiet",
                                    "--no-figures"])

    def halted_early(self) -> bool:
        """The rig halted (a false tracker loss on a loaded machine, say) before any cut."""
        return not self.pair.cuts and "HALT at step" in self.logs["driver"].read_text()

    def connected(self) -> bool:
        return "graph connected" in self.logs["pbn_run"].read_text()

    def stop(self, order=("pbn_run", "driver", "tracker", "world", "recorder")) -> dict[str, int]:
        """Ctrl-C each in order (the controllers first: they stop in order and write their
        metrics); SIGKILL after 30 s. Their exit codes."""
        codes = {}
        for name in order:
            p = self.procs.get(name)
            if p is None:
                continue
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
            try:
                codes[name] = p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
                codes[name] = p.wait()
        return codes

    def dump(self) -> str:
        return "\n".join(f"--- {n}\n{p.read_text()[-4000:]}" for n, p in self.logs.items() if p.exists())


def world_log(path: Path) -> tuple[dict[str, np.ndarray], list[tuple[float, tuple]]]:
    """The rig world's ticks as arrays (mono, wall, t, v, S (n, 4), x (n, 6)) and its sent samples."""
    ticks, sent = [], []
    for line in path.read_text().splitlines():
        try:
            d = json.loads(line)
        except ValueError:
            continue  # a torn last line
        if "sent" in d:
            sent.append((d["sent"], tuple(d["p"])))
        else:
            ticks.append(d)
    out = {k: np.array([d[k] for d in ticks], dtype=float) for k in ("mono", "wall", "ts", "t", "v", "S", "x")}
    return out, sent


def true_error_mm(w: dict, vt: list[tuple[int, tuple]]) -> np.ndarray:
    """|true tip - virtual target| (mm) for each (stamp ns, virtual target mm): the true tip at the
    stamp, interpolated in the rig world's log by the TRANSFORM timestamps it sent (the pose's
    stamp; the estimator's output at a stamp is its state at that time)."""
    stamps = np.array([s * 1e-9 for s, _ in vt])
    p = np.stack([np.interp(stamps, w["ts"], w["x"][:, i]) for i in range(3)], axis=1)
    return np.linalg.norm(p - np.array([q for _, q in vt]), axis=1)


def start_world(two: TwoPC, igtl_port: int, servo_rate: float = 40.0) -> str:
    """tests/rig_world.py in the rig namespace; the serial port of its device."""
    two.world_log = two.tmp / "world.jsonl"
    # the rig world is the hardware and the physics: it must not be descheduled by the load of a
    # shared 2-core test machine (it stalled up to 0.6 s at normal priority), hence SCHED_FIFO 30
    two.start("world", "b", ["chrt", "-f", "30", PYTHON, "-u", ROOT / "tests" / "rig_world.py", "--config", two.cfg_file,
                             "--servo-rate", servo_rate,
                             "--igtl-port", igtl_port, "--stamp", "world", "--device", DEVICE, "--log", two.world_log])
    first = wait_for(lambda: two.logs["world"].read_text().partition("\n")[0] if "\n" in two.logs["world"].read_text()
                     else None, 60, "the rig world's serial port", [two.logs["world"]])
    return json.loads(first)["port"]


@pytest.mark.slow
def test_rig_rehearsal_serial_driver_igtl_tracker_across_two_pcs(netns_pair, tmp_path):
    t_cut_at = 45.0  # [s] of insertion: converged by then (the loop: 0.06 mm at 40 s; FINAL_ERROR_MM)
    igtl = 18944
    two = TwoPC(netns_pair, tmp_path, "case1_aurora.yaml", "subnet", duration=120.0,
                igtl={"host": "127.0.0.1", "port": igtl, "device": DEVICE, "stamp": "message"}, tracking={"rate_hz": 100.0},
                safety={"pose_timeout": POSE_TIMEOUT})
    port = start_world(two, igtl)
    two.start_rig(["-p", f"driver:={SERIAL}", "-p", f"driver.port:={port}"])
    two.start_controllers()
    try:
        wait_for(two.connected, 180, "the controllers' graph across the link", [two.logs["pbn_run"]])
        wait_for(lambda: two.halted_early() or (tail_json(two.world_log, "t") or {}).get("t", 0) >= t_cut_at,
                 60 + 2 * t_cut_at,
                 f"{t_cut_at:g} s of insertion on the rig", list(two.logs.values()))
        assert not two.halted_early(), "the rig halted before the cut\n" + two.dump()
        t_cut = netns_pair.cut()
        time.sleep(3.0)
    finally:
        codes = two.stop()
    assert codes["driver"] == 0 and codes["world"] == 0, two.dump()
    w, _sent = world_log(two.world_log)
    halt = halt_after_cut(w, t_cut)
    print(f"rig halt after the cut: {halt['latency_s'] * 1e3:.0f} ms, insertion travel {halt['travel_mm']:.3f} mm, "
          f"segments moved {halt['segments_mm']:.4f} mm afterwards")
    record("link cut, serial rig", halt_s=halt["latency_s"], travel_mm=halt["travel_mm"])
    assert halt["latency_s"] <= 0.5 and halt["travel_mm"] <= 0.5, halt
    assert halt["segments_mm"] < 1e-3, "the segments hold after the stop"
    rig = open_rig_bag(tmp_path / "rig.mcap")
    driver = rig["driver_diag"][-1]
    assert int(driver["stale_events"]) >= 1 and "command_timeout" in driver["message"], driver
    # the driver's own /joint_states (what it read from the device with P?) hold after the stop too
    held = {tuple(round(v, 4) for v in S) for t_ns, S in rig["joints"] if t_ns * 1e-9 > halt["stop_wall"] + 0.1}
    assert len(held) == 1, sorted(held)[:3]

    # convergence: the true tip (the rig world's) against the HLC's virtual target, the last second
    # before the cut
    # the poses (and so the virtual targets) are stamped in insertion time (tracking.time_base:
    # insertion); the tracker's stamp_offset_ns maps them back to the TRANSFORM timestamps
    offset = int(rig["tracker_diag"][-1]["stamp_offset_ns"])
    assert offset > 0, rig["tracker_diag"][-1]
    vt = [(s, p) for s, p, t_log in rig["vt"] if t_log * 1e-9 < halt["cut_wall"]]
    assert 0 <= vt[0][0] * 1e-9 < 5.0, vt[0]  # insertion time, not the sender's clock
    err = true_error_mm(w, [(s + offset, p) for s, p in vt])
    stamps = np.array([s for s, _ in vt]) * 1e-9
    final = float(np.sqrt(np.mean(err[stamps > stamps[-1] - 1.0] ** 2)))
    early = float(err[np.searchsorted(stamps, stamps[0] + 5.0)])
    print(f"true position error: {early:.3f} mm after 5 s, {final:.3f} mm (RMS, last 1 s) at the cut "
          f"after {stamps[-1] - stamps[0]:.1f} s")
    assert early > 1.0  # (the initial error, 2.8 mm, is there to converge from)
    record("rehearsal convergence", final_mm=final)
    # (was 1.6-2.4 mm while the allocator budgeted from the lagging measured offsets and the
    # driver limited each command as it came; now 0.02-0.19 mm in three runs)
    assert final <= FINAL_ERROR_MM, f"the insertion did not converge across the two PCs: {final:.3f} mm at the cut"


def halt_after_cut(w: dict, t_cut: float) -> dict:
    """From the rig world's log (what the device did): the time from the cut to the insertion
    stage's stop, the insertion travel meanwhile (integral of the device's speed), and how far the
    segments moved after the stop."""
    after = w["mono"] >= t_cut
    assert after.any() and (w["v"][after][:1] > 0).all(), "inserting at the cut"
    i_cut = int(np.argmax(after))
    stopped = after & (w["v"] == 0)
    assert stopped.any(), "the insertion never stopped after the cut"
    i_stop = int(np.argmax(stopped))
    dt = np.diff(w["mono"][i_cut - 1:i_stop + 1])
    travel = float(np.sum(w["v"][i_cut - 1:i_stop] * dt)) - w["v"][i_cut - 1] * (t_cut - w["mono"][i_cut - 1])
    assert (w["v"][i_stop:] == 0).all(), "it stays stopped"
    return {"latency_s": float(w["mono"][i_stop] - t_cut), "travel_mm": travel,
            "segments_mm": float(np.abs(w["S"][i_stop:] - w["S"][i_stop]).max()),
            "stop_wall": float(w["wall"][i_stop]), "cut_wall": float(np.interp(t_cut, w["mono"], w["wall"]))}


def open_rig_bag(path: Path) -> dict:
    """What the rig's recorder got: the driver's diagnostics (dicts), its joint states (publish
    time ns, offsets mm), the virtual targets (stamp ns, position mm, log time ns)."""
    from pbn_interfaces_py import topics as tp
    from pbn_record.reader import open_bag
    from pbn_ros import msgs
    from pbn_ros.bag import decoded

    b = open_bag(path)
    assert b.scan.complete
    diag = [{"message": st.message, **{kv.key: kv.value for kv in st.values}}
            for _t, arr in decoded(b, tp.DIAGNOSTICS.name) for st in arr.status if st.name == "needle_sim"]
    tracker = [{kv.key: kv.value for kv in st.values}
               for _t, arr in decoded(b, tp.DIAGNOSTICS.name) for st in arr.status if st.name == "em_tracker"]
    from rclpy.serialization import deserialize_message

    js = [(r.publish_time, msgs.joint_positions_mm(deserialize_message(r.data, msgs.msg_class(tp.JOINT_STATES))))
          for r in b.raw(tp.JOINT_STATES.name)]
    vt = [(msgs.stamp_to_ns(m.header.stamp), msgs.read_pose(m)[0], t) for t, m in decoded(b, tp.VIRTUAL_TARGET.name)]
    return {"driver_diag": diag, "tracker_diag": tracker, "joints": js, "vt": vt, "bag": b}


def test_link_cut_with_the_simulated_driver_halts_the_rig(netns_pair, tmp_path):
    """The rig side is the driver node with its default SimDriver and the sim's tracker node;
    discovery by static peers (LOCALHOST + ROS_STATIC_PEERS). The cable is pulled 5 s into the
    insertion; the rig's bag shows the tip stop by itself."""
    from pbn_interfaces_py import topics as tp
    from pbn_ros import msgs
    from pbn_ros.bag import decoded

    two = TwoPC(netns_pair, tmp_path, "case1.yaml", "static_peers", duration=30.0,
                safety={"pose_timeout": POSE_TIMEOUT})
    two.start_rig([], tracker=False)
    two.start("tracker", "b", ["chrt", "-f", "20", PYTHON, "-u", "-m", "pbn_sim.tracker_node", "--ros-args",
                               "--params-file", two.role_params("tracker")])
    two.start_controllers()
    try:
        wait_for(two.connected, 180, "the controllers' graph across the link", [two.logs["pbn_run"]])
        time.sleep(5.0)
        assert not two.halted_early(), "the rig halted before the cut\n" + two.dump()
        cut_wall = time.time()
        netns_pair.cut()
        time.sleep(3.0)
    finally:
        codes = two.stop()
    assert codes["driver"] == 0, two.dump()
    rig = open_rig_bag(tmp_path / "rig.mcap")
    truth = [(r.publish_time * 1e-9, msgs.read_pose(m)[0])
             for r, (_t, m) in zip(rig["bag"].raw(tp.TIP_POSE_TRUE.name), decoded(rig["bag"], tp.TIP_POSE_TRUE.name))]
    assert truth and truth[-1][0] > cut_wall + 2.0, "the driver went on publishing after the cut"
    before = [(t, p) for t, p in truth if t <= cut_wall]
    final = truth[-1][1]
    moving = [t for (t, p), (_, q) in zip(truth, truth[1:]) if math.dist(p, q) > 1e-9]
    t_stop = max(moving) if moving else before[-1][0]
    travel = math.dist(before[-1][1], final)
    print(f"sim rig: stopped {(t_stop - cut_wall) * 1e3:.0f} ms after the cut, tip travel {travel:.3f} mm; "
          f"{len(before)} poses before the cut")
    assert len(before) > 100, "the insertion ran before the cut"
    record("link cut, simulated rig", halt_s=t_stop - cut_wall, travel_mm=travel)
    assert t_stop - cut_wall <= 0.5 and travel <= 0.5
    driver = rig["driver_diag"][-1]
    assert int(driver["stale_events"]) >= 1 and "command_timeout" in driver["message"], driver
