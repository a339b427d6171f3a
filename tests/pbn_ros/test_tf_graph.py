"""TF in a `pbn run --record` bag: /tf and /tf_static place every frame any header of the bag
names, and world -> tip / world -> virtual_target are the very poses of /pbn/tip_state (or
/pbn/tip_pose without the estimator) and /pbn/virtual_target, stamp by stamp."""

from __future__ import annotations

import dataclasses

import pytest

from graph_helpers import config
from pbn.run import run_graph
from pbn_interfaces_py import topics as tp
from pbn_record.reader import open_bag
from pbn_ros import msgs
from pbn_ros.bag import decoded

pytestmark = pytest.mark.graph

TF_TOPICS = (tp.TF.name, tp.TF_STATIC.name)


@pytest.fixture(scope="module", params=[True, False], ids=["estimator", "no_estimator"])
def bag(request, tmp_path_factory):
    """A 2 s Case 1 run, recorded: with the estimator (it owns `tip`) and without (the tracker does)."""
    tmp = tmp_path_factory.mktemp("tf")
    cfg = config(2.0)
    cfg = dataclasses.replace(cfg, estimator=dataclasses.replace(cfg.estimator, enabled=request.param))
    run_graph(cfg, out=tmp / "out", quiet=True, figures=False, record=tmp / "run.mcap", argv=["pbn", "run"])
    return request.param, open_bag(tmp / "run.mcap")


def frames_named(msg) -> set[str]:
    """Every non-empty frame_id / child_frame_id anywhere in a message (headers, markers, paths)."""
    out: set[str] = set()
    if isinstance(msg, (list, tuple)):
        for m in msg:
            out |= frames_named(m)
        return out
    if not hasattr(msg, "get_fields_and_field_types"):
        return out
    for field, typ in msg.get_fields_and_field_types().items():
        value = getattr(msg, field)
        if field in ("frame_id", "child_frame_id"):
            out |= {value} if value else set()
        elif "/" in typ:  # a nested message or a sequence of them
            out |= frames_named(value)
    return out


def transforms(b, topic: str):
    return [t for _, m in decoded(b, topic) for t in m.transforms]


def test_every_frame_a_header_names_is_placed_in_world(bag):
    _, b = bag
    named: set[str] = set()
    for topic in b.topics:
        if topic not in TF_TOPICS:
            for _, m in decoded(b, topic):
                named |= frames_named(m)
    assert {tp.WORLD_FRAME, tp.TIP_FRAME, tp.TARGET_FRAME} <= named  # what the graph's headers say
    parent = {t.child_frame_id: t.header.frame_id for topic in TF_TOPICS for t in transforms(b, topic)}
    for frame in named - {tp.WORLD_FRAME}:
        seen, f = set(), frame
        while f != tp.WORLD_FRAME:
            assert f in parent and f not in seen, f"frame {frame!r} has no TF path to world ({parent})"
            seen.add(f)
            f = parent[f]


def test_the_static_registration_is_in_the_bag(bag):
    _, b = bag
    (t,) = transforms(b, tp.TF_STATIC.name)
    assert (t.header.frame_id, t.child_frame_id) == (tp.WORLD_FRAME, tp.TRACKER_FRAME)
    r, q = t.transform.translation, t.transform.rotation
    assert (r.x, r.y, r.z, q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)  # the sim's tracker: identity


def _by_stamp(b, topic: str, pose_of) -> dict[int, tuple]:
    out = {}
    for _, m in decoded(b, topic):
        p, o = pose_of(m)
        out[msgs.stamp_to_ns(m.header.stamp)] = (p.x, p.y, p.z, o.x, o.y, o.z, o.w)
    return out


def _tf_by_stamp(b, child: str) -> dict[int, tuple]:
    out = {}
    for t in transforms(b, tp.TF.name):
        if t.child_frame_id == child:
            assert t.header.frame_id == tp.WORLD_FRAME
            r, q = t.transform.translation, t.transform.rotation
            out.setdefault(msgs.stamp_to_ns(t.header.stamp), set()).add((r.x, r.y, r.z, q.x, q.y, q.z, q.w))
    return out


def _assert_same(tf_poses: dict, poses: dict) -> None:
    assert poses and set(tf_poses) == set(poses)  # one transform per control step, stamped like its pose
    for ns, pose in poses.items():
        assert tf_poses[ns] == {pose}, ns  # exactly the topic's numbers: SI, no second conversion


def test_world_to_tip_is_the_tip_state_source_s_pose(bag):
    estimator, b = bag
    if estimator:
        poses = _by_stamp(b, tp.TIP_STATE.name, lambda m: (m.pose.pose.position, m.pose.pose.orientation))
    else:
        poses = _by_stamp(b, tp.TIP_POSE.name, lambda m: (m.pose.position, m.pose.orientation))
    _assert_same(_tf_by_stamp(b, tp.TIP_FRAME), poses)


def test_world_to_virtual_target_is_the_virtual_target(bag):
    _, b = bag
    poses = _by_stamp(b, tp.VIRTUAL_TARGET.name, lambda m: (m.pose.position, m.pose.orientation))
    _assert_same(_tf_by_stamp(b, tp.TARGET_FRAME), poses)
