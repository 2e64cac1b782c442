"""Files of a ``truss`` run: truss.stl, truss.vtu, result.json and report.html (atomic writes)."""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np

from ... import __version__
from ...files import atomic_path
from ...geometry.mesh_io import write_mesh
from ...report.html import (
    DEFAULT_VIEW,
    LEGEND_SIZE,
    PICTURE_SIZE,
    _number,
    problem_markers,
    write_report,
)
from ...report.render import colorbar, render_mesh
from ...report.result import METRIC_KEYS, json_safe, write_result
from .pipeline import TrussLayout, TrussResult

#: Pictures of the truss solid are skipped above this many triangles (the software rasterizer
#: then takes seconds per view).
MAX_PICTURE_TRIANGLES = 600_000


def write_truss_vtu(path: Path, problem, layout: TrussLayout) -> None:
    """The truss graph as VTK lines (SI positions) with per-member radius (m), axial force (N),
    largest normal stress (Pa), length (m) and family (0-2 interior, 3 boundary), and per-node
    support / load markers."""
    to_si = problem.length_to_si
    s = layout.sized
    nodes = layout.graph.nodes * to_si
    lengths = np.linalg.norm(nodes[layout.edges[:, 1]] - nodes[layout.edges[:, 0]], axis=1)
    cell = {"radius": s.radii, "axial_force": s.axial_forces, "stress": s.stresses, "length": lengths,
            "family": layout.edge_family.astype(np.float64)}
    point = {"fixed": layout.fixed.any(axis=1).astype(np.float64), "load": layout.loads[:, :3],
             "displacement": s.displacements[:, :3], "kind": layout.graph.node_kind.astype(np.float64)}
    mesh = meshio.Mesh(nodes, [("line", np.asarray(layout.edges, dtype=np.int64))],
                       point_data={k: np.asarray(v, dtype=np.float64) for k, v in point.items()},
                       cell_data={k: [np.asarray(v, dtype=np.float64)] for k, v in cell.items()})
    with atomic_path(path) as tmp:
        meshio.write(tmp, mesh, file_format="vtu")


def frame_metrics(problem, layout: TrussLayout, printed_volume: float) -> dict:
    """A result.json metrics dict of the frame model (SI): compliance f.u, the largest nodal
    displacement, the largest member stress (in the max_von_mises slot: for the frame it is the
    largest normal stress |N|/A + M r/I), the printed volume and its mass."""
    s = layout.sized
    ys = problem.material.yield_strength
    return {"compliance": s.compliance,
            "max_displacement": float(np.linalg.norm(s.displacements[:, :3], axis=1).max(initial=0.0)),
            "max_von_mises": s.max_stress, "volume": printed_volume,
            "mass": printed_volume * problem.material.density,
            "safety_factor": float(ys / s.max_stress) if ys is not None and s.max_stress > 0 else None}


def truss_result(problem, result: TrussResult, outputs: dict, verification=None, baseline_verification=None) -> dict:
    """The result.json dictionary of a truss run (contract of DESIGN.md; SI units)."""
    a = result.analysis
    model = result.model
    final = frame_metrics(problem, result.truss, result.method["printed_volume"])
    out = {
        "stressform_version": __version__,
        "command": "run",
        "problem": problem.path.name,
        "model": {"kind": "solid", "vertices": len(model.points), "elements": len(model.elements),
                  "dofs": int(model.ndof), "order": model.order},
        "metrics": final,
        "initial": {k: a.metrics[k] for k in METRIC_KEYS},
        "final": final,
        "history": list(result.truss.sized.history),
        "reactions": dict(a.reactions),
        "loads_total": a.f.reshape(-1, 3).sum(axis=0),
        "solver": a.solver,
        "method": result.method,
        "timings": dict(result.timings),
        "outputs": outputs,
    }
    if result.axis is not None:
        base = result.method["axis_baseline"]
        out["baseline"] = {"kind": "axis-lattice", "model": "frame",
                           "metrics": {"compliance": base["frame_compliance"], "max_von_mises": base["frame_max_stress"],
                                       "volume": base["volume"]},
                           "compliance_ratio": base["compliance_ratio"], "max_stress_ratio": base["max_stress_ratio"]}
    if verification is not None:
        vm = verification.metrics
        out["verification"] = {"metrics": {k: vm[k] for k in METRIC_KEYS}, "mesh": verification.mesh, "order": 2,
                               "frame_prediction_compliance": final["compliance"],
                               "solid_over_frame_compliance": vm["compliance"] / final["compliance"],
                               "notes": list(verification.notes)}
        if baseline_verification is not None and "baseline" in out:
            bm = baseline_verification.metrics
            out["baseline"]["verified"] = {
                "metrics": {k: bm[k] for k in METRIC_KEYS}, "mesh": baseline_verification.mesh,
                "compliance_ratio": bm["compliance"] / vm["compliance"],
                "max_stress_ratio": bm["max_von_mises"] / vm["max_von_mises"]}
    if result.notes:
        out["notes"] = list(dict.fromkeys(result.notes))
    return json_safe(out)


