"""Tests of stressform.geometry.{topology, repair, mesh_io}.

Analytic references are given in each test's docstring; the real meshes are the public test
models of /work/shared/meshes (README there), read in place and skipped where that folder is
absent.
"""

from __future__ import annotations

import time
from pathlib import Path

import meshio
import numpy as np
import pytest
import trimesh

from stressform.errors import InputError
from stressform.geometry import intersect, repair, topology
from stressform.geometry.mesh_io import Mesh, read_mesh, write_mesh
from stressform.geometry.primitives import rectangle_mesh

MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def shared_mesh(name: str) -> Mesh:
    path = MESHES / name
    if not path.is_file():
        pytest.skip(f"test mesh {path} not available (the shared/meshes folder is absent)")
    return read_mesh(path)


# ----------------------------------------------------------------------------------------------
# Analytic shapes
# ----------------------------------------------------------------------------------------------

def unit_cube() -> tuple[np.ndarray, np.ndarray]:
    """[0, 1]^3 as 12 triangles with outward normals."""
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                  [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=float)
    quads = np.array([(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4),
                      (2, 3, 7, 6), (0, 4, 7, 3), (1, 2, 6, 5)])
    return V, np.vstack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]).astype(np.int64)


def annulus(n_radial: int = 3, n_around: int = 24, r0: float = 1.0, r1: float = 2.0):
    """Flat ring r0 <= r <= r1 in z = 0, triangulated, normals +z."""
    r = np.linspace(r0, r1, n_radial + 1)
    t = 2 * np.pi * np.arange(n_around) / n_around
    R, T = np.meshgrid(r, t, indexing="ij")
    V = np.column_stack([(R * np.cos(T)).ravel(), (R * np.sin(T)).ravel(), np.zeros(R.size)])
    i, j = np.meshgrid(np.arange(n_radial), np.arange(n_around), indexing="ij")
    i, j = i.ravel(), j.ravel()
    a = i * n_around + j
    b = (i + 1) * n_around + j
    c = (i + 1) * n_around + (j + 1) % n_around
    d = i * n_around + (j + 1) % n_around
    return V, np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])


def mobius_strip(n: int = 20):
    """Moebius strip of 2n triangles: one-sided, one boundary loop."""
    u = 2 * np.pi * np.arange(n) / n
    rows = [np.column_stack([(1 + v / 2 * np.cos(u / 2)) * np.cos(u),
                             (1 + v / 2 * np.cos(u / 2)) * np.sin(u), v / 2 * np.sin(u / 2)])
            for v in (-1.0, 1.0)]
    V = np.vstack(rows)                                  # bottom 0..n-1, top n..2n-1
    F = []
    for i in range(n):
        b0, t0 = i, n + i
        b1, t1 = (i + 1, n + i + 1) if i < n - 1 else (n, 0)   # the half twist
        F += [(b0, b1, t1), (b0, t1, t0)]
    return V, np.array(F, dtype=np.int64)


def three_sheets():
    """Three triangles on the edge (0,0,0)-(1,0,0), apexes 120 degrees apart about the x axis."""
    ang = np.deg2rad([90.0, 210.0, 330.0])
    apex = np.column_stack([np.full(3, 0.5), np.cos(ang), np.sin(ang)])
    V = np.vstack([[0, 0, 0], [1, 0, 0], apex])
    F = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]], dtype=np.int64)
    return V, F


def directed_edges_unique(F: np.ndarray) -> bool:
    """Consistent orientation: no directed edge is used twice (each interior edge once each way)."""
    he = topology.half_edges(F)
    return len(np.unique(he, axis=0)) == len(he)


# ----------------------------------------------------------------------------------------------
# topology: normals, areas, edges
# ----------------------------------------------------------------------------------------------

def test_cube_areas_normals_volume():
    """Unit cube: total area 6, volume 1, unit outward face normals (centroid - centre direction)."""
    V, F = unit_cube()
    assert topology.face_areas(V, F).sum() == pytest.approx(6.0)
    assert topology.face_areas(V, F) == pytest.approx(np.full(12, 0.5))
    N = topology.face_normals(V, F)
    outward = V[F].mean(axis=1) - 0.5
    assert np.allclose(np.linalg.norm(N, axis=1), 1.0)
    # each normal is the axis of the largest centroid offset, pointing away from the centre
    axis = np.argmax(np.abs(outward), axis=1)
    expected = np.zeros_like(N)
    expected[np.arange(12), axis] = np.sign(outward[np.arange(12), axis])
    assert np.allclose(N, expected)
    assert topology.signed_volume(V, F) == pytest.approx(1.0)
    assert topology.signed_volume(V, F[:, [0, 2, 1]]) == pytest.approx(-1.0)
    # vertex normals point out of the cube's corners
    VN = topology.vertex_normals(V, F)
    assert np.allclose(np.linalg.norm(VN, axis=1), 1.0)
    assert np.all(np.einsum("ij,ij->i", VN, V - 0.5) > 0.5)


def test_flat_grid_normals_area_boundary():
    """Rectangle 2 x 3 in z = 0: area 6, all normals +z, one counter-clockwise boundary loop of
    2 (nx + ny) vertices, Euler characteristic 1 (a disc)."""
    V, F = rectangle_mesh(2.0, 3.0, 4, 5)
    assert topology.face_areas(V, F).sum() == pytest.approx(6.0)
    assert np.allclose(topology.face_normals(V, F), [0, 0, 1])
    assert np.allclose(topology.vertex_normals(V, F), [0, 0, 1])
    loops = topology.boundary_loops(F)
    assert len(loops) == 1 and len(loops[0]) == 2 * (4 + 5)
    x, y = V[loops[0], 0], V[loops[0], 1]
    shoelace = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert shoelace == pytest.approx(6.0)                 # counter-clockwise, encloses the area
    assert topology.euler_characteristic(F) == 1


