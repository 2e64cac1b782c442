"""Intersection queries on triangle meshes: self-intersecting face pairs, watertightness, rays.

Plain arrays in, plain arrays out (``V (n, 3) float64``, ``F (m, 3) int64``). Both queries use a
uniform grid over the faces' bounding boxes, built and walked by compiled numba kernels that run
in parallel: :func:`self_intersections` visits each face's cells once and tests every pair of
overlapping boxes exactly once with separating-axis tests; :func:`ray_hits` walks each ray
through the grid (3-D DDA) with Moeller-Trumbore tests. The kernels are cached on disk
(``cache=True``): the first call of a fresh install compiles them for a few seconds.

Tolerances are relative to the bounding-box diagonal, so results do not depend on the mesh's
units or on where it sits.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from stressform.geometry.topology import (
    _bbox_diagonal,
    _repeated_half_edges,
    edge_face_counts,
)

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

#: Target number of grid cells per face of the ray grid (a cell is then about one face across).
_CELLS_PER_FACE = 2.0

#: Largest number of (face, cell) entries of the ray grid per face before the grid is coarsened
#: (long slivers spanning many cells).
_ENTRIES_PER_FACE = 64

#: The same two numbers for the pair grid of :func:`self_intersections`. On the extruded
#: bunny (556k faces) 1 to 64 cells per face all took the same time within the noise (the
#: narrow phase dominates); the coarsest grid needs the least memory.
_PAIR_CELLS_PER_FACE = 1.0
_PAIR_ENTRIES_PER_FACE = 16

#: Relative padding of the grids' box: hits on the box's surface would otherwise round to
#: either side of the box; 1e-9 of the size is far above that round-off.
_GRID_PAD = 1e-9

__all__ = ["INTERSECT_RTOL", "is_watertight", "ray_hits", "self_intersections"]


def _unit(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``a`` scaled to unit length, and a mask of the rows that had a length (> 0)."""
    norm = np.linalg.norm(a, axis=-1)
    ok = norm > 0.0
    out = np.zeros_like(a)
    out[ok] = a[ok] / norm[ok][..., None]
    return out, ok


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
# Uniform grid over boxes (both queries)
# ----------------------------------------------------------------------------------------------

@njit(parallel=True, cache=True)
def _face_boxes(V: np.ndarray, F: np.ndarray, pad: float):
    """Bounding boxes of the faces, grown by ``pad`` on every side: ``lo, hi (m, 3)``."""
    m = F.shape[0]
    lo = np.empty((m, 3))
    hi = np.empty((m, 3))
    for f in prange(m):
        for a in range(3):
            x0, x1, x2 = V[F[f, 0], a], V[F[f, 1], a], V[F[f, 2], a]
            lo[f, a] = min(x0, x1, x2) - pad
            hi[f, a] = max(x0, x1, x2) + pad
    return lo, hi


@njit(parallel=True, cache=True)
def _cell_ranges(blo, bhi, lo, h: float, dims):
    """First and last cell ``c0, c1 (m, 3) int64`` of each box on a grid (origin ``lo``, cell
    size ``h``, ``dims`` cells), and the total number of (box, cell) entries."""
    m = blo.shape[0]
    c0 = np.empty((m, 3), dtype=np.int64)
    c1 = np.empty((m, 3), dtype=np.int64)
    count = np.empty(m, dtype=np.int64)
    for f in prange(m):
        n = 1
        for a in range(3):
            c0[f, a] = min(max(np.int64(np.floor((blo[f, a] - lo[a]) / h)), 0), dims[a] - 1)
            c1[f, a] = min(max(np.int64(np.floor((bhi[f, a] - lo[a]) / h)), 0), dims[a] - 1)
            n *= c1[f, a] - c0[f, a] + 1
        count[f] = n
    return c0, c1, count.sum()


