"""The ``truss`` method end to end (paper 004): a closed solid -> a sized, printable truss.

Steps (paper Table 2's columns in brackets):

1. **Sim**: tetrahedralize the closed surface, solve linear elasticity with the problem's supports
   and loads, one Cauchy stress per tet (§4.1; P1 tets, as the paper).
2. **Frames**: stress-aligned frame field, Algorithm 1 (§4.2, eqs. 1-5); with ``field = "axis"``
   the identity frame everywhere (the naive axis-aligned lattice).
3. **Tex**: frame-aligned volume parametrization, eq. 11, normalised to the resolution ρ (§4.3-4.4).
4. **Extract**: the truss graph of the integer iso-curves (§4.4, eqs. 12-14), straightened.
5. **Sizing**: a rigid-jointed 3D frame of round members on that graph with the problem's
   supports and loads mapped to its nodes (see :func:`frame_supports`, :func:`frame_loads`; every
   load case); by default (:func:`resolved_sizing`) the least radii that keep every member's
   stress within the limit and every compressed one safe from buckling over all cases, else one
   radius for the volume budget (the paper's choice, §5) or minimum-compliance radii (:mod:`.sizing`).
6. **Geometry**: the union of tubes and node spheres (§5), optionally with a skin.

``optimize(problem)`` returns a :class:`TrussResult`; :func:`.outputs.write_truss_outputs` writes
the files. The same steps with ``field = "axis"`` at equal volume give ``axis_baseline``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from scipy.stats import qmc

from ...analysis import Analysis, Model, analyze_model, check_plausible_mesh, load_vectors, solid_model
from ...errors import InputError, UnsolvableError
from ...fem import tet as tet_fem
from ...analysis import FrameAnalysis
from ...fields.frames3d import (FrameField, fit_frame_field, frame_alignment_deg, frame_integrability,
                                matched_principal_directions, member_stress_alignment)
from ...geometry.booleans import from_manifold, to_manifold
from ...geometry.distance import TriangleGrid, outside_distance, surface_distance
from ...geometry.mesh_io import check_unit, read_mesh
from ...geometry.printability import float32_printable
from ...units import fmt_length, fmt_stress, fmt_volume
from ...geometry.repair import repair_mesh
from ...geometry.selectors import select_in
from ...geometry.tetrahedralize import tetrahedralize
from ...geometry.topology import signed_volume
from ...geometry.tubes import shell_union, truss_solid
from ...param.truss_extract import TrussGraph, extract_truss
from ...param.volume import VolumeParam, fit_parametrization, gradient_alignment_deg
from ..options import method_options, stress_limit
from .options import DEFAULT_MIN_RADIUS_M, TrussOptions
from .sizing import (
    BUCKLING_LENGTH_FACTOR,
    SizingResult,
    frame_response,
    member_volume,
    size_for_compliance,
    size_for_stress,
    uniform_radius_for_volume,
)

logger = logging.getLogger(__name__)

#: Default tet edge length as a fraction of the truss cell (longest side / ρ): about three tets
#: across a cell, so that every iso-curve crosses several tets per member.
EDGE_PER_CELL = 1.0 / 3.0

#: ... but never coarser than this fraction of the bounding-box diagonal (analysis.py's rule).
EDGE_DIAGONAL_FRACTION = 0.05

#: Issue 26 item 5: no member's axis may leave the design solid by more than this many of its
#: radii (with ``optimize.keep_inside`` the extraction splits chords at their iso-curve against
#: the least radius); ``method.members_outside`` reports the largest excursion.
MAX_OUTSIDE_OVER_RADIUS = 0.5

#: A support holds the truss nodes within this fraction of the bounding-box diagonal of its
#: selected faces: boundary nodes lie on the tet mesh's boundary triangles, so ~0 up to round-off.
SUPPORT_FACE_RTOL = 1e-6

#: A support that selects vertices but no face (a point, an edge) holds the nodes within this
#: many mean boundary-edge lengths of its vertices.
SUPPORT_VERTEX_EDGES = 1.0

#: Most frame solves of the fully stressed design and of the optimality criteria (sizing.py's
#: defaults are 100 and 200; the bar lattices of the examples need 100-300 to reach their tolerances).
SIZING_ITERATIONS = 400

#: Default largest radius: this fraction of the cell size (members of neighbouring lattice lines
#: then stay apart).
MAX_RADIUS_PER_CELL = 0.25

#: ... and with stress sizing, which must meet the limit where the loads and the supports gather
#: on a few nodes: half the cell (neighbouring lines may then touch; the union stays printable).
#: At a safety factor of 1.5 the shipped bars need 0.26 (bending), 0.33 (compression), 0.35
#: (sliding) and 0.40 (torsion) cells.
MAX_RADIUS_PER_CELL_STRESS = 0.5


@dataclass
class TrussLayout:
    """One truss layout on the analysed solid, sized and solved (SI unless said).

    graph : the extracted truss (mesh units). ``edges`` (e, 2): the members kept (supported,
    loaded components). ``fixed`` (k, 6) bool and ``loads`` (k, 6) N: the frame's supports and
    nodal loads of the first load case; ``case_loads`` (c, k, 6) those of every case, named
    ``cases``. ``uniform``: the frame at one radius for ``budget`` (m^3); ``sized``: the chosen
    sizing's result (the same object for sizing = "uniform"). ``frames`` (m, 3, 3) and ``param``:
    the field and parametrization it came from.
    """

    field: str
    frames: np.ndarray
    frame_field: FrameField | None
    param: VolumeParam
    graph: TrussGraph
    edges: np.ndarray
    edge_family: np.ndarray
    fixed: np.ndarray
    loads: np.ndarray
    budget: float
    uniform: SizingResult
    sized: SizingResult
    timings: dict
    stats: dict
    case_loads: np.ndarray | None = None
    cases: tuple = ()


@dataclass
class TrussResult:
    """Outcome of :func:`optimize`.

    model, analysis : the tet model (SI) and its linear elastic solution (the "initial" solid).
    stress : (m, 6) Voigt Cauchy stress per tet (Pa). truss : the stress-aligned layout (or the
    axis one with field = "axis"). axis : the axis-aligned baseline at equal volume, or None.
    solid_vertices, solid_faces : the printable truss (mesh units), watertight.
    method : the result.json "method" entry. timings : paper Table 2 steps (s).
    """

    model: Model
    analysis: Analysis
    stress: np.ndarray
    options: TrussOptions
    truss: TrussLayout
    axis: TrussLayout | None
    solid_vertices: np.ndarray
    solid_faces: np.ndarray
    method: dict
    timings: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    #: (e,) the correction loop's factors on the members' frame stress (None: not corrected).
    stress_factor: np.ndarray | None = None
    #: the axis baseline's P2 check, kept over correction rounds (its layout does not change).
    axis_check: object = None


# ----------------------------------------------------------------------------------------------
# Sim
# ----------------------------------------------------------------------------------------------

def cell_size(points_mesh: np.ndarray, resolution: float) -> float:
    """Nominal truss cell (mesh units): the longest side of the bounding box over ρ."""
    return float(np.ptp(points_mesh, axis=0).max()) / resolution


def truss_tet_mesh(problem, opts: TrussOptions) -> tuple[np.ndarray, np.ndarray, str]:
    """Points (n, 3) (mesh units, after scale), positive tets (m, 4) and a repair summary.

    A surface is repaired (holes filled only with ``analysis.repair = true``; an open surface is
    an InputError otherwise) and tetrahedralized by fTetWild at ``edge_length`` (or the edge of a
    regular tet of ``max_volume``; default a third of the truss cell, at most 5 % of the diagonal);
    a tet mesh (MSH, VTU) is used as given.
    """
    file = problem.path.name
    mesh = read_mesh(problem.mesh_path)
    check_unit(mesh, problem.units, problem.scale)
    V = mesh.vertices * problem.scale
    check_plausible_mesh(problem, V)
    if mesh.tets is not None:
        return V, np.asarray(mesh.tets, dtype=np.int64)[:, :4], ""
    try:
        Vr, Fr, report = repair_mesh(V, mesh.faces, kind="solid", split_non_manifold=problem.repair,
                                     fill=problem.repair, units=problem.units, drop_loose=problem.repair)
    except InputError as e:
        raise InputError(f"{file}: geometry.mesh '{mesh.source.name}': {e}") from None
    if opts.edge_length is not None:
        edge = opts.edge_length
    elif opts.max_volume is not None:
        edge = (6.0 * np.sqrt(2.0) * opts.max_volume) ** (1.0 / 3.0)     # regular tet of that volume
    else:
        diag = float(np.linalg.norm(np.ptp(Vr, axis=0)))
        edge = min(EDGE_PER_CELL * cell_size(Vr, opts.resolution), EDGE_DIAGONAL_FRACTION * diag)
    try:
        points, tets = tetrahedralize(Vr, Fr, edge)
    except InputError as e:
        raise InputError(f"{file}: geometry.mesh '{mesh.source.name}': {e}") from None
    return points, tets, report.summary()


def tet_stress(problem, model: Model, analysis: Analysis) -> np.ndarray:
    """Cauchy stress per tet (m, 6) Voigt ``[xx, yy, zz, yz, xz, xy]`` (Pa), constant on P1 tets."""
    E, nu = problem.material.youngs_modulus, problem.material.poisson_ratio
    sig, _ = tet_fem.tet_stresses(model.points, model.elements, analysis.u, E, nu)
    return sig.mean(axis=1)


#: The skin's offset surface is traced on a grid of spacing skin / SKIN_CELLS_PER_THICKNESS, coarsened
#: so that the grid has at most SKIN_MAX_GRID_POINTS points.
SKIN_CELLS_PER_THICKNESS = 2.0
SKIN_MAX_GRID_POINTS = 4_000_000


def skin_solid(V: np.ndarray, F: np.ndarray, thickness: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed skin of a solid: the part ``V, F`` (closed, outward, mesh units) minus its inward
    offset by ``thickness`` (paper 004 Fig. 17 right: a truss inside a solid shell).

    The offset surface is the ``thickness`` level set of the distance to ``V, F`` (marching cubes
    on a grid of about ``thickness / 2``); of its components those inside the part's bounding box
    are the inward offset (the outward one encloses the box). Returns ``V, F`` of a closed
    oriented 2-manifold; the whole part when the offset is empty (a part thinner than 2 skins).
    """
    from skimage.measure import marching_cubes

    lo, hi = V.min(axis=0), V.max(axis=0)
    h = thickness / SKIN_CELLS_PER_THICKNESS
    span = hi - lo + 4.0 * h
    h = max(h, float(np.prod(span) / SKIN_MAX_GRID_POINTS) ** (1.0 / 3.0))
    dims = np.ceil(span / h).astype(np.int64) + 1
    origin = lo - 2.0 * h
    axes = [origin[k] + h * np.arange(dims[k]) for k in range(3)]
    X = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    dist, _, _ = surface_distance(V, F, X, band=2.0 * thickness)
    part = to_manifold(V, F, "part surface")
    if dist.min() >= thickness:      # pragma: no cover - a surface is never farther than its own points
        return V, F
    verts, faces, _, _ = marching_cubes(dist.reshape(tuple(dims)), level=thickness, spacing=(h, h, h))
    verts = verts + origin
    faces = faces.astype(np.int64)
    label = _components(len(verts), np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]]))
    inner = []
    for c in np.unique(label[faces[:, 0]]):            # a few components: one per cavity at most
        fc = faces[label[faces[:, 0]] == c]
        used = np.unique(fc)
        if np.all(verts[used] > lo) and np.all(verts[used] < hi):
            remap = np.full(len(verts), -1)
            remap[used] = np.arange(len(used))
            Vc, Fc = verts[used], remap[fc]
            if signed_volume(Vc, Fc) < 0:
                Fc = Fc[:, ::-1]
            inner.append(to_manifold(Vc, Fc, "skin offset"))
    if not inner:
        return V, F
    hollow = part
    for piece in inner:
        hollow = hollow - piece
    return from_manifold(hollow)


