"""Several load cases (the ``case`` key of a load, docs/problem-file.md 'Load cases'): each case
solved with one factorization equals a separate single-case analysis, the top-level metrics are the
envelope, and result.json / analysis.vtu carry the cases."""

from __future__ import annotations

import copy
import json

import meshio
import numpy as np
import pytest

from stressform.analysis import analyze, build_model, load_cases, load_vector
from stressform.cli import main
from stressform.errors import InputError
from stressform.geometry.primitives import box_tet_mesh, rectangle_mesh
from stressform.problem import parse_problem

from conftest import write_obj

#: A separate analysis and a column of the multi-case solve factorize the same matrix; PARDISO's
#: multi-right-hand-side solve rounds differently from its single one, at the level of the solve's
#: own residual: measured 2.3e-12 (the 12 x 3 plate) and 1.9e-12 (the bar) with 1, 2 or 8 threads
#: (SuperLU gives identical columns). A finer 20 x 4 plate reached 1e-11, hence the coarse plate.
SAME_SOLVE_RTOL = 1e-10


def _plate(tmp_path) -> dict:
    """A 100 x 20 mm PLA plate (shell, t = 2 mm) clamped at x = 0, with two load cases: 'bend'
    (a vertical pressure and a tip force, which act together) and 'pull' (an in-plane tip force)."""
    V, F = rectangle_mesh(100.0, 20.0, 12, 3)
    write_obj(tmp_path / "plate.obj", V, F)
    tip = {"extreme": {"axis": "x", "side": "max"}}
    return {
        "geometry": {"mesh": "plate.obj", "kind": "shell", "units": "mm", "thickness": 2.0},
        "material": {"preset": "PLA"},
        "supports": [{"name": "clamp", "select": {"extreme": {"axis": "x", "side": "min"}}, "fix": "all"}],
        "loads": [
            {"name": "snow", "case": "bend", "select": "all", "pressure": 200.0},
            {"name": "pull", "case": "pull", "select": tip, "force": [50.0, 5.0, 0.0]},
            {"name": "tip", "case": "bend", "select": tip, "force": [0.0, 0.0, -0.5]},
        ],
        "probes": [{"name": "tip-mid", "point": [100.0, 10.0, 0.0]}],
    }


def _only(data: dict, case: str) -> dict:
    """The same problem with only the loads of ``case``."""
    out = copy.deepcopy(data)
    out["loads"] = [ld for ld in out["loads"] if ld.get("case", "default") == case]
    return out


def _rel(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b))


def _check_cases_against_single(tmp_path, data: dict, names: tuple):
    """Each case of ``data`` equals its own single-case analysis; the envelope is as documented.
    Returns the multi-case Analysis."""
    problem = parse_problem(data, tmp_path / "multi.toml")
    assert problem.load_cases == names
    a = analyze(problem)
    assert tuple(a.cases) == names
    singles = {c: analyze(parse_problem(_only(data, c), tmp_path / f"{c}.toml")) for c in names}
    for c, s in singles.items():
        case = a.cases[c]
        assert _rel(case["u"], s.u) < SAME_SOLVE_RTOL, c
        assert np.array_equal(case["f"], s.f), c
        for key in ("compliance", "max_displacement", "max_von_mises"):
            assert case["metrics"][key] == pytest.approx(s.metrics[key], rel=SAME_SOLVE_RTOL), (c, key)
        assert _rel(case["element_von_mises"], s.element_von_mises) < SAME_SOLVE_RTOL, c
        for name, r in s.reactions.items():
            assert np.allclose(case["reactions"][name], r, rtol=1e-8, atol=1e-9 * np.abs(s.f).sum()), (c, name)
    m = a.metrics
    assert m["max_von_mises"] == pytest.approx(max(s.metrics["max_von_mises"] for s in singles.values()),
                                               rel=SAME_SOLVE_RTOL)
    assert m["max_displacement"] == pytest.approx(max(s.metrics["max_displacement"] for s in singles.values()),
                                                  rel=SAME_SOLVE_RTOL)
    assert m["compliance"] == pytest.approx(sum(s.metrics["compliance"] for s in singles.values()),
                                            rel=SAME_SOLVE_RTOL)
    first = singles[names[0]]
    assert m["volume"] == first.metrics["volume"] and m["mass"] == first.metrics["mass"]
    assert m["safety_factor"] == pytest.approx(problem.material.yield_strength / m["max_von_mises"], rel=1e-12)
    envelope = np.max([s.element_von_mises for s in singles.values()], axis=0)
    assert _rel(a.element_von_mises, envelope) < SAME_SOLVE_RTOL
    assert _rel(a.fields["cell"]["von_mises"], envelope) < SAME_SOLVE_RTOL
    # u, f, reactions and probes at the top level are the first case's
    assert a.u is a.cases[names[0]]["u"] and a.f is a.cases[names[0]]["f"]
    assert a.reactions is a.cases[names[0]]["reactions"] and a.probes is a.cases[names[0]]["probes"]
    for c in names:
        assert _rel(a.fields["point"][f"displacement_{c}"], singles[c].fields["point"]["displacement"]) < SAME_SOLVE_RTOL
        assert f"von_mises_{c}" in a.fields["point"] and f"von_mises_{c}" in a.fields["cell"]
    return a


