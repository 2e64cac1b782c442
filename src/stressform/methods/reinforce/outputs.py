"""Files of ``stressform field``: field.vtu, layout.obj, layout.vtu, report.html, result.json."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ... import __version__
from ...geometry.mesh_io import write_polygons_obj
from ...geometry.topology import face_areas, face_normals, face_to_vertex_average
from ...report.html import (DEFAULT_VIEW, LEGEND_SIZE, PICTURE_SIZE, TOP_VIEW, _number, problem_markers,
                            write_report)
from ...report.render import colorbar, render_mesh
from ...report.result import json_safe, write_result
from ...report.vtu import write_polygon_vtu, write_vtu
from .cell_mesh import triangulate_cells
from .field_layout import FieldLayout

ZONE_NAMES = {1: "two beam families", 2: "no preferred direction", 3: "one beam family", 4: "no beams"}

def singularity_list(V: np.ndarray, index: np.ndarray) -> list[dict]:
    """Singular vertices as result.json entries: vertex id, index (fraction of a turn), position."""
    ids = np.flatnonzero(index)
    return [{"vertex": int(i), "index": float(index[i]) / 4.0, "point": V[i].tolist()} for i in ids]


def field_result(problem, fl: FieldLayout, outputs: dict, timings: dict) -> dict:
    """The result.json dictionary of ``stressform field`` (SI units; lengths of the layout
    statistics are ratios, angles in degrees)."""
    mf = fl.michell
    zones = np.asarray(mf.zones)
    to_si = problem.length_to_si
    Vmid = np.asarray(fl.mesh_vertices)
    method = {
        "name": "reinforce",
        "step": "field and layout (paper 001 §6)",
        "field": fl.options.field,
        "stress_limit": fl.stress_limit,
        "cell_size": fl.cell_size * to_si,
        "field_thickness": fl.field_thickness * to_si,
        "michell_volume": mf.volume,
        "michell_value": mf.value,
        "michell_solver": {"name": "clarabel", "status": str(mf.status), "iterations": int(mf.iterations),
                           "cones": int(mf.n_cones), "solve_time_s": float(mf.solve_time_s)},
        "zones": {str(k): int(np.sum(zones == k)) for k in (1, 2, 3, 4)},
        "salient_fraction": float(np.mean(mf.salient)) if len(mf.salient) else 0.0,
        "field_deviation_from_guide_deg": fl.guide_deviation_deg,
        "singularities": singularity_list(Vmid * to_si, fl.singularities),
        "layout": dict(fl.stats),
    }
    result = {
        "stressform_version": __version__,
        "command": "field",
        "problem": problem.path.name,
        "model": {"kind": "shell", "vertices": int(len(Vmid)), "elements": int(len(fl.direction)), "order": 1},
        "method": method,
        "timings": timings,
        "outputs": outputs,
    }
    if fl.notes:
        result["notes"] = list(fl.notes)
    return json_safe(result)


def write_field_outputs(out: Path, problem, fl: FieldLayout, t_start: float, progress=None) -> dict:
    """Write every output of ``stressform field`` into ``out``; returns result.json's dict."""
    step = progress or (lambda msg: None)
    out.mkdir(parents=True, exist_ok=True)
    mf, lay = fl.michell, fl.layout
    Vm, F = fl.mesh_vertices, fl.mesh_faces
    to_si = problem.length_to_si
    t0 = time.perf_counter()
    d1 = np.asarray(fl.direction)
    d2 = np.cross(face_normals(Vm, F), d1)      # the cross's second arm
    ev = np.asarray(mf.eigenvalues)           # (m, 2 sides, 2)
    cell = {"direction_1": d1, "direction_2": d2, "guide_direction": fl.guide,
            "michell_direction": mf.direction, "rho_1": mf.rho1, "rho_2": mf.rho2,
            "density": np.asarray(mf.rho1) + np.asarray(mf.rho2), "zone": mf.zones,
            "salient": np.asarray(mf.salient, dtype=float), "kept": fl.fixed.astype(float),
            "strain_eigenvalues_bottom": ev[:, 0], "strain_eigenvalues_top": ev[:, 1],
            "strain_direction_bottom": np.asarray(mf.directions)[:, 0],
            "strain_direction_top": np.asarray(mf.directions)[:, 1],
            # Voigt [e11, e22, e12] in the face frame (e1 along the first edge), per unit ε0
            "strain_membrane": mf.strain_membrane, "strain_bending": mf.strain_bending}
    point = {"michell_displacement": mf.u, "singularity_index": np.asarray(fl.singularities) / 4.0}
    write_vtu(out / "field.vtu", Vm * to_si, F, point, cell)
    offsets, corners = np.asarray(lay.cell_offsets), np.asarray(lay.cell_vertices)
    write_polygons_obj(out / "layout.obj", lay.vertices, offsets, corners,
                       comment=f"stressform {__version__} quad-dominant cell layout of {problem.path.name} "
                               f"(cell size {fl.cell_size:g} {problem.units}, mesh units)")
    write_polygon_vtu(out / "layout.vtu", np.asarray(lay.vertices) * to_si, offsets, corners, lines=lay.edges,
                      polygon_data={"corners": np.diff(offsets), "area": np.asarray(lay.cell_area) * to_si**2},
                      line_data={"field_deviation_deg": fl.edge_deviation_deg})
    timings = dict(fl.timings)
    timings["write"] = time.perf_counter() - t0
    outputs = {"field_vtu": "field.vtu", "layout_obj": "layout.obj", "layout_vtu": "layout.vtu",
               "report": "report.html"}
    timings["total"] = time.perf_counter() - t_start
    result = field_result(problem, fl, outputs, timings)
    step("rendering the report")
    _field_report(out / "report.html", problem, fl, result)
    write_result(out / "result.json", result)
    return result


