"""Rotations as tuples: rotation <-> quaternion <-> ZYX Euler angles, against scipy's Rotation.
(rotation(phi, theta, psi) itself and its Euler round trip are checked in tests/pbn_sim/test_plant.py.)"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pbn_interfaces_py.rotations import euler_zyx, quaternion_to_rotation, rotation, rotation_to_quaternion

seeds = st.integers(0, 2**31 - 1)
HYP = settings(max_examples=300, deadline=None)


def _R(rot: Rotation) -> tuple[float, ...]:
    return tuple(rot.as_matrix().reshape(-1))


def _same_quaternion(q, ref) -> bool:
    """q and -q are the same rotation."""
    q, ref = np.asarray(q), np.asarray(ref)
    return bool(np.allclose(q, ref, atol=1e-12) or np.allclose(q, -ref, atol=1e-12))


@HYP
@given(seed=seeds)
def test_rotation_to_quaternion_is_scipys_unit_quaternion(seed):
    rot = Rotation.random(random_state=seed)
    q = rotation_to_quaternion(_R(rot))
    assert math.fsum(c * c for c in q) == pytest.approx(1.0, abs=1e-14)
    assert _same_quaternion(q, rot.as_quat())  # scipy's order is (x, y, z, w) too


# Shepperd's four branches: trace > 0, then the largest diagonal entry of m00, m11, m22
@pytest.mark.parametrize("rotvec", [(0.1, -0.2, 0.3), (math.pi, 0, 0), (0, math.pi, 0), (0, 0, math.pi),
                                    (3.0, 0.2, -0.1), (0.1, -3.0, 0.2), (-0.2, 0.1, 3.0),
                                    (math.pi / math.sqrt(3),) * 3])
def test_every_branch_of_shepperds_method(rotvec):
    rot = Rotation.from_rotvec(rotvec)
    q = rotation_to_quaternion(_R(rot))
    assert _same_quaternion(q, rot.as_quat()), (q, rot.as_quat())
    assert np.allclose(quaternion_to_rotation(*q), _R(rot), atol=1e-14)


@HYP
@given(q=st.tuples(*[st.floats(-10.0, 10.0)] * 4).filter(lambda q: math.fsum(c * c for c in q) > 1e-6))
def test_quaternion_to_rotation_normalises_and_is_scipys(q):
    R = quaternion_to_rotation(*q)
    M = np.array(R).reshape(3, 3)
    assert np.allclose(M, Rotation.from_quat(q).as_matrix(), atol=1e-12)  # scipy normalises too
    assert np.allclose(M.T @ M, np.eye(3), atol=1e-12) and np.linalg.det(M) == pytest.approx(1.0, abs=1e-12)
    assert _same_quaternion(rotation_to_quaternion(R), np.array(q) / math.sqrt(math.fsum(c * c for c in q)))


@HYP
@given(ph=st.floats(-math.pi + 1e-6, math.pi - 1e-6), th=st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3),
       ps=st.floats(-math.pi + 1e-6, math.pi - 1e-6))
def test_euler_through_quaternions_and_back(ph, th, ps):
    """euler -> rotation -> quaternion (= scipy's of the same angles) -> rotation -> euler."""
    q = rotation_to_quaternion(rotation(ph, th, ps))
    assert _same_quaternion(q, Rotation.from_euler("ZYX", [ps, th, ph]).as_quat())
    back = euler_zyx(quaternion_to_rotation(*q))
    tol = 1e-12 / math.cos(th)  # the angles are ill-conditioned near theta = +-90 deg
    assert back == pytest.approx((ph, th, ps), abs=tol)


@HYP
@given(seed=seeds)
def test_euler_zyx_is_scipys_zyx_reversed(seed):
    rot = Rotation.random(random_state=seed)
    ps, th, ph = rot.as_euler("ZYX")
    if abs(math.cos(th)) < 1e-3:
        return
    assert euler_zyx(_R(rot)) == pytest.approx((ph, th, ps), abs=1e-9)


def test_euler_zyx_tolerates_rounding_past_90_degrees():
    R = list(rotation(0.0, -math.pi / 2, 0.0))
    R[6] = 1.0 + 1e-15  # -sin(theta) rounded past 1
    assert euler_zyx(R)[1] == -math.pi / 2
    R[6] = -1.0 - 1e-15
    assert euler_zyx(R)[1] == math.pi / 2


def test_identity():
    I = rotation(0.0, 0.0, 0.0)
    assert I == (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    assert rotation_to_quaternion(I) == (0.0, 0.0, 0.0, 1.0)
    assert quaternion_to_rotation(0.0, 0.0, 0.0, 2.0) == I and euler_zyx(I) == (0.0, 0.0, 0.0)
