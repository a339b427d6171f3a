"""`pbn replay`: the controller cores, fed a lockstep bag's recorded poses and joint states offline,
reproduce the graph's commands bit for bit; other settings give other commands (open loop); a bag
without the needed topics is refused with their names."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from graph_helpers import config

from pbn.cli import main
from pbn.config import parse_config
from pbn.replay import COMPARED, replay_bag
from pbn.run import run_graph
from pbn_interfaces_py.errors import PbnError
from pbn_record.reader import scan
from pbn_record.writer import BagWriter

pytestmark = pytest.mark.graph

DURATION = 3.0


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("replay")
    path = tmp / "x.mcap"
    run_graph(config(DURATION), out=tmp / "run", quiet=True, figures=False, record=path)
    return path


def test_same_config_reproduces_every_command_exactly(bag):
    res = replay_bag(bag)
    s = res.summary
    assert s["config_source"] == "bag" and s["joints_pairing"] == "stamp" and s["open_loop"]
    n_steps = round(DURATION / s["control_period_s"]) + 1  # t = 0, dt_c, ..., duration
    for t in COMPARED:
        d = s["topics"][t.name]
        # bit for bit: same float64 inputs, same parameters, same deterministic cores and order
        assert d["max_abs_diff"] == 0.0, (t.name, d)
        assert d["identical_steps"] == d["steps_compared"] == d["recorded_steps"] == d["replayed_steps"] == n_steps
        assert d["only_recorded"] == d["only_replayed"] == 0
        assert res.recorded[t.name] == res.replayed[t.name]
    assert s["steps_compared"] == n_steps
    assert not any(s["recorded_inconsistent_resends"].values())


def test_llc_pd_changes_the_commands_and_says_so(bag, tmp_path, capsys):
    out = tmp_path / "pd"
    assert main(["replay", str(bag), "--llc", "pd", "--out", str(out), "--no-html"]) == 0
    text = capsys.readouterr().out
    assert "open loop" in text and "LLC pd" in text
    rj = json.loads((out / "replay.json").read_text())
    assert rj["llc_mode"] == "pd" and rj["open_loop"]
    topics = rj["topics"]
    assert topics["/pbn/command_ref"]["max_abs_diff"] == 0.0  # the HLC does not depend on the LLC mode
    assert topics["/pbn/projected_offset_cmd"]["max_abs_diff"] > 1e-6
    assert all(v["steps_compared"] == rj["steps_compared"] > 0 for v in topics.values())
    for f in ("replay_commands.png", "commands.png", "segments.png", "errors.png", "path_3d.png", "metrics.json"):
        assert (out / f).stat().st_size > 0, f


def test_changed_gain_changes_the_references(bag, tmp_path):
    data = yaml.safe_load(scan(bag).metadata["pbn"]["config_yaml"])
    data["hlc"]["kb"] = data["hlc"]["kb"] * 2
    cfg = parse_config(data, name="kb2")
    s = replay_bag(bag, cfg).summary
    assert s["config_source"] == "--config"
    assert s["topics"]["/pbn/command_ref"]["max_abs_diff"] > 0.0
    assert s["topics"]["/pbn/projected_offset_cmd"]["max_abs_diff"] > 0.0


def _without(src: Path, dst: Path, drop: set[str]) -> Path:
    """A copy of a bag without the topics `drop` (metadata kept)."""
    s = scan(src)
    with BagWriter(dst) as w:
        for ch in s.channels.values():
            if ch.topic not in drop:
                w.add_topic(ch.topic, s.schemas[ch.schema_id].name, [], schema_text=s.schemas[ch.schema_id].data.decode())
        for m in s.messages:
            if m.topic not in drop:
                w.write(m.topic, m.data, m.log_time, m.publish_time, m.sequence)
        for name, md in s.metadata.items():
            if name != "rosbag2":
                w.add_metadata(name, md)
    return dst


def test_bag_without_the_needed_topics_is_refused_by_name(bag, tmp_path, capsys):
    thin = _without(bag, tmp_path / "thin.mcap", {"/joint_states", "/pbn/segment_targets"})
    with pytest.raises(PbnError, match="/joint_states, /pbn/segment_targets"):
        replay_bag(thin)
    assert main(["replay", str(thin), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "pbn replay needs the topics /joint_states, /pbn/segment_targets" in err
    assert not (tmp_path / "o").exists()
