# Case 1: a LOCAL search for margin at no nominal cost (issue 14's ship rule: no worse on every check).
#   NUMBA_NUM_THREADS=1 nice -n 10 pbn tune --config config/case1.yaml --spec studies/tune_local_case1.yaml --out runs/tune_local_case1
# One scenario, the nominal run itself (config/case1.yaml as shipped, perfect 100 Hz tracker), plus the worst
# nominal RMS over every single gain x0.8 / x1.2 (margin:): the objective is the nominal RMS plus the worst
# single-gain change's, over gains within -25 %..+33 % of the shipped ones. Its trials show how much margin
# can be had near the shipped point at how much nominal RMS (benchmarks/study_tune_margin.py --record:
# the best ratio among the trials no worse than the shipped gains). (A first version that counted every
# trial worse than the shipped nominal RMS as failed found none in 17 trials: a cliff TPE cannot climb.)
# studies/tune_margin_case1.yaml is the global search with an Aurora-like tracker.
description: "Case 1, local: nominal RMS + the worst single-gain +-20 % RMS, gains near the shipped ones"
gains:
  hlc.c1: {low: 0.825, high: 1.4667, log: true}     # shipped 1.1
  hlc.c2: {low: 0.0495, high: 0.088, log: true}     # shipped 0.066
  hlc.kb: {low: 3.75, high: 6.6667, log: true}      # shipped 5
  hlc.kc: {low: 3.75, high: 6.6667, log: true}      # shipped 5
  hlc.d1: {low: 52.5, high: 93.333, log: true}      # shipped 70
  hlc.d2: {low: 52.5, high: 93.333, log: true}      # shipped 70
  llc.kp: {low: 240.0, high: 426.67, log: true}     # shipped 320
  llc.kd: {low: 31.5, high: 56.0, log: true}        # shipped 42
  llc.lam: {low: 7.5, high: 13.333, log: true}      # shipped 10
fixed:
  sim.dt: 0.01              # at 100 Hz control dt = 0.01 s agrees with 0.001 s to 1e-5 mm (docs/tuning.md)
scenarios:
  n: 1
  seed: 0
  params:
    disturbance.scale: {dist: choice, values: [1.0]}   # the nominal run, as shipped
objective:
  metric: position_error_mm.rms
  aggregate: mean
  failure_penalty: 10.0
  constraints:
    - {metric: bound_violations, below: 1}
margin:
  factor: 0.2
  weight: 1.0
  measure: worst
  gains: [hlc.c1, hlc.c2, hlc.ka, hlc.kb, hlc.kc, hlc.d1, hlc.d2, llc.kp, llc.kd]
trials: 400
sampler: tpe
seed: 11
baseline: true
validate: 0
