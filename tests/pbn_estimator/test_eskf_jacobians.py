"""The filter's Jacobians against central finite differences: the process transition F and its
continuous-time A, and the measurement H of the 6-DOF and 5-DOF residuals; the process model
against the plant (pbn_sim) it is meant to describe."""

from __future__ import annotations

import numpy as np
import pytest

from pbn_estimator import measurement, model, so3
from pbn_interfaces_py.needle import NeedleParams
from pbn_interfaces_py.rotations import euler_zyx, rotation
from pbn_sim.disturbance import Disturbance, DisturbanceTerm
from pbn_sim.plant import NeedlePlant

EFM = NeedleParams().efm
EPS = 1e-6
# (nominal state, input, dt): a tracker step, a long gap, and a fast strongly curved case where
# every term of F is large enough to be checked
CASES = [
    ((0.3, -0.2, 0.1), (0.1, 0.2, -0.3), (0.003, -0.002), (1.0, 0.5, 0.4), 0.025),
    ((10.0, 2.0, -1.0), (-0.4, 0.3, 1.2), (-0.004, 0.006), (2.0, -0.7, 0.6), 0.3),
    ((1.0, 2.0, 3.0), (0.5, -0.6, 0.9), (0.05, -0.08), (15.0, 0.6, -0.8), 1.0),
]


def _nominal(case):
    p, euler, f, u, dt = case
    return np.array(p, float), np.array(rotation(*euler)).reshape(3, 3), np.array(f, float), u, dt


def _plus(p, R, f, dx):
    return p + dx[0:3], R @ so3.exp(dx[3:6]), f + dx[6:8]


def _minus(a, b):
    return np.concatenate((a[0] - b[0], so3.log(b[1].T @ a[1]), a[2] - b[2]))


def _omega(u, f):
    return model.body_rates(u, f, model.gain(EFM, u))


def _step(p, R, f, u, dt):
    return (*model.step(p, R, _omega(u, f), u, dt)[:2], f)


@pytest.mark.parametrize("case", CASES)
def test_transition_F_matches_finite_differences_of_the_step(case):
    p, R, f, u, dt = _nominal(case)
    ref = _step(p, R, f, u, dt)
    fd = np.column_stack([
        (_minus(_step(*_plus(p, R, f, EPS * e), u, dt), ref) - _minus(_step(*_plus(p, R, f, -EPS * e), u, dt), ref))
        / (2 * EPS) for e in np.eye(model.N)])
    F = model.step(p, R, _omega(u, f), u, dt)[2]
    scale = np.abs(fd).max(axis=0)  # per column: each block is checked at its own size
    assert np.all(np.abs(F - fd) <= 1e-7 * scale + 1e-12), np.abs(F - fd) / (scale + 1e-30)
    assert np.abs(fd[0:3, 6:8]).max() > 1e-6 * dt  # the f -> p coupling is really exercised


@pytest.mark.parametrize("case", CASES)
def test_continuous_A_is_the_small_step_limit_of_F(case):
    p, R, f, u, _ = _nominal(case)
    omega = _omega(u, f)
    h = 1e-7
    A = model.error_dynamics(R, omega, u)
    assert np.allclose((model.step(p, R, omega, u, h)[2] - np.eye(model.N)) / h, A, atol=1e-5 * np.abs(A).max())
    assert np.allclose(A[0:3, 3:6] @ np.array([0, 1.0, 0]), u[0] * R @ np.array([0, 0, -1.0]))  # pitch tilts p' to -z_N


def test_the_model_integrates_like_the_plant():
    # eq. (1) with eq. (10): the plant's ZYX RK4 at 1 kHz and the exact step agree over 20 s
    needle = NeedleParams()
    plant = NeedlePlant(needle, Disturbance((DisturbanceTerm("y", "const", 0.003), DisturbanceTerm("z", "const", -0.002))))
    x = (1.0, -2.0, 0.5, 0.02, 0.01, -0.03)
    delta, f = (0.5, -0.4), np.array([0.003, -0.002])
    p, R = np.array(x[:3]), np.array(rotation(*x[3:])).reshape(3, 3)
    u = (needle.v1, *delta)
    for k in range(20_000):
        x = plant.step(k * 1e-3, x, *delta, 1e-3)
    for _ in range(40):
        p, R, _ = model.step(p, R, _omega(u, f), u, 0.5)
    assert np.allclose(p, x[:3], atol=1e-8)
    assert np.allclose(euler_zyx(tuple(R.ravel())), x[3:], atol=1e-10)


@pytest.mark.parametrize("case", CASES)
def test_the_written_out_step_is_the_general_one(case):
    # Exp, J_l e1, J_r and d(J_l e1)/d phi of so3 for phi = omega dt, omega_x = 0
    p, R, f, u, dt = _nominal(case)
    omega = _omega(u, f)
    phi, B = omega * dt, model.input_matrix(u)
    p1, R1, F = model.step(p, R, omega, u, dt)
    g = so3.left_jacobian(phi) @ model.E1
    assert np.allclose(R1, R @ so3.exp(phi), atol=1e-15) and np.allclose(p1, p + u[0] * dt * R @ g, atol=1e-13)
    assert np.allclose(F[0:3, 3:6], -u[0] * dt * R @ so3.skew(g), atol=1e-15)
    assert np.allclose(F[0:3, 6:8], u[0] * dt * dt * R @ so3.left_jacobian_rate(phi, model.E1) @ B, atol=1e-15)
    assert np.allclose(F[3:6, 3:6], so3.exp(phi).T, atol=1e-15)
    assert np.allclose(F[3:6, 6:8], dt * so3.right_jacobian(phi) @ B, atol=1e-15)


def _residual_jacobian(dof, p, R, z):
    return -np.column_stack([
        (measurement.residual(dof, *_plus(p, R, np.zeros(2), EPS * e)[:2], *z)
         - measurement.residual(dof, *_plus(p, R, np.zeros(2), -EPS * e)[:2], *z)) / (2 * EPS)
        for e in np.eye(model.N)])


@pytest.mark.parametrize("dof", [6, 5])
@pytest.mark.parametrize("euler", [(0.0, 0.0, 0.0), (0.3, -0.6, 1.9), (2.5, 1.2, -2.0)])
def test_measurement_H_matches_finite_differences(dof, euler):
    p, R = np.array([1.0, -2.0, 3.0]), np.array(rotation(*euler)).reshape(3, 3)
    H = measurement.jacobian(dof)
    assert np.allclose(_residual_jacobian(dof, p, R, (p, R)), H, atol=1e-9)  # at the prediction
    z = (p + [0.1, -0.05, 0.02], R @ so3.exp([0.004, -0.003, 0.002]))  # near it: to first order in nu
    assert np.allclose(_residual_jacobian(dof, p, R, z), H, atol=5e-3)
    assert np.allclose(measurement.residual(dof, p, R, *z), H @ np.r_[z[0] - p, 0.004, -0.003, 0.002, 0, 0],
                       atol=2e-5)


def test_the_5dof_residual_ignores_the_roll_of_the_measurement():
    p, R = np.zeros(3), np.array(rotation(0.2, 0.3, -0.4)).reshape(3, 3)
    R_m = R @ so3.exp([0.0, 0.01, -0.02])
    for roll in (0.0, 0.5, -2.0, np.pi):
        assert np.allclose(measurement.residual(5, p, R, p, R_m @ so3.exp([roll, 0, 0])),
                           measurement.residual(5, p, R, p, R_m), atol=1e-15)
    assert np.allclose(measurement.residual(5, p, R, p, R_m)[3:], [0.01, -0.02], atol=1e-6)
