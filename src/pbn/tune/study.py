"""One tune, start to end (`tune(config, spec, out)`, `pbn tune`): draw the scenarios once,
open (or resume) the optuna study in OUT/journal.log, run trials until the study has `trials`
finished ones (each: the sampler's gains on every scenario, through the Evaluator, scored by the
objective), then validate the best gains on fresh scenarios and write the outputs.

The study's name is the hash of the spec's identity and the base config (as its file says it),
so the same command resumes it, and a changed spec or config with the same OUT is refused (--force
discards the old study and starts over). One process per OUT (OUT/.lock). Ctrl-C stops after
the current trial (a second Ctrl-C abandons it: it is recorded as failed and not counted).
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import hashlib
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pbn_interfaces_py.errors import ConfigError

from .._optional import require
from ..outputs import make_dir, write_json
from ..sweep.execute import probe_columns
from ..sweep.plan import validate_config
from . import outputs as o
from .evaluate import Evaluator
from .margin import changes, margin_configs, margin_summary
from .objective import DEFAULT_REPORT, Score, penalty_score, score
from .sampler import distributions, make_sampler
from .scenarios import Scenarios, base_values, check_gains, draw, with_gains
from .spec import TuneSpec, digest, load_spec, parse_spec

JOURNAL, TUNE_JSON, SCENARIOS_JSON, LOCK = "journal.log", "tune.json", "scenarios.json", ".lock"
OWN_FILES = (JOURNAL, TUNE_JSON, SCENARIOS_JSON, o.TRIALS_CSV, o.HISTORY_PNG, o.BEST_YAML, o.SUMMARY_JSON)


@dataclass
class TuneResult:
    out: Path
    study: str
    trials: int                  # finished trials in the study
    target: int
    ran: int                     # trials run by this call
    best_trial: int | None
    best_value: float | None
    best_gains: dict
    validation: dict | None
    stopped: bool                # Ctrl-C: fewer than target
    wall_per_trial_s: float | None
    files: list[Path] = field(default_factory=list)
    summary: dict = field(default_factory=dict)


# ------------------------------------------------------------------ inputs
def _sha256_file(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _spec_of(spec) -> tuple[TuneSpec, str, str]:
    """(spec, its file or '', the file's SHA-256 or the identity's)."""
    if isinstance(spec, TuneSpec):
        return spec, "", digest(spec.identity())
    if isinstance(spec, dict):
        sp = parse_spec(spec)
        return sp, "", digest(sp.identity())
    return load_spec(spec), str(spec), _sha256_file(Path(spec))


def _config_identity(base_cfg, config) -> dict:
    """The base config as its file says it (the `extends` chain resolved), so that a field pbn
    gains later (with its default) does not make a running study another one; a RunConfig: all of it."""
    from pbn_interfaces_py.schema import to_dict

    from ..config import resolve_extends

    data = resolve_extends(Path(config)) if isinstance(config, (str, Path)) else to_dict(base_cfg)
    return {k: v for k, v in data.items() if k not in ("name", "base_dir", "description")}


def _check_scenarios(out: Path, scen: Scenarios, log: Callable[[str], None]) -> None:
    """Warn when the scenarios' resolved configs are not those OUT/scenarios.json recorded: same
    spec and config, but pbn changed (e.g. a config field added); the trials record which they saw."""
    try:
        old = [r["run_id"] for r in json.loads((out / SCENARIOS_JSON).read_text())]
    except (OSError, ValueError, KeyError, TypeError):
        return
    if old != scen.ids:
        log(f"[pbn] tune: warning: the scenarios' resolved configs differ from those in {out / SCENARIOS_JSON} "
            "(pbn changed since the study began, e.g. a new config field); the trials' `scenarios` digest in "
            "the journal tells them apart")


def _check_metrics(scen: Scenarios, sp: TuneSpec) -> tuple[str, ...]:
    """The report metrics that exist; ConfigError naming the objective's, a constraint's or a
    report entry's metric that metrics.json does not have."""
    cols = probe_columns(list(scen.runs[:5]))
    if not cols:
        return sp.report
    known = "a metric of metrics.json: " + ", ".join(c for c in cols if c not in ("config", "llc"))
    if sp.objective.metric not in cols:
        raise ConfigError("objective.metric", sp.objective.metric, known)
    for i, c in enumerate(sp.objective.constraints):
        if c.metric not in cols:
            raise ConfigError(f"objective.constraints[{i}].metric", c.metric, known)
    if sp.report is not DEFAULT_REPORT:
        for i, m in enumerate(sp.report):
            if m not in cols:
                raise ConfigError(f"report[{i}]", m, known)
    return tuple(m for m in (sp.objective.metric, *(c.metric for c in sp.objective.constraints), *sp.report)
                 if m in cols)


