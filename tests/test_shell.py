"""Flat shell triangle (membrane + DKT plate + drilling): properties, patch tests and benchmarks.

References (cited per test): /work/shared/notes/reference-values.md ("notes"), paper 003 (shell =
membrane + Kirchhoff plate, dK/dt in closed form), Felippa 2003 (OPT membrane), Timoshenko &
Woinowsky-Krieger (plates), Euler-Bernoulli beam theory (strips).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial.transform import Rotation

from stressform.errors import InputError
from stressform.fem import shell
from stressform.fem.assembly import node_dofs
from stressform.fem.shell import (
    OPT_ALPHA_B,
    element_frames,
    shell_element_stiffness,
    shell_element_stiffness_dt,
    shell_element_stiffness_parts,
    shell_stiffness,
    shell_strain_operators,
    shell_stresses,
)
from stressform.geometry.primitives import cylinder_patch_mesh, rectangle_mesh

from conftest import assert_rel_close

MEMBRANES = ("andes", "cst")

#: Round-off level of assembled stiffness algebra (sums of ~1e2 terms of size ||K||): 1e-10.
RIGID_TOL = 1e-10
#: Exact-arithmetic identities (symmetry, invariance, scaling) up to round-off.
IDENTITY_TOL = 1e-10
#: Eigenvalues below this fraction of the largest count as zero (round-off is ~1e-15).
ZERO_EIG = 1e-10
#: dK/dt by central differences with step 1e-4 t: truncation h^2/(3t^2) ~ 3e-9, round-off ~1e-12.
FD_STEP = 1e-4
FD_TOL = 1e-6
#: Patch tests: states the element represents exactly, so only solver round-off remains.
PATCH_TOL = 1e-10
#: Geometry selection tolerance for nodes on lines (m), far below any mesh spacing used here.
GEOM_TOL = 1e-9

SCORDELIS_REF = 0.3024  # notes: MacNeal & Harder 1985


# ----------------------------------------------------------------------------------------- helpers
def _solve(K, f, fixed, prescribed=None):
    """Solve K u = f with DOFs ``fixed`` set to ``prescribed`` (default 0); returns u (ndof,)."""
    ndof = K.shape[0]
    fixed = np.unique(np.asarray(fixed, dtype=np.int64))
    free = np.setdiff1d(np.arange(ndof), fixed)
    u = np.zeros(ndof)
    if prescribed is not None:
        u[fixed] = prescribed[fixed]
    K = sp.csr_matrix(K)
    rhs = f[free] - K[free][:, fixed] @ u[fixed]
    u[free] = spla.spsolve(K[free][:, free].tocsc(), rhs)
    return u


def _dofs(nodes, comps):
    """Global DOF indices of components ``comps`` (0..5) at ``nodes``."""
    nodes = np.asarray(nodes, dtype=np.int64)
    return (6 * nodes[:, None] + np.asarray(comps)[None, :]).ravel()


def _rigid_modes(V, point):
    """The six rigid-body motions (6n, 6): translations, then rotations about ``point``."""
    n = len(V)
    modes = np.zeros((n, 6, 6))
    for k in range(3):
        modes[:, k, k] = 1.0
        axis = np.eye(3)[k]
        modes[:, :3, 3 + k] = np.cross(axis, V - point)
        modes[:, 3 + k, 3 + k] = 1.0
    return modes.reshape(6 * n, 6)


def _assert_six_rigid_modes(K, V, point):
    """The rigid-body motions about ``point`` are in the null space of the dense ``K`` to
    round-off, and ``K`` has exactly six zero eigenvalues (no other zero-energy mode)."""
    r = _rigid_modes(V, point=point)
    residual = np.linalg.norm(K @ r, axis=0) / (np.linalg.norm(K, 2) * np.linalg.norm(r, axis=0))
    assert residual.max() < RIGID_TOL
    eig = np.linalg.eigvalsh(K)
    assert np.sum(eig < ZERO_EIG * eig.max()) == 6


def _area_load(V, F, traction):
    """Consistent nodal load (6n,) of a uniform traction (3,) per unit area: area/3 per node."""
    _, _, area = element_frames(V, F)
    f = np.zeros((len(V), 6))
    np.add.at(f[:, :3], F.ravel(), np.repeat(area / 3.0, 3)[:, None] * np.asarray(traction)[None, :])
    return f.ravel()


def _edge_load(V, nodes, traction, thickness, normal, membrane):
    """Nodal load (6n,) of a uniform in-plane traction (Pa) on a straight edge of a flat mesh.

    ``nodes`` run along the edge counter-clockwise (about ``normal``): translations get
    ``traction * t * l/2`` per segment end; the ANDES membrane also needs the drilling moments
    ``-+ OPT_ALPHA_B t l^2 (n . traction)/12`` of its Allman-type edge displacement (shell.py).
    """
    f = np.zeros((len(V), 6))
    traction, normal = np.asarray(traction, float), np.asarray(normal, float)
    for i, j in zip(nodes[:-1], nodes[1:]):
        d = V[j] - V[i]
        length = np.linalg.norm(d)
        outward = np.cross(d / length, normal)
        f[[i, j], :3] += 0.5 * thickness * length * traction
        if membrane == "andes":
            moment = OPT_ALPHA_B * thickness * length**2 * (outward @ traction) / 12.0
            f[i, 3:] -= moment * normal
            f[j, 3:] += moment * normal
    return f.ravel()


def _tilted_triangle():
    V = np.array([[0.3, -0.2, 0.5], [1.4, 0.1, 0.9], [0.2, 1.1, 1.6]])
    return V, np.array([[0, 1, 2]])


# ------------------------------------------------------------------------ 1. symmetry, null space
@pytest.mark.parametrize("membrane", MEMBRANES)
def test_element_symmetric_with_exactly_six_rigid_modes(membrane):
    """A single element in general 3D orientation: K = K^T, the 6 rigid-body motions (rotations
    about an arbitrary point with consistent nodal rotations) span the null space, and it has no
    other zero-energy mode (rank 12 of 18)."""
    V, F = _tilted_triangle()
    K = shell_element_stiffness(V, F, 0.1, 2.0e11, 0.3, membrane=membrane)[0]
    assert np.abs(K - K.T).max() <= IDENTITY_TOL * np.abs(K).max()
    _assert_six_rigid_modes(K, V, point=np.array([2.0, -1.0, 0.7]))


@pytest.mark.parametrize("membrane", MEMBRANES)
def test_curved_mesh_rigid_modes_and_no_mechanism(membrane):
    """Assembled cylindrical panel (notes: Scordelis-Lo geometry, 3x3): rigid motions in the null
    space to round-off and exactly six zero eigenvalues (no spurious mechanism)."""
    V, F = cylinder_patch_mesh(25.0, 25.0, 40.0, 3, 3)
    K = shell_stiffness(V, F, 0.25, 4.32e8, 0.3, membrane=membrane).toarray()
    _assert_six_rigid_modes(K, V, point=np.array([1.0, 3.0, -2.0]))


@pytest.mark.parametrize("membrane", MEMBRANES)
def test_flat_plate_with_drilling_is_nonsingular(membrane):
    """Coplanar elements: without drilling stiffness every free node's rotation about the normal
    would be a zero-energy mode; with it, a plate clamped on one edge has a positive definite K."""
    V, F = rectangle_mesh(1.0, 1.0, 4, 4)
    K = shell_stiffness(V, F, 0.05, 2.0e11, 0.3, membrane=membrane).toarray()
    clamped = np.nonzero(V[:, 0] < GEOM_TOL)[0]
    free = np.setdiff1d(np.arange(K.shape[0]), _dofs(clamped, range(6)))
    eig = np.linalg.eigvalsh(K[np.ix_(free, free)])
    assert eig.min() > ZERO_EIG * eig.max()


def test_degenerate_triangle_is_rejected():
    """A zero-area (collinear) triangle has no element frame: InputError, not NaNs."""
    V = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]])
    with pytest.raises(InputError, match="degenerate"):
        element_frames(V, np.array([[0, 1, 2]]))


# ------------------------------------------------------------------------------- 2. invariance
@pytest.mark.parametrize("membrane", MEMBRANES)
def test_rotation_invariance(membrane):
    """Rotating the mesh by Q gives K' with T^T K' T = K, T = blockdiag(Q) on every 3-vector of
    DOFs (frame indifference), and rotates the element frames: R' = R Q^T."""
    V, F = cylinder_patch_mesh(25.0, 25.0, 40.0, 3, 2)
    Q = Rotation.from_rotvec([0.4, -1.1, 0.7]).as_matrix()
    K = shell_stiffness(V, F, 0.25, 4.32e8, 0.3, membrane=membrane)
    K_rot = shell_stiffness(V @ Q.T, F, 0.25, 4.32e8, 0.3, membrane=membrane)
    T = sp.kron(sp.eye(2 * len(V)), Q, format="csr")
    diff = (T.T @ K_rot @ T - K).toarray()
    assert np.abs(diff).max() <= IDENTITY_TOL * abs(K).max()
    R, _, _ = element_frames(V, F)
    R_rot, _, _ = element_frames(V @ Q.T, F)
    assert np.allclose(R_rot, R @ Q.T, atol=IDENTITY_TOL)


