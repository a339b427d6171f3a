"""Needle plant: eq. (1) kinematics, realised commands eq. (10), RK4 integration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from pbn_interfaces_py.errors import StateError
from pbn_interfaces_py.needle import NeedleParams
from pbn_interfaces_py.rotations import euler_zyx, rotation
from pbn_sim import Disturbance, DisturbanceTerm, NeedlePlant, dynamics, kinematics, realised_commands
from pbn_sim.plant import PITCH_LIMIT

PARAMS = NeedleParams(v1=1.5, kmin=0.0125, kmax=0.015)


def _skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]], float)


def _run(plant: NeedlePlant, x, dy, dz, h, n, t0=0.0):
    t = t0
    for _ in range(n):
        x = plant.step(t, x, dy, dz, h)
        t += h
    return x


# --------------------------------------------------------------------------- exact arcs
def test_yaw_only_traces_circle_in_xy_plane():
    d = 0.5
    plant = NeedlePlant(PARAMS)
    K = PARAMS.efm.gain_of_offset(d, 0.0)
    assert K == PARAMS.kmin                      # delta = (d, 0) lies on a plane i pi/2
    kappa = K * d                                # v_y = K d v1 at speed v1: curvature K d
    x = (0.0,) * 6
    h, n = 0.01, 10_000                          # 100 s, s = 150 mm, psi = 1.9 rad
    x = _run(plant, x, d, 0.0, h, n)
    s = PARAMS.v1 * h * n
    # RK4 on x' = v1 cos(kappa v1 t) (psi exactly linear): global error ~ h^4 (kappa v1)^4 s, tiny
    expect = (math.sin(kappa * s) / kappa, (1 - math.cos(kappa * s)) / kappa, 0.0)
    assert np.abs(np.array(x[:3]) - expect).max() < 1e-6
    assert x[3] == 0.0 and x[4] == 0.0
    assert x[5] == pytest.approx(kappa * s, abs=1e-9)
    assert math.hypot(x[0], x[1] - 1 / kappa) == pytest.approx(1 / (K * d), abs=1e-6)


def test_pitch_only_traces_circle_in_xz_plane_towards_minus_z():
    d = 0.5
    plant = NeedlePlant(PARAMS)
    K = PARAMS.efm.gain_of_offset(0.0, d)
    assert K == PARAMS.kmin
    kappa = K * d
    x = (0.0,) * 6
    h, n = 0.01, 10_000                          # theta reaches 0.94 rad < 80 deg
    x = _run(plant, x, 0.0, d, h, n)
    s = PARAMS.v1 * h * n
    # theta' = v_z > 0 and z' = -v1 sin(theta): the tip bends towards -z
    expect = (math.sin(kappa * s) / kappa, 0.0, -(1 - math.cos(kappa * s)) / kappa)
    assert np.abs(np.array(x[:3]) - expect).max() < 1e-6
    assert x[2] < 0
    assert x[3] == 0.0 and x[5] == 0.0
    assert x[4] == pytest.approx(kappa * s, abs=1e-9)


@pytest.mark.parametrize("angle", [math.pi / 4, 0.3, 2.0, -2.5, -math.pi / 4])
def test_general_offset_traces_circle_of_radius_one_over_K_delta(angle):
    # A constant body rate omega = (0, v_z, v_y) with the velocity along body x is a rigid
    # rotation about a body-fixed axis: the tip moves on a circle of radius v1/|omega| =
    # 1/(K(theta_d)|delta|) in the plane of x0 and n = omega x e_x / |omega| = (0, v_y, -v_z)/|v|,
    # and R(t) = R0 expm(t [omega]x). Euler angles (with phi != 0) must reproduce both.
    d = 0.6
    dy, dz = d * math.cos(angle), d * math.sin(angle)
    plant = NeedlePlant(PARAMS)
    K = PARAMS.efm.gain(angle)
    vy, vz = plant.commands(0.0, dy, dz)
    assert (vy, vz) == pytest.approx((K * dy * PARAMS.v1, K * dz * PARAMS.v1), rel=1e-14)
    w = math.hypot(vy, vz)
    kappa = w / PARAMS.v1
    assert kappa == pytest.approx(K * d, rel=1e-12)
    h, n = 0.01, 6_000                           # 60 s, 90 mm, turn of ~0.8 rad
    x = _run(plant, (0.0,) * 6, dy, dz, h, n)
    t = h * n
    s = PARAMS.v1 * t
    nrm = np.array([0.0, vy, -vz]) / w
    expect = math.sin(kappa * s) / kappa * np.array([1.0, 0, 0]) + (1 - math.cos(kappa * s)) / kappa * nrm
    assert np.abs(np.array(x[:3]) - expect).max() < 1e-6
    R = np.array(rotation(*x[3:])).reshape(3, 3)
    assert np.abs(R - expm(t * _skew([0.0, vz, vy]))).max() < 1e-9


@pytest.mark.parametrize("angle", [math.pi / 4, 3 * math.pi / 4])
def test_diagonal_offset_uses_kmax(angle):
    plant = NeedlePlant(PARAMS)
    d = 0.4
    vy, vz = plant.commands(0.0, d * math.cos(angle), d * math.sin(angle))
    assert math.hypot(vy, vz) == pytest.approx(PARAMS.kmax * d * PARAMS.v1, rel=1e-12)


# --------------------------------------------------------------------------- eq. (1)
@settings(max_examples=200, deadline=None)
@given(th=st.floats(-1.3, 1.3), ps=st.floats(-math.pi, math.pi), v1=st.floats(0.1, 5.0),
       vy=st.floats(-0.1, 0.1), vz=st.floats(-0.1, 0.1), p=st.tuples(*[st.floats(-100, 100)] * 3))
def test_kinematics_at_zero_roll_is_eq1_with_secant_on_psi(th, ps, v1, vy, vz, p):
    xd = kinematics((*p, 0.0, th, ps), v1, vy, vz)
    assert xd[0] == pytest.approx(v1 * math.cos(th) * math.cos(ps), abs=1e-14)
    assert xd[1] == pytest.approx(v1 * math.cos(th) * math.sin(ps), abs=1e-14)
    assert xd[2] == pytest.approx(-v1 * math.sin(th), abs=1e-14)
    assert xd[4] == pytest.approx(vz, abs=1e-15)                   # theta' = v_z
    assert xd[5] == pytest.approx(vy / math.cos(th), rel=1e-13, abs=1e-15)   # psi' = v_y sec(theta)
    assert xd[3] == pytest.approx(vy * math.tan(th), rel=1e-13, abs=1e-15)   # roll implied by w_x = 0


@settings(max_examples=200, deadline=None)
@given(ph=st.floats(-math.pi, math.pi), th=st.floats(-1.3, 1.3), ps=st.floats(-math.pi, math.pi),
       vy=st.floats(-0.1, 0.1), vz=st.floats(-0.1, 0.1))
def test_body_angular_velocity_has_no_roll_component(ph, th, ps, vy, vz):
    # Finite-difference R(t) = rotation(phi, theta, psi) along x' and read the body rate from
    # [omega]x = R^T dR/dt. Central difference, h = 1e-5 s: truncation h^2 |omega|^3 ~ 1e-13,
    # rounding ~1e-16/h ~ 1e-11.
    x = (0.0, 0.0, 0.0, ph, th, ps)
    xd = kinematics(x, 1.0, vy, vz)
    h = 1e-5
    Rp = np.array(rotation(*(a + h * b for a, b in zip(x[3:], xd[3:])))).reshape(3, 3)
    Rm = np.array(rotation(*(a - h * b for a, b in zip(x[3:], xd[3:])))).reshape(3, 3)
    R = np.array(rotation(*x[3:])).reshape(3, 3)
    W = R.T @ (Rp - Rm) / (2 * h)
    assert np.abs(W + W.T).max() < 1e-9                 # skew-symmetric
    wx, wy, wz = W[2, 1], W[0, 2], W[1, 0]
    assert abs(wx) < 1e-9                               # omega_x = 0
    assert wy == pytest.approx(vz, abs=1e-9)            # omega_y = v_z (pitch)
    assert wz == pytest.approx(vy, abs=1e-9)            # omega_z = v_y (steers to +y_N)


def test_realised_commands_and_dynamics_agree_with_plant():
    dist = Disturbance((DisturbanceTerm("y", "const", 0.002), DisturbanceTerm("z", "ramp", 1e-4)))
    plant = NeedlePlant(PARAMS, dist)
    t, dy, dz = 3.0, 0.3, -0.2
    K = PARAMS.efm.gain(math.atan2(dz, dy))
    expect = ((K + 0.002) * dy * PARAMS.v1, (K + 3e-4) * dz * PARAMS.v1)
    assert plant.commands(t, dy, dz) == pytest.approx(expect, rel=1e-13)
    assert realised_commands(t, (dy, dz), PARAMS, dist) == pytest.approx(expect, rel=1e-13)
    x = (1.0, 2.0, 3.0, 0.1, 0.2, 0.3)
    assert dynamics(t, x, (dy, dz), (PARAMS, dist)) == pytest.approx(kinematics(x, PARAMS.v1, *expect))


def test_step_is_rk4_with_disturbance_at_stage_times():
    # hand-written classic RK4 with f(t, x) = kinematics(x, v(t)), v(t) from eq. (10)
    dist = Disturbance((DisturbanceTerm("y", "sin", 0.01, omega=2.0), DisturbanceTerm("z", "ramp", 0.003)))
    plant = NeedlePlant(PARAMS, dist)
    t, h, dy, dz = 1.0, 0.2, 0.4, 0.1
    x = (0.5, -0.2, 0.1, 0.05, 0.1, -0.3)

    def f(tt, xx):
        return np.array(dynamics(tt, tuple(xx), (dy, dz), (PARAMS, dist)))

    x0 = np.array(x)
    k1 = f(t, x0)
    k2 = f(t + h / 2, x0 + h / 2 * k1)
    k3 = f(t + h / 2, x0 + h / 2 * k2)
    k4 = f(t + h, x0 + h * k3)
    expect = x0 + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.allclose(plant.step(t, x, dy, dz, h), expect, rtol=0, atol=1e-15)


# --------------------------------------------------------------------------- rotations
@settings(max_examples=300, deadline=None)
@given(ph=st.floats(-math.pi + 1e-6, math.pi - 1e-6), th=st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3),
       ps=st.floats(-math.pi + 1e-6, math.pi - 1e-6))
def test_rotation_euler_round_trip(ph, th, ps):
    R = rotation(ph, th, ps)
    M = np.array(R).reshape(3, 3)
    assert np.allclose(M.T @ M, np.eye(3), atol=1e-14)
    assert np.linalg.det(M) == pytest.approx(1.0, abs=1e-14)
    # R = Rz(psi) Ry(theta) Rx(phi)
    ref = Rotation.from_euler("ZYX", [ps, th, ph]).as_matrix()
    assert np.allclose(M, ref, atol=1e-14)
    back = euler_zyx(R)
    # d(angle) ~ eps / cos(theta) near the singularity
    tol = 1e-12 / math.cos(th)
    assert back[1] == pytest.approx(th, abs=tol)
    assert back[0] == pytest.approx(ph, abs=tol)
    assert back[2] == pytest.approx(ps, abs=tol)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_euler_of_random_rotation_reproduces_it(seed):
    M = Rotation.random(random_state=seed).as_matrix()
    R = tuple(M.reshape(-1))
    th = euler_zyx(R)[1]
    if abs(math.cos(th)) < 1e-3:
        return
    assert np.allclose(np.array(rotation(*euler_zyx(R))).reshape(3, 3), M, atol=1e-10)


# --------------------------------------------------------------------------- domain
def test_state_error_when_pitch_passes_80_deg():
    plant = NeedlePlant(PARAMS)
    x = (0.0, 0.0, 0.0, 0.0, PITCH_LIMIT - 0.002, 0.0)
    # theta' = kmin * 1 * v1 = 0.01875 rad/s: 0.2 s stays inside, 1 s crosses 80 deg
    x_in = plant.step(0.0, x, 0.0, 1.0, 0.1)
    assert x_in[4] < PITCH_LIMIT
    with pytest.raises(StateError, match="80"):
        plant.step(0.0, x, 0.0, 1.0, 1.0)
    xm = (0.0, 0.0, 0.0, 0.0, -PITCH_LIMIT + 0.002, 0.0)
    with pytest.raises(StateError):
        plant.step(0.0, xm, 0.0, -1.0, 1.0)
    assert PITCH_LIMIT == pytest.approx(math.radians(80.0))


def test_state_error_on_nan():
    plant = NeedlePlant(PARAMS)
    with pytest.raises(StateError):
        plant.step(0.0, (0.0, 0.0, 0.0, 0.0, float("nan"), 0.0), 0.1, 0.1, 0.01)


def test_needle_params_reject_kmin_above_kmax():
    with pytest.raises(ValueError, match="kmin"):
        NeedleParams(kmin=0.02, kmax=0.015)
