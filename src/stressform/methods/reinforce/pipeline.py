"""``reinforce`` end to end (paper 001): field and layout (step 1), triangular sub-cells, the
local-global block optimization with its post-processing (§7.1), and the inflation into one
printable solid. ``optimize(problem)`` returns the design; the CLI verifies it (verify sits
below methods in the layer list).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...analysis import Model, shell_model, supports_and_loads
from ...errors import InputError
from ...geometry.topology import connected_components_faces, face_areas, signed_volume
from .cell_mesh import CellMesh, triangulate_cells
from .field_layout import FieldLayout, field_and_layout
from .global_local import CellResult, optimize_cells
from .inflate import Inflation, block_continuations, inflate
from .. import checkpoint as ckpt
from ..options import PRINTER_RESOLUTION_M
from .options import resolved_lengths
from ...units import fmt_volume


#: Sub-cells with less area than this fraction of H² are degenerate (collinear corners).
DEGENERATE_AREA_RTOL = 1e-10

CHECKPOINT_NAME = "reinforce-checkpoint.npz"
#: What a checkpoint must hold (global_local.optimize_cells) to be resumed from.
RESUME_KEYS = ("iteration", "widths", "heights", "case", "previous", "local_step", "history")


@dataclass
class ReinforceResult:
    """The optimized part (positions in mesh units; ``cells`` in SI).

    layout : the FieldLayout of step 1 (field, cross field, polygonal cells)
    cell_mesh : the triangular sub-cells (``vertices`` = layout vertices, mesh units)
    active : (k,) bool — sub-cells in loaded pieces (the optimization's triangles)
    cells : CellResult of the optimized sub-cells (widths, heights in m)
    cells_model : the shell Model (SI) of the active sub-cells, the problem's selectors applied to it
    inflation : the printable solid (``vertices`` mesh units, ``faces``)
    base_thickness : base shell thickness (mesh units), 0 for ribs only
    method : the result.json "method" block
    """

    layout: FieldLayout
    cell_mesh: CellMesh
    active: np.ndarray
    cells: CellResult
    cells_model: Model
    inflation: Inflation
    base_thickness: float
    method: dict
    notes: list[str] = field(default_factory=list)
    timings: dict = field(default_factory=dict)


def _cell_loads(problem, model: Model, notes: list[str]):
    """Supports (n, 6) bool and loads (L, n, 6) N of the problem on the sub-cell mesh."""
    constrained, _, _, cases = supports_and_loads(problem, model, notes)
    f = np.stack([v.reshape(-1, 6) for v in cases.values()])
    return constrained.reshape(-1, 6), f


def optimize(problem, progress=None, checkpoint: Path | None = None, resume: bool = False,
             correction: ReinforceResult | None = None, stress_factor: np.ndarray | None = None,
             skin_factor: np.ndarray | None = None) -> ReinforceResult:
    """Field, layout, cell optimization and inflation of a reinforce problem (mesh units out).

    ``checkpoint``: file written after every local-global iteration; with ``resume`` the run
    continues from it when it belongs to the same problem and mesh (field, layout, post-processing,
    repair and inflation are recomputed: they are deterministic), else starts over with a note.

    ``correction`` (a previous result of this problem) and ``stress_factor`` ((k, 3), one per block
    of its active sub-cells): the correction loop's re-optimization (issue 22). The field and the
    layout are the previous result's (they depend on the stress limit only through ``sigma_0``,
    which does not change); the cell optimization starts from its widths and heights and every
    block meets ``stress_factor x block stress <= sigma_0`` and every sub-cell's base shell
    ``skin_factor x skin stress <= sigma_0`` ((m,) per active sub-cell; ``optimize_cells``); no checkpoint.
    """
    step = progress or (lambda msg: None)
    if problem.offset != "mid":
        raise InputError(f"{problem.path.name}: geometry.offset = \"{problem.offset}\": reinforce keeps the base "
                         "shell on its mid-surface; put the ribs on one side with optimize.rib_side = \"top\" or "
                         "\"bottom\" (the other face is then flat)")
    fl = correction.layout if correction is not None else field_and_layout(problem, progress=step)
    opts = fl.options
    notes = list(fl.notes)
    timings = dict(fl.timings)
    to_si = problem.length_to_si
    file = problem.path.name
    lay = fl.layout
    t0 = time.perf_counter()
    cm = triangulate_cells(lay.vertices, lay.cell_offsets, lay.cell_vertices, opts.diagonal)
    diag = float(np.linalg.norm(fl.mesh_vertices.max(axis=0) - fl.mesh_vertices.min(axis=0)))
    _, h_max, _ = resolved_lengths(opts, diag)
    h_min = opts.min_height or 0.0
    # ribs narrower than the printer draws cannot be printed (the paper's eq. 2 has no bound)
    w_min = PRINTER_RESOLUTION_M / to_si if opts.min_width is None else opts.min_width
    t_s = opts.shell_thickness or 0.0
    if t_s >= h_max:
        raise InputError(f"{file}: optimize.shell_thickness ({t_s:g}) must be below optimize.max_height "
                         f"({h_max:g}): ribs are as tall as max_height")
    # only loaded pieces carry blocks (the field has no beams elsewhere)
    model_all = shell_model(cm.vertices, cm.triangles, max(t_s, 1e-3 * h_max), to_si)
    _, f_all = _cell_loads(problem, model_all, notes)         # the loads decide which pieces carry blocks
    piece = connected_components_faces(cm.triangles)
    face_load = np.abs(f_all[..., :3]).sum(axis=(0, 2))[cm.triangles].max(axis=1) > 0
    loaded = np.zeros(piece.max() + 1, dtype=bool)
    loaded[piece[face_load]] = True
    # sub-cells cut from collinear corners of a polygonal cell (boundary hits on a straight edge)
    # have no area: no material, and the shell element cannot take them
    flat = face_areas(cm.vertices, cm.triangles) <= DEGENERATE_AREA_RTOL * fl.cell_size**2
    active = loaded[piece] & ~flat
    T = cm.triangles[active]
    cells_model = shell_model(cm.vertices, T, max(t_s, 1e-3 * h_max), to_si)
    fixed, f = _cell_loads(problem, cells_model, notes)
    timings["cells"] = time.perf_counter() - t0
    step(f"cell optimization: {int(active.sum())} triangular sub-cells of {len(np.diff(lay.cell_offsets))} cells, "
         f"max height {h_max:.4g} {problem.units}, base shell {t_s:.4g} {problem.units}")
    t0 = time.perf_counter()
    cont = block_continuations(cm.vertices, T, cm.diagonal[active])

    def report(rec):
        step(f"  {rec['phase']} {rec['iteration']}: volume {fmt_volume(rec['volume'], problem.units, 5)}, max stress ratio "
             f"{rec['max_stress_ratio']:.3f}")

    fingerprint = None if checkpoint is None else ckpt.fingerprint(problem)
    saver = None if checkpoint is None else (lambda state: ckpt.save(checkpoint, state, fingerprint))

    def fits(state):
        n = np.shape(state["widths"])
        return None if n == (len(T), 3) else f"its design has shape {n}, the layout {len(T)} sub-cells"

    resume_state = (ckpt.resume_state(checkpoint, fingerprint, notes, step, RESUME_KEYS, fits)
                    if resume and checkpoint is not None and correction is None else None)
    initial = None
    if correction is not None:
        if correction.cells.widths.shape != (len(T), 3):
            raise ValueError(f"reinforce correction: the previous design has {len(correction.cells.widths)} sub-cells, "
                             f"the layout {len(T)}")
        initial = (correction.cells.widths, correction.cells.heights)
    cells = optimize_cells(cm.vertices * to_si, T, fixed, f, youngs_modulus=problem.material.youngs_modulus,
                           stress_limit=fl.stress_limit, max_height=h_max * to_si, min_height=h_min * to_si,
                           min_width=w_min * to_si, shell_thickness=t_s * to_si,
                           poisson_ratio=problem.material.poisson_ratio, volume_model=opts.volume_model,
                           max_iterations=0 if correction is not None else opts.max_iterations,
                           tolerance=opts.tolerance, step_size=opts.step_size, iterations=opts.iterations,
                           progress=report,
                           cell_of=cm.cell[active], diagonal=cm.diagonal[active], continuation=cont,
                           checkpoint=saver if correction is None else None, resume=resume_state,
                           stress_factor=stress_factor, initial=initial, skin_factor=skin_factor,
                           block_stiffness="trapezoid")
    timings["optimization"] = time.perf_counter() - t0
    step(f"inflation: stream solids{' + base shell' if t_s > 0 else ''}, one manifold union")
    t0 = time.perf_counter()
    base = (fl.mesh_vertices, fl.mesh_faces, t_s) if t_s > 0 else None
    # K = K^B + K^S adds the blocks' stiffness to the base shell's (paper §4.2): the printed rib is the
    # block stacked on the shell, h + h_s thick where it has material, so the part is at least as
    # stiff and strong as the model (I of the sum exceeds the sum of the I's)
    heights = np.where(cells.heights > 0, cells.heights / to_si + t_s, 0.0)
    inf = inflate(cm.vertices, T, cm.diagonal[active], cells.widths / to_si, heights, base=base,
                  rib_side=opts.rib_side, units=problem.units)
    if inf.crossings:
        notes.append(f"the mid-surface intersects itself at {inf.crossings} face pairs: the base shell is the union "
                     "of one prism per triangle (it overlaps itself there)")
    timings["inflation"] = time.perf_counter() - t0
    unloaded = ~loaded[piece]
    if unloaded.any():
        notes.append(f"{int(unloaded.sum())} of {len(active)} sub-cells lie on pieces without load: they get no "
                     "ribs" + (" (only the base shell)" if t_s > 0 else " and are not in the printed part"))
    area_si = float(face_areas(fl.mesh_vertices * to_si, fl.mesh_faces).sum())
    printed = float(signed_volume(inf.vertices, inf.faces)) * to_si**3
    method = {
        "name": "reinforce", "field": opts.field, "volume_model": opts.volume_model, "diagonal": opts.diagonal,
        "stress_limit": fl.stress_limit, "cell_size": fl.cell_size * to_si, "max_height": h_max * to_si,
        "min_height": h_min * to_si, "min_width": w_min * to_si, "shell_thickness": t_s * to_si,
        "michell_volume": fl.michell.volume, "layout": fl.stats,
        "sub_cells": int(len(T)), "blocks": int(3 * len(T)),
        "blocks_with_material": int((cells.widths > 0).sum()),
        "volume_blocks": cells.volume, "volume_exact": cells.volume_exact, "volume_convex": cells.volume_convex,
        "volume_base_shell": area_si * t_s * to_si, "volume_printed": printed,
        "volume_before_repair": cells.volume_before_repair,
        "max_stress_ratio": float(np.nanmax(cells.stress_ratio, initial=0.0)),
        "iterations": cells.iterations, "repair_iterations": cells.repair_iterations,
        "status": cells.status, "converged": cells.converged,
        "filled_cells_fraction": float(np.mean(cells.fill > 1 - 1e-9)),
        "streams": inf.streams, "stream_edges": inf.edges, "diagonal_beams": inf.diagonals,
        "solid_triangles": int(len(inf.faces)),
    }
    if stress_factor is not None:
        c = np.asarray(stress_factor)
        method["stress_factor_max"] = float(c.max())
        method["stress_factor_blocks"] = int((c > 1.0).sum())
    if skin_factor is not None:
        c = np.asarray(skin_factor)
        method["skin_factor_max"] = float(c.max())
        method["skin_factor_sub_cells"] = int((c > 1.0).sum())
    U = cells.u if np.ndim(cells.u) == 3 else cells.u[None]
    d = U.shape[-1]
    method["beam_model"] = {
        "compliance": float(np.sum(f[..., :d] * U)), "max_displacement": float(np.linalg.norm(U[..., :3], axis=-1).max()),
        "max_von_mises": method["max_stress_ratio"] * fl.stress_limit, "volume": printed,
        "mass": printed * problem.material.density, "safety_factor": None}
    if cells.skin_ratio is not None:
        skin = cells.skin_ratio * cells.skin_factor
        method["base_shell"] = {"max_stress_ratio": float(skin.max(initial=0.0)),
                                "model_max_stress_ratio": float(cells.skin_ratio.max(initial=0.0)),
                                "overstressed_sub_cells": int((skin > 1.0 + 1e-9).sum()),
                                "skin_rounds": int(cells.skin_rounds)}
        bs = method["base_shell"]
        if bs["overstressed_sub_cells"]:
            notes.append(f"the base shell ({t_s:g} {problem.units}) exceeds the stress limit in "
                         f"{bs['overstressed_sub_cells']} of {len(T)} sub-cells (largest {bs['max_stress_ratio']:.3g} x, "
                         "beam model) where walls at optimize.max_height cannot relieve it: a thicker "
                         "optimize.shell_thickness, a larger max_height or smaller cells help")
    for rec in cells.history:
        if rec["phase"] == "postprocess":
            method["postprocess"] = {k: rec[k] for k in ("coherence_cells_changed", "diagonal_blocks_raised")
                                     if k in rec}
    return ReinforceResult(fl, cm, active, cells, cells_model, inf, t_s, method, notes, timings)
