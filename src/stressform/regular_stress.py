"""Stress where it counts: the largest von Mises stress outside small zones around support
boundaries and point-like loads, where linear elasticity is singular (../shared/notes/
stress-where-it-counts.md; DESIGN.md "verdict").

At the edge of a clamped support, under a point load or a small load patch the elastic stress grows
without bound as the mesh is refined (for a clamped plate edge roughly like r^-lambda, 0 < lambda
< 1), while compliance and the stress a few element sizes away converge (Saint-Venant). The
*regular* maximum excludes every element that reaches within ``radius`` of a supported node or of
the nodes of a point-like load; the peak is reported beside it. The zone is chosen once, on the
coarse mesh, and kept under refinement, so that the change of the regular value under one
refinement is the evidence that the zone is large enough.

Sharp steps in a wall (a rib's foot on its skin: the surface turns by more than 45 degrees within
one sampling edge) are idealized re-entrant corners, singular too (the note lists "a sharp step in
thickness"): :func:`sharp_steps` finds them on a layered height-field check and :func:`with_steps`
leaves out ``STEP_ZONE_WALLS`` thinnest walls around them. Measured on shelf-small's ribs: the
nodal maximum rose 3.25 -> 4.40 sigma_0 (+36%) when the sampling at the steps was halved, the
regular value with the step zones 1.376 -> 1.357 (-1.4%), compliance 0.1%.

Layer: analysis (plain arrays in, SI).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

#: The zone radius is at least this many element sizes (DESIGN.md: two check-element sizes).
ZONE_ELEMENT_SIZES = 2.0
#: A load is point-like when its loaded nodes span at most this many zone radii (bounding-box
#: diagonal): a point force, or a patch no wider than the zone it would get.
POINT_LIKE_SPAN_RADII = 2.0

#: Sharp steps: a sheet rising more than this (rise / run along a sampling edge: 1 = 45 degrees).
STEP_SLOPE = 1.0
#: The zone around a sharp step, in thinnest walls at the part's steps (the note: "of the order of
#: the wall thickness"; one wall did not converge on shelf-small, +6% under refinement, two did).
STEP_ZONE_WALLS = 2.0

#: Corner nodes per element kind: triangles (shell mid-surfaces) and tetrahedra (tet4 / tet10).
_CORNERS = {3: 3, 4: 4, 10: 4}


def corner_nodes(elements: np.ndarray) -> np.ndarray:
    """The corner columns of ``elements`` (m, 3 | 4 | 10): (m, 3) triangles or (m, 4) tetrahedra."""
    return elements[:, :_CORNERS[elements.shape[1]]]


def element_size(points: np.ndarray, elements: np.ndarray) -> float:
    """A typical element size (same unit as ``points``): the median over elements of their mean
    corner edge length."""
    c = corner_nodes(elements)
    k = c.shape[1]
    pairs = [(i, j) for i in range(k) for j in range(i + 1, k)]
    lengths = np.stack([np.linalg.norm(points[c[:, i]] - points[c[:, j]], axis=1) for i, j in pairs], axis=1)
    return float(np.median(lengths.mean(axis=1)))


def default_zone_radius(points: np.ndarray, elements: np.ndarray, wall: float | None = None) -> float:
    """r = max(wall thickness, ZONE_ELEMENT_SIZES element sizes) (same unit as ``points``)."""
    return max(wall or 0.0, ZONE_ELEMENT_SIZES * element_size(points, elements))


def point_like(points: np.ndarray, loaded: np.ndarray, radius: float) -> bool:
    """Whether the loaded nodes ``loaded (n,) bool`` span at most POINT_LIKE_SPAN_RADII zone radii."""
    P = points[loaded]
    return len(P) > 0 and float(np.linalg.norm(P.max(axis=0) - P.min(axis=0))) <= POINT_LIKE_SPAN_RADII * radius


def singular_sources(points: np.ndarray, supported: np.ndarray, loaded: list[np.ndarray],
                     radius: float) -> np.ndarray:
    """(k, 3) points around which stress is singular: every supported node (``supported (n,) bool``)
    and the nodes of every point-like load (``loaded``: one (n,) bool mask per load)."""
    mask = supported.copy()
    for m in loaded:
        if point_like(points, m, radius):
            mask |= m
    return points[mask]


def regular_maximum(points: np.ndarray, elements: np.ndarray, von_mises: np.ndarray, sources: np.ndarray,
                    radius: float, per_node: bool) -> dict:
    """The peak and the regular maximum of a von Mises field [Pa].

    ``von_mises`` is per element (m,), ``per_node`` false -- a shell's face stresses, constant over each triangle: an
    element is in the singular zone when one of its corners lies within ``radius`` of a source point
    -- or per node (n,), ``per_node`` true -- a solid's nodal stresses, each P2 tet's linear stress evaluated at its
    nodes and averaged (at a bending surface the quadrature points sit inside the wall, the nodes
    on it): a node is in the zone when it lies within ``radius``. ``sources (k, 3)`` and ``points
    (n, 3)`` in the same unit. Returns ``peak``, ``peak_at``, ``regular``, ``regular_at`` (element
    centroid or node), ``radius``, ``excluded`` (elements or nodes in the zone), ``in_zone`` (their
    mask) and ``all_excluded`` (the zone covers the part: the regular value is then the peak).
    """
    c = corner_nodes(elements)
    vm = np.asarray(von_mises, dtype=float)
    near = np.zeros(len(points), dtype=bool)
    used = np.arange(len(points)) if per_node else np.unique(c)
    if len(sources) and radius > 0:
        d, _ = cKDTree(sources).query(points[used], distance_upper_bound=radius)
        near[used] = d < radius
    if per_node:
        candidates = np.zeros(len(points), dtype=bool)
        candidates[np.unique(elements)] = True
        in_zone = near | ~candidates
        at = lambda i: points[i]  # noqa: E731
    else:
        in_zone = near[c].any(axis=1)
        at = lambda e: points[c[e]].mean(axis=0)  # noqa: E731
    ip = int(np.argmax(vm))
    return {"peak": float(vm[ip]), "peak_at": at(ip), "radius": float(radius),
            **_regular_outside(vm, in_zone, at)}


def _regular_outside(vm: np.ndarray, in_zone: np.ndarray, at) -> dict:
    """The largest of ``vm`` outside ``in_zone`` (the peak where the zone covers everything) and
    where (``at(index)``), with the zone's size: the entries a zone changes."""
    all_excluded = bool(in_zone.all())
    ir = int(np.argmax(vm)) if all_excluded else int(np.flatnonzero(~in_zone)[np.argmax(vm[~in_zone])])
    return {"regular": float(vm[ir]), "regular_at": at(ir), "excluded": int(in_zone.sum()), "in_zone": in_zone,
            "all_excluded": all_excluded}


