"""Robustness sweeps of the in-process closed loop: `pbn sweep --config C --spec S --out DIR`.

A sweep runs `pbn.loop.run(cfg)` (or its compiled twin, pbn_fast) -> `pbn.metrics.compute_metrics`
for many variations of one base configuration and streams one row per run to DIR/runs.csv, then
writes summary figures and DIR/summary.json.

Spec (YAML); every parameter is a dotted key of the run configuration (`needle.kmax`,
`disturbance.scale`, `sim.initial_error`, `llc.mode`, `sim.seed`, an element as
`sim.initial_error.0`):

    fixed:                       # overrides applied to every run
      sim.dt: 0.01
      sim.duration: 120
    grid:                        # cartesian product of value lists
      llc.mode: [pd, adaptive]
      hlc.kb: {values: [0.8, 1.0, 1.2], relative: true}    # factors of the base value
    random:                      # n samples, drawn once with `seed` and crossed with the grid
      n: 500                     # (so every grid point sees the same samples: paired comparison)
      seed: 1
      params:
        disturbance.scale: {dist: uniform, low: 0.5, high: 2.0}
        needle.kmax: {dist: normal, mean: 1.0, std: 0.05, relative: true, low: 0.9, high: 1.1}
        sim.seed: {dist: randint, low: 0, high: 999999}        # inclusive
        sim.tracker_rate: {dist: choice, values: [50, 100]}
    success: {metric: position_error_mm.final, below: 0.1}     # or above:
    on_invalid: error            # error (default): any invalid run config stops the sweep before
                                 # it starts; record: such runs become rows with status "invalid"

`relative: true` multiplies the base config's value (element-wise for a list such as
sim.initial_error); the CSV column is then `KEY[rel]` and holds the factor.

Run ids are the first 12 hex digits of the SHA-256 of the run's complete resolved configuration
(base config + fixed + varied values), so rows are reproducible and an interrupted sweep resumes:
ids already in DIR/runs.csv are skipped (failed ones too, unless retry_failed).

Executors: "local" (default; an embedded dask.distributed.LocalCluster of `workers` processes,
one thread each), "dask" (an existing scheduler: `scheduler="tcp://host:8786"`), "serial"
(in-process, for debugging; also `workers=0`).

Engines (`engine=`, `pbn sweep --engine`): "auto" (default) runs the runs pbn_fast covers in
batches on the compiled chain (each local/dask task a batch of `batch` runs) and the others one
by one in pbn.loop.run; "python" is the per-run path (pbn.loop.run, one task per run); "fast"
refuses a plan with a run the chain does not cover. Same rows; `SweepResult.engines` says which
path each run took.

Modules: spec (the spec, validated; checks, dists), plan (configs and run ids), execute (one run,
the backends), store (runs.csv), summary (summary.json), figures, study (`sweep`, end to end).
"""

from .execute import run_one
from .figures import write_figures
from .plan import PlannedRun, plan, run_id_of
from .spec import Param, SweepSpec, load_spec, parse_spec
from .study import SweepResult, sweep
from .summary import result_lines, summarize

# columns that differ between identical runs (timings; wall_time_s: its name in runs.csv files of earlier versions)
TIMING_COLUMNS = ("wall_s", "insertion_wall_time_s", "wall_time_s", "real_time_factor")

__all__ = ["TIMING_COLUMNS", "Param", "PlannedRun", "SweepResult", "SweepSpec", "load_spec", "parse_spec", "plan",
           "result_lines", "run_id_of", "run_one", "summarize", "sweep", "write_figures"]
