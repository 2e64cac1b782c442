"""Tests of stressform.fem.superelement: the trilinear hex, its sub-cube stiffness matrices, the
super-element assembly of paper 000 eq. 24-26, sensitivities (eq. 27) and grid loads."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from stressform.errors import InputError
from stressform.fem.assembly import assemble_matrix
from stressform.fem.superelement import (
    HEAVISIDE_FLOOR,
    SuperElementStiffness,
    background_nodes,
    compliance_sensitivity_subcells,
    constrained_dofs,
    default_heaviside_width,
    element_volumes,
    face_loads,
    heaviside,
    heaviside_derivative,
    hex_element_stiffness,
    hex_grid,
    hex_substiffness,
    point_loads,
    subcube_density,
    subcube_density_adjoint,
    support_nodes,
    trilinear_weights,
)
from stressform.fem.tet import elasticity_matrix
from stressform.linalg import rigid_body_modes, solve


def _clamped_free_dofs(grid, x=0.0):
    fixed = constrained_dofs(np.flatnonzero(np.isclose(grid.points[:, 0], x)), "xyz")
    return np.setdiff1d(np.arange(grid.ndof), fixed)


# --------------------------------------------------------------------------------------------
# the element


def test_hex_has_six_rigid_body_modes():
    """A free brick has exactly the 6 rigid-body modes as null space (translations, rotations)."""
    spacing = (1.0, 2.0, 0.5)
    K = hex_element_stiffness(spacing, 7.0, 0.3)
    w = np.linalg.eigvalsh(K)
    assert np.all(np.abs(w[:6]) < 1e-12 * w[-1])
    assert w[6] > 1e-3 * w[-1]
    corners = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                        [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]]) * np.asarray(spacing)
    modes = rigid_body_modes(corners, 3)
    assert np.abs(K @ modes).max() < 1e-12 * np.abs(K).max() * np.abs(modes).max()
    np.testing.assert_allclose(K, K.T, atol=1e-14 * np.abs(K).max())


def test_hex_energy_of_uniform_strain_is_exact():
    """Trilinear bricks reproduce linear fields: the energy of u = eps x is V/2 eps:C:eps exactly."""
    rng = np.random.default_rng(1)
    spacing = np.array([0.3, 0.7, 1.1])
    G = rng.standard_normal((3, 3))
    eps = 0.5 * (G + G.T)
    corners = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                        [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]]) * spacing
    u = (corners @ eps.T).ravel()
    K = hex_element_stiffness(spacing, 2.5, 0.25)
    voigt = np.array([eps[0, 0], eps[1, 1], eps[2, 2], 2 * eps[1, 2], 2 * eps[0, 2], 2 * eps[0, 1]])
    exact = np.prod(spacing) * voigt @ elasticity_matrix(2.5, 0.25) @ voigt
    assert abs(u @ K @ u - exact) < 1e-12 * exact


def test_patch_test_interior_nodes_exact():
    """Patch test: on a 3x3x3 grid of distorted-free bricks with u = eps x + c prescribed on the
    boundary, the solved interior displacements equal the linear field to round-off."""
    rng = np.random.default_rng(2)
    grid = hex_grid([0.1, -0.2, 0.3], (0.5, 0.4, 0.3), (3, 3, 3))
    G = rng.standard_normal((3, 3))
    eps, c = 0.5 * (G + G.T), rng.standard_normal(3)
    exact = (grid.points @ eps.T + c).ravel()
    K = SuperElementStiffness(grid, 1, 1.0, 0.3).matrix(np.ones((grid.n_elements, 1))).toarray()
    ijk = np.rint((grid.points - grid.origin) / grid.spacing).astype(int)
    interior_nodes = np.flatnonzero(np.all((ijk > 0) & (ijk < 3), axis=1))
    inner = constrained_dofs(interior_nodes, "xyz")
    outer = np.setdiff1d(np.arange(grid.ndof), inner)
    u_inner = np.linalg.solve(K[np.ix_(inner, inner)], -K[np.ix_(inner, outer)] @ exact[outer])
    assert interior_nodes.size == 8
    assert np.abs(u_inner - exact[inner]).max() < 1e-12 * np.abs(exact).max()


@pytest.mark.parametrize("n", [2, 3, 4])
def test_substiffness_sums_to_element(n):
    """sum_j K0_j = K (eq. 25 with all Hbar = 1): exact per-sub-cube Gauss integration."""
    spacing = (0.2, 0.25, 0.4)
    K0 = hex_substiffness(spacing, n, 3.0, 0.35)
    K = hex_element_stiffness(spacing, 3.0, 0.35)
    assert K0.shape == (n ** 3, 24, 24)
    assert np.abs(K0.sum(axis=0) - K).max() < 1e-12 * np.abs(K).max()
    # every sub-stiffness is symmetric positive semi-definite
    assert np.min(np.linalg.eigvalsh(K0)) > -1e-12 * np.abs(K).max()


def test_substiffness_rejects_unsupported_subdivision():
    with pytest.raises(InputError, match="sub-cubes per edge"):
        hex_substiffness(1.0, 5, 1.0, 0.3)


# --------------------------------------------------------------------------------------------
# Heaviside and densities


def test_heaviside_matches_eq18_and_its_derivative():
    """Eq. 18: H(-eta) = alpha, H(0) = (1 + alpha)/2, H(eta) = 1, C1 at +-eta; the derivative
    against central finite differences."""
    eta, alpha = 0.2, HEAVISIDE_FLOOR
    np.testing.assert_allclose(heaviside([-1.0, -eta, 0.0, eta, 1.0], eta),
                               [alpha, alpha, 0.5 * (1 + alpha), 1.0, 1.0], rtol=1e-14)
    x = np.linspace(-0.19, 0.19, 23)
    d = 1e-6
    fd = (heaviside(x + d, eta) - heaviside(x - d, eta)) / (2 * d)
    np.testing.assert_allclose(heaviside_derivative(x, eta), fd, rtol=1e-8)
    assert np.all(heaviside_derivative([-eta, eta, 0.5], eta) == 0.0)
    assert default_heaviside_width([10.0, 2.0, 5.0]) == pytest.approx(0.2)
    with pytest.raises(InputError, match="eta"):
        heaviside(0.0, 0.0)


def test_subcube_density_and_volume():
    """Hbar of a sub-cube is the mean of H at its 8 corners (eq. 25); the volume is
    sum Hbar v_b (eq. 24): a half-space phi = x0 - x cut at a background-node plane."""
    grid = hex_grid([0, 0, 0], 1.0, (2, 1, 1))
    bg = background_nodes(grid, 2)
    assert bg.n_points == 5 * 3 * 3
    x = bg.points[:, 0]
    H = np.where(x <= 0.5 + 1e-12, 1.0, 0.0)   # solid up to x = 0.5
    hbar = subcube_density(H, bg)
    # sub-cubes [0, .5]: all corners solid; [.5, 1]: half the corners; beyond: void
    assert hbar.shape == (2, 8)
    np.testing.assert_allclose(np.sort(hbar[0]), [0.5] * 4 + [1.0] * 4)
    np.testing.assert_allclose(hbar[1], 0.0)
    np.testing.assert_allclose(element_volumes(hbar, grid.spacing), [0.75, 0.0])


# --------------------------------------------------------------------------------------------
# assembly


def _masked_grid(shape=(6, 3, 4), spacing=0.5):
    active = np.ones(shape, dtype=bool)
    active[2:4, :, 1:3] = False   # a through-hole along y
    return hex_grid([0, 0, 0], spacing, shape, active)


def test_full_density_superelements_equal_plain_hex_grid():
    """Super elements with every Hbar = 1 assemble the same matrix as plain trilinear hexes."""
    grid = _masked_grid()
    for n in (2, 3):
        se = SuperElementStiffness(grid, n, 2.0, 0.3)
        K = se.matrix(np.ones((grid.n_elements, n ** 3)))
        Ke = np.broadcast_to(hex_element_stiffness(grid.spacing, 2.0, 0.3), (grid.n_elements, 24, 24))
        K_plain = assemble_matrix(Ke, grid.element_dofs, grid.ndof)
        assert abs(K - K_plain).max() < 1e-12 * abs(K_plain).max()


def test_superelement_is_galerkin_projection_of_background_grid():
    """A super element is the background grid seen through trilinear interpolation: with
    densities Hbar per background cube, K_super = P^T K_background P exactly, P the trilinear
    interpolation of the super-element nodes at the background nodes (paper 000 Fig. 7)."""
    rng = np.random.default_rng(3)
    n = 2
    grid = _masked_grid(shape=(4, 2, 3))
    hbar = rng.uniform(0.05, 1.0, (grid.n_elements, n ** 3))
    K = SuperElementStiffness(grid, n, 1.0, 0.3).matrix(hbar)
    # the background grid: sub-cube (a, b, c) of cell (i, j, k) is fine cell (n i + a, ...)
    fine_active = np.zeros(tuple(grid.shape * n), dtype=bool)
    sub = np.stack(np.meshgrid(*(np.arange(n),) * 3, indexing="ij"), -1).reshape(-1, 3)
    fine_cells = (grid.cells[:, None, :] * n + sub[None]).reshape(-1, 3)
    fine_active[tuple(fine_cells.T)] = True
    fine = hex_grid(grid.origin, grid.spacing / n, grid.shape * n, fine_active)
    density = np.zeros(tuple(fine.shape))
    density[tuple(fine_cells.T)] = hbar.ravel()
    K_fine = SuperElementStiffness(fine, 1, 1.0, 0.3).matrix(density[tuple(fine.cells.T)][:, None])
    nodes, w = trilinear_weights(grid, fine.points)
    rows = np.repeat(np.arange(fine.n_nodes), 8)
    P_nodes = sp.csr_matrix((w.ravel(), (rows, nodes.ravel())), shape=(fine.n_nodes, grid.n_nodes))
    P = sp.kron(P_nodes, sp.identity(3), format="csr")
    K_galerkin = (P.T @ K_fine @ P).toarray()
    assert np.abs(K.toarray() - K_galerkin).max() < 1e-12 * np.abs(K_galerkin).max()


def test_free_matrix_is_the_restriction():
    grid = _masked_grid()
    se = SuperElementStiffness(grid, 2, 1.0, 0.3)
    free = _clamped_free_dofs(grid)
    for seed in (0, 1):   # the second call re-uses the restriction pattern
        hbar = np.random.default_rng(seed).uniform(0.1, 1.0, (grid.n_elements, 8))
        K = se.matrix(hbar)
        assert abs(se.free_matrix(hbar, free) - K[free][:, free]).max() == 0.0


def test_element_matrices_reject_wrong_density_shape():
    grid = _masked_grid()
    with pytest.raises(InputError, match="hbar must have shape"):
        SuperElementStiffness(grid, 2, 1.0, 0.3).matrix(np.ones((grid.n_elements, 27)))


def _end_face_triangles(x, size, divisions):
    """Triangulated square face x = const, [0, size]^2 in (y, z), (V, F, area per face)."""
    t = np.linspace(0.0, size, divisions + 1)
    yy, zz = np.meshgrid(t, t, indexing="ij")
    V = np.stack([np.full(yy.size, x), yy.ravel(), zz.ravel()], axis=1)
    idx = np.arange(yy.size).reshape(divisions + 1, divisions + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return V, F, np.full(F.shape[0], 0.5 * (size / divisions) ** 2)


def _cantilever_tip(cells_per_side, length=10.0, youngs_modulus=1.0, poisson_ratio=0.3, force=1e-3):
    h = 1.0 / cells_per_side
    grid = hex_grid([0, 0, 0], h, (round(length / h), cells_per_side, cells_per_side))
    K = SuperElementStiffness(grid, 1, youngs_modulus, poisson_ratio).matrix(np.ones((grid.n_elements, 1)))
    free = _clamped_free_dofs(grid)
    V, F, area = _end_face_triangles(length, 1.0, 2 * cells_per_side)
    face_forces = np.zeros((F.shape[0], 3))
    face_forces[:, 2] = -force * area / area.sum()
    f = face_loads(grid, V, F, face_forces)
    assert f[2::3].sum() == pytest.approx(-force, rel=1e-12)
    u = np.zeros(grid.ndof)
    u[free] = solve(K[free][:, free], f[free], kind="direct")[0]
    end = np.flatnonzero(np.isclose(grid.points[:, 0], length))
    return -u[3 * end + 2].mean()


def test_voxel_cantilever_tip_deflection_against_timoshenko():
    """Clamped 10 x 1 x 1 beam, shear load on the free end: mean tip deflection against
    Timoshenko beam theory, P L^3 / (3 E I) + P L / (kappa G A), kappa = 10 (1 + nu) / (12 + 11 nu)
    (Cowper 1966, rectangle), within 5% at 4 cubes through the depth (40 x 4 x 4 cells, full
    2x2x2 integration stiffens bending), and the error shrinks under refinement (13% at 2 cubes)."""
    E, nu, P, L = 1.0, 0.3, 1e-3, 10.0
    inertia, area = 1.0 / 12.0, 1.0
    kappa = 10 * (1 + nu) / (12 + 11 * nu)
    reference = P * L ** 3 / (3 * E * inertia) + P * L / (kappa * E / (2 * (1 + nu)) * area)
    coarse = _cantilever_tip(2, L, E, nu, P)
    fine = _cantilever_tip(4, L, E, nu, P)
    assert abs(fine / reference - 1.0) < 0.05
    assert abs(fine / reference - 1.0) < 0.5 * abs(coarse / reference - 1.0)
    assert coarse < fine < reference   # a conforming displacement model is too stiff


def _compliance(se, free, f, hbar):
    K = se.free_matrix(hbar, free).toarray()
    u = np.zeros(se.grid.ndof)
    u[free] = np.linalg.solve(K, f[free])
    return float(f @ u), u


def test_voiding_subcells_lowers_stiffness_monotonically():
    """K decreases in the Loewner order as sub-cubes go void, so the compliance f.u rises with
    every nested set of voided sub-cubes; half of them void lies between full and all-void."""
    grid = hex_grid([0, 0, 0], 0.5, (8, 2, 2))
    n = 2
    se = SuperElementStiffness(grid, n, 1.0, 0.3)
    free = _clamped_free_dofs(grid)
    f = point_loads(grid, [[4.0, 0.5, 0.5]], [[0.0, 0.0, -1.0]])
    order = np.random.default_rng(4).permutation(grid.n_elements * n ** 3)
    compliances = []
    for fraction in (0.0, 0.125, 0.25, 0.375, 0.5):
        hbar = np.ones(grid.n_elements * n ** 3)
        hbar[order[: round(fraction * order.size)]] = HEAVISIDE_FLOOR
        compliances.append(_compliance(se, free, f, hbar.reshape(grid.n_elements, -1))[0])
    assert np.all(np.diff(compliances) > 0)
    all_void = _compliance(se, free, f, np.full((grid.n_elements, n ** 3), HEAVISIDE_FLOOR))[0]
    assert compliances[0] < compliances[-1] < all_void
    assert all_void == pytest.approx(compliances[0] / HEAVISIDE_FLOOR, rel=1e-10)


# --------------------------------------------------------------------------------------------
# sensitivities


@pytest.mark.parametrize("incompatible", [False, True])
def test_compliance_sensitivity_against_finite_differences(incompatible):
    """dC/dHbar_ej = -u_e^T K0_j u_e (eq. 27; with incompatible modes -[u_e; a_e]^T K0_j [u_e; a_e],
    the envelope theorem on the condensed energy) against central differences, 1e-5 relative."""
    rng = np.random.default_rng(5)
    grid = _masked_grid(shape=(5, 2, 3))
    n = 2
    se = SuperElementStiffness(grid, n, 1.0, 0.3, incompatible=incompatible)
    free = _clamped_free_dofs(grid)
    f = point_loads(grid, [[2.4, 0.6, 1.2], [2.5, 0.1, 0.2]], [[0.0, 0.3, -1.0], [0.5, 0.0, 0.0]])
    hbar = rng.uniform(0.2, 1.0, (grid.n_elements, n ** 3))
    _, u = _compliance(se, free, f, hbar)
    dC = se.compliance_sensitivity(hbar, u[grid.element_dofs])
    if not incompatible:
        np.testing.assert_array_equal(dC, compliance_sensitivity_subcells(u[grid.element_dofs], se.substiffness))
    step = 1e-5
    for e, j in zip(rng.integers(0, grid.n_elements, 12), rng.integers(0, n ** 3, 12)):
        plus, minus = hbar.copy(), hbar.copy()
        plus[e, j] += step
        minus[e, j] -= step
        fd = (_compliance(se, free, f, plus)[0] - _compliance(se, free, f, minus)[0]) / (2 * step)
        assert dC[e, j] == pytest.approx(fd, rel=1e-5)
    scale = rng.uniform(size=hbar.shape)
    np.testing.assert_allclose(se.compliance_sensitivity(hbar, u[grid.element_dofs], scale), dC * scale, rtol=1e-14)


def _cantilever_compliance(spacing: float, incompatible: bool) -> float:
    """Tip compliance of a 20 x 4 x 2 brick cantilever (E = 1, nu = 0.3) clamped at x = 0, unit
    load -z spread over the tip nodes, on full super elements of ``spacing`` (1:8)."""
    grid = hex_grid([0, 0, 0], spacing, (round(20 / spacing), round(4 / spacing), round(2 / spacing)))
    se = SuperElementStiffness(grid, 2, 1.0, 0.3, incompatible=incompatible)
    free = _clamped_free_dofs(grid)
    tip = np.flatnonzero(grid.points[:, 0] > 20 - 1e-9)
    f = np.zeros(grid.ndof)
    f[3 * tip + 2] = -1.0 / tip.size
    return _compliance(se, free, f, np.ones((grid.n_elements, 8)))[0]


def test_incompatible_modes_remove_bending_locking():
    """Reference: Euler-Bernoulli tip compliance L^3 / (3 E I) of the 20 x 4 x 2 cantilever (shear
    adds ~0.3 %, the clamped face's Poisson restraint stiffens by ~1 %). One super element through
    the thickness: trilinear bricks give 0.645 of it (locking), with Wilson's modes 0.989
    (measured 2026-12-13); refined to half the spacing, 0.871 and 0.989."""
    beam = 20.0 ** 3 / (3.0 * 4.0 * 2.0 ** 3 / 12.0)
    assert _cantilever_compliance(2.0, True) / beam == pytest.approx(0.99, abs=0.015)
    assert _cantilever_compliance(1.0, True) / beam == pytest.approx(0.99, abs=0.015)
    assert _cantilever_compliance(2.0, False) / beam < 0.7


def test_incompatible_element_keeps_rigid_modes_and_the_patch_test():
    """The full (33, 33) brick has exactly the 6 rigid-body modes as null space; at full density a
    linear displacement field (constant strain) excites no bubble mode (patch test, constant
    Jacobian) and the condensed matrix equals the trilinear one on it."""
    K0 = hex_substiffness([1.0, 0.7, 0.5], 3, 1.0, 0.3, incompatible=True)
    assert K0.shape == (27, 33, 33)
    w = np.linalg.eigvalsh(K0.sum(axis=0))
    assert np.sum(np.abs(w) < 1e-10 * w.max()) == 6 and w.min() > -1e-10 * w.max()
    grid = hex_grid([0, 0, 0], [1.0, 0.7, 0.5], (2, 2, 1))
    se = SuperElementStiffness(grid, 3, 1.0, 0.3, incompatible=True)
    plain = SuperElementStiffness(grid, 3, 1.0, 0.3)
    hbar = np.ones((grid.n_elements, 27))
    G = np.random.default_rng(8).normal(size=(3, 3))
    u = (grid.points @ G.T).ravel()
    ue = u[grid.element_dofs]
    modes = se.element_modes(hbar, ue)
    assert np.abs(modes[:, 24:]).max() < 1e-12 * np.abs(ue).max()
    np.testing.assert_allclose(se.matrix(hbar) @ u, plain.matrix(hbar) @ u, atol=1e-12 * np.abs(u).max())


def test_compliance_and_volume_gradient_by_implicit_values():
    """dC/dPhi and dV/dPhi at the background nodes, through Hbar = mean H(Phi) (eq. 25, 27, 28):
    subcube_density_adjoint times H'(Phi) against central differences in Phi, 1e-5 relative."""
    rng = np.random.default_rng(6)
    grid = hex_grid([0, 0, 0], 0.5, (4, 2, 2))
    n = 2
    bg = background_nodes(grid, n)
    se = SuperElementStiffness(grid, n, 1.0, 0.3)
    free = _clamped_free_dofs(grid)
    f = point_loads(grid, [[2.0, 0.5, 0.5]], [[0.0, 0.0, -1.0]])
    eta = 0.3
    phi = rng.uniform(-0.25, 0.25, bg.n_points)     # inside the transition band |phi| < eta

    def compliance_and_volume(values):
        hb = subcube_density(heaviside(values, eta), bg)
        return _compliance(se, free, f, hb)[0], element_volumes(hb, grid.spacing).sum(), hb

    _C, _V, hbar = compliance_and_volume(phi)
    _, u = _compliance(se, free, f, hbar)
    dC_dhbar = compliance_sensitivity_subcells(u[grid.element_dofs], se.substiffness)
    dC = subcube_density_adjoint(dC_dhbar, bg) * heaviside_derivative(phi, eta)
    v_b = float(np.prod(grid.spacing)) / n ** 3
    dV = subcube_density_adjoint(np.full_like(hbar, v_b), bg) * heaviside_derivative(phi, eta)
    step = 1e-5
    for q in rng.choice(bg.n_points, 10, replace=False):
        plus, minus = phi.copy(), phi.copy()
        plus[q] += step
        minus[q] -= step
        Cp, Vp, _ = compliance_and_volume(plus)
        Cm, Vm, _ = compliance_and_volume(minus)
        assert dC[q] == pytest.approx((Cp - Cm) / (2 * step), rel=1e-5)
        assert dV[q] == pytest.approx((Vp - Vm) / (2 * step), rel=1e-5)


# --------------------------------------------------------------------------------------------
# loads and supports


def test_point_loads_keep_total_force_and_moment():
    """Trilinear weights are a partition of unity that reproduces linear functions, so the nodal
    loads keep the total force and its moment about any point (to round-off), also for a point a
    little outside the active region (clamped into the nearest cell)."""
    rng = np.random.default_rng(7)
    grid = _masked_grid()
    points = np.vstack([rng.uniform([0, 0, 0], [3.0, 1.5, 2.0], (6, 3)), [[3.1, 0.7, 1.0]]])
    points[:6][np.all((points[:6] > [1.0, -1, 0.5]) & (points[:6] < [2.0, 9, 1.5]), axis=1)] += [1.0, 0, 0]
    forces = rng.standard_normal(points.shape)
    f = point_loads(grid, points, forces).reshape(-1, 3)
    np.testing.assert_allclose(f.sum(axis=0), forces.sum(axis=0), atol=1e-12)
    inside = points[:6]
    f_in = point_loads(grid, inside, forces[:6]).reshape(-1, 3)
    np.testing.assert_allclose(np.cross(grid.points, f_in).sum(axis=0),
                               np.cross(inside, forces[:6]).sum(axis=0), atol=1e-12)
    with pytest.raises(InputError, match="from the nearest active grid cell"):
        point_loads(grid, [[10.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]])


def test_support_nodes_are_the_nodes_of_the_holding_cell():
    grid = hex_grid([0, 0, 0], 1.0, (3, 2, 2))
    nodes = support_nodes(grid, [[0.5, 0.5, 0.5]])
    corners = {(a, b, c) for a in (0.0, 1.0) for b in (0.0, 1.0) for c in (0.0, 1.0)}
    assert {tuple(p) for p in grid.points[nodes]} == corners and nodes.size == 8
    np.testing.assert_array_equal(constrained_dofs([0, 2], ["z", "x"]), [0, 2, 6, 8])
    with pytest.raises(InputError, match="component"):
        constrained_dofs([0], ["w"])