@njit(parallel=True, cache=True)
def _gather_faces(V: np.ndarray, F: np.ndarray, ids: np.ndarray, pad: float):
    """Faces ``ids (k,)`` in that order, in one pass: corners ``V[F[ids]] (k, 3, 3)``, indices
    ``F[ids] (k, 3)`` and bounding boxes grown by ``pad``, ``lo, hi (k, 3)``."""
    k_n = len(ids)
    P = np.empty((k_n, 3, 3))
    Fk = np.empty((k_n, 3), dtype=np.int64)
    lo = np.empty((k_n, 3))
    hi = np.empty((k_n, 3))
    for k in prange(k_n):
        for c in range(3):
            Fk[k, c] = F[ids[k], c]
            for a in range(3):
                P[k, c, a] = V[Fk[k, c], a]
        for a in range(3):
            lo[k, a] = min(P[k, 0, a], P[k, 1, a], P[k, 2, a]) - pad
            hi[k, a] = max(P[k, 0, a], P[k, 1, a], P[k, 2, a]) + pad
    return P, Fk, lo, hi


def _grid_layout(blo: np.ndarray, bhi: np.ndarray, cells_per_face: float, entries_per_face: int):
    """Uniform grid over boxes ``[blo, bhi]`` (each ``(m, 3)``).

    A cell is about one median box across, or larger so that there are about
    ``cells_per_face`` cells per box, and no axis has more than 1024 cells; the cell size
    doubles until the boxes cover at most ``entries_per_face`` cells per box on average.
    Returns the padded grid origin ``lo (3,)``, cell size ``h``, ``dims (3,) int64`` and each
    box's first and last cell ``c0, c1 (m, 3) int64``.
    """
    m = len(blo)
    lo, hi = blo.min(axis=0), bhi.max(axis=0)
    # Pad the box so that no face lies on its surface, where a hit would round to just outside.
    pad = _GRID_PAD * max(float(np.max(hi - lo)), np.finfo(float).tiny)
    lo, hi = lo - pad, hi + pad
    extent = hi - lo
    size = float(np.median((bhi - blo).max(axis=1)))
    volume = float(np.prod(np.maximum(extent, size)))
    h = max(size, (volume / (cells_per_face * m)) ** (1.0 / 3.0), float(extent.max()) / 1024)
    while True:                                         # a few passes at most: h doubles
        dims = np.maximum(np.ceil(extent / h).astype(np.int64), 1)
        c0, c1, entries = _cell_ranges(blo, bhi, lo, h, dims)
        if entries <= entries_per_face * m or np.all(dims == 1):
            break
        h *= 2.0
    return lo, h, dims, c0, c1


@njit(cache=True)
def _grid_cells(c0: np.ndarray, c1: np.ndarray, dims: np.ndarray):
    """Contents of the cells of a grid with ``dims (3,)`` cells, box ``f`` covering cells
    ``c0[f] .. c1[f]`` (``(m, 3)`` each): CSR ``start (cells + 1,)``, ``items (entries,)`` of
    box indices, ascending within each cell (a counting sort: two passes over the entries)."""
    d1, d2 = dims[1], dims[2]
    n_cells = dims[0] * d1 * d2
    start = np.zeros(n_cells + 1, dtype=np.int64)
    for f in range(c0.shape[0]):
        for ix in range(c0[f, 0], c1[f, 0] + 1):
            for iy in range(c0[f, 1], c1[f, 1] + 1):
                for iz in range(c0[f, 2], c1[f, 2] + 1):
                    start[(ix * d1 + iy) * d2 + iz + 1] += 1
    for c in range(n_cells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    items = np.empty(start[n_cells], dtype=np.int64)
    for f in range(c0.shape[0]):
        for ix in range(c0[f, 0], c1[f, 0] + 1):
            for iy in range(c0[f, 1], c1[f, 1] + 1):
                for iz in range(c0[f, 2], c1[f, 2] + 1):
                    c = (ix * d1 + iy) * d2 + iz
                    items[fill[c]] = f
                    fill[c] += 1
    return start, items


def _cell_order(c0: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """Permutation ``(m,)`` of boxes that sorts them by their first cell ``c0 (m, 3)`` (stable)."""
    return np.argsort((c0[:, 0] * dims[1] + c0[:, 1]) * dims[2] + c0[:, 2], kind="stable")


# ----------------------------------------------------------------------------------------------
# Narrow phase: separating-axis tests on one pair, 3-vectors as tuples (no allocation)
# ----------------------------------------------------------------------------------------------

@njit(cache=True)
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True)
def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True)
def _cross3(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True)
def _unit3(a):
    """``a`` scaled to unit length and whether it had a length; ``(0, 0, 0)`` if not."""
    norm = np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    if norm > 0.0:
        return (a[0] / norm, a[1] / norm, a[2] / norm), True
    return (0.0, 0.0, 0.0), False


