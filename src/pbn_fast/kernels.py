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
    run_one            pbn.loop.run (_period, _integrate) + pbn.chain.StepChain (lockstep, no estimator)

All kernels live in this one file on purpose: numba's on-disk cache checks only the file of the
function it compiled, so a caller cached in one file would not see a change to a callee in
another (numba issue 6845). Units as in the cores: mm, rad, rad/s, s, 1/mm.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from pbn_allocator.allocator import LIMIT_TOL_MM
from pbn_interfaces_py.bounds import OFFSET_SLACK_MM, RATE_SLACK
from pbn_interfaces_py.units import MM_PER_M
from pbn_sim.plant import PITCH_LIMIT

from .layout import (
    A_BLO, A_BUP, A_NEUTRAL, A_RATE, A_W0, B0, D_KIND, D_OMEGA, D_PHASE, D_TSTART, D_AMP, D_ISY,
    G_JUMP_MM, G_JUMP_RAD, G_QTOL, G_WS_MAX, G_WS_MIN, H_D1, H_D2, H_G, H_KA, H_KB, H_KC, H_PRINTED,
    H_SATURATE, H_SY, GUARD_FREEZE, GUARD_PROJECTION, L_AMAX, L_DERIV_TAU, L_EST_TAU, L_GAIN_READING,
    L_FORM, L_GAMMA, L_GRID, L_GUARD, L_K, L_KD, L_KNOM, L_KP, L_LAM, LLC_ST_LEN, L_MODE, MODE_ADAPTIVE,
    MODE_IDEAL, N_DELAY, N_DRIFTS, N_EVERY, N_NOISY, N_PERFECT, N_STEPS, P_DS, P_N, P_S0, P_SMAX, P_SMIN,
    S_DT, S_DTC, S_NCTRL, S_S0, S_X0, T_NOISE_MM, T_NOISE_RAD, T_WALK_MM, T_WALK_RAD, U_ALPHA, U_DELAY,
    U_HALF, U_IDEAL, V_KMAX, V_OFF, V_PISO, V_PKMAX, V_PKMEAN, V_PKMIN, V_POFF, V_V1, Y_FROM, Y_SCALE,
    ST_BLOCKED, ST_GATE, ST_OK, ST_PITCH,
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
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for x in (a * scale, b * scale):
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
    g = e / (abs(e) + d)
    e_dot = -sdot_k_xe + v1_term
    return math.asin(g), d / ((abs(e) + d) ** 2 * math.sqrt(1.0 - g * g)) * e_dot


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
    u_t = -hp[H_KB] * et + g * ze * v1 * sin_diff_ratio(the, rho_t) + rho_t_dot
    cross = 1.0 if hp[H_PRINTED] != 0.0 else cth
    u_p = -hp[H_KC] * ep + sy * g * ye * v1 * cross * sin_diff_ratio(pse, rho_p) + rho_p_dot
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
def gauss(u, state):
    """The next standard normal draw random.Random.gauss makes of the uniforms u (as
    gauss_from_uniforms, one at a time). state: [index of the next draw, the pair's second value]."""
    i = int(state[0])
    state[0] = i + 1
    if i % 2:
        return state[1]
    x2pi = u[i] * _TWOPI
    g2rad = math.sqrt(-2.0 * math.log(1.0 - u[i + 1]))
    state[1] = math.sin(x2pi) * g2rad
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


# ===================================================================== the whole run
@njit(cache=True)
def _sample(tp, u, state, hist, bias, kc, x):
    """The pose (p mm, q) the chain gets at control step kc for the true state x (pbn.loop._tracker_sample
    with pbn_sim.tracker.TrackerModel.measure: latency, bias walk, white noise). u: the tracker's
    uniforms, state: where its draws are (`gauss`)."""
    q_true = rotation_to_quaternion(rotation(x[3], x[4], x[5]))
    p = (through_metres(x[0]), through_metres(x[1]), through_metres(x[2]))
    if tp[N_PERFECT] != 0.0:
        return p, q_true
    R = quaternion_to_rotation(q_true)
    nh = hist.shape[0]
    row = hist[kc % nh]
    row[0], row[1], row[2] = p
    for i in range(9):
        row[3 + i] = R[i]
    d = hist[max(0, kc - int(tp[N_DELAY])) % nh]
    p = (d[0], d[1], d[2])
    R = (d[3], d[4], d[5], d[6], d[7], d[8], d[9], d[10], d[11])
    if tp[N_DRIFTS] != 0.0 or tp[N_NOISY] != 0.0:
        p, R = tracker_perturb(tp, u, state, bias, p, R)
    return (through_metres(p[0]), through_metres(p[1]), through_metres(p[2])), rotation_to_quaternion(R)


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
def _controllers(sp, lp, ap, mu, llc_st, est, R_prev, a, G, ctl, ns, Rm, vy_ref, vz_ref, S, S_target):
    """One lockstep LLC + allocator step on this step's pose and the joint states S the segments
    hold (LLCStepper.step, AllocatorStepper.add, pbn.chain; the joints travel in metres): returns
    (the targets after the sim's last line relative to the last accepted S_target, allocator
    limited, v used, status). ctl: [has_request, request dy, dz (mm), has_rate_ref, rate_ref
    S1..S4 (mm)] in place: the LLC's last request, and the allocator's rate reference, its own
    last target (the step's joint state before the first)."""
    off, dtc, v1 = sp[V_OFF], sp[S_DTC], sp[V_V1]
    B = sp[B0:B0 + 8]
    Sm = (through_metres(S[0]), through_metres(S[1]), through_metres(S[2]), through_metres(S[3]))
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
def run_one(sp, hp, lp, ap, gp, pp, P, R, K, terms, lay, mu, u, log):
    """The in-process closed loop (pbn.loop.run with pbn.chain.StepChain in lockstep, no
    estimator): per control step the tracker sample, the pose gate, the HLC (eqs. 3-5), the
    command estimator and LLC (eqs. 10-12), the closed-form allocator (eqs. 8-9) and the sim's
    last-line limits, then sim.control_every RK4 steps of the true plant (eqs. 1, 10, 16; its
    layers `lay`) with the offsets its actuator holds. Fills `log` (one row per control step, the
    columns of pbn.loop.COLUMNS). Returns (status, control step): ST_OK, or where and why the run
    left what this kernel mirrors (ST_PITCH: the pitch limit, pbn_sim raises; ST_GATE: the pose
    gate rejected or nearly rejected a pose; ST_BLOCKED)."""
    dt, every, n_steps, n_ctrl = sp[S_DT], int(sp[N_EVERY]), int(sp[N_STEPS]), int(sp[S_NCTRL])
    v1, off, B = sp[V_V1], sp[V_OFF], sp[B0:B0 + 8]
    ideal = lp[L_MODE] == MODE_IDEAL
    x = (sp[S_X0], sp[S_X0 + 1], sp[S_X0 + 2], sp[S_X0 + 3], sp[S_X0 + 4], sp[S_X0 + 5])
    S = (sp[S_S0], sp[S_S0 + 1], sp[S_S0 + 2], sp[S_S0 + 3])
    S_target = S
    line, act = np.zeros((max(1, int(sp[U_DELAY])), 4)), np.zeros(9)
    actuator_reset(line, act, S)
    m = n_weights(lp, mu)
    a, G = np.zeros((2, m)), np.zeros((2, m))
    llc_st, est, R_prev, ctl = np.zeros(LLC_ST_LEN), np.zeros(5), np.zeros(9), np.zeros(8)
    ref, bias, state = np.zeros(8), np.zeros(6), np.zeros(2)
    hist = np.zeros((int(sp[N_DELAY]) + 1, 12))
    s, vy_est, vz_est, lim = 0.0, 0.0, 0.0, False
    for kc in range(n_ctrl):
        k = kc * every
        t = k * dt
        ns = np.rint(t * 1e9)
        p, q = _sample(sp, u, state, hist, bias, kc, x)
        code, nq = gate_reason(gp, p, q, ref)
        if code != 0:
            return ST_GATE, kc
        _gate_accept(ref, p, q, nq)
        Rm = quaternion_to_rotation(q)
        s_before = s
        vy_ref, vz_ref, sat, s, _ = hlc_step(hp, v1, sp[V_KMAX], pp, P, R, K, s, p, Rm, sp[S_DTC])
        if not ideal:
            S_target, lim, vy_est, vz_est, status = _controllers(sp, lp, ap, mu, llc_st, est, R_prev, a, G, ctl,
                                                                 ns, Rm, vy_ref, vz_ref, S, S_target)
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
        row[24], row[25] = math.nan, math.nan
        if not ok:
            return ST_PITCH, kc
    return ST_OK, n_ctrl


@njit(cache=True, parallel=True)
def run_many(sp, hp, lp, ap, gp, pp, P, R, K, path_rng, terms, term_rng, lay, lay_rng, mu, mu_rng, u, u_rng,
             log, log_rng, status):
    """`run_one` for N needles in a prange over needles: row i of sp, hp, lp, ap, gp, pp holds
    needle i's scalars; its tables are the rows *_rng[i] = (start, end) of the concatenated P, R, K
    (shared by needles on the same path), terms, lay, mu, u, and its log the rows log_rng[i].
    status (N, 2): run_one's (status, control step) per needle."""
    for i in prange(sp.shape[0]):
        a0, a1 = path_rng[i, 0], path_rng[i, 1]
        st, kc = run_one(sp[i], hp[i], lp[i], ap[i], gp[i], pp[i], P[a0:a1], R[a0:a1], K[a0:a1],
                         terms[term_rng[i, 0]:term_rng[i, 1]], lay[lay_rng[i, 0]:lay_rng[i, 1]],
                         mu[mu_rng[i, 0]:mu_rng[i, 1]], u[u_rng[i, 0]:u_rng[i, 1]], log[log_rng[i, 0]:log_rng[i, 1]])
        status[i, 0], status[i, 1] = st, kc
