"""Every shipped example through `stressform run` with its solid check: the verdict, the correction
loop's rounds (issue 22) and the time the loop adds.

Each example runs in its own subprocess (MKL's CNR mode, as the suite). One row per example:
verdict status, the failed checks, the verified regular stress over the limit per round, the
largest stress factor the loop applied, the run's seconds, the loop's seconds and their ratio to the
single pass (target: the whole run at most 2x the single pass), the largest displacement over its
limit, the volume the method saved, and the example's ``verdict.*`` [check] entries (issue 22 item 5:
"ok", the failing entries, or "-" where its table asserts no verdict), and the printed STL / 3MF
files of the verified design (issue 23: watertight, the bodies result.json states, 0644, the 3MF's
units, the input's size; tests/conftest.py printed_output_problems, read with trimesh). The table is
printed and appended to bench/results/verdicts.md; the exit status is 1 when an example's verdict.*
entry or its printed files fail.

Usage: .venv/bin/python bench/bench_verdicts.py [example ...]   (default: every shipped example;
``--quick``: the demo cases, table and compare-plate)
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CASE_TIMEOUT_S = 7200
CNR_ENV = {"MKL_CBWR": "AUTO", "MKL_DYNAMIC": "FALSE"}
QUICK = ["bracelet", "shelf-small", "engrave-plate", "truss-bar-coarse", "table", "compare-plate"]


def _child(name: str) -> dict:
    import stressform
    from stressform.errors import StressformError
    from stressform.examples import EXAMPLES_DIR
    from stressform.problem import check_failures, split_checks, tomllib

    with open(EXAMPLES_DIR / f"{name}.toml", "rb") as fh:
        _, verdict_checks = split_checks(tomllib.load(fh).get("check", {}))
    sys.path.insert(0, str(ROOT / "tests"))
    from conftest import printed_output_problems

    from stressform.problem import load_problem

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        try:
            res = stressform.run(EXAMPLES_DIR / f"{name}.toml", out=tmp)
        except StressformError as e:
            return {"name": name, "error": f"{type(e).__name__}: {e}", "seconds": time.perf_counter() - t0}
        r = res.result
        seconds = time.perf_counter() - t0
        printed = (printed_output_problems(Path(tmp), r, load_problem(EXAMPLES_DIR / f"{name}.toml"))
                   if "mesh" in r.get("outputs", {}) else None)
    v = r.get("verdict") or {}
    rounds = (r.get("correction") or {}).get("rounds", [])
    return {"name": name, "seconds": seconds, "status": v.get("status"),
            "failed": [c["name"] for c in v.get("checks", []) if c["pass"] is False],
            "stress": next((c for c in v.get("checks", []) if c["name"] == "stress"), None),
            "displacement": next((c for c in v.get("checks", []) if c["name"] == "displacement"), None),
            "saved": (r.get("method") or {}).get("volume_saved_fraction"),
            "check": check_failures(r, verdict_checks) if verdict_checks else None,
            "rounds": [{"round": x["round"], "ratio": x.get("stress_ratio"), "factor": x.get("stress_factor_max"),
                        "stalled": x.get("stalled", False)} for x in rounds],
            "correction_s": r.get("timings", {}).get("correction", 0.0), "printed": printed}


def _row(d: dict) -> str:
    if "error" in d:
        return f"| {d['name']} | error | {d['error'][:90]} | | | {d['seconds']:.0f} | | | | | | |"
    ratios = " → ".join(f"{x['ratio']:.3f}" + (" (stalled)" if x["stalled"] else "")
                        for x in d["rounds"] if x["ratio"] is not None)
    if not ratios and d["stress"] and d["stress"]["limit"]:
        ratios = f"{d['stress']['value'] / d['stress']['limit']:.3f} ({d['stress'].get('source')})"
    factor = max((x["factor"] or 1.0 for x in d["rounds"]), default=1.0)
    single = d["seconds"] - d["correction_s"]
    disp = d.get("displacement")
    disp = f"{disp['value'] / disp['limit']:.3f}" if disp and disp["limit"] else "-"
    saved = f"{d['saved']:.3f}" if d.get("saved") is not None else "-"
    check = "-" if d.get("check") is None else "ok" if not d["check"] else "FAILED: " + "; ".join(d["check"])
    printed = "-" if d.get("printed") is None else "ok" if not d["printed"] else "; ".join(d["printed"])
    return (f"| {d['name']} | {d['status']} | {', '.join(d['failed']) or '-'} | {ratios or '-'} | {factor:.3f} | "
            f"{d['seconds']:.0f} | {d['correction_s']:.0f} | {d['seconds'] / max(single, 1e-9):.2f} | {disp} | "
            f"{saved} | {check} | {printed} |")


def main(argv: list[str]) -> int:
    if argv and argv[0] == "--child":
        print(json.dumps(_child(argv[1])))
        return 0
    sys.path.insert(0, str(ROOT / "src"))
    from stressform.examples import list_examples

    names = QUICK if argv == ["--quick"] else (argv or list_examples())
    head = ("| example | verdict | failed checks | regular stress / limit per round | largest stress factor | "
            "run s | loop s | run / single pass | displacement / limit | volume saved | [check] verdict.* | printed files |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|")
    out = HERE / "results" / "verdicts.md"
    if not out.exists():
        out.write_text("# Verdicts of the shipped examples (bench/bench_verdicts.py)\n")
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    with open(out, "a") as fh:       # each row as it is measured: a long sweep keeps what it did
        fh.write(f"\n## {stamp} — {platform.node()}, {os.cpu_count()} cores\n\n"
                 "`stressform run` with the solid check; the verdict's stress is the verified regular maximum "
                 "(docs/verdict.md); the correction loop runs for the stress-limited methods that have one.\n\n"
                 + head + "\n")
    print(head, flush=True)
    failed = []
    for name in names:
        env = {**os.environ, **CNR_ENV}
        try:
            p = subprocess.run([sys.executable, __file__, "--child", name], capture_output=True, text=True,
                               timeout=CASE_TIMEOUT_S, env=env)
            d = json.loads(p.stdout.strip().splitlines()[-1]) if p.returncode == 0 and p.stdout.strip() else \
                {"name": name, "error": (p.stderr.strip().splitlines() or ["no output"])[-1], "seconds": 0.0}
        except subprocess.TimeoutExpired:
            d = {"name": name, "error": f"timeout after {CASE_TIMEOUT_S} s", "seconds": CASE_TIMEOUT_S}
        row = _row(d)
        print(row, flush=True)
        with open(out, "a") as fh:
            fh.write(row + "\n")
        if "error" in d or d.get("check") or d.get("printed"):
            failed.append(name)
    if failed:
        print(f"verdict.* [check] entries or printed files not met (or the run failed): {', '.join(failed)}",
              file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
