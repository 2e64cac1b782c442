"""Linear (P1, 4-node) and quadratic (P2, 10-node) tetrahedra for isotropic linear elasticity.

Conventions
-----------
- DOFs: 3 per node, node-major ``[ux, uy, uz]``; the element DOF map is ``node_dofs(tets, 3)``.
- P2 node order is VTK / meshio ``tetra10``: corners 0..3, then mid-edge nodes on the edges
  ``(0,1), (1,2), (0,2), (0,3), (1,3), (2,3)``. Only straight-edged P2 tets are supported (every
  mid-edge node at its edge midpoint); then the map from barycentric coordinates is affine and all
  element integrals below are exact.
- Tets are positively oriented: ``(x1-x0) x (x2-x0) . (x3-x0) > 0`` (as ``box_tet_mesh`` makes
  them). ``boundary_faces`` relies on it for outward normals; the stiffness rejects any other tet.
- Voigt order ``[xx, yy, zz, yz, xz, xy]`` with engineering shear strains (``gamma = 2 eps``), the
  convention of ``stressform.fem.stress``.
- Units are consistent: with lengths in m and Young's modulus in Pa, stiffness is N/m, stresses Pa,
  loads N.

Shape functions are written in the barycentric coordinates ``L0..L3`` of each tet: P1 ``N_i = L_i``;
P2 corners ``N_i = L_i (2 L_i - 1)`` and mid-edge ``N_ij = 4 L_i L_j``. Their Cartesian gradients
are ``dN/dL @ grad L`` with the (element-constant) barycentric gradients ``grad L``.

The element stiffness uses the isotropic form of ``B^T C B`` per node pair ``(a, b)``::

    K_ab[i, j] = int( lam g_ai g_bj + mu g_aj g_bi + mu (g_a . g_b) delta_ij ) dV,

with ``g_a = grad N_a``; it equals ``int B^T C B dV`` with ``C = elasticity_matrix(E, nu)`` (checked
in tests/test_tet.py) but never forms ``B``. ``K_e`` is linear in the element's Young's modulus, so
``dK_e / dE_e = tet_element_stiffness(..., youngs_modulus=1.0, ...)`` (the SIMP derivative).

Implementation: element matrices and stresses are computed by numba kernels, a parallel loop over
chunks of ``KERNEL_CHUNK`` tets in scalar code writing straight into the preallocated output,
with the validity checks (straight edges, orientation) fused into the same pass. The vectorized
numpy formulation they replaced is kept in tests/test_tet.py as the independent reference they
are checked against (1e-12 relative). Kernels compile on first use and are cached on disk.
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.sparse as sp
from numba import njit, prange

from stressform.errors import InputError
from stressform.fem.assembly import AssemblyPattern, assemble_vector, node_dofs
from stressform.geometry.topology import TET_FACES, tet_boundary_faces

DOFS_PER_NODE = 3

#: Local corner pairs of the six tetra10 mid-edge nodes (local nodes 4..9), VTK/meshio order.
TET10_EDGES = np.array([[0, 1], [1, 2], [0, 2], [0, 3], [1, 3], [2, 3]], dtype=np.int64)

#: Barycentric points and weights (summing to 1, multiply by the volume) of the quadrature rules.
#: P1: the centroid (degree 1; the P1 integrand is constant). P2: the symmetric 4-point rule of
#: degree 2, exact for the P2 stiffness integrand (products of linear gradients) on straight tets.
_A4 = (5.0 + 3.0 * np.sqrt(5.0)) / 20.0
_B4 = (5.0 - np.sqrt(5.0)) / 20.0
QUADRATURE = {
    4: (np.full((1, 4), 0.25), np.array([1.0])),
    10: (np.full((4, 4), _B4) + (_A4 - _B4) * np.eye(4), np.full(4, 0.25)),
}

#: Exact consistent-load weights int(N_i) dV / V of a uniform body force (moments of barycentric
#: coordinates: int L dV = V/4, int L^2 dV = V/10, int L_i L_j dV = V/20). Using them is the same as
#: any quadrature of degree >= 1 (P1) or >= 2 (P2), e.g. the 4-point rule, without rounding.
BODY_FORCE_WEIGHTS = {
    4: np.full(4, 0.25),
    10: np.concatenate([np.full(4, -1.0 / 20.0), np.full(6, 1.0 / 5.0)]),
}

#: Consistent-load weights int(N_i) dA / A of a uniform traction on a 3- or 6-node triangle
#: (int L dA = A/3, int L^2 dA = A/6, int L_a L_b dA = A/12): P2 corners get exactly 0.
TRACTION_WEIGHTS = {
    3: np.full(3, 1.0 / 3.0),
    6: np.concatenate([np.zeros(3), np.full(3, 1.0 / 3.0)]),
}

#: Local (corner, corner) pairs of the 6-node triangle's mid-edge nodes 3, 4, 5.
TRI6_EDGES = np.array([[0, 1], [1, 2], [2, 0]], dtype=np.int64)

#: A tet whose volume is below this fraction of (longest edge)^3 is degenerate (a regular tet has
#: about 0.118; sliver tets of practical meshes stay above 1e-6).
DEGENERATE_VOLUME_RTOL = 1e-12

#: A mid-edge node may sit this fraction of its edge length off the edge midpoint (round-off of
#: meshes written with ~16 digits); anything more is a curved edge, which is not supported.
MIDPOINT_RTOL = 1e-8

#: Tets per parallel work item of the kernels: scratch arrays are allocated once per chunk.
KERNEL_CHUNK = 256

# status bits the kernels set per element
_CURVED, _DEGENERATE = 1, 2

_jit = njit(cache=True, fastmath=False, error_model="numpy")
_jit_parallel = njit(parallel=True, cache=True, fastmath=False, error_model="numpy")


# --------------------------------------------------------------------------------------------
# meshes


def p2_tets(points: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quadratic tets from linear ones: one new node at the midpoint of every unique edge.

    Parameters
    ----------
    points : (n, 3) float64
        Vertex coordinates.
    tets : (m, 4) int64
        Linear tets.

    Returns
    -------
    points10 : (n + ne, 3) float64
        The input points followed by the ``ne`` edge midpoints (sorted by edge).
    tets10 : (m, 10) int64
        ``tetra10`` connectivity; a mid-edge node is shared by every tet around its edge.
    """
    points = np.asarray(points, dtype=np.float64)
    tets = _as_tets(tets, allowed=(4,))
    n, m = points.shape[0], tets.shape[0]
    edges = np.sort(tets[:, TET10_EDGES].reshape(-1, 2), axis=1)
    unique_keys, edge_of = np.unique(edges[:, 0] * n + edges[:, 1], return_inverse=True)
    a, b = unique_keys // n, unique_keys % n
    points10 = np.concatenate([points, 0.5 * (points[a] + points[b])], axis=0)
    tets10 = np.concatenate([tets, n + edge_of.reshape(m, 6)], axis=1)
    return points10, tets10


