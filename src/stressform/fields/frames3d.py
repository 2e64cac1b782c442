"""Stress-aligned volume frame fields on tetrahedral meshes (paper 004 §4.2, Algorithm 1).

A frame per tet is a rotation ``R = exp([ω̄]×)`` whose columns ``r1, r2, r3`` are the frame
directions; ``ω̄`` is the mean of the rotation vectors ``ω`` of the tet's four vertices. The fit
minimises (eq. 4-5)

    E_α(ω) = Σ_t ( ‖r2‖_σ₊ + ‖r3‖_σ₊ ) + α E_smooth(ω),      ‖v‖_M = (vᵀ M v)^½,

where σ₊ = Q |Λ| Qᵀ (eq. 1) is the stress tensor with absolute eigenvalues, rescaled over the
whole mesh by one affine map onto [1, 30] (the paper's range; one map for all tets keeps the
relative stress magnitude, so lightly stressed tets pull less). The data term is smallest when
r2 and r3 lie along the two eigenvectors of smaller |σ|, i.e. when r1 follows the principal
stress of largest magnitude; which of r2, r3 takes which of the others does not matter (Fig. 6).

Smoothness (eq. 3), made independent of the mesh size and units (a deviation from the literal
``½ωᵀLω + ½ωᵀω``, whose balance against the data term changes with the unit of length and with
the vertex count):

    E_smooth(ω) = ½ Σ_c ω_cᵀ L ω_c / ℓ + ½ Σ_v (V_v / V) |ω_v|²,

with L the cotangent (P1 stiffness) Laplacian of the tet mesh applied to each of the three
components (the block Laplacian), ℓ = V^(1/3) the length scale of the part, V its volume and V_v
the lumped volume of vertex v. Both terms are dimensionless: ~ (variation of ω)² and mean |ω|².
With Algorithm 1's start α₀ = 10 |T| the field starts nearly rigid and α ← (2/3) α hands control
to the data term over the rounds.

Initialization follows the paper (Algorithm 1): ω = 0, the identity frame everywhere; the large
first α lets the field rotate only as a whole and bend slowly as α falls. The gradient is exact
(Rodrigues' formula and its derivative, with a Taylor series below SERIES_ANGLE), so ω = 0 needs
no perturbation (the paper perturbs zero vectors by √eps).

Speed: the per-tet data term and its gradient are one serial numba pass (checked against the
vectorized numpy form to 1e-12), the smoothness one sparse product, and each round runs a
two-loop L-BFGS (:func:`_lbfgs`; scipy's L-BFGS-B gives the same field but its per-iteration
overhead dominated). Measured on the shared 2-core machine (load ~5): a 21,870-tet clamped bar
took 7-8 s for 30 rounds (1,361 L-BFGS iterations).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.optimize import minimize

from stressform.errors import InputError
from stressform.geometry.distance import locate_in_tets
from stressform.fem.stress import voigt_to_tensor

logger = logging.getLogger(__name__)

#: Range onto which |eigenvalues| of σ are mapped (paper 004 §4.2, "chosen experimentally").
EIGENVALUE_RANGE = (1.0, 30.0)

#: Algorithm 1: α₀ = ALPHA0_PER_TET * |T|, α ← ALPHA_DECAY * α after each round.
ALPHA0_PER_TET = 10.0
ALPHA_DECAY = 2.0 / 3.0
DEFAULT_ROUNDS = 30

#: Below this rotation angle (rad) the Rodrigues coefficients come from their Taylor series (to
#: θ⁶; the next term is below 1e-17 there), above it from the closed forms (whose cancellation
#: error, ~eps/θ⁴ for the worst one, is below 1e-10 relative there).
SERIES_ANGLE = 0.05

#: L-BFGS per round: iteration cap, memory, and stopping tolerances on the relative decrease of
#: E_α and on the largest gradient component. Rounds warm-start from the previous ω, so each one
#: needs to converge only roughly; the last rounds, where α is small, set the final alignment.
#: ``optimizer="lbfgs"`` (default) is the two-loop L-BFGS of :func:`_lbfgs`; ``"scipy"`` is
#: scipy's L-BFGS-B with the same settings, whose per-iteration overhead was 3-4 ms at 10k unknowns
#: on the 2-core machine (2/3 of the fit) against ~0.3 ms for the two-loop recursion in numpy.
LBFGS_MAX_ITERATIONS = 200
LBFGS_MEMORY = 10
LBFGS_FTOL = 1e-9
LBFGS_GTOL = 1e-6

#: Armijo constant and most step halvings of the backtracking line search of :func:`_lbfgs`.
ARMIJO_C1 = 1e-4
MAX_BACKTRACKS = 40

#: Algorithm 1 stops early once a round lowers the data term by less than this fraction of it.
DATA_STALL_RTOL = 1e-7

#: Eigenvalues are "well separated" in a tet when (|σ|₁ - |σ|₂) / |σ|₁ >= SEPARATION_RTOL, with
#: |σ|₁ >= |σ|₂ >= |σ|₃ the sorted absolute principal stresses, i.e. when the second largest
#: magnitude is at most half the largest: then the direction of |σ|₁ is clearly defined. Where
#: two magnitudes nearly tie (e.g. tension and compression of equal size at a beam's neutral axis)
#: the direction of the largest one flips by 90° over a short distance that a smooth frame field
#: cannot follow, and comparing with it measures the tie, not the fit. Tets whose |σ|₁ is below
#: ZERO_STRESS_RTOL times the largest in the mesh have no direction and are never separated.
SEPARATION_RTOL = 0.5
ZERO_STRESS_RTOL = 1e-9

#: A tet whose volume is below this fraction of (longest edge)³ is degenerate.
DEGENERATE_VOLUME_RTOL = 1e-12

#: Local corner triples of the four faces of a tet (face f opposite corner f).
_TET_FACES = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]], dtype=np.int64)

#: ``_CROSS[k] = [e_k]×``: [v]× = Σ_k v_k _CROSS[k], and ⟨_CROSS[k], M⟩ = axial part of M.
_CROSS = np.zeros((3, 3, 3))
for _k, (_i, _j) in enumerate(((1, 2), (2, 0), (0, 1))):
    _CROSS[_k, _j, _i], _CROSS[_k, _i, _j] = 1.0, -1.0


# --------------------------------------------------------------------------------------------
# rotations


def cross_matrices(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[v]×`` (k, 3, 3) of vectors (k, 3): ``[v]× u = v × u``."""
    return np.einsum("kab,nk->nab", _CROSS, np.asarray(v, dtype=np.float64))