# ------------------------------------------------------------------ the study
@contextlib.contextmanager
def _lock(out: Path):
    import fcntl

    f = open(out / LOCK, "w")
    try:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ConfigError("--out", str(out), f"a folder no other `pbn tune` is using (one holds {out / LOCK})") from None
        yield
    finally:
        f.close()


def _storage(out: Path):
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    return JournalStorage(JournalFileBackend(str(out / JOURNAL)))


def _changed(out: Path, identity: dict) -> str:
    """Which parts of the spec/config differ from those OUT/tune.json records ('' if unknown)."""
    try:
        old = json.loads((out / TUNE_JSON).read_text())["identity"]
    except (OSError, ValueError, KeyError, TypeError):
        return ""
    keys = [k for k in identity if old.get(k) != identity[k]]
    keys += [f"spec.{k}" for k in identity["spec"] if (old.get("spec") or {}).get(k) != identity["spec"][k]]
    return ", ".join(k for k in keys if k != "spec") or ""


def _open_study(out: Path, name: str, identity: dict, force: bool, log: Callable[[str], None]):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if force:
        gone = [f for f in OWN_FILES if (out / f).exists()]
        for f in gone:
            (out / f).unlink()
        if gone:
            log(f"[pbn] tune: --force: discarded {', '.join(gone)} in {out}")
    storage = _storage(out)
    names = optuna.get_all_study_names(storage)
    if names and name not in names:
        old = optuna.load_study(study_name=names[0], storage=storage)
        what = _changed(out, identity)
        raise ConfigError("--out", str(out), f"a folder without another study, or --force to discard it and start "
                          f"over: {out} holds study {names[0]} ({len(old.trials)} trials) of a different spec or "
                          f"base config" + (f" (changed: {what})" if what else "") + f"; this one is {name}")
    return optuna.create_study(study_name=name, storage=storage, direction="minimize", load_if_exists=True)


def _complete(study) -> list:
    from optuna.trial import TrialState

    return study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))


def _abandon_stale(study, log: Callable[[str], None]) -> None:
    """Trials left running by a killed process: recorded as failed (not counted)."""
    from optuna.trial import TrialState

    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        study.tell(t.number, state=TrialState.FAIL)
        log(f"[pbn] tune: trial {t.number} was cut short earlier; recorded as failed (not counted)")


def _enqueue_baseline(study, sp: TuneSpec, base: dict, log: Callable[[str], None]) -> None:
    """Trial 0 = the base config's gains, unless one is outside its range (the samplers model
    the ranges only; the validation still runs the base config's gains)."""
    out = [f"{g.key} = {base[g.key]:g} is outside [{g.low:g}, {g.high:g}]" for g in sp.gains
           if not g.low <= base[g.key] <= g.high]
    if out:
        log(f"[pbn] tune: no baseline trial: the base config's {'; '.join(out)}")
        return
    study.enqueue_trial(base, user_attrs={"baseline": True})


