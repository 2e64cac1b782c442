"""Inflation of optimized blocks into a printable solid (paper 001 §7.1, "Inflation", Fig. 14).

Every block is a strip of width ``w`` beside a cell edge, of height ``h`` centred on the
mid-surface. Meshing each block alone leaves steps between neighbours (Fig. 14a); instead every
*stream* of aligned edges (edges that continue each other through a vertex, the layout's edge
lines) becomes solids that interpolate the height and the width along it (Fig. 14b), one per side
of the stream:

* per stream vertex, a side's height and width are the means of that side's blocks on the (one
  or two) stream edges at the vertex: each side keeps its own height, so a tall narrow rib does
  not lift its neighbour's wide thin wall (one section over both sides would);
* the frame at a vertex is the normal ``n`` of the side's sub-cell (the mean of the two sub-cells'
  where the side goes on through the vertex) and the stream tangent ``t`` (the mean of the two
  edge directions); a side's cross-section is the rectangle ``[0, w] x [-h/2, h/2]`` in the
  (``n x t``, ``n``) plane, on its side of the edge, reaching ``SIDE_OVERLAP w`` across the
  centre line where the other side has material too (so the two overlap rather than touch);
* consecutive edges share their cross-sections, so a side is one closed tube (capped where it
  ends); diagonals of polygonal cells (inner beams) are tubes of their own;
* the tubes' faces are kept apart by at least a *seam step* (``SEAM_RTOL`` of the part's size)
  wherever they are not meant to coincide: section heights lie on a grid of that step, and a side
  without a neighbour across its edge reaches one step across the centre line (see SEAM_RTOL).

With a base shell, blocks wide enough to be resolved on the (subdivided) mid-surface are *walls*:
not tubes but thickness of the shell (:func:`wall_thickness`), so that on a curved surface they
follow the skin instead of standing off it on their flat sub-cells. The tubes and the base shell
(``thicken_shell`` of the mid-surface at the base thickness plus the walls, if any) are merged by
one manifold3d union into a watertight manifold mesh (the paper uses the mesh arrangements of
Zhou et al. 2016 for this step).

Edges continue each other at a vertex when their directions are within ``STREAM_ANGLE_DEG`` of
straight and each is the other's straightest continuation (mutual best).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ...geometry.booleans import union_meshes
from ...geometry.distance import TriangleGrid
from ...geometry.extrude import thicken_shell
from ...geometry.topology import boundary_edges, edges, face_normals, midpoint_subdivision
from .cells import triangle_heights

#: Largest turn (degrees) between two edges that continue one stream through a vertex. A quad
#: layout's edge lines turn by a few degrees per vertex; at a cross vertex the other edges are ~90°.
STREAM_ANGLE_DEG = 35.0

#: Open stream ends inside the surface reach this fraction of their edge past their vertex.
CAP_OVERLAP = 0.02

#: Blocks that rise less than this fraction of the base shell's thickness above it are not
#: inflated: far below a printed layer, their tubes would only add the sagitta between the flat
#: sub-cells and the curved base shell.
RIB_MIN_RISE = 0.1

#: Without a base shell, blocks lower than this fraction of the tallest are not inflated
#: (numerical remainders of the local step, whose tubes would be slivers in the union).
RIB_MIN_HEIGHT_FRACTION = 0.01

#: With a base shell, blocks at least this many mid-surface edges wide are walls: thickness of the
#: shell rather than tubes (:func:`inflate`).
WALL_MIN_WIDTH_OVER_EDGE = 2.0
#: The mid-surface carrying walls is split until its median edge is at most this fraction of the
#: median sub-cell side, at most ``MAX_WALL_LEVELS`` times and not beyond ``MAX_WALL_TRIANGLES``.
WALL_EDGE_OVER_CELL = 0.2
MAX_WALL_LEVELS = 3
MAX_WALL_TRIANGLES = 250_000

#: Where an edge has material on both sides, each side's tube reaches this fraction of its width
#: across the edge's centre line into the other's.
SIDE_OVERLAP = 0.02

#: Seam step of the tube geometry, as a fraction of the bounding-box diagonal of the sub-cells.
#: The union (manifold3d) resolves faces of different pieces that coincide to round-off, and faces
#: that cross at an angle, but faces a few nanometres apart come out as distinct vertices as close
#: (1e-9 to 1e-5 mm apart), which a slicer's weld by position (the float32 STL; trimesh) merges
#: into edges of four faces. Tubes built on the same vertices met that way (issue 23): the two
#: sides of the shelf's mirror-symmetric middle rib, whose optimized heights differ by 2e-9 mm (24
#: such edges), and one-sided tubes, whose inner faces all passed through their vertex's normal
#: line, where the base shell's mesh edges cross them too (pipe-straight, 18). So section heights
#: are rounded up to multiples of the step (tubes meeting at a vertex are level there or at least a
#: step apart), and a side without material across its edge reaches one step across the centre
#: line. About ten times the union's ``SIMPLIFY_RTOL``, so that simplification keeps the steps:
#: 6.5 um on the 650 mm shelf, far below a printed layer (the shipped examples' printed volumes
#: grow by 0.002% to 0.03%).
SEAM_RTOL = 1e-5

# corner order of a cross-section seen in the frame of the opposite orientation (s -> -s swaps
# the two widths: corners (-wR,-h) (wL,-h) (wL,h) (-wR,h) become 1, 0, 3, 2)
_REVERSED = np.array([1, 0, 3, 2])


@dataclass
class Inflation:
    """The printable solid and what it is made of.

    vertices (n, 3), faces (m, 3): the closed manifold mesh (mesh units)
    streams : number of tubes (one per side of a stream), edges : material edges, diagonals : of
    them inner; stream_length : (streams,) edges per tube; walls : blocks made thickness of the
    base shell; crossings : mid-surface face pairs that intersect (base shell as a prism union)
    """

    vertices: np.ndarray
    faces: np.ndarray
    streams: int
    edges: int
    diagonals: int
    stream_length: np.ndarray
    walls: int = 0
    crossings: int = 0


def _material_edges(T, diagonal, widths, heights, min_height):
    """Undirected edges with material on at least one side, and their per-side values.

    Returns ends (k, 2) (low, high vertex id), is_diagonal (k,), w (k, 2), h (k, 2), face (k, 2)
    with column 0 the side left of low -> high (the triangle whose half-edge runs low -> high) and
    column 1 the other side; w, h 0 and face -1 where a side has no material.
    """
    a = T.ravel()
    b = np.roll(T, -1, axis=1).ravel()
    w, h = widths.ravel(), heights.ravel()
    has = (w > 0) & (h > min_height)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo.astype(np.int64) * (int(T.max()) + 1) + hi
    used = np.unique(key[has])
    take = np.isin(key, used)
    edge = np.searchsorted(used, key[take])
    side = (a[take] != lo[take]).astype(np.int64)          # 0: runs low -> high (left side)
    k = len(used)
    W = np.zeros((k, 2))
    Hh = np.zeros((k, 2))
    mat = has[take]
    W[edge[mat], side[mat]] = w[take][mat]
    Hh[edge[mat], side[mat]] = h[take][mat]
    face = np.full((k, 2), -1, dtype=np.int64)
    face[edge[mat], side[mat]] = (np.flatnonzero(take) // 3)[mat]
    ends = np.zeros((k, 2), dtype=np.int64)
    ends[edge, 0], ends[edge, 1] = lo[take], hi[take]
    is_diag = np.zeros(k, dtype=bool)
    is_diag[edge] = diagonal.ravel()[take]
    return ends, is_diag, W, Hh, face


def _stream_links(V, ends, is_diag, max_turn_deg):
    """Mutual straightest continuations between edge ends at shared vertices.

    Edge end ``2 e + j`` sits at vertex ``ends[e, j]``. Returns partner (2k,) (-1 if none).
    """
    k = len(ends)
    vert = ends.ravel()
    other = ends[:, ::-1].ravel()
    d = V[other] - V[vert]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    eligible = np.repeat(~is_diag, 2)
    ids = np.flatnonzero(eligible)
    order = ids[np.argsort(vert[ids], kind="stable")]
    vs = vert[order]
    starts = np.flatnonzero(np.r_[True, vs[1:] != vs[:-1]])
    counts = np.diff(np.r_[starts, len(vs)])
    group_start = np.repeat(starts, counts)
    group_count = np.repeat(counts, counts)
    # all ordered pairs (i, j) inside each vertex's group
    reps = group_count
    i_idx = np.repeat(np.arange(len(order)), reps)
    j_off = np.arange(reps.sum()) - np.repeat(np.cumsum(reps) - reps, reps)
    j_idx = group_start[i_idx] + j_off
    keep = i_idx != j_idx
    i_idx, j_idx = i_idx[keep], j_idx[keep]
    ei, ej = order[i_idx], order[j_idx]
    dot = np.einsum("ij,ij->i", d[ei], d[ej])
    ok = dot < -np.cos(np.radians(max_turn_deg))
    ei, ej, dot = ei[ok], ej[ok], dot[ok]
    best = np.full(2 * k, -1, dtype=np.int64)
    if len(ei):
        srt = np.lexsort((dot, ei))                       # per end, straightest partner first
        first = np.r_[True, ei[srt][1:] != ei[srt][:-1]]
        best[ei[srt][first]] = ej[srt][first]
    partner = np.full(2 * k, -1, dtype=np.int64)
    has = best >= 0
    mutual = has.copy()
    mutual[has] = best[best[has]] == np.flatnonzero(has)
    partner[mutual] = best[mutual]
    return partner


def block_continuations(V, T, diagonal, max_turn_deg=STREAM_ANGLE_DEG) -> np.ndarray:
    """(3m, 2) the previous and next block along each block's edge line, on the same side.

    Block ``3 f + k`` runs ``a = T[f, k] -> b = T[f, (k + 1) % 3]`` with its material on the left;
    its next block is the half-edge ``b -> c`` of the edge that continues the stream at ``b``
    (same side = left of the walking direction), its previous one ``z -> a``. -1 where the line
    ends, at the boundary, and for diagonals (inner beams have no line).
    """
    T = np.asarray(T, dtype=np.int64)
    a = T.ravel()
    b = np.roll(T, -1, axis=1).ravel()
    diag = np.asarray(diagonal, dtype=bool).ravel()
    nv = int(T.max()) + 1
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    ukey, first = np.unique(lo * nv + hi, return_index=True)
    ends = np.stack([lo[first], hi[first]], axis=1)
    partner = _stream_links(np.asarray(V, float), ends, diag[first], max_turn_deg)
    directed = a * nv + b
    order = np.argsort(directed)

    def half_edge(u, v):
        key = u * nv + v
        pos = np.clip(np.searchsorted(directed[order], key), 0, len(order) - 1)
        return np.where(directed[order][pos] == key, order[pos], -1)

    e = np.searchsorted(ukey, lo * nv + hi)
    out = np.full((len(a), 2), -1, dtype=np.int64)
    for col, (at, start) in enumerate(((a, False), (b, True))):
        end_id = 2 * e + (at == hi)
        p = partner[end_id]
        ok = (p >= 0) & ~diag
        far = ends[p[ok] // 2, 1 - p[ok] % 2]            # the partner edge's other vertex
        out[ok, col] = half_edge(at[ok], far) if start else half_edge(far, at[ok])
    return out


def _unit(x):
    with np.errstate(invalid="ignore", divide="ignore"):   # np.where computes unused branches too
        return x / np.linalg.norm(x, axis=-1, keepdims=True)


#: Where a rib of section height h (block plus base shell t) lies along its sub-cell's normal n, per
#: ``optimize.rib_side``: (lowest, highest) as functions of (h, t). "top" ribs stand on the +n face
#: of the base shell, "bottom" ribs on its -n face, so the other face stays flat.
RIB_SIDES = {"both": (lambda h, t: -0.5 * h, lambda h, t: 0.5 * h),
             "top": (lambda h, t: -0.5 * t, lambda h, t: h - 0.5 * t),
             "bottom": (lambda h, t: 0.5 * t - h, lambda h, t: 0.5 * t)}


def seam_step(V) -> float:
    """The seam step (SEAM_RTOL) of sub-cells with vertices V (n, 3), in V's unit."""
    V = np.asarray(V, dtype=np.float64)
    return SEAM_RTOL * float(np.linalg.norm(np.ptp(V, axis=0))) if len(V) else 0.0


