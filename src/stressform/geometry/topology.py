"""Normals, areas and connectivity of triangle meshes.

Plain arrays in, plain arrays out: vertices ``V (n, 3) float64`` and faces ``F (m, 3) int64``.
Everything is vectorized with numpy / scipy; the only Python loops are over bounded iteration
counts (pointer doubling, ``O(log n)`` passes), never over faces or vertices.

Half-edge convention used throughout (and by :mod:`stressform.geometry.repair`): half-edge
``3*f + k`` of face ``f`` runs from ``F[f, k]`` to ``F[f, (k + 1) % 3]``; it is the edge opposite
the corner ``(k + 2) % 3``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from stressform.errors import InputError

#: A face whose doubled area ``|(b - a) x (c - a)|`` is at most this fraction of its squared
#: longest edge counts as zero-area: the cross product of float64 vectors carries a rounding error
#: of about 4e-16 of ``|b - a| |c - a|``, so 1e-12 (about 2,000 times that) is only ever reached
#: by faces that are collinear up to round-off, whatever the mesh's scale.
ZERO_AREA_RTOL = 1e-12

__all__ = [
    "ZERO_AREA_RTOL",
    "TET_FACES",
    "tet_boundary_faces",
    "tet_signed_volumes",
    "triangle_min_angles",
    "face_areas",
    "face_normals",
    "vertex_normals",
    "signed_volume",
    "half_edges",
    "edges",
    "midpoint_subdivision",
    "edge_face_counts",
    "boundary_edges",
    "boundary_loops",
    "non_manifold_edges",
    "non_manifold_vertices",
    "face_adjacency",
    "connected_components_faces",
    "vertex_face_adjacency",
    "euler_characteristic",
    "cotangent_weights",
]


# ----------------------------------------------------------------------------------------------
# Geometry of faces and vertices
# ----------------------------------------------------------------------------------------------

def _bbox_diagonal(V: np.ndarray) -> float:
    """Length of the bounding-box diagonal of the points ``V (n, 3)``; 0 when there are none."""
    if len(V) == 0:
        return 0.0
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))


def _used_vertices(F: np.ndarray, n: int) -> np.ndarray:
    """``(n,) bool``: the vertices that some face of ``F`` uses."""
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    return used


def _face_cross(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``(b - a) x (c - a)`` per face, ``(m, 3)``: along the normal, length twice the area."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return np.cross(b - a, c - a)


def _zero_area_mask(V: np.ndarray, F: np.ndarray, cross: np.ndarray) -> np.ndarray:
    """``(m,) bool``: faces whose area is zero up to round-off (see :data:`ZERO_AREA_RTOL`)."""
    V = np.asarray(V, dtype=np.float64)
    P = V[F]                                            # (m, 3, 3)
    edge_sq = np.sum((P[:, [1, 2, 0]] - P) ** 2, axis=2)  # (m, 3) squared edge lengths
    doubled = np.linalg.norm(cross, axis=1)
    return doubled <= ZERO_AREA_RTOL * edge_sq.max(axis=1)


def face_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area of each triangle.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles as vertex indices.

    Returns
    -------
    areas : (m,) float64
        ``|(b - a) x (c - a)| / 2``, in the mesh's units squared; never negative.
    """
    return 0.5 * np.linalg.norm(_face_cross(V, F), axis=1)


