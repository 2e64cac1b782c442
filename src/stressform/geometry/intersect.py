"""Intersection queries on triangle meshes: self-intersecting face pairs, watertightness, rays.

Plain arrays in, plain arrays out (``V (n, 3) float64``, ``F (m, 3) int64``), everything
vectorized with numpy / scipy: the broad phases are a KD-tree over face bounding spheres
(:func:`self_intersections`) and a uniform grid walked by all rays at once (:func:`ray_hits`);
the narrow phases are separating-axis and Moeller-Trumbore tests evaluated over arrays of
candidate pairs. The only Python loops run over bounded counts (size levels, grid steps, chunks).

Tolerances are relative to the bounding-box diagonal, so results do not depend on the mesh's
units or on where it sits.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from stressform.geometry.topology import _bbox_diagonal, _repeated_half_edges, edge_face_counts

#: Two triangles closer than this fraction of the bounding-box diagonal count as touching, i.e.
#: intersecting. Separating-axis gaps carry the round-off of a few products of float64
#: coordinate differences (about 1e-15 of the diagonal); 1e-10 leaves four orders of margin yet
#: is far below any printable feature (0.01 nm on a 100 mm part).
INTERSECT_RTOL = 1e-10

#: Barycentric slack of the ray/triangle test: a ray through the common edge of two triangles
#: must not slip between them because both barycentric tests round the wrong way (round-off
#: of u, v is ~1e-15; 1e-9 of a triangle is still far below its size).
RAY_BARY_TOL = 1e-9

#: A ray at least this close to parallel to a triangle's plane (|cos| of the angle between
#: ray and normal) misses it: the hit distance would be the quotient of two round-off-level
#: numbers.
RAY_PARALLEL_COS = 1e-12

#: Faces are grouped by bounding radius in levels that differ by this factor; within a level a
#: KD-tree query with the level's largest radius finds all overlapping pairs. sqrt(2) measured
#: best on the extruded bunny (140k faces): half the candidates of 2, and fewer trees than 1.2.
_LEVEL_RATIO = 2.0 ** 0.5

#: At most this many size levels (the last collects the larger faces): a radius range of 2**20.
_MAX_LEVELS = 40

#: Candidate pairs evaluated at once by the narrow phases (~40 float64 temporaries of 15 x 3
#: each per pair: about 300 MB at most).
_PAIR_CHUNK = 200_000

#: Target number of grid cells per face of the ray grid (a cell is then about one face across).
_CELLS_PER_FACE = 2.0

#: Largest number of (face, cell) entries of the ray grid per face before the grid is coarsened
#: (long slivers spanning many cells).
_ENTRIES_PER_FACE = 64

#: Relative padding of the ray grid's box: hits on the box's surface would otherwise round to
#: either side of the box; 1e-9 of the size is far above that round-off.
_GRID_PAD = 1e-9

__all__ = ["INTERSECT_RTOL", "self_intersections", "is_watertight", "ray_hits"]


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def _unit(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``a`` scaled to unit length, and a mask of the rows that had a length (> 0)."""
    norm = np.linalg.norm(a, axis=-1)
    ok = norm > 0.0
    out = np.zeros_like(a)
    out[ok] = a[ok] / norm[ok][..., None]
    return out, ok