def test_zero_area_face_has_zero_normal_and_vertex_normal_of_isolated_vertex():
    """A collinear triangle has no normal (0); a vertex in no face has normal 0."""
    V = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0], [5, 5, 5]], dtype=float)
    F = np.array([[0, 1, 2], [0, 1, 3]])
    N = topology.face_normals(V, F)
    assert np.all(N[0] == 0) and np.allclose(N[1], [0, 0, 1])
    assert topology.face_areas(V, F)[0] == 0.0
    assert np.all(topology.vertex_normals(V, F)[4] == 0)


def test_edges_convention_and_counts_on_cube():
    """Cube: 18 edges (12 sides + 6 diagonals), each on 2 faces; face_edge[f, k] is the side
    F[f, k] -> F[f, k+1]; Euler characteristic 8 - 18 + 12 = 2."""
    V, F = unit_cube()
    E, FE = topology.edges(F)
    assert E.shape == (18, 2) and np.all(E[:, 0] < E[:, 1])
    assert np.array_equal(E, np.unique(E, axis=0))        # sorted, unique
    for k in range(3):
        assert np.array_equal(E[FE[:, k]], np.sort(F[:, [k, (k + 1) % 3]], axis=1))
    assert np.all(topology.edge_face_counts(F) == 2)
    assert topology.boundary_edges(F).shape == (0, 2)
    assert topology.non_manifold_edges(F).shape == (0, 2)
    assert topology.face_adjacency(F).shape == (18, 2)
    assert topology.euler_characteristic(F) == 2
    A = topology.vertex_face_adjacency(F, len(V))
    assert A.shape == (8, 12) and np.all(np.asarray(A.sum(axis=0)).ravel() == 3)


def test_connected_components_of_two_cubes():
    """Two disjoint cubes: two components, numbered by first face, for every connectivity."""
    V, F = unit_cube()
    F2 = np.vstack([F, F + 8])
    for connectivity in ("edge", "manifold", "vertex"):
        labels = topology.connected_components_faces(F2, connectivity)
        assert np.array_equal(labels, np.repeat([0, 1], 12))


def test_annulus_has_two_boundary_loops():
    """A ring is a disc with a hole: 2 boundary loops of n_around vertices, chi = 0; with the
    surface on the left, the outer loop runs counter-clockwise and the inner one clockwise."""
    V, F = annulus(3, 24)
    loops = topology.boundary_loops(F)
    assert sorted(len(lp) for lp in loops) == [24, 24]
    assert topology.euler_characteristic(F) == 0
    for lp in loops:
        x, y = V[lp, 0], V[lp, 1]
        area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
        radius = np.linalg.norm(V[lp, :2], axis=1).mean()
        assert (area > 0) == (radius > 1.5)
        # consecutive loop vertices are boundary edges
        bnd = {tuple(e) for e in topology.boundary_edges(F)}
        assert all((a, b) in bnd for a, b in zip(lp, np.roll(lp, -1)))


def test_bunny_holes_match_trimesh():
    """Stanford bunny: open at its base; the loops we find agree in number and sizes with
    trimesh's boundary edges grouped by connectivity, and chi = 2 - 2g - b with g = 0."""
    mesh = shared_mesh("stanford-bunny.obj")
    F = mesh.faces
    loops = topology.boundary_loops(F)
    tm = trimesh.Trimesh(mesh.vertices, F, process=False)
    bnd = tm.edges_sorted[trimesh.grouping.group_rows(tm.edges_sorted, require_count=1)]
    groups = trimesh.graph.connected_components(bnd, engine="scipy")
    assert len(loops) == len(groups) == 5
    assert sorted(len(lp) for lp in loops) == sorted(len(g) for g in groups)
    assert topology.euler_characteristic(F) == 2 - 2 * 0 - len(loops)


@pytest.mark.parametrize("name, genus", [("cow.obj", 0), ("fandisk.obj", 0), ("rocker-arm.obj", 1)])
def test_closed_meshes_have_no_holes_and_euler_2_minus_2g(name, genus):
    """Closed models: no boundary loops, no non-manifold edges, V - E + F = 2 - 2g. The cow touches
    itself at one vertex (a pinch: two fans of faces), which lowers its chi to 1 until that
    vertex is split."""
    mesh = shared_mesh(name)
    F = mesh.faces
    assert topology.boundary_loops(F) == []
    assert len(topology.non_manifold_edges(F)) == 0
    assert trimesh.Trimesh(mesh.vertices, F, process=False).is_watertight
    pinches = topology.non_manifold_vertices(F, len(mesh.vertices))
    assert len(pinches) == (1 if name == "cow.obj" else 0)
    V2, F2 = repair.split_non_manifold_vertices(mesh.vertices, F)
    assert len(topology.non_manifold_vertices(F2)) == 0
    assert len(V2) == len(mesh.vertices) + len(pinches)
    assert topology.euler_characteristic(F2) == 2 - 2 * genus


# ----------------------------------------------------------------------------------------------
# repair: merge, degenerate, duplicate
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("scale", [1.0, 1e8, 1e-8])
def test_merge_cube_soup(scale):
    """A soup of the cube's 12 triangles (36 vertices) merges back to 8 vertices with the same
    geometry, at any scale (the tolerance is relative to the bounding box)."""
    V, F = unit_cube()
    V = V * scale
    soup_V = V[F].reshape(-1, 3)
    soup_F = np.arange(36).reshape(12, 3)
    V2, F2, old_to_new = repair.merge_duplicate_vertices(soup_V, soup_F)
    assert len(V2) == 8
    assert np.array_equal(V2[F2], V[F])
    assert np.array_equal(old_to_new[soup_F], F2)


