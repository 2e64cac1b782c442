"""The public Python API (issue 21): ``import stressform`` is enough to run a shipped example, the
command line is not loaded on the way, and ``python -m stressform`` is the command line."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

import stressform
from stressform.errors import InputError
from stressform.examples import EXAMPLES_DIR


def _python(code: str, *args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=cwd,
                          env=os.environ.copy(), timeout=600)


def test_run_a_shipped_example_without_the_command_line(tmp_path):
    """A fresh interpreter: ``stressform.run`` on the Scordelis-Lo roof, then no ``stressform.cli``
    (nor argparse's parser of it) among the loaded modules; the probe matches the roof's benchmark
    value (0.3024, MacNeal & Harder 1985, within the example's own 3 % check)."""
    code = ("import json, sys, stressform\n"
            "r = stressform.run(sys.argv[1], out=sys.argv[2])\n"
            "print(json.dumps({'cli': 'stressform.cli' in sys.modules, 'command': r.result['command'],\n"
            "                  'w': r.result['probes']['free-edge-mid']['displacement'][2],\n"
            "                  'outputs': sorted(r.outputs)}))\n")
    proc = _python(code, str(EXAMPLES_DIR / "scordelis-lo.toml"), str(tmp_path / "out"))
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["cli"] is False and got["command"] == "run"
    assert got["w"] == pytest.approx(-0.3024, rel=0.03)
    assert got["outputs"] == ["ply", "report", "vtu"]
    assert (tmp_path / "out" / "result.json").is_file()


def test_python_dash_m_is_the_command_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "stressform", "--help"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0
    for command in ("run", "analyze", "verify", "compare", "sweep", "field", "serve", "demo", "examples"):
        assert command in proc.stdout
    bad = subprocess.run([sys.executable, "-m", "stressform", "run", str(tmp_path / "missing.toml")],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "not found" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_the_package_exports_the_api():
    for name in ("load_problem", "analyze", "run", "verify", "field", "compare", "load_sweep", "sweep", "RunResult"):
        assert callable(getattr(stressform, name)), name
    with pytest.raises(AttributeError):
        stressform.no_such_function  # noqa: B018


def test_load_problem_from_a_dict_names_a_bad_key():
    with pytest.raises(InputError, match=r"geometry\.kind"):
        stressform.load_problem({"geometry": {"mesh": "x.obj", "kind": "plate", "units": "mm"}})


def test_resume_of_a_method_that_cannot_resume_is_refused(tmp_path):
    """``--resume`` on truss (it does not checkpoint) is an InputError (exit 2) saying so, before
    any work is done."""
    with pytest.raises(InputError, match="cannot resume"):
        stressform.run(EXAMPLES_DIR / "truss-bar-bending.toml", out=tmp_path, resume=True)
    assert not any(tmp_path.iterdir())
    from stressform.cli import main

    assert main(["run", str(EXAMPLES_DIR / "truss-bar-bending.toml"), "-o", str(tmp_path), "--resume", "--quiet"]) == 2


@pytest.mark.parametrize("sub", ["", "sub"])
def test_an_output_path_that_is_a_file_exits_2_before_any_work(tmp_path, capsys, sub):
    """Issue 23, class 1: ``-o somefile`` and ``-o somefile/sub`` are bad input (exit 2, one line
    naming the path), found before the problem is solved (no result.json anywhere)."""
    from stressform.cli import main

    (tmp_path / "somefile").write_text("not a folder")
    out = tmp_path / "somefile" / sub if sub else tmp_path / "somefile"
    rc = main(["run", str(EXAMPLES_DIR / "scordelis-lo.toml"), "-o", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "-o/--out" in err and "file" in err and str(out) in err
    assert not list(tmp_path.rglob("result.json"))
    assert main(["examples", "bracelet", str(out)]) == 2
    assert "examples NAME DIR" in capsys.readouterr().err
