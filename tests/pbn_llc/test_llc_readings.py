"""The LLC's readings of the paper (issue 14; docs/derivation.md, "LLC"): form (rate / slotine_li),
gamma_reading (inverse / gain), rbf_layout (rows / grid), adaptation_guard (freeze / off /
projection), each doing what it says, and each closing the loop on Case 2."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import build, to_dict
from pbn_llc import AdaptiveLLC, GaussianRBF, GaussianRBFGrid, LLCConfig, LLCObservation
from pbn_ros.ros_params import params_for

from graph_helpers import ROOT

K_NOM, V1 = 0.01375, 1.0   # EFM mean of (0.0125, 0.015) 1/mm, mm/s
DT = 0.01


# --------------------------------------------------------------------------- config
def test_defaults_are_the_original_reading():
    c = LLCConfig()
    assert (c.form, c.gamma_reading, c.rbf_layout, c.guard) == ("rate", "inverse", "rows", "freeze")
    assert c.anti_windup is True and c.adaptation_guard == ""
    assert LLCConfig(anti_windup=False).guard == "off"


@pytest.mark.parametrize("data, guard", [
    ({}, "freeze"), ({"anti_windup": True}, "freeze"), ({"anti_windup": False}, "off"),
    ({"adaptation_guard": "freeze"}, "freeze"), ({"adaptation_guard": "off"}, "off"),
    ({"adaptation_guard": "projection"}, "projection"),
    ({"adaptation_guard": "off", "anti_windup": False}, "off"),
    ({"adaptation_guard": "projection", "anti_windup": False}, "projection"),
])
def test_guard_from_either_key(data, guard):
    assert build(LLCConfig, data, "llc").guard == guard


def test_anti_windup_false_with_freeze_names_both_keys():
    with pytest.raises(ConfigError) as exc:
        build(LLCConfig, {"anti_windup": False, "adaptation_guard": "freeze"}, "llc")
    assert "llc.anti_windup" in str(exc.value) and "llc.adaptation_guard" in str(exc.value)


@pytest.mark.parametrize("over", [{"adaptation_guard": "projection"}, {"adaptation_guard": "off"},
                                  {"anti_windup": False}, {"form": "slotine_li"}, {"rbf_layout": "grid"}])
def test_one_key_overrides_of_a_built_config(over):
    # how with_overrides, sweeps and the studies change a config: the whole dict plus one key
    base = LLCConfig()
    merged = build(LLCConfig, {**to_dict(base), **over}, "llc")
    assert merged == dataclasses.replace(base, **over)
    # and back through the ROS parameters (params_for -> the node's build)
    params = {k.split(".", 1)[1]: v for k, v in params_for("llc", merged).items()}
    assert build(LLCConfig, params, "llc") == merged


@pytest.mark.parametrize("bad", [{"form": "pd"}, {"gamma_reading": "1/gamma"}, {"rbf_layout": "2d"},
                                 {"adaptation_guard": "clip"}, {"a_max": 0.0}, {"n_rbf_grid": 0}])
def test_bad_reading_values(bad):
    with pytest.raises(ConfigError) as exc:
        build(LLCConfig, bad, "llc")
    assert f"llc.{next(iter(bad))}" in str(exc.value)


class _OriginalLLC:
    """The LLC's step as it was before the readings (commit 7bac5b8, pbn_llc/llc.py), frozen here:
    the defaults must reproduce it bit for bit."""

    def __init__(self, c: LLCConfig):
        self.c, self.mu = c, GaussianRBF(c.n_rbf, c.rbf_min, c.rbf_max, c.sigma).centres[None, :]
        self.k, self.a, self.e_prev, self.ed = -0.5 / (c.sigma ** 2), np.zeros((2, c.n_rbf)), None, [0.0, 0.0]

    def step(self, obs, dt):
        c, ed = self.c, self.ed
        ey, ez = obs.vy - obs.vy_ref, obs.vz - obs.vz_ref
        if self.e_prev is not None and dt > 0:
            alpha = dt / (c.deriv_tau + dt)
            ed[0] += alpha * ((ey - self.e_prev[0]) / dt - ed[0])
            ed[1] += alpha * ((ez - self.e_prev[1]) / dt - ed[1])
        self.e_prev = [ey, ez]
        sy, sz = ed[0] + c.lam * ey, ed[1] + c.lam * ez
        uy, uz = -c.kp * ey - c.kd * ed[0], -c.kp * ez - c.kd * ed[1]
        if c.mode == "adaptive":
            d = np.array(((obs.vy,), (obs.vz,))) - self.mu
            G = np.exp(self.k * d * d)
            ya = (G * self.a).sum(axis=1)
            uy += float(ya[0])
            uz += float(ya[1])
            if not (c.anti_windup and obs.limited):
                self.a -= (dt / c.gamma) * np.array(((sy,), (sz,))) * G
        scale = dt / (K_NOM * V1)
        return obs.dy + uy * scale, obs.dz + uz * scale


@pytest.mark.parametrize("cfg", [LLCConfig(), LLCConfig(mode="pd"), LLCConfig(anti_windup=False, gamma=0.7),
                                 LLCConfig(adaptation_guard="freeze"), LLCConfig(n_rbf=7, sigma=0.02)])
def test_the_defaults_are_the_original_llc_bit_for_bit(cfg):
    rng = np.random.default_rng(7)
    new, old = AdaptiveLLC(cfg, K_NOM, V1), _OriginalLLC(cfg)
    for _ in range(3000):
        obs = LLCObservation(*rng.uniform(-0.04, 0.04, 4), *rng.uniform(-1, 1, 2), bool(rng.random() < 0.5))
        cmd = new.step(obs, DT)
        assert (cmd.dy, cmd.dz) == old.step(obs, DT)
    assert np.array_equal(new.weights, old.a)


# --------------------------------------------------------------------------- form: slotine_li
def _feed_back(llc: AdaptiveLLC, v_of_delta, v_ref=(0.01, -0.005), n=200, delta0=(0.1, -0.2)):
    """Closed loop on an ideal actuator (the realised offset is the command): returns the commands
    (n, 2) and the logged u (n, 2)."""
    d = list(delta0)
    cmds, us = [], []
    for _ in range(n):
        vy, vz = v_of_delta(d)
        cmd = llc.step(LLCObservation(v_ref[0], v_ref[1], vy, vz, d[0], d[1]), DT)
        lg = llc.log()
        cmds.append((cmd.dy, cmd.dz))
        us.append((lg["u_y"], lg["u_z"]))
        d = [cmd.dy, cmd.dz]
    return np.array(cmds), np.array(us)


def test_slotine_li_second_difference_of_the_command_follows_u():
    # adaptive term off, constant reference: delta_k = delta_{k-1} + r_k dt, r_k = r_{k-1} + u dt/(K v1),
    # so the second difference of the command is u dt^2 / (K v1)
    llc = AdaptiveLLC(LLCConfig(mode="pd", form="slotine_li"), K_NOM, V1)
    cmds, us = _feed_back(llc, lambda d: (K_NOM * V1 * d[0], K_NOM * V1 * d[1]))
    d2 = cmds[2:] - 2 * cmds[1:-1] + cmds[:-2]
    assert np.allclose(d2, us[2:] * DT ** 2 / (K_NOM * V1), rtol=1e-6, atol=1e-13)
    assert np.abs(us).max() > 1e-4                              # u did something
    # the rate form: the first difference follows u
    rate = AdaptiveLLC(LLCConfig(mode="pd"), K_NOM, V1)
    cmds, us = _feed_back(rate, lambda d: (K_NOM * V1 * d[0], K_NOM * V1 * d[1]))
    assert np.allclose(cmds[1:] - cmds[:-1], us[1:] * DT / (K_NOM * V1), rtol=1e-6, atol=1e-13)


def test_slotine_li_rate_state_restarts_from_the_realised_rate_when_limited():
    llc = AdaptiveLLC(LLCConfig(mode="pd", form="slotine_li"), K_NOM, V1)
    llc.step(LLCObservation(0.01, 0.0, 0.0, 0.0, 0.0, 0.0), DT)
    r1 = llc.log()["r_y"]
    assert r1 > 0
    # the allocator realised only 0.2 of the requested step: r restarts from that rate, then adds u
    realised = 0.2 * r1 * DT
    cmd = llc.step(LLCObservation(0.01, 0.0, 0.0, 0.0, realised, 0.0, limited=True), DT)
    u = llc.log()["u_y"]
    r2 = realised / DT + u * DT / (K_NOM * V1)
    assert llc.log()["r_y"] == pytest.approx(r2, rel=1e-12)
    assert cmd.dy == pytest.approx(realised + r2 * DT, rel=1e-12)
    # not limited: the rate state carries on
    cmd3 = llc.step(LLCObservation(0.01, 0.0, 0.0, 0.0, cmd.dy, 0.0), DT)
    assert llc.log()["r_y"] == pytest.approx(r2 + llc.log()["u_y"] * DT / (K_NOM * V1), rel=1e-12)
    assert math.isfinite(cmd3.dy)
    llc.reset()
    assert llc.log() == {} and llc._r == [0.0, 0.0]


def test_slotine_li_with_matched_gains_is_s_dynamics():
    # kp = Kpd lam, kd = Kpd + lam: u = -lam e' - Kpd s, so on v'' = u the error obeys
    # s' = -Kpd s and e' = s - lam e: e decays with the poles -Kpd, -lam (no overshoot)
    kpd, lam = 4.0, 2.0
    cfg = LLCConfig(mode="pd", form="slotine_li", kp=kpd * lam, kd=kpd + lam, lam=lam, deriv_tau=0.0)
    llc = AdaptiveLLC(cfg, K_NOM, V1)
    cmds, _ = _feed_back(llc, lambda d: (K_NOM * V1 * d[0], K_NOM * V1 * d[1]), n=1000,
                         delta0=(0.5, -0.5))
    v = K_NOM * V1 * cmds
    e = v - np.array([0.01, -0.005])
    assert np.all(np.abs(e[-1]) < 1e-3 * np.abs(e[0]))        # 10 s, slow pole 2/s: e^-20
    assert np.all(np.sign(e[:, 0]) == np.sign(e[0, 0]))        # two real poles: no overshoot


# --------------------------------------------------------------------------- gamma_reading
def test_gain_vs_inverse_update_ratio_is_gamma_squared():
    obs = LLCObservation(0.01, -0.004, 0.006, 0.002, 0.1, 0.0)
    w = {}
    for reading in ("inverse", "gain"):
        llc = AdaptiveLLC(LLCConfig(gamma_reading=reading), K_NOM, V1)
        llc.step(obs, DT)
        w[reading] = llc.weights
    gamma = LLCConfig().gamma
    assert np.all(w["inverse"] != 0)
    assert np.allclose(w["gain"], gamma ** 2 * w["inverse"], rtol=1e-12, atol=0)
    # inverse is eq. (12) as printed: -(dt/gamma) g(v_i) s_i
    s = LLCConfig().lam * np.array([0.006 - 0.01, 0.002 + 0.004])
    llc = AdaptiveLLC(LLCConfig(), K_NOM, V1)
    expect = -DT / gamma * np.stack([s[0] * np.array(llc.rbf(0.006)), s[1] * np.array(llc.rbf(0.002))])
    assert np.allclose(w["inverse"], expect, rtol=1e-12, atol=0)


# --------------------------------------------------------------------------- rbf_layout: grid
def test_grid_has_25_weights_per_channel_over_2d_centres_and_one_g():
    cfg = LLCConfig(rbf_layout="grid", n_rbf_grid=5)
    llc = AdaptiveLLC(cfg, K_NOM, V1)
    assert llc.weights.shape == (2, 25)
    mu = llc.rbf.centres
    axis = GaussianRBF(5, cfg.rbf_min, cfg.rbf_max, cfg.sigma).centres
    assert mu.shape == (25, 2)
    assert {tuple(p) for p in mu} == {(a, b) for a in axis for b in axis}   # the full 5 x 5 grid
    vy, vz = 0.007, -0.012
    g = np.exp(-((vy - mu[:, 0]) ** 2 + (vz - mu[:, 1]) ** 2) / (2 * cfg.sigma ** 2))
    G = llc.regressor(vy, vz)
    assert G.shape == (1, 25) and np.allclose(G[0], g, rtol=1e-12, atol=0)
    assert np.allclose(llc.rbf(vy, vz), g, rtol=1e-12, atol=0)
    Y = llc.rbf.regressor(vy, vz)                                  # the paper's Y: same g^T in both rows
    assert np.array_equal(Y[0, :25], Y[1, 25:]) and not Y[0, 25:].any() and not Y[1, :25].any()
    # one update: each channel's row moves along the same g, scaled by its own s
    llc.step(LLCObservation(0.01, -0.004, vy, vz, 0.0, 0.0), DT)
    s = cfg.lam * np.array([vy - 0.01, vz + 0.004])
    for i in range(2):
        assert np.allclose(llc.weights[i], -DT / cfg.gamma * s[i] * g, rtol=1e-12, atol=0)
    # and Y a_hat enters u with that g
    w = llc.weights
    llc.step(LLCObservation(0.01, -0.004, vy, vz, 0.0, 0.0, limited=True), DT)
    u = -cfg.kp * s / cfg.lam + w @ g                              # e' stays 0 (same e)
    assert [llc.log()["u_y"], llc.log()["u_z"]] == pytest.approx(list(u), rel=1e-12)


def test_grid_class_alone():
    grid = GaussianRBFGrid(3, -1.0, 1.0, 0.5)
    assert len(grid) == 9
    assert grid(0.0, 1.0)[list(map(tuple, grid.centres)).index((0.0, 1.0))] == 1.0


# --------------------------------------------------------------------------- adaptation_guard
def _constant_disturbance_run(cfg: LLCConfig, d=(0.3, -0.3), T=30.0, dt=1e-3):
    """The command channel v = K v1 delta + d t (rate form: v' = K v1 delta' + d, a constant
    disturbance in the channel u drives, 0.3 rad/s^2 = 30 a_max) or v = K v1 delta + d t^2 / 2
    (slotine_li: v'' = K v1 delta'' + d, 0.3 rad/s^3), v_ref fixed, at 1 kHz (at 100 Hz the rate form's PD alone is unstable
    on this unlimited channel: docs/derivation.md, "LLC"). Returns the largest |a_hat_ij| seen,
    the final weights and the final error."""
    llc = AdaptiveLLC(cfg, K_NOM, V1)
    v_ref = (0.01, -0.005)
    delta = [v_ref[0] / (K_NOM * V1), v_ref[1] / (K_NOM * V1)]
    v = list(v_ref)
    biggest = 0.0
    for k in range(int(round(T / dt))):
        cmd = llc.step(LLCObservation(v_ref[0], v_ref[1], v[0], v[1], delta[0], delta[1]), dt)
        delta = [cmd.dy, cmd.dz]
        t = (k + 1) * dt
        w = t if cfg.form == "rate" else 0.5 * t * t
        v = [K_NOM * V1 * delta[i] + d[i] * w for i in range(2)]
        biggest = max(biggest, float(np.abs(llc._a).max()))
    return biggest, llc.weights, np.array(v) - v_ref


@pytest.mark.parametrize("form", ["rate", "slotine_li"])
def test_projection_keeps_every_weight_within_a_max(form):
    base = dict(form=form, gamma_reading="gain", a_max=0.01)
    big, _, e = _constant_disturbance_run(LLCConfig(adaptation_guard="off", **base))
    assert big > 2 * 0.01 and np.all(np.isfinite(e))              # unguarded, the weights go far past a_max
    big, w, e = _constant_disturbance_run(LLCConfig(adaptation_guard="projection", **base))
    assert big <= 0.01 and np.abs(w).max() == pytest.approx(0.01)  # ... projected, they stop at it
    assert np.all(np.isfinite(e)) and np.all(np.abs(e) < 0.01)


def test_freeze_no_update_while_limited_off_updates():
    obs = LLCObservation(0.01, 0.0, 0.006, 0.002, 0.0, 0.0, limited=True)
    for cfg in (LLCConfig(), LLCConfig(adaptation_guard="freeze")):
        llc = AdaptiveLLC(cfg, K_NOM, V1)
        for _ in range(50):
            llc.step(obs, DT)
        assert not llc.weights.any() and not llc.log()["adapting"]
        llc.step(dataclasses.replace(obs, limited=False), DT)
        assert llc.weights.all() and llc.log()["adapting"]
    for cfg in (LLCConfig(adaptation_guard="off"), LLCConfig(anti_windup=False),
                LLCConfig(adaptation_guard="projection")):
        llc = AdaptiveLLC(cfg, K_NOM, V1)
        llc.step(obs, DT)
        assert llc.weights.all() and llc.log()["adapting"]


def test_freeze_in_a_run_moves_only_on_unlimited_steps():
    cfg = LLCConfig(gamma_reading="gain")
    llc = AdaptiveLLC(cfg, K_NOM, V1)
    rng = np.random.default_rng(3)
    for k in range(500):
        lim = bool(rng.random() < 0.7)
        before = llc.weights
        llc.step(LLCObservation(0.01, -0.005, *rng.uniform(-0.02, 0.02, 2), 0.0, 0.0, lim), DT)
        assert np.array_equal(llc.weights, before) == lim


# --------------------------------------------------------------------------- closed loop, Case 2
# slotine_li with the paper's gains (what the search chose) and with the best matched ones
# (kp = Kpd lam, kd = Kpd + lam; benchmarks/study_llc_readings.py --search, docs/derivation.md, "LLC")
SLOTINE = {"form": "slotine_li"}
MATCHED = {"form": "slotine_li", "kp": 320.0, "kd": 42.0, "lam": 10.0}
READINGS = {
    "original": {},
    "gain": {"gamma_reading": "gain"},
    "slotine_li": SLOTINE,
    "slotine_li, gain": {**SLOTINE, "gamma_reading": "gain"},
    "slotine_li matched, gain": {**MATCHED, "gamma_reading": "gain"},
    "slotine_li, gain, grid, projection": {**SLOTINE, "gamma_reading": "gain", "rbf_layout": "grid",
                                           "adaptation_guard": "projection"},
    "grid": {"rbf_layout": "grid"},
    "guard off": {"adaptation_guard": "off"},
    "projection": {"adaptation_guard": "projection"},
    "projection, gain": {"adaptation_guard": "projection", "gamma_reading": "gain"},
}


@pytest.fixture(scope="module")
def case2_short():
    from pbn.config import load_config
    cfg = load_config(ROOT / "config/case2.yaml").with_overrides(dt=0.01)
    return dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, duration=30.0))


@pytest.mark.parametrize("name", list(READINGS))
def test_each_reading_closes_the_loop_on_case2(case2_short, name):
    from pbn.loop import run
    from pbn.metrics import compute_metrics
    cfg = dataclasses.replace(case2_short, llc=build(LLCConfig, {**to_dict(case2_short.llc), **READINGS[name]}, "llc"))
    result = run(cfg)
    assert all(np.all(np.isfinite(a)) for k, a in result.log.items() if a.dtype.kind == "f" and not k.startswith("est"))
    m = compute_metrics(result)
    assert m["bound_violations"] == 0
    assert m["position_error_mm"]["max"] < 2.0, m["position_error_mm"]      # initial error 2.8 mm
    assert m["position_error_mm"]["final"] < 0.5, m["position_error_mm"]
    assert max(m["command_error"]["max_vy"], m["command_error"]["max_vz"]) < 0.02


# --------------------------------------------------------------------------- discrete time at the tracker rate
@pytest.mark.parametrize("form, stable", [("rate", False), ("slotine_li", True)])
def test_paper_gains_at_100_hz_on_an_unlimited_channel(form, stable):
    # v = K v1 delta exactly, nothing limits the command, 100 Hz (sim.tracker_rate of the configs).
    # rate: the derivative term's per-step gain kd dt/(deriv_tau + dt) = 1.67 > 1 makes the
    # discrete loop unstable (spectral radius 1.20), so in the runs only the segments' slew limit
    # holds it; slotine_li with the same gains is stable (0.96). docs/derivation.md, "LLC".
    llc = AdaptiveLLC(LLCConfig(mode="pd", form=form), K_NOM, V1)
    cmds, _ = _feed_back(llc, lambda d: (K_NOM * V1 * d[0], K_NOM * V1 * d[1]), n=1000, delta0=(0.5, -0.5))
    e = K_NOM * V1 * cmds[-1] - np.array([0.01, -0.005])
    assert (np.abs(e).max() < 1e-6) == stable, e
