"""Experimental Fitting Model of curvature, eq. (16)."""

from __future__ import annotations

import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from pbn_interfaces_py.efm import ExperimentalFittingModel

kpair = st.tuples(st.floats(1e-4, 0.1), st.floats(0.0, 0.1)).map(lambda t: (t[0], t[0] + t[1]))


@settings(max_examples=300, deadline=None)
@given(k=kpair, theta=st.floats(-10.0, 10.0))
def test_gain_equals_printed_eq16(k, theta):
    efm = ExperimentalFittingModel(*k)
    a1, a2 = efm.alphas
    printed = 0.25 * a1 * (math.sqrt(2) - 2 * math.cos(4 * theta)) + a2
    assert efm.gain(theta) == pytest.approx(printed, rel=1e-12, abs=1e-15)
    assert k[0] * (1 - 1e-12) <= efm.gain(theta) <= k[1] * (1 + 1e-12)


@settings(max_examples=100, deadline=None)
@given(k=kpair)
def test_alphas_solve_the_printed_system(k):
    kmin, kmax = k
    a1, a2 = ExperimentalFittingModel(kmin, kmax).alphas
    assert 0.25 * (math.sqrt(2) - 2) * a1 + a2 == pytest.approx(kmin, rel=1e-12)
    assert 0.25 * (math.sqrt(2) + 2) * a1 + a2 == pytest.approx(kmax, rel=1e-12)
    # closed form of the 2x2 inverse: alpha1 = Kmax - Kmin, alpha2 = Kmin + (2 - sqrt2)/4 alpha1
    assert a1 == pytest.approx(kmax - kmin, abs=1e-14)
    assert a2 == pytest.approx(kmin + (2 - math.sqrt(2)) / 4 * (kmax - kmin), rel=1e-12)


def test_extremes_on_segment_planes():
    efm = ExperimentalFittingModel(0.0125, 0.015)
    for th in (0.0, math.pi / 2, math.pi, -math.pi / 2):
        assert efm.gain(th) == pytest.approx(0.0125, abs=1e-16)
    for th in (math.pi / 4, 3 * math.pi / 4, -math.pi / 4, 5 * math.pi / 4):
        assert efm.gain(th) == pytest.approx(0.015, abs=1e-16)
    assert efm.mean == pytest.approx(0.01375)


@settings(max_examples=300, deadline=None)
@given(dy=st.floats(-2.0, 2.0), dz=st.floats(-2.0, 2.0))
def test_gain_of_offset_is_gain_of_its_angle(dy, dz):
    assume(math.hypot(dy, dz) > 1e-12)
    efm = ExperimentalFittingModel(0.0125, 0.015)
    assert efm.gain_of_offset(dy, dz) == pytest.approx(efm.gain(math.atan2(dz, dy)), rel=1e-12)


def test_gain_of_zero_offset_is_kmin():
    assert ExperimentalFittingModel(0.01, 0.02).gain_of_offset(0.0, 0.0) == 0.01


@pytest.mark.parametrize("kmin, kmax", [(0.0, 0.01), (-0.01, 0.01), (0.02, 0.01)])
def test_rejects_bad_curvatures(kmin, kmax):
    with pytest.raises(ValueError):
        ExperimentalFittingModel(kmin, kmax)