def test_shell_cases_equal_separate_analyses(tmp_path):
    """Bending and membrane cases of a clamped plate: each case = its single-case analysis to
    1e-10, envelope max_von_mises / max_displacement = the larger, compliance = the sum."""
    a = _check_cases_against_single(tmp_path, _plate(tmp_path), ("bend", "pull"))
    # a true envelope: each case is the most stressed one in some elements (measured 64% / 36%)
    for c in ("bend", "pull"):
        assert 0.2 < np.mean(a.cases[c]["element_von_mises"] == a.element_von_mises) < 0.8, c


def test_solid_cases_equal_separate_analyses(tmp_path):
    """The same check on P1 tetrahedra: a cantilever bar under a downward and a sideways tip load."""
    pts, tets = box_tet_mesh((10.0, 1.0, 1.0), (10, 2, 2))
    meshio.write(tmp_path / "bar.vtu", meshio.Mesh(pts, [("tetra", tets)]))
    tip = {"extreme": {"axis": "x", "side": "max"}}
    data = {
        "geometry": {"mesh": "bar.vtu", "kind": "solid", "units": "m"},
        "material": {"E": 2.0e11, "nu": 0.3, "density": 7850.0, "yield_strength": 250e6},
        "supports": [{"name": "wall", "select": {"extreme": {"axis": "x", "side": "min"}}, "fix": "pin"}],
        "loads": [{"name": "down", "case": "down", "select": tip, "force": [0, 0, -1000.0]},
                  {"name": "side", "case": "side", "select": tip, "force": [0, 2000.0, 0]}],
    }
    _check_cases_against_single(tmp_path, data, ("down", "side"))


def test_load_cases_sum_to_load_vector(tmp_path):
    """load_cases: one vector per case in order of first appearance, each the sum of its loads;
    together they are load_vector."""
    problem = parse_problem(_plate(tmp_path), tmp_path / "p.toml")
    assert [ld.case for ld in problem.loads] == ["bend", "pull", "bend"]
    model = build_model(problem)
    cases = load_cases(problem, model, [])
    assert list(cases) == ["bend", "pull"]
    assert all(v.shape == (model.ndof,) for v in cases.values())
    assert np.allclose(cases["bend"] + cases["pull"], load_vector(problem, model, []), rtol=0, atol=1e-15)
    fz = cases["pull"].reshape(-1, 6)[:, :3].sum(axis=0)
    assert np.allclose(fz, [50.0, 5.0, 0.0], rtol=1e-12)


def test_single_named_case_is_the_default_case(tmp_path):
    """One case, named or not, gives the same analysis (bit for bit) and an Analysis.cases with it."""
    data = _only(_plate(tmp_path), "bend")
    named = analyze(parse_problem(data, tmp_path / "named.toml"))
    for ld in data["loads"]:
        del ld["case"]
    plain = parse_problem(data, tmp_path / "plain.toml")
    assert plain.load_cases == ("default",)
    unnamed = analyze(plain)
    assert list(named.cases) == ["bend"] and list(unnamed.cases) == ["default"]
    assert np.array_equal(named.u, unnamed.u) and named.metrics == unnamed.metrics
    assert not any(k.endswith(("_bend", "_default")) for kind in ("point", "cell") for k in unnamed.fields[kind])


def _toml_value(v) -> str:
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, bool):
        return "true" if v else "false"
    return json.dumps(v)  # strings and numbers: JSON's spelling is valid TOML here


def _toml(data: dict) -> str:
    """A problem dict as a TOML file: tables and arrays of tables, inline values below them."""
    lines = []
    for key, value in data.items():
        for table in (value if isinstance(value, list) else [value]):
            lines.append(f"[[{key}]]" if isinstance(value, list) else f"[{key}]")
            lines += [f"{k} = {_toml_value(x)}" for k, x in table.items()]
    return "\n".join(lines) + "\n"


def _cli(tmp_path, data: dict, capsys, name: str = "p.toml"):
    path = tmp_path / name
    path.write_text(_toml(data))
    out = tmp_path / f"out-{path.stem}"
    rc = main(["analyze", str(path), "-o", str(out), "--quiet"])
    return rc, capsys.readouterr().err.strip(), out


