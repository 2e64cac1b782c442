"""Verify benchmark (issue: verification): a 100 mm bowl with a 1 mm wall.

Generates the bowl's mid-surface (lower half of a 50 mm-radius icosphere), its problem file (held at
the bottom, a 20 N downward force on a band below the rim, PLA) and its extruded part, then times
`stressform verify PROBLEM part.stl` end to end in a subprocess (peak memory is that process's;
target < 60 s), and runs it again with `--convergence` to measure how much one refinement (triangles
split in four, layers doubled) changes the compliance (the check must be converged: < 3%). Reports
tetrahedra, DOFs, the time of each step and peak memory.

Usage: .venv/bin/python bench/bench_verify.py   (appends to bench/results/verify.md)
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

import numpy as np

HERE = Path(__file__).resolve().parent
PROBLEM = """
[geometry]
mesh = "bowl.obj"
kind = "shell"
units = "mm"
thickness = 1.0

[material]
preset = "PLA"

[[supports]]
name = "foot"
select = { sphere = { center = [0, 0, -50], radius = 12 } }
fix = "all"

[[loads]]
name = "rim-push"
select = { box = { min = [-60, -60, -6], max = [60, 60, 1] } }
force = [0, 0, -20.0]
"""


BOWL_RADIUS_MM = 50.0
BOWL_SPACING_MM = 1.3  # ring spacing; Delaunay edges reach ~1.35x, under the check's sizing limit (1.875 t)


def make_bowl(folder: Path) -> None:
    from stressform.geometry.extrude import extrude_shell
    from stressform.geometry.mesh_io import write_mesh

    from stressform.geometry.primitives import bowl_mesh

    V, F = bowl_mesh(BOWL_RADIUS_MM, BOWL_SPACING_MM)
    lines = [f"v {x:.12g} {y:.12g} {z:.12g}" for x, y, z in V] + [f"f {a+1} {b+1} {c+1}" for a, b, c in F]
    (folder / "bowl.obj").write_text("\n".join(lines) + "\n")
    (folder / "bowl.toml").write_text(PROBLEM)
    Vs, Fs, _ = extrude_shell(V, F, 1.0)
    write_mesh(folder / "part.stl", Vs, Fs)


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        import stressform

        folder, outname = Path(sys.argv[2]), sys.argv[3]
        t0 = time.perf_counter()
        stressform.verify(folder / "bowl.toml", folder / "part.stl", out=folder / outname,
                          convergence=outname == "conv")
        rc = 0
        print("RESULT " + json.dumps({"rc": rc, "wall_s": time.perf_counter() - t0,
                                      "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2}))
        return
    folder = Path(tempfile.mkdtemp(prefix="bowl-"))
    make_bowl(folder)
    runs = {}
    for outname in ("plain", "conv"):
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, __file__, "--child", str(folder), outname], capture_output=True, text=True)
        total = time.perf_counter() - t0
        line = next((x for x in p.stdout.splitlines() if x.startswith("RESULT ")), None)
        if line is None:
            print(p.stdout[-3000:], p.stderr[-3000:])
            raise SystemExit("verify failed")
        runs[outname] = (json.loads(line[7:]), total, json.loads((folder / outname / "result.json").read_text()))
    child, total, res = runs["plain"]
    cchild, ctotal, cres = runs["conv"]
    mesh, conv, t = res["verification"]["mesh"], cres["verification"]["convergence"], res["timings"]
    n_mid = sum(1 for ln in (folder / "bowl.obj").read_text().splitlines() if ln.startswith("f "))
    rows = [
        "| quantity | value |", "|---|---|",
        f"| mid-surface triangles | {n_mid:,} |",
        f"| check mesh | {mesh['mesher']}, {mesh['tetrahedra']:,} P2 tets, {mesh['dofs']:,} DOFs, {mesh['layers']} layer(s), "
        f"{mesh['elements_through_thickness']} element(s) through the wall, edge/thickness {mesh['in_plane_edge_per_thickness']:.2f} |",
        f"| time per step | mesh {t.get('mesh', 0):.2f} s, assemble {t.get('assemble', 0):.2f} s, solve {t.get('solve', 0):.2f} s "
        f"({res['solver']['name']}, residual {res['solver']['relative_residual']:.1e}), post {t.get('postprocess', 0):.2f} s |",
        f"| verify end to end | {child['wall_s']:.1f} s in the CLI, {total:.1f} s with interpreter start; peak memory {child['peak_rss_gb']:.2f} GB |",
        f"| compliance | {res['metrics']['compliance']:.6g} J; max von Mises {res['metrics']['max_von_mises'] / 1e6:.3f} MPa |",
        f"| one refinement finer | {conv['tetrahedra']:,} tets, {conv['dofs']:,} DOFs: compliance {conv['compliance']:.6g} J "
        f"(change {100 * conv['compliance_change']:.2f}%), max von Mises change {100 * conv['max_von_mises_change']:.1f}% |",
        f"| verify --convergence end to end | {ctotal:.1f} s; peak memory {cchild['peak_rss_gb']:.2f} GB |",
    ]
    table = "\n".join(rows)
    load = os.getloadavg()[0]
    info = (f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.platform()}, {os.cpu_count()} cores, "
            f"load average {load:.1f}")
    print(table)
    ok = conv["compliance_change"] < 0.03 and total < 60.0
    print(f"\ncompliance change under one refinement < 3%: {conv['compliance_change'] < 0.03}; "
          f"under 60 s end to end: {total < 60.0}")
    out = HERE / "results" / "verify.md"
    with open(out, "a") as fh:
        fh.write(f"\n## bench_verify.py (100 mm bowl, 1 mm wall) — {info}\n\n{table}\n")
    raise SystemExit(0 if ok else 1)


if __name__ == "__main__":
    main()
