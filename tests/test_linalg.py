"""Tests of stressform.linalg: the SPD solvers (PARDISO, AMG-CG, SuperLU) and the rigid-motion check.

The elasticity systems are built here with a small constant-strain tetrahedron (``p1_tet_stiffness``,
independent of stressform.fem.tet) so that these tests depend only on the assembly layer.
bench/bench_solvers.py imports the same helpers.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
import scipy.sparse as sp

from stressform.errors import InputError, UnsolvableError
from stressform.fem.assembly import AssemblyPattern, node_dofs
from stressform.geometry.primitives import box_tet_mesh, rectangle_mesh
from stressform.linalg import (
    AMGCGSolver,
    PardisoSolver,
    SuperLUSolver,
    check_supported,
    connected_components,
    direct_memory_estimate,
    free_motions,
    free_rigid_motions,
    make_solver,
    rigid_body_modes,
    solve,
)
from stressform.linalg import solvers as solvers_module

SOLVER_CLASSES = {"pardiso": PardisoSolver, "amg-cg": AMGCGSolver, "superlu": SuperLUSolver}


# --------------------------------------------------------------------------------------------------
# helpers: P1 elasticity
# --------------------------------------------------------------------------------------------------

def p1_tet_stiffness(points, tets, youngs_modulus=1.0, poisson_ratio=0.3):
    """Global stiffness (3n, 3n) CSR of 4-node constant-strain tets, ``K_e = V B^T C B``.

    The textbook CST tetrahedron (Zienkiewicz & Taylor, The Finite Element Method vol. 1, ch. 6):
    barycentric gradients from the inverse edge matrix, Voigt strains [xx, yy, zz, yz, xz, xy]
    with engineering shears, isotropic ``C``. ``points`` (n, 3), ``tets`` (m, 4), positively oriented.
    """
    points = np.asarray(points, dtype=np.float64)
    tets = np.asarray(tets, dtype=np.int64)
    m = len(tets)
    corners = points[tets]                                   # (m, 4, 3)
    edges = corners[:, 1:] - corners[:, :1]                   # rows x_i - x_0, (m, 3, 3)
    volume = np.linalg.det(edges) / 6.0
    grad = np.empty((m, 4, 3))
    grad[:, 1:] = np.transpose(np.linalg.inv(edges), (0, 2, 1))   # grad L_i = column i of edges^-1
    grad[:, 0] = -grad[:, 1:].sum(axis=1)
    B = np.zeros((m, 6, 4, 3))
    for row, (i, j) in enumerate([(0, 0), (1, 1), (2, 2)]):
        B[:, row, :, i] = grad[..., j]
    for row, (i, j) in zip((3, 4, 5), [(1, 2), (0, 2), (0, 1)]):   # gamma_yz, gamma_xz, gamma_xy
        B[:, row, :, i] = grad[..., j]
        B[:, row, :, j] = grad[..., i]
    B = B.reshape(m, 6, 12)
    lam = youngs_modulus * poisson_ratio / ((1 + poisson_ratio) * (1 - 2 * poisson_ratio))
    mu = youngs_modulus / (2 * (1 + poisson_ratio))
    C = np.zeros((6, 6))
    C[:3, :3] = lam
    C[np.arange(3), np.arange(3)] += 2 * mu
    C[np.arange(3, 6), np.arange(3, 6)] = mu
    element = volume[:, None, None] * np.einsum("mai,ab,mbj->mij", B, C, B)
    return AssemblyPattern(node_dofs(tets, 3), 3 * len(points)).matrix(element)


def cantilever(size=(4.0, 1.0, 1.0), divisions=(16, 4, 4)):
    """P1 cantilever box clamped at x = 0, unit total load -z spread over the nodes at x = size[0].

    Returns ``points (n, 3)``, ``tets``, ``A`` (free, free) CSR, ``b`` (free,), ``free`` (3n,) bool.
    """
    points, tets = box_tet_mesh(size, divisions)
    K = p1_tet_stiffness(points, tets)
    free = ~np.repeat(points[:, 0] < 1e-12 * size[0], 3)
    tip = np.flatnonzero(points[:, 0] > size[0] * (1 - 1e-12))
    f = np.zeros(3 * len(points))
    f[3 * tip + 2] = -1.0 / tip.size
    return points, tets, K[free][:, free].tocsr(), f[free], free


def _relative_difference(x, reference):
    return np.linalg.norm(x - reference) / np.linalg.norm(reference)


def _solve_with(name, A, b, near_null_space=None):
    solver = SOLVER_CLASSES[name](near_null_space) if name == "amg-cg" else SOLVER_CLASSES[name]()
    solver.factorize(A)
    return solver.solve(b), solver.info


# --------------------------------------------------------------------------------------------------
# solvers
# --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("size, divisions", [((4.0, 1.0, 1.0), (16, 4, 4)),     # 3D box
                                             ((4.0, 4.0, 0.1), (16, 16, 1))])   # thin plate, 2D-like fill
def test_three_solvers_agree(size, divisions):
    """PARDISO (Cholesky), SuperLU (LU) and AMG-CG agree to 1e-8 relative.

    Reference: the two direct factorizations are independent and backward stable (they agree to
    ~1e-12 here); AMG-CG is run to ||r|| <= 1e-10 ||b||.
    """
    points, _, A, b, free = cantilever(size, divisions)
    modes = rigid_body_modes(points, 3)[free]
    x = {name: _solve_with(name, A, b, modes) for name in SOLVER_CLASSES}
    reference = x["pardiso"][0]
    assert np.linalg.norm(reference) > 0
    for name, (xi, info) in x.items():
        assert info.name == name
        assert info.relative_residual < 1e-9
        assert _relative_difference(xi, reference) < 1e-8, name
    assert x["pardiso"][1].iterations is None and x["amg-cg"][1].iterations > 0
    hint = "surface" if size[2] < 0.5 else "volume"
    x_auto, info = solve(A, b, kind="auto", near_null_space=modes, dimension_hint=hint)
    assert info.name == "pardiso" and _relative_difference(x_auto, reference) < 1e-12


def test_amg_iterations_with_and_without_rigid_modes():
    """SA-AMG-CG with the six rigid-body modes as near-null-space converges in < 100 iterations.

    Reference: Vanek, Mandel & Brezina (1996), smoothed aggregation needs the near-null-space of the
    operator -- for elasticity the rigid-body modes -- for mesh-independent convergence; with the
    constant vector only it needs several times more iterations.
    """
    points, _, A, b, free = cantilever()
    _, with_modes = _solve_with("amg-cg", A, b, rigid_body_modes(points, 3)[free])
    _, without = _solve_with("amg-cg", A, b, None)
    print(f"AMG-CG iterations: {with_modes.iterations} with rigid-body modes, {without.iterations} without")
    assert with_modes.iterations < 100
    assert without.iterations > with_modes.iterations


@pytest.mark.parametrize("name", list(SOLVER_CLASSES))
def test_refactorize_with_new_values(name):
    """Factorizing 3 A after A (same pattern) solves 3 A x = b, x = x_A / 3 (exact scaling)."""
    points, _, A, b, free = cantilever()
    solver = SOLVER_CLASSES[name](rigid_body_modes(points, 3)[free]) if name == "amg-cg" else SOLVER_CLASSES[name]()
    solver.factorize(A)
    x1 = solver.solve(b)
    solver.factorize(3.0 * A)
    x3 = solver.solve(b)
    assert _relative_difference(x3, x1 / 3.0) < 1e-8
    # and new values that are not a scaling (diagonal doubled, pattern unchanged): dense reference
    C = A.copy()
    C.data[np.repeat(np.arange(A.shape[0]), np.diff(A.indptr)) == A.indices] *= 2.0
    assert np.array_equal(C.indptr, A.indptr) and np.array_equal(C.indices, A.indices)
    solver.factorize(C)
    assert _relative_difference(solver.solve(b), np.linalg.solve(C.toarray(), b)) < 1e-8


def test_pardiso_reuses_symbolic_analysis_only_for_the_same_pattern():
    """PARDISO phase 11 (analysis) runs once per pattern; new values only re-run phase 22."""
    _, _, A, b, _ = cantilever()
    solver = PardisoSolver()
    solver.factorize(A)
    solver.factorize(2.0 * A)
    assert solver.analyses == 1
    assert _relative_difference(solver.solve(b), np.linalg.solve(2.0 * A.toarray(), b)) < 1e-10
    _, _, A2, b2, _ = cantilever(divisions=(12, 3, 3))
    solver.factorize(A2)
    assert solver.analyses == 2
    assert _relative_difference(solver.solve(b2), np.linalg.solve(A2.toarray(), b2)) < 1e-10


@pytest.mark.parametrize("kind", ["direct", "amg", "superlu", "auto"])
def test_singular_system_raises(kind):
    """No supports: K has the six rigid-body modes in its null space, so a load that is not
    self-equilibrated (a tip force) has no solution; every solver must raise, never return x."""
    points, tets = box_tet_mesh((4.0, 1.0, 1.0), (8, 2, 2))
    K = p1_tet_stiffness(points, tets)
    f = np.zeros(K.shape[0])
    f[-1] = -1.0
    with pytest.raises(UnsolvableError, match="singular.*add supports"):
        solve(K, f, kind=kind, near_null_space=rigid_body_modes(points, 3))


def test_dof_without_stiffness_raises():
    """A zero row (a DOF no element touches) is singular before any factorization."""
    _, _, A, b, _ = cantilever(divisions=(4, 1, 1))
    A = sp.block_diag([A, sp.csr_matrix((1, 1))], format="csr")
    with pytest.raises(UnsolvableError, match="have no stiffness"):
        solve(A, np.append(b, 0.0), kind="direct")


@pytest.mark.parametrize("name", list(SOLVER_CLASSES))
def test_several_right_hand_sides(name):
    """b (n, 3) gives the three single solves column by column; a zero column gives x = 0."""
    points, _, A, b, free = cantilever(divisions=(8, 2, 2))
    rng = np.random.default_rng(0)
    B = np.column_stack([b, rng.standard_normal(len(b)), np.zeros(len(b))])
    X, info = _solve_with(name, A, B, rigid_body_modes(points, 3)[free])
    assert X.shape == B.shape
    for j in range(2):
        assert _relative_difference(X[:, j], _solve_with("pardiso", A, B[:, j])[0]) < 1e-8
    assert np.all(X[:, 2] == 0)
    assert info.relative_residual < 1e-9


def test_make_solver_kinds_and_auto_thresholds(monkeypatch):
    """auto: PARDISO below the DOF limit of its dimension hint, AMG-CG above; no rigid modes keeps
    the direct solver while memory fits; unknown kinds are input errors."""
    modes = np.ones((10, 6))
    assert make_solver("direct", 10, 100).name == "pardiso"
    assert make_solver("amg", 10, 100, modes).name == "amg-cg"
    assert make_solver("superlu", 10, 100).name == "superlu"
    assert make_solver("auto", 30_000, 30_000 * 42, modes).name == "pardiso"
    volume_limit = solvers_module.DIRECT_MAX_DOFS["volume"]
    assert make_solver("auto", volume_limit + 1, (volume_limit + 1) * 42, modes).name == "amg-cg"
    assert make_solver("auto", volume_limit + 1, (volume_limit + 1) * 42, None).name == "pardiso"
    assert make_solver("auto", 500_000, 500_000 * 42, modes, dimension_hint="surface").name == "pardiso"
    assert make_solver("auto", 10**8, 10**8 * 42, None).name == "amg-cg"            # memory does not fit
    with pytest.raises(InputError, match="unknown solver"):
        make_solver("cholmod", 10, 100)
    monkeypatch.setitem(sys.modules, "pypardiso", None)                          # import fails
    assert make_solver("direct", 10, 100).name == "superlu"
    assert make_solver("auto", 10, 100, modes).name == "amg-cg"


def test_auto_falls_back_to_amg_when_pardiso_runs_out_of_memory(monkeypatch):
    """A MemoryError from PARDISO under kind="auto" turns the solve into AMG-CG, same answer."""
    points, _, A, b, free = cantilever(divisions=(8, 2, 2))
    reference = _solve_with("superlu", A, b)[0]

    def out_of_memory(self, matrix):
        raise MemoryError("PARDISO ran out of memory (error -2)")

    monkeypatch.setattr(PardisoSolver, "_factorize", out_of_memory)
    x, info = solve(A, b, kind="auto", near_null_space=rigid_body_modes(points, 3)[free])
    assert info.name == "amg-cg"
    assert _relative_difference(x, reference) < 1e-8


def test_memory_estimate_bounds_pardiso_fill():
    """The fill model over-estimates PARDISO's measured factor (iparm(18)) but by less than 4x."""
    _, _, A, _, _ = cantilever(divisions=(24, 6, 6))
    solver = PardisoSolver()
    solver.factorize(A)
    measured = 8.0 * solver.factor_entries
    estimate = direct_memory_estimate(A.shape[0], A.nnz, "volume")
    assert measured < estimate < 4.0 * measured