# ----------------------------------------------------------------------------------------------
# boundary conditions of the frame
# ----------------------------------------------------------------------------------------------

def _components(n: int, edges: np.ndarray) -> np.ndarray:
    """Connected component label (n,) of each node of the graph (isolated nodes their own)."""
    A = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    return connected_components(A, directed=False)[1]


def frame_supports(problem, model: Model, nodes_mesh: np.ndarray, candidates: np.ndarray, notes: list[str]
                   ) -> np.ndarray:
    """Fixed DOFs (k, 6) of the truss nodes from the problem's supports.

    A support fixes its translations at every candidate node within ``SUPPORT_FACE_RTOL`` x the
    diagonal of its selected boundary faces (or, for a selection without faces, within
    ``SUPPORT_VERTEX_EDGES`` mean boundary edges of its vertices); if none is that close, the
    nearest candidate node. Nodes whose three translations are fixed are clamped (rotations fixed
    too): they sit on a face that the support holds rigidly.
    """
    dom = model.domain
    fixed = np.zeros((len(nodes_mesh), 6), dtype=bool)
    cand = np.flatnonzero(candidates)
    surf = model.surface
    edge_len = float(np.mean(np.linalg.norm(dom.V[surf[:, 1]] - dom.V[surf[:, 0]], axis=1)))
    for i, s in enumerate(problem.supports):
        sel = select_in(problem, s.selector, dom, f"supports[{i}] '{s.name}'")
        P = nodes_mesh[cand]
        if sel.faces.any():
            tol = SUPPORT_FACE_RTOL * dom.diagonal
            dist, _, _ = surface_distance(dom.V, surf[sel.faces], P, band=max(10 * tol, 1e-300))
        else:
            tol = SUPPORT_VERTEX_EDGES * edge_len
            dist, _ = cKDTree(dom.V[sel.vertices]).query(P)
        held = cand[dist <= tol]
        if held.size == 0:
            held = cand[[int(np.argmin(dist))]]
            notes.append(f"support '{s.name}': no truss node lies on its selection; it holds the nearest node, "
                         f"{float(dist.min()):.3g} {problem.units} away")
        comps = [d for d in s.dofs if d < 3]
        fixed[np.ix_(held, comps)] = True
        if len(s.dofs) == 6:
            fixed[held, 3:] = True
    clamped = fixed[:, :3].all(axis=1)
    fixed[clamped, 3:] = True
    return fixed


