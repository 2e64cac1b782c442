"""Tests of stressform.fem.tet: P1 and P2 tetrahedra for isotropic linear elasticity."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from stressform.errors import InputError
from stressform.fem.assembly import node_dofs
from stressform.fem.stress import voigt_to_tensor
from stressform.fem.tet import (
    QUADRATURE,
    TET10_EDGES,
    body_force_load,
    boundary_faces,
    elasticity_matrix,
    nodal_stresses,
    p2_tets,
    surface_traction_load,
    tet_element_stiffness,
    tet_stiffness,
    tet_stresses,
    tet_volumes,
)
from stressform.geometry.primitives import box_tet_mesh

from conftest import KERNEL_RTOL, assert_rel_close

try:
    from pypardiso import spsolve
except ImportError:  # pragma: no cover - pypardiso is x86-64 only
    from scipy.sparse.linalg import spsolve

YOUNGS = 2.0e5          # Pa; arbitrary but not 1, so that unit errors show
NU = 0.3
ROUNDOFF_RTOL = 1e-10   # relative tolerance of identities that hold up to floating-point round-off
ORDERS = (1, 2)


def mesh(order: int, size=(1.0, 1.0, 1.0), divisions=(2, 2, 2), perturb: float = 0.0, seed: int = 0):
    """Box tet mesh of the given order; ``perturb`` moves interior vertices by up to that fraction
    of the smallest cell size (before the P2 mid-edge nodes are added, so edges stay straight)."""
    points, tets = box_tet_mesh(size, divisions)
    if perturb:
        h = min(s / n for s, n in zip(size, divisions))
        lo, hi = np.zeros(3), np.asarray(size)
        interior = np.all((points > lo + 1e-9) & (points < hi - 1e-9), axis=1)
        rng = np.random.default_rng(seed)
        points = points.copy()
        points[interior] += perturb * h * rng.uniform(-1.0, 1.0, (interior.sum(), 3))
        assert np.all(tet_volumes(points, tets) > 0)
    if order == 2:
        points, tets = p2_tets(points, tets)
    return points, tets


def rigid_body_modes(points: np.ndarray) -> np.ndarray:
    """(3n, 6): three translations and three infinitesimal rotations u = w x (x - mean)."""
    x = points - points.mean(axis=0)
    modes = []
    for axis in np.eye(3):
        modes.append(np.tile(axis, (len(points), 1)).ravel())
    for axis in np.eye(3):
        modes.append(np.cross(axis, x).ravel())
    return np.column_stack(modes)


def solve_with_dirichlet(K: sp.csr_matrix, f: np.ndarray, fixed: np.ndarray, values: np.ndarray) -> np.ndarray:
    """u with u[fixed] = values and K u = f on the free DOFs."""
    u = np.zeros(K.shape[0])
    u[fixed] = values
    free = np.setdiff1d(np.arange(K.shape[0]), fixed)
    rhs = f[free] - K[free][:, fixed] @ values
    u[free] = spsolve(K[free][:, free].tocsr(), rhs)
    return u


# --------------------------------------------------------------------------------------------
# 1. symmetry, rigid-body modes, definiteness


@pytest.mark.parametrize("order", ORDERS)
def test_stiffness_symmetric_with_rigid_body_null_space(order):
    """K = K^T and K r = 0 for the 6 rigid-body modes r: rigid motions carry no strain energy
    (any FE text, e.g. Zienkiewicz & Taylor vol. 1 sec. 6.2); an irregular mesh so nothing cancels
    by symmetry."""
    points, tets = mesh(order, divisions=(2, 2, 2), perturb=0.2)
    K = tet_stiffness(points, tets, YOUNGS, NU)
    norm = sp.linalg.norm(K)
    assert sp.linalg.norm(K - K.T) <= ROUNDOFF_RTOL * norm
    R = rigid_body_modes(points)
    residual = np.linalg.norm(K @ R, axis=0) / (norm * np.linalg.norm(R, axis=0))
    assert np.all(residual < ROUNDOFF_RTOL), residual


@pytest.mark.parametrize("order", ORDERS)
def test_stiffness_has_exactly_six_zero_eigenvalues(order):
    """On one cube (6 tets) K is positive semi-definite with exactly 6 zero eigenvalues: the
    rigid-body modes and nothing else (no spurious zero-energy modes; the 4-point rule is not
    under-integrated for P2)."""
    points, tets = mesh(order, divisions=(1, 1, 1))
    w = np.linalg.eigvalsh(tet_stiffness(points, tets, YOUNGS, NU).toarray())
    zero = np.abs(w) < ROUNDOFF_RTOL * w.max()
    assert zero.sum() == 6
    assert np.all(w[~zero] > 0)


@pytest.mark.parametrize("order", ORDERS)
def test_element_stiffness_equals_btcb_integral(order):
    """The isotropic closed form of K_e equals int B^T C B dV with C = elasticity_matrix (the
    textbook definition, Zienkiewicz & Taylor vol. 1 eq. 6.13), evaluated here by a 4-point rule
    with B recovered column by column from the stresses of unit displacements on a random tet."""
    rng = np.random.default_rng(3)
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) + 0.2 * rng.uniform(-1, 1, (4, 3))
    tets = np.array([[0, 1, 2, 3]])
    assert tet_volumes(points, tets)[0] > 0
    if order == 2:
        points, tets = p2_tets(points, tets)
    Ke = tet_element_stiffness(points, tets, YOUNGS, NU)[0]
    # displacement basis: unit DOF j -> stresses at the quadrature points give column j of C B
    C = elasticity_matrix(YOUNGS, NU)
    ndof = 3 * len(points)
    sig = np.stack([tet_stresses(points, tets, np.eye(ndof)[j], YOUNGS, NU)[0][0] for j in range(ndof)], -1)
    B = np.einsum("ij,qjk->qik", np.linalg.inv(C), sig)               # (q, 6, ndof)
    vol = tet_volumes(points, tets)[0]
    reference = vol * np.mean(np.einsum("qik,ij,qjl->qkl", B, C, B), axis=0)
    local = node_dofs(tets, 3)[0]                                      # global DOF of each local DOF
    reference = reference[np.ix_(local, local)]
    assert np.allclose(Ke, reference, rtol=0, atol=ROUNDOFF_RTOL * np.abs(Ke).max())


# --------------------------------------------------------------------------------------------
# 2. patch test


@pytest.mark.parametrize("order", ORDERS)
def test_constant_strain_patch_test(order):
    """Patch test (Irons; Zienkiewicz & Taylor vol. 1 ch. 9): with u = A x + c prescribed on the
    boundary of an irregular patch, the FE solution reproduces it exactly at the interior nodes and
    every stress equals C : eps(A)."""
    points, tets = mesh(order, divisions=(3, 3, 3), perturb=0.25, seed=7)
    A = np.array([[1.0, 0.3, -0.2], [0.1, -0.5, 0.4], [0.25, 0.15, 0.7]]) * 1e-3
    c = np.array([1e-3, -2e-3, 5e-4])
    exact = points @ A.T + c
    faces, _ = boundary_faces(tets)
    boundary_nodes = np.unique(faces)
    interior_nodes = np.setdiff1d(np.arange(len(points)), boundary_nodes)
    assert interior_nodes.size >= 8
    fixed = node_dofs(boundary_nodes[:, None], 3).ravel()
    K = tet_stiffness(points, tets, YOUNGS, NU)
    u = solve_with_dirichlet(K, np.zeros(K.shape[0]), fixed, exact.ravel()[fixed])
    u_nodes = u.reshape(-1, 3)
    scale = np.abs(exact).max()
    assert np.allclose(u_nodes[interior_nodes], exact[interior_nodes], rtol=0, atol=ROUNDOFF_RTOL * scale)

    eps = 0.5 * (A + A.T)
    engineering = np.array([eps[0, 0], eps[1, 1], eps[2, 2], 2 * eps[1, 2], 2 * eps[0, 2], 2 * eps[0, 1]])
    sigma_exact = elasticity_matrix(YOUNGS, NU) @ engineering
    sigma, positions = tet_stresses(points, tets, u, YOUNGS, NU)
    assert sigma.shape == (len(tets), 1 if order == 1 else 4, 6)
    tol = ROUNDOFF_RTOL * np.abs(sigma_exact).max()
    assert np.allclose(sigma, sigma_exact, rtol=0, atol=tol)
    assert np.allclose(nodal_stresses(points, tets, u, YOUNGS, NU), sigma_exact, rtol=0, atol=tol)
    # quadrature points lie inside their tets: their mean is the tet centroid
    assert np.allclose(positions.mean(axis=1), points[tets[:, :4]].mean(axis=1))


def test_nodal_stresses_p2_exact_for_linear_stress():
    """A quadratic displacement field lies in the P2 space, so its linear stress field is
    reproduced exactly at every node (the nodal stresses evaluate, not extrapolate)."""
    points, tets = mesh(2, divisions=(2, 2, 2), perturb=0.2)
    x = points
    u = np.column_stack([x[:, 0] * x[:, 1], x[:, 2] ** 2, x[:, 0] * x[:, 2]]).ravel() * 1e-3
    # exact strains of u: exx = y, eyy = 0, ezz = x, 2eyz = 0, 2exz = z, 2exy = x (times 1e-3)
    strain = np.column_stack([x[:, 1], 0 * x[:, 0], x[:, 0], 2 * x[:, 2], x[:, 2], x[:, 0]]) * 1e-3
    exact = strain @ elasticity_matrix(YOUNGS, NU).T
    nodal = nodal_stresses(points, tets, u, YOUNGS, NU)
    assert np.allclose(nodal, exact, rtol=0, atol=ROUNDOFF_RTOL * np.abs(exact).max())


# --------------------------------------------------------------------------------------------
# 3. cantilever


def cantilever_tip_deflection(order: int, divisions, length: float, load: float):
    """Mean tip uz of a [0,L] x [0,1] x [0,1] bar clamped at x = 0 with a uniform shear traction
    P/A along +z on the end face x = L."""
    points, tets = mesh(order, size=(length, 1.0, 1.0), divisions=divisions)
    faces, _ = boundary_faces(tets)
    end = np.all(np.isclose(points[faces[:, :3], 0], length), axis=1)
    area = 1.0
    f = surface_traction_load(points, faces[end], [0.0, 0.0, load / area])
    assert np.isclose(f[2::3].sum(), load)
    clamped = np.flatnonzero(np.isclose(points[:, 0], 0.0))
    fixed = node_dofs(clamped[:, None], 3).ravel()
    u = solve_with_dirichlet(tet_stiffness(points, tets, YOUNGS, NU), f, fixed, np.zeros(fixed.size))
    end_nodes = np.unique(faces[end])
    return u[3 * end_nodes + 2].mean()


def test_cantilever_p2_matches_timoshenko_beam_and_p1_locks():
    """Tip-loaded cantilever, L/h = 10, against Timoshenko beam theory with Cowper's shear factor
    kappa = 10(1+nu)/(12+11nu) (Cowper 1966; /work/shared/notes/reference-values.md: a clamped
    solid differs by O(h/L)^2, about 1% at L/h >= 10). Tolerance 2%.

    Measured (40 x 4 x 4 cubes, 3840 tets; P2 6561 nodes): P2 / theory = 0.9921, P1 / theory =
    0.787 (P1 shear-locks in bending). Coarser: 20 x 2 x 2 gives P2 0.989, P1 0.504.
    """
    length, load = 10.0, 1.0
    inertia, area = 1.0 / 12.0, 1.0
    shear_modulus = YOUNGS / (2 * (1 + NU))
    kappa = 10 * (1 + NU) / (12 + 11 * NU)
    theory = load * length**3 / (3 * YOUNGS * inertia) + load * length / (kappa * shear_modulus * area)
    divisions = (40, 4, 4)
    p2 = cantilever_tip_deflection(2, divisions, length, load)
    p1 = cantilever_tip_deflection(1, divisions, length, load)
    assert abs(p2 / theory - 1) < 0.02, p2 / theory
    assert p1 < p2                                      # P1 is stiffer ...
    assert abs(p1 / theory - 1) > 5 * abs(p2 / theory - 1)   # ... and much further from theory


# --------------------------------------------------------------------------------------------
# 4. loads


@pytest.mark.parametrize("order", ORDERS)
def test_body_force_load_totals(order):
    """Consistent body forces sum to V b per component, for a uniform and a per-element density;
    and sum_i F_i x_i = int b x dV = b V x_centroid (first moment; exact since x is in the FE
    space)."""
    points, tets = mesh(order, size=(2.0, 1.0, 0.5), divisions=(2, 2, 2), perturb=0.2)
    volumes = tet_volumes(points, tets)
    b = np.array([1.0, -2.0, 9.81])
    F = body_force_load(points, tets, b).reshape(-1, 3)
    assert np.allclose(F.sum(axis=0), volumes.sum() * b, rtol=ROUNDOFF_RTOL)
    centroid = points[tets[:, :4]].mean(axis=1)
    assert np.allclose(F.T @ points, np.outer(b, volumes @ centroid), rtol=ROUNDOFF_RTOL)
    per_element = np.outer(np.arange(len(tets)) + 1.0, b)
    F = body_force_load(points, tets, per_element).reshape(-1, 3)
    assert np.allclose(F.sum(axis=0), volumes @ per_element, rtol=ROUNDOFF_RTOL)


@pytest.mark.parametrize("order", ORDERS)
def test_surface_traction_load_totals_and_first_moment(order):
    """Consistent tractions on the box boundary sum to A t, and sum_i F_i x_i = int t x dA
    = t A x_centroid on every flat face (exact: x is linear, hence in the P1/P2 trace space)."""
    points, tets = mesh(order, size=(2.0, 1.0, 0.5), divisions=(2, 2, 2), perturb=0.2)
    faces, _ = boundary_faces(tets)
    x = points[faces[:, :3]]
    areas = 0.5 * np.linalg.norm(np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), axis=1)
    t = np.array([3.0, -1.0, 0.5])
    F = surface_traction_load(points, faces, t).reshape(-1, 3)
    assert np.isclose(areas.sum(), 2 * (2.0 * 1.0 + 2.0 * 0.5 + 1.0 * 0.5), rtol=ROUNDOFF_RTOL)
    assert np.allclose(F.sum(axis=0), areas.sum() * t, rtol=ROUNDOFF_RTOL)
    assert np.allclose(F.T @ points, np.outer(t, areas @ x.mean(axis=1)), rtol=ROUNDOFF_RTOL)
    if order == 2:
        assert np.all(F[np.unique(faces[:, :3])] == 0)   # P2 corner nodes carry no uniform traction


# --------------------------------------------------------------------------------------------
# 5. scaling


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("scale", [1e3, 1e-3])
def test_stiffness_scales_linearly_with_length(order, scale):
    """3D elasticity: K ~ E * length (B ~ 1/L, V ~ L^3), so K(s x) = s K(x); stresses of the
    scaled displacement s u are unchanged; body loads scale by s^3 and traction loads by s^2
    (libigl-style mesh rescaling invariance, STYLE.md)."""
    points, tets = mesh(order, divisions=(2, 1, 1), perturb=0.0)
    K = tet_stiffness(points, tets, YOUNGS, NU)
    Ks = tet_stiffness(scale * points, tets, YOUNGS, NU)
    assert sp.linalg.norm(Ks - scale * K) <= ROUNDOFF_RTOL * sp.linalg.norm(Ks)
    u = np.random.default_rng(1).normal(size=K.shape[0])
    s0, _ = tet_stresses(points, tets, u, YOUNGS, NU)
    s1, _ = tet_stresses(scale * points, tets, scale * u, YOUNGS, NU)
    assert np.allclose(s1, s0, rtol=ROUNDOFF_RTOL, atol=ROUNDOFF_RTOL * np.abs(s0).max())
    b = np.array([0.0, 0.0, -1.0])
    assert np.allclose(body_force_load(scale * points, tets, b), scale**3 * body_force_load(points, tets, b),
                       rtol=ROUNDOFF_RTOL, atol=0)
    faces, _ = boundary_faces(tets)
    assert np.allclose(surface_traction_load(scale * points, faces, b),
                       scale**2 * surface_traction_load(points, faces, b), rtol=ROUNDOFF_RTOL, atol=0)


def test_youngs_modulus_per_element_is_linear():
    """K_e is linear in the element's E (the SIMP derivative dK_e/dE_e = K_e(E = 1))."""
    points, tets = mesh(2, divisions=(1, 1, 1))
    E = np.linspace(1.0, 6.0, len(tets)) * YOUNGS
    K1 = tet_element_stiffness(points, tets, 1.0, NU)
    assert np.allclose(tet_element_stiffness(points, tets, E, NU), E[:, None, None] * K1, rtol=ROUNDOFF_RTOL)