# --------------------------------------------------------------------------------------------------
# rigid-body modes and free motions
# --------------------------------------------------------------------------------------------------

def test_rigid_body_modes_are_the_null_space_of_the_stiffness():
    """K B = 0 for the six modes of an unsupported P1 mesh (rigid motions carry no strain), the
    columns are unit vectors, and the 6-DOF modes carry the rotation e_k on rx, ry, rz."""
    points, tets = box_tet_mesh((2.0, 1.0, 0.5), (4, 2, 2))
    K = p1_tet_stiffness(points, tets)
    modes = rigid_body_modes(points, 3)
    assert modes.shape == (3 * len(points), 6)
    assert np.allclose(np.linalg.norm(modes, axis=0), 1.0)
    assert np.abs(K @ modes).max() < 1e-12 * abs(K).max()
    assert np.linalg.matrix_rank(modes) == 6
    shell = rigid_body_modes(points, 6).reshape(len(points), 6, 6)
    ratio = shell[:, 3:6, 3:6] / shell[0, 3:6, 3:6].diagonal()
    assert np.allclose(ratio, np.eye(3))                          # rotations: [rx, ry, rz] = e_k
    assert np.all(shell[:, 3:6, :3] == 0)                         # translations do not rotate
    r = points - points.mean(axis=0)
    assert np.allclose(shell[:, 0:3, 5] / shell[0, 5, 5], np.cross([0.0, 0.0, 1.0], r))


