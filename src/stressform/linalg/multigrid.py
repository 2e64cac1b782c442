"""Geometric multigrid preconditioned conjugate gradients on structured, masked hexahedral grids.

The system ``A x = b`` comes from trilinear hexahedra on a regular node lattice of which only some
nodes are active (a shell inside its bounding box: ``stressform.fem.superelement``). The hierarchy
coarsens the lattice by two along every axis that still has at least ``MIN_CELLS_TO_COARSEN`` cells
(coarse node ``I`` sits on fine node ``2 I``), with

- trilinear prolongation ``P`` (a fine node between coarse nodes takes the mean of its two, four or
  eight neighbours), restricted to the active fine nodes, over every coarse node that receives a
  weight, so ``P`` reproduces linear fields on the whole active lattice;
- supports by elimination: ``A`` is the matrix of the free DOFs (``free_dofs``), ``P``'s rows are
  the free fine DOFs, and coarse DOFs whose column is empty (all their fine DOFs fixed) are dropped;
- Galerkin coarse operators ``A_c = P^T A P``, so every level is SPD and the V-cycle needs no
  re-discretization of the densities;
- Chebyshev smoothing (degree ``CHEBYSHEV_DEGREE`` on the finest level, times ``DEGREE_GROWTH``
  per level below: a variable V-cycle), Jacobi-scaled, on
  ``[CHEBYSHEV_LOWER_FRACTION, 1] * LAMBDA_SAFETY * lambda_max(D^-1 A)``, lambda_max by a short
  Lanczos run), or damped Jacobi; the same smoother before and after keeps the V-cycle symmetric,
  as CG requires;
- a sparse direct solve (SuperLU, ``stressform.linalg.solvers.SuperLUSolver``) on the coarsest
  level, shifted by ``COARSEST_SHIFT`` of its diagonal (a coarse level can be singular), once it
  has at most ``COARSEST_DOFS`` unknowns. PARDISO factorizes such a level as fast, but each of
  its back-substitutions took 30 ms alone and 190 ms when interleaved with numba parallel loops
  (two OpenMP runtimes competing for 2 cores), against 6 ms for SuperLU at 5k DOFs.

:class:`GridMultigrid` is the object (``solve(b, x0)`` warm-starts from the previous solution),
:class:`GMGCGSolver` the same behind the :class:`~stressform.linalg.solvers.LinearSolver`
interface. Vector reductions and updates of CG and Chebyshev run in small compiled loops.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numba
import numpy as np
import scipy.sparse as sp

from stressform.errors import InputError, UnsolvableError
from stressform.linalg.solvers import LinearSolver, SuperLUSolver

logger = logging.getLogger(__name__)

#: Default relative tolerance ``||r|| / ||b||`` of GMG-CG: two orders below the 1e-6 that
#: ``stressform.linalg.solvers`` accepts as a solution; enough for compliance and its gradient.
GMG_RTOL = 1e-8

#: Most CG iterations. With Galerkin operators and Chebyshev smoothing a 3D voxel cantilever needs
#: 10-30 (tests/test_multigrid.py, bench/results/superelement.md); 500 bounds the time lost on a
#: singular system.
GMG_MAX_ITERATIONS = 500

#: The coarsest level is solved directly once it has at most this many unknowns: SuperLU factorizes
#: 5k DOFs of 3D hex elasticity in ~0.4 s and back-substitutes in ~6 ms per cycle.
COARSEST_DOFS = 5000

#: Relative diagonal shift of the coarsest level before its factorization (a singular coarse level
#: where columns of the prolongation are parallel; harmless to the coarse correction, see
#: ``_assemble_levels``).
COARSEST_SHIFT = 1e-9

#: An axis is coarsened only while it has at least this many cells (a 1-cell axis stays as is:
#: semi-coarsening of thin plates and shells).
MIN_CELLS_TO_COARSEN = 2

#: Most levels of the hierarchy.
MAX_LEVELS = 12

#: A caller's ``max_levels`` gives way while the coarsest level has more unknowns than this: a
#: sparse direct solve of more would cost more than the levels it saves.
COARSEST_DIRECT_MAX_DOFS = 60000

#: Chebyshev polynomial degree of each pre- and post-smoothing (matrix products per smoothing).
CHEBYSHEV_DEGREE = 2

#: Factor by which the smoothing degree grows per level down the hierarchy (a variable V-cycle):
#: a level has ~1/8 of the unknowns of the one above, so doubling its smoothing adds at most 1/3
#: to the cost of a cycle, and it made up for the averaged-out holes of the coarse grids.
DEGREE_GROWTH = 2

#: Lower end of the Chebyshev interval as a fraction of its upper end: the smoother damps the
#: eigencomponents of ``D^-1 A`` in the top 90% of the spectrum, which the coarse grid does not
#: represent (PETSc's GAMG default interval is [0.1, 1.1] lambda_max as well).
CHEBYSHEV_LOWER_FRACTION = 0.1

#: Upper end of the Chebyshev interval over the Lanczos estimate of ``lambda_max(D^-1 A)``: the
#: Ritz value lies below the true one, and an interval that misses the top eigenvalue amplifies it.
LAMBDA_SAFETY = 1.1

#: Lanczos steps of the ``lambda_max`` estimate (the largest Ritz value converges first: 10 steps
#: gave it within 1% on the masked hex cantilevers of tests/test_multigrid.py, 6 steps within 10%).
LANCZOS_STEPS = 10

#: Damping of the Jacobi smoother, ``x += w D^-1 r``; ~ 2 / (lambda_max + lambda_min) for 3D
#: trilinear elasticity, where lambda_max(D^-1 A) is ~ 2.5-3.
JACOBI_WEIGHT = 0.6

#: Jacobi sweeps of each pre- and post-smoothing.
JACOBI_SWEEPS = 2

SMOOTHERS = ("chebyshev", "jacobi")


@dataclass
class MultigridInfo:
    """What a GMG-CG solve did.

    Attributes
    ----------
    name : str
        ``"gmg-cg"``.
    iterations : int
        CG iterations.
    relative_residual : float
        ``||A x - b|| / ||b||``, recomputed at the end (0 for ``b = 0``).
    converged : bool
        Whether CG reached ``rtol`` within ``maxiter``.
    setup_time : float
        Seconds of the last hierarchy build or update (Galerkin products, coarse factorization).
    solve_time : float
        Seconds of this solve.
    level_dofs : list of int
        Unknowns per level, finest first.
    warm_start : bool
        Whether the iteration started from a previous solution.
    """

    name: str
    iterations: int
    relative_residual: float
    converged: bool
    setup_time: float
    solve_time: float
    level_dofs: list = field(default_factory=list)
    warm_start: bool = False


@dataclass
class _Level:
    A: sp.csr_matrix
    P: sp.csr_matrix | None = None          # prolongation from the next level
    R: sp.csr_matrix | None = None          # P^T
    dinv: np.ndarray | None = None
    lam: float = 0.0


class Multigrid:
    """Multigrid V-cycle and PCG over given prolongations (finest first).

    Parameters
    ----------
    A : (n, n) sparse SPD
        The finest level's matrix.
    prolongations : list of sparse (n_l, n_(l+1))
        Level ``l + 1`` to level ``l``; the coarse operators are Galerkin ``P^T A P``.
    smoother, degree, warm_start, degree_growth
        As :class:`GridMultigrid`.
    coarse : object with ``factorize(A)`` and ``solve(b)``, optional
        The coarsest level's (approximate) inverse, SPD; default a SuperLU factorization.
    """

    name = "mg-cg"

    def __init__(self, A, prolongations, smoother: str = "chebyshev", degree: int | None = None,
                 coarse=None, warm_start: bool = True, degree_growth: int = DEGREE_GROWTH) -> None:
        start = time.perf_counter()
        self._options(smoother, degree, degree_growth)
        self.warm_start = bool(warm_start)
        self._prolongations = [_csr_rect(P) for P in prolongations]
        self._restrictions = [P.T.tocsr() for P in self._prolongations]
        self.levels: list[_Level] = []
        self._coarse = coarse
        self._previous: np.ndarray | None = None
        self._assemble_levels(_csr(A))
        self.setup_time = time.perf_counter() - start

    def _options(self, smoother: str, degree: int | None, degree_growth: int) -> None:
        if smoother not in SMOOTHERS:
            raise InputError(f"unknown smoother {smoother!r}: use one of {', '.join(SMOOTHERS)}")
        self.smoother = smoother
        self.degree = int(degree if degree is not None else
                          (CHEBYSHEV_DEGREE if smoother == "chebyshev" else JACOBI_SWEEPS))
        if self.degree < 1:
            raise InputError(f"smoother degree must be >= 1, got {self.degree}")
        self.degree_growth = int(degree_growth)
        if self.degree_growth < 1:
            raise InputError(f"degree_growth must be >= 1, got {self.degree_growth}")


    # ---------------------------------------------------------------- hierarchy

    def _assemble_levels(self, A: sp.csr_matrix) -> None:
        """Galerkin operators, smoother data and the coarsest factorization for fine matrix ``A``."""
        levels = [_Level(A)]
        for P, R in zip(self._prolongations, self._restrictions):
            Ac = _csr(R @ (levels[-1].A @ P))
            levels[-1].P, levels[-1].R = P, R
            levels.append(_Level(Ac))
        for level in levels[:-1]:
            diag = level.A.diagonal()
            if not np.all(diag > 0):
                raise UnsolvableError("the stiffness matrix has DOFs without stiffness: the structure "
                                      "has a mechanism or too few supports; add supports")
            level.dinv = 1.0 / diag
            if self.smoother == "chebyshev":
                level.lam = LAMBDA_SAFETY * _lambda_max(level.A, level.dinv)
        self.levels = levels
        coarse = levels[-1].A
        if self._coarse is None:
            self._coarse = SuperLUSolver()
        # a coarse level may be singular where columns of P are parallel; its null space is P's,
        # which the prolongation annihilates, and the restricted residual is orthogonal to it, so a
        # tiny diagonal shift factorizes it without changing the coarse correction P A_c^-1 R r
        self._coarse.factorize(coarse + sp.diags(COARSEST_SHIFT * coarse.diagonal(), format="csr"))

    def update(self, A) -> None:
        """Re-use the prolongations for a new fine matrix ``A`` of the same DOFs (an optimization
        iteration: new densities, same grid and supports)."""
        start = time.perf_counter()
        A = _csr(A)
        if A.shape != self.levels[0].A.shape:
            raise InputError(f"new matrix has shape {A.shape}, the hierarchy {self.levels[0].A.shape}")
        self._assemble_levels(A)
        self.setup_time = time.perf_counter() - start

    @property
    def level_dofs(self) -> list[int]:
        """Unknowns per level, finest first."""
        return [int(level.A.shape[0]) for level in self.levels]

    # ---------------------------------------------------------------- cycle

    def precondition(self, b: np.ndarray) -> np.ndarray:
        """One V-cycle from zero: an approximation of ``A^-1 b`` (n,), symmetric in ``b``."""
        return self._cycle(0, np.asarray(b, dtype=np.float64))

    def _cycle(self, depth: int, b: np.ndarray) -> np.ndarray:
        if depth == len(self.levels) - 1:
            return self._coarse.solve(b)
        level = self.levels[depth]
        x, r = self._smooth(level, b, None, depth)
        x += level.P @ self._cycle(depth + 1, level.R @ r)
        x, _ = self._smooth(level, b, x, depth)
        return x

    def _smooth(self, level: _Level, b: np.ndarray, x: np.ndarray | None, depth: int
                ) -> tuple[np.ndarray, np.ndarray | None]:
        """``degree * degree_growth**depth`` smoothing steps from ``x`` (None: zero) on the level at
        ``depth`` (0 = finest). Returns ``x`` and, when smoothing
        from zero (pre-smoothing), the residual ``b - A x`` that the cycle restricts next."""
        A, dinv = level.A, level.dinv
        need_r = x is None
        if x is None:
            x = np.zeros_like(b)
            r = b.copy()
        else:
            r = b - _matvec(A, x)
        k = self.degree * self.degree_growth ** depth
        if self.smoother == "jacobi":
            for i in range(k):
                x += JACOBI_WEIGHT * dinv * r
                if i < k - 1 or need_r:
                    r = b - _matvec(A, x)
            return x, (r if need_r else None)
        upper = level.lam
        lower = CHEBYSHEV_LOWER_FRACTION * upper
        theta, delta = 0.5 * (upper + lower), 0.5 * (upper - lower)
        sigma = theta / delta
        rho = 1.0 / sigma
        dvec = dinv * r
        dvec *= 1.0 / theta
        for i in range(k):
            x += dvec
            if i == k - 1 and not need_r:
                break
            r -= _matvec(A, dvec)
            if i == k - 1:
                break
            rho_next = 1.0 / (2.0 * sigma - rho)
            _scaled_update(dvec, r, dinv, rho_next * rho, 2.0 * rho_next / delta)
            rho = rho_next
        return x, (r if need_r else None)

    # ---------------------------------------------------------------- PCG

    def solve(self, b, x0=None, rtol: float = GMG_RTOL, maxiter: int = GMG_MAX_ITERATIONS
              ) -> tuple[np.ndarray, MultigridInfo]:
        """Solve ``A x = b`` by CG preconditioned with one V-cycle per iteration.

        Parameters
        ----------
        b : (n,) float64
        x0 : (n,) float64 or None
            Initial guess; None uses the previous solution when ``warm_start`` (else zero).
        rtol : float
            Stop when ``||b - A x|| <= rtol ||b||``.
        maxiter : int

        Returns
        -------
        x : (n,) float64
        info : MultigridInfo
        """
        start = time.perf_counter()
        A = self.levels[0].A
        b = np.asarray(b, dtype=np.float64)
        n = A.shape[0]
        if b.shape != (n,):
            raise InputError(f"right-hand side of shape {b.shape} does not fit {n} unknowns")
        warm = False
        if x0 is not None:
            x = np.array(x0, dtype=np.float64)
            if x.shape != (n,):
                raise InputError(f"x0 of shape {x.shape} does not fit {n} unknowns")
            warm = True
        elif self.warm_start and self._previous is not None:
            x, warm = self._previous.copy(), True
        else:
            x = np.zeros(n)
        bnorm = float(np.sqrt(_dot(b, b)))
        if bnorm == 0.0:
            x[:] = 0.0
            return x, MultigridInfo(self.name, 0, 0.0, True, self.setup_time,
                                    time.perf_counter() - start, self.level_dofs, warm)
        r = b - _matvec(A, x) if warm else b.copy()
        target = rtol * bnorm
        iterations = 0
        converged = float(np.sqrt(_dot(r, r))) <= target
        if not converged:
            z = self.precondition(r)
            p = z.copy()
            rz = _dot(r, z)
            target2 = target * target
            while iterations < maxiter:
                q = _matvec(A, p)
                alpha = rz / _dot(p, q)
                rr = _cg_step(x, r, p, q, alpha)
                iterations += 1
                if rr <= target2:
                    converged = True
                    break
                z = self.precondition(r)
                rz_next = _dot(r, z)
                _scaled_update(p, z, None, rz_next / rz, 1.0)
                rz = rz_next
        residual = float(np.linalg.norm(b - _matvec(A, x))) / bnorm
        if not converged:
            logger.warning("%s: no convergence to %.1e in %d iterations (residual %.2e)",
                           self.name, rtol, maxiter, residual)
        self._previous = x.copy()
        info = MultigridInfo(self.name, iterations, residual, converged, self.setup_time,
                             time.perf_counter() - start, self.level_dofs, warm)
        logger.debug("%s: %d iterations, residual %.2e, %.3f s", self.name, iterations, residual, info.solve_time)
        return x, info


class GridMultigrid(Multigrid):
    """Geometric multigrid V-cycle and PCG for a masked structured grid.

    Parameters
    ----------
    A : (n, n) sparse SPD
        Stiffness of the free DOFs (all DOFs when ``free_dofs`` is None), DOFs node-major over the
        active nodes (node ``k`` has DOFs ``dofs_per_node * k + c``).
    grid_shape_nodes : (3,) int
        Lattice nodes per axis ``(Nx, Ny, Nz)``; flat index ``(i Ny + j) Nz + k``.
    active_node_index : (Nx * Ny * Nz,) int
        Active node number of each lattice node, -1 where inactive (``HexGrid.node_index``).
    dofs_per_node : int
    free_dofs : (n,) int or None
        Sorted DOFs of the active nodes that ``A`` keeps (supports eliminated); None: all.
    smoother : {"chebyshev", "jacobi"}
    degree : int or None
        Chebyshev degree or Jacobi sweeps per smoothing; None: ``CHEBYSHEV_DEGREE`` / ``JACOBI_SWEEPS``.
    coarsest_dofs : int
        Direct solve at the first level with at most this many unknowns.
    warm_start : bool
        ``solve(b)`` without ``x0`` starts from the previous solution.
    degree_growth : int
        Factor of the smoothing degree per level down.
    max_levels : int
        Most levels (>= 2), kept unless the coarsest would then exceed ``COARSEST_DIRECT_MAX_DOFS``.
        A thin wall must stay resolved on the coarsest grid: on the chair example (wall t, fine
        cells t/2) a third level of 2 t cells took CG from 39 to 145 iterations.

    Raises
    ------
    InputError
        If the lattice, node map or free DOFs do not fit ``A``.
    """

    name = "gmg-cg"

    def __init__(self, A, grid_shape_nodes, active_node_index, dofs_per_node: int = 3,
                 free_dofs=None, smoother: str = "chebyshev", degree: int | None = None,
                 coarsest_dofs: int = COARSEST_DOFS, warm_start: bool = True,
                 degree_growth: int = DEGREE_GROWTH, max_levels: int = MAX_LEVELS) -> None:
        start = time.perf_counter()
        self._options(smoother, degree, degree_growth)
        self.dofs_per_node = int(dofs_per_node)
        self.coarsest_dofs = int(coarsest_dofs)
        self.max_levels = max(2, min(int(max_levels), MAX_LEVELS))
        A = _csr(A)
        shape = np.asarray(grid_shape_nodes, dtype=np.int64).reshape(3)
        index = np.asarray(active_node_index, dtype=np.int64).ravel()
        if np.any(shape < 1) or index.size != int(np.prod(shape)):
            raise InputError(f"active_node_index has {index.size} entries, the lattice {shape.tolist()} "
                             f"has {int(np.prod(shape))} nodes")
        n_nodes = int(index.max()) + 1 if index.size else 0
        lattice = np.flatnonzero(index >= 0)
        if lattice.size != n_nodes or not np.array_equal(np.sort(index[lattice]), np.arange(n_nodes)):
            raise InputError("active_node_index must number the active nodes 0..n-1 once each")
        d = self.dofs_per_node
        all_dofs = n_nodes * d
        keep = np.arange(all_dofs) if free_dofs is None else np.asarray(free_dofs, dtype=np.int64).ravel()
        if keep.size != A.shape[0] or (keep.size and (keep.min() < 0 or keep.max() >= all_dofs
                                                      or np.any(np.diff(keep) <= 0))):
            raise InputError(f"free_dofs must be {A.shape[0]} sorted DOFs below {all_dofs}, one per row of A")
        super().__init__(A, self._build_prolongations(shape, index, keep), smoother, degree, None,
                         warm_start, degree_growth)
        self.setup_time = time.perf_counter() - start

    def _build_prolongations(self, shape, index, keep) -> list[sp.csr_matrix]:
        """Prolongations (free fine DOFs x kept coarse DOFs), finest first, until the coarse level
        has at most ``coarsest_dofs`` unknowns or no axis can be coarsened."""
        d = self.dofs_per_node
        out = []
        # node position of every active node, in lattice coordinates
        order = np.argsort(index[index >= 0])
        lattice = np.flatnonzero(index >= 0)[order]          # lattice id of node 0, 1, ...
        while (keep.size > self.coarsest_dofs and len(out) < MAX_LEVELS - 1
               and (len(out) < self.max_levels - 1 or keep.size > COARSEST_DIRECT_MAX_DOFS)):
            cells = shape - 1
            coarsen = cells >= MIN_CELLS_TO_COARSEN
            if not np.any(coarsen):
                break
            coarse_shape = np.where(coarsen, (cells + 1) // 2, cells) + 1
            ijk = np.stack(np.unravel_index(lattice, tuple(shape)), axis=1)      # (nf, 3)
            lo = np.where(coarsen, ijk // 2, ijk)
            odd = coarsen & (ijk % 2 == 1)
            hi = np.where(odd, lo + 1, lo)
            w_hi = np.where(odd, 0.5, 0.0)
            w_lo = 1.0 - w_hi
            # the 8 combinations of (lo, hi) per axis
            bits = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)], dtype=bool)
            cidx = np.where(bits[None], hi[:, None, :], lo[:, None, :])          # (nf, 8, 3)
            cw = np.where(bits[None], w_hi[:, None, :], w_lo[:, None, :]).prod(axis=2)
            clat = np.ravel_multi_index(tuple(np.moveaxis(cidx, 2, 0)), tuple(coarse_shape))
            # every coarse node that receives a weight exists, so P is the full trilinear
            # interpolation and reproduces linear fields (bending) up to the wall's surface. Keeping
            # only the coarse nodes injected into active fine nodes and renormalizing the others'
            # weights made P piecewise constant there: GMG-CG took 124-138 iterations instead of
            # 19-20 on the chair at 0.7 mm. Parallel columns (coarse nodes that share the same one
            # or two fine nodes) can make a coarse level singular: see COARSEST_SHIFT.
            nz = cw > 0.0
            coarse_lattice, cols = np.unique(clat[nz], return_inverse=True)
            rows = np.broadcast_to(np.arange(lattice.size)[:, None], cw.shape)[nz]
            P_nodes = sp.csr_matrix((cw[nz], (rows, cols.ravel())), shape=(lattice.size, coarse_lattice.size))
            P = sp.kron(P_nodes, sp.identity(d, format="csr"), format="csr")[keep]
            used = np.flatnonzero(np.diff(P.tocsc().indptr) > 0)
            P = P[:, used].tocsr()
            P.sort_indices()
            out.append(P)
            shape, lattice, keep = coarse_shape, coarse_lattice, used
        return out


class _MultigridCG(LinearSolver):
    """A :class:`Multigrid`'s PCG behind the ``LinearSolver`` interface: ``_factorize`` sets
    ``self.multigrid``; every right-hand side is one ``Multigrid.solve`` to ``rtol``."""

    label = "multigrid CG"

    def __init__(self, rtol: float, maxiter: int) -> None:
        super().__init__()
        self.rtol, self.maxiter = float(rtol), int(maxiter)
        self.multigrid: Multigrid | None = None
        self.last_info: MultigridInfo | None = None

    def _solve(self, B: np.ndarray) -> tuple[np.ndarray, int]:
        X = np.empty_like(B)
        most = 0
        for j in range(B.shape[1]):
            X[:, j], info = self.multigrid.solve(np.ascontiguousarray(B[:, j]), rtol=self.rtol,
                                                 maxiter=self.maxiter)
            self.last_info = info
            most = max(most, info.iterations)
        return X, most

    def _residual_detail(self, residual: float, iterations: int | None) -> str:
        return (f"relative residual {residual:.3g} after {iterations} {self.label} iterations; if the supports "
                f"suffice, try solver = \"direct\"")


class GMGCGSolver(_MultigridCG):
    """:class:`GridMultigrid` PCG behind the ``LinearSolver`` interface (``name = "gmg-cg"``).

    Constructor arguments are those of :class:`GridMultigrid` besides ``A``, plus ``rtol`` and
    ``maxiter``. A later ``factorize`` of a matrix of the same size re-uses the prolongations
    (:meth:`GridMultigrid.update`); each solved column warm-starts from the previous solution.
    """

    name = "gmg-cg"
    label = "GMG-CG"

    def __init__(self, grid_shape_nodes, active_node_index, dofs_per_node: int = 3, free_dofs=None,
                 rtol: float = GMG_RTOL, maxiter: int = GMG_MAX_ITERATIONS, **options) -> None:
        super().__init__(rtol, maxiter)
        self._grid = (grid_shape_nodes, active_node_index, dofs_per_node, free_dofs)
        self.options = options

    def _factorize(self, A: sp.csr_matrix) -> None:
        if self.multigrid is not None and self.multigrid.levels[0].A.shape == A.shape:
            self.multigrid.update(A)
        else:
            shape, index, d, free = self._grid
            self.multigrid = GridMultigrid(A, shape, index, d, free, **self.options)


# --------------------------------------------------------------------------------------------
# kernels


def _csr_rect(P) -> sp.csr_matrix:
    """A prolongation as CSR float64 with sorted indices."""
    P = sp.csr_matrix(P, dtype=np.float64)
    P.sum_duplicates()
    P.sort_indices()
    return P


def _csr(A) -> sp.csr_matrix:
    if not sp.issparse(A):
        raise InputError(f"expected a scipy.sparse matrix, got {type(A).__name__}")
    A = sp.csr_matrix(A, dtype=np.float64)
    if A.shape[0] != A.shape[1]:
        raise InputError(f"the matrix must be square, got shape {A.shape}")
    A.sum_duplicates()
    A.sort_indices()
    return A


def _matvec(A: sp.csr_matrix, x: np.ndarray) -> np.ndarray:
    """``A @ x`` for CSR ``A`` (n, n), ``x`` (n,): scipy's serial kernel. A numba parallel CSR loop
    took 32-58 ms against scipy's 16-24 ms at 16M entries on the shared 2-core machine."""
    return A @ x


