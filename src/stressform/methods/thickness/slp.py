"""One linear program of the sequential linear programming scheme (paper 003 eqs. 8, 12, 13).

    min_dz   cost . dz
    s.t.     r + J dz <= 1                      linearized stress limits (one row per measure)
             lo_s <= L dz + l0 <= hi_s          thickness smoothness (cotangent Laplacian, slack zeta)
             lo <= dz <= hi                     thickness bounds intersected with the move limits

Solved with HiGHS (scipy's ``linprog(method="highs")``). Both constraint families are *elastic*:
a slack per row, priced far above any volume change, keeps the LP feasible when the linearization
cannot meet a limit within the move limits (or the start violates the smoothness), so the scheme
moves towards feasibility instead of stopping; the slacks are reported.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

#: Price of one unit of normalized stress violation, relative to the whole volume: the LP gives up
#: any amount of volume before it accepts 0.1 % of stress violation.
STRESS_SLACK_PRICE = 1e3
#: Price of one unit (of the reference thickness) of smoothness violation.
SMOOTH_SLACK_PRICE = 1e2


@dataclass
class LinearStep:
    """Solution of one LP: the step ``dz (n,)`` (variable units), the largest slacks used, the
    predicted objective and the time HiGHS took (s)."""

    dz: np.ndarray
    stress_slack: float
    smooth_slack: float
    predicted_change: float
    status: str
    seconds: float


def linear_step(cost: np.ndarray, J: np.ndarray, r: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                scale: float, L: sp.spmatrix | None = None, l0: np.ndarray | None = None,
                smooth_lo: np.ndarray | None = None, smooth_hi: np.ndarray | None = None) -> LinearStep:
    """Solve the step LP above.

    Parameters
    ----------
    cost : (n,) objective gradient (volume per unit variable), any positive scale.
    J : (k, n) Jacobian of the normalized stress measures ``r (k,)`` (limit 1).
    lo, hi : (n,) bounds of the step (variable units; lo <= 0 <= hi).
    scale : reference size of the variables (e.g. a typical thickness), for conditioning.
    L, l0, smooth_lo, smooth_hi : optional smoothness rows (s, n) with offsets (s,) and bounds.
    """
    t0 = time.perf_counter()
    n, k = len(cost), len(r)
    s = 0 if L is None else L.shape[0]
    # variables x = dz / scale, then slacks (k stress, s smoothness)
    c_obj = cost * scale
    c_obj = c_obj / max(np.abs(c_obj).sum(), 1e-300)
    c = np.concatenate([c_obj, np.full(k, STRESS_SLACK_PRICE), np.full(s, SMOOTH_SLACK_PRICE)])
    blocks, rhs = [], []
    if k:
        blocks.append(sp.hstack([sp.csr_matrix(J * scale), -sp.identity(k), sp.csr_matrix((k, s))]))
        rhs.append(1.0 - r)
    if s:
        # rows in length units divided by scale: L x - v <= (hi - l0) / scale, v in units of scale
        Ls = sp.csr_matrix(L)
        I_s = sp.identity(s)
        blocks.append(sp.hstack([Ls, sp.csr_matrix((s, k)), -I_s]))
        rhs.append((smooth_hi - l0) / scale)
        blocks.append(sp.hstack([-Ls, sp.csr_matrix((s, k)), -I_s]))
        rhs.append((l0 - smooth_lo) / scale)
    A_ub = sp.vstack(blocks, format="csr") if blocks else None
    b_ub = np.concatenate(rhs) if rhs else None
    bounds = np.column_stack([np.r_[lo / scale, np.zeros(k + s)], np.r_[hi / scale, np.full(k + s, np.inf)]])
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs")
    if res.x is None:  # cannot happen for an elastic LP with a feasible box; keep the design
        return LinearStep(np.zeros(n), np.inf, np.inf, 0.0, res.message, time.perf_counter() - t0)
    x = res.x
    dz = x[:n] * scale
    return LinearStep(dz, float(x[n:n + k].max(initial=0.0)), float(x[n + k:].max(initial=0.0)),
                      float(cost @ dz), "optimal" if res.status == 0 else res.message,
                      time.perf_counter() - t0)
