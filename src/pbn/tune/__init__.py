"""Gains tuned for margin, not for one run: `pbn tune --config C --spec S --out DIR`.

A tune searches controller gains with an optuna sampler (TPE by default); every trial runs its
gains on the SAME scenarios (common random numbers: drawn once, like a sweep's random samples)
and scores them by an aggregate over the scenarios, failed runs counted as a penalty. The study
lives in DIR/journal.log (optuna JournalStorage, a file: no database), so rerunning the same
command resumes it to `trials` finished trials.

Spec (YAML); gains, fixed and scenario parameters are dotted keys of the run configuration, as
in a sweep spec (pbn.sweep):

    gains:                        # searched: [low, high], log-uniform with log: true
      hlc.kb: {low: 1, high: 15, log: true}
      llc.kp: {low: 0.5, high: 2, log: true, relative: true}   # factors of the base value
    fixed: {sim.dt: 0.01}         # for every run of the study (not written into best.yaml)
    scenarios:                    # a sweep's random: section, drawn once with seed
      n: 16
      seed: 1
      params:
        disturbance.scale: {dist: uniform, low: 0.5, high: 1.5}
        sim.initial_error: {dist: uniform, low: 0, high: 1.5, relative: true}
        sim.seed: {dist: randint, low: 0, high: 999999}
    objective:
      metric: position_error_mm.rms          # a key of metrics.json (pbn.metrics.flatten)
      aggregate: mean                        # mean | max | quantile (with q: 0.9)
      failure_penalty: 10.0                  # a failed or constraint-breaking run's value (the cap)
      constraints: [{metric: bound_violations, below: 1}]
    margin:                       # optional: + weight x the worst nominal run with one gain x0.8 / x1.2
      factor: 0.2                 # (pbn.tune.margin; gains: default the searched ones)
      weight: 1.0
      measure: worst              # worst (the metric) | ratio (worst / nominal)
    trials: 200
    sampler: tpe                  # tpe | random | cma (pycma's ask/tell; pbn.tune.sampler)
    seed: 0
    baseline: true                # trial 0 = the base config's gains
    validate: {n: 16, seed: 1001} # the best gains on fresh scenarios at the end (default n: scenarios.n)

Outputs in DIR: journal.log (the study), tune.json, scenarios.json, trials.csv, history.png,
best.yaml (the base config with the best gains, its header recording where they came from),
summary.json (pbn.tune.outputs).

Modules: spec (the spec, validated), scenarios (the scenarios and a trial's configs, on
pbn.sweep.plan), objective (a trial's score), margin (the single-gain term of the score),
evaluate (the Evaluator: pbn_fast when it supports the configs, else pbn.sweep.run_one on worker
processes), sampler (TPE, random, CMA-ES), study (`tune`, end to end), outputs.
"""

from .._optional import require

require("optuna", "tune", "pbn tune")

from .evaluate import Evaluator  # noqa: E402
from .objective import Objective, Score, score  # noqa: E402
from .spec import Gain, TuneSpec, load_spec, parse_spec  # noqa: E402
from .study import TuneResult, result_lines, tune  # noqa: E402

__all__ = ["Evaluator", "Gain", "Objective", "Score", "TuneResult", "TuneSpec", "load_spec", "parse_spec",
           "result_lines", "score", "tune"]
