"""Conforming tetrahedra of a union of capsules and spheres, by isosurface stuffing.

The printable solid of the ``truss`` method is a union of member cylinders (radius ``r_e``) and
node spheres (radius ``R_n``, by default the largest radius of the members at the node, so the
union is exactly a union of capsules). A general tetrahedralizer (fTetWild) needs more than ten
minutes on such unions; this module meshes the signed distance field directly with a simplified
isosurface stuffing (F. Labelle and J. R. Shewchuk, "Isosurface stuffing: fast tetrahedral meshes
with good dihedral angles", ACM Trans. Graph. 26(3), 2007). Written here from the paper's idea;
the background lattice, the snapping rule and the stencils differ from the paper's:

1. **Distance.** ``phi(x) = min(min_e |x - seg_e| - r_e, min_n |x - n| - R_n)``, negative inside,
   is evaluated at the nodes of a uniform grid of spacing ``h``. The capsules are bucketed into
   blocks of ``BUCKET_CELLS^3`` grid cells (each capsule into every block it comes within
   ``BAND_CELLS * h`` of), so a node only visits the few capsules near it; nodes near no capsule
   get ``+FAR``. ``phi`` is exact wherever ``|phi| < BAND_CELLS * h``, which covers every query
   below.
2. **Background mesh.** Every cube of the grid is split into six tetrahedra around its main
   diagonal (Kuhn / Freudenthal split, the same diagonal direction in every cube, so the split
   is conforming). Its edges run along the seven directions ``(dx, dy, dz) in {0, 1}^3 \\ 0``;
   an edge is named by its lower node and direction. Only cubes with a corner inside are visited.
3. **Cut points.** On every edge whose ends have strictly opposite signs the root of ``phi`` is
   found by a few Illinois (regula falsi) steps, so cut points lie on the true surface.
4. **Snapping.** A grid node closer than ``snap`` times the edge length to a cut point on one
   of its edges is *violated*: it is projected onto the surface (``x <- x - phi grad phi`` with
   the gradient of the nearest capsule, repeated a few times at concave creases) and its
   ``phi`` set to 0; the cut points on its edges are discarded. Afterwards every remaining cut
   point is at least ``snap`` edge lengths from both ends, which keeps the stencils below from
   producing slivers.
5. **Stencils.** Each background tet is kept whole when no vertex is outside, dropped when none is
   inside (a tet with all four vertices on the surface is kept when its centroid is inside), and
   otherwise clipped to its ``phi <= 0`` part: one vertex inside gives one tet, two inside with
   one on the surface a pyramid (two tets), two inside a wedge and three inside a truncated tet
   (both prisms, three tets). The quadrilateral faces that lie on background faces are split by
   their shorter diagonal, computed from the quad's own points in an order fixed by their global
   ids, so the two tets that share a background face split it alike and the mesh is conforming.
   A wedge's fourth quad (the cut face) is free and always chosen so that the prism splits into
   three tets; a truncated tet whose three diagonals run cyclically gets a Steiner point at its
   centroid (eight tets).

6. **Clean-up.** Pieces are oriented on the unsnapped geometry, where each one is a true
   subdivision of its background tet; one that snapping made non-positive would be an inversion
   and is dropped (counted in ``CapsuleMesh.inverted``; none occurred in the tests). Unused
   points are dropped. Where two surface sheets pass closer than the grid resolves (the narrow
   wedge between members near a joint), the two sides may share a boundary vertex or edge
   without sharing a face (a pinch), or a vertex may sit beside a tunnel narrower than a cell
   where the crease between two members ends: pinched vertices are split and nudged apart
   (``PINCH_NUDGE``), tunnels capped with a few tets (``TUNNEL_MAX_LOOP``). The boundary is then
   a closed 2-manifold of the union's topology in every case tried (tests/test_capsule_tets.py,
   about 300 random stars of 2 - 6 members and 32 jittered frames).

Interior cubes give tets of quality ``6 sqrt(2) V / l_rms^3 = 0.657`` (:func:`tet_quality`);
clipped and snapped ones near the surface are worse but bounded by the snapping: minimum 0.06 -
0.12, 1st percentile about 0.25 on the capsules and lattices tried. The surface vertices lie on the true
surface, so the polyhedron is inscribed and its volume low by O(h^2): -4 to -10 % at the
default ``h = r / 1.5``, about -2 % at ``h = r / 3``. The tet count is about ``1.3 * 6 V / h^3``
at the default spacing (``V`` the solid's volume; the clipped pieces add the 1.3).

Kernels are numba-compiled (``cache=True``); the first call of a fresh install compiles them in
about 15 s.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numba import njit, prange
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from stressform.errors import InputError
from stressform.geometry.topology import (
    TET_FACES,
    boundary_loops,
    tet_boundary_faces,
    tet_signed_volumes,
)
from stressform.geometry.tubes import largest_member_radius

__all__ = ["MAX_GRID_CELLS", "CapsuleMesh", "capsule_union_tets", "tet_quality"]

#: Largest number of background cubes (``nx * ny * nz``) of the grid. Memory is dominated by
#: ``phi`` and the nearest capsule per grid node (12 bytes a node, about 400 MB at the limit).
MAX_GRID_CELLS = 30_000_000

#: Default spacing is the smallest member radius over this: three cells across the thinnest
#: member, whose inscribed ball of radius 1.5 h then always holds grid nodes (a cube's
#: circumradius is 0.87 h).
DEFAULT_SPACING_DIVISOR = 1.5

#: Default snap fraction: a node closer than this fraction of an edge to a cut point moves onto
#: the surface. Labelle & Shewchuk use 0.25 / 0.41 on long / short BCC edges; on capsules and
#: lattices 0.3 - 0.35 gave the best minimum quality of 0.2 .. 0.45 tried (smaller values also
#: give more tets: +30 % at 0.2).
DEFAULT_SNAP = 0.3

#: ``phi`` is exact within this many spacings of the surface (every query lies within one
#: body diagonal, sqrt(3) h, of it); grid nodes farther from every capsule get ``FAR``.
BAND_CELLS = 2.0

#: Grid cells per side of the blocks the capsules are bucketed into.
BUCKET_CELLS = 4

#: Distance given to points that are near no capsule.
FAR = 1.0e30

#: Illinois steps for a cut point, and the tolerance on ``|phi|`` (relative to ``h``) that ends
#: them early; 1e-9 h is far below any printable feature.
ROOT_ITERATIONS = 12
ROOT_RTOL = 1.0e-9

#: Projection steps when snapping a node (one suffices except at concave creases between
#: capsules, where the projection onto the nearest capsule lands inside another).
SNAP_ITERATIONS = 6

#: A background tet with all four corners snapped onto the surface is kept only when its
#: centroid is inside and its quality (``6 sqrt(2) V / l_rms^3``) is at least this; below it
#: the tet is a flat sliver lying in the surface, whose removal changes the volume by less than
#: ``0.1 h^3 / 6`` each.
SURFACE_TET_MIN_QUALITY = 0.1

#: Pinches: where two surface sheets pass closer than the grid resolves (the narrow wedge
#: between members near a joint), the tets of both sides may share a boundary vertex or edge
#: without sharing a face. Such a vertex is split, one copy per face-connected group of its tets,
#: and each copy moved this fraction of ``h`` towards its group (so the sheets separate as the
#: true surface does; the move is halved up to ``PINCH_TRIES`` times while it would invert a tet).
PINCH_NUDGE = 0.02
PINCH_TRIES = 4

#: A boundary vertex whose tets are face-connected but whose link is an annulus sits beside a
#: tunnel narrower than the grid (seen where the crease between two members ends). One of the
#: link's two boundary loops (of at most ``TUNNEL_MAX_LOOP`` vertices; the shorter first) is
#: capped with tets from the vertex, a fan over the loop from its best apex, provided every new
#: tet has at least ``TUNNEL_MIN_QUALITY`` and lies on the empty side of the faces it shares
#: with the mesh. Splitting and capping alternate at most ``PINCH_ROUNDS`` times.
TUNNEL_MAX_LOOP = 6
TUNNEL_MIN_QUALITY = 0.05
PINCH_ROUNDS = 3

#: Cubes per chunk of the parallel stencil loop (one set of scratch buffers per chunk).
CUBE_CHUNK = 4096

# Kuhn split of the unit cube: corner code c = x + 2 y + 4 z; tet = path 0 -> e_a -> e_a + e_b -> 7.
_KUHN = np.array([[0, 1 << a, (1 << a) | (1 << b), 7]
                  for a, b in ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))], dtype=np.int64)

# Index 0..5 of the local edge between local corners i != j of a tet.
_LOCAL_EDGE = np.array([[-1, 0, 1, 2], [0, -1, 3, 4], [1, 3, -1, 5], [2, 4, 5, -1]], dtype=np.int64)

# Local vertex ids inside a stencil: corners 0..3, the cut point of local edge k at 4 + k, and
# the Steiner point at 10.
_STEINER = 10


@dataclass
class CapsuleMesh:
    """Tetrahedral mesh of a capsule union.

    Attributes
    ----------
    points : (p, 3) float64
        Vertex positions (unit of the input).
    tets : (t, 4) int64
        Positively oriented tetrahedra (``(x1 - x0) x (x2 - x0) . (x3 - x0) > 0``).
    boundary : (b, 3) int64
        Faces used by exactly one tet, counter-clockwise seen from outside.
    spacing : float
        Background grid spacing ``h``.
    volume : float
        Sum of the tet volumes (unit^3).
    sdf_volume_estimate : float or None
        ``h^3 sum clip(1/2 - phi / h, 0, 1)`` over the grid nodes: an independent, smeared
        estimate of the enclosed volume from the distance samples alone.
    time_s : float
        Wall time of the call.
    inverted : int
        Pieces that snapping turned non-positive and that were dropped (0 in all tests).
    steiner : int
        Steiner points inserted in truncated tets with cyclic diagonals.
    pinches : int
        Vertices added by splitting pinched boundary vertices (see ``PINCH_NUDGE``).
    tunnel_tets : int
        Tets added to cap tunnels narrower than the grid (see ``TUNNEL_MAX_LOOP``).
    """

    points: np.ndarray
    tets: np.ndarray
    boundary: np.ndarray
    spacing: float
    volume: float
    sdf_volume_estimate: float | None
    time_s: float
    inverted: int = 0
    steiner: int = 0
    pinches: int = 0
    tunnel_tets: int = 0


# ----------------------------------------------------------------------------------------------
# Input
# ----------------------------------------------------------------------------------------------

def _check_input(nodes, edges, radii, node_radius, spacing, snap):
    nodes = np.asarray(nodes, dtype=np.float64)
    if nodes.ndim != 2 or nodes.shape[1] != 3:
        raise InputError(f"capsule nodes must have shape (k, 3), got {nodes.shape}")
    edges = np.asarray(edges)
    if edges.size == 0:
        edges = edges.reshape(0, 2)
    if edges.ndim != 2 or edges.shape[1] != 2 or not (edges.size == 0 or np.issubdtype(edges.dtype, np.integer)):
        raise InputError(f"capsule edges must be integers of shape (e, 2), got {edges.dtype} {edges.shape}")
    edges = edges.astype(np.int64)
    if edges.size and (edges.min() < 0 or edges.max() >= len(nodes)):
        raise InputError(f"capsule edges refer to nodes outside 0..{len(nodes) - 1}")
    if not np.all(np.isfinite(nodes)):
        raise InputError("capsule nodes must be finite")
    radii = np.asarray(radii, dtype=np.float64)
    if radii.shape != (len(edges),):
        raise InputError(f"capsule radii must have shape ({len(edges)},), got {radii.shape}")
    if not np.all(np.isfinite(radii) & (radii > 0)):
        bad = int(np.flatnonzero(~(np.isfinite(radii) & (radii > 0)))[0])
        raise InputError(f"capsule member {bad} has radius {radii[bad]!r}: radii must be finite and > 0")
    if node_radius is None:
        node_radius = largest_member_radius(len(nodes), edges, radii)
    else:
        node_radius = np.asarray(node_radius, dtype=np.float64)
        if node_radius.shape != (len(nodes),):
            raise InputError(f"node_radius must have shape ({len(nodes)},), got {node_radius.shape}")
        if not np.all(np.isfinite(node_radius) & (node_radius >= 0)):
            raise InputError("node_radius must be finite and >= 0")
    if len(edges) == 0 and not np.any(node_radius > 0):
        raise InputError("capsule union is empty: give at least one member or one node sphere")
    if spacing is None:
        spacing = float(np.min(radii) if len(radii) else np.min(node_radius[node_radius > 0])) / DEFAULT_SPACING_DIVISOR
    spacing = float(spacing)
    if not (np.isfinite(spacing) and spacing > 0):
        raise InputError(f"capsule mesh spacing must be finite and > 0, got {spacing!r}")
    snap = float(snap)
    if not (0.0 < snap < 0.5):
        raise InputError(f"capsule mesh snap must lie in (0, 0.5), got {snap!r}")
    return nodes, edges, radii, node_radius, spacing, snap


def _primitives(nodes, edges, radii, node_radius) -> np.ndarray:
    """Capsules ``(m, 7)``: ``ax, ay, az, bx, by, bz, r``; a sphere has ``a = b``."""
    members = np.column_stack([nodes[edges[:, 0]], nodes[edges[:, 1]], radii])
    with_sphere = np.flatnonzero(node_radius > 0)
    spheres = np.column_stack([nodes[with_sphere], nodes[with_sphere], node_radius[with_sphere]])
    return np.ascontiguousarray(np.concatenate([members, spheres]).reshape(-1, 7))


# ----------------------------------------------------------------------------------------------
# Distance field
# ----------------------------------------------------------------------------------------------

@njit(cache=True)
def _capsule_distance(x, y, z, prims, p):
    """Signed distance of ``(x, y, z)`` to capsule ``p``."""
    ax, ay, az = prims[p, 0], prims[p, 1], prims[p, 2]
    dx, dy, dz = prims[p, 3] - ax, prims[p, 4] - ay, prims[p, 5] - az
    ll = dx * dx + dy * dy + dz * dz
    t = 0.0
    if ll > 0.0:
        t = min(max(((x - ax) * dx + (y - ay) * dy + (z - az) * dz) / ll, 0.0), 1.0)
    ex, ey, ez = x - ax - t * dx, y - ay - t * dy, z - az - t * dz
    return np.sqrt(ex * ex + ey * ey + ez * ez) - prims[p, 6]


@njit(cache=True)
def _bucket_pass(prims, origin, size, nb, band, start, fill, items, count_only):
    """One pass over the (capsule, bucket) pairs: count them into ``start[c + 1]`` or store them."""
    half_diag = 0.5 * np.sqrt(3.0) * size
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    for p in range(prims.shape[0]):
        reach = prims[p, 6] + band + half_diag
        for a in range(3):
            lo[a] = max(np.int64(np.floor((min(prims[p, a], prims[p, 3 + a]) - reach - origin[a]) / size)), 0)
            hi[a] = min(np.int64(np.floor((max(prims[p, a], prims[p, 3 + a]) + reach - origin[a]) / size)),
                        nb[a] - 1)
        for k in range(lo[2], hi[2] + 1):
            for j in range(lo[1], hi[1] + 1):
                for i in range(lo[0], hi[0] + 1):
                    cx = origin[0] + (i + 0.5) * size
                    cy = origin[1] + (j + 0.5) * size
                    cz = origin[2] + (k + 0.5) * size
                    if _capsule_distance(cx, cy, cz, prims, p) > band + half_diag:
                        continue
                    c = i + nb[0] * (j + nb[1] * k)
                    if count_only:
                        start[c + 1] += 1
                    else:
                        items[fill[c]] = p
                        fill[c] += 1


@njit(cache=True)
def _build_buckets(prims, origin, size, nb, band):
    """CSR ``start, items`` of the capsules within ``band`` of each bucket (box of side ``size``).

    A capsule is stored in a bucket when its distance from the bucket's centre is at most
    ``band`` plus the bucket's half diagonal, so every capsule with ``phi < band`` somewhere in
    the bucket is there.
    """
    n_buckets = nb[0] * nb[1] * nb[2]
    start = np.zeros(n_buckets + 1, dtype=np.int64)
    items = np.empty(0, dtype=np.int32)
    _bucket_pass(prims, origin, size, nb, band, start, start, items, True)
    for c in range(n_buckets):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    items = np.empty(start[n_buckets], dtype=np.int32)
    _bucket_pass(prims, origin, size, nb, band, start, fill, items, False)
    return start, items


@njit(cache=True)
def _phi_point(x, y, z, prims, origin, size, nb, start, items):
    """``phi`` at a point and the nearest capsule (-1 and ``FAR`` when none is near)."""
    i = np.int64(np.floor((x - origin[0]) / size))
    j = np.int64(np.floor((y - origin[1]) / size))
    k = np.int64(np.floor((z - origin[2]) / size))
    best = FAR
    arg = -1
    if i < 0 or j < 0 or k < 0 or i >= nb[0] or j >= nb[1] or k >= nb[2]:
        return best, arg
    c = i + nb[0] * (j + nb[1] * k)
    for q in range(start[c], start[c + 1]):
        p = items[q]
        d = _capsule_distance(x, y, z, prims, p)
        if d < best:
            best = d
            arg = p
    return best, arg


@njit(cache=True, parallel=True)
def _phi_grid(prims, origin, h, dims, bucket_cells, nb, start, items):
    """``phi (N,)`` and nearest capsule ``(N,) int32`` at the grid nodes (``dims`` nodes a side)."""
    sx, sy, sz = dims[0], dims[1], dims[2]
    phi = np.empty(sx * sy * sz)
    arg = np.empty(sx * sy * sz, dtype=np.int32)
    for k in prange(sz):
        z = origin[2] + k * h
        for j in range(sy):
            y = origin[1] + j * h
            for i in range(sx):
                x = origin[0] + i * h
                c = i // bucket_cells + nb[0] * (j // bucket_cells + nb[1] * (k // bucket_cells))
                best = FAR
                best_p = -1
                for q in range(start[c], start[c + 1]):
                    p = items[q]
                    d = _capsule_distance(x, y, z, prims, p)
                    if d < best:
                        best = d
                        best_p = p
                v = i + sx * (j + sy * k)
                phi[v] = best
                arg[v] = best_p
    return phi, arg


# ----------------------------------------------------------------------------------------------
# Cut points and snapping
# ----------------------------------------------------------------------------------------------

@njit(cache=True)
def _dir_offset(d, sx, sy):
    """Node-id offset of direction code ``d`` (bits x, y, z)."""
    return (d & 1) + sx * ((d >> 1) & 1) + sx * sy * ((d >> 2) & 1)


@njit(cache=True, parallel=True)
def _crossing_pass(phi, dims, counts, out, count_only):
    """Count the crossing edges of each z layer into ``counts[k + 1]``, or store their ids."""
    sx, sy, sz = dims[0], dims[1], dims[2]
    for k in prange(sz):
        base = counts[k]
        n = 0
        for j in range(sy):
            for i in range(sx):
                v = i + sx * (j + sy * k)
                fv = phi[v]
                if fv == 0.0 or fv >= FAR:
                    continue
                for d in range(1, 8):
                    if (i + (d & 1) >= sx) or (j + ((d >> 1) & 1) >= sy) or (k + ((d >> 2) & 1) >= sz):
                        continue
                    fu = phi[v + _dir_offset(d, sx, sy)]
                    if (fv < 0.0 and fu > 0.0) or (fv > 0.0 and fu < 0.0):
                        if not count_only:
                            out[base + n] = 7 * v + d - 1
                        n += 1
        if count_only:
            counts[k + 1] = n


def _crossing_edges(phi, dims):
    """Sorted ids ``7 v + d - 1`` of the grid edges whose ends have strictly opposite signs
    (``v`` the lower node, ``d`` the direction code)."""
    counts = np.zeros(int(dims[2]) + 1, dtype=np.int64)
    _crossing_pass(phi, dims, counts, np.empty(0, dtype=np.int64), True)
    counts = np.cumsum(counts)
    out = np.empty(int(counts[-1]), dtype=np.int64)
    _crossing_pass(phi, dims, counts, out, False)
    return out


@njit(cache=True)
def _node_xyz(v, origin, h, sx, sy):
    i = v % sx
    j = (v // sx) % sy
    k = v // (sx * sy)
    return origin[0] + i * h, origin[1] + j * h, origin[2] + k * h


@njit(cache=True, parallel=True)
def _cut_roots_points(A, B, fa_all, fb_all, prims, h, origin, size, nb, start, items):
    """Root ``t (c,)`` of ``phi`` on each crossing edge ``A -> B`` (``(c, 3)`` ends of signs
    ``fa, fb``), as a fraction from ``A``; ``h`` scales the tolerance ``ROOT_RTOL h``."""
    t_out = np.empty(A.shape[0])
    tol = ROOT_RTOL * h
    for c in prange(A.shape[0]):
        x0, y0, z0 = A[c, 0], A[c, 1], A[c, 2]
        ex, ey, ez = B[c, 0] - x0, B[c, 1] - y0, B[c, 2] - z0
        ta, tb = 0.0, 1.0
        fa, fb = fa_all[c], fb_all[c]
        t = fa / (fa - fb)
        side = 0
        for _ in range(ROOT_ITERATIONS):
            ft, _p = _phi_point(x0 + t * ex, y0 + t * ey, z0 + t * ez, prims, origin, size, nb, start, items)
            if abs(ft) <= tol:
                break
            if (ft < 0.0) == (fa < 0.0):
                ta, fa = t, ft
                if side == -1:
                    fb *= 0.5
                side = -1
            else:
                tb, fb = t, ft
                if side == 1:
                    fa *= 0.5
                side = 1
            t = (ta * fb - tb * fa) / (fb - fa)
        t_out[c] = t
    return t_out


def _cut_roots(cuts, phi, prims, origin, h, dims, size, nb, start, items):
    """Root ``t (c,)`` of ``phi`` on each crossing grid edge, as a fraction from its lower node."""
    sx, sy = int(dims[0]), int(dims[1])
    v = cuts // 7
    d = cuts % 7 + 1
    u = v + (d & 1) + sx * ((d >> 1) & 1) + sx * sy * ((d >> 2) & 1)
    return _cut_roots_points(_grid_points(v, origin, h, sx, sy), _grid_points(u, origin, h, sx, sy),
                             phi[v], phi[u], prims, h, origin, size, nb, start, items)


@njit(cache=True, parallel=True)
def _snap_points(X, phi, arg, prims, h, origin, size, nb, start, items):
    """Positions ``(s, 3)`` of the points ``X (s, 3)`` (distance ``phi``, nearest capsule ``arg``)
    projected onto the surface; ``h`` scales the tolerance ``ROOT_RTOL h``."""
    out = np.empty((X.shape[0], 3))
    tol = ROOT_RTOL * h
    for s in prange(X.shape[0]):
        x, y, z = X[s, 0], X[s, 1], X[s, 2]
        f, p = phi[s], arg[s]
        for _ in range(SNAP_ITERATIONS):
            if abs(f) <= tol or p < 0:
                break
            ax, ay, az = prims[p, 0], prims[p, 1], prims[p, 2]
            dx, dy, dz = prims[p, 3] - ax, prims[p, 4] - ay, prims[p, 5] - az
            ll = dx * dx + dy * dy + dz * dz
            t = 0.0
            if ll > 0.0:
                t = min(max(((x - ax) * dx + (y - ay) * dy + (z - az) * dz) / ll, 0.0), 1.0)
            qx, qy, qz = ax + t * dx, ay + t * dy, az + t * dz
            rx, ry, rz = x - qx, y - qy, z - qz
            n = np.sqrt(rx * rx + ry * ry + rz * rz)
            if n == 0.0:
                break
            scale = prims[p, 6] / n
            x, y, z = qx + rx * scale, qy + ry * scale, qz + rz * scale
            f, p = _phi_point(x, y, z, prims, origin, size, nb, start, items)
        out[s, 0] = x
        out[s, 1] = y
        out[s, 2] = z
    return out


def _snap_nodes(snapped, phi, arg, prims, origin, h, dims, size, nb, start, items):
    """Positions ``(s, 3)`` of the snapped grid nodes, projected onto the surface."""
    X = _grid_points(snapped, origin, h, int(dims[0]), int(dims[1]))
    return _snap_points(X, phi[snapped], arg[snapped], prims, h, origin, size, nb, start, items)


# ----------------------------------------------------------------------------------------------
# Stencils
# ----------------------------------------------------------------------------------------------

@njit(cache=True)
def _uses_first(ga, gb, pos, la, lb, lca, lcb):
    """Whether the quad ``a, b, cut(b), cut(a)`` on a background face takes diagonal a - cut(b).

    ``a, b`` are the inside grid vertices (global ids ``ga != gb``), ``cut(a), cut(b)`` the cut
    points on their edges towards the outside vertex; ``l*`` are local ids into ``pos``. The
    shorter diagonal wins (ties: the one through the smaller id), computed in the order of the
    global ids so that both tets sharing the face get bitwise the same answer.
    """
    if ga < gb:
        lo, hi, clo, chi = la, lb, lca, lcb
    else:
        lo, hi, clo, chi = lb, la, lcb, lca
    d1 = 0.0
    d2 = 0.0
    for a in range(3):
        e1 = pos[chi, a] - pos[lo, a]
        e2 = pos[clo, a] - pos[hi, a]
        d1 += e1 * e1
        d2 += e2 * e2
    use_lo = d1 <= d2
    return use_lo == (ga < gb)


@njit(cache=True)
def _put(pieces, n, a, b, c, d):
    pieces[n, 0] = a
    pieces[n, 1] = b
    pieces[n, 2] = c
    pieces[n, 3] = d
    return n + 1


@njit(cache=True)
def _prism(v, w, bits, pos, pieces, n):
    """Split the prism ``v0 v1 v2 / w0 w1 w2`` (lateral edges ``vi - wi``) into tets.

    Quad ``i`` (between ``vi`` and ``v(i+1)``) has diagonal ``vi - w(i+1)`` when ``bits[i] == 0``
    and ``v(i+1) - wi`` otherwise. Returns the new count and whether a Steiner point was used.
    """
    if bits[0] == bits[1] and bits[1] == bits[2]:
        for a in range(3):
            pos[_STEINER, a] = (pos[v[0], a] + pos[v[1], a] + pos[v[2], a]
                                + pos[w[0], a] + pos[w[1], a] + pos[w[2], a]) / 6.0
        s = _STEINER
        n = _put(pieces, n, s, v[0], v[1], v[2])
        n = _put(pieces, n, s, w[0], w[1], w[2])
        for i in range(3):
            j = (i + 1) % 3
            if bits[i] == 0:
                n = _put(pieces, n, s, v[i], v[j], w[j])
                n = _put(pieces, n, s, v[i], w[j], w[i])
            else:
                n = _put(pieces, n, s, v[i], v[j], w[i])
                n = _put(pieces, n, s, v[j], w[j], w[i])
        return n, True
    k = 0
    for i in range(3):
        if bits[i] == 0 and bits[(i + 2) % 3] == 1:
            k = i
            break
    k1, k2 = (k + 1) % 3, (k + 2) % 3
    n = _put(pieces, n, v[k], w[0], w[1], w[2])
    if bits[k1] == 0:
        n = _put(pieces, n, v[k], v[k1], v[k2], w[k2])
        n = _put(pieces, n, v[k], v[k1], w[k2], w[k1])
    else:
        n = _put(pieces, n, v[k], v[k1], v[k2], w[k1])
        n = _put(pieces, n, v[k], v[k2], w[k2], w[k1])
    return n, False


@njit(cache=True)
def _stencil(s, gid, pos, pieces):
    """Pieces (local ids, up to 8) of the ``phi <= 0`` part of one background tet.

    ``s (4,)`` signs of the corners (-1, 0, +1); ``gid, pos`` global ids and positions of the
    local vertices (corners and the cut points of crossing edges). Returns the number of pieces,
    whether a Steiner point was used and whether the tet has all corners on the surface (kept
    only if its centroid turns out inside).
    """
    m = np.empty(4, dtype=np.int64)
    z = np.empty(4, dtype=np.int64)
    p = np.empty(4, dtype=np.int64)
    nm = nz = npl = 0
    for i in range(4):
        if s[i] < 0:
            m[nm] = i
            nm += 1
        elif s[i] == 0:
            z[nz] = i
            nz += 1
        else:
            p[npl] = i
            npl += 1
    if npl == 0:
        _put(pieces, 0, 0, 1, 2, 3)
        return 1, False, nm == 0
    if nm == 0:
        return 0, False, False
    if nm == 1:
        a = m[0]
        if npl == 3:
            _put(pieces, 0, a, 4 + _LOCAL_EDGE[a, p[0]], 4 + _LOCAL_EDGE[a, p[1]], 4 + _LOCAL_EDGE[a, p[2]])
        elif npl == 2:
            _put(pieces, 0, a, z[0], 4 + _LOCAL_EDGE[a, p[0]], 4 + _LOCAL_EDGE[a, p[1]])
        else:
            _put(pieces, 0, a, z[0], z[1], 4 + _LOCAL_EDGE[a, p[0]])
        return 1, False, False
    v = np.empty(3, dtype=np.int64)
    w = np.empty(3, dtype=np.int64)
    bits = np.empty(3, dtype=np.int64)
    if nm == 2:
        a, b = m[0], m[1]
        if npl == 1:                                  # pyramid: apex on the surface
            q = p[0]
            ca, cb = 4 + _LOCAL_EDGE[a, q], 4 + _LOCAL_EDGE[b, q]
            if _uses_first(gid[a], gid[b], pos, a, b, ca, cb):
                _put(pieces, 0, z[0], a, b, cb)
                _put(pieces, 1, z[0], a, cb, ca)
            else:
                _put(pieces, 0, z[0], a, b, ca)
                _put(pieces, 1, z[0], b, cb, ca)
            return 2, False, False
        c, d = p[0], p[1]                            # wedge
        v[0], v[1], v[2] = a, 4 + _LOCAL_EDGE[a, c], 4 + _LOCAL_EDGE[a, d]
        w[0], w[1], w[2] = b, 4 + _LOCAL_EDGE[b, c], 4 + _LOCAL_EDGE[b, d]
        bits[0] = 0 if _uses_first(gid[a], gid[b], pos, a, b, v[1], w[1]) else 1
        bits[2] = 1 if _uses_first(gid[a], gid[b], pos, a, b, v[2], w[2]) else 0
        if bits[0] == bits[2]:
            bits[1] = 1 - bits[0]
        else:                                        # free cut face: the shorter diagonal
            d1 = 0.0
            d2 = 0.0
            for k in range(3):
                e1 = pos[w[2], k] - pos[v[1], k]
                e2 = pos[w[1], k] - pos[v[2], k]
                d1 += e1 * e1
                d2 += e2 * e2
            bits[1] = 0 if d1 <= d2 else 1
        n, st = _prism(v, w, bits, pos, pieces, 0)
        return n, st, False
    d = p[0]                                          # truncated tet
    for i in range(3):
        v[i] = m[i]
        w[i] = 4 + _LOCAL_EDGE[m[i], d]
    for i in range(3):
        j = (i + 1) % 3
        bits[i] = 0 if _uses_first(gid[v[i]], gid[v[j]], pos, v[i], v[j], w[i], w[j]) else 1
    n, st = _prism(v, w, bits, pos, pieces, 0)
    return n, st, False


@njit(cache=True)
def _cube_tet(cube, kt, phi, cuts, t_cut, origin, h, dims, n_nodes, s, gid, pos):
    """Fill signs, global ids and unsnapped positions of background tet ``kt`` of ``cube``."""
    sx, sy = dims[0], dims[1]
    for c in range(4):
        code = _KUHN[kt, c]
        g = cube + _dir_offset(code, sx, sy)
        gid[c] = g
        f = phi[g]
        s[c] = -1 if f < 0.0 else (1 if f > 0.0 else 0)
        x, y, z = _node_xyz(g, origin, h, sx, sy)
        pos[c, 0], pos[c, 1], pos[c, 2] = x, y, z
    for a in range(4):
        for b in range(a + 1, 4):
            if s[a] * s[b] >= 0:
                continue
            ca, cb = _KUHN[kt, a], _KUHN[kt, b]   # path corners: ca is a subset of cb
            d = ca ^ cb
            lo = a if (ca & cb) == ca else b
            hi = b if lo == a else a
            eid = 7 * gid[lo] + d - 1
            r = np.searchsorted(cuts, eid)
            t = t_cut[r]
            loc = 4 + _LOCAL_EDGE[a, b]
            gid[loc] = n_nodes + eid
            for k in range(3):
                pos[loc, k] = pos[lo, k] + t * (pos[hi, k] - pos[lo, k])



@njit(cache=True)
def _orient(pieces, k, pos):
    """Swap two corners of piece ``k`` when its volume at ``pos`` is negative."""
    a, b, c, d = pieces[k, 0], pieces[k, 1], pieces[k, 2], pieces[k, 3]
    ux, uy, uz = pos[b, 0] - pos[a, 0], pos[b, 1] - pos[a, 1], pos[b, 2] - pos[a, 2]
    vx, vy, vz = pos[c, 0] - pos[a, 0], pos[c, 1] - pos[a, 1], pos[c, 2] - pos[a, 2]
    wx, wy, wz = pos[d, 0] - pos[a, 0], pos[d, 1] - pos[a, 1], pos[d, 2] - pos[a, 2]
    det = ux * (vy * wz - vz * wy) - uy * (vx * wz - vz * wx) + uz * (vx * wy - vy * wx)
    if det < 0.0:
        pieces[k, 2], pieces[k, 3] = d, c


@njit(cache=True, parallel=True)
def _stencil_counts(active, phi, cuts, t_cut, origin, h, dims, n_nodes):
    """Pieces and Steiner points ``(6 a,)`` of every background tet of the active cubes."""
    n_bg = 6 * active.size
    counts = np.zeros(n_bg, dtype=np.int64)
    steiner = np.zeros(n_bg, dtype=np.int64)
    n_chunks = (active.size + CUBE_CHUNK - 1) // CUBE_CHUNK
    for ch in prange(n_chunks):
        s, gid, pos, pieces = _scratch()
        for q in range(ch * CUBE_CHUNK, min((ch + 1) * CUBE_CHUNK, active.size)):
            for kt in range(6):
                _cube_tet(active[q], kt, phi, cuts, t_cut, origin, h, dims, n_nodes, s, gid, pos)
                n, st, _allzero = _stencil(s, gid, pos, pieces)
                counts[6 * q + kt] = n
                steiner[6 * q + kt] = 1 if st else 0
    return counts, steiner


@njit(cache=True, parallel=True)
def _stencil_fill(active, phi, cuts, t_cut, origin, h, dims, n_nodes, offsets, steiner_offsets,
                  steiner_base, tets, allzero, steiner_pos):
    """Write the pieces (global ids, positively oriented on the unsnapped geometry)."""
    n_chunks = (active.size + CUBE_CHUNK - 1) // CUBE_CHUNK
    for ch in prange(n_chunks):
        s, gid, pos, pieces = _scratch()
        for q in range(ch * CUBE_CHUNK, min((ch + 1) * CUBE_CHUNK, active.size)):
            for kt in range(6):
                b = 6 * q + kt
                if offsets[b + 1] == offsets[b]:
                    continue
                _cube_tet(active[q], kt, phi, cuts, t_cut, origin, h, dims, n_nodes, s, gid, pos)
                _emit_pieces(s, gid, pos, pieces, steiner_offsets[b], steiner_base, steiner_pos, offsets[b],
                             tets, allzero)


@njit(cache=True)
def _scratch():
    """Per-chunk buffers of the stencil loops: signs (4,), ids (11,), positions (11, 3) of a
    background tet's corners, cut points and Steiner point, and its pieces (8, 4)."""
    return (np.empty(4, dtype=np.int64), np.empty(11, dtype=np.int64), np.empty((11, 3)),
            np.empty((8, 4), dtype=np.int64))