def p1_prolongation(tets10: np.ndarray, n_nodes: int, dofs_per_node: int = DOFS_PER_NODE) -> sp.csr_matrix:
    """Linear interpolation ``(d n_nodes, d n_vertices)`` of vertex values to every node of P2 tets.

    ``tets10 (m, 10)`` as :func:`p2_tets` writes them (vertices ``0 .. n_vertices - 1`` first, the
    mid-edge nodes after them): a vertex takes its own value, a mid-edge node the mean of its
    edge's ends, so the columns span the P1 functions on the same tets. DOFs node-major.
    """
    tets10 = _as_tets(tets10, allowed=(10,))
    n_vertices = int(tets10[:, :4].max()) + 1
    mid = tets10[:, 4:].ravel()
    ends = tets10[:, TET10_EDGES].reshape(-1, 2)
    mid, first = np.unique(mid, return_index=True)
    ends = ends[first]
    rows = np.concatenate([np.arange(n_vertices), mid, mid])
    cols = np.concatenate([np.arange(n_vertices), ends[:, 0], ends[:, 1]])
    vals = np.concatenate([np.ones(n_vertices), np.full(2 * len(mid), 0.5)])
    nodal = sp.csr_matrix((vals, (rows, cols)), shape=(n_nodes, n_vertices))
    return sp.kron(nodal, sp.identity(dofs_per_node, format="csr"), format="csr")


