"""The segments' actuator model (pbn_sim/actuator.py): delay -> first-order lag -> backlash."""

from __future__ import annotations

import math

import pytest

from pbn_sim.actuator import SegmentActuator
from pbn_sim.sim_driver import SimDriver
from pbn_sim.plant_config import PlantConfig

DT = 0.001


def _steps(act: SegmentActuator, targets):
    return [act.step(t) for t in targets]


def test_an_ideal_actuator_returns_the_targets_themselves():
    act = SegmentActuator(DT, initial=(17.5,) * 4)
    assert act.ideal
    for S in ((17.5, 18.0, 17.0, 17.5), (1.0, 2.0, 3.0, 4.0)):
        out = act.step(S)
        assert out == S and all(a is b for a, b in zip(out, S))  # the same floats: bit for bit


def test_the_lag_reaches_63_percent_of_a_step_at_tau():
    tau = 0.05
    act = SegmentActuator(DT, tau=tau, initial=(0.0,) * 4)
    n = round(tau / DT)
    out = _steps(act, [(1.0, 2.0, -1.0, 0.0)] * n)
    assert out[-1] == pytest.approx((1 - math.exp(-1), 2 * (1 - math.exp(-1)), -(1 - math.exp(-1)), 0.0), rel=1e-12)
    assert out[n // 2 - 1][0] == pytest.approx(1 - math.exp(-0.5), rel=1e-12)  # the exact exponential
    assert all(b[0] > a[0] for a, b in zip(out, out[1:]))  # monotone, no overshoot
    assert _steps(act, [(1.0, 2.0, -1.0, 0.0)] * 2000)[-1][0] == pytest.approx(1.0, abs=1e-12)


def test_the_backlash_holds_until_the_command_moves_past_it():
    act = SegmentActuator(DT, backlash=0.2, initial=(0.0,) * 4)  # the segment within 0.1 mm of the drive
    seq = [0.05, 0.1, 0.15, 0.3, 0.25, 0.1, 0.05, -0.2]
    got = [s[0] for s in _steps(act, [(c, 0.0, 0.0, 0.0) for c in seq])]
    assert got == pytest.approx([0.0, 0.0, 0.05, 0.2, 0.2, 0.2, 0.15, -0.1], abs=1e-15)
    # the reversal at 0.3: the command travelled back 0.2 mm (= the backlash) before the segment moved


def test_the_delay_shifts_the_targets_by_whole_plant_steps():
    act = SegmentActuator(DT, delay=0.003, initial=(9.0,) * 4)
    assert act.delay_steps == 3
    targets = [(float(i),) * 4 for i in range(10)]
    got = _steps(act, targets)
    assert got == [(9.0,) * 4] * 3 + targets[:-3]
    act.reset((1.0,) * 4)
    assert _steps(act, targets[:4]) == [(1.0,) * 4] * 3 + [targets[0]]


def test_the_parts_apply_in_order_delay_then_lag():
    act = SegmentActuator(DT, tau=0.01, delay=0.002, initial=(0.0,) * 4)
    out = [s[0] for s in _steps(act, [(1.0,) * 4] * 5)]
    a = 1 - math.exp(-DT / 0.01)
    assert out[:2] == [0.0, 0.0]  # the step has not arrived yet
    assert out[2] == pytest.approx(a, rel=1e-12) and out[4] == pytest.approx(1 - (1 - a) ** 3, rel=1e-12)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="tau"):
        SegmentActuator(DT, tau=-1.0)
    with pytest.raises(ValueError, match="dt > 0"):
        SegmentActuator(0.0)


def test_the_sim_driver_segments_follow_their_targets_through_the_lag():
    d = SimDriver(initial_state=(0.0,) * 6, initial_offsets=(17.5,) * 4, plant=PlantConfig(actuator_tau=0.05))
    d.connect(), d.enable()
    d.write_targets((20.0, 17.5, 15.0, 17.5))
    assert d.read_positions() == (17.5,) * 4  # a lagging servo has not moved yet
    d.update(0.05)
    assert d.read_positions()[0] == pytest.approx(17.5 + 2.5 * (1 - math.exp(-1)), rel=1e-9)
    assert d.tip_pose()[0] == (0.0, 0.0, 0.0)  # no insertion speed: the tip stays
    d.stop()
    held = d.read_positions()
    d.update(0.1)
    assert d.read_positions() == held  # a stop holds the segments where they are
