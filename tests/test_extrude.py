"""Tests of stressform.geometry.{intersect, extrude}.

Analytic references are given in each test's docstring. The real meshes are the public test
models of ../shared/meshes (README there), read in place, cleaned with ``repair_mesh(kind="shell",
split_non_manifold=True)`` and skipped where that folder is absent.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from stressform.errors import InputError
from stressform.geometry.extrude import (
    CLAMP_SAFETY,
    ExtrusionError,
    extrude_shell,
    max_thickness,
)
from stressform.geometry.intersect import (
    _moller_trumbore,
    is_watertight,
    ray_hits,
    self_intersections,
)
from stressform.geometry.mesh_io import read_mesh
from stressform.geometry.primitives import cylinder_patch_mesh, rectangle_mesh
from stressform.geometry.repair import merge_duplicate_vertices, repair_mesh
from stressform.geometry.topology import (
    connected_components_faces,
    face_areas,
    signed_volume,
)

MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def icosphere(subdivisions: int = 3, radius: float = 1.0):
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)


def torus(major: float = 1.0, minor: float = 0.3, sections: int = 48):
    t = trimesh.creation.torus(major_radius=major, minor_radius=minor, major_sections=sections,
                               minor_sections=sections // 2)
    return np.asarray(t.vertices, dtype=np.float64), np.asarray(t.faces, dtype=np.int64)


def parallel_plates(d: float, n: int = 10):
    """Unit squares at z = 0 (normal +z) and z = d (normal -z): two walls facing each other."""
    V1, F1 = rectangle_mesh(1.0, 1.0, n, n)
    V = np.vstack([V1, V1 + [0.0, 0.0, d]])
    F = np.vstack([F1, F1[:, ::-1] + len(V1)])
    return V, F, len(V1)


def segment_crosses(S0, S1, T):
    """Independent reference: does segment S0-S1 (each (k, 3)) meet triangle T (k, 3, 3)?"""
    d = S1 - S0
    length = np.linalg.norm(d, axis=1)
    t = _moller_trumbore(S0, d / length[:, None], T)
    return (t >= 0.0) & (t <= length)


def brute_force_pairs(V, F):
    """All face pairs without a common vertex where an edge of one pierces the other.

    For triangles in general position (random, or shifted by an irrational-looking vector)
    this is exactly the set of intersecting pairs: two non-coplanar intersecting triangles
    meet in a segment whose end points lie on edges of one or the other.
    """
    m = len(F)
    i, j = np.triu_indices(m, 1)
    keep = ~(F[i][:, :, None] == F[j][:, None, :]).any(axis=(1, 2))
    i, j = i[keep], j[keep]
    A, B = V[F[i]], V[F[j]]
    hit = np.zeros(len(i), dtype=bool)
    for k in range(3):
        hit |= segment_crosses(A[:, k], A[:, (k + 1) % 3], B)
        hit |= segment_crosses(B[:, k], B[:, (k + 1) % 3], A)
    return np.column_stack([i[hit], j[hit]])


# ----------------------------------------------------------------------------------------------
# intersect: self_intersections, is_watertight, ray_hits
# ----------------------------------------------------------------------------------------------

def test_two_crossing_triangles():
    """A triangle piercing another through its interior is one intersecting pair."""
    V = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0],
                  [0.5, 0.5, -1], [0.5, 0.5, 1], [1.5, 1.5, 0.3]], dtype=float)
    F = np.array([[0, 1, 2], [3, 4, 5]])
    assert self_intersections(V, F).tolist() == [[0, 1]]
    apart = V.copy()
    apart[3:] += [5.0, 0.0, 0.0]
    assert len(self_intersections(apart, F)) == 0


def test_edge_neighbours_meet_only_along_their_edge():
    """Two faces on one edge: a 90-degree hinge and a flat pair do not intersect; a hinge folded
    flat onto itself (both apexes on the same side, in one plane) does."""
    a, b = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]
    F = np.array([[0, 1, 2], [1, 0, 3]])
    hinge = np.array([a, b, [0.5, 1.0, 0.0], [0.5, 0.0, 1.0]])
    flat = np.array([a, b, [0.5, 1.0, 0.0], [0.5, -1.0, 0.0]])
    folded = np.array([a, b, [0.5, 1.0, 0.0], [0.3, 0.6, 0.0]])
    assert len(self_intersections(hinge, F)) == 0
    assert len(self_intersections(flat, F)) == 0
    assert self_intersections(folded, F).tolist() == [[0, 1]]


def test_vertex_neighbours_that_cross_elsewhere():
    """Two faces sharing one vertex meet only there unless one crosses the other: a fan pair
    that does not, and one whose far edge pierces the other face."""
    V = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [-1, -0.2, 0.1], [-0.2, -1, 0.1],
                  [1, 1, 1], [1, 1, -1]], dtype=float)
    F = np.array([[0, 1, 2], [0, 3, 4]])
    assert len(self_intersections(V, F)) == 0
    crossing = np.array([[0, 1, 2], [0, 5, 6]])          # its edge (1,1,+-1) pierces face 0
    assert self_intersections(V, crossing).tolist() == [[0, 1]]
    # In one plane: wedges at the shared vertex that overlap, and ones that only touch there.
    W = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [2, 1, 0], [1, 2, 0], [-2, 0.5, 0],
                  [-0.5, -2, 0]], dtype=float)
    assert self_intersections(W, np.array([[0, 1, 2], [0, 3, 4]])).tolist() == [[0, 1]]
    assert len(self_intersections(W, np.array([[0, 1, 2], [0, 5, 6]]))) == 0


def test_closed_surfaces_have_none_and_are_watertight():
    """An icosphere and a torus are embedded, closed and consistently oriented."""
    for V, F in (icosphere(3), torus()):
        assert len(self_intersections(V, F)) == 0
        assert is_watertight(F)


def test_is_watertight_rejects_holes_and_flipped_faces():
    """An open patch is not closed; a sphere with one face flipped is closed but inconsistent."""
    V, F = icosphere(2)
    assert not is_watertight(F[1:])
    flipped = F.copy()
    flipped[0] = flipped[0, ::-1]
    assert not is_watertight(flipped)
    assert not is_watertight(np.zeros((0, 3), np.int64))


def test_shifted_spheres_match_brute_force():
    """A sphere plus a shifted copy: the pairs equal those of an independent edge-piercing test
    over all face pairs (general position, so piercing is equivalent to intersecting)."""
    V, F = icosphere(2)
    V2 = np.vstack([V, V + [0.5313, 0.1171, 0.0437]])
    F2 = np.vstack([F, F + len(V)])
    pairs = self_intersections(V2, F2)
    assert len(pairs) > 50
    assert np.all(pairs[:, 0] < len(F)) and np.all(pairs[:, 1] >= len(F))
    ref = brute_force_pairs(V2, F2)
    assert pairs.tolist() == ref[np.lexsort((ref[:, 1], ref[:, 0]))].tolist()


def test_random_triangle_soup_matches_brute_force():
    """Random triangles of mixed sizes in a box: same pairs as the brute-force reference."""
    rng = np.random.default_rng(7)
    k = 300
    centre = rng.uniform(0, 1, (k, 1, 3))
    size = np.exp(rng.uniform(np.log(0.02), np.log(0.3), (k, 1, 1)))
    V = (centre + size * rng.normal(size=(k, 3, 3))).reshape(-1, 3)
    F = np.arange(3 * k).reshape(k, 3)
    pairs = self_intersections(V, F)
    ref = brute_force_pairs(V, F)
    assert len(ref) > 20
    assert pairs.tolist() == ref[np.lexsort((ref[:, 1], ref[:, 0]))].tolist()


def test_intersections_invariant_under_scaling_and_subset_query():
    """Scaling the mesh by 1e8 or 1e-8 leaves the pairs unchanged (relative tolerance); asking
    only about a subset of faces returns exactly the pairs that touch it."""
    V, F = icosphere(2)
    V2 = np.vstack([V, V + [0.5313, 0.1171, 0.0437]])
    F2 = np.vstack([F, F + len(V)])
    pairs = self_intersections(V2, F2)
    for s in (1e8, 1e-8):
        assert np.array_equal(self_intersections(s * V2, F2), pairs)
    subset = np.arange(0, len(F2), 7)
    want = pairs[np.isin(pairs, subset).any(axis=1)]
    assert np.array_equal(self_intersections(V2, F2, faces=subset), want)


def test_self_intersections_speed_100k_faces():
    """~100k faces (an icosphere of 81,920 and a torus crossing it) in a few seconds."""
    V1, F1 = icosphere(6)
    V2, F2 = torus(1.0, 0.2, 128)
    V = np.vstack([V1, V2 + [0.3, 0.0, 0.0]])
    F = np.vstack([F1, F2 + len(V1)])
    t0 = time.perf_counter()
    pairs = self_intersections(V, F)
    elapsed = time.perf_counter() - t0
    print(f"\nself_intersections: {len(F)} faces, {len(pairs)} pairs in {elapsed:.2f} s")
    assert len(pairs) > 0
    assert np.all(pairs[:, 0] < len(F1)) and np.all(pairs[:, 1] >= len(F1))
    assert elapsed < 30.0                                # generous: shared, loaded CI machines


def test_ray_hits_sphere_and_skip_vertex():
    """Rays from the centre of a unit icosphere hit at distance in [cos(edge angle), 1]; a ray
    from a vertex along -normal, ignoring its own fan, crosses the sphere (distance ~2)."""
    V, F = icosphere(3)
    rng = np.random.default_rng(1)
    d = rng.normal(size=(200, 3))
    dist, face = ray_hits(V, F, np.zeros((200, 3)), d)
    assert np.all(face >= 0) and np.all(dist <= 1.0 + 1e-12) and np.all(dist > 0.98)
    # The face hit contains the hit point.
    p = d / np.linalg.norm(d, axis=1)[:, None] * dist[:, None]
    assert np.allclose(np.einsum("ri,ri->r", p - V[F[face, 0]],
                                 np.cross(V[F[face, 1]] - V[F[face, 0]],
                                          V[F[face, 2]] - V[F[face, 0]])), 0.0, atol=1e-12)
    dist, face = ray_hits(V, F, V[:5], -V[:5], skip_vertex=np.arange(5))
    assert np.all(dist > 1.99) and np.all(dist <= 2.0 + 1e-12)
    dist, face = ray_hits(V, F, V[:5], -V[:5], skip_vertex=np.arange(5), max_distance=1.0)
    assert np.all(face == -1) and np.all(np.isinf(dist))


# ----------------------------------------------------------------------------------------------
# extrude_shell on analytic shapes
# ----------------------------------------------------------------------------------------------

def check_solid(Vs, Fs):
    """Watertight, outward, free of self-intersections."""
    assert is_watertight(Fs)
    assert signed_volume(Vs, Fs) > 0
    assert len(self_intersections(Vs, Fs)) == 0


def test_flat_square_volume_is_area_times_thickness():
    """Flat 2 x 1 plate, t = 0.1: a box, volume = area * t exactly; vertical walls of two
    triangles per boundary edge; face and vertex maps back to the mid-surface."""
    V, F = rectangle_mesh(2.0, 1.0, 8, 4)
    t = 0.1
    Vs, Fs, info = extrude_shell(V, F, t)
    check_solid(Vs, Fs)
    assert info.volume == pytest.approx(2.0 * t, rel=1e-13)
    n, m, b = len(V), len(F), 2 * (8 + 4)
    assert Vs.shape == (2 * n, 3) and Fs.shape == (2 * m + 2 * b, 3)
    assert (info.n_top, info.n_bottom, info.n_side) == (m, m, 2 * b)
    assert np.allclose(Vs[:n, 2], t / 2) and np.allclose(Vs[n:, 2], -t / 2)
    assert np.array_equal(info.side, np.r_[np.ones(m), -np.ones(m), np.zeros(2 * b)])
    assert np.array_equal(info.face_source[:m], np.arange(m))
    assert np.array_equal(info.face_source[m:2 * m], np.arange(m))
    assert np.array_equal(Fs[m:2 * m] - n, F[:, ::-1])
    walls = info.vertex_source[Fs[2 * m:]]              # each wall uses its edge's ends only
    edge = info.boundary_edges[info.face_source[2 * m:]]
    assert np.all((walls == edge[:, :1]) | (walls == edge[:, 1:]))
    assert np.all(np.isin(info.boundary_faces, np.arange(m)))


def test_flat_square_variable_thickness():
    """Thickness linear in x on a flat plate: volume = sum of face area * mean corner thickness
    (the integral of the piecewise-linear thickness), exactly."""
    V, F = rectangle_mesh(2.0, 1.0, 8, 4)
    t = 0.1 + 0.05 * V[:, 0]
    Vs, Fs, info = extrude_shell(V, F, t)
    check_solid(Vs, Fs)
    assert info.volume == pytest.approx(np.sum(face_areas(V, F) * t[F].mean(axis=1)), rel=1e-13)
    assert np.allclose(info.thickness, t)


def test_extrusion_invariant_under_scaling():
    """Scaling mesh and thickness by 1e8 or 1e-8 scales the solid; the checks still pass."""
    V, F = cylinder_patch_mesh(2.0, 3.0, 40.0, 12, 10)
    Vs, Fs, info = extrude_shell(V, F, 0.05)
    for s in (1e8, 1e-8):
        Vs2, Fs2, info2 = extrude_shell(s * V, F, s * 0.05)
        assert np.array_equal(Fs2, Fs)
        assert np.allclose(Vs2, s * Vs, rtol=1e-12, atol=0.0)
        assert info2.volume == pytest.approx(s ** 3 * info.volume, rel=1e-12)


@pytest.mark.parametrize("t", [0.01, 0.1, 0.5])
def test_cylinder_patch_volume(t):
    """Cylindrical panel (R = 25, the Scordelis-Lo quarter): the parallel body of a developable
    surface offset symmetrically has volume A t exactly (Steiner: the mean-curvature terms of
    the two sides cancel and K = 0); the discrete offset reproduces it within 1e-9 of the mesh
    area (asked: 1e-3)."""
    V, F = cylinder_patch_mesh(25.0, 25.0, 40.0, 24, 24)
    Vs, Fs, info = extrude_shell(V, F, t)
    check_solid(Vs, Fs)
    assert info.volume == pytest.approx(face_areas(V, F).sum() * t, rel=1e-9)


@pytest.mark.parametrize("t", [0.05, 0.2])
def test_closed_sphere_shell_is_hollow_solid(t):
    """Unit icosphere, no boundary: two nested closed sheets, outer outward, inner facing the
    cavity; no walls. Steiner's formula for the parallel body of a closed convex surface,
    V = A t + (t^3 / 12) * integral of K = A t + pi t^3 / 3 (Gauss-Bonnet), holds within 1e-5."""
    V, F = icosphere(3)
    Vs, Fs, info = extrude_shell(V, F, t)
    check_solid(Vs, Fs)
    m, n = len(F), len(V)
    assert info.n_side == 0
    assert signed_volume(Vs, Fs[:m]) > 0 > signed_volume(Vs, Fs[m:])
    assert connected_components_faces(Fs).max() == 1
    area = face_areas(V, F).sum()
    assert info.volume == pytest.approx(area * t + np.pi * t ** 3 / 3, rel=1e-5)
    r = np.linalg.norm(Vs, axis=1)
    assert np.all(r[:n] > 1.0) and np.all(r[n:] < 1.0)


def test_creases_keep_their_thickness():
    """A plate folded 90 degrees along x = 0.5 (an L profile, mirror-symmetric meshes on both
    arms, so each crease normal is the bisector): the stretch 1/cos(45 deg) puts the crease
    vertices on both arms' offset planes, so the wall is t thick everywhere, the section is the
    mitred L, and the volume is exactly area * t (the mitred corner adds t^2/2 outside what the
    inner corner removes, and the two cancel against the arms' lengths)."""
    Vr, Fr = rectangle_mesh(0.5, 1.0, 2, 4)
    right = Vr + [0.5, 0.0, 0.0]                          # z = 0, normal +z
    up = np.column_stack([np.full(len(Vr), 0.5), Vr[:, 1], Vr[:, 0]])   # x = 0.5, normal +x
    V, F, _ = merge_duplicate_vertices(np.vstack([right, up]),
                                       np.vstack([Fr, Fr[:, ::-1] + len(Vr)]))
    t = 0.1
    Vs, Fs, info = extrude_shell(V, F, t)
    check_solid(Vs, Fs)
    n = len(V)
    crease = np.flatnonzero(np.isclose(V[:, 0], 0.5) & np.isclose(V[:, 2], 0.0))
    assert len(crease) == 5
    assert np.allclose(Vs[crease], V[crease] + [t / 2, 0.0, t / 2])        # inner corner
    assert np.allclose(Vs[n + crease], V[crease] - [t / 2, 0.0, t / 2])    # mitred outer corner
    assert info.volume == pytest.approx(face_areas(V, F).sum() * t, rel=1e-12)


def test_pinched_vertex_is_reported():
    """Two triangles touching at one vertex (a bowtie): each gets its own copy of the vertex, and
    since the two pieces' solids meet at the pinch the extrusion refuses, naming the point."""
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], dtype=float)
    F = np.array([[0, 1, 2], [0, 3, 4]])
    with pytest.raises(ExtrusionError) as err:
        extrude_shell(V, F, 0.1)
    assert err.value.mid_surface
    assert np.allclose(err.value.where[0], [0.0, 0.0, 0.0], atol=0.5)
    with pytest.raises(ExtrusionError, match=r"\(first near \([^)]*\) mm\)"):
        extrude_shell(V, F, 0.1, units="mm")


