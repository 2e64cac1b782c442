"""Tests of stressform.methods.thickness.segmentation (paper 003, §4.1: patches and transitional
regions).

The meshes are structured sheets from :mod:`stressform.geometry.primitives` folded along grid
lines, so that creases, flat parts and their faces are known exactly, trimesh icospheres, and the
bunny, the public test model of ../shared/meshes (skipped where that folder is absent).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from stressform.geometry import repair, topology
from stressform.geometry.mesh_io import read_mesh
from stressform.geometry.primitives import cylinder_patch_mesh, rectangle_mesh
from stressform.methods.thickness.segmentation import (
    ThicknessRegions,
    classify_vertices,
    dihedral_angles,
    segment_patches,
    thickness_regions,
    transitional_faces,
)

from conftest import shared_mesh

#: Angles computed from exact grid coordinates: round-off only.
ANGLE_TOL = 1e-9


# ----------------------------------------------------------------------------------------------
# Test meshes
# ----------------------------------------------------------------------------------------------

def folded_sheet(n: int = 16, concave: bool = True):
    """Sheet [0, 2] x [0, 1] (n cells per unit, normals +z) folded by 90 degrees along x = 1.

    The part x > 1 is rotated about the line (x = 1, z = 0) up to the plane x = 1 (its normal
    becomes -x, towards the other half: a valley, concave) or down (normal +x: a ridge, convex).
    Returns ``V, F, side`` with ``side (m,)`` 0 for faces of the flat half, 1 for the folded one.
    """
    V, F = rectangle_mesh(2.0, 1.0, 2 * n, n)
    side = (V[F].mean(axis=1)[:, 0] > 1.0).astype(int)
    x = V[:, 0].copy()
    moved = x > 1.0
    V[moved, 0] = 1.0
    V[moved, 2] = (x[moved] - 1.0) * (1.0 if concave else -1.0)
    return V, F, side


def table(a: float = 0.5, h: float = 0.3, cell: float = 0.05, concave: bool = True):
    """A table top [-a, a]^2 with four side panels of height h folded down from its edges.

    Built as a cross-shaped grid (cell size ``cell``) whose four arms are folded down by 90
    degrees. With ``concave`` the normals point down and inwards (the underside, where a real
    table's top meets its legs in concave edges), otherwise up and outwards (convex edges).
    Returns ``V, F, part`` with ``part (m,)``: 0 for the top, 1..4 for the panels at +x, -x, +y, -y.
    """
    w = 2.0 * (a + h)
    n = int(round(w / cell))
    V, F = rectangle_mesh(w, w, n, n)
    V[:, :2] -= a + h
    C = V[F].mean(axis=1)
    F = F[~((np.abs(C[:, 0]) > a) & (np.abs(C[:, 1]) > a))]
    V, F, _ = repair.remove_unreferenced_vertices(V, F)
    C = V[F].mean(axis=1)
    part = np.zeros(len(F), dtype=int)
    part[C[:, 0] > a], part[C[:, 0] < -a] = 1, 2
    part[C[:, 1] > a], part[C[:, 1] < -a] = 3, 4
    X = V.copy()
    for axis in (0, 1):
        for sign in (1.0, -1.0):
            arm = sign * V[:, axis] > a
            X[arm, 2] = -(sign * V[arm, axis] - a)
            X[arm, axis] = sign * a
    if concave:
        F = F[:, ::-1]
    return X, F, part


def patch_boundary_edges(V, F, labels):
    """Interior edges ``(b, 2)`` whose two faces carry different labels, and those faces."""
    E, faces, _ = dihedral_angles(V, F)
    cut = labels[faces[:, 0]] != labels[faces[:, 1]]
    return E[cut], faces[cut]


def assert_patches_connected(F, labels):
    for p in np.unique(labels):
        comps = topology.connected_components_faces(F[labels == p], connectivity="edge")
        assert comps.max() == 0, f"patch {p} has {comps.max() + 1} edge-connected pieces"


# ----------------------------------------------------------------------------------------------
# (d) dihedral angles
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("phi_deg", [30.0, 90.0, 150.0])
def test_dihedral_angle_of_a_hinge(phi_deg):
    """Two triangles on the x axis, one in z = 0 (normal +z), the other bent by phi about the x
    axis: the signed angle is -phi when bent up towards the normal (valley) and +phi when bent
    down (ridge), to 1e-9 rad; the four boundary edges are left out (one interior edge)."""
    phi = np.deg2rad(phi_deg)
    for sign, expected in ((1.0, -phi), (-1.0, phi)):
        V = np.array([[0, 0, 0], [1, 0, 0], [0.5, -1, 0],
                      [0.5, np.cos(phi), sign * np.sin(phi)]], dtype=float)
        F = np.array([[0, 1, 3], [1, 0, 2]])
        # Face 1 lies in z = 0 with its normal along +z.
        assert topology.face_normals(V, F)[1] @ [0, 0, 1] == pytest.approx(1.0)
        E, faces, angle = dihedral_angles(V, F)
        assert E.tolist() == [[0, 1]] and faces.tolist() == [[0, 1]]
        assert angle[0] == pytest.approx(expected, abs=ANGLE_TOL)


def test_dihedral_angle_sign_on_folds():
    """Folded sheet: the crease edges (x = 1, z = 0) have angle -90 deg when folded up with the
    normals inside the fold (concave) and +90 deg when folded down (convex), every other interior
    edge 0, all to 1e-9 rad; boundary edges are not reported (interior count = edges - boundary)."""
    for concave, expected in ((True, -np.pi / 2), (False, np.pi / 2)):
        V, F, _ = folded_sheet(n=8, concave=concave)
        E, faces, angle = dihedral_angles(V, F)
        n_edges = len(topology.edges(F)[0])
        assert len(E) == n_edges - len(topology.boundary_edges(F))
        mid = V[E].mean(axis=1)
        on_crease = (np.abs(mid[:, 0] - 1.0) < 1e-12) & (np.abs(mid[:, 2]) < 1e-12)
        assert on_crease.sum() == 8
        np.testing.assert_allclose(angle[on_crease], expected, atol=ANGLE_TOL)
        np.testing.assert_allclose(angle[~on_crease], 0.0, atol=ANGLE_TOL)


# ----------------------------------------------------------------------------------------------
# (a) the cut lies on a concave crease
# ----------------------------------------------------------------------------------------------

def test_folded_sheet_two_patches_cut_at_crease():
    """Sheet folded 90 deg (concave), patches=2: two patches, >= 90 % of the patch-boundary edges
    within one edge length (1/16) of the crease line x = 1, z = 0, and each half >= 90 % in one
    patch; "auto" finds the same 2 patches."""
    n = 16
    V, F, side = folded_sheet(n=n, concave=True)
    for patches in (2, "auto"):
        labels = segment_patches(V, F, patches)
        assert labels.dtype == np.int64 and labels.shape == (len(F),)
        assert labels.max() + 1 == 2
        E, _ = patch_boundary_edges(V, F, labels)
        mid = V[E].mean(axis=1)
        dist = np.hypot(mid[:, 0] - 1.0, mid[:, 2])
        assert np.mean(dist <= 1.0 / n + 1e-12) >= 0.9
        for s in (0, 1):
            share = np.bincount(labels[side == s], minlength=2).max() / np.sum(side == s)
            assert share >= 0.9
        assert_patches_connected(F, labels)


def test_noisy_shallow_crease_two_patches():
    """Unequal panels (1.5 and 0.5 long, 16 cells per unit) meeting at a 30 deg concave crease,
    every vertex moved by Gaussian noise of 2 % of the edge length (about 3 deg of dihedral
    noise), patches=2, seeds 0 and 1: >= 90 % of the boundary edges within one edge length of the
    crease, and "auto" also finds 2 patches."""
    n, L1, L2, phi = 16, 1.5, 0.5, np.deg2rad(30.0)
    V, F = rectangle_mesh(L1 + L2, 1.0, int((L1 + L2) * n), n)
    x = V[:, 0].copy()
    moved = x > L1
    V[moved, 0] = L1 + (x[moved] - L1) * np.cos(phi)
    V[moved, 2] = (x[moved] - L1) * np.sin(phi)
    V = V + np.random.default_rng(7).normal(0.0, 0.02 / n, V.shape)
    for seed in (0, 1):
        labels = segment_patches(V, F, 2, seed=seed)
        assert labels.max() + 1 == 2
        E, _ = patch_boundary_edges(V, F, labels)
        mid = V[E].mean(axis=1)
        assert np.mean(np.hypot(mid[:, 0] - L1, mid[:, 2]) <= 1.01 / n) >= 0.9
    assert segment_patches(V, F, "auto").max() + 1 == 2


# ----------------------------------------------------------------------------------------------
# (b) no concave crease: one patch
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("mesh", ["flat", "noisy-flat", "cylinder", "cylinder-inside", "sphere",
                                  "sphere-inside", "convex-fold"])
def test_auto_gives_one_patch_without_concave_creases(mesh):
    """"auto" returns exactly 1 patch on a flat sheet (exact, and with vertex noise of 5 % of the
    edge length), a Scordelis-Lo cylinder panel (outward: convex; inward: uniformly concave, no
    crease), an icosphere (outward and inward) and a sheet with a convex fold."""
    if mesh.endswith("flat"):
        V, F = rectangle_mesh(2.0, 1.0, 30, 15)
        if mesh == "noisy-flat":
            V = V + np.random.default_rng(3).normal(0.0, 0.05 / 15, V.shape)
    elif mesh.startswith("cylinder"):
        V, F = cylinder_patch_mesh(25.0, 25.0, 40.0, 20, 20)
        if mesh == "cylinder-inside":
            F = F[:, ::-1]
    elif mesh == "sphere":
        s = trimesh.creation.icosphere(subdivisions=3)
        V, F = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)
    elif mesh == "sphere-inside":
        s = trimesh.creation.icosphere(subdivisions=3)
        V, F = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)[:, ::-1]
    else:
        V, F, _ = folded_sheet(n=12, concave=False)
    labels = segment_patches(V, F, "auto")
    assert labels.shape == (len(F),)
    assert np.all(labels == 0)


# ----------------------------------------------------------------------------------------------
# (c) a table: one patch per flat part
# ----------------------------------------------------------------------------------------------

def test_table_auto_patches_follow_flat_parts():
    """Table top with four folded-down panels seen from below (concave edges): "auto" gives >= 3
    patches, each >= 90 % in one flat part, no two patches with the same majority part, and
    each of the 5 parts >= 90 % in its majority patch; deterministic for a given seed."""
    V, F, part = table(concave=True)
    labels = segment_patches(V, F, "auto", seed=3)
    k = labels.max() + 1
    assert k >= 3
    majority = []
    for p in range(k):
        counts = np.bincount(part[labels == p], minlength=5)
        assert counts.max() / counts.sum() >= 0.9
        majority.append(counts.argmax())
    assert len(set(majority)) == k
    for q in range(5):
        assert np.bincount(labels[part == q]).max() / np.sum(part == q) >= 0.9
    assert_patches_connected(F, labels)
    np.testing.assert_array_equal(segment_patches(V, F, "auto", seed=3), labels)


def test_table_explicit_patch_count():
    """Convex table (outward normals), patches=5: Katz-Tal's angular term still cuts at the folds
    (convex edges are cheaper to cross than concave ones, but far dearer than flat ones): 5
    connected patches, each >= 90 % in one distinct flat part."""
    V, F, part = table(concave=False)
    labels = segment_patches(V, F, 5)
    assert labels.max() + 1 == 5
    majority = set()
    for p in range(5):
        counts = np.bincount(part[labels == p], minlength=5)
        assert counts.max() / counts.sum() >= 0.9
        majority.add(counts.argmax())
    assert majority == {0, 1, 2, 3, 4}
    assert_patches_connected(F, labels)


# ----------------------------------------------------------------------------------------------
# (e) transitional regions and vertex classes
# ----------------------------------------------------------------------------------------------

def test_transitional_faces_cover_patch_boundaries():
    """Table, patches=5, rings=1: both faces of every patch-boundary edge are transitional (exact
    check), the rings nest (rings=0 within 1 within 2, strictly growing), and without patch
    boundaries (one label) only faces near concave creases sharper than 20 deg are transitional:
    all crease-vertex faces on the concave table, none on the convex one."""
    V, F, part = table(concave=True)
    labels = segment_patches(V, F, 5)
    _, bfaces = patch_boundary_edges(V, F, labels)
    assert len(bfaces) > 0
    t0 = transitional_faces(V, F, labels, rings=0)
    t1 = transitional_faces(V, F, labels, rings=1)
    t2 = transitional_faces(V, F, labels, rings=2)
    assert t1.dtype == bool and t1.shape == (len(F),)
    assert np.all(t1[bfaces.ravel()]) and np.all(t0[bfaces.ravel()])
    assert np.all(t1[t0]) and np.all(t2[t1])
    assert t0.sum() < t1.sum() < t2.sum() < len(F)

    one = np.zeros(len(F), dtype=np.int64)
    E, faces, angle = dihedral_angles(V, F)
    crease_vertices = np.unique(E[angle < -np.deg2rad(20.0)])
    assert crease_vertices.size > 0
    touches = np.isin(F, crease_vertices).any(axis=1)
    np.testing.assert_array_equal(transitional_faces(V, F, one, rings=0), touches)
    assert not np.any(transitional_faces(V, F, one, rings=0, concave_angle_deg=None))
    Vc, Fc, _ = table(concave=False)
    assert not np.any(transitional_faces(Vc, Fc, one, rings=1))


def test_classify_vertices_never_touch_two_patches():
    """Table, patches=5: every vertex with a patch id has all its non-transitional faces in that
    patch, no vertex has non-transitional faces of two patches, a vertex is -1 exactly when it has
    no non-transitional face or faces of several patches, and an unused vertex is -2 (exact)."""
    V, F, _ = table(concave=True)
    V = np.vstack([V, [[9.0, 9.0, 9.0]]])               # an unused vertex
    n = len(V)
    labels = segment_patches(V, F, 5)
    trans = transitional_faces(V, F, labels)
    vp = classify_vertices(F, n, labels, trans)
    assert vp.dtype == np.int64 and vp.shape == (n,)
    assert vp[-1] == -2 and np.all(vp[:-1] >= -1)
    keep = ~trans
    corner_v = F[keep].ravel()
    corner_l = np.repeat(labels[keep], 3)
    pairs = np.unique(np.column_stack([corner_v, corner_l]), axis=0)
    n_patches_at = np.bincount(pairs[:, 0], minlength=n)
    expected = np.full(n, -1)
    single = n_patches_at == 1
    expected[pairs[single[pairs[:, 0]], 0]] = pairs[single[pairs[:, 0]], 1]
    expected[-1] = -2
    np.testing.assert_array_equal(vp, expected)
    # Every face of a patch vertex is either transitional or in that patch.
    owned = vp[F]                                       # (m, 3)
    bad = (owned >= 0) & (owned != labels[:, None]) & keep[:, None]
    assert not np.any(bad)
    # Vertices on a patch boundary edge are transitional.
    E, _ = patch_boundary_edges(V, F, labels)
    assert np.all(vp[E.ravel()] == -1)


def test_thickness_regions_invariants():
    """thickness_regions on the concave table: a ThicknessRegions whose patch ids 0..n_patches-1
    each own >= 1 vertex, vertex_patch only takes -1 and those ids, the face labels are those of
    segment_patches up to renumbering, and n_patches == 5 (one per flat part)."""
    V, F, part = table(concave=True)
    R = thickness_regions(V, F, patches="auto", rings=1)
    assert isinstance(R, ThicknessRegions)
    assert R.n_patches == 5
    assert set(np.unique(R.vertex_patch)) == set(range(-1, R.n_patches))
    assert np.all(np.bincount(R.vertex_patch[R.vertex_patch >= 0]) > 0)
    assert R.n_transitional_vertices == np.count_nonzero(R.vertex_patch == -1)
    raw = segment_patches(V, F, "auto")
    # Same partition: labels map one-to-one.
    pairs = np.unique(np.column_stack([raw, R.labels]), axis=0)
    assert len(pairs) == len(np.unique(raw)) == len(np.unique(R.labels))
    assert R.transitional.shape == (len(F),) and R.transitional.dtype == bool


def test_thickness_regions_drops_patches_without_vertices():
    """Concave table, patches=5, rings=5: the rings swallow the 0.3-high side panels, so only the
    top owns vertices: n_patches == 1, id 0 is the top (>= 90 % of its faces), the 4 panel
    segments keep labels 1..4 and all their faces are transitional, vertex_patch is in {-1, 0}."""
    V, F, part = table(concave=True)
    R = thickness_regions(V, F, patches=5, rings=5)
    assert R.n_patches == 1
    assert np.mean(R.labels[part == 0] == 0) >= 0.9
    assert set(np.unique(R.labels)) == {0, 1, 2, 3, 4}
    assert np.all(R.transitional[R.labels >= R.n_patches])
    assert set(np.unique(R.vertex_patch)) == {-1, 0}


# ----------------------------------------------------------------------------------------------
# (f) several connected components
# ----------------------------------------------------------------------------------------------

def test_every_component_gets_a_patch():
    """Two disjoint flat sheets (different sizes): "auto" and patches=1 both give exactly 2
    patches, one per sheet; patches=4 gives 4 patches, none spanning both sheets."""
    V1, F1 = rectangle_mesh(1.0, 1.0, 10, 10)
    V2, F2 = rectangle_mesh(2.0, 1.0, 20, 10)
    V2 = V2 + [5.0, 0.0, 0.0]
    V = np.vstack([V1, V2])
    F = np.vstack([F1, F2 + len(V1)])
    comp = np.repeat([0, 1], [len(F1), len(F2)])
    for patches, expected in (("auto", 2), (1, 2), (4, 4)):
        labels = segment_patches(V, F, patches)
        assert labels.max() + 1 == expected
        pairs = np.unique(np.column_stack([labels, comp]), axis=0)
        assert len(pairs) == expected                   # every patch in one component
        assert set(pairs[:, 1]) == {0, 1}
        assert_patches_connected(F, labels)


def test_small_and_degenerate_inputs():
    """Edge cases: no faces -> empty labels; one triangle -> one patch; more patches than faces
    -> at most one patch per face; invalid arguments raise ValueError."""
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=float)
    assert segment_patches(V, np.zeros((0, 3), np.int64), 3).shape == (0,)
    assert segment_patches(V, np.array([[0, 1, 2]]), 3).tolist() == [0]
    Vr, Fr = rectangle_mesh(1.0, 1.0, 1, 1)
    labels = segment_patches(Vr, Fr, 5)
    assert labels.max() + 1 <= 2
    with pytest.raises(ValueError):
        segment_patches(Vr, Fr, 0)
    with pytest.raises(ValueError):
        segment_patches(Vr, Fr, "many")


# ----------------------------------------------------------------------------------------------
# (g) the bunny
# ----------------------------------------------------------------------------------------------

def test_bunny_ten_connected_patches():
    """Stanford bunny (69k triangles), patches=10 as in the paper's Fig. 7: exactly 10 patches,
    each edge-connected, each >= 0.5 % of the area; thickness_regions keeps all 10 (each owns a
    vertex) and makes no vertex touch two patches."""
    mesh = read_mesh(shared_mesh("stanford-bunny.obj"))
    V, F = mesh.vertices, mesh.faces
    labels = segment_patches(V, F, 10)
    assert labels.max() + 1 == 10
    assert_patches_connected(F, labels)
    area = np.bincount(labels, weights=topology.face_areas(V, F))
    assert area.min() >= 0.005 * area.sum() * (1 - 1e-12)
    trans = transitional_faces(V, F, labels)
    vp = classify_vertices(F, len(V), labels, trans)
    assert set(np.unique(vp[vp >= 0])) == set(range(10))
    owned = vp[F]
    assert not np.any((owned >= 0) & (owned != labels[:, None]) & ~trans[:, None])
