"""A RunConfig (and its ReferencePath) as the arrays the kernels take (pbn_fast.layout).

Every value is taken from the object the Python loop itself uses (the path's table, the
disturbance's precompiled terms, the LLC's RBF centres, the needle's B), so that both start
from the same doubles.
"""

from __future__ import annotations

import math
import random
import weakref
from dataclasses import dataclass

import numpy as np

from pbn.config import RunConfig
from pbn.loop import initial_state
from pbn_hlc import ReferencePath
from pbn_interfaces_py.needle import B as B_MATRIX
from pbn_llc.rbf import GaussianRBF, GaussianRBFGrid
from pbn_sim.tracker import TrackerModel
from pbn_tracking.five_dof import RollTransport

from . import layout as L
from .kernels import eskf_clear


@dataclass
class Packed:
    """One needle's kernel inputs."""

    sp: np.ndarray
    hp: np.ndarray
    lp: np.ndarray
    ap: np.ndarray
    gp: np.ndarray
    pp: np.ndarray
    P: np.ndarray
    R: np.ndarray
    K: np.ndarray
    terms: np.ndarray
    lay: np.ndarray  # the true plant's tissue layers (from_mm, scale), by depth
    mu: np.ndarray
    u: np.ndarray  # the tracker model's uniforms (random.Random(sim.seed).random(), in order)
    ep: np.ndarray        # the tip-state estimator (eskf_pack; zeros and empty when not enabled):
    est_st: np.ndarray    #   parameters, scalars (its counters at the end of the run),
    est_hist: np.ndarray  #   history ring,
    nisr: np.ndarray      #   NIS window
    n_ctrl: int


_TABLES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # path -> its packed table


def pack_path(path: ReferencePath) -> tuple[np.ndarray, ...]:
    """(pp, P (n, 3), R (n, 9), K (n, 2)): the table ReferencePath.lookup reads (packed once per path)."""
    got = _TABLES.get(path)
    if got is None:
        got = _TABLES[path] = _pack_path(path)
    return got


def _pack_path(path: ReferencePath) -> tuple[np.ndarray, ...]:
    pp = np.zeros(L.PP_LEN)
    pp[L.P_S0], pp[L.P_DS], pp[L.P_N] = path._s0, path._ds, path._n
    pp[L.P_SMIN], pp[L.P_SMAX] = path.s_min, path.s_max
    P = np.ascontiguousarray(path._p, dtype=float)
    R = np.ascontiguousarray(path._R, dtype=float)
    K = np.ascontiguousarray(path._k, dtype=float)
    return pp, P, R, K


def pack_terms(cfg: RunConfig) -> np.ndarray:
    """The disturbance's terms as Disturbance.__call__ reads them: (is_y, kind, amp * scale, omega, phase, t_start)."""
    fast = cfg.disturbance._fast  # the precompiled tuples of the Python hot loop itself
    return np.array(fast, dtype=float).reshape(len(fast), L.TERM_LEN)


def pack_layers(cfg: RunConfig) -> np.ndarray:
    """The true plant's layers as PlantConfig.curvature_scale reads them: (from_mm, scale) rows."""
    pc = cfg.plant
    return np.array([(d, sc) for d, sc in zip(pc._depths, pc._scales)], dtype=float).reshape(-1, L.LAY_LEN)


def rbf_centres(cfg: RunConfig) -> np.ndarray:
    """The LLC's RBF centres as AdaptiveLLC builds them: rows, the n_rbf centres; grid, the
    n_rbf_grid^2 centres' mu_y, then their mu_z."""
    c = cfg.llc
    if c.rbf_layout == "grid":
        mu = GaussianRBFGrid(c.n_rbf_grid, c.rbf_min, c.rbf_max, c.sigma).centres
        return np.ascontiguousarray(np.concatenate([mu[:, 0], mu[:, 1]]), dtype=float)
    return np.ascontiguousarray(GaussianRBF(c.n_rbf, c.rbf_min, c.rbf_max, c.sigma).centres, dtype=float)


def draws_per_step(cfg: RunConfig, tm: TrackerModel | None = None) -> int:
    """Gaussian draws of the tracker model per control step (pbn_sim.tracker: bias walk, then noise)."""
    tm = tm or TrackerModel(cfg.sim)
    if tm.perfect:
        return 0
    return 6 * tm.drifts + 6 * tm.noisy


_MT = np.random.RandomState(0)  # its state is set for each run (pack runs in one thread)


