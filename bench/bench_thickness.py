"""Thickness method benchmark (issue: method `thickness`, paper 003 Table 3).

Cases, each in its own subprocess (so peak memory is that case's):

* ``table-13k``: the shipped table problem on table_mesh(48) (13,288 triangles; paper: 12,768,
  11 patches, 9.12 s), ``alternate = true`` and ``false``;
* ``bracelet``: the shipped bracelet (6,360 triangles; paper: 1 patch, 3 iterations, 1.9 s);
* ``bunny-69k``: the shipped bunny-ear problem (69k triangles, 10 patches);
* ``bunny-278k``: the same bunny split once (midpoint subdivision, 278k triangles; paper's bunny:
  255k triangles, 10 patches, 5,406 s) under the paper's 40 N (the example carries 34 N), patches
  mode and vertex mode (the paper could not run it).

Each prints and records iterations, time per iteration, optimization and total time (setup,
segmentation, SLP, final analysis and extrusion; the solid verification is timed separately for
the table), volume saved against the problem's own thickness, final max stress / limit, the
thickness-gradient norm and peak RSS.

Usage: .venv/bin/python bench/bench_thickness.py [case ...]   (appends to bench/results/thickness.md)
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
EXAMPLES = HERE.parent / "src" / "stressform" / "examples"
CASES = ["table-13k", "table-13k-joint", "bracelet", "bunny-69k", "bunny-278k", "bunny-278k-vertex"]


#: The paper's bunny load (paper 003 Fig. 7: 40 N on the ear tip); the shipped example carries 34 N
#: (its [check] table and verdict), the paper-sized cases the paper's.
PAPER_BUNNY_FORCE = "force = [0.0, 0.0, -40.0]"


def _problem_copy(name: str, folder: Path, mesh: Path | None = None, extra: str = "",
                  replace: tuple[str, str] | None = None) -> Path:
    text = (EXAMPLES / f"{name}.toml").read_text()
    if replace is not None:
        if replace[0] not in text:
            raise SystemExit(f"{name}.toml no longer has {replace[0]!r}: update bench_thickness.py")
        text = text.replace(replace[0], replace[1])
    src_mesh = text.split('mesh = "', 1)[1].split('"', 1)[0]
    target = mesh if mesh is not None else (EXAMPLES / src_mesh).resolve()
    text = text.replace(f'mesh = "{src_mesh}"', f'mesh = "{target.as_posix()}"')
    if extra:
        text = text.replace('method = "thickness"', 'method = "thickness"\n' + extra)
    out = folder / f"{name}.toml"
    out.write_text(text)
    return out


def _write_obj(path: Path, V, F) -> None:
    from stressform.geometry.mesh_io import write_mesh

    write_mesh(path, V, F)


def prepare(case: str, folder: Path) -> tuple[Path, bool]:
    """Problem file of ``case`` (and whether to verify the result)."""
    from stressform.geometry.primitives import table_mesh

    if case.startswith("table-13k"):
        V, F = table_mesh(48)
        _write_obj(folder / "table48.obj", V, F)
        extra = "alternate = false" if case.endswith("joint") else ""
        return _problem_copy("table", folder, folder / "table48.obj", extra), False
    if case == "bracelet":
        return _problem_copy("bracelet", folder), False
    if case == "bunny-69k":
        return _problem_copy("bunny-ear", folder), False
    if case.startswith("bunny-278k"):
        import numpy as np

        from stressform.geometry.mesh_io import read_mesh
        from stressform.geometry.repair import repair_mesh
        from stressform.verification import subdivide_sheets

        mesh = read_mesh(HERE.parent.parent / "shared" / "meshes" / "stanford-bunny.obj")
        V, F, _ = repair_mesh(mesh.vertices, mesh.faces, kind="shell", split_non_manifold=False, fill=False)
        F2, (V2,) = subdivide_sheets(F, [V])
        _write_obj(folder / "bunny278k.obj", np.asarray(V2), F2)
        # vertex mode: at most 30 iterations (each: a factorization at 835k DOFs + 32 adjoint solves)
        extra = 'mode = "vertex"\nmax_iterations = 30' if case.endswith("vertex") else ""
        return _problem_copy("bunny-ear", folder, folder / "bunny278k.obj", extra,
                             replace=("force = [0.0, 0.0, -34.0]", PAPER_BUNNY_FORCE)), False
    raise SystemExit(f"unknown case {case!r}; cases: {', '.join(CASES)}")


def run_case(case: str) -> dict:
    """Run one case in this process; returns its figures."""
    from stressform.methods.thickness.pipeline import optimize
    from stressform.problem import load_problem

    with tempfile.TemporaryDirectory() as tmp:
        path, verify = prepare(case, Path(tmp))
        problem = load_problem(path)
        t0 = time.perf_counter()
        res = optimize(problem, progress=lambda m: print(f"  [{time.perf_counter() - t0:7.1f} s] {m}",
                                                         file=sys.stderr, flush=True))
        total = time.perf_counter() - t0
        slp = [h for h in res.history if h.get("phase") != "restore"]
        out = {"case": case, "triangles": int(len(res.final.model.elements)),
               "patches": res.method["patches"], "own_vertices": res.method["transitional_vertices"],
               "iterations": res.method["iterations"], "status": res.method["status"],
               "per_iteration_s": sum(h["seconds"] for h in slp) / max(len(slp), 1),
               "phase_s": {ph: (sum(h["seconds"] for h in slp if h["phase"] == ph),
                                sum(1 for h in slp if h["phase"] == ph)) for ph in ("patch", "transition", "joint")},
               "setup_s": res.timings.get("setup", float("nan")) + res.timings.get("segmentation", 0.0)
                          + res.timings.get("bounds", 0.0),
               "finish_s": res.timings.get("extrude", float("nan")),
               "volume_final": res.method["volume_final"],
               "optimize_s": res.timings.get("optimize", float("nan")), "total_s": total,
               "saved": res.method["volume_saved_fraction"], "max_stress_ratio": res.method["max_stress_ratio"],
               "gradient_norm": res.method["thickness_gradient_norm"], "solves": res.method["solves"]}
        if case == "bunny-69k":   # the shipped example's [check] table (tests/test_examples.py skips it)
            from stressform.problem import check_failures, split_checks

            # the method's entries (bench/bench_verdicts.py asserts the verdict.* ones on the verified run)
            bad = check_failures({"method": res.method}, split_checks(problem.check or {})[0])
            out["check"] = "ok" if not bad else "FAILED " + ", ".join(bad)
        if verify:
            from stressform.verification import extruded_sheets, verify_extruded

            t1 = time.perf_counter()
            top, bottom = extruded_sheets(res.solid_vertices, res.extrusion, len(res.t_vertex))
            ver = verify_extruded(problem, res.model.elements, top, bottom, shell_model=res.model)
            out["verify_s"] = time.perf_counter() - t1
            out["solid_max_vm_over_shell"] = ver.metrics["max_von_mises"] / res.final.metrics["max_von_mises"]
        out["peak_rss_gb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
        return out


def main(argv: list[str]) -> None:
    if argv and argv[0] == "--case":
        print(json.dumps(run_case(argv[1])))
        return
    cases = argv or CASES
    rows = []
    for case in cases:
        print(f"{case} ...", file=sys.stderr, flush=True)
        proc = subprocess.run([sys.executable, __file__, "--case", case], capture_output=True, text=True,
                              env=dict(os.environ))
        sys.stderr.write(proc.stderr[-4000:])
        if proc.returncode != 0:
            rows.append({"case": case, "status": f"failed ({proc.returncode})"})
            continue
        rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    head = ("| case | triangles | patches + own vertices | iterations | status | s / iteration | optimize s | "
            "total s | verify s | volume saved | max stress / limit | solid / shell max vM | grad norm | peak RSS GB |")
    lines = [head, "|" + "---|" * 14]
    split = ["| case | setup + segmentation s | patch iterations (s each) | transition iterations (s each) | "
             "joint iterations (s each) | final analysis + extrusion s | final volume m^3 | solves |", "|" + "---|" * 8]
    for r in rows:
        if "phase_s" not in r:
            continue
        ph = r["phase_s"]
        cell = lambda k: f"{ph[k][1]} ({ph[k][0] / ph[k][1]:.2f})" if ph[k][1] else "0"  # noqa: E731
        split.append(f"| {r['case']} | {r['setup_s']:.1f} | {cell('patch')} | {cell('transition')} | {cell('joint')} | "
                     f"{r['finish_s']:.1f} | {r['volume_final']:.5g} | {r['solves']} |")
    f = lambda v, p=3: "–" if v is None else (f"{v:.{p}g}" if isinstance(v, float) else str(v))  # noqa: E731
    for r in rows:
        if "triangles" not in r:
            lines.append(f"| {r['case']} | {r['status']} |" + " |" * 12)
            continue
        lines.append(f"| {r['case']} | {r['triangles']:,} | {r['patches']} + {r['own_vertices']:,} | {r['iterations']} | "
                     f"{r['status']} | {f(r['per_iteration_s'])} | {f(r['optimize_s'])} | {f(r['total_s'])} | "
                     f"{f(r.get('verify_s'))} | {100 * r['saved']:.1f}% | {r['max_stress_ratio']:.4f} | "
                     f"{f(r.get('solid_max_vm_over_shell'))} | {f(r['gradient_norm'])} | {f(r['peak_rss_gb'])} |")
    lines += [""] + split
    lines += [f"\n[check] of {r['case']}: {r['check']}" for r in rows if "check" in r]
    table = "\n".join(lines)
    print(table)
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    with open(HERE / "results" / "thickness.md", "a") as fh:
        fh.write(f"\n## {stamp} ({platform.node()}, {os.cpu_count()} cores, {platform.python_version()})\n\n"
                 f"{table}\n")


if __name__ == "__main__":
    main(sys.argv[1:])