def frame_loads(problem, model: Model, nodes_mesh: np.ndarray, candidates: np.ndarray, notes: list[str]
                ) -> dict[str, np.ndarray]:
    """Nodal loads (k, 6) (N) of each load case on the truss nodes.

    Each load's consistent nodal forces on the tet mesh (the analysis' load vector: a force spread
    over its selected faces by area, a traction, a pressure or gravity) are moved to the nearest
    candidate truss node, so each load keeps its total force and acts where it acted on the solid,
    to within the distance of the nearest node (the small moment of that shift is ignored).
    """
    vecs = load_vectors(problem, model, [])
    tree = cKDTree(nodes_mesh[candidates])
    cand = np.flatnonzero(candidates)
    out: dict[str, np.ndarray] = {}
    for ld in problem.loads:
        f = vecs[ld.name].reshape(-1, 3)
        loaded = np.flatnonzero(np.any(f != 0, axis=1))
        dist, near = tree.query(model.domain.V[loaded])
        L = out.setdefault(ld.case, np.zeros((len(nodes_mesh), 6)))
        for c in range(3):
            L[:, c] += np.bincount(cand[near], weights=f[loaded, c], minlength=len(nodes_mesh))
        notes.append(f"load '{ld.name}': {len(loaded)} loaded mesh nodes moved to {len(np.unique(near))} truss nodes "
                     f"(at most {float(dist.max(initial=0.0)):.3g} {problem.units} away)")
    return out


