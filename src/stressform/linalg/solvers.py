"""Solvers for symmetric positive definite sparse systems ``A x = b`` behind one interface.

``A`` is a stiffness matrix restricted to the free DOFs: SPD when the supports stop every rigid-body
motion and mechanism. Three implementations share :class:`LinearSolver` (factorize once, solve many):

- :class:`PardisoSolver` -- sparse Cholesky of MKL PARDISO (pypardiso, x86_64 only); the symbolic
  analysis (ordering) is kept and re-used while the sparsity pattern does not change.
- :class:`AMGCGSolver` -- conjugate gradients preconditioned by one V-cycle of smoothed-aggregation
  AMG (pyamg) whose near-null-space is the rigid-body modes (:func:`stressform.linalg.rigid.rigid_body_modes`).
- :class:`SuperLUSolver` -- scipy's SuperLU, the fallback where PARDISO is unavailable.

:func:`make_solver` picks one by size (``kind="auto"``), :func:`solve` is the one-call form. Every
solve checks its relative residual ``||A x - b|| / ||b||`` and raises
:class:`~stressform.errors.UnsolvableError` rather than return a wrong answer.

Measured reference (2-core, 24 GB x86_64 machine): 3D hex elasticity at 209k DOFs took 10 s and
5.3 GB peak with PARDISO, 10 s with SA-AMG-CG; SuperLU took 177 s at 90k DOFs. See
bench/bench_solvers.py and bench/results/solvers.md for P1 tetrahedra.
"""

from __future__ import annotations

import inspect
import logging
import math
import os
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from stressform.errors import InputError, UnsolvableError

logger = logging.getLogger(__name__)

#: Largest accepted relative residual ``||A x - b|| / ||b||`` of a solve. Supported P1 stiffness
#: matrices gave 1e-12..1e-11 (boxes) and up to 7e-8 (PARDISO on a solid slab with L/t = 1000);
#: a singular one gives O(1). Anything above 1e-6 is not a displacement field worth reporting.
MAX_RELATIVE_RESIDUAL = 1e-6

#: Direct solves whose relative residual is above this get up to REFINEMENT_STEPS steps of
#: iterative refinement (x += A^-1 (b - A x) with the kept factor; each costs one back-substitution),
#: continued only while a step at least halves the residual. It repairs an inexact factor; it cannot
#: beat the conditioning: a 3M-DOF thin shell went from 7.0e-7 to 5.4e-7 only.
REFINE_ABOVE_RESIDUAL = 1e-8
REFINEMENT_STEPS = 2
REFINEMENT_MIN_GAIN = 2.0

#: PARDISO matrix type 2, real symmetric positive definite (Cholesky ``L L^T``). A supported stiffness
#: is SPD, so no pivoting is needed; a mechanism shows as a non-positive pivot and PARDISO stops with
#: error -4 instead of perturbing the pivot (type -2, symmetric indefinite ``L D L^T``, perturbs
#: small pivots by 1e-8 and returns a solution with a wrong rigid-body part). Same fill, same speed.
PARDISO_MATRIX_TYPE = 2

#: PARDISO error codes that mean "out of memory" (-2: not enough memory, -9: not enough memory for
#: the out-of-core solver).
PARDISO_MEMORY_ERRORS = (-2, -9)

#: PARDISO error code of a zero or negative pivot in the Cholesky factorization: the matrix is not
#: positive definite, i.e. the structure has a mechanism or too few supports.
PARDISO_NOT_POSITIVE_DEFINITE = -4

#: Default relative tolerance of AMG-preconditioned CG on ``||r|| / ||b||``: four orders below
#: MAX_RELATIVE_RESIDUAL so that the solution agrees with a direct solve to ~1e-8 on well-posed
#: problems; CG converges linearly with SA-AMG, so the two digits beyond 1e-8 cost ~20% more
#: iterations (15 -> 18 on a 15k-DOF P1 tet cantilever).
AMG_RTOL = 1e-10

#: Most CG iterations before AMG-CG gives up. SA-AMG with rigid-body modes needs 15-50 iterations on
#: 3D elasticity up to 2e5 DOFs (bench/results/solvers.md); 500 leaves room for badly conditioned
#: cases (high stiffness contrast) and bounds the time lost on a singular system (~20 s at 1e5 DOFs).
AMG_MAX_ITERATIONS = 500

#: pyamg settings for 3D elasticity with the rigid-body modes as near-null-space, measured on P1 tets
#: (cantilever boxes, 1.2k / 15k / 95k DOFs, CG to 1e-10): 'symmetric' strength with energy-
#: minimizing prolongation smoothing took 14 / 18 / 30 iterations against 19 / 29 / 50 for pyamg's
#: default Jacobi smoothing, for ~2x the setup time and ~35% less time in all at 95k DOFs.
#: 'evolution' strength took 30% fewer iterations at 95k DOFs but 2.4x the operator complexity and
#: twice the time; block Gauss-Seidel (3x3) smoothing and BSR input did not reduce iterations and
#: were slower. The default smoother (symmetric Gauss-Seidel) keeps the V-cycle symmetric, as CG
#: requires.
AMG_OPTIONS = {"strength": "symmetric", "smooth": "energy"}

