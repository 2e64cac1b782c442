"""Triangular sub-cells of the cell layout (paper 001 Fig. 18): shorter / longer diagonal."""

from __future__ import annotations

import numpy as np
import pytest

from stressform.errors import InputError
from stressform.methods.reinforce.cell_mesh import triangulate_cells


def _area(V, T):
    return 0.5 * np.linalg.norm(np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]]), axis=1)


def test_quad_takes_the_short_or_long_diagonal():
    """A 2 x 1 rhombus-like quad: diagonals of length |(0,0)-(3,1)| and |(1,1)-(2,0)|; "short"
    cuts along the short one, "long" along the long one; areas add up exactly (planar)."""
    V = np.array([[0, 0, 0], [2, 0, 0], [3, 1, 0], [1, 1, 0]], float)
    off, c = np.array([0, 4]), np.array([0, 1, 2, 3])
    for mode, pair in (("short", {1, 3}), ("long", {0, 2})):
        cm = triangulate_cells(V, off, c, mode)
        assert len(cm.triangles) == 2 and set(cm.cell) == {0}
        diag_sides = set()
        for t, d in zip(cm.triangles, cm.diagonal):
            for j in range(3):
                if d[j]:
                    diag_sides.add(frozenset((t[j], t[(j + 1) % 3])))
        assert diag_sides == {frozenset(pair)}
        assert _area(V, cm.triangles).sum() == pytest.approx(2.0, rel=1e-12)
        # orientation kept: normals along +z like the corner list
        n = np.cross(V[cm.triangles[:, 1]] - V[cm.triangles[:, 0]], V[cm.triangles[:, 2]] - V[cm.triangles[:, 0]])
        assert np.all(n[:, 2] > 0)


def test_mixed_polygons_counts_and_areas():
    """Regular n-gons (n = 3..8) in one layout: n - 2 triangles each, n - 3 diagonals (each seen
    from both of its triangles: 2 (n - 3) diagonal sides), the layout's n sides kept as edges,
    areas exact to 1e-12."""
    verts, off, corners = [], [0], []
    for n in range(3, 9):
        a = 2 * np.pi * np.arange(n) / n
        base = sum(len(v) for v in verts)
        verts.append(np.column_stack([np.cos(a) + 3 * n, np.sin(a), np.zeros(n)]))
        corners.extend(base + np.arange(n))
        off.append(off[-1] + n)
    V = np.vstack(verts)
    cm = triangulate_cells(V, np.array(off), np.array(corners))
    for cell, n in enumerate(range(3, 9)):
        sel = cm.cell == cell
        assert sel.sum() == n - 2
        assert cm.diagonal[sel].sum() == 2 * (n - 3)
        assert (~cm.diagonal[sel]).sum() == n
        assert _area(V, cm.triangles[sel]).sum() == pytest.approx(0.5 * n * np.sin(2 * np.pi / n), rel=1e-12)


def test_layout_of_the_bowl_triangulates():
    """The bowl example's layout: every quad becomes two triangles with one diagonal, and the
    diagonal chosen is never the longer one."""
    from stressform.examples import EXAMPLES_DIR
    from stressform.methods.reinforce.field_layout import field_and_layout
    from stressform.problem import load_problem

    L = field_and_layout(load_problem(EXAMPLES_DIR / "bowl.toml")).layout
    cm = triangulate_cells(L.vertices, L.cell_offsets, L.cell_vertices)
    sizes = np.diff(L.cell_offsets)
    assert len(cm.triangles) == int(np.sum(sizes - 2))
    quads = np.flatnonzero(sizes == 4)
    q = L.cell_vertices[L.cell_offsets[quads][:, None] + np.arange(4)]
    d02 = np.linalg.norm(L.vertices[q[:, 0]] - L.vertices[q[:, 2]], axis=1)
    d13 = np.linalg.norm(L.vertices[q[:, 1]] - L.vertices[q[:, 3]], axis=1)
    order = np.argsort(cm.cell, kind="stable")
    tri_of = order[np.searchsorted(cm.cell[order], quads)]
    t, dg = cm.triangles[tri_of], cm.diagonal[tri_of]
    length = np.linalg.norm(L.vertices[t] - L.vertices[np.roll(t, -1, axis=1)], axis=2)
    chosen = length[dg]                                   # the one diagonal side of that triangle
    assert len(chosen) == len(quads)
    assert np.all(chosen <= np.minimum(d02, d13) * (1 + 1e-12))


def test_bad_input():
    with pytest.raises(InputError, match="diagonal"):
        triangulate_cells(np.zeros((3, 3)), np.array([0, 3]), np.arange(3), "middle")
    with pytest.raises(InputError, match="corners"):
        triangulate_cells(np.zeros((3, 3)), np.array([0, 2]), np.arange(2))


def test_non_convex_cell_is_cut_at_convex_corners_only():
    """An L-shaped hexagon whose shortest corner-cutting diagonal runs outside it (at the reflex
    corner): the triangles keep the cell's orientation and cover exactly its area (shoelace)."""
    import numpy as np

    from stressform.methods.reinforce.cell_mesh import triangulate_cells

    P = np.array([[0, 0, 0], [2, 0, 0], [2, 0.6, 0], [0.6, 0.6, 0], [0.6, 2, 0], [0, 2, 0]], float)
    for diagonal in ("short", "long"):
        cm = triangulate_cells(P, np.array([0, 6]), np.arange(6), diagonal)
        a, b, c = (P[cm.triangles[:, k]] for k in range(3))
        signed = 0.5 * np.cross(b - a, c - a)[:, 2]
        assert np.all(signed > 0)
        area = 0.5 * np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1])
        assert signed.sum() == pytest.approx(area, rel=1e-12)


def test_a_nearly_flat_corner_does_not_make_a_sliver():
    """Quad A (0,0), B (1,0.02), C (2,0), D (1,5): B lies almost on AC. The shorter diagonal AC
    (2 < 4.98) would cut off the sliver ABC (angles 1.1, 1.1, 177.7 degrees); BD gives two
    triangles with angles of at least 11.3 degrees, the better of the two cuts, so it is taken."""
    from stressform.geometry.topology import triangle_min_angles
    from stressform.methods.reinforce.cell_mesh import MIN_ANGLE_DEG

    def _min_angle_deg(A, B, C):
        return np.degrees(triangle_min_angles(A, B, C))

    V = np.array([[0, 0, 0], [1, 0.02, 0], [2, 0, 0], [1, 5, 0]], dtype=float)
    cm = triangulate_cells(V, np.array([0, 4]), np.array([0, 1, 2, 3]))
    T = cm.triangles
    assert len(T) == 2
    assert (T == 1).any(axis=1).all() and (T == 3).any(axis=1).all()       # both hold B and D
    assert _min_angle_deg(V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]).min() == pytest.approx(11.31, abs=0.01)
    # a 2 x 1 rectangle's triangles (26.6, 63.4, 90 degrees) are no slivers
    R = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]], dtype=float)
    cm = triangulate_cells(R, np.array([0, 4]), np.array([0, 1, 2, 3]))
    assert _min_angle_deg(*(R[cm.triangles[:, c]] for c in range(3))).min() >= MIN_ANGLE_DEG