# --------------------------------------------------------------------------------------------
# 6. boundary faces and meshes


@pytest.mark.parametrize("order", ORDERS)
def test_boundary_faces_outward_and_closed(order):
    """The boundary of a box is closed: sum of area-weighted normals is 0 (divergence theorem);
    every normal points away from its owner's centroid; the faces cover the 6 box sides, 2 triangles
    per cube face; P2 mid-edge nodes sit on their face edges in (a,b), (b,c), (c,a) order."""
    size, divisions = (2.0, 1.0, 0.5), (3, 2, 2)
    points, tets = mesh(order, size=size, divisions=divisions)
    faces, owner = boundary_faces(tets)
    nx, ny, nz = divisions
    assert faces.shape == (4 * (nx * ny + ny * nz + nx * nz), 3 if order == 1 else 6)
    x = points[faces[:, :3]]
    area_normals = 0.5 * np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
    assert np.linalg.norm(area_normals.sum(axis=0)) < ROUNDOFF_RTOL * np.abs(area_normals).sum()
    away = x.mean(axis=1) - points[tets[owner, :4]].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", area_normals, away) > 0)
    # divergence theorem on x: (1/3) sum (x_c . n) A = V
    volume = np.einsum("ij,ij->", x.mean(axis=1), area_normals) / 3.0
    assert np.isclose(volume, np.prod(size), rtol=ROUNDOFF_RTOL)
    if order == 2:
        mids = 0.5 * (x + np.roll(x, -1, axis=1))                     # (a,b), (b,c), (c,a)
        assert np.allclose(points[faces[:, 3:]], mids)


