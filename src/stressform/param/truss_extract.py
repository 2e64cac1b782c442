"""Truss graph of a volume parametrization: its integer iso-curves, closed at the skin (paper 004 §4.4).

Given ``phi (n, 3)`` per vertex of a tet mesh (linear per tet, no seams), scaled so that integer
values are lattice lines, the truss nodes are the points with ``phi`` in Z^3 (paper 004 eq. 12)
and its members join lattice neighbours, ``phi(x) - phi(y) in {e_1, e_2, e_3}`` (eq. 13), traced
along the curved iso-curves ``phi_i, phi_j in Z``. The steps:

1. **Perturbation** (paper Fig. 8): every vertex value within ``perturbation`` of an integer is
   pushed to that distance on its own side; a value exactly on an integer goes to ``-eps``, or to
   ``+eps`` at a vertex that is a minimum of that coordinate over its 1-ring (so a level that only
   touches the mesh at a vertex disappears instead of growing a bubble). Deterministic; no vertex
   is left on an integer level, and ``phi`` moves by at most ``perturbation``.
2. **Face points** ``N_F``: for each triangle of the mesh and each coordinate pair ``(i, j)``, the
   integer points ``(k, l)`` inside the triangle's image in the ``(phi_i, phi_j)`` plane, where the
   curve ``gamma_ij = {phi_i = k, phi_j = l}`` pierces the face. Inside-ness comes from one
   orientation sign per (mesh edge, point), computed in the edge's canonical direction, with the
   lattice point symbolically displaced by ``(delta, delta^2)`` when it lies on the edge's line
   (simulation of simplicity). So the two tets of a face see the same points (they are identified
   by ``(face, pair, k, l)``, never by distance), and each tet sees every curve through it enter
   and leave exactly once.
3. **Interior members** ``E_i`` (§4.4.1): in each tet, the two face points of one ``(pair, k, l)``
   bound the straight piece of the curve; the third coordinate is linear along it and the lattice
   nodes are where it crosses integers (half-open intervals, so a node on a face belongs to one
   tet). A lattice node is identified by ``(tet, integer triple)`` and placed by inverting the
   tet's affine map.
4. **Boundary members** (§4.4.2): on the boundary triangles, the 2D procedure per coordinate --
   the line ``phi_i = k`` crosses two edges (edge points ``N_E``, identified by
   ``(edge, coordinate, k)``) and passes through the face points of that face with coordinate
   ``i`` equal to ``k`` (the ends of the interior curves), so the surface members close the
   lattice at the skin.
5. **Feature edges** (§4.4.3): boundary edges whose faces' normals differ by more than
   ``feature_angle_deg`` (or with other than two boundary faces) are members, split where the
   iso-surfaces cross them.
6. **Simplification** (§4.4.3): members shorter than ``min_length`` are contracted greedily,
   shortest first, the merged node keeping the position of its most constrained end (feature
   vertex > feature crossing > boundary face point > boundary edge point > lattice node > interior
   face point); nodes closer than :data:`WELD_RTOL` of the bounding-box diagonal are welded; self
   loops and duplicate members are dropped. With ``straighten=True`` the degree-2 pass-through
   points (interior face points, surface edge points off features, feature vertices where the
   feature chain runs straight) are spliced out, leaving straight members between lattice,
   boundary and feature nodes (the paper's optional contraction of ``N_F`` and ``N_E``).

Everything per face, per boundary face and per graph pass runs in numba kernels; the rest is
numpy sorting and gathering (no Python loop over elements). The reference MATLAB spent 90 % of its
run time here (paper Table 2).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from stressform.errors import InputError
from stressform.fem.tet import TET_FACES
from stressform.fem.tet import boundary_faces as tet_boundary_faces
from stressform.geometry.distance import TriangleGrid, locate_in_tets, outside_distance
from stressform.geometry.topology import face_normals

logger = logging.getLogger(__name__)

__all__ = ["FAMILY_BOUNDARY", "MIN_LENGTH_FRACTION", "NODE_BOUNDARY", "NODE_FEATURE",
           "NODE_INTERIOR", "WELD_RTOL", "TrussGraph", "extract_truss"]

#: ``node_kind`` values.
NODE_INTERIOR = 0
NODE_BOUNDARY = 1
NODE_FEATURE = 2

#: ``edge_family`` of surface and feature members (interior members carry 0, 1 or 2).
FAMILY_BOUNDARY = 3

#: Default ``min_length`` as a fraction of the mean member length of the unsimplified graph (whose
#: members are pieces of iso-curves inside single tets): members under 5 % of it come from curves
#: clipping a tet corner or passing a hair's breadth from a vertex, not from the lattice.
MIN_LENGTH_FRACTION = 0.05

#: Nodes closer than this fraction of the bounding-box diagonal are one node (1e-9: far above
#: the round-off of positions interpolated in float64, far below any member).
WELD_RTOL = 1e-9

#: Contraction ranks: the merged node keeps the position, kind and parameter of its highest rank.
_RANK_FEATURE_VERTEX = 5
_RANK_FEATURE_POINT = 4
_RANK_BOUNDARY_FACE_POINT = 3
_RANK_BOUNDARY_EDGE_POINT = 2
_RANK_LATTICE = 1
_RANK_FACE_POINT = 0

#: Greedy contraction passes (each recomputes the member lengths after the previous merges).
_CONTRACT_PASSES = 3

#: Points along a straight member's chord tested against the solid (``max_outside``), and the
#: rounds of splitting at the farthest curve point (each round halves what is left of a curve).
_INSIDE_SAMPLES = 9
_INSIDE_ROUNDS = 10

# coordinate pairs (i, j) of the curves gamma_ij; the third coordinate (along the curve) is 2 - p
_PAIR_I = np.array([0, 0, 1], dtype=np.int64)
_PAIR_J = np.array([1, 2, 2], dtype=np.int64)


@dataclass
class TrussGraph:
    """Truss layout extracted from a volume parametrization (:func:`extract_truss`).

    Attributes
    ----------
    nodes : (k, 3) float64
        Node positions (mesh units).
    node_param : (k, 3) float64
        The input ``phi`` at each node (interpolated, unperturbed): lattice nodes are within
        ``perturbation`` of an integer triple, other curve points of two integers.
    edges : (e, 2) int64
        Members (node ids, smaller first, no duplicates, no self loops).
    edge_family : (e,) int64
        Interior members: the coordinate that varies along them (0, 1, 2); surface and feature
        members: :data:`FAMILY_BOUNDARY`.
    node_kind : (k,) int8
        :data:`NODE_INTERIOR`, :data:`NODE_BOUNDARY` or :data:`NODE_FEATURE`.
    node_is_lattice : (k,) bool
        Interior lattice nodes (all three coordinates integer).
    stats : dict
        Counts per stage and ``time_*`` seconds per stage; ``bad_tet_curves`` counts curve pieces
        whose tet saw other than two face points (0 on a valid input).
    """

    nodes: np.ndarray
    node_param: np.ndarray
    edges: np.ndarray
    edge_family: np.ndarray
    node_kind: np.ndarray
    node_is_lattice: np.ndarray
    stats: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------------------------
# topology helpers
# ----------------------------------------------------------------------------------------------

def _unique_rows(rows: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Unique rows of ``rows (r, k)`` (entries in ``[0, n)``, k = 2 or 3) and the inverse map."""
    k = rows.shape[1]
    if n ** k < 2 ** 62:
        key = rows[:, 0].astype(np.int64)
        for c in range(1, k):
            key = key * np.int64(n) + rows[:, c]
        _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
        return rows[first], inverse.ravel()
    uniq, inverse = np.unique(rows, axis=0, return_inverse=True)
    return uniq, inverse.ravel()


