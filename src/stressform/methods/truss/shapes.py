"""Closed surface meshes of the truss examples (paper 004 Figs. 10, 13, 15): boxes, bars, a deck.

Each function returns ``V (n, 3) float64`` and ``F (m, 3) int64``: a closed, outward-oriented
2-manifold (mesh units). The shipped OBJ files of ``src/stressform/examples/truss-*.toml`` are
written by :func:`write_examples`; the surfaces are coarse on purpose, since the analysis
tetrahedralizes them at its own edge length.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...errors import InputError
from ...geometry.booleans import from_manifold, to_manifold
from ...geometry.mesh_io import write_mesh
from ...geometry.repair import merge_duplicate_vertices

#: Bar of the paper's Figs. 10 and 13 (mm): length x height x depth.
BAR_SIZE = (120.0, 20.0, 20.0)

#: Deck of the bridge example (mm): span x width x depth, and the arched opening under it.
DECK_SIZE = (200.0, 40.0, 50.0)
DECK_ARCH_RADIUS = 70.0
DECK_ARCH_RISE = 35.0


def box_surface(size: tuple[float, float, float], divisions: tuple[int, int, int],
                origin: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Closed triangulated surface of the box ``origin + [0, size]``, each face a grid of
    ``divisions`` cells along its two axes (two triangles per cell), outward normals.

    Parameters
    ----------
    size : (3,) float
        Edge lengths (> 0).
    divisions : (3,) int
        Cells along x, y, z (>= 1).
    origin : (3,) float
        Lowest corner.
    """
    size = np.asarray(size, dtype=np.float64)
    div = np.asarray(divisions, dtype=np.int64)
    if size.shape != (3,) or np.any(~np.isfinite(size)) or np.any(size <= 0):
        raise InputError(f"box size must be three positive lengths, got {tuple(size)}")
    if div.shape != (3,) or np.any(div < 1):
        raise InputError(f"box divisions must be three integers >= 1, got {tuple(div)}")
    pieces_V, pieces_F, offset = [], [], 0
    for axis in range(3):
        u, v = (axis + 1) % 3, (axis + 2) % 3              # (u, v, axis) is right-handed
        nu, nv = div[u], div[v]
        su, sv = np.meshgrid(np.linspace(0.0, 1.0, nu + 1), np.linspace(0.0, 1.0, nv + 1), indexing="ij")
        ids = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
        a, b = ids[:-1, :-1].ravel(), ids[1:, :-1].ravel()
        c, d = ids[1:, 1:].ravel(), ids[:-1, 1:].ravel()
        tri = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
        for side in (0.0, 1.0):
            P = np.zeros((su.size, 3))
            P[:, u], P[:, v], P[:, axis] = su.ravel(), sv.ravel(), side
            # counter-clockwise in (u, v) faces +axis: keep on the far side, flip on the near one
            pieces_F.append((tri if side == 1.0 else tri[:, ::-1]) + offset)
            pieces_V.append(P)
            offset += len(P)
    V = np.concatenate(pieces_V) * size + np.asarray(origin, dtype=np.float64)
    F = np.concatenate(pieces_F)
    V, F, _ = merge_duplicate_vertices(V, F)
    return V, F


def bar_surface(size: tuple[float, float, float] = BAR_SIZE, cell: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """The bar of paper 004 Figs. 10 and 13: a box ``size`` (x along the bar) at the origin, its
    faces gridded at about ``cell`` (mesh units)."""
    div = tuple(max(1, round(s / cell)) for s in size)
    return box_surface(size, div)


def deck_surface(size: tuple[float, float, float] = DECK_SIZE, arch_radius: float = DECK_ARCH_RADIUS,
                 arch_rise: float = DECK_ARCH_RISE, cell: float = 10.0, segments: int = 48
                 ) -> tuple[np.ndarray, np.ndarray]:
    """A bridge deck (paper 004 Figs. 1, 15, 16): the box ``size`` (span along x, width y, depth
    z) with a circular arch opening of ``arch_radius`` cut from below, centred on the span, rising
    ``arch_rise`` into the deck (a solid spandrel above an arch)."""
    L, W, H = size
    if not 0 < arch_rise < H:
        raise InputError(f"deck arch rise must lie in (0, {H}), got {arch_rise}")
    if not arch_radius >= arch_rise:
        raise InputError(f"deck arch radius ({arch_radius}) must be at least its rise ({arch_rise})")
    import manifold3d as m3d

    V, F = box_surface(size, tuple(max(1, round(s / cell)) for s in size))
    deck = to_manifold(V, F, "deck box")
    # cylinder along y, axis at (L/2, ., arch_rise - arch_radius)
    cut = m3d.Manifold.cylinder(W + 2.0, arch_radius, arch_radius, segments)
    cut = cut.rotate([-90.0, 0.0, 0.0]).translate([L / 2.0, -1.0, arch_rise - arch_radius])
    return from_manifold(deck - cut)


def write_examples(folder: str | Path) -> dict[str, Path]:
    """Write the example surfaces ``truss-bar.obj`` and ``truss-deck.obj`` into ``folder``."""
    folder = Path(folder)
    out = {"truss-bar.obj": folder / "truss-bar.obj", "truss-deck.obj": folder / "truss-deck.obj"}
    write_mesh(out["truss-bar.obj"], *bar_surface())
    write_mesh(out["truss-deck.obj"], *deck_surface())
    return out


if __name__ == "__main__":   # regenerate the shipped meshes: python -m stressform.methods.truss.shapes
    for path in write_examples(Path(__file__).resolve().parents[2] / "examples").values():
        print(f"wrote {path}")
