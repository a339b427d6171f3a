"""The 5-DOF sensor in the compiled chain (sim.tracker_five_dof): kernels.roll_frame against
pbn_tracking.five_dof.RollTransport on random axis sequences, and the Aurora-like configs as
shipped (5-DOF sensor, 5-DOF filter) run by the kernel, against pbn.loop.run.

RollTransport's dot products go through numpy's BLAS: on an FMA machine OpenBLAS's ddot of
three terms is a fused multiply-add chain, which kernels.dot3 repeats, and the frames are then
equal bit for bit; elsewhere they agree to round-off (1e-15 on unit vectors).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import pbn_fast
from pbn.config import load_config
from pbn.loop import COLUMNS, run as loop_run
from pbn_fast import kernels as K
from pbn_fast import layout as L
from pbn_tracking.five_dof import BadFrame, RollTransport

from test_fast_estimator import assert_same_run, load
from test_fast_runs import kernel_status

CONFIG = Path(__file__).resolve().parents[2] / "config"
REF = tuple(RollTransport().reference)


def _fma_dot(a, b) -> float:
    """a . b as a fused multiply-add chain from 0, each step rounded once (exact rationals)."""
    from fractions import Fraction as F

    acc = 0.0
    for x, y in zip(a, b):
        acc = float(F(x) * F(y) + F(acc))
    return acc


def numpy_dot_is_fma() -> bool:
    """Whether numpy's 3-term dot is the FMA chain on this machine (on a few random probes)."""
    rng = np.random.default_rng(5)
    probes = [(rng.normal(size=3), rng.normal(size=3)) for _ in range(200)]
    return all(float(a @ b) == _fma_dot(a.tolist(), b.tolist()) for a, b in probes)


FMA = numpy_dot_is_fma()


def test_dot3_is_numpys_dot():
    """kernels.dot3 equals numpy's dot (bit for bit where numpy's is the FMA chain)."""
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(3000):
        a, b = rng.normal(size=3) * rng.uniform(0.01, 100.0), rng.normal(size=3)
        got, want = K.dot3(a, b), float(a @ b)
        assert got == want if FMA else abs(got - want) <= 4e-16 * (np.abs(a) @ np.abs(b)), (a, b)
        worst = max(worst, abs(got - want))
    assert K.cross3((1.0, 2.0, 3.0), (-4.0, 0.5, 2.0)) == tuple(np.cross([1.0, 2.0, 3.0], [-4.0, 0.5, 2.0]))


def axes(rng, n: int, step: float) -> np.ndarray:
    """n needle axes: a random walk of about `step` rad per sample from near +x, unnormalised."""
    x = np.array([1.0, 0.0, 0.0]) + rng.normal(size=3) * 0.2
    out = []
    for _ in range(n):
        x = x / np.linalg.norm(x) + rng.normal(size=3) * step
        out.append(x * rng.uniform(0.5, 2.0))
    return np.array(out)


@pytest.mark.parametrize("seed,step", [(0, 0.002), (1, 0.05), (2, 0.2), (3, 0.0)])
def test_roll_frame_is_roll_transport(seed, step):
    """A sequence of 400 axes through both: every frame equal (or to 1e-15 without FMA)."""
    rng = np.random.default_rng(seed)
    rt, py = np.zeros(L.ROLL_LEN), RollTransport()
    for i, x in enumerate(axes(rng, 400, step)):
        code, R = K.roll_frame(rt, REF, (float(x[0]), float(x[1]), float(x[2])))
        want = py.frame(x).reshape(-1)
        assert code == 0, i
        got = np.array(R)
        if FMA:
            assert np.array_equal(got, want), (i, np.max(np.abs(got - want)))
        else:
            assert np.max(np.abs(got - want)) <= 1e-15, i


def test_a_reference_along_the_axis_is_a_bad_frame():
    """The first axis along the roll reference: RollTransport raises, the kernel says 1 and keeps no frame."""
    rt = np.zeros(L.ROLL_LEN)
    with pytest.raises(BadFrame, match="roll_reference"):
        RollTransport().frame((0.0, 1.0, 1e-4))
    code, R = K.roll_frame(rt, REF, (0.0, 1.0, 1e-4))
    assert code == 1 and math.isnan(R[0]) and rt[0] == 0.0


def test_an_axis_flip_is_a_bad_frame():
    """More than 120 deg between two samples: RollTransport raises, the kernel says 1, its frame stays."""
    py, rt = RollTransport(), np.zeros(L.ROLL_LEN)
    first = (1.0, 0.1, 0.0)
    py.frame(first)
    assert K.roll_frame(rt, REF, first)[0] == 0
    kept = rt.copy()
    flipped = (-1.0, 0.2, 0.05)
    with pytest.raises(BadFrame, match="axis_flip"):
        py.frame(flipped)
    code, _ = K.roll_frame(rt, REF, flipped)
    assert code == 1 and np.array_equal(rt, kept)


def test_the_shipped_aurora_configs_are_the_kernels():
    """config/case*_aurora.yaml as shipped (a 5-DOF sensor) run on the compiled chain."""
    for name in ("case1_aurora", "case2_aurora"):
        cfg = load_config(CONFIG / f"{name}.yaml")
        assert cfg.sim.tracker_five_dof and cfg.estimator.five_dof, name
        ok, why = pbn_fast.supports(cfg)
        assert ok, why


@pytest.mark.parametrize("name", ["case1_aurora", "case2_aurora"])
def test_aurora_5dof_sensor(name):
    """The Aurora-like configs as shipped, 30 s: the kernel runs them to the end, every column to 1e-9."""
    assert_same_run(load(name, 30.0))


def test_5dof_sensor_without_the_estimator():
    """The 5-DOF sensor straight to the controllers (no filter), with noise and latency."""
    cfg = load("case2_aurora", 15.0)
    assert_same_run(replace(cfg, estimator=replace(cfg.estimator, enabled=False)))


def test_5dof_sensor_with_dropouts_and_drift():
    """Missing samples leave the roll where it was (the transport resumes at the next sample)."""
    assert_same_run(load("case1_aurora", 15.0, tracker_dropout=0.15, tracker_bias_walk_rad=5e-4, seed=7))


def test_a_bad_first_frame_is_the_loops():
    """A tip axis along the roll reference at the first sample: the kernel hands the run to
    pbn.loop.run, which raises what RollTransport raises."""
    cfg = load("case1_aurora", 2.0, tracker_noise_rad=0.0)

    ie = list(cfg.sim.initial_error)
    ie[4], ie[5] = 0.0, 1.5707  # theta, psi: the tip axis 1e-4 rad from +y (within (-pi/2, pi/2))
    cfg = replace(cfg, sim=replace(cfg.sim, initial_error=tuple(ie)))
    assert kernel_status(cfg)[0] == L.ST_FRAME
    with pytest.raises(BadFrame):
        pbn_fast.run(cfg)


@pytest.mark.slow
def test_case2_aurora_full_length():
    """The whole 120 s of case2_aurora.yaml as shipped: every column to 1e-9."""
    assert_same_run(load("case2_aurora"))


@pytest.mark.slow
def test_case1_aurora_full_length():
    """The whole 120 s of case1_aurora.yaml as shipped: every column to 1e-9 (~1e-12 here). (With
    the HLC gains before the approach bound the segment offsets S1..S4 left 1e-9 after 75 s: a
    round-off-level change grew in the allocation's null space, where S1, S3 and S2, S4 move
    together, and the loop with one filter parameter one ulp off did the same; with the slower
    angle loop it no longer grows, and the exception this test held them to is gone.)"""
    assert_same_run(load("case1_aurora"))
