"""Compiled twins (numba, no fastmath) of the in-process control chain, one @njit per equation.

Every kernel mirrors one readable core, operation for operation (the same order of floating
point operations, so that results agree to round-off), and is tested against it in
tests/pbn_fast: the core is the source of truth, this is its fast copy.

    disturbance        pbn_sim.disturbance.Disturbance.__call__          f(t) of eq. (10)
    gain_of_offset     pbn_interfaces_py.efm (EFM)                        eq. (16)
    kinematics         pbn_sim.plant.kinematics                           eq. (1)
    plant_step(_k)     pbn_sim.plant.NeedlePlant.step                     RK4 of eqs. (1), (10), (16)
    plant_gain         pbn_sim.plant.NeedlePlant.gain of PlantConfig.plant  the true K: scales, shape, layers
    layer_scale        pbn_sim.plant_config.PlantConfig.curvature_scale   tissue layers by depth
    actuator_step      pbn_sim.actuator.SegmentActuator.step              delay, lag, backlash
    rk4_commands       pbn_sim.plant.rk4_commands                         ideal inner loop
    path_lookup        pbn_hlc.path.ReferencePath.lookup                  the table of eq. (2)
    hlc_errors         pbn_hlc.hlc._errors                                {N} in {P}(s)
    hlc_step           pbn_hlc.hlc.PathFollowingHLC.step                  eqs. (3)-(5)
    body_rates         pbn_llc.estimator.body_rates                       realised v from poses
    llc_step           pbn_llc.llc.AdaptiveLLC.step                       eqs. (10)-(12), form, rbf_layout
    closed_form        pbn_allocator.allocator.SegmentAllocator._closed_form   eqs. (8)-(9)
    within_bounds      pbn_interfaces_py.bounds.within_bounds
    last_line          pbn_drivers.limits.LastLineLimits.apply            the sim's last line
    gate_reason        pbn_safety.gate.PoseGate._reason                   the pose gate
    rotation, euler_zyx, rotation_to_quaternion, quaternion_to_rotation   pbn_interfaces_py.rotations
    uniform, gauss     random.Random.random, gauss                        the tracker model's draws
    roll_frame         pbn_tracking.five_dof.RollTransport.frame          a 5-DOF sensor's roll (dot3: numpy's dot)
    dist3              math.dist (CPython 3.11, bit for bit)              est_err
    coefficients, so3_exp, so3_log, ..., eskf_step, eskf_on_pose, eskf_on_joints, eskf_summary
                       pbn_estimator (so3, model, measurement, eskf, stepper): the tip-state filter in
                       lockstep (its own docstring section below; layouts E_*, ST_*, R_*, W_* in layout.py)
    run_one            pbn.loop.run (_period, _integrate) + pbn.chain.StepChain (lockstep, with or
                       without the estimator)

All kernels live in this one file on purpose: numba's on-disk cache checks only the file of the
function it compiled, so a caller cached in one file would not see a change to a callee in
another (numba issue 6845). Units as in the cores: mm, rad, rad/s, s, 1/mm.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir as llvm_ir
from numba import njit, prange
from numba.core import types as nb_types
from numba.extending import intrinsic

from pbn_allocator.allocator import LIMIT_TOL_MM
from pbn_estimator.history import EPS_T
from pbn_estimator.so3 import SMALL
from pbn_interfaces_py.bounds import OFFSET_SLACK_MM, RATE_SLACK
from pbn_interfaces_py.units import MM_PER_M
from pbn_sim.plant import PITCH_LIMIT

from .layout import (
    A_BLO, A_BUP, A_NEUTRAL, A_RATE, A_W0, B0, D_KIND, D_OMEGA, D_PHASE, D_TSTART, D_AMP, D_ISY,
    G_JUMP_MM, G_JUMP_RAD, G_QTOL, G_WS_MAX, G_WS_MIN, H_D1, H_D2, H_G, H_KA, H_KB, H_KC, H_PRINTED,
    H_LIMIT, H_SATURATE, H_SY, GUARD_FREEZE, GUARD_PROJECTION, L_AMAX, L_DERIV_TAU, L_EST_TAU, L_GAIN_READING,
    L_FORM, L_GAMMA, L_GRID, L_GUARD, L_K, L_KD, L_KNOM, L_KP, L_LAM, LLC_ST_LEN, L_MODE, MODE_ADAPTIVE,
    MODE_IDEAL, N_DELAY, N_DRIFTS, N_EVERY, N_NOISY, N_PERFECT, N_STEPS, P_DS, P_N, P_S0, P_SMAX, P_SMIN,
    S_DT, S_DTC, S_NCTRL, S_S0, S_X0, T_NOISE_MM, T_NOISE_RAD, T_WALK_MM, T_WALK_RAD, U_ALPHA, U_DELAY,
    U_HALF, U_IDEAL, V_KMAX, V_OFF, V_PISO, V_PKMAX, V_PKMEAN, V_PKMIN, V_POFF, V_V1, Y_FROM, Y_SCALE,
    ST_BLOCKED, ST_ESTIMATOR, ST_FRAME, ST_GATE, ST_OK, ST_PITCH, RNG_LEN, S_EST, T_DROPOUT, T_FIVE, T_ROLL_REF,
    ROLL_LEN, SAMPLE_BAD_FRAME, SAMPLE_MISSING, SAMPLE_OK,
)

from .layout import (  # the tip-state estimator
    E_DOF, E_RP, E_RT, E_GATE, E_LAT, E_SPAN, E_Q, E_P0, E_KMIN, E_KMAX, E_V1, E_OFF, E_B, E_BAND_LO,
    E_BAND_HI, ST_INIT, ST_HEAD, ST_N, ST_U, ST_ACC, ST_NIS, ST_UPDATES, ST_REJ_GATE, ST_REJ_STALE,
    ST_PREDICTS, ST_PRED_ONLY, ST_STEPS, ST_REJ_POSES, ST_NIS_NEXT, ST_NIS_LEN, ST_NIS_IN, ST_PEND,
    ST_PEND_NS, ST_PEND_P, ST_PEND_Q, ST_LAST_NS, ST_ERR, ST_OUT_P, ST_OUT_PM, ST_OUT_Q, ST_OUT_V,
    ST_OUT_SD, R_T, R_P, R_R, R_F, R_C, R_U, R_M, R_ZP, R_ZR, W_X, W_Y, W_M, W_NU, W_W,
    W_S, W_SI, W_IKH, W_T, W_DX, WK_LEN, POSE_OK, POSE_MISSING, POSE_REJECTED, NO_POSE, ERR_FULL, ERR_MEAS,
    ERR_ORDER,
)

_R2 = 1.0 / math.sqrt(2.0)
_TWOPI = 2.0 * math.pi
GATE_MARGIN = 1e-9  # relative: a pose this close to a gate threshold is left to the Python path


# ===================================================================== rotations, units
@njit(cache=True)
def through_metres(v):
    """A length in mm as it comes back from a message in metres (pbn_interfaces_py.units)."""
    return (v / MM_PER_M) * MM_PER_M


@njit(cache=True)
def rotation(phi, theta, psi):
    """Row-major R = Rz(psi) Ry(theta) Rx(phi) (pbn_interfaces_py.rotations.rotation)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return (cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf,
            sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf,
            -st, ct * sf, ct * cf)


@njit(cache=True)
def euler_zyx(R):
    """(phi, theta, psi) of a row-major rotation (pbn_interfaces_py.rotations.euler_zyx)."""
    theta = -math.asin(max(-1.0, min(1.0, R[6])))
    return math.atan2(R[7], R[8]), theta, math.atan2(R[3], R[0])


@njit(cache=True)
def rotation_to_quaternion(R):
    """(x, y, z, w), Shepperd's method (pbn_interfaces_py.rotations.rotation_to_quaternion)."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = R
    tr = m00 + m11 + m22
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        return ((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s)
    if m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        return (0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    if m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        return ((m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s)
    s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
    return ((m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s)


@njit(cache=True)
def quaternion_to_rotation(q):
    """Row-major rotation of q = (x, y, z, w), normalised first (pbn_interfaces_py.rotations)."""
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return (1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y))


@njit(cache=True)
def project(S, B, offset_ref):
    """Dimensionless projected offset of segment offsets S (mm), eq. (9) (pbn_interfaces_py.needle.project);
    B: the 2x4 matrix as 8 floats, row-major."""
    s0, s1, s2, s3 = S
    return ((B[0] * s0 + B[1] * s1 + B[2] * s2 + B[3] * s3) / offset_ref,
            (B[4] * s0 + B[5] * s1 + B[6] * s2 + B[7] * s3) / offset_ref)


@njit(cache=True)
def _dl_split(x):
    """Veltkamp's split of x into hi + lo (Dekker 5.5, 5.6)."""
    t = x * 134217729.0
    hi = t - (t - x)
    return hi, x - hi


@njit(cache=True)
def _dl_mul(x, y):
    """x y exactly as hi + lo (Dekker 5.12)."""
    xh, xl = _dl_split(x)
    yh, yl = _dl_split(y)
    p = xh * yh
    q = xh * yl + xl * yh
    z = p + q
    return z, p - z + q + xl * yl


@njit(cache=True)
def _dl_sum(a, b):
    """a + b exactly as hi + lo, |a| >= |b|."""
    x = a + b
    return x, (a - x) + b


@njit(cache=True)
def hypot(a, b):
    """CPython 3.11's math.hypot of two finite floats, bit for bit (Modules/mathmodule.c,
    vector_norm: scaled, compensated, one differential correction); libm's hypot, what numba
    calls, differs in the last bit for ~0.6 % of arguments, and the cores use math.hypot."""
    a, b = abs(a), abs(b)
    mx = max(a, b)
    if math.isinf(mx) or mx == 0.0:
        return mx
    if math.isnan(a) or math.isnan(b):
        return math.nan
    e = math.frexp(mx)[1]
    if e < -1021:
        return math.hypot(a, b)  # (subnormal scale: never met by the cores' arguments)
    scale = math.ldexp(1.0, -e)
    return _compensated_norm(a, b, 0.0, scale)  # (a zero third term adds exactly nothing)


@njit(cache=True)
def dist3(p, q):
    """CPython 3.11's math.dist of two 3-vectors, bit for bit (Modules/mathmodule.c: vector_norm
    of |p - q|, as `hypot`)."""
    a, b, c = abs(p[0] - q[0]), abs(p[1] - q[1]), abs(p[2] - q[2])
    mx = 0.0
    for x in (a, b, c):
        if x > mx:
            mx = x
    if math.isinf(mx):
        return mx
    if math.isnan(a) or math.isnan(b) or math.isnan(c):
        return math.nan
    if mx == 0.0:
        return mx
    e = math.frexp(mx)[1]
    if e < -1021:
        return math.sqrt(a * a + b * b + c * c)  # (subnormal scale: never met by the cores' arguments)
    scale = math.ldexp(1.0, -e)
    return _compensated_norm(a, b, c, scale)


@njit(cache=True)
def _compensated_norm(a, b, c, scale):
    """sqrt(a^2 + b^2 + c^2) as CPython 3.11's vector_norm computes it from the scaled values:
    compensated sums of the squares, then one differential correction (shared by hypot, dist3)."""
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for x in (a * scale, b * scale, c * scale):
        ph, pl = _dl_mul(x, x)
        csum, sl = _dl_sum(csum, ph)
        frac1 += pl
        frac2 += sl
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    ph, pl = _dl_mul(-h, h)
    csum, sl = _dl_sum(csum, ph)
    frac1 += pl
    frac2 += sl
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    return h / scale


