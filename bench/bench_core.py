"""Core benchmark: assembly, solve and peak memory for shells and P2 solids (issue: core).

Shell meshes of about 10k, 100k and 1M triangles (a cylindrical roof, clamped at both ends, self
weight) and P2-tet boxes of about 100k and 1M DOFs (cantilever, tip load). Each case runs in its own
subprocess so its peak resident memory (ru_maxrss) is its own. SuperLU is timed on the same systems
up to the largest size it finishes within SUPERLU_LIMIT_S, and the ratio SuperLU / chosen solver is
printed. Also an end-to-end `stressform analyze` of a 100k-triangle shell problem file.

Usage: .venv/bin/python bench/bench_core.py [--quick]
Appends a markdown table with machine info to bench/results/core.md.
"""

from __future__ import annotations

import argparse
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
SUPERLU_LIMIT_S = 300.0


def run_case(spec: dict) -> dict:
    """Run inside the child process: build, assemble, solve, stress; returns timings."""
    import numpy as np

    from stressform.fem import shell as shell_fem
    from stressform.fem import tet as tet_fem
    from stressform.fem.assembly import AssemblyPattern, node_dofs
    from stressform.geometry.primitives import box_tet_mesh, cylinder_patch_mesh
    from stressform.linalg import make_solver, rigid_body_modes

    out: dict = {"case": spec["name"]}
    # load the compiled (numba) kernels once, so the timings below are warm
    Vw, Fw = cylinder_patch_mesh(1.0, 1.0, 30.0, 2, 2)
    shell_fem.shell_element_stiffness(Vw, Fw, 0.01, 2e9, 0.35)
    pw, tw = box_tet_mesh((1.0, 1.0, 1.0), (1, 1, 1))
    tet_fem.tet_element_stiffness(*tet_fem.p2_tets(pw, tw), 2e9, 0.35)
    t0 = time.perf_counter()
    if spec["kind"] == "shell":
        n = spec["n"]
        V, F = cylinder_patch_mesh(1.0, 2.0, 60.0, n, n)
        t = 0.01
        out["elements"] = len(F)
        t1 = time.perf_counter()
        Ke = shell_fem.shell_element_stiffness(V, F, t, 2e9, 0.35)
        t2 = time.perf_counter()
        pat = AssemblyPattern(node_dofs(F, 6), 6 * len(V))
        t3 = time.perf_counter()
        K = pat.matrix(Ke)
        t4 = time.perf_counter()
        ends = np.flatnonzero(np.isclose(V[:, 1], 0) | np.isclose(V[:, 1], 2.0))
        fixed = np.zeros(6 * len(V), bool)
        fixed[(ends[:, None] * 6 + np.arange(6)).ravel()] = True
        f = np.zeros(6 * len(V))
        f[2::6] = -1.0
        dpn, hint, points, elements = 6, "surface", V, F
    else:
        nx = spec["n"]
        pts, tets = box_tet_mesh((4.0, 1.0, 1.0), (4 * nx, nx, nx))
        t1 = time.perf_counter()
        P2, T2 = tet_fem.p2_tets(pts, tets)
        out["elements"] = len(T2)
        Ke = tet_fem.tet_element_stiffness(P2, T2, 2e9, 0.35)
        t2 = time.perf_counter()
        pat = AssemblyPattern(node_dofs(T2, 3), 3 * len(P2))
        t3 = time.perf_counter()
        K = pat.matrix(Ke)
        t4 = time.perf_counter()
        ends = np.flatnonzero(np.isclose(P2[:, 0], 0))
        fixed = np.zeros(3 * len(P2), bool)
        fixed[(ends[:, None] * 3 + np.arange(3)).ravel()] = True
        f = np.zeros(3 * len(P2))
        tip = np.flatnonzero(np.isclose(P2[:, 0], 4.0))
        f[tip * 3 + 2] = -1.0 / len(tip)
        dpn, hint, points, elements = 3, "volume", P2, T2
    del Ke
    free = np.flatnonzero(~fixed)
    Kff = K[free][:, free].tocsr()
    t5 = time.perf_counter()
    solver = make_solver(spec["solver"], Kff.shape[0], Kff.nnz,
                         near_null_space=rigid_body_modes(points, dpn)[free], dimension_hint=hint)
    solver.factorize(Kff)
    x = solver.solve(f[free])
    t6 = time.perf_counter()
    u = np.zeros(K.shape[0])
    u[free] = x
    if spec["kind"] == "shell":
        shell_fem.shell_stresses(points, elements, 0.01, u, 2e9, 0.35)
    else:
        tet_fem.tet_stresses(points, elements, u, 2e9, 0.35)
    t7 = time.perf_counter()
    out.update(dofs=int(K.shape[0]), mesh_s=t1 - t0, element_s=t2 - t1, pattern_s=t3 - t2, sum_s=t4 - t3,
               assemble_s=t4 - t1, solve_s=t6 - t5, stress_s=t7 - t6, total_s=t7 - t0,
               solver=solver.name, residual=float(solver.info.relative_residual),
               elements_per_s=out["elements"] / (t4 - t1), compliance=float(f @ u))
    return out


