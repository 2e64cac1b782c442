"""``stressform compare`` (issue 21): every applicable method on one problem, each part checked by
the same P2 analysis, ranked by the documented rule (docs/compare.md)."""

from __future__ import annotations

import json
import re

import pytest

import stressform
from stressform.cli import main
from stressform.examples import EXAMPLES_DIR
from stressform.workflow.compare import RANKING_RULE, rank


@pytest.fixture(scope="module")
def plate_compare(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare-plate")
    return stressform.compare(EXAMPLES_DIR / "compare-plate.toml", out=out), out


def test_shell_compare_ranks_three_methods_and_the_uniform_shell(plate_compare):
    res, out = plate_compare
    doc = json.loads((out / "compare.json").read_text())
    assert doc == json.loads(res.to_json())
    assert doc["ranking_rule"] == RANKING_RULE and doc["problem"] == "compare-plate.toml"
    by = {e["method"]: e for e in doc["entries"]}
    assert set(by) == {"thickness", "reinforce", "engrave", "uniform"}
    assert all(e["rank"] is not None for e in doc["entries"]), [(e["method"], e["reason"]) for e in doc["entries"]]
    assert sorted(e["rank"] for e in doc["entries"]) == [1, 2, 3, 4]
    for e in doc["entries"]:
        m = e["metrics"]
        assert e["verdict"] in ("pass", "fail") and m["mass"] > 0 and m["compliance"] > 0
        # the verdict is the verified regular maximum against the one limit (max_stress = 12.5 MPa,
        # within the verdict's 2%: stressform.verdict.STRESS_TOLERANCE); the method's own verdict beside it
        assert e["stress_limit"] == 12.5e6
        assert (e["verdict"] == "pass") == (m["max_von_mises_regular"] <= 12.5e6 * 1.02)
        assert e.get("run_verdict", "pass") in ("pass", "fail", "unverified")
        assert e["stiffness_per_weight"] == pytest.approx(1.0 / (m["compliance"] * m["mass"]), rel=1e-12)
        assert e["time_s"] > 0
        for path in e["outputs"].values():
            assert (out / path).is_file(), path
    # each method's folder is a full run: its own result.json with its verification and baseline
    for m in ("thickness", "reinforce", "engrave"):
        r = json.loads((out / m / "result.json").read_text())
        assert r["verification"]["metrics"]["mass"] == pytest.approx(by[m]["metrics"]["mass"], rel=1e-12)
    # the uniform shell is its own same-weight reference, at the lightest passing stress design's weight
    assert by["uniform"]["compliance_ratio"] == 1.0
    assert by["thickness"]["verdict"] == "pass"
    assert by["uniform"]["metrics"]["volume"] == pytest.approx(by["thickness"]["metrics"]["volume"], rel=1e-3)
    # engrave's budget is that design's volume over the full 2 mm shell (its own result.json says so)
    engrave = json.loads((out / "engrave" / "result.json").read_text())
    full = by["uniform"]["metrics"]["volume"] / (by["uniform"]["thickness"] / 2e-3)
    assert engrave["method"]["volume_fraction"] == pytest.approx(by["thickness"]["metrics"]["volume"] / full, rel=1e-3)
    # ranking: passing parts before failing ones, each group by compliance ratio
    ordered = sorted(doc["entries"], key=lambda e: e["rank"])
    verdicts = [e["verdict"] for e in ordered]
    assert verdicts == sorted(verdicts, key=lambda v: v != "pass")
    html = (out / "compare.html").read_text()
    assert html.count("data:image/png;base64") >= 4 + 1          # four parts and the shared legend
    assert all(m in html for m in by)


def test_ranking_rule_puts_no_failing_part_first():
    """A failing part is listed but not ranked before a passing one, however stiff it is; an
    unverified or unrun part is listed with rank null."""
    def e(method, verdict, ratio, mass=1.0):
        return {"method": method, "verdict": verdict, "compliance_ratio": ratio, "metrics": {"mass": mass},
                "rank": None}

    entries = [e("reinforce", "fail", 5.0), e("thickness", "pass", 1.2), e("uniform", "pass", 1.0),
               e("engrave", "pass", 1.2, mass=0.5), e("truss", "unverified", 3.0), e("x", "not run", None)]
    ordered = rank(entries)
    assert [x["method"] for x in ordered] == ["engrave", "thickness", "uniform", "reinforce", "truss", "x"]
    assert [x["rank"] for x in ordered] == [1, 2, 3, 4, None, None]
    # a method tied with its reference to round-off ranks before it
    tied = rank([e("uniform", "pass", 1.0), e("thickness", "pass", 1.0 + 1e-9)])
    assert [x["method"] for x in tied] == ["thickness", "uniform"]


@pytest.fixture(scope="module")
def truss_compare(tmp_path_factory):
    """The bar of truss-bar-bending.toml with few, thick members (resolution 2, uniform sizing at 30 %
    of the volume) so that both P2 checks are small."""
    tmp = tmp_path_factory.mktemp("compare-bar")
    text = (EXAMPLES_DIR / "truss-bar-bending.toml").read_text().split("[check]")[0]
    text = text.replace('mesh = "truss-bar.vtu"', f'mesh = "{(EXAMPLES_DIR / "truss-bar.vtu").as_posix()}"')
    text = re.sub(r"^resolution = .*$", "resolution = 2", text, flags=re.M)
    # the example sizes for stress (thin members: its check would be skipped); uniform at 30 % here
    text = re.sub(r"^sizing = .*$", 'sizing = "uniform"\nvolume_fraction = 0.3', text, flags=re.M)
    (tmp / "bar.toml").write_text(text)
    return stressform.compare(tmp / "bar.toml", out=tmp / "out"), tmp / "out"


def test_solid_compare_ranks_the_truss_and_its_lattice(truss_compare):
    res, out = truss_compare
    by = {e["method"]: e for e in res.entries}
    assert set(by) == {"truss", "lattice"}
    assert by["truss"]["rank"] is not None and by["lattice"]["rank"] is not None
    truss = json.loads((out / "truss" / "result.json").read_text())
    lattice = truss["baseline"]["verified"]
    assert by["truss"]["metrics"]["compliance"] == truss["verification"]["metrics"]["compliance"]
    assert by["lattice"]["metrics"]["compliance"] == lattice["metrics"]["compliance"]
    assert by["truss"]["compliance_ratio"] == pytest.approx(lattice["compliance_ratio"], rel=1e-12)
    assert (out / "compare.html").is_file()


def test_every_method_result_carries_the_whole_contract(plate_compare, truss_compare):
    """DESIGN.md's result.json of an optimizing run: initial, final, history, outputs.mesh,
    verification, baseline and method, for all four methods (reinforce lacked initial/final)."""
    folders = {m: plate_compare[1] / m for m in ("thickness", "reinforce", "engrave")}
    folders["truss"] = truss_compare[1] / "truss"
    for method, folder in folders.items():
        r = json.loads((folder / "result.json").read_text())
        for key in ("initial", "final", "history", "verification", "baseline", "method", "metrics", "outputs"):
            assert r.get(key), (method, key)
        assert r["method"]["name"] == method
        assert (folder / r["outputs"]["mesh"]).is_file(), method
        for block in ("initial", "final"):
            assert r[block]["volume"] > 0 and r[block]["compliance"] > 0, (method, block)
        assert r["verification"]["metrics"]["compliance"] > 0 and r["verification"]["order"] == 2
        assert len(r["history"]) >= 1


def test_compare_lists_a_method_that_does_not_apply_with_its_reason(tmp_path, capsys):
    """``--methods truss`` on a shell: listed with the reason, no traceback, nothing run."""
    rc = main(["compare", str(EXAMPLES_DIR / "compare-plate.toml"), "--methods", "truss", "-o", str(tmp_path),
               "--quiet", "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    (entry,) = doc["entries"]
    assert entry["method"] == "truss" and entry["rank"] is None and entry["verdict"] == "not run"
    assert "solid" in entry["reason"]


def test_compare_unknown_method_exits_2(tmp_path, capsys):
    rc = main(["compare", str(EXAMPLES_DIR / "compare-plate.toml"), "--methods", "thickness,bogus", "-o",
               str(tmp_path), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert "--methods" in err and "bogus" in err and "\n" not in err