#: SuperLU column ordering: minimum degree on the structure of A^T + A suits a symmetric matrix
#: (33% less fill and 2.4x faster than COLAMD on a 15k-DOF P1 tet problem).
SUPERLU_ORDERING = "MMD_AT_PLUS_A"

#: Largest system for which ``kind="auto"`` uses PARDISO, by ``dimension_hint`` (a speed crossover;
#: memory is checked separately). Volumes (3D fill: factor ~ n^(4/3) entries, time ~ n^2): on the
#: 2-core reference machine PARDISO and SA-AMG-CG tie at ~100k DOFs for P1 tets (bench, best runs of
#: a shared VM: 4.3-8.1 s vs 3.9-9.3 s at 95k, 16-24 s vs 7.5-9.6 s at 202k) and at ~209k for
#: trilinear hexes (10 s each, more fill per DOF but also more CG work); 150k sits between,
#: keeping the direct solver -- insensitive to conditioning (stiffness contrast, thin walls) and
#: cheap to re-solve for more load cases -- where it costs at most ~1.5x. Surfaces (2D-like fill:
#: factor ~ n log n entries): PARDISO factorized 540k DOFs of a thin slab in 3.6 s / 1.2 GB, while
#: AMG-CG converges slowly on bending-dominated thin shells (condition ~ (L/t)^2), so the direct
#: solver is kept for surfaces as long as its factor fits in memory (no DOF limit): on a 1M-triangle
#: shell (3M DOFs) AMG-CG stalled at relative residual 0.4 after 500 iterations (bench_core.py).
DIRECT_MAX_DOFS = {"volume": 150_000, "surface": math.inf}

#: Fill model ``nnz(L) ~ coefficient * (nnz(A)/n) * f(n)`` with ``f = n^(4/3)`` (volume, nested
#: dissection in 3D) or ``n log2 n`` (surface). Measured nnz(L) over (nnz/n) f(n) with PARDISO/METIS
#: on P1 tets: 0.30..0.43 (volume: boxes 15k..200k DOFs), 0.35..0.41 (thin slabs 60k..540k DOFs);
#: 0.5 is the conservative round-up (it also matches the 5.3 GB hex reference).
FILL_COEFFICIENT = {"volume": 0.5, "surface": 0.5}

#: Bytes of PARDISO memory per factor entry: 8 for the value plus supernode indices and work
#: storage; measured iparm(17) / nnz(L) = 8.3 bytes on P1 tets, rounded up.
BYTES_PER_FACTOR_ENTRY = 9.0

#: Bytes per entry of A that the direct solve adds besides the factor: the upper triangle copy
#: (value + index, half the entries) and PARDISO's 1-based index copies.
BYTES_PER_MATRIX_ENTRY = 16.0

#: Share of physical memory the estimated factorization may use under ``kind="auto"``; the rest is
#: left to the mesh, the assembled matrix, element arrays and whatever else runs. Surfaces (shells,
#: thin walls) get more: AMG-CG is unreliable on them (it stalled on a 3M-DOF shell) and the fill
#: estimate is ~1.5x the real factor; a PARDISO that still runs out of memory falls back to AMG.
DIRECT_MEMORY_FRACTION = {"volume": 0.5, "surface": 0.8}

#: Physical memory assumed when the OS does not tell (bytes).
DEFAULT_PHYSICAL_MEMORY = 8 * 2**30

SOLVER_KINDS = ("auto", "direct", "amg", "superlu")
DIMENSION_HINTS = ("surface", "volume")

#: A failed solve is put down to ill-scaling, not to a mechanism, when the matrix's positive
#: diagonal entries span more than ILL_SCALED_SPAN, or one lies outside ILL_SCALED_LIMITS, or the
#: loads over the least diagonal entry (a displacement scale) exceed ILL_SCALED_LIMITS[1]. Supported
#: shells of the shipped examples span 4e2..3e7 (translations against rotations, N/m against N m);
#: coordinates x1e30 span ~1e60; E = 1e-300 gives entries ~1e-297; double precision has 16 digits.
ILL_SCALED_SPAN = 1e20
ILL_SCALED_LIMITS = (1e-150, 1e150)

#: A rigid-body mode (restricted to the free DOFs) counts as free when ``||A r|| / ||r||`` is below
#: this fraction of the largest diagonal entry (a supported mode is held with O(diagonal) stiffness).
FREE_MODE_RTOL = 1e-9