def test_result_json_and_vtu_carry_the_cases(tmp_path, capsys):
    """result.json: top-level metrics = the envelope, "cases" names both with their own metrics,
    reactions, probes and loads_total; analysis.vtu has the per-case fields."""
    rc, err, out = _cli(tmp_path, _plate(tmp_path), capsys)
    assert rc == 0, err
    result = json.loads((out / "result.json").read_text())
    assert list(result["cases"]) == ["bend", "pull"]
    for case in result["cases"].values():
        assert set(case) == {"metrics", "reactions", "probes", "loads_total"}
        # each case's own figures; the regular maximum is the envelope's (result["metrics"])
        assert set(case["metrics"]) == set(result["metrics"]) - {"max_von_mises_regular", "safety_factor_regular",
                                                                   "regular_zone_radius"}
        assert set(case["probes"]["tip-mid"]) == {"point", "node", "displacement"}
        # each case is in equilibrium with its own supports
        assert np.allclose(np.add(case["reactions"]["clamp"], case["loads_total"]), 0,
                           atol=1e-8 * np.abs(case["loads_total"]).sum())
    bend, pull = result["cases"]["bend"]["metrics"], result["cases"]["pull"]["metrics"]
    m = result["metrics"]
    assert m["max_von_mises"] == max(bend["max_von_mises"], pull["max_von_mises"])
    assert m["compliance"] == pytest.approx(bend["compliance"] + pull["compliance"], rel=1e-14)
    assert result["cases"]["pull"]["loads_total"] == pytest.approx([50.0, 5.0, 0.0], rel=1e-12)
    assert result["loads_total"] == result["cases"]["bend"]["loads_total"]
    assert result["probes"] == result["cases"]["bend"]["probes"]
    vtu = meshio.read(out / "analysis.vtu")
    for c in ("bend", "pull"):
        assert f"displacement_{c}" in vtu.point_data and f"von_mises_{c}" in vtu.point_data
        assert f"von_mises_{c}" in vtu.cell_data
    vm = vtu.cell_data["von_mises"][0]
    assert np.allclose(vm, np.maximum(vtu.cell_data["von_mises_bend"][0], vtu.cell_data["von_mises_pull"][0]),
                       rtol=1e-12, atol=0)


def test_single_case_result_has_no_cases(tmp_path, capsys):
    rc, err, out = _cli(tmp_path, _only(_plate(tmp_path), "pull"), capsys)
    assert rc == 0, err
    result = json.loads((out / "result.json").read_text())
    assert "cases" not in result
    vtu = meshio.read(out / "analysis.vtu")
    assert "displacement_pull" not in vtu.point_data and "von_mises_pull" not in vtu.cell_data


def test_case_with_zero_load_is_named(tmp_path, capsys):
    """A case whose only load is zero: exit 2 naming that load's table (issue 23, class 3)."""
    data = _plate(tmp_path)
    data["loads"].append({"name": "nothing", "case": "idle", "select": "all", "traction": [0.0, 0.0, 0.0]})
    rc, err, _ = _cli(tmp_path, data, capsys)
    assert rc == 2, err
    assert err.startswith(f"error: p.toml: loads[{len(data['loads']) - 1}] 'nothing': zero total load "
                          "(traction = [0, 0, 0] Pa)") and "\n" not in err, err
    with pytest.raises(InputError, match="'nothing': zero total load"):
        analyze(parse_problem(data, tmp_path / "p.toml"))


def test_case_whose_loads_cancel_is_named(tmp_path, capsys):
    """A case whose two loads cancel (equal and opposite on the same faces): exit 2 naming the case."""
    data = _plate(tmp_path)
    data["loads"] += [{"name": "up", "case": "idle", "select": "all", "traction": [0.0, 0.0, 5.0]},
                      {"name": "down", "case": "idle", "select": "all", "traction": [0.0, 0.0, -5.0]}]
    rc, err, _ = _cli(tmp_path, data, capsys)
    assert rc == 2, err
    assert err.startswith("error: p.toml: loads: load case 'idle' has no load (its loads cancel)"), err


@pytest.mark.parametrize("case,message", [
    ("", "p.toml: loads[1].case: expected a non-empty case name, got ''"),
    ("  ", "p.toml: loads[1].case: expected a non-empty case name, got '  '"),
    (3, "p.toml: loads[1].case: input should be a valid string (got 3)"),
    ("top", "p.toml: loads.case: case name 'top' clashes with the shell's von_mises_top field"),
])
def test_bad_case_names_exit_2(tmp_path, capsys, case, message):
    data = _plate(tmp_path)
    data["loads"][1]["case"] = case
    rc, err, _ = _cli(tmp_path, data, capsys)
    assert rc == 2, err
    assert message in err, err
