"""Mesh repair: merge, clean, split non-manifold edges, orient, fill holes.

Each step is a plain function of arrays (``V (n, 3) float64``, ``F (m, 3) int64``) that returns
its result and what it changed; :func:`repair_mesh` runs them in order and counts what it did in
a :class:`RepairReport`. Bad input that the user can fix becomes an
:class:`~stressform.errors.InputError` subclass whose one-line message says how
(:class:`NonManifoldError`, :class:`NonOrientableError`, :class:`OpenSolidError`); the caller
prefixes the file name.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from stressform.errors import InputError
from stressform.geometry.intersect import self_intersections
from stressform.geometry.topology import (
    _bbox_diagonal,
    _corner_fans,
    _corner_joins,
    _edges_with_counts,
    _face_cross,
    _manifold_links,
    _signed_volumes6,
    _used_vertices,
    _vertex_fans,
    _zero_area_mask,
    boundary_loops,
    connected_components_faces,
    edges,
    face_areas,
    non_manifold_edges,
    triangle_min_angles,
)

log = logging.getLogger(__name__)

#: Vertices closer than this fraction of the bounding-box diagonal are merged. Far above the
#: round-off of float64 coordinates that went through a transform (~1e-15 relative), far below
#: any feature a printer or an FE mesh resolves (1e-9 of a 100 mm part is 0.1 nm). It does NOT
#: merge float32 round-off (~6e-8 relative, e.g. binary STL of transformed parts): pass a larger
#: ``tol`` (1e-6) for those.
MERGE_RTOL = 1e-9

#: Two closed components are nested (one is a cavity of the other) when the absolute winding
#: number of the inner one's sample points about the outer one exceeds this; it is 1 inside and 0
#: outside a closed surface, so 0.5 splits the two robustly.
WINDING_INSIDE = 0.5

#: Number of vertices of a closed component used to test whether it lies inside another.
NESTING_SAMPLES = 32

#: A connected piece other than the largest is loose debris, dropped by :func:`drop_loose_pieces`,
#: when its area is below this fraction of the whole mesh's. Debris of exported models (stray
#: triangles left at a headlight, a leftover patch under a floor) is 0.01-0.5 % of the area each,
#: while a part meant to be separate (the second body of a two-body shell, a car's wheel) is
#: several percent or more; 1 % lies between. Such a piece carries no load and no support of its
#: own: it makes the stiffness singular (the supports leave it free) or is printed as a stray body.
LOOSE_PIECE_AREA_FRACTION = 0.01

__all__ = [
    "MERGE_RTOL",
    "NonManifoldError",
    "NonOrientableError",
    "OpenSolidError",
    "RepairReport",
    "merge_duplicate_vertices",
    "remove_degenerate_faces",
    "remove_duplicate_faces",
    "orient_consistently",
    "split_non_manifold_edges",
    "split_non_manifold_vertices",
    "fill_holes",
    "remove_unreferenced_vertices",
    "outlying_vertices",
    "LOOSE_PIECE_AREA_FRACTION",
    "drop_loose_pieces",
    "drop_overlapping_faces",
    "repair_mesh",
]


def _fmt_point(p, units: str | None = None) -> str:
    """A position ``(x, y, z)`` (6 significant digits), followed by ``units`` where the caller
    knows them (the problem's ``geometry.units``: "(12.3, 4.5, 6) mm")."""
    text = "(" + ", ".join(f"{float(x):.6g}" for x in p) + ")"
    return f"{text} {units}" if units else text


class NonManifoldError(InputError):
    """The mesh has edges shared by more than two faces and splitting was not asked for.

    Attributes
    ----------
    count : int
        Number of non-manifold edges.
    where : tuple of float
        Midpoint ``(x, y, z)`` of the first one, in the mesh's coordinates.
    units : str or None
        The unit of those coordinates, named in the message where given.
    """

    def __init__(self, count: int, where, units: str | None = None):
        self.count = int(count)
        self.where = tuple(float(x) for x in where)
        self.units = units
        noun = "edge" if self.count == 1 else "edges"
        super().__init__(f"mesh has {self.count} non-manifold {noun} (first at "
                         f"{_fmt_point(self.where, units)}); set [analysis] repair = true to split them")


class NonOrientableError(InputError, ValueError):
    """A connected piece of the mesh is one-sided (Moebius-like) and cannot be oriented.

    Also a ``ValueError``, so array-level callers of :func:`orient_consistently` can catch it as
    such.

    Attributes
    ----------
    faces : int
        Number of faces in the offending piece.
    where : tuple of float
        Centroid ``(x, y, z)`` of one of its faces (``nan`` when no vertices were given).
    units : str or None
        The unit of those coordinates, named in the message where given.
    """

    def __init__(self, faces: int, where, units: str | None = None):
        self.faces = int(faces)
        self.where = tuple(float(x) for x in where)
        self.units = units
        super().__init__(f"mesh has a non-orientable (Moebius-like) piece of {self.faces} faces "
                         f"near {_fmt_point(self.where, units)}; a shell mid-surface or a solid's "
                         "boundary must be two-sided: remodel that region")


class OpenSolidError(InputError):
    """A solid's surface has holes and filling was not asked for.

    Attributes
    ----------
    holes : int
        Number of boundary loops.
    edges : int
        Number of boundary edges.
    where : tuple of float
        Position ``(x, y, z)`` of a vertex of the first loop.
    units : str or None
        The unit of those coordinates, named in the message where given.
    """

    def __init__(self, holes: int, edges_: int, where, units: str | None = None):
        self.holes = int(holes)
        self.edges = int(edges_)
        self.where = tuple(float(x) for x in where)
        self.units = units
        noun = "hole" if self.holes == 1 else "holes"
        super().__init__(f"solid mesh is not closed: {self.holes} {noun} bounded by {edges_} "
                         f"edges (first at {_fmt_point(self.where, units)}); set [analysis] repair = true "
                         "to fill them, or use kind = \"shell\"")


# ----------------------------------------------------------------------------------------------
# Merging and cleaning
# ----------------------------------------------------------------------------------------------

def merge_duplicate_vertices(V: np.ndarray, F: np.ndarray, tol: float = MERGE_RTOL
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge vertices that lie within ``tol * bbox diagonal`` of each other.

    Exactly equal points are collapsed first (``np.unique``), then near-equal ones are found with
    a KD-tree (``cKDTree.query_pairs``) and merged transitively (connected components of the
    "closer than" graph), so a chain of points each within the tolerance of the next becomes one
    vertex; with the default tolerance such chains do not occur in practice.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles.
    tol : float
        Merge distance as a fraction of the bounding-box diagonal of ``V``; 0 merges only exact
        duplicates. Default :data:`MERGE_RTOL`.

    Returns
    -------
    V2 : (k, 3) float64
        One vertex per cluster, at the position of its lowest-index member, in order of that
        member (so a mesh without duplicates comes back unchanged).
    F2 : (m, 3) int64
        ``F`` renumbered (faces may become degenerate; see :func:`remove_degenerate_faces`).
    old_to_new : (n,) int64
        New index of every input vertex (unreferenced vertices are kept and merged too).
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    n = len(V)
    if n == 0:
        return V.copy(), F.copy(), np.zeros(0, dtype=np.int64)
    # 1. exact duplicates
    _, first, inverse = np.unique(V, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    label = inverse
    # 2. near duplicates among the distinct points
    radius = float(tol) * _bbox_diagonal(V)
    if radius > 0.0 and len(first) > 1:
        pairs = cKDTree(V[first]).query_pairs(radius, output_type="ndarray")
        if len(pairs):
            k = len(first)
            graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(k, k))
            label = connected_components(graph, directed=False)[1][inverse]
    # Representative = lowest input index of each cluster; number clusters in that order.
    n_clusters = int(label.max()) + 1
    rep = np.full(n_clusters, n, dtype=np.int64)
    np.minimum.at(rep, label, np.arange(n))
    order = np.argsort(rep)
    rank = np.empty(n_clusters, dtype=np.int64)
    rank[order] = np.arange(n_clusters)
    old_to_new = rank[label].astype(np.int64)
    return V[rep[order]].copy(), old_to_new[F], old_to_new


def remove_degenerate_faces(V: np.ndarray, F: np.ndarray, area_tol: float | None = None
                            ) -> tuple[np.ndarray, np.ndarray]:
    """Drop faces with a repeated vertex or (near) zero area.

    Removing a zero-area face with three distinct, collinear vertices leaves a zero-width slit
    where its long edge met a neighbour (a T-junction); it is still the right call for finite
    elements, whose stiffness would be singular on it.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles.
    area_tol : float, optional
        Faces with area ``<= area_tol`` (mesh units squared) are dropped. Default: zero area up to
        round-off, i.e. doubled area ``<= ZERO_AREA_RTOL * longest_edge**2``, independent of scale.

    Returns
    -------
    F2 : (k, 3) int64
        The kept faces, in input order.
    kept_mask : (m,) bool
        ``True`` for the faces kept.
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    repeated = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
    cross = _face_cross(V, F)
    if area_tol is None:
        flat = _zero_area_mask(V, F, cross)
    else:
        flat = 0.5 * np.linalg.norm(cross, axis=1) <= float(area_tol)
    kept = ~(repeated | flat)
    return F[kept], kept


def remove_duplicate_faces(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop faces on the same three vertices as an earlier face, in any order or orientation.

    Two faces on one vertex triple with opposite orientations (a zero-thickness double wall) are
    duplicates too; the first one is kept.

    Parameters
    ----------
    F : (m, 3) int64
        Triangles.

    Returns
    -------
    F2 : (k, 3) int64
        The first face of each vertex triple, in input order.
    kept_mask : (m,) bool
        ``True`` for the faces kept.
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    kept = np.ones(len(F), dtype=bool)
    if len(F) > 1:
        S = np.sort(F, axis=1)
        order = np.lexsort((np.arange(len(F)), S[:, 2], S[:, 1], S[:, 0]))  # ties: input order
        repeat = np.all(S[order[1:]] == S[order[:-1]], axis=1)
        kept[order[1:][repeat]] = False
    return F[kept], kept


def outlying_vertices(V: np.ndarray, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Vertices that lie apart from the part: used by no cell that has extent (triangles with area,
    tetrahedra without a repeated vertex) and farther than the part's size outside its bounding box.

    The part is the vertices of the cells with extent; its size is their bounding-box diagonal (the
    tolerance probes get too). Such a vertex is a stray point of the file: it would set the
    bounding box, and with it every relative tolerance (vertex merging, selectors), of the part.

    Returns ``(index (k,), distance (k,) from the part's box, size)``; empty when the mesh has no
    cell with extent (the cleaning's own errors speak then).
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    cells = np.asarray(cells, dtype=np.int64)
    with np.errstate(over="ignore", invalid="ignore"):
        if cells.shape[1] == 3:
            _, good = remove_degenerate_faces(V, cells)
        else:
            s = np.sort(cells, axis=1)
            good = (s[:, 1:] != s[:, :-1]).all(axis=1)
        used = np.zeros(len(V), dtype=bool)
        used[cells[good].ravel()] = True
        if not used.any():
            return np.zeros(0, dtype=np.int64), np.zeros(0), 0.0
        lo, hi = V[used].min(axis=0), V[used].max(axis=0)
        size = float(np.linalg.norm(hi - lo))
        dist = np.linalg.norm(np.maximum(lo - V, 0) + np.maximum(V - hi, 0), axis=1)
    far = np.flatnonzero(~used & ~(dist <= size))
    return far, dist[far], size


def remove_unreferenced_vertices(V: np.ndarray, F: np.ndarray
                                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drop vertices no face uses (free nodes would make a stiffness matrix singular).

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles.

    Returns
    -------
    V2 : (k, 3) float64
        Used vertices, in input order.
    F2 : (m, 3) int64
        ``F`` renumbered.
    old_to_new : (n,) int64
        New index of each input vertex, ``-1`` for dropped ones.
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    used = _used_vertices(F, len(V))
    old_to_new = np.full(len(V), -1, dtype=np.int64)
    old_to_new[used] = np.arange(np.count_nonzero(used))
    return V[used], old_to_new[F], old_to_new


def drop_loose_pieces(V: np.ndarray, F: np.ndarray, kind: str = "shell",
                      fraction: float = LOOSE_PIECE_AREA_FRACTION
                      ) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Drop loose debris: edge-connected pieces, other than the largest, whose area is below
    ``fraction`` of the whole mesh's.

    Large separate pieces stay (a shell of two bodies keeps both). For a solid (``kind="solid"``)
    a small closed piece nested inside another one (an odd number of times) is a cavity, part of
    the solid's boundary, and stays; any other small piece of a solid's surface is floating
    material (a sliver shell beside the part, an island inside a void) that no support holds, so it
    is debris there too.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles (pieces are joined across any shared edge, as the analyses count them).
    kind : {"shell", "solid"}
        Whether small nested closed pieces are cavities to keep.
    fraction : float
        Area fraction below which a piece is debris (:data:`LOOSE_PIECE_AREA_FRACTION`).

    Returns
    -------
    F2 : (k, 3) int64
        The kept faces, in input order (vertices are not renumbered).
    kept_mask : (m,) bool
        ``True`` for the faces kept.
    pieces : int
        Number of pieces dropped.
    area_fraction : float
        Their area over the total.
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    kept = np.ones(len(F), dtype=bool)
    if len(F) == 0:
        return F.copy(), kept, 0, 0.0
    comp = connected_components_faces(F, "edge")
    n_comp = int(comp.max()) + 1
    if n_comp == 1:
        return F.copy(), kept, 0, 0.0
    area = face_areas(V, F)
    total = float(area.sum())
    piece_area = np.bincount(comp, weights=area, minlength=n_comp)
    loose = piece_area < fraction * total
    loose[np.argmax(piece_area)] = False
    if kind == "solid" and np.any(loose):
        _, face_edge, counts = _edges_with_counts(F)
        open_face = np.any(counts[face_edge] != 2, axis=1)
        closed = np.bincount(comp, weights=open_face, minlength=n_comp) == 0
        loose &= ~_cavity_mask(V, F, comp, closed)
    kept = ~loose[comp]
    dropped = float(area[~kept].sum()) / total if total > 0 else 0.0
    return F[kept], kept, int(np.count_nonzero(loose)), dropped


#: Two faces of a non-manifold edge's fan that meet at less than this angle about the edge are a
#: fold: one sheet doubled back onto the other (a window frame strip lying on the roof rail), not a
#: joint. Structural T- and Y-joints of a shell (ribs, flanges, walls) meet at 45-90 degrees or more,
#: and within 30 degrees the two printed walls overlap over more than 1.7 wall thicknesses from the
#: edge (1 / tan 30 deg): the print fuses them into one thick wall the analysis would not see.
FOLD_ANGLE_DEG = 30.0

#: Rounds of :func:`drop_overlapping_faces` (each drops one face of every overlapping pair, then
#: looks again); one round resolves the exported models seen so far (the beetle), the rest is margin.
OVERLAP_ROUNDS = 8


def _fold_pairs(V: np.ndarray, F: np.ndarray, angle_deg: float) -> np.ndarray:
    """(p, 2) faces adjacent in a non-manifold edge's fan (sorted about the edge, cyclic) whose
    angle about the edge is below ``angle_deg``."""
    fans = _edge_fans(V, F)
    if fans is None:
        return np.zeros((0, 2), dtype=np.int64)
    face, angle, start, size = fans["face"], fans["angle"], fans["start"], fans["size"]
    i = np.arange(len(face))
    last = i == start + size - 1
    nxt = np.where(last, start, i + 1)
    gap = np.where(last, angle[start] + 2.0 * np.pi - angle, angle[nxt] - angle)
    close = gap < np.radians(angle_deg)
    return np.column_stack([face[close], face[nxt[close]]])


def drop_overlapping_faces(V: np.ndarray, F: np.ndarray, fold_angle_deg: float = FOLD_ANGLE_DEG,
                           rounds: int = OVERLAP_ROUNDS) -> tuple[np.ndarray, np.ndarray]:
    """Drop one face of every pair of a shell's faces that overlap: faces that intersect
    (``geometry.intersect.self_intersections``) and folds (:data:`FOLD_ANGLE_DEG`) at non-manifold
    edges.

    Low-poly exports carry a second layer of faces over the body: a window frame strip lying on
    the roof rail, a headlight rim folded back over the wing. Such a layer meets the body at a
    non-manifold edge, which :func:`split_non_manifold_edges` would cut open: the shell would then
    have a slit the finite elements see as a crack, while the printed part (a union of prisms,
    ``geometry.extrude``) fuses the layers there. Of each overlapping pair the face with more free
    edges is dropped (a flap on a rim: dropping it shortens the rim instead of opening a hole in a
    sheet), of equals the smaller; repeated until none overlap or ``rounds`` are done. Run it before
    splitting: on split edges the copies touch at coincident vertices, which count as
    intersections.

    Shells only: a solid's self-intersecting surface is resolved by fTetWild's envelope, and a face
    dropped from a closed surface would open it.

    Returns ``(F2, kept_mask (m,) bool)``: the kept faces, in input order (vertices unchanged).
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    kept = np.ones(len(F), dtype=bool)
    area = face_areas(V, F)
    for _ in range(rounds):                             # a round or two; each is vectorized
        idx = np.flatnonzero(kept)
        pairs = np.vstack([self_intersections(V, F[idx]), _fold_pairs(V, F[idx], fold_angle_deg)])
        if not len(pairs):
            break
        _, face_edge, counts = _edges_with_counts(F[idx])
        free = np.zeros(len(F), dtype=np.int64)
        free[idx] = (counts[face_edge] == 1).sum(axis=1)
        a, b = idx[pairs[:, 0]], idx[pairs[:, 1]]
        first = (free[a] > free[b]) | ((free[a] == free[b]) & (area[a] <= area[b]))
        kept[np.where(first, a, b)] = False
    return F[kept], kept


# ----------------------------------------------------------------------------------------------
# Orientation
# ----------------------------------------------------------------------------------------------

#: Largest number of (point, triangle) pairs evaluated at once in winding-number sums (~10 float64
#: temporaries each: about 160 MB).
_WINDING_CHUNK = 2_000_000


def _winding_numbers(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Winding number of each point ``(p, 3)`` about the triangles ``(t, 3, 3)``: ``(p,)``.

    Sum of the solid angles of the triangles seen from the point (Van Oosterom & Strackee 1983,
    ``tan(omega / 2) = a.(b x c) / (|a||b||c| + (a.b)|c| + (b.c)|a| + (c.a)|b|)``) over 4 pi:
    1 inside a closed outward surface, 0 outside. Evaluated in chunks of triangles to bound
    memory.
    """
    total = np.zeros(len(points))
    step = max(1, _WINDING_CHUNK // max(1, len(points)))
    for s in range(0, len(tris), step):
        T = tris[s:s + step]
        a, b, c = (T[None, :, j, :] - points[:, None, :] for j in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        num = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("pfi,pfi->pf", a, b) * lc
               + np.einsum("pfi,pfi->pf", b, c) * la + np.einsum("pfi,pfi->pf", c, a) * lb)
        total += 2.0 * np.arctan2(num, den).sum(axis=1)
    return total / (4.0 * np.pi)


def _cavity_mask(V: np.ndarray, F: np.ndarray, comp: np.ndarray, closed: np.ndarray) -> np.ndarray:
    """For each component, whether it is a closed surface nested inside an odd number of others.

    Such a surface bounds a cavity, whose outward normal (out of the material) points into the
    cavity, i.e. its own signed volume must be negative. A component counts as inside another
    only when all its sample points are (so intersecting, not nested, bodies are not cavities).
    Bounding-box nesting is tested for all pairs at once; the loop runs only over pairs whose
    boxes nest (a handful even in assemblies), with each pair's geometry vectorized.
    """
    n_comp = len(closed)
    ids = np.flatnonzero(closed)
    if ids.size < 2:
        return np.zeros(n_comp, dtype=bool)
    P = V[F]                                            # (m, 3, 3)
    lo = np.full((n_comp, 3), np.inf)
    hi = np.full((n_comp, 3), -np.inf)
    np.minimum.at(lo, comp, P.min(axis=1))
    np.maximum.at(hi, comp, P.max(axis=1))
    lo, hi = lo[ids], hi[ids]
    inside_box = (np.all(lo[:, None] >= lo[None, :], axis=2)
                  & np.all(hi[:, None] <= hi[None, :], axis=2))
    np.fill_diagonal(inside_box, False)
    order = np.argsort(comp, kind="stable")             # faces grouped by component
    bounds = np.r_[0, np.cumsum(np.bincount(comp, minlength=n_comp))]
    depth = np.zeros(n_comp, dtype=np.int64)
    for i, j in np.argwhere(inside_box):
        ci, cj = ids[i], ids[j]
        verts = np.unique(F[order[bounds[ci]:bounds[ci + 1]]])
        pick = np.linspace(0, len(verts) - 1, min(NESTING_SAMPLES, len(verts))).astype(np.int64)
        w = _winding_numbers(V[verts[pick]], P[order[bounds[cj]:bounds[cj + 1]]])
        if np.all(np.abs(w) > WINDING_INSIDE):
            depth[ci] += 1
    return depth % 2 == 1


def orient_consistently(F: np.ndarray, V: np.ndarray | None = None, units: str | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Flip faces so that neighbours traverse their shared edge in opposite directions.

    Orientation is propagated over edges with exactly two faces, per connected component (the
    breadth-first propagation is done as one connected-components pass over the orientation
    double cover: node ``(f, s)`` is face ``f`` flipped ``s`` times; two faces that agree join
    ``(f, s)--(g, s)``, two that disagree ``(f, s)--(g, 1 - s)``; a component is non-orientable
    exactly when ``(f, 0)`` and ``(f, 1)`` end up connected). Then each component's overall sign
    is chosen:

    * closed components (every edge of it has two faces), when ``V`` is given: normals point out
      of the material, i.e. signed volume > 0, except for closed components nested inside an odd
      number of others (cavities), which get signed volume < 0;
    * other components: the sign that flips fewer faces (ties keep the component's first face).

    Parameters
    ----------
    F : (m, 3) int64
        Triangles.
    V : (n, 3) float64, optional
        Vertex positions; needed to orient closed components outward (without them closed
        components are treated like open ones).
    units : str, optional
        The unit of ``V``, named after the position a :class:`NonOrientableError` gives.

    Returns
    -------
    F2 : (m, 3) int64
        Faces, flipped ones as ``(a, c, b)``.
    flipped_mask : (m,) bool
        ``True`` for flipped faces.

    Raises
    ------
    NonOrientableError
        (a ``ValueError`` and an ``InputError``) if a component is one-sided.
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    m = len(F)
    if m == 0:
        return F.copy(), np.zeros(0, dtype=bool)
    _, face_edge, counts = _edges_with_counts(F)
    faces, local, _ = _manifold_links(F, face_edge)
    fa, fb = faces[:, 0], faces[:, 1]
    disagree = F[fa, local[:, 0]] == F[fb, local[:, 1]]  # same direction on the shared edge
    rows = np.concatenate([fa, fa + m])
    cols = np.concatenate([np.where(disagree, fb + m, fb), np.where(disagree, fb, fb + m)])
    graph = sp.coo_matrix((np.ones(rows.size), (rows, cols)), shape=(2 * m, 2 * m))
    cover = connected_components(graph, directed=False)[1]
    graph = sp.coo_matrix((np.ones(len(fa)), (fa, fb)), shape=(m, m))
    n_comp, comp = connected_components(graph, directed=False)
    one_sided = cover[:m] == cover[m:]
    if np.any(one_sided):
        f = int(np.flatnonzero(one_sided)[0])
        size = int(np.count_nonzero(comp == comp[f]))
        where = V[F[f]].mean(axis=0) if V is not None else (np.nan,) * 3
        raise NonOrientableError(size, where, units)
    root = np.full(n_comp, m, dtype=np.int64)
    np.minimum.at(root, comp, np.arange(m))
    flipped = cover[:m] != cover[root[comp]]            # (f, 0) not on the root's sheet
    # Overall sign per component.
    size = np.bincount(comp, minlength=n_comp)
    n_flipped = np.bincount(comp, weights=flipped, minlength=n_comp)
    invert = n_flipped > size - n_flipped
    if V is not None:
        V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
        open_face = np.any(counts[face_edge] != 2, axis=1)
        closed = np.bincount(comp, weights=open_face, minlength=n_comp) == 0
        if np.any(closed):
            F_now = np.where(flipped[:, None], F[:, [0, 2, 1]], F)
            o = 0.5 * (V.min(axis=0) + V.max(axis=0))
            vol6 = _signed_volumes6(V, F_now, o)
            volume = np.bincount(comp, weights=vol6, minlength=n_comp)
            cavity = _cavity_mask(V, F, comp, closed)
            want_positive = ~cavity
            invert[closed] = (volume[closed] > 0) != want_positive[closed]
    flipped ^= invert[comp]
    F2 = F.copy()
    F2[flipped] = F[flipped][:, [0, 2, 1]]
    return F2, flipped


# ----------------------------------------------------------------------------------------------
# Non-manifold splitting
# ----------------------------------------------------------------------------------------------

def _edge_fans(V: np.ndarray, F: np.ndarray):
    """The faces around each non-manifold edge, sorted by angle about the edge.

    Returns ``None`` when there are none, else a dict of flat arrays over the half-edges on
    non-manifold edges, sorted by (edge, angle): ``face``, ``local`` (index of the half-edge in its
    face), ``angle`` (of the face's third vertex about the axis ``lo -> hi``, in ``(-pi, pi]``,
    0 for the edge's first half-edge), ``forward`` (the face runs ``lo -> hi``), ``start`` and
    ``size`` (of the edge's group, per entry), plus ``n_edges``.
    """
    unique_edges, face_edge, counts = _edges_with_counts(F)
    eid = face_edge.ravel()
    h = np.flatnonzero(counts[eid] > 2)                 # half-edges on non-manifold edges
    if h.size == 0:
        return None
    h = h[np.argsort(eid[h], kind="stable")]
    e = eid[h]
    f, k = h // 3, h % 3
    lo, hi = unique_edges[e, 0], unique_edges[e, 1]
    u = V[hi] - V[lo]
    u /= np.linalg.norm(u, axis=1)[:, None]
    w = V[F[f, (k + 2) % 3]] - V[lo]
    w -= np.einsum("ij,ij->i", w, u)[:, None] * u
    group_start = np.flatnonzero(np.r_[True, e[1:] != e[:-1]])
    group_size = np.diff(np.r_[group_start, len(e)])
    start = np.repeat(group_start, group_size)
    r = w[start] / np.linalg.norm(w[start], axis=1)[:, None]   # reference: first face's direction
    s = np.cross(u, r)
    angle = np.arctan2(np.einsum("ij,ij->i", w, s), np.einsum("ij,ij->i", w, r))
    order = np.lexsort((angle, e))
    f, k, lo, angle = f[order], k[order], lo[order], angle[order]
    return {"face": f, "local": k, "angle": angle, "forward": F[f, k] == lo, "start": start,
            "size": np.repeat(group_size, group_size), "n_edges": len(group_start)}


def _wedge_pairs(fans: dict) -> np.ndarray:
    """Pair faces that bound one solid wedge with outward normals: ``(p, 2)`` entry positions.

    A face running ``lo -> hi`` has its normal pointing towards increasing angle, so angular
    neighbours ``i, i+1`` bound a wedge with both normals pointing out of it exactly when ``i``
    runs ``hi -> lo`` and ``i+1`` runs ``lo -> hi``. Each face is in at most one such pair.
    """
    fwd, start, size = fans["forward"], fans["start"], fans["size"]
    pos = np.arange(len(fwd))
    nxt = start + (pos - start + 1) % size
    pair = ~fwd & fwd[nxt]
    return np.column_stack([pos[pair], nxt[pair]])


def _flat_pairs(fans: dict) -> np.ndarray:
    """Pair faces that continue each other most smoothly: ``(p, 2)`` entry positions.

    Score of a pair: minus its bend ``pi - |angle difference|`` (0 for a flat continuation),
    with consistently oriented pairs (opposite directions on the edge) always ranked above
    inconsistent ones. Matching is greedy by mutual best partner, all edges at once on a padded
    ``(edges, k, k)`` score array; at most ``k / 2`` rounds.
    """
    start, size = fans["start"], fans["size"]
    first = np.flatnonzero(np.r_[True, start[1:] != start[:-1]])   # first entry of each edge
    group = np.repeat(np.arange(len(first)), np.diff(np.r_[first, len(start)]))
    slot = np.arange(len(start)) - start
    G, K = int(group.max()) + 1, int(size.max())
    theta = np.full((G, K), np.nan)
    fwd = np.zeros((G, K), dtype=bool)
    theta[group, slot] = fans["angle"]
    fwd[group, slot] = fans["forward"]
    d = theta[:, :, None] - theta[:, None, :]
    bend = np.pi - np.abs((d + np.pi) % (2 * np.pi) - np.pi)
    score = -bend - 4.0 * np.pi * (fwd[:, :, None] == fwd[:, None, :])
    score[np.isnan(score)] = -np.inf
    score[:, np.arange(K), np.arange(K)] = -np.inf
    pairs = []
    gi = np.arange(G)[:, None]
    for _ in range(K // 2 + 1):
        best = np.argmax(score, axis=2)                  # (G, K)
        has = np.isfinite(np.max(score, axis=2))
        mutual = has & (best[gi, best] == np.arange(K)[None, :]) & (np.arange(K)[None, :] < best)
        g, i = np.nonzero(mutual)
        if g.size == 0:
            break
        j = best[g, i]
        pairs.append(np.column_stack([first[g] + i, first[g] + j]))
        for x in (i, j):
            score[g, x, :] = -np.inf
            score[g, :, x] = -np.inf
    return np.vstack(pairs) if pairs else np.zeros((0, 2), dtype=np.int64)


def _split_by_fans(F: np.ndarray, n: int, fan: np.ndarray, split_vertex: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Give every fan of corners at a vertex in ``split_vertex`` its own vertex.

    ``fan (3m,)`` labels corners; at each vertex the fan holding its first corner keeps the
    vertex's index and further fans get new indices ``n, n+1, ...`` (so ``V2[:n] == V``).
    Returns ``F2 (m, 3)`` and ``new_to_old (n2,)``.
    """
    vert = F.ravel()
    n_fans = int(fan.max()) + 1
    fan_vertex = np.empty(n_fans, dtype=np.int64)
    fan_vertex[fan] = vert
    first_corner = np.full(n_fans, vert.size, dtype=np.int64)
    np.minimum.at(first_corner, fan, np.arange(vert.size))
    primary_corner = np.full(n, vert.size, dtype=np.int64)
    np.minimum.at(primary_corner, vert, np.arange(vert.size))
    is_primary = primary_corner[fan_vertex] == first_corner
    extra = ~is_primary & split_vertex[fan_vertex]
    extra_ids = np.flatnonzero(extra)
    extra_ids = extra_ids[np.argsort(first_corner[extra_ids], kind="stable")]
    new_index = fan_vertex.copy()
    new_index[extra_ids] = n + np.arange(extra_ids.size)
    new_to_old = np.concatenate([np.arange(n), fan_vertex[extra_ids]]).astype(np.int64)
    return new_index[fan].reshape(-1, 3), new_to_old


def _split_non_manifold_edges(V: np.ndarray, F: np.ndarray, pairing: str = "wedge"
                               ) -> tuple[np.ndarray, np.ndarray, int]:
    """Core of :func:`split_non_manifold_edges`: returns ``F2``, ``new_to_old`` and the number of
    non-manifold edges found."""
    if pairing not in ("wedge", "flat"):
        raise ValueError(f"pairing must be 'wedge' or 'flat', not {pairing!r}")
    n = len(V)
    m = len(F)
    fans = _edge_fans(V, F)
    if fans is None:
        return F.copy(), np.arange(n, dtype=np.int64), 0
    n_nm = fans["n_edges"]
    chosen = _wedge_pairs(fans) if pairing == "wedge" else _flat_pairs(fans)
    pairs = fans["face"][chosen].reshape(-1, 2)
    pair_local = fans["local"][chosen].reshape(-1, 2)
    faces, local, _ = _manifold_links(F)
    m0, m1 = _corner_joins(F, faces, local)             # joins across manifold edges
    p0, p1 = _corner_joins(F, pairs, pair_local)        # joins across paired non-manifold edges
    vert = F.ravel()
    split = np.zeros(n, dtype=bool)
    split[non_manifold_edges(F).ravel()] = True
    # Pass 0 joins corners through every kept link. In rare configurations a fan closes around a
    # vertex past the non-manifold edge, so the copies meet again; then pass 1 at the offending
    # vertices joins only through the chosen pairs, and pass 2 (never seen, but guaranteed)
    # gives each corner there its own vertex. Three bounded passes, not a loop over the mesh.
    strict = np.zeros(n, dtype=bool)
    for mode in range(3):
        keep_m = ~strict[vert[m0]] if mode >= 1 else np.ones(m0.size, dtype=bool)
        keep_p = ~strict[vert[p0]] if mode >= 2 else np.ones(p0.size, dtype=bool)
        c0 = np.concatenate([m0[keep_m], p0[keep_p]])
        c1 = np.concatenate([m1[keep_m], p1[keep_p]])
        F2, new_to_old = _split_by_fans(F, n, _corner_fans(3 * m, c0, c1), split)
        remaining = non_manifold_edges(F2)
        if len(remaining) == 0:
            return F2, new_to_old, n_nm
        strict[new_to_old[remaining.ravel()]] = True
    raise AssertionError("non-manifold edges remain after splitting every corner")  # unreachable


def split_non_manifold_edges(V: np.ndarray, F: np.ndarray, pairing: str = "wedge"
                             ) -> tuple[np.ndarray, np.ndarray]:
    """Duplicate vertices so that no edge has more than two faces.

    Rule: around each non-manifold edge the faces are sorted by angle about the edge and paired;
    each pair stays joined across the edge, unpaired faces get the edge to themselves.

    * ``pairing="wedge"`` (solids): angular neighbours are paired when both their normals point
      away from the wedge between them, i.e. the pair bounds one piece of material with outward
      normals. Two solids that share an edge come apart into two closed solids.
    * ``pairing="flat"`` (shells): the faces that continue each other most smoothly are paired,
      consistently oriented pairs (opposite directions on the edge) first. A rib standing on a
      plate keeps the plate whole and frees the rib.

    Then, at the endpoints of non-manifold edges only, the corners of the faces are grouped into
    fans connected through manifold edges and through the chosen pairs, and each fan gets its own
    vertex. Vertices elsewhere are left alone (pinched vertices away from non-manifold edges are
    kept; see :func:`split_non_manifold_vertices`).

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles, best oriented consistently per sheet and outward for solids (true of most
        files), since both rules read the faces' directions on the edge.
    pairing : {"wedge", "flat"}
        The pairing rule above.

    Returns
    -------
    V2 : (n2, 3) float64
        ``V`` followed by the copies (``V2[:n] == V``).
    F2 : (m, 3) int64
        Same faces in the same order, with copies substituted.

    Notes
    -----
    For a shell, the freed sheet of a T-joint is mechanically disconnected along that edge: the
    result is manifold but no longer carries load across it.
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    F2, new_to_old, _ = _split_non_manifold_edges(V, F, pairing)
    return V[new_to_old], F2


def split_non_manifold_vertices(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Give each fan of faces at a pinched ("bowtie") vertex its own copy of the vertex.

    Fans are groups of a vertex's faces connected through edges with exactly two faces, so run
    this after :func:`split_non_manifold_edges` (on a non-manifold edge every sheet would be cut
    loose). A solid whose surface touches itself at a point (the cow model has one such vertex)
    becomes a surface with Euler characteristic ``2 - 2g``.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles.

    Returns
    -------
    V2 : (n2, 3) float64
        ``V`` followed by the copies (``V2[:n] == V``).
    F2 : (m, 3) int64
        Same faces in the same order, with copies substituted.
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    if len(F) == 0:
        return V.copy(), F.copy()
    F2, new_to_old = _split_by_fans(F, len(V), _vertex_fans(F), np.ones(len(V), dtype=bool))
    return V[new_to_old], F2


# ----------------------------------------------------------------------------------------------
# Hole filling
# ----------------------------------------------------------------------------------------------

def _cross2(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """z of the 2-D cross product of one vector ``u (2,)`` with many ``v (k, 2)``."""
    return u[0] * v[:, 1] - u[1] * v[:, 0]


def _ear_clip(P: np.ndarray, ring: np.ndarray, taken: set) -> np.ndarray:
    """Triangulate the closed polygon ``ring`` (global vertex indices, positions ``P (k, 3)``).

    Ear clipping in the best-fit plane: the plane normal is Newell's, so the polygon is
    counter-clockwise in the projection and the triangles keep its orientation. Each step clips,
    among the convex ears whose closing edge is not already an edge in ``taken`` (a set of
    ``(low, high)`` pairs, updated in place) and not a repeated vertex, the one with the largest
    smallest angle that contains no other polygon vertex. If no ear qualifies (a projection that
    overlaps itself) the best remaining candidate is clipped anyway, so the loop always ends.
    ``O(k)`` steps of ``O(k)`` vectorized work: hole filling is not a hot path. Returns
    ``(k - 2, 3)`` global vertex indices.
    """
    k = len(P)
    c = P.mean(axis=0)
    normal = np.cross(P - c, np.roll(P, -1, axis=0) - c).sum(axis=0)
    length = np.linalg.norm(normal)
    if length == 0.0:                                   # collinear ring: any fan is as good
        local = np.column_stack([np.zeros(k - 2, np.int64), np.arange(1, k - 1), np.arange(2, k)])
        return ring[local]
    normal /= length
    e1 = P[np.argmax(np.linalg.norm(P - c, axis=1))] - c
    e1 -= (e1 @ normal) * normal
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    q = np.column_stack([(P - c) @ e1, (P - c) @ e2])
    idx = np.arange(k)
    tris = []
    while len(idx) > 3:
        prev, nxt = np.roll(idx, 1), np.roll(idx, -1)
        a, b, cc = q[prev], q[idx], q[nxt]
        turn = (b - a)[:, 0] * (cc - b)[:, 1] - (b - a)[:, 1] * (cc - b)[:, 0]
        quality = triangle_min_angles(a, b, cc)
        order = np.lexsort((-quality, ~(turn > 0)))      # convex first, then best shaped
        chosen = None
        for i in order:
            gp, gn = int(ring[prev[i]]), int(ring[nxt[i]])
            if gp == gn or (min(gp, gn), max(gp, gn)) in taken:
                continue
            if turn[i] <= 0:
                chosen = i if chosen is None else chosen
                break
            others = np.delete(q[idx], [(i - 1) % len(idx), i, (i + 1) % len(idx)], axis=0)
            inside = ((_cross2(b[i] - a[i], others - a[i]) >= 0)
                      & (_cross2(cc[i] - b[i], others - b[i]) >= 0)
                      & (_cross2(a[i] - cc[i], others - cc[i]) >= 0))
            if not np.any(inside):
                chosen = i
                break
            chosen = i if chosen is None else chosen
        if chosen is None:
            chosen = int(order[0])
        i = chosen
        tri = (ring[prev[i]], ring[idx[i]], ring[nxt[i]])
        tris.append(tri)
        taken.add((min(tri[0], tri[2]), max(tri[0], tri[2])))
        idx = np.delete(idx, i)
    tris.append(tuple(ring[idx]))
    return np.array(tris, dtype=np.int64)


def fill_holes(V: np.ndarray, F: np.ndarray, max_loop: int | None = None) -> np.ndarray:
    """Close boundary loops with triangles on their own vertices (ear clipping).

    No vertices are added, so large or strongly curved holes get long thin triangles: this is
    meant to close the small gaps of a scanned or badly exported solid before tetrahedralization,
    not to reconstruct missing surface. Closing edges that already exist elsewhere in the mesh
    are avoided where the hole allows, so the result stays manifold.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles with a consistently oriented boundary (:func:`orient_consistently`).
    max_loop : int, optional
        Fill only loops with at most this many vertices (default: all).

    Returns
    -------
    F2 : (m + t, 3) int64
        ``F`` followed by the new triangles, oriented to match their neighbours (each former
        boundary edge is traversed once in each direction afterwards).
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    loops = [lp for lp in boundary_loops(F) if max_loop is None or len(lp) <= max_loop]
    return _fill_loops(V, F, loops)


def _fill_loops(V: np.ndarray, F: np.ndarray, loops: list[np.ndarray]) -> np.ndarray:
    """:func:`fill_holes` for loops already found: ``F`` followed by the patches."""
    if not loops:
        return F.copy()
    on_loop = np.zeros(max(len(V), int(F.max()) + 1), dtype=bool)
    on_loop[np.concatenate(loops)] = True
    unique_edges = edges(F)[0]
    # Only edges between loop vertices can collide with a closing edge.
    taken = set(map(tuple, unique_edges[on_loop[unique_edges].all(axis=1)].tolist()))
    new = []
    for loop in loops:                                  # a few loops; each is vectorized inside
        ring = loop[::-1]                               # the patch runs against the boundary
        new.append(_ear_clip(V[ring], ring, taken))
    return np.vstack([F] + new)


# ----------------------------------------------------------------------------------------------
# Pipeline
# ----------------------------------------------------------------------------------------------

@dataclass
class RepairReport:
    """What :func:`repair_mesh` changed.

    Attributes
    ----------
    merged_vertices : int
        Input vertices merged into another one.
    degenerate_faces, duplicate_faces : int
        Faces dropped as zero-area / repeated-vertex, and as repeats of an earlier face.
    split_edges : int
        Non-manifold edges split.
    flipped_faces : int
        Kept input faces whose orientation was reversed.
    filled_holes : int
        Boundary loops closed (solids only).
    loose_pieces : int
        Loose pieces dropped (:func:`drop_loose_pieces`).
    loose_area_fraction : float
        Their area over the mesh's.
    overlapping_faces : int
        Faces of folds and doubled layers dropped (:func:`drop_overlapping_faces`, shells only).
    overlap_area_fraction : float
        Their area over the mesh's.
    unreferenced_vertices : int
        Vertices dropped because no face used them (after merging).
    old_to_new : (n_in,) int64
        Output index of each input vertex (``-1`` when dropped; split vertices map to their first
        copy).
    face_origin : (m_out,) int64
        Input face of each output face, ``-1`` for faces added by hole filling.
    """

    merged_vertices: int = 0
    degenerate_faces: int = 0
    duplicate_faces: int = 0
    split_edges: int = 0
    flipped_faces: int = 0
    filled_holes: int = 0
    loose_pieces: int = 0
    loose_area_fraction: float = 0.0
    overlapping_faces: int = 0
    overlap_area_fraction: float = 0.0
    unreferenced_vertices: int = 0
    old_to_new: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), repr=False)
    face_origin: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), repr=False)

    def summary(self) -> str:
        """One line, e.g. ``"repair: merged 12 vertices, flipped 40 faces"``."""
        pct_overlap, pct_loose = 100.0 * self.overlap_area_fraction, 100.0 * self.loose_area_fraction
        parts = [(self.merged_vertices, "merged {} vertices"),
                 (self.degenerate_faces, "dropped {} degenerate faces"),
                 (self.duplicate_faces, "dropped {} duplicate faces"),
                 (self.overlapping_faces, f"dropped {{}} overlapping faces ({pct_overlap:.2g}% of the area)"),
                 (self.split_edges, "split {} non-manifold edges"),
                 (self.loose_pieces, f"dropped {{}} loose pieces ({pct_loose:.2g}% of the area)"),
                 (self.flipped_faces, "flipped {} faces"),
                 (self.filled_holes, "filled {} holes"),
                 (self.unreferenced_vertices, "dropped {} unused vertices")]
        done = [text.format(count) for count, text in parts if count]
        return "repair: " + (", ".join(done) if done else "nothing to repair")


def repair_mesh(V: np.ndarray, F: np.ndarray, kind: str, split_non_manifold: bool = False,
                fill: bool = False, merge_tol: float = MERGE_RTOL, units: str | None = None,
                drop_loose: bool = False, drop_overlaps: bool = False
                ) -> tuple[np.ndarray, np.ndarray, RepairReport]:
    """Clean a surface mesh for analysis, in this order: merge duplicate vertices, drop degenerate
    faces, drop duplicate faces, drop loose pieces as a split would leave them (if asked), drop a
    shell's overlapping faces (if asked), split non-manifold edges (if asked), drop the pieces
    left loose (if asked), orient consistently (closed pieces outward),
    fill holes (solids, if asked; then orient again), drop unused vertices.

    Merging, cleaning and orienting always run: they only undo artefacts of file formats (STL
    soups, mixed windings). Splitting, dropping overlaps and loose pieces, and filling change the
    shape's topology and run only when asked (``[analysis] repair = true``).

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles.
    kind : {"shell", "solid"}
        A shell's boundary loops are its free edges and are never filled; a solid must come out
        closed.
    split_non_manifold : bool
        Split edges with more than two faces (:func:`split_non_manifold_edges`, with the
        ``"wedge"`` pairing for solids and ``"flat"`` for shells); otherwise they are an error.
    fill : bool
        Fill the holes of a solid (:func:`fill_holes`); otherwise a solid with holes is an error.
        Ignored for shells.
    merge_tol : float
        Vertex merge distance relative to the bounding-box diagonal (:data:`MERGE_RTOL`).
    units : str, optional
        The unit of ``V`` (the problem's ``geometry.units``), named after the positions the error
        messages give.
    drop_loose : bool
        Drop loose debris pieces (:func:`drop_loose_pieces`: below
        :data:`LOOSE_PIECE_AREA_FRACTION` of the area, never the largest, never a solid's cavity),
        before holes are filled so that no debris is closed into a floating body. Pieces that hang
        on the rest by non-manifold edges only are found as the split would cut them off, and
        dropped before the overlapping faces; the pieces left loose after the split go too.
    drop_overlaps : bool
        For shells, drop one face of each overlapping pair (:func:`drop_overlapping_faces`:
        intersecting faces, folds at non-manifold edges), so that a doubled layer is not split
        into a slit. Ignored for solids.

    Returns
    -------
    V2 : (n2, 3) float64
        Repaired vertices.
    F2 : (m2, 3) int64
        Repaired, consistently oriented triangles.
    report : RepairReport
        Counts and index maps.

    Raises
    ------
    NonManifoldError
        Non-manifold edges remain and ``split_non_manifold`` is false.
    NonOrientableError
        A piece is one-sided.
    OpenSolidError
        ``kind == "solid"``, the surface has holes and ``fill`` is false.
    InputError
        No faces remain after cleaning.
    """
    if kind not in ("shell", "solid"):
        raise ValueError(f"kind must be 'shell' or 'solid', not {kind!r}")
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    report = RepairReport()
    n_in = len(V)

    V1, F1, old_to_new = merge_duplicate_vertices(V, F, merge_tol)
    report.merged_vertices = n_in - len(V1)
    F1, kept = remove_degenerate_faces(V1, F1)
    origin = np.flatnonzero(kept)
    report.degenerate_faces = int(np.count_nonzero(~kept))
    F1, kept = remove_duplicate_faces(F1)
    origin = origin[kept]
    report.duplicate_faces = int(np.count_nonzero(~kept))
    if len(F1) == 0:
        raise InputError("mesh has no faces left after removing degenerate and duplicate ones; "
                         "check the file's scale and content")

    used_before = _used_vertices(F1, len(V1))
    area_in = float(face_areas(V1, F1).sum())
    pairing = "wedge" if kind == "solid" else "flat"
    if drop_loose and split_non_manifold and len(non_manifold_edges(F1)):
        # debris hanging on non-manifold edges, found as the split would cut it off (the split keeps
        # the faces and their order), before dropping overlaps changes which edges are split
        Fs, new_to_old, _ = _split_non_manifold_edges(V1, F1, pairing=pairing)
        _, kept, report.loose_pieces, share = drop_loose_pieces(V1[new_to_old], Fs, kind)
        F1, origin, report.loose_area_fraction = F1[kept], origin[kept], share
    if drop_overlaps and kind == "shell":               # before the split: it would cut folds open
        area = face_areas(V1, F1)
        F1, kept = drop_overlapping_faces(V1, F1)
        origin = origin[kept]
        report.overlapping_faces = int(np.count_nonzero(~kept))
        report.overlap_area_fraction = float(area[~kept].sum()) / area_in

    nm = non_manifold_edges(F1)
    if len(nm):
        if not split_non_manifold:
            raise NonManifoldError(len(nm), V1[nm[0]].mean(axis=0), units)
        F1, new_to_old, report.split_edges = _split_non_manifold_edges(V1, F1, pairing=pairing)
        used_before = np.r_[used_before, np.ones(len(new_to_old) - len(V1), dtype=bool)]
        V1 = V1[new_to_old]                             # copies appended: old indices still valid
    if drop_loose:
        area_now = float(face_areas(V1, F1).sum())
        F1, kept, n, share = drop_loose_pieces(V1, F1, kind)
        origin = origin[kept]
        report.loose_pieces += n
        report.loose_area_fraction += share * area_now / area_in     # of the input's area
    F1, flipped = orient_consistently(F1, V1, units)
    if kind == "solid":
        loops = boundary_loops(F1)
        if loops:
            if not fill:
                raise OpenSolidError(len(loops), sum(len(lp) for lp in loops), V1[loops[0][0]], units)
            m_before = len(F1)
            F1 = _fill_loops(V1, F1, loops)
            report.filled_holes = len(loops)
            origin = np.concatenate([origin, np.full(len(F1) - m_before, -1, dtype=np.int64)])
            nm = non_manifold_edges(F1)
            if len(nm):
                raise InputError(f"could not fill the {len(loops)} holes of the solid cleanly "
                                 f"({len(nm)} non-manifold edges result, first at "
                                 f"{_fmt_point(V1[nm[0]].mean(axis=0), units)}); close the holes in a "
                                 "mesh editor")
            F1, flipped2 = orient_consistently(F1, V1, units)
            flipped = np.concatenate([flipped, np.zeros(len(F1) - m_before, bool)]) ^ flipped2
    report.flipped_faces = int(np.count_nonzero(flipped[origin >= 0]))

    V2, F2, compact = remove_unreferenced_vertices(V1, F1)
    report.unreferenced_vertices = int(np.count_nonzero(~used_before & (compact < 0)))
    report.old_to_new = np.where(old_to_new >= 0, compact[old_to_new], -1)
    report.face_origin = origin
    log.info("%s", report.summary())
    return V2, F2, report
