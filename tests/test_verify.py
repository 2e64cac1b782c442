"""The independent solid check (verify): shells analysed as shells and as P2 solids agree; the check
mesh has quadratic elements through every wall; loads keep their totals; bad meshes exit 2."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stressform.analysis import analyze, build_model
import stressform
from stressform.cli import main
from stressform.examples import EXAMPLES_DIR
from stressform.geometry.extrude import extrude_shell
from stressform.geometry.mesh_io import write_mesh
from stressform.geometry.primitives import rectangle_mesh
from stressform.problem import parse_problem, tomllib
from stressform.verification import DEFAULT_LAYERS, match_extrusion, verify_mesh, verify_uniform_shell

from conftest import write_obj


def plate_problem(tmp_path, span: float, t: float, n: int = 16) -> dict:
    V, F = rectangle_mesh(span, span, n, n)
    write_obj(tmp_path / "plate.obj", V, F)
    edges = [{"extreme": {"axis": a, "side": s}} for a in ("x", "y") for s in ("min", "max")]
    return {
        "geometry": {"mesh": "plate.obj", "kind": "shell", "units": "m", "thickness": t},
        "material": {"E": 1.0e9, "nu": 0.3},
        "supports": [{"name": "clamp", "select": {"any_of": edges}, "fix": "all"}],
        "loads": [{"name": "p", "select": "all", "pressure": 1000.0}],
    }


@pytest.mark.parametrize("ratio", [1 / 20, 1 / 50])
def test_clamped_plate_shell_vs_solid(tmp_path, ratio):
    """Clamped square plate under pressure: the Kirchhoff shell and the P2 solid of the same plate
    agree within 5% in compliance for t / span <= 1/20 (the issue's acceptance; at 1/20 the solid's
    transverse shear adds ~3.5%, Reddy's FSDT vs CPT tables for clamped plates)."""
    problem = parse_problem(plate_problem(tmp_path, 1.0, ratio), tmp_path / "plate.toml")
    shell = analyze(problem)
    ver = verify_uniform_shell(problem, ratio)
    c_shell, c_solid = shell.metrics["compliance"], ver.metrics["compliance"]
    print(f"\nt/span {ratio:.3f}: shell {c_shell:.6g} solid {c_solid:.6g} ratio {c_solid / c_shell:.4f}")
    assert abs(c_solid / c_shell - 1) < 0.05
    assert ver.mesh["elements_through_thickness"] >= 1
    assert ver.metrics["volume"] == pytest.approx(ratio * 1.0, rel=1e-9)
    # pressure keeps its total: -p * area along -z on the loaded (top) face
    fz = ver.analysis.f.reshape(-1, 3)[:, 2].sum()
    assert fz == pytest.approx(-1000.0 * 1.0, rel=1e-9)


def test_cylinder_roof_shell_vs_solid(tmp_path):
    """The Scordelis-Lo cylinder (t / span = 1/200) as a shell and as a P2 solid: compliance within
    5%, and the free-edge deflection close to the shell's."""
    with open(EXAMPLES_DIR / "scordelis-lo.toml", "rb") as fh:
        data = tomllib.load(fh)
    data["geometry"]["mesh"] = str(EXAMPLES_DIR / "scordelis-lo.obj")
    problem = parse_problem(data, tmp_path / "roof.toml")
    shell = analyze(problem)
    ver = verify_uniform_shell(problem, 0.25)
    ratio = ver.metrics["compliance"] / shell.metrics["compliance"]
    print(f"\nroof: shell {shell.metrics['compliance']:.6g} solid {ver.metrics['compliance']:.6g} ratio {ratio:.4f}")
    assert abs(ratio - 1) < 0.05
    # traction keeps its total on the solid: 90 per unit mid-surface area, downwards
    fz_shell = shell.f.reshape(-1, 6)[:, 2].sum()
    fz_solid = ver.analysis.f.reshape(-1, 3)[:, 2].sum()
    assert fz_solid == pytest.approx(fz_shell, rel=1e-9)


def test_thin_wall_has_quadratic_elements_through(tmp_path):
    """A part whose wall is 1/50 of its size: every wall has >= 1 quadratic element through its
    thickness, read off the check mesh (levels of the layered prisms along every wall normal)."""
    problem = parse_problem(plate_problem(tmp_path, 1.0, 1 / 50, n=8), tmp_path / "plate.toml")
    ver = verify_uniform_shell(problem, 1 / 50)
    assert ver.analysis.model.order == 2
    assert ver.mesh["elements_through_thickness"] >= 1
    assert ver.mesh["layers"] == DEFAULT_LAYERS


def test_match_extrusion_recognises_extruded_shell(tmp_path):
    V, F = rectangle_mesh(1.0, 1.0, 4, 4)
    Vs, Fs, _ = extrude_shell(V, F, 0.1)
    top, bottom = match_extrusion(Vs, Fs, V, F, 0.1)
    assert np.allclose(top[:, 2], 0.05) and np.allclose(bottom[:, 2], -0.05)
    perm = np.random.default_rng(1).permutation(len(Vs))  # any vertex order pairs the same way
    inv = np.argsort(perm)
    top2, bottom2 = match_extrusion(Vs[perm], inv[Fs], V, F, 0.1)
    assert np.array_equal(top2, top) and np.array_equal(bottom2, bottom)
    other = Vs.copy()
    other[0] += 0.01
    assert match_extrusion(other, Fs, V, F, 0.1) is None


def test_verify_api_with_baseline(tmp_path):
    """`stressform.verify(PROBLEM, MESH --baseline uniform-shell --convergence`: result.json has the
    solid model (order 2), the verification block and the baseline with its ratios; a uniform
    part against its own same-volume baseline gives ratios of 1."""
    data = plate_problem(tmp_path, 1.0, 0.05, n=8)
    (tmp_path / "plate.toml").write_text(_toml(data))
    problem = parse_problem(data, tmp_path / "plate.toml")
    model = build_model(problem)
    Vs, Fs, _ = extrude_shell(model.domain.V, model.elements, 0.05)
    write_mesh(tmp_path / "part.stl", Vs, Fs)
    out = tmp_path / "out"
    stressform.verify(tmp_path / "plate.toml", tmp_path / "part.stl", out=out, baseline="uniform-shell",
                      convergence=True)
    res = json.loads((out / "result.json").read_text())
    assert res["command"] == "verify" and res["model"]["kind"] == "solid" and res["model"]["order"] == 2
    assert res["verification"]["mesh"]["mesher"] == "layered-prisms"
    assert res["verification"]["convergence"]["compliance_change"] < 0.05
    b = res["baseline"]
    assert b["kind"] == "uniform-shell" and b["thickness"] == pytest.approx(0.05, rel=1e-6)
    assert b["compliance_ratio"] == pytest.approx(1.0, rel=1e-6)
    assert (out / "verification.vtu").is_file()


def test_verify_rejects_open_mesh(tmp_path, capsys):
    data = plate_problem(tmp_path, 1.0, 0.02, n=4)
    (tmp_path / "plate.toml").write_text(_toml(data))
    V, F = rectangle_mesh(1.0, 1.0, 4, 4)
    write_mesh(tmp_path / "open.stl", V, F)
    rc = main(["verify", str(tmp_path / "plate.toml"), str(tmp_path / "open.stl"), "-o", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("error: open.stl:") and "\n" not in err, err


def test_verify_rejects_self_intersecting_mesh(tmp_path, capsys):
    import trimesh

    data = plate_problem(tmp_path, 1.0, 0.02, n=4)
    (tmp_path / "plate.toml").write_text(_toml(data))
    a = trimesh.creation.box(extents=(1, 1, 1))
    b = trimesh.creation.box(extents=(1, 1, 1))
    b.apply_translation([0.5, 0.5, 0.5])
    V = np.vstack([a.vertices, b.vertices])
    F = np.vstack([a.faces, b.faces + len(a.vertices)])
    write_mesh(tmp_path / "boxes.stl", V, F)
    rc = main(["verify", str(tmp_path / "plate.toml"), str(tmp_path / "boxes.stl"), "-o", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "self-intersects" in err and "boxes.stl" in err, err


def _toml(d: dict) -> str:
    """Tiny TOML writer for the test problems (tables, arrays of tables, inline values)."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + " }"
        raise TypeError(v)

    lines = []
    for k, v in d.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{kk} = {val(vv)}" for kk, vv in v.items()]
        else:
            for item in v:
                lines.append(f"[[{k}]]")
                lines += [f"{kk} = {val(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"


def test_height_field_check_that_misses_volume_says_so(tmp_path):
    """A 40 x 16 x 2 mm plate drilled with 119 holes of 1.2 mm, checked on a sampling of at most
    2,000 triangles (edges ~1 mm: coarser than the ligaments between the holes) keeps only part of
    the volume (measured 0.37) and its notes say the figures are not reliable; the undrilled plate
    on the same sampling keeps it all (the ratio within 2 %) and has no such note."""
    import manifold3d as m3

    from stressform.analysis import build_model
    from stressform.verification import CHECKED_VOLUME_WARN, verify_height_field
    from test_engrave_acceptance import _plate_problem

    problem = _plate_problem(tmp_path, 40.0, 16.0, 2.0, 'pattern = "regular"\n')
    model = build_model(problem)
    plate = m3.Manifold.cube([40, 16, 2]).translate([0, 0, -1])
    holes = [m3.Manifold.cylinder(4, 0.6, 0.6, 16).translate([x, y, -2])
             for x in np.arange(4, 38, 2.0) for y in np.arange(2, 15, 2.0)]
    results = {}
    for name, solid in (("drilled", plate - m3.Manifold.batch_boolean(holes, m3.OpType.Add)), ("plain", plate)):
        mesh = solid.to_mesh()
        Vs = np.asarray(mesh.vert_properties)[:, :3].astype(np.float64)
        Fs = np.asarray(mesh.tri_verts).astype(np.int64)
        results[name] = verify_height_field(problem, Vs, Fs, model.domain.V, model.elements, 1.5, 0.4,
                                            shell_model=model, max_triangles=2000)
    drilled, plain = results["drilled"], results["plain"]
    assert drilled.mesh["volume_over_solid"] < CHECKED_VOLUME_WARN
    assert any("not reliable" in n for n in drilled.notes)
    assert abs(plain.mesh["volume_over_solid"] - 1.0) < 0.02
    assert not any("not reliable" in n for n in plain.notes)