@numba.njit(cache=True)
def _dot(a, b):
    """``a . b`` (serial: a BLAS call wakes its threads, which costs milliseconds on a busy machine)."""
    acc = 0.0
    for i in range(a.shape[0]):
        acc += a[i] * b[i]
    return acc


@numba.njit(cache=True)
def _cg_step(x, r, p, q, alpha):
    """In place ``x += alpha p``, ``r -= alpha q``; returns ``r . r``."""
    acc = 0.0
    for i in range(x.shape[0]):
        x[i] += alpha * p[i]
        r[i] -= alpha * q[i]
        acc += r[i] * r[i]
    return acc


def _scaled_update(d, r, dinv, a, c):
    """In place ``d = a d + c (dinv * r)`` (``dinv`` None: ones)."""
    if dinv is None:
        _scaled_update_plain(d, r, a, c)
    else:
        _scaled_update_diag(d, r, dinv, a, c)


@numba.njit(cache=True)
def _scaled_update_plain(d, r, a, c):
    for i in range(d.shape[0]):
        d[i] = a * d[i] + c * r[i]


@numba.njit(cache=True)
def _scaled_update_diag(d, r, dinv, a, c):
    for i in range(d.shape[0]):
        d[i] = a * d[i] + c * dinv[i] * r[i]


