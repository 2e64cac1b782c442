"""Pattern layout on the mid-surface: restricted centroidal Voronoi tessellation, cell polygons,
dual Delaunay edges, pattern frames and size bounds (paper 000 §4.2.1, §4.2.3).

The restricted Voronoi diagram (RVD) is computed on a fine, area-uniform random sampling of the
mid-surface: every sample belongs to the cell of its nearest site (Euclidean distance in 3D, which
is what "restricted" means), so cell areas and centroids are sample sums. Lloyd's iterations move
each site to its cell's centroid, projected back onto the surface (paper ref. [51]).

Each converged cell's polygon is then cut exactly in the tangent plane of its site: a large
square is clipped by the bisector planes of the candidate neighbours (sites whose cells meet it
in the sampling), and for cells on an open boundary, by the lines of the boundary edges nearest
to it. The polygon is exact for flat surfaces; on curved ones it is the tangent-plane section of
the 3D Voronoi cell. Clipping by boundary-edge lines assumes the boundary is locally convex
within one cell (a cell at a re-entrant corner is cut too small, never too large). A neighbour
whose bisector contributes an edge to either cell's polygon forms a dual Delaunay edge.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from stressform.errors import InputError
from stressform.geometry.distance import TriangleGrid
from stressform.geometry.topology import boundary_edges, face_areas, face_normals

log = logging.getLogger(__name__)

__all__ = [
    "mirror",
    "mirror_partners",
    "symmetric_sites",
    "VoronoiLayout",
    "pattern_frames",
    "restricted_voronoi",
    "rotation_from_directions",
    "size_bounds",
    "z_rotation",
]

#: Samples of the surface per Voronoi cell: cell areas carry a relative sampling noise of about
#: 1/sqrt(300) = 6 %; centroids, averaged over the cell, much less.
SAMPLES_PER_CELL = 300

#: Lloyd stops when no site moves more than this fraction of the mean cell spacing sqrt(A / cells).
LLOYD_TOL = 1e-3

#: A sample lies on the interface of its two nearest cells when the two site distances differ by
#: less than this many sample spacings sqrt(A / samples): such pairs are the candidate neighbours.
_INTERFACE_SPACINGS = 3.0

#: A bisector contributes to a polygon when its clipped edge is longer than this fraction of the
#: cell spacing: four cells meeting at one point (a square grid) give zero-length diagonals.
_EDGE_MIN_FRACTION = 1e-6

#: Steps of the R2 sequence (the plastic number's inverse powers), the 2D low-discrepancy
#: sequence used for the surface sampling.
_R2 = (0.7548776662466927, 0.5698402909980532)

#: Most polygon vertices per cell (a Voronoi cell rarely has more than 10).
_MAX_POLYGON = 64

#: Near-vertical test of eq. 9: |n x z0| below this means n is (anti)parallel to z0.
_PARALLEL_TOL = 1e-12


@dataclass
class VoronoiLayout:
    """Restricted centroidal Voronoi tessellation of a mid-surface (paper 000 §4.2.1).

    Attributes
    ----------
    centers : (c, 3) float64
        Converged sites on the surface = cell centroids (within ``LLOYD_TOL``): pattern centers c0.
    normals : (c, 3) float64
        Unit area-averaged surface normal of each cell (n_c of eq. 9).
    frames : (c, 3, 3) float64
        R^z of eq. 9 (rows n_x, n_y, n_z): world -> local, local z along the normal.
    areas : (c,) float64
        Area of each cell's polygon.
    polygon_vertices : (k, 3) float64
        Vertices of all cell polygons, counter-clockwise about the normal, in the cells' tangent
        planes; cell i's are ``polygon_vertices[polygon_offsets[i]:polygon_offsets[i + 1]]``.
    polygon_offsets : (c + 1,) int64
    boundary_distance : (c,) float64
        e_b of eq. 11: distance from the center to its polygon's boundary.
    edges : (e, 2) int64
        Dual Delaunay edges (i < j), pairs of adjacent cells.
    boundary_cells : (b,) int64
        Cells that touch the open boundary of the surface.
    boundary_points : (b, 3) float64
        Nearest point of the surface boundary to each boundary cell's center: the other end of the
        boundary struts of the dual design (§4.2.3).
    samples, sample_cell : (s, 3) float64, (s,) int64
        The sampling the RVD was computed on and each sample's cell.
    iterations : int
        Lloyd iterations run.
    """

    centers: np.ndarray
    normals: np.ndarray
    frames: np.ndarray
    areas: np.ndarray
    polygon_vertices: np.ndarray
    polygon_offsets: np.ndarray
    boundary_distance: np.ndarray
    edges: np.ndarray
    boundary_cells: np.ndarray
    boundary_points: np.ndarray
    samples: np.ndarray
    sample_cell: np.ndarray
    iterations: int

    def polygon(self, i: int) -> np.ndarray:
        """Vertices ``(m, 3)`` of cell ``i``'s polygon."""
        return self.polygon_vertices[self.polygon_offsets[i]:self.polygon_offsets[i + 1]]

    def strut_segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Struts of the dual design (§4.2.3): the Delaunay edges, then one strut from each
        boundary cell's center to the surface boundary. Returns start ``(e, 3)``, end ``(e, 3)``
        and the surface normal at the start ``(e, 3)``, e = len(edges) + len(boundary_cells)."""
        start = np.r_[self.centers[self.edges[:, 0]], self.centers[self.boundary_cells]]
        end = np.r_[self.centers[self.edges[:, 1]], self.boundary_points]
        normal = np.r_[self.normals[self.edges[:, 0]], self.normals[self.boundary_cells]]
        return start, end, normal

    @property
    def neighbour_counts(self) -> np.ndarray:
        """Number of Delaunay neighbours of each cell ``(c,)``."""
        return np.bincount(self.edges.ravel(), minlength=len(self.centers))


def _sample_surface(V, F, count, rng):
    """About ``count`` well-spread points on the mesh: per face, a number of points proportional
    to its area (at least one) on a randomly shifted R2 low-discrepancy sequence folded into the
    triangle. Returns points ``(s, 3)``, their faces ``(s,)`` and area weights ``(s,)`` (summing to
    the mesh area). Low discrepancy keeps the cell centroids and areas far less noisy than
    independent random points would."""
    area = face_areas(V, F)
    per = np.maximum(np.rint(area * (count / area.sum())).astype(np.int64), 1)
    face = np.repeat(np.arange(len(F)), per)
    k = np.arange(per.sum()) - np.repeat(np.cumsum(per) - per, per)
    shift = rng.random((len(F), 2))
    u = np.mod(k * _R2[0] + shift[face, 0], 1.0)
    v = np.mod(k * _R2[1] + shift[face, 1], 1.0)
    fold = u + v > 1.0
    u[fold], v[fold] = 1.0 - u[fold], 1.0 - v[fold]
    T = V[F[face]]
    pts = T[:, 0] + u[:, None] * (T[:, 1] - T[:, 0]) + v[:, None] * (T[:, 2] - T[:, 0])
    return pts, face, (area / per)[face]


def z_rotation(theta: np.ndarray) -> np.ndarray:
    """Lambda(theta) of eq. 2 for an array of angles: ``(..., 3, 3)`` (radians)."""
    theta = np.asarray(theta, dtype=np.float64)
    c, s = np.cos(theta), np.sin(theta)
    out = np.zeros(theta.shape + (3, 3))
    out[..., 0, 0], out[..., 0, 1] = c, s
    out[..., 1, 0], out[..., 1, 1] = -s, c
    out[..., 2, 2] = 1.0
    return out


def pattern_frames(normals: np.ndarray, alpha: np.ndarray | None = None) -> np.ndarray:
    """Pattern orientations R_i = Lambda(alpha_i) R_i^z (eq. 9-10), ``(c, 3, 3)``, world -> local.

    R^z has rows (n_x, n_y, n_z) with n_z the cell normal, n_x = n_z x z0 / |n_z x z0| (horizontal)
    and n_y = n_z x n_x. A normal along +z0 gives the identity, along -z0 a half turn about x.
    ``alpha (c,)`` in radians; ``None`` gives R^z.
    """
    n = np.asarray(normals, dtype=np.float64)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    z0 = np.array([0.0, 0.0, 1.0])
    nx = np.cross(n, z0)
    norm = np.linalg.norm(nx, axis=1)
    vertical = norm < _PARALLEL_TOL
    nx[~vertical] /= norm[~vertical, None]
    nx[vertical] = [1.0, 0.0, 0.0]
    ny = np.cross(n, nx)
    ny /= np.linalg.norm(ny, axis=1, keepdims=True)
    Rz = np.stack([nx, ny, n], axis=1)
    if alpha is None:
        return Rz
    return np.einsum("cij,cjk->cik", z_rotation(alpha), Rz)


def rotation_from_directions(frames: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Angles alpha ``(c,)`` (radians) that turn each frame's local x axis onto a tangent
    direction field ``(c, 3)`` (eq. 10 with a directional field, paper ref. [52]).

    The local x axis of Lambda(alpha) R^z is cos(alpha) n_x + sin(alpha) n_y, so
    alpha = atan2(d . n_y, d . n_x); the normal component of d is ignored.
    """
    d = np.asarray(directions, dtype=np.float64)
    return np.arctan2(np.einsum("ck,ck->c", d, frames[:, 1]), np.einsum("ck,ck->c", d, frames[:, 0]))


