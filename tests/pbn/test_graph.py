"""The ROS 2 node graph (`pbn run`): real rclpy processes on Fast DDS, isolated per test run.

Each test starts the five nodes as OS processes on a ROS_DOMAIN_ID of its own
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), so runs cannot see each other or the network.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import sys
import time

import numpy as np
import pytest

from pbn.config import GraphConfig
from pbn.loop import run
from pbn.metrics import compute_metrics, tracking_errors
from pbn.run import GraphError, run_graph
from pbn_interfaces_py.errors import ConfigError

from graph_helpers import config, gone, pids, read_until, start_pbn_run


@pytest.mark.graph
def test_graph_gives_the_same_trajectory_as_the_in_process_loop(tmp_path):
    cfg = config(10.0)
    gr = run_graph(cfg, out=tmp_path, quiet=True, figures=False)
    g, glog = gr.metrics, gr.result.log
    written = json.loads((tmp_path / "metrics.json").read_text())
    assert written["position_error_mm"]["final"] == g["position_error_mm"]["final"]
    assert g["graph"]["control_steps"] == 1000  # 10 s at the 100 Hz tracker rate: no step lost
    assert g["bound_violations"] == 0
    r = run(cfg)
    pos, _ = tracking_errors(r.path, r.log)
    assert np.array_equal(np.round(r.log["t"] * 1e6), np.round(glog["t"] * 1e6))  # a row per control step
    # the same cores on the same samples: equal at every control step up to mm<->m rounding
    assert np.max(np.abs(pos - glog["pos_err"])) < 1e-6
    assert np.max(np.abs(r.log["x"] - glog["x"])) < 1e-6
    for i in range(1, 5):
        assert np.max(np.abs(r.log[f"S{i}"] - glog[f"S{i}"])) < 1e-6
    # `pbn simulate` and `pbn run` report the same metrics for the same config (they once sampled
    # the final error at different instants: 0.0223 vs 0.0204 mm)
    m = compute_metrics(r)
    for key in ("initial", "final", "rms", "max"):
        assert np.isclose(m["position_error_mm"][key], g["position_error_mm"][key], rtol=0, atol=1e-6,
                          equal_nan=True), key  # (rms, max: NaN, the run is shorter than metrics_after)


@pytest.mark.graph
def test_a_node_that_dies_stops_the_run_and_is_named(tmp_path):
    cfg = config(3.0, llc=f"{sys.executable} -c 'import sys; sys.exit(3)'")
    with pytest.raises(GraphError, match="'llc' exited with code 3"):
        run_graph(cfg, out=tmp_path, quiet=True, figures=False)


def test_unknown_node_module_is_a_config_error(tmp_path):
    cfg = config(3.0, hlc="no_such_module.node")
    with pytest.raises(ConfigError, match="graph.hlc"):
        run_graph(cfg, out=tmp_path, quiet=True, figures=False)


@pytest.mark.graph
def test_a_killed_node_stops_the_run_within_a_second(tmp_path):
    p = start_pbn_run(tmp_path)
    head = read_until(p, "insertion starts")
    pid = pids(head)
    time.sleep(1.0)
    t0 = time.monotonic()
    os.kill(pid["hlc"], signal.SIGKILL)
    out, _ = p.communicate(timeout=30)
    elapsed = time.monotonic() - t0
    assert p.returncode == 1, head + out
    assert "node 'hlc' died with exit code -9" in out
    assert elapsed < 1.0 + 1.0  # detection (< 0.1 s) + the in-order stop (<= 1 s grace) of the others
    assert all(gone(p_) for p_ in pid.values())


@pytest.mark.graph
def test_ctrl_c_stops_the_graph_in_order_and_exits_0(tmp_path):
    p = start_pbn_run(tmp_path)
    head = read_until(p, "insertion starts")
    time.sleep(2.0)
    os.killpg(p.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole process group
    out, _ = p.communicate(timeout=60)
    text = head + out
    assert p.returncode == 0, text
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["graph"]["interrupted"] is True and m["graph"]["control_steps"] > 10
    assert "Traceback" not in text, text[max(0, text.find("Traceback") - 300):][:3000]
    assert set(pids(head)) == {"sim", "tracker", "estimator", "hlc", "llc", "allocator", "safety"}
    assert all(gone(p_) for p_ in pids(head).values())  # no orphans


@pytest.mark.graph
def test_with_tracker_noise_the_graph_still_converges(tmp_path):
    # 10 um and 0.1 mrad (1 sigma) per sample at 100 Hz, the command estimate low-passed (0.1 s)
    cfg = config(40.0)
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, tracker_noise_mm=0.01, tracker_noise_rad=1e-4),
                              llc=dataclasses.replace(cfg.llc, estimator_tau=0.1))
    gr = run_graph(cfg, out=tmp_path, quiet=True, figures=False)
    m = gr.metrics
    assert m["bound_violations"] == 0
    assert m["position_error_mm"]["final"] < 0.25 * m["position_error_mm"]["initial"]
    # the tracker node draws the same noise sequence (sim.seed) as the in-process tracker model
    # (the graph's pos_err is the HLC's, from the noisy measurement: compare the true tip instead)
    r = run(cfg)
    for c in ("x", "y", "z"):
        assert np.max(np.abs(r.log[c] - gr.result.log[c])) < 1e-6


def test_graph_config_rejects_unknown_roles():
    with pytest.raises(ConfigError, match="graph.external"):
        GraphConfig(external=("needle",))


@pytest.mark.graph
def test_wall_clock_mode_runs_in_real_time_and_reports_latency(tmp_path):
    cfg = config(4.0)
    t0 = time.monotonic()
    m = run_graph(cfg, out=tmp_path, quiet=True, figures=False, clock="wall").metrics
    assert time.monotonic() - t0 >= 4.0  # real time: 4 s of insertion take at least 4 s
    d = m["graph"]["diagnostics"]["needle_sim"]
    assert d["clock_mode"] == "wall" and d["step"] == d["steps"] == 4000
    # every control period either got the targets answering its pose (a latency sample) or was
    # counted late (targets that came late are both)
    assert d["latency_samples"] + d["late_periods"] >= 400 - 1
    assert d["latency_samples"] > 0 and d["latency_p50_ms"] > 0
    assert m["bound_violations"] == 0


@pytest.mark.graph
def test_the_rig_template_without_hardware_stops_at_once_naming_the_missing_port(tmp_path):
    import subprocess

    from graph_helpers import ROOT, free_port, next_domain

    cfg = tmp_path / "my_rig.yaml"
    cfg.write_text(f"""extends: {ROOT / 'config/rig_example.yaml'}
