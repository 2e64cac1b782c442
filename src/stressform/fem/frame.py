"""Linear 3D Euler-Bernoulli frames of solid circular members: stiffness, stresses, gradient (the
solve, which needs the linear solvers of the layer below, is :class:`stressform.analysis.FrameAnalysis`).

The mechanical model of the ``truss`` method (paper 004 §5 builds the truss from cylinders of one
radius; here every member ``i`` has its own radius ``r_i`` and the joints are rigid, as printed).
Each node carries 6 DOFs ``[ux, uy, uz, rx, ry, rz]`` (node-major, SI: m and rad); each member is a
two-node Euler-Bernoulli beam with axial, torsional and two bending stiffnesses of a solid circle:

    A = pi r^2,   I = pi r^4 / 4 (both bending axes),   J = pi r^4 / 2,   G = E / (2 (1 + nu)).

The local stiffness is therefore ``K_loc = r^2 Ka + r^4 Kb`` with ``Ka`` (axial) and ``Kb``
(torsion + bending) independent of ``r``; :class:`FrameModel` keeps both, rotated to global axes,
so a resize costs one scatter into the cached sparsity pattern and ``dK/dr = 2 r Ka + 4 r^3 Kb``
is exact. Shear deformation (Timoshenko) is neglected: members are slender (l >> r).

Local axes: ``e1`` along the member (node 0 -> node 1); ``e2`` is the global axis least aligned
with ``e1`` made orthogonal to it (never ill-conditioned: ``|e1 . axis| <= 1/sqrt(3)``), and
``e3 = e1 x e2``. The section is round, so the stiffness and the stresses do not depend on that
choice; the end forces are reported in these axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from stressform.errors import InputError
from stressform.fem.assembly import AssemblyPattern, node_dofs
from stressform.units import fmt_length, fmt_point

#: Members shorter than this fraction of the bounding-box diagonal of the nodes are rejected as
#: zero-length (their stiffness ~ 1/l^3 would swamp the system); far above round-off (1e-16),
#: far below any printable member.
MIN_RELATIVE_LENGTH = 1e-9

# --- the r-independent parts of the 12 x 12 local stiffness, DOFs [u1, th1, u2, th2] x (e1, e2, e3)
_AXIAL = np.zeros((12, 12))
_AXIAL[np.ix_([0, 6], [0, 6])] = [[1.0, -1.0], [-1.0, 1.0]]
_TORSION = np.zeros((12, 12))
_TORSION[np.ix_([3, 9], [3, 9])] = [[1.0, -1.0], [-1.0, 1.0]]


def _bending_patterns() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Coefficients of EI/l^3, EI/l^2 and EI/l in the two bending blocks of the local stiffness.

    Bending in the (e1, e2) plane uses DOFs (v1, th3_1, v2, th3_2) = (1, 5, 7, 11), in the (e1, e3)
    plane (w1, th2_1, w2, th2_2) = (2, 4, 8, 10); the sign of the coupling terms flips because
    ``th2 = -dw/dx`` while ``th3 = +dv/dx``.
    """
    cubic, square, linear = np.zeros((12, 12)), np.zeros((12, 12)), np.zeros((12, 12))
    for dofs, s in (([1, 5, 7, 11], 1.0), ([2, 4, 8, 10], -1.0)):
        block = np.ix_(dofs, dofs)
        cubic[block] = [[12, 0, -12, 0], [0, 0, 0, 0], [-12, 0, 12, 0], [0, 0, 0, 0]]
        square[block] = s * np.array([[0, 6, 0, 6], [6, 0, -6, 0], [0, -6, 0, -6], [6, 0, -6, 0]])
        linear[block] = [[0, 0, 0, 0], [0, 4, 0, 2], [0, 0, 0, 0], [0, 2, 0, 4]]
    return cubic, square, linear


_BEND3, _BEND2, _BEND1 = _bending_patterns()


