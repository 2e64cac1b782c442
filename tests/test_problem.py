"""Problem-file validation: every error class of the core issue gives one line naming the file and
key, and exit code 2 (DESIGN.md, 'Command line')."""

from __future__ import annotations

import numpy as np
import pytest

from stressform.cli import main
from stressform.errors import InputError
from stressform.geometry.primitives import rectangle_mesh
from stressform.materials import PRESETS, preset
from stressform.problem import load_problem

from conftest import write_obj

PLATE = """
[geometry]
mesh = "plate.obj"
kind = "shell"
units = "mm"
thickness = 2.0

[material]
preset = "PLA"

[[supports]]
name = "clamp"
select = { extreme = { axis = "x", side = "min" } }
fix = "all"

[[loads]]
name = "tip"
select = { extreme = { axis = "x", side = "max" } }
force = [0, 0, -10.0]

[[probes]]
name = "tip-mid"
point = [100, 10, 0]
"""


@pytest.fixture
def plate_dir(tmp_path):
    V, F = rectangle_mesh(100.0, 20.0, 20, 4)
    write_obj(tmp_path / "plate.obj", V, F)
    return tmp_path


def run_cli(tmp_path, text, capsys, name="p.toml", extra=()):
    path = tmp_path / name
    path.write_text(text)
    rc = main(["analyze", str(path), "-o", str(tmp_path / "out"), "--quiet", *extra])
    err = capsys.readouterr().err.strip()
    return rc, err


def test_valid_problem_defaults(plate_dir):
    (plate_dir / "p.toml").write_text(PLATE)
    p = load_problem(plate_dir / "p.toml")
    assert p.material.youngs_modulus == PRESETS["PLA"].youngs_modulus
    assert p.solver == "auto" and p.order == 1 and p.repair is False
    assert p.supports[0].dofs == (0, 1, 2, 3, 4, 5)
    assert p.thickness_si == pytest.approx(2e-3)
    assert p.loads[0].case == "default" and p.load_cases == ("default",)


def test_several_load_cases_are_accepted(plate_dir):
    """Loads with different ``case`` keys are separate load cases, in order of first appearance;
    a load without ``case`` is in "default" (several cases were rejected before they existed)."""
    extra = '\n[[loads]]\nname = "{0}"\ncase = "{1}"\nforce = [1.0, 0, 0]\n'
    text = PLATE.replace("force = [0, 0, -10.0]", 'force = [0, 0, -10.0]\ncase = "wind"')
    text += extra.format("a", "snow") + extra.format("b", "wind") + '\n[[loads]]\nname = "c"\nforce = [0, 1.0, 0]\n'
    (plate_dir / "p.toml").write_text(text)
    p = load_problem(plate_dir / "p.toml")
    assert [ld.case for ld in p.loads] == ["wind", "snow", "wind", "default"]
    assert p.load_cases == ("wind", "snow", "default")


def test_presets_of_paper_003_table_1():
    """ABS, Nylon and SLA values as in paper 003 Table 1."""
    assert (preset("ABS").youngs_modulus, preset("ABS").poisson_ratio, preset("ABS").yield_strength) == (3e9, 0.35, 31.5e6)
    assert (preset("nylon").youngs_modulus, preset("Nylon PA12").poisson_ratio) == (1.65e9, 0.35)
    assert (preset("SLA").youngs_modulus, preset("sla resin").poisson_ratio, preset("SLA").yield_strength) == (2.5e9, 0.41, 42e6)
    for name in ("PLA", "PETG", "aluminium 6061", "steel"):
        m = preset(name)
        assert m.youngs_modulus > 0 and -1 < m.poisson_ratio < 0.5 and m.density > 0


def test_titanium_preset_is_annealed_grade_5():
    """Ti-6Al-4V as the ASM Aerospace Specification Metals data sheet gives it (E 113.8 GPa, nu 0.342,
    4430 kg/m^3, yield 880 MPa), under its aliases."""
    for name in ("Ti-6Al-4V", "titanium", "ti64", "Ti6Al4V"):
        m = preset(name)
        assert (m.youngs_modulus, m.poisson_ratio, m.density, m.yield_strength) == (113.8e9, 0.342, 4430.0, 880e6)