def _pictures(problem, result: TrussResult) -> list[dict]:
    """Three-quarter views of the solid's stress (the analysis) and of the printed truss."""
    to_si = problem.length_to_si
    pics = []
    markers = problem_markers(problem, result.model)
    a = result.analysis
    V = result.model.points
    img, meta = render_mesh(V, result.model.surface, a.vertex_von_mises / 1e6, view=DEFAULT_VIEW,
                            size=PICTURE_SIZE, markers=markers)
    pics.append({"title": "solid: von Mises stress (paper 004 §4.1)", "image": img,
                 "caption": f"Linear elasticity of the full solid on {len(result.model.elements)} tets; its stress "
                            "field guides the truss.",
                 "legend": colorbar(meta["vmin"], meta["vmax"], "viridis", "von Mises [MPa]", LEGEND_SIZE)})
    Vs, Fs = result.solid_vertices, result.solid_faces
    if 0 < len(Fs) <= MAX_PICTURE_TRIANGLES:
        img, _ = render_mesh(Vs * to_si, Fs, None, view=DEFAULT_VIEW, size=PICTURE_SIZE, markers=markers)
        c = result.method["counts"]
        r = result.method["radius"]
        pics.append({"title": "printed truss", "image": img,
                     "caption": f"{c['members']} members on {c['nodes']} nodes; radius {_number(r['min'] / to_si)}-"
                                f"{_number(r['max'] / to_si)} {problem.units} ({result.method['sizing']} sizing)."})
    return pics


def write_truss_outputs(out_dir, problem, result: TrussResult, verification=None, baseline_verification=None
                        ) -> dict:
    """Write truss.stl, truss.vtu, result.json and report.html into ``out_dir``; return result.json's
    dict. ``verification`` (a :class:`stressform.verify.Verification` of the truss, verify_truss)
    adds its metrics; ``baseline_verification`` (the axis lattice's) the solid compliance ratio."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_mesh(out / "truss.stl", result.solid_vertices, result.solid_faces)
    write_truss_vtu(out / "truss.vtu", problem, result.truss)
    outputs = {"mesh": "truss.stl", "vtu": "truss.vtu", "report": "report.html"}
    res = truss_result(problem, result, outputs, verification, baseline_verification)
    m = res["method"]
    summary = {"Problem": f"{problem.name} ({problem.path.name})",
               "Mesh": f"{problem.mesh_path.name}: {m['vertices']} vertices, {m['tets']} tets, units {problem.units}",
               "Material": problem.material.name,
               "Truss": f"field {m['field']}, resolution {m['resolution']:g}, regularity {m['regularity']:g}, "
                        f"{m['sizing']} sizing, volume fraction {m['volume_fraction']:g}",
               "Supports": [s.name for s in problem.supports], "Loads": [ld.name for ld in problem.loads]}
    table = {"solid (initial)": res["initial"], "truss (frame)": res["final"]}
    if "baseline" in res:
        table["axis lattice (frame)"] = res["baseline"]["metrics"]
    if "verification" in res:
        table["truss (verified)"] = res["verification"]["metrics"]
    if "verified" in res.get("baseline", {}):
        table["axis lattice (verified)"] = res["baseline"]["verified"]["metrics"]
    write_report(out / "report.html", title=f"stressform truss: {problem.name}", problem_summary=summary,
                 metrics_table=table, pictures=_pictures(problem, result), history=res.get("history") or None,
                 timings=res["timings"], notes=res.get("notes"))
    write_result(out / "result.json", res)
    return res
