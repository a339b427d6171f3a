"""`pbn report`: metrics, figures and the HTML page from recorded bags.

Two real graph runs of the same 4 s insertion, one recorded: lockstep is deterministic, so the
report of the bag must reproduce the metrics the live monitor computed for the unrecorded run (a
recorded `pbn run` takes its metrics from its bag); the other cases are synthetic bags written with BagWriter (a rig bag without ground
truth or provenance, wall-clock stamps, a torn file, a bag with nothing to report).
"""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from pbn.cli import main as cli_main
from pbn.metrics import flatten as flat
from pbn.report import count_steps, labels, load_run, report
from pbn_interfaces_py import topics as tp
from pbn_ros.bag import decoded
from pbn_ros import msgs
from pbn_interfaces_py.errors import PbnError
from pbn_record.reader import BagError, open_bag
from pbn_record.writer import BagWriter

from graph_helpers import config

SKIP = ("graph", "insertion_wall_time_s", "real_time_factor")  # wall times differ between two runs


def same(a, b, rel: float = 1e-9) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=rel, abs=0.0)
    return a == b


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """(bag of a short recorded graph run, the metrics the live monitor gave the same run unrecorded)."""
    from pbn.run import run_graph

    tmp = tmp_path_factory.mktemp("run")
    live = run_graph(config(4.0), out=tmp / "live", quiet=True, figures=False)
    run_graph(config(4.0), out=tmp, quiet=True, figures=False, record=tmp / "x.mcap")
    return tmp / "x.mcap", live.metrics


def copy_bag(src: Path, dst: Path, *, drop: tuple[str, ...] = (), metadata: bool = True) -> Path:
    """A copy of a bag without the topics `drop` (and without its metadata records if not `metadata`)."""
    s = open_bag(src).scan
    with BagWriter(dst) as w:
        for ch in s.channels.values():
            if ch.topic not in drop:
                w.add_topic(ch.topic, s.schemas[ch.schema_id].name)
        for m in s.messages:
            if m.topic not in drop:
                w.write(m.topic, m.data, m.log_time, m.publish_time)
        if metadata:
            for name, md in s.metadata.items():
                if name != "rosbag2":
                    w.add_metadata(name, md)
    return dst


