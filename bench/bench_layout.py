"""Layout benchmark: cross-field completion and quad layout (issue: quad layout, paper 001 §6.3-6.4).

Times the completion of a boundary-aligned cross field and :func:`stressform.param.quad_layout` on
a bowl of about 10k triangles (target < 10 s on a 2-core machine), and prints the layout statistics
(cells, quad fraction, alignment, median edge / H, T-junctions, area error, folds, time) on the
shared beetle and bunny (skipped where ../shared/meshes is absent), the bowl and a flat shelf.

Usage: .venv/bin/python bench/bench_layout.py [--quick]   (--quick leaves out the bunny)
Appends a markdown table with machine info to bench/results/layout.md. BLAS threads are limited
to one per process (the machine is shared; oversubscribed BLAS made the dense rounding 30x slower).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import platform
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SHARED = HERE.parents[1] / "shared" / "meshes"


def _cases(quick: bool):
    from stressform.geometry import primitives, repair
    from stressform.geometry.mesh_io import read_mesh

    cases = []
    V, F = primitives.bowl_mesh(radius=50.0, spacing=1.75)
    cases.append(("bowl ~10k tri", V, F, 1500))
    V, F = primitives.rectangle_mesh(400.0, 250.0, 60, 40)
    cases.append(("shelf 400x250", V, F, 700))
    for name, split, cells in [("beetle.obj", True, 2000), ("stanford-bunny.obj", False, 1000)]:
        if quick and "bunny" in name:
            continue
        path = SHARED / name
        if not path.is_file():
            print(f"skipping {name}: {path} not found")
            continue
        mesh = read_mesh(path)
        V, F, _ = repair.repair_mesh(mesh.vertices, mesh.faces, "shell", split_non_manifold=split)
        cases.append((name, V, F, cells))
    return cases


def run(quick: bool) -> list[dict]:
    from stressform.fields.cross import (
        boundary_aligned_constraints,
        complete_cross_field,
    )
    from stressform.geometry import primitives, topology
    from stressform.param import quad_layout

    # warm the numba kernels (compiled once, cached)
    Vw, Fw = primitives.rectangle_mesh(4.0, 4.0, 4, 4)
    quad_layout(Vw, Fw, np.tile([1.0, 0, 0], (len(Fw), 1)), 1.0)
    rows = []
    for name, V, F, cells in _cases(quick):
        H = float(np.sqrt(topology.face_areas(V, F).sum() / cells))
        t0 = time.perf_counter()
        d0, fixed = boundary_aligned_constraints(V, F)
        d = complete_cross_field(V, F, d0, fixed)
        t1 = time.perf_counter()
        L = quad_layout(V, F, d, H)
        t2 = time.perf_counter()
        st = L.stats(d, V, F, H)
        row = {"case": name, "triangles": len(F), "H": H, **st, "folds": L.folds,
               "singularities": len(L.singular_vertices), "complete_s": t1 - t0,
               "layout_s": t2 - t1, "param_s": L.info["time_parametrization"],
               "extract_s": L.info["time_extraction"]}
        rows.append(row)
        print(row, flush=True)
    return rows


def write(rows: list[dict]) -> None:
    out = HERE / "results" / "layout.md"
    out.parent.mkdir(exist_ok=True)
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [(f"## bench_layout.py — {stamp}, {platform.platform()}, {os.cpu_count()} cores, "
              f"Python {platform.python_version()}"), "",
             ("| case | triangles | H | cells | quads | mean align deg | median edge/H | T-junctions "
              "| area error | folds | singularities | completion s | layout s (param / extract) |"),
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['case']} | {r['triangles']:,} | {r['H']:.4g} | {r['cells']:,} | "
            f"{100 * r['quad_fraction']:.1f} % | {r['mean_alignment_deg']:.2f} | "
            f"{r['median_edge_over_H']:.3f} | {r['t_junctions']} | {r['area_error']:.1e} | "
            f"{r['folds']} | {r['singularities']} | {r['complete_s']:.2f} | "
            f"{r['layout_s']:.2f} ({r['param_s']:.2f} / {r['extract_s']:.2f}) |")
    lines.append("")
    with out.open("a") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="leave out the bunny")
    args = ap.parse_args()
    write(run(args.quick))


if __name__ == "__main__":
    main()