def _mesh_topology(tets: np.ndarray, n: int):
    """Unique faces (sorted corners), tet -> faces, face -> tets, unique edges, face -> edges.

    Returns ``faces (f, 3)``, ``face_tets (f, 2)`` (-1 where a face has one tet), ``edges (g, 2)``
    and ``face_edges (f, 3)`` for the corner pairs ``(0, 1), (1, 2), (0, 2)``.
    """
    corners = np.sort(tets[:, TET_FACES].reshape(-1, 3), axis=1)
    faces, tet_face = _unique_rows(corners, n)
    nf = len(faces)
    order = np.argsort(tet_face, kind="stable")
    sorted_face = tet_face[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = sorted_face[1:] != sorted_face[:-1]
    face_tets = np.full((nf, 2), -1, dtype=np.int64)
    owner = order // 4
    face_tets[sorted_face[first], 0] = owner[first]
    face_tets[sorted_face[~first], 1] = owner[~first]
    if np.bincount(tet_face, minlength=nf).max(initial=0) > 2:
        raise InputError("tet mesh is non-manifold: a face is shared by more than two tets; "
                         "repair the mesh (analysis.repair = true)")
    pairs = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [0, 2]]])
    edges, inv = _unique_rows(pairs, n)
    face_edges = inv.reshape(3, nf).T.copy()
    return faces, face_tets, edges, face_edges


def _face_ids(query: np.ndarray, faces: np.ndarray, n: int) -> np.ndarray:
    """Index into ``faces`` (sorted corners) of each row of ``query (k, 3)``; -1 if absent."""
    q = np.sort(query, axis=1)
    if n ** 3 < 2 ** 62:
        kf = (faces[:, 0] * np.int64(n) + faces[:, 1]) * np.int64(n) + faces[:, 2]
        kq = (q[:, 0] * np.int64(n) + q[:, 1]) * np.int64(n) + q[:, 2]
        pos = np.minimum(np.searchsorted(kf, kq), len(kf) - 1)     # faces come sorted by key
        return np.where(kf[pos] == kq, pos, -1)
    _, inv = np.unique(np.concatenate([faces, q]), axis=0, return_inverse=True)   # huge meshes
    inv = inv.ravel()
    face_of = np.full(inv.max() + 1, -1, dtype=np.int64)
    face_of[inv[:len(faces)]] = np.arange(len(faces))
    return face_of[inv[len(faces):]]


# ----------------------------------------------------------------------------------------------
# step 1: perturbation
# ----------------------------------------------------------------------------------------------

def _perturb(phi: np.ndarray, edges: np.ndarray, eps: float) -> tuple[np.ndarray, int]:
    """Push vertex values off the integers (paper 004 §4.4, Fig. 8); returns the new values and
    how many were moved."""
    out = phi.copy()
    r = np.rint(phi)
    d = phi - r
    near = np.abs(d) < eps
    a, b = edges[:, 0], edges[:, 1]
    exact = near & (d == 0)
    has_lower = np.zeros(phi.shape, dtype=bool)
    for c in range(3):                                  # three coordinates, vectorized inside
        if not exact[:, c].any():
            continue
        lower_b = phi[b, c] < phi[a, c]                 # b lies below a: a is no minimum
        lower_a = phi[a, c] < phi[b, c]
        has_lower[:, c] = (np.bincount(a[lower_b], minlength=len(phi))
                           + np.bincount(b[lower_a], minlength=len(phi))) > 0
    sign = np.where(d > 0, 1.0, np.where(d < 0, -1.0, np.where(has_lower, -1.0, 1.0)))
    out[near] = r[near] + sign[near] * eps
    return out, int(np.count_nonzero(near))


# ----------------------------------------------------------------------------------------------
# numba kernels
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True)
def _side(a0, a1, b0, b1, q0, q1):
    """Sign of the lattice point ``q + (delta, delta^2)`` w.r.t. the line ``a -> b`` (SoS)."""
    o = (b0 - a0) * (q1 - a1) - (b1 - a1) * (q0 - a0)
    if o > 0.0:
        return 1
    if o < 0.0:
        return -1
    d = a1 - b1                       # coefficient of delta
    if d > 0.0:
        return 1
    if d < 0.0:
        return -1
    d = b0 - a0                       # coefficient of delta^2
    if d > 0.0:
        return 1
    if d < 0.0:
        return -1
    return 0                          # the edge projects to a point: a degenerate face


