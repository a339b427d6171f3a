"""Reference paths in the parallel transport (Bishop) frame, eq. (2).

Every expected value below is a closed form (circle, helix) or a finite difference of the
path's own queries; tolerances are derived in the comments from the table step ds.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pbn_hlc import (ReferencePath, from_curvatures, from_points, helix_path, paper_path,
                     read_points_csv, straight_path)
from pbn_interfaces_py.errors import PathError

# paper path: k1 = A1 sin(W1 s), k2 = A2 sin(W2 s)
A1, W1, A2, W2 = 0.012, 0.01 * math.pi, 0.011, 0.02 * math.pi
K_PRIME_MAX = A1 * W1 + A2 * W2             # bound on |d(k1, k2)/ds|, 1/mm^2
K_MAX = math.hypot(A1, A2)                  # bound on |(k1, k2)|, 1/mm
K_SECOND_MAX = A1 * W1 ** 2 + A2 * W2 ** 2  # bound on |d^2(k1, k2)/ds^2|, 1/mm^3

HELIX_K, HELIX_TAU = 0.01, 0.005


# --------------------------------------------------------------------------- helpers
def circle_points(K: float, length: float, n: int) -> np.ndarray:
    s = np.linspace(0.0, length, n)
    return np.stack([np.sin(K * s) / K, (1 - np.cos(K * s)) / K, 0 * s], axis=1)


def helix_points(K: float, tau: float, length: float, n: int) -> np.ndarray:
    """Right-handed helix about +z, parametrised by arc length: curvature K, torsion tau."""
    c2 = 1.0 / (K * K + tau * tau)
    a, b, c = K * c2, tau * c2, math.sqrt(c2)
    s = np.linspace(0.0, length, n)
    return np.stack([a * np.cos(s / c), a * np.sin(s / c), b * s / c], axis=1)


@functools.lru_cache(maxsize=None)
def _paper() -> ReferencePath:
    return paper_path()


@functools.lru_cache(maxsize=None)
def _helix() -> ReferencePath:
    return helix_path(HELIX_K, HELIX_TAU)


@functools.lru_cache(maxsize=None)
def _csv_path(tmpdir: str) -> ReferencePath:
    import pathlib
    f = pathlib.Path(tmpdir) / "helix.csv"
    pts = helix_points(0.012, 0.004, 100.0, 101)
    with open(f, "w") as fh:
        fh.write("x_mm,y_mm,z_mm\n")
        for p in pts:
            fh.write(",".join(repr(float(v)) for v in p) + "\n")
    return from_points(read_points_csv(f), name="csv")


@pytest.fixture(scope="module")
def csv_path(tmp_path_factory) -> ReferencePath:
    return _csv_path(str(tmp_path_factory.mktemp("csvpath")))


def _assert_rotation(R: np.ndarray, tol: float = 1e-12) -> None:
    assert np.allclose(R.T @ R, np.eye(3), atol=tol, rtol=0)
    assert abs(np.linalg.det(R) - 1.0) < tol


# --------------------------------------------------------------------------- orthonormality
@settings(max_examples=200, deadline=None)
@given(st.floats(-30.0, 150.0))
def test_paper_frame_orthonormal(s):
    _assert_rotation(_paper().frame(s).R)


@settings(max_examples=200, deadline=None)
@given(st.floats(-30.0, 150.0))
def test_helix_frame_orthonormal(s):
    _assert_rotation(_helix().frame(s).R)


@settings(max_examples=200, deadline=None)
@given(u=st.floats(-0.2, 1.2))
def test_csv_frame_orthonormal(csv_path, u):
    s = u * csv_path.length
    _assert_rotation(csv_path.frame(s).R)


def test_table_frames_orthonormal(csv_path):
    # The tabulated frames on [s_min, length] (RK4 of a skew-symmetric linear ODE, error
    # ~(K h)^5 per substep) are orthonormal to rounding. Past the end, the first RK4 substep
    # starts on the curvature discontinuity at s = length (k(length) = K, then 0): there the
    # table is orthonormal only to O((K h)^2 / 30) ~ 1e-9, which the re-orthonormalising
    # lookup hides (queries are checked above).
    for path in (_paper(), _helix(), csv_path):
        R = path.R
        err = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
        det = np.abs(np.linalg.det(R) - 1.0)
        main = path.s <= path.length + 1e-9
        assert err[main].max() < 1e-12 and det[main].max() < 1e-12
        assert err.max() < 1e-8 and det.max() < 1e-8


def test_frame_starts_at_origin_along_x():
    for path in (_paper(), _helix(), straight_path()):
        fr = path.frame(0.0)
        assert np.allclose(fr.p, 0.0, atol=1e-12)
        assert np.allclose(fr.R, np.eye(3), atol=1e-12)


# --------------------------------------------------------------------------- eq. (2) by finite differences
def _frame_derivative_residual(path: ReferencePath, s: float, h: float) -> float:
    """max |FD derivative of (T, N1, N2) - eq. (2) right-hand side| at s."""
    a, b, c = path.frame(s - h), path.frame(s + h), path.frame(s)
    dR = (b.R - a.R) / (2 * h)
    T, N1, N2 = c.R[:, 0], c.R[:, 1], c.R[:, 2]
    rhs = np.stack([c.k1 * N1 + c.k2 * N2, -c.k1 * T, -c.k2 * T], axis=1)
    return float(np.abs(dR - rhs).max())


@pytest.mark.parametrize("i", [1, 7, 123, 480, 777, 1199])
def test_frame_derivative_eq2_at_table_nodes(i):
    # (i >= 1: at s = 0 the straight entry margin meets k' != 0, a one-sided kink of R''.)
    # At a table node s_i with h = ds, frame(s_i +- ds) are the RK4 table entries themselves,
    # so the only error is the central difference truncation h^2/6 |R'''|, with
    # |R'''| <= K^3 + 3 K |k'| + |k''| (1/mm^3): ~1e-8 here. Tolerance 1e-7.
    path = _paper()
    ds = path._ds
    s = i * ds
    tol = ds ** 2 / 6 * (K_MAX ** 3 + 3 * K_MAX * K_PRIME_MAX + K_SECOND_MAX) * 10
    assert _frame_derivative_residual(path, s, ds) < max(tol, 1e-9)


@settings(max_examples=100, deadline=None)
@given(st.floats(2.0, 118.0))
def test_frame_derivative_eq2_random_s(s):
    # Between nodes the frame is the re-orthonormalised linear interpolation of the table:
    # its error is <= ds^2/8 |R''| <= ds^2/8 (|k'| + K^2) per entry. Dividing by 2h (h = 1 mm)
    # and adding the truncation h^2/6 |R'''| gives the tolerance below (~3e-6 vs |R'| ~ 1.6e-2).
    path = _paper()
    ds, h = path._ds, 1.0
    interp = ds ** 2 / 8 * (K_PRIME_MAX + K_MAX ** 2)
    trunc = h ** 2 / 6 * (K_MAX ** 3 + 3 * K_MAX * K_PRIME_MAX + K_SECOND_MAX)
    assert _frame_derivative_residual(path, s, h) < 2 * (2 * interp / (2 * h) + trunc)


@settings(max_examples=100, deadline=None)
@given(st.floats(2.0, 118.0))
def test_helix_frame_derivative_eq2(s):
    path = _helix()
    ds, h = path._ds, 1.0
    kp, K = HELIX_K * HELIX_TAU, HELIX_K
    interp = ds ** 2 / 8 * (kp + K ** 2)
    trunc = h ** 2 / 6 * (K ** 3 + 3 * K * kp + HELIX_K * HELIX_TAU ** 2)
    assert _frame_derivative_residual(path, s, h) < 2 * (2 * interp / (2 * h) + trunc)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.5, 119.5))
def test_dp_ds_is_tangent(s):
    # p is cubic Hermite with the table tangents; central difference with h = 0.1 mm has
    # truncation h^2/6 |p'''| = h^2/6 |T''| <= h^2/6 (K^2 + |k'|) ~ 2e-6.
    path = _paper()
    h = 0.1
    dp = (path.frame(s + h).p - path.frame(s - h).p) / (2 * h)
    T = path.frame(s).R[:, 0]
    interp = path._ds ** 2 / 8 * (K_PRIME_MAX + K_MAX ** 2)  # tangent interpolation error
    assert np.abs(dp - T).max() < 2 * (h ** 2 / 6 * (K_MAX ** 2 + K_PRIME_MAX) + interp)


def test_curvature_table_matches_definition():
    path = _paper()
    s = path.s
    inside = (s >= 0) & (s <= path.length)
    assert np.allclose(path.k1[inside], A1 * np.sin(W1 * s[inside]), atol=1e-15)
    assert np.allclose(path.k2[inside], A2 * np.sin(W2 * s[inside]), atol=1e-15)
    assert np.all(path.k1[~inside] == 0) and np.all(path.k2[~inside] == 0)


# --------------------------------------------------------------------------- constant curvature: a circle
@pytest.mark.parametrize("K", [0.0125, 0.015, 0.05])
def test_constant_curvature_is_circle(K):
    L = 120.0
    path = from_curvatures(lambda s: (K * np.ones_like(s), np.zeros_like(s)), L)
    # RK4 with 4 substeps of 0.025 mm: local error ~ (K h)^5 / K, far below 1e-9 mm;
    # Hermite interpolation between nodes: ds^4/384 |p''''| = ds^4 K^3 / 384 < 1e-10 mm.
    for s in np.concatenate([np.linspace(0, L, 97), [0.05, 33.333, 119.97]]):
        fr = path.frame(float(s))
        expect = np.array([math.sin(K * s) / K, (1 - math.cos(K * s)) / K, 0.0])
        assert np.abs(fr.p - expect).max() < 1e-6, s
        T = np.array([math.cos(K * s), math.sin(K * s), 0.0])
        N1 = np.array([-math.sin(K * s), math.cos(K * s), 0.0])
        assert np.abs(fr.R[:, 0] - T).max() < 1e-6
        assert np.abs(fr.R[:, 1] - N1).max() < 1e-6
        assert np.abs(fr.R[:, 2] - [0, 0, 1]).max() < 1e-12
        assert np.linalg.norm(fr.p - [0, 1 / K, 0]) == pytest.approx(1 / K, abs=1e-6)


def test_margins_are_straight_lines():
    K, L = 0.0125, 120.0
    path = from_curvatures(lambda s: (K * np.ones_like(s), np.zeros_like(s)), L, margin=30.0)
    assert path.s_min <= -30.0 + 1e-9 and path.s_max >= L + 30.0 - 1e-9
    for s in (-30.0, -12.3, -0.05):
        fr = path.frame(s)
        assert np.allclose(fr.p, [s, 0, 0], atol=1e-12)
        assert np.allclose(fr.R, np.eye(3), atol=1e-12)
    assert path.frame(L + 1.0).k1 == 0.0 and path.frame(-1.0).k1 == 0.0
    # Exit margin: straight after the first table interval past L. (Within that interval the
    # RK4 substep starting at s = L still sees k(L) = K, so the extension may turn by up to
    # K ds / 6; it is tangent to T(L) within K ds.)
    ds = path._ds
    a = path.frame(L + ds)
    for extra in (0.5, 10.0, 29.9):
        fr = path.frame(L + ds + extra)
        assert np.allclose(fr.p, a.p + extra * a.R[:, 0], atol=1e-9)
        assert np.allclose(fr.R, a.R, atol=1e-12)
    T_end = path.frame(L).R[:, 0]
    assert math.acos(min(1.0, float(T_end @ a.R[:, 0]))) <= K * ds


def test_lookup_clamps_outside_table():
    path = _paper()
    assert np.allclose(path.frame(path.s_min - 50).p, path.frame(path.s_min).p)
    assert np.allclose(path.frame(path.s_max + 50).p, path.frame(path.s_max).p)


# --------------------------------------------------------------------------- helix
def _frenet(path: ReferencePath, s: float, h: float = 1.0) -> tuple[float, float]:
    """Curvature and torsion from central differences of positions only."""
    p = [path.frame(s + j * h).p for j in (-2, -1, 0, 1, 2)]
    d1 = (p[3] - p[1]) / (2 * h)
    d2 = (p[3] - 2 * p[2] + p[1]) / h ** 2
    d3 = (p[4] - 2 * p[3] + 2 * p[1] - p[0]) / (2 * h ** 3)
    c = np.cross(d1, d2)
    kappa = np.linalg.norm(c) / np.linalg.norm(d1) ** 3
    tau = float(c @ d3) / float(c @ c)
    return float(kappa), tau


@pytest.mark.parametrize("s", [5.0, 30.0, 61.7, 90.0, 115.0])
def test_helix_curvature_and_torsion_finite_differences(s):
    # FD truncation is O(h^2 |p^(5)|) ~ h^2 K tau^2... relative < 1e-3 with h = 1 mm.
    kappa, tau = _frenet(_helix(), s)
    assert kappa == pytest.approx(HELIX_K, rel=1e-3)
    # The docstring's convention (the paper's, below eq. 2) is tau = -d/ds atan(k2/k1). With the
    # right-handed frame [T, N1, N2] the Frenet torsion (p' x p'') . p''' / |p' x p''|^2 is
    # +d/ds atan2(k2, k1) = -tau: helix_path(K, tau) winds with Frenet torsion -tau.
    assert abs(tau) == pytest.approx(HELIX_TAU, rel=1e-3)
    assert tau == pytest.approx(-HELIX_TAU, rel=1e-3)


def test_helix_closed_form_radius_and_axis():
    K, tau = HELIX_K, HELIX_TAU
    path = _helix()
    w = math.hypot(K, tau)
    a = K / w ** 2                       # helix radius K / (K^2 + tau^2)
    # At s = 0 T = +x and the Frenet normal is N1 = +y (k1(0) = K, k2(0) = 0). The helix axis
    # passes through p(0) + a N(0) along the Darboux vector (tau_F T + K B) / w, B = T x N = +z,
    # with the Frenet torsion tau_F = -tau (see above).
    centre = np.array([0.0, a, 0.0])
    axis = np.array([-tau, 0.0, K]) / w
    for s in np.linspace(0, 120, 41):
        p = path.frame(float(s)).p - centre
        along = p @ axis
        radial = np.linalg.norm(p - along * axis)
        assert radial == pytest.approx(a, abs=1e-6)
        assert along == pytest.approx(-tau / w * s, abs=1e-6)
    K_tab = np.hypot(path.k1, path.k2)
    inside = (path.s >= 0) & (path.s <= path.length)
    assert np.allclose(K_tab[inside], K, rtol=1e-12)


# --------------------------------------------------------------------------- from_points
@pytest.mark.parametrize("smoothing", [0.05, 0.0])
def test_from_points_circle_recovers_curvature_and_length(smoothing):
    K, L = 0.0125, 120.0
    path = from_points(circle_points(K, L, 121), smoothing=smoothing)
    inside = (path.s >= 0) & (path.s <= path.length)
    K_tab = np.hypot(path.k1, path.k2)[inside]
    assert np.all(np.abs(K_tab / K - 1) < 0.03)
    assert path.length == pytest.approx(L, rel=1e-3)
    # starts at the first point, along its tangent, N1 = +y; the circle is planar: k2 = 0
    fr = path.frame(0.0)
    assert np.allclose(fr.p, 0, atol=1e-3)
    assert np.allclose(fr.R, np.eye(3), atol=1e-2)
    assert np.abs(path.k2[inside]).max() < 1e-3 * K


@pytest.mark.parametrize("smoothing", [0.05, 0.0])
def test_from_points_helix_recovers_curvature_length_torsion(smoothing):
    K, tau, L = 0.01, 0.005, 120.0
    path = from_points(helix_points(K, tau, L, 121), smoothing=smoothing)
    inside = (path.s >= 0) & (path.s <= path.length)
    K_tab = np.hypot(path.k1, path.k2)[inside]
    assert np.all(np.abs(K_tab / K - 1) < 0.03)
    assert path.length == pytest.approx(L, rel=1e-3)
    for s in (30.0, 60.0, 90.0):
        kappa, tor = _frenet(path, s, h=2.0)
        assert kappa == pytest.approx(K, rel=0.03)
        assert tor == pytest.approx(tau, rel=0.05)  # right-handed helix: positive Frenet torsion


def test_from_points_positions_lie_on_the_curve():
    K, L = 0.0125, 120.0
    path = from_points(circle_points(K, L, 121))
    centre = np.array([0.0, 1 / K, 0.0])
    r = np.linalg.norm(path.points() - centre, axis=1)
    # smoothing = 0.05 mm^2 mean squared deviation allows ~0.22 mm RMS; exact points give far less
    assert np.abs(r - 1 / K).max() < 0.05


def test_check_curvature_raises_with_kmax_in_message():
    K = 0.0125
    path = from_points(circle_points(K, 120.0, 121))
    with pytest.raises(PathError, match="Kmax") as exc:
        path.check_curvature(0.8 * K)
    assert "1/mm" in str(exc.value)
    path.check_curvature(1.2 * K)  # enough curvature available: no error


def test_check_curvature_on_analytic_paths():
    s = np.linspace(0, 120, 1_200_001)
    K_true = float(np.hypot(A1 * np.sin(W1 * s), A2 * np.sin(W2 * s)).max())
    K, at = _paper().max_curvature()
    assert K == pytest.approx(K_true, rel=1e-4)   # table step 0.1 mm: K''ds^2/8 relative ~1e-5
    with pytest.raises(PathError, match="Kmax"):
        _paper().check_curvature(0.99 * K_true)
    _paper().check_curvature(K_true * 1.001)
    assert 0 <= at <= 120
    straight_path().check_curvature(1e-6)


@pytest.mark.parametrize("bad", [np.zeros((3, 3)), np.zeros((10, 2)), np.full((6, 3), np.nan),
                                 np.zeros((10, 3))])
def test_from_points_rejects_bad_input(bad):
    with pytest.raises(PathError):
        from_points(bad)


def test_from_curvatures_rejects_bad_length():
    with pytest.raises(PathError):
        from_curvatures(lambda s: (0 * s, 0 * s), 0.0)


# --------------------------------------------------------------------------- CSV
def test_read_points_csv_with_header(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("x,y,z\n0,0,0\n1.5,2,3\n# a comment\n\n4,5,6e-1\n")
    pts = read_points_csv(f)
    assert pts.shape == (3, 3)
    assert np.array_equal(pts, [[0, 0, 0], [1.5, 2, 3], [4, 5, 0.6]])


def test_read_points_csv_without_header(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("0,0,0\n1,2,3\n")
    assert np.array_equal(read_points_csv(f), [[0, 0, 0], [1, 2, 3]])


def test_read_points_csv_bad_row_raises(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("x,y,z\n0,0,0\n1,oops,3\n")
    with pytest.raises(PathError, match="row 3"):
        read_points_csv(f)


def test_read_points_csv_empty_raises(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("x,y,z\n")
    with pytest.raises(PathError):
        read_points_csv(f)


def test_csv_path_follows_points(csv_path):
    pts = helix_points(0.012, 0.004, 100.0, 101)
    assert csv_path.length == pytest.approx(100.0, rel=1e-3)
    assert np.allclose(csv_path.frame(0.0).p, pts[0], atol=1e-2)
    assert np.allclose(csv_path.frame(csv_path.length).p, pts[-1], atol=1e-2)


def test_read_points_csv_of_a_binary_file_is_a_path_error(tmp_path):
    f = tmp_path / "plan.csv"
    f.write_bytes(b"\x7fELF\x02\x01\x01\x00\xd0\xff\xfe" * 20)
    with pytest.raises(PathError, match="not a CSV text file"):
        read_points_csv(f)


def _arc(K: float, length: float, spacing: float) -> np.ndarray:
    th = np.linspace(0.0, length * K, int(round(length / spacing)) + 1)
    return np.stack([np.sin(th) / K, (1 - np.cos(th)) / K, 0 * th], axis=1)


def _curvature(path: ReferencePath) -> np.ndarray:
    inside = (path.s >= 0) & (path.s <= path.length)
    return np.hypot(path.k1, path.k2)[inside]


@pytest.mark.parametrize(("K", "length", "spacing"), [(0.004, 120.0, 1.0), (0.02, 300.0, 1.0), (0.04, 120.0, 5.0)])
def test_from_points_default_smoothing_keeps_an_arc_s_curvature_at_the_ends(K, length, spacing):
    # the default smoothing (0.05 mm^2) used to be spent at the ends: the 300 mm arc of 0.02 1/mm
    # came out at 0.031 1/mm there and failed a Kmax of 0.025
    path = from_points(_arc(K, length, spacing))
    k = _curvature(path)
    assert k[0] == pytest.approx(K, rel=0.02) and k[-1] == pytest.approx(K, rel=0.02)
    assert k.max() <= K * 1.03 and path.length == pytest.approx(length, abs=0.05)
    path.check_curvature(K * 1.05)


def test_from_points_keeps_a_planned_path_s_curvature_at_the_ends():
    # a smooth path whose curvature is 0.004 1/mm at s = 0 and 0.0105 1/mm at its end
    ref = from_curvatures(lambda s: (0.004 + 0.008 * np.sin(0.01 * np.pi * s), 0.011 * np.sin(0.02 * np.pi * s)), 120.0)
    inside = (ref.s >= 0) & (ref.s <= 120.0)
    k_true = np.hypot(ref.k1, ref.k2)[inside]
    k = _curvature(from_points(ref.p[inside][::10]))  # points every mm
    assert k[0] == pytest.approx(k_true[0], rel=0.02) and k[-1] == pytest.approx(k_true[-1], rel=0.02)
    assert k.max() == pytest.approx(k_true.max(), rel=0.02)


@pytest.mark.parametrize(("noise", "decimals"), [(0.05, None), (0.0, 1)])
def test_from_points_still_smooths_noisy_or_rounded_points(noise, decimals):
    pts = _arc(0.004, 120.0, 0.5) + np.random.default_rng(3).normal(0.0, noise, (241, 3))
    if decimals is not None:  # a CSV written with 0.1 mm resolution at 0.1 mm spacing
        pts = np.round(_arc(0.004, 120.0, 0.1), decimals)
    k = _curvature(from_points(pts))
    assert k.max() < 0.0047 and abs(k[0] - 0.004) < 0.0012 and abs(k[-1] - 0.004) < 0.0012  # no spike
