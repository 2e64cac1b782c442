"""Pictures of a part for reports: a z-buffered orthographic software rasterizer in numpy.

The renderer needs no display, GPU or OpenGL: triangles are rasterized in batches by enumerating
the pixel centres of their screen bounding boxes, depth is interpolated barycentrically per pixel
and the nearest fragment wins (a true z-buffer: the image does not depend on the order of the
faces). Shading is a headlight (the light comes from the camera) with Lambert's cosine taken as
``|n . view|``, so the two sides of a shell mid-surface look alike. Colour comes from a scalar
field per vertex (interpolated per pixel) or per face.

Conventions: world coordinates are whatever the caller uses (SI in stressform); the camera looks
at the centre of the part from the direction given by ``view = (azimuth, elevation)`` in degrees,
azimuth measured from +x towards +y and elevation from the xy plane towards +z, so the world z axis
points up in every picture except the views straight from above or below. Screen pixel (0, 0) is
the top left corner; pixel ``(i, j)`` (row, column) has its centre at ``(j + 0.5, i + 0.5)``.
"""

from __future__ import annotations

import io
import struct
import zlib
from dataclasses import dataclass

import numpy as np

# -- camera and fitting ------------------------------------------------------------------------
DEFAULT_SIZE = (800, 600)
# Fraction of the image width / height kept free on each side of the fitted part and markers.
FIT_MARGIN = 0.05
# An elevation this close to +-90 deg is treated as looking straight along z (the azimuth then
# only turns the picture in its plane).
POLE_EPS_DEG = 1e-9

# -- rasterization -----------------------------------------------------------------------------
# Pixel fragments resolved per batch: bounds the temporary arrays (about 64 bytes per fragment,
# so about 130 MB at most) while keeping numpy's per-call overhead negligible.
FRAGMENT_BATCH = 1 << 21
# Triangles whose screen area (in pixel^2) is below this are seen edge-on and cover no pixel centre
# reliably; they are skipped (their neighbours cover the silhouette).
MIN_SCREEN_AREA_PX2 = 1e-9
# A pixel centre counts as inside a triangle when no barycentric coordinate is below -INSIDE_EPS:
# shared edges are then covered by both neighbours (no cracks); the depth test picks one.
INSIDE_EPS = 1e-9

# -- shading -----------------------------------------------------------------------------------
AMBIENT = 0.38
DIFFUSE = 0.62
# Gouraud shading averages the normals of the faces around a vertex only among faces whose normals
# are within this angle of the face being shaded, so a cube keeps sharp edges and a smooth roof
# looks smooth.
CREASE_ANGLE_DEG = 40.0
# Edge darkening (``edges=True``): pixels closer than this to a triangle edge, in pixels.
EDGE_WIDTH_PX = 0.75
EDGE_DARKEN = 0.35
LUT_SIZE = 256
NO_VALUE_COLOUR = (185, 185, 185)  # NaN values, or ``values=None``

# -- markers -----------------------------------------------------------------------------------
# A marker lies on the surface it marks; it passes the depth test when it is at most this fraction
# of the part's bounding-box diagonal behind the visible surface at its pixel.
MARKER_DEPTH_TOL = 0.01
# Load arrows are this fraction of the part's bounding-box diagonal long (world units), so their
# foreshortening shows their direction in 3D.
ARROW_LENGTH_FRACTION = 0.09
# An arrow whose screen length is below this fraction of its true length points mostly along the
# view: it is drawn as a circled dot (towards the viewer) or circled cross (away from the viewer).
ARROW_AXIAL_FRACTION = 0.3
# Crowded load arrows are thinned to one per screen cell of this fraction of an arrow's length,
# and of at least this many pixels (at 600 pixels picture height).
LOAD_SPACING_FRACTION = 1.0
LOAD_SPACING_MIN_PX = 44.0
# Above this many candidate glyphs after the grid pass, the greedy conflict pass is skipped.
THIN_GREEDY_MAX = 2000
THIN_CONFLICT = 0.7
SUPPORT_COLOUR = (25, 25, 25)
LOAD_COLOUR = (215, 35, 45)
OUTLINE_COLOUR = (255, 255, 255)
#: A failed verdict check's place ("hotspot" markers): a ring drawn over the part, seen or hidden.
HOTSPOT_COLOUR = (192, 57, 43)


