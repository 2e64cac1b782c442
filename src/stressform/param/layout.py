"""Field-aligned quad-dominant cell layout of a surface (paper 001 §6.4).

:func:`quad_layout` chains the seamless parametrization (:mod:`stressform.param.seamless`) and the
extraction of its integer iso-lines (:mod:`stressform.param.extract`) and returns a
:class:`Layout`: polygonal cells (mostly quads, triangles / pentagons / ... at singularities of
the map's boundary and along the surface boundary) whose edges follow the cross field at spacing
``H`` and meet without T-junctions.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from stressform.fields.cross import face_frames, interior_edge_faces
from stressform.geometry.topology import edges, face_areas, midpoint_subdivision
from stressform.param.extract import IsoCells, integer_isoline_cells
from stressform.param.seamless import SeamlessMap, seamless_parametrization

logger = logging.getLogger(__name__)

__all__ = ["SLIVER_EDGE_OVER_H", "WELD_RTOL", "Layout", "layout_from_cells", "quad_layout", "weld_layout"]

#: Distance (relative to the bounding-box diagonal) within which a layout edge counts as lying
#: on the surface boundary in :meth:`Layout.stats`: points of the extraction on boundary edges are
#: exact up to ~1e-16 of the diagonal, anything off the boundary is at least a sliver away.
ON_BOUNDARY_RTOL = 1e-9

#: Layout vertices closer than this (relative to the bounding-box diagonal of the layout) are one
#: vertex (:func:`weld_layout`). The extraction makes one point per mesh vertex and per edge
#: breakpoint, so corners come out twice only where the mesh has coincident vertices of its own:
#: the copies :func:`stressform.geometry.repair.split_non_manifold_edges` makes along T-joints and
#: pieces of the file that touch. Those copies are bit-identical (beetle: 217 pairs at distance
#: 0, the nearest distinct corners 2.8e-7 of the diagonal apart); this is the repair's own merge
#: distance (``MERGE_RTOL``), far above transformed round-off (~1e-15).
WELD_RTOL = 1e-9

#: Two corners of one cell closer than this fraction of the cell size are merged
#: (:func:`weld_layout`): iso-lines that pass a grid point or a boundary corner at a hair's
#: breadth leave edges down to 1e-5 H and sliver triangles whose beams are (H / l)^3 stiffer in
#: bending than the rest. On the beetle example (H = 3.7 mm) edges of 2e-5 ... 0.015 H made
#: the cell stiffness numerically singular (smallest eigenvalue of the diagonally scaled matrix
#: 1.5e-13, solver residual 5e-4; 1.6e-8 once merged at 0.01 H). Cells much smaller than H cannot
#: carry what passes through them either: at 0.01 H, 13 sub-cells of the beetle (sides 0.05-0.7 mm)
#: stayed above sigma_0 at full height (up to 4.6 sigma_0). At 0.1 H one quad kept a 0.371 mm
#: (0.1003 H) side whose block could not carry its force even filled (1.026 sigma_0, and the repair
#: then stops short on four more); at 0.15 H (0.56 mm, about a printed line) every block ends
#: within sigma_0. Merges that would pinch a cell are not made.
SLIVER_EDGE_OVER_H = 0.15


@dataclass
class Layout:
    """A polygonal cell layout on a triangle mesh.

    Attributes
    ----------
    vertices : (nv, 3) float64
        Layout vertices (cell corners), mesh units; no two closer than :data:`WELD_RTOL` of
        their bounding-box diagonal (:func:`weld_layout`).
    cell_offsets : (nc + 1,) int64
    cell_vertices : (cell_offsets[-1],) int64
        Corner lists, CSR: cell ``c`` has corners ``cell_vertices[cell_offsets[c]:cell_offsets[c+1]]``
        in counter-clockwise order about the surface normal.
    cell_area : (nc,) float64
        3D area of each cell (sum of its sub-polygons), mesh units^2.
    edges : (ne, 2) int64
        Unique layout edges (pairs of consecutive corners), as vertex ids.
    edge_boundary : (ne,) bool
        Edges running along the surface boundary.
    edge_length : (ne,) float64
        Length of the polyline of each edge on the surface, mesh units.
    piece_edge, piece_face : (np,) int64
        The straight pieces of the edges' polylines, one per mesh face they cross, and that face.
    piece_points : (np, 2, 3) float64
        End points of each piece.
    subpoly_face, subpoly_cell : (q,) int64, subpoly_area : (q,) float64
        Map back to the mesh: face ``f`` is covered by the sub-polygons with ``subpoly_face == f``,
        each in cell ``subpoly_cell`` with 3D area ``subpoly_area``.
    singular_vertices : (s,) int64
        Mesh vertices that are singularities of the field.
    singular_index : (s,) int64
        Their index in quarter turns (+1: valence 3, -1: valence 5).
    singular_layout_vertices : (s,) int64
        Their layout vertex id (``-1`` where a singularity did not become a corner).
    folds : int
        Mesh faces of positive area whose parametric area is not positive.
    cell_holes : int
        Cells with more than one boundary loop (only the longest is in ``cell_vertices``).
    info : dict
        Counters and timings of the construction.
    """

    vertices: np.ndarray
    cell_offsets: np.ndarray
    cell_vertices: np.ndarray
    cell_area: np.ndarray
    edges: np.ndarray
    edge_boundary: np.ndarray
    edge_length: np.ndarray
    piece_edge: np.ndarray
    piece_face: np.ndarray
    piece_points: np.ndarray
    subpoly_face: np.ndarray
    subpoly_cell: np.ndarray
    subpoly_area: np.ndarray
    singular_vertices: np.ndarray
    singular_index: np.ndarray
    singular_layout_vertices: np.ndarray
    folds: int
    cell_holes: int = 0
    info: dict = field(default_factory=dict)

    @property
    def n_cells(self) -> int:
        return len(self.cell_offsets) - 1

    def cell_sizes(self) -> np.ndarray:
        """Number of corners of each cell: ``(nc,)`` int64."""
        return np.diff(self.cell_offsets)

    def piece_deviation_deg(self, direction: np.ndarray, V: np.ndarray, F: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray]:
        """Angle (degrees, in [0, 45]) between each edge piece and the nearest of the four field
        directions of the mesh face it lies in, and the piece lengths: ``(np,)``, ``(np,)``."""
        V = np.asarray(V, dtype=np.float64)
        F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
        _, _, nrm = face_frames(V, F)
        d = np.asarray(direction, dtype=np.float64).reshape(-1, 3)
        X = d - np.einsum("ij,ij->i", d, nrm)[:, None] * nrm
        X /= np.maximum(np.linalg.norm(X, axis=1), 1e-300)[:, None]
        Y = np.cross(nrm, X)
        seg = self.piece_points[:, 1] - self.piece_points[:, 0]
        length = np.linalg.norm(seg, axis=1)
        pf = self.piece_face
        ang = np.degrees(np.arctan2(np.abs(np.einsum("ij,ij->i", seg, Y[pf])),
                                    np.abs(np.einsum("ij,ij->i", seg, X[pf]))))
        return np.minimum(ang, 90.0 - ang), length

    def edge_deviation_deg(self, direction: np.ndarray, V: np.ndarray, F: np.ndarray) -> np.ndarray:
        """Length-weighted mean deviation of each layout edge from the field (degrees): ``(ne,)``
        (``piece_deviation_deg`` averaged over the edge's pieces)."""
        ang, length = self.piece_deviation_deg(direction, V, F)
        total = np.bincount(self.piece_edge, weights=length, minlength=len(self.edges))
        num = np.bincount(self.piece_edge, weights=ang * length, minlength=len(self.edges))
        return num / np.maximum(total, 1e-300)

    def stats(self, direction: np.ndarray, V: np.ndarray, F: np.ndarray, H: float) -> dict:
        """Quality figures of the layout against the field and the surface.

        Parameters
        ----------
        direction : (m, 3) float64
            Cross representatives per face (the field the layout should follow).
        V, F : the mesh the layout lies on
        H : float
            Target cell size, mesh units.

        Returns
        -------
        dict with exactly these keys:

        ``cells``
            Number of cells.
        ``quad_fraction``
            Fraction of cells with exactly four corners.
        ``mean_alignment_deg``
            Length-weighted mean, over the pieces (one per mesh face crossed) of the layout
            edges *not on the surface boundary*, of the angle between the piece and the nearest
            of the four field directions of its face, degrees in ``[0, 45]``. Boundary edges
            follow the input outline, not the field, and are left out.
        ``median_edge_over_H``
            Median length of the layout edges (along the surface, all edges) over ``H``.
        ``t_junctions``
            Violations of conformity found from the corner lists alone: every consecutive
            corner pair ``(a, b)`` of a cell must be used by exactly one other cell as ``(b, a)``,
            unless the edge lies on the surface boundary (checked geometrically: all its
            pieces within :data:`ON_BOUNDARY_RTOL` of the diagonal of a boundary edge of the
            mesh), where one cell per sheet of the surface meeting there uses it (once, or
            more where :func:`weld_layout` joined sheets along it). Each corner pair breaking
            this counts once.
        ``area_error``
            ``|sum of cell areas - surface area| / surface area``.
        """
        V = np.asarray(V, dtype=np.float64)
        F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
        nc = self.n_cells
        sizes = self.cell_sizes()
        # alignment
        ang, length = self.piece_deviation_deg(direction, V, F)
        on_bnd_piece = _pieces_on_boundary(V, F, self.piece_face, self.piece_points)
        inner = ~on_bnd_piece & (length > 0)
        w = length[inner]
        mean_align = float(np.sum(ang[inner] * w) / np.sum(w)) if np.sum(w) > 0 else 0.0
        # edge length (recomputed from the pieces)
        elen = np.bincount(self.piece_edge, weights=length, minlength=len(self.edges))
        median = float(np.median(elen) / H) if len(elen) else 0.0
        # conformity from the corner lists
        cv = self.cell_vertices
        nxt = np.arange(len(cv)) + 1
        last = self.cell_offsets[1:] - 1
        nxt[last] = self.cell_offsets[:-1]
        a, b = cv, cv[nxt]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        nvx = np.int64(max(len(self.vertices), 1))
        key = lo * nvx + hi
        uk, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
        fwd = np.bincount(inv, weights=(a < b).astype(float), minlength=len(uk))
        # which corner pairs lie on the boundary: an edge of the layout with those end points
        # all of whose pieces are on the surface boundary
        ekey = np.minimum(self.edges[:, 0], self.edges[:, 1]) * nvx + np.maximum(self.edges[:, 0], self.edges[:, 1])
        e_on = np.ones(len(self.edges), dtype=bool)
        np.logical_and.at(e_on, self.piece_edge, on_bnd_piece)
        bnd_keys = ekey[e_on]
        key_on_bnd = np.isin(uk, bnd_keys)
        ok = key_on_bnd | ((cnt == 2) & (fwd == 1))
        t_junctions = int(np.count_nonzero(~ok))
        total = float(face_areas(V, F).sum())
        area_error = abs(float(self.cell_area.sum()) - total) / total if total > 0 else 0.0
        return {
            "cells": int(nc),
            "quad_fraction": float(np.mean(sizes == 4)) if nc else 0.0,
            "mean_alignment_deg": mean_align,
            "median_edge_over_H": median,
            "t_junctions": t_junctions,
            "area_error": area_error,
        }


def _pieces_on_boundary(V: np.ndarray, F: np.ndarray, piece_face: np.ndarray,
                        piece_points: np.ndarray) -> np.ndarray:
    """``(np,) bool``: pieces whose two end points lie on one boundary side of their face."""
    m = len(F)
    ef, _, el = interior_edge_faces(F)
    interior = np.zeros(3 * m, dtype=bool)
    interior[3 * ef[:, 0] + el[:, 0]] = True
    interior[3 * ef[:, 1] + el[:, 1]] = True
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) if len(V) else 1.0
    tol = ON_BOUNDARY_RTOL * diag
    out = np.zeros(len(piece_face), dtype=bool)
    for k in range(3):
        side = 3 * piece_face + k
        bnd = ~interior[side]
        a = V[F[piece_face, k]]
        b = V[F[piece_face, (k + 1) % 3]]
        ab = b - a
        L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
        near = np.ones(len(piece_face), dtype=bool)
        for j in range(2):
            p = piece_points[:, j]
            t = np.clip(np.einsum("ij,ij->i", p - a, ab) / L2, 0.0, 1.0)
            dist = np.linalg.norm(p - (a + t[:, None] * ab), axis=1)
            near &= dist <= tol
        out |= bnd & near
    return out


