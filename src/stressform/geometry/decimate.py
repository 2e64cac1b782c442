"""A coarser triangle mesh of the same surface, for solving a problem at a fraction of its size.

``collapse_decimate`` removes vertices by half-edge collapses (vertex ``a`` merged into its
neighbour ``b``; every remaining vertex is an input vertex, unmoved), shortest edges first, in
passes of independent collapses, all vectorized with numpy. It is meant for a solve on the coarse
mesh (``fields.michell_coarse``), so unlike a view decimation (``report.scene.cluster_decimate``,
vertex clustering, which makes slivers and non-manifold fans) it keeps the triangles well shaped
and the mesh a consistently oriented manifold:

* priority ``L² + CREASE_WEIGHT · d²``: the squared edge length, plus the mean squared distance of
  the kept vertex to the planes of the input faces merged into the removed one (Garland-Heckbert
  quadrics): sizes come out about uniform on smooth parts and creases are kept longer;
* a collapse is made only if it keeps the mesh manifold (the link condition: the two vertices share
  exactly the two, or on a boundary edge the one, opposite vertices), turns no face normal by more
  than ``MAX_NORMAL_TURN_DEG`` and leaves no face with quality below ``MIN_QUALITY`` (unless the
  face was already worse);
* boundaries keep their shape: a boundary vertex moves only along a boundary edge into its
  neighbour, and not at all where the boundary turns by more than ``CORNER_DEG``; an interior
  edge between two boundary vertices is never collapsed;
* ``classes`` (e.g. the support conditions of the vertices) are kept: a vertex of class c > 0 is
  merged only into a vertex of the same class, a class-0 vertex into any; so a support region
  only coarsens inside itself and a single supported vertex stays.

One pass takes, among the shortest ``CANDIDATE_FRACTION`` of the edges, the valid collapses of
locally least priority: an edge is collapsed when its priority is the least of all edges that touch
the 1-rings of its two vertices, which makes the stars of the collapsed edges disjoint, so their
validity checks, made on the mesh before the pass, still hold after it.
"""

from __future__ import annotations

import numpy as np

from .topology import edges, vertex_face_adjacency

__all__ = ["collapse_decimate"]

#: Weight of the quadric (distance-to-merged-planes) term against the squared edge length.
CREASE_WEIGHT = 20.0
#: Largest turn of a face normal one collapse may cause (degrees).
MAX_NORMAL_TURN_DEG = 30.0
#: Least quality 4√3 A / (l1² + l2² + l3²) (1 for an equilateral triangle) of a face a collapse
#: makes, unless the face it replaces was worse.
MIN_QUALITY = 0.2
#: A boundary vertex whose boundary turns by more than this (degrees) is kept.
CORNER_DEG = 20.0
#: Fraction of the edges, the shortest, considered in one pass (0.3, 0.15, 0.08: 34, 20, 18 s for the
#: 278k-triangle subdivided bunny to 10k on the loaded 2-core machine, the same triangle quality).
CANDIDATE_FRACTION = 0.15
#: Collapse priorities within this relative width count as equal (taken in random order).
KEY_BINS = 0.1
#: Passes at most (each removes up to about a tenth of the vertices).
MAX_PASSES = 300


def _quality(P: np.ndarray) -> np.ndarray:
    """4√3 A / Σ l² of triangles ``P (k, 3, 3)``: (k,), 1 equilateral, 0 degenerate."""
    cross = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    l2 = np.sum((P - np.roll(P, 1, axis=1)) ** 2, axis=(1, 2))
    return 2.0 * np.sqrt(3.0) * np.linalg.norm(cross, axis=1) / np.maximum(l2, np.finfo(float).tiny)


