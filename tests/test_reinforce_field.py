"""`stressform field` (reinforce, step 1: paper 001 §6) end to end: the Michell field, its
completion and the quad-dominant layout on shipped problems, their files, and bad input.

Layout thresholds are issue 4's acceptance (mean deviation <= 10 deg, median edge in
[0.8, 1.2] H, >= 80% quads, no T-junction, cell area = surface area to 1e-9); the Michell value
itself is checked against a ground-structure LP in tests/test_michell.py.
"""

from __future__ import annotations

import json

import meshio
import numpy as np
import pytest

from stressform.cli import main
from stressform.examples import EXAMPLES_DIR
from stressform.problem import check_failures, tomllib

from conftest import shared_mesh


def _assert_acceptance(st: dict) -> None:
    assert st["t_junctions"] == 0
    assert st["area_error"] <= 1e-9
    assert st["quad_fraction"] >= 0.80
    assert st["mean_alignment_deg"] <= 10.0
    assert 0.8 <= st["median_edge_over_H"] <= 1.2


def _field(tmp_path, toml: str, *extra: str) -> dict:
    rc = main(["field", toml, "-o", str(tmp_path), "--quiet", *extra])
    assert rc == 0
    return json.loads((tmp_path / "result.json").read_text())


def test_beetle_michell_layout(tmp_path):
    """The shipped beetle (shared mesh, repaired on load: its 22 loose debris pieces and doubled
    layers dropped): the layout follows the completed Michell field within the acceptance
    thresholds, and its [check] table holds."""
    shared_mesh("beetle.obj")
    toml = EXAMPLES_DIR / "beetle.toml"
    result = _field(tmp_path, str(toml))
    me = result["method"]
    _assert_acceptance(me["layout"])
    with open(toml, "rb") as fh:
        checks = tomllib.load(fh)["check"]
    # the cell optimization's checks: bench/bench_reinforce.py, bench/bench_example_checks.py
    layout_checks = {k: v for k, v in checks.items() if k.startswith("method.layout.")}
    assert layout_checks and check_failures(result, layout_checks) == []
    assert me["michell_volume"] > 0 and me["michell_solver"]["status"] in ("Solved", "AlmostSolved")
    # the repaired body is one piece: no piece is left without load
    assert not any("carry no load" in n for n in result["notes"])