@pytest.mark.parametrize("membrane", MEMBRANES)
@pytest.mark.parametrize("scale", [1e3, 1e-3])
def test_mesh_scaling(membrane, scale):
    """Scaling the mesh by s with S = diag(s on translations, 1 on rotations): strains are
    invariant under (x, u, theta) -> (s x, s u, theta), energies scale with the area for the
    membrane and as area/s^2 for bending, so Km(sV) = s^2 S^-1 Km S^-1, Kb(sV) = S^-1 Kb S^-1."""
    V, F = cylinder_patch_mesh(25.0, 25.0, 40.0, 2, 2)
    Km, Kb = shell_element_stiffness_parts(V, F, 4.32e8, 0.3, membrane=membrane)
    Km_s, Kb_s = shell_element_stiffness_parts(scale * V, F, 4.32e8, 0.3, membrane=membrane)
    s_inv = np.tile(np.r_[np.full(3, 1.0 / scale), np.ones(3)], 3)
    Sm = s_inv[:, None] * s_inv[None, :]
    assert np.abs(Km_s - scale**2 * Sm * Km).max() <= IDENTITY_TOL * np.abs(Km_s).max()
    assert np.abs(Kb_s - Sm * Kb).max() <= IDENTITY_TOL * np.abs(Kb_s).max()


# ------------------------------------------------------------------------------------ 3. dK/dt
@pytest.mark.parametrize("membrane", MEMBRANES)
def test_stiffness_thickness_derivative(membrane):
    """Paper 003 appendix B: dK_e/dt = Km + 3 t^2 Kb matches central differences of K_e(t) for
    per-element thicknesses on a tiny curved mesh."""
    V, F = cylinder_patch_mesh(25.0, 25.0, 40.0, 2, 2)
    t = np.linspace(0.2, 0.3, len(F))
    E = np.linspace(1.0e9, 2.0e9, len(F))
    dK = shell_element_stiffness_dt(V, F, t, E, 0.3, membrane=membrane)
    h = FD_STEP * t
    Kp = shell_element_stiffness(V, F, t + h, E, 0.3, membrane=membrane)
    Km = shell_element_stiffness(V, F, t - h, E, 0.3, membrane=membrane)
    fd = (Kp - Km) / (2.0 * h)[:, None, None]
    rel = np.linalg.norm(fd - dK, axis=(1, 2)) / np.linalg.norm(dK, axis=(1, 2))
    assert rel.max() < FD_TOL


