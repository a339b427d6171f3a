"""TrackerModel: latency, dropouts, drifting bias, white noise and 5-DOF output of the simulated
EM tracker (one model for the in-process loop and the em_tracker node)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pbn_interfaces_py.rotations import euler_zyx, rotation
from pbn_sim.config import SimConfig
from pbn_sim.tracker import TrackerModel

AURORA = dict(dt=0.001, tracker_rate=40.0, tracker_noise_mm=0.05, tracker_noise_rad=0.002, seed=3)


def poses(n: int, v1: float = 1.0, dt: float = 0.025, pitch_rate: float = 0.0):
    """A needle moving along x at v1 mm/s, pitching at pitch_rate rad/s (no roll): n true poses."""
    return [((v1 * k * dt, 0.0, 0.0), rotation(0.0, pitch_rate * k * dt, 0.0)) for k in range(n)]


def test_a_perfect_tracker_returns_the_true_pose_and_draws_nothing():
    m = TrackerModel(SimConfig())
    assert m.perfect
    p, R = poses(1)[0]
    assert m.measure(p, R) == (p, R)
    assert m.rng.random() == TrackerModel(SimConfig()).rng.random()  # no draw was taken


def test_white_noise_has_the_configured_sigma_and_is_seeded():
    cfg = SimConfig(**AURORA)
    truth = poses(4000)
    a = [TrackerModel(cfg) for _ in range(2)]
    out = [[m.measure(*t) for t in truth] for m in a]
    assert out[0] == out[1]  # same seed, same sequence
    dp = np.array([np.subtract(s[0], t[0]) for s, t in zip(out[0], truth)])
    dang = np.array([np.subtract(euler_zyx(s[1]), euler_zyx(t[1])) for s, t in zip(out[0], truth)])
    assert np.allclose(dp.std(axis=0), 0.05, rtol=0.06) and np.allclose(dang.std(axis=0), 0.002, rtol=0.06)


def test_latency_returns_the_sample_of_whole_periods_ago():
    cfg = SimConfig(dt=0.001, tracker_rate=40.0, tracker_latency=0.025)
    assert cfg.tracker_delay_steps == 1
    m, truth = TrackerModel(cfg), poses(5)
    got = [m.measure(*t)[0] for t in truth]
    assert got == [truth[0][0], truth[0][0], truth[1][0], truth[2][0], truth[3][0]]


def test_dropouts_come_at_the_configured_rate():
    m = TrackerModel(SimConfig(dt=0.001, tracker_rate=40.0, tracker_dropout=0.2, seed=1))
    got = [m.measure(*t) for t in poses(5000)]
    assert abs(sum(g is None for g in got) / len(got) - 0.2) < 0.02 and m.missing == sum(g is None for g in got)


def test_the_bias_drifts_as_a_random_walk():
    # 0.01 mm/sqrt(s) over 100 s: ~0.1 mm, the same for every sample of a short window
    cfg = SimConfig(dt=0.001, tracker_rate=40.0, tracker_bias_walk_mm=0.01, seed=2)
    finals = []
    for seed in range(40):
        m = TrackerModel(dataclasses.replace(cfg, seed=seed))
        for t in poses(4000):
            p = m.measure(*t)[0]
        finals.append(p[1] - 0.0)
    assert 0.06 < float(np.std(finals)) < 0.14


def test_five_dof_keeps_the_axis_and_rebuilds_the_roll_with_no_spin():
    cfg = SimConfig(dt=0.001, tracker_rate=40.0, tracker_five_dof=True)
    m = TrackerModel(cfg)
    for p, R in poses(200, pitch_rate=0.01):
        p5, R5 = m.measure(p, R)
        assert np.allclose(np.reshape(R5, (3, 3))[:, 0], np.reshape(R, (3, 3))[:, 0], atol=1e-12)  # the axis
        assert np.allclose(R5, R, atol=1e-9)  # no roll and the first y along +y: the true frame
    rolled = TrackerModel(cfg)  # a true roll of 0.3 rad is what a 5-DOF sensor cannot see
    _, R5 = rolled.measure((0.0, 0.0, 0.0), rotation(0.3, 0.0, 0.0))
    assert euler_zyx(R5)[0] == pytest.approx(0.0, abs=1e-12)


def test_latency_is_rounded_to_control_periods_and_bounded_by_the_schema():
    assert SimConfig(dt=0.001, tracker_rate=100.0, tracker_latency=0.026).tracker_delay_steps == 3
    from pbn_interfaces_py.errors import ConfigError
    from pbn_interfaces_py.schema import build
    with pytest.raises(ConfigError, match="sim.tracker_dropout"):
        build(SimConfig, {"tracker_dropout": 1.5}, "sim")
    assert math.isclose(SimConfig(**AURORA).control_period, 0.025)
