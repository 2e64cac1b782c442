"""Issue 23, classes 1 to 5, through the command line (exit code and the message's key words).

Class 1: values outside their plausible ranges (``problem.PLAUSIBLE``) are exit 2 naming the key and
the range, checked when the problem is loaded or the model built -- including the former exit-1
cases (thickness 1e308, E 1e300, scale 1e300) and those that were misdiagnosed as missing supports
(coordinates x1e30, force 1e308, E 1e-300).
Class 2: a failed solve says what it found -- ill-scaling (the same cases with the ranges lifted),
an internal mechanism -- and a reinforce plate clamped on one line of nodes (``fix = "all"``) is
held in the field and the cell model as in the shell analysis.
Class 3: messages give lengths in the problem's units (selectors, frame members, a non-manifold
edge's position), name the load table whose total is zero, say "must be finite" for inf / NaN, name
an outlying vertex, and verify's advice for an open mesh is verify's own.
Class 4: a load only on supported nodes, ``[analysis] order = 2`` on a shell, a vanishing load and
a wall of 1e32 / 1e-12 of the part's size are exit 2; ``examples`` refuses to overwrite edits.
Class 5: SIGTERM between a file's write and its rename leaves no temporary file, stale ones are
removed at the next start, and an output folder is held by one run at a time (a real second process
holds it; a dead holder's lock is taken over).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import plate_problem
from stressform import problem as problem_module
from stressform.cli import main


def _edit(path, old, new):
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new))


def _replacing(old, new):
    """The edit of a case table that replaces ``old`` by ``new`` in the problem file."""
    return lambda folder, path: _edit(path, old, new)


def _scale_mesh(path, factor):
    lines = [" ".join(["v"] + [repr(float(x) * factor) for x in ln.split()[1:]]) if ln.startswith("v ") else ln
             for ln in path.read_text().splitlines()]
    path.write_text("\n".join(lines) + "\n")


#: (case, edit of the plate problem, key words of the message)
CASES = {
    "thickness 1e308": (_replacing("thickness = 2.0", "thickness = 1e308"),
                        ["geometry.thickness", "1e+308 mm", "plausible range 1e-12..1e4 m"]),
    "E 1e300": (_replacing('preset = "ABS"', 'preset = "ABS"\nE = 1e300'),
                ["material.E", "1e+300 Pa", "plausible range 1e3..1e13 Pa", "check the units (Pa)"]),
    "scale 1e300": (_replacing("thickness = 2.0", "thickness = 2.0\nscale = 1e300"),
                    ["geometry.scale", "plausible range 1e-6..1e6"]),
    "coordinates x1e30 via scale": (_replacing("thickness = 2.0", "thickness = 2.0\nscale = 1e30"),
                                    ["geometry.scale", "1e+30"]),
    "coordinates x1e30 in the mesh": (lambda d, p: _scale_mesh(d / "plate.obj", 1e30),
                                      ["geometry.mesh", "part's size", "plausible range 1e-6..1e4 m"]),
    "force 1e308": (_replacing("force = [0, 0, -5.0]", "force = [0, 0, -1e308]"),
                    ["loads[0].force", "1e+308 N", "plausible range 1e-12..1e12 N"]),
    "E 1e-300": (_replacing('preset = "ABS"', 'preset = "ABS"\nE = 1e-300'),
                 ["material.E", "1e-300 Pa", "plausible range 1e3..1e13 Pa"]),
    "density": (_replacing('preset = "ABS"', 'preset = "ABS"\ndensity = 1e9'),
                ["material.density", "plausible range 0..1e5 kg/m^3"]),
    "yield strength": (_replacing('preset = "ABS"', 'preset = "ABS"\nyield_strength = 1e20'),
                       ["material.yield_strength", "plausible range 1e3..1e12 Pa"]),
    "pressure": (_replacing("force = [0, 0, -5.0]", "pressure = 1e-30"),
                 ["loads[0].pressure", "plausible range 1e-6..1e12 Pa"]),
    "thickness of the part's size": (_replacing("thickness = 2.0", "thickness = 1e-5"),
                                     ["geometry.thickness", "x the part's size", "plausible range 1e-6..1"]),
    "probe far away": (lambda d, p: p.write_text(p.read_text() + '[[probes]]\nname = "far"\npoint = [1e5, 0, 0]\n'),
                       ["probes[0].point", "outside the part's bounding box"]),
}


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


# ------------------------------------------------------------------------------------------------
# Class 3: precise messages -- lengths in the problem's units, the load table named, "must be
# finite", an outlying vertex named as such, a mesh defect's position in the problem's units,
# verify's advice matching what it found.

def _add_outlier(d, p, far=1e6, degenerate=False):
    obj = d / "plate.obj"
    n = sum(1 for ln in obj.read_text().splitlines() if ln.startswith("v "))
    obj.write_text(obj.read_text() + f"v {far} 0 0\n" + (f"f {n + 1} {n + 1} 1\n" if degenerate else ""))


def _add_fin(d, p):
    """A third face on an inner edge of the plate (to a new vertex 5 mm above): a non-manifold edge."""
    obj = d / "plate.obj"
    lines = obj.read_text().splitlines()
    n = sum(1 for ln in lines if ln.startswith("v "))
    faces = [ln.split()[1:4] for ln in lines if ln.startswith("f ")]
    sides = [tuple(sorted((f[i], f[(i + 1) % 3]))) for f in faces for i in range(3)]
    a, b = next(e for e in sides if sides.count(e) == 2)
    obj.write_text(obj.read_text() + f"v 0 0 5\nf {a} {b} {n + 1}\n")


#: (case, edit of the plate problem, key words of the message, words it must not hold)
PRECISE = {
    "selector distance in mm": (
        _replacing('{ extreme = { axis = "x", side = "max", tol = 0.01 } }',
                   '{ plane = { point = [200, 0, 0], normal = [1, 0, 0] }, tol = 0.01 }'),
        ["loads[0] 'tip'", "the nearest vertex is 99.99 mm away"], ["mesh units", " m "]),
    "selector bounding box in mm": (
        _replacing('{ extreme = { axis = "x", side = "max", tol = 0.01 } }',
                   '{ all_of = [{ box = { min = [0, 0, -1], max = [10, 20, 1] } }, '
                   '{ box = { min = [50, 0, -1], max = [60, 20, 1] } }] }'),
        ["loads[0] 'tip'", "bounding box [0, 0, 0] .. [100, 20, 0] mm"], ["mesh units"]),
    "zero total load": (_replacing("force = [0, 0, -5.0]", "force = [0, 0, 0]"),
                        ["loads[0] 'tip'", "zero total load (force = [0, 0, 0] N)", "[[loads]] table"],
                        ["has no load"]),
    "E = inf": (_replacing('preset = "ABS"', 'preset = "ABS"\nE = inf'),
                ["material.E", "must be finite", "1e3..1e13 Pa"], ["positive"]),
    "E = nan": (_replacing('preset = "ABS"', 'preset = "ABS"\nE = nan'),
                ["material.E", "must be finite"], ["positive"]),
    "a key with a newline": (_replacing("thickness = 2.0", 'thickness = 2.0\n"a\\nb" = 1'),
                             ["geometry.a\\nb: unknown key"], []),
    "unused outlying vertex": (lambda d, p: _add_outlier(d, p),
                               ["geometry.mesh 'plate.obj'", "vertex 105", "[1e+06, 0, 0] mm", "outlying vertex",
                                "used by no face", "remove it"], ["no faces left", "part's size"]),
    "outlying vertex of a degenerate face": (lambda d, p: _add_outlier(d, p, 1e30, degenerate=True),
                                             ["vertex 105", "outlying vertex", "only by degenerate faces"],
                                             ["no faces left", "plausible range"]),
    "non-manifold edge in mm": (_add_fin, ["geometry.mesh 'plate.obj'", "1 non-manifold edge (first at (",
                                           ") mm); set [analysis] repair = true"], []),
}


def test_verify_of_an_open_mesh_advises_what_verify_needs(tmp_path, capsys):
    """verify's mesh must be a closed solid: an open one is named with its holes (in mm), and the
    advice is verify's, not a problem file's (no ``kind = "shell"``, no ``repair = true``)."""
    path = plate_problem(tmp_path)
    code = main(["verify", str(path), str(tmp_path / "plate.obj"), "-o", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert err.startswith("error: plate.obj: the part's mesh is not closed: 1 hole bounded by 48 edges "
                          "(first at [0, 0, 0] mm)") and "\n" not in err, err
    assert "close the holes" in err and "kind" not in err and "repair" not in err, err


def test_zero_length_member_in_the_problems_units():
    from stressform.errors import InputError
    from stressform.fem.frame import FrameModel

    nodes = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.1, 0, 0]])
    with pytest.raises(InputError, match=r"member 1 \(nodes 1, 2 at \[100, 0, 0\] mm\) has length 0 mm"):
        FrameModel(nodes, np.array([[0, 1], [1, 2]]), 2e9, 0.3, units="mm")


# ------------------------------------------------------------------------------------------------
# Class 4: nonsense is an error (exit 2), not accepted silently.

NONSENSE = {
    "load only on supported nodes": (
        _replacing('side = "max", tol = 0.01 } }\nforce', 'side = "min", tol = 0.01 } }\nforce'),
        ["loads[0] 'tip'", "supports[0] 'root'", "every displacement and stress would be zero",
         "move the load"]),
    "order 2 on a shell": (_replacing("[geometry]", "[analysis]\norder = 2\n[geometry]"),
                           ["analysis.order", "a shell is analysed by the flat shell element", "remove the key"]),
    "vanishing load": (_replacing("force = [0, 0, -5.0]", "force = [0, 0, -1e-300]"),
                       ["loads[0].force", "|force| 1e-300 N", "plausible range 1e-12..1e12 N"]),
    "thickness 1e32 x the part's size": (_replacing("thickness = 2.0", "thickness = 1.02e34"),
                                         ["geometry.thickness", "1.02e+34 mm", "plausible range"]),
    "thickness 1e-12 x the part's size": (_replacing("thickness = 2.0", "thickness = 1.02e-10"),
                                          ["geometry.thickness", "1.02e-10 mm", "plausible range"]),
}


#: The exit-2 cases of classes 1 (CASES: implausible values), 3 (PRECISE: precise messages) and 4
#: (NONSENSE), by class.
EXIT_2 = {f"{label}: {name}": (*case, ())[:3] for label, table in (("implausible", CASES), ("precise", PRECISE),
                                                                    ("nonsense", NONSENSE))
          for name, case in table.items()}


@pytest.mark.parametrize("case", list(EXIT_2))
def test_bad_input_is_exit_2_with_a_precise_message(tmp_path, capsys, case):
    """``analyze`` of the plate problem after the case's ``edit(folder, path)``: exit 2, one line
    naming plate.toml that holds every one of its words and none of those it must not hold."""
    edit, words, absent = EXIT_2[case]
    path = plate_problem(tmp_path)
    edit(tmp_path, path)
    code = main(["analyze", str(path), "-o", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert err.startswith("error: plate.toml: ") and "\n" not in err, err
    for w in words:
        assert w in err, (w, err)
    for w in absent:
        assert w not in err, (w, err)


def test_examples_does_not_overwrite_edited_files(tmp_path, capsys):
    dest = tmp_path / "ex"
    assert main(["examples", "bracelet", str(dest)]) == 0
    toml = dest / "bracelet.toml"
    shipped = toml.read_bytes()
    assert main(["examples", "bracelet", str(dest)]) == 0          # unchanged copies: nothing to refuse
    capsys.readouterr()
    toml.write_text(toml.read_text() + "\n# my edit\n")
    assert main(["examples", "bracelet", str(dest)]) == 2
    err = capsys.readouterr().err.strip()
    assert "bracelet.toml exists and differs from the shipped example" in err and "--force" in err, err
    assert "\n" not in err and toml.read_text().endswith("# my edit\n")
    assert main(["examples", "bracelet", str(dest), "--force"]) == 0
    assert toml.read_bytes() == shipped


# ------------------------------------------------------------------------------------------------
# Class 5: nothing lost, nothing mixed -- temporary files removed on SIGTERM and at the next run's
# start, one run at a time per output folder (a lock naming its holder).

SRC = str(Path(__file__).resolve().parents[1] / "src")

#: A ``stressform analyze`` that sends itself SIGTERM between a VTU's write and its rename.
TERM_BETWEEN_WRITE_AND_RENAME = r"""
import os, signal, sys
real = os.replace
def replace(a, b):
    if str(b).endswith(".vtu"):
        os.kill(os.getpid(), signal.SIGTERM)
    real(a, b)
