"""End-to-end static analyses through problem files: shell benchmark, solid cantilever, equilibrium,
units, and the result.json contract (DESIGN.md)."""

from __future__ import annotations

import json
from pathlib import Path

import meshio
import numpy as np
import pytest

from stressform.analysis import analyze
from stressform.cli import main
from stressform.examples import EXAMPLES_DIR
from stressform.geometry.primitives import box_tet_mesh, cylinder_patch_mesh, rectangle_mesh
from stressform.problem import load_problem, parse_problem, tomllib

from conftest import write_obj

SCORDELIS_REFERENCE = 0.3024  # MacNeal & Harder (1985), free-edge midpoint vertical deflection


def _example_dict(name: str) -> dict:
    with open(EXAMPLES_DIR / f"{name}.toml", "rb") as fh:
        return tomllib.load(fh)


def _equilibrium_error(a) -> float:
    """|sum of reactions + applied loads| / |applied loads| (translational components)."""
    loads = a.f.reshape(-1, a.model.dofs_per_node)[:, :3].sum(axis=0)
    reac = np.sum(list(a.reactions.values()), axis=0)
    scale = max(np.abs(a.f).sum(), 1e-300)
    return float(np.linalg.norm(loads + reac) / scale)


def scordelis(tmp_path: Path, n: int) -> float:
    V, F = cylinder_patch_mesh(25.0, 25.0, 40.0, n, n)
    write_obj(tmp_path / f"roof{n}.obj", V, F)
    data = _example_dict("scordelis-lo")
    data["geometry"]["mesh"] = f"roof{n}.obj"
    a = analyze(parse_problem(data, tmp_path / f"roof{n}.toml"))
    assert _equilibrium_error(a) < 1e-8
    return -a.probes["free-edge-mid"]["displacement"][2]


def test_scordelis_lo_example_within_3_percent():
    """Shipped example (32 x 32 per quarter) within 3% of 0.3024 (MacNeal & Harder 1985)."""
    a = analyze(load_problem(EXAMPLES_DIR / "scordelis-lo.toml"))
    w = -a.probes["free-edge-mid"]["displacement"][2]
    assert abs(w / SCORDELIS_REFERENCE - 1) < 0.03, w
    assert _equilibrium_error(a) < 1e-8
    # total load = 90 * (quarter area R * theta * L/2)
    area = 25.0 * np.deg2rad(40) * 25.0
    assert a.f.reshape(-1, 6)[:, 2].sum() == pytest.approx(-90 * area, rel=2e-3)  # facet area < true area


def test_scordelis_lo_converges(tmp_path):
    """Mesh refinement 4, 8, 16, 32 per quarter through problem files. The ANDES+DKT facet shell
    converges from above to the Kirchhoff facet limit (~0.3005, 0.6% below 0.3024 per
    reference-values.md), so the test asserts convergence itself: each refinement step shrinks the
    change by at least 3x (about second order), and n = 32 is within 1% of 0.3024."""
    ws = [scordelis(tmp_path, n) for n in (4, 8, 16, 32)]
    errs = [abs(w / SCORDELIS_REFERENCE - 1) for w in ws]
    print("\n n   w        w/0.3024\n" + "\n".join(f"{n:2d}  {w:.5f}  {w / SCORDELIS_REFERENCE:.4f}"
                                                 for n, w in zip((4, 8, 16, 32), ws)))
    steps = np.abs(np.diff(ws))
    assert np.all(steps[1:] < steps[:-1] / 3), steps
    assert errs[-1] < 0.01, errs


CANTILEVER = """
[geometry]
mesh = "bar.vtu"
kind = "solid"
units = "m"

[material]
E = 2.0e11
nu = 0.3
density = 7850.0

[[supports]]
name = "wall"
select = { extreme = { axis = "x", side = "min" } }
fix = "pin"

[[loads]]
name = "tip"
select = { extreme = { axis = "x", side = "max" } }
force = [0, 0, -1000.0]

[[probes]]
name = "tip"
point = [10, 0.5, 0.5]

[analysis]
order = 2
"""