# ------------------------------------------------------------------------------- 4. patch tests
def _tilted_patch():
    """Distorted flat mesh 2 x 1 in a tilted plane; returns V, F, plane axes A (rows a1, a2, a3),
    in-plane coordinates xy (n, 2) and the boundary node mask."""
    rng = np.random.default_rng(7)
    V2, F = rectangle_mesh(2.0, 1.0, 4, 3)
    boundary = ((V2[:, 0] < GEOM_TOL) | (V2[:, 0] > 2.0 - GEOM_TOL)
                | (V2[:, 1] < GEOM_TOL) | (V2[:, 1] > 1.0 - GEOM_TOL))
    xy = V2[:, :2].copy()
    xy[~boundary] += rng.uniform(-0.08, 0.08, size=(np.sum(~boundary), 2))  # spacing 0.33-0.5
    A = Rotation.from_rotvec([0.3, 0.9, -0.5]).as_matrix().T   # rows: a1, a2, a3 = a1 x a2
    V = np.array([0.5, -1.0, 2.0]) + xy @ A[:2]
    return V, F, A, xy, boundary


@pytest.mark.parametrize("membrane", MEMBRANES)
def test_patch_test_constant_membrane_strain_and_curvature(membrane):
    """Patch test (Irons; paper 003 eqs. 1 and 3): prescribing a linear in-plane displacement,
    a quadratic deflection w (constant curvature) and the matching rotations on the boundary of a
    distorted flat mesh in a tilted plane reproduces the field at the interior nodes and constant
    top/bottom stresses D (eps + -t/2 kappa) in every element, to round-off."""
    V, F, A, xy, boundary = _tilted_patch()
    t, E, nu = 0.1, 7.0e10, 0.3
    G = np.array([[2.0e-3, -1.0e-3], [3.0e-3, -1.5e-3]])   # grad of in-plane displacement
    k = np.array([0.02, -0.01, 0.015])                     # kappa = -[w_xx, w_yy, 2 w_xy]
    x, y = xy[:, 0], xy[:, 1]
    u_plane = np.array([1e-3, -2e-3]) + xy @ G.T
    w = 4e-3 + 1e-3 * x - 2e-3 * y - 0.5 * (k[0] * x**2 + k[1] * y**2 + k[2] * x * y)
    w_x = 1e-3 - k[0] * x - 0.5 * k[2] * y
    w_y = -2e-3 - k[1] * y - 0.5 * k[2] * x
    omega = 0.5 * (G[1, 0] - G[0, 1])
    U = u_plane[:, :1] * A[0] + u_plane[:, 1:] * A[1] + w[:, None] * A[2]
    Theta = w_y[:, None] * A[0] - w_x[:, None] * A[1] + omega * A[2]
    exact = np.hstack([U, Theta]).ravel()

    K = shell_stiffness(V, F, t, E, nu, membrane=membrane)
    u = _solve(K, np.zeros(K.shape[0]), _dofs(np.nonzero(boundary)[0], range(6)), exact)
    assert np.abs(u - exact).max() <= PATCH_TOL * np.abs(exact).max()

    D = E / (1 - nu**2) * np.array([[1, nu, 0], [nu, 1, 0], [0, 0, (1 - nu) / 2]])
    eps = np.array([G[0, 0], G[1, 1], G[0, 1] + G[1, 0]])
    s = shell_stresses(V, F, t, u, E, nu, membrane=membrane)
    for key, z in (("top", 0.5 * t), ("bottom", -0.5 * t)):
        sxx, syy, sxy = D @ (eps + z * k)
        S = A[:2].T @ np.array([[sxx, sxy], [sxy, syy]]) @ A[:2]     # global tensor
        voigt = np.array([S[0, 0], S[1, 1], S[2, 2], S[1, 2], S[0, 2], S[0, 1]])
        assert np.abs(s[key] - voigt).max() <= PATCH_TOL * np.abs(voigt).max()
    np.testing.assert_allclose(s["membrane_force"][:, :2].sum(1), t * (D @ eps)[:2].sum(), rtol=PATCH_TOL)
    np.testing.assert_allclose(s["bending_moment"][:, :2].sum(1), t**3 / 12 * (D @ k)[:2].sum(),
                               rtol=PATCH_TOL)


def test_andes_membrane_pure_bending_energy_exact():
    """Felippa 2003 (OPT design condition): a rectangle of two triangles given the nodal values of
    the exact pure in-plane bending field u = k x y, v = -k (x^2 + nu y^2)/2, rz = -k x stores the
    exact energy E t k^2 b^3 a / 24 for every aspect ratio a/b and Poisson ratio; CST is stiffer."""
    k, t, E, b = 1.0, 1.0, 1.0, 1.0
    for nu in (0.0, 0.3):
        for a in (0.25, 1.0, 4.0, 8.0):
            V, F = rectangle_mesh(a, b, 1, 1, "right")
            x, y = V[:, 0] - a / 2, V[:, 1] - b / 2
            q = np.zeros((len(V), 6))
            q[:, 0], q[:, 1], q[:, 5] = k * x * y, -0.5 * k * (x**2 + nu * y**2), -k * x
            exact = E * t * k**2 * b**3 * a / 24.0
            energies = {}
            for membrane in MEMBRANES:
                K = shell_stiffness(V, F, t, E, nu, membrane=membrane)
                energies[membrane] = 0.5 * q.ravel() @ (K @ q.ravel())
            assert energies["andes"] == pytest.approx(exact, rel=PATCH_TOL)
            assert energies["cst"] > 1.1 * exact


