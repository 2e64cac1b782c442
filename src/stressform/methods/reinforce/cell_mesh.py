"""Triangular sub-cells of a polygonal cell layout (paper 001 §7, Fig. 18).

The cell optimization works on triangles: every polygonal cell of the layout is split into
triangles by diagonals, the shorter one by default (Fig. 18: the longer diagonal as an option).
Quads take one diagonal; larger polygons are cut by ear clipping, always taking the shortest
(or longest) diagonal that cuts off one convex corner (seen from the polygon's Newell normal).
Cuts that would make a sliver (a triangle with an angle under ``MIN_ANGLE_DEG``: a cell corner that
lies almost on the straight line of its neighbours, as where an iso-line passes near a grid point)
are not taken while another cut avoids it, and where none does the cut with the largest smallest
angle is; in a quad both triangles of each diagonal count. A
sliver's blocks are too narrow to carry what passes through them (on the beetle example one such
sub-cell, 0.58 x 2.8 x 3.3 mm, stayed at 1.24 sigma_0 at full height). Vectorized per polygon
size: a loop over the ``n - 3`` clipping steps of the n-gons, not over cells.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import InputError
from ...geometry.topology import triangle_min_angles

#: Cuts making a triangle with a smaller angle (degrees) are avoided where another cut is possible
#: (beetle example: at 10, one sub-cell of angles 13, 28, 139 degrees stayed at 1.015 sigma_0).
MIN_ANGLE_DEG = 15.0


@dataclass
class CellMesh:
    """The triangulated cells.

    vertices : (nv, 3) float64 — the layout's vertices (same ids)
    triangles : (k, 3) int64 — counter-clockwise as the cell's corner list
    cell : (k,) int64 — the cell each triangle belongs to
    diagonal : (k, 3) bool — side j (from corner j to j+1) is a diagonal inside its cell, not a
        layout edge (the cell optimization treats diagonals as the cells' inner beams)
    """

    vertices: np.ndarray
    triangles: np.ndarray
    cell: np.ndarray
    diagonal: np.ndarray


def _ear_holds_a_corner(V, poly, prev, nxt, normal):
    """(p, k) bool: the triangle (prev_i, i, next_i) of polygon corner i contains another corner
    (strictly, seen along the polygon's normal); such a corner is no ear."""
    A, B, C = V[prev], V[poly], V[nxt]                           # (p, k, 3)
    Q = V[poly][:, None, :, :]                                    # (p, 1, k, 3) every corner
    side = [np.einsum("pkqj,pj->pkq", np.cross(Y[:, :, None] - X[:, :, None], Q - X[:, :, None]), normal)
            for X, Y in ((A, B), (B, C), (C, A))]
    inside = (side[0] > 0) & (side[1] > 0) & (side[2] > 0)      # (p, k ears, k corners)
    return inside.any(axis=2)


def triangulate_cells(vertices: np.ndarray, offsets: np.ndarray, corners: np.ndarray,
                      diagonal: str = "short") -> CellMesh:
    """Split the polygonal cells (CSR ``offsets (nc+1,)``, ``corners``) into triangles.

    ``diagonal``: "short" (default, paper Fig. 18) or "long". Triangles keep the corner lists'
    orientation. Cells with fewer than 3 corners are an error (a layout never has them).
    """
    if diagonal not in ("short", "long"):
        raise InputError(f"optimize.diagonal: expected 'short' or 'long', got {diagonal!r}")
    V = np.asarray(vertices, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.int64)
    corners = np.asarray(corners, dtype=np.int64)
    sizes = np.diff(offsets)
    if sizes.size and sizes.min() < 3:
        raise InputError(f"cell layout: cell {int(np.argmin(sizes))} has {int(sizes.min())} corners (need >= 3)")
    sign = 1.0 if diagonal == "short" else -1.0
    tris, cells, diags = [], [], []
    for n in np.unique(sizes):                      # a loop over polygon sizes (a handful)
        rows = np.flatnonzero(sizes == n)
        poly = corners[offsets[rows][:, None] + np.arange(n)[None, :]]    # (p, n) corner ids
        # is_edge[p, i]: the side from poly[:, i] to poly[:, i+1] is a layout edge (initially all)
        is_edge = np.ones(poly.shape, dtype=bool)
        P = V[poly]
        normal = np.cross(P, np.roll(P, -1, axis=1)).sum(axis=1)          # Newell normal (p, 3)
        while poly.shape[1] > 3:                    # n - 3 clipping steps, all polygons at once
            k = poly.shape[1]
            prev, nxt = np.roll(poly, 1, axis=1), np.roll(poly, -1, axis=1)
            d = np.linalg.norm(V[nxt] - V[prev], axis=2)                   # diagonal cutting corner i
            # only convex corners are ears: cutting a reflex corner of a non-convex cell would
            # make an inverted triangle outside the cell
            turn = np.cross(V[poly] - V[prev], V[nxt] - V[poly])
            convex = np.einsum("pkj,pj->pk", turn, normal) > 0
            convex &= ~_ear_holds_a_corner(V, poly, prev, nxt, normal)
            quality = np.degrees(triangle_min_angles(V[prev], V[poly], V[nxt]))      # the ear's triangle
            if k == 4:                                                              # and the one left over
                rest = triangle_min_angles(V[nxt], V[np.roll(poly, -2, axis=1)], V[prev])
                quality = np.minimum(quality, np.degrees(rest))
            # the preferred (short or long) cut among those that make no sliver; where every cut
            # makes one, the cut of the best-shaped triangles; where no corner is an ear, any
            fine = convex & (quality >= MIN_ANGLE_DEG)
            score = np.where(fine, sign * d, np.inf)
            score = np.where(fine.any(axis=1, keepdims=True), score, np.where(convex, -quality, np.inf))
            score = np.where(convex.any(axis=1, keepdims=True), score, sign * d)
            i = np.argmin(score, axis=1)
            r = np.arange(len(poly))
            im, ip = (i - 1) % k, (i + 1) % k
            tris.append(np.column_stack([poly[r, im], poly[r, i], poly[r, ip]]))
            # sides prev->i and i->next are what they were; next->prev is the new diagonal
            diags.append(~np.column_stack([is_edge[r, im], is_edge[r, i], np.zeros(len(r), dtype=bool)]))
            cells.append(rows)
            keep = np.ones(poly.shape, dtype=bool)
            keep[r, i] = False
            new_edge = is_edge.copy()
            new_edge[r, im] = False                 # side (prev, next) is the new diagonal
            poly = poly[keep].reshape(len(poly), k - 1)
            is_edge = new_edge[keep].reshape(len(poly), k - 1)
        tris.append(poly)
        diags.append(~is_edge)
        cells.append(rows)
    if not tris:
        return CellMesh(V, np.zeros((0, 3), np.int64), np.zeros(0, np.int64), np.zeros((0, 3), bool))
    return CellMesh(V, np.concatenate(tris).astype(np.int64), np.concatenate(cells).astype(np.int64),
                    np.concatenate(diags))