def face_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Unit normal of each triangle, by the right-hand rule on ``(a, b, c)``.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles; counter-clockwise seen from the side the normal points to.

    Returns
    -------
    normals : (m, 3) float64
        Unit vectors; exactly ``0`` for faces of zero area (up to :data:`ZERO_AREA_RTOL`), whose
        direction is undefined.
    """
    F = np.asarray(F, dtype=np.int64)
    cross = _face_cross(V, F)
    norm = np.linalg.norm(cross, axis=1)
    zero = _zero_area_mask(V, F, cross) | (norm == 0.0)
    out = np.zeros_like(cross)
    out[~zero] = cross[~zero] / norm[~zero, None]
    return out


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area-weighted unit normal at each vertex.

    Each vertex gets the normalized sum of ``area * normal`` of its incident faces (equivalently
    of the faces' cross products), so large faces count more than slivers. This is the weighting
    of Gouraud/trimesh; angle weighting would be less sensitive to the triangulation but costs
    three ``arccos`` per face and is not needed by stressform's consumers (load directions,
    facing selectors).

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles, consistently oriented (otherwise the sums cancel).

    Returns
    -------
    normals : (n, 3) float64
        Unit vectors; ``0`` for vertices used by no face of non-zero area, or whose incident
        normals cancel exactly.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n = len(V)
    cross = _face_cross(V, F)                           # 2 * area * unit normal
    idx = F.ravel()
    acc = np.column_stack([
        np.bincount(idx, weights=np.repeat(cross[:, d], 3), minlength=n) for d in range(3)
    ])
    norm = np.linalg.norm(acc, axis=1)
    ok = norm > 0.0
    acc[ok] /= norm[ok, None]
    acc[~ok] = 0.0
    return acc


def _signed_volumes6(V: np.ndarray, F: np.ndarray, o: np.ndarray) -> np.ndarray:
    """Six times the signed volume of the tetrahedron ``(o, a, b, c)`` of each face: ``(m,)``."""
    a, b, c = V[F[:, 0]] - o, V[F[:, 1]] - o, V[F[:, 2]] - o
    return np.einsum("ij,ij->i", a, np.cross(b, c))


def signed_volume(V: np.ndarray, F: np.ndarray) -> float:
    """Volume enclosed by a closed triangle mesh, positive when its normals point outward.

    Sum of the signed volumes of the tetrahedra ``(o, a, b, c)`` (divergence theorem). The origin
    ``o`` is the bounding-box centre, which keeps round-off small for meshes far from the origin;
    for a closed surface the result does not depend on ``o``.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles of a closed, consistently oriented surface (for an open one the value depends on
        ``o`` and means little).

    Returns
    -------
    volume : float
        In the mesh's units cubed.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if len(F) == 0:
        return 0.0
    o = 0.5 * (V[F].reshape(-1, 3).min(axis=0) + V[F].reshape(-1, 3).max(axis=0))
    return float(_signed_volumes6(V, F, o).sum() / 6.0)


# ----------------------------------------------------------------------------------------------
# Edges
# ----------------------------------------------------------------------------------------------

def half_edges(F: np.ndarray) -> np.ndarray:
    """Directed edges of all faces.

    Parameters
    ----------
    F : (m, 3) int64
        Triangles.

    Returns
    -------
    half_edges : (3m, 2) int64
        Row ``3*f + k`` is ``(F[f, k], F[f, (k + 1) % 3])``.
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    return F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)


def _edge_keys(pairs: np.ndarray) -> tuple[np.ndarray, np.int64]:
    """One int64 key per undirected edge ``(a, b)``: ``min * base + max``; returns keys, base."""
    lo = np.minimum(pairs[:, 0], pairs[:, 1])
    hi = np.maximum(pairs[:, 0], pairs[:, 1])
    base = np.int64(hi.max() + 1) if hi.size else np.int64(1)
    if base > 3_037_000_499:                            # base**2 would overflow int64
        raise ValueError(f"too many vertices ({int(base)}) for int64 edge keys")
    return lo * base + hi, base


def edges(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges and the edge index of every face side.

    Parameters
    ----------
    F : (m, 3) int64
        Triangles.

    Returns
    -------
    unique_edges : (e, 2) int64
        Each edge once, as ``(low, high)`` vertex indices, rows in lexicographic order.
    face_edge : (m, 3) int64
        ``face_edge[f, k]`` indexes ``unique_edges`` for the side from ``F[f, k]`` to
        ``F[f, (k + 1) % 3]`` (the side opposite corner ``(k + 2) % 3``).
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    he = half_edges(F)
    if len(he) == 0:
        return np.zeros((0, 2), np.int64), np.zeros((0, 3), np.int64)
    keys, base = _edge_keys(he)
    unique_keys, inverse = np.unique(keys, return_inverse=True)
    unique_edges = np.column_stack([unique_keys // base, unique_keys % base])
    return unique_edges, inverse.reshape(-1, 3).astype(np.int64)


def _edges_with_counts(F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`edges` plus the number of face sides on each unique edge.

    Returns ``unique_edges (e, 2)``, ``face_edge (m, 3)`` and ``counts (e,)``.
    """
    unique_edges, face_edge = edges(F)
    counts = np.bincount(face_edge.ravel(), minlength=len(unique_edges))
    return unique_edges, face_edge, counts


def _boundary_half_edges(F: np.ndarray) -> np.ndarray:
    """Indices ``3*f + k`` of the half-edges whose edge has one face side only, ascending: ``(b,)``."""
    _, face_edge, counts = _edges_with_counts(F)
    return np.flatnonzero(counts[face_edge.ravel()] == 1)


