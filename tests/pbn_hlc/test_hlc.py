"""High-level path-following controller, eqs. (3)-(5), in the parallel transport frame.

The expected values are computed in the tests from the formulas of the hlc.py docstring; the
error model itself is checked against finite differences of the true kinematics.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pbn_sim.plant import rk4_commands as _step_ideal
from pbn_hlc import HLCConfig, PathFollowingHLC, ReferencePath, TipPose, from_curvatures, paper_path
from pbn_hlc.hlc import _errors
from pbn_interfaces_py.rotations import euler_zyx, rotation
from pbn_sim import kinematics

V1, KMAX = 1.0, 0.015
A1, W1, A2, W2 = 0.012, 0.01 * math.pi, 0.011, 0.02 * math.pi
K_PRIME_MAX = A1 * W1 + A2 * W2  # bound on |d(k1, k2)/ds| of the paper path, 1/mm^2
K_MAX = math.hypot(A1, A2)
K_SECOND_MAX = A1 * W1 ** 2 + A2 * W2 ** 2
# |d^3 R_P / ds^3| <= |k''| + 3 K |k'| + K^3 (columns of the frame), 1/mm^3
R_THIRD_MAX = K_SECOND_MAX + 3 * K_MAX * K_PRIME_MAX + K_MAX ** 3


def fd_frame_rate_error(ds: float) -> float:
    """Bound on the central-difference error of dR_P/ds at a table node (see below), 1/mm."""
    return ds ** 2 / 6 * R_THIRD_MAX


@functools.lru_cache(maxsize=None)
def _paper(ds: float = 0.1) -> ReferencePath:
    return paper_path(ds=ds)


def pose_from_errors(path: ReferencePath, s: float, err) -> TipPose:
    """Tip pose whose errors w.r.t. {P}(s) are err = (x_e, y_e, z_e, phi_e, theta_e, psi_e)."""
    fr = path.frame(s)
    p = fr.p + fr.R @ np.asarray(err[:3], float)
    R = fr.R @ np.array(rotation(*err[3:])).reshape(3, 3)
    return TipPose(tuple(float(v) for v in p), tuple(float(v) for v in R.reshape(-1)))


def state_of(pose: TipPose) -> tuple[float, ...]:
    return (*pose.p, *euler_zyx(pose.R))


def pose_of(x) -> TipPose:
    return TipPose(tuple(x[:3]), rotation(*x[3:]))


def lyapunov(lg: dict, c: HLCConfig) -> float:
    rho_t = math.asin(lg["ze"] / (abs(lg["ze"]) + c.d1))
    rho_p = -math.asin(lg["ye"] / (abs(lg["ye"]) + c.d2))
    return ((lg["xe"] ** 2 + lg["ye"] ** 2 + lg["ze"] ** 2) / c.c1
            + ((lg["theta_e"] - rho_t) ** 2 + (lg["psi_e"] - rho_p) ** 2) / c.c2)


def hand_commands(c: HLCConfig, path: ReferencePath, s: float, err, v1: float = V1):
    """Everything of eqs. (3)-(5) at phi_e = 0, written out from the hlc.py docstring.

    The approach-angle rates use central differences of rho(z) in place of the analytic
    derivative, so that they are independent of the code's expression.
    """
    xe, ye, ze, _, th, ps = err
    fr = path.frame(s)
    k1, k2 = fr.k1, fr.k2
    sdot = c.ka * xe + v1 * math.cos(th) * math.cos(ps)                      # eq. (4)
    rho_t_f = lambda z: math.asin(z / (abs(z) + c.d1))                       # noqa: E731, eq. (3)
    rho_p_f = lambda y: -math.asin(y / (abs(y) + c.d2))                      # noqa: E731 (sign-corrected)
    rho_t, rho_p = rho_t_f(ze), rho_p_f(ye)
    ze_dot = -sdot * k2 * xe - v1 * math.sin(th)
    ye_dot = -sdot * k1 * xe + v1 * math.cos(th) * math.sin(ps)
    eta = 1e-6
    rho_t_dot = (rho_t_f(ze + eta) - rho_t_f(ze - eta)) / (2 * eta) * ze_dot
    rho_p_dot = (rho_p_f(ye + eta) - rho_p_f(ye - eta)) / (2 * eta) * ye_dot
    g = c.c2 / c.c1

    def ratio(a, b):
        return (math.sin(a) - math.sin(b)) / (a - b) if abs(a - b) > 1e-7 else math.cos(a)

    u_t = -c.kb * (th - rho_t) + g * ze * v1 * ratio(th, rho_t) + rho_t_dot
    u_p = -c.kc * (ps - rho_p) - g * ye * v1 * math.cos(th) * ratio(ps, rho_p) + rho_p_dot
    # hlc.approach_limit: each channel's approach heading a* (u = -k (angle - a*) + rho') bounded
    a_t = rho_t + g * ze * v1 * ratio(th, rho_t) / c.kb
    a_p = rho_p - g * ye * v1 * math.cos(th) * ratio(ps, rho_p) / c.kc
    if c.approach_limit > 0 and abs(a_t) > c.approach_limit:
        u_t = -c.kb * (th - math.copysign(c.approach_limit, a_t))
    if c.approach_limit > 0 and abs(a_p) > c.approach_limit:
        u_p = -c.kc * (ps - math.copysign(c.approach_limit, a_p))
    D = (sdot * k2 * math.cos(ps), -sdot * (k1 - k2 * math.tan(th) * math.sin(ps)))
    vz = u_t - D[0]                        # T^-1 = diag(1, cos(theta_e))
    vy = math.cos(th) * (u_p - D[1])
    return dict(sdot=sdot, rho_t=rho_t, rho_p=rho_p, u_t=u_t, u_p=u_p, vz=vz, vy=vy, a_t=a_t, a_p=a_p)


errs = st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5),
                 st.floats(-0.3, 0.3), st.floats(-0.4, 0.4), st.floats(-0.4, 0.4))


# --------------------------------------------------------------------------- errors, eq. (3), eq. (4)
@settings(max_examples=100, deadline=None)
@given(err=errs, s=st.floats(0.0, 115.0))
def test_errors_of_constructed_pose(err, s):
    hlc = PathFollowingHLC(HLCConfig(), _paper(), V1, KMAX)
    hlc.reset(s)
    got = hlc.errors(pose_from_errors(_paper(), s, err))
    assert got == pytest.approx(err, abs=1e-9)


@pytest.mark.parametrize("s0", [0.0, 40.0, 77.3])
@pytest.mark.parametrize("err", [(-2.2, 1.1, 1.3, 0.0, 0.01, -0.03), (0.7, -3.0, -0.4, 0.0, -0.2, 0.15),
                                 (0.0, 0.0, 2.0, 0.1, 0.0, 0.0)])
def test_rho_and_s_dot_by_hand(s0, err):
    c = HLCConfig()
    hlc = PathFollowingHLC(c, _paper(), V1, KMAX)
    hlc.reset(s0)
    dt = 0.01
    hlc.step(pose_from_errors(_paper(), s0, err), dt)
    lg = hlc.log()
    xe, ye, ze, _, th, ps = err
    assert lg["rho_theta"] == pytest.approx(math.asin(ze / (abs(ze) + c.d1)), abs=1e-12)
    assert lg["rho_psi"] == pytest.approx(-math.asin(ye / (abs(ye) + c.d2)), abs=1e-12)
    sdot = c.ka * xe + V1 * math.cos(th) * math.cos(ps)
    assert lg["s_dot"] == pytest.approx(sdot, abs=1e-9)
    # the virtual target is advanced by s' dt
    assert lg["s"] == s0
    assert hlc.s == pytest.approx(s0 + sdot * dt, abs=1e-12)


def test_printed_signs_flip_rho_psi():
    c = HLCConfig(printed_signs=True)
    hlc = PathFollowingHLC(c, _paper(), V1, KMAX)
    hlc.step(pose_from_errors(_paper(), 0.0, (0.0, 1.5, 0.0, 0.0, 0.0, 0.0)), 0.01)
    assert hlc.log()["rho_psi"] == pytest.approx(+math.asin(1.5 / 151.5), abs=1e-12)


# --------------------------------------------------------------------------- eq. (5) at phi_e = 0
@settings(max_examples=150, deadline=None)
@given(err=errs.map(lambda e: (*e[:3], 0.0, *e[4:])), s=st.floats(0.0, 115.0))
def test_commands_equal_eq5_at_zero_roll(err, s):
    c = HLCConfig(saturate=False)
    path = _paper()
    hlc = PathFollowingHLC(c, path, V1, KMAX)
    hlc.reset(s)
    cmd = hlc.step(pose_from_errors(path, s, err), 0.01)
    ref = hand_commands(c, path, s, err)
    # the FD rho rates carry ~1e-10 relative error; the rest is rounding
    assert cmd.vz == pytest.approx(ref["vz"], rel=1e-7, abs=1e-9)
    assert cmd.vy == pytest.approx(ref["vy"], rel=1e-7, abs=1e-9)
    assert not cmd.saturated


@pytest.mark.parametrize("gains", [dict(), dict(kb=3.0, kc=7.0, ka=2.0, c1=0.5, c2=2.0, d1=20.0, d2=40.0)])
def test_commands_equal_eq5_other_gains(gains):
    c = HLCConfig(saturate=False, **gains)
    path = _paper()
    for s, err in [(10.0, (0.3, -0.8, 1.2, 0.0, 0.05, -0.1)), (63.0, (-1.0, 2.0, -0.5, 0.0, -0.1, 0.2))]:
        hlc = PathFollowingHLC(c, path, V1, KMAX)
        hlc.reset(s)
        cmd = hlc.step(pose_from_errors(path, s, err), 0.01)
        ref = hand_commands(c, path, s, err)
        assert (cmd.vz, cmd.vy) == pytest.approx((ref["vz"], ref["vy"]), rel=1e-7, abs=1e-9)


@given(err=errs, s=st.floats(1.0, 118.0), limit=st.sampled_from([0.01, 0.03, 0.06]),
       kb=st.sampled_from([0.1, 1.0, 5.0]))
@settings(max_examples=150, deadline=None)
def test_approach_limit_bounds_the_approach_heading_and_is_eq5_within_it(err, s, limit, kb):
    """hlc.approach_limit: a channel whose approach heading a* = rho + cross / Kb lies beyond the
    bound steers to the bound (-Kb (angle - limit sign a*)); within it the command is eq. (5)'s,
    bit for bit the command without a limit."""
    err = (*err[:3], 0.0, *err[4:])
    path = _paper()
    c = HLCConfig(saturate=False, kb=kb, kc=kb, d1=30.0, d2=30.0, c2=0.004, approach_limit=limit)
    hlc = PathFollowingHLC(c, path, V1, KMAX)
    hlc.reset(s)
    cmd = hlc.step(pose_from_errors(path, s, err), 0.01)
    ref = hand_commands(c, path, s, err)
    assert (cmd.vz, cmd.vy) == pytest.approx((ref["vz"], ref["vy"]), rel=1e-7, abs=1e-9)
    free = PathFollowingHLC(HLCConfig(**{**c.__dict__, "approach_limit": 0.0}), path, V1, KMAX)
    free.reset(s)
    cmd0 = free.step(pose_from_errors(path, s, err), 0.01)
    if abs(ref["a_t"]) <= limit and abs(ref["a_p"]) <= limit:
        assert (cmd.vz, cmd.vy) == (cmd0.vz, cmd0.vy)
    elif abs(ref["a_t"]) > limit:  # pitch channel bounded: it steers to the bound, not to a*
        assert ref["u_t"] == pytest.approx(-kb * (err[4] - math.copysign(limit, ref["a_t"])))


def test_a_large_error_is_approached_at_the_bounded_heading():
    """Far from the path (z_e = 3 mm, a* of eq. (5) = 0.13 rad with these gains) the pitch channel
    settles at the bound: the heading it holds is the limit, not eq. (5)'s target."""
    path = _paper()
    c = HLCConfig(saturate=False, kb=0.12, kc=0.12, d1=30.0, d2=30.0, c2=0.004, approach_limit=0.05)
    for th, u_t in [(0.05, 0.0), (0.02, 0.12 * 0.03)]:  # at the bound: no pitch rate; below: towards it
        err = (0.0, 0.0, 3.0, 0.0, th, 0.0)
        ref = hand_commands(c, path, 5.0, err)
        assert ref["a_t"] > 0.1 and ref["u_t"] == pytest.approx(u_t, abs=1e-15)
        hlc = PathFollowingHLC(c, path, V1, KMAX)
        hlc.reset(5.0)
        cmd = hlc.step(pose_from_errors(path, 5.0, err), 0.01)
        assert cmd.vz == pytest.approx(ref["vz"], rel=1e-9, abs=1e-12)


