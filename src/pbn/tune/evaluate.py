"""Running a trial's configs: ONE function, `Evaluator.evaluate(configs) -> rows` (one row per
config, in order, in pbn.sweep.run_one's form: status ok/failed, error, wall_s, the flattened
metrics). Backends, chosen per batch:

- "fast": the compiled batch simulator `pbn_fast` (`pbn_fast.supports(cfg) -> (ok, reason)`,
  `pbn_fast.run_batch(cfgs) -> [RunResult]`), used when it is installed and supports every
  config of the batch; any error in it falls back to the per-run path (said once);
- "pool": pbn.sweep.run_one on a ProcessPoolExecutor of `workers` processes (default: the CPU
  count), started once and kept alive across trials; the workers ignore Ctrl-C (the study
  decides when to stop);
- "serial": run_one in-process (workers = 0).
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

from ..sweep.execute import run_one
from ..sweep.plan import run_id_of


# the workers' initializer (a partial of signal.signal: a worker imports pbn.sweep, not pbn.tune)
_IGNORE_SIGINT = functools.partial(signal.signal, signal.SIGINT, signal.SIG_IGN)


def fast_module():
    """pbn_fast if it is installed and offers supports() and run_batch(), else None."""
    try:
        if importlib.util.find_spec("pbn_fast") is None:
            return None
        mod = importlib.import_module("pbn_fast")
    except Exception:  # noqa: BLE001 - a half-built extension is "not there"
        return None
    return mod if callable(getattr(mod, "supports", None)) and callable(getattr(mod, "run_batch", None)) else None


def _failed(args: tuple, error: str) -> dict:
    run_id, params, _ = args
    return {"run_id": run_id, **params, "status": "failed", "error": error, "wall_s": float("nan")}


class Evaluator:
    """evaluate(configs) -> rows. `workers`: None = os.cpu_count(), 0 = serial; `fast`: try
    pbn_fast first. Close it (or use it as a context manager) to stop the worker processes."""

    def __init__(self, workers: int | None = None, *, fast: bool = True,
                 log: Callable[[str], None] | None = None):
        self.workers = (os.cpu_count() or 1) if workers is None else int(workers)
        self.log = log or (lambda s: print(s, file=sys.stderr))
        self._fast = fast_module() if fast else None
        self._fast_said = False
        self._pool: ProcessPoolExecutor | None = None
        self.last_backend = ""

    @property
    def backend(self) -> str:
        """The per-run backend ("pool" or "serial"); "fast" is tried before it, batch by batch."""
        return "serial" if self.workers == 0 else "pool"

    def describe(self) -> str:
        per_run = "in-process (serial)" if self.workers == 0 else f"{self.workers} worker processes"
        return (f"pbn_fast when it supports the configs, else {per_run}" if self._fast else per_run)

    # -------------------------------------------------------------- the evaluator
    def evaluate(self, configs: list[dict]) -> list[dict]:
        """One row per config, in order (a run that raised is a failed row)."""
        jobs = [(run_id_of(c), {"scenario": i}, c) for i, c in enumerate(configs)]
        if self._fast is not None:
            rows = self._try_fast(jobs)
            if rows is not None:
                self.last_backend = "fast"
                return rows
        self.last_backend = self.backend
        if self.workers == 0 or len(jobs) <= 1:
            return [run_one(*j) for j in jobs]
        return self._on_pool(jobs)

    __call__ = evaluate

    def _try_fast(self, jobs: list[tuple]) -> list[dict] | None:
        from ..config import parse_config
        from ..metrics import compute_metrics, flatten

        try:
            cfgs = [parse_config(dict(c), name=c.get("name", "run"), base_dir=c.get("base_dir", ".")) for _, _, c in jobs]
            verdicts = [self._fast.supports(c) for c in cfgs]
            bad = next((v for v in verdicts if not v[0]), None)
            if bad is not None:
                self._say(f"pbn_fast does not support these configs ({bad[1]}); running them one by one")
                return None
            t0 = time.perf_counter()
            try:
                results = self._fast.run_batch(cfgs, errors="return")  # a run's exception in its place
            except TypeError:
                results = self._fast.run_batch(cfgs)
            wall = (time.perf_counter() - t0) / max(1, len(jobs))
            rows = []
            for (rid, params, _), res in zip(jobs, results, strict=True):
                if isinstance(res, Exception):
                    rows.append({"run_id": rid, **params, "status": "failed", "error": f"{type(res).__name__}: {res}",
                                 "wall_s": wall})
                else:
                    rows.append({"run_id": rid, **params, **flatten(compute_metrics(res)), "status": "ok", "error": "",
                                 "wall_s": wall})
            return rows
        except Exception as exc:  # noqa: BLE001 - the per-run path is the reference
            self._say(f"pbn_fast failed ({type(exc).__name__}: {exc}); running the configs one by one")
            return None

    def _say(self, text: str) -> None:
        if not self._fast_said:
            self.log(f"[pbn] tune: {text}")
            self._fast_said = True

    def _on_pool(self, jobs: list[tuple]) -> list[dict]:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.workers, initializer=_IGNORE_SIGINT,
                                             mp_context=multiprocessing.get_context("spawn"))
        futs = [self._pool.submit(run_one, *j) for j in jobs]
        rows = []
        broken = False
        for j, f in zip(jobs, futs):
            try:
                rows.append(f.result())
            except BrokenProcessPool as exc:  # a worker died (e.g. a crash in a compiled library)
                rows.append(_failed(j, f"worker died: {exc}"))
                broken = True
            except Exception as exc:  # noqa: BLE001
                rows.append(_failed(j, f"{type(exc).__name__}: {exc}"))
        if broken:
            self.close()  # a new pool next time
        return rows

    # -------------------------------------------------------------- lifetime
    def close(self, *, now: bool = False) -> None:
        """Stop the workers (now: without waiting for the runs they are in)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if now:
            for p in list((getattr(pool, "_processes", None) or {}).values()):
                p.terminate()
        pool.shutdown(wait=not now, cancel_futures=True)

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(self, *exc) -> None:
        self.close(now=exc[0] is not None)
