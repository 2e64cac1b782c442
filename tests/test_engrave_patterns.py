"""Implicit shell and parametric patterns of method ``engrave`` (paper 000 §4.1, §4.2, eq. 1-16).

Gradients are checked against central finite differences (step 1e-6, acceptance 1e-4 of the
largest entry); shapes against analytic solutions; the shell distance against a brute-force
distance computed a different way (plane projection + edge segments, all pairs)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy import ndimage

from stressform.errors import InputError
from stressform.geometry.distance import TriangleGrid, shell_implicit
from stressform.geometry.primitives import bowl_mesh, rectangle_mesh
from stressform.methods.engrave import patterns as pt
from stressform.methods.engrave.layout import pattern_frames, restricted_voronoi

FD_STEP = 1e-6
FD_RTOL = 1e-4


def _fd_check(fun, theta, analytic, with_active=False):
    """Central differences of ``fun(theta)[0]`` per column of ``theta (c, n)`` (all cells at
    once: each pair depends on its own cell only) vs ``analytic (k, n)``.

    With ``with_active``, ``fun(theta)[1]`` is the active branch of each point (a min / max
    field): points whose branch changes within +-step sit on a kink, where only one-sided
    derivatives exist; they are left out, and must be under 1 % of the points.
    """
    for j in range(theta.shape[1]):
        tp, tm = theta.copy(), theta.copy()
        tp[:, j] += FD_STEP
        tm[:, j] -= FD_STEP
        up, down = fun(tp), fun(tm)
        fd = (up[0] - down[0]) / (2 * FD_STEP)
        ok = np.ones(len(fd), dtype=bool)
        if with_active:
            ok = up[1] == down[1]
            assert (~ok).mean() < 0.01
        scale = np.abs(analytic[:, j]).max()
        assert scale > 0
        err = np.abs(fd - analytic[:, j])[ok].max() / scale
        assert err < FD_RTOL, f"parameter {j}: finite-difference mismatch {err:.2e}"


@pytest.fixture(scope="module")
def plate():
    V, F = rectangle_mesh(1.0, 1.0, 12, 12)
    L = restricted_voronoi(V, F, 16, samples_per_cell=200)
    return V, F, L


def _pairs_near_centers(L, k, spread, rng):
    cell = rng.integers(0, len(L.centers), k)
    pts = L.centers[cell] + rng.normal(0, spread, (k, 3)) * [1, 1, 0.3]
    return pts, cell


# --- implicit shell -----------------------------------------------------------------------------


def _brute_distance(V, F, P):
    """Distance of each point to each triangle by projection on its plane (inside test by edge
    orientation) or else the nearest of its three edge segments; min over all triangles."""
    T = V[F]
    a, b, c = T[:, 0], T[:, 1], T[:, 2]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1)[:, None]
    h = np.einsum("qmk,mk->qm", P[:, None, :] - a[None], n)
    foot = P[:, None, :] - h[..., None] * n[None]
    inside = np.ones(h.shape, dtype=bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("qmk,mk->qm", np.cross(v - u, foot - u[None]), n) >= 0
    best = np.where(inside, np.abs(h), np.inf)
    for u, v in ((a, b), (b, c), (c, a)):
        e = v - u
        t = np.clip(np.einsum("qmk,mk->qm", P[:, None] - u[None], e) / (e * e).sum(1), 0, 1)
        best = np.minimum(best, np.linalg.norm(P[:, None] - (u[None] + t[..., None] * e[None]), axis=2))
    return best.min(1)


def test_shell_implicit_matches_brute_force():
    """phi = t/2 - dist to the bowl (an open, curved mesh) to 1e-10 within the band; clamped to
    t/2 - band outside it; the foot point is at the reported distance on its reported face
    (the paper's round-edged shell)."""
    V, F = bowl_mesh(1.0, 0.25)
    rng = np.random.default_rng(0)
    P = rng.uniform(V.min(0) - 0.3, V.max(0) + 0.3, (1500, 3))
    t, band = 0.1, 0.3
    phi, foot, face = shell_implicit(V, F, t, P, band=band, return_closest=True, edges="round")
    ref = _brute_distance(V, F, P)
    near = ref < band
    assert near.sum() > 300 and (~near).sum() > 100
    assert np.abs(phi[near] - (0.5 * t - ref[near])).max() < 1e-10
    assert np.all(phi[~near] == 0.5 * t - band)
    assert np.all(face[~near] == -1) and np.all(face[near] >= 0)
    assert np.allclose(np.linalg.norm(P[near] - foot[near], axis=1), ref[near], atol=1e-10)
    a, b, c = (V[F[face[near]]][:, i] for i in range(3))
    normal = np.cross(b - a, c - a)
    assert np.abs(np.einsum("qk,qk->q", foot[near] - a, normal)).max() < 1e-10
    with pytest.raises(InputError):
        shell_implicit(V, F, -1.0, P)


def test_flat_edged_shell_of_a_square_plate_is_the_box():
    """edges = "flat" on the unit square (z = 0): phi = min(t/2 - |z|, s) with s the signed
    in-plane distance to the square (analytic: min(x, 1-x, y, 1-y) inside, minus the 2D distance
    outside), to 1e-12 within the band; so phi > 0 exactly inside the box [0,1]^2 x [-t/2, t/2]."""
    V, F = rectangle_mesh(1.0, 1.0, 7, 5)
    rng = np.random.default_rng(9)
    t, band = 0.2, 0.5
    P = rng.uniform([-0.3, -0.3, -0.3], [1.3, 1.3, 0.3], (4000, 3))
    phi = shell_implicit(V, F, t, P, band=band)
    x, y, z = P.T
    inside2d = (x >= 0) & (x <= 1) & (y >= 0) & (y <= 1)
    inner = np.minimum.reduce([x, 1 - x, y, 1 - y])
    outer = np.hypot(np.clip(-x, 0, None) + np.clip(x - 1, 0, None), np.clip(-y, 0, None) + np.clip(y - 1, 0, None))
    ref = np.minimum(0.5 * t - np.abs(z), np.where(inside2d, inner, -outer))
    dist = np.hypot(z, outer)
    ok = dist < band
    assert ok.sum() > 3000
    assert np.abs(phi[ok] - ref[ok]).max() < 1e-12
    with pytest.raises(InputError):
        shell_implicit(V, F, t, P, edges="square")


def test_grid_reuse_is_consistent():
    """A TriangleGrid queried twice on different point sets equals fresh queries (no state)."""
    V, F = bowl_mesh(1.0, 0.3)
    g = TriangleGrid(V, F, 0.2)
    rng = np.random.default_rng(1)
    P = rng.uniform(-1, 1, (300, 3))
    d1 = g.query(P)[0]
    g.query(rng.uniform(-1, 1, (50, 3)))
    assert np.array_equal(d1, TriangleGrid(V, F, 0.2).query(P)[0])


# --- regular patterns -------------------------------------------------------------------------


def test_superellipsoid_p2_is_a_sphere():
    """p = 2, n = 1, L1 = L2 = L3 = L: E = |x|^2 / L^2 - 1, zero exactly on the sphere of radius
    L (analytic), negative inside; with L3 large it is a disk of radius L in the plane."""
    rng = np.random.default_rng(2)
    d = rng.normal(size=(200, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    Lr = 0.7
    cell = np.zeros(200, dtype=np.int64)
    c0 = np.array([[0.3, -0.2, 1.0]])
    R = pattern_frames(np.array([[0.2, 0.5, 1.0]]))
    for scale, sign in ((1.0, 0), (0.9, -1), (1.1, 1)):
        P, _ = pt.regular_pattern(c0 + scale * Lr * d, cell, c0, R, np.full((1, 3), Lr), np.zeros(1),
                                  np.full(1, 2.0), 1)
        if sign == 0:
            assert np.abs(P).max() < 1e-12
        else:
            assert np.all(np.sign(P) == sign)
    assert np.allclose(P, 1.1 ** 2 - 1)


def test_regular_pattern_symmetry_and_gradient(plate):
    """The union of n super-ellipsoids turned by k pi / n (eq. 2-3) is invariant under a turn
    by pi / n about the normal; dP / d(L1, L2, L3, alpha, p) matches central differences."""
    _, _, L = plate
    rng = np.random.default_rng(4)
    c = len(L.centers)
    pts, cell = _pairs_near_centers(L, 3000, 0.05, rng)
    theta = np.column_stack([rng.uniform(0.03, 0.06, (c, 3)), rng.uniform(-3, 3, c), rng.uniform(2, 6, c)])
    fun = lambda th: pt.regular_pattern(pts, cell, L.centers, L.frames, th[:, :3], th[:, 3], th[:, 4], 3)
    value, grad = fun(theta)
    assert (value < 0).mean() > 0.05
    _fd_check(fun, theta, grad)
    turned = theta.copy()
    turned[:, 3] += np.pi / 3
    assert np.allclose(fun(turned)[0], value, atol=1e-12)
    # the numba kernel vs the numpy super-ellipsoid of eq. 1, branch by branch (eq. 2-3)
    X = np.einsum("kij,kj->ki", L.frames[cell], pts - L.centers[cell])
    branches = []
    for k in (1, 2, 3):
        th = k * np.pi / 3 + theta[cell, 3]
        loc = np.column_stack([np.cos(th) * X[:, 0] + np.sin(th) * X[:, 1],
                               -np.sin(th) * X[:, 0] + np.cos(th) * X[:, 1], X[:, 2]])
        branches.append(pt.superellipsoid(loc, theta[cell, :3], theta[cell, 4])[0])
    ref = np.min(branches, axis=0)
    assert np.abs(value - ref).max() <= 1e-12 * np.abs(ref).max()


# --- irregular patterns -----------------------------------------------------------------------


def _hexagon_cell(radius=1.0):
    ang = np.arange(6) * np.pi / 3 + 0.1
    verts = np.column_stack([radius * np.cos(ang), radius * np.sin(ang), np.zeros(6)])
    return np.zeros((1, 3)), np.eye(3)[None], verts, np.array([0, 6])


@pytest.mark.parametrize("s", [1.0, 0.5])
def test_irregular_linear_spline_interpolates_the_cell(s):
    """Order xi = 2 (piecewise linear) on a regular hexagon: in the mid-plane the pattern passes
    through the shifted vertices s p_i + (1 - s) c0 (eq. 4), so P = 0 there; at the center
    P = -d < 0; xi = 3 rounds the corners, so the vertices lie outside (P > 0)."""
    c0, R, verts, off = _hexagon_cell()
    ctrl2 = pt.irregular_cells(c0, R, verts, off, order=2)
    cell = np.zeros(6, dtype=np.int64)
    P, _ = pt.irregular_pattern(s * verts, cell, c0, R, ctrl2, np.array([s]), 0.2)
    assert np.abs(P).max() < 1e-12
    P0, _ = pt.irregular_pattern(c0, np.zeros(1, dtype=np.int64), c0, R, ctrl2, np.array([s]), 0.2)
    assert P0[0] < 0
    ctrl3 = pt.irregular_cells(c0, R, verts, off, order=3)
    P3, _ = pt.irregular_pattern(s * verts, cell, c0, R, ctrl3, np.array([s]), 0.2)
    assert np.all(P3 > 1e-3 * s)


def test_irregular_pattern_gradient(plate):
    """dP / ds of eq. 6-7 on the Voronoi cells of the plate vs central differences, for
    B-spline orders 2, 3 and 4."""
    _, _, L = plate
    rng = np.random.default_rng(5)
    pts, cell = _pairs_near_centers(L, 3000, 0.06, rng)
    s = rng.uniform(0.3, 0.9, (len(L.centers), 1))
    for order in (2, 3, 4):
        ctrl = pt.irregular_cells(L.centers, L.frames, L.polygon_vertices, L.polygon_offsets, order=order)
        fun = lambda th, ctrl=ctrl: pt.irregular_pattern(pts, cell, L.centers, L.frames, ctrl, th[:, 0], 0.05)
        value, grad = fun(s)
        assert 0.05 < (value < 0).mean() < 0.95
        _fd_check(fun, s, grad)


# --- customized patterns ----------------------------------------------------------------------


def _brute_mec(P):
    """Smallest circle through 2 or 3 of the points that holds them all (exhaustive)."""
    best = (None, np.inf)
    for i, j in itertools.combinations(range(len(P)), 2):
        c = 0.5 * (P[i] + P[j])
        r = np.linalg.norm(P[i] - c)
        if r < best[1] and np.all(np.linalg.norm(P - c, axis=1) <= r * (1 + 1e-12)):
            best = (c, r)
    for i, j, k in itertools.combinations(range(len(P)), 3):
        A = 2 * np.array([P[j] - P[i], P[k] - P[i]])
        if abs(np.linalg.det(A)) < 1e-12:
            continue
        c = np.linalg.solve(A, [P[j] @ P[j] - P[i] @ P[i], P[k] @ P[k] - P[i] @ P[i]])
        r = np.linalg.norm(P[i] - c)
        if r < best[1] and np.all(np.linalg.norm(P - c, axis=1) <= r * (1 + 1e-12)):
            best = (c, r)
    return best


def test_min_enclosing_circle_known_sets():
    """Square: its circumcircle; obtuse triangle: the circle on its longest side; equilateral
    triangle of side 1: circumradius 1 / sqrt 3; collinear points: half their span; random
    sets: the exhaustive search over 2- and 3-point circles."""
    c, r = pt.min_enclosing_circle(np.array([[0, 0], [2, 0], [2, 2], [0, 2], [1, 1]]))
    assert np.allclose(c, [1, 1]) and r == pytest.approx(2 ** 0.5, rel=1e-12)
    c, r = pt.min_enclosing_circle(np.array([[0, 0], [4, 0], [2, 0.5]]))
    assert np.allclose(c, [2, 0]) and r == pytest.approx(2, rel=1e-12)
    c, r = pt.min_enclosing_circle(np.array([[0, 0], [1, 0], [0.5, 3 ** 0.5 / 2]]))
    assert np.allclose(c, [0.5, 3 ** 0.5 / 6]) and r == pytest.approx(1 / 3 ** 0.5, rel=1e-12)
    c, r = pt.min_enclosing_circle(np.array([[0, 0], [1, 1], [3, 3], [2, 2]]))
    assert np.allclose(c, [1.5, 1.5]) and r == pytest.approx(1.5 * 2 ** 0.5, rel=1e-12)
    rng = np.random.default_rng(6)
    for _ in range(20):
        P = rng.normal(size=(12, 2))
        c, r = pt.min_enclosing_circle(P, seed=int(rng.integers(1000)))
        cb, rb = _brute_mec(P)
        assert r == pytest.approx(rb, rel=1e-10) and np.allclose(c, cb, atol=1e-10)


def _star(k=5, inner=0.5):
    ang = np.arange(2 * k) * np.pi / k
    rad = np.where(np.arange(2 * k) % 2 == 0, 1.0, inner)
    return np.column_stack([3 + 2 * rad * np.cos(ang), -1 + 2 * rad * np.sin(ang)])


@pytest.fixture(scope="module")
def star_outline():
    return pt.custom_outline(_star())


def test_custom_outline_normalised_and_reproduced(star_outline):
    """The outline is mapped to its minimum enclosing circle (unit, at the origin); the
    thin-plate fit reproduces every outline sample (all vertices among them) to 1e-8, is
    negative inside (the star's center) and positive outside (beyond the unit circle)."""
    out = star_outline
    assert np.linalg.norm(out.outline, axis=1).max() == pytest.approx(1.0, rel=1e-12)
    f, _ = out(out.outline)
    assert np.abs(f).max() < 1e-8
    on = out.centers[:int(pt._OUTLINE_FRACTION * pt.CUSTOM_SAMPLES)]
    assert np.abs(out(on)[0]).max() < 1e-8
    assert out(np.zeros((1, 2)))[0][0] < -0.2
    ring = 1.15 * np.column_stack([np.cos(np.linspace(0, 6, 50)), np.sin(np.linspace(0, 6, 50))])
    assert np.all(out(ring)[0] > 0)
    # the tabulated (bicubic Hermite) form the patterns use stays close to the exact sum
    x = np.random.default_rng(10).uniform(-1.25, 1.25, (20000, 2))
    x = x[np.linalg.norm(x, axis=1) < pt.CUSTOM_FIT_RADIUS]
    fe, _ = out(x)
    fi, _ = out.interpolate(x)
    assert np.abs(fi - fe).max() < 1e-3 and np.median(np.abs(fi - fe)) < 1e-6


def test_custom_outline_self_intersection_raises():
    """A figure-eight outline (crossing edges) is bad input: InputError, exit code 2, one line."""
    bow = np.array([[0, 0], [1, 1], [1, 0], [0, 1]], dtype=float)
    with pytest.raises(InputError) as err:
        pt.custom_outline(bow)
    assert err.value.exit_code == 2 and "intersects itself" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(InputError):
        pt.custom_outline(np.array([[0, 0], [1, 0]], dtype=float))


def test_custom_pattern_gradient(plate, star_outline):
    """dP / d(s_x, alpha) of eq. 8 vs central differences; s_x is the pattern's radius."""
    _, _, L = plate
    rng = np.random.default_rng(7)
    pts, cell = _pairs_near_centers(L, 2000, 0.05, rng)
    c = len(L.centers)
    theta = np.column_stack([rng.uniform(0.04, 0.08, c), rng.uniform(-3, 3, c)])
    fun = lambda th: pt.custom_pattern(pts, cell, L.centers, L.frames, star_outline, th[:, 0], th[:, 1], 0.05)
    value, grad = fun(theta)
    assert 0.05 < (value < 0).mean() < 0.95
    _fd_check(fun, theta, grad)


# --- engraving and dual engraving -------------------------------------------------------------


def _slab_points(h, t, layers=4):
    x = np.arange(h / 2, 1, h)
    z = (np.arange(layers) + 0.5) / layers * t - t / 2
    return np.stack(np.meshgrid(x, x, z, indexing="ij"), axis=-1).reshape(-1, 3)


def test_engraved_plate_hole_volume_and_culling(plate):
    """Eq. 12 on a flat plate with ellipsoidal holes (p = 2, n = 1, L1 = L2 = R_i, L3 = t): the
    solid fraction of the layer at height z is 1 - sum_i pi R_i^2 (1 - z^2 / t^2) (the
    ellipsoid's cross-section, analytic), to the grid's quadrature error; KD-tree culling gives
    exactly the field of an all-pairs evaluation."""
    V, F, L = plate
    t = 0.05
    c = len(L.centers)
    R = 0.6 * L.boundary_distance
    layers = 4
    P = _slab_points(0.004, t, layers)
    phi_s = shell_implicit(V, F, t, P)
    Ls = np.column_stack([R, R, np.full(c, t)])
    radius = pt.regular_radius(Ls, np.full(c, 2.0), 0.5 * t)
    pi, ci = pt.candidate_pairs(P, L.centers, radius)
    assert len(pi) < len(P)  # vs c * len(P) without culling
    args = (L.centers, L.frames, Ls, np.zeros(c), np.full(c, 2.0), 1)
    val, grad = pt.regular_pattern(P[pi], ci, *args)
    field = pt.engrave(phi_s, pi, ci, val, grad)
    solid = (field.phi > 0).reshape(-1, layers).mean(axis=0)
    z = P[:layers, 2]
    expected = 1 - np.pi * (R ** 2).sum() * (1 - z ** 2 / t ** 2)
    assert np.allclose(solid, expected, atol=2e-3)
    # all pairs, no culling
    sub = np.arange(0, len(P), 13)
    ai, ac = np.repeat(sub, c), np.tile(np.arange(c), len(sub))
    va, ga = pt.regular_pattern(P[ai], ac, *args)
    full = pt.engrave(phi_s[sub], np.repeat(np.arange(len(sub)), c), ac, va, ga)
    assert np.array_equal(full.phi, field.phi[sub]) and np.array_equal(full.active, field.active[sub])


def test_engrave_field_gradient(plate):
    """dPhi / dtheta of eq. 12 on the active branch vs central differences of the whole field
    (every cell perturbed at once: a point's Phi depends on its active pattern only), and the
    per-pattern sum of parameter_gradient vs the difference of the summed field."""
    V, F, L = plate
    rng = np.random.default_rng(8)
    t = 0.05
    c = len(L.centers)
    P = np.column_stack([rng.uniform(0, 1, (4000, 2)), rng.uniform(-0.6 * t, 0.6 * t, 4000)])
    phi_s = shell_implicit(V, F, t, P)
    s = rng.uniform(0.4, 0.8, (c, 1))
    ctrl = pt.irregular_cells(L.centers, L.frames, L.polygon_vertices, L.polygon_offsets, order=3)
    radius = pt.irregular_radius(ctrl, np.full(c, 1.0), t, 0.5 * t)
    pi, ci = pt.candidate_pairs(P, L.centers, radius)

    def fun(th):
        v, g = pt.irregular_pattern(P[pi], ci, L.centers, L.frames, ctrl, th[:, 0], t)
        f = pt.engrave(phi_s, pi, ci, v, g)
        return f.phi, f.active

    v, g = pt.irregular_pattern(P[pi], ci, L.centers, L.frames, ctrl, s[:, 0], t)
    field = pt.engrave(phi_s, pi, ci, v, g)
    assert (field.active >= 0).mean() > 0.2
    _fd_check(fun, s, field.grad, with_active=True)
    w = rng.uniform(size=len(P))
    g = pt.parameter_gradient(field, w, c)
    for i in range(3):
        sp, sm = s.copy(), s.copy()
        sp[i] += FD_STEP
        sm[i] -= FD_STEP
        fd = (w @ fun(sp)[0] - w @ fun(sm)[0]) / (2 * FD_STEP)
        assert fd == pytest.approx(g[i, 0], rel=FD_RTOL, abs=FD_RTOL * np.abs(g).max())


def test_dual_engraving_connected_and_gradient(plate):
    """Eq. 14-16 on the plate: kept round islands joined by p = 8 struts along the Delaunay edges
    and to the rim. The mid-plane solid is one connected piece (the struts join every island),
    island centers and edge midpoints are solid, a Voronoi vertex far from struts is void, and
    dPhi / d(island L, strut L1, L3) matches central differences."""
    V, F, L = plate
    t = 0.05
    c = len(L.centers)
    R = 0.5 * L.boundary_distance
    sc, sf, half = pt.strut_frames(*L.strut_segments())
    e = len(sc)
    w1 = pt.strut_widths(np.linspace(1, 2, e), 0.01, 0.02)
    assert w1.min() == pytest.approx(0.01) and w1.max() == pytest.approx(0.02)
    w3 = np.full(e, t)

    def fun(theta_island, l1, l3, points):
        phi_s = shell_implicit(V, F, t, points)
        Ls = np.column_stack([theta_island[:, 0], theta_island[:, 0], np.full(c, 100 * t)])
        pi, ci = pt.candidate_pairs(points, L.centers, pt.regular_radius(Ls, np.full(c, 2.0), 0.5 * t))
        v, g = pt.regular_pattern(points[pi], ci, L.centers, L.frames, Ls, np.zeros(c), np.full(c, 2.0), 1)
        g = g[:, :2].sum(axis=1, keepdims=True)   # L1 = L2 = R
        si, ei = pt.candidate_pairs(points, sc, pt.strut_radius(half, l1, l3, 0.5 * t))
        sv, sg = pt.strut_pattern(points[si], ei, sc, sf, half, l1, l3)
        return pt.dual_engrave(phi_s, pi, ci, v, g, si, ei, sv, sg, c)

    h = 0.004
    x = np.arange(h / 2, 1, h)
    grid = np.stack(np.meshgrid(x, x, [0.0], indexing="ij"), axis=-1).reshape(-1, 3)
    field = fun(R[:, None], w1, w3, grid)
    solid = (field.phi > 0).reshape(len(x), len(x))
    assert ndimage.label(solid)[1] == 1
    assert 0.1 < solid.mean() < 0.7
    probe = np.r_[L.centers, 0.5 * (L.centers[L.edges[:, 0]] + L.centers[L.edges[:, 1]])]
    assert np.all(fun(R[:, None], w1, w3, probe).phi > 0)
    verts = L.polygon_vertices
    rel = verts[:, None, :] - sc[None]
    along = np.clip(np.einsum("vek,ek->ve", rel, sf[:, 1]), -half, half)
    seg_dist = np.linalg.norm(rel - along[..., None] * sf[None, :, 1], axis=2).min(axis=1)
    inner = np.all((verts[:, :2] > 0.1) & (verts[:, :2] < 0.9), axis=1)
    far = verts[(seg_dist > 0.03) & inner]
    assert len(far) > 0
    assert np.all(fun(R[:, None], w1, w3, far).phi < 0)

    rng = np.random.default_rng(9)
    pts = np.column_stack([rng.uniform(0, 1, (3000, 2)), rng.uniform(-0.4 * t, 0.4 * t, 3000)])
    base = fun(R[:, None], w1, w3, pts)
    isl, st = (base.active >= 0) & (base.active < c), base.active >= c
    assert isl.mean() > 0.05 and st.mean() > 0.01
    def islands(th):
        f = fun(th, w1, w3, pts)
        return f.phi, f.active

    def struts(th):
        f = fun(R[:, None], th[:, 0], th[:, 1], pts)
        return f.phi, f.active

    _fd_check(islands, R[:, None], np.where(isl, base.grad[:, 0], 0.0)[:, None], with_active=True)
    _fd_check(struts, np.column_stack([w1, w3]), np.where(st[:, None], base.grad[:, :2], 0.0), with_active=True)
