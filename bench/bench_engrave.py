"""`stressform run` on the engrave examples (paper 000 end to end) and one large analysis.

Per case, in a subprocess each (so the peak RSS is its own):

1. every shipped ``engrave-*`` example through ``stressform run`` (with the P2 solid check): the
   mean time per analysis split into evaluate Phi / assemble (K and the multigrid hierarchy) /
   solve (GMG-CG), gradients per iteration (result.json's timings; a GCMMA iteration evaluates
   one or more candidates, the "analyses"), MMA steps, iterations, peak memory,
   the predicted e/e0 (super-element grid) and the verified e/e0 (P2 solids, engraved part over
   the un-engraved shell) and the same-weight uniform wall's compliance over the part's;
2. ``large``: the chair at super elements of 0.55 mm (t / 3.6) with 1:27 background cubes (about 3M
   background elements), ``--no-verify``, ``max_iterations`` from ``--iterations`` (default 60;
   0 times only the un-engraved analysis and the start), the shipped stop rule. Issue targets:
   under 15 s per analysis, a 60-iteration run under 20 min.

Usage: .venv/bin/python bench/bench_engrave.py [case ...] [--iterations N] [--tolerance T]
(``--tolerance``: the large case's stop rule; 1e-9 runs all N iterations)
(cases: plate chair dome iwp catenoid large; appends a table to bench/results/engrave.md)
"""

from __future__ import annotations

import json
import platform
import re
import resource
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

HERE = Path(__file__).resolve().parent
EXAMPLES = HERE.parent / "src" / "stressform" / "examples"
CASES = ("plate", "chair", "dome", "iwp", "catenoid", "large")
CASE_TIMEOUT_S = 3600

#: The large case: the chair example at this super-element edge (mm; the wall is 2 mm) and ratio.
LARGE_RESOLUTION = 0.55
LARGE_RATIO = 3


def _problem_text(case: str, iterations: int, tolerance: float | None = None) -> tuple[str, list[str]]:
    """The problem file of ``case`` and the extra command-line flags."""
    if case != "large":
        return (EXAMPLES / f"engrave-{case}.toml").read_text(), []
    src = (EXAMPLES / "engrave-chair.toml").read_text()
    src = re.sub(r"max_iterations = \d+", f"max_iterations = {iterations}", src)
    if tolerance is not None:
        src = src.replace('method = "engrave"\n', f'method = "engrave"\ntolerance = {tolerance:g}\n')
    # the shipped stop rule: with GCMMA, iterations past convergence find no conservative descent and
    # would each spend GCMMA_MAX_INNER analyses on it, which no user run does
    src = src.replace('method = "engrave"\n', f'method = "engrave"\nresolution = {LARGE_RESOLUTION:.6f}\n'
                      f"ratio = {LARGE_RATIO}\n")
    src = src.split("[check]")[0]
    return src, ["--no-verify"]


def child(case: str, iterations: int, no_verify: bool = False, tolerance: float | None = None) -> None:
    """Run one case in this process and print its measurements as one JSON line."""
    import stressform
    from stressform.errors import StressformError

    with tempfile.TemporaryDirectory() as tmp:
        text, flags = _problem_text(case, iterations, tolerance)
        if no_verify and "--no-verify" not in flags:
            flags = [*flags, "--no-verify"]
        toml = Path(tmp) / f"engrave-{case}.toml"
        toml.write_text(text.replace('mesh = "engrave-', f'mesh = "{EXAMPLES.as_posix()}/engrave-'))
        out = Path(tmp) / "out"
        t0 = time.perf_counter()
        try:
            stressform.run(toml, out=out, verify="--no-verify" not in flags)
            rc = 0
        except StressformError as e:
            rc = e.exit_code
        wall = time.perf_counter() - t0
        if rc != 0:
            print(json.dumps({"case": case, "rc": rc}))
            return
        doc = json.loads((out / "result.json").read_text())
    me, hist, tim = doc["method"], doc["history"], doc["timings"]
    n_it = len(hist)
    # GCMMA: an iteration may evaluate several candidates (one analysis each); evaluate / assemble /
    # solve are per analysis, gradients per accepted iterate
    totals = tim.get("iterations", {})
    analyses = me.get("analyses", n_it)
    split = {k: totals.get(k, 0.0) / analyses for k in ("evaluate", "assemble", "solve")}
    split["gradient"] = totals.get("gradient", 0.0) / n_it
    ver = doc.get("verification") or {}
    print(json.dumps({
        "case": case, "rc": rc, "wall_s": wall, "pattern": me["pattern"], "dual": me["dual"],
        "cells": me["cells"], "super_elements": me["grid"]["super_elements"],
        "background": me["grid"]["background_elements"], "ratio": me["grid"]["ratio"],
        "iterations": me["iterations"], "status": me["status"], "analyses": analyses, "per_iteration": split,
        "analysis_s": split["evaluate"] + split["assemble"] + split["solve"],
        "mma_s": tim.get("iterations", {}).get("mma", 0.0) / max(n_it - 1, 1),
        "cg_iterations": sum(h["cg_iterations"] for h in hist) / n_it,
        "optimize_s": tim.get("optimize"), "solid_s": tim.get("solid"), "total_s": tim.get("total"),
        "verify_s": ver.get("time_s"), "e_pred": me["e_over_e0"], "e_verified": ver.get("e_over_e0"),
        "volume_over_solid": (ver.get("mesh") or {}).get("volume_over_solid"),
        "same_weight_ratio": (me.get("same_weight_uniform") or {}).get("compliance_ratio"),
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6}))


