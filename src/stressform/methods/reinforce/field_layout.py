"""Step 1 of ``reinforce`` (paper 001 §6): the weight-optimal strain field, its completion into a
smooth cross field, and the field-aligned quad-dominant cell layout the ribs will follow.

``field_and_layout(problem)`` is what ``stressform field`` runs; part 2 (cell optimization)
starts from its ``FieldLayout``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ...analysis import Analysis, analyze_model, build_model, shell_model, supports_and_loads
from ...errors import InputError
from ...geometry.topology import connected_components_faces, face_areas
from ...linalg import check_supported, translational_supports
from ..options import stress_limit
from .options import ReinforceOptions, resolved_lengths


@dataclass
class FieldLayout:
    """The field and layout of a shell problem (positions in mesh units unless said).

    michell : fields.michell.MichellField of the problem (SI: metres, newtons, ε0 = 1); its
        ``volume`` (m³) is the least beam-continuum volume at the stress limit (value / σ0)
    direction : (m, 3) one unit vector of the completed cross field per triangle
    guide : (m, 3) the field the layout was asked to follow before completion (per ``field``)
    fixed : (m,) bool — triangles whose guide cross was kept (salient for "optimal"); the
        boundary triangles are kept too, aligned with the boundary
    singularities : (n,) int — vertex index in quarter turns (0 regular)
    layout : param Layout (cells, vertices in mesh units)
    stats : the layout statistics (result.json "layout")
    edge_deviation_deg : (k,) angle of each layout edge to the nearest field direction, degrees
    model : the shell Model (SI) the field was computed on (``mesh_vertices`` (n, 3) in mesh
        units and ``mesh_faces`` (m, 3) are its mid-surface)
    guide_deviation_deg : area-weighted mean angle between the completed field and the guide
        field on the kept (salient, non-boundary) triangles: what smoothing and boundary alignment
        cost in alignment with the optimal directions
    """

    options: ReinforceOptions
    stress_limit: float
    cell_size: float
    field_thickness: float
    michell: object
    direction: np.ndarray
    guide: np.ndarray
    fixed: np.ndarray
    singularities: np.ndarray
    layout: object
    stats: dict
    edge_deviation_deg: np.ndarray
    model: object
    guide_deviation_deg: float
    analysis: Analysis | None = None
    notes: list[str] = field(default_factory=list)
    timings: dict = field(default_factory=dict)

    @property
    def mesh_vertices(self) -> np.ndarray:
        return self.model.domain.V

    @property
    def mesh_faces(self) -> np.ndarray:
        return self.model.elements


def _problem_vectors(problem, model, notes: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Fixed translations (n, 3) bool and the nodal force (n, 3) N of all loads together.

    The field problem has displacements only (no rotations), so supports hold it through their
    translations, a clamp on a single line of nodes through the next row too
    (``linalg.translational_supports``); every connected piece that carries load must be held
    (exit 3 otherwise).
    Pieces without load (a car's separate wheels) need no support: they get no beams.
    """
    constrained, _, _, cases = supports_and_loads(problem, model, notes)
    if len(cases) > 1:
        notes.append(f"the field is optimal for all {len(cases)} load cases acting together (paper 001 "
                     "§9 leaves several load cases to future work)")
    f = np.sum(list(cases.values()), axis=0).reshape(-1, 6)[:, :3]
    F = model.elements
    piece = connected_components_faces(F)
    loaded = np.zeros(piece.max() + 1, dtype=bool)
    face_load = np.abs(f).sum(axis=1)[F].max(axis=1) > 0
    loaded[piece[face_load]] = True
    fixed = translational_supports(model.points, F[loaded[piece]], constrained.reshape(-1, 6))
    check_supported(model.points, F[loaded[piece]], 3, fixed.ravel())
    if not loaded.all():
        notes.append(f"{int((~loaded).sum())} of {len(loaded)} connected pieces carry no load: the field "
                     "has no beams there")
    return fixed, f