class _Singular(Exception):
    """A factorization found the matrix singular; ``LinearSolver.factorize`` turns it into the
    UnsolvableError of ``_unsolvable``."""


def _unsolvable(A: sp.csr_matrix, found: str, B: np.ndarray | None = None,
                near_null_space: np.ndarray | None = None) -> UnsolvableError:
    """The error of a solve that failed with ``found`` (what the solver saw), saying what the
    matrix ``A`` (and loads ``B``, rigid-body modes ``near_null_space`` on the free DOFs) show:

    - ill-scaled: the diagonal spans more than ``ILL_SCALED_SPAN`` or leaves ``ILL_SCALED_LIMITS``,
      or the loads are that far from the stiffness -- a units slip, not missing supports;
    - free rigid-body motion: a combination of the rigid-body modes has no stiffness -- add supports
      (``rigid.check_supported`` names the motion before the solve where the mesh is known);
    - else a mechanism that is no rigid motion of the whole: parts joined at one node or along a
      hinge line, or a part no support holds.
    """
    d = A.diagonal()
    positive = d[(d > 0) & np.isfinite(d)]
    overflow = not np.all(np.isfinite(A.data))
    lo, hi = (float(positive.min()), float(positive.max())) if positive.size else (0.0, 0.0)
    span = f"diagonal stiffness entries span {lo:.1e}..{hi:.1e}"
    bmax = float(np.abs(B).max()) if B is not None and B.size else 0.0
    if overflow or positive.size and (hi > ILL_SCALED_SPAN * lo or lo < ILL_SCALED_LIMITS[0] or hi > ILL_SCALED_LIMITS[1]):
        why = (f"the matrix is ill-scaled ({span}), which no support fixes; check the units of material.E, "
               "geometry.thickness and the coordinates (geometry.units, geometry.scale)")
        return UnsolvableError(f"the stiffness matrix cannot be solved ({found}): {why}")
    if positive.size and bmax > ILL_SCALED_LIMITS[1] * lo:
        why = (f"the loads (up to {bmax:.1e}) are ill-scaled against the stiffness ({span}): the displacements "
               "overflow; check the units of the loads")
        return UnsolvableError(f"the stiffness matrix cannot be solved ({found}): {why}")
    free = _free_rigid_modes(A, near_null_space, hi)
    if free:
        return UnsolvableError(f"the stiffness matrix is singular ({found}; {span}): {free} rigid-body "
                               "motion(s) have no stiffness, the supports leave the structure free to move; "
                               "add supports")
    held = "; the rigid-body motions are held" if near_null_space is not None else ""
    return UnsolvableError(f"the stiffness matrix is singular ({found}; well scaled, {span}{held}): the "
                           "structure has a mechanism -- a part joined to the rest at one node or along a "
                           "hinge line, or a part no support holds; connect the parts or add supports")


def _free_rigid_modes(A: sp.csr_matrix, modes: np.ndarray | None, scale: float) -> int:
    """How many independent combinations of ``modes`` (n, k) ``A`` leaves without stiffness."""
    if modes is None or modes.shape[0] != A.shape[0] or modes.shape[0] == 0 or not scale > 0:
        return 0
    u, s, _ = np.linalg.svd(np.asarray(modes, dtype=np.float64), full_matrices=False)
    basis = u[:, s > 1e-12 * s.max()] if s.size and s.max() > 0 else u[:, :0]
    if basis.shape[1] == 0:
        return 0
    stiffness = np.linalg.svd(A @ basis, compute_uv=False)
    return int(np.sum(stiffness < FREE_MODE_RTOL * scale))


@dataclass
class SolveInfo:
    """What a solve did, for logs and result.json.

    Attributes
    ----------
    name : str
        ``"pardiso"``, ``"amg-cg"`` or ``"superlu"``.
    relative_residual : float
        ``max_j ||A x_j - b_j|| / ||b_j||`` over the right-hand sides (0 for zero ones).
    iterations : int or None
        CG iterations (the largest over the right-hand sides); None for direct solvers.
    factor_time : float
        Seconds of the last ``factorize`` (AMG: building the hierarchy).
    solve_time : float
        Seconds of this solve.
    """

    name: str
    relative_residual: float
    iterations: int | None
    factor_time: float
    solve_time: float


