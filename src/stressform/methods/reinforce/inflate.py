"""Inflation of optimized blocks into a printable solid (paper 001 §7.1, "Inflation", Fig. 14).

Every block is a strip of width ``w`` beside a cell edge, of height ``h`` centred on the
mid-surface. Meshing each block alone leaves steps between neighbours (Fig. 14a); instead every
*stream* of aligned edges (edges that continue each other through a vertex, the layout's edge
lines) becomes one solid that interpolates the height and the two side widths along it (Fig. 14b):

* per stream vertex, the height is the mean over the adjacent half-edges with material, and each
  side's width the mean of that side's widths of the (one or two) stream edges at the vertex;
* the frame at a vertex is the surface normal ``n`` and the stream tangent ``t`` (the mean of the
  two edge directions); the cross-section is the rectangle ``[-w_right, w_left] x [-h/2, h/2]``
  in the (``n x t``, ``n``) plane;
* consecutive edges share their cross-section, so a stream is one closed tube (capped where it
  ends); diagonals of polygonal cells (inner beams) are streams of their own.

The stream solids and the base shell (``extrude_shell`` of the mid-surface at the base thickness,
if any) are merged by one manifold3d union into a watertight manifold mesh (the paper uses the
mesh arrangements of Zhou et al. 2016 for this step).

Edges continue each other at a vertex when their directions are within ``STREAM_ANGLE_DEG`` of
straight and each is the other's straightest continuation (mutual best).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ...geometry.booleans import union_meshes
from ...geometry.topology import boundary_edges, vertex_normals

#: Largest turn (degrees) between two edges that continue one stream through a vertex. A quad
#: layout's edge lines turn by a few degrees per vertex; at a cross vertex the other edges are ~90°.
STREAM_ANGLE_DEG = 35.0

#: Open stream ends inside the surface reach this fraction of their edge past their vertex.
CAP_OVERLAP = 0.02

# corner order of a cross-section seen in the frame of the opposite orientation (s -> -s swaps
# the two widths: corners (-wR,-h) (wL,-h) (wL,h) (-wR,h) become 1, 0, 3, 2)
_REVERSED = np.array([1, 0, 3, 2])


@dataclass
class Inflation:
    """The printable solid and what it is made of.

    vertices (n, 3), faces (m, 3): the closed manifold mesh (mesh units)
    streams : number of stream solids (tubes), edges : material edges, diagonals : of them inner
    stream_length : (streams,) edges per stream
    """

    vertices: np.ndarray
    faces: np.ndarray
    streams: int
    edges: int
    diagonals: int
    stream_length: np.ndarray


def _material_edges(T, diagonal, widths, heights, min_height):
    """Undirected edges with material on at least one side, and their per-side values.

    Returns ends (k, 2) (low, high vertex id), is_diagonal (k,), w (k, 2), h (k, 2) with column 0
    the side left of low -> high (the triangle whose half-edge runs low -> high) and column 1 the
    other side; 0 where a side has no material.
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
    ends = np.zeros((k, 2), dtype=np.int64)
    ends[edge, 0], ends[edge, 1] = lo[take], hi[take]
    is_diag = np.zeros(k, dtype=bool)
    is_diag[edge] = diagonal.ravel()[take]
    return ends, is_diag, W, Hh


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


