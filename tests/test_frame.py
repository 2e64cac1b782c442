"""3D Euler-Bernoulli frame of circular members (stressform.fem.frame).

References: cantilever tip deflection ``P L^3 / (3 E I)`` and rotation ``P L^2 / (2 E I)``, bar
extension ``P L / (E A)``, shaft twist ``T L / (G J)`` and the combined axial + flexure stress
``N/A + M c/I`` (Timoshenko & Gere, Mechanics of Materials, ch. 2, 3, 5, 9). Cubic Hermite beam
elements reproduce these exactly at the nodes (the exact deflection of a point-loaded span is a
cubic), so one element matches to round-off. Rigid-body modes and rotation invariance are exact
properties; the compliance gradient is checked against central finite differences.
"""

from __future__ import annotations

import numpy as np
import pytest

from stressform.errors import InputError, UnsolvableError
from stressform.analysis import FrameAnalysis, solve_frame
from stressform.fem.frame import (
    frame_compliance_gradient,
    frame_stiffness,
    member_axes,
    member_end_forces,
    member_stresses,
)
from stressform.linalg.rigid import rigid_body_modes

#: One Hermite element is exact for a tip-loaded cantilever; only round-off remains.
EXACT = 1e-10

E, NU = 2.1e11, 0.3      # steel, Pa
G = E / (2 * (1 + NU))
R, L = 0.01, 1.5          # m
A, I, J = np.pi * R**2, np.pi * R**4 / 4, np.pi * R**4 / 2


def _cantilever(load, n_elements=1, direction=(1.0, 0.0, 0.0)):
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    nodes = np.linspace(0, L, n_elements + 1)[:, None] * d
    edges = np.stack([np.arange(n_elements), np.arange(1, n_elements + 1)], axis=1)
    f = np.zeros((n_elements + 1, 6))
    f[-1] = load
    return nodes, edges, solve_frame(nodes, edges, np.full(n_elements, R), [0], f, E, NU)


def _random_frame(seed=0):
    """A small generic 3D frame: a distorted cube's 12 edges and 4 face diagonals."""
    rng = np.random.default_rng(seed)
    nodes = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    nodes += 0.15 * rng.standard_normal(nodes.shape)
    edges = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [0, 2], [1, 3], [4, 6], [5, 7],
                      [0, 4], [1, 5], [2, 6], [3, 7], [0, 3], [4, 7], [0, 6], [1, 7]])
    radii = 0.02 + 0.02 * rng.random(len(edges))
    return nodes, edges, radii


@pytest.mark.parametrize("n_elements", [1, 3])
def test_cantilever_bending_both_planes(n_elements):
    """Tip load P: deflection P L^3/(3EI), tip rotation P L^2/(2EI), in both bending planes."""
    P = 250.0
    _, _, s = _cantilever([0, 0, -P, 0, 0, 0], n_elements)
    tip = s.displacements[-1]
    np.testing.assert_allclose(tip[2], -P * L**3 / (3 * E * I), rtol=EXACT)
    np.testing.assert_allclose(tip[4], P * L**2 / (2 * E * I), rtol=EXACT)   # ry = -dw/dx
    _, _, s = _cantilever([0, P, 0, 0, 0, 0], n_elements)
    tip = s.displacements[-1]
    np.testing.assert_allclose(tip[1], P * L**3 / (3 * E * I), rtol=EXACT)
    np.testing.assert_allclose(tip[5], P * L**2 / (2 * E * I), rtol=EXACT)
    np.testing.assert_allclose(s.compliance, P * tip[1], rtol=EXACT)


def test_cantilever_axial_and_torsion():
    """Axial tip force: P L/(EA); tip torque: T L/(GJ); reactions balance the loads."""
    P, T = 4e4, 30.0
    _, _, s = _cantilever([P, 0, 0, T, 0, 0])
    np.testing.assert_allclose(s.displacements[1, 0], P * L / (E * A), rtol=EXACT)
    np.testing.assert_allclose(s.displacements[1, 3], T * L / (G * J), rtol=EXACT)
    np.testing.assert_allclose(s.reactions[0], [-P, 0, 0, -T, 0, 0], rtol=EXACT, atol=EXACT * P)


def test_tip_moment_gives_uniform_curvature():
    """Tip moment M about z: deflection M L^2/(2EI), rotation M L/(EI)."""
    M = 12.0
    _, _, s = _cantilever([0, 0, 0, 0, 0, M])
    np.testing.assert_allclose(s.displacements[1, 1], M * L**2 / (2 * E * I), rtol=EXACT)
    np.testing.assert_allclose(s.displacements[1, 5], M * L / (E * I), rtol=EXACT)


def test_free_frame_has_six_rigid_body_modes():
    """A free connected frame: exactly 6 zero eigenvalues, spanned by the rigid-body modes."""
    nodes, edges, radii = _random_frame()
    K = frame_stiffness(nodes, edges, radii, E, NU)
    dense = K.toarray()
    np.testing.assert_allclose(dense, dense.T, rtol=0, atol=1e-12 * np.abs(dense).max())
    eig = np.linalg.eigvalsh(dense)
    scale = eig[-1]
    assert np.all(np.abs(eig[:6]) < 1e-12 * scale)
    assert eig[6] > 1e-9 * scale
    modes = rigid_body_modes(nodes, 6)
    assert np.abs(K @ modes).max() < 1e-12 * scale


