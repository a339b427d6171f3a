"""The needle contract: segment planes and the projection B of eq. (9), NeedleParams validation.
(B's entries and one projection are checked in tests/pbn_allocator/test_allocator.py.)"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pbn_interfaces_py.efm import ExperimentalFittingModel
from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.needle import B, JOINT_NAMES, N_SEGMENTS, SEGMENT_ANGLES, NeedleParams, project
from pbn_interfaces_py.schema import build

offsets = st.lists(st.floats(-50.0, 50.0), min_size=4, max_size=4)


def test_four_segments_named_for_ros2_control():
    assert N_SEGMENTS == 4 == len(SEGMENT_ANGLES) and B.shape == (2, 4)
    assert JOINT_NAMES == ("segment_1", "segment_2", "segment_3", "segment_4")


def test_rows_of_b_are_orthogonal_with_norm_sqrt2():
    """B B^T = 2 I: the minimum-norm S of a projected offset d is B^T d / 2."""
    assert np.allclose(B @ B.T, 2.0 * np.eye(2), atol=1e-15)
    d = np.array([3.0, -4.0])
    assert np.allclose(B @ (B.T @ d / 2.0), d, atol=1e-14)


@settings(max_examples=300, deadline=None)
@given(S=offsets, offset_ref=st.floats(1e-3, 1000.0))
def test_project_is_b_times_s_over_offset_ref(S, offset_ref):
    tol = 1e-14 * (1.0 + sum(map(abs, S))) / offset_ref  # cancellation in the 4-term sums
    assert project(S, offset_ref) == pytest.approx(tuple(B @ np.array(S) / offset_ref), rel=1e-12, abs=tol)


@settings(max_examples=100, deadline=None)
@given(s=st.floats(-50.0, 50.0), S=offsets)
def test_equal_offsets_do_not_steer_and_opposite_segments_cancel(s, S):
    assert project((s, s, s, s), 35.0) == pytest.approx((0.0, 0.0), abs=1e-12)
    # a common offset added to every segment changes nothing
    assert project([x + s for x in S], 35.0) == pytest.approx(project(S, 35.0), abs=1e-12)


@pytest.mark.parametrize("i", range(4))
def test_one_forward_segment_steers_on_its_plane(i):
    S = [0.0] * 4
    S[i] = 35.0
    dy, dz = project(S, 35.0)
    assert math.hypot(dy, dz) == pytest.approx(1.0)
    assert math.atan2(dz, dy) % (2 * math.pi) == pytest.approx(SEGMENT_ANGLES[i])


def test_defaults_and_the_efm_they_give():
    p = NeedleParams()
    assert (p.v1, p.kmin, p.kmax, p.offset_ref) == (1.0, 0.0125, 0.015, 35.0)
    assert p.efm == ExperimentalFittingModel(0.0125, 0.015) and p.efm is p.efm  # computed once
    assert NeedleParams(kmin=0.01, kmax=0.01).efm.gain(0.3) == pytest.approx(0.01)  # kmin = kmax is allowed
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.v1 = 2.0


@pytest.mark.parametrize("key, value, allowed", [
    ("v1", 0.0, "0 < value <= 20 mm/s"),
    ("v1", 20.5, "0 < value <= 20 mm/s"),
    ("kmax", 0.0, "0 < value <= 0.1 1/mm"),
    ("offset_ref", 0.0, "0 < value <= 1000 mm"),
    ("offset_ref", 1001.0, "0 < value <= 1000 mm"),
])
def test_out_of_range_parameters_name_the_key(key, value, allowed):
    with pytest.raises(ConfigError) as e:
        build(NeedleParams, {key: value}, "needle")
    assert (e.value.key, e.value.allowed) == (f"needle.{key}", allowed)


def test_kmin_above_kmax_is_refused_even_without_schema():
    with pytest.raises(ValueError, match=r"needle.kmin \(0.02\) must be <= needle.kmax \(0.015\)"):
        NeedleParams(kmin=0.02)
    assert build(NeedleParams, {"v1": 20, "kmin": 0.1, "kmax": 0.1, "offset_ref": 1000}, "needle").v1 == 20.0
