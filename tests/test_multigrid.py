"""Tests of stressform.linalg.multigrid: geometric multigrid CG on masked hexahedral grids."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from stressform.errors import InputError
from stressform.fem.superelement import (
    HEAVISIDE_FLOOR,
    SuperElementStiffness,
    constrained_dofs,
    hex_grid,
    point_loads,
)
from stressform.linalg import solve
from stressform.linalg.multigrid import GMGCGSolver, GridMultigrid


def _masked_cantilever(shape=(40, 10, 10), n=1, void_fraction=0.0, seed=0):
    """A clamped (x = 0) voxel beam of unit cubes with two through-holes along y removed from the
    mask, a tip load; optionally a fraction of the sub-cubes at the void floor. Returns
    (grid, stiffness, free DOFs, A, b)."""
    nx, ny, nz = shape
    centres = np.stack(np.meshgrid(*(np.arange(s) + 0.5 for s in shape), indexing="ij"), axis=-1)
    active = np.ones(shape, dtype=bool)
    for xc in (0.3 * nx, 0.6 * nx):
        active &= (centres[..., 0] - xc) ** 2 + (centres[..., 2] - 0.5 * nz) ** 2 > (0.25 * nz) ** 2
    grid = hex_grid([0, 0, 0], 1.0, shape, active)
    se = SuperElementStiffness(grid, n, 1.0, 0.3)
    hbar = np.ones((grid.n_elements, n ** 3))
    if void_fraction:
        rng = np.random.default_rng(seed)
        hbar[rng.uniform(size=hbar.shape) < void_fraction] = HEAVISIDE_FLOOR
    fixed = constrained_dofs(np.flatnonzero(grid.points[:, 0] == 0.0), "xyz")
    free = np.setdiff1d(np.arange(grid.ndof), fixed)
    f = point_loads(grid, [[nx, 0.5 * ny, 0.5 * nz]], [[0.0, 0.2, -1.0]])
    return grid, se, free, se.free_matrix(hbar, free), f[free]


@pytest.fixture(scope="module")
def cantilever():
    return _masked_cantilever()


@pytest.mark.parametrize("smoother, coarsest_dofs, levels", [("chebyshev", 5000, 2), ("jacobi", 5000, 2),
                                                              ("chebyshev", 600, 3)])
def test_converges_and_matches_direct_solve(cantilever, smoother, coarsest_dofs, levels):
    """40 x 10 x 10 masked cantilever (14k DOFs): rtol 1e-8 in < 40 CG iterations (measured 9 with 2
    levels), and the solution agrees with a sparse direct solve
    (stressform.linalg.solve) to 1e-6 relative."""
    grid, _, free, A, b = cantilever
    mg = GridMultigrid(A, grid.node_shape, grid.node_index, 3, free, smoother=smoother,
                       coarsest_dofs=coarsest_dofs)
    assert len(mg.level_dofs) == levels
    x, info = mg.solve(b, rtol=1e-8)
    assert info.converged and info.iterations < 40
    assert info.relative_residual <= 1e-8
    x_direct = solve(A, b, kind="direct")[0]
    assert np.linalg.norm(x - x_direct) <= 1e-6 * np.linalg.norm(x_direct)


def test_warm_start_reduces_iterations(cantilever):
    """Starting from the previous solution (a slightly different load, as in successive
    optimization iterations) takes fewer iterations than starting from zero."""
    grid, _, free, A, b = cantilever
    mg = GridMultigrid(A, grid.node_shape, grid.node_index, 3, free)
    _, first = mg.solve(b)
    b2 = b * 1.001 + 1e-4 * np.abs(b).max() * np.random.default_rng(1).standard_normal(b.size)
    _, warm = mg.solve(b2)
    _, cold = mg.solve(b2, x0=np.zeros_like(b2))
    assert warm.warm_start and not first.warm_start
    assert warm.iterations < cold.iterations


def test_vcycle_is_symmetric(cantilever):
    """CG needs a symmetric preconditioner: u . M v = v . M u for the V-cycle M (same smoother
    before and after), to round-off."""
    grid, _, free, A, _ = cantilever
    rng = np.random.default_rng(2)
    u, v = rng.standard_normal((2, A.shape[0]))
    for smoother in ("chebyshev", "jacobi"):
        mg = GridMultigrid(A, grid.node_shape, grid.node_index, 3, free, smoother=smoother)
        a, c = u @ mg.precondition(v), v @ mg.precondition(u)
        assert abs(a - c) <= 1e-10 * abs(a)


@pytest.mark.parametrize("offset", [0, 1])
def test_prolongation_of_a_thin_masked_plate_reproduces_linear_fields(offset):
    """A plate two cells thick starting at an even or odd lattice layer, a third of its cells
    masked out at random, held at x = 0 by springs: every prolongation reproduces linear fields
    (some coarse vector g has P g = x_fine for each coordinate, to rounding), every coarse Galerkin
    operator is positive definite here, and GMG-CG converges."""
    rng = np.random.default_rng(11 + offset)
    shape = (24, 10, 2 + offset)
    active = rng.uniform(size=shape) > 0.33
    active[:, :, :offset] = False
    active[0] = True
    active[:, :, offset:][:, :, :1] |= ~active[:, :, offset:][:, :, 1:2].copy()
    grid = hex_grid([0, 0, 0], 1.0, shape, active)
    K = SuperElementStiffness(grid, 1, 1.0, 0.3).matrix(np.ones((grid.n_elements, 1)))
    held = np.repeat(grid.points[:, 0] == 0.0, 3)             # springs on the x = 0 nodes, as engrave's supports
    A = (K + sp.diags(np.where(held, 10.0 * K.diagonal().mean(), 0.0))).tocsr()
    mg = GridMultigrid(A, grid.node_shape, grid.node_index, 3, coarsest_dofs=200)
    assert len(mg.levels) >= 3
    field = grid.points.ravel()                                # u = x, node-major (x, y, z) per node
    for level in mg.levels[:-1]:
        P = level.P.toarray()
        g = np.linalg.lstsq(P, field, rcond=None)[0]
        assert np.abs(P @ g - field).max() <= 1e-10 * np.abs(field).max()
        field = g
    for level in mg.levels[1:]:
        assert np.linalg.eigvalsh(level.A.toarray()).min() > 0.0
    b = np.random.default_rng(3).normal(size=A.shape[0])
    _, info = mg.solve(b, rtol=1e-8)
    assert info.converged


def test_inclined_thin_slab_converges_in_few_iterations():
    """A cantilever slab two cells thick at 22 degrees to the lattice (a curved shell's wall, as
    engrave meshes it), tip load, three levels: GMG-CG to 1e-8 in under 45 iterations (measured
    30). A prolongation that kept only the coarse nodes injected into active fine nodes, weights
    renormalized, was piecewise constant at the wall's faces and took 111."""
    shape = (48, 6, 24)
    centres = np.stack(np.meshgrid(*[np.arange(k) + 0.5 for k in shape], indexing="ij"), axis=-1)
    active = np.abs(centres[..., 2] - 2.0 - 0.4 * centres[..., 0]) < 1.0
    grid = hex_grid([0, 0, 0], 1.0, shape, active)
    K = SuperElementStiffness(grid, 1, 1.0, 0.3).matrix(np.ones((grid.n_elements, 1)))
    held = np.repeat(grid.points[:, 0] == 0.0, 3)
    A = (K + sp.diags(np.where(held, 10.0 * K.diagonal().mean(), 0.0))).tocsr()
    b = np.zeros(A.shape[0])
    tip = np.flatnonzero(grid.points[:, 0] == grid.points[:, 0].max())
    b[3 * tip + 2] = -1.0
    mg = GridMultigrid(A, grid.node_shape, grid.node_index, 3, coarsest_dofs=200, max_levels=3)
    assert len(mg.levels) == 3
    x, info = mg.solve(b, rtol=1e-8)
    assert info.converged and info.iterations < 45
    np.testing.assert_allclose(A @ x, b, atol=1e-7 * np.linalg.norm(b))