# --------------------------------------------------------------------------- 5. Scordelis-Lo roof
@functools.lru_cache(maxsize=None)
def _scordelis_lo(n: int, membrane: str) -> float:
    """Vertical displacement at the free-edge midpoint of the Scordelis-Lo quarter model, n x n.

    Quarter: angle [0, 40 deg] from the crown (x = 0), y in [0, 25]; diaphragm at y = 25
    (u_x = u_z = r_y = 0), symmetry at y = 0 (u_y = r_x = r_z = 0) and at the crown x = 0
    (u_x = r_y = r_z = 0); self-weight 90 per unit area along -z.
    """
    V, F = cylinder_patch_mesh(25.0, 25.0, 40.0, n, n)
    K = shell_stiffness(V, F, 0.25, 4.32e8, 0.0, membrane=membrane)
    f = _area_load(V, F, (0.0, 0.0, -90.0))
    x, y = V[:, 0], V[:, 1]
    fixed = np.concatenate([
        _dofs(np.nonzero(np.abs(y - 25.0) < GEOM_TOL)[0], [0, 2, 4]),
        _dofs(np.nonzero(np.abs(y) < GEOM_TOL)[0], [1, 3, 5]),
        _dofs(np.nonzero(np.abs(x) < GEOM_TOL)[0], [0, 4, 5]),
    ])
    u = _solve(K, f, fixed)
    free_edge = np.abs(np.arctan2(x, V[:, 2]) - np.deg2rad(40.0)) < GEOM_TOL
    node = np.nonzero(free_edge & (np.abs(y) < GEOM_TOL))[0]
    assert node.size == 1
    return float(u[6 * node[0] + 2])


def test_scordelis_lo_roof():
    """Notes (MacNeal & Harder 1985): free-edge midpoint deflection 0.3024 downward; the default
    (ANDES) shell is within 3 % from 8 x 8 on and within 1 % at 32 x 32 (notes: a Kirchhoff facet
    model converges to about 0.3005, so 1 % is the finest honest tolerance)."""
    for n, tol in ((8, 0.03), (16, 0.03), (32, 0.01)):
        w = _scordelis_lo(n, "andes")
        assert w < 0.0, "the free edge must move down under self-weight"
        assert -w == pytest.approx(SCORDELIS_REF, rel=tol)


def test_scordelis_lo_convergence():
    """Convergence over n = 4, 8, 16, 32 (notes).

    CST+DKT: the error against 0.3024 falls monotonically and matches the published DKT+CST
    normalized values 0.876 (8), 0.959 (16), 0.985 (32) to 0.005. ANDES+DKT converges from above to
    the Kirchhoff facet limit (about 0.3005, notes), so its error against 0.3024 is not monotone at
    the 0.5 % level; instead the increments |w_2n - w_n| fall monotonically at a rate of at least
    3 (second order is 4), the Richardson limit is within 1 % of 0.3024, and ANDES is closer to
    0.3024 than CST at every n >= 8.
    """
    ns = (4, 8, 16, 32)
    w = {m: np.array([-_scordelis_lo(n, m) for n in ns]) for m in MEMBRANES}
    print("\n  n   w_andes  ratio    w_cst    ratio")
    for i, n in enumerate(ns):
        print(f"{n:3d}  {w['andes'][i]:.5f}  {w['andes'][i] / SCORDELIS_REF:.4f}   "
              f"{w['cst'][i]:.5f}  {w['cst'][i] / SCORDELIS_REF:.4f}")
    err_cst = np.abs(w["cst"] / SCORDELIS_REF - 1.0)
    assert np.all(np.diff(err_cst) < 0.0)
    np.testing.assert_allclose(w["cst"][1:] / SCORDELIS_REF, [0.876, 0.959, 0.985], atol=0.005)
    steps = np.abs(np.diff(w["andes"]))
    assert np.all(steps[1:] * 3.0 < steps[:-1])
    limit = w["andes"][-1] + (w["andes"][-1] - w["andes"][-2]) / 3.0   # Richardson, order 2
    assert limit == pytest.approx(SCORDELIS_REF, rel=0.01)
    assert np.all(np.abs(w["andes"][1:] / SCORDELIS_REF - 1.0) < err_cst[1:])


# ----------------------------------------------------------------------------------- 6. plates
@pytest.mark.parametrize("support, reference, dkt_published", [
    ("simply_supported", 0.00406235, 0.997),
    ("clamped", 0.0012653, 1.007),
])
def test_square_plate_uniform_pressure(support, reference, dkt_published):
    """Notes / Timoshenko & Woinowsky-Krieger: square plate a = 1, nu = 0.3, uniform q, centre
    deflection 0.00406235 q a^4/D (w = 0 on the edges, rotations free) and 0.0012653 q a^4/D
    (w and all rotations 0 on the edges); full 16 x 16 mesh within 2 %, and the notes' DKT
    convergence value at 16 x 16 (0.997, 1.007) to 0.002. In-plane u_x, u_y fixed on the edges."""
    t, E, nu, q, n = 0.01, 1.0e9, 0.3, 1.0, 16
    V, F = rectangle_mesh(1.0, 1.0, n, n)
    K = shell_stiffness(V, F, t, E, nu)
    f = _area_load(V, F, (0.0, 0.0, q))
    x, y = V[:, 0], V[:, 1]
    edge = np.nonzero((x < GEOM_TOL) | (x > 1 - GEOM_TOL) | (y < GEOM_TOL) | (y > 1 - GEOM_TOL))[0]
    comps = [0, 1, 2] if support == "simply_supported" else [0, 1, 2, 3, 4, 5]
    u = _solve(K, f, _dofs(edge, comps))
    centre = np.argmin((x - 0.5) ** 2 + (y - 0.5) ** 2)
    D = E * t**3 / (12 * (1 - nu**2))
    ratio = u[6 * centre + 2] / (reference * q / D)
    print(f"\n  {support}: w_centre / reference = {ratio:.5f}")
    assert ratio == pytest.approx(1.0, abs=0.02)
    assert ratio == pytest.approx(dkt_published, abs=0.002)


