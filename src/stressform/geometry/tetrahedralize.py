"""Tetrahedralization of a closed triangle mesh (fTetWild through pytetwild, MPL-2.0).

pytetwild is a soft dependency: it is used here, when needed, and a missing install says what
to do. fTetWild is robust to any closed input but slow on thin walls (minutes for a 100 mm bowl
with a 1 mm wall on 2 cores); extruded shells are meshed exactly and fast by
``shell_tets.layered_prism_tets`` instead.

fTetWild runs in a fresh process with its shuffle seed fixed (``ftetwild_worker``): the same input
gives the bitwise same mesh (Linux x86-64; elsewhere the mesh varies run to run, as fTetWild's
does, and the log says so).
"""

from __future__ import annotations

import logging
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..errors import InputError
from .intersect import ray_hits
from .topology import face_normals

log = logging.getLogger(__name__)

# fTetWild envelope (allowed distance of the tet boundary from the input), as a fraction of the
# target edge length. A tenth let fTetWild (multithreaded, not deterministic) cut 1.6% of a
# 10 x 1 x 1 bar's volume in some runs and soften its bending by 4-13%; 3% kept the volume exact
# and the tip deflection within 1-2.2% of beam theory in 20 of 20 runs, at similar cost.
ENVELOPE_FRACTION_OF_EDGE = 0.03


# fTetWild's threads. With the seed fixed its mesh repeated on 2 threads too, but differs with the
# thread count (the cow at 3% of its diagonal: 24,111 tets on 2, 24,301 on 1): one thread makes the
# mesh independent of the machine's cores and of scheduling, for ~10% more time on 2 cores.
FTETWILD_THREADS = 1


# Runs the worker file without putting its folder (or the current one) on sys.path, where this
# package's selectors.py would hide the standard library's.
_RUN_WORKER = "import runpy, sys; sys.path.pop(0); sys.argv.pop(0); runpy.run_path(sys.argv[0], run_name='__main__')"


def tetrahedralize(V: np.ndarray, F: np.ndarray, edge_length: float) -> tuple[np.ndarray, np.ndarray]:
    """Tetrahedra (points (n,3), tets (m,4) positively oriented) filling the closed mesh V, F.

    ``edge_length`` is the target tet edge length in V's units. The same input gives the same mesh
    (fTetWild in a fresh process with its shuffle seed fixed, one thread: ``ftetwild_worker``).
    """
    import importlib.util

    if importlib.util.find_spec("pytetwild") is None:  # pragma: no cover - declared dependency
        raise InputError("tetrahedralizing a closed mesh needs pytetwild; pip install pytetwild pyvista")
    V = np.asarray(V, dtype=np.float64)
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    eps = ENVELOPE_FRACTION_OF_EDGE * edge_length / diag
    with tempfile.TemporaryDirectory(prefix="stressform-ftetwild-") as tmp:
        src, dst = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(src, V=V, F=np.asarray(F, dtype=np.int32), edge_length=float(edge_length), epsilon=eps,
                 threads=FTETWILD_THREADS)
        run = subprocess.run([sys.executable, "-c", _RUN_WORKER, str(Path(__file__).with_name("ftetwild_worker.py")),
                              str(src), str(dst)], capture_output=True, text=True)
        if run.returncode != 0 or not dst.is_file():
            tail = (run.stderr or run.stdout).strip().splitlines()[-3:]
            raise InputError(f"fTetWild failed (exit {run.returncode}): {' / '.join(tail) or 'no message'}")
        out = np.load(dst)
        points, tets, seeded = out["points"], out["tets"], bool(out["seeded"])
    if not seeded:
        log.warning("fTetWild's shuffle seed could not be fixed on this platform: the tet mesh varies run to run")
    x = points[tets]
    vol = np.einsum("ij,ij->i", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), x[:, 3] - x[:, 0])
    tets[vol < 0] = tets[vol < 0][:, [0, 2, 1, 3]]
    return points, tets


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