# --------------------------------------------------------------------------- error model by finite differences
def _fd_error_rates(path, s, sdot, pose, vy, vz, h=1e-5):
    """d/dt of the errors (x_e..psi_e) along the tip kinematics and s' = sdot, central differences."""
    x = state_of(pose)
    xd = kinematics(x, V1, vy, vz)
    out = []
    for sign in (1, -1):
        xs = tuple(a + sign * h * b for a, b in zip(x, xd))
        p_p, R_p, _, _ = path.lookup(s + sign * h * sdot)
        out.append(np.array(_errors(pose_of(xs), p_p, R_p)))
    return (out[0] - out[1]) / (2 * h)


@pytest.mark.parametrize("i_node, err, sdot, vy, vz", [
    (420, (0.8, -0.6, 1.1, 0.0, 0.12, -0.2), 0.7, 0.01, -0.02),
    (555, (-1.5, 2.0, -0.7, 0.0, -0.3, 0.25), 1.3, -0.015, 0.005),
    (900, (2.0, 0.1, 0.4, 0.0, 0.05, 0.4), 0.2, 0.0, 0.012),
])
def test_error_model_of_docstring_matches_kinematics(i_node, err, sdot, vy, vz):
    # At a table node s_i the central difference of the interpolated frame is the O(ds^2)
    # accurate (P_{i+1} - P_{i-1}) / (2 ds) (the frame is linear on each side): error
    # e_R = ds^2/6 |P'''|; it enters the position-error rates times s' |r| and the angle
    # rates times s'. Rounding: ~1e-14 mm / 1e-5 s ~ 1e-9. (Nodes away from s = 0, where the
    # straight entry margin makes the frame one-sided.)
    path = _paper()
    tol = 2 * abs(sdot) * (1 + float(np.linalg.norm(err[:3]))) * fd_frame_rate_error(path._ds) + 1e-8
    s = float(path.s[i_node])
    pose = pose_from_errors(path, s, err)
    rates = _fd_error_rates(path, s, sdot, pose, vy, vz)
    xe, ye, ze, _, th, ps = err
    fr = path.frame(s)
    k1, k2 = fr.k1, fr.k2
    model = [
        -sdot * (1 - k1 * ye - k2 * ze) + V1 * math.cos(th) * math.cos(ps),
        -sdot * k1 * xe + V1 * math.cos(th) * math.sin(ps),
        -sdot * k2 * xe - V1 * math.sin(th),
        None,
        sdot * k2 * math.cos(ps) + vz,
        -sdot * (k1 - k2 * math.tan(th) * math.sin(ps)) + vy / math.cos(th),
    ]
    for i in (0, 1, 2, 4, 5):
        assert rates[i] == pytest.approx(model[i], abs=tol), i
    # the paper's printed z_e' = +s' k2 x_e would be wrong by 2 s' k2 x_e (a sign typo)
    printed = sdot * k2 * xe - V1 * math.sin(th)
    assert abs(printed - rates[2]) == pytest.approx(abs(2 * sdot * k2 * xe), rel=1e-4)
    assert abs(2 * sdot * k2 * xe) > 1e-4


