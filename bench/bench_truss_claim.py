"""The truss acceptance claim on the shipped bars and bridge: stress-aligned against axis lattice.

For each example (truss-bar-bending, -sliding, -compression, -torsion, truss-bridge) this runs the
method in-process and prints, at equal member volume:

- ``C_axis / C_truss``: frame compliance of the axis lattice over the stress-aligned truss, both of
  one radius (the paper's §5), each at its stiffest of ``phase_search`` lattice translations;
- ``C_unif / C_compl``: how much the minimum-compliance sizing (optimality criteria, same volume)
  lowers the stress-aligned truss's compliance, and ``C_axis / C_compl`` against the uniform lattice;
- ``sized both``: C_axis,compl / C_truss,compl when both are sized for compliance;
- ``V_stress / V_unif`` and ``C_unif / C_stress``: the fully stressed design (``max_radius`` raised
  to half a cell so that the examples' loads can be met) and the uniform truss of its volume;
- with ``--solid RHO``: the P2 solid check (verify.verify_truss_result, geometry.capsule_tets) of
  both layouts at resolution RHO (fewer, thicker members than the examples' 12, so that the meshes
  stay under verify.MAX_CHECK_TETRAHEDRA): solid / frame compliance of each, and the solid ratio
  C_axis / C_truss.

The bridge is meshed by fTetWild, which is not repeatable: ``--repeat N`` runs it N times.

Usage: .venv/bin/python bench/bench_truss_claim.py [--repeat N] [--solid RHO] [--no-append] [case ...]
(appends to bench/results/truss.md)
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
EXAMPLES = ROOT / "src" / "stressform" / "examples"
sys.path.insert(0, str(ROOT / "src"))

CASES = ("bar-bending", "bar-sliding", "bar-compression", "bar-torsion", "bridge")


def problem_for(case: str, **optimize_keys):
    """The shipped example with its mesh path made absolute and ``optimize_keys`` set."""
    from stressform.problem import parse_problem, tomllib

    path = EXAMPLES / f"truss-{case}.toml"
    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    data["geometry"]["mesh"] = str((EXAMPLES / data["geometry"]["mesh"]).resolve())
    data["optimize"].update(optimize_keys)
    data.pop("check", None)
    return parse_problem(data, path)


def run(case: str, solid_rho: float | None) -> dict:
    from stressform.errors import StressformError
    from stressform.methods.truss.pipeline import cell_size, optimize

    row: dict = {"case": case}
    t0 = time.perf_counter()
    res = optimize(problem_for(case))
    row["time"] = time.perf_counter() - t0
    m = res.method
    row["ratio"] = m["axis_baseline"]["compliance_ratio"]
    row["spread"] = (m["lattice_phase"]["spread"], m["axis_baseline"]["lattice_phase"]["spread"])
    row["align"] = m["frame_alignment_deg"]

    comp = optimize(problem_for(case, sizing="compliance")).method
    row["unif_over_compl"] = comp["frame_uniform"]["compliance"] / comp["frame_sized"]["compliance"]
    row["axis_over_compl"] = comp["axis_baseline"]["frame_compliance"] / comp["frame_sized"]["compliance"]
    row["sized_both"] = comp["axis_baseline"].get("sized_compliance_ratio")

    cell = cell_size(res.model.domain.V, m["resolution"])                  # mesh units
    try:
        st = optimize(problem_for(case, sizing="stress", baseline=False, max_radius=0.5 * cell)).method
        row["stress_volume"] = st["frame_sized"]["volume"] / st["frame_uniform"]["volume"]
        row["unif_over_stress"] = st["uniform_at_sized_volume"]["compliance"] / st["frame_sized"]["compliance"]
    except StressformError as e:
        row["stress_error"] = str(e).split(": ")[-1][:80]

    if solid_rho is not None:
        from stressform.verification import verify_truss_result

        problem = problem_for(case, resolution=solid_rho)
        low = optimize(problem)
        t1 = time.perf_counter()
        ver, base = verify_truss_result(problem, low)
        row["solid_time"] = time.perf_counter() - t1
        row["solid_frame_ratio"] = low.method["axis_baseline"]["compliance_ratio"]
        if ver is None:
            row["solid_note"] = next((n for n in low.notes if n.startswith("P2 check")), "skipped")
        else:
            row["solid_over_frame"] = ver.metrics["compliance"] / low.truss.uniform.compliance
            row["solid_tets"] = ver.mesh["tetrahedra"]
            if base is not None:
                row["axis_solid_over_frame"] = base.metrics["compliance"] / low.axis.uniform.compliance
                row["solid_ratio"] = base.metrics["compliance"] / ver.metrics["compliance"]
                row["solid_tets"] += base.mesh["tetrahedra"]
    return row


def _f(x, fmt=".3f") -> str:
    return "–" if x is None else format(x, fmt)


def table(rows: list[dict], solid_rho) -> str:
    head = ("| case | C_axis / C_truss (uniform) | phase spread truss / axis | r1 alignment (deg) | "
            "C_unif / C_compl | C_axis / C_compl | sized both | V_stress / V_unif | C_unif / C_stress | time s |")
    if solid_rho is not None:
        head += (f" ρ = {solid_rho:g}: frame ratio | solid ratio | solid / frame truss | solid / frame axis | "
                 "P2 tets (both) | check s |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        stress = (f"{_f(r.get('stress_volume'))} | {_f(r.get('unif_over_stress'))}" if "stress_error" not in r
                  else f"infeasible ({r['stress_error']}) | –")
        line = (f"| {r['case']} | {_f(r['ratio'])} | {r['spread'][0]:.2f} / {r['spread'][1]:.2f} | {r['align']:.1f} | "
                f"{_f(r['unif_over_compl'])} | {_f(r['axis_over_compl'])} | {_f(r.get('sized_both'))} | {stress} | "
                f"{r['time']:.1f} |")
        if solid_rho is not None:
            if "solid_over_frame" in r:
                line += (f" {_f(r['solid_frame_ratio'])} | {_f(r.get('solid_ratio'))} | {_f(r['solid_over_frame'])} | "
                         f"{_f(r.get('axis_solid_over_frame'))} | {r['solid_tets']:,} | {r['solid_time']:.0f} |")
            else:
                line += f" {_f(r['solid_frame_ratio'])} | {r.get('solid_note', '')[:90]} | | | | |"
        lines.append(line)
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", default=list(CASES))
    ap.add_argument("--repeat", type=int, default=1, help="runs of the fTetWild-meshed bridge")
    ap.add_argument("--solid", type=float, default=None, metavar="RHO",
                    help="also run the P2 solid check of both layouts at this resolution")
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args(argv)
    rows = []
    for case in args.cases:
        for _ in range(args.repeat if case == "bridge" else 1):
            rows.append(run(case, args.solid))
            print(f"{case}: C_axis / C_truss {rows[-1]['ratio']:.3f} ({rows[-1]['time']:.1f} s)", flush=True)
    text = table(rows, args.solid)
    print(text)
    if not args.no_append:
        stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        header = (f"\n## Claim: stress-aligned against axis lattice, {stamp} ({platform.node()}, {os.cpu_count()} "
                  f"cores; bench_truss_claim.py{f' --solid {args.solid:g}' if args.solid else ''})\n\n")
        with open(HERE / "results" / "truss.md", "a") as fh:
            fh.write(header + text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