def test_connected_components_ignore_unused_nodes():
    """Two boxes and one stray node: labels 0 and 1 for the boxes, the stray node unused."""
    p1, t1 = box_tet_mesh((1.0, 1.0, 1.0), (1, 1, 1))
    p2, t2 = box_tet_mesh((1.0, 1.0, 1.0), (1, 1, 1), origin=(3.0, 0.0, 0.0))
    points = np.vstack([p1, [[9.0, 9.0, 9.0]], p2])
    tets = np.vstack([t1, t2 + len(p1) + 1])
    labels, used = connected_components(len(points), tets)
    assert used.sum() == 16 and not used[8]
    assert np.all(labels[:8] == 0) and np.all(labels[9:] == 1) and labels[8] >= 2


def test_connected_components_of_mixed_element_blocks():
    """Element blocks of different sizes (a triangle and a bar) join through their shared node."""
    labels, used = connected_components(6, [np.array([[0, 1, 2]]), np.array([[2, 3]])])
    assert labels.tolist()[:4] == [0, 0, 0, 0] and used.tolist() == [True] * 4 + [False] * 2
    assert len(set(labels[4:].tolist()) - {0}) == 2


def test_empty_system():
    """Zero free DOFs (everything fixed) is a valid, trivial solve."""
    x, info = solve(sp.csr_matrix((0, 0)), np.zeros(0), kind="direct")
    assert x.shape == (0,) and info.relative_residual == 0.0