@dataclass
class FieldProblem:
    """What the Michell field of a shell problem is solved from (lengths in mesh units unless said).

    options : the reinforce options (the defaults for a problem of another method)
    stress_limit : σ0 (Pa)
    model : the shell Model (SI points ``model.points``, faces ``model.elements``)
    cell_size, field_thickness : H and t of the field problem (mesh units)
    fixed : (n, 3) bool fixed translations; force : (n, 3) N, all load cases together
    notes : what the set-up found worth saying (result.json "notes")
    """

    options: ReinforceOptions
    stress_limit: float
    model: object
    cell_size: float
    field_thickness: float
    fixed: np.ndarray
    force: np.ndarray
    notes: list[str]


def field_problem(problem) -> FieldProblem:
    """The set-up of the field step: options, σ0, the shell model, H, t and the supports and loads
    as vectors (``_problem_vectors``); ``field_and_layout`` and bench/bench_reinforce_field.py start
    from it."""
    file = problem.path.name
    if problem.kind != "shell":
        raise InputError(f"{file}: geometry.kind: the reinforce field and layout need a shell mid-surface; "
                         "set geometry.kind = \"shell\"")
    # `stressform field` on a problem of another method (or none) lays out cells with the defaults
    opts = problem.options if isinstance(problem.options, ReinforceOptions) else ReinforceOptions()
    sigma0 = stress_limit(problem, opts.max_stress, opts.safety_factor)
    notes: list[str] = []
    model = build_model(problem)
    V = model.domain.V
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    H, _, t_field = resolved_lengths(opts, diag)
    fixed, f = _problem_vectors(problem, model, notes)
    return FieldProblem(opts, sigma0, model, H, t_field, fixed, f, notes)


def michell_of(fp: FieldProblem, problem, max_triangles: int | None, progress=None):
    """The Michell field (paper 001 eq. 14) of ``fp``: on the full mesh (``max_triangles`` None or
    not below its size) or on a coarsened one of about ``max_triangles`` triangles
    (``fields.michell_coarse``)."""
    from ...fields.michell import michell_field
    from ...fields.michell_coarse import michell_field_coarse

    F = fp.model.elements
    kwargs = dict(thickness=fp.field_thickness * problem.length_to_si, stress_limit=fp.stress_limit, progress=progress)
    if max_triangles is not None and len(F) > max_triangles:
        return michell_field_coarse(fp.model.points, F, fp.fixed, fp.force, max_triangles=max_triangles, **kwargs)
    return michell_field(fp.model.points, F, fp.fixed, fp.force, **kwargs)


