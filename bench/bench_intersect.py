"""Intersection-query benchmark (issue: numba ray casting and self-intersection tests).

Cases, on the shared Stanford bunny (69k triangles) and its once-split version (278k, as in
bench_thickness.py), and on their extruded solids (``extrude_shell(V, F, 0.5 * max_thickness,
clamp=True, relax_folds=True)``: 139k and 556k faces):

* ``rays-69k`` / ``rays-278k``: one ray per vertex per side along the vertex normal, the cast of
  ``extrude.max_thickness`` (``skip_vertex``, ``min_distance``);
* ``pairs-solid-69k`` / ``pairs-solid-278k``: ``self_intersections`` of the extruded solid (no
  pairs: the whole broad phase and every candidate's narrow phase run);
* ``pairs-subset-278k``: the same with ``faces=`` 20,000 random faces (the re-check after a clamp);
* ``pairs-fold-278k``: the 278k bunny moved 3% of its diagonal along its vertex normals, which
  folds it onto itself (tens of thousands of intersecting pairs).

Each case runs in two fresh subprocesses: one with an empty numba cache (the compile a fresh
install pays once: the kernels of this module that the timed call reaches; the ray cases'
vertex normals are computed before the clock starts)
and one with the warm on-disk cache (what every later CLI run pays); each reports its first
call and the best of three further calls. Timings are wall-clock on a machine that may be
shared: the load average is recorded with the table.

Usage: .venv/bin/python bench/bench_intersect.py [case ...]   (appends to bench/results/intersect.md)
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

import numpy as np

HERE = Path(__file__).resolve().parent
SHARED = HERE.parent.parent / "shared" / "meshes" / "stanford-bunny.obj"
CASES = ["rays-69k", "rays-278k", "pairs-solid-69k", "pairs-solid-278k", "pairs-subset-278k",
         "pairs-fold-278k"]
WARM_REPEATS = 3


def prepare(folder: Path) -> None:
    """Write bunny69.npz, bunny278.npz, solid69.npz, solid278.npz, fold278.npz to ``folder``."""
    sys.path.insert(0, str(HERE))
    import bench_thickness as bt

    from stressform.geometry.extrude import extrude_shell, max_thickness
    from stressform.geometry.mesh_io import read_mesh
    from stressform.geometry.topology import _bbox_diagonal, vertex_normals

    bt.prepare("bunny-278k", folder)
    for name, path in (("69", SHARED), ("278", folder / "bunny278k.obj")):
        mesh = read_mesh(path)
        V, F = np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)
        np.savez(folder / f"bunny{name}.npz", V=V, F=F)
        Vs, Fs, _ = extrude_shell(V, F, 0.5 * max_thickness(V, F), clamp=True, relax_folds=True)
        np.savez(folder / f"solid{name}.npz", V=Vs, F=Fs)
        if name == "278":
            Vf = V + 0.03 * _bbox_diagonal(V) * vertex_normals(V, F)
            np.savez(folder / "fold278.npz", V=Vf, F=F)


def _call(case: str, folder: Path):
    """The timed call of ``case`` (a closure) and the number of items it processes."""
    from stressform.geometry.intersect import ray_hits, self_intersections
    from stressform.geometry.topology import _bbox_diagonal, vertex_normals

    parts = case.split("-")
    kind, what, size = parts[0], parts[1] if len(parts) == 3 else "", parts[-1]
    if kind == "rays":
        z = np.load(folder / f"bunny{size[:-1]}.npz")
        V, F = z["V"], z["F"]
        n = vertex_normals(V, F)
        src = np.flatnonzero(np.linalg.norm(n, axis=1) > 0)
        o, d = np.vstack([V[src], V[src]]), np.vstack([n[src], -n[src]])
        kw = {"skip_vertex": np.r_[src, src], "min_distance": 1e-9 * _bbox_diagonal(V)}
        return (lambda: ray_hits(V, F, o, d, **kw)), len(o), "rays"
    z = np.load(folder / f"{'fold' if what == 'fold' else 'solid'}{size[:-1]}.npz")
    V, F = z["V"], z["F"]
    kw = {}
    if what == "subset":
        kw["faces"] = np.random.default_rng(0).choice(len(F), 20_000, replace=False)
    return (lambda: self_intersections(V, F, **kw)), len(F), "faces"


def child(case: str, folder: Path) -> None:
    fn, n, unit = _call(case, folder)
    t0 = time.perf_counter()
    out = fn()
    first = time.perf_counter() - t0
    warm = []
    for _ in range(WARM_REPEATS):
        t0 = time.perf_counter()
        fn()
        warm.append(time.perf_counter() - t0)
    found = int(np.sum(out[1] >= 0)) if unit == "rays" else len(out)
    print("RESULT " + json.dumps({"first": first, "warm": min(warm), "n": n, "unit": unit,
                                  "found": found}))


def run_child(case: str, folder: Path, cache_dir: str | None) -> dict:
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    p = subprocess.run([sys.executable, __file__, "--child", case, str(folder)],
                       capture_output=True, text=True, env=env, check=False)
    line = next((x for x in p.stdout.splitlines() if x.startswith("RESULT ")), None)
    if line is None:
        print(p.stdout[-3000:], p.stderr[-3000:])
        raise SystemExit(f"{case} failed")
    return json.loads(line[7:])


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2], Path(sys.argv[3]))
        return
    cases = sys.argv[1:] or CASES
    folder = Path(tempfile.mkdtemp(prefix="intersect-"))
    t0 = time.perf_counter()
    prepare(folder)
    print(f"prepared meshes in {time.perf_counter() - t0:.1f} s")
    header = ("| case | items | found | first call, empty cache (compile) s | first call, cached s "
              "| warm call s | items / s (warm) |")
    rows = [header, "|---|---|---|---|---|---|---|"]
    for case in cases:
        cold = run_child(case, folder, tempfile.mkdtemp(prefix="numba-cache-"))
        cached = run_child(case, folder, None)
        rows.append(f"| {case} | {cached['n']:,} {cached['unit']} | {cached['found']:,} "
                    f"| {cold['first']:.2f} | {cached['first']:.2f} | {cached['warm']:.3f} "
                    f"| {cached['n'] / cached['warm']:,.0f} |")
        print(rows[-1], flush=True)
    table = "\n".join(rows)
    info = (f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.platform()}, "
            f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    print(table)
    with open(HERE / "results" / "intersect.md", "a") as fh:
        fh.write(f"\n## bench_intersect.py — {info}\n\n{table}\n")


if __name__ == "__main__":
    main()
