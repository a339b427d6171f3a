"""Adaptive low-level controller (eqs. 10-12) and its Gaussian RBFs (eq. 11)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pbn_llc import AdaptiveLLC, GaussianRBF, LLCConfig, LLCObservation

K_NOM, V1 = 0.01375, 1.0   # EFM mean of (0.0125, 0.015) 1/mm, mm/s


# --------------------------------------------------------------------------- RBFs, eq. (11)
@settings(max_examples=200, deadline=None)
@given(m=st.integers(1, 60), lo=st.floats(-1.0, 0.0), width=st.floats(0.01, 2.0),
       sigma=st.floats(0.005, 1.0), v=st.floats(-2.0, 2.0))
def test_gaussian_rbf_values(m, lo, width, sigma, v):
    hi = lo + width
    rbf = GaussianRBF(m, lo, hi, sigma)
    mu = np.linspace(lo, hi, m) if m > 1 else np.array([(lo + hi) / 2])
    assert len(rbf) == m
    assert np.allclose(rbf.centres, mu, rtol=0, atol=1e-15)
    expect = np.exp(-(v - mu) ** 2 / (2 * sigma ** 2))
    assert np.allclose(rbf(v), expect, rtol=1e-12, atol=1e-300)


def test_rbf_peak_and_half_width():
    rbf = GaussianRBF(25, -0.03, 0.03, 0.01)
    g = rbf(rbf.centres[7])
    assert g[7] == 1.0
    # one sigma away: exp(-1/2)
    assert rbf(rbf.centres[7] + 0.01)[7] == pytest.approx(math.exp(-0.5), rel=1e-14)


def test_regressor_is_block_diagonal():
    rbf = GaussianRBF(5, -1.0, 1.0, 0.5)
    Y = rbf.regressor(0.3, -0.2)
    assert Y.shape == (2, 10)
    assert np.allclose(Y[0, :5], rbf(0.3)) and np.all(Y[0, 5:] == 0)
    assert np.allclose(Y[1, 5:], rbf(-0.2)) and np.all(Y[1, :5] == 0)


@settings(max_examples=300, deadline=None)
@given(v=st.floats(-1.0, 1.0))
def test_recurrence_equals_direct_rbf_default_config(v):
    llc = AdaptiveLLC(LLCConfig(), K_NOM, V1)
    assert np.allclose(llc._g(v), llc.rbf(v), rtol=0, atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(m=st.integers(1, 60), lo=st.floats(-0.1, 0.0), width=st.floats(0.01, 0.2),
       sigma_frac=st.floats(0.5, 4.0), u=st.floats(-0.2, 1.2))
def test_recurrence_equals_direct_rbf_overlapping_kernels(m, lo, width, sigma_frac, u):
    # kernels that overlap (sigma >= half the spacing) and v within 20 % of the range
    hi = lo + width
    spacing = width / (m - 1) if m > 1 else width
    cfg = LLCConfig(n_rbf=m, rbf_min=lo, rbf_max=hi, sigma=sigma_frac * spacing)
    llc = AdaptiveLLC(cfg, K_NOM, V1)
    # keep (v - mu_0)^2 / (2 sigma^2) well inside double range (< 700) so that the direct
    # values are representable where they matter
    v = lo + u * width
    if (v - lo) ** 2 / (2 * cfg.sigma ** 2) > 700:
        return
    assert np.allclose(llc._g(v), llc.rbf(v), rtol=0, atol=1e-12)


def test_recurrence_large_v_does_not_overflow():
    # A tracker glitch or noise can make the estimated v large (the body-rate estimate divides
    # the sample's angle noise by dt: 0.05 rad at 1 kHz is 50 rad/s). g(v) must then be ~0,
    # not an OverflowError (math.exp of k (h^2 - 2 d h) > 709 for d > ~28 rad/s with the
    # paper's sigma = 0.01, h = 0.0025).
    llc = AdaptiveLLC(LLCConfig(), K_NOM, V1)
    for v in (30.0, 50.0, 1e3):
        assert np.allclose(llc._g(v), llc.rbf(v), rtol=0, atol=1e-12)


def test_step_survives_large_measured_v():
    llc = AdaptiveLLC(LLCConfig(), K_NOM, V1)
    cmd = llc.step(LLCObservation(0.01, 0.0, 50.0, 0.0, 0.1, 0.0), 1e-3)
    assert math.isfinite(cmd.dy) and math.isfinite(cmd.dz)


def test_recurrence_wide_range_matches_direct():
    # A wider RBF range with the paper's width (allowed by the schema): 121 kernels on
    # [-0.3, 0.3] rad/s, sigma = 0.01. Starting the recurrence at mu_0 = -0.3 underflows
    # exp(-(v - mu_0)^2 / (2 sigma^2)) to 0 for v > ~ -0.06, after which every g_j is 0.
    cfg = LLCConfig(n_rbf=121, rbf_min=-0.3, rbf_max=0.3, sigma=0.01)
    llc = AdaptiveLLC(cfg, K_NOM, V1)
    for v in (-0.25, 0.0, 0.1, 0.25):
        assert np.allclose(llc._g(v), llc.rbf(v), rtol=0, atol=1e-12), v


# --------------------------------------------------------------------------- one step by hand
def test_pd_step_by_hand():
    cfg = LLCConfig(mode="pd")
    llc = AdaptiveLLC(cfg, K_NOM, V1)
    dt = 1e-3
    obs = LLCObservation(vy_ref=0.01, vz_ref=-0.004, vy=0.007, vz=-0.001, dy=0.2, dz=-0.1)
    cmd = llc.step(obs, dt)
    ey, ez = 0.007 - 0.01, -0.001 + 0.004
    # first step: no derivative yet; delta_cmd = delta + u dt / (K v1)
    assert cmd.dy == pytest.approx(0.2 + (-cfg.kp * ey) * dt / (K_NOM * V1), rel=1e-13)
    assert cmd.dz == pytest.approx(-0.1 + (-cfg.kp * ez) * dt / (K_NOM * V1), rel=1e-13)
    # second step: first-order filtered derivative, alpha = dt / (tau + dt)
    obs2 = LLCObservation(0.01, -0.004, 0.008, -0.002, cmd.dy, cmd.dz)
    cmd2 = llc.step(obs2, dt)
    alpha = dt / (cfg.deriv_tau + dt)
    ey2 = 0.008 - 0.01
    edot = alpha * (ey2 - ey) / dt
    u = -cfg.kp * ey2 - cfg.kd * edot
    assert llc.log()["edot_y"] == pytest.approx(edot, rel=1e-12)
    assert cmd2.dy == pytest.approx(cmd.dy + u * dt / (K_NOM * V1), rel=1e-12)
    assert np.all(llc.weights == 0)                  # PD never adapts


def test_adaptive_update_by_hand_and_anti_windup():
    cfg = LLCConfig()
    dt = 1e-3
    llc = AdaptiveLLC(cfg, K_NOM, V1)
    obs = LLCObservation(0.01, 0.0, 0.006, 0.002, 0.0, 0.0)
    llc.step(obs, dt)
    e = np.array([0.006 - 0.01, 0.002])
    s = cfg.lam * e                                   # edot = 0 on the first step
    expect = np.stack([-dt / cfg.gamma * s[0] * np.array(llc.rbf(0.006)),
                       -dt / cfg.gamma * s[1] * np.array(llc.rbf(0.002))])
    assert np.allclose(llc.weights, expect, rtol=1e-12, atol=0)
    # the learnt term enters u on the next step: u = -kp e - kd edot + g(v)^T a
    w = llc.weights.copy()
    obs2 = LLCObservation(0.01, 0.0, 0.006, 0.002, 0.0, 0.0, limited=True)
    cmd = llc.step(obs2, dt)
    assert np.array_equal(llc.weights, w)             # anti-windup: frozen while limited
    assert not llc.log()["adapting"]
    u_y = -cfg.kp * e[0] + float(np.dot(llc.rbf(0.006), w[0]))   # edot stays 0 (same e)
    assert cmd.dy == pytest.approx(u_y * dt / (K_NOM * V1), rel=1e-12)
    # without anti-windup the weights move even when limited
    llc2 = AdaptiveLLC(LLCConfig(anti_windup=False), K_NOM, V1)
    llc2.step(obs2, dt)
    assert np.any(llc2.weights != 0)
    llc2.reset()
    assert np.all(llc2.weights == 0) and llc2.log() == {}


# --------------------------------------------------------------------------- steady error under a constant disturbance
def _simulate_channel(cfg: LLCConfig, d=(1e-3, -2e-3), v_ref=(0.01, -0.005), T=60.0, dt=1e-3):
    """The LLC's command channel as in llc.py: the realised rate v = K v1 delta + d t, i.e.
    v' = K v1 delta' + d with a constant additive disturbance d (rad/s^2); delta is the offset
    the LLC commanded (fed back as the realised one). Starts at rest on the reference."""
    llc = AdaptiveLLC(cfg, K_NOM, V1)
    delta = [v_ref[0] / (K_NOM * V1), v_ref[1] / (K_NOM * V1)]
    v = list(v_ref)
    n = int(round(T / dt))
    for k in range(n):
        cmd = llc.step(LLCObservation(v_ref[0], v_ref[1], v[0], v[1], delta[0], delta[1]), dt)
        delta = [cmd.dy, cmd.dz]
        t = (k + 1) * dt
        v = [K_NOM * V1 * delta[i] + d[i] * t for i in range(2)]
    return np.array(v) - np.array(v_ref), llc


def _predicted_error(cfg: LLCConfig, d: float, v: float, t: float) -> float:
    """e(t) of the linearised loop: e'(1 + kd) = -kp e + w + d, w = -(G/gamma)(e + lam int e),
    G = |g(v)|^2 (v ~ v_ref): E(s) = d / ((1 + kd) s^2 + (kp + G/gamma) s + G lam/gamma)."""
    G = float(np.sum(np.array(GaussianRBF(cfg.n_rbf, cfg.rbf_min, cfg.rbf_max, cfg.sigma)(v)) ** 2))
    a, b, c = 1 + cfg.kd, cfg.kp + G / cfg.gamma, G * cfg.lam / cfg.gamma
    disc = math.sqrt(b * b - 4 * a * c)
    s1, s2 = (-b + disc) / (2 * a), (-b - disc) / (2 * a)
    return d * (math.exp(s1 * t) - math.exp(s2 * t)) / (a * (s1 - s2))


def test_pd_leaves_steady_error_d_over_kp():
    # PD: at rest v' = u + d = 0 needs u = -kp e = -d, so e = d/kp exactly (also in discrete
    # time); the transient has time constant (1 + kd)/kp = 0.275 s << 60 s.
    cfg = LLCConfig(mode="pd")
    d = (1e-3, -2e-3)
    e, _ = _simulate_channel(cfg, d=d)
    for i in range(2):
        assert e[i] == pytest.approx(d[i] / cfg.kp, rel=1e-3)


def test_adaptive_term_removes_steady_error():
    # The RBF term is an integral action on s = e' + lam e: at rest s = 0, i.e. e = 0, with
    # g^T a = -d. With Gamma = 1 (G = |g|^2 ~ sigma sqrt(pi)/h ~ 7 for v inside the range) the
    # slow closed-loop root is ~ -0.6 1/s, so after 60 s the error is ~e^-36 of d/kp.
    cfg = LLCConfig(gamma=1.0)
    d, v_ref = (1e-3, -2e-3), (0.01, -0.005)
    e, llc = _simulate_channel(cfg, d=d, v_ref=v_ref)
    for i in range(2):
        bound = abs(_predicted_error(cfg, d[i], v_ref[i], 60.0)) + 1e-3 * abs(d[i]) / cfg.kp
        assert abs(e[i]) < bound
        assert abs(e[i]) < 0.1 * abs(d[i]) / cfg.kp
        # the learnt term cancels the disturbance rate: g(v)^T a = -d
        assert float(np.dot(llc.rbf(v_ref[i]), llc.weights[i])) == pytest.approx(-d[i], rel=1e-3)


def test_adaptive_with_paper_gains_decays_as_predicted():
    # Gamma = 15 (paper): slow root G lam / (gamma kp + G) ~ 0.041 1/s, so after 60 s the error
    # is still ~8 % of d/kp, as the linearised loop predicts (filtered derivative and the
    # discrete update change it by far less than 10 %).
    cfg = LLCConfig()
    d, v_ref = (1e-3, -2e-3), (0.01, -0.005)
    e, _ = _simulate_channel(cfg, d=d, v_ref=v_ref)
    for i in range(2):
        pred = _predicted_error(cfg, d[i], v_ref[i], 60.0)
        assert e[i] == pytest.approx(pred, rel=0.1)
        assert abs(e[i]) < 0.5 * abs(d[i]) / cfg.kp