def test_coarse_operators_are_galerkin_products(cantilever):
    """Each coarse operator is P^T A P, its prolongation reproduces constants on the free DOFs
    away from the supports (rows of P sum to 1 per component)."""
    grid, _, free, A, _ = cantilever
    mg = GridMultigrid(A, grid.node_shape, grid.node_index, 3, free)
    for fine, coarse in zip(mg.levels[:-1], mg.levels[1:]):
        G = fine.P.T @ fine.A @ fine.P
        assert abs(coarse.A - G).max() <= 1e-12 * abs(G).max()
    np.testing.assert_allclose(np.asarray(mg.levels[0].P.sum(axis=1)).ravel(), 1.0, rtol=1e-14)


def test_density_contrast_and_update_reuses_the_hierarchy():
    """Super elements (1:8) with 30% of the sub-cubes at the void floor (contrast 1e3): GMG-CG
    still converges, and update() with new densities re-uses the prolongations."""
    grid, se, free, A, b = _masked_cantilever(shape=(24, 6, 8), n=2, void_fraction=0.3)
    mg = GridMultigrid(A, grid.node_shape, grid.node_index, 3, free, coarsest_dofs=300)
    assert len(mg.level_dofs) == 3
    prolongations = mg._prolongations
    _x, info = mg.solve(b)
    assert info.converged and info.iterations < 60
    A2 = se.free_matrix(np.full((grid.n_elements, 8), 0.5), free)
    mg.update(A2)
    assert mg._prolongations is prolongations
    x2, info2 = mg.solve(b)
    assert info2.converged
    np.testing.assert_allclose(A2 @ x2, b, atol=1e-7 * np.linalg.norm(b))