def sharp_steps(bottom: np.ndarray, top: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, float]:
    """The sharp steps of a wall sampled as columns over a mid-surface triangulation.

    bottom, top (n, 3): the two sheets over the sampled vertices; F (m, 3) the sampled triangles
    (columns with material only). An edge is a sharp step when either sheet rises across it by
    more than STEP_SLOPE times the edge's run, the rise measured along the wall's direction
    ``top - bottom``, and neither end lies on the sampled region's boundary: a hole's rim or the
    part's edge is a free edge whose stress concentration is real (an engraved hole's), not a
    re-entrant corner, even where grazing rays thin its last columns. Returns (the step edges' column points,
    (k, 3): both sheets at both ends; the zone radius STEP_ZONE_WALLS x the thinnest wall at a
    step, 0 when there is none).
    """
    from .geometry.topology import boundary_edges, edges

    E, _ = edges(F)
    if not len(E):
        return np.zeros((0, 3)), 0.0
    a, b = E[:, 0], E[:, 1]
    t = np.linalg.norm(top - bottom, axis=1)
    axis = (top - bottom) / np.maximum(t, 1e-300)[:, None]
    nu = axis[a] + axis[b]
    nu /= np.maximum(np.linalg.norm(nu, axis=1), 1e-300)[:, None]
    mid = 0.5 * (top + bottom)
    d = mid[b] - mid[a]
    run = np.linalg.norm(d - np.einsum("ij,ij->i", d, nu)[:, None] * nu, axis=1)
    rise = np.maximum(np.abs(np.einsum("ij,ij->i", top[b] - top[a], nu)),
                      np.abs(np.einsum("ij,ij->i", bottom[b] - bottom[a], nu)))
    rim = np.zeros(len(top), dtype=bool)
    rim[boundary_edges(F).ravel()] = True
    sharp = (rise > STEP_SLOPE * np.maximum(run, 1e-300)) & ~rim[a] & ~rim[b]
    if not sharp.any():
        return np.zeros((0, 3)), 0.0
    ends = np.unique(E[sharp].ravel())
    wall = float(np.minimum(t[a[sharp]], t[b[sharp]]).min())
    return np.vstack([bottom[ends], top[ends]]), STEP_ZONE_WALLS * wall