def tet_volumes(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Signed volumes (m,) of 4- or 10-node tets from their corners; positive when positively
    oriented. Units: length^3."""
    points = np.asarray(points, dtype=np.float64)
    tets = _as_tets(tets)
    return np.linalg.det(_jacobians(points, tets)) / 6.0


def boundary_faces(tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Faces used by exactly one tet, oriented with outward normals (right-hand rule).

    Parameters
    ----------
    tets : (m, 4) or (m, 10) int64
        Positively oriented tets (orientation is what makes the normals outward).

    Returns
    -------
    faces : (k, 3) or (k, 6) int64
        Triangles ``a, b, c`` (and, for ``tetra10``, the mid-edge nodes of ``(a,b), (b,c), (c,a)``),
        in order of owner then local face.
    owner : (k,) int64
        Index of the tet each face belongs to.

    Raises
    ------
    InputError
        If a face is shared by more than two tets (non-manifold mesh).
    """
    tets = _as_tets(tets)
    faces, owner, local_face = tet_boundary_faces(tets)
    if tets.shape[1] == 10:
        mid = _tet10_mid_node_table()                                  # (4, 4) local corner pair -> node
        face_local = TET_FACES[local_face]                              # (k, 3)
        mids = mid[face_local[:, TRI6_EDGES[:, 0]], face_local[:, TRI6_EDGES[:, 1]]]
        faces = np.concatenate([faces, tets[owner[:, None], mids]], axis=1)
    return faces, owner


# --------------------------------------------------------------------------------------------
# material and element matrices


def elasticity_matrix(youngs_modulus: float, poisson_ratio: float) -> np.ndarray:
    """Isotropic elasticity matrix (6, 6), Voigt ``[xx, yy, zz, yz, xz, xy]``, engineering shear.

    ``sigma = C @ [e_xx, e_yy, e_zz, 2 e_yz, 2 e_xz, 2 e_xy]``; units of ``youngs_modulus`` (Pa).
    """
    lam, mu = _lame(youngs_modulus, poisson_ratio)
    C = np.zeros((6, 6))
    C[:3, :3] = lam
    C[np.arange(3), np.arange(3)] = lam + 2.0 * mu
    C[np.arange(3, 6), np.arange(3, 6)] = mu
    return C


def tet_element_stiffness(points: np.ndarray, tets: np.ndarray, youngs_modulus, poisson_ratio: float) -> np.ndarray:
    """Element stiffness matrices of P1 or P2 tets (chosen by ``tets.shape[1]``).

    Parameters
    ----------
    points : (n, 3) float64
        Node coordinates (length).
    tets : (m, 4) or (m, 10) int64
        Positively oriented, straight-edged tets.
    youngs_modulus : float or (m,) float64
        Young's modulus (Pa), per element if an array.
    poisson_ratio : float
        Poisson's ratio, in (-1, 0.5).

    Returns
    -------
    (m, 3k, 3k) float64
        Symmetric element matrices (N/length), DOFs ordered as ``node_dofs(tets, 3)``, k = 4 or 10.
    """
    points, tets = _mesh_arrays(points, tets)
    m, k = tets.shape
    lam, mu = _lame(1.0, poisson_ratio)
    E = _per_element(youngs_modulus, m, "youngs_modulus")
    K = np.empty((m, 3 * k, 3 * k))
    status = np.empty(m, np.uint8)
    _stiffness_kernel(points, tets, E, lam, mu, *_stiffness_terms(k), K, status)
    _raise_invalid(status)
    return K


def tet_stiffness(points: np.ndarray, tets: np.ndarray, youngs_modulus, poisson_ratio: float) -> sp.csr_matrix:
    """Global stiffness (3n, 3n) CSR of P1 or P2 tets; arguments as ``tet_element_stiffness``.

    ``n = points.shape[0]``; nodes used by no tet have empty rows. Symmetric positive
    semi-definite, with the 6 rigid-body modes of each connected part in its null space.
    """
    points = np.asarray(points, dtype=np.float64)
    tets = _as_tets(tets)
    Ke = tet_element_stiffness(points, tets, youngs_modulus, poisson_ratio)
    return AssemblyPattern(node_dofs(tets, DOFS_PER_NODE), DOFS_PER_NODE * points.shape[0]).matrix(Ke)


# --------------------------------------------------------------------------------------------
# stress recovery


def tet_stresses(points: np.ndarray, tets: np.ndarray, u: np.ndarray, youngs_modulus,
                 poisson_ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """Stresses at the stiffness quadrature points of each tet.

    Parameters
    ----------
    points, tets, youngs_modulus, poisson_ratio
        As ``tet_element_stiffness``.
    u : (3n,) float64
        Nodal displacements, node-major (length).

    Returns
    -------
    sigma : (m, q, 6) float64
        Voigt stresses ``[xx, yy, zz, yz, xz, xy]`` (Pa); q = 1 (centroid) for P1, 4 for P2.
    positions : (m, q, 3) float64
        Coordinates of those points.
    """
    points, tets = _mesh_arrays(points, tets)
    sigma, positions, _ = _stresses_at(points, tets, u, youngs_modulus, poisson_ratio,
                                       QUADRATURE[tets.shape[1]][0], with_positions=True)
    return sigma, positions


def nodal_stresses(points: np.ndarray, tets: np.ndarray, u: np.ndarray, youngs_modulus,
                   poisson_ratio: float) -> np.ndarray:
    """Nodal stresses (n, 6), Voigt (Pa): volume-weighted average over the tets around each node.

    Each tet contributes its own stress *at the node*: P1 the constant element stress; P2 the
    element's linear stress field evaluated exactly at its 10 nodes (the gradient of a quadratic on
    a straight tet is linear, so this is evaluation, not extrapolation from quadrature points).
    Nodes used by no tet get 0. Arguments as ``tet_stresses``.
    """
    points, tets = _mesh_arrays(points, tets)
    k = tets.shape[1]
    sigma, _, weight = _stresses_at(points, tets, u, youngs_modulus, poisson_ratio, _node_barycentric(k))
    n = points.shape[0]
    total, out = np.zeros(n), np.zeros((n, 6))
    _volume_weighted_sum(tets, sigma, weight, out, total)              # weight = volume > 0
    used = total > 0
    out[used] /= total[used, None]
    return out


# --------------------------------------------------------------------------------------------
# loads


def body_force_load(points: np.ndarray, tets: np.ndarray, body_force) -> np.ndarray:
    """Consistent nodal forces (3n,) (N) of a body force density uniform over each tet.

    Parameters
    ----------
    points : (n, 3) float64
    tets : (m, 4) or (m, 10) int64
        Straight-edged tets.
    body_force : (3,) or (m, 3) float64
        Force per unit volume (N/length^3), the same everywhere or per element (e.g. rho * g).

    Notes
    -----
    ``F_i = b int N_i dV`` in closed form (``BODY_FORCE_WEIGHTS``): P1 corners V/4; P2 corners
    -V/20 and mid-edge nodes V/5. Summed over nodes it is exactly ``V b``.
    """
    points = np.asarray(points, dtype=np.float64)
    tets = _as_tets(tets)
    m, k = tets.shape
    _check_midpoints(points, tets[:, :4], tets[:, 4:], TET10_EDGES)
    b = np.broadcast_to(np.asarray(body_force, dtype=np.float64), (m, 3))
    volumes = np.abs(tet_volumes(points, tets))
    fe = volumes[:, None, None] * BODY_FORCE_WEIGHTS[k][None, :, None] * b[:, None, :]  # (m, k, 3)
    return assemble_vector(fe.reshape(m, -1), node_dofs(tets, DOFS_PER_NODE), DOFS_PER_NODE * points.shape[0])


def surface_traction_load(points: np.ndarray, faces: np.ndarray, traction) -> np.ndarray:
    """Consistent nodal forces (3n,) (N) of a traction uniform over each triangle.

    Parameters
    ----------
    points : (n, 3) float64
    faces : (k, 3) or (k, 6) int64
        Flat 3-node or straight-edged 6-node triangles (as ``boundary_faces`` returns).
    traction : (3,) or (k, 3) float64
        Force per unit area (Pa), the same on every face or per face.

    Notes
    -----
    ``F_i = t int N_i dA`` in closed form (``TRACTION_WEIGHTS``): 3-node corners A/3; 6-node
    corners 0 and mid-edge nodes A/3. Summed over nodes it is exactly ``A t``.
    """
    points = np.asarray(points, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if faces.ndim != 2 or faces.shape[1] not in TRACTION_WEIGHTS:
        raise InputError(f"faces must be (k, 3) or (k, 6) node indices, got shape {faces.shape}")
    k, nn = faces.shape
    _check_midpoints(points, faces[:, :3], faces[:, 3:], TRI6_EDGES)
    x = points[faces[:, :3]]
    areas = 0.5 * np.linalg.norm(np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), axis=1)
    t = np.broadcast_to(np.asarray(traction, dtype=np.float64), (k, 3))
    fe = areas[:, None, None] * TRACTION_WEIGHTS[nn][None, :, None] * t[:, None, :]  # (k, nn, 3)
    return assemble_vector(fe.reshape(k, -1), node_dofs(faces, DOFS_PER_NODE), DOFS_PER_NODE * points.shape[0])


# --------------------------------------------------------------------------------------------
# helpers


def _as_tets(tets, allowed=(4, 10)) -> np.ndarray:
    tets = np.asarray(tets, dtype=np.int64)
    if tets.ndim != 2 or tets.shape[1] not in allowed:
        raise InputError(f"tets must be (m, k) node indices with k in {allowed}, got shape {tets.shape}")
    return tets


def _lame(youngs_modulus, poisson_ratio: float) -> tuple:
    nu = float(poisson_ratio)
    if not -1.0 < nu < 0.5:
        raise InputError(f"poisson_ratio must lie in (-1, 0.5), got {nu}")
    lam = youngs_modulus * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    mu = youngs_modulus / (2.0 * (1.0 + nu))
    return lam, mu


def _per_element(value, m: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        return np.full(m, float(arr))
    if arr.shape != (m,):
        raise InputError(f"{name} must be a scalar or one value per element ({m},), got shape {arr.shape}")
    return arr


def _jacobians(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """(m, 3, 3) with column c = x_{c+1} - x_0: d x / d (L1, L2, L3)."""
    x = points[tets[:, :4]]
    return np.transpose(x[:, 1:] - x[:, :1], (0, 2, 1))


def _tet10_mid_node_table() -> np.ndarray:
    """(4, 4) symmetric: local node of the mid-edge node between local corners i and j."""
    table = np.full((4, 4), -1, dtype=np.int64)
    table[TET10_EDGES[:, 0], TET10_EDGES[:, 1]] = np.arange(4, 10)
    table[TET10_EDGES[:, 1], TET10_EDGES[:, 0]] = np.arange(4, 10)
    return table


def _node_barycentric(k: int) -> np.ndarray:
    """(k, 4) barycentric coordinates of the k local nodes."""
    corners = np.eye(4)
    if k == 4:
        return corners
    return np.concatenate([corners, 0.5 * (corners[TET10_EDGES[:, 0]] + corners[TET10_EDGES[:, 1]])])


def _shape_derivatives(k: int, bary: np.ndarray) -> np.ndarray:
    """dN_a / dL_c (q, k, 4) at barycentric points ``bary`` (q, 4)."""
    q = bary.shape[0]
    if k == 4:
        return np.broadcast_to(np.eye(4), (q, 4, 4)).copy()
    dN = np.zeros((q, 10, 4))
    dN[:, np.arange(4), np.arange(4)] = 4.0 * bary - 1.0
    i, j = TET10_EDGES[:, 0], TET10_EDGES[:, 1]
    dN[:, 4 + np.arange(6), i] = 4.0 * bary[:, j]
    dN[:, 4 + np.arange(6), j] = 4.0 * bary[:, i]
    return dN


def _check_midpoints(points: np.ndarray, corners: np.ndarray, mids: np.ndarray, edges: np.ndarray) -> None:
    """Raise InputError unless every mid-edge node sits at its edge midpoint (straight edges)."""
    if mids.shape[1] == 0:
        return
    points = np.ascontiguousarray(points, dtype=np.float64)
    corners = np.ascontiguousarray(corners, dtype=np.int64)
    mids = np.ascontiguousarray(mids, dtype=np.int64)
    _check_node_indices(corners, points.shape[0])
    _check_node_indices(mids, points.shape[0])
    status = np.empty(corners.shape[0], np.uint8)
    _curved_kernel(points, corners, mids, np.ascontiguousarray(edges, dtype=np.int64), status)
    _raise_invalid(status)


def _raise_invalid(status: np.ndarray) -> None:
    """InputError for the first kind of invalid element flagged in the kernels' ``status``."""
    if not status.any():
        return
    if np.any(status & _CURVED):
        raise InputError("quadratic elements must be straight-edged (mid-edge nodes at edge midpoints); "
                         "curved elements are not supported")
    bad = (status & _DEGENERATE) != 0
    raise InputError(f"{int(bad.sum())} tets are inverted or degenerate (first: tet {int(np.argmax(bad))}); "
                     "tets must be positively oriented with non-zero volume")


def _check_node_indices(elements: np.ndarray, n: int) -> None:
    if elements.size and (elements.min() < 0 or elements.max() >= n):
        raise InputError(f"element node indices must lie in [0, {n}), got [{elements.min()}, {elements.max()}]")


def _mesh_arrays(points, tets) -> tuple[np.ndarray, np.ndarray]:
    """Contiguous float64 points (n, 3) and int64 tets (m, 4|10) for the kernels, indices checked."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    tets = np.ascontiguousarray(_as_tets(tets))
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points must be (n, 3) coordinates, got shape {points.shape}")
    _check_node_indices(tets, points.shape[0])
    return points, tets


@functools.lru_cache(maxsize=None)
def _stiffness_terms(k: int) -> tuple[np.ndarray, ...]:
    """The quadrature of ``int g_a g_b^T dV`` factored through the barycentric gradients.

    With ``g_a = sum_c dN_a/dL_c grad L_c`` (grad L constant on a straight tet),
    ``int g_a g_b^T dV = V sum_{c,d} M[a,c,b,d] grad L_c grad L_d^T`` where
    ``M[a,c,b,d] = sum_q w_q dN_a/dL_c(x_q) dN_b/dL_d(x_q)`` is the rule of ``QUADRATURE[k]``
    applied to the (element-independent) shape-function derivatives. Returns, for the node pairs
    a <= b in row-major order, ``pair_a, pair_b (k(k+1)/2,)``, the offsets ``start`` into the
    nonzero terms and the terms' ``c, d, M`` (1 term per P1 pair; 1, 2 or 4 for P2).
    """
    bary, weights = QUADRATURE[k]
    M = np.einsum("q,qac,qbd->acbd", weights, _shape_derivatives(k, bary), _shape_derivatives(k, bary))
    pair_a, pair_b, start, tc, td, tw = [], [], [0], [], [], []
    for a in range(k):
        for b in range(a, k):
            c, d = np.nonzero(M[a, :, b, :])
            pair_a.append(a)
            pair_b.append(b)
            tc.extend(c)
            td.extend(d)
            tw.extend(M[a, c, b, d])
            start.append(len(tc))
    ints = [np.array(v, dtype=np.int64) for v in (pair_a, pair_b, start, tc, td)]
    return (*ints, np.array(tw, dtype=np.float64))


def _stresses_at(points, tets, u, youngs_modulus, poisson_ratio, bary, with_positions=False):
    """Voigt stresses (m, q, 6) at barycentric points ``bary`` (q, 4) of every tet, their
    positions (m, q, 3) (or (0, q, 3) unless ``with_positions``) and the volumes (m,)."""
    m, k = tets.shape
    u = np.ascontiguousarray(u, dtype=np.float64)
    if u.shape != (DOFS_PER_NODE * points.shape[0],):
        raise InputError(f"u must have shape ({DOFS_PER_NODE * points.shape[0]},), got {u.shape}")
    E = _per_element(youngs_modulus, m, "youngs_modulus")
    C = elasticity_matrix(1.0, poisson_ratio)
    q = bary.shape[0]
    sigma, volumes, status = np.empty((m, q, 6)), np.empty(m), np.empty(m, np.uint8)
    positions = np.empty((m if with_positions else 0, q, 3))
    _stress_kernel(points, tets, u, E, C, _shape_derivatives(k, bary), np.ascontiguousarray(bary),
                   sigma, positions, volumes, status)
    _raise_invalid(status)
    return sigma, positions, volumes


# --------------------------------------------------------------------------------------------
# kernels (numba): per-element formulas


@_jit
def _edge_is_curved(points, a, b, mid) -> bool:
    """Whether node ``mid`` sits more than MIDPOINT_RTOL * |b - a| off the midpoint of a-b."""
    off = 0.0
    span = 0.0
    for i in range(3):
        d = points[mid, i] - 0.5 * (points[a, i] + points[b, i])
        off += d * d
        span += (points[b, i] - points[a, i]) ** 2
    return np.sqrt(off) > MIDPOINT_RTOL * np.sqrt(span)


@_jit
def _tet_geometry(points, tets, e, grad_L):
    """Barycentric gradients grad_L (4, 3) (row c = grad L_c) and volume of tet e, and its status:
    _CURVED if a P2 mid-edge node is off its edge midpoint, _DEGENERATE if the volume is below
    DEGENERATE_VOLUME_RTOL * (longest edge)^3 (inverted or flat)."""
    status = 0
    if tets.shape[1] == 10:
        for s in range(6):
            if _edge_is_curved(points, tets[e, TET10_EDGES[s, 0]], tets[e, TET10_EDGES[s, 1]], tets[e, 4 + s]):
                status |= _CURVED
    i0 = tets[e, 0]
    # J columns x_c - x_0 (c = 1..3): j1, j2, j3
    j1x, j1y, j1z = points[tets[e, 1], 0] - points[i0, 0], points[tets[e, 1], 1] - points[i0, 1], points[tets[e, 1], 2] - points[i0, 2]
    j2x, j2y, j2z = points[tets[e, 2], 0] - points[i0, 0], points[tets[e, 2], 1] - points[i0, 1], points[tets[e, 2], 2] - points[i0, 2]
    j3x, j3y, j3z = points[tets[e, 3], 0] - points[i0, 0], points[tets[e, 3], 1] - points[i0, 1], points[tets[e, 3], 2] - points[i0, 2]
    # rows of J^-1 are (j2 x j3, j3 x j1, j1 x j2) / det
    c1x, c1y, c1z = j2y * j3z - j2z * j3y, j2z * j3x - j2x * j3z, j2x * j3y - j2y * j3x
    c2x, c2y, c2z = j3y * j1z - j3z * j1y, j3z * j1x - j3x * j1z, j3x * j1y - j3y * j1x
    c3x, c3y, c3z = j1y * j2z - j1z * j2y, j1z * j2x - j1x * j2z, j1x * j2y - j1y * j2x
    det = j1x * c1x + j1y * c1y + j1z * c1z
    volume = det / 6.0
    longest = 0.0
    for s in range(6):
        a, b = tets[e, TET10_EDGES[s, 0]], tets[e, TET10_EDGES[s, 1]]
        d2 = 0.0
        for i in range(3):
            d2 += (points[b, i] - points[a, i]) ** 2
        longest = max(longest, np.sqrt(d2))
    if volume <= DEGENERATE_VOLUME_RTOL * longest**3:
        status |= _DEGENERATE
        return volume, status
    grad_L[1, 0], grad_L[1, 1], grad_L[1, 2] = c1x / det, c1y / det, c1z / det
    grad_L[2, 0], grad_L[2, 1], grad_L[2, 2] = c2x / det, c2y / det, c2z / det
    grad_L[3, 0], grad_L[3, 1], grad_L[3, 2] = c3x / det, c3y / det, c3z / det
    for i in range(3):
        grad_L[0, i] = -(grad_L[1, i] + grad_L[2, i] + grad_L[3, i])
    return volume, status


@_jit
def _shape_gradients(dN, grad_L, G):
    """Cartesian shape-function gradients G (q, k, 3) = dN (q, k, 4) @ grad_L (4, 3)."""
    for q in range(dN.shape[0]):
        for a in range(dN.shape[1]):
            for i in range(3):
                G[q, a, i] = (dN[q, a, 0] * grad_L[0, i] + dN[q, a, 1] * grad_L[1, i]
                              + dN[q, a, 2] * grad_L[2, i] + dN[q, a, 3] * grad_L[3, i])


@_jit_parallel
def _curved_kernel(points, corners, mids, edges, status):
    for e in prange(corners.shape[0]):
        st = 0
        for s in range(edges.shape[0]):
            if _edge_is_curved(points, corners[e, edges[s, 0]], corners[e, edges[s, 1]], mids[e, s]):
                st = _CURVED
        status[e] = st


@_jit_parallel
def _stiffness_kernel(points, tets, youngs_modulus, lam, mu, pair_a, pair_b, start, term_c, term_d,
                      term_m, out, status):
    """K_e (3k, 3k) by the isotropic closed form (module docstring), ``int g_a g_b^T dV`` from
    the factored quadrature of :func:`_stiffness_terms`; status per tet as in _tet_geometry."""
    m = tets.shape[0]
    n_chunks = (m + KERNEL_CHUNK - 1) // KERNEL_CHUNK
    for chunk in prange(n_chunks):
        grad_L, P, H = np.empty((4, 3)), np.empty((4, 4, 3, 3)), np.empty((3, 3))
        for e in range(chunk * KERNEL_CHUNK, min(m, (chunk + 1) * KERNEL_CHUNK)):
            volume, st = _tet_geometry(points, tets, e, grad_L)
            status[e] = st
            if st:
                continue
            for c in range(4):                                      # grad L_c grad L_d^T
                for d in range(4):
                    for i in range(3):
                        for j in range(3):
                            P[c, d, i, j] = grad_L[c, i] * grad_L[d, j]
            E = youngs_modulus[e]
            for pair in range(pair_a.shape[0]):
                a, b = pair_a[pair], pair_b[pair]
                for i in range(3):
                    for j in range(3):
                        H[i, j] = 0.0
                for t in range(start[pair], start[pair + 1]):       # H = int g_a g_b^T dV
                    c, d, w = term_c[t], term_d[t], term_m[t] * volume
                    for i in range(3):
                        for j in range(3):
                            H[i, j] += w * P[c, d, i, j]
                mu_dots = mu * (H[0, 0] + H[1, 1] + H[2, 2])
                for i in range(3):
                    for j in range(i if a == b else 0, 3):
                        v = mu * H[j, i] + lam * H[i, j]
                        if i == j:
                            v += mu_dots
                        v *= E
                        out[e, 3 * a + i, 3 * b + j] = v
                        out[e, 3 * b + j, 3 * a + i] = v


@_jit_parallel
def _stress_kernel(points, tets, u, youngs_modulus, C, dN, bary, sigma, positions, volumes, status):
    """Voigt stresses sigma (m, q, 6) = E C eps at the q points (dN, bary); positions (if it has
    m rows) and volumes per tet; status per tet as in _tet_geometry."""
    m, k = tets.shape
    nq = dN.shape[0]
    want_positions = positions.shape[0] == m
    n_chunks = (m + KERNEL_CHUNK - 1) // KERNEL_CHUNK
    for chunk in prange(n_chunks):
        grad_L, G = np.empty((4, 3)), np.empty((nq, k, 3))
        grad_u, strain = np.empty((3, 3)), np.empty(6)
        for e in range(chunk * KERNEL_CHUNK, min(m, (chunk + 1) * KERNEL_CHUNK)):
            volume, st = _tet_geometry(points, tets, e, grad_L)
            status[e] = st
            volumes[e] = volume
            if st:
                continue
            _shape_gradients(dN, grad_L, G)
            E = youngs_modulus[e]
            for q in range(nq):
                for j in range(3):                                  # du_j / dx_i
                    for i in range(3):
                        g = 0.0
                        for a in range(k):
                            g += G[q, a, i] * u[3 * tets[e, a] + j]
                        grad_u[j, i] = g
                strain[0], strain[1], strain[2] = grad_u[0, 0], grad_u[1, 1], grad_u[2, 2]
                strain[3] = grad_u[1, 2] + grad_u[2, 1]
                strain[4] = grad_u[0, 2] + grad_u[2, 0]
                strain[5] = grad_u[0, 1] + grad_u[1, 0]
                for r in range(6):
                    s = 0.0
                    for c in range(6):
                        s += C[r, c] * strain[c]
                    sigma[e, q, r] = s * E
                if want_positions:
                    for i in range(3):
                        x = 0.0
                        for c in range(4):
                            x += bary[q, c] * points[tets[e, c], i]
                        positions[e, q, i] = x


@_jit
def _volume_weighted_sum(tets, sigma, weight, out, total):
    """out[node] += weight * sigma at the node, total[node] += weight, over all tets (serial)."""
    m, k = tets.shape
    for e in range(m):
        w = weight[e]
        for a in range(k):
            node = tets[e, a]
            total[node] += w
            for c in range(6):
                out[node, c] += sigma[e, a, c] * w