def tracker_uniforms(cfg: RunConfig, n_ctrl: int) -> np.ndarray:
    """The uniforms random.Random(sim.seed) gives its gauss() for the whole run: two per pair of
    draws (pbn_sim.tracker.TrackerModel draws only gauss() when there is no dropout). numpy's
    MT19937 from the Python generator's state: the same stream (random() is genrand_res53 in
    both), without a Python call per draw. With dropout, random() once per step first (the
    kernel reads them in the generator's order: kernels.uniform, gauss)."""
    n = (draws_per_step(cfg) + (cfg.sim.tracker_dropout > 0)) * n_ctrl  # (a dropout draws one, then none)
    if n == 0:
        return np.zeros(0)
    state = random.Random(cfg.sim.seed).getstate()[1]
    mt = _MT
    mt.set_state(("MT19937", np.array(state[:624], dtype=np.uint32), state[624]))
    return mt.random_sample(2 * ((n + 1) // 2))


def _sim(cfg: RunConfig, path: ReferencePath) -> np.ndarray:
    sc, nd = cfg.sim, cfg.needle
    tm = TrackerModel(sc)
    sp = np.zeros(L.SP_LEN)
    sp[L.V_V1], sp[L.V_KMIN], sp[L.V_KMAX], sp[L.V_OFF] = nd.v1, nd.kmin, nd.kmax, nd.offset_ref
    sp[L.S_DT], sp[L.S_DTC], sp[L.N_EVERY], sp[L.N_STEPS] = sc.dt, sc.control_period, sc.control_every, sc.steps
    sp[L.S_NCTRL] = -(-sc.steps // sc.control_every)
    sp[L.S_X0:L.S_X0 + 6] = initial_state(cfg, path)
    sp[L.S_S0:L.S_S0 + 4] = [float(v) for v in sc.initial_offsets]
    sp[L.B0:L.B0 + 8] = B_MATRIX.reshape(-1)
    sp[L.N_DELAY], sp[L.N_DRIFTS], sp[L.N_NOISY], sp[L.N_PERFECT] = (
        sc.tracker_delay_steps, tm.drifts, tm.noisy, tm.perfect)
    sp[L.T_NOISE_MM], sp[L.T_NOISE_RAD] = sc.tracker_noise_mm, sc.tracker_noise_rad
    sp[L.T_WALK_MM], sp[L.T_WALK_RAD] = sc.tracker_bias_walk_mm, sc.tracker_bias_walk_rad
    pc = cfg.plant
    true = pc.true_needle(nd)  # (raises ConfigError as pbn.loop.run does)
    sp[L.V_PKMIN], sp[L.V_PKMAX], sp[L.V_POFF] = true.kmin, true.kmax, true.offset_ref
    sp[L.V_PISO], sp[L.V_PKMEAN] = pc.efm_shape == "isotropic", true.efm.mean
    sp[L.T_DROPOUT], sp[L.S_EST] = sc.tracker_dropout, cfg.estimator.enabled
    sp[L.T_FIVE] = sc.tracker_five_dof
    sp[L.T_ROLL_REF:L.T_ROLL_REF + 3] = (tm.roll or RollTransport()).reference  # the model's own reference
    act = pc.actuator(sc.dt, sc.initial_offsets)
    sp[L.U_IDEAL], sp[L.U_ALPHA], sp[L.U_HALF], sp[L.U_DELAY] = act.ideal, act.alpha, act.half_play, act.delay_steps
    return sp


def _hlc(cfg: RunConfig) -> np.ndarray:
    c = cfg.hlc
    hp = np.zeros(L.HP_LEN)
    hp[L.H_KA], hp[L.H_KB], hp[L.H_KC], hp[L.H_D1], hp[L.H_D2] = c.ka, c.kb, c.kc, c.d1, c.d2
    hp[L.H_G] = c.c2 / c.c1
    hp[L.H_SY] = 1.0 if c.printed_signs else -1.0
    hp[L.H_PRINTED], hp[L.H_SATURATE] = c.printed_signs, c.saturate
    hp[L.H_LIMIT] = c.approach_limit
    return hp


def _llc(cfg: RunConfig) -> np.ndarray:
    c = cfg.llc
    lp = np.zeros(L.LP_LEN)
    lp[L.L_MODE] = L.MODES[c.mode]
    lp[L.L_KP], lp[L.L_KD], lp[L.L_GAMMA], lp[L.L_LAM] = c.kp, c.kd, c.gamma, c.lam
    lp[L.L_K] = -0.5 / (c.sigma ** 2)
    lp[L.L_DERIV_TAU], lp[L.L_EST_TAU] = c.deriv_tau, c.estimator_tau
    lp[L.L_GUARD] = L.GUARDS[guard_of(c)]
    lp[L.L_AMAX] = getattr(c, "a_max", math.inf)
    lp[L.L_GAIN_READING] = L.GAMMA_READINGS[getattr(c, "gamma_reading", "inverse")]
    lp[L.L_KNOM] = cfg.needle.efm.mean
    lp[L.L_FORM], lp[L.L_GRID] = L.FORMS[c.form], L.LAYOUTS[c.rbf_layout]
    return lp


def guard_of(llc) -> str:
    """The LLC's effective adaptation guard (LLCConfig.guard; anti_windup before it existed)."""
    g = getattr(llc, "guard", None)
    return g if g is not None else ("freeze" if llc.anti_windup else "off")


def _alloc(cfg: RunConfig) -> np.ndarray:
    a = cfg.allocator
    ap = np.zeros(L.AP_LEN)
    ap[L.A_BLO], ap[L.A_BUP], ap[L.A_RATE], ap[L.A_NEUTRAL] = a.b_lower, a.b_upper, a.rate_max, a.neutral
    ap[L.A_W0:L.A_W0 + 4] = a.weights
    return ap


def _gate(cfg: RunConfig) -> np.ndarray:
    s = cfg.safety
    gp = np.zeros(L.GP_LEN)
    gp[L.G_JUMP_MM], gp[L.G_JUMP_RAD], gp[L.G_QTOL] = s.max_jump_mm, s.max_jump_rad, s.quaternion_tol
    gp[L.G_WS_MIN:L.G_WS_MIN + 3] = s.workspace_min
    gp[L.G_WS_MAX:L.G_WS_MAX + 3] = s.workspace_max
    return gp


def pack(cfg: RunConfig, path: ReferencePath) -> Packed:
    """The kernel inputs of one run (call pbn_fast.supports first)."""
    sp = _sim(cfg, path)
    n_ctrl = int(sp[L.S_NCTRL])
    pp, P, R, K = pack_path(path)
    if cfg.estimator.enabled:
        ep, est_st, est_hist, nisr, _ = eskf_pack(cfg.estimator, cfg.needle, cfg.sim.control_period)
    else:
        ep, est_st, est_hist, nisr = NO_ESTIMATOR
    return Packed(sp, _hlc(cfg), _llc(cfg), _alloc(cfg), _gate(cfg), pp, P, R, K, pack_terms(cfg),
                  pack_layers(cfg), rbf_centres(cfg), tracker_uniforms(cfg, n_ctrl), ep, est_st.copy(), est_hist,
                  nisr, n_ctrl)


# the estimator's arrays of a run without it (run_one reads none of them)
NO_ESTIMATOR = (np.zeros(L.EP_LEN), np.zeros(L.ST_LEN), np.zeros((0, L.REC_LEN)), np.zeros(0, dtype=np.uint8))


# ======================================================================= tip-state estimator
def history_capacity(latency: float, period: float) -> int:
    """Rows of the history ring for lockstep at `period` s: the records from the one at or before
    t_k - latency to t_k, a split record per step among them, and slack."""
    return 2 * math.ceil(latency / period - 1e-9) + 8


def eskf_pack(cfg, needle, period: float):
    """(ep, st, hist, nisr, wk) of an EstimatorStepper(cfg, needle, ...) in lockstep at the control
    period `period` (s), every value taken from the objects the Python filter uses."""
    from pbn_estimator import gate, measurement, model
    from pbn_interfaces_py.needle import B

    dof = 5 if cfg.five_dof else 6
    ep = np.zeros(L.EP_LEN)
    r = measurement.noise(dof, cfg.sigma_p_mm, cfg.sigma_theta_rad)
    ep[L.E_DOF], ep[L.E_RP], ep[L.E_RT] = dof, r[0], r[3]
    ep[L.E_GATE], ep[L.E_LAT], ep[L.E_SPAN] = gate.threshold(cfg.gate_probability, dof), cfg.latency, cfg.history
    ep[L.E_Q:L.E_Q + 8] = model.process_noise(cfg.q_p, cfg.q_theta, cfg.q_f, 1.0)
    sd = [cfg.p0_p_mm] * 3 + [cfg.p0_theta_rad] * 3 + [cfg.p0_f] * 2
    if cfg.five_dof:
        sd[3] = cfg.p0_roll_rad
    ep[L.E_P0:L.E_P0 + 8] = np.square(sd)
    efm = needle.efm
    ep[L.E_KMIN], ep[L.E_KMAX], ep[L.E_V1], ep[L.E_OFF] = efm.kmin, efm.kmax, needle.v1, needle.offset_ref
    ep[L.E_B:L.E_B + 8] = np.asarray(B, dtype=float).reshape(-1)
    ep[L.E_BAND_LO], ep[L.E_BAND_HI] = gate.band(dof)
    st = np.zeros(L.ST_LEN)
    eskf_clear(st)
    hist = np.zeros((history_capacity(cfg.latency, period), L.REC_LEN))
    return ep, st, hist, np.zeros(cfg.nis_window, dtype=np.uint8), np.zeros(L.WK_LEN)
