"""Weight-optimal field benchmark (paper 001 §6.3, eq. 14): the cone program on a Scordelis-Lo roof.

The full Scordelis-Lo roof (radius 25 m, length 50 m, 80 degree opening, thickness 0.25 m, the
beam layers at ±t/2) under a uniform vertical load of 90 N/m² (nodal: a third of each face's
force to each corner), on diaphragms at the curved ends (x and z fixed there; y fixed at one node
to remove the free axial translation). Sizes of about 2k, 10k and 50k triangles, bending on (4
cones of dimension 3 per triangle). Each case runs in its own subprocess so that its peak RSS is
its own.

Columns: triangles, cones, unknowns, Clarabel iterations, build time (strain operators and the
cone matrix), Clarabel solve time, status, value fᵀu* (J, = σ0 x minimum beam volume for ε0 = 1),
the fraction of salient faces, peak RSS. Target: 10k triangles under 30 s.

Usage: .venv/bin/python bench/bench_field.py [case ...]   (appends to bench/results/field.md)
"""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

HERE = Path(__file__).resolve().parent
CASES = {"2k": (32, 32), "10k": (72, 70), "50k": (160, 156)}
#: A case that runs longer than this is stopped and reported as such (s).
CASE_TIMEOUT_S = 480


def roof(n_around: int, n_along: int):
    """Full Scordelis-Lo roof mesh and its supports and loads: V, F, fixed (n, 3), f (n, 3)."""
    import numpy as np

    from stressform.geometry.primitives import cylinder_patch_mesh
    from stressform.geometry.topology import face_areas

    V, F = cylinder_patch_mesh(25.0, 50.0, 80.0, n_around, n_along)
    a = np.arctan2(V[:, 0], V[:, 2]) - np.deg2rad(40.0)          # angles -40 .. 40 degrees
    V = np.column_stack([25.0 * np.sin(a), V[:, 1], 25.0 * np.cos(a)])
    ends = (V[:, 1] < 1e-9) | (V[:, 1] > 50.0 - 1e-9)
    fixed = np.zeros_like(V, dtype=bool)
    fixed[ends, 0] = fixed[ends, 2] = True
    fixed[np.argmin(np.abs(V[:, 1]) + np.abs(V[:, 0])), 1] = True
    f = np.zeros_like(V)
    f[:, 2] = -90.0 * np.bincount(F.ravel(), weights=np.repeat(face_areas(V, F) / 3.0, 3), minlength=len(V))
    return V, F, fixed, f


def run_case(name: str) -> dict:
    import numpy as np

    from stressform.fields.michell import michell_field

    t0 = time.perf_counter()
    V, F, fixed, f = roof(*CASES[name])
    r = michell_field(V, F, fixed, f, thickness=0.25)
    total = time.perf_counter() - t0
    return {"case": name, "triangles": len(F), "cones": r.n_cones, "unknowns": int((~fixed).sum()),
            "iterations": r.iterations, "build_s": r.build_time_s, "solve_s": r.solve_time_s,
            "total_s": total, "status": r.status, "value": r.value,
            "salient": float(np.mean(r.salient)), "zones": np.bincount(r.zones, minlength=5)[1:].tolist(),
            "rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20}


def main(argv: list[str]) -> None:
    if argv[:1] == ["--child"]:
        print(json.dumps(run_case(argv[1])))
        return
    names = argv or list(CASES)
    rows = []
    for name in names:
        try:
            out = subprocess.run([sys.executable, __file__, "--child", name], capture_output=True, check=False,
                                 text=True, timeout=CASE_TIMEOUT_S, env=dict(os.environ))
            if out.returncode == 0:
                rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
            else:
                rows.append({"case": name, "status": f"failed ({out.returncode}): "
                             + (out.stderr.strip().splitlines() or ["?"])[-1]})
        except subprocess.TimeoutExpired:
            rows.append({"case": name, "status": f"stopped after {CASE_TIMEOUT_S} s"})
        print(rows[-1], flush=True)
    head = ("| case | triangles | cones | unknowns | iterations | build s | solve s | total s | status | "
            "value (J) | salient | zones 1/2/3/4 | peak RSS GB |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = []
    for r in rows:
        if "value" in r:
            lines.append(f"| {r['case']} | {r['triangles']:,} | {r['cones']:,} | {r['unknowns']:,} | {r['iterations']} | "
                         f"{r['build_s']:.2f} | {r['solve_s']:.2f} | {r['total_s']:.2f} | {r['status']} | "
                         f"{r['value']:.6g} | {r['salient']:.1%} | {'/'.join(map(str, r['zones']))} | {r['rss_gb']:.2f} |")
        else:
            lines.append(f"| {r['case']} | | | | | | | | {r['status']} | | | | |")
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    machine = f"{platform.node() or 'vm'}, {os.cpu_count()} cores, Python {platform.python_version()}"
    table = "\n".join([head] + lines)
    print(table)
    results = HERE / "results" / "field.md"
    results.parent.mkdir(exist_ok=True)
    new = not results.exists()
    with open(results, "a") as fh:
        if new:
            fh.write("# Weight-optimal field (paper 001 eq. 14): cone program on the Scordelis-Lo roof\n\n"
                     "Written by bench/bench_field.py; Clarabel, bending on, 4 cones per triangle.\n")
        fh.write(f"\n## {stamp} ({machine})\n\n{table}\n")


if __name__ == "__main__":
    main(sys.argv[1:])
