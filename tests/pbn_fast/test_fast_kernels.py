"""Each compiled kernel (pbn_fast.kernels) against the readable core it mirrors, on random states.

The cores are the source of truth: a change to one side without the other fails here. Agreement
is to round-off (the kernels repeat the cores' operations in order; numpy's exp and libm's differ
in the last bit on some machines, hence ~1e-12 rather than equality).
"""

from __future__ import annotations

import math
import random
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pbn.config import load_config
from pbn.loop import _tracker_sample
from pbn_allocator import AllocationProblem, AllocatorConfig, SegmentAllocator
from pbn_drivers.limits import LastLineLimits
from pbn_fast import kernels as K
from pbn_fast import layout as L
from pbn_fast.pack import pack_path, pack_terms, rbf_centres, _alloc, _gate, _hlc, _llc, _sim, tracker_uniforms
from pbn_hlc import PathFollowingHLC, TipPose
from pbn_hlc.path import helix_path, paper_path
from pbn_interfaces_py import rotations as rot
from pbn_interfaces_py.bounds import within_bounds
from pbn_interfaces_py.needle import B, NeedleParams, project
from pbn_llc import AdaptiveLLC, LLCConfig, LLCObservation
from pbn_llc.estimator import CommandEstimator, body_rates
from pbn_safety.config import SafetyConfig
from pbn_safety.gate import PoseGate
from pbn_sim import NeedlePlant
from pbn_sim.plant import kinematics, rk4_commands
from pbn_sim.tracker import TrackerModel

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
CFG = load_config(CONFIG_DIR / "case2.yaml")
PATH = paper_path(120.0)
TOL = 1e-12
BF = B.reshape(-1)

floats = lambda lo, hi: st.floats(lo, hi, allow_nan=False, allow_infinity=False)  # noqa: E731
angle = floats(-1.2, 1.2)
state = st.tuples(floats(-50, 150), floats(-20, 20), floats(-20, 20), floats(-0.5, 0.5), angle, angle)
offsets = st.tuples(*[floats(-5.0, 40.0)] * 4)
SETTINGS = settings(max_examples=150, deadline=None)


def close(a, b, tol=TOL):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.allclose(a, b, rtol=tol, atol=tol)


# ---------------------------------------------------------------- rotations, units, eq. (9)
@SETTINGS
@given(angle, angle, angle)
def test_rotations(phi, theta, psi):
    R = rot.rotation(phi, theta, psi)
    assert K.rotation(phi, theta, psi) == R
    assert K.euler_zyx(R) == rot.euler_zyx(R)
    q = rot.rotation_to_quaternion(R)
    assert K.rotation_to_quaternion(R) == q
    assert K.quaternion_to_rotation(q) == rot.quaternion_to_rotation(*q)


@settings(max_examples=2000, deadline=None)
@given(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6), st.integers(-40, 10))
def test_hypot_is_pythons(a, b, e):
    """math.hypot bit for bit (the HLC's saturation, the allocator's and LLC's limit tests)."""
    a, b = a * 10.0 ** e, b * 10.0 ** e
    assert K.hypot(a, b) == math.hypot(a, b)


@SETTINGS
@given(offsets, floats(1.0, 100.0))
def test_project(S, off):
    assert K.project(S, BF, off) == project(S, off)
    assert K.through_metres(S[0]) == (S[0] / 1000.0) * 1000.0


# ---------------------------------------------------------------- plant: eqs. (1), (10), (16)
@SETTINGS
@given(floats(0.0, 130.0), floats(0.1, 3.0))
def test_disturbance(t, scale):
    dist = replace(CFG.disturbance, scale=scale)
    assert close(K.disturbance(pack_terms(replace(CFG, disturbance=dist)), t), dist(t), 1e-15)


@SETTINGS
@given(floats(-1.5, 1.5), floats(-1.5, 1.5))
def test_efm_gain(dy, dz):
    efm = CFG.needle.efm
    assert close(K.gain_of_offset(efm.kmin, efm.kmax, dy, dz), efm.gain_of_offset(dy, dz), 1e-15)


@SETTINGS
@given(state, floats(-0.03, 0.03), floats(-0.03, 0.03), floats(0.1, 5.0))
def test_kinematics(x, vy, vz, v1):
    assert close(K.kinematics(x, v1, vy, vz), kinematics(x, v1, vy, vz))


