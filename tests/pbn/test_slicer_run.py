"""`graph.slicer: true`: pbn run starts the 3D Slicer sink beside the graph; "Slicer" (a pyigtl
client here) receives the tip transforms of the run in mm."""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np
import pytest
from graph_helpers import config, free_port

from pbn.run import run_graph

pyigtl = pytest.importorskip("pyigtl")
pytestmark = pytest.mark.graph


def test_pbn_run_streams_the_tip_to_slicer(tmp_path):
    port = free_port()
    cfg = config(4.0, slicer=True)
    cfg = dataclasses.replace(cfg, slicer=dataclasses.replace(cfg.slicer, port=port, rate_hz=0.0))
    got: dict[str, list] = {"NeedleTip": [], "NeedleTipTrue": []}
    stop = threading.Event()

    def slicer() -> None:  # what Slicer's OpenIGTLinkIF client connector does
        c = pyigtl.OpenIGTLinkClient(host="127.0.0.1", port=port)
        try:
            while not stop.is_set():
                for dev, msgs in got.items():
                    m = c.wait_for_message(dev, timeout=0)
                    if m is not None:
                        msgs.append(np.array(m.matrix, float))
                time.sleep(0.002)
        finally:
            c.stop()

    t = threading.Thread(target=slicer, daemon=True)
    t.start()
    try:
        gr = run_graph(cfg, out=tmp_path, quiet=True, figures=False)
    finally:
        stop.set()
        t.join(5)
    log = gr.result.log
    assert gr.metrics["graph"]["diagnostics"]["slicer_sink"]["level"] == 0
    for dev in got:
        assert len(got[dev]) > 5, (dev, len(got[dev]))  # (the client keeps the latest per device only)
    true_xyz = np.column_stack([log["x"], log["y"], log["z"]])  # mm, every control step
    for T in got["NeedleTipTrue"][:-1]:  # (the last may be the sim's final state, after the last logged step)
        d = np.min(np.linalg.norm(true_xyz - T[:3, 3], axis=1))
        assert d < 1e-3  # a pose of this run, in mm (float32 on the wire)
        assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-5)
