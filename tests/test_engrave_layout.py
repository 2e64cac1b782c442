"""Pattern layout of method ``engrave`` (paper 000 §4.2.1, §4.2.3): restricted CVT by Lloyd,
cell polygons, Delaunay edges, frames (eq. 9-10) and size bounds (eq. 11)."""

from __future__ import annotations

import numpy as np
import pytest

from stressform.errors import InputError
from stressform.geometry.primitives import rectangle_mesh
from stressform.methods.engrave.layout import (
    pattern_frames,
    restricted_voronoi,
    rotation_from_directions,
    size_bounds,
    z_rotation,
)


def _icosphere(level: int):
    """Unit icosphere by repeated 4-to-1 splitting of an icosahedron, projected to the sphere."""
    g = (1 + 5 ** 0.5) / 2
    V = np.array([[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g], [0, -1, -g],
                  [0, 1, -g], [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]], dtype=float)
    F = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                  [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    for _ in range(level):
        E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(E, axis=0, return_inverse=True)
        mid = len(V) + inv.reshape(3, -1).T
        V = np.vstack([V, 0.5 * (V[uniq[:, 0]] + V[uniq[:, 1]])])
        a, b, c = F.T
        ab, bc, ca = mid.T
        F = np.concatenate([np.column_stack(x) for x in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    return V / np.linalg.norm(V, axis=1, keepdims=True), F


@pytest.fixture(scope="module")
def square_layout():
    V, F = rectangle_mesh(1.0, 1.0, 16, 16)
    return restricted_voronoi(V, F, 64, samples_per_cell=200)


@pytest.fixture(scope="module")
def sphere_layout():
    V, F = _icosphere(3)
    return V, F, restricted_voronoi(V, F, 120, samples_per_cell=150)


def _polygon_centroid(P):
    x, y = P[:, 0], P[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cr = x * y1 - x1 * y
    A = cr.sum() / 2
    return np.array([((x + x1) * cr).sum(), ((y + y1) * cr).sum()]) / (6 * A)


def test_square_cells_tile_the_square(square_layout):
    """Flat unit square: the clipped polygons tile it (areas sum to 1, clipping is exact on a
    plane; the residual is the rare missed candidate neighbour near four-cell junctions), interior
    cells have the mean area A / cells within 5 % and about 6 neighbours (a CVT tends to hexagons:
    Gersho's conjecture, proven in 2D by Fejes Toth)."""
    L = square_layout
    assert L.areas.sum() == pytest.approx(1.0, abs=1e-3)
    interior = np.setdiff1d(np.arange(64), L.boundary_cells)
    assert len(interior) >= 25
    assert L.areas[interior].mean() == pytest.approx(1.0 / 64, rel=0.05)
    assert 5.6 <= L.neighbour_counts[interior].mean() <= 6.4
    assert np.all(np.abs(L.centers[:, 2]) < 1e-12)
    assert np.allclose(L.normals, [0, 0, 1])


def test_square_lloyd_is_centroidal(square_layout):
    """A converged Lloyd step leaves each site at its cell's centroid: the polygon centroid is
    within 5 % of the cell spacing sqrt(A / cells) of the site (the residual is the sampling's
    quadrature error, the polygons themselves are exact)."""
    L = square_layout
    spacing = 1.0 / 8
    offs = [np.linalg.norm(_polygon_centroid(L.polygon(i)[:, :2]) - L.centers[i, :2]) for i in range(64)]
    assert max(offs) < 0.05 * spacing


def test_square_boundary_distance_and_edges(square_layout):
    """e_b (eq. 11) is the distance to the nearest polygon edge: the inscribed disk fits in the
    polygon (pi e_b^2 <= area) and every polygon vertex is at least e_b away; boundary cells are
    the ones whose polygon reaches the square's rim, their boundary point lies on the rim."""
    L = square_layout
    assert np.all(L.boundary_distance > 0)
    assert np.all(np.pi * L.boundary_distance ** 2 <= L.areas * (1 + 1e-9))
    for i in range(64):
        d = np.linalg.norm(L.polygon(i) - L.centers[i], axis=1)
        assert d.min() >= L.boundary_distance[i] * (1 - 1e-9)
    rim = np.min(np.column_stack([L.boundary_points[:, :2], 1 - L.boundary_points[:, :2]]), axis=1)
    assert np.all(rim < 1e-9)
    xy = L.polygon_vertices[:, :2]
    assert xy.min() > -1e-9 and xy.max() < 1 + 1e-9
    touches = np.array([np.min(np.r_[L.polygon(i)[:, :2].ravel(), 1 - L.polygon(i)[:, :2].ravel()]) < 1e-9
                        for i in range(64)])
    assert np.array_equal(np.nonzero(touches)[0], L.boundary_cells)
    # Delaunay edges join distinct cells once each; every cell has a neighbour
    assert np.all(L.edges[:, 0] < L.edges[:, 1])
    assert len(np.unique(L.edges, axis=0)) == len(L.edges)
    assert np.all(L.neighbour_counts >= 2)


def test_sphere_cells_cover_the_area(sphere_layout):
    """Unit sphere: no boundary cells; the tangent-plane polygons cover the area 4 pi (mesh area
    3 % less at this level) with the small excess of a tangent-plane section, about
    (tan t / t)^2 - 1 ~ 1.5 % for cells of angular radius t ~ 0.18; each cell's normal is radial;
    the cells of the sampling cover the whole surface; about 6 neighbours on average (Euler:
    a closed triangulation of genus 0 has mean degree 6 - 12 / cells)."""
    V, F, L = sphere_layout
    from stressform.geometry.topology import face_areas
    area = face_areas(V, F).sum()
    assert len(L.boundary_cells) == 0
    assert L.areas.sum() == pytest.approx(area, rel=0.03)
    radial = L.centers / np.linalg.norm(L.centers, axis=1, keepdims=True)
    assert np.all(np.einsum("ck,ck->c", radial, L.normals) > 0.995)
    assert np.bincount(L.sample_cell, minlength=120).min() > 0
    assert L.neighbour_counts.mean() == pytest.approx(6 - 12 / 120, abs=0.15)


def test_frames_eq9_eq10():
    """R^z rows are orthonormal and right-handed with the normal as the third row (eq. 9); +z
    gives the identity; Lambda(alpha) turns the local x axis by alpha (eq. 2, 10); an angle from
    a direction field puts the local x axis on that direction's tangent part."""
    rng = np.random.default_rng(3)
    n = rng.normal(size=(50, 3))
    n[0] = [0, 0, 1]
    n[1] = [0, 0, -2]
    R = pattern_frames(n)
    unit = n / np.linalg.norm(n, axis=1, keepdims=True)
    assert np.allclose(np.einsum("cij,ckj->cik", R, R), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(R[:, 2], unit)
    assert np.allclose(R[0], np.eye(3))
    alpha = rng.uniform(-np.pi, np.pi, 50)
    Ra = pattern_frames(n, alpha)
    assert np.allclose(Ra[:, 0], np.cos(alpha)[:, None] * R[:, 0] + np.sin(alpha)[:, None] * R[:, 1])
    assert np.allclose(z_rotation(np.pi / 2) @ [1, 0, 0], [0, -1, 0])
    d = rng.normal(size=(50, 3))
    a = rotation_from_directions(R, d)
    tangent = d - np.einsum("ck,ck->c", d, unit)[:, None] * unit
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    assert np.allclose(pattern_frames(n, a)[:, 0], tangent, atol=1e-12)


def test_size_bounds_eq11():
    """L_max = e_b - eps / 2, L_min = t / 2 by default; a cell too small raises InputError."""
    lo, hi = size_bounds(np.array([1.0, 2.0]), thickness=0.4, min_feature=0.2)
    assert np.allclose(lo, 0.2) and np.allclose(hi, [0.9, 1.9])
    lo, _ = size_bounds(np.array([1.0]), thickness=0.4, min_feature=0.2, min_size=0.5)
    assert np.allclose(lo, 0.5)
    with pytest.raises(InputError, match="too small"):
        size_bounds(np.array([1.0, 0.25]), thickness=0.4, min_feature=0.2)
