"""Every shipped example runs and meets the expected values of its [check] table (each entry names
its source). Examples are regression tests (STYLE.md, after scikit-fem's docs/examples)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

import stressform
from stressform.cli import main
from conftest import printed_output_problems
from stressform.examples import DEMO_CASES, DEMO_EXAMPLE, EXAMPLES_DIR, list_examples
from stressform.problem import check_failures, load_problem, split_checks, tomllib

#: Examples whose run takes minutes even without the solid check (measured in the full suite,
#: 2026-12-21, 2 cores: catenoid 325 s, dome 206 s, iwp 138 s, chair 135 s): bench/bench_example_checks.py
#: runs them and checks the same tables (the suite stays near 15 minutes).
SLOW_EXAMPLES = {"engrave-catenoid", "engrave-dome", "engrave-iwp", "engrave-chair"}

#: Examples whose verified run (the solid check, the correction loop) takes seconds: test_example_verdicts
#: asserts their ``verdict.*`` [check] entries. The demo's cases (bracelet ~50 s, engrave-plate ~90 s
#: verified, 2 cores) are asserted by test_demo_runs, which runs them verified anyway; every example's
#: by bench/bench_verdicts.py.
FAST_VERIFIED = ("compare-plate", "plate-flat-bed")
#: Demo cases whose [check] table does not assert a verdict yet (none since the demo's truss became
#: truss-bar-coarse, whose check runs and passes; truss-bar-bending passes too since 2026-12-25).
VERDICT_PENDING: set[str] = set()

#: Each small example's result.json figures as the command line computed them before the workflow
#: layer existed (commit c1a197e, MKL CNR mode: scripts/record_example_metrics.py). The suite runs
#: in CNR mode (conftest.py), so the same inputs give the same numbers to round-off. The examples
#: whose loads or limits issue 22 item 5 changed (bracelet, table, compare-plate, engrave-plate,
#: engrave-chair, engrave-iwp) were re-recorded from that commit's code (2026-12-24). The reinforce
#: examples' printed volume and mass (and shelf-small's verified run, which checks that part) were
#: re-recorded with issue 23's seam step of the tubes (inflate.SEAM_RTOL: +0.002% to +0.03%); their
#: other figures are unchanged. 2026-12-25: the verified max_von_mises is the largest found at the
#: quadrature points or the nodes (the verdict's peak; bracelet, shelf-small, engrave-plate
#: re-recorded: +7% to +32%), safety_factor_regular is recorded beside safety_factor, and the truss
#: examples were re-recorded after the contraction of members shorter than a strut's diameter and
#: the sizing's finishing phase (scripts/record_example_metrics.py, this code; of the arora cases only
#: arora-quadcopter's figures changed). The beetle was re-recorded (2026-12-25) after its repair learned to drop
#: loose pieces and overlapping faces and its skin became 0.4 mm: its initial analysis now runs (one piece).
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
            if ref is None or got is None or isinstance(ref, str):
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
    # the verdict.* entries only: without the solid check the verdict is the model's (check_failures
    # fails them); test_example_verdicts, test_demo_runs and bench/bench_verdicts.py assert them
    method_checks, _ = split_checks(checks)
    assert check_failures(result, method_checks) == []
    if "mesh" in result.get("outputs", {}):        # issue 23: the printed files as a slicer reads them
        assert printed_output_problems(tmp_path, result, load_problem(EXAMPLES_DIR / f"{name}.toml")) == []
    if name in STORED:
        assert stored_figure_differences(result, STORED[name]) == []


def verdict_checks(name: str) -> dict:
    """The ``verdict.*`` entries of example ``name``'s [check] table."""
    with open(EXAMPLES_DIR / f"{name}.toml", "rb") as fh:
        return split_checks(tomllib.load(fh).get("check", {}))[1]


@pytest.mark.parametrize("name", FAST_VERIFIED)
def test_example_verdicts(name, tmp_path):
    """The example run as `stressform run` does (the solid check; the correction loop where the method
    has one) meets the verdict its [check] table asserts."""
    stressform.run(EXAMPLES_DIR / f"{name}.toml", out=tmp_path)
    result = json.loads((tmp_path / "result.json").read_text())
    assert result.get("verification") or "method" not in result
    checks = verdict_checks(name)
    assert checks and check_failures(result, checks) == []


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
    # issue 22's correction loop: the first check is 1.033 x the limit (1.26 MPa, ABS / 25); one round
    # that makes the shell predict the measured solid / shell ratio brings it within 2% (1.0002), for
    # 1.6% volume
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
    # and meet the verdicts their [check] tables assert (issue 22 item 5)
    for folder, example in [("scordelis-lo", DEMO_EXAMPLE), *((f, e) for f, e, _ in DEMO_CASES)]:
        result = json.loads((tmp_path / "demo" / folder / "result.json").read_text())
        checks = verdict_checks(example)
        assert checks or example in VERDICT_PENDING, f"{example}: no verdict.* entry in its [check] table"
        assert check_failures(result, checks) == [], example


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