class _StopOnCtrlC:
    """First Ctrl-C: stop after the current trial; the second: KeyboardInterrupt now."""

    def __init__(self, say: Callable[[str], None]):
        self.requested, self._say, self._old = False, say, None

    def _handler(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        self._say("[pbn] tune: Ctrl-C: stopping after this trial (Ctrl-C again to abandon it now)")

    def __enter__(self) -> _StopOnCtrlC:
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc) -> None:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


def _evaluate(ev: Evaluator, base_cfg, scen: Scenarios, sp: TuneSpec, values: dict,
              report: tuple[str, ...]) -> Score:
    """The Score of the gains `values` on the scenarios `scen` (and, with the spec's `margin:`,
    its term added: the nominal run and its single-gain changes, in the same batch)."""
    try:
        configs = with_gains(scen, sp.gains, values)
        validate_config(configs[0], base_cfg)
        extra = margin_configs(scen.base, base_cfg, sp.margin, sp.gains, values) if sp.margin else []
    except ConfigError as exc:  # e.g. eq. (6) fails for this c2 and d: every run would fail
        sc = penalty_score(sp.objective, len(scen), f"invalid gains: {exc}", report)
        return _with_margin(sc, sp, [None] * (1 + len(changes(sp.margin)))) if sp.margin else sc
    valid = [c for c in extra if c is not None]
    rows = ev.evaluate(configs + valid)
    sc = score(rows[:len(configs)], sp.objective, report)
    if not sp.margin:
        return sc
    it = iter(rows[len(configs):])
    return _with_margin(sc, sp, [None if c is None else next(it) for c in extra])


def _with_margin(sc: Score, sp: TuneSpec, rows: list) -> Score:
    """sc with the margin term (pbn.tune.margin) added to its value."""
    m = margin_summary(rows, sp.margin, sp.objective)
    return dataclasses.replace(sc, value=sc.value + sp.margin.weight * m["term"], margin=m)


def _run_trial(study, ev: Evaluator, base_cfg, scen: Scenarios, sp: TuneSpec, report: tuple[str, ...]) -> Score:
    from optuna.trial import TrialState

    trial = study.ask(distributions(sp.gains))
    t0 = time.perf_counter()
    try:
        sc = _evaluate(ev, base_cfg, scen, sp, dict(trial.params), report)
    except BaseException:
        study.tell(trial, state=TrialState.FAIL)
        raise
    flat = sc.flat()
    for k, v in {"failed": sc.failed, "infeasible": sc.infeasible,
                 "aggregates": {k: v for k, v in flat.items() if k not in ("objective", "failed", "infeasible")},
                 "values": list(sc.values), "wall_s": time.perf_counter() - t0,
                 "backend": ev.last_backend or "none", "error": "; ".join(sc.errors)[:500],
                 "scenarios": digest(scen.ids)[:12]}.items():
        trial.set_user_attr(k, v)
    study.tell(trial, sc.value)
    return sc


def _bar(total: int, initial: int, quiet: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="trial", desc="tune", disable=quiet, file=sys.stderr,
                mininterval=0.5 if sys.stderr.isatty() else 5.0)


def _best(study):
    done = _complete(study)
    return min(done, key=lambda t: (t.value, t.number)) if done else None


# ------------------------------------------------------------------ validation and outputs
def _validation(ev: Evaluator, base_cfg, sp: TuneSpec, best, scen: Scenarios, n: int, out: Path,
                report: tuple[str, ...], log: Callable[[str], None]) -> dict | None:
    """The best gains and the base config's on n fresh scenarios (reused from summary.json when
    it holds this best trial's validation on the same scenarios)."""
    if n <= 0 or best is None:
        return None
    try:
        old = json.loads((out / o.SUMMARY_JSON).read_text()).get("validation") or {}
    except (OSError, ValueError):
        old = {}
    key = {"trial": best.number, "n": n, "seed": sp.validate_seed}
    if all(old.get(k) == v for k, v in key.items()) and old.get("best") is not None:
        return old
    fresh = draw(base_cfg, sp, n=n, seed=sp.validate_seed)
    log(f"[pbn] tune: validating trial {best.number}'s gains and the base config's on {len(fresh)} fresh "
        f"scenarios (seed {sp.validate_seed})")
    b = _evaluate(ev, base_cfg, fresh, sp, dict(best.params), report)
    r = _evaluate(ev, base_cfg, fresh, sp, base_values(scen, sp.gains), report)
    return {**key, "scenarios": len(fresh), "best": b.value, "base": r.value,
            "best_failed": b.failed, "best_infeasible": b.infeasible, "best_aggregates": b.aggregates,
            "base_aggregates": r.aggregates}