def _plane_quadrics(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-vertex sums of the plane quadrics p pᵀ of its faces, p = (n̂, −n̂·x): (n, 4, 4), and the
    number of planes summed (n,)."""
    cross = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    nrm = cross / np.maximum(np.linalg.norm(cross, axis=1, keepdims=True), np.finfo(float).tiny)
    p = np.column_stack([nrm, -np.einsum("ij,ij->i", nrm, V[F[:, 0]])])
    Qf = (p[:, :, None] * p[:, None, :]).reshape(-1, 16)
    Q = np.zeros((len(V), 16))
    for k in range(3):
        np.add.at(Q, F[:, k], Qf)
    return Q.reshape(-1, 4, 4), np.bincount(F.ravel(), minlength=len(V)).astype(float)


def _corners(V: np.ndarray, boundary: np.ndarray, n: int) -> np.ndarray:
    """Boundary vertices that must stay (n,) bool: not on exactly two boundary edges, or where the
    boundary turns by more than CORNER_DEG (|u1 + u2| = 2 sin(turn / 2) of the unit vectors to the
    two boundary neighbours)."""
    a, b = boundary[:, 0], boundary[:, 1]
    d = V[b] - V[a]
    u = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), np.finfo(float).tiny)
    s = np.zeros((n, 3))
    np.add.at(s, a, u)
    np.add.at(s, b, -u)
    count = np.bincount(boundary.ravel(), minlength=n)
    turn = np.linalg.norm(s, axis=1) > 2.0 * np.sin(np.radians(CORNER_DEG) / 2.0)
    return (count > 0) & ((count != 2) | turn)


def _star_pairs(vf, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(owner, face): every face around vertex ``a[i]`` once, with ``owner = i``, from the CSR
    vertex-face incidence ``vf``."""
    start, count = vf.indptr[a], np.diff(vf.indptr)[a]
    owner = np.repeat(np.arange(len(a)), count)
    offset = np.arange(len(owner)) - np.repeat(np.cumsum(count) - count, count)
    return owner, vf.indices[np.repeat(start, count) + offset]


def _valid(V, F, vf, a, b, interior, unit_normal, quality):
    """Whether collapsing ``a[i]`` into ``b[i]`` keeps every face around ``a[i]`` (not on the
    edge) within MAX_NORMAL_TURN_DEG of its normal ``unit_normal`` and of quality MIN_QUALITY (or
    its own ``quality``)."""
    owner, face = _star_pairs(vf, a)
    old = F[face]
    on_edge = np.any(old == b[owner, None], axis=1)
    new = np.where(old == a[owner, None], b[owner, None], old)
    Pn = V[new]
    cross = np.cross(Pn[:, 1] - Pn[:, 0], Pn[:, 2] - Pn[:, 0])
    norm = np.linalg.norm(cross, axis=1)
    l2 = np.sum((Pn - Pn[:, [1, 2, 0]]) ** 2, axis=(1, 2))
    qn = 2.0 * np.sqrt(3.0) * norm / np.maximum(l2, np.finfo(float).tiny)
    turn_ok = np.einsum("ij,ij->i", unit_normal[face], cross) >= np.cos(np.radians(MAX_NORMAL_TURN_DEG)) * norm
    ok = on_edge | (turn_ok & (qn >= np.minimum(MIN_QUALITY, quality[face])))
    bad = np.bincount(owner, weights=(~ok).astype(float), minlength=len(a)) > 0
    # faces removed by the collapse: 2 on an interior edge, 1 on a boundary edge
    removed = np.bincount(owner, weights=on_edge.astype(float), minlength=len(a))
    return ~bad & (removed == np.where(interior, 2, 1))


def collapse_decimate(V: np.ndarray, F: np.ndarray, max_faces: int, classes: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A coarser mesh of at most about ``max_faces`` triangles by half-edge collapses (module doc).

    Parameters
    ----------
    V : (n, 3) float64
        Vertices (any length unit).
    F : (m, 3) int64
        Consistently oriented manifold triangles.
    max_faces : int
        Target number of triangles; fewer than ``m`` is reached unless no valid collapse is left
        (creases, corners and class borders can stop it above the target).
    classes : (n,) int64, optional
        Vertex classes to keep (0: free, merged into anything); default all 0.

    Returns
    -------
    Vc : (k, 3) float64
        ``V[origin]``: the kept vertices, unmoved.
    Fc : (mc, 3) int64
        Triangles on them, oriented as the input's.
    origin : (k,) int64
        The input vertex each coarse vertex is.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).copy()
    n = len(V)
    cls = np.zeros(n, np.int64) if classes is None else np.asarray(classes, dtype=np.int64)
    Q, weight = _plane_quadrics(V, F)
    rng = np.random.default_rng(0)
    for _ in range(MAX_PASSES):
        if len(F) <= max_faces:
            break
        E, face_edge = edges(F)
        counts = np.bincount(face_edge.ravel(), minlength=len(E))
        on_boundary = np.zeros(n, bool)
        on_boundary[E[counts == 1].ravel()] = True
        corner = _corners(V, E[counts == 1], n)
        length2 = np.sum((V[E[:, 1]] - V[E[:, 0]]) ** 2, axis=1)
        cand = np.flatnonzero(length2 <= np.quantile(length2, CANDIDATE_FRACTION))
        # both directions of each candidate edge: a (removed) -> b (kept)
        a = np.concatenate([E[cand, 0], E[cand, 1]])
        b = np.concatenate([E[cand, 1], E[cand, 0]])
        edge = np.tile(cand, 2)
        interior = counts[edge] == 2
        ok = (cls[a] == cls[b]) | (cls[a] == 0)
        ok &= np.where(on_boundary[a], ~interior & ~corner[a], True)
        ok &= ~(interior & on_boundary[a] & on_boundary[b])
        ok &= counts[edge] <= 2
        a, b, edge, interior = a[ok], b[ok], edge[ok], interior[ok]
        if len(a) == 0:
            break
        # link condition: the two vertices share exactly the opposite vertices of the edge's faces
        adj = vertex_face_adjacency(F, n)
        vv = (adj @ adj.T).tocsr()
        vv.data[:] = 1.0
        common = np.asarray(vv[a].multiply(vv[b]).sum(axis=1)).ravel() - 2.0   # minus a and b
        ok = common == np.where(interior, 2, 1)
        a, b, edge, interior = a[ok], b[ok], edge[ok], interior[ok]
        vf = adj.tocsr()
        cross = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
        unit_normal = cross / np.maximum(np.linalg.norm(cross, axis=1, keepdims=True), np.finfo(float).tiny)
        ok = _valid(V, F, vf, a, b, interior, unit_normal, _quality(V[F]))
        a, b, edge, interior = a[ok], b[ok], edge[ok], interior[ok]
        if len(a) == 0:
            break
        h = np.column_stack([V[b], np.ones(len(b))])
        dist2 = np.einsum("ki,kij,kj->k", h, Q[a], h) / weight[a]
        key = length2[edge] + CREASE_WEIGHT * np.maximum(dist2, 0.0)
        # the better direction of each edge, then the locally least edges (disjoint stars)
        order = np.lexsort((key, edge))
        first = np.concatenate([[True], edge[order][1:] != edge[order][:-1]])
        pick = order[first]
        a, b, interior, key = a[pick], b[pick], interior[pick], key[pick]
        # ranks: priority in KEY_BINS-wide relative bins, ties in random order (seeded): ties broken
        # by index would chain along a regular grid and allow few collapses per pass
        bins = np.floor(np.log(np.maximum(key, np.finfo(float).tiny)) / np.log1p(KEY_BINS))
        rank = np.empty(len(key), np.int64)
        rank[np.lexsort((rng.random(len(key)), bins))] = np.arange(len(key))
        big = np.int64(len(key))
        vmin = np.full(n, big)
        np.minimum.at(vmin, a, rank)
        np.minimum.at(vmin, b, rank)
        fmin = vmin[F].min(axis=1)
        ring = np.full(n, big)
        np.minimum.at(ring, F.ravel(), np.repeat(fmin, 3))
        sel = np.flatnonzero(rank <= np.minimum(ring[a], ring[b]))
        sel = sel[np.argsort(rank[sel])]
        removed = np.cumsum(np.where(interior[sel], 2, 1))
        sel = sel[: max(1, int(np.searchsorted(removed, len(F) - max_faces, side="left")) + 1)]
        remap = np.arange(n)
        remap[a[sel]] = b[sel]
        Q[b[sel]] += Q[a[sel]]
        weight[b[sel]] += weight[a[sel]]
        F = remap[F]
        F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])]
    origin = np.unique(F)
    index = np.full(n, -1, np.int64)
    index[origin] = np.arange(len(origin))
    return V[origin], index[F], origin
