"""Implicit, parametric engraving patterns and their Boolean combination with the shell
(paper 000 §4.1, §4.2.2-4.2.3, eq. 1-8 and 12-16).

Every pattern function is evaluated on *pairs* (point, cell): ``points (k, 3)`` and ``cell (k,)``
index per-cell arrays, so one call serves all cells at once. Each returns the pattern value
``(k,)`` (negative inside the pattern, the sign of eq. 1) and its gradient ``(k, n_params)`` with
respect to the cell's own parameters. Pairs come from :func:`candidate_pairs`, a KD-tree query of
the points within each cell's bounding radius; a pattern is taken as +inf outside its radius,
which is exact for the engraving because each radius is chosen so that the pattern's value
there is at least ``phi_max``, the largest value of the shell function (t / 2).

Min / max combinations (eq. 3, 12, 14-16) are differentiated on the *active branch*: the
derivative of min(a, b) is that of the smaller argument. This keeps the zero level set exactly
the paper's Boolean shape (a smooth minimum would round and shift it wherever two patterns, or a
pattern and the shell faces, are close -- exactly where the thin features are) and the
derivative is exact wherever the minimum is unique, i.e. at all grid nodes but a set of measure
zero; the optimizer only needs dPhi at grid nodes (paper eq. 27-28).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange
from scipy.linalg import solve
from scipy.spatial import cKDTree

from stressform.errors import InputError

__all__ = [
    "CUSTOM_PARAMETERS",
    "IRREGULAR_PARAMETERS",
    "REGULAR_PARAMETERS",
    "STRUT_PARAMETERS",
    "CustomOutline",
    "ImplicitField",
    "IrregularCells",
    "candidate_pairs",
    "custom_outline",
    "custom_pattern",
    "custom_radius",
    "dual_engrave",
    "engrave",
    "irregular_cells",
    "irregular_pattern",
    "irregular_radius",
    "min_enclosing_circle",
    "normalized_outline",
    "parameter_gradient",
    "regular_pattern",
    "regular_radius",
    "strut_frames",
    "strut_pattern",
    "strut_radius",
    "strut_widths",
    "superellipsoid",
]

REGULAR_PARAMETERS = ("L1", "L2", "L3", "alpha", "p")
IRREGULAR_PARAMETERS = ("s",)
CUSTOM_PARAMETERS = ("s_x", "alpha")
STRUT_PARAMETERS = ("L1", "L3")

#: Shape factor of the truss struts of the dual design (paper §4.2.3).
STRUT_SHAPE = 8.0

#: Thin-plate RBF centers of a customized pattern (paper §4.1.3: m = 1000 by default).
CUSTOM_SAMPLES = 1000

#: Fraction of the customized pattern's RBF centers placed on its outline; the rest sample the
#: disk of radius CUSTOM_FIT_RADIUS around it, with their signed distance to the outline.
_OUTLINE_FRACTION = 0.3

#: Radius (in units of the minimum enclosing circle) of the disk the customized pattern is
#: fitted on: its value there is about the distance 0.3 to the outline, so it stays positive
#: out to its culling radius.
CUSTOM_FIT_RADIUS = 1.3

#: Nodes per side of the table a customized pattern is interpolated from (spacing 0.01 of its
#: enclosing radius; see CustomOutline.interpolate for the measured error).
CUSTOM_TABLE = 261

#: Off-outline RBF centers closer than this fraction of the outline sample spacing to the outline
#: are dropped: near-coincident centers with different values make the TPS system ill conditioned.
_CENTER_GAP = 0.5

#: Relative tolerance of the orientation tests of the outline self-intersection check.
_OUTLINE_TOL = 1e-12


# ---------------------------------------------------------------------------------------------
# culling


def candidate_pairs(points: np.ndarray, centers: np.ndarray, radii: np.ndarray,
                    tree: cKDTree | None = None) -> tuple[np.ndarray, np.ndarray]:
    """All (point, cell) pairs with the point within the cell's bounding radius.

    ``points (q, 3)``, ``centers (c, 3)``, ``radii (c,)``; ``tree`` a prebuilt cKDTree of the
    points (reuse it across iterations). Returns ``point_idx (k,)`` and ``cell_idx (k,)``, sorted
    by cell. Cost O(q log q + k).
    """
    tree = cKDTree(points) if tree is None else tree
    radii = np.broadcast_to(np.asarray(radii, dtype=np.float64), (len(centers),))
    hits = tree.query_ball_point(np.asarray(centers, dtype=np.float64), radii, workers=-1,
                                 return_sorted=False)
    lengths = np.fromiter((len(h) for h in hits), dtype=np.int64, count=len(hits))
    point_idx = np.fromiter((i for h in hits for i in h), dtype=np.int64, count=int(lengths.sum()))
    return point_idx, np.repeat(np.arange(len(centers), dtype=np.int64), lengths)


def _local(points, cell, centers, frames):
    """Local coordinates R^z (r - c0) of each pair, ``(k, 3)``."""
    return np.einsum("kij,kj->ki", frames[cell], points - centers[cell])


# ---------------------------------------------------------------------------------------------
# regular patterns (§4.1.1)


def superellipsoid(local: np.ndarray, L: np.ndarray, p: np.ndarray):
    """Super-ellipsoid of eq. 1 in local coordinates: E = sum_a |x_a / L_a|^p - 1.

    ``local (k, 3)``, semi-axes ``L (k, 3)`` (> 0), shape factor ``p (k,)`` (the paper's even
    p; |.| makes any real p > 1 valid, which the gradient in p needs). Returns ``E (k,)`` and its
    derivatives ``dE/dlocal (k, 3)``, ``dE/dL (k, 3)``, ``dE/dp (k,)``.
    """
    p = np.asarray(p, dtype=np.float64)[:, None]
    u = local / L
    a = np.abs(u)
    pos = a > 0
    # one log and one exp give |u|^p, |u|^(p-1) = |u|^p / |u| and d|u|^p/dp = |u|^p log|u|
    la = np.log(np.where(pos, a, 1.0))
    ap = np.where(pos, np.exp(p * la), 0.0)
    E = ap.sum(axis=1) - 1.0
    d_local = p * np.sign(u) * np.where(pos, ap / np.where(pos, a, 1.0), 0.0) / L
    d_L = -p * ap / L
    d_p = (ap * la).sum(axis=1)
    return E, d_local, d_L, d_p


def regular_pattern(points: np.ndarray, cell: np.ndarray, centers: np.ndarray, frames: np.ndarray,
                    L: np.ndarray, alpha: np.ndarray, p: np.ndarray, n: int):
    """Regular pattern of eq. 1-3: union of ``n`` super-ellipsoids turned by k pi / n about the
    cell normal, the whole turned by alpha (eq. 10).

    Parameters
    ----------
    points : (k, 3), cell : (k,)
        Pairs from :func:`candidate_pairs`.
    centers : (c, 3), frames : (c, 3, 3)
        Pattern centers c0 and R^z of eq. 9 (rows n_x, n_y, n_z).
    L : (c, 3)
        Semi-axes (L1, L2 in the tangent plane, L3 along the normal), mesh units.
    alpha : (c,)
        Rotation angle in the tangent plane, radians.
    p : (c,)
        Shape factor (even in the paper).
    n : int
        Number of super-ellipsoids (a discrete choice, no gradient).

    Returns
    -------
    value : (k,)
        P = min_k E_k (negative inside).
    grad : (k, 5)
        dP / d(L1, L2, L3, alpha, p) of the active super-ellipsoid (REGULAR_PARAMETERS).
    """
    if int(n) < 1:
        raise InputError(f"engrave: a regular pattern needs n >= 1 super-ellipsoids, got {n}")
    p = np.ascontiguousarray(np.broadcast_to(np.asarray(p, dtype=np.float64), (len(centers),)))
    return _regular_kernel(np.ascontiguousarray(points, dtype=np.float64), np.asarray(cell, dtype=np.int64),
                           np.ascontiguousarray(centers, dtype=np.float64),
                           np.ascontiguousarray(frames, dtype=np.float64),
                           np.ascontiguousarray(L, dtype=np.float64),
                           np.ascontiguousarray(alpha, dtype=np.float64), p, int(n))


@njit(cache=True)
def _power_term(x, L, p):
    """|x / L|^p, its derivative in x, and log|x / L| (0 at x = 0, where |x/L|^p = 0 too)."""
    u = x / L
    au = abs(u)
    if au == 0.0:
        return 0.0, 0.0, 0.0
    la = np.log(au)
    ap = np.exp(p * la)
    return ap, p * ap / u / L, la


@njit(cache=True, parallel=True)
def _regular_kernel(points, cell, centers, frames, L, alpha, p, n):
    """Numba form of eq. 1-3 with the active-branch gradient (reference: :func:`superellipsoid`
    applied per branch, see the tests)."""
    k_pairs = points.shape[0]
    value = np.empty(k_pairs)
    grad = np.zeros((k_pairs, 5))
    for i in prange(k_pairs):
        c = cell[i]
        d0 = points[i, 0] - centers[c, 0]
        d1 = points[i, 1] - centers[c, 1]
        d2 = points[i, 2] - centers[c, 2]
        X0 = frames[c, 0, 0] * d0 + frames[c, 0, 1] * d1 + frames[c, 0, 2] * d2
        X1 = frames[c, 1, 0] * d0 + frames[c, 1, 1] * d1 + frames[c, 1, 2] * d2
        X2 = frames[c, 2, 0] * d0 + frames[c, 2, 1] * d1 + frames[c, 2, 2] * d2
        pc = p[c]
        best = np.inf
        for k in range(1, n + 1):
            theta = k * np.pi / n + alpha[c]
            ct, st = np.cos(theta), np.sin(theta)
            xh = ct * X0 + st * X1
            yh = -st * X0 + ct * X1
            a0, g0, l0 = _power_term(xh, L[c, 0], pc)
            a1, g1, l1 = _power_term(yh, L[c, 1], pc)
            a2, _, l2 = _power_term(X2, L[c, 2], pc)
            E = a0 + a1 + a2 - 1.0
            if E < best:
                best = E
                grad[i, 0] = -pc * a0 / L[c, 0]
                grad[i, 1] = -pc * a1 / L[c, 1]
                grad[i, 2] = -pc * a2 / L[c, 2]
                grad[i, 3] = g0 * yh - g1 * xh
                grad[i, 4] = a0 * l0 + a1 * l1 + a2 * l2
        value[i] = best
    return value, grad


def regular_radius(L: np.ndarray, p: np.ndarray, phi_max: float) -> np.ndarray:
    """Culling radius ``(c,)`` beyond which every super-ellipsoid of a cell exceeds ``phi_max``:
    max_a |x_a / L_a| >= |x| / |L|, so E >= (|x| / |L|)^p - 1 >= phi_max there."""
    return np.linalg.norm(L, axis=1) * (1.0 + max(phi_max, 0.0)) ** (1.0 / np.asarray(p, dtype=np.float64))


# ---------------------------------------------------------------------------------------------
# irregular patterns (§4.1.2)


@dataclass
class IrregularCells:
    """Control polygons of the irregular patterns, in each cell's local frame.

    ``controls (k, 3)``: Voronoi vertices p_i^0 - c0 in local coordinates, sorted by azimuth per
    cell, cell i's at ``controls[offsets[i]:offsets[i + 1]]``; ``phase (c,)``: the azimuth where
    the periodic B-spline parameter starts (radians); ``order``: xi; ``reach (c,)``: largest
    |control| of each cell.
    """

    controls: np.ndarray
    offsets: np.ndarray
    phase: np.ndarray
    order: int
    reach: np.ndarray


def irregular_cells(centers: np.ndarray, frames: np.ndarray, polygon_vertices: np.ndarray,
                    polygon_offsets: np.ndarray, order: int = 3) -> IrregularCells:
    """Control polygons of the irregular patterns (eq. 4-5) from the Voronoi cells.

    The u direction is a closed (periodic) uniform B-spline of order ``order`` (xi) over the
    cell's m vertices; u in [-pi, pi] maps to the spline parameter m (u - phase) / 2 pi. Control
    point k's basis peaks at parameter k + xi / 2, so the phase is the circular mean that puts
    each peak at its vertex's azimuth: the pattern then follows the cell's shape.
    """
    order = int(order)
    if order < 1:
        raise InputError(f"engrave: the B-spline order xi must be >= 1, got {order}")
    counts = np.diff(polygon_offsets)
    if (counts < 3).any():
        raise InputError("engrave: an irregular pattern needs cells with at least 3 vertices")
    owner = np.repeat(np.arange(len(centers)), counts)
    q = np.einsum("kij,kj->ki", frames[owner], polygon_vertices - centers[owner])
    az = np.arctan2(q[:, 1], q[:, 0])
    order_idx = np.lexsort((az, owner))
    q, az = q[order_idx], az[order_idx]
    rank = np.arange(len(q)) - polygon_offsets[owner]
    shifted = az - 2.0 * np.pi * (rank + 0.5 * order) / counts[owner]
    phase = np.arctan2(np.bincount(owner, np.sin(shifted), minlength=len(centers)),
                       np.bincount(owner, np.cos(shifted), minlength=len(centers)))
    reach = np.zeros(len(centers))
    np.maximum.at(reach, owner, np.linalg.norm(q, axis=1))
    return IrregularCells(controls=q, offsets=np.asarray(polygon_offsets, dtype=np.int64), phase=phase,
                          order=order, reach=reach)


def _uniform_bspline_basis(tau: np.ndarray, order: int) -> np.ndarray:
    """The ``order`` non-zero uniform B-spline basis values ``(k, order)`` at local parameter
    ``tau (k,)`` in [0, 1) of a span (Cox-de Boor on integer knots); column r belongs to control
    point span - (order - 1) + r."""
    N = np.zeros((len(tau), order))
    N[:, 0] = 1.0
    for j in range(1, order):
        saved = np.zeros(len(tau))
        for r in range(j):
            right = (r + 1) - tau          # knot[span + r + 1] - t
            left = tau + (j - r) - 1.0     # t - knot[span + 1 - (j - r)]
            temp = N[:, r] / (right + left)
            N[:, r] = saved + right * temp
            saved = left * temp
        N[:, j] = saved
    return N


def irregular_pattern(points: np.ndarray, cell: np.ndarray, centers: np.ndarray, frames: np.ndarray,
                      controls: IrregularCells, s: np.ndarray, thickness: float):
    """Irregular pattern of eq. 6-7: P = |r - c0| - d(u, v) with d the distance to c0 of the
    closed B-spline surface on the control grid of eq. 5 (shift factor s of eq. 4).

    (u, v) are the azimuth and polar angle of r - c0 in the cell frame (v = 0 along -n). The v
    direction has order eta = 2 on clamped uniform knots (the paper's choice): linear between the
    five grid rows at v = j pi / 4. Rows 0 and 4 are c0 -/+ h0/2 n, rows 1-3 the shifted vertices
    s (p_i^0 - c0) offset by -h0/2, 0, +h0/2 along n (h0 = ``thickness``).

    Returns value ``(k,)`` and ``grad (k, 1)`` = dP/ds.
    """
    X = _local(points, cell, centers, frames)
    rho = np.linalg.norm(X, axis=1)
    safe = rho > 0
    u = np.where(safe, np.arctan2(X[:, 1], X[:, 0]), 0.0)
    v = np.where(safe, np.arccos(np.clip(-X[:, 2] / np.where(safe, rho, 1.0), -1.0, 1.0)), 0.5 * np.pi)
    m = np.diff(controls.offsets)[cell]
    order = controls.order
    t = np.mod(m * (u - controls.phase[cell]) / (2.0 * np.pi), m)
    span = np.minimum(np.floor(t).astype(np.int64), m - 1)
    N = _uniform_bspline_basis(t - span, order)
    idx = np.mod(span[:, None] - (order - 1) + np.arange(order)[None, :], m[:, None]) + controls.offsets[cell][:, None]
    Q = np.einsum("kr,krj->kj", N, controls.controls[idx])   # in-plane spline point, local
    # rows j = 0..4 at v = j pi / 4, hat functions M_j(v)
    w = v / (0.25 * np.pi)
    j0 = np.minimum(np.floor(w).astype(np.int64), 3)
    frac = w - j0
    M = np.zeros((len(points), 5))
    rows = np.arange(len(points))
    M[rows, j0] = 1.0 - frac
    M[rows, j0 + 1] += frac
    in_plane = M[:, 1] + M[:, 2] + M[:, 3]
    lift = 0.5 * thickness * (M[:, 3] + M[:, 4] - M[:, 0] - M[:, 1])
    sc = np.asarray(s, dtype=np.float64)[cell]
    S = (sc * in_plane)[:, None] * Q
    S[:, 2] += lift
    d = np.linalg.norm(S, axis=1)
    dd_ds = np.einsum("kj,kj->k", S, Q) * in_plane / np.where(d > 0, d, 1.0)
    return rho - d, -dd_ds[:, None]


def irregular_radius(controls: IrregularCells, s: np.ndarray, thickness: float, phi_max: float) -> np.ndarray:
    """Culling radius ``(c,)``: a B-spline point lies in the convex hull of its control points, so
    d <= |(s reach, h0 / 2)| and P >= |r - c0| - that."""
    return np.hypot(np.asarray(s) * controls.reach, 0.5 * thickness) + max(phi_max, 0.0)


# ---------------------------------------------------------------------------------------------
# customized patterns (§4.1.3)


def _circle2(a, b):
    c = 0.5 * (a + b)
    return c, float(np.linalg.norm(a - c))


def _circle3(a, b, c):
    """Circumcircle of three points, or None when they are collinear."""
    bx, by = b - a
    cx, cy = c - a
    d = 2.0 * (bx * cy - by * cx)
    if abs(d) <= 1e-14 * max(bx * bx + by * by, cx * cx + cy * cy):
        return None
    ux = (cy * (bx * bx + by * by) - by * (cx * cx + cy * cy)) / d
    uy = (bx * (cx * cx + cy * cy) - cx * (bx * bx + by * by)) / d
    center = a + np.array([ux, uy])
    return center, float(np.hypot(ux, uy))


def min_enclosing_circle(points: np.ndarray, seed: int = 0) -> tuple[np.ndarray, float]:
    """Smallest circle enclosing ``points (k, 2)``: center ``(2,)`` and radius (paper ref. [50]).

    Welzl's randomized incremental algorithm in its iterative (move-to-front-free) form: expected
    O(k) after a random shuffle; exact up to round-off (1e-12 relative slack in the inside test).
    """
    P = np.unique(np.asarray(points, dtype=np.float64).reshape(-1, 2), axis=0)
    if len(P) == 0:
        raise InputError("engrave: the outline has no points")
    P = P[np.random.default_rng(seed).permutation(len(P))]
    scale = max(float(np.abs(P - P.mean(axis=0)).max()), np.finfo(float).tiny)
    slack = 1e-12 * scale

    def inside(c, r, x):
        return np.hypot(*(x - c)) <= r + slack

    center, radius = P[0].copy(), 0.0
    for i in range(1, len(P)):
        if inside(center, radius, P[i]):
            continue
        center, radius = P[i].copy(), 0.0
        for j in range(i):
            if inside(center, radius, P[j]):
                continue
            center, radius = _circle2(P[i], P[j])
            for k in range(j):
                if inside(center, radius, P[k]):
                    continue
                circ = _circle3(P[i], P[j], P[k])
                if circ is None:  # collinear: the two farthest apart span the circle
                    trio = (P[i], P[j], P[k])
                    pairs = [(0, 1), (0, 2), (1, 2)]
                    a, b = max(pairs, key=lambda ab: np.hypot(*(trio[ab[0]] - trio[ab[1]])))
                    circ = _circle2(trio[a], trio[b])
                center, radius = circ
    return center, radius


def _orient(a, b, c):
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])


def _loop_next(offsets: np.ndarray) -> np.ndarray:
    """Index ``(k,)`` of each vertex's successor on its own closed loop; ``offsets (L + 1,)`` are
    the loops' starts in the stacked vertex array (the last entry its length)."""
    k = int(offsets[-1])
    nxt = np.arange(1, k + 1)
    nxt[offsets[1:] - 1] = offsets[:-1]
    return nxt


def _check_outline(P: np.ndarray, offsets: np.ndarray | None = None) -> None:
    """Raise InputError when the closed loops ``P (k, 2)`` (loop starts ``offsets``; one loop
    when None) intersect themselves or each other."""
    k = len(P)
    offsets = np.array([0, k]) if offsets is None else np.asarray(offsets)
    nxt = _loop_next(offsets)
    A, B = P, P[nxt]
    i, j = np.triu_indices(k, 1)
    adjacent = (nxt[i] == j) | (nxt[j] == i)
    i, j = i[~adjacent], j[~adjacent]
    tol = _OUTLINE_TOL * float(np.abs(P).max()) ** 2
    o1, o2 = _orient(A[i], B[i], A[j]), _orient(A[i], B[i], B[j])
    o3, o4 = _orient(A[j], B[j], A[i]), _orient(A[j], B[j], B[i])
    proper = (o1 * o2 < -tol * tol) & (o3 * o4 < -tol * tol)

    def on_segment(a, b, c, o):  # c on segment ab, given orient(a, b, c) = o ~ 0
        return (np.abs(o) <= tol) & (np.minimum(a[:, 0], b[:, 0]) - 1e-12 <= c[:, 0]) & \
            (c[:, 0] <= np.maximum(a[:, 0], b[:, 0]) + 1e-12) & \
            (np.minimum(a[:, 1], b[:, 1]) - 1e-12 <= c[:, 1]) & (c[:, 1] <= np.maximum(a[:, 1], b[:, 1]) + 1e-12)

    touch = (on_segment(A[i], B[i], A[j], o1) | on_segment(A[i], B[i], B[j], o2)
             | on_segment(A[j], B[j], A[i], o3) | on_segment(A[j], B[j], B[i], o4))
    bad = proper | touch
    if bad.any():
        a, b = i[bad][0], j[bad][0]
        la, lb = np.searchsorted(offsets, [a, b], side="right") - 1
        where = (f"edges {a} and {b}" if len(offsets) == 2 else
                 f"edge {a - offsets[la]} of contour {la} and edge {b - offsets[lb]} of contour {lb}")
        raise InputError(f"engrave: the custom pattern outline intersects itself ({where}); "
                         "give simple closed contours that do not cross")


def _polygon_signed_distance(P: np.ndarray, x: np.ndarray, offsets: np.ndarray | None = None) -> np.ndarray:
    """Signed distance ``(q,)`` of points ``x (q, 2)`` to the closed loops ``P (k, 2)`` (loop
    starts ``offsets``; one loop when None), negative inside under the even-odd rule over all
    loops (so a loop inside another is a hole)."""
    offsets = np.array([0, len(P)]) if offsets is None else np.asarray(offsets)
    A, B = P[None], P[_loop_next(offsets)][None]
    e = B - A
    w = x[:, None, :] - A
    t = np.clip((w * e).sum(axis=2) / (e * e).sum(axis=2), 0.0, 1.0)
    dist = np.linalg.norm(w - t[..., None] * e, axis=2).min(axis=1)
    ya, yb = A[..., 1], B[..., 1]
    crosses = (ya > x[:, 1:2]) != (yb > x[:, 1:2])
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = A[..., 0] + (x[:, 1:2] - ya) * e[..., 0] / e[..., 1]
    inside = (crosses & (x[:, 0:1] < xint)).sum(axis=1) % 2 == 1
    return np.where(inside, -dist, dist)


@njit(cache=True)
def _tps_phi(r2):
    # r^2 log r = r2 log(r2) / 2, and 0 at r = 0
    return 0.5 * r2 * np.log(r2) if r2 > 0.0 else 0.0


@njit(cache=True, parallel=True)
def _tps_eval(x, centers, weights, affine):
    q = x.shape[0]
    f = np.empty(q)
    g = np.empty((q, 2))
    for i in prange(q):
        fx = affine[0] + affine[1] * x[i, 0] + affine[2] * x[i, 1]
        gx, gy = affine[1], affine[2]
        for c in range(centers.shape[0]):
            dx = x[i, 0] - centers[c, 0]
            dy = x[i, 1] - centers[c, 1]
            r2 = dx * dx + dy * dy
            if r2 > 0.0:
                lg = np.log(r2)
                fx += weights[c] * 0.5 * r2 * lg
                k = weights[c] * (lg + 1.0)   # d(r^2 log r)/dx = (2 log r + 1) dx
                gx += k * dx
                gy += k * dy
        f[i] = fx
        g[i, 0], g[i, 1] = gx, gy
    return f, g


@njit(cache=True, parallel=True)
def _tps_table(nodes, centers, weights, affine):
    """f, f_x, f_y, f_xy of the TPS at ``nodes (q, 2)``: ``(q, 4)``."""
    q = nodes.shape[0]
    out = np.empty((q, 4))
    for i in prange(q):
        f = affine[0] + affine[1] * nodes[i, 0] + affine[2] * nodes[i, 1]
        gx, gy, gxy = affine[1], affine[2], 0.0
        for c in range(centers.shape[0]):
            dx = nodes[i, 0] - centers[c, 0]
            dy = nodes[i, 1] - centers[c, 1]
            r2 = dx * dx + dy * dy
            if r2 > 0.0:
                lg = np.log(r2)
                f += weights[c] * 0.5 * r2 * lg
                k = weights[c] * (lg + 1.0)
                gx += k * dx
                gy += k * dy
                gxy += weights[c] * 2.0 * dx * dy / r2
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = f, gx, gy, gxy
    return out


@njit(cache=True)
def _hermite(t):
    """Cubic Hermite basis (value at 0, value at 1, slope at 0, slope at 1) and derivatives."""
    t2, t3 = t * t, t * t * t
    return ((2 * t3 - 3 * t2 + 1, -2 * t3 + 3 * t2, t3 - 2 * t2 + t, t3 - t2),
            (6 * t2 - 6 * t, -6 * t2 + 6 * t, 3 * t2 - 4 * t + 1, 3 * t2 - 2 * t))


@njit(cache=True, parallel=True)
def _hermite_eval(x, table, lo, h, fit_radius):
    """Bicubic Hermite interpolation of the tabulated TPS (value, gradient) at ``x (q, 2)``.

    Outside the fitted disk the value is the distance bound |x| - 1 to the unit circle that
    holds the outline (positive there, so the pattern is inactive).
    """
    q = x.shape[0]
    n = table.shape[0]
    f = np.empty(q)
    g = np.empty((q, 2))
    for i in prange(q):
        rx, ry = x[i, 0], x[i, 1]
        r = np.sqrt(rx * rx + ry * ry)
        if r >= fit_radius:
            f[i] = r - 1.0
            g[i, 0], g[i, 1] = rx / r, ry / r
            continue
        u = (rx - lo) / h
        v = (ry - lo) / h
        a = min(max(int(np.floor(u)), 0), n - 2)
        b = min(max(int(np.floor(v)), 0), n - 2)
        hu, du = _hermite(u - a)
        hv, dv = _hermite(v - b)
        val, gu, gv = 0.0, 0.0, 0.0
        for ca in range(2):
            for cb in range(2):
                # corner data in the unit cell: value, h f_x, h f_y, h^2 f_xy
                t0 = table[a + ca, b + cb, 0]
                t1 = h * table[a + ca, b + cb, 1]
                t2 = h * table[a + ca, b + cb, 2]
                t3 = h * h * table[a + ca, b + cb, 3]
                val += t0 * hu[ca] * hv[cb] + t1 * hu[2 + ca] * hv[cb] + t2 * hu[ca] * hv[2 + cb] + t3 * hu[2 + ca] * hv[2 + cb]
                gu += t0 * du[ca] * hv[cb] + t1 * du[2 + ca] * hv[cb] + t2 * du[ca] * hv[2 + cb] + t3 * du[2 + ca] * hv[2 + cb]
                gv += t0 * hu[ca] * dv[cb] + t1 * hu[2 + ca] * dv[cb] + t2 * hu[ca] * dv[2 + cb] + t3 * hu[2 + ca] * dv[2 + cb]
        f[i] = val
        g[i, 0], g[i, 1] = gu / h, gv / h
    return f, g


@dataclass
class CustomOutline:
    """A customized pattern's normalised contours and their thin-plate RBF fit (eq. 8).

    ``outline (k, 2)``: the user's contours stacked, mapped so that their minimum enclosing circle
    is the unit circle at the origin; ``offsets (L + 1,)``: where each of the L contours starts in
    ``outline`` (the last entry is k); the pattern is the even-odd interior of all contours (a
    contour inside another is a hole). ``centers (m, 2)``, ``weights (m,)``, ``affine (3,)``:
    f(x) = sum_i w_i phi(|x - x_i|) + a0 + a1 x + a2 y, phi(r) = r^2 log r, fitted to the signed
    distance to the contours (negative inside) on the disk of radius ``fit_radius``.
    """

    outline: np.ndarray
    centers: np.ndarray
    weights: np.ndarray
    affine: np.ndarray
    fit_radius: float
    offsets: np.ndarray | None = None
    table: np.ndarray | None = None

    def contours(self) -> list[np.ndarray]:
        """The normalised contours, one ``(k_i, 2)`` array each."""
        o = self.offsets if self.offsets is not None else np.array([0, len(self.outline)])
        return [self.outline[o[i]:o[i + 1]] for i in range(len(o) - 1)]

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fitted function ``(q,)`` and its gradient ``(q, 2)`` at normalised points ``(q, 2)``
        (the exact RBF sum, O(m) per point)."""
        return _tps_eval(np.ascontiguousarray(x, dtype=np.float64), self.centers, self.weights, self.affine)

    def interpolate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The fit by bicubic Hermite interpolation of its values and derivatives, tabulated
        once on CUSTOM_TABLE^2 nodes over [-fit_radius, fit_radius]^2: O(1) per point instead of
        O(m), C1, and its gradient is the interpolant's own, so parameter derivatives stay
        consistent; measured on a star: 1e-8 typical, 2e-4 (of the enclosing radius) at worst next
        to the outline, where the TPS is only C1 at its centers. Outside the fitted disk: |x| - 1."""
        if self.table is None:
            n = CUSTOM_TABLE
            g = np.linspace(-self.fit_radius, self.fit_radius, n)
            nodes = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
            self.table = _tps_table(nodes, self.centers, self.weights, self.affine).reshape(n, n, 4)
        h = 2.0 * self.fit_radius / (self.table.shape[0] - 1)
        return _hermite_eval(np.ascontiguousarray(x, dtype=np.float64), self.table, -self.fit_radius, h,
                             self.fit_radius)


def _stacked_contours(outline) -> tuple[np.ndarray, np.ndarray]:
    """``outline``: one ``(k, 2)`` polygon or a sequence of them (contours) -> the stacked
    vertices ``(k, 2)`` and loop starts ``(L + 1,)``, each loop without a repeated closing point
    or repeated consecutive points. InputError for a malformed array or a loop of < 3 points."""
    arr = None
    if not isinstance(outline, (list, tuple)) or (len(outline) and np.ndim(outline[0]) == 1):
        arr = np.asarray(outline, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise InputError(f"engrave: a custom pattern outline is a (k, 2) array of points, got shape {arr.shape}")
        loops = [arr]
    else:
        loops = [np.asarray(c, dtype=np.float64) for c in outline]
    clean = []
    for n, P in enumerate(loops):
        if P.ndim != 2 or P.shape[1] != 2:
            raise InputError(f"engrave: contour {n} of a custom pattern is a (k, 2) array of points, got shape {P.shape}")
        if len(P) > 1 and np.allclose(P[0], P[-1]):
            P = P[:-1]
        P = P[np.r_[True, np.linalg.norm(np.diff(P, axis=0), axis=1) > 0]]
        if len(P) < 3:
            which = "outline" if len(loops) == 1 else f"contour {n}"
            raise InputError(f"engrave: a custom pattern {which} needs at least 3 distinct points")
        clean.append(P)
    offsets = np.r_[0, np.cumsum([len(P) for P in clean])].astype(np.int64)
    return np.concatenate(clean), offsets


def normalized_outline(outline) -> tuple[np.ndarray, np.ndarray]:
    """The contours of a customized pattern mapped into its minimum enclosing circle (the unit
    circle at the origin, paper 000 §4.1.3, ref. [50]), checked: ``(P (k, 2), offsets (L + 1,))``.

    ``outline``: one ``(k, 2)`` polygon or a sequence of contours (even-odd: a contour inside
    another is a hole). Raises InputError for fewer than 3 distinct points in a contour, contours
    that cross themselves or each other, or an even-odd interior of no area.
    """
    P, offsets = _stacked_contours(outline)
    center, radius = min_enclosing_circle(P)
    if radius <= 0:
        raise InputError("engrave: the custom pattern outline has no extent")
    P = (P - center) / radius
    _check_outline(P, offsets)
    areas = np.array([0.5 * np.sum(c[:, 0] * np.roll(c[:, 1], -1) - np.roll(c[:, 0], -1) * c[:, 1])
                      for c in np.split(P, offsets[1:-1])])
    if np.any(np.abs(areas) < 1e-9):
        raise InputError("engrave: the custom pattern outline encloses no area")
    return P, offsets


def custom_outline(outline, samples: int = CUSTOM_SAMPLES, seed: int = 0) -> CustomOutline:
    """Normalise a user outline (one polygon, or several contours with holes) by its minimum
    enclosing circle and fit it with thin-plate RBFs (paper 000 §4.1.3, eq. 8).

    The fit is in the pattern's plane (the 2D thin-plate spline r^2 log r with an affine term):
    the pattern is the prism over these contours (see :func:`custom_pattern`), so the third
    coordinate of eq. 8 carries no information. Of the ``samples`` centers, a share sits on the
    contours (value 0: every vertex of every contour, plus points spaced evenly along all of them,
    in proportion to their lengths) and the rest on a jittered grid over the disk of radius
    CUSTOM_FIT_RADIUS (value: the signed distance to the nearest contour, negative in the even-odd
    interior); the interpolation system is solved exactly, so the contour samples are reproduced
    to round-off and every contour, outer or hole, is a zero level of the fit.

    Raises InputError as :func:`normalized_outline`.
    """
    P, offsets = normalized_outline(outline)
    nxt = _loop_next(offsets)
    rng = np.random.default_rng(seed)
    # contour samples: all vertices plus points spaced evenly along the perimeters
    n_out = max(int(_OUTLINE_FRACTION * samples), len(P))
    seg = np.linalg.norm(P[nxt] - P, axis=1)
    per = np.maximum(np.rint(seg / seg.sum() * n_out).astype(np.int64), 1)
    e = np.repeat(np.arange(len(P)), per)
    t = (np.arange(per.sum()) - np.repeat(np.cumsum(per) - per, per)) / per[e]
    on = P[e] + t[:, None] * (P[nxt][e] - P[e])
    gap = _CENTER_GAP * seg.sum() / len(on)
    # off-contour samples: a jittered grid over the fitting disk
    n_off = max(samples - len(on), 16)
    R = CUSTOM_FIT_RADIUS
    h = np.sqrt(np.pi * R * R / n_off)
    g = np.arange(-R, R + h, h)
    grid = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    grid += rng.uniform(-0.25 * h, 0.25 * h, grid.shape)
    grid = grid[np.linalg.norm(grid, axis=1) <= R]
    sd = _polygon_signed_distance(P, grid, offsets)
    off, val = grid[np.abs(sd) > gap], sd[np.abs(sd) > gap]
    X = np.r_[on, off]
    f = np.r_[np.zeros(len(on)), val]
    r2 = ((X[:, None, :] - X[None, :, :]) ** 2).sum(axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        A = np.where(r2 > 0, 0.5 * r2 * np.log(np.where(r2 > 0, r2, 1.0)), 0.0)
    poly = np.column_stack([np.ones(len(X)), X])
    K = np.block([[A, poly], [poly.T, np.zeros((3, 3))]])
    coef = solve(K, np.r_[f, np.zeros(3)], assume_a="sym")
    return CustomOutline(outline=P, centers=np.ascontiguousarray(X), weights=coef[:len(X)].copy(),
                         affine=coef[len(X):].copy(), fit_radius=R, offsets=offsets)


def custom_pattern(points: np.ndarray, cell: np.ndarray, centers: np.ndarray, frames: np.ndarray,
                   outline: CustomOutline, s_x: np.ndarray, alpha: np.ndarray, half_height: float,
                   flip: np.ndarray | None = None):
    """Customized pattern of eq. 8: the normalised outline scaled by s_x (= s_y; s_z = 1) and
    turned by alpha in the tangent plane, as a prism of half-height ``half_height`` along the
    cell normal.

    With (x, y, z) = Lambda(alpha) R^z (r - c0): P = max(s_x f(x / s_x, y / s_x), |z| - H). f is
    a fitted signed distance, so s_x f(. / s_x) is one too, in mesh units; s_x is the pattern's
    radius (its minimum enclosing circle). H = ``half_height`` should exceed half the shell
    thickness so the hole goes through (the paper offsets the sheet by the thickness h0).

    ``flip (c,)``: -1 where the cell draws the outline mirrored (y -> -y in the pattern's own
    coordinates: the mirror image of a cell's pattern across a plane of symmetry), +1 or None
    elsewhere.

    Returns value ``(k,)`` and ``grad (k, 2)`` = dP / d(s_x, alpha) (zero where the prism's caps
    are active).
    """
    X = _local(points, cell, centers, frames)
    ac, sc = alpha[cell], np.asarray(s_x, dtype=np.float64)[cell]
    fl = 1.0 if flip is None else np.asarray(flip, dtype=np.float64)[cell]
    c, s = np.cos(ac), np.sin(ac)
    xh = c * X[:, 0] + s * X[:, 1]
    yh = -s * X[:, 0] + c * X[:, 1]
    xi = np.column_stack([xh / sc, fl * yh / sc])
    f, g = outline.interpolate(xi)
    side = sc * f
    cap = np.abs(X[:, 2]) - half_height
    value = np.maximum(side, cap)
    grad = np.zeros((len(points), 2))
    act = side >= cap
    grad[act, 0] = f[act] - np.einsum("kj,kj->k", g[act], xi[act])
    # d xh / d alpha = yh, d yh / d alpha = -xh
    grad[act, 1] = (g[:, 0] * yh - fl * g[:, 1] * xh)[act]
    return value, grad


def custom_radius(outline: CustomOutline, s_x: np.ndarray, half_height: float) -> np.ndarray:
    """Culling radius ``(c,)``: the fitted disk, or the prism's corner if that is farther. Beyond
    the disk the pattern is taken as +inf (its fitted value at the disk's rim is about
    (fit_radius - 1) s_x, positive)."""
    s_x = np.asarray(s_x, dtype=np.float64)
    return np.hypot(outline.fit_radius * s_x, half_height) * np.ones_like(s_x)


# ---------------------------------------------------------------------------------------------
# truss struts of the dual design (§4.2.3)


def strut_frames(a: np.ndarray, b: np.ndarray, normals: np.ndarray):
    """Centers ``(e, 3)``, frames ``(e, 3, 3)`` (rows x, y, z; world -> local) and half lengths
    ``(e,)`` of struts from ``a (e, 3)`` to ``b (e, 3)``: local y along the strut (its L2 is half
    the length), z the given surface normal made orthogonal to it, x = y cross z in the plane."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    d = b - a
    half = 0.5 * np.linalg.norm(d, axis=1)
    if (half <= 0).any():
        raise InputError("engrave: a strut has zero length (two cells share a center)")
    y = d / (2.0 * half[:, None])
    n = np.asarray(normals, dtype=np.float64)
    z = n - np.einsum("ek,ek->e", n, y)[:, None] * y
    zn = np.linalg.norm(z, axis=1)
    if (zn <= 1e-12).any():
        raise InputError("engrave: a strut runs along the surface normal")
    z /= zn[:, None]
    x = np.cross(y, z)
    return 0.5 * (a + b), np.stack([x, y, z], axis=1), half


def strut_widths(weights: np.ndarray, w_min: float, w_max: float) -> np.ndarray:
    """Half-widths ``(e,)`` of the struts, linear in a per-edge weight (e.g. the strain energy of
    the input shell along the edge, paper §4.2.3): the smallest weight gets ``w_min``, the
    largest ``w_max`` (all ``w_max`` when the weights are equal)."""
    w = np.asarray(weights, dtype=np.float64)
    if not (0 < w_min <= w_max):
        raise InputError(f"engrave: strut widths need 0 < w_min <= w_max, got {w_min}, {w_max}")
    span = w.max() - w.min() if len(w) else 0.0
    if span <= 0:
        return np.full(len(w), float(w_max))
    return w_min + (w_max - w_min) * (w - w.min()) / span


def strut_pattern(points: np.ndarray, edge: np.ndarray, centers: np.ndarray, frames: np.ndarray,
                  half_length: np.ndarray, L1: np.ndarray, L3: np.ndarray, p: float = STRUT_SHAPE):
    """Strut super-ellipsoid of eq. 15 (p = 8): semi-axes (L1, half length, L3) in its frame.

    Returns E ``(k,)`` (negative inside the strut) and ``grad (k, 2)`` = dE / d(L1, L3).
    """
    X = _local(points, edge, centers, frames)
    L = np.column_stack([L1[edge], half_length[edge], L3[edge]])
    E, _, d_L, _ = superellipsoid(X, L, np.full(len(X), float(p)))
    return E, d_L[:, [0, 2]]


def strut_radius(half_length: np.ndarray, L1: np.ndarray, L3: np.ndarray, phi_max: float,
                 p: float = STRUT_SHAPE) -> np.ndarray:
    """Culling radius ``(e,)`` of the struts (as :func:`regular_radius`)."""
    L = np.column_stack([L1, half_length, L3])
    return regular_radius(L, np.full(len(L), float(p)), phi_max)


# ---------------------------------------------------------------------------------------------
# engraving (eq. 12) and dual engraving (eq. 14-16)


@dataclass
class ImplicitField:
    """An engraved shape on query points.

    ``phi (q,)``: the implicit function (eq. 13: > 0 inside); ``active (q,)``: -1 where the shell
    function is the active branch, else the index of the active pattern (for a dual design,
    0..c-1 the kept patterns and c..c+e-1 the struts); ``grad (q, n)``: dphi / d(parameters of
    the active pattern), zero where the shell is active.
    """

    phi: np.ndarray
    active: np.ndarray
    grad: np.ndarray


def _min_per_point(q, point_idx, value):
    """Smallest value ``(q,)`` (inf where no pair) and the pair attaining it ``(q,)`` (-1)."""
    best = np.full(q, np.inf)
    arg = np.full(q, -1, dtype=np.int64)
    if len(point_idx):
        order = np.lexsort((value, point_idx))
        first = order[np.r_[True, point_idx[order][1:] != point_idx[order][:-1]]]
        best[point_idx[first]] = value[first]
        arg[point_idx[first]] = first
    return best, arg


def engrave(phi_shell: np.ndarray, point_idx: np.ndarray, cell_idx: np.ndarray, value: np.ndarray,
            grad: np.ndarray) -> ImplicitField:
    """Engraved shell of eq. 12: Phi = min(phi_shell, P_1, ..., P_N), on ``q`` points.

    ``phi_shell (q,)``; pairs ``point_idx, cell_idx (k,)`` with the pattern ``value (k,)`` and
    ``grad (k, n)`` from a pattern function. Derivative on the active branch (module docstring).
    """
    phi_shell = np.asarray(phi_shell, dtype=np.float64)
    q = len(phi_shell)
    best, arg = _min_per_point(q, point_idx, value)
    use = best < phi_shell
    phi = np.where(use, best, phi_shell)
    active = np.where(use, cell_idx[np.maximum(arg, 0)], -1)
    out = np.zeros((q, grad.shape[1]))
    out[use] = grad[arg[use]]
    return ImplicitField(phi=phi, active=active, grad=out)


def dual_engrave(phi_shell: np.ndarray, point_idx: np.ndarray, cell_idx: np.ndarray, value: np.ndarray,
                 grad: np.ndarray, strut_point_idx: np.ndarray, strut_idx: np.ndarray, strut_value: np.ndarray,
                 strut_grad: np.ndarray, n_cells: int, far_value: float | None = None) -> ImplicitField:
    """Dual engraving of eq. 14-16: the kept islands max_i min(phi_shell, -P_i) joined by the
    struts max_e min(phi_shell, -E_e); Phi^DE = max(phi_retain, phi_truss).

    The paper writes min(phi_shell, E_e) in eq. 15; since E_e < 0 inside a strut, the strut's
    solid is min(phi_shell, -E_e), as for the islands in eq. 14. Points no pattern or strut
    reaches (culled, so -P <= -phi_max) get min(phi_shell, ``far_value``), default
    -max(phi_shell). ``grad`` columns: the pattern's parameters, or (L1, L3) of a strut; active
    ids: 0..n_cells-1 patterns, n_cells + e for strut e.
    """
    phi_shell = np.asarray(phi_shell, dtype=np.float64)
    q = len(phi_shell)
    far = -float(np.max(phi_shell)) if far_value is None else float(far_value)
    bp, ap = _min_per_point(q, point_idx, value)
    bs, as_ = _min_per_point(q, strut_point_idx, strut_value)
    strut_wins = bs < bp
    keep = -np.minimum(bp, bs)                     # max over islands and struts of -P
    covered = np.isfinite(keep)
    keep = np.where(covered, keep, far)
    use = covered & (keep < phi_shell)
    phi = np.minimum(phi_shell, keep)
    ncol = max(grad.shape[1], strut_grad.shape[1])
    out = np.zeros((q, ncol))
    active = np.full(q, -1, dtype=np.int64)
    sel = use & ~strut_wins
    out[sel, :grad.shape[1]] = -grad[ap[sel]]
    active[sel] = cell_idx[ap[sel]]
    sel = use & strut_wins
    out[sel, :strut_grad.shape[1]] = -strut_grad[as_[sel]]
    active[sel] = n_cells + strut_idx[as_[sel]]
    return ImplicitField(phi=phi, active=active, grad=out)


def parameter_gradient(field: ImplicitField, weights: np.ndarray, n_owners: int) -> np.ndarray:
    """sum_q weights_q dPhi_q / dtheta per pattern: ``(n_owners, n)``.

    ``weights (q,)`` is e.g. H'(Phi_q) v_b / 8 for the volume of eq. 28; ``n_owners`` the number
    of patterns (plus struts for a dual design).
    """
    on = field.active >= 0
    return np.stack([np.bincount(field.active[on], weights[on] * field.grad[on, j], minlength=n_owners)
                     for j in range(field.grad.shape[1])], axis=1)