class LinearSolver(ABC):
    """Factorize an SPD sparse matrix once, then solve for any number of right-hand sides.

    ``factorize(A)`` prepares the solver for ``A`` (n, n); ``solve(b)`` returns ``x`` with
    ``A x = b`` for ``b`` (n,) or (n, k) and records :attr:`info`. Subclasses implement
    ``_factorize`` and ``_solve``; the checks (shape, finite values, positive diagonal, residual) are
    here, once. The solver keeps a reference to ``A`` for the residual check: build a new matrix
    (e.g. ``AssemblyPattern.matrix``) rather than change ``A.data`` in place between the calls.
    """

    name: str = "abstract"

    def __init__(self) -> None:
        self.info: SolveInfo | None = None
        #: rigid-body modes on the free DOFs (n, k) or None: AMG's near-null-space, and what the
        #: message of a failed solve tests for free rigid-body motion (``make_solver`` sets it)
        self.near_null_space: np.ndarray | None = None
        self._matrix: sp.csr_matrix | None = None
        self._factor_time = 0.0
        self._refinement_futile = False

    def factorize(self, A) -> None:
        """Factorize ``A`` (n, n) sparse SPD (only its upper triangle is read by PARDISO).

        Raises
        ------
        UnsolvableError
            If a diagonal entry is not positive (a DOF with no stiffness) or the factorization
            finds the matrix singular.
        """
        A = _system_matrix(A)
        start = time.perf_counter()
        previous = self._matrix
        if previous is None or previous.shape != A.shape or previous.nnz != A.nnz:
            # futility is a property of the matrix's conditioning: kept while the same mesh is
            # re-factorized with new values (an optimizer), tried again on a new one
            self._refinement_futile = False
        self._matrix = None
        if A.shape[0] > 0:
            try:
                self._factorize(A)
            except _Singular as exc:
                raise _unsolvable(A, str(exc), None, self.near_null_space) from exc
        self._matrix = A
        self._factor_time = time.perf_counter() - start
        logger.debug("%s: factorized n=%d nnz=%d in %.3f s", self.name, A.shape[0], A.nnz, self._factor_time)

    def solve(self, b: np.ndarray) -> np.ndarray:
        """Solve ``A x = b`` with the last factorized ``A``.

        Parameters
        ----------
        b : (n,) or (n, k) float64
            Right-hand side(s).

        Returns
        -------
        x : same shape as ``b``, float64

        Raises
        ------
        UnsolvableError
            If the relative residual is not finite or above ``MAX_RELATIVE_RESIDUAL``.
        """
        if self._matrix is None:
            raise RuntimeError(f"{self.name}: call factorize(A) before solve(b)")
        A = self._matrix
        b = np.asarray(b, dtype=np.float64)
        if b.ndim not in (1, 2) or b.shape[0] != A.shape[0]:
            raise ValueError(f"right-hand side of shape {b.shape} does not fit a matrix of shape {A.shape}")
        if not np.all(np.isfinite(b)):
            raise ValueError("the right-hand side has non-finite entries")
        B = b[:, None] if b.ndim == 1 else b
        with np.errstate(over="ignore"):              # loads near the float limit: the residual says so
            bnorm = np.linalg.norm(B, axis=0)
        X = np.zeros_like(B)
        nonzero = bnorm > 0
        start = time.perf_counter()
        iterations = None
        if np.any(nonzero):
            X[:, nonzero], iterations = self._solve(np.asfortranarray(B[:, nonzero]))
        residual = _relative_residual(A, X[:, nonzero], B[:, nonzero], bnorm[nonzero])
        if iterations is None and np.any(nonzero) and not self._refinement_futile:
            # a direct solve: refine while it helps; once a step fails to gain REFINEMENT_MIN_GAIN
            # the residual is at the conditioning limit of this matrix (thin shells), and later
            # solves with this matrix, or new values on its pattern, skip refinement
            for _ in range(REFINEMENT_STEPS):
                if not (residual > REFINE_ABOVE_RESIDUAL) or not np.isfinite(residual):
                    break
                Xn = X[:, nonzero]
                R = np.asfortranarray(B[:, nonzero] - A @ Xn)
                trial = Xn + self._solve(R)[0]
                refined = _relative_residual(A, trial, B[:, nonzero], bnorm[nonzero])
                if not refined < residual:
                    self._refinement_futile = True
                    break
                gain = residual / refined
                X[:, nonzero], residual = trial, refined
                if gain < REFINEMENT_MIN_GAIN:
                    self._refinement_futile = True
                    break
        solve_time = time.perf_counter() - start
        self.info = SolveInfo(self.name, residual, iterations, self._factor_time, solve_time)
        logger.debug("%s: solved %d rhs in %.3f s, relative residual %.2e, iterations %s",
                     self.name, B.shape[1], solve_time, residual, iterations)
        if not (residual <= MAX_RELATIVE_RESIDUAL):   # also catches NaN
            found = (f"the solve did not converge: {self._residual_detail(residual, iterations)}, above the "
                     f"limit {MAX_RELATIVE_RESIDUAL:g}" if np.isfinite(residual)
                     else "the solution is not finite (an overflow)")
            raise _unsolvable(A, found, B, self.near_null_space)
        return X.reshape(b.shape)

    def _residual_detail(self, residual: float, iterations: int | None) -> str:
        return f"relative residual {residual:.3g}"

    @abstractmethod
    def _factorize(self, A: sp.csr_matrix) -> None:
        """Prepare for ``A`` (n, n) CSR float64 with sorted indices and positive diagonal."""

    @abstractmethod
    def _solve(self, B: np.ndarray) -> tuple[np.ndarray, int | None]:
        """Return ``X`` (n, k) for ``B`` (n, k) Fortran-ordered, and the iteration count or None."""


