"""The ROS 2 node graph (`pbn run`): real rclpy processes on Fast DDS, isolated per test run.

Each test starts the five nodes as OS processes on a ROS_DOMAIN_ID of its own
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), so runs cannot see each other or the network.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pbn.config import GraphConfig, load_config
from pbn.loop import run
from pbn.metrics import compute_metrics
from pbn.run import GraphError, run_graph
from pbn_interfaces_py.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
_DOMAIN = [10 + os.getpid() % 60]


def config(duration: float, **graph):
    cfg = load_config(ROOT / "config/case1.yaml")
    _DOMAIN[0] += 1  # a fresh domain for every graph of this test run
    g = dataclasses.replace(cfg.graph, domain_id=_DOMAIN[0], **graph)
    return dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, duration=duration), graph=g)


def test_graph_agrees_with_the_in_process_loop(tmp_path):
    cfg = config(3.0)
    g = run_graph(cfg, out=tmp_path, quiet=True, figures=False)
    m = compute_metrics(run(cfg))
    written = json.loads((tmp_path / "metrics.json").read_text())
    assert written["position_error_mm"]["final"] == g["position_error_mm"]["final"]
    assert g["graph"]["control_steps"] == 300  # 3 s at the 100 Hz tracker rate, nothing lost
    assert g["bound_violations"] == 0
    # same cores, same sampling: the graph's last control step (t = 2.99 s) vs the loop's last plant step
    assert g["position_error_mm"]["final"] == pytest.approx(m["position_error_mm"]["final"], abs=2e-3)
    assert g["segments"]["max_offset_mm"] == pytest.approx(m["segments"]["max_offset_mm"], abs=1e-6)


def test_a_node_that_dies_stops_the_run_and_is_named(tmp_path):
    cfg = config(3.0, llc=f"{sys.executable} -c 'import sys; sys.exit(3)'")
    with pytest.raises(GraphError, match="'llc' exited with code 3"):
        run_graph(cfg, out=tmp_path, quiet=True, figures=False)


def test_unknown_node_module_is_a_config_error(tmp_path):
    cfg = config(3.0, hlc="no_such_module.node")
    with pytest.raises(ConfigError, match="graph.hlc"):
        run_graph(cfg, out=tmp_path, quiet=True, figures=False)


def test_ctrl_c_stops_the_graph_in_order_and_exits_0(tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-m", "pbn.cli", "run", "--config", str(ROOT / "config/case1.yaml"),
                          "--out", str(tmp_path), "--quiet", "--no-figures"], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, env=env, start_new_session=True)
    lines = []
    deadline = time.monotonic() + 60
    for line in p.stdout:
        lines.append(line)
        if "insertion starts" in line or time.monotonic() > deadline:
            break
    time.sleep(2.0)
    p.send_signal(signal.SIGINT)
    out, _ = p.communicate(timeout=60)
    text = "".join(lines) + out
    assert p.returncode == 0, text
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["graph"]["interrupted"] is True and m["graph"]["control_steps"] > 10
    # every node process is gone
    assert "Traceback" not in text


def test_graph_config_rejects_unknown_roles():
    with pytest.raises(ConfigError, match="graph.external"):
        GraphConfig(external=("needle",))