def _repeated_half_edges(F: np.ndarray) -> np.ndarray:
    """Directed edges ``(from, to)`` that more than one face side runs along: ``(k, 2)`` int64,
    each once, rows in lexicographic order (none for a consistently oriented manifold)."""
    he = half_edges(F)
    if len(he) == 0:
        return np.zeros((0, 2), np.int64)
    base = np.int64(he.max() + 1)
    keys = he[:, 0] * base + he[:, 1]
    uniq, counts = np.unique(keys, return_counts=True)
    repeated = uniq[counts > 1]
    return np.column_stack([repeated // base, repeated % base])


def edge_face_counts(F: np.ndarray) -> np.ndarray:
    """Number of face sides on each unique edge.

    Parameters
    ----------
    F : (m, 3) int64
        Triangles.

    Returns
    -------
    counts : (e,) int64
        Aligned with ``edges(F)[0]``: 1 on the boundary, 2 inside a manifold, more on
        non-manifold edges.
    """
    return _edges_with_counts(F)[2].astype(np.int64)


def boundary_edges(F: np.ndarray) -> np.ndarray:
    """Edges used by exactly one face, directed as in that face.

    Parameters
    ----------
    F : (m, 3) int64
        Triangles.

    Returns
    -------
    boundary : (b, 2) int64
        Directed ``(from, to)`` vertex pairs, in face order. For a consistently oriented mesh they
        run counter-clockwise around the surface seen from its normal side, i.e. a hole's
        boundary is walked with the surface on the left.
    """
    return half_edges(F)[_boundary_half_edges(F)]


def _list_ranks(succ: np.ndarray) -> np.ndarray:
    """Distance from each node to the tail of its list (``succ == -1`` at tails).

    Wyllie's pointer jumping: ``O(log L)`` vectorized passes for lists of length up to ``L``.
    """
    dist = (succ >= 0).astype(np.int64)
    nxt = succ.copy()
    while np.any(nxt >= 0):
        live = nxt >= 0
        dist[live] += dist[nxt[live]]
        nxt[live] = nxt[nxt[live]]
    return dist


def boundary_loops(F: np.ndarray) -> list[np.ndarray]:
    """Closed loops of boundary edges, each as its vertices in boundary direction.

    Boundary half-edges are chained head to tail; where several loops touch at one vertex
    (a "bowtie"), incoming and outgoing boundary edges at that vertex are paired in index order,
    so touching loops may come out as one loop that passes the vertex twice. The chaining is
    vectorized (connected components, then pointer jumping for the order inside each loop).

    Parameters
    ----------
    F : (m, 3) int64
        Triangles with a consistently oriented boundary (see
        :func:`stressform.geometry.repair.orient_consistently`).

    Returns
    -------
    loops : list of (k,) int64
        One array per loop, ordered by their smallest boundary half-edge; ``loop[i] -> loop[i+1]``
        and ``loop[-1] -> loop[0]`` are boundary edges directed as in their face.

    Raises
    ------
    ValueError
        If the boundary is inconsistently oriented (some vertex has a different number of
        incoming and outgoing boundary edges), so that it does not decompose into loops.
    """
    bnd = boundary_edges(F)
    b = len(bnd)
    if b == 0:
        return []
    # Pair the k-th outgoing with the k-th incoming half-edge at each vertex.
    out_order = np.lexsort((np.arange(b), bnd[:, 0]))
    in_order = np.lexsort((np.arange(b), bnd[:, 1]))
    if not np.array_equal(bnd[out_order, 0], bnd[in_order, 1]):
        size = int(bnd.max()) + 1
        bad = np.count_nonzero(np.bincount(bnd[:, 0], minlength=size)
                               != np.bincount(bnd[:, 1], minlength=size))
        raise ValueError(
            f"boundary is inconsistently oriented at {bad} vertices; "
            "orient the faces consistently before walking boundary loops")
    succ = np.empty(b, dtype=np.int64)
    succ[in_order] = out_order                          # incoming i continues with outgoing i
    graph = sp.coo_matrix((np.ones(b), (np.arange(b), succ)), shape=(b, b))
    n_loops, label = connected_components(graph, directed=True, connection="weak")
    # Break every cycle at its smallest half-edge: its predecessor becomes the tail.
    head = np.full(n_loops, b, dtype=np.int64)
    np.minimum.at(head, label, np.arange(b))
    pred = np.empty(b, dtype=np.int64)
    pred[succ] = np.arange(b)
    broken = succ.copy()
    broken[pred[head]] = -1
    dist = _list_ranks(broken)                          # distance to the tail
    order = np.lexsort((-dist, label))                  # head first in each loop
    sizes = np.bincount(label, minlength=n_loops)
    starts = bnd[order, 0]
    loops = np.split(starts, np.cumsum(sizes)[:-1])
    return [loops[i] for i in np.argsort(head)]


def non_manifold_edges(F: np.ndarray) -> np.ndarray:
    """Edges shared by more than two faces.

    Parameters
    ----------
    F : (m, 3) int64
        Triangles.

    Returns
    -------
    edges : (k, 2) int64
        ``(low, high)`` vertex pairs in lexicographic order.
    """
    unique_edges, _, counts = _edges_with_counts(F)
    return unique_edges[counts > 2]


def _corner_joins(F: np.ndarray, linked_faces: np.ndarray,
                  linked_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of corners at the same vertex joined by a shared edge.

    ``linked_faces (p, 2)`` are pairs of faces joined across a shared edge and ``linked_pos (p, 2)``
    the local index ``k`` of that edge's half-edge in each face. Each link joins the two faces'
    corners at both ends of the edge. Returns ``(c0, c1)``, each ``(2p,)`` int64 corner indices
    ``3*f + k`` (corner ``3*f + k`` sits at vertex ``F[f, k]``); ``c0`` and ``c1`` are at the same
    vertex.
    """
    fa, fb = linked_faces[:, 0], linked_faces[:, 1]
    ka, kb = linked_pos[:, 0], linked_pos[:, 1]
    same_dir = F[fa, ka] == F[fb, kb]                   # both faces traverse the edge the same way
    ca0, ca1 = 3 * fa + ka, 3 * fa + (ka + 1) % 3       # corners of fa at the edge's two ends
    cb0, cb1 = 3 * fb + kb, 3 * fb + (kb + 1) % 3
    return (np.concatenate([ca0, ca1]),
            np.concatenate([np.where(same_dir, cb0, cb1), np.where(same_dir, cb1, cb0)]))


def _corner_fans(n_corners: int, c0: np.ndarray, c1: np.ndarray) -> np.ndarray:
    """Label corners by connected component of the join graph ``c0[i] -- c1[i]``: ``(n_corners,)``.

    With joins from :func:`_corner_joins` each label is one fan of faces around one vertex.
    """
    graph = sp.coo_matrix((np.ones(c0.size), (c0, c1)), shape=(n_corners, n_corners))
    return connected_components(graph, directed=False)[1].astype(np.int64)


def _manifold_links(F: np.ndarray, face_edge: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Faces paired across edges with exactly two sides.

    ``face_edge`` is ``edges(F)[1]`` when the caller has it already. Returns ``faces (p, 2)``,
    ``local (p, 2)`` (index ``k`` of the half-edge in each face) and ``edge (p,)`` (index into
    ``edges(F)[0]``), sorted by edge.
    """
    if face_edge is None:
        face_edge = edges(F)[1]
    eid = face_edge.ravel()
    counts = np.bincount(eid, minlength=int(eid.max()) + 1 if eid.size else 0)
    order = np.argsort(eid, kind="stable")
    sel = order[counts[eid[order]] == 2].reshape(-1, 2)   # the two half-edges of each such edge
    return sel // 3, sel % 3, eid[sel[:, 0]]


def _vertex_fans(F: np.ndarray) -> np.ndarray:
    """Label corners by fan: corners at one vertex joined through edges with exactly two faces
    share a label. ``(3m,)`` int64, corner ``3*f + k`` at vertex ``F[f, k]``."""
    faces, local, _ = _manifold_links(F)
    return _corner_fans(3 * len(F), *_corner_joins(F, faces, local))


def non_manifold_vertices(F: np.ndarray, n: int | None = None) -> np.ndarray:
    """Vertices whose faces do not form a single fan (bowties) or that lie on non-manifold edges.

    Parameters
    ----------
    F : (m, 3) int64
        Triangles.
    n : int, optional
        Number of vertices (default ``F.max() + 1``).

    Returns
    -------
    vertices : (k,) int64
        Sorted vertex indices. A vertex is manifold when its incident faces are connected
        through edges with exactly two faces into one fan (a disc, or a half-disc on the
        boundary).
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    if len(F) == 0:
        return np.zeros(0, dtype=np.int64)
    n = int(F.max() + 1) if n is None else int(n)
    fan = _vertex_fans(F)
    vert = F.ravel()
    # Number of distinct fans per vertex.
    pairs = np.unique(np.column_stack([vert, fan]), axis=0)
    fans_per_vertex = np.bincount(pairs[:, 0], minlength=n)
    bad = fans_per_vertex > 1
    nm = non_manifold_edges(F)
    bad[nm.ravel()] = True
    return np.flatnonzero(bad).astype(np.int64)


# ----------------------------------------------------------------------------------------------
# Adjacency and components
# ----------------------------------------------------------------------------------------------

def face_adjacency(F: np.ndarray) -> np.ndarray:
    """Pairs of faces that share an edge with exactly two faces.

    Parameters
    ----------
    F : (m, 3) int64
        Triangles.

    Returns
    -------
    pairs : (p, 2) int64
        ``(f0, f1)`` with ``f0 < f1``, one row per manifold interior edge, in the order of
        ``edges(F)[0]``. Faces on non-manifold edges are not paired across them.
    """
    faces, _, _ = _manifold_links(np.asarray(F, dtype=np.int64).reshape(-1, 3))
    return np.sort(faces, axis=1)


def connected_components_faces(F: np.ndarray, connectivity: str = "edge") -> np.ndarray:
    """Label faces by connected component.

    Parameters
    ----------
    F : (m, 3) int64
        Triangles.
    connectivity : {"edge", "manifold", "vertex"}
        What joins two faces: any shared edge (default); only an edge shared by exactly two faces
        (the pieces orientation can be propagated over); or any shared vertex.

    Returns
    -------
    labels : (m,) int64
        Component of each face, ``0 .. c-1``, numbered in order of each component's first face.
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    m = len(F)
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    if connectivity == "manifold":
        pairs = face_adjacency(F)
        graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    elif connectivity == "edge":
        _, face_edge = edges(F)
        e = int(face_edge.max()) + 1
        inc = sp.coo_matrix((np.ones(3 * m), (np.repeat(np.arange(m), 3), face_edge.ravel())),
                            shape=(m, e)).tocsr()
        graph = inc @ inc.T
    elif connectivity == "vertex":
        inc = vertex_face_adjacency(F, int(F.max()) + 1)
        graph = inc.T @ inc
    else:
        raise ValueError("connectivity must be 'edge', 'manifold' or 'vertex', "
                         f"not {connectivity!r}")
    _, label = connected_components(graph, directed=False)
    # Renumber by first face (scipy's numbering already is, but do not rely on it).
    _, first = np.unique(label, return_index=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(np.argsort(first))] = np.arange(len(first))
    return rank[label]


def vertex_face_adjacency(F: np.ndarray, n: int) -> sp.csr_matrix:
    """Sparse vertex-by-face incidence.

    Parameters
    ----------
    F : (m, 3) int64
        Triangles.
    n : int
        Number of vertices.

    Returns
    -------
    A : (n, m) scipy.sparse.csr_matrix of float64
        ``A[v, f]`` is the number of corners of face ``f`` at vertex ``v`` (1 for a proper
        triangle). ``A @ face_values`` sums face values onto vertices; ``A.sum(axis=1)`` is the
        vertex valence in faces.
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    m = len(F)
    A = sp.coo_matrix((np.ones(3 * m), (F.ravel(), np.repeat(np.arange(m), 3))), shape=(int(n), m))
    return A.tocsr()


def euler_characteristic(F: np.ndarray) -> int:
    """``V - E + F`` of the surface, counting only vertices used by some face.

    Parameters
    ----------
    F : (m, 3) int64
        Triangles.

    Returns
    -------
    chi : int
        ``2 - 2g - b`` for an orientable surface of genus ``g`` with ``b`` boundary loops, summed
        over connected components.
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    if len(F) == 0:
        return 0
    unique_edges, _ = edges(F)
    return int(np.unique(F).size - len(unique_edges) + len(F))


def cotangent_weights(V: np.ndarray, F: np.ndarray, clamp: bool = True) -> sp.csr_matrix:
    """Symmetric cotangent edge weights ``W[i, j] = (cot a_ij + cot b_ij) / 2`` (Desbrun et al.
    1999, the weights paper 003 eq. 5 uses for its thickness smoothness).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    clamp : bool
        Replace negative weights (edges opposite obtuse angles) by zero, so that row-normalised
        weights are a convex combination (a discrete maximum principle).

    Returns
    -------
    W : (n, n) scipy.sparse.csr_matrix of float64, zero diagonal.
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    n = len(V)
    rows, cols, vals = [], [], []
    for k in range(3):  # the angle at corner k is opposite the side (k+1, k+2)
        a, b, c = F[:, k], F[:, (k + 1) % 3], F[:, (k + 2) % 3]
        u, w = V[b] - V[a], V[c] - V[a]
        cross = np.linalg.norm(np.cross(u, w), axis=1)
        cot = np.einsum("ij,ij->i", u, w) / np.maximum(cross, 1e-300)
        rows += [b, c]
        cols += [c, b]
        vals += [0.5 * cot, 0.5 * cot]
    W = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(n, n)).tocsr()
    W.sum_duplicates()
    if clamp:
        W.data = np.maximum(W.data, 0.0)
        W.eliminate_zeros()
    return W


def face_to_vertex_average(F: np.ndarray, values: np.ndarray, weights: np.ndarray, n: int) -> np.ndarray:
    """Weighted (e.g. by face area) average of per-face values (m,) at the vertices: (n,).

    Vertices no face uses get 0."""
    w = np.repeat(weights, F.shape[1])
    num = np.bincount(F.ravel(), weights=np.repeat(values, F.shape[1]) * w, minlength=n)
    den = np.bincount(F.ravel(), weights=w, minlength=n)
    return num / np.maximum(den, 1e-300)


def triangle_min_angles(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Smallest interior angle (radians) of each triangle ``(a, b, c)``: corners ``(..., d)``
    (2-D or 3-D points, any leading shape), result ``(...)``."""
    def angle(u, v):
        cos = np.einsum("...j,...j->...", u, v) / np.maximum(
            np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1), np.finfo(float).tiny)
        return np.arccos(np.clip(cos, -1.0, 1.0))
    return np.minimum(np.minimum(angle(b - a, c - a), angle(a - b, c - b)), angle(a - c, b - c))


def tet_signed_volumes(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Signed volume (m,) of each tet ``(a, b, c, d)`` of ``tets (m, 4)``: positive when ``d`` lies
    on the side of ``(a, b, c)``'s right-hand normal."""
    x = points[tets]
    return np.einsum("ij,ij->i", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), x[:, 3] - x[:, 0]) / 6.0


#: Local corners of the four faces of a tet, face f opposite corner f, each ordered so that its
#: right-hand normal points out of a positively oriented tet.
TET_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]], dtype=np.int64)


