"""Method `thickness` (paper 003): exact sensitivities, SLP on cases with analytic optima, the
command line's failure modes and resume."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.sparse as sp

import stressform
from stressform.cli import main
from stressform.geometry.primitives import rectangle_mesh
from stressform.geometry.topology import cotangent_weights
from stressform.methods.thickness.optimizer import SLPOptimizer, design_space
from stressform.methods.thickness.options import ThicknessOptions
from stressform.methods.thickness.sensitivity import ShellThicknessModel, element_thickness_map

from conftest import thickness_plate_problem as _plate_problem

E_ABS, NU = 2e9, 0.3


def cantilever(nx=20, ny=4, L=0.1, b=0.02, curved=False, cases=1):
    """A plate clamped at x = 0 with a tip load (case 2: an in-plane + twisting load)."""
    V, F = rectangle_mesh(L, b, nx, ny)
    V = np.c_[V, np.zeros(len(V))] if V.shape[1] == 2 else np.asarray(V, float)
    if curved:
        V[:, 2] = 0.02 * np.sin(3 * V[:, 0] / L) + 0.01 * V[:, 1] / b
    n = len(V)
    cons = np.zeros(6 * n, bool)
    cons[(np.flatnonzero(V[:, 0] < 1e-12)[:, None] * 6 + np.arange(6)).ravel()] = True
    tip = np.flatnonzero(V[:, 0] > L - 1e-12)
    f = np.zeros((6 * n, cases))
    f[tip * 6 + 2, 0] = -10.0 / len(tip)
    if cases > 1:
        f[tip * 6 + 1, 1] = 20.0 / len(tip)
        f[tip * 6 + 2, 1] = 5.0 * np.sign(V[tip, 1] - b / 2) / len(tip)
    return V, F, cons, f


@pytest.mark.parametrize("variables", ["vertex", "patch"])
def test_stress_sensitivities_match_central_differences(variables):
    # Reference: fourth-order central differences of the full solve (h = 1e-3 relative: the solves are
    # accurate to a relative residual ~3e-10, so smaller steps measure round-off); both the
    # direct and the adjoint method, both load cases, a curved shell (membrane + bending).
    V, F, cons, f = cantilever(10, 4, curved=True, cases=2)
    n = len(V)
    model = ShellThicknessModel(V, F, E_ABS, NU, cons, f, refinement_steps=2)
    rng = np.random.default_rng(1)
    if variables == "vertex":
        P = sp.identity(n, format="csr")
    else:  # three patches along x plus a transitional strip of own vertices
        band = np.minimum((V[:, 0] / 0.1 * 3).astype(int), 2)
        own = np.abs(V[:, 0] - 0.05) < 0.006
        cols = np.where(own, 3 + np.cumsum(own) - 1, band)
        P = sp.csr_matrix((np.ones(n), (np.arange(n), cols)), shape=(n, 3 + int(own.sum())))
    A = element_thickness_map(F, P)
    z0 = 1e-3 * (1 + 0.5 * rng.random(P.shape[1]))
    state = model.solve(A @ z0)
    pts = rng.choice(2 * len(F), 9, replace=False)
    W = sp.csr_matrix((np.ones(9), (np.arange(9), pts)), shape=(9, 2 * len(F)))
    cols = rng.choice(P.shape[1], min(6, P.shape[1]), replace=False)
    for case in range(2):
        Jd, _ = model.measure_jacobian(state, A, case, W, "direct")
        Ja, _ = model.measure_jacobian(state, A, case, W, "adjoint")
        np.testing.assert_allclose(Ja, Jd, rtol=0, atol=1e-9 * np.abs(Jd).max())
        for j in cols:
            h = 1e-3 * z0[j]

            def vm_at(dz, j=j):
                z = z0.copy()
                z[j] += dz
                return model.solve(A @ z).vm[case].ravel()[pts]

            # fourth-order central difference: truncation O(h^4), round-off ~3e-10 / 1e-3
            fd = (8 * (vm_at(h) - vm_at(-h)) - (vm_at(2 * h) - vm_at(-2 * h))) / (12 * h)
            scale = np.abs(Jd[:, j]).max()
            assert np.abs(fd - Jd[:, j]).max() <= 1e-5 * scale, (case, j)


def _optimize(V, F, cons, f, vertex_patch, limit=30e6, **options):
    model = ShellThicknessModel(V, F, E_ABS, 0.0, cons, f)
    space = design_space(V, F, vertex_patch, 0.4e-3, np.full(len(V), 5e-3), cotangent_weights(V, F))
    opt = SLPOptimizer(model, F, space, limit, 1e-4, ThicknessOptions(**options))
    res = opt.run(0.8 * space.alpha_max(), 0.8 * space.beta_max())
    return res, space


def test_uniform_thickness_meets_beam_formula():
    # One patch: the least uniform wall of a tip-loaded cantilever plate, sigma = 6 P L / (b t^2)
    # at the root (the root elements' centroids sit h/3 inboard: 0.5 % below at nx = 40).
    V, F, cons, f = cantilever(40, 8)
    res, _ = _optimize(V, F, cons, f, np.zeros(len(V), int))
    assert res.converged and res.feasible
    t_beam = np.sqrt(6 * 10.0 * 0.1 / (0.02 * 30e6))
    assert res.alpha[0] == pytest.approx(t_beam, rel=0.01)
    assert res.state.max_von_mises == pytest.approx(30e6, rel=1e-3)


def test_vertex_thickness_is_fully_stressed_beam():
    # Every vertex its own thickness (exact rows, direct sensitivities): the optimum is the fully
    # stressed beam t(x) ~ sqrt(L - x), whose volume is 2/3 of the uniform beam's (analytic).
    V, F, cons, f = cantilever(20, 4)
    res, space = _optimize(V, F, cons, f, -np.ones(len(V), int), exact_constraints=10**6)
    assert res.feasible and res.state.max_von_mises <= 30e6 * 1.001
    uniform = 0.1 * 0.02 * np.sqrt(6 * 10.0 * 0.1 / (0.02 * 30e6))
    assert (space.vertex_volume @ res.t_vertex) / uniform == pytest.approx(2 / 3, rel=0.04)
    root, mid = np.abs(V[:, 0]) < 1e-9, np.abs(V[:, 0] - 0.05) < 1e-9
    assert res.t_vertex[mid].mean() / res.t_vertex[root].mean() == pytest.approx(np.sqrt(0.5), rel=0.06)


def test_vertex_mode_aggregated_mma_is_feasible():
    # Many variables: aggregated adjoint measures and MMA; the result must be feasible and lighter
    # than the uniform optimum (it cannot beat the fully stressed 2/3 by more than discretization).
    V, F, cons, f = cantilever(20, 4)
    res, space = _optimize(V, F, cons, f, -np.ones(len(V), int), direct_limit=10, aggregate_clusters=16,
                           max_iterations=40)
    assert res.feasible and res.state.max_von_mises <= 30e6 * 1.001
    uniform = 0.1 * 0.02 * np.sqrt(6 * 10.0 * 0.1 / (0.02 * 30e6))
    ratio = (space.vertex_volume @ res.t_vertex) / uniform
    assert 0.6 < ratio < 0.9


def test_impossible_limit_exits_3_and_writes_best_design(tmp_path, capsys):
    path = _plate_problem(tmp_path, 1e3, "verify = false")
    rc = main(["run", str(path), "-o", str(tmp_path / "out"), "--quiet"])
    assert rc == 3
    err = capsys.readouterr().err
    assert "cannot be met even at the largest thickness" in err and "triangles within" in err
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    assert result["method"]["status"] == "infeasible" and "error" in result
    # a flat plate: nothing caps t_max but t^d, so there is nothing to smooth (issue 25 item 5)
    bound = result["method"]["thickness_bound"]
    assert not bound["relieved"] and bound["vertices_capped"] == 0 and bound["vertices_below_cap"] == 0
    assert bound["lowest"] == pytest.approx(bound["cap"])
    assert (tmp_path / "out" / "thickened.stl").is_file()


@pytest.mark.parametrize("extra, key", [("patches = 0", "optimize.patches"), ("mode = \"voxel\"", "optimize.mode"),
                                        ("speed = 3", "optimize.speed"), ("tolerance = 2.0", "optimize.tolerance")])
def test_bad_options_exit_2(tmp_path, capsys, extra, key):
    path = _plate_problem(tmp_path, 30e6, extra)
    assert main(["run", str(path), "-o", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: plate.toml: " + key) and "\n" not in err


def test_interrupted_run_resumes_from_its_checkpoint(tmp_path):
    from stressform.methods.thickness.pipeline import optimize
    from stressform.problem import load_problem

    # two patches: 7 iterations (patch, transition, patch, transition phases), cut after 2; the
    # exact comparison of resumed and uninterrupted runs, in MKL's reproducible mode, is in
    # test_resume.py (here, in this process, PARDISO's threaded rounding may differ)
    path = _plate_problem(tmp_path, 20e6, "patches = 2\nmax_iterations = 2")
    ck = tmp_path / "ck.npz"
    first = optimize(load_problem(path), checkpoint=ck)
    slp = lambda res: [h["iteration"] for h in res.history if h["phase"] != "restore"]  # noqa: E731
    assert ck.is_file() and slp(first) == [1, 2]
    path.write_text(path.read_text().replace("max_iterations = 2", "max_iterations = 30"))
    resumed = optimize(load_problem(path), checkpoint=ck, resume=True)
    assert slp(resumed)[:3] == [1, 2, 3] and resumed.history[:2] == first.history[:2]
    assert "resumed from checkpoint ck.npz after iteration 2" in resumed.notes
    fresh = optimize(load_problem(path))
    assert resumed.method["iterations"] == fresh.method["iterations"] > 2
    assert resumed.method["max_stress_ratio"] <= 1.001
    assert resumed.final.metrics["volume"] == pytest.approx(fresh.final.metrics["volume"], rel=2e-3)
    # another problem (a different load) does not take the checkpoint
    path.write_text(path.read_text().replace("force = [0, 0, -5.0]", "force = [0, 0, -4.0]"))
    other = optimize(load_problem(path), checkpoint=ck, resume=True)
    assert slp(other)[0] == 1 and other.history[0] != first.history[0]
    assert "checkpoint ck.npz was written for another problem/mesh; started over" in other.notes


def test_run_verifies_the_part_and_writes_outputs(tmp_path):
    # End to end on a small cantilever plate: optimize, thicken, verify as a P2 solid, baseline.
    path = _plate_problem(tmp_path, 20e6, "patches = 1\nmin_thickness = 1.0")
    out = tmp_path / "out"
    stressform.run(path, out=out)
    result = json.loads((out / "result.json").read_text())
    for name in ("thickened.stl", "thickness.vtu", "part.ply", "report.html", "verification.vtu"):
        assert (out / name).is_file(), name
    assert not (out / "thickness-checkpoint.npz").exists()      # removed after a finished run
    m = result["method"]
    assert m["status"] == "converged" and m["max_stress_ratio"] == pytest.approx(1.0, abs=1e-3)
    assert result["final"]["max_von_mises"] <= 20e6 * 1.001
    # Reference: beam theory for the root bending stress 6 P L / (b t^2) = 20 MPa -> t = 1.22 mm;
    # the shell model's centroid stress sits h/3 inboard, so the optimum is ~1-2% thinner.
    t = m["thickness_range"][0]
    assert t == pytest.approx(np.sqrt(6 * 5.0 * 0.1 / (0.02 * 20e6)), rel=0.03)
    # the solid check agrees with the shell within the clamp's local effects (10%) in compliance
    ver, base = result["verification"], result["baseline"]
    assert ver["metrics"]["compliance"] == pytest.approx(result["final"]["compliance"], rel=0.10)
    assert base["kind"] == "uniform-shell" and base["compliance_ratio"] == pytest.approx(1.0, rel=0.02)
    slp = [h["iteration"] for h in result["history"] if h["phase"] != "restore"]
    assert slp == list(range(1, m["iterations"] + 1))


def test_alternating_scheme_on_the_table(tmp_path):
    # Paper 003 §4.3 / Fig. 10: the alternating scheme converges and gives a smoother thickness than
    # optimizing patches and vertices in one LP. Measured here on the shipped table (5 patches,
    # min 0.8 mm): both converge to the same volume (48.5 % saved); the alternating field's gradient
    # norm is 1 % lower (0.0345 vs 0.0349). With HiGHS and exact sensitivities the joint LP is not
    # unstable (the paper's GLPK was), so the margin is small; with a 0.4 mm minimum the joint
    # design is lighter and smoother (bench/results/thickness.md, issue note).
    from stressform.examples import EXAMPLES_DIR
    from stressform.methods.thickness.pipeline import optimize
    from stressform.problem import load_problem

    src = (EXAMPLES_DIR / "table.toml").read_text().replace('mesh = "table.obj"',
                                                           f'mesh = "{(EXAMPLES_DIR / "table.obj").as_posix()}"')
    runs = {}
    for alternate in (True, False):
        path = tmp_path / f"table-{alternate}.toml"
        path.write_text(src.replace("patches = 5", f"patches = 5\nalternate = {str(alternate).lower()}"))
        runs[alternate] = optimize(load_problem(path)).method
    alt, joint = runs[True], runs[False]
    assert alt["status"] == "converged" and alt["iterations"] <= 20
    assert alt["max_stress_ratio"] <= 1.001 and joint["max_stress_ratio"] <= 1.001
    assert alt["volume_saved_fraction"] == pytest.approx(joint["volume_saved_fraction"], abs=0.01)
    assert alt["thickness_gradient_norm"] < joint["thickness_gradient_norm"]


def test_fully_stressed_start_is_exact_for_a_bending_cantilever():
    # Stress in a plate cantilever goes like 1/t^2, so one fully-stressed resizing from t_max lands
    # on the uniform optimum t = sqrt(6 P L / (b sigma)) (beam formula, as above) -- up to the clip
    # at START_FRACTION t_max, which this t_max (5 mm) leaves inactive.
    from stressform.methods.thickness.pipeline import fully_stressed_start

    V, F, cons, f = cantilever(40, 8)
    model = ShellThicknessModel(V, F, E_ABS, 0.0, cons, f)
    space = design_space(V, F, np.zeros(len(V), int), 0.4e-3, np.full(len(V), 5e-3), cotangent_weights(V, F))
    at_max = model.solve(np.full(len(F), 5e-3))
    start = fully_stressed_start(space, F, at_max.vm, 30e6)
    t_beam = np.sqrt(6 * 10.0 * 0.1 / (0.02 * 30e6))
    assert start[0] == pytest.approx(t_beam, rel=0.01)
    assert model.solve(np.full(len(F), start[0])).max_von_mises == pytest.approx(30e6, rel=2e-3)


def _stepped_cantilever():
    """The cantilever with two patches (root half, tip half) and transitional vertices around
    x = L/2 and at the root: (V, F, shell model, design space (t_max 5 mm), transitional count)."""
    V, F, cons, f = cantilever(20, 4)
    x = V[:, 0]
    vertex_patch = np.where(x < 0.05, 0, 1)
    vertex_patch[(np.abs(x - 0.05) < 0.011) | (x < 0.006)] = -1
    model = ShellThicknessModel(V, F, E_ABS, 0.0, cons, f)
    space = design_space(V, F, vertex_patch, 0.4e-3, np.full(len(V), 5e-3), cotangent_weights(V, F))
    return V, F, model, space, int(np.sum(vertex_patch == -1))


def test_phase_two_moves_the_patches_when_it_runs_mma():
    # Two patches (root half, tip half) and transitional vertices around x = L/2 and at the root; a
    # direct_limit below their number makes phase 2 an MMA step, which then moves patch and
    # transitional thicknesses together ("joint"). The result must be feasible and lighter than the
    # uniform optimum (a two-step stepped beam is, analytically: 0.854 of it at the best step).
    V, F, model, space, n_t = _stepped_cantilever()
    opt = SLPOptimizer(model, F, space, 30e6, 1e-4, ThicknessOptions(direct_limit=n_t - 1, max_iterations=40))
    assert opt.phases() == ["patch", "joint"]
    assert SLPOptimizer(model, F, space, 30e6, 1e-4, ThicknessOptions()).phases() == ["patch", "transition"]
    res = opt.run(0.8 * space.alpha_max(), 0.8 * space.beta_max())
    assert res.feasible and res.state.max_von_mises <= 30e6 * 1.001
    assert any(h["phase"] == "joint" for h in res.history)
    uniform = 0.1 * 0.02 * np.sqrt(6 * 10.0 * 0.1 / (0.02 * 30e6))
    assert (space.vertex_volume @ res.t_vertex) / uniform < 0.95


def _ring_problem(tmp_path, relieve: bool):
    """A 100 x 100 mm ABS plate with a sharp ring valley (conftest.ring_crease, slope 1.5, radius
    25 mm) clamped at x = -50, 900 N down on the valley at (-25, 0, 0) (within 4 mm), limit 32.5 MPa,
    t_max capped at 5 mm: the valley caps t_max at 3.3 mm (wall_allowance), where the load needs more."""
    from conftest import plate_problem, ring_crease

    V, F, _ = ring_crease(1.5, 30)
    return plate_problem(tmp_path, f"""[optimize]