@njit(cache=True)
def _corner(P, f, k):
    return (P[f, k, 0], P[f, k, 1], P[f, k, 2])


@njit(cache=True)
def _triangle(P, f, r):
    """Corners of face ``f`` of ``P (m, 3, 3)``, starting at corner ``r`` (same orientation)."""
    return (_corner(P, f, r % 3), _corner(P, f, (r + 1) % 3), _corner(P, f, (r + 2) % 3))


@njit(cache=True)
def _gap(axis, A, B) -> float:
    """Distance between the projections of the point tuples ``A`` and ``B`` onto ``axis``
    (normalized here; negative when the intervals overlap, ``-inf`` for a zero axis)."""
    norm = np.sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2])
    if norm == 0.0:
        return -np.inf
    x, y, z = axis[0] / norm, axis[1] / norm, axis[2] / norm
    amin, amax = np.inf, -np.inf
    for a in A:
        p = x * a[0] + y * a[1] + z * a[2]
        amin, amax = min(amin, p), max(amax, p)
    bmin, bmax = np.inf, -np.inf
    for b in B:
        p = x * b[0] + y * b[1] + z * b[2]
        bmin, bmax = min(bmin, p), max(bmax, p)
    return max(bmin - amax, amin - bmax)


@njit(cache=True)
def _one_side(ok: bool, h0: float, h1: float, h2: float, tol: float) -> bool:
    """Whether the heights ``h0, h1, h2`` above an existing (``ok``) plane all lie beyond
    ``tol`` on one side of it."""
    return ok and (min(h0, h1, h2) > tol or max(h0, h1, h2) < -tol)


@njit(cache=True)
def _triangles_touch(P, Q, tol: float) -> bool:
    """Whether triangles ``P``, ``Q`` (tuples of three corners) come within ``tol``.

    Separating-axis theorem for two triangles: they are disjoint exactly when their projections
    onto one of the two normals, the nine cross products of an edge of each, or (for coplanar
    triangles, whose edge cross products all coincide with the normal) the six in-plane edge
    normals are disjoint. The cheap plane tests run first.
    """
    nP, okP = _unit3(_cross3(_sub(P[1], P[0]), _sub(P[2], P[0])))
    nQ, okQ = _unit3(_cross3(_sub(Q[1], Q[0]), _sub(Q[2], Q[0])))
    if _one_side(okP, _dot3(nP, _sub(Q[0], P[0])), _dot3(nP, _sub(Q[1], P[0])),
                 _dot3(nP, _sub(Q[2], P[0])), tol):
        return False
    if _one_side(okQ, _dot3(nQ, _sub(P[0], Q[0])), _dot3(nQ, _sub(P[1], Q[0])),
                 _dot3(nQ, _sub(P[2], Q[0])), tol):
        return False
    eP = (_sub(P[1], P[0]), _sub(P[2], P[1]), _sub(P[0], P[2]))
    eQ = (_sub(Q[1], Q[0]), _sub(Q[2], Q[1]), _sub(Q[0], Q[2]))
    for a in range(3):
        for b in range(3):
            if _gap(_cross3(eP[a], eQ[b]), P, Q) > tol:
                return False
    for e in range(3):
        if _gap(_cross3(nP, eP[e]), P, Q) > tol or _gap(_cross3(nQ, eQ[e]), P, Q) > tol:
            return False
    return True