@numba.njit(cache=True)
def _face_points_kernel(F, phi, pair_i, pair_j):
    """Integer points of every coordinate pair inside every face's image (module step 2).

    ``F (f, 3)`` sorted corners, ``phi (n, 3)`` perturbed. Returns ``face (p,)``, ``pair (p,)``,
    ``kl (p, 2)`` and barycentric coordinates ``bary (p, 3)`` on the face's corners.
    """
    nf = F.shape[0]
    bound = 0
    for f in range(nf):
        for p in range(3):
            i = pair_i[p]
            j = pair_j[p]
            lo_i = min(phi[F[f, 0], i], min(phi[F[f, 1], i], phi[F[f, 2], i]))
            hi_i = max(phi[F[f, 0], i], max(phi[F[f, 1], i], phi[F[f, 2], i]))
            lo_j = min(phi[F[f, 0], j], min(phi[F[f, 1], j], phi[F[f, 2], j]))
            hi_j = max(phi[F[f, 0], j], max(phi[F[f, 1], j], phi[F[f, 2], j]))
            bound += (int(np.floor(hi_i)) - int(np.floor(lo_i))) * \
                     (int(np.floor(hi_j)) - int(np.floor(lo_j)))
    out_face = np.empty(bound, np.int64)
    out_pair = np.empty(bound, np.int64)
    out_kl = np.empty((bound, 2), np.int64)
    out_bary = np.empty((bound, 3))
    ea = np.array([0, 1, 0])
    eb = np.array([1, 2, 2])
    sides = np.empty(3, np.int64)
    cnt = 0
    for f in range(nf):
        for p in range(3):
            i = pair_i[p]
            j = pair_j[p]
            u0, v0 = phi[F[f, 0], i], phi[F[f, 0], j]
            u1, v1 = phi[F[f, 1], i], phi[F[f, 1], j]
            u2, v2 = phi[F[f, 2], i], phi[F[f, 2], j]
            k0 = int(np.floor(min(u0, min(u1, u2)))) + 1
            k1 = int(np.floor(max(u0, max(u1, u2))))
            l0 = int(np.floor(min(v0, min(v1, v2)))) + 1
            l1 = int(np.floor(max(v0, max(v1, v2))))
            if k1 < k0 or l1 < l0:
                continue
            det = (u1 - u0) * (v2 - v0) - (v1 - v0) * (u2 - u0)
            for k in range(k0, k1 + 1):
                for l in range(l0, l1 + 1):
                    # one call site for the three edges, each in its canonical (sorted) direction
                    for e in range(3):
                        a = F[f, ea[e]]
                        b = F[f, eb[e]]
                        sides[e] = _side(phi[a, i], phi[a, j], phi[b, i], phi[b, j],
                                         float(k), float(l))
                    # face cycle 0->1->2->0 runs edge (0, 2) backwards
                    if sides[0] == 0 or sides[0] != sides[1] or sides[2] != -sides[0]:
                        continue
                    if det != 0.0:
                        w1 = ((k - u0) * (v2 - v0) - (l - v0) * (u2 - u0)) / det
                        w2 = ((u1 - u0) * (l - v0) - (v1 - v0) * (k - u0)) / det
                    else:
                        w1 = 1.0 / 3.0
                        w2 = 1.0 / 3.0
                    w1 = min(max(w1, 0.0), 1.0)
                    w2 = min(max(w2, 0.0), 1.0)
                    w0 = max(1.0 - w1 - w2, 0.0)
                    s = w0 + w1 + w2
                    out_face[cnt] = f
                    out_pair[cnt] = p
                    out_kl[cnt, 0] = k
                    out_kl[cnt, 1] = l
                    out_bary[cnt, 0] = w0 / s
                    out_bary[cnt, 1] = w1 / s
                    out_bary[cnt, 2] = w2 / s
                    cnt += 1
    return out_face[:cnt], out_pair[:cnt], out_kl[:cnt], out_bary[:cnt]


@numba.njit(cache=True)
def _surface_curves_kernel(bfaces, F, face_edges, bedge_of_edge, ep_start, ep_kmin, phi,
                           fp_off, fp_sorted, fp_pair, fp_kl, fp_pos, ep_pos, pair_i, pair_j):
    """Members along ``phi_i = k`` on the boundary faces (module step 4).

    Returns ``start, end`` as (edge point id | face point id) encoded ``id`` for edge points and
    ``-(id + 1)`` for face points, in the order along each line.
    """
    la = np.array([0, 1, 0])
    lb = np.array([1, 2, 2])
    bound = 0
    for q in range(bfaces.shape[0]):
        f = bfaces[q]
        for i in range(3):
            lo = min(phi[F[f, 0], i], min(phi[F[f, 1], i], phi[F[f, 2], i]))
            hi = max(phi[F[f, 0], i], max(phi[F[f, 1], i], phi[F[f, 2], i]))
            bound += int(np.floor(hi)) - int(np.floor(lo))
        bound += 2 * (fp_off[f + 1] - fp_off[f])
    out_s = np.empty(bound, np.int64)
    out_e = np.empty(bound, np.int64)
    maxc = 2
    for q in range(bfaces.shape[0]):
        f = bfaces[q]
        maxc = max(maxc, fp_off[f + 1] - fp_off[f] + 2)
    ids = np.empty(maxc, np.int64)
    ts = np.empty(maxc)
    ends = np.empty(2, np.int64)
    cnt = 0
    for q in range(bfaces.shape[0]):
        f = bfaces[q]
        for i in range(3):
            lo = min(phi[F[f, 0], i], min(phi[F[f, 1], i], phi[F[f, 2], i]))
            hi = max(phi[F[f, 0], i], max(phi[F[f, 1], i], phi[F[f, 2], i]))
            for k in range(int(np.floor(lo)) + 1, int(np.floor(hi)) + 1):
                ne = 0
                for le in range(3):
                    pa = phi[F[f, la[le]], i]
                    pb = phi[F[f, lb[le]], i]
                    if min(pa, pb) < k < max(pa, pb) and ne < 2:
                        be = bedge_of_edge[face_edges[f, le]]
                        ends[ne] = ep_start[be, i] + (k - ep_kmin[be, i])
                        ne += 1
                if ne != 2:
                    continue
                A = ends[0]
                B = ends[1]
                dx = ep_pos[B, 0] - ep_pos[A, 0]
                dy = ep_pos[B, 1] - ep_pos[A, 1]
                dz = ep_pos[B, 2] - ep_pos[A, 2]
                dd = dx * dx + dy * dy + dz * dz
                nc = 0
                for r in range(fp_off[f], fp_off[f + 1]):
                    c = fp_sorted[r]
                    p = fp_pair[c]
                    if (pair_i[p] == i and fp_kl[c, 0] == k) or (pair_j[p] == i and fp_kl[c, 1] == k):
                        t = ((fp_pos[c, 0] - ep_pos[A, 0]) * dx + (fp_pos[c, 1] - ep_pos[A, 1]) * dy
                             + (fp_pos[c, 2] - ep_pos[A, 2]) * dz) / max(dd, 1e-300)
                        # insertion sort by t
                        w = nc
                        while w > 0 and ts[w - 1] > t:
                            ts[w] = ts[w - 1]
                            ids[w] = ids[w - 1]
                            w -= 1
                        ts[w] = t
                        ids[w] = -(c + 1)
                        nc += 1
                prev = A
                for w in range(nc):
                    out_s[cnt] = prev
                    out_e[cnt] = ids[w]
                    cnt += 1
                    prev = ids[w]
                out_s[cnt] = prev
                out_e[cnt] = B
                cnt += 1
    return out_s[:cnt], out_e[:cnt]


