"""Integer iso-lines of a piecewise-linear map on a triangle mesh, and the cells they bound.

Given ``(u, v)`` per face corner, linear in each triangle and *seamless* (across every interior
edge the two faces' values differ by ``x -> Rot(r) x + t``, ``r`` quarter turns, ``t`` integer; see
:mod:`stressform.param.seamless`), the lines ``u in Z`` and ``v in Z`` are straight segments inside
each triangle and match across edges. They cut the surface into *cells*: a cell is a connected
union of *sub-polygons* ``triangle ∩ [i, i+1] x [j, j+1]``.

Algorithm (the 2D counterpart of QEx, Ebke et al. 2013, in a simpler form; paper 004 §4.4 needs
the same on tetrahedra, so the steps below are kept independent of how the map was made):

1. **Edge breakpoints.** Every mesh edge is cut where an iso-line crosses it, computed once per
   edge in the chart of one of its faces (its *canonical* face) and mapped to the other face's
   chart by the edge's transition (recovered from the corner values). Both faces therefore see
   the very same points, so points are identified combinatorially: a mesh vertex, the ``k``-th
   breakpoint of an edge, or the grid point ``(i, j)`` inside one face; positions come last.
2. **In each face** the lines ``u = k`` with ``min u < k < max u`` enter and leave through two
   boundary points with ``u == k`` exactly (values within :data:`SNAP` of an integer are snapped,
   so lines through vertices and edges lying on lines are exact); between them they meet the
   lines ``v = l`` at interior grid points. The line pieces between consecutive points are the
   *iso pieces*, each with the sub-polygons on its left and right.
3. **Union.** Across an interior edge that does not lie on an iso-line, the sub-polygons on the
   two sides of each piece of the edge (between consecutive breakpoints) are the same cell:
   connected components (:func:`scipy.sparse.csgraph.connected_components`) of this relation are
   the cells. A sub-polygon is found from the piece's midpoint: ``floor`` of its ``(u, v)``, or
   for a piece lying on a line the side of the face's centroid.
4. **Areas** of the sub-polygons by clipping the ``(u, v)`` triangle with the unit square
   (Sutherland-Hodgman), as fractions of the face's 3D area (the map is affine per face), so the
   cell areas add up to the surface area to round-off.
5. **Cell boundaries** are the iso pieces and the pieces of boundary edges (of the surface, of
   edges lying on iso-lines, and of edges across which the map is not seamless), directed with
   their cell on the left (CCW about the surface normal). Chaining them head to tail per cell
   gives its boundary loop(s); the *corners* on a loop are the grid points (both coordinates
   integer), the points where three or more boundary pieces meet (an iso-line reaching the
   surface boundary) and the sharp vertices of the surface boundary.

Everything per face runs in numba kernels (one pass over the faces); the rest is numpy and
scipy.sparse.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numba
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from stressform.fields.cross import interior_edge_faces, vertex_angle_defects
from stressform.geometry.topology import face_areas

logger = logging.getLogger(__name__)

__all__ = ["BOUNDARY_CORNER_DEG", "SEAM_TOL", "SNAP", "IsoCells", "integer_isoline_cells"]

#: Values within this distance (in cells) of an integer are taken as that integer. The seamless
#: solver delivers integers to ~1e-12; 1e-8 of a cell (1e-6 mm at a 100 mm cell) is far below
#: any meaningful feature yet far above round-off.
SNAP = 1e-8

#: Largest mismatch (cells) of the corner values across an edge for it to count as seamless;
#: edges above it are treated as boundary (cut) on both sides and reported.
SEAM_TOL = 1e-6

#: Passes of the island merge: a cell whose boundary has a second loop along other cells (an
#: island of cells inside it, from a fold or a tiny feature) absorbs them; each pass handles one
#: level of nesting.
ISLAND_PASSES = 3

#: A surface boundary vertex is a cell corner when the boundary turns there by more than this
#: angle (degrees) -- a turn of 45 degrees or more is a visible corner of the part's outline.
BOUNDARY_CORNER_DEG = 45.0

# piece kinds
_ISO = 0
_EDGE_SHARED = 1      # piece of an interior edge lying on an iso-line (emitted by both faces)
_EDGE_BOUNDARY = 2    # piece of a boundary (or non-seamless) edge


@dataclass
class IsoCells:
    """Cells bounded by the integer iso-lines of a seamless map (:func:`integer_isoline_cells`).

    Attributes
    ----------
    point_xyz : (p, 3) float64
        Positions of all points (mesh vertices first, then edge breakpoints, then interior grid
        points; unused slots are NaN).
    point_is_corner : (p,) bool
        Grid points, junctions of three or more boundary pieces, sharp surface-boundary vertices.
    subpoly_face, subpoly_cell : (q,) int64
        Face and cell of every non-empty sub-polygon.
    subpoly_area : (q,) float64
        Its 3D area (mesh units^2).
    cell_area : (c,) float64
    piece_start, piece_end : (r,) int64
        Point ids of the directed boundary pieces (cell on the left).
    piece_cell, piece_face : (r,) int64
    piece_uid : (r,) int64
        Same value for the two directions of one undirected piece.
    piece_kind : (r,) int8
        0 iso piece inside a face, 1 piece of an interior edge lying on an iso-line, 2 piece of a
        boundary edge.
    loop_offsets : (l + 1,) int64, loop_pieces : (r,) int64
        Boundary loops as CSR lists of piece indices, in order.
    loop_cell : (l,) int64
    loop_closed : (l,) bool
    loop_main : (l,) bool
        The longest closed loop of each cell (its outer boundary); the others run along holes
        of the surface.
    errors : dict
        Robustness counters: ``lines_not_two_points``, ``non_seamless_edges``, ``open_loops``,
        ``folded_faces``, ``max_seam_mismatch``.
    """

    point_xyz: np.ndarray
    point_is_corner: np.ndarray
    subpoly_face: np.ndarray
    subpoly_cell: np.ndarray
    subpoly_area: np.ndarray
    cell_area: np.ndarray
    piece_start: np.ndarray
    piece_end: np.ndarray
    piece_cell: np.ndarray
    piece_face: np.ndarray
    piece_uid: np.ndarray
    piece_kind: np.ndarray
    loop_offsets: np.ndarray
    loop_pieces: np.ndarray
    loop_cell: np.ndarray
    loop_closed: np.ndarray
    loop_main: np.ndarray
    errors: dict = field(default_factory=dict)


def _snap(x: np.ndarray) -> np.ndarray:
    r = np.rint(x)
    return np.where(np.abs(x - r) < SNAP, r, x)


def _rot(x: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Rotate ``(..., 2)`` by ``r`` quarter turns CCW (see seamless.rotate_quarter)."""
    u, v = x[..., 0], x[..., 1]
    r = r % 4
    cu = np.where(r == 0, u, np.where(r == 1, -v, np.where(r == 2, -u, v)))
    cv = np.where(r == 0, v, np.where(r == 1, u, np.where(r == 2, -v, -u)))
    return np.stack([cu, cv], axis=-1)


