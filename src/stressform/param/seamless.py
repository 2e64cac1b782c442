"""Seamless global parametrization of a surface aligned with a cross field.

Route A of the design note *quad-layout* and paper 001 §6.4: a version of mixed-integer
quadrangulation (Bommes, Zimmer, Kobbelt 2009, "Mixed-Integer Quadrangulation", §4-5):

1. **Matching and combing.** Period jumps of the field (:func:`stressform.fields.cross.cross_field_matching`)
   are pushed onto the edges outside a dual spanning tree by rotating each face's representative
   by quarter turns (combing), so tree edges carry no jump.
2. **Cut graph.** The primal edges outside the dual tree, pruned of dangling branches that end at
   regular interior vertices, cut the surface into a topological disc through all singular
   vertices (and to the boundary). Pruned edges carry no jump after combing.
3. **Unknowns** ``(u, v)`` per *wedge*: the corners of one vertex that remain connected after
   cutting. The cut graph splits into *seam chains* between nodes (singular vertices, boundary
   vertices, branch points); across chain ``c`` the two sides are related by
   ``x_R = Rot(r_c) x_L + t_c`` with ``Rot(r)`` a rotation by ``r`` quarter turns in (u, v) and
   ``t_c`` an integer vector. The wedges on the right of chain interiors are eliminated with this
   relation; the wedges at nodes and the ``t_c`` are the small set of "special" unknowns ``s``,
   tied by the transition relations at the nodes (linear equality constraints ``C s = 0``).
4. **Energy** ``sum_f w_f A_f (|grad u - X_f / H|^2 + |grad v - Y_f / H|^2)`` (Bommes et al. eq. 4),
   ``X_f, Y_f = n x X_f`` the combed field directions, ``H`` the cell size, ``w_f`` a stiffening
   weight (1, raised on folded faces).
5. **Integers** (``t_c``, the singular vertices' ``(u, v)`` so that they sit on grid points, a pin
   per singularity-free component, boundary levels) by greedy rounding, singular positions and
   levels first: the free wedge unknowns are eliminated by
   one sparse Cholesky factorization (Schur complement onto ``s``); then on the dense system of
   ``s`` a batch of the variables nearest to integers is fixed per step and the constrained least-
   squares problem re-solved (null-space method, the null-space basis updated by Householder
   reflections as variables get fixed).
6. **Boundary alignment.** Runs of boundary edges (at least :data:`BOUNDARY_MIN_RUN` cells
   long) along a field direction become iso-lines: the constant coordinate of their wedges is
   one integer "level" unknown per run (Bommes et al. §4). Where that folds the map (small holes,
   jagged outlines) the solve is repeated without it and the map with fewer folds kept.
7. **Folds.** Triangles whose parametric area is not positive are counted; if any, their
   weights (and their neighbours') are multiplied by :data:`STIFFENING_FACTOR` and the free
   unknowns solved again with the integers kept, up to :data:`STIFFENING_ROUNDS` times (Bommes
   et al. §5.2 "stiffening"), the round with the fewest folds kept; folds left after that get a
   local uniform-weight re-embedding (:func:`_untangle`) where it removes some.
8. **Singularities closer than the cell size** are cancelled in pairs or moved onto the boundary
   before all this (:func:`_cancel_close_singularities`).

The result is per-corner ``(u, v)`` in units of the cell size, seamless: across every interior
edge the two faces' values differ by a grid automorphism ``x -> Rot(r) x + t``, ``t`` integer, so
the integer iso-lines match across seams and :mod:`stressform.param.extract` can extract them.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numba
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import breadth_first_order, connected_components

from stressform.fields.cross import (
    cross_angles,
    cross_field_matching,
    cross_field_singularities,
    face_frames,
    interior_edge_faces,
    interior_vertices,
    vertex_angle_defects,
)
from stressform.geometry.topology import face_areas
from stressform.linalg.solvers import make_solver

logger = logging.getLogger(__name__)

__all__ = ["SeamlessMap", "parametric_areas", "rotate_quarter", "seamless_parametrization"]

#: Factor by which the energy weight of folded faces (and their edge neighbours) grows per
#: stiffening round; Bommes et al. 2009 §5.2 raise it gradually, 5 reaches a fold-free map in
#: a few rounds when one exists at the given cell size.
STIFFENING_FACTOR = 5.0

#: Most stiffening rounds (each costs one factorization of the free block; the integers found
#: in the first solve are kept).
STIFFENING_ROUNDS = 4

#: Vertex rings around folded faces re-embedded by :func:`_untangle` on the first try (one
#: more ring on each further try), and the number of tries.
UNTANGLE_RINGS = 2
UNTANGLE_TRIES = 4

#: Fraction of the still-free integer variables fixed per greedy rounding step (at least one).
#: Bommes et al. fix one at a time; a quarter keeps the quality (the nearest-to-integer ones
#: hardly move when the others are fixed) at a few tens of dense solves.
ROUNDING_BATCH = 0.25

#: A variable counts as determined by the constraints when its row of the null-space basis is
#: shorter than this (the basis is orthonormal, entries are O(1)).
DETERMINED_TOL = 1e-9

#: Eigenvalues of the dense reduced system below this fraction of the largest diagonal entry of
#: the energy count as zero (the global translation null space before the first integer is
#: fixed); the solve is exact on the rest.
DENSE_REGULARIZATION = 1e-10

#: Singularities of opposite index closer than this many cell sizes cancel, and singularities
#: this close to the surface boundary move onto it (:func:`_cancel_close_singularities`):
#: rounding puts singularities on grid points one cell apart, so two closer than about half a
#: cell collapse the triangles between them (degenerate, folded cells).
SINGULARITY_MERGE = 0.5

#: A boundary edge whose direction is within this angle (degrees) of one of the field's
#: directions in its face is *aligned*: runs of aligned edges become iso-lines (Bommes et al.
#: 2009 §4, boundary alignment), so that no sliver cells line the boundary.
BOUNDARY_ALIGN_DEG = 5.0

#: Only runs of aligned boundary edges at least this many cells long are made iso-lines: a
#: shorter run (a step of a jagged scan boundary) would pin a grid line to a detail smaller
#: than a cell.
BOUNDARY_MIN_RUN = 2.0

#: Columns per block when forming the Schur complement (bounds memory to
#: ``n_free * SCHUR_BLOCK * 8`` bytes).
SCHUR_BLOCK = 256


def rotate_quarter(x: np.ndarray, r: np.ndarray | int) -> np.ndarray:
    """Rotate points of the (u, v) plane by ``r`` quarter turns counter-clockwise.

    Parameters
    ----------
    x : (..., 2) float64
    r : int or (...) int
        Quarter turns, any integer (taken mod 4).

    Returns
    -------
    (..., 2) float64: ``r=1`` maps ``(u, v)`` to ``(-v, u)``.
    """
    x = np.asarray(x, dtype=np.float64)
    r = np.asarray(r) % 4
    u, v = x[..., 0], x[..., 1]
    cu = np.where(r == 0, u, np.where(r == 1, -v, np.where(r == 2, -u, v)))
    cv = np.where(r == 0, v, np.where(r == 1, u, np.where(r == 2, -v, -u)))
    return np.stack([cu, cv], axis=-1)


def parametric_areas(uv: np.ndarray) -> np.ndarray:
    """Signed area of each face in the (u, v) plane: ``uv (m, 3, 2)`` per corner -> ``(m,)``."""
    a, b, c = uv[:, 0], uv[:, 1], uv[:, 2]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


@dataclass
class SeamlessMap:
    """Result of :func:`seamless_parametrization`.

    Attributes
    ----------
    uv : (m, 3, 2) float64
        ``(u, v)`` of every face corner, in cell units (grid lines at integers).
    singular_vertices : (s,) int64
        Vertices with non-zero index.
    singular_index : (s,) int64
        Their index in quarter turns (+1: valence 3, -1: valence 5).
    cut_edges : (c, 2) int64
        Vertex pairs of the seam edges.
    folds : int
        Faces of positive area whose parametric area is not positive.
    energy : float
        Final value of the (weighted) alignment energy, in mesh units^2 (area times squared
        gradient error in cells per mesh unit, times H^2 is dimensionless per cell).
    rounding_error : float
        Largest distance of an integer variable to its integer after rounding (should be ~1e-12).
    info : dict
        Counts (wedges, chains, integer variables, rounding steps, stiffening rounds) and timings.
    """

    uv: np.ndarray
    singular_vertices: np.ndarray
    singular_index: np.ndarray
    cut_edges: np.ndarray
    folds: int
    energy: float
    rounding_error: float
    info: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------------------------
# Combinatorics: dual tree, combing, cut graph, wedges, chains
# ----------------------------------------------------------------------------------------------

def _tree_potential(parent: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Sum of ``delta`` along the path from each node to its tree root (pointer jumping).

    ``parent[i] < 0`` at roots, ``delta[i]`` belongs to the edge ``i -> parent[i]`` (0 at roots).
    ``O(log depth)`` vectorized passes.
    """
    acc = np.where(parent >= 0, delta, 0).astype(np.int64)
    nxt = parent.copy()
    while np.any(nxt >= 0):
        live = nxt >= 0
        acc[live] += acc[nxt[live]]
        nxt[live] = nxt[nxt[live]]
    return acc


