"""`stressform field` end to end (reinforce step 1, paper 001 §6) on the shipped problems.

Cases: shelf (1,920 triangles), bowl (4,960), beetle (shared mesh, 2,053 triangles, 23 pieces) and
bunny (the shared 69k-triangle bunny of the bunny-ear example; its [optimize] is the thickness
method's, so the field uses the reinforce defaults: cell size 0.05 x diagonal). Each runs the
command in a subprocess (peak RSS is its own) and reports the Michell cone program (iterations,
time, status), the completion and layout times and the layout statistics of issue 4's acceptance.

Usage: .venv/bin/python bench/bench_reinforce_field.py [case ...]   (appends to bench/results/field.md)
"""

from __future__ import annotations

import json
import platform
import resource
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

HERE = Path(__file__).resolve().parent
EXAMPLES = HERE.parent / "src" / "stressform" / "examples"
CASES = {"shelf": "shelf", "bowl": "bowl", "beetle": "beetle", "bunny": "bunny-ear"}
CASE_TIMEOUT_S = 1500


def run_case(example: str) -> dict:
    import stressform
    from stressform.errors import StressformError

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        try:
            stressform.field(EXAMPLES / f"{example}.toml", out=tmp)
            rc = 0
        except StressformError as e:
            rc = e.exit_code
        wall = time.perf_counter() - t0
        if rc:
            return {"rc": rc}
        r = json.loads((Path(tmp) / "result.json").read_text())
    me = r["method"]
    return {"rc": 0, "wall_s": wall, "triangles": r["model"]["elements"], "solver": me["michell_solver"],
            "timings": r["timings"], "layout": me["layout"], "singularities": len(me["singularities"]),
            "guide_dev": me["field_deviation_from_guide_deg"],
            "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6}


def main(argv: list[str]) -> None:
    if argv[:1] == ["--child"]:
        print("RESULT " + json.dumps(run_case(argv[1])))
        return
    names = argv or list(CASES)
    rows = []
    for name in names:
        try:
            p = subprocess.run([sys.executable, __file__, "--child", CASES[name]], capture_output=True, text=True,
                               timeout=CASE_TIMEOUT_S)
            line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
            res = json.loads(line[-1][7:]) if line else {"rc": p.returncode, "err": p.stderr.strip()[-300:]}
        except subprocess.TimeoutExpired:
            res = {"rc": "timeout"}
        if res.get("rc") != 0:
            rows.append(f"| {name} | failed ({res.get('rc')}: {res.get('err', '')}) | | | | | | | | | | | |")
        else:
            s, t, st = res["solver"], res["timings"], res["layout"]
            rows.append(f"| {name} | {res['triangles']:,} | {s['iterations']} | {s['solve_time_s']:.2f} | {s['status']} | "
                        f"{t.get('completion', 0):.2f} | {t.get('layout', 0):.2f} | {res['wall_s']:.1f} | {st['cells']:,} | "
                        f"{100 * st['quad_fraction']:.1f}% | {st['mean_alignment_deg']:.2f} | {st['median_edge_over_H']:.3f} | "
                        f"{st['t_junctions']} | {st['area_error']:.1e} | {res['singularities']} | {res['guide_dev']:.1f} | "
                        f"{res['peak_rss_gb']:.2f} |")
        print(rows[-1], flush=True)
    head = ("| case | triangles | cone iterations | cone s | status | completion s | layout s | total s | cells | quads | "
            "mean dev. deg | median edge/H | T-junctions | area error | singular vertices | dev. from guide deg | "
            "peak RSS GB |\n" + "|---" * 17 + "|")
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    text = (f"\n## `stressform field` end to end, {stamp} ({platform.node() or 'vm'}, 2 cores, "
            f"Python {platform.python_version()})\n\n{head}\n" + "\n".join(rows) + "\n")
    print(text)
    with open(HERE / "results" / "field.md", "a") as fh:
        fh.write(text)


if __name__ == "__main__":
    main(sys.argv[1:])
