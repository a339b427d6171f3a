"""NDI source: the polling logic with a fake adapter, and NDITracker driven by a mocked ndicapy."""

import math
import sys
import types

import numpy as np
import pytest

from pbn_tracking.config import NDIConfig, TrackerSourceConfig
from pbn_tracking.ndi_source import NDIAdapter, NDIPoller, ToolFrame
from pbn_tracking.source import SourceCore

MS = 1_000_000
NAN4 = np.full((4, 4), math.nan)


def T_at(x, y=0.0, z=0.0):
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


class FakeAdapter:
    def __init__(self, frames, fail_open=0):
        self.frames, self.fail_open, self.is_open, self.opens = list(frames), fail_open, False, 0

    def open(self):
        self.opens += 1
        if self.fail_open:
            self.fail_open -= 1
            raise OSError("no device on /dev/ttyUSB0")
        self.is_open = True

    def read(self):
        f = self.frames.pop(0)
        if isinstance(f, Exception):
            raise f
        return f

    def close(self):
        self.is_open = False


def poller(frames, **kw):
    a = FakeAdapter(frames, **kw)
    return NDIPoller(NDIConfig(tool=0, reconnect_after=0.05), SourceCore(TrackerSourceConfig(stale_after=0.05), 0), a, 0), a


def test_known_matrices_give_poses_and_repeats_are_not_republished():
    reg = np.eye(4)
    reg[:3, 3] = (-100.0, 0.0, 0.0)
    frames = [[ToolFrame(10, k, T_at(100.0 + k, 1.0, 2.0), 0.1)] for k in range(5)]
    frames.insert(2, [ToolFrame(10, 1, T_at(101.0, 1.0, 2.0), 0.1)])  # frame number 1 again
    core = SourceCore(TrackerSourceConfig(registration=tuple(reg.reshape(16)), latency=0.002), 0)
    a = FakeAdapter(frames)
    p = NDIPoller(NDIConfig(), core, a, 0)
    out = [p.poll(t * 10 * MS) for t in range(1, 7)]
    got = [o for o in out if o is not None]
    assert [g[0] for g in got] == [(float(k), 1.0, 2.0) for k in range(5)]
    assert [g[2] for g in got] == [t * 10 * MS - 2 * MS for t in (1, 2, 4, 5, 6)]
    assert core.repeats == 1


def test_nan_frames_and_missing_tools_are_dropouts():
    frames = [[ToolFrame(10, 0, T_at(1.0), 0.1)]]
    frames += [[ToolFrame(10, k, NAN4, math.nan)] for k in range(1, 8)]       # out of volume / MISSING
    frames += [[]] * 3                                                        # the tool is not plugged in
    frames += [[ToolFrame(10, 20, T_at(2.0), math.nan)]]                      # NaN quality only
    frames += [[ToolFrame(10, 21, T_at(3.0), 0.2)]]
    p, _ = poller(frames)
    out = [p.poll(t * 10 * MS) for t in range(1, 14)]
    assert out[0] is not None and out[-1][0] == (3.0, 0.0, 0.0)
    assert all(o is None for o in out[1:-1])
    c = p.core
    assert c.bad_frames == {"missing": 8, "tool_absent": 3} and c.dropouts == 1 and c.dropped >= 5
    assert not c.stale and c.published == 2


def test_device_errors_reopen_after_the_wait():
    p, a = poller([OSError("serial read failed"), [ToolFrame(1, 5, T_at(1.0), 0.1)]], fail_open=1)
    assert p.poll(0) is None and p.device_errors == 1 and a.opens == 1
    assert p.poll(10 * MS) is None and a.opens == 1                            # waits reconnect_after
    assert p.poll(60 * MS) is None and a.opens == 2 and p.device_errors == 2   # opened, read failed
    assert not a.is_open
    assert p.poll(120 * MS)[0] == (1.0, 0.0, 0.0) and a.opens == 3


