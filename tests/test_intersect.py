"""Tests of stressform.geometry.intersect: the compiled ray walk and pair search.

References: analytic distances and contacts of hand-built triangles (stated in each docstring),
and brute force over all faces (every ray against every triangle) for the grid walks. The
broader mesh tests (spheres, tori, triangle soups, extrusions) live in test_extrude.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from stressform.geometry.intersect import (
    INTERSECT_RTOL,
    RAY_BARY_TOL,
    _moller_trumbore,
    ray_hits,
    self_intersections,
)
from stressform.geometry.primitives import pipe_mesh, rectangle_mesh

#: Distances of the compiled walk against analytic / brute-force values: a few round-offs of
#: float64 products of unit-size coordinates.
DIST_RTOL = 1e-12


def crossing_pipes():
    """Two open tubes crossing at right angles (axes y and x, offset in z): 3,200 faces, many of
    them intersecting in general position."""
    V1, F1 = pipe_mesh(0.5, 3.0, 40, 20)
    V2 = V1[:, [1, 0, 2]] + [-1.5, 1.5, 0.2137]
    F2 = F1[:, ::-1] + len(V1)
    return np.vstack([V1, V2]), np.vstack([F1, F2])


def brute_force_rays(V, F, o, d, skip=None, t_min=0.0, t_max=np.inf):
    """Nearest hit of every ray against every face (no grid): (r,) distances, (r,) faces."""
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    r, m = len(o), len(F)
    t = _moller_trumbore(np.repeat(o, m, axis=0), np.repeat(d, m, axis=0),
                         np.tile(V[F], (r, 1, 1))).reshape(r, m)
    bad = (t < t_min) | (t > np.broadcast_to(t_max, (r,))[:, None])
    if skip is not None:
        bad |= np.any(F[None, :, :] == skip[:, None, None], axis=2)
    t[bad] = np.inf
    return t.min(axis=1), np.where(np.isfinite(t.min(axis=1)), t.argmin(axis=1), -1)


# ----------------------------------------------------------------------------------------------
# ray_hits
# ----------------------------------------------------------------------------------------------

def test_ray_hits_known_triangle_at_known_distance():
    """Triangle (0,0,0), (1,0,0), (0,1,0) in z = 0; a ray from (0.3, 0.4, 5) straight down hits
    at 5, one tilted by (0.02, 0.02) per unit drop (unnormalized, scaled by 3) hits (0.4, 0.5, 0)
    at 5 sqrt(1.0008); one aimed beyond the hypotenuse and one pointing away miss."""
    V = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    F = np.array([[0, 1, 2]])
    o = np.array([[0.3, 0.4, 5.0]] * 4)
    d = np.array([[0.0, 0.0, -1.0], [0.06, 0.06, -3.0], [0.1, 0.1, -1.0], [0.0, 0.0, 1.0]])
    dist, face = ray_hits(V, F, o, d)
    assert face.tolist() == [0, 0, -1, -1]
    np.testing.assert_allclose(dist[:2], [5.0, 5.0 * np.sqrt(1.0008)], rtol=DIST_RTOL)
    assert np.all(np.isinf(dist[2:]))


def test_rays_through_shared_edges_and_vertices_do_not_slip_through():
    """A 10 x 10 grid of the unit square (z = 0): rays from z = 2 straight down through every
    vertex and every edge midpoint (where two to six faces meet) all hit at exactly 2."""
    V, F = rectangle_mesh(1.0, 1.0, 10, 10)
    x = np.linspace(0.0, 1.0, 21)
    X, Y = np.meshgrid(x, x)
    o = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, 2.0)])
    dist, face = ray_hits(V, F, o, np.tile([0.0, 0.0, -1.0], (len(o), 1)))
    assert np.all(face >= 0)
    np.testing.assert_allclose(dist, 2.0, rtol=DIST_RTOL)


def test_ray_distance_window_and_skip_vertex():
    """Unit squares at z = 1 and z = 2; rays up the z axis from (0.31, 0.47, 0) hit at 1, at 2
    with min_distance 1.5, nothing with max_distance 0.5 (a per-ray array here); a ray from a
    vertex of the lower square hits its own fan at 0, or the upper square at 1 when that
    vertex is skipped; zero and in-plane directions hit nothing."""
    V1, F1 = rectangle_mesh(1.0, 1.0, 4, 4)
    V = np.vstack([V1 + [0, 0, 1.0], V1 + [0, 0, 2.0]])
    F = np.vstack([F1, F1 + len(V1)])
    up = np.array([[0.0, 0.0, 1.0]])
    o = np.array([[0.31, 0.47, 0.0]])
    assert ray_hits(V, F, o, up)[0][0] == pytest.approx(1.0, rel=DIST_RTOL)
    assert ray_hits(V, F, o, up, min_distance=1.5)[0][0] == pytest.approx(2.0, rel=DIST_RTOL)
    dist, face = ray_hits(V, F, np.vstack([o, o]), np.vstack([up, up]),
                          max_distance=np.array([0.5, 1.5]))
    assert face[0] == -1 and np.isinf(dist[0]) and dist[1] == pytest.approx(1.0, rel=DIST_RTOL)
    k = 7                                               # an interior vertex of the lower square
    dist, face = ray_hits(V, F, V[k:k + 1], up)
    assert dist[0] == 0.0 and k in F[face[0]]
    dist, face = ray_hits(V, F, V[k:k + 1], up, skip_vertex=np.array([k]))
    assert dist[0] == pytest.approx(1.0, rel=DIST_RTOL) and face[0] >= len(F1)
    dist, face = ray_hits(V, F, np.array([[0.3, 0.3, 0.0], [0.31, 0.47, 1.0]]),
                          np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    assert face.tolist() == [-1, -1] and np.all(np.isinf(dist))


def test_nearest_hit_beyond_the_first_cell_with_a_hit():
    """A 20 x 20 grid of the unit square (z = 0) under one large triangle z = 0.5 - x that
    covers it and spans many cells: downward rays from z = 1 meet the large triangle's cells
    first, but where x > 0.5 it lies below the grid, so the nearest hit is the grid at
    distance 1 (the walk must not stop in the first cell that has any hit); where x < 0.5 it
    is the large triangle at 0.5 + x. Brute force over all faces agrees everywhere."""
    V1, F1 = rectangle_mesh(1.0, 1.0, 20, 20)
    big = np.array([[-0.1, -0.1, 0.6], [2.5, -0.1, -2.0], [-0.1, 2.5, 0.6]])
    V = np.vstack([V1, big])
    F = np.vstack([F1, [[len(V1), len(V1) + 1, len(V1) + 2]]])
    rng = np.random.default_rng(11)
    o = np.column_stack([rng.uniform(0.02, 0.98, (400, 2)), np.ones(400)])
    d = np.tile([0.0, 0.0, -1.0], (400, 1))
    dist, face = ray_hits(V, F, o, d)
    ref_d, _ = brute_force_rays(V, F, o, d)
    np.testing.assert_allclose(dist, ref_d, rtol=DIST_RTOL)
    below, above = o[:, 0] > 0.52, o[:, 0] < 0.48
    assert below.sum() > 100 and above.sum() > 100
    np.testing.assert_allclose(dist[below], 1.0, rtol=DIST_RTOL)
    assert np.all(face[below] < len(F1))
    np.testing.assert_allclose(dist[above], 0.5 + o[above, 0], rtol=DIST_RTOL)
    assert np.all(face[above] == len(F1))


def test_ray_hits_match_brute_force_on_crossing_pipes():
    """Random rays (from inside and outside the mesh's box, axis-aligned and oblique), and rays
    from every 7th vertex along +-z skipping that vertex: nearest hits equal the brute-force
    minimum over all faces (distances to DIST_RTOL; faces where the distance is not tied)."""
    V, F = crossing_pipes()
    rng = np.random.default_rng(3)
    lo, hi = V.min(axis=0), V.max(axis=0)
    o = lo - 0.2 * (hi - lo) + 1.4 * (hi - lo) * rng.random((300, 3))
    d = rng.normal(size=(300, 3))
    d[:60] = np.eye(3)[rng.integers(0, 3, 60)] * rng.choice([-1.0, 1.0], (60, 1))
    src = np.arange(0, len(V), 7)
    cases = [(o, d, None, 0.0, np.inf),
             (o, d, None, 0.5, rng.uniform(0.5, 3.0, len(o))),
             (np.vstack([V[src], V[src]]), np.tile([[0.0, 0.0, 1.0]], (2 * len(src), 1))
              * np.r_[np.ones(len(src)), -np.ones(len(src))][:, None],
              np.r_[src, src], 1e-9, np.inf)]
    for o_, d_, skip, t_min, t_max in cases:
        dist, face = ray_hits(V, F, o_, d_, skip_vertex=skip, min_distance=t_min,
                              max_distance=t_max)
        ref_d, _ = brute_force_rays(V, F, o_, d_, skip, t_min, t_max)
        assert np.array_equal(np.isfinite(dist), np.isfinite(ref_d))
        fin = np.isfinite(ref_d)
        assert fin.sum() > 50
        np.testing.assert_allclose(dist[fin], ref_d[fin], rtol=DIST_RTOL)
        # The hit face, unless another face lies at the same distance (an edge or vertex hit).
        unit = d_[fin] / np.linalg.norm(d_[fin], axis=1, keepdims=True)
        d_hit = _moller_trumbore(o_[fin], unit, V[F[face[fin]]])
        np.testing.assert_allclose(d_hit, ref_d[fin], rtol=DIST_RTOL)


# ----------------------------------------------------------------------------------------------
# self_intersections
# ----------------------------------------------------------------------------------------------

def test_triangles_crossing_touching_and_at_a_known_gap():
    """Triangle A in z = 0 and a vertical triangle B above its interior: B reaching down to
    z = -0.5 crosses A; B's lowest vertex at z = 0 touches it (counts); at a gap g the pair is
    reported exactly when g <= rtol * diagonal (here rtol = 1e-3, diagonal of the vertices'
    box), tested at 0.5 and 2 times that distance."""
    A = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    B = np.array([[0.5, 0.5, 0.0], [0.6, 0.4, 1.0], [0.4, 0.6, 1.0]])
    F = np.array([[0, 1, 2], [3, 4, 5]])
    crossing = np.vstack([A, B - [0, 0, 0.5]])
    assert self_intersections(crossing, F).tolist() == [[0, 1]]
    assert self_intersections(np.vstack([A, B]), F).tolist() == [[0, 1]]
    rtol = 1e-3
    for factor, want in ((0.5, [[0, 1]]), (2.0, [])):
        V = np.vstack([A, B])
        for _ in range(3):                              # the gap changes the diagonal: iterate
            diag = np.linalg.norm(V.max(axis=0) - V.min(axis=0))
            V = np.vstack([A, B + [0.0, 0.0, factor * rtol * diag]])
        assert self_intersections(V, F, rtol=rtol).tolist() == want


def test_vertex_neighbours_crossing_beyond_the_shared_vertex():
    """Faces A = (s, (2,0,0), (0,2,0)) and B = (s, b, c) share s = origin; B's far edge from
    b = (-0.4, 1.6, 1) to c = (1.6, -0.4, -1) pierces A's plane at its midpoint (0.6, 0.6, 0),
    inside A, although both end points lie outside A in plan: they meet along s-(0.6,0.6,0).
    Turning B so that its far edge crosses z = 0 at (-0.5, -0.5, 0) (B then meets z = 0 along
    s-(-0.5,-0.5,0), outside A) leaves them meeting at s only, as does a fan neighbour below
    A's plane."""
    V = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0],
                  [-0.4, 1.6, 1.0], [1.6, -0.4, -1.0], [-1.5, 0.5, 1.0], [0.5, -1.5, -1.0],
                  [-1.0, 0.2, -0.3], [0.2, -1.0, -0.3]])
    assert self_intersections(V, np.array([[0, 1, 2], [0, 3, 4]])).tolist() == [[0, 1]]
    assert len(self_intersections(V, np.array([[0, 1, 2], [0, 5, 6]]))) == 0
    assert len(self_intersections(V, np.array([[0, 1, 2], [0, 7, 8]]))) == 0