def _unit_normals(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals of triangles ``T (k, 3, 3)`` by the right-hand rule, and a mask of the
    triangles that have one (non-zero cross product): ``(k, 3)``, ``(k,)``."""
    return _unit(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]))


def _one_side(ok: np.ndarray, heights: np.ndarray, tol: float) -> np.ndarray:
    """Whether all ``heights (k, v)`` above a plane lie beyond ``tol`` on one side of it, for
    planes that exist (``ok (k,)``): ``(k,) bool``."""
    return ok & ((heights.min(axis=1) > tol) | (heights.max(axis=1) < -tol))


# ----------------------------------------------------------------------------------------------
# Watertightness
# ----------------------------------------------------------------------------------------------

def is_watertight(F: np.ndarray) -> bool:
    """Whether a surface is closed and consistently oriented.

    Parameters
    ----------
    F : (m, 3) int64
        Triangles.

    Returns
    -------
    watertight : bool
        ``True`` when every undirected edge has exactly two face sides and they run in opposite
        directions (no directed half-edge occurs twice). ``False`` for an empty mesh.
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    if len(F) == 0:
        return False
    if not np.all(edge_face_counts(F) == 2):
        return False
    return bool(len(_repeated_half_edges(F)) == 0)


# ----------------------------------------------------------------------------------------------
# Broad phase: face pairs whose bounding boxes overlap
# ----------------------------------------------------------------------------------------------

def _overlapping_boxes(lo: np.ndarray, hi: np.ndarray, subset: np.ndarray | None = None
                       ) -> np.ndarray:
    """Pairs ``(i, j)``, ``i < j``, of boxes ``[lo, hi]`` (each ``(m, 3)``) that overlap: (p, 2).

    Each box's bounding sphere (centre of the box, half its diagonal) contains it, so
    overlapping boxes have overlapping spheres. Spheres are grouped in levels of radius (factor
    :data:`_LEVEL_RATIO`); each pair of levels is one KD-tree range query with the sum of the
    levels' largest radii, so big and small faces never inflate each other's search radius.
    With ``subset`` (face indices), only pairs with at least one face in it are returned, and
    the queries start from the subset's spheres only.
    """
    m = len(lo)
    if m < 2:
        return np.zeros((0, 2), np.int64)
    centre = 0.5 * (lo + hi)
    radius = 0.5 * np.linalg.norm(hi - lo, axis=1)
    positive = radius[radius > 0]
    r0 = float(positive.min()) if positive.size else 1.0
    level = np.floor(np.log(np.maximum(radius, r0) / r0) / np.log(_LEVEL_RATIO)).astype(np.int64)
    level = np.minimum(level, _MAX_LEVELS - 1)
    present = np.unique(level)
    members = [np.flatnonzero(level == lv) for lv in present]   # <= _MAX_LEVELS groups
    trees = [cKDTree(centre[idx]) for idx in members]
    rmax = [float(radius[idx].max()) for idx in members]
    found = []
    if subset is None:
        for a in range(len(present)):
            for b in range(a, len(present)):
                reach = rmax[a] + rmax[b]
                if a == b:
                    p = trees[a].query_pairs(reach, output_type="ndarray")
                    if len(p):
                        found.append(members[a][p])
                else:
                    s = trees[a].sparse_distance_matrix(trees[b], reach, output_type="ndarray")
                    if len(s):
                        found.append(np.column_stack([members[a][s["i"]], members[b][s["j"]]]))
    else:
        chosen = np.zeros(m, dtype=bool)
        chosen[np.asarray(subset, dtype=np.int64)] = True
        for a in range(len(present)):
            mine = members[a][chosen[members[a]]]
            if mine.size == 0:
                continue
            tree = cKDTree(centre[mine])
            for b in range(len(present)):
                s = tree.sparse_distance_matrix(trees[b], rmax[a] + rmax[b],
                                                output_type="ndarray")
                if len(s):
                    found.append(np.column_stack([mine[s["i"]], members[b][s["j"]]]))
    if not found:
        return np.zeros((0, 2), np.int64)
    found = np.vstack(found).astype(np.int64)
    i, j = found.min(axis=1), found.max(axis=1)
    keep = (i != j) & np.all((lo[i] <= hi[j]) & (lo[j] <= hi[i]), axis=1)
    i, j = i[keep], j[keep]
    if subset is not None:                              # pairs inside the subset came twice
        key = np.unique(i * np.int64(m) + j)
        i, j = key // m, key % m
    return np.column_stack([i, j])


# ----------------------------------------------------------------------------------------------
# Narrow phase: separating-axis tests
# ----------------------------------------------------------------------------------------------

@njit(cache=True)
def _max_gap(axes: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Largest separation of the point sets ``A (k, a, 3)`` and ``B (k, b, 3)`` over ``axes``.

    ``axes (k, s, 3)``, any length: each is normalized here and axes of zero length are ignored.
    The gap along an axis is the distance between the two projected intervals (negative when
    they overlap); the convex hulls of ``A`` and ``B`` are at least the returned distance apart:
    ``(k,)`` (-inf when no axis has a length). A compiled loop: the numpy version spent most of
    an extrusion check in small reductions.
    """
    k_n, s_n = axes.shape[0], axes.shape[1]
    out = np.full(k_n, -np.inf)
    for k in range(k_n):
        best = -np.inf
        for s in range(s_n):
            x, y, z = axes[k, s, 0], axes[k, s, 1], axes[k, s, 2]
            norm = np.sqrt(x * x + y * y + z * z)
            if norm == 0.0:
                continue
            x, y, z = x / norm, y / norm, z / norm
            amin, amax = np.inf, -np.inf
            for v in range(A.shape[1]):
                p = x * A[k, v, 0] + y * A[k, v, 1] + z * A[k, v, 2]
                amin, amax = min(amin, p), max(amax, p)
            bmin, bmax = np.inf, -np.inf
            for v in range(B.shape[1]):
                p = x * B[k, v, 0] + y * B[k, v, 1] + z * B[k, v, 2]
                bmin, bmax = min(bmin, p), max(bmax, p)
            best = max(best, bmin - amax, amin - bmax)
        out[k] = best
    return out


def _triangles_touch(P: np.ndarray, Q: np.ndarray, tol: float) -> np.ndarray:
    """Whether triangles ``P[k]``, ``Q[k]`` (each ``(k, 3, 3)``) come within ``tol``: ``(k,) bool``.

    Separating-axis theorem for two triangles: they are disjoint exactly when their projections
    onto one of the two normals, the nine cross products of an edge of each, or (for coplanar
    triangles, whose edge cross products all coincide with the normal) the six in-plane edge
    normals are disjoint. Cheap plane tests run first on all pairs; the 15 other axes only on
    the pairs that straddle both planes.
    """
    touch = np.zeros(len(P), dtype=bool)
    if len(P) == 0:
        return touch
    nP, okP = _unit_normals(P)
    nQ, okQ = _unit_normals(Q)
    dQ = np.einsum("ki,kvi->kv", nP, Q - P[:, :1])      # Q's vertices above P's plane
    dP = np.einsum("ki,kvi->kv", nQ, P - Q[:, :1])
    apart = _one_side(okP, dQ, tol) | _one_side(okQ, dP, tol)
    k = np.flatnonzero(~apart)
    if k.size == 0:
        return touch
    P, Q, nP, nQ = P[k], Q[k], nP[k], nQ[k]
    eP = P[:, [1, 2, 0]] - P                             # (k, 3, 3) edges
    eQ = Q[:, [1, 2, 0]] - Q
    cross = np.cross(eP[:, :, None, :], eQ[:, None, :, :]).reshape(-1, 9, 3)
    inplane = np.concatenate([np.cross(nP[:, None, :], eP), np.cross(nQ[:, None, :], eQ)], axis=1)
    touch[k] = _max_gap(np.concatenate([cross, inplane], axis=1), P, Q) <= tol
    return touch


def _segments_touch_triangles(S: np.ndarray, T: np.ndarray, tol: float) -> np.ndarray:
    """Whether segments ``S[k] (2, 3)`` come within ``tol`` of triangles ``T[k] (3, 3)``: ``(k,)``.

    A segment that crosses the triangle's plane meets it only at the crossing point, so that
    point is tested against the triangle's three edge lines (in-plane distances, ``>= -tol``
    inside). A segment within ``tol`` of the plane at both ends is coplanar: separating axes
    then decide (the normal, the segment crossed with each edge, the three in-plane edge normals
    and the segment's in-plane normal).
    """
    touch = np.zeros(len(S), dtype=bool)
    if len(S) == 0:
        return touch
    n, ok = _unit_normals(T)
    d = np.einsum("ki,kvi->kv", n, S - T[:, :1])        # (k, 2) heights above the plane
    apart = _one_side(ok, d, tol)
    coplanar = ~ok | (np.abs(d).max(axis=1) <= tol)
    # Crossing segments: where they pierce the plane, inside all three edges?
    k = np.flatnonzero(~apart & ~coplanar)
    if k.size:
        dk, Sk, Tk, nk = d[k], S[k], T[k], n[k]
        lam = np.clip(dk[:, 0] / (dk[:, 0] - dk[:, 1]), 0.0, 1.0)
        x = Sk[:, 0] + lam[:, None] * (Sk[:, 1] - Sk[:, 0])
        e = Tk[:, [1, 2, 0]] - Tk                        # (k, 3, 3)
        inward, _ = _unit(np.cross(nk[:, None, :], e))   # in-plane normals pointing inside
        dist = np.einsum("kei,kei->ke", inward, x[:, None, :] - Tk)
        touch[k] = np.all(dist >= -tol, axis=1)
    k = np.flatnonzero(~apart & coplanar)
    if k.size:
        S, T, n = S[k], T[k], n[k]
        u = S[:, 1] - S[:, 0]
        e = T[:, [1, 2, 0]] - T
        axes = np.concatenate([n[:, None, :], np.cross(u[:, None, :], e),
                               np.cross(n[:, None, :], e), np.cross(n, u)[:, None, :]], axis=1)
        touch[k] = _max_gap(axes, S, T) <= tol
    return touch


def _folded(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, tol: float
            ) -> np.ndarray:
    """Edge-adjacent triangles ``(a, b, c)`` and ``(a, b, d)`` (each ``(k, 3)``) that fold onto
    each other: ``(k,) bool``.

    Two triangles on a common edge meet only along it unless they lie in one plane on the same
    side of it. With tolerance: the apex of one lies within ``tol`` of the other's plane, and
    the two apexes point the same way from the edge (their components across the edge have a
    positive dot product).
    """
    u, _ = _unit(b - a)
    wc = (c - a) - _dot(c - a, u)[:, None] * u
    wd = (d - a) - _dot(d - a, u)[:, None] * u
    n1, _ = _unit(np.cross(b - a, c - a))
    n2, _ = _unit(np.cross(b - a, d - a))
    flat = np.minimum(np.abs(_dot(n1, d - a)), np.abs(_dot(n2, c - a))) <= tol
    return flat & (_dot(wc, wd) > 0.0)


def _classify_shared(Fi: np.ndarray, Fj: np.ndarray):
    """Shared-vertex structure of face pairs ``Fi, Fj (p, 3)``.

    Returns ``count (p,)`` (number of common vertex indices) and ``match (p, 3, 3) bool`` with
    ``match[:, r, s] = Fi[:, r] == Fj[:, s]``.
    """
    match = Fi[:, :, None] == Fj[:, None, :]
    return match.sum(axis=(1, 2)), match


def self_intersections(V: np.ndarray, F: np.ndarray, rtol: float = INTERSECT_RTOL,
                       faces: np.ndarray | None = None) -> np.ndarray:
    """Pairs of faces that intersect, other than at the vertices or edge they share.

    Two faces intersect when the closed triangles come within ``rtol * diagonal`` of each other
    (touching counts). Faces that share vertex indices are judged by what lies beyond the shared
    part:

    * no common vertex: separating-axis test of the two triangles;
    * one common vertex ``s``, faces ``(s, b, c)`` and ``(s, d, e)``: they meet elsewhere exactly
      when the far edge ``bc`` touches the second triangle or ``de`` touches the first (the
      intersection is a segment from ``s``, whose far end lies on one of these edges);
    * a common edge: non-coplanar triangles meet only along it, so only a fold (both in one
      plane, on the same side of the edge) counts;
    * three common vertices (a duplicate face, either orientation): always.

    Faces that touch at coincident but distinct vertices (different indices at one position)
    are reported: the mesh is not connected there. Zero-area faces have no normal; their
    remaining axes still decide, but clean meshes first
    (:func:`stressform.geometry.repair.repair_mesh`).

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles (orientation does not matter).
    rtol : float
        Touching distance as a fraction of the bounding-box diagonal (:data:`INTERSECT_RTOL`).
    faces : (s,) int64, optional
        Report only pairs with at least one face in this set (e.g. the faces that moved since a
        previous check); the broad phase then searches from these faces only.

    Returns
    -------
    pairs : (k, 2) int64
        Face indices ``(f, g)`` with ``f < g``, rows in lexicographic order.

    Notes
    -----
    Broad phase: KD-tree range queries over face bounding spheres grouped by size, filtered to
    overlapping (tolerance-inflated) bounding boxes. Narrow phase: separating-axis tests, in
    float64, vectorized over chunks of candidate pairs. About 1-2 s for 100,000 faces.
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    if len(F) < 2:
        return np.zeros((0, 2), np.int64)
    tol = float(rtol) * _bbox_diagonal(V[np.unique(F)])
    P = V[F]                                            # (m, 3, 3)
    pairs = _overlapping_boxes(P.min(axis=1) - tol, P.max(axis=1) + tol, faces)
    hit = np.zeros(len(pairs), dtype=bool)
    for s in range(0, len(pairs), _PAIR_CHUNK):
        part = pairs[s:s + _PAIR_CHUNK]
        hit[s:s + _PAIR_CHUNK] = _narrow_phase(P, F, part, tol)
    out = pairs[hit]
    return out[np.lexsort((out[:, 1], out[:, 0]))]


def _narrow_phase(P: np.ndarray, F: np.ndarray, pairs: np.ndarray, tol: float) -> np.ndarray:
    """:func:`self_intersections` for candidate ``pairs (p, 2)``: ``(p,) bool``."""
    fi, fj = pairs[:, 0], pairs[:, 1]
    count, match = _classify_shared(F[fi], F[fj])
    hit = count >= 3
    # No common vertex.
    k = np.flatnonzero(count == 0)
    hit[k] = _triangles_touch(P[fi[k]], P[fj[k]], tol)
    # One common vertex: rotate both faces so that it comes first, then test the far edges.
    k = np.flatnonzero(count == 1)
    if k.size:
        r, s = np.nonzero(match[k].any(axis=2))[1], np.nonzero(match[k].any(axis=1))[1]
        rot = (np.arange(3)[None, :] + r[:, None]) % 3
        Pi = np.take_along_axis(P[fi[k]], rot[:, :, None], axis=1)
        rot = (np.arange(3)[None, :] + s[:, None]) % 3
        Pj = np.take_along_axis(P[fj[k]], rot[:, :, None], axis=1)
        # A face whose far vertices lie strictly on one side of the other's plane touches that
        # plane only at the shared vertex: most fan neighbours end here.
        ni, oki = _unit_normals(Pi)
        nj, okj = _unit_normals(Pj)
        hj = np.einsum("ki,kvi->kv", ni, Pj[:, 1:] - Pi[:, :1])
        hi = np.einsum("ki,kvi->kv", nj, Pi[:, 1:] - Pj[:, :1])
        clear = _one_side(oki, hj, tol) | _one_side(okj, hi, tol)
        r = np.flatnonzero(~clear)
        hit[k[r]] = (_segments_touch_triangles(Pi[r, 1:], Pj[r], tol)
                     | _segments_touch_triangles(Pj[r, 1:], Pi[r], tol))
    # One common edge: the vertices not in the other face are the apexes.
    k = np.flatnonzero(count == 2)
    if k.size:
        sub = match[k]
        apex_i = np.argmin(sub.any(axis=2), axis=1)     # the corner of f_i matching nothing
        apex_j = np.argmin(sub.any(axis=1), axis=1)
        Pi, Pj = P[fi[k]], P[fj[k]]
        rows = np.arange(k.size)
        a = Pi[rows, (apex_i + 1) % 3]
        b = Pi[rows, (apex_i + 2) % 3]
        hit[k] = _folded(a, b, Pi[rows, apex_i], Pj[rows, apex_j], tol)
    return hit


# ----------------------------------------------------------------------------------------------
# Rays
# ----------------------------------------------------------------------------------------------

def _ray_grid(P: np.ndarray):
    """Uniform grid over triangles ``P (m, 3, 3)`` for :func:`ray_hits`.

    A cell is about one face across (:data:`_CELLS_PER_FACE`), coarsened until the faces'
    bounding boxes cover at most :data:`_ENTRIES_PER_FACE` cells per face on average. Returns
    ``lo (3,)``, cell size ``h``, ``dims (3,)``, and the cell contents as CSR ``start
    (cells + 1,)``, ``items (entries,)`` of face indices.
    """
    m = len(P)
    blo, bhi = P.min(axis=1), P.max(axis=1)
    lo, hi = blo.min(axis=0), bhi.max(axis=0)
    # Pad the box so that no face lies on its surface, where a hit would round to just outside.
    pad = _GRID_PAD * max(float(np.max(hi - lo)), np.finfo(float).tiny)
    lo, hi = lo - pad, hi + pad
    extent = hi - lo
    size = float(np.median((bhi - blo).max(axis=1)))
    volume = float(np.prod(np.maximum(extent, size)))
    h = max(size, (volume / (_CELLS_PER_FACE * m)) ** (1.0 / 3.0), float(extent.max()) / 1024)
    while True:                                         # a few passes at most: h doubles
        dims = np.maximum(np.ceil(extent / h).astype(np.int64), 1)
        c0 = np.clip(np.floor((blo - lo) / h).astype(np.int64), 0, dims - 1)
        c1 = np.clip(np.floor((bhi - lo) / h).astype(np.int64), 0, dims - 1)
        span = c1 - c0 + 1
        count = np.prod(span, axis=1)
        if count.sum() <= _ENTRIES_PER_FACE * m or np.all(dims == 1):
            break
        h *= 2.0
    face = np.repeat(np.arange(m), count)
    first = np.cumsum(count) - count
    local = np.arange(count.sum()) - np.repeat(first, count)   # index inside the face's block
    sp = span[face]
    ix = c0[face, 0] + local // (sp[:, 1] * sp[:, 2])
    iy = c0[face, 1] + (local // sp[:, 2]) % sp[:, 1]
    iz = c0[face, 2] + local % sp[:, 2]
    cell = (ix * dims[1] + iy) * dims[2] + iz
    order = np.argsort(cell, kind="stable")
    start = np.zeros(int(np.prod(dims)) + 1, dtype=np.int64)
    np.cumsum(np.bincount(cell, minlength=int(np.prod(dims))), out=start[1:])
    return lo, h, dims, start, face[order]


def _moller_trumbore(o: np.ndarray, d: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Distance along unit rays ``o + t d`` (each ``(k, 3)``) to triangles ``T (k, 3, 3)``.

    Moeller & Trumbore (1997); ``inf`` for a miss or a ray parallel to the plane
    (:data:`RAY_PARALLEL_COS`). Barycentric bounds are widened by :data:`RAY_BARY_TOL`.
    """
    e1, e2 = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
    pvec = np.cross(d, e2)
    det = _dot(e1, pvec)
    area2 = np.linalg.norm(np.cross(e1, e2), axis=1)
    ok = np.abs(det) > RAY_PARALLEL_COS * area2
    inv = np.zeros_like(det)
    inv[ok] = 1.0 / det[ok]
    tvec = o - T[:, 0]
    u = _dot(tvec, pvec) * inv
    qvec = np.cross(tvec, e1)
    v = _dot(d, qvec) * inv
    t = _dot(e2, qvec) * inv
    ok &= (u >= -RAY_BARY_TOL) & (v >= -RAY_BARY_TOL) & (u + v <= 1.0 + RAY_BARY_TOL)
    return np.where(ok, t, np.inf)


def ray_hits(V: np.ndarray, F: np.ndarray, origins: np.ndarray, directions: np.ndarray,
             skip_vertex: np.ndarray | None = None, max_distance: float | np.ndarray = np.inf,
             min_distance: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """First face hit by each ray.

    All rays walk a uniform grid over the faces together (3-D DDA, Amanatides & Woo 1987), one
    cell per step, vectorized over the rays still searching; a ray stops in the first cell whose
    exit lies beyond the nearest hit found so far. Each step tests the faces listed in the
    rays' current cells (Moeller-Trumbore).

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles (either side is hit).
    origins : (r, 3) float64
        Ray starts.
    directions : (r, 3) float64
        Ray directions; normalized here (zero rows hit nothing).
    skip_vertex : (r,) int64, optional
        Faces using this vertex are ignored by that ray (cast from a vertex: its own fan);
        ``-1`` ignores nothing.
    max_distance : float or (r,) float64
        Hits farther than this are ignored (mesh units).
    min_distance : float
        Hits nearer than this are ignored (mesh units).

    Returns
    -------
    distance : (r,) float64
        Distance to the first hit, ``inf`` where none.
    face : (r,) int64
        Index of the face hit, ``-1`` where none.
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    o_all = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    d_all, has_dir = _unit(np.asarray(directions, dtype=np.float64).reshape(-1, 3))
    r = len(o_all)
    skip_all = (np.full(r, -1, np.int64) if skip_vertex is None
                else np.asarray(skip_vertex, dtype=np.int64).reshape(r))
    t_far = np.broadcast_to(np.asarray(max_distance, dtype=np.float64), (r,)).copy()
    best = np.full(r, np.inf)
    best_face = np.full(r, -1, dtype=np.int64)
    if len(F) == 0 or r == 0:
        return best, best_face
    P = V[F]
    lo, h, dims, start, items = _ray_grid(P)
    hi = lo + dims * h
    # Clip each ray to the grid box (slab method).
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d_all
        ta = (lo - o_all) * inv
        tb = (hi - o_all) * inv
    flat = d_all == 0.0
    inside = (o_all >= lo) & (o_all <= hi)
    ta = np.where(flat, np.where(inside, -np.inf, np.inf), ta)
    tb = np.where(flat, np.where(inside, np.inf, -np.inf), tb)
    t_in = np.maximum(np.minimum(ta, tb).max(axis=1), float(min_distance))
    t_out = np.minimum(np.maximum(ta, tb).min(axis=1), t_far)
    live = np.flatnonzero(has_dir & (t_in <= t_out))
    o, d, skip, t_end = o_all[live], d_all[live], skip_all[live], t_out[live]
    p = o + t_in[live, None] * d
    cell = np.clip(np.floor((p - lo) / h).astype(np.int64), 0, dims - 1)
    step = np.where(d > 0, 1, -1).astype(np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_next = np.where(d != 0, (lo + (cell + (step > 0)) * h - o) / d, np.inf)
        t_delta = np.where(d != 0, h / np.abs(d), np.inf)
    ray = live
    cur = np.full(len(ray), np.inf)
    cur_face = np.full(len(ray), -1, dtype=np.int64)
    while ray.size:                                     # at most dims.sum() steps
        lin = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
        cnt = start[lin + 1] - start[lin]
        if cnt.sum():
            rid = np.repeat(np.arange(len(ray)), cnt)
            pos = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt) + start[lin][rid]
            fid = items[pos]
            t = _moller_trumbore(o[rid], d[rid], P[fid])
            good = ((t >= min_distance) & (t <= t_end[rid]) & (t < cur[rid])
                    & ~np.any(F[fid] == skip[rid, None], axis=1))
            if np.any(good):
                rid, fid, t = rid[good], fid[good], t[good]
                order = np.lexsort((t, rid))
                rid, fid, t = rid[order], fid[order], t[order]
                first = np.r_[True, rid[1:] != rid[:-1]]
                cur[rid[first]] = t[first]
                cur_face[rid[first]] = fid[first]
        exit_t = t_next.min(axis=1)
        done = (cur <= exit_t) | (exit_t >= t_end)
        axis = np.argmin(t_next, axis=1)
        rows = np.arange(len(ray))
        cell[rows, axis] += step[rows, axis]
        t_next[rows, axis] += t_delta[rows, axis]
        done |= np.any((cell < 0) | (cell >= dims), axis=1)
        if np.any(done):
            best[ray[done]] = cur[done]
            best_face[ray[done]] = cur_face[done]
            keep = ~done
            ray, o, d, skip, t_end = ray[keep], o[keep], d[keep], skip[keep], t_end[keep]
            cell, t_next, t_delta, step = cell[keep], t_next[keep], t_delta[keep], step[keep]
            cur, cur_face = cur[keep], cur_face[keep]
    return best, best_face