@SETTINGS
@given(state, floats(-1.0, 1.0), floats(-1.0, 1.0), floats(0.0, 120.0), st.sampled_from([1e-4, 1e-3, 1e-2]))
def test_plant_step(x, dy, dz, t, h):
    plant = NeedlePlant(CFG.needle, CFG.disturbance)
    nd = CFG.needle
    got = K.plant_step(nd.v1, nd.kmin, nd.kmax, pack_terms(CFG), t, x, dy, dz, h)
    assert close(got, plant.step(t, x, dy, dz, h))


@SETTINGS
@given(state, floats(-0.03, 0.03), floats(-0.03, 0.03), st.sampled_from([1e-3, 1e-2]))
def test_rk4_commands(x, vy, vz, h):
    assert close(K.rk4_commands(x, 1.0, vy, vz, h), rk4_commands(x, 1.0, vy, vz, h))


# ---------------------------------------------------------------- path table, eq. (2)
@pytest.mark.parametrize("path", [PATH, helix_path(0.01, 0.02, 80.0, ds=0.25)], ids=["paper", "helix"])
@given(s=floats(-40.0, 160.0))
@SETTINGS
def test_path_lookup(path, s):
    p, R, k1, k2 = K.path_lookup(*pack_path(path), s)
    ep, eR, ek1, ek2 = path.lookup(s)
    assert close(p, ep) and close(R, eR) and close((k1, k2), (ek1, ek2))


# ---------------------------------------------------------------- HLC, eqs. (3)-(5)
@SETTINGS
@given(s=floats(-5.0, 125.0), err=st.tuples(floats(-3, 3), floats(-3, 3), floats(-3, 3), floats(-0.1, 0.1),
                                            floats(-0.1, 0.1), floats(-0.1, 0.1)),
       printed=st.booleans(), saturate=st.booleans(), kb=floats(0.05, 20.0),
       limit=st.sampled_from([0.0, 0.01, 0.05]))
def test_hlc_step(s, err, printed, saturate, kb, limit):
    hc = replace(CFG.hlc, printed_signs=printed, saturate=saturate, kb=kb, approach_limit=limit)
    cfg = replace(CFG, hlc=hc)
    fr = PATH.frame(s)
    p = tuple(fr.p + fr.R @ np.array(err[:3]))
    R = tuple((fr.R @ np.array(rot.rotation(*err[3:])).reshape(3, 3)).reshape(-1))
    hlc = PathFollowingHLC(hc, PATH, cfg.needle.v1, cfg.needle.kmax)
    hlc.reset(s)
    dt = 0.01
    cmd = hlc.step(TipPose(p, R), dt)
    vy, vz, sat, s_new, errs = K.hlc_step(_hlc(cfg), cfg.needle.v1, cfg.needle.kmax, *pack_path(PATH), s, p, R, dt)
    lg = hlc.log()
    assert close((vy, vz, s_new), (cmd.vy, cmd.vz, hlc.s)) and sat == cmd.saturated
    assert close(errs, [lg[k] for k in ("xe", "ye", "ze", "phi_e", "theta_e", "psi_e")])


# ---------------------------------------------------------------- LLC, eqs. (10)-(12)
@SETTINGS
@given(st.tuples(floats(-0.3, 0.3), floats(-0.3, 0.3), floats(-0.3, 0.3)), floats(1e-4, 0.05))
def test_body_rates(w, dt):
    Ra = rot.rotation(0.1, -0.2, 0.3)
    # Rb = Ra exp(dt [w]x), by the quaternion of the axis-angle
    th = math.sqrt(sum(v * v for v in w)) * dt
    ax = [v / (th / dt) for v in w] if th > 0 else [1.0, 0.0, 0.0]
    q = (ax[0] * math.sin(th / 2), ax[1] * math.sin(th / 2), ax[2] * math.sin(th / 2), math.cos(th / 2))
    D = np.array(rot.quaternion_to_rotation(*q)).reshape(3, 3)
    Rb = tuple((np.array(Ra).reshape(3, 3) @ D).reshape(-1))
    assert close(K.body_rates(Ra, Rb, dt), body_rates(Ra, Rb, dt), 1e-10)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), tau=st.sampled_from([0.0, 0.02]))
def test_command_estimator_sequence(seed, tau):
    rng = random.Random(seed)
    est, st_, R_prev = CommandEstimator(tau), np.zeros(5), np.zeros(9)
    t = 0.0
    for _ in range(30):
        t += rng.choice([0.01, 0.02, 0.0])
        R = rot.rotation(rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2))
        assert close(K.estimator_update(st_, R_prev, tau, t, R), est.update(t, R), 1e-10)


