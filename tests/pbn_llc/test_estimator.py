"""Realised-command estimate from consecutive tip rotations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from pbn_llc import CommandEstimator, body_rates
from pbn_interfaces_py.rotations import rotation


def _skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]], float)


def _flat(M):
    return tuple(float(v) for v in np.asarray(M).reshape(-1))


@settings(max_examples=300, deadline=None)
@given(w=st.tuples(*[st.floats(-0.5, 0.5)] * 3), dt=st.floats(1e-4, 1.0), seed=st.integers(0, 2**31 - 1))
def test_body_rates_recover_constant_rate(w, dt, seed):
    # |w| dt <= 0.87 rad: R^T R' = expm(dt [w]x) exactly, and the log map inverts it
    R = Rotation.random(random_state=seed).as_matrix()
    Rb = R @ expm(dt * _skew(w))
    got = body_rates(_flat(R), _flat(Rb), dt)
    assert np.allclose(got, w, rtol=0, atol=1e-9)


@pytest.mark.parametrize("w", [(0.0, 0.0, 0.0), (1e-9, 0.0, 0.0), (0.0, 2.0, -1.0), (0.3, -0.2, 2.5)])
def test_body_rates_small_and_large_angles(w):
    R = np.array(rotation(0.3, -0.4, 1.2)).reshape(3, 3)
    dt = 1.0
    got = body_rates(_flat(R), _flat(R @ expm(dt * _skew(w))), dt)
    assert np.allclose(got, w, rtol=0, atol=1e-9)


def test_command_estimator_maps_rates_to_commands():
    # v_y = omega_z, v_z = omega_y (eq. 1)
    vy, vz, dt = 0.012, -0.007, 1e-3
    R0 = np.array(rotation(0.1, 0.2, 0.3)).reshape(3, 3)
    est = CommandEstimator()
    assert est.update(0.0, _flat(R0)) == (0.0, 0.0) and not est.valid
    R1 = R0 @ expm(dt * _skew([0.0, vz, vy]))
    got = est.update(dt, _flat(R1))
    assert est.valid
    assert got == pytest.approx((vy, vz), abs=1e-9)
    # a sample that does not advance time is ignored for the estimate (held)
    assert est.update(dt, _flat(R0)) == pytest.approx((vy, vz), abs=1e-9)
    est.reset()
    assert not est.valid and (est.vy, est.vz) == (0.0, 0.0)


def test_estimator_along_plant_trajectory():
    # the plant's Euler-angle RK4 with held commands realises omega = (0, v_z, v_y)
    from pbn_interfaces_py.needle import NeedleParams
    from pbn_sim import NeedlePlant
    plant = NeedlePlant(NeedleParams())
    x = (0.0, 0.0, 0.0, 0.2, 0.1, -0.3)
    dy, dz, h = 0.3, -0.5, 1e-3
    vy, vz = plant.commands(0.0, dy, dz)
    est = CommandEstimator()
    est.update(0.0, rotation(*x[3:]))
    x = plant.step(0.0, x, dy, dz, h)
    got = est.update(h, rotation(*x[3:]))
    assert got == pytest.approx((vy, vz), rel=1e-8, abs=1e-12)
    assert math.isfinite(got[0])
