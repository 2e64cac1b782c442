"""The ``truss`` method end to end (paper 004): options, frame boundary conditions, the bar in
bending from its problem file to truss.stl / truss.vtu / result.json, the axis-aligned baseline,
sizing, and bad input.

The bar runs on a structured tet mesh (``box_tet_mesh``, written as VTU) instead of fTetWild's, so
that the numbers are deterministic (fTetWild is multithreaded and not reproducible run to run).
"""

from __future__ import annotations

import json
from pathlib import Path

import meshio
import numpy as np
import pytest
import trimesh

from stressform.errors import InputError
from stressform.geometry.intersect import is_watertight
from stressform.geometry.primitives import box_tet_mesh
from stressform.methods.truss import pipeline
from stressform.methods.truss.options import parse_options
from stressform.workflow.truss import write_truss_outputs
from stressform.methods.truss.pipeline import optimize
from stressform.methods.truss.shapes import bar_surface, deck_surface
from stressform.problem import parse_problem, tomllib

EXAMPLES = Path(__file__).resolve().parents[1] / "src" / "stressform" / "examples"
BUNNY = Path(__file__).resolve().parents[2] / "shared" / "meshes" / "stanford-bunny.obj"


def bar_problem(tmp_path: Path, **optimize_keys):
    """truss-bar-bending.toml on a 36 x 6 x 6 structured tet mesh of the same 120 x 20 x 20 mm bar."""
    points, tets = box_tet_mesh((120.0, 20.0, 20.0), (36, 6, 6))
    mesh = tmp_path / "bar.vtu"
    if not mesh.exists():
        meshio.write(mesh, meshio.Mesh(points, [("tetra", tets)]))
    with open(EXAMPLES / "truss-bar-bending.toml", "rb") as fh:
        data = tomllib.load(fh)
    data["geometry"]["mesh"] = str(mesh)
    for key in ("min_radius", "sizing"):              # the example's 1.6 mm struts, stress sizing: the defaults
        data["optimize"].pop(key, None)
    data["optimize"].update(optimize_keys)
    return parse_problem(data, tmp_path / "truss-bar-bending.toml")


