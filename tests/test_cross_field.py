"""Cross fields (stressform.fields.cross): frames, matching, singularities, completion.

References: Poincaré–Hopf for cross fields (sum of indices / 4 = Euler characteristic, Ray et al.
2008 "N-symmetry direction field design"), Bommes et al. 2009 §3 for the index formula.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from stressform.fields.cross import (
    boundary_aligned_constraints,
    complete_cross_field,
    cross_angles,
    cross_field_matching,
    cross_field_singularities,
    face_frames,
    interior_edge_faces,
)
from stressform.geometry import primitives, topology


def _icosphere(subdivisions: int = 3):
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    return np.asarray(s.vertices, dtype=float), np.asarray(s.faces, dtype=np.int64)


def _torus(n_major: int = 40, n_minor: int = 16, R: float = 3.0, r: float = 1.0):
    """Closed torus (genus 1, chi = 0), outward normals."""
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    a, b = 2 * np.pi * i / n_major, 2 * np.pi * j / n_minor
    V = np.column_stack([((R + r * np.cos(b)) * np.cos(a)).ravel(),
                         ((R + r * np.cos(b)) * np.sin(a)).ravel(), (r * np.sin(b)).ravel()])
    vid = lambda p, q: (p % n_major) * n_minor + (q % n_minor)
    i, j = i.ravel(), j.ravel()
    F = np.concatenate([np.column_stack([vid(i, j), vid(i + 1, j), vid(i + 1, j + 1)]),
                        np.column_stack([vid(i, j), vid(i + 1, j + 1), vid(i, j + 1)])])
    return V, F.astype(np.int64)


def test_face_frames_orthonormal_and_along_first_edge():
    V, F = _icosphere(2)
    e1, e2, n = face_frames(V, F)
    for a, b in [(e1, e1), (e2, e2), (n, n)]:
        np.testing.assert_allclose(np.einsum("ij,ij->i", a, b), 1.0, atol=1e-12)
    for a, b in [(e1, e2), (e1, n), (e2, n)]:
        np.testing.assert_allclose(np.einsum("ij,ij->i", a, b), 0.0, atol=1e-12)
    d = V[F[:, 1]] - V[F[:, 0]]
    np.testing.assert_allclose(np.cross(e1, d), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(e1, e2), n, atol=1e-12)


def test_matching_constant_field_on_plane_and_quarter_turn_convention():
    """A constant field on a plane matches with jump 0; turning one face's representative by a
    quarter turn CCW gives p_fg = 1 on its edges where it is g, and 3 where it is f."""
    V, F = primitives.rectangle_mesh(3.0, 2.0, 6, 4)
    d = np.tile([1.0, 0.0, 0.0], (len(F), 1))
    ef, jump, mismatch, _, _ = cross_field_matching(V, F, d)
    assert np.all(jump == 0)
    np.testing.assert_allclose(mismatch, 0.0, atol=1e-12)
    turned = 7
    d[turned] = [0.0, 1.0, 0.0]                      # +90 degrees about +z
    ef, jump, mismatch, _, _ = cross_field_matching(V, F, d)
    np.testing.assert_allclose(mismatch, 0.0, atol=1e-12)
    at_g = ef[:, 1] == turned
    at_f = ef[:, 0] == turned
    assert at_g.any() or at_f.any()
    assert np.all(jump[at_g] == 1) and np.all(jump[at_f] == 3)
    assert np.all(jump[~(at_g | at_f)] == 0)
    # the jumps cancel around every vertex: no singularity
    assert np.all(cross_field_singularities(V, F, d) == 0)


def test_poincare_hopf_random_field_sphere_and_torus():
    """Any cross field: sum of indices = 4 chi, indices exact integers."""
    rng = np.random.default_rng(1)
    for (V, F), chi in [(_icosphere(3), 2), (_torus(), 0)]:
        assert topology.euler_characteristic(F) == chi
        idx = cross_field_singularities(V, F, rng.normal(size=(len(F), 3)))
        assert idx.sum() == 4 * chi
        assert np.count_nonzero(idx) > 20          # a random field is full of singularities


def test_smoothest_field_on_sphere_has_eight_valence_three_singularities():
    V, F = _icosphere(3)
    d = complete_cross_field(V, F, np.zeros((len(F), 3)), None)
    idx = cross_field_singularities(V, F, d)
    assert idx.sum() == 8
    assert np.count_nonzero(idx == 1) == 8 and np.count_nonzero(idx) == 8


def test_completion_keeps_fixed_faces_exactly_and_is_tangent():
    V, F = primitives.bowl_mesh(radius=50.0, spacing=4.0)
    d0, fixed = boundary_aligned_constraints(V, F)
    assert fixed.sum() > 0 and not fixed.all()
    d = complete_cross_field(V, F, d0, fixed)
    assert np.array_equal(d[fixed], d0[fixed])
    _, _, n = face_frames(V, F)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", d, n), 0.0, atol=1e-12)
    # boundary faces are aligned with their boundary edge (angle 0 mod 90)
    theta, _ = cross_angles(V, F, d)
    theta0, _ = cross_angles(V, F, d0)
    diff = np.mod(theta[fixed] - theta0[fixed] + np.pi / 4, np.pi / 2) - np.pi / 4
    np.testing.assert_allclose(diff, 0.0, atol=1e-12)
    # a disc with a boundary-aligned field: interior indices sum to 4 (turning of the boundary)
    idx = cross_field_singularities(V, F, d)
    assert idx.sum() == 4


def test_completion_smooth_and_scale_invariant():
    """The completion interpolates smoothly (neighbouring faces' crosses within a few degrees
    on a fine bowl) and does not depend on the mesh's scale."""
    V, F = primitives.bowl_mesh(radius=50.0, spacing=4.0)
    d0, fixed = boundary_aligned_constraints(V, F)
    d = complete_cross_field(V, F, d0, fixed)
    _, _, mismatch, _, _ = cross_field_matching(V, F, d)
    assert np.percentile(np.abs(np.degrees(mismatch)), 90) < 10.0
    for s in (1e-6, 1e6):
        ds = complete_cross_field(V * s, F, d0, fixed)
        np.testing.assert_allclose(ds, d, atol=1e-8)


def test_boundary_aligned_constraints_on_closed_mesh_fix_nothing():
    V, F = _icosphere(1)
    d, fixed = boundary_aligned_constraints(V, F)
    assert not fixed.any() and np.all(d == 0)
    ef, _, _ = interior_edge_faces(F)
    assert len(ef) == 3 * len(F) // 2


@pytest.mark.parametrize("scale", [1e-8, 1.0, 1e8])
def test_singularities_invariant_under_scaling(scale):
    V, F = _icosphere(2)
    d = np.random.default_rng(3).normal(size=(len(F), 3))
    assert np.array_equal(cross_field_singularities(V * scale, F, d),
                          cross_field_singularities(V, F, d))