def _fmt(v) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.6g}"


def _header(base_cfg, config_file: str, spec_file: str, spec_sha: str, sp: TuneSpec, name: str, out: Path, best,
            n_done: int, target: int, n_scen: int, baseline, validation: dict | None, argv: list[str] | None) -> list[str]:
    from .. import __version__
    from ..provenance import git_revision

    cfg_sha = _sha256_file(Path(config_file)) if config_file and Path(config_file).is_file() else ""
    fixed = ", ".join(f"{k} = {v}" for k, v in sp.fixed.items()) or "nothing"
    lines = [f"{base_cfg.name}, gains TUNED by `pbn tune`: the base config with the best trial's gains (every",
             "TUNED line below is the study's number; rerun the tune rather than editing it by hand).",
             f"  base config  {config_file or base_cfg.name}" + (f"  sha256 {cfg_sha}" if cfg_sha else ""),
             f"  spec         {spec_file or '(a dict)'}  sha256 {spec_sha}",
             f"  study        {name} in {out / JOURNAL} (sampler {sp.sampler}, seed {sp.seed})",
             f"  best trial   {best.number} of {n_done} finished" + ("" if n_done >= target else f" (target {target}: "
                                                                    "incomplete)") +
             f": {sp.describe_objective()} = {best.value:.6g} over {n_scen} scenarios (seed {sp.scenario_seed})"]
    if baseline is not None:
        lines.append(f"  baseline     trial {baseline.number}, the base config's gains: {baseline.value:.6g}")
    if validation:
        lines.append(f"  validation   {validation['scenarios']} fresh scenarios (seed {validation['seed']}): "
                     f"best {_fmt(validation['best'])}, base config {_fmt(validation['base'])}")
    lines += [f"  tuned with   {fixed} (fixed for the study; not applied here)",
              f"  date         {_dt.datetime.now(_dt.UTC).isoformat(timespec='seconds')}, pbn {__version__}, "
              f"git {git_revision() or 'n/a'}"]
    if argv:
        lines.append("  command      pbn " + " ".join(argv))
    return lines