# ===================================================================== plant: eqs. (1), (10), (16)
@njit(cache=True)
def disturbance(terms, t):
    """(f_y, f_z) at t (s), 1/mm: the Sec. III-B terms of eq. (10) (pbn_sim.disturbance.Disturbance).

    terms: one row per term (is_y, kind 0 sin / 1 cos / 2 const / 3 ramp, amp * scale, omega, phase, t_start)."""
    fy = 0.0
    fz = 0.0
    for i in range(terms.shape[0]):
        if t < terms[i, D_TSTART]:
            continue
        kind, amp = terms[i, D_KIND], terms[i, D_AMP]
        if kind == 0.0:
            v = amp * math.sin(terms[i, D_OMEGA] * t + terms[i, D_PHASE])
        elif kind == 1.0:
            v = amp * math.cos(terms[i, D_OMEGA] * t + terms[i, D_PHASE])
        elif kind == 2.0:
            v = amp
        else:
            v = amp * t
        if terms[i, D_ISY] != 0.0:
            fy += v
        else:
            fz += v
    return fy, fz


@njit(cache=True)
def gain_of_offset(kmin, kmax, dy, dz):
    """EFM gradient K(theta_d) of eq. (16) for a projected offset (dy, dz), no trig (pbn_interfaces_py.efm)."""
    r2 = dy * dy + dz * dz
    if r2 <= 1e-300:
        return kmin
    s = 2.0 * dy * dz / r2
    return kmin + (kmax - kmin) * s * s


@njit(cache=True)
def kinematics(x, v1, vy, vz):
    """x' of (x, y, z, phi, theta, psi), eq. (1) with the roll of w_x = 0 (pbn_sim.plant.kinematics)."""
    th, ps, ph = x[4], x[5], x[3]
    cth, sth = math.cos(th), math.sin(th)
    cph, sph = math.cos(ph), math.sin(ph)
    a = vz * sph + vy * cph
    return (v1 * cth * math.cos(ps), v1 * cth * math.sin(ps), -v1 * sth,
            a * sth / cth, vz * cph - vy * sph, a / cth)


@njit(cache=True)
def _axpy(x, h, k):
    """x + h k for 6-tuples (the RK4 stages)."""
    return (x[0] + h * k[0], x[1] + h * k[1], x[2] + h * k[2], x[3] + h * k[3], x[4] + h * k[4], x[5] + h * k[5])


@njit(cache=True)
def _rk4_sum(x, h, k1, k2, k3, k4):
    c = h / 6.0
    return (x[0] + c * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            x[1] + c * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            x[2] + c * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
            x[3] + c * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
            x[4] + c * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
            x[5] + c * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]))


@njit(cache=True)
def plant_step(v1, kmin, kmax, terms, t, x, dy, dz, h):
    """One RK4 step of eqs. (1), (10), (16) from x at t, offsets (dy, dz) held, f at t, t+h/2, t+h
    (pbn_sim.plant.NeedlePlant.step of the model; the caller checks the pitch limit)."""
    fy, fz = disturbance(terms, t)
    return plant_step_k(v1, gain_of_offset(kmin, kmax, dy, dz), terms, t, x, dy, dz, h, fy, fz)


@njit(cache=True)
def plant_step_f0(v1, kmin, kmax, terms, t, x, dy, dz, h, fy, fz):
    """plant_step with f(t) = (fy, fz) given (NeedlePlant.step's f0)."""
    return plant_step_k(v1, gain_of_offset(kmin, kmax, dy, dz), terms, t, x, dy, dz, h, fy, fz)


@njit(cache=True)
def layer_scale(lay, depth):
    """The tissue layers' multiplier of K at insertion depth `depth` (mm), 1 before the first
    (pbn_sim.plant_config.PlantConfig.curvature_scale: bisect_right on the depths). lay: (n, 2)
    rows (from_mm, scale) by depth."""
    lo, hi = 0, lay.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if depth < lay[mid, Y_FROM]:
            hi = mid
        else:
            lo = mid + 1
    return lay[lo - 1, Y_SCALE] if lo else 1.0


@njit(cache=True)
def plant_gain(sp, lay, t, dy, dz):
    """The true plant's K (1/mm) of eq. (10) for offsets (dy, dz) at t (pbn_sim.plant.NeedlePlant.gain
    built by PlantConfig.plant): eq. (16) of the true Kmin, Kmax (efm_shape sin2) or their mean
    (isotropic), times the layer's scale at depth v1 t."""
    if sp[V_PISO] != 0.0:
        K = sp[V_PKMEAN]
    else:
        K = gain_of_offset(sp[V_PKMIN], sp[V_PKMAX], dy, dz)
    if lay.shape[0] == 0:
        return K
    return K * layer_scale(lay, sp[V_V1] * t)


@njit(cache=True)
def plant_step_k(v1, K, terms, t, x, dy, dz, h, fy, fz):
    """One RK4 step of NeedlePlant.step with its gradient K (NeedlePlant.gain at t) and f(t) = (fy, fz)."""
    k1 = kinematics(x, v1, (K + fy) * dy * v1, (K + fz) * dz * v1)
    fy, fz = disturbance(terms, t + 0.5 * h)
    vy, vz = (K + fy) * dy * v1, (K + fz) * dz * v1
    k2 = kinematics(_axpy(x, 0.5 * h, k1), v1, vy, vz)
    k3 = kinematics(_axpy(x, 0.5 * h, k2), v1, vy, vz)
    fy, fz = disturbance(terms, t + h)
    k4 = kinematics(_axpy(x, h, k3), v1, (K + fy) * dy * v1, (K + fz) * dz * v1)
    return _rk4_sum(x, h, k1, k2, k3, k4)


@njit(cache=True)
def rk4_commands(x, v1, vy, vz, h):
    """One RK4 step of eq. (1) with the commands held: llc.mode ideal (pbn_sim.plant.rk4_commands)."""
    k1 = kinematics(x, v1, vy, vz)
    k2 = kinematics(_axpy(x, 0.5 * h, k1), v1, vy, vz)
    k3 = kinematics(_axpy(x, 0.5 * h, k2), v1, vy, vz)
    k4 = kinematics(_axpy(x, h, k3), v1, vy, vz)
    return _rk4_sum(x, h, k1, k2, k3, k4)


# ===================================================================== the segments' actuator
@njit(cache=True)
def actuator_step(sp, line, act, targets):
    """The offsets (mm) the segments hold at the end of one plant step toward `targets`
    (pbn_sim.actuator.SegmentActuator.step: delay, first-order lag, backlash). line: (n, 4) the
    delay line (n = its steps, >= 1 row), act: [next row of the line, drive (4), offsets (4)],
    both in place (actuator_reset)."""
    if sp[U_IDEAL] != 0.0:
        return targets
    u = targets
    if int(sp[U_DELAY]) > 0:  # _delayed: append the targets, pop the oldest
        i = int(act[0])
        row = line[i]
        u = (row[0], row[1], row[2], row[3])
        row[0], row[1], row[2], row[3] = targets
        act[0] = (i + 1) % int(sp[U_DELAY])
    a = sp[U_ALPHA]
    if a < 1.0:
        u = (act[1] + a * (u[0] - act[1]), act[2] + a * (u[1] - act[2]),
             act[3] + a * (u[2] - act[3]), act[4] + a * (u[3] - act[4]))
    act[1], act[2], act[3], act[4] = u
    b = sp[U_HALF]
    if b > 0.0:
        u = (min(max(act[5], u[0] - b), u[0] + b), min(max(act[6], u[1] - b), u[1] + b),
             min(max(act[7], u[2] - b), u[2] + b), min(max(act[8], u[3] - b), u[3] + b))
    act[5], act[6], act[7], act[8] = u
    return u


@njit(cache=True)
def actuator_reset(line, act, S):
    """Every segment at rest at S (mm), the delay line full of it (SegmentActuator.reset)."""
    for i in range(line.shape[0]):
        for j in range(4):
            line[i, j] = S[j]
    act[0] = 0.0
    for j in range(4):
        act[1 + j] = S[j]
        act[5 + j] = S[j]


# ===================================================================== reference path: eq. (2)
@njit(cache=True)
def path_lookup(pp, P, R, K, s):
    """(p, R row-major, k1, k2) at arc length s (mm), clamped to the table: cubic Hermite p,
    re-orthonormalised linear frame (pbn_hlc.path.ReferencePath.lookup). pp: the path's scalars
    (P_S0, P_DS, P_N, ...); P (n, 3), R (n, 9), K (n, 2): the table."""
    s0, h, n = pp[P_S0], pp[P_DS], int(pp[P_N])
    u = (s - s0) / h
    if u <= 0.0:
        i, u = 0, 0.0
    elif u >= n - 1:
        i, u = n - 2, 1.0
    else:
        i = int(u)
        u -= i
    u2, u3 = u * u, u * u * u
    h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, (u3 - 2 * u2 + u) * h, -2 * u3 + 3 * u2, (u3 - u2) * h
    j = i + 1
    p = (h00 * P[i, 0] + h10 * R[i, 0] + h01 * P[j, 0] + h11 * R[j, 0],
         h00 * P[i, 1] + h10 * R[i, 3] + h01 * P[j, 1] + h11 * R[j, 3],
         h00 * P[i, 2] + h10 * R[i, 6] + h01 * P[j, 2] + h11 * R[j, 6])
    w = 1.0 - u
    tx, ty, tz = w * R[i, 0] + u * R[j, 0], w * R[i, 3] + u * R[j, 3], w * R[i, 6] + u * R[j, 6]
    ax, ay, az = w * R[i, 1] + u * R[j, 1], w * R[i, 4] + u * R[j, 4], w * R[i, 7] + u * R[j, 7]
    nn = 1.0 / math.sqrt(tx * tx + ty * ty + tz * tz)
    tx, ty, tz = tx * nn, ty * nn, tz * nn
    d = ax * tx + ay * ty + az * tz
    ax, ay, az = ax - d * tx, ay - d * ty, az - d * tz
    nn = 1.0 / math.sqrt(ax * ax + ay * ay + az * az)
    ax, ay, az = ax * nn, ay * nn, az * nn
    bx, by, bz = ty * az - tz * ay, tz * ax - tx * az, tx * ay - ty * ax
    return (p, (tx, ax, bx, ty, ay, by, tz, az, bz),
            w * K[i, 0] + u * K[j, 0], w * K[i, 1] + u * K[j, 1])


# ===================================================================== HLC: eqs. (3)-(5)
@njit(cache=True)
def hlc_errors(p, R, p_p, P):
    """(x_e, y_e, z_e, phi_e, theta_e, psi_e): R_P^T (p_N - p_P) and ZYX angles of R_P^T R_N (pbn_hlc.hlc._errors)."""
    dx, dy, dz = p[0] - p_p[0], p[1] - p_p[1], p[2] - p_p[2]
    xe = P[0] * dx + P[3] * dy + P[6] * dz
    ye = P[1] * dx + P[4] * dy + P[7] * dz
    ze = P[2] * dx + P[5] * dy + P[8] * dz
    N = R
    e00 = P[0] * N[0] + P[3] * N[3] + P[6] * N[6]
    e10 = P[1] * N[0] + P[4] * N[3] + P[7] * N[6]
    e20 = P[2] * N[0] + P[5] * N[3] + P[8] * N[6]
    e21 = P[2] * N[1] + P[5] * N[4] + P[8] * N[7]
    e22 = P[2] * N[2] + P[5] * N[5] + P[8] * N[8]
    the = -math.asin(max(-1.0, min(1.0, e20)))
    return xe, ye, ze, math.atan2(e21, e22), the, math.atan2(e10, e00)


@njit(cache=True)
def sin_diff_ratio(a, b):
    """(sin a - sin b) / (a - b), continuous at a = b (pbn_hlc.hlc._sin_diff_ratio)."""
    h = 0.5 * (a - b)
    if abs(h) < 1e-8:
        return math.cos(a)
    return math.cos(0.5 * (a + b)) * math.sin(h) / h


@njit(cache=True)
def _approach(e, d, sdot_k_xe, v1_term):
    """rho = asin(e / (|e| + d)) of eq. (3) and its time derivative for e' = -sdot k x_e + v1_term."""
    q = abs(e) + d
    g = e / q
    e_dot = -sdot_k_xe + v1_term
    return math.asin(g), d / (q * q * math.sqrt(1.0 - g * g)) * e_dot