def test_five_dof_tool():
    Rst = np.column_stack(((0, 0, 1), (1, 0, 0), (0, 1, 0))).astype(float)
    T = np.eye(4)
    T[:3, :3] = Rst
    cfg = TrackerSourceConfig(five_dof=True, tip_offset=tuple(T.reshape(16)))
    sensor = np.eye(4)
    sensor[:3, :3] = np.column_stack(((0, 1, 0), (0, 0, 1), (1, 0, 0)))  # coil (sensor z) along world +x
    p = NDIPoller(NDIConfig(), SourceCore(cfg, 0), FakeAdapter([[ToolFrame(1, 1, sensor, 0.0)]]), 0)
    _, R, _ = p.poll(MS)
    assert np.allclose(np.reshape(R, (3, 3)), np.eye(3), atol=1e-12)  # x along +x, y = the reference +y


# ------------------------------------------------------------------ NDITracker against a mocked ndicapy
@pytest.fixture
def mocked_ndicapy(monkeypatch):
    """A fake ndicapy: one Aurora with one wired tool on port handle 0x0A, BX transforms."""
    for mod in ("serial", "six", "sksurgerycore", "sksurgerynditracker"):  # installed with --no-deps + its pure deps
        pytest.importorskip(mod)
    m = types.ModuleType("ndicapy")
    m.NDI_OKAY, m.NDI_115200, m.NDI_8N1, m.NDI_NOHANDSHAKE = 0, 5, 0, 0
    state = {"frame": 0, "pose": [1.0, 0.0, 0.0, 0.0, 10.0, 20.0, 30.0, 0.05], "commands": []}
    m.ndiProbe = lambda name: 0
    m.ndiOpen = lambda name: "device"
    m.ndiClose = lambda dev: None
    m.ndiCommand = lambda dev, cmd: state["commands"].append(cmd)
    m.ndiGetError = lambda dev: 0
    m.ndiErrorString = lambda e: "ok"
    m.ndiVER = lambda dev, n: "Freeze Tag: AURORA Rev 010\n"
    phsr = {"n": 0}

    def n_handles(dev):
        # PHSR:02 (ports to initialise) once, then none; PHSR:03 (to enable): the one tool
        last = [c for c in state["commands"] if c.startswith("PHSR")][-1]
        if last == "PHSR:02":
            phsr["n"] += 1
            return 1 if phsr["n"] == 1 else 0
        return 1

    m.ndiGetPHSRNumberOfHandles = n_handles
    m.ndiGetPHSRHandle = lambda dev, i: 0x0A
    m.ndiGetBXFrame = lambda dev, h: state["frame"]
    m.ndiGetBXTransform = lambda dev, h: state["pose"]  # (qw, qx, qy, qz, x, y, z, quality) or "MISSING"
    monkeypatch.setitem(sys.modules, "ndicapy", m)
    monkeypatch.delitem(sys.modules, "sksurgerynditracker.nditracker", raising=False)
    monkeypatch.setattr("serial.tools.list_ports.comports", lambda: [types.SimpleNamespace(device="/dev/ttyUSB0")])
    return state


def test_nditracker_against_mocked_ndicapy(mocked_ndicapy):
    st = mocked_ndicapy
    a = NDIAdapter(NDIConfig(tracker_type="aurora", serial_port="/dev/ttyUSB0"))
    p = NDIPoller(NDIConfig(), SourceCore(TrackerSourceConfig(stale_after=0.05), 0), a, 0)
    st["frame"] = 1
    out = p.poll(10 * MS)
    assert a.is_open and "TSTART:" in st["commands"]
    assert out[0] == pytest.approx((10.0, 20.0, 30.0)) and np.allclose(out[1], np.eye(3).reshape(9))
    assert p.poll(20 * MS) is None and p.core.repeats == 1          # same frame number
    st["frame"], st["pose"] = 2, [0.70710678, 0.0, 0.0, 0.70710678, 1.0, 2.0, 3.0, 0.05]  # 90 deg about z
    out = p.poll(30 * MS)
    assert out[0] == pytest.approx((1.0, 2.0, 3.0))
    assert np.allclose(np.reshape(out[1], (3, 3)), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-7)
    st["frame"], st["pose"] = 3, "MISSING"
    assert p.poll(40 * MS) is None and p.core.bad_frames == {"missing": 1}
    a.close()
