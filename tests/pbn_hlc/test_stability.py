"""Stability condition eq. (6) and the region it certifies."""

from __future__ import annotations

import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from pbn_hlc import check_stability
from pbn_hlc.stability import C_UPPER, lhs


def lhs_by_hand(c, c1, c2, d):
    r = math.sqrt(c * c1)
    return math.sqrt(c * c2) + math.asin(r / (r + d))


def test_c_upper_is_one_over_sqrt2():
    assert C_UPPER == pytest.approx(1 / math.sqrt(2), rel=1e-15)


@settings(max_examples=200, deadline=None)
@given(c=st.floats(1e-6, 0.7), c1=st.floats(0.01, 10), c2=st.floats(0.01, 10), d=st.floats(0.1, 500))
def test_lhs_is_eq6_and_increasing(c, c1, c2, d):
    assert lhs(c, c1, c2, d) == pytest.approx(lhs_by_hand(c, c1, c2, d), rel=1e-14)
    assert lhs(c * 1.001, c1, c2, d) > lhs(c, c1, c2, d)


def test_paper_gains_satisfied_up_to_c_upper():
    # c1 = 1.1, c2 = 1.24, d = 150: lhs(1/sqrt2) = sqrt(0.707 * 1.24) + asin(...) ~ 0.94 < pi/2 - 0.1
    rep = check_stability(1.1, 1.24, 150.0, 150.0, 0.1)
    assert lhs_by_hand(C_UPPER, 1.1, 1.24, 150.0) < math.pi / 2 - 0.1
    assert rep.c_max == C_UPPER
    assert rep.lhs_at_c_max == pytest.approx(lhs_by_hand(C_UPPER, 1.1, 1.24, 150.0), rel=1e-14)
    assert rep.bound == pytest.approx(math.pi / 2 - 0.1)
    assert rep.d == 150.0


@settings(max_examples=200, deadline=None)
@given(c1=st.floats(0.01, 50), c2=st.floats(0.01, 50), d1=st.floats(0.1, 500), d2=st.floats(0.1, 500),
       eps=st.floats(0.01, 1.5))
def test_c_max_is_the_largest_admissible_c(c1, c2, d1, d2, eps):
    rep = check_stability(c1, c2, d1, d2, eps)
    d = min(d1, d2)
    bound = math.pi / 2 - eps
    assert rep.d == d
    assert 0 < rep.c_max <= C_UPPER
    if lhs_by_hand(C_UPPER, c1, c2, d) <= bound:
        assert rep.c_max == C_UPPER
    else:
        # the root of lhs(c) = pi/2 - eps: on the boundary, and just above it eq. (6) fails
        assert lhs_by_hand(rep.c_max, c1, c2, d) == pytest.approx(bound, abs=1e-9)
        assert lhs_by_hand(rep.c_max * (1 + 1e-6), c1, c2, d) > bound
        assert lhs_by_hand(rep.c_max * (1 - 1e-6), c1, c2, d) < bound
    assert rep.lhs_at_c_max == pytest.approx(lhs_by_hand(rep.c_max, c1, c2, d), rel=1e-12)


def test_root_case_by_hand():
    # c2 = 5: sqrt(c2/sqrt2) = 1.88 > pi/2 - 0.1, so the root is interior
    rep = check_stability(1.1, 5.0, 150.0, 150.0, 0.1)
    assert rep.c_max < C_UPPER
    assert lhs_by_hand(rep.c_max, 1.1, 5.0, 150.0) == pytest.approx(math.pi / 2 - 0.1, abs=1e-10)
    # lower bound ignoring the asin term: c_max <= (pi/2 - eps)^2 / c2
    assert rep.c_max <= (math.pi / 2 - 0.1) ** 2 / 5.0


@settings(max_examples=100, deadline=None)
@given(c1=st.floats(0.1, 20), c2=st.floats(3.0, 20), da=st.floats(0.1, 500), db=st.floats(0.1, 500))
def test_c_max_monotonic_in_d(c1, c2, da, db):
    assume(abs(da - db) > 1e-6)
    lo, hi = sorted((da, db))
    a = check_stability(c1, c2, lo, lo, 0.1).c_max
    b = check_stability(c1, c2, hi, hi, 0.1).c_max
    assert b >= a * (1 - 1e-12)            # larger d: smaller asin term, more room
    # the smaller of d1, d2 binds
    assert check_stability(c1, c2, lo, hi, 0.1).c_max == pytest.approx(a, rel=1e-12)
    assert check_stability(c1, c2, hi, lo, 0.1).c_max == pytest.approx(a, rel=1e-12)


def test_c_max_strictly_increases_with_d_in_root_case():
    cs = [check_stability(1.1, 5.0, d, d, 0.1).c_max for d in (1.0, 5.0, 20.0, 100.0, 1000.0)]
    assert all(b > a for a, b in zip(cs, cs[1:]))


def test_v0_as_documented():
    c1, c2 = 1.1, 1.24
    r0, ea = (-2.2, 1.1, 1.3), (0.01, -0.03)
    rep = check_stability(c1, c2, 150, 150, 0.1, r0=r0, angle_err0=ea)
    v0 = (2.2 ** 2 + 1.1 ** 2 + 1.3 ** 2) / c1 + (0.01 ** 2 + 0.03 ** 2) / c2
    assert rep.v0 == pytest.approx(v0, rel=1e-14)
    assert rep.certifies_start is (v0 <= rep.c_max)
    assert rep.certifies_start is False and "OUTSIDE" in rep.text()
    small = check_stability(c1, c2, 150, 150, 0.1, r0=(0.1, 0.2, 0.0))
    assert small.v0 == pytest.approx((0.01 + 0.04) / c1, rel=1e-14)   # angles default to 0
    assert small.certifies_start is True and "is inside" in small.text()
    assert check_stability(c1, c2, 150, 150, 0.1).v0 is None
    assert check_stability(c1, c2, 150, 150, 0.1).certifies_start is None