def frame_conditions(problem, model: Model, graph: TrussGraph, notes: list[str]
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple]:
    """Members kept, their families, fixed DOFs (k, 6), loads (c, k, 6) of each load case and the
    cases' names, of the frame on ``graph``.

    Only connected components that touch a support are candidates for supports and loads; of
    those, the components that carry no load are dropped (a loose piece adds no stiffness).
    """
    file = problem.path.name
    n = len(graph.nodes)
    if len(graph.edges) == 0:
        raise UnsolvableError(f"{file}: optimize.resolution: the truss has no member; raise the resolution")
    label = _components(n, graph.edges)
    used = np.zeros(n, dtype=bool)
    used[graph.edges.ravel()] = True
    fixed = frame_supports(problem, model, graph.nodes, used, notes)
    supported = np.zeros(label.max() + 1, dtype=bool)
    supported[label[fixed.any(axis=1)]] = True
    if not supported.any():
        raise UnsolvableError(f"{file}: supports: no truss member reaches a support; raise optimize.resolution")
    candidates = used & supported[label]
    fixed[~candidates] = False
    cases = frame_loads(problem, model, graph.nodes, candidates, notes)
    loads = np.array(list(cases.values()))
    loaded = np.zeros(label.max() + 1, dtype=bool)
    loaded[label[np.any(loads != 0, axis=(0, 2))]] = True
    keep = loaded[label[graph.edges[:, 0]]]
    dropped = int(np.count_nonzero(~keep))
    if dropped:
        notes.append(f"{dropped} members in pieces of the truss without load or support were dropped")
    if not keep.any():
        raise UnsolvableError(f"{file}: loads: no load reaches a supported part of the truss")
    return graph.edges[keep], graph.edge_family[keep], fixed, loads, tuple(cases)


# ----------------------------------------------------------------------------------------------
# one layout
# ----------------------------------------------------------------------------------------------

def lattice_shifts(count: int) -> np.ndarray:
    """``count`` translations (count, 3) of the lattice, in cells: zero first (the paper's
    normalisation, min φ̃ = 0), then the Halton points of bases 2, 3, 5 in [0, 1)^3.

    §4.3: a translation of φ keeps its physical information (only its gradients have a meaning),
    but which lattice lines cross the part, and where they meet the supports and loads, moves the
    frame compliance by up to ±40 % on the bars; :func:`build_layout` keeps the stiffest one.
    """
    return qmc.Halton(d=3, scramble=False).random(count)


@dataclass
class _Phase:
    """One lattice translation's truss, frame and uniform solution (SI)."""

    shift: np.ndarray
    graph: TrussGraph
    edges: np.ndarray
    family: np.ndarray
    fixed: np.ndarray
    loads: np.ndarray
    cases: tuple
    frame: FrameAnalysis
    radius: float
    solution: SizingResult
    compliance_at_budget: float
    notes: list


def _phase(problem, model: Model, points_mesh, tets, phi, shift, opts: TrussOptions, budget: float,
           fixed_radius: float | None, min_radius: float) -> _Phase:
    """Extract the truss of ``phi + shift`` and solve its frame at one radius. Members shorter than
    the thinnest member's diameter (``2 min_radius``, m) are contracted after straightening
    (``extract_truss(min_member_length=...)``): such a member lies inside its joints. With
    ``optimize.keep_inside`` a straight member that would leave the solid by more than
    ``MAX_OUTSIDE_OVER_RADIUS`` x the least radius follows its iso-curve instead
    (``extract_truss(max_outside=...)``, issue 26 item 5).

    The phases are ranked by their compliance at the volume ``budget`` (m^3): with a
    ``fixed_radius`` (m) the truss is solved at that radius, and its compliance is scaled to the
    budget as a stretch-dominated frame's is (C ∝ 1/V), which is only used to rank.
    """
    E, nu = problem.material.youngs_modulus, problem.material.poisson_ratio
    graph = extract_truss(points_mesh, tets, phi + shift, feature_angle_deg=opts.feature_angle, straighten=True,
                          min_member_length=2.0 * min_radius / problem.length_to_si,
                          max_outside=(MAX_OUTSIDE_OVER_RADIUS * min_radius / problem.length_to_si
                                       if opts.keep_inside else None))
    notes: list[str] = []
    edges, family, fixed, loads, cases = frame_conditions(problem, model, graph, notes)
    fm = FrameAnalysis(graph.nodes * problem.length_to_si, edges, E, nu, problem.units)
    if fixed_radius is None:
        radius = uniform_radius_for_volume(fm.lengths, budget)
    else:
        radius = fixed_radius
    sol = frame_response(fm, np.full(len(edges), radius), fixed, loads, problem.solver)
    return _Phase(np.asarray(shift, dtype=np.float64), graph, edges, family, fixed, loads, cases, fm, radius, sol,
                  sol.compliance * sol.volume / budget, notes)


def resolved_sizing(problem, opts: TrussOptions) -> str:
    """The sizing a problem gets: ``optimize.sizing``, or for "auto" ``"stress"`` when a stress
    limit is known (``max_stress`` or the material's yield strength) and the file names neither a
    budget (``volume_fraction``) nor a ``radius``, else ``"uniform"``."""
    if opts.sizing is not None:
        return opts.sizing
    budgeted = opts.radius is not None or "volume_fraction" in opts.model_fields_set
    limit_known = opts.max_stress is not None or problem.material.yield_strength is not None
    return "stress" if limit_known and not budgeted else "uniform"


