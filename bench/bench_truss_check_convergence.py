"""Does the truss's P2 solid check converge? One frame design, its check at several grid spacings.

The truss method's check meshes the printed truss from its distance field on a grid of spacing
(thinnest radius) / cells_per_radius (verify.TRUSS_CELLS_PER_RADIUS, 1.0 shipped). This runs an
example's truss once (frame model, MKL's reproducible mode) and checks that same design at each
``--cells`` value, printing per spacing: tetrahedra, seconds, compliance, the peak and the regular
maximum over the limit outside the supports' and point loads' zones and crease zones of several
radii around the joints' creases (regular_stress.capsule_creases; 2 thinnest radii is the shipped
zone), and where the regular maximum sits (distance to its joint, along its member, the member's
frame stress). The changes between the first two spacings are the convergence figures of
docs/methods/truss.md. Appends the table to bench/results/truss_check.md.

Usage: .venv/bin/python bench/bench_truss_check_convergence.py [--cells 1.0 1.25] [--no-append]
[--mesh auto|graded|uniform] [--min-radius R] [example]
(default truss-bar-bending; --mesh auto: the shipped choice, uniform grid or geometry.capsule_graded's
graded mesh; each check of the bending bar takes 1-3 minutes on 2 cores). Wall and CPU seconds of
each check.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from datetime import datetime, timezone
from pathlib import Path

os.environ.setdefault("MKL_CBWR", "AUTO")
os.environ.setdefault("MKL_DYNAMIC", "FALSE")

import numpy as np  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

HERE = Path(__file__).resolve().parent
#: Crease-zone radii tried, in thinnest member radii (2.0 is verify.TRUSS_CREASE_ZONE_RADII).
CREASE_RADII = (2.0, 3.0, 4.0)


def check_at(problem, res, cells: float, graded: bool | None = None) -> dict:
    """The design's check at ``cells`` per thinnest radius (``graded`` None: the shipped choice of
    mesh at that spacing): its figures and what the regular maximum needs to be recomputed with
    other crease zones (surface crease points, the support zone)."""
    import stressform.verification as ver_mod

    limits = {k: getattr(ver_mod, k) for k in ("MAX_CHECK_TETRAHEDRA", "MAX_TRUSS_CHECK_TETRAHEDRA")}
    for k, v in limits.items():                             # the finer spacing may exceed the shipped limits
        setattr(ver_mod, k, 10 * v)
    if graded is None:                                       # the shipped choice: the limit decides the mesher
        ver_mod.MAX_CHECK_TETRAHEDRA = limits["MAX_CHECK_TETRAHEDRA"]
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        ver, _ = ver_mod.verify_truss_result(problem, res, notes=[], timings={}, baseline=False,
                                             cells_per_radius=cells, graded=graded)
        seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        for k, v in limits.items():
            setattr(ver_mod, k, v)
    a = ver.analysis
    z = a.stress_zone
    creases = z["steps"]                                     # the joints' crease points (m)
    # (the zone ``in_zone`` holds the support / load zones and the shipped crease zones; larger crease
    # zones contain the shipped ones, so regular_with adds them to it)
    return {"cells": cells, "tets": ver.mesh["tetrahedra"], "dofs": ver.mesh["dofs"], "seconds": seconds, "cpu": cpu,
            "mesher": ver.mesh["mesher"], "solver": a.solver["name"], "compliance": a.metrics["compliance"],
            "peak": z["peak"], "regular": z["regular"], "regular_at": np.asarray(z["regular_at"]),
            "supports_only": z["regular_without_steps"], "points": a.model.points, "vm": a.vertex_von_mises,
            "zone": z["in_zone"], "creases": creases}


def regular_with(c: dict, radius: float) -> float:
    """The regular maximum of check ``c`` with crease zones of ``radius`` (m, >= the shipped one)."""
    keep = ~c["zone"]
    if len(c["creases"]):
        d, _ = cKDTree(c["creases"]).query(c["points"], distance_upper_bound=radius)
        keep &= ~(d < radius)
    return float(c["vm"][keep].max()) if keep.any() else float("nan")


def where(c: dict, res, problem) -> str:
    """Where the regular maximum sits: its distance to the nearest joint and along its member."""
    lay = res.truss
    nodes = lay.graph.nodes * problem.length_to_si
    a, b = nodes[lay.edges[:, 0]], nodes[lay.edges[:, 1]]
    p = c["regular_at"]
    D = b - a
    t = np.clip(np.einsum("ei,ei->e", p - a, D) / np.einsum("ei,ei->e", D, D), 0, 1)
    e = int(np.argmin(np.linalg.norm(a + t[:, None] * D - p, axis=1)))
    joint = float(np.linalg.norm(nodes - p, axis=1).min())
    return (f"{joint * 1e3:.2f} mm from a joint, on member {e} (r {lay.sized.radii[e] * 1e3:.2f} mm, "
            f"{t[e] * np.linalg.norm(D[e]) * 1e3:.1f} of {np.linalg.norm(D[e]) * 1e3:.1f} mm)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("example", nargs="?", default="truss-bar-bending")
    ap.add_argument("--cells", type=float, nargs="+", default=[1.0, 1.25])
    ap.add_argument("--no-append", action="store_true")
    ap.add_argument("--mesh", choices=("auto", "graded", "uniform"), default="auto",
                    help="auto: the shipped choice at the first spacing (the uniform grid while its estimate is "
                         "within MAX_CHECK_TETRAHEDRA, else the graded mesh), for every spacing")
    ap.add_argument("--min-radius", type=float, default=None,
                    help="optimize.min_radius (mesh units) instead of the example's (0.4 mm is the printable default)")
    args = ap.parse_args()

    from stressform.examples import EXAMPLES_DIR
    from stressform.methods.truss.pipeline import optimize
    from stressform.problem import load_problem
    from stressform.verdict import stress_limit

    path = EXAMPLES_DIR / f"{args.example}.toml"
    problem = load_problem(path)
    if args.min_radius is not None:                       # the problem file with another optimize.min_radius
        from stressform.problem import parse_problem, tomllib

        with open(path, "rb") as fh:
            data = tomllib.load(fh)
        data["optimize"]["min_radius"] = args.min_radius
        problem = parse_problem(data, path)
    res = optimize(problem)
    limit, _ = stress_limit(problem)
    r_min = float(res.truss.sized.radii.min())
    graded = {"auto": None, "graded": True, "uniform": False}[args.mesh]
    checks = []
    for cells in args.cells:
        checks.append(check_at(problem, res, cells, graded=graded))
        graded = checks[0]["mesher"] == "capsule-sdf-graded"   # the finer spacings on the same mesher
    head = ("| cells / radius | tets | DOFs | wall s | CPU s | compliance (J) | peak / limit | supports only | "
            + " | ".join(f"creases {k:g} r_min" for k in CREASE_RADII) + " | where (shipped zone) |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for c in checks:
        cols = [f"{c['cells']:g}", f"{c['tets']:,}", f"{c['dofs']:,}", f"{c['seconds']:.0f}", f"{c['cpu']:.0f}",
                f"{c['compliance']:.5g}",
                f"{c['peak'] / limit:.3f}", f"{c['supports_only'] / limit:.3f}",
                *(f"{regular_with(c, k * r_min) / limit:.3f}" for k in CREASE_RADII), where(c, res, problem)]
        lines.append("| " + " | ".join(cols) + " |")
    if len(checks) > 1:
        c0, c1 = checks[0], checks[1]
        change = lambda x0, x1: f"{(x1 / x0 - 1) * 100:+.1f}%"  # noqa: E731
        lines.append("| change | | | | | " + " | ".join([
            change(c0["compliance"], c1["compliance"]), change(c0["peak"], c1["peak"]),
            change(c0["supports_only"], c1["supports_only"]),
            *(change(regular_with(c0, k * r_min), regular_with(c1, k * r_min)) for k in CREASE_RADII), ""]) + " |")
    table = "\n".join(lines)
    print(table)
    if not args.no_append:
        stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        with open(HERE / "results" / "truss_check.md", "a") as fh:
            fh.write(f"\n## {args.example}{'' if args.min_radius is None else f' at min_radius {args.min_radius:g}'}: "
                     f"the P2 check of one frame design under refinement ({stamp}, "
                     f"{platform.node()}, {os.cpu_count()} cores)\n\n{checks[0]['mesher']} mesh, {checks[0]['solver']} "
                     f"solver. Thinnest radius {r_min * 1e3:.2f} mm; "
                     f"regular maxima over the limit ({limit / 1e6:.3g} MPa) outside the support and load "
                     f"zones and crease zones of the stated radii (bench/bench_truss_check_convergence.py).\n\n"
                     f"{table}\n")


if __name__ == "__main__":
    main()