def _box():
    return box_tet_mesh((2.0, 1.0, 1.0), (4, 2, 2))


def _pinned(points, nodes, dofs_per_node=3, components=(0, 1, 2)):
    mask = np.zeros((len(points), dofs_per_node), dtype=bool)
    mask[np.ix_(np.asarray(nodes), np.asarray(components))] = True
    return mask.ravel()


def _distance_to_line(point, a, b):
    d = (b - a) / np.linalg.norm(b - a)
    rel = point - a
    return np.linalg.norm(rel - (rel @ d) * d)


def test_no_supports_leave_six_motions():
    """Unsupported body: 3 translations + 3 rotations (the rigid-body modes), axes through the
    centroid (no support to prefer)."""
    points, tets = _box()
    words = free_rigid_motions(points, tets, 3, np.zeros(3 * len(points), dtype=bool))
    assert words == ["free translation along x", "free translation along y", "free translation along z",
                     "free rotation about the axis through (1, 0.5, 0.5) along [1, 0, 0]",
                     "free rotation about the axis through (1, 0.5, 0.5) along [0, 1, 0]",
                     "free rotation about the axis through (1, 0.5, 0.5) along [0, 0, 1]"]


def test_one_pin_leaves_three_rotations_about_it():
    """A pinned vertex stops translations; rotations about any axis through it stay free."""
    points, tets = _box()
    pin = 7
    motions = free_motions(points, tets, 3, _pinned(points, [pin]))
    assert [m.kind for m in motions] == ["rotation"] * 3
    assert np.allclose(np.array([m.direction for m in motions]), np.eye(3))
    for m in motions:
        assert np.allclose(m.point, points[pin], atol=1e-8)