def test_merge_tolerance_relative_to_bbox():
    """Jitter far below MERGE_RTOL of the diagonal merges, jitter far above it does not; tol=0
    merges exact duplicates only."""
    V, F = unit_cube()
    soup = V[F].reshape(-1, 3)
    faces = np.arange(36).reshape(12, 3)
    rng = np.random.default_rng(1)
    tiny = soup + rng.uniform(-1, 1, soup.shape) * 1e-12
    assert len(repair.merge_duplicate_vertices(tiny, faces)[0]) == 8
    big = soup + rng.uniform(-1, 1, soup.shape) * 1e-6
    assert len(repair.merge_duplicate_vertices(big, faces)[0]) == 36
    assert len(repair.merge_duplicate_vertices(big, faces, tol=1e-4)[0]) == 8
    assert len(repair.merge_duplicate_vertices(tiny, faces, tol=0.0)[0]) == 36
    assert len(repair.merge_duplicate_vertices(soup, faces, tol=0.0)[0]) == 8


def test_merge_teapot_soup_matches_readme_count():
    """The teapot file repeats vertices along its patch seams: merging it, or a full triangle soup
    built from it, gives the 3,241 vertices of the meshes README."""
    mesh = shared_mesh("teapot.obj")
    V2, F2, _ = repair.merge_duplicate_vertices(mesh.vertices, mesh.faces)
    soup_V = mesh.vertices[mesh.faces].reshape(-1, 3)
    soup_F = np.arange(len(soup_V)).reshape(-1, 3)
    V3, F3, _ = repair.merge_duplicate_vertices(soup_V, soup_F)
    assert len(np.unique(F2)) == len(V3) == 3241
    assert np.array_equal(V3[F3], V2[F2])


def test_degenerate_and_duplicate_faces_removed_and_counted():
    """Cube plus a repeated-vertex face, a collinear face (on an extra mid-edge vertex), a
    permuted copy and a reversed copy of face 0: repair drops 2 + 2 faces and the unused vertex."""
    V, F = unit_cube()
    V = np.vstack([V, [0.5, 0, 0]])                          # vertex 8: midpoint of edge 0-1
    extra = np.array([[0, 0, 1], [0, 8, 1], F[0, [1, 2, 0]], F[0, [0, 2, 1]]])
    F_bad = np.vstack([F, extra])
    F2, kept = repair.remove_degenerate_faces(V, F_bad)
    assert np.array_equal(np.flatnonzero(~kept), [12, 13])
    F3, kept = repair.remove_duplicate_faces(F2)
    assert np.array_equal(np.flatnonzero(~kept), [12, 13])
    assert np.array_equal(F3, F)
    V4, F4, report = repair.repair_mesh(V, F_bad, kind="solid")
    assert (report.degenerate_faces, report.duplicate_faces) == (2, 2)
    assert report.unreferenced_vertices == 1 and len(V4) == 8
    assert np.array_equal(report.face_origin, np.arange(12))
    assert topology.signed_volume(V4, F4) == pytest.approx(1.0)
    assert "2 degenerate" in report.summary() and "2 duplicate" in report.summary()
    assert "\n" not in report.summary()


def test_area_tol_is_absolute():
    """remove_degenerate_faces(area_tol=a) drops faces of area <= a (here the 0.5 cube faces)."""
    V, F = unit_cube()
    assert len(repair.remove_degenerate_faces(V, F, area_tol=0.4)[0]) == 12
    assert len(repair.remove_degenerate_faces(V, F, area_tol=0.5)[0]) == 0


# ----------------------------------------------------------------------------------------------
# repair: orientation
# ----------------------------------------------------------------------------------------------

def test_orient_restores_cow_after_random_flips():
    """Cow (closed, outward): flip a random 30% of faces; orient_consistently flips exactly those
    back, so the result is the original with positive signed volume; an all-inward cow is turned
    outward."""
    mesh = shared_mesh("cow.obj")
    V, F = mesh.vertices, mesh.faces
    assert topology.signed_volume(V, F) > 0
    rng = np.random.default_rng(0)
    flip = rng.random(len(F)) < 0.3
    F_bad = np.where(flip[:, None], F[:, [0, 2, 1]], F)
    F2, flipped = repair.orient_consistently(F_bad, V)
    assert np.array_equal(flipped, flip)
    assert np.array_equal(F2, F)
    assert directed_edges_unique(F2) and topology.signed_volume(V, F2) > 0
    F3, flipped = repair.orient_consistently(F[:, [0, 2, 1]], V)
    assert flipped.all() and topology.signed_volume(V, F3) > 0


def test_orient_open_teapot():
    """Teapot (open, 6 holes, several pieces after merging): after random flips of 30% of faces,
    every interior edge is traversed once each way, each piece equals the original up to one
    overall flip, and (fewer-flips rule) the majority orientation of each piece is kept."""
    mesh = shared_mesh("teapot.obj")
    V, F, _ = repair.merge_duplicate_vertices(mesh.vertices, mesh.faces)
    assert len(topology.boundary_loops(F)) > 0 and directed_edges_unique(F)
    rng = np.random.default_rng(2)
    flip = rng.random(len(F)) < 0.3
    F_bad = np.where(flip[:, None], F[:, [0, 2, 1]], F)
    assert not directed_edges_unique(F_bad)
    for verts in (None, V):
        F2, flipped = repair.orient_consistently(F_bad, verts)
        assert directed_edges_unique(F2)
        comp = topology.connected_components_faces(F, "manifold")
        for c in np.unique(comp):
            same = np.all(F2[comp == c] == F[comp == c])
            reversed_ = np.all(F2[comp == c] == F[comp == c][:, [0, 2, 1]])
            assert same or reversed_
            if same:
                assert np.count_nonzero(flip[comp == c]) * 2 <= np.count_nonzero(comp == c)


def test_orient_rejects_mobius_strip():
    """A Moebius strip is one-sided: NonOrientableError, which is both ValueError and InputError,
    with its position in the message."""
    V, F = mobius_strip()
    with pytest.raises(ValueError) as info:
        repair.orient_consistently(F, V)
    assert isinstance(info.value, InputError)
    assert "non-orientable" in str(info.value) and "40 faces" in str(info.value)
    with pytest.raises(repair.NonOrientableError):
        repair.repair_mesh(V, F, kind="shell")