def test_bad_input_is_an_input_error():
    """Non-positive or misshapen thickness, inconsistent orientation, non-manifold edges."""
    V, F = rectangle_mesh(1.0, 1.0, 2, 2)
    for bad in (0.0, -1.0, np.nan, np.ones(3)):
        with pytest.raises(InputError, match="thickness"):
            extrude_shell(V, F, bad)
    flipped = F.copy()
    flipped[0] = flipped[0, ::-1]
    with pytest.raises(InputError, match="inconsistently oriented"):
        extrude_shell(V, flipped, 0.1)
    with pytest.raises(InputError, match=r"inconsistently oriented at \d+ edges \(first at \([^)]*\) in\)"):
        extrude_shell(V, flipped, 0.1, units="in")              # positions in the caller's unit
    fin = np.vstack([V, [[0.5, 0.5, 1.0]]])
    nm = np.vstack([F, [[0, 1, len(V)]], [[1, 0, len(V)]]])
    with pytest.raises(InputError, match="non-manifold"):
        extrude_shell(fin, nm, 0.1)


# ----------------------------------------------------------------------------------------------
# max_thickness and clamping
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("d", [0.05, 0.1, 0.2])
def test_max_thickness_parallel_plates(d):
    """Two facing walls a distance d apart: each thickens towards the other by t/2, so they meet
    at t = d: t_max = d at the centre (and everywhere: the rays are normal to both)."""
    V, F, n = parallel_plates(d)
    t_max = max_thickness(V, F)
    centre = np.argmin(np.linalg.norm(V[:n] - [0.5, 0.5, 0.0], axis=1))
    assert t_max[centre] == pytest.approx(d, rel=1e-9)
    assert np.allclose(t_max, d, rtol=1e-9)


