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

The functions live in kernels.py (numba issue 6845: the cache checks only the compiled function's
own file, so the run kernel and the estimator it calls must share one), the layouts in layout.py,
eskf_pack in pack.py; this module re-exports them under the names above.
"""

from __future__ import annotations

from .kernels import (
    through_metres, rotation_to_quaternion, quaternion_to_rotation, project, _dl_split, _dl_mul, _dl_sum,
    hypot, gain_of_offset, coefficients, coefficient_rates, so3_exp, so3_log, commands, _x_rows,
    model_step, _f, propagate, advance, _idx, direction_residual, residual, invert, kalman, _joseph,
    _reset_jacobian, inject, _row, _slot, _drop, _prune_span, locate, eskf_clear, reset, predict, place,
    _push_nis, gated_update, replay, update, _output, eskf_step, eskf_on_pose, eskf_on_joints,
    eskf_summary,
)
from .layout import (
    E_DOF, E_RP, E_RT, E_GATE, E_LAT, E_SPAN, E_Q, E_P0, E_KMIN, E_KMAX, E_V1, E_OFF, E_B, E_BAND_LO,
    E_BAND_HI, EP_LEN, ST_INIT, ST_HEAD, ST_N, ST_U, ST_ACC, ST_NIS, ST_UPDATES, ST_REJ_GATE, ST_REJ_STALE,
    ST_PREDICTS, ST_PRED_ONLY, ST_STEPS, ST_REJ_POSES, ST_NIS_NEXT, ST_NIS_LEN, ST_NIS_IN, ST_PEND,
    ST_PEND_NS, ST_PEND_P, ST_PEND_Q, ST_LAST_NS, ST_ERR, ST_OUT_P, ST_OUT_PM, ST_OUT_Q, ST_OUT_V,
    ST_OUT_SD, ST_LEN, R_T, R_P, R_R, R_F, R_C, R_U, R_M, R_ZP, R_ZR, REC_LEN, W_X, W_Y, W_M, W_NU, W_W,
    W_S, W_SI, W_IKH, W_T, W_DX, WK_LEN, POSE_OK, POSE_MISSING, POSE_REJECTED, NO_POSE, ERR_FULL, ERR_MEAS,
    ERR_ORDER,
)
from .pack import eskf_pack, history_capacity

__all__ = [
    'through_metres', 'rotation_to_quaternion', 'quaternion_to_rotation', 'project', '_dl_split',
    '_dl_mul', '_dl_sum', 'hypot', 'gain_of_offset', 'coefficients', 'coefficient_rates', 'so3_exp',
    'so3_log', 'commands', '_x_rows', 'model_step', '_f', 'propagate', 'advance', '_idx',
    'direction_residual', 'residual', 'invert', 'kalman', '_joseph', '_reset_jacobian', 'inject',
    '_row', '_slot', '_drop', '_prune_span', 'locate', 'eskf_clear', 'reset', 'predict', 'place',
    '_push_nis', 'gated_update', 'replay', 'update', '_output', 'eskf_step', 'eskf_on_pose',
    'eskf_on_joints', 'eskf_summary', 'E_DOF', 'E_RP', 'E_RT', 'E_GATE', 'E_LAT', 'E_SPAN', 'E_Q',
    'E_P0', 'E_KMIN', 'E_KMAX', 'E_V1', 'E_OFF', 'E_B', 'E_BAND_LO', 'E_BAND_HI', 'EP_LEN', 'ST_INIT',
    'ST_HEAD', 'ST_N', 'ST_U', 'ST_ACC', 'ST_NIS', 'ST_UPDATES', 'ST_REJ_GATE', 'ST_REJ_STALE',
    'ST_PREDICTS', 'ST_PRED_ONLY', 'ST_STEPS', 'ST_REJ_POSES', 'ST_NIS_NEXT', 'ST_NIS_LEN', 'ST_NIS_IN',
    'ST_PEND', 'ST_PEND_NS', 'ST_PEND_P', 'ST_PEND_Q', 'ST_LAST_NS', 'ST_ERR', 'ST_OUT_P', 'ST_OUT_PM',
    'ST_OUT_Q', 'ST_OUT_V', 'ST_OUT_SD', 'ST_LEN', 'R_T', 'R_P', 'R_R', 'R_F', 'R_C', 'R_U', 'R_M',
    'R_ZP', 'R_ZR', 'REC_LEN', 'W_X', 'W_Y', 'W_M', 'W_NU', 'W_W', 'W_S', 'W_SI', 'W_IKH', 'W_T',
    'W_DX', 'WK_LEN', 'POSE_OK', 'POSE_MISSING', 'POSE_REJECTED', 'NO_POSE', 'ERR_FULL', 'ERR_MEAS',
    'ERR_ORDER', 'eskf_pack', 'history_capacity'
]