@dataclass(frozen=True)
class Camera:
    """An orthographic camera fitted to a scene.

    right, up, toward : (3,) float64 orthonormal world vectors; ``toward`` points from the scene to
    the camera (``right x up = toward``). centre : (3,) world point shown at the image centre.
    scale : pixels per world unit. width, height : image size in pixels.
    """

    right: np.ndarray
    up: np.ndarray
    toward: np.ndarray
    centre: np.ndarray
    scale: float
    width: int
    height: int

    def project(self, P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Screen coordinates of world points ``P (k,3)``.

        Returns
        -------
        x, y : (k,) float64
            Pixel coordinates (x to the right, y down, pixel centres at half-integers).
        depth : (k,) float64
            Distance along the view in world units, smaller is nearer the camera.
        """
        Q = np.asarray(P, dtype=np.float64) - self.centre
        x = Q @ self.right * self.scale + 0.5 * self.width
        y = 0.5 * self.height - Q @ self.up * self.scale
        return x, y, -(Q @ self.toward)


def view_axes(view: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera axes ``right, up, toward`` (each (3,) float64) of ``view = (azimuth, elevation)`` in degrees.

    ``toward`` points from the scene to the camera: ``(cos el cos az, cos el sin az, sin el)``.
    ``right = (-sin az, cos az, 0)`` stays horizontal, so world z is up on screen except straight
    from above or below, where ``up`` is the horizontal direction away from the camera's azimuth.
    """
    az, el = np.radians(float(view[0])), np.radians(float(view[1]))
    toward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.array([-np.sin(az), np.cos(az), 0.0])
    up = np.cross(toward, right)
    return right, up / np.linalg.norm(up), toward


def fit_camera(points: np.ndarray, view: tuple[float, float], size: tuple[int, int],
               margin: float = FIT_MARGIN) -> Camera:
    """Orthographic camera showing all ``points (k,3)`` from ``view``, centred, with ``margin``."""
    w, h = int(size[0]), int(size[1])
    right, up, toward = view_axes(view)
    P = np.asarray(points, dtype=np.float64)
    xs, ys = P @ right, P @ up
    lo, hi = np.array([xs.min(), ys.min()]), np.array([xs.max(), ys.max()])
    extent = hi - lo
    usable = np.array([w, h], dtype=float) * (1.0 - 2.0 * margin)
    diag = float(np.linalg.norm(P.max(axis=0) - P.min(axis=0)))
    with np.errstate(divide="ignore"):
        ratios = np.where(extent > 1e-12 * max(diag, 1e-300), usable / np.maximum(extent, 1e-300), np.inf)
    scale = float(ratios.min())
    if not np.isfinite(scale):  # a single point (or all points on the view axis)
        scale = float(min(usable) / max(diag, 1.0))
    mid2 = 0.5 * (lo + hi)
    depth_mid = 0.5 * ((P @ toward).min() + (P @ toward).max())
    centre = mid2[0] * right + mid2[1] * up + depth_mid * toward
    return Camera(right, up, toward, centre, scale, w, h)


# ----------------------------------------------------------------------------------------------
# Colour maps
# ----------------------------------------------------------------------------------------------

def colormap_lut(cmap="viridis", n: int = LUT_SIZE) -> np.ndarray:
    """``(n, 3) uint8`` colours of a matplotlib colour map (a name or a Colormap) from low to high."""
    import matplotlib

    cm = matplotlib.colormaps[cmap] if isinstance(cmap, str) else cmap
    rgba = cm(np.linspace(0.0, 1.0, n))
    return np.round(rgba[:, :3] * 255.0).astype(np.uint8)


def value_range(values: np.ndarray, vmin: float | None = None, vmax: float | None = None) -> tuple[float, float]:
    """The colour range: ``vmin``/``vmax`` where given, else the finite extremes of ``values``."""
    v = np.asarray(values, dtype=np.float64)
    finite = v[np.isfinite(v)]
    lo = float(finite.min()) if vmin is None and finite.size else (0.0 if vmin is None else float(vmin))
    hi = float(finite.max()) if vmax is None and finite.size else (1.0 if vmax is None else float(vmax))
    return lo, hi


def map_colours(values: np.ndarray, cmap="viridis", vmin: float = 0.0, vmax: float = 1.0) -> np.ndarray:
    """``(k, 3) uint8`` colours of ``values (k,)`` on ``cmap`` over ``[vmin, vmax]`` (clipped).

    A degenerate range (``vmax <= vmin``) maps every value to the middle of the map; NaN values get
    ``NO_VALUE_COLOUR``.
    """
    lut = colormap_lut(cmap)
    v = np.asarray(values, dtype=np.float64)
    if vmax > vmin:
        t = (v - vmin) / (vmax - vmin)
    else:
        t = np.full(v.shape, 0.5)
    bad = ~np.isfinite(t)
    idx = np.rint(np.clip(np.where(bad, 0.0, t), 0.0, 1.0) * (len(lut) - 1)).astype(np.intp)
    out = lut[idx]
    out[bad] = NO_VALUE_COLOUR
    return out


# ----------------------------------------------------------------------------------------------
# Normals
# ----------------------------------------------------------------------------------------------

def corner_normals(V: np.ndarray, F: np.ndarray, crease_angle_deg: float = CREASE_ANGLE_DEG) -> np.ndarray:
    """Crease-aware shading normals per face corner, ``(m, 3, 3) float64`` (face, corner, xyz).

    The normal at corner ``(f, c)`` is the area-weighted mean of the normals of the faces around
    vertex ``F[f, c]`` that lie within ``crease_angle_deg`` of face ``f`` (face ``f`` included), so
    smooth regions shade smoothly and sharp edges stay sharp. Degenerate faces get their face
    normal (zero).

    Notes
    -----
    Where every face around a vertex is within half the crease angle of the vertex's mean normal,
    all pairs of them are within the crease angle and the result is that mean normal; only the
    remaining vertices are resolved pair by pair over their face fans.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    if m == 0:
        return np.zeros((0, 3, 3))
    raw = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])  # length 2 * area
    unit = raw / np.maximum(np.linalg.norm(raw, axis=1), 1e-300)[:, None]
    corner_vertex = F.ravel()
    corner_face = np.repeat(np.arange(m), 3)
    n = int(corner_vertex.max()) + 1
    vn = np.stack([np.bincount(corner_vertex, weights=np.repeat(raw[:, c], 3), minlength=n)
                   for c in range(3)], axis=1)
    vn_len = np.linalg.norm(vn, axis=1)
    vn /= np.maximum(vn_len, 1e-300)[:, None]
    cos_dev = np.einsum("ij,ij->i", unit[corner_face], vn[corner_vertex])
    min_cos = np.ones(n)
    np.minimum.at(min_cos, corner_vertex, cos_dev)
    smooth = (min_cos >= np.cos(np.radians(0.5 * crease_angle_deg))) & (vn_len > 0)
    normals = vn[corner_vertex]
    rough = np.flatnonzero(~smooth[corner_vertex])
    if rough.size:
        cv, cf = corner_vertex[rough], corner_face[rough]
        order = np.argsort(cv, kind="stable")
        sv, sf = cv[order], cf[order]
        counts = np.bincount(sv, minlength=n)
        k = counts[sv]                                  # size of each corner's face fan
        first = (np.cumsum(counts) - counts)[sv]        # where that fan starts in sorted order
        owner = np.repeat(np.arange(sv.size), k)        # all (corner, fan member) pairs
        offset = np.arange(owner.size) - np.repeat(np.cumsum(k) - k, k)
        fi, fj = sf[owner], sf[first[owner] + offset]
        keep = np.einsum("ij,ij->i", unit[fi], unit[fj]) >= np.cos(np.radians(crease_angle_deg))
        acc = np.stack([np.bincount(owner, weights=raw[fj, c] * keep, minlength=sv.size)
                        for c in range(3)], axis=1)
        length = np.linalg.norm(acc, axis=1)
        acc = np.where(length[:, None] > 0, acc / np.maximum(length, 1e-300)[:, None], unit[sf])
        normals[rough[order]] = acc
    return normals.reshape(m, 3, 3)


# ----------------------------------------------------------------------------------------------
# Rasterization
# ----------------------------------------------------------------------------------------------

def _plane_coefficients(sx: np.ndarray, sy: np.ndarray, sz: np.ndarray, F: np.ndarray):
    """Affine screen functions of each triangle: ``l0, l1, l2, depth = a x + b y + c``.

    Returns ``coef (m, 4, 3)`` (quantity, [a, b, c]) and ``area2 (m,)`` (twice the signed screen
    area, pixel^2). Triangles seen edge-on (``|area2| <= MIN_SCREEN_AREA_PX2``) get zero
    coefficients for the barycentric rows.
    """
    x, y, z = sx[F], sy[F], sz[F]
    x0, x1, x2 = x[:, 0], x[:, 1], x[:, 2]
    y0, y1, y2 = y[:, 0], y[:, 1], y[:, 2]
    area2 = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    inv = np.where(np.abs(area2) > MIN_SCREEN_AREA_PX2, 1.0 / np.where(area2 == 0, 1.0, area2), 0.0)
    # l0 = cross(p2 - p1, p - p1) / area2, l1 = cross(p0 - p2, p - p2) / area2, l2 = 1 - l0 - l1
    a0, b0 = -(y2 - y1) * inv, (x2 - x1) * inv
    c0 = -(a0 * x1 + b0 * y1)
    a1, b1 = -(y0 - y2) * inv, (x0 - x2) * inv
    c1 = -(a1 * x2 + b1 * y2)
    a2, b2, c2 = -a0 - a1, -b0 - b1, 1.0 - c0 - c1
    z0, z1, z2 = z[:, 0], z[:, 1], z[:, 2]
    az = a0 * z0 + a1 * z1 + a2 * z2
    bz = b0 * z0 + b1 * z1 + b2 * z2
    cz = c0 * z0 + c1 * z1 + c2 * z2
    coef = np.stack([np.stack(r, 1) for r in ((a0, b0, c0), (a1, b1, c1), (a2, b2, c2), (az, bz, cz))], 1)
    return coef, area2


def _row_spans(coef: np.ndarray, tri: np.ndarray, i0: np.ndarray, i1: np.ndarray, j0: np.ndarray,
               j1: np.ndarray):
    """Covered pixel runs of triangles ``tri`` per pixel row.

    On row ``i`` (pixel centres at ``y = i + 0.5``) each barycentric ``l_k = a_k x + (b_k y + c_k)``
    is affine in ``x``, so the covered centres form one run ``[jlo, jhi]`` found from the three
    half-planes ``l_k >= -INSIDE_EPS``. Returns per run: triangle, row, jlo, jhi (possibly empty).
    """
    rows_per = i1[tri] - i0[tri] + 1
    run_tri = np.repeat(tri, rows_per)
    first = np.cumsum(rows_per) - rows_per
    row = np.repeat(i0[tri], rows_per) + (np.arange(run_tri.size) - np.repeat(first, rows_per))
    yc = row + 0.5
    c = coef[run_tri]
    xlo = np.full(run_tri.size, -np.inf)
    xhi = np.full(run_tri.size, np.inf)
    for k in range(3):
        a = c[:, k, 0]
        r = c[:, k, 1] * yc + c[:, k, 2] + INSIDE_EPS
        with np.errstate(divide="ignore", invalid="ignore"):
            cut = -r / a
        xlo = np.where(a > 0, np.maximum(xlo, cut), xlo)
        xhi = np.where(a < 0, np.minimum(xhi, cut), xhi)
        xhi = np.where((a == 0) & (r < 0), -np.inf, xhi)   # the row misses this half-plane
    jlo = np.maximum(np.ceil(np.maximum(xlo, -1.0) - 0.5), j0[run_tri]).astype(np.int64)
    jhi = np.minimum(np.floor(np.minimum(xhi, 1e9) - 0.5), j1[run_tri]).astype(np.int64)
    return run_tri, row, jlo, jhi


_NO_FACE = np.iinfo(np.int64).max


def _keep_nearest(zbuf, cbuf, fbuf, pix, depth, cdep, face) -> None:
    """Merge fragments into the buffers, keeping per pixel the lexicographic minimum of
    (depth, centroid depth, face index): independent of the order of the fragments."""
    old = zbuf[pix]
    np.minimum.at(zbuf, pix, depth)
    now = zbuf[pix]
    moved = pix[now < old]
    cbuf[moved] = np.inf                      # a nearer surface replaces the old winner
    fbuf[moved] = _NO_FACE
    tied = depth == now
    p, cd, fc = pix[tied], cdep[tied], face[tied]
    old_c = cbuf[p]
    np.minimum.at(cbuf, p, cd)
    now_c = cbuf[p]
    fbuf[p[now_c < old_c]] = _NO_FACE
    best = cd == now_c
    np.minimum.at(fbuf, p[best], fc[best])


def rasterize(sx: np.ndarray, sy: np.ndarray, sz: np.ndarray, F: np.ndarray, width: int, height: int,
              batch: int = FRAGMENT_BATCH) -> tuple[np.ndarray, np.ndarray]:
    """Z-buffer of triangles given in screen space.

    Parameters
    ----------
    sx, sy : (n,) float64
        Vertex pixel coordinates (pixel centres at half-integers, y down).
    sz : (n,) float64
        Vertex depth, smaller is nearer.
    F : (m, 3) int64
        Triangles.
    width, height : int
        Image size in pixels.
    batch : int
        Pixel fragments resolved at once (bounds memory).

    Returns
    -------
    face : (height, width) int64
        Index of the nearest triangle covering each pixel centre, -1 where none does.
    depth : (height, width) float64
        Its depth there, interpolated barycentrically (``inf`` where none).

    Notes
    -----
    Each triangle is scanned row by row over its screen bounding box (one run of covered pixel
    centres per row, ``_row_spans``), its depth interpolated along the run, and every pixel keeps
    its nearest fragment. Ties between fragments of equal depth (shared edges) go to the triangle
    whose centroid is nearer, then to the lower index, so the image does not depend on the order
    of ``F`` except for exactly coincident triangles.
    """
    F = np.asarray(F, dtype=np.int64)
    w, h = int(width), int(height)
    zbuf = np.full(w * h, np.inf)
    cbuf = np.full(w * h, np.inf)  # centroid depth of the winner: the tie-break
    fbuf = np.full(w * h, _NO_FACE, dtype=np.int64)
    if len(F) == 0:
        return np.full((h, w), -1, dtype=np.int64), zbuf.reshape(h, w)
    coef, area2 = _plane_coefficients(sx, sy, sz, F)
    x, y = sx[F], sy[F]
    # pixel centre j + 0.5 lies in [min, max]  <=>  j in [ceil(min - 0.5), floor(max - 0.5)]
    with np.errstate(invalid="ignore"):
        j0 = np.ceil(np.clip(x.min(axis=1), -1.0, w + 1.0) - 0.5).astype(np.int64).clip(0, None)
        j1 = np.floor(np.clip(x.max(axis=1), -1.0, w + 1.0) - 0.5).astype(np.int64).clip(None, w - 1)
        i0 = np.ceil(np.clip(y.min(axis=1), -1.0, h + 1.0) - 0.5).astype(np.int64).clip(0, None)
        i1 = np.floor(np.clip(y.max(axis=1), -1.0, h + 1.0) - 0.5).astype(np.int64).clip(None, h - 1)
    live = ((j1 >= j0) & (i1 >= i0) & (np.abs(area2) > MIN_SCREEN_AREA_PX2)
            & np.all(np.isfinite(coef), axis=(1, 2)))
    tri = np.flatnonzero(live)
    if tri.size == 0:
        return np.full((h, w), -1, dtype=np.int64), zbuf.reshape(h, w)
    run_tri, row, jlo, jhi = _row_spans(coef, tri, i0, i1, j0, j1)
    keep = jhi >= jlo
    run_tri, row, jlo, jhi = run_tri[keep], row[keep], jlo[keep], jhi[keep]
    counts = jhi - jlo + 1
    c = coef[run_tri, 3]
    z_start = c[:, 0] * (jlo + 0.5) + c[:, 1] * (row + 0.5) + c[:, 2]
    dz = c[:, 0]
    pix_start = row * w + jlo
    centroid_depth = sz[F].mean(axis=1)
    ends = np.cumsum(counts)
    cuts = np.searchsorted(ends, np.arange(batch, int(ends[-1]), batch), side="left")
    bounds = np.unique(np.concatenate([[0], np.minimum(cuts + 1, run_tri.size), [run_tri.size]]))
    for s, e in zip(bounds[:-1], bounds[1:]):
        cnt = counts[s:e]
        start = np.cumsum(cnt) - cnt
        local = np.arange(int(cnt.sum()), dtype=np.int64) - np.repeat(start, cnt)
        pix = np.repeat(pix_start[s:e], cnt) + local
        depth = np.repeat(z_start[s:e], cnt) + np.repeat(dz[s:e], cnt) * local
        face = np.repeat(run_tri[s:e], cnt)
        cdep = centroid_depth[face]
        _keep_nearest(zbuf, cbuf, fbuf, pix, depth, cdep, face)
    fbuf[fbuf == _NO_FACE] = -1
    return fbuf.reshape(h, w), zbuf.reshape(h, w)


# ----------------------------------------------------------------------------------------------
# Markers
# ----------------------------------------------------------------------------------------------

def _disc_offsets(radius: float) -> np.ndarray:
    r = int(np.ceil(radius))
    g = np.arange(-r, r + 1)
    dx, dy = np.meshgrid(g, g)
    keep = dx ** 2 + dy ** 2 <= radius ** 2 + 1e-9
    return np.stack([dx[keep], dy[keep]], axis=1)


def _stamp(image: np.ndarray, zbuf: np.ndarray, x: np.ndarray, y: np.ndarray, depth: np.ndarray,
           offsets: np.ndarray, colour, tol: float) -> None:
    """Paint ``offsets (k,2)`` pixel patterns at samples ``(x, y, depth)`` where they pass the depth test.

    A pixel passes when ``depth <= zbuf + tol`` (markers sit on the surface; ``tol`` keeps them
    from fighting it). Markers never write depth.
    """
    if len(x) == 0:
        return
    h, w = zbuf.shape
    cx = np.floor(x).astype(np.int64)[:, None] + offsets[None, :, 0]
    cy = np.floor(y).astype(np.int64)[:, None] + offsets[None, :, 1]
    d = np.broadcast_to(np.asarray(depth, dtype=float)[:, None], cx.shape)
    cx, cy, d = cx.ravel(), cy.ravel(), d.ravel()
    ok = (cx >= 0) & (cx < w) & (cy >= 0) & (cy < h)
    cx, cy, d = cx[ok], cy[ok], d[ok]
    vis = d <= zbuf[cy, cx] + tol
    image[cy[vis], cx[vis]] = colour


def _point_visible(zbuf: np.ndarray, x: np.ndarray, y: np.ndarray, depth: np.ndarray, tol: float,
                   outside: bool = False) -> np.ndarray:
    """Whether screen points pass the depth test at their pixel (nearest surface in the 3x3
    neighbourhood, for points on silhouettes); points off the image get ``outside``."""
    h, w = zbuf.shape
    ix, iy = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
    zmin = np.full(len(x), np.inf)
    for oy in (-1, 0, 1):
        for ox in (-1, 0, 1):
            jx, jy = np.clip(ix + ox, 0, w - 1), np.clip(iy + oy, 0, h - 1)
            zmin = np.minimum(zmin, zbuf[jy, jx])
    return np.where(inside, depth <= zmin + tol, outside)


def _thin(x: np.ndarray, y: np.ndarray, spacing: float, along: float | None = None,
          direction: np.ndarray | None = None) -> np.ndarray:
    """Indices of screen points to keep so that kept points are about ``spacing`` pixels apart.

    With a screen ``direction`` (2,) and ``along``, the distance along that direction must be at
    least ``along`` instead (so parallel arrows neither touch end to end nor side by side).
    First one point per grid cell (the one nearest the cell's centre, so the kept points fall on
    a regular pattern), then a greedy pass over those few drops any closer than ``THIN_CONFLICT``
    times the pitch to an earlier kept one (neighbours across a cell boundary). Deterministic for
    given points.
    """
    if len(x) == 0:
        return np.zeros(0, dtype=np.int64)
    along = spacing if along is None else along
    if direction is not None and np.hypot(*direction) > 0:
        ux, uy = np.asarray(direction, dtype=float) / np.hypot(*direction)
    else:
        ux, uy = 1.0, 0.0
    a, c = x * ux + y * uy, y * ux - x * uy          # along and across the direction, pixels
    ga, gc = a / along, c / spacing
    ca, cc = np.floor(ga).astype(np.int64), np.floor(gc).astype(np.int64)
    key = (cc - cc.min()) * (int(ca.max() - ca.min()) + 1) + (ca - ca.min())
    dist = (ga - ca - 0.5) ** 2 + (gc - cc - 0.5) ** 2
    order = np.lexsort((np.arange(len(x)), dist, key))
    first = np.ones(len(order), dtype=bool)
    first[1:] = key[order[1:]] != key[order[:-1]]
    cand = order[first]
    cand = cand[np.argsort(dist[cand], kind="stable")]   # most central first
    if len(cand) > THIN_GREEDY_MAX:
        return np.sort(cand)
    conflict = ((np.abs(a[cand, None] - a[None, cand]) < THIN_CONFLICT * along)
                & (np.abs(c[cand, None] - c[None, cand]) < THIN_CONFLICT * spacing))
    keep = np.ones(len(cand), dtype=bool)
    for i in range(len(cand)):           # a few hundred glyphs at most, not a mesh-sized loop
        if keep[i]:
            later = conflict[i].copy()
            later[: i + 1] = False
            keep &= ~later
    return np.sort(cand[keep])


def _segment_samples(x0, y0, z0, x1, y1, z1, step: float = 0.5):
    """Samples every ``step`` pixels along screen segments (arrays of equal length)."""
    if len(x0) == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    length = np.hypot(x1 - x0, y1 - y0)
    n = np.maximum(np.ceil(length / step).astype(np.int64), 1) + 1
    seg = np.repeat(np.arange(len(x0)), n)
    t = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n - 1, n)
    return (x0[seg] + t * (x1 - x0)[seg], y0[seg] + t * (y1 - y0)[seg], z0[seg] + t * (z1 - z0)[seg])


def _triangle_samples(ax, ay, bx, by, cx, cy, z, step: float = 0.5):
    """Samples filling screen triangles ``(a, b, c)`` at about ``step`` pixel spacing (depth ``z``)."""
    if len(ax) == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    size = np.maximum(np.maximum(np.hypot(bx - ax, by - ay), np.hypot(cx - ax, cy - ay)), 1.0)
    n = int(np.ceil(size.max() / step)) + 1
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    keep = u + v <= 1.0 + 1e-12
    u, v = u[keep], v[keep]
    xs = ax[:, None] + u * (bx - ax)[:, None] + v * (cx - ax)[:, None]
    ys = ay[:, None] + u * (by - ay)[:, None] + v * (cy - ay)[:, None]
    zs = np.broadcast_to(z[:, None], xs.shape)
    return xs.ravel(), ys.ravel(), zs.ravel()


def _marker_directions(marker: dict, k: int) -> np.ndarray:
    d = np.asarray(marker.get("direction", (0.0, 0.0, -1.0)), dtype=np.float64)
    d = np.broadcast_to(d.reshape(-1, 3) if d.ndim > 1 else d, (k, 3))
    n = np.linalg.norm(d, axis=1)
    return np.where(n[:, None] > 0, d / np.maximum(n, 1e-300)[:, None], 0.0)


def _draw_supports(image, zbuf, cam: Camera, P: np.ndarray, colour, tol: float, unit_px: float) -> int:
    """Dark triangles with their apex on the visible points ``P (k,3)``, thinned; returns how many."""
    r = 5.0 * unit_px
    x, y, d = cam.project(P)
    sel = np.flatnonzero(_point_visible(zbuf, x, y, d, tol))
    sel = sel[_thin(x[sel], y[sel], 1.5 * r)]
    x, y, d = x[sel], y[sel], d[sel]
    # a filled triangle under the point, as in a structural sketch; the point itself passed the
    # depth test, so the glyph is drawn whole
    xs, ys, zs = _triangle_samples(x, y, x - r, y + 2.0 * r, x + r, y + 2.0 * r, d)
    for col, extra in ((OUTLINE_COLOUR, max(1.0, unit_px)), (colour, 0.0)):
        _stamp(image, zbuf, xs, ys, zs, _disc_offsets(0.75 + extra), col, np.inf)
    return len(sel)


def _draw_hotspots(image, cam: Camera, P: np.ndarray, colour, unit_px: float) -> int:
    """A thick ring (white-edged) around each point ``P (k,3)``, drawn over the part whether the
    point is seen or hidden (the place of a failed check); returns how many."""
    x, y, _ = cam.project(P)
    h, w = image.shape[:2]
    radius = 14.0 * unit_px
    ang = np.linspace(0.0, 2.0 * np.pi, int(8 * radius) + 8)
    rx = (x[:, None] + radius * np.cos(ang)).ravel()
    ry = (y[:, None] + radius * np.sin(ang)).ravel()
    inf = np.full(w * h, np.inf).reshape(h, w)           # no depth test: always drawn
    for col, width in ((OUTLINE_COLOUR, 2.6 * unit_px + 1.0), (colour, 1.8 * unit_px)):
        _stamp(image, inf, rx, ry, np.zeros(len(rx)), _disc_offsets(width), col, np.inf)
    return len(P)


def _draw_loads(image, zbuf, cam: Camera, P: np.ndarray, D: np.ndarray, colour, tol: float, unit_px: float,
                arrow_length: float, anchor: str = "auto", spacing_px: float | None = None) -> int:
    """Arrows of world length ``arrow_length`` along unit directions ``D (k,3)`` at points ``P (k,3)``.

    Arrows are thinned on screen, then drawn with a depth test (shaft, head); an arrow seen nearly
    end-on becomes a circled dot (pointing at the viewer) or circled cross (away). ``anchor``:
    "head" ends the arrow at its point (a push), "tail" starts it there (a pull), "auto" pushes
    unless the pushing arrow's tail would be hidden inside the part. Returns how many were drawn.
    """
    if anchor not in ("auto", "head", "tail"):
        raise ValueError(f"load marker anchor must be 'auto', 'head' or 'tail', got {anchor!r}")
    shaft_r = 1.3 * unit_px
    ring_r = 6.0 * unit_px
    outline = max(1.0, unit_px)
    full_px = arrow_length * cam.scale                 # screen length of an arrow across the view
    x, y, d = cam.project(P)
    sel = np.flatnonzero(_point_visible(zbuf, x, y, d, tol) & (np.linalg.norm(D, axis=1) > 0))
    spacing = float(spacing_px if spacing_px is not None
                    else max(LOAD_SPACING_FRACTION * full_px, LOAD_SPACING_MIN_PX * unit_px))
    # along the arrows' mean screen direction, kept arrows are a little more than an arrow apart
    sdx, sdy = D[sel] @ cam.right, -(D[sel] @ cam.up)
    screen_len = float(np.median(np.hypot(sdx, sdy))) * full_px if sel.size else 0.0
    if screen_len < ARROW_AXIAL_FRACTION * full_px:
        spacing *= 1.3                                  # end-on symbols are kept sparser
    sel = sel[_thin(x[sel], y[sel], spacing, max(1.3 * screen_len, spacing), np.array([sdx.sum(), sdy.sum()]))]
    P, D = P[sel], D[sel]
    start = P - arrow_length * D
    if anchor == "tail":
        pull = np.ones(len(P), dtype=bool)
    elif anchor == "head":
        pull = np.zeros(len(P), dtype=bool)
    else:
        pull = ~_point_visible(zbuf, *cam.project(start), tol, outside=True)
    start = np.where(pull[:, None], P, start)
    end = np.where(pull[:, None], P + arrow_length * D, P)
    hx, hy, hz = cam.project(end)
    tx, ty, tz = cam.project(start)
    length = np.hypot(hx - tx, hy - ty)
    axial = length < ARROW_AXIAL_FRACTION * full_px
    ln, ax_i = np.flatnonzero(~axial), np.flatnonzero(axial)
    # arrows in profile: shaft up to the head's base, then a filled head
    ux, uy = (hx - tx)[ln] / np.maximum(length[ln], 1e-12), (hy - ty)[ln] / np.maximum(length[ln], 1e-12)
    head = np.minimum(np.maximum(8.0 * unit_px, 0.3 * length[ln]), 0.6 * length[ln])
    bx, by = hx[ln] - ux * head, hy[ln] - uy * head
    bz = hz[ln] + (tz - hz)[ln] * head / np.maximum(length[ln], 1e-12)
    hw = 0.45 * head
    shaft = _segment_samples(tx[ln], ty[ln], tz[ln], bx, by, bz)
    tip = _triangle_samples(hx[ln], hy[ln], bx - uy * hw, by + ux * hw, bx + uy * hw, by - ux * hw, hz[ln])
    # the head and the end-on symbols are flat screen-space glyphs: a surface within their own
    # extent must not hide them
    head_tol = tol + (float(hw.max(initial=0.0)) + outline + 1.0) / cam.scale
    ring_tol = tol + (ring_r + shaft_r + outline) / cam.scale
    toward = (D[ax_i] @ cam.toward) > 0
    arm = 0.68 * ring_r
    ang = np.linspace(0, 2 * np.pi, int(8 * ring_r) + 8)
    ring = ((hx[ax_i, None] + ring_r * np.cos(ang)).ravel(), (hy[ax_i, None] + ring_r * np.sin(ang)).ravel(),
            np.repeat(hz[ax_i], len(ang)))
    q = ax_i[~toward]
    cross = [_segment_samples(hx[q] - arm * sx, hy[q] - arm * sy, hz[q], hx[q] + arm * sx, hy[q] + arm * sy, hz[q])
             for sx, sy in ((1, 1), (1, -1))]
    q = ax_i[toward]
    dot = (hx[q], hy[q], hz[q])
    for col, extra in ((OUTLINE_COLOUR, outline), (colour, 0.0)):
        _stamp(image, zbuf, *shaft, _disc_offsets(shaft_r + extra), col, tol)
        _stamp(image, zbuf, *tip, _disc_offsets(0.75 + extra), col, head_tol)
    line = _disc_offsets(0.8 * shaft_r)
    _stamp(image, zbuf, hx[ax_i], hy[ax_i], hz[ax_i], _disc_offsets(ring_r + 0.8 * shaft_r + outline),
           OUTLINE_COLOUR, ring_tol)                    # a white disc under each end-on symbol
    for samples in (ring, *cross):
        _stamp(image, zbuf, *samples, line, colour, ring_tol)
    _stamp(image, zbuf, *dot, _disc_offsets(0.3 * ring_r), colour, ring_tol)
    return len(sel)


def _draw_markers(image, zbuf, cam: Camera, markers, arrow_length: float, tol: float) -> dict:
    """Draw ``render_mesh``'s markers in place; returns the number drawn per kind."""
    h, w = zbuf.shape
    unit_px = max(min(w, h) / 600.0, 0.5)           # marker sizes scale with the picture
    drawn = {"support": 0, "load": 0, "hotspot": 0}
    for mk in markers:
        kind = mk.get("kind", "support")
        P = np.asarray(mk.get("points", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
        if kind not in drawn:
            raise ValueError(f"marker kind must be 'support', 'load' or 'hotspot', got {kind!r}")
        if len(P) == 0:
            continue
        if kind == "hotspot":
            drawn["hotspot"] += _draw_hotspots(image, cam, P, tuple(mk.get("color", HOTSPOT_COLOUR)), unit_px)
        elif kind == "support":
            drawn["support"] += _draw_supports(image, zbuf, cam, P, tuple(mk.get("color", SUPPORT_COLOUR)), tol,
                                               unit_px)
        else:
            drawn["load"] += _draw_loads(image, zbuf, cam, P, _marker_directions(mk, len(P)),
                                         tuple(mk.get("color", LOAD_COLOUR)), tol, unit_px, arrow_length,
                                         mk.get("anchor", "auto"), mk.get("spacing_px"))
    return drawn


# ----------------------------------------------------------------------------------------------
# The picture
# ----------------------------------------------------------------------------------------------

def render_mesh(V: np.ndarray, F: np.ndarray, values: np.ndarray | None = None, *,
                view: tuple[float, float] = (-60.0, 30.0), size: tuple[int, int] = DEFAULT_SIZE,
                cmap="viridis", vmin: float | None = None, vmax: float | None = None,
                markers: list[dict] | None = None, background=(255, 255, 255), lighting: bool = True,
                shading: str = "smooth", edges: bool = False,
                per_face: bool | None = None) -> tuple[np.ndarray, dict]:
    """Render a triangle mesh coloured by a scalar field.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions (any length unit; markers use the same).
    F : (m, 3) int64
        Triangles; vertices not referenced by ``F`` are ignored (also for fitting the camera).
    values : (n,) or (m,) float64, optional
        Scalar per vertex (interpolated per pixel) or per face. ``None`` paints the part grey.
        When ``n == m`` the values are taken per vertex unless ``per_face=True``.
    view : (azimuth, elevation), degrees
        Camera direction, see ``view_axes``. ``(-60, 30)`` is a three-quarter view, ``(-90, 90)``
        looks down the z axis with x to the right and y up.
    size : (width, height), pixels
    cmap : str or matplotlib Colormap
    vmin, vmax : float, optional
        Colour range; defaults to the finite extremes of ``values``.
    markers : list of dict, optional
        Drawn on top with a depth test against the part (hidden markers are not drawn; crowded
        ones are thinned on screen). Each dict has ``points (k,3)`` and ``kind``: ``"support"``
        (dark triangles at the points) or ``"load"`` (arrows along ``direction``, a (3,) vector or
        one per point (k,3); ``ARROW_LENGTH_FRACTION`` of the part's diagonal long). Optional:
        ``color`` (RGB 0-255); for loads ``anchor`` ("auto", "head": the arrow ends at its point,
        "tail": it starts there; "auto" ends there unless that arrow would start inside the part)
        and ``spacing_px`` (the screen pitch of the thinned arrows). The camera is fitted to the
        part and the arrows.
    background : RGB 0-255
    lighting : bool
        Headlight shading ``AMBIENT + DIFFUSE |n . view|``; False paints flat colours.
    shading : "smooth" or "flat"
        Gouraud-like per-pixel interpolation of crease-aware corner normals, or face normals.
    edges : bool
        Darken the triangle edges (thin lines, for showing the mesh).
    per_face : bool, optional
        Force the interpretation of ``values``.

    Returns
    -------
    image : (height, width, 3) uint8
    meta : dict
        ``vmin``, ``vmax`` (the colour range used), ``cmap``, ``view``, ``size``, ``scale`` (pixels
        per world unit), ``coverage`` (fraction of pixels showing the part), ``face_index``
        ((height, width) int64, -1 for background), ``markers_drawn`` (counts per kind) and
        ``camera`` (the Camera).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    w, h = int(size[0]), int(size[1])
    if shading not in ("smooth", "flat"):
        raise ValueError(f"shading must be 'smooth' or 'flat', got {shading!r}")
    used = np.unique(F)
    if used.size == 0:
        raise ValueError("render_mesh: no triangles to draw")
    Pu = V[used]
    diag = float(np.linalg.norm(Pu.max(axis=0) - Pu.min(axis=0))) or 1.0
    arrow_length = ARROW_LENGTH_FRACTION * diag
    markers = list(markers or [])
    extent = [Pu]
    for mk in markers:
        P = np.asarray(mk.get("points", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
        extent.append(P)
        if mk.get("kind") == "load" and len(P):
            # pushing arrows (the default) end at their points; pulling ones start there
            sign = 1.0 if mk.get("anchor", "auto") == "tail" else -1.0
            extent.append(P + sign * arrow_length * _marker_directions(mk, len(P)))
    cam = fit_camera(np.concatenate(extent), view, (w, h))
    sx, sy, sz = cam.project(V)
    face_img, zbuf = rasterize(sx, sy, sz, F, w, h)

    # per-pixel attributes of the covered pixels
    image = np.empty((h, w, 3), dtype=np.uint8)
    image[:] = np.asarray(background, dtype=np.uint8)
    flat = face_img.ravel()
    pix = np.flatnonzero(flat >= 0)
    f = flat[pix]
    xc, yc = pix % w + 0.5, pix // w + 0.5
    coef, _ = _plane_coefficients(sx, sy, sz, F)
    cf = coef[f]
    l0 = cf[:, 0, 0] * xc + cf[:, 0, 1] * yc + cf[:, 0, 2]
    l1 = cf[:, 1, 0] * xc + cf[:, 1, 1] * yc + cf[:, 1, 2]
    lam = np.clip(np.stack([l0, l1, 1.0 - l0 - l1], axis=1), 0.0, 1.0)
    lam /= lam.sum(axis=1, keepdims=True)

    if values is None:
        lo, hi = 0.0, 1.0
        colour = np.broadcast_to(np.asarray(NO_VALUE_COLOUR, dtype=np.float64), (len(pix), 3))
    else:
        vals = np.asarray(values, dtype=np.float64).ravel()
        if per_face is None:
            if len(vals) == len(V):
                per_face = False
            elif len(vals) == len(F):
                per_face = True
            else:
                raise ValueError(f"values has {len(vals)} entries; expected one per vertex ({len(V)}) "
                                 f"or per face ({len(F)})")
        elif len(vals) != (len(F) if per_face else len(V)):
            raise ValueError("values length does not match per_face")
        lo, hi = value_range(vals[F].ravel() if not per_face else vals, vmin, vmax)
        if per_face:
            v_pix = vals[f]
        else:
            v_pix = np.einsum("ij,ij->i", lam, vals[F[f]])
        colour = map_colours(v_pix, cmap, lo, hi).astype(np.float64)

    if lighting:
        if shading == "smooth":
            cn = corner_normals(V, F)
            n_pix = np.einsum("ij,ijk->ik", lam, cn[f])
        else:
            raw = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
            n_pix = raw[f]
        n_len = np.linalg.norm(n_pix, axis=1)
        cosine = np.abs(n_pix @ cam.toward) / np.maximum(n_len, 1e-300)
        shade = AMBIENT + DIFFUSE * np.clip(cosine, 0.0, 1.0)
        colour = colour * shade[:, None]
    if edges:
        grad = np.hypot(cf[:, :2, 0], cf[:, :2, 1])                  # |grad l0|, |grad l1| in 1/px
        g2 = np.hypot(cf[:, 2, 0], cf[:, 2, 1])
        dist = np.minimum(np.minimum(l0 / np.maximum(grad[:, 0], 1e-300), l1 / np.maximum(grad[:, 1], 1e-300)),
                          (1.0 - l0 - l1) / np.maximum(g2, 1e-300))
        colour = np.where((dist < EDGE_WIDTH_PX)[:, None], colour * EDGE_DARKEN, colour)
    image.reshape(-1, 3)[pix] = np.clip(np.rint(colour), 0, 255).astype(np.uint8)

    drawn = _draw_markers(image, zbuf, cam, markers, arrow_length, MARKER_DEPTH_TOL * diag) if markers else {
        "support": 0, "load": 0, "hotspot": 0}
    meta = {"vmin": lo, "vmax": hi, "cmap": cmap if isinstance(cmap, str) else getattr(cmap, "name", str(cmap)),
            "view": (float(view[0]), float(view[1])), "size": (w, h), "scale": cam.scale,
            "coverage": float(pix.size) / (w * h), "face_index": face_img, "markers_drawn": drawn,
            "camera": cam}
    return image, meta


# ----------------------------------------------------------------------------------------------
# Legend and PNG
# ----------------------------------------------------------------------------------------------

def colorbar(vmin: float, vmax: float, cmap="viridis", label: str = "", size: tuple[int, int] = (420, 78),
             ticks: int = 5) -> np.ndarray:
    """A horizontal colour legend with tick labels, ``(height, width, 3) uint8``.

    Drawn with matplotlib's Agg canvas (no display, no pyplot state). The ticks include both ends
    of the range, so the legend states the value range; a degenerate range (``vmax <= vmin``, a
    uniform field) shows the single value.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    w, h = int(size[0]), int(size[1])
    dpi = 100.0
    fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi, facecolor="white")
    canvas = FigureCanvasAgg(fig)
    lo, hi = float(vmin), float(vmax)
    uniform = not hi > lo
    if uniform:
        pad = abs(lo) * 0.05 or 1.0
        norm = Normalize(lo - pad, lo + pad)
        tick_values = [lo]
    else:
        norm = Normalize(lo, hi)
        tick_values = list(np.linspace(lo, hi, max(int(ticks), 2)))
    top = 0.62 if label else 0.9
    ax = fig.add_axes((0.05, top - 0.26, 0.90, 0.26))
    cb = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), cax=ax, orientation="horizontal")
    cb.set_ticks(tick_values)
    cb.set_ticklabels([_tick_text(v) for v in tick_values])
    cb.ax.tick_params(labelsize=9, length=3)
    cb.outline.set_linewidth(0.6)
    if label:
        fig.text(0.5, 0.97, label, ha="center", va="top", fontsize=10)
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba())
    return np.ascontiguousarray(rgba[:, :, :3])