def _write_outputs(out: Path, study, base_cfg, sp: TuneSpec, scen: Scenarios, meta: dict, target: int,
                   validation: dict | None, figures: bool) -> tuple[list[Path], dict]:
    """trials.csv, history.png, best.yaml (from the base config without `fixed`: that is for the
    study only), summary.json."""
    from pbn_interfaces_py.schema import to_dict

    rows = o.trial_rows(study.get_trials(deepcopy=False), sp)
    files = [o.write_trials_csv(out, rows)]
    if figures and rows:
        files.append(o.write_history(out, rows, sp, validation))
    best = _best(study)
    done = _complete(study)
    baseline = next((t for t in done if t.user_attrs.get("baseline")), None)
    walls = sorted(t.user_attrs.get("wall_s") for t in done if t.user_attrs.get("wall_s") is not None)
    summary = {"study": meta["study"], "config": meta["config_file"], "spec": meta["spec_file"],
               "spec_sha256": meta["spec_sha256"], "trials": len(done), "target": target,
               "complete": len(done) >= target, "sampler": sp.sampler, "seed": sp.seed,
               "objective": sp.describe_objective(), "failure_penalty": sp.objective.failure_penalty,
               "scenarios": {"n": len(scen), "seed": sp.scenario_seed},
               "wall_per_trial_s": {"median": walls[len(walls) // 2], "max": walls[-1]} if walls else None,
               "baseline": {"trial": baseline.number, "objective": baseline.value,
                            **baseline.user_attrs.get("aggregates", {})} if baseline else None,
               "best": None, "validation": validation}
    if best is not None:
        summary["best"] = {"trial": best.number, "objective": best.value,
                           "gains": {g.key: best.params[g.key] for g in sp.gains},
                           "failed": best.user_attrs.get("failed"), "infeasible": best.user_attrs.get("infeasible"),
                           **best.user_attrs.get("aggregates", {})}
        tuned = o.tuned_config(to_dict(base_cfg), sp, dict(best.params), base_cfg.base_dir)
        tuned["description"] = (f"{base_cfg.description} " if base_cfg.description else "") + \
            f"[gains tuned by pbn tune: {meta['spec_file'] or meta['study']}, trial {best.number}]"
        marks = {g.key: f"TUNED (pbn tune {meta['study']}, trial {best.number}; base "
                        f"{_fmt(base_values(scen, sp.gains)[g.key])}" + (", a factor" if g.relative else "") +
                        f"; range {g.low:g}..{g.high:g})" for g in sp.gains}
        header = _header(base_cfg, meta["config_file"], meta["spec_file"], meta["spec_sha256"], sp, meta["study"], out,
                         best, len(done), target, len(scen), baseline, validation, meta.get("argv"))
        files.append(o.write_best_yaml(out, o.best_yaml(tuned, header, marks)))
    files.append(write_json(out / o.SUMMARY_JSON, summary))
    return files, summary


# ------------------------------------------------------------------ tune
def tune(config: str | Path | Any, spec: str | Path | TuneSpec | dict, out: str | Path, *,
         trials: int | None = None, workers: int | None = None, force: bool = False, validate: int | None = None,
         figures: bool = True, quiet: bool = False, fast: bool = True, argv: list[str] | None = None,
         log: Callable[[str], None] | None = None) -> TuneResult:
    """Run (or resume) a tune into `out` until the study has `trials` (default: the spec's)
    finished trials. `workers`: processes for a trial's scenarios (None: the CPU count, 0:
    serial in-process); `validate`: fresh scenarios for the overfitting check (None: the spec's
    validate, 0: none); `force`: discard a study of another spec or config in `out`."""
    from ..config import RunConfig, load_config

    log = log or (lambda s: print(s, file=sys.stderr))
    base_cfg = config if isinstance(config, RunConfig) else load_config(config)
    config_file = "" if isinstance(config, RunConfig) else str(config)
    sp, spec_file, spec_sha = _spec_of(spec)
    if sp.sampler == "cma":
        require("cma", "tune", "sampler: cma (CMA-ES of pycma)")
    target = sp.trials if trials is None else trials
    if target < 1:
        raise ConfigError("--trials", target, "an integer >= 1")
    if workers is not None and workers < 0:
        raise ConfigError("--workers", workers, "an integer >= 0 (0 = serial in-process)")
    n_val = sp.validate_n if validate is None else validate
    if n_val < 0:
        raise ConfigError("--validate", n_val, "an integer >= 0 (0 = no validation)")
    scen = draw(base_cfg, sp)
    check_gains(base_cfg, scen, sp.gains)
    report = _check_metrics(scen, sp)
    identity = {"spec": sp.identity(), "config": _config_identity(base_cfg, config)}
    name = "tune-" + digest(identity)[:12]
    outp = make_dir(Path(out))
    meta = {"study": name, "config_file": config_file, "spec_file": spec_file, "spec_sha256": spec_sha, "argv": argv}
    with _lock(outp):
        study = _open_study(outp, name, identity, force, log)
        write_json(outp / TUNE_JSON, {**{k: v for k, v in meta.items() if k != "argv"}, "identity": identity})
        _check_scenarios(outp, scen, log)
        write_json(outp / SCENARIOS_JSON, [{"scenario": i, "run_id": r.run_id, **r.params}
                                           for i, r in enumerate(scen.runs)])
        _abandon_stale(study, log)
        n0 = len(_complete(study))
        if sp.baseline and not study.trials:
            _enqueue_baseline(study, sp, base_values(scen, sp.gains), log)
        study.sampler = make_sampler(sp, len(study.trials), base_values(scen, sp.gains))
        workers = min(workers, len(scen)) if workers is not None else None
        ran, stopped, result = 0, False, None
        with Evaluator(workers if workers is not None else min(len(scen), _cpus()), fast=fast, log=log) as ev:
            log(f"[pbn] tune: study {name} in {outp / JOURNAL}: {n0} of {target} trials done; {len(scen)} scenarios "
                f"per trial on {ev.describe()}")
            bar = _bar(target, min(n0, target), quiet)
            say = (lambda s: bar.write(s, file=sys.stderr)) if not quiet else log
            try:
                with _StopOnCtrlC(say) as stop:
                    while len(_complete(study)) < target and not stop.requested:
                        sc = _run_trial(study, ev, base_cfg, scen, sp, report)
                        if ran == 0 and sc.failed == len(scen):
                            say(f"[pbn] tune: warning: every run of the first trial failed: {'; '.join(sc.errors)[:300]}")
                        ran += 1
                        b = _best(study)
                        bar.set_postfix_str(f"best {b.value:.4g} (#{b.number})", refresh=False)
                        bar.update(1)
                        o.write_trials_csv(outp, o.trial_rows(study.get_trials(deepcopy=False), sp))
                    stopped = stop.requested and len(_complete(study)) < target
            except KeyboardInterrupt:
                bar.close()
                _write_outputs(outp, study, base_cfg, sp, scen, meta, target, None, figures)
                log(f"[pbn] tune: abandoned a trial; {len(_complete(study))} of {target} trials are in "
                    f"{outp / JOURNAL}: rerun the same command to resume")
                raise
            finally:
                bar.close()
            best = _best(study)
            validation = None if stopped else _validation(ev, base_cfg, sp, best, scen, n_val, outp, report, log)
        files, summary = _write_outputs(outp, study, base_cfg, sp, scen, meta, target, validation, figures)
        done = _complete(study)
        walls = [t.user_attrs.get("wall_s") for t in done if t.user_attrs.get("wall_s") is not None]
        result = TuneResult(outp, name, len(done), target, ran, best.number if best else None,
                            best.value if best else None, {g.key: best.params[g.key] for g in sp.gains} if best else {},
                            validation, stopped, sorted(walls)[len(walls) // 2] if walls else None, files, summary)
    return result


def _cpus() -> int:
    import os

    return os.cpu_count() or 1


def result_lines(r: TuneResult) -> list[str]:
    """What `pbn tune` prints at the end."""
    lines = [f"[pbn] tune: {r.trials} of {r.target} trials in {r.out} (study {r.study}; {r.ran} run now"
             + (f", {r.wall_per_trial_s:.1f} s per trial)" if r.wall_per_trial_s else ")")]
    if r.best_trial is not None:
        gains = ", ".join(f"{k} = {v:.4g}" for k, v in r.best_gains.items())
        lines.append(f"[pbn] best: trial {r.best_trial}, objective {r.best_value:.6g} ({gains})")
    if r.validation:
        v = r.validation
        lines.append(f"[pbn] validation on {v['scenarios']} fresh scenarios (seed {v['seed']}): best "
                     f"{_fmt(v['best'])}, base config {_fmt(v['base'])}")
    lines.append("[pbn] wrote " + ", ".join(p.name for p in r.files))
    if r.stopped:
        lines.append("[pbn] stopped early (Ctrl-C): rerun the same command to resume")
    return lines
