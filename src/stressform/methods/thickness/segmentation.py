"""Patches and transitional regions of a shell surface (paper 003, Zhao et al., §4.1).

Paper 003 gives each *patch* of the surface one thickness parameter and each vertex of the
*transitional regions* between patches (and over concave regions) its own one. This module
computes that partition:

1. :func:`segment_patches` splits the triangles into patches with a concavity-aware k-way
   segmentation in the spirit of Katz & Tal's fuzzy cut [Kat03], which the paper uses: distances on
   the dual graph of the faces make concave edges expensive to cross, representatives are spread
   by farthest-point sampling and refined, faces go to their nearest representative, and the
   boundary between every two neighbouring patches is then moved, inside a fuzzy band, onto a
   minimum cut whose capacities are small at concave edges.
2. :func:`transitional_faces` grows the patch boundaries (and the sharp concave edges) by vertex
   rings into transitional regions, as in §4.1 and Fig. 2 ("we grow the patch boundary by merging
   the triangles adjacent to the patch boundary edges ..., which also covers concave regions").
3. :func:`classify_vertices` says which patch, if any, owns each vertex.
4. :func:`thickness_regions` composes the three into a :class:`ThicknessRegions`.

Which segmentation this is (the issue allows "any concavity-aware segmentation of equal
quality"): Katz & Tal's dual-graph distances, farthest-point representatives, their rule for
the number of patches and their fuzzy-band minimum cuts, but flat k-way instead of hierarchical,
with crisp k-medoid updates of the representatives (medoids estimated from a few random faces
per patch, a move kept only when it lowers the k-medoid cost) where Katz & Tal use fuzzy
memberships, and the memberships only used to delimit the band of each cut. ``"auto"`` adds a
test that the cut really lies on concave creases, so that surfaces without them stay whole.

Everything runs on arrays: the dual graph is a ``scipy.sparse`` matrix, distances come from
:func:`scipy.sparse.csgraph.dijkstra` (several sources in one call with ``min_only=True``), cuts
from :func:`scipy.sparse.csgraph.maximum_flow`. The only Python loops are over representatives,
pairs of neighbouring patches, iterations and vertex rings, never over faces, edges or vertices;
ten patches of a 278k-triangle mesh take about 3.5 s (on a 2-core machine), the 69k-triangle
bunny about 0.8 s.

References
----------
[Kat03] Katz S., Tal A.: Hierarchical mesh decomposition using fuzzy clustering and cuts.
    ACM Transactions on Graphics 22, 3 (2003), 954-961.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components, dijkstra, maximum_flow

from stressform.geometry.topology import edges, face_areas, face_normals, vertex_face_adjacency

__all__ = [
    "ThicknessRegions",
    "dihedral_angles",
    "segment_patches",
    "transitional_faces",
    "classify_vertices",
    "thickness_regions",
    "DELTA",
    "ETA_CONVEX",
    "FUZZY_EPS",
    "MIN_PATCH_AREA_FRACTION",
]

#: Weight of the geodesic term against the angular term in the dual-graph edge length, the
#: ``delta`` of [Kat03]. Both terms are divided by their mean, so 0.5 would weigh them equally;
#: 0.3 favours the angles, which keeps cuts on 30-degree concave creases of a sheet whose
#: vertices carry 2 % (of the edge length) noise, and still gives compact patches on the bunny.
DELTA = 0.3
#: Factor ``eta`` of the angular distance ``eta * (1 - cos(angle))`` at convex edges (small, as
#: in [Kat03]); concave edges use 1, so cuts prefer concave edges.
ETA_CONVEX = 0.15
#: Half-width of the fuzzy band of a cut, in the membership ``d_p / (d_p + d_q)``: faces with
#: membership in ``(0.5 - FUZZY_EPS, 0.5 + FUZZY_EPS)`` may change side (``epsilon`` of [Kat03]).
FUZZY_EPS = 0.1
#: Patches of less than this fraction of the total area are merged into a neighbour.
MIN_PATCH_AREA_FRACTION = 0.005
#: k-medoid refinement rounds of the representatives.
_CENTER_ITERATIONS = 2
#: Random faces per patch whose distances estimate each medoid's sum of distances.
_MEDOID_ANCHORS = 4
#: For ``patches="auto"``: the patch boundaries must turn, on average, at least this many times
#: as much as an edge of a smooth surface with the mesh's mean concave curvature would ...
_AUTO_CONCAVITY_RATIO = 2.0
#: ... and at least by this angle (radians, 1 degree), or one patch per connected component is
#: returned (see :func:`_concavity_of_cut`).
_AUTO_MIN_TURN = float(np.deg2rad(1.0))
#: Denominators below this are treated as zero (angular distances of flat meshes are round-off).
_TINY = 1e-12


# ----------------------------------------------------------------------------------------------
# Dihedral angles and the dual graph
# ----------------------------------------------------------------------------------------------

def _interior_links(F: np.ndarray, face_edge: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Faces paired across the edges that exactly two face sides use.

    Returns ``faces (k, 2)`` (``faces[:, 0] <= faces[:, 1]``), ``local (k, 2)`` (the side index
    ``j`` of the edge in each face: it runs from ``F[f, j]`` to ``F[f, (j + 1) % 3]``) and
    ``edge (k,)`` (row of ``edges(F)[0]``), in edge order.
    """
    eid = face_edge.ravel()
    counts = np.bincount(eid, minlength=int(eid.max()) + 1 if eid.size else 0)
    order = np.argsort(eid, kind="stable")
    sel = order[counts[eid[order]] == 2].reshape(-1, 2)
    return sel // 3, sel % 3, eid[sel[:, 0]]