@njit(cache=True)
def _bounded(u, angle, rho, cross, k, limit):
    """One channel's command with its approach heading rho + cross / k bounded (pbn_hlc.hlc._bounded)."""
    if limit <= 0.0:
        return u
    target = rho + cross / k
    if abs(target) <= limit:
        return u
    return -k * (angle - math.copysign(limit, target))


@njit(cache=True)
def hlc_step(hp, v1, kmax, pp, P, R, K, s, p, Rn, dt):
    """Commands (v_y, v_z) rad/s of eqs. (3)-(5) for the tip pose (p mm, Rn row-major), and s
    advanced by eq. (4) (pbn_hlc.hlc.PathFollowingHLC.step). hp: the HLC's scalars (H_*).
    Returns (vy, vz, saturated, s_new, errors)."""
    p_p, R_p, k1, k2 = path_lookup(pp, P, R, K, s)
    err = hlc_errors(p, Rn, p_p, R_p)
    xe, ye, ze, phe, the, pse = err
    cth, sth = math.cos(the), math.sin(the)
    cps, sps = math.cos(pse), math.sin(pse)
    sdot = hp[H_KA] * xe + v1 * cth * cps                                  # eq. (4)
    sy, g = hp[H_SY], hp[H_G]
    rho_t, rho_t_dot = _approach(ze, hp[H_D1], sdot * k2 * xe, -v1 * sth)
    rho_p, rho_p_dot = _approach(ye, hp[H_D2], sdot * k1 * xe, v1 * cth * sps)
    rho_p, rho_p_dot = sy * rho_p, sy * rho_p_dot
    et, ep = the - rho_t, pse - rho_p
    cross_t = g * ze * v1 * sin_diff_ratio(the, rho_t)
    u_t = _bounded(-hp[H_KB] * et + cross_t + rho_t_dot, the, rho_t, cross_t, hp[H_KB], hp[H_LIMIT])
    cross = 1.0 if hp[H_PRINTED] != 0.0 else cth
    cross_p = sy * g * ye * v1 * cross * sin_diff_ratio(pse, rho_p)
    u_p = _bounded(-hp[H_KC] * ep + cross_p + rho_p_dot, pse, rho_p, cross_p, hp[H_KC], hp[H_LIMIT])
    cf, sf = math.cos(phe), math.sin(phe)                                  # eq. (5), exact form
    wy = cf * u_t + sf * u_p * cth
    wz = -sf * u_t + cf * u_p * cth
    ox = sdot * (-k2 * R_p[1] + k1 * R_p[2])
    oy = sdot * (-k2 * R_p[4] + k1 * R_p[5])
    oz = sdot * (-k2 * R_p[7] + k1 * R_p[8])
    vz = wy + Rn[1] * ox + Rn[4] * oy + Rn[7] * oz
    vy = wz + Rn[2] * ox + Rn[5] * oy + Rn[8] * oz
    saturated = False
    if hp[H_SATURATE] != 0.0:
        vmax = kmax * v1
        nv = hypot(vy, vz)
        if nv > vmax:
            vy, vz, saturated = vy * vmax / nv, vz * vmax / nv, True
    s_new = min(max(s + sdot * dt, pp[P_SMIN]), pp[P_SMAX])
    return vy, vz, saturated, s_new, err


# ===================================================================== LLC: eqs. (10)-(12)
@njit(cache=True)
def body_rates(Ra, Rb, dt):
    """(omega_x, omega_y, omega_z) rad/s of the rotation from Ra to Rb over dt (pbn_llc.estimator.body_rates)."""
    m12 = Ra[1] * Rb[2] + Ra[4] * Rb[5] + Ra[7] * Rb[8]
    m21 = Ra[2] * Rb[1] + Ra[5] * Rb[4] + Ra[8] * Rb[7]
    m20 = Ra[2] * Rb[0] + Ra[5] * Rb[3] + Ra[8] * Rb[6]
    m02 = Ra[0] * Rb[2] + Ra[3] * Rb[5] + Ra[6] * Rb[8]
    m01 = Ra[0] * Rb[1] + Ra[3] * Rb[4] + Ra[6] * Rb[7]
    m10 = Ra[1] * Rb[0] + Ra[4] * Rb[3] + Ra[7] * Rb[6]
    tr = ((Ra[0] * Rb[0] + Ra[3] * Rb[3] + Ra[6] * Rb[6]) + (Ra[1] * Rb[1] + Ra[4] * Rb[4] + Ra[7] * Rb[7])
          + (Ra[2] * Rb[2] + Ra[5] * Rb[5] + Ra[8] * Rb[8]))
    wx, wy, wz = 0.5 * (m21 - m12), 0.5 * (m02 - m20), 0.5 * (m10 - m01)
    s = math.sqrt(wx * wx + wy * wy + wz * wz)
    angle = math.atan2(s, 0.5 * (tr - 1.0))
    scale = angle / s if s > 1e-12 else 1.0
    return wx * scale / dt, wy * scale / dt, wz * scale / dt


@njit(cache=True)
def estimator_update(est, R_prev, tau, t, R):
    """The realised (v_y, v_z) from the tracker orientation R at t (pbn_llc.estimator.CommandEstimator.update).

    est: [has_prev, t_prev, vy, vz, valid], updated in place; R_prev: the previous R (9 floats), in place."""
    if est[0] != 0.0 and t > est[1]:
        h = t - est[1]
        Ra = (R_prev[0], R_prev[1], R_prev[2], R_prev[3], R_prev[4], R_prev[5], R_prev[6], R_prev[7], R_prev[8])
        _, wy, wz = body_rates(Ra, R, h)
        if tau > 0 and est[4] != 0.0:
            a = h / (tau + h)
            wz, wy = est[2] + a * (wz - est[2]), est[3] + a * (wy - est[3])
        est[2], est[3], est[4] = wz, wy, 1.0
    for i in range(9):
        R_prev[i] = R[i]
    est[0], est[1] = 1.0, t
    return est[2], est[3]


MAX_RBF = 128  # numpy sums at most this many terms in one block (beyond, it halves: not mirrored here)


@njit(cache=True)
def pairwise_dot(g, a, n):
    """sum_j g[j] a[j] over j < n <= MAX_RBF, summed as numpy's pairwise summation sums the
    products (np.add.reduce of G * a_hat in AdaptiveLLC: 8 partial sums per block of <= 128),
    without storing them. (No recursion for longer rows: numba cannot cache recursive functions.)"""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += g[i] * a[i]
        return res
    r0, r1, r2, r3 = g[0] * a[0], g[1] * a[1], g[2] * a[2], g[3] * a[3]
    r4, r5, r6, r7 = g[4] * a[4], g[5] * a[5], g[6] * a[6], g[7] * a[7]
    i = 8
    while i < n - (n % 8):
        r0 += g[i] * a[i]
        r1 += g[i + 1] * a[i + 1]
        r2 += g[i + 2] * a[i + 2]
        r3 += g[i + 3] * a[i + 3]
        r4 += g[i + 4] * a[i + 4]
        r5 += g[i + 5] * a[i + 5]
        r6 += g[i + 6] * a[i + 6]
        r7 += g[i + 7] * a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += g[i] * a[i]
        i += 1
    return res


@njit(cache=True)
def _rbf_sum(G, a, mu, k, v):
    """Fills G with g(v) of eq. (11) (exp(k (v - mu)^2)) and returns Y a_hat for one channel,
    the products summed as numpy sums them (G: the channel's row of g, a: its weights)."""
    m = mu.shape[0]
    for j in range(m):
        d = v - mu[j]
        G[j] = math.exp(k * d * d)
    return pairwise_dot(G, a, m)


@njit(cache=True)
def _grid_sum(G, a, mu, k, vy, vz):
    """rbf_layout grid: fills both rows of G with the one g(v) over v = (v_y, v_z) (exp(k |v - mu|^2),
    AdaptiveLLC.regressor) and returns Y a_hat (the products summed as numpy sums them). mu: the
    n^2 centres' mu_y, then their mu_z."""
    m = G.shape[1]
    for j in range(m):
        d0, d1 = vy - mu[j], vz - mu[m + j]
        g = math.exp(k * (d0 * d0 + d1 * d1))
        G[0, j] = g
        G[1, j] = g
    return pairwise_dot(G[0], a[0], m), pairwise_dot(G[1], a[1], m)


@njit(cache=True)
def n_weights(lp, mu):
    """Weights per channel (the columns of a_hat and G): n_rbf (rows) or n_rbf_grid^2 (grid)."""
    return mu.shape[0] // 2 if lp[L_GRID] != 0.0 else mu.shape[0]


@njit(cache=True)
def _adapt(lp, a, G, sy, sz, dt):
    """Eq. (12), an Euler step: a_hat -= rate g s with rate dt / gamma (gamma_reading inverse) or
    dt gamma (gain); the projection guard then clips each weight to [-a_max, a_max] (AdaptiveLLC._adapt)."""
    c = dt / lp[L_GAMMA] if lp[L_GAIN_READING] == 0.0 else dt * lp[L_GAMMA]
    cy, cz = c * sy, c * sz
    amax = lp[L_AMAX]
    for j in range(a.shape[1]):
        a[0, j] -= cy * G[0, j]
        a[1, j] -= cz * G[1, j]
        if lp[L_GUARD] == GUARD_PROJECTION:
            a[0, j] = min(max(a[0, j], -amax), amax)
            a[1, j] = min(max(a[1, j], -amax), amax)


@njit(cache=True)
def llc_step(lp, st, a, G, mu, vy_ref, vz_ref, vy, vz, dy, dz, limited, dt, v1):
    """One LLC period (pbn_llc.llc.AdaptiveLLC.step): PD on e = v - v_ref with the low-passed e',
    the RBF term Y a_hat of eq. (11) (rbf_layout rows or grid), the update of eq. (12) (frozen
    while `limited` under the freeze guard), and the command (AdaptiveLLC._command): form rate,
    delta_cmd = delta_realised + u dt / (K v1) (eq. 7 inverted); slotine_li, the command-rate state
    r += u dt / (K v1) (back-calculated from the realised rate while limited) and
    delta_cmd = delta_realised + r dt. lp: the LLC's scalars (L_*); st: LLC_ST_LEN floats in place;
    a, G: (2, n_weights) weights and regressor, in place. Returns the command (dy, dz)."""
    ey, ez = vy - vy_ref, vz - vz_ref
    if st[0] != 0.0 and dt > 0:
        alpha = dt / (lp[L_DERIV_TAU] + dt)
        st[3] += alpha * ((ey - st[1]) / dt - st[3])
        st[4] += alpha * ((ez - st[2]) / dt - st[4])
    st[0], st[1], st[2] = 1.0, ey, ez
    lam = lp[L_LAM]
    sy, sz = st[3] + lam * ey, st[4] + lam * ez
    uy = -lp[L_KP] * ey - lp[L_KD] * st[3]
    uz = -lp[L_KP] * ez - lp[L_KD] * st[4]
    if lp[L_MODE] == MODE_ADAPTIVE:
        if lp[L_GRID] != 0.0:
            ya, za = _grid_sum(G, a, mu, lp[L_K], vy, vz)
            uy += ya
            uz += za
        else:
            uy += _rbf_sum(G[0], a[0], mu, lp[L_K], vy)
            uz += _rbf_sum(G[1], a[1], mu, lp[L_K], vz)
        if not (lp[L_GUARD] == GUARD_FREEZE and limited):
            _adapt(lp, a, G, sy, sz, dt)
    scale = dt / (lp[L_KNOM] * v1)
    if lp[L_FORM] == 0.0:
        return dy + uy * scale, dz + uz * scale
    ry, rz = st[5], st[6]
    if limited and st[7] != 0.0 and dt > 0:  # back-calculation: the realised rate
        ry, rz = (dy - st[8]) / dt, (dz - st[9]) / dt
    st[5], st[6] = ry + uy * scale, rz + uz * scale
    st[7], st[8], st[9] = 1.0, dy, dz
    return dy + st[5] * dt, dz + st[6] * dt


