# Case 1: the HLC's (c1 too) and the LLC's gains tuned for MARGIN with a realistic tracker (issue 14).
#   NUMBA_NUM_THREADS=1 nice -n 10 pbn tune --config config/case1.yaml --spec studies/tune_margin_case1.yaml --out runs/tune_margin_case1
# Every trial runs its gains on the SAME 16 scenarios (common random numbers), all with an Aurora-like
# tracker (40 Hz, 0.05 mm / 0.002 rad white noise, the tip-state estimator on, as in config/case1.yaml),
# each scenario's gains jittered by +-20 % (gain_jitter), and on the nominal run (the config as shipped,
# perfect 100 Hz tracker) with every single gain of the margin check x0.8 and x1.2 (margin:). The objective
# is the 0.9-quantile of the scenarios' RMS plus the worst single-gain change's nominal RMS: a point on
# an edge (today's hlc.c1 x0.8: 3.4x the tuned RMS) scores badly even when its own run is good.
description: "Case 1 for margin: HLC c1, c2, kb, kc, d1, d2, LLC kp, kd, lam; Aurora-like scenarios; worst single-gain +-20 %"
gains:                      # log-uniform around the shipped point (session-2 HLC, matched Slotine-Li LLC)
  hlc.c1: {low: 0.5, high: 2.5, log: true}      # shipped 1.1 (paper 1.1)
  hlc.c2: {low: 0.02, high: 0.3, log: true}     # shipped 0.066 (paper 1.24)
  hlc.kb: {low: 1.5, high: 15.0, log: true}     # shipped 5 [1/s]
  hlc.kc: {low: 1.5, high: 15.0, log: true}     # shipped 5 [1/s]
  hlc.d1: {low: 30.0, high: 200.0, log: true}   # shipped 70 [mm]
  hlc.d2: {low: 30.0, high: 200.0, log: true}   # shipped 70 [mm]
  llc.kp: {low: 50.0, high: 1200.0, log: true}  # shipped 320 (matched: Kpd Lambda)
  llc.kd: {low: 8.0, high: 150.0, log: true}    # shipped 42 (matched: Kpd + Lambda)
  llc.lam: {low: 2.0, high: 30.0, log: true}    # shipped 10 [1/s]
fixed:
  sim.dt: 0.01              # at 100 Hz control dt = 0.01 s agrees with 0.001 s to 1e-5 mm (docs/tuning.md)
scenarios:
  n: 16
  seed: 41
  params:
    # the Aurora-like tracker (config/case1_aurora.yaml's rate and noise, 6-DOF: what pbn_fast runs)
    sim.tracker_rate: {dist: choice, values: [40.0]}                          # [Hz]
    sim.tracker_noise_mm: {dist: choice, values: [0.05]}                      # [mm] 1 sigma
    sim.tracker_noise_rad: {dist: choice, values: [0.002]}                    # [rad] 1 sigma
    sim.seed: {dist: randint, low: 100, high: 999999}                         # the noise stream (not the check's 1, 2, 3, 7)
    disturbance.scale: {dist: uniform, low: 0.5, high: 1.5}                   # x f(omega) of Case 1
    sim.initial_error: {dist: uniform, low: 0.0, high: 1.5, relative: true}    # x [-2.2, 1.1, 1.3 mm, 0.02, 0.01, -0.03 rad]
    plant.kmin_scale: {dist: uniform, low: 0.95, high: 1.05}                  # the TRUE needle +-5 %
    plant.kmax_scale: {dist: uniform, low: 0.95, high: 1.05}
    plant.actuator_tau: {dist: uniform, low: 0.0, high: 0.05}                  # [s] segment drive lag, 0-50 ms
objective:
  metric: position_error_mm.rms       # RMS of |r| for t >= 20 s [mm]
  aggregate: quantile                 # the worst scenarios, not the mean
  q: 0.9
  failure_penalty: 10.0               # [mm] a failed run's value, and the cap of a finished one's
  constraints:
    - {metric: bound_violations, below: 1}
margin:                               # + the worst nominal RMS over every single gain x0.8 / x1.2
  factor: 0.2
  weight: 1.0
  measure: worst
  gains: [hlc.c1, hlc.c2, hlc.ka, hlc.kb, hlc.kc, hlc.d1, hlc.d2, llc.kp, llc.kd]   # the tuning.margin table's
trials: 600
gain_jitter: 0.2
sampler: tpe
seed: 1
baseline: true                        # trial 0 = config/case1.yaml's gains, the number to beat
validate: {n: 32}                     # the best gains on 32 fresh scenarios at the end (overfitting check)
