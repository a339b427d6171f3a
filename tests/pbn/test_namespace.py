"""graph.namespace / `pbn run --namespace`: validation, the names on the wire, the processes'
arguments, and bags read under the contract's names whatever namespace they were recorded in
(the two graphs side by side are tests/pbn/test_namespace_graph.py)."""

from __future__ import annotations

import dataclasses

import pytest
from rclpy.validate_namespace import validate_namespace as rclpy_validate

from pbn.config import load_config, parse_config
from pbn.graph import namespace_args, node_specs
from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.namespace import (GLOBAL, contract_name, endpoint_name, logger_prefix, validate_namespace,
                                         wire_name)
from pbn_record.reader import BagError, open_bag, scan
from pbn_record.writer import BagWriter
from pbn_ros.container import split_ros_args

from graph_helpers import ROOT

GOOD = ["rig_a", "/rig_a", "lab/rig_a", "/lab/rig_2", "_x", "A1"]
BAD = ["1rig", "rig-a", "rig a", "lab//rig", "rig_a/", "/rig_a/", "lab/2nd", "rig.a", "~rig", "{ns}", "a" * 101]


@pytest.mark.parametrize("ns", GOOD)
def test_a_valid_namespace_is_normalised_to_ros_s_absolute_form_and_ros_accepts_it(ns):
    got = validate_namespace(ns)
    assert got == "/" + ns.lstrip("/")
    rclpy_validate(got)  # (raises if ROS disagrees)


@pytest.mark.parametrize("ns", BAD)
def test_an_invalid_namespace_is_a_config_error_naming_the_key_and_ros_refuses_it_too(ns):
    with pytest.raises(ConfigError, match=r"graph\.namespace.*ROS namespace|graph\.namespace.*at most"):
        validate_namespace(ns)
    if len(ns) <= 100:  # (longer ones ROS would still take; ours must leave room for the contract's names)
        with pytest.raises(Exception):  # noqa: B017 - rclpy's InvalidNamespaceException
            rclpy_validate("/" + ns.lstrip("/") if ns.strip("/") else "//")


@pytest.mark.parametrize("none", ["", "/", "  "])
def test_no_namespace_is_the_empty_string(none):
    assert validate_namespace(none) == ""


def test_a_non_string_namespace_is_refused():
    with pytest.raises(ConfigError, match="graph.namespace"):
        validate_namespace(3)


def test_the_config_key_is_validated_and_normalised_and_defaults_to_none():
    assert parse_config({}).graph.namespace == ""
    assert parse_config({"graph": {"namespace": "rig_a"}}).graph.namespace == "/rig_a"
    with pytest.raises(ConfigError, match="graph.namespace"):
        parse_config({"graph": {"namespace": "rig-a"}})


def test_contract_names_move_under_the_namespace_except_the_global_ones():
    assert wire_name("/pbn/tip_pose", "/rig_a") == "/rig_a/pbn/tip_pose"
    assert wire_name("/clock", "/lab/rig_a") == "/lab/rig_a/clock"
    assert wire_name("/pbn/tip_pose", "") == "/pbn/tip_pose"
    for g in GLOBAL:
        assert wire_name(g, "/rig_a") == g and endpoint_name(g) == g
    assert set(GLOBAL) == {"/rosout", "/parameter_events"}
    for t in tp.RECORDED:
        assert contract_name(wire_name(t.name, "/rig_a"), "/rig_a") == t.name
        if t.name not in GLOBAL:  # a relative name: resolved against the node's namespace
            assert endpoint_name(t.name) == t.name[1:]
    assert contract_name("/rig_b/pbn/tip_pose", "/rig_a") == "/rig_b/pbn/tip_pose"  # not ours: left as it is
    assert logger_prefix("/lab/rig_a") == "lab.rig_a." and logger_prefix("") == ""


def _cfg(**graph):
    cfg = load_config(ROOT / "config/case1.yaml")
    return dataclasses.replace(cfg, graph=dataclasses.replace(cfg.graph, **graph))


