"""ParaView output: the analysed model as a VTU file with its point and cell fields."""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np

from ..files import atomic_path

_CELL_TYPES = {3: "triangle", 4: "tetra", 10: "tetra10"}


def write_vtu(path: Path, points: np.ndarray, elements: np.ndarray, point_data: dict, cell_data: dict) -> None:
    """Write ``points (n,3)``, ``elements (m,k)`` (k = 3, 4, 10) and fields atomically to ``path``.

    ``point_data`` values are (n,) or (n, c) arrays; ``cell_data`` values (m,) or (m, c).
    """
    cell_type = _CELL_TYPES[elements.shape[1]]
    mesh = meshio.Mesh(
        np.asarray(points, dtype=np.float64),
        [(cell_type, np.asarray(elements, dtype=np.int64))],
        point_data={k: np.asarray(v, dtype=np.float64) for k, v in point_data.items()},
        cell_data={k: [np.asarray(v, dtype=np.float64)] for k, v in cell_data.items()},
    )
    with atomic_path(path) as tmp:
        meshio.write(tmp, mesh, file_format="vtu")


def write_analysis_vtu(path: Path, analysis) -> None:
    """VTU of an Analysis: displacement, von Mises, principal stresses and directions, thickness.

    With several load cases the von Mises fields are the envelope (largest over the cases), the
    other fields the first case's, and ``displacement_<case>`` / ``von_mises_<case>`` (point) and
    ``von_mises_<case>`` (cell) give each case (``Analysis.fields`` holds them all).
    """
    m = analysis.model
    write_vtu(path, m.points, m.elements, analysis.fields["point"], analysis.fields["cell"])


def write_polygon_vtu(path: Path, points: np.ndarray, offsets: np.ndarray, corners: np.ndarray,
                      lines: np.ndarray | None = None, polygon_data: dict | None = None,
                      line_data: dict | None = None, point_data: dict | None = None) -> None:
    """Polygons of any size (CSR: polygon i is ``corners[offsets[i]:offsets[i+1]]``) and optional
    line segments ``lines (k, 2)`` in one VTU, written atomically (ParaView reads both).

    ``polygon_data`` arrays have one row per polygon, ``line_data`` one per line; an array named in
    only one of them is NaN on the other kind of cell, so ParaView can colour and threshold each.
    """
    offsets = np.asarray(offsets, dtype=np.int64)
    corners = np.asarray(corners, dtype=np.int64)
    sizes = np.diff(offsets)
    blocks, block_rows = [], []
    for k in np.unique(sizes):                       # meshio blocks: one per polygon size
        rows = np.flatnonzero(sizes == k)
        cells = corners[offsets[rows][:, None] + np.arange(k)[None, :]]
        blocks.append(("triangle" if k == 3 else "quad" if k == 4 else "polygon", cells))
        block_rows.append(rows)
    polygon_data, line_data = dict(polygon_data or {}), dict(line_data or {})
    n_lines = 0 if lines is None else len(lines)
    if n_lines:
        blocks.append(("line", np.asarray(lines, dtype=np.int64)))
    names = list(dict.fromkeys(list(polygon_data) + list(line_data)))
    cell_data = {}
    for name in names:
        per_block = []
        pv = polygon_data.get(name)
        for rows in block_rows:
            per_block.append(np.asarray(pv, dtype=np.float64)[rows] if pv is not None
                             else np.full(len(rows), np.nan))
        if n_lines:
            lv = line_data.get(name)
            per_block.append(np.asarray(lv, dtype=np.float64) if lv is not None else np.full(n_lines, np.nan))
        cell_data[name] = per_block
    mesh = meshio.Mesh(np.asarray(points, dtype=np.float64), blocks,
                       point_data={k: np.asarray(v, dtype=np.float64) for k, v in (point_data or {}).items()},
                       cell_data=cell_data)
    with atomic_path(path) as tmp:
        meshio.write(tmp, mesh, file_format="vtu")