def test_coplanar_overlap_and_fold():
    """In the plane z = 0: two disjoint triangles with overlapping boxes are apart, two that
    overlap are reported; on a shared edge, a flat continuation is not, a fold (apexes on the
    same side) is, a hinge (apex on the same side in plan but 0.5 above the plane) is not, and
    a duplicate face in reverse orientation is."""
    V = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0],
                  [1.0, 1.0, 0.0], [0.6, 1.0, 0.0], [1.0, 0.6, 0.0],
                  [0.2, 0.2, 0.0], [0.2, 0.5, 0.0], [0.5, 0.2, 0.0],
                  [1.0, 1.0, 0.0], [0.3, 0.3, 0.0], [0.3, 0.3, 0.5]])
    assert len(self_intersections(V, np.array([[0, 1, 2], [3, 4, 5]]))) == 0
    assert self_intersections(V, np.array([[0, 1, 2], [6, 7, 8]])).tolist() == [[0, 1]]
    assert len(self_intersections(V, np.array([[0, 1, 2], [2, 1, 9]]))) == 0
    assert self_intersections(V, np.array([[0, 1, 2], [2, 1, 10]])).tolist() == [[0, 1]]
    # A hinge: the apex above the first face's interior, out of its plane (same side in plan).
    assert len(self_intersections(V, np.array([[0, 1, 2], [2, 1, 11]]))) == 0
    assert self_intersections(V, np.array([[0, 1, 2], [0, 2, 1]])).tolist() == [[0, 1]]


