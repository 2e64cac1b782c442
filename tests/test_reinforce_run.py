"""`stressform run` on a reinforce problem end to end (issue 5): the demo's small shelf.

What is asserted and why:

* the beam model's blocks all meet sigma_0 after post-processing (paper §7.1: the repair only adds
  material until they do; tolerance 1e-9 relative);
* the printed solid is watertight and free of self-intersections (issue 5 acceptance);
* the solid check follows the printed part: its volume within 3% of the STL's (the check samples
  the part over its mid-surface; measured 0.992-0.999);
* verified against the uniform plate of the same weight, the part is stiffer, c_eq / c > 1
  (issue 5 acceptance; paper Table 2 reports 1.1-27; measured 1.4 here);
* the exact volume model (eq. 1) needs less block material than the convex narrow-beam model
  (paper Fig. 24: up to 44% more), both optimized on the same layout.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import stressform
from stressform.cli import main
from stressform.examples import EXAMPLES_DIR
from stressform.geometry.intersect import is_watertight, self_intersections
from stressform.methods.reinforce.pipeline import optimize
from stressform.problem import load_problem


@pytest.fixture(scope="module")
def shelf_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("shelf-small")
    stressform.run(EXAMPLES_DIR / "shelf-small.toml", out=out)
    return out, json.loads((out / "result.json").read_text())


def test_blocks_meet_the_stress_limit_and_the_part_is_stiffer_than_a_uniform_plate(shelf_run):
    out, r = shelf_run
    me = r["method"]
    assert me["max_stress_ratio"] <= 1.0 + 1e-9
    assert r["verification"]["mesh"]["volume_over_solid"] == pytest.approx(1.0, abs=0.03)
    assert r["baseline"]["kind"] == "uniform-shell"
    assert r["baseline"]["compliance_ratio"] > 1.0
    assert r["history"][-1]["phase"] == "repair" or r["history"][-1]["max_stress_ratio"] <= 1.0 + 1e-9
    for name in ("reinforced.stl", "cells.vtu", "report.html", "result.json"):
        assert (out / name).is_file()


def test_printed_solid_is_watertight_and_exact_beats_convex(tmp_path):
    src = (EXAMPLES_DIR / "shelf-small.toml").read_text()
    (tmp_path / "shelf.obj").write_bytes((EXAMPLES_DIR / "shelf.obj").read_bytes())
    results = {}
    for model in ("exact", "convex"):
        path = tmp_path / f"{model}.toml"
        path.write_text(src.replace('method = "reinforce"', f'method = "reinforce"\nvolume_model = "{model}"'))
        results[model] = optimize(load_problem(path))
    ex = results["exact"]
    assert is_watertight(ex.inflation.faces)
    assert len(self_intersections(ex.inflation.vertices, ex.inflation.faces)) == 0
    assert np.nanmax(ex.cells.stress_ratio) <= 1.0 + 1e-9
    assert ex.method["volume_blocks"] < results["convex"].method["volume_blocks"]


def test_base_shell_as_thick_as_the_ribs_is_refused(tmp_path):
    src = (EXAMPLES_DIR / "shelf-small.toml").read_text().replace("shell_thickness = 0.5", "shell_thickness = 3.0")
    (tmp_path / "shelf.obj").write_bytes((EXAMPLES_DIR / "shelf.obj").read_bytes())
    path = tmp_path / "p.toml"
    path.write_text(src)
    assert main(["run", str(path), "-o", str(tmp_path / "out"), "--quiet"]) == 2


def test_skin_ratio_of_a_uniform_stretch():
    """global_local._skin_ratio on a flat 1 m x 1 m sheet stretched by u_x = eps x, u_y = 0
    (rotations 0): plane stress s_xx = E eps / (1 - nu^2), s_yy = nu s_xx, von Mises
    s_xx sqrt(1 - nu + nu^2) in every sub-cell (exact for a linear field), the envelope of two
    load cases (the second at half the strain); zero without a base shell."""
    from types import SimpleNamespace

    from stressform.geometry.primitives import rectangle_mesh
    from stressform.methods.reinforce.global_local import _skin_ratio

    V, T = rectangle_mesh(1.0, 1.0, 4, 4)
    E, nu, eps = 2e9, 0.3, 1e-3
    U = np.zeros((2, len(V), 6))
    U[0, :, 0] = eps * V[:, 0]
    U[1] = 0.5 * U[0]
    expected = E * eps / (1 - nu**2) * np.sqrt(1 - nu + nu**2)
    vm = _skin_ratio(SimpleNamespace(V=V, F=T, shell_thickness=0.002, E=E, nu=nu), U.reshape(2, -1))
    assert vm == pytest.approx(np.full(len(T), expected), rel=1e-9)
    assert not _skin_ratio(SimpleNamespace(V=V, F=T, shell_thickness=0.0, E=E, nu=nu), U.reshape(2, -1)).any()