def _lambda_max(A: sp.csr_matrix, dinv: np.ndarray, steps: int = LANCZOS_STEPS) -> float:
    """Largest eigenvalue of ``D^-1 A`` (D = diag A) by Lanczos on ``D^-1/2 A D^-1/2``."""
    n = A.shape[0]
    s = np.sqrt(dinv)
    rng = np.random.default_rng(0)
    v = rng.standard_normal(n)
    v /= np.linalg.norm(v)
    v_prev = np.zeros(n)
    alphas, betas = [], []
    beta = 0.0
    for _ in range(min(steps, n)):
        w = s * _matvec(A, s * v) - beta * v_prev
        alpha = _dot(w, v)
        w -= alpha * v
        alphas.append(alpha)
        beta = float(np.sqrt(_dot(w, w)))
        if beta <= 1e-12 * abs(alpha):
            break
        betas.append(beta)
        v_prev, v = v, w / beta
    k = len(alphas)
    T = np.diag(alphas) + np.diag(betas[:k - 1], 1) + np.diag(betas[:k - 1], -1)
    return float(np.linalg.eigvalsh(T)[-1])


# --------------------------------------------------------------------------------------------
# P2 elements over their P1 subspace


#: Relative tolerance of :class:`P2MultigridCGSolver`: two orders below the 1e-6 a solution must
#: reach (``solvers.MAX_RELATIVE_RESIDUAL``); the compliance is then exact to ~1e-10.
P2MG_RTOL = 1e-8

