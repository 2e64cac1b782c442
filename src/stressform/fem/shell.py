"""Flat three-node shell triangle: membrane + DKT Kirchhoff plate, 6 DOFs per node in global axes.

Paper 003 section 3 and appendices A/B: a facet shell is a plane-stress membrane (stiffness
proportional to the thickness t, eqs. 21-24) plus a Kirchhoff plate (proportional to t**3, eqs.
18-20, 25-26), rotated from the element frame to global axes. Hence ``K_e(t) = t*Km + t**3*Kb`` and
the closed-form ``dK_e/dt = Km + 3 t**2 Kb`` (appendix B).

Membranes (``membrane=`` keyword):

* ``"andes"`` (default, kept because it is the more accurate one: on an 8x8 quarter of the
  Scordelis-Lo roof it is 0.3 % off the reference where CST+DKT is 12 % off, and it is
  energy-exact for in-plane bending of rectangles) -- the ANDES "optimal" membrane triangle OPT
  with true drilling freedoms (Felippa, CMAME 192, 2003), derived here in two parts: a basic
  stiffness from a constant stress field working on Allman-type edge displacements (normal
  displacement quadratic along each edge, set by the corner drilling rotations, weight
  ``OPT_ALPHA_B``) and a higher-order stiffness on the deviatoric corner rotations (nodal drilling
  rotation minus the element's mean rotation) through edge natural strains with the nine OPT
  coefficients. Caveat for loads: with this membrane a uniform in-plane edge traction ``tau`` is
  only consistent with nodal drilling moments ``-+ OPT_ALPHA_B * t * l**2 * (n . tau) / 12`` at the
  start/end node of each edge segment (outward normal n); they cancel between equal interior
  segments but not at the ends of a loaded edge, where translation-only nodal forces leave a
  local stress error that does not shrink with the mesh (about 25 % in the corner elements of a
  tension strip). Supports with ``rz`` fixed take such moments as reactions.
* ``"cst"`` -- the paper's constant-strain triangle (eqs. 21-23) plus a drilling penalty that ties
  each nodal rotation about the normal to the element's in-plane rotation
  ``omega = (dv/dx - du/dy)/2``, with weight ``CST_DRILL_PENALTY * G * A`` per unit thickness.

Both membranes keep all six rigid-body motions in the null space (a rigid rotation has every
nodal drilling rotation equal to omega) and make coplanar meshes non-singular.

Bending is the Batoz-Bathe-Ho discrete Kirchhoff triangle (DKT): the rotations of the normal are
quadratic over the 6-node triangle, with Kirchhoff constraints at corners and edge midpoints
eliminating the midpoint values; its curvatures are linear, so the 3-point rule is exact.

Conventions. Element frame rows ``R = [e1, e2, e3]``: e1 along edge 0->1, e3 the unit normal by
the right-hand rule on ``F``'s vertex order, e2 = e3 x e1. Element DOFs ``node_dofs(F, 6)`` =
``[ux, uy, uz, rx, ry, rz]`` per node in global axes (rotations are right-handed rotation vectors,
radians). At height z along e3 the in-plane displacement is ``u + z*(ry, -rx)`` (local axes), so
the strain is ``eps(z) = eps_m + z*kappa`` with ``kappa = -[w_xx, w_yy, 2 w_xy]``; a positive
bending moment ``M = D_b kappa`` stretches the top side (z = +t/2, the e3 side).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from .assembly import AssemblyPattern, node_dofs
from .stress import von_mises

#: Default membrane; see the module docstring for why.
DEFAULT_MEMBRANE = "andes"

#: Drilling penalty of the CST variant as a fraction of G*t*A: gives the otherwise zero-energy
#: drilling modes of coplanar elements a stiffness only ~1e3 below the membrane shear terms (well
#: conditioned), while the Scordelis-Lo deflection moves by < 0.03 % between 1e-4 and 1e-3.
CST_DRILL_PENALTY = 1e-3

#: Weight of the Allman-type quadratic edge displacement in the OPT basic stiffness (Felippa 2003).
OPT_ALPHA_B = 1.5
#: The nine higher-order coefficients beta_1..beta_9 of the OPT membrane (Felippa 2003).
OPT_BETAS = (1.0, 2.0, 1.0, 0.0, 1.0, -1.0, -1.0, -1.0, -2.0)
#: Lower bound on the OPT higher-order scaling beta_0 = (1 - 4 nu**2)/2, which vanishes at nu = 1/2;
#: it keeps the drilling modes stiff for nearly incompressible materials (Felippa 2003).
OPT_BETA0_MIN = 0.01
#: Weight of the higher-order stiffness, K_h = OPT_HIGHER_ORDER_WEIGHT * beta_0 * (...): fixed here by
#: the OPT design condition that a rectangle of two triangles in pure in-plane bending stores the
#: exact energy for every aspect ratio and Poisson ratio (checked in tests/test_shell.py).
OPT_HIGHER_ORDER_WEIGHT = 9.0 / 4.0

#: A triangle whose area is below this fraction of its longest edge squared has no frame.
DEGENERATE_AREA = 1e-12

#: Interior 3-point rule on the triangle (barycentric points, weights sum to 1): exact for
#: quadratics, i.e. for the DKT bending integrand (linear curvatures squared).
QUAD_POINTS = np.array([[2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]])
QUAD_WEIGHTS = np.full(3, 1 / 3)

# Local element DOF indices (18 per element, node-major [u, v, w, rx, ry, rz] in the element frame).
_MEMBRANE_DOFS = np.array([6 * a + k for a in range(3) for k in (0, 1, 5)])  # u, v, drilling rz
_BENDING_DOFS = np.array([6 * a + k for a in range(3) for k in (2, 3, 4)])   # w, rx, ry
_EDGES = ((0, 1), (1, 2), (2, 0))  # edge k joins corners _EDGES[k]; midside node 3 + k


def element_frames(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Element frames, local 2D vertex coordinates and areas.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions (m).
    F : (m, 3) int64
        Triangles.

    Returns
    -------
    R : (m, 3, 3) float64
        Rows e1, e2, e3: e1 along edge 0->1, e3 the unit normal (right-hand rule on F's vertex
        order), e2 = e3 x e1. Local components of a global vector ``a`` are ``R @ a``.
    xy : (m, 3, 2) float64
        Vertex coordinates in the element plane, vertex 0 at the origin, counter-clockwise (m).
    area : (m,) float64
        Triangle areas (m^2).

    Raises
    ------
    InputError
        If a triangle is degenerate (area below ``DEGENERATE_AREA`` times its longest edge squared).
    """
    X = np.asarray(V, dtype=np.float64)[np.asarray(F, dtype=np.int64)]
    d1, d2 = X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]
    normal = np.cross(d1, d2)
    twice_area = np.linalg.norm(normal, axis=1)
    longest = np.max(np.linalg.norm(X - X[:, [1, 2, 0]], axis=2), axis=1)
    degenerate = np.nonzero(twice_area <= 2.0 * DEGENERATE_AREA * longest**2)[0]
    if degenerate.size:
        raise InputError(f"shell mesh: {degenerate.size} degenerate triangle(s), first is element "
                         f"{degenerate[0]}; remove zero-area faces before analysis")
    e1 = d1 / np.linalg.norm(d1, axis=1)[:, None]
    e3 = normal / twice_area[:, None]
    e2 = np.cross(e3, e1)
    R = np.stack([e1, e2, e3], axis=1)
    xy = np.einsum("mij,maj->mai", R[:, :2], X - X[:, :1])
    return R, xy, 0.5 * twice_area