class PardisoSolver(LinearSolver):
    """Sparse Cholesky of MKL PARDISO through pypardiso (x86_64 only).

    The matrix type is ``PARDISO_MATRIX_TYPE`` (SPD), so only the upper triangle is passed. The
    phases are called one by one: 11 (ordering and symbolic analysis) only when the sparsity
    pattern changes, 22 (numerical factorization) on every :meth:`factorize`, 33 (forward/backward
    substitution) on every :meth:`solve`. :attr:`analyses` counts the symbolic analyses done.

    Raises
    ------
    ImportError
        On construction, if pypardiso or its MKL library cannot be loaded.
    """

    name = "pardiso"

    def __init__(self) -> None:
        super().__init__()
        try:
            import pypardiso
        except ImportError as exc:   # pragma: no cover - depends on the platform
            raise ImportError("the direct solver needs pypardiso (MKL PARDISO, x86_64 only): "
                              "pip install pypardiso, or use solver = \"amg\" or \"superlu\"") from exc
        from pypardiso.pardiso_wrapper import PyPardisoError

        self._error = PyPardisoError
        # Loading MKL takes ~0.1 s, so one handle serves all factorizations of this solver.
        self._handle = pypardiso.PyPardisoSolver()
        # pypardiso looks for MKL with a recursive glob over sys.prefix on every construction
        # (0.2 s each); naming the library it found lets later solvers skip the search
        lib = getattr(self._handle.libmkl, "_name", None)
        if lib and "PYPARDISO_MKL_RT" not in os.environ:
            os.environ["PYPARDISO_MKL_RT"] = lib
        self._handle.set_matrix_type(PARDISO_MATRIX_TYPE)
        self._upper: sp.csr_matrix | None = None
        self._upper_map: tuple | None = None
        self._analysed = False
        self.analyses = 0
        self.factor_entries: int | None = None

    def _upper_triangle(self, A: sp.csr_matrix) -> sp.csr_matrix:
        """The upper triangle of ``A`` as sorted CSR; where ``A`` has the pattern of the previous
        call (an optimizer re-factorizing one mesh), one gather of ``A.data`` instead of sp.triu
        (0.8 s at 33M entries)."""
        cached = self._upper_map
        if (cached is not None and cached[0].shape == A.indptr.shape and cached[1].shape == A.indices.shape
                and np.array_equal(cached[0], A.indptr) and np.array_equal(cached[1], A.indices)):
            take, indices, indptr = cached[2:]
            return sp.csr_matrix((A.data[take], indices, indptr), shape=A.shape)
        marker = sp.csr_matrix((np.arange(1, A.nnz + 1, dtype=np.float64), A.indices, A.indptr), shape=A.shape)
        upper = sp.triu(marker, format="csr")
        upper.sort_indices()
        take = upper.data.astype(np.int64) - 1
        self._upper_map = (A.indptr.copy(), A.indices.copy(), take, upper.indices, upper.indptr)
        return sp.csr_matrix((A.data[take], upper.indices, upper.indptr), shape=A.shape)

    def _factorize(self, A: sp.csr_matrix) -> None:
        upper = self._upper_triangle(A)
        same_pattern = (self._analysed and self._upper is not None
                        and self._upper.shape == upper.shape
                        and np.array_equal(self._upper.indptr, upper.indptr)
                        and np.array_equal(self._upper.indices, upper.indices))
        if not same_pattern:
            self.release()
            self._analysed = True
            self._phase(11, upper)
            self.analyses += 1
        try:
            self._phase(22, upper)
        except BaseException:
            self._upper = None
            raise
        self._upper = upper
        # iparm(18): number of nonzeros in the factor (output of phase 11/22).
        self.factor_entries = int(self._handle.iparm[17])

    def _solve(self, B: np.ndarray) -> tuple[np.ndarray, None]:
        return self._phase(33, self._upper, B), None

    def _phase(self, phase: int, upper: sp.csr_matrix, B: np.ndarray | None = None) -> np.ndarray:
        """Run one PARDISO phase on ``upper`` (n, n) with right-hand sides ``B`` (n, k) F-order."""
        if B is None:
            B = np.zeros((upper.shape[0], 1), order="F")
        self._handle.set_phase(phase)
        try:
            # pypardiso's public solve()/factorize() always run phase 12/13 (a new symbolic
            # analysis) and keep a copy of A to compare; _call_pardiso runs exactly one phase.
            return self._handle._call_pardiso(upper, B)
        except self._error as exc:
            if exc.value in PARDISO_MEMORY_ERRORS:
                raise MemoryError(f"PARDISO ran out of memory (error {exc.value}) in phase {phase} "
                                  f"for n={upper.shape[0]}") from exc
            if exc.value == PARDISO_NOT_POSITIVE_DEFINITE:
                raise _Singular("PARDISO found a non-positive pivot") from exc
            raise

    def release(self) -> None:
        """Free PARDISO's internal memory (factor and analysis); the next factorize starts anew."""
        self._upper = None
        if self._analysed:
            self._analysed = False
            self._handle.free_memory(everything=True)   # phase -1
            self._handle.pt[:] = 0                       # a fresh PARDISO handle, as on first use

    def __del__(self):
        try:
            self.release()
        except Exception:   # pragma: no cover - interpreter shutdown
            pass


