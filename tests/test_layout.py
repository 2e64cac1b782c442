"""Field-aligned quad-dominant layouts (stressform.param): seamless map + integer iso-lines.

Acceptance (paper 001 §6.4 and the layout issue): on the shared beetle and bunny, a bowl and a flat
shelf, a layout of a few hundred to a few thousand cells aligned with a completed boundary-aligned
cross field has mean alignment <= 10 degrees, median edge within [0.8 H, 1.2 H], >= 80 % quads,
no T-junctions and cell areas adding up to the surface area (1e-9).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import shared_mesh
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from stressform.fields.cross import (
    boundary_aligned_constraints,
    complete_cross_field,
    cross_field_singularities,
)
from stressform.geometry import primitives, repair, topology
from stressform.geometry.mesh_io import read_mesh
from stressform.param.extract import integer_isoline_cells
from stressform.param.layout import (
    SLIVER_EDGE_OVER_H,
    WELD_RTOL,
    Layout,
    layout_from_cells,
    quad_layout,
    weld_layout,
)
from stressform.param.seamless import parametric_areas, seamless_parametrization

#: Acceptance thresholds of the issue.
MAX_ALIGNMENT_DEG = 10.0
EDGE_RANGE = (0.8, 1.2)
MIN_QUAD_FRACTION = 0.8
MAX_AREA_ERROR = 1e-9


def _tube(radius: float, length: float, n_around: int, n_along: int):
    """Open cylinder around the z axis (two boundary loops), outward normals."""
    i, j = np.meshgrid(np.arange(n_around), np.arange(n_along + 1), indexing="ij")
    a = 2 * np.pi * i / n_around
    V = np.column_stack([(radius * np.cos(a)).ravel(), (radius * np.sin(a)).ravel(),
                         (length * j / n_along).ravel()])
    vid = lambda p, q: (p % n_around) * (n_along + 1) + q
    i, j = np.meshgrid(np.arange(n_around), np.arange(n_along), indexing="ij")
    i, j = i.ravel(), j.ravel()
    F = np.concatenate([np.column_stack([vid(i, j), vid(i + 1, j), vid(i + 1, j + 1)]),
                        np.column_stack([vid(i, j), vid(i + 1, j + 1), vid(i, j + 1)])])
    return V, F.astype(np.int64)


def _field(V, F):
    """The test field: boundary-aligned constraints completed smoothly (eigenvector if closed)."""
    d0, fixed = boundary_aligned_constraints(V, F)
    return complete_cross_field(V, F, d0, fixed)


def _check(layout, d, V, F, H):
    st = layout.stats(d, V, F, H)
    assert set(st) == {"cells", "quad_fraction", "mean_alignment_deg", "median_edge_over_H",
                       "t_junctions", "area_error"}
    return st


def _assert_acceptance(st, min_cells=100, max_cells=5000):
    assert min_cells <= st["cells"] <= max_cells, st
    assert st["t_junctions"] == 0, st
    assert st["area_error"] <= MAX_AREA_ERROR, st
    assert st["quad_fraction"] >= MIN_QUAD_FRACTION, st
    assert st["mean_alignment_deg"] <= MAX_ALIGNMENT_DEG, st
    assert EDGE_RANGE[0] <= st["median_edge_over_H"] <= EDGE_RANGE[1], st


# ----------------------------------------------------------------------------------------------
# exact cases
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("nx,ny", [(40, 25), (37, 23)])
def test_square_constant_field_gives_the_regular_grid(nx, ny):
    """400 x 250 plate, field along x, H = 25 divides both sides: exactly 16 x 10 square cells of
    area 625, whatever the triangulation (grid lines through vertices for 40 x 25, through the
    middle of triangles for 37 x 23)."""
    V, F = primitives.rectangle_mesh(400.0, 250.0, nx, ny)
    d = np.tile([1.0, 0.0, 0.0], (len(F), 1))
    L = quad_layout(V, F, d, 25.0)
    assert L.n_cells == 160
    assert np.all(L.cell_sizes() == 4)
    np.testing.assert_allclose(L.cell_area, 625.0, rtol=1e-10)
    assert len(L.vertices) == 17 * 11
    assert len(L.edges) == 16 * 11 + 10 * 17
    st = _check(L, d, V, F, 25.0)
    assert st["t_junctions"] == 0 and st["mean_alignment_deg"] < 1e-6
    np.testing.assert_allclose(st["median_edge_over_H"], 1.0, rtol=1e-10)
    # corners on the integer grid of the plate: multiples of 25
    np.testing.assert_allclose(L.vertices[:, :2] / 25.0, np.rint(L.vertices[:, :2] / 25.0), atol=1e-9)
    assert L.folds == 0 and len(L.singular_vertices) == 0


def test_cylinder_seam_closes_the_grid():
    """Tube of circumference 20 H and length 8 H, field along the axis: the seam closes with an
    integer translation, giving exactly 20 x 8 quads of area H^2 (to the polygonal circumference)."""
    H = 5.0
    n_around = 60
    # circumference of the inscribed polygon = 20 H
    radius = 20 * H / (2 * n_around * np.sin(np.pi / n_around))
    V, F = _tube(radius, 8 * H, n_around, 24)
    d = np.tile([0.0, 0.0, 1.0], (len(F), 1))
    L = quad_layout(V, F, d, H)
    st = _check(L, d, V, F, H)
    assert L.n_cells == 160 and np.all(L.cell_sizes() == 4), (L.n_cells, np.bincount(L.cell_sizes()))
    np.testing.assert_allclose(L.cell_area, H * H, rtol=1e-9)
    assert st["t_junctions"] == 0 and st["area_error"] < 1e-12


def test_rotated_constant_field_on_plate():
    """Field at 30 degrees to the sides of a plate: the layout follows the field exactly
    (alignment ~0), interior cells are H x H squares, only cells along the boundary are not
    quads, and it is conforming."""
    V, F = primitives.rectangle_mesh(400.0, 250.0, 60, 40)
    a = np.radians(30.0)
    d = np.tile([np.cos(a), np.sin(a), 0.0], (len(F), 1))
    H = 20.0
    L = quad_layout(V, F, d, H)
    st = _check(L, d, V, F, H)
    assert st["t_junctions"] == 0 and st["mean_alignment_deg"] < 1e-6
    assert st["area_error"] < 1e-12
    sizes = L.cell_sizes()
    on_boundary = np.zeros(L.n_cells, dtype=bool)
    bnd_vertex = np.zeros(len(L.vertices), dtype=bool)
    bnd_vertex[L.edges[L.edge_boundary].ravel()] = True
    cell_of = np.repeat(np.arange(L.n_cells), sizes)
    np.logical_or.at(on_boundary, cell_of, bnd_vertex[L.cell_vertices])
    assert np.all(sizes[~on_boundary] == 4)
    np.testing.assert_allclose(L.cell_area[~on_boundary], H * H, rtol=1e-9)
    assert (~on_boundary).sum() > 150


def test_seamless_map_is_seamless_and_singularities_on_grid_points():
    """Bowl with a boundary-aligned field: four +1 singularities (Poincaré–Hopf for a disc with
    boundary-aligned field), each on an integer point; across every edge the two faces' values
    differ by a quarter-turn rotation and an integer translation."""
    V, F = primitives.bowl_mesh(radius=50.0, spacing=3.0)
    d = _field(V, F)
    idx = cross_field_singularities(V, F, d)
    assert idx.sum() == 4
    seam = seamless_parametrization(V, F, d, 8.0)
    assert seam.folds == 0
    assert seam.rounding_error < 1e-9
    assert seam.singular_index.sum() == 4
    for v in seam.singular_vertices:
        corners = seam.uv[F == v]
        np.testing.assert_allclose(corners, np.rint(corners), atol=1e-9)
    cells = integer_isoline_cells(V, F, seam.uv)
    assert cells.errors["non_seamless_edges"] == 0
    assert cells.errors["max_seam_mismatch"] < 1e-9
    assert np.all(parametric_areas(seam.uv) > 0)


def test_subpolygon_areas_add_up_per_face():
    V, F = primitives.bowl_mesh(radius=50.0, spacing=3.0)
    d = _field(V, F)
    seam = seamless_parametrization(V, F, d, 6.0)
    cells = integer_isoline_cells(V, F, seam.uv)
    per_face = np.bincount(cells.subpoly_face, weights=cells.subpoly_area, minlength=len(F))
    np.testing.assert_allclose(per_face, topology.face_areas(V, F), rtol=1e-12)
    L = layout_from_cells(cells, seam)
    np.testing.assert_allclose(L.cell_area.sum(), topology.face_areas(V, F).sum(), rtol=1e-12)


def test_t_junction_count_detects_a_broken_layout():
    """The conformity check is independent of the construction: removing a corner from one
    cell of a valid layout is caught."""
    V, F = primitives.rectangle_mesh(400.0, 250.0, 40, 25)
    d = np.tile([1.0, 0.0, 0.0], (len(F), 1))
    L = quad_layout(V, F, d, 50.0)
    assert L.stats(d, V, F, 50.0)["t_junctions"] == 0
    # split one interior edge of one cell by inserting a new vertex (a T-junction)
    c = 12
    a, b = L.cell_vertices[L.cell_offsets[c]], L.cell_vertices[L.cell_offsets[c] + 1]
    L.vertices = np.vstack([L.vertices, 0.5 * (L.vertices[a] + L.vertices[b])])
    new = len(L.vertices) - 1
    L.cell_vertices = np.insert(L.cell_vertices, L.cell_offsets[c] + 1, new)
    L.cell_offsets[c + 1:] += 1
    assert L.stats(d, V, F, 50.0)["t_junctions"] >= 2


# ----------------------------------------------------------------------------------------------
# acceptance on the four shapes
# ----------------------------------------------------------------------------------------------

def test_acceptance_shelf():
    """Flat shelf 400 x 250, boundary-aligned field, H = 12: ~700 square cells."""
    V, F = primitives.rectangle_mesh(400.0, 250.0, 60, 40)
    d = _field(V, F)
    H = 12.0
    L = quad_layout(V, F, d, H)
    st = _check(L, d, V, F, H)
    _assert_acceptance(st)
    assert L.folds == 0


def test_acceptance_bowl():
    """Hemispherical bowl R = 50, boundary-aligned field, H = 4: ~1000 cells around 4 valence-3
    singularities."""
    V, F = primitives.bowl_mesh(radius=50.0, spacing=2.0)
    d = _field(V, F)
    H = 4.0
    L = quad_layout(V, F, d, H)
    st = _check(L, d, V, F, H)
    _assert_acceptance(st)
    assert L.folds == 0
    assert L.singular_index.sum() == 4


def _load(name, split):
    mesh = read_mesh(shared_mesh(name))
    V, F, _ = repair.repair_mesh(mesh.vertices, mesh.faces, "shell", split_non_manifold=split)
    return V, F


@pytest.fixture(scope="module")
def beetle_layout():
    """The beetle (2k triangles, 23 pieces, holes, non-manifold edges split on load), its
    boundary-aligned field, H for ~2000 cells and the layout: ``V, F, d, H, L``."""
    V, F = _load("beetle.obj", True)
    d = _field(V, F)
    H = float(np.sqrt(topology.face_areas(V, F).sum() / 2000.0))
    return V, F, d, H, quad_layout(V, F, d, H)


def test_acceptance_beetle(beetle_layout):
    """Beetle car body, H for ~2000 cells."""
    V, F, d, H, L = beetle_layout
    st = _check(L, d, V, F, H)
    _assert_acceptance(st)


def test_acceptance_bunny():
    """Stanford bunny (69k triangles, five holes in the base), H for ~1000 cells."""
    V, F = _load("stanford-bunny.obj", False)
    d = _field(V, F)
    H = float(np.sqrt(topology.face_areas(V, F).sum() / 1000.0))
    L = quad_layout(V, F, d, H)
    st = _check(L, d, V, F, H)
    _assert_acceptance(st)


# ----------------------------------------------------------------------------------------------
# welding coincident corners, collapsing slivers (weld_layout)
# ----------------------------------------------------------------------------------------------

def _cell_components(L) -> tuple[int, np.ndarray]:
    """Components of the cells joined through shared corners: count and label per cell."""
    cell = np.repeat(np.arange(L.n_cells), L.cell_sizes())
    A = sp.csr_matrix((np.ones(len(cell)), (cell, L.cell_vertices)), shape=(L.n_cells, len(L.vertices)))
    return connected_components(A @ A.T, directed=False)


def _polygon_layout(points, cells, cell_area) -> Layout:
    """A Layout of planar polygons (corner lists into ``points``), one piece per edge on face 0,
    one sub-polygon per cell on face 0; edges used by one cell are boundary edges."""
    X = np.column_stack([np.asarray(points, dtype=float), np.zeros(len(points))])
    offsets = np.concatenate([[0], np.cumsum([len(c) for c in cells])]).astype(np.int64)
    cv = np.concatenate(cells).astype(np.int64)
    nxt = np.arange(len(cv)) + 1
    nxt[offsets[1:] - 1] = offsets[:-1]
    key = np.sort(np.column_stack([cv, cv[nxt]]), axis=1)
    E, count = np.unique(key, axis=0, return_counts=True)
    nc = len(cells)
    return Layout(vertices=X, cell_offsets=offsets, cell_vertices=cv, cell_area=np.asarray(cell_area, float),
                  edges=E, edge_boundary=count == 1, edge_length=np.linalg.norm(X[E[:, 1]] - X[E[:, 0]], axis=1),
                  piece_edge=np.arange(len(E)), piece_face=np.zeros(len(E), np.int64),
                  piece_points=np.stack([X[E[:, 0]], X[E[:, 1]]], axis=1), subpoly_face=np.zeros(nc, np.int64),
                  subpoly_cell=np.arange(nc), subpoly_area=np.asarray(cell_area, float),
                  singular_vertices=np.zeros(0, np.int64), singular_index=np.zeros(0, np.int64),
                  singular_layout_vertices=np.zeros(0, np.int64), folds=0)


def test_weld_merges_copies_and_closes_slits():
    """Two unit squares with their own copies of the shared side's corners (8 vertices), and a
    slit into the first one walked out and back along two coincident copies of its mouth: the
    copies become one vertex (2 + 1 welded), the squares share a side, the slit's spike leaves
    the corner list and its two edges are dropped."""
    pts = [(0, 0), (1, 0), (1, 1), (0, 1),                  # left square, 0-3
           (1, 0), (2, 0), (2, 1), (1, 1),                  # right square, 4-7 (4 = 1, 7 = 2)
           (0.5, 1), (0.5, 0.5), (0.5, 1)]                  # slit mouth 8 = 10, tip 9
    L = _polygon_layout(pts, [[0, 1, 2, 8, 9, 10, 3], [4, 5, 6, 7]], [1.0, 1.0])
    W = weld_layout(L)
    assert W.info["welded_vertices"] == 3 and W.info["dropped_vertices"] == 1 and W.info["merged_cells"] == 0
    assert len(W.vertices) == 7                              # 8 distinct points less the slit tip
    # old ids 0..10 -> 0 1 2 3 1 4 5 2 6 (tip 9 dropped) 6
    np.testing.assert_array_equal(W.cell_offsets, [0, 5, 9])
    np.testing.assert_array_equal(W.cell_vertices, [0, 1, 2, 6, 3, 1, 4, 5, 2])
    np.testing.assert_array_equal(W.vertices[:, :2], [(0, 0), (1, 0), (1, 1), (0, 1), (2, 0), (2, 1), (0.5, 1)])
    # edges: 4 + 4 sides less the shared one, the top side of the left square in two pieces
    assert len(W.edges) == 8 and len(W.piece_edge) == 8
    keys = {tuple(sorted(e)) for e in W.edges.tolist()}
    assert (1, 2) in keys and (2, 6) in keys and (3, 6) in keys and all(9 not in k for k in keys)
    shared = [i for i, e in enumerate(W.edges.tolist()) if sorted(e) == [1, 2]]
    assert len(shared) == 1 and W.edge_boundary[shared[0]]   # two boundary copies, welded
    np.testing.assert_array_equal(W.cell_area, [1.0, 1.0])


def test_weld_collapses_a_sliver_edge_and_merges_a_sliver_cell():
    """A pentagon with a side of 1e-3 H, a triangle cell of 1e-3 H sides in the corner and a
    pentagon beside them: with the cell size the three sliver corners become the boundary
    corner (1, 0), the triangle joins the larger neighbour (area kept), both others are quads."""
    pts = [(0, 0), (1, 0), (1, 1e-3), (1, 1), (0, 1),      # 0-4
           (1.0008, 0), (2, 0), (2, 1)]                    # 5-7
    cells = [[0, 1, 2, 3, 4], [1, 5, 2], [5, 6, 7, 3, 2]]
    area = [1.0, 4e-7, 0.9992]
    L = _polygon_layout(pts, cells, area)
    assert weld_layout(L).n_cells == 3                      # without the cell size: nothing to do
    W = weld_layout(L, cell_size=1.0)
    assert W.info == {"welded_vertices": 0, "sliver_vertices": 2, "dropped_vertices": 0, "merged_cells": 1}
    assert W.n_cells == 2 and np.all(W.cell_sizes() == 4)
    np.testing.assert_array_equal(W.cell_vertices, [0, 1, 2, 3, 1, 4, 5, 2])
    np.testing.assert_array_equal(W.vertices[1, :2], (1, 0))  # the boundary corner is kept
    np.testing.assert_allclose(W.cell_area, [1.0 + 4e-7, 0.9992], rtol=1e-15)
    np.testing.assert_array_equal(W.subpoly_cell, [0, 0, 1])
    assert len(W.edges) == 7 and W.edge_boundary.sum() == 6
    assert SLIVER_EDGE_OVER_H * 1.0 > 1e-3


def test_two_touching_plates_weld_into_one_grid():
    """Two 200 x 250 plates side by side as separate meshes (the shared side's vertices twice),
    field along x, H = 25: their layouts meet on x = 200 with corners computed on each side; welded
    it is the single plate's 16 x 10 grid, one connected, conforming layout."""
    V1, F1 = primitives.rectangle_mesh(200.0, 250.0, 20, 25)
    V = np.vstack([V1, V1 + [200.0, 0.0, 0.0]])
    F = np.vstack([F1, F1 + len(V1)])
    d = np.tile([1.0, 0.0, 0.0], (len(F), 1))
    L = quad_layout(V, F, d, 25.0)
    assert L.info["welded_vertices"] == 11
    assert L.n_cells == 160 and np.all(L.cell_sizes() == 4)
    assert len(L.vertices) == 17 * 11 and len(L.edges) == 16 * 11 + 10 * 17
    assert _cell_components(L)[0] == 1
    st = L.stats(d, V, F, 25.0)
    assert st["t_junctions"] == 0 and st["area_error"] < 1e-12


def test_two_touching_plates_weld_across_round_off():
    """The same plates, field at 30 degrees, H = 20: iso-lines cross the common side between mesh
    vertices, each side computes the crossings from its own map (they differ by ~5e-14 of the
    diagonal); welded, the layout is one conforming piece with no two corners within the weld
    distance."""
    V1, F1 = primitives.rectangle_mesh(200.0, 250.0, 20, 25)
    V = np.vstack([V1, V1 + [200.0, 0.0, 0.0]])
    F = np.vstack([F1, F1 + len(V1)])
    a = np.radians(30.0)
    d = np.tile([np.cos(a), np.sin(a), 0.0], (len(F), 1))
    L = quad_layout(V, F, d, 20.0)
    assert L.info["welded_vertices"] > 5
    assert _cell_components(L)[0] == 1
    diag = float(np.linalg.norm(L.vertices.max(axis=0) - L.vertices.min(axis=0)))
    assert cKDTree(L.vertices).query(L.vertices, k=2)[0][:, 1].min() > WELD_RTOL * diag
    st = L.stats(d, V, F, 20.0)
    assert st["t_junctions"] == 0 and st["area_error"] < 1e-12


def test_beetle_layout_is_welded_and_connected(beetle_layout):
    """The beetle's split non-manifold edges give coincident mesh vertices; the layout has no two
    corners within the weld distance, and its cells are connected as the mesh is with its
    coincident vertices joined, except for pieces smaller than a cell that touch the rest
    between two of its corners."""
    V, F, _, H, L = beetle_layout
    X = L.vertices
    diag = float(np.linalg.norm(X.max(axis=0) - X.min(axis=0)))
    assert L.info["welded_vertices"] > 0
    dist, _ = cKDTree(X).query(X, k=2)
    assert dist[:, 1].min() > WELD_RTOL * diag
    assert np.all(L.cell_sizes() >= 3)
    # surface components: faces joined through vertices, coincident vertices as one
    pairs = cKDTree(V).query_pairs(WELD_RTOL * diag, output_type="ndarray")
    _, vclass = connected_components(sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                                                   shape=(len(V), len(V))), directed=False)
    Fw = vclass[F]
    m = len(F)
    A = sp.csr_matrix((np.ones(3 * m), (np.repeat(np.arange(m), 3), Fw.ravel())), shape=(m, len(V)))
    _, face_comp = connected_components(A @ A.T, directed=False)
    cell_surface = np.full(L.n_cells, -1)
    cell_surface[L.subpoly_cell] = face_comp[L.subpoly_face]
    ncomp, cell_comp = _cell_components(L)
    # every cell component lies on one surface component, and each surface component has one
    # component holding all its cells but those of a few single cells under H^2
    for s in np.unique(cell_surface):
        comps, count = np.unique(cell_comp[cell_surface == s], return_counts=True)
        main = comps[np.argmax(count)]
        rest = (cell_surface == s) & (cell_comp != main)
        assert np.all(np.bincount(cell_comp[rest])[cell_comp[rest]] == 1)
        assert np.all(L.cell_area[rest] < H * H) and rest.sum() <= 5
    assert all(len(np.unique(cell_surface[cell_comp == c])) == 1 for c in range(ncomp))
