"""Frame-aligned volume parametrization of a tet mesh (paper 004 §4.3, eq. 6-11).

Seek per-vertex coordinates φ = (φ1, φ2, φ3), piecewise linear, whose gradients follow the frame
field: ``(∂φ/∂x) r_i = e_i`` in every tet (eq. 6). With the directional gradient operators
``G_i = G(r_i)`` (eq. 7-8; ``G_i φ_k`` is the derivative of φ_k along r_i, one value per tet) the
constrained form (eq. 9-10) is over-determined, so the paper solves the weighted least squares of
eq. 11:

    min_φ  β Σ_i ‖G_i φ_i - 1‖² + Σ_{i≠k} ‖G_k φ_i‖²,

β the regularity weight (β = 1 favours even spacing, β < 1 orthogonal coordinate lines; Fig. 7).
We weight each tet's residual by its volume (the quadrature of the continuous integral, so that a
graded mesh does not over-weight its small tets; on a uniform mesh it is the paper's plain sum up
to a factor). The problem separates per coordinate: the normal equations

    (β G_iᵀ V G_i + Σ_{k≠i} G_kᵀ V G_k) φ_i = β G_iᵀ V 1,    V = diag(tet volumes),

are solved together as one block-diagonal SPD system (one factorization). Each block is singular
only along the constants (on a connected mesh, for orthonormal frames Σ_k G_kᵀ V G_k is the
cotangent Laplacian); the constant is fixed by pinning the first vertex of each connected part to
φ = 0 (removing its row and column), which leaves the minimiser otherwise unchanged.

As §4.4 prescribes, φ is then translated and scaled: each coordinate is shifted so that its
minimum is 0, and all three are multiplied by one common factor so that the largest range is 1,
then by the resolution ρ. One factor for all three keeps the truss cells as even as the
parametrization makes them (per-coordinate scaling would stretch them along the short axes).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from stressform.errors import InputError
from stressform.fields.frames3d import barycentric_gradients
from stressform.linalg.solvers import SolveInfo, solve

#: Default regularity weight β of eq. 11 (Fig. 7(b): even spacing).
DEFAULT_REGULARITY = 1.0

#: Default resolution ρ: the largest normalised coordinate range becomes this many truss cells.
DEFAULT_RESOLUTION = 10.0

#: Frames whose columns deviate from orthonormal by more than this (max |RᵀR - I|) are rejected.
FRAME_ORTHONORMAL_TOL = 1e-6


@dataclass
class VolumeParam:
    """A frame-aligned volume parametrization (paper 004 §4.3).

    Attributes
    ----------
    phi : (n, 3) float64
        Normalised coordinates φ̃ = scale (φ - offset): minimum 0 per coordinate, largest range ρ.
    raw : (n, 3) float64
        The least-squares solution φ of eq. 11 (length units; pinned vertex at 0).
    offset : (3,) float64
        Per-coordinate minimum of ``raw``.
    scale : float
        Common factor ρ / (largest range of ``raw``) (1/length).
    residual : float
        Eq. 11 at the solution over its value at φ = 0 (3 β V): 0 for a frame field that is exactly
        the gradient of a map with unit spacing, 1 for no fit at all.
    solver : SolveInfo
        The linear solve (name, relative residual, times).
    time_s : float
        Wall time (s).
    """

    phi: np.ndarray
    raw: np.ndarray
    offset: np.ndarray
    scale: float
    residual: float
    solver: SolveInfo
    time_s: float


def _check_frames(frames, m: int) -> np.ndarray:
    frames = np.asarray(frames, dtype=np.float64)
    if frames.shape != (m, 3, 3):
        raise InputError(f"frames must have shape ({m}, 3, 3), got {frames.shape}")
    if not np.all(np.isfinite(frames)):
        raise InputError("frames have non-finite entries")
    err = np.abs(np.einsum("mki,mkj->mij", frames, frames) - np.eye(3)).max()
    if err > FRAME_ORTHONORMAL_TOL:
        raise InputError(f"frames must have orthonormal columns (max |R^T R - I| = {err:.3g})")
    return frames


def directional_gradient_operators(points: np.ndarray, tets: np.ndarray, frames: np.ndarray
                                   ) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
    """Directional derivative operators G_1, G_2, G_3 along the frame columns (eq. 7-8).

    Parameters
    ----------
    points : (n, 3) float64
    tets : (m, 4) int64
    frames : (m, 3, 3) float64
        Per-tet orthonormal frames, columns r1, r2, r3.

    Returns
    -------
    G1, G2, G3 : (m, n) CSR float64
        ``(G_i f)[t] = r_i(t) · ∇f`` in tet t of the P1 function with vertex values f (1/length).
    """
    grads, _ = barycentric_gradients(points, tets)
    tets = np.asarray(tets, dtype=np.int64)
    frames = _check_frames(frames, tets.shape[0])
    n, m = np.asarray(points).shape[0], tets.shape[0]
    rows = np.repeat(np.arange(m), 4)
    cols = tets.ravel()
    along = np.einsum("mai,mij->jma", grads, frames)                   # (3, m, 4): ∇λ_a · r_j
    return tuple(sp.csr_matrix((along[j].ravel(), (rows, cols)), shape=(m, n)) for j in range(3))


def fit_parametrization(points: np.ndarray, tets: np.ndarray, frames: np.ndarray, *,
                        regularity: float = DEFAULT_REGULARITY, resolution: float = DEFAULT_RESOLUTION,
                        solver: str = "auto") -> VolumeParam:
    """Volume parametrization whose gradients follow the frames: the least squares of eq. 11.

    Parameters
    ----------
    points : (n, 3) float64
    tets : (m, 4) int64
    frames : (m, 3, 3) float64
        Orthonormal frames, columns r1, r2, r3 (e.g. ``FrameField.frames``).
    regularity : float
        β > 0 of eq. 11.
    resolution : float
        ρ > 0: the largest coordinate range after normalisation (§4.4).
    solver : str
        ``stressform.linalg.solve`` kind.

    Returns
    -------
    VolumeParam
        Vertices used by no tet get φ̃ = 0.
    """
    t0 = time.perf_counter()
    if not regularity > 0:
        raise InputError(f"regularity (beta) must be positive, got {regularity}")
    if not resolution > 0:
        raise InputError(f"resolution (rho) must be positive, got {resolution}")
    points = np.asarray(points, dtype=np.float64)
    tets = np.asarray(tets, dtype=np.int64)
    G = directional_gradient_operators(points, tets, frames)
    _, vol = barycentric_gradients(points, tets)
    n = points.shape[0]
    V = sp.diags(vol)
    GtVG = [(Gi.T @ V @ Gi).tocsr() for Gi in G]
    total = GtVG[0] + GtVG[1] + GtVG[2]
    blocks = [total + (regularity - 1.0) * GtVG[i] for i in range(3)]
    rhs = np.concatenate([regularity * (G[i].T @ vol) for i in range(3)])

    pinned = _pinned_vertices(tets, n)
    keep = np.ones(n, bool)
    keep[pinned] = False
    free = np.flatnonzero(keep)
    A = sp.block_diag([B[free][:, free] for B in blocks], format="csr")
    b = np.concatenate([rhs[i * n + free] for i in range(3)])
    x, info = solve(A, b, kind=solver)
    raw = np.zeros((n, 3))
    raw[free] = x.reshape(3, -1).T

    residual_energy = sum(regularity * float(vol @ (G[i] @ raw[:, i] - 1.0) ** 2)
                          + sum(float(vol @ (G[k] @ raw[:, i]) ** 2) for k in range(3) if k != i)
                          for i in range(3))
    residual = residual_energy / (3.0 * regularity * float(vol.sum()))

    used = np.zeros(n, bool)
    used[tets.ravel()] = True
    offset = raw[used].min(axis=0)
    span = float((raw[used].max(axis=0) - offset).max())
    if not span > 0:
        raise InputError("the parametrization is constant: the frames give no direction to follow")
    scale = resolution / span
    phi = np.where(used[:, None], scale * (raw - offset), 0.0)
    return VolumeParam(phi=phi, raw=raw, offset=offset, scale=scale, residual=residual, solver=info,
                       time_s=time.perf_counter() - t0)


def _pinned_vertices(tets: np.ndarray, n: int) -> np.ndarray:
    """Vertices held at φ = 0: the first vertex of each connected part, and every unused vertex."""
    m = tets.shape[0]
    rows = np.repeat(tets[:, 0], 3)
    cols = tets[:, 1:].ravel()
    graph = sp.csr_matrix((np.ones(3 * m), (rows, cols)), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    used = np.zeros(n, bool)
    used[tets.ravel()] = True
    _, first = np.unique(label[used], return_index=True)
    return np.concatenate([np.flatnonzero(used)[first], np.flatnonzero(~used)])


def gradient_alignment_deg(points: np.ndarray, tets: np.ndarray, phi: np.ndarray, frames: np.ndarray,
                           volumes: np.ndarray) -> float:
    """Volume-weighted mean angle (degrees, 0..180) between ∇φ_i and r_i over tets and i = 1..3.

    Signed: eq. 6 asks for ∇φ_i · r_i > 0, so a coordinate running against its direction counts
    as more than 90°. A tet where ∇φ_i = 0 counts 90°.
    """
    grads, _ = barycentric_gradients(points, tets)
    tets = np.asarray(tets, dtype=np.int64)
    frames = _check_frames(frames, tets.shape[0])
    phi = np.asarray(phi, dtype=np.float64)
    if phi.shape != (np.asarray(points).shape[0], 3):
        raise InputError(f"phi must have shape ({np.asarray(points).shape[0]}, 3), got {phi.shape}")
    grad_phi = np.einsum("mai,mak->mki", grads, phi[tets])             # (m, 3 coords, 3 xyz)
    norm = np.linalg.norm(grad_phi, axis=2)
    dot = np.einsum("mki,mik->mk", grad_phi, frames)                   # ∇φ_k · r_k
    cos = np.divide(dot, norm, out=np.zeros_like(dot), where=norm > 0)
    angle = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    w = np.asarray(volumes, dtype=np.float64)
    return float(np.sum(angle * w[:, None]) / (3.0 * w.sum()))