def test_two_pins_leave_the_rotation_about_their_line():
    """Two pinned vertices: exactly one free motion, the rotation about the line through them."""
    points, tets = _box()
    a, b = 0, len(points) - 1                     # opposite corners: a skew axis [2, 1, 1]/sqrt(6)
    motions = free_motions(points, tets, 3, _pinned(points, [a, b]))
    assert len(motions) == 1 and motions[0].kind == "rotation"
    expected = (points[b] - points[a]) / np.linalg.norm(points[b] - points[a])
    assert np.allclose(motions[0].direction, expected, atol=1e-8)
    assert _distance_to_line(motions[0].point, points[a], points[b]) < 1e-8
    words = free_rigid_motions(points, tets, 3, _pinned(points, [a, b]))
    assert words == ["free rotation about the axis through (0, 0, 0) along [0.816497, 0.408248, 0.408248]"]


def test_three_pins_fix_everything():
    """Three non-collinear pinned vertices stop all six motions."""
    points, tets = _box()
    nodes = [0, len(points) - 1, int(np.flatnonzero((points == [2.0, 0.0, 0.0]).all(axis=1))[0])]
    assert free_rigid_motions(points, tets, 3, _pinned(points, nodes)) == []
    check_supported(points, tets, 3, _pinned(points, nodes))       # does not raise


@pytest.mark.parametrize("scale", [1e-8, 1.0, 1e8])
def test_free_motions_do_not_depend_on_units(scale):
    """Scaling the mesh by 1e+-8 gives the same motions, axis points scaled (libigl-style check)."""
    points, tets = _box()
    motions = free_motions(scale * points, tets, 3, _pinned(points, [0, len(points) - 1]))
    assert len(motions) == 1 and motions[0].kind == "rotation"
    assert np.allclose(motions[0].direction, np.array([2.0, 1.0, 1.0]) / np.sqrt(6.0), atol=1e-8)
    assert _distance_to_line(motions[0].point, scale * points[0], scale * points[-1]) < 1e-8 * scale


def test_unsupported_second_component_is_named():
    """Two disconnected boxes, only the first supported: the second's six motions are reported
    with the prefix "component 1: "; a stray unused node is not reported."""
    p1, t1 = _box()
    p2, t2 = box_tet_mesh((1.0, 1.0, 1.0), (1, 1, 1), origin=(5.0, 0.0, 0.0))
    points = np.vstack([p1, p2, [[50.0, 50.0, 50.0]]])
    tets = np.vstack([t1, t2 + len(p1)])
    supports = _pinned(points, [0, len(p1) - 1, int(np.flatnonzero((p1 == [2.0, 0.0, 0.0]).all(axis=1))[0])])
    words = free_rigid_motions(points, tets, 3, supports)
    assert len(words) == 6 and all(w.startswith("component 1: ") for w in words)
    assert words[0] == "component 1: free translation along x"
    with pytest.raises(UnsolvableError) as error:
        check_supported(points, tets, 3, supports)
    message = str(error.value)
    assert message.startswith("the supports leave the structure free to move: component 1: free translation")
    assert message.endswith("(and 3 more); add supports (fix more components or more vertices)")
    assert error.value.exit_code == 3