def test_solid_cantilever_p2_timoshenko(tmp_path):
    """P2 tetrahedra, L/h = 10, tip shear: within 2% of Timoshenko beam theory
    delta = P L^3 / (3 E I) + P L / (kappa G A), kappa = 10 (1 + nu) / (12 + 11 nu) (Cowper 1966)."""
    L, h, P, E, nu = 10.0, 1.0, 1000.0, 2.0e11, 0.3
    pts, tets = box_tet_mesh((L, h, h), (30, 3, 3))
    meshio.write(tmp_path / "bar.vtu", meshio.Mesh(pts, [("tetra", tets)]))
    (tmp_path / "bar.toml").write_text(CANTILEVER)
    a = analyze(load_problem(tmp_path / "bar.toml"))
    I, A, G = h**4 / 12, h * h, E / (2 * (1 + nu))
    kappa = 10 * (1 + nu) / (12 + 11 * nu)
    theory = P * L**3 / (3 * E * I) + P * L / (kappa * G * A)
    pts2 = a.model.points
    end = np.isclose(pts2[:, 0], L)
    tip = -a.u.reshape(-1, 3)[end, 2].mean()
    assert abs(tip / theory - 1) < 0.02, (tip, theory)
    assert _equilibrium_error(a) < 1e-8
    assert a.model.order == 2


def test_gravity_and_units(tmp_path):
    """Gravity on a shell totals rho t A g; the same plate in mm and in m gives the same SI results."""
    results = {}
    for units, s in (("m", 1.0), ("mm", 1000.0)):
        V, F = rectangle_mesh(1.0 * s, 0.2 * s, 20, 4)
        write_obj(tmp_path / f"plate_{units}.obj", V, F)
        data = {
            "geometry": {"mesh": f"plate_{units}.obj", "kind": "shell", "units": units, "thickness": 0.01 * s},
            "material": {"preset": "aluminium 6061"},
            "supports": [{"name": "clamp", "select": {"extreme": {"axis": "x", "side": "min"}}, "fix": "all"}],
            "loads": [{"name": "g", "select": "all", "gravity": [0, 0, -9.81]}],
            "probes": [{"name": "tip", "point": [1.0 * s, 0.1 * s, 0]}],
        }
        a = analyze(parse_problem(data, tmp_path / f"p_{units}.toml"))
        assert _equilibrium_error(a) < 1e-8
        fz = a.f.reshape(-1, 6)[:, 2].sum()
        assert fz == pytest.approx(-2700.0 * 0.01 * 0.2 * 9.81, rel=1e-12)
        results[units] = a
    m, mm = results["m"], results["mm"]
    for key in ("compliance", "max_displacement", "max_von_mises", "volume", "mass"):
        assert mm.metrics[key] == pytest.approx(m.metrics[key], rel=1e-8), key
    # cantilever strip under its own weight: w = q L^4 / (8 EI), q per unit length. A strip lies
    # between the beam (EI = E b t^3 / 12) and the cylindrical-bending plate (EI / (1 - nu^2)).
    q = 2700.0 * 0.01 * 0.2 * 9.81
    EI_beam = 68.9e9 * 0.2 * 0.01**3 / 12
    w_beam, w_plate = q / (8 * EI_beam), q * (1 - 0.33**2) / (8 * EI_beam)
    w = -m.probes["tip"]["displacement"][2]
    assert 0.99 * w_plate < w < 1.01 * w_beam, (w, w_plate, w_beam)


