"""Stress-aligned volume frame fields (paper 004 §4.2, Algorithm 1): stressform.fields.frames3d."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from stressform.errors import InputError
from stressform.fem.stress import voigt_to_tensor
from stressform.fem.tet import tet_stiffness, tet_stresses, tet_volumes
from stressform.fields.frames3d import (
    SERIES_ANGLE,
    FrameEnergy,
    cube_rotations,
    fit_frame_field,
    frame_alignment_deg,
    frame_dirichlet_energy,
    principal_frames,
    rotation_matrices,
    separated_tets,
    stress_metric,
    tet_cotangent_laplacian,
)
from stressform.geometry.primitives import box_tet_mesh
from stressform.linalg.solvers import solve

#: Central differences with step 1e-6 on O(1) functions: truncation ~1e-12, round-off ~1e-10.
FD_STEP = 1e-6


@functools.cache
def bending_bar(divisions=(30, 6, 6)):
    """A 10 x 2 x 2 bar (Kuhn tets), both ends clamped, a downward load of 1 spread over the top
    vertices within 0.5 of mid-span (the fixed-ends bar of paper 004 Fig. 7 / 10). E = 1, nu = 0.3.

    Returns points, tets, Voigt stresses (m, 6) and tet volumes.
    """
    length, height = 10.0, 2.0
    points, tets = box_tet_mesh((length, height, height), divisions)
    n = len(points)
    K = tet_stiffness(points, tets, 1.0, 0.3)
    clamped = (points[:, 0] < 1e-9) | (points[:, 0] > length - 1e-9)
    loaded = (points[:, 2] > height - 1e-9) & (np.abs(points[:, 0] - length / 2) <= 0.5 + 1e-9)
    f = np.zeros((n, 3))
    f[loaded, 2] = -1.0 / loaded.sum()
    free = np.repeat(~clamped, 3)
    u = np.zeros(3 * n)
    u[free], _ = solve(K[free][:, free], f.ravel()[free])
    sigma, _ = tet_stresses(points, tets, u, 1.0, 0.3)
    return points, tets, sigma[:, 0], tet_volumes(points, tets)


@functools.cache
def fitted_bar():
    points, tets, stress, _vol = bending_bar()
    return fit_frame_field(points, tets, stress)


def jittered_box(divisions=(2, 2, 2), seed=0):
    points, tets = box_tet_mesh((1.0, 1.0, 1.0), divisions)
    rng = np.random.default_rng(seed)
    return points + rng.uniform(-0.06, 0.06, points.shape), tets


def rodrigues_reference(axis, angle):
    """R = cos θ I + sin θ [k]× + (1 - cos θ) k kᵀ (the textbook form, independent of ours)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.cos(angle) * np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * np.outer(k, k)


# --------------------------------------------------------------------------------------------
# rotations


