"""Structured meshes of simple shapes, for examples, tests and benchmarks.

All return plain arrays: vertices ``V (n, 3) float64`` and elements ``(m, k) int64``.
"""

from __future__ import annotations

import numpy as np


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
