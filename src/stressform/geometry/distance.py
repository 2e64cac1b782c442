"""Unsigned distance to a triangle mesh and the implicit function of a shell around it.

The shell of thickness ``t`` around a mid-surface ``(V, F)`` is the set where
``phi(r) = t/2 - dist(r, mid-surface) >= 0`` (paper 000 §4.2.2, ``phi_shell``: positive inside,
zero on the two faces, negative outside -- the sign convention of eq. 13).

Broad phase: a uniform grid of cubic cells, stored sparsely as sorted cell keys. Each triangle is
entered into every cell that its bounding box, grown by the query band, overlaps; a query point
then tests only the triangles of its own cell. Narrow phase: exact closest point on a triangle
(Voronoi regions of the vertices, edges and face). Both run in numba kernels, parallel over points.

Only points within ``band`` of the surface get their exact distance. Any other point is reported
at distance ``band`` (face ``-1``, closest point NaN), so ``phi`` there is clamped to
``t/2 - band`` -- the right sign, but not the right value. The default band is the thickness, so
``phi`` is exact on ``[-t/2, t/2]`` and clamped to ``-t/2`` beyond; a caller that smooths ``phi``
over a wider interval (a regularized Heaviside of width ``eta``) passes ``band >= t/2 + eta``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from stressform.errors import InputError

__all__ = ["TriangleGrid", "locate_in_tets", "locate_on_surface", "outside_distance", "shell_implicit",
           "surface_distance"]

#: Target grid cell edge, in units of max(band, mean triangle edge): a cell then holds a few
#: triangles' worth of surface and each triangle lands in about 2^3 to 3^3 cells.
_CELL_PER_SCALE = 1.0

#: Largest number of (triangle, cell) entries per triangle before the grid is coarsened
#: (slivers, or a band far wider than the triangles).
_ENTRIES_PER_TRIANGLE = 64


@njit(cache=True)
def _closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point of triangle (a, b, c) to p by its Voronoi regions (vertex, edge, face)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        w = d1 / (d1 - d3)
        return ax + w * abx, ay + w * aby, az + w * abz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
    denom = va + vb + vc
    if denom <= 0.0:  # degenerate (zero-area) triangle: fall back to its vertices
        return ax, ay, az
    v = vb / denom
    w = vc / denom
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w


@njit(cache=True)
def _cell_ranges(T, origin, h, band, dims):
    """Per triangle, the inclusive cell index ranges (m, 3, 2) of its box grown by ``band``."""
    m = T.shape[0]
    rng = np.empty((m, 3, 2), dtype=np.int64)
    for f in range(m):
        for a in range(3):
            lo = min(T[f, 0, a], T[f, 1, a], T[f, 2, a]) - band
            hi = max(T[f, 0, a], T[f, 1, a], T[f, 2, a]) + band
            i0 = int(np.floor((lo - origin[a]) / h))
            i1 = int(np.floor((hi - origin[a]) / h))
            rng[f, a, 0] = min(max(i0, 0), dims[a] - 1)
            rng[f, a, 1] = min(max(i1, 0), dims[a] - 1)
    return rng


@njit(cache=True)
def _fill_entries(rng, dims):
    """(cell key, triangle) entries of all triangles, keys ``(ix * ny + iy) * nz + iz``."""
    m = rng.shape[0]
    counts = np.empty(m + 1, dtype=np.int64)
    counts[0] = 0
    for f in range(m):
        c = 1
        for a in range(3):
            c *= rng[f, a, 1] - rng[f, a, 0] + 1
        counts[f + 1] = counts[f] + c
    keys = np.empty(counts[m], dtype=np.int64)
    tris = np.empty(counts[m], dtype=np.int64)
    for f in range(m):
        k = counts[f]
        for ix in range(rng[f, 0, 0], rng[f, 0, 1] + 1):
            for iy in range(rng[f, 1, 0], rng[f, 1, 1] + 1):
                for iz in range(rng[f, 2, 0], rng[f, 2, 1] + 1):
                    keys[k] = (ix * dims[1] + iy) * dims[2] + iz
                    tris[k] = f
                    k += 1
    return keys, tris


@njit(cache=True, parallel=True)
def _query(P, T, sphere, origin, h, dims, cell_keys, cell_start, cell_tris, band):
    q = P.shape[0]
    dist = np.full(q, band)
    closest = np.full((q, 3), np.nan)
    face = np.full(q, -1, dtype=np.int64)
    band2 = band * band
    for i in prange(q):
        px, py, pz = P[i, 0], P[i, 1], P[i, 2]
        ix = int(np.floor((px - origin[0]) / h))
        iy = int(np.floor((py - origin[1]) / h))
        iz = int(np.floor((pz - origin[2]) / h))
        if ix < 0 or iy < 0 or iz < 0 or ix >= dims[0] or iy >= dims[1] or iz >= dims[2]:
            continue
        key = (ix * dims[1] + iy) * dims[2] + iz
        j = np.searchsorted(cell_keys, key)
        if j >= cell_keys.shape[0] or cell_keys[j] != key:
            continue
        best = band2
        for e in range(cell_start[j], cell_start[j + 1]):
            f = cell_tris[e]
            # bounding-sphere lower bound: skip triangles that cannot beat the best so far
            sx, sy, sz = px - sphere[f, 0], py - sphere[f, 1], pz - sphere[f, 2]
            lb = np.sqrt(sx * sx + sy * sy + sz * sz) - sphere[f, 3]
            if lb > 0.0 and lb * lb > best:
                continue
            cx, cy, cz = _closest_on_triangle(px, py, pz, T[f, 0, 0], T[f, 0, 1], T[f, 0, 2],
                                              T[f, 1, 0], T[f, 1, 1], T[f, 1, 2],
                                              T[f, 2, 0], T[f, 2, 1], T[f, 2, 2])
            d2 = (px - cx) ** 2 + (py - cy) ** 2 + (pz - cz) ** 2
            if d2 <= best:
                best = d2
                face[i] = f
                closest[i, 0], closest[i, 1], closest[i, 2] = cx, cy, cz
        if face[i] >= 0:
            dist[i] = np.sqrt(best)
    return dist, closest, face


class TriangleGrid:
    """Closest-point queries on a triangle mesh within a distance ``band``.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles.
    band : float
        Largest distance answered exactly (mesh units, > 0); farther points are reported at
        distance ``band`` with face ``-1``.
    """

    def __init__(self, V: np.ndarray, F: np.ndarray, band: float):
        V = np.asarray(V, dtype=np.float64)
        F = np.asarray(F, dtype=np.int64)
        if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
            raise InputError(f"distance: need V (n, 3) and a non-empty F (m, 3), got {V.shape} and {F.shape}")
        if F.min() < 0 or F.max() >= len(V):
            raise InputError("distance: a face refers to a vertex that does not exist")
        if not (np.isfinite(band) and band > 0.0):
            raise InputError(f"distance: band must be a positive length, got {band}")
        self.band = float(band)
        self.triangles = np.ascontiguousarray(V[F])
        center = self.triangles.mean(axis=1)
        radius = np.linalg.norm(self.triangles - center[:, None, :], axis=2).max(axis=1)
        self.spheres = np.ascontiguousarray(np.column_stack([center, radius * (1.0 + 1e-12)]))
        lo = self.triangles.reshape(-1, 3).min(axis=0) - self.band
        hi = self.triangles.reshape(-1, 3).max(axis=0) + self.band
        edge = np.linalg.norm(self.triangles - np.roll(self.triangles, 1, axis=1), axis=2).mean()
        h = _CELL_PER_SCALE * max(self.band, edge)
        while True:
            dims = np.maximum(np.ceil((hi - lo) / h).astype(np.int64), 1)
            rng = _cell_ranges(self.triangles, lo, h, self.band, dims)
            per_tri = np.prod(rng[:, :, 1] - rng[:, :, 0] + 1, axis=1)
            if per_tri.mean() <= _ENTRIES_PER_TRIANGLE and np.prod(dims.astype(float)) < 2.0 ** 62:
                break
            h *= 1.5
        keys, tris = _fill_entries(rng, dims)
        order = np.argsort(keys, kind="stable")
        keys, tris = keys[order], tris[order]
        self.cell_keys, first = np.unique(keys, return_index=True)
        self.cell_start = np.append(first, len(keys)).astype(np.int64)
        self.cell_tris = tris
        self.origin, self.cell_size, self.dims = lo, h, dims

    def query(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distance ``(q,)``, closest point ``(q, 3)`` and its face ``(q,)`` of each point.

        Points farther than ``band`` get distance ``band``, closest point NaN and face -1.
        """
        P = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        return _query(P, self.triangles, self.spheres, self.origin, self.cell_size, self.dims,
                      self.cell_keys, self.cell_start, self.cell_tris, self.band)