LLC_VARIANTS = [{}, {"mode": "pd"}, {"adaptation_guard": "off"}, {"adaptation_guard": "projection", "a_max": 1e-4},
                {"gamma_reading": "gain", "gamma": 0.5}, {"n_rbf": 7, "sigma": 0.02}, {"n_rbf": 128},
                {"form": "slotine_li"}, {"form": "slotine_li", "mode": "pd", "kp": 320.0, "kd": 42.0},
                {"rbf_layout": "grid"}, {"rbf_layout": "grid", "n_rbf_grid": 2, "adaptation_guard": "off"},
                {"rbf_layout": "grid", "n_rbf_grid": 11, "gamma_reading": "gain", "gamma": 0.5},
                {"rbf_layout": "grid", "form": "slotine_li", "adaptation_guard": "projection", "a_max": 1e-4}]


@pytest.mark.parametrize("variant", LLC_VARIANTS, ids=lambda v: ",".join(f"{k}={x}" for k, x in v.items()) or "default")
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_llc_sequence(variant, seed):
    """A sequence of LLC steps (state: the filtered e', the weights) against AdaptiveLLC."""
    c = LLCConfig(**{**{f: getattr(CFG.llc, f) for f in ("kp", "kd", "lam", "gamma")}, **variant})
    cfg = replace(CFG, llc=c)
    core = AdaptiveLLC(c, CFG.needle.efm.mean, CFG.needle.v1)
    lp, mu = _llc(cfg), rbf_centres(cfg)
    m = K.n_weights(lp, mu)
    st_, a, G = np.zeros(L.LLC_ST_LEN), np.zeros((2, m)), np.zeros((2, m))
    rng = random.Random(seed)
    for _ in range(40):
        o = LLCObservation(*(rng.uniform(-0.03, 0.03) for _ in range(4)), rng.uniform(-1, 1), rng.uniform(-1, 1),
                           rng.random() < 0.3)
        cmd = core.step(o, 0.01)
        got = K.llc_step(lp, st_, a, G, mu, o.vy_ref, o.vz_ref, o.vy, o.vz, o.dy, o.dz, o.limited, 0.01, CFG.needle.v1)
        assert close(got, (cmd.dy, cmd.dz))
    assert close(a, core.weights, 1e-12)


# ---------------------------------------------------------------- allocator, eqs. (8)-(9)
@settings(max_examples=300, deadline=None)
@given(d=st.tuples(floats(-60, 60), floats(-60, 60)), sp=offsets, neutral=floats(0.0, 35.0),
       w=st.tuples(*[floats(0.2, 5.0)] * 4), dt=st.sampled_from([1e-3, 1e-2, 1.0]))
def test_closed_form(d, sp, neutral, w, dt):
    ac = AllocatorConfig(neutral=neutral, weights=w, backend="closed_form")
    sol = SegmentAllocator(ac).solve(AllocationProblem(d, sp, dt))
    S, limited = K.closed_form(_alloc(replace(CFG, allocator=ac)), d[0], d[1], sp, dt)
    assert close(S, sol.S, 1e-13) and limited == sol.limited


@SETTINGS
@given(S=offsets, prev=offsets, dt=st.sampled_from([1e-3, 1e-2, 10.0]))
def test_bounds_and_last_line(S, prev, dt):
    lim = LastLineLimits(0.0, 35.0, 2.0)
    assert K.within_bounds(S, prev, dt, 0.0, 35.0, 2.0) == within_bounds(S, prev, dt, 0.0, 35.0, 2.0)
    ap = _alloc(CFG)
    assert K.last_line(ap, S, prev, dt) == (lim.apply(S, prev, dt)[0] or prev)


def test_last_line_holds_a_non_finite_command():
    prev = (1.0, 2.0, 3.0, 4.0)
    assert K.last_line(_alloc(CFG), (math.nan, 0.0, 0.0, 0.0), prev, 0.01) == prev


# ---------------------------------------------------------------- pose gate, tracker model
@SETTINGS
@given(p=st.tuples(floats(-60, 260), floats(-110, 110), floats(-5, 5)), q=st.tuples(*[floats(-1, 1)] * 4),
       jump=st.tuples(floats(-3, 3), floats(-3, 3), floats(-3, 3)))
