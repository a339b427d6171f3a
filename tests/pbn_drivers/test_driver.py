"""The actuator-driver API: last-line limits, the sim as a driver, and a driver written outside
the package replacing the sim by configuration only (real graph, real time)."""

from __future__ import annotations

import dataclasses
import math
import textwrap

import pytest

from pbn_ros.bag import decoded
from pbn_interfaces_py.errors import ConfigError
from pbn_drivers.driver import ActuatorDriver, load_driver
from pbn_drivers.limits import LastLineLimits
from pbn_sim.sim_driver import SimDriver

LIM = LastLineLimits(0.0, 35.0, 2.0)


def test_last_line_limits_clamp_offsets_and_rates():
    S, clamped = LIM.apply((10.05, 9.95, 40.0, -1.0), (10.0, 10.0, 34.99, 0.005), 0.01)
    assert S == pytest.approx((10.02, 9.98, 35.0, 0.0)) and clamped
    S, clamped = LIM.apply((10.01, 10.0, 20.0, 1.0), (10.0, 10.0, 20.0, 1.0), 0.01)
    assert S == (10.01, 10.0, 20.0, 1.0) and not clamped
    assert LIM.apply((math.nan, 1, 1, 1), (1, 1, 1, 1), 0.01) == (None, True)
    assert LIM.apply((1, 1, 1), (1, 1, 1, 1), 0.01) == (None, True)


def test_the_sim_driver_does_not_move_while_stopped_and_follows_targets():
    d = SimDriver(initial_state=(0, 0, 0, 0, 0, 0), initial_offsets=(17.5,) * 4)
    d.connect(), d.enable()
    d.update(0.5)
    assert d.tip_pose()[0] == (0.0, 0.0, 0.0)  # insertion speed 0: no motion
    d.set_insertion_speed(1.0)
    d.write_targets((20.0, 17.5, 15.0, 17.5))
    d.update(1.0)
    p, _ = d.tip_pose()
    assert p[0] == pytest.approx(1.0, abs=1e-3) and abs(p[1]) > 1e-6  # inserted 1 mm and bent
    assert d.read_positions() == (20.0, 17.5, 15.0, 17.5)
    d.stop()
    before = d.tip_pose()[0]
    d.update(1.0)
    assert d.tip_pose()[0] == before


def test_load_driver_names_what_is_wrong():
    with pytest.raises(ConfigError, match="importable"):
        load_driver("no_such_mod:X", {})
    with pytest.raises(ConfigError, match="subclass of pbn_drivers.driver.ActuatorDriver"):
        load_driver("pbn_drivers.limits:LastLineLimits", {})
    assert isinstance(load_driver("pbn_sim.sim_driver:SimDriver", {"dt": 0.002}), ActuatorDriver)


TINY_RIG = '''
"""A lab's driver, outside the pbn package: segments with a first-order servo lag, the needle
plant for the tissue (a test stand-in for the hardware)."""
import math

from pbn_drivers.driver import ActuatorDriver
from pbn_interfaces_py.needle import NeedleParams
from pbn_interfaces_py.rotations import rotation
from pbn_sim.config import SimConfig
from pbn_sim.plant import NeedlePlant
from pbn_interfaces_py.needle import project


class TinyRig(ActuatorDriver):
    def __init__(self, tau=0.02, **params):
        super().__init__(**params)
        self.tau = float(tau)

    @classmethod
    def from_graph(cls, context, **params):
        rig = cls(**params)
        rig.x = context.step.initial_state
        rig.S = tuple(context.config("sim", SimConfig).initial_offsets)
        rig.target = rig.S
        rig.needle = context.config("needle", NeedleParams)
        return rig

    def connect(self): self.v = 0.0; self.t = 0.0
    def enable(self): pass
    def write_targets(self, S): self.target = tuple(S)
    def set_insertion_speed(self, v): self.v = v
    def read_positions(self): return self.S
    def stop(self): self.v = 0.0
    def disable(self): self.v = 0.0

    def update(self, dt):
        a = 1.0 - math.exp(-dt / self.tau)
        self.S = tuple(s + a * (g - s) for s, g in zip(self.S, self.target))
        if self.v > 0:
            import dataclasses
            plant = NeedlePlant(dataclasses.replace(self.needle, v1=self.v))
            dy, dz = project(self.S, self.needle.offset_ref)
            for i in range(10):
                self.x = plant.step(self.t + i * dt / 10, self.x, dy, dz, dt / 10)
        self.t += dt

    def tip_pose(self):
        return self.x[:3], rotation(*self.x[3:6])
'''


@pytest.mark.graph
def test_a_driver_written_outside_the_package_replaces_the_sim_by_config_only(tmp_path, monkeypatch):
    from graph_helpers import config
    from pbn.run import run_graph
    from pbn_interfaces_py import topics as tp
    from pbn_ros import msgs
    from pbn_record.reader import open_bag

    (tmp_path / "tiny_rig.py").write_text(textwrap.dedent(TINY_RIG))
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    cfg = config(6.0)
    cfg = dataclasses.replace(cfg, graph=dataclasses.replace(
        cfg.graph, sim="pbn_drivers.driver_node --ros-args -p driver:=tiny_rig:TinyRig -p driver.tau:=0.03"))
    gr = run_graph(cfg, out=tmp_path / "out", quiet=True, figures=False, clock="wall", record=tmp_path / "r.mcap")
    m = gr.metrics
    assert m["bound_violations"] == 0
    assert m["position_error_mm"]["final"] < 0.8 * m["position_error_mm"]["initial"]  # the loop closes on it
    assert "TinyRig" in m["graph"]["diagnostics"]["needle_sim"]["message"]
    b = open_bag(tmp_path / "r.mcap")
    states = [msg for _t, msg in decoded(b, tp.JOINT_STATES.name)]
    js = [msgs.joint_positions_mm(msg) for msg in states]
    assert len(js) > 500 and all(0.0 <= s <= 35.0 for S in js for s in S)
    # the driver stops for good at the run's end: no period past it, however long the node lingers
    last = max(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in states)
    assert last <= cfg.sim.duration + 1e-6, last