def test_linear_solver_interface(cantilever):
    """GMGCGSolver behind LinearSolver: factorize once, solve several right-hand sides, checked
    residual, and a refactorization of new values."""
    grid, _, free, A, b = cantilever
    solver = GMGCGSolver(grid.node_shape, grid.node_index, 3, free, rtol=1e-9)
    solver.factorize(A)
    B = np.stack([b, 2.0 * b], axis=1)
    X = solver.solve(B)
    assert solver.info.name == "gmg-cg" and solver.info.relative_residual <= 1e-9
    np.testing.assert_allclose(X[:, 1], 2.0 * X[:, 0], rtol=1e-6, atol=1e-9 * np.abs(X).max())
    solver.factorize(2.0 * A)
    np.testing.assert_allclose(solver.solve(b), 0.5 * X[:, 0], rtol=1e-6, atol=1e-9 * np.abs(X).max())


def test_bad_input():
    grid, _, free, A, b = _masked_cantilever(shape=(8, 2, 2))
    with pytest.raises(InputError, match="active_node_index"):
        GridMultigrid(A, grid.node_shape, grid.node_index[:-1], 3, free)
    with pytest.raises(InputError, match="free_dofs"):
        GridMultigrid(A, grid.node_shape, grid.node_index, 3, free[:-1])
    with pytest.raises(InputError, match="smoother"):
        GridMultigrid(A, grid.node_shape, grid.node_index, 3, free, smoother="sor")
    mg = GridMultigrid(A, grid.node_shape, grid.node_index, 3, free, coarsest_dofs=50)
    with pytest.raises(InputError, match="right-hand side"):
        mg.solve(b[:-1])
    x, info = mg.solve(np.zeros_like(b))
    assert info.iterations == 0 and not np.any(x)
    assert isinstance(mg.levels[0].A, sp.csr_matrix)


def _p2_cantilever(divisions=(24, 4, 4)):
    """A 6 x 1 x 1 P2 tet beam (box_tet_mesh, p2_tets), E = 1, nu = 0.3, clamped at x = 0 and
    pulled down at x = 6: (A, b, prolongation, coarse rigid modes) on the free DOFs."""
    from stressform.fem.tet import p1_prolongation, p2_tets, tet_stiffness
    from stressform.geometry.primitives import box_tet_mesh
    from stressform.linalg.rigid import rigid_body_modes

    V, T = box_tet_mesh((6.0, 1.0, 1.0), divisions)
    points, tets10 = p2_tets(V, T)
    K = tet_stiffness(points, tets10, 1.0, 0.3)
    held = np.flatnonzero(points[:, 0] == 0.0)
    fixed = np.zeros(3 * len(points), dtype=bool)
    fixed[(3 * held[:, None] + np.arange(3)).ravel()] = True
    free = np.flatnonzero(~fixed)
    f = np.zeros(3 * len(points))
    f[3 * np.flatnonzero(points[:, 0] == 6.0) + 2] = -1.0
    P = p1_prolongation(tets10, len(points))
    coarse = free[free < P.shape[1]]
    modes = rigid_body_modes(V, 3)[coarse]
    return K[free][:, free].tocsr(), f[free], P[free][:, coarse].tocsr(), modes, points, tets10


