"""Beam network of the reinforced shell: strain operators, stiffness, block forces and stresses.

Paper 001 §4.2 (eqs. 3-6), §7.1 (eq. 15) and appendix D. Every edge of the triangle mesh (the
cells split into triangles) carries rectangular beams: one *block* per face side, of width ``w``
and height ``h``. The discretization is displacement-only (3 translations per vertex):

* membrane strain (paper §4.2): ``eps_m[ij] = (u_j - u_i) . e_ij / l_ij``, the rows of ``D^m``;
* bending strain, the change of curvature (eq. 3):
  ``kappa[ij] = e_ij . (dn_j - dn_i) / l_ij`` with the linearized change of the unit vertex normal
  ``dn_i = P_i dN_i / |n_i|`` (appendix D), ``n_i`` the sum over the faces at ``i`` of the cross
  products of consecutive incident edges, ``P_i = I - n_i n_i^T / |n_i|^2``.

Appendix D writes ``dN_i = sum_l g_l x (u_l - u_i)`` over the neighbours ``l`` of ``i`` with
``g_l = e_ip - e_im`` (``p``, ``m`` the previous / next neighbour counter-clockwise) and the
boundary cases ``g_l = e_ip`` (no next) and ``g_l = -e_im`` (no previous). Collecting those terms
face by face gives the same operator without any fan ordering: the cross product
``q_f = (x_b - x_a) x (x_c - x_a)`` of face ``(a, b, c)`` is the same at its three corners, and its
linearization is ``dq_f = R(x_c - x_b) u_a + R(x_a - x_c) u_b + R(x_b - x_a) u_c`` with ``R(a)`` the
cross-product matrix of appendix D, so ``dN_i = sum_{f at i} dq_f``. This is what is built here
(tests/test_reinforce_beams.py checks it against a literal, fan-ordered implementation of
appendix D to 1e-12).

Choices where the paper is ambiguous or inconsistent (stated in the docstrings below, too):

1. **Rigid rotations** (``edge_rotation=True``, the default). Eq. 3 linearizes only the normals,
   not the edge direction. On a curved mesh a rigid rotation ``u = w x x`` then gives
   ``kappa = e . (w x (n_j - n_i)) / l != 0``: the beams would resist rigid motion. The default
   adds the linearized change of the edge direction, ``de_ij = P_e (u_j - u_i) / l_ij``
   (``P_e = I - e e^T``), i.e. ``kappa = [e . (dn_j - dn_i) + de . (n_j - n_i)] / l``, the exact
   linearization of the relative rotation ``e . (n_j - n_i)`` of the end normals about the axis
   normal to the edge, divided by the (fixed) rest length. It is zero for every rigid motion and
   for a uniform dilation, and equals eq. 3 exactly on flat meshes (``n_j = n_i``).
   ``edge_rotation=False`` is eq. 3 / appendix D literally.
2. **Section constants** (``section=``). The paper integrates ``E (eps_m + z kappa)^2`` over
   ``z in [-h/2, h/2]``, which gives ``A = w h`` and ``I = w h^3 / 12``, but then writes ``w h^3 / 6``
   in eq. 5 and puts the extreme fibre at ``z = h`` in eq. 6. ``"rectangle"`` (default) uses
   ``I = w h^3 / 12`` and the extreme fibre at ``c = h / 2`` (Euler-Bernoulli); ``"paper"`` uses
   ``I = w h^3 / 6`` and ``c = h`` (eqs. 5, 6 literally). Both give the same stress for the same
   bending moment, ``M c / I = 6 M / (w h^2)``, hence the same local step (eq. 17,
   ``w = (g^m / h + 6 g^b / h^2) / sigma_0`` for the forces of eq. 15); "paper" makes bending twice
   as stiff. Appendix D's extra factor ``h`` in its ``eps^b`` is the fibre strain at ``z = h``; the
   operator here is the curvature of eq. 3 (1/m), without it.
3. **Energy and stiffness** (eq. 5, with Young's modulus ``E``):
   ``U = 1/2 sum_e E l_e (A_e eps_m[e]^2 + I_e kappa[e]^2)`` and
   ``K^B = D^m^T diag(E l A) D^m + D^b^T diag(E l I) D^b``, where an edge's ``A_e`` and ``I_e``
   are the sums over its blocks (two on an interior edge, one on a boundary edge).
4. **Stress bound** (eq. 6 and the ``+-`` of eq. 7): the extreme-fibre stresses are
   ``E (eps_m +- c kappa)``; the bound is ``E (|eps_m| + c |kappa|) <= sigma_0``.

Known limitation of the discretization (not a choice; measured, tests/test_reinforce_beams.py):
on regular flat grids the vertex normal (the mean of the incident face normals) does not see the
odd-even fields ``w = (-1)^i`` or ``(-1)^(i+j)``: their change of every interior vertex normal is
zero, so every interior edge has ``kappa = 0`` (to 1e-13) and only the boundary stiffens them.
``K^B`` alone keeps only the six rigid modes in its null space, but these are near-mechanisms: a
load with an odd-even part (a couple on two adjacent columns) makes the curvature alternate cell
by cell (+-3.7 % / +-3.4 % about the mean on a 2-cell-wide strip of 40 / 80 cells, not
decreasing). In the paper's model the base shell ``K^S`` (``h_s > 0``, pass it as ``base``)
stiffens them: a 1 mm shell under 10 mm blocks brings that to +-1.0 % / +-0.13 %. With
``h_s = 0`` on flat regions, read stresses as averages over neighbouring cells.

Sign conventions: ``z`` runs along the unit vertex normals, which follow the face orientation
(the mesh must be consistently oriented); ``kappa > 0`` stretches the ``+n`` side, as in
:mod:`stressform.fem.shell`. For a straight beam along x with normal +z and deflection ``w(x)``,
``kappa = -w''``.

Assembly: the pattern of ``K^B`` is computed once; every edge's rank-one outer products
``D_e^T D_e`` are stored as the columns of one sparse matrix ``P (nnz, 2 n_edges)``, so that
:meth:`BeamStiffness.update` is a single sparse matrix-vector product ``P @ [E l A; E l I]``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse as sp

from ...errors import InputError
from ...geometry.topology import edges as mesh_edges
from ...linalg.rigid import cross_matrices

logger = logging.getLogger(__name__)

#: A vertex whose summed normal ``|n_i|`` is below this fraction of the summed magnitudes of its
#: face cross products has no usable normal (faces cancelling: inconsistent orientation or a
#: folded fan); 1e-8 is far above round-off (~1e-16) and far below any real fan (a fan folded to
#: 179.99 degrees still gives ~1e-4).
NORMAL_CANCELLATION_RTOL = 1e-8

#: An edge shorter than this fraction of the bounding-box diagonal is degenerate.
EDGE_LENGTH_RTOL = 1e-12


@dataclass(frozen=True)
class Section:
    """Rectangular block section: ``I = bending * w h^3``, extreme fibre at ``c = fibre * h``."""

    bending: float
    fibre: float


#: The two conventions (module docstring, choice 2).
SECTIONS = {"rectangle": Section(bending=1.0 / 12.0, fibre=0.5),
            "paper": Section(bending=1.0 / 6.0, fibre=1.0)}
DEFAULT_SECTION = "rectangle"


def _section(section: str) -> Section:
    try:
        return SECTIONS[section]
    except KeyError:
        raise InputError(f"unknown beam section {section!r}: use one of {', '.join(SECTIONS)}") from None


# ------------------------------------------------------------------------------ operators
def _check_mesh(V, F) -> tuple[np.ndarray, np.ndarray]:
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3:
        raise InputError(f"beam network needs V (n, 3) and F (m, 3), got {V.shape} and {F.shape}")
    if F.size and (F.min() < 0 or F.max() >= len(V)):
        raise InputError("beam network: a face refers to a vertex that does not exist")
    if not np.all(np.isfinite(V)):
        raise InputError("beam network: vertex coordinates are not finite")
    return V, F


def vertex_normal_change(V: np.ndarray, F: np.ndarray, dofs_per_node: int = 3
                         ) -> tuple[sp.csr_matrix, np.ndarray]:
    """Linearized change of the unit vertex normals, paper 001 appendix D.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions (m).
    F : (m, 3) int64
        Triangles, consistently oriented.
    dofs_per_node : int
        DOFs per vertex of the displacement vector (3, or 6 to share the shell's numbering); the
        translations are DOFs ``dofs_per_node * i + (0, 1, 2)``.

    Returns
    -------
    N : (3n, dofs_per_node * n) CSR float64
        ``dn = N @ u`` stacks ``dn_i = sum_l M^i_l (u_l - u_i)`` (1/m), ``M^i_l = P_i R(g_l) / |n_i|``.
    nhat : (n, 3) float64
        Unit vertex normals ``n_i / |n_i|``, ``n_i`` the sum of the incident faces' cross products
        (zero rows for vertices in no face).

    Raises
    ------
    InputError
        If a used vertex has (nearly) cancelling face normals.
    """
    V, F = _check_mesh(V, F)
    d = int(dofs_per_node)
    n = len(V)
    X = V[F]                                                    # (m, 3 corners, 3)
    q = np.cross(X[:, 1] - X[:, 0], X[:, 2] - X[:, 0])          # (m, 3): 2 * area vector
    normal = np.column_stack([np.bincount(F.ravel(), weights=np.repeat(q[:, c], 3), minlength=n)
                              for c in range(3)])
    q_sum = np.bincount(F.ravel(), weights=np.repeat(np.linalg.norm(q, axis=1), 3), minlength=n)
    length = np.linalg.norm(normal, axis=1)
    used = q_sum > 0
    bad = used & ~(length > NORMAL_CANCELLATION_RTOL * q_sum)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"beam network: vertex {i} at {V[i].tolist()} has no normal (its faces cancel); "
                         f"orient the mesh consistently ({int(bad.sum())} such vertices)")
    inv = np.zeros(n)
    inv[used] = 1.0 / length[used]
    nhat = normal * inv[:, None]
    P = np.eye(3) - nhat[:, :, None] * nhat[:, None, :]         # (n, 3, 3)
    # d q_f / d x_{F[f,k']} = R(x_{k'+2} - x_{k'+1})
    g = X[:, [2, 0, 1]] - X[:, [1, 2, 0]]                       # (m, 3 k', 3)
    Rg = cross_matrices(g)                                      # (m, 3 k', 3, 3)
    PF = P[F] * inv[F][:, :, None, None]                        # (m, 3 k, 3, 3)
    block = np.einsum("fkab,fjbc->fkjac", PF, Rg)               # (m, k, k', 3, 3)
    rows = 3 * F[:, :, None, None, None] + np.arange(3)[None, None, None, :, None]
    cols = d * F[:, None, :, None, None] + np.arange(3)[None, None, None, None, :]
    rows, cols = np.broadcast_to(rows, block.shape), np.broadcast_to(cols, block.shape)
    keep = block != 0.0
    N = sp.csr_matrix((block[keep], (rows[keep], cols[keep])), shape=(3 * n, d * n))
    N.sum_duplicates()
    return N, nhat


def beam_strain_operators(V: np.ndarray, F: np.ndarray, dofs_per_node: int = 3, edge_rotation: bool = True
                          ) -> tuple[np.ndarray, sp.csr_matrix, sp.csr_matrix]:
    """Membrane and bending strain operators of the edge beams, paper 001 §4.2 eqs. 3-4, appendix D.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions (m).
    F : (m, 3) int64
        Triangles, consistently oriented.
    dofs_per_node : int
        3 (translations only) or 6 (the shell's ``[ux, uy, uz, rx, ry, rz]``; the rotation columns
        are empty: the beams are rotation-free).
    edge_rotation : bool
        Include the rotation of the edge direction in the bending strain so that rigid rotations
        give zero strain on curved meshes (module docstring, choice 1); False is eq. 3 literally.
        Identical on flat meshes.

    Returns
    -------
    edges : (ne, 2) int64
        Edges ``(i, j)``, ``i < j`` (:func:`stressform.geometry.topology.edges` order).
    Dm : (ne, dofs_per_node * n) CSR float64
        Membrane (axial) strain ``eps_m = Dm @ u`` (dimensionless; 1/m per unit displacement).
    Db : (ne, dofs_per_node * n) CSR float64
        Bending strain (change of curvature) ``kappa = Db @ u`` (1/m; 1/m^2 per unit displacement);
        the strain at distance ``z`` along the normal is ``eps_m + z kappa``.
    """
    V, F = _check_mesh(V, F)
    d = int(dofs_per_node)
    if d not in (3, 6):
        raise InputError(f"beam network: dofs_per_node must be 3 or 6, got {dofs_per_node}")
    n = len(V)
    E2, _ = mesh_edges(F)
    ne = len(E2)
    i, j = E2[:, 0], E2[:, 1]
    vec = V[j] - V[i]
    length = np.linalg.norm(vec, axis=1)
    diag = np.linalg.norm(V.max(axis=0) - V.min(axis=0)) if n else 0.0
    if np.any(~(length > EDGE_LENGTH_RTOL * diag)):
        k = int(np.flatnonzero(~(length > EDGE_LENGTH_RTOL * diag))[0])
        raise InputError(f"beam network: edge ({i[k]}, {j[k]}) has zero length; merge duplicate vertices")
    t = vec / length[:, None]
    rows = np.repeat(np.arange(ne), 6)
    coef = np.column_stack([-t, t]) / length[:, None]           # (ne, 6): -e/l at i, +e/l at j

    def edge_rows(values, dof):
        cols = np.column_stack([dof * i[:, None] + np.arange(3), dof * j[:, None] + np.arange(3)])
        keep = values.ravel() != 0.0
        return sp.csr_matrix((values.ravel()[keep], (rows[keep], cols.ravel()[keep])), shape=(ne, dof * n))

    Dm = edge_rows(coef, d)
    N, nhat = vertex_normal_change(V, F, d)
    Db = edge_rows(coef, 3) @ N                                  # e . (dn_j - dn_i) / l
    if edge_rotation:
        dn = nhat[j] - nhat[i]
        tperp = (dn - np.einsum("ec,ec->e", dn, t)[:, None] * t) / length[:, None] ** 2
        Db = Db + edge_rows(np.column_stack([-tperp, tperp]), d)
    Db = sp.csr_matrix(Db)
    Db.eliminate_zeros()
    Db.sort_indices()
    Dm.sort_indices()
    return E2, Dm, Db


# ------------------------------------------------------------------------------ section laws
def section_properties(w, h, section: str = DEFAULT_SECTION) -> tuple[np.ndarray, np.ndarray]:
    """Area ``A = w h`` (m^2) and second moment ``I`` (m^4) of rectangular blocks (eq. 5).

    ``I = w h^3 / 12`` for ``section="rectangle"``, ``w h^3 / 6`` for ``"paper"``.
    """
    s = _section(section)
    w, h = np.asarray(w, dtype=np.float64), np.asarray(h, dtype=np.float64)
    return w * h, s.bending * w * h**3


def block_forces(eps_m, kappa, w, h, youngs_modulus, section: str = DEFAULT_SECTION
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Block forces of paper 001 eq. 15: ``g^m = w h sigma^m``, ``g^b = I / h^3 * w h^3 sigma^b``.

    Parameters
    ----------
    eps_m, kappa : (k,) float64
        Membrane strain and curvature change of each block's edge (``BeamStiffness.strains``,
        indexed by ``block_edge`` for blocks).
    w, h : (k,) float64
        Block widths and heights (m).
    youngs_modulus : float or (k,)
        E (Pa).

    Returns
    -------
    g_m : (k,) float64
        ``|N| = E A |eps_m|``, the magnitude of the axial force (N).
    g_b : (k,) float64
        ``|M| = E I |kappa|``, the magnitude of the bending moment (N m); with ``section="paper"``
        this is eq. 15's ``w h^3 sigma^b / 6`` literally.

    With either section, the extreme-fibre stress is ``g_m / (w h) + 6 g_b / (w h^2)``, which is
    eq. 17's constraint ``y a = g^m z + 6 g^b z^2`` (``z = 1/h``, ``sigma_0 = 1``).
    """
    A, I = section_properties(w, h, section)
    E = np.asarray(youngs_modulus, dtype=np.float64)
    return E * A * np.abs(eps_m), E * I * np.abs(kappa)


def block_stresses(eps_m, kappa, h, youngs_modulus, section: str = DEFAULT_SECTION
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Axial stress at the two extreme fibres of each block, paper 001 eq. 6 (Pa).

    Returns ``(sigma_top, sigma_bottom) = E (eps_m + c kappa), E (eps_m - c kappa)`` with ``c = h/2``
    (``"rectangle"``) or ``c = h`` (``"paper"``); top is the ``+n`` side. The stress bound of eq. 6
    / eq. 7 is ``max(|top|, |bottom|) = E (|eps_m| + c |kappa|) <= sigma_0``
    (:func:`max_block_stress`).
    """
    s = _section(section)
    E = np.asarray(youngs_modulus, dtype=np.float64)
    c = s.fibre * np.asarray(h, dtype=np.float64)
    eps_m, kappa = np.asarray(eps_m), np.asarray(kappa)
    return E * (eps_m + c * kappa), E * (eps_m - c * kappa)


def max_block_stress(eps_m, kappa, h, youngs_modulus, section: str = DEFAULT_SECTION) -> np.ndarray:
    """``E (|eps_m| + c |kappa|)`` (Pa): the left side of eq. 6's bound ``<= sigma_0`` per block."""
    s = _section(section)
    return np.asarray(youngs_modulus, dtype=np.float64) * (
        np.abs(eps_m) + s.fibre * np.asarray(h, dtype=np.float64) * np.abs(kappa))


# ------------------------------------------------------------------------------ assembly
@numba.njit(cache=True)
def _find(indices, lo, hi, col):
    while lo < hi:
        mid = (lo + hi) // 2
        if indices[mid] < col:
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True, parallel=True)
def _outer_slots(ptr, idx, val, kptr, kidx, start, out_slot, out_val):
    """For every row e of an operator (CSR ptr, idx, val): the K-pattern slot and value of every
    entry of the outer product ``D_e^T D_e``, written from ``start[e]`` on, row-major."""
    ne = ptr.shape[0] - 1
    for e in numba.prange(ne):
        s = ptr[e]
        k = ptr[e + 1] - s
        o = start[e]
        for a in range(k):
            r = idx[s + a]
            lo, hi = kptr[r], kptr[r + 1]
            va = val[s + a]
            for b in range(k):
                out_slot[o + a * k + b] = _find(kidx, lo, hi, idx[s + b])
                out_val[o + a * k + b] = va * val[s + b]


@numba.njit(cache=True, parallel=True)
def _entry_slots(rows, cols, kptr, kidx, out):
    for t in numba.prange(rows.shape[0]):
        out[t] = _find(kidx, kptr[rows[t]], kptr[rows[t] + 1], cols[t])


def _outer_products(D: sp.csr_matrix, indptr, indices, column_offset: int):
    counts = np.diff(D.indptr).astype(np.int64) ** 2
    start = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=start[1:])
    slot, val = np.empty(start[-1], dtype=np.int64), np.empty(start[-1])
    _outer_slots(D.indptr.astype(np.int64), D.indices.astype(np.int64), D.data, indptr, indices,
                 start, slot, val)
    return slot, val, start[:-1] + 0, counts, column_offset