class AMGCGSolver(LinearSolver):
    """Conjugate gradients preconditioned by a smoothed-aggregation AMG V-cycle (pyamg).

    Parameters
    ----------
    near_null_space : (n, k) float64 or None
        Near-null-space candidates ``B`` for the aggregation, rows matching ``A``: the rigid-body
        modes restricted to the free DOFs (k = 6). None uses pyamg's constant vector, which is poor
        for elasticity (several times more iterations).
    rtol : float
        CG stops when ``||r|| <= rtol ||b||``.
    maxiter : int
        Most CG iterations per right-hand side.
    options : dict or None
        Keyword arguments of ``pyamg.smoothed_aggregation_solver``; default ``AMG_OPTIONS``.
    """

    name = "amg-cg"

    def __init__(self, near_null_space: np.ndarray | None = None, rtol: float = AMG_RTOL,
                 maxiter: int = AMG_MAX_ITERATIONS, options: dict | None = None) -> None:
        super().__init__()
        self.near_null_space = None if near_null_space is None else np.asarray(near_null_space, dtype=np.float64)
        if self.near_null_space is not None and self.near_null_space.ndim == 1:
            self.near_null_space = self.near_null_space[:, None]
        self.rtol = float(rtol)
        self.maxiter = int(maxiter)
        self.options = dict(AMG_OPTIONS if options is None else options)
        self.hierarchy = None
        self._preconditioner = None
        self._last_iterations = 0

    def _factorize(self, A: sp.csr_matrix) -> None:
        import pyamg

        B = self.near_null_space
        if B is not None and B.shape[0] != A.shape[0]:
            raise ValueError(f"near_null_space has {B.shape[0]} rows, the matrix {A.shape[0]}: "
                             "restrict the rigid-body modes to the free DOFs")
        if B is None:
            logger.warning("AMG-CG without near-null-space (rigid-body modes): expect slow convergence")
        self.hierarchy = pyamg.smoothed_aggregation_solver(A, B=B, **self.options)
        self._preconditioner = self.hierarchy.aspreconditioner(cycle="V")
        logger.debug("amg-cg: %d levels, operator complexity %.2f", len(self.hierarchy.levels),
                     self.hierarchy.operator_complexity())

    def _solve(self, B: np.ndarray) -> tuple[np.ndarray, int]:
        from scipy.sparse.linalg import cg

        A = self._matrix
        X = np.empty_like(B)
        most = 0
        for j in range(B.shape[1]):
            count = [0]

            def step(_xk, count=count):
                count[0] += 1

            X[:, j], status = cg(A, B[:, j], M=self._preconditioner, maxiter=self.maxiter, atol=0.0,
                                 callback=step, **{_CG_RTOL_KEYWORD: self.rtol})
            if status != 0:
                logger.warning("amg-cg: CG stopped with status %d after %d iterations", status, count[0])
            most = max(most, count[0])
        self._last_iterations = most
        return X, most

    def _residual_detail(self, residual: float, iterations: int | None) -> str:
        return (f"relative residual {residual:.3g} after {iterations} AMG-CG iterations; if the supports "
                f"suffice, try solver = \"direct\"")


class SuperLUSolver(LinearSolver):
    """Sparse LU of scipy's SuperLU, ordered by ``SUPERLU_ORDERING`` with symmetric mode
    (diagonal pivots preferred), which suits SPD matrices. Slow in 3D; the fallback solver."""

    name = "superlu"

    def __init__(self) -> None:
        super().__init__()
        self._lu = None

    def _factorize(self, A: sp.csr_matrix) -> None:
        from scipy.sparse.linalg import splu

        self._lu = None
        try:
            self._lu = splu(A.tocsc(), permc_spec=SUPERLU_ORDERING, diag_pivot_thresh=0.0,
                            options={"SymmetricMode": True})
        except RuntimeError as exc:   # "Factor is exactly singular"
            raise _Singular(f"SuperLU: {exc}") from exc

    def _solve(self, B: np.ndarray) -> tuple[np.ndarray, None]:
        return self._lu.solve(B), None