def test_every_process_of_a_namespaced_graph_is_started_under_it(tmp_path):
    specs = node_specs(_cfg(namespace="rig_a", compose=("hlc+llc+allocator",), slicer=True), tmp_path)
    assert len(specs) == 6  # sim, tracker, estimator, the composed three, safety, the slicer
    for s in specs:
        assert s.argv[-2:] == ("-r", "__ns:=/rig_a"), s.argv
        assert "--ros-args" in s.argv
    composed = next(s for s in specs if s.role == "hlc+llc+allocator")
    pairs, ros_args = split_ros_args(list(composed.argv[4:]))
    assert ros_args == ("-r", "__ns:=/rig_a") and all("=" in p and p.endswith(".yaml") for p in pairs)


def test_without_a_namespace_the_processes_get_no_remapping(tmp_path):
    assert namespace_args("") == []
    for s in node_specs(_cfg(), tmp_path):
        assert not any(a.startswith("__ns:=") for a in s.argv)


def test_pbn_run_s_recorder_is_started_under_the_namespace(tmp_path):
    from pbn.run import recorder_spec

    spec = recorder_spec(_cfg(namespace="rig_a"), tmp_path / "a.mcap", tmp_path, "sim", None)
    assert spec.argv[-2:] == ("-r", "__ns:=/rig_a")


def test_the_container_gives_its_ros_arguments_to_every_node():
    assert split_ros_args(["a.node=x.yaml", "b.node=y.yaml"]) == (["a.node=x.yaml", "b.node=y.yaml"], ())
    assert split_ros_args(["a.node=x.yaml", "--ros-args", "-r", "__ns:=/r", "--"]) == (["a.node=x.yaml"],
                                                                                       ("-r", "__ns:=/r"))


# ------------------------------------------------------------------ bags of a namespaced graph
def _bag(path, prefix: str, metadata: dict | None = None, extra: tuple[str, ...] = ()):
    """A bag with /pbn/tip_pose (2 messages), /clock and /rosout under `prefix`, as a recorder there writes it."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message

    data = serialize_message(PoseStamped())
    with BagWriter(path) as w:
        if metadata is not None:
            w.add_metadata("pbn", metadata)
        for name, typ in ((prefix + "/pbn/tip_pose", "geometry_msgs/msg/PoseStamped"),
                          (prefix + "/clock", "rosgraph_msgs/msg/Clock"), ("/rosout", "rcl_interfaces/msg/Log"),
                          *((e, "std_msgs/msg/Empty") for e in extra)):
            w.add_topic(name, typ, [])
        w.write(prefix + "/pbn/tip_pose", data, 1, 1)
        w.write(prefix + "/pbn/tip_pose", data, 2, 2)
    return path


def test_a_bag_keeps_the_wire_names_and_open_bag_gives_the_contract_s(tmp_path):
    path = _bag(tmp_path / "a.mcap", "/rig_a", {"namespace": "/rig_a"})
    assert "/rig_a/pbn/tip_pose" in scan(path).topic_types()  # pbn bag info shows what was on the wire
    bag = open_bag(path)
    assert bag.namespace == "/rig_a"
    assert set(bag.topics) == {"/pbn/tip_pose", "/clock", "/rosout"}
    assert len(bag.raw("/pbn/tip_pose")) == 2 and bag.scan.counts()["/pbn/tip_pose"] == 2


def test_the_namespace_of_a_bag_without_metadata_is_inferred_from_its_topics(tmp_path):
    bag = open_bag(_bag(tmp_path / "b.mcap", "/lab/rig_b"))  # `pbn record` / `ros2 bag record` of a namespaced graph
    assert bag.namespace == "/lab/rig_b" and "/pbn/tip_pose" in bag.topics
    plain = open_bag(_bag(tmp_path / "c.mcap", ""))
    assert plain.namespace == "" and "/pbn/tip_pose" in plain.topics
    # two graphs' topics in one bag: no single namespace, nothing renamed
    both = open_bag(_bag(tmp_path / "d.mcap", "/rig_a", extra=("/rig_b/pbn/start",)))
    assert both.namespace == "" and "/rig_a/pbn/tip_pose" in both.topics


def test_a_bag_whose_recorded_namespace_is_invalid_is_a_clear_error(tmp_path):
    with pytest.raises(BagError, match="namespace"):
        open_bag(_bag(tmp_path / "e.mcap", "/rig_a", {"namespace": "rig-a"}))


def test_the_recorded_namespace_wins_over_inference(tmp_path):
    bag = open_bag(_bag(tmp_path / "f.mcap", "/rig_a", {"namespace": ""}))  # said: none (nothing renamed)
    assert bag.namespace == "" and "/rig_a/pbn/tip_pose" in bag.topics
