# Case 1: the HLC's and the LLC's gains tuned for margin over a distribution of scenarios (issue 14).
#   pbn tune --config config/case1.yaml --spec studies/tune_case1.yaml --out runs/tune_case1
# Every trial runs its gains on the SAME 16 scenarios (drawn once with scenarios.seed: common random
# numbers), so trials differ by their gains only. Interrupt (Ctrl-C) and rerun the same command to
# resume; OUT/best.yaml is config/case1.yaml with the best gains, its header saying where they came from.
description: "Case 1: HLC c2, kb, kc, d1, d2 and LLC kp, kd, lam over disturbance, initial error, plant Kmin/Kmax, noise"
gains:                      # log-uniform: a gain's scale matters, not its offset
  hlc.c2: {low: 0.01, high: 1.5, log: true}     # tuned 0.066 (paper 1.24)
  hlc.kb: {low: 1.0, high: 20.0, log: true}     # tuned 5 (paper 15) [1/s]
  hlc.kc: {low: 1.0, high: 20.0, log: true}     # tuned 5 (paper 15) [1/s]
  hlc.d1: {low: 20.0, high: 300.0, log: true}   # tuned 70 (paper 150) [mm]
  hlc.d2: {low: 20.0, high: 300.0, log: true}   # tuned 70 (paper 150) [mm]
  llc.kp: {low: 20.0, high: 1280.0, log: true}  # tuned from 320 (paper 40; slotine_li, matched: Kpd Lambda)
  llc.kd: {low: 2.5, high: 160.0, log: true}    # tuned from 42 (paper 10; matched: Kpd + Lambda)
  llc.lam: {low: 0.5, high: 40.0, log: true}    # tuned from 10 (paper 3.5) [1/s]
  llc.deriv_tau: {low: 0.005, high: 0.5, log: true}  # 0.05 s (not in the paper): low-pass of the derivative e'
fixed:
  sim.dt: 0.01              # dt = 0.01 s agrees with 0.001 s to 1e-3 mm (docs/tuning.md); 10x faster
scenarios:
  n: 16
  seed: 14
  params:
    disturbance.scale: {dist: uniform, low: 0.5, high: 1.5}                   # x f(omega) of Case 1
    sim.initial_error: {dist: uniform, low: 0.0, high: 1.5, relative: true}    # x [-2.2, 1.1, 1.3 mm, 0.02, 0.01, -0.03 rad]
    # plant mismatch: the TRUE needle's Kmin/Kmax +-5 % of the model's, which every controller keeps
    # (needle:). (needle.kmin/kmax, relative: true, would vary model and plant alike instead; a model
    # Kmax below 0.951 x 0.015 1/mm cannot plan the paper path: a failed run.)
    plant.kmin_scale: {dist: uniform, low: 0.95, high: 1.05}
    plant.kmax_scale: {dist: uniform, low: 0.95, high: 1.05}
    plant.actuator_tau: {dist: uniform, low: 0.0, high: 0.05}                  # [s] segment drive lag, 0-50 ms
    sim.tracker_noise_mm: {dist: uniform, low: 0.0, high: 0.02}               # 0-20 um, 1 sigma
    sim.seed: {dist: randint, low: 0, high: 999999}                            # the noise stream
objective:
  metric: position_error_mm.rms       # RMS of |r| for t >= 20 s [mm]
  aggregate: mean                     # or max, or quantile (q: 0.9) for the worst scenarios
  failure_penalty: 10.0               # [mm] a failed run's value, and the cap of a finished one's
  constraints:
    - {metric: bound_violations, below: 1}    # a run that leaves the offset box or rate counts as failed
trials: 300
gain_jitter: 0.2                      # every scenario's gains x a factor in [0.8, 1.2] (drawn once): the objective
                                      # scores the gains' +-20 % neighbourhood, so the tuned point has margin
sampler: tpe
seed: 0
baseline: true                        # trial 0 = config/case1.yaml's gains, the number to beat
validate: {n: 32}                     # the best gains on 32 fresh scenarios at the end (overfitting check)