def _merge_classes(n: int, pairs: np.ndarray, priority: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Transitive classes of ``n`` points joined by ``pairs (k, 2)``.

    Returns ``old_to_new (n,)`` int64 (classes numbered in the order of their lowest member, so
    unmerged points keep their relative order) and ``keeper (c,)`` int64: the member of each
    class with the highest ``priority (n,)``, the lowest id among equals.
    """
    ids = np.arange(n)
    if len(pairs) == 0:
        return ids.astype(np.int64), ids.astype(np.int64)
    g = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    nlab, label = connected_components(g, directed=False)
    lowest = np.full(nlab, n, dtype=np.int64)
    np.minimum.at(lowest, label, ids)
    rank = np.empty(nlab, dtype=np.int64)
    rank[np.argsort(lowest)] = np.arange(nlab)
    old_to_new = rank[label]
    o = np.lexsort((ids, -np.asarray(priority), old_to_new))
    keeper = o[np.unique(old_to_new[o], return_index=True)[1]]
    return old_to_new, keeper.astype(np.int64)


def _clean_corner_lists(offsets: np.ndarray, corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop what merging vertices makes degenerate in cyclic corner lists (CSR): repeated
    corners ``(a, a) -> a`` and spikes ``(a, b, a) -> a`` (a slit of the surface, walked out and
    back along its two sides, that the merge closed). Returns the new ``offsets, corners``.

    One pass removes every repetition and at most one spike per cell; passes repeat until
    nothing changes (as many as the most spikes in one cell), vectorized over the cells.
    """
    nc = len(offsets) - 1
    cell = np.repeat(np.arange(nc), np.diff(offsets))
    corners = np.asarray(corners, dtype=np.int64)
    while True:
        sizes = np.bincount(cell, minlength=nc)
        start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        pos = np.arange(len(corners)) - start[cell]
        last = pos == sizes[cell] - 1
        prev = np.where(pos == 0, start[cell] + sizes[cell] - 1, np.arange(len(corners)) - 1)
        nxt = np.where(last, start[cell], np.arange(len(corners)) + 1)
        # repetitions: a corner equal to the one before it (the first of a cell is kept: a
        # last corner equal to the first one goes)
        drop = ((corners == corners[prev]) & (pos > 0)) | (last & (corners == corners[start[cell]]) & (pos > 0))
        if not drop.any():
            tip = (corners[prev] == corners[nxt]) & (corners != corners[prev]) & (sizes[cell] >= 3)
            tips = np.flatnonzero(tip)
            if len(tips) == 0:
                break
            tips = tips[np.unique(cell[tips], return_index=True)[1]]      # first spike per cell
            drop = np.zeros(len(corners), dtype=bool)
            drop[tips] = True
            drop[nxt[tips]] = True
        corners, cell = corners[~drop], cell[~drop]
    sizes = np.bincount(cell, minlength=nc)
    return np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64), corners


