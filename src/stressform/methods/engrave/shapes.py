"""Procedural mid-surfaces of the engrave examples (paper 000 Fig. 2 and 10): a cantilever chair,
a dome, a patch of the I-WP minimal surface, a catenoid, and the flat cantilever plate of the
analysis-validity check (Fig. 8).

Each returns ``V (n, 3) float64`` (mm) and ``F (m, 3) int64``, consistently oriented, with edges of
about ``spacing`` mm. ``write_example_meshes(folder)`` regenerates the shipped OBJ files:

    .venv/bin/python -m stressform.methods.engrave.shapes
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from ...geometry.primitives import bowl_mesh, grid_triangles, rectangle_mesh

#: Profile of the cantilever chair (x forward, z up, mm), a Panton-like S: the back top, down the
#: backrest to the seat, round the front edge, down the cantilevered leg and back along the floor.
CHAIR_PROFILE = np.array([
    [-4.0, 78.0], [0.0, 60.0], [4.0, 46.0], [14.0, 40.0], [30.0, 39.0], [42.0, 37.0], [47.0, 30.0],
    [44.0, 18.0], [38.0, 8.0], [30.0, 2.5], [20.0, 0.0], [6.0, 0.0], [-4.0, 0.0]])

#: Width of the chair (y, mm).
CHAIR_WIDTH = 36.0


def _resample_curve(points: np.ndarray, spacing: float) -> np.ndarray:
    """Points ``(k, 2)`` about ``spacing`` apart along the C2 spline through ``points`` (chord
    parametrization, resampled by arc length)."""
    chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))]
    spline = CubicSpline(chord, points, bc_type="natural")
    fine = np.linspace(0.0, chord[-1], 40 * len(points) * 20)
    xy = spline(fine)
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))]
    n = max(int(np.ceil(arc[-1] / spacing)), 2)
    return spline(np.interp(np.linspace(0.0, arc[-1], n + 1), arc, fine))


def chair_mesh(spacing: float = 2.0, width: float = CHAIR_WIDTH) -> tuple[np.ndarray, np.ndarray]:
    """Panton-like cantilever chair (paper 000 Fig. 2): ``CHAIR_PROFILE`` swept across ``width``
    (y from -width/2 to width/2); its foot lies on z = 0."""
    prof = _resample_curve(CHAIR_PROFILE, spacing)
    ny = max(int(np.ceil(width / spacing)), 1)
    uv, F = grid_triangles(len(prof) - 1, ny)
    i = np.rint(uv[:, 0] * (len(prof) - 1)).astype(np.int64)
    V = np.column_stack([prof[i, 0], (uv[:, 1] - 0.5) * width, prof[i, 1]])
    V[:, 2] = np.maximum(V[:, 2], 0.0)       # the spline dips below the floor near the foot
    return V, F


def dome_mesh(radius: float = 40.0, spacing: float = 2.5) -> tuple[np.ndarray, np.ndarray]:
    """Hemispherical dome of ``radius`` (mm), apex at z = radius, rim on z = 0, normals outward."""
    V, F = bowl_mesh(radius, spacing)
    V = V * np.array([1.0, 1.0, -1.0])
    return V, F[:, ::-1].copy()         # the mirror reverses orientation; keep normals outward


def _iwp(x, y, z):
    """I-WP level-set function (period 2 pi)."""
    return (2.0 * (np.cos(x) * np.cos(y) + np.cos(y) * np.cos(z) + np.cos(z) * np.cos(x))
            - (np.cos(2 * x) + np.cos(2 * y) + np.cos(2 * z)))


def iwp_mesh(cell: float = 40.0, spacing: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """One unit cell of Schoen's I-WP minimal surface (its usual trigonometric approximation),
    period ``cell`` (mm), on [0, cell]^3, by marching cubes at about ``spacing``; the largest
    connected piece."""
    from skimage.measure import marching_cubes

    from ...geometry.repair import merge_duplicate_vertices, remove_degenerate_faces
    from ...geometry.topology import connected_components_faces

    n = max(int(np.ceil(cell / spacing)), 8)
    g = np.linspace(0.0, 2.0 * np.pi, n + 1)
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    verts, faces, _, _ = marching_cubes(_iwp(X, Y, Z), level=0.0, spacing=(cell / n,) * 3)
    V, F = np.asarray(verts, dtype=np.float64), np.asarray(faces, dtype=np.int64)
    V, F = merge_duplicate_vertices(V, F)[:2]
    F = remove_degenerate_faces(V, F)[0]
    comp = connected_components_faces(F)
    F = F[comp == np.argmax(np.bincount(comp))]
    used = np.unique(F)
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


def catenoid_mesh(neck: float = 15.0, half_height: float = 20.0, spacing: float = 2.0
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Catenoid r = neck cosh(z / neck), |z| <= half_height (mm), a closed band around the z axis
    (seam welded), normals outward."""
    r_max = neck * np.cosh(half_height / neck)
    nu = max(int(np.ceil(2.0 * np.pi * 0.5 * (neck + r_max) / spacing)), 12)
    # arc length along the meridian to space the rings evenly
    zs = np.linspace(-half_height, half_height, 2001)
    s = np.r_[0.0, np.cumsum(np.hypot(np.diff(zs), np.diff(neck * np.cosh(zs / neck))))]
    nv = max(int(np.ceil(s[-1] / spacing)), 2)
    z_rings = np.interp(np.linspace(0.0, s[-1], nv + 1), s, zs)
    uv, F = grid_triangles(nu, nv)
    i = np.rint(uv[:, 0] * nu).astype(np.int64) % nu        # u = 1 is u = 0: the seam
    j = np.rint(uv[:, 1] * nv).astype(np.int64)
    vid = i * (nv + 1) + j
    ang = 2.0 * np.pi * np.arange(nu) / nu
    z = z_rings
    r = neck * np.cosh(z / neck)
    V = np.column_stack([(r[None, :] * np.cos(ang)[:, None]).ravel(), (r[None, :] * np.sin(ang)[:, None]).ravel(),
                         np.broadcast_to(z, (nu, nv + 1)).ravel()])
    F = vid[F]
    # d/du x d/dz points outward for u counter-clockwise about +z
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    radial = V[F].mean(axis=1) * np.array([1.0, 1.0, 0.0])
    if np.einsum("ij,ij->i", n, radial).mean() < 0:
        F = F[:, ::-1].copy()
    return V, F


