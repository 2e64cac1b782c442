"""Mesh booleans with guaranteed manifold output (manifold3d).

Thin layer over manifold3d's ``Manifold``: closed triangle meshes in, one closed, oriented,
manifold triangle mesh out. Used for the printable unions of ``reinforce`` (ribs + base shell) and
``truss`` (members + nodes).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError


def to_manifold(V: np.ndarray, F: np.ndarray, what: str = "mesh"):
    """manifold3d.Manifold of a closed, consistently oriented triangle mesh (float64 positions).

    Raises InputError naming ``what`` when manifold3d rejects it (open, non-manifold, NaN).
    """
    import manifold3d

    V = np.array(V, dtype=np.float64, order="C")       # a writable copy: nanobind rejects read-only arrays
    F = np.array(F, dtype=np.int64, order="C")
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3:
        raise InputError(f"{what}: expected V (n, 3) and F (m, 3), got {V.shape} and {F.shape}")
    if not np.all(np.isfinite(V)):
        raise InputError(f"{what} has non-finite vertex coordinates")
    if F.size and (F.min() < 0 or F.max() >= len(V)):
        raise InputError(f"{what} has faces referring to vertices outside 0..{len(V) - 1}")
    # manifold3d < 4 returns a Manifold with an error status; 4.x raises ManifoldError instead
    error = getattr(manifold3d, "ManifoldError", None)
    try:
        mani = manifold3d.Manifold(manifold3d.Mesh64(vert_properties=V, tri_verts=F.astype(np.uint64)))
    except Exception as exc:
        if error is None or not isinstance(exc, error):
            raise
        raise InputError(f"{what} is not a closed oriented 2-manifold (manifold3d: {exc}); repair it first") from None
    status = mani.status()
    if status != manifold3d.Error.NoError:
        raise InputError(f"{what} is not a closed oriented 2-manifold (manifold3d: {status.name}); repair it first")
    return mani


def from_manifold(mani) -> tuple[np.ndarray, np.ndarray]:
    """(V (n, 3) float64, F (m, 3) int64) of a Manifold."""
    mesh = mani.to_mesh64()
    V = np.ascontiguousarray(np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3])
    F = np.ascontiguousarray(np.asarray(mesh.tri_verts, dtype=np.int64))
    return V, F


#: Simplification tolerance of a union's result, relative to its bounding-box diagonal: removes the
#: zero-area slivers (collinear corners) that booleans leave where faces of the parts touch, which
#: a tetrahedralizer or a self-intersection check would trip on; moves surfaces by at most this.
SIMPLIFY_RTOL = 1e-6


def union_meshes(meshes: list[tuple[np.ndarray, np.ndarray]], what: str = "solid") -> tuple[np.ndarray, np.ndarray]:
    """Union of closed triangle meshes, each (V (n, 3), F (m, 3)), as one manifold mesh.

    The parts may overlap one another (each must be closed and outward oriented on its own).
    Empty inputs give empty arrays. The result is simplified within ``SIMPLIFY_RTOL``.
    """
    import manifold3d

    parts = [to_manifold(V, F, f"{what} part {i}") for i, (V, F) in enumerate(meshes) if len(F)]
    if not parts:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    union = manifold3d.Manifold.batch_boolean(parts, manifold3d.OpType.Add)
    lo, hi = union.bounding_box()[:3], union.bounding_box()[3:]
    diag = float(np.linalg.norm(np.subtract(hi, lo)))
    return from_manifold(union.simplify(SIMPLIFY_RTOL * diag))
