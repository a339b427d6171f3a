"""Compiled twin (numba, no fastmath) of the tip-state estimator as the lockstep chain drives it.

Mirrors, operation for operation where numpy's own order is known (its BLAS/LAPACK products and
inverse are summed in natural order here, so agreement is to round-off):

    coefficients, coefficient_rates, so3_exp, so3_log      pbn_estimator.so3
    commands, model_step, propagate                         pbn_estimator.model (eqs. 1, 10, 16)
    direction_residual, residual                            pbn_estimator.measurement
    advance, kalman, inject, gated_update, place, replay    pbn_estimator.eskf.TipStateEstimator
    predict, update, reset                                  (its public API)
    eskf_step, eskf_on_pose, eskf_on_joints                 pbn_estimator.stepper.EstimatorStepper
    eskf_summary                                            pbn.loop.estimator_summary

Derivation: docs/derivation.md, "Tip-state estimation (error-state EKF)". The estimator's state
lives in five float arrays the caller allocates (`eskf_pack` builds them from the configs):

    ep   (EP_LEN,)          parameters (E_*): dof, noise, gate, latency, q, P0, EFM, eq. (9)'s B
    st   (ST_LEN,)          scalars (ST_*): flags, counters, the pending pose, the last output
    hist (cap, REC_LEN)     the history ring: one record per row (R_*: t, p, R, f, P, u, sample)
    nisr (nis_window,) u1   the recent NIS values' "inside the 95 % band" flags (log()'s window)
    wk   (WK_LEN,)          scratch (no heap array per step)

Lockstep only (the in-process chain, StepChain.step): per stamp one pose (eskf_on_pose: present
and accepted by the pose gate, missing, or rejected by it; the caller runs the gate), then the
joint states of the same stamp (eskf_on_joints), stamps strictly increasing, never halted. The
history keeps only the records a later sample can reach (the one at or before the newest
sample time onwards): in lockstep every sample is at t_k - latency, after the previous one.

Like kernels.py (numba issue 6845: the cache checks only the compiled function's own file) this
file holds its callees: the helpers under "copies" are kernels.py's, character for character
(tested), and go when these functions move into kernels.py.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pbn_estimator.history import EPS_T
from pbn_estimator.so3 import SMALL
from pbn_interfaces_py.units import MM_PER_M

# ---- ep: parameters
E_DOF, E_RP, E_RT, E_GATE, E_LAT, E_SPAN = 0, 1, 2, 3, 4, 5   # dof, sigma_p^2, sigma_theta^2, NIS gate, s, s
E_Q = 6                 # 8: diagonal of Q per second (process_noise(..., 1.0))
E_P0 = 14               # 8: diagonal of P0
E_KMIN, E_KMAX, E_V1, E_OFF = 22, 23, 24, 25   # the model needle's EFM, v1, offset_ref
E_B = 26                # 8: the 2x4 B of eq. (9), row-major
E_BAND_LO, E_BAND_HI = 34, 35   # the NIS band holding 95 % of chi-square(dof)
EP_LEN = 36

# ---- st: scalars
ST_INIT, ST_HEAD, ST_N = 0, 1, 2   # filter initialised; history ring: first row, records
ST_U = 3                # 3: the input held (v1, delta_y, delta_z)
ST_ACC, ST_NIS = 6, 7   # accepted since the last predict (-1 None, 0, 1); last NIS (NaN before any)
ST_UPDATES, ST_REJ_GATE, ST_REJ_STALE, ST_PREDICTS = 8, 9, 10, 11   # the filter's counts
ST_PRED_ONLY, ST_STEPS, ST_REJ_POSES = 12, 13, 14                   # the stepper's and its pose gate's
ST_NIS_NEXT, ST_NIS_LEN, ST_NIS_IN = 15, 16, 17   # NIS window: next slot, values, values in the band
ST_PEND, ST_PEND_NS, ST_PEND_P, ST_PEND_Q = 18, 19, 20, 23   # the pose waiting for its joints (code, ns, p, q)
ST_LAST_NS, ST_ERR = 27, 28                      # last step's stamp (-1: none); ERR_* (0: none)
ST_OUT_P, ST_OUT_PM, ST_OUT_Q, ST_OUT_V, ST_OUT_SD = 29, 32, 35, 39, 41  # the last estimate
ST_LEN = 42

# ---- hist: one record per row
R_T, R_P, R_R, R_F, R_C, R_U, R_M, R_ZP, R_ZR = 0, 1, 4, 13, 15, 79, 82, 83, 86
REC_LEN = 95            # t, p (3), R (9, row-major), f (2), P (64), u (3), has sample, sample p (3), R (9)

# ---- wk: scratch
W_X, W_Y, W_M, W_NU, W_W, W_S, W_SI, W_IKH, W_T, W_DX = 0, 42, 69, 133, 139, 187, 223, 259, 323, 387
WK_LEN = 395            # X 3x14, Y 3x9, M 8x8, nu 6, W 8x6, S, S^-1 6x6, IKH, T 8x8, dx 8

# ---- pose codes (eskf_on_pose), error codes (st[ST_ERR]), no pending pose
POSE_OK, POSE_MISSING, POSE_REJECTED, NO_POSE = 0, 1, 2, -1
ERR_FULL, ERR_MEAS, ERR_ORDER = 1, 2, 3   # history ring full; 2nd sample on a record; not lockstep


# ===================================================================== copies of kernels.py's helpers
@njit(cache=True)
def through_metres(v):
    """A length in mm as it comes back from a message in metres (pbn_interfaces_py.units)."""
    return (v / MM_PER_M) * MM_PER_M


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


@njit(cache=True)
def gain_of_offset(kmin, kmax, dy, dz):
    """EFM gradient K(theta_d) of eq. (16) for a projected offset (dy, dz), no trig (pbn_interfaces_py.efm)."""
    r2 = dy * dy + dz * dz
    if r2 <= 1e-300:
        return kmin
    s = 2.0 * dy * dz / r2
    return kmin + (kmax - kmin) * s * s


# ===================================================================== SO(3) (so3.py)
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


# ===================================================================== Python side (moves to pack.py)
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
    ep = np.zeros(EP_LEN)
    r = measurement.noise(dof, cfg.sigma_p_mm, cfg.sigma_theta_rad)
    ep[E_DOF], ep[E_RP], ep[E_RT] = dof, r[0], r[3]
    ep[E_GATE], ep[E_LAT], ep[E_SPAN] = gate.threshold(cfg.gate_probability, dof), cfg.latency, cfg.history
    ep[E_Q:E_Q + 8] = model.process_noise(cfg.q_p, cfg.q_theta, cfg.q_f, 1.0)
    sd = [cfg.p0_p_mm] * 3 + [cfg.p0_theta_rad] * 3 + [cfg.p0_f] * 2
    if cfg.five_dof:
        sd[3] = cfg.p0_roll_rad
    ep[E_P0:E_P0 + 8] = np.square(sd)
    efm = needle.efm
    ep[E_KMIN], ep[E_KMAX], ep[E_V1], ep[E_OFF] = efm.kmin, efm.kmax, needle.v1, needle.offset_ref
    ep[E_B:E_B + 8] = np.asarray(B, dtype=float).reshape(-1)
    ep[E_BAND_LO], ep[E_BAND_HI] = gate.band(dof)
    st = np.zeros(ST_LEN)
    eskf_clear(st)
    hist = np.zeros((history_capacity(cfg.latency, period), REC_LEN))
    return ep, st, hist, np.zeros(cfg.nis_window, dtype=np.uint8), np.zeros(WK_LEN)