# ===================================================================== allocator: eqs. (8)-(9)
@njit(cache=True)
def _seg_box(ap, sp_i, r):
    """One segment's bounds (lo, hi) in mm of the offset box and the rate budget r (SegmentAllocator.box)."""
    a, b = max(ap[A_BLO], sp_i - r), min(ap[A_BUP], sp_i + r)
    if a > b:  # beyond the bounds: move back at full rate
        a = b = sp_i - r if sp_i > ap[A_BUP] else sp_i + r
    return a, b


@njit(cache=True)
def _pair(loi, hii, loj, hij, wi, wj, n0, t):
    """S_i - S_j = t clipped to the boxes, the common mode at the weighted neutral:
    (S_i, S_j, whether t was reached)."""
    tc = min(max(t, loi - hij), hii - loj)
    sj = n0 - wi * tc / (wi + wj)
    sj = min(max(sj, max(loj, loi - tc)), min(hij, hii - tc))
    return sj + tc, sj, not abs(tc - t) > 1e-12


@njit(cache=True)
def closed_form(ap, d0, d1, sp, dt):
    """The exact minimiser of eq. (8) s.t. B S = d (eq. 9) in the offset and rate box, or the
    closest feasible S (SegmentAllocator._closed_form + _finish). d (mm), sp: S_prev (mm).
    Returns (S as a 4-tuple, limited)."""
    r = ap[A_RATE] * dt
    lo0, hi0 = _seg_box(ap, sp[0], r)
    lo1, hi1 = _seg_box(ap, sp[1], r)
    lo2, hi2 = _seg_box(ap, sp[2], r)
    lo3, hi3 = _seg_box(ap, sp[3], r)
    ta, tb = (d0 + d1) * _R2, (d1 - d0) * _R2
    w0, w1, w2, w3, n0 = ap[A_W0], ap[A_W0 + 1], ap[A_W0 + 2], ap[A_W0 + 3], ap[A_NEUTRAL]
    s0, s2, fa = _pair(lo0, hi0, lo2, hi2, w0, w2, n0, ta)
    s1, s3, fb = _pair(lo1, hi1, lo3, hi3, w1, w3, n0, tb)
    S = (min(max(s0, lo0), hi0), min(max(s1, lo1), hi1), min(max(s2, lo2), hi2), min(max(s3, lo3), hi3))
    feasible = fa and fb
    da0 = _R2 * (S[0] - S[1] - S[2] + S[3])
    da1 = _R2 * (S[0] + S[1] - S[2] - S[3])
    if feasible and hypot(da0 - d0, da1 - d1) > 1e-9:
        feasible = False
    return S, not feasible


@njit(cache=True)
def within_bounds(S, S_prev, dt, b_lower, b_upper, rate_max):
    """S finite, in the offset box and within rate_max dt of S_prev, to the slack (pbn_interfaces_py.bounds)."""
    budget = rate_max * max(dt, 0.0) * (1 + RATE_SLACK) + OFFSET_SLACK_MM
    for i in range(4):
        x = S[i]
        if not (math.isfinite(x) and b_lower - OFFSET_SLACK_MM <= x <= b_upper + OFFSET_SLACK_MM
                and abs(x - S_prev[i]) <= budget):
            return False
    return True


@njit(cache=True)
def last_line(ap, S_cmd, S_last, dt):
    """The sim's last-line limits (pbn_drivers.limits.LastLineLimits.apply with the allocator's
    bounds); a non-finite command holds S_last (the loop's `or S`)."""
    for i in range(4):
        if not math.isfinite(S_cmd[i]):
            return S_last
    if within_bounds(S_cmd, S_last, dt, ap[A_BLO], ap[A_BUP], ap[A_RATE]):
        return S_cmd
    step = ap[A_RATE] * max(dt, 0.0)
    lo, hi = ap[A_BLO], ap[A_BUP]
    return (min(max(min(max(S_cmd[0], S_last[0] - step), S_last[0] + step), lo), hi),
            min(max(min(max(S_cmd[1], S_last[1] - step), S_last[1] + step), lo), hi),
            min(max(min(max(S_cmd[2], S_last[2] - step), S_last[2] + step), lo), hi),
            min(max(min(max(S_cmd[3], S_last[3] - step), S_last[3] + step), lo), hi))


# ===================================================================== tracker model, pose gate
@njit(cache=True)
def gauss_from_uniforms(u):
    """The standard normal draws random.Random.gauss makes of its uniforms u (pairs: 2 pi u[2i],
    sqrt(-2 log(1 - u[2i+1])); cos first, then sin)."""
    n = u.shape[0] // 2
    z = np.empty(2 * n)
    for i in range(n):
        x2pi = u[2 * i] * _TWOPI
        g2rad = math.sqrt(-2.0 * math.log(1.0 - u[2 * i + 1]))
        z[2 * i] = math.cos(x2pi) * g2rad
        z[2 * i + 1] = math.sin(x2pi) * g2rad
    return z


@njit(cache=True)
def uniform(u, state):
    """The next random.Random.random() of the uniforms u (the tracker's dropout draw; it leaves
    gauss's cached value alone, as random.Random does). state: RNG_LEN floats (`gauss`)."""
    i = int(state[0])
    state[0] = i + 1
    return u[i]


@njit(cache=True)
def gauss(u, state):
    """The next standard normal draw random.Random.gauss makes of the uniforms u (as
    gauss_from_uniforms, one pair of uniforms per two draws, the second cached). state:
    [index of the next uniform, the second draw cached (0/1), its value], in place."""
    if state[1] != 0.0:
        state[1] = 0.0
        return state[2]
    i = int(state[0])
    state[0] = i + 2
    x2pi = u[i] * _TWOPI
    g2rad = math.sqrt(-2.0 * math.log(1.0 - u[i + 1]))
    state[1], state[2] = 1.0, math.sin(x2pi) * g2rad
    return math.cos(x2pi) * g2rad


@njit(cache=True)
def tracker_perturb(tp, u, state, bias, p, R):
    """The tracker model's bias walk and white noise (pbn_sim.tracker.TrackerModel._walk_bias,
    _perturb) on the delayed sample (p, R), drawing in order from the uniforms u (state: see
    `gauss`); bias in place. Returns (p, R)."""
    if tp[N_DRIFTS] != 0.0:
        sq = math.sqrt(tp[S_DTC])
        s_mm, s_rad = tp[T_WALK_MM] * sq, tp[T_WALK_RAD] * sq
        for i in range(6):
            bias[i] = bias[i] + (0.0 + gauss(u, state) * (s_mm if i < 3 else s_rad))
    ang = euler_zyx(R)
    if tp[N_NOISY] != 0.0:
        s_mm, s_rad = tp[T_NOISE_MM], tp[T_NOISE_RAD]
        g0 = gauss(u, state)
        g1 = gauss(u, state)
        g2 = gauss(u, state)
        p = (p[0] + bias[0] + (0.0 + g0 * s_mm), p[1] + bias[1] + (0.0 + g1 * s_mm), p[2] + bias[2] + (0.0 + g2 * s_mm))
        g3 = gauss(u, state)
        g4 = gauss(u, state)
        g5 = gauss(u, state)
        ang = (ang[0] + bias[3] + (0.0 + g3 * s_rad), ang[1] + bias[4] + (0.0 + g4 * s_rad),
               ang[2] + bias[5] + (0.0 + g5 * s_rad))
    else:
        p = (p[0] + bias[0], p[1] + bias[1], p[2] + bias[2])
        ang = (ang[0] + bias[3], ang[1] + bias[4], ang[2] + bias[5])
    return p, rotation(ang[0], ang[1], ang[2])


# ===================================================================== 5-DOF sensor: the roll transported
@intrinsic
def _fma(typingctx, a, b, c):
    """a b + c rounded once (LLVM's llvm.fma.f64: the CPU's fused multiply-add, else libm's fma)."""
    if not all(isinstance(v, nb_types.Float) for v in (a, b, c)):
        return None
    sig = nb_types.float64(nb_types.float64, nb_types.float64, nb_types.float64)

    def codegen(context, builder, signature, args):
        dbl = llvm_ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [dbl], llvm_ir.FunctionType(dbl, [dbl, dbl, dbl]))
        return builder.call(fn, args)

    return sig, codegen


@njit(cache=True)
def dot3(a, b):
    """numpy's dot of two 3-vectors (a @ b, a.dot(b), np.linalg.norm's square), as OpenBLAS's
    ddot computes three terms on an FMA machine: its scalar tail, a fused multiply-add chain
    from 0 in index order (tested against numpy on random vectors)."""
    return _fma(a[2], b[2], _fma(a[1], b[1], _fma(a[0], b[0], 0.0)))