def build_layout(problem, model: Model, points_mesh: np.ndarray, tets: np.ndarray, stress: np.ndarray,
                 opts: TrussOptions, field_kind: str, budget: float, notes: list[str], step,
                 frame_field: FrameField | None = None, sizing: str | None = None) -> TrussLayout:
    """Frames -> parametrization -> extraction -> frame model -> sizing for one field kind.

    ``budget`` (m^3) is the member volume of the uniform design (and of the compliance sizing);
    ``frame_field`` re-uses an already fitted field; ``sizing`` defaults to :func:`resolved_sizing`.
    """
    sizing = sizing or resolved_sizing(problem, opts)
    timings: dict = {}
    E, nu = problem.material.youngs_modulus, problem.material.poisson_ratio
    to_si = problem.length_to_si
    tag = "" if field_kind == "stress" else " (axis-aligned)"

    t0 = time.perf_counter()
    if field_kind == "stress":
        if frame_field is None:
            step("frame field: Algorithm 1 (paper 004 §4.2)")
            frame_field = fit_frame_field(points_mesh, tets, stress, rounds=opts.frame_rounds, progress=step)
        frames = frame_field.frames
    else:
        frame_field = None
        frames = np.broadcast_to(np.eye(3), (len(tets), 3, 3)).copy()
    timings["frames"] = time.perf_counter() - t0

    step(f"parametrization{tag}: eq. 11, beta {opts.regularity:g}, rho {opts.resolution:g}")
    t0 = time.perf_counter()
    param = fit_parametrization(points_mesh, tets, frames, regularity=opts.regularity,
                                resolution=opts.resolution, solver=problem.solver)
    timings["tex"] = time.perf_counter() - t0

    cell = cell_size(points_mesh, opts.resolution) * to_si
    min_r = opts.min_radius * to_si if opts.min_radius is not None else DEFAULT_MIN_RADIUS_M
    per_cell = MAX_RADIUS_PER_CELL_STRESS if sizing == "stress" else MAX_RADIUS_PER_CELL
    max_r = opts.max_radius * to_si if opts.max_radius is not None else max(per_cell * cell, min_r)
    fixed_radius = opts.radius * to_si if opts.radius is not None and field_kind == opts.field else None

    step(f"truss extraction{tag}: {opts.phase_search} lattice phase(s)")
    t0 = time.perf_counter()
    phases: list[_Phase | None] = []
    failure: UnsolvableError | None = None
    for shift in lattice_shifts(opts.phase_search):
        try:
            phases.append(_phase(problem, model, points_mesh, tets, param.phi, shift, opts, budget, fixed_radius,
                                 min_r))
        except UnsolvableError as e:
            phases.append(None)
            failure = failure or e
    found = [ph for ph in phases if ph is not None]
    if not found:
        raise failure
    best = min(found, key=lambda ph: ph.compliance_at_budget)
    graph, edges, family, fixed, loads, fm = (best.graph, best.edges, best.family, best.fixed, best.loads,
                                              best.frame)
    timings["extract"] = time.perf_counter() - t0
    if not tag:
        notes.extend(best.notes)                                       # the chosen phase's notes
    t0 = time.perf_counter()
    nodes = graph.nodes * to_si
    r0 = best.radius
    if fixed_radius is not None:
        budget = member_volume(fm.lengths, np.full(len(edges), fixed_radius))
    if r0 < min_r and not tag:
        notes.append(f"the uniform radius of the volume budget, {r0 / to_si:.3g} {problem.units}, is below "
                     f"min_radius; lower the resolution or raise volume_fraction to print it")
    step(f"frame model{tag}: {len(nodes)} nodes, {len(edges)} members, radius {r0 / to_si:.3g} {problem.units}")
    uniform = best.solution
    sized = uniform
    try:
        if sizing == "stress":
            limit = stress_limit(problem, opts.max_stress, opts.safety_factor)
            step(f"sizing{tag}: least radii at {fmt_stress(limit)}, buckling safety {opts.safety_factor:g}"
                 + (f", {len(best.cases)} load cases" if len(best.cases) > 1 else ""))
            sized = size_for_stress(nodes, edges, fixed, loads, E, nu, limit, min_r, max_r,
                                    iterations=SIZING_ITERATIONS, solver=problem.solver, units=problem.units,
                                    buckling_safety=opts.safety_factor)
        elif sizing == "compliance":
            step(f"sizing{tag}: minimum compliance at {fmt_volume(budget, problem.units)}")
            sized = size_for_compliance(nodes, edges, fixed, loads, E, nu, budget, min_r, max(max_r, r0),
                                        iterations=SIZING_ITERATIONS, solver=problem.solver, units=problem.units)
    except UnsolvableError as e:
        if not tag:
            raise UnsolvableError(f"{problem.path.name}: optimize.sizing: {e}") from None
        notes.append(f"baseline{tag}: {sizing} sizing failed ({e}); only its uniform design is compared")
    timings["sizing"] = time.perf_counter() - t0
    counts = {"nodes": len(np.unique(edges)), "members": len(edges),
              "members_per_family": {name: int(np.count_nonzero(family == k))
                                     for k, name in enumerate(("phi1", "phi2", "phi3", "boundary"))},
              "members_extracted": len(graph.edges), "bad_tet_curves": int(graph.stats.get("bad_tet_curves", 0))}
    stats = {"counts": counts, "cell_size": cell, "min_radius": min_r, "max_radius": max_r,
             "parametrization_residual": param.residual,
             "lattice_phase": {"shift": [float(v) for v in best.shift], "tried": len(phases),
                               "compliance_at_budget": [None if ph is None else ph.compliance_at_budget
                                                        for ph in phases],
                               "spread": max(ph.compliance_at_budget for ph in found) / best.compliance_at_budget},
             "fixed_nodes": int(np.count_nonzero(fixed[:, :3].any(axis=1))),
             "loaded_nodes": int(np.count_nonzero(np.any(loads != 0, axis=(0, 2))))}
    return TrussLayout(field_kind, frames, frame_field, param, graph, edges, family, fixed, loads[0], budget,
                       uniform, sized, timings, stats, case_loads=loads, cases=best.cases)


def _radius_stats(radii: np.ndarray) -> dict:
    return {"min": float(radii.min()), "max": float(radii.max()), "mean": float(radii.mean()),
            "median": float(np.median(radii))}