def test_orient_cavity_points_into_the_hole():
    """Hollow cube (outer 3^3, inner cavity 1^3), plus a separate cube given inward: the outer and
    the separate cube get positive volume, the cavity negative (its normals leave the material),
    so the total is 27 - 1 + 1."""
    V, F = unit_cube()
    VV = np.vstack([3 * V, V + 1, V + [5, 0, 0]])
    FF = np.vstack([F, F + 8, F[:, [0, 2, 1]] + 16])
    F2, _ = repair.orient_consistently(FF, VV)
    labels = topology.connected_components_faces(F2)
    volumes = [topology.signed_volume(VV, F2[labels == c]) for c in range(3)]
    assert volumes == pytest.approx([27.0, -1.0, 1.0])


# ----------------------------------------------------------------------------------------------
# repair: non-manifold edges, holes, pipeline
# ----------------------------------------------------------------------------------------------

def test_three_sheets_non_manifold_edge():
    """Three triangles on one edge: the edge (0, 1) is non-manifold; repair without splitting
    raises NonManifoldError naming its midpoint (0.5, 0, 0); with splitting none remain."""
    V, F = three_sheets()
    assert np.array_equal(topology.non_manifold_edges(F), [[0, 1]])
    assert np.array_equal(topology.non_manifold_vertices(F), [0, 1])
    with pytest.raises(repair.NonManifoldError) as info:
        repair.repair_mesh(V, F, kind="shell")
    err = info.value
    assert isinstance(err, InputError) and err.exit_code == 2
    assert err.count == 1 and err.where == pytest.approx((0.5, 0.0, 0.0))
    assert "1 non-manifold edge (first at (0.5, 0, 0))" in str(err)
    assert "repair = true" in str(err)
    with pytest.raises(repair.NonManifoldError, match=r"first at \(0\.5, 0, 0\) mm\)"):
        repair.repair_mesh(V, F, kind="shell", units="mm")       # the caller knows the unit
    V2, F2, report = repair.repair_mesh(V, F, kind="shell", split_non_manifold=True)
    assert len(topology.non_manifold_edges(F2)) == 0 and len(F2) == 3
    assert report.split_edges == 1 and "split 1 non-manifold" in report.summary()
    V3, F3 = repair.split_non_manifold_edges(V, F)
    assert len(topology.non_manifold_edges(F3)) == 0
    assert np.array_equal(V3[: len(V)], V)                  # copies are appended


def test_split_two_cubes_sharing_an_edge_gives_two_closed_cubes():
    """Two outward unit cubes touching along one edge (4 faces on it after merging): the wedge
    rule pairs each cube's two faces, giving two closed cubes (chi 2 + 2, volume 1 each)."""
    V, F = unit_cube()
    V2, F2, _ = repair.merge_duplicate_vertices(np.vstack([V, V + [1, 1, 0]]), np.vstack([F, F + 8]))
    assert len(V2) == 14 and len(topology.non_manifold_edges(F2)) == 1
    V3, F3 = repair.split_non_manifold_edges(V2, F2, pairing="wedge")
    assert len(V3) == 16 and len(topology.non_manifold_edges(F3)) == 0
    assert len(topology.boundary_edges(F3)) == 0 and topology.euler_characteristic(F3) == 4
    labels = topology.connected_components_faces(F3)
    assert np.array_equal(labels, np.repeat([0, 1], 12))
    assert [topology.signed_volume(V3, F3[labels == c]) for c in (0, 1)] == pytest.approx([1, 1])


@pytest.mark.parametrize("rib_reversed", [False, True])
def test_split_t_joint_keeps_the_plate_whole(rib_reversed):
    """A rib standing on a plate (plate = two consistently oriented triangles, rib = one across
    the shared edge): the shell ("flat") rule keeps the plate joined and frees the rib, whatever
    the rib's orientation."""
    V = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0], [0.5, 0, 1]], dtype=float)
    rib = [1, 0, 4] if rib_reversed else [0, 1, 4]
    F = np.array([[1, 0, 2], [0, 1, 3], rib])
    V2, F2 = repair.split_non_manifold_edges(V, F, pairing="flat")
    assert len(topology.non_manifold_edges(F2)) == 0
    assert np.array_equal(topology.connected_components_faces(F2), [0, 0, 1])


def test_beetle_non_manifold_split():
    """The beetle car body has 47 edges with three faces; repair of the shell splits them all."""
    mesh = shared_mesh("beetle.obj")
    assert len(topology.non_manifold_edges(mesh.faces)) == 47
    with pytest.raises(repair.NonManifoldError, match="47 non-manifold edges"):
        repair.repair_mesh(mesh.vertices, mesh.faces, kind="shell")
    V, F, report = repair.repair_mesh(mesh.vertices, mesh.faces, kind="shell",
                                      split_non_manifold=True)
    assert report.split_edges == 47 and len(topology.non_manifold_edges(F)) == 0
    assert directed_edges_unique(F)


