"""Workflow of method ``engrave`` (paper 000): the engraved part (STL), the grid densities (VTU),
the P2 checks of the engraved part and of the un-engraved shell (e / e0) and of the uniform wall of
the same weight, result.json and report.html (DESIGN.md contract version 1).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..methods.engrave.pipeline import CHECKPOINT_NAME, optimize
from ..problem import DOF_NAMES
from ..report.html import material_text, write_report
from ..report.render import render_mesh
from ..report.result import METRIC_KEYS, run_result, write_result
from ..report.vtu import write_vtu
from ..verification import (SHELL_SAMPLING_REACH, baseline_entry, uniform_shell_thickness, verify_height_field,
                            verify_uniform_shell_sampled)
from ..options.engrave import EngraveOptions
from ..units import fmt_length
from .base import Baseline, Check, Workflow, write_part

MESH_NAME = "engraved.stl"
#: The check's smallest feature when the method reports none: a tenth of the wall (mesh units).
MIN_FEATURE_PER_THICKNESS = 0.1
VTU_NAME = "engrave-grid.vtu"
REPORT_NAME = "report.html"
RESULT_NAME = "result.json"

#: Views of the report pictures (azimuth, elevation in degrees).
REPORT_VIEWS = (("three-quarter view", (-60.0, 30.0)), ("from above", (-90.0, 90.0)))


def write_grid_vtu(path: Path, result, units: str) -> None:
    """VTU (hexahedra, in ``units``) of the super-element grid: cell ``density`` (mean sub-cube
    density Hbar, eq. 24-25) and ``strain_energy`` (J), point ``displacement`` of the final design."""
    grid = result.grid
    write_vtu(path, grid.points, np.asarray(grid.elements), {"displacement": result.displacement},
              {"density": result.density, "strain_energy": result.strain_energy}, units)


def _summary(problem, result, me: dict) -> dict:
    mat = problem.material
    g = me["grid"]
    summary = {
        "Problem": f"{problem.name} ({problem.path.name})",
        "Mid-surface": f"{problem.mesh_path.name}, wall {problem.thickness:g} {problem.units}",
        "Material": material_text(mat),
        "Supports": [f"{s.name}: {s.selector.text}, fixed {' '.join(DOF_NAMES[d] for d in s.dofs)}"
                     for s in problem.supports],
        "Loads": [f"{ld.name}: {ld.kind} {ld.value} on {ld.selector.text}" for ld in problem.loads],
        "Patterns": (f"{me['cells']} {me['pattern']} patterns{' (dual: kept islands and struts)' if me['dual'] else ''}, "
                     f"orientation {me['orientation']}, {me['variables']} variables"),
        "Grid": (f"{g['super_elements']} super elements of {g['super_element_size']:g} {g['units']}, "
                 f"{g['background_elements']} background cubes ({g['ratio']}), eta {g['eta']:.3g} {g['units']}"),
        "Result": (f"{me['status']} after {me['iterations']} iterations: e/e0 {me['e_over_e0']:.4f} at "
                   f"{me['final_volume_fraction']:.3f} of the shell volume (uniform start: "
                   f"{me['initial_e_over_e0']:.4f})" if me.get("e_over_e0") is not None else
                   f"preview: the uniform start at {me['final_volume_fraction']:.3f} of the shell volume, "
                   "not analysed"),
    }
    sw = me.get("same_weight_uniform")
    if sw:
        summary["Same weight"] = (f"a uniform wall of {fmt_length(sw['thickness'], problem.units, 3)} "
                                  "(the engraved part's volume) "
                                  f"is {sw['compliance_ratio']:.3f}x as compliant as the engraved part (P2 solids)")
    return summary


def _layout_picture(problem, result) -> dict | None:
    """The mid-surface coloured by Voronoi cell (each face by the cell of its centroid's nearest
    centre), the pattern centres marked: the layout of paper 000 §4.2.1 (Fig. 6(b))."""
    from scipy.spatial import cKDTree

    if result.model is None:
        return None
    V, F = result.model.domain.V, result.model.domain.F
    label = cKDTree(result.layout.centers).query(V[F].mean(axis=1))[1]
    # neighbouring cells get distant colours: a cell's colour is its index scrambled
    colour = (label * 7919) % max(len(result.layout.centers), 1)
    to_si = problem.length_to_si
    try:
        img, _ = render_mesh(V * to_si, F, colour.astype(np.float64), view=REPORT_VIEWS[0][1], size=(800, 600),
                             cmap="tab20", per_face=True,
                             markers=[{"kind": "hotspot", "points": result.layout.centers * to_si}])
    except ValueError:
        return None
    return {"title": "layout: Voronoi cells and pattern centres", "image": img,
            "caption": f"{len(result.layout.centers)} cells on the mid-surface (restricted Voronoi, paper 000 "
                       "§4.2.1); dots: the pattern centres"}


def _pictures(problem, result) -> list[dict]:
    pics = []
    layout = _layout_picture(problem, result)
    if layout is not None:
        pics.append(layout)
    V = result.solid_vertices * problem.length_to_si
    for title, view in REPORT_VIEWS:
        try:
            img, _ = render_mesh(V, result.solid_faces, None, view=view, size=(800, 600))
        except ValueError:
            continue
        pics.append({"title": f"engraved part, {title}", "image": img,
                     "caption": f"{len(result.solid_faces)} triangles (marching cubes of Phi = 0)"})
    return pics


def engrave_scene(problem, res, check=None, verdict: dict | None = None):
    """The report's 3D view of an engrave run: the engraved part (coloured by the verified stress
    when checked) and the un-engraved shell (the initial design; its check where made), hidden."""
    from ..report.scene import analysis_layer, problem_scene

    scene = problem_scene(problem, res.model, verdict)
    if check is not None and check.part is not None:
        analysis_layer(scene, "engraved part, verified (P2 solid)", check.part.analysis, problem, source="verified")
    elif len(res.solid_faces):
        # the super-element model's displacement (first load case) at the grid node nearest each vertex
        from scipy.spatial import cKDTree

        to_si = problem.length_to_si
        _, node = cKDTree(res.grid.points).query(res.solid_vertices * to_si)
        u = res.displacement[node] / to_si
        scene.add_surface("engraved part (engraved.stl)", res.solid_vertices, res.solid_faces, [
            {"name": f"displacement (model, case {problem.load_cases[0]})", "unit": problem.units, "cmap": "magma",
             "values": {"all": np.linalg.norm(u, axis=1)}}])
    full = check.extra.get("full") if check is not None else None
    if full is not None:
        analysis_layer(scene, "un-engraved shell, verified (initial design)", full.analysis, problem,
                       source="verified", visible=False)
    else:
        m = res.model
        scene.add_surface("un-engraved shell (initial design)", m.points / problem.length_to_si, m.surface,
                          visible=False)
    return scene


class EngraveWorkflow(Workflow):
    name = "engrave"
    options = EngraveOptions
    resumable = True
    checkpoint_name = CHECKPOINT_NAME
    mesh_name = MESH_NAME
    previewable = True

    def optimize(self, problem, progress, checkpoint, resume, preview: bool = False):
        progress(f"problem {problem.path.name}: engrave (paper 000) of {problem.mesh_path.name}"
                 + (" (preview: the layout and the start)" if preview else ""))
        return optimize(problem, progress=progress, checkpoint=checkpoint, resume=resume, preview=preview)

    def verify(self, problem, res, progress):
        """The engraved part and the un-engraved shell (e0), both P2 solids sampled over the
        mid-surface on one sampling mesh."""
        t0 = time.perf_counter()
        progress("verifying the engraved part (P2 solid over the mid-surface)")
        model = res.model
        V, F = model.domain.V, model.elements
        t = float(problem.thickness)
        min_feature = float(res.method.get("min_feature") or MIN_FEATURE_PER_THICKNESS * t)     # mesh units
        ver = verify_height_field(problem, res.solid_vertices, res.solid_faces, V, F, SHELL_SAMPLING_REACH * t, min_feature,
                                  shell_model=model, progress=progress)
        notes = []
        progress("verifying the un-engraved shell (e0)")
        try:
            full = verify_uniform_shell_sampled(problem, t, model, ver, progress=progress)
        except InputError as e:                 # e.g. the shell self-intersects when extruded at t
            # the un-engraved shell as the part was made: marching cubes of phi_shell, where the
            # walls that would cross merge as they do in the engraved part
            Vf, Ff, _ = res.shell_solid()
            full = verify_height_field(problem, Vf, Ff, V, F, SHELL_SAMPLING_REACH * t, min_feature, shell_model=model,
                                       progress=progress, sampling=ver.sampling)
            notes.append(f"the un-engraved shell's extrusion failed ({e}); e0 was checked on the marching-cubes "
                         "solid of phi_shell instead, made as the engraved part is")
        e = ver.metrics["compliance"] / full.metrics["compliance"]
        return Check(ver, {"e_over_e0": e, "time_s": time.perf_counter() - t0}, {"full": full},
                     notes + list(ver.notes))

    def baseline(self, problem, res, check, progress):
        """The un-engraved shell (e0) is the baseline; the uniform wall thinned to the engraved
        part's volume (the same-weight alternative) goes into ``method.same_weight_uniform``."""
        if check is None:
            return None
        entry = baseline_entry("full-shell", None, check.extra["full"], check.part)
        t_same = uniform_shell_thickness(res.method["solid"]["volume"], res.model) / problem.length_to_si
        progress(f"verifying the uniform shell of the same weight (t = {fmt_length(t_same * problem.length_to_si, problem.units, 3)})")
        try:
            same = verify_uniform_shell_sampled(problem, t_same, res.model, check.part, progress=progress)
        except InputError as e:
            return Baseline(entry, notes=[f"the same-weight uniform shell could not be checked ({e})"])
        # a ratio above 1: the engraved part is stiffer than thinning the whole wall to its weight
        return Baseline(entry, {"same_weight_uniform": baseline_entry(
            "uniform-shell", t_same * problem.length_to_si, same, check.part)})

    def facts(self, problem, res, check):
        from ..verdict import budget_check

        facts = super().facts(problem, res, check)
        me = res.method
        if me.get("final_volume_fraction") is not None and me.get("volume_fraction"):
            facts["checks"] = [budget_check(me["final_volume_fraction"], me["volume_fraction"], "the un-engraved shell")]
        return facts

    def write(self, out, problem, res, check, baseline, timings, error=None, report: bool = True, facts=None):
        """engraved.stl (and .3mf), engrave-grid.vtu, report.html and result.json (SI)."""
        t0 = time.perf_counter()
        part, printed = write_part(out, MESH_NAME, res.solid_vertices, res.solid_faces, problem)
        facts = {**(facts or {}), "printed": printed}
        write_grid_vtu(out / VTU_NAME, res, problem.units)
        outputs = {**part, "vtu": VTU_NAME, "result": RESULT_NAME}
        if report:
            outputs["report"] = REPORT_NAME
        g = res.grid
        me = dict(res.method)
        if baseline is not None:
            me.update(baseline.method_entries)
        verification = None
        if check is not None:
            verification = {"metrics": dict(check.part.metrics), "mesh": check.part.mesh, "order": 2, **check.entry}
        model = {"kind": "super-element grid", "vertices": int(g.n_nodes), "elements": int(g.n_elements),
                 "dofs": int(g.ndof), "order": 1, "background_elements": me["grid"]["background_elements"]}
        notes = list(res.notes) + (check.notes if check else []) + (baseline.notes if baseline else [])
        doc = run_result(problem, model=model, metrics={k: res.final.get(k) for k in METRIC_KEYS}, method=me,
                         outputs=outputs, timings={**res.timings, **timings},
                         initial={k: res.initial.get(k) for k in METRIC_KEYS},
                         final={k: res.final.get(k) for k in METRIC_KEYS}, history=res.history,
                         verification=verification, baseline=baseline.entry if baseline else None, notes=notes,
                         extra={"full_shell": {k: res.full_shell.get(k) for k in METRIC_KEYS},
                                "solver": me.get("solver", {})}, facts=facts)
        if report:
            table = {"un-engraved shell (e0)": doc["full_shell"], "uniform start": doc["initial"],
                     "optimized": doc["final"]}
            if verification is not None:
                table["verified"] = doc["verification"]["metrics"]
            hist = [{"iteration": h["iteration"], "e_over_e0": h["e_over_e0"], "volume_fraction": h["volume_fraction"]}
                    for h in doc["history"]]
            if len(hist) < 2:
                hist = None             # the start alone (a preview): no convergence to plot
            write_report(out / REPORT_NAME, title=f"stressform engrave: {problem.name}",
                         problem_summary=_summary(problem, res, doc["method"]), metrics_table=table,
                         pictures=_pictures(problem, res), history=hist, timings=doc["timings"],
                         notes=doc.get("notes"), units=problem.units, verdict=doc.get("verdict"),
                         scene=engrave_scene(problem, res, check, doc.get("verdict")))
        doc["timings"]["outputs"] = time.perf_counter() - t0
        write_result(out / RESULT_NAME, doc)
        return doc

    def summary(self, result, problem, out):
        me = result["method"]
        e = me.get("e_over_e0")
        lines = [f"  engrave    pattern {me.get('pattern')}, {me.get('cells')} cells, "
                 + (f"predicted e/e0 {e:.3f}" if e is not None else
                    f"preview: the start at {me.get('final_volume_fraction', float('nan')):.3f} of the shell volume")]
        if "verification" in result:
            lines.append(f"  verified   e/e0 = {result['verification']['e_over_e0']:.3f} (engraved / un-engraved "
                         "shell, P2 solids)")
            sw = me.get("same_weight_uniform")
            if sw:
                lines.append(f"  baseline   uniform wall of the same weight ({fmt_length(sw['thickness'], problem.units, 3)}): "
                             f"{sw['compliance_ratio']:.3f}x the engraved part's compliance")
        lines.append(f"  outputs    {out}/: engraved.stl (and .3mf), engrave-grid.vtu, report.html, result.json")
        return lines


WORKFLOW = EngraveWorkflow()


def write_engrave_outputs(out_dir, problem, result, report: bool = True) -> dict:
    """The files of an unchecked engrave design (``EngraveResult``) in ``out_dir``; result.json's dict."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return WORKFLOW.write(out, problem, result, None, None, {}, report=report)