def _response(s: SizingResult) -> dict:
    return {"compliance": s.compliance, "max_stress": s.max_stress, "volume": s.volume,
            "radius": _radius_stats(s.radii), "converged": bool(s.converged), "iterations": len(s.history)}


def layout_summary(layout: TrussLayout) -> dict:
    """The result.json entry of one layout (SI)."""
    out = dict(layout.stats)
    out["field"] = layout.field
    out["uniform"] = _response(layout.uniform)
    out["sized"] = _response(layout.sized)
    return out


# ----------------------------------------------------------------------------------------------
# the method
# ----------------------------------------------------------------------------------------------

def optimize(problem, progress=None) -> TrussResult:
    """Stress-aligned volumetric truss of a closed solid, sized on its frame model (paper 004).

    Raises InputError (exit 2) for a shell problem, an open surface without ``repair``, bad
    options; UnsolvableError (exit 3) when the truss does not reach the supports and loads, or a
    stress limit that no radius up to ``max_radius`` meets.
    """
    step = progress or (lambda msg: None)
    t_start = time.perf_counter()
    file = problem.path.name
    if problem.kind != "solid":
        raise InputError(f"{file}: optimize.method: 'truss' fills a closed solid; set geometry.kind = \"solid\"")
    opts = method_options(problem, TrussOptions)
    sizing = resolved_sizing(problem, opts)
    if sizing == "stress":
        stress_limit(problem, opts.max_stress, opts.safety_factor)          # fail early without a limit
    notes: list[str] = []
    timings: dict = {}

    # --- Sim --------------------------------------------------------------------------------
    t0 = time.perf_counter()
    step("tetrahedralizing the solid")
    points_mesh, tets, repair_summary = truss_tet_mesh(problem, opts)
    if problem.order != 1:
        notes.append("the truss method analyses P1 tets (one stress per tet, paper 004 §4.1); analysis.order ignored")
    model = solid_model(points_mesh, tets, problem.length_to_si, order=1)
    model.repair_summary = repair_summary
    tets = model.elements
    timings["mesh"] = time.perf_counter() - t0
    step(f"linear elasticity: {len(tets)} tets, {model.ndof} DOFs")
    t1 = time.perf_counter()
    analysis = analyze_model(problem, model, progress=step)
    stress = tet_stress(problem, model, analysis)
    timings["analysis"] = time.perf_counter() - t1
    timings["sim"] = time.perf_counter() - t0
    solid_volume = analysis.metrics["volume"]
    budget = opts.volume_fraction * solid_volume

    # --- the truss --------------------------------------------------------------------------
    truss = build_layout(problem, model, points_mesh, tets, stress, opts, opts.field, budget, notes, step,
                         sizing=sizing)
    for k in ("frames", "tex", "extract", "sizing"):
        timings[k] = truss.timings[k]
    volumes = tet_fem.tet_volumes(model.points, tets)

    # --- geometry -----------------------------------------------------------------------------
    t0 = time.perf_counter()
    to_si = problem.length_to_si
    Vs, Fs, printed_volume = printed_truss(problem, opts, model, truss, notes, step)
    timings["geometry"] = time.perf_counter() - t0

    # --- axis-aligned baseline at equal volume ---------------------------------------------------
    axis = None
    if opts.baseline and opts.field == "stress":
        t0 = time.perf_counter()
        step("baseline: the axis-aligned lattice at equal volume")
        axis = build_layout(problem, model, points_mesh, tets, stress, opts, "axis", truss.uniform.volume,
                            notes, step, sizing=sizing)
        timings["baseline"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start

    # --- method entry -----------------------------------------------------------------------
    s = truss.sized
    method = {
        "name": "truss",
        "field": opts.field, "sizing": sizing, "resolution": opts.resolution, "regularity": opts.regularity,
        "volume_fraction": opts.volume_fraction, "volume_budget": truss.budget, "solid_volume": solid_volume,
        "counts": truss.stats["counts"],
        "lattice_phase": truss.stats["lattice_phase"],
        "radius": _radius_stats(s.radii),
        "volume": s.volume, "printed_volume": printed_volume,
        "volume_over_solid": s.volume / solid_volume,
        "frame_compliance": s.compliance, "frame_max_stress": s.max_stress,
        "frame_uniform": _response(truss.uniform),
        "frame_sized": _response(s),
        "frame_alignment_deg": (frame_alignment_deg(truss.frames, stress, volumes)
                                if opts.field == "stress" else None),
        "parametrization_alignment_deg": gradient_alignment_deg(points_mesh, tets, truss.param.phi, truss.frames,
                                                                volumes),
        "parametrization_residual": truss.param.residual,
        "members_outside": members_outside(points_mesh, tets, model.surface, truss.graph.nodes, truss.edges,
                                           s.radii / to_si),
        "member_alignment": member_stress_alignment(truss.graph.nodes, truss.edges, truss.edge_family,
                                                    s.axial_forces, points_mesh, tets, stress, truss.frames),
        **_integrability(points_mesh, tets, stress, truss.frames, volumes, truss.stats["cell_size"] / to_si,
                         opts.field),
        "fixed_nodes": truss.stats["fixed_nodes"], "loaded_nodes": truss.stats["loaded_nodes"],
        "cell_size": truss.stats["cell_size"], "min_radius": truss.stats["min_radius"],
        "max_radius": truss.stats["max_radius"],
        "tets": len(tets), "vertices": len(points_mesh),
        "solid_compliance": analysis.metrics["compliance"],
    }
    if len(truss.cases) > 1:
        method["load_cases"] = {name: {"frame_compliance": float(c), "frame_max_stress": float(m)}
                                for name, c, m in zip(truss.cases, s.case_compliance, s.case_max_stress)}
    if sizing == "stress":
        limit = stress_limit(problem, opts.max_stress, opts.safety_factor)
        fm = FrameAnalysis(truss.graph.nodes * to_si, truss.edges, problem.material.youngs_modulus,
                           problem.material.poisson_ratio)
        r_eq = np.full(len(truss.edges), uniform_radius_for_volume(fm.lengths, s.volume))
        sol = frame_response(fm, r_eq, truss.fixed, truss.case_loads, problem.solver)
        method["stress_limit"] = limit
        method["safety_factor"] = opts.safety_factor
        method["frame_stress_over_limit"] = s.max_stress / limit
        method["buckling"] = {"safety_factor": opts.safety_factor, "length_factor": BUCKLING_LENGTH_FACTOR,
                              "min_factor": s.min_buckling_factor,
                              "compressed_members": int(np.count_nonzero(np.isfinite(s.buckling_factor))),
                              "governed_members": int(np.count_nonzero(
                                  s.buckling_factor <= opts.safety_factor * (1 + 1e-6)))}
        method["uniform_at_sized_volume"] = {"compliance": sol.compliance, "max_stress": sol.max_stress,
                                             "radius": float(r_eq[0])}
    if truss.frame_field is not None:
        ff = truss.frame_field
        method["frame_field"] = {"rounds": int(ff.rounds), "iterations": int(ff.iterations),
                                 "data_energy": float(ff.data_energy[-1])}
    if axis is not None:
        au, tu = axis.uniform, truss.uniform
        method["axis_baseline"] = {
            "kind": "axis-lattice", **layout_summary(axis),
            "frame_compliance": au.compliance, "frame_max_stress": au.max_stress, "volume": au.volume,
            "compliance_ratio": au.compliance / tu.compliance,
            "max_stress_ratio": au.max_stress / tu.max_stress if tu.max_stress > 0 else None,
            "member_alignment": member_stress_alignment(axis.graph.nodes, axis.edges, axis.edge_family,
                                                        axis.sized.axial_forces, points_mesh, tets, stress,
                                                        axis.frames),
        }
        if opts.sizing == "compliance":
            method["axis_baseline"]["sized_compliance_ratio"] = axis.sized.compliance / s.compliance
    return TrussResult(model, analysis, stress, opts, truss, axis, Vs, Fs, method, timings,
                       notes + list(analysis.notes))


#: Points along each member where ``members_outside`` measures its distance outside the solid.
OUTSIDE_SAMPLES = 17


def members_outside(points, tets, surface, nodes, edges, radii) -> dict:
    """result.json's ``members_outside`` (issue 26 item 5): the largest distance of a member's axis
    outside the design solid over its radius, at ``OUTSIDE_SAMPLES`` points per member, where
    (mesh units, as ``nodes``) and how many members exceed ``MAX_OUTSIDE_OVER_RADIUS``."""
    a, b = nodes[edges[:, 0]], nodes[edges[:, 1]]
    t = np.linspace(0.0, 1.0, OUTSIDE_SAMPLES)
    X = (a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]).reshape(-1, 3)
    band = 4.0 * MAX_OUTSIDE_OVER_RADIUS * float(np.max(radii, initial=0.0)) or 1.0
    d = outside_distance(points, tets, TriangleGrid(points, surface, band), X).reshape(len(edges), -1)
    ratio = d.max(axis=1) / np.maximum(radii, 1e-300)
    worst = int(np.argmax(ratio)) if len(ratio) else 0
    return {"max_over_radius": float(ratio.max(initial=0.0)),
            "at": (X.reshape(len(edges), -1, 3)[worst, int(np.argmax(d[worst]))].tolist()
                   if len(ratio) and ratio[worst] > 0 else None),
            "members_over": int(np.count_nonzero(ratio > MAX_OUTSIDE_OVER_RADIUS)),
            "limit_over_radius": MAX_OUTSIDE_OVER_RADIUS}