@settings(max_examples=60, deadline=None)
@given(err=errs, i_node=st.integers(305, 1495))  # nodes on the path proper, s in (0, 120)
def test_commands_realise_the_designed_angle_rates_for_any_roll(err, i_node):
    # hlc.py applies T^-1 and D in exact form for any phi_e: along the true kinematics with the
    # commanded (v_y, v_z) and s' from eq. (4), theta_e' = u_theta and psi_e' = u_psi.
    c = HLCConfig(saturate=False)
    path = _paper()
    s = float(path.s[i_node])
    pose = pose_from_errors(path, s, err)
    hlc = PathFollowingHLC(c, path, V1, KMAX)
    hlc.reset(s)
    cmd = hlc.step(pose, 0.01)
    sdot = hlc.log()["s_dot"]
    rates = _fd_error_rates(path, s, sdot, pose, cmd.vy, cmd.vz)
    ref = hand_commands(c, path, s, err)     # u_t, u_p do not depend on phi_e
    # FD of the frame at a node: error ~ s' e_R per angle rate (see above), plus rounding
    tol = 2 * max(abs(sdot), 1.0) * fd_frame_rate_error(path._ds) / math.cos(err[4]) + 1e-8
    assert rates[4] == pytest.approx(ref["u_t"], abs=tol)
    assert rates[5] == pytest.approx(ref["u_p"], abs=tol)