# ----------------------------------------------------------------------------------------------
# numba kernels
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True)
def _near_int(x, tol):
    return abs(x - np.rint(x)) < tol


@numba.njit(cache=True)
def _edge_breakpoints(xa, xb, tol):
    """Crossings of the integer lines with each edge, sorted along it (canonical chart).

    Returns ``offsets (E+1,)``, ``s (B,)`` parameter from ``a``, ``uv (B, 2)``, ``kind (B,)``
    (1: u integer, 2: v integer, 3: both).
    """
    E = xa.shape[0]
    counts = np.zeros(E, np.int64)
    for e in range(E):
        c = 0
        for d in range(2):
            lo, hi = min(xa[e, d], xb[e, d]), max(xa[e, d], xb[e, d])
            if hi > lo:
                c += max(int(np.ceil(hi)) - 1 - int(np.floor(lo)), 0)
        counts[e] = c
    offsets = np.zeros(E + 1, np.int64)
    for e in range(E):
        offsets[e + 1] = offsets[e] + counts[e]
    B = offsets[E]
    s_out = np.empty(B)
    uv_out = np.empty((B, 2))
    kind_out = np.empty(B, np.int8)
    used = np.zeros(E, np.int64)
    for e in range(E):
        base = offsets[e]
        n = 0
        ua, va, ub, vb = xa[e, 0], xa[e, 1], xb[e, 0], xb[e, 1]
        for d in range(2):
            a0, b0 = (ua, ub) if d == 0 else (va, vb)
            a1, b1 = (va, vb) if d == 0 else (ua, ub)
            lo, hi = min(a0, b0), max(a0, b0)
            if not hi > lo:
                continue
            lo1, hi1 = min(a1, b1), max(a1, b1)
            for k in range(int(np.floor(lo)) + 1, int(np.ceil(hi))):
                s = (k - a0) / (b0 - a0)
                other = a1 + s * (b1 - a1)
                both = _near_int(other, tol)
                if d == 1 and both and hi1 > lo1 and np.rint(other) > lo1 and np.rint(other) < hi1:
                    continue                           # recorded by the u pass already
                if d == 0 and both and not (np.rint(other) > lo1 and np.rint(other) < hi1):
                    both = both and hi1 == lo1
                if both:
                    other = np.rint(other)
                s_out[base + n] = s
                if d == 0:
                    uv_out[base + n, 0] = k
                    uv_out[base + n, 1] = other
                else:
                    uv_out[base + n, 0] = other
                    uv_out[base + n, 1] = k
                kind_out[base + n] = 3 if both else (1 if d == 0 else 2)
                n += 1
        used[e] = n
        # insertion sort by s
        for i in range(1, n):
            j = i
            while j > 0 and s_out[base + j - 1] > s_out[base + j]:
                a, b = base + j - 1, base + j
                s_out[a], s_out[b] = s_out[b], s_out[a]
                for q in range(2):
                    uv_out[a, q], uv_out[b, q] = uv_out[b, q], uv_out[a, q]
                kind_out[a], kind_out[b] = kind_out[b], kind_out[a]
                j -= 1
    # compact (the count was an upper bound where crossings merged)
    new_off = np.zeros(E + 1, np.int64)
    for e in range(E):
        new_off[e + 1] = new_off[e] + used[e]
    s2 = np.empty(new_off[E])
    uv2 = np.empty((new_off[E], 2))
    k2 = np.empty(new_off[E], np.int8)
    for e in range(E):
        for i in range(used[e]):
            s2[new_off[e] + i] = s_out[offsets[e] + i]
            uv2[new_off[e] + i, 0] = uv_out[offsets[e] + i, 0]
            uv2[new_off[e] + i, 1] = uv_out[offsets[e] + i, 1]
            k2[new_off[e] + i] = kind_out[offsets[e] + i]
    return new_off, s2, uv2, k2


