"""Element benchmark: element matrices and stress recovery per second (issue: element kernels).

Times, warm (after one small call that compiles or loads the numba kernels):

* shell ``shell_element_stiffness`` (K_e, ANDES and CST) and ``shell_element_stiffness_parts``
  (Km, Kb) on cylindrical panels of about 10k, 100k and 1M triangles, and ``shell_stresses``;
* ``tet_element_stiffness`` for P1 and P2 tets on boxes of about 100k and 500k tets, and
  ``tet_stresses`` / ``nodal_stresses`` (P2);
* the share of the assembly (``AssemblyPattern`` build + ``matrix``) next to the element matrices
  at about 100k elements.

Each timing is the best of ``--repeats`` calls and includes allocating the output (what a caller
pays). CPU s is the process CPU time of that call summed over threads: on a loaded machine wall
time grows but CPU time does not, so wall / CPU shows the contention. The compile table runs two
fresh subprocesses with an empty ``NUMBA_CACHE_DIR``: the first compiles every kernel, the second
loads them from that cache (what every later process does).

Usage: .venv/bin/python bench/bench_elements.py [--quick] [--repeats N] [--no-compile]
Prints a markdown table and appends it, with machine info, to bench/results/elements.md.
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

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "elements.md"

#: Mesh parameters: shell panels nx x nx (2 nx^2 triangles), tet boxes (4n, n, n) cubes (24 n^3 tets).
SHELL_NX = (71, 224, 708)
TET_N = (16, 28)
QUICK_SHELL_NX = (71, 224)
QUICK_TET_N = (16,)


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def best_of(fn, repeats: int) -> tuple[float, float]:
    """Best wall time of ``repeats`` calls and the CPU time of that call (s)."""
    best = (float("inf"), 0.0)
    for _ in range(repeats):
        c0, t0 = _cpu(), time.perf_counter()
        out = fn()
        wall, cpu = time.perf_counter() - t0, _cpu() - c0
        del out
        best = min(best, (wall, cpu))
    return best


def compile_child() -> None:
    """Child process: time the first call of every kernel-backed function (JSON on stdout)."""
    t0 = time.perf_counter()
    from stressform.fem import shell, tet
    from stressform.geometry.primitives import box_tet_mesh, cylinder_patch_mesh
    out = {"import": time.perf_counter() - t0}
    V, F = cylinder_patch_mesh(1.0, 2.0, 60.0, 3, 3)
    points, tets = box_tet_mesh((1.0, 1.0, 1.0), (1, 1, 1))
    P2, T2 = tet.p2_tets(points, tets)
    calls = {
        "shell_element_stiffness (+ _parts, _dt)": lambda: shell.shell_element_stiffness(V, F, 0.01, 2e9, 0.3),
        "shell_strain_operators": lambda: shell.shell_strain_operators(V, F),
        "shell_stresses": lambda: shell.shell_stresses(V, F, 0.01, np.zeros(6 * len(V)), 2e9, 0.3),
        "element_frames": lambda: shell.element_frames(V, F),
        "tet_element_stiffness (P1 and P2)": lambda: tet.tet_element_stiffness(P2, T2, 2e9, 0.3),
        "tet_stresses (stress kernel)": lambda: tet.tet_stresses(P2, T2, np.zeros(3 * len(P2)), 2e9, 0.3),
        "nodal_stresses (scatter)": lambda: tet.nodal_stresses(P2, T2, np.zeros(3 * len(P2)), 2e9, 0.3),
        "body/traction loads (midpoint check)": lambda: tet.body_force_load(P2, T2, [0.0, 0.0, -1.0]),
    }
    for name, fn in calls.items():
        t0 = time.perf_counter()
        fn()
        out[name] = time.perf_counter() - t0
    print(json.dumps(out))


def compile_times() -> tuple[dict, dict]:
    """(cold compile, cache load) first-call times from two subprocesses sharing a fresh cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        runs = []
        for _ in range(2):
            res = subprocess.run([sys.executable, __file__, "--compile-child"], env=env, check=True,
                                 capture_output=True, text=True)
            runs.append(json.loads(res.stdout.strip().splitlines()[-1]))
    return runs[0], runs[1]


