"""Units end to end (issue 22, item 1): a problem drawn in mm gets every mesh and field file in mm
(VTU stresses in MPa, the units recorded as field data), its console lines and report in mm and MPa,
and a result.json that stays SI and records ``"units": "mm"``."""

from __future__ import annotations

import json
import re
import zipfile
from pathlib import Path

import meshio
import numpy as np
import pytest

from conftest import thickness_plate_problem
from stressform.cli import main
from stressform.errors import InputError
from stressform.geometry.mesh_io import read_mesh, write_mesh
from stressform.report.vtu import read_unit

#: The plate of ``thickness_plate_problem``: 100 x 20 mm in the z = 0 plane.
PLATE_BOX = np.array([[0.0, 0.0, 0.0], [100.0, 20.0, 0.0]])
#: Coordinates agree to this (mm): the STL stores float32 (100 mm to ~4e-6 mm); 3MF, PLY and VTU
#: store float64.
TOL_MM = 1e-4
#: SI lengths or pascals printed anywhere: "12 m", "3 m^3", "5 Pa" (but not "mm", "MPa").
SI_TEXT = re.compile(r"\d m\b|\bm\^3|\bm³|(?<![kMG])Pa\b")


def _box(V) -> np.ndarray:
    V = np.asarray(V, dtype=np.float64)
    return np.array([V.min(axis=0), V.max(axis=0)])


def _mesh_boxes(out: Path) -> dict[str, np.ndarray]:
    """The bounding box (mm) of every mesh and field file in ``out``, each read back by the
    project's reader (STL, 3MF, PLY) or meshio (VTU, whose field data must say mm and MPa)."""
    boxes = {}
    for path in sorted(out.iterdir()):
        if path.suffix in (".stl", ".3mf", ".ply"):
            mesh = read_mesh(path)
            if path.suffix == ".3mf":
                assert mesh.unit == "millimeter", path.name
            boxes[path.name] = _box(mesh.vertices)
        elif path.suffix == ".vtu":
            m = meshio.read(path)
            assert read_unit(m.field_data) == "mm" and read_unit(m.field_data, "stress_unit") == "MPa", path.name
            assert float(m.field_data["metres_per_length_unit"][0]) == 1e-3
            boxes[path.name] = _box(m.points)
    return boxes


def _run(argv, capsys) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 0, err
    return err


def test_thickness_run_writes_every_file_in_mm(tmp_path, capsys):
    """`stressform run` of the 100 x 20 mm thickness plate: thickened.stl, thickened.3mf,
    part.ply, thickness.vtu and verification.vtu all span the plate's box in mm; the thickened solid
    is larger only across the wall, by at most half the largest wall thickness on each side (z)."""
    problem = thickness_plate_problem(tmp_path, 20e6)
    out = tmp_path / "out"
    err = _run(["run", str(problem), "-o", str(out)], capsys)
    result = json.loads((out / "result.json").read_text())
    assert result["units"] == "mm"
    assert result["outputs"]["mesh"] == "thickened.stl" and result["outputs"]["mesh_3mf"] == "thickened.3mf"
    boxes = _mesh_boxes(out)
    assert set(boxes) == {"thickened.stl", "thickened.3mf", "part.ply", "thickness.vtu", "verification.vtu"}
    assert {Path(v).name for v in result["outputs"].values()} >= set(boxes)
    half_wall = 0.5 * result["method"]["max_thickness"][1] / 1e-3                  # mm (result.json: m)
    for name, box in boxes.items():
        assert np.allclose(box[:, :2], PLATE_BOX[:, :2], rtol=0, atol=TOL_MM), (name, box)
        solid = name != "thickness.vtu"          # the shell model is the mid-surface itself
        assert (box[1, 2] > 0.5) == solid and -box[0, 2] <= half_wall + TOL_MM and box[1, 2] <= half_wall + TOL_MM
    # field values: displacements in mm, stresses in MPa, against result.json's SI figures
    shell = meshio.read(out / "thickness.vtu")
    u = np.linalg.norm(shell.point_data["displacement"], axis=1).max()
    assert u == pytest.approx(result["final"]["max_displacement"] / 1e-3, rel=1e-9)
    t = shell.point_data["thickness"]
    assert t.max() <= result["method"]["max_thickness"][1] / 1e-3 * (1 + 1e-9) and t.min() > 0.1
    solid = meshio.read(out / "verification.vtu")
    vm = solid.point_data["von_mises"].max()
    assert 0.5 < vm / (result["verification"]["metrics"]["max_von_mises"] / 1e6) < 1.5
    # the console: mm, cm³ and MPa, never metres or pascals
    summary = err[err.index("  thickness "):]
    assert "MPa" in summary and "cm³" in summary and " mm" in summary
    assert not SI_TEXT.search(err), SI_TEXT.search(err)
    # the report: lengths in mm, stresses in MPa
    html = (out / "report.html").read_text(encoding="utf-8")
    assert re.search(r'<th>Max displacement</th><td class="unit">mm</td>', html)
    assert re.search(r'<th>Max von Mises stress</th><td class="unit">MPa</td>', html)
    # verify of the 3MF under the same problem: the same mm part, result.json still SI
    verify_out = tmp_path / "verify"
    err = _run(["verify", str(problem), str(out / "thickened.3mf"), "-o", str(verify_out)], capsys)
    ver = json.loads((verify_out / "result.json").read_text())
    assert ver["units"] == "mm" and not SI_TEXT.search(err)
    assert np.allclose(_mesh_boxes(verify_out)["verification.vtu"], boxes["verification.vtu"], atol=TOL_MM)