@numba.njit(cache=True)
def _classify(mu, mv, cu, cv, i0, ni, j0, nj):
    """Local sub-polygon index of the strip/cell containing a piece with midpoint (mu, mv)."""
    if mu == np.rint(mu):
        i = int(mu) if cu > mu else int(mu) - 1
    else:
        i = int(np.floor(mu))
    if mv == np.rint(mv):
        j = int(mv) if cv > mv else int(mv) - 1
    else:
        j = int(np.floor(mv))
    i = min(max(i - i0, 0), ni - 1)
    j = min(max(j - j0, 0), nj - 1)
    return i * nj + j


@numba.njit(cache=True)
def _clip_area(P, n, axis, value, keep_greater, out):
    """Sutherland-Hodgman: clip polygon ``P[:n]`` (2D) by ``x[axis] >= value`` (or <=)."""
    m = 0
    for i in range(n):
        a = P[i]
        b = P[(i + 1) % n]
        da = (a[axis] - value) if keep_greater else (value - a[axis])
        db = (b[axis] - value) if keep_greater else (value - b[axis])
        if da >= 0:
            out[m, 0] = a[0]
            out[m, 1] = a[1]
            m += 1
        if (da >= 0) != (db >= 0):
            t = da / (da - db)
            out[m, 0] = a[0] + t * (b[0] - a[0])
            out[m, 1] = a[1] + t * (b[1] - a[1])
            m += 1
    return m


@numba.njit(cache=True)
def _poly_area(P, n):
    s = 0.0
    for i in range(n):
        j = (i + 1) % n
        s += P[i, 0] * P[j, 1] - P[j, 0] * P[i, 1]
    return 0.5 * s