def test_shelf_files_and_fields(tmp_path):
    """Shelf: every output exists and opens; the field arrays have one row per triangle; the
    plate under a uniform load between two brackets is mostly one beam family (zone 3, ribs
    along the span), and its layout is the regular grid (all quads, on the field)."""
    result = _field(tmp_path, str(EXAMPLES_DIR / "shelf.toml"))
    assert set(result["outputs"].values()) == {"field.vtu", "layout.obj", "layout.vtu", "report.html"}
    st = result["method"]["layout"]
    _assert_acceptance(st)
    assert st["quad_fraction"] == 1.0 and st["mean_alignment_deg"] < 0.5
    zones = result["method"]["zones"]
    assert zones["3"] > 0.9 * sum(zones.values())
    field = meshio.read(tmp_path / "field.vtu")
    m = len(field.cells[0].data)
    for name in ("direction_1", "direction_2", "rho_1", "rho_2", "zone", "salient"):
        assert len(field.cell_data[name][0]) == m, name
    d1, d2 = field.cell_data["direction_1"][0], field.cell_data["direction_2"][0]
    assert np.abs(np.einsum("ij,ij->i", d1, d2)).max() < 1e-12
    layout = meshio.read(tmp_path / "layout.vtu")
    n_poly = sum(len(b.data) for b in layout.cells if b.type != "line")
    assert n_poly == st["cells"]
    faces = [ln for ln in (tmp_path / "layout.obj").read_text().splitlines() if ln.startswith("f ")]
    assert len(faces) == st["cells"]
    html = (tmp_path / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 4 and "cell layout" in html


@pytest.mark.parametrize("field", ["stress", "curvature", "rotated45"])
def test_alternative_fields_run(tmp_path, field):
    """The alternative fields of paper Fig. 17 go through the same completion and layout; the
    45-degree field's guide is the optimal one turned by 45 degrees on the kept triangles."""
    text = (EXAMPLES_DIR / "shelf.toml").read_text().replace('method = "reinforce"',
                                                             f'method = "reinforce"\nfield = "{field}"')
    (tmp_path / "shelf.obj").write_bytes((EXAMPLES_DIR / "shelf.obj").read_bytes())
    (tmp_path / "shelf.toml").write_text(text)
    result = _field(tmp_path / "out", str(tmp_path / "shelf.toml"))
    assert result["method"]["field"] == field
    st = result["method"]["layout"]
    assert st["t_junctions"] == 0 and st["area_error"] <= 1e-9
    if field == "rotated45":
        vtu = meshio.read(tmp_path / "out" / "field.vtu")
        g, mdir = vtu.cell_data["guide_direction"][0], vtu.cell_data["michell_direction"][0]
        sal = vtu.cell_data["salient"][0] > 0
        cos = np.abs(np.einsum("ij,ij->i", g[sal], mdir[sal]))
        assert np.allclose(cos, np.cos(np.pi / 4), atol=1e-9)


def test_no_load_exits_2(tmp_path, capsys):
    text = (EXAMPLES_DIR / "shelf.toml").read_text().replace("pressure = 2000.0", "pressure = 0.0")
    (tmp_path / "shelf.obj").write_bytes((EXAMPLES_DIR / "shelf.obj").read_bytes())
    (tmp_path / "p.toml").write_text(text)
    assert main(["field", str(tmp_path / "p.toml"), "-o", str(tmp_path / "o"), "--quiet"]) == 2
    assert "zero total load (pressure = 0 Pa)" in capsys.readouterr().err


def test_unsupported_exits_3(tmp_path, capsys):
    """A loaded plate whose only support is one bracket line along y, with the brackets' x fixed
    only: it can slide in y and z (a mechanism) -> exit 3 naming the free motion."""
    text = (EXAMPLES_DIR / "shelf.toml").read_text().replace('fix = "all"', 'fix = ["x"]')
    (tmp_path / "shelf.obj").write_bytes((EXAMPLES_DIR / "shelf.obj").read_bytes())
    (tmp_path / "p.toml").write_text(text)
    assert main(["field", str(tmp_path / "p.toml"), "-o", str(tmp_path / "o"), "--quiet"]) == 3
    assert "free to move" in capsys.readouterr().err


@pytest.mark.parametrize("extra, key", [('field = "random"', "optimize.field"), ("cell_size = -1", "optimize.cell_size"),
                                        ("ribs = 3", "optimize.ribs")])
def test_bad_options_exit_2(tmp_path, capsys, extra, key):
    text = (EXAMPLES_DIR / "shelf.toml").read_text().replace("cell_size = 25.0\n", "").replace(
        'method = "reinforce"', f'method = "reinforce"\n{extra}')
    (tmp_path / "shelf.obj").write_bytes((EXAMPLES_DIR / "shelf.obj").read_bytes())
    (tmp_path / "p.toml").write_text(text)
    assert main(["field", str(tmp_path / "p.toml"), "-o", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert key in err and err.count("\n") == 1


@pytest.mark.parametrize("example", ["bowl", "beetle"])
def test_cells_simple_and_cover_every_triangle(example):
    """Issue 4: every input triangle is covered (each has sub-polygons of total area equal to its
    own, 1e-9 relative) and cells are simple polygons combinatorially (no corner repeated in a
    corner list, no cell with a hole, at least 3 corners)."""
    from stressform.geometry.topology import face_areas
    from stressform.methods.reinforce.field_layout import field_and_layout
    from stressform.problem import load_problem

    if example == "beetle":
        shared_mesh("beetle.obj")
    fl = field_and_layout(load_problem(EXAMPLES_DIR / f"{example}.toml"))
    L = fl.layout
    covered = np.bincount(L.subpoly_face, weights=L.subpoly_area, minlength=len(fl.mesh_faces))
    area = face_areas(fl.mesh_vertices, fl.mesh_faces)
    np.testing.assert_allclose(covered, area, rtol=1e-9, atol=1e-12 * area.max())
    sizes = np.diff(L.cell_offsets)
    assert sizes.min() >= 3 and L.cell_holes == 0
    cell = np.repeat(np.arange(len(sizes)), sizes)
    pairs = cell * len(L.vertices) + L.cell_vertices
    assert len(np.unique(pairs)) == len(pairs), "a corner repeats within a cell"
