"""The verdict (issue 22): regular vs peak stress on a clamped plate under refinement, the verdict's
checks and status, FAIL / exit 4 under --strict through `stressform verify`, and the red banner of
report.html in headless Chromium."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import plate_problem
from stressform.analysis import build_model
from stressform.problem import check_failures, load_problem
from stressform.regular_stress import capsule_creases, regular_maximum
from stressform.verdict import budget_check, build_verdict, connected_pieces, stress_limit
from stressform.verification import verify_uniform_shell

def test_regular_stress_converges_where_the_peak_does_not(tmp_path):
    """Clamped plate, P2 solid check refined once (layers doubled, triangles split in four), zone
    radius fixed at 6 mm: the peak at the clamped edge grows by more than 10% (a singular point),
    while the regular maximum changes by less than 3% and matches Euler-Bernoulli bending at the
    zone's edge, sigma = 6 F (L - r) / (b t^2) = 35.25 MPa (within 3%; the plate's free long edges
    carry a little more through anticlastic curvature)."""
    problem = load_problem(plate_problem(tmp_path, "[verdict]\nzone_radius = 6.0"))
    model = build_model(problem)
    coarse, fine = (verify_uniform_shell(problem, 2.0, model, refine=k).analysis for k in (0, 1))
    z0, z1 = coarse.stress_zone, fine.stress_zone
    assert z0["radius"] == pytest.approx(6e-3) and z1["radius"] == pytest.approx(6e-3)
    assert z1["peak"] / z0["peak"] > 1.10
    assert abs(z1["regular"] / z0["regular"] - 1) < 0.03
    beam = 6 * 5.0 * (0.100 - 0.006) / (0.020 * 0.002**2)
    assert z1["regular"] == pytest.approx(beam, rel=0.03)
    assert fine.metrics["max_von_mises_regular"] == z1["regular"]
    assert fine.metrics["regular_zone_radius"] == pytest.approx(6e-3)


def test_regular_maximum_per_node_and_per_element():
    """Elements (or nodes) within the radius of a source are left out; the regular value is the
    largest of the rest, the peak the largest of all; a zone that covers everything gives the peak."""
    P = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0.0]])
    T = np.array([[0, 1, 2], [1, 2, 3]])
    z = regular_maximum(P, T, np.array([5.0, 2.0]), np.array([[0, 0, 0.0]]), 0.5, per_node=False)
    assert (z["peak"], z["regular"], z["excluded"]) == (5.0, 2.0, 1)
    z = regular_maximum(P, T, np.array([9.0, 1.0, 3.0, 2.0]), np.array([[0, 0, 0.0]]), 1.5, per_node=True)
    assert (z["peak"], z["regular"], z["excluded"]) == (9.0, 3.0, 2)
    z = regular_maximum(P, T, np.array([5.0, 2.0]), np.array([[1.5, 0, 0.0]]), 10.0, per_node=False)
    assert z["all_excluded"] and z["regular"] == 5.0


def _union_surface_points(capsules, n_axial=101, n_around=73, seed=0):
    """Points on the surface of a union of capsules (c, 7): each capsule's cylinder and end spheres
    sampled, those inside another capsule dropped."""
    rng = np.random.default_rng(seed)
    pts = []
    for ax, ay, az, bx, by, bz, r in capsules:
        a, b = np.array([ax, ay, az]), np.array([bx, by, bz])
        u = rng.normal(size=(2000, 3))
        pts += [a + r * u / np.linalg.norm(u, axis=1)[:, None], b + r * u / np.linalg.norm(u, axis=1)[:, None]]
        d = b - a
        if np.linalg.norm(d) > 0:
            e1 = np.cross(d, [0.0, 0.0, 1.0] if abs(d[2]) < 0.9 * np.linalg.norm(d) else [1.0, 0.0, 0.0])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(d / np.linalg.norm(d), e1)
            s, t = np.meshgrid(np.linspace(0, 1, n_axial), np.linspace(0, 2 * np.pi, n_around))
            pts.append(a + s.ravel()[:, None] * d + r * (np.cos(t.ravel())[:, None] * e1 + np.sin(t.ravel())[:, None] * e2))
    P = np.vstack(pts)
    A, B, R = capsules[:, :3], capsules[:, 3:6], capsules[:, 6]
    D = B - A
    ll = np.maximum(np.einsum("ci,ci->c", D, D), 1e-300)
    t = np.clip(np.einsum("pci,ci->pc", P[:, None, :] - A, D) / ll, 0, 1)
    phi = (np.linalg.norm(P[:, None, :] - A - t[..., None] * D, axis=2) - R).min(axis=1)
    return P[np.abs(phi) < 1e-9]


def test_capsule_creases_are_where_members_meet():
    """A truss joint's creases (regular_stress.capsule_creases), on analytic unions: two unit members
    at a right angle with their unit node sphere crease only near the bisector plane x = y (to the
    samples' 0.1 spacing), within
    the radius (the sphere is tangent to both); a 0.5 member entering a 1.5 node sphere creases on
    the circle where the cylinder leaves the sphere, x = sqrt(1.5^2 - 0.5^2) = 1.414; a straight
    member through its tangent sphere has none."""
    L = np.array([[0, 0, 0, 10, 0, 0, 1.0], [0, 0, 0, 0, 10, 0, 1.0], [0, 0, 0, 0, 0, 0, 1.0]])
    cr = capsule_creases(_union_surface_points(L), L, 0.05)
    assert len(cr) > 10
    assert np.all(np.abs(cr[:, 0] - cr[:, 1]) < 0.2) and np.all(np.abs(cr[:, :2]) <= 1.0 + 1e-9)
    ball = np.array([[0, 0, 0, 10, 0, 0, 0.5], [0, 0, 0, 0, 0, 0, 1.5]])
    cr = capsule_creases(_union_surface_points(ball), ball, 0.1)
    assert len(cr) > 10 and np.all(np.abs(cr[:, 0] - np.sqrt(2.0)) < 0.15)
    straight = np.array([[-10, 0, 0, 0, 0, 0, 1.0], [0, 0, 0, 10, 0, 0, 1.0], [0, 0, 0, 0, 0, 0, 1.0]])
    assert len(capsule_creases(_union_surface_points(straight), straight, 0.05)) == 0


def test_connected_pieces_and_budget():
    T = np.array([[0, 1, 2, 3], [4, 5, 6, 7], [3, 8, 9, 10]])
    assert connected_pieces(T, 11) == 2
    assert budget_check(0.805, 0.8, "x")["pass"] and not budget_check(0.82, 0.8, "x")["pass"]


def test_verdict_status_and_limits(tmp_path):
    """The limit comes from [verdict] max_stress, else the method's, else yield / safety factor;
    a part the method did not check as a solid is unverified unless a check fails."""
    p = load_problem(plate_problem(tmp_path, "[verdict]\nsafety_factor = 2.0"))
    assert stress_limit(p) == (pytest.approx(31.5e6 / 2), "material.yield_strength / verdict.safety_factor (2)")
    ok = {"metrics": {"max_von_mises": 10e6, "max_von_mises_regular": 9e6, "max_displacement": 1e-3}}
    facts = {"size": 0.1, "pieces": 1}
    v = build_verdict(p, ok, facts)
    assert v["status"] == "pass" and [c["name"] for c in v["checks"]] == ["stress", "displacement", "connected"]
    assert v["checks"][0]["value"] == 9e6 and v["checks"][0]["measure"] == "regular"
    assert build_verdict(p, ok, facts, checked=False)["status"] == "unverified"
    over = {"metrics": {**ok["metrics"], "max_von_mises_regular": 16.2e6}}   # 1.029 x the limit
    assert build_verdict(p, over, facts, checked=False)["status"] == "fail"
    within = {"metrics": {**ok["metrics"], "max_von_mises_regular": 16.0e6}}  # 1.016 x: within 2%
    assert build_verdict(p, within, facts)["status"] == "pass"
    assert build_verdict(p, ok, {**facts, "pieces": 2})["status"] == "fail"
    assert build_verdict(p, ok, {**facts, "min_feature": 0.3e-3})["checks"][-1]["pass"] is False
    p2 = load_problem(plate_problem(tmp_path, "[optimize]\nmethod = \"thickness\"\nmax_stress = 20e6"))
    assert stress_limit(p2) == (20e6, "optimize.max_stress")


def test_check_table_asserts_the_verdict():
    result = {"verdict": {"status": "fail"}}
    assert check_failures(result, {"verdict.status": {"expected": "pass", "source": "issue 22"}})
    assert not check_failures({"verdict": {"status": "pass"}},
                              {"verdict.status": {"expected": "pass", "source": "issue 22"}})
    # a method's run without its solid check: the verdict is the model's, a verdict.* entry never holds
    model_only = {"method": {"name": "thickness"}, "verdict": {"status": "pass", "checks": [{"pass": True}]}}
    for key, expected in (("verdict.status", "pass"), ("verdict.checks.0.pass", True)):
        bad = check_failures(model_only, {key: {"expected": expected, "source": "issue 22 item 5"}})
        assert len(bad) == 1 and "not verified" in bad[0]
    assert not check_failures({**model_only, "verification": {"metrics": {}}},
                              {"verdict.status": {"expected": "pass", "source": "issue 22 item 5"}})


def _solid_of_plate(tmp_path):
    from stressform.geometry.extrude import thicken_shell
    from stressform.geometry.mesh_io import read_mesh, write_mesh

    m = read_mesh(tmp_path / "plate.obj")
    V, F, _ = thicken_shell(m.vertices, m.faces, 2.0)
    write_mesh(tmp_path / "plate-solid.stl", V, F)
    return tmp_path / "plate-solid.stl"


@pytest.fixture(scope="module")
def failing_verify(tmp_path_factory):
    """An over-loaded uniform plate through `stressform verify` with a 2 MPa limit: its regular
    stress is 3.5 MPa (35.3 MPa at 5 N, see above, scaled to 0.5 N)."""
    tmp = tmp_path_factory.mktemp("failing")
    problem = plate_problem(tmp, "[verdict]\nmax_stress = 2e6", force=-0.5)
    solid = _solid_of_plate(tmp)
    runs = {}
    for flag in ("", "--strict"):
        out = tmp / f"out{flag}"
        cmd = [sys.executable, "-m", "stressform", "verify", str(problem), str(solid), "-o", str(out)]
        runs[flag] = (subprocess.run(cmd + ([flag] if flag else []), capture_output=True, text=True, timeout=300), out)
    return runs


def test_failing_part_prints_fail_and_exits_4_under_strict(failing_verify):
    plain, out = failing_verify[""]
    strict, _ = failing_verify["--strict"]
    assert plain.returncode == 0, plain.stderr[-2000:]
    assert strict.returncode == 4, strict.stderr[-2000:]
    last = plain.stderr.strip().splitlines()[-1]
    assert last.startswith("  verdict    FAIL: stress") and "> 2 MPa (regular, verified" in last
    assert " at [" in last and "] mm (FAILED)" in last
    v = json.loads((out / "result.json").read_text())["verdict"]
    stress = v["checks"][0]
    assert v["status"] == "fail" and stress["name"] == "stress" and stress["pass"] is False
    assert stress["value"] == pytest.approx(3.53e6, rel=0.02) and stress["limit"] == 2e6
    assert stress["measure"] == "regular" and len(stress["where"]) == 3
    html = (out / "report.html").read_text()
    assert "Red rings: where the verdict" in html   # marked on the pictures
    # one peak: the verdict's is the metrics' max_von_mises (the largest found); the two safety
    # factors are the material's yield over the peak and over the regular maximum the verdict judged
    result = json.loads((out / "result.json").read_text())
    m = result["verification"]["metrics"] if "verification" in result else result["metrics"]
    assert stress["peak"] == m["max_von_mises"] >= stress["value"] == m["max_von_mises_regular"]
    assert m["safety_factor"] * m["max_von_mises"] == pytest.approx(m["safety_factor_regular"] * stress["value"])
    assert "Safety factor, regular" in html


def test_failing_part_shows_the_red_banner_in_chromium(failing_verify, tmp_path):
    """report.html opens with the red banner naming the failed check (the DOM as Chromium built
    it, and the banner's border colour #c0392b on the screenshot's top rows)."""
    from test_report import CHROMIUM_FLAGS, _chromium, decode_png

    exe = _chromium()
    _, out = failing_verify[""]
    url = (out / "report.html").resolve().as_uri()
    base = [exe, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run(base + ["--virtual-time-budget=5000", "--dump-dom", url], capture_output=True,
                         text=True, timeout=60)
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert 'id="verdict" class="verdict fail" data-status="fail"' in dom.stdout
    assert "FAIL: the part does not meet stress" in dom.stdout
    assert '<tr class="failed" data-check="stress">' in dom.stdout
    shot = tmp_path / "shot.png"
    run = subprocess.run(base + [f"--screenshot={shot}", "--window-size=1200,900", "--hide-scrollbars", url],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and shot.is_file(), run.stderr[-2000:]
    img = decode_png(shot.read_bytes())[:450].astype(int)
    red = (np.abs(img[..., 0] - 0xC0) < 12) & (np.abs(img[..., 1] - 0x39) < 12) & (np.abs(img[..., 2] - 0x2B) < 12)
    assert red.sum() > 1000


class _ScriptedWorkflow:
    """The correction loop's partner with scripted verified stress ratios (the loop's control flow is
    what is tested; the methods' own corrections are tested with them). A design is the list of the
    steps that made it; ``verify`` reads the next ratio of the step that made it."""

    def __init__(self, correct_ratios, repair_ratios, repairs=True):
        self.ratios = {"correct": list(correct_ratios), "repair": list(repair_ratios)}
        self.repairs = repairs
        self.repaired_from = []

    def correction_rounds(self, problem):
        return 4

    def _step(self, kind, design):
        return design + [kind], {"what": kind}

    def correct(self, problem, design, check, round_, progress):
        return self._step("correct", design)

    def repair(self, problem, design, check, round_, progress):
        self.repaired_from.append(list(design))
        return self._step("repair", design)

    def verify(self, problem, design, progress):
        from types import SimpleNamespace

        from stressform.workflow.base import Check

        ratio = self.ratios[design[-1]].pop(0)
        if ratio is None:                # the check could not run (a truss's mesh over its limit)
            return Check(None, notes=["P2 check of the truss skipped: about 900,000 tetrahedra (limit 800,000)"])
        analysis = SimpleNamespace(stress_zone={"regular_at": np.array([0.0, 0.0, ratio])})
        return Check(SimpleNamespace(metrics={"max_von_mises_regular": ratio * self.limit, "volume": 1.0},
                                     analysis=analysis))


@pytest.mark.parametrize("repairs", [True, False])
def test_a_stalled_correction_gets_one_repair_from_the_best_round(tmp_path, repairs):
    """issue 22's loop: round 2 makes it worse (1.10 -> 1.12, a stall); with ``repairs`` the loop goes
    back to round 1's design and repairs it (-> 1.01, passes), else it stops and keeps round 1."""
    from stressform.workflow import _correction_loop

    problem = load_problem(plate_problem(tmp_path, "[verdict]\nmax_stress = 10e6\n"))
    wf = _ScriptedWorkflow([1.12], [1.01], repairs=repairs)
    wf.limit, _ = stress_limit(problem)
    start = ["initial"]
    wf.ratios["initial"] = [1.10]
    check = wf.verify(problem, start, None)
    rounds = []
    design, kept = _correction_loop(wf, problem, start, check, rounds, {}, lambda msg: None)
    ratios = [r["stress_ratio"] for r in rounds]
    if repairs:
        assert ratios == pytest.approx([1.10, 1.12, 1.01])
        assert rounds[1]["stalled"] and rounds[1]["repair_from_round"] == 1 and rounds[2]["kept"]
        assert wf.repaired_from == [start] and design == start + ["repair"]
    else:
        assert ratios == pytest.approx([1.10, 1.12]) and rounds[1]["stalled"] and rounds[0]["kept"]
        assert wf.repaired_from == [] and design == start
    # each round records where its regular maximum was (the check's stress_zone)
    assert [r["stress_at"][2] for r in rounds] == pytest.approx(ratios)


def test_a_round_whose_check_cannot_run_says_why(tmp_path):
    """A corrected design whose check does not run (truss-bar-torsion's round 3 on the graded mesh:
    over the tet limit) ends the loop with round 1 kept, and its entry says why (the check's note),
    instead of a row of nulls."""
    from stressform.workflow import _correction_loop

    problem = load_problem(plate_problem(tmp_path, "[verdict]\nmax_stress = 10e6\n"))
    wf = _ScriptedWorkflow([None], [])
    wf.limit, _ = stress_limit(problem)
    wf.ratios["initial"] = [1.30]
    said = []
    rounds = []
    design, _ = _correction_loop(wf, problem, ["initial"], wf.verify(problem, ["initial"], None), rounds, {},
                                 said.append)
    assert [r["stress_ratio"] for r in rounds] == [pytest.approx(1.30), None]
    assert rounds[0]["kept"] and design == ["initial"]
    assert "about 900,000 tetrahedra" in rounds[1]["unchecked"]
    assert any("round 2: not checked (P2 check of the truss skipped" in m for m in said)
