"""The ``[optimize]`` option models (stressform.options): the defaults each method had before the
models (the dataclasses of commit c1a197e), the one-line errors at problem load (exit 2, naming
``optimize.<key>`` and the file), and the docs/methods option tables generated from the models."""

from __future__ import annotations

import doctest
import importlib.util
from pathlib import Path

import pytest

import stressform.options
import stressform.options.common
from stressform.cli import main
from stressform.errors import InputError
from stressform.methods.options import method_options
from stressform.options import OPTION_MODELS, EngraveOptions, TrussOptions, parse_optimize
from stressform.options.common import dotted, key_path
from stressform.problem import load_problem

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "src" / "stressform" / "examples"

#: The defaults of the option dataclasses before the models (methods/<m>/options.py at c1a197e).
OLD_DEFAULTS = {
    "thickness": dict(max_stress=None, safety_factor=1.0, min_thickness=None, max_thickness=None, patches=None,
                      mode="patches", smoothness=None, alternate=True, max_iterations=60, tolerance=1e-3,
                      transition_rings=1, crease_angle=40.0, exact_constraints=16, aggregate_clusters=16,
                      aggregation_p=12.0, direct_limit=1500, verify=True,
                      correction_rounds=4,    # issue 22: new, the correction loop's rounds
                      fair_creases=False,     # issue 22: new, off (the mid-surface as given)
                      relieve_bounds=True,    # issue 25: new, on (exit 3 before where a concavity capped t_max)
                      smooth_mma=True),       # issue 25: new, on (MMA phases ignored eq. 13's rows before)
    "reinforce": dict(max_stress=None, safety_factor=1.0, cell_size=None, field="optimal", field_thickness=None,
                      max_height=None, min_height=None, min_width=None, shell_thickness=None, volume_model="exact",
                      diagonal="short", max_iterations=30, tolerance=1e-3, verify=True,
                      correction_rounds=4,    # issue 22: new, the correction loop's rounds
                      rib_side="both",        # issue 23: new, ribs centred as before
                      step_size=1.0, iterations=None,   # issue 24: new, the undamped loop as before
                      field_max_triangles=10_000),  # issue 24: new; above it the field is solved on a
                                                    # coarsened mesh (before: always the full mesh)
    "engrave": dict(pattern="regular", dual=False, cells=40, volume_fraction=0.8, outline=None, n_ellipsoids=1, p=4.0,
                    orientation="free", ratio=3, resolution=None, element="incompatible", eta=None, min_feature=None,
                    max_iterations=120, tolerance=1e-4, seed=0, verify=True, protect=True, initial_size=None,
                    # issue 25 items 3-4: new, absent (the typed outline, Lloyd's layout, no mirror) and
                    # the B-spline order xi = 3 the irregular patterns always had
                    pattern_file=None, bspline_order=3, direction=None, direction_file=None, centers=None,
                    symmetry=None),
    "truss": dict(resolution=8.0, regularity=1.0, field="stress", radius=None, volume_fraction=0.1,
                  skin=None, min_radius=None, max_radius=None, feature_angle=30.0, edge_length=None, max_volume=None,
                  max_stress=None, frame_rounds=30, segments=12, baseline=True, phase_search=8,
                  verify=True,
                  sizing=None, safety_factor=1.5,    # issue 26: "auto" (stress where a limit is known), SF 1.5
                  correction_rounds=4,               # issue 22 for trusses: new, the correction loop's rounds
                  keep_inside=False),                # issue 26 item 5: new, off until measured
}

#: A small problem of each method on a shipped mesh (only its existence is checked at load).
MESHES = {"thickness": ("bracelet.obj", "shell"), "reinforce": ("shelf.obj", "shell"),
          "engrave": ("engrave-plate.obj", "shell"), "truss": ("truss-bar.vtu", "solid")}


def problem_text(method: str, extra: str = "") -> str:
    mesh, kind = MESHES[method]
    thickness = "thickness = 2.0\n" if kind == "shell" else ""
    return (f'[geometry]\nmesh = "{(EXAMPLES / mesh).as_posix()}"\nkind = "{kind}"\nunits = "mm"\n{thickness}'
            f'\n[material]\npreset = "PLA"\n\n[[supports]]\nselect = "all"\nfix = "pin"\n\n'
            f'[[loads]]\nselect = "all"\nforce = [0, 0, -1.0]\n\n[optimize]\nmethod = "{method}"\n{extra}')


