"""Structured meshes of simple shapes, for examples, tests and benchmarks.

All return plain arrays: vertices ``V (n, 3) float64`` and elements ``(m, k) int64``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay


def grid_triangles(nx: int, ny: int, pattern: str = "alternate") -> tuple[np.ndarray, np.ndarray]:
    """Triangulated unit square [0,1]^2 with nx x ny quads, each split in two.

    Returns ``uv (n, 2)`` and ``F (2*nx*ny, 3)``, counter-clockwise in (u, v). ``pattern`` is
    ``"right"`` (every quad split along the same diagonal) or ``"alternate"`` (diagonals alternate,
    a symmetric union-jack-like mesh that avoids directional bias).
    """
    u, v = np.meshgrid(np.linspace(0, 1, nx + 1), np.linspace(0, 1, ny + 1), indexing="ij")
    uv = np.column_stack([u.ravel(), v.ravel()])
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    i, j = i.ravel(), j.ravel()
    a = i * (ny + 1) + j          # (i, j)
    b = (i + 1) * (ny + 1) + j    # (i+1, j)
    c = (i + 1) * (ny + 1) + j + 1
    d = i * (ny + 1) + j + 1
    if pattern == "right":
        flip = np.zeros(i.size, dtype=bool)
    elif pattern == "alternate":
        flip = (i + j) % 2 == 1
    else:
        raise ValueError(f"unknown pattern {pattern!r}")
    t1 = np.where(flip[:, None], np.column_stack([a, b, d]), np.column_stack([a, b, c]))
    t2 = np.where(flip[:, None], np.column_stack([b, c, d]), np.column_stack([a, c, d]))
    F = np.empty((2 * i.size, 3), dtype=np.int64)
    F[0::2], F[1::2] = t1, t2
    return uv, F


def rectangle_mesh(width: float, height: float, nx: int, ny: int,
                   pattern: str = "alternate") -> tuple[np.ndarray, np.ndarray]:
    """Flat rectangle [0,width] x [0,height] in the z = 0 plane; normals along +z."""
    uv, F = grid_triangles(nx, ny, pattern)
    V = np.column_stack([uv[:, 0] * width, uv[:, 1] * height, np.zeros(len(uv))])
    return V, F


def cylinder_patch_mesh(radius: float, length: float, half_angle_deg: float, nx: int, ny: int,
                        pattern: str = "alternate") -> tuple[np.ndarray, np.ndarray]:
    """Open cylindrical panel, axis along y, crown on the z axis.

    Covers angles [0, half_angle] from the crown (x >= 0 side) and y in [0, length]; nx divisions
    around, ny along. Vertex (x, y, z) = (R sin a, y, R cos a). This is the quarter model of the
    Scordelis-Lo roof with ``radius=25, length=25, half_angle_deg=40``.
    """
    uv, F = grid_triangles(nx, ny, pattern)
    ang = np.deg2rad(half_angle_deg) * uv[:, 0]
    V = np.column_stack([radius * np.sin(ang), length * uv[:, 1], radius * np.cos(ang)])
    # d/du x d/dv = (L sin a, 0, L cos a) points away from the axis: normals are outward.
    return V, F


def pipe_mesh(radius: float, length: float, n_around: int, n_along: int) -> tuple[np.ndarray, np.ndarray]:
    """Open circular tube (no end caps), axis along y from 0 to ``length``; normals outward.

    ``cylinder_patch_mesh`` over the full turn with its seam welded: n_around x n_along quads,
    two triangles each.
    """
    return _weld([cylinder_patch_mesh(radius, length, 360.0, n_around, n_along)])


def elbow_mesh(radius: float, bend_radius: float, straight: float, n_around: int,
               n_along: int) -> tuple[np.ndarray, np.ndarray]:
    """Open 90-degree pipe elbow (no end caps), normals outward.

    The centre line runs straight along +y from the origin for ``straight``, bends by 90 degrees
    with ``bend_radius`` about (bend_radius, straight, 0) in the x-y plane, and runs straight along
    +x to (bend_radius + straight, straight + bend_radius, 0). ``n_along + 1`` rings equally
    spaced in arc length along it, of ``n_around`` points each (angle from the side facing the
    centre of the bend towards +z); every quad between two rings split into two triangles.
    """
    arc = 0.5 * np.pi * bend_radius
    s = np.linspace(0.0, 2.0 * straight + arc, n_along + 1)
    t = np.clip((s - straight) / bend_radius, 0.0, 0.5 * np.pi)          # bend angle reached
    past = np.maximum(s - straight - arc, 0.0)                          # along the second run
    before = np.minimum(s, straight)
    centres = np.column_stack([bend_radius * (1.0 - np.cos(t)) + past,
                               before + bend_radius * np.sin(t), np.zeros_like(s)])
    inward = np.column_stack([np.cos(t), -np.sin(t), np.zeros_like(s)])   # towards the bend's centre
    phi = 2.0 * np.pi * np.arange(n_around) / n_around
    up = np.array([0.0, 0.0, 1.0])
    V = (centres[:, None, :] + radius * (np.cos(phi)[None, :, None] * inward[:, None, :]
                                         + np.sin(phi)[None, :, None] * up)).reshape(-1, 3)
    ring = np.arange(n_along)[:, None] * n_around
    j = np.arange(n_around)[None, :]
    j1 = (j + 1) % n_around
    a = np.stack([ring + n_around + j1, ring + j1, ring + j], axis=-1).reshape(-1, 3)
    b = np.stack([ring + n_around + j, ring + n_around + j1, ring + j], axis=-1).reshape(-1, 3)
    return V, np.concatenate([a, b]).astype(np.int64)


def bowl_mesh(radius: float, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Hemispherical bowl (z <= 0) with near-uniform edges: rings of points a ``spacing`` apart,
    Delaunay-triangulated in the azimuthal equidistant projection and lifted back."""
    n_rings = int(round(0.5 * np.pi * radius / spacing))
    pts = [np.zeros(2)]
    for i in range(1, n_rings + 1):
        theta = 0.5 * np.pi * i / n_rings          # angle from the bottom
        k = max(6, int(round(2 * np.pi * radius * np.sin(theta) / spacing)))
        phi = 2 * np.pi * (np.arange(k) + 0.5 * (i % 2)) / k
        pts.append(np.column_stack([theta * np.cos(phi), theta * np.sin(phi)]))
    uv = np.vstack(pts)
    F = Delaunay(uv).simplices.astype(np.int64)
    theta = np.linalg.norm(uv, axis=1)
    phi = np.arctan2(uv[:, 1], uv[:, 0])
    V = radius * np.column_stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), -np.cos(theta)])
    # orient the normals away from the centre (outward, like the bowl's outside)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    flip = np.einsum("ij,ij->i", n, V[F].mean(axis=1)) < 0
    F[flip] = F[flip][:, ::-1]
    return V, F