def test_result_json_contract(tmp_path, capsys):
    """result.json has exactly the keys of DESIGN.md's contract (version 1), SI values."""
    out = tmp_path / "out"
    rc = main(["run", str(EXAMPLES_DIR / "scordelis-lo.toml"), "-o", str(out), "--quiet", "--json"])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    result = json.loads((out / "result.json").read_text())
    assert printed == result
    for key in ("stressform_version", "command", "problem", "model", "metrics", "probes", "reactions",
                "loads_total", "solver", "timings", "outputs"):
        assert key in result, key
    assert result["command"] == "run" and result["problem"] == "scordelis-lo.toml"
    assert set(result["model"]) == {"kind", "vertices", "elements", "dofs", "order"}
    assert set(result["metrics"]) == {"compliance", "max_displacement", "max_von_mises", "volume",
                                      "mass", "safety_factor", "max_von_mises_regular", "safety_factor_regular",
                                      "regular_zone_radius"}
    # the benchmark's material has no yield strength: the example states a validation limit
    # ([verdict] max_stress, issue 22 item 5), which its stress meets
    stress = result["verdict"]["checks"][0]
    assert result["verdict"]["status"] == "pass" and stress["name"] == "stress" and stress["pass"] is True
    assert stress["limit_from"] == "verdict.max_stress"
    assert set(result["probes"]["free-edge-mid"]) == {"point", "node", "displacement"}
    assert set(result["reactions"]) == {"crown-symmetry", "midspan-symmetry", "diaphragm"}
    assert "cases" not in result  # one load case: no per-case results (tests/test_load_cases.py)
    assert result["solver"]["relative_residual"] < 1e-8
    assert {"mesh", "assemble", "solve", "total"} <= set(result["timings"])
    assert result["outputs"] == {"vtu": "analysis.vtu", "ply": "part.ply", "report": "report.html"}
    for name in result["outputs"].values():
        assert (out / name).is_file(), name
    vtu = meshio.read(out / "analysis.vtu")
    for name in ("displacement", "von_mises", "thickness"):
        assert name in vtu.point_data, name
    assert "principal_stress_top" in vtu.cell_data and "principal_direction_1_top" in vtu.cell_data
    assert not list(out.glob(".*")), "temporary files left behind"


def test_closed_surface_solid_is_tetrahedralized(tmp_path):
    """A solid given as a closed surface (a 10 x 1 x 1 box, OBJ) is tetrahedralized (fTetWild,
    edge from the measured wall) and analysed with P2 tets: tip deflection within 3% of Timoshenko
    beam theory (as test_solid_cantilever_p2_timoshenko, coarser and unstructured)."""
    import trimesh

    box = trimesh.creation.box(extents=(10.0, 1.0, 1.0))
    box.apply_translation([5.0, 0.5, 0.5])
    write_obj(tmp_path / "bar.obj", box.vertices, box.faces)
    # fTetWild keeps the surface within an envelope, not exactly on the end planes: select the end
    # faces with a tolerance (mesh units) instead of the default round-off one
    text = CANTILEVER.replace("bar.vtu", "bar.obj").replace('side = "min" }', 'side = "min", tol = 0.02 }')
    text = text.replace('side = "max" }', 'side = "max", tol = 0.02 }')
    (tmp_path / "bar.toml").write_text(text)
    a = analyze(load_problem(tmp_path / "bar.toml"))
    L, h, P, E, nu = 10.0, 1.0, 1000.0, 2.0e11, 0.3
    I, A, G = h**4 / 12, h * h, E / (2 * (1 + nu))
    theory = P * L**3 / (3 * E * I) + P * L / (10 * (1 + nu) / (12 + 11 * nu) * G * A)
    end = a.model.points[:, 0] > L - 0.02
    tip = -a.u.reshape(-1, 3)[end, 2].mean()
    assert abs(tip / theory - 1) < 0.03, (tip, theory)
    assert _equilibrium_error(a) < 1e-8


def test_known_displacements_replace_the_solve_only_when_they_solve_it(tmp_path):
    """analyze_model(known_displacements=U): a U that solves this model's K u = f (here the model's
    own solution) gives the same analysis without a solve; a perturbed one (residual 1e-3) is
    rejected and the model is solved anew (same figures again)."""
    from stressform.analysis import analyze_model, build_model

    V, F = cylinder_patch_mesh(25.0, 25.0, 40.0, 8, 8)
    write_obj(tmp_path / "roof8.obj", V, F)
    data = _example_dict("scordelis-lo")
    data["geometry"]["mesh"] = "roof8.obj"
    problem = parse_problem(data, tmp_path / "roof8.toml")
    model = build_model(problem)
    ref = analyze_model(problem, model)
    given = analyze_model(problem, model, known_displacements=ref.u[:, None])
    assert given.solver["name"].startswith("given")
    assert given.metrics["max_von_mises"] == pytest.approx(ref.metrics["max_von_mises"], rel=1e-12)
    assert given.probes["free-edge-mid"]["displacement"][2] == ref.probes["free-edge-mid"]["displacement"][2]
    wrong = ref.u * (1 + 1e-3 * np.cos(np.arange(ref.u.size)))
    again = analyze_model(problem, model, known_displacements=wrong[:, None])
    assert not again.solver["name"].startswith("given")
    assert again.metrics["max_von_mises"] == pytest.approx(ref.metrics["max_von_mises"], rel=1e-9)
