# Case 1 robustness study: PD vs adaptive LLC over 500 perturbed conditions each (1,000 runs).
#   pbn sweep --config config/case1.yaml --spec studies/robustness.yaml --out runs/robustness
# The 500 random samples are drawn once (random.seed) and crossed with the grid, so PD and
# adaptive see identical conditions (paired comparison). Interrupt and rerun to resume.
description: "Case 1 robustness: disturbance scale, true Kmin/Kmax and actuator lag, initial error, tracker noise, seeds; PD vs adaptive"
fixed:
  sim.dt: 0.01          # dt = 0.01 s agrees with 0.001 s to 1e-3 mm (docs/tuning.md)
  sim.duration: 120.0   # the whole 120 mm insertion
grid:
  llc.mode: [pd, adaptive]
random:
  n: 500                # samples per LLC mode
  seed: 20261214
  params:
    disturbance.scale: {dist: uniform, low: 0.5, high: 2.0}                # x f(omega) of Case 1
    # plant mismatch (issue 14): the TRUE needle the sim integrates differs from the model every
    # controller keeps (needle: of config/case1.yaml). Kmin/Kmax +-10 %: a true Kmax below 0.951 x
    # 0.015 1/mm cannot bend as the paper path asks at s = 30 mm; such runs are counted apart as
    # infeasible (metrics feasibility.feasible, pbn.feasibility), not as controller failures.
    plant.kmin_scale: {dist: uniform, low: 0.9, high: 1.1}
    plant.kmax_scale: {dist: uniform, low: 0.9, high: 1.1}
    plant.actuator_tau: {dist: uniform, low: 0.0, high: 0.05}              # [s] segment drive lag, 0-50 ms
    sim.initial_error: {dist: uniform, low: 0.0, high: 2.0, relative: true} # x [-2.2, 1.1, 1.3 mm, 0.02, 0.01, -0.03 rad]
    sim.tracker_noise_mm: {dist: uniform, low: 0.0, high: 0.020}           # 0-20 um, 1 sigma
    sim.seed: {dist: randint, low: 0, high: 999999}                        # tracker noise stream
success: {metric: position_error_mm.final, below: 0.1}
# a true Kmin > true Kmax (kmin_scale x 0.0125 > kmax_scale x 0.015: only with kmax_scale < 0.917, infeasible
# anyway) is an invalid config: record it as an "invalid" row instead of refusing the whole sweep
on_invalid: record