@numba.njit(cache=True)
def _find(parent, a):
    r = a
    while parent[r] != r:
        r = parent[r]
    while parent[a] != r:
        nxt = parent[a]
        parent[a] = r
        a = nxt
    return r


@numba.njit(cache=True)
def _contract_kernel(pos, rank, edges, order, min_length):
    """Greedy contraction of members shorter than ``min_length``, shortest first; a merged node
    sits at its higher-rank end (ties: the lower id), and a member is contracted only while its
    current ends are still closer than ``min_length`` (so chains of short members never collapse
    to a point far from where they were). Returns each node's representative and the count."""
    n = pos.shape[0]
    parent = np.arange(n)
    merged = 0
    for q in range(order.shape[0]):
        e = order[q]
        ru = _find(parent, edges[e, 0])
        rv = _find(parent, edges[e, 1])
        if ru == rv:
            continue
        d = 0.0
        for c in range(3):
            d += (pos[ru, c] - pos[rv, c]) ** 2
        if d >= min_length * min_length:
            continue
        if rank[rv] > rank[ru] or (rank[rv] == rank[ru] and rv < ru):
            ru, rv = rv, ru
        parent[rv] = ru
        merged += 1
    for a in range(n):
        parent[a] = _find(parent, a)
    return parent, merged


@numba.njit(cache=True)
def _splice_kernel(n, edges, family, removable):
    """Replace chains through removable degree-2 nodes by single members (``straighten``).

    Chains that would close on their own anchor, and cycles of removable nodes only, are kept
    as they are. Returns the new ``edges (e', 2)`` and ``family (e',)``.
    """
    ne = edges.shape[0]
    deg = np.zeros(n, np.int64)
    for e in range(ne):
        deg[edges[e, 0]] += 1
        deg[edges[e, 1]] += 1
    off = np.zeros(n + 1, np.int64)
    for a in range(n):
        off[a + 1] = off[a] + deg[a]
    fill = off[:-1].copy()
    adj_e = np.empty(2 * ne, np.int64)
    for e in range(ne):
        for s in range(2):
            a = edges[e, s]
            adj_e[fill[a]] = e
            fill[a] += 1
    passthrough = np.zeros(n, np.bool_)
    for a in range(n):
        passthrough[a] = removable[a] and deg[a] == 2
    used = np.zeros(ne, np.bool_)
    out = np.empty((ne, 2), np.int64)
    out_f = np.empty(ne, np.int64)
    chain = np.empty(ne, np.int64)
    cnt = 0
    for u in range(n):
        if passthrough[u]:
            continue
        for r in range(off[u], off[u + 1]):
            e = adj_e[r]
            if used[e]:
                continue
            nc = 0
            cur = u
            while True:
                used[e] = True
                chain[nc] = e
                nc += 1
                v = edges[e, 0] if edges[e, 1] == cur else edges[e, 1]
                if not passthrough[v]:
                    break
                e2 = adj_e[off[v]] if adj_e[off[v]] != e else adj_e[off[v] + 1]
                if used[e2]:
                    break
                cur = v
                e = e2
            if v == u and nc > 1:
                for w in range(nc):
                    out[cnt, 0] = edges[chain[w], 0]
                    out[cnt, 1] = edges[chain[w], 1]
                    out_f[cnt] = family[chain[w]]
                    cnt += 1
            else:
                out[cnt, 0] = u
                out[cnt, 1] = v
                out_f[cnt] = family[chain[0]]
                cnt += 1
    for e in range(ne):                          # cycles made of pass-through nodes only
        if not used[e]:
            out[cnt, 0] = edges[e, 0]
            out[cnt, 1] = edges[e, 1]
            out_f[cnt] = family[e]
            cnt += 1
    return out[:cnt], out_f[:cnt]


def _phi_at(points: np.ndarray, tets: np.ndarray, phi: np.ndarray, X: np.ndarray) -> np.ndarray:
    """(q, 3) the linear-per-tet ``phi`` at points X (q, 3) of the mesh (the tet containing each, or
    the nearest for a point on the boundary up to round-off)."""
    t, bary = locate_in_tets(points, tets, X)
    return np.einsum("qc,qcd->qd", bary, phi[tets[t]])


