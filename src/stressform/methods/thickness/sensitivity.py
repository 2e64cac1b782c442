"""Shell stresses and their exact derivatives with respect to thickness variables (paper 003 §4.3).

The shell is the core's facet element with ``K_e(t_e) = t_e Km_e + t_e^3 Kb_e`` (paper 003 eq. 4,
appendix B). Element thicknesses are a linear map of the design variables, ``t = A z + t0``
(``A`` (m, n_z): triangle thickness = mean of its vertices', each vertex a patch value or its own,
§4.1). For a stress point ``c`` (element e, face side s = +-1, load case q) the von Mises stress of
the plane stress ``sigma = D (eps_m + s t_e/2 kappa)`` depends on z through the displacements and
through the fibre height ``s t_e/2``:

    d vm_c / dz = a_c . du/dz + b_c A[e, :],   du/dz = -K^-1 G,   G = d(K u)/dz      (eqs. 9-11)

with ``a_c = (V sigma / vm)^T D (Bm + s t_e/2 Bk)`` (18 DOFs of element e), ``b_c = (V sigma / vm)
. s/2 D kappa`` and ``G[:, j] = sum_e A[e, j] (Km_e + 3 t_e^2 Kb_e) u_e`` (appendix B, eqs. 24 and
26). For a set of *measures* -- linear combinations ``sum_c W[k, c] vm_c`` of stress points -- the
Jacobian is ``J = -S^T K^-1 G + (W b) A`` with ``S = sum_c W[k, c] a_c``. It is evaluated by the
**direct** method (solve ``K Y = G``, one solve per variable) when variables are fewer than
measures, else by the **adjoint** method (solve ``K L = S``, one per measure); both use the one
factorization of K. Nothing here is a finite difference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ...fem.assembly import AssemblyPattern, node_dofs
from ...fem.shell import shell_element_stiffness_parts, shell_strain_operators
from ...linalg import rigid_body_modes
from ...linalg.solvers import make_solver

#: Von Mises quadratic form in plane stress [s_xx, s_yy, s_xy]: vm^2 = s^T VM_FORM s.
#: Extra iterative-refinement steps of every solve (see ShellThicknessModel._solve). Each step costs a
#: solve; two take the small entries of a thin shell's sensitivities from ~1e-3 to ~1e-6 relative
#: accuracy (the gradient test uses them); the optimizer needs none.
REFINEMENT_STEPS = 0

VM_FORM = np.array([[1.0, -0.5, 0.0], [-0.5, 1.0, 0.0], [0.0, 0.0, 3.0]])


def plane_stress_matrix(E: float, nu: float) -> np.ndarray:
    """Plane-stress elasticity (3, 3) for [e_xx, e_yy, g_xy] (Pa), paper 003 eq. 21."""
    s = E / (1.0 - nu**2)
    return s * np.array([[1.0, nu, 0.0], [nu, 1.0, 0.0], [0.0, 0.0, 0.5 * (1.0 - nu)]])


@dataclass
class ShellState:
    """The solved shell at one thickness field.

    t : (m,) element thickness (m). U : (ndof, nc) displacements per load case.
    sigma : (nc, m, 2, 3) plane stress per case, element, side (top = e3 side, bottom), element
    frame (Pa). vm : (nc, m, 2) von Mises (Pa) times the model's ``stress_factor``. solver : name and
    residual of the solve.
    """

    t: np.ndarray
    U: np.ndarray
    sigma: np.ndarray
    vm: np.ndarray
    compliance: np.ndarray
    solver: dict
    eps: np.ndarray      # (nc, m, 3) membrane strain
    kappa: np.ndarray    # (nc, m, 3) curvature

    @property
    def max_von_mises(self) -> float:
        return float(self.vm.max())


class ShellThicknessModel:
    """A shell whose element thicknesses change; factorize once per thickness, solve many.

    Parameters
    ----------
    points : (n, 3) float64
        Mid-surface vertices (m).
    F : (m, 3) int64
        Triangles.
    youngs_modulus, poisson_ratio : float
        Material (Pa, -).
    constrained : (6n,) bool
        Fixed DOFs (zero displacement).
    loads : (6n, nc) float64
        One load vector per load case (N), independent of the thickness.
    solver : str
        ``[analysis] solver`` kind ("auto", "direct", "amg", "superlu").
    refinement_steps : int
        Extra iterative-refinement steps of every solve with the kept factor.
    """

    def __init__(self, points: np.ndarray, F: np.ndarray, youngs_modulus: float, poisson_ratio: float,
                 constrained: np.ndarray, loads: np.ndarray, solver: str = "auto",
                 refinement_steps: int = REFINEMENT_STEPS):
        self.refinement_steps = int(refinement_steps)
        self.points = np.asarray(points, dtype=np.float64)
        self.F = np.asarray(F, dtype=np.int64)
        self.ndof = 6 * len(self.points)
        self.Km, self.Kb = shell_element_stiffness_parts(self.points, self.F, youngs_modulus, poisson_ratio)
        Bm, Bk, _ = shell_strain_operators(self.points, self.F)
        self.D = plane_stress_matrix(youngs_modulus, poisson_ratio)
        self.Bm, self.Bk = Bm, Bk
        self.DBm = np.einsum("ij,mjk->mik", self.D, Bm)
        self.DBk = np.einsum("ij,mjk->mik", self.D, Bk)
        self.edofs = node_dofs(self.F, 6)
        self.pattern = AssemblyPattern(self.edofs, self.ndof)
        self._free_pattern = None
        self.constrained = np.asarray(constrained, dtype=bool)
        self.free = np.flatnonzero(~self.constrained)
        self.loads = np.asarray(loads, dtype=np.float64).reshape(self.ndof, -1)
        self.n_cases = self.loads.shape[1]
        self._rbm = rigid_body_modes(self.points, 6)[self.free]
        self._solver_kind = solver
        self._solver = None
        self.factorizations = 0
        self.solves = 0
        #: (m,) factor on every element's von Mises stress (and its derivatives): the correction
        #: loop's measured solid / shell stress ratio where the solid check exceeded the limit
        #: (issue 22); ones by default.
        self.stress_factor = np.ones(len(self.F))

    # ------------------------------------------------------------------ state
    def _factorize(self, t: np.ndarray) -> None:
        if self._free_pattern is None:
            self._free_pattern = self.pattern.restriction(self.free)
        Kff = self._free_pattern.matrix(self.pattern.combination_data(self.Km, t, self.Kb, t**3))
        if self._solver is None:
            self._solver = make_solver(self._solver_kind, Kff.shape[0], Kff.nnz, near_null_space=self._rbm,
                                       dimension_hint="surface")
        self._solver.factorize(Kff)
        self._K = Kff
        self._factor_t = t.copy()
        self.factorizations += 1

    def solve(self, t: np.ndarray) -> ShellState:
        """Assemble K(t), factorize, and solve every load case; stresses at both faces."""
        t = np.asarray(t, dtype=np.float64)
        self._factorize(t)
        U = np.zeros((self.ndof, self.n_cases))
        U[self.free] = self._solve(self.loads[self.free]).reshape(len(self.free), -1)
        self.solves += self.n_cases
        info = self._solver.info
        ue = U[self.edofs]                                      # (m, 18, nc)
        eps = np.einsum("mik,mkq->qmi", self.Bm, ue)
        kappa = np.einsum("mik,mkq->qmi", self.Bk, ue)
        s_mem = eps @ self.D.T
        s_bend = kappa @ self.D.T
        half = 0.5 * t[None, :, None]
        sigma = np.stack([s_mem + half * s_bend, s_mem - half * s_bend], axis=2)   # (nc, m, 2, 3)
        vm = np.sqrt(np.maximum(np.einsum("qmsi,ij,qmsj->qms", sigma, VM_FORM, sigma), 0.0))
        vm *= self.stress_factor[None, :, None]
        compliance = np.einsum("dq,dq->q", self.loads, U)
        return ShellState(t, U, sigma, vm, compliance,
                          {"name": info.name, "relative_residual": float(info.relative_residual)}, eps, kappa)

    def _solve(self, B: np.ndarray) -> np.ndarray:
        """K X = B with the current factor and REFINEMENT_STEPS extra refinement steps: thin shells
        are ill-conditioned (membrane/bending stiffness ratio ~ (L/t)^2), and sensitivities need
        more accurate solutions than the residual check of the core asks for."""
        X = self._solver.solve(B)
        for _ in range(self.refinement_steps):
            R = B - self._K @ X
            if not np.any(R):
                break
            X = X + self._solver.solve(R)
        return X

    # ------------------------------------------------------------------ derivatives
    def residual_derivative(self, state: ShellState, A: sp.spmatrix, case: int) -> sp.csr_matrix:
        """G = d(K u)/dz restricted to the free DOFs, (n_free, n_z) sparse (appendix B)."""
        ue = state.U[self.edofs, case]                          # (m, 18)
        t = state.t
        ge = np.einsum("mij,mj->mi", self.Km, ue) + 3.0 * (t**2)[:, None] * np.einsum("mij,mj->mi", self.Kb, ue)
        m = len(t)
        Ge = sp.csr_matrix((ge.ravel(), (self.edofs.ravel(), np.repeat(np.arange(m), 18))),
                           shape=(self.ndof, m))
        return (Ge @ sp.csr_matrix(A))[self.free]

    def point_gradients(self, state: ShellState, case: int, points: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
        """For stress points ``points (k,)`` (flat index ``2 e + side`` within ``case``): the
        displacement gradient ``a (k, 18)`` on element DOFs and the explicit thickness term
        ``b (k,)`` = d vm / d t_e at fixed displacements."""
        e, side = points // 2, points % 2
        s = np.where(side == 0, 1.0, -1.0)
        sig = state.sigma[case, e, side]                        # (k, 3)
        k_e = self.stress_factor[e]
        vm = state.vm[case, e, side] / k_e                      # the unscaled von Mises
        # d (k vm) / d sigma (k, 3)
        dvm = k_e[:, None] * (sig @ VM_FORM) / np.where(vm > 0, vm, np.inf)[:, None]
        half = (0.5 * s * state.t[e])[:, None, None]
        dsig_du = self.DBm[e] + half * self.DBk[e]              # (k, 3, 18)
        a = np.einsum("ki,kij->kj", dvm, dsig_du)
        b = 0.5 * s * np.einsum("ki,ij,kj->k", dvm, self.D, state.kappa[case, e])
        return a, b

    def measure_jacobian(self, state: ShellState, A: sp.spmatrix, case: int, W: sp.spmatrix,
                         method: str = "auto") -> tuple[np.ndarray, str]:
        """Exact Jacobian (n_meas, n_z) of the measures ``W @ vm`` of one load case.

        ``W`` (n_meas, 2m) weights the stress points of ``case`` (flat ``2 e + side``); ``A``
        (m, n_z) maps the variables to element thicknesses. ``method``: "direct", "adjoint" or
        "auto" (whichever needs fewer solves). Returns the Jacobian and the method used.
        """
        W = sp.csr_matrix(W)
        A = sp.csr_matrix(A)
        n_meas, n_z = W.shape[0], A.shape[1]
        cols = np.unique(W.indices)
        a, b = self.point_gradients(state, case, cols)
        Wc = W[:, cols]                                         # (n_meas, k)
        # S^T = sum_c W[k, c] a_c on global DOFs, restricted to the free ones
        e = cols // 2
        Pa = sp.csr_matrix((a.ravel(), (np.repeat(np.arange(len(cols)), 18), self.edofs[e].ravel())),
                           shape=(len(cols), self.ndof))
        St = (Wc @ Pa)[:, self.free]                            # (n_meas, n_free)
        Be = sp.csr_matrix((b, (np.arange(len(cols)), e)), shape=(len(cols), len(state.t)))
        explicit = (Wc @ Be @ A).toarray()
        G = self.residual_derivative(state, A, case)
        if not np.array_equal(state.t, self._factor_t):   # another design was solved since
            self._factorize(state.t)
        if method == "auto":
            method = "direct" if n_z <= n_meas else "adjoint"
        if method == "direct":
            Y = self._solve(G.toarray()).reshape(len(self.free), n_z)
            self.solves += n_z
            implicit = -(St @ Y)
        else:
            L = self._solve(St.T.toarray()).reshape(len(self.free), n_meas)
            self.solves += n_meas
            implicit = -np.asarray((G.T @ L).T)
        return np.asarray(implicit + explicit), method


def element_thickness_map(F: np.ndarray, vertex_map: sp.spmatrix) -> sp.csr_matrix:
    """A (m, n_z): triangle thickness = mean of its vertices' (paper 003 §4.1), ``vertex_map``
    (n, n_z) gives vertex thickness from the variables."""
    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    n = vertex_map.shape[0]
    avg = sp.csr_matrix((np.full(3 * m, 1.0 / 3.0), (np.repeat(np.arange(m), 3), F.ravel())), shape=(m, n))
    return (avg @ sp.csr_matrix(vertex_map)).tocsr()