@njit(cache=True)
def cross3(a, b):
    """np.cross of two 3-vectors (each component a product minus a product, as numpy's)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


_NAN9 = (math.nan,) * 9


@njit(cache=True)
def roll_frame(rt, ref, x):
    """RollTransport.frame (pbn_tracking.five_dof): the rotation (row-major) whose first column
    is the axis x normalised and whose roll is transported with omega_x = 0 (the minimal rotation
    from the previous axis, Rodrigues) from the previous frame, or at the first sample taken from
    `ref` (the reference projected orthogonal to the axis). rt: [has a frame, x (3), y (3)], in
    place. Returns (code, R): 0, or 1 where RollTransport raises BadFrame (the reference along the
    axis; the axis turned more than 120 deg between samples), R then NaN and rt unchanged."""
    n = math.sqrt(dot3(x, x))
    x = (x[0] / n, x[1] / n, x[2] / n)
    if rt[0] == 0.0:
        d = dot3(ref, x)
        y = (ref[0] - d * x[0], ref[1] - d * x[1], ref[2] - d * x[2])
        if math.sqrt(dot3(y, y)) < 1e-3:
            return 1, _NAN9
    else:
        a, y = (rt[1], rt[2], rt[3]), (rt[4], rt[5], rt[6])
        v = cross3(a, x)
        c = dot3(a, x)
        if c < -0.5:
            return 1, _NAN9
        cv = cross3(v, y)
        cvv = cross3(v, cv)
        h = 1.0 + c
        y = (y[0] + cv[0] + cvv[0] / h, y[1] + cv[1] + cvv[1] / h, y[2] + cv[2] + cvv[2] / h)
        d = dot3(y, x)
        y = (y[0] - d * x[0], y[1] - d * x[1], y[2] - d * x[2])
    n = math.sqrt(dot3(y, y))
    y = (y[0] / n, y[1] / n, y[2] / n)
    rt[0] = 1.0
    rt[1], rt[2], rt[3] = x
    rt[4], rt[5], rt[6] = y
    z = cross3(x, y)
    return 0, (x[0], y[0], z[0], x[1], y[1], z[1], x[2], y[2], z[2])


@njit(cache=True)
def rotation_angle(q1, q2):
    """Angle (rad) of the rotation between unit quaternions (pbn_safety.gate.rotation_angle)."""
    x1, y1, z1, w1 = q1
    x2, y2, z2, w2 = q2
    dot = x1 * x2 + y1 * y2 + z1 * z2 + w1 * w2
    vx = w1 * x2 - x1 * w2 - (y1 * z2 - z1 * y2)
    vy = w1 * y2 - y1 * w2 - (z1 * x2 - x1 * z2)
    vz = w1 * z2 - z1 * w2 - (x1 * y2 - y1 * x2)
    return 2.0 * math.atan2(math.sqrt(vx * vx + vy * vy + vz * vz), abs(dot))


@njit(cache=True)
def _near(v, limit):
    return abs(v - limit) <= GATE_MARGIN * max(abs(limit), 1.0)


@njit(cache=True)
def gate_reason(gp, p, q, ref):
    """The pose gate (pbn_safety.gate.PoseGate._reason): 0 accepted, 1 rejected, 2 too close to a
    threshold to decide here (left to the Python path). ref: [has_ref, p (3), q/|q| (4)].
    Returns (code, |q|)."""
    for v in (p[0], p[1], p[2], q[0], q[1], q[2], q[3]):
        if not math.isfinite(v):
            return 1, math.nan
    n = math.sqrt(0.0 + q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if _near(abs(n - 1.0), gp[G_QTOL]):
        return 2, n
    if abs(n - 1.0) > gp[G_QTOL]:
        return 1, n
    for i in range(3):
        lo, hi = gp[G_WS_MIN + i], gp[G_WS_MAX + i]
        if _near(p[i], lo) or _near(p[i], hi):
            return 2, n
        if not lo <= p[i] <= hi:
            return 1, n
    if ref[0] != 0.0:
        dist = math.sqrt((p[0] - ref[1]) ** 2 + (p[1] - ref[2]) ** 2 + (p[2] - ref[3]) ** 2)
        ang = rotation_angle((ref[4], ref[5], ref[6], ref[7]), (q[0] / n, q[1] / n, q[2] / n, q[3] / n))
        if _near(dist, gp[G_JUMP_MM]) or _near(ang, gp[G_JUMP_RAD]):
            return 2, n
        if dist > gp[G_JUMP_MM] or ang > gp[G_JUMP_RAD]:
            return 1, n
    return 0, n


@njit(cache=True)
def _gate_accept(ref, p, q, n):
    ref[0] = 1.0
    for i in range(3):
        ref[1 + i] = p[i]
    for i in range(4):
        ref[4 + i] = q[i] / n


# ===================================================================== tip-state estimator: SO(3) (so3.py)
@njit(cache=True)
def coefficients(a2):
    """(sin a / a, (1 - cos a)/a^2, (a - sin a)/a^3) of Exp and J_l for a^2 = |phi|^2, Taylor
    below SMALL (so3.coefficients)."""
    if a2 < SMALL * SMALL:
        return (1.0 - a2 / 6.0 * (1.0 - a2 / 20.0), 0.5 - a2 / 24.0 * (1.0 - a2 / 30.0),
                1.0 / 6.0 - a2 / 120.0 * (1.0 - a2 / 42.0))
    a = math.sqrt(a2)
    s, c = math.sin(a), math.cos(a)
    return s / a, (1.0 - c) / a2, (a - s) / (a2 * a)


@njit(cache=True)
def coefficient_rates(a2):
    """(B'(a)/a, C'(a)/a) of the coefficients (so3.coefficient_rates)."""
    if a2 < SMALL * SMALL:
        return -1.0 / 12.0 + a2 / 180.0, -1.0 / 60.0 + a2 / 1260.0
    a = math.sqrt(a2)
    s, c = math.sin(a), math.cos(a)
    return (a * s - 2.0 * (1.0 - c)) / (a2 * a2), ((1.0 - c) * a - 3.0 * (a - s)) / (a2 * a2 * a)


@njit(cache=True)
def so3_exp(x, y, z):
    """Exp(phi) row-major: I + A [phi]x + B (phi phi^T - |phi|^2 I) (so3.exp)."""
    a2 = x * x + y * y + z * z
    A, B, _ = coefficients(a2)
    c = 1.0 - B * a2
    return (c + B * x * x, B * x * y - A * z, B * x * z + A * y,
            B * x * y + A * z, c + B * y * y, B * y * z - A * x,
            B * x * z - A * y, B * y * z + A * x, c + B * z * z)


@njit(cache=True)
def so3_log(R):
    """Log(R) of a row-major rotation, angle in [0, pi] (so3.log; near pi the axis from the
    symmetric part)."""
    wx, wy, wz = 0.5 * (R[7] - R[5]), 0.5 * (R[2] - R[6]), 0.5 * (R[3] - R[1])
    s = math.sqrt(wx * wx + wy * wy + wz * wz)
    c = 0.5 * (R[0] + R[4] + R[8] - 1.0)
    angle = math.atan2(s, c)
    if c > -0.99:
        k = angle / s if s > 1e-12 else 1.0
        return wx * k, wy * k, wz * k
    i = 0
    for j in (1, 2):  # np.argmax of diag(M): the first maximum
        if 0.5 * (R[4 * j] + R[4 * j]) - c > 0.5 * (R[4 * i] + R[4 * i]) - c:
            i = j
    m = (0.5 * (R[3 * i] + R[i]), 0.5 * (R[3 * i + 1] + R[3 + i]), 0.5 * (R[3 * i + 2] + R[6 + i]))
    m0 = m[0] - c if i == 0 else m[0]
    m1 = m[1] - c if i == 1 else m[1]
    m2 = m[2] - c if i == 2 else m[2]
    nn = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
    n0, n1, n2 = m0 / nn, m1 / nn, m2 / nn
    if n0 * wx + n1 * wy + n2 * wz < 0:
        n0, n1, n2 = -n0, -n1, -n2
    return n0 * angle, n1 * angle, n2 * angle


# ===================================================================== process model (model.py)
@njit(cache=True)
def commands(v1, dy, dz, fy, fz, K):
    """(v_y, v_z) rad/s of eq. (10) for the input (v1, delta) and the state's f (model.commands)."""
    return (K + fy) * dy * v1, (K + fz) * dz * v1


@njit(cache=True)
def _x_rows(wk, a, b, v1, dy, dz, dt):
    """The 3x14 array X of model.step at phi = (0, a, b) (row-major in wk[W_X:]):
    -[chord]x | v1 dt G B dt | Exp(phi) | chord | Exp(phi)^T | J_r B dt (derivation, "Process model")."""
    c2, ab, aa, bb = a * a + b * b, a * b, a * a, b * b
    A, B, C = coefficients(c2)
    dB, dC = coefficient_rates(c2)
    h = v1 * dt
    g0, g1, g2 = h * (1.0 - C * c2), h * B * b, -h * B * a
    by, bz = dy * v1 * dt, dz * v1 * dt
    e = h * (2.0 * C + dC * c2)
    E0 = (1.0 - B * c2, -A * b, A * a)
    E1 = (A * b, 1.0 - B * bb, B * ab)
    E2 = (-A * a, B * ab, 1.0 - B * aa)
    X = wk[W_X:W_X + 42]
    r0 = (0.0, g2, -g1, -e * b * by, -e * a * bz, E0[0], E0[1], E0[2], g0, E0[0], E1[0], E2[0],
          -B * a * by, B * b * bz)
    r1 = (-g2, 0.0, g0, h * (B + dB * bb) * by, h * dB * ab * bz, E1[0], E1[1], E1[2], g1, E0[1], E1[1], E2[1],
          C * ab * by, (1.0 - C * bb) * bz)
    r2 = (g1, -g0, 0.0, -h * dB * ab * by, -h * (B + dB * aa) * bz, E2[0], E2[1], E2[2], g2, E0[2], E1[2],
          E2[2], (1.0 - C * aa) * by, C * ab * bz)
    for j in range(14):
        X[j], X[14 + j], X[28 + j] = r0[j], r1[j], r2[j]


@njit(cache=True)
def model_step(src, dst, omega_y, omega_z, v1, dy, dz, dt, wk):
    """One exact step of dt at body rate (0, omega_y, omega_z) (model.step): p+, R+ into the
    record dst, Y = R X[:, 0:9] into wk[W_Y:] (F[0:3, 3:8] = Y[:, 0:5]; F[3:6, 3:8] = X[:, 9:14]).
    R+ = R Exp(phi), p+ = p + v1 dt R J_l(phi) e1, phi = omega dt."""
    _x_rows(wk, omega_y * dt, omega_z * dt, v1, dy, dz, dt)
    X, Y = wk[W_X:W_X + 42], wk[W_Y:W_Y + 27]
    for i in range(3):
        r0, r1, r2 = src[R_R + 3 * i], src[R_R + 3 * i + 1], src[R_R + 3 * i + 2]
        for j in range(9):
            Y[9 * i + j] = r0 * X[j] + r1 * X[14 + j] + r2 * X[28 + j]
        dst[R_P + i] = src[R_P + i] + Y[9 * i + 8]
        for j in range(3):
            dst[R_R + 3 * i + j] = Y[9 * i + 5 + j]


@njit(cache=True)
def _f(wk, i, k):
    """F[i, k] of the error-state transition (model.step): I8 but for rows 0:6, columns 3:8."""
    if k >= 3 and i < 6:
        return wk[W_Y + 9 * i + k - 3] if i < 3 else wk[W_X + 14 * (i - 3) + 6 + k]
    return 1.0 if i == k else 0.0


@njit(cache=True)
def propagate(src, dst, q, dt, wk):
    """P+ = F P F^T + Q dt into dst (TipStateEstimator._advance; derivation: "P+ = F P F^T + Q",
    Q = diag(q_p I3, q_theta I3, q_f I2) dt). F's zeros skipped: the natural-order sums."""
    P, M = src[R_C:R_C + 64], wk[W_M:W_M + 64]
    for i in range(8):
        for c in range(8):
            acc = P[8 * i + c] if i < 3 or i >= 6 else 0.0
            if i < 6:
                for k in range(3, 8):
                    acc += _f(wk, i, k) * P[8 * k + c]
            M[8 * i + c] = acc
    D = dst[R_C:R_C + 64]
    for r in range(8):
        for c in range(8):
            acc = M[8 * r + c] if c < 3 or c >= 6 else 0.0
            if c < 6:
                for k in range(3, 8):
                    acc += M[8 * r + k] * _f(wk, c, k)
            D[8 * r + c] = acc
    for i in range(8):
        D[9 * i] += q[i] * dt


@njit(cache=True)
def advance(ep, src, dst, t, v1, dy, dz, wk):
    """The record src propagated to time t with the input (v1, dy, dz) held, into dst
    (TipStateEstimator._advance: eqs. 1, 10, 16; omega = (0, v_z, v_y))."""
    dt = t - src[R_T]
    K = gain_of_offset(ep[E_KMIN], ep[E_KMAX], dy, dz)
    vy, vz = commands(v1, dy, dz, src[R_F], src[R_F + 1], K)
    model_step(src, dst, vz, vy, v1, dy, dz, dt, wk)
    propagate(src, dst, ep[E_Q:E_Q + 8], dt, wk)
    dst[R_T] = t
    dst[R_F], dst[R_F + 1] = src[R_F], src[R_F + 1]
    dst[R_U], dst[R_U + 1], dst[R_U + 2] = v1, dy, dz


# ===================================================================== measurement (measurement.py)
@njit(cache=True)
def _idx(dof, k):
    """INDEX[dof][k]: the state component of residual component k (H's rows of I8)."""
    return k if dof == 6 or k < 3 else k + 1


@njit(cache=True)
def direction_residual(Rh, d0, d1, d2):
    """(w_y, w_z) rad: the rotation vector taking e1 to u = R_hat^T d_m (measurement.direction_residual)."""
    u0 = Rh[0] * d0 + Rh[3] * d1 + Rh[6] * d2
    u1 = Rh[1] * d0 + Rh[4] * d1 + Rh[7] * d2
    u2 = Rh[2] * d0 + Rh[5] * d1 + Rh[8] * d2
    wy, wz = -u2, u1
    s = hypot(wy, wz)
    scale = math.atan2(s, u0) / s if s > 1e-12 else 1.0
    return wy * scale, wz * scale