# --------------------------------------------------------------------------- saturation
@settings(max_examples=200, deadline=None)
@given(err=st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(-20, 20),
                     st.floats(-1.0, 1.0), st.floats(-1.2, 1.2), st.floats(-1.5, 1.5)),
       s=st.floats(0.0, 119.0), v1=st.floats(0.2, 5.0), kmax=st.floats(0.001, 0.1))
def test_saturation_bounds_command_norm(err, s, v1, kmax):
    path = _paper()
    pose = pose_from_errors(path, s, err)
    sat = PathFollowingHLC(HLCConfig(), path, v1, kmax)
    raw = PathFollowingHLC(HLCConfig(saturate=False), path, v1, kmax)
    sat.reset(s)
    raw.reset(s)
    a, b = sat.step(pose, 0.01), raw.step(pose, 0.01)
    vmax = kmax * v1
    assert math.hypot(a.vy, a.vz) <= vmax * (1 + 1e-12)
    n = math.hypot(b.vy, b.vz)
    if n > vmax:
        assert a.saturated
        # same direction, scaled to the limit
        assert (a.vy, a.vz) == pytest.approx((b.vy * vmax / n, b.vz * vmax / n), rel=1e-12, abs=1e-15)
    else:
        assert not a.saturated and (a.vy, a.vz) == (b.vy, b.vz)
    assert sat.log()["saturated"] == a.saturated


