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

:meth:`MMA.conservative_step` is the globally convergent variant, GCMMA (Svanberg 2002, "A class
of globally convergent optimization methods based on conservative convex separable
approximations", SIAM J. Optim. 12(2)), which paper 000 uses: every approximation carries a term
``rho_i (U - L) / span`` per variable, and an inner loop raises ``rho_i`` until the approximations
are conservative at the new point (above the true functions there), so a step cannot overshoot a
kink of the model and the objective of feasible iterates does not go up.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

#: Price of the elastic variables (per unit of normalized stress violation); the objective is
#: normalized to about 1.
ELASTIC_PRICE = 1e3
ASYMPTOTE_INIT, ASYMPTOTE_SHRINK, ASYMPTOTE_GROW = 0.5, 0.7, 1.2

#: GCMMA: most inner iterations (evaluations of the true functions) per outer iteration; the last
#: candidate is taken if it is still not conservative.
GCMMA_MAX_INNER = 8

#: GCMMA: smallest rho (Svanberg's 2007 notes: 1e-5), and the slack of the conservativity test
#: on the normalized functions (objective 1 at the current point, constraints in "<= 1" form).
GCMMA_RHO_MIN = 1e-5
GCMMA_CONSERVATIVE_TOL = 1e-7

#: GCMMA: a candidate that moves no variable by more than this fraction of its range is taken as
#: it is: near a solution the true functions differ from the approximations by solver noise, and
#: rho would otherwise grow through every inner iteration for steps that change nothing.
GCMMA_NEGLIGIBLE_STEP = 1e-4


class MMA:
    """State (asymptotes, last two iterates) of an MMA run over ``n`` bounded variables."""

    def __init__(self, x_min: np.ndarray, x_max: np.ndarray):
        self.x_min, self.x_max = np.asarray(x_min, float), np.asarray(x_max, float)
        self.prev: list[np.ndarray] = []
        self.low = self.upp = None

    def state(self) -> dict:
        """The run's memory (bounds, asymptotes, last two iterates) as arrays, for a checkpoint."""
        return {"x_min": self.x_min, "x_max": self.x_max, "low": self.low, "upp": self.upp, "prev": list(self.prev)}

    @classmethod
    def from_state(cls, state: dict) -> "MMA":
        """The MMA whose :meth:`state` this is: its next step is the one the saved run would take."""
        mma = cls(state["x_min"], state["x_max"])
        low, upp = state["low"], state["upp"]
        mma.low = None if low is None else np.asarray(low, float)
        mma.upp = None if upp is None else np.asarray(upp, float)
        mma.prev = [np.asarray(x, float) for x in state["prev"]]
        return mma

    def _asymptotes(self, x: np.ndarray) -> np.ndarray:
        """Move the asymptotes to iterate ``x`` (Svanberg's rule) and remember it; returns the
        variables' spans."""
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
        return span

    def _bounds(self, x: np.ndarray, move: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        L, U = self.low, self.upp
        a = np.maximum.reduce([self.x_min, L + 0.1 * (x - L), x - move])
        b = np.minimum.reduce([self.x_max, U - 0.1 * (U - x), x + move])
        return a, b

    def _subproblem(self, x, a, b, p0, q0, P, Q, r) -> tuple[np.ndarray, float]:
        """Minimizer (n,) of ``sum p0/(U-y) + q0/(y-L)`` subject to the approximated constraints
        ``r_i + sum_j P_ij (1/(U-y) - 1/(U-x)) + Q_ij (1/(y-L) - 1/(x-L)) <= 1``, a <= y <= b, by
        its dual; and the largest elastic variable used."""
        L, U = self.low, self.upp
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
        return y, float(np.maximum(0.0, lam - ELASTIC_PRICE).max(initial=0.0))

    def step(self, x: np.ndarray, cost: np.ndarray, r: np.ndarray, J: np.ndarray, move: np.ndarray
             ) -> tuple[np.ndarray, float]:
        """New iterate for ``min cost.x  s.t.  r + J (x' - x) <= 1`` (J exact at x), ``|x' - x| <= move``.

        Returns the new x and the largest elastic variable used (0 when the approximation is
        feasible)."""
        x = np.asarray(x, float)
        span = self._asymptotes(x)
        L, U = self.low, self.upp
        a, b = self._bounds(x, move)
        c0 = cost / max(np.abs(cost).sum() * np.abs(x).mean(), 1e-300)
        ux2, xl2 = (U - x) ** 2, (x - L) ** 2
        p0 = ux2 * np.maximum(c0, 0) + 1e-6 * ux2 / span
        q0 = xl2 * np.maximum(-c0, 0) + 1e-6 * xl2 / span
        P = ux2 * np.maximum(J, 0) + 1e-9 * ux2 / span
        Q = xl2 * np.maximum(-J, 0) + 1e-9 * xl2 / span
        return self._subproblem(x, a, b, p0, q0, P, Q, np.asarray(r, float))

    def conservative_step(self, x: np.ndarray, f: float, df: np.ndarray, r: np.ndarray, J: np.ndarray,
                          move: np.ndarray, evaluate, max_inner: int = GCMMA_MAX_INNER,
                          accept_descent: bool = False):
        """One outer iteration of GCMMA for ``min f(x) s.t. r_i(x) <= 1``.

        With ``accept_descent`` a candidate is also taken when it lowers the objective without
        violating a constraint more than ``x`` does (``r_i(y) <= max(1, r_i(x))``), conservative or
        not: on a model with kinks (a min over patterns) strict conservativity asks for ever
        smaller steps, while this keeps what GCMMA is for, no step that makes the design worse.

        Parameters
        ----------
        x : (n,) current iterate; f, df : objective and its gradient (n,) at x; r : (m,) constraint
        values and J : (m, n) their gradients at x; move : (n,) move limits.
        evaluate : callable ``y -> (f(y), r(y) (m,), payload)``: the true functions at a candidate.
        max_inner : most candidates tried.

        Returns
        -------
        y : (n,) accepted iterate; result : ``evaluate(y)``; inner : candidates evaluated;
        conservative : whether the accepted approximations were conservative at y.
        """
        x = np.asarray(x, float)
        r = np.asarray(r, float)
        J = np.atleast_2d(np.asarray(J, float))
        span = self._asymptotes(x)
        L, U = self.low, self.upp
        a, b = self._bounds(x, move)
        scale = 1.0 / max(abs(f), 1e-300)                 # objective normalized to 1 at x
        G = np.vstack([np.asarray(df, float)[None, :] * scale, J])      # (1 + m, n)
        values = np.r_[f * scale, r]
        rho = np.maximum(GCMMA_RHO_MIN, 0.1 * (np.abs(G) @ span) / x.size)
        ux2, xl2 = (U - x) ** 2, (x - L) ** 2
        gp, gm = np.maximum(G, 0.0), np.maximum(-G, 0.0)
        for inner in range(1, max_inner + 1):
            reg = rho[:, None] / span[None, :]
            Pall = ux2 * (1.001 * gp + 0.001 * gm + reg)
            Qall = xl2 * (0.001 * gp + 1.001 * gm + reg)
            y, _ = self._subproblem(x, a, b, Pall[0], Qall[0], Pall[1:], Qall[1:], r)
            result = evaluate(y)
            true = np.r_[result[0] * scale, np.asarray(result[1], float)]
            approx = values + Pall @ (1.0 / (U - y) - 1.0 / (U - x)) + Qall @ (1.0 / (y - L) - 1.0 / (x - L))
            short = true - approx
            conservative = bool(np.all(short <= GCMMA_CONSERVATIVE_TOL))
            descent = accept_descent and true[0] < values[0] and bool(np.all(true[1:] <= np.maximum(1.0, r)))
            negligible = float(np.max(np.abs(y - x) / span)) <= GCMMA_NEGLIGIBLE_STEP
            if conservative or descent or negligible or inner == max_inner:
                return y, result, inner, conservative
            d = np.sum((U - L) * (y - x) ** 2 / ((U - y) * (y - L) * span))
            delta = np.where(short > GCMMA_CONSERVATIVE_TOL, short / max(d, 1e-300), 0.0)
            rho = np.where(delta > 0, np.minimum(1.1 * (rho + delta), 10.0 * rho), rho)
        raise AssertionError("unreachable")