@numba.njit(cache=True)
def _faces_kernel(F, V, uvf, side_edge, side_rev, side_r, side_t, bp_off, bp_uv, edge_mode,
                  edge_uid, n_vertices, sp_off, gp_off, bad, tol):
    """One pass over the faces: iso pieces, boundary-edge pieces, union records, areas.

    ``edge_mode``: 0 union edge (seamless, not on a line), 1 shared edge on an iso-line,
    2 boundary edge. ``bad`` faces (folded or collapsed in (u, v)) emit no iso pieces and are
    one sub-polygon each.
    """
    m = F.shape[0]
    # upper bounds
    n_piece = 0
    n_union = 0
    for f in range(m):
        umin = min(uvf[f, 0, 0], min(uvf[f, 1, 0], uvf[f, 2, 0]))
        umax = max(uvf[f, 0, 0], max(uvf[f, 1, 0], uvf[f, 2, 0]))
        vmin = min(uvf[f, 0, 1], min(uvf[f, 1, 1], uvf[f, 2, 1]))
        vmax = max(uvf[f, 0, 1], max(uvf[f, 1, 1], uvf[f, 2, 1]))
        nu = max(int(np.ceil(umax)) - int(np.floor(umin)) - 1, 0)
        nv = max(int(np.ceil(vmax)) - int(np.floor(vmin)) - 1, 0)
        nb = 3
        for j in range(3):
            e = side_edge[f, j]
            nb += bp_off[e + 1] - bp_off[e]
        n_piece += 2 * nu * (nv + 2) + 2 * nv * (nu + 2) + nb
        n_union += nb
    ps = np.empty(n_piece, np.int64)
    pe = np.empty(n_piece, np.int64)
    pl = np.empty(n_piece, np.int64)
    pf = np.empty(n_piece, np.int64)
    puid = np.empty(n_piece, np.int64)
    pkind = np.empty(n_piece, np.int8)
    ue = np.empty(n_union, np.int64)
    ui = np.empty(n_union, np.int64)
    usp = np.empty(n_union, np.int64)
    n_gp = gp_off[m]
    gp_xyz = np.full((n_gp, 3), np.nan)
    sp_area = np.zeros(sp_off[m])
    sp_touched = np.zeros(sp_off[m], np.bool_)
    np_ = 0
    nu_ = 0
    bad_lines = 0
    folded = 0
    iso_uid = 0
    # scratch
    maxb = 3
    for f in range(m):
        nb = 3
        for j in range(3):
            e = side_edge[f, j]
            nb += bp_off[e + 1] - bp_off[e]
        maxb = max(maxb, nb)
    bid = np.empty(maxb, np.int64)
    bu = np.empty(maxb)
    bv = np.empty(maxb)
    bside = np.empty(maxb, np.int64)
    side_first = np.empty(3, np.int64)
    poly = np.empty((16, 2))
    poly2 = np.empty((16, 2))
    for f in range(m):
        # boundary sequence of the face, in face order
        nbp = 0
        for j in range(3):
            side_first[j] = nbp
            bid[nbp] = F[f, j]
            bu[nbp] = uvf[f, j, 0]
            bv[nbp] = uvf[f, j, 1]
            bside[nbp] = j
            nbp += 1
            e = side_edge[f, j]
            cnt = bp_off[e + 1] - bp_off[e]
            r = side_r[f, j]
            for q in range(cnt):
                idx = bp_off[e] + (cnt - 1 - q if side_rev[f, j] else q)
                x0 = bp_uv[idx, 0]
                y0 = bp_uv[idx, 1]
                if r == 0:
                    x, y = x0, y0
                elif r == 1:
                    x, y = -y0, x0
                elif r == 2:
                    x, y = -x0, -y0
                else:
                    x, y = y0, -x0
                x += side_t[f, j, 0]
                y += side_t[f, j, 1]
                if _near_int(x, tol):
                    x = np.rint(x)
                if _near_int(y, tol):
                    y = np.rint(y)
                bid[nbp] = n_vertices + idx
                bu[nbp] = x
                bv[nbp] = y
                bside[nbp] = j
                nbp += 1
        u0, v0 = uvf[f, 0, 0], uvf[f, 0, 1]
        u1, v1 = uvf[f, 1, 0], uvf[f, 1, 1]
        u2, v2 = uvf[f, 2, 0], uvf[f, 2, 1]
        area2 = (u1 - u0) * (v2 - v0) - (v1 - v0) * (u2 - u0)
        sgn = 1 if area2 > 0 else -1
        if bad[f]:
            folded += 1
        cu = (u0 + u1 + u2) / 3.0
        cv = (v0 + v1 + v2) / 3.0
        umin, umax = min(u0, min(u1, u2)), max(u0, max(u1, u2))
        vmin, vmax = min(v0, min(v1, v2)), max(v0, max(v1, v2))
        i0 = int(np.floor(umin))
        ni = max(int(np.ceil(umax)) - i0, 1)
        j0 = int(np.floor(vmin))
        nj = max(int(np.ceil(vmax)) - j0, 1)
        nvl = max(int(np.ceil(vmax)) - j0 - 1, 0)
        if bad[f]:
            ni = 1
            nj = 1
        base_sp = sp_off[f]
        # barycentric map uv -> xyz
        A = V[F[f, 0]]
        Bv = V[F[f, 1]]
        Cv = V[F[f, 2]]
        # ---- u-lines and v-lines
        for d in range(0 if bad[f] else 2):
            lo = umin if d == 0 else vmin
            hi = umax if d == 0 else vmax
            for k in range(int(np.floor(lo)) + 1, int(np.ceil(hi))):
                # the two boundary points on the line
                a_i = -1
                b_i = -1
                cnt = 0
                for q in range(nbp):
                    val = bu[q] if d == 0 else bv[q]
                    if val == k:
                        if cnt == 0:
                            a_i = q
                        elif cnt == 1:
                            b_i = q
                        cnt += 1
                if cnt != 2:
                    bad_lines += 1
                    continue
                oa = bv[a_i] if d == 0 else bu[a_i]
                ob = bv[b_i] if d == 0 else bu[b_i]
                if oa > ob:
                    a_i, b_i = b_i, a_i
                    oa, ob = ob, oa
                if not ob > oa:
                    bad_lines += 1
                    continue
                prev_id = bid[a_i]
                prev_o = oa
                lstart = int(np.floor(oa)) + 1
                lend = int(np.ceil(ob))
                for l in range(lstart, lend + 1):
                    if l < lend:
                        # interior grid point (k, l) (d=0) or (l, k) (d=1)
                        gi = k if d == 0 else l
                        gj = l if d == 0 else k
                        gid = gp_off[f] + (gi - i0 - 1) * nvl + (gj - j0 - 1)
                        if np.isnan(gp_xyz[gid, 0]):
                            # barycentric coordinates of (gi, gj)
                            w1 = ((gi - u0) * (v2 - v0) - (gj - v0) * (u2 - u0)) / area2
                            w2 = ((u1 - u0) * (gj - v0) - (v1 - v0) * (gi - u0)) / area2
                            w0 = 1.0 - w1 - w2
                            for c in range(3):
                                gp_xyz[gid, c] = w0 * A[c] + w1 * Bv[c] + w2 * Cv[c]
                        cur_id = n_vertices + bp_off[bp_off.shape[0] - 1] + gid
                        cur_o = float(l)
                    else:
                        cur_id = bid[b_i]
                        cur_o = ob
                    mid = 0.5 * (prev_o + cur_o)
                    strip = int(np.floor(mid))
                    if d == 0:
                        # +v direction: left is u < k
                        left = _classify(k - 0.5, strip + 0.5, cu, cv, i0, ni, j0, nj)
                        right = _classify(k + 0.5, strip + 0.5, cu, cv, i0, ni, j0, nj)
                    else:
                        # +u direction: left is v > k
                        left = _classify(strip + 0.5, k + 0.5, cu, cv, i0, ni, j0, nj)
                        right = _classify(strip + 0.5, k - 0.5, cu, cv, i0, ni, j0, nj)
                    if sgn < 0:
                        left, right = right, left
                    ps[np_] = prev_id
                    pe[np_] = cur_id
                    pl[np_] = base_sp + left
                    pf[np_] = f
                    puid[np_] = iso_uid
                    pkind[np_] = _ISO
                    np_ += 1
                    ps[np_] = cur_id
                    pe[np_] = prev_id
                    pl[np_] = base_sp + right
                    pf[np_] = f
                    puid[np_] = iso_uid
                    pkind[np_] = _ISO
                    np_ += 1
                    sp_touched[base_sp + left] = True
                    sp_touched[base_sp + right] = True
                    iso_uid += 1
                    prev_id = cur_id
                    prev_o = cur_o
        # ---- sides: boundary pieces or union records
        for q in range(nbp):
            q2 = (q + 1) % nbp
            j = bside[q]
            e = side_edge[f, j]
            mu = 0.5 * (bu[q] + bu[q2])
            mv = 0.5 * (bv[q] + bv[q2])
            sub = base_sp + _classify(mu, mv, cu, cv, i0, ni, j0, nj)
            sp_touched[sub] = True
            # index of this piece along the side, in canonical order
            k_local = q - side_first[j]
            cnt = bp_off[e + 1] - bp_off[e]
            k_can = (cnt - k_local) if side_rev[f, j] else k_local
            mode = edge_mode[e]
            if mode == 0:
                ue[nu_] = e
                ui[nu_] = k_can
                usp[nu_] = sub
                nu_ += 1
            else:
                ps[np_] = bid[q]
                pe[np_] = bid[q2]
                pl[np_] = sub
                pf[np_] = f
                puid[np_] = -1 - (edge_uid[e] + k_can)
                pkind[np_] = _EDGE_SHARED if mode == 1 else _EDGE_BOUNDARY
                np_ += 1
        # ---- areas of the sub-polygons
        if bad[f]:
            sp_area[base_sp] = 1.0
        elif abs(area2) > 1e-14 * max(1.0, (umax - umin) * (vmax - vmin)):
            total = 0.0
            for ii in range(ni):
                for jj in range(nj):
                    poly[0, 0], poly[0, 1] = u0, v0
                    poly[1, 0], poly[1, 1] = u1, v1
                    poly[2, 0], poly[2, 1] = u2, v2
                    nn = 3
                    nn = _clip_area(poly, nn, 0, float(i0 + ii), True, poly2)
                    if nn:
                        nn = _clip_area(poly2, nn, 0, float(i0 + ii + 1), False, poly)
                    if nn:
                        nn = _clip_area(poly, nn, 1, float(j0 + jj), True, poly2)
                    if nn:
                        nn = _clip_area(poly2, nn, 1, float(j0 + jj + 1), False, poly)
                    a = _poly_area(poly, nn) if nn >= 3 else 0.0
                    a = abs(a)
                    sp_area[base_sp + ii * nj + jj] = a
                    total += a
            if total > 0:
                for q in range(ni * nj):
                    sp_area[base_sp + q] /= total
            else:
                sp_area[base_sp + _classify(cu, cv, cu, cv, i0, ni, j0, nj)] = 1.0
        else:
            sp_area[base_sp + _classify(cu, cv, cu, cv, i0, ni, j0, nj)] = 1.0
    return (ps[:np_], pe[:np_], pl[:np_], pf[:np_], puid[:np_], pkind[:np_],
            ue[:nu_], ui[:nu_], usp[:nu_], gp_xyz, sp_area, sp_touched, bad_lines, folded)


