"""Workflow of method ``reinforce`` (paper 001), and of ``stressform field`` (its step 1 alone).

``field``: field.vtu, layout.obj, layout.vtu, report.html, result.json. ``run``: the optimized
cells inflated into reinforced.stl, cells.vtu, the P2 check of the printed part sampled over its
mid-surface (``verify_height_field``) and the uniform shell of the same weight (c_eq / c)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import UnsolvableError
from ..analysis import analyze_model
from ..geometry.mesh_io import write_polygons_obj
from ..geometry.topology import face_areas, face_normals, face_to_vertex_average
from ..methods.reinforce.cell_mesh import triangulate_cells
from ..methods.reinforce.field_layout import FieldLayout, field_and_layout
from ..methods.reinforce.inflate import sampling_reach
from ..methods.reinforce.pipeline import CHECKPOINT_NAME, optimize
from ..report.html import (DEFAULT_VIEW, LEGEND_SIZE, PICTURE_SIZE, TOP_VIEW, _number, problem_markers,
                           setup_summary, write_report)
from ..report.render import colorbar, render_mesh
from ..report.result import METRIC_KEYS, json_safe, run_result, write_result
from ..report.vtu import write_polygon_vtu, write_vtu
from ..verification import baseline_entry, uniform_shell_thickness, verify_height_field, verify_uniform_shell_sampled
from ..options.reinforce import ReinforceOptions
from .base import Baseline, Check, Workflow, over_limit_nodes, round_history, write_part
from ..units import fmt_length, fmt_stress, fmt_volume
from .format import units_of, verified_lines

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
                           "cones": int(mf.n_cones), "solve_time_s": float(mf.solve_time_s),
                           "coarse": mf.coarse},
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
        "units": problem.units,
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
    write_vtu(out / "field.vtu", Vm * to_si, F, point, cell, problem.units,
              kinds={"rho_1": "length", "rho_2": "length", "density": "length"})   # m³ per m² of mid-surface
    offsets, corners = np.asarray(lay.cell_offsets), np.asarray(lay.cell_vertices)
    write_polygons_obj(out / "layout.obj", lay.vertices, offsets, corners,
                       comment=f"stressform {__version__} quad-dominant cell layout of {problem.path.name} "
                               f"(cell size {fl.cell_size:g} {problem.units}, mesh units)")
    write_polygon_vtu(out / "layout.vtu", np.asarray(lay.vertices) * to_si, offsets, corners, problem.units,
                      lines=lay.edges,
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
    # vertex average (field.vtu has the per-face values), in the problem's units (area per unit width)
    dens = face_to_vertex_average(F, np.asarray(mf.rho1) + np.asarray(mf.rho2), face_areas(Vm, F), len(Vm)) / to_si
    img, meta = render_mesh(Vm * to_si, F, dens, view=DEFAULT_VIEW, size=PICTURE_SIZE, cmap="magma_r",
                            markers=markers, per_face=False)
    pictures.append({"title": "Michell beam density ρ₁ + ρ₂", "image": img,
                     "caption": "Beam cross-section per unit width of the optimal continuum (paper 001 §6.1, "
                                "recovered from the cone program's duals), averaged to the vertices; dark = much "
                                "material.",
                     "legend": colorbar(meta["vmin"], meta["vmax"], "magma_r", f"ρ₁ + ρ₂ [{problem.units}]",
                                       LEGEND_SIZE)})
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
    summary = setup_summary(problem, f"{problem.mesh_path.name}: {len(Vm)} vertices, {len(F)} triangles, units "
                                     f"{problem.units}",
                            Field=f"{fl.options.field}; thickness {_number(fl.field_thickness)} {problem.units}, "
                                  f"stress limit {fmt_stress(fl.stress_limit)}")
    metrics = {"field and layout": {"michell_volume": result["method"]["michell_volume"],
                                    **{k: v for k, v in st.items()}}}
    from ..report.scene import problem_scene

    scene = problem_scene(problem, fl.model)
    scene.add_surface("shell: Michell field", Vm, F, [
        {"name": "Michell beam density \u03c1\u2081 + \u03c1\u2082", "unit": problem.units, "values": {"all": dens},
         "cmap": "magma_r"},
        {"name": "field zone (1-4, paper 001 Fig. 13)", "unit": "", "per": "face",
         "values": {"all": np.asarray(mf.zones, dtype=float)}, "cmap": "cividis"}])
    scene.add_surface("cell layout", np.asarray(lay.vertices), cm.triangles,
                      [{"name": "cell (hue)", "unit": "", "per": "face", "values": {"all": hue}, "cmap": "tab20"}],
                      visible=False)
    write_report(path, title=f"stressform field: {problem.name}", problem_summary=summary,
                 metrics_table=metrics, pictures=pictures, timings=result["timings"], notes=result.get("notes"),
                 units=problem.units, scene=scene)


def histogram_png(history: list[dict], size=(1080, 330)) -> bytes:
    """Stress-ratio histogram per iteration (paper 001 Fig. 20): block counts in 10 bins of
    sigma / sigma_0 on [0, 1] (plus the overstressed count) against the iteration."""
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    H = np.array([list(r["histogram"]) + [r["overstressed"]] for r in history], float)
    H = H / np.maximum(H.sum(axis=1, keepdims=True), 1)
    fig = Figure(figsize=(size[0] / 100, size[1] / 100), dpi=100, facecolor="white")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    im = ax.imshow(H.T, origin="lower", aspect="auto", cmap="viridis", extent=(-0.5, len(H) - 0.5, 0, 1.1))
    ax.set_xlabel("global solve (init, optimize, postprocess, repair)", fontsize=9)
    ax.set_ylabel("σ / σ₀ (top row: > 1)", fontsize=9)
    ax.set_title("share of blocks per stress-ratio bin (paper 001 Fig. 20)", fontsize=11)
    fig.colorbar(im, ax=ax, fraction=0.03)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    return buf.getvalue()


def reinforce_scene(problem, res, check=None, verdict: dict | None = None):
    """The report's 3D view of a reinforce run: the sub-cells coloured by their tallest block's
    height and stress ratio (beam model), deformed per load case; the printed part (coloured by the
    verified stress when checked); the shell as given (the initial design), hidden at first."""
    from ..report.scene import analysis_layer, problem_scene

    to_si = problem.length_to_si
    cm, c = res.cell_mesh, res.cells
    T = cm.triangles[res.active]
    scene = problem_scene(problem, res.layout.model, verdict)
    verified = check is not None and check.part is not None
    if verified:
        analysis_layer(scene, "reinforced part, verified (P2 solid)", check.part.analysis, problem, source="verified")
    else:
        scene.add_surface("reinforced part (reinforced.stl)", res.inflation.vertices, res.inflation.faces,
                          visible=False)           # the sub-cells show first
    hmax_block = np.where(c.widths > 0, c.heights, 0.0).max(axis=1) / to_si
    ratio = np.nan_to_num(np.nanmax(np.where(c.widths > 0, c.stress_ratio, np.nan), axis=1, initial=0.0))
    u = np.asarray(c.u, np.float64)
    cases = problem.load_cases
    u = u[:, :, :3] if u.ndim == 3 else np.broadcast_to(u[:, :3], (len(cases), len(u), 3))
    disp = {name: d / to_si for name, d in zip(cases, u)} if len(u) == len(cases) else {}
    fields = [{"name": "tallest block height", "unit": problem.units, "per": "face", "values": {"all": hmax_block}},
              {"name": "block stress ratio \u03c3/\u03c3\u2080 (model)", "unit": "", "per": "face",
               "values": {"all": ratio}, "cmap": "magma"}]
    if disp:
        fields.append({"name": "displacement (beam model)", "unit": problem.units, "cmap": "magma",
                       "values": {name: np.linalg.norm(d, axis=1) for name, d in disp.items()}})
    scene.add_surface("sub-cells (beam model)", cm.vertices, T, fields, displacement=disp or None,
                      visible=not verified)
    m = res.layout.model
    scene.add_surface("shell as given (initial design)", m.points / to_si, m.surface, visible=False)
    return scene


def write_run_report(path: Path, problem, res, result: dict, check=None) -> None:
    """report.html of a reinforce run: the 3D view, the part, block heights and stresses, the
    layout, history."""
    to_si = problem.length_to_si
    cm, c = res.cell_mesh, res.cells
    T = cm.triangles[res.active]
    markers = problem_markers(problem, res.layout.model)
    pictures = []
    Vs, Fs = res.inflation.vertices, res.inflation.faces
    img, _ = render_mesh(Vs * to_si, Fs, np.zeros(len(Fs)), view=DEFAULT_VIEW, size=PICTURE_SIZE, cmap="Greys",
                         vmin=0, vmax=4, markers=markers, per_face=True)
    me = result["method"]
    pictures.append({"title": "the printable part (reinforced.stl)", "image": img,
                     "caption": f"{me['streams']} rib tubes (one per side of a stream) + {me['diagonal_beams']} inner beams"
                                f"{' on a base shell of ' + fmt_length(me['shell_thickness'], problem.units) if me['shell_thickness'] > 0 else ''}; "
                                f"{me['solid_triangles']} triangles, watertight."})
    hmax_block = np.where(c.widths > 0, c.heights, 0.0).max(axis=1) / to_si
    img, meta = render_mesh(cm.vertices * to_si, T, hmax_block, view=TOP_VIEW, size=PICTURE_SIZE, cmap="viridis",
                            markers=markers, per_face=True)
    pictures.append({"title": "tallest block per sub-cell", "image": img,
                     "caption": "Height of the tallest block with material in each triangular sub-cell.",
                     "legend": colorbar(meta["vmin"], meta["vmax"], "viridis", f"height [{problem.units}]",
                                       LEGEND_SIZE)})
    ratio = np.nan_to_num(np.nanmax(np.where(c.widths > 0, c.stress_ratio, np.nan), axis=1, initial=0.0))
    img, meta = render_mesh(cm.vertices * to_si, T, ratio, view=TOP_VIEW, size=PICTURE_SIZE, cmap="magma",
                            vmin=0, vmax=1, markers=markers, per_face=True)
    pictures.append({"title": "block stress σ / σ₀ (beam model)", "image": img,
                     "caption": "Largest block stress ratio per sub-cell after post-processing (eq. 6).",
                     "legend": colorbar(0, 1, "magma", "σ / σ₀", LEGEND_SIZE)})
    pictures.append({"title": "stress histogram per iteration", "image": histogram_png(c.history),
                     "caption": "Share of blocks with material per bin of σ/σ₀; the optimization drives them "
                                "towards 1, the repair removes the overstressed ones."})
    summary = setup_summary(problem, f"{problem.mesh_path.name}, units {problem.units}",
                            Method=f"reinforce: field {me['field']}, volume model {me['volume_model']}, "
                                   f"diagonal {me['diagonal']}, stress limit {fmt_stress(me['stress_limit'])}")
    table = {"shell as given": result["initial"], "beam model": me["beam_model"]}
    if "verification" in result:
        table["verified part (P2 solid)"] = result["verification"]["metrics"]
    if "baseline" in result:
        table["uniform shell, same volume"] = result["baseline"]["metrics"]
    hist = [{"iteration": i, "volume": r["volume"], "max_stress_ratio": r["max_stress_ratio"]}
            for i, r in enumerate(c.history)]
    write_report(path, title=f"stressform reinforce: {problem.name}", problem_summary=summary,
                 metrics_table=table, pictures=pictures, history=hist, timings=result["timings"],
                 notes=result.get("notes"), units=problem.units, verdict=result.get("verdict"),
                 scene=reinforce_scene(problem, res, check, result.get("verdict")))


def shell_as_given(problem, model) -> tuple[dict, str | None]:
    """result.json ``initial`` of reinforce: the problem's shell at its own thickness, analysed, and
    None; a shell the analysis cannot hold (e.g. unloaded pieces without supports, which the method
    leaves without beams) gets its volume and mass only, the other figures None, and a note why."""
    try:
        return analyze_model(problem, model).metrics, None
    except UnsolvableError as e:
        volume = float(face_areas(model.points, model.elements).sum()) * problem.thickness * problem.length_to_si
        return ({"compliance": None, "max_displacement": None, "max_von_mises": None, "volume": volume,
                 "mass": volume * problem.material.density, "safety_factor": None},
                f"initial: the shell as given cannot be analysed ({e}); its volume and mass only")


class ReinforceWorkflow(Workflow):
    name = "reinforce"
    options = ReinforceOptions
    resumable = True
    checkpoint_name = CHECKPOINT_NAME
    mesh_name = "reinforced.stl"

    def optimize(self, problem, progress, checkpoint, resume):
        progress(f"problem {problem.path.name}: reinforce (paper 001) of {problem.mesh_path.name}")
        return optimize(problem, progress=progress, checkpoint=checkpoint, resume=resume)

    def verify(self, problem, res, progress):
        progress("verifying the printed part (P2 solid over the mid-surface)")
        h_max = (res.method["max_height"] + res.method["shell_thickness"]) / problem.length_to_si
        T = res.cell_mesh.triangles[res.active]
        widths = res.cells.widths[res.cells.widths > 0] / problem.length_to_si
        feature = float(np.percentile(widths, 10)) if widths.size else h_max
        surface = (res.layout.mesh_vertices, res.layout.mesh_faces)
        # 0.6 h alone missed the inner faces of ribs on chords of a 25 mm elbow with 10 mm cells:
        # 6.7% of the sampled part read as holes, its compliance 1.9x too high
        reach = sampling_reach(res.cell_mesh.vertices, T, *surface, h_max)
        ver = verify_height_field(problem, res.inflation.vertices, res.inflation.faces, res.cell_mesh.vertices,
                                  T, reach, feature, shell_model=res.layout.model, progress=progress,
                                  surface=surface, ribbed=True)
        return Check(ver)

    def baseline(self, problem, res, check, progress):
        if check is None:
            return None
        t_b = uniform_shell_thickness(check.part.metrics["volume"], res.layout.model)
        progress(f"baseline: uniform shell of the same volume, t = {fmt_length(t_b, problem.units)}")
        # on the part's own sampling mesh: the same vertices are held and loaded (box selectors pick
        # more vertices on finer meshes)
        base = verify_uniform_shell_sampled(problem, t_b / problem.length_to_si, res.layout.model, check.part,
                                            progress=progress)
        return Baseline(baseline_entry("uniform-shell", t_b, base, check.part))

    def correction_rounds(self, problem) -> int:
        return problem.options.correction_rounds

    def correct(self, problem, res, check, round_, progress):
        """Where the solid's regular nodal stress exceeds sigma_0, make the model predict what the
        solid measured there and re-optimize the cells from the current design
        (``pipeline.optimize(correction=...)``; the field and the layout stay):

        - an over-limit node inside a rib (:func:`_rib_nodes`: within half the block's width of its
          centre line and clear of the base shell's face by ``RIB_CLEARANCE`` of the block height)
          gives its block the stress factor (largest such solid stress) / (its own beam-model
          stress, eq. 6);
        - every other over-limit node (the skin: the base shell and the walls on it, the rib feet)
          gives the sub-cell nearest to it the skin factor (largest such solid stress) / (the
          model's base-shell stress there), which the skin bound (``global_local._skin_repair``)
          meets by thickening that sub-cell's wall.

        Factors never decrease from round to round. Returns (design, entry), or None when no node
        is over the limit.
        """
        from scipy.spatial import cKDTree

        limit = res.method["stress_limit"]
        hot, vm_hot = over_limit_nodes(check, limit)
        if not len(hot):
            return None
        c = res.cells
        factor_old = c.stress_factor if c.stress_factor is not None else np.ones_like(c.widths)
        mat = (c.widths > 0) & (c.heights > 0)
        block, node = _rib_nodes(problem, res, hot, mat)
        skin = np.ones(len(hot), bool)
        skin[node] = False
        entry = {"hot_nodes": int(len(hot)), "rib_nodes": int((~skin).sum()), "skin_nodes": int(skin.sum()),
                 "skin_stress_ratio": float(vm_hot[skin].max(initial=0.0) / limit),
                 "rib_stress_ratio": float(vm_hot[~skin].max(initial=0.0) / limit)}
        factor = factor_old.copy()
        ratio = np.zeros(0)
        if len(block):
            solid = np.zeros(mat.size)
            np.maximum.at(solid, block, vm_hot[node])
            hit = np.unique(block)
            model_vm = (c.stress_ratio / factor_old).ravel() * limit                # the beam model's own
            ratio = solid[hit] / np.maximum(model_vm[hit], 1e-12 * limit)
            factor.ravel()[hit] = np.maximum(factor.ravel()[hit], ratio)
        skin_old = c.skin_factor if c.skin_factor is not None else np.ones(len(c.widths))
        skin_factor = skin_old.copy()
        skin_ratio = np.zeros(0)
        if skin.any() and c.skin_ratio is not None:
            T = res.cell_mesh.triangles[res.active]
            centres = res.cell_mesh.vertices[T].mean(axis=1) * problem.length_to_si
            # every sub-cell within one cell size of the node: a single thickened sub-cell is a new step
            pairs = cKDTree(hot[skin]).sparse_distance_matrix(cKDTree(centres), res.method["cell_size"],
                                                              output_type="ndarray")
            _, near = cKDTree(centres).query(hot[skin])
            node_i = np.concatenate([pairs["i"].astype(np.int64), np.arange(len(near))])
            sub = np.concatenate([pairs["j"].astype(np.int64), near])
            solid = np.zeros(len(T))
            np.maximum.at(solid, sub, vm_hot[skin][node_i])
            hit_s = np.unique(sub)
            skin_ratio = solid[hit_s] / np.maximum(c.skin_ratio[hit_s] * limit, 1e-12 * limit)
            skin_factor[hit_s] = np.maximum(skin_factor[hit_s], skin_ratio)
        progress(f"correction round {round_}: {len(ratio)} blocks (solid / beam-model stress up to "
                 f"{ratio.max(initial=0.0):.3f}) and {len(skin_ratio)} sub-cells' skin (solid / model up to "
                 f"{skin_ratio.max(initial=0.0):.3f}) of {len(hot)} over-limit nodes")
        new = optimize(problem, progress=progress, correction=res, stress_factor=factor, skin_factor=skin_factor)
        new.cells.history = round_history(c.history, new.cells.history, round_)
        entry.update(corrected_blocks=int(len(ratio)), stress_factor_max=float(ratio.max(initial=1.0)),
                     corrected_sub_cells=int(len(skin_ratio)), skin_factor_max=float(skin_ratio.max(initial=1.0)),
                     volume_blocks=new.cells.volume)
        return new, entry

    def write(self, out, problem, res, check, baseline, timings, error=None, facts=None):
        """reinforced.stl and .3mf (the printable solid), cells.vtu (sub-cells with w, h and stress ratio
        per block, in the problem's units), report.html and result.json. ``metrics`` are the verified solid's when checked,
        else the beam model's (compliance f.u, largest block stress); ``initial`` is the problem's
        shell at its own thickness, ``final`` the beam model of the optimized cells."""
        to_si = problem.length_to_si
        part, printed = write_part(out, self.mesh_name, res.inflation.vertices, res.inflation.faces, problem)
        facts = {**(facts or {}), "printed": printed}
        cm, c = res.cell_mesh, res.cells
        T = cm.triangles[res.active]
        u = np.asarray(c.u)
        u = u[0] if u.ndim == 3 else u
        cell = {"width": c.widths, "height": c.heights, "stress_ratio": np.nan_to_num(c.stress_ratio, nan=0.0),
                "fill": c.fill, "case": c.case.astype(float), "cell": cm.cell[res.active].astype(float),
                "diagonal": cm.diagonal[res.active].astype(float), "volume": c.cell_volume}
        write_vtu(out / "cells.vtu", cm.vertices * to_si, T, {"displacement": u[:, :3]}, cell, problem.units)
        outputs = {**part, "cells_vtu": "cells.vtu", "report": "report.html"}
        method = dict(res.method)
        method["singularities"] = len(np.flatnonzero(res.layout.singularities))
        beam = method["beam_model"]
        initial, why = shell_as_given(problem, res.layout.model)
        notes = list(res.notes) + ([why] if why else [])
        verification = None
        if check is not None:
            verification = {"metrics": dict(check.part.metrics), "mesh": check.part.mesh, "order": 2}
        timings = {**{f"method_{k}": v for k, v in res.timings.items()}, **timings}
        model = {"kind": "shell", "vertices": int(len(cm.vertices)), "elements": int(res.active.sum()),
                 "dofs": int(np.asarray(c.u).size), "order": 1}
        result = run_result(problem, model=model,
                            metrics=dict(check.part.metrics) if check is not None else beam, method=method,
                            outputs=outputs, timings=timings, initial={k: initial[k] for k in METRIC_KEYS},
                            final=beam, history=c.history, verification=verification,
                            baseline=baseline.entry if baseline else None, notes=notes, facts=facts)
        write_run_report(out / "report.html", problem, res, result, check)
        write_result(out / "result.json", result)
        return result

    def summary(self, result, problem, out):
        me, u = result["method"], problem.units
        status = me["status"]
        if status.startswith("corrected"):         # a correction round: the given design, repaired
            steps = (f"corrected design, {me['repair_iterations']} repair rounds"
                     + (f" (beam model with the solid's stress factors: {status.split(', ', 1)[1]})"
                        if ", " in status else ""))
        else:
            steps = f"{me['iterations']} iterations + {me['repair_iterations']} repair ({status})"
        lines = [f"  cells      {me['layout']['cells']} cells, {me['sub_cells']} sub-cells, {steps}",
                 f"  volume     blocks {fmt_volume(me['volume_blocks'], u)} (convex model "
                 f"{fmt_volume(me['volume_convex'], u)}), printed part {fmt_volume(me['volume_printed'], u)}; "
                 f"Michell bound {fmt_volume(me['michell_volume'], u)}",
                 f"  stress     largest block {me['max_stress_ratio']:.3f} x the limit {fmt_stress(me['stress_limit'])} "
                 "(beam model)"]
        lines += verified_lines(result)
        lines.append(f"  outputs    {out}/: reinforced.stl (and .3mf), cells.vtu, report.html, result.json")
        return lines


WORKFLOW = ReinforceWorkflow()


#: A solid node is in a block's rib above the base shell's face plus this fraction of the block
#: height: clear of the rib's foot, where the rib-skin junction's stress belongs to the skin.
RIB_CLEARANCE = 0.25


def _rib_nodes(problem, res, points, mat):
    """Which over-limit solid nodes lie inside which block's rib.

    points (p, 3) m; mat (k, 3) bool, the blocks with material (block ``3 f + j``: side
    ``F[f, j] -> F[f, j + 1]`` of active sub-cell f, its rib centred on that side, ``w`` wide and
    ``h + h_s`` tall about the mid-surface). A node is in the rib when its distance to the side,
    in the sub-cell's plane, is at most ``w / 2`` and its distance from that plane exceeds
    ``h_s / 2 + RIB_CLEARANCE h`` (and is at most ``(h + h_s) / 2`` plus the same margin).
    Candidate pairs from k-d trees of the nodes and of the sides' midpoints, then the exact test:
    no loop over nodes or blocks. Returns (flat block indices, node indices) of the pairs.
    """
    from scipy.spatial import cKDTree

    to_si = problem.length_to_si
    V = res.cell_mesh.vertices[res.cell_mesh.triangles[res.active]] * to_si      # (k, 3, 3) m
    n = np.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    flat = np.flatnonzero(mat.ravel())
    if not len(flat) or not len(points):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    A, B = V.reshape(-1, 3)[flat], np.roll(V, -1, axis=1).reshape(-1, 3)[flat]
    N = n[flat // 3]
    w, h = res.cells.widths.ravel()[flat], res.cells.heights.ravel()[flat]
    t_s = res.method["shell_thickness"]
    mid, half = 0.5 * (A + B), 0.5 * np.linalg.norm(B - A, axis=1)
    reach = float(np.max(np.hypot(half + 0.5 * w, 0.5 * (h + t_s)))) * (1 + 1e-9)
    pairs = cKDTree(points).sparse_distance_matrix(cKDTree(mid), reach, output_type="ndarray")
    node, j = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
    X = points[node] - A[j]
    off = np.einsum("ij,ij->i", X, N[j])
    X = X - off[:, None] * N[j]                                          # in the sub-cell's plane
    d = B[j] - A[j]
    s = np.clip(np.einsum("ij,ij->i", X, d) / np.einsum("ij,ij->i", d, d), 0.0, 1.0)
    lateral = np.linalg.norm(X - s[:, None] * d, axis=1)
    margin = RIB_CLEARANCE * h[j]
    inside = ((lateral <= 0.5 * w[j] * (1 + 1e-6)) & (np.abs(off) > 0.5 * t_s + margin)
              & (np.abs(off) <= 0.5 * (h[j] + t_s) + margin))
    return flat[j[inside]], node[inside]


def field(problem, out: Path, progress=None) -> dict:
    """``stressform field``: the weight-optimal strain field, its cross field and the quad-dominant
    cell layout (reinforce step 1) written into ``out``; returns result.json's dict."""
    step = progress or (lambda msg: None)
    t_start = time.perf_counter()
    step(f"problem {problem.path.name}: field and cell layout of {problem.mesh_path.name}")
    fl = field_and_layout(problem, progress=step)
    return write_field_outputs(out, problem, fl, t_start, progress=step)


def field_summary(result: dict, out: Path) -> list[str]:
    me, st = result["method"], result["method"]["layout"]
    z = me["zones"]
    return [f"  field      {me['field']}: Michell volume {fmt_volume(me['michell_volume'], units_of(result))} at "
            f"{fmt_stress(me['stress_limit'])} (Clarabel {me['michell_solver']['iterations']} iterations, "
            f"{me['michell_solver']['solve_time_s']:.1f} s"
            + (f" on a coarsened mesh of {me['michell_solver']['coarse']['triangles']:,} triangles)"
               if me["michell_solver"].get("coarse") else ")"),
            f"  zones      two families {z['1']}, undefined {z['2']}, one family {z['3']}, no beams {z['4']} "
            f"triangles; {len(me['singularities'])} singular vertices",
            f"  layout     {st['cells']} cells, {100 * st['quad_fraction']:.1f}% quads, mean deviation "
            f"{st['mean_alignment_deg']:.2f} deg, median edge {st['median_edge_over_H']:.3f} H, "
            f"{st['t_junctions']} T-junctions, area error {st['area_error']:.1e}",
            f"  outputs    {out}/: field.vtu, layout.obj, layout.vtu, report.html, result.json"]
