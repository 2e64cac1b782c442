"""Printable truss solid (stressform.geometry.tubes).

Volume reference: for a cubic lattice with one radius r for members and node spheres (spacing h >
2r) the union is exactly

    V = n_nodes (4/3) pi r^3 + n_members (pi r^2 h - (4/3) pi r^3) - P c2 r^3 + T c3 r^3,

the spheres, plus each cylinder outside its two end balls (the part of a cylinder inside the ball
at its end is a half ball), minus, by inclusion-exclusion, what perpendicular members at a node
share outside the ball: a quarter of the Steinmetz bicylinder (16/3 r^3) minus a quarter ball,
``c2 = 4/3 - pi/3``, per perpendicular pair (P pairs), plus an octant of the tricylinder
(8 (2 - sqrt 2) r^3) minus an octant ball, ``c3 = 2 - sqrt 2 - pi/6``, per mutually perpendicular
triple (T triples); opposite members share only a plane. The facets keep the cylinder area and the
ball volume, so the faceted union differs from this only at the joints (a few per mille measured
at 16 segments); we assert 1%.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from stressform.errors import InputError
from stressform.geometry.tubes import shell_union, truss_members, truss_solid

trimesh = pytest.importorskip("trimesh")

#: Faceted union vs the exact union of round pieces (see the module docstring).
VOLUME_RTOL = 1e-2


def _lattice(shape, spacing=1.0):
    shape = tuple(shape)
    g = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1).reshape(-1, 3) * float(spacing)
    idx = np.arange(np.prod(shape)).reshape(shape)
    edges = np.concatenate([np.stack([idx[:-1].ravel(), idx[1:].ravel()], 1),
                            np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
                            np.stack([idx[:, :, :-1].ravel(), idx[:, :, 1:].ravel()], 1)])
    return g, edges


def _lattice_union_volume(nodes, edges, r, spacing):
    """Exact volume of the round union (module docstring) for an axis-parallel lattice."""
    axis = np.argmax(np.abs(nodes[edges[:, 1]] - nodes[edges[:, 0]]), axis=1)
    count = np.zeros((len(nodes), 3))
    np.add.at(count, (edges[:, 0], axis), 1)
    np.add.at(count, (edges[:, 1], axis), 1)
    pairs = (count[:, 0] * count[:, 1] + count[:, 0] * count[:, 2] + count[:, 1] * count[:, 2]).sum()
    triples = count.prod(axis=1).sum()
    ball = 4.0 / 3.0 * np.pi * r**3
    return (len(nodes) * ball + len(edges) * (np.pi * r**2 * spacing - ball)
            - pairs * (4.0 / 3.0 - np.pi / 3.0) * r**3 + triples * (2.0 - np.sqrt(2.0) - np.pi / 6.0) * r**3)


def _assert_closed_manifold(V, F):
    mesh = trimesh.Trimesh(V, F, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0                                   # outward orientation
    edges = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)                               # every edge in exactly two faces
    directed = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    assert len(np.unique(directed, axis=0)) == len(directed)  # each directed edge once: consistent
    return mesh


def test_lattice_union_is_closed_and_has_the_union_volume():
    nodes, edges = _lattice((3, 3, 3))
    r = 0.2
    V, F = truss_solid(nodes, edges, np.full(len(edges), r))
    mesh = _assert_closed_manifold(V, F)
    exact = _lattice_union_volume(nodes, edges, r, 1.0)
    # the overlap terms are ~10% of the volume: the check can tell a union from a sum
    assert abs(mesh.volume / exact - 1) < VOLUME_RTOL
    # the solid is a thickened graph: genus = its cycle rank, edges - nodes + 1 = 28
    assert mesh.euler_number == 2 - 2 * (len(edges) - len(nodes) + 1)


def test_large_lattice_union(caplog):
    """2,048 members and 768 spheres (8 x 8 x 12 lattice): closed, manifold, union volume.
    Time is logged, not asserted (measured 5-8 s on the shared 2-core machine)."""
    nodes, edges = _lattice((8, 8, 12), 0.01)
    assert len(edges) == 2048
    r = 0.0015
    start = time.perf_counter()
    V, F = truss_solid(nodes, edges, np.full(len(edges), r))
    elapsed = time.perf_counter() - start
    mesh = _assert_closed_manifold(V, F)
    assert abs(mesh.volume / _lattice_union_volume(nodes, edges, r, 0.01) - 1) < VOLUME_RTOL
    print(f"2048-member union: {elapsed:.2f} s, {len(F)} triangles")


def test_mixed_radii_and_explicit_node_radius():
    """Members of different radii; default node spheres take the largest incident radius, so the
    solid contains every member's round section at the joint."""
    rng = np.random.default_rng(0)
    nodes, edges = _lattice((2, 3, 2))
    nodes = nodes + 0.05 * rng.standard_normal(nodes.shape)
    radii = 0.05 + 0.1 * rng.random(len(edges))
    V, F = truss_solid(nodes, edges, radii, segments=12)
    mesh = _assert_closed_manifold(V, F)
    no_spheres = _assert_closed_manifold(*truss_solid(nodes, edges, radii, node_radius=np.zeros(len(nodes)), segments=12))
    assert mesh.volume > no_spheres.volume
    big = _assert_closed_manifold(*truss_solid(nodes, edges, radii, node_radius=np.full(len(nodes), 0.3), segments=12))
    assert big.volume > mesh.volume