def stream_solids(V, T, diagonal, widths, heights, min_height=0.0, max_turn_deg=STREAM_ANGLE_DEG,
                  rib_side="both", base_thickness=0.0):
    """The side tubes as separate closed meshes (list of (V, F)) and their sizes.

    V (n, 3), T (m, 3) triangular sub-cells, diagonal (m, 3) bool, widths/heights (m, 3) per block
    (block ``3 f + k`` beside the side ``T[f, k] -> T[f, (k + 1) % 3]``), same length unit as V.
    Blocks with ``h <= min_height`` (inside a base shell that thick) are left out. ``rib_side``
    (RIB_SIDES) places each section about the mid-surface, on a base shell ``base_thickness`` thick.
    Section heights are rounded up to the seam grid and one-sided tubes reach a seam step across
    their edge (:func:`seam_step`, SEAM_RTOL).

    Returns (meshes, edges per tube (tubes,), material edges k, diagonals among them).
    """
    V = np.asarray(V, dtype=np.float64)
    T = np.asarray(T, dtype=np.int64)
    ends, is_diag, W, Hh, Fside = _material_edges(T, np.asarray(diagonal, bool), np.asarray(widths, float),
                                           np.asarray(heights, float), min_height)
    k = len(ends)
    if k == 0:
        return [], np.zeros(0, dtype=np.int64), 0, 0
    partner = _stream_links(V, ends, is_diag, max_turn_deg)       # edge ends 2 e + j
    tangent = _unit(V[ends[:, 1]] - V[ends[:, 0]])                # low -> high
    # boundary vertices, and those where the boundary runs on straight (no corner)
    be = boundary_edges(T)
    boundary_vertex = np.zeros(len(V), dtype=bool)
    boundary_vertex[be.ravel()] = True
    d_be = _unit(V[be[:, 1]] - V[be[:, 0]])
    d_in = np.zeros((len(V), 3))
    d_in[be[:, 1]] = d_be
    d_out = np.zeros((len(V), 3))
    d_out[be[:, 0]] = d_be
    straight = np.einsum("ij,ij->i", d_in, d_out) > np.cos(np.radians(max_turn_deg))
    lo_hi = ends[:, 0] * (len(V) + 1) + ends[:, 1]
    b_key = np.minimum(be[:, 0], be[:, 1]) * (len(V) + 1) + np.maximum(be[:, 0], be[:, 1])
    on_boundary = np.isin(lo_hi, b_key)

    # side tubes: element q = 2 e + σ is the material on side σ of edge e (0: left of low -> high);
    # its ends are 2 q + j (j = 0 at the low vertex). An end continues into the partner edge's
    # matching side: the same σ when the two edges run the same way through the vertex (one ends
    # where the other starts), the other side when they run against each other.
    present = (W > 0).ravel()
    el = np.flatnonzero(present)
    n_el = len(el)
    q_end = np.repeat(el, 2)                                      # element of each element end
    j_end = np.tile(np.array([0, 1]), n_el)
    e_end, s_end = q_end // 2, q_end % 2
    p = partner[2 * e_end + j_end]
    e2, j2 = p // 2, p % 2
    agree = j_end != j2
    s2 = np.where(agree, s_end, 1 - s_end)
    q2 = 2 * e2 + s2
    slot = np.full(2 * k, -1, dtype=np.int64)                     # element id -> compact index
    slot[el] = np.arange(n_el)
    linked = (p >= 0) & present[np.where(p >= 0, q2, 0)]
    mate = np.where(linked, 2 * slot[np.where(linked, q2, 0)] + j2, np.arange(2 * n_el))
    owner = np.minimum(mate, np.arange(2 * n_el))
    sign = np.where(agree, 1.0, -1.0)
    # this end's section, averaged with the partner's where linked (widths and heights per side)
    w_own, h_own = W[e_end, s_end], Hh[e_end, s_end]
    w_sec = np.where(linked, 0.5 * (w_own + W[e2, s2]), w_own)
    step = seam_step(V)
    h_sec = np.where(linked, 0.5 * (h_own + Hh[e2, s2]), h_own)
    if step > 0:
        h_sec = np.ceil(h_sec / step) * step
    # the two sides of an edge overlap by SIDE_OVERLAP of their width across its centre line, so that
    # they do not touch along a face in the union; a one-sided edge reaches one seam step across it,
    # so that no face passes through the vertices' normal lines (SEAM_RTOL)
    both = (W[e_end] > 0).all(axis=1)
    eps = np.where(both, SIDE_OVERLAP * w_sec, step)
    s_min = np.where(s_end == 0, -eps, -w_sec)
    s_max = np.where(s_end == 0, w_sec, eps)
    t = np.where(linked[:, None], _unit(tangent[e_end] + sign[:, None] * tangent[e2]), tangent[e_end])
    vert = ends[e_end, j_end]
    # an open end pokes CAP_OVERLAP of its edge past its vertex (inside the surface: away from the
    # boundary, or along a straight stretch of it): a cap flush with a neighbour's side face would
    # leave the two touching along a face in the union (a zero-thickness contact), not overlapping
    seg = np.linalg.norm(V[ends[e_end, 1]] - V[ends[e_end, 0]], axis=1)
    may_poke = ~boundary_vertex[vert] | (on_boundary[e_end] & straight[vert])
    poke = np.where(~linked & may_poke, CAP_OVERLAP * seg, 0.0)
    outward = np.where(j_end == 1, 1.0, -1.0)[:, None] * tangent[e_end]
    centre = V[vert] + poke[:, None] * outward
    # the section stands on the side's own sub-cell (its plane, as the block of the model does; a
    # vertex normal would tilt a wide block off a curved surface by about w^2 / 2R)
    fn = face_normals(V, T)
    n_face = fn[Fside[e_end, s_end]]
    n_mate = fn[Fside[e2, s2]]
    n = np.where(linked[:, None], n_face + n_mate, n_face)
    n = _unit(n - np.einsum("ij,ij->i", n, t)[:, None] * t)
    s = np.cross(n, t)
    low_of, high_of = RIB_SIDES[rib_side]
    lo_n = np.broadcast_to(low_of(h_sec, base_thickness), h_sec.shape)[:, None]
    hi_n = np.broadcast_to(high_of(h_sec, base_thickness), h_sec.shape)[:, None]
    lo_s, hi_s = s_min[:, None] * s, s_max[:, None] * s
    corners = np.stack([centre + lo_s + lo_n * n, centre + hi_s + lo_n * n,
                        centre + hi_s + hi_n * n, centre + lo_s + hi_n * n],
                       axis=1)                                  # (2 n_el, 4, 3), used where owner == self
    section_corner = owner[:, None] * 4 + np.arange(4)[None, :]   # (2 n_el, 4) ids into corners
    reversed_ = owner != np.arange(2 * n_el)
    section_corner = np.where(reversed_[:, None] & ~agree[:, None], section_corner[:, _REVERSED],
                              section_corner)
    A = section_corner[0::2]                                    # (n_el, 4) at the low end
    B = section_corner[1::2]                                    # (n_el, 4) at the high end
    tris = []
    for i in range(4):                                          # the four sides of every segment
        j = (i + 1) % 4
        tris.append(np.stack([A[:, i], A[:, j], B[:, j]], axis=1))
        tris.append(np.stack([A[:, i], B[:, j], B[:, i]], axis=1))
    side_tris = np.stack(tris, axis=1)                          # (n_el, 8, 3)
    cap_lo = np.stack([A[:, [0, 2, 1]], A[:, [0, 3, 2]]], axis=1)
    cap_hi = np.stack([B[:, [0, 1, 2]], B[:, [0, 2, 3]]], axis=1)
    open_lo, open_hi = ~linked[0::2], ~linked[1::2]
    # tubes: elements joined through links
    li = np.flatnonzero(linked)
    G = sp.coo_matrix((np.ones(len(li)), (li // 2, mate[li] // 2)), shape=(n_el, n_el))
    n_tubes, label = connected_components(G, directed=False)
    faces = np.concatenate([side_tris.reshape(-1, 3), cap_lo[open_lo].reshape(-1, 3),
                            cap_hi[open_hi].reshape(-1, 3)])
    face_tube = np.concatenate([np.repeat(label, 8), np.repeat(label[open_lo], 2),
                                np.repeat(label[open_hi], 2)])
    P = corners.reshape(-1, 3)
    order = np.argsort(face_tube, kind="stable")
    bounds = np.searchsorted(face_tube[order], np.arange(n_tubes + 1))
    meshes = []
    for c in range(n_tubes):                                    # a loop over tubes (solids)
        Fc = faces[order[bounds[c]:bounds[c + 1]]]
        used, inv = np.unique(Fc, return_inverse=True)
        meshes.append((P[used], inv.reshape(-1, 3)))
    return meshes, np.bincount(label, minlength=n_tubes), k, int(is_diag.sum())


def chord_standoff(V, T, surface_V, surface_F, band) -> float:
    """Largest distance (mesh units) of the sub-cells' edge midpoints from the mid-surface.

    V (n, 3), T (m, 3): the sub-cells, whose corners lie on the mid-surface ``(surface_V,
    surface_F)`` and whose edges are its chords; a rib's tube is centred on its chord and so stands
    off a curved skin by up to this much (the sagitta ``l^2 / 8R``). Distances are exact up to
    ``band`` (clamped there)."""
    E, _ = edges(np.asarray(T, dtype=np.int64))
    if not len(E):
        return 0.0
    mid = 0.5 * (V[E[:, 0]] + V[E[:, 1]])
    d = TriangleGrid(np.asarray(surface_V, dtype=np.float64), np.asarray(surface_F, dtype=np.int64),
                     band).query(mid)[0]
    return float(d.max())


def sampling_reach(V, T, surface_V, surface_F, total_height) -> float:
    """How far (mesh units) the solid check's rays along the normals must reach to see the whole
    part: ``total_height`` (block plus base shell; a tube reaches half of it either side of its
    chord) plus twice the chords' :func:`chord_standoff` (the sagitta, and the tube's flat section
    curving off the skin across it). Only the first hit along a ray counts, so a longer reach
    never picks up another part of the solid."""
    return float(total_height) + 2.0 * chord_standoff(V, T, surface_V, surface_F, band=total_height)


def _side_lengths(V, T):
    """(m, 3) length of side ``T[f, k] -> T[f, (k + 1) % 3]`` (block ``3 f + k``'s edge)."""
    return np.linalg.norm(V[np.roll(T, -1, axis=1)] - V[T], axis=2)


def wall_thickness(points, V, T, widths, heights, walls, base_thickness, band):
    """Thickness of the base shell with the wall blocks on it, at mid-surface points (q, 3).

    A point's foot on the sub-cells (V (n, 3), T (m, 3); the nearest point within ``band``) has
    barycentric coordinates ``lambda``; block ``k`` of its sub-cell (beside side ``T[f, k] ->
    T[f, (k + 1) % 3]``, width ``w`` = ``y a`` of eq. 1) covers it where the coordinate of the
    opposite corner is at most ``y``, its distance from the side being ``lambda a``. Returns (q,)
    the largest height (stacked on the shell: ``heights`` include it) of the covering blocks
    flagged in ``walls`` (m, 3), at least ``base_thickness`` (also off the sub-cells).
    """
    _, foot, face = TriangleGrid(V, T, band).query(points)
    thickness = np.full(len(points), float(base_thickness))
    on = face >= 0
    f = face[on]
    a, b, c = (V[T[f, k]] for k in range(3))
    e0, e1, e2 = b - a, c - a, foot[on] - a
    d00, d01, d11 = (np.einsum("ij,ij->i", u, v) for u, v in ((e0, e0), (e0, e1), (e1, e1)))
    d20, d21 = np.einsum("ij,ij->i", e2, e0), np.einsum("ij,ij->i", e2, e1)
    den = d00 * d11 - d01 * d01
    l1 = (d11 * d20 - d01 * d21) / den
    l2 = (d00 * d21 - d01 * d20) / den
    lam = np.column_stack([1.0 - l1 - l2, l1, l2])
    _, alt = triangle_heights(_side_lengths(V, T))
    y = widths[f] / alt[f]
    covered = walls[f] & (lam[:, [2, 0, 1]] <= y)        # block k: distance from side k = lambda_(k+2) a_k
    thickness[on] = np.maximum(thickness[on], np.where(covered, heights[f], 0.0).max(axis=1))
    return thickness


def inflate(V, T, diagonal, widths, heights, base=None, max_turn_deg=STREAM_ANGLE_DEG,
            rib_side="both", units=None) -> Inflation:
    """One watertight manifold solid of the stream tubes and the base shell.

    base : (V_mid, F_mid, thickness) — the mid-surface and the base shell's thickness (blocks no
    taller than it are inside it), or None for ribs only. Blocks rising less than
    ``RIB_MIN_RISE`` of the base's thickness above it (lower than ``RIB_MIN_HEIGHT_FRACTION`` of
    the tallest block without a base) are left out.

    With a base shell, *walls* -- blocks at least ``WALL_MIN_WIDTH_OVER_EDGE`` mid-surface edges
    wide -- are not tubes but thickness of the shell (:func:`wall_thickness`, on the mid-surface
    split at edge midpoints until its median edge is at most ``WALL_EDGE_OVER_CELL`` of the
    median sub-cell side, within ``MAX_WALL_TRIANGLES``): a wide block on a flat sub-cell would
    stand off a curved shell by the sagitta ``l^2 / 8R`` (a third of a millimetre on a 25 mm pipe
    with 8 mm cells), more than a thin wall's own rise, and print that much more material than
    the model holds. ``units`` (the problem's) are named in the base shell's error messages.
    """
    widths = np.asarray(widths, dtype=np.float64)
    heights = np.asarray(heights, dtype=np.float64)
    t_base = 0.0 if base is None else float(base[2])
    tallest = float(np.max(heights, initial=0.0))
    rise = RIB_MIN_RISE * t_base if t_base > 0 else RIB_MIN_HEIGHT_FRACTION * tallest
    raised = (widths > 0) & (heights > t_base + rise)
    walls = np.zeros_like(raised)
    crossings = 0
    if base is not None:
        Vm, Fm = np.asarray(base[0], dtype=np.float64), np.asarray(base[1], dtype=np.int64)
        thickness = t_base
        if raised.any():
            side = float(np.median(_side_lengths(V, T)))
            Vs, Fs = Vm, Fm
            for level in range(MAX_WALL_LEVELS + 1):
                E, _ = edges(Fs)
                edge = float(np.median(np.linalg.norm(Vs[E[:, 1]] - Vs[E[:, 0]], axis=1)))
                if (edge <= WALL_EDGE_OVER_CELL * side or level == MAX_WALL_LEVELS
                        or 4 * len(Fs) > MAX_WALL_TRIANGLES):
                    break
                Vs, Fs = midpoint_subdivision(Vs, Fs)[:2]
            walls = raised & (widths >= WALL_MIN_WIDTH_OVER_EDGE * edge)
            if walls.any():
                Vm, Fm = Vs, Fs
                thickness = wall_thickness(Vm, V, T, widths, heights, walls, t_base, band=0.5 * side)
        side = "mid"
        if rib_side != "both":                    # one-sided walls: the base shell's other face stays
            t_arr = np.broadcast_to(np.asarray(thickness, dtype=np.float64), (len(Vm),))
            up = (t_arr - 0.5 * t_base) / t_arr
            side = up if rib_side == "top" else 1.0 - up
        Vb, Fb, crossings = thicken_shell(Vm, Fm, thickness, side=side, units=units)
    ribs = np.where(walls, 0.0, widths)
    meshes, lengths, k, n_diag = stream_solids(V, T, diagonal, ribs, heights, min_height=t_base + rise,
                                               max_turn_deg=max_turn_deg, rib_side=rib_side,
                                               base_thickness=t_base)
    parts = list(meshes)
    if base is not None:
        parts.append((Vb, Fb))
    Vs, Fs = union_meshes(parts, what="reinforced part")
    return Inflation(Vs, Fs, len(meshes), k, n_diag, lengths, int(walls.sum()), crossings)