def field_and_layout(problem, progress=None) -> FieldLayout:
    """Michell field (paper 001 eq. 14), completed cross field (§6.3) and cell layout (§6.4)."""
    from ...fields.alternatives import curvature_field, rotated_field, stress_field
    from ...fields.cross import (boundary_aligned_constraints, complete_cross_field, cross_field_singularities,
                                  cross_deviation_deg, smooth_cross_field)
    from ...param import quad_layout

    step = progress or (lambda msg: None)
    timings: dict = {}
    t0 = time.perf_counter()
    fp = field_problem(problem)
    opts, sigma0, model, H, t_field, notes = (fp.options, fp.stress_limit, fp.model, fp.cell_size, fp.field_thickness,
                                              fp.notes)
    V, F = model.domain.V, model.elements
    timings["setup"] = time.perf_counter() - t0

    step(f"Michell field with bending: {len(F)} triangles, field thickness {t_field:.4g} {problem.units}")
    t0 = time.perf_counter()
    mf = michell_of(fp, problem, opts.field_max_triangles, progress=step)
    if mf.coarse:
        notes.append(f"the Michell field was solved on a coarsened mesh of {mf.coarse['triangles']:,} triangles "
                     f"(optimize.field_max_triangles = {opts.field_max_triangles}) and transferred to the "
                     f"{len(F):,} triangles of the shell; \"full\" solves the full mesh")
    timings["michell"] = time.perf_counter() - t0
    if mf.status != "Solved":
        notes.append(f"the Michell cone program ended {mf.status} after {mf.iterations} iterations: within "
                     "Clarabel's reduced tolerances (duality gap 5e-5, feasibility 1e-4) instead of 1e-8")

    analysis = None
    t0 = time.perf_counter()
    if opts.field in ("optimal", "rotated45"):
        guide, weight = mf.direction, mf.direction_weight
        if opts.field == "rotated45":
            guide = rotated_field(V, F, guide, 45.0)
        fixed = np.asarray(mf.salient, dtype=bool)
    elif opts.field == "stress":
        step("principal stress directions of the un-optimized shell")
        analysis = analyze_model(problem, shell_model(V, F, opts.shell_thickness or t_field, problem.length_to_si))
        guide, weight = stress_field(analysis)
        fixed = _salient_by_weight(weight)
    else:
        guide, weight = curvature_field(V, F)
        fixed = _salient_by_weight(weight)
    if not fixed.any():
        notes.append(f"no salient triangle in the {opts.field} field: the layout follows the smoothest cross field")
    # P1 dual fields (and scanned curvature) turn from triangle to triangle; kept as hard
    # constraints that noise becomes singularities. The kept crosses are first smoothed over
    # SMOOTHING_CELLS cell sizes (the layout cannot follow finer detail), then the rest is
    # completed (§6.3).
    step(f"smoothing the field over {SMOOTHING_CELLS:g} cell sizes, completing it ({int(fixed.sum())} of {len(F)} triangles kept)")
    ref = np.percentile(weight[fixed], 90) if fixed.any() else 0.0
    strength = np.where(fixed, np.clip(weight / ref, 0.0, 1.0) if ref > 0 else 1.0, 0.0)
    # the layout keeps the input boundary: crosses along it make the boundary cells quads
    # (otherwise the boundary cuts cells obliquely into triangles and pentagons)
    b_dir, b_fixed = boundary_aligned_constraints(V, F)
    steer = np.where(b_fixed[:, None], b_dir, guide)
    strength = np.where(b_fixed, 1.0, strength)
    kept = fixed | b_fixed
    smoothed = smooth_cross_field(V, F, steer, strength, SMOOTHING_CELLS * H)
    direction = complete_cross_field(V, F, smoothed, kept)
    sing = cross_field_singularities(V, F, direction)
    guide_kept = fixed & ~b_fixed
    deviation = cross_deviation_deg(V, F, direction, guide)
    area = face_areas(V, F)
    guide_deviation = (float(np.sum(deviation[guide_kept] * area[guide_kept]) / np.sum(area[guide_kept]))
                       if guide_kept.any() else 0.0)
    timings["completion"] = time.perf_counter() - t0

    step(f"quad-dominant layout, cell size {H:.4g} {problem.units}")
    t0 = time.perf_counter()
    layout = quad_layout(V, F, direction, H, progress=step)
    stats = layout.stats(direction, V, F, H)
    timings["layout"] = time.perf_counter() - t0
    return FieldLayout(opts, sigma0, H, t_field, mf, direction, guide, fixed, sing, layout, stats,
                       layout.edge_deviation_deg(direction, V, F), model, guide_deviation, analysis,
                       notes, timings)


#: The field is smoothed on this many cell sizes before completion (``smooth_cross_field``).
#: Measured on the beetle example (H = 3.7 mm, 2.2k cells): 1 H left 7 folded faces and 50
#: singular vertices (81.2% quads, 6.4 deg mean deviation), 2 H none and 40 (81.6%, 4.9 deg),
#: 3 H none and 36 (80.9%, 4.1 deg); without smoothing, hard constraints on the raw salient
#: triangles gave 142 singular vertices and 10.4 deg at H = 8 mm.
SMOOTHING_CELLS = 2.0

#: Alternative fields (stress, curvature) keep the triangles whose anisotropy weight is at least
#: this fraction of the 90th-percentile weight; the rest is completed smoothly (paper §6.3 keeps
#: only the well-defined directions, as quad meshing does with curvature).
ALTERNATIVE_SALIENT_FRACTION = 0.25


def _salient_by_weight(weight: np.ndarray) -> np.ndarray:
    w = np.asarray(weight, dtype=float)
    ref = np.percentile(w, 90) if len(w) else 0.0
    return w >= ALTERNATIVE_SALIENT_FRACTION * ref if ref > 0 else np.zeros(len(w), dtype=bool)
