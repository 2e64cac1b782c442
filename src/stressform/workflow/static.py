"""Analyse-only runs (``stressform analyze``, and ``run`` without ``[optimize]``) and the
independent check of a given mesh (``stressform verify``)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..analysis import analyze as analyze_problem
from ..analysis import build_model
from ..errors import InputError
from ..geometry.mesh_io import check_unit, read_mesh
from ..geometry.repair import OpenSolidError, repair_mesh
from ..report.html import analysis_report
from ..report.ply import write_part_ply
from ..report.result import analysis_result, json_safe, write_result
from ..report.vtu import write_analysis_vtu
from ..verdict import analysis_facts, build_verdict
from ..verification import baseline_entry, uniform_shell_thickness, verify_mesh, verify_uniform_shell
from .base import RunResult, quiet
from ..units import fmt_energy, fmt_length, fmt_mass, fmt_point, fmt_stress, fmt_volume, number
from .format import units_of


def write_surface_ply(path: Path, analysis, units: str) -> None:
    """The analysed surface (a shell's mid-surface, a solid's boundary) with von Mises stress as
    vertex colours and the vertex fields as PLY properties, in ``units`` and MPa."""
    m = analysis.model
    pf = analysis.fields["point"]
    fields = {"von_mises": analysis.vertex_von_mises,
              "displacement_magnitude": np.linalg.norm(pf["displacement"], axis=1)}
    if "thickness" in pf:
        fields["thickness"] = pf["thickness"]
    n = int(m.surface.max()) + 1
    write_part_ply(path, m.points[:n], m.surface, {k: v[:n] for k, v in fields.items()}, "von_mises", units=units)


def analyze(problem, out: Path, progress=None, command: str = "analyze") -> RunResult:
    """Static analysis of ``problem``: result.json, analysis.vtu, part.ply and report.html in ``out``."""
    progress = progress or quiet
    t_start = time.perf_counter()
    progress(f"problem {problem.path.name}: {problem.kind}, mesh {problem.mesh_path.name}")
    analysis = analyze_problem(problem, progress=progress)
    progress(f"writing {out}/")
    t0 = time.perf_counter()
    write_analysis_vtu(out / "analysis.vtu", analysis, problem.units)
    write_surface_ply(out / "part.ply", analysis, problem.units)
    analysis.timings["write"] = time.perf_counter() - t0
    outputs = {"vtu": "analysis.vtu", "ply": "part.ply", "report": "report.html"}
    analysis.timings["total"] = time.perf_counter() - t_start
    result = analysis_result(command, problem, analysis, outputs)
    result["verdict"] = json_safe(build_verdict(problem, result, analysis_facts(analysis)))
    progress("rendering the report")
    analysis_report(out / "report.html", problem, analysis, result)
    write_result(out / "result.json", result)
    return RunResult(result, out)


def analysis_summary(result: dict, out: Path) -> list[str]:
    """The console lines of an analysis, in the problem's units and MPa."""
    m, mo, u = result["metrics"], result["model"], units_of(result)
    lines = [f"  model      {mo['kind']}, {mo['vertices']} nodes, {mo['elements']} elements, {mo['dofs']} DOFs",
             f"  solver     {result['solver']['name']} (relative residual {result['solver']['relative_residual']:.1e})",
             f"  compliance {fmt_energy(m['compliance'])}   max displacement {fmt_length(m['max_displacement'], u)}",
             f"  max von Mises {fmt_stress(m['max_von_mises'])}   safety factor {number(m['safety_factor'])}",
             f"  volume {fmt_volume(m['volume'], u)}   mass {fmt_mass(m['mass'])}"]
    for name, p in result["probes"].items():
        lines.append(f"  probe {name}: displacement {fmt_point(p['displacement'], u)}")
    lines.append(f"  outputs    {out}/: result.json, analysis.vtu (ParaView), report.html, part.ply")
    return lines


def metrics_line(label: str, m: dict, units: str) -> str:
    """One console line of a part's metrics (SI) in ``units`` and MPa."""
    return (f"  {label:10s} compliance {fmt_energy(m['compliance'])}, max displacement "
            f"{fmt_length(m['max_displacement'], units)}, max von Mises {fmt_stress(m['max_von_mises'])}, "
            f"volume {fmt_volume(m['volume'], units)}")