def test_pairs_independent_of_face_order_scale_and_subset():
    """Crossing pipes: relabelling the faces relabels the pairs (the grid order inside is not
    the mesh order); scaling by 1e8 and moving the mesh far away change nothing (relative
    tolerance); ``faces=`` returns exactly the full result's pairs that touch the subset; every
    pair joins the two pipes (each tube is embedded)."""
    V, F = crossing_pipes()
    pairs = self_intersections(V, F)
    m1 = len(F) // 2
    assert len(pairs) > 100
    assert np.all(pairs[:, 0] < pairs[:, 1])
    assert np.all(pairs[:, 0] < m1) and np.all(pairs[:, 1] >= m1)
    assert np.array_equal(pairs, pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))])
    perm = np.random.default_rng(1).permutation(len(F))
    new_of_old = np.argsort(perm)
    got = self_intersections(V, F[perm])
    back = np.sort(perm[got], axis=1)
    assert np.array_equal(back[np.lexsort((back[:, 1], back[:, 0]))], pairs)
    assert np.array_equal(self_intersections(1e8 * V + [3e9, -1e9, 0.0], F), pairs)
    subset = np.unique(new_of_old[:400])
    want = pairs[np.isin(pairs, subset).any(axis=1)]
    assert len(want) > 0
    assert np.array_equal(self_intersections(V, F, faces=subset), want)
    assert np.array_equal(self_intersections(V, F, faces=np.r_[subset, subset[:5]]), want)


def test_empty_and_tiny_inputs():
    """No faces or one face: no pairs, no hits; the default tolerance is the documented one."""
    V = np.eye(3)
    assert self_intersections(V, np.zeros((0, 3), np.int64)).shape == (0, 2)
    assert self_intersections(V, np.array([[0, 1, 2]])).shape == (0, 2)
    dist, face = ray_hits(V, np.zeros((0, 3), np.int64), np.zeros((2, 3)), np.ones((2, 3)))
    assert face.tolist() == [-1, -1] and np.all(np.isinf(dist))
    assert INTERSECT_RTOL == 1e-10 and RAY_BARY_TOL == 1e-9
