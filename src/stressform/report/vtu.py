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