def run(case: str, iterations: int, no_verify: bool = False, tolerance: float | None = None) -> dict:
    """One case in a subprocess; when ``stressform run`` fails (a failing solid check, say) the
    case runs again with --no-verify and the row keeps the error."""
    cmd = [sys.executable, __file__, "--child", case, "--iterations", str(iterations)]
    if tolerance is not None:
        cmd += ["--tolerance", repr(tolerance)]
    if no_verify:
        cmd.append("--no-verify")
    p = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=CASE_TIMEOUT_S)
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
    if p.returncode or not lines:
        raise RuntimeError(f"{case}: exit {p.returncode}: {p.stderr.strip().splitlines()[-1:]}")
    row = json.loads(lines[-1])
    if row["rc"] != 0 and not no_verify:
        errors = [ln for ln in p.stderr.splitlines() if ln.startswith("error:")]
        row = run(case, iterations, no_verify=True, tolerance=tolerance)
        row["error"] = f"exit {json.loads(lines[-1])['rc']} with the solid check: " + (errors[-1] if errors else "?")
    return row


def _f(v, fmt: str) -> str:
    return "—" if v is None else format(v, fmt)


def table(rows: list[dict], iterations: int) -> str:
    head = ("| case | pattern | super elements / background | iterations | analyses | evaluate s | assemble s | solve s "
            "(CG its) | gradients s | MMA s | analysis s | optimize s | verify s | total s | peak RSS GB | "
            "e/e0 predicted | e/e0 verified | checked / solid volume | same-weight wall c / part c |\n"
            + "|---" * 19 + "|")
    out = [head]
    for r in rows:
        s = r["per_iteration"]
        name = r["case"] if r["case"] != "large" else f"large (chair, {LARGE_RESOLUTION:g} mm, {iterations} its)"
        out.append(
            f"| {name} | {r['pattern']}{' dual' if r['dual'] else ''} | {r['super_elements']:,} / "
            f"{r['background']:,} ({r['ratio']}) | {r['iterations']} ({r['status']}) | {r.get('analyses', '—')} | {s['evaluate']:.2f} | "
            f"{s['assemble']:.2f} | {s['solve']:.2f} ({r['cg_iterations']:.0f}) | {s['gradient']:.2f} | "
            f"{r['mma_s']:.2f} | {r['analysis_s']:.2f} | {_f(r['optimize_s'], '.0f')} | {_f(r['verify_s'], '.0f')} | "
            f"{r['wall_s']:.0f} | {r['peak_rss_gb']:.1f} | {r['e_pred']:.3f} | {_f(r['e_verified'], '.3f')} | "
            f"{_f(r['volume_over_solid'], '.3f')} | {_f(r.get('same_weight_ratio'), '.3f')} |")
    out += [f"\n- {r['case']}: `stressform run` {r['error']} (this row: --no-verify)" for r in rows if r.get("error")]
    return "\n".join(out)


def main(argv: list[str]) -> int:
    iterations = 60
    if "--iterations" in argv:
        k = argv.index("--iterations")
        iterations = int(argv[k + 1])
        argv = argv[:k] + argv[k + 2:]
    tolerance = None
    if "--tolerance" in argv:
        k = argv.index("--tolerance")
        tolerance = float(argv[k + 1])
        argv = argv[:k] + argv[k + 2:]
    if argv[:1] == ["--child"]:
        child(argv[1], iterations, no_verify="--no-verify" in argv, tolerance=tolerance)
        return 0
    cases = argv or list(CASES)
    rows = []
    for case in cases:
        r = run(case, iterations, tolerance=tolerance)
        print(json.dumps(r), flush=True)
        rows.append(r)
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    text = (f"\n## {stamp} — {platform.node()}, {platform.processor() or platform.machine()}, Python "
            f"{platform.python_version()}\n\nGCMMA outer iterations; evaluate / assemble / solve are means per "
            "analysis (every candidate of an iteration is one; analysis = their sum), gradients per "
            "iteration, CG iterations the mean over accepted iterates.\n\n" + table(rows, iterations) + "\n")
    res = HERE / "results" / "engrave.md"
    if not res.exists():
        res.write_text("# bench_engrave.py — `stressform run` on the engrave examples (paper 000)\n")
    with open(res, "a") as fh:
        fh.write(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