class _DirectWithFallback(LinearSolver):
    """PARDISO that turns into AMG-CG if its factorization runs out of memory (``kind="auto"``)."""

    def __init__(self, near_null_space: np.ndarray | None) -> None:
        super().__init__()
        self.active: LinearSolver = PardisoSolver()
        self._near_null_space = near_null_space

    @property
    def name(self) -> str:   # type: ignore[override]
        return self.active.name

    # The checks, residual and refinement of LinearSolver run once, here: the active solver's
    # own factorize/solve would repeat them (a nested refinement tripled the cost of each solve).
    def _factorize(self, A: sp.csr_matrix) -> None:
        self.active._matrix = A
        try:
            self.active._factorize(A)
        except MemoryError as exc:
            if not isinstance(self.active, PardisoSolver):
                raise
            logger.warning("PARDISO ran out of memory for n=%d (%s); falling back to AMG-CG", A.shape[0], exc)
            self.active.release()
            self.active = AMGCGSolver(self._near_null_space)
            self.active._matrix = A
            self.active._factorize(A)

    def _solve(self, B: np.ndarray) -> tuple[np.ndarray, int | None]:
        return self.active._solve(B)

    def _residual_detail(self, residual: float, iterations: int | None) -> str:
        return self.active._residual_detail(residual, iterations)


def direct_memory_estimate(n: int, nnz: int, dimension_hint: str = "volume") -> float:
    """Estimated memory (bytes) of a PARDISO Cholesky factorization of an SPD FE matrix.

    ``nnz(L) = FILL_COEFFICIENT * (nnz / n) * f(n)``, ``f = n^(4/3)`` for ``"volume"`` (3D meshes,
    nested-dissection fill) and ``n log2 n`` for ``"surface"`` (shells: 2D-like graphs), times
    ``BYTES_PER_FACTOR_ENTRY``, plus ``BYTES_PER_MATRIX_ENTRY * nnz``.

    Parameters
    ----------
    n : int
        Order of the matrix (free DOFs).
    nnz : int
        Stored entries of the full (both triangles) matrix.
    dimension_hint : {"surface", "volume"}
    """
    _check_hint(dimension_hint)
    if n <= 0:
        return 0.0
    density = nnz / n
    growth = n ** (4.0 / 3.0) if dimension_hint == "volume" else n * max(math.log2(n), 1.0)
    factor_entries = FILL_COEFFICIENT[dimension_hint] * density * growth
    return BYTES_PER_FACTOR_ENTRY * factor_entries + BYTES_PER_MATRIX_ENTRY * nnz


def make_solver(kind: str, n: int, nnz: int, near_null_space: np.ndarray | None = None,
                dimension_hint: str = "volume") -> LinearSolver:
    """See :func:`_make_solver`; the solver keeps ``near_null_space`` (the message of a failed solve
    tests it for free rigid-body motion)."""
    solver = _make_solver(kind, n, nnz, near_null_space, dimension_hint)
    if solver.near_null_space is None and near_null_space is not None:
        modes = np.asarray(near_null_space, dtype=np.float64)
        solver.near_null_space = modes[:, None] if modes.ndim == 1 else modes
    return solver


