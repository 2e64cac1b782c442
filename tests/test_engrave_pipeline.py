"""Method ``engrave`` end to end (paper 000): options, exact gradients of the pipeline, a small
optimization and its outputs.

References: the gradients against central finite differences of the same discrete compliance and
volume (paper eq. 27-28 must be the exact derivative of eq. 22-24); the optimization against its
own uniform start at the same volume (the paper's claim: optimized sizes are stiffer, Fig. 2(e));
watertightness by the edge-pairing test of geometry.intersect.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from stressform.errors import InputError
from stressform.geometry.intersect import is_watertight
from stressform.geometry.mesh_io import read_mesh
from stressform.geometry.primitives import rectangle_mesh
from stressform.geometry.repair import merge_duplicate_vertices
from stressform.methods.engrave import pipeline as pl
from stressform.methods.engrave.layout import restricted_voronoi
from stressform.methods.engrave.options import parse_options
from stressform.workflow.engrave import write_engrave_outputs
from stressform.problem import load_problem

PLATE = (40.0, 16.0)       # mm
THICKNESS = 2.0


def _write_problem(folder, optimize: str) -> object:
    V, F = rectangle_mesh(*PLATE, 20, 8)
    lines = [f"v {x:.10g} {y:.10g} {z:.10g}" for x, y, z in V] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    (folder / "plate.obj").write_text("\n".join(lines) + "\n")
    (folder / "plate.toml").write_text(f"""
[geometry]
mesh = "plate.obj"
kind = "shell"
units = "mm"
thickness = {THICKNESS}

[material]
preset = "PLA"

[[supports]]
name = "wall"
select = {{ box = {{ min = [-0.1, -1, -1], max = [0.1, 17, 1] }} }}
fix = "pin"

[[loads]]
name = "tip"
select = {{ box = {{ min = [39.9, -1, -1], max = [40.1, 17, 1] }} }}
force = [0, 0, -5.0]

