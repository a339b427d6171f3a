"""Reference paths in the parallel transport (Bishop) frame, eq. (2).

A path is tabulated once on a fine arc-length grid: position p(s) and the frame
{P}(s) = [T, N1, N2] (columns), with the Bishop curvatures k1(s), k2(s):

    dT/ds = k1 N1 + k2 N2,   dN1/ds = -k1 T,   dN2/ds = -k2 T        (eq. 2)

Queries at any s interpolate the table (cubic Hermite for p, re-orthonormalised linear
interpolation for the frame), so the hot loop costs a few microseconds. Units: mm, 1/mm.
The table extends `margin` mm before s = 0 and after the end as straight lines, because the
virtual target may move backwards at the start (x_e < 0 gives s_dot < 0 in eq. 4).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Callable

import numpy as np

from pbn_interfaces_py.errors import PathError

CurvatureFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class FrameSample:
    """The frame {P} at one arc length: position (mm), rotation (columns T, N1, N2), k1, k2 (1/mm)."""

    s: float
    p: np.ndarray
    R: np.ndarray
    k1: float
    k2: float


class ReferencePath:
    """A tabulated path with its parallel transport frame. Build it with the factories below."""

    def __init__(self, s: np.ndarray, p: np.ndarray, R: np.ndarray, k1: np.ndarray,
                 k2: np.ndarray, length: float, name: str):
        if len(s) < 2 or not np.all(np.diff(s) > 0):
            raise PathError("path table needs at least two strictly increasing arc lengths")
        ds = np.diff(s)
        if not np.allclose(ds, ds[0], rtol=1e-9, atol=1e-12):
            raise PathError("path table must be on a uniform arc-length grid")
        self.s, self.p, self.R, self.k1, self.k2 = s, p, R, k1, k2
        self.length, self.name = float(length), name
        self._s0, self._ds, self._n = float(s[0]), float(ds[0]), len(s)
        # flat Python lists for the scalar hot path (numpy indexing costs ~100 ns per element)
        self._p = p.tolist()
        self._R = R.reshape(len(s), 9).tolist()
        self._k = np.stack([k1, k2], axis=1).tolist()

    # ---------------------------------------------------------------- queries
    @property
    def s_min(self) -> float:
        """First tabulated arc length (mm), < 0 because of the entry margin."""
        return self._s0

    @property
    def s_max(self) -> float:
        """Last tabulated arc length (mm)."""
        return self._s0 + self._ds * (self._n - 1)

    def lookup(self, s: float) -> tuple[tuple[float, float, float], tuple[float, ...], float, float]:
        """Fast query: (p, R row-major as 9 floats, k1, k2) at arc length s (mm), clamped to the table."""
        u = (s - self._s0) / self._ds
        if u <= 0.0:
            i, u = 0, 0.0
        elif u >= self._n - 1:
            i, u = self._n - 2, 1.0
        else:
            i = int(u)
            u -= i
        h = self._ds
        pa, pb = self._p[i], self._p[i + 1]
        Ra, Rb = self._R[i], self._R[i + 1]
        u2, u3 = u * u, u * u * u
        h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, (u3 - 2 * u2 + u) * h, -2 * u3 + 3 * u2, (u3 - u2) * h
        # tangents are column 0 of R: indices 0, 3, 6
        p = (h00 * pa[0] + h10 * Ra[0] + h01 * pb[0] + h11 * Rb[0],
             h00 * pa[1] + h10 * Ra[3] + h01 * pb[1] + h11 * Rb[3],
             h00 * pa[2] + h10 * Ra[6] + h01 * pb[2] + h11 * Rb[6])
        w = 1.0 - u
        tx, ty, tz = w * Ra[0] + u * Rb[0], w * Ra[3] + u * Rb[3], w * Ra[6] + u * Rb[6]
        ax, ay, az = w * Ra[1] + u * Rb[1], w * Ra[4] + u * Rb[4], w * Ra[7] + u * Rb[7]
        n = 1.0 / math.sqrt(tx * tx + ty * ty + tz * tz)
        tx, ty, tz = tx * n, ty * n, tz * n
        d = ax * tx + ay * ty + az * tz
        ax, ay, az = ax - d * tx, ay - d * ty, az - d * tz
        n = 1.0 / math.sqrt(ax * ax + ay * ay + az * az)
        ax, ay, az = ax * n, ay * n, az * n
        bx, by, bz = ty * az - tz * ay, tz * ax - tx * az, tx * ay - ty * ax
        ka, kb = self._k[i], self._k[i + 1]
        return p, (tx, ax, bx, ty, ay, by, tz, az, bz), w * ka[0] + u * kb[0], w * ka[1] + u * kb[1]

    def frame(self, s: float) -> FrameSample:
        """The frame {P}(s) as arrays (for tests, plots and nodes; the hot loop uses `lookup`)."""
        p, R, k1, k2 = self.lookup(s)
        return FrameSample(float(s), np.array(p), np.array(R).reshape(3, 3), k1, k2)

    def points(self, s0: float = 0.0, s1: float | None = None) -> np.ndarray:
        """Tabulated positions (N x 3, mm) between s0 and s1 (default: the path proper)."""
        s1 = self.length if s1 is None else s1
        m = (self.s >= s0 - 1e-9) & (self.s <= s1 + 1e-9)
        return self.p[m]

    def max_curvature(self) -> tuple[float, float]:
        """(max curvature K = sqrt(k1^2 + k2^2) in 1/mm, arc length where it occurs)."""
        K = np.hypot(self.k1, self.k2)
        i = int(np.argmax(K))
        return float(K[i]), float(self.s[i])

    def check_curvature(self, kmax: float) -> None:
        """Raise PathError if the path asks for more curvature than the needle's Kmax (1/mm)."""
        K, at = self.max_curvature()
        if K > kmax * (1 + 1e-9):
            raise PathError(
                f"path '{self.name}' needs curvature {K:.4g} 1/mm at s = {at:.1f} mm, more than the "
                f"needle's Kmax = {kmax:.4g} 1/mm (minimum radius {1 / kmax:.1f} mm). Smooth the path "
                f"more (path.smoothing), re-plan it, or raise needle.kmax if the tissue allows.")


