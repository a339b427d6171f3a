"""The viewer layouts shipped in config/ (README "Viewing a run in RViz or Foxglove") name only
what the contract has: topics of `pbn_interfaces_py.topics` with a QoS their writers can serve,
message fields that exist, and the graph's TF frames under the fixed frame `world`."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from pbn_interfaces_py import topics as tp
from pbn_ros import msgs

ROOT = Path(__file__).resolve().parents[1]
RVIZ = ROOT / "config" / "rviz" / "pbn.rviz"
FOXGLOVE = ROOT / "config" / "foxglove" / "pbn_layout.json"
CONTRACT = {t.name: t for t in tp.RECORDED}
FRAMES = {tp.WORLD_FRAME, tp.TIP_FRAME, tp.TARGET_FRAME, tp.TRACKER_FRAME}


def rviz_displays():
    manager = yaml.safe_load(RVIZ.read_text())["Visualization Manager"]
    return manager, manager["Displays"]


def test_rviz_subscribes_contract_topics_with_their_durability():
    """A transient-local reader never matches a volatile writer (and a volatile one misses the
    path, sent once): each display asks for exactly the durability of its topic."""
    _, displays = rviz_displays()
    named = [d for d in displays if isinstance(d.get("Topic"), dict)]
    assert {d["Topic"]["Value"] for d in named} >= {tp.PATH_MARKERS.name, tp.NEEDLE_MARKERS.name,
                                                    tp.VIRTUAL_TARGET.name, tp.TRACKING_ERROR.name}
    for d in named:
        q = d["Topic"]
        topic = CONTRACT.get(q["Value"])
        assert topic is not None, f"{d['Name']}: {q['Value']} is not a contract topic"
        assert q["Durability Policy"] == ("Transient Local" if topic.latched else "Volatile"), d["Name"]
        assert q["Reliability Policy"] == "Reliable" and q["History Policy"] == "Keep Last" and q["Depth"] >= 1


def test_rviz_shows_the_graph_s_frames_in_world():
    manager, displays = rviz_displays()
    assert manager["Global Options"]["Fixed Frame"] == tp.WORLD_FRAME
    (tf_display,) = [d for d in displays if d["Class"] == "rviz_default_plugins/TF"]
    assert tf_display["Enabled"] and tf_display["Show Axes"]
    assert set(tf_display["Frames"]) - {"All Enabled"} == FRAMES
    assert tf_display["Frames"][tp.TIP_FRAME]["Value"] and tf_display["Frames"][tp.TARGET_FRAME]["Value"]


def _foxglove():
    return json.loads(FOXGLOVE.read_text())


def _panel_ids(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _panel_ids(node["first"]) + _panel_ids(node["second"])


def _field_exists(topic: tp.Topic, path: list[str]) -> bool:
    obj = msgs.msg_class(topic)()
    for name in path:
        if not hasattr(obj, "get_fields_and_field_types") or name not in obj.get_fields_and_field_types():
            return False
        obj = getattr(obj, name)
    return isinstance(obj, float)


def test_foxglove_panels_name_contract_topics_and_fields():
    layout = _foxglove()
    assert sorted(_panel_ids(layout["layout"])) == sorted(layout["configById"])  # every panel is placed
    seen = set()
    for pid, cfg in layout["configById"].items():
        for topic in cfg.get("topics", {}):
            assert topic in CONTRACT, f"{pid}: {topic}"
            seen.add(topic)
        for p in cfg.get("paths", []):
            topic, *fields = p["value"].split(".")
            assert topic in CONTRACT and _field_exists(CONTRACT[topic], fields), f"{pid}: {p['value']}"
            seen.add(topic)
        if "topicPath" in cfg:
            assert cfg["topicPath"] in CONTRACT, pid
    assert {tp.PATH_MARKERS.name, tp.NEEDLE_MARKERS.name, tp.VIRTUAL_TARGET.name, tp.TRACKING_ERROR.name} <= seen


def test_foxglove_plots_the_tracking_error_position_and_shows_the_frames():
    cfg = _foxglove()["configById"]
    plotted = {p["value"] for c in cfg.values() for p in c.get("paths", []) if p.get("enabled")}
    assert {f"{tp.TRACKING_ERROR.name}.pose.position.{a}" for a in "xyz"} <= plotted
    (scene,) = [c for pid, c in cfg.items() if pid.startswith("3D!")]
    assert scene["followTf"] == tp.WORLD_FRAME
    frames = {k.removeprefix("frame:") for k in scene["transforms"]}
    assert frames == FRAMES and scene["transforms"][f"frame:{tp.TIP_FRAME}"]["visible"]
    assert scene["transforms"][f"frame:{tp.TARGET_FRAME}"]["visible"]


@pytest.mark.parametrize("path", [RVIZ, FOXGLOVE], ids=lambda p: p.name)
def test_the_readme_says_how_to_open_it(path):
    readme = (ROOT / "README.md").read_text()
    assert "## Viewing a run in RViz or Foxglove" in readme
    assert str(path.relative_to(ROOT)) in readme
