"""Every shipped example runs and meets the expected values of its [check] table (each entry names
its source). Examples are regression tests (STYLE.md, after scikit-fem's docs/examples)."""

from __future__ import annotations

import json

import pytest

from stressform.cli import EXAMPLES_DIR, list_examples, main
from stressform.problem import tomllib


def lookup(result: dict, dotted: str):
    """Value at a dotted path of result.json; integer parts index lists."""
    x = result
    for part in dotted.split("."):
        x = x[int(part)] if isinstance(x, list) else x[part]
    return x


@pytest.mark.parametrize("name", list_examples())
def test_example_checks(name, tmp_path):
    with open(EXAMPLES_DIR / f"{name}.toml", "rb") as fh:
        data = tomllib.load(fh)
    checks = data.get("check", {})
    assert checks, f"example {name} has no [check] table"
    if (EXAMPLES_DIR / data["geometry"]["mesh"]).resolve().parent != EXAMPLES_DIR.resolve():
        pytest.skip(f"example {name} reads a shared mesh and takes minutes: bench/bench_thickness.py runs it "
                    "and checks the same table")
    # --no-verify: the solid checks of the optimized examples take minutes (bench/bench_thickness.py,
    # bench/bench_reinforce.py, tests/test_thickness.py and tests/test_reinforce_run.py verify
    # optimized parts); analysis-only examples ignore it
    rc = main(["run", str(EXAMPLES_DIR / f"{name}.toml"), "-o", str(tmp_path), "--quiet", "--no-verify"])
    assert rc == 0
    result = json.loads((tmp_path / "result.json").read_text())
    for key, spec in checks.items():
        assert spec.get("source"), f"{name}: check {key} must name its source"
        got = lookup(result, key)
        assert got == pytest.approx(spec["expected"], rel=spec.get("rel_tol", 1e-6),
                                    abs=spec.get("abs_tol", 0.0)), (key, got)


def test_demo_runs(tmp_path, capsys):
    rc = main(["demo", "-o", str(tmp_path / "demo")])
    assert rc == 0
    out = capsys.readouterr()
    assert "demo outputs are in" in out.out
    roof, bracelet = tmp_path / "demo" / "scordelis-lo", tmp_path / "demo" / "bracelet"
    assert (roof / "result.json").is_file() and (roof / "analysis.vtu").is_file()
    result = json.loads((bracelet / "result.json").read_text())
    assert (bracelet / "thickened.stl").is_file() and "verification" in result and "baseline" in result
    assert result["method"]["max_stress_ratio"] <= 1.001
    shelf = json.loads((tmp_path / "demo" / "shelf" / "result.json").read_text())
    assert shelf["command"] == "run" and shelf["method"]["layout"]["t_junctions"] == 0
    assert shelf["method"]["max_stress_ratio"] <= 1.0 + 1e-9 and shelf["baseline"]["compliance_ratio"] > 1.0
    plate = json.loads((tmp_path / "demo" / "plate" / "result.json").read_text())
    assert (tmp_path / "demo" / "plate" / "engraved.stl").is_file() and "verification" in plate
    assert 1.0 < plate["method"]["e_over_e0"] < plate["method"]["initial_e_over_e0"]
    truss = json.loads((tmp_path / "demo" / "truss" / "result.json").read_text())
    assert (tmp_path / "demo" / "truss" / "truss.stl").is_file()
    assert truss["method"]["axis_baseline"]["compliance_ratio"] > 1.0
