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
SP_LEN = 44

# ---- hp: HLC, eqs. (3)-(5)
H_KA, H_KB, H_KC, H_D1, H_D2, H_G, H_SY, H_PRINTED, H_SATURATE = range(9)
HP_LEN = 9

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
ST_OK, ST_PITCH, ST_GATE, ST_BLOCKED = 0, 1, 2, 3
STATUS = {ST_OK: "ok", ST_PITCH: "tip pitch left the model's domain (pbn_sim raises StateError)",
          ST_GATE: "the pose gate rejected (or nearly rejected) a pose",
          ST_BLOCKED: "the allocator blocked an out-of-bounds allocation"}

N_COLUMNS = 26  # pbn.loop.COLUMNS