def with_steps(zone: dict, points: np.ndarray, von_mises: np.ndarray, steps: np.ndarray, radius: float) -> dict:
    """``zone`` (a per-node :func:`regular_maximum` dict) with the nodes within ``radius`` of the
    ``steps`` points (:func:`sharp_steps`, :func:`capsule_creases`) also left out: the regular
    maximum outside both zones; ``step_radius``, ``step_points`` (their count), ``steps`` (the
    points) and ``regular_without_steps`` (the value outside the support and load zones only) added."""
    out = dict(zone, step_radius=float(radius), step_points=int(len(steps)), steps=np.asarray(steps),
               regular_without_steps=zone["regular"])
    if not len(steps) or radius <= 0:
        return out
    d, _ = cKDTree(steps).query(points, distance_upper_bound=radius)
    out.update(_regular_outside(np.asarray(von_mises, dtype=float), zone["in_zone"] | (d < radius),
                                lambda i: points[i]))
    return out


#: Joint creases of a capsule union: two capsule surfaces pass within this many grid spacings of a
#: surface node ...
CREASE_TOL_SPACINGS = 0.25
#: ... with normals more than this far apart (degrees): a member entering a larger node sphere, or
#: two members meeting at an angle; a member's cap inside its own node sphere is tangent (0 degrees).
CREASE_ANGLE_DEG = 20.0
#: Candidate capsules per surface node (the nearest axis samples, deduplicated).
CREASE_CANDIDATES = 24


def capsule_creases(points: np.ndarray, capsules: np.ndarray, tol: float,
                    min_angle_deg: float = CREASE_ANGLE_DEG) -> np.ndarray:
    """The surface points of a capsule union that lie on a crease: where two capsules' surfaces meet
    at an angle, an idealized re-entrant edge (a truss joint's, where a member enters its node's
    sphere or meets another member), whose elastic stress is singular like a sharp step's.

    points (p, 3): nodes on the union's surface; capsules (c, 7): ``ax, ay, az, bx, by, bz, r``
    (a sphere has a = b); ``tol``: how close to both surfaces a crease point lies (same unit).
    Returns the crease points (k, 3). A point counts when its nearest two capsules' surfaces both
    pass within ``tol`` of it and their outward normals there differ by more than ``min_angle_deg``.
    """
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    C = np.asarray(capsules, dtype=np.float64).reshape(-1, 7)
    if len(P) == 0 or len(C) < 2:
        return np.zeros((0, 3))
    a, b, r = C[:, :3], C[:, 3:6], C[:, 6]
    length = np.linalg.norm(b - a, axis=1)
    step = 0.5 * float(r.min())
    counts = np.maximum(1, np.ceil(length / step).astype(np.int64) + 1)
    owner = np.repeat(np.arange(len(C)), counts)
    s = np.concatenate([np.linspace(0.0, 1.0, c) if c > 1 else np.zeros(1) for c in counts])
    samples = a[owner] + s[:, None] * (b - a)[owner]
    k = min(CREASE_CANDIDATES, len(samples))
    _, idx = cKDTree(samples).query(P, k=k)
    cand = owner[np.atleast_2d(idx).reshape(len(P), k)]
    cand = np.sort(cand, axis=1)
    dup = np.zeros_like(cand, dtype=bool)
    dup[:, 1:] = cand[:, 1:] == cand[:, :-1]
    # distance and outward normal of every (point, candidate capsule)
    A, D, R = a[cand], (b - a)[cand], r[cand]
    ll = np.einsum("pki,pki->pk", D, D)
    t = np.where(ll > 0, np.einsum("pki,pki->pk", P[:, None, :] - A, D) / np.where(ll > 0, ll, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    E = P[:, None, :] - A - t[..., None] * D
    norm = np.linalg.norm(E, axis=2)
    dist = np.where(dup, np.inf, np.abs(norm - R))
    normal = E / np.maximum(norm, 1e-300)[..., None]
    order = np.argsort(dist, axis=1)[:, :2]
    rows = np.arange(len(P))
    d1, d2 = dist[rows, order[:, 0]], dist[rows, order[:, 1]]
    n1, n2 = normal[rows, order[:, 0]], normal[rows, order[:, 1]]
    cos = np.einsum("pi,pi->p", n1, n2)
    on = (d1 <= tol) & (d2 <= tol) & (cos < np.cos(np.radians(min_angle_deg)))
    return P[on]