method = "thickness"
max_stress = 32.5e6
max_thickness = 5.0
patches = 2
relieve_bounds = {str(relieve).lower()}
verify = false
""", force=-900.0, mesh=(50.0 * V, F), load_select="{ sphere = { center = [-25, 0, 0], radius = 4.0 } }")


def test_a_concavity_that_caps_t_max_is_smoothed_instead_of_exit_3(tmp_path, capsys):
    # Issue 25 item 5 (paper 003 §6). Measured (this implementation, 2026-12-25): at t_max the valley
    # reaches 1.033 x the limit (exit 3 without relieve_bounds); smoothing it (70 vertices moved, at
    # most 1.4 mm, one round) lets 28 vertices take a thicker wall, 0.973 x at t_max, and the run
    # converges at the limit. Tolerances: the feasibility tolerance (1e-3) on the final stress;
    # the ratios at t_max within 1% of the measured ones.
    from stressform.methods.thickness.pipeline import InfeasibleDesign, optimize
    from stressform.problem import load_problem

    with pytest.raises(InfeasibleDesign, match="cannot be met even at the largest thickness"):
        optimize(load_problem(_ring_problem(tmp_path, relieve=False)))
    lines = []
    res = optimize(load_problem(_ring_problem(tmp_path, relieve=True)), progress=lines.append)
    m, bound = res.method, res.method["thickness_bound"]
    assert m["status"] == "converged" and m["max_stress_ratio"] <= 1 + 1e-3
    assert bound["relieved"] and bound["vertices_capped"] > 0 and bound["still_capped"] == 0
    before, after = bound["max_stress_ratio_at_t_max"]
    assert before == pytest.approx(1.033, rel=0.01) and after == pytest.approx(0.973, rel=0.01)
    assert 0 < bound["vertices_raised"] and 0 < bound["max_move"] < 2.5e-3       # under an edge (3.3 mm)
    lo, hi = np.array(bound["moved_region"])
    assert lo[0] > -40 and hi[0] < -10                  # only around the valley under the load
    assert res.surface is not None and any("t_max relieved" in ln for ln in lines)


def test_smoothness_rows_hold_at_the_end_of_an_mma_phase():
    # Eq. 13's |t_i - sum_j lambda_j t_j| <= zeta in a joint (MMA) phase too (issue 25 item 6): the
    # stepped cantilever above with zeta = 0.1 mm. Measured: without the smoothness projection of the
    # MMA step the rows reached 5.67 zeta at the end (gradient norm 0.0474); with it 1.000 zeta
    # (0.0318), for 0.6 % more volume. Tolerance: the LP's (HiGHS) feasibility, 1e-6 relative.
    from stressform.methods.thickness.optimizer import smoothness_ratio
    from stressform.methods.thickness.pipeline import thickness_gradient_norm

    V, F, model, space, n_t = _stepped_cantilever()
    zeta = 1e-4
    opt = SLPOptimizer(model, F, space, 30e6, zeta, ThicknessOptions(direct_limit=n_t - 1, max_iterations=40))
    res = opt.run(0.8 * space.alpha_max(), 0.8 * space.beta_max())
    assert res.feasible and res.state.max_von_mises <= 30e6 * 1.001
    joint = [h for h in res.history if h["phase"] == "joint"]
    assert joint and all("mma" in h["sensitivities"] for h in joint)
    assert max(h["smoothness_ratio"] for h in joint) <= 1 + 1e-6
    assert smoothness_ratio(space, res.t_vertex, zeta) <= 1 + 1e-6
    assert thickness_gradient_norm(V, F, res.t_vertex) < 0.040
    # smooth_mma = false: the MMA phases as before, the rows far from held (5.67 zeta measured)
    rough = SLPOptimizer(model, F, space, 30e6, zeta, ThicknessOptions(direct_limit=n_t - 1, max_iterations=40,
                                                                      smooth_mma=False))
    assert smoothness_ratio(space, rough.run(0.8 * space.alpha_max(), 0.8 * space.beta_max()).t_vertex, zeta) > 3
    uniform = 0.1 * 0.02 * np.sqrt(6 * 10.0 * 0.1 / (0.02 * 30e6))
    assert (space.vertex_volume @ res.t_vertex) / uniform < 0.95


@pytest.mark.parametrize("phase", ["patch", "transition", "joint"])
def test_volume_sensitivities_match_central_differences(phase):
    # The optimizer's volume gradient (its LP / MMA cost, M^T s) against central differences of the
    # shell volume sum_f area_f t_f computed from scratch (triangle thickness = mean of its vertices',
    # areas from the cross product); the volume is linear, so the agreement is to round-off.
    V, F, cons, f = cantilever(10, 4, curved=True)
    x = V[:, 0]
    vertex_patch = np.minimum((x / 0.1 * 3).astype(int), 2)
    vertex_patch[np.abs(x - 0.05) < 0.006] = -1
    model = ShellThicknessModel(V, F, E_ABS, NU, cons, f)
    space = design_space(V, F, vertex_patch, 0.4e-3, np.full(len(V), 5e-3), cotangent_weights(V, F))
    opt = SLPOptimizer(model, F, space, 30e6, 1e-4, ThicknessOptions())
    rng = np.random.default_rng(2)
    alpha = 1e-3 * (1 + rng.random(space.n_patches))
    beta = 1e-3 * (1 + rng.random(space.n_transitional))
    M, c, z, _, _, _ = opt._phase_map(phase, alpha, beta)
    gradient = np.asarray(M.T @ space.vertex_volume).ravel()
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)

    def volume(zz):
        t_v = M @ zz + c
        return float(area @ t_v[F].mean(axis=1))

    for j in rng.choice(len(z), min(5, len(z)), replace=False):
        h = 1e-3 * z[j]
        e = np.zeros(len(z))
        e[j] = h
        fd = (volume(z + e) - volume(z - e)) / (2 * h)
        assert fd == pytest.approx(gradient[j], rel=1e-5)


def test_floor_bounds_every_variable_from_below():
    # issue 22's repair round: with a floor (a design the round may only thicken), the optimum of the
    # fully stressed cantilever keeps every vertex at or above the floor -- the floor is 1.2 x the
    # unfloored optimum at the tip half, where the limit then does not bind, so that half sits on it.
    V, F, cons, f = cantilever(20, 4)
    free, space = _optimize(V, F, cons, f, -np.ones(len(V), int), exact_constraints=10**6)
    floor = np.where(V[:, 0] > 0.05, 1.2 * free.t_vertex, 0.0)
    model = ShellThicknessModel(V, F, E_ABS, 0.0, cons, f)
    space2 = design_space(V, F, -np.ones(len(V), int), 0.4e-3, np.full(len(V), 5e-3), cotangent_weights(V, F))
    space2.beta_floor = floor[space2.transitional]
    opt = SLPOptimizer(model, F, space2, 30e6, 1e-4, ThicknessOptions(exact_constraints=10**6))
    res = opt.run(space2.alpha_min(), np.maximum(space2.beta_min(), free.beta))
    assert res.feasible and res.state.max_von_mises <= 30e6 * 1.001
    assert np.all(res.t_vertex >= np.maximum(floor, 0.4e-3) * (1 - 1e-9))
    tip = V[:, 0] > 0.05
    s = space2.vertex_volume[tip]
    assert s @ res.t_vertex[tip] <= 1.05 * (s @ np.maximum(floor[tip], 0.4e-3))   # (smoothness lifts a few)
    # the root half, unfloored, keeps its optimum to the optimizer's tolerance
    root = V[:, 0] < 0.04
    assert np.allclose(res.t_vertex[root], free.t_vertex[root], rtol=0.05)