@njit(cache=True)
def residual(dof, rec, z, nu):
    """nu (dof,) = (p_m - p_hat, Log(R_hat^T R_m)) (6-DOF) or (p_m - p_hat, w_y, w_z) (5-DOF)
    of the sample z (p 3, R 9) at the record rec (measurement.residual)."""
    for i in range(3):
        nu[i] = z[i] - rec[R_P + i]
    Rh = rec[R_R:R_R + 9]
    if dof == 5:
        nu[3], nu[4] = direction_residual(Rh, z[3], z[6], z[9])  # d_m = R_m e1
        return
    m = (Rh[0] * z[3] + Rh[3] * z[6] + Rh[6] * z[9], Rh[0] * z[4] + Rh[3] * z[7] + Rh[6] * z[10],
         Rh[0] * z[5] + Rh[3] * z[8] + Rh[6] * z[11],
         Rh[1] * z[3] + Rh[4] * z[6] + Rh[7] * z[9], Rh[1] * z[4] + Rh[4] * z[7] + Rh[7] * z[10],
         Rh[1] * z[5] + Rh[4] * z[8] + Rh[7] * z[11],
         Rh[2] * z[3] + Rh[5] * z[6] + Rh[8] * z[9], Rh[2] * z[4] + Rh[5] * z[7] + Rh[8] * z[10],
         Rh[2] * z[5] + Rh[5] * z[8] + Rh[8] * z[11])
    nu[3], nu[4], nu[5] = so3_log(m)


# ===================================================================== update (eskf.py)
@njit(cache=True)
def invert(S, SI, n, L):
    """SI = S^-1 of the symmetric positive definite S (n x n, row-major): Cholesky S = C C^T, C^-1
    into L, S^-1 = C^-T C^-1, exactly symmetric. (np.linalg.inv's LAPACK LU sums in an order that
    cannot be repeated here; both are backward stable, so they agree to round-off.) S is
    overwritten by C."""
    for j in range(n):
        d = S[n * j + j]
        for k in range(j):
            d -= S[n * j + k] * S[n * j + k]
        d = math.sqrt(d)
        S[n * j + j] = d
        for i in range(j + 1, n):
            a = S[n * i + j]
            for k in range(j):
                a -= S[n * i + k] * S[n * j + k]
            S[n * i + j] = a / d
    for c in range(n):  # C^-1, lower triangular: C X = I column by column
        for i in range(c, n):
            a = 1.0 if i == c else 0.0
            for k in range(c, i):
                a -= S[n * i + k] * L[n * k + c]
            L[n * i + c] = a / S[n * i + i]
    for i in range(n):
        for j in range(i, n):
            a = 0.0
            for k in range(j, n):
                a += L[n * k + i] * L[n * k + j]
            SI[n * i + j] = SI[n * j + i] = a


@njit(cache=True)
def kalman(ep, rec, z, wk):
    """The NIS of sample z at rec; the residual nu into wk[W_NU:], the gain W = P H^T S^-1
    (8 x dof) into wk[W_W:] (TipStateEstimator._kalman; derivation, "Update":
    S = H P H^T + diag(sigma^2), NIS = nu^T S^-1 nu)."""
    dof = int(ep[E_DOF])
    nu, W = wk[W_NU:W_NU + dof], wk[W_W:W_W + 8 * dof]
    S, SI = wk[W_S:W_S + dof * dof], wk[W_SI:W_SI + dof * dof]
    residual(dof, rec, z, nu)
    P = rec[R_C:R_C + 64]
    for a in range(dof):
        for b in range(dof):
            S[dof * a + b] = P[8 * _idx(dof, a) + _idx(dof, b)]
        S[dof * a + a] += ep[E_RP] if a < 3 else ep[E_RT]
    invert(S, SI, dof, wk[W_T:W_T + dof * dof])
    for i in range(8):
        for b in range(dof):
            acc = 0.0
            for a in range(dof):
                acc += P[8 * i + _idx(dof, a)] * SI[dof * a + b]
            W[dof * i + b] = acc
    nis = 0.0
    for b in range(dof):
        acc = 0.0
        for a in range(dof):
            acc += nu[a] * SI[dof * a + b]
        nis += acc * nu[b]
    return nis


@njit(cache=True)
def _joseph(ep, P, wk):
    """(I - W H) P (I - W H)^T + W diag(sigma^2) W^T into wk[W_M:] (the Joseph form)."""
    dof = int(ep[E_DOF])
    W, IKH, T, M = wk[W_W:W_W + 8 * dof], wk[W_IKH:W_IKH + 64], wk[W_T:W_T + 64], wk[W_M:W_M + 64]
    for i in range(64):
        IKH[i] = 1.0 if i % 9 == 0 else 0.0
    for i in range(8):
        for k in range(dof):
            IKH[8 * i + _idx(dof, k)] -= W[dof * i + k]
    for i in range(8):
        for c in range(8):
            acc = 0.0
            for m in range(8):
                acc += IKH[8 * i + m] * P[8 * m + c]
            T[8 * i + c] = acc
    for i in range(8):
        for j in range(8):
            acc = 0.0
            for m in range(8):
                acc += T[8 * i + m] * IKH[8 * j + m]
            wr = 0.0
            for k in range(dof):
                wr += W[dof * i + k] * (ep[E_RP] if k < 3 else ep[E_RT]) * W[dof * j + k]
            M[8 * i + j] = acc + wr


@njit(cache=True)
def _reset_jacobian(P, dtx, dty, dtz, out):
    """G P G^T, G = I8 but G[3:6, 3:6] = I - [dtheta/2]x (the reset of the injected error), then
    symmetrised, 0.5 (P + P^T), into out."""
    g = (1.0, -(0.5 * -dtz), -(0.5 * dty), -(0.5 * dtz), 1.0, -(0.5 * -dtx), -(0.5 * -dty), -(0.5 * dtx), 1.0)
    T = out  # (out holds G P until the second product)
    for i in range(8):
        for c in range(8):
            if 3 <= i < 6:
                r = i - 3
                T[8 * i + c] = g[3 * r] * P[24 + c] + g[3 * r + 1] * P[32 + c] + g[3 * r + 2] * P[40 + c]
            else:
                T[8 * i + c] = P[8 * i + c]
    for i in range(8):  # P <- (G P) G^T, in place in P
        for c in range(3, 6):
            r = c - 3
            P[8 * i + c] = T[8 * i + 3] * g[3 * r] + T[8 * i + 4] * g[3 * r + 1] + T[8 * i + 5] * g[3 * r + 2]
        for c in range(8):
            if not 3 <= c < 6:
                P[8 * i + c] = T[8 * i + c]
    for i in range(8):
        for c in range(8):
            out[8 * i + c] = 0.5 * (P[8 * i + c] + P[8 * c + i])


@njit(cache=True)
def inject(ep, rec, wk):
    """Correct rec by dx = W nu (Joseph form), inject p += dp, R = R Exp(dtheta), f += df and
    reset the error with G (TipStateEstimator._inject; derivation, "Update")."""
    dof = int(ep[E_DOF])
    W, nu, dx = wk[W_W:W_W + 8 * dof], wk[W_NU:W_NU + dof], wk[W_DX:W_DX + 8]
    for i in range(8):
        acc = 0.0
        for k in range(dof):
            acc += W[dof * i + k] * nu[k]
        dx[i] = acc
    _joseph(ep, rec[R_C:R_C + 64], wk)
    _reset_jacobian(wk[W_M:W_M + 64], dx[3], dx[4], dx[5], rec[R_C:R_C + 64])
    for i in range(3):
        rec[R_P + i] = rec[R_P + i] + dx[i]
    E = so3_exp(dx[3], dx[4], dx[5])
    R = rec[R_R:R_R + 9]
    r = (R[0], R[1], R[2], R[3], R[4], R[5], R[6], R[7], R[8])
    for i in range(3):
        for j in range(3):
            R[3 * i + j] = r[3 * i] * E[j] + r[3 * i + 1] * E[3 + j] + r[3 * i + 2] * E[6 + j]
    rec[R_F], rec[R_F + 1] = rec[R_F] + dx[6], rec[R_F + 1] + dx[7]


# ===================================================================== history (history.py)
@njit(cache=True)
def _row(st, hist, i):
    """The row of record i (0: the oldest kept, st[ST_N] - 1: the newest)."""
    return (int(st[ST_HEAD]) + i) % hist.shape[0]


@njit(cache=True)
def _slot(st, hist, i):
    """Room for a new record at index i, the later ones shifted up (History.insert/append);
    its row (no sample yet), or -1 when the ring is full (st[ST_ERR] = ERR_FULL)."""
    n = int(st[ST_N])
    if n >= hist.shape[0]:
        st[ST_ERR] = ERR_FULL
        return -1
    for k in range(n - 1, i - 1, -1):
        hist[_row(st, hist, k + 1), :] = hist[_row(st, hist, k), :]
    st[ST_N] = n + 1
    row = _row(st, hist, i)
    hist[row, R_M] = 0.0
    return row


@njit(cache=True)
def _drop(st, hist, k):
    """Forget the k oldest records."""
    st[ST_HEAD] = (int(st[ST_HEAD]) + k) % hist.shape[0]
    st[ST_N] -= k


@njit(cache=True)
def _prune_span(ep, st, hist):
    """History.append's rule: keep the newest `history` seconds and the last record at or before them."""
    horizon = hist[_row(st, hist, int(st[ST_N]) - 1), R_T] - ep[E_SPAN]
    while st[ST_N] >= 2 and hist[_row(st, hist, 1), R_T] <= horizon:
        _drop(st, hist, 1)


@njit(cache=True)
def locate(st, hist, ts):
    """Index of the last record at or before ts (within EPS_T), -1 if ts precedes them all (History.locate)."""
    j = int(st[ST_N]) - 1
    while j >= 0 and hist[_row(st, hist, j), R_T] > ts + EPS_T:
        j -= 1
    return j


# ===================================================================== the filter (eskf.py)
@njit(cache=True)
def eskf_clear(st):
    """The state of a stepper whose filter has no pose yet (EstimatorStepper.__init__)."""
    st[:] = 0.0
    st[ST_ACC], st[ST_NIS], st[ST_PEND], st[ST_LAST_NS] = -1.0, math.nan, NO_POSE, -1.0


@njit(cache=True)
def reset(ep, st, hist, t0, p, R):
    """Start at t0 from the pose (p mm, R row-major), f = 0, P0 = diag(ep[E_P0:]) (TipStateEstimator.reset);
    the filter's counters and NIS window cleared, the stepper's kept."""
    st[ST_HEAD], st[ST_N] = 0.0, 1.0
    rec = hist[0]
    rec[:] = 0.0
    rec[R_T] = t0
    for i in range(3):
        rec[R_P + i] = p[i]
    for i in range(9):
        rec[R_R + i] = R[i]
    for i in range(8):
        rec[R_C + 9 * i] = ep[E_P0 + i]
    for i in (ST_U, ST_U + 1, ST_U + 2, ST_UPDATES, ST_REJ_GATE, ST_REJ_STALE, ST_PREDICTS,
              ST_NIS_NEXT, ST_NIS_LEN, ST_NIS_IN):
        st[i] = 0.0
    st[ST_NIS], st[ST_ACC], st[ST_INIT] = math.nan, -1.0, 1.0


@njit(cache=True)
def predict(ep, st, hist, wk, t, v1, dy, dz):
    """Advance to t with the input (v1, delta) held since the last call; a t not after the
    filter's time only sets the input (TipStateEstimator.predict)."""
    st[ST_U], st[ST_U + 1], st[ST_U + 2] = v1, dy, dz
    st[ST_ACC] = -1.0
    n = int(st[ST_N])
    last = _row(st, hist, n - 1)
    if t > hist[last, R_T] + EPS_T:
        row = _slot(st, hist, n)
        if row < 0:
            return
        advance(ep, hist[last], hist[row], t, v1, dy, dz, wk)
        _prune_span(ep, st, hist)
        st[ST_PREDICTS] += 1