def test_max_thickness_monotone_and_scale_covariant():
    """Plates farther apart allow thicker walls; scaling the mesh scales t_max."""
    previous = 0.0
    for d in (0.02, 0.05, 0.1, 0.3):
        V, F, _ = parallel_plates(d)
        t = max_thickness(V, F).min()
        assert t > previous
        previous = t
    V, F, _ = parallel_plates(0.1)
    for s in (1e8, 1e-8):
        assert np.allclose(max_thickness(s * V, F), s * max_thickness(V, F), rtol=1e-9)


def test_max_thickness_sphere():
    """Sphere of radius R = 2: the inward sheet folds at t/2 = R (and the inward ray crosses the
    sphere, 2R), so t_max <= 2R everywhere, and nothing else binds much earlier (> 1.7 R)."""
    R = 2.0
    V, F = icosphere(3, radius=R)
    t_max = max_thickness(V, F)
    assert np.all(t_max <= 2 * R * (1 + 1e-12))
    assert np.all(t_max > 1.7 * R)
    capped = max_thickness(V, F, cap=0.5)
    assert np.allclose(capped, 0.5)


def test_max_thickness_cylinder_patch_boundary_is_not_special():
    """Open cylindrical panel of radius R = 25 (40 degrees: the inward rays leave through the
    open side): only the fold at the axis bounds the thickness, t/2 <= R, so t_max ~ 2R at every
    vertex, the boundary and its one-face corners included (within the face-collapse margin)."""
    R = 25.0
    V, F = cylinder_patch_mesh(R, 25.0, 40.0, 24, 24)
    t_max = max_thickness(V, F)
    assert np.all(t_max <= 2 * R * (1 + 1e-9))
    assert np.allclose(t_max, 2 * R, rtol=3e-3)


