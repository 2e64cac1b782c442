"""The ``thickness`` method end to end: bounds, regions, SLP, the thickened solid (paper 003).

``optimize(problem)`` returns a :class:`ThicknessResult` (the design, the shell analyses before and
after, the history and the extruded solid). The command line verifies the solid, builds the
same-volume baseline and writes the outputs (methods sit above ``verify`` and ``report``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...analysis import Analysis, analyze_model, build_model, shell_model, supports_and_loads
from ...errors import InputError, UnsolvableError
from ...geometry.extrude import ExtrusionError, extrude_shell
from ...geometry.fairing import fair_thin_spots, wall_allowance
from ...geometry.topology import cotangent_weights
from ...linalg import check_supported
from .. import checkpoint as ckpt
from ..options import method_options, stress_limit
from .optimizer import SLPOptimizer, design_space, smoothness_ratio
from .options import (DEFAULT_MIN_THICKNESS_M, MAX_THICKNESS_DIAGONAL_FRACTION, START_FRACTION,
                      ThicknessOptions)
from .segmentation import thickness_regions
from .sensitivity import ShellThicknessModel
from ...units import fmt_length, fmt_stress

CHECKPOINT_NAME = "thickness-checkpoint.npz"
#: What a checkpoint must hold (SLPOptimizer._checkpoint_state) to be resumed from.
RESUME_KEYS = ("iteration", "cycle", "phase_index", "cur", "best", "least_violating", "margin", "phase_memory",
               "local", "cycle_start_volume", "phase_end_volume", "history", "factorizations", "solves")
#: Patch vertices whose t_max is below this fraction of their patch's median become transitional.
THIN_SPOT_FRACTION = 0.5


class InfeasibleDesign(UnsolvableError):
    """The stress limit cannot be met even at the largest thickness (exit 3); ``result`` holds the
    best design found so that it can still be written."""

    def __init__(self, message: str, result: "ThicknessResult"):
        super().__init__(message)
        self.result = result


@dataclass
class ThicknessResult:
    """Outcome of the thickness optimization (SI units unless said).

    t_vertex : (n,) optimized wall thickness per mid-surface vertex (m).
    initial, final : shell analyses of the problem's own thickness and of the optimized design.
    solid_vertices, solid_faces : the thickened part in mesh units (top sheet, bottom sheet, walls).
    method : the result.json "method" entry; history : one dict per SLP iteration.
    """

    t_vertex: np.ndarray
    initial: Analysis
    final: Analysis
    start: dict
    history: list
    method: dict
    solid_vertices: np.ndarray
    solid_faces: np.ndarray
    extrusion: object
    model: object
    labels: np.ndarray
    vertex_patch: np.ndarray
    timings: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    #: The design variables (patch thicknesses, own-thickness vertices; m) the run ended with, and
    #: the per-element stress factor it was optimized under (the correction loop's; ones at first).
    alpha: np.ndarray | None = None
    beta: np.ndarray | None = None
    stress_factor: np.ndarray | None = None
    #: The mid-surface (mesh units) when the run smoothed it to relieve a collapsed t_max
    #: (``method.thickness_bound.relieved``); a correction round starts from it. None: as given.
    surface: np.ndarray | None = None


def _load_matrix(problem, model, notes) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The constrained-DOF mask (ndof,), the (ndof, n_cases) load vectors, and the case names (one
    "default" case without cases), checked by ``analysis.supports_and_loads``."""
    if any(ld.kind == "gravity" for ld in problem.loads):
        raise InputError(f"{problem.path.name}: loads: gravity depends on the wall thickness, which the "
                         "thickness method does not differentiate yet; use a force or traction instead")
    constrained, _, _, cases = supports_and_loads(problem, model, notes)
    return constrained, np.column_stack(list(cases.values())), list(cases)