def test_p2_tets_shares_mid_edge_nodes():
    """Euler count for a box: each unique edge gets one node; corners unchanged; mid nodes at
    midpoints in tetra10 order; volumes of P1 and P2 agree and sum to the box volume."""
    points, tets = box_tet_mesh((1.0, 2.0, 3.0), (2, 2, 2))
    points10, tets10 = p2_tets(points, tets)
    edges = np.unique(np.sort(tets[:, TET10_EDGES].reshape(-1, 2), axis=1), axis=0)
    assert len(points10) == len(points) + len(edges)
    assert np.array_equal(tets10[:, :4], tets)
    assert np.allclose(points10[tets10[:, 4:]],
                       0.5 * (points[tets[:, TET10_EDGES[:, 0]]] + points[tets[:, TET10_EDGES[:, 1]]]))
    assert np.allclose(tet_volumes(points10, tets10), tet_volumes(points, tets))
    assert np.isclose(tet_volumes(points, tets).sum(), 6.0, rtol=ROUNDOFF_RTOL)


def test_elasticity_matrix_isotropic():
    """C inverted gives the compliance of Hooke's law: e_xx = (s_xx - nu (s_yy + s_zz)) / E,
    gamma = s / G (engineering shear)."""
    S = np.linalg.inv(elasticity_matrix(YOUNGS, NU))
    expected = np.zeros((6, 6))
    expected[:3, :3] = -NU / YOUNGS
    expected[range(3), range(3)] = 1.0 / YOUNGS
    expected[range(3, 6), range(3, 6)] = 2 * (1 + NU) / YOUNGS
    assert np.allclose(S, expected, rtol=ROUNDOFF_RTOL, atol=0)
    # agrees with the tensor form sigma = lam tr(eps) I + 2 mu eps
    eps = voigt_to_tensor(np.array([1.0, 2.0, -1.0, 0.5, 0.25, -0.3]))
    lam = YOUNGS * NU / ((1 + NU) * (1 - 2 * NU))
    mu = YOUNGS / (2 * (1 + NU))
    sigma = lam * np.trace(eps) * np.eye(3) + 2 * mu * eps
    engineering = np.array([eps[0, 0], eps[1, 1], eps[2, 2], 2 * eps[1, 2], 2 * eps[0, 2], 2 * eps[0, 1]])
    assert np.allclose(voigt_to_tensor(elasticity_matrix(YOUNGS, NU) @ engineering), sigma, rtol=ROUNDOFF_RTOL)