def surface_distance(V: np.ndarray, F: np.ndarray, points: np.ndarray, band: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unsigned distance from ``points (q, 3)`` to the mesh, exact up to ``band``.

    Returns distance ``(q,)`` (clamped to ``band``), closest point ``(q, 3)`` (NaN beyond the
    band) and the face it lies on ``(q,)`` (-1 beyond the band).
    """
    return TriangleGrid(V, F, band).query(points)


def locate_on_surface(V: np.ndarray, F: np.ndarray, points: np.ndarray, band: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The closest point of the mesh to each of ``points (q, 3)``, as a face and barycentric
    coordinates in it: every point is located (the band is doubled for the points beyond it, so
    ``band`` is a first guess, e.g. a few edge lengths, not a limit).

    Returns ``face (q,)`` int64, ``bary (q, 3)`` (non-negative, summing to 1: the closest point is
    ``bary @ V[F[face]]``) and ``dist (q,)`` (mesh units).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    face = np.full(len(P), -1, np.int64)
    dist = np.zeros(len(P))
    closest = np.zeros((len(P), 3))
    todo = np.arange(len(P))
    reach = 2.0 * float(np.linalg.norm(np.ptp(np.vstack([V, P]), axis=0))) + band
    while len(todo):
        d, c, f = TriangleGrid(V, F, band).query(P[todo])
        hit = (f >= 0) | (band > reach)
        face[todo[hit]], dist[todo[hit]], closest[todo[hit]] = f[hit], d[hit], c[hit]
        todo, band = todo[~hit], 2.0 * band
    T = V[F[face]]
    e1, e2, r = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0], closest - T[:, 0]
    d11, d12, d22 = (np.einsum("ij,ij->i", x, y) for x, y in ((e1, e1), (e1, e2), (e2, e2)))
    r1, r2 = np.einsum("ij,ij->i", r, e1), np.einsum("ij,ij->i", r, e2)
    det = np.maximum(d11 * d22 - d12 * d12, np.finfo(float).tiny)
    l1, l2 = (d22 * r1 - d12 * r2) / det, (d11 * r2 - d12 * r1) / det
    bary = np.clip(np.column_stack([1.0 - l1 - l2, l1, l2]), 0.0, None)
    return face, bary / bary.sum(axis=1, keepdims=True), dist


def shell_implicit(V: np.ndarray, F: np.ndarray, thickness: float, points: np.ndarray,
                   band: float | None = None, return_closest: bool = False, edges: str = "flat"):
    """Implicit function of the shell of ``thickness`` around the mid-surface (paper 000 §4.2.2).

    ``phi = thickness / 2 - dist(r, mid-surface)``: positive inside the shell, negative outside
    (eq. 13). Exact where ``dist <= band`` (default ``band = thickness``); clamped to
    ``thickness / 2 - band`` farther away.

    ``edges = "flat"`` (default) cuts the wall square at an open mid-surface's boundary, as the
    extruded shells of the other methods and the solid checks (``stressform.verification``) end:
    ``phi = min(t/2 - dist, g)`` with ``g`` the closest point's distance to the boundary polyline;
    beyond the boundary (the closest point on it) ``phi = min(t/2 - |a|, -b)``, ``a`` and ``b`` the
    normal and in-plane parts of the offset from the closest point.
    ``"round"`` is the paper's distance-only shell, whose walls end in half-cylinders of radius
    t/2 (10 % of the bending stiffness of a 16 mm wide, 2 mm plate, missing from the checks).

    Parameters
    ----------
    V : (n, 3) float64, F : (m, 3) int64
        Mid-surface mesh.
    thickness : float
        Shell thickness (mesh units, > 0).
    points : (q, 3) float64
        Query points.
    band : float, optional
        Distance up to which ``phi`` is exact.
    return_closest : bool
        Also return the foot point ``(q, 3)`` on the mid-surface and its face ``(q,)`` (NaN / -1
        beyond the band); the face gives the normal for the pattern frames.
    edges : "flat" or "round"

    Returns
    -------
    phi : (q,) float64, or (phi, closest, face)
    """
    if not (np.isfinite(thickness) and thickness > 0.0):
        raise InputError(f"shell thickness must be a positive length, got {thickness}")
    if edges not in ("flat", "round"):
        raise InputError(f"shell edges must be 'flat' or 'round', got {edges!r}")
    band = float(thickness) if band is None else float(band)
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    dist, closest, face = surface_distance(V, F, points, band)
    phi = 0.5 * thickness - dist
    if edges == "flat":
        from .topology import boundary_edges

        boundary = boundary_edges(F)
        near = np.flatnonzero(face >= 0)
        if len(boundary) and near.size:
            phi[near] = _flat_edged(V, F, boundary, thickness, points[near], closest[near], face[near], dist[near])
    return (phi, closest, face) if return_closest else phi


def _flat_edged(V, F, boundary, thickness, P, foot, face, dist) -> np.ndarray:
    """phi of ``shell_implicit(edges="flat")`` (k,) for points ``P`` (k, 3) with feet ``foot`` on
    faces ``face`` at distances ``dist``: ``min(t/2 - dist, g)``, or ``min(t/2 - |a|, -b)`` beyond
    the boundary."""
    from scipy.spatial import cKDTree

    from .topology import face_normals

    n = face_normals(V, F)[face]
    d = P - foot
    a = np.abs(np.einsum("ij,ij->i", d, n))
    overshoot = np.sqrt(np.maximum(dist ** 2 - a ** 2, 0.0))        # in-plane offset: > 0 only beyond the boundary
    A, B = V[boundary[:, 0]], V[boundary[:, 1]]
    # distance of the feet to the boundary polyline: exact point-segment distances to the
    # segments of the nearest few boundary samples (samples at most a quarter segment apart)
    length = np.linalg.norm(B - A, axis=1)
    k = np.maximum(np.ceil(4.0 * length / max(float(np.median(length)), 1e-300)).astype(np.int64), 1)
    seg = np.repeat(np.arange(len(A)), k)
    t = (np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k) + 0.5) / k[seg]
    samples = A[seg] + t[:, None] * (B[seg] - A[seg])
    near_k = min(8, len(samples))
    _, idx = cKDTree(samples).query(foot, k=near_k)
    idx = idx.reshape(len(foot), near_k)
    cand = seg[idx]                                                  # (q, k) segments
    a0, ab = A[cand], (B - A)[cand]
    s = np.einsum("qkj,qkj->qk", foot[:, None, :] - a0, ab) / np.maximum(np.einsum("qkj,qkj->qk", ab, ab), 1e-300)
    proj = a0 + np.clip(s, 0.0, 1.0)[..., None] * ab
    g = np.linalg.norm(foot[:, None, :] - proj, axis=2).min(axis=1)
    # beyond the boundary: the foot is on it and the offset has an in-plane part (a foot on an
    # interior crease also gives one; there phi stays t/2 - dist)
    tol = 1e-9 * thickness
    beyond = (g <= tol) & (overshoot > tol)
    return np.where(beyond, np.minimum(0.5 * thickness - a, -overshoot), np.minimum(0.5 * thickness - dist, g))


def locate_in_tets(points: np.ndarray, tets: np.ndarray, X: np.ndarray, candidates: int = 12
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The tet containing each point of ``X`` (p, 3): among the ``candidates`` tets of nearest
    centroid, the one whose smallest barycentric coordinate is largest. Returns its index (p,)
    int64 and the point's barycentric coordinates in it (p, 4), all >= 0 inside it; some negative
    for a point outside all candidates (the nearest tet is then returned)."""
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64)
    tets = np.asarray(tets, dtype=np.int64)
    X = np.asarray(X, dtype=np.float64).reshape(-1, 3)
    if len(X) == 0:
        return np.zeros(0, np.int64), np.zeros((0, 4))
    k = int(min(candidates, len(tets)))
    _, near = cKDTree(points[tets].mean(axis=1)).query(X, k=k)
    near = np.asarray(near).reshape(len(X), k)
    P = points[tets[near]]                                   # (p, k, 4, 3)
    A = np.transpose(P[:, :, 1:] - P[:, :, :1], (0, 1, 3, 2))  # (p, k, 3, 3): columns v1-v0, v2-v0, v3-v0
    rhs = X[:, None, :] - P[:, :, 0]
    ok = np.abs(np.linalg.det(A)) > 0
    lam = np.zeros((len(X), k, 3))
    lam[ok] = np.linalg.solve(A[ok], rhs[ok][..., None])[..., 0]
    bary = np.concatenate([1.0 - lam.sum(axis=2, keepdims=True), lam], axis=2)   # (p, k, 4)
    bary[~ok] = -np.inf
    best = np.argmax(bary.min(axis=2), axis=1)
    return near[np.arange(len(X)), best], bary[np.arange(len(X)), best]


def outside_distance(points: np.ndarray, tets: np.ndarray, surface: TriangleGrid, X: np.ndarray,
                     inside_tol: float = 1e-9) -> np.ndarray:
    """(p,) distance of each point of ``X`` (p, 3) outside the tetrahedral solid ``(points, tets)``:
    0 inside a tet (smallest barycentric coordinate >= -``inside_tol``), else the distance to its
    boundary triangles, queried on ``surface`` (a :class:`TriangleGrid` of them: exact up to its
    band, the band beyond), built once by the caller for many queries."""
    X = np.asarray(X, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(X))
    if len(X) == 0:
        return out
    _, bary = locate_in_tets(points, tets, X)
    outside = np.flatnonzero(bary.min(axis=1) < -inside_tol)
    if len(outside):                    # a large tet among small ones: look wider before calling it out
        _, wide = locate_in_tets(points, tets, X[outside], candidates=64)
        outside = outside[wide.min(axis=1) < -inside_tol]
    if len(outside):
        out[outside] = surface.query(X[outside])[0]
    return out