def test_max_thickness_flat_plate_is_unbounded():
    """A single flat plate never self-intersects: t_max = inf, or the cap."""
    V, F = rectangle_mesh(1.0, 1.0, 4, 4)
    assert np.all(np.isinf(max_thickness(V, F)))
    assert np.allclose(max_thickness(V, F, cap=0.3), 0.3)


def test_too_thick_plates_raise_and_clamp_fixes():
    """Plates d = 0.1 apart at t = 0.15: the sheets cross between them, so the extrusion refuses
    with a one-line message naming a point between the plates and t_max ~ d; clamp=True limits
    the thickness to CLAMP_SAFETY * d everywhere and succeeds."""
    d = 0.1
    V, F, _ = parallel_plates(d)
    with pytest.raises(ExtrusionError) as err:
        extrude_shell(V, F, 1.5 * d)
    e = err.value
    assert "\n" not in str(e)
    assert str(e).startswith(f"extruded solid self-intersects at {len(e.pairs)} face pairs")
    assert "max allowed ~ 0.1" in str(e) and not e.mid_surface
    assert e.where.shape == (len(e.pairs), 3)
    assert np.all((e.where[:, 2] >= -1e-12) & (e.where[:, 2] <= d + 1e-12))
    Vs, Fs, info = extrude_shell(V, F, 1.5 * d, clamp=True)
    check_solid(Vs, Fs)
    assert info.n_clamped == len(V)
    assert np.allclose(info.thickness, CLAMP_SAFETY * d)