def _field_report(path: Path, problem, fl: FieldLayout, result: dict) -> None:
    mf, lay = fl.michell, fl.layout
    Vm, F = fl.mesh_vertices, fl.mesh_faces
    to_si = problem.length_to_si
    markers = problem_markers(problem, fl.model)
    pictures = []
    # per-face duals of P1 strains alternate from triangle to triangle: show the area-weighted
    # vertex average (field.vtu has the per-face values), in mm (area per unit width)
    dens = face_to_vertex_average(F, np.asarray(mf.rho1) + np.asarray(mf.rho2), face_areas(Vm, F), len(Vm)) * 1e3
    img, meta = render_mesh(Vm * to_si, F, dens, view=DEFAULT_VIEW, size=PICTURE_SIZE, cmap="magma_r",
                            markers=markers, per_face=False)
    pictures.append({"title": "Michell beam density ρ₁ + ρ₂", "image": img,
                     "caption": "Beam cross-section per unit width of the optimal continuum (paper 001 §6.1, "
                                "recovered from the cone program's duals), averaged to the vertices; dark = much "
                                "material.",
                     "legend": colorbar(meta["vmin"], meta["vmax"], "magma_r", "ρ₁ + ρ₂ [mm]", LEGEND_SIZE)})
    img, meta = render_mesh(Vm * to_si, F, np.asarray(mf.zones, dtype=float), view=DEFAULT_VIEW, size=PICTURE_SIZE,
                            cmap="Set2", vmin=1, vmax=4, markers=markers, per_face=True)
    counts = result["method"]["zones"]
    pictures.append({"title": "field zones (paper 001 Fig. 13)", "image": img,
                     "caption": "; ".join(f"{k}: {ZONE_NAMES[int(k)]} ({v} triangles)" for k, v in counts.items())
                                + f". Salient (kept) triangles: {100 * result['method']['salient_fraction']:.0f}%.",
                     "legend": colorbar(1, 4, "Set2", "zone", LEGEND_SIZE)})
    offsets, corners = np.asarray(lay.cell_offsets), np.asarray(lay.cell_vertices)
    cm = triangulate_cells(lay.vertices, offsets, corners)
    hue = np.mod(cm.cell * 0.6180339887, 1.0)      # golden-ratio hues: neighbours rarely match
    st = result["method"]["layout"]
    for view_name, view in (("three-quarter view", DEFAULT_VIEW), ("from above", TOP_VIEW)):
        img, _ = render_mesh(np.asarray(lay.vertices) * to_si, cm.triangles, hue, view=view, size=PICTURE_SIZE,
                             cmap="tab20", vmin=0, vmax=1, markers=markers, per_face=True)
        pictures.append({"title": f"cell layout, {view_name}", "image": img,
                         "caption": f"{st['cells']} cells, {100 * st['quad_fraction']:.0f}% quads, mean field "
                                    f"deviation {st['mean_alignment_deg']:.1f}°, median edge "
                                    f"{st['median_edge_over_H']:.2f} H (H = {_number(fl.cell_size)} {problem.units}), "
                                    f"{st['t_junctions']} T-junctions; {len(result['method']['singularities'])} "
                                    "singular vertices."})
    summary = {"Problem": f"{problem.name} ({problem.path.name})",
               "Mesh": f"{problem.mesh_path.name}: {len(Vm)} vertices, {len(F)} triangles, units {problem.units}",
               "Material": problem.material.name,
               "Field": f"{fl.options.field}; thickness {_number(fl.field_thickness)} {problem.units}, "
                        f"stress limit {_number(fl.stress_limit)} Pa",
               "Supports": [s.name for s in problem.supports], "Loads": [ld.name for ld in problem.loads]}
    metrics = {"field and layout": {"michell_volume": result["method"]["michell_volume"],
                                    **{k: v for k, v in st.items()}}}
    write_report(path, title=f"stressform field: {problem.name}", problem_summary=summary,
                 metrics_table=metrics, pictures=pictures, timings=result["timings"], notes=result.get("notes"))
