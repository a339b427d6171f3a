"""Unit conversions at the ROS boundary: mm <-> m, 1/mm -> 1/m."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pbn_interfaces_py.units import MM_PER_M, m_to_mm, mm_to_m, per_mm_to_per_m


def test_known_values():
    assert MM_PER_M == 1000.0
    assert mm_to_m(35.0) == pytest.approx(0.035) and m_to_mm(0.002) == pytest.approx(2.0)
    assert per_mm_to_per_m(0.015) == pytest.approx(15.0)  # Kmax: 0.015 1/mm = 15 1/m
    assert mm_to_m(0.0) == m_to_mm(0.0) == 0.0


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-1e6, 1e6))
def test_round_trips_and_curvature_is_inverse_length(x):
    assert m_to_mm(mm_to_m(x)) == pytest.approx(x, rel=1e-15, abs=1e-300)
    assert mm_to_m(m_to_mm(x)) == pytest.approx(x, rel=1e-15, abs=1e-300)
    # a curvature times a length is dimensionless in either unit system
    assert per_mm_to_per_m(x) * mm_to_m(2.0) == pytest.approx(x * 2.0, rel=1e-12, abs=1e-300)