def test_clamp_leaves_safe_vertices_alone():
    """On a flat plate nothing binds: clamp=True changes nothing."""
    V, F = rectangle_mesh(1.0, 1.0, 4, 4)
    Vs, Fs, info = extrude_shell(V, F, 0.2, clamp=True)
    assert info.n_clamped == 0 and np.allclose(info.thickness, 0.2)
    assert info.volume == pytest.approx(0.2)


# ----------------------------------------------------------------------------------------------
# Shared test meshes at 1 % of the bounding-box diagonal
# ----------------------------------------------------------------------------------------------

_CACHE: dict = {}


def shell(name: str):
    """The mesh, repaired as a shell (cached per session), and t = 1 % of its diagonal."""
    if name not in _CACHE:
        path = MESHES / name
        if not path.is_file():
            pytest.skip(f"test mesh {path} not found: the shared meshes live in ../shared/meshes")
        mesh = read_mesh(path)
        V, F, _ = repair_mesh(mesh.vertices, mesh.faces, kind="shell", split_non_manifold=True)
        _CACHE[name] = (V, F, 0.01 * float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))))
    return _CACHE[name]


@pytest.mark.parametrize("name", ["teapot.obj", "beetle.obj"])
def test_shared_shells_that_intersect_themselves(name):
    """Outcome: ExtrusionError, whatever the options, because the mid-surface itself intersects.

    The teapot's spout and handle are separate pieces pushed into the body (every reported pair
    joins two different connected pieces); the beetle's wheels and trim cross the body, and its
    T-joints, once split into separate sheets by repair, touch along the former joint. No
    thickness gives a valid single solid there: the error says so and names the place."""
    V, F, t = shell(name)
    for options in ({}, {"clamp": True, "relax_folds": True}):
        with pytest.raises(ExtrusionError) as err:
            extrude_shell(V, F, t, **options)
        e = err.value
        assert e.mid_surface and e.max_allowed == 0.0
        assert str(e).startswith("shell mid-surface itself intersects")
        assert e.where.shape == (len(e.pairs), 3) and len(e.pairs) > 10
        lo, hi = V.min(axis=0), V.max(axis=0)
        assert np.all((e.where >= lo) & (e.where <= hi))
    if name == "teapot.obj":
        comp = connected_components_faces(F)
        assert np.all(comp[e.pairs[:, 0]] != comp[e.pairs[:, 1]])


