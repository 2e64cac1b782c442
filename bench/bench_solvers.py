"""Time and measure the SPD solvers of stressform.linalg on 3D P1 elasticity.

For P1-tet cantilevers (box 4 x 1 x 1 clamped at x = 0, tip load) of about 30k, 90k and 200k DOFs,
runs factorize + solve with PARDISO, AMG-CG (rigid-body modes as near-null-space) and SuperLU
(only up to ``--superlu-max-dofs``), each in its own subprocess so that the peak resident memory of
the solver (C allocations included) is the child's ``ru_maxrss`` (from ``os.wait4``); tracemalloc
would see only Python allocations. Prints a markdown table and appends it, with machine info, to
bench/results/solvers.md.

Usage: ``.venv/bin/python bench/bench_solvers.py [--sizes 40,15,15 60,22,22 80,28,28]``
"""

from __future__ import annotations

import argparse
import datetime
import importlib.util
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "solvers.md"
#: Box divisions of the three benchmark sizes: 30.7k, 95.2k and 201.8k free DOFs.
DEFAULT_SIZES = ["40,15,15", "60,22,22", "80,28,28"]
#: SuperLU takes minutes beyond ~1e5 DOFs in 3D (177 s at 90k hex DOFs on the reference machine).
SUPERLU_MAX_DOFS = 100_000
#: Runs per solver and size; the table shows the fastest (this VM's timings vary up to 2x between
#: identical runs) and the range of the totals.
REPEATS = 3
#: Wall-clock limit of one child run (seconds).
CHILD_TIMEOUT = 1200
SOLVERS = ("pardiso", "amg-cg", "superlu")


