"""Issue 23, classes 1 and 2, through the command line (exit code and the message's key words).

Class 1: values outside their plausible ranges (``problem.PLAUSIBLE``) are exit 2 naming the key and
the range, checked when the problem is loaded or the model built -- including the former exit-1
cases (thickness 1e308, E 1e300, scale 1e300) and those that were misdiagnosed as missing supports
(coordinates x1e30, force 1e308, E 1e-300).
Class 2: a failed solve says what it found -- ill-scaling (the same cases with the ranges lifted),
an internal mechanism -- and a reinforce plate clamped on one line of nodes (``fix = "all"``) is
held in the field and the cell model as in the shell analysis.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import plate_problem
from stressform import problem as problem_module
from stressform.cli import main


def _edit(path, old, new):
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new))


def _scale_mesh(path, factor):
    lines = [" ".join(["v"] + [repr(float(x) * factor) for x in ln.split()[1:]]) if ln.startswith("v ") else ln
             for ln in path.read_text().splitlines()]
    path.write_text("\n".join(lines) + "\n")


#: (case, edit of the plate problem, key words of the message)
CASES = {
    "thickness 1e308": (lambda d, p: _edit(p, "thickness = 2.0", "thickness = 1e308"),
                        ["geometry.thickness", "1e+308 mm", "plausible range 1e-12..1e4 m"]),
    "E 1e300": (lambda d, p: _edit(p, 'preset = "ABS"', 'preset = "ABS"\nE = 1e300'),
                ["material.E", "1e+300 Pa", "plausible range 1e3..1e13 Pa", "check the units (Pa)"]),
    "scale 1e300": (lambda d, p: _edit(p, "thickness = 2.0", "thickness = 2.0\nscale = 1e300"),
                    ["geometry.scale", "plausible range 1e-6..1e6"]),
    "coordinates x1e30 via scale": (lambda d, p: _edit(p, "thickness = 2.0", "thickness = 2.0\nscale = 1e30"),
                                    ["geometry.scale", "1e+30"]),
    "coordinates x1e30 in the mesh": (lambda d, p: _scale_mesh(d / "plate.obj", 1e30),
                                      ["geometry.mesh", "part's size", "plausible range 1e-6..1e4 m"]),
    "force 1e308": (lambda d, p: _edit(p, "force = [0, 0, -5.0]", "force = [0, 0, -1e308]"),
                    ["loads[0].force", "1e+308 N", "plausible range 1e-12..1e12 N"]),
    "E 1e-300": (lambda d, p: _edit(p, 'preset = "ABS"', 'preset = "ABS"\nE = 1e-300'),
                 ["material.E", "1e-300 Pa", "plausible range 1e3..1e13 Pa"]),
    "density": (lambda d, p: _edit(p, 'preset = "ABS"', 'preset = "ABS"\ndensity = 1e9'),
                ["material.density", "plausible range 0..1e5 kg/m^3"]),
    "yield strength": (lambda d, p: _edit(p, 'preset = "ABS"', 'preset = "ABS"\nyield_strength = 1e20'),
                       ["material.yield_strength", "plausible range 1e3..1e12 Pa"]),
    "pressure": (lambda d, p: _edit(p, "force = [0, 0, -5.0]", "pressure = 1e-30"),
                 ["loads[0].pressure", "plausible range 1e-6..1e12 Pa"]),
    "thickness of the part's size": (lambda d, p: _edit(p, "thickness = 2.0", "thickness = 1e-5"),
                                     ["geometry.thickness", "x the part's size", "plausible range 1e-6..1"]),
    "probe far away": (lambda d, p: p.write_text(p.read_text() + '[[probes]]\nname = "far"\npoint = [1e5, 0, 0]\n'),
                       ["probes[0].point", "outside the part's bounding box"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_implausible_values_are_exit_2_naming_key_and_range(tmp_path, capsys, case):
    edit, words = CASES[case]
    path = plate_problem(tmp_path)
    edit(tmp_path, path)
    code = main(["analyze", str(path), "-o", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert err.startswith("error: plate.toml: ") and "\n" not in err, err
    for w in words:
        assert w in err, (w, err)


#: The issue's misdiagnosed cases with the plausible ranges lifted: the solver's message names the
#: ill-scaling it found, not missing supports.
ILL_SCALED = {
    "E 1e-300": ('preset = "ABS"', 'preset = "ABS"\nE = 1e-300', "the matrix is ill-scaled"),
    "coordinates x1e30": ("thickness = 2.0", "thickness = 2.0\nscale = 1e30", "the matrix is ill-scaled"),
    "force 1e308": ("force = [0, 0, -5.0]", "force = [0, 0, -1e308]", "the loads (up to"),
    "E 1e300": ('preset = "ABS"', 'preset = "ABS"\nE = 1e300', "non-finite entries"),
}


@pytest.mark.parametrize("case", list(ILL_SCALED))
def test_failed_solve_says_what_it_found(tmp_path, capsys, monkeypatch, case):
    for key, r in list(problem_module.PLAUSIBLE.items()):
        monkeypatch.setitem(problem_module.PLAUSIBLE, key, problem_module.Plausible(0.0, math.inf, r.unit, r.hint))
    old, new, words = ILL_SCALED[case]
    path = plate_problem(tmp_path)
    _edit(path, old, new)
    code = main(["analyze", str(path), "-o", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 3, err
    assert "\n" not in err and words in err and "add supports" not in err, err
    assert "check the units" in err, err


def _hinged_blocks(tmp_path):
    """Two 1 mm tet cubes sharing one edge (a hinge), the first clamped on its x = 0 face, the
    second pushed at its far face: the whole is held, the second cube turns about the edge."""
    from stressform.geometry.primitives import box_tet_mesh

    P, T = box_tet_mesh((1.0, 1.0, 1.0), (2, 2, 2))
    Q = P + [1.0, 1.0, 0.0]
    V = np.vstack([P, Q])
    T2 = np.vstack([T, T + len(P)])
    key = {tuple(np.round(v, 9)): i for i, v in enumerate(P)}
    remap = np.array([key.get(tuple(np.round(v, 9)), len(P) + i) for i, v in enumerate(Q)])
    T2[len(T):] = remap[T]
    used, T2 = np.unique(T2, return_inverse=True)
    V, T2 = V[used], T2.reshape(-1, 4)
    lines = ["MeshVersionFormatted 1", "Dimension 3", "Vertices", str(len(V))]
    lines += [f"{x:.12g} {y:.12g} {z:.12g} 0" for x, y, z in V]
    lines += ["Tetrahedra", str(len(T2))] + [f"{a + 1} {b + 1} {c + 1} {d + 1} 0" for a, b, c, d in T2] + ["End"]
    (tmp_path / "blocks.mesh").write_text("\n".join(lines) + "\n")
    path = tmp_path / "blocks.toml"
    path.write_text("""