def test_rotation_of_known_axis_and_angle():
    """exp([ω]×) against the textbook Rodrigues form (1e-14); a quarter turn about z maps x to y."""
    rng = np.random.default_rng(3)
    axes = rng.normal(size=(6, 3))
    angles = np.array([0.0, 1e-9, 0.03, 0.7, 2.0, 3.1])
    omega = axes / np.linalg.norm(axes, axis=1, keepdims=True) * angles[:, None]
    R = rotation_matrices(omega)
    for Ri, axis, angle in zip(R, axes, angles):
        np.testing.assert_allclose(Ri, rodrigues_reference(axis, angle), atol=1e-14)
    quarter = rotation_matrices(np.array([[0.0, 0.0, np.pi / 2]]))[0]
    np.testing.assert_allclose(quarter @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(np.einsum("kji,kjl->kil", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-14)


@pytest.mark.parametrize("scale", [1.3, 0.04, 1e-5, 0.0])
def test_rotation_derivative_matches_central_differences(scale):
    """∂R/∂ω_i against central differences (step 1e-6), to 1e-6 relative, including ω near and at 0
    (the series branch below SERIES_ANGLE), with no NaN."""
    rng = np.random.default_rng(7)
    omega = rng.normal(size=(5, 3))
    omega *= scale / np.linalg.norm(omega, axis=1, keepdims=True)
    _R, dR = rotation_matrices(omega, derivative=True)
    assert np.all(np.isfinite(dR))
    for i in range(3):
        e = np.zeros(3)
        e[i] = FD_STEP
        fd = (rotation_matrices(omega + e) - rotation_matrices(omega - e)) / (2 * FD_STEP)
        err = np.abs(fd - dR[:, i]).max() / np.abs(dR[:, i]).max()
        assert err < 1e-6, f"component {i}: relative error {err:.2e}"
    if scale == 0.0:                                                   # ∂R/∂ω_i = [e_i]× exactly
        np.testing.assert_allclose(dR[0, 2], [[0, -1, 0], [1, 0, 0], [0, 0, 0]], atol=0)


def test_rotation_series_and_closed_form_agree_at_the_switch():
    """Just below and above SERIES_ANGLE, R and ∂R agree to 1e-13 (continuity of the two branches)."""
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    below, above = axis * SERIES_ANGLE * (1 - 1e-13), axis * SERIES_ANGLE * (1 + 1e-13)
    Rb, dRb = rotation_matrices(below[None], derivative=True)
    Ra, dRa = rotation_matrices(above[None], derivative=True)
    assert np.abs(Rb - Ra).max() < 1e-13
    assert np.abs(dRb - dRa).max() < 1e-13


def test_cube_rotations_form_the_group_of_24():
    S = cube_rotations()
    assert S.shape == (24, 3, 3)
    np.testing.assert_allclose(np.linalg.det(S), 1.0)
    keys = {tuple(np.rint(M).astype(int).ravel()) for M in S}
    assert len(keys) == 24
    products = {tuple(np.rint(A @ B).astype(int).ravel()) for A in S for B in S}
    assert products == keys                                            # closed under composition


# --------------------------------------------------------------------------------------------
# operators and energy


def test_tet_cotangent_laplacian_is_the_p1_dirichlet_form():
    """Symmetric, constants in the null space, and xᵀ L x = ∫|∇x|² dV = volume exactly for the
    linear function x (P1 reproduces linears): analytic reference."""
    points, tets = jittered_box((3, 2, 2), seed=1)
    L = tet_cotangent_laplacian(points, tets)
    assert abs(L - L.T).max() < 1e-14
    assert np.abs(L @ np.ones(len(points))).max() < 1e-12
    volume = tet_volumes(points, tets).sum()
    for c in range(3):
        x = points[:, c]
        assert abs(x @ (L @ x) - volume) < 1e-12 * volume


@pytest.mark.parametrize("scale", [0.6, 1e-3, 0.0])
def test_frame_energy_gradient_matches_central_differences(scale):
    """∂E_α/∂ω (numba kernel) against central differences on a jittered 48-tet mesh with random
    stresses, to 1e-5 relative; and the kernel against the numpy formulation to 1e-12."""
    points, tets = jittered_box()
    rng = np.random.default_rng(11)
    energy = FrameEnergy(points, tets, rng.normal(size=(len(tets), 6)))
    omega = rng.normal(size=(len(points), 3)) * scale
    alpha = 0.7
    value, data, smooth, grad = energy.value_and_gradient(omega, alpha)
    assert value == pytest.approx(data + alpha * smooth, rel=1e-14)
    assert data == pytest.approx(energy.data(omega), rel=1e-13)
    ref = energy.value_and_gradient_numpy(omega, alpha)
    assert abs(ref[0] - value) < 1e-12 * abs(value)
    assert np.abs(ref[3] - grad).max() < 1e-12 * np.abs(grad).max()
    fd = np.zeros(omega.size)
    for i in range(omega.size):
        step = np.zeros(omega.size)
        step[i] = FD_STEP
        fd[i] = (energy.value_and_gradient(omega.ravel() + step, alpha)[0]
                 - energy.value_and_gradient(omega.ravel() - step, alpha)[0]) / (2 * FD_STEP)
    err = np.abs(fd - grad.ravel()).max() / np.abs(grad).max()
    assert err < 1e-5, f"relative gradient error {err:.2e}"


def test_data_term_is_minimal_on_eigenvector_frames():
    """Eq. 2 per tet reaches its floor √λ₂' + √λ₃' (smallest two eigenvalues of σ₊) exactly when
    r1 is the eigenvector of largest |σ| (paper 004 Fig. 6), whatever the order of r2, r3."""
    rng = np.random.default_rng(5)
    stress = rng.normal(size=(40, 6))
    frames = principal_frames(stress)
    swapped = frames[:, :, [0, 2, 1]] * np.array([1.0, 1.0, -1.0])  # r2 <-> r3, still a rotation
    S = stress_metric(stress)
    floor = np.sqrt(np.linalg.eigvalsh(S)[:, :2]).sum(axis=1)
    for F in (frames, swapped):
        value = np.sqrt(np.einsum("mi,mij,mj->m", F[:, :, 1], S, F[:, :, 1])) + \
            np.sqrt(np.einsum("mi,mij,mj->m", F[:, :, 2], S, F[:, :, 2]))
        np.testing.assert_allclose(value, floor, rtol=1e-12)


def test_frame_dirichlet_energy_ignores_cube_symmetries():
    """A constant field has energy 0, also after applying a random cube rotation in each tet; a
    smoothly twisting field keeps its energy under the same per-tet relabelling (1e-12)."""
    points, tets = jittered_box((3, 3, 3), seed=2)
    m = len(tets)
    rng = np.random.default_rng(4)
    relabel = cube_rotations()[rng.integers(0, 24, m)]
    constant = np.broadcast_to(rotation_matrices(np.array([[0.2, -0.4, 0.1]])), (m, 3, 3))
    assert frame_dirichlet_energy(points, tets, constant) < 1e-20
    assert frame_dirichlet_energy(points, tets, constant @ relabel) < 1e-20
    centroid = points[tets].mean(axis=1)
    twist = rotation_matrices(np.column_stack([0.3 * centroid[:, 0], np.zeros(m), np.zeros(m)]))
    e = frame_dirichlet_energy(points, tets, twist)
    assert e > 0
    assert frame_dirichlet_energy(points, tets, twist @ relabel) == pytest.approx(e, rel=1e-12)


def test_bad_input_raises_input_error():
    points, tets = jittered_box()
    with pytest.raises(InputError, match="stress must have shape"):
        fit_frame_field(points, tets, np.zeros((len(tets), 5)))
    with pytest.raises(InputError, match="stress has"):
        fit_frame_field(points, tets, np.zeros((len(tets) + 1, 6)))
    with pytest.raises(InputError, match="rotation vectors"):
        rotation_matrices(np.zeros((3, 2)))
    flat = points.copy()
    flat[:, 2] = 0.0
    with pytest.raises(InputError, match="degenerate"):
        fit_frame_field(flat, tets, np.zeros((len(tets), 6)))


# --------------------------------------------------------------------------------------------
# the bending bar (issue acceptance)


def test_bending_bar_frames_follow_the_principal_stress():
    """Clamped-clamped bar, central load (6480 tets): where the two largest |principal stresses|
    differ by at least a factor 2 (SEPARATION_RTOL), the volume-weighted mean angle between r1 and
    the principal direction is below 10° (measured 6.7°); raw eigenvector frames give 0° there by
    construction (sanity check of the measure)."""
    _points, _tets, stress, vol = bending_bar()
    field = fitted_bar()
    assert separated_tets(stress).mean() > 0.5                         # the measure covers most tets
    assert frame_alignment_deg(field.frames, stress, vol) < 10.0
    assert frame_alignment_deg(principal_frames(stress), stress, vol) < 1e-6
    np.testing.assert_allclose(np.einsum("mji,mjk->mik", field.frames, field.frames),
                               np.broadcast_to(np.eye(3), field.frames.shape), atol=1e-12)


def test_bending_bar_fitted_frames_are_smoother_than_raw_eigenvectors():
    """Dirichlet energy modulo the 24 cube rotations: the fitted field is below the raw per-tet
    eigenvector field (measured 330 vs 914), and Algorithm 1 lowered the data term every round."""
    points, tets, stress, _vol = bending_bar()
    field = fitted_bar()
    fitted = frame_dirichlet_energy(points, tets, field.frames)
    raw = frame_dirichlet_energy(points, tets, principal_frames(stress))
    assert fitted < 0.6 * raw
    assert np.all(np.diff(field.data_energy) <= 1e-9 * field.data_energy[0])
    assert field.alphas[0] == pytest.approx(10.0 * len(tets))
    np.testing.assert_allclose(field.alphas[1:] / field.alphas[:-1], 2.0 / 3.0)


def test_scipy_and_own_lbfgs_reach_the_same_field():
    """Both optimizers on a coarse bar (240 tets, 10 rounds): same final data term to 1e-6 relative."""
    points, tets, stress, _vol = bending_bar((10, 2, 2))
    a = fit_frame_field(points, tets, stress, rounds=10)
    b = fit_frame_field(points, tets, stress, rounds=10, optimizer="scipy")
    assert a.data_energy[-1] == pytest.approx(b.data_energy[-1], rel=1e-6)


def test_bending_bar_fit_does_not_depend_on_the_bar_orientation():
    """Algorithm 1 starts from the identity frame; rotating the whole problem (mesh and stress) by
    a generic rotation must still give the < 10° alignment (measured 6.70° vs 6.69° unrotated)."""
    points, tets, stress, vol = bending_bar()
    Q = rotation_matrices(np.array([[0.3, -0.8, 0.5]]))[0]
    rotated_stress = Q @ voigt_to_tensor(stress) @ Q.T
    field = fit_frame_field(points @ Q.T, tets, rotated_stress)
    assert frame_alignment_deg(field.frames, rotated_stress, vol) < 10.0


# --- issue 26 item 6: member alignment with the principal stress of its family, frame integrability

def test_twisted_line_field_has_integrability_k_times_spacing():
    """n = (cos kz, sin kz, 0) has curl n = -k n, so |n . curl n| = k (analytic); likewise its
    partner (-sin kz, cos kz, 0); e_z is a gradient (0). On a P1 box mesh, 8% tolerance
    (discretization of the twist over 24 layers), 1e-9 for e_z."""
    from stressform.fields.frames3d import frame_integrability

    points, tets = box_tet_mesh((1.0, 1.0, 2.0), (6, 6, 24))
    k = 1.5
    z = points[tets].mean(axis=1)[:, 2]
    c, s = np.cos(k * z), np.sin(k * z)
    frames = np.zeros((len(tets), 3, 3))
    frames[:, :, 0] = np.column_stack([c, s, 0 * z])
    frames[:, :, 1] = np.column_stack([-s, c, 0 * z])
    frames[:, 2, 2] = 1.0
    vol = tet_volumes(points, tets)
    twist = frame_integrability(points, tets, frames, vol, spacing=0.5)
    assert twist[0] == pytest.approx(k * 0.5, rel=0.08)
    assert twist[1] == pytest.approx(k * 0.5, rel=0.08)
    assert twist[2] == pytest.approx(0.0, abs=1e-9)


def test_member_alignment_is_the_angle_to_its_familys_principal_direction():
    """Pure shear tau_xy: principal directions (1, 1, 0)/sqrt2 (+tau), (1, -1, 0)/sqrt2 (-tau) and z (0),
    equal in magnitude but apart in sign. With the frame r1 = (1, 1, 0)/sqrt2, r2 = (1, -1, 0)/sqrt2,
    r3 = z: a family-1 member along (1, 1, 0) is at 0 degrees, a family-1 member turned 30 degrees
    about z at 30 (its force twice as large: weighted mean 20); a family-2 member along (1, -1, 0) at 0.
    The z direction (eigenvalue 0, tau from both others) is defined; boundary members are left out."""
    from stressform.fields.frames3d import member_stress_alignment

    points, tets = box_tet_mesh((2.0, 2.0, 2.0), (4, 4, 4), origin=(-1.0, -1.0, -1.0))
    stress = np.zeros((len(tets), 6))
    stress[:, 5] = 1e6
    frames = np.zeros((len(tets), 3, 3))
    frames[:, :, 0] = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    frames[:, :, 1] = np.array([1.0, -1.0, 0.0]) / np.sqrt(2)
    frames[:, 2, 2] = 1.0
    t = np.radians(45.0 + 30.0)
    nodes = np.array([[-0.5, -0.5, 0.1], [0.5, 0.5, 0.1], [0.0, 0.0, -0.3], [0.5 * np.cos(t), 0.5 * np.sin(t), -0.3],
                      [-0.4, 0.4, 0.2], [0.4, -0.4, 0.2], [0.0, 0.0, -0.5], [0.0, 0.0, 0.5]])
    edges = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [0, 5]])
    length = np.linalg.norm(nodes[edges[:, 1]] - nodes[edges[:, 0]], axis=1)
    forces = np.array([1.0 / length[0], 2.0 / length[1], 3.0, 1.0, 9.0])   # weights |N| l: 1 and 2
    family = np.array([0, 0, 1, 2, 3])                                     # the last: a boundary member
    out = member_stress_alignment(nodes, edges, family, forces, points, tets, stress, frames)
    assert out["families"]["1"]["mean_deg"] == pytest.approx((0.0 * 1 + 30.0 * 2) / 3, abs=1e-6)
    assert out["families"]["1"]["members"] == 2 and out["families"]["1"]["coverage"] == pytest.approx(1.0)
    assert out["families"]["2"]["mean_deg"] == pytest.approx(0.0, abs=1e-6)
    assert out["families"]["3"]["mean_deg"] == pytest.approx(0.0, abs=1e-6)


