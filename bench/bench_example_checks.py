"""The shipped examples that tests/test_examples.py skips for time, against their [check] tables.

The suite skips examples that read a shared mesh and those in its ``SLOW_EXAMPLES`` (minutes each
even without the solid check). This script runs them as the test would
(``stressform run --no-verify``), each in a subprocess, and checks the same tables
(:func:`stressform.problem.check_failures`); it prints one row per example (seconds, peak RSS,
checks held / failed (with the printed STL / 3MF files' problems: watertight, bodies, 0644, units,
tests/conftest.py printed_output_problems), and whether its figures equal those c1a197e's command line recorded in
tests/data/example_metrics.json, issue 21's "behaviour unchanged", under MKL's CNR mode) and
appends the table to bench/results/examples.md.

Usage: .venv/bin/python bench/bench_example_checks.py [example ...]   (default: every skipped one)
"""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CASE_TIMEOUT_S = 3600
CNR_ENV = {"MKL_CBWR": "AUTO", "MKL_DYNAMIC": "FALSE"}


def skipped_by_the_suite() -> list[str]:
    sys.path.insert(0, str(ROOT / "tests"))
    from test_examples import SLOW_EXAMPLES

    from stressform.examples import EXAMPLES_DIR, list_examples
    from stressform.problem import tomllib

    out = []
    for name in list_examples():
        with open(EXAMPLES_DIR / f"{name}.toml", "rb") as fh:
            mesh = tomllib.load(fh)["geometry"]["mesh"]
        if name in SLOW_EXAMPLES or (EXAMPLES_DIR / mesh).resolve().parent != EXAMPLES_DIR.resolve():
            out.append(name)
    return out


def _child(name: str) -> dict:
    import stressform
    from stressform.errors import StressformError
    from stressform.examples import EXAMPLES_DIR
    from stressform.problem import check_failures, tomllib

    with open(EXAMPLES_DIR / f"{name}.toml", "rb") as fh:
        checks = tomllib.load(fh).get("check", {})
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        try:
            stressform.run(EXAMPLES_DIR / f"{name}.toml", out=tmp, verify=False)
            rc = 0
        except StressformError as e:
            rc = e.exit_code
        seconds = time.perf_counter() - t0
        result = json.loads((Path(tmp) / "result.json").read_text()) if rc == 0 else None
        failures = check_failures(result, checks) if rc == 0 else []
        sys.path.insert(0, str(ROOT / "tests"))
        from conftest import printed_output_problems
        from stressform.problem import load_problem

        if rc == 0 and "mesh" in result.get("outputs", {}):      # issue 23: the printed files
            failures += printed_output_problems(Path(tmp), result, load_problem(EXAMPLES_DIR / f"{name}.toml"))
    from test_examples import STORED, stored_figure_differences

    stored = None if name not in STORED or result is None else stored_figure_differences(result, STORED[name])
    return {"rc": rc, "seconds": seconds, "checks": len(checks), "failures": failures, "stored": stored,
            "rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20}


def run(name: str) -> dict:
    # MKL's reproducible mode, as the suite and tests/data/example_metrics.json's recording
    p = subprocess.run([sys.executable, __file__, "--child", name], capture_output=True, text=True,
                       timeout=CASE_TIMEOUT_S, check=False, env=os.environ | CNR_ENV)
    lines = [x for x in p.stdout.splitlines() if x.startswith("{")]
    if not lines:
        return {"rc": p.returncode, "seconds": float("nan"), "checks": 0,
                "failures": [p.stderr.strip().splitlines()[-1] if p.stderr.strip() else "no output"], "rss_gb": 0.0}
    return json.loads(lines[-1])


def main(argv: list[str]) -> int:
    if argv[:1] == ["--child"]:
        print(json.dumps(_child(argv[1])))
        return 0
    names = argv or skipped_by_the_suite()
    lines = [f"\n## Example checks skipped by the suite (bench_example_checks.py), "
             f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC ({platform.node()}, Python {platform.python_version()})\n",
             "| example | run s (--no-verify) | peak RSS GB | checks | result | c1a197e's figures (CNR, 1e-9) |",
             "|---|---|---|---|---|---|"]
    print("\n".join(lines[1:]), flush=True)
    bad = 0
    for name in names:
        r = run(name)
        ok = r["rc"] == 0 and not r["failures"] and not r.get("stored")
        bad += not ok
        verdict = "ok" if r["rc"] == 0 and not r["failures"] else (
            f"exit {r['rc']}" if r["rc"] else "FAILED: " + "; ".join(r["failures"]))
        same = ("not recorded" if r.get("stored") is None else "equal" if not r["stored"]
                else f"{len(r['stored'])} differ: " + "; ".join(r["stored"][:3]))
        row = f"| {name} | {r['seconds']:.0f} | {r['rss_gb']:.1f} | {r['checks']} | {verdict} | {same} |"
        lines.append(row)
        print(row, flush=True)
    with open(HERE / "results" / "examples.md", "a") as fh:
        fh.write("\n".join(lines) + "\n")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