def test_drop_loose_pieces_drops_a_tiny_piece_keeps_equal_ones():
    """A 4 x 4 square (16 area) plus a separate triangle of area 0.005 (0.03 % of the total, under
    LOOSE_PIECE_AREA_FRACTION): repair with drop_loose drops the triangle and counts it, the square's
    faces keep their origin and vertex indices; without drop_loose nothing is dropped. Two equal
    squares side by side (50 % each) are both kept."""
    Vs, Fs = rectangle_mesh(4.0, 4.0, 4, 4)
    tri_V = np.array([[10.0, 0, 0], [10.1, 0, 0], [10.0, 0.1, 0]])
    V = np.vstack([Vs, tri_V])
    F = np.vstack([Fs, len(Vs) + np.array([[0, 1, 2]])])
    V2, F2, report = repair.repair_mesh(V, F, kind="shell", drop_loose=True)
    assert report.loose_pieces == 1 and len(F2) == len(Fs) and len(V2) == len(Vs)
    assert report.loose_area_fraction == pytest.approx(0.005 / (16 + 0.005))
    assert np.array_equal(report.face_origin, np.arange(len(Fs)))
    assert np.array_equal(report.old_to_new[len(Vs):], [-1, -1, -1])
    assert np.allclose(V2[F2], V[F][report.face_origin])
    assert report.unreferenced_vertices == 0
    assert "dropped 1 loose pieces (0.031% of the area)" in report.summary()
    _, F3, report3 = repair.repair_mesh(V, F, kind="shell")
    assert report3.loose_pieces == 0 and len(F3) == len(F)

    two_V = np.vstack([Vs, Vs + [10.0, 0, 0]])
    two_F = np.vstack([Fs, Fs + len(Vs)])
    _, F4, report4 = repair.repair_mesh(two_V, two_F, kind="shell", drop_loose=True)
    assert report4.loose_pieces == 0 and len(F4) == len(two_F)


def test_drop_loose_pieces_of_a_solid_keeps_its_cavity():
    """A unit cube with a small inner cube (a cavity, 0.01^2 x 6 area: 0.01 % of the total) and a
    small cube beside it (floating debris of the same size): the solid keeps the cavity and drops
    the debris; as a shell both small pieces are debris."""
    V, F = unit_cube()
    small = 0.01 * V
    Vall = np.vstack([V, small + 0.5, small + 3.0])
    Fall = np.vstack([F, F[:, [0, 2, 1]] + 8, F + 16])
    F2, kept, n, frac = repair.drop_loose_pieces(Vall, Fall, "solid")
    assert n == 1 and np.array_equal(kept, np.r_[np.ones(24, bool), np.zeros(12, bool)])
    assert frac == pytest.approx(6e-4 / (6 + 12e-4))
    _, kept, n, _ = repair.drop_loose_pieces(Vall, Fall, "shell")
    assert n == 2 and np.count_nonzero(kept) == 12


def _plate_with_third_face(apex):
    """A 4 x 4 plate (32 triangles, z = 0) and a 33rd triangle on the interior edge of faces 0 and
    1 (a non-manifold edge of three faces), its third vertex at ``apex``."""
    V, F = rectangle_mesh(4.0, 4.0, 4, 4)
    shared = np.intersect1d(F[0], F[1])
    assert len(shared) == 2
    V = np.vstack([V, apex])
    return V, np.vstack([F, [shared[0], shared[1], len(V) - 1]])


@pytest.mark.parametrize("lift_deg", [0.0, 20.0])
def test_drop_overlapping_faces_removes_a_fold(lift_deg):
    """A flap on an interior edge of the plate, folded back over face 0 (flat on it, or lifted
    20 degrees off it: under FOLD_ANGLE_DEG), is a doubled layer: repair drops it before splitting,
    so the plate comes out whole, with no edge split: its 32 faces in order, one piece, the
    plate's own 16-edge rim as the only boundary. Without drop_overlaps the split cuts a slit."""
    V, F = rectangle_mesh(4.0, 4.0, 4, 4)
    p, q = V[np.intersect1d(F[0], F[1])]
    c0 = V[F[0]].mean(axis=0)
    foot = p + np.dot(c0 - p, q - p) / np.dot(q - p, q - p) * (q - p)
    r = np.linalg.norm(c0 - foot)
    t = np.radians(lift_deg)
    apex = foot + r * (np.cos(t) * (c0 - foot) / r + np.sin(t) * np.array([0.0, 0.0, 1.0]))
    V, F = _plate_with_third_face(apex)
    assert len(topology.non_manifold_edges(F)) == 1
    V2, F2, report = repair.repair_mesh(V, F, kind="shell", split_non_manifold=True,
                                        drop_overlaps=True, drop_loose=True)
    assert report.overlapping_faces == 1 and report.split_edges == 0
    assert np.array_equal(report.face_origin, np.arange(32)) and len(V2) == 25
    assert topology.connected_components_faces(F2).max() == 0
    assert len(topology.boundary_edges(F2)) == 16
    assert "dropped 1 overlapping faces" in report.summary()
    _, F3, report3 = repair.repair_mesh(V, F, kind="shell", split_non_manifold=True)
    assert report3.overlapping_faces == 0 and report3.split_edges == 1 and len(F3) == 33
    assert len(topology.boundary_edges(F3)) > 16                   # the slit and the flap's rim


def test_drop_overlapping_faces_keeps_a_rib():
    """A rib standing on the plate (apex 1 above the edge's midpoint: 90 degrees to both faces)
    meets the plate only along their common edge: nothing is dropped, the edge is split."""
    V, F = rectangle_mesh(4.0, 4.0, 4, 4)
    mid = V[np.intersect1d(F[0], F[1])].mean(axis=0)
    V, F = _plate_with_third_face(mid + [0.0, 0.0, 1.0])
    _, F2, report = repair.repair_mesh(V, F, kind="shell", split_non_manifold=True,
                                       drop_overlaps=True, drop_loose=True)
    assert report.overlapping_faces == 0 and len(F2) == 33
    assert report.split_edges == 1 and len(topology.non_manifold_edges(F2)) == 0