@njit(cache=True)
def _segment_touches_triangle(S, T, tol: float) -> bool:
    """Whether the segment ``S`` (tuple of two points) comes within ``tol`` of triangle ``T``.

    A segment that crosses the triangle's plane meets it only at the crossing point, so that
    point is tested against the triangle's three edge lines (in-plane distances, ``>= -tol``
    inside). A segment within ``tol`` of the plane at both ends is coplanar: separating axes
    then decide (the normal, the segment crossed with each edge, the three in-plane edge normals
    and the segment's in-plane normal).
    """
    n, ok = _unit3(_cross3(_sub(T[1], T[0]), _sub(T[2], T[0])))
    d0, d1 = _dot3(n, _sub(S[0], T[0])), _dot3(n, _sub(S[1], T[0]))
    if ok and (min(d0, d1) > tol or max(d0, d1) < -tol):
        return False
    e = (_sub(T[1], T[0]), _sub(T[2], T[1]), _sub(T[0], T[2]))
    if ok and max(abs(d0), abs(d1)) > tol:              # crossing: where it pierces the plane
        lam = min(max(d0 / (d0 - d1), 0.0), 1.0)
        x = (S[0][0] + lam * (S[1][0] - S[0][0]), S[0][1] + lam * (S[1][1] - S[0][1]),
             S[0][2] + lam * (S[1][2] - S[0][2]))
        for k in range(3):
            inward, _ = _unit3(_cross3(n, e[k]))       # in-plane normal pointing inside
            if _dot3(inward, _sub(x, T[k])) < -tol:
                return False
        return True
    u = _sub(S[1], S[0])
    if _gap(n, S, T) > tol or _gap(_cross3(n, u), S, T) > tol:
        return False
    for k in range(3):
        if _gap(_cross3(u, e[k]), S, T) > tol or _gap(_cross3(n, e[k]), S, T) > tol:
            return False
    return True


@njit(cache=True)
def _folded(a, b, c, d, tol: float) -> bool:
    """Whether edge-adjacent triangles ``(a, b, c)`` and ``(a, b, d)`` fold onto each other.

    Two triangles on a common edge meet only along it unless they lie in one plane on the same
    side of it. With tolerance: the apex of one lies within ``tol`` of the other's plane, and
    the two apexes point the same way from the edge (their components across the edge have a
    positive dot product).
    """
    ab, ac, ad = _sub(b, a), _sub(c, a), _sub(d, a)
    u, _ = _unit3(ab)
    sc, sd = _dot3(ac, u), _dot3(ad, u)
    wc = (ac[0] - sc * u[0], ac[1] - sc * u[1], ac[2] - sc * u[2])
    wd = (ad[0] - sd * u[0], ad[1] - sd * u[1], ad[2] - sd * u[2])
    n1, _ = _unit3(_cross3(ab, ac))
    n2, _ = _unit3(_cross3(ab, ad))
    flat = min(abs(_dot3(n1, ad)), abs(_dot3(n2, ac))) <= tol
    return flat and _dot3(wc, wd) > 0.0


@njit(cache=True)
def _first_clear_bit(bits: int) -> int:
    """First of bits 0, 1, 2 that is not set (0 if all are: ``np.argmin`` of three Trues)."""
    return 0 if not bits & 1 else (1 if not bits & 2 else (2 if not bits & 4 else 0))


