"""Tetrahedralization of a closed triangle mesh (fTetWild through pytetwild, MPL-2.0).

pytetwild is a soft dependency: it is imported here, when needed, and a missing install says what
to do. fTetWild is robust to any closed input but slow on thin walls (minutes for a 100 mm bowl
with a 1 mm wall on 2 cores); extruded shells are meshed exactly and fast by
``shell_tets.layered_prism_tets`` instead.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

# fTetWild envelope (allowed distance of the tet boundary from the input), as a fraction of the
# target edge length: a tenth keeps the surface within 10% of a wall that is one element thick.
ENVELOPE_FRACTION_OF_EDGE = 0.1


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