def test_gate(p, q, jump):
    n = math.sqrt(sum(v * v for v in q))
    if n < 1e-3:
        return
    q = tuple(v / n * (1 + 1e-4 * jump[0]) for v in q)  # sometimes beyond quaternion_tol
    gate, ref, gp = PoseGate(SafetyConfig()), np.zeros(8), _gate(CFG)
    for pose in (p, tuple(a + b for a, b in zip(p, jump))):
        code, nq = K.gate_reason(gp, pose, q, ref)
        expect = gate.check(pose, q)
        if code == 2:  # within 1e-9 of a threshold: the kernel hands over; no decision to compare
            return
        assert (code == 1) == (expect is not None)
        if code == 0:
            K._gate_accept(ref, pose, q, nq)


def test_gauss_from_uniforms_is_random_gauss():
    r = random.Random(7)
    expect = [r.gauss(0.0, 1.0) for _ in range(101)]
    r2 = random.Random(7)
    u = np.array([r2.random() for _ in range(102)])
    z = K.gauss_from_uniforms(u)
    state = np.zeros(L.RNG_LEN)
    assert close(z[:101], expect, 1e-15) and [K.gauss(u, state) for _ in range(101)] == list(z[:101])


@pytest.mark.parametrize("seed", [0, 1, 99991, 2**32 - 1])
def test_tracker_uniforms_are_the_python_generators(seed):
    cfg = replace(CFG, sim=replace(CFG.sim, tracker_noise_mm=0.01, seed=seed))
    u = tracker_uniforms(cfg, 50)
    r = random.Random(seed)
    assert len(u) == 300 and list(u) == [r.random() for _ in range(300)]


TRACKERS = [{"tracker_noise_mm": 0.02, "tracker_noise_rad": 0.001, "seed": 3},
            {"tracker_bias_walk_mm": 0.01, "tracker_bias_walk_rad": 0.001, "seed": 4},
            {"tracker_noise_mm": 0.02, "tracker_bias_walk_mm": 0.01, "tracker_latency": 0.03, "seed": 5},
            {"tracker_latency": 0.02}, {},
            {"tracker_dropout": 0.3, "seed": 6}, {"tracker_dropout": 0.2, "tracker_noise_mm": 0.02, "seed": 7},
            {"tracker_dropout": 0.25, "tracker_noise_rad": 0.002, "tracker_bias_walk_mm": 0.01,
             "tracker_latency": 0.02, "seed": 8},
            {"tracker_five_dof": True}, {"tracker_five_dof": True, "tracker_noise_rad": 0.002, "seed": 9},
            {"tracker_five_dof": True, "tracker_dropout": 0.2, "tracker_noise_mm": 0.02, "tracker_noise_rad": 0.002,
             "tracker_bias_walk_rad": 0.001, "tracker_latency": 0.03, "seed": 10}]


@pytest.mark.parametrize("kw", TRACKERS, ids=lambda kw: ",".join(kw) or "perfect")
def test_tracker_sample_sequence(kw):
    """The samples of a run's first 60 control steps against pbn.loop._tracker_sample + TrackerModel."""
    cfg = replace(CFG, sim=replace(CFG.sim, **kw))
    tm, sp = TrackerModel(cfg.sim), _sim(cfg, PATH)
    u = tracker_uniforms(cfg, 60)
    state, hist, bias = np.zeros(L.RNG_LEN), np.zeros((int(sp[L.N_DELAY]) + 1, 12)), np.zeros(6)
    rt = np.zeros(L.ROLL_LEN)
    rng = random.Random(1)
    missing = 0
    for kc in range(60):
        x = (kc * 0.01, rng.uniform(-1, 1), rng.uniform(-1, 1), *(rng.uniform(-0.2, 0.2) for _ in range(3)))
        p, q, got = K._sample(sp, u, state, hist, bias, rt, kc, x)
        want = _tracker_sample(tm, x)
        present = got == L.SAMPLE_OK
        assert got != L.SAMPLE_BAD_FRAME and present == (want is not None), kc
        missing += want is None
        if present:
            assert close(p, want[0], 1e-12) and close(q, want[1], 1e-12)
    assert int(state[0]) <= len(u) and (missing > 5) == (cfg.sim.tracker_dropout > 0)


def test_needle_params_reach_the_kernel():
    """The parameter vectors carry the config's values where the kernels read them."""
    cfg = replace(CFG, needle=NeedleParams(v1=1.5, kmin=0.011, kmax=0.016, offset_ref=30.0))
    sp = _sim(cfg, PATH)
    assert (sp[L.V_V1], sp[L.V_KMIN], sp[L.V_KMAX], sp[L.V_OFF]) == (1.5, 0.011, 0.016, 30.0)
    assert _llc(cfg)[L.L_KNOM] == cfg.needle.efm.mean