def _signed_angles(V: np.ndarray, F: np.ndarray, faces: np.ndarray, local: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed bending angle at each link of :func:`_interior_links`.

    Returns ``angle (k,)`` in radians and the edge's end points ``a, b (k,)``, directed as in
    ``faces[:, 0]``. When the second face runs the edge the same way (inconsistent orientation),
    its normal is flipped so that the angle is measured with the first face's orientation.
    """
    N = face_normals(V, F)
    f1, f2 = faces[:, 0], faces[:, 1]
    a = F[f1, local[:, 0]]
    b = F[f1, (local[:, 0] + 1) % 3]
    same_way = F[f2, local[:, 1]] == a
    n1 = N[f1]
    n2 = N[f2] * np.where(same_way, -1.0, 1.0)[:, None]
    t = V[b] - V[a]
    length = np.linalg.norm(t, axis=1)
    t = t / np.where(length > 0.0, length, 1.0)[:, None]
    angle = np.arctan2(np.einsum("ij,ij->i", np.cross(n1, n2), t), np.einsum("ij,ij->i", n1, n2))
    return angle, a, b


def dihedral_angles(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed bending angle at every interior manifold edge.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles, consistently oriented, normals (right-hand rule) pointing to the outside
        (see :func:`stressform.geometry.repair.orient_consistently`).

    Returns
    -------
    E : (k, 2) int64
        The edges used by exactly two faces, as ``(low, high)`` vertex indices, in the order of
        ``stressform.geometry.topology.edges(F)[0]``. Boundary and non-manifold edges are left out.
    faces : (k, 2) int64
        The two faces on each edge, ``faces[:, 0] < faces[:, 1]`` (equal only for a degenerate
        face that runs along the edge twice). The angle is measured with the orientation of
        ``faces[:, 0]``; if the other face runs the edge the same way (inconsistent orientation)
        its normal is flipped first.
    angle : (k,) float64
        Angle between the two face normals, in radians, in ``(-pi, pi]``: positive where the
        surface bends away from its normals (convex, a ridge), negative where it bends towards
        them (concave, a valley), 0 where flat. It is the turning angle, not the interior angle:
        two faces folded to a right angle give ``+-pi/2``. Faces of zero area (normal 0) give 0.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    E, face_edge = edges(F)
    if len(F) == 0:
        return np.zeros((0, 2), np.int64), np.zeros((0, 2), np.int64), np.zeros(0)
    faces, local, eid = _interior_links(F, face_edge)
    angle, _, _ = _signed_angles(V, F, faces, local)
    return E[eid], faces, angle


@dataclass
class _Dual:
    """Dual graph of the faces: one link per interior manifold edge (see :func:`_dual_graph`)."""

    m: int                      # number of faces
    faces: np.ndarray           # (k, 2) the faces of each link
    weight: np.ndarray          # (k,) Katz-Tal edge length, dimensionless, > 0
    length: np.ndarray          # (k,) length of the mesh edge, mesh units
    angle: np.ndarray           # (k,) signed dihedral angle, radians
    ang_dist: np.ndarray        # (k,) eta * (1 - cos(angle))
    graph: sp.csr_matrix        # (m, m) symmetric, weight on both (f1, f2) and (f2, f1)
    mean_step: float            # mean centroid-to-centroid distance over the links, mesh units

    def restricted(self, labels: np.ndarray) -> sp.csr_matrix:
        """The graph without the links between faces of different labels."""
        keep = labels[self.faces[:, 0]] == labels[self.faces[:, 1]]
        return _symmetric(self.m, self.faces[keep], self.weight[keep])


def _symmetric(m: int, pairs: np.ndarray, w: np.ndarray) -> sp.csr_matrix:
    """``(m, m)`` csr matrix with ``w`` at ``(i, j)`` and ``(j, i)`` for each row ``(i, j)``."""
    rows = np.concatenate([pairs[:, 0], pairs[:, 1]])
    cols = np.concatenate([pairs[:, 1], pairs[:, 0]])
    return sp.csr_matrix((np.concatenate([w, w]), (rows, cols)), shape=(m, m))


def _dual_graph(V: np.ndarray, F: np.ndarray, delta: float, eta_convex: float) -> _Dual:
    """Katz-Tal dual graph: faces as nodes, interior manifold edges as links.

    The length of the link between faces ``i`` and ``j`` across the edge ``(a, b)`` is
    ``delta * geod / mean(geod) + (1 - delta) * ang / mean(ang)`` [Kat03]: ``geod`` is the
    distance between the two face centroids on the two triangles unfolded into one plane about
    the edge, ``ang = eta * (1 - cos(angle))`` with ``eta = 1`` at concave and ``eta_convex`` at
    convex edges. Both means are over all links, so the weights are dimensionless (about 1 per
    step between neighbouring faces on a smooth surface). Where every angular distance is zero
    (a flat mesh) the angular term is dropped.
    """
    m = len(F)
    _, face_edge = edges(F)
    faces, local, _ = _interior_links(F, face_edge)
    angle, a, b = _signed_angles(V, F, faces, local)
    A, B = V[a], V[b]
    t = B - A
    length = np.linalg.norm(t, axis=1)
    u = t / np.where(length > 0.0, length, 1.0)[:, None]
    C = V[F].mean(axis=1)
    r1, r2 = C[faces[:, 0]] - A, C[faces[:, 1]] - A
    s1, s2 = np.einsum("ij,ij->i", r1, u), np.einsum("ij,ij->i", r2, u)
    h1 = np.linalg.norm(r1 - s1[:, None] * u, axis=1)
    h2 = np.linalg.norm(r2 - s2[:, None] * u, axis=1)
    geod = np.hypot(s1 - s2, h1 + h2)
    ang_dist = np.where(angle < 0.0, 1.0, eta_convex) * (1.0 - np.cos(angle))
    mean_geod = geod.mean() if geod.size else 1.0
    mean_ang = ang_dist.mean() if ang_dist.size else 0.0
    weight = delta * geod / max(mean_geod, _TINY)
    if mean_ang > _TINY:
        weight = weight + (1.0 - delta) * ang_dist / mean_ang
    # Links must be strictly positive: scipy's csgraph drops explicit zeros.
    weight = np.maximum(weight, _TINY)
    return _Dual(m=m, faces=faces, weight=weight, length=length, angle=angle,
                 ang_dist=ang_dist, graph=_symmetric(m, faces, weight), mean_step=float(mean_geod))


# ----------------------------------------------------------------------------------------------
# Vectorized helpers
# ----------------------------------------------------------------------------------------------

def _nearest(graph: sp.csr_matrix, sources: np.ndarray, limit: float = np.inf
             ) -> tuple[np.ndarray, np.ndarray]:
    """Distance to the nearest of ``sources`` and its position in ``sources`` (-1 if unreached)."""
    sources = np.asarray(sources, dtype=np.int64)
    dist, _, src = dijkstra(graph, directed=True, indices=sources, min_only=True,
                            return_predecessors=True, limit=limit)
    lookup = np.full(graph.shape[0], -1, dtype=np.int64)
    lookup[sources] = np.arange(len(sources))
    owner = np.where(src >= 0, lookup[np.maximum(src, 0)], -1)
    return dist, owner


def _distance(graph: sp.csr_matrix, sources: np.ndarray, limit: float = np.inf) -> np.ndarray:
    """Distance ``(m,)`` from each node to the nearest of ``sources`` (``inf`` if unreached)."""
    return dijkstra(graph, directed=True, indices=np.asarray(sources, dtype=np.int64),
                    min_only=True, limit=limit)


def _group_argmax(values: np.ndarray, groups: np.ndarray, n_groups: int) -> np.ndarray:
    """Index of the largest finite value in each group (smallest index on ties), ``(n_groups,)``.

    Groups whose values are all non-finite get their smallest index; empty groups get -1.
    Entries with ``groups < 0`` are ignored.
    """
    v = np.where(np.isfinite(values), values, -np.inf)
    ok = groups >= 0
    g = np.where(ok, groups, 0)
    best = np.full(n_groups, -np.inf)
    np.maximum.at(best, g[ok], v[ok])
    hit = ok & (v == best[g])
    out = np.full(n_groups, np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(out, g[hit], np.flatnonzero(hit))
    out[out == np.iinfo(np.int64).max] = -1
    return out


def _relabel_consecutive(labels: np.ndarray) -> np.ndarray:
    """Map labels to ``0 .. k-1`` keeping their order."""
    _, inverse = np.unique(labels, return_inverse=True)
    return inverse.astype(np.int64).reshape(labels.shape)


def _boundary_lengths(dual: _Dual, labels: np.ndarray, n_labels: int) -> sp.csr_matrix:
    """``(n_labels, n_labels)`` symmetric: total length of the edges between two labels."""
    l1, l2 = labels[dual.faces[:, 0]], labels[dual.faces[:, 1]]
    cross = l1 != l2
    return _symmetric(n_labels, np.column_stack([l1[cross], l2[cross]]), dual.length[cross])


# ----------------------------------------------------------------------------------------------
# Steps of the segmentation
# ----------------------------------------------------------------------------------------------

def _one_centers(graph: sp.csr_matrix, labels: np.ndarray, n_labels: int,
                 dist_from: np.ndarray) -> np.ndarray:
    """Approximate 1-centre (face minimising the largest distance) of each label's faces.

    ``graph`` must not link different labels, so that one multi-source Dijkstra run measures
    every label's distances from its own source. Double sweep: ``a`` is the face farthest from
    the current source (whose distances are ``dist_from``), ``b`` the face farthest from ``a``;
    the centre is the face minimising ``max(d_a, d_b)``, the middle of the path from ``a`` to
    ``b`` (exact on a path or a tree, within a factor 2 in general). Two Dijkstra runs.
    """
    a = _group_argmax(dist_from, labels, n_labels)
    d_a = _distance(graph, a[a >= 0])
    b = _group_argmax(d_a, labels, n_labels)
    d_b = _distance(graph, b[b >= 0])
    return _group_argmax(-np.maximum(d_a, d_b), labels, n_labels)


def _farthest_points(dual: _Dual, comp: np.ndarray, n_comp: int, n_reps: int,
                     rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Farthest-point sampling of representatives on the dual-graph distances [Kat03].

    The first representative of each connected component is its approximate 1-centre (found from
    a random face of the component, hence ``rng``), the next ones are in turn the faces farthest
    from all representatives so far.

    Returns ``reps (r,)`` (``r = max(n_reps, n_comp)``, fewer if the mesh has fewer faces) and
    ``G (r,)``: the distance of each representative to the ones before it (``inf`` for the
    components' first ones), non-increasing after those.
    """
    key = rng.random(dual.m)
    start = _group_argmax(key, comp, n_comp)
    d0 = _distance(dual.graph, start)
    centers = _one_centers(dual.graph, comp, n_comp, d0)
    D = _distance(dual.graph, centers)
    reps = list(centers)
    G = [np.inf] * n_comp
    while len(reps) < min(n_reps, dual.m):
        nxt = int(np.argmax(np.where(np.isfinite(D), D, -1.0)))
        g = float(D[nxt])
        if not g > 0.0:
            break
        # Only faces nearer than g to the new representative can get nearer than before.
        d = dijkstra(dual.graph, directed=True, indices=nxt, limit=g)
        np.minimum(D, d, out=D)
        reps.append(nxt)
        G.append(g)
    return np.asarray(reps, dtype=np.int64), np.asarray(G)


def _medoids(graph: sp.csr_matrix, labels: np.ndarray, n_labels: int, areas: np.ndarray,
             rng: np.random.Generator, n_anchors: int) -> np.ndarray:
    """Approximate medoid (face minimising the area-weighted sum of distances) of each label.

    ``graph`` must not link different labels. The sum over all faces is estimated by the sum of
    distances to ``n_anchors`` faces of each label drawn at random with probability proportional
    to their area (one multi-source Dijkstra run per anchor, for all labels at once).
    """
    total = np.zeros(len(labels))
    for _ in range(n_anchors):
        with np.errstate(divide="ignore"):
            key = np.log(rng.random(len(labels))) / areas     # weighted draw: largest key wins
        anchor = _group_argmax(key, labels, n_labels)
        total += _distance(graph, anchor[anchor >= 0])
    return _group_argmax(-total, labels, n_labels)


def _refine_representatives(dual: _Dual, reps: np.ndarray, areas: np.ndarray,
                            rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray,
                                                                np.ndarray]:
    """k-medoid iterations: assign faces to the nearest representative, move each representative
    to the (approximate) medoid of its faces. The medoid, unlike the minimax centre, stays in
    the bulk of a patch rather than on a concave crease that the patch straddles.

    The medoids are estimated (see :func:`_medoids`), so a move is kept only when it lowers the
    k-medoid objective ``sum(area * distance to the nearest representative)``, which the
    assignment gives for free; :data:`_CENTER_ITERATIONS` tries, each from the best so far.

    Returns ``reps (k,)``, ``labels (m,)`` (index into ``reps``) and ``dist (m,)`` (to the own
    representative).
    """
    k = len(reps)
    dist, labels = _nearest(dual.graph, reps)
    cost = float(np.dot(areas, dist))
    for _ in range(_CENTER_ITERATIONS):
        new = _medoids(dual.restricted(labels), labels, k, areas, rng, _MEDOID_ANCHORS)
        new = np.where(new >= 0, new, reps)
        if np.array_equal(new, reps) or len(np.unique(new)) < k:
            continue
        new_dist, new_labels = _nearest(dual.graph, new)
        new_cost = float(np.dot(areas, new_dist))
        if new_cost < cost:
            reps, labels, dist, cost = new, new_labels, new_dist, new_cost
    return reps, labels, dist


def _cut_capacities(dual: _Dual) -> np.ndarray:
    """Capacity of each link for the minimum cuts: ``(length / mean length) / (1 + ang /
    mean(ang))`` (Katz-Tal's ``1 / (1 + AngDist / avg AngDist)``, times the edge length so that a
    cut costs its length on a smooth surface). Small at concave edges, so cuts follow them."""
    mean_ang = dual.ang_dist.mean() if dual.ang_dist.size else 0.0
    cap = dual.length / max(dual.length.mean() if dual.length.size else 1.0, _TINY)
    if mean_ang > _TINY:
        cap = cap / (1.0 + dual.ang_dist / mean_ang)
    return cap


def _fuzzy_cuts(dual: _Dual, reps: np.ndarray, labels: np.ndarray, dist: np.ndarray,
                eps: float) -> np.ndarray:
    """Move each boundary between two neighbouring patches onto a minimum cut [Kat03].

    For the patches ``p, q`` with representatives at distances ``d_p, d_q``, the fuzzy band is
    the set of their faces with ``|d_p / (d_p + d_q) - 1/2| < eps``. The band's faces next to the
    rest of ``p`` are tied to a source, those next to the rest of ``q`` to a sink, and the band's
    links get the capacities of :func:`_cut_capacities`; after a maximum flow, band faces the
    source still reaches go to ``p``, those that still reach the sink to ``q``, and the others keep
    their label. Pairs are processed in order, each seeing the labels left by the ones before.
    The work per pair is proportional to the faces near the two patches, not to the mesh.
    """
    k = len(reps)
    f1, f2 = dual.faces[:, 0], dual.faces[:, 1]
    l1, l2 = labels[f1], labels[f2]
    cross = l1 != l2
    if not np.any(cross):
        return labels
    pq = np.unique(np.sort(np.column_stack([l1[cross], l2[cross]]), axis=1), axis=0)
    radius = np.zeros(k)
    finite = np.isfinite(dist)
    np.maximum.at(radius, labels[finite], dist[finite])
    reach = radius.copy()                       # largest radius among a patch and its neighbours
    np.maximum.at(reach, pq[:, 0], radius[pq[:, 1]])
    np.maximum.at(reach, pq[:, 1], radius[pq[:, 0]])
    # A band face of (p, q) has d_p <= (1/2 + eps) / (1/2 - eps) * d_q, and d_q <= radius[q].
    stretch = (0.5 + eps) / (0.5 - eps) * (1.0 + 1e-9)
    fields: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def field(p: int) -> tuple[np.ndarray, np.ndarray]:
        """Faces within reach of representative ``p`` (sorted) and their distances."""
        if p not in fields:
            d = dijkstra(dual.graph, directed=True, indices=int(reps[p]),
                         limit=stretch * reach[p])
            idx = np.flatnonzero(np.isfinite(d))
            fields[p] = (idx, d[idx])
        return fields[p]

    capacity = _symmetric(dual.m, dual.faces, _cut_capacities(dual))
    labels = labels.copy()
    local = np.full(dual.m, -1, dtype=np.int64)         # scratch: band face -> network node
    for p, q in pq:
        ip, dp = field(int(p))
        iq, dq = field(int(q))
        cand, ap, aq = np.intersect1d(ip, iq, assume_unique=True, return_indices=True)
        dp, dq = dp[ap], dq[aq]
        lab = labels[cand]
        mine = (lab == p) | (lab == q)
        with np.errstate(invalid="ignore", divide="ignore"):
            member = dp / (dp + dq)
        in_band = mine & (np.abs(member - 0.5) < eps) & (cand != reps[p]) & (cand != reps[q])
        band_idx = cand[in_band]
        nb = band_idx.size
        if nb == 0:
            continue
        local[band_idx] = np.arange(nb)
        rows = capacity[band_idx]                       # all links of the band faces
        owner = np.repeat(np.arange(nb), np.diff(rows.indptr))
        nbr, c = rows.indices, rows.data
        nbr_local = local[nbr]
        nbr_lab = labels[nbr]
        inner = nbr_local >= 0
        to_s = np.unique(owner[~inner & (nbr_lab == p)])
        to_t = np.setdiff1d(np.unique(owner[~inner & (nbr_lab == q)]), to_s, assume_unique=True)
        local[band_idx] = -1
        if to_s.size == 0 or to_t.size == 0:
            continue
        c = c[inner]
        scale = min(100.0, 2.0**28 / max(c.sum(), _TINY))
        ci = np.maximum(1, np.rint(c * scale)).astype(np.int64)
        big = int(ci.sum()) + 1
        S, T = nb, nb + 1
        net_rows = np.concatenate([owner[inner], np.full(to_s.size, S), to_t])
        net_cols = np.concatenate([nbr_local[inner], to_s, np.full(to_t.size, T)])
        data = np.concatenate([ci, np.full(to_s.size + to_t.size, big)]).astype(np.int32)
        net = sp.csr_matrix((data, (net_rows, net_cols)), shape=(nb + 2, nb + 2))
        flow = maximum_flow(net, S, T).flow
        residual = (net.astype(np.int64) - flow.astype(np.int64)).tocsr()
        residual.data = (residual.data > 0).astype(np.int8)
        residual.eliminate_zeros()
        side_s = breadth_first_order(residual, S, directed=True, return_predecessors=False)
        side_t = breadth_first_order(residual.T.tocsr(), T, directed=True,
                                     return_predecessors=False)
        labels[band_idx[side_s[side_s < nb]]] = p
        labels[band_idx[side_t[side_t < nb]]] = q
    return labels


def _make_connected(dual: _Dual, labels: np.ndarray, comp: np.ndarray,
                    areas: np.ndarray) -> np.ndarray:
    """Make every label one connected piece of faces.

    The largest piece (by area) of each label keeps it; in a connected component of the mesh that
    holds no such piece, its largest piece gets a new label. Every other piece joins the kept
    piece it shares the longest boundary with, repeatedly until none is left (each round absorbs
    the pieces next to a kept one; components are connected, so this ends).
    """
    labels = labels.copy()
    f1, f2 = dual.faces[:, 0], dual.faces[:, 1]
    for _ in range(dual.m + 1):
        same = labels[f1] == labels[f2]
        n_pieces, piece = connected_components(
            _symmetric(dual.m, dual.faces[same], np.ones(int(same.sum()))), directed=False)
        piece = piece.astype(np.int64)
        first = np.full(n_pieces, dual.m, dtype=np.int64)
        np.minimum.at(first, piece, np.arange(dual.m))
        piece_label = labels[first]
        piece_area = np.bincount(piece, weights=areas, minlength=n_pieces)
        n_lab = int(labels.max()) + 1
        keep = np.zeros(n_pieces, dtype=bool)
        largest = _group_argmax(piece_area, piece_label, n_lab)
        keep[largest[largest >= 0]] = True
        piece_comp = comp[first]
        n_comp = int(comp.max()) + 1
        has_kept = np.bincount(piece_comp[keep], minlength=n_comp) > 0
        if not np.all(has_kept):
            orphan = _group_argmax(np.where(has_kept[piece_comp], -np.inf, piece_area),
                                   piece_comp, n_comp)
            orphan = orphan[~has_kept]
            keep[orphan] = True
            piece_label = piece_label.copy()
            piece_label[orphan] = n_lab + np.arange(orphan.size)
        if np.all(keep):
            return piece_label[piece]
        # Boundary length between each loose piece and each kept neighbour.
        p1, p2 = piece[f1], piece[f2]
        diff = p1 != p2
        src = np.concatenate([p1[diff], p2[diff]])
        dst = np.concatenate([p2[diff], p1[diff]])
        ln = np.concatenate([dual.length[diff], dual.length[diff]])
        ok = ~keep[src] & keep[dst]
        M = sp.csr_matrix((ln[ok] + _TINY, (src[ok], dst[ok])), shape=(n_pieces, n_pieces))
        M.sum_duplicates()
        rows = np.repeat(np.arange(n_pieces), np.diff(M.indptr))
        best = _group_argmax(M.data, rows, n_pieces)      # position in M.data, -1 if none
        movers = np.flatnonzero(best >= 0)
        target = piece_label.copy()
        target[movers] = piece_label[M.indices[best[movers]]]
        labels = target[piece]
    raise RuntimeError("patch connectivity clean-up did not converge")  # pragma: no cover


def _merge_small(dual: _Dual, labels: np.ndarray, areas: np.ndarray,
                 min_area: float) -> np.ndarray:
    """Merge patches smaller than ``min_area`` (smallest first) into the neighbour they share the
    longest boundary with; a patch with no neighbour (a whole small component) stays."""
    labels = _relabel_consecutive(labels)
    k = int(labels.max()) + 1
    for _ in range(k):
        area = np.bincount(labels, weights=areas, minlength=k)
        L = _boundary_lengths(dual, labels, k)
        has_nbr = np.diff(L.indptr) > 0
        small = np.flatnonzero((area < min_area) & (area > 0) & has_nbr)
        if small.size == 0:
            break
        s = small[np.argmin(area[small])]
        row = L.getrow(s)
        target = row.indices[np.argmax(row.data)]
        labels = np.where(labels == s, target, labels)
    return _relabel_consecutive(labels)


def _concavity_of_cut(dual: _Dual, labels: np.ndarray, total_area: float) -> tuple[float, float]:
    """How concave the patch boundaries are, against the edges of a smooth surface.

    Returns ``(turn, smooth)``, both in radians: ``turn`` is the length-weighted mean concave
    dihedral angle ``max(0, -angle)`` over the patch-boundary edges; ``smooth = D * h`` is what
    an edge of a smooth surface with the mesh's mean concave curvature would have, with
    ``D = sum(|e| max(0, -angle)) / area`` that curvature density (the concave part of twice the
    mean curvature, by Steiner's formula) and ``h`` the mean distance between neighbouring face
    centroids. On a crease ``turn`` is the crease angle whatever the resolution, while on a
    uniformly curved or noisy surface ``turn / smooth`` stays about 1 for any cut, so the ratio
    tells creases from curvature and noise.
    """
    concave = np.maximum(0.0, -dual.angle)
    cross = labels[dual.faces[:, 0]] != labels[dual.faces[:, 1]]
    cut_length = dual.length[cross].sum()
    turn = float(np.dot(dual.length[cross], concave[cross]) / cut_length) if cut_length > 0 else 0.0
    density = float(np.dot(dual.length, concave) / total_area) if total_area > 0 else 0.0
    return turn, density * dual.mean_step


def _segment_with(dual: _Dual, reps: np.ndarray, comp: np.ndarray, areas: np.ndarray,
                  eps: float, rng: np.random.Generator) -> np.ndarray:
    """Refine ``reps``, assign, cut, clean up: the labels ``(m,)`` for these representatives."""
    reps, labels, dist = _refine_representatives(dual, reps, areas, rng)
    labels = _fuzzy_cuts(dual, reps, labels, dist, eps)
    labels = _make_connected(dual, labels, comp, areas)
    labels = _merge_small(dual, labels, areas, MIN_PATCH_AREA_FRACTION * areas.sum())
    return labels


def segment_patches(V: np.ndarray, F: np.ndarray, patches: int | str = "auto",
                    max_patches: int = 16, seed: int = 0, *, delta: float = DELTA,
                    eta_convex: float = ETA_CONVEX, fuzzy_eps: float = FUZZY_EPS) -> np.ndarray:
    """Split the surface into patches whose boundaries favour concave edges (paper 003, §4.1).

    The paper segments with Katz & Tal's fuzzy cut [Kat03]; this is a flat k-way version of it:

    1. Dual graph: faces are nodes, each interior manifold edge links its two faces with length
       ``delta * geod / mean + (1 - delta) * ang / mean``, ``geod`` the centroid-to-centroid
       distance over the unfolded pair of faces, ``ang = eta * (1 - cos(dihedral))`` with
       ``eta = 1`` at concave and ``eta_convex`` at convex edges, so concave edges are far to
       cross.
    2. Representatives: the approximate 1-centre of each connected component, then farthest-point
       sampling on the dual-graph distances (Dijkstra).
    3. k-medoid refinement: every face goes to its nearest representative, each representative
       moves to the (estimated) medoid of its faces when that lowers the total distance; two
       rounds.
    4. Boundaries: between every two neighbouring patches, the faces of membership
       ``d_p / (d_p + d_q)`` within ``fuzzy_eps`` of 1/2 are re-split by a minimum cut whose
       capacities are the edge length divided by ``1 + ang / mean(ang)``, i.e. cheap at concave
       edges [Kat03] (:func:`scipy.sparse.csgraph.maximum_flow`).
    5. Clean-up: every patch becomes one edge-connected piece (loose pieces join the neighbour
       they share the longest boundary with) and patches under
       :data:`MIN_PATCH_AREA_FRACTION` of the total area merge into the neighbour they share the
       longest boundary with.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions (any unit: all lengths are divided by their means).
    F : (m, 3) int64
        Triangles, consistently oriented with outward normals: the sign of the dihedral angle,
        hence which edges count as concave, depends on it.
    patches : int or "auto"
        Number of patches. An integer ``N`` asks for ``N`` representatives (at least one per
        connected component); the clean-up can merge patches, so fewer may come back. ``"auto"``
        picks ``N`` in ``1 .. max_patches`` by Katz & Tal's rule, the largest drop
        ``G(N) - G(N + 1)`` of the distance ``G`` of each farthest-point representative to the
        previous ones. The split is kept only when its boundaries lie on concave creases: their
        mean concave dihedral angle must be at least 1 degree and at least twice what an edge of
        a smooth surface with the mesh's mean concave curvature would show (a crease keeps its
        angle at any resolution, curvature spreads over many edges); otherwise one patch per
        connected component is returned. A sheet or a sphere without concave creases therefore
        gives one patch, and so do a uniformly concave surface (a cylinder seen from inside) and
        a noisy flat sheet.
    max_patches : int
        Largest ``N`` that ``"auto"`` considers.
    seed : int
        Seed of the random choices (the face each component's first representative is searched
        from, the faces that estimate the medoids); the result is deterministic for a given seed.
    delta, eta_convex, fuzzy_eps : float
        Weight of the geodesic term, ``eta`` at convex edges and half-width of the fuzzy band
        (see :data:`DELTA`, :data:`ETA_CONVEX`, :data:`FUZZY_EPS`).

    Returns
    -------
    labels : (m,) int64
        Patch of each face, ``0 .. N-1``; every patch is connected through edges with exactly two
        faces (on a manifold mesh: edge-connected) and lies in one connected component. Faces
        linked only through non-manifold edges count as separate components.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    m = len(F)
    auto = isinstance(patches, str)
    if auto and patches != "auto":
        raise ValueError(f"patches must be a positive integer or 'auto', not {patches!r}")
    if not auto and (int(patches) != patches or int(patches) < 1):
        raise ValueError(f"patches must be a positive integer or 'auto', not {patches!r}")
    if int(max_patches) < 1:
        raise ValueError(f"max_patches must be at least 1, not {max_patches!r}")
    if not 0.0 < fuzzy_eps < 0.5:
        raise ValueError(f"fuzzy_eps must lie in (0, 0.5), not {fuzzy_eps!r}")
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    dual = _dual_graph(V, F, float(delta), float(eta_convex))
    n_comp, comp = connected_components(dual.graph, directed=False)
    comp = comp.astype(np.int64)
    areas = face_areas(V, F)
    rng = np.random.default_rng(seed)
    wanted = int(max_patches) + 1 if auto else int(patches)
    reps, G = _farthest_points(dual, comp, n_comp, max(wanted, n_comp), rng)
    if not auto:
        return _segment_with(dual, reps, comp, areas, fuzzy_eps, rng)
    # Katz-Tal: N maximising G(N) - G(N + 1), over N = n_comp + 1 .. max_patches (G is 1-based).
    ks = np.arange(n_comp + 1, min(int(max_patches), len(G) - 1) + 1)
    if ks.size:
        drops = G[ks - 1] - G[ks]
        k = int(ks[np.argmax(drops)])
        labels = _segment_with(dual, reps[:k], comp, areas, fuzzy_eps, rng)
        turn, smooth = _concavity_of_cut(dual, labels, float(areas.sum()))
        if (labels.max() + 1 > n_comp and turn >= _AUTO_MIN_TURN
                and turn >= _AUTO_CONCAVITY_RATIO * smooth):
            return labels
    return _relabel_consecutive(comp)


# ----------------------------------------------------------------------------------------------
# Transitional regions and vertex classes
# ----------------------------------------------------------------------------------------------

def transitional_faces(V: np.ndarray, F: np.ndarray, labels: np.ndarray, rings: int = 1,
                       concave_angle_deg: float | None = 20.0) -> np.ndarray:
    """Faces of the transitional regions (paper 003, §4.1 and Fig. 2).

    The paper grows the patch boundaries by the triangles next to them into transitional regions,
    which also cover the concave regions; each vertex there gets its own thickness. Here:

    * seed vertices are the end points of the *patch-boundary edges* (edges whose faces carry
      different labels, non-manifold edges included) and of the interior edges that are concave
      by more than ``concave_angle_deg`` (dihedral angle below ``-concave_angle_deg``, see
      :func:`dihedral_angles`);
    * the faces that use a seed vertex are transitional (for a concave edge these are its two
      faces and the fans around its ends, so the crease's vertices become transitional);
    * the set is then grown ``rings`` times by one vertex ring: every face sharing a vertex with
      a transitional face becomes transitional.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles, consistently oriented with outward normals (for the concavity test).
    labels : (m,) int
        Patch of each face (e.g. from :func:`segment_patches`).
    rings : int
        Extra vertex rings, ``>= 0``; ``0`` keeps only the faces touching the seed vertices.
    concave_angle_deg : float or None
        Concave edges sharper than this many degrees seed transitional regions; ``None``
        switches that off.

    Returns
    -------
    transitional : (m,) bool
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    labels = np.asarray(labels, dtype=np.int64).ravel()
    if labels.shape != (len(F),):
        raise ValueError(f"labels must have one entry per face ({len(F)}), not {labels.shape}")
    if int(rings) != rings or rings < 0:
        raise ValueError(f"rings must be a non-negative integer, not {rings!r}")
    m, n = len(F), len(V)
    if m == 0:
        return np.zeros(0, dtype=bool)
    E, face_edge = edges(F)
    e = len(E)
    side_label = np.repeat(labels, 3)
    lo = np.full(e, np.iinfo(np.int64).max)
    hi = np.full(e, np.iinfo(np.int64).min)
    np.minimum.at(lo, face_edge.ravel(), side_label)
    np.maximum.at(hi, face_edge.ravel(), side_label)
    seed_vertex = np.zeros(n, dtype=bool)
    seed_vertex[E[lo != hi].ravel()] = True
    if concave_angle_deg is not None:
        faces, local, eid = _interior_links(F, face_edge)
        angle, _, _ = _signed_angles(V, F, faces, local)
        sharp = angle < -np.deg2rad(float(concave_angle_deg))
        seed_vertex[E[eid[sharp]].ravel()] = True
    A = vertex_face_adjacency(F, n)                     # (n, m)
    At = A.T.tocsr()
    trans = (At @ seed_vertex.astype(np.float64)) > 0.0
    for _ in range(int(rings)):
        touched = (A @ trans.astype(np.float64)) > 0.0
        trans = (At @ touched.astype(np.float64)) > 0.0
    return trans


def classify_vertices(F: np.ndarray, n: int, labels: np.ndarray,
                      transitional: np.ndarray) -> np.ndarray:
    """Patch of each vertex, or whether it is a transitional vertex (paper 003, §4.1).

    A vertex belongs to patch ``p`` when all its non-transitional incident faces are in ``p``
    (it then shares the patch's single thickness ``alpha_p``). It is transitional (own thickness
    ``beta_i``) when all its incident faces are transitional, or when its non-transitional faces
    lie in more than one patch: no vertex touches two patches.

    Parameters
    ----------
    F : (m, 3) int64
        Triangles.
    n : int
        Number of vertices.
    labels : (m,) int
        Patch of each face, ``>= 0``.
    transitional : (m,) bool
        Transitional faces (e.g. from :func:`transitional_faces`).

    Returns
    -------
    vertex_patch : (n,) int64
        Patch id ``>= 0``; ``-1`` for a transitional vertex; ``-2`` for a vertex no face uses.
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    labels = np.asarray(labels, dtype=np.int64).ravel()
    transitional = np.asarray(transitional, dtype=bool).ravel()
    m = len(F)
    if labels.shape != (m,) or transitional.shape != (m,):
        raise ValueError(f"labels and transitional must have one entry per face ({m}), "
                         f"not {labels.shape} and {transitional.shape}")
    if m and labels.min() < 0:
        raise ValueError("labels must be non-negative")
    n = int(n)
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    keep = ~transitional
    corner_v = F[keep].ravel()
    corner_l = np.repeat(labels[keep], 3)
    lo = np.full(n, np.iinfo(np.int64).max)
    hi = np.full(n, -1, dtype=np.int64)
    np.minimum.at(lo, corner_v, corner_l)
    np.maximum.at(hi, corner_v, corner_l)
    out = np.full(n, -2, dtype=np.int64)
    out[used] = -1
    single = used & (hi >= 0) & (lo == hi)
    out[single] = lo[single]
    return out


@dataclass
class ThicknessRegions:
    """Partition of a shell surface into thickness regions (paper 003, §4.1).

    Attributes
    ----------
    labels : (m,) int64
        Patch of each face. Ids ``0 .. n_patches-1`` are the patches that own at least one
        vertex (one thickness parameter ``alpha`` each); ids ``>= n_patches`` are segments that
        ended up owning no vertex (their faces are all transitional, their thickness comes from
        the vertices' ``beta``).
    transitional : (m,) bool
        Faces of the transitional regions; their thickness is the mean of their vertices'.
    vertex_patch : (n,) int64
        Patch of each vertex (``0 .. n_patches-1``), ``-1`` for a transitional vertex (own
        thickness parameter), ``-2`` for a vertex no face uses.
    n_patches : int
        Number of patch thickness parameters ``n_s``.
    """

    labels: np.ndarray
    transitional: np.ndarray
    vertex_patch: np.ndarray
    n_patches: int

    @property
    def n_transitional_vertices(self) -> int:
        """Number of vertex thickness parameters ``n_t``."""
        return int(np.count_nonzero(self.vertex_patch == -1))


def thickness_regions(V: np.ndarray, F: np.ndarray, patches: int | str = "auto", rings: int = 1,
                      concave_angle_deg: float | None = 20.0, seed: int = 0, *,
                      max_patches: int = 16) -> ThicknessRegions:
    """Patches, transitional regions and vertex classes of a surface (paper 003, §4.1).

    :func:`segment_patches`, then :func:`transitional_faces`, then :func:`classify_vertices`;
    patches are renumbered so that every id ``0 .. n_patches-1`` owns at least one
    non-transitional vertex, in the order of their segment ids. A segment that owns no vertex
    (all its vertices transitional, e.g. a narrow patch swallowed by the rings) is dropped from
    the patch parameters: its faces keep a label, ``>= n_patches``, and are marked transitional
    (all their vertices are transitional, so this changes no vertex's class).

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles, consistently oriented with outward normals.
    patches, seed, max_patches
        As in :func:`segment_patches`.
    rings, concave_angle_deg
        As in :func:`transitional_faces`.

    Returns
    -------
    ThicknessRegions
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    labels = segment_patches(V, F, patches, max_patches=max_patches, seed=seed)
    trans = transitional_faces(V, F, labels, rings=rings, concave_angle_deg=concave_angle_deg)
    vp = classify_vertices(F, len(V), labels, trans)
    k = int(labels.max()) + 1 if labels.size else 0
    owned = np.zeros(k, dtype=bool)
    owned[vp[vp >= 0]] = True
    new_id = np.empty(k, dtype=np.int64)
    n_patches = int(owned.sum())
    new_id[owned] = np.arange(n_patches)
    new_id[~owned] = n_patches + np.arange(k - n_patches)
    labels = new_id[labels]
    trans = trans | (labels >= n_patches)
    vp = np.where(vp >= 0, new_id[np.maximum(vp, 0)], vp)
    return ThicknessRegions(labels=labels, transitional=trans, vertex_patch=vp,
                            n_patches=n_patches)