# ------------------------------------------------------------------ construction
def _rk4_bishop(k_fn: CurvatureFn, s: np.ndarray, sub: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Integrate eq. (2) and p' = T from s[0] (origin, T = +x, N1 = +y, N2 = +z) with RK4.

    `sub` RK4 substeps per table interval; curvatures are evaluated once, vectorised, on the
    substep grid and its midpoints.
    """
    n = len(s)
    h = np.diff(s) / sub
    nodes = (s[:-1, None] + h[:, None] * np.arange(sub)[None, :]).reshape(-1)
    hh = np.repeat(h, sub)
    k1a, k2a = (np.asarray(v, float) for v in k_fn(nodes))
    k1m, k2m = (np.asarray(v, float) for v in k_fn(nodes + hh / 2))
    k1e, k2e = (np.asarray(v, float) for v in k_fn(nodes + hh))
    ka = np.stack([k1a, k2a, k1m, k2m, k1e, k2e], axis=1).tolist()
    hh = hh.tolist()

    def f(k1: float, k2: float, x: list) -> list:
        return [x[3], x[4], x[5],
                k1 * x[6] + k2 * x[9], k1 * x[7] + k2 * x[10], k1 * x[8] + k2 * x[11],
                -k1 * x[3], -k1 * x[4], -k1 * x[5], -k2 * x[3], -k2 * x[4], -k2 * x[5]]

    out = np.zeros((n, 12))
    x = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]  # p, then T, N1, N2
    out[0] = x
    j = 0
    for i in range(n - 1):
        for _ in range(sub):
            a1, a2, m1, m2, e1, e2 = ka[j]
            hj = hh[j]
            A = f(a1, a2, x)
            Bv = f(m1, m2, [xi + 0.5 * hj * ai for xi, ai in zip(x, A)])
            C = f(m1, m2, [xi + 0.5 * hj * bi for xi, bi in zip(x, Bv)])
            D = f(e1, e2, [xi + hj * ci for xi, ci in zip(x, C)])
            x = [xi + hj / 6.0 * (ai + 2.0 * bi + 2.0 * ci + di) for xi, ai, bi, ci, di in zip(x, A, Bv, C, D)]
            j += 1
        out[i + 1] = x
    p = out[:, :3]
    R = out[:, 3:].reshape(n, 3, 3).transpose(0, 2, 1)  # rows T, N1, N2 -> columns
    return p, R


def from_curvatures(k_fn: CurvatureFn, length: float, *, name: str = "curvature path",
                    ds: float = 0.1, margin: float = 30.0) -> ReferencePath:
    """Path defined by Bishop curvatures k_fn(s) -> (k1, k2) (1/mm) on [0, length] mm (eq. 2).

    Starts at the origin with T = +x, N1 = +y, N2 = +z; straight extensions of `margin` mm
    before 0 and after `length`.
    """
    if not length > 0:
        raise PathError(f"path length must be > 0 mm, got {length}")
    n_main = max(2, int(round(length / ds)))
    ds = length / n_main
    n_margin = int(math.ceil(margin / ds))
    s = ds * np.arange(-n_margin, n_main + n_margin + 1)

    def k_ext(sv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k1, k2 = k_fn(np.clip(sv, 0.0, length))
        inside = (sv >= 0.0) & (sv <= length)
        return np.where(inside, k1, 0.0), np.where(inside, k2, 0.0)

    fwd = s >= 0
    p_f, R_f = _rk4_bishop(k_ext, s[fwd])
    # backwards margin: straight line along -x from the origin
    s_b = s[~fwd]
    p_b = np.outer(s_b, [1.0, 0.0, 0.0])
    R_b = np.repeat(np.eye(3)[None], len(s_b), axis=0)
    p = np.concatenate([p_b, p_f])
    R = np.concatenate([R_b, R_f])
    k1, k2 = k_ext(s)
    return ReferencePath(s, p, R, np.asarray(k1, float), np.asarray(k2, float), length, name)


def paper_path(length: float = 120.0, a1: float = 0.012, w1: float = 0.01 * math.pi,
               a2: float = 0.011, w2: float = 0.02 * math.pi, **kw) -> ReferencePath:
    """The paper's path (Sec. III-B): K1 = 0.012 sin(0.01 pi s), K2 = 0.011 sin(0.02 pi s) 1/mm, 120 mm."""
    return from_curvatures(lambda s: (a1 * np.sin(w1 * s), a2 * np.sin(w2 * s)), length,
                           name="paper", **kw)


def straight_path(length: float = 120.0, **kw) -> ReferencePath:
    """A straight line along +x."""
    return from_curvatures(lambda s: (np.zeros_like(s), np.zeros_like(s)), length, name="straight", **kw)


def helix_path(curvature: float, torsion: float, length: float = 120.0, **kw) -> ReferencePath:
    """A helix of curvature K (1/mm) and torsion tau (1/mm).

    In the Bishop frame k1 = K cos(tau s), k2 = -K sin(tau s), so that
    tau = -d/ds atan(k2/k1) as in the paper's relation below eq. (2).
    """
    return from_curvatures(lambda s: (curvature * np.cos(torsion * s), -curvature * np.sin(torsion * s)),
                           length, name="helix", **kw)


def from_points(points: np.ndarray, *, smoothing: float = 0.05, ds: float = 0.1,
                margin: float = 30.0, name: str = "points") -> ReferencePath:
    """Path through 3D points (mm), e.g. a planner's output: smoothing spline, arc-length reparametrisation.

    `smoothing` is the mean squared deviation (mm^2) allowed between the spline and the points;
    the spline uses no more of it than 4x the points' own scatter (`scatter`), so a smooth input
    (a planner's) is followed as given, its curvature at the ends included, and a noisy one
    (a tracked or digitised path) is smoothed by what its noise needs.
    The Bishop frame is propagated by rotation-minimising double reflection (Wang et al. 2008),
    starting with N1 = the component of +y normal to T(0); k1, k2 are the curvature vector's
    components on N1, N2.
    """
    from scipy.interpolate import splev, splprep

    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4:
        raise PathError(f"need at least 4 points of (x, y, z) in mm, got an array of shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise PathError("path points contain NaN or Inf")
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9])
    pts = pts[keep]
    if len(pts) < 4:
        raise PathError("need at least 4 distinct path points")
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    # the deviation the spline may use: `smoothing`, but no more than the points' own scatter needs
    # (4x: a margin for correlated error, e.g. coordinates rounded to a grid). A larger budget
    # than the scatter is spent at the ends, where the spline is least constrained, and bends them.
    spread = 4 * scatter(pts)
    budget = min(smoothing, spread) * len(pts) if spread > 1e-10 else 0.0  # (below: interpolate)
    tck, _ = splprep(pts.T, u=chord / chord[-1], s=budget, k=min(5, len(pts) - 1))
    # arc length of the spline by dense quadrature, then uniform resampling in s
    u_dense = np.linspace(0, 1, 20 * len(pts) + 2000)
    d1 = np.array(splev(u_dense, tck, der=1)).T
    speed = np.linalg.norm(d1, axis=1)
    s_dense = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(u_dense))])
    length = float(s_dense[-1])
    n_main = max(2, int(round(length / ds)))
    ds = length / n_main
    s_main = ds * np.arange(n_main + 1)
    u = np.interp(s_main, s_dense, u_dense)
    p = np.array(splev(u, tck)).T
    d1 = np.array(splev(u, tck, der=1)).T
    d2 = np.array(splev(u, tck, der=2)).T
    sp = np.linalg.norm(d1, axis=1)
    T = d1 / sp[:, None]
    kappa = (d2 - np.sum(d2 * T, axis=1)[:, None] * T) / (sp ** 2)[:, None]
    # rotation-minimising frame by double reflection
    N1 = np.zeros_like(T)
    y = np.array([0.0, 1.0, 0.0]) if abs(T[0, 1]) < 0.9 else np.array([0.0, 0.0, 1.0])
    n0 = y - y @ T[0] * T[0]
    N1[0] = n0 / np.linalg.norm(n0)
    for i in range(len(T) - 1):
        v1 = p[i + 1] - p[i]
        c1 = v1 @ v1
        rL = N1[i] - (2 / c1) * (v1 @ N1[i]) * v1
        tL = T[i] - (2 / c1) * (v1 @ T[i]) * v1
        v2 = T[i + 1] - tL
        c2 = v2 @ v2
        N1[i + 1] = rL - (2 / c2) * (v2 @ rL) * v2 if c2 > 1e-30 else rL
        N1[i + 1] -= N1[i + 1] @ T[i + 1] * T[i + 1]
        N1[i + 1] /= np.linalg.norm(N1[i + 1])
    N2 = np.cross(T, N1)
    k1 = np.sum(kappa * N1, axis=1)
    k2 = np.sum(kappa * N2, axis=1)
    R = np.stack([T, N1, N2], axis=2)
    # straight margins
    n_m = int(math.ceil(margin / ds))
    off = ds * np.arange(1, n_m + 1)
    p_b = p[0] - off[::-1, None] * T[0]
    p_e = p[-1] + off[:, None] * T[-1]
    s = ds * np.arange(-n_m, n_main + n_m + 1)
    P = np.concatenate([p_b, p, p_e])
    RR = np.concatenate([np.repeat(R[:1], n_m, 0), R, np.repeat(R[-1:], n_m, 0)])
    K1 = np.concatenate([np.zeros(n_m), k1, np.zeros(n_m)])
    K2 = np.concatenate([np.zeros(n_m), k2, np.zeros(n_m)])
    return ReferencePath(s, P, RR, K1, K2, length, name)