def tet_boundary_faces(tets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Faces used by exactly one tet of ``tets`` (m, >= 4; the first four columns are corners).

    Returns ``faces (k, 3)`` (outward for positively oriented tets), ``owner (k,)`` (its tet) and
    ``local_face (k,)`` (its row of :data:`TET_FACES`), in order of owner then local face. Raises
    InputError when a face is shared by more than two tets (a non-manifold mesh).
    """
    tets = np.asarray(tets, dtype=np.int64)
    corners = tets[:, TET_FACES].reshape(-1, 3)                       # (4m, 3), face f of tet t at 4t+f
    key = np.sort(corners, axis=1)
    order = np.lexsort(key.T[::-1])
    sorted_key = key[order]
    new_group = np.concatenate([[True], np.any(sorted_key[1:] != sorted_key[:-1], axis=1)])
    group_start = np.flatnonzero(new_group)
    group_size = np.diff(np.append(group_start, key.shape[0]))
    if np.any(group_size > 2):
        raise InputError(f"tet mesh is non-manifold: {int(np.sum(group_size > 2))} faces are shared by "
                         "more than two tets; repair the mesh (analysis.repair = true)")
    single = np.sort(order[group_start[group_size == 1]])
    return corners[single], (single // 4).astype(np.int64), (single % 4).astype(np.int64)


def midpoint_subdivision(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split every triangle into four at its edge midpoints.

    Returns ``V2 (n + e, 3)``, ``F2 (4m, 3)`` (same orientation) and ``parent (4m,)``: the face
    of ``F`` each new face lies in (planar split: the surface is unchanged).
    """
    E, face_edge = edges(F)
    n = len(V)
    V2 = np.vstack([V, 0.5 * (V[E[:, 0]] + V[E[:, 1]])])
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    ab, bc, ca = (n + face_edge[:, k] for k in range(3))
    F2 = np.concatenate([np.column_stack([a, ab, ca]), np.column_stack([ab, b, bc]),
                         np.column_stack([ca, bc, c]), np.column_stack([ab, bc, ca])])
    return V2, F2.astype(np.int64), np.tile(np.arange(len(F), dtype=np.int64), 4)