# --------------------------------------------------------------------------- 7. stress recovery
def _strip(nx=16, ny=4, length=4.0, width=1.0):
    V, F = rectangle_mesh(length, width, nx, ny)
    x, y = V[:, 0], V[:, 1]
    root = np.nonzero(x < GEOM_TOL)[0]
    tip = np.nonzero(x > length - GEOM_TOL)[0]
    tip = tip[np.argsort(y[tip])]                  # counter-clockwise along the tip edge (+z)
    segment = np.diff(y[tip])
    tributary = 0.5 * (np.r_[segment, 0.0] + np.r_[0.0, segment])   # edge length per tip node
    return V, F, root, tip, tributary


@pytest.mark.parametrize("membrane", MEMBRANES)
def test_cantilever_end_moment_bending_stress(membrane):
    """Euler-Bernoulli (nu = 0, so no anticlastic restraint at the clamp): an end moment M on a
    clamped strip of width b gives sigma_xx = +6M/(b t^2) on top (e3 = +z side, tension for a
    moment about +y) and -6M/(b t^2) on the bottom in every element -- DKT represents constant
    curvature exactly, so this holds to round-off, including the clamped region."""
    t, E, nu, M = 0.05, 2.0e11, 0.0, 10.0
    V, F, root, tip, tributary = _strip()
    width = 1.0
    K = shell_stiffness(V, F, t, E, nu, membrane=membrane)
    f = np.zeros(6 * len(V))
    f[6 * tip + 4] = M / width * tributary
    u = _solve(K, f, _dofs(root, range(6)))
    s = shell_stresses(V, F, t, u, E, nu, membrane=membrane)
    sigma = 6.0 * M / (width * t**2)
    expected = np.zeros(6)
    expected[0] = sigma
    assert np.abs(s["top"] - expected).max() <= PATCH_TOL * sigma
    assert np.abs(s["bottom"] + expected).max() <= PATCH_TOL * sigma
    np.testing.assert_allclose(s["von_mises"], sigma, rtol=PATCH_TOL)
    # local components are the same tensor in each element's own frame (e1 along edge 0->1)
    R = s["frames"]
    c, sn = R[:, 0, 0], R[:, 0, 1]
    np.testing.assert_allclose(s["local_top"], sigma * np.c_[c**2, sn**2, -c * sn], atol=PATCH_TOL * sigma)
    np.testing.assert_allclose(s["local_bottom"], -s["local_top"], atol=PATCH_TOL * sigma)


def test_cantilever_end_shear_clamped_region():
    """Euler-Bernoulli (nu = 0): end load P (+z) on a clamped strip; in the elements next to the
    clamp the top stress is -6 M(x_c)/(b t^2), M(x_c) = P (L - x_c) at the centroid, within 1 %
    (measured 0.3 %), bottom the opposite sign; tip deflection P L^3 / (3 E I) within 0.5 %."""
    t, E, nu, P, length, width = 0.05, 2.0e11, 0.0, 5.0, 4.0, 1.0
    V, F, root, tip, tributary = _strip(length=length, width=width)
    K = shell_stiffness(V, F, t, E, nu)
    f = np.zeros(6 * len(V))
    f[6 * tip + 2] = P / width * tributary
    u = _solve(K, f, _dofs(root, range(6)))
    s = shell_stresses(V, F, t, u, E, nu)
    xc = V[F].mean(axis=1)[:, 0]
    near_clamp = xc < length / 16
    expected = -6.0 * P * (length - xc[near_clamp]) / (width * t**2)
    np.testing.assert_allclose(s["top"][near_clamp, 0], expected, rtol=0.01)
    np.testing.assert_allclose(s["bottom"][near_clamp, 0], -expected, rtol=0.01)
    inertia = width * t**3 / 12.0
    assert u[6 * tip + 2].mean() == pytest.approx(P * length**3 / (3 * E * inertia), rel=0.005)


@pytest.mark.parametrize("membrane", MEMBRANES)
def test_membrane_tension_strip(membrane):
    """Uniform tension: end force N on a strip of width b gives s_xx = N/(b t), s_yy = s_xy = 0 and
    N_xx = N/b exactly, top = bottom (nu = 0.3, lateral contraction free). Root: u_x = r_z = 0 (r_z
    is 0 in the exact field), one u_y; out-of-plane DOFs fixed. The ANDES membrane needs the
    drilling end moments of its consistent edge load (shell.py module docstring)."""
    t, E, nu, N = 0.05, 2.0e11, 0.3, 1000.0
    V, F, root, tip, _ = _strip()
    width = 1.0
    K = shell_stiffness(V, F, t, E, nu, membrane=membrane)
    f = _edge_load(V, tip, (N / (width * t), 0.0, 0.0), t, (0.0, 0.0, 1.0), membrane)
    n = len(V)
    fixed = np.concatenate([_dofs(root, [0, 5]), [6 * root[0] + 1], _dofs(np.arange(n), [2, 3, 4])])
    u = _solve(K, f, fixed)
    s = shell_stresses(V, F, t, u, E, nu, membrane=membrane)
    sigma = N / (width * t)
    expected = np.zeros(6)
    expected[0] = sigma
    for key in ("top", "bottom"):
        assert np.abs(s[key] - expected).max() <= PATCH_TOL * sigma
    np.testing.assert_allclose(s["membrane_force"][:, :2].sum(1), N / width, rtol=PATCH_TOL)
    assert np.abs(s["bending_moment"]).max() <= PATCH_TOL * N * t