def _dual_spanning_tree(m: int, edge_faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Breadth-first spanning forest of the face adjacency over the interior edges.

    Returns ``parent (m,)`` (``-1`` at roots), ``parent_edge (m,)`` (index of the interior edge
    to the parent, ``-1`` at roots) and ``tree (k,) bool`` (edges in the forest).
    """
    k = len(edge_faces)
    f, g = edge_faces[:, 0], edge_faces[:, 1]
    # edge ids stored as data + 1 so that they survive as explicit entries
    adj = sp.csr_matrix((np.concatenate([np.arange(k), np.arange(k)]) + 1.0,
                         (np.concatenate([f, g]), np.concatenate([g, f]))), shape=(m, m))
    _, comp = connected_components(adj, directed=False)
    parent = np.full(m, -1, dtype=np.int64)
    # one BFS per component, from its first face (a loop over components, not faces)
    roots = np.unique(comp, return_index=True)[1]
    for r in roots:
        order, pred = breadth_first_order(adj, int(r), directed=False, return_predecessors=True)
        sel = order[1:]
        parent[sel] = pred[sel]
    child = np.flatnonzero(parent >= 0)
    parent_edge = np.full(m, -1, dtype=np.int64)
    # the edge between child and parent: look it up in the adjacency's data
    parent_edge[child] = np.asarray(adj[child, parent[child]]).ravel().astype(np.int64) - 1
    tree = np.zeros(k, dtype=bool)
    tree[parent_edge[child]] = True
    return parent, parent_edge, tree


@numba.njit(cache=True)
def _prune_cut(n, ev, alive, terminal):
    """Peel dangling cut edges: repeatedly remove an edge at a non-terminal vertex of cut degree
    one. ``ev (k, 2)`` edge vertices, ``alive (k,) bool`` (modified in place)."""
    k = ev.shape[0]
    deg = np.zeros(n, np.int64)
    for e in range(k):
        if alive[e]:
            deg[ev[e, 0]] += 1
            deg[ev[e, 1]] += 1
    # CSR of vertex -> edges
    start = np.zeros(n + 1, np.int64)
    for e in range(k):
        start[ev[e, 0] + 1] += 1
        start[ev[e, 1] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    inc = np.empty(2 * k, np.int64)
    for e in range(k):
        for j in range(2):
            v = ev[e, j]
            inc[fill[v]] = e
            fill[v] += 1
    stack = np.empty(n, np.int64)
    top = 0
    for v in range(n):
        if deg[v] == 1 and not terminal[v]:
            stack[top] = v
            top += 1
    while top > 0:
        top -= 1
        v = stack[top]
        if deg[v] != 1:
            continue
        for q in range(start[v], start[v + 1]):
            e = inc[q]
            if alive[e]:
                alive[e] = False
                deg[v] -= 1
                u = ev[e, 0] if ev[e, 1] == v else ev[e, 1]
                deg[u] -= 1
                if deg[u] == 1 and not terminal[u]:
                    stack[top] = u
                    top += 1
                break
    return alive


def _corner_at(F: np.ndarray, faces: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Corner index ``3*f + k`` with ``F[f, k] == vertex`` for paired arrays: ``(p,)``."""
    k = np.argmax(F[faces] == vertices[:, None], axis=1)
    return 3 * faces + k


def _wedges(F: np.ndarray, edge_faces: np.ndarray, edge_vertices: np.ndarray,
            joined: np.ndarray) -> np.ndarray:
    """Wedge label of every corner: corners at one vertex joined across the ``joined`` interior
    edges share a label. ``(3m,)`` int64, labels ``0 .. W-1``."""
    f, g = edge_faces[joined, 0], edge_faces[joined, 1]
    a, b = edge_vertices[joined, 0], edge_vertices[joined, 1]
    c0 = np.concatenate([_corner_at(F, f, a), _corner_at(F, f, b)])
    c1 = np.concatenate([_corner_at(F, g, a), _corner_at(F, g, b)])
    nc = 3 * len(F)
    graph = sp.coo_matrix((np.ones(c0.size), (c0, c1)), shape=(nc, nc))
    return connected_components(graph, directed=False)[1].astype(np.int64)


def _chains(n: int, cut_ev: np.ndarray, node: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split the cut edges into chains between node vertices and orient each chain.

    Parameters
    ----------
    n : number of vertices
    cut_ev : (c, 2) int64 cut edges ``(a, b)``
    node : (n,) bool node vertices (modified in place: one vertex is added on every closed chain
        that has none)

    Returns
    -------
    chain : (c,) int64 chain of each cut edge, ``0 .. nc-1``
    flip : (c,) bool True where the edge runs against its chain's direction
    node : (n,) bool
    """
    c = len(cut_ev)
    if c == 0:
        return np.zeros(0, np.int64), np.zeros(0, bool), node
    for _ in range(2):
        ends = cut_ev.ravel()                           # (2c,): end j of edge e at 2e + j
        inner = ~node[ends]
        order = np.argsort(ends, kind="stable")
        sel = order[inner[order]]
        # at an inner vertex exactly two edge-ends meet: pair consecutive ones
        pairs = sel.reshape(-1, 2)
        e0, e1 = pairs[:, 0] // 2, pairs[:, 1] // 2
        graph = sp.coo_matrix((np.ones(len(e0)), (e0, e1)), shape=(c, c))
        nch, chain = connected_components(graph, directed=False)
        has_node = np.zeros(nch, dtype=bool)
        has_node[chain[node[cut_ev[:, 0]] | node[cut_ev[:, 1]]]] = True
        if has_node.all():
            break
        # closed loops of regular vertices: make the smallest vertex of each a node
        loop_first = np.full(nch, n, dtype=np.int64)
        np.minimum.at(loop_first, chain, cut_ev.min(axis=1))
        node[loop_first[~has_node]] = True
    # orientation: ends paired at an inner vertex agree when one is a head and the other a tail
    same = (pairs[:, 0] % 2) != (pairs[:, 1] % 2)
    # double cover: (e, s) with s = flipped; node id e + s*c
    r = np.concatenate([e0, e0 + c])
    q = np.concatenate([np.where(same, e1, e1 + c), np.where(same, e1 + c, e1)])
    cover = sp.coo_matrix((np.ones(len(r)), (r, q)), shape=(2 * c, 2 * c))
    _, lab = connected_components(cover, directed=False)
    first = np.full(nch, c, dtype=np.int64)
    np.minimum.at(first, chain, np.arange(c))
    flip = lab[np.arange(c)] != lab[first[chain]]
    return chain.astype(np.int64), flip, node


# ----------------------------------------------------------------------------------------------
# Dense constrained rounding
# ----------------------------------------------------------------------------------------------

def _householder_drop(N: np.ndarray, row: np.ndarray) -> np.ndarray:
    """Orthonormal basis of ``{N z : row . z = 0}`` from an orthonormal basis ``N (p, k)``."""
    k = N.shape[1]
    v = row / np.linalg.norm(row)
    e = np.zeros(k)
    e[0] = 1.0
    sign = 1.0 if v[0] >= 0 else -1.0
    w = v + sign * e                                   # reflect v onto -sign * e0
    w /= np.linalg.norm(w)
    NH = N - 2.0 * np.outer(N @ w, w)
    return NH[:, 1:]


def _psd_solve(A: np.ndarray, b: np.ndarray, tol: float) -> np.ndarray:
    """Minimum-norm solution of ``A z = b`` for a symmetric positive semi-definite ``A``:
    eigen-directions with eigenvalue below ``tol`` (the translation null space before the first
    integer is fixed) are left out, the others solved exactly (no regularization bias)."""
    A = 0.5 * (A + A.T)
    try:                                                # positive definite: Cholesky (fast path)
        c, low = sla.cho_factor(A, check_finite=False)
        if np.min(np.abs(np.diag(c))) ** 2 > tol:
            return sla.cho_solve((c, low), b, check_finite=False)
    except np.linalg.LinAlgError:
        pass
    w, U = np.linalg.eigh(A)
    keep = w > tol
    return U[:, keep] @ ((U[:, keep].T @ b) / w[keep])


def _greedy_rounding(Q: np.ndarray, g: np.ndarray, C: np.ndarray, integer: np.ndarray,
                     scale: float, progress=None, group: np.ndarray | None = None
                     ) -> tuple[np.ndarray, int, float]:
    """Minimize ``1/2 s^T Q s - g^T s`` subject to ``C s = 0`` and ``s[integer]`` integer, greedily.

    ``group (len(integer),)``: variables of group 0 are rounded before the others.

    ``scale`` is a typical diagonal entry of the unreduced energy (the regularization is
    :data:`DENSE_REGULARIZATION` times it).

    Returns ``s``, the number of rounding steps and the largest distance of an integer variable
    to the nearest integer in the result (variables determined by the others included).
    """
    p = len(g)
    if C.shape[0]:
        _, S, Vt = np.linalg.svd(C, full_matrices=True)
        rank = int(np.sum(S > 1e-10 * max(S[0], 1.0)))
        N = Vt[rank:].T.copy()
    else:
        N = np.eye(p)
    s_p = np.zeros(p)
    reg = DENSE_REGULARIZATION * scale
    fixed = np.zeros(p, dtype=bool)
    steps = 0
    next_report = 0                  # progress about every quarter of the integers
    integer = np.asarray(integer, dtype=np.int64)
    while True:
        k = N.shape[1]
        if k:
            z = _psd_solve(N.T @ Q @ N, N.T @ (g - Q @ s_p), reg)
            s = s_p + N @ z
        else:
            s = s_p.copy()
        free = integer[~fixed[integer]]
        # singular positions first: once the translations are integer they may pin a singular
        # vertex to a half-integer point (the closure (I - Rot) x = t at a cone)
        first_group = free[group[~fixed[integer]] == 0] if group is not None else free
        if len(first_group) and k and np.any(np.linalg.norm(N[first_group], axis=1) > DETERMINED_TOL):
            free = first_group
        if k:
            free = free[np.linalg.norm(N[free], axis=1) > DETERMINED_TOL]
        else:
            free = free[:0]
        if len(free) == 0:
            break
        steps += 1
        dist = np.abs(s[free] - np.rint(s[free]))
        nb = max(1, int(math.ceil(ROUNDING_BATCH * len(free))))
        batch = free[np.argsort(dist, kind="stable")[:nb]]
        for i in batch:
            row = N[i]
            nr2 = float(row @ row)
            if nr2 <= DETERMINED_TOL ** 2:
                continue
            val = float(np.rint(s[i]))
            s_p = s_p + (val - s_p[i]) / nr2 * (N @ row)
            N = _householder_drop(N, row)
            fixed[i] = True
        done = int(fixed[integer].sum())
        if progress is not None and (done >= next_report or done == len(integer)):
            progress(f"rounding: {done} of {len(integer)} integer variables fixed")
            next_report = done + max(1, len(integer) // 4)
    err = float(np.max(np.abs(s[integer] - np.rint(s[integer])), initial=0.0))
    s[integer] = np.where(np.abs(s[integer] - np.rint(s[integer])) < 1e-6, np.rint(s[integer]),
                          s[integer])
    return s, steps, err


# ----------------------------------------------------------------------------------------------
# Singularities closer than the cell size
# ----------------------------------------------------------------------------------------------

def _cancel_close_singularities(V: np.ndarray, edge_vertices: np.ndarray, jump: np.ndarray,
                                index: np.ndarray, boundary: np.ndarray, radius: float
                                ) -> tuple[np.ndarray, np.ndarray, int]:
    """Cancel or merge singularities closer than ``radius``, move those near the boundary onto it.

    A layout with spacing ``H`` cannot resolve two singularities of opposite index closer than
    a fraction of ``H``: rounding puts them on one grid point and the triangles between them
    collapse. Adding one quarter turn to the period jumps of the edges on the shortest path
    between them moves one unit of index from one end to the other (the index of a vertex is
    the sum of the mismatches around it, module notes of :mod:`stressform.fields.cross`), so
    both vanish; a singularity near the boundary is moved onto it the same way (boundary
    vertices carry no index). Two of the same sign merge into one of index +-2 (they would
    otherwise be rounded onto one grid point with the triangles between them collapsed).
    Pairs are taken closest first. The field itself is not changed: the parametrization then fits
    a field whose matching twists by a quarter turn across those few edges.

    Parameters
    ----------
    V : (n, 3) vertex positions
    edge_vertices : (k, 2) interior edges ``(a, b)`` as in :func:`cross_field_matching`
    jump : (k,) period jumps (copied, not modified)
    index : (n,) vertex indices in quarter turns (copied)
    boundary : (n,) bool vertices that absorb index (surface boundary)
    radius : float, mesh units

    Returns
    -------
    jump, index, moved : the new jumps and indices, and the number of index units moved.
    """
    from scipy.sparse.csgraph import dijkstra

    jump = jump.copy()
    index = index.copy()
    n = len(V)
    a, b = edge_vertices[:, 0], edge_vertices[:, 1]
    length = np.linalg.norm(V[b] - V[a], axis=1)
    graph = sp.csr_matrix((np.concatenate([length, length]) + 1e-300,
                           (np.concatenate([a, b]), np.concatenate([b, a]))), shape=(n, n))
    eid = sp.csr_matrix((np.concatenate([np.arange(len(a)), np.arange(len(a))]) + 1.0,
                         (np.concatenate([a, b]), np.concatenate([b, a]))), shape=(n, n))
    moved = 0
    for _ in range(4):                                  # |index| <= 4 needs at most 4 passes
        sing = np.flatnonzero(index != 0)
        if len(sing) == 0 or not np.isfinite(radius) or radius <= 0:
            break
        dist, pred = dijkstra(graph, directed=False, indices=sing, limit=radius,
                              return_predecessors=True)
        # candidate targets: opposite singularities and boundary vertices
        rows, cols = np.nonzero(np.isfinite(dist))
        d = dist[rows, cols]
        src, dst = sing[rows], cols
        ok = (src != dst) & ((index[dst] != 0) | boundary[dst])
        rows, src, dst, d = rows[ok], src[ok], dst[ok], d[ok]
        if len(d) == 0:
            break
        order = np.argsort(d, kind="stable")
        any_move = False
        for q in order:                                 # a loop over close pairs, not vertices
            s0, t0 = src[q], dst[q]
            if index[s0] == 0 or not (index[t0] != 0 or boundary[t0]):
                continue
            if index[t0] * index[s0] > 0 and (abs(index[t0]) >= 2 or abs(index[s0]) >= 2):
                continue                                # merge same-sign pairs up to index 2
            unit = 1 if index[s0] > 0 else -1
            # walk from t0 back to s0; move one unit of index from s0 to t0 along the path
            path = [t0]
            while path[-1] != s0:
                path.append(pred[rows[q], path[-1]])
            path = path[::-1]
            for x, y in zip(path[:-1], path[1:]):
                e = int(eid[x, y]) - 1
                # +1 on the jump of edge (a, b) lowers index(b) and raises index(a) by one
                jump[e] += -unit if a[e] == x else unit
            jump %= 4
            index[s0] -= unit
            if not boundary[t0]:
                index[t0] += unit
            moved += 1
            any_move = True
        if not any_move:
            break
    return jump, index, moved


# ----------------------------------------------------------------------------------------------
# The parametrization
# ----------------------------------------------------------------------------------------------

def _gradient_operator(V: np.ndarray, F: np.ndarray, e1: np.ndarray, e2: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Per-face gradients of the three hat functions in the face frame: ``(m, 3, 2)``, and the
    areas ``(m,)``."""
    P = V[F]
    x = np.einsum("fkd,fd->fk", P - P[:, :1], e1)
    y = np.einsum("fkd,fd->fk", P - P[:, :1], e2)
    p = np.stack([x, y], axis=-1)                      # (m, 3, 2) local coords
    area2 = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - \
            (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])
    safe = np.where(np.abs(area2) > 0, area2, 1.0)
    grad = np.empty((len(F), 3, 2))
    for k in range(3):
        edge = p[:, (k + 2) % 3] - p[:, (k + 1) % 3]   # opposite edge, CCW
        grad[:, k, 0] = -edge[:, 1] / safe
        grad[:, k, 1] = edge[:, 0] / safe
    grad[area2 == 0] = 0.0
    return grad, 0.5 * np.abs(area2)


def _boundary_levels(V, F, edge_faces, theta_c, e1, e2, wedge, W):
    """Runs of field-aligned boundary edges and their constant coordinate.

    A boundary side ``a -> b`` of face ``f`` is aligned when its direction is within
    :data:`BOUNDARY_ALIGN_DEG` of the combed field ``theta_c[f]`` or of its normal; along ``X``
    the coordinate ``v`` is constant, along ``Y`` the coordinate ``u``. The (wedge, coordinate)
    pairs linked by aligned sides form the runs (connected components).

    Returns ``level (W, 2)`` (run of each wedge's u / v, ``-1`` if none), the number of runs and
    their lengths (mesh units).
    """
    m = len(F)
    interior = np.zeros(3 * m, dtype=bool)
    ef, _, el = interior_edge_faces(F)
    interior[3 * ef[:, 0] + el[:, 0]] = True
    interior[3 * ef[:, 1] + el[:, 1]] = True
    side = np.flatnonzero(~interior)
    f, k = side // 3, side % 3
    a, b = F[f, k], F[f, (k + 1) % 3]
    d = V[b] - V[a]
    length = np.linalg.norm(d, axis=1)
    alpha = np.arctan2(np.einsum("ij,ij->i", d, e2[f]), np.einsum("ij,ij->i", d, e1[f]))
    rel = alpha - theta_c[f]
    off = rel - 0.5 * np.pi * np.rint(rel / (0.5 * np.pi))           # in [-pi/4, pi/4]
    aligned = np.abs(off) < np.deg2rad(BOUNDARY_ALIGN_DEG)
    along_x = np.rint(rel / (0.5 * np.pi)).astype(np.int64) % 2 == 0
    coord = np.where(along_x, 1, 0)                                    # constant coordinate
    wa, wb = wedge[3 * f + k], wedge[3 * f + (k + 1) % 3]
    sel = np.flatnonzero(aligned)
    level = np.full((W, 2), -1, dtype=np.int64)
    if len(sel) == 0:
        return level, 0, np.zeros(0)
    na, nb = 2 * wa[sel] + coord[sel], 2 * wb[sel] + coord[sel]
    graph = sp.coo_matrix((np.ones(len(sel)), (na, nb)), shape=(2 * W, 2 * W))
    _, lab = connected_components(graph, directed=False)
    involved = np.unique(np.concatenate([na, nb]))
    runs, inv = np.unique(lab[involved], return_inverse=True)
    level.ravel()[involved] = inv
    lengths = np.bincount(inv[np.searchsorted(involved, na)], weights=length[sel], minlength=len(runs))
    return level, len(runs), lengths


def _corner_uv(Pu: sp.csr_matrix, Pv: sp.csr_matrix, y: np.ndarray, corner_w: np.ndarray) -> np.ndarray:
    """``(m, 3, 2)`` corner values from the unknowns ``y``."""
    return np.stack([(Pu @ y)[corner_w], (Pv @ y)[corner_w]], axis=-1)


def _untangle(F, Pu, Pv, y, corner_w, free_w, free_idx, nfree, wedge_vertex, area, n):
    """Remove remaining folds by a local uniform-weight (Tutte) embedding.

    Around the folded faces (grown by :data:`UNTANGLE_RINGS` vertex rings, more each try) the free
    unknowns of the wedges whose vertex lies strictly inside the region are re-solved for the
    minimum of ``sum |x_i - x_j|^2`` over the region's face sides, in each face's chart; wedges on
    the region's border, nodes, singularities and translations stay fixed, so the map stays
    seamless and singularities stay on grid points. A uniform-weight embedding with a convex
    enough border is fold-free (Tutte 1963; Floater 2003) -- in practice it untangles the small
    folds near singularities that stiffening leaves. Returns the new ``y`` and the number of
    regions solved.
    """
    m = len(F)
    corner_w = corner_w.reshape(m, 3)
    vf = sp.csr_matrix((np.ones(3 * m), (F.ravel(), np.repeat(np.arange(m), 3))), shape=(n, m))
    solved = 0
    for attempt in range(UNTANGLE_TRIES):
        uv = _corner_uv(Pu, Pv, y, corner_w)
        folded = (parametric_areas(uv) <= 0) & (area > 0)
        if not folded.any():
            break
        region = folded.copy()
        for _ in range(UNTANGLE_RINGS + attempt):
            verts = np.zeros(n, dtype=bool)
            verts[F[region].ravel()] = True
            region = np.asarray(vf.T @ verts.astype(float)).ravel() > 0
        fr = np.flatnonzero(region)
        inside_v = np.asarray(vf @ (~region).astype(float)).ravel() == 0    # all faces in region
        inside_v &= np.bincount(F.ravel(), minlength=n) > 0
        # unknown columns: free wedges at inside vertices
        w_in = np.flatnonzero(free_w & inside_v[wedge_vertex])
        if len(w_in) == 0:
            break
        cols = np.concatenate([free_idx[w_in], nfree + free_idx[w_in]])
        referenced = np.zeros(Pu.shape[1], dtype=bool)
        referenced[Pu.indices] = True
        referenced[Pv.indices] = True
        cols = cols[referenced[cols]]                   # levelled coordinates are not unknowns
        # difference operator over the region's face sides (corner j - corner j+1)
        k = len(fr)
        rows = np.repeat(np.arange(3 * k), 2)
        cj = np.stack([corner_w[fr], np.roll(corner_w[fr], -1, axis=1)], axis=-1).reshape(-1, 2)
        Dd = sp.csr_matrix((np.tile([1.0, -1.0], 3 * k), (rows, cj.ravel())), shape=(3 * k, Pu.shape[0]))
        G = sp.vstack([Dd @ Pu, Dd @ Pv]).tocsc()
        unknown = np.zeros(G.shape[1], dtype=bool)
        unknown[cols] = True
        Gu = G[:, unknown]
        rhs = -(G[:, ~unknown] @ y[~unknown])
        A = (Gu.T @ Gu).tocsc()
        sol = spla.spsolve(A, Gu.T @ rhs)
        trial = y.copy()
        trial[np.flatnonzero(unknown)] = sol
        n_before = int(folded.sum())
        n_after = int(((parametric_areas(_corner_uv(Pu, Pv, trial, corner_w)) <= 0) & (area > 0)).sum())
        if np.all(np.isfinite(trial)) and n_after < n_before:   # keep only improvements
            y = trial
            solved += 1
    return y, solved


def seamless_parametrization(V: np.ndarray, F: np.ndarray, direction: np.ndarray, cell_size: float,
                             progress=None) -> SeamlessMap:
    """Seamless parametrization aligned with a cross field at spacing ``cell_size``.

    Connected pieces of the surface smaller than one cell (area below ``cell_size**2``, e.g.
    loose fragments of a scan) cannot hold a grid line: they are mapped to the centre of a grid
    cell, ``(u, v) = (1/2, 1/2)``, and become one cell each; the rest is parametrized by the
    mixed-integer solve (module notes).

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Consistently oriented triangles (non-manifold or inconsistently oriented edges are
        treated as boundary).
    direction : (m, 3) float64
        A representative direction of the cross in each face (zero rows get the direction of
        ``e1``; complete the field first, :func:`stressform.fields.cross.complete_cross_field`).
    cell_size : float
        Spacing ``H`` of the integer iso-lines, mesh units.
    progress : callable, optional
        ``progress(message)``, called with a one-line message at each rounding batch.

    Returns
    -------
    SeamlessMap
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    direction = np.asarray(direction, dtype=np.float64).reshape(len(F), 3)
    m = len(F)
    H = float(cell_size)
    if not H > 0:
        raise ValueError(f"cell_size must be positive, got {cell_size}")
    ef, _, _ = interior_edge_faces(F)
    adj = sp.coo_matrix((np.ones(len(ef)), (ef[:, 0], ef[:, 1])), shape=(m, m))
    _, comp = connected_components(adj, directed=False)
    comp_area = np.bincount(comp, weights=face_areas(V, F))
    tiny = comp_area[comp] < H * H
    if not tiny.any():
        return _aligned_or_free(V, F, direction, H, progress)
    uv = np.full((m, 3, 2), 0.5)
    big = np.flatnonzero(~tiny)
    if len(big):
        core = _aligned_or_free(V, F[big], direction[big], H, progress)
        uv[big] = core.uv
    else:
        core = SeamlessMap(uv=np.zeros((0, 3, 2)), singular_vertices=np.zeros(0, np.int64),
                           singular_index=np.zeros(0, np.int64), cut_edges=np.zeros((0, 2), np.int64),
                           folds=0, energy=0.0, rounding_error=0.0)
    info = dict(core.info)
    info["collapsed_small_components"] = int(np.unique(comp[tiny]).size)
    return SeamlessMap(uv=uv, singular_vertices=core.singular_vertices,
                       singular_index=core.singular_index, cut_edges=core.cut_edges,
                       folds=core.folds, energy=core.energy, rounding_error=core.rounding_error,
                       info=info)


def _aligned_or_free(V, F, direction, H, progress) -> SeamlessMap:
    """Solve with boundary alignment; where that folds the map, solve again without and keep
    the one with fewer folds (boundary runs pinned to the grid can conflict on small holes and
    jagged outlines, where the free boundary does better)."""
    aligned = _seamless_core(V, F, direction, H, progress, align_boundary=True)
    if aligned.folds == 0 or aligned.info.get("boundary_levels", 0) == 0:
        return aligned
    free = _seamless_core(V, F, direction, H, progress, align_boundary=False)
    logger.info("seamless: %d folds with boundary alignment, %d without", aligned.folds, free.folds)
    best = aligned if aligned.folds <= free.folds else free
    best.info["boundary_alignment_fallback"] = best is free
    return best


def _seamless_core(V: np.ndarray, F: np.ndarray, direction: np.ndarray, cell_size: float,
                   progress=None, align_boundary: bool = True) -> SeamlessMap:
    """:func:`seamless_parametrization` on a surface whose pieces are all at least a cell large
    (same parameters and result); ``align_boundary`` turns the boundary alignment on."""
    t0 = time.perf_counter()
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    n, m = len(V), len(F)
    H = float(cell_size)
    if not H > 0:
        raise ValueError(f"cell_size must be positive, got {cell_size}")
    edge_faces, jump, _, _, edge_vertices = cross_field_matching(V, F, direction)
    theta, _ = cross_angles(V, F, direction)
    index = cross_field_singularities(V, F, direction)
    k = len(edge_faces)
    interior_v = interior_vertices(F, n)
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    n_sing_field = int(np.count_nonzero(index))
    jump, index, moved = _cancel_close_singularities(V, edge_vertices, jump, index,
                                                     ~interior_v & used, SINGULARITY_MERGE * H)

    # 1. combing along a dual spanning tree
    parent, parent_edge, tree = _dual_spanning_tree(m, edge_faces)
    child = np.flatnonzero(parent >= 0)
    # p'_fg = p_fg + c_g - c_f; zero on tree edges: c_child = c_parent +- p
    delta = np.zeros(m, dtype=np.int64)
    pe = parent_edge[child]
    child_is_g = edge_faces[pe, 1] == child
    delta[child] = np.where(child_is_g, -jump[pe], jump[pe])
    comb = _tree_potential(parent, delta) % 4
    jump_c = (jump + comb[edge_faces[:, 1]] - comb[edge_faces[:, 0]]) % 4
    theta_c = theta + 0.5 * np.pi * comb

    # 2. cut graph
    terminal = (index != 0) | (~interior_v & used)
    alive = _prune_cut(n, edge_vertices, ~tree, terminal)
    if np.any(jump_c[~alive] != 0):
        logger.warning("seamless: %d non-cut edges carry a period jump after combing",
                       int(np.count_nonzero(jump_c[~alive])))
    cut = np.flatnonzero(alive)

    # 3. wedges and chains
    wedge = _wedges(F, edge_faces, edge_vertices, ~alive)
    W = int(wedge.max()) + 1
    wedge_vertex = np.zeros(W, dtype=np.int64)
    wedge_vertex[wedge] = F.ravel()
    cut_ev = edge_vertices[cut]
    cut_deg = np.bincount(cut_ev.ravel(), minlength=n)
    node = (index != 0) | (cut_deg != 2) & (cut_deg > 0) | (~interior_v & (cut_deg > 0))
    # pins: components without a singular vertex get a node at a sharp boundary corner (or any
    # vertex), whose (u, v) is rounded like a singularity's
    adj = sp.coo_matrix((np.ones(k), (edge_faces[:, 0], edge_faces[:, 1])), shape=(m, m))
    ncomp, fcomp = connected_components(adj, directed=False)
    vcomp = np.full(n, -1, dtype=np.int64)
    vcomp[F.ravel()] = np.repeat(fcomp, 3)
    sing_v = np.flatnonzero(index != 0)
    has_sing = np.zeros(ncomp, dtype=bool)
    has_sing[vcomp[sing_v]] = True
    angle_sum = 2.0 * np.pi - vertex_angle_defects(V, F)       # corner angles per vertex
    score = np.where(used, np.where(interior_v, 10.0, 0.0) + angle_sum, np.inf)
    pin = np.full(ncomp, -1, dtype=np.int64)
    order = np.lexsort((score, vcomp))
    order = order[vcomp[order] >= 0]
    firsts = order[np.unique(vcomp[order], return_index=True)[1]]
    pin[vcomp[firsts]] = firsts
    pins = pin[~has_sing]
    node[pins] = True
    chain, flip, node = _chains(n, cut_ev, node)
    nch = int(chain.max()) + 1 if len(chain) else 0

    f_c, g_c = edge_faces[cut, 0], edge_faces[cut, 1]
    # x_g = Rot(r) x_f + t with r = -p (see module notes of stressform.fields.cross)
    rot_fg = (-jump_c[cut]) % 4
    L_face = np.where(flip, g_c, f_c)
    R_face = np.where(flip, f_c, g_c)
    rot_e = np.where(flip, (-rot_fg) % 4, rot_fg)
    chain_rot = np.zeros(nch, dtype=np.int64)
    chain_rot[chain] = rot_e
    if np.any(chain_rot[chain] != rot_e):
        logger.warning("seamless: rotation not constant along %d seam edges",
                       int(np.count_nonzero(chain_rot[chain] != rot_e)))

    # wedge classes
    ends_v = cut_ev.ravel()                                     # (2c,)
    ends_L = wedge[_corner_at(F, np.repeat(L_face, 2), ends_v)]
    ends_R = wedge[_corner_at(F, np.repeat(R_face, 2), ends_v)]
    ends_chain = np.repeat(chain, 2)
    is_node_end = node[ends_v]
    is_node_wedge = node[wedge_vertex]
    elim = np.zeros(W, dtype=bool)
    elim_L = np.full(W, -1, dtype=np.int64)
    elim_chain = np.full(W, -1, dtype=np.int64)
    inner_end = ~is_node_end
    elim[ends_R[inner_end]] = True
    elim_L[ends_R[inner_end]] = ends_L[inner_end]
    elim_chain[ends_R[inner_end]] = ends_chain[inner_end]
    free_w = ~elim & ~is_node_wedge
    free_idx = np.full(W, -1, dtype=np.int64)
    nfree = int(free_w.sum())
    free_idx[free_w] = np.arange(nfree)
    node_w = np.flatnonzero(is_node_wedge)
    node_idx = np.full(W, -1, dtype=np.int64)
    node_idx[node_w] = np.arange(len(node_w))
    # boundary alignment: runs of boundary edges along a field direction become iso-lines (the
    # constant coordinate of their wedges is one integer "level" variable per run)
    e1, e2, _ = face_frames(V, F)
    lev_of, n_lev, lev_len = _boundary_levels(V, F, edge_faces, theta_c, e1, e2, wedge, W)
    keep_lev = (lev_len >= BOUNDARY_MIN_RUN * H) & align_boundary
    relabel = np.full(n_lev, -1, dtype=np.int64)
    relabel[keep_lev] = np.arange(int(keep_lev.sum()))
    if n_lev:
        lev_of = np.where(lev_of >= 0, relabel[np.maximum(lev_of, 0)], -1)  # (W, 2)
    n_lev = int(keep_lev.sum())
    base_lev = 2 * nch + 2 * len(node_w)
    ns = base_lev + n_lev
    ny = 2 * nfree + ns

    def col_u(w):   # column of u of a free or node wedge
        return np.where(free_w[w], free_idx[w], 2 * nfree + 2 * nch + 2 * node_idx[w])

    def col_v(w):
        return np.where(free_w[w], nfree + free_idx[w], 2 * nfree + 2 * nch + 2 * node_idx[w] + 1)

    # P: wedge (u, v) = P_u y, P_v y
    rows_u, cols_u, vals_u = [], [], []
    rows_v, cols_v, vals_v = [], [], []
    direct = np.flatnonzero(~elim)
    rows_u.append(direct); cols_u.append(col_u(direct)); vals_u.append(np.ones(len(direct)))
    rows_v.append(direct); cols_v.append(col_v(direct)); vals_v.append(np.ones(len(direct)))
    ew = np.flatnonzero(elim)
    if len(ew):
        Lw, ch = elim_L[ew], elim_chain[ew]
        r = chain_rot[ch]
        # Rot(r)(u, v): r=0 (u, v), 1 (-v, u), 2 (-u, -v), 3 (v, -u)
        src_u = np.where(r % 2 == 0, col_u(Lw), col_v(Lw))
        sgn_u = np.where((r == 0) | (r == 3), 1.0, -1.0)
        src_v = np.where(r % 2 == 0, col_v(Lw), col_u(Lw))
        sgn_v = np.where((r == 0) | (r == 1), 1.0, -1.0)
        tcol = 2 * nfree + 2 * ch
        rows_u += [ew, ew]; cols_u += [src_u, tcol]; vals_u += [sgn_u, np.ones(len(ew))]
        rows_v += [ew, ew]; cols_v += [src_v, tcol + 1]; vals_v += [sgn_v, np.ones(len(ew))]
    # levelled coordinates of free wedges read the level variable instead
    for c, (rows_c, cols_c) in enumerate([(rows_u, cols_u), (rows_v, cols_v)]):
        lw = np.flatnonzero(free_w & (lev_of[:, c] >= 0))
        if len(lw):
            pos = np.searchsorted(direct, lw)
            cols_c[0] = cols_c[0].copy()
            cols_c[0][pos] = 2 * nfree + base_lev + lev_of[lw, c]
    Pu = sp.csr_matrix((np.concatenate(vals_u), (np.concatenate(rows_u), np.concatenate(cols_u))),
                       shape=(W, ny))
    Pv = sp.csr_matrix((np.concatenate(vals_v), (np.concatenate(rows_v), np.concatenate(cols_v))),
                       shape=(W, ny))

    # constraints at node ends: x_R - Rot(r) x_L - t = 0
    ne = np.flatnonzero(is_node_end)
    key = np.column_stack([ends_chain[ne], ends_L[ne], ends_R[ne]])
    key = np.unique(key, axis=0)
    C = np.zeros((2 * len(key), ns))
    if len(key):
        ch, wl, wr = key[:, 0], key[:, 1], key[:, 2]
        r = chain_rot[ch]
        base = 2 * nch
        rr = np.arange(len(key))
        # row 2i: u_R - (Rot x_L)_u - t_u ; row 2i+1: v_R - (Rot x_L)_v - t_v
        np.add.at(C, (2 * rr, base + 2 * node_idx[wr]), 1.0)
        np.add.at(C, (2 * rr + 1, base + 2 * node_idx[wr] + 1), 1.0)
        lu = np.where(r % 2 == 0, base + 2 * node_idx[wl], base + 2 * node_idx[wl] + 1)
        lv = np.where(r % 2 == 0, base + 2 * node_idx[wl] + 1, base + 2 * node_idx[wl])
        np.add.at(C, (2 * rr, lu), -np.where((r == 0) | (r == 3), 1.0, -1.0))
        np.add.at(C, (2 * rr + 1, lv), -np.where((r == 0) | (r == 1), 1.0, -1.0))
        np.add.at(C, (2 * rr, 2 * ch), -1.0)
        np.add.at(C, (2 * rr + 1, 2 * ch + 1), -1.0)

    # node wedges on a levelled run: their coordinate equals the level
    nl_w = node_w[(lev_of[node_w] >= 0).any(axis=1)]
    extra = []
    for c in range(2):
        w_c = nl_w[lev_of[nl_w, c] >= 0]
        row = np.zeros((len(w_c), ns))
        row[np.arange(len(w_c)), 2 * nch + 2 * node_idx[w_c] + c] = 1.0
        row[np.arange(len(w_c)), base_lev + lev_of[w_c, c]] = -1.0
        extra.append(row)
    C = np.vstack([C] + extra)

    # integer variables: chain translations, singular and pinned node wedges, boundary levels
    int_w = node_w[np.isin(wedge_vertex[node_w], np.concatenate([sing_v, pins]))]
    # one wedge per vertex suffices (the others follow from the transitions)
    _, firstw = np.unique(wedge_vertex[int_w], return_index=True)
    int_w = int_w[firstw]
    integer = np.concatenate([2 * nch + 2 * node_idx[int_w], 2 * nch + 2 * node_idx[int_w] + 1,
                              base_lev + np.arange(n_lev), np.arange(2 * nch)])
    group = np.concatenate([np.zeros(2 * len(int_w) + n_lev, np.int64), np.ones(2 * nch, np.int64)])

    # energy operator: per face, gradient of u and v from its corners' wedges
    grad, area = _gradient_operator(V, F, e1, e2)
    X = np.column_stack([np.cos(theta_c), np.sin(theta_c)]) / H     # (m, 2) in face frame
    Y = np.column_stack([-X[:, 1], X[:, 0]])
    corner_w = wedge.reshape(m, 3)
    # D (2m x W): row 2f + d = d-th gradient component of face f
    Drow = np.repeat((2 * np.arange(m))[:, None, None] + np.arange(2)[None, None, :], 3, axis=1)
    Dcol = np.repeat(corner_w[:, :, None], 2, axis=2)
    weight = np.ones(m)                                 # stiffening weights per face
    info = {"wedges": W, "chains": nch, "integer_variables": len(integer),
            "special_variables": ns, "free_variables": 2 * nfree,
            "singularities": len(sing_v), "field_singularities": n_sing_field,
            "cancelled_index_units": moved, "boundary_levels": n_lev}

    def assemble(weight):
        sw = np.sqrt(area * weight)
        Dval = grad * sw[:, None, None]
        D = sp.csr_matrix((Dval.ravel(), (Drow.ravel(), Dcol.ravel())), shape=(2 * m, W))
        G = sp.vstack([D @ Pu, D @ Pv]).tocsc()
        target = np.concatenate([(X * sw[:, None]).ravel(), (Y * sw[:, None]).ravel()])
        Hm = (G.T @ G).tocsc()
        return G, target, Hm, G.T @ target

    nx = 2 * nfree
    referenced = np.zeros(ny, dtype=bool)
    referenced[Pu.indices] = True
    referenced[Pv.indices] = True
    unused_free = ~referenced[:nx]

    def factor_free(Hm):
        """Sparse Cholesky of the free block (``None`` when there are no free unknowns)."""
        if nx == 0:
            return None
        Hxx = Hm[:nx, :nx].tocsr()
        if np.any(unused_free):                         # levelled coordinates: value irrelevant
            Hxx = (Hxx + sp.diags(unused_free.astype(float))).tocsr()
        solver = make_solver("direct", nx, Hxx.nnz, dimension_hint="surface")
        solver.factorize(Hxx)
        return solver

    def solve_free(solver, B):
        return solver.solve(B) if solver is not None else np.zeros_like(B)

    # round 0: relaxed solve, Schur complement onto s, greedy rounding
    G, target, Hm, b = assemble(np.ones(m))
    Hxs = Hm[:nx, nx:].toarray() if ns else np.zeros((nx, 0))
    Hss = Hm[nx:, nx:].toarray()
    solver = factor_free(Hm)
    Q = Hss.copy()
    for j0 in range(0, ns, SCHUR_BLOCK):
        Z = solve_free(solver, Hxs[:, j0:j0 + SCHUR_BLOCK])
        Q[:, j0:j0 + SCHUR_BLOCK] -= Hxs.T @ Z
    Q = 0.5 * (Q + Q.T)
    zb = solve_free(solver, b[:nx])
    gs = b[nx:] - Hxs.T @ zb
    s_int, steps, err = _greedy_rounding(Q, gs, C, integer, float(Hm.diagonal().max()), progress, group)
    t_round = time.perf_counter()

    def finish(solver, Hm, b):
        """All unknowns for the rounded special variables: ``y = [x_free, s]``."""
        return np.concatenate([solve_free(solver, b[:nx] - Hm[:nx, nx:] @ s_int), s_int])

    y = finish(solver, Hm, b)
    rounds = 0
    best = (np.inf, y, G, target)
    while True:
        uv = _corner_uv(Pu, Pv, y, corner_w)
        folded = (parametric_areas(uv) <= 0) & (area > 0)
        nf = int(folded.sum())
        logger.info("seamless: stiffening round %d, %d folds", rounds, nf)
        if nf < best[0]:
            best = (nf, y, G, target)
        if nf == 0 or rounds >= STIFFENING_ROUNDS:
            break
        rounds += 1
        # stiffening (Bommes et al. 2009 §5.2) with the integers kept: only the free block changes
        grow = folded.copy()
        touch = folded[edge_faces[:, 0]] | folded[edge_faces[:, 1]]
        grow[edge_faces[touch].ravel()] = True
        weight = np.where(grow, weight * STIFFENING_FACTOR, weight)
        G, target, Hm, b = assemble(weight)
        y = finish(factor_free(Hm), Hm, b)
    nf, y, G, target = best                             # the round with the fewest folds
    untangled = 0
    if nf:
        y, untangled = _untangle(F, Pu, Pv, y, corner_w, free_w, free_idx, nfree, wedge_vertex,
                                 area, n)
        logger.info("seamless: after local untangling (%d regions)", untangled)
    uv = _corner_uv(Pu, Pv, y, corner_w)
    nf = int(np.count_nonzero((parametric_areas(uv) <= 0) & (area > 0)))
    resid = G @ y - target
    energy = float(resid @ resid)
    info.update({"rounding_steps": steps, "stiffening_rounds": rounds,
                 "untangled_regions": untangled, "time_rounding": t_round - t0,
                 "time": time.perf_counter() - t0})
    return SeamlessMap(uv=uv, singular_vertices=sing_v, singular_index=index[sing_v],
                       cut_edges=cut_ev, folds=nf, energy=energy, rounding_error=err, info=info)
