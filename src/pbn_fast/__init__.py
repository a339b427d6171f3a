"""pbn_fast: the in-process control chain compiled with numba (issue 15).

    from pbn_fast import supports, run, run_batch
    ok, why = supports(cfg)          # does the kernel run exactly what pbn.loop.run would?
    result = run(cfg)                # a pbn.loop.RunResult, the same log columns
    results = run_batch(cfgs)        # N needles on all cores (numba prange)

The readable cores (pbn_sim, pbn_hlc, pbn_llc, pbn_allocator, pbn_estimator, pbn.loop, pbn.chain)
stay the source of truth; `pbn_fast.kernels` holds their compiled twins, tested against them component by
component and over whole runs (tests/pbn_fast). A config the kernel does not cover is refused by
`supports()` with the reason; callers then run pbn.loop.run.

Compilation is cached on disk (numba cache=True): next to the source in __pycache__ when that is
writable, else in $XDG_CACHE_HOME/pbn/numba (~/.cache/pbn/numba); NUMBA_CACHE_DIR overrides both.
The first call with an empty cache compiles for ~47-100 s (run: the chain with the tip-state
filter, the 5-DOF roll) and ~11-35 s more (run_batch) on this shared 2-core machine, depending on
its load (benchmarks/bench_fast.py; ~7-12 s and ~2-3 s before the filter joined the run kernel);
from the cache, ~0.4-0.8 s and ~0.1-0.3 s. `warm_up()` does it ahead (e.g. at install). Most of
it is numba's own typing and lowering of the ~100 kernels, not LLVM's optimiser: NUMBA_OPT=1
compiled in 38 + 6 s against 47 + 11 s at the default 3 (same load), the kernel as fast but the
filter 12 % slower; NUMBA_OPT=0 still took 31 + 8 s and ran 9x slower.
"""

from __future__ import annotations

import os
from pathlib import Path


def _cache_dir() -> None:
    """Point numba's cache at a user directory when the package's own __pycache__ is not writable
    (must run before numba is imported)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    here = Path(__file__).resolve().parent
    pyc = here / "__pycache__"
    if os.access(pyc if pyc.is_dir() else here, os.W_OK):
        return
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    os.environ["NUMBA_CACHE_DIR"] = str(base / "pbn" / "numba")


_cache_dir()

from .api import Unsupported, iter_batch, run, run_batch, warm_up  # noqa: E402
from .support import supports  # noqa: E402

__all__ = ["Unsupported", "iter_batch", "run", "run_batch", "supports", "warm_up"]