def verify(problem, mesh_path: str | Path, out: Path, refine: int = 0, convergence: bool = False,
           baseline: str | None = None, progress=None) -> RunResult:
    """The independent P2 solid check of a part's closed mesh (in the problem's units) under the
    problem's supports and loads; with ``baseline="uniform-shell"`` (shell problems) also the
    constant-thickness shell of the same volume. Writes result.json (with the verdict),
    verification.vtu and report.html."""
    progress = progress or quiet
    t_start = time.perf_counter()
    if baseline is not None and baseline != "uniform-shell":
        raise InputError(f"baseline: unknown baseline {baseline!r} (available: uniform-shell)")
    if baseline and problem.kind != "shell":
        raise InputError(f"{problem.path.name}: --baseline uniform-shell needs a shell problem (geometry.kind = \"shell\")")
    mesh_path = Path(mesh_path)
    if not mesh_path.is_file():
        raise InputError(f"mesh file '{mesh_path}' not found (give the part's closed mesh: STL OBJ PLY OFF 3MF)")
    mesh = read_mesh(mesh_path)
    check_unit(mesh, problem.units)
    name = mesh_path.name
    if mesh.faces is None or len(mesh.faces) == 0:
        raise InputError(f"{name}: verify needs a closed triangle mesh of the part, got no surface triangles")
    shell = build_model(problem) if problem.kind == "shell" else None  # the problem's mid-surface
    try:
        V, F, _ = repair_mesh(mesh.vertices, mesh.faces, kind="solid", split_non_manifold=False, fill=False,
                              units=problem.units)
        progress(f"verifying {name} ({len(F)} triangles) under {problem.path.name}")
        ver = verify_mesh(problem, V, F, refine=refine, convergence=convergence, progress=progress, shell_model=shell)
    except OpenSolidError as e:     # its advice (repair = true, kind = "shell") is for a problem's mesh
        noun = "hole" if e.holes == 1 else "holes"
        raise InputError(f"{name}: the part's mesh is not closed: {e.holes} {noun} bounded by {e.edges} edges "
                         f"(first at {fmt_point(np.multiply(e.where, problem.length_to_si), problem.units)}); verify "
                         "checks a closed solid: give the part's closed mesh (the STL an optimization writes, not "
                         "a mid-surface) or close the holes in a mesh editor") from None
    except InputError as e:
        if str(e).startswith(name):
            raise
        raise InputError(f"{name}: {e}") from None
    write_analysis_vtu(out / "verification.vtu", ver.analysis, problem.units)
    ver.analysis.timings["total"] = time.perf_counter() - t_start
    result = analysis_result("verify", problem, ver.analysis, {"vtu": "verification.vtu", "report": "report.html"})
    result["verification"] = json_safe({"metrics": result["metrics"], "mesh": ver.mesh,
                                        "convergence": ver.convergence, "order": 2})
    if baseline:
        t_b = uniform_shell_thickness(ver.metrics["volume"], shell)
        progress(f"baseline: uniform shell of the same volume, t = {fmt_length(t_b, problem.units)}")
        base = verify_uniform_shell(problem, t_b / problem.length_to_si, shell, progress=progress)
        result["baseline"] = json_safe(baseline_entry("uniform-shell", t_b, base, ver))
    result["verdict"] = json_safe(build_verdict(problem, result, analysis_facts(ver.analysis)))
    progress("rendering the report")
    analysis_report(out / "report.html", problem, ver.analysis, result, layer=("checked solid (P2)", "verified"))
    write_result(out / "result.json", result)
    return RunResult(result, out)


def verify_summary(result: dict, out: Path) -> list[str]:
    u = units_of(result)
    lines = [metrics_line("solid", result["metrics"], u)]
    c = result["verification"].get("convergence")
    if c and c.get("compliance_change") is not None:
        lines.append(f"  one refinement finer ({c['tetrahedra']} tets): compliance changes "
                     f"{100 * c['compliance_change']:.2f}%, max von Mises {100 * c['max_von_mises_change']:.2f}%")
    if c and c.get("converged") is False:
        lines.append(f"  the check mesh did not converge to {100 * c['tolerance']:g}% in compliance "
                     f"({result['verification']['mesh']['tetrahedra']} tets; size limit)")
    if "baseline" in result:
        b = result["baseline"]
        lines += [metrics_line("baseline", b["metrics"], u),
                  f"  compliance ratio baseline/part {b['compliance_ratio']:.3f}, "
                  f"max stress ratio {b['max_stress_ratio']:.3f}"]
    lines.append(f"  outputs    {out / 'result.json'}, {out / 'verification.vtu'}")
    return lines