def warm_up() -> None:
    """One small call of every kernel (compile or load from cache) before timing."""
    from stressform.fem import shell, tet
    from stressform.geometry.primitives import box_tet_mesh, cylinder_patch_mesh
    V, F = cylinder_patch_mesh(1.0, 2.0, 60.0, 3, 3)
    shell.shell_element_stiffness(V, F, 0.01, 2e9, 0.3)
    shell.shell_element_stiffness_parts(V, F, 2e9, 0.3)
    shell.shell_stresses(V, F, 0.01, np.zeros(6 * len(V)), 2e9, 0.3)
    points, tets = box_tet_mesh((1.0, 1.0, 1.0), (1, 1, 1))
    for P, T in ((points, tets), tet.p2_tets(points, tets)):
        tet.tet_element_stiffness(P, T, 2e9, 0.3)
        tet.tet_stresses(P, T, np.zeros(3 * len(P)), 2e9, 0.3)
        tet.nodal_stresses(P, T, np.zeros(3 * len(P)), 2e9, 0.3)


def element_rows(shell_nx, tet_n, repeats: int) -> list[dict]:
    from stressform.fem import shell, tet
    from stressform.geometry.primitives import box_tet_mesh, cylinder_patch_mesh

    rows = []

    def add(case, m, fn, reps=repeats):
        wall, cpu = best_of(fn, reps)
        rows.append({"case": case, "elements": m, "wall": wall, "cpu": cpu})
        print(f"  {case:42s} {m:>9,d}  {wall:8.3f} s  {m / wall:>12,.0f}/s  cpu {cpu:.3f} s", flush=True)

    for nx in shell_nx:
        V, F = cylinder_patch_mesh(1.0, 2.0, 60.0, nx, nx)
        m = len(F)
        reps = repeats if m < 500_000 else max(1, repeats - 1)
        u = np.random.default_rng(0).normal(size=6 * len(V)) * 1e-3
        add("shell K_e (andes)", m, lambda: shell.shell_element_stiffness(V, F, 0.01, 2e9, 0.35), reps)
        add("shell K_e (cst)", m, lambda: shell.shell_element_stiffness(V, F, 0.01, 2e9, 0.35, membrane="cst"), reps)
        add("shell parts Km, Kb (andes)", m, lambda: shell.shell_element_stiffness_parts(V, F, 2e9, 0.35), reps)
        add("shell_stresses (andes)", m, lambda: shell.shell_stresses(V, F, 0.01, u, 2e9, 0.35), reps)
    for n in tet_n:
        points, tets = box_tet_mesh((4.0, 1.0, 1.0), (4 * n, n, n))
        P2, T2 = tet.p2_tets(points, tets)
        m = len(tets)
        reps = repeats if m < 300_000 else max(1, repeats - 1)
        add("P1 tet K_e", m, lambda: tet.tet_element_stiffness(points, tets, 2e9, 0.35), reps)
        add("P2 tet K_e", m, lambda: tet.tet_element_stiffness(P2, T2, 2e9, 0.35), reps)
        u = np.random.default_rng(0).normal(size=3 * len(P2)) * 1e-3
        add("P2 tet_stresses (4 points)", m, lambda: tet.tet_stresses(P2, T2, u, 2e9, 0.35), reps)
        add("P2 nodal_stresses", m, lambda: tet.nodal_stresses(P2, T2, u, 2e9, 0.35), reps)
    return rows


def assembly_rows(shell_nx: int, tet_n: int, repeats: int) -> list[dict]:
    """Element matrices vs AssemblyPattern build vs AssemblyPattern.matrix on one mesh each."""
    from stressform.fem import shell, tet
    from stressform.fem.assembly import AssemblyPattern, node_dofs
    from stressform.geometry.primitives import box_tet_mesh, cylinder_patch_mesh

    rows = []
    V, F = cylinder_patch_mesh(1.0, 2.0, 60.0, shell_nx, shell_nx)
    points, tets = box_tet_mesh((4.0, 1.0, 1.0), (4 * tet_n, tet_n, tet_n))
    P2, T2 = tet.p2_tets(points, tets)
    cases = [("shell", len(F), lambda: shell.shell_element_stiffness(V, F, 0.01, 2e9, 0.35), node_dofs(F, 6), 6 * len(V)),
             ("P2 tet", len(T2), lambda: tet.tet_element_stiffness(P2, T2, 2e9, 0.35), node_dofs(T2, 3), 3 * len(P2))]
    for name, m, element_fn, dofs, ndof in cases:
        Ke = element_fn()
        t_elem, _ = best_of(element_fn, repeats)
        t_pattern, _ = best_of(lambda: AssemblyPattern(dofs, ndof), repeats)
        pattern = AssemblyPattern(dofs, ndof)
        t_matrix, _ = best_of(lambda: pattern.matrix(Ke), repeats)
        del Ke
        total = t_elem + t_pattern + t_matrix
        rows.append({"case": name, "elements": m, "element": t_elem, "pattern": t_pattern, "matrix": t_matrix,
                     "share": (t_pattern + t_matrix) / total})
        print(f"  {name}: elements {t_elem:.3f} s, pattern {t_pattern:.3f} s, matrix {t_matrix:.3f} s", flush=True)
    return rows