# --------------------------------------------------------------------------- closed loop with the ideal plant
def _run_ideal(hlc: PathFollowingHLC, x, dt: float, T: float):
    logs = []
    for _ in range(int(round(T / dt))):
        cmd = hlc.step(pose_of(x), dt)
        logs.append(hlc.log())
        x = _step_ideal(x, hlc.v1, cmd.vy, cmd.vz, dt)
    return x, logs


def test_on_constant_curvature_path_zero_error_stays_zero():
    # On a circle (k' = 0) the feedforward R_N^T omega_P is constant, the held command over a
    # step is exact and s' = v1 exactly, so the only errors are the frame interpolation's
    # O((K ds)^3) ~ 2e-9 rad wobble (zero mean over an interval) and rounding:
    # |r| <= v1 T (K ds)^3 ~ 6e-8 mm is a safe bound.
    K, ds, T, dt = 0.0125, 0.1, 30.0, 0.01
    path = from_curvatures(lambda s: (K * np.ones_like(s), np.zeros_like(s)), 120.0, ds=ds)
    hlc = PathFollowingHLC(HLCConfig(), path, V1, KMAX)
    _, logs = _run_ideal(hlc, (0.0,) * 6, dt, T)
    r = max(math.sqrt(g["xe"] ** 2 + g["ye"] ** 2 + g["ze"] ** 2) for g in logs)
    assert r < V1 * T * (K * ds) ** 3
    assert max(max(abs(g["theta_e"]), abs(g["psi_e"]), abs(g["phi_e"])) for g in logs) < 1e-8
    assert hlc.s == pytest.approx(V1 * T, abs=1e-9)


@pytest.mark.parametrize("ds, dt", [(0.1, 0.01), (0.01, 0.001)])
def test_on_paper_path_zero_error_stays_near_zero(ds, dt):
    # Start exactly on {P}(0): p = 0, R = I, zero error. In exact arithmetic the continuous loop
    # stays at 0; the discrete loop has two O(.) error sources, both driven by the curvature rate
    # |k'| <= K_PRIME_MAX:
    #  * frame table: the re-orthonormalised linear interpolation tilts T by up to
    #    ds^2/8 |k'| between nodes (rad);
    #  * zero-order hold: the command from s_k is held over dt while the path curvature changes
    #    by v1 |k'| dt; the heading lag per step, v1^2 |k'| dt^2 / 2, is removed at rate kb, so the
    #    heading error stays below v1^2 |k'| dt / (2 kb).
    # The lateral error integrates the heading error at v1 (its own decay is much slower than
    # T), so |r| <= v1 T (angle bound).
    c = HLCConfig()
    T = 30.0
    ang = K_PRIME_MAX * (ds ** 2 / 8 + V1 ** 2 * dt / (2 * min(c.kb, c.kc)))
    hlc = PathFollowingHLC(c, _paper(ds), V1, KMAX)
    _, logs = _run_ideal(hlc, (0.0,) * 6, dt, T)
    r = max(math.sqrt(g["xe"] ** 2 + g["ye"] ** 2 + g["ze"] ** 2) for g in logs)
    a = max(max(abs(g["theta_e"]), abs(g["psi_e"])) for g in logs)
    assert a < ang
    assert r < V1 * T * ang
    assert not any(g["saturated"] for g in logs)
    assert hlc.s == pytest.approx(V1 * T, abs=1e-3)