def scatter(pts: np.ndarray) -> float:
    """The points' own scatter about a smooth curve: the mean squared distance (mm^2, all axes)
    of the white noise that explains their fifth differences. A smooth curve's fifth differences
    are tiny (h^5 times its fifth derivative); noise of variance v per axis adds 252 v per axis
    (the sum of the squared binomial coefficients), and coordinates rounded to a grid count as
    such noise. 0 for fewer than 8 points."""
    if len(pts) < 8:
        return 0.0
    d5 = np.diff(pts, n=5, axis=0)
    return float(np.mean(np.sum(d5 * d5, axis=1)) / 252)


def read_points_csv(path: str | FsPath) -> np.ndarray:
    """Read x, y, z columns (mm) from a CSV; a header row (any non-numeric first row) is skipped.
    PathError if the file is not UTF-8 text (a binary file) or a row is not three numbers."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            rows = _csv_rows(path, fh)
    except UnicodeDecodeError as exc:
        raise PathError(f"{path}: not a CSV text file (byte {exc.start} is not UTF-8); expected rows of "
                        "x, y, z in mm") from None
    except csv.Error as exc:
        raise PathError(f"{path}: not a CSV text file ({exc}); expected rows of x, y, z in mm") from None
    if not rows or any(len(r) != 3 for r in rows):
        raise PathError(f"{path}: expected rows of x, y, z in mm")
    return np.array(rows)


def _csv_rows(path, fh) -> list[list[float]]:
    """The numeric rows of an open CSV (comments, blank lines and a leading header skipped)."""
    rows: list[list[float]] = []
    for i, row in enumerate(csv.reader(fh)):
        if not row or row[0].lstrip().startswith("#"):
            continue
        try:
            rows.append([float(v) for v in row[:3]])
        except ValueError:
            if i == 0 or not rows:
                continue  # header
            raise PathError(f"{path}: row {i + 1} is not three numbers: {row}") from None
    return rows