@njit(cache=True)
def _pair_intersects(P, F, i: int, j: int, tol: float) -> bool:
    """Whether faces ``i`` and ``j`` intersect beyond their shared vertices: the case logic of
    :func:`self_intersections` by the number of common vertex indices (0, 1, 2, 3)."""
    count = 0
    rows = 0                                            # bit r: corner r of i is shared
    cols = 0                                            # bit s: corner s of j is shared
    for r in range(3):
        for s in range(3):
            if F[i, r] == F[j, s]:
                count += 1
                rows |= 1 << r
                cols |= 1 << s
    if count >= 3:
        return True
    if count == 0:
        return _triangles_touch(_triangle(P, i, 0), _triangle(P, j, 0), tol)
    if count == 1:
        # Rotate both faces so that the shared vertex comes first, then test the far edges.
        r = 0 if rows & 1 else (1 if rows & 2 else 2)
        s = 0 if cols & 1 else (1 if cols & 2 else 2)
        A, B = _triangle(P, i, r), _triangle(P, j, s)
        # A face whose far vertices lie strictly on one side of the other's plane touches that
        # plane only at the shared vertex: most fan neighbours end here.
        nA, okA = _unit3(_cross3(_sub(A[1], A[0]), _sub(A[2], A[0])))
        nB, okB = _unit3(_cross3(_sub(B[1], B[0]), _sub(B[2], B[0])))
        hB1, hB2 = _dot3(nA, _sub(B[1], A[0])), _dot3(nA, _sub(B[2], A[0]))
        if okA and (min(hB1, hB2) > tol or max(hB1, hB2) < -tol):
            return False
        hA1, hA2 = _dot3(nB, _sub(A[1], B[0])), _dot3(nB, _sub(A[2], B[0]))
        if okB and (min(hA1, hA2) > tol or max(hA1, hA2) < -tol):
            return False
        return (_segment_touches_triangle((A[1], A[2]), B, tol)
                or _segment_touches_triangle((B[1], B[2]), A, tol))
    # One common edge: the corner of each face that matches nothing is its apex.
    apex_i = _first_clear_bit(rows)
    apex_j = _first_clear_bit(cols)
    return _folded(_corner(P, i, (apex_i + 1) % 3), _corner(P, i, (apex_i + 2) % 3),
                   _corner(P, i, apex_i), _corner(P, j, apex_j), tol)