@numba.njit(cache=True)
def _follow_loops(nxt):
    """Cycles of the successor map ``nxt`` (``-1``: no successor). Returns the pieces in loop
    order, loop offsets and whether each loop closed."""
    r = nxt.shape[0]
    seen = np.zeros(r, np.bool_)
    order = np.empty(r, np.int64)
    offs = np.empty(r + 1, np.int64)
    closed = np.empty(r, np.bool_)
    no = 0
    nl = 0
    offs[0] = 0
    for p0 in range(r):
        if seen[p0]:
            continue
        p = p0
        ok = False
        while True:
            seen[p] = True
            order[no] = p
            no += 1
            q = nxt[p]
            if q < 0:
                break
            if q == p0:
                ok = True
                break
            if seen[q]:
                break
            p = q
        closed[nl] = ok
        nl += 1
        offs[nl] = no
    return order[:no], offs[:nl + 1], closed[:nl]


# ----------------------------------------------------------------------------------------------
# Driver
# ----------------------------------------------------------------------------------------------

def _loops(cell: np.ndarray, start: np.ndarray, end: np.ndarray, npts: int):
    """Chain directed pieces head to tail within each cell: returns the pieces in loop order,
    loop offsets and which loops closed (see :func:`_follow_loops`)."""
    r = len(start)
    if r == 0:
        return np.zeros(0, np.int64), np.zeros(1, np.int64), np.zeros(0, bool)
    skey = cell * np.int64(npts) + start
    ekey = cell * np.int64(npts) + end
    sorder = np.argsort(skey, kind="stable")
    pos = np.minimum(np.searchsorted(skey[sorder], ekey), r - 1)
    nxt = np.where(skey[sorder][pos] == ekey, sorder[pos], -1).astype(np.int64)
    return _follow_loops(nxt)