def test_beetle_repair_is_one_piece():
    """The beetle car body's file has 22 loose debris pieces (stray triangles at the headlights and
    windows, a patch under the floor) beside the body; repair with drop_loose leaves one
    edge-connected piece holding over 98 % of the area. Its window frames are doubled layers that
    intersect the roof rails: drop_overlaps removes them and rejoins the slits the split cut, so
    the body is one piece with no self-intersection and no coincident vertices."""
    mesh = shared_mesh("beetle.obj")
    _, F0, _ = repair.repair_mesh(mesh.vertices, mesh.faces, kind="shell", split_non_manifold=True)
    assert topology.connected_components_faces(F0).max() + 1 == 23
    V, F, report = repair.repair_mesh(mesh.vertices, mesh.faces, kind="shell",
                                      split_non_manifold=True, drop_loose=True)
    assert report.loose_pieces == 22 and 0 < report.loose_area_fraction < 0.02
    assert topology.connected_components_faces(F).max() + 1 == 1
    assert len(topology.non_manifold_edges(F)) == 0 and directed_edges_unique(F)
    assert np.allclose(V[F].mean(axis=1), mesh.vertices[mesh.faces][report.face_origin].mean(axis=1))
    assert len(intersect.self_intersections(V, F)) > 0       # its doubled layers (window frames)
    V, F, report = repair.repair_mesh(mesh.vertices, mesh.faces, kind="shell", split_non_manifold=True,
                                      drop_loose=True, drop_overlaps=True)
    assert 0 < report.overlap_area_fraction < 0.02 and report.split_edges < 47 and report.loose_pieces >= 22
    assert topology.connected_components_faces(F).max() + 1 == 1
    assert len(topology.non_manifold_edges(F)) == 0 and directed_edges_unique(F)
    # glued back at the split's coincident copies, no two faces overlap any more
    Vu, key = np.unique(V, axis=0, return_inverse=True)
    assert len(Vu) < len(V) and len(intersect.self_intersections(Vu, key.ravel()[F])) == 0
    assert np.allclose(V[F].mean(axis=1), mesh.vertices[mesh.faces][report.face_origin].mean(axis=1))


def test_fill_holes_closes_bunny_as_solid():
    """Bunny as a solid: without filling, OpenSolidError names its 5 holes; with filling it is
    closed (chi 2), consistently oriented and outward (positive volume), and the original faces
    are kept first, in order."""
    mesh = shared_mesh("stanford-bunny.obj")
    with pytest.raises(repair.OpenSolidError, match="5 holes"):
        repair.repair_mesh(mesh.vertices, mesh.faces, kind="solid")
    V, F, report = repair.repair_mesh(mesh.vertices, mesh.faces, kind="solid", fill=True)
    assert report.filled_holes == 5
    assert len(topology.boundary_edges(F)) == 0 and len(topology.non_manifold_edges(F)) == 0
    assert topology.euler_characteristic(F) == 2 and directed_edges_unique(F)
    assert topology.signed_volume(V, F) > 0
    n_new = np.count_nonzero(report.face_origin < 0)
    # ear clipping adds k - 2 triangles per loop of k vertices
    loops = topology.boundary_loops(mesh.faces)
    assert n_new == sum(len(lp) - 2 for lp in loops)
    assert np.array_equal(report.face_origin[:-n_new], np.arange(len(mesh.faces)))


def test_fill_holes_of_a_flat_ring():
    """A flat ring (two 16-vertex loops, radii 1 and 2) filled: each loop of k vertices gets k - 2
    triangles; the inner patch faces +z like the ring, the outer one -z (it closes the ring from
    below), the result is closed and consistent, and its area is twice that of the outer 16-gon
    (ring + inner 16-gon + outer 16-gon). Loops longer than max_loop are left open."""
    V, F = annulus(2, 16)
    F2 = repair.fill_holes(V, F)
    new = F2[len(F):]
    assert len(new) == 2 * (16 - 2)
    assert len(topology.boundary_edges(F2)) == 0 and directed_edges_unique(F2)
    inner = np.all(np.linalg.norm(V[new][:, :, :2], axis=2) < 1.5, axis=1)   # on the r = 1 loop
    assert np.count_nonzero(inner) == 16 - 2
    nz = topology.face_normals(V, new)[:, 2]
    assert np.allclose(nz[inner], 1.0) and np.allclose(nz[~inner], -1.0)
    outer_area = 0.5 * 16 * 2.0 ** 2 * np.sin(2 * np.pi / 16)
    assert topology.face_areas(V, F2).sum() == pytest.approx(2 * outer_area)
    assert len(repair.fill_holes(V, F, max_loop=15)) == len(F)


def test_repair_mesh_rejects_unknown_kind():
    V, F = unit_cube()
    with pytest.raises(ValueError, match="kind"):
        repair.repair_mesh(V, F, kind="volume")


def test_repair_bunny_timing(capsys):
    """Performance sanity (printed, not asserted): repair_mesh on the bunny (69k faces) should take
    well under a second. The result drops the file's 1,113 unused vertices (34,834 remain, the
    README's figure) and changes nothing else."""
    mesh = shared_mesh("stanford-bunny.obj")
    start = time.perf_counter()
    V, F, report = repair.repair_mesh(mesh.vertices, mesh.faces, kind="shell")
    elapsed = time.perf_counter() - start
    with capsys.disabled():
        print(f"\nrepair_mesh(stanford-bunny, shell): {elapsed:.3f} s, {report.summary()}")
    assert len(V) == 34834 and len(F) == 69451
    assert report.merged_vertices == report.flipped_faces == 0


# ----------------------------------------------------------------------------------------------
# mesh_io
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("ext", [".stl", ".obj", ".ply", ".off"])
def test_write_read_round_trip(tmp_path, ext):
    """Cube written and read back: same triangles on the same points (STL stores float32 and one
    vertex triple per face, so merge first and compare within float32 precision)."""
    V, F = unit_cube()
    V = V * 1.2345678901234 + [10.0, -3.0, 0.5]
    path = write_mesh(tmp_path / f"cube{ext}", V, F)
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"cube{ext}"]   # no temporary left
    mesh = read_mesh(path)
    assert mesh.source == path and mesh.tets is None
    V2, F2 = mesh.vertices, mesh.faces
    if ext == ".stl":
        V2, F2, _ = repair.merge_duplicate_vertices(V2, F2)
        assert np.allclose(V2[F2], V[F], rtol=1e-7, atol=1e-6)
    else:
        assert np.array_equal(F2, F) and np.array_equal(V2, V)
    assert topology.signed_volume(V2, F2) == pytest.approx(1.2345678901234 ** 3, rel=1e-6)