def test_member_alignment_leaves_out_undefined_directions():
    """Uniaxial sigma_xx: only x is a principal direction (y and z share the eigenvalue 0). A family-1
    member along x is at 0 degrees; family-2 members (along y) have no defined direction: coverage 0,
    mean None, and the overall mean is family 1's."""
    from stressform.fields.frames3d import member_stress_alignment

    points, tets = box_tet_mesh((2.0, 1.0, 1.0), (4, 2, 2))
    stress = np.zeros((len(tets), 6))
    stress[:, 0] = 5e6
    frames = np.broadcast_to(np.eye(3), (len(tets), 3, 3)).copy()
    nodes = np.array([[0.2, 0.5, 0.5], [1.8, 0.5, 0.5], [1.0, 0.1, 0.5], [1.0, 0.9, 0.5]])
    out = member_stress_alignment(nodes, np.array([[0, 1], [2, 3]]), np.array([0, 1]), np.array([10.0, 1.0]),
                                  points, tets, stress, frames)
    assert out["families"]["1"]["mean_deg"] == pytest.approx(0.0, abs=1e-9)
    assert out["families"]["2"] == {"mean_deg": None, "members": 1, "coverage": 0.0}
    assert out["mean_deg"] == pytest.approx(0.0, abs=1e-9)
