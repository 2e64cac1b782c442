"""Method ``engrave`` (paper 000 §6): analysis validity (Fig. 8), robustness to the start
(Fig. 9) and the command line's exit code on a self-intersecting outline.

References: the super-element compliance against the P2-tetrahedral compliance of the very
marching-cubes solid the run writes (``stressform.verification.verify_height_field``, the check
``stressform run`` makes), an independent discretization of the same part; the robustness test
compares three runs of the same problem with each other.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import write_obj

from stressform.cli import main
from stressform.examples import EXAMPLES_DIR
from stressform.geometry.primitives import rectangle_mesh
from stressform.methods.engrave import pipeline as pl
from stressform.problem import load_problem
from stressform.verification import verify_height_field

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


def _shipped_plate(folder, optimize: str):
    """The shipped validity example ``engrave-plate`` (40 x 16 x 2 mm PLA cantilever, pinned through
    its wall at x = 0, 2.5 N down on the tip edge), its mesh read in place, with ``optimize`` lines
    added to its [optimize] table (later keys of the same name replace the shipped ones)."""
    text = (EXAMPLES_DIR / "engrave-plate.toml").read_text()
    text = text.replace('mesh = "engrave-plate.obj"', f'mesh = "{(EXAMPLES_DIR / "engrave-plate.obj").as_posix()}"')
    head, rest = text.split("[optimize]\n", 1)
    body, tail = rest.split("\n[check]", 1)
    keys = {line.split("=")[0].strip() for line in optimize.splitlines() if "=" in line}
    kept = [line for line in body.splitlines() if line.split("=")[0].strip() not in keys]
    (folder / "plate.toml").write_text(head + "[optimize]\n" + "\n".join(kept) + "\n" + optimize + "\n[check]" + tail)
    return load_problem(folder / "plate.toml")


def test_super_element_compliance_approaches_the_p2_solid_as_the_ratio_grows(tmp_path):
    """Paper Fig. 8 on the shipped example ``engrave-plate`` (8 regular patterns, all at half their
    size range: initial_size = 0.5, max_iterations = 0; super elements of t/3 as shipped), at 1:8,
    1:27 and 1:64.

    Each ratio's grid compliance C_se is compared with the P2 compliance C_p2 of the solid that
    run writes from the same design (marching cubes of Phi on the background lattice), checked
    as ``stressform run`` does (height-field prisms over the mid-surface, one P2 layer), with the
    same supports (the wall through the thickness at x = 0) and the same 2.5 N on the tip vertices.
    Measured 2026-12-13: C_se / C_p2 - 1 = -22.8 %, -12.6 %, -7.5 %; at the default t/2 -41 %,
    -23 %, -13.5 %; at t -74 %, -60 %, -47 %. The grid is stiffer: the background cubes blur the
    wall's faces over a cube, which adds about (cube / t)^2 to its bending stiffness. Before the
    incompatible modes, flat wall ends and support springs the 1:27 error at t was -73 % on a
    plate with 4 patterns.
    """
    errors = []
    for ratio in (2, 3, 4):
        problem = _shipped_plate(tmp_path, f"max_iterations = 0\ninitial_size = 0.5\nratio = {ratio}\n")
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
    lie within 5 % of each other and meet the budget, and each run converges (the stop rule, not the
    cap of 120 iterations, ends it). Measured 2026-12-14 (GCMMA, super elements of t/2, the
    default): e/e0 = 1.229, 1.230, 1.229 (spread 0.2 %), converged in 22, 22, 20
    iterations (38, 31, 47 analyses)."""
    results = []
    for size in (0.1, 0.5, 0.9):
        problem = _plate_problem(tmp_path, 40.0, 16.0, 2.0, f'pattern = "regular"\ncells = 8\nvolume_fraction = 0.8\n'
                                 f'max_iterations = 120\nratio = 2\ninitial_size = {size}\n')
        res = pl.optimize(problem)
        assert res.method["status"] == "converged"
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