def member_axes(nodes: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lengths and local axes of the members.

    Parameters
    ----------
    nodes : (k, 3) float64
        Node positions (m).
    edges : (e, 2) int64
        Node indices of each member.

    Returns
    -------
    lengths : (e,) float64
        Member lengths (m).
    rotations : (e, 3, 3) float64
        Rows ``e1, e2, e3`` of each member's local frame: ``x_local = rotations @ x_global``.
    """
    d = nodes[edges[:, 1]] - nodes[edges[:, 0]]
    lengths = np.linalg.norm(d, axis=1)
    e1 = d / np.where(lengths > 0, lengths, 1.0)[:, None]
    axis = np.zeros_like(e1)
    axis[np.arange(len(e1)), np.argmin(np.abs(e1), axis=1)] = 1.0
    e2 = axis - np.sum(axis * e1, axis=1)[:, None] * e1
    e2 /= np.linalg.norm(e2, axis=1)[:, None]
    e3 = np.cross(e1, e2)
    return lengths, np.stack([e1, e2, e3], axis=1)


def _local_unit_matrices(lengths: np.ndarray, youngs_modulus: float, poisson_ratio: float
                         ) -> tuple[np.ndarray, np.ndarray]:
    """``Ka, Kb`` (e, 12, 12) with ``K_loc = r^2 Ka + r^4 Kb`` for solid circular sections."""
    E = youngs_modulus
    G = E / (2.0 * (1.0 + poisson_ratio))
    l = lengths[:, None, None]
    Ka = (np.pi * E / l) * _AXIAL
    Kb = (np.pi * G / 2.0 / l) * _TORSION + (np.pi * E / 4.0) * (_BEND3 / l**3 + _BEND2 / l**2 + _BEND1 / l)
    return Ka, Kb


def _to_global(K_local: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """``T^T K T`` for stacks (e, 12, 12), ``T = diag(R, R, R, R)``, without forming T."""
    e = len(K_local)
    K5 = K_local.reshape(e, 4, 3, 4, 3)
    K5 = np.einsum("epi,eapbq->eaibq", rotations, K5, optimize=True)
    K5 = np.einsum("eaibq,eqj->eaibj", K5, rotations, optimize=True)
    return K5.reshape(e, 12, 12)


def check_frame(nodes, edges, radii, youngs_modulus, poisson_ratio):
    """Validated float/int arrays of a frame; InputError naming the first bad entry."""
    nodes = np.asarray(nodes, dtype=np.float64)
    edges = np.asarray(edges)
    if nodes.ndim != 2 or nodes.shape[1] != 3:
        raise InputError(f"frame nodes must have shape (k, 3), got {nodes.shape}")
    if edges.ndim != 2 or edges.shape[1] != 2 or not np.issubdtype(edges.dtype, np.integer):
        raise InputError(f"frame edges must be integers of shape (e, 2), got {edges.dtype} {edges.shape}")
    edges = edges.astype(np.int64)
    if not np.all(np.isfinite(nodes)):
        raise InputError(f"frame node {np.flatnonzero(~np.isfinite(nodes).all(axis=1))[0]} has a non-finite position")
    if edges.size and (edges.min() < 0 or edges.max() >= len(nodes)):
        raise InputError(f"frame edges refer to nodes outside 0..{len(nodes) - 1}")
    if radii is not None:
        radii = np.asarray(radii, dtype=np.float64)
        if radii.shape != (len(edges),):
            raise InputError(f"radii must have shape ({len(edges)},), got {radii.shape}")
        bad = np.flatnonzero(~(np.isfinite(radii) & (radii > 0)))
        if bad.size:
            raise InputError(f"member {bad[0]} has radius {radii[bad[0]]!r}: radii must be positive and finite")
    if not (np.isfinite(youngs_modulus) and youngs_modulus > 0):
        raise InputError(f"Young's modulus must be positive, got {youngs_modulus!r}")
    if not (-1.0 < poisson_ratio < 0.5):
        raise InputError(f"Poisson's ratio must lie in (-1, 0.5), got {poisson_ratio!r}")
    return nodes, edges, radii


@dataclass
class FrameSolution:
    """Result of :func:`stressform.analysis.solve_frame` / :meth:`stressform.analysis.FrameAnalysis.solve`.

    Attributes
    ----------
    displacements : (k, 6) float64
        ``[ux, uy, uz, rx, ry, rz]`` per node (m, rad); zero at fixed DOFs and unused nodes.
    compliance : float
        ``f . u`` (J).
    reactions : (k, 6) float64
        Support forces and moments ``K u - f`` at the fixed DOFs (N, N m), zero elsewhere.
    solver : str
        Name of the linear solver.
    relative_residual : float
    """

    displacements: np.ndarray
    compliance: float
    reactions: np.ndarray
    solver: str
    relative_residual: float


class FrameModel:
    """A frame's geometry with everything that does not depend on the radii, computed once.

    Parameters
    ----------
    nodes : (k, 3) float64
        Node positions (m).
    edges : (e, 2) int64
        Members.
    youngs_modulus : float
        E (Pa).
    poisson_ratio : float
        nu; only the torsional stiffness depends on it.
    units : str
        The length unit messages print (the problem's ``geometry.units``; the nodes stay in m).

    Attributes ``lengths`` (e,), ``rotations`` (e, 3, 3) (see :func:`member_axes`), ``dofs``
    (e, 12) global DOF map, ``Ka``/``Kb`` (e, 12, 12) the local unit matrices and ``Ka_global``/
    ``Kb_global`` the same in global axes.
    """

    def __init__(self, nodes: np.ndarray, edges: np.ndarray, youngs_modulus: float, poisson_ratio: float,
                 units: str = "m"):
        nodes, edges, _ = check_frame(nodes, edges, None, youngs_modulus, poisson_ratio)
        self.nodes, self.edges = nodes, edges
        self.youngs_modulus, self.poisson_ratio = float(youngs_modulus), float(poisson_ratio)
        self.lengths, self.rotations = member_axes(nodes, edges)
        diagonal = float(np.linalg.norm(np.ptp(nodes, axis=0))) if len(nodes) else 0.0
        short = np.flatnonzero(self.lengths <= MIN_RELATIVE_LENGTH * max(diagonal, 1e-300))
        if short.size:
            a, b = edges[short[0]]
            raise InputError(f"member {short[0]} (nodes {a}, {b} at {fmt_point(nodes[a], units)}) has length "
                             f"{fmt_length(self.lengths[short[0]], units, 3)}: merge its nodes or drop it")
        self.Ka, self.Kb = _local_unit_matrices(self.lengths, self.youngs_modulus, self.poisson_ratio)
        self.Ka_global = _to_global(self.Ka, self.rotations)
        self.Kb_global = _to_global(self.Kb, self.rotations)
        self.dofs = node_dofs(edges, 6)
        self.ndof = 6 * len(nodes)
        self.used_nodes = np.zeros(len(nodes), dtype=bool)
        self.used_nodes[edges.ravel()] = True
        self._pattern = AssemblyPattern(self.dofs, self.ndof) if len(edges) else None

    # -- stiffness -------------------------------------------------------------------------------
    def _radii(self, radii) -> np.ndarray:
        radii = np.asarray(radii, dtype=np.float64)
        if radii.shape != (len(self.edges),):
            raise InputError(f"radii must have shape ({len(self.edges)},), got {radii.shape}")
        bad = np.flatnonzero(~(np.isfinite(radii) & (radii > 0)))
        if bad.size:
            raise InputError(f"member {bad[0]} has radius {radii[bad[0]]!r}: radii must be positive and finite")
        return radii

    def element_matrices(self, radii: np.ndarray) -> np.ndarray:
        """Global-axis member stiffness matrices (e, 12, 12) (N/m, N, N m)."""
        r2 = self._radii(radii)[:, None, None] ** 2
        return r2 * self.Ka_global + r2**2 * self.Kb_global

    def stiffness(self, radii: np.ndarray) -> sp.csr_matrix:
        """Global stiffness (6k, 6k) CSR for member radii (e,) (m)."""
        if self._pattern is None:
            return sp.csr_matrix((self.ndof, self.ndof))
        return self._pattern.matrix(self.element_matrices(radii))

    # -- supports --------------------------------------------------------------------------------
    def fixed_mask(self, fixed) -> np.ndarray:
        """Fixed DOFs (k, 6) bool from a (k, 6) bool mask, a (k,) bool node mask or node indices.

        A node mask or node indices clamp all 6 DOFs of those nodes.
        """
        k = len(self.nodes)
        fixed = np.asarray(fixed)
        if fixed.dtype == bool and fixed.shape == (k, 6):
            return fixed.copy()
        mask = np.zeros((k, 6), dtype=bool)
        if fixed.dtype == bool and fixed.shape == (k,):
            mask[fixed] = True
            return mask
        if fixed.size == 0 or (np.issubdtype(fixed.dtype, np.integer) and fixed.ndim == 1):
            ids = fixed.astype(np.int64)
            if ids.size and (ids.min() < 0 or ids.max() >= k):
                raise InputError(f"fixed node indices must lie in 0..{k - 1}")
            mask[ids] = True
            return mask
        raise InputError(f"fixed must be a ({k}, 6) bool mask, a ({k},) bool mask or node indices, "
                         f"got {fixed.dtype} {fixed.shape}")

    # -- recovery --------------------------------------------------------------------------------
    def local_displacements(self, u: np.ndarray) -> np.ndarray:
        """Member end displacements (e, 12) in local axes from nodal displacements (k, 6)."""
        ue = np.asarray(u, dtype=np.float64).reshape(-1)[self.dofs].reshape(-1, 4, 3)
        return np.einsum("epi,eai->eap", self.rotations, ue).reshape(-1, 12)

    def end_forces(self, radii: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Local end forces (e, 12) ``K_loc u_loc`` that the nodes exert on each member.

        Order ``[F1 (e1, e2, e3), M1, F2, M2]`` (N, N m) in the member's local axes; the axial force
        (tension positive) is ``F2 . e1`` = column 6, the torque column 9.
        """
        r2 = self._radii(radii)[:, None, None] ** 2
        ul = self.local_displacements(u)
        return np.einsum("eij,ej->ei", r2 * self.Ka + r2**2 * self.Kb, ul)

    def stresses(self, radii: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Largest normal stress ``|N|/A + M r / I`` (e,) (Pa) and axial force N (e,) (N).

        ``M`` is the larger resultant bending moment of the two ends: members carry no load between
        their nodes, so the moment is linear along them and the ends govern. Torsional and
        transverse shear stresses are not included.
        """
        radii = self._radii(radii)
        forces = self.end_forces(radii, u)
        return stress_from_forces(radii, forces[:, 6], bending_moments(forces))

    def compliance_gradient(self, radii: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``d(f . u)/d r_i = -u_i^T (2 r_i Ka + 4 r_i^3 Kb) u_i`` (e,) (J/m) for fixed loads."""
        radii = self._radii(radii)
        ul = self.local_displacements(u)
        ea = np.einsum("ei,eij,ej->e", ul, self.Ka, ul)
        eb = np.einsum("ei,eij,ej->e", ul, self.Kb, ul)
        return -(2.0 * radii * ea + 4.0 * radii**3 * eb)


def bending_moments(end_forces: np.ndarray) -> np.ndarray:
    """Larger resultant bending moment of the two ends (e,) (N m) from local end forces (e, 12)."""
    return np.maximum(np.hypot(end_forces[:, 4], end_forces[:, 5]), np.hypot(end_forces[:, 10], end_forces[:, 11]))


def stress_from_forces(radii: np.ndarray, axial: np.ndarray, moment: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(|N| / (pi r^2) + 4 M / (pi r^3), N)`` for radii, axial forces and moments (e,)."""
    return np.abs(axial) / (np.pi * radii**2) + 4.0 * moment / (np.pi * radii**3), axial


def frame_stiffness(nodes: np.ndarray, edges: np.ndarray, radii: np.ndarray, youngs_modulus: float,
                    poisson_ratio: float) -> sp.csr_matrix:
    """Global stiffness matrix of a frame of solid circular Euler-Bernoulli members.

    Parameters
    ----------
    nodes : (k, 3) float64
        Node positions (m).
    edges : (e, 2) int64
        Node indices of each member.
    radii : (e,) float64
        Member radii (m).
    youngs_modulus : float
        E (Pa).
    poisson_ratio : float
        nu (torsion: G = E / (2 (1 + nu))).

    Returns
    -------
    K : (6k, 6k) csr_matrix
        Symmetric positive semi-definite, 6 rigid-body modes per connected component; DOFs
        ``6 i + [ux, uy, uz, rx, ry, rz]``.
    """
    check_frame(nodes, edges, radii, youngs_modulus, poisson_ratio)
    return FrameModel(nodes, edges, youngs_modulus, poisson_ratio).stiffness(radii)


def member_end_forces(nodes: np.ndarray, edges: np.ndarray, radii: np.ndarray, u: np.ndarray,
                      youngs_modulus: float, poisson_ratio: float) -> np.ndarray:
    """Local end forces (e, 12) of each member for nodal displacements u (k, 6).

    See :meth:`FrameModel.end_forces` for the order and signs; axes from :func:`member_axes`.
    """
    check_frame(nodes, edges, radii, youngs_modulus, poisson_ratio)
    return FrameModel(nodes, edges, youngs_modulus, poisson_ratio).end_forces(radii, u)


def member_stresses(nodes: np.ndarray, edges: np.ndarray, radii: np.ndarray, u: np.ndarray,
                    youngs_modulus: float, poisson_ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """Largest normal stress ``|N|/A + M r/I`` of each member (e,) (Pa) and its axial force (e,) (N).

    See :meth:`FrameModel.stresses`.
    """
    check_frame(nodes, edges, radii, youngs_modulus, poisson_ratio)
    return FrameModel(nodes, edges, youngs_modulus, poisson_ratio).stresses(radii, u)


def frame_compliance_gradient(nodes: np.ndarray, edges: np.ndarray, radii: np.ndarray, u: np.ndarray,
                              youngs_modulus: float, poisson_ratio: float) -> np.ndarray:
    """Exact derivative of the compliance ``f . u`` with respect to each radius (e,) (J/m).

    With loads independent of the radii, ``dC/dr_i = -u_i^T dK_i/dr_i u_i`` (adjoint = u).
    """
    check_frame(nodes, edges, radii, youngs_modulus, poisson_ratio)
    return FrameModel(nodes, edges, youngs_modulus, poisson_ratio).compliance_gradient(radii, u)