def test_shell_clamped_node_fixes_everything():
    """6 DOFs per node: fixing all six DOFs of one node stops every rigid motion."""
    points, faces = rectangle_mesh(2.0, 1.0, 4, 2)
    assert free_rigid_motions(points, faces, 6, _pinned(points, [0], 6, range(6))) == []


def test_shell_hinged_edge_leaves_rotation_about_it():
    """6 DOFs per node, only ux, uy, uz fixed on the nodes of the edge y = 0: the plate can still
    turn about that edge (a line hinge), nothing else."""
    points, faces = rectangle_mesh(2.0, 1.0, 4, 2)
    edge = np.flatnonzero(points[:, 1] == 0.0)
    motions = free_motions(points, faces, 6, _pinned(points, edge, 6))
    assert len(motions) == 1 and motions[0].kind == "rotation"
    assert np.allclose(motions[0].direction, [1.0, 0.0, 0.0], atol=1e-8)
    assert abs(motions[0].point[1]) < 1e-8 and abs(motions[0].point[2]) < 1e-8
    one_node = free_motions(points, faces, 6, _pinned(points, [0], 6))   # translations only
    assert [m.kind for m in one_node] == ["rotation"] * 3


def test_rigid_check_predicts_the_solver():
    """The support check and the factorization agree: two pins are singular, three are not."""
    points, tets = _box()
    K = p1_tet_stiffness(points, tets)
    f = np.zeros(K.shape[0])
    f[3 * 5 + 2] = -1.0
    corner = int(np.flatnonzero((points == [2.0, 0.0, 0.0]).all(axis=1))[0])
    for nodes, supported in [([0, len(points) - 1], False), ([0, len(points) - 1, corner], True)]:
        fixed = _pinned(points, nodes)
        A, b = K[~fixed][:, ~fixed], f[~fixed]
        assert (free_rigid_motions(points, tets, 3, fixed) == []) is supported
        if supported:
            assert solve(A, b, kind="direct")[1].relative_residual < 1e-9
        else:
            with pytest.raises(UnsolvableError):
                solve(A, b, kind="direct")



def test_direct_solve_refines_an_inexact_factor(monkeypatch):
    """Iterative refinement with the kept factor: a direct solver whose back-substitution is off by
    1e-7 relative (an inexact factor, as after pivot perturbation) reaches a residual orders of
    magnitude lower with two refinement steps than without (each step multiplies the error by ~1e-7)."""
    import scipy.sparse as sp_

    from stressform.linalg import solvers

    class Inexact(solvers.SuperLUSolver):
        def _solve(self, B):
            x, it = super()._solve(B)
            return x * (1 + 1e-7), it

    n = 500
    A = sp_.csr_matrix(sp_.diags([-np.ones(n - 1), 2.5 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1]))
    b = np.random.default_rng(3).standard_normal(n)

    def residual(steps: int) -> float:
        monkeypatch.setattr(solvers, "REFINEMENT_STEPS", steps)
        s = Inexact()
        s.factorize(A)
        x = s.solve(b)
        r = np.linalg.norm(A @ x - b) / np.linalg.norm(b)
        assert s.info.relative_residual == pytest.approx(r, rel=1e-6)
        return r

    plain, refined = residual(0), residual(2)
    assert plain == pytest.approx(1e-7, rel=1e-2)
    assert refined < 1e-12