@njit(cache=True)
def place(ep, st, hist, wk, ts):
    """Index of the record at sample time ts, a step split at ts if it falls between two; -1 if
    older than the history, -2 on a full ring. A ts after the filter's time advances it with
    the input held (TipStateEstimator._place)."""
    n = int(st[ST_N])
    last = _row(st, hist, n - 1)
    if ts > hist[last, R_T] + EPS_T:
        row = _slot(st, hist, n)
        if row < 0:
            return -2
        advance(ep, hist[last], hist[row], ts, st[ST_U], st[ST_U + 1], st[ST_U + 2], wk)
        _prune_span(ep, st, hist)
        return int(st[ST_N]) - 1
    j = locate(st, hist, ts)
    if j < 0:
        return -1
    if ts > hist[_row(st, hist, j), R_T] + EPS_T:  # between records j and j+1: split step j+1 at ts
        u = hist[_row(st, hist, j + 1), R_U:R_U + 3]
        v1, dy, dz = u[0], u[1], u[2]
        row = _slot(st, hist, j + 1)
        if row < 0:
            return -2
        advance(ep, hist[_row(st, hist, j)], hist[row], ts, v1, dy, dz, wk)
        j += 1
    return j


@njit(cache=True)
def _push_nis(ep, st, nisr, nis):
    """The NIS into log()'s window of the last nisr.shape[0] values, as its flag inside the
    95 % band [E_BAND_LO, E_BAND_HI] (gate.fraction_in_band)."""
    flag = 1 if ep[E_BAND_LO] <= nis <= ep[E_BAND_HI] else 0
    n, nxt = int(st[ST_NIS_LEN]), int(st[ST_NIS_NEXT])
    if n == nisr.shape[0]:
        st[ST_NIS_IN] -= nisr[nxt]
    else:
        st[ST_NIS_LEN] = n + 1
    nisr[nxt] = flag
    st[ST_NIS_IN] += flag
    st[ST_NIS_NEXT] = (nxt + 1) % nisr.shape[0]


@njit(cache=True)
def gated_update(ep, st, hist, nisr, wk, row, p, R):
    """Apply the sample (p, R) at the record in `row` unless its NIS exceeds the gate
    (TipStateEstimator._gated_update; derivation, "Outliers and consistency"). Returns accepted."""
    rec = hist[row]
    if rec[R_M] != 0.0:  # (a second sample on one record: never in lockstep)
        st[ST_ERR] = ERR_MEAS
        return False
    for i in range(3):
        rec[R_ZP + i] = p[i]
    for i in range(9):
        rec[R_ZR + i] = R[i]
    nis = kalman(ep, rec, rec[R_ZP:R_ZP + 12], wk)
    _push_nis(ep, st, nisr, nis)
    st[ST_NIS] = nis
    if nis > ep[E_GATE]:
        st[ST_REJ_GATE] += 1
        return False
    inject(ep, rec, wk)
    rec[R_M] = 1.0
    st[ST_UPDATES] += 1
    return True


@njit(cache=True)
def replay(ep, st, hist, wk, start):
    """Recompute records start.. from their predecessors, inputs and samples (no gate)
    (TipStateEstimator._replay; derivation, "Latency, late and uneven samples")."""
    for k in range(start, int(st[ST_N])):
        src, dst = hist[_row(st, hist, k - 1)], hist[_row(st, hist, k)]
        advance(ep, src, dst, dst[R_T], dst[R_U], dst[R_U + 1], dst[R_U + 2], wk)
        if dst[R_M] != 0.0:
            kalman(ep, dst, dst[R_ZP:R_ZP + 12], wk)
            inject(ep, dst, wk)


@njit(cache=True)
def update(ep, st, hist, nisr, wk, t_meas, p, R):
    """Apply the pose (p, R) sampled at t_meas - latency (TipStateEstimator.update); returns
    accepted. The records before the one it lands on are dropped: a later lockstep sample
    (later ts) never reaches them, so the history stays latency / period + O(1) records."""
    j = place(ep, st, hist, wk, t_meas - ep[E_LAT])
    if j == -2:
        return False
    if j < 0:
        st[ST_REJ_STALE] += 1
        accepted = False
    else:
        _drop(st, hist, j)
        accepted = gated_update(ep, st, hist, nisr, wk, _row(st, hist, 0), p, R)
        if accepted:
            replay(ep, st, hist, wk, 1)
    if st[ST_ACC] < 0.0:
        st[ST_ACC] = 1.0 if accepted else 0.0
    elif not accepted:
        st[ST_ACC] = 0.0
    return accepted


# ===================================================================== the stepper (stepper.py)
@njit(cache=True)
def _output(ep, st, hist):
    """The estimate of TipStateEstimator.state() the chain passes on: p (raw and through
    metres), q, v of eq. (10) for the current input, and sqrt(trace P_pp) (pbn.loop's est_sd)."""
    rec = hist[_row(st, hist, int(st[ST_N]) - 1)]
    v1, dy, dz = st[ST_U], st[ST_U + 1], st[ST_U + 2]
    K = gain_of_offset(ep[E_KMIN], ep[E_KMAX], dy, dz)
    vy, vz = commands(v1, dy, dz, rec[R_F], rec[R_F + 1], K)
    R = rec[R_R:R_R + 9]
    q = rotation_to_quaternion((R[0], R[1], R[2], R[3], R[4], R[5], R[6], R[7], R[8]))
    for i in range(3):
        st[ST_OUT_P + i] = rec[R_P + i]
        st[ST_OUT_PM + i] = through_metres(rec[R_P + i])
    for i in range(4):
        st[ST_OUT_Q + i] = q[i]
    st[ST_OUT_V], st[ST_OUT_V + 1] = vy, vz
    st[ST_OUT_SD] = math.sqrt(rec[R_C] + rec[R_C + 9] + rec[R_C + 18])


