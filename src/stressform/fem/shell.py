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

Implementation. Every element quantity (frames, stiffness, strain operators, stresses) is computed
by a numba kernel: a parallel loop over chunks of ``KERNEL_CHUNK`` elements, each element in scalar
code on small scratch arrays, written straight into the preallocated output. The per-element
formulas are the ``_*`` helpers below, shared by all kernels; the vectorized numpy derivation they
replaced is kept in tests/test_shell.py as the independent reference they are checked against
(1e-12 relative). Kernels compile on first use and are cached on disk (``cache=True``), so the
compile cost is paid once per install.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit, prange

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

#: Elements per parallel work item of the kernels: scratch arrays are allocated once per chunk.
KERNEL_CHUNK = 256

# Kernel conventions. The 18 local element DOFs are node-major [u, v, w, rx, ry, rz] in the element
# frame; the membrane matrices (9, 9) act on [u, v, rz] per node, the bending ones on [w, rx, ry].
# Edge k joins corners k and (k + 1) % 3 (edges (0,1), (1,2), (2,0)); its DKT midside node is 3 + k.

_MEMBRANE_CODES = {"andes": 0, "cst": 1}
_b1, _b2, _b3, _b4, _b5, _b6, _b7, _b8, _b9 = OPT_BETAS
#: OPT corner patterns P[corner, edge, rotation]; edges (0,1), (1,2), (2,0) are Felippa's 21, 32, 13.
_OPT_PATTERNS = np.array([[[_b1, _b2, _b3], [_b4, _b5, _b6], [_b7, _b8, _b9]],
                          [[_b9, _b7, _b8], [_b3, _b1, _b2], [_b6, _b4, _b5]],
                          [[_b5, _b6, _b4], [_b8, _b9, _b7], [_b2, _b3, _b1]]])

_jit = njit(cache=True, fastmath=False, error_model="numpy")
_jit_parallel = njit(parallel=True, cache=True, fastmath=False, error_model="numpy")


