"""Graded isosurface-stuffing meshes of capsule unions (stressform.geometry.capsule_graded).

References: the uniform grid's mesh (stressform.geometry.capsule_tets), which the graded one must
reproduce when every radius is the same (no refinement level: the same Kuhn grid, the same
stuffing); the manifold3d union of ``truss_solid`` for the volume; and the combinatorial checks of
tests/test_capsule_tets.py (faces in one or two tets, no folds, a closed oriented boundary).
"""

from __future__ import annotations

import numpy as np
import pytest

from stressform.geometry.capsule_graded import (
    _bisect,
    _coarse_tets,
    _depth_size,
    _refine,
    _tet_size,
    graded_capsule_tets,
    graded_tetrahedra_estimate,
)
from stressform.geometry.capsule_tets import capsule_union_tets, tet_quality
from stressform.geometry.intersect import is_watertight
from stressform.geometry.topology import euler_characteristic, signed_volume
from stressform.geometry.tubes import largest_member_radius, truss_solid

from test_capsule_tets import CAPSULE_NODES, assert_valid, cube_frame, face_census

# A pyramid of mixed members: 0.4 thin, 1.6 thick (the 4x span of a stress-sized truss).
PYRAMID_NODES = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0], [5, 5, 6.0]])
PYRAMID_EDGES = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [0, 4], [1, 4], [2, 4], [3, 4]])
PYRAMID_RADII = np.array([0.4, 0.4, 1.6, 0.4, 0.8, 0.4, 1.2, 0.4])


def test_equal_radii_give_the_uniform_grids_mesh():
    """One radius everywhere: no refinement, so the graded mesh is the uniform grid's (same tets,
    same volume to round-off)."""
    nodes, edges = cube_frame((2, 1, 1), cell=8.0)
    radii = np.full(len(edges), 1.0)
    graded = graded_capsule_tets(nodes, edges, radii, cells_per_radius=1.5)
    uniform = capsule_union_tets(nodes, edges, radii, spacing=1.0 / 1.5)
    assert len(graded.tets) == len(uniform.tets)
    assert graded.volume == pytest.approx(uniform.volume, rel=1e-9)
    assert graded.spacing == pytest.approx(uniform.spacing, rel=1e-12)


def test_mixed_radii_mesh_is_conforming_closed_and_graded():
    """Thin and thick members at one cell per radius: a valid conforming mesh (every face in one
    or two tets, no folds), a watertight boundary of the union's topology (a pyramid frame: 5
    independent cycles: a boundary of genus 4), quality bounded
    as the uniform grid's, within 12 % of the union's volume (inscribed: low), and fewer tets than
    the uniform grid at the thinnest member's spacing."""
    m = graded_capsule_tets(PYRAMID_NODES, PYRAMID_EDGES, PYRAMID_RADII, cells_per_radius=1.0)
    assert_valid(m)
    assert is_watertight(m.boundary)
    node_r = largest_member_radius(len(PYRAMID_NODES), PYRAMID_EDGES, PYRAMID_RADII)
    genus = len(PYRAMID_EDGES) - len(PYRAMID_NODES) + 1
    assert euler_characteristic(m.boundary) == 2 - 2 * genus
    q = tet_quality(m.points, m.tets)
    assert q.min() > 0.05 and np.percentile(q, 1) > 0.2
    exact = signed_volume(*truss_solid(PYRAMID_NODES, PYRAMID_EDGES, PYRAMID_RADII, node_r, segments=64))
    assert 0.88 * exact < m.volume < exact
    uniform = capsule_union_tets(PYRAMID_NODES, PYRAMID_EDGES, PYRAMID_RADII, spacing=0.4)
    assert len(m.tets) < 0.5 * len(uniform.tets)
    # the thick member's tets are larger than the thin ones': mean edge near each member's axis
    cen = m.points[m.tets].mean(axis=1)
    edge = np.linalg.norm(m.points[m.tets[:, 1]] - m.points[m.tets[:, 0]], axis=1)

    def near(e):
        a, b = PYRAMID_NODES[PYRAMID_EDGES[e]]
        t = np.clip((cen - a) @ (b - a) / ((b - a) @ (b - a)), 0.25, 0.75)
        return np.linalg.norm(cen - (a + t[:, None] * (b - a)), axis=1) < 0.5 * PYRAMID_RADII[e]

    assert edge[near(2)].mean() > 2.5 * edge[near(0)].mean()
    # the estimate used to skip checks is within a factor 2 either way
    lengths = np.linalg.norm(PYRAMID_NODES[PYRAMID_EDGES[:, 1]] - PYRAMID_NODES[PYRAMID_EDGES[:, 0]], axis=1)
    assert 0.5 < graded_tetrahedra_estimate(lengths, PYRAMID_RADII, 1.0) / len(m.tets) < 2.0