def test_shared_spot_needs_clamping():
    """spot (closed after repair): at 1 % of the diagonal the ears/horns are thinner than t, so
    the plain extrusion refuses (t_max there < t); clamp=True thins ~4 % of the vertices and
    gives a watertight, outward, intersection-free hollow solid."""
    V, F, t = shell("spot.obj")
    with pytest.raises(ExtrusionError) as err:
        extrude_shell(V, F, t)
    assert not err.value.mid_surface and err.value.max_allowed < t
    Vs, Fs, info = extrude_shell(V, F, t, clamp=True)
    check_solid(Vs, Fs)
    assert info.n_side == 0
    assert 0 < info.n_clamped < 0.1 * len(V)
    assert np.all(info.thickness <= t) and np.median(info.thickness) == t


def test_shared_bunny():
    """The bunny (69k faces, open base): plain extrusion refuses (crevices narrower than t and
    a few flipped slivers of the scan, around which the sheets cross at any thickness);
    clamp=True with relax_folds=True thins ~2 % of the vertices, relaxes the ~60 around the
    folds, and gives a watertight, outward, intersection-free solid. Timings are printed."""
    V, F, t = shell("stanford-bunny.obj")
    with pytest.raises(ExtrusionError) as err:
        extrude_shell(V, F, t)
    assert not err.value.mid_surface and err.value.max_allowed < t
    t0 = time.perf_counter()
    Vs, Fs, info = extrude_shell(V, F, t, clamp=True, relax_folds=True)
    t1 = time.perf_counter()
    assert is_watertight(Fs) and signed_volume(Vs, Fs) > 0
    pairs = self_intersections(Vs, Fs)
    t2 = time.perf_counter()
    print(f"\nbunny: extrude_shell(clamp, relax_folds) {t1 - t0:.2f} s for {len(Fs)} faces, "
          f"self_intersections {t2 - t1:.2f} s; clamped {info.n_clamped}, relaxed "
          f"{info.n_relaxed} of {len(V)} vertices")
    assert len(pairs) == 0
    assert 0 < info.n_clamped < 0.05 * len(V) and 0 < info.n_relaxed < 200
    assert info.n_side == 2 * len(info.boundary_edges) > 0
    # Volume ~ area * t, less where thinned.
    assert 0.9 < info.volume / (face_areas(V, F).sum() * t) < 1.0


