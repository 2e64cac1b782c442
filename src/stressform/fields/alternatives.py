"""Alternative cross fields for comparison with the weight-optimal one (paper 001 Fig. 17).

Each function returns, per face, one unit tangent vector ``direction (m, 3)`` (one arm of a cross
field: the others are its rotations by multiples of 90 degrees about the face normal) and a
non-negative ``weight (m,)`` saying how well defined the direction is (an anisotropy, zero where
the cross is undefined):

* :func:`stress_field` -- principal stress directions of the un-optimized shell (the paper's
  "stress-aligned" baseline): the principal directions of the top and bottom stresses, averaged in
  the 4-fold representation and weighted by their anisotropy |σ1 − σ2|;
* :func:`curvature_field` -- principal curvature directions of the mid-surface (the usual starting
  field of quadrangulation), weight |k1 − k2|;
* :func:`rotated_field` -- any field rotated about the face normals (e.g. 45 degrees off).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..fem.shell import element_frames
from ..geometry.topology import vertex_normals
from .michell import _face_geometry, _frame_vectors, cross_average, principal_strains

__all__ = ["curvature_field", "rotated_field", "stress_field"]

#: The two faces of a shell in an analysis' cell fields (``stressform.analysis.SHELL_SIDES``).
_SIDES = ("top", "bottom")


def _in_plane(R: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Face-frame Voigt [T11, T22, T12] (m, 3) of 3D tensors ``T (m, 3, 3)`` projected on the faces."""
    P = np.einsum("fai,fij,fbj->fab", R[:, :2], T, R[:, :2])
    return np.stack([P[:, 0, 0], P[:, 1, 1], 0.5 * (P[:, 0, 1] + P[:, 1, 0])], axis=1)


def _weighted_cross(R: np.ndarray, voigt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Averaged cross of tensors ``voigt (m, k, 3)`` (face frame): direction (m, 3), weight (m,).

    The arm returned is the one nearest the first eigenvector of the most anisotropic tensor.
    """
    eig, angle = principal_strains(voigt)                       # (m, k, 2), (m, k)
    aniso = eig[..., 0] - eig[..., 1]
    avg, weight = cross_average(angle, aniso)
    ref = angle[np.arange(len(R)), np.argmax(aniso, axis=1)]
    avg = avg + 0.5 * np.pi * np.round((ref - avg) / (0.5 * np.pi))
    return _frame_vectors(R, avg), weight


def stress_field(analysis) -> tuple[np.ndarray, np.ndarray]:
    """Principal stress directions of an analysed shell, averaged over its two faces.

    Reads the per-face principal stresses and directions that :func:`stressform.analysis.
    analyze_model` stores (``fields["cell"]["principal_stress_<side>"]`` and
    ``principal_direction_<k>_<side>``, side top/bottom), rebuilds each face's 3D stress tensor,
    projects it on the face plane and averages the top and bottom crosses in the 4-fold
    representation weighted by |σ1 − σ2| (as paper 001 §6.2 averages the two strain crosses).

    Parameters
    ----------
    analysis : stressform.analysis.Analysis
        A shell analysis (``analysis.model.kind == "shell"``).

    Returns
    -------
    direction : (m, 3) float64
        Unit tangent: the arm nearest the first principal direction of the more anisotropic side.
    weight : (m,) float64
        |Σ_side |σ1 − σ2| e^{4iθ}| / 2 (Pa): zero where both sides are isotropic or their crosses
        cancel.
    """
    model = analysis.model
    if model.kind != "shell":
        raise InputError("stress_field needs a shell analysis (the mid-surface's stresses)")
    cells = analysis.fields["cell"]
    R, _, _ = element_frames(model.points, model.elements)
    tensors = []
    for side in _SIDES:
        w = cells[f"principal_stress_{side}"]                  # (m, 3)
        vecs = np.stack([cells[f"principal_direction_{k + 1}_{side}"] for k in range(3)], axis=2)
        tensors.append(_in_plane(R, np.einsum("fik,fk,fjk->fij", vecs, w, vecs)))
    return _weighted_cross(R, np.stack(tensors, axis=1))


def curvature_field(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal curvature directions per face from the tangential gradient of vertex normals.

    The shape operator of face T is estimated as S_T = sym(P_T (Σ_i n_i ⊗ ∇φ_i) P_T), the
    symmetrized tangential gradient of the linearly interpolated area-weighted vertex normals n_i
    (:func:`stressform.geometry.topology.vertex_normals`), in the face frame. Positive curvature
    bends away from the normals (a sphere with outward normals has S = I / r).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
        Consistently oriented triangles.

    Returns
    -------
    direction : (m, 3) float64
        Unit tangent of the larger principal curvature k1.
    weight : (m,) float64
        k1 − k2 (1 / mesh units), zero at umbilics and on flat regions.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    R, _, G = _face_geometry(V, F)
    N = vertex_normals(V, F)[F]                                 # (m, 3i, 3)
    grad = np.einsum("fix,fia,fbx->fba", N, G, R[:, :2])       # (m, 2, 2): e_b · ∂n/∂x_a
    S = np.stack([grad[:, 0, 0], grad[:, 1, 1], 0.5 * (grad[:, 0, 1] + grad[:, 1, 0])], axis=1)
    eig, angle = principal_strains(S)
    return _frame_vectors(R, angle), eig[:, 0] - eig[:, 1]


def rotated_field(V: np.ndarray, F: np.ndarray, direction: np.ndarray, degrees: float = 45.0) -> np.ndarray:
    """Rotate per-face tangent vectors about the face normals.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    direction : (m, 3) float64
        Tangent vectors (any length; the result keeps it).
    degrees : float
        Rotation angle, counter-clockwise seen from the normal side (right-hand rule on F).

    Returns
    -------
    rotated : (m, 3) float64
        cos α d + sin α (n × d).
    """
    R, _, _ = element_frames(V, F)
    d = np.asarray(direction, dtype=np.float64)
    if d.shape != (len(R), 3):
        raise InputError(f"rotated_field: direction must have shape ({len(R)}, 3), got {d.shape}")
    a = np.deg2rad(degrees)
    return np.cos(a) * d + np.sin(a) * np.cross(R[:, 2], d)
