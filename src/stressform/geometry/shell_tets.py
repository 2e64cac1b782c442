"""Tetrahedra of an extruded shell: prisms between offset sheets, split conformingly into tets.

An extruded shell (mid-surface offset by +-t/2) is meshed exactly, without a general
tetrahedralizer: each mid-surface triangle spans ``layers`` prisms through the wall, and each prism
is split into three tetrahedra. The split of every quadrilateral side of a prism takes the diagonal
from the lower-index vertex of the lower level to the higher-index vertex of the upper level. The
rule depends only on the quad's own vertices, so neighbouring prisms split their shared quad the
same way and the mesh is conforming. The boundary of the tet mesh is the extruded solid itself, so
the check analyses exactly the part that is printed.
"""

from __future__ import annotations

import numpy as np

from stressform.geometry.topology import tet_signed_volumes


def _unoriented_prism_tets(bottom, top, F, layers):
    """Points and tets of :func:`layered_prism_tets` before orienting: (layers * 3 * m, 4), by
    layer, then by the three splits, then by face."""
    if layers < 1:
        raise ValueError("layers must be >= 1")
    bottom = np.asarray(bottom, dtype=np.float64)
    top = np.asarray(top, dtype=np.float64)
    n = len(bottom)
    frac = np.arange(layers + 1, dtype=np.float64)[:, None, None] / layers
    points = (bottom[None] + frac * (top - bottom)[None]).reshape(-1, 3)
    Fs = np.sort(np.asarray(F, dtype=np.int64), axis=1)  # i < j < k
    i, j, k = Fs[:, 0], Fs[:, 1], Fs[:, 2]
    tets = []
    for L in range(layers):
        lo, hi = L * n, (L + 1) * n
        # diagonals i-j', j-k', i-k' (lower index at the lower level to higher index above)
        tets.append(np.column_stack([i + lo, j + lo, k + lo, k + hi]))
        tets.append(np.column_stack([i + lo, j + lo, j + hi, k + hi]))
        tets.append(np.column_stack([i + lo, i + hi, j + hi, k + hi]))
    return points, np.concatenate(tets, axis=0)


def layered_prism_tets(bottom: np.ndarray, top: np.ndarray, F: np.ndarray,
                       layers: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Conforming tetrahedra filling the layers between two offset sheets.

    Parameters
    ----------
    bottom, top : (n, 3) float64
        Vertex positions of the two sheets (same connectivity ``F``), e.g. mid-surface -+ t/2 n.
    F : (m, 3) int64
        Triangles of the mid-surface.
    layers : int
        Number of element layers through the wall (>= 1).

    Returns
    -------
    points : ((layers + 1) * n, 3) float64
        Level ``L`` vertex ``v`` is point ``L * n + v``, at ``bottom + (top - bottom) * L / layers``.
    tets : (3 * layers * m, 4) int64
        Positively oriented tetrahedra.
    """
    points, tets = _unoriented_prism_tets(bottom, top, F, layers)
    vol = tet_signed_volumes(points, tets)
    neg = vol < 0
    tets[neg] = tets[neg][:, [0, 2, 1, 3]]
    return points, tets


#: A prism column whose smallest tetrahedron is below this fraction of the column's mean one (or
#: of the other sign) is degenerate or folded (:func:`valid_prism_columns`).
COLUMN_MIN_TET_RATIO = 1e-6


def valid_prism_columns(bottom: np.ndarray, top: np.ndarray, F: np.ndarray, layers: int = 1) -> np.ndarray:
    """(m,) bool: the columns of :func:`layered_prism_tets` over ``F`` whose tetrahedra all have
    one orientation and a volume of at least ``COLUMN_MIN_TET_RATIO`` times their mean (a column
    whose sheets touch at a vertex or cross each other gives tets the FE cannot take)."""
    points, tets = _unoriented_prism_tets(bottom, top, F, layers)
    vol = tet_signed_volumes(points, tets).reshape(-1, len(F))                 # (3 layers, m)
    vol[1::3] *= -1.0                          # the second split's vertex order is the mirror one
    one_sign = np.all(np.sign(vol) == np.sign(vol[:1]), axis=0)
    size = np.abs(vol)
    return one_sign & (size.min(axis=0) >= COLUMN_MIN_TET_RATIO * size.mean(axis=0)) & (size.mean(axis=0) > 0)