graph:
  sim: "pbn_drivers.driver_node --ros-args -p driver:=pbn_drivers.serial_driver:SerialLineDriver -p driver.port:=/dev/pbn-no-such-port"
  realtime_priority: 0
  domain_id: {next_domain()}
slicer: {{port: {free_port()}}}
""")
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "pbn.cli", "run", "--config", str(cfg), "--clock", "wall",
                        "--out", str(tmp_path / "out"), "--quiet", "--no-figures"],
                       capture_output=True, text=True, timeout=120)
    out = p.stdout + p.stderr
    assert p.returncode == 1, out
    assert "cannot open serial port '/dev/pbn-no-such-port'" in out and "dialout" in out
    assert "node 'sim' exited with code 1 before the graph was connected" in out
    assert "Traceback" not in out, out  # the other nodes, stopped while starting, stay quiet
    assert time.monotonic() - t0 < 30


@pytest.mark.graph
def test_an_aurora_like_tracker_through_the_graph_meets_the_bounds_and_equals_the_loop(tmp_path):
    # 40 Hz, 0.05 mm / 0.002 rad, 25 ms late, 5-DOF, through the estimator node: the whole insertion
    from pbn.config import load_config

    from graph_helpers import ROOT, next_domain

    cfg = load_config(ROOT / "config" / "case2_aurora.yaml")
    cfg = dataclasses.replace(cfg, graph=dataclasses.replace(cfg.graph, domain_id=next_domain()))
    gr = run_graph(cfg, out=tmp_path, quiet=True, figures=False)
    m = gr.metrics
    assert m["graph"]["control_steps"] == 4800 and m["bound_violations"] == 0
    assert m["position_error_mm"]["final"] <= 0.1 and m["position_error_mm"]["rms"] <= 0.3, m["position_error_mm"]
    assert m["estimator"]["nis_in_95"] > 0.9 and m["graph"]["diagnostics"]["estimator"]["updates"] > 4700
    r = run(cfg)  # the same seeded tracker, latency and 5-DOF roll in the loop
    for c in ("x", "y", "z", "S1", "S4"):
        assert np.max(np.abs(r.log[c] - gr.result.log[c])) < 1e-6, c