def _rodrigues_coefficients(theta: np.ndarray) -> tuple[np.ndarray, ...]:
    """a = sinθ/θ, b = (1-cosθ)/θ², a' = (da/dθ)/θ, b' = (db/dθ)/θ, each (k,), exact at θ = 0."""
    t2 = theta * theta
    small = theta < SERIES_ANGLE
    a = 1.0 + t2 * (-1.0 / 6.0 + t2 * (1.0 / 120.0 - t2 / 5040.0))
    b = 0.5 + t2 * (-1.0 / 24.0 + t2 * (1.0 / 720.0 - t2 / 40320.0))
    da = -1.0 / 3.0 + t2 * (1.0 / 30.0 + t2 * (-1.0 / 840.0 + t2 / 45360.0))
    db = -1.0 / 12.0 + t2 * (1.0 / 180.0 + t2 * (-1.0 / 6720.0 + t2 / 453600.0))
    big = ~small
    if np.any(big):
        t = theta[big]
        s, c = np.sin(t), np.cos(t)
        a[big] = s / t
        b[big] = (1.0 - c) / t**2
        da[big] = (t * c - s) / t**3
        db[big] = (t * s - 2.0 * (1.0 - c)) / t**4
    return a, b, da, db


def rotation_matrices(omega: np.ndarray, derivative: bool = False):
    """Rotations ``R = exp([ω]×)`` (k, 3, 3) of rotation vectors ω (k, 3) (rad), by Rodrigues.

    ``R = I + a [ω]× + b [ω]×²`` with a = sinθ/θ, b = (1-cosθ)/θ², θ = |ω|: a rotation by θ about
    ω/θ. With ``derivative=True`` also returns ``dR (k, 3, 3, 3)``, ``dR[:, i] = ∂R/∂ω_i``:

        ∂R/∂ω_i = a [e_i]× + b ([e_i]×[ω]× + [ω]×[e_i]×) + ω_i (a' [ω]× + b' [ω]×²),

    a' = (da/dθ)/θ, b' = (db/dθ)/θ; series below SERIES_ANGLE make it exact at ω = 0 (∂R/∂ω_i =
    [e_i]×), with no NaN.
    """
    omega = np.asarray(omega, dtype=np.float64)
    if omega.ndim != 2 or omega.shape[1] != 3:
        raise InputError(f"rotation vectors must have shape (k, 3), got {omega.shape}")
    theta = np.linalg.norm(omega, axis=1)
    a, b, da, db = _rodrigues_coefficients(theta)
    W = cross_matrices(omega)
    W2 = W @ W
    R = np.eye(3) + a[:, None, None] * W + b[:, None, None] * W2
    if not derivative:
        return R
    KW = np.einsum("iab,kbc->kiac", _CROSS, W)                         # [e_i]× [ω]×
    WK = np.einsum("kab,ibc->kiac", W, _CROSS)                         # [ω]× [e_i]×
    tail = da[:, None, None] * W + db[:, None, None] * W2              # (k, 3, 3)
    dR = (a[:, None, None, None] * _CROSS[None] + b[:, None, None, None] * (KW + WK)
          + omega[:, :, None, None] * tail[:, None])
    return R, dR


def cube_rotations() -> np.ndarray:
    """The 24 rotations (24, 3, 3) of the cube's symmetry group: signed permutation matrices, det +1."""
    import itertools

    mats = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            S = np.zeros((3, 3))
            S[np.arange(3), perm] = signs
            if np.linalg.det(S) > 0:
                mats.append(S)
    return np.array(mats)


# --------------------------------------------------------------------------------------------
# tet mesh operators


def _mesh(points, tets) -> tuple[np.ndarray, np.ndarray]:
    points = np.asarray(points, dtype=np.float64)
    tets = np.asarray(tets)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points must have shape (n, 3), got {points.shape}")
    if tets.ndim != 2 or tets.shape[1] != 4 or tets.shape[0] == 0:
        raise InputError(f"tets must have shape (m, 4) with m > 0, got {tets.shape}")
    if not np.issubdtype(tets.dtype, np.integer):
        raise InputError(f"tets must hold integer vertex indices, got dtype {tets.dtype}")
    tets = tets.astype(np.int64, copy=False)
    if tets.min() < 0 or tets.max() >= points.shape[0]:
        raise InputError(f"tets refer to vertex {int(tets.max())} but there are {points.shape[0]} points")
    if not np.all(np.isfinite(points)):
        raise InputError("points have non-finite coordinates")
    return points, tets


