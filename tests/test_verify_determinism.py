"""The solid check of a closed (non-extruded) mesh repeats (issue 22, item 6): fTetWild runs in a
fresh process with its shuffle seed fixed, so the same part gives the same tet mesh and the same
figures in one process and across processes; its check mesh is refined until the compliance is
within 2% of one refinement finer."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import numpy as np
import pytest

import stressform
from stressform import verification
from stressform.geometry.tetrahedralize import tetrahedralize
from stressform.problem import load_problem

from conftest import REPO, write_obj

# A 40 x 10 x 10 mm ABS bar clamped at x = 0 with 100 N down on its end face: fTetWild's envelope
# moves the end faces by up to 0.3 mm, hence the 0.5 mm selector tolerance.
BOX = """
[geometry]
mesh = "box.obj"
kind = "solid"
units = "mm"
[material]
preset = "ABS"
[[supports]]
name = "wall"
select = { extreme = { axis = "x", side = "min", tol = 0.5 } }
fix = "all"
[[loads]]
name = "tip"
select = { extreme = { axis = "x", side = "max", tol = 0.5 } }
force = [0, 0, -100.0]
"""
FIGURES = ("compliance", "max_von_mises", "max_displacement", "volume")
LINUX_X86 = sys.platform == "linux" and platform.machine() == "x86_64"


def box_surface() -> tuple[np.ndarray, np.ndarray]:
    """A closed 40 x 10 x 10 box (mm): 8 vertices, 12 outward triangles."""
    V = np.array([[x, y, z] for x in (0.0, 40.0) for y in (0.0, 10.0) for z in (0.0, 10.0)])
    F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],
                  [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return V, F


@pytest.fixture(scope="module")
def box(tmp_path_factory):
    d = tmp_path_factory.mktemp("box")
    write_obj(d / "box.obj", *box_surface())
    (d / "box.toml").write_text(BOX)
    return d


def figures(result: dict) -> tuple:
    v = result["verification"]
    return (v["mesh"]["tetrahedra"], v["convergence"]["tetrahedra"],
            *(result["metrics"][k] for k in FIGURES), v["convergence"]["compliance"])


def cli_run(box, name: str) -> dict:
    """result.json of `stressform verify --json` in a fresh process without MKL's CNR variables
    (the command sets them)."""
    env = {k: v for k, v in os.environ.items() if k not in ("MKL_CBWR", "MKL_DYNAMIC")}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "src"), env.get("PYTHONPATH", "")])
    run = subprocess.run([sys.executable, "-m", "stressform", "verify", str(box / "box.toml"), str(box / "box.obj"),
                          "-o", str(box / name), "--json", "--quiet"], capture_output=True, text=True, env=env,
                         check=True)
    return json.loads(run.stdout)


@pytest.mark.skipif(not LINUX_X86, reason="fTetWild's seed is fixed on Linux x86-64 only")
def test_verify_repeats_and_converges_in_one_process(box):
    """Five checks of the same box in one process: the same check meshes and figures, to the bit.
    The reported compliance is within 2% of one refinement finer (edge / sqrt 2), as the
    convergence block says, with each level built."""
    runs = [stressform.verify(box / "box.toml", box / "box.obj", out=box / f"api{i}").result for i in range(5)]
    assert all(figures(r) == figures(runs[0]) for r in runs[1:]), [figures(r) for r in runs]
    c, m = runs[0]["verification"]["convergence"], runs[0]["verification"]["mesh"]
    assert c["converged"] is True and not c["capped_by_size"]
    assert c["compliance_change"] < verification.CONVERGENCE_TOLERANCE == 0.02
    assert c["compliance_change"] == pytest.approx(abs(c["compliance"] - runs[0]["metrics"]["compliance"])
                                                   / c["compliance"])
    assert c["edge_length"] == pytest.approx(m["edge_length"] / 2**0.5)
    assert [lv["tetrahedra"] for lv in c["levels"]][-2:] == [m["tetrahedra"], c["tetrahedra"]]
    assert m["edge_length"] == pytest.approx(0.010)  # the measured wall: 10 mm


@pytest.mark.skipif(not LINUX_X86, reason="fTetWild's seed is fixed on Linux x86-64 only")
def test_verify_repeats_across_processes(box):
    """`stressform verify --json` in two fresh processes gives the same figures."""
    assert figures(cli_run(box, "cli0")) == figures(cli_run(box, "cli1"))


def test_refinement_stops_at_the_size_limit(box, monkeypatch):
    """A tolerance no mesh meets: refinement stops before a mesh would pass MAX_CHECK_TETRAHEDRA
    (tets grow ~2.8x a level), says so, and reports the coarser mesh of the last pair."""
    monkeypatch.setattr(verification, "CONVERGENCE_TOLERANCE", 1e-12)
    monkeypatch.setattr(verification, "MAX_CHECK_TETRAHEDRA", 2000)
    V, F = box_surface()
    ver = verification.verify_mesh(load_problem(box / "box.toml"), V, F)
    c = ver.convergence
    assert c["converged"] is False and c["capped_by_size"] is True
    assert c["levels"][-1]["tetrahedra"] * 2**1.5 > 2000 and len(c["levels"]) >= 2
    assert ver.mesh["tetrahedra"] == c["levels"][-2]["tetrahedra"] and c["tetrahedra"] == c["levels"][-1]["tetrahedra"]
    assert any("did not converge" in n for n in ver.notes)


@pytest.mark.skipif(not LINUX_X86, reason="fTetWild's seed is fixed on Linux x86-64 only")
def test_tetrahedralize_repeats_whatever_ran_before():
    """fTetWild keeps state between calls in one process (a second 3 mm mesh after a 5 mm one
    differed from the first); each call runs in a fresh process, so the same call gives the same
    arrays whatever ran before."""
    V, F = box_surface()
    first = tetrahedralize(V, F, 3.0)
    tetrahedralize(V, F, 5.0)
    again = tetrahedralize(V, F, 3.0)
    assert np.array_equal(first[0], again[0]) and np.array_equal(first[1], again[1])


@pytest.mark.skipif(not LINUX_X86, reason="fTetWild's seed is fixed on Linux x86-64 only")
def test_ftetwild_build_imports_the_random_device():
    """The installed pytetwild draws its seed through std::random_device (what the worker fixes):
    a build that stops doing so needs the worker looked at again."""
    from pytetwild import PyfTetWildWrapper

    from stressform.geometry.ftetwild_worker import RANDOM_DEVICE_SYMBOL, import_slots

    assert len(import_slots(PyfTetWildWrapper.__file__, RANDOM_DEVICE_SYMBOL)) == 1