def _load_test_helpers():
    """The P1 stiffness and cantilever builders of tests/test_linalg.py (one copy of that code)."""
    spec = importlib.util.spec_from_file_location("_test_linalg", HERE.parent / "tests" / "test_linalg.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def build_system(divisions: tuple[int, int, int], path: Path) -> dict:
    """Assemble the cantilever system and save ``A``, ``b`` and the rigid modes to ``path`` (.npz)."""
    import numpy as np

    from stressform.linalg import rigid_body_modes

    helpers = _load_test_helpers()
    start = time.perf_counter()
    points, _, A, b, free = helpers.cantilever((4.0, 1.0, 1.0), divisions)
    modes = rigid_body_modes(points, 3)[free]
    assemble = time.perf_counter() - start
    np.savez(path, data=A.data, indices=A.indices, indptr=A.indptr, shape=np.array(A.shape), b=b, modes=modes)
    return {"n": A.shape[0], "nnz": A.nnz, "assemble_s": assemble}


def child(path: str, name: str, out: str) -> None:
    """Load the system, run one solver, write timings and RSS (MB) to ``out`` as JSON."""
    import numpy as np
    import scipy.sparse as sp

    from stressform.linalg import AMGCGSolver, PardisoSolver, SuperLUSolver, direct_memory_estimate

    saved = np.load(path)
    A = sp.csr_matrix((saved["data"], saved["indices"], saved["indptr"]), shape=tuple(saved["shape"]))
    b = saved["b"]
    modes = saved["modes"]
    solver = {"pardiso": PardisoSolver, "superlu": SuperLUSolver}.get(name)
    solver = solver() if solver else AMGCGSolver(modes)
    rss_loaded = _current_rss_mb()
    start = time.perf_counter()
    solver.factorize(A)
    factor = time.perf_counter() - start
    start = time.perf_counter()
    solver.solve(b)
    solve_time = time.perf_counter() - start
    result = {"factor_s": factor, "solve_s": solve_time, "residual": solver.info.relative_residual,
              "iterations": solver.info.iterations, "rss_loaded_mb": rss_loaded,
              "estimate_mb": direct_memory_estimate(A.shape[0], A.nnz, "volume") / 2**20}
    if name == "pardiso":
        result["factor_entries"] = solver.factor_entries
    Path(out).write_text(json.dumps(result))


def _current_rss_mb() -> float:
    """Resident memory of this process now (MB), from /proc/self/statm (Linux)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, IndexError, ValueError):   # not Linux: fall back to the peak so far
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def run_build(divisions: str, path: Path, workdir: Path) -> dict:
    """:func:`build_system` in a subprocess, so that this (parent) process stays small: a child's
    ru_maxrss starts from the RSS of the process that forked it."""
    out = workdir / "system.json"
    subprocess.run([sys.executable, __file__, "--build", divisions, str(path), str(out)], check=True)
    return json.loads(out.read_text())


def run_child(path: Path, name: str, workdir: Path) -> dict:
    """Run :func:`child` in a subprocess; add its peak RSS (MB) from ``os.wait4``."""
    out = workdir / f"{name}.json"
    out.unlink(missing_ok=True)
    process = subprocess.Popen([sys.executable, __file__, "--child", str(path), name, str(out)])
    deadline = time.monotonic() + CHILD_TIMEOUT
    while True:
        pid, status, usage = os.wait4(process.pid, os.WNOHANG)
        if pid:
            break
        if time.monotonic() > deadline:
            process.kill()
            pid, status, usage = os.wait4(process.pid, 0)
            return {"error": f"timeout {CHILD_TIMEOUT} s", "peak_mb": usage.ru_maxrss / 1024.0}
        time.sleep(0.05)
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode != 0 or not out.exists():
        return {"error": f"exit {process.returncode}", "peak_mb": usage.ru_maxrss / 1024.0}
    result = json.loads(out.read_text())
    result["peak_mb"] = usage.ru_maxrss / 1024.0      # Linux: ru_maxrss in KiB
    return result


def machine_info() -> str:
    import numpy as np
    import pyamg
    import scipy

    try:
        import pypardiso
        pardiso_version = getattr(pypardiso, "__version__", "installed")
    except ImportError:
        pardiso_version = "absent"
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return (f"{datetime.datetime.now().isoformat(timespec='seconds')} | {platform.platform()} | "
            f"{platform.processor() or platform.machine()} | {os.cpu_count()} CPUs | {memory:.1f} GiB | "
            f"Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
            f"pyamg {pyamg.__version__}, pypardiso {pardiso_version}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", default=DEFAULT_SIZES, help="box divisions nx,ny,nz")
    parser.add_argument("--superlu-max-dofs", type=int, default=SUPERLU_MAX_DOFS)
    parser.add_argument("--repeats", type=int, default=REPEATS, help="runs per solver and size")
    parser.add_argument("--results", type=Path, default=RESULTS, help="markdown file to append to")
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    parser.add_argument("--build", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        child(*args.child)
        return
    if args.build:
        divisions, path, out = args.build
        system = build_system(tuple(int(v) for v in divisions.split(",")), Path(path))
        Path(out).write_text(json.dumps(system))
        return

    header = ("| DOFs | nnz(A) | solver | factorize/setup s | solve s | total s | total s, all runs | "
              "CG iterations | rel. residual | peak RSS MB | RSS after load MB | solver RSS MB |\n"
              "|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    rows = []
    notes = []
    print(header, flush=True)
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        for size in args.sizes:
            path = workdir / "system.npz"
            system = run_build(size, path, workdir)
            for name in SOLVERS:
                if name == "superlu" and system["n"] > args.superlu_max_dofs:
                    continue
                runs = [run_child(path, name, workdir) for _ in range(args.repeats)]
                failed = [r for r in runs if "error" in r]
                if failed:
                    r = failed[0]
                    row = (f"| {system['n']} | {system['nnz']} | {name} | {r['error']} | | | | | | "
                           f"{r['peak_mb']:.0f} | | |")
                else:
                    totals = [x["factor_s"] + x["solve_s"] for x in runs]
                    r = min(runs, key=lambda x: x["factor_s"] + x["solve_s"])
                    peak = max(x["peak_mb"] for x in runs)
                    row = (f"| {system['n']} | {system['nnz']} | {name} | {r['factor_s']:.2f} | {r['solve_s']:.2f} | "
                           f"{min(totals):.2f} | {min(totals):.1f}-{max(totals):.1f} | "
                           f"{r['iterations'] if r['iterations'] is not None else '-'} | "
                           f"{r['residual']:.1e} | {peak:.0f} | {r['rss_loaded_mb']:.0f} | "
                           f"{peak - r['rss_loaded_mb']:.0f} |")
                    if name == "pardiso":
                        notes.append(f"- n = {system['n']}: PARDISO nnz(L) = {r['factor_entries']} "
                                     f"({8 * r['factor_entries'] / 2**20:.0f} MB of values); "
                                     f"auto estimate {r['estimate_mb']:.0f} MB")
                rows.append(row)
                print(row, flush=True)
    notes.append(f"- 1-minute load average {load_before:.2f} at the start, {os.getloadavg()[0]:.2f} at the end "
                 f"(this benchmark alone keeps it near 1-2; more means another job shared the CPUs)")
    print("\n".join(notes))
    text = (f"\n## P1-tet cantilever, factorize + one solve ({machine_info()})\n\n"
            f"Box 4 x 1 x 1 clamped at x = 0, tip load; divisions {', '.join(args.sizes)}; fastest of "
            f"{args.repeats} runs (all totals in their own column); each solver in "
            f"its own process started from a small parent; peak RSS = the child's ru_maxrss (os.wait4), "
            f"RSS after load = resident memory with the system loaded and the solver constructed "
            f"(Python, numpy, scipy, MKL), solver RSS = the difference. PARDISO times exclude loading MKL "
            f"(~0.1 s, in the constructor).\n\n"
            + header + "\n" + "\n".join(rows) + "\n\n" + "\n".join(notes) + "\n")
    args.results.parent.mkdir(parents=True, exist_ok=True)
    with args.results.open("a") as handle:
        handle.write(text)
    print(f"appended to {args.results}")


if __name__ == "__main__":
    main()
