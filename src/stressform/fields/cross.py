"""Cross fields on triangle meshes: frames, matchings, singularities and constrained completion.

A *cross* is a set of four unit tangent vectors ``{X, n x X, -X, -n x X}`` in the plane of a face.
It is stored as any one of them, a representative direction ``direction (m, 3)``; its angle in the
face frame (:func:`face_frames`) is ``theta_f`` and the cross is invariant under
``theta_f -> theta_f + k pi/2``.

Conventions (used by :mod:`stressform.param` too):

* Face ``f``'s frame is ``(e1, e2, n)``: ``e1`` along its edge ``F[f, 0] -> F[f, 1]``, ``n`` the unit
  normal (right-hand rule), ``e2 = n x e1``. Angles are counter-clockwise about ``n``.
* Transport across an interior edge shared by faces ``f`` and ``g`` is the rotation that unfolds
  ``g`` into the plane of ``f`` about the shared edge (Levi-Civita transport of the discrete
  surface). In angles it adds ``kappa_fg = alpha_g - alpha_f``, where ``alpha_f`` and ``alpha_g``
  are the angles of the shared edge vector in the two frames (paper 001 §6.3's ``kappa_ij``).
* The *period jump* ``p_fg in {0, 1, 2, 3}`` of an edge is the number of quarter turns (CCW about
  ``n_g``) from the transported representative of ``f`` to the representative of ``g``:
  ``theta_g ~ theta_f + kappa_fg + p_fg pi/2``. For the reverse order, ``p_gf = -p_fg mod 4``.

Completion follows paper 001 §6.3 (fixed salient faces, smoothest completion), with the
representation-vector formulation instead of Bommes et al. 2009's greedy mixed-integer angles:
``z_f = exp(4 i theta_f)`` removes the integer unknowns, the smoothness energy becomes the
quadratic ``sum_e w_e |z_g - exp(4 i kappa_fg) z_f|^2`` (Knöppel et al. 2013, "Globally optimal
direction fields") and the fixed faces are hard constraints. Both minimize the same discrete
Dirichlet energy of the cross field up to the choice of its penalty (``1 - cos 4 delta`` against
``delta^2``), so they agree for smooth fields and place singularities alike.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from stressform.geometry.topology import (
    edges,
    face_areas,
    face_normals,
    half_edges,
    non_manifold_vertices,
)

logger = logging.getLogger(__name__)

__all__ = [
    "boundary_aligned_constraints",
    "complete_cross_field",
    "cross_angles",
    "cross_field_matching",
    "cross_field_singularities",
    "directions_from_angles",
    "face_frames",
    "interior_edge_faces",
    "interior_vertices",
    "vertex_angle_defects",
]

#: Length below which a projected direction counts as zero (no direction in that face): far above
#: round-off of unit vectors (1e-16) and far below any direction someone meant to give.
DIRECTION_ZERO = 1e-9

#: Relative shift of the shift-invert eigen solve of an unconstrained completion: the connection
#: Laplacian is positive semi-definite with its smallest eigenvalue near 0, so shifting by a tiny
#: negative multiple of its largest diagonal entry keeps ``L - sigma M`` positive definite.
EIGEN_SHIFT = 1e-8


def face_frames(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orthonormal tangent frame of every face.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles, consistently oriented.

    Returns
    -------
    e1, e2, n : (m, 3) float64 each
        ``e1`` the unit vector along ``V[F[:, 1]] - V[F[:, 0]]``, ``n`` the unit normal (right-hand
        rule on the face's vertex order), ``e2 = n x e1``. For zero-area faces ``n`` is zero and
        ``e2`` is any unit vector orthogonal to ``e1`` (so the frame stays usable, if arbitrary).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    e1 = V[F[:, 1]] - V[F[:, 0]]
    length = np.linalg.norm(e1, axis=1)
    e1 = np.where(length[:, None] > 0, e1 / np.where(length > 0, length, 1.0)[:, None],
                  np.array([1.0, 0.0, 0.0]))
    n = face_normals(V, F)
    e2 = np.cross(n, e1)
    bad = np.linalg.norm(e2, axis=1) < 0.5
    if np.any(bad):                                    # zero-area faces: any orthogonal vector
        helper = np.where(np.abs(e1[bad, 0:1]) < 0.9, np.array([1.0, 0.0, 0.0]),
                          np.array([0.0, 1.0, 0.0]))
        w = np.cross(e1[bad], helper)
        e2[bad] = w / np.linalg.norm(w, axis=1)[:, None]
    return e1, e2, n


def cross_angles(V: np.ndarray, F: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angle of each face's representative direction in its frame.

    Parameters
    ----------
    V, F : mesh
    direction : (m, 3) float64
        A representative of each face's cross; it is projected onto the face plane.

    Returns
    -------
    theta : (m,) float64
        Radians in ``(-pi, pi]``, CCW from ``e1`` about ``n``; 0 where the direction is missing.
    valid : (m,) bool
        False where the projected direction is shorter than :data:`DIRECTION_ZERO`.
    """
    e1, e2, _ = face_frames(V, F)
    d = np.asarray(direction, dtype=np.float64).reshape(-1, 3)
    x = np.einsum("ij,ij->i", d, e1)
    y = np.einsum("ij,ij->i", d, e2)
    valid = np.hypot(x, y) > DIRECTION_ZERO
    theta = np.where(valid, np.arctan2(y, x), 0.0)
    return theta, valid