def test_p1_prolongation_reproduces_linear_fields():
    """Vertex values of a linear field, interpolated, equal the field at every P2 node."""
    from stressform.fem.tet import p1_prolongation, p2_tets
    from stressform.geometry.primitives import box_tet_mesh

    V, T = box_tet_mesh((2.0, 1.0, 1.5), (3, 2, 2))
    points, tets10 = p2_tets(V, T)
    field = lambda x: np.column_stack([x @ [1.0, 2.0, -1.0] + 0.5, x @ [0.3, 0.0, 1.0], 2.0 - x[:, 1]])  # noqa: E731
    P = p1_prolongation(tets10, len(points))
    assert P.shape == (3 * len(points), 3 * len(V))
    np.testing.assert_allclose(P @ field(V).ravel(), field(points).ravel(), atol=1e-12)


def test_p2_multigrid_matches_the_direct_solve():
    """P2 cantilever (11.7k free DOFs): the P2-over-P1 multigrid CG (Chebyshev on P2, one AMG
    V-cycle on the P1 Galerkin matrix) reaches 1e-8 in few iterations (measured 21) and agrees with
    PARDISO; the P1 level has under a sixth of the unknowns (1,800)."""
    from stressform.linalg.multigrid import P2MultigridCGSolver

    A, b, P, modes, *_ = _p2_cantilever()
    solver = P2MultigridCGSolver(P, modes)
    solver.factorize(A)
    x = solver.solve(b)
    assert solver.info.name == "p2mg-cg" and solver.info.iterations < 40
    assert solver.info.relative_residual < 1e-8 * 1.01
    x_direct, _ = solve(A, b, kind="direct")
    np.testing.assert_allclose(x, x_direct, rtol=0, atol=1e-6 * np.abs(x_direct).max())
    assert solver.multigrid.level_dofs[1] < A.shape[0] / 5


def test_large_p2_solids_use_the_p2_multigrid(monkeypatch):
    """analysis.solve_static picks the P2 multigrid for a P2 solid above the direct solver's DOF
    limit under solver "auto" (here lowered to this small beam), and its displacements match the
    direct solve's; surfaces (thin walls), explicit solvers and small P2 solids keep the old choice."""
    import stressform.linalg.solvers as solvers
    from stressform.analysis import p2_multigrid_applies, solid_model, solve_static

    _, _, _, _, points, tets10 = _p2_cantilever((12, 2, 2))
    model = solid_model(points[: int(tets10[:, :4].max()) + 1], tets10[:, :4], 1.0, order=2)
    from stressform.fem.tet import tet_stiffness

    K = tet_stiffness(model.points, model.elements, 1.0, 0.3)
    constrained = np.zeros(model.ndof, dtype=bool)
    constrained[(3 * np.flatnonzero(model.points[:, 0] == 0.0)[:, None] + np.arange(3)).ravel()] = True
    f = np.zeros(model.ndof)
    f[3 * np.flatnonzero(model.points[:, 0] == 6.0) + 2] = -1.0
    n_free = int((~constrained).sum())
    assert not p2_multigrid_applies(model, "auto", n_free)            # below the direct limit
    u_direct, info_direct = solve_static(K, f[:, None], constrained, model, "auto")
    assert info_direct["name"] != "p2mg-cg"
    monkeypatch.setitem(solvers.DIRECT_MAX_DOFS, "volume", 100)
    assert p2_multigrid_applies(model, "auto", n_free)
    assert not p2_multigrid_applies(model, "direct", n_free) and not p2_multigrid_applies(model, "amg", n_free)
    assert not p2_multigrid_applies(model, "auto", n_free, "surface")
    u, info = solve_static(K, f[:, None], constrained, model, "auto")
    assert info["name"] == "p2mg-cg" and info["iterations"] > 0
    np.testing.assert_allclose(u, u_direct, rtol=0, atol=1e-6 * np.abs(u_direct).max())
