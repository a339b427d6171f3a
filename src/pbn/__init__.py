"""pbn: adaptive path-following for a programmable bevel-tip needle.

The numerical cores live in pbn_hlc, pbn_llc, pbn_allocator and pbn_sim; this package composes
them (run configuration, in-process closed loop, metrics, figures, CLI).
"""

__version__ = "0.1.0"