STUCK_RIG = '''
"""TinyRig whose link dies after 1 s: write_targets never returns (a serial read with no timeout)."""
import time

from tiny_rig import TinyRig


class StuckRig(TinyRig):
    def write_targets(self, S):
        if self.t > 1.0:
            time.sleep(60)
        super().write_targets(S)
'''


@pytest.mark.graph
def test_a_driver_that_stops_answering_ends_the_run_safely_and_is_named(tmp_path, monkeypatch):
    from graph_helpers import config
    from pbn.run import GraphError, run_graph
    from pbn_interfaces_py import topics as tp
    from pbn_ros import msgs
    from pbn_record.reader import open_bag

    (tmp_path / "tiny_rig.py").write_text(textwrap.dedent(TINY_RIG))
    (tmp_path / "stuck_rig.py").write_text(textwrap.dedent(STUCK_RIG))
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    cfg = config(6.0)
    cfg = dataclasses.replace(cfg, graph=dataclasses.replace(
        cfg.graph, sim="pbn_drivers.driver_node --ros-args -p driver:=stuck_rig:StuckRig -p driver_timeout:=0.3"))
    with pytest.raises(GraphError, match="node 'sim' died with exit code 1") as e:
        run_graph(cfg, out=tmp_path / "out", quiet=True, figures=False, clock="wall", record=tmp_path / "r.mcap")
    b = open_bag(tmp_path / "r.mcap")
    halts = [msg.data for _t, msg in decoded(b, tp.HALT.name)]
    assert halts and halts[-1] is True  # pbn run commanded the safe stop
    logs = " ".join(msg.msg for _t, msg in decoded(b, tp.ROSOUT.name))
    assert "a driver call has not returned" in logs and "driver_timeout = 0.3 s" in logs
    stamps = [msgs.stamp_to_ns(msg.header.stamp) for _t, msg in decoded(b, tp.JOINT_STATES.name)]
    assert 0.9e9 < max(stamps) < 1.6e9  # the periods stopped with the stuck call (at t ~ 1 s)
    assert "t = " in str(e.value)



def test_the_driver_guard_limits_rate_relative_to_the_targets_written_last():
    """A real actuator lags its commands by about a period: the allocator's full-rate commands,
    each rate_max * period from the previous (the set written last), pass unclamped although the
    measured offsets trail; within a period every command is relative to the same written set."""
    r = 2.0 * 0.01
    meas = (10.0, 10.0, 10.0, 10.0)
    S1, c = LIM.guard((10.0 + r, 10.0 - r, 10.0, 10.0), meas, None, 0.01)
    assert S1 == (10.0 + r, 10.0 - r, 10.0, 10.0) and not c
    # the segments have not moved yet: the next full-rate step is still accepted (the old rule,
    # relative to the measured offsets, clamped it to meas + r)
    S2, c = LIM.guard((10.0 + 2 * r, 10.0 - 2 * r, 10.0, 10.0), meas, S1, 0.01)
    assert S2 == (10.0 + 2 * r, 10.0 - 2 * r, 10.0, 10.0) and not c
    # a second command in the same period (S1 still the written set) cannot add to S2
    S3, c = LIM.guard((10.0 + 3 * r, 10.0 - 3 * r, 10.0, 10.0), meas, S1, 0.01)
    assert c and S3 == pytest.approx(S2)
    # a jump is limited relative to the written set, and the box still holds
    S, c = LIM.guard((12.0, 34.0, 10.0, 40.0), meas, S2, 0.01)
    assert c and S == pytest.approx((10.0 + 3 * r, 10.0 - r, 10.0, 10.0 + r))
    S, c = LIM.guard((40.0,) * 4, (34.99,) * 4, (34.99,) * 4, 0.01)
    assert S == (35.0,) * 4 and c
    assert LIM.guard((math.nan, 1, 1, 1), meas, S2, 0.01) == (None, True)


def test_the_driver_guard_stays_within_reach_of_the_measured_offsets():
    """A stuck actuator: commands walking away at rate_max are stopped at (lag_periods + 1)
    rate_max period from the measured offsets, not carried on for ever; with nothing written
    (the start, after a stop) the reference is the measured offsets."""
    r = 2.0 * 0.01
    meas = (10.0,) * 4
    written = None
    for _ in range(50):
        written, _c = LIM.guard(tuple(v + 1.0 for v in written or meas), meas, written, 0.01)
    assert max(abs(a - b) for a, b in zip(written, meas)) == pytest.approx((LIM.lag_periods + 1) * r)
    S, c = LIM.guard((11.0,) * 4, meas, None, 0.01)
    assert c and S == pytest.approx((10.0 + r,) * 4)
    # lag_periods 0: the old rule, relative to the measured offsets
    L0 = dataclasses.replace(LIM, lag_periods=0.0)
    S, c = L0.guard((10.0 + 2 * r,) * 4, meas, (10.0 + r,) * 4, 0.01)
    assert c and S == pytest.approx((10.0 + r,) * 4)