def barycentric_gradients(points: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gradients of the P1 hat functions and volumes of tets.

    Returns
    -------
    gradients : (m, 4, 3) float64
        ``gradients[t, a] = ∇λ_a`` in tet t (1/length); they sum to zero over a.
    volumes : (m,) float64
        Unsigned volumes (length³).

    Raises
    ------
    InputError
        If a tet is degenerate (volume below DEGENERATE_VOLUME_RTOL (longest edge)³).
    """
    points, tets = _mesh(points, tets)
    x = points[tets]                                                   # (m, 4, 3)
    J = np.transpose(x[:, 1:] - x[:, :1], (0, 2, 1))                   # columns x_c - x_0
    det = np.linalg.det(J)
    edges = x[:, [1, 2, 3, 2, 3, 3]] - x[:, [0, 0, 0, 1, 1, 2]]
    longest = np.sqrt(np.max(np.einsum("mei,mei->me", edges, edges), axis=1))
    bad = np.abs(det) / 6.0 <= DEGENERATE_VOLUME_RTOL * longest**3
    if np.any(bad):
        raise InputError(f"tet mesh has {int(bad.sum())} degenerate tets (first: {int(np.argmax(bad))}); "
                         "remesh or repair it")
    inv = np.linalg.inv(J)                                              # rows = ∇λ_1..3
    grads = np.empty((tets.shape[0], 4, 3))
    grads[:, 1:] = inv
    grads[:, 0] = -inv.sum(axis=1)
    return grads, np.abs(det) / 6.0


def tet_cotangent_laplacian(points: np.ndarray, tets: np.ndarray) -> sp.csr_matrix:
    """Cotangent Laplacian (n, n) of a tet mesh: the P1 stiffness ``L_ij = ∫ ∇λ_i · ∇λ_j dV``.

    Symmetric positive semi-definite (constants in its null space), units of length; off-diagonal
    ``L_ij = -(1/6) Σ l_kl cot θ_kl`` over the tets around edge ij (l_kl, θ_kl: length and dihedral
    angle of the opposite edge), the form of the 3D cotangent formula.
    """
    points, tets = _mesh(points, tets)
    grads, vol = barycentric_gradients(points, tets)
    local = vol[:, None, None] * np.einsum("mai,mbi->mab", grads, grads)
    rows = np.repeat(tets, 4, axis=1).ravel()
    cols = np.tile(tets, (1, 4)).ravel()
    n = points.shape[0]
    return sp.csr_matrix((local.ravel(), (rows, cols)), shape=(n, n))


def vertex_volumes(tets: np.ndarray, volumes: np.ndarray, n: int) -> np.ndarray:
    """Lumped volume (n,) of each vertex: a quarter of each tet around it (length³)."""
    return np.bincount(np.asarray(tets).ravel(), weights=np.repeat(np.asarray(volumes) / 4.0, 4), minlength=n)


def vertex_to_tet_average(tets: np.ndarray, n: int) -> sp.csr_matrix:
    """Sparse (m, n) operator taking per-vertex values to their mean over each tet's 4 vertices."""
    tets = np.asarray(tets, dtype=np.int64)
    m = tets.shape[0]
    return sp.csr_matrix((np.full(4 * m, 0.25), (np.repeat(np.arange(m), 4), tets.ravel())), shape=(m, n))


def interior_face_pairs(tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of tets that share a face.

    Returns
    -------
    pairs : (p, 2) int64
        The two tets of each interior face, smaller index first.
    faces : (p, 3) int64
        The shared face's vertices (sorted).

    Raises
    ------
    InputError
        If a face is shared by more than two tets.
    """
    tets = np.asarray(tets, dtype=np.int64)
    keys = np.sort(tets[:, _TET_FACES].reshape(-1, 3), axis=1)         # face f of tet t at 4t+f
    order = np.lexsort(keys.T[::-1])
    sk = keys[order]
    same = np.all(sk[1:] == sk[:-1], axis=1)
    if np.any(same[1:] & same[:-1]):
        raise InputError("tet mesh is non-manifold: a face is shared by more than two tets; repair the mesh")
    first = np.flatnonzero(same)
    pairs = np.column_stack([order[first] // 4, order[first + 1] // 4])
    return np.sort(pairs, axis=1), sk[first]


# --------------------------------------------------------------------------------------------
# stress tensors and their frames


def stress_tensors(stress: np.ndarray, m: int | None = None) -> np.ndarray:
    """Stress tensors (m, 3, 3) from (m, 3, 3), Voigt (m, 6) ``[xx, yy, zz, yz, xz, xy]``, or per
    quadrature point (m, q, 6) as ``fem.tet.tet_stresses`` returns (averaged over q: the centroid
    value for the linear stress of P2 tets and the symmetric 4-point rule)."""
    s = np.asarray(stress, dtype=np.float64)
    if s.ndim == 3 and s.shape[1:] == (3, 3):
        T = s
    elif s.ndim == 2 and s.shape[1] == 6:
        T = voigt_to_tensor(s)
    elif s.ndim == 3 and s.shape[2] == 6:
        T = voigt_to_tensor(s.mean(axis=1))
    else:
        raise InputError(f"stress must have shape (m, 3, 3), (m, 6) or (m, q, 6), got {s.shape}")
    if m is not None and T.shape[0] != m:
        raise InputError(f"stress has {T.shape[0]} tensors but the mesh has {m} tets")
    if not np.all(np.isfinite(T)):
        raise InputError("stress has non-finite entries")
    return 0.5 * (T + np.transpose(T, (0, 2, 1)))


def _sorted_by_magnitude(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|eigenvalues| (m, 3), descending, and eigenvectors (m, 3, 3) (column k for value k)."""
    w, Q = np.linalg.eigh(T)
    mag = np.abs(w)
    order = np.argsort(-mag, axis=1, kind="stable")
    mag = np.take_along_axis(mag, order, axis=1)
    Q = np.take_along_axis(Q, order[:, None, :], axis=2)
    return mag, Q


def principal_frames(stress: np.ndarray) -> np.ndarray:
    """Raw eigenvector frames (m, 3, 3): columns r1, r2, r3 along the principal stresses ordered by
    decreasing |σ|, made right-handed (r3 = r1 × r2): the naive frame field of paper 004 §4.2."""
    T = stress_tensors(stress)
    _, Q = _sorted_by_magnitude(T)
    Q = Q.copy()
    Q[:, :, 2] = np.cross(Q[:, :, 0], Q[:, :, 1])
    return Q


def separated_tets(stress: np.ndarray, separation: float = SEPARATION_RTOL) -> np.ndarray:
    """(m,) bool: tets whose largest |principal stress| is well separated from the next one,
    ``(|σ|₁ - |σ|₂) / |σ|₁ >= separation``, and above ZERO_STRESS_RTOL of the mesh's largest."""
    mag, _ = _sorted_by_magnitude(stress_tensors(stress))
    top = mag[:, 0]
    live = top > ZERO_STRESS_RTOL * max(float(top.max()), np.finfo(float).tiny)
    gap = np.zeros_like(top)
    gap[live] = (top[live] - mag[live, 1]) / top[live]
    return live & (gap >= separation)


def stress_metric(stress: np.ndarray, eigenvalue_range: tuple[float, float] = EIGENVALUE_RANGE) -> np.ndarray:
    """σ₊ of eq. 1 (m, 3, 3): the tensors with |eigenvalues|, mapped by one affine map over the mesh
    onto ``eigenvalue_range`` (positive definite; same eigenvectors, order and multiplicities)."""
    lo, hi = eigenvalue_range
    if not 0.0 < lo <= hi:
        raise InputError(f"eigenvalue_range must satisfy 0 < low <= high, got {eigenvalue_range}")
    T = stress_tensors(stress)
    w, Q = np.linalg.eigh(T)
    mag = np.abs(w)
    span = float(mag.max() - mag.min())
    scaled = np.full_like(mag, lo) if span == 0.0 else lo + (hi - lo) * (mag - mag.min()) / span
    return np.einsum("mij,mj,mkj->mik", Q, scaled, Q)


# --------------------------------------------------------------------------------------------
# energy


class FrameEnergy:
    """E_α(ω) of paper 004 eq. 4 on one mesh and stress field, with its exact gradient.

    Parameters
    ----------
    points : (n, 3) float64
    tets : (m, 4) int64
    stress : (m, 3, 3), (m, 6) Voigt or (m, q, 6)
        Stress per tet (any consistent unit; only its eigen-structure and relative size matter).
    eigenvalue_range : (2,) float
        Range of the rescaled |eigenvalues| of σ₊ (module docstring).

    Attributes
    ----------
    metric : (m, 3, 3) σ₊ per tet.  average : (m, n) vertex-to-tet mean.  smoothing : (n, n)
    the matrix H of E_smooth = ½ Σ_c ω_cᵀ H ω_c, H = L/ℓ + diag(V_v/V).
    """

    def __init__(self, points, tets, stress, eigenvalue_range=EIGENVALUE_RANGE):
        points, tets = _mesh(points, tets)
        self.n, self.m = points.shape[0], tets.shape[0]
        self.metric = np.ascontiguousarray(stress_metric(stress_tensors(stress, self.m), eigenvalue_range))
        grads, vol = barycentric_gradients(points, tets)
        total = float(vol.sum())
        length = total ** (1.0 / 3.0)
        local = vol[:, None, None] * np.einsum("mai,mbi->mab", grads, grads) / length
        rows = np.repeat(tets, 4, axis=1).ravel()
        cols = np.tile(tets, (1, 4)).ravel()
        H = sp.csr_matrix((local.ravel(), (rows, cols)), shape=(self.n, self.n))
        self.smoothing = (H + sp.diags(vertex_volumes(tets, vol, self.n) / total)).tocsr()
        self.average = vertex_to_tet_average(tets, self.n)
        self.average_t = self.average.T.tocsr()
        self.volumes = vol

    def frames(self, omega: np.ndarray) -> np.ndarray:
        """Per-tet frames (m, 3, 3) = exp([ω̄]×), ω̄ the mean of the 4 vertex vectors of ω (n, 3)."""
        return rotation_matrices(self.average @ np.asarray(omega, dtype=np.float64).reshape(self.n, 3))

    def _columns(self, wbar: np.ndarray):
        """r2, r3 of exp([ω̄]×) and the pieces their derivatives need, from ω̄ (m, 3)."""
        a, b, da, db = _rodrigues_coefficients(np.sqrt(np.einsum("mi,mi->m", wbar, wbar)))
        out = []
        for j in (1, 2):
            we = _cross_basis(wbar, j)                                  # ω × e_j
            wwe = _cross(wbar, we)                                      # ω × (ω × e_j)
            r = a[:, None] * we + b[:, None] * wwe
            r[:, j] += 1.0
            out.append((r, we, wwe))
        return (a, b, da, db), out

    def data(self, omega: np.ndarray) -> float:
        """Data term Σ_t ‖r2‖_σ₊ + ‖r3‖_σ₊ (eq. 2), dimensionless."""
        wbar = self.average @ np.asarray(omega, dtype=np.float64).reshape(self.n, 3)
        _, cols = self._columns(wbar)
        return float(sum(np.sqrt(np.einsum("mi,mij,mj->m", r, self.metric, r)).sum() for r, _, _ in cols))

    def smoothness(self, omega: np.ndarray) -> float:
        """E_smooth (eq. 3, normalised as in the module docstring), dimensionless."""
        w = np.asarray(omega, dtype=np.float64).reshape(self.n, 3)
        return 0.5 * float(np.sum(w * (self.smoothing @ w)))

    def value_and_gradient(self, omega: np.ndarray, alpha: float) -> tuple[float, float, float, np.ndarray]:
        """E_α, its data and smoothness parts, and ∂E_α/∂ω (n, 3) (exact), for ω (n, 3) or (3n,).

        The per-tet data term and its gradient come from one fused numba pass over the tets
        (:func:`_data_kernel`, ~7x faster than the numpy form of :meth:`value_and_gradient_numpy`,
        which it is tested against); the smoothness part is one sparse product H ω.
        """
        w = np.asarray(omega, dtype=np.float64).reshape(self.n, 3)
        wbar = np.ascontiguousarray(self.average @ w)
        g = np.empty_like(wbar)
        data = float(_data_kernel(wbar, self.metric, SERIES_ANGLE, g))
        Hw = self.smoothing @ w
        smooth = 0.5 * float(np.sum(w * Hw))
        grad = self.average_t @ g + alpha * Hw
        return data + alpha * smooth, data, smooth, grad

    def value_and_gradient_numpy(self, omega: np.ndarray, alpha: float) -> tuple[float, float, float, np.ndarray]:
        """:meth:`value_and_gradient` in vectorized numpy (the reference the kernel is checked against).

        Per tet and column j in (2, 3): with u = σ₊ r_j / ‖r_j‖_σ₊ = ∂‖r_j‖_σ₊/∂r_j, the chain rule
        through :func:`rotation_matrices`' derivative contracts to (e_j: basis vector, W = [ω̄]×)

            g = a e_j × u + b ((ω̄ × e_j) × u - e_j × (ω̄ × u)) + (a' u·(ω̄ × e_j) + b' u·W²e_j) ω̄,

        summed over j, then spread to the vertices by the transpose of the vertex-to-tet mean.
        """
        w = np.asarray(omega, dtype=np.float64).reshape(self.n, 3)
        wbar = self.average @ w
        (a, b, da, db), cols = self._columns(wbar)
        data = 0.0
        g = np.zeros_like(wbar)
        for j, (r, we, wwe) in zip((1, 2), cols):
            s = np.einsum("mij,mj->mi", self.metric, r)
            norm = np.sqrt(np.einsum("mi,mi->m", r, s))
            data += float(norm.sum())
            u = s / norm[:, None]
            eu = _cross_basis(u, j)                                     # u × e_j = -(e_j × u)
            g -= a[:, None] * eu
            g += b[:, None] * (_cross(we, u) + _cross_basis(_cross(wbar, u), j))
            g += (da * np.einsum("mi,mi->m", u, we) + db * np.einsum("mi,mi->m", u, wwe))[:, None] * wbar
        Hw = self.smoothing @ w
        smooth = 0.5 * float(np.sum(w * Hw))
        grad = self.average_t @ g + alpha * Hw
        return data + alpha * smooth, data, smooth, grad


@njit(cache=True, inline="always")
def _cross_e(x0, x1, x2, j):
    """x × e_j for j = 1 (e_y) or 2 (e_z)."""
    if j == 1:
        return -x2, 0.0, x0
    return x1, -x0, 0.0


@njit(cache=True, fastmath=False, error_model="numpy")
def _data_kernel(wbar, metric, series_angle, grad):
    """Σ_t ‖r2‖_σ₊ + ‖r3‖_σ₊ for ω̄ (m, 3), σ₊ (m, 3, 3); writes its gradient w.r.t. ω̄ to grad (m, 3).

    Scalar form of :meth:`FrameEnergy.value_and_gradient_numpy` (same formulas, per tet). Serial:
    ~1 ms per 15k tets, and on a shared 2-core machine a parallel loop lost more to thread
    waiting (15 ms) than it gained.
    """
    m = wbar.shape[0]
    total = 0.0
    for t in range(m):
        w0, w1, w2 = wbar[t, 0], wbar[t, 1], wbar[t, 2]
        t2 = w0 * w0 + w1 * w1 + w2 * w2
        th = np.sqrt(t2)
        if th < series_angle:
            a = 1.0 + t2 * (-1.0 / 6.0 + t2 * (1.0 / 120.0 - t2 / 5040.0))
            b = 0.5 + t2 * (-1.0 / 24.0 + t2 * (1.0 / 720.0 - t2 / 40320.0))
            da = -1.0 / 3.0 + t2 * (1.0 / 30.0 + t2 * (-1.0 / 840.0 + t2 / 45360.0))
            db = -1.0 / 12.0 + t2 * (1.0 / 180.0 + t2 * (-1.0 / 6720.0 + t2 / 453600.0))
        else:
            sn, cs = np.sin(th), np.cos(th)
            a = sn / th
            b = (1.0 - cs) / t2
            da = (th * cs - sn) / (t2 * th)
            db = (th * sn - 2.0 * (1.0 - cs)) / (t2 * t2)
        S = metric[t]
        g0 = 0.0
        g1 = 0.0
        g2 = 0.0
        e_sum = 0.0
        for j in range(1, 3):
            we0, we1, we2 = _cross_e(w0, w1, w2, j)                    # ω × e_j
            wwe0 = w1 * we2 - w2 * we1                                 # ω × (ω × e_j)
            wwe1 = w2 * we0 - w0 * we2
            wwe2 = w0 * we1 - w1 * we0
            r0 = a * we0 + b * wwe0
            r1 = a * we1 + b * wwe1 + (1.0 if j == 1 else 0.0)
            r2 = a * we2 + b * wwe2 + (1.0 if j == 2 else 0.0)
            s0 = S[0, 0] * r0 + S[0, 1] * r1 + S[0, 2] * r2
            s1 = S[1, 0] * r0 + S[1, 1] * r1 + S[1, 2] * r2
            s2 = S[2, 0] * r0 + S[2, 1] * r1 + S[2, 2] * r2
            nrm = np.sqrt(r0 * s0 + r1 * s1 + r2 * s2)
            e_sum += nrm
            u0, u1, u2 = s0 / nrm, s1 / nrm, s2 / nrm
            ue0, ue1, ue2 = _cross_e(u0, u1, u2, j)                    # u × e_j
            wue0, wue1, wue2 = _cross_e(w1 * u2 - w2 * u1, w2 * u0 - w0 * u2, w0 * u1 - w1 * u0, j)
            radial = da * (u0 * we0 + u1 * we1 + u2 * we2) + db * (u0 * wwe0 + u1 * wwe1 + u2 * wwe2)
            g0 += -a * ue0 + b * (we1 * u2 - we2 * u1 + wue0) + radial * w0
            g1 += -a * ue1 + b * (we2 * u0 - we0 * u2 + wue1) + radial * w1
            g2 += -a * ue2 + b * (we0 * u1 - we1 * u0 + wue2) + radial * w2
        grad[t, 0] = g0
        grad[t, 1] = g1
        grad[t, 2] = g2
        total += e_sum
    return total


def _cross(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Row-wise x × y of (m, 3) arrays."""
    return np.column_stack([x[:, 1] * y[:, 2] - x[:, 2] * y[:, 1], x[:, 2] * y[:, 0] - x[:, 0] * y[:, 2],
                            x[:, 0] * y[:, 1] - x[:, 1] * y[:, 0]])


def _cross_basis(x: np.ndarray, j: int) -> np.ndarray:
    """Row-wise x × e_j of an (m, 3) array."""
    out = np.zeros_like(x)
    k, i = (j + 1) % 3, (j + 2) % 3
    out[:, k] = x[:, i]
    out[:, i] = -x[:, k]
    return out


# --------------------------------------------------------------------------------------------
# fit


@dataclass
class FrameField:
    """A fitted frame field (paper 004 §4.2).

    Attributes
    ----------
    omega : (n, 3) float64
        Rotation vector per vertex (rad).
    frames : (m, 3, 3) float64
        Rotation per tet, columns r1 (principal stress of largest |σ|), r2, r3.
    data_energy, smooth_energy, alphas : (rounds,) float64
        Data term (eq. 2 summed), E_smooth and α after each round of Algorithm 1.
    iterations : int
        L-BFGS iterations over all rounds.
    evaluations : int
        Energy and gradient evaluations over all rounds.
    time_s : float
        Wall time of the fit (s).
    rounds : int
        Rounds of Algorithm 1 run (``len(alphas)``).
    """

    omega: np.ndarray
    frames: np.ndarray
    data_energy: np.ndarray
    smooth_energy: np.ndarray
    alphas: np.ndarray
    iterations: int
    evaluations: int
    time_s: float
    rounds: int = field(init=False)

    def __post_init__(self):
        self.rounds = len(self.alphas)


def fit_frame_field(points: np.ndarray, tets: np.ndarray, stress: np.ndarray, *, alpha0: float | None = None,
                    rounds: int = DEFAULT_ROUNDS, omega0: np.ndarray | None = None,
                    eigenvalue_range: tuple[float, float] = EIGENVALUE_RANGE, optimizer: str = "lbfgs",
                    progress=None) -> FrameField:
    """Stress-aligned frame field by Algorithm 1 of paper 004: L-BFGS on E_α (eq. 4-5), α ← (2/3) α.

    Parameters
    ----------
    points : (n, 3) float64
    tets : (m, 4) int64
    stress : (m, 3, 3), (m, 6) Voigt ``[xx, yy, zz, yz, xz, xy]`` or (m, q, 6)
        Cauchy stress per tet (Pa or any unit).
    alpha0 : float, optional
        First smoothness weight; default ALPHA0_PER_TET |T| (Algorithm 1).
    rounds : int
        Most rounds; fewer when a round lowers the data term by less than DATA_STALL_RTOL of it.
    omega0 : (n, 3) float64, optional
        Start (rad); default 0, the identity frame everywhere (Algorithm 1).
    eigenvalue_range : (2,) float
        Range of σ₊'s rescaled eigenvalues.
    optimizer : {"lbfgs", "scipy"}
        L-BFGS of this module or scipy's L-BFGS-B (see LBFGS_MAX_ITERATIONS).
    progress : callable(str), optional
        Called with a one-line message after each round.

    Returns
    -------
    FrameField
    """
    t0 = time.perf_counter()
    if rounds < 1:
        raise InputError(f"rounds must be at least 1, got {rounds}")
    if optimizer not in ("lbfgs", "scipy"):
        raise InputError(f"optimizer must be 'lbfgs' or 'scipy', got {optimizer!r}")
    energy = FrameEnergy(points, tets, stress, eigenvalue_range)
    n, m = energy.n, energy.m
    alpha = ALPHA0_PER_TET * m if alpha0 is None else float(alpha0)
    if not alpha > 0:
        raise InputError(f"alpha0 must be positive, got {alpha0}")
    if omega0 is None:
        w = np.zeros(3 * n)
    else:
        w = np.asarray(omega0, dtype=np.float64).reshape(-1)
        if w.shape != (3 * n,):
            raise InputError(f"omega0 must have shape ({n}, 3), got {np.shape(omega0)}")
    data_hist, smooth_hist, alpha_hist = [], [], []
    iterations = evaluations = 0
    previous = energy.data(w)
    for r in range(rounds):
        def fun(x, a=alpha):
            e, _, _, g = energy.value_and_gradient(x, a)
            return e, g.ravel()

        if optimizer == "scipy":
            res = minimize(fun, w, jac=True, method="L-BFGS-B",
                           options={"maxiter": LBFGS_MAX_ITERATIONS, "maxcor": LBFGS_MEMORY,
                                    "ftol": LBFGS_FTOL, "gtol": LBFGS_GTOL})
        else:
            res = _lbfgs(fun, w, LBFGS_MAX_ITERATIONS, LBFGS_MEMORY, LBFGS_FTOL, LBFGS_GTOL)
        w = res.x
        iterations += int(res.nit)
        evaluations += int(res.nfev)
        data, smooth = energy.data(w), energy.smoothness(w)
        data_hist.append(data)
        smooth_hist.append(smooth)
        alpha_hist.append(alpha)
        msg = (f"frame field round {r + 1}/{rounds}: alpha {alpha:.3g}, data {data:.6g}, "
               f"smooth {smooth:.4g}, {res.nit} it")
        logger.debug(msg)
        if progress is not None:
            progress(msg)
        if previous - data < DATA_STALL_RTOL * abs(previous):
            break
        previous = data
        alpha *= ALPHA_DECAY
    omega = w.reshape(n, 3)
    return FrameField(omega=omega, frames=energy.frames(omega), data_energy=np.array(data_hist),
                      smooth_energy=np.array(smooth_hist), alphas=np.array(alpha_hist), iterations=iterations,
                      evaluations=evaluations, time_s=time.perf_counter() - t0)


@dataclass
class _LBFGSResult:
    x: np.ndarray
    fun: float
    nit: int
    nfev: int


def _lbfgs(fun, x0: np.ndarray, max_iterations: int, memory: int, ftol: float, gtol: float) -> _LBFGSResult:
    """Minimise ``fun(x) -> (f, g)`` by L-BFGS (two-loop recursion, Nocedal & Wright Alg. 7.4)
    with a backtracking Armijo line search from the unit step.

    Stops like scipy's L-BFGS-B: when an iteration lowers f by at most ``ftol * max(|f|, 1)``, when
    ``max |g| <= gtol``, after ``max_iterations`` iterations, or when the line search fails.
    Pairs with sᵀy <= 0 are skipped, which keeps the implied Hessian positive definite. The
    recursion and the dot products run in serial numba (:func:`_two_loop`, :func:`_dot`): BLAS
    dot products of 1e4 entries cost ~1 ms each on the loaded 2-core machine (thread waits).
    """
    x = np.array(x0, dtype=np.float64).ravel()
    N = x.size
    f, g = fun(x)
    nfev = 1
    S = np.empty((memory, N))
    Y = np.empty((memory, N))
    rho = np.empty(memory)
    count = newest = 0
    it = 0
    while it < max_iterations and np.abs(g).max() > gtol:
        d = _two_loop(S, Y, rho, count, newest, g)
        slope = _dot(g, d)
        if not slope < 0:                                              # not a descent direction: restart
            count = 0
            d = _two_loop(S, Y, rho, count, newest, g)
            slope = _dot(g, d)
        step = 1.0
        for _ in range(MAX_BACKTRACKS):
            x_new = x + step * d
            f_new, g_new = fun(x_new)
            nfev += 1
            if f_new <= f + ARMIJO_C1 * step * slope:
                break
            step *= 0.5
        else:
            break
        it += 1
        s_k, y_k = x_new - x, g_new - g
        sy = _dot(s_k, y_k)
        if sy > 1e-12 * _dot(y_k, y_k):
            newest = (newest + 1) % memory if count else 0
            S[newest], Y[newest], rho[newest] = s_k, y_k, 1.0 / sy
            count = min(count + 1, memory)
        decrease = f - f_new
        x, f, g = x_new, f_new, g_new
        if decrease <= ftol * max(abs(f), 1.0):
            break
    return _LBFGSResult(x=x, fun=float(f), nit=it, nfev=nfev)


@njit(cache=True)
def _dot(a, b):
    """a · b of two 1-D arrays (serial)."""
    total = 0.0
    for i in range(a.size):
        total += a[i] * b[i]
    return total


@njit(cache=True)
def _two_loop(S, Y, rho, count, newest, g):
    """L-BFGS direction -H g from the ``count`` pairs in the ring buffers S, Y (memory, N), the
    newest at row ``newest``; H₀ = (sᵀy / yᵀy) I of the newest pair, or I / max(|g|, 1) without one
    (first step no longer than 1)."""
    memory, N = S.shape
    q = g.copy()
    alpha = np.empty(memory)
    for c in range(count):
        r = (newest - c) % memory
        a = rho[r] * _dot(S[r], q)
        alpha[r] = a
        for i in range(N):
            q[i] -= a * Y[r, i]
    if count:
        yy = _dot(Y[newest], Y[newest])
        q *= 1.0 / (rho[newest] * yy)
    else:
        q /= max(np.sqrt(_dot(g, g)), 1.0)
    for c in range(count - 1, -1, -1):
        r = (newest - c) % memory
        beta = rho[r] * _dot(Y[r], q)
        for i in range(N):
            q[i] += (alpha[r] - beta) * S[r, i]
    return -q


# --------------------------------------------------------------------------------------------
# measures


def frame_alignment_deg(frames: np.ndarray, stress: np.ndarray, volumes: np.ndarray, separated_only: bool = True,
                        separation: float = SEPARATION_RTOL) -> float:
    """Volume-weighted mean angle (degrees) between r1 and the principal stress direction of largest |σ|.

    Parameters
    ----------
    frames : (m, 3, 3) float64
        Columns r1, r2, r3 per tet.
    stress : (m, 3, 3), (m, 6) or (m, q, 6)
    volumes : (m,) float64
        Tet volumes (weights).
    separated_only : bool
        Average only over tets where the eigenvalues are well separated (:func:`separated_tets`:
        ``(|σ|₁ - |σ|₂) / |σ|₁ >= separation``, |σ|₁ >= |σ|₂ the two largest |principal stresses|);
        elsewhere the direction is not defined by the stress. The angle ignores sign (0..90°).

    Raises
    ------
    InputError
        If no tet qualifies.
    """
    frames = np.asarray(frames, dtype=np.float64)
    T = stress_tensors(stress, frames.shape[0])
    _, Q = _sorted_by_magnitude(T)
    cos = np.abs(np.einsum("mi,mi->m", frames[:, :, 0], Q[:, :, 0]))
    angle = np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))
    keep = separated_tets(T, separation) if separated_only else np.ones(len(angle), bool)
    weights = np.asarray(volumes, dtype=np.float64)[keep]
    if weights.sum() <= 0:
        raise InputError(f"no tet has well-separated principal stresses (separation {separation})")
    return float(np.sum(angle[keep] * weights) / weights.sum())


def frame_dirichlet_energy(points: np.ndarray, tets: np.ndarray, frames: np.ndarray) -> float:
    """Dirichlet energy of a per-tet frame field modulo the cube's 24 rotations (length units).

    Over every pair (a, b) of tets sharing a face f: ``w_f min_S ‖R_a - R_b S‖²_F`` summed, S over
    :func:`cube_rotations` (best match per pair, so flipped or permuted eigenvectors cost nothing)
    and ``w_f = area_f / |c_a - c_b|`` (two-point flux across the face between centroids c), the
    finite-volume form of ∫ |∇R|² dV. ``‖R_a - R_b S‖² = 6 - 2 tr(R_aᵀ R_b S)``.
    """
    points, tets = _mesh(points, tets)
    frames = np.asarray(frames, dtype=np.float64)
    if frames.shape != (tets.shape[0], 3, 3):
        raise InputError(f"frames must have shape ({tets.shape[0]}, 3, 3), got {frames.shape}")
    pairs, faces = interior_face_pairs(tets)
    if len(pairs) == 0:
        return 0.0
    M = np.einsum("pki,pkj->pij", frames[pairs[:, 0]], frames[pairs[:, 1]])   # R_aᵀ R_b
    best = np.max(np.einsum("pij,sji->ps", M, cube_rotations()), axis=1)     # max_S tr(M S)
    x = points[faces]
    area = 0.5 * np.linalg.norm(np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), axis=1)
    cent = points[tets].mean(axis=1)
    dist = np.linalg.norm(cent[pairs[:, 0]] - cent[pairs[:, 1]], axis=1)
    return float(np.sum(area / dist * np.maximum(6.0 - 2.0 * best, 0.0)))


#: Issue 26 item 6: a principal direction is defined where its signed eigenvalue is at least this
#: fraction of the largest |σ| away from the other two (uniaxial stress defines one direction,
#: torsion's +τ, 0, -τ all three).
MEMBER_SEPARATION_RTOL = 0.2

#: Points per member where the stress direction is compared (at 1/4, 1/2, 3/4 of its length).
MEMBER_SAMPLES = 3

#: The six permutations of three frame columns (rows: family i -> principal direction perm[i]).
_PERMUTATIONS = np.array([[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]])


def matched_principal_directions(stress: np.ndarray, frames: np.ndarray, separation: float = MEMBER_SEPARATION_RTOL
                                 ) -> tuple[np.ndarray, np.ndarray]:
    """The principal stress directions of each tet matched to its frame columns (issue 26 item 6).

    The eigenvectors of the stress, each with its signed eigenvalue (torsion's tension and
    compression directions, equal in magnitude, stay apart), are assigned to r1, r2, r3 by the
    permutation of largest sum of cos^2 (the assignment the frame field of paper 004 §4.2 made) and
    signed like them. Returns ``Q`` (m, 3, 3), column i the direction matched to r_i, and
    ``defined`` (m, 3) bool: its eigenvalue is at least ``separation`` x the tet's largest |σ| away
    from the other two (uniaxial stress defines one direction, torsion's +τ, 0, -τ all three).
    """
    T = stress_tensors(stress)
    R = np.asarray(frames, dtype=np.float64)
    w, Q = np.linalg.eigh(T)                                         # signed order
    cos2 = np.einsum("mai,mak->mik", R, Q) ** 2                      # (m, frame i, direction k)
    perm = _PERMUTATIONS[np.argmax(cos2[:, np.arange(3)[:, None], _PERMUTATIONS.T].sum(axis=1), axis=1)]
    Qm = np.take_along_axis(Q, perm[:, None, :], axis=2)
    Qm = Qm * np.sign(np.einsum("mai,mai->mi", Qm, R) + 1e-300)[:, None, :]
    lam = np.take_along_axis(w, perm, axis=1)                        # (m, 3): eigenvalue matched to r_i
    gap = np.min(np.where(np.eye(3, dtype=bool)[None], np.inf, np.abs(lam[:, :, None] - lam[:, None, :])), axis=2)
    defined = gap >= separation * np.maximum(np.abs(w).max(axis=1), np.finfo(float).tiny)[:, None]
    return Qm, defined


def member_stress_alignment(nodes: np.ndarray, edges: np.ndarray, family: np.ndarray, forces: np.ndarray,
                            points: np.ndarray, tets: np.ndarray, stress: np.ndarray, frames: np.ndarray,
                            separation: float = MEMBER_SEPARATION_RTOL) -> dict:
    """Angle between each truss member and the principal stress direction of its family (issue 26
    item 6), weighted by the member's axial force.

    At :data:`MEMBER_SAMPLES` points along each member the tet containing it gives the solid's
    stress; its principal directions, each with its signed eigenvalue (so that torsion's tension and
    compression directions, equal in magnitude, stay apart), are matched to the tet's frame columns
    r1, r2, r3 by the permutation of largest sum of cos^2 (the assignment the frame field of paper 004
    §4.2 made), and a member of family i is compared with the direction matched to r_i. A sample
    counts only where that direction is defined: its eigenvalue at least ``separation`` x the
    largest |σ| from the other two. Angles are between lines (0-90 degrees).

    Parameters
    ----------
    nodes : (k, 3) float64, mesh units;  edges : (e, 2) int64;  family : (e,) int64
        Members and the coordinate that varies along each (0, 1, 2; others -- boundary and feature
        members -- are left out).
    forces : (e,) float64
        Axial force of each member (N); the weight is |force| x length.
    points : (n, 3), tets : (m, 4)
        The analysed solid (mesh units), with ``stress`` (m, 6), (m, q, 6) or (m, 3, 3) and the
        ``frames`` (m, 3, 3) the truss was built from (columns r1, r2, r3).

    Returns
    -------
    dict
        ``mean_deg`` (over the three families), ``families``: per family ``{"mean_deg",
        "members", "coverage"}`` (coverage: the share of its weight at samples where the direction is
        defined), ``separation``.
    """
    nodes = np.asarray(nodes, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    family = np.asarray(family, dtype=np.int64)
    T = stress_tensors(stress, np.asarray(tets).shape[0])
    frames = np.asarray(frames, dtype=np.float64)
    inner = np.flatnonzero((family >= 0) & (family <= 2))
    a, b = nodes[edges[inner, 0]], nodes[edges[inner, 1]]
    d = b - a
    length = np.linalg.norm(d, axis=1)
    d = d / np.maximum(length, np.finfo(float).tiny)[:, None]
    t = (np.arange(MEMBER_SAMPLES) + 0.5) / MEMBER_SAMPLES
    X = (a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]).reshape(-1, 3)
    tet = locate_in_tets(points, tets, X)[0].reshape(len(inner), MEMBER_SAMPLES)
    Qm, defined_all = matched_principal_directions(T, frames, separation)
    fam = family[inner]
    q = Qm[tet, :, fam[:, None]]                                     # (e', s, 3)
    defined = defined_all[tet, fam[:, None]]                         # (e', s)
    cos = np.abs(np.einsum("ei,esi->es", d, q))
    sin = np.linalg.norm(np.cross(d[:, None, :], q), axis=2)
    angle = np.degrees(np.arctan2(sin, cos))
    weight = (np.abs(np.asarray(forces, dtype=np.float64)[inner]) * length)[:, None] * np.ones(MEMBER_SAMPLES)
    out = {"families": {}, "separation": float(separation)}
    means = []
    for i in range(3):
        sel = fam == i
        w_all = weight[sel].sum()
        w_def = (weight[sel] * defined[sel]).sum()
        mean = float((weight[sel] * defined[sel] * angle[sel]).sum() / w_def) if w_def > 0 else None
        out["families"][str(i + 1)] = {"mean_deg": mean, "members": int(sel.sum()),
                                       "coverage": float(w_def / w_all) if w_all > 0 else 0.0}
        if mean is not None:
            means.append((mean, w_def))
    out["mean_deg"] = (float(sum(m * w for m, w in means) / sum(w for _, w in means)) if means else None)
    return out


def frame_integrability(points: np.ndarray, tets: np.ndarray, frames: np.ndarray, volumes: np.ndarray,
                        spacing: float, mask: np.ndarray | None = None) -> list[float | None]:
    """Per frame column i, the volume-weighted mean of |r_i . curl r_i| x ``spacing`` (issue 26 item 6).

    A unit line field n is locally the normal of a family of surfaces -- the gradient direction of
    some φ, as eq. 6 asks of ∇φ_i -- only where n . curl n = 0 (Frobenius); the product with the
    member spacing is the angle (radians) by which the field twists over one cell, the least misfit
    a gradient of one coordinate can leave. The field is made a line field at the vertices (the
    leading eigenvector of the volume-weighted sum of r r^T of the tets around each), signed per
    tet like the tet's own column, and differentiated as P1; shapes: frames (m, 3, 3), volumes (m,).
    ``mask`` (m, 3) bool, optional: average column i only over the tets where it is set (e.g. where
    a principal direction is defined, :func:`matched_principal_directions`); None where none is.
    """
    points, tets = _mesh(points, tets)
    frames = np.asarray(frames, dtype=np.float64)
    volumes = np.asarray(volumes, dtype=np.float64)
    grads, _ = barycentric_gradients(points, tets)                 # (m, 4, 3)
    n = len(points)
    out = []
    for i in range(3):
        r = frames[:, :, i]
        outer = volumes[:, None, None] * r[:, :, None] * r[:, None, :]
        M = np.zeros((n, 3, 3))
        np.add.at(M, tets.ravel(), np.repeat(outer, 4, axis=0))
        _, vec = np.linalg.eigh(M)
        v = vec[:, :, 2][tets]                                       # (m, 4, 3)
        v = v * np.sign(np.einsum("mcj,mj->mc", v, r) + 1e-300)[:, :, None]
        J = np.einsum("mcj,mck->mjk", v, grads)                      # J[m, j, k] = d v_j / d x_k
        curl = np.stack([J[:, 2, 1] - J[:, 1, 2], J[:, 0, 2] - J[:, 2, 0], J[:, 1, 0] - J[:, 0, 1]], axis=1)
        twist = np.abs(np.einsum("mj,mj->m", r, curl)) * spacing
        w = volumes if mask is None else volumes * np.asarray(mask)[:, i]
        out.append(float(np.sum(twist * w) / w.sum()) if w.sum() > 0 else None)
    return out