def synthetic_bag(dst: Path, *, n: int = 50, t0_ns: int = 1_700_000_000 * 10**9, metadata: dict | None = None,
                  topics: tuple[str, ...] = ("err", "joints", "path")) -> Path:
    """A rig-like bag: `n` steps at 100 Hz with wall-clock (epoch) stamps from t0_ns, a tracking error
    of 1 + k/n mm along y, segment offsets ramping by 0.01 mm a step, and a straight reference path."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from pbn_interfaces_py.needle import JOINT_NAMES

    ident = (1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0)
    with BagWriter(dst) as w:
        for t in (tp.TRACKING_ERROR, tp.JOINT_STATES, tp.REFERENCE_PATH):
            w.add_topic(t.name, t.type)
        if "path" in topics:
            msg = PathMsg()
            msg.poses = [msgs.fill_pose(PoseStamped(), (x, 0.0, 0.0), ident, 0) for x in range(0, 121, 10)]
            w.write(tp.REFERENCE_PATH.name, serialize_message(msg), t0_ns, t0_ns)
        for k in range(n):
            ns = t0_ns + k * 10_000_000
            if "err" in topics:
                e = msgs.fill_pose(PoseStamped(), (0.0, 1.0 + k / n, 0.0), ident, ns, tp.TARGET_FRAME)
                w.write(tp.TRACKING_ERROR.name, serialize_message(e), ns, ns)
            if "joints" in topics:
                js = JointState(name=list(JOINT_NAMES), position=[(10.0 + 0.01 * k) / 1000.0] * 4)
                msgs.ns_to_stamp(ns, js.header.stamp)
                w.write(tp.JOINT_STATES.name, serialize_message(js), ns, ns)
        if metadata is not None:
            w.add_metadata("pbn", metadata)
    return dst


# ------------------------------------------------------------------ a recorded run
@pytest.mark.graph
def test_report_of_a_recorded_run_equals_the_runs_own_metrics(recorded, tmp_path):
    bag, run_metrics = recorded
    res = report([bag], tmp_path / "rep")
    got = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert got["bag"]["path"] == str(bag)
    assert got["bag"]["provenance"]["config_name"] == "case1"
    assert got["bag"]["missing"] == res.missing[0]
    assert res.missing == [[]], f"the recorded bag lacks data the run had: {res.missing}"
    want, have = flat(run_metrics), flat(got)
    keys = [k for k in want if not k.startswith(SKIP)]
    assert {"position_error_mm.final", "command_error.rms_vy", "segments.max_rate_mm_s", "bound_violations",
            "steps"} <= set(keys)
    # the bag gives the virtual target's s and the allocator's limits; the unrecorded run's monitor
    # pairs neither (NaN there), so those two are the bag's own
    from_bag = ("final_arc_length_mm", "allocator_limited_fraction")
    diff = {k: (want[k], have.get(k)) for k in keys if not same(want[k], have.get(k))
            and not (k in from_bag and math.isnan(want[k]))}
    assert not diff, f"report vs run: {diff}"
    assert all(math.isfinite(have[k]) for k in from_bag), {k: have[k] for k in from_bag}
    assert set(have) - set(want) >= {"bag.path"}  # the run's keys plus "bag", nothing renamed
    stems = ["path_3d", "projections", "errors", "commands", "segments", "rates", "estimate"]
    assert [f.name for f in res.figures] == [f"{s}{x}" for s in stems for x in (".png", ".pdf")]
    assert all(f.stat().st_size > 10_000 for f in res.figures)


def test_report_and_run_give_the_same_insertion_wall_time(recorded, tmp_path):
    """`pbn run` printed its total wall time (start-up, connecting, stopping: 86.4 s) where `pbn
    report` of its bag printed the insertion's (60.2 s). Both now report insertion_wall_time_s:
    the first to the last control step's /pbn/tracking_error, by the publisher's timestamps.

    Tolerance: the report and a recorded run take it from the same bag with the same function, so
    they are equal. The run's monitor measures it live from its own copy of the same messages,
    i.e. the same integer-ns source timestamps: equal too; 1 us only absorbs float rounding, far
    below the 10 ms control period that one missed message would shift it by."""
    bag, live = recorded
    run = json.loads((bag.parent / "metrics.json").read_text())  # what the recorded `pbn run` wrote
    rep = report([bag], tmp_path / "rep", html=False).metrics[0]
    assert rep["insertion_wall_time_s"] == run["insertion_wall_time_s"]
    assert rep["real_time_factor"] == run["real_time_factor"]
    assert run["graph"]["insertion_wall_s"] == pytest.approx(rep["insertion_wall_time_s"], rel=0, abs=1e-6)
    for m in (run, live):  # the insertion alone: 4 s of sim time, well inside the whole run's wall time
        g = m["graph"]
        assert 0 < m["insertion_wall_time_s"] < g["total_wall_time_s"], g
        assert m["real_time_factor"] == pytest.approx(m["sim_time_s"] / m["insertion_wall_time_s"])
    assert live["insertion_wall_time_s"] == live["graph"]["insertion_wall_s"]  # unrecorded: the monitor's
    assert "wall_time_s" not in run and "wall_time_s" not in rep  # one name for one quantity


@pytest.mark.graph
def test_html_page_is_self_contained_and_escaped(recorded, tmp_path):
    bag, _ = recorded
    res = report([bag], tmp_path)
    page = res.html.read_text()
    # the figures and, the run having the estimator and a ground truth, the estimate's
    pngs = [f for f in res.figures if f.suffix == ".png"]
    assert pngs[-1].name == "estimate.png"
    assert len(re.findall(r'<img [^>]*src="data:image/png;base64,', page)) == len(pngs) == 7
    markup = re.sub(r"<script>.*?</script>", "", page, flags=re.S)  # inline scripts only (plotly.js inlined)
    assert not re.search(r"<script src|<link|(src|href)=\"(https?:|//|[^d#])", markup)
    md = open_bag(bag).metadata["pbn"]
    assert md["git_revision"] in page and "<details>" in page
    assert md["config_yaml"].splitlines()[0] in page  # the full config
    assert "position error |r|, RMS, t ≥ 20 s [mm]" in page and "insertion wall time [s]" in page
    assert ">position_error_mm.rms<" not in page  # human labels, the keys only as data-key attributes


# ------------------------------------------------------------------ rig bags and gaps
@pytest.mark.graph
def test_a_rig_bag_without_ground_truth_realised_commands_or_provenance(recorded, tmp_path):
    bag, _ = recorded
    full = load_run(bag)
    rig = copy_bag(bag, tmp_path / "rig.mcap", drop=(tp.TIP_POSE_TRUE.name, tp.REALISED_COMMAND.name),
                   metadata=False)
    res = report([rig], tmp_path / "rep")
    run = res.runs[0]
    notes = " | ".join(res.missing[0])
    for what in ("'pbn' metadata", "default config", tp.TIP_POSE_TRUE.name, tp.TIP_POSE.name,
                 tp.REALISED_COMMAND.name):
        assert what in notes
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert m["bag"]["missing"] == res.missing[0] and m["bag"]["provenance"] == {}
    assert all(math.isnan(v) for v in m["command_error"].values())
    # without ground truth the errors are the HLC's own (of the pose it was given), one per step
    # (one more row than the full bag's: the last step, which has no realised command, now counts)
    hlc = {msgs.stamp_to_ns(m.header.stamp) * 1e-9: math.dist(msgs.read_pose(m)[0], (0, 0, 0))
           for _, m in decoded(open_bag(bag), tp.TRACKING_ERROR.name)}
    t = run.result.log["t"]
    assert len(t) == len(full.result.log["t"]) + 1
    assert np.allclose(run.result.log["pos_err"], [hlc[min(hlc, key=lambda s: abs(s - ti))] for ti in t],
                       rtol=0, atol=1e-12)
    assert m["segments"]["min_offset_mm"] == full.metrics["segments"]["min_offset_mm"]
    # the tip path is the measured pose, not the ground truth
    meas = [msgs.read_pose(msg)[0][0] for _, msg in decoded(open_bag(bag), tp.TIP_POSE.name)]
    assert np.allclose(run.result.log["x"], meas[:len(run.result.log["x"])], rtol=0, atol=1e-12)
    assert np.all(np.isnan(run.result.log["fy"]))  # no modelled disturbance on a rig
    page = res.html.read_text()
    assert "no ground truth" in page and "default config" in page


def test_wall_clock_bag_with_only_tracking_error_and_joints(tmp_path):
    bag = synthetic_bag(tmp_path / "wall.mcap", n=50)
    res = report([bag], tmp_path / "rep", html=False)
    run, m = res.runs[0], res.metrics[0]
    assert res.html is None and not (tmp_path / "rep" / "report.html").exists()
    t = run.result.log["t"]
    assert t[0] == 0.0 and t[-1] == pytest.approx(0.49)  # relative to the first step
    assert m["position_error_mm"]["initial"] == pytest.approx(1.0)
    assert m["position_error_mm"]["final"] == pytest.approx(1.0 + 49 / 50)
    # the offsets realised in a step are the next step's joint states (as in `pbn run`)
    assert m["segments"]["min_offset_mm"] == pytest.approx(10.01)
    assert m["segments"]["max_offset_mm"] == pytest.approx(10.49)
    # control period from the stamps (10 ms), not the default config's 1 ms
    assert m["segments"]["max_rate_mm_s"] == pytest.approx(1.0)
    assert m["bound_violations"] == 0 and m["steps"] == 50 and m["dt_s"] == pytest.approx(0.01)
    assert math.isnan(m["hlc_saturated_fraction"]) and math.isnan(m["command_error"]["rms_vy"])
    assert run.result.path is not None and run.result.path.length == pytest.approx(120.0)
    notes = " | ".join(res.missing[0])
    assert "wall-clock stamps" in notes and "no tip pose" in notes and tp.COMMAND_REF.name in notes


def test_without_joint_states_segment_metrics_are_absent_not_zero(tmp_path):
    bag = synthetic_bag(tmp_path / "nojs.mcap", n=10, topics=("err",))
    res = report([bag], tmp_path / "rep", html=False)
    m = res.metrics[0]
    assert m["bound_violations"] is None and math.isnan(m["segments"]["max_offset_mm"])
    notes = " | ".join(res.missing[0])
    assert tp.JOINT_STATES.name in notes and tp.REFERENCE_PATH.name in notes


def test_provenance_text_is_escaped_in_the_page(tmp_path):
    import yaml

    md = {"config_yaml": yaml.safe_dump({"name": "a<b>&c"}), "config_name": "a<b>&c", "git_revision": "<rev>",
          "command_line": json.dumps(["pbn", "run", "<x>"]), "clock_mode": "wall"}
    bag = synthetic_bag(tmp_path / "esc.mcap", n=5, metadata=md)
    page = report([bag], tmp_path / "rep").html.read_text()
    assert "a&lt;b&gt;&amp;c" in page and "&lt;rev&gt;" in page and "pbn run &lt;x&gt;" in page
    assert "<b>" not in page and "<rev>" not in page


@pytest.mark.graph
def test_two_runs_are_overlaid(recorded, tmp_path, monkeypatch):
    from pbn import plots

    bag, _ = recorded
    other = synthetic_bag(tmp_path / "rig.mcap", n=30)
    lines: dict[str, list[int]] = {}
    save = plots._save

    def spy(fig, path):
        lines[path.name] = [len(a.lines) for a in fig.axes]
        return save(fig, path)

    monkeypatch.setattr(plots, "_save", spy)
    res = report([bag, other], tmp_path / "rep")
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert [r["bag"]["path"] for r in m["runs"]] == [str(bag), str(other)]
    assert m["runs"][0]["position_error_mm"]["final"] == res.runs[0].metrics["position_error_mm"]["final"]
    assert sorted(lines) == sorted(f.name for f in res.figures if f.suffix == ".png")
    # both runs' errors + the metrics-window marker + each run's end (the two differ in duration)
    assert lines["errors.png"][0] == 2 + 1 + 2
    assert lines["segments.png"] == [2 + 2] * 4  # two runs + two bounds on each S_i
    page = res.html.read_text()
    assert page.count("<details><summary>config of") == 2 and "case1/adaptive" in page and "rig/adaptive" in page


@pytest.mark.graph
def test_labels_fall_back_to_bag_stems_when_configs_clash(recorded, tmp_path):
    bag, _ = recorded
    twin = shutil.copy(bag, tmp_path / "twin.mcap")
    runs = [load_run(bag), load_run(Path(twin))]
    assert labels(runs) == ["x", "twin"]


# ------------------------------------------------------------------ errors
def test_not_a_bag_is_a_bag_error_and_exit_1(tmp_path, capsys):
    f = tmp_path / "notes.mcap"
    f.write_text("hello")
    with pytest.raises(BagError, match="not an MCAP file"):
        report([f], tmp_path / "rep")
    assert cli_main(["report", str(f), "--out", str(tmp_path / "rep")]) == 1
    assert "not an MCAP file" in capsys.readouterr().err


def test_bag_without_the_needed_topics_names_them(tmp_path):
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Empty

    with BagWriter(tmp_path / "empty.mcap") as w:
        w.add_topic(tp.START.name, tp.START.type)
        w.write(tp.START.name, serialize_message(Empty()), 0, 0)
    with pytest.raises(PbnError, match=re.escape(tp.TRACKING_ERROR.name)) as exc:
        report([tmp_path / "empty.mcap"], tmp_path / "rep")
    assert tp.JOINT_STATES.name in str(exc.value) and tp.START.name in str(exc.value)


def test_a_torn_bag_is_reported_with_a_recover_hint(tmp_path):
    bag = synthetic_bag(tmp_path / "whole.mcap", n=200)
    data = bag.read_bytes()
    torn = tmp_path / "torn.mcap"
    torn.write_bytes(data[: len(data) - 200])  # the index and footer are gone
    res = report([torn], tmp_path / "rep", html=False)
    assert any("not finalised" in n and "pbn bag recover" in n for n in res.missing[0])


def test_count_steps_follows_pbn_run():
    cfg = config(5.0)  # dt 1 ms, controllers at the tracker rate
    dt_c = cfg.sim.control_period
    assert count_steps(cfg, 5.0 - dt_c) == 5000  # finished: the last complete step is one period early
    assert count_steps(cfg, 2.0) == 2001  # stopped early: up to the last step + dt


def _bag_of(path: Path, topic: str, typ: str, data: bytes, schema: str | None = None) -> Path:
    with BagWriter(path) as w:
        w.add_topic(topic, typ, [], "RIHS01_" + "0" * 64, schema_text=schema)
        for i in range(3):
            w.write(topic, data, i * 10**7, i * 10**7)
    return path


@pytest.mark.parametrize(("typ", "data", "schema", "text"), [
    (tp.TIP_POSE_TRUE.type, b"\x00\x01\x00\x00junkjunk", None, "message 1 of /pbn/tip_pose_true (log time 0.000 s) "
     "does not decode as geometry_msgs/msg/PoseStamped: the bag is corrupt"),
    ("foo_msgs/msg/Bar", b"\x00\x01\x00\x00" + bytes(40), "int32 x", "has type foo_msgs/msg/Bar, pbn's is "
     "geometry_msgs/msg/PoseStamped"),
    ("std_msgs/msg/String", b"\x00\x01\x00\x00\x06\x00\x00\x00hello\x00", "string data", "has type std_msgs/msg/String"),
], ids=["junk-cdr", "unknown-type", "wrong-type"])
def test_a_bag_with_junk_cdr_or_a_foreign_type_is_a_message_and_exit_1(tmp_path, capsys, typ, data, schema, text):
    bag = _bag_of(tmp_path / "b.mcap", tp.TIP_POSE_TRUE.name, typ, data, schema)
    assert cli_main(["report", str(bag), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert text in err and "Traceback" not in err
