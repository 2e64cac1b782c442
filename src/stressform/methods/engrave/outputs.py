"""Files of an ``engrave`` run: the engraved part (STL), the grid densities (VTU), result.json and
report.html (DESIGN.md contract version 1).

This module sits with the method but writes files through ``stressform.report``; the command
line calls :func:`write_engrave_outputs` after :func:`stressform.methods.engrave.pipeline.optimize`
(and, optionally, the independent solid check of the part).
"""

from __future__ import annotations

import time
from pathlib import Path

import meshio
import numpy as np

from ... import __version__
from ...files import atomic_path
from ...geometry.mesh_io import write_mesh

MESH_NAME = "engraved.stl"
VTU_NAME = "engrave-grid.vtu"
REPORT_NAME = "report.html"
RESULT_NAME = "result.json"

#: Views of the report pictures (azimuth, elevation in degrees).
REPORT_VIEWS = (("three-quarter view", (-60.0, 30.0)), ("from above", (-90.0, 90.0)))


def write_grid_vtu(path: Path, result) -> None:
    """VTU (hexahedra, SI) of the super-element grid: cell ``density`` (mean sub-cube density
    Hbar, eq. 24-25) and ``strain_energy`` (J), point ``displacement`` (m) of the final design."""
    grid = result.grid
    mesh = meshio.Mesh(np.asarray(grid.points, dtype=np.float64), [("hexahedron", np.asarray(grid.elements))],
                       point_data={"displacement": np.asarray(result.displacement, dtype=np.float64)},
                       cell_data={"density": [np.asarray(result.density, dtype=np.float64)],
                                  "strain_energy": [np.asarray(result.strain_energy, dtype=np.float64)]})
    with atomic_path(path) as tmp:
        meshio.write(tmp, mesh, file_format="vtu")


def _summary(problem, result) -> dict:
    from ...problem import DOF_NAMES

    me = result.method
    mat = problem.material
    g = me["grid"]
    summary = {
        "Problem": f"{problem.name} ({problem.path.name})",
        "Mid-surface": f"{problem.mesh_path.name}, wall {problem.thickness:g} {problem.units}",
        "Material": f"{mat.name}: E = {mat.youngs_modulus:.4g} Pa, \u03bd = {mat.poisson_ratio:g}, "
                    f"density = {mat.density:g} kg/m\u00b3",
        "Supports": [f"{s.name}: {s.selector.text}, fixed {' '.join(DOF_NAMES[d] for d in s.dofs)}"
                     for s in problem.supports],
        "Loads": [f"{ld.name}: {ld.kind} {ld.value} on {ld.selector.text}" for ld in problem.loads],
        "Patterns": (f"{me['cells']} {me['pattern']} patterns{' (dual: kept islands and struts)' if me['dual'] else ''}, "
                     f"orientation {me['orientation']}, {me['variables']} variables"),
        "Grid": (f"{g['super_elements']} super elements of {g['super_element_size']:g} {g['units']}, "
                 f"{g['background_elements']} background cubes ({g['ratio']}), eta {g['eta']:.3g} {g['units']}"),
        "Result": (f"{me['status']} after {me['iterations']} iterations: e/e0 {me['e_over_e0']:.4f} at "
                   f"{me['final_volume_fraction']:.3f} of the shell volume (uniform start: "
                   f"{me['initial_e_over_e0']:.4f})"),
    }
    sw = me.get("same_weight_uniform")
    if sw:
        summary["Same weight"] = (f"a uniform wall of {sw['thickness'] / problem.length_to_si:.3g} {problem.units} "
                                  "(the engraved part's volume) "
                                  f"is {sw['compliance_ratio']:.3f}x as compliant as the engraved part (P2 solids)")
    return summary


def _pictures(problem, result) -> list[dict]:
    from ...report.render import render_mesh

    pics = []
    V = result.solid_vertices * problem.length_to_si
    for title, view in REPORT_VIEWS:
        try:
            img, _ = render_mesh(V, result.solid_faces, None, view=view, size=(800, 600))
        except ValueError:
            continue
        pics.append({"title": f"engraved part, {title}", "image": img,
                     "caption": f"{len(result.solid_faces)} triangles (marching cubes of Phi = 0)"})
    return pics


def write_engrave_outputs(out_dir: str | Path, problem, result, verification: dict | None = None,
                          report: bool = True) -> dict:
    """Write engraved.stl, engrave-grid.vtu, result.json and report.html into ``out_dir``.

    Parameters
    ----------
    out_dir : folder (created if missing).
    problem : the validated Problem.
    result : :class:`~stressform.methods.engrave.pipeline.EngraveResult`.
    verification : dict, optional
        Entries added to result.json as they are (``"verification"``, ``"baseline"``, ...), from
        the independent solid check the command line runs.
    report : bool
        Also render report.html.

    Returns
    -------
    dict
        The result.json content (SI units).
    """
    from ...report.html import write_report
    from ...report.result import METRIC_KEYS, json_safe, write_result

    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_mesh(out / MESH_NAME, result.solid_vertices, result.solid_faces)
    write_grid_vtu(out / VTU_NAME, result)
    outputs = {"mesh": MESH_NAME, "vtu": VTU_NAME, "result": RESULT_NAME}
    if report:
        outputs["report"] = REPORT_NAME
    g = result.grid
    me = dict(result.method)
    doc = {
        "stressform_version": __version__,
        "command": "run",
        "problem": problem.path.name,
        "model": {"kind": "super-element grid", "vertices": int(g.n_nodes), "elements": int(g.n_elements),
                  "dofs": int(g.ndof), "order": 1, "background_elements": me["grid"]["background_elements"]},
        "metrics": {k: result.final.get(k) for k in METRIC_KEYS},
        "initial": {k: result.initial.get(k) for k in METRIC_KEYS},
        "final": {k: result.final.get(k) for k in METRIC_KEYS},
        "full_shell": {k: result.full_shell.get(k) for k in METRIC_KEYS},
        "method": me,
        "history": result.history,
        "solver": me.get("solver", {}),
        "timings": dict(result.timings),
        "outputs": outputs,
        "notes": list(result.notes),
    }
    if verification:
        doc.update(verification)
    doc = json_safe(doc)
    if report:
        table = {"un-engraved shell (e0)": doc["full_shell"], "uniform start": doc["initial"], "optimized": doc["final"]}
        ver = doc.get("verification")
        if isinstance(ver, dict):
            table["verified"] = ver.get("metrics", ver)
        hist = [{"iteration": h["iteration"], "e_over_e0": h["e_over_e0"], "volume_fraction": h["volume_fraction"]}
                for h in doc["history"]]
        write_report(out / REPORT_NAME, title=f"stressform engrave: {problem.name}",
                     problem_summary=_summary(problem, result), metrics_table=table,
                     pictures=_pictures(problem, result), history=hist, timings=doc["timings"], notes=doc["notes"])
    doc["timings"]["outputs"] = time.perf_counter() - t0
    write_result(out / RESULT_NAME, doc)
    return doc
