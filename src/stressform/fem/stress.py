"""Stress measures shared by every element: von Mises, principal stresses and directions.

Tensors are stored either full, ``(..., 3, 3)``, or in Voigt order ``(..., 6)`` =
``[s_xx, s_yy, s_zz, s_yz, s_xz, s_xy]`` (engineering convention, no factor 2 on stresses).
"""

from __future__ import annotations

import numpy as np

VOIGT_PAIRS = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))


def voigt_to_tensor(s: np.ndarray) -> np.ndarray:
    """Symmetric tensors (..., 3, 3) from Voigt stresses (..., 6)."""
    s = np.asarray(s)
    T = np.empty(s.shape[:-1] + (3, 3), dtype=s.dtype)
    for k, (i, j) in enumerate(VOIGT_PAIRS):
        T[..., i, j] = s[..., k]
        T[..., j, i] = s[..., k]
    return T


def tensor_to_voigt(T: np.ndarray) -> np.ndarray:
    """Voigt stresses (..., 6) from symmetric tensors (..., 3, 3)."""
    T = np.asarray(T)
    return np.stack([T[..., i, j] for i, j in VOIGT_PAIRS], axis=-1)


def von_mises(s: np.ndarray) -> np.ndarray:
    """Von Mises stress (...) of Voigt stresses (..., 6) or tensors (..., 3, 3), same units."""
    s = np.asarray(s)
    if s.shape[-2:] == (3, 3):
        s = tensor_to_voigt(s)
    sx, sy, sz, syz, sxz, sxy = np.moveaxis(s, -1, 0)
    j2 = 0.5 * ((sx - sy) ** 2 + (sy - sz) ** 2 + (sz - sx) ** 2) + 3.0 * (syz**2 + sxz**2 + sxy**2)
    return np.sqrt(np.maximum(j2, 0.0))


def principal_stresses(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal stresses (..., 3), descending, and directions (..., 3, 3) (column k for value k).

    Accepts Voigt stresses (..., 6) or tensors (..., 3, 3).
    """
    s = np.asarray(s, dtype=np.float64)
    T = voigt_to_tensor(s) if s.shape[-1] == 6 and s.shape[-2:] != (3, 3) else s
    w, v = np.linalg.eigh(T)
    return w[..., ::-1], v[..., :, ::-1]