def _edge_table(F: np.ndarray, uv: np.ndarray):
    """Edges for extraction: seamless interior edges shared by two faces, everything else one
    entry per face side. Returns per-side edge ids and transitions, per-edge canonical values
    and modes, and the largest seam mismatch."""
    m = len(F)
    ef, _, el = interior_edge_faces(F)
    f, g = ef[:, 0], ef[:, 1]
    kf, kg = el[:, 0], el[:, 1]
    xa_f, xb_f = uv[f, kf], uv[f, (kf + 1) % 3]
    xb_g, xa_g = uv[g, kg], uv[g, (kg + 1) % 3]            # g runs b -> a
    best_r = np.zeros(len(f), dtype=np.int64)
    best_res = np.full(len(f), np.inf)
    best_t = np.zeros((len(f), 2))
    for r in range(4):
        ra, rb = _rot(xa_f, np.full(len(f), r)), _rot(xb_f, np.full(len(f), r))
        t = np.rint(xa_g - ra)
        res = np.maximum(np.abs(xa_g - ra - t).max(axis=1), np.abs(xb_g - rb - t).max(axis=1))
        better = res < best_res
        best_r[better], best_res[better], best_t[better] = r, res[better], t[better]
    seamless = best_res <= SEAM_TOL
    n_bad = int(np.count_nonzero(~seamless))
    max_mis = float(best_res[seamless].max(initial=0.0))
    side_edge = np.full((m, 3), -1, dtype=np.int64)
    side_rev = np.zeros((m, 3), dtype=bool)
    side_r = np.zeros((m, 3), dtype=np.int64)
    side_t = np.zeros((m, 3, 2))
    si = np.flatnonzero(seamless)
    ne_shared = len(si)
    side_edge[f[si], kf[si]] = np.arange(ne_shared)
    side_edge[g[si], kg[si]] = np.arange(ne_shared)
    side_rev[g[si], kg[si]] = True
    side_r[g[si], kg[si]] = best_r[si]
    side_t[g[si], kg[si]] = best_t[si]
    rest = np.flatnonzero(side_edge.ravel() < 0)
    side_edge.ravel()[rest] = ne_shared + np.arange(len(rest))
    Etot = ne_shared + len(rest)
    xa = np.empty((Etot, 2))
    xb = np.empty((Etot, 2))
    xa[:ne_shared], xb[:ne_shared] = xa_f[si], xb_f[si]
    rf, rk = rest // 3, rest % 3
    xa[ne_shared:], xb[ne_shared:] = uv[rf, rk], uv[rf, (rk + 1) % 3]
    mode = np.full(Etot, 2, dtype=np.int64)
    on_line = ((xa[:ne_shared, 0] == xb[:ne_shared, 0]) & (xa[:ne_shared, 0] == np.rint(xa[:ne_shared, 0]))) | \
              ((xa[:ne_shared, 1] == xb[:ne_shared, 1]) & (xa[:ne_shared, 1] == np.rint(xa[:ne_shared, 1])))
    mode[:ne_shared] = np.where(on_line, 1, 0)
    return side_edge, side_rev, side_r, side_t, xa, xb, mode, n_bad, max_mis


