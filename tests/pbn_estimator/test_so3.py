"""SO(3) helpers of the estimator: Exp/Log round trips and the Jacobians against finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from pbn_estimator import so3

RNG = np.random.default_rng(7)
ANGLES = [0.0, 1e-9, 1e-5, 0.009, 0.011, 0.3, 2.0, 3.1, np.pi - 1e-7]


def _vectors():
    for a in ANGLES:
        for _ in range(5):
            n = RNG.normal(size=3)
            yield a * n / np.linalg.norm(n)


@pytest.mark.parametrize("phi", list(_vectors()))
def test_exp_is_the_matrix_exponential_and_log_inverts_it(phi):
    R = so3.exp(phi)
    assert np.allclose(R, expm(so3.skew(phi)), atol=1e-13)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-14) and np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(so3.log(R), phi, atol=1e-9)
    assert np.allclose(so3.log(R), Rotation.from_matrix(R).as_rotvec(), atol=1e-9)


def test_skew_and_vee():
    w, v = RNG.normal(size=3), RNG.normal(size=3)
    assert np.allclose(so3.skew(w) @ v, np.cross(w, v))
    assert np.allclose(so3.vee(so3.skew(w)), w)


def test_log_of_a_half_turn_and_of_random_rotations():
    for axis in np.eye(3):
        assert np.isclose(np.linalg.norm(so3.log(so3.exp(np.pi * axis))), np.pi)
        assert np.allclose(np.abs(so3.log(so3.exp(np.pi * axis))), np.pi * axis, atol=1e-7)
    for R in Rotation.random(50, random_state=3).as_matrix():
        assert np.allclose(so3.exp(so3.log(R)), R, atol=1e-10)


@pytest.mark.parametrize("phi", [np.zeros(3), np.array([1e-4, -2e-4, 3e-4]), np.array([0.004, 0.007, -0.003]),
                                 np.array([0.3, -0.5, 0.2]), np.array([1.5, 0.4, -1.0])])
def test_right_jacobian_is_the_derivative_of_exp(phi):
    # Exp(phi + d) = Exp(phi) Exp(J_r(phi) d): J_r[:, i] = d/de Log(Exp(phi)^T Exp(phi + e e_i)) at 0
    eps = 1e-6
    R0 = so3.exp(phi)
    fd = np.column_stack([(so3.log(R0.T @ so3.exp(phi + eps * e)) - so3.log(R0.T @ so3.exp(phi - eps * e))) / (2 * eps)
                          for e in np.eye(3)])
    assert np.allclose(so3.right_jacobian(phi), fd, atol=1e-8)


@pytest.mark.parametrize("phi", [np.array([1e-4, -2e-4, 3e-4]), np.array([0.3, -0.5, 0.2]), np.array([1.5, 0.4, -1.0])])
def test_left_jacobian_is_the_mean_of_exp_along_phi(phi):
    s = np.linspace(0.0, 1.0, 2001)
    mean = np.trapezoid([so3.exp(si * phi) for si in s], s, axis=0)
    assert np.allclose(so3.left_jacobian(phi), mean, atol=1e-6)


@pytest.mark.parametrize("phi", [np.zeros(3), np.array([1e-4, -2e-4, 3e-4]), np.array([0.006, 0.005, -0.004]),
                                 np.array([0.008, 0.006, 0.0]), np.array([0.3, -0.5, 0.2]), np.array([1.5, 0.4, -1.0])])
def test_left_jacobian_rate_matches_finite_differences(phi):
    v = np.array([1.0, -0.3, 0.5])
    eps = 1e-6
    fd = np.column_stack([(so3.left_jacobian(phi + eps * e) @ v - so3.left_jacobian(phi - eps * e) @ v) / (2 * eps)
                          for e in np.eye(3)])
    assert np.allclose(so3.left_jacobian_rate(phi, v), fd, atol=1e-8)


def test_series_and_closed_forms_agree_at_the_switch():
    for a in (so3.SMALL * (1 - 1e-9), so3.SMALL * (1 + 1e-9)):
        phi = a * np.array([0.6, 0.0, 0.8])
        assert np.allclose(so3.exp(phi), expm(so3.skew(phi)), atol=1e-15)
    lo = so3.left_jacobian_rate(so3.SMALL * (1 - 1e-9) * np.array([0.6, 0, 0.8]), np.ones(3))
    hi = so3.left_jacobian_rate(so3.SMALL * (1 + 1e-9) * np.array([0.6, 0, 0.8]), np.ones(3))
    assert np.allclose(lo, hi, atol=1e-10)