def test_strain_operators_rigid_motion_and_shapes():
    """Strain operators (m, 3, 18): rigid-body motions give zero membrane strain and curvature
    for both membranes, and the DKT curvature operator does not depend on the membrane."""
    V, F = cylinder_patch_mesh(25.0, 25.0, 40.0, 2, 2)
    r = _rigid_modes(V, point=np.array([3.0, 1.0, 2.0]))
    ue = r[node_dofs(F, 6)]                           # (m, 18, 6)
    Bk_ref = None
    for membrane in MEMBRANES:
        Bm, Bk, R = shell_strain_operators(V, F, membrane=membrane)
        assert Bm.shape == Bk.shape == (len(F), 3, 18) and R.shape == (len(F), 3, 3)
        for B in (Bm, Bk):
            strain = np.einsum("mij,mjk->mik", B, ue)
            scale = np.linalg.norm(B, axis=(1, 2))[:, None] * np.linalg.norm(ue, axis=1)
            assert (np.linalg.norm(strain, axis=1) / scale).max() < RIGID_TOL
        if Bk_ref is not None:
            np.testing.assert_allclose(Bk, Bk_ref)
        Bk_ref = Bk


# ------------------------------------------------------- 8. kernels against the numpy reference
# The element formulas of shell.py run as per-element numba kernels. Below is the vectorized numpy
# derivation they replaced (same equations, written as array algebra over all elements at once);
# it is an independent implementation, so agreement to round-off checks the kernels' indexing,
# frames, drilling/higher-order terms, DKT constraints and the transform to global axes.
# The comparison is conftest.assert_rel_close, to KERNEL_RTOL per element.

_REF_EDGES = ((0, 1), (1, 2), (2, 0))
_REF_MEMBRANE_DOFS = np.array([6 * a + k for a in range(3) for k in (0, 1, 5)])
_REF_BENDING_DOFS = np.array([6 * a + k for a in range(3) for k in (2, 3, 4)])


def _reference_frames(V, F):
    X = np.asarray(V, dtype=np.float64)[np.asarray(F, dtype=np.int64)]
    d1, d2 = X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]
    normal = np.cross(d1, d2)
    twice_area = np.linalg.norm(normal, axis=1)
    e1 = d1 / np.linalg.norm(d1, axis=1)[:, None]
    e3 = normal / twice_area[:, None]
    R = np.stack([e1, np.cross(e3, e1), e3], axis=1)
    xy = np.einsum("mij,maj->mai", R[:, :2], X - X[:, :1])
    return R, xy, 0.5 * twice_area


def _reference_plane_stress(E, nu):
    D = np.zeros(E.shape + (3, 3))
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 0, 1] = D[:, 1, 0] = nu
    D[:, 2, 2] = 0.5 * (1.0 - nu)
    return D * (E / (1.0 - nu**2))[:, None, None]


def _reference_gradients(xy, area):
    x, y = xy[..., 0], xy[..., 1]
    j, k = [1, 2, 0], [2, 0, 1]
    return np.stack([y[:, j] - y[:, k], x[:, k] - x[:, j]], axis=-1) / (2.0 * area)[:, None, None]


def _reference_cst_strain(grad):
    B = np.zeros((grad.shape[0], 3, 3, 3))
    B[:, 0, :, 0] = grad[..., 0]
    B[:, 1, :, 1] = grad[..., 1]
    B[:, 2, :, 0] = grad[..., 1]
    B[:, 2, :, 1] = grad[..., 0]
    return B.reshape(-1, 3, 9)


def _reference_deviatoric(grad):
    """(m, 3, 9): drilling rotation rz_c minus omega = (dv/dx - du/dy)/2."""
    w = np.zeros((grad.shape[0], 3, 3))
    w[..., 0] = -0.5 * grad[..., 1]
    w[..., 1] = 0.5 * grad[..., 0]
    T = -np.repeat(w.reshape(-1, 1, 9), 3, axis=1)
    T[:, [0, 1, 2], [2, 5, 8]] += 1.0
    return T


def _reference_edges(xy):
    d = np.stack([xy[:, j] - xy[:, i] for i, j in _REF_EDGES], axis=1)
    length = np.linalg.norm(d, axis=-1)
    return d / length[..., None], length


def _reference_lumping(xy, area, grad):
    L = area[:, None, None] * np.swapaxes(_reference_cst_strain(grad), 1, 2)
    tangent, length = _reference_edges(xy)
    n = np.stack([tangent[..., 1], -tangent[..., 0]], axis=-1)
    nn = np.stack([n[..., 0] ** 2, n[..., 1] ** 2, 2 * n[..., 0] * n[..., 1]], -1)
    row = (shell.OPT_ALPHA_B / 12.0) * length[..., None] ** 2 * nn
    for k, (i, j) in enumerate(_REF_EDGES):
        L[:, 3 * i + 2] -= row[:, k]
        L[:, 3 * j + 2] += row[:, k]
    return L


