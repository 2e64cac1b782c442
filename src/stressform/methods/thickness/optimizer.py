"""Sequential linear programming over patch and transitional thicknesses (paper 003 §4.2-4.3).

Design variables: one thickness ``alpha_j`` per patch and one ``beta_i`` per transitional vertex
(§4.1); in ``mode = "vertex"`` every vertex has its own (no patches). Vertex thickness
``t_v = P_S alpha + P_T beta``, triangle thickness the mean of its vertices', volume
``sum_f area_f t_f = s . t_v`` -- exact, and linear in the variables.

Phases (the alternating scheme, eqs. 12-13):

* ``patch``: the variables are ``alpha``; transitional vertices follow by Laplace interpolation of
  the patch values, ``beta = H alpha + delta``, keeping the offset ``delta`` the last transitional
  phase gave them (``delta = 0`` at the start: the paper's initialisation of phase 2).
* ``transition``: the variables are ``beta`` with ``alpha`` fixed, under the smoothness rows
  ``|t_i - sum_j lambda_j t_j| <= zeta`` (row-normalised cotangent weights, eq. 5).
* ``joint``: all at once (``alternate = false``, the paper's unstable baseline; vertex mode; and
  phase 2 of the alternation when it runs MMA, see :meth:`SLPOptimizer.phases`).

Each iteration solves K(t) u = f once (one factorization for all load cases), linearizes the
stress limits with exact sensitivities (:mod:`.sensitivity`), keeps the constraints that can become
active, and solves one LP (:mod:`.slp`). Move limits follow the paper's schedule (half of each
variable's maximum, shrinking to a tenth, §4.3) and then adapt per variable -- halved when its step
reverses, grown when it runs into its limit twice -- an addition that stops SLP's zig-zag near the
optimum.

Stress measures. With few variables (the patch phase) every stress point that can become active
within the move limits is a row (direct sensitivities, one solve per variable). With many variables
the ``exact_constraints`` most stressed points of each load case are rows, and the rest are
grouped by spatial region (k-means on triangle centroids, ``aggregate_clusters`` of them) into
p-norm measures with adaptive normalisation
(each measure equals its cluster's maximum at the current design, so the aggregation is exact
where it binds) -- adjoint sensitivities, one solve per measure.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .sensitivity import ShellState, ShellThicknessModel, element_thickness_map
from ...geometry.topology import face_areas
from .mma import MMA
from ...units import fmt_volume
from .slp import linear_step

#: A design is feasible when its largest stress is at most (1 + FEASIBILITY_TOL) x the limit.
FEASIBILITY_TOL = 1e-3
#: Move limits (fractions of each variable's maximum): first, floor, and the lowest floor.
MOVE_START, MOVE_FLOOR, MOVE_FLOOR_MIN, MOVE_SHRINK = 0.5, 0.1, 0.01, 0.75
#: Stress points below this fraction of the limit never enter the LP.
STRESS_FLOOR = 0.05
#: A stress row enters the LP when its linearized value can reach this inside the move box: below
#: 1 because the linearization underestimates the growth of stress with thinning (~1/t^2).
REACH_KEEP = 0.7
#: Iterations of one phase before the alternation moves on.
PHASE_ITERATIONS = 12
#: With an MMA phase 2 (see SLPOptimizer.phases), that phase ends once its relative volume change is
#: below MMA_PHASE_TOLERANCE and its largest stress within MMA_PHASE_OVERSHOOT of the limit (the
#: exact-row patch phase that follows settles the limit), and the run has converged when a phase
#: ends within MMA_PHASE_TOLERANCE of the volume at which it ended one cycle before: aggregated
#: measures make MMA hover 1-3% about the limit, so its volume is not resolved to ``tolerance``.
MMA_PHASE_TOLERANCE = 1e-2
MMA_PHASE_OVERSHOOT = 0.05


@dataclass
class DesignSpace:
    """Thickness variables of a mesh (paper 003 §4.1).

    vertex_patch : (n,) patch id of each vertex, -1 transitional (its own variable), -2 unused.
    transitional : (n_t,) vertex ids with their own variable, in variable order.
    P_S : (n, n_s) patch vertex -> its patch; P_T : (n, n_t) transitional vertex -> its variable.
    H : (n_t, n_s) Laplace interpolation of transitional thickness from the patch values.
    t_min : float; t_max : (n,) per vertex (m). vertex_volume : (n,) s, volume = s . t_v (m^2).
    smooth_rows : (n_t, n) the rows ``I - W`` (row-normalised cotangent weights) of transitional
    vertices. alpha_floor (n_s,), beta_floor (n_t,): lower bounds above t_min (m), e.g. a design a
    correction may only thicken (issue 22's repair round); None: t_min.
    """

    vertex_patch: np.ndarray
    transitional: np.ndarray
    P_S: sp.csr_matrix
    P_T: sp.csr_matrix
    H: np.ndarray
    t_min: float
    t_max: np.ndarray
    vertex_volume: np.ndarray
    smooth_rows: sp.csr_matrix
    alpha_floor: np.ndarray | None = None
    beta_floor: np.ndarray | None = None

    @property
    def n_patches(self) -> int:
        return self.P_S.shape[1]

    @property
    def n_transitional(self) -> int:
        return self.P_T.shape[1]

    def alpha_max(self) -> np.ndarray:
        """Largest patch thickness: the least t_max of the patch's vertices (§4.2)."""
        out = np.full(self.n_patches, np.inf)
        v = np.flatnonzero(self.vertex_patch >= 0)
        np.minimum.at(out, self.vertex_patch[v], self.t_max[v])
        return np.maximum(out, self.t_min)

    def beta_max(self) -> np.ndarray:
        return np.maximum(self.t_max[self.transitional], self.t_min)

    def alpha_min(self) -> np.ndarray:
        """Least patch thickness (n_s,): t_min, or the floor where one is set (never above alpha_max)."""
        return self._least(self.alpha_floor, self.alpha_max())

    def beta_min(self) -> np.ndarray:
        """Least transitional thickness (n_t,), as :meth:`alpha_min`."""
        return self._least(self.beta_floor, self.beta_max())

    def _least(self, floor: np.ndarray | None, upper: np.ndarray) -> np.ndarray:
        return np.minimum(self.t_min if floor is None else np.maximum(floor, self.t_min), upper)

    def vertex_thickness(self, alpha: np.ndarray, beta: np.ndarray) -> np.ndarray:
        return self.P_S @ alpha + self.P_T @ beta


def design_space(V: np.ndarray, F: np.ndarray, vertex_patch: np.ndarray, t_min: float, t_max: np.ndarray,
                 weights: sp.csr_matrix) -> DesignSpace:
    """Variables and their maps from a vertex classification (see DesignSpace); ``weights`` (n, n)
    symmetric non-negative edge weights (cotangent)."""
    n = len(V)
    vertex_patch = np.asarray(vertex_patch, dtype=np.int64)
    n_s = int(vertex_patch.max()) + 1 if np.any(vertex_patch >= 0) else 0
    trans = np.flatnonzero(vertex_patch == -1)
    pv = np.flatnonzero(vertex_patch >= 0)
    P_S = sp.csr_matrix((np.ones(len(pv)), (pv, vertex_patch[pv])), shape=(n, n_s))
    P_T = sp.csr_matrix((np.ones(len(trans)), (trans, np.arange(len(trans)))), shape=(n, len(trans)))
    deg = np.asarray(weights.sum(axis=1)).ravel()
    Wn = sp.diags(1.0 / np.where(deg > 0, deg, 1.0)) @ weights
    Lap = (sp.identity(n) - Wn).tocsr()
    smooth_rows = Lap[trans]
    if len(trans) and n_s:
        # Laplace interpolation: (I - Wn)_TT beta = Wn_TS t_S, patch values as boundary condition
        LTT = smooth_rows[:, trans].tocsc()
        LTS = smooth_rows @ P_S
        LTT = LTT + sp.identity(len(trans)) * 1e-12  # components without a patch neighbour
        H = -spla.splu(LTT).solve(np.asarray(LTS.toarray()))
        H = np.atleast_2d(H).reshape(len(trans), n_s)
    else:
        H = np.zeros((len(trans), n_s))
    A = sp.csr_matrix((np.ones(3 * len(F)), (F.ravel(), np.repeat(np.arange(len(F)), 3))), shape=(n, len(F)))
    vertex_volume = A @ (face_areas(V, F) / 3.0)
    return DesignSpace(vertex_patch, trans, P_S, P_T, H, float(t_min), np.asarray(t_max, float),
                       vertex_volume, smooth_rows)


def smoothness_ratio(space: DesignSpace, t_v: np.ndarray, zeta: float) -> float:
    """Largest ``|t_i - sum_j lambda_j t_j| / zeta`` over ``space``'s transitional vertices
    (eq. 13's rows; at most 1 where they all hold), for the vertex thickness ``t_v (n,)`` (m)."""
    rows = space.smooth_rows @ np.asarray(t_v, float)
    return float(np.max(np.abs(rows), initial=0.0) / zeta)


def _reach(J: np.ndarray, z: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Largest increase of each linearized row inside the box [lo, hi] (k,), with thinning steps
    (dz < 0) measured by the reciprocal approximation ``J dz z / (z + dz)`` -- exact for a stress
    that grows like 1/t and never below the linear one -- since stresses grow faster than linearly
    when walls thin."""
    thin = lo * z / np.maximum(z + lo, 1e-3 * z)          # <= lo (more negative)
    return np.maximum(J, 0) @ np.maximum(hi, 0) + np.minimum(J, 0) @ np.minimum(thin, 0)


@dataclass
class LinearStepInfo:
    stress_slack: float
    smooth_slack: float
    seconds: float


@dataclass
class Iterate:
    alpha: np.ndarray
    beta: np.ndarray
    volume: float
    max_ratio: float
    state: ShellState | None = None


@dataclass
class OptimizationResult:
    alpha: np.ndarray
    beta: np.ndarray
    t_vertex: np.ndarray
    state: ShellState
    history: list
    feasible: bool
    converged: bool
    iterations: int
    best_ratio: float
    timings: dict = field(default_factory=dict)


class SLPOptimizer:
    """Minimum-volume thickness under a von Mises limit (paper 003 eq. 5) by SLP.

    ``model`` solves the shell; ``space`` holds the variables; ``limit`` the stress limit (Pa);
    ``smoothness`` zeta (m); ``options`` the ThicknessOptions (alternate, max_iterations,
    tolerance, exact_constraints, aggregate_clusters, aggregation_p). ``progress(msg)`` reports;
    ``checkpoint(dict)`` is called after every iteration with the state ``run(resume=...)`` needs to
    continue as if uninterrupted (:meth:`_checkpoint_state`).
    """

    def __init__(self, model: ShellThicknessModel, F: np.ndarray, space: DesignSpace, limit: float,
                 smoothness: float, options, progress=None, checkpoint=None, units: str = "m"):
        self.model, self.F, self.space, self.limit = model, np.asarray(F), space, float(limit)
        self.units = units                            # of the progress messages
        self.zeta = float(smoothness)
        self.opt = options
        self.progress = progress or (lambda msg: None)
        self.checkpoint = checkpoint
        n = space.P_S.shape[0]
        self.Avf = element_thickness_map(self.F, sp.identity(n, format="csr"))
        self.history: list[dict] = []
        self.best: Iterate | None = None
        self.least_violating: Iterate | None = None
        self.margin = 0.0           # MMA tightening (see _run_phase)
        self._phase_memory: dict = {}   # phase -> (MMA state, move limits) for the next cycle
        self._loop: dict = {"cycle_start_volume": None, "phase_end_volume": {}}   # run()'s, for checkpoints
        self.iteration = 0
        self.t_ref = float(np.median(np.r_[space.alpha_max(), space.beta_max()]))

    # ------------------------------------------------------------------ schedule
    def phases(self) -> list[str]:
        """The alternation (paper 003 §4.3): ``patch`` (eq. 12) then ``transition`` (eq. 13).

        Beyond the paper: when the transitional variables are too many for direct sensitivities
        (``direct_limit``), phase 2 is an MMA step on aggregated measures, which is insensitive to
        the different scales of patch and vertex derivatives that make a joint LP unstable (the
        paper's reason to alternate). Phase 2 then moves the patch values together with the
        transitional ones (``joint``): on the 278k-triangle bunny, transition-only phases left
        1.30e-5 m^3 after a cycle and gained ~1.5% per further cycle, the joint step 0.95e-5 m^3.
        """
        sp_ = self.space
        if sp_.n_patches == 0:
            return ["joint"]
        if sp_.n_transitional == 0:
            return ["patch"]
        if not self.opt.alternate:
            return ["joint"]
        return ["patch", "joint" if sp_.n_transitional > self.opt.direct_limit else "transition"]

    # ------------------------------------------------------------------ one phase's linear map
    def _phase_map(self, phase: str, alpha: np.ndarray, beta: np.ndarray):
        """(M (n, n_z), c (n,), z (n_z,), z_min (n_z,), z_max (n_z,), smoothing?) with t_v = M z + c."""
        s = self.space
        if phase == "patch":   # eq. 12; transitional vertices follow: beta = H alpha + delta
            delta = beta - s.H @ alpha
            M = (s.P_S + s.P_T @ sp.csr_matrix(s.H)).tocsr()
            return M, s.P_T @ delta, alpha.copy(), s.alpha_min(), s.alpha_max(), False
        if phase == "transition":
            return s.P_T, s.P_S @ alpha, beta.copy(), s.beta_min(), s.beta_max(), True
        M = sp.hstack([s.P_S, s.P_T]).tocsr()
        return (M, np.zeros(M.shape[0]), np.r_[alpha, beta], np.r_[s.alpha_min(), s.beta_min()],
                np.r_[s.alpha_max(), s.beta_max()], True)

    def _split(self, phase: str, z: np.ndarray, alpha: np.ndarray, beta: np.ndarray):
        s = self.space
        if phase == "patch":
            beta = np.clip(s.H @ z + (beta - s.H @ alpha), s.beta_min(), s.beta_max())
            return z, beta
        if phase == "transition":
            return alpha, z
        return z[:s.n_patches], z[s.n_patches:]

    def _smooth_projection(self, M, c: np.ndarray, z: np.ndarray, z_new: np.ndarray, z_max: np.ndarray,
                           cost: np.ndarray, r: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, float]:
        """Eq. 13's smoothness rows ``|t_i - sum_j lambda_j t_j| <= zeta`` on an MMA step ``z -> z_new``.

        MMA's subproblem takes a few dense constraint rows (the aggregated stress measures), not one
        sparse row per transitional vertex, so the step is made smooth afterwards by one sparse LP
        (:func:`linear_step`): the least volume ``z'`` with every variable between the lower of ``z``
        and ``z_new`` and ``z_max`` (a variable may fall back towards ``z`` or thicken further, never
        thin below both), the smoothness rows, and MMA's linearized stress rows ``r + J (z' - z) <= 1``
        (so that falling back does not give up what MMA thickened for). All rows are elastic.
        Returns ``z'`` and the largest smoothness slack used (units of the reference thickness; 0:
        all rows met)."""
        L = (self.space.smooth_rows @ M).tocsr()
        l0 = self.space.smooth_rows @ (M @ z_new + c)
        if not len(l0) or np.max(np.abs(l0)) <= self.zeta:
            return z_new, 0.0
        zeta = np.full(L.shape[0], self.zeta)
        lp = linear_step(cost, J, r + J @ (z_new - z), np.minimum(z - z_new, 0.0), np.maximum(z_max - z_new, 0.0),
                         self.t_ref, L, l0, -zeta, zeta)
        return np.clip(z_new + lp.dz, np.minimum(z, z_new), z_max), lp.smooth_slack

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, alpha: np.ndarray, beta: np.ndarray) -> Iterate:
        t_v = self.space.vertex_thickness(alpha, beta)
        st = self.model.solve(self.Avf @ t_v)
        volume = float(self.space.vertex_volume @ t_v)
        it = Iterate(alpha.copy(), beta.copy(), volume, st.max_von_mises / self.limit, st)
        if it.max_ratio <= 1 + FEASIBILITY_TOL and (self.best is None or volume < self.best.volume):
            self.best = Iterate(it.alpha, it.beta, volume, it.max_ratio, st)
        if self.least_violating is None or it.max_ratio < self.least_violating.max_ratio:
            self.least_violating = Iterate(it.alpha, it.beta, volume, it.max_ratio, st)
        return it

    def _measures(self, r: np.ndarray, n_z: int):
        """Stress measures of one case: (W (k, 2m) on vm, values (k,) of r, exact?)."""
        m2 = r.size
        order = np.argsort(-r)
        order = order[r[order] >= STRESS_FLOOR]
        n_exact, n_clusters = self.opt.exact_constraints, self.opt.aggregate_clusters
        if n_z <= n_exact + n_clusters or len(order) <= n_exact + n_clusters:
            W = sp.csr_matrix((np.full(len(order), 1.0 / self.limit), (np.arange(len(order)), order)),
                              shape=(len(order), m2))
            return W, r[order], True
        exact, rest = order[:n_exact], order[n_exact:]
        region = self._regions()[rest // 2]
        srt = np.argsort(region, kind="stable")
        rest, region = rest[srt], region[srt]
        groups = np.split(rest, np.flatnonzero(np.diff(region)) + 1)
        rows, cols, vals, values = [], [], [], []
        for k, c in enumerate(exact):
            rows.append([k]); cols.append([c]); vals.append([1.0 / self.limit]); values.append(r[c])
        p = self.opt.aggregation_p
        for j, g in enumerate(groups):
            rg = r[g]
            top = rg.max()
            q = rg / top
            pn = np.sum(q**p) ** (1.0 / p)               # p-norm of r / max, >= 1
            # adaptive normalisation: measure = (max / PN) PN(r), gradient weights (r_c / PN)^(p-1)
            w = (q / pn) ** (p - 1) / self.limit
            rows.append(np.full(len(g), n_exact + j)); cols.append(g); vals.append(w); values.append(top)
        W = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(n_exact + len(groups), m2))
        return W, np.asarray(values), False

    def _regions(self) -> np.ndarray:
        """Spatial clusters of the triangles (k-means on centroids, ``aggregate_clusters`` of them),
        computed once: each aggregated stress measure covers one region."""
        if getattr(self, "_region_labels", None) is None:
            from scipy.cluster.vq import kmeans2

            P = self.model.points[self.F].mean(axis=1)
            k = min(self.opt.aggregate_clusters, len(P))
            _, labels = kmeans2(P, k, minit="++", seed=0, iter=20)
            self._region_labels = labels
        return self._region_labels

    # ------------------------------------------------------------------ the loop
    def run(self, alpha: np.ndarray, beta: np.ndarray, resume: dict | None = None) -> OptimizationResult:
        """Optimize from ``alpha, beta``; or, with ``resume`` (a state the ``checkpoint`` callable
        was given), go on exactly where that iteration left off: the result is the uninterrupted
        run's, bit for bit where the solves are (see :meth:`_checkpoint_state`)."""
        opt = self.opt
        phases = self.phases()
        start = time.perf_counter()
        cycle, phase_index = 0, 0
        local = None
        if resume:
            cur = self._resume(resume)
            cycle, phase_index, local = int(resume["cycle"]), int(resume["phase_index"]), resume["local"]
            cycle_start_volume = float(resume["cycle_start_volume"])
            phase_end_volume = {k: float(v) for k, v in resume["phase_end_volume"].items()}
        else:
            cur = self.evaluate(alpha, beta)
            cycle_start_volume = cur.volume
            phase_end_volume: dict[str, float] = {}
        converged = False
        mma_alternation = self._mma_alternation()
        self._loop = {"cycle_start_volume": cycle_start_volume, "phase_end_volume": phase_end_volume}
        # a resumed phase first finishes the iteration its checkpoint was written in
        while local is not None or self.iteration < opt.max_iterations:
            phase = phases[phase_index]
            cur, phase_converged = self._run_phase(phase, cur, cycle, phase_index, local)
            local = None
            last = phase_end_volume.get(phase)
            phase_end_volume[phase] = cur.volume
            if (mma_alternation and phase_converged and last is not None and cur.max_ratio <= 1 + FEASIBILITY_TOL
                    and abs(last - cur.volume) / max(cur.volume, 1e-300) < MMA_PHASE_TOLERANCE):
                converged = True
                break
            phase_index += 1
            if phase_index == len(phases):
                phase_index = 0
                cycle += 1
                change = abs(cycle_start_volume - cur.volume) / max(cur.volume, 1e-300)
                if phase_converged and (len(phases) == 1 or change < opt.tolerance) \
                        and cur.max_ratio <= 1 + FEASIBILITY_TOL:
                    converged = True
                    break
                cycle_start_volume = cur.volume
                self._loop["cycle_start_volume"] = cycle_start_volume
        self._restore(cur)
        final = self.best if self.best is not None else self.least_violating
        if final.state is None:      # a resumed run's best design from before the checkpoint
            final.state = self._solve_uncounted(final)
        t_v = self.space.vertex_thickness(final.alpha, final.beta)
        return OptimizationResult(final.alpha, final.beta, t_v, final.state, self.history,
                                  self.best is not None, converged, self.iteration,
                                  self.least_violating.max_ratio,
                                  {"optimize": time.perf_counter() - start})

    # ------------------------------------------------------------------ checkpoints
    def _checkpoint_state(self, cur: Iterate, cycle: int, phase_index: int, local: dict) -> dict:
        """Everything the loop carries from one iteration to the next, after the solve of ``cur``
        and before the phase's end test: the iterate, the counters and the cycle/phase position,
        the loop's volumes at the last phase and cycle ends, the best and least violating designs,
        the MMA tightening margin, every phase's memory (MMA asymptotes and last iterates, move
        limits), the current phase's inner state (``local``: iterations in the phase, its MMA and
        move limits, the last step, and what the end test needs), the history and the solve
        counts. Solver states are not saved: :meth:`_resume` solves ``cur`` again (PARDISO is
        bitwise repeatable in MKL's reproducible mode) and the best design's solve is redone at the
        end when it is not ``cur``."""
        def design(it):
            return None if it is None else {"alpha": it.alpha, "beta": it.beta, "volume": it.volume,
                                             "max_ratio": it.max_ratio}

        return {"iteration": self.iteration, "cycle": cycle, "phase_index": phase_index,
                "cur": design(cur), "best": design(self.best), "least_violating": design(self.least_violating),
                "margin": self.margin,
                "phase_memory": {ph: {"mma": _mma_state(m), "mu_vec": mu}
                                 for ph, (m, mu) in self._phase_memory.items()},
                "local": dict(local, mma=_mma_state(local["mma"])),
                "cycle_start_volume": self._loop["cycle_start_volume"],
                "phase_end_volume": dict(self._loop["phase_end_volume"]),
                "history": self.history, "factorizations": self.model.factorizations, "solves": self.model.solves}

    def _resume(self, state: dict) -> Iterate:
        """Restore a :meth:`_checkpoint_state`; returns the current iterate, solved again."""
        self.history = list(state["history"])
        self.iteration = int(state["iteration"])
        self.margin = float(state["margin"])
        self._phase_memory = {ph: (_mma_from(v["mma"]), v["mu_vec"]) for ph, v in state["phase_memory"].items()}
        c = state["cur"]
        cur = self.evaluate(np.asarray(c["alpha"], float), np.asarray(c["beta"], float))

        def design(d):
            if d is None:
                return None
            it = Iterate(np.asarray(d["alpha"], float), np.asarray(d["beta"], float), float(d["volume"]),
                         float(d["max_ratio"]))
            if np.array_equal(it.alpha, cur.alpha) and np.array_equal(it.beta, cur.beta):
                it.state = cur.state
            return it

        self.best, self.least_violating = design(state["best"]), design(state["least_violating"])
        self.model.factorizations, self.model.solves = int(state["factorizations"]), int(state["solves"])
        return cur

    def _solve_uncounted(self, it: Iterate) -> ShellState:
        """The solve of a design (as :meth:`evaluate` did it), left out of the solve counts."""
        counts = self.model.factorizations, self.model.solves
        st = self.model.solve(self.Avf @ self.space.vertex_thickness(it.alpha, it.beta))
        self.model.factorizations, self.model.solves = counts
        return st

    def _mma_alternation(self) -> bool:
        """Whether the run alternates an exact-row patch phase with an MMA phase 2."""
        phases = self.phases()
        return len(phases) > 1 and phases[-1] == "joint"

    def _restore(self, cur: Iterate, rounds: int = 8) -> None:
        """Feasibility restoration: if the last iterate is infeasible but lighter than the best
        feasible design, scale all its thicknesses up (capped at their maxima) until the stress
        limit holds -- bending stress falls like 1/s^2, membrane like 1/s, so ``s = ratio^0.5``
        per round is the bending guess; each trial is a full solve."""
        it = cur
        for _ in range(rounds):
            if it.max_ratio <= 1 + FEASIBILITY_TOL or (self.best is not None and it.volume >= self.best.volume):
                return
            f = it.max_ratio ** 0.5 * (1 + 0.5 * FEASIBILITY_TOL)
            alpha = np.minimum(it.alpha * f, self.space.alpha_max())
            beta = np.minimum(it.beta * f, self.space.beta_max())
            if np.allclose(alpha, it.alpha) and np.allclose(beta, it.beta):
                return
            it = self.evaluate(alpha, beta)
            self.history.append({"iteration": self.iteration, "phase": "restore", "volume": it.volume,
                                 "max_von_mises": it.max_ratio * self.limit, "max_stress_ratio": it.max_ratio})
            self.progress(f"restoring feasibility: thicknesses x {f:.4f}, max stress {it.max_ratio:.4f} x limit")

    def _run_phase(self, phase: str, cur: Iterate, cycle: int, phase_index: int,
                   local: dict | None = None) -> tuple[Iterate, bool]:
        """Iterations of one phase from ``cur``; ``local``: the phase's inner state from a
        checkpoint (the phase then first ends that checkpoint's iteration)."""
        opt = self.opt
        if local is None:
            inner = 0
            # an MMA phase met again in a later cycle goes on with its move limits and asymptotes where
            # it left them: restarted at the schedule's limits, it overshot the limit by ~20% there
            mma, mu_vec = self._phase_memory.get(phase, (None, None))
            prev_d = None
        else:
            inner, mma, mu_vec, prev_d = int(local["inner"]), _mma_from(local["mma"]), local["mu_vec"], local["prev_d"]
            if self._phase_ends(phase, cur, cycle, inner, mma, mu_vec, bool(local["use_mma"]), float(local["change"])):
                return cur, True
        while self.iteration < opt.max_iterations and inner < PHASE_ITERATIONS:
            t0 = time.perf_counter()
            M, c, z, z_min, z_max, smooth = self._phase_map(phase, cur.alpha, cur.beta)
            # MMA where an LP would be poorly posed: too many variables for the LP, or vertex mode
            # with aggregated measures (nothing anchors the variables but a few rows)
            aggregated = len(z) > opt.exact_constraints + opt.aggregate_clusters
            use_mma = len(z) > opt.direct_limit or (self.space.n_patches == 0 and aggregated)
            if use_mma and mma is None:
                mma = MMA(z_min, z_max)
            A = (self.Avf @ M).tocsr()
            st = cur.state
            rows_J, rows_r, method = [], [], "direct"
            scheduled = max(MOVE_FLOOR, MOVE_START * MOVE_SHRINK**self.iteration)
            if mu_vec is None or len(mu_vec) != len(z):
                mu_vec = np.full(len(z), scheduled)
            mu = float(np.median(mu_vec))
            move = mu_vec * z_max
            lo = np.minimum(np.maximum(z_min - z, -move), 0.0)
            hi = np.minimum(z_max - z, move)
            for q in range(self.model.n_cases):
                r = st.vm[q].ravel() / self.limit
                W, values, exact = self._measures(r, len(z))
                if W.shape[0] == 0:
                    continue
                J, method = self.model.measure_jacobian(st, A, q, W)
                if exact:  # keep only rows that can reach the limit inside the move box
                    reach = values + _reach(J, z, lo, hi)
                    keep = reach >= REACH_KEEP
                    J, values = J[keep], values[keep]
                rows_J.append(J)
                rows_r.append(values)
            J = np.vstack(rows_J) if rows_J else np.zeros((0, len(z)))
            r_rows = np.concatenate(rows_r) if rows_r else np.zeros(0)
            cost = np.asarray(M.T @ self.space.vertex_volume).ravel()
            L = l0 = None
            if smooth and self.space.n_transitional and not use_mma:
                L = (self.space.smooth_rows @ M).tocsr()
                l0 = self.space.smooth_rows @ (M @ z + c)     # the rows' values at the current design
            if use_mma:
                t1 = time.perf_counter()
                # tightening: the aggregated measures miss where the maximum moves to, so an MMA phase
                # aims below the limit by a margin that grows while its iterates overshoot and
                # decays once they do not (the aggregation is then exact at convergence)
                z_new, elastic = mma.step(z, cost, r_rows * (1.0 + self.margin), J * (1.0 + self.margin), move)
                smooth_slack = 0.0
                if smooth and self.space.n_transitional and self.opt.smooth_mma:
                    z_new, smooth_slack = self._smooth_projection(M, c, z, np.clip(z_new, z_min, z_max), z_max, cost,
                                                                  r_rows * (1.0 + self.margin), J * (1.0 + self.margin))
                step = LinearStepInfo(elastic, smooth_slack, time.perf_counter() - t1)
                method += "+mma"
            else:
                lp = linear_step(cost, J, r_rows, lo, hi, self.t_ref, L, l0,
                                 None if L is None else np.full(L.shape[0], -self.zeta),
                                 None if L is None else np.full(L.shape[0], self.zeta))
                step = LinearStepInfo(lp.stress_slack, lp.smooth_slack, lp.seconds)
                z_new = z + lp.dz
            t_sens = time.perf_counter() - t0
            z_new = np.clip(z_new, z_min, z_max)
            alpha, beta = self._split(phase, z_new, cur.alpha, cur.beta)
            prev = cur
            cur = self.evaluate(alpha, beta)
            self.iteration += 1
            inner += 1
            # Move limits per variable (beyond the paper's fixed schedule): a variable whose step
            # reverses halves its limit (SLP's zig-zag), one that runs into its limit in the same
            # direction twice gets 1.5x (down to MOVE_FLOOR_MIN, up to MOVE_START); an overshoot of
            # the limit after a feasible iterate halves them all.
            d = z_new - z
            if prev_d is not None:
                reverse = d * prev_d < 0
                pushed = (~reverse) & (np.abs(d) >= 0.99 * move) & (np.abs(prev_d) > 0)
                mu_vec = np.where(reverse, 0.5 * mu_vec, np.where(pushed, 1.5 * mu_vec, mu_vec))
            if cur.max_ratio > 1.05 and prev.max_ratio <= 1 + FEASIBILITY_TOL:
                mu_vec = 0.5 * mu_vec
            mu_vec = np.clip(mu_vec, MOVE_FLOOR_MIN, MOVE_START)
            prev_d = d
            if use_mma:
                over = cur.max_ratio - 1.0
                self.margin = (min(0.2, self.margin + 0.5 * over) if over > FEASIBILITY_TOL
                               else 0.5 * self.margin)
            change = abs(prev.volume - cur.volume) / max(cur.volume, 1e-300)
            entry = {"iteration": self.iteration, "cycle": cycle, "phase": phase, "volume": cur.volume,
                     "max_von_mises": cur.max_ratio * self.limit, "max_stress_ratio": cur.max_ratio,
                     "volume_change": change, "move_limit": mu, "lp_rows": int(len(r_rows)),
                     "variables": int(len(z)), "sensitivities": method,
                     "stress_slack": step.stress_slack, "smooth_slack": step.smooth_slack,
                     "smoothness_ratio": smoothness_ratio(self.space, self.space.vertex_thickness(cur.alpha, cur.beta),
                                                          self.zeta),
                     "lp_seconds": step.seconds, "seconds": time.perf_counter() - t0,
                     "linearize_seconds": t_sens - step.seconds}
            self.history.append(entry)
            self.progress(f"iteration {self.iteration:3d} [{phase}] volume {fmt_volume(cur.volume, self.units, 5)}, "
                          f"max stress {cur.max_ratio:.4f} x limit, move {mu:.3f}, {len(r_rows)} rows "
                          f"({method}), {entry['seconds']:.2f} s")
            if self.checkpoint is not None:
                self.checkpoint(self._checkpoint_state(cur, cycle, phase_index, {
                    "inner": inner, "mma": mma, "mu_vec": mu_vec, "prev_d": prev_d, "use_mma": use_mma,
                    "change": change}))
            if self._phase_ends(phase, cur, cycle, inner, mma, mu_vec, use_mma, change):
                return cur, True
        return cur, False

    def _phase_ends(self, phase: str, cur: Iterate, cycle: int, inner: int, mma, mu_vec, use_mma: bool,
                    change: float) -> bool:
        """The end of an iteration: an MMA phase's memory is kept for the next cycle, and the phase
        ends once its volume settles with the limit met (after two iterations in the first cycle,
        where the move limits are still large; after one later)."""
        if use_mma and self._mma_alternation():
            tol, over = MMA_PHASE_TOLERANCE, MMA_PHASE_OVERSHOOT
        else:
            tol, over = self.opt.tolerance, FEASIBILITY_TOL
        if use_mma:
            self._phase_memory[phase] = (mma, mu_vec)
        return change < tol and cur.max_ratio <= 1 + over and inner >= (2 if cycle == 0 else 1)


def _mma_state(mma: MMA | None) -> dict | None:
    return None if mma is None else mma.state()


def _mma_from(state: dict | None) -> MMA | None:
    return None if state is None else MMA.from_state(state)