def _tick_text(v: float) -> str:
    if v == 0:
        return "0"
    a = abs(v)
    if 1e-3 <= a < 1e5:
        return f"{v:.4g}"
    return f"{v:.3g}"


def png_bytes(image: np.ndarray) -> bytes:
    """PNG encoding of ``image`` ((h, w) grey, (h, w, 3) RGB or (h, w, 4) RGBA, uint8).

    Written directly (zlib, PNG "Sub" row filter) so it needs no imaging library.
    """
    img = np.ascontiguousarray(image)
    if img.dtype != np.uint8:
        raise ValueError(f"png_bytes: expected uint8 pixels, got {img.dtype}")
    if img.ndim == 2:
        img = img[:, :, None]
    h, w, c = img.shape
    colour_type = {1: 0, 3: 2, 4: 6}.get(c)
    if colour_type is None:
        raise ValueError(f"png_bytes: expected 1, 3 or 4 channels, got {c}")
    rows = img.reshape(h, w * c)
    filtered = rows.copy()
    filtered[:, c:] = rows[:, c:] - rows[:, :-c]          # Sub filter, modulo 256
    raw = np.empty((h, w * c + 1), dtype=np.uint8)
    raw[:, 0] = 1
    raw[:, 1:] = filtered

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    out = io.BytesIO()
    out.write(b"\x89PNG\r\n\x1a\n")
    out.write(chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, colour_type, 0, 0, 0)))
    out.write(chunk(b"IDAT", zlib.compress(raw.tobytes(), 6)))
    out.write(chunk(b"IEND", b""))
    return out.getvalue()