def test_single_member_volume_and_extent():
    """One member of radius r, length l, no spheres: the prism keeps the circle's area."""
    nodes = np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5]])
    r = 0.04
    V, F = truss_solid(nodes, np.array([[0, 1]]), [r], node_radius=np.zeros(2))
    mesh = _assert_closed_manifold(V, F)
    np.testing.assert_allclose(mesh.volume, np.pi * r**2 * np.linalg.norm(nodes[1]), rtol=1e-9)


def test_zero_length_and_zero_radius_members_are_dropped():
    nodes, edges = _lattice((2, 2, 2))
    radii = np.full(len(edges), 0.1)
    reference = trimesh.Trimesh(*truss_solid(nodes, edges, radii), process=False).volume
    nodes2 = np.vstack([nodes, nodes[3]])                    # a duplicate of node 3
    edges2 = np.vstack([edges, [[3, 8]], [[0, 7]]])          # zero length; zero radius diagonal
    radii2 = np.r_[radii, 0.1, 0.0]
    np.testing.assert_array_equal(truss_members(nodes2, edges2, radii2), np.arange(len(edges)))
    node_radius = np.r_[np.full(8, 0.1), 0.0]
    V, F = truss_solid(nodes2, edges2, radii2, node_radius=node_radius)
    np.testing.assert_allclose(_assert_closed_manifold(V, F).volume, reference, rtol=1e-9)


def test_bad_input_is_rejected():
    nodes, edges = _lattice((2, 2, 2))
    radii = np.full(len(edges), 0.1)
    bad = nodes.copy()
    bad[2, 0] = np.inf
    with pytest.raises(InputError, match="non-finite"):
        truss_solid(bad, edges, radii)
    with pytest.raises(InputError, match="radius"):
        truss_solid(nodes, edges, np.r_[radii[:-1], np.nan])
    with pytest.raises(InputError, match="segments"):
        truss_solid(nodes, edges, radii, segments=2)
    with pytest.raises(InputError, match="outside"):
        truss_solid(nodes, edges + 1, radii)


def test_shell_union_with_a_skin():
    """A truss inside a solid skin adds nothing; a disjoint skin adds its own volume."""
    import manifold3d as m3d

    nodes, edges = _lattice((2, 2, 2))
    Vt, Ft = truss_solid(nodes, edges, np.full(len(edges), 0.1))
    truss_volume = trimesh.Trimesh(Vt, Ft, process=False).volume
    box = m3d.Manifold.cube([2.0, 2.0, 2.0], True).translate([0.5, 0.5, 0.5]).to_mesh64()
    Vb, Fb = np.asarray(box.vert_properties)[:, :3], np.asarray(box.tri_verts).astype(np.int64)
    V, F = shell_union(Vt, Ft, Vb, Fb)
    np.testing.assert_allclose(_assert_closed_manifold(V, F).volume, 8.0, rtol=1e-9)
    V, F = shell_union(Vt, Ft, Vb + [5.0, 0.0, 0.0], Fb)
    np.testing.assert_allclose(_assert_closed_manifold(V, F).volume, 8.0 + truss_volume, rtol=1e-9)
    with pytest.raises(InputError, match="skin mesh"):
        shell_union(Vt, Ft, Vb, Fb[:-1])                     # open: a missing triangle
