"""Every shipped example runs and meets the expected values of its [check] table (each entry names
its source). Examples are regression tests (STYLE.md, after scikit-fem's docs/examples)."""

from __future__ import annotations

import json

import pytest

from stressform.cli import EXAMPLES_DIR, list_examples, main
from stressform.problem import check_failures, tomllib

#: Examples whose run takes minutes even without the solid check (measured in the full suite,
#: 2026-12-21, 2 cores: catenoid 325 s, dome 206 s, iwp 138 s, chair 135 s): bench/bench_example_checks.py
#: runs them and checks the same tables (the suite stays near 15 minutes).
SLOW_EXAMPLES = {"engrave-catenoid", "engrave-dome", "engrave-iwp", "engrave-chair"}


@pytest.mark.parametrize("name", list_examples())
def test_example_checks(name, tmp_path):
    with open(EXAMPLES_DIR / f"{name}.toml", "rb") as fh:
        data = tomllib.load(fh)
    checks = data.get("check", {})
    assert checks, f"example {name} has no [check] table"
    if (EXAMPLES_DIR / data["geometry"]["mesh"]).resolve().parent != EXAMPLES_DIR.resolve():
        pytest.skip(f"example {name} reads a shared mesh and takes minutes: bench/bench_example_checks.py runs it "
                    "and checks the same table")
    # --no-verify: the solid checks of the optimized examples take minutes (bench/bench_thickness.py,
    # bench/bench_reinforce.py, tests/test_thickness.py and tests/test_reinforce_run.py verify
    # optimized parts); analysis-only examples ignore it
    if name in SLOW_EXAMPLES:
        pytest.skip(f"example {name} takes minutes: bench/bench_example_checks.py runs it and checks the same table")
    rc = main(["run", str(EXAMPLES_DIR / f"{name}.toml"), "-o", str(tmp_path), "--quiet", "--no-verify"])
    assert rc == 0
    result = json.loads((tmp_path / "result.json").read_text())
    assert check_failures(result, checks) == []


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


def test_check_failures_names_what_misses():
    """check_failures on a hand-made result.json: a held value, one outside its tolerance, a missing
    key, an unsourced entry, an index into a list."""
    result = {"method": {"ratio": 1.0004, "history": [{"volume": 2.0}]}}
    checks = {
        "method.ratio": {"expected": 1.0, "abs_tol": 1e-3, "source": "hand-made"},
        "method.history.0.volume": {"expected": 2.5, "rel_tol": 0.1, "source": "hand-made"},
        "method.missing": {"expected": 0, "source": "hand-made"},
        "method.ratio ": {"expected": 1.0004},
    }
    failures = check_failures(result, checks)
    assert len(failures) == 3
    assert failures[0].startswith("method.history.0.volume = 2.0")
    assert "not in result.json" in failures[1] and "must name its source" in failures[2]
    assert check_failures(result, {"method.ratio": {"expected": 1.0004, "source": "hand-made"}}) == []