def _make_solver(kind: str, n: int, nnz: int, near_null_space: np.ndarray | None = None,
                 dimension_hint: str = "volume") -> LinearSolver:
    """A solver for an SPD system of ``n`` unknowns and ``nnz`` stored entries.

    Parameters
    ----------
    kind : {"auto", "direct", "amg", "superlu"}
        ``"direct"``: PARDISO, or SuperLU (with a warning) where pypardiso cannot be imported.
        ``"auto"``: PARDISO while ``n <= DIRECT_MAX_DOFS[dimension_hint]`` and
        :func:`direct_memory_estimate` fits in ``DIRECT_MEMORY_FRACTION`` of physical memory, else
        AMG-CG; without ``near_null_space`` the DOF limit is dropped (AMG without rigid modes is
        slow), only memory counts. If PARDISO runs out of memory anyway, the solver switches to
        AMG-CG. Without pypardiso, ``"auto"`` is AMG-CG (SuperLU is never chosen automatically).
    n, nnz : int
        Size and stored entries of the matrix to be factorized.
    near_null_space : (n, k) float64 or None
        Rigid-body modes restricted to the free DOFs, for AMG.
    dimension_hint : {"surface", "volume"}
        Fill model of the direct solver: shells are "surface", solids "volume".

    Raises
    ------
    InputError
        For an unknown ``kind``.
    """
    _check_hint(dimension_hint)
    if kind not in SOLVER_KINDS:
        raise InputError(f"unknown solver {kind!r} in [analysis] solver: use one of {', '.join(SOLVER_KINDS)}")
    if kind == "amg":
        return AMGCGSolver(near_null_space)
    if kind == "superlu":
        return SuperLUSolver()
    if kind == "direct":
        try:
            return PardisoSolver()
        except ImportError as exc:
            logger.warning("PARDISO unavailable (%s); using SuperLU, which is much slower in 3D", exc)
            return SuperLUSolver()
    estimate = direct_memory_estimate(n, nnz, dimension_hint)
    budget = DIRECT_MEMORY_FRACTION[dimension_hint] * _physical_memory()
    dof_limit = DIRECT_MAX_DOFS[dimension_hint] if near_null_space is not None else math.inf
    if n <= dof_limit and estimate <= budget:
        try:
            solver = _DirectWithFallback(near_null_space)
        except ImportError as exc:
            logger.info("PARDISO unavailable (%s); using AMG-CG", exc)
        else:
            logger.info("solver auto: PARDISO for n=%d (%s), estimated factor memory %.2f GB of %.2f GB",
                        n, dimension_hint, estimate / 1e9, budget / 1e9)
            return solver
    else:
        logger.info("solver auto: AMG-CG for n=%d (%s; direct limit %s DOFs, estimated factor memory "
                    "%.2f GB of %.2f GB)", n, dimension_hint, dof_limit, estimate / 1e9, budget / 1e9)
    return AMGCGSolver(near_null_space)


def solve(A, b: np.ndarray, kind: str = "auto", near_null_space: np.ndarray | None = None,
          dimension_hint: str = "volume") -> tuple[np.ndarray, SolveInfo]:
    """Solve the SPD system ``A x = b`` once: :func:`make_solver`, factorize, solve.

    Parameters
    ----------
    A : (n, n) sparse SPD float64
    b : (n,) or (n, k) float64
    kind, near_null_space, dimension_hint
        As in :func:`make_solver`.

    Returns
    -------
    x : same shape as ``b``
    info : SolveInfo
    """
    A = _system_matrix(A)
    solver = make_solver(kind, A.shape[0], A.nnz, near_null_space, dimension_hint)
    solver.factorize(A)
    x = solver.solve(b)
    return x, solver.info


def _system_matrix(A) -> sp.csr_matrix:
    """``A`` as CSR float64 with sorted indices, checked square, finite, with positive diagonal."""
    if not sp.issparse(A):
        raise TypeError(f"expected a scipy.sparse matrix, got {type(A).__name__}")
    A = sp.csr_matrix(A, dtype=np.float64)
    if A.shape[0] != A.shape[1]:
        raise ValueError(f"the matrix must be square, got shape {A.shape}")
    if not A.has_sorted_indices:
        A = A.copy()
        A.sort_indices()
    if not np.all(np.isfinite(A.data)):
        raise _unsolvable(A, "the matrix has non-finite entries, an overflow")
    diagonal = A.diagonal()
    no_stiffness = np.flatnonzero(~(diagonal > 0))
    if no_stiffness.size:
        raise _unsolvable(A, f"{no_stiffness.size} DOFs, first {no_stiffness[0]}, have no stiffness")
    return A


def _relative_residual(A: sp.csr_matrix, X: np.ndarray, B: np.ndarray, bnorm: np.ndarray) -> float:
    """``max_j ||A X_j - B_j|| / bnorm_j`` for X, B (n, k); 0 for k = 0; inf if X is not finite."""
    if B.shape[1] == 0:
        return 0.0
    if not np.all(np.isfinite(X)):
        return math.inf
    with np.errstate(over="ignore", invalid="ignore"):   # an overflowing residual is inf: the solve failed
        return float(np.max(np.linalg.norm(A @ X - B, axis=0) / bnorm))


def _check_hint(dimension_hint: str) -> None:
    if dimension_hint not in DIMENSION_HINTS:
        raise ValueError(f"dimension_hint must be one of {DIMENSION_HINTS}, got {dimension_hint!r}")


def _physical_memory() -> float:
    """Physical memory of this machine in bytes (``DEFAULT_PHYSICAL_MEMORY`` if unknown)."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):   # pragma: no cover - non-POSIX
        return float(DEFAULT_PHYSICAL_MEMORY)


def _cg_rtol_keyword() -> str:
    """scipy >= 1.12 calls the relative tolerance of cg ``rtol``; older versions ``tol``."""
    from scipy.sparse.linalg import cg

    return "rtol" if "rtol" in inspect.signature(cg).parameters else "tol"


_CG_RTOL_KEYWORD = _cg_rtol_keyword()
