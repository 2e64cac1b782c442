"""Isosurface-stuffing tet meshes of capsule unions (stressform.geometry.capsule_tets).

References: the analytic volume of a capsule, ``pi r^2 L + 4/3 pi r^3``; the manifold3d union of
:func:`stressform.geometry.tubes.truss_solid` for lattices (its facets keep the volume of the
round pieces: 3.5e-5 above the analytic volume for one capsule at 32 segments, so it is a
near-exact reference, not the 0.6 % under-estimate an inscribed 32-gon would give); and
combinatorial identities (every face in one or two tets, interior faces with opposite
orientations, the Euler characteristic ``2 - 2 g`` of a frame with ``g`` independent cycles).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from stressform.errors import InputError
from stressform.fem.tet import TET_FACES
from stressform.geometry.capsule_tets import (
    _STEINER,
    MAX_GRID_CELLS,
    _orient,
    _prism,
    capsule_union_tets,
    tet_quality,
)
from stressform.geometry.intersect import is_watertight, self_intersections
from stressform.geometry.topology import (
    euler_characteristic,
    non_manifold_vertices,
    signed_volume,
    tet_signed_volumes,
)
from stressform.geometry.tubes import truss_solid

# A capsule in a generic direction (not aligned with the grid), length 10, radius 1.
CAPSULE_DIR = np.array([1.0, 0.37, 0.21]) / np.linalg.norm([1.0, 0.37, 0.21])
CAPSULE_NODES = np.array([[0.13, 0.29, -0.07], [0.13, 0.29, -0.07] + 10.0 * CAPSULE_DIR])
CAPSULE_VOLUME = np.pi * 10.0 + 4.0 / 3.0 * np.pi


def cube_frame(n, cell=10.0, braced=False):
    """Nodes and members of an ``n[0] x n[1] x n[2]`` grid of cubic cells: the cell edges, and
    with ``braced`` both diagonals of every cell face."""
    nx, ny, nz = n
    ijk = np.stack(np.meshgrid(np.arange(nx + 1), np.arange(ny + 1), np.arange(nz + 1), indexing="ij"), -1)
    nodes = ijk.reshape(-1, 3).astype(float) * cell
    idx = np.arange(len(nodes)).reshape(nx + 1, ny + 1, nz + 1)
    members = [np.column_stack([idx[:-1].ravel(), idx[1:].ravel()]),
               np.column_stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()]),
               np.column_stack([idx[:, :, :-1].ravel(), idx[:, :, 1:].ravel()])]
    if braced:
        members += [np.column_stack([idx[:-1, :-1].ravel(), idx[1:, 1:].ravel()]),
                    np.column_stack([idx[1:, :-1].ravel(), idx[:-1, 1:].ravel()]),
                    np.column_stack([idx[:-1, :, :-1].ravel(), idx[1:, :, 1:].ravel()]),
                    np.column_stack([idx[1:, :, :-1].ravel(), idx[:-1, :, 1:].ravel()]),
                    np.column_stack([idx[:, :-1, :-1].ravel(), idx[:, 1:, 1:].ravel()]),
                    np.column_stack([idx[:, 1:, :-1].ravel(), idx[:, :-1, 1:].ravel()])]
    return nodes, np.concatenate(members).astype(np.int64)


def face_census(tets):
    """Per distinct triangle of the tets: number of tets, and the sum of +-1 orientation signs."""
    f = tets[:, TET_FACES].reshape(-1, 3)
    key = np.sort(f, axis=1)
    uniq, inv, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    # sign of the permutation taking the sorted triangle to the face's corner order
    odd = ((f[:, 0] > f[:, 1]).astype(int) + (f[:, 0] > f[:, 2]) + (f[:, 1] > f[:, 2])) % 2
    signs = np.zeros(len(uniq))
    np.add.at(signs, inv, 1 - 2 * odd)
    return uniq, count, signs


def assert_valid(mesh):
    """Positive tets, faces in one or two tets (interior ones oppositely oriented), and a
    boundary equal to the faces used once."""
    assert mesh.tets.dtype == np.int64 and mesh.boundary.dtype == np.int64
    vol = tet_signed_volumes(mesh.points, mesh.tets)
    assert vol.min() > 0.0
    assert mesh.volume == pytest.approx(vol.sum(), rel=1e-12)
    assert np.unique(mesh.tets).size == len(mesh.points)              # no unused point
    uniq, count, signs = face_census(mesh.tets)
    assert count.max() <= 2
    assert np.all(signs[count == 2] == 0)                               # no fold
    assert len(mesh.boundary) == np.sum(count == 1)
    assert np.array_equal(np.unique(np.sort(mesh.boundary, axis=1), axis=0), uniq[count == 1])
    # outward boundary: the divergence theorem gives the tets' volume back
    assert signed_volume(mesh.points, mesh.boundary) == pytest.approx(mesh.volume, rel=1e-9)


def tet_components(tets, n):
    """Number of connected components of tets joined through shared vertices."""
    rows = np.repeat(np.arange(len(tets)), 4)
    graph = coo_matrix((np.ones(rows.size), (rows, tets.ravel())), shape=(len(tets), n)).tocsr()
    return connected_components(graph @ graph.T, directed=False)[0]


def test_capsule_volume_converges():
    """One capsule vs ``pi r^2 L + 4/3 pi r^3``. The boundary vertices lie on the surface, so the
    polyhedron is inscribed and its volume low by O(h^2): measured -6.6 % at h = r/1.5, -3.0 %
    at h = r/2.2 and -1.7 % at h = r/3 (30 random placements at r/3: -1.7 .. -2.3 %)."""
    errors = []
    for divisor in (1.5, 2.2, 3.0):
        mesh = capsule_union_tets(CAPSULE_NODES, [[0, 1]], [1.0], spacing=1.0 / divisor)
        errors.append(abs(mesh.volume / CAPSULE_VOLUME - 1.0))
        assert mesh.volume < CAPSULE_VOLUME
        assert mesh.spacing == pytest.approx(1.0 / divisor)
    assert errors[-1] < 0.03
    assert errors[0] > errors[1] > errors[2]
    # the smeared sample estimate is an independent check of the distance field
    assert mesh.sdf_volume_estimate == pytest.approx(CAPSULE_VOLUME, rel=0.03)


def test_capsule_conforming_closed_manifold():
    """Conformity and a closed, consistently oriented boundary of genus 0 (Euler characteristic
    2), at the default spacing ``r / 1.5`` and at ``r / 3``."""
    for spacing in (None, 1.0 / 3.0):
        mesh = capsule_union_tets(CAPSULE_NODES, [[0, 1]], [1.0], spacing=spacing)
        assert_valid(mesh)
        assert is_watertight(mesh.boundary)           # each edge in two faces, opposite directions
        assert euler_characteristic(mesh.boundary) == 2
        assert tet_components(mesh.tets, len(mesh.points)) == 1
        assert mesh.inverted == 0
    assert mesh.spacing == pytest.approx(1.0 / 3.0)


def test_capsule_quality():
    """Quality ``6 sqrt(2) V / l_rms^3`` (1 regular; the background Kuhn tets 0.657). Over 30
    random placements at h = r/1.5, r/2.2 and r/3 the minimum measured 0.090 and the 1st
    percentile at least 0.197; this placement: minimum 0.10 - 0.12, 1st percentile 0.23 - 0.24. Without
    the rule that drops flat all-on-surface tets the minimum fell to 0.005."""
    for divisor in (1.5, 3.0):
        mesh = capsule_union_tets(CAPSULE_NODES, [[0, 1]], [1.0], spacing=1.0 / divisor)
        q = tet_quality(mesh.points, mesh.tets)
        assert q.max() <= 1.0 + 1e-12
        assert q.min() > 0.05
        assert np.percentile(q, 1) > 0.15
        assert np.median(q) > 0.4


def test_capsule_with_zero_distance_nodes():
    """A grid-aligned capsule with ``r / h`` an integer puts grid nodes exactly on the surface
    (``phi = 0`` before snapping): still valid, closed, genus 0, within 5 % of the analytic
    volume at h = r/2 (measured -4.7 %)."""
    mesh = capsule_union_tets([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]], [[0, 1]], [1.0], spacing=0.5)
    assert_valid(mesh)
    assert is_watertight(mesh.boundary)
    assert euler_characteristic(mesh.boundary) == 2
    assert mesh.volume == pytest.approx(CAPSULE_VOLUME, rel=0.05)


def test_sphere_only():
    """A node sphere without members (``node_radius`` given, no edges) vs ``4/3 pi R^3``
    (measured -2.5 % at h = R/4)."""
    mesh = capsule_union_tets([[1.0, 2.0, 3.0]], np.zeros((0, 2), dtype=np.int64), np.zeros(0),
                              node_radius=[2.0], spacing=0.5)
    assert_valid(mesh)
    assert euler_characteristic(mesh.boundary) == 2
    assert mesh.volume == pytest.approx(4.0 / 3.0 * np.pi * 8.0, rel=0.03)


def test_cube_frame_volume_vs_manifold_union():
    """The 12 members and 8 node spheres of a cube frame (cell 10, r = 1) vs the manifold3d union
    of ``truss_solid(segments=32)``: -1.9 % at h = r/3 (and -7.3 % at the default r/1.5).
    One component, closed and oriented, genus 5 (12 members - 8 nodes + 1)."""
    nodes, edges = cube_frame((1, 1, 1))
    radii = np.full(len(edges), 1.0)
    V, F = truss_solid(nodes, edges, radii, segments=32)
    reference = signed_volume(V, F)
    t0 = time.perf_counter()
    mesh = capsule_union_tets(nodes, edges, radii, spacing=1.0 / 3.0)
    print(f"cube frame: {len(mesh.tets)} tets in {time.perf_counter() - t0:.2f} s, "
          f"volume {mesh.volume / reference - 1:+.4f} vs truss_solid")
    assert mesh.volume == pytest.approx(reference, rel=0.05)
    assert_valid(mesh)
    assert tet_components(mesh.tets, len(mesh.points)) == 1
    assert is_watertight(mesh.boundary)
    assert euler_characteristic(mesh.boundary) == 2 - 2 * 5


def test_braced_lattice_default_spacing():
    """A 2 x 2 x 2 lattice with both diagonals on every cell face (126 members, r = 0.62) at the
    default spacing: valid, one component, a watertight boundary without self-intersections,
    volume -4.3 % vs truss_solid (5 % bound), quality minimum 0.118 and 1st percentile 0.268
    (measured). Crossing diagonals meet mid-face, which adds one independent cycle per face."""
    nodes, edges = cube_frame((2, 2, 2), braced=True)
    radii = np.full(len(edges), 0.62)
    t0 = time.perf_counter()
    mesh = capsule_union_tets(nodes, edges, radii)
    print(f"braced lattice: {len(mesh.tets)} tets in {time.perf_counter() - t0:.2f} s")
    assert mesh.spacing == pytest.approx(0.62 / 1.5)
    assert_valid(mesh)
    assert tet_components(mesh.tets, len(mesh.points)) == 1
    assert is_watertight(mesh.boundary)
    assert len(self_intersections(mesh.points, mesh.boundary)) == 0
    faces = 3 * 2 * 2 * 3                                      # cell faces of the 2 x 2 x 2 grid
    cycles = len(edges) - len(nodes) + 1 + faces
    assert euler_characteristic(mesh.boundary) == 2 - 2 * cycles
    q = tet_quality(mesh.points, mesh.tets)
    assert q.min() > 0.05 and np.percentile(q, 1) > 0.15
    V, F = truss_solid(nodes, edges, radii, segments=32)
    assert mesh.volume == pytest.approx(signed_volume(V, F), rel=0.05)


# Two members (r = 0.62) meeting at 15 and 25 degrees: the wedge between them narrows below the
# grid near the joint. Found by a seeded search; the first pinches two vertices, the second
# leaves a tunnel beside a vertex.
ACUTE_JOINTS = [
    [[-0.773, -0.218, 0.033], [-7.745, 1.722, 6.934], [-9.333, 0.734, 5.113]],
    [[0.93, 0.416, -0.573], [-7.264, 5.817, 1.345], [-6.417, 4.004, 5.184]],
]


@pytest.mark.parametrize("nodes", ACUTE_JOINTS)
def test_acute_joint_is_a_closed_disk_topology(nodes):
    """An acute V of two members is a ball (Euler characteristic 2), although the wedge between
    them is narrower than a cell near the joint: the pinched vertices there are split and the
    tunnel capped (measured: 2 vertices split; 2 cap tets), leaving a manifold, watertight,
    self-intersection-free boundary. Over about 300 random stars of 2 - 6 members and 32
    jittered frames the same held every time, with 0 - 3 splits or caps per case."""
    mesh = capsule_union_tets(nodes, [[0, 1], [0, 2]], [0.62, 0.62])
    assert mesh.pinches + mesh.tunnel_tets > 0            # the repair paths are exercised
    assert_valid(mesh)
    assert is_watertight(mesh.boundary)
    assert len(non_manifold_vertices(mesh.boundary)) == 0
    assert euler_characteristic(mesh.boundary) == 2
    assert len(self_intersections(mesh.points, mesh.boundary)) == 0
    assert tet_quality(mesh.points, mesh.tets).min() > 0.05


@pytest.mark.parametrize("bits", [(a, b, c) for a in (0, 1) for b in (0, 1) for c in (0, 1)])
def test_prism_split(bits):
    """Every choice of the three quad diagonals: three tets, or eight around a Steiner point
    for the two cyclic choices; positive tets filling the prism's volume exactly, with each quad
    split along the requested diagonal (its two boundary triangles)."""
    pos = np.zeros((11, 3))
    v, w = np.array([0, 1, 2]), np.array([4, 5, 6])
    pos[v] = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.2, 0.9, 0.0]]
    pos[w] = pos[v] * 0.8 + [0.1, 0.05, 1.0]                  # a truncated-tet-like frustum
    pieces = np.zeros((8, 4), dtype=np.int64)
    n, steiner = _prism(v, w, np.array(bits, dtype=np.int64), pos, pieces, 0)
    assert steiner == (len(set(bits)) == 1)
    assert n == (8 if steiner else 3)
    for k in range(n):
        _orient(pieces, k, pos)
    tets = pieces[:n]
    vol = tet_signed_volumes(pos, tets)
    assert vol.min() > 0
    def area(a, b, c):
        return 0.5 * np.linalg.norm(np.cross(pos[b] - pos[a], pos[c] - pos[a]))

    A0, A1 = area(*v), area(*w)
    height = 1.0
    frustum = height / 3.0 * (A0 + A1 + np.sqrt(A0 * A1))
    assert vol.sum() == pytest.approx(frustum, rel=1e-12)
    uniq, count, signs = face_census(tets)
    assert count.max() <= 2 and np.all(signs[count == 2] == 0)
    boundary = {tuple(f) for f in uniq[count == 1]}
    assert len(boundary) == 8
    for i in range(3):
        j = (i + 1) % 3
        diagonal = (v[i], w[j]) if bits[i] == 0 else (v[j], w[i])
        quad_faces = [f for f in boundary if set(f) <= {v[i], v[j], w[i], w[j]}]
        assert len(quad_faces) == 2
        assert all(set(diagonal) <= set(f) for f in quad_faces)
    assert (_STEINER in tets) == steiner


@pytest.mark.parametrize("kwargs, match", [
    ({"radii": [-1.0]}, "radius"),
    ({"radii": [0.0]}, "radius"),
    ({"radii": [1.0, 1.0]}, "shape"),
    ({"nodes": [[0.0, 0.0], [1.0, 0.0]]}, "shape"),
    ({"nodes": [[0.0, 0.0, np.nan], [1.0, 0.0, 0.0]]}, "finite"),
    ({"edges": [[0, 2]]}, "outside"),
    ({"edges": [[0.0, 1.0]]}, "integers"),
    ({"node_radius": [1.0]}, "node_radius"),
    ({"node_radius": [1.0, -1.0]}, "node_radius"),
    ({"spacing": 0.0}, "spacing"),
    ({"spacing": np.inf}, "spacing"),
    ({"snap": 0.5}, "snap"),
    ({"spacing": 1e-3}, "MAX_GRID_CELLS"),
    ({"edges": np.zeros((0, 2), dtype=np.int64), "radii": np.zeros(0)}, "empty"),
])
def test_bad_input(kwargs, match):
    args = {"nodes": [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]], "edges": [[0, 1]], "radii": [1.0]}
    args.update(kwargs)
    with pytest.raises(InputError, match=match) as info:
        capsule_union_tets(**args)
    assert "\n" not in str(info.value)


def test_grid_limit_constant():
    """The limit is large enough for the 120 x 20 x 20 benchmark lattice at its default spacing
    (about 0.8 million cubes) with a wide margin."""
    assert MAX_GRID_CELLS >= 10_000_000