[geometry]
mesh = "blocks.mesh"
kind = "solid"
units = "mm"
[material]
preset = "ABS"
[[supports]]
select = { extreme = { axis = "x", side = "min", tol = 1e-6 } }
fix = "all"
[[loads]]
select = { extreme = { axis = "x", side = "max", tol = 1e-6 } }
force = [0, -1.0, 0]
""")
    return path


def test_internal_mechanism_is_named_as_such(tmp_path, capsys):
    path = _hinged_blocks(tmp_path)
    code = main(["analyze", str(path), "-o", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 3, err
    assert "well scaled" in err and "the rigid-body motions are held" in err and "hinge" in err, err


#: The plate of conftest clamped on its single line of nodes at x = 0 (fix = "all"), as reinforce.
REINFORCE = '[optimize]\nmethod = "reinforce"\ncell_size = 20.0\nmax_stress = 20e6\nmax_iterations = 3\n'


@pytest.mark.parametrize("command", [["analyze"], ["field"], ["run", "--no-verify"]])
def test_reinforce_plate_clamped_on_a_line_solves(tmp_path, capsys, command):
    path = plate_problem(tmp_path, REINFORCE)
    code = main([*command, str(path), "-o", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 0, err


def test_translational_supports_emulate_a_line_clamp_only_where_needed():
    """A line clamp passes its translations to the next row; a band clamp (held by translations
    alone) is returned as it is."""
    from stressform.geometry.primitives import rectangle_mesh
    from stressform.linalg import free_motions, translational_supports

    V, F = rectangle_mesh(4.0, 1.0, 4, 1)
    V = np.c_[V, np.zeros(len(V))] if V.shape[1] == 2 else V
    fixed = np.zeros((len(V), 6), dtype=bool)
    fixed[V[:, 0] < 1e-9] = True
    out = translational_supports(V, F, fixed)
    assert free_motions(V, F, 3, fixed[:, :3].ravel()) and not free_motions(V, F, 3, out.ravel())
    assert set(np.flatnonzero(out.all(axis=1))) == set(np.flatnonzero(V[:, 0] < 1.0 + 1e-9))
    band = np.zeros((len(V), 6), dtype=bool)
    band[V[:, 0] < 1.0 + 1e-9] = True
    assert np.array_equal(translational_supports(V, F, band), band[:, :3])