def _degenerate_cell_targets(offsets: np.ndarray, corners: np.ndarray, sizes_before: np.ndarray,
                             cell_area: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cells that merging left with fewer than three corners (they had three or more), ``(d,)``,
    and the cell each joins, ``(d,)`` (-1 where none shares a corner): the one of largest area,
    lowest id among equals, among the cells with three or more corners sharing one of its
    corners."""
    sizes = np.diff(offsets)
    deg = np.flatnonzero((sizes < 3) & (sizes_before >= 3))
    target = np.full(len(deg), -1, dtype=np.int64)
    if len(deg) == 0:
        return deg, target
    nc = len(sizes)
    cell_of = np.repeat(np.arange(nc), sizes)
    nv = int(corners.max()) + 1 if len(corners) else 0
    inc = sp.csr_matrix((np.ones(len(corners)), (cell_of, corners)), shape=(nc, nv))
    nb = (inc[deg] @ inc.T).tocoo()
    ok = sizes[nb.col] >= 3
    r, c = nb.row[ok], nb.col[ok]
    o = np.lexsort((c, -cell_area[c], r))
    r, c = r[o], c[o]
    first = np.unique(r, return_index=True)[1]
    target[r[first]] = c[first]
    return deg, target


def weld_layout(layout: Layout, cell_size: float | None = None) -> Layout:
    """Merge coincident layout vertices and, given the cell size, collapse sliver edges.

    Rules (all merges transitive):

    * vertices closer than :data:`WELD_RTOL` times the diagonal are one vertex, whatever cells
      they are in (sheets of the surface that meet along a split edge share these corners);
    * with ``cell_size`` ``H``: two corners of one cell closer than :data:`SLIVER_EDGE_OVER_H`
      ``* H`` are one vertex (a short edge collapses; a short diagonal closes a sliver cell).

    A merged vertex sits at its member that is a singularity, else one on a boundary edge,
    else the lowest id. Corner lists lose repeated corners and spikes
    (:func:`_clean_corner_lists`). A cell left with fewer than three corners (area at most about
    ``SLIVER_EDGE_OVER_H * H^2``) joins the cell of largest area among those sharing one of its
    corners: its sub-polygons and area go there (the areas still add up); cells are renumbered
    in order. Sliver pairs that would leave a cell with fewer than three corners and no such
    neighbour (a piece of the surface smaller than the threshold) are not merged.

    Edges keep their order with end points remapped; those no longer a side of any cell
    (collapsed, walked as a spike, sides of a merged cell) are dropped with their pieces;
    edges with the same end points (two sheets along one welded stretch of boundary, the long
    sides of a collapsed sliver) become one, with the pieces of the lowest id, on the boundary
    only if all were. Pieces keep their end points: the polyline of an edge whose end moved
    has a gap of at most ``SLIVER_EDGE_OVER_H * H`` there.

    Vertices no longer a corner of any cell (spike tips) are dropped. Returns a new
    :class:`Layout`; ``info`` gets ``welded_vertices`` (coincident copies removed),
    ``sliver_vertices`` (further vertices removed by collapsing slivers), ``dropped_vertices``
    and ``merged_cells``.
    """
    X = layout.vertices
    nv = len(X)
    offsets, corners = layout.cell_offsets, layout.cell_vertices
    nc = layout.n_cells
    diag = float(np.linalg.norm(X.max(axis=0) - X.min(axis=0))) if nv else 0.0
    tree = cKDTree(X)
    pairs = tree.query_pairs(WELD_RTOL * diag, output_type="ndarray") if nv else np.zeros((0, 2), np.int64)
    priority = np.zeros(nv, dtype=np.int64)
    priority[layout.edges[layout.edge_boundary].ravel()] = 1
    priority[layout.singular_layout_vertices[layout.singular_layout_vertices >= 0]] = 2
    n_coincident = nv - len(_merge_classes(nv, pairs, priority)[1])
    close = np.zeros((0, 2), dtype=np.int64)
    if cell_size is not None and nv:
        close = tree.query_pairs(SLIVER_EDGE_OVER_H * float(cell_size), output_type="ndarray")
        cell_of = np.repeat(np.arange(nc), np.diff(offsets))
        inc = sp.csr_matrix((np.ones(len(corners)), (corners, cell_of)), shape=(nv, nc))
        shared = np.asarray(inc[close[:, 0]].multiply(inc[close[:, 1]]).sum(axis=1)).ravel() > 0
        close = close[shared]
    # a sliver pair may not empty a cell that shares no corner with another one (a surface piece
    # smaller than the threshold) nor pinch a cell: such pairs are left out and the merge is redone
    close_on = np.ones(len(close), dtype=bool)
    while True:
        old_to_new, keeper = _merge_classes(nv, np.concatenate([pairs, close[close_on]]), priority)
        off2, cv2 = _clean_corner_lists(offsets, old_to_new[corners])
        deg, target = _degenerate_cell_targets(off2, cv2, np.diff(offsets), layout.cell_area)
        lone = deg[target < 0]
        # a merge that makes a cell touch itself (a corner twice, not in a row: a figure eight)
        # is undone too, where a sliver pair made it
        sizes2 = np.diff(off2)
        cell2 = np.repeat(np.arange(nc), sizes2)
        pair_key = np.unique(cell2 * np.int64(nv + 1) + cv2)
        pinched = np.flatnonzero(np.bincount(pair_key // np.int64(nv + 1), minlength=nc) < sizes2)
        undo = np.union1d(lone, pinched)
        if len(undo) == 0:
            break
        in_undo = np.zeros(nv, dtype=bool)
        in_undo[corners[np.isin(np.repeat(np.arange(nc), np.diff(offsets)), undo)]] = True
        drop = close_on & (in_undo[close[:, 0]] | in_undo[close[:, 1]])
        if not drop.any():
            if len(lone):
                raise ValueError(f"layout: cell {int(lone[0])} has fewer than three distinct corners")
            break                                   # pinched by coincident copies alone: kept
        close_on &= ~drop
    n_new = len(keeper)
    sizes = np.diff(off2)
    cell_id = np.arange(nc)
    cell_id[deg] = target
    keep_cell = np.ones(nc, dtype=bool)
    keep_cell[deg] = False
    renumber = np.cumsum(keep_cell) - 1
    new_cell = renumber[cell_id]
    keep_corner = np.repeat(keep_cell, sizes)
    cv2 = cv2[keep_corner]
    off2 = np.concatenate([[0], np.cumsum(sizes[keep_cell])]).astype(np.int64)
    n_cells = int(keep_cell.sum())
    cell_area = np.bincount(new_cell, weights=layout.cell_area, minlength=n_cells)
    # edges: those that are still a side of a cell, one per pair of end points
    E = old_to_new[layout.edges]
    nxt = np.arange(len(cv2)) + 1
    nxt[off2[1:] - 1] = off2[:-1]
    big = np.int64(max(n_new, 1))
    side_key = np.minimum(cv2, cv2[nxt]) * big + np.maximum(cv2, cv2[nxt])
    ekey = E.min(axis=1) * big + E.max(axis=1)
    used = np.flatnonzero(np.isin(ekey, side_key) & (E[:, 0] != E[:, 1]))
    _, first, group = np.unique(ekey[used], return_index=True, return_inverse=True)
    kept = np.sort(used[first])                       # lowest id of each group, in id order
    group_rank = np.empty(len(first), dtype=np.int64)
    group_rank[np.argsort(used[first])] = np.arange(len(first))
    edge_boundary = np.ones(len(kept), dtype=bool)
    np.logical_and.at(edge_boundary, group_rank[group.ravel()], layout.edge_boundary[used])
    new_edge = np.full(len(E), -1, dtype=np.int64)
    new_edge[kept] = np.arange(len(kept))
    take = new_edge[layout.piece_edge] >= 0
    # vertices that are no cell's corner any more (tips of spikes) go
    corner_used = np.zeros(n_new, dtype=bool)
    corner_used[cv2] = True
    vmap = np.where(corner_used, np.cumsum(corner_used) - 1, -1)
    slv = layout.singular_layout_vertices
    slv = np.where(slv >= 0, vmap[old_to_new[np.maximum(slv, 0)]], -1)
    info = dict(layout.info)
    info.update({"welded_vertices": int(n_coincident), "sliver_vertices": int(nv - n_new - n_coincident),
                 "dropped_vertices": int(n_new - corner_used.sum()), "merged_cells": len(deg)})
    return Layout(vertices=X[keeper[corner_used]], cell_offsets=off2, cell_vertices=vmap[cv2],
                  cell_area=cell_area, edges=vmap[E[kept]], edge_boundary=edge_boundary,
                  edge_length=layout.edge_length[kept], piece_edge=new_edge[layout.piece_edge[take]],
                  piece_face=layout.piece_face[take], piece_points=layout.piece_points[take],
                  subpoly_face=layout.subpoly_face, subpoly_cell=new_cell[layout.subpoly_cell],
                  subpoly_area=layout.subpoly_area, singular_vertices=layout.singular_vertices,
                  singular_index=layout.singular_index, singular_layout_vertices=slv, folds=layout.folds,
                  cell_holes=layout.cell_holes, info=info)


def layout_from_cells(cells: IsoCells, seam: SeamlessMap | None = None, cell_size: float | None = None) -> Layout:
    """Assemble a :class:`Layout` from extracted iso-line cells.

    Each cell keeps its longest boundary loop (others run along holes of the surface inside the
    cell); its corners are the loop's corner points in order, starting at a corner. A loop with
    fewer than three corners (a fragment with two sharp boundary corners, a strip around a thin
    feature) gets points a third of the way round as corners, marked for every cell through
    them so that conformity is kept. Layout edges are the loop stretches between consecutive
    corners, identified across the two cells that share them by the pieces they consist of.

    Parameters
    ----------
    cells : IsoCells
    seam : SeamlessMap, optional
        For the singularities and fold count.
    cell_size : float, optional
        The cell size ``H`` (mesh units): sliver edges are collapsed. Coincident corners are
        welded either way (:func:`weld_layout`).
    """
    lp, loff = cells.loop_pieces, cells.loop_offsets
    nl = len(loff) - 1
    ps, pe = cells.piece_start, cells.piece_end
    xyz = cells.point_xyz
    loop_of = np.repeat(np.arange(nl), np.diff(loff))
    nc = len(cells.cell_area)
    # main loop per cell: the longest closed one (chosen by the extraction)
    main = np.flatnonzero(cells.loop_main)
    n_loops_cell = np.bincount(cells.loop_cell, minlength=nc)
    keep = np.zeros(nl, dtype=bool)
    keep[main] = True
    cell_has_loop = np.zeros(nc, dtype=bool)
    cell_has_loop[cells.loop_cell[main]] = True
    sel = keep[loop_of]
    pieces = lp[sel]
    lid = loop_of[sel]
    # rank of each piece within its loop
    starts = np.concatenate([[0], np.flatnonzero(np.diff(lid)) + 1])
    lengths = np.diff(np.concatenate([starts, [len(lid)]]))
    pos = np.arange(len(lid)) - np.repeat(starts, lengths)
    # every cell needs three corners: loops with fewer (a fragment with two sharp corners, a
    # strip between two iso-lines) get points a third of the way round marked as corners,
    # globally, so that the neighbours across those points get them too
    is_corner = cells.point_is_corner.copy()
    ncorner = np.bincount(np.repeat(np.arange(len(starts)), lengths), weights=is_corner[ps[pieces]],
                          minlength=len(starts))
    short = np.flatnonzero((ncorner < 3) & (lengths >= 3))
    if len(short):
        extra = starts[short][:, None] + (lengths[short][:, None] * np.arange(3)[None, :]) // 3
        is_corner[ps[pieces[extra.ravel()]]] = True
    cflag = is_corner[ps[pieces]].copy()
    BIG = np.iinfo(np.int64).max
    cand = np.where(cflag, pos, BIG)
    firstc = np.minimum.reduceat(cand, starts) if len(starts) and len(lid) else np.zeros(0, np.int64)
    none = firstc == BIG
    firstc[none] = 0
    cflag[starts[none]] = True
    rot = (pos - np.repeat(firstc, lengths)) % np.repeat(lengths, lengths)
    o = np.lexsort((rot, lid))
    pieces, lid, cflag = pieces[o], lid[o], cflag[o]
    # segment (layout edge occurrence) of each piece
    seg_id = np.cumsum(cflag) - 1
    corner_pts = ps[pieces[cflag]]
    corner_loop = lid[cflag]
    # layout vertices
    used_pts, vid = np.unique(corner_pts, return_inverse=True)
    vertices = xyz[used_pts]
    cell_of_loop = cells.loop_cell
    # cells ordered as cells.cell ids; cells without a loop get no corners
    corner_cell = cell_of_loop[corner_loop]
    oc = np.argsort(corner_cell, kind="stable")
    cell_vertices = vid[oc].astype(np.int64)
    cell_offsets = np.concatenate([[0], np.cumsum(np.bincount(corner_cell, minlength=nc))]).astype(np.int64)
    # edges: per segment, start corner, end corner, uid
    nseg = int(seg_id[-1]) + 1 if len(seg_id) else 0
    seg_start = vid
    seg_loop = corner_loop
    nxt_corner = np.arange(nseg) + 1
    loop_first_seg = np.concatenate([[0], np.flatnonzero(np.diff(seg_loop)) + 1]) if nseg else np.zeros(0, np.int64)
    loop_last_seg = np.concatenate([loop_first_seg[1:] - 1, [nseg - 1]]) if nseg else np.zeros(0, np.int64)
    nxt_corner[loop_last_seg] = loop_first_seg
    seg_end = seg_start[nxt_corner] if nseg else np.zeros(0, np.int64)
    uid = cells.piece_uid[pieces]
    seg_uid = np.full(nseg, np.iinfo(np.int64).max)
    np.minimum.at(seg_uid, seg_id, uid)
    _, first_seg, seg_edge = np.unique(seg_uid, return_index=True, return_inverse=True)
    edges = np.column_stack([seg_start[first_seg], seg_end[first_seg]]).astype(np.int64)
    piece_edge_all = seg_edge[seg_id]
    # pieces of each unique edge: those of its first occurrence
    occ_first = np.zeros(nseg, dtype=bool)
    occ_first[first_seg] = True
    take = occ_first[seg_id]
    epieces = pieces[take]
    piece_edge = piece_edge_all[take]
    piece_points = np.stack([xyz[ps[epieces]], xyz[pe[epieces]]], axis=1)
    piece_face = cells.piece_face[epieces]
    kinds = cells.piece_kind[epieces]
    edge_boundary = np.ones(len(edges), dtype=bool)
    np.logical_and.at(edge_boundary, piece_edge, kinds == 2)
    edge_length = np.bincount(piece_edge, weights=np.linalg.norm(piece_points[:, 1] - piece_points[:, 0], axis=1),
                              minlength=len(edges))
    if seam is not None:
        sv = seam.singular_vertices
        lookup = np.full(len(xyz), -1, dtype=np.int64)
        lookup[used_pts] = np.arange(len(used_pts))
        slv = lookup[sv]
        sidx, folds = seam.singular_index, seam.folds
    else:
        sv = slv = sidx = np.zeros(0, np.int64)
        folds = cells.errors.get("folded_faces", 0)
    raw = Layout(vertices=vertices, cell_offsets=cell_offsets, cell_vertices=cell_vertices,
                 cell_area=cells.cell_area.copy(), edges=edges, edge_boundary=edge_boundary,
                 edge_length=edge_length, piece_edge=piece_edge, piece_face=piece_face,
                 piece_points=piece_points, subpoly_face=cells.subpoly_face,
                 subpoly_cell=cells.subpoly_cell, subpoly_area=cells.subpoly_area,
                 singular_vertices=sv, singular_index=sidx, singular_layout_vertices=slv,
                 folds=int(folds), cell_holes=int(np.count_nonzero(n_loops_cell > 1)),
                 info={"extraction_errors": dict(cells.errors),
                       "cells_without_loop": int(np.count_nonzero(~cell_has_loop))})
    return weld_layout(raw, cell_size)


#: The mesh is refined (each triangle split into four at its edge midpoints, which keeps the
#: surface exactly) while its median edge is longer than this fraction of the cell size: the
#: piecewise-linear map bends around a singularity only at mesh edges, so triangles larger than
#: a cell fold there more often. On the beetle (median edge 1.5 H at 2000 cells) one level cut
#: the misalignment from 3.9 to 3.4 degrees for 2x the time; a second level (0.5) gained
#: 0.3 degrees more for another 3x.
REFINE_EDGE_OVER_H = 1.0

#: Most refinement levels (each multiplies the face count by 4).
MAX_REFINE_LEVELS = 3


def _refine_for_cell_size(V: np.ndarray, F: np.ndarray, H: float):
    """Subdivide (:func:`midpoint_subdivision`) until the median edge is at most
    ``REFINE_EDGE_OVER_H * H``; returns ``V, F, parent, levels``."""
    parent = np.arange(len(F), dtype=np.int64)
    levels = 0
    while levels < MAX_REFINE_LEVELS:
        E, _ = edges(F)
        if len(E) == 0 or np.median(np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)) <= REFINE_EDGE_OVER_H * H:
            break
        V, F, p = midpoint_subdivision(V, F)
        parent = parent[p]
        levels += 1
    return V, F, parent, levels


def quad_layout(V: np.ndarray, F: np.ndarray, direction: np.ndarray, cell_size: float,
                progress=None) -> Layout:
    """Quad-dominant layout aligned with a cross field (paper 001 §6.4, Route A).

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions, mesh units.
    F : (m, 3) int64
        Consistently oriented triangles (repair the mesh first); non-manifold edges are treated
        as boundary.
    direction : (m, 3) float64
        A representative of the cross in every face (complete it first:
        :func:`stressform.fields.cross.complete_cross_field`).
    cell_size : float
        Target edge length ``H`` of the cells, mesh units.
    progress : callable, optional
        ``progress(message)``, called with a one-line message at each step.

    Returns
    -------
    Layout
    """
    t0 = time.perf_counter()
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    direction = np.asarray(direction, dtype=np.float64).reshape(len(F), 3)
    Vr, Fr, parent, levels = _refine_for_cell_size(V, F, float(cell_size))
    seam = seamless_parametrization(Vr, Fr, direction[parent], cell_size, progress=progress)
    t1 = time.perf_counter()
    if progress is not None:
        progress(f"extracting the integer iso-lines ({seam.folds} folded faces)")
    cells = integer_isoline_cells(Vr, Fr, seam.uv)
    layout = layout_from_cells(cells, seam, cell_size)
    # faces of the refined mesh back to the input faces; singular vertices that are new
    # (midpoint) vertices have no input vertex: they keep their refined ids (>= len(V))
    layout.piece_face = parent[layout.piece_face]
    layout.subpoly_face = parent[layout.subpoly_face]
    t2 = time.perf_counter()
    layout.info.update({"parametrization": dict(seam.info), "time_parametrization": t1 - t0,
                        "time_extraction": t2 - t1, "rounding_error": seam.rounding_error,
                        "refinement_levels": levels, "refined_faces": len(Fr)})
    return layout