def _piece_buffers(counts, steiner):
    """Offsets ``(b + 1,)`` of each background tet's pieces and Steiner points from their
    ``counts, steiner (b,)``, and the empty ``tets (t, 4)``, ``allzero (t,)``, ``steiner_pos (s, 3)``."""
    offsets = np.concatenate([[0], np.cumsum(counts)])
    steiner_offsets = np.concatenate([[0], np.cumsum(steiner)])
    n_pieces, n_steiner = int(offsets[-1]), int(steiner_offsets[-1])
    return (offsets, steiner_offsets, np.empty((n_pieces, 4), dtype=np.int64), np.empty(n_pieces, dtype=np.bool_),
            np.empty((n_steiner, 3)))


@njit(cache=True)
def _emit_pieces(s, gid, pos, pieces, si, steiner_base, steiner_pos, o, tets, allzero):
    """Write the stencil pieces of one background tet (signs ``s``, ids ``gid``, positions ``pos``)
    from row ``o`` of ``tets``, positively oriented; its Steiner point, if any, as number ``si``."""
    n, st, az = _stencil(s, gid, pos, pieces)
    if st:
        gid[_STEINER] = steiner_base + si
        for a in range(3):
            steiner_pos[si, a] = pos[_STEINER, a]
    for k in range(n):
        _orient(pieces, k, pos)
        for c in range(4):
            tets[o + k, c] = gid[pieces[k, c]]
        allzero[o + k] = az


