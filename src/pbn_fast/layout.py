"""Where each scalar sits in the parameter vectors the kernels take (pbn_fast.pack fills them).

One float64 vector per concern, so that a batch is a 2-D array of them (one row per needle):
sp (needle, sim, tracker model, true plant and actuator), hp (HLC), lp (LLC), ap (allocator and the sim's last line),
gp (pose gate), pp (reference path table); `terms` has one row per disturbance term, `lay`
one per tissue layer.
"""

from __future__ import annotations

# ---- sp: needle, sim, tracker model
V_V1, V_KMIN, V_KMAX, V_OFF = 0, 1, 2, 3          # mm/s, 1/mm, 1/mm, mm
S_DT, S_DTC, N_EVERY, N_STEPS, S_NCTRL = 4, 5, 6, 7, 8  # plant dt, control period (s), steps
S_X0 = 9                                          # 6: initial state (mm, rad)
S_S0 = 15                                         # 4: initial offsets (mm)
B0 = 19                                           # 8: the 2x4 matrix B of eq. (9), row-major
N_DELAY, N_DRIFTS, N_NOISY, N_PERFECT = 27, 28, 29, 30
T_NOISE_MM, T_NOISE_RAD, T_WALK_MM, T_WALK_RAD = 31, 32, 33, 34
# the true plant (pbn_sim.plant_config.PlantConfig): its needle, gradient model and actuator
V_PKMIN, V_PKMAX, V_POFF, V_PISO, V_PKMEAN = 35, 36, 37, 38, 39   # 1/mm, 1/mm, mm, flag, 1/mm
U_IDEAL, U_ALPHA, U_HALF, U_DELAY = 40, 41, 42, 43   # SegmentActuator: ideal, alpha, half play (mm), delay steps
T_DROPOUT, S_EST = 44, 45   # the tracker's dropout probability; the tip-state estimator enabled
T_FIVE, T_ROLL_REF = 46, 47  # a 5-DOF sensor (flag); 3: RollTransport's roll reference (unit)
SP_LEN = 50
# the tracker's draws (kernels.uniform, gauss): [next uniform, the pair's second normal cached, its value]
RNG_LEN = 3
# the 5-DOF roll transport's frame (kernels.roll_frame): has a frame, x (3), y (3)
ROLL_LEN = 7
# what kernels._sample gives: a sample, none (a dropout), or a frame RollTransport refuses
SAMPLE_MISSING, SAMPLE_OK, SAMPLE_BAD_FRAME = 0, 1, 2

# ---- hp: HLC, eqs. (3)-(5)
H_KA, H_KB, H_KC, H_D1, H_D2, H_G, H_SY, H_PRINTED, H_SATURATE, H_LIMIT = range(10)
HP_LEN = 10

# ---- lp: LLC, eqs. (10)-(12)
(L_MODE, L_KP, L_KD, L_K, L_GAMMA, L_LAM, L_DERIV_TAU, L_EST_TAU, L_GUARD, L_KNOM, L_AMAX, L_GAIN_READING,
 L_FORM, L_GRID) = range(14)
LP_LEN = 14
FORMS = {"rate": 0.0, "slotine_li": 1.0}  # what u drives: the offset command's rate, or its acceleration
LAYOUTS = {"rows": 0.0, "grid": 1.0}      # grid: mu holds the n^2 centres' mu_y, then their mu_z
# the LLC's state (kernels.llc_step): has_e_prev, e_prev (2), e' (2), slotine_li's r (2), has_d_prev, d_prev (2)
LLC_ST_LEN = 10
MODE_ADAPTIVE, MODE_PD, MODE_IDEAL = 0.0, 1.0, 2.0
MODES = {"adaptive": MODE_ADAPTIVE, "pd": MODE_PD, "ideal": MODE_IDEAL}
GUARD_FREEZE, GUARD_OFF, GUARD_PROJECTION = 0.0, 1.0, 2.0
GUARDS = {"freeze": GUARD_FREEZE, "off": GUARD_OFF, "projection": GUARD_PROJECTION}
GAMMA_READINGS = {"inverse": 0.0, "gain": 1.0}  # the update rate dt / gamma or dt gamma

# ---- ap: allocator, eqs. (8)-(9), and the sim's last-line limits (the same bounds)
A_BLO, A_BUP, A_RATE, A_W0, A_NEUTRAL = 0, 1, 2, 3, 7
AP_LEN = 8

# ---- gp: pose gate
G_JUMP_MM, G_JUMP_RAD, G_WS_MIN, G_WS_MAX, G_QTOL = 0, 1, 2, 5, 8
GP_LEN = 9

# ---- pp: path table scalars
P_S0, P_DS, P_N, P_SMIN, P_SMAX = range(5)
PP_LEN = 5

# ---- lay: one row per tissue layer (PlantConfig.layers)
Y_FROM, Y_SCALE = 0, 1
LAY_LEN = 2

# ---- terms: one row per disturbance term
D_ISY, D_KIND, D_AMP, D_OMEGA, D_PHASE, D_TSTART = range(6)
TERM_LEN = 6
KINDS = ("sin", "cos", "const", "ramp")  # kind index = position here (the kernel's branches)

# ---- run_one's status
ST_OK, ST_PITCH, ST_GATE, ST_BLOCKED, ST_ESTIMATOR, ST_FRAME = 0, 1, 2, 3, 4, 5
STATUS = {ST_OK: "ok", ST_PITCH: "tip pitch left the model's domain (pbn_sim raises StateError)",
          ST_GATE: "the pose gate rejected (or nearly rejected) a pose",
          ST_BLOCKED: "the allocator blocked an out-of-bounds allocation",
          ST_ESTIMATOR: "the tip-state estimator's history ring overflowed or its lockstep order broke",
          ST_FRAME: "the 5-DOF sensor's roll transport refused a frame (RollTransport raises BadFrame)"}

N_COLUMNS = 26  # pbn.loop.COLUMNS


# ======================================================================= tip-state estimator
# (kernels' eskf_*: the error-state EKF of pbn_estimator in lockstep; pack.eskf_pack fills them)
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