def test_write_is_atomic_replace_and_ply_point_data(tmp_path):
    """Writing over an existing file replaces it; PLY carries point data (read back by meshio);
    other formats refuse point data."""
    V, F = unit_cube()
    target = tmp_path / "part.ply"
    target.write_text("old")
    write_mesh(target, V, F, stress=np.arange(8.0), flow=np.ones((8, 3)))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["part.ply"]
    back = meshio.read(target)
    assert np.array_equal(back.point_data["stress"], np.arange(8.0))
    assert np.array_equal(back.point_data["flow_2"], np.ones(8))
    with pytest.raises(ValueError, match="point data"):
        write_mesh(tmp_path / "part.stl", V, F, stress=np.arange(8.0))
    with pytest.raises(ValueError, match="extension"):
        write_mesh(tmp_path / "part.xyz", V, F)


@pytest.mark.parametrize("ext", [".stl", ".obj", ".ply", ".off"])
def test_written_meshes_get_the_usual_permissions(tmp_path, ext):
    """Meshes are files like any other (0666 less the umask, 0644 under the usual 022), not the
    owner-only 0600 of the temporary file they are written through (issue 23, class 5)."""
    import os

    umask = os.umask(0o022)
    try:
        path = write_mesh(tmp_path / f"part{ext}", *unit_cube())
    finally:
        os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o644


def test_obj_groups_polygons_and_index_forms(tmp_path):
    """OBJ parsing: `g left` / `g right` give face_groups; a quad and a pentagon are fan
    triangulated in order; `v/vt/vn`, `v//vn` and negative indices resolve to the same vertices."""
    text = """# test
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
vt 0 0
vn 0 0 1
g left
f 1/1/1 2/1/1 3/1/1 4/1/1
v 2 0 0
v 2 1 0
v 3 0.5 0
g right
f 2//1 -3//1 -2 -1 3
g left
f -4 -3 -2
"""
    path = tmp_path / "groups.obj"
    path.write_text(text)
    mesh = read_mesh(path)
    assert mesh.group_names == ["left", "right"]
    expected = [[0, 1, 2], [0, 2, 3],                       # quad 1 2 3 4
                [1, 4, 5], [1, 5, 6], [1, 6, 2],           # pentagon 2 5 6 7 3
                [3, 4, 5]]                                 # -4 -3 -2 after 7 vertices
    assert np.array_equal(mesh.faces, expected)
    assert np.array_equal(mesh.face_groups, [0, 0, 1, 1, 1, 0])
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64


def test_obj_without_groups_and_quad_mesh(tmp_path):
    """A 2 x 1 quad grid OBJ with no g/o: 4 triangles, no groups, area 2."""
    path = tmp_path / "quads.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nv 0 1 0\nv 1 1 0\nv 2 1 0\nf 1 2 5 4\nf 2 3 6 5\n")
    mesh = read_mesh(path)
    assert mesh.faces.shape == (4, 3) and mesh.face_groups is None and mesh.group_names == []
    assert topology.face_areas(mesh.vertices, mesh.faces).sum() == pytest.approx(2.0)
    assert np.allclose(topology.face_normals(mesh.vertices, mesh.faces), [0, 0, 1])


def test_obj_faces_before_first_group_go_to_default(tmp_path):
    path = tmp_path / "default.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\no lid\nf 2 4 3\n")
    mesh = read_mesh(path)
    assert mesh.group_names == ["default", "lid"]
    assert np.array_equal(mesh.face_groups, [0, 1])


def box_tets():
    """Unit cube split into 6 tetrahedra along its main diagonal (all positive volume)."""
    from stressform.geometry.primitives import box_tet_mesh
    return box_tet_mesh((1.0, 1.0, 1.0), (1, 1, 1))


def tet10(points: np.ndarray, tets: np.ndarray):
    """Add mid-edge nodes in meshio/VTK order (01, 12, 20, 03, 13, 23)."""
    pairs = [(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)]
    mids = np.stack([tets[:, [a, b]] for a, b in pairs], axis=1).reshape(-1, 2)
    keys, inverse = np.unique(np.sort(mids, axis=1), axis=0, return_inverse=True)
    P = np.vstack([points, points[keys].mean(axis=1)])
    T = np.hstack([tets, len(points) + inverse.reshape(-1, 6)])
    return P, T


@pytest.mark.parametrize("ext, fmt", [(".vtu", "vtu"), (".msh", "gmsh22"), (".msh", "gmsh")])
@pytest.mark.parametrize("order", [1, 2])
def test_tet_round_trip(tmp_path, ext, fmt, order):
    """Tetrahedra written by meshio (VTU, gmsh 2.2 and 4.1) come back with the same nodes and
    connectivity (10-node tets in meshio order), and no surface faces."""
    P, T = box_tets()
    cell = "tetra"
    if order == 2:
        P, T = tet10(P, T)
        cell = "tetra10"
    path = tmp_path / f"box{ext}"
    data = {}
    if fmt.startswith("gmsh"):
        data = {"gmsh:physical": [np.ones(len(T), int)], "gmsh:geometrical": [np.ones(len(T), int)]}
    meshio.write(path, meshio.Mesh(P, [(cell, T)], cell_data=data), file_format=fmt)
    mesh = read_mesh(path)
    assert mesh.faces is None
    assert np.allclose(mesh.vertices, P)
    assert mesh.tets.shape == T.shape and np.array_equal(mesh.tets, T)