@njit(cache=True)
def eskf_step(ep, st, hist, nisr, wk, ns, code, p, q, S):
    """One complete lockstep step of stamp ns (EstimatorStepper.step): the pose (p mm, q x, y, z, w)
    with its POSE_* code, the joint states S (mm) held over the period that ends at ns.
    Initialises on the first accepted pose; predict(t, v1, delta(S)), then update unless the pose
    is missing or rejected (a prediction-only step, counted). Returns whether an estimate was made
    (then in st[ST_OUT_*])."""
    t = ns * 1e-9
    if code == POSE_REJECTED:
        st[ST_REJ_POSES] += 1
    valid = code == POSE_OK
    R = quaternion_to_rotation(q) if valid else (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    if st[ST_INIT] == 0.0:
        if not valid:
            return False
        reset(ep, st, hist, t, p, R)
    dy, dz = project(S, ep[E_B:E_B + 8], ep[E_OFF])
    predict(ep, st, hist, wk, t, ep[E_V1], dy, dz)
    if not valid or not update(ep, st, hist, nisr, wk, t, p, R):
        st[ST_PRED_ONLY] += 1
    st[ST_STEPS] += 1
    _output(ep, st, hist)
    return True


@njit(cache=True)
def eskf_on_pose(st, ns, code, p, q):
    """The tracker pose of stamp ns (EstimatorStepper.add("pose", ...)): code POSE_OK (p mm,
    q x, y, z, w passed the pose gate), POSE_MISSING (the tracker sent none; p, q unused) or
    POSE_REJECTED (the pose gate refused it: counted). It waits for the joints of its stamp; in
    lockstep a pose alone gives no estimate. A stamp not after the last step's, or a pose already
    waiting, sets st[ST_ERR] = ERR_ORDER (not lockstep: left to the Python path)."""
    if ns <= st[ST_LAST_NS] or st[ST_PEND] != NO_POSE:
        st[ST_ERR] = ERR_ORDER
        return
    st[ST_PEND], st[ST_PEND_NS] = code, ns
    for i in range(3):
        st[ST_PEND_P + i] = p[i]
    for i in range(4):
        st[ST_PEND_Q + i] = q[i]


@njit(cache=True)
def eskf_on_joints(ep, st, hist, nisr, wk, ns, S):
    """The joint states S (mm) of stamp ns (EstimatorStepper.add("joints", ...)): the step with the
    waiting pose. Returns (1, p through metres, q, v) when it gives an estimate, (0, ...) before
    the first accepted pose, (-1, ...) when st[ST_ERR] is set (hand the run to the Python path)."""
    p = (st[ST_PEND_P], st[ST_PEND_P + 1], st[ST_PEND_P + 2])
    q = (st[ST_PEND_Q], st[ST_PEND_Q + 1], st[ST_PEND_Q + 2], st[ST_PEND_Q + 3])
    code, made = int(st[ST_PEND]), False
    if code == NO_POSE or st[ST_PEND_NS] != ns:
        st[ST_ERR] = ERR_ORDER
    else:
        st[ST_PEND] = NO_POSE
        st[ST_LAST_NS] = ns
        made = eskf_step(ep, st, hist, nisr, wk, ns, code, p, q, S)
    pm = (st[ST_OUT_PM], st[ST_OUT_PM + 1], st[ST_OUT_PM + 2])
    qo = (st[ST_OUT_Q], st[ST_OUT_Q + 1], st[ST_OUT_Q + 2], st[ST_OUT_Q + 3])
    v = (st[ST_OUT_V], st[ST_OUT_V + 1])
    if st[ST_ERR] != 0.0:
        return -1, pm, qo, v
    return (1 if made else 0), pm, qo, v


@njit(cache=True)
def eskf_summary(st):
    """(initialised, updates, rejected_gate, rejected_stale, predicted_only, rejected_poses,
    nis_in_95) of pbn.loop.estimator_summary (ESTIMATOR_KEYS; None there when not initialised)."""
    n = st[ST_NIS_LEN]
    frac = st[ST_NIS_IN] / n if n > 0 else math.nan
    return (st[ST_INIT] != 0.0, int(st[ST_UPDATES]), int(st[ST_REJ_GATE]), int(st[ST_REJ_STALE]),
            int(st[ST_PRED_ONLY]), int(st[ST_REJ_POSES]), frac)


# ===================================================================== the whole run
@njit(cache=True)
def _sample(tp, u, state, hist, bias, rt, kc, x):
    """The pose (p mm, q) the chain gets at control step kc for the true state x, and whether
    there is one: SAMPLE_OK, SAMPLE_MISSING, or SAMPLE_BAD_FRAME where RollTransport raises
    (pbn.loop._tracker_sample with pbn_sim.tracker.TrackerModel.measure: latency, dropout, bias
    walk, white noise, the 5-DOF roll). u: the tracker's uniforms, state: where its draws are
    (`gauss`); rt: the roll transport's frame (`roll_frame`)."""
    q_true = rotation_to_quaternion(rotation(x[3], x[4], x[5]))
    p = (through_metres(x[0]), through_metres(x[1]), through_metres(x[2]))
    if tp[N_PERFECT] != 0.0:
        return p, q_true, SAMPLE_OK
    R = quaternion_to_rotation(q_true)
    nh = hist.shape[0]
    row = hist[kc % nh]
    row[0], row[1], row[2] = p
    for i in range(9):
        row[3 + i] = R[i]
    d = hist[max(0, kc - int(tp[N_DELAY])) % nh]
    p = (d[0], d[1], d[2])
    R = (d[3], d[4], d[5], d[6], d[7], d[8], d[9], d[10], d[11])
    if tp[T_DROPOUT] > 0.0 and uniform(u, state) < tp[T_DROPOUT]:
        return p, q_true, SAMPLE_MISSING
    if tp[N_DRIFTS] != 0.0 or tp[N_NOISY] != 0.0:
        p, R = tracker_perturb(tp, u, state, bias, p, R)
    if tp[T_FIVE] != 0.0:
        code, R = roll_frame(rt, (tp[T_ROLL_REF], tp[T_ROLL_REF + 1], tp[T_ROLL_REF + 2]), (R[0], R[3], R[6]))
        if code != 0:
            return p, q_true, SAMPLE_BAD_FRAME
    return (through_metres(p[0]), through_metres(p[1]), through_metres(p[2])), rotation_to_quaternion(R), SAMPLE_OK


@njit(cache=True)
def _period(sp, terms, lay, line, act, k, x, S_target, ideal, vy, vz, steps, fy0, fz0):
    """`steps` plant steps of sim.dt from step k toward the targets S_target (pbn.loop._period,
    _integrate): each with the offsets the actuator holds over it; ideal: the commands (vy, vz)
    held. Returns (the offsets at the end, x, the realised v of the first step, pitch within the
    model's domain). (fy0, fz0): f at step k, the same doubles the first step would compute again."""
    dt, v1 = sp[S_DT], sp[V_V1]
    if ideal:
        S = S_target
        for _ in range(steps):
            S = actuator_step(sp, line, act, S_target)
            x = rk4_commands(x, v1, vy, vz, dt)
        return S, x, vy, vz, True
    off = sp[V_POFF]
    B = sp[B0:B0 + 8]
    S = actuator_step(sp, line, act, S_target)
    dy, dz = project(S, B, off)
    Kg = plant_gain(sp, lay, k * dt, dy, dz)
    v_y, v_z = (Kg + fy0) * dy * v1, (Kg + fz0) * dz * v1
    for j in range(steps):
        t = (k + j) * dt
        if j:
            S_j = actuator_step(sp, line, act, S_target)
            if S_j != S:
                S = S_j
                dy, dz = project(S, B, off)
            fy0, fz0 = disturbance(terms, t)
            Kg = plant_gain(sp, lay, t, dy, dz)
        x = plant_step_k(v1, Kg, terms, t, x, dy, dz, dt, fy0, fz0)
        if not abs(x[4]) < PITCH_LIMIT:
            return S, x, v_y, v_z, False
    return S, x, v_y, v_z, True


@njit(cache=True)
def _controllers(sp, lp, ap, mu, llc_st, est, R_prev, a, G, ctl, ns, Rm, vy_ref, vz_ref, S, S_target, v_est):
    """One lockstep LLC + allocator step on this step's pose and the joint states S the segments
    hold (LLCStepper.step, AllocatorStepper.add, pbn.chain; the joints travel in metres): returns
    (the targets after the sim's last line relative to the last accepted S_target, allocator
    limited, v used, status). ctl: [has_request, request dy, dz (mm), has_rate_ref, rate_ref
    S1..S4 (mm)] in place: the LLC's last request, and the allocator's rate reference, its own
    last target (the step's joint state before the first). v_est: (has, v_y, v_z), the tip-state
    estimate's realised commands, which replace the LLC's own estimate from the orientations."""
    off, dtc, v1 = sp[V_OFF], sp[S_DTC], sp[V_V1]
    B = sp[B0:B0 + 8]
    Sm = (through_metres(S[0]), through_metres(S[1]), through_metres(S[2]), through_metres(S[3]))
    if v_est[0]:
        vy, vz = v_est[1], v_est[2]
    else:
        vy, vz = estimator_update(est, R_prev, lp[L_EST_TAU], ns * 1e-9, Rm)
    d_real = project(Sm, B, 1.0)
    limited = ctl[0] != 0.0 and hypot(d_real[0] - ctl[1], d_real[1] - ctl[2]) > LIMIT_TOL_MM
    cdy, cdz = llc_step(lp, llc_st, a, G, mu, vy_ref, vz_ref, vy, vz, d_real[0] / off, d_real[1] / off,
                        limited, dtc, v1)
    ctl[0], ctl[1], ctl[2] = 1.0, cdy * off, cdz * off
    prev = (ctl[4], ctl[5], ctl[6], ctl[7]) if ctl[3] != 0.0 else Sm
    S_new, lim_now = closed_form(ap, cdy * off, cdz * off, prev, dtc)
    if not within_bounds(S_new, prev, dtc, ap[A_BLO], ap[A_BUP], ap[A_RATE]):
        return S_target, lim_now, vy, vz, ST_BLOCKED
    ctl[3], ctl[4], ctl[5], ctl[6], ctl[7] = 1.0, S_new[0], S_new[1], S_new[2], S_new[3]
    St = (through_metres(S_new[0]), through_metres(S_new[1]), through_metres(S_new[2]), through_metres(S_new[3]))
    return last_line(ap, St, S_target, dtc), lim_now, vy, vz, ST_OK


@njit(cache=True)
def run_one(sp, hp, lp, ap, gp, pp, P, R, K, terms, lay, mu, u, ep, est_st, est_hist, nisr, log):
    """The in-process closed loop (pbn.loop.run with pbn.chain.StepChain in lockstep): per control
    step the tracker sample, [the tip-state estimator on it and the joint states (its pose gate
    on the sample; eqs. 1, 10, 16 predicted, the pose applied), whose estimate goes on,] the pose
    gate, the HLC (eqs. 3-5), the LLC (eqs. 10-12) on the command estimator's or the estimate's
    realised commands, the closed-form allocator (eqs. 8-9) and the sim's last-line limits, then
    sim.control_every RK4 steps of the true plant (eqs. 1, 10, 16; its layers `lay`) with the
    offsets its actuator holds. Fills `log` (one row per control step, the columns of
    pbn.loop.COLUMNS). ep, est_st, est_hist, nisr: the estimator's arrays (pack.eskf_pack; est_st
    holds its counters at the end) when sp[S_EST]. Returns (status, control step): ST_OK, or where
    and why the run left what this kernel mirrors (ST_PITCH: the pitch limit, pbn_sim raises;
    ST_GATE: a pose gate rejected or nearly rejected a pose; ST_BLOCKED; ST_ESTIMATOR; ST_FRAME:
    the 5-DOF roll transport refused a frame, RollTransport raises)."""
    dt, every, n_steps, n_ctrl = sp[S_DT], int(sp[N_EVERY]), int(sp[N_STEPS]), int(sp[S_NCTRL])
    v1, off, B = sp[V_V1], sp[V_OFF], sp[B0:B0 + 8]
    ideal = lp[L_MODE] == MODE_IDEAL
    with_est = sp[S_EST] != 0.0
    x = (sp[S_X0], sp[S_X0 + 1], sp[S_X0 + 2], sp[S_X0 + 3], sp[S_X0 + 4], sp[S_X0 + 5])
    S = (sp[S_S0], sp[S_S0 + 1], sp[S_S0 + 2], sp[S_S0 + 3])
    S_target = S
    line, act = np.zeros((max(1, int(sp[U_DELAY])), 4)), np.zeros(9)
    actuator_reset(line, act, S)
    m = n_weights(lp, mu)
    a, G = np.zeros((2, m)), np.zeros((2, m))
    llc_st, est, R_prev, ctl = np.zeros(LLC_ST_LEN), np.zeros(5), np.zeros(9), np.zeros(8)
    ref, bias, state = np.zeros(8), np.zeros(6), np.zeros(RNG_LEN)
    ref_e, wk = np.zeros(8), np.zeros(WK_LEN if with_est else 1)
    hist, rt = np.zeros((int(sp[N_DELAY]) + 1, 12)), np.zeros(ROLL_LEN)
    s, vy_est, vz_est, lim = 0.0, 0.0, 0.0, False
    v_est = (False, 0.0, 0.0)
    for kc in range(n_ctrl):
        k = kc * every
        t = k * dt
        ns = np.rint(t * 1e9)
        p, q, got = _sample(sp, u, state, hist, bias, rt, kc, x)
        if got == SAMPLE_BAD_FRAME:
            return ST_FRAME, kc
        present = got == SAMPLE_OK
        err, sd, made = math.nan, math.nan, True
        if with_est:  # StepChain.on_pose, on_joints: the estimator first, its estimate to the controllers
            code = POSE_MISSING
            if present:  # EstimatorStepper's own pose gate on the sample
                g, nq = gate_reason(gp, p, q, ref_e)
                if g == 2:
                    return ST_GATE, kc
                if g == 0:
                    _gate_accept(ref_e, p, q, nq)
                    code = POSE_OK
                else:
                    code = POSE_REJECTED
            eskf_on_pose(est_st, ns, code, p, q)
            Sm = (through_metres(S[0]), through_metres(S[1]), through_metres(S[2]), through_metres(S[3]))
            res, p, q, v = eskf_on_joints(ep, est_st, est_hist, nisr, wk, ns, Sm)
            if res < 0:
                return ST_ESTIMATOR, kc
            made = res == 1  # (none before the first accepted pose: nothing reaches the controllers)
            if made:
                v_est = (True, v[0], v[1])
                err = dist3((est_st[ST_OUT_P], est_st[ST_OUT_P + 1], est_st[ST_OUT_P + 2]), x)
                sd = est_st[ST_OUT_SD]
        elif not present:
            return ST_GATE, kc  # (a missing sample without the estimator: supports() refuses it)
        s_before = s
        vy_ref, vz_ref, sat = 0.0, 0.0, False
        if made:
            code, nq = gate_reason(gp, p, q, ref)
            if code != 0:
                return ST_GATE, kc
            _gate_accept(ref, p, q, nq)
            Rm = quaternion_to_rotation(q)
            vy_ref, vz_ref, sat, s, _ = hlc_step(hp, v1, sp[V_KMAX], pp, P, R, K, s, p, Rm, sp[S_DTC])
            if not ideal:
                S_target, lim, vy_est, vz_est, status = _controllers(
                    sp, lp, ap, mu, llc_st, est, R_prev, a, G, ctl, ns, Rm, vy_ref, vz_ref, S, S_target, v_est)
                if status != ST_OK:
                    return status, kc
        fy, fz = disturbance(terms, t)
        row = log[kc]
        row[0] = t
        for i in range(6):
            row[1 + i] = x[i]
        S, x, vy, vz, ok = _period(sp, terms, lay, line, act, k, x, S_target, ideal, vy_ref, vz_ref,
                                   min(every, n_steps - k), fy, fz)
        dy, dz = project(S, B, off)
        row[7], row[8], row[9], row[10], row[11] = s_before, vy_ref, vz_ref, vy, vz
        row[12], row[13], row[14], row[15], row[16], row[17] = vy_est, vz_est, fy, fz, dy, dz
        for i in range(4):
            row[18 + i] = S[i]
        row[22], row[23] = 1.0 if sat else 0.0, 1.0 if (lim and not ideal) else 0.0
        row[24], row[25] = err, sd
        if not ok:
            return ST_PITCH, kc
    return ST_OK, n_ctrl


@njit(cache=True, parallel=True)
def run_many(sp, hp, lp, ap, gp, pp, P, R, K, path_rng, terms, term_rng, lay, lay_rng, mu, mu_rng, u, u_rng,
             ep, est_st, est_hist, hist_rng, nisr, nisr_rng, log, log_rng, status):
    """`run_one` for N needles in a prange over needles: row i of sp, hp, lp, ap, gp, pp, ep, est_st
    holds needle i's scalars (est_st: its estimator's counters at the end); its tables are the rows
    *_rng[i] = (start, end) of the concatenated P, R, K (shared by needles on the same path), terms,
    lay, mu, u, est_hist, nisr, and its log the rows log_rng[i]. status (N, 2): run_one's
    (status, control step) per needle."""
    for i in prange(sp.shape[0]):
        a0, a1 = path_rng[i, 0], path_rng[i, 1]
        st, kc = run_one(sp[i], hp[i], lp[i], ap[i], gp[i], pp[i], P[a0:a1], R[a0:a1], K[a0:a1],
                         terms[term_rng[i, 0]:term_rng[i, 1]], lay[lay_rng[i, 0]:lay_rng[i, 1]],
                         mu[mu_rng[i, 0]:mu_rng[i, 1]], u[u_rng[i, 0]:u_rng[i, 1]], ep[i], est_st[i],
                         est_hist[hist_rng[i, 0]:hist_rng[i, 1]], nisr[nisr_rng[i, 0]:nisr_rng[i, 1]],
                         log[log_rng[i, 0]:log_rng[i, 1]])
        status[i, 0], status[i, 1] = st, kc