def test_analyze_mm_shell(tmp_path, capsys):
    """`stressform analyze` of the same plate without [optimize]: analysis.vtu and part.ply are the
    input mesh's box exactly (float64); the summary is in mm and MPa; result.json SI."""
    problem = thickness_plate_problem(tmp_path, 20e6)
    problem.write_text(problem.read_text().split("[optimize]")[0])
    out = tmp_path / "out"
    err = _run(["analyze", str(problem), "-o", str(out)], capsys)
    result = json.loads((out / "result.json").read_text())
    assert result["units"] == "mm"
    boxes = _mesh_boxes(out)
    assert set(boxes) == {"analysis.vtu", "part.ply"}
    input_box = _box(read_mesh(tmp_path / "plate.obj").vertices)
    for name, box in boxes.items():
        assert np.allclose(box, input_box, rtol=0, atol=1e-9), name
    m = meshio.read(out / "analysis.vtu")
    u = np.linalg.norm(m.point_data["displacement"], axis=1).max()
    assert u == pytest.approx(result["metrics"]["max_displacement"] * 1e3, rel=1e-9)
    assert m.cell_data["von_mises"][0].max() == pytest.approx(result["metrics"]["max_von_mises"] / 1e6, rel=1e-9)
    summary = err[err.index("  model "):]
    assert f"max displacement {result['metrics']['max_displacement'] * 1e3:.4g} mm" in summary
    assert f"max von Mises {result['metrics']['max_von_mises'] / 1e6:.4g} MPa" in summary
    assert "mass " in summary and " g" in summary
    assert not SI_TEXT.search(err), SI_TEXT.search(err)


def test_3mf_write_round_trip_and_units(tmp_path):
    """write_mesh .3mf: a zip with [Content_Types].xml, _rels/.rels and 3D/3dmodel.model declaring
    the unit; read back to the last bit, the unit named; a triangle with a repeated corner left out
    (the 3MF core specification forbids them); a problem in other units refuses it (exit 2)."""
    rng = np.random.default_rng(0)
    V = rng.random((5, 3)) * 37.0
    F = np.array([[0, 1, 2], [0, 2, 3], [1, 1, 4], [3, 4, 0]])
    path = write_mesh(tmp_path / "part.3mf", V, F, unit="in")
    with zipfile.ZipFile(path) as z:
        assert set(z.namelist()) == {"[Content_Types].xml", "_rels/.rels", "3D/3dmodel.model"}
        assert b'<model unit="inch"' in z.read("3D/3dmodel.model")
    mesh = read_mesh(path)
    assert mesh.unit == "inch" and np.array_equal(mesh.vertices, V) and np.array_equal(mesh.faces, F[[0, 1, 3]])
    with pytest.raises(ValueError, match="unknown unit"):
        write_mesh(tmp_path / "bad.3mf", V, F, unit="furlong")
    from stressform.geometry.mesh_io import check_unit

    check_unit(mesh, "in")
    check_unit(mesh, "mm", scale=25.4)
    with pytest.raises(InputError, match='declares unit "inch" but geometry.units is "mm"; set geometry.units = "in"'):
        check_unit(mesh, "mm")
