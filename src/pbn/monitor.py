"""The orchestrator's own node: waits for the graph, starts the insertion, records what happened.

It subscribes to the ground truth and the controllers' outputs, keeps one row per control step
(paired by stamp), and turns them into the same log columns as the in-process loop so that
`compute_metrics` and `write_figures` work on both.
"""

from __future__ import annotations

import math

import numpy as np

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.needle import project
from pbn_interfaces_py.node import publisher, subscription
from pbn_sim.plant import euler_zyx

# (topic, minimum publishers, minimum subscribers besides this monitor) for a connected graph
EXPECTED = ((tp.JOINT_STATES, 1, 2), (tp.TIP_POSE_TRUE, 1, 1), (tp.TIP_POSE, 1, 2), (tp.COMMAND_REF, 1, 1),
            (tp.OFFSET_CMD, 1, 1), (tp.SEGMENT_TARGETS, 1, 1), (tp.START, 0, 1))


def make_monitor(cfg):
    import rclpy.node

    class Monitor(rclpy.node.Node):
        def __init__(self):
            super().__init__("pbn_run")
            self.cfg = cfg
            self.rows: dict[int, dict] = {}
            self.last_t = -1.0
            self.last_err = float("nan")
            self.pub_start = publisher(self, tp.START)
            self.diagnostics: dict[str, dict] = {}
            subscription(self, tp.DIAGNOSTICS, self.on_diag)
            for topic, key in ((tp.TIP_POSE_TRUE, "true"), (tp.TRACKING_ERROR, "err"), (tp.COMMAND_REF, "ref"),
                               (tp.REALISED_COMMAND, "real"), (tp.JOINT_STATES, "joints")):
                subscription(self, topic, lambda m, k=key: self.on(k, m))

        def on(self, key: str, msg) -> None:
            ns = tp.stamp_to_ns(msg.header.stamp)
            self.rows.setdefault(ns, {})[key] = msg
            if key == "true":
                self.last_t = max(self.last_t, ns * 1e-9)
            elif key == "err":
                p = msg.pose.position
                self.last_err = 1000.0 * math.sqrt(p.x ** 2 + p.y ** 2 + p.z ** 2)

        def on_diag(self, msg) -> None:
            for st in msg.status:
                self.diagnostics[st.name] = {"level": int.from_bytes(st.level, "little") if isinstance(st.level, bytes)
                                             else int(st.level), "message": st.message,
                                             **{kv.key: _num(kv.value) for kv in st.values}}

        def missing(self) -> list[str]:
            """What the graph still lacks (empty when connected)."""
            out = []
            for topic, pubs, subs in EXPECTED:
                np_, ns_ = self.count_publishers(topic.name), self.count_subscribers(topic.name)
                own_subs = sum(s.topic_name == topic.name for s in self.subscriptions)
                own_pubs = sum(p.topic_name == topic.name for p in self.publishers)
                if np_ - own_pubs < pubs or ns_ - own_subs < subs:
                    out.append(f"{topic.name} ({np_} publishers, {ns_} subscribers)")
            return out

        def start(self) -> None:
            self.pub_start.publish(tp.msg_class(tp.START)())

        def log(self) -> dict[str, np.ndarray]:
            return rows_to_log(self.cfg, self.rows)

    return Monitor()


def _num(v: str):
    try:
        return int(v)
    except ValueError:
        try:
            return float(v)
        except ValueError:
            return v


def rows_to_log(cfg, rows: dict[int, dict]) -> dict[str, np.ndarray]:
    """Log columns (as pbn.loop.COLUMNS, plus pos_err/ang_err) from the recorded messages."""
    nd = cfg.needle
    stamps = sorted(s for s, d in rows.items() if {"true", "err", "ref", "real", "joints"} <= d.keys())
    out: dict[str, list] = {k: [] for k in ("t", "x", "y", "z", "phi", "theta", "psi", "s", "vy_ref", "vz_ref",
                                            "vy", "vz", "vy_est", "vz_est", "fy", "fz", "dy", "dz", "S1", "S2",
                                            "S3", "S4", "hlc_sat", "alloc_limited", "pos_err", "ang_err")}
    joint_stamps = sorted(s for s, d in rows.items() if "joints" in d)
    next_joints = {a: rows[b]["joints"] for a, b in zip(joint_stamps, joint_stamps[1:])}
    for ns in stamps:
        d = rows[ns]
        t = ns * 1e-9
        p, R = tp.read_pose(d["true"])
        ph, th, ps = euler_zyx(R)
        r, Re = tp.read_pose(d["err"])
        vy_ref, vz_ref = tp.read_command(d["ref"])
        vy, vz = tp.read_command(d["real"])
        # S realised for this step = the joint states of the next step (what the allocator sent)
        S = tp.joint_positions_mm(next_joints.get(ns, d["joints"]))
        dy, dz = project(S, nd.offset_ref)
        fy, fz = cfg.disturbance(t)
        vals = dict(t=t, x=p[0], y=p[1], z=p[2], phi=ph, theta=th, psi=ps, s=float("nan"), vy_ref=vy_ref,
                    vz_ref=vz_ref, vy=vy, vz=vz, vy_est=float("nan"), vz_est=float("nan"), fy=fy, fz=fz, dy=dy,
                    dz=dz, S1=S[0], S2=S[1], S3=S[2], S4=S[3],
                    hlc_sat=float(math.hypot(vy_ref, vz_ref) >= nd.kmax * nd.v1 * (1 - 1e-9)),
                    alloc_limited=float("nan"), pos_err=math.sqrt(sum(v * v for v in r)),
                    ang_err=math.acos(max(-1.0, min(1.0, Re[0]))))
        for k, v in vals.items():
            out[k].append(v)
    return {k: np.array(v, dtype=float) for k, v in out.items()}