def write_problem(tmp_path: Path, method: str, extra: str = "") -> Path:
    path = tmp_path / "p.toml"
    path.write_text(problem_text(method, extra))
    return path


def load_error(tmp_path: Path, method: str, extra: str) -> str:
    with pytest.raises(InputError) as err:
        load_problem(write_problem(tmp_path, method, extra))
    assert err.value.exit_code == 2
    return str(err.value)


@pytest.mark.parametrize("method", list(OLD_DEFAULTS))
def test_defaults_are_the_old_defaults(tmp_path, method):
    """Every attribute the pipelines read has its old default and type, in the model and after load."""
    loaded = load_problem(write_problem(tmp_path, method)).options
    for opts in (OPTION_MODELS[method](), loaded):
        assert isinstance(opts, OPTION_MODELS[method]) and opts.method == method
        for key, value in OLD_DEFAULTS[method].items():
            got = getattr(opts, key)
            assert got == value and type(got) is type(value), f"{method}.{key}: {got!r} != {value!r}"
    fields = set(OPTION_MODELS[method].model_fields) - {"method"}
    if method == "engrave":
        fields = fields - {"superellipsoid"} | {"n_ellipsoids", "p"}
    assert fields == set(OLD_DEFAULTS[method]), "an option was added or lost: state its old default above"


def test_no_optimize_table_gives_no_options():
    problem = load_problem(EXAMPLES / "scordelis-lo.toml")
    assert problem.optimize is None and problem.options is None


def test_every_shipped_example_loads_its_model():
    examples = sorted(EXAMPLES.glob("*.toml"))
    assert len(examples) >= 20
    for path in examples:
        problem = load_problem(path)
        if problem.optimize is not None:
            assert isinstance(problem.options, OPTION_MODELS[problem.optimize["method"]]), path.name
            assert problem.options.model_dump(exclude_unset=True).keys() <= problem.optimize.keys()


def test_values_are_converted_as_the_pipelines_expect(tmp_path):
    """"auto" -> None, integers -> floats for numbers, "none" or 0 -> no skin, the outline -> a
    tuple of (x, y) float pairs, the superellipsoid table -> n_ellipsoids and p."""
    t = parse_optimize({"method": "truss", "resolution": 6, "radius": "auto", "skin": 0}, "p.toml")
    assert t.resolution == 6.0 and type(t.resolution) is float and t.radius is None and t.skin is None
    assert parse_optimize({"method": "truss", "skin": "none"}, "p.toml").skin is None
    assert parse_optimize({"method": "truss", "skin": 2}, "p.toml").skin == 2.0
    e = load_problem(write_problem(tmp_path, "engrave", 'pattern = "custom"\noutline = [[0, 0], [2, 0], [1, 1.5]]\n'
                                   'dual = true\n')).options
    assert e.outline == ((0.0, 0.0), (2.0, 0.0), (1.0, 1.5)) and e.dual is True
    e = parse_optimize({"method": "engrave", "superellipsoid": {"n": 2, "p": 6}}, "p.toml")
    assert (e.n_ellipsoids, e.p, type(e.p)) == (2, 6.0, float)
    r = parse_optimize({"method": "reinforce", "min_height": 0, "shell_thickness": 0}, "p.toml")
    assert r.min_height == 0.0 and r.shell_thickness == 0.0     # the same as "auto" in the pipeline
    with pytest.raises(Exception):
        t.resolution = 3.0                                         # frozen


