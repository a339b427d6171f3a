"""The filter's recent past: one `Record` per step, in time order, for late measurements.

Each record is the filter after a step: the time, the nominal state, the covariance, the input
held over the step that ended there, and the measurements applied there. The last record is the
filter's current state. A measurement sampled at t goes to the last record at or before t (a
record at t itself is inserted when there is none), and every later record is then recomputed
from its stored input and measurements (`TipStateEstimator`). Records older than `span`
seconds before the newest are dropped, but the oldest kept one is at or before that horizon, so
every time in [newest - span, newest] has a record at or before it.
"""

from __future__ import annotations

import bisect

import numpy as np

EPS_T = 1e-9  # s; two times closer than this are the same time


class Record:
    """The filter at time t: p (3,), R (3, 3), f (2,), P (8, 8), input u, measurements applied."""

    __slots__ = ("t", "p", "R", "f", "P", "u", "meas")

    def __init__(self, t: float, p: np.ndarray, R: np.ndarray, f: np.ndarray, P: np.ndarray,
                 u: tuple[float, float, float], meas: list | None = None):
        self.t, self.p, self.R, self.f, self.P, self.u = t, p, R, f, P, u
        self.meas = [] if meas is None else meas


class History:
    """Time-ordered records covering the last `span` seconds (at least the newest one)."""

    def __init__(self, span: float):
        self.span = float(span)
        self._records: list[Record] = []
        self._times: list[float] = []

    def reset(self, first: Record) -> None:
        self._records, self._times = [first], [first.t]

    def __len__(self) -> int:
        return len(self._records)

    def __getitem__(self, i: int) -> Record:
        return self._records[i]

    def __setitem__(self, i: int, rec: Record) -> None:
        self._records[i] = rec

    @property
    def last(self) -> Record:
        return self._records[-1]

    def append(self, rec: Record) -> None:
        """Add the newest record and drop those no longer needed to cover `span`."""
        self._records.append(rec)
        self._times.append(rec.t)
        k = bisect.bisect_right(self._times, rec.t - self.span) - 1
        if k > 0:
            del self._records[:k], self._times[:k]

    def locate(self, t: float) -> int | None:
        """Index of the last record at or before t (within EPS_T), None if t precedes them all."""
        j = bisect.bisect_right(self._times, t + EPS_T) - 1
        return j if j >= 0 else None

    def insert(self, i: int, rec: Record) -> None:
        """Put rec at index i (its time lies between records i-1 and i)."""
        self._records.insert(i, rec)
        self._times.insert(i, rec.t)