def machine_info() -> str:
    import numba
    import scipy
    mem = ""
    try:
        with open("/proc/meminfo") as f:
            kb = int(next(line for line in f if line.startswith("MemTotal")).split()[1])
        mem = f"{kb / 2**20:.1f} GiB"
    except (OSError, StopIteration):
        pass
    return (f"{datetime.now(timezone.utc):%Y-%m-%dT%H:%M:%S} | {platform.platform()} | {platform.machine()} | "
            f"{os.cpu_count()} CPUs | {mem} | Python {platform.python_version()}, numpy {np.__version__}, "
            f"scipy {scipy.__version__}, numba {numba.__version__} ({numba.get_num_threads()} threads, "
            f"{numba.threading_layer()} layer)")


def markdown(rows, assembly, compile_runs, load_before, load_after, info) -> str:
    lines = [f"## Element kernels ({info})", "",
             f"Load average before / after: {load_before} / {load_after} (the machine may be shared: "
             "compare CPU s, which contention does not inflate).", "",
             "| case | elements | wall s | elements/s | CPU s |", "|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['elements']:,} | {r['wall']:.3f} | {r['elements'] / r['wall']:,.0f} "
                     f"| {r['cpu']:.3f} |")
    if assembly:
        lines += ["", "Assembly share (AssemblyPattern from stressform.fem.assembly):", "",
                  "| mesh | elements | element matrices s | pattern build s | matrix s | assembly share |",
                  "|---|---:|---:|---:|---:|---:|"]
        for r in assembly:
            lines.append(f"| {r['case']} | {r['elements']:,} | {r['element']:.3f} | {r['pattern']:.3f} | "
                         f"{r['matrix']:.3f} | {100 * r['share']:.0f} % |")
    if compile_runs:
        cold, cached = compile_runs
        lines += ["", "First call in a fresh process (empty numba cache, then the cache it wrote):", "",
                  "| function | cold compile s | from cache s |", "|---|---:|---:|"]
        for key in cold:
            lines.append(f"| {key} | {cold[key]:.2f} | {cached[key]:.2f} |")
        lines.append(f"| total | {sum(cold.values()):.2f} | {sum(cached.values()):.2f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only the ~10k/100k sizes")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-compile", action="store_true", help="skip the cold-compile subprocesses")
    parser.add_argument("--no-assembly", action="store_true")
    parser.add_argument("--compile-child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.compile_child:
        compile_child()
        return
    load_before = " ".join(f"{x:.2f}" for x in os.getloadavg())
    compile_runs = None
    if not args.no_compile:
        print("compile times (two subprocesses) ...", flush=True)
        compile_runs = compile_times()
    t0 = time.perf_counter()
    warm_up()
    print(f"warm-up (cache load or compile) {time.perf_counter() - t0:.2f} s", flush=True)
    shell_nx, tet_n = (QUICK_SHELL_NX, QUICK_TET_N) if args.quick else (SHELL_NX, TET_N)
    rows = element_rows(shell_nx, tet_n, args.repeats)
    assembly = None if args.no_assembly else assembly_rows(224, 16, args.repeats)
    load_after = " ".join(f"{x:.2f}" for x in os.getloadavg())
    text = markdown(rows, assembly, compile_runs, load_before, load_after, machine_info())
    print()
    print(text)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    with open(RESULTS, "a") as f:
        f.write("\n" + text)
    print(f"appended to {RESULTS}")


if __name__ == "__main__":
    main()
