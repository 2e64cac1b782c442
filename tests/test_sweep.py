"""``stressform sweep`` (issue 28): the variants of a sweep file on Dask -- real local clusters and a
separately started scheduler and worker, no mocks -- and the sweep file's parsing and validation
(docs/sweep.md). The problem is the 100 x 20 mm test plate (tests/conftest.py, 160 triangles), so
each variant takes a few seconds."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import stressform
from stressform.cli import main
from stressform.errors import InputError
from stressform.problem import problem_toml, tomllib
from stressform.report.sweep import pareto_front
from stressform.workflow.sweep import THREAD_ENV, read_rows
from stressform.workflow.sweep_spec import set_key

from conftest import thickness_plate_problem

#: The figures a sweep row takes from a run's result.json (verified solid, baseline, verdict).
FIGURES = ("mass", "volume", "compliance", "max_von_mises_regular", "max_von_mises", "max_displacement")
#: Tolerance of a sweep row against the single run of its variant: the same code on the same
#: input; only the solver's thread count differs (one per worker against the test process's),
#: which moves the last digits of PARDISO's sums.
SAME_RUN_RTOL = 1e-9


def _sweep_file(folder: Path, axes: str, extra: str = "", problem: str = "plate.toml") -> Path:
    path = folder / "sweep.toml"
    path.write_text(f'[sweep]\nproblem = "{problem}"\n{extra}\n[sweep.axes]\n{axes}\n')
    return path


#: Two tip loads x three stress limits (the acceptance sweep).
AXES_6 = '"loads.tip.force" = [[0, 0, -5.0], [0, 0, -8.0]]\n"optimize.max_stress" = [15e6, 20e6, 30e6]'
#: Four variants of the plate, unverified (the cluster tests check the machinery, not the figures).
AXES_4 = '"optimize.max_stress" = { start = 15e6, stop = 30e6, num = 4 }'


@pytest.fixture
def plate(tmp_path):
    """The thickness plate (verified runs) in its own folder."""
    folder = tmp_path / "problem"
    folder.mkdir()
    thickness_plate_problem(folder, 20e6)
    return folder


@pytest.fixture
def quick_plate(tmp_path):
    """The thickness plate without its solid check."""
    folder = tmp_path / "problem"
    folder.mkdir()
    thickness_plate_problem(folder, 20e6, "verify = false")
    return folder


def test_six_variants_on_two_workers_equal_their_single_runs(plate, tmp_path, capsys):
    """Acceptance: 2 loads x 3 stress limits on a LocalCluster of 2 workers give 6 rows, each with the
    figures of ``stressform run`` on that variant's problem file (written into its folder)."""
    out = tmp_path / "sweep"
    rc = main(["sweep", str(_sweep_file(plate, AXES_6)), "-o", str(out), "--workers", "2"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "local Dask cluster: 2 worker processes" in err and "dashboard: http://" in err
    assert "6 done, 0 running, 0 failed, 0 to go" in err
    rows = read_rows(out)
    assert [r["variant"] for r in rows] == [f"v0{i}" for i in range(6)]
    grid = [(f, s) for f in ([0, 0, -5.0], [0, 0, -8.0]) for s in (15e6, 20e6, 30e6)]
    assert [(r["loads.tip.force"], r["optimize.max_stress"]) for r in rows] == grid
    for row in rows:
        assert row["exit_code"] == 0 and row["error"] is None and row["verified"] and row["method"] == "thickness"
        folder = out / row["variant"]
        alone = tmp_path / "single" / row["variant"]
        assert main(["run", str(folder / "plate.toml"), "-o", str(alone), "--quiet"]) == 0
        single = json.loads((alone / "result.json").read_text())
        checked = single["verification"]["metrics"]
        for key in FIGURES:
            assert row[key] == pytest.approx(checked[key], rel=SAME_RUN_RTOL), (row["variant"], key)
        assert row["compliance_ratio"] == pytest.approx(single["baseline"]["compliance_ratio"], rel=SAME_RUN_RTOL)
        assert row["max_stress_ratio"] == pytest.approx(single["baseline"]["max_stress_ratio"], rel=SAME_RUN_RTOL)
        assert row["verdict"] == single["verdict"]["status"] and row["baseline"] == single["baseline"]["kind"]
        assert row["stress_limit"] == row["optimize.max_stress"] and row["time_s"] > 0
        # the worker's own outputs came back as files
        assert json.loads((folder / "result.json").read_text())["verification"]["metrics"]["mass"] == row["mass"]
        assert (folder / "report.html").is_file() and (folder / "thickened.stl").is_file()
    # sweep.csv holds the same rows; sweep.html links every variant's report and loads nothing
    csv_lines = (out / "sweep.csv").read_text().splitlines()
    assert len(csv_lines) == 7 and csv_lines[0].startswith("variant,loads.tip.force,optimize.max_stress,verdict")
    assert csv_lines[1].split(",")[0] == "v00" and float(csv_lines[1].split('"')[2].split(",")[1]) == 15e6
    html = (out / "sweep.html").read_text()
    assert all(f'href="v0{i}/report.html"' in html for i in range(6))
    assert "<svg" in html and "table class=\"sortable\"" in html
    assert 'src="http' not in html and 'href="http' not in html and "default-src 'none'" in html


def _solver_threads() -> dict:
    """In a worker: its thread settings (environment and numba's count)."""
    import numba

    return {**{k: os.environ.get(k) for k in THREAD_ENV}, "numba": numba.get_num_threads()}


def test_a_worker_killed_mid_sweep_is_replaced_and_the_sweep_completes(quick_plate, tmp_path):
    """A worker process killed (SIGKILL) while it runs a variant: the scheduler reruns the variant on
    another worker (the nanny restarts the dead one) and every row finishes."""
    import distributed

    killed = {}

    def progress(msg):
        if "done," in msg and not killed:
            client = distributed.default_client()          # the sweep's own client
            pids = client.run(os.getpid)
            killed["threads"] = client.run(_solver_threads)
            busy = {addr: list(keys) for addr, keys in client.processing().items() if keys}
            if busy:                                       # else: at the next finished variant
                addr = next(iter(busy))
                killed["pid"], killed["keys"] = pids[addr], busy[addr]
                os.kill(killed["pid"], signal.SIGKILL)

    res = stressform.sweep(_sweep_file(quick_plate, AXES_4), out=tmp_path / "sweep", workers=2, progress=progress)
    assert killed, "no worker was killed"
    # every worker runs its solvers on one thread (THREAD_ENV, numba once loaded)
    assert all(t == {**THREAD_ENV, "numba": 1} for t in killed["threads"].values()), killed["threads"]
    assert len(res.rows) == 4 and res.failed == []
    assert all(r["exit_code"] == 0 and r["verdict"] in ("pass", "fail", "unverified") for r in res.rows)
    lost = [r for r in res.rows if any(k.startswith(f"stressform-variant-{r['variant']}-") for k in killed["keys"])]
    assert lost and all(not r["worker"].endswith(f":{killed['pid']}") for r in lost)


def test_resume_after_an_interrupt_runs_only_the_missing_variants(quick_plate, tmp_path, capsys):
    """An interrupt after the first finished variant leaves its row; ``--resume`` runs the other
    three and keeps that one's files; a second resume has nothing to run (and starts no cluster)."""
    sweep = _sweep_file(quick_plate, AXES_4)
    out = tmp_path / "sweep"

    def interrupt(msg):
        if "done," in msg:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        stressform.sweep(sweep, out=out, workers=2, progress=interrupt)
    first = read_rows(out)
    assert len(first) == 1 and first[0]["exit_code"] == 0
    done = first[0]["variant"]
    stamp = (out / done / "result.json").stat().st_mtime_ns
    res = stressform.sweep(sweep, out=out, workers=2, resume=True)
    assert res.skipped == [done] and sorted(res.ran) == sorted({"v00", "v01", "v02", "v03"} - {done})
    assert [r["variant"] for r in read_rows(out)] == ["v00", "v01", "v02", "v03"]
    assert (out / done / "result.json").stat().st_mtime_ns == stamp
    assert main(["sweep", str(sweep), "-o", str(out), "--resume"]) == 0
    err = capsys.readouterr().err
    assert "4 finished before, 0 to run" in err and "Dask cluster" not in err


def test_resume_reruns_changed_and_lost_variants(quick_plate, tmp_path):
    """A row counts as finished for ``--resume`` only with the same problem and mesh (its sha) and
    an exit code a rerun would repeat (0, 2, 3); exit 1 (a bug, a lost task) runs again."""
    from stressform.workflow.sweep import finished_rows, write_tables

    sweep = stressform.load_sweep(_sweep_file(quick_plate, AXES_4))
    rows = [{"variant": v.name, "sha": v.sha, "exit_code": code} for v, code in zip(sweep.variants, (0, 2, 3, 1))]
    write_tables(tmp_path, rows)
    assert sorted(finished_rows(tmp_path, sweep)) == ["v00", "v01", "v02"]
    edited = stressform.load_sweep(_sweep_file(quick_plate, AXES_4 + '\n"loads.tip.force.2" = [-6.0]'))
    assert finished_rows(tmp_path, edited) == {}
    (quick_plate / "plate.obj").write_text((quick_plate / "plate.obj").read_text() + "\n")   # the mesh changed
    assert finished_rows(tmp_path, stressform.load_sweep(_sweep_file(quick_plate, AXES_4))) == {}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_separately_started_scheduler_and_worker_by_address(quick_plate, tmp_path, capsys):
    """``--scheduler`` connects to a ``dask scheduler`` and ``dask worker`` started apart (their own
    processes, random free ports, stopped at the end); the worker runs in a folder of its own and,
    with ``--outputs-url``, writes the variants' folders there itself (fsspec, here file://)."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    src = str(Path(stressform.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [src, os.environ.get("PYTHONPATH")]))}
    elsewhere = tmp_path / "worker-home"
    elsewhere.mkdir()
    dask = [sys.executable, "-m", "dask"]
    procs = [subprocess.Popen(dask + ["scheduler", "--host", "127.0.0.1", "--port", str(port), "--dashboard-address",
                                      f"127.0.0.1:{_free_port()}"], env=env, cwd=elsewhere,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen(dask + ["worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
                                      env=env, cwd=elsewhere, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        sweep = _sweep_file(quick_plate, '"optimize.max_stress" = [20e6, 30e6]')
        out, remote = tmp_path / "sweep", tmp_path / "remote"
        url = remote.as_uri()
        assert main(["sweep", str(sweep), "-o", str(out), "--scheduler", address, "--outputs-url", url]) == 0
        err = capsys.readouterr().err
        assert f"connected to the Dask scheduler at {address}" in err
        rows = read_rows(out)
        assert [r["exit_code"] for r in rows] == [0, 0] and [r["optimize.max_stress"] for r in rows] == [20e6, 30e6]
        assert all(r["worker"].split(":")[-1] not in ("", str(os.getpid())) for r in rows)
        for r in rows:
            assert r["report"] == f"{url}/{r['variant']}/report.html"
            assert json.loads((remote / r["variant"] / "result.json").read_text())["metrics"]["mass"] == r["mass"]
            assert sorted(p.name for p in (out / r["variant"]).iterdir()) == ["plate.toml"]
        assert f'href="{url}/v00/report.html"' in (out / "sweep.html").read_text()
        # --workers sizes the local cluster only
        assert main(["sweep", str(sweep), "-o", str(out), "--scheduler", address, "--workers", "2"]) == 2
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.parametrize("url, expected", [("memory://x", "a memory filesystem lives in one process"),
                                           ("nosuchprotocol://x", "give a URL fsspec can write")])
def test_outputs_url_the_workers_cannot_write_exits_2(quick_plate, tmp_path, capsys, url, expected):
    sweep = _sweep_file(quick_plate, '"optimize.max_stress" = [20e6]')
    assert main(["sweep", str(sweep), "-o", str(tmp_path / "o"), "--outputs-url", url]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"error: --outputs-url {url}: ") and expected in err[-1]
    assert not (tmp_path / "o" / "sweep.parquet").exists()


def test_no_scheduler_at_the_address_exits_2(quick_plate, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("stressform.workflow.sweep.CONNECT_TIMEOUT_S", 2)     # not the 20 s a cluster gets
    sweep = _sweep_file(quick_plate, '"optimize.max_stress" = [20e6]')
    t0 = time.perf_counter()
    rc = main(["sweep", str(sweep), "-o", str(tmp_path / "o"), "--scheduler", f"tcp://127.0.0.1:{_free_port()}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err[-1].startswith("error: --scheduler tcp://127.0.0.1:") and "no Dask scheduler" in err[-1]
    assert time.perf_counter() - t0 < 30


@pytest.mark.parametrize("axes, extra, expected", [
    ('"optimize.max_stress" = [20e6, -1.0]', "",
     r"variant v01 \(optimize\.max_stress = -1\): plate\.toml: optimize\.max_stress"),
    ('"loads.tip.force" = [[0, 0, -5.0], [0, -5.0]]', "",
     r"variant v01 \(loads\.tip\.force = \[0, -5\]\): plate\.toml: loads\[0\]\.force: expected a list of 3 numbers"),
    ('"optimize.max_stres" = [20e6]', "", r"variant v00 .*optimize\.max_stres"),
    ('"loads.nope.force" = [[0, 0, 1.0]]', "", r'sweep\.axes\."loads\.nope\.force": plate\.toml has no load named '
                                              r"'nope' \(its loads: tip\)"),
    ('"optimize.max_stress" = [20e6, 30e6]\n"loads.tip.force" = [[0, 0, -5.0]]', 'mode = "zip"',
     r'mode = "zip" .* "optimize\.max_stress": 2, "loads\.tip\.force": 1'),
    ('"optimize.max_stress" = { start = 1e6, stop = 2e6 }', "", r"a range needs num .* or step"),
    ('"optimize.max_stress" = [20e6]', 'mode = "sample"', r"sweep\.samples: mode = \"sample\" needs samples"),
    ('"optimize.max_stress" = [20e6]', 'mode = "grd"', r"sweep\.mode: "),
    ('"geometry.mesh" = ["plate.obj", "nope.obj"]', "",
     r"variant v01 \(geometry\.mesh = \"nope\.obj\"\): plate\.toml: geometry\.mesh: file 'nope\.obj' not found"),
])
def test_validation_exits_2_naming_the_variant_and_key_before_anything_runs(plate, tmp_path, capsys, axes, extra,
                                                                             expected):
    import re

    out = tmp_path / "never"
    rc = main(["sweep", str(_sweep_file(plate, axes, extra)), "-o", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and err.startswith("error: sweep.toml: "), err
    assert re.search(expected, err), err
    assert not out.exists()


def test_every_failing_variant_is_counted(plate):
    sweep = _sweep_file(plate, '"optimize.max_stress" = [-1.0, -2.0, -3.0, -4.0, -5.0, 20e6]')
    with pytest.raises(InputError, match=r"variant v00 .*variant v02 .*; 2 more variants fail too \(5 of 6 variants"):
        stressform.load_sweep(sweep)


def test_grid_zip_ranges_and_named_items(plate):
    """Grid order (first axis slowest), zip, ranges by num / step / log (integer ends give integers),
    a load by its name or index and one component of a vector by its index."""
    grid = stressform.load_sweep(_sweep_file(plate, '"optimize.max_stress" = [1e7, 2e7]\n'
                                                    '"loads.tip.force.2" = { start = -4.0, stop = -2.0, step = 1.0 }'))
    assert [tuple(v.params.values()) for v in grid.variants] == [(1e7, -4.0), (1e7, -3.0), (1e7, -2.0), (2e7, -4.0),
                                                                 (2e7, -3.0), (2e7, -2.0)]
    assert grid.variants[4].problem["loads"][0]["force"] == [0, 0, -3.0]
    assert grid.variants[4].problem["optimize"]["max_stress"] == 2e7 and len({v.sha for v in grid.variants}) == 6
    zipped = stressform.load_sweep(_sweep_file(plate, '"optimize.max_stress" = { start = 1e6, stop = 1e8, num = 3, '
                                                      'scale = "log" }\n"loads.0.force" = [[0, 0, -1.0], [0, 0, -2.0], '
                                                      '[0, 0, -3.0]]\n"optimize.max_iterations" = '
                                                      '{ start = 10, stop = 20, num = 3 }', 'mode = "zip"'))
    assert [v.params["optimize.max_stress"] for v in zipped.variants] == pytest.approx([1e6, 1e7, 1e8])
    assert [v.params["optimize.max_iterations"] for v in zipped.variants] == [10, 15, 20]
    assert all(type(v.params["optimize.max_iterations"]) is int for v in zipped.variants)
    assert zipped.variants[2].problem["loads"][0]["force"] == [0, 0, -3.0]
    (plate / "other.obj").write_bytes((plate / "plate.obj").read_bytes() + b"\n")
    meshes = stressform.load_sweep(_sweep_file(plate, '"geometry.mesh" = ["plate.obj", "other.obj"]'))
    assert [v.mesh_path.name for v in meshes.variants] == ["plate.obj", "other.obj"]
    assert meshes.variants[0].sha != meshes.variants[1].sha


def test_latin_hypercube_sample_is_stratified_and_repeatable(plate):
    """``sample``: each of the N strata of every axis holds one variant (Latin hypercube), the same
    seed gives the same variants, a list axis is sampled among its values."""
    axes = ('"optimize.max_stress" = { start = 10e6, stop = 30e6 }\n'
            '"loads.tip.force.2" = { start = -8.0, stop = -2.0 }\n"material.preset" = ["ABS", "PLA"]')
    one = stressform.load_sweep(_sweep_file(plate, axes, 'mode = "sample"\nsamples = 8\nseed = 3'))
    two = stressform.load_sweep(_sweep_file(plate, axes, 'mode = "sample"\nsamples = 8\nseed = 3'))
    assert [v.params for v in one.variants] == [v.params for v in two.variants] and len(one.variants) == 8
    stress = np.array([v.params["optimize.max_stress"] for v in one.variants])
    assert np.all((stress >= 10e6) & (stress <= 30e6))
    assert sorted(np.floor((stress - 10e6) / 20e6 * 8).astype(int)) == list(range(8))
    assert sorted(v.params["material.preset"] for v in one.variants) == ["ABS"] * 4 + ["PLA"] * 4
    other = stressform.load_sweep(_sweep_file(plate, axes, 'mode = "sample"\nsamples = 8\nseed = 4\n'
                                                           'sampling = "random"'))
    assert [v.params for v in other.variants] != [v.params for v in one.variants]


def test_set_key_names_what_does_not_resolve():
    data = {"loads": [{"name": "tip", "force": [0, 0, 1]}], "optimize": {"method": "thickness"}}
    set_key(data, "verdict.safety_factor", 2.0, "p.toml")
    set_key(data, "loads.tip.force.0", 5.0, "p.toml")
    assert data["verdict"] == {"safety_factor": 2.0} and data["loads"][0]["force"] == [5.0, 0, 1]
    with pytest.raises(ValueError, match="optimize.method is a value"):
        set_key(data, "optimize.method.x", 1, "p.toml")
    with pytest.raises(ValueError, match=r"no support named 'wall' \(its supports have no names\)"):
        set_key({"supports": [{"fix": "all"}]}, "supports.wall.fix", "pin", "p.toml")


def test_problem_toml_reads_back_as_the_same_tables(plate):
    data = tomllib.loads((plate / "plate.toml").read_text())
    data["optimize"]["nested"] = {"a": [1, 2.5e-7, True], "b c": "x\"y"}
    data["loads"].append({"name": "two", "select": {"all_of": [{"box": {"min": [0, 0, 0], "max": [1, 1, 1]}}]},
                          "pressure": float("inf")})
    assert tomllib.loads(problem_toml(data)) == data


def test_pareto_front_keeps_the_points_no_other_point_beats_on_both():
    mass = [1.0, 2.0, 3.0, 1.5, 2.5, np.nan]
    compliance = [5.0, 3.0, 1.0, 6.0, 3.5, 0.1]
    assert pareto_front(mass, compliance).tolist() == [0, 1, 2]


def test_the_front_is_of_the_passing_variants_else_of_all_that_ran():
    from stressform.report.sweep import front_candidates, sweep_html

    rows = [{"variant": f"v0{i}", "verdict": v, "exit_code": c, "method": "thickness", "mass": m, "compliance": m,
             "max_von_mises_regular": 1e7, "report": None} for i, (v, c, m) in
            enumerate([("pass", 0, 2e-3), ("fail", 0, 1e-3), ("error", 3, None), ("pass", 0, 3e-3)])]
    assert front_candidates(rows)[0].tolist() == [0, 3]
    unverified = [dict(r, verdict="unverified" if r["exit_code"] == 0 else "error") for r in rows]
    assert front_candidates(unverified)[0].tolist() == [0, 1, 3]
    page = sweep_html(rows, [], "t")
    assert "Pareto front: v00</figcaption>" in page and "of the passing variants" in page


#: Clicks a header of sweep.html's table twice and records the variants' order each time.
_CLICK_SCRIPT = """<script>
document.addEventListener("DOMContentLoaded", function () {
  var table = document.querySelector("table.sortable"), heads = table.tHead.rows[0].cells, seen = [];
  var col = Array.prototype.findIndex.call(heads, function (h) { return h.textContent.indexOf("mass") === 0; });
  for (var k = 0; k < 2; k++) {
    heads[col].click();
    seen.push(Array.prototype.map.call(table.tBodies[0].rows, function (r) { return r.cells[0].textContent; }).join(","));
  }
  document.body.dataset.sorted = seen.join("|");
});
</script></body>"""


def test_sweep_html_sorts_by_a_clicked_column_and_loads_nothing_in_chromium(tmp_path):
    """In headless Chromium the table sorts by mass on a click (ascending, then descending, the
    variant without a mass last both times), and the page requests no resource."""
    from test_report import CHROMIUM_FLAGS, _chromium

    from stressform.report.sweep import sweep_html

    exe = _chromium()
    rows = [{"variant": f"v0{i}", "verdict": v, "exit_code": c, "method": "thickness", "mass": m, "compliance": 1.0,
             "max_von_mises_regular": 1e7, "report": f"v0{i}/report.html", "optimize.max_stress": 2e7}
            for i, (v, c, m) in enumerate([("pass", 0, 2e-3), ("fail", 0, 1e-3), ("error", 3, None),
                                           ("pass", 0, 3e-3)])]
    page = tmp_path / "sweep.html"
    page.write_text(sweep_html(rows, ["optimize.max_stress"], "t").replace("</body>", _CLICK_SCRIPT))
    dom = subprocess.run([exe, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=3000",
                          "--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=60)
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert 'data-sorted="v01,v00,v03,v02|v03,v00,v01,v02"' in dom.stdout, dom.stdout[-800:]
    bad = [ln for ln in dom.stderr.splitlines() if "Failed to load resource" in ln or "net::ERR" in ln]
    assert not bad, bad


def test_rows_of_a_sweep_table_read_back(tmp_path):
    """sweep.parquet's columns keep their types (lists of numbers, numbers, text), mixed ones as JSON."""
    from stressform.workflow.sweep import write_tables

    rows = [{"variant": "v00", "loads.tip.force": [0, 0, -5.0], "optimize.max_stress": 2e7, "m": "auto", "x": None},
            {"variant": "v01", "loads.tip.force": [0, 0, -8.0], "optimize.max_stress": 3e7, "m": 3.0, "x": 1}]
    write_tables(tmp_path, rows)
    back = pq.read_table(tmp_path / "sweep.parquet").to_pylist()
    assert back[1]["loads.tip.force"] == [0, 0, -8.0] and back[0]["optimize.max_stress"] == 2e7
    assert [r["m"] for r in back] == ['"auto"', "3.0"] and [r["x"] for r in back] == [None, 1]
    assert (tmp_path / "sweep.csv").read_text().splitlines()[1] == 'v00,"[0, 0, -5.0]",20000000.0,auto,'
