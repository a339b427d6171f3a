"""pbn: adaptive path-following for a programmable bevel-tip needle.

The numerical cores live in pbn_hlc, pbn_llc, pbn_allocator and pbn_sim; this package composes
them (run configuration, in-process closed loop, metrics, figures, CLI).
"""

__version__ = "0.1.0"

__all__ = ["__version__", "load", "load_sweep"]


def __getattr__(name: str):
    """`pbn.load(path)` / `pbn.load_sweep(dir)`: runs as pandas DataFrames (pbn.frames), imported on first use."""
    if name in ("load", "load_sweep"):
        from . import frames

        return getattr(frames, name)
    raise AttributeError(f"module 'pbn' has no attribute {name!r}")