def size_bounds(boundary_distance: np.ndarray, thickness: float, min_feature: float,
                min_size: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on each pattern's largest dimension (eq. 11), ``(c,)`` each, mesh units.

    L_max = e_b - epsilon / 2 with epsilon = ``min_feature`` (printer resolution); L_min =
    ``min_size``, by default half the shell thickness (paper §4.2.1). Raises InputError when a
    cell is too small to hold its smallest pattern.
    """
    e_b = np.asarray(boundary_distance, dtype=np.float64)
    if min_feature < 0:
        raise InputError(f"engrave: min_feature must be >= 0, got {min_feature}")
    l_min = 0.5 * thickness if min_size is None else float(min_size)
    l_max = e_b - 0.5 * min_feature
    bad = l_max <= l_min
    if bad.any():
        raise InputError(f"engrave: {int(bad.sum())} of {len(e_b)} cells are too small for patterns of at "
                         f"least {l_min:g} (smallest e_b {e_b.min():g}): use fewer cells")
    return np.full_like(e_b, l_min), l_max


@njit(cache=True)
def _clip(poly, lab, n, a0, a1, b, label, out, out_lab):
    """Clip polygon ``poly[:n]`` (edge k from vertex k, label lab[k]) by a0 x + a1 y <= b."""
    m = 0
    for k in range(n):
        k1 = (k + 1) % n
        fp = a0 * poly[k, 0] + a1 * poly[k, 1] - b
        fq = a0 * poly[k1, 0] + a1 * poly[k1, 1] - b
        if fp <= 0.0 and m < out.shape[0]:
            out[m, 0], out[m, 1] = poly[k, 0], poly[k, 1]
            out_lab[m] = lab[k]
            m += 1
        if (fp <= 0.0) != (fq <= 0.0):
            w = fp / (fp - fq)
            if m < out.shape[0]:
                out[m, 0] = poly[k, 0] + w * (poly[k1, 0] - poly[k, 0])
                out[m, 1] = poly[k, 1] + w * (poly[k1, 1] - poly[k, 1])
                out_lab[m] = label if fp <= 0.0 else lab[k]
                m += 1
    return m


@njit(cache=True)
def _cell_polygons(sites, frames, half_size, nb_start, nb_idx, bd_start, bd_seg):
    """Tangent-plane polygons of all cells.

    Returns vertices (c, MAX, 2), edge labels (c, MAX) (neighbour id, -1 boundary edge, -2 the
    initial square) and vertex counts (c,).
    """
    c = sites.shape[0]
    verts = np.zeros((c, _MAX_POLYGON, 2))
    labels = np.full((c, _MAX_POLYGON), -2, dtype=np.int64)
    counts = np.zeros(c, dtype=np.int64)
    poly = np.empty((_MAX_POLYGON, 2))
    lab = np.empty(_MAX_POLYGON, dtype=np.int64)
    tmp = np.empty((_MAX_POLYGON, 2))
    tmp_lab = np.empty(_MAX_POLYGON, dtype=np.int64)
    for i in range(c):
        h = half_size[i]
        poly[0, 0], poly[0, 1] = -h, -h
        poly[1, 0], poly[1, 1] = h, -h
        poly[2, 0], poly[2, 1] = h, h
        poly[3, 0], poly[3, 1] = -h, h
        lab[:4] = -2
        n = 4
        for e in range(nb_start[i], nb_start[i + 1]):
            j = nb_idx[e]
            d0 = sites[j, 0] - sites[i, 0]
            d1 = sites[j, 1] - sites[i, 1]
            d2 = sites[j, 2] - sites[i, 2]
            a0 = d0 * frames[i, 0, 0] + d1 * frames[i, 0, 1] + d2 * frames[i, 0, 2]
            a1 = d0 * frames[i, 1, 0] + d1 * frames[i, 1, 1] + d2 * frames[i, 1, 2]
            # tangent-plane section of the 3D bisector plane x . d <= |d|^2 / 2
            n = _clip(poly, lab, n, a0, a1, 0.5 * (d0 * d0 + d1 * d1 + d2 * d2), j, tmp, tmp_lab)
            poly[:n], lab[:n] = tmp[:n], tmp_lab[:n]
        for e in range(bd_start[i], bd_start[i + 1]):
            p = np.empty(2)
            q = np.empty(2)
            for k in range(2):
                p[k] = ((bd_seg[e, 0, 0] - sites[i, 0]) * frames[i, k, 0] + (bd_seg[e, 0, 1] - sites[i, 1]) * frames[i, k, 1]
                        + (bd_seg[e, 0, 2] - sites[i, 2]) * frames[i, k, 2])
                q[k] = ((bd_seg[e, 1, 0] - sites[i, 0]) * frames[i, k, 0] + (bd_seg[e, 1, 1] - sites[i, 1]) * frames[i, k, 1]
                        + (bd_seg[e, 1, 2] - sites[i, 2]) * frames[i, k, 2])
            # the line through p, q; keep the side of the site (the origin)
            a0, a1 = q[1] - p[1], p[0] - q[0]
            b = a0 * p[0] + a1 * p[1]
            if a0 * a0 + a1 * a1 == 0.0:
                continue
            if b < 0.0:
                a0, a1, b = -a0, -a1, -b
            n = _clip(poly, lab, n, a0, a1, b, -1, tmp, tmp_lab)
            poly[:n], lab[:n] = tmp[:n], tmp_lab[:n]
        verts[i, :n] = poly[:n]
        labels[i, :n] = lab[:n]
        counts[i] = n
    return verts, labels, counts


def _csr(rows, cols, n):
    order = np.lexsort((cols, rows))
    rows, cols = rows[order], cols[order]
    start = np.searchsorted(rows, np.arange(n + 1)).astype(np.int64)
    return start, cols.astype(np.int64)


def _on_surface(grid: TriangleGrid, samples: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Nearest points of the surface to ``points (c, 3)`` (the nearest sample where a point is
    farther than the grid's band)."""
    _, foot, _ = grid.query(points)
    far = ~np.isfinite(foot[:, 0])
    if far.any():
        foot[far] = samples[cKDTree(samples).query(points[far])[1]]
    return foot


def mirror(points: np.ndarray, point: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Reflections ``(k, 3)`` of ``points (k, 3)`` (or directions, with ``point`` = 0) in the plane
    through ``point (3,)`` with normal ``normal (3,)``."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    d = (np.asarray(points, dtype=np.float64) - point) @ n
    return points - 2.0 * d[:, None] * n


def symmetric_sites(sites: np.ndarray, point: np.ndarray, normal: np.ndarray, band: float) -> np.ndarray:
    """Mirror-symmetric sites from a layout's ``sites (c, 3)``: those more than ``band`` on the
    positive side of the plane and their reflections, and those within ``band`` of it moved onto
    it (their own mirror images). The count may differ from ``c`` by a few."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    d = (sites - point) @ n
    pos, on = sites[d > band], sites[np.abs(d) <= band]
    on = on - ((on - point) @ n)[:, None] * n
    return np.concatenate([pos, mirror(pos, point, n), on])


def mirror_partners(centers: np.ndarray, point: np.ndarray, normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each centre's mirror partner ``(c,)`` (the centre nearest its reflection; itself on the
    plane) and the distance ``(c,)`` from the reflection to that partner (mesh units)."""
    dist, partner = cKDTree(centers).query(mirror(centers, point, normal))
    return partner.astype(np.int64), dist


def restricted_voronoi(V: np.ndarray, F: np.ndarray, cells: int, samples_per_cell: int = SAMPLES_PER_CELL,
                       max_iterations: int = 200, tol: float = LLOYD_TOL, seed: int = 0,
                       sites: np.ndarray | None = None) -> VoronoiLayout:
    """Restricted centroidal Voronoi tessellation of the surface ``(V, F)`` with ``cells`` sites
    by Lloyd's iterations on an area-uniform sampling (paper 000 §4.2.1, Fig. 6(b)).

    Parameters
    ----------
    V : (n, 3) float64, F : (m, 3) int64
        Mid-surface mesh (consistently oriented: its face normals give the cell normals).
    cells : int
        Number of sites N_p.
    samples_per_cell : int
        Sampling density of the RVD.
    max_iterations, tol
        Lloyd stops after ``max_iterations`` or when no site moves more than ``tol`` times the
        cell spacing sqrt(A / cells).
    seed : int
        Seed of the sampling and of the initial sites (results are reproducible).
    sites : (c, 3) float64, optional
        Given sites (user pattern centres, or a mirrored layout): projected onto the surface and
        kept there, no Lloyd iterations; ``cells`` is then ``len(sites)``.

    Returns
    -------
    VoronoiLayout
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if sites is not None:
        sites = np.asarray(sites, dtype=np.float64).reshape(-1, 3)
        cells = len(sites)
    if cells < 2:
        raise InputError(f"engrave: need at least 2 cells, got {cells}")
    rng = np.random.default_rng(seed)
    area = face_areas(V, F)
    total_area = area.sum()
    if not total_area > 0:
        raise InputError("engrave: the mid-surface has no area")
    n_samples = int(cells * samples_per_cell)
    samples, sample_face, weight = _sample_surface(V, F, n_samples, rng)
    n_samples = len(samples)
    spacing = np.sqrt(total_area / cells)
    sample_spacing = np.sqrt(total_area / n_samples)
    grid = TriangleGrid(V, F, band=spacing)
    wpos = samples * weight[:, None]
    iterations = 0
    if sites is None:
        sites = samples[rng.choice(n_samples, size=cells, replace=False, p=weight / weight.sum())]
    else:
        sites = _on_surface(grid, samples, sites)
        max_iterations = 0
    move = 0.0
    for iterations in range(1, max_iterations + 1):
        label = cKDTree(sites).query(samples, workers=-1)[1]
        count = np.bincount(label, weight, minlength=cells)
        centroid = np.stack([np.bincount(label, wpos[:, k], minlength=cells) for k in range(3)], axis=1)
        filled = count > 0
        centroid[filled] /= count[filled, None]
        centroid[~filled] = sites[~filled]
        foot = _on_surface(grid, samples, centroid)
        move = np.linalg.norm(foot - sites, axis=1).max()
        sites = foot
        if move < tol * spacing:
            break
    log.debug("Lloyd: %d iterations, last move %.3g of the spacing", iterations, move / spacing)
    if (np.bincount(cKDTree(sites).query(samples, workers=-1)[1], minlength=cells) == 0).any():
        raise InputError("engrave: a pattern centre has no part of the mid-surface nearer to it than to the "
                         "others (a duplicate, or too close to another); move or remove it")

    dist2, near2 = cKDTree(sites).query(samples, k=2)
    label = near2[:, 0]
    normals = np.stack([np.bincount(label, weight * face_normals(V, F)[sample_face, k], minlength=cells)
                        for k in range(3)], axis=1)
    nn = np.linalg.norm(normals, axis=1)
    if (nn == 0).any():
        raise InputError("engrave: a Voronoi cell has no area or no normal; use fewer cells")
    normals /= nn[:, None]
    frames = pattern_frames(normals)

    # candidate neighbours: pairs of cells meeting at samples near their common bisector
    iface = (dist2[:, 1] - dist2[:, 0]) < _INTERFACE_SPACINGS * sample_spacing
    pairs = np.unique(np.sort(near2[iface], axis=1), axis=0)
    nb_start, nb_idx = _csr(np.r_[pairs[:, 0], pairs[:, 1]], np.r_[pairs[:, 1], pairs[:, 0]], cells)

    # boundary edges, sampled at the sample spacing, to the cells of their sample points
    B = boundary_edges(F)
    if len(B):
        seg = V[B]
        length = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
        per = np.maximum(np.ceil(length / sample_spacing).astype(np.int64), 1) + 1
        e_of = np.repeat(np.arange(len(B)), per)
        t = (np.arange(per.sum()) - np.repeat(np.cumsum(per) - per, per)) / np.repeat(per - 1, per)
        bpts = seg[e_of, 0] + t[:, None] * (seg[e_of, 1] - seg[e_of, 0])
        bcell = cKDTree(sites).query(bpts)[1]
        cell_edge = np.unique(np.column_stack([bcell, e_of]), axis=0)
        bd_start, bd_edge = _csr(cell_edge[:, 0], cell_edge[:, 1], cells)
        bd_seg = np.ascontiguousarray(seg[bd_edge])
    else:
        bd_start = np.zeros(cells + 1, dtype=np.int64)
        bd_edge = np.zeros(0, dtype=np.int64)
        bd_seg = np.zeros((0, 2, 3))

    rel = samples - sites[label]
    extent = np.zeros(cells)
    np.maximum.at(extent, label, np.linalg.norm(rel, axis=1))
    half = 2.0 * extent + spacing
    verts2, labels, counts = _cell_polygons(sites, frames, half, nb_start, nb_idx, bd_start, bd_seg)
    if (counts < 3).any():
        raise InputError("engrave: a Voronoi cell polygon degenerated; use fewer cells or a finer mesh")

    # polygon edges: (c, MAX) with a validity mask
    slot = np.arange(_MAX_POLYGON)
    valid = slot[None, :] < counts[:, None]
    nxt = np.where(slot[None, :] + 1 < counts[:, None], slot[None, :] + 1, 0)
    p0 = verts2
    p1 = np.take_along_axis(verts2, nxt[..., None], axis=1)
    elen = np.where(valid, np.linalg.norm(p1 - p0, axis=2), 0.0)
    cross = p0[..., 0] * p1[..., 1] - p0[..., 1] * p1[..., 0]
    areas = 0.5 * np.where(valid, cross, 0.0).sum(axis=1)
    # distance from the site (origin) to each edge segment
    e = p1 - p0
    ee = np.maximum((e * e).sum(axis=2), np.finfo(float).tiny)
    tt = np.clip(-(p0 * e).sum(axis=2) / ee, 0.0, 1.0)
    dseg = np.linalg.norm(p0 + tt[..., None] * e, axis=2)
    boundary_distance = np.where(valid & (elen > 0), dseg, np.inf).min(axis=1)

    # Delaunay edges: bisectors that contribute to either polygon
    keep = valid & (labels >= 0) & (elen > _EDGE_MIN_FRACTION * spacing)
    ci, si = np.nonzero(keep)
    de = np.unique(np.sort(np.column_stack([ci, labels[ci, si]]), axis=1), axis=0)
    de = de[de[:, 0] != de[:, 1]]

    # boundary cells: a polygon edge along the surface boundary; strut end at the boundary point
    on_bd = (valid & (labels == -1) & (elen > _EDGE_MIN_FRACTION * spacing)).any(axis=1)
    boundary_cells = np.nonzero(on_bd)[0]
    boundary_points = np.zeros((len(boundary_cells), 3))
    if len(boundary_cells):
        rows = np.repeat(np.arange(cells), np.diff(bd_start))
        a, b = bd_seg[:, 0], bd_seg[:, 1]
        s = sites[rows]
        ab = b - a
        tt = np.clip(np.einsum("ek,ek->e", s - a, ab) / np.maximum(np.einsum("ek,ek->e", ab, ab),
                                                                     np.finfo(float).tiny), 0.0, 1.0)
        foot = a + tt[:, None] * ab
        d = np.linalg.norm(foot - s, axis=1)
        order = np.lexsort((d, rows))
        first = order[np.r_[True, rows[order][1:] != rows[order][:-1]]]
        best = np.full((cells, 3), np.nan)
        best[rows[first]] = foot[first]
        boundary_points = best[boundary_cells]

    world = sites[:, None, :] + verts2[..., 0:1] * frames[:, None, 0, :] + verts2[..., 1:2] * frames[:, None, 1, :]
    offsets = np.r_[0, np.cumsum(counts)].astype(np.int64)
    return VoronoiLayout(centers=sites, normals=normals, frames=frames, areas=areas,
                         polygon_vertices=world[valid], polygon_offsets=offsets,
                         boundary_distance=boundary_distance, edges=de.astype(np.int64),
                         boundary_cells=boundary_cells.astype(np.int64), boundary_points=boundary_points,
                         samples=samples, sample_cell=label.astype(np.int64), iterations=iterations)