def run_analyze_e2e(n: int) -> dict:
    """Child: write a 100k-triangle roof problem and time `stressform analyze` end to end."""
    import stressform
    from stressform.geometry.primitives import cylinder_patch_mesh

    tmp = Path(tempfile.mkdtemp())
    V, F = cylinder_patch_mesh(1.0, 2.0, 60.0, n, n)
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in V] + [f"f {a+1} {b+1} {c+1}" for a, b, c in F]
    (tmp / "roof.obj").write_text("\n".join(lines) + "\n")
    (tmp / "roof.toml").write_text("""
[geometry]
mesh = "roof.obj"
kind = "shell"
units = "m"
thickness = 0.01
[material]
preset = "PETG"
[[supports]]
name = "ends"
select = { any_of = [ { extreme = { axis = "y", side = "min" } }, { extreme = { axis = "y", side = "max" } } ] }
fix = "all"
[[loads]]
name = "weight"
select = "all"
gravity = [0, 0, -9.81]
""")
    t0 = time.perf_counter()
    stressform.analyze(tmp / "roof.toml", out=tmp / "out")
    rc = 0
    total = time.perf_counter() - t0
    res = json.loads((tmp / "out" / "result.json").read_text())
    return {"case": f"analyze e2e shell {len(F)} tri", "elements": len(F), "dofs": res["model"]["dofs"],
            "rc": rc, "total_s": total, "timings": res["timings"], "solver": res["solver"]["name"]}


def child_main(spec_json: str) -> None:
    spec = json.loads(spec_json)
    res = run_analyze_e2e(spec["n"]) if spec["kind"] == "e2e" else run_case(spec)
    res["peak_rss_gb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    print("RESULT " + json.dumps(res))


def run_child(spec: dict, timeout: float | None = None) -> dict | None:
    print(f"running {spec.get('name', spec['kind'])} ...", file=sys.stderr, flush=True)
    try:
        p = subprocess.run([sys.executable, __file__, "--child", json.dumps(spec)], capture_output=True,
                           text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None
    for line in p.stdout.splitlines():
        if line.startswith("RESULT "):
            print(line, file=sys.stderr, flush=True)  # partial results survive an interrupted run
            return json.loads(line[7:])
    print(p.stderr[-2000:], file=sys.stderr)
    return None


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--child")
    ap.add_argument("--quick", action="store_true", help="small sizes only")
    ap.add_argument("--skip-1m-shell", action="store_true", help="leave out the 1M-triangle shell")
    args = ap.parse_args()
    if args.child:
        child_main(args.child)
        return
    shells = [("shell 10k tri", 71), ("shell 100k tri", 224), ("shell 1M tri", 707)]
    solids = [("P2 tet 100k DOF", 10), ("P2 tet 1M DOF", 22)]
    if args.quick:
        shells, solids = shells[:1], solids[:1]
    if args.skip_1m_shell:
        shells = shells[:2]
    rows = []
    for name, n in shells:
        rows.append(run_child({"name": name, "kind": "shell", "n": n, "solver": "auto"}))
    for name, n in solids:
        rows.append(run_child({"name": name, "kind": "solid", "n": n, "solver": "auto"}))
    # SuperLU on the same systems, smallest first, until one does not finish in the limit
    slu = {}
    for kind, cases in (("shell", shells), ("solid", solids)):
        for name, n in cases:
            r = run_child({"name": name + " superlu", "kind": kind, "n": n, "solver": "superlu"},
                          timeout=SUPERLU_LIMIT_S)
            slu[name] = r
            if r is None:  # larger systems of the same kind will not finish either
                break
    e2e = None if args.quick else run_child({"kind": "e2e", "n": 224})

    head = ("| case | elements | DOFs | assemble s | (elements / patterns / sum) | elements/s | solver | solve s "
            "| stresses s | peak RSS GB | SuperLU solve s | SuperLU / chosen |")
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        if r is None:
            continue
        s = slu.get(r["case"])
        ratio = f"{s['solve_s'] / r['solve_s']:.1f}x" if s else "did not finish"
        slu_t = f"{s['solve_s']:.2f}" if s else f"> {SUPERLU_LIMIT_S:.0f}"
        lines.append(f"| {r['case']} | {r['elements']:,} | {r['dofs']:,} | {r['assemble_s']:.2f} | "
                     f"{r['element_s']:.2f} / {r['pattern_s']:.2f} / {r['sum_s']:.2f} | {r['elements_per_s']:,.0f} | "
                     f"{r['solver']} | {r['solve_s']:.2f} | {r['stress_s']:.2f} | {r['peak_rss_gb']:.2f} | {slu_t} | {ratio} |")
    if e2e:
        t = e2e["timings"]
        lines.append("")
        lines.append(f"End to end `stressform analyze`, {e2e['elements']:,}-triangle shell ({e2e['dofs']:,} DOFs, "
                     f"{e2e['solver']}): {e2e['total_s']:.2f} s (mesh {t.get('mesh', 0):.2f}, assemble "
                     f"{t.get('assemble', 0):.2f}, solve {t.get('solve', 0):.2f}, post {t.get('postprocess', 0):.2f}, "
                     f"write {t.get('write', 0):.2f}), peak RSS {e2e['peak_rss_gb']:.2f} GB")
    table = "\n".join(lines)
    info = (f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.platform()}, {os.cpu_count()} cores, "
            f"Python {platform.python_version()}")
    print(table)
    results = HERE / "results" / "core.md"
    results.parent.mkdir(exist_ok=True)
    with open(results, "a") as fh:
        fh.write(f"\n## bench_core.py — {info}\n\n{table}\n")


if __name__ == "__main__":
    main()