def stream_solids(V, T, diagonal, widths, heights, normals=None, min_height=0.0,
                  max_turn_deg=STREAM_ANGLE_DEG):
    """The stream tubes as separate closed meshes (list of (V, F)) and the stream sizes.

    V (n, 3), T (m, 3) triangular sub-cells, diagonal (m, 3) bool, widths/heights (m, 3) per block
    (block ``3 f + k`` beside the side ``T[f, k] -> T[f, (k + 1) % 3]``), same length unit as V.
    Blocks with ``h <= min_height`` (inside a base shell that thick) are left out.
    """
    V = np.asarray(V, dtype=np.float64)
    T = np.asarray(T, dtype=np.int64)
    if normals is None:
        normals = vertex_normals(V, T)
    ends, is_diag, W, Hh = _material_edges(T, np.asarray(diagonal, bool), np.asarray(widths, float),
                                           np.asarray(heights, float), min_height)
    k = len(ends)
    if k == 0:
        return [], np.zeros(0, dtype=np.int64), 0, 0
    partner = _stream_links(V, ends, is_diag, max_turn_deg)
    tangent = _unit(V[ends[:, 1]] - V[ends[:, 0]])            # low -> high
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
    edge_of = np.arange(2 * k) // 2
    end_of = np.arange(2 * k) % 2
    # a linked pair's section belongs to its lower end id; the other end sees it reversed when the
    # two edges' low -> high directions disagree along the stream (both start or both end there)
    owner = np.where((partner >= 0) & (partner < np.arange(2 * k)), partner, np.arange(2 * k))
    mate = np.where(partner >= 0, partner, np.arange(2 * k))
    agree = end_of != end_of[mate]                              # one ends, the other starts at v
    sign = np.where(agree, 1.0, -1.0)
    # values of every end's section in its own edge's frame, averaged with the partner's
    hsum = Hh.sum(axis=1)
    hcnt = (Hh > 0).sum(axis=1)
    e, m_e = edge_of, edge_of[mate]
    linked = partner >= 0
    h_sec = np.where(linked, (hsum[e] + hsum[m_e]) / np.maximum(hcnt[e] + hcnt[m_e], 1),
                     hsum[e] / np.maximum(hcnt[e], 1))
    wl_m = np.where(agree, W[m_e, 0], W[m_e, 1])
    wr_m = np.where(agree, W[m_e, 1], W[m_e, 0])
    wl = np.where(linked, 0.5 * (W[e, 0] + wl_m), W[e, 0])
    wr = np.where(linked, 0.5 * (W[e, 1] + wr_m), W[e, 1])
    t = np.where(linked[:, None], _unit(tangent[e] + sign[:, None] * tangent[m_e]), tangent[e])
    vert = ends.ravel()
    # an open end pokes CAP_OVERLAP of its edge past its vertex (inside the surface: away from the
    # boundary, or along a straight stretch of it): a cap flush with a neighbour's side face would
    # leave the two touching along a face in the union (a zero-thickness contact), not overlapping
    seg = np.linalg.norm(V[ends[:, 1]] - V[ends[:, 0]], axis=1)[edge_of]
    may_poke = ~boundary_vertex[vert] | (on_boundary[edge_of] & straight[vert])
    poke = np.where(~linked & may_poke, CAP_OVERLAP * seg, 0.0)
    outward = np.where(end_of == 1, 1.0, -1.0)[:, None] * tangent[e]
    centre = V[vert] + poke[:, None] * outward
    n = normals[vert] - np.einsum("ij,ij->i", normals[vert], t)[:, None] * t
    n = _unit(n)
    s = np.cross(n, t)
    half = 0.5 * h_sec[:, None]
    corners = np.stack([centre - wr[:, None] * s - half * n, centre + wl[:, None] * s - half * n,
                        centre + wl[:, None] * s + half * n, centre - wr[:, None] * s + half * n],
                       axis=1)                                  # (2k, 4, 3), used where owner == self
    section_corner = owner[:, None] * 4 + np.arange(4)[None, :]   # (2k, 4) ids into corners
    reversed_ = owner != np.arange(2 * k)
    section_corner = np.where(reversed_[:, None] & ~agree[:, None], section_corner[:, _REVERSED],
                              section_corner)
    A = section_corner[0::2]                                    # (k, 4) at the low end
    B = section_corner[1::2]                                    # (k, 4) at the high end
    tris = []
    for i in range(4):                                          # the four sides of every segment
        j = (i + 1) % 4
        tris.append(np.stack([A[:, i], A[:, j], B[:, j]], axis=1))
        tris.append(np.stack([A[:, i], B[:, j], B[:, i]], axis=1))
    side_tris = np.stack(tris, axis=1)                          # (k, 8, 3)
    cap_lo = np.stack([A[:, [0, 2, 1]], A[:, [0, 3, 2]]], axis=1)
    cap_hi = np.stack([B[:, [0, 1, 2]], B[:, [0, 2, 3]]], axis=1)
    open_lo, open_hi = partner[0::2] < 0, partner[1::2] < 0
    # streams: edges joined through links
    li = np.flatnonzero(linked)
    G = sp.coo_matrix((np.ones(len(li)), (edge_of[li], edge_of[partner[li]])), shape=(k, k))
    n_streams, label = connected_components(G, directed=False)
    faces = np.concatenate([side_tris.reshape(-1, 3), cap_lo[open_lo].reshape(-1, 3),
                            cap_hi[open_hi].reshape(-1, 3)])
    face_stream = np.concatenate([np.repeat(label, 8), np.repeat(label[open_lo], 2),
                                  np.repeat(label[open_hi], 2)])
    P = corners.reshape(-1, 3)
    order = np.argsort(face_stream, kind="stable")
    bounds = np.searchsorted(face_stream[order], np.arange(n_streams + 1))
    meshes = []
    for c in range(n_streams):                                  # a loop over streams (solids)
        Fc = faces[order[bounds[c]:bounds[c + 1]]]
        used, inv = np.unique(Fc, return_inverse=True)
        meshes.append((P[used], inv.reshape(-1, 3)))
    return meshes, np.bincount(label, minlength=n_streams), k, int(is_diag.sum())


def inflate(V, T, diagonal, widths, heights, base=None, normals=None, max_turn_deg=STREAM_ANGLE_DEG
            ) -> Inflation:
    """One watertight manifold solid of the stream tubes and the base shell.

    base : (Vb, Fb, thickness) — the closed base shell solid and its thickness (blocks no taller
    than it are inside it), or None for ribs only.
    """
    t_base = 0.0 if base is None else float(base[2])
    meshes, lengths, k, n_diag = stream_solids(V, T, diagonal, widths, heights, normals,
                                               min_height=t_base, max_turn_deg=max_turn_deg)
    parts = list(meshes)
    if base is not None:
        parts.append((base[0], base[1]))
    Vs, Fs = union_meshes(parts, what="reinforced part")
    return Inflation(Vs, Fs, len(meshes), k, n_diag, lengths)