@njit(parallel=True, cache=True)
def _intersecting_pairs(P, F, ids, blo, bhi, c0, c1, dims, start, items, queries, chosen, tol,
                        offsets, out):
    """Broad and narrow phase of :func:`self_intersections` from the faces ``queries (q,)``.

    Faces are rows of ``P (m, 3, 3)``, ``F (m, 3)``, the boxes ``blo, bhi`` and their cell
    ranges ``c0, c1 (m, 3)``, in an order of the caller's choosing; ``ids (m,)`` are the
    faces' indices in the mesh, which decide the argument order of the pair test. Each query
    face ``i`` visits the grid cells its box covers; a partner ``j`` (``j > i``, or any ``j``
    not in ``chosen (m,) bool``) is tested only in the one cell where the two boxes' overlap
    begins (``max(c0[i], c0[j])``), so every pair of overlapping boxes is tested once.
    Counting pass (``out`` of length 0): returns the number of intersecting partners per
    query. Filling pass: writes the mesh indices ``(min, max)`` of the pairs of query ``q`` to
    ``out[offsets[q]:]`` (``(total, 2) int64``).
    """
    d1, d2 = dims[1], dims[2]
    fill = out.shape[0] > 0
    every = bool(np.all(chosen))
    counts = np.zeros(len(queries), dtype=np.int64)
    for q in prange(len(queries)):
        i = queries[q]
        found = 0
        for ix in range(c0[i, 0], c1[i, 0] + 1):
            for iy in range(c0[i, 1], c1[i, 1] + 1):
                for iz in range(c0[i, 2], c1[i, 2] + 1):
                    c = (ix * d1 + iy) * d2 + iz
                    for k in range(start[c + 1] - 1, start[c] - 1, -1):
                        j = items[k]                    # descending: the partners j > i first
                        if j <= i and every:
                            break
                        if j == i or (j < i and chosen[j]):
                            continue
                        if (ix != max(c0[i, 0], c0[j, 0]) or iy != max(c0[i, 1], c0[j, 1])
                                or iz != max(c0[i, 2], c0[j, 2])):
                            continue
                        if not (blo[i, 0] <= bhi[j, 0] and blo[j, 0] <= bhi[i, 0]
                                and blo[i, 1] <= bhi[j, 1] and blo[j, 1] <= bhi[i, 1]
                                and blo[i, 2] <= bhi[j, 2] and blo[j, 2] <= bhi[i, 2]):
                            continue
                        f, g = (i, j) if ids[i] < ids[j] else (j, i)
                        if _pair_intersects(P, F, f, g, tol):
                            if fill:
                                out[offsets[q] + found, 0] = ids[f]
                                out[offsets[q] + found, 1] = ids[g]
                            found += 1
        counts[q] = found
    return counts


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
        previous check); the search then starts from these faces only.

    Returns
    -------
    pairs : (k, 2) int64
        Face indices ``(f, g)`` with ``f < g``, rows in lexicographic order.

    Notes
    -----
    Broad phase: a uniform grid over the faces' tolerance-inflated bounding boxes; each pair of
    overlapping boxes is found once, in the cell where their overlap begins. Narrow phase:
    separating-axis tests in float64, in the same compiled parallel loop. About 0.8 s for the
    556k faces of the extruded 278k bunny (bench/bench_intersect.py).
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    m = len(F)
    if m < 2:
        return np.zeros((0, 2), np.int64)
    used = np.zeros(len(V), dtype=bool)
    used[F.ravel()] = True                              # a mask, not np.unique: no sort
    tol = float(rtol) * _bbox_diagonal(V[used])
    blo, bhi = _face_boxes(V, F, tol)
    lo, h, dims, c0, c1 = _grid_layout(blo, bhi, _PAIR_CELLS_PER_FACE, _PAIR_ENTRIES_PER_FACE)
    chosen = np.ones(m, dtype=bool)
    if faces is not None:
        chosen[:] = False
        chosen[np.asarray(faces, dtype=np.int64)] = True
    # Faces in the order of their first cell: a face's grid neighbours then lie next to it in
    # memory (random access to the mesh's order took most of the time on 556k faces).
    ids = _cell_order(c0, dims)
    P, F, blo, bhi = _gather_faces(V, F, ids, tol)      # P: (m, 3, 3)
    c0, c1, _ = _cell_ranges(blo, bhi, lo, h, dims)
    chosen = chosen[ids]
    start, items = _grid_cells(c0, c1, dims)
    queries = np.flatnonzero(chosen)
    none = np.zeros((0, 2), np.int64)
    counts = _intersecting_pairs(P, F, ids, blo, bhi, c0, c1, dims, start, items, queries,
                                 chosen, tol, np.zeros(0, np.int64), none)
    hit = np.flatnonzero(counts)
    if hit.size == 0:
        return none
    queries, counts = queries[hit], counts[hit]         # intersections are few: rerun those
    offsets = np.cumsum(counts) - counts
    out = np.empty((int(counts.sum()), 2), np.int64)
    _intersecting_pairs(P, F, ids, blo, bhi, c0, c1, dims, start, items, queries, chosen,
                        tol, offsets, out)
    return out[np.lexsort((out[:, 1], out[:, 0]))]


# ----------------------------------------------------------------------------------------------
# Rays
# ----------------------------------------------------------------------------------------------