[optimize]
method = "engrave"
{optimize}
""")
    return load_problem(folder / "plate.toml")


@pytest.fixture(scope="module")
def plate_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("engrave")
    problem = _write_problem(folder, 'pattern = "regular"\ncells = 8\nvolume_fraction = 0.8\nmax_iterations = 25\n')
    return folder, problem, pl.optimize(problem)


def test_optimization_beats_the_uniform_start_at_the_same_volume(plate_run):
    """The uniform start has the target volume (bisection to 2^-14 of the size range), the result
    meets the budget (within VOLUME_SLACK) and is at least 10 % stiffer than the start; e/e0 > 1
    (holes never stiffen the full shell)."""
    _, _, res = plate_run
    me = res.method
    target = me["volume_target"]
    assert res.initial["volume"] == pytest.approx(target, rel=1e-3)
    assert res.final["volume"] <= target * (1 + pl.VOLUME_SLACK)
    assert res.final["compliance"] < 0.9 * res.initial["compliance"]
    assert 1.0 < me["e_over_e0"] < me["initial_e_over_e0"]
    assert me["status"] in ("converged", "max_iterations")
    assert len(res.history) == me["iterations"] + 1


def test_outputs_watertight_stl_and_result_json(plate_run):
    """engraved.stl read back (vertices merged) is closed and consistently oriented; result.json
    follows the DESIGN.md contract keys."""
    folder, problem, res = plate_run
    out = folder / "out"
    doc = write_engrave_outputs(out, problem, res)
    mesh = read_mesh(out / "engraved.stl")
    _, F, _ = merge_duplicate_vertices(mesh.vertices, mesh.faces, tol=0.0)
    assert res.watertight and is_watertight(F)
    saved = json.loads((out / "result.json").read_text())
    assert saved["command"] == "run" and saved["method"]["name"] == "engrave"
    assert saved["method"]["e_over_e0"] == pytest.approx(res.method["e_over_e0"])
    for key in ("model", "metrics", "history", "timings", "outputs", "notes", "initial", "final"):
        assert key in saved
    assert (out / saved["outputs"]["vtu"]).is_file() and (out / "report.html").is_file()
    assert doc["metrics"]["compliance"] == pytest.approx(res.final["compliance"])


def _small_setup(pattern: str, dual: bool, tmp_path):
    problem = _write_problem(tmp_path, f'pattern = "{pattern}"\ncells = 6\n' + ("dual = true\n" if dual else "")
                             + ('outline = [[0, 0], [2, 0], [2, 1], [1, 2], [0, 1]]\n' if pattern == "custom" else ""))
    opts = parse_options(problem.optimize, "plate.toml")
    from stressform.analysis import build_model

    model = build_model(problem)
    V, F = model.domain.V, model.domain.F
    cell, n = 2.0, 2
    eta = cell / n
    grid_mesh, bg, phi_shell = pl.shell_grid(V, F, THICKNESS, cell, eta, n)
    grid = pl._si_grid(grid_mesh, 1e-3)
    springs = pl.grid_supports(problem, model, grid, 1.0, [])
    loads = pl.grid_loads(problem, model, grid)
    an = pl.GridAnalysis(grid, bg, n, 3.5e9, 0.36, springs, loads, eta)
    layout = restricted_voronoi(V, F, 6, samples_per_cell=200)
    near = phi_shell > -eta
    design = pl.PatternDesign(opts, layout, THICKNESS, 0.4, bg.points[near], phi_shell[near], None)
    return an, design, phi_shell, near, eta


@pytest.mark.parametrize("pattern,dual", [("regular", False), ("irregular", False), ("custom", True)])
def test_compliance_and_volume_gradients_against_finite_differences(pattern, dual, tmp_path):
    """dC/dx and dV/dx of the whole chain (patterns -> Phi -> H -> Hbar -> K -> U) vs central
    differences (step 3e-5 of each variable's range) of the same discrete C and V, to 1e-4
    relative (the issue's bound; measured 2026-12-13 with incompatible super elements and CG to
    1e-12: at most 4e-5 for C, 4e-7 for V; the model is now solved directly, see direct_solve). The min/max of eq. 12/16 has kinks where the active
    pattern changes at a node; a step of 1e-4 already crossed one (3 % error on one strut of the
    dual design), while 1e-5 and below sit on C's round-off floor (1.4e-4 on one entry of the
    regular design since 6c86dd5, 4.7e-4 at 1e-6, with the direct solve): 3e-5 is between both."""
    an, design, phi_shell, near, eta = _small_setup(pattern, dual, tmp_path)
    from stressform.fem.superelement import heaviside_derivative

    import scipy.sparse.linalg as spla

    def direct_solve(hbar):
        """The grid model's compliance and displacements by a sparse LU: a central difference of C
        changes it by ~1e-8 relative, below the noise of multigrid-CG even at a 1e-12 residual (the
        shifted coarsest factorization of 6c86dd5 moved that noise to ~2e-4 of the difference)."""
        lu = spla.splu(an._supported_matrix(hbar).tocsc())
        disp = {case: lu.solve(b) for case, b in an.loads.items()}
        return sum(float(b @ disp[case]) for case, b in an.loads.items()), disp

    def evaluate(x):
        fld = design.field(x)
        phi = phi_shell.copy()
        phi[near] = fld.phi
        vol, _, hbar = an.volume(phi)
        comp, disp = direct_solve(hbar)
        return comp, vol, fld, phi, disp, hbar

    rng = np.random.default_rng(3)
    x = rng.uniform(0.3, 0.7, design.n)
    _, _, fld, phi, disp, hbar = evaluate(x)
    dH = heaviside_derivative(phi[near], eta)
    gC = design.gradient(fld, an.compliance_gradient_H(disp, hbar)[near] * dH)
    gV = design.gradient(fld, an.dV_dH[near] * dH)
    assert np.abs(gV).max() > 0 and np.abs(gC).max() > 0
    h = 3e-5
    for j in rng.choice(design.n, 5, replace=False):
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        cp, vp = evaluate(xp)[:2]
        cm, vm = evaluate(xm)[:2]
        assert gV[j] == pytest.approx((vp - vm) / (2 * h), rel=1e-4, abs=1e-7 * np.abs(gV).max())
        assert gC[j] == pytest.approx((cp - cm) / (2 * h), rel=1e-4, abs=1e-7 * np.abs(gC).max())


def test_self_intersecting_outline_exits_2(tmp_path):
    """A bow-tie outline is rejected when the options are read: InputError (exit code 2) naming
    optimize.outline."""
    problem = _write_problem(tmp_path, 'pattern = "custom"\noutline = [[0, 0], [1, 1], [1, 0], [0, 1]]\n')
    with pytest.raises(InputError) as err:
        pl.optimize(problem)
    assert err.value.exit_code == 2
    assert "optimize.outline" in str(err.value) and "intersects itself" in str(err.value)


def test_unknown_option_names_the_key():
    with pytest.raises(InputError, match=r"optimize\.cell_count: unknown option of method 'engrave'"):
        parse_options({"method": "engrave", "cell_count": 3}, "x.toml")
    with pytest.raises(InputError, match=r"optimize\.ratio"):
        parse_options({"method": "engrave", "ratio": 5}, "x.toml")
    with pytest.raises(InputError, match=r"optimize\.superellipsoid\.q"):
        parse_options({"method": "engrave", "superellipsoid": {"n": 2, "q": 3}}, "x.toml")


def test_orientation_field_on_a_rectangle_is_axis_aligned():
    """On a flat rectangle the smoothest cross field aligned with the boundary is the axis cross
    (analytic), so every pattern angle alpha (eq. 10, frames R^z = I for normals +z) is a multiple
    of pi / 2."""
    V, F = rectangle_mesh(*PLATE, 20, 8)
    layout = restricted_voronoi(V, F, 8, samples_per_cell=200)
    alpha = pl._orientation_field(V, F, layout, band=5.0)
    assert np.abs(np.sin(2 * alpha)).max() < 1e-6


def test_grid_volume_of_a_perforated_plate_converges():
    """Eq. 24 on the shell grid of a 40 x 16 x 2 mm plate with 8 round through-holes of radius
    3.5 mm (Phi = min(phi_shell, distance to the holes' walls)) against the analytic volume of the
    flat-edged slab, t (A - holes) (``shell_implicit`` cuts the wall square at the plate's edges).
    Measured errors (2026-12-13): +2.5 % at super elements of t / 2 (the default), +0.8 % at t / 4
    (1:27 both)."""
    from stressform.fem.superelement import heaviside, subcube_density

    V, F = rectangle_mesh(*PLATE, 20, 8)
    t = THICKNESS
    centres = np.array([[x, y] for y in (4.0, 12.0) for x in (5.0, 15.0, 25.0, 35.0)])
    radius = 3.5
    area = PLATE[0] * PLATE[1]
    exact = t * (area - len(centres) * np.pi * radius ** 2)
    errors = []
    for cell in (t / 2, t / 4):
        eta = cell / 3
        _, bg, phi = pl.shell_grid(V, F, t, cell, eta, 3)
        wall = np.linalg.norm(bg.points[:, None, :2] - centres[None], axis=2).min(axis=1) - radius
        hbar = subcube_density(heaviside(np.minimum(phi, wall), eta), bg)
        errors.append(hbar.sum() * (cell / 3) ** 3 / exact - 1.0)
    assert 0 < errors[1] < errors[0] < 0.035
    assert errors[1] < 0.012


def test_protected_wall_stays_whole_around_loads_and_supports(tmp_path):
    """protect = true: with every pattern at its largest (initial_size = 1, no iteration) the
    printed solid keeps the full wall within the protected reach of the loaded tip edge and the
    supported root edge: every sampled mid-surface point within 4 mm of x = 0 and x = 40 is
    inside the marching-cubes solid (the reach is t + the longest edge, 4.8 mm); without protect,
    holes reach into those strips."""
    strips = []
    for protect in ("true", "false"):
        problem = _write_problem(tmp_path, f'pattern = "regular"\ncells = 8\nvolume_fraction = 0.9\nmax_iterations = 0\n'
                                 f'initial_size = 1.0\nprotect = {protect}\n')
        res = pl.optimize(problem)
        V, F = res.solid_vertices, res.solid_faces
        from stressform.geometry.intersect import ray_hits
        from stressform.geometry.topology import face_normals

        # mid-surface points in the end strips; inside the (outward-oriented) solid when the first
        # face a ray straight up meets faces up too
        x = np.linspace(0.05, 4.0, 12)
        y = np.linspace(0.5, 15.5, 16)
        pts = np.array([[a, b, 0.0] for a in np.r_[x, PLATE[0] - x] for b in y])
        _, face = ray_hits(V, F, pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1)))
        inside = (face >= 0) & (face_normals(V, F)[np.maximum(face, 0), 2] > 0)
        strips.append(float(inside.mean()))
    assert strips[0] == 1.0, strips
    assert strips[1] < 1.0, strips