def _reference_higher_order(xy, area, grad, D, nu):
    tangent, length = _reference_edges(xy)
    b1, b2, b3, b4, b5, b6, b7, b8, b9 = shell.OPT_BETAS
    patterns = np.array([[[b1, b2, b3], [b4, b5, b6], [b7, b8, b9]],
                         [[b9, b7, b8], [b3, b1, b2], [b6, b4, b5]],
                         [[b5, b6, b4], [b8, b9, b7], [b2, b3, b1]]])
    Q = patterns[None] * ((2.0 / 3.0) * area[:, None] / length**2)[:, None, :, None]
    tx, ty = tangent[..., 0], tangent[..., 1]
    Te = np.linalg.inv(np.stack([tx**2, ty**2, tx * ty], axis=-1))
    Enat = np.einsum("mki,mkl,mlj->mij", Te, D, Te)
    Q_mid = 0.5 * (Q + Q[:, [1, 2, 0]])
    K_theta = (area / 3.0)[:, None, None] * np.einsum("mpki,mkl,mplj->mij", Q_mid, Enat, Q_mid)
    T = _reference_deviatoric(grad)
    beta0 = np.maximum(0.5 * (1.0 - 4.0 * nu**2), shell.OPT_BETA0_MIN)
    return (shell.OPT_HIGHER_ORDER_WEIGHT * beta0)[:, None, None] * np.einsum("mki,mkl,mlj->mij", T, K_theta, T)


def _reference_membrane(xy, area, D, E, nu, membrane):
    grad = _reference_gradients(xy, area)
    if membrane == "cst":
        B = _reference_cst_strain(grad)
        K = area[:, None, None] * np.einsum("mki,mkl,mlj->mij", B, D, B)
        g = _reference_deviatoric(grad)
        G = E / (2.0 * (1.0 + nu))
        K = K + (shell.CST_DRILL_PENALTY * G * area)[:, None, None] * np.einsum("mki,mkj->mij", g, g)
        return K, B
    L = _reference_lumping(xy, area, grad)
    K = np.einsum("mik,mkl,mjl->mij", L, D, L) / area[:, None, None]
    return K + _reference_higher_order(xy, area, grad, D, nu), np.swapaxes(L, 1, 2) / area[:, None, None]


def _reference_curvature(xy, area, point):
    m = xy.shape[0]
    tangent, length = _reference_edges(xy)
    beta = np.zeros((m, 6, 2, 9))
    for a in range(3):
        beta[:, a, 0, 3 * a + 2] = 1.0
        beta[:, a, 1, 3 * a + 1] = -1.0
    H = 0.5 * np.eye(2) - 0.75 * np.einsum("mki,mkj->mkij", tangent, tangent)
    for k, (i, j) in enumerate(_REF_EDGES):
        mid = np.einsum("mij,mjq->miq", H[:, k], beta[:, i] + beta[:, j])
        dw = (-1.5 / length[:, k])[:, None] * tangent[:, k]
        mid[:, :, 3 * j] += dw
        mid[:, :, 3 * i] -= dw
        beta[:, 3 + k] = mid
    grad = _reference_gradients(xy, area)
    Lb = np.asarray(point, dtype=np.float64)
    gN = np.empty((m, 6, 2))
    gN[:, :3] = (4.0 * Lb - 1.0)[None, :, None] * grad
    for k, (i, j) in enumerate(_REF_EDGES):
        gN[:, 3 + k] = 4.0 * (Lb[i] * grad[:, j] + Lb[j] * grad[:, i])
    dbeta = np.einsum("mnd,mncq->mcdq", gN, beta)
    return np.stack([dbeta[:, 0, 0], dbeta[:, 1, 1], dbeta[:, 0, 1] + dbeta[:, 1, 0]], axis=1)


def _reference_to_global(K9, dofs, R):
    m = K9.shape[0]
    K = np.zeros((m, 18, 18))
    K[:, dofs[:, None], dofs[None, :]] = K9
    return np.einsum("mki,makbl,mlj->maibj", R, K.reshape(m, 6, 3, 6, 3), R, optimize=True).reshape(m, 18, 18)


def _reference_rotate_operator(B9, dofs, R):
    m = B9.shape[0]
    B = np.zeros((m, 3, 18))
    B[:, :, dofs] = B9
    return np.einsum("mcak,mkj->mcaj", B.reshape(m, 3, 6, 3), R).reshape(m, 3, 18)


def _reference_parts(V, F, E, nu, membrane):
    R, xy, area = _reference_frames(V, F)
    m = len(area)
    E, nu = np.broadcast_to(E, (m,)).astype(float), np.broadcast_to(nu, (m,)).astype(float)
    D = _reference_plane_stress(E, nu)
    Km9, _ = _reference_membrane(xy, area, D, E, nu, membrane)
    Kb9 = np.zeros((m, 9, 9))
    for point, weight in zip(shell.QUAD_POINTS, shell.QUAD_WEIGHTS):
        Bk = _reference_curvature(xy, area, point)
        Kb9 += (weight * area)[:, None, None] * np.einsum("mki,mkl,mlj->mij", Bk, D / 12.0, Bk)
    return _reference_to_global(Km9, _REF_MEMBRANE_DOFS, R), _reference_to_global(Kb9, _REF_BENDING_DOFS, R)


def _reference_strain_operators(V, F, membrane):
    R, xy, area = _reference_frames(V, F)
    ones = np.ones(len(area))
    _, Bm9 = _reference_membrane(xy, area, _reference_plane_stress(ones, 0 * ones), ones, 0 * ones, membrane)
    Bk9 = _reference_curvature(xy, area, np.full(3, 1 / 3))
    return (_reference_rotate_operator(Bm9, _REF_MEMBRANE_DOFS, R),
            _reference_rotate_operator(Bk9, _REF_BENDING_DOFS, R), R)


