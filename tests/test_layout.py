"""Field-aligned quad-dominant layouts (stressform.param): seamless map + integer iso-lines.

Acceptance (paper 001 §6.4 and the layout issue): on the shared beetle and bunny, a bowl and a flat
shelf, a layout of a few hundred to a few thousand cells aligned with a completed boundary-aligned
cross field has mean alignment <= 10 degrees, median edge within [0.8 H, 1.2 H], >= 80 % quads,
no T-junctions and cell areas adding up to the surface area (1e-9).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_mesh

from stressform.fields.cross import (
    boundary_aligned_constraints,
    complete_cross_field,
    cross_field_singularities,
)
from stressform.geometry import primitives, repair, topology
from stressform.geometry.mesh_io import read_mesh
from stressform.param.extract import integer_isoline_cells
from stressform.param.layout import layout_from_cells, quad_layout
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


def test_acceptance_beetle():
    """Beetle car body (2k triangles, 23 pieces, holes, non-manifold edges split on load),
    H for ~2000 cells."""
    V, F = _load("beetle.obj", True)
    d = _field(V, F)
    H = float(np.sqrt(topology.face_areas(V, F).sum() / 2000.0))
    L = quad_layout(V, F, d, H)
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