# (method, extra [optimize] lines, the whole message after "p.toml: ")
BAD = [
    # unknown keys
    ("thickness", "speed = 3", "optimize.speed: unknown option of method 'thickness' (known: aggregate_clusters, "
     "aggregation_p, alternate, correction_rounds, crease_angle, direct_limit, exact_constraints, fair_creases, max_iterations, max_stress, "
     "max_thickness, min_thickness, mode, patches, relieve_bounds, safety_factor, smooth_mma, smoothness, tolerance, "
     "transition_rings, verify)"),
    ("reinforce", "ribs = 3", "optimize.ribs: unknown option of method 'reinforce' (known: cell_size, correction_rounds, "
     "diagonal, field, field_max_triangles, field_thickness, iterations, max_height, max_iterations, max_stress, "
     "min_height, min_width, rib_side, safety_factor, shell_thickness, step_size, tolerance, verify, volume_model)"),
    ("engrave", "cell_count = 3", "optimize.cell_count: unknown option of method 'engrave' (known: bspline_order, "
     "cells, centers, direction, direction_file, dual, "
     "element, eta, initial_size, max_iterations, min_feature, orientation, outline, pattern, pattern_file, protect, "
     "ratio, resolution, seed, superellipsoid, symmetry, tolerance, verify, volume_fraction)"),
    ("truss", "resolutoin = 8", "optimize.resolutoin: unknown option of method 'truss' (known: baseline, correction_rounds, "
     "edge_length, "
     "feature_angle, field, frame_rounds, keep_inside, max_radius, max_stress, max_volume, min_radius, phase_search, radius, "
     "regularity, resolution, safety_factor, segments, sizing, skin, verify, volume_fraction)"),
    ("engrave", "superellipsoid = { n = 2, q = 3 }", "optimize.superellipsoid.q: unknown key (known: n, p)"),
    # wrong types
    ("thickness", 'max_stress = "abc"', "optimize.max_stress: expected a number > 0 or \"auto\", got 'abc'"),
    ("thickness", 'mode = "voxel"', "optimize.mode: expected one of \"patches\", \"vertex\", got 'voxel'"),
    ("reinforce", "field = 3", "optimize.field: expected one of \"optimal\", \"stress\", \"curvature\", "
     "\"rotated45\", got 3"),
    ("reinforce", 'verify = "yes"', "optimize.verify: expected true or false, got 'yes'"),
    ("engrave", 'dual = "yes"', "optimize.dual: expected true or false, got 'yes'"),
    ("engrave", "superellipsoid = 3", "optimize.superellipsoid: expected a table { n = ..., p = ... }, got 3"),
    ("engrave", 'superellipsoid = { p = "round" }', "optimize.superellipsoid.p: expected a number in (1, 32], "
     "got 'round'"),
    ("engrave", 'pattern = "custom"\noutline = [[0, 0], [1, 0], [0, "a"]]',
     "optimize.outline[2]: expected [x, y] (two finite numbers), got [0, 'a']"),
    ("engrave", 'pattern = "custom"\noutline = [[0, 0], [1, 0]]',
     "optimize.outline: expected a list of at least 3 [x, y] points, got [[0, 0], [1, 0]]"),
    ("truss", 'sizing = "heavy"', "optimize.sizing: expected one of \"uniform\", \"stress\", \"compliance\" "
     "or \"auto\", got 'heavy'"),
    ("truss", 'skin = "thin"', "optimize.skin: expected a number > 0 or \"none\" or 0, got 'thin'"),
    ("truss", "resolution = 3.0e400", "optimize.resolution: expected a number > 0, got inf"),
    # out of range
    ("thickness", "tolerance = 2.0", "optimize.tolerance: expected a number in (0, 1), got 2.0"),
    ("thickness", "patches = 0", "optimize.patches: expected an integer >= 1 or \"auto\", got 0"),
    ("thickness", "crease_angle = 190", "optimize.crease_angle: expected a number in (0, 180], got 190"),
    ("reinforce", "cell_size = -1", "optimize.cell_size: expected a number > 0 or \"auto\", got -1"),
    ("engrave", "volume_fraction = 1.2", "optimize.volume_fraction: expected a number in (0, 1), got 1.2"),
    ("engrave", "ratio = 5", "optimize.ratio: expected one of 2, 3, 4, got 5"),
    ("engrave", "superellipsoid = { n = 9 }", "optimize.superellipsoid.n: expected an integer in [1, 8], got 9"),
    ("engrave", "initial_size = 1.5", "optimize.initial_size: expected a number in [0, 1] or \"auto\", got 1.5"),
    ("truss", "feature_angle = 200", "optimize.feature_angle: expected a number in (0, 180], got 200"),
    ("truss", "volume_fraction = 1.5", "optimize.volume_fraction: expected a number in (0, 1), got 1.5"),
    # a bool or a float where an integer goes
    ("thickness", "max_iterations = true", "optimize.max_iterations: expected an integer >= 1, got True"),
    ("reinforce", "max_iterations = 3.0", "optimize.max_iterations: expected an integer >= 1, got 3.0"),
    ("engrave", "cells = true", "optimize.cells: expected an integer >= 2, got True"),
    ("engrave", "ratio = true", "optimize.ratio: expected one of 2, 3, 4, got True"),
    ("engrave", "superellipsoid = { n = true }", "optimize.superellipsoid.n: expected an integer in [1, 8], got True"),
    ("truss", "segments = false", "optimize.segments: expected an integer >= 3, got False"),
    # contradictions between keys (the messages of the old parse_options)
    ("thickness", "min_thickness = 2.0\nmax_thickness = 1.0",
     "optimize.min_thickness (2.0) must be below optimize.max_thickness (1.0)"),
    ("reinforce", "min_height = 3\nmax_height = 2", "optimize.min_height (3.0) must be below optimize.max_height (2.0)"),
    ("engrave", 'pattern = "custom"', "optimize.outline: a custom pattern needs an outline, a list of [x, y] points, "
     "or a pattern_file (.svg or .png)"),
    ("engrave", 'pattern = "custom"\noutline = [[0, 0], [1, 0], [0, 1]]\npattern_file = "a.svg"',
     "optimize.pattern_file: give either outline or pattern_file, not both"),
    ("engrave", 'pattern_file = "a.svg"', "optimize.pattern_file: only a custom pattern (pattern = \"custom\") reads a drawing"),
    ("engrave", "bspline_order = 4", "optimize.bspline_order: only irregular patterns are B-splines"),
    ("engrave", 'pattern = "irregular"\nbspline_order = 9', "optimize.bspline_order: expected an integer in [2, 8], got 9"),
    ("engrave", 'orientation = "user"', "optimize.orientation: \"user\" needs exactly one of direction = [x, y, z] or "
     "direction_file"),
    ("engrave", "direction = [1, 0, 0]", "optimize.direction: a user direction needs orientation = \"user\""),
    ("engrave", 'orientation = "user"\ndirection = [0, 0, 0]', "optimize.direction: the direction is zero; give [x, y, z] "
     "not all 0"),
    ("engrave", "cells = 3\ncenters = [[0, 0, 0], [1, 0, 0]]", "optimize.cells: 3 cells but 2 centers; remove cells "
     "(the centers set it)"),
    ("engrave", "symmetry = { point = [0, 0, 0], normal = [0, 0, 0] }",
     "optimize.symmetry.normal: the plane's normal is zero; give a direction"),
    ("engrave", "outline = [[0, 0], [1, 0], [0, 1]]",
     "optimize.outline: only a custom pattern (pattern = \"custom\") has an outline"),
    ("engrave", 'pattern = "irregular"\nsuperellipsoid = { n = 2 }',
     "optimize.superellipsoid: only regular patterns are super-ellipsoids"),
    ("engrave", 'pattern = "irregular"\norientation = "field"', "optimize.orientation: irregular patterns follow "
     "their Voronoi cell and have no rotation; remove orientation"),
    ("truss", "edge_length = 2.0\nmax_volume = 1.0",
     "optimize.max_volume: give either edge_length or max_volume for the tet mesh, not both"),
    ("truss", "radius = 1.0\nvolume_fraction = 0.2", "optimize.radius: a fixed radius sets the volume; remove "
     "volume_fraction or use radius = \"auto\""),
    ("truss", 'radius = 1.0\nsizing = "stress"', "optimize.radius: a fixed radius needs sizing = \"uniform\" "
     "(got 'stress'); use volume_fraction for the budget"),
    ("truss", "min_radius = 2.0\nmax_radius = 1.0", "optimize.min_radius (2.0) must not exceed optimize.max_radius (1.0)"),
]