# ------------------------------------------------------------------------------ input handling
def _mesh_arrays(V, F) -> tuple[np.ndarray, np.ndarray]:
    """Contiguous float64 V (n, 3) and int64 F (m, 3) for the kernels, indices checked."""
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise InputError(f"shell mesh: vertices must be (n, 3), got shape {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3:
        raise InputError(f"shell mesh: triangles must be (m, 3) vertex indices, got shape {F.shape}")
    if F.size and (F.min() < 0 or F.max() >= V.shape[0]):
        raise InputError(f"shell mesh: triangle vertex indices must lie in [0, {V.shape[0]}), "
                         f"got [{F.min()}, {F.max()}]")
    return V, F


def _raise_degenerate(status: np.ndarray) -> None:
    """InputError naming the degenerate triangles flagged (non-zero) in ``status``."""
    if status.any():
        bad = np.flatnonzero(status)
        raise InputError(f"shell mesh: {bad.size} degenerate triangle(s), first is element "
                         f"{bad[0]}; remove zero-area faces before analysis")


def _membrane_code(membrane) -> int:
    if isinstance(membrane, str) and membrane in _MEMBRANE_CODES:
        return _MEMBRANE_CODES[membrane]
    raise ValueError(f"unknown membrane {membrane!r}; use 'andes' or 'cst'")


def _per_element(value, m: int) -> np.ndarray:
    """Broadcast a scalar or (m,) parameter to (m,) float64."""
    return np.broadcast_to(np.asarray(value, dtype=np.float64), (m,)).astype(np.float64)


# -------------------------------------------------------------------- per-element formulas (numba)
@_jit
def _frame(V, F, e, R, xy):
    """Frame rows R (3, 3) and local coordinates xy (3, 2) of triangle e; returns its area, or -1.0
    if it is degenerate (area below DEGENERATE_AREA times the longest edge squared)."""
    i0, i1, i2 = F[e, 0], F[e, 1], F[e, 2]
    d1x, d1y, d1z = V[i1, 0] - V[i0, 0], V[i1, 1] - V[i0, 1], V[i1, 2] - V[i0, 2]
    d2x, d2y, d2z = V[i2, 0] - V[i0, 0], V[i2, 1] - V[i0, 1], V[i2, 2] - V[i0, 2]
    nx = d1y * d2z - d1z * d2y
    ny = d1z * d2x - d1x * d2z
    nz = d1x * d2y - d1y * d2x
    twice_area = np.sqrt(nx * nx + ny * ny + nz * nz)
    d3x, d3y, d3z = V[i2, 0] - V[i1, 0], V[i2, 1] - V[i1, 1], V[i2, 2] - V[i1, 2]
    l01 = np.sqrt(d1x * d1x + d1y * d1y + d1z * d1z)
    longest = max(l01, np.sqrt(d3x * d3x + d3y * d3y + d3z * d3z), np.sqrt(d2x * d2x + d2y * d2y + d2z * d2z))
    if twice_area <= 2.0 * DEGENERATE_AREA * longest**2:
        return -1.0
    R[0, 0], R[0, 1], R[0, 2] = d1x / l01, d1y / l01, d1z / l01
    R[2, 0], R[2, 1], R[2, 2] = nx / twice_area, ny / twice_area, nz / twice_area
    R[1, 0] = R[2, 1] * R[0, 2] - R[2, 2] * R[0, 1]
    R[1, 1] = R[2, 2] * R[0, 0] - R[2, 0] * R[0, 2]
    R[1, 2] = R[2, 0] * R[0, 1] - R[2, 1] * R[0, 0]
    xy[0, 0] = 0.0
    xy[0, 1] = 0.0
    for i in range(2):
        xy[1, i] = R[i, 0] * d1x + R[i, 1] * d1y + R[i, 2] * d1z
        xy[2, i] = R[i, 0] * d2x + R[i, 1] * d2y + R[i, 2] * d2z
    return 0.5 * twice_area


@_jit
def _triangle_geometry(xy, area, grad, tangent, length):
    """Barycentric gradients grad (3, 2) = (b_a, c_a)/2A (paper 003 eq. 14), unit edge tangents
    (3, 2) and edge lengths (3,) of the edges (0,1), (1,2), (2,0)."""
    for a in range(3):
        j, k = (a + 1) % 3, (a + 2) % 3
        grad[a, 0] = (xy[j, 1] - xy[k, 1]) / (2.0 * area)
        grad[a, 1] = (xy[k, 0] - xy[j, 0]) / (2.0 * area)
    for k in range(3):
        j = (k + 1) % 3
        dx, dy = xy[j, 0] - xy[k, 0], xy[j, 1] - xy[k, 1]
        length[k] = np.sqrt(dx * dx + dy * dy)
        tangent[k, 0] = dx / length[k]
        tangent[k, 1] = dy / length[k]


@_jit
def _plane_stress(youngs_modulus, poisson_ratio, D):
    """Plane-stress elasticity D (3, 3) for [e_xx, e_yy, g_xy], paper 003 eq. 21 (Pa)."""
    nu = poisson_ratio
    s = youngs_modulus / (1.0 - nu**2)
    for i in range(3):
        for j in range(3):
            D[i, j] = 0.0
    D[0, 0] = s
    D[1, 1] = s
    D[0, 1] = nu * s
    D[1, 0] = nu * s
    D[2, 2] = 0.5 * (1.0 - nu) * s


@_jit
def _cst_strain(grad, B):
    """CST strain operator B (3, 9) on membrane DOFs [u, v, rz] per node, paper 003 eq. 22."""
    B[:, :] = 0.0
    for a in range(3):
        B[0, 3 * a] = grad[a, 0]
        B[1, 3 * a + 1] = grad[a, 1]
        B[2, 3 * a] = grad[a, 1]
        B[2, 3 * a + 1] = grad[a, 0]


@_jit
def _deviatoric_rotations(grad, tw):
    """Deviatoric corner rotations ``T = S - 1 omega^T`` (3, 9) as the row tw (9,) = -omega:
    nodal drilling rotation rz_c (selector S) minus the CST in-plane rotation
    omega = (dv/dx - du/dy)/2 on membrane DOFs [u, v, rz] per node (tw is 0 at the rz DOFs)."""
    for a in range(3):
        tw[3 * a] = 0.5 * grad[a, 1]
        tw[3 * a + 1] = -0.5 * grad[a, 0]
        tw[3 * a + 2] = 0.0


@_jit
def _deviatoric_congruence(tw, M, K, scale):
    """Upper triangle of ``K = scale * T^T M T`` (9, 9), T = S - 1 omega^T from
    :func:`_deviatoric_rotations`, M (3, 3): column q of T is e_b at rz_b and tw[q] * 1 elsewhere."""
    rsum = (M[0, 0] + M[0, 1] + M[0, 2], M[1, 0] + M[1, 1] + M[1, 2], M[2, 0] + M[2, 1] + M[2, 2])
    csum = (M[0, 0] + M[1, 0] + M[2, 0], M[0, 1] + M[1, 1] + M[2, 1], M[0, 2] + M[1, 2] + M[2, 2])
    total = rsum[0] + rsum[1] + rsum[2]
    for p in range(9):
        ap, p_rot = p // 3, p % 3 == 2
        for q in range(p, 9):
            aq, q_rot = q // 3, q % 3 == 2
            if p_rot and q_rot:
                v = M[ap, aq]
            elif p_rot:
                v = rsum[ap] * tw[q]
            elif q_rot:
                v = tw[p] * csum[aq]
            else:
                v = tw[p] * tw[q] * total
            K[p, q] = scale * v


@_jit
def _opt_basic_lumping(area, grad, tangent, length, Lt):
    """Transpose Lt (3, 9) of the lumping matrix L (9, 3) of the OPT basic stiffness, per unit
    thickness (m^2).

    Nodal forces of a constant stress ``s`` working on the element boundary displacement,
    ``f = L @ s``: linear edge displacements give ``A * B_cst^T``; the Allman-type normal
    displacement ``OPT_ALPHA_B * (l/2) xi (1 - xi) (rz_j - rz_i)`` on edge i->j (outward normal n)
    adds ``-+ OPT_ALPHA_B * l**2/12 * [n_x^2, n_y^2, 2 n_x n_y]`` to the rows of rz_i and rz_j.
    """
    _cst_strain(grad, Lt)
    for r in range(3):
        for q in range(9):
            Lt[r, q] *= area
    for k in range(3):
        i, j = k, (k + 1) % 3
        nx, ny = tangent[k, 1], -tangent[k, 0]
        c = (OPT_ALPHA_B / 12.0) * length[k] ** 2
        r0, r1, r2 = c * nx**2, c * ny**2, c * (2.0 * nx * ny)
        Lt[0, 3 * i + 2] -= r0
        Lt[1, 3 * i + 2] -= r1
        Lt[2, 3 * i + 2] -= r2
        Lt[0, 3 * j + 2] += r0
        Lt[1, 3 * j + 2] += r1
        Lt[2, 3 * j + 2] += r2


@_jit
def _inverse3(A, out):
    """Inverse (3, 3) of A by cofactors."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    out[0, 0] = c00 / det
    out[1, 0] = c01 / det
    out[2, 0] = c02 / det
    out[0, 1] = (A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]) / det
    out[1, 1] = (A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]) / det
    out[2, 1] = (A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]) / det
    out[0, 2] = (A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]) / det
    out[1, 2] = (A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]) / det
    out[2, 2] = (A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]) / det


@_jit
def _congruence_upper(A, M, K, scale, MA):
    """Upper triangle of ``K = scale * A^T M A`` for A (3, 9), M (3, 3), K (9, 9); MA (3, 9)
    scratch."""
    for k in range(3):
        for q in range(9):
            MA[k, q] = M[k, 0] * A[0, q] + M[k, 1] * A[1, q] + M[k, 2] * A[2, q]
    for p in range(9):
        for q in range(p, 9):
            K[p, q] = scale * (A[0, p] * MA[0, q] + A[1, p] * MA[1, q] + A[2, p] * MA[2, q])


@_jit
def _membrane_stiffness(membrane, area, grad, tangent, length, D, youngs_modulus, poisson_ratio,
                        K, Lt, tw, MA, work, W3):
    """Membrane stiffness per unit thickness K (9, 9) (full, symmetric) on [u, v, rz] per node.

    ``membrane`` 0 = ANDES OPT (basic L D L^T / A plus higher order), 1 = CST + drilling penalty
    (paper 003 eq. 24). Scratch: Lt, MA (3, 9), tw (9,), work (9, 9), W3 (5, 3, 3).
    """
    _deviatoric_rotations(grad, tw)
    if membrane == 1:
        _cst_strain(grad, Lt)
        _congruence_upper(Lt, D, K, area, MA)                  # A B^T D B
        shear_modulus = youngs_modulus / (2.0 * (1.0 + poisson_ratio))
        for i in range(3):
            for j in range(3):
                W3[0, i, j] = 1.0 if i == j else 0.0
        _deviatoric_congruence(tw, W3[0], work, CST_DRILL_PENALTY * shear_modulus * area)
    else:
        _opt_basic_lumping(area, grad, tangent, length, Lt)
        _congruence_upper(Lt, D, K, 1.0 / area, MA)
        _opt_higher_order(area, tangent, length, D, poisson_ratio, tw, work, W3)
    for p in range(9):
        for q in range(p, 9):
            K[p, q] += work[p, q]
            K[q, p] = K[p, q]


@_jit
def _opt_higher_order(area, tangent, length, D, poisson_ratio, tw, Kh, W3):
    """OPT higher-order membrane stiffness Kh (9, 9) (upper triangle) per unit thickness.

    Deviatoric corner rotations ``rz_i - omega`` (T, given by tw) set the natural (edge-direction)
    strains at the corners, ``eps_nat(corner c) = Q_c @ (rz - omega)``, interpolated linearly and
    integrated with the 3-point edge-midpoint rule (exact); scaled by ``OPT_HIGHER_ORDER_WEIGHT *
    beta_0``. Vanishes on every linear displacement field with nodal rotations equal to omega, so
    the patch test is unaffected.
    """
    # natural strains s^T eps s along the edges: eps_nat = N @ [e_xx, e_yy, g_xy]
    N, Te, Enat, Kt, Qm = W3[0], W3[1], W3[2], W3[3], W3[4]
    for k in range(3):
        tx, ty = tangent[k, 0], tangent[k, 1]
        N[k, 0], N[k, 1], N[k, 2] = tx**2, ty**2, tx * ty
    _inverse3(N, Te)                                           # Cartesian from natural strains
    _congruence3(Te, D, Enat, N)                               # Te^T D Te
    # Q[c, k, r] = P[c, k, r] * 2A / (3 l_k^2); edge midpoints between corners c and c+1
    scale = ((2.0 / 3.0) * area / length[0] ** 2, (2.0 / 3.0) * area / length[1] ** 2,
             (2.0 / 3.0) * area / length[2] ** 2)
    for i in range(3):
        for j in range(3):
            Kt[i, j] = 0.0
    for p in range(3):
        p1 = (p + 1) % 3
        for k in range(3):
            for r in range(3):
                Qm[k, r] = 0.5 * (_OPT_PATTERNS[p, k, r] * scale[k] + _OPT_PATTERNS[p1, k, r] * scale[k])
        _congruence3(Qm, Enat, Te, N)                          # Qm^T Enat Qm
        for i in range(3):
            for j in range(3):
                Kt[i, j] += Te[i, j]
    beta0 = max(0.5 * (1.0 - 4.0 * poisson_ratio**2), OPT_BETA0_MIN)
    for i in range(3):
        for j in range(3):
            Kt[i, j] *= area / 3.0
    _deviatoric_congruence(tw, Kt, Kh, OPT_HIGHER_ORDER_WEIGHT * beta0)


@_jit
def _congruence3(A, M, out, MA):
    """``out = A^T M A`` for 3x3 matrices; MA (3, 3) scratch."""
    for k in range(3):
        for j in range(3):
            MA[k, j] = M[k, 0] * A[0, j] + M[k, 1] * A[1, j] + M[k, 2] * A[2, j]
    for i in range(3):
        for j in range(3):
            out[i, j] = A[0, i] * MA[0, j] + A[1, i] * MA[1, j] + A[2, i] * MA[2, j]


@_jit
def _dkt_rotations(tangent, length, beta):
    """Normal rotations beta (6 nodes, 2, 9) of the DKT on bending DOFs [w, rx, ry] per corner.

    Normal rotations beta = (ry, -rx) (so that beta = -grad w) are quadratic over the 6-node
    triangle. Corners carry the nodal values; at the midpoint of edge i->j (unit tangent s,
    length l) the Kirchhoff constraints -- tangential beta from the cubic Hermite w along the edge,
    normal beta linear -- give ``beta_mid = -3/(2l) s (w_j - w_i) + (I/2 - 3/4 s s^T)(beta_i + beta_j)``.
    """
    beta[:, :, :] = 0.0
    for a in range(3):
        beta[a, 0, 3 * a + 2] = 1.0    # beta_x = ry
        beta[a, 1, 3 * a + 1] = -1.0   # beta_y = -rx
    for k in range(3):
        i, j = k, (k + 1) % 3
        sx, sy = tangent[k, 0], tangent[k, 1]
        h00 = 0.5 - 0.75 * (sx * sx)
        h01 = -0.75 * (sx * sy)
        h11 = 0.5 - 0.75 * (sy * sy)
        dwx, dwy = (-1.5 / length[k]) * sx, (-1.5 / length[k]) * sy
        for n in (i, j):
            beta[3 + k, 0, 3 * n + 2] = h00
            beta[3 + k, 0, 3 * n + 1] = -h01
            beta[3 + k, 1, 3 * n + 2] = h01
            beta[3 + k, 1, 3 * n + 1] = -h11
        beta[3 + k, 0, 3 * j] = dwx
        beta[3 + k, 1, 3 * j] = dwy
        beta[3 + k, 0, 3 * i] = -dwx
        beta[3 + k, 1, 3 * i] = -dwy


@_jit
def _dkt_curvature(grad, beta, l0, l1, l2, Bk, gN):
    """DKT curvature operator Bk (3, 9) at barycentric point (l0, l1, l2) on [w, rx, ry] per node.

    ``kappa = [beta_x,x, beta_y,y, beta_x,y + beta_y,x] = -[w_xx, w_yy, 2 w_xy]`` (1/m per unit
    DOF), paper 003 eq. 20, from the quadratic shape functions' gradients and ``beta``.
    """
    lb = (l0, l1, l2)
    for a in range(3):
        for d in range(2):
            gN[a, d] = (4.0 * lb[a] - 1.0) * grad[a, d]
    for k in range(3):
        i, j = k, (k + 1) % 3
        for d in range(2):
            gN[3 + k, d] = 4.0 * (lb[i] * grad[j, d] + lb[j] * grad[i, d])
    # kappa = sum_n [gN_x beta_x, gN_y beta_y, gN_y beta_x + gN_x beta_y]_n over the nonzero
    # entries of beta: a corner touches only its own rx, ry; a midside node its edge's DOFs
    for a in range(3):
        Bk[0, 3 * a], Bk[1, 3 * a], Bk[2, 3 * a] = 0.0, 0.0, 0.0
        Bk[0, 3 * a + 1], Bk[1, 3 * a + 1], Bk[2, 3 * a + 1] = 0.0, -gN[a, 1], -gN[a, 0]
        Bk[0, 3 * a + 2], Bk[1, 3 * a + 2], Bk[2, 3 * a + 2] = gN[a, 0], 0.0, gN[a, 1]
    for k in range(3):
        gx, gy = gN[3 + k, 0], gN[3 + k, 1]
        for node in range(2):
            base = 3 * ((k + node) % 3)
            for r in range(3):
                bx, by = beta[3 + k, 0, base + r], beta[3 + k, 1, base + r]
                Bk[0, base + r] += gx * bx
                Bk[1, base + r] += gy * by
                Bk[2, base + r] += gy * bx + gx * by


@_jit
def _bending_stiffness(area, grad, tangent, length, D, K, beta, Bk, Db, work, MA, gN):
    """DKT bending stiffness per unit thickness cubed K (9, 9) (full, symmetric) on [w, rx, ry],
    3-point rule (exact); paper 003 eqs. 18, 25-26 with D_b / t**3 = D / 12."""
    _dkt_rotations(tangent, length, beta)
    for i in range(3):
        for j in range(3):
            Db[i, j] = D[i, j] / 12.0
    for p in range(9):
        for q in range(p, 9):
            K[p, q] = 0.0
    for g in range(3):
        _dkt_curvature(grad, beta, QUAD_POINTS[g, 0], QUAD_POINTS[g, 1], QUAD_POINTS[g, 2], Bk, gN)
        _congruence_upper(Bk, Db, work, QUAD_WEIGHTS[g] * area, MA)
        for p in range(9):
            for q in range(p, 9):
                K[p, q] += work[p, q]
    for p in range(9):
        for q in range(p + 1, 9):
            K[q, p] = K[p, q]


@_jit
def _membrane_block(K, a, b, R, G):
    """Global-axes 6x6 block G (node a rows, node b columns) of ``T^T K T`` for a membrane matrix
    K (9, 9) on local [u, v, rz]; T = blockdiag(R)."""
    for j in range(3):
        t0 = K[3 * a, 3 * b] * R[0, j] + K[3 * a, 3 * b + 1] * R[1, j]
        t1 = K[3 * a + 1, 3 * b] * R[0, j] + K[3 * a + 1, 3 * b + 1] * R[1, j]
        tr = K[3 * a + 2, 3 * b] * R[0, j] + K[3 * a + 2, 3 * b + 1] * R[1, j]
        for i in range(3):
            G[i, j] = R[0, i] * t0 + R[1, i] * t1
            G[3 + i, j] = R[2, i] * tr
    krr = K[3 * a + 2, 3 * b + 2]
    for i in range(3):
        t = R[0, i] * K[3 * a, 3 * b + 2] + R[1, i] * K[3 * a + 1, 3 * b + 2]
        for j in range(3):
            G[i, 3 + j] = t * R[2, j]
            G[3 + i, 3 + j] = krr * R[2, i] * R[2, j]


@_jit
def _bending_block(K, a, b, R, G):
    """Global-axes 6x6 block G (node a rows, node b columns) of ``T^T K T`` for a bending matrix
    K (9, 9) on local [w, rx, ry]; T = blockdiag(R)."""
    kww = K[3 * a, 3 * b]
    for j in range(3):
        t0 = K[3 * a + 1, 3 * b + 1] * R[0, j] + K[3 * a + 1, 3 * b + 2] * R[1, j]
        t1 = K[3 * a + 2, 3 * b + 1] * R[0, j] + K[3 * a + 2, 3 * b + 2] * R[1, j]
        tw = K[3 * a, 3 * b + 1] * R[0, j] + K[3 * a, 3 * b + 2] * R[1, j]
        for i in range(3):
            G[3 + i, 3 + j] = R[0, i] * t0 + R[1, i] * t1
            G[i, 3 + j] = R[2, i] * tw
            G[i, j] = kww * R[2, i] * R[2, j]
    for i in range(3):
        t = R[0, i] * K[3 * a + 1, 3 * b] + R[1, i] * K[3 * a + 2, 3 * b]
        for j in range(3):
            G[3 + i, j] = t * R[2, j]


@_jit
def _store_global(out, e, Km, Kb, cm, cb, R, Gm, Gb):
    """``out[e] = cm * T^T Km T + cb * T^T Kb T`` (18, 18), exactly symmetric; cb = 0 skips Kb,
    cm = 0 skips Km."""
    for a in range(3):
        for b in range(a, 3):
            if cm != 0.0:
                _membrane_block(Km, a, b, R, Gm)
            if cb != 0.0:
                _bending_block(Kb, a, b, R, Gb)
            for p in range(6):
                for q in range(p if a == b else 0, 6):
                    v = 0.0
                    if cm != 0.0:
                        v += cm * Gm[p, q]
                    if cb != 0.0:
                        v += cb * Gb[p, q]
                    out[e, 6 * a + p, 6 * b + q] = v
                    out[e, 6 * b + q, 6 * a + p] = v


@_jit
def _strain_operators(membrane, area, grad, tangent, length, R, Bm, Bk, Lt, beta, Bk9, gN):
    """Centroid strain operators on global element DOFs: Bm (3, 18), Bk (3, 18).

    Membrane: ANDES mean (basic) strain L^T / A, CST eq. 22; curvature: DKT at the centroid.
    Scratch: Lt (3, 9), beta (6, 2, 9), Bk9 (3, 9), gN (6, 2).
    """
    if membrane == 1:
        _cst_strain(grad, Lt)
    else:
        _opt_basic_lumping(area, grad, tangent, length, Lt)
        for c in range(3):
            for q in range(9):
                Lt[c, q] /= area
    _dkt_rotations(tangent, length, beta)
    _dkt_curvature(grad, beta, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0, Bk9, gN)
    for c in range(3):
        for a in range(3):
            mu, mv, mr = Lt[c, 3 * a], Lt[c, 3 * a + 1], Lt[c, 3 * a + 2]
            kw, kx, ky = Bk9[c, 3 * a], Bk9[c, 3 * a + 1], Bk9[c, 3 * a + 2]
            for j in range(3):
                Bm[c, 6 * a + j] = mu * R[0, j] + mv * R[1, j]
                Bm[c, 6 * a + 3 + j] = mr * R[2, j]
                Bk[c, 6 * a + j] = kw * R[2, j]
                Bk[c, 6 * a + 3 + j] = kx * R[0, j] + ky * R[1, j]


# ------------------------------------------------------------------------------------ kernels
@_jit_parallel
def _frames_kernel(V, F, R, xy, area, status):
    """Frames R, local coordinates xy and areas of all triangles; status[e] = 1 if degenerate."""
    m = F.shape[0]
    for e in prange(m):
        a = _frame(V, F, e, R[e], xy[e])
        area[e] = a
        status[e] = 1 if a < 0.0 else 0


@_jit_parallel
def _stiffness_kernel(V, F, youngs_modulus, poisson_ratio, membrane, cm, cb, out_m, out_b, status):
    """Element matrices: ``out_m[e] = cm[e] Km + cb[e] Kb`` or, when ``out_b`` has m entries,
    the parts ``out_m[e] = Km``, ``out_b[e] = Kb``; status[e] = 1 for a degenerate triangle."""
    m = F.shape[0]
    parts = out_b.shape[0] == m and m > 0
    n_chunks = (m + KERNEL_CHUNK - 1) // KERNEL_CHUNK
    for chunk in prange(n_chunks):
        R, xy = np.empty((3, 3)), np.empty((3, 2))
        grad, tangent, length = np.empty((3, 2)), np.empty((3, 2)), np.empty(3)
        D, Db = np.empty((3, 3)), np.empty((3, 3))
        Km, Kb, work = np.empty((9, 9)), np.empty((9, 9)), np.empty((9, 9))
        Lt, Bk, MA, tw = np.empty((3, 9)), np.empty((3, 9)), np.empty((3, 9)), np.empty(9)
        beta, gN, W3 = np.empty((6, 2, 9)), np.empty((6, 2)), np.empty((5, 3, 3))
        Gm, Gb = np.empty((6, 6)), np.empty((6, 6))
        for e in range(chunk * KERNEL_CHUNK, min(m, (chunk + 1) * KERNEL_CHUNK)):
            area = _frame(V, F, e, R, xy)
            if area < 0.0:
                status[e] = 1
                continue
            status[e] = 0
            _triangle_geometry(xy, area, grad, tangent, length)
            _plane_stress(youngs_modulus[e], poisson_ratio[e], D)
            _membrane_stiffness(membrane, area, grad, tangent, length, D, youngs_modulus[e],
                                poisson_ratio[e], Km, Lt, tw, MA, work, W3)
            _bending_stiffness(area, grad, tangent, length, D, Kb, beta, Bk, Db, work, MA, gN)
            if parts:
                _store_global(out_m, e, Km, Kb, 1.0, 0.0, R, Gm, Gb)
                _store_global(out_b, e, Km, Kb, 0.0, 1.0, R, Gm, Gb)
            else:
                _store_global(out_m, e, Km, Kb, cm[e], cb[e], R, Gm, Gb)


@_jit_parallel
def _strain_kernel(V, F, membrane, Bm, Bk, R, status):
    """Centroid strain operators Bm, Bk (m, 3, 18) and frames R; status[e] = 1 if degenerate."""
    m = F.shape[0]
    n_chunks = (m + KERNEL_CHUNK - 1) // KERNEL_CHUNK
    for chunk in prange(n_chunks):
        xy, grad, tangent, length = np.empty((3, 2)), np.empty((3, 2)), np.empty((3, 2)), np.empty(3)
        Lt, beta, Bk9, gN = np.empty((3, 9)), np.empty((6, 2, 9)), np.empty((3, 9)), np.empty((6, 2))
        for e in range(chunk * KERNEL_CHUNK, min(m, (chunk + 1) * KERNEL_CHUNK)):
            area = _frame(V, F, e, R[e], xy)
            if area < 0.0:
                status[e] = 1
                continue
            status[e] = 0
            _triangle_geometry(xy, area, grad, tangent, length)
            _strain_operators(membrane, area, grad, tangent, length, R[e], Bm[e], Bk[e], Lt, beta, Bk9, gN)


@_jit_parallel
def _stress_kernel(V, F, u, membrane, thickness, youngs_modulus, poisson_ratio,
                   local_top, local_bottom, top, bottom, membrane_force, bending_moment, R, status):
    """Centroid stresses of u (see shell_stresses), fused with the strain operators so that no
    (m, 3, 18) operator is stored; status[e] = 1 if degenerate."""
    m = F.shape[0]
    n_chunks = (m + KERNEL_CHUNK - 1) // KERNEL_CHUNK
    for chunk in prange(n_chunks):
        xy, grad, tangent, length = np.empty((3, 2)), np.empty((3, 2)), np.empty((3, 2)), np.empty(3)
        Lt, beta, Bk9, gN = np.empty((3, 9)), np.empty((6, 2, 9)), np.empty((3, 9)), np.empty((6, 2))
        Bm, Bk, D = np.empty((3, 18)), np.empty((3, 18)), np.empty((3, 3))
        eps, kappa, s_mem, s_bend = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
        for e in range(chunk * KERNEL_CHUNK, min(m, (chunk + 1) * KERNEL_CHUNK)):
            Re = R[e]
            area = _frame(V, F, e, Re, xy)
            if area < 0.0:
                status[e] = 1
                continue
            status[e] = 0
            _triangle_geometry(xy, area, grad, tangent, length)
            _strain_operators(membrane, area, grad, tangent, length, Re, Bm, Bk, Lt, beta, Bk9, gN)
            for c in range(3):
                se = sk = 0.0
                for a in range(3):
                    base = 6 * F[e, a]
                    for j in range(6):
                        se += Bm[c, 6 * a + j] * u[base + j]
                        sk += Bk[c, 6 * a + j] * u[base + j]
                eps[c], kappa[c] = se, sk
            _plane_stress(youngs_modulus[e], poisson_ratio[e], D)
            for i in range(3):
                s_mem[i] = D[i, 0] * eps[0] + D[i, 1] * eps[1] + D[i, 2] * eps[2]
                s_bend[i] = D[i, 0] * kappa[0] + D[i, 1] * kappa[1] + D[i, 2] * kappa[2]
            t = thickness[e]
            for i in range(3):
                local_top[e, i] = s_mem[i] + 0.5 * t * s_bend[i]
                local_bottom[e, i] = s_mem[i] - 0.5 * t * s_bend[i]
                membrane_force[e, i] = t * s_mem[i]
                bending_moment[e, i] = (t**3 / 12.0) * s_bend[i]
            _plane_to_global(local_top[e], Re, top[e])
            _plane_to_global(local_bottom[e], Re, bottom[e])


@_jit
def _plane_to_global(s, R, out):
    """Global Voigt [xx, yy, zz, yz, xz, xy] (6,) of the plane stress s = [s_xx, s_yy, s_xy] in
    the frame R: ``R^T S R``."""
    out[0] = _tensor_component(s, R, 0, 0)
    out[1] = _tensor_component(s, R, 1, 1)
    out[2] = _tensor_component(s, R, 2, 2)
    out[3] = _tensor_component(s, R, 1, 2)
    out[4] = _tensor_component(s, R, 0, 2)
    out[5] = _tensor_component(s, R, 0, 1)


@_jit
def _tensor_component(s, R, i, j):
    """Component (i, j) of R^T S R, S the plane stress tensor of s = [s_xx, s_yy, s_xy]."""
    return (s[0] * R[0, i] * R[0, j] + s[1] * R[1, i] * R[1, j]
            + s[2] * (R[0, i] * R[1, j] + R[1, i] * R[0, j]))


# ------------------------------------------------------------------------------- public API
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
    V, F = _mesh_arrays(V, F)
    m = F.shape[0]
    R, xy, area, status = np.empty((m, 3, 3)), np.empty((m, 3, 2)), np.empty(m), np.empty(m, np.uint8)
    _frames_kernel(V, F, R, xy, area, status)
    _raise_degenerate(status)
    return R, xy, area


def _element_matrices(V, F, youngs_modulus, poisson_ratio, membrane, cm=None, cb=None):
    """Run the stiffness kernel: parts (Km, Kb) when cm is None, else cm Km + cb Kb."""
    code = _membrane_code(membrane)
    V, F = _mesh_arrays(V, F)
    m = F.shape[0]
    E, nu = _per_element(youngs_modulus, m), _per_element(poisson_ratio, m)
    status = np.empty(m, np.uint8)
    out_m = np.empty((m, 18, 18))
    if cm is None:
        out_b = np.empty((m, 18, 18))
        cm = cb = np.empty(0)
    else:
        out_b = np.empty((0, 18, 18))
    _stiffness_kernel(V, F, E, nu, code, cm, cb, out_m, out_b, status)
    _raise_degenerate(status)
    return out_m, out_b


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
    return _element_matrices(V, F, youngs_modulus, poisson_ratio, membrane)


def shell_element_stiffness(V: np.ndarray, F: np.ndarray, thickness, youngs_modulus, poisson_ratio,
                            membrane: str = DEFAULT_MEMBRANE) -> np.ndarray:
    """Element stiffness matrices (m, 18, 18) in global axes (N/m, N/rad, N*m/rad).

    ``thickness`` is a float or (m,) (m); the other arguments as in
    :func:`shell_element_stiffness_parts`. Paper 003 eq. 4 rotated to global axes.
    """
    t = _per_element(thickness, np.shape(F)[0])
    return _element_matrices(V, F, youngs_modulus, poisson_ratio, membrane, t, t**3)[0]


def shell_element_stiffness_dt(V: np.ndarray, F: np.ndarray, thickness, youngs_modulus, poisson_ratio,
                               membrane: str = DEFAULT_MEMBRANE) -> np.ndarray:
    """Derivative dK_e/dt (m, 18, 18) of each element stiffness w.r.t. its own thickness.

    ``Km + 3 t**2 Kb``, the closed form of paper 003 appendix B (eqs. 24, 26).
    """
    t = _per_element(thickness, np.shape(F)[0])
    return _element_matrices(V, F, youngs_modulus, poisson_ratio, membrane, np.ones_like(t), 3.0 * t**2)[0]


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
    code = _membrane_code(membrane)
    V, F = _mesh_arrays(V, F)
    m = F.shape[0]
    Bm, Bk, R, status = np.empty((m, 3, 18)), np.empty((m, 3, 18)), np.empty((m, 3, 3)), np.empty(m, np.uint8)
    # Strain operators do not depend on the material (OPT's beta_0 only scales higher-order terms).
    _strain_kernel(V, F, code, Bm, Bk, R, status)
    _raise_degenerate(status)
    return Bm, Bk, R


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
    code = _membrane_code(membrane)
    V, F = _mesh_arrays(V, F)
    m = F.shape[0]
    u = np.ascontiguousarray(u, dtype=np.float64)
    if u.shape != (6 * V.shape[0],):
        raise InputError(f"shell displacements must have shape ({6 * V.shape[0]},), got {u.shape}")
    t = _per_element(thickness, m)
    E, nu = _per_element(youngs_modulus, m), _per_element(poisson_ratio, m)
    out = {key: np.empty((m, 3)) for key in ("local_top", "local_bottom")}
    out.update({key: np.empty((m, 6)) for key in ("top", "bottom")})
    out.update({key: np.empty((m, 3)) for key in ("membrane_force", "bending_moment")})
    R, status = np.empty((m, 3, 3)), np.empty(m, np.uint8)
    _stress_kernel(V, F, u, code, t, E, nu, out["local_top"], out["local_bottom"], out["top"],
                   out["bottom"], out["membrane_force"], out["bending_moment"], R, status)
    _raise_degenerate(status)
    return {
        "local_top": out["local_top"],
        "local_bottom": out["local_bottom"],
        "top": out["top"],
        "bottom": out["bottom"],
        "von_mises": np.stack([von_mises(out["top"]), von_mises(out["bottom"])], axis=1),
        "membrane_force": out["membrane_force"],
        "bending_moment": out["bending_moment"],
        "frames": R,
    }
