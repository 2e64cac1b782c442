"""The Michell field solved on a coarsened mesh (fields.michell_coarse, geometry.decimate; issue 24
item 4): the decimation, the supports and loads it carries, the transfer back, and the reinforce
option ``field_max_triangles`` that selects it.

The reference of the agreement test is the full solve of the same problem (``michell_field`` on
the 2,048-triangle Scordelis-Lo roof of bench/bench_field.py), computed in the test itself.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from stressform.cli import main
from stressform.errors import InputError
from stressform.examples import EXAMPLES_DIR
from stressform.fields.michell import _hinge_edges, michell_field, principal_strains
from stressform.fields.michell_coarse import (_support_classes, carry_loads, michell_field_coarse, rotate_voigt,
                                              transfer_field)
from stressform.geometry import decimate
from stressform.geometry.decimate import collapse_decimate
from stressform.geometry.primitives import bowl_mesh, rectangle_mesh
from stressform.geometry.topology import boundary_edges, face_areas
from stressform.options.reinforce import ReinforceOptions

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from bench_field import roof  # noqa: E402


def _quality(V, F):
    return decimate._quality(V[F])


def test_decimation_keeps_a_well_shaped_oriented_manifold():
    """Bowl of 4,960 triangles to 1,500: at most the target, consistently oriented (the bending
    operator accepts it), every face of quality >= MIN_QUALITY, the rim kept on the rim."""
    V, F = bowl_mesh(50.0, 1.75)
    Vc, Fc, origin = collapse_decimate(V, F, 1500)
    assert 1400 <= len(Fc) <= 1500
    assert np.array_equal(Vc, V[origin])
    _hinge_edges(Fc)                                     # raises on an inconsistent orientation
    assert _quality(Vc, Fc).min() >= decimate.MIN_QUALITY
    rim = np.unique(boundary_edges(F))
    assert np.isin(origin[np.unique(boundary_edges(Fc))], rim).all()
    assert abs(face_areas(Vc, Fc).sum() / face_areas(V, F).sum() - 1.0) < 0.01


def test_decimation_keeps_corners_and_classes():
    """A flat plate: its four corners stay, the triangles stay well shaped (plain quadric
    decimation makes slivers on flat parts), and a vertex of its own class is never removed."""
    V, F = rectangle_mesh(600.0, 250.0, 60, 25)
    classes = np.zeros(len(V), np.int64)
    lone = int(np.argmin(np.linalg.norm(V - [300.0, 125.0, 0.0], axis=1)))
    classes[lone] = 7
    Vc, Fc, origin = collapse_decimate(V, F, 600, classes)
    assert len(Fc) <= 600
    corners = [int(np.argmin(np.linalg.norm(V - c, axis=1))) for c in ([0, 0, 0], [600, 0, 0], [0, 250, 0], [600, 250, 0])]
    assert np.isin(corners + [lone], origin).all()
    assert _quality(Vc, Fc).min() >= decimate.MIN_QUALITY


def test_loads_carried_with_their_force_and_moment():
    """Random nodal forces over a curved shell carried to its coarse mesh: the total force and the
    total moment are kept to 1e-9 relative (the moment by the least-norm correction)."""
    V, F = bowl_mesh(50.0, 1.75)
    rng = np.random.default_rng(1)
    f = rng.normal(size=V.shape) * (rng.random(len(V)) < 0.3)[:, None]
    Vc, Fc, _ = collapse_decimate(V, F, 800)
    fc, report = carry_loads(V, f, Vc, Fc, np.zeros(Vc.shape, bool), band=5.0)
    scale = np.abs(f).sum()
    assert np.allclose(fc.sum(axis=0), f.sum(axis=0), rtol=0, atol=1e-9 * scale)
    L = np.linalg.norm(np.ptp(V, axis=0))
    assert np.allclose(np.cross(Vc, fc).sum(axis=0), np.cross(V, f).sum(axis=0), rtol=0, atol=1e-9 * scale * L)
    assert report["moment_moved"] > 1e-6 and report["moment_error"] < 1e-12


def test_supports_carried_to_the_coarse_mesh():
    """The roof's diaphragms (x, z fixed) and its single y-fixed vertex: the coarse supports are
    the fine ones at the kept vertices, both diaphragm lines keep vertices, the lone vertex stays."""
    V, F, fixed, _ = roof(32, 32)
    Vc, _, origin = collapse_decimate(V, F, 800, _support_classes(fixed))
    fixed_c = fixed[origin]
    lone = np.flatnonzero(fixed[:, 1])
    assert np.isin(lone, origin).all() and fixed_c[:, 1].sum() == len(lone)
    for end in (0.0, 50.0):
        on_end = np.abs(Vc[:, 1] - end) < 1e-9
        assert on_end.sum() >= 5 and fixed_c[on_end][:, [0, 2]].all()
    assert not fixed_c[np.abs(Vc[:, 1] - 25.0) < 20.0].any()


def test_rotate_voigt_turns_the_tensor():
    rng = np.random.default_rng(2)
    T = rng.normal(size=(50, 3))
    phi = rng.uniform(-np.pi, np.pi, 50)
    (ev, ang), (ev2, ang2) = principal_strains(T), principal_strains(rotate_voigt(T, phi))
    assert np.allclose(ev, ev2, atol=1e-12)
    d = np.angle(np.exp(2j * (ang2 - ang - phi)))          # angles mod pi
    assert np.abs(d).max() < 1e-9


def test_transfer_onto_its_own_mesh_is_the_identity():
    V, F, fixed, f = roof(16, 16)
    mf = michell_field(V, F, fixed, f, thickness=0.25)
    same = transfer_field(mf, V, F, V, F, fixed, 0.125, 1.0, 1.0, band=1.0)
    for name in ("strain", "stress", "eigenvalues", "zones", "salient", "density", "u"):
        assert np.allclose(getattr(same, name), getattr(mf, name), rtol=0, atol=1e-12 * np.abs(getattr(mf, name)).max())
    assert same.volume == mf.volume and same.coarse == {"normals_flipped": 0}


def test_coarse_path_agrees_with_the_full_solve():
    """The 2,048-triangle roof solved on 1,000 triangles against its own full solve. Measured
    (2026-12-25): volume -5.0 %, crosses 13.3 deg apart on average (area-weighted over the faces
    salient in the full solve), 69 % of the area in the same zone. A *structured* 1,152-triangle
    roof transferred the same way differs by -0.5 %, 10.7 deg and 75 %: most of the difference is
    the mesh dependence of the discrete field (eq. 13), not the coarsening. Tolerances: 8 %, 18 deg,
    60 %."""
    V, F, fixed, f = roof(32, 32)
    full = michell_field(V, F, fixed, f, thickness=0.25)
    coarse = michell_field_coarse(V, F, fixed, f, thickness=0.25, max_triangles=1000)
    assert coarse.coarse["triangles"] <= 1000 and full.coarse is None
    assert abs(coarse.volume / full.volume - 1.0) < 0.08
    area = face_areas(V, F)
    w = area * full.salient
    line = np.degrees(np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", full.direction, coarse.direction)), 0, 1)))
    assert np.sum(w * np.minimum(line, 90.0 - line)) / np.sum(w) < 18.0
    assert np.sum(area * (full.zones == coarse.zones)) / area.sum() > 0.60
    assert coarse.u.shape == V.shape and not coarse.u[fixed].any()
    # a mesh no larger than the limit is solved as it is
    same = michell_field_coarse(V, F, fixed, f, thickness=0.25, max_triangles=len(F))
    assert same.coarse is None and same.volume == full.volume


def test_option_values():
    assert ReinforceOptions().field_max_triangles == 10_000
    assert ReinforceOptions(field_max_triangles="full").field_max_triangles is None
    assert ReinforceOptions(field_max_triangles=0).field_max_triangles is None
    assert ReinforceOptions(field_max_triangles=2000).field_max_triangles == 2000
    with pytest.raises(InputError):
        michell_field_coarse(*roof(4, 4), thickness=0.25, max_triangles=0)


def _shelf(tmp_path, option: str) -> Path:
    text = (EXAMPLES_DIR / "shelf.toml").read_text().replace('method = "reinforce"', f'method = "reinforce"\n{option}')
    (tmp_path / "shelf.obj").write_bytes((EXAMPLES_DIR / "shelf.obj").read_bytes())
    (tmp_path / "p.toml").write_text(text)
    return tmp_path / "p.toml"


@pytest.mark.parametrize("option, coarse", [("field_max_triangles = 800", True), ('field_max_triangles = "full"', False)])
def test_field_reports_the_path(tmp_path, option, coarse):
    """`stressform field` on the shelf (1,920 triangles): with the limit below its size the field is
    solved on the coarse mesh and result.json says so; "full" solves the shelf's own mesh."""
    assert main(["field", str(_shelf(tmp_path, option)), "-o", str(tmp_path / "o"), "--quiet"]) == 0
    result = json.loads((tmp_path / "o" / "result.json").read_text())
    solver = result["method"]["michell_solver"]
    if coarse:
        assert solver["coarse"]["triangles"] <= 800 and solver["cones"] == 4 * solver["coarse"]["triangles"]
        assert any("coarsened mesh" in n for n in result["notes"])
        assert result["method"]["layout"]["quad_fraction"] >= 0.8
    else:
        assert solver["coarse"] is None and solver["cones"] == 4 * 1920


@pytest.mark.parametrize("value", ["50", '"half"', "1.5e4", "true"])
def test_bad_field_max_triangles_exits_2(tmp_path, capsys, value):
    rc = main(["field", str(_shelf(tmp_path, f"field_max_triangles = {value}")), "-o", str(tmp_path / "o"), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "optimize.field_max_triangles" in err and err.count("\n") == 1