# ----------------------------------------------------------------------------------------------
# Assembly
# ----------------------------------------------------------------------------------------------

@njit(cache=True, parallel=True)
def _phi_arg_points(P, prims, origin, size, nb, start, items):
    """``phi (n,)`` and the nearest capsule ``(n,) int64`` (-1 when none is near) at points ``P (n, 3)``."""
    out = np.empty(P.shape[0])
    arg = np.empty(P.shape[0], dtype=np.int64)
    for q in prange(P.shape[0]):
        out[q], arg[q] = _phi_point(P[q, 0], P[q, 1], P[q, 2], prims, origin, size, nb, start, items)
    return out, arg


def _phi_points(P, prims, origin, size, nb, start, items):
    return _phi_arg_points(P, prims, origin, size, nb, start, items)[0]


def tet_quality(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Shape quality ``6 sqrt(2) V / l_rms^3`` of each tet: 1 regular, 0 flat, negative inverted.

    Parameters
    ----------
    points : (p, 3) float64
    tets : (t, 4) int64

    Returns
    -------
    quality : (t,) float64
        ``l_rms`` is the root mean square of the six edge lengths; the Kuhn tets of the
        background grid score 0.657.
    """
    points = np.asarray(points, dtype=np.float64)
    tets = np.asarray(tets, dtype=np.int64)
    return _corner_quality(points[tets])


def _corner_quality(x: np.ndarray) -> np.ndarray:
    """:func:`tet_quality` of tets given by their corner positions ``x (t, 4, 3)``."""
    pairs = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
    l2 = sum(np.sum((x[:, i] - x[:, j]) ** 2, axis=1) for i, j in pairs) / 6.0
    vol6 = np.einsum("ij,ij->i", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), x[:, 3] - x[:, 0])
    return np.sqrt(2.0) * vol6 / np.maximum(l2, np.finfo(float).tiny) ** 1.5


def _grid_points(ids, origin, h, sx, sy):
    i = ids % sx
    j = (ids // sx) % sy
    k = ids // (sx * sy)
    return origin + h * np.column_stack([i, j, k]).astype(np.float64)


def _positions(ids, n_nodes, origin, h, dims, snapped, snapped_pos, cuts, t_cut, steiner_pos):
    """Positions ``(len(ids), 3)`` of global vertex ids (grid nodes, cut points, Steiner points)."""
    sx, sy = int(dims[0]), int(dims[1])
    out = np.empty((ids.size, 3))
    grid = ids < n_nodes
    g = ids[grid]
    out[grid] = _grid_points(g, origin, h, sx, sy)
    if snapped.size:
        r = np.minimum(np.searchsorted(snapped, g), snapped.size - 1)
        hit = snapped[r] == g
        sub = out[grid]
        sub[hit] = snapped_pos[r[hit]]
        out[grid] = sub
    cut = (ids >= n_nodes) & (ids < 8 * n_nodes)
    e = ids[cut] - n_nodes
    t = t_cut[np.searchsorted(cuts, e)]
    v = e // 7
    d = e % 7 + 1
    step = np.column_stack([d & 1, (d >> 1) & 1, (d >> 2) & 1]).astype(np.float64) * h
    out[cut] = _grid_points(v, origin, h, sx, sy) + t[:, None] * step
    st = ids >= 8 * n_nodes
    out[st] = steiner_pos[ids[st] - 8 * n_nodes]
    return out


def _pinched_vertices(boundary: np.ndarray, n_points: int) -> np.ndarray:
    """Sorted vertices of an oriented boundary surface that are not manifold: on an edge of more
    than two faces, or with several fans of faces (corners chained across their edges).

    Same answer as :func:`stressform.geometry.topology.non_manifold_vertices` for the closed,
    oriented surfaces made here, on 1-D integer keys only (about 4x faster on 0.4 M faces).
    """
    F = boundary
    m = len(F)
    a = F.ravel()                                   # half-edge 3 f + k runs F[f, k] -> F[f, k + 1]
    b = F[:, [1, 2, 0]].ravel()
    undirected = np.minimum(a, b) * n_points + np.maximum(a, b)
    _, inv, count = np.unique(undirected, return_inverse=True, return_counts=True)
    bad_edge = count[inv.ravel()] != 2
    bad = np.zeros(n_points, dtype=bool)
    bad[a[bad_edge]] = True
    bad[b[bad_edge]] = True
    key = a * n_points + b
    order = np.argsort(key)
    pos = np.minimum(np.searchsorted(key[order], b * n_points + a), len(order) - 1)
    twin = order[pos]
    ok = ~bad_edge & (key[twin] == b * n_points + a)
    # corner 3 f + k sits at a[3 f + k]; around that vertex it is chained to the corner of the
    # twin's face at the same vertex: the head of the twin half-edge, corner twin + 1 in its face
    here = np.flatnonzero(ok)
    there = 3 * (twin[here] // 3) + (twin[here] % 3 + 1) % 3
    graph = coo_matrix((np.ones(here.size), (here, there)), shape=(3 * m, 3 * m))
    labels = connected_components(graph, directed=False)[1]
    first = np.unique(labels, return_index=True)[1]
    fans = np.bincount(a[first], minlength=n_points)
    bad |= fans > 1
    return np.flatnonzero(bad)


def _star_groups(star: np.ndarray, w: int) -> np.ndarray:
    """Labels ``(s,)`` of the tets ``star (s, 4)`` around vertex ``w`` by groups connected through
    faces that contain ``w``."""
    others = np.sort(star[star != w].reshape(-1, 3), axis=1)
    pairs = np.concatenate([others[:, [0, 1]], others[:, [0, 2]], others[:, [1, 2]]])
    _, face = np.unique(pairs, axis=0, return_inverse=True)
    s = len(star)
    rows = np.tile(np.arange(s), 3)
    graph = coo_matrix((np.ones(rows.size), (rows, s + face.ravel())), shape=(s + face.max() + 1,) * 2)
    return connected_components(graph, directed=False)[1][:s]


def _split_pinches(points, tets, cand, h):
    """Split those of the pinched boundary vertices ``cand`` whose tets form several
    face-connected groups (see ``PINCH_NUDGE``); returns ``points, tets`` and the number of
    vertices added."""
    if not cand.size:
        return points, tets, 0
    rows = np.flatnonzero(np.isin(tets, cand).any(axis=1))
    sub = tets[rows]
    new_pos = []
    n_points = len(points)
    points = points.copy()
    for w in cand:
        r = np.flatnonzero((sub == w).any(axis=1))
        labels = _star_groups(sub[r], w)
        n_groups = labels.max() + 1
        if n_groups < 2:
            continue
        base = points[w].copy()
        for g in range(n_groups):
            mine = r[labels == g]
            vid = w if g == 0 else n_points + len(new_pos)
            if g > 0:
                sub[mine] = np.where(sub[mine] == w, vid, sub[mine])
                new_pos.append(base)
            corners = np.where((sub[mine] == vid)[..., None], base, _lookup(points, new_pos, n_points, sub[mine]))
            away = corners.reshape(-1, 3).mean(axis=0) - base
            away *= PINCH_NUDGE * h / max(np.linalg.norm(away), np.finfo(float).tiny)
            for _ in range(PINCH_TRIES):
                moved = np.where((sub[mine] == vid)[..., None], base + away, corners)
                v6 = np.einsum("ij,ij->i", np.cross(moved[:, 1] - moved[:, 0], moved[:, 2] - moved[:, 0]),
                               moved[:, 3] - moved[:, 0])
                if v6.min() > 0.0:
                    break
                away *= 0.5
            else:
                away[:] = 0.0
            if g == 0:
                points[w] = base + away
            else:
                new_pos[-1] = base + away
    tets = tets.copy()
    tets[rows] = sub
    if new_pos:
        points = np.concatenate([points, np.array(new_pos)])
    return points, tets, len(new_pos)


def _faces_ok(tets: np.ndarray, check: np.ndarray) -> bool:
    """Whether every face of the tets ``check (c, 4)`` is in at most two of ``tets (t, 4)`` (which
    include ``check`` and every tet sharing a face with one) and, when in two, oriented oppositely
    by them (no overlap across the face)."""
    faces = tets[:, TET_FACES].reshape(-1, 3)
    key = np.sort(faces, axis=1)
    odd = ((faces[:, 0] > faces[:, 1]).astype(np.int64) + (faces[:, 0] > faces[:, 2]) + (faces[:, 1] > faces[:, 2])) % 2
    uniq, inv, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    orient = np.zeros(len(uniq), dtype=np.int64)
    np.add.at(orient, inv, 1 - 2 * odd)
    mine = np.unique(inv[np.isin(np.arange(len(faces)) // 4, np.flatnonzero(
        (tets[:, None, :] == check[None, :, :]).all(axis=2).any(axis=1)))])
    return bool(np.all(count[mine] <= 2) and np.all(orient[mine][count[mine] == 2] == 0))


def _cap_tunnels(points, tets, cand):
    """Cap the tunnels beside those of the pinched boundary vertices ``cand`` that have an
    annular link (see ``TUNNEL_MAX_LOOP``); returns ``tets`` and the number of tets added."""
    if not cand.size:
        return tets, 0
    near = tets[np.isin(tets, cand).any(axis=1)]
    caps = []
    for w in cand:
        star = near[(near == w).any(axis=1)]
        local = np.argmax(star == w, axis=1)
        link = star[np.arange(len(star))[:, None], TET_FACES[local]]     # faces opposite w, outward
        try:
            loops = boundary_loops(link)
        except ValueError:
            continue
        if len(loops) != 2:
            continue
        options = []                         # (loop length, -quality, cap) over loops and apexes
        for loop in loops:
            n = len(loop)
            if n > TUNNEL_MAX_LOOP:
                continue
            for apex in range(n):
                ring = np.roll(loop, -apex)
                cap = np.column_stack([np.full(n - 2, w), np.full(n - 2, ring[0]), ring[1:-1], ring[2:]])
                vol = tet_signed_volumes(points, cap)
                cap[vol < 0] = cap[vol < 0][:, [0, 1, 3, 2]]
                q = tet_quality(points, cap).min()
                if q >= TUNNEL_MIN_QUALITY:
                    options.append((len(loop), -q, cap))
        if options:
            options.sort(key=lambda o: (o[0], o[1]))
            caps.append([o[2] for o in options])
    if not caps:
        return tets, 0
    # keep caps on the empty side: their faces shared with the mesh must be oppositely oriented
    around = tets[np.isin(tets, np.unique(np.concatenate([c for opts in caps for c in opts]))).any(axis=1)]
    new = []
    for opts in caps:
        for cap in opts:
            if _faces_ok(np.concatenate([around, cap]), cap):
                new.append(cap)
                around = np.concatenate([around, cap])
                break
    if not new:
        return tets, 0
    new = np.concatenate(new)
    return np.concatenate([tets, new]), len(new)


def _lookup(points, new_pos, n_points, ids):
    """Positions of ``ids`` among ``points`` and the not yet appended ``new_pos``."""
    out = np.empty(ids.shape + (3,))
    old = ids < n_points
    out[old] = points[ids[old]]
    if (~old).any():
        extra = np.array(new_pos).reshape(-1, 3)
        out[~old] = extra[ids[~old] - n_points]
    return out


def capsule_union_tets(nodes, edges, radii, node_radius=None, spacing=None, *, snap=DEFAULT_SNAP,
                       progress=None) -> CapsuleMesh:
    """Conforming tetrahedral mesh of the union of capsules (members) and node spheres.

    Parameters
    ----------
    nodes : (k, 3) float64
        Node positions.
    edges : (e, 2) int64
        Members, as node index pairs; a member is a capsule (cylinder with round ends of its own
        radius), which equals the cylinder-plus-sphere solid whenever the node spheres are at
        least as large as the members (the default).
    radii : (e,) float64
        Member radii, > 0, in the unit of ``nodes``.
    node_radius : (k,) float64, optional
        Sphere radius per node (>= 0; 0 gives no sphere). Default: the largest radius of the
        members at the node (0 at nodes without members).
    spacing : float, optional
        Background grid spacing ``h`` (unit of ``nodes``). Default ``min(radii) / 1.5`` (or the
        smallest node radius over 1.5 without members). The tet count grows like ``6 V / h^3``
        (``V`` the solid's volume), the volume error like ``h^2``.
    snap : float
        Snap fraction in (0, 0.5): grid nodes closer than ``snap`` edge lengths to a cut point
        are moved onto the surface.
    progress : callable, optional
        Called with a one-line message after each stage.

    Returns
    -------
    CapsuleMesh
        ``points (p, 3)``, positively oriented ``tets (t, 4)``, outward ``boundary (b, 3)``,
        ``spacing``, ``volume`` (unit^3), ``sdf_volume_estimate``, ``time_s``.

    Raises
    ------
    InputError
        For bad shapes, non-finite or non-positive input, an empty union, or a grid of more than
        ``MAX_GRID_CELLS`` cubes.
    """
    t_start = time.perf_counter()
    step = progress or (lambda msg: None)
    nodes, edges, radii, node_radius, h, snap = _check_input(nodes, edges, radii, node_radius, spacing, snap)
    prims = _primitives(nodes, edges, radii, node_radius)

    # grid: the capsules' box plus one cell on every side
    lo = np.minimum(prims[:, 0:3], prims[:, 3:6]).min(axis=0) - prims[:, 6].max()
    hi = np.maximum(prims[:, 0:3], prims[:, 3:6]).max(axis=0) + prims[:, 6].max()
    origin = lo - h
    cells = np.ceil((hi - lo) / h).astype(np.int64) + 2
    n_cells = int(np.prod(cells.astype(np.float64)))
    if n_cells > MAX_GRID_CELLS:
        raise InputError(f"capsule mesh grid of {cells[0]} x {cells[1]} x {cells[2]} cubes exceeds "
                         f"MAX_GRID_CELLS = {MAX_GRID_CELLS}: raise the spacing (now {h:g})")
    dims = cells + 1
    sx, sy, sz = (int(n) for n in dims)
    n_nodes = sx * sy * sz

    # 1. distance field on the grid
    size = BUCKET_CELLS * h
    nb = (dims - 1) // BUCKET_CELLS + 1
    start, items = _build_buckets(prims, origin, size, nb, BAND_CELLS * h)
    phi, arg = _phi_grid(prims, origin, h, dims, BUCKET_CELLS, nb, start, items)
    sdf_estimate = float(h ** 3 * np.clip(0.5 - phi / h, 0.0, 1.0).sum())
    step(f"capsule mesh: distance on {sx} x {sy} x {sz} grid nodes (h = {h:g})")

    # 2.-4. cut points, snapping
    cuts = _crossing_edges(phi, dims)
    t_cut = _cut_roots(cuts, phi, prims, origin, h, dims, size, nb, start, items)
    violated = phi == 0.0
    lower = cuts // 7
    upper = lower + ((cuts % 7 + 1) & 1) + sx * (((cuts % 7 + 1) >> 1) & 1) + sx * sy * (((cuts % 7 + 1) >> 2) & 1)
    violated[lower[t_cut < snap]] = True
    violated[upper[t_cut > 1.0 - snap]] = True
    snapped = np.flatnonzero(violated)
    snapped_pos = _snap_nodes(snapped, phi, arg, prims, origin, h, dims, size, nb, start, items)
    phi[snapped] = 0.0
    keep = ~(violated[lower] | violated[upper])
    cuts, t_cut = cuts[keep], t_cut[keep]
    del lower, upper, keep
    step(f"capsule mesh: {cuts.size} cut points, {snapped.size} nodes snapped")

    # 5. stencils on the cubes with a corner inside
    inside = (phi < 0.0).reshape(sz, sy, sx)
    active_mask = np.zeros((sz - 1, sy - 1, sx - 1), dtype=bool)
    for c in range(8):
        di, dj, dk = c & 1, (c >> 1) & 1, (c >> 2) & 1
        active_mask |= inside[dk:sz - 1 + dk, dj:sy - 1 + dj, di:sx - 1 + di]
    del inside
    kk, jj, ii = np.nonzero(active_mask)
    del active_mask
    active = ii + sx * (jj + sy * kk)
    counts, steiner = _stencil_counts(active, phi, cuts, t_cut, origin, h, dims, n_nodes)
    offsets, steiner_offsets, tets, allzero, steiner_pos = _piece_buffers(counts, steiner)
    n_steiner = len(steiner_pos)
    _stencil_fill(active, phi, cuts, t_cut, origin, h, dims, n_nodes, offsets, steiner_offsets,
                  8 * n_nodes, tets, allzero, steiner_pos)
    del counts, steiner, offsets, steiner_offsets, active

    def positions(ids):
        return _positions(ids, n_nodes, origin, h, dims, snapped, snapped_pos, cuts, t_cut, steiner_pos)

    def phi_points(X):
        return _phi_points(X, prims, origin, size, nb, start, items)

    mesh = _finish(tets, allzero, positions, phi_points, h, step)
    mesh.sdf_volume_estimate = sdf_estimate
    mesh.steiner = n_steiner
    mesh.time_s = time.perf_counter() - t_start
    return mesh


def _finish(tets, allzero, positions, phi_points, h, step) -> CapsuleMesh:
    """Steps 5 (all-surface tets) and 6 of the stuffing, shared by the uniform and the graded
    background: ``tets (t, 4)`` global vertex ids of the pieces, ``allzero (t,)`` the pieces of
    background tets with every corner on the surface, ``positions(ids) -> (n, 3)``,
    ``phi_points(X) -> (n,)``, ``h`` the finest spacing. ``sdf_volume_estimate``, ``time_s`` and
    ``steiner`` are left to the caller."""
    # all-surface tets: keep those whose centroid is inside, unless flat
    flagged = np.flatnonzero(allzero)
    if flagged.size:
        corners = positions(tets[flagged].ravel()).reshape(-1, 4, 3)
        outside = phi_points(corners.mean(axis=1)) >= 0.0
        sliver = np.abs(_corner_quality(corners)) < SURFACE_TET_MIN_QUALITY
        tets = np.delete(tets, flagged[outside | sliver], axis=0)

    # compact the vertex ids, then drop pieces that snapping made non-positive
    used, inverse = np.unique(tets, return_inverse=True)
    tets = inverse.reshape(-1, 4).astype(np.int64)
    points = positions(used)
    vol = tet_signed_volumes(points, tets)
    bad = vol <= 0.0
    n_bad = int(bad.sum())
    if n_bad:
        tets = tets[~bad]
        vol = vol[~bad]
        used2, inverse2 = np.unique(tets, return_inverse=True)
        tets = inverse2.reshape(-1, 4).astype(np.int64)
        points = points[used2]

    # 6. pinches and tunnels narrower than the grid
    boundary, _owner, _local = tet_boundary_faces(tets)
    n_pinch = n_cap = 0
    cand = _pinched_vertices(boundary, len(points))
    for _ in range(PINCH_ROUNDS):
        if not cand.size:
            break
        points, tets, split = _split_pinches(points, tets, cand, h)
        if split:
            boundary, _owner, _local = tet_boundary_faces(tets)
            cand = _pinched_vertices(boundary, len(points))
        tets, capped = _cap_tunnels(points, tets, cand)
        if capped:
            boundary, _owner, _local = tet_boundary_faces(tets)
            cand = _pinched_vertices(boundary, len(points))
        n_pinch += split
        n_cap += capped
        if not (split or capped):
            break
    if n_pinch or n_cap:
        vol = tet_signed_volumes(points, tets)
    step(f"capsule mesh: {len(tets)} tets, {len(points)} points, {n_pinch} pinched vertices split, {n_cap} tunnel tets")
    return CapsuleMesh(points=points, tets=tets, boundary=np.ascontiguousarray(boundary, dtype=np.int64),
                       spacing=h, volume=float(vol.sum()), sdf_volume_estimate=None, time_s=0.0, inverted=n_bad,
                       pinches=n_pinch, tunnel_tets=n_cap)