def test_bad_input_raises_input_error():
    """Inverted tets, curved P2 edges and impossible Poisson ratios are refused clearly."""
    points, tets = box_tet_mesh((1.0, 1.0, 1.0), (1, 1, 1))
    with pytest.raises(InputError, match="inverted"):
        tet_stiffness(points, tets[:, [0, 2, 1, 3]], YOUNGS, NU)
    points10, tets10 = p2_tets(points, tets)
    bent = points10.copy()
    bent[tets10[0, 4]] += 0.1
    with pytest.raises(InputError, match="straight"):
        tet_stiffness(bent, tets10, YOUNGS, NU)
    with pytest.raises(InputError, match="poisson"):
        elasticity_matrix(YOUNGS, 0.5)
    with pytest.raises(InputError, match="shape"):
        tet_stiffness(points, tets[:, :3], YOUNGS, NU)


# --------------------------------------------------------------------------------------------
# 7. kernels against the numpy reference
# tet.py computes element matrices and stresses in per-element numba kernels (the stiffness via
# the quadrature factored through the barycentric gradients). Below is the vectorized numpy
# formulation they replaced: 4-point quadrature of the shape-function gradients, K from the
# outer products. Agreement to round-off checks the kernels independently.
# The comparison is conftest.assert_rel_close, to KERNEL_RTOL per element.