def test_volume_converges_with_cells_per_radius():
    """The inscribed volume deficit falls as O(h^2): at 2 cells per radius under a third of the
    deficit at 1 (one capsule: no grading, against its analytic volume)."""
    r = np.array([1.0])
    exact = np.pi * 10.0 + 4.0 / 3.0 * np.pi
    d1 = exact - graded_capsule_tets(CAPSULE_NODES, np.array([[0, 1]]), r, cells_per_radius=1.0).volume
    d2 = exact - graded_capsule_tets(CAPSULE_NODES, np.array([[0, 1]]), r, cells_per_radius=2.0).volume
    assert 0 < d2 < d1 / 3


def test_bisection_keeps_the_mesh_conforming():
    """Maubach bisection from a Kuhn grid: refining the tets near one corner repeatedly, with the
    closure, leaves a conforming mesh (every face in one or two tets, none hanging) that fills the
    same box, with sizes halved every three levels."""
    side = 8
    T = _coarse_tets(np.zeros(3, dtype=np.int64), np.array([16, 16, 8]), side, lambda c: np.ones(len(c), bool))
    tag = np.full(len(T), 3, dtype=np.int64)
    depth = np.zeros(len(T), dtype=np.int64)
    for _ in range(9):
        want = np.linalg.norm(T.mean(axis=1), axis=1) < 10.0
        T, tag, split = _refine(T, tag, want)
        assert split.any()
        depth = np.concatenate([depth[~split], depth[split] + 1, depth[split] + 1])
    # every tet of one depth has the size of its Kuhn class (the mesher reads sizes off depths)
    np.testing.assert_allclose(_tet_size(T), _depth_size(side, depth), rtol=1e-12)
    flat = T.reshape(-1, 3)
    _, inv = np.unique(flat, axis=0, return_inverse=True)
    ids = inv.reshape(-1, 4)
    _, count, _ = face_census(ids)
    assert count.max() <= 2
    vol = np.abs(np.einsum("ij,ij->i", np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), T[:, 3] - T[:, 0])) / 6
    assert vol.sum() == pytest.approx(24 * 24 * 16)
    # sizes (longest edge / sqrt 3) of the Kuhn classes: 1, sqrt(2/3), 1/sqrt(3) of the cube side
    assert set(np.round(_tet_size(T), 6)) <= {8.0, round(8 * np.sqrt(2 / 3), 6), round(8 / np.sqrt(3), 6),
                                              4.0, round(4 * np.sqrt(2 / 3), 6), round(4 / np.sqrt(3), 6),
                                              2.0, round(2 * np.sqrt(2 / 3), 6), round(2 / np.sqrt(3), 6), 1.0}
    # one bisection halves a tet's volume
    half = _bisect(T[:1], tag[:1], np.array([True]))[0]
    v = np.abs(np.einsum("ij,ij->i", np.cross(half[:, 1] - half[:, 0], half[:, 2] - half[:, 0]),
                         half[:, 3] - half[:, 0])) / 6
    np.testing.assert_allclose(v, vol[0] / 2)