def test_msh_with_only_triangles_is_a_surface_with_groups(tmp_path):
    """A gmsh file of triangles only is a surface; physical groups become face groups by name."""
    V, F = unit_cube()
    tags = np.where(np.arange(12) < 6, 7, 9)
    m = meshio.Mesh(V, [("triangle", F)],
                    cell_data={"gmsh:physical": [tags], "gmsh:geometrical": [tags]},
                    field_data={"bottom_half": np.array([7, 2]), "top_half": np.array([9, 2])})
    path = tmp_path / "surface.msh"
    meshio.write(path, m, file_format="gmsh22")
    mesh = read_mesh(path)
    assert mesh.tets is None and np.array_equal(mesh.faces, F)
    assert mesh.group_names == ["bottom_half", "top_half"]
    assert np.array_equal(mesh.face_groups, (np.arange(12) >= 6).astype(int))


def test_medit_tets_of_paper_004():
    """Medit .mesh (paper 004's holey pillar): 4,117 vertices, 15,071 tetrahedra (its README)."""
    path = MESHES / "arora" / "holey_pillar.mesh"
    if not path.is_file():
        pytest.skip(f"test mesh {path} not available (the shared/meshes folder is absent)")
    mesh = read_mesh(path)
    assert mesh.vertices.shape == (4117, 3) and mesh.tets.shape == (15071, 4)


def test_real_obj_files_read(tmp_path):
    """Our OBJ parser reads the shared models that trimesh cannot (spot: its texture needs PIL)
    and keeps every `v` line (the bunny file has 35,947, of which 34,834 are used)."""
    spot = shared_mesh("spot.obj")
    assert spot.faces.shape == (5856, 3) and spot.vertices.shape == (2930, 3)
    bunny = shared_mesh("stanford-bunny.obj")
    assert bunny.vertices.shape == (35947, 3) and len(np.unique(bunny.faces)) == 34834


def one_line_naming(err: InputError, name: str) -> bool:
    text = str(err)
    return name in text and "\n" not in text


def test_missing_file_and_bad_extension(tmp_path):
    with pytest.raises(InputError) as info:
        read_mesh(tmp_path / "nope.obj")
    assert one_line_naming(info.value, "nope.obj") and "not found" in str(info.value)
    assert "relative to the problem file" in str(info.value)
    bad = tmp_path / "part.step"
    bad.write_text("ISO-10303-21;")
    with pytest.raises(InputError) as info:
        read_mesh(bad)
    assert one_line_naming(info.value, "part.step")
    assert all(e in str(info.value) for e in (".stl", ".obj", ".ply", ".off", ".3mf", ".msh", ".vtu"))
    with pytest.raises(InputError, match="not a file"):
        read_mesh(tmp_path)


@pytest.mark.parametrize("ext", [".obj", ".stl", ".ply", ".off", ".msh", ".vtu", ".mesh"])
@pytest.mark.parametrize("content", [b"", b"garbage \x00\x01\x02\xff text", b"hello world\n1 2 3\n"],
                         ids=["empty", "binary", "text"])
def test_garbage_and_empty_files_raise_input_error(tmp_path, ext, content):
    """Empty, binary-garbage and text-garbage files of every extension: InputError, one line,
    naming the file (never a traceback, never meshio's sys.exit)."""
    path = tmp_path / f"junk{ext}"
    path.write_bytes(content)
    with pytest.raises(InputError) as info:
        read_mesh(path)
    assert one_line_naming(info.value, f"junk{ext}")


def test_bad_obj_indices_and_coordinates(tmp_path):
    """An OBJ face referring past the defined vertices, or a vertex with a NaN, is an InputError
    naming the file (and the line for the face)."""
    path = tmp_path / "bad.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n")
    with pytest.raises(InputError, match="line 4") as info:
        read_mesh(path)
    assert one_line_naming(info.value, "bad.obj")
    path.write_text("v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(InputError, match="non-finite"):
        read_mesh(path)
    path.write_text("v 0 0 0\nv 1 0 x\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(InputError, match="non-numeric"):
        read_mesh(path)


def test_3mf_reads(tmp_path):
    """3MF goes through trimesh (with networkx and lxml, project dependencies): two placed boxes
    read as 24 triangles in two groups."""
    scene = trimesh.Scene([trimesh.creation.box(), trimesh.creation.box().apply_translation([3, 0, 0])])
    path = tmp_path / "parts.3mf"
    path.write_bytes(scene.export(file_type="3mf"))
    mesh = read_mesh(path)
    assert mesh.faces.shape == (24, 3) and len(mesh.group_names) == 2


def test_elbow_mesh_area_rings_and_outward_normals():
    """elbow_mesh: lateral area 2 pi r (2 s + pi R / 2) (Pappus) times the inscribed 52-gon's
    perimeter ratio sin(pi/52) / (pi/52) = 0.99939 (measured 0.99923: the bend's chords lose the
    rest), every ring at distance r from its centre, two boundary loops, normals pointing away from the centre line."""
    from stressform.geometry.primitives import elbow_mesh

    r, R, s = 25.0, 60.0, 30.0
    V, F = elbow_mesh(r, R, s, 52, 51)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    area = 0.5 * np.linalg.norm(n, axis=1).sum()
    exact = 2 * np.pi * r * (2 * s + 0.5 * np.pi * R)
    assert area == pytest.approx(exact * np.sin(np.pi / 52) / (np.pi / 52), rel=3e-4)
    rings = V.reshape(52, 52, 3)
    centres = rings.mean(axis=1)
    assert np.allclose(np.linalg.norm(rings - centres[:, None], axis=2), r, rtol=1e-12)
    assert np.allclose(centres[0], 0) and np.allclose(centres[-1], [R + s, s + R, 0])
    assert len(topology.boundary_loops(F)) == 2
    face_centres = V[F].mean(axis=1)
    ring_of_face = F.min(axis=1) // 52
    out = face_centres - 0.5 * (centres[ring_of_face] + centres[ring_of_face + 1])
    assert np.all(np.einsum("ij,ij->i", n, out) > 0)