def _per_element(value, m: int) -> np.ndarray:
    """Broadcast a scalar or (m,) parameter to (m,) float64."""
    return np.broadcast_to(np.asarray(value, dtype=np.float64), (m,)).astype(np.float64)


def _plane_stress_matrix(youngs_modulus: np.ndarray, poisson_ratio: np.ndarray) -> np.ndarray:
    """Plane-stress elasticity (m, 3, 3) for [e_xx, e_yy, g_xy], paper 003 eq. 21 (Pa)."""
    E, nu = youngs_modulus, poisson_ratio
    D = np.zeros(E.shape + (3, 3))
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 0, 1] = D[:, 1, 0] = nu
    D[:, 2, 2] = 0.5 * (1.0 - nu)
    return D * (E / (1.0 - nu**2))[:, None, None]


def _barycentric_gradients(xy: np.ndarray, area: np.ndarray) -> np.ndarray:
    """Gradients (m, 3, 2) of the barycentric coordinates L_a, paper 003 eq. 14 ((b_a, c_a)/2A)."""
    x, y = xy[..., 0], xy[..., 1]
    j, k = [1, 2, 0], [2, 0, 1]
    b = y[:, j] - y[:, k]
    c = x[:, k] - x[:, j]
    return np.stack([b, c], axis=-1) / (2.0 * area)[:, None, None]