def _integrability(points, tets, stress, frames, volumes, cell, field) -> dict:
    """result.json's ``frame_integrability`` and ``stress_integrability`` (issue 26 item 6): per
    family, |r . curl r| x the cell size (mesh units, as ``points``) of the fitted frames and of the principal stress directions
    matched to them (where defined); None for the axis field."""
    if field != "stress":
        return {"frame_integrability": None, "stress_integrability": None}
    Q, defined = matched_principal_directions(stress, frames)
    return {"frame_integrability": frame_integrability(points, tets, frames, volumes, cell),
            "stress_integrability": frame_integrability(points, tets, Q, volumes, cell, mask=defined)}


def printed_truss(problem, opts: TrussOptions, model: Model, truss: TrussLayout, notes: list, step
                  ) -> tuple[np.ndarray, np.ndarray, float]:
    """The printable truss of the sized ``truss``: the union of its tubes and node spheres (with
    the skin), as an STL stores it (``geometry.printability.float32_printable``); ``V`` (mesh units), ``F`` and its volume (m^3)."""
    step("geometry: union of member tubes and node spheres")
    to_si = problem.length_to_si
    Vs, Fs = truss_solid(truss.graph.nodes, truss.edges, truss.sized.radii / to_si, segments=opts.segments)
    if opts.skin is not None:
        step(f"geometry: skin of {opts.skin:g} {problem.units}")
        Vk, Fk = skin_solid(model.domain.V, model.surface, opts.skin)
        Vs, Fs = shell_union(Vs, Fs, Vk, Fk)
        notes.append("the skin is not in the frame model: the frame figures are the truss's alone; "
                     "printed_volume includes the skin")
    Vs, Fs, _ = float32_printable(Vs, Fs)
    return Vs, Fs, (signed_volume(Vs, Fs) * to_si**3 if len(Fs) else 0.0)