def _region_text(points_mesh: np.ndarray, F: np.ndarray, mask: np.ndarray, units: str) -> str:
    P = points_mesh[F[mask]].reshape(-1, 3)
    lo, hi = P.min(axis=0), P.max(axis=0)
    fmt = lambda v: "(" + ", ".join(f"{x:.4g}" for x in v) + ")"  # noqa: E731
    return f"{int(mask.sum())} triangles within {fmt(lo)}-{fmt(hi)} {units}"


def min_thickness_si(problem, opts: ThicknessOptions) -> float:
    """``optimize.min_thickness`` in metres (default: a printer's resolution, §4.2)."""
    return opts.min_thickness * problem.length_to_si if opts.min_thickness is not None else DEFAULT_MIN_THICKNESS_M


def thickness_bounds(problem, model, opts: ThicknessOptions, notes: list[str]) -> tuple[float, np.ndarray]:
    """t_min (m) and t_max (n,) (m) per vertex (paper 003 §4.2): min(0.05 diagonal, the
    self-intersection-free thickness), the latter from the ray-cast bound and an extrusion check
    that thins where the solid would still intersect itself."""
    V, F = model.domain.V, model.elements
    to_si = problem.length_to_si
    cap = _cap_si(problem, opts, model.domain.diagonal) / to_si
    try:   # relax_folds: a scan that folds back on itself (flipped slivers) gets relaxed walls there
        t_max, info = wall_allowance(V, F, cap, side=problem.offset, units=problem.units)
    except ExtrusionError as e:
        raise InputError(f"{problem.path.name}: geometry.mesh: the mid-surface cannot be thickened without "
                         f"self-intersection even at its smallest allowed thickness ({e})") from None
    if info.n_relaxed:
        notes.append(f"the mid-surface folds back on itself at {info.n_relaxed} vertices; the walls there "
                     "are placed by harmonic interpolation (extrude_shell relax_folds)")
    t_min = min_thickness_si(problem, opts)
    t_max = t_max * to_si
    thin = t_max < t_min
    if np.any(thin):
        notes.append(f"{int(thin.sum())} vertices allow less than min_thickness before the walls would "
                     f"meet; they get min_thickness ({fmt_length(t_min, problem.units)}) and the printed wall is "
                     "thinned there" + ("" if opts.fair_creases else " (optimize.fair_creases = true smooths sharp creases)"))
        t_max = np.maximum(t_max, t_min)
    return t_min, t_max