@pytest.fixture(scope="module")
def bending(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bending")
    problem = bar_problem(tmp, sizing="uniform")          # the paper's sizing (the example sizes for stress)
    messages: list[str] = []
    result = optimize(problem, progress=messages.append)
    written = write_truss_outputs(tmp / "out", problem, result)
    return problem, result, written, tmp / "out", messages


def test_bending_outputs(bending):
    _, result, written, out, messages = bending
    # truss.stl: a closed, oriented 2-manifold whose volume is the printed volume of result.json
    mesh = trimesh.load(out / "truss.stl", force="mesh")
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert is_watertight(result.solid_faces)
    printed = written["method"]["printed_volume"]
    assert mesh.volume * 1e-9 == pytest.approx(printed, rel=1e-4)   # STL stores float32 (rel ~1e-7 each)
    # member cylinders pi r^2 l fill the budget exactly (uniform sizing); the printed union differs
    # by the node spheres (added) and the overlaps of the tubes at the joints (counted twice in
    # pi r^2 l): measured 0.90 of it here
    assert written["method"]["volume_over_solid"] == pytest.approx(0.1, rel=1e-12)
    assert printed / written["method"]["volume"] == pytest.approx(1.0, abs=0.2)
    # truss.vtu: the graph as lines with per-member radius, axial force and stress, in the problem's
    # units (mm) and MPa
    vtu = meshio.read(out / "truss.vtu")
    lines = vtu.cells_dict["line"]
    assert len(lines) == written["method"]["counts"]["members"]
    radius = vtu.cell_data_dict["radius"]["line"]
    np.testing.assert_allclose(radius, written["method"]["radius"]["mean"] / 1e-3, rtol=1e-12)
    assert {"axial_force", "stress"} <= set(vtu.cell_data_dict)
    assert bytes(vtu.field_data["length_unit"]).decode() == "mm"
    # the nodes and the printed solid (truss.3mf, mm) agree but for a member radius or so (not 1000x)
    assert np.allclose(vtu.points.max(axis=0), trimesh.load(out / "truss.3mf", force="mesh").bounds[1], rtol=0.1)
    # result.json: DESIGN.md's contract
    saved = json.loads((out / "result.json").read_text())
    assert saved["command"] == "run" and saved["model"]["kind"] == "solid"
    assert set(saved["metrics"]) == {"compliance", "max_displacement", "max_von_mises", "volume", "mass",
                                     "safety_factor"}
    assert set(saved["timings"]) >= {"sim", "frames", "tex", "extract", "sizing", "geometry", "total"}
    assert saved["outputs"] == {"mesh": "truss.stl", "mesh_3mf": "truss.3mf", "vtu": "truss.vtu",
                                "report": "report.html"}
    assert saved["units"] == "mm"
    assert (out / "report.html").stat().st_size > 10_000
    counts = saved["method"]["counts"]
    assert sum(counts["members_per_family"].values()) == counts["members"]
    assert counts["bad_tet_curves"] == 0            # paper 004 §4.4: each curve piece enters/leaves once
    assert any(m.startswith("frame field") for m in messages)


def test_bending_frame_loads_keep_the_total(bending):
    """The frame's nodal loads sum to the problem's 100 N (frame_loads moves forces, never scales)."""
    _, result, _, _, _ = bending
    total = result.truss.loads[:, :3].sum(axis=0)
    np.testing.assert_allclose(total, [0.0, 0.0, -100.0], atol=1e-9)
    nodes = result.truss.graph.nodes
    held = result.truss.fixed[:, :3].all(axis=1)
    # both bottom end edges are held (paper Fig. 10), and only nodes within one mean boundary edge
    # (3.33 mm on this mesh) of them: frame_supports' rule for selections without faces
    to_edge = np.hypot(np.minimum(nodes[held, 0], 120.0 - nodes[held, 0]), nodes[held, 2])
    assert np.all(to_edge <= 20.0 / 6 * 1.5)
    assert np.any(nodes[held, 0] < 1.0) and np.any(nodes[held, 0] > 119.0)
    loaded = np.any(result.truss.loads != 0, axis=1)
    assert np.all(np.abs(nodes[loaded, 0] - 60.0) < 10.0) and np.all(nodes[loaded, 2] > 14.0)


def test_stress_aligned_beats_axis_lattice_at_equal_volume(bending):
    """The issue's claim: at equal volume the stress-aligned truss has a lower frame compliance than
    the axis-aligned lattice. Measured 3.08 on this mesh, both layouts at their stiffest of 8 lattice
    phases (1.19 with both ends clamped, the example's earlier supports)."""
    _, result, written, _, _ = bending
    base = written["method"]["axis_baseline"]
    assert base["volume"] == pytest.approx(written["method"]["frame_uniform"]["volume"], rel=1e-12)
    assert base["frame_compliance"] > result.truss.uniform.compliance
    assert base["compliance_ratio"] > 2.0
    # each layout kept its stiffest lattice phase (pipeline.lattice_shifts)
    for phase in (written["method"]["lattice_phase"], base["lattice_phase"]):
        assert phase["tried"] == 8 and phase["spread"] >= 1.0
    assert written["baseline"]["kind"] == "axis-lattice"
    # the frame field follows the principal stress: mean angle of r1 over well-separated tets
    assert written["method"]["frame_alignment_deg"] < 15.0


def test_stress_sizing_lowers_max_stress_at_equal_volume(tmp_path):
    """Fully stressed design reaches the limit, and a uniform truss of the same volume is more
    stressed (both solved on the same frame)."""
    limit = 60e6
    problem = bar_problem(tmp_path, sizing="stress", max_stress=limit, baseline=False, max_radius=3.0)
    result = optimize(problem)
    m = result.method
    # sizing.py: at its tolerance the members above min_radius are within ~3e-4 of the limit
    assert result.truss.sized.converged
    assert m["frame_max_stress"] == pytest.approx(limit, rel=1e-3)
    assert m["uniform_at_sized_volume"]["max_stress"] > 1.5 * m["frame_max_stress"]
    assert result.truss.sized.radii.min() >= 0.4e-3 * (1 - 1e-12)              # printable minimum


def test_repair_thickens_only_the_members_it_names(tmp_path):
    """thicken_members (issue 22's repair round for trusses): the named members' radii grow by the
    factor (others unchanged, no re-sizing), the frame is solved at the new radii -- their stresses
    fall, the member volume rises by exactly sum pi (r'^2 - r^2) l -- and the printed solid is
    rebuilt and grows."""
    problem = bar_problem(tmp_path, sizing="stress", max_stress=60e6, baseline=False, max_radius=3.0)
    result = optimize(problem)
    sized = result.truss.sized
    hot = np.argsort(sized.stresses)[-5:]                 # the five most stressed members
    growth = np.ones(len(sized.radii))
    growth[hot] = 1.2
    result.axis_check = "the baseline's check"          # kept over rounds: its layout does not change
    new = pipeline.thicken_members(problem, result, growth, growth**2)
    assert new.axis_check == "the baseline's check"
    r0, r1 = sized.radii, new.truss.sized.radii
    np.testing.assert_allclose(r1[hot], 1.2 * r0[hot], rtol=1e-12)
    np.testing.assert_array_equal(np.delete(r1, hot), np.delete(r0, hot))
    lengths = np.linalg.norm(np.diff(result.truss.graph.nodes[result.truss.edges], axis=1)[:, 0], axis=1)
    added = np.pi * ((r1**2 - r0**2) * lengths * problem.length_to_si).sum()
    assert new.method["volume"] - result.method["volume"] == pytest.approx(added, rel=1e-9)
    assert new.truss.sized.stresses[hot].max() < sized.stresses[hot].max()
    assert new.method["printed_volume"] > result.method["printed_volume"]
    assert new.stress_factor[hot] == pytest.approx(1.44) and new.method["stress_factor_max"] == pytest.approx(1.44)


def test_compliance_sizing_lowers_compliance_at_equal_volume(tmp_path):
    problem = bar_problem(tmp_path, sizing="compliance", baseline=False)
    result = optimize(problem)
    m = result.method
    assert m["frame_sized"]["volume"] == pytest.approx(m["frame_uniform"]["volume"], rel=1e-9)
    assert m["frame_sized"]["compliance"] < 0.8 * m["frame_uniform"]["compliance"]


def test_options_are_validated():
    assert parse_options({"method": "truss"}, "p.toml").resolution == 8.0
    with pytest.raises(InputError, match=r"p\.toml: optimize\.resolutoin: unknown option of method 'truss'"):
        parse_options({"method": "truss", "resolutoin": 8}, "p.toml")
    with pytest.raises(InputError, match=r"optimize\.sizing: expected one of"):
        parse_options({"method": "truss", "sizing": "heavy"}, "p.toml")
    with pytest.raises(InputError, match=r"optimize\.volume_fraction"):
        parse_options({"method": "truss", "volume_fraction": 1.5}, "p.toml")
    with pytest.raises(InputError, match=r"optimize\.max_volume"):
        parse_options({"method": "truss", "edge_length": 2.0, "max_volume": 1.0}, "p.toml")
    assert parse_options({"method": "truss", "radius": 1.5}, "p.toml").radius == 1.5
    assert parse_options({"method": "truss", "skin": "none"}, "p.toml").skin is None


def test_example_surfaces_are_closed():
    for V, F in (bar_surface(), deck_surface()):
        mesh = trimesh.Trimesh(V, F, process=False)
        assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert trimesh.Trimesh(*bar_surface(), process=False).volume == pytest.approx(120 * 20 * 20, rel=1e-12)


def _bunny_problem(tmp_path: Path, repair: bool):
    data = {"geometry": {"mesh": str(BUNNY), "kind": "solid", "units": "m"},
            "material": {"preset": "ABS"},
            "analysis": {"repair": repair},
            "supports": [{"name": "base", "select": {"extreme": {"axis": "y", "side": "min", "tol": 0.005}},
                          "fix": "pin"}],
            "loads": [{"name": "push", "select": {"extreme": {"axis": "y", "side": "max", "tol": 0.005}},
                       "force": [0.0, -10.0, 0.0]}],
            "optimize": {"method": "truss"}}
    return parse_problem(data, tmp_path / "bunny.toml")


@pytest.mark.skipif(not BUNNY.is_file(), reason="shared mesh stanford-bunny.obj not available")
def test_open_surface_needs_repair(tmp_path, monkeypatch):
    with pytest.raises(InputError, match=r"bunny\.toml: geometry\.mesh 'stanford-bunny\.obj': .*not closed") as err:
        optimize(_bunny_problem(tmp_path, repair=False))
    assert err.value.exit_code == 2
    # with repair = true the holes are filled and the closed surface goes on to fTetWild (stubbed
    # here: tetrahedralizing the 70k-triangle bunny takes minutes)
    seen = {}

    class Reached(Exception):
        pass

    def stub(V, F, edge):
        seen.update(V=V, F=F, edge=edge)
        raise Reached

    monkeypatch.setattr(pipeline, "tetrahedralize", stub)
    with pytest.raises(Reached):
        optimize(_bunny_problem(tmp_path, repair=True))
    assert is_watertight(seen["F"])
    assert seen["edge"] == pytest.approx(np.ptp(seen["V"], axis=0).max() / 8.0 / 3.0, rel=1e-12)


def test_shell_problem_is_rejected(tmp_path):
    with open(EXAMPLES / "table.toml", "rb") as fh:
        data = tomllib.load(fh)
    data["geometry"]["mesh"] = str(EXAMPLES / "table.obj")
    data["optimize"] = {"method": "truss"}
    data.pop("check", None)
    with pytest.raises(InputError, match="'truss' fills a closed solid"):
        optimize(parse_problem(data, tmp_path / "table.toml"))


def test_skin_is_the_part_minus_its_inward_offset():
    """The skin of a box is the box minus the box shrunk by the skin on every side (exact for a
    box; marching cubes on a grid of skin / 2 rounds the inner corners: 1 % here)."""
    V, F = bar_surface()
    Vk, Fk = pipeline.skin_solid(V, F, 1.0)
    skin = trimesh.Trimesh(Vk, Fk, process=False)
    assert skin.is_watertight and skin.is_winding_consistent
    assert skin.volume == pytest.approx(120 * 20 * 20 - 118 * 18 * 18, rel=0.01)
    assert np.allclose(skin.bounds, [[0, 0, 0], [120, 20, 20]])


def test_verification_is_reported(bending, tmp_path):
    """write_truss_outputs puts a solid check's metrics beside the frame's (here the solid's own
    analysis stands in for the check of truss.stl, which takes minutes)."""
    from stressform.verification import Verification

    problem, result, _, _, _ = bending
    check = Verification(result.analysis, {"tets": len(result.model.elements)})
    written = write_truss_outputs(tmp_path / "verified", problem, result, verification=check)
    ver = written["verification"]
    assert ver["metrics"]["compliance"] == pytest.approx(result.analysis.metrics["compliance"], rel=1e-12)
    assert ver["solid_over_frame_compliance"] == pytest.approx(
        result.analysis.metrics["compliance"] / result.truss.sized.compliance, rel=1e-12)
    assert "truss (verified)" in (tmp_path / "verified" / "report.html").read_text()


def test_verify_truss_cantilever_matches_beam_theory(tmp_path):
    """verify.verify_truss on one member (L = 100 mm, r = 2.5 mm, ABS): held at one joint, 10 N
    across at the other. Reference: Euler-Bernoulli tip compliance F^2 L^3 / (3 E I) plus
    Timoshenko shear F^2 L / (kappa G A), kappa = 6(1+nu)/(7+6nu) for a round section. Measured
    1.051 at the default spacing (r/1.0 since issue 26, two cells across), 0.996 at r/1.5 (3,252 P2
    tets) and 1.001 at r/3; 1.18 without verify_truss's volume match (the inscribed mesh holds
    0.918 of the volume). The root is held over its whole
    sphere (up to 1.15 R), a little stiffer than a clamp at the node."""
    from stressform.verification import verify_truss

    problem = bar_problem(tmp_path)
    E, nu = problem.material.youngs_modulus, problem.material.poisson_ratio
    L, r, F = 100.0, 2.5, 10.0
    nodes = np.array([[0.0, 0.0, 0.0], [L, 0.0, 0.0]])
    fixed = np.zeros((2, 6), dtype=bool)
    fixed[0] = True
    loads = np.zeros((2, 6))
    loads[1, 2] = -F
    ver = verify_truss(problem, nodes, np.array([[0, 1]]), np.array([r]), fixed, loads)
    Ls, rs = L * 1e-3, r * 1e-3
    inertia, area = np.pi * rs**4 / 4, np.pi * rs**2
    kappa = 6 * (1 + nu) / (7 + 6 * nu)
    reference = F**2 * Ls**3 / (3 * E * inertia) + F**2 * Ls / (kappa * E / (2 * (1 + nu)) * area)
    ratio = ver.metrics["compliance"] / reference
    assert ratio == pytest.approx(1.0, abs=0.06)
    finer = verify_truss(problem, nodes, np.array([[0, 1]]), np.array([r]), fixed, loads, spacing=r / 1.5)
    assert finer.metrics["compliance"] / reference == pytest.approx(1.0, abs=0.03)
    assert ver.mesh["volume"] == pytest.approx(ver.mesh["printed_volume"], rel=0.01)
    # the nodal force is applied in full and reacted at the held joint
    np.testing.assert_allclose(ver.analysis.f.reshape(-1, 3).sum(axis=0), [0.0, 0.0, -F], atol=1e-9)
    assert ver.mesh["mesher"] == "capsule-sdf-graded" and ver.mesh["supported_joints"] == 1


def test_truss_and_lattice_are_checked_in_p2(tmp_path):
    """verify.verify_truss_result on a small truss (resolution 3, 30 % of the volume: thick
    members; one grid cell per radius to keep the test short): both layouts are checked at one
    spacing, the solid compliance is near the frame model's (the frame is Euler-Bernoulli on the
    same members; these stubby members and their joint spheres make the solid stiffer: measured
    0.90 at 1.5 cells per radius) and the solid agrees with the frame on which layout is stiffer
    (frame ratio 2.15, solid 2.03 at 1.5 cells per radius)."""
    from stressform.verification import verify_truss_result

    problem = bar_problem(tmp_path, resolution=3, volume_fraction=0.3, sizing="uniform")   # the example sizes for stress
    result = optimize(problem)
    ver, base = verify_truss_result(problem, result, cells_per_radius=1.0)
    assert ver is not None and base is not None
    assert ver.mesh["spacing"] == pytest.approx(base.mesh["spacing"], rel=1e-12)
    solid_over_frame = ver.metrics["compliance"] / result.truss.uniform.compliance
    assert 0.7 < solid_over_frame < 1.1, solid_over_frame
    written = write_truss_outputs(tmp_path / "out", problem, result, ver, base)
    assert written["baseline"]["verified"]["compliance_ratio"] > 1.0
    assert written["verification"]["solid_over_frame_compliance"] == pytest.approx(solid_over_frame, rel=1e-12)
    assert result.timings["verify"] > 0 and result.timings["verify_baseline"] > 0


def test_a_support_on_one_foot_of_two_holds_the_truss(tmp_path):
    """Issue 26 item 5: a Π-shaped solid (60 x 20 x 40 mm, two 20 mm feet) held only by a 5 x 5 mm
    patch under its left foot (9 mesh vertices, 8 faces) -- smaller than the 10 mm member spacing --
    and pushed sideways on its top. The patch reaches the truss (its nearest node, clamped: a held face fixes the node's
    rotations too), the frame solves, and every held node lies on that foot."""
    points, tets = box_tet_mesh((60.0, 20.0, 40.0), (24, 8, 16))
    c = points[tets].mean(axis=1)
    keep = ~((c[:, 0] > 20.0) & (c[:, 0] < 40.0) & (c[:, 2] < 20.0))
    tets = tets[keep]
    used, tets = np.unique(tets, return_inverse=True)
    points, tets = points[used], tets.reshape(-1, 4)
    mesh = tmp_path / "pi.vtu"
    meshio.write(mesh, meshio.Mesh(points, [("tetra", tets)]))
    data = {
        "geometry": {"mesh": str(mesh), "kind": "solid", "units": "mm"},
        "material": {"preset": "PLA"},
        "supports": [{"name": "left-foot-patch", "fix": "pin",
                      "select": {"box": {"min": [7.0, 7.0, -0.01], "max": [13.0, 13.0, 0.01]}}}],   # x, y = 7.5, 10, 12.5
        "loads": [{"name": "push", "select": {"extreme": {"axis": "z", "side": "max", "tol": 0.01}},
                   "force": [5.0, 0.0, -5.0]}],
        "optimize": {"method": "truss", "resolution": 6, "sizing": "uniform", "baseline": False,
                     "phase_search": 1},
    }
    problem = parse_problem(data, tmp_path / "pi.toml")
    result = optimize(problem)
    held = np.flatnonzero(result.truss.fixed.any(axis=1))
    assert len(held) >= 1
    assert np.all(result.truss.fixed[held, 3:])                 # clamped
    nodes = result.truss.graph.nodes[held]
    assert np.all(nodes[:, 0] <= 20.0 + 1e-9) and np.all(nodes[:, 2] <= 1e-6)
    assert np.isfinite(result.method["frame_compliance"]) and result.method["frame_compliance"] > 0


def test_graded_truss_check_matches_the_uniform_grid(tmp_path, monkeypatch):
    """Issue 26 item 2: the truss check meshes each member at its own radius (geometry.capsule_graded)
    and solves large P2 meshes by P2-over-P1 multigrid CG. On a braced 2-cell cantilever frame
    (10 mm cells, struts 0.8 mm, chords and joints 2.4 mm, held at x = 0, 20 N down at the tip) the
    graded check at the same spacing across the thinnest strut has 0.60 of the uniform grid's tets
    (19,050 against 31,717) and a compliance 4.5 % higher: the uniform grid meshes the chords at 3
    cells per radius, the graded one at 1. Measured under refinement (graded, cells per radius 1 /
    1.5 / 2 / 3): 0.918 / 0.854 / 0.855 / 0.830 mJ; uniform at r_min / 1 and / 2: 0.878 / 0.836 mJ.
    Both are solved by the multigrid (above the direct limit, lowered to the graded mesh's size; its
    agreement with the direct solve: tests/test_multigrid.py)."""
    import stressform.linalg.solvers as solvers
    from stressform.verification import verify_truss

    problem = bar_problem(tmp_path)
    cells = 2
    x = np.arange(cells + 1) * 10.0
    nodes = np.array([[xi, y, z] for xi in x for y in (0.0, 10.0) for z in (0.0, 10.0)])
    idx = np.arange(len(nodes)).reshape(cells + 1, 4)
    chords = [(idx[i, k], idx[i + 1, k]) for i in range(cells) for k in range(4)]
    struts = ([(idx[i, a], idx[i, b]) for i in range(cells + 1) for a, b in ((0, 1), (2, 3), (0, 2), (1, 3))]
              + [(idx[i, a], idx[i + 1, b]) for i in range(cells) for a, b in ((0, 3), (1, 2), (0, 1), (2, 3))])
    edges = np.array(chords + struts)
    radii = np.r_[np.full(len(chords), 2.4), np.full(len(struts), 0.8)]
    fixed = np.zeros((len(nodes), 6), dtype=bool)
    fixed[idx[0]] = True
    loads = np.zeros((len(nodes), 6))
    loads[idx[-1], 2] = -5.0
    uniform = verify_truss(problem, nodes, edges, radii, fixed, loads, graded=False)
    monkeypatch.setitem(solvers.DIRECT_MAX_DOFS, "volume", 1000)
    graded = verify_truss(problem, nodes, edges, radii, fixed, loads)
    assert graded.mesh["mesher"] == "capsule-sdf-graded" and uniform.mesh["mesher"] == "capsule-sdf"
    assert graded.mesh["spacing"] == pytest.approx(uniform.mesh["spacing"], rel=1e-12)
    assert graded.mesh["tetrahedra"] < 0.65 * uniform.mesh["tetrahedra"]
    assert graded.metrics["compliance"] == pytest.approx(uniform.metrics["compliance"], rel=0.06)
    assert graded.analysis.solver["name"] == "p2mg-cg"


def test_truss_check_takes_the_graded_mesh_above_the_uniform_limit(tmp_path, monkeypatch):
    """verify.verify_truss_result keeps the uniform grid while its estimate is within
    MAX_CHECK_TETRAHEDRA (the checks as before issue 26 item 2) and meshes graded above it, within
    MAX_TRUSS_CHECK_TETRAHEDRA; above that the mesher stops and a note says the check was skipped."""
    import stressform.verification as verification

    problem = bar_problem(tmp_path, resolution=3, volume_fraction=0.3, sizing="uniform")
    result = optimize(problem)
    notes: list[str] = []
    small, _ = verification.verify_truss_result(problem, result, notes=notes, timings={}, baseline=False)
    assert small.mesh["mesher"] == "capsule-sdf" and not notes
    monkeypatch.setattr(verification, "MAX_CHECK_TETRAHEDRA", 100)
    graded, _ = verification.verify_truss_result(problem, result, notes=notes, timings={}, baseline=False)
    assert graded.mesh["mesher"] == "capsule-sdf-graded" and not notes
    assert graded.mesh["spacing"] == pytest.approx(small.mesh["spacing"], rel=1e-12)
    monkeypatch.setattr(verification, "MAX_TRUSS_CHECK_TETRAHEDRA", graded.mesh["tetrahedra"] // 2)
    skipped, _ = verification.verify_truss_result(problem, result, notes=notes, timings={}, baseline=False)
    assert skipped is None and len(notes) == 1 and "P2 check of the truss skipped" in notes[0]