def test_prism_union_thickens_a_surface_that_crosses_itself():
    """Two 2 x 4 strips crossing at right angles along their centre lines (x = 0, z = 0) form a
    mid-surface no offset can thicken (extrude_shell refuses: ExtrusionError.mid_surface). The
    prism union is the union of the two slabs: 2 (2 x 4 x t) - 4 t^2 (their common t x t x 4
    bar), exact for flat strips; one closed manifold."""
    from stressform.geometry.extrude import prism_union_shell
    from stressform.geometry.topology import signed_volume

    t = 0.1
    Va, Fa = rectangle_mesh(2.0, 4.0, 5, 8)                 # z = 0, x in [0, 2], y in [0, 4]
    Va = Va - [1.0, 0.0, 0.0]
    Vb = np.c_[np.zeros(len(Va)), Va[:, 1], Va[:, 0]]       # the same strip turned into x = 0
    V = np.vstack([Va, Vb])
    F = np.vstack([Fa, Fa + len(Va)])
    with pytest.raises(ExtrusionError) as err:
        extrude_shell(V, F, t)
    assert err.value.mid_surface
    Vs, Fs = prism_union_shell(V, F, t)
    assert is_watertight(Fs)
    assert signed_volume(Vs, Fs) == pytest.approx(2 * (2 * 4 * t) - 4 * t * t, rel=1e-9)


