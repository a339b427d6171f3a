"""Unmodelled disturbances f(omega) of Sec. III-B."""

from __future__ import annotations

import math

import pytest

from pbn_sim import Disturbance, DisturbanceTerm


def test_term_values_by_hand():
    t = 2.5
    assert DisturbanceTerm("y", "sin", 0.01, 0.5, 0.2).value(t) == pytest.approx(0.01 * math.sin(1.25 + 0.2))
    assert DisturbanceTerm("z", "cos", -0.003, 2.0, -1.0).value(t) == pytest.approx(-0.003 * math.cos(4.0))
    assert DisturbanceTerm("y", "const", -0.001).value(t) == -0.001
    assert DisturbanceTerm("z", "ramp", 2.6e-5).value(t) == pytest.approx(6.5e-5)


def test_t_start_respected_with_absolute_time():
    term = DisturbanceTerm("y", "sin", 0.003, 0.1, -0.7, t_start=20.0)
    assert term.value(19.999) == 0.0
    # after t_start the argument uses absolute time t, not t - t_start
    assert term.value(25.0) == pytest.approx(0.003 * math.sin(2.5 - 0.7))
    ramp = DisturbanceTerm("z", "ramp", 1e-4, t_start=10.0)
    assert ramp.value(5.0) == 0.0 and ramp.value(10.0) == pytest.approx(1e-3)
    d = Disturbance((term, ramp))
    assert d(5.0) == (0.0, 0.0)
    assert d(30.0) == pytest.approx((0.003 * math.sin(3.0 - 0.7), 3e-3))


def test_sum_by_channel_and_scale():
    terms = (DisturbanceTerm("y", "sin", 0.01, 0.031), DisturbanceTerm("y", "const", -0.001),
             DisturbanceTerm("z", "cos", 0.001, 0.019), DisturbanceTerm("z", "const", -0.003))
    t = 7.0
    fy = 0.01 * math.sin(0.031 * t) - 0.001
    fz = 0.001 * math.cos(0.019 * t) - 0.003
    assert Disturbance(terms)(t) == pytest.approx((fy, fz), rel=1e-14)
    assert Disturbance(terms, scale=2.5)(t) == pytest.approx((2.5 * fy, 2.5 * fz), rel=1e-14)
    assert Disturbance(terms, scale=0.0)(t) == (0.0, 0.0)
    # __call__ agrees with the per-term value()
    for tt in (0.0, 1.0, 33.3):
        fy = sum(tm.value(tt) for tm in terms if tm.channel == "y")
        fz = sum(tm.value(tt) for tm in terms if tm.channel == "z")
        assert Disturbance(terms)(tt) == pytest.approx((fy, fz), rel=1e-14, abs=1e-18)


def test_empty_disturbance_is_zero():
    assert Disturbance()(12.0) == (0.0, 0.0)