@pytest.mark.parametrize("method, extra, message", BAD)
def test_bad_option_is_one_line_at_load(tmp_path, method, extra, message):
    assert load_error(tmp_path, method, extra) == "p.toml: " + message


@pytest.mark.parametrize("method", ["magic", None])
def test_unknown_or_missing_method(tmp_path, method):
    text = problem_text("thickness").replace('method = "thickness"\n', "" if method is None else f'method = "{method}"\n')
    path = tmp_path / "p.toml"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        load_problem(path)
    assert str(err.value) == ("p.toml: optimize.method: expected one of thickness, reinforce, engrave, truss, "
                              f"got {method!r}")


@pytest.mark.parametrize("command", ["analyze", "run"])
def test_cli_exits_2_with_one_line(tmp_path, capsys, command):
    """Options are checked when the file is read, so `analyze` refuses a bad [optimize] too."""
    path = write_problem(tmp_path, "truss", "frame_rounds = 0")
    assert main([command, str(path), "-o", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "error: p.toml: optimize.frame_rounds: expected an integer >= 1, got 0"
    assert not (tmp_path / "out").exists()


def test_key_path_keeps_keys_named_like_types():
    """pydantic puts union-member tags into error locations; only those go, not keys that start
    like a type name (the old formatter dropped 'stress...', 'interval', 'string', 'floating')."""
    assert key_path(("supports", 0, "fix", "list[str]", 0)) == ("supports", 0, "fix", 0)
    assert key_path(("supports", 0, "fix", "str")) == ("supports", 0, "fix")
    assert key_path(("max_stress", "float")) == ("max_stress",)
    assert key_path(("x", "literal['auto']")) == ("x",)
    assert key_path(("x", "function-after[_finite_number(), float]")) == ("x",)
    assert key_path(("stress", "interval", "string", "floating", "integer")) == (
        "stress", "interval", "string", "floating", "integer")
    assert key_path(("geometry", "int"), keep_last=True) == ("geometry", "int")
    assert dotted(("loads", 0, "force")) == "loads[0].force"
    assert dotted(("engrave", "superellipsoid", "p")) == "engrave.superellipsoid.p"


@pytest.mark.parametrize("section, key", [("geometry", "intensity"), ("material", "strength"),
                                          ("material", "floatness"), ("geometry", "int")])
def test_problem_keys_named_like_types_are_named(tmp_path, section, key):
    text = problem_text("thickness").replace(f"[{section}]\n", f"[{section}]\n{key} = 1\n")
    path = tmp_path / "p.toml"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        load_problem(path)
    assert str(err.value).startswith(f"p.toml: {section}.{key}: unknown key"), str(err.value)


def test_method_options_of_another_method(tmp_path):
    problem = load_problem(write_problem(tmp_path, "thickness"))
    with pytest.raises(InputError, match=r"p\.toml: optimize\.method: this step runs method 'truss', but the "
                                         r"problem's \[optimize\] is for 'thickness'"):
        method_options(problem, TrussOptions)
    assert method_options(load_problem(EXAMPLES / "scordelis-lo.toml"), EngraveOptions) == EngraveOptions()


def _generator():
    spec = importlib.util.spec_from_file_location("gen_option_docs", REPO / "scripts" / "gen_option_docs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_docs_tables_are_generated_from_the_models(tmp_path, capsys):
    """docs/methods/<method>.md holds exactly options_markdown(method) between its markers; after
    a change to a model, `python scripts/gen_option_docs.py` rewrites them."""
    gen = _generator()
    assert gen.main(["--check"]) == 0, capsys.readouterr().err
    for method in OPTION_MODELS:
        text = (gen.DOCS / f"{method}.md").read_text(encoding="utf-8")
        assert text.count(gen.BEGIN) == 1 and text.count(gen.END) == 1
        for key in set(OPTION_MODELS[method].model_fields) - {"method"}:
            assert f"| `{key}` |" in text, f"{method}.md lacks {key}"
    # a stale copy is reported in check mode and rewritten otherwise; the prose around stays
    for method in OPTION_MODELS:
        (tmp_path / f"{method}.md").write_text((gen.DOCS / f"{method}.md").read_text(encoding="utf-8"))
    stale = tmp_path / "truss.md"
    stale.write_text(stale.read_text().replace("| `segments` | `12` |", "| `segments` | `10` |"))
    assert gen.main(["--check"], docs=tmp_path) == 1
    assert "truss.md: option table out of date" in capsys.readouterr().err
    assert gen.main([], docs=tmp_path) == 0
    assert stale.read_text() == (gen.DOCS / "truss.md").read_text()
    with pytest.raises(ValueError, match="no <!-- options:begin -->"):
        gen.render("no markers here", "truss")


@pytest.mark.parametrize("module", [stressform.options, stressform.options.common])
def test_doctests(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0 and result.attempted >= 2