def test_prism_union_of_a_curved_patch_matches_its_extrusion():
    """On a surface extrude_shell accepts, the prism union is the same solid: volume within 1e-9,
    one closed manifold without self-intersections (neighbouring prisms glued along shared
    sides, not left touching)."""
    from stressform.geometry.extrude import prism_union_shell
    from stressform.geometry.topology import signed_volume

    V, F = cylinder_patch_mesh(1.0, 2.0, 40.0, 12, 8)
    Ve, Fe, _ = extrude_shell(V, F, 0.05)
    Vs, Fs = prism_union_shell(V, F, 0.05)
    assert is_watertight(Fs)
    assert len(self_intersections(Vs, Fs)) == 0
    assert signed_volume(Vs, Fs) == pytest.approx(signed_volume(Ve, Fe), rel=1e-9)


def test_valid_prism_columns_rejects_touching_and_crossing_sheets():
    """Columns of layered_prism_tets between two offset sheets: a regular column passes (either
    sheet order, any layer count); a column whose sheets meet at a corner (zero-volume tets) or
    whose top corner dips below the bottom (a crossing) fails."""
    from stressform.geometry.shell_tets import layered_prism_tets, valid_prism_columns

    V, F = rectangle_mesh(1.0, 1.0, 3, 3)
    top = V + [0.0, 0.0, 0.2]
    for layers in (1, 2, 3):
        assert valid_prism_columns(V, top, F, layers).all()
        assert valid_prism_columns(top, V, F, layers).all()
        _, tets = layered_prism_tets(V, top, F, layers)
        assert len(tets) == 3 * layers * len(F)
    pinched = top.copy()
    pinched[5] = V[5]                                      # the sheets touch at vertex 5
    ok = valid_prism_columns(V, pinched, F, 1)
    assert not ok[(F == 5).any(axis=1)].any() and ok[~(F == 5).any(axis=1)].all()
    crossed = top.copy()
    crossed[5, 2] = -0.1                                   # the top sheet dips through the bottom
    ok = valid_prism_columns(V, crossed, F, 1)
    assert not ok[(F == 5).any(axis=1)].any() and ok[~(F == 5).any(axis=1)].all()