def _split_at_boundary(nodes: np.ndarray, edges: np.ndarray, outside: Callable[[np.ndarray], np.ndarray],
                       closest: Callable[[np.ndarray], np.ndarray], max_outside: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Members (e, 2) whose axis leaves the solid by more than ``max_outside`` split at the boundary.

    Each member's chord is sampled at ``_INSIDE_SAMPLES`` points; where the farthest sample lies
    more than ``max_outside`` outside (``outside`` maps points (q, 3) to that distance, 0 inside),
    a node is added at its closest point on the solid's surface (``closest``) and the member is
    replaced by the two members through it, as the Douglas-Peucker simplification splits a
    polyline; repeated (``_INSIDE_ROUNDS``) until every chord is within ``max_outside`` or stops
    improving. A member across a concave outline then bends round it on its surface (issue 26
    item 5). Returns (nodes (k', 3), edges (e', 2), the edge each new edge came from (e',), the
    number of splits); new nodes are appended after ``nodes``.
    """
    origin = np.arange(len(edges))
    samples = (np.arange(_INSIDE_SAMPLES) + 1.0) / (_INSIDE_SAMPLES + 1.0)
    check = np.arange(len(edges))
    split = 0
    for _ in range(_INSIDE_ROUNDS):
        if len(check) == 0:
            break
        a, b = nodes[edges[check, 0]], nodes[edges[check, 1]]
        X = a[:, None, :] + samples[None, :, None] * (b - a)[:, None, :]
        d = outside(X.reshape(-1, 3)).reshape(len(check), -1)
        worst = np.argmax(d, axis=1)
        bad = d[np.arange(len(check)), worst] > max_outside
        if not bad.any():
            break
        at = closest(X[np.flatnonzero(bad), worst[bad]])
        # a split must move the node: skip members whose worst point projects onto an end
        far = (np.isfinite(at).all(axis=1) & (np.linalg.norm(at - a[bad], axis=1) > 1e-9)
               & (np.linalg.norm(at - b[bad], axis=1) > 1e-9))
        idx, at = check[bad][far], at[far]
        if len(idx) == 0:
            break
        new = len(nodes) + np.arange(len(idx))
        nodes = np.vstack([nodes, at])
        tail = np.column_stack([new, edges[idx, 1]])
        edges = edges.copy()
        edges[idx, 1] = new
        first_new = len(edges)
        edges = np.vstack([edges, tail])
        origin = np.concatenate([origin, origin[idx]])
        split += len(idx)
        check = np.concatenate([idx, first_new + np.arange(len(idx))])
    return nodes, edges, origin, split


# ----------------------------------------------------------------------------------------------
# graph clean-up
# ----------------------------------------------------------------------------------------------

def _dedupe(edges: np.ndarray, family: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Drop self loops and duplicate members (smaller family wins: interior before boundary)."""
    keep = edges[:, 0] != edges[:, 1]
    e = np.sort(edges[keep], axis=1)
    fam = family[keep]
    key = e[:, 0] * np.int64(n) + e[:, 1]
    order = np.lexsort((fam, key))
    ks = key[order]
    first = np.ones(len(ks), dtype=bool)
    first[1:] = ks[1:] != ks[:-1]
    sel = order[first]
    return e[sel], fam[sel]


def _contract_short(pos: np.ndarray, rank: np.ndarray, edges: np.ndarray, family: np.ndarray, n: int,
                    min_length: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Members (e, 2) shorter than ``min_length`` contracted, shortest first, in up to
    ``_CONTRACT_PASSES`` passes (:func:`_contract_kernel`; duplicates and self loops dropped after
    each). Returns (edges, family, members contracted)."""
    contracted = 0
    if min_length <= 0:
        return edges, family, contracted
    for _ in range(_CONTRACT_PASSES):
        lengths = np.linalg.norm(pos[edges[:, 0]] - pos[edges[:, 1]], axis=1)
        short = np.flatnonzero(lengths < min_length)
        if len(short) == 0:
            break
        short = short[np.argsort(lengths[short], kind="stable")]
        rep, merged = _contract_kernel(pos, rank, edges, short, min_length)
        contracted += int(merged)
        edges, family = _dedupe(rep[edges], family, n)
        if merged == 0:
            break
    return edges, family, contracted


def _representatives(n: int, a: np.ndarray, b: np.ndarray, rank: np.ndarray) -> np.ndarray:
    """Union of the pairs ``(a, b)``; every node mapped to the highest-rank (then lowest-id) node
    of its group."""
    if len(a) == 0:
        return np.arange(n)
    g = coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    order = np.lexsort((np.arange(n), -rank, comp))
    head = np.ones(n, dtype=bool)
    head[1:] = comp[order][1:] != comp[order][:-1]
    best = np.empty(comp.max() + 1, dtype=np.int64)
    best[comp[order][head]] = order[head]
    return best[comp]


# ----------------------------------------------------------------------------------------------
# driver
# ----------------------------------------------------------------------------------------------

def _check_inputs(points, tets, phi, feature_angle_deg, min_length, perturbation):
    points = np.asarray(points, dtype=np.float64)
    tets = np.asarray(tets)
    phi = np.asarray(phi, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"truss extraction: points must be (n, 3), got {points.shape}")
    n = len(points)
    if tets.ndim != 2 or tets.shape[1] != 4 or len(tets) == 0:
        raise InputError(f"truss extraction: tets must be a non-empty (m, 4) array, got {tets.shape}")
    if not np.issubdtype(tets.dtype, np.integer):
        raise InputError("truss extraction: tets must hold integer vertex ids")
    tets = tets.astype(np.int64)
    if tets.min() < 0 or tets.max() >= n:
        raise InputError(f"truss extraction: tets refer to vertices outside 0..{n - 1}")
    if phi.shape != (n, 3):
        raise InputError(f"truss extraction: phi must be (n, 3) = ({n}, 3), got {phi.shape}")
    if not (np.all(np.isfinite(points)) and np.all(np.isfinite(phi))):
        raise InputError("truss extraction: points and phi must be finite (no NaN or inf)")
    if not 0.0 < feature_angle_deg <= 180.0:
        raise InputError(f"truss extraction: feature_angle_deg must be in (0, 180], got {feature_angle_deg}")
    if min_length is not None and not min_length >= 0.0:
        raise InputError(f"truss extraction: min_length must be >= 0, got {min_length}")
    if not 0.0 < perturbation < 0.25:
        raise InputError(f"truss extraction: perturbation must be in (0, 0.25) cells, got {perturbation}")
    return points, tets, phi


def extract_truss(points: np.ndarray, tets: np.ndarray, phi: np.ndarray, *,
                  boundary_faces: np.ndarray | None = None, feature_angle_deg: float = 30.0,
                  min_length: float | None = None, perturbation: float = 1e-6,
                  straighten: bool = False, min_member_length: float = 0.0, max_outside: float | None = None,
                  progress: Callable[[str], None] | None = None) -> TrussGraph:
    """Truss graph of the integer iso-curves of ``phi`` (paper 004 §4.4, eqs. 12-14; module notes).

    Parameters
    ----------
    points : (n, 3) float64
        Vertex positions (mesh units).
    tets : (m, 4) int64
        Tetrahedra (orientation free; boundary normals come from ``boundary_faces`` or from
        :func:`stressform.fem.tet.boundary_faces`, which wants positive tets).
    phi : (n, 3) float64
        Parametrization per vertex, linear per tet, in lattice units (integers are lattice lines).
    boundary_faces : (k, 3) int64, optional
        Boundary triangles, outward oriented, each a face of ``tets``; default: the faces with one
        tet.
    feature_angle_deg : float
        Boundary edges whose two faces' normals differ by more than this are feature members
        (paper: arccos 0.9 = 25.8 deg).
    min_length : float, optional
        Members shorter than this (mesh units) are contracted; default
        :data:`MIN_LENGTH_FRACTION` times the mean member length before simplification; 0
        disables contraction (welding of coincident nodes still happens).
    perturbation : float
        Distance (lattice units) by which vertex values are kept off integers (step 1).
    straighten : bool
        Splice out the degree-2 pass-through points, leaving straight members between lattice,
        boundary and feature nodes.
    min_member_length : float
        After straightening, members shorter than this (mesh units) are contracted as in the
        simplification (shortest first, at the higher-rank end); 0: none. A truss passes its
        thinnest member's diameter: a shorter member lies inside its end joints' spheres, and the
        two straight members from its ends to a common third node overlap along their length (an
        iso-curve running a hair inside the skin beside its surface curve), a single solid tube
        that the frame model counted as two.
    max_outside : float, optional
        A member whose axis leaves the solid by more than this (mesh units; a straight chord across
        a concave outline) is split at the boundary, at the surface point closest to its farthest
        excursion, until every member stays within it (:func:`_split_at_boundary`, after the
        contractions, so nothing moves its nodes again); None: members as extracted.
    progress : callable(str), optional
        Called with a short message at the start of each stage.

    Returns
    -------
    TrussGraph

    Raises
    ------
    InputError
        On malformed arrays, a non-manifold tet mesh, or boundary faces that are not tet faces.
    """
    step = progress or (lambda msg: None)
    points, tets, phi = _check_inputs(points, tets, phi, feature_angle_deg, min_length, perturbation)
    n = len(points)
    stats: dict = {}
    clock = time.perf_counter()

    def lap(name):
        nonlocal clock
        now = time.perf_counter()
        stats[f"time_{name}"] = now - clock
        clock = now

    # --- topology and perturbation ------------------------------------------------------------
    step("truss extraction: mesh topology")
    faces, face_tets, edges, face_edges = _mesh_topology(tets, n)
    if boundary_faces is None:
        bfaces_oriented, _ = tet_boundary_faces(tets)
    else:
        bfaces_oriented = np.asarray(boundary_faces)
        if bfaces_oriented.ndim != 2 or bfaces_oriented.shape[1] != 3 or \
                not np.issubdtype(bfaces_oriented.dtype, np.integer):
            raise InputError("truss extraction: boundary_faces must be a (k, 3) integer array")
        bfaces_oriented = bfaces_oriented.astype(np.int64)
        if len(bfaces_oriented) and (bfaces_oriented.min() < 0 or bfaces_oriented.max() >= n):
            raise InputError(f"truss extraction: boundary_faces refer to vertices outside 0..{n - 1}")
    bface_ids = _face_ids(bfaces_oriented, faces, n) if len(bfaces_oriented) else np.zeros(0, np.int64)
    if np.any(bface_ids < 0):
        raise InputError(f"truss extraction: {int(np.sum(bface_ids < 0))} boundary_faces are not faces "
                         "of the tets; pass the tets' own boundary triangles")
    is_bface = np.zeros(len(faces), dtype=bool)
    is_bface[bface_ids] = True
    stats.update(vertices=n, tets=len(tets), faces=len(faces), boundary_faces=len(bface_ids))
    lap("topology")
    step("truss extraction: perturbation")
    phip, moved = _perturb(phi, edges, perturbation)
    stats["perturbed_values"] = moved
    lap("perturb")

    # --- face points N_F ---------------------------------------------------------------------
    step("truss extraction: face points")
    fp_face, fp_pair, fp_kl, fp_bary = _face_points_kernel(faces, phip, _PAIR_I, _PAIR_J)
    nfp = len(fp_face)
    fcorn = faces[fp_face]                                           # (p, 3)
    fp_pos = np.einsum("pc,pcd->pd", fp_bary, points[fcorn])
    fp_phip = np.einsum("pc,pcd->pd", fp_bary, phip[fcorn])
    fp_param = np.einsum("pc,pcd->pd", fp_bary, phi[fcorn])
    fp_on_boundary = is_bface[fp_face]
    stats["face_points"] = nfp
    lap("face_points")

    # --- interior members: curve pieces per tet ----------------------------------------------
    step("truss extraction: interior curves")
    t0, t1 = face_tets[fp_face, 0], face_tets[fp_face, 1]
    has1 = t1 >= 0
    rec_tet = np.concatenate([t0, t1[has1]])
    rec_fp = np.concatenate([np.arange(nfp), np.flatnonzero(has1)])
    order = np.lexsort((fp_kl[rec_fp, 1], fp_kl[rec_fp, 0], fp_pair[rec_fp], rec_tet))
    rt, rf = rec_tet[order], rec_fp[order]
    new = np.ones(len(rt), dtype=bool)
    if len(rt) > 1:
        new[1:] = ((rt[1:] != rt[:-1]) | (fp_pair[rf[1:]] != fp_pair[rf[:-1]])
                   | (fp_kl[rf[1:], 0] != fp_kl[rf[:-1], 0]) | (fp_kl[rf[1:], 1] != fp_kl[rf[:-1], 1]))
    gstart = np.flatnonzero(new)
    gsize = np.diff(np.append(gstart, len(rt)))
    ok = gsize == 2
    stats["bad_tet_curves"] = int(np.count_nonzero(~ok))
    seg_tet = rt[gstart[ok]]
    seg_a, seg_b = rf[gstart[ok]], rf[gstart[ok] + 1]
    seg_pair = fp_pair[seg_a]
    third = 2 - seg_pair
    va = fp_phip[seg_a, third]
    vb = fp_phip[seg_b, third]
    lo, hi = np.minimum(va, vb), np.maximum(va, vb)
    n_cross = (np.floor(hi) - np.floor(lo)).astype(np.int64)        # integers in (lo, hi]
    first_int = np.floor(lo).astype(np.int64) + 1
    nseg = len(seg_tet)
    occ_seg = np.repeat(np.arange(nseg), n_cross)
    occ_off = np.concatenate([[0], np.cumsum(n_cross)])
    occ_r = np.arange(len(occ_seg)) - occ_off[occ_seg]
    ascending = va[occ_seg] < vb[occ_seg]
    occ_n = np.where(ascending, first_int[occ_seg] + occ_r,
                     first_int[occ_seg] + n_cross[occ_seg] - 1 - occ_r)
    triple = np.empty((len(occ_seg), 3), dtype=np.int64)
    p_occ = seg_pair[occ_seg]
    triple[np.arange(len(occ_seg)), _PAIR_I[p_occ]] = fp_kl[seg_a[occ_seg], 0]
    triple[np.arange(len(occ_seg)), _PAIR_J[p_occ]] = fp_kl[seg_a[occ_seg], 1]
    triple[np.arange(len(occ_seg)), 2 - p_occ] = occ_n
    occ_tet = seg_tet[occ_seg]
    if len(occ_seg):
        lorder = np.lexsort((triple[:, 2], triple[:, 1], triple[:, 0], occ_tet))
        lt, lq = occ_tet[lorder], triple[lorder]
        lnew = np.ones(len(lorder), dtype=bool)
        lnew[1:] = (lt[1:] != lt[:-1]) | np.any(lq[1:] != lq[:-1], axis=1)
        lat_of_occ = np.empty(len(lorder), dtype=np.int64)
        lat_of_occ[lorder] = np.cumsum(lnew) - 1
        lat_tet, lat_q = lt[lnew], lq[lnew].astype(np.float64)
    else:
        lat_of_occ = np.zeros(0, np.int64)
        lat_tet, lat_q = np.zeros(0, np.int64), np.zeros((0, 3))
    nlat = len(lat_tet)
    # place lattice nodes by inverting the tet's affine map: phi0 + M w = q, w = barycentric 1..3
    tv = tets[lat_tet]
    M = np.transpose(phip[tv[:, 1:]] - phip[tv[:, :1]], (0, 2, 1))     # (L, 3 coords, 3 corners)
    rhs = lat_q - phip[tv[:, 0]]
    w = np.linalg.solve(M, rhs[..., None])[..., 0] if nlat else np.zeros((0, 3))
    bary = np.column_stack([1.0 - w.sum(axis=1), w])
    lat_pos = np.einsum("lc,lcd->ld", bary, points[tv])
    lat_param = np.einsum("lc,lcd->ld", bary, phi[tv])
    stats.update(curve_pieces=nseg, lattice_nodes_raw=nlat)
    lap("interior")

    # node id ranges: mesh vertices | edge points | face points | lattice nodes
    # (edge points are numbered after the boundary edges are known)

    # --- boundary edges, edge points N_E ------------------------------------------------------
    step("truss extraction: boundary curves")
    bface_list = np.unique(bface_ids)
    bedges = np.unique(face_edges[bface_list].ravel())
    bedge_of_edge = np.full(len(edges), -1, dtype=np.int64)
    bedge_of_edge[bedges] = np.arange(len(bedges))
    ea, eb = edges[bedges, 0], edges[bedges, 1]
    pa, pb = phip[ea], phip[eb]
    ep_kmin = np.floor(np.minimum(pa, pb)).astype(np.int64) + 1               # (nbe, 3)
    ep_cnt = np.floor(np.maximum(pa, pb)).astype(np.int64) - ep_kmin + 1
    ep_start = np.concatenate([[0], np.cumsum(ep_cnt.ravel())])[:-1].reshape(-1, 3)
    nep = int(ep_cnt.sum())
    ep_slot = np.repeat(np.arange(ep_cnt.size), ep_cnt.ravel())
    ep_be, ep_coord = ep_slot // 3, ep_slot % 3
    ep_k = ep_kmin.ravel()[ep_slot] + (np.arange(nep) - ep_start.ravel()[ep_slot])
    ep_t = (ep_k - pa[ep_be, ep_coord]) / (pb[ep_be, ep_coord] - pa[ep_be, ep_coord])
    ep_pos = points[ea[ep_be]] + ep_t[:, None] * (points[eb[ep_be]] - points[ea[ep_be]])
    ep_param = phi[ea[ep_be]] + ep_t[:, None] * (phi[eb[ep_be]] - phi[ea[ep_be]])
    # face points per face (CSR)
    fp_sorted = np.argsort(fp_face, kind="stable")
    fp_off = np.concatenate([[0], np.cumsum(np.bincount(fp_face, minlength=len(faces)))])
    s_start, s_end = _surface_curves_kernel(bface_list, faces, face_edges, bedge_of_edge, ep_start,
                                            ep_kmin, phip, fp_off, fp_sorted, fp_pair, fp_kl, fp_pos,
                                            ep_pos, _PAIR_I, _PAIR_J)
    stats["edge_points"] = nep
    lap("boundary")

    # --- feature edges ------------------------------------------------------------------------
    step("truss extraction: feature edges")
    fn = face_normals(points, bfaces_oriented) if len(bfaces_oriented) else np.zeros((0, 3))
    # incidences (boundary edge, oriented boundary face)
    bf_local = face_edges[bface_ids]                                   # (k, 3) global edge ids
    inc_edge = bedge_of_edge[bf_local.ravel()]
    inc_face = np.repeat(np.arange(len(bface_ids)), 3)
    io = np.argsort(inc_edge, kind="stable")
    inc_edge, inc_face = inc_edge[io], inc_face[io]
    n_inc = np.bincount(inc_edge, minlength=len(bedges))
    inc_off = np.concatenate([[0], np.cumsum(n_inc)])
    two = n_inc == 2
    cos_angle = np.ones(len(bedges))
    i0 = inc_off[:-1][two]
    cos_angle[two] = np.einsum("ij,ij->i", fn[inc_face[i0]], fn[inc_face[i0 + 1]])
    is_feature = (~two) | (cos_angle < np.cos(np.deg2rad(feature_angle_deg)))
    feat = np.flatnonzero(is_feature)
    # points along each feature edge: its two vertices (t = 0, 1) and its edge points
    ep_on_feature = is_feature[ep_be]
    epf = np.flatnonzero(ep_on_feature)
    pt_edge = np.concatenate([feat, feat, ep_be[epf]])
    pt_t = np.concatenate([np.zeros(len(feat)), np.ones(len(feat)), ep_t[epf]])
    base_ep = n
    pt_node = np.concatenate([ea[feat], eb[feat], base_ep + epf])
    po = np.lexsort((pt_t, pt_edge))
    pe_, pn_ = pt_edge[po], pt_node[po]
    link = pe_[1:] == pe_[:-1]
    f_start, f_end = pn_[:-1][link], pn_[1:][link]
    # feature vertices: corners unless exactly two feature edges meet there in a straight line
    fv_all = np.concatenate([ea[feat], eb[feat]])
    fv_other = np.concatenate([eb[feat], ea[feat]])
    fdeg = np.bincount(fv_all, minlength=n)
    fvb = fv_other[np.argsort(fv_all, kind="stable")]              # feature neighbours by vertex
    voff = np.concatenate([[0], np.cumsum(fdeg)])
    deg2 = np.flatnonzero(fdeg == 2)
    d1 = points[fvb[voff[deg2]]] - points[deg2]
    d2 = points[fvb[voff[deg2] + 1]] - points[deg2]
    cturn = -np.einsum("ij,ij->i", d1, d2) / np.maximum(
        np.linalg.norm(d1, axis=1) * np.linalg.norm(d2, axis=1), 1e-300)
    straight_vertex = np.zeros(n, dtype=bool)
    straight_vertex[deg2[cturn > np.cos(np.deg2rad(feature_angle_deg))]] = True
    stats["feature_edges"] = len(feat)
    lap("features")

    # --- raw graph ----------------------------------------------------------------------------
    step("truss extraction: simplification")
    base_fp = base_ep + nep
    base_lat = base_fp + nfp
    N = base_lat + nlat
    pos = np.concatenate([points, ep_pos, fp_pos, lat_pos])
    param = np.concatenate([phi, ep_param, fp_param, lat_param])
    kind = np.concatenate([np.full(n, NODE_FEATURE), np.where(ep_on_feature, NODE_FEATURE, NODE_BOUNDARY),
                           np.where(fp_on_boundary, NODE_BOUNDARY, NODE_INTERIOR),
                           np.full(nlat, NODE_INTERIOR)]).astype(np.int8)
    rank = np.concatenate([np.full(n, _RANK_FEATURE_VERTEX),
                           np.where(ep_on_feature, _RANK_FEATURE_POINT, _RANK_BOUNDARY_EDGE_POINT),
                           np.where(fp_on_boundary, _RANK_BOUNDARY_FACE_POINT, _RANK_FACE_POINT),
                           np.full(nlat, _RANK_LATTICE)]).astype(np.int64)
    removable = np.concatenate([straight_vertex, ~ep_on_feature, ~fp_on_boundary,
                                np.zeros(nlat, dtype=bool)])
    lattice = np.concatenate([np.zeros(n + nep + nfp, dtype=bool), np.ones(nlat, dtype=bool)])
    # interior chains: A, lattice nodes in order, B per curve piece
    seq_len = n_cross + 2
    seq_off = np.concatenate([[0], np.cumsum(seq_len)])
    seq = np.empty(int(seq_off[-1]), dtype=np.int64)
    seq[seq_off[:-1]] = base_fp + seg_a
    seq[seq_off[1:] - 1] = base_fp + seg_b
    seq[seq_off[occ_seg] + 1 + occ_r] = base_lat + lat_of_occ
    inner = np.ones(len(seq) - 1, dtype=bool) if len(seq) else np.zeros(0, dtype=bool)
    if len(seq):
        inner[seq_off[1:-1] - 1] = False
    i_edges = np.column_stack([seq[:-1][inner], seq[1:][inner]]) if len(seq) else np.zeros((0, 2), np.int64)
    i_family = np.repeat(third, seq_len - 1)
    s_nodes = np.column_stack([s_start, s_end])
    s_nodes = np.where(s_nodes >= 0, base_ep + s_nodes, base_fp - 1 - s_nodes)
    raw_edges = np.concatenate([i_edges, s_nodes, np.column_stack([f_start, f_end])]).astype(np.int64)
    raw_family = np.concatenate([i_family, np.full(len(s_nodes) + len(f_start), FAMILY_BOUNDARY)]).astype(np.int64)
    seg_lengths = np.linalg.norm(pos[raw_edges[:, 0]] - pos[raw_edges[:, 1]], axis=1)
    mean_len = float(seg_lengths.mean()) if len(seg_lengths) else 0.0
    if min_length is None:
        min_length = MIN_LENGTH_FRACTION * mean_len
    stats.update(members_raw=len(raw_edges), mean_member_length_raw=mean_len, min_length=float(min_length))

    # --- simplification -----------------------------------------------------------------------
    edges_g, fam_g = _dedupe(raw_edges, raw_family, N)
    edges_g, fam_g, contracted = _contract_short(pos, rank, edges_g, fam_g, N, float(min_length))
    # weld coincident nodes that no member joins (e.g. a lattice node within round-off of a face)
    used = np.unique(edges_g)
    diag = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    pairs = cKDTree(pos[used]).query_pairs(WELD_RTOL * diag, output_type="ndarray") if len(used) else \
        np.zeros((0, 2), np.int64)
    welded = len(pairs)
    if welded:
        rep = _representatives(N, used[pairs[:, 0]], used[pairs[:, 1]], rank)
        edges_g, fam_g = _dedupe(rep[edges_g], fam_g, N)
    if straighten and len(edges_g):
        edges_g, fam_g = _splice_kernel(N, edges_g, fam_g, removable)
        edges_g, fam_g = _dedupe(edges_g, fam_g, N)
    edges_g, fam_g, short_merged = _contract_short(pos, rank, edges_g, fam_g, N, float(min_member_length))
    used, edges_c = np.unique(edges_g, return_inverse=True)
    edges_c = edges_c.reshape(-1, 2).astype(np.int64)
    nodes_c, param_c, kind_c, lattice_c = pos[used], param[used], kind[used], lattice[used]
    split_inside = 0
    if max_outside is not None and len(edges_c):
        surface = bfaces_oriented if len(bfaces_oriented) else tet_boundary_faces(tets)[0]
        band = max(4.0 * max_outside, 1e-12 * diag)
        near = TriangleGrid(points, surface, band)                        # the excursions
        grid = TriangleGrid(points, surface, max(band, 0.02 * diag))     # closest points of far samples too
        nodes_c, edges_c, origin, split_inside = _split_at_boundary(
            nodes_c, edges_c, lambda X: outside_distance(points, tets, near, X),
            lambda X: grid.query(X)[1], max_outside)
        fam_g = fam_g[origin]
        extra = len(nodes_c) - len(param_c)
        if extra:                           # the new nodes: on the boundary, phi interpolated there
            param_c = np.vstack([param_c, _phi_at(points, tets, phi, nodes_c[len(param_c):])])
            kind_c = np.concatenate([kind_c, np.full(extra, NODE_BOUNDARY, dtype=kind_c.dtype)])
            lattice_c = np.concatenate([lattice_c, np.zeros(extra, dtype=bool)])
    stats.update(contracted=contracted, welded=int(welded), contracted_short=short_merged, split_inside=split_inside)
    lap("simplify")

    graph = TrussGraph(nodes=nodes_c, node_param=param_c, edges=edges_c,
                       edge_family=fam_g.astype(np.int64), node_kind=kind_c,
                       node_is_lattice=lattice_c, stats=stats)
    stats.update(nodes=len(used), members=len(edges_c), lattice_nodes=int(graph.node_is_lattice.sum()),
                 boundary_nodes=int(np.sum(graph.node_kind == NODE_BOUNDARY)),
                 feature_nodes=int(np.sum(graph.node_kind == NODE_FEATURE)))
    stats["time_total"] = sum(v for k, v in stats.items() if k.startswith("time_"))
    if stats["bad_tet_curves"]:
        logger.warning("truss extraction: %d curve pieces with other than two face points",
                       stats["bad_tet_curves"])
    return graph