def box_tet_mesh(size: tuple[float, float, float], divisions: tuple[int, int, int],
                 origin: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Box split into nx*ny*nz cubes of six positively oriented tetrahedra each (conforming).

    Returns ``points (n, 3)`` and ``tets (6*nx*ny*nz, 4)``. Each cube is split along its main
    diagonal (Kuhn subdivision), which gives a conforming mesh with no extra vertices.
    """
    nx, ny, nz = divisions
    axes = [np.linspace(0.0, s, n + 1) + o for s, n, o in zip(size, divisions, origin)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    points = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])

    def vid(i, j, k):
        return (i * (ny + 1) + j) * (nz + 1) + k

    i, j, k = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"))
    corner = np.stack([vid(i + (c >> 0 & 1), j + (c >> 1 & 1), k + (c >> 2 & 1)) for c in range(8)], axis=1)
    # Kuhn subdivision: paths from corner 0 to corner 7 through the 6 permutations of the axes.
    paths = [(1, 2, 4), (1, 4, 2), (2, 1, 4), (2, 4, 1), (4, 1, 2), (4, 2, 1)]
    tets = []
    for p in paths:
        c1 = p[0]
        c2 = c1 + p[1]
        tets.append(np.column_stack([corner[:, 0], corner[:, c1], corner[:, c2], corner[:, 7]]))
    tets = np.concatenate(tets, axis=0)
    # orient positively
    x = points[tets]
    vol = np.einsum("ij,ij->i", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), x[:, 3] - x[:, 0])
    neg = vol < 0
    tets[neg] = tets[neg][:, [0, 2, 1, 3]]
    return points, tets.astype(np.int64)


def _ellipse_arc_angles(a: float, c: float, t0: float, t1: float, n: int) -> np.ndarray:
    """``n + 1`` parameter angles in [t0, t1] equally spaced in arc length on the ellipse
    ``(a cos t, c sin t)``."""
    t = np.linspace(t0, t1, 64 * n + 1)
    speed = np.hypot(a * np.sin(t), c * np.cos(t))
    s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))])
    return np.interp(np.linspace(0.0, s[-1], n + 1), s, t)


def bracelet_mesh(n_around: int = 159, n_across: int = 20, size: tuple[float, float, float] = (123.0, 43.0, 116.0),
                  gap: float = 28.0, pattern: str = "alternate") -> tuple[np.ndarray, np.ndarray]:
    """Open C-shaped band: an elliptical cylinder strip with a gap, the bracelet of paper 003
    (Table 2: 123 x 43 x 116 mm; Table 3: 6,360 triangles, the default ``159 x 20 x 2``).

    Axes: the cylinder axis is y (the band's width, ``size[1]``, centred on y = 0); the plan of the
    ellipse is x-z, centred so that the bounding box is exactly ``size`` = (x, y, z) extents. The
    gap, a straight chord of length ``gap`` between the two free ends, is at +x: the ends are the
    straight edges at ``z = +gap/2`` and ``z = -gap/2`` (x = their largest value), and the back of
    the band (opposite the gap) is at x = min. With semi-axes ``A`` (x) and ``C = size[2] / 2``
    (z), the ends sit at angle ``phi = asin(gap / (2 C))`` from +x and ``A (1 + cos phi) =
    size[0]``, so the band spans x in ``[-A, A cos phi]``; it is shifted so that x spans
    ``[-size[0]/2, size[0]/2]``.

    ``n_around`` divisions along the band (equal arc length), ``n_across`` across its width;
    ``2 * n_around * n_across`` triangles. Normals point outward (away from the axis).
    """
    lx, width, lz = size
    C = 0.5 * lz
    if not 0.0 < gap < lz:
        raise ValueError(f"gap must be in (0, {lz}), got {gap}")
    phi = np.arcsin(0.5 * gap / C)
    A = lx / (1.0 + np.cos(phi))
    shift = 0.5 * lx - A * np.cos(phi)               # centre the bounding box on x = 0
    theta = _ellipse_arc_angles(A, C, phi, 2.0 * np.pi - phi, n_around)
    uv, F = grid_triangles(n_around, n_across, pattern)
    ia = np.rint(uv[:, 0] * n_around).astype(np.int64)
    t = theta[ia]
    V = np.column_stack([A * np.cos(t) + shift, width * (uv[:, 1] - 0.5), C * np.sin(t)])
    # d/dtheta x d/dy = (-C cos t, 0, -A sin t) points to the axis: reverse the faces.
    return V, F[:, [0, 2, 1]].copy()


def _sheet(xs: np.ndarray, ys: np.ndarray, point, pattern: str) -> tuple[np.ndarray, np.ndarray]:
    """Structured sheet over the tick arrays ``xs`` (u) and ``ys`` (v), mapped by ``point(u, v)``;
    faces counter-clockwise in (u, v)."""
    _, F = grid_triangles(len(xs) - 1, len(ys) - 1, pattern)
    U, W = np.meshgrid(xs, ys, indexing="ij")
    return point(U.ravel(), W.ravel()), F


def _weld(pieces) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate (V, F) pieces and merge coincident vertices (coordinates equal to 1e-9)."""
    Vs, Fs, off = [], [], 0
    for V, F in pieces:
        Vs.append(V)
        Fs.append(F + off)
        off += len(V)
    V = np.concatenate(Vs)
    F = np.concatenate(Fs)
    scale = max(1.0, float(np.abs(V).max()))
    key = np.rint(V / (1e-9 * scale)).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return V[first], inverse.ravel()[F].astype(np.int64)


def _side_panel(L: float, H: float, w: float, d: float, r: float, h: float, k: int, m: int,
                pattern: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One side panel of :func:`table_mesh` in its own plane: (s, z) points ``(n, 2)``, triangles
    counter-clockwise in (s, z), and the top edge's s ticks.

    The panel is ``[0, L] x [0, H]`` less a cut-out ``[w, L - w] x [0, H - d]`` whose two upper
    corners are rounded with radius ``r``: a leg of width ``w`` at each end and an apron of depth
    ``d`` under the top. Each half is meshed as a bent band of ``k`` element rows between its outer
    boundary (the corner edge s = 0 and the top edge z = H) and its inner one (the leg's free edge,
    the quarter-circle fillet, the apron's lower edge); the band's rulings are straight, and the one
    through the outer corner (0, H) ends at the fillet's midpoint.
    """
    zt = H - d                                         # top of the cut-out
    n1 = max(1, int(round((zt - r) / h)))              # leg below the fillet
    n3 = max(1, int(round((0.5 * L - w - r) / h)))     # apron beyond the fillet
    z1 = np.linspace(0.0, zt - r, n1 + 1)
    outer = [np.column_stack([np.zeros(n1 + 1), z1])]
    inner = [np.column_stack([np.full(n1 + 1, w), z1])]
    # Corner: the outer boundary's two straight pieces (up the corner edge, along the top) against
    # the two halves of the fillet arc, m divisions each.
    t = np.linspace(0.0, 1.0, m + 1)[1:]
    outer.append(np.column_stack([np.zeros(m), zt - r + t * (d + r)]))
    outer.append(np.column_stack([t * (w + r), np.full(m, H)]))
    ang = np.pi - 0.5 * np.pi * np.linspace(0.0, 1.0, 2 * m + 1)[1:]   # 180 -> 90 degrees about O
    inner.append(np.column_stack([w + r + r * np.cos(ang), zt - r + r * np.sin(ang)]))
    s3 = np.linspace(w + r, 0.5 * L, n3 + 1)[1:]
    outer.append(np.column_stack([s3, np.full(n3, H)]))
    inner.append(np.column_stack([s3, np.full(n3, zt)]))
    outer, inner = np.concatenate(outer), np.concatenate(inner)
    n_along = len(outer) - 1
    sigma = np.linspace(0.0, 1.0, k + 1)
    uv, F = grid_triangles(n_along, k, pattern)
    ia = np.rint(uv[:, 0] * n_along).astype(np.int64)
    ja = np.rint(uv[:, 1] * k).astype(np.int64)
    P = (1.0 - sigma[ja, None]) * outer[ia] + sigma[ja, None] * inner[ia]
    # Along the band (u) then towards the cut-out (v) is clockwise in (s, z): reverse.
    F = F[:, [0, 2, 1]]
    # Mirror for the other half (s -> L - s, reversed again to stay counter-clockwise).
    P2 = np.column_stack([L - P[:, 0], P[:, 1]])
    Vh, Fh = _weld([(np.column_stack([P, np.zeros(len(P))]), F),
                    (np.column_stack([P2, np.zeros(len(P2))]), F[:, [0, 2, 1]])])
    top = np.concatenate([outer[n1 + m:, 0], L - outer[n1 + m:, 0][::-1][1:]])
    return Vh[:, :2], Fh, top


def table_mesh(n: int = 48, size: tuple[float, float, float] = (136.0, 88.0, 42.0), leg_width: float = 14.0,
               apron: float | None = None, fillet: float = 12.0,
               pattern: str = "alternate") -> tuple[np.ndarray, np.ndarray]:
    """Mid-surface of a table, the example of paper 003 (Fig. 4, Table 2: 136 x 88 x 42 mm; Table 3:
    12,768 triangles), as one connected manifold open surface.

    The top is the rectangle ``[0, Lx] x [0, Ly]`` at ``z = H`` (``size = (Lx, Ly, H)``), normals
    up (+z). Four vertical side panels hang from its edges down to ``z = 0`` and meet at the four
    vertical corner edges, normals outward (an upturned box). Each panel has a cut-out between
    its ends, leaving a leg ``leg_width`` wide at each corner (an L-shaped corner leg, with the
    neighbouring panel's) and an apron ``apron`` deep (default ``leg_width``) under the top; the
    cut-out's upper corners are rounded with radius ``fillet``. The leg bottoms (the free edges at
    z = 0, 8 segments of ``leg_width``) are where the table stands.

    The free boundary is smooth everywhere (the fillets are tangent to the legs and the aprons):
    sharp re-entrant corners (a cut-out without fillets, or legs hanging from a free-edged top)
    make the von Mises stress there grow without bound under mesh refinement.

    ``n`` is the number of element divisions across the top's short side (``Ly``); the element size
    ``h = Ly / n`` is used everywhere (rounded per segment; the band of each leg, fillet and apron
    has ``round(1.5 * leg_width / h)`` rows), so the triangle count grows like ``n**2``, about
    ``5.8 n**2``: ``n = 48`` (the default) gives 13,288 triangles, near the paper's 12,768;
    ``n = 24`` gives 3,392 (the shipped example).
    """
    Lx, Ly, H = size
    w, r = float(leg_width), float(fillet)
    d = w if apron is None else float(apron)
    if not (w > 0 and d > 0 and r > 0 and w + r < 0.5 * min(Lx, Ly) and d + r < H):
        raise ValueError("need leg_width, apron, fillet > 0, leg_width + fillet < half the short "
                         f"side ({0.5 * min(Lx, Ly)}) and apron + fillet < the height ({H})")
    h = Ly / n
    k = max(2, int(round(1.5 * w / h)))                # rows across each leg / apron band
    m = max(1, int(round(0.5 * ((d + r) + 0.25 * np.pi * r) / h)))   # per half of the fillet
    panel_x = _side_panel(Lx, H, w, d, r, h, k, m, pattern)
    panel_y = _side_panel(Ly, H, w, d, r, h, k, m, pattern)
    xs, ys = panel_x[2], panel_y[2]
    pieces = [_sheet(xs, ys, lambda u, v: np.column_stack([u, v, np.full_like(u, H)]), pattern)]
    # Panels: (s, z) -> 3D with the panel's s axis e from its corner c; faces counter-clockwise in
    # (s, z) have normal e x z-hat, flipped where that points into the table.
    for (S, F, _), c, e in ((panel_x, (0.0, 0.0), (1.0, 0.0)), (panel_x, (0.0, Ly), (1.0, 0.0)),
                            (panel_y, (0.0, 0.0), (0.0, 1.0)), (panel_y, (Lx, 0.0), (0.0, 1.0))):
        V = np.column_stack([c[0] + e[0] * S[:, 0], c[1] + e[1] * S[:, 0], S[:, 1]])
        normal = np.array([e[1], -e[0]])
        outward = np.array(c) - np.array([0.5 * Lx, 0.5 * Ly])
        pieces.append((V, F if np.dot(normal, outward) > 0 else F[:, [0, 2, 1]]))
    return _weld(pieces)