def _reference_gradients(points, tets, bary):
    """(m, q, k, 3) shape-function gradients at ``bary`` and volumes (m,), numpy."""
    k = tets.shape[1]
    x = points[tets[:, :4]]
    J = np.transpose(x[:, 1:] - x[:, :1], (0, 2, 1))
    grad_L = np.empty((len(tets), 4, 3))
    grad_L[:, 1:] = np.linalg.inv(J)
    grad_L[:, 0] = -grad_L[:, 1:].sum(axis=1)
    q = bary.shape[0]
    dN = np.zeros((q, k, 4))
    if k == 4:
        dN[:] = np.eye(4)
    else:
        dN[:, np.arange(4), np.arange(4)] = 4.0 * bary - 1.0
        i, j = TET10_EDGES[:, 0], TET10_EDGES[:, 1]
        dN[:, 4 + np.arange(6), i] = 4.0 * bary[:, j]
        dN[:, 4 + np.arange(6), j] = 4.0 * bary[:, i]
    return np.einsum("qac,mci->mqai", dN, grad_L), np.linalg.det(J) / 6.0


def _reference_stiffness(points, tets, E, nu):
    m, k = tets.shape
    lam = nu / ((1 + nu) * (1 - 2 * nu))
    mu = 1.0 / (2 * (1 + nu))
    bary, weights = QUADRATURE[k]
    G, volumes = _reference_gradients(points, tets, bary)
    wG = G * (weights[None, :, None, None] * volumes[:, None, None, None])
    outer = np.matmul(wG.reshape(m, -1, 3 * k).transpose(0, 2, 1), G.reshape(m, -1, 3 * k)).reshape(m, k, 3, k, 3)
    dots = np.einsum("maibi->mab", outer)
    K = mu * outer.transpose(0, 1, 4, 3, 2) + lam * outer
    K[:, :, np.arange(3), :, np.arange(3)] += mu * dots[None]
    return (K * E[:, None, None, None, None]).reshape(m, 3 * k, 3 * k)


