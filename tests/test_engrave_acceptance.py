"""Method ``engrave`` (paper 000 §6): analysis validity (Fig. 8), robustness to the start
(Fig. 9) and the command line's exit code on a self-intersecting outline.

References: the super-element compliance against the P2-tetrahedral compliance of the very
marching-cubes solid the run writes (``stressform.verify.verify_height_field``, the check
``stressform run`` makes), an independent discretization of the same part; the robustness test
compares three runs of the same problem with each other.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import write_obj

from stressform.cli import main
from stressform.geometry.primitives import rectangle_mesh
from stressform.methods.engrave import pipeline as pl
from stressform.problem import load_problem
from stressform.verify import verify_height_field

THICKNESS = 2.0     # mm


def _plate_problem(folder, width: float, height: float, edge: float, optimize: str):
    """A PLA cantilever plate ``width x height`` (mm, z = 0, triangles of ``edge``) of THICKNESS,
    pinned along x = 0, 5 N down on the tip edge x = width (a point selection: its mid-surface
    vertices)."""
    V, F = rectangle_mesh(width, height, round(width / edge), round(height / edge))
    write_obj(folder / "plate.obj", V, F)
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
select = {{ box = {{ min = [-0.1, -1, -1], max = [0.1, {height + 1}, 1] }} }}
fix = "pin"

[[loads]]
name = "tip"
select = {{ box = {{ min = [{width - 0.1}, -1, -1], max = [{width + 0.1}, {height + 1}, 1] }} }}
force = [0, 0, -5.0]

[optimize]
method = "engrave"
{optimize}
""")
    return load_problem(folder / "plate.toml")


def test_super_element_compliance_approaches_the_p2_solid_as_the_ratio_grows(tmp_path):
    """Paper Fig. 8 on a 20 x 8 x 2 mm cantilever with 4 regular patterns, all at half their size
    range (initial_size = 0.5, max_iterations = 0), super elements of t / 5 = 0.4 mm, at 1:8, 1:27
    and 1:64.

    Each ratio's grid compliance C_se is compared with the P2 compliance C_p2 of the solid that
    run writes from the same design (marching cubes of Phi on the background lattice), checked
    as ``stressform run`` does (height-field prisms over the mid-surface, one P2 layer). Loads:
    the same 5 N on the same mid-surface tip vertices in both models (the grid spreads each
    vertex's share to its cell's nodes by trilinear weights; the P2 model applies it to the
    solid's nodes through the wall above those vertices). Measured 2026-12-13: C_se / C_p2 - 1 =
    -11.3 %, -9.4 %, -8.3 % (the check's solid leaves out the rounded caps phi_shell puts along
    the free edges, about 30 % of this small plate's volume but little of its bending stiffness).
    The trilinear super elements are stiffer in bending (shear locking): with super elements of
    t (the default) the same comparison on a 40 x 16 mm plate gave -82 %, -73 %, -64 %.
    """
    errors = []
    for ratio in (2, 3, 4):
        problem = _plate_problem(tmp_path, 20.0, 8.0, 1.0, f'pattern = "regular"\ncells = 4\nvolume_fraction = 0.8\n'
                                 f'max_iterations = 0\ninitial_size = 0.5\nratio = {ratio}\n'
                                 f'resolution = {THICKNESS / 5}\n')
        res = pl.optimize(problem)
        assert res.watertight
        m = res.model
        ver = verify_height_field(problem, res.solid_vertices, res.solid_faces, m.domain.V, m.elements,
                                  0.75 * THICKNESS, res.method["min_feature"], shell_model=m)
        errors.append(res.final["compliance"] / ver.metrics["compliance"] - 1.0)
    size = np.abs(errors)
    assert size[0] > size[1] > size[2], errors
    assert size[1] < 0.15, errors


def test_three_initial_pattern_sizes_converge_to_the_same_compliance(tmp_path):
    """Paper Fig. 9: the 40 x 16 mm cantilever with 8 regular patterns at 80 % started from every
    pattern at 10 %, 50 % and 90 % of its size range (volume fractions 0.95, 0.84, 0.68 of the
    shell: two starts violate the budget, one is far below it). The three optimized compliances
    lie within 5 % of each other and meet the budget. Measured 2026-12-13 at 20 iterations: e/e0 =
    1.167, 1.156, 1.161 (spread 0.9 %; 0.7 % at 40 iterations)."""
    results = []
    for size in (0.1, 0.5, 0.9):
        problem = _plate_problem(tmp_path, 40.0, 16.0, 2.0, f'pattern = "regular"\ncells = 8\nvolume_fraction = 0.8\n'
                                 f'max_iterations = 20\nratio = 2\ninitial_size = {size}\n')
        res = pl.optimize(problem)
        assert res.method["initial_size"] == pytest.approx(size)
        assert res.final["volume"] <= res.method["volume_target"] * (1 + pl.VOLUME_SLACK)
        results.append(res.method["e_over_e0"])
    assert max(results) / min(results) - 1.0 < 0.05, f"e/e0 of the three starts: {results}"


def test_self_intersecting_custom_outline_exits_2_through_run(tmp_path, capsys):
    """``stressform run`` on a custom pattern whose outline is a bow tie (its edges cross) exits 2
    (InputError) with a one-line message naming optimize.outline."""
    _plate_problem(tmp_path, 40.0, 16.0, 2.0, 'pattern = "custom"\ncells = 6\n'
                   'outline = [[0, 0], [1, 1], [1, 0], [0, 1]]\n')
    rc = main(["run", str(tmp_path / "plate.toml"), "-o", str(tmp_path / "out"), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "optimize.outline" in err and "intersects itself" in err
    assert not (tmp_path / "out" / "result.json").exists()
