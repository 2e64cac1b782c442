"""One step of the method of moving asymptotes (Svanberg 1987) for many variables, few constraints.

Used where the variables are too many for the direct sensitivities of every stress point (vertex
mode, large transitional regions): the constraints are then a few aggregated stress measures, and
an LP would put almost every variable on a move limit (an LP vertex has at most as many free
variables as active rows), so SLP zig-zags. MMA's separable convex approximations

    g_i(x) ~ r_i + sum_j p_ij / (U_j - x_j) + q_ij / (x_j - L_j) - (the same at x^k)

with ``p_ij = (U_j - x_j^k)^2 max(dg_i/dx_j, 0)`` and ``q_ij = (x_j^k - L_j)^2 max(-dg_i/dx_j, 0)``
follow the 1/t-like growth of stress with thinning, and give interior steps. The subproblem is
solved in its dual (one variable per constraint, L-BFGS-B), with Svanberg's elastic variables
``y_i >= 0`` priced ``c y + y^2 / 2`` so that it is always feasible.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

#: Price of the elastic variables (per unit of normalized stress violation); the objective is
#: normalized to about 1.
ELASTIC_PRICE = 1e3
ASYMPTOTE_INIT, ASYMPTOTE_SHRINK, ASYMPTOTE_GROW = 0.5, 0.7, 1.2


class MMA:
    """State (asymptotes, last two iterates) of an MMA run over ``n`` bounded variables."""

    def __init__(self, x_min: np.ndarray, x_max: np.ndarray):
        self.x_min, self.x_max = np.asarray(x_min, float), np.asarray(x_max, float)
        self.prev: list[np.ndarray] = []
        self.low = self.upp = None

    def step(self, x: np.ndarray, cost: np.ndarray, r: np.ndarray, J: np.ndarray, move: np.ndarray
             ) -> tuple[np.ndarray, float]:
        """New iterate for ``min cost.x  s.t.  r + J (x' - x) <= 1`` (J exact at x), ``|x' - x| <= move``.

        Returns the new x and the largest elastic variable used (0 when the approximation is
        feasible)."""
        x = np.asarray(x, float)
        # a variable with (almost) no range keeps its value; its asymptotes stay finite
        span = np.maximum(self.x_max - self.x_min, 1e-6 * np.abs(self.x_max).max())
        if len(self.prev) < 2:
            self.low, self.upp = x - ASYMPTOTE_INIT * span, x + ASYMPTOTE_INIT * span
        else:
            sign = (x - self.prev[-1]) * (self.prev[-1] - self.prev[-2])
            gamma = np.where(sign < 0, ASYMPTOTE_SHRINK, np.where(sign > 0, ASYMPTOTE_GROW, 1.0))
            self.low = x - gamma * (self.prev[-1] - self.low)
            self.upp = x + gamma * (self.upp - self.prev[-1])
            self.low = np.clip(self.low, x - 10 * span, x - 0.01 * span)
            self.upp = np.clip(self.upp, x + 0.01 * span, x + 10 * span)
        self.prev = (self.prev + [x.copy()])[-2:]
        L, U = self.low, self.upp
        a = np.maximum.reduce([self.x_min, L + 0.1 * (x - L), x - move])
        b = np.minimum.reduce([self.x_max, U - 0.1 * (U - x), x + move])
        c0 = cost / max(np.abs(cost).sum() * np.abs(x).mean(), 1e-300)
        ux2, xl2 = (U - x) ** 2, (x - L) ** 2
        p0 = ux2 * np.maximum(c0, 0) + 1e-6 * ux2 / span
        q0 = xl2 * np.maximum(-c0, 0) + 1e-6 * xl2 / span
        P = ux2 * np.maximum(J, 0) + 1e-9 * ux2 / span
        Q = xl2 * np.maximum(-J, 0) + 1e-9 * xl2 / span
        # constraint i: sum_j P_ij/(U-y) + Q_ij/(y-L) <= b_i
        bcon = 1.0 - r + P @ (1.0 / (U - x)) + Q @ (1.0 / (x - L))
        m = len(r)

        def primal(lam):
            Pl, Ql = p0 + lam @ P, q0 + lam @ Q
            sp_, sq = np.sqrt(Pl), np.sqrt(Ql)
            y = np.clip((sp_ * L + sq * U) / (sp_ + sq), a, b)
            return y, Pl, Ql

        def negdual(lam):
            y, Pl, Ql = primal(lam)
            iu, il = 1.0 / (U - y), 1.0 / (y - L)
            el = np.maximum(0.0, lam - ELASTIC_PRICE)          # elastic variables at this lam
            val = Pl @ iu + Ql @ il - lam @ bcon + ELASTIC_PRICE * el.sum() + 0.5 * el @ el - lam @ el
            grad = P @ iu + Q @ il - bcon - el
            return -val, -grad

        if m:
            res = minimize(negdual, np.zeros(m), jac=True, method="L-BFGS-B", bounds=[(0, None)] * m,
                           options={"maxiter": 500, "ftol": 1e-12, "gtol": 1e-10})
            lam = res.x
        else:
            lam = np.zeros(0)
        y, _, _ = primal(lam)
        elastic = float(np.maximum(0.0, lam - ELASTIC_PRICE).max(initial=0.0))
        return y, elastic
