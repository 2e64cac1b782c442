"""`stressform run` on the reinforce examples (paper 001 end to end, issue 5).

Per case, in a subprocess each (peak RSS is its own):

1. `stressform run` with the example as shipped (exact volume model, eq. 1): step times (Michell
   field, completion, layout, local-global optimization, inflation, verification), the blocks'
   largest stress ratio in the beam model after post-processing, the verified compliance of the
   printed part and of the uniform shell of the same volume (c_eq / c, paper Table 2), and how
   closely the check's solid follows the printed one (volume_over_solid);
2. the same problem with ``volume_model = "convex"`` (narrow beams, sum w h l), no verification:
   its block volume against the exact model's (paper Fig. 24: up to 44% more material).

The default cases are the four shipped examples of the issue (``pipe`` is the elbow held at its
inlet) and ``pipe-straight``, the straight tube whose hoop membrane bounds what any design can gain
(Jensen, docs/methods/reinforce.md).

``bowl-10k`` (named explicitly, not in the default set) is the issue's performance case: the bowl
example's problem on ``bowl_mesh(50, 1.75)`` (10,282 triangles) at ``cell_size = 2.0`` (about 2,300
cells) with the default ``max_height`` (half a cell); targets: local-global under 10 s, the whole
``run`` under 3 min.

3. ``--steps``: paper 001 Table 1's step size s and iteration count k (``optimize.step_size``,
   ``optimize.iterations``) against today's undamped loop (s = 1, stop at the 1e-3 volume change),
   in the method's own model (no verification): the blocks' volume after the repair, the largest
   block stress ratio, the local steps + repair rounds and the optimization time, per case. The
   variants: undamped; the paper's (s, k) for the case (Table 1: shelf 0.5 / 60, bowl 0.2 / 32,
   pipe 0.2 / 82, beetle 0.5 / 50); s = 0.5 with the tolerance stop.

Usage: .venv/bin/python bench/bench_reinforce.py [--steps] [case ...]   (appends to bench/results/reinforce.md)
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
CASES = ("shelf", "bowl", "pipe", "beetle", "pipe-straight")
PERFORMANCE_CASE = "bowl-10k"
CASE_TIMEOUT_S = 1800
#: Paper 001 Table 1: (step size s, iterations k) of the models we ship.
PAPER_STEPS = {"shelf": (0.5, 60), "bowl": (0.2, 32), "pipe": (0.2, 82), "beetle": (0.5, 50)}
STEP_CASES = ("shelf", "bowl", "pipe")


def publish(results: str, title: str, head: str, rows: list[str], machine: str = "") -> str:
    """Print a markdown section ``## title, <UTC stamp> (<host>, 2 cores, <machine>)`` with the table
    ``head`` + ``rows`` and append it to bench/results/<results>; returns its text."""
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    text = (f"\n## {title}, {stamp} ({platform.node() or 'vm'}, 2 cores, {machine or 'Python ' + platform.python_version()})"
            f"\n\n{head}\n" + "\n".join(rows) + "\n")
    print(text)
    with open(HERE / "results" / results, "a") as fh:
        fh.write(text)
    return text


def step_variants(example: str) -> list[tuple[str, dict]]:
    """(label, extra [optimize] keys) of the --steps study for ``example``."""
    s, k = PAPER_STEPS.get(example, (0.5, 50))
    return [("undamped (s = 1, tolerance)", {}), (f"paper (s = {s:g}, k = {k})", {"step_size": s, "iterations": k}),
            ("s = 0.5, tolerance", {"step_size": 0.5, "max_iterations": 100})]


def run_case(example: str, volume_model: str, extra: dict | None = None) -> dict:
    import stressform
    from stressform.errors import StressformError

    with tempfile.TemporaryDirectory() as tmp:
        perf = example == PERFORMANCE_CASE
        src = (EXAMPLES / ("bowl" if perf else example)).with_suffix(".toml").read_text()
        if perf:
            from stressform.geometry.mesh_io import write_mesh
            from stressform.geometry.primitives import bowl_mesh
            write_mesh(Path(tmp) / "bowl.obj", *bowl_mesh(50.0, 1.75))
            src = re.sub(r"^cell_size = .*$", "cell_size = 2.0", src, flags=re.M)
            src = re.sub(r"^max_height = .*\n", "", src, flags=re.M)
        # meshes named relative to the examples folder (the beetle's shared mesh) keep resolving
        src = re.sub(r'^mesh = "(\.\./[^"]+)"', lambda m: f'mesh = "{(EXAMPLES / m.group(1)).resolve()}"', src,
                     flags=re.M)
        args = []
        if volume_model == "convex":
            src = src.replace('method = "reinforce"', 'method = "reinforce"\nvolume_model = "convex"')
            args = ["--no-verify"]
        if extra is not None:                   # the --steps study: the method's own model only
            for key in extra:
                src = re.sub(rf"^{key} = .*\n", "", src, flags=re.M)
            src = src.replace('method = "reinforce"', 'method = "reinforce"\n' +
                              "".join(f"{k} = {v}\n" for k, v in extra.items()))
            args = ["--no-verify"]
        problem = Path(tmp) / f"{example}.toml"
        problem.write_text(src)
        for mesh in EXAMPLES.glob(f"{example}.*"):
            if mesh.suffix != ".toml":
                (Path(tmp) / mesh.name).write_bytes(mesh.read_bytes())
        t0 = time.perf_counter()
        try:
            stressform.run(problem, out=Path(tmp) / "out", verify="--no-verify" not in args)
            rc = 0
        except StressformError as e:
            rc = e.exit_code
        wall = time.perf_counter() - t0
        if rc:
            return {"rc": rc}
        r = json.loads((Path(tmp) / "out" / "result.json").read_text())
    return {"rc": 0, "wall_s": wall, "result": {k: r.get(k) for k in ("method", "baseline", "verification",
                                                                        "timings", "model")},
            "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6}


def _child(name: str, model: str, extra: dict | None = None) -> dict:
    try:
        p = subprocess.run([sys.executable, __file__, "--child", name, model, json.dumps(extra)],
                           capture_output=True, text=True, timeout=CASE_TIMEOUT_S)
        line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
        return json.loads(line[-1][7:]) if line else {"rc": p.returncode, "err": p.stderr.strip()[-300:]}
    except subprocess.TimeoutExpired:
        return {"rc": "timeout"}


def main(argv: list[str]) -> None:
    if argv[:1] == ["--child"]:
        print("RESULT " + json.dumps(run_case(argv[1], argv[2], json.loads(argv[3]))))
        return
    if argv[:1] == ["--steps"]:
        steps_study(argv[1:] or list(STEP_CASES))
        return
    rows = []
    for name in argv or CASES:
        ex, cv = _child(name, "exact"), _child(name, "convex")
        if ex.get("rc") != 0 or cv.get("rc") != 0:
            rows.append(f"| {name} | failed (exact {ex.get('rc')}, convex {cv.get('rc')}: "
                        f"{ex.get('err', '')}{cv.get('err', '')}) |" + " |" * 16)
            print(rows[-1], flush=True)
            continue
        r, rc = ex["result"], cv["result"]
        me, t = r["method"], r["timings"]
        ver, base = r.get("verification") or {}, r.get("baseline") or {}
        rows.append(
            f"| {name} | {me['layout']['cells']:,} | {me['sub_cells']:,} | {t.get('method_michell', 0):.1f} | "
            f"{t.get('method_layout', 0) + t.get('method_completion', 0):.1f} | {t.get('method_optimization', 0):.1f} | "
            f"{me['iterations']} + {me['repair_iterations']} | {t.get('method_inflation', 0):.1f} | "
            f"{t.get('verify', 0):.1f} | {ex['wall_s']:.0f} | {me['max_stress_ratio']:.4f} | "
            f"{me['volume_blocks'] * 1e9:,.0f} | {rc['method']['volume_blocks'] * 1e9:,.0f} | "
            f"{rc['method']['volume_blocks'] / me['volume_blocks']:.2f} | {me['volume_printed'] * 1e9:,.0f} | "
            f"{ver.get('mesh', {}).get('volume_over_solid', float('nan')):.3f} | "
            f"{base.get('compliance_ratio', float('nan')):.3f} | {base.get('max_stress_ratio', float('nan')):.3f} | "
            f"{ex['peak_rss_gb']:.1f} |")
        print(rows[-1], flush=True)
    head = ("| case | cells | sub-cells | Michell s | completion + layout s | optimization s | iterations + repair | "
            "inflation s | verify s | total s | max block σ/σ0 | blocks mm³ (exact) | blocks mm³ (convex run) | "
            "convex / exact | printed mm³ | checked / printed volume | c_eq / c | stress ratio (uniform / part) | "
            "peak RSS GB |\n" + "|---" * 19 + "|")
    publish("reinforce.md", "`stressform run` on the reinforce examples", head, rows)


def steps_study(cases: list[str]) -> None:
    """Part 3: Table 1's s and k against the undamped loop (module docstring)."""
    rows = []
    for name in cases:
        base = None                          # the undamped variant's volume (the first one)
        for i, (label, extra) in enumerate(step_variants(name)):
            r = _child(name, "exact", extra)
            if r.get("rc") != 0:
                rows.append(f"| {name} | {label} | failed ({r.get('rc')}: {r.get('err', '')}) |" + " |" * 5)
                print(rows[-1], flush=True)
                continue
            me, t = r["result"]["method"], r["result"]["timings"]
            vol = me["volume_blocks"]
            base = vol if i == 0 else base
            ratio = f"{vol / base:.3f}" if base else "–"
            rows.append(f"| {name} | {label} | {vol * 1e9:,.1f} | {ratio} | {me['max_stress_ratio']:.4f} | "
                        f"{me['iterations']} + {me['repair_iterations']} | {t.get('method_optimization', 0):.1f} |")
            print(rows[-1], flush=True)
    head = ("| case | variant | blocks mm³ (model, repaired) | / undamped | max block σ/σ0 | local steps + repair | "
            "optimization s |\n" + "|---" * 7 + "|")
    publish("reinforce.md", "Table 1's step size s and iteration count k against the undamped loop", head, rows,
            "method's model, no verification")


if __name__ == "__main__":
    main(sys.argv[1:])
