"""`run(cfg)` and `run_batch(cfgs)`: pbn.loop.run's results from the compiled kernels.

A run the kernel leaves early (the pose gate rejected a pose, the pitch left the model's domain,
the allocator blocked an allocation: pbn_fast.layout.STATUS) is run again by pbn.loop.run, which
handles it (or raises what it raises): the result is always the loop's.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from collections.abc import Iterable, Iterator

import numba
import numpy as np

from pbn import loop
from pbn.config import RunConfig, build_path, check_insertion
from pbn.loop import COLUMNS, RunResult
from pbn_hlc import ReferencePath
from pbn_hlc.path_config import make_path

from . import kernels as K
from . import layout as L
from .pack import Packed, pack
from .support import supports

log = logging.getLogger("pbn_fast")

BATCH_LOG_BYTES = 64 << 20  # the logs of one batch chunk in memory at most (more needles: more chunks)


class Unsupported(ValueError):
    """The config has a field the kernel does not implement (the message says which)."""


def _result(cfg: RunConfig, path: ReferencePath, arr: np.ndarray, wall: float, est_st: np.ndarray) -> RunResult:
    return RunResult(cfg, path, {c: arr[:, i] for i, c in enumerate(COLUMNS)}, wall, cfg.sim.steps,
                     _estimator_summary(cfg, est_st))


def _estimator_summary(cfg: RunConfig, est_st: np.ndarray) -> dict | None:
    """pbn.loop.estimator_summary from the kernel's estimator counters (None without it, or before
    its first accepted pose)."""
    if not cfg.estimator.enabled:
        return None
    init, *values = K.eskf_summary(est_st)
    return dict(zip(loop.ESTIMATOR_KEYS, values)) if init else None


def _check(cfg: RunConfig, fallback: bool) -> bool:
    """Whether the kernel runs cfg (else Unsupported, or False with fallback)."""
    ok, why = supports(cfg)
    if not ok and not fallback:
        raise Unsupported(f"pbn_fast does not run this config: {why}")
    return ok


def run(cfg: RunConfig, *, path: ReferencePath | None = None, fallback: bool = False) -> RunResult:
    """pbn.loop.run(cfg) through the kernel: the same RunResult, log to round-off (<= 1e-9 mm,
    tested). wall_time_s is the kernel's. An unsupported config raises Unsupported, or runs in
    pbn.loop.run with fallback=True."""
    if not _check(cfg, fallback):
        return loop.run(cfg, path=path)
    path = path or build_path(cfg)
    pk = pack(cfg, path)
    arr = np.empty((pk.n_ctrl, L.N_COLUMNS))
    t0 = time.perf_counter()
    status, kc = K.run_one(pk.sp, pk.hp, pk.lp, pk.ap, pk.gp, pk.pp, pk.P, pk.R, pk.K, pk.terms, pk.lay, pk.mu,
                           pk.u, pk.ep, pk.est_st, pk.est_hist, pk.nisr, arr)
    wall = time.perf_counter() - t0
    if status != L.ST_OK:
        return _python_again(cfg, path, status, kc)
    return _result(cfg, path, arr, wall, pk.est_st)


def _python_again(cfg: RunConfig, path: ReferencePath, status: int, kc: int) -> RunResult:
    log.info("pbn_fast: %s (%s) at control step %d: running it in pbn.loop.run", cfg.name, L.STATUS[status], kc)
    return loop.run(cfg, path=path)


# ======================================================================= batch
class _Paths:
    """Reference paths by their config section, built once per batch (build_path's checks per run)."""

    def __init__(self):
        self.paths: dict = {}

    def get(self, cfg: RunConfig) -> ReferencePath:
        key = (cfg.path, cfg.base_dir)
        path = self.paths.get(key)
        if path is None:
            path = self.paths[key] = make_path(cfg.path, math.inf, cfg.base_dir)
        path.check_curvature(cfg.needle.kmax)  # = build_path(cfg), the table built once
        check_insertion(cfg, path)
        return path


class _LogBuffer:
    """The batch's log memory, handed to a later chunk again once nothing refers to it.

    Memory a process has never written costs a page fault and the kernel's zeroing on its first
    write. How much depends on the machine's state: on this 2-core VM under heavy load (load
    average ~9) a fresh log cost the batch kernel a quarter of its CPU time (1.49-1.75 against
    1.21-1.37 CPU-us per needle-step into memory already written; the floor, 0.78), at load ~4
    nothing measurable (1.28 against 1.25, bench_fast's batch of 1000 needles).
    A study reduces each run to its metrics and drops it, so an earlier chunk's memory is free
    again: every RunResult's log is a view of its chunk's buffer, and a view holds its owner, so
    the owner's reference count (CPython's) says whether any result is still alive. Two buffers
    take turns: while chunk k+1 starts, the caller still holds chunk k's last result. A result
    still held (run_batch keeps them all) leaves its buffer alone: the chunk gets a new one."""

    KEEP = 2

    def __init__(self):
        self.bufs: list[np.ndarray] = []

    def rows(self, n: int) -> np.ndarray:
        """An (n, N_COLUMNS) log no live result refers to."""
        for buf in self.bufs:
            # the references when nothing else holds it: the list's, `buf`, getrefcount's argument
            if buf.shape[0] >= n and sys.getrefcount(buf) == 3:
                return buf[:n]
        buf = np.empty((max(n, 1), L.N_COLUMNS))
        self.bufs = [*self.bufs[1 - self.KEEP:], buf]
        return buf[:n]


class _Chunk:
    """Needles packed for one call of kernels.run_many."""

    def __init__(self, logs: _LogBuffer | None = None):
        self.items: list[tuple[int, RunConfig, ReferencePath, Packed]] = []
        self.rows = 0
        self.logs = logs or _LogBuffer()

    def add(self, i: int, cfg: RunConfig, path: ReferencePath, pk: Packed) -> None:
        self.items.append((i, cfg, path, pk))
        self.rows += pk.n_ctrl

    def run(self, threads: int) -> Iterator[tuple[int, RunResult | Exception]]:
        args, log_rng = self._arrays()
        log = self.logs.rows(int(log_rng[-1, 1]) if len(log_rng) else 0)
        status = np.zeros((len(self.items), 2), dtype=np.int64)
        numba.set_num_threads(threads)
        t0 = time.perf_counter()
        est_st = args[-5]
        K.run_many(*args, log, log_rng, status)
        # per needle: the chunk's wall time shared by the needles each thread ran
        wall = (time.perf_counter() - t0) * min(threads, len(self.items)) / len(self.items)
        for j, (i, cfg, path, _) in enumerate(self.items):
            if status[j, 0] != L.ST_OK:
                yield i, _guarded(lambda: _python_again(cfg, path, int(status[j, 0]), int(status[j, 1])))
            else:
                yield i, _result(cfg, path, log[log_rng[j, 0]:log_rng[j, 1]], wall, est_st[j])

    def _arrays(self):
        """run_many's inputs but the log, and each needle's rows of the log."""
        pks = [pk for _, _, _, pk in self.items]
        rows = lambda name: np.stack([getattr(pk, name) for pk in pks])  # noqa: E731
        tables, path_rng = _unique_tables(pks)
        terms, term_rng = _concat([pk.terms for pk in pks], (0, L.TERM_LEN))
        lay, lay_rng = _concat([pk.lay for pk in pks], (0, L.LAY_LEN))
        mu, mu_rng = _concat([pk.mu for pk in pks], (0,))
        u, u_rng = _concat([pk.u for pk in pks], (0,))
        est_hist, hist_rng = _concat([pk.est_hist for pk in pks], (0, L.REC_LEN))
        nisr, nisr_rng = _concat([pk.nisr for pk in pks], (0,), dtype=np.uint8)
        _, log_rng = _concat([np.empty(pk.n_ctrl) for pk in pks], (0,))
        return (rows("sp"), rows("hp"), rows("lp"), rows("ap"), rows("gp"), rows("pp"), *tables, path_rng,
                terms, term_rng, lay, lay_rng, mu, mu_rng, u, u_rng, rows("ep"), rows("est_st"),
                est_hist, hist_rng, nisr, nisr_rng), log_rng


def _concat(arrays: list[np.ndarray], empty_shape: tuple, dtype=float) -> tuple[np.ndarray, np.ndarray]:
    """The arrays one after the other, and each one's (start, end) row."""
    ends = np.cumsum([0] + [len(a) for a in arrays])
    data = np.concatenate(arrays) if ends[-1] else np.zeros(empty_shape)
    return np.ascontiguousarray(data, dtype=dtype), np.stack([ends[:-1], ends[1:]], axis=1).astype(np.int64)


def _unique_tables(pks: list[Packed]):
    """The path tables (P, R, K) once per distinct table, and each needle's (start, end) row."""
    seen: dict[int, int] = {}
    tables: list[Packed] = []
    idx = []
    for pk in pks:
        key = id(pk.P)
        if key not in seen:
            seen[key] = len(tables)
            tables.append(pk)
        idx.append(seen[key])
    P, rng = _concat([t.P for t in tables], (0, 3))
    R, _ = _concat([t.R for t in tables], (0, 9))
    Kt, _ = _concat([t.K for t in tables], (0, 2))
    return (P, R, Kt), rng[idx]


def iter_batch(cfgs: Iterable[RunConfig], *, threads: int | None = None, fallback: bool = False,
               chunk_bytes: int = BATCH_LOG_BYTES) -> Iterator[tuple[int, RunResult | Exception]]:
    """(index, RunResult) for each config, in chunks of needles stepped together on `threads`
    threads (default: numba's, i.e. all cores), each chunk's logs at most `chunk_bytes`. A config
    whose path or insertion check fails gives (index, the exception); an unsupported one raises
    Unsupported, or runs in pbn.loop.run with fallback=True. Results are yielded per chunk (a
    study can reduce each to its metrics and drop the log)."""
    threads = threads or numba.config.NUMBA_NUM_THREADS
    logs = _LogBuffer()
    paths, chunk = _Paths(), _Chunk(logs)
    for i, cfg in enumerate(cfgs):
        if not _check(cfg, fallback):
            yield i, _guarded(lambda: loop.run(cfg))
            continue
        try:
            path = paths.get(cfg)
            pk = pack(cfg, path)  # (the true plant's ConfigError, as pbn.loop.run raises it)
        except Exception as exc:  # noqa: BLE001 - handed to the caller, as pbn sweep records it
            yield i, exc
            continue
        if chunk.items and (chunk.rows + pk.n_ctrl) * L.N_COLUMNS * 8 > chunk_bytes:
            yield from chunk.run(threads)
            chunk = _Chunk(logs)
        chunk.add(i, cfg, path, pk)
    if chunk.items:
        yield from chunk.run(threads)


def _guarded(fn):
    try:
        return fn()
    except Exception as exc:  # noqa: BLE001
        return exc


def run_batch(cfgs: Iterable[RunConfig], *, threads: int | None = None, fallback: bool = False,
              errors: str = "raise") -> list[RunResult | Exception]:
    """[run(cfg) for cfg in cfgs], the needles stepped together on all cores. errors = "raise"
    raises the first run's exception (a path check, a StateError); "return" puts it in the list."""
    cfgs = list(cfgs)
    out: list = [None] * len(cfgs)
    for i, res in iter_batch(cfgs, threads=threads, fallback=fallback):
        if isinstance(res, Exception) and errors == "raise":
            raise res
        out[i] = res
    return out


def warm_up() -> float:
    """Compile (or load from numba's cache) both kernels on a 0.1 s run of the defaults; the
    seconds it took. For an installer: the first `pbn simulate` then finds them cached."""
    from dataclasses import replace

    t0 = time.perf_counter()
    cfg = RunConfig()
    cfg = replace(cfg, allocator=replace(cfg.allocator, backend="closed_form"), sim=replace(cfg.sim, duration=0.1))
    run(cfg)
    run_batch([cfg])
    return time.perf_counter() - t0