def test_finished_flag_and_target_clamp():
    path = _paper()
    hlc = PathFollowingHLC(HLCConfig(), path, V1, KMAX)
    hlc.reset(119.995)
    cmd = hlc.step(pose_from_errors(path, 119.995, (0.0,) * 6), 0.01)
    assert cmd.finished and hlc.s == pytest.approx(120.005)
    hlc.reset(path.s_max - 1e-3)
    hlc.step(pose_from_errors(path, path.s_max - 1e-3, (5.0, 0, 0, 0, 0, 0)), 1.0)
    assert hlc.s == path.s_max
    hlc.reset(path.s_min + 1e-3)
    hlc.step(pose_from_errors(path, path.s_min + 1e-3, (-10.0, 0, 0, 0, 0, 3.0)), 1.0)
    assert hlc.s == path.s_min


# --------------------------------------------------------------------------- Lyapunov decrease
START = (-0.5, 0.4, -0.3, 0.0, 0.02, -0.03)


def test_lyapunov_function_non_increasing():
    # V' = -2 ka x_e^2/c1 - 2(kb e_th^2 + kc e_psi^2)/c2 - (2 v1/c1)(positive lateral terms) < 0
    # away from 0; discretisation (dt = 1 ms) changes V by O(dt^2) per step, far below |V'| dt.
    c = HLCConfig(saturate=False)
    path = _paper()
    hlc = PathFollowingHLC(c, path, V1, KMAX)
    x0 = state_of(pose_from_errors(path, 0.0, START))
    _, logs = _run_ideal(hlc, x0, 0.001, 5.0)
    V = np.array([lyapunov(g, c) for g in logs])
    assert V[0] == pytest.approx((0.25 + 0.16 + 0.09) / c.c1
                                 + ((0.02 - math.asin(-0.3 / 150.3)) ** 2
                                    + (-0.03 + math.asin(0.4 / 150.4)) ** 2) / c.c2, rel=1e-9)
    assert np.all(np.diff(V) <= 1e-12)
    assert V[-1] < 0.7 * V[0]
    r = [math.sqrt(g["xe"] ** 2 + g["ye"] ** 2 + g["ze"] ** 2) for g in logs]
    assert r[-1] < r[0]


def _lateral(g):
    return math.hypot(g["ye"], g["ze"])


@pytest.mark.parametrize("saturate, T", [(False, 10.0), (True, 15.0)])
def test_printed_signs_diverge(saturate, T):
    # Same start, same plant: the printed signs of eqs. (3), (5) push y_e away (rho_psi has the
    # sign of y_e), the corrected ones pull it in.
    path = _paper()
    x0 = state_of(pose_from_errors(path, 0.0, START))
    fixed = PathFollowingHLC(HLCConfig(saturate=saturate), path, V1, KMAX)
    printed = PathFollowingHLC(HLCConfig(saturate=saturate, printed_signs=True), path, V1, KMAX)
    _, good = _run_ideal(fixed, x0, 0.002, T)
    _, bad = _run_ideal(printed, x0, 0.002, T)
    lat0 = math.hypot(START[1], START[2])
    assert _lateral(good[-1]) < 0.6 * lat0
    assert _lateral(bad[-1]) > 1.2 * lat0
    cu = HLCConfig()
    assert lyapunov(bad[-1], cu) > lyapunov(bad[0], cu)


def test_the_two_printed_signs_apart():
    """printed_rho_psi flips rho_psi alone, printed_cross_term the cross term alone, printed_signs both."""
    pose = pose_from_errors(_paper(), 0.0, (0.0, 1.5, 0.0, 0.0, 0.2, 0.1))

    def run(**kw):
        hlc = PathFollowingHLC(HLCConfig(**kw), _paper(), V1, KMAX)
        hlc.step(pose, 0.01)
        return hlc.log()

    base, rho, crs, both = run(), run(printed_rho_psi=True), run(printed_cross_term=True), run(printed_signs=True)
    assert rho["rho_psi"] == pytest.approx(-base["rho_psi"]) and crs["rho_psi"] == base["rho_psi"]
    assert both == run(printed_rho_psi=True, printed_cross_term=True)
    assert len({(r["vy_ref"], r["vz_ref"]) for r in (base, rho, crs, both)}) == 4
