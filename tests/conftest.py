"""Shared test setup: `tests/` is on sys.path so test modules can import graph_helpers.

Lanes (markers declared in pyproject.toml): `bash tools/test.sh` runs the unit lane,
`-m "not graph and not slow"`; `bash tools/test.sh --all` runs everything (CI).
- `graph`: the test starts OS processes (`pbn run`, node processes, `python -m ...`), an rclpy
  graph that needs DDS discovery, or a dask cluster.
- `slow`: in-process closed loops of the full 120 s insertion.
A module that is wholly one or the other says so with `pytestmark`; a test asking for its own ROS
domain (`ros_domain`) is a graph test; the rest are listed below by module and test name.
A test not marked `graph` that starts a Python process or calls rclpy.init fails, naming the fix.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

ALL = "*"

# module (relative to tests/) -> {mark: test names (without parameters), or ALL}
MARKS: dict[str, dict[str, object]] = {
    "pbn/test_graph.py": {"graph": {
        "test_graph_gives_the_same_trajectory_as_the_in_process_loop",
        "test_a_node_that_dies_stops_the_run_and_is_named",
        "test_a_killed_node_stops_the_run_within_a_second",
        "test_ctrl_c_stops_the_graph_in_order_and_exits_0",
        "test_with_tracker_noise_the_graph_still_converges",
        "test_wall_clock_mode_runs_in_real_time_and_reports_latency",
        "test_the_rig_template_without_hardware_stops_at_once_naming_the_missing_port",
    }},
    "pbn/test_compose.py": {"graph": {
        "test_the_container_rejects_a_module_without_node_and_bad_arguments",
        "test_composed_controllers_give_the_same_trajectory_as_the_in_process_loop",
        "test_a_killed_composed_process_stops_the_run_and_is_named",
        "test_realtime_priority_puts_the_control_chain_under_sched_fifo",
    }},
    "pbn/test_faults.py": {"graph": {
        "test_tracker_loss_halts_within_a_control_period_and_stays_halted",
        "test_with_resume_auto_the_insertion_goes_on_when_poses_return",
        "test_a_hung_node_is_named_and_the_graph_stops_safely",
        "test_a_crashed_node_is_named_and_the_graph_stops_safely",
        "test_pbn_resume_leaves_a_manual_halt_once_poses_are_back",
        "test_pbn_resume_says_when_the_supervisor_refuses",
        "test_pbn_resume_without_a_graph_says_so",
        "test_bad_samples_are_rejected_held_over_and_never_reach_the_actuator",
        "test_rogue_segment_commands_are_stopped_at_the_last_line",
    }},
    "pbn/test_report.py": {"graph": {  # the ones on the `recorded` graph runs
        "test_report_of_a_recorded_run_equals_the_runs_own_metrics",
        "test_html_page_is_self_contained_and_escaped",
        "test_a_rig_bag_without_ground_truth_realised_commands_or_provenance",
        "test_two_runs_are_overlaid",
        "test_labels_fall_back_to_bag_stems_when_configs_clash",
    }},
    "pbn/test_replay.py": {"graph": ALL},  # every test replays the bag of a graph run
    "pbn/test_sweep.py": {"graph": {"test_executors_give_identical_rows"}},  # dask LocalCluster, workers
    "pbn/test_closed_loop.py": {"slow": ALL},
    "pbn_record/test_record_graph.py": {"graph": {
        "test_every_published_message_is_in_the_bag",
        "test_rosbags_decodes_every_message_of_every_topic",
        "test_mcap_ros2_decodes_every_message",
        "test_the_bag_has_rosbag2s_layout",
        "test_the_bag_says_how_it_was_made",
        "test_sim_clock_log_times_are_sim_time",
        "test_ctrl_c_leaves_a_complete_indexed_bag",
        "test_a_killed_recorder_loses_at_most_a_second_and_the_bag_recovers",
        "test_pbn_record_beside_a_running_graph_records_every_topic_it_discovers",
    }},
    "pbn_drivers/test_driver.py": {"graph": {
        "test_a_driver_written_outside_the_package_replaces_the_sim_by_config_only",
        "test_a_driver_that_stops_answering_ends_the_run_safely_and_is_named",
    }},
}

GRAPH_FIXTURES = {"ros_domain"}
_TESTS = Path(__file__).resolve().parent


@pytest.hookimpl(tryfirst=True)  # before -m deselects
def pytest_collection_modifyitems(config, items):
    seen: set[str] = set()
    for item in items:
        path = Path(str(item.fspath)).resolve()
        try:
            module = path.relative_to(_TESTS).as_posix()
        except ValueError:
            continue
        name = getattr(item, "originalname", None) or item.name.split("[")[0]
        seen.add(module)
        for mark, names in MARKS.get(module, {}).items():
            if names == ALL or name in names:
                item.add_marker(getattr(pytest.mark, mark))
        if GRAPH_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.graph)
    # a renamed test must not fall into the unit lane silently
    for module in seen & set(MARKS):
        text = (_TESTS / module).read_text()
        for mark, names in MARKS[module].items():
            for missing in sorted(n for n in (() if names == ALL else names) if f"def {n}(" not in text):
                warnings.warn(f"tests/conftest.py MARKS: tests/{module} has no test {missing} ({mark}); "
                              "update the table")


_BIN = os.path.dirname(os.path.abspath(sys.executable))


@pytest.fixture(autouse=True)
def _unit_tests_start_no_graph(request, monkeypatch):
    """Outside the graph lane: no Python (node, `pbn`, dask worker) process, no fork, no rclpy.init."""
    if request.node.get_closest_marker("graph"):
        return

    def refuse(what):
        raise RuntimeError(f"{request.node.nodeid} {what}: mark it graph (pytestmark, or MARKS in tests/conftest.py)")

    real_fork_exec = subprocess._fork_exec

    def fork_exec(args, *rest, **kw):
        exe = os.fsdecode(args[0]) if args else ""
        if os.path.basename(exe).startswith("python") or os.path.dirname(os.path.abspath(exe)) == _BIN:
            refuse(f"starts a process ({' '.join(map(os.fsdecode, args))})")
        return real_fork_exec(args, *rest, **kw)

    import _posixsubprocess
    import rclpy

    monkeypatch.setattr(subprocess, "_fork_exec", fork_exec)
    monkeypatch.setattr(_posixsubprocess, "fork_exec", fork_exec)  # multiprocessing's spawn
    monkeypatch.setattr(os, "fork", lambda: refuse("forks"))
    monkeypatch.setattr(rclpy, "init", lambda *a, **k: refuse("calls rclpy.init (a DDS participant)"))


@pytest.fixture
def ros_domain(monkeypatch):
    """A ROS_DOMAIN_ID of this test's own, localhost discovery only (for tests that start nodes)."""
    from graph_helpers import next_domain

    d = next_domain()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(d))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return d