def directions_from_angles(V: np.ndarray, F: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Unit representative ``cos(theta) e1 + sin(theta) e2`` per face: ``(m, 3)``."""
    e1, e2, _ = face_frames(V, F)
    return np.cos(theta)[:, None] * e1 + np.sin(theta)[:, None] * e2


def interior_edge_faces(F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Interior manifold edges with their two faces, oriented.

    An edge counts when exactly two faces use it and they traverse it in opposite directions
    (consistent orientation); other edges are treated as boundary by the cross-field and
    parametrization code.

    Parameters
    ----------
    F : (m, 3) int64

    Returns
    -------
    edge_faces : (k, 2) int64
        ``(f, g)``: ``f`` is the face whose half-edge runs ``a -> b``, ``g`` the one running
        ``b -> a``.
    edge_vertices : (k, 2) int64
        ``(a, b)``.
    edge_local : (k, 2) int64
        Local index ``kf, kg`` of the half-edge in ``f`` and ``g`` (``3*f + kf`` is ``a -> b``).
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    _, face_edge = edges(F)
    eid = face_edge.ravel()
    counts = np.bincount(eid, minlength=int(eid.max()) + 1 if eid.size else 0)
    order = np.argsort(eid, kind="stable")
    pairs = order[counts[eid[order]] == 2].reshape(-1, 2)      # two half-edges per edge
    he = half_edges(F)
    opposite = he[pairs[:, 0], 0] == he[pairs[:, 1], 1]
    pairs = pairs[opposite]
    return (pairs // 3).astype(np.int64), he[pairs[:, 0]].astype(np.int64), (pairs % 3).astype(np.int64)


def _edge_angle(V, F, e1, e2, a, b, f):
    """Angle of the 3D vector ``V[b] - V[a]`` in the frame of faces ``f``: ``(k,)``."""
    d = V[b] - V[a]
    return np.arctan2(np.einsum("ij,ij->i", d, e2[f]), np.einsum("ij,ij->i", d, e1[f]))


def _transport_angles(V: np.ndarray, F: np.ndarray, edge_faces: np.ndarray,
                      edge_vertices: np.ndarray) -> np.ndarray:
    """``kappa_fg = alpha_g - alpha_f`` per interior edge (see the module notes): ``(k,)``."""
    e1, e2, _ = face_frames(V, F)
    a, b = edge_vertices[:, 0], edge_vertices[:, 1]
    return (_edge_angle(V, F, e1, e2, a, b, edge_faces[:, 1])
            - _edge_angle(V, F, e1, e2, a, b, edge_faces[:, 0]))


def _wrap(x: np.ndarray, period: float) -> np.ndarray:
    """Map ``x`` into ``[-period/2, period/2)``."""
    return x - period * np.floor(x / period + 0.5)


def cross_field_matching(V: np.ndarray, F: np.ndarray, direction: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Period jumps of a cross field across the interior edges.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
        Consistently oriented triangles.
    direction : (m, 3) float64
        A representative direction per face (projected onto the face plane).

    Returns
    -------
    edge_faces : (k, 2) int64
        ``(f, g)`` per interior manifold edge (:func:`interior_edge_faces`).
    period_jump : (k,) int64
        ``p_fg in 0..3``: quarter turns CCW (about ``n_g``) from the transported representative
        of ``f`` to the representative of ``g``, the ``k`` minimizing the mismatch.
    mismatch : (k,) float64
        The residual angle ``theta_g - theta_f - kappa_fg - p_fg pi/2`` in ``[-pi/4, pi/4)``
        (radians): 0 for a parallel cross field.
    kappa : (k,) float64
        Transport angle ``alpha_g - alpha_f`` per edge (radians, not wrapped).
    edge_vertices : (k, 2) int64
        ``(a, b)``: ``f`` traverses ``a -> b``.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    edge_faces, edge_vertices, _ = interior_edge_faces(F)
    theta, _ = cross_angles(V, F, direction)
    kappa = _transport_angles(V, F, edge_faces, edge_vertices)
    raw = theta[edge_faces[:, 1]] - theta[edge_faces[:, 0]] - kappa
    mismatch = _wrap(raw, 0.5 * np.pi)
    jump = np.rint((raw - mismatch) / (0.5 * np.pi)).astype(np.int64) % 4
    return edge_faces, jump, mismatch, kappa, edge_vertices


def vertex_angle_defects(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Angle defect ``2 pi - sum of corner angles`` at every vertex: ``(n,)`` radians.

    The discrete Gaussian curvature (integrated over the vertex's area); on boundary vertices the
    value has no such meaning (their geodesic curvature is ``pi - sum``).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    P = V[F]
    angles = np.empty((len(F), 3))
    for k in range(3):
        u = P[:, (k + 1) % 3] - P[:, k]
        w = P[:, (k + 2) % 3] - P[:, k]
        angles[:, k] = np.arctan2(np.linalg.norm(np.cross(u, w), axis=1), np.einsum("ij,ij->i", u, w))
    return 2.0 * np.pi - np.bincount(F.ravel(), weights=angles.ravel(), minlength=len(V))


def interior_vertices(F: np.ndarray, n: int) -> np.ndarray:
    """Vertices whose one-ring is a closed disc of interior manifold edges.

    Parameters
    ----------
    F : (m, 3) int64
    n : int
        Number of vertices.

    Returns
    -------
    interior : (n,) bool
        False on the boundary, on non-manifold or inconsistently oriented edges, at bowties and
        on unused vertices.
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    inside = np.zeros(n, dtype=bool)
    inside[F.ravel()] = True
    _, ev, _ = interior_edge_faces(F)
    # every half-edge out of an interior vertex must belong to an interior edge
    he = half_edges(F)
    key = np.int64(n)
    good = np.zeros(len(he), dtype=bool)
    if len(ev):
        good_keys = np.concatenate([ev[:, 0] * key + ev[:, 1], ev[:, 1] * key + ev[:, 0]])
        good = np.isin(he[:, 0] * key + he[:, 1], good_keys)
    inside[he[~good, 0]] = False
    inside[he[~good, 1]] = False
    # a manifold interior vertex has as many incident edges as faces, in one fan (bowties of
    # closed pieces have as many too, in several fans)
    nf = np.bincount(F.ravel(), minlength=n)
    ne = np.bincount(ev.ravel(), minlength=n)
    inside &= nf == ne
    inside[non_manifold_vertices(F, n)] = False
    return inside


def cross_field_singularities(V: np.ndarray, F: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Index of a cross field at every vertex, in quarter turns.

    For an interior vertex ``v`` with faces ``f_0 .. f_{d-1}`` counter-clockwise around it,
    ``index(v) = (K_v + sum_i delta_{f_i f_{i+1}}) / (pi/2)`` with ``K_v`` the angle defect
    (:func:`vertex_angle_defects`) and ``delta`` the matched mismatches of
    :func:`cross_field_matching` (Bommes et al. 2009 §3; Ray et al. 2008). The sum is an exact
    integer: ``+1`` is a quad-mesh vertex of valence 3, ``-1`` of valence 5. On a closed surface
    ``sum index / 4 = chi`` (Poincaré–Hopf).

    Boundary vertices, vertices on non-manifold or inconsistently oriented edges and bowtie
    vertices get index 0: their index depends on how the field meets the boundary, which the
    parametrization handles separately.

    Parameters
    ----------
    V, F : mesh (consistently oriented)
    direction : (m, 3) float64

    Returns
    -------
    index : (n,) int64
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    n = len(V)
    _, _, mismatch, _, ev = cross_field_matching(V, F, direction)
    # crossing edge a->b (f -> g order): CCW around b goes f -> g, CCW around a goes g -> f.
    turn = (np.bincount(ev[:, 1], weights=mismatch, minlength=n)
            - np.bincount(ev[:, 0], weights=mismatch, minlength=n))
    raw = (vertex_angle_defects(V, F) + turn) / (0.5 * np.pi)
    index = np.rint(raw).astype(np.int64)
    index[~interior_vertices(F, n)] = 0
    return index


def _edge_weights(V: np.ndarray, F: np.ndarray, edge_faces: np.ndarray,
                  edge_vertices: np.ndarray) -> np.ndarray:
    """Dual Dirichlet weights ``|e|^2 / (A_f + A_g)`` (length of the edge over the distance of
    the two face centres, up to a constant factor 3): ``(k,)``; dimensionless, scale invariant."""
    A = face_areas(V, F)
    length2 = np.sum((V[edge_vertices[:, 1]] - V[edge_vertices[:, 0]]) ** 2, axis=1)
    denom = A[edge_faces[:, 0]] + A[edge_faces[:, 1]]
    tiny = np.finfo(float).tiny
    return np.where(denom > tiny, length2 / np.maximum(denom, tiny), 0.0)


def _connection_differences(V: np.ndarray, F: np.ndarray, weights: np.ndarray | None = None
                            ) -> tuple[sp.csr_matrix, np.ndarray]:
    """``B (k, m)`` complex with ``(B z)_e = sqrt(w_e) (z_g - r_e z_f)`` over the interior edges
    ``e = (f, g)`` (``r_e = exp(4 i kappa_e)``, the transport of 4-fold representation vectors), so
    ``B^H B`` is the connection Laplacian; and ``edge_faces (k, 2)``. ``weights`` default to the
    dual Dirichlet weights ``|e|^2 / (A_f + A_g)``."""
    edge_faces, edge_vertices, _ = interior_edge_faces(F)
    kappa = _transport_angles(V, F, edge_faces, edge_vertices)
    w = _edge_weights(V, F, edge_faces, edge_vertices) if weights is None else np.asarray(weights, float)
    f, g = edge_faces[:, 0], edge_faces[:, 1]
    k = len(f)
    sw = np.sqrt(w)
    rows = np.concatenate([np.arange(k), np.arange(k)])
    B = sp.csr_matrix((np.concatenate([sw, -sw * np.exp(4j * kappa)]), (rows, np.concatenate([g, f]))),
                      shape=(k, len(F)))
    return B, edge_faces


def complete_cross_field(V: np.ndarray, F: np.ndarray, direction: np.ndarray,
                         fixed: np.ndarray | None, weights: np.ndarray | None = None) -> np.ndarray:
    """Smoothest cross field that keeps the crosses of the ``fixed`` faces exactly.

    Minimizes ``sum_e w_e |z_g - r_e z_f|^2`` over the representation vectors
    ``z_f = exp(4 i theta_f)`` of the free faces, with ``r_e = exp(4 i kappa_fg)`` the transport
    of a 4-fold symmetric field across edge ``e`` (module notes), the fixed faces' ``z`` given,
    then normalizes ``z`` (paper 001 §6.3 completion; representation vectors as in Knöppel et al.
    2013). With no fixed face in a connected component it takes the smallest eigenvector of
    the connection Laplacian with the face-area mass matrix there instead.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
        Consistently oriented triangles.
    direction : (m, 3) float64
        Representatives of the fixed faces' crosses (other rows are ignored).
    fixed : (m,) bool or None
        Faces whose cross is kept; ``None`` or all-False: an unconstrained smoothest field.
    weights : (k,) float64, optional
        Weight per interior edge in the order of :func:`interior_edge_faces`; default the dual
        Dirichlet weights ``|e|^2 / (A_f + A_g)``.

    Returns
    -------
    direction : (m, 3) float64
        Unit tangent representatives; rows of fixed faces are the input rows unchanged.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    m = len(F)
    direction = np.asarray(direction, dtype=np.float64).reshape(m, 3)
    fixed = np.zeros(m, dtype=bool) if fixed is None else np.asarray(fixed, dtype=bool).copy()
    theta, valid = cross_angles(V, F, direction)
    fixed &= valid
    B, edge_faces = _connection_differences(V, F, weights)
    f, g = edge_faces[:, 0], edge_faces[:, 1]
    k = len(f)
    L = (B.conj().T @ B).tocsr()
    z = np.zeros(m, dtype=np.complex128)
    z[fixed] = np.exp(4j * theta[fixed])

    from scipy.sparse.csgraph import connected_components
    adj = sp.coo_matrix((np.ones(k), (f, g)), shape=(m, m))
    _, comp = connected_components(adj, directed=False)
    has_fixed = np.bincount(comp, weights=fixed.astype(float), minlength=comp.max() + 1) > 0
    free = ~fixed & has_fixed[comp]
    if np.any(free):
        Lff = L[free][:, free].tocsc()
        rhs = -(L[free][:, fixed] @ z[fixed])
        z[free] = spla.spsolve(Lff, rhs)
    eig = ~has_fixed[comp]
    if np.any(eig):
        z[eig] = _smallest_eigenvector(L, face_areas(V, F), eig, comp)
    mag = np.abs(z)
    out_theta = np.where(mag > 0, np.angle(z) / 4.0, 0.0)
    out = directions_from_angles(V, F, out_theta)
    out[fixed] = direction[fixed]
    return out


def cross_deviation_deg(V: np.ndarray, F: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between the crosses ``a`` and ``b`` (each (m, 3) representatives) per face, degrees in
    [0, 45]: ``(m,)``."""
    ta, _ = cross_angles(V, F, a)
    tb, _ = cross_angles(V, F, b)
    d = np.abs(_wrap(ta - tb, np.pi / 2))
    return np.degrees(np.minimum(d, np.pi / 2 - d))


def smooth_cross_field(V: np.ndarray, F: np.ndarray, direction: np.ndarray, weight: np.ndarray,
                       length_scale: float) -> np.ndarray:
    """The cross field closest to ``direction`` that varies on no shorter scale than ``length_scale``.

    Minimizes ``sum_e w_e |z_g - r_e z_f|^2 + sum_f a_f |z_f - weight_f z0_f|^2`` with the
    representation vectors and transports of :func:`complete_cross_field`, ``z0_f`` the input
    crosses and ``a_f = A_f / length_scale^2`` (face area ``A_f``): the alignment term per unit
    area balances the smoothness term for variations on ``length_scale``, so detail finer than
    it (per-triangle noise of a P1 dual field, say) is smoothed out and coarser structure is
    kept. ``weight (m,)`` in [0, 1] says how much each face's cross counts (0: free). This is the
    guided smoothing of Knöppel et al. 2013 (their alignment term) with a physical scale.

    Returns unit tangent representatives (m, 3); faces where the smoothed field vanishes (the
    weight is zero everywhere in their component) get their frame's e1.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    m = len(F)
    theta, valid = cross_angles(V, F, np.asarray(direction, dtype=np.float64).reshape(m, 3))
    wt = np.where(valid, np.clip(np.asarray(weight, dtype=np.float64), 0.0, 1.0), 0.0)
    B, _ = _connection_differences(V, F)
    a = face_areas(V, F) / float(length_scale) ** 2
    A = (B.conj().T @ B + sp.diags(a * (wt > 0) + 1e-12 * a)).tocsc()
    z = spla.spsolve(A, a * wt * np.exp(4j * theta))
    out_theta = np.where(np.abs(z) > 0, np.angle(z) / 4.0, 0.0)
    return directions_from_angles(V, F, out_theta)


def _smallest_eigenvector(L: sp.csr_matrix, area: np.ndarray, sel: np.ndarray,
                          comp: np.ndarray) -> np.ndarray:
    """Smallest generalized eigenvector ``L z = lambda M z`` on each component of the faces
    ``sel``, ``M = diag(area)``; returns ``z[sel]``. Components of one face get ``z = 1``."""
    out = np.zeros(int(sel.sum()), dtype=np.complex128)
    idx = np.flatnonzero(sel)
    for c in np.unique(comp[idx]):          # one solve per unconstrained component
        faces = np.flatnonzero(comp == c)
        pos = np.searchsorted(idx, faces)
        if len(faces) < 3:
            out[pos] = 1.0
            continue
        Lc = L[faces][:, faces].tocsc()
        Mc = sp.diags(np.maximum(area[faces], np.finfo(float).tiny)).tocsc()
        sigma = -EIGEN_SHIFT * float(abs(Lc.diagonal()).max() / Mc.diagonal().max())
        _, vec = spla.eigsh(Lc, k=1, M=Mc, sigma=sigma, which="LM")
        out[pos] = vec[:, 0]
    return out


def boundary_aligned_constraints(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Crosses of the boundary faces aligned with their boundary edge.

    Parameters
    ----------
    V, F : mesh

    Returns
    -------
    direction : (m, 3) float64
        For a face with boundary edges, the unit vector along its longest boundary edge; zero
        rows elsewhere.
    fixed : (m,) bool
        The faces with at least one boundary edge (edges not interior in the sense of
        :func:`interior_edge_faces`).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    m = len(F)
    edge_faces, _, local = interior_edge_faces(F)
    interior = np.zeros(3 * m, dtype=bool)
    interior[3 * edge_faces[:, 0] + local[:, 0]] = True
    interior[3 * edge_faces[:, 1] + local[:, 1]] = True
    he = half_edges(F)
    vec = V[he[:, 1]] - V[he[:, 0]]
    length = np.linalg.norm(vec, axis=1)
    score = np.where(interior, -1.0, length).reshape(m, 3)
    best = np.argmax(score, axis=1)
    fixed = score[np.arange(m), best] > 0
    direction = np.zeros((m, 3))
    pick = 3 * np.arange(m) + best
    direction[fixed] = vec[pick[fixed]] / length[pick[fixed], None]
    return direction, fixed