def _classify(regions, model, t_max: np.ndarray, notes: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Triangle patch labels (m,) and vertex classes (n,) (see DesignSpace) of the segmentation
    ``regions`` (None: vertex mode, every vertex its own thickness) under the bound ``t_max``."""
    F = model.elements
    if regions is None:
        vertex_patch = np.full(len(model.domain.V), -2, dtype=np.int64)
        vertex_patch[np.unique(F)] = -1
        return np.zeros(len(F), dtype=np.int64), vertex_patch
    labels, vertex_patch = regions.labels, regions.vertex_patch.copy()
    # a patch's thickness is capped by its thinnest vertex (§4.2): a few vertices that allow
    # much less than the rest of their patch (a sharp or noisy spot) get their own thickness
    # instead of capping the whole patch
    inpatch = np.flatnonzero(vertex_patch >= 0)
    if len(inpatch):
        med = np.zeros(int(vertex_patch.max()) + 1)
        for p in range(len(med)):                      # a loop over patches (<= a few tens)
            med[p] = np.median(t_max[inpatch[vertex_patch[inpatch] == p]])
        spot = inpatch[t_max[inpatch] < THIN_SPOT_FRACTION * med[vertex_patch[inpatch]]]
        if len(spot):
            vertex_patch[spot] = -1
            notes.append(f"{len(spot)} vertices allowing less than {THIN_SPOT_FRACTION:g} x their patch's "
                         "median maximum thickness got their own thickness")
    return labels, vertex_patch


def _cap_si(problem, opts: ThicknessOptions, diagonal: float) -> float:
    """t^d of §4.2 in metres: ``max_thickness``, else 0.05 x the bounding-box diagonal."""
    cap = opts.max_thickness if opts.max_thickness is not None else MAX_THICKNESS_DIAGONAL_FRACTION * diagonal
    return cap * problem.length_to_si


def relieve_bounds(problem, model, opts: ThicknessOptions, space, vm_at_max: np.ndarray, limit: float, step):
    """The model on a mid-surface smoothed where the design at t_max is over the limit and its
    thickness there is capped by the geometry (a sharp concavity: the offset sheets would meet),
    paper 003 §6 (its authors pre-smooth such regions with [DMSB99]); and what was done, a dict.

    The wall each such vertex needs is the bending estimate t sqrt(ratio) (stress ~ 1/t^2, as
    :func:`fully_stressed_start`), 10% more, at most t^d; for a patch vertex the largest need of its
    patch (a patch's bound is its thinnest vertex's). ``fair_thin_spots`` then smooths those vertices
    that allow less, and three rings around them, until they allow it or the rounds run out.
    Returns (None, report) when no over-stressed vertex is capped by the geometry."""
    to_si = problem.length_to_si
    F = model.elements
    n = len(space.t_max)
    cap = _cap_si(problem, opts, model.domain.diagonal)
    ratio_f = np.asarray(vm_at_max).max(axis=(0, 2)) / limit
    ratio_v = np.zeros(n)
    np.maximum.at(ratio_v, F.ravel(), np.repeat(ratio_f, 3))
    t_top = space.vertex_thickness(space.alpha_max(), space.beta_max())
    need = np.where(ratio_v > 1.0, np.minimum(1.1 * t_top * np.sqrt(ratio_v), cap), 0.0)
    vp = space.vertex_patch
    for p in np.unique(vp[(need > 0) & (vp >= 0)]):       # a loop over the over-stressed patches
        members = vp == p
        need[members] = need[members].max()
    target = np.where(space.t_max < need * (1 - 1e-6), need, 0.0)
    report = {"vertices_over": int(np.count_nonzero(ratio_v > 1.0)), "vertices_capped": int(np.count_nonzero(target))}
    if not report["vertices_capped"]:
        return None, report
    step(f"t_max is below what the load needs at {report['vertices_capped']} vertices (sharp concavities): "
         "smoothing the mid-surface there (paper 003 §6)")
    V_f, rep = fair_thin_spots(model.domain.V, F, target / to_si, side=problem.offset)
    move = np.linalg.norm(V_f - model.domain.V, axis=1)
    report.update({"vertices_moved": rep.moved, "max_move": rep.max_move * to_si, "rounds": rep.rounds,
                   "still_capped": rep.thin_after})
    if rep.moved == 0:
        return None, report
    moved = move > 0
    report["moved_region"] = [V_f[moved].min(axis=0).tolist(), V_f[moved].max(axis=0).tolist()]
    return _with_surface(model, V_f, problem.thickness_si, to_si), report


def bound_summary(V_mesh: np.ndarray, t_max: np.ndarray, problem, opts: ThicknessOptions, diagonal: float) -> dict:
    """result.json's ``method.thickness_bound`` figures of a bound ``t_max (n,)`` (m): how many
    vertices the geometry caps below t^d, the lowest bound and where (mesh units)."""
    cap = _cap_si(problem, opts, diagonal)
    i = int(np.argmin(t_max))
    return {"cap": cap, "vertices_below_cap": int(np.count_nonzero(t_max < cap * (1 - 1e-6))),
            "lowest": float(t_max[i]), "lowest_at": [float(x) for x in V_mesh[i]]}


def faired_model(problem, model, opts: ThicknessOptions, notes: list[str]):
    """``model`` on its mid-surface faired where it allows no wall of ``min_thickness``
    (``fair_creases``, :func:`fair_thin_spots`); ``model`` itself when nothing needs it. The move
    is reported in ``notes`` in the problem's units."""
    to_si = problem.length_to_si
    V_f, rep = fair_thin_spots(model.domain.V, model.elements, min_thickness_si(problem, opts) / to_si,
                               side=problem.offset)
    if rep.thin_before == 0:
        return model
    notes.append(f"fair_creases: {rep.thin_before} vertices at sharp creases allowed walls thinner than "
                 f"min_thickness; {rep.moved} vertices around them were smoothed ({rep.rounds} rounds, largest "
                 f"move {fmt_length(rep.max_move * to_si, problem.units, 3)})"
                 + (f"; {rep.thin_after} still allow less (walls that come close, first near "
                    f"({', '.join(f'{x:.4g}' for x in rep.worst_at)}) {problem.units})" if rep.thin_after else ""))
    return _with_surface(model, V_f, problem.thickness_si, to_si)


def _with_surface(model, V_mesh: np.ndarray, thickness_si, to_si: float):
    """A shell model like ``model`` on the vertices ``V_mesh`` (mesh units) with element thickness
    ``thickness_si`` (m, scalar or (m,))."""
    dom = model.domain
    out = shell_model(V_mesh, model.elements, np.asarray(thickness_si) / to_si, to_si,
                      face_groups=dom.face_groups, group_names=dom.group_names)
    out.repair_summary, out.timings = model.repair_summary, dict(model.timings)
    return out


def optimize(problem, progress=None, checkpoint: Path | None = None, resume: bool = False,
             correction: ThicknessResult | None = None, stress_factor: np.ndarray | None = None,
             only_thicken: bool = False) -> ThicknessResult:
    """Minimum-volume wall thickness of a shell under a von Mises limit (paper 003).

    ``stress_factor (m,)`` multiplies each triangle's shell stress in the constraints (the
    correction loop's measured solid / shell ratio, issue 22); ``correction`` (the previous round's
    result) is then the start design instead of the fully stressed start; with ``only_thicken`` also
    every variable's lower bound (a repair round: material is only added, so the stress elsewhere
    cannot rise by thinning).

    ``checkpoint``: file written after every iteration (the optimizer's whole state, see
    ``SLPOptimizer._checkpoint_state``); with ``resume`` the run continues from it when it belongs
    to the same problem and mesh and ends with the uninterrupted run's design, else starts over
    with a note in ``notes``. Raises InfeasibleDesign (exit 3) when the limit is not met even at
    the largest thickness.
    """
    step = progress or (lambda msg: None)
    t_start = time.perf_counter()
    file = problem.path.name
    if problem.kind != "shell":
        raise InputError(f"{file}: optimize.method: 'thickness' optimizes shell walls; set geometry.kind = \"shell\"")
    opts = method_options(problem, ThicknessOptions)
    limit = stress_limit(problem, opts.max_stress, opts.safety_factor)
    notes: list[str] = []
    timings: dict = {}

    t0 = time.perf_counter()
    model = build_model(problem)
    if opts.fair_creases:
        model = faired_model(problem, model, opts, notes)
    if correction is not None and correction.surface is not None:   # the mid-surface the last round relieved
        model = _with_surface(model, correction.surface, problem.thickness_si, problem.length_to_si)
    E, nu = problem.material.youngs_modulus, problem.material.poisson_ratio
    F = model.elements
    constrained, loads, cases = _load_matrix(problem, model, notes)
    check_supported(model.points, F, 6, constrained)
    step("initial design: the problem's own thickness")
    initial = analyze_model(problem, model)
    timings["setup"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    regions = (thickness_regions(model.domain.V, F, patches="auto" if opts.patches is None else opts.patches,
                                 rings=opts.transition_rings, concave_angle_deg=opts.crease_angle)
               if opts.mode == "patches" else None)
    timings["segmentation"] = time.perf_counter() - t0
    fingerprint = None if checkpoint is None else ckpt.fingerprint(problem)
    saver = None if checkpoint is None else (lambda state: ckpt.save(checkpoint, state, fingerprint))

    def setup(model, notes):
        """Bounds, variables, shell and optimizer on the mid-surface of ``model``."""
        t_min, t_max = thickness_bounds(problem, model, opts, notes)
        labels, vertex_patch = _classify(regions, model, t_max, notes)
        space = design_space(model.points, F, vertex_patch, t_min, t_max, cotangent_weights(model.points, F))
        if only_thicken and correction is not None and correction.alpha is not None:
            space.alpha_floor, space.beta_floor = correction.alpha.copy(), correction.beta.copy()
        step(f"{space.n_patches} patches, {space.n_transitional} vertices with their own thickness; "
             f"t_min {fmt_length(t_min, problem.units, 3)}, t_max {fmt_length(t_max.min(), problem.units, 3)} to "
             f"{fmt_length(t_max.max(), problem.units, 3)}, limit {fmt_stress(limit)}")
        shell = ShellThicknessModel(model.points, F, E, nu, constrained, loads, problem.solver)
        if stress_factor is not None:
            shell.stress_factor = np.asarray(stress_factor, dtype=np.float64).copy()
        zeta = (opts.smoothness * problem.length_to_si if opts.smoothness is not None
                else 0.02 * float(np.mean(t_max)))
        opt = SLPOptimizer(shell, F, space, limit, zeta, opts, progress=step, checkpoint=saver, units=problem.units)
        # Paper 003 §4.2: the design at t_max must carry the load, else no thickness can.
        return labels, vertex_patch, space, shell, zeta, opt, opt.evaluate(space.alpha_max(), space.beta_max())

    t0 = time.perf_counter()
    labels, vertex_patch, space, shell, zeta, opt, top = setup(model, notes)
    bound = {"relieved": False}
    if top.max_ratio > 1 + 1e-3 and opts.relieve_bounds and correction is None:
        # Paper 003 §6: a sharp concavity caps the wall below what the load needs; smooth the
        # mid-surface there (locally) so that it allows a thicker wall, and try again.
        relieved, report = relieve_bounds(problem, model, opts, space, top.state.vm, limit, step)
        bound.update(report)
        if relieved is not None:
            trial_notes: list[str] = []
            trial = setup(relieved, trial_notes)
            bound["max_stress_ratio_at_t_max"] = [top.max_ratio, trial[-1].max_ratio]
            bound["vertices_raised"] = int(np.count_nonzero(trial[2].t_max > space.t_max * 1.01))
            if trial[-1].max_ratio < top.max_ratio:
                model, notes = relieved, notes + trial_notes
                labels, vertex_patch, space, shell, zeta, opt, top = trial
                bound["relieved"] = True
                initial = analyze_model(problem, model)
                step(f"t_max relieved: {bound['vertices_moved']} vertices smoothed (largest move "
                     f"{fmt_length(bound['max_move'], problem.units, 3)}), {bound['vertices_raised']} allow a "
                     f"thicker wall; at t_max von Mises {top.max_ratio:.3g} x the limit")
    bound.update(bound_summary(model.domain.V, space.t_max, problem, opts, model.domain.diagonal))
    timings["bounds"] = time.perf_counter() - t0
    V_mesh = model.domain.V

    method = {"status": "infeasible", "iterations": 0, "mode": opts.mode, "patches": space.n_patches,
              "transitional_vertices": space.n_transitional,
              "variables": space.n_patches + space.n_transitional,
              "max_stress_limit": limit, "min_thickness": space.t_min,
              "max_thickness": [float(space.t_max.min()), float(space.t_max.max())], "smoothness": zeta,
              "thickness_bound": bound, "alternate": opts.alternate, "load_cases": cases}
    t_min = space.t_min
    if top.max_ratio > 1 + 1e-3:
        over = (top.state.vm.max(axis=(0, 2)) > limit)
        where = _region_text(V_mesh, F, over, problem.units)
        result = _finish(problem, model, initial, space, top.alpha, top.beta, labels, vertex_patch, [],
                         method, notes, timings, t_start, step, limit)
        raise InfeasibleDesign(
            f"{file}: optimize.max_stress: the limit {fmt_stress(limit)} cannot be met even at the largest "
            f"thickness (t_max): von Mises reaches {fmt_stress(top.max_ratio * limit)} "
            f"({top.max_ratio:.3g} x the limit) over {where}"
            + (f" (after smoothing the mid-surface there: {bound['max_stress_ratio_at_t_max'][0]:.3g} x before)"
               if bound["relieved"] else "")
            + "; raise max_thickness or max_stress, or spread the load", result)

    resume_state = (ckpt.resume_state(checkpoint, fingerprint, notes, step, RESUME_KEYS)
                    if resume and checkpoint is not None else None)
    alpha0 = (fully_stressed_start(space, F, top.state.vm, limit) if space.n_patches
              else START_FRACTION * space.alpha_max())
    beta0 = (np.clip(space.H @ alpha0, t_min, space.beta_max()) if space.n_patches
             else START_FRACTION * space.beta_max())
    if not opts.alternate:
        beta0 = START_FRACTION * space.beta_max()
    if correction is not None and correction.alpha is not None:     # go on from the last round's design
        alpha0, beta0 = correction.alpha.copy(), correction.beta.copy()
    start_t = space.vertex_thickness(alpha0, beta0)
    start = {"volume": float(space.vertex_volume @ start_t), "thickness_mean": float(start_t.mean())}
    t0 = time.perf_counter()
    res = opt.run(alpha0, beta0, resume=resume_state)
    timings["optimize"] = time.perf_counter() - t0
    method.update({"status": "converged" if res.converged else ("feasible" if res.feasible else "infeasible"),
                   "iterations": res.iterations, "start": start,
                   "factorizations": shell.factorizations, "solves": shell.solves})
    if not res.feasible:
        result = _finish(problem, model, initial, space, res.alpha, res.beta, labels, vertex_patch,
                         res.history, method, notes, timings, t_start, step, limit)
        raise InfeasibleDesign(f"{file}: optimize: no design met the stress limit within {res.iterations} "
                               f"iterations (best {res.best_ratio:.4g} x the limit); raise max_iterations", result)
    out = _finish(problem, model, initial, space, res.alpha, res.beta, labels, vertex_patch, res.history,
                  method, notes, timings, t_start, step, limit, state=res.state)
    out.stress_factor = shell.stress_factor.copy()
    out.surface = model.domain.V.copy() if bound["relieved"] else (None if correction is None else correction.surface)
    return out


def fully_stressed_start(space, F: np.ndarray, vm_at_max: np.ndarray, limit: float) -> np.ndarray:
    """Start patch thicknesses (n_s,) (m) by one fully-stressed resizing step from the design at t_max.

    Beyond the paper (which starts from a given thickness): bending stress grows like 1/t^2, so a
    patch whose largest von Mises at t_max is r x the limit could thin to about t_max sqrt(r);
    clipped to [t_min, START_FRACTION t_max]. ``vm_at_max`` (n_cases, m, 2) are the stresses at t_max
    (Pa). On the 278k-triangle bunny this start reached 1.21e-5 m^3 after one patch phase, the
    0.8 t_max start 1.35e-5 m^3 (a different, heavier local optimum of the non-convex problem).
    """
    ratio_f = np.asarray(vm_at_max).max(axis=(0, 2)) / limit
    ratio_v = np.zeros(len(space.vertex_patch))
    np.maximum.at(ratio_v, np.asarray(F).ravel(), np.repeat(ratio_f, 3))
    patch_ratio = np.zeros(space.n_patches)
    pv = np.flatnonzero(space.vertex_patch >= 0)
    np.maximum.at(patch_ratio, space.vertex_patch[pv], ratio_v[pv])
    a_max = space.alpha_max()
    return np.clip(np.sqrt(patch_ratio), space.t_min / a_max, START_FRACTION) * a_max


def _finish(problem, model, initial, space, alpha, beta, labels, vertex_patch, history, method, notes,
            timings, t_start, step, limit, state=None) -> ThicknessResult:
    """Thicken the design into the solid and analyse it with the core shell analysis; ``state``
    (the optimizer's solve of this design) spares that analysis its solve when the printed walls
    are the design's and its displacements pass the residual check against the core's stiffness."""
    t_v = space.vertex_thickness(alpha, beta)
    t0 = time.perf_counter()
    to_si = problem.length_to_si
    try:
        Vs, Fs, info = extrude_shell(model.domain.V, model.elements, t_v / to_si, side=problem.offset,
                                     units=problem.units)
    except ExtrusionError:
        # a steep thickness change can fold the offset sheets where each thickness alone would not,
        # and a scan may fold back on itself: thin those vertices (never thicken), relax folds, and
        # analyse what is actually printed
        Vs, Fs, info = extrude_shell(model.domain.V, model.elements, t_v / to_si, clamp=True, relax_folds=True,
                                     side=problem.offset, units=problem.units)
        printed = np.minimum(info.thickness * to_si, t_v)
        thinned = printed < t_v * (1 - 1e-9)
        notes.append(f"{int(thinned.sum())} vertices were thinned (by at most "
                     f"{100 * float(np.max(1 - printed / t_v)):.1f}%) where the variable-thickness walls "
                     "would intersect; the final figures are those of the printed walls")
        t_v = printed
    t_elem = t_v[model.elements].mean(axis=1)
    final_model = _with_surface(model, model.domain.V, t_elem, problem.length_to_si)
    step("final design: shell analysis")
    known = (state.U if state is not None and np.allclose(state.t, t_elem, rtol=1e-12, atol=0.0) else None)
    final = analyze_model(problem, final_model, known_displacements=known)
    final.fields["point"]["thickness"] = t_v
    final.fields["point"]["thickness_max"] = space.t_max
    final.fields["cell"]["patch"] = labels.astype(float)
    final.fields["point"]["vertex_patch"] = vertex_patch.astype(float)
    final.fields["cell"]["stress_ratio"] = final.element_von_mises / limit
    timings["extrude"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start
    method = dict(method)
    m0, m1 = initial.metrics, final.metrics
    method.update({"volume_initial": m0["volume"], "volume_final": m1["volume"],
                   "volume_saved_fraction": 1.0 - m1["volume"] / m0["volume"],
                   "max_stress_ratio": m1["max_von_mises"] / limit,
                   "thickness_range": [float(t_v.min()), float(t_v.max())],
                   "thickness_gradient_norm": thickness_gradient_norm(model.points, model.elements, t_v),
                   "smoothness_ratio": smoothness_ratio(space, t_v, method["smoothness"])})
    return ThicknessResult(t_v, initial, final, method.get("start", {}), history, method, Vs, Fs, info,
                           final_model, labels, vertex_patch, timings, notes + list(final.notes),
                           np.asarray(alpha), np.asarray(beta))


def thickness_gradient_norm(points: np.ndarray, F: np.ndarray, t_vertex: np.ndarray) -> float:
    """Area-weighted RMS of the surface gradient of the vertex thickness (m/m): the roughness
    measure used to compare the alternating scheme with the joint one."""
    P = points[F]
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    nrm = np.cross(e1, e2)
    area2 = np.linalg.norm(nrm, axis=1)
    # gradient of the linear interpolant: (t1 - t0) (e2 x n) / |n|^2 + (t2 - t0) (n x e1) / |n|^2
    tv = t_vertex[F]
    g = ((tv[:, 1] - tv[:, 0])[:, None] * np.cross(e2, nrm) + (tv[:, 2] - tv[:, 0])[:, None] * np.cross(nrm, e1))
    g /= np.maximum(area2**2, 1e-300)[:, None]
    area = 0.5 * area2
    return float(np.sqrt(np.sum(area * np.einsum("ij,ij->i", g, g)) / np.sum(area)))