def _moller_trumbore(o: np.ndarray, d: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Distance along unit rays ``o + t d`` (each ``(k, 3)``) to triangles ``T (k, 3, 3)``.

    Moeller & Trumbore (1997), vectorized over ray/triangle pairs: the test of
    :func:`_walk_rays` for callers that already have their pairs (segment tests). ``inf`` for a
    miss or a ray parallel to the plane (:data:`RAY_PARALLEL_COS`); barycentric bounds are
    widened by :data:`RAY_BARY_TOL`.
    """
    e1, e2 = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
    pvec = np.cross(d, e2)
    det = np.einsum("ki,ki->k", e1, pvec)
    area2 = np.linalg.norm(np.cross(e1, e2), axis=1)
    ok = np.abs(det) > RAY_PARALLEL_COS * area2
    inv = np.zeros_like(det)
    inv[ok] = 1.0 / det[ok]
    tvec = o - T[:, 0]
    u = np.einsum("ki,ki->k", tvec, pvec) * inv
    qvec = np.cross(tvec, e1)
    v = np.einsum("ki,ki->k", d, qvec) * inv
    t = np.einsum("ki,ki->k", e2, qvec) * inv
    ok &= (u >= -RAY_BARY_TOL) & (v >= -RAY_BARY_TOL) & (u + v <= 1.0 + RAY_BARY_TOL)
    return np.where(ok, t, np.inf)


#: Rays per task of the parallel ray loop (the walk's small work arrays are allocated once per
#: task, not per ray).
_RAY_CHUNK = 1024


@njit(cache=True)
def _walk_ray(o, d, t_in, t_out, skip, min_distance, T0, E1, E2, area2, F, lo, h, dims, start,
              items, cell, step, t_next, t_delta):
    """Nearest hit ``(t, face)`` of the unit ray ``o + t d`` (tuples) on ``[t_in, t_out]``,
    ``(inf, -1)`` if none: walk the cells from the one holding ``o + t_in d`` (3-D DDA) and
    test each listed face not using vertex ``skip`` (Moeller & Trumbore 1997, bounds widened
    by :data:`RAY_BARY_TOL`); stop in the first cell whose exit lies beyond the nearest hit.
    ``cell, step, t_next, t_delta (3,)`` are work arrays."""
    for a in range(3):
        p = o[a] + t_in * d[a]
        cell[a] = min(max(np.int64(np.floor((p - lo[a]) / h)), 0), dims[a] - 1)
        step[a] = 1 if d[a] > 0 else -1
        if d[a] != 0.0:
            t_next[a] = (lo[a] + (cell[a] + (1 if step[a] > 0 else 0)) * h - o[a]) / d[a]
            t_delta[a] = h / abs(d[a])
        else:
            t_next[a] = np.inf
            t_delta[a] = np.inf
    cur, cur_face = np.inf, -1
    while True:                                         # at most dims.sum() steps
        c = (cell[0] * dims[1] + cell[1]) * dims[2] + cell[2]
        for k in range(start[c], start[c + 1]):
            f = items[k]
            if F[f, 0] == skip or F[f, 1] == skip or F[f, 2] == skip:
                continue
            e1 = (E1[f, 0], E1[f, 1], E1[f, 2])
            e2 = (E2[f, 0], E2[f, 1], E2[f, 2])
            pvec = _cross3(d, e2)
            det = _dot3(e1, pvec)
            if not abs(det) > RAY_PARALLEL_COS * area2[f]:
                continue
            inv = 1.0 / det
            tvec = (o[0] - T0[f, 0], o[1] - T0[f, 1], o[2] - T0[f, 2])
            u = _dot3(tvec, pvec) * inv
            if u < -RAY_BARY_TOL:
                continue
            qvec = _cross3(tvec, e1)
            v = _dot3(d, qvec) * inv
            if v < -RAY_BARY_TOL or u + v > 1.0 + RAY_BARY_TOL:
                continue
            t = _dot3(e2, qvec) * inv
            if t >= min_distance and t <= t_out and t < cur:
                cur, cur_face = t, f
        exit_t = min(t_next[0], t_next[1], t_next[2])
        if cur <= exit_t or exit_t >= t_out:
            break
        a = 0
        if t_next[1] < t_next[a]:
            a = 1
        if t_next[2] < t_next[a]:
            a = 2
        cell[a] += step[a]
        t_next[a] += t_delta[a]
        if cell[a] < 0 or cell[a] >= dims[a]:
            break
    return cur, cur_face


@njit(parallel=True, cache=True)
def _walk_rays(origins, dirs, has_dir, skip, t_far, min_distance, T0, E1, E2, area2, F,
               lo, h, dims, start, items):
    """Nearest hit of each ray of :func:`ray_hits`: ``(r,) float64`` distances, ``(r,) int64``
    faces. Each ray is clipped to the grid box (slab method) and walked by :func:`_walk_ray`.
    Faces given as corner ``T0``, edges ``E1, E2`` and ``area2`` (``|E1 x E2|``), each
    ``(m, 3)`` or ``(m,)``."""
    r_n = origins.shape[0]
    best = np.full(r_n, np.inf)
    best_face = np.full(r_n, -1, dtype=np.int64)
    hi = np.empty(3)
    for a in range(3):
        hi[a] = lo[a] + dims[a] * h
    for chunk in prange((r_n + _RAY_CHUNK - 1) // _RAY_CHUNK):
        cell = np.empty(3, dtype=np.int64)
        step = np.empty(3, dtype=np.int64)
        t_next = np.empty(3)
        t_delta = np.empty(3)
        for r in range(chunk * _RAY_CHUNK, min(r_n, (chunk + 1) * _RAY_CHUNK)):
            if not has_dir[r]:
                continue
            o = (origins[r, 0], origins[r, 1], origins[r, 2])
            d = (dirs[r, 0], dirs[r, 1], dirs[r, 2])
            t_enter, t_exit = -np.inf, np.inf
            for a in range(3):
                if d[a] == 0.0:                         # parallel to the slab: inside or miss
                    if not (o[a] >= lo[a] and o[a] <= hi[a]):
                        t_enter, t_exit = np.inf, -np.inf
                else:
                    inv = 1.0 / d[a]
                    ta, tb = (lo[a] - o[a]) * inv, (hi[a] - o[a]) * inv
                    t_enter = max(t_enter, min(ta, tb))
                    t_exit = min(t_exit, max(ta, tb))
            t_in, t_out = max(t_enter, min_distance), min(t_exit, t_far[r])
            if not t_in <= t_out:
                continue
            best[r], best_face[r] = _walk_ray(o, d, t_in, t_out, skip[r], min_distance, T0, E1,
                                              E2, area2, F, lo, h, dims, start, items, cell,
                                              step, t_next, t_delta)
    return best, best_face


def ray_hits(V: np.ndarray, F: np.ndarray, origins: np.ndarray, directions: np.ndarray,
             skip_vertex: np.ndarray | None = None, max_distance: float | np.ndarray = np.inf,
             min_distance: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """First face hit by each ray.

    Each ray walks a uniform grid over the faces (3-D DDA, Amanatides & Woo 1987), one cell per
    step, and stops in the first cell whose exit lies beyond the nearest hit found so far. Each
    step tests the faces listed in the current cell (Moeller-Trumbore). A compiled loop over the
    rays, in parallel.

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
    o_all = np.ascontiguousarray(np.asarray(origins, dtype=np.float64).reshape(-1, 3))
    d_all, has_dir = _unit(np.asarray(directions, dtype=np.float64).reshape(-1, 3))
    r = len(o_all)
    skip_all = (np.full(r, -1, np.int64) if skip_vertex is None
                else np.ascontiguousarray(np.asarray(skip_vertex, dtype=np.int64).reshape(r)))
    t_far = np.broadcast_to(np.asarray(max_distance, dtype=np.float64), (r,)).copy()
    if len(F) == 0 or r == 0:
        return np.full(r, np.inf), np.full(r, -1, dtype=np.int64)
    lo, h, dims, c0, c1 = _grid_layout(*_face_boxes(V, F, 0.0), _CELLS_PER_FACE,
                                       _ENTRIES_PER_FACE)
    start, items = _grid_cells(c0, c1, dims)
    # Face data stored in the order of the faces' first cell (memory locality); the cells
    # still list faces by ascending index, so equal distances resolve as in mesh order.
    order = _cell_order(c0, dims)
    row = np.empty_like(order)
    row[order] = np.arange(len(order))
    P, Fo, _, _ = _gather_faces(V, F, order, 0.0)
    T0 = np.ascontiguousarray(P[:, 0])
    E1, E2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    area2 = np.linalg.norm(np.cross(E1, E2), axis=1)
    dist, face = _walk_rays(o_all, d_all, has_dir, skip_all, t_far, float(min_distance), T0, E1,
                            E2, area2, Fo, lo, float(h), dims, start, row[items])
    return dist, np.where(face >= 0, order[np.maximum(face, 0)], -1)
