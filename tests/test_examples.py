"""Every shipped example runs and meets the expected values of its [check] table (each entry names
its source). Examples are regression tests (STYLE.md, after scikit-fem's docs/examples)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

import stressform
from stressform.cli import main
from stressform.examples import DEMO_CASES, EXAMPLES_DIR, list_examples
from conftest import printed_output_problems
from stressform.problem import check_failures, load_problem, tomllib

#: Examples whose run takes minutes even without the solid check (measured in the full suite,
#: 2026-12-21, 2 cores: catenoid 325 s, dome 206 s, iwp 138 s, chair 135 s): bench/bench_example_checks.py
#: runs them and checks the same tables (the suite stays near 15 minutes).
SLOW_EXAMPLES = {"engrave-catenoid", "engrave-dome", "engrave-iwp", "engrave-chair"}

#: Each small example's result.json figures as the command line computed them before the workflow
#: layer existed (commit c1a197e, MKL CNR mode: scripts/record_example_metrics.py). The suite runs
#: in CNR mode (conftest.py), so the same inputs give the same numbers to round-off.
STORED = json.loads((Path(__file__).parent / "data" / "example_metrics.json").read_text())
#: Relative tolerance of "behaviour unchanged" (issue 21).
SAME_RTOL = 1e-9


def stored_figure_differences(result: dict, stored: dict) -> list[str]:
    """Where ``result`` (a result.json) differs from the ``stored`` figures by more than SAME_RTOL."""
    blocks = {**{k: result.get(k) for k in ("metrics", "initial", "final")},
              "verification": (result.get("verification") or {}).get("metrics"),
              "baseline": result.get("baseline")}
    bad = []
    for block, figures in stored.items():
        for key, ref in figures.items():
            got = (blocks.get(block) or {}).get(key)
            if ref is None or got is None:
                if ref != got:
                    bad.append(f"{block}.{key}: {got!r} != stored {ref!r}")
            elif not math.isclose(got, ref, rel_tol=SAME_RTOL, abs_tol=0.0):
                bad.append(f"{block}.{key}: {got!r} != stored {ref!r} (rel {abs(got - ref) / abs(ref):.2g})")
    return bad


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
    run = stressform.run(EXAMPLES_DIR / f"{name}.toml", out=tmp_path, verify=False)
    result = json.loads((tmp_path / "result.json").read_text())
    assert result == json.loads(run.to_json())
    assert check_failures(result, checks) == []
    if "mesh" in result.get("outputs", {}):        # issue 23: the printed files as a slicer reads them
        assert printed_output_problems(tmp_path, result, load_problem(EXAMPLES_DIR / f"{name}.toml")) == []
    if name in STORED:
        assert stored_figure_differences(result, STORED[name]) == []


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
    # issue 22's correction loop: the first check is 1.033 x the limit (31.5 MPa); one round that makes
    # the shell predict the measured solid / shell ratio brings it within 2% (1.0002), for 1.6% volume
    rounds = result["correction"]["rounds"]
    assert len(rounds) == 2 and rounds[0]["stress_ratio"] > 1.02 and rounds[1]["stress_ratio"] <= 1.02
    assert rounds[1]["kept"] and rounds[1]["volume"] > rounds[0]["volume"]
    assert {h["round"] for h in result["history"]} == {1, 2}
    stress = result["verdict"]["checks"][0]
    assert stress["name"] == "stress" and stress["pass"] and stress["measure"] == "regular"
    shelf = json.loads((tmp_path / "demo" / "shelf" / "result.json").read_text())
    assert shelf["command"] == "run" and shelf["method"]["layout"]["t_junctions"] == 0
    assert shelf["method"]["max_stress_ratio"] <= 1.0 + 1e-9 and shelf["baseline"]["compliance_ratio"] > 1.0
    plate = json.loads((tmp_path / "demo" / "plate" / "result.json").read_text())
    assert (tmp_path / "demo" / "plate" / "engraved.stl").is_file() and "verification" in plate
    assert 1.0 < plate["method"]["e_over_e0"] < plate["method"]["initial_e_over_e0"]
    truss = json.loads((tmp_path / "demo" / "truss" / "result.json").read_text())
    assert (tmp_path / "demo" / "truss" / "truss.stl").is_file()
    assert truss["method"]["axis_baseline"]["compliance_ratio"] > 1.0
    # the demo's verified runs repeat the command line's figures of before the workflow layer
    for folder, example, _ in DEMO_CASES:
        result = json.loads((tmp_path / "demo" / folder / "result.json").read_text())
        assert stored_figure_differences(result, STORED[example + "+verify"]) == [], example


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