def test_arbitrary_direction_equals_rotated_axis_aligned():
    """Rotating nodes and loads by Q rotates displacements and rotations by Q, stresses unchanged."""
    nodes, edges, radii = _random_frame(1)
    rng = np.random.default_rng(2)
    f = np.zeros((8, 6))
    f[[5, 6, 7]] = rng.standard_normal((3, 6)) * [1e3, 1e3, 1e3, 50, 50, 50]
    fixed = np.zeros((8, 6), bool)
    fixed[[0, 1]] = True
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    Q *= np.sign(np.linalg.det(Q))        # a proper rotation
    ref = solve_frame(nodes, edges, radii, fixed, f, E, NU)
    f_rot = np.concatenate([f[:, :3] @ Q.T, f[:, 3:] @ Q.T], axis=1)
    rot = solve_frame(nodes @ Q.T, edges, radii, fixed, f_rot, E, NU)
    expect = np.concatenate([ref.displacements[:, :3] @ Q.T, ref.displacements[:, 3:] @ Q.T], axis=1)
    np.testing.assert_allclose(rot.displacements, expect, rtol=0, atol=1e-9 * np.abs(expect).max())
    s_ref, n_ref = member_stresses(nodes, edges, radii, ref.displacements, E, NU)
    s_rot, n_rot = member_stresses(nodes @ Q.T, edges, radii, rot.displacements, E, NU)
    np.testing.assert_allclose(s_rot, s_ref, rtol=1e-9)
    np.testing.assert_allclose(n_rot, n_ref, rtol=1e-9, atol=1e-9 * np.abs(n_ref).max())


def test_skew_cantilever_matches_axis_aligned():
    """A member along an arbitrary 3D direction, loaded transversely, deflects P L^3/(3EI)."""
    d = np.array([0.3, -0.5, 0.81])
    d /= np.linalg.norm(d)
    transverse = np.cross(d, [1.0, 0.0, 0.0])
    transverse /= np.linalg.norm(transverse)
    P = 80.0
    _, _, s = _cantilever(np.r_[P * transverse, 0, 0, 0], direction=d)
    np.testing.assert_allclose(s.displacements[1, :3] @ transverse, P * L**3 / (3 * E * I), rtol=EXACT)
    assert abs(s.displacements[1, :3] @ d) < EXACT * P * L**3 / (3 * E * I)


def test_member_axes_are_orthonormal_right_handed():
    nodes, edges, _ = _random_frame(3)
    nodes = np.vstack([nodes, [[0, 0, 5.0], [1e-3, 0, 0]]])   # members along z and nearly along x
    edges = np.vstack([edges, [[0, 8], [0, 9]]])
    lengths, Rm = member_axes(nodes, edges)
    np.testing.assert_allclose(np.einsum("eij,ekj->eik", Rm, Rm), np.broadcast_to(np.eye(3), Rm.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(Rm), 1.0, atol=1e-14)
    np.testing.assert_allclose(Rm[:, 0] * lengths[:, None], nodes[edges[:, 1]] - nodes[edges[:, 0]], atol=1e-14)


def test_stress_is_axial_plus_flexure():
    """Tip loads N (axial) and P (transverse): root stress N/A + P L r / I, axial force N."""
    N, P = 2e3, 40.0
    nodes, edges, s = _cantilever([N, 0, -P, 0, 0, 0], 2)
    stress, axial = member_stresses(nodes, edges, np.full(2, R), s.displacements, E, NU)
    np.testing.assert_allclose(axial, [N, N], rtol=EXACT)
    np.testing.assert_allclose(stress, [N / A + P * L * R / I, N / A + P * (L / 2) * R / I], rtol=EXACT)
    forces = member_end_forces(nodes, edges, np.full(2, R), s.displacements, E, NU)
    np.testing.assert_allclose(np.abs(forces[0, 4]), P * L, rtol=EXACT)       # root moment
    np.testing.assert_allclose(forces[1, 10:12], 0.0, atol=EXACT * P * L)     # free tip


def test_compliance_gradient_matches_central_differences():
    """dC/dr from -u^T dK/dr u vs (C(r + h) - C(r - h)) / 2h, h = 1e-6 r: agree to 1e-6."""
    nodes, edges, radii = _random_frame(4)
    f = np.zeros((8, 6))
    f[7] = [300, -200, 500, 20, -10, 5]
    f[6] = [0, 400, -100, 0, 0, 0]
    fixed = np.array([0, 1, 2])
    model = FrameAnalysis(nodes, edges, E, NU)
    u = model.solve(radii, fixed, f).displacements
    gradient = frame_compliance_gradient(nodes, edges, radii, u, E, NU)
    fd = np.empty_like(gradient)
    for i in range(len(radii)):
        h = 1e-6 * radii[i]
        plus, minus = radii.copy(), radii.copy()
        plus[i] += h
        minus[i] -= h
        fd[i] = (model.solve(plus, fixed, f).compliance - model.solve(minus, fixed, f).compliance) / (2 * h)
    assert np.all(gradient <= 0)      # more material never softens; members between clamps: 0
    np.testing.assert_allclose(gradient, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())


def test_bad_input_and_unsupported_frames():
    nodes, edges, radii = _random_frame()
    f = np.zeros((8, 6))
    f[7, 2] = -10.0
    bad = nodes.copy()
    bad[3, 1] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        frame_stiffness(bad, edges, radii, E, NU)
    with pytest.raises(InputError, match="radius"):
        frame_stiffness(nodes, edges, np.r_[radii[:-1], 0.0], E, NU)
    with pytest.raises(InputError, match="length"):
        frame_stiffness(np.vstack([nodes, nodes[:1]]), np.vstack([edges, [[0, 8]]]), np.r_[radii, 0.01], E, NU)
    with pytest.raises(UnsolvableError, match="free"):
        solve_frame(nodes, edges, radii, np.zeros(0, np.int64), f, E, NU)
    pinned = np.zeros((8, 6), bool)
    pinned[0, :3] = True          # a single pin: three rotations stay free
    with pytest.raises(UnsolvableError, match="rotation"):
        solve_frame(nodes, edges, radii, pinned, f, E, NU)