#: Most iterations of :class:`P2MultigridCGSolver`.
P2MG_MAX_ITERATIONS = 1000


class AMGCycle:
    """One smoothed-aggregation AMG V-cycle (pyamg, ``solvers.AMG_OPTIONS``) as a level's
    approximate inverse: SPD, ``factorize(A)`` then ``solve(b)``. ``near_null_space (n, k)``: the
    rigid-body modes of the level's DOFs."""

    def __init__(self, near_null_space: np.ndarray | None) -> None:
        self.near_null_space = near_null_space
        self.hierarchy = None
        self._cycle = None

    def factorize(self, A) -> None:
        import pyamg

        from stressform.linalg.solvers import AMG_OPTIONS

        self.hierarchy = pyamg.smoothed_aggregation_solver(_csr(A), B=self.near_null_space, **AMG_OPTIONS)
        self._cycle = self.hierarchy.aspreconditioner(cycle="V")

    def solve(self, b: np.ndarray) -> np.ndarray:
        return self._cycle @ b


class P2MultigridCGSolver(_MultigridCG):
    """CG for quadratic (P2) elements preconditioned by a two-level V-cycle: Chebyshev smoothing
    on the P2 matrix and, for the coarse correction, one AMG V-cycle on its P1 subspace (the
    Galerkin ``P^T A P`` of the vertex DOFs, ``P`` the linear interpolation of the vertex values
    to the mid-edge nodes: the P1 stiffness on the same tets). The AMG hierarchy is built for the
    P1 matrix only (~1/7 of the DOFs), so memory stays near that of the matrix itself.

    Parameters
    ----------
    prolongation : (n, n1) sparse
        Free P2 DOFs from free P1 (vertex) DOFs.
    coarse_near_null_space : (n1, 6) float64
        Rigid-body modes of the free vertex DOFs (AMG's near-null-space).
    rtol, maxiter : CG stops at ``||r|| <= rtol ||b||`` or after ``maxiter`` iterations.
    smoother, degree : the P2 level's smoother (:class:`Multigrid`).
    """

    name = "p2mg-cg"
    label = "P2-multigrid CG"

    def __init__(self, prolongation, coarse_near_null_space: np.ndarray | None, rtol: float = P2MG_RTOL,
                 maxiter: int = P2MG_MAX_ITERATIONS, smoother: str = "chebyshev", degree: int | None = None) -> None:
        super().__init__(rtol, maxiter)
        self.prolongation = prolongation
        self.coarse_near_null_space = coarse_near_null_space
        self.smoother, self.degree = smoother, degree

    def _factorize(self, A: sp.csr_matrix) -> None:
        if self.prolongation.shape[0] != A.shape[0]:
            raise InputError(f"the prolongation has {self.prolongation.shape[0]} rows, the matrix {A.shape[0]}")
        self.multigrid = Multigrid(A, [self.prolongation], self.smoother, self.degree,
                                   coarse=AMGCycle(self.coarse_near_null_space), warm_start=False)
        self.multigrid.name = self.name
