"""The weight-optimal strain field of a shell with bending: a discrete Michell continuum (paper 001 §6).

Paper 001 §6.1-6.3 and appendices A, B. A Michell continuum is a limit of infinitely many thin beams
along two orthogonal families; its minimum volume is (eq. 9, Strang & Kohn 1983)

    min  ∫ |λ1(τ)| + |λ2(τ)| dA / σ0   subject to  div τ = f,

and its dual (eq. 10) asks for a virtual displacement whose strain never exceeds ε0 in magnitude:

    max  fᵀu   subject to  |λ_i(ε(u))| <= ε0,  i = 1, 2.

With bending (§6.2, eq. 11) the strain at height z along the face normal is ε(z) = ε_m + z ε_b and,
because λ_max is convex and λ_min concave in z, it is enough to bound it at the two faces z = ±t/2.
The discrete problem (eq. 14) uses P1 vertex displacements u, the constant membrane strain of each
triangle (eq. 12) and the hinge-based bending strain of each triangle (eq. 13):

    max  fᵀu   subject to  |λ_i(B_Tᵐ u + s (t/2) B_Tᵇ u)| <= ε0  on every triangle T, s = ±1.

Each eigenvalue bound is a second-order cone (appendix A): with a = (E11+E22)/2, b = (E11-E22)/2,
c = E12 the eigenvalues are a ± ‖(b, c)‖, so the constraint is the pair of 3-dimensional cones
‖(b, c)‖ <= ε0 - a and ‖(b, c)‖ <= ε0 + a. We solve the cone program with Clarabel.

Units and the meaning of the value
----------------------------------
Primal and dual of the discrete problem are (Lagrangian duality, appendix B)

    min  ε0 Σ_{T,s} A_T ‖τ_{T,s}‖_*  s.t.  Σ_{T,s} A_T B_{T,s}ᵀ τ_{T,s} = f     (‖·‖_*: |λ1|+|λ2|)
    max  fᵀu                          s.t.  ‖B_{T,s} u‖_2 <= ε0                 (‖·‖_2: max |λ_i|),

where τ_{T,s} (N/m) is the membrane force carried by a beam layer at the face z = s t/2 of triangle
T. A family of bars at stress σ0 carrying τ_i per unit width has a cross-section area per unit width
ρ_i = |λ_i(τ)|/σ0 (m, i.e. m³ of material per m² of surface: the paper's λ_i(σ) = ρ_i σ0). Strong
duality gives the minimum volume of the beam continuum

    volume = Σ_{T,s} A_T (ρ1 + ρ2) = fᵀu* / (ε0 σ0)      (m³ with f in N, u in m, σ0 in Pa),

so ``value = fᵀu*`` (J) is the minimum volume times σ0 ε0; with the default ε0 = 1 (u is then a
dimensionless-strain virtual displacement, in m) volume = value / σ0. Without bending the model has
one membrane layer; its densities are reported half on each face so that the same sums hold.

Conventions
-----------
Per-face frame: rows e1 (along the first edge, F[:, 0] -> F[:, 1]), e2 = n x e1, n = e3 the unit
normal by the right-hand rule on F's vertex order (:func:`stressform.fem.shell.element_frames`).
Voigt strains are ``[E11, E22, E12]`` with the TENSOR shear E12 (not the engineering γ = 2 E12).
Sides are ordered (−, +): z = −t/2 and z = +t/2 along n. The bending strain is the linearized change
of the shape operator S = ∇n (positive for a sphere with outward normals), so that ε(z) = ε_m + z ε_b
is the fibre strain at height z along n: a flat plate with u_z = κ x²/2 has ε_b = [[−κ, 0], [0, 0]]
(its + side shortens), the convention of :mod:`stressform.fem.shell` (κ = −w_xx).

Boundary hinges
---------------
Eq. 13 sums over a face's three edges, but a boundary edge has no dihedral angle. The paper's
literal choice (``boundary_hinges="zero"``: boundary edges contribute nothing) leaves boundary
faces one term short, so smooth bending modes violate the bound there and the optimum avoids them
everywhere: the corner-loaded twisted plate on the "right" grid (16 x 16) reaches 78 % of its
analytic value and only 20-35 % of its interior faces come out in zone 1 (on the criss-cross grid
the twist bends no boundary edge and both choices are exact). The default ``"free"`` gives every boundary side an unknown
angle of its own (the curvature across a free or pinned edge is not measured by the mesh; the
dual of that unknown is the natural condition M_nn = 0 there), and the twisted plate is then exact.

Limitations
-----------
* Eq. 13 is consistent per face only on meshes whose hinges sample the curvature evenly: on the
  "alternate" (union-jack) grid the twist mode oscillates from face to face (see
  :func:`bending_strain_operator`), and the twisted plate's discrete optimum converges to half of
  the analytic value (52.3, 50.6, 50.1 for 8, 16, 32 divisions vs 100) with every face in zone 3.
  On the "right" and the criss-cross grids the twisted plate is exact (100 to 1e-8, zone 1 on
  every interior face). Unstructured meshes have not been measured.
* With bending the discrete problem is no longer a restriction of the continuum one (ε_b of a P1
  field is a hinge measure, not a curvature), so its value is not a lower bound; without bending it
  is (the P1 strains are the continuum strains), and it increases monotonically on nested meshes.
* Without bending, open shells with free edges usually have strain-free P1 mechanisms (the
  membrane-only Scordelis-Lo roof is reported unbounded, exit code 3).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import InputError, UnsolvableError
from ..fem.shell import element_frames
from ..geometry.topology import edges, half_edges

log = logging.getLogger(__name__)

__all__ = [
    "CRITICAL_TOLERANCE",
    "SALIENT_GAP",
    "SOLVER_MAX_ITERATIONS",
    "SOLVER_TOLERANCE",
    "MichellField",
    "bending_strain_operator",
    "cross_average",
    "field_from_strains",
    "hinge_angle_operator",
    "membrane_strain_operator",
    "michell_field",
    "principal_strains",
]

#: A principal strain counts as critical (zones, §6.3) when |λ| >= (1 - CRITICAL_TOLERANCE) ε0.
#: The interior-point solution meets active bounds to about 1e-6 ε0 (complementarity gap
#: SOLVER_TOLERANCE spread over the cones), while eigenvalues that the optimum leaves free are
#: returned near the centre of their admissible range (the solver follows the central path), far
#: below the bound; 1 % separates the two with four orders of margin over the solver's accuracy and
#: is below the few-percent discretization error of strains in the coarse meshes we use.
CRITICAL_TOLERANCE = 1e-2

#: A face in zone 1 or 3 is *salient* (§6.3) when its principal strains differ by at least
#: SALIENT_GAP ε0: below that the principal directions of the P1 solution rotate with small
#: perturbations of u (their sensitivity is ~ |δε| / |λ1 - λ2|), so a 20 % gap keeps the direction
#: error of a 1 % strain error under ~3 degrees.
SALIENT_GAP = 0.2

#: Clarabel's feasibility and (absolute and relative) duality-gap tolerances, on the scaled problem
#: (ε0 = 1, loads divided by their largest component, lengths by the bounding-box diagonal), so the
#: value is accurate to about this relative error. These are Clarabel's defaults, stated here.
SOLVER_TOLERANCE = 1e-8

#: Clarabel's iteration cap; the cone programs here converge in 15-40 iterations.
SOLVER_MAX_ITERATIONS = 200

#: Clarabel's static KKT regularization (its default is 1e-8). With the boundary-hinge unknowns
#: (``boundary_hinges="free"``) the KKT systems become ill-conditioned near the optimum (probably
#: where faces with two boundary sides have an entirely free bending strain; not proven): with
#: 1e-8 the 2k-triangle Scordelis-Lo roof stalls at a 1.6e-6 gap (AlmostSolved; NumericalError with
#: the faer backend); 1e-7 solves it and every test problem to full tolerance, at the same value
#: (to 1e-9) as the unregularized runs that converge. It perturbs the Newton systems, not the
#: problem.
SOLVER_STATIC_REGULARIZATION = 1e-7

#: Clarabel's sparse LDLᵀ backend: "qdldl" factorizes these KKT systems 3-6 times faster than
#: "faer" (what "auto" picks) on 2 cores (4.2 s vs 0.73 s on the 2k-triangle roof).
SOLVER_KKT_METHOD = "qdldl"

#: Loads whose components on unconstrained degrees of freedom (ones that no strain measures, e.g.
#: the out-of-plane translation of a flat membrane) exceed this fraction of the largest load
#: component make the problem unbounded (exit code 3); smaller ones are round-off and ignored.
UNCONSTRAINED_LOAD_RTOL = 1e-12

# Cone rows of one face layer from its Voigt strain rows [E11, E22, E12], in Clarabel's form
# s = b - A x: cone 1 is s = (1 - a, b, c) (λ_max <= 1), cone 2 is s = (1 + a, b, c) (λ_min >= -1),
# with a = (E11 + E22)/2, b = (E11 - E22)/2, c = E12, so A's rows are (a, -b, -c, -a, -b, -c).
_CONE_ROWS = np.array([[0.5, 0.5, 0.0],
                       [-0.5, 0.5, 0.0],
                       [0.0, 0.0, -1.0],
                       [-0.5, -0.5, 0.0],
                       [-0.5, 0.5, 0.0],
                       [0.0, 0.0, -1.0]])
_CONE_OFFSET = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])


@dataclass
class MichellField:
    """The solution of the discrete weight-optimal field problem (paper 001 eq. 14).

    Per-face arrays are in the face frames ``frames`` (rows e1, e2, n) unless they are 3D vectors;
    "sides" are ordered (−, +), z = −t/2 and z = +t/2 along n.

    Attributes
    ----------
    u : (n, 3) float64
        Optimal virtual displacement (m per unit of ε0: strain bound ε0 = ``strain_limit``).
    strain_membrane : (m, 3) float64
        ε_m = B_m u, Voigt [E11, E22, E12] (tensor shear), dimensionless (eq. 12).
    strain_bending : (m, 3) float64
        ε_b = B_b u, same layout, 1/m (eq. 13); zeros when ``bending`` is off.
    strain : (m, 2, 3) float64
        ε_m + s (t/2) ε_b on the two sides.
    eigenvalues : (m, 2, 2) float64
        Principal strains per side, [λ1, λ2] with λ1 >= λ2.
    directions : (m, 2, 3) float64
        Unit 3D tangent vector of λ1 per side (λ2's is n x it).
    direction : (m, 3) float64
        One representative unit tangent of the cross field: the angular average of the two sides'
        cross fields in the 4-fold representation e^{4iθ}, weighted by λ1 - λ2 (§6.2). Of the
        cross's four arms it is the one nearest the principal direction of the larger |λ| on the
        more anisotropic side (in zone 3: the beam family). Arbitrary where both sides are
        isotropic (``direction_weight`` 0). Defined up to sign.
    direction_weight : (m,) float64
        |Σ_s (λ1 - λ2)_s e^{4iθ_s}| / 2: the anisotropy left after averaging (strain units).
    stress : (m, 2, 3) float64
        Membrane force τ of the beam layer on each side, Voigt [τ11, τ22, τ12], N/m, recovered from
        the cone duals (without bending: half of the single membrane layer's on each side).
    density : (m, 2, 2) float64
        ρ_i = |λ_i(τ)| / σ0 per side, descending (m: cross-section area per unit width).
    rho1, rho2 : (m,) float64
        Sums over the two sides of the larger and the smaller density (m).
    value : float
        fᵀu at the optimum (J): σ0 ε0 times the minimum beam-continuum volume.
    volume : float
        value / (σ0 ε0) (m³).
    zones : (m,) int64
        §6.3 / Fig. 13: 1 two critical principal strains of opposite signs (two beam families),
        2 two critical of the same sign (no preferred direction), 3 one critical (one family),
        4 none critical (no beams); per face the first of 1, 3, 2, 4 found on either side.
    side_zones : (m, 2) int64
        The zone of each side.
    salient : (m,) bool
        Some side is in zone 1 or 3 with λ1 - λ2 >= SALIENT_GAP ε0.
    frames : (m, 3, 3) float64
        Face frames, rows e1, e2, n.
    status : str
        Clarabel's status ("Solved" or "AlmostSolved").
    iterations : int
    solve_time_s, build_time_s : float
        Clarabel's solve time and the time to build the strain operators and the cone program (s).
    n_cones : int
        Number of 3-dimensional second-order cones (4 per face with bending, 2 without).
    coarse : dict or None
        None when the cone program was solved on this mesh; else what
        :func:`stressform.fields.michell_coarse.michell_field_coarse` reports of the coarse mesh it
        was solved on and transferred from (triangles, times, load transfer).
    """

    u: np.ndarray
    strain_membrane: np.ndarray
    strain_bending: np.ndarray
    strain: np.ndarray
    eigenvalues: np.ndarray
    directions: np.ndarray
    direction: np.ndarray
    direction_weight: np.ndarray
    stress: np.ndarray
    density: np.ndarray
    rho1: np.ndarray
    rho2: np.ndarray
    value: float
    volume: float
    zones: np.ndarray
    side_zones: np.ndarray
    salient: np.ndarray
    frames: np.ndarray
    status: str
    iterations: int
    solve_time_s: float
    build_time_s: float
    n_cones: int
    coarse: dict | None = None


# ---------------------------------------------------------------------------------- operators
def _face_geometry(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames R (m, 3, 3), areas (m,) and P1 basis gradients G (m, 3, 2) in face-frame components.

    ``G[f, i] = rot90(x_{i+2} - x_{i+1}) / (2 A)``, the gradient of the hat function of corner i
    (it points from the opposite side towards corner i, length 1 / height).
    """
    R, xy, area = element_frames(V, F)
    opposite = xy[:, [2, 0, 1]] - xy[:, [1, 2, 0]]          # x_{i+2} - x_{i+1}
    G = np.stack([-opposite[..., 1], opposite[..., 0]], axis=-1) / (2.0 * area[:, None, None])
    return R, area, G


def _dof_columns(F: np.ndarray) -> np.ndarray:
    """Global DOF index ``3 F[f, i] + d`` as a (m, 3, 3) array [face, corner, component]."""
    return 3 * F[:, :, None] + np.arange(3)[None, None, :]


def membrane_strain_operator(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    """Constant membrane strain of P1 displacements per triangle, paper 001 eq. 12.

    ε_T = sym(P_T ∇u P_T) in the face frame, where ∇u = Σ_i u_i ⊗ ∇φ_i is the tangential gradient
    of the linear interpolant and P_T projects onto the face plane: E_ab = (e_a·∇u e_b + e_b·∇u e_a)/2.
    Exact (to round-off) for displacements linear in space; zero for infinitesimal rigid motions.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions (m).
    F : (m, 3) int64
        Triangles, not degenerate.

    Returns
    -------
    Bm : (3m, 3n) scipy.sparse.csr_matrix
        Row ``3 f + c`` is component c of [E11, E22, E12] (tensor shear) of face f; column
        ``3 v + d`` is displacement component d (x, y, z) of vertex v. Units 1/m.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    R, _, G = _face_geometry(V, F)
    return _membrane_operator(R, G, F, len(V))


def _membrane_operator(R: np.ndarray, G: np.ndarray, F: np.ndarray, n: int) -> sp.csr_matrix:
    """:func:`membrane_strain_operator` from frames R (m, 3, 3) and gradients G (m, 3, 2)."""
    m = len(F)
    e1, e2 = R[:, None, 0, :], R[:, None, 1, :]              # (m, 1, 3)
    g1, g2 = G[:, :, 0, None], G[:, :, 1, None]              # (m, 3, 1)
    vals = np.stack([g1 * e1, g2 * e2, 0.5 * (g2 * e1 + g1 * e2)], axis=1)   # (m, 3c, 3i, 3d)
    rows = np.broadcast_to((3 * np.arange(m)[:, None] + np.arange(3))[:, :, None, None], vals.shape)
    cols = np.broadcast_to(_dof_columns(F)[:, None], vals.shape)
    return sp.csr_matrix((vals.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * m, 3 * n))


def _hinge_edges(F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edge index of every face side (m, 3), and masks (m, 3) of the sides on hinge and on boundary edges.

    A hinge edge has exactly two faces that traverse it in opposite directions. Boundary and
    non-manifold edges carry no dihedral angle and contribute nothing to eq. 13.

    Raises
    ------
    InputError
        If two faces share an edge in the same direction (inconsistent orientation): the dihedral
        angle then has no sign.
    """
    unique_edges, face_edge = edges(F)
    e = len(unique_edges)
    counts = np.bincount(face_edge.ravel(), minlength=e)
    he = half_edges(F)
    direction = np.bincount(face_edge.ravel(), weights=np.where(he[:, 0] < he[:, 1], 1.0, -1.0),
                            minlength=e)
    inconsistent = (counts == 2) & (direction != 0)
    if np.any(inconsistent):
        raise InputError(f"the mesh is not consistently oriented at {int(inconsistent.sum())} edges; "
                         "orient the faces consistently (geometry.repair) before computing bending strain")
    return face_edge, counts[face_edge] == 2, counts[face_edge] == 1


def hinge_angle_operator(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    """Linearized change of the dihedral angle at every edge, θ = Θ u.

    Each face's normal changes by δn_T = −Σ_i (n_T·u_i) ∇φ_i (exact to first order for any u), and
    the signed bending angle at an edge between faces A and B changes by
    δθ = −(δn_A·t_A + δn_B·t_B), t_X the unit in-plane normal of the edge pointing out of face X:
    the standard gradient of the dihedral angle with respect to the four vertices of the two faces.
    θ > 0 when the surface bends away from its normals (convex seen from the normal side).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
        Consistently oriented triangles.

    Returns
    -------
    Theta : (e, 3n) scipy.sparse.csr_matrix
        Rows aligned with ``stressform.geometry.topology.edges(F)[0]``; zero rows for boundary and
        non-manifold edges. Units 1/m.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    R, _, G = _face_geometry(V, F)
    face_edge, hinge, _ = _hinge_edges(F)
    T, _ = _side_normals(V, F, R)
    return _hinge_operator(R, G, T, F, face_edge, hinge, len(V))


def _side_normals(V: np.ndarray, F: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals of the three sides in face-frame components (m, 3, 2), and lengths (m, 3).

    Side k runs from corner k to corner k + 1; for a counter-clockwise face its outward normal is the
    side direction turned by −90 degrees.
    """
    P = V[F]
    d = P[:, [1, 2, 0]] - P                                  # (m, 3k, 3) side vectors
    d2 = np.einsum("fkx,fax->fka", d, R[:, :2, :])          # face-frame components
    length = np.linalg.norm(d2, axis=2)
    T = np.stack([d2[..., 1], -d2[..., 0]], axis=-1) / length[..., None]
    return T, length


def _hinge_operator(R, G, T, F, face_edge, hinge, n) -> sp.csr_matrix:
    """Θ (e, 3n): every face side on a hinge adds Σ_i (n_f·u_i)(∇φ_i·t_{f,k}) to its edge's row."""
    m = len(F)
    e = int(face_edge.max()) + 1 if m else 0
    gt = np.einsum("fia,fka->fki", G, T)                     # (m, 3k, 3i): ∇φ_i · t_k
    vals = gt[..., None] * R[:, None, None, 2, :]            # (m, 3k, 3i, 3d)
    rows = np.broadcast_to(face_edge[:, :, None, None], vals.shape)
    cols = np.broadcast_to(_dof_columns(F)[:, None], vals.shape)
    keep = np.broadcast_to(hinge[:, :, None, None], vals.shape)
    return sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(e, 3 * n))


def bending_strain_operator(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    """Bending strain per triangle from hinge angles, paper 001 eq. 13 (Grinspun et al. 2006).

    ε_b,T = Σ_{k} θ_k |e_k| / (2 A_T) t_k t_kᵀ, summed over the sides k of T that are hinge edges,
    with θ_k the linearized dihedral-angle change (:func:`hinge_angle_operator`), t_k the unit
    outward normal of side k in the face plane and A_T the face area. This is eq. 13 with
    e_k^⊥ = |e_k| t_k (the side turned by 90 degrees) and A_k = |e_k| A_T, and it is what the paper
    describes in words: the gradient, by the formulas of eq. 12 applied to the Crouzeix-Raviart
    (edge-midpoint) basis, of the averaged normals at the edge midpoints, n_k ≈ n_T + (θ_k / 2) t_k.
    In-plane deformation of the triangles is neglected, as in the paper. Boundary edges contribute
    nothing, so boundary faces see only their interior hinges.

    Sign: ε_b is the change of S = ∇n, so ε(z) = ε_m + z ε_b is the strain at height z along n; a
    flat plate in the xy plane with normals +z and u_z = κ x²/2 gives ε_b = [[−κ, 0], [0, 0]]
    exactly (to round-off) on every face with three hinges, on both the "right" and the
    "alternate" grids of :func:`stressform.geometry.primitives.grid_triangles`. The twist
    u_z = κ x y gives [[0, −κ], [−κ, 0]] exactly per face on the "right" grid; on the "alternate"
    grid the off-diagonal is exact but the diagonal oscillates by ±κ from face to face and only its
    area-weighted mean vanishes (tests/test_michell.py): eq. 13 is only consistent on average
    there, see the module's "Limitations".

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
        Consistently oriented triangles.

    Returns
    -------
    Bb : (3m, 3n) scipy.sparse.csr_matrix
        Rows ``3 f + c`` = [E11, E22, E12] of face f in its frame (1/m²: strain per unit height per
        unit displacement), columns ``3 v + d``.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    R, area, G = _face_geometry(V, F)
    return _bending_operator(V, F, R, area, G)[0]


def _bending_operator(V, F, R, area, G) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """:func:`bending_strain_operator` from the face geometry, and the boundary-hinge operator.

    Returns ``Bb (3m, 3n)`` and ``Wb (3m, nb)``: the bending strain that an angle θ_j at the j-th
    boundary side (in face-major order of the boundary sides) would add to its face, eq. 13's term
    θ_j |e_j| / (2 A_T) t_j t_jᵀ.
    """
    m = len(F)
    face_edge, hinge, boundary = _hinge_edges(F)
    T, length = _side_normals(V, F, R)
    theta = _hinge_operator(R, G, T, F, face_edge, hinge, len(V))
    outer = np.stack([T[..., 0] ** 2, T[..., 1] ** 2, T[..., 0] * T[..., 1]], axis=1)  # (m, 3c, 3k)
    vals = outer * (length / (2.0 * area[:, None]))[:, None, :]
    rows = np.broadcast_to((3 * np.arange(m)[:, None] + np.arange(3))[:, :, None], vals.shape)
    cols = np.broadcast_to(face_edge[:, None, :], vals.shape)
    keep = np.broadcast_to(hinge[:, None, :], vals.shape)
    W = sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(3 * m, theta.shape[0]))
    side = np.broadcast_to(np.cumsum(boundary.ravel()).reshape(m, 3)[:, None, :] - 1, vals.shape)
    on_boundary = np.broadcast_to(boundary[:, None, :], vals.shape)
    Wb = sp.csr_matrix((vals[on_boundary], (rows[on_boundary], side[on_boundary])),
                       shape=(3 * m, int(boundary.sum())))
    return (W @ theta).tocsr(), Wb


# ------------------------------------------------------------------------------ 2x2 tensors
def principal_strains(voigt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues and the angle of the first eigenvector of symmetric 2x2 tensors.

    Parameters
    ----------
    voigt : (..., 3) float64
        [A11, A22, A12] (tensor off-diagonal).

    Returns
    -------
    eigenvalues : (..., 2) float64
        [a + r, a − r], a = (A11 + A22)/2, r = ‖((A11 − A22)/2, A12)‖ (appendix A).
    angle : (...) float64
        Angle (rad) of the eigenvector of a + r from the first frame axis, in (−π/2, π/2].
    """
    voigt = np.asarray(voigt, dtype=np.float64)
    a = 0.5 * (voigt[..., 0] + voigt[..., 1])
    b = 0.5 * (voigt[..., 0] - voigt[..., 1])
    c = voigt[..., 2]
    r = np.hypot(b, c)
    return np.stack([a + r, a - r], axis=-1), 0.5 * np.arctan2(c, b)


def cross_average(angle: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angular average of cross fields in the 4-fold representation e^{4iθ} (paper 001 §6.2).

    Parameters
    ----------
    angle : (m, k) float64
        Angles (rad) of k crosses per face, in a common frame per face.
    weight : (m, k) float64
        Non-negative weights (e.g. the anisotropy λ1 − λ2).

    Returns
    -------
    angle : (m,) float64
        arg(Σ_j w_j e^{4iθ_j}) / 4, in (−π/4, π/4]; 0 where the sum vanishes.
    magnitude : (m,) float64
        |Σ_j w_j e^{4iθ_j}| / k.
    """
    z = np.sum(np.asarray(weight) * np.exp(4j * np.asarray(angle)), axis=1)
    return 0.25 * np.angle(z), np.abs(z) / np.shape(angle)[1]


def _frame_vectors(R: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Unit 3D tangent cos θ e1 + sin θ e2 of per-face angles ``angle (m, ...)``: (m, ..., 3)."""
    extra = (None,) * (np.ndim(angle) - 1)
    e1 = R[(slice(None),) + extra + (0,)]
    e2 = R[(slice(None),) + extra + (1,)]
    return np.cos(angle)[..., None] * e1 + np.sin(angle)[..., None] * e2


def _nearest_arm(average: np.ndarray, angle: np.ndarray, eigenvalues: np.ndarray) -> np.ndarray:
    """Of the four arms average + k π/2 of each face's cross, the one nearest the dominant family.

    The dominant family is the principal direction of the larger |λ| on the more anisotropic side,
    so that in zone 3 ``direction`` follows the single (critical) family. ``angle (m, 2)`` is the
    angle of λ1 per side, ``eigenvalues (m, 2, 2)``; returns angles (m,).
    """
    m = len(average)
    side = np.argmax(eigenvalues[..., 0] - eigenvalues[..., 1], axis=1)
    lam = eigenvalues[np.arange(m), side]                        # (m, 2)
    ref = angle[np.arange(m), side] + np.where(np.abs(lam[:, 1]) > np.abs(lam[:, 0]), 0.5 * np.pi, 0.0)
    return average + 0.5 * np.pi * np.round((ref - average) / (0.5 * np.pi))


def _zones(eigenvalues: np.ndarray) -> np.ndarray:
    """§6.3 zones (1-4) of principal strains ``eigenvalues (..., 2)`` normalized by ε0."""
    critical = np.abs(eigenvalues) >= 1.0 - CRITICAL_TOLERANCE
    both = critical.all(axis=-1)
    opposite = eigenvalues[..., 0] * eigenvalues[..., 1] < 0
    return np.where(both, np.where(opposite, 1, 2), np.where(critical.any(axis=-1), 3, 4)).astype(np.int64)


# ------------------------------------------------------------------------------ the problem
def _validate(V, F, fixed, f, thickness, strain_limit, stress_limit, bending):
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    fixed = np.asarray(fixed, dtype=bool)
    f = np.asarray(f, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise InputError(f"michell_field needs V (n, 3) and a non-empty F (m, 3); got {V.shape}, {F.shape}")
    if F.min() < 0 or F.max() >= len(V):
        raise InputError("michell_field: F indexes vertices outside V")
    if fixed.shape != V.shape or f.shape != V.shape:
        raise InputError(f"michell_field: fixed and f must have the shape of V {V.shape}; "
                         f"got {fixed.shape}, {f.shape}")
    if not np.all(np.isfinite(V)) or not np.all(np.isfinite(f)):
        raise InputError("michell_field: V and f must be finite")
    if not strain_limit > 0 or not stress_limit > 0:
        raise InputError(f"michell_field: strain_limit and stress_limit must be positive; "
                         f"got {strain_limit}, {stress_limit}")
    if bending and not (np.isfinite(thickness) and thickness > 0):
        raise InputError(f"michell_field: thickness must be positive with bending; got {thickness}")
    return V, F, fixed, f


def _solve_cones(C: sp.csr_matrix, load: np.ndarray, n_layers: int):
    """Solve max loadᵀx s.t. |λ_i(C_j x)| <= 1 for every face layer j; returns the Clarabel solution.

    ``C (3K, p)``: Voigt strain rows of the K = n_layers * m face layers on the scaled DOFs x.
    """
    import clarabel

    K = C.shape[0] // 3
    A = (sp.kron(sp.identity(K, format="csr"), sp.csr_matrix(_CONE_ROWS), format="csr") @ C).tocsc()
    b = np.tile(_CONE_OFFSET, K)
    P = sp.csc_matrix((C.shape[1], C.shape[1]))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = SOLVER_MAX_ITERATIONS
    settings.tol_feas = SOLVER_TOLERANCE
    settings.tol_gap_abs = SOLVER_TOLERANCE
    settings.tol_gap_rel = SOLVER_TOLERANCE
    settings.static_regularization_constant = SOLVER_STATIC_REGULARIZATION
    settings.direct_solve_method = SOLVER_KKT_METHOD
    cones = [clarabel.SecondOrderConeT(3)] * (2 * K)
    solver = clarabel.DefaultSolver(P, -load, A, b, cones, settings)
    return solver.solve()


def _raise_for_status(status: str) -> None:
    if status in ("Solved", "AlmostSolved"):
        if status == "AlmostSolved":
            # the caller reports it (MichellField.status); a library does not print
            log.info("michell_field: Clarabel reached only its reduced tolerances (AlmostSolved)")
        return
    if status in ("DualInfeasible", "AlmostDualInfeasible"):
        raise UnsolvableError("michell_field: the supports do not hold the structure: the loads do work "
                              "on a motion without strain (unbounded optimal field); add supports")
    raise UnsolvableError(f"michell_field: the cone solver stopped with status {status}; check that the "
                          "supports hold the structure (no free rigid-body motion or mechanism)")


def michell_field(V: np.ndarray, F: np.ndarray, fixed: np.ndarray, f: np.ndarray, thickness: float,
                  strain_limit: float = 1.0, bending: bool = True, stress_limit: float = 1.0,
                  boundary_hinges: str = "free", progress=None) -> MichellField:
    """Weight-optimal strain field of a shell with bending, paper 001 eq. 14 (§6.1-6.3).

    Solves max fᵀu over P1 vertex displacements with u = 0 on the fixed components, subject to
    |λ_i(ε_m + s (t/2) ε_b)| <= ε0 on every triangle and both sides s = ±1 (4 second-order cones of
    dimension 3 per face; 2 without bending), and recovers the beam-layer forces from the duals.

    Scaling: lengths are divided by the bounding-box diagonal L, loads by their largest free
    component f_s and strains by ε0, so Clarabel sees unit bounds and O(1) data; tolerances
    :data:`SOLVER_TOLERANCE` apply to that scaled problem.

    Parameters
    ----------
    V : (n, 3) float64
        Mid-surface vertices (m).
    F : (m, 3) int64
        Consistently oriented, non-degenerate triangles.
    fixed : (n, 3) bool
        Fixed translation components (supports, u = 0 there).
    f : (n, 3) float64
        Nodal forces (N); components on fixed DOFs are reactions' business and ignored.
    thickness : float
        Shell thickness t (m): the beam layers sit at ±t/2 (the paper uses half the largest allowed
        thickness). Unused without bending.
    strain_limit : float
        ε0 (dimensionless).
    bending : bool
        Include the bending strain (eq. 11); off gives the classical Michell membrane (eq. 10).
    stress_limit : float
        σ0 (Pa), used only to turn forces into densities and the volume.
    boundary_hinges : {"free", "zero"}
        Bending across boundary edges, which have no dihedral angle. ``"zero"`` (eq. 13 as in the
        paper and Grinspun et al. 2006): boundary edges contribute nothing, so the bending strain
        of a boundary face lacks one term and a smooth bending mode (e.g. the pure twist
        w = k x y) violates the bound there; the optimum then avoids it everywhere and the value
        stays well below the continuum one (79 % of it for the corner-loaded twisted plate,
        tests/test_michell.py). ``"free"``: each boundary side gets its own unknown angle θ_j
        (one extra variable per boundary edge, entering only its face's two sides), i.e. the
        curvature across a free or pinned edge is whatever makes its face admissible -- the
        natural boundary condition of the continuum; the twisted plate then reaches its analytic
        value. Default "free" for that reason. Ignored without bending.
    progress : callable(str), optional
        Called with a short message at each step.

    Returns
    -------
    MichellField

    Raises
    ------
    InputError
        Malformed arrays, non-positive limits or thickness, no load on the free DOFs, an
        inconsistently oriented mesh (with bending) or degenerate triangles.
    UnsolvableError
        The supports do not hold the structure (the optimum is unbounded), or the solver failed.
    """
    step = progress or (lambda message: None)
    V, F, fixed, f = _validate(V, F, fixed, f, thickness, strain_limit, stress_limit, bending)
    if boundary_hinges not in ("zero", "free"):
        raise InputError(f"michell_field: boundary_hinges must be 'zero' or 'free', not {boundary_hinges!r}")
    n, m = len(V), len(F)
    t0 = time.perf_counter()
    step(f"michell: strain operators of {m} faces")
    R, area, G = _face_geometry(V, F)
    Bm = _membrane_operator(R, G, F, n)
    Bb, Wb = _bending_operator(V, F, R, area, G) if bending else (None, None)
    if Wb is not None and boundary_hinges == "zero":
        Wb = Wb[:, :0]

    free = np.flatnonzero(~fixed.ravel())
    load = f.ravel()[free]
    scale_f = float(np.abs(load).max()) if load.size else 0.0
    if scale_f == 0.0:
        raise InputError("michell_field: no load acts on a free degree of freedom")
    L = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    half = 0.5 * thickness
    layers = [Bm - half * Bb, Bm + half * Bb] if bending else [Bm]
    C = (L * sp.vstack(layers, format="csr"))[:, free].tocsc()
    C.eliminate_zeros()
    used = np.diff(C.indptr) > 0
    loose = np.abs(load[~used]) > UNCONSTRAINED_LOAD_RTOL * scale_f
    if np.any(loose):
        raise UnsolvableError(f"michell_field: the supports do not hold the structure: {int(loose.sum())} "
                              "loaded degrees of freedom are resisted by no strain; add supports")
    C = C[:, used]
    n_extra = Wb.shape[1] if bending else 0
    if n_extra:  # boundary hinge angles θ = ε0 L x_b, same scaling as the displacements
        C = sp.hstack([C, L * half * sp.vstack([-Wb, Wb])], format="csc")
    C = C.tocsr()
    # Voigt rows in face-layer order: layer l of face j is rows 3 (l m + j) + c.
    step(f"michell: cone program, {2 * len(layers) * m} cones, {C.shape[1]} unknowns")
    build = time.perf_counter() - t0
    t1 = time.perf_counter()
    sol = _solve_cones(C, np.concatenate([load[used] / scale_f, np.zeros(n_extra)]), len(layers))
    status = str(sol.status).split(".")[-1]
    build += time.perf_counter() - t1 - float(sol.solve_time)
    _raise_for_status(status)
    step(f"michell: {status} in {sol.iterations} iterations, {sol.solve_time:.2f} s")

    x = np.asarray(sol.x)
    u = np.zeros(3 * n)
    u[free[used]] = strain_limit * L * x[:len(x) - n_extra]
    value = float(f.ravel()[free] @ u[free])

    strain_m = (Bm @ u).reshape(m, 3)
    if bending:
        strain_b = (Bb @ u + Wb @ (strain_limit * L * x[len(x) - n_extra:])).reshape(m, 3)
    else:
        strain_b = np.zeros((m, 3))
    # Dual (z per cone pair) -> A_T τ in scaled units -> τ (N/m); see the module docstring.
    z = np.asarray(sol.z).reshape(len(layers), m, 6)
    S = np.stack([0.5 * (z[..., 0] - z[..., 1] - z[..., 3] - z[..., 4]),
                  0.5 * (z[..., 0] + z[..., 1] - z[..., 3] + z[..., 4]),
                  -0.5 * (z[..., 2] + z[..., 5])], axis=-1)
    tau = (L * scale_f) * S / area[None, :, None]
    if not bending:
        tau = np.concatenate([0.5 * tau, 0.5 * tau])
    return field_from_strains(
        R, u.reshape(n, 3), strain_m, strain_b, np.moveaxis(tau, 0, 1), half, strain_limit, stress_limit,
        value=value, status=status, iterations=int(sol.iterations), solve_time_s=float(sol.solve_time),
        build_time_s=build, n_cones=2 * len(layers) * m)


def field_from_strains(R: np.ndarray, u: np.ndarray, strain_m: np.ndarray, strain_b: np.ndarray,
                       tau: np.ndarray, half: float, strain_limit: float, stress_limit: float,
                       **solver) -> MichellField:
    """The :class:`MichellField` of given per-face strains and beam-layer forces (§6.2-6.3).

    The principal strains of the two sides ε_m ± (t/2) ε_b (eq. 11), their cross fields and the
    angular average, the §6.3 zones and salience, and the densities ρ_i = |λ_i(τ)| / σ0: what
    :func:`michell_field` derives from the optimum, and what a field transferred from another mesh
    (``fields.michell_coarse``) is derived with, face by face.

    Parameters
    ----------
    R : (m, 3, 3) float64
        Face frames (rows e1, e2, n); the Voigt arrays are in them.
    u : (n, 3) float64
        Virtual displacement (m), stored as given.
    strain_m, strain_b : (m, 3) float64
        ε_m (dimensionless) and ε_b (1/m), Voigt [E11, E22, E12] (eqs. 12, 13).
    tau : (m, 2, 3) float64
        Beam-layer membrane forces per side (−, +), N/m.
    half : float
        t/2 (m): the sides are at z = ±half along n.
    strain_limit, stress_limit : float
        ε0 and σ0 (Pa).
    **solver
        ``value``, ``status``, ``iterations``, ``solve_time_s``, ``build_time_s``, ``n_cones``
        and optionally ``coarse``: stored as given (``volume`` = value / (ε0 σ0)).
    """
    strain = strain_m[:, None, :] + np.array([-half, half])[None, :, None] * strain_b[:, None, :]
    eig, ang = principal_strains(strain)                         # (m, 2, 2), (m, 2)
    dirs = _frame_vectors(R, ang)
    avg, weight = cross_average(ang, eig[..., 0] - eig[..., 1])
    avg = _nearest_arm(avg, ang, eig)
    side_zones = _zones(eig / strain_limit)
    rank = np.array([0, 0, 2, 1, 3])                            # zone -> priority (1, 3, 2, 4)
    zones = np.array([1, 3, 2, 4])[rank[side_zones].min(axis=1)]
    salient = np.any(np.isin(side_zones, (1, 3))
                     & (eig[..., 0] - eig[..., 1] >= SALIENT_GAP * strain_limit), axis=1)
    density = np.sort(np.abs(principal_strains(tau)[0]), axis=-1)[..., ::-1] / stress_limit
    value = float(solver.pop("value"))
    return MichellField(
        u=u, strain_membrane=strain_m, strain_bending=strain_b, strain=strain,
        eigenvalues=eig, directions=dirs, direction=_frame_vectors(R, avg), direction_weight=weight,
        stress=tau, density=density, rho1=density[..., 0].sum(axis=1), rho2=density[..., 1].sum(axis=1),
        value=value, volume=value / (strain_limit * stress_limit), zones=zones, side_zones=side_zones,
        salient=salient, frames=R, **solver)