def resize_for_factors(problem, res: TrussResult, stress_factor: np.ndarray, progress=None) -> TrussResult:
    """The stress-sized truss of ``res`` sized again with member ``i``'s frame stress multiplied by
    ``stress_factor[i]`` (>= 1: the solid check measured that much more near it, issue 22's
    correction loop), from its current radii; the layout, its supports and loads and the axis
    baseline stay. Returns a new :class:`TrussResult` (geometry rebuilt); UnsolvableError (exit
    3) when a member at ``max_radius`` cannot meet its corrected limit."""
    step = progress or (lambda msg: None)
    opts, truss = res.options, res.truss
    to_si = problem.length_to_si
    limit = stress_limit(problem, opts.max_stress, opts.safety_factor)
    factor = np.maximum(np.asarray(stress_factor, dtype=np.float64), 1.0)
    t0 = time.perf_counter()
    step(f"sizing again: {int((factor > 1).sum())} members with their frame stress scaled by up to {factor.max():.3f}")
    E, nu = problem.material.youngs_modulus, problem.material.poisson_ratio
    sized = size_for_stress(truss.graph.nodes * to_si, truss.edges, truss.fixed, truss.case_loads, E, nu,
                            limit / factor, truss.stats["min_radius"], truss.stats["max_radius"],
                            iterations=SIZING_ITERATIONS, initial_radii=truss.sized.radii, solver=problem.solver,
                            units=problem.units, buckling_safety=opts.safety_factor)
    return _with_sizing(problem, res, sized, factor, time.perf_counter() - t0, step)


def thicken_members(problem, res: TrussResult, growth: np.ndarray, stress_factor: np.ndarray,
                    progress=None) -> TrussResult:
    """The truss of ``res`` with member ``i``'s radius multiplied by ``growth[i]`` (>= 1, within
    ``max_radius``), not sized again: issue 22's repair round, material added only where the solid
    check measured too much (the frame is solved at the new radii for its figures);
    ``stress_factor`` (e,) is recorded as the design's factors for later rounds."""
    step = progress or (lambda msg: None)
    truss = res.truss
    t0 = time.perf_counter()
    grow = np.maximum(np.asarray(growth, dtype=np.float64), 1.0)
    step(f"repair: {int((grow > 1).sum())} members thickened by up to {grow.max():.3f} in radius")
    radii = np.minimum(truss.sized.radii * grow, truss.stats["max_radius"])
    E, nu = problem.material.youngs_modulus, problem.material.poisson_ratio
    fm = FrameAnalysis(truss.graph.nodes * problem.length_to_si, truss.edges, E, nu, problem.units)
    sized = frame_response(fm, radii, truss.fixed, truss.case_loads, problem.solver)
    sized = replace(sized, history=list(truss.sized.history))
    return _with_sizing(problem, res, sized, np.maximum(np.asarray(stress_factor, dtype=np.float64), 1.0),
                        time.perf_counter() - t0, step)


def _with_sizing(problem, res: TrussResult, sized, factor: np.ndarray, seconds: float, step) -> TrussResult:
    """``res`` with the members of ``sized`` (a SizingResult) under the stress factors ``factor``:
    geometry rebuilt, the method's radius, volume, frame and buckling figures updated."""
    opts, truss = res.options, res.truss
    limit = stress_limit(problem, opts.max_stress, opts.safety_factor)
    new_truss = replace(truss, sized=sized, timings={**truss.timings, "sizing": seconds})
    notes = list(res.notes)
    t0 = time.perf_counter()
    Vs, Fs, printed_volume = printed_truss(problem, opts, res.model, new_truss, notes, step)
    method = dict(res.method)
    method.update({"radius": _radius_stats(sized.radii), "volume": sized.volume, "printed_volume": printed_volume,
                   "volume_over_solid": sized.volume / method["solid_volume"],
                   "frame_compliance": sized.compliance, "frame_max_stress": sized.max_stress,
                   "frame_sized": _response(sized),
                   "frame_stress_over_limit": float(np.max(sized.stresses * factor) / limit),
                   "stress_factor_max": float(factor.max()), "stress_factor_members": int((factor > 1).sum())})
    method["buckling"] = dict(method["buckling"], min_factor=sized.min_buckling_factor,
                              governed_members=int(np.count_nonzero(
                                  sized.buckling_factor <= opts.safety_factor * (1 + 1e-6))))
    timings = dict(res.timings, sizing=seconds, geometry=time.perf_counter() - t0)
    return replace(res, truss=new_truss, solid_vertices=Vs, solid_faces=Fs, method=method, timings=timings,
                   notes=notes, stress_factor=factor)


def frame_metrics(problem, layout: TrussLayout, printed_volume: float) -> dict:
    """A result.json metrics dict of the frame model (SI): compliance f.u, the largest nodal
    displacement, the largest member stress (in the max_von_mises slot: for the frame it is the
    largest normal stress |N|/A + M r/I), the printed volume and its mass."""
    s = layout.sized
    ys = problem.material.yield_strength
    return {"compliance": s.compliance,
            "max_displacement": float(np.linalg.norm(s.case_displacements[..., :3], axis=-1).max(initial=0.0)),
            "max_von_mises": s.max_stress, "volume": printed_volume,
            "mass": printed_volume * problem.material.density,
            "safety_factor": float(ys / s.max_stress) if ys is not None and s.max_stress > 0 else None}
