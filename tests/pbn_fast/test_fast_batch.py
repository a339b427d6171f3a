"""run_batch: N needles stepped together (numba prange) equal run() per needle, and pbn.loop.run."""

from __future__ import annotations

import random
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import pbn_fast
from pbn.config import load_config
from pbn.loop import COLUMNS, run as loop_run
from pbn_interfaces_py.errors import PathError

CONFIG = Path(__file__).resolve().parents[2] / "config"


def base(duration: float = 8.0):
    cfg = load_config(CONFIG / "case1.yaml")
    return replace(cfg, estimator=replace(cfg.estimator, enabled=False), sim=replace(cfg.sim, duration=duration))


def variants(n: int, seed: int = 1):
    """Needles as a study draws them: disturbance scale, Kmin/Kmax, initial error, tracker noise
    and seed, LLC mode, plus a different duration and path."""
    rng, cfg0 = random.Random(seed), base()
    out = []
    for i in range(n):
        nd = replace(cfg0.needle, kmin=cfg0.needle.kmin * rng.uniform(0.9, 1.1), kmax=cfg0.needle.kmax * rng.uniform(0.98, 1.1))
        e = rng.uniform(0.0, 2.0)
        sim = replace(cfg0.sim, initial_error=tuple(v * e for v in cfg0.sim.initial_error),
                      tracker_noise_mm=rng.uniform(0, 0.02), seed=rng.randrange(10**6),
                      duration=cfg0.sim.duration if i % 5 else 3.0)
        cfg = replace(cfg0, needle=nd, sim=sim, disturbance=replace(cfg0.disturbance, scale=rng.uniform(0.5, 2.0)),
                      llc=replace(cfg0.llc, mode="pd" if i % 2 else "adaptive"))
        if i % 7 == 3:
            cfg = replace(cfg, path=replace(cfg.path, kind="helix", curvature=0.01, torsion=0.01))
        out.append(cfg)
    return out


def same(a, b) -> None:
    for c in COLUMNS[:24]:
        assert np.array_equal(a.log[c], b.log[c]), c
    assert a.steps == b.steps and a.path.name == b.path.name


@pytest.mark.parametrize("threads", [1, 2])
def test_batch_equals_run_per_needle(threads):
    cfgs = variants(12)
    batch = pbn_fast.run_batch(cfgs, threads=threads)
    for cfg, res in zip(cfgs, batch):
        same(res, pbn_fast.run(cfg))


def test_batch_equals_the_loop():
    cfgs = variants(4, seed=9)
    for cfg, res in zip(cfgs, pbn_fast.run_batch(cfgs)):
        ref = loop_run(cfg)
        for c in COLUMNS[:24]:
            assert np.max(np.abs(res.log[c] - ref.log[c])) <= 1e-9, c


def test_small_chunks_give_the_same_results():
    cfgs = variants(6, seed=3)
    whole = pbn_fast.run_batch(cfgs)
    pieces = dict(pbn_fast.iter_batch(cfgs, chunk_bytes=1))  # one needle per chunk
    for i, res in enumerate(whole):
        same(res, pieces[i])


def test_errors_and_fallbacks_in_a_batch():
    ok = base(2.0)
    bad_path = replace(ok, needle=replace(ok.needle, kmax=0.013, kmin=0.012))  # the paper path needs 0.0143
    unsupported = replace(ok, sim=replace(ok.sim, tracker_dropout=0.1))
    with pytest.raises(pbn_fast.Unsupported):
        pbn_fast.run_batch([ok, unsupported])
    with pytest.raises(PathError):
        pbn_fast.run_batch([ok, bad_path])
    res = pbn_fast.run_batch([ok, bad_path, unsupported], fallback=True, errors="return")
    same(res[0], pbn_fast.run(ok))
    assert isinstance(res[1], PathError)
    ref = loop_run(unsupported)
    for c in COLUMNS[:24]:
        assert np.array_equal(res[2].log[c], ref.log[c])


def test_a_chunks_log_memory_is_reused_only_once_its_results_are_dropped():
    """iter_batch hands an earlier chunk's log memory to a later chunk once the caller has dropped
    that chunk's results (a study keeps only metrics), never while one is held: the results kept
    here are unchanged after every later chunk ran, and equal run()'s."""
    import weakref

    cfgs = [replace(c, sim=replace(c.sim, duration=1.0)) for c in variants(10, seed=4)]
    kept, owners = {}, []
    for i, res in pbn_fast.iter_batch(cfgs, threads=2, chunk_bytes=1):  # one needle per chunk
        owners.append(weakref.ref(res.log["t"].base))
        if i % 3 == 0:
            kept[i] = (res, {c: res.log[c].copy() for c in COLUMNS})
        del res
    for i, (res, copy) in kept.items():
        for c in COLUMNS:
            assert np.array_equal(res.log[c], copy[c], equal_nan=True), (i, c)
        same(res, pbn_fast.run(cfgs[i]))
    alive = [r() for r in owners]
    assert any(b is not None and any(b is a for a in alive[:j]) for j, b in enumerate(alive)), \
        "no chunk reused a dropped chunk's memory"
    for i in kept:
        assert not any(alive[j] is alive[i] for j in range(i + 1, len(alive))), f"result {i}'s memory was handed on"
