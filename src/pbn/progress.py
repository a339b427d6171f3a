"""The insertion's progress bar on stderr (`pbn simulate`, `pbn run`): seconds of sim time done,
with a postfix the caller sets (depth, live position error)."""

from __future__ import annotations

import sys


def insertion_bar(total_s: float, quiet: bool):
    """A tqdm bar over `total_s` seconds of sim time; redrawn at most every 0.5 s on a terminal,
    every 5 s in a log file; disabled if `quiet`."""
    from tqdm import tqdm

    return tqdm(total=total_s, unit="s", desc="insertion", disable=quiet,
                mininterval=0.5 if sys.stderr.isatty() else 5.0,
                bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s sim [{elapsed}<{remaining}] {postfix}")