def _reference_stresses(points, tets, u, E, nu, bary):
    G, volumes = _reference_gradients(points, tets, bary)
    grad_u = np.einsum("mqai,maj->mqji", G, u.reshape(-1, 3)[tets])
    strain = np.stack([grad_u[..., 0, 0], grad_u[..., 1, 1], grad_u[..., 2, 2],
                       grad_u[..., 1, 2] + grad_u[..., 2, 1], grad_u[..., 0, 2] + grad_u[..., 2, 0],
                       grad_u[..., 0, 1] + grad_u[..., 1, 0]], axis=-1)
    return np.einsum("ij,mqj->mqi", elasticity_matrix(1.0, nu), strain) * E[:, None, None], volumes


def _reference_nodal(points, tets, u, E, nu):
    k = tets.shape[1]
    corners = np.eye(4)
    bary = corners if k == 4 else np.concatenate([corners, 0.5 * (corners[TET10_EDGES[:, 0]] + corners[TET10_EDGES[:, 1]])])
    sigma, volumes = _reference_stresses(points, tets, u, E, nu, bary)
    n = len(points)
    total = np.bincount(tets.ravel(), weights=np.repeat(volumes, k), minlength=n)
    out = np.stack([np.bincount(tets.ravel(), weights=(sigma[..., c] * volumes[:, None]).ravel(), minlength=n)
                    for c in range(6)], axis=1)
    used = total > 0
    out[used] /= total[used, None]
    return out


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("seed", [0, 1])
def test_kernels_match_numpy_reference(order, seed):
    """Element matrices, quadrature-point stresses and nodal stresses of the kernels equal the
    numpy reference to 1e-12 relative on a randomly perturbed, rotated mesh of 270 tets (more
    than one kernel chunk) with per-element Young's modulus; the matrices are exactly symmetric."""
    rng = np.random.default_rng(seed)
    points, tets = mesh(1, size=(2.0, 1.0, 1.5), divisions=(5, 3, 3), perturb=0.3, seed=seed)
    Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    Q[:, 0] *= np.sign(np.linalg.det(Q))                                # a rotation keeps orientation
    points = 3.0 * points @ Q.T
    if order == 2:
        points, tets = p2_tets(points, tets)
    E = rng.uniform(1.0, 5.0, len(tets)) * YOUNGS
    nu = 0.27
    K = tet_element_stiffness(points, tets, E, nu)
    assert_rel_close(K, _reference_stiffness(points, tets, E, nu))
    assert np.array_equal(K, np.swapaxes(K, 1, 2))
    u = rng.normal(size=3 * len(points)) * 1e-3
    sigma, positions = tet_stresses(points, tets, u, E, nu)
    bary = QUADRATURE[tets.shape[1]][0]
    assert_rel_close(sigma, _reference_stresses(points, tets, u, E, nu, bary)[0])
    assert_rel_close(positions, np.einsum("qc,mci->mqi", bary, points[tets[:, :4]]))
    nodal = nodal_stresses(points, tets, u, E, nu)
    reference = _reference_nodal(points, tets, u, E, nu)
    assert np.abs(nodal - reference).max() <= KERNEL_RTOL * np.abs(reference).max()