def integer_isoline_cells(V: np.ndarray, F: np.ndarray, uv: np.ndarray,
                          boundary_corner_deg: float = BOUNDARY_CORNER_DEG) -> IsoCells:
    """Cells of the integer iso-lines of a seamless piecewise-linear map (module notes).

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Consistently oriented triangles.
    uv : (m, 3, 2) float64
        Map value at every face corner, in cells (iso-lines at integers), seamless across the
        interior edges (edges where it is not are treated as boundary and counted in
        ``errors["non_seamless_edges"]``).
    boundary_corner_deg : float
        Turning angle of the surface boundary above which a boundary vertex is a cell corner.

    Returns
    -------
    IsoCells
    """
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64).reshape(-1, 3)
    n, m = len(V), len(F)
    uvs = _snap(np.asarray(uv, dtype=np.float64).reshape(m, 3, 2))
    side_edge, side_rev, side_r, side_t, xa, xb, mode, n_bad, max_mis = _edge_table(F, uvs)
    bp_off, bp_s, bp_uv, bp_kind = _edge_breakpoints(np.ascontiguousarray(xa), np.ascontiguousarray(xb), SNAP)
    nbp = int(bp_off[-1])
    edge_uid = bp_off[:-1] + np.arange(len(xa))      # pieces of edge e: edge_uid[e] + 0..cnt
    # per-face slots: sub-polygons (bbox cells) and interior grid points
    umin, umax = uvs[..., 0].min(axis=1), uvs[..., 0].max(axis=1)
    vmin, vmax = uvs[..., 1].min(axis=1), uvs[..., 1].max(axis=1)
    ni = np.maximum(np.ceil(umax) - np.floor(umin), 1).astype(np.int64)
    nj = np.maximum(np.ceil(vmax) - np.floor(vmin), 1).astype(np.int64)
    # folded or collapsed faces: their iso-lines are meaningless; each is one sub-polygon that
    # joins whatever its neighbours' sub-polygons along its sides are (a merged cell, no
    # T-junction: its boundary is made of the neighbours' iso pieces)
    a, b, c = uvs[:, 0], uvs[:, 1], uvs[:, 2]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    bad = ~(area2 > 0)
    ni[bad] = 1
    nj[bad] = 1
    sp_off = np.concatenate([[0], np.cumsum(ni * nj)])
    ngu = np.maximum(np.ceil(umax) - np.floor(umin) - 1, 0).astype(np.int64)
    ngv = np.maximum(np.ceil(vmax) - np.floor(vmin) - 1, 0).astype(np.int64)
    gp_off = np.concatenate([[0], np.cumsum(ngu * ngv)])
    (ps, pe, pl, pf, puid, pkind, ue, ui, usp, gp_xyz, sp_frac, sp_touched, bad_lines,
     folded) = _faces_kernel(F, V, uvs, side_edge, side_rev, side_r, np.ascontiguousarray(side_t),
                             bp_off, np.ascontiguousarray(bp_uv), mode, edge_uid, n, sp_off,
                             gp_off, bad, SNAP)
    # union of sub-polygons across edges: records with the same (edge, piece) are one cell
    key = edge_uid[ue] + ui
    order = np.argsort(key, kind="stable")
    ks = key[order]
    same = ks[1:] == ks[:-1]
    a_sp, b_sp = usp[order][:-1][same], usp[order][1:][same]
    nsp = int(sp_off[-1])
    face_of_sp = np.repeat(np.arange(m), np.diff(sp_off))
    # a sub-polygon is real when a piece bounds it (every one of positive area has one); the
    # clipped area of the others is round-off (a square touching the triangle at a point):
    # renormalize the fractions over the real ones so that each face's area is kept exactly
    exists = sp_touched.copy()
    frac = np.where(exists, sp_frac, 0.0)
    fsum = np.bincount(face_of_sp, weights=frac, minlength=m)
    lost = fsum <= 0                                    # degenerate: centroid cell not touched
    if np.any(lost):
        first_real = np.full(m, -1, dtype=np.int64)
        idx = np.flatnonzero(exists)
        first_real[face_of_sp[idx[::-1]]] = idx[::-1]
        fix = np.flatnonzero(lost & (first_real >= 0))
        frac[first_real[fix]] = 1.0
        fsum[fix] = 1.0
    frac = frac / np.where(fsum > 0, fsum, 1.0)[face_of_sp]
    area_sp = frac * face_areas(V, F)[face_of_sp]
    graph = sp.coo_matrix((np.ones(len(a_sp)), (a_sp, b_sp)), shape=(nsp, nsp))
    _, cell_of_sp = connected_components(graph, directed=False)
    cell_of_sp = cell_of_sp.astype(np.int64)
    # positions of points
    npts = n + nbp + int(gp_off[-1])
    xyz = np.full((npts, 3), np.nan)
    xyz[:n] = V
    edge_of_bp = np.repeat(np.arange(len(xa)), np.diff(bp_off))
    # endpoints of each extraction edge in 3D: from one face side using it
    side_flat = side_edge.ravel()
    first_side = np.full(len(xa), -1, dtype=np.int64)
    canon = ~side_rev.ravel()
    first_side[side_flat[canon]] = np.flatnonzero(canon)
    sf, sk = first_side // 3, first_side % 3
    Pa, Pb = V[F[sf, sk]], V[F[sf, (sk + 1) % 3]]
    xyz[n:n + nbp] = Pa[edge_of_bp] + bp_s[:, None] * (Pb - Pa)[edge_of_bp]
    xyz[n + nbp:] = gp_xyz
    # twins: the two directions of an iso piece, the two faces' pieces of an edge on a line
    lone = np.iinfo(np.int64).max - np.arange(len(ps))          # boundary pieces have no twin
    twin_key = np.where(pkind == _EDGE_BOUNDARY, lone, puid)
    order = np.argsort(twin_key, kind="stable")
    tk = twin_key[order]
    twin = np.full(len(ps), -1, dtype=np.int64)
    pair = np.flatnonzero(tk[1:] == tk[:-1])
    twin[order[pair]] = order[pair + 1]
    twin[order[pair + 1]] = order[pair]
    seg_len = np.linalg.norm(xyz[pe] - xyz[ps], axis=1)
    merged_islands = 0
    for it in range(ISLAND_PASSES + 1):
        piece_cell = cell_of_sp[pl]
        # pieces inside a cell (both sides in the same cell: around merged folds, or a cell
        # wrapping onto itself across an iso-line) are no boundary
        keep = ~((twin >= 0) & (piece_cell[np.maximum(twin, 0)] == piece_cell))
        kept = np.flatnonzero(keep)
        lp_k, loff, lclosed = _loops(piece_cell[kept], ps[kept], pe[kept], npts)
        lp = kept[lp_k]
        nl = len(loff) - 1
        loop_of = np.repeat(np.arange(nl), np.diff(loff))
        loop_cell = piece_cell[lp[loff[:-1]]] if nl else np.zeros(0, np.int64)
        loop_len = np.bincount(loop_of, weights=seg_len[lp], minlength=nl)
        score = np.where(lclosed, loop_len, -1.0)
        o = np.lexsort((-score, loop_cell))
        main = np.zeros(nl, dtype=bool)
        main[o[np.unique(loop_cell[o], return_index=True)[1]]] = True
        # a cell whose other loops run along other cells encloses them (islands): merge
        side = lp[~main[loop_of]]
        side = side[twin[side] >= 0]
        if len(side) == 0 or it == ISLAND_PASSES:
            break
        a_c, b_c = piece_cell[side], piece_cell[twin[side]]
        ncell = int(cell_of_sp.max()) + 1
        g2 = sp.coo_matrix((np.ones(len(a_c)), (a_c, b_c)), shape=(ncell, ncell))
        _, relabel = connected_components(g2, directed=False)
        cell_of_sp = relabel[cell_of_sp].astype(np.int64)
        merged_islands += len(np.unique(b_c))
    # renumber cells over existing sub-polygons
    ex = np.flatnonzero(exists)
    _, cell_of_ex = np.unique(cell_of_sp[ex], return_inverse=True)
    dense = np.full(int(cell_of_sp.max()) + 1, -1, dtype=np.int64)
    dense[cell_of_sp[ex]] = cell_of_ex
    nc = int(cell_of_ex.max()) + 1 if len(ex) else 0
    cell_area = np.bincount(cell_of_ex, weights=area_sp[ex], minlength=nc)
    piece_cell = dense[piece_cell]
    loop_cell = dense[loop_cell]
    ps, pe, pf, puid, pkind, piece_cell = (x[kept] for x in (ps, pe, pf, puid, pkind, piece_cell))
    remap = np.full(len(keep), -1, dtype=np.int64)
    remap[kept] = np.arange(len(kept))
    lp = remap[lp]
    # corners: grid points, junctions, sharp boundary vertices
    is_corner = np.zeros(npts, dtype=bool)
    vint = np.zeros(n, dtype=bool)
    both_int = np.all(uvs == np.rint(uvs), axis=2)
    vint[F[both_int]] = True
    is_corner[:n] = vint
    is_corner[n:n + nbp] = bp_kind == 3
    is_corner[n + nbp:] = ~np.isnan(gp_xyz[:, 0])
    wdeg = np.where(pkind == _EDGE_BOUNDARY, 1.0, 0.5)
    deg = np.bincount(ps, weights=wdeg, minlength=npts) + np.bincount(pe, weights=wdeg, minlength=npts)
    is_corner |= deg >= 3 - 1e-9
    # sharp boundary vertices: turning angle at boundary vertices from the boundary pieces' faces
    bnd_side = np.flatnonzero(mode[side_flat] == 2)
    if len(bnd_side):
        angle_sum = 2 * np.pi - vertex_angle_defects(V, F)
        bverts = np.unique(np.concatenate([F[bnd_side // 3, bnd_side % 3],
                                           F[bnd_side // 3, (bnd_side % 3 + 1) % 3]]))
        turn = np.abs(np.pi - angle_sum[bverts])
        is_corner[bverts[turn > np.deg2rad(boundary_corner_deg)]] = True
    errors = {"lines_not_two_points": int(bad_lines), "non_seamless_edges": n_bad,
              "open_loops": int(np.count_nonzero(~lclosed)), "folded_faces": int(folded),
              "max_seam_mismatch": max_mis, "merged_islands": int(merged_islands)}
    if any(errors[k] for k in ("lines_not_two_points", "non_seamless_edges", "open_loops")):
        logger.warning("extraction: %s", errors)
    return IsoCells(point_xyz=xyz, point_is_corner=is_corner, subpoly_face=face_of_sp[ex],
                    subpoly_cell=cell_of_ex, subpoly_area=area_sp[ex], cell_area=cell_area,
                    piece_start=ps, piece_end=pe, piece_cell=piece_cell, piece_face=pf,
                    piece_uid=puid, piece_kind=pkind, loop_offsets=loff, loop_pieces=lp,
                    loop_cell=loop_cell, loop_closed=lclosed, loop_main=main, errors=errors)