def test_futile_refinement_is_skipped_until_the_next_factorization(monkeypatch):
    """A factor whose refinement cannot gain (here: every back-substitution adds the same absolute
    error, so a correction step removes the first one and adds another as large) is refined on its
    first solve only; later solves with that factor, or with new values on its pattern, skip
    refinement; another matrix tries again."""
    from stressform.linalg import solvers

    class Stuck(solvers.SuperLUSolver):
        calls = 0

        def _solve(self, B):
            Stuck.calls += 1
            x, it = super()._solve(B)
            return x + 1e-7 * np.cos(np.arange(x.shape[0]))[:, None], it

    n = 400
    A = sp.csr_matrix(sp.diags([-np.ones(n - 1), 2.5 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1]))
    b = np.random.default_rng(4).standard_normal(n)
    s = Stuck()
    s.factorize(A)
    s.solve(b)
    first = Stuck.calls
    assert first >= 2                       # refinement was tried
    s.solve(b)
    assert Stuck.calls == first + 1         # and then skipped
    s.factorize(2.0 * A)                    # new values on the same pattern: still futile
    before = Stuck.calls
    s.solve(b)
    assert Stuck.calls == before + 1
    A2 = sp.csr_matrix(sp.diags([-np.ones(n - 2), 2.5 * np.ones(n - 1), -np.ones(n - 2)], [-1, 0, 1]))
    s.factorize(A2)                         # another matrix: tried again
    before = Stuck.calls
    s.solve(b[:-1])
    assert Stuck.calls >= before + 2


def test_fallback_wrapper_solves_once_per_call():
    """kind="auto" (PARDISO behind the out-of-memory fallback) runs one back-substitution per solve of
    a well-conditioned system: the wrapper's checks and refinement are not repeated by the solver it
    wraps (they were, nested, which tripled the solves of thin shells)."""
    points, _, A, b, free = cantilever()
    solver = make_solver("auto", A.shape[0], A.nnz, rigid_body_modes(points, 3)[free])
    if solver.name != "pardiso":
        pytest.skip("PARDISO unavailable")
    count = [0]
    inner = solver.active._solve

    def counted(B):
        count[0] += 1
        return inner(B)

    solver.active._solve = counted
    solver.factorize(A)
    x = solver.solve(np.column_stack([b, 2 * b]))
    assert count[0] == 1
    assert _relative_difference(x[:, 1], 2 * np.linalg.solve(A.toarray(), b)) < 1e-10


def test_pardiso_upper_triangle_gather_matches_triu():
    """The cached upper-triangle gather (same pattern, new values) equals sp.triu of the new matrix."""
    _, _, A, b, _ = cantilever(divisions=(8, 2, 2))
    solver = PardisoSolver()
    solver._upper_triangle(A)
    C = A.copy()
    C.data = C.data * (1.0 + np.linspace(0, 1, C.nnz))
    C = (C + C.T).tocsr()
    C.sort_indices()
    C2 = A.copy()
    C2.data = np.random.default_rng(5).random(A.nnz)
    for M in (A, C2):
        up = solver._upper_triangle(M)
        ref = sp.triu(M, format="csr")
        assert abs(up - ref).max() == 0.0 and up.nnz == ref.nnz


def test_assembly_combination_and_restriction():
    """combination_data(A, a, B, b) is the assembly of a_e A_e + b_e B_e; restriction(keep).matrix is
    K[keep][:, keep] (both exact: the same sums in another order, to round-off)."""
    points, tets = box_tet_mesh((2.0, 1.0, 1.0), (4, 2, 2))
    dofs = node_dofs(tets, 3)
    pattern = AssemblyPattern(dofs, 3 * len(points))
    rng = np.random.default_rng(6)
    A = rng.standard_normal((len(tets), 12, 12))
    B = rng.standard_normal((len(tets), 12, 12))
    a, c = rng.random(len(tets)), rng.random(len(tets))
    ref = pattern.matrix(a[:, None, None] * A + c[:, None, None] * B)
    data = pattern.combination_data(A, a, B, c)
    assert np.allclose(data, ref.data, rtol=1e-13, atol=1e-13 * np.abs(ref.data).max())
    keep = np.flatnonzero(rng.random(3 * len(points)) < 0.7)
    sub = pattern.restriction(keep).matrix(ref.data)
    assert abs(sub - ref[keep][:, keep]).max() == 0.0