def _reference_stresses(V, F, t, u, E, nu, membrane):
    Bm, Bk, R = _reference_strain_operators(V, F, membrane)
    D = _reference_plane_stress(E, nu)
    ue = u[node_dofs(F, 6)]
    s_mem = np.einsum("mij,mj->mi", D, np.einsum("mij,mj->mi", Bm, ue))
    s_bend = np.einsum("mij,mj->mi", D, np.einsum("mij,mj->mi", Bk, ue))
    out = {"local_top": s_mem + 0.5 * t[:, None] * s_bend, "local_bottom": s_mem - 0.5 * t[:, None] * s_bend,
           "membrane_force": t[:, None] * s_mem, "bending_moment": (t**3 / 12.0)[:, None] * s_bend, "frames": R}
    for key in ("top", "bottom"):
        s = out["local_" + key]
        S = np.zeros((len(F), 3, 3))
        S[:, 0, 0], S[:, 1, 1] = s[:, 0], s[:, 1]
        S[:, 0, 1] = S[:, 1, 0] = s[:, 2]
        G = np.einsum("mki,mkl,mlj->mij", R, S, R)
        out[key] = np.stack([G[:, 0, 0], G[:, 1, 1], G[:, 2, 2], G[:, 1, 2], G[:, 0, 2], G[:, 0, 1]], axis=1)
    return out


def _random_curved_mesh(seed):
    """A doubly curved, randomly perturbed and rotated patch of 2 * 13 * 11 = 286 triangles (more
    than one kernel chunk), with random per-element material and thickness."""
    rng = np.random.default_rng(seed)
    V, F = cylinder_patch_mesh(3.0, 2.0, 50.0, 13, 11)
    V = V + 0.02 * rng.normal(size=V.shape)
    V[:, 1] += 0.1 * V[:, 0] ** 2
    V = V @ Rotation.from_rotvec(rng.normal(size=3)).as_matrix().T
    m = len(F)
    return V, F, rng.uniform(0.005, 0.05, m), rng.uniform(1e9, 2e11, m), rng.uniform(0.0, 0.49, m)


@pytest.mark.parametrize("membrane", MEMBRANES)
@pytest.mark.parametrize("seed", [0, 1])
def test_kernels_match_numpy_reference(membrane, seed):
    """Numba kernels equal the vectorized numpy derivation to 1e-12 relative on random curved
    meshes with per-element t, E, nu: Km, Kb, K_e = t Km + t^3 Kb, dK_e/dt, strain operators,
    stresses, frames. The kernel matrices are exactly symmetric."""
    V, F, t, E, nu = _random_curved_mesh(seed)
    Km_ref, Kb_ref = _reference_parts(V, F, E, nu, membrane)
    Km, Kb = shell_element_stiffness_parts(V, F, E, nu, membrane=membrane)
    assert_rel_close(Km, Km_ref)
    assert_rel_close(Kb, Kb_ref)
    tt = t[:, None, None]
    assert_rel_close(shell_element_stiffness(V, F, t, E, nu, membrane=membrane), tt * Km_ref + tt**3 * Kb_ref)
    assert_rel_close(shell_element_stiffness_dt(V, F, t, E, nu, membrane=membrane), Km_ref + 3 * tt**2 * Kb_ref)
    for K in (Km, Kb):
        assert np.array_equal(K, np.swapaxes(K, 1, 2))
    for actual, reference in zip(shell_strain_operators(V, F, membrane), _reference_strain_operators(V, F, membrane)):
        assert_rel_close(actual, reference)
    u = np.random.default_rng(seed + 10).normal(size=6 * len(V)) * 1e-3
    s = shell_stresses(V, F, t, u, E, nu, membrane=membrane)
    s_ref = _reference_stresses(V, F, t, u, E, nu, membrane)
    for key, reference in s_ref.items():
        assert_rel_close(s[key], reference)
    R, xy, area = element_frames(V, F)
    for actual, reference in zip((R, xy, area[:, None]), _reference_frames(V, F)):
        assert_rel_close(actual, np.reshape(reference, actual.shape))


def test_scalar_and_per_element_parameters_agree():
    """Scalar thickness / material broadcast to every element, the same as (m,) arrays; an empty
    mesh gives empty stacks."""
    V, F, _, _, _ = _random_curved_mesh(3)
    m = len(F)
    K_scalar = shell_element_stiffness(V, F, 0.02, 7e10, 0.3)
    K_array = shell_element_stiffness(V, F, np.full(m, 0.02), np.full(m, 7e10), np.full(m, 0.3))
    assert np.array_equal(K_scalar, K_array)
    assert shell_element_stiffness(V, F[:0], 0.02, 7e10, 0.3).shape == (0, 18, 18)
    Km, Kb = shell_element_stiffness_parts(V, F[:0], 7e10, 0.3)
    assert Km.shape == Kb.shape == (0, 18, 18)


def test_degenerate_and_invalid_meshes_rejected_by_every_kernel():
    """A collinear triangle raises InputError (naming the element) from the stiffness, the strain
    operators and the stresses, as from element_frames; so do out-of-range vertex indices; an
    unknown membrane name is a ValueError."""
    V, F = rectangle_mesh(1.0, 1.0, 2, 2)
    V = np.vstack([V, [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]])
    F = np.vstack([F, [[len(V) - 3, len(V) - 2, len(V) - 1]]])
    u = np.zeros(6 * len(V))
    calls = [lambda: shell_element_stiffness(V, F, 0.01, 1e9, 0.3),
             lambda: shell_element_stiffness_parts(V, F, 1e9, 0.3, membrane="cst"),
             lambda: shell_element_stiffness_dt(V, F, 0.01, 1e9, 0.3),
             lambda: shell_strain_operators(V, F),
             lambda: shell_stresses(V, F, 0.01, u, 1e9, 0.3)]
    for call in calls:
        with pytest.raises(InputError, match=f"1 degenerate triangle.*element {len(F) - 1}"):
            call()
    with pytest.raises(InputError, match="indices"):
        shell_element_stiffness(V, np.array([[0, 1, len(V)]]), 0.01, 1e9, 0.3)
    with pytest.raises(ValueError, match="unknown membrane"):
        shell_element_stiffness(V, F[:1], 0.01, 1e9, 0.3, membrane="dkq")