class BeamStiffness:
    """Beam-network stiffness ``K^B(w, h)`` with a fixed sparsity pattern (paper 001 eq. 5).

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions (m).
    F : (m, 3) int64
        Triangles (the cells split into triangles), consistently oriented.
    youngs_modulus : float or (ne,) float64
        E (Pa), per edge if an array.
    dofs_per_node : int
        3 (translations) or 6 (the shell's numbering, so that ``K^B + K^S`` adds directly).
    section : {"rectangle", "paper"}
        Section constants (module docstring, choice 2).
    edge_rotation : bool
        Rigid-rotation-free bending strain (module docstring, choice 1).
    base : (ndof, ndof) sparse or None
        A fixed matrix added to every :meth:`update` (e.g. the base shell ``K^S``, eq. 5's
        ``K = K^B + K^S``); its pattern is merged into the pattern once.

    Attributes
    ----------
    edges : (ne, 2) int64
        Beam edges, ``i < j``.
    lengths : (ne,) float64
        Rest lengths ``l_e`` (m).
    Dm, Db : (ne, ndof) CSR float64
        Strain operators (:func:`beam_strain_operators`).
    block_edge : (3m,) int64
        Edge of block ``3 f + k`` (face f's side from ``F[f, k]`` to ``F[f, (k+1) % 3]``).
    indptr, indices : CSR structure of every matrix :meth:`update` returns (shared, do not modify).
    ndof, nnz : int
    """

    def __init__(self, V: np.ndarray, F: np.ndarray, youngs_modulus, dofs_per_node: int = 3,
                 section: str = DEFAULT_SECTION, edge_rotation: bool = True, base=None):
        V, F = _check_mesh(V, F)
        self.section = section
        self._section = _section(section)
        self.dofs_per_node = int(dofs_per_node)
        self.edges, self.Dm, self.Db = beam_strain_operators(V, F, dofs_per_node, edge_rotation)
        _, face_edge = mesh_edges(F)
        self.block_edge = face_edge.ravel()
        self.n_edges, self.n_blocks = len(self.edges), len(self.block_edge)
        self.ndof = self.dofs_per_node * len(V)
        self.lengths = np.linalg.norm(V[self.edges[:, 1]] - V[self.edges[:, 0]], axis=1)
        E = np.asarray(youngs_modulus, dtype=np.float64)
        if E.ndim not in (0, 1) or (E.ndim == 1 and E.shape != (self.n_edges,)) or not np.all(E > 0):
            raise InputError(f"beam network: youngs_modulus must be a positive number or one per edge "
                             f"({self.n_edges}), got shape {E.shape}")
        self.youngs_modulus = E
        self._El = E * self.lengths
        # pattern: structural union (absolute values cannot cancel)
        absm, absb = abs(self.Dm), abs(self.Db)
        S = (absm.T @ absm + absb.T @ absb).tocsr()
        if base is not None:
            base = sp.csr_matrix(base, dtype=np.float64)
            if base.shape != (self.ndof, self.ndof):
                raise InputError(f"beam network: base matrix has shape {base.shape}, expected "
                                 f"({self.ndof}, {self.ndof})")
            S = (S + abs(base)).tocsr()
        S.sort_indices()
        self.indptr = S.indptr.astype(np.int64)
        self.indices = S.indices.astype(np.int64)
        self.nnz = int(self.indptr[-1])
        # every edge's outer products as one column of P (nnz, 2 ne): membrane then bending
        parts = [_outer_products(self.Dm, self.indptr, self.indices, 0),
                 _outer_products(self.Db, self.indptr, self.indices, self.n_edges)]
        slot = np.concatenate([p[0] for p in parts])
        val = np.concatenate([p[1] for p in parts])
        colptr = np.concatenate([np.concatenate([parts[0][2], parts[1][2] + len(parts[0][0])]),
                                 [len(slot)]])
        self._P = sp.csc_matrix((val, slot, colptr), shape=(self.nnz, 2 * self.n_edges)).tocsr()
        if base is not None:
            base.sort_indices()
            rows = np.repeat(np.arange(self.ndof, dtype=np.int64), np.diff(base.indptr))
            where = np.empty(base.nnz, dtype=np.int64)
            _entry_slots(rows, base.indices.astype(np.int64), self.indptr, self.indices, where)
            self._base = np.bincount(where, weights=base.data, minlength=self.nnz)
        else:
            self._base = None
        self.indices = self.indices.astype(np.int32) if self.ndof < 2**31 - 1 else self.indices
        self.indptr = self.indptr.astype(self.indices.dtype)
        logger.debug("beam network: %d edges, %d DOFs, K nnz %d, outer-product entries %d",
                     self.n_edges, self.ndof, self.nnz, self._P.nnz)

    # -------------------------------------------------------------- design variables
    def edge_sections(self, w, h, blocks: bool) -> tuple[np.ndarray, np.ndarray]:
        """Per-edge ``A_e``, ``I_e`` from per-edge or per-block ``w``, ``h`` (summed over blocks)."""
        k = self.n_blocks if blocks else self.n_edges
        w, h = np.asarray(w, dtype=np.float64), np.asarray(h, dtype=np.float64)
        if w.shape != (k,) or h.shape != (k,):
            raise InputError(f"beam network: w and h must have shape ({k},) "
                             f"({'one per block' if blocks else 'one per edge'}), got {w.shape}, {h.shape}")
        if not (np.all(w >= 0) and np.all(h >= 0) and np.all(np.isfinite(w)) and np.all(np.isfinite(h))):
            raise InputError("beam network: widths and heights must be finite and >= 0")
        A, I = section_properties(w, h, self.section)
        if blocks:
            A = np.bincount(self.block_edge, weights=A, minlength=self.n_edges)
            I = np.bincount(self.block_edge, weights=I, minlength=self.n_edges)
        return A, I

    def update(self, w, h, blocks: bool = False, extra_sections=None) -> sp.csr_matrix:
        """``K^B(w, h)`` (+ ``base``), CSR (ndof, ndof) on the fixed pattern (N/m), paper 001 eq. 5.

        ``w``, ``h`` (m) are one per edge (ne,) or, with ``blocks=True``, one per block (3m,)
        (an edge's section is the sum of its blocks'). ``extra_sections = (A, I)``, (ne,) each
        (m^2, m^4), is added to every edge's section (an ersatz stiffness for void blocks; K is
        linear in A and I). One sparse matrix-vector product.
        """
        A, I = self.edge_sections(w, h, blocks)
        if extra_sections is not None:
            A, I = A + extra_sections[0], I + extra_sections[1]
        data = self._P @ np.concatenate([self._El * A, self._El * I])
        if self._base is not None:
            data += self._base
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.ndof, self.ndof))

    # -------------------------------------------------------------- responses
    def strains(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-edge membrane strain ``eps_m`` (-) and curvature change ``kappa`` (1/m) of ``u`` (ndof,)."""
        u = np.asarray(u, dtype=np.float64)
        return self.Dm @ u, self.Db @ u

    def _strains_for(self, u, blocks: bool):
        eps_m, kappa = self.strains(u)
        return (eps_m[self.block_edge], kappa[self.block_edge]) if blocks else (eps_m, kappa)

    def _modulus_for(self, blocks: bool):
        E = self.youngs_modulus
        return E[self.block_edge] if (blocks and E.ndim) else E

    def block_forces(self, u, w, h, blocks: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 15 forces ``(g_m (N), g_b (N m))`` per edge, or per block; see :func:`block_forces`."""
        eps_m, kappa = self._strains_for(u, blocks)
        return block_forces(eps_m, kappa, w, h, self._modulus_for(blocks), self.section)

    def block_stresses(self, u, h, blocks: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 6 extreme-fibre stresses ``(top, bottom)`` (Pa); see :func:`block_stresses`."""
        eps_m, kappa = self._strains_for(u, blocks)
        return block_stresses(eps_m, kappa, h, self._modulus_for(blocks), self.section)

    def max_block_stress(self, u, h, blocks: bool = False) -> np.ndarray:
        """Eq. 6 ``E (|eps_m| + c |kappa|)`` (Pa) per edge, or per block."""
        eps_m, kappa = self._strains_for(u, blocks)
        return max_block_stress(eps_m, kappa, h, self._modulus_for(blocks), self.section)

    def compliance_gradient(self, u, w, h, blocks: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Derivatives ``(dC/dw, dC/dh)`` of the compliance ``C = f.u`` (``K u = f``, f fixed).

        ``dC/dx = -u^T dK/dx u``: per edge (or block)
        ``dC/dw = -E l (h eps_m^2 + b h^3 kappa^2)``, ``dC/dh = -E l (w eps_m^2 + 3 b w h^2 kappa^2)``
        with ``I = b w h^3`` (N, i.e. J/m).
        """
        eps_m, kappa = self._strains_for(u, blocks)
        w, h = np.asarray(w, dtype=np.float64), np.asarray(h, dtype=np.float64)
        El = self._El[self.block_edge] if blocks else self._El
        b = self._section.bending
        return (-El * (h * eps_m**2 + b * h**3 * kappa**2),
                -El * (w * eps_m**2 + 3 * b * w * h**2 * kappa**2))