def plate_mesh(width: float = 40.0, depth: float = 16.0, spacing: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """The flat plate [0, width] x [0, depth] (mm, z = 0) of the validity example, triangles of
    about ``spacing`` (alternating diagonals)."""
    return rectangle_mesh(width, depth, round(width / spacing), round(depth / spacing))


def crescent_image(size: int = 160, radius: float = 0.42, offset: float = 0.32) -> np.ndarray:
    """A black crescent on white, ``(size, size) uint8`` (0 black, 255 white): the disk of
    ``radius`` (fraction of the image) at the centre minus the same disk moved right by ``offset``;
    the pattern image of the engrave-crescent example (traced by ``geometry.drawing``)."""
    c = (np.arange(size) + 0.5) / size - 0.5
    x, y = np.meshgrid(c, c)
    dark = (x * x + y * y <= radius ** 2) & ((x - offset) ** 2 + y * y > radius ** 2)
    return np.where(dark, 0, 255).astype(np.uint8)


def write_png(path: Path, image: np.ndarray) -> None:
    """A greyscale ``(h, w) uint8`` image as PNG (Pillow, which matplotlib brings)."""
    from PIL import Image

    Image.fromarray(image, mode="L").save(path)


def _write_obj(path: Path, V: np.ndarray, F: np.ndarray, header: str) -> None:
    lines = [f"# {header}"]
    lines += [f"v {x:.8g} {y:.8g} {z:.8g}" for x, y, z in V]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    path.write_text("\n".join(lines) + "\n")


def write_example_meshes(folder: str | Path) -> list[Path]:
    """Write the example mid-surfaces as OBJ files (and the crescent pattern image as PNG) into
    ``folder``; returns their paths."""
    folder = Path(folder)
    shapes = {
        "engrave-chair.obj": (chair_mesh(), "Panton-like cantilever chair mid-surface, 36 mm wide (stressform)"),
        "engrave-dome.obj": (dome_mesh(), "Hemispherical dome mid-surface, radius 40 mm (stressform)"),
        "engrave-iwp.obj": (iwp_mesh(), "I-WP minimal surface, one 40 mm cell (stressform)"),
        "engrave-catenoid.obj": (catenoid_mesh(), "Catenoid mid-surface, neck 15 mm, height 40 mm (stressform)"),
        "engrave-plate.obj": (plate_mesh(), "Flat 40 x 16 mm plate, the analysis-validity cantilever (stressform)"),
    }
    out = []
    for name, ((V, F), header) in shapes.items():
        _write_obj(folder / name, V, F, f"{header}, {len(F)} triangles")
        out.append(folder / name)
    write_png(folder / "engrave-crescent.png", crescent_image())
    out.append(folder / "engrave-crescent.png")
    return out


if __name__ == "__main__":   # pragma: no cover
    for p in write_example_meshes(Path(__file__).resolve().parents[2] / "examples"):
        print(p)