BAD_INPUTS = [
    # (edit of PLATE, expected fragment of the message)
    (lambda s: s.replace("[[probes]]", "[[probes]]\ncolour = 1"), "p.toml: probes[0].colour: unknown key"),
    (lambda s: s.replace("thickness = 2.0", "thickness = \"two\""), "p.toml: geometry.thickness: input should be a valid number"),
    (lambda s: s.replace("plate.obj", "missing.obj"), "p.toml: geometry.mesh: file 'missing.obj' not found"),
    (lambda s: s.replace("plate.obj", "garbage.obj"), "garbage.obj"),
    (lambda s: s.replace("thickness = 2.0", ""), "p.toml: geometry.thickness: a shell needs a wall thickness"),
    (lambda s: s.replace('preset = "PLA"', 'preset = "PLA"\nE = -3.0'), "p.toml: material.E: Young's modulus must be positive"),
    (lambda s: s.replace('preset = "PLA"', 'preset = "PLA"\nnu = 0.5'), "p.toml: material.nu: Poisson's ratio must lie in (-1, 0.5)"),
    (lambda s: s.replace('preset = "PLA"', 'preset = "PLA"\nnu = -1.0'), "p.toml: material.nu: Poisson's ratio must lie in (-1, 0.5)"),
    (lambda s: s.replace('side = "max" } }', 'side = "max" } }\ncolor = 2'), "p.toml: loads[0].color: unknown key"),
    (lambda s: s.replace('select = { extreme = { axis = "x", side = "min" } }',
                         'select = { plane = { point = [-5, 0, 0], normal = [1, 0, 0] }, tol = 0.01 }'),
     "p.toml: supports[0] 'clamp': plane selects no vertex (the nearest vertex is 4.99 mm away"),
    (lambda s: s.replace('select = { extreme = { axis = "x", side = "min" } }',
                         'select = { sphere = { center = [0, 0, 50], radius = 1 } }'),
     "p.toml: supports[0] 'clamp': sphere selects no vertex (the nearest vertex is 49 mm away"),
    (lambda s: s.replace('fix = "all"', 'fix = ["x", "w"]'), "p.toml: supports[0].fix: unknown component 'w'"),
    (lambda s: s.replace('force = [0, 0, -10.0]', 'force = [0, -10.0]'), "p.toml: loads[0].force: expected a list of 3 numbers"),
    (lambda s: s.replace('force = [0, 0, -10.0]', 'force = [0, 0, -10.0]\npressure = 3.0'), "give exactly one of force, traction, pressure, gravity"),
    (lambda s: s.replace('kind = "shell"', 'kind = "plate"'), "p.toml: geometry.kind: input should be 'shell' or 'solid'"),
    (lambda s: s.replace('units = "mm"', 'units = "ft"'), "p.toml: geometry.units: input should be"),
    (lambda s: s.replace('select = { extreme = { axis = "x", side = "min" } }', 'select = { group = "left" }'),
     "p.toml: supports[0] 'clamp': group 'left': no such group in the mesh"),
    (lambda s: s.replace('preset = "PLA"', 'preset = "unobtainium"'), "p.toml: material.preset: unknown preset 'unobtainium'"),
    (lambda s: s + "\n[geometry2]\n", "p.toml: geometry2: unknown key"),
    (lambda s: s.replace("[geometry]", "[geometry"), "p.toml: not valid TOML"),
    (lambda s: s.replace("force = [0, 0, -10.0]", 'force = [0, 0, -10.0]\ncase = ""'),
     "p.toml: loads[0].case: expected a non-empty case name"),
    (lambda s: s.replace("force = [0, 0, -10.0]", "force = [0, 0, -10.0]\ncase = 2"),
     "p.toml: loads[0].case: input should be a valid string"),
]


@pytest.mark.parametrize("edit,message", BAD_INPUTS)
def test_bad_input_exit_2(plate_dir, capsys, edit, message):
    (plate_dir / "garbage.obj").write_text("this is not\x00 an obj file\nv 1 2\nf 1 2 3 4 5\n")
    rc, err = run_cli(plate_dir, edit(PLATE), capsys)
    assert rc == 2, err
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err
    assert message in err, err


def test_missing_units_exit_2(plate_dir, capsys):
    """A problem without geometry.units is exit 2 with one line naming the file and the choices (it
    used to be read silently as metres)."""
    rc, err = run_cli(plate_dir, PLATE.replace('units = "mm"\n', ""), capsys)
    assert rc == 2, err
    assert err == "error: p.toml: geometry.units is required: m | cm | mm | in", err


def test_non_manifold_shell_is_named(tmp_path, capsys):
    """Three triangles on one edge: the error says where, and repair = true splits it."""
    V = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0], [0.5, 0, 1.0], [0.2, 0.5, 0.0]], float)
    F = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    write_obj(tmp_path / "plate.obj", V, F)
    rc, err = run_cli(tmp_path, PLATE, capsys)
    assert rc == 2 and "non-manifold edge" in err and "repair = true" in err, err


def test_free_rigid_motion_exit_3(plate_dir, capsys):
    """Only a pin at one vertex: the plate can rotate about it -> exit 3 naming the motion."""
    text = PLATE.replace('select = { extreme = { axis = "x", side = "min" } }', 'select = { point = [0, 0, 0] }')
    text = text.replace('fix = "all"', 'fix = "pin"')
    rc, err = run_cli(plate_dir, text, capsys)
    assert rc == 3, err
    assert "free rotation about" in err and "add supports" in err, err


def test_unknown_selector_kind(plate_dir, capsys):
    rc, err = run_cli(plate_dir, PLATE.replace("extreme = {", "extremum = {", 1), capsys)
    assert rc == 2 and "supports[0].select: unknown selector key 'extremum'" in err, err


@pytest.mark.parametrize("content, words", [
    (bytes(range(128, 256)) * 3, ("not UTF-8 text", "byte 0")),                 # binary garbage
    (b"\xef\xbb\xbf" + b"[geometry\n", ("not valid TOML",)),                      # a BOM is skipped, TOML checked
])
def test_a_problem_file_that_is_not_toml_text_exits_2(tmp_path, capsys, content, words):
    """Issue 23, classes 1 and 3: binary garbage was exit 1 (a UnicodeDecodeError); a UTF-8
    byte-order mark gave "Invalid statement" at line 1."""
    path = tmp_path / "p.toml"
    path.write_bytes(content)
    rc = main(["analyze", str(path), "-o", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "p.toml" in err
    assert all(w in err for w in words), err


def test_a_problem_file_with_a_byte_order_mark_loads(plate_dir):
    (plate_dir / "bom.toml").write_bytes(b"\xef\xbb\xbf" + PLATE.encode())
    assert load_problem(plate_dir / "bom.toml").kind == load_problem_text(plate_dir, PLATE).kind


def load_problem_text(folder, text):
    (folder / "plain.toml").write_text(text)
    return load_problem(folder / "plain.toml")


def test_a_folder_given_as_the_problem_file_exits_2(tmp_path, capsys):
    (tmp_path / "p.toml").mkdir()
    assert main(["analyze", str(tmp_path / "p.toml"), "--quiet"]) == 2
    assert "is a folder" in capsys.readouterr().err
