# Case 1, TUNED set. Same plant, path, disturbances and bounds as config/paper_case1.yaml;
# only the controllers (gains, the LLC's reading, the tip-state estimator), the control rate and the allocator's
# neutral offset differ, each marked "TUNED" with the reason (evidence: docs/tuning.md).
# Units: mm, s, rad, 1/mm.
description: "Tuned gains, Case 1: low-frequency disturbances (Sec. III-B)"
path:
  kind: paper            # K1 = 0.012 sin(0.01 pi s), K2 = 0.011 sin(0.02 pi s)  [1/mm]
  length: 120.0          # insertion length s [mm]
needle:
  v1: 1.0                # insertion velocity [mm/s]
  kmax: 0.015            # maximum curvature, one forward segment [1/mm]
  kmin: 0.0125           # NOT in the paper: two forward segments [1/mm]; docs/derivation.md, "EFM"
  offset_ref: 35.0       # NOT in the paper: projected offset of delta_pr = 1 [mm] (= b_upper)
hlc:
  c1: 1.1
  c2: 0.0039             # TUNED (paper 1.24): c2/c1 = 0.0035 1/mm, the lateral loop's position gain; with
                         # kb, d1 below the linearised lateral loop is critically damped at ~0.1 rad/s
  ka: 0.8                # [1/s]
  kb: 0.17               # TUNED (paper 15) [1/s]: the angle loop at the rate the segments can change the
  kc: 0.19               # TUNED (paper 15) [1/s]  curvature, kb Kmax v1 ~ 2.4e-3 rad/s^2 (docs/derivation.md)
  d1: 26.5               # TUNED (paper 150) [mm]
  d2: 39.0               # TUNED (paper 150) [mm]
  approach_limit: 0.063  # TUNED (NOT in the paper: eq. 5 unbounded) [rad]: each channel's approach heading
                         # bounded, so a large initial error is not approached faster than the segments can
                         # unwind (docs/derivation.md, "Approach heading bound"; docs/tuning.md §3.2)
llc:
  mode: adaptive         # adaptive | pd | ideal
  form: slotine_li       # TUNED (default rate): u drives the offset command's acceleration and s = e' + Lambda e
                         # the update, the reading of the paper's proof (eqs. 13-15); docs/tuning.md §4.1
  kp: 1280.0             # TUNED (paper 40): kp = Kpd Lambda, kd = Kpd + Lambda with Kpd = 32 ("matched",
  kd: 72.0               # TUNED (paper 10)   the structure of the proof); Lambda 40 rather than 10: behind a
                         # 50 ms actuator lag the slower HLC keeps the LLC's steady error, ~1/kp (§4.1);
                         # pbn tune's gains are not used: worse with an Aurora-like tracker (§3.1)
  n_rbf: 25              # m RBFs per channel, equally spaced on [rbf_min, rbf_max]
  rbf_min: -0.03         # [rad/s] (the paper's "[-0.03 0.03] mm^-1" times v1 = 1 mm/s)
  rbf_max: 0.03
  sigma: 0.01            # [rad/s]
  gamma: 15.0            # Gamma = 15 I
  lam: 40.0              # TUNED (paper 3.5) [1/s]: Lambda of the matched gains
estimator:                # the tip-state filter (docs/derivation.md, "Tip-state estimation"): the HLC and
  enabled: true           # the LLC use its pose and realised commands instead of raw tracker samples
  sigma_p_mm: 0.05        # [mm] tracker noise the filter assumes (Aurora-like; robust to a perfect tracker)
  sigma_theta_rad: 0.002  # [rad]
  q_f: 2.0e-6             # TUNED (library default 1e-7) [(1/mm)^2/s]: f follows the Sec. III-B terms; chosen
                          # with the HLC gains above: 5e-5 let the tracker's angle noise into the realised
                          # commands (Aurora-like final 0.09 mm; docs/tuning.md §3.2)
allocator:
  b_lower: 0.0           # [mm]
  b_upper: 35.0          # [mm]
  rate_max: 2.0          # v_upper = -v_lower = 2 [mm/s]
  weights: [1.0, 1.0, 1.0, 1.0]   # Q = I (not given in the paper)
  neutral: 17.5          # TUNED (eq. 8 as printed: 0) [mm]: minimise |S - 17.5|^2 instead of |S|^2.
                         # Same projected offsets, but both segments of a pair can move, so the
                         # curvature can change twice as fast (docs/tuning.md)
sim:
  dt: 0.001              # [s] (ODE4 fixed step; the paper does not give it)
  duration: 120.0        # [s] = 120 mm at 1 mm/s
  tracker_rate: 100.0    # [Hz] EM tracker; the controllers run once per sample (plant at 1/dt)
                         # TUNED (paper configs: 0, the controllers at every plant step, 1 kHz): a real EM
                         # tracker's rate; at 250-1000 Hz the errors change little (docs/tuning.md §3, tuning.rate)
  initial_error: [-2.2, 1.1, 1.3, 0.02, 0.01, -0.03]   # [x_e, y_e, z_e (mm), phi_e, theta_e, psi_e (rad)]
  initial_offsets: [17.5, 17.5, 17.5, 17.5]            # [mm] "initial relative offset zero": all
                                                       # segments level (B S = 0), at the neutral
disturbance:
  # f(omega), added to the curvature gradient K of each channel (eq. 10) [1/mm]; t in s.
  terms:
    # v_y1 = 0.01 sin(0.01 pi t) + 0.001 cos(0.06 pi t) - 0.001, whole insertion
    - {label: vy1, channel: y, kind: sin, amp: 0.01, omega: 0.031415926535897934}
    - {label: vy1, channel: y, kind: cos, amp: 0.001, omega: 0.18849555921538758}
    - {label: vy1, channel: y, kind: const, amp: -0.001}
    # v_z1 = 0.001 cos(0.01 pi t) + 0.001 cos(.006 pi t) - 0.003, whole insertion
    # (".006 pi" read verbatim as 0.006 pi rad/s; it may be a typo of 0.06 pi)
    - {label: vz1, channel: z, kind: cos, amp: 0.001, omega: 0.031415926535897934}
    - {label: vz1, channel: z, kind: cos, amp: 0.001, omega: 0.018849555921538757}
    - {label: vz1, channel: z, kind: const, amp: -0.003}
    # v_y2 = .003 sin(0.01 pi t - pi/4), after 20 s (the printed unbalanced ")" ignored)
    - {label: vy2, channel: y, kind: sin, amp: 0.003, omega: 0.031415926535897934, phase: -0.7853981633974483, t_start: 20.0}
    # v_z2 = -0.001 sin(0.03 pi t) + 2.6e-5 t, after 20 s (t is absolute time)
    - {label: vz2, channel: z, kind: sin, amp: -0.001, omega: 0.09424777960769379, t_start: 20.0}
    - {label: vz2, channel: z, kind: ramp, amp: 2.6e-5, t_start: 20.0}
