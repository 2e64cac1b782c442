"""Local fairing of a mid-surface where it cannot carry a wall: sharp creases and spikes of a scan.

A scanned surface has creases of a few degrees' width (the roots of the bunny's ears) where an
offset sheet folds after a fraction of a millimetre: :func:`extrude_shell` then thins the wall
there until the solid stops intersecting itself, and the printed part gets a V-notch whose bottom
is thinner than a nozzle line (issue 22: ``bunny-ear``'s 0.21 mm). A designer rounds such a crease
before thickening; :func:`fair_thin_spots` does it on the vertices that need it only: Taubin's
lambda|mu smoothing (Taubin 1995, "A signal processing approach to fair surface design": a
shrink-free low-pass filter of the uniform umbrella operator) applied to the thin spots and a
few rings around them, round after round, until every vertex allows the wall asked for or the
rounds run out. Where two separate walls of the part come close (not a crease) smoothing cannot
help, and those vertices are reported as left.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from stressform.geometry.extrude import ExtrusionInfo, extrude_shell, max_thickness
from stressform.geometry.topology import _boundary_half_edges, _used_vertices, edges, half_edges

#: Taubin's pass-band pair: lambda > 0 smooths, mu < -lambda undoes the shrinkage (k_PB ~ 0.1).
TAUBIN_LAMBDA = 0.5
TAUBIN_MU = -0.53
#: Rings of neighbours smoothed with each thin spot (a crease needs its flanks moved too).
FAIR_RINGS = 3


@dataclass
class FairingReport:
    """What :func:`fair_thin_spots` did. Lengths in mesh units."""

    moved: int            # vertices that moved
    max_move: float       # the largest vertex displacement
    rounds: int           # smoothing rounds run
    thin_before: int      # vertices allowing less than the wall asked for, before
    thin_after: int       # ... and after (walls that come close: smoothing cannot open them)
    worst_at: np.ndarray | None = None   # (3,) the vertex left farthest below its wall, if any


def wall_allowance(V: np.ndarray, F: np.ndarray, thickness: float, side="mid",
                   units: str | None = None) -> tuple[np.ndarray, ExtrusionInfo]:
    """The wall each vertex allows up to ``thickness`` (mesh units), (n,), and the clamped
    extrusion's info: the ray-cast bound of :func:`max_thickness` and the thinning an extrusion at
    that bound needs to stay free of self-intersections (relaxing folds) -- the thickness method's
    t_max (paper 003 §4.2). Raises ExtrusionError where even that cannot be extruded."""
    t = np.minimum(max_thickness(V, F, cap=thickness), thickness)
    _, _, info = extrude_shell(V, F, t, clamp=True, relax_folds=True, side=side, units=units)
    return np.minimum(t, info.thickness), info


def fair_thin_spots(V: np.ndarray, F: np.ndarray, thickness, side="mid", rounds: int = 12,
                    steps: int = 4, fixed: np.ndarray | None = None) -> tuple[np.ndarray, FairingReport]:
    """Smooth the mid-surface locally where it allows a wall thinner than ``thickness``.

    Parameters
    ----------
    V : (n, 3) float64
        Mid-surface vertices (mesh units).
    F : (m, 3) int64
        Its triangles (consistently oriented).
    thickness : float or (n,) float64
        The wall every vertex should allow (mesh units), e.g. the least printable wall; per vertex
        where only some vertices need a thicker wall (0 where any wall will do).
    side : str
        ``geometry.offset`` of the walls.
    rounds : int
        Smoothing rounds at most; each re-measures the thin spots (:func:`wall_allowance`).
    steps : int
        Taubin lambda|mu pairs per round.
    fixed : (n,) bool, optional
        Vertices that must not move (the boundary always stays).

    Returns
    -------
    V_faired : (n, 3) float64
    report : FairingReport
    """
    V0 = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    n = len(V0)
    E, _ = edges(F)
    A = sp.coo_matrix((np.ones(2 * len(E)), (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])),
                      shape=(n, n)).tocsr()
    deg = np.maximum(np.asarray(A.sum(axis=1)).ravel(), 1.0)
    used = _used_vertices(F, n)
    frozen = ~used
    frozen[half_edges(F)[_boundary_half_edges(F)].ravel()] = True
    if fixed is not None:
        frozen |= np.asarray(fixed, dtype=bool)

    target = np.broadcast_to(np.asarray(thickness, dtype=np.float64), (n,))
    cap = float(target.max(initial=0.0))
    Vf = V0.copy()
    if cap <= 0:                                   # no vertex asks for a wall
        return Vf, FairingReport(moved=0, max_move=0.0, rounds=0, thin_before=0, thin_after=0)
    allow, _ = wall_allowance(Vf, F, cap, side)
    thin = used & (allow < target * (1 - 1e-6))
    thin_before, k = int(thin.sum()), 0
    while thin.any() and k < rounds:
        k += 1
        region = thin.copy()
        for _ in range(FAIR_RINGS):
            region |= (A @ region.astype(np.float64)) > 0
        region &= ~frozen
        idx = np.flatnonzero(region)
        for _ in range(steps):
            for w in (TAUBIN_LAMBDA, TAUBIN_MU):
                lap = (A[idx] @ Vf) / deg[idx, None] - Vf[idx]
                Vf[idx] += w * lap
        allow, _ = wall_allowance(Vf, F, cap, side)
        thin = used & (allow < target * (1 - 1e-6))
    move = np.linalg.norm(Vf - V0, axis=1)
    worst = Vf[int(np.argmin(np.where(thin, allow - target, np.inf)))] if thin.any() else None
    return Vf, FairingReport(moved=int(np.count_nonzero(move > 0)), max_move=float(move.max(initial=0.0)),
                             rounds=k, thin_before=thin_before, thin_after=int(thin.sum()), worst_at=worst)