def _cst_strain(grad: np.ndarray) -> np.ndarray:
    """CST strain operator (m, 3, 9) on membrane DOFs [u, v, rz] per node, paper 003 eq. 22."""
    m = grad.shape[0]
    B = np.zeros((m, 3, 3, 3))
    B[:, 0, :, 0] = grad[..., 0]
    B[:, 1, :, 1] = grad[..., 1]
    B[:, 2, :, 0] = grad[..., 1]
    B[:, 2, :, 1] = grad[..., 0]
    return B.reshape(m, 3, 9)


def _mean_rotation(grad: np.ndarray) -> np.ndarray:
    """Row (m, 9) giving the CST in-plane rotation omega = (dv/dx - du/dy)/2 from membrane DOFs."""
    m = grad.shape[0]
    w = np.zeros((m, 3, 3))
    w[..., 0] = -0.5 * grad[..., 1]
    w[..., 1] = 0.5 * grad[..., 0]
    return w.reshape(m, 9)


def _edge_geometry(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents (m, 3, 2) and lengths (m, 3) of the edges (0,1), (1,2), (2,0)."""
    d = np.stack([xy[:, j] - xy[:, i] for i, j in _EDGES], axis=1)
    length = np.linalg.norm(d, axis=-1)
    return d / length[..., None], length


def _opt_basic_lumping(xy: np.ndarray, area: np.ndarray, grad: np.ndarray) -> np.ndarray:
    """Lumping matrix (m, 9, 3) of the OPT basic stiffness, per unit thickness (m^2).

    Nodal forces of a constant stress ``s`` working on the element boundary displacement,
    ``f = Lhat @ s``: linear edge displacements give ``A * B_cst^T``; the Allman-type normal
    displacement ``OPT_ALPHA_B * (l/2) xi (1 - xi) (rz_j - rz_i)`` on edge i->j (outward normal n)
    adds ``-+ OPT_ALPHA_B * l**2/12 * [n_x^2, n_y^2, 2 n_x n_y]`` to the rows of rz_i and rz_j.
    """
    m = xy.shape[0]
    L = area[:, None, None] * np.swapaxes(_cst_strain(grad), 1, 2)
    tangent, length = _edge_geometry(xy)
    normal = np.stack([tangent[..., 1], -tangent[..., 0]], axis=-1)
    nn = np.stack([normal[..., 0] ** 2, normal[..., 1] ** 2, 2 * normal[..., 0] * normal[..., 1]], -1)
    row = (OPT_ALPHA_B / 12.0) * length[..., None] ** 2 * nn  # (m, 3 edges, 3)
    for k, (i, j) in enumerate(_EDGES):
        L[:, 3 * i + 2] -= row[:, k]
        L[:, 3 * j + 2] += row[:, k]
    return L.reshape(m, 9, 3)


def _opt_higher_order(xy: np.ndarray, area: np.ndarray, grad: np.ndarray,
                      D: np.ndarray, poisson_ratio: np.ndarray) -> np.ndarray:
    """OPT higher-order membrane stiffness (m, 9, 9) per unit thickness (Pa, Pa*m, Pa*m^2 blocks).

    Deviatoric corner rotations ``rz_i - omega`` set the natural (edge-direction) strains at the
    corners, ``eps_nat(corner c) = Q_c @ (rz - omega)``, interpolated linearly and integrated with
    the 3-point edge-midpoint rule (exact); scaled by ``OPT_HIGHER_ORDER_WEIGHT * beta_0``. Vanishes
    on every linear displacement field with nodal rotations equal to omega, so the patch test is
    unaffected.
    """
    tangent, length = _edge_geometry(xy)
    b1, b2, b3, b4, b5, b6, b7, b8, b9 = OPT_BETAS
    patterns = np.array([[[b1, b2, b3], [b4, b5, b6], [b7, b8, b9]],
                         [[b9, b7, b8], [b3, b1, b2], [b6, b4, b5]],
                         [[b5, b6, b4], [b8, b9, b7], [b2, b3, b1]]])
    # Q (m, corner, edge, rotation); edges (0,1), (1,2), (2,0) are Felippa's 21, 32, 13; row
    # `edge` scaled by 2A / (3 l_edge^2).
    Q = patterns[None] * ((2.0 / 3.0) * area[:, None] / length**2)[:, None, :, None]
    # natural strains s^T eps s along the edges: eps_nat = Nmat @ [e_xx, e_yy, g_xy]
    tx, ty = tangent[..., 0], tangent[..., 1]
    Nmat = np.stack([tx**2, ty**2, tx * ty], axis=-1)
    Te = np.linalg.inv(Nmat)                               # Cartesian from natural strains
    Enat = np.einsum("mki,mkl,mlj->mij", Te, D, Te)
    Q_mid = 0.5 * (Q + Q[:, [1, 2, 0]])                     # edge midpoints (corner c, c+1)
    K_theta = (area / 3.0)[:, None, None] * np.einsum("mpki,mkl,mplj->mij", Q_mid, Enat, Q_mid)
    # deviatoric rotations: T_dev (m, 3, 9) = drilling selector - omega row
    T_dev = -np.repeat(_mean_rotation(grad)[:, None, :], 3, axis=1)
    T_dev[:, [0, 1, 2], [2, 5, 8]] += 1.0
    beta0 = np.maximum(0.5 * (1.0 - 4.0 * poisson_ratio**2), OPT_BETA0_MIN)
    K_h = np.einsum("mki,mkl,mlj->mij", T_dev, K_theta, T_dev)
    return (OPT_HIGHER_ORDER_WEIGHT * beta0)[:, None, None] * K_h


def _membrane(xy, area, D, youngs_modulus, poisson_ratio, membrane):
    """Membrane stiffness per unit thickness (m, 9, 9) and centroid strain operator (m, 3, 9)."""
    grad = _barycentric_gradients(xy, area)
    if membrane == "cst":
        B = _cst_strain(grad)
        K = area[:, None, None] * np.einsum("mki,mkl,mlj->mij", B, D, B)          # eq. 24
        g = -np.repeat(_mean_rotation(grad)[:, None, :], 3, axis=1)
        g[:, [0, 1, 2], [2, 5, 8]] += 1.0                                          # rz_i - omega
        shear_modulus = youngs_modulus / (2.0 * (1.0 + poisson_ratio))
        K = K + (CST_DRILL_PENALTY * shear_modulus * area)[:, None, None] * np.einsum("mki,mkj->mij", g, g)
        return K, B
    if membrane == "andes":
        L = _opt_basic_lumping(xy, area, grad)
        K = np.einsum("mik,mkl,mjl->mij", L, D, L) / area[:, None, None]
        K = K + _opt_higher_order(xy, area, grad, D, poisson_ratio)
        # The OPT higher-order strains sum to zero over the corners, so the centroid strain is
        # the basic (mean) strain L^T q / A.
        return K, np.swapaxes(L, 1, 2) / area[:, None, None]
    raise ValueError(f"unknown membrane {membrane!r}; use 'andes' or 'cst'")


def _dkt_curvature(xy: np.ndarray, area: np.ndarray, point: np.ndarray) -> np.ndarray:
    """DKT curvature operator (m, 3, 9) at barycentric ``point`` on bending DOFs [w, rx, ry]/node.

    Normal rotations beta = (ry, -rx) (so that beta = -grad w) are quadratic over the 6-node
    triangle. Corners carry the nodal values; at the midpoint of edge i->j (unit tangent s,
    length l) the Kirchhoff constraints -- tangential beta from the cubic Hermite w along the edge,
    normal beta linear -- give ``beta_mid = -3/(2l) s (w_j - w_i) + (I/2 - 3/4 s s^T)(beta_i + beta_j)``.
    Returns ``kappa = [beta_x,x, beta_y,y, beta_x,y + beta_y,x] = -[w_xx, w_yy, 2 w_xy]``
    (1/m per unit DOF), paper 003 eq. 20.
    """
    m = xy.shape[0]
    tangent, length = _edge_geometry(xy)
    beta = np.zeros((m, 6, 2, 9))
    for a in range(3):
        beta[:, a, 0, 3 * a + 2] = 1.0    # beta_x = ry
        beta[:, a, 1, 3 * a + 1] = -1.0   # beta_y = -rx
    half_minus_ss = 0.5 * np.eye(2) - 0.75 * np.einsum("mki,mkj->mkij", tangent, tangent)
    for k, (i, j) in enumerate(_EDGES):
        mid = np.einsum("mij,mjq->miq", half_minus_ss[:, k], beta[:, i] + beta[:, j])
        dw = (-1.5 / length[:, k])[:, None] * tangent[:, k]
        mid[:, :, 3 * j] += dw
        mid[:, :, 3 * i] -= dw
        beta[:, 3 + k] = mid
    grad = _barycentric_gradients(xy, area)                 # (m, 3, 2)
    Lb = np.asarray(point, dtype=np.float64)
    gN = np.empty((m, 6, 2))
    gN[:, :3] = (4.0 * Lb - 1.0)[None, :, None] * grad
    for k, (i, j) in enumerate(_EDGES):
        gN[:, 3 + k] = 4.0 * (Lb[i] * grad[:, j] + Lb[j] * grad[:, i])
    dbeta = np.einsum("mnd,mncq->mcdq", gN, beta)           # d beta_c / d x_d
    return np.stack([dbeta[:, 0, 0], dbeta[:, 1, 1], dbeta[:, 0, 1] + dbeta[:, 1, 0]], axis=1)


def _dof_rotation_right(B: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``B @ T`` for T = blockdiag(R, ..., R) (18x18): local operator (..., 18) -> global DOFs."""
    m = R.shape[0]
    Bg = np.einsum("mcak,mkj->mcaj", B.reshape(m, B.shape[1], 6, 3), R)
    return Bg.reshape(B.shape)


def _to_global(K: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``T^T K T`` for element matrices (m, 18, 18) in the element frame."""
    m = K.shape[0]
    Kg = np.einsum("mki,makbl,mlj->maibj", R, K.reshape(m, 6, 3, 6, 3), R, optimize=True)
    return Kg.reshape(m, 18, 18)


def _embed(K9: np.ndarray, dofs: np.ndarray) -> np.ndarray:
    """Element matrices (m, 9, 9) on a subset of the 18 local DOFs, zero-padded to (m, 18, 18)."""
    K = np.zeros((K9.shape[0], 18, 18))
    K[:, dofs[:, None], dofs[None, :]] = K9
    return K


def shell_element_stiffness_parts(V: np.ndarray, F: np.ndarray, youngs_modulus, poisson_ratio,
                                  membrane: str = DEFAULT_MEMBRANE) -> tuple[np.ndarray, np.ndarray]:
    """Thickness-free parts of the element stiffness, ``K_e(t) = t*Km + t**3*Kb``.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions (m).
    F : (m, 3) int64
        Triangles.
    youngs_modulus : float or (m,) float64
        Young's modulus (Pa).
    poisson_ratio : float or (m,) float64
        Poisson's ratio.
    membrane : {"andes", "cst"}
        Membrane element (module docstring).

    Returns
    -------
    Km : (m, 18, 18) float64
        Membrane stiffness incl. drilling, per unit thickness (translation block Pa = N/m per m
        of thickness), global axes, DOFs ``node_dofs(F, 6)``; paper 003 eq. 24 (CST variant).
    Kb : (m, 18, 18) float64
        Bending stiffness per unit thickness cubed (translation block Pa/m^2); paper 003 eqs. 18,
        25-26 with D_b / t**3.
    """
    R, xy, area = element_frames(V, F)
    m = len(area)
    E, nu = _per_element(youngs_modulus, m), _per_element(poisson_ratio, m)
    D = _plane_stress_matrix(E, nu)
    Km9, _ = _membrane(xy, area, D, E, nu, membrane)
    Kb9 = np.zeros((m, 9, 9))
    Db = D / 12.0
    for point, weight in zip(QUAD_POINTS, QUAD_WEIGHTS):
        Bk = _dkt_curvature(xy, area, point)
        Kb9 += (weight * area)[:, None, None] * np.einsum("mki,mkl,mlj->mij", Bk, Db, Bk)
    return _to_global(_embed(Km9, _MEMBRANE_DOFS), R), _to_global(_embed(Kb9, _BENDING_DOFS), R)


def shell_element_stiffness(V: np.ndarray, F: np.ndarray, thickness, youngs_modulus, poisson_ratio,
                            membrane: str = DEFAULT_MEMBRANE) -> np.ndarray:
    """Element stiffness matrices (m, 18, 18) in global axes (N/m, N/rad, N*m/rad).

    ``thickness`` is a float or (m,) (m); the other arguments as in
    :func:`shell_element_stiffness_parts`. Paper 003 eq. 4 rotated to global axes.
    """
    Km, Kb = shell_element_stiffness_parts(V, F, youngs_modulus, poisson_ratio, membrane)
    t = _per_element(thickness, Km.shape[0])[:, None, None]
    return t * Km + t**3 * Kb


def shell_element_stiffness_dt(V: np.ndarray, F: np.ndarray, thickness, youngs_modulus, poisson_ratio,
                               membrane: str = DEFAULT_MEMBRANE) -> np.ndarray:
    """Derivative dK_e/dt (m, 18, 18) of each element stiffness w.r.t. its own thickness.

    ``Km + 3 t**2 Kb``, the closed form of paper 003 appendix B (eqs. 24, 26).
    """
    Km, Kb = shell_element_stiffness_parts(V, F, youngs_modulus, poisson_ratio, membrane)
    t = _per_element(thickness, Km.shape[0])[:, None, None]
    return Km + 3.0 * t**2 * Kb


def shell_stiffness(V: np.ndarray, F: np.ndarray, thickness, youngs_modulus, poisson_ratio,
                    membrane: str = DEFAULT_MEMBRANE) -> sp.csr_matrix:
    """Global shell stiffness, CSR (6n, 6n), DOFs ``[ux, uy, uz, rx, ry, rz]`` per vertex."""
    Ke = shell_element_stiffness(V, F, thickness, youngs_modulus, poisson_ratio, membrane)
    return AssemblyPattern(node_dofs(F, 6), 6 * len(V)).matrix(Ke)


def shell_strain_operators(V: np.ndarray, F: np.ndarray, membrane: str = DEFAULT_MEMBRANE
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroid strain operators on global element DOFs, element frame components.

    The strain at height z along e3 is ``Bm @ u_e + z * Bk @ u_e`` with ``u_e = u[node_dofs(F, 6)]``.

    Returns
    -------
    Bm : (m, 3, 18) float64
        Membrane strain [e_xx, e_yy, g_xy] (1/m on translations, 1 on rotations). For the ANDES
        membrane this is the element's mean (basic) strain, which is its centroid value.
    Bk : (m, 3, 18) float64
        Curvature [k_xx, k_yy, 2 k_xy] = -[w_xx, w_yy, 2 w_xy] (1/m^2 on translations, 1/m on
        rotations); positive k_xx stretches the e3 side.
    R : (m, 3, 3) float64
        Element frames (rows e1, e2, e3).
    """
    R, xy, area = element_frames(V, F)
    m = len(area)
    ones = np.ones(m)
    # Strain operators do not depend on the material (OPT's beta_0 only scales higher-order terms).
    _, Bm9 = _membrane(xy, area, _plane_stress_matrix(ones, 0.0 * ones), ones, 0.0 * ones, membrane)
    Bm = np.zeros((m, 3, 18))
    Bm[:, :, _MEMBRANE_DOFS] = Bm9
    Bk = np.zeros((m, 3, 18))
    Bk[:, :, _BENDING_DOFS] = _dkt_curvature(xy, area, np.full(3, 1 / 3))
    return _dof_rotation_right(Bm, R), _dof_rotation_right(Bk, R), R


def shell_stresses(V: np.ndarray, F: np.ndarray, thickness, u: np.ndarray, youngs_modulus,
                   poisson_ratio, membrane: str = DEFAULT_MEMBRANE) -> dict[str, np.ndarray]:
    """Element-centroid stresses and stress resultants of a displacement field.

    Parameters
    ----------
    V, F : (n, 3) float64, (m, 3) int64
        Mesh (m).
    thickness : float or (m,) float64
        Shell thickness (m).
    u : (6n,) float64
        Global displacement vector, ``[ux, uy, uz, rx, ry, rz]`` per vertex (m, rad).
    youngs_modulus, poisson_ratio : float or (m,) float64
        Material (Pa, -).

    Returns
    -------
    dict with
        ``local_top``, ``local_bottom`` : (m, 3) plane stress [s_xx, s_yy, s_xy] in the element
        frame at z = +t/2 (e3 side) and z = -t/2 (Pa);
        ``top``, ``bottom`` : (m, 6) the same in global axes, Voigt [xx, yy, zz, yz, xz, xy] (Pa);
        ``von_mises`` : (m, 2) [top, bottom] (Pa);
        ``membrane_force`` : (m, 3) N = t D eps_m, [N_xx, N_yy, N_xy] (N/m), element frame;
        ``bending_moment`` : (m, 3) M = t**3/12 D kappa, [M_xx, M_yy, M_xy] (N*m/m), element
        frame, positive when the top side is stretched;
        ``frames`` : (m, 3, 3) R.
    """
    Bm, Bk, R = shell_strain_operators(V, F, membrane)
    m = R.shape[0]
    t = _per_element(thickness, m)
    D = _plane_stress_matrix(_per_element(youngs_modulus, m), _per_element(poisson_ratio, m))
    ue = np.asarray(u, dtype=np.float64)[node_dofs(F, 6)]
    eps = np.einsum("mij,mj->mi", Bm, ue)
    kappa = np.einsum("mij,mj->mi", Bk, ue)
    s_mem = np.einsum("mij,mj->mi", D, eps)
    s_bend = np.einsum("mij,mj->mi", D, kappa)
    top = s_mem + 0.5 * t[:, None] * s_bend
    bottom = s_mem - 0.5 * t[:, None] * s_bend

    def to_global(s):
        S = np.zeros((m, 3, 3))
        S[:, 0, 0], S[:, 1, 1] = s[:, 0], s[:, 1]
        S[:, 0, 1] = S[:, 1, 0] = s[:, 2]
        G = np.einsum("mki,mkl,mlj->mij", R, S, R)
        return np.stack([G[:, 0, 0], G[:, 1, 1], G[:, 2, 2], G[:, 1, 2], G[:, 0, 2], G[:, 0, 1]], axis=1)

    top_g, bottom_g = to_global(top), to_global(bottom)
    return {
        "local_top": top,
        "local_bottom": bottom,
        "top": top_g,
        "bottom": bottom_g,
        "von_mises": np.stack([von_mises(top_g), von_mises(bottom_g)], axis=1),
        "membrane_force": t[:, None] * s_mem,
        "bending_moment": (t**3 / 12.0)[:, None] * s_bend,
        "frames": R,
    }