os.replace = replace
from stressform.cli import main
sys.exit(main(["analyze", sys.argv[1], "-o", sys.argv[2], "--quiet"]))
"""

#: A ``stressform analyze`` that holds its output folder until its standard input closes.
HOLDS_THE_FOLDER = r"""
import sys
import stressform.workflow.static as static
def analyze(*a, **kw):
    print("holding", flush=True)
    sys.stdin.read()
    raise SystemExit(0)
static.analyze = analyze
from stressform.cli import main
sys.exit(main(["analyze", sys.argv[1], "-o", sys.argv[2], "--quiet"]))
"""


def _child_env():
    return {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}


def test_sigterm_leaves_no_temporary_file(tmp_path):
    path, out = plate_problem(tmp_path), tmp_path / "out"
    r = subprocess.run([sys.executable, "-c", TERM_BETWEEN_WRITE_AND_RENAME, str(path), str(out)],
                       env=_child_env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 128 + 15, r.stderr
    err = r.stderr.strip()
    assert err.startswith("error: interrupted by SIGTERM") and "\n" not in err and "Traceback" not in err, err
    left = sorted(f.name for f in out.iterdir())
    assert not [n for n in left if n.startswith(".")], left      # no .analysis.xxxxxxxx.vtu, no lock
    assert "analysis.vtu" not in left


def test_stale_temporary_files_are_removed_at_the_next_start(tmp_path, capsys):
    path, out = plate_problem(tmp_path), tmp_path / "out"
    out.mkdir()
    for name in (".analysis.k3j_9x2a.vtu", ".result.a1b2c3d4.json"):
        (out / name).write_text("half")
    (out / ".keep.me").write_text("not ours")
    (out / "mine").mkdir()
    (out / "mine" / ".notes.abcd1234.txt").write_text("a folder of the user's: not looked into")
    assert main(["analyze", str(path), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "removed 2 temporary files that an interrupted run left" in err, err
    assert sorted(f.name for f in out.iterdir() if f.name.startswith(".")) == [".keep.me"]
    assert (out / "mine" / ".notes.abcd1234.txt").exists()


def test_second_run_into_a_held_folder_is_exit_2_naming_the_holder(tmp_path, capsys):
    path, out = plate_problem(tmp_path), tmp_path / "out"
    holder = subprocess.Popen([sys.executable, "-c", HOLDS_THE_FOLDER, str(path), str(out)], env=_child_env(),
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "holding", holder.stderr.read()
        code = main(["analyze", str(path), "-o", str(out), "--quiet"])
        err = capsys.readouterr().err.strip()
        assert code == 2, err
        assert f"another stressform run (pid {holder.pid}, started " in err and str(out) in err, err
        assert "give another folder" in err and "\n" not in err, err
    finally:
        holder.communicate("", timeout=60)
    assert holder.returncode == 0
    assert main(["analyze", str(path), "-o", str(out), "--quiet"]) == 0   # released: the folder is free


def test_a_dead_holders_lock_is_taken_over(tmp_path, capsys):
    path, out = plate_problem(tmp_path), tmp_path / "out"
    out.mkdir()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (out / ".stressform.lock").write_text(f"pid={dead.stdout.strip()} started=1700000000.0\n")
    assert main(["analyze", str(path), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"took over the lock of an earlier run that ended without releasing it (pid {dead.stdout.strip()}" in err
    assert not (out / ".stressform.lock").exists()
