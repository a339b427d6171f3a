"""Chi-square tests on the normalised innovation squared, NIS = nu^T S^-1 nu.

For a consistent filter the NIS of a dof-dimensional measurement is chi-square with dof degrees
of freedom. The outlier gate rejects a sample whose NIS exceeds the chi-square quantile of the
configured probability; the consistency readout counts the NIS inside the two-sided band that
holds the chi-square mass `coverage` (95 %: [chi2_0.025, chi2_0.975]).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from scipy.special import chdtri  # chdtri(k, q): x with P(chi2_k > x) = q


def threshold(probability: float, dof: int) -> float:
    """The NIS above which a sample is rejected; +inf (no gate) for probability 0 or 1."""
    if not 0.0 < probability < 1.0:
        return math.inf
    return float(chdtri(dof, 1.0 - probability))


def band(dof: int, coverage: float = 0.95) -> tuple[float, float]:
    """(lo, hi): the central interval holding `coverage` of chi-square with dof degrees of freedom."""
    tail = 0.5 * (1.0 - coverage)
    return float(chdtri(dof, 1.0 - tail)), float(chdtri(dof, tail))


def fraction_in_band(nis: Iterable[float], dof: int, coverage: float = 0.95) -> float:
    """Fraction of the NIS values inside `band(dof, coverage)` (NaN for none)."""
    lo, hi = band(dof, coverage)
    values = list(nis)
    if not values:
        return math.nan
    return sum(lo <= v <= hi for v in values) / len(values)
