"""Bags written from an in-process run (pbn.loop.run), with the topics the graph's nodes publish,
so that what pbn.analysis / pbn.load make of a bag can be checked against the run it came from."""

from __future__ import annotations

from pathlib import Path


def bag_of_run(result, dst: Path, *, limited_every: int = 3, vt: bool = True) -> Path:
    """A bag of `result` as the graph's nodes publish it (true and measured tip, virtual target,
    tracking error, commands, joint states, the LLC's projected offsets and the allocator's
    targets, the config as `pbn` metadata); every `limited_every`-th projected offset request
    is 1 um off what the targets realise (the allocator limited there)."""
    from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from pbn.provenance import config_yaml
    from pbn_hlc import PathFollowingHLC
    from pbn_hlc.hlc import TipPose
    from pbn_interfaces_py import topics as tp
    from pbn_interfaces_py.needle import project
    from pbn_interfaces_py.rotations import rotation
    from pbn_record.writer import BagWriter
    from pbn_ros import msgs

    cfg, log, path = result.config, result.log, result.path
    hlc = PathFollowingHLC(cfg.hlc, path, cfg.needle.v1, cfg.needle.kmax)
    off = cfg.needle.offset_ref
    topics = [tp.TIP_POSE_TRUE, tp.TIP_POSE, tp.TRACKING_ERROR, tp.COMMAND_REF, tp.REALISED_COMMAND,
              tp.JOINT_STATES, tp.OFFSET_CMD, tp.SEGMENT_TARGETS] + ([tp.VIRTUAL_TARGET] if vt else [])
    with BagWriter(dst) as w:
        for t in topics:
            w.add_topic(t.name, t.type)

        def put(topic, msg, ns):
            w.write(topic.name, serialize_message(msg), ns, ns)

        for k, t in enumerate(log["t"]):
            ns = round(float(t) * 1e9)
            p = (log["x"][k], log["y"][k], log["z"][k])
            R = rotation(log["phi"][k], log["theta"][k], log["psi"][k])
            put(tp.TIP_POSE_TRUE, msgs.fill_pose(PoseStamped(), p, R, ns), ns)
            put(tp.TIP_POSE, msgs.fill_pose(PoseStamped(), p, R, ns), ns)
            s = float(log["s"][k])
            p_p, R_p, _, _ = path.lookup(s)
            if vt:
                put(tp.VIRTUAL_TARGET, msgs.fill_pose(PoseStamped(), p_p, R_p, ns), ns)
            hlc.s = s
            e = hlc.errors(TipPose(p, R))
            put(tp.TRACKING_ERROR, msgs.fill_pose(PoseStamped(), e[:3], rotation(*e[3:]), ns, tp.TARGET_FRAME), ns)
            put(tp.COMMAND_REF, msgs.fill_command(TwistStamped(), log["vy_ref"][k], log["vz_ref"][k], 1.0, ns), ns)
            put(tp.REALISED_COMMAND, msgs.fill_command(TwistStamped(), log["vy"][k], log["vz"][k], 1.0, ns), ns)
            S = tuple(log[f"S{i}"][k] for i in range(1, 5))
            put(tp.JOINT_STATES, msgs.fill_joint_state(JointState(), S, ns), ns)
            put(tp.SEGMENT_TARGETS, msgs.fill_joint_state(JointState(), S, ns), ns)
            dy, dz = project(S, off)
            if k % limited_every == 0:
                dy += 1e-6 / off
            cmd = Vector3Stamped()
            msgs.ns_to_stamp(ns, cmd.header.stamp)
            cmd.vector.y, cmd.vector.z = dy, dz
            put(tp.OFFSET_CMD, cmd, ns)
        w.add_metadata("pbn", {"config_yaml": config_yaml(cfg), "config_name": cfg.name})
    return dst
