"""Segment allocator, eqs. (8)-(9): box and rate limits, exact solutions, backend agreement."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from scipy.optimize import lsq_linear

from pbn_allocator import AllocationProblem, AllocatorConfig, SegmentAllocator
from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.needle import SEGMENT_ANGLES, B, project

CFG = AllocatorConfig(backend="qpsolvers")
QP = SegmentAllocator(CFG)
CF = SegmentAllocator(AllocatorConfig(backend="closed_form"))
BACKENDS = {"qpsolvers": QP, "closed_form": CF}

s_prev_st = st.tuples(*[st.floats(0.0, 35.0)] * 4)
dt_st = st.floats(1e-4, 0.1, exclude_min=True, exclude_max=True)
d_st = st.tuples(st.floats(-60.0, 60.0), st.floats(-60.0, 60.0))
unit4 = st.tuples(*[st.floats(-1.0, 1.0)] * 4)
HYP = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def box_by_hand(cfg: AllocatorConfig, s_prev, dt):
    r = cfg.rate_max * dt
    lo = np.array([max(cfg.b_lower, s - r) for s in s_prev])
    hi = np.array([min(cfg.b_upper, s + r) for s in s_prev])
    return lo, hi


def reachable_target(s_prev, dt, u, cfg=CFG):
    lo, hi = box_by_hand(cfg, s_prev, dt)
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    return mid + np.asarray(u) * half      # anywhere in the box, the boundary included


def check_limits(sol, s_prev, dt, cfg=CFG):
    S = np.array(sol.S)
    assert np.all(S >= cfg.b_lower) and np.all(S <= cfg.b_upper)
    assert np.all(np.abs(S - np.array(s_prev)) <= cfg.rate_max * dt + 1e-9)
    # d_achieved is B S (eq. 9)
    assert np.allclose(sol.d_achieved, B @ S, rtol=0, atol=1e-12)


def test_b_matrix_is_eq9():
    assert SEGMENT_ANGLES == pytest.approx([math.pi / 4, 3 * math.pi / 4, 5 * math.pi / 4, 7 * math.pi / 4])
    r = 1 / math.sqrt(2)
    assert np.allclose(B, [[r, -r, -r, r], [r, r, -r, -r]], atol=1e-15)
    assert project((35.0, 0, 0, 0), 35.0) == pytest.approx((r, r))


def test_box_combines_offset_and_rate_limits():
    lo, hi = QP.box((0.0, 10.0, 34.95, 35.0), 0.05)          # r = 0.1 mm
    assert lo == pytest.approx([0.0, 9.9, 34.85, 34.9])
    assert hi == pytest.approx([0.1, 10.1, 35.0, 35.0])


@HYP
@given(backend=st.sampled_from(sorted(BACKENDS)), d=d_st, s_prev=s_prev_st, dt=dt_st)
def test_solution_respects_box_and_rate(backend, d, s_prev, dt):
    sol = BACKENDS[backend].solve(AllocationProblem(d, s_prev, dt))
    check_limits(sol, s_prev, dt)


@HYP
@given(backend=st.sampled_from(sorted(BACKENDS)), s_prev=s_prev_st, dt=dt_st, u=unit4)
# found by hypothesis: segments on (or within 1e-6 mm of) the lower bound b_lower = 0
@example(backend="qpsolvers", s_prev=(34.0, 6.103515625e-05, 6.29438754795823, 6.103515625e-05), dt=1e-4,
         u=(0.0, 0.0, 0.0, 6.103515625e-05))
@example(backend="qpsolvers", s_prev=(7.581432200244428, 0.0, 4.9150607909104185, 0.0), dt=0.01011513113679802,
         u=(-1.0, 0.0, 0.6788185010812415, 0.0001))
@example(backend="qpsolvers", s_prev=(0.0, 0.0, 0.0, 0.0), dt=0.0625, u=(0.0, 0.0, 0.0, 1.192092896e-07))
def test_feasible_requests_reproduced_exactly(backend, s_prev, dt, u):
    target = reachable_target(s_prev, dt, u)
    d = tuple(float(v) for v in B @ target)
    sol = BACKENDS[backend].solve(AllocationProblem(d, s_prev, dt))
    check_limits(sol, s_prev, dt)
    assert sol.feasible and not sol.limited
    assert sol.d_achieved == pytest.approx(d, abs=1e-7)


@HYP
@given(s_prev=s_prev_st, dt=dt_st, u=unit4, weights=st.tuples(*[st.floats(0.1, 10.0)] * 4))
def test_backends_agree_on_feasible_problems(s_prev, dt, u, weights):
    qp = SegmentAllocator(AllocatorConfig(weights=weights))
    cf = SegmentAllocator(AllocatorConfig(weights=weights, backend="closed_form"))
    d = tuple(float(v) for v in B @ reachable_target(s_prev, dt, u))
    pb = AllocationProblem(d, s_prev, dt)
    a, b = qp.solve(pb), cf.solve(pb)
    assert b.feasible                       # (the qpsolvers flag: see the tests above and below)
    assert np.allclose(a.S, b.S, rtol=0, atol=1e-6)


@HYP
@given(d=d_st, s_prev=s_prev_st, dt=dt_st)
def test_backends_agree_on_any_problem(d, s_prev, dt):
    pb = AllocationProblem(d, s_prev, dt)
    a, b = QP.solve(pb), CF.solve(pb)
    assert np.allclose(a.S, b.S, rtol=0, atol=1e-6)


@HYP
@given(backend=st.sampled_from(sorted(BACKENDS)), d=d_st, s_prev=s_prev_st, dt=dt_st)
def test_infeasible_requests_get_the_closest_achievable(backend, d, s_prev, dt):
    lo, hi = box_by_hand(CFG, s_prev, dt)
    ref = lsq_linear(B, np.array(d), bounds=(lo, hi), tol=1e-13, method="bvls")
    best = float(np.linalg.norm(B @ ref.x - d))
    sol = BACKENDS[backend].solve(AllocationProblem(d, s_prev, dt))
    check_limits(sol, s_prev, dt)
    got = float(np.linalg.norm(np.array(sol.d_achieved) - d))
    assert got <= best + 1e-7
    # B maps the box onto a (rotated) rectangle: the closest achievable d is unique
    assert np.allclose(sol.d_achieved, B @ ref.x, rtol=0, atol=1e-6)
    if best > 1e-6:
        assert not sol.feasible and sol.limited
    if sol.feasible:
        assert got <= 1e-9


@pytest.mark.parametrize("backend", sorted(BACKENDS))
@pytest.mark.parametrize("d", [(1e-6, 0.0), (0.0, -2e-7), (1e-5, 1e-5), (1e-3, 0.0)])
def test_small_request_from_rest_is_realised(backend, d):
    # From S = 0 with dt = 1 ms (rate step 2 um) a request of |d| <= 1e-3 mm is reachable:
    # a = (d_y + d_z)/sqrt2, b = (d_z - d_y)/sqrt2, S1 = max(a, 0), S3 = max(-a, 0), etc.
    sol = BACKENDS[backend].solve(AllocationProblem(d, (0.0, 0.0, 0.0, 0.0), 1e-3))
    a, b = (d[0] + d[1]) / math.sqrt(2), (d[1] - d[0]) / math.sqrt(2)
    assert sol.feasible
    assert sol.d_achieved == pytest.approx(d, abs=1e-12)
    assert sol.S == pytest.approx((max(a, 0), max(b, 0), max(-a, 0), max(-b, 0)), abs=1e-12)


@pytest.mark.parametrize("backend", sorted(BACKENDS))
@pytest.mark.parametrize("s_prev, dt, u", [
    # found by hypothesis: a 0.25 mm move with segments 3 at ~1e-7 mm above b_lower = 0
    ((0.0, 1.0, 1.192092896e-07, 10.0), 0.08207632287550909, (0.0, -0.8814884398305094, 1.192092896e-07, 0.627301389208197)),
    ((0.9999999999999999, 0.0, 0.0, 1.192092896e-07), 0.09525193824937259, (0.0, 0.0, 1.0, 1.192092896e-07)),
])
def test_reachable_move_near_lower_bound_is_feasible(backend, s_prev, dt, u):
    # S_target is inside the box by construction, so B S = d is feasible and the allocator
    # must not report `limited` (which freezes the LLC's adaptation, anti_windup).
    d = tuple(float(v) for v in B @ reachable_target(s_prev, dt, u))
    sol = BACKENDS[backend].solve(AllocationProblem(d, s_prev, dt))
    check_limits(sol, s_prev, dt)
    assert sol.d_achieved == pytest.approx(d, abs=1e-9)
    assert sol.feasible


def test_far_request_is_infeasible_and_moves_at_full_rate():
    s_prev, dt = (10.0, 10.0, 10.0, 10.0), 0.01
    for backend in BACKENDS.values():
        sol = backend.solve(AllocationProblem((30.0, 0.0), s_prev, dt))
        assert not sol.feasible
        # d_y > 0 on the pair a = S1 - S3 = d_y/sqrt2 and b = S2 - S4 = -d_y/sqrt2:
        # S1, S4 up and S2, S3 down by the full rate step 0.02 mm
        assert sol.S == pytest.approx((10.02, 9.98, 9.98, 10.02), abs=1e-7)
        assert sol.d_achieved == pytest.approx((4 * 0.02 / math.sqrt(2), 0.0), abs=1e-7)


def _pair_objective_grid_ok(S, lo, hi, w):
    """Brute force along the null space of B (n1 = e1 + e3, n2 = e2 + e4): no feasible shift
    lowers S^T Q S."""
    S = np.asarray(S)
    f0 = float(np.sum(w * S ** 2))
    for i, j in ((0, 2), (1, 3)):
        t_lo = max(lo[i] - S[i], lo[j] - S[j])
        t_hi = min(hi[i] - S[i], hi[j] - S[j])
        for t in np.linspace(t_lo, t_hi, 401):
            Sn = S.copy()
            Sn[i] += t
            Sn[j] += t
            if float(np.sum(w * Sn ** 2)) < f0 - 1e-9:
                return False
    return True


@settings(max_examples=200, deadline=None)
@given(backend=st.sampled_from(sorted(BACKENDS)), d=d_st, s_prev=s_prev_st, dt=st.floats(0.01, 0.1),
       u=unit4, feasible=st.booleans())
def test_minimum_offset_energy(backend, d, s_prev, dt, u, feasible):
    if feasible:
        d = tuple(float(v) for v in B @ reachable_target(s_prev, dt, u))
    sol = BACKENDS[backend].solve(AllocationProblem(d, s_prev, dt))
    lo, hi = box_by_hand(CFG, s_prev, dt)
    assert _pair_objective_grid_ok(sol.S, lo, hi, np.ones(4))


def test_request_within_reach_by_hand():
    # Rate limit large enough that only B S = d and the box matter. With Q = I the pair
    # S1 - S3 = a (a = (d_y + d_z)/sqrt2) costs S1^2 + S3^2, minimal on S >= 0 at S1 = a, S3 = 0
    # for a > 0; likewise S2 - S4 = b = (d_z - d_y)/sqrt2.
    for backend in ("qpsolvers", "closed_form"):
        al = SegmentAllocator(AllocatorConfig(rate_max=100.0, backend=backend))
        d = (3.0, 5.0)
        sol = al.solve(AllocationProblem(d, (0.0, 0.0, 0.0, 0.0), 1.0))
        a, b = (d[0] + d[1]) / math.sqrt(2), (d[1] - d[0]) / math.sqrt(2)
        assert sol.feasible
        assert sol.S == pytest.approx((a, b, 0.0, 0.0), abs=1e-7)
        assert sol.d_achieved == pytest.approx(d, abs=1e-9)


def test_unknown_solver_raises_config_error_listing_available():
    import qpsolvers
    with pytest.raises(ConfigError) as exc:
        SegmentAllocator(AllocatorConfig(backend="qpsolvers", solver="no_such_solver"))
    msg = str(exc.value)
    assert "allocator.solver" in msg and "no_such_solver" in msg
    for name in qpsolvers.available_solvers:
        assert name in msg


def test_config_rejects_inverted_bounds():
    with pytest.raises(ValueError, match="b_upper"):
        AllocatorConfig(b_lower=10.0, b_upper=5.0)


# --------------------------------------------------------------- neutral offset (allocator.neutral)
NEUTRAL = AllocatorConfig(neutral=17.5)
QP_N = SegmentAllocator(NEUTRAL)
CF_N = SegmentAllocator(AllocatorConfig(neutral=17.5, backend="closed_form"))


@HYP
@given(d=d_st, s_prev=s_prev_st, dt=dt_st)
def test_neutral_backends_agree_and_respect_limits(d, s_prev, dt):
    a = QP_N.solve(AllocationProblem(d, s_prev, dt))
    b = CF_N.solve(AllocationProblem(d, s_prev, dt))
    check_limits(a, s_prev, dt, NEUTRAL)
    check_limits(b, s_prev, dt, NEUTRAL)
    assert a.feasible == b.feasible
    assert np.allclose(a.S, b.S, atol=1e-6)


def test_neutral_minimises_distance_to_the_neutral():
    # with an unconstrained rate the minimiser of |S - n|^2 subject to S1 - S3 = a, S2 - S4 = b
    # is S1 = n + a/2, S3 = n - a/2, S2 = n + b/2, S4 = n - b/2 (closed form)
    d = (3.0, -1.0)
    a, b = (d[0] + d[1]) / math.sqrt(2), (d[1] - d[0]) / math.sqrt(2)
    for alloc in (QP_N, CF_N):
        sol = alloc.solve(AllocationProblem(d, (17.5,) * 4, 100.0))
        assert sol.feasible
        assert sol.S == pytest.approx((17.5 + a / 2, 17.5 + b / 2, 17.5 - a / 2, 17.5 - b / 2), abs=1e-9)


def test_neutral_doubles_the_projected_offset_rate():
    # from level segments, both members of each pair can move: |d_dot| reaches 2 sqrt(2) rate_max
    # per rotated axis instead of sqrt(2) rate_max when the pair sits at b_lower
    dt, far = 1e-3, (0.0, 50.0)
    at_zero = CF.solve(AllocationProblem(far, (0.0,) * 4, dt))
    at_mid = CF_N.solve(AllocationProblem(far, (17.5,) * 4, dt))
    r0 = np.linalg.norm(at_zero.d_achieved) / dt
    r1 = np.linalg.norm(np.array(at_mid.d_achieved) - 0.0) / dt
    assert r1 == pytest.approx(2 * r0, rel=1e-9)


def test_neutral_outside_bounds_is_a_config_error():
    from pbn_interfaces_py.errors import ConfigError
    from pbn_interfaces_py.schema import build

    with pytest.raises(ConfigError, match="neutral"):
        build(AllocatorConfig, {"neutral": 40.0}, "allocator")


@pytest.mark.parametrize("backend", ["closed_form", "qpsolvers"])
def test_no_output_ever_leaves_the_bounds_for_100k_random_requests(backend):
    """The actuator's guarantee (faults issue): 10^5 random requests, feasible and wildly not
    (including huge and tiny magnitudes), from random previous offsets inside the box, with random
    control periods and neutrals: every output is finite, within [b_lower, b_upper] and within
    rate_max * dt of the previous offsets; infeasible ones are flagged `limited`."""
    rng = np.random.default_rng(7)
    n = 100_000
    allocs = {nu: SegmentAllocator(AllocatorConfig(backend=backend, neutral=nu)) for nu in (0.0, 17.5, 35.0)}
    ac = allocs[0.0].config
    scale = 10.0 ** rng.uniform(-6, 4, n)  # mm: from sub-micron to 10 m requests
    d = rng.normal(size=(n, 2)) * scale[:, None]
    s_prev = rng.uniform(ac.b_lower, ac.b_upper, size=(n, 4))
    dt = 10.0 ** rng.uniform(-4, -0.5, n)
    nus = rng.choice([0.0, 17.5, 35.0], n)
    worst_box = worst_rate = 0.0
    limited = 0
    for i in range(n):
        sol = allocs[nus[i]].solve(AllocationProblem((float(d[i, 0]), float(d[i, 1])), tuple(s_prev[i]), float(dt[i])))
        S = np.asarray(sol.S)
        assert np.all(np.isfinite(S)), (d[i], s_prev[i], dt[i])
        worst_box = max(worst_box, float(np.max(ac.b_lower - S)), float(np.max(S - ac.b_upper)))
        worst_rate = max(worst_rate, float(np.max(np.abs(S - s_prev[i]) / dt[i] - ac.rate_max)))
        limited += sol.limited
    assert worst_box <= 1e-9 and worst_rate <= 1e-6 * ac.rate_max
    assert 0.2 * n < limited < n  # both kinds occurred, and the infeasible ones were flagged