def test_stresses_reject_invalid_tets_and_indices():
    """The stress kernels apply the stiffness checks: inverted tets and curved P2 edges raise
    InputError; so do node indices outside the point array."""
    points, tets = box_tet_mesh((1.0, 1.0, 1.0), (1, 1, 1))
    u = np.zeros(3 * len(points))
    with pytest.raises(InputError, match="inverted.*first: tet 0"):
        tet_stresses(points, tets[:, [0, 2, 1, 3]], u, YOUNGS, NU)
    with pytest.raises(InputError, match="inverted"):
        nodal_stresses(points, tets[:, [0, 2, 1, 3]], u, YOUNGS, NU)
    points10, tets10 = p2_tets(points, tets)
    bent = points10.copy()
    bent[tets10[0, 4]] += 0.1
    with pytest.raises(InputError, match="straight"):
        tet_stresses(bent, tets10, np.zeros(3 * len(bent)), YOUNGS, NU)
    with pytest.raises(InputError, match="straight"):
        body_force_load(bent, tets10, [0.0, 0.0, -1.0])
    with pytest.raises(InputError, match="indices"):
        tet_element_stiffness(points, tets + len(points), YOUNGS, NU)
    assert tet_element_stiffness(points10, tets10[:0], YOUNGS, NU).shape == (0, 30, 30)
