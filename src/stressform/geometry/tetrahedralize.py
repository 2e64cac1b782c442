"""Tetrahedralization of a closed triangle mesh (fTetWild through pytetwild, MPL-2.0).

pytetwild is a soft dependency: it is imported here, when needed, and a missing install says what
to do. fTetWild is robust to any closed input but slow on thin walls (minutes for a 100 mm bowl
with a 1 mm wall on 2 cores); extruded shells are meshed exactly and fast by
``shell_tets.layered_prism_tets`` instead.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .intersect import ray_hits
from .topology import face_normals

# fTetWild envelope (allowed distance of the tet boundary from the input), as a fraction of the
# target edge length. A tenth let fTetWild (multithreaded, not deterministic) cut 1.6% of a
# 10 x 1 x 1 bar's volume in some runs and soften its bending by 4-13%; 3% kept the volume exact
# and the tip deflection within 1-2.2% of beam theory in 20 of 20 runs, at similar cost.
ENVELOPE_FRACTION_OF_EDGE = 0.03


def tetrahedralize(V: np.ndarray, F: np.ndarray, edge_length: float) -> tuple[np.ndarray, np.ndarray]:
    """Tetrahedra (points (n,3), tets (m,4) positively oriented) filling the closed mesh V, F.

    ``edge_length`` is the target tet edge length in V's units.
    """
    try:
        import pytetwild
    except ImportError as e:  # pragma: no cover - declared dependency
        raise InputError(f"tetrahedralizing a closed mesh needs pytetwild ({e}); pip install pytetwild pyvista") from None
    V = np.asarray(V, dtype=np.float64)
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    eps = ENVELOPE_FRACTION_OF_EDGE * edge_length / diag
    points, tets = pytetwild.tetrahedralize(V, np.asarray(F, dtype=np.int32), edge_length_abs=float(edge_length),
                                            epsilon=eps, quiet=True)
    tets = np.asarray(tets, dtype=np.int64)
    x = points[tets]
    vol = np.einsum("ij,ij->i", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), x[:, 3] - x[:, 0])
    tets[vol < 0] = tets[vol < 0][:, [0, 2, 1, 3]]
    return np.asarray(points, dtype=np.float64), tets


# Percentile of the inward ray distances taken as a closed mesh's wall thickness: low enough that
# the thin walls set the mesh size, high enough that a few grazing rays do not.
WALL_PERCENTILE = 5.0


def measured_wall_thickness(V: np.ndarray, F: np.ndarray) -> float:
    """A robust wall thickness of a closed mesh (its units): the WALL_PERCENTILE-th percentile over
    faces of the distance from each face centroid, inward along the normal, to the next face (a
    shape-diameter measure; thin walls are what a check mesh must resolve)."""
    cent = V[F].mean(axis=1)
    nrm = face_normals(V, F)
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    d, _ = ray_hits(V, F, cent, -nrm, min_distance=1e-9 * diag)
    d = d[np.isfinite(d) & (d > 0)]
    if d.size == 0:
        raise InputError("cannot measure the wall thickness of the mesh (no inward ray hits the mesh: is it closed?)")
    return float(np.percentile(d, WALL_PERCENTILE))
