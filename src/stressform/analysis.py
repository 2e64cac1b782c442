"""Static linear analysis of a validated problem: mesh -> model -> K u = f -> stresses and metrics.

Layer: between ``linalg`` and ``fields`` (it combines geometry, fem and linalg; docs/architecture.md).
Everything here is SI: the mesh's coordinates are scaled by ``scale`` and converted from ``units``
once, when the model is built. Selectors are evaluated on the mesh-unit coordinates they were
written for.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .errors import InputError, UnsolvableError
from .fem import shell as shell_fem
from .fem.frame import FrameModel, FrameSolution, check_frame
from .fem import tet as tet_fem
from .fem.stress import principal_stresses, von_mises
from .geometry.mesh_io import check_unit, read_mesh
from .geometry.repair import outlying_vertices, repair_mesh
from .geometry.selectors import SelectionDomain, SelectionError, select_in
from .geometry.topology import face_areas, face_normals, face_to_vertex_average
from .linalg import check_supported, rigid_body_modes, solve
from .linalg.solvers import make_solver
from .problem import Problem, plausible
from .regular_stress import default_zone_radius, regular_maximum, singular_sources

log = logging.getLogger(__name__)

# A point load on a solid is spread over the boundary faces within this radius of its point when the
# problem gives no wall thickness: a true point load has unbounded stress (DESIGN.md). Fraction of
# the bounding-box diagonal.
SOLID_POINT_LOAD_RADIUS_FRACTION = 0.02

# A load whose total is below this fraction of the sum of its nodal magnitudes is self-balanced
# (a pressure vessel, an open tube under internal pressure): its total is not rescaled.
SELF_BALANCED_RTOL = 1e-6

# Mid-edge node k of a VTK tetra10 lies on the edge between corners TET10_EDGES[k - 4].
TET10_EDGES = np.array([[0, 1], [1, 2], [0, 2], [0, 3], [1, 3], [2, 3]])

# The two faces of a shell, whose von Mises stresses are the cell fields von_mises_<side> (so they
# cannot also be load-case names when several cases add von_mises_<case> fields).
SHELL_SIDES = ("top", "bottom")


@dataclass
class Model:
    """A discretized structure in SI units.

    kind : "shell" (triangles, 6 DOFs per node) or "solid" (tetrahedra, 3 DOFs per node).
    points : (n, 3) float64, metres.  elements : (m, 3) triangles or (m, 4|10) tetrahedra.
    thickness : (m,) metres per triangle (shells) or None.
    surface : (k, 3) corner triangles that selectors see (the shell itself, or a solid's boundary).
    surface_full : (k, 3|6) the same faces with all their nodes (6-node for tetra10) for loads.
    domain : the SelectionDomain in mesh units (vertex ids = node ids of ``points``).
    """

    kind: str
    points: np.ndarray
    elements: np.ndarray
    thickness: np.ndarray | None
    surface: np.ndarray
    surface_full: np.ndarray
    domain: SelectionDomain
    midside_edges: np.ndarray | None = None  # (n_mid, 2) corner nodes of mid-edge nodes, tetra10
    midside_nodes: np.ndarray | None = None  # (n_mid,) their node ids
    repair_summary: str = ""
    timings: dict = field(default_factory=dict)
    thin_walled: bool = False  # a solid wall (extruded shell): sparse factors fill like a surface

    @property
    def dofs_per_node(self) -> int:
        return 6 if self.kind == "shell" else 3

    @property
    def order(self) -> int:
        return 2 if self.elements.shape[1] == 10 else 1

    @property
    def ndof(self) -> int:
        return self.points.shape[0] * self.dofs_per_node

    def expand_vertex_mask(self, vmask: np.ndarray) -> np.ndarray:
        """Extend a corner-vertex mask to mid-edge nodes whose two corners are both selected."""
        if self.midside_nodes is None:
            return vmask
        out = vmask.copy()
        out[self.midside_nodes] = vmask[self.midside_edges].all(axis=1)
        return out


def shell_model(V_mesh: np.ndarray, F: np.ndarray, thickness_mesh, to_si: float,
                face_groups=None, group_names=()) -> Model:
    """Shell model from a mid-surface in mesh units; ``thickness_mesh`` scalar or (m,)."""
    t = np.broadcast_to(np.asarray(thickness_mesh, dtype=float) * to_si, (len(F),)).copy()
    dom = SelectionDomain(V_mesh, F, face_groups=face_groups, group_names=tuple(group_names))
    return Model("shell", V_mesh * to_si, F, t, F, F, dom)


def solid_model(points_mesh: np.ndarray, tets: np.ndarray, to_si: float, order: int = 1,
                source_domain: SelectionDomain | None = None, source: np.ndarray | None = None) -> Model:
    """Solid model from tetrahedra in mesh units; ``order`` 2 adds mid-edge nodes (P2).

    ``source_domain`` and ``source (n,)`` make selectors act through the mid-surface a solid was
    extruded from (see SelectionDomain).
    """
    tets = tets[:, :4]
    vol = tet_fem.tet_volumes(points_mesh, tets)
    if np.any(vol <= 0):
        neg = vol < 0
        tets = tets.copy()
        tets[neg] = tets[neg][:, [0, 2, 1, 3]]
        if np.any(np.abs(vol) <= 1e-300):
            raise InputError(f"the tetrahedral mesh has {int((np.abs(vol) <= 1e-300).sum())} zero-volume tetrahedra")
    points, elements = points_mesh, tets
    mid_edges = mid_nodes = None
    if order == 2:
        points, elements = tet_fem.p2_tets(points_mesh, tets)
        mid = elements[:, 4:].ravel()
        ends = elements[:, TET10_EDGES].reshape(-1, 2)
        mid_nodes, first = np.unique(mid, return_index=True)
        mid_edges = ends[first]
    faces_full, _ = tet_fem.boundary_faces(elements)
    surface = faces_full[:, :3]
    n_corner = len(points_mesh)
    cand = np.zeros(n_corner, dtype=bool)
    cand[surface.ravel()] = True
    dom = SelectionDomain(points_mesh, surface, candidates=cand, source_domain=source_domain, source=source)
    model = Model("solid", points * to_si, elements, None, surface, faces_full, dom,
                  midside_edges=mid_edges, midside_nodes=mid_nodes)
    return model


def build_model(problem: Problem) -> Model:
    """Read, scale, repair and discretize the problem's mesh."""
    t0 = time.perf_counter()
    mesh = read_mesh(problem.mesh_path)
    check_unit(mesh, problem.units, problem.scale)
    with np.errstate(over="ignore"):
        V = mesh.vertices * problem.scale
    check_outlying_vertices(problem, mesh, V)
    check_plausible_mesh(problem, V, size_only=True)     # before repair works on the coordinates
    file = problem.path.name
    if problem.kind == "shell":
        if mesh.faces is None or len(mesh.faces) == 0:
            raise InputError(f"{file}: geometry.mesh: '{mesh.source.name}' has no surface triangles")
        try:
            V2, F2, report = repair_mesh(V, mesh.faces, kind="shell", split_non_manifold=problem.repair,
                                         fill=False, units=problem.units, drop_loose=problem.repair,
                                         drop_overlaps=problem.repair)
        except InputError as e:
            raise InputError(f"{file}: geometry.mesh '{mesh.source.name}': {e}") from None
        groups = None
        if mesh.face_groups is not None:                 # a shell's faces all come from the file
            groups = np.asarray(mesh.face_groups)[report.face_origin]
        model = shell_model(V2, F2, problem.thickness, problem.length_to_si, groups, mesh.group_names)
        model.repair_summary = report.summary()
    else:
        tets = mesh.tets
        if tets is None:
            V, tets = _tetrahedralize_surface(problem, mesh, V)
        model = solid_model(V, tets, problem.length_to_si, order=problem.order)
    check_plausible_mesh(problem, model.domain.V)        # after the mesh's own errors
    model.timings["mesh"] = time.perf_counter() - t0
    return model


def check_outlying_vertices(problem: Problem, mesh, V_mesh: np.ndarray) -> None:
    """InputError naming a stray vertex of the mesh file (``geometry.repair.outlying_vertices``:
    used by no face with area, or by none at all, and farther than the part's size from it),
    before it sets the part's size and tolerances."""
    cells = mesh.tets if mesh.tets is not None else mesh.faces
    if cells is None or len(cells) == 0:
        return
    far, dist, size = outlying_vertices(V_mesh, cells)
    if not len(far):
        return
    i, u = int(far[np.argmax(dist)]), problem.units
    used = np.isin(far, np.asarray(cells).ravel())
    how = "only by degenerate faces (zero area or a repeated vertex)" if used[np.argmax(dist)] else "by no face"
    more = f" ({len(far)} such vertices)" if len(far) > 1 else ""
    raise InputError(f"{problem.path.name}: geometry.mesh '{mesh.source.name}': vertex {i} (counting from 0) at "
                     f"[{', '.join(f'{x:.4g}' for x in V_mesh[i])}] {u} is an outlying vertex{more}: used "
                     f"{how} and {dist.max():.4g} {u} away from the rest of the mesh (whose size is {size:.4g} "
                     f"{u}); remove it from the file")


def check_plausible_mesh(problem: Problem, V_mesh: np.ndarray, size_only: bool = False) -> None:
    """InputError unless the values that need the mesh lie in their ``problem.PLAUSIBLE`` ranges:
    the part's size (bounding-box diagonal of ``V_mesh`` (n, 3), mesh units after ``scale``, in
    metres), a shell's thickness relative to that size, and every probe within one diagonal of the
    part's bounding box (a probe is snapped to the nearest node: farther away it names no point of
    the part). ``size_only``: the part's size alone (before repair works on the coordinates). The
    values known without the mesh are checked when the problem is loaded."""
    file = problem.path.name
    units = problem.units
    lo, hi = V_mesh.min(axis=0), V_mesh.max(axis=0)
    with np.errstate(over="ignore", invalid="ignore"):
        diag = float(np.linalg.norm(hi - lo))
    scaled = f" (after geometry.scale = {problem.scale:g})" if problem.scale != 1 else ""
    plausible(diag * problem.length_to_si, "part size", f"{file}: geometry.mesh",
              f"the part's size {diag * problem.length_to_si:.4g} m (bounding-box diagonal {diag:.4g} {units}"
              f"{scaled})")
    if size_only:
        return
    if problem.thickness is not None:
        plausible(problem.thickness / diag, "thickness", f"{file}: geometry.thickness",
                  f"{problem.thickness:.4g} {units}, {problem.thickness / diag:.3g} x the part's size "
                  f"({diag:.4g} {units}),")
    for i, probe in enumerate(problem.probes):
        outside = float(np.linalg.norm(np.maximum(lo - probe.point, 0) + np.maximum(np.asarray(probe.point) - hi, 0)))
        if outside > diag:
            raise InputError(f"{file}: probes[{i}].point: {list(probe.point)} lies {outside:.4g} {units} outside the "
                             f"part's bounding box, more than its diagonal ({diag:.4g} {units}); give a point on "
                             f"the part (in {units}{scaled})")


# Target tet edge length of an analysed closed surface: its measured wall thickness, but no coarser
# than this fraction of the bounding-box diagonal (chunky parts still get ~20 elements across).
SURFACE_TET_EDGE_FRACTION = 0.05


def _tetrahedralize_surface(problem: Problem, mesh, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tetrahedra of a closed surface solid (mesh units): repaired, then fTetWild with an edge
    length from the measured wall thickness."""
    from .geometry.tetrahedralize import measured_wall_thickness, tetrahedralize

    file = problem.path.name
    try:
        Vr, Fr, _ = repair_mesh(V, mesh.faces, kind="solid", split_non_manifold=problem.repair,
                                fill=problem.repair, units=problem.units, drop_loose=problem.repair)
        diag = float(np.linalg.norm(Vr.max(axis=0) - Vr.min(axis=0)))
        edge = min(measured_wall_thickness(Vr, Fr), SURFACE_TET_EDGE_FRACTION * diag)
        return tetrahedralize(Vr, Fr, edge)
    except InputError as e:
        raise InputError(f"{file}: geometry.mesh '{mesh.source.name}': {e}") from None


# ----------------------------------------------------------------------------------------------
# Supports and loads
# ----------------------------------------------------------------------------------------------

def _select(problem: Problem, model: Model, sel, where: str):
    return select_in(problem, sel, model.domain, where)


def support_dofs(problem: Problem, model: Model) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Constrained-DOF mask (ndof,) and, per support, the DOF ids it owns (first support wins)."""
    dpn = model.dofs_per_node
    constrained = np.zeros(model.ndof, dtype=bool)
    owned: dict[str, np.ndarray] = {}
    n_corner = len(model.domain.V)
    for i, s in enumerate(problem.supports):
        vmask = _select(problem, model, s.selector, f"supports[{i}] '{s.name}'").vertices
        full = np.zeros(len(model.points), dtype=bool)
        full[:n_corner] = vmask
        full = model.expand_vertex_mask(full)
        comps = [d for d in s.dofs if d < dpn]
        nodes = np.flatnonzero(full)
        dofs = (nodes[:, None] * dpn + np.asarray(comps)[None, :]).ravel()
        dofs = dofs[~constrained[dofs]]
        constrained[dofs] = True
        owned[s.name] = dofs
    return constrained, owned


def _face_load(nodal: np.ndarray, faces_full: np.ndarray, traction: np.ndarray, points: np.ndarray,
               dpn: int) -> None:
    """Add consistent nodal forces of a uniform traction per face (k,3) [Pa] into ``nodal``."""
    f3 = tet_fem.surface_traction_load(points, faces_full, traction)
    nodal.reshape(-1, dpn)[:, :3] += f3.reshape(-1, 3)


def load_vectors(problem: Problem, model: Model, notes: list[str], face_side: np.ndarray | None = None,
                 totals: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """Global load vector (ndof,) of each load, by name, in N (translations only).

    ``face_side`` and ``totals`` serve the solid check of a shell problem (verify): with
    ``face_side (k,) bool`` a traction or pressure acts only on the solid's boundary faces on the
    side the mid-surface's normals point to (the shell's load acts on one face of the wall, not on
    both), and ``totals[name] (3,)`` rescales that load to the total it had on the mid-surface, so
    loads keep their total.
    """
    dpn = model.dofs_per_node
    P = model.points
    areas = face_areas(P, model.surface)
    normals = face_normals(P, model.surface)
    n_corner = len(model.domain.V)
    out: dict[str, np.ndarray] = {}
    for i, ld in enumerate(problem.loads):
        f = np.zeros(model.ndof)
        out[ld.name] = f
        where = f"loads[{i}] '{ld.name}'"
        if ld.kind == "gravity":
            g = np.asarray(ld.value, float)
            rho = problem.material.density
            if model.kind == "shell":
                fm = _select(problem, model, ld.selector, where).faces
                tr = np.zeros((len(model.surface), 3))
                tr[fm] = rho * model.thickness[fm, None] * g  # weight per unit area of mid-surface
                _face_load(f, model.surface_full, tr, P, dpn)
            else:
                if ld.selector.kind != "all":
                    raise InputError(f"{problem.path.name}: {where}.select: gravity on a solid acts on the "
                                     "whole body; use select = \"all\"")
                f.reshape(-1, 3)[:] += tet_fem.body_force_load(P, model.elements, rho * g).reshape(-1, 3)
            continue
        sel = _select(problem, model, ld.selector, where)
        fm = sel.faces
        if ld.kind == "force":
            total = np.asarray(ld.value, float)
            if model.kind == "solid" and not fm.any():
                # point-like selection on a solid: spread over nearby boundary faces (DESIGN.md)
                radius_mesh = (problem.thickness if problem.thickness is not None
                               else SOLID_POINT_LOAD_RADIUS_FRACTION * model.domain.diagonal)
                centre = model.domain.V[sel.vertices].mean(axis=0)
                cent = model.domain.V[model.surface].mean(axis=1)
                dist = np.linalg.norm(cent - centre, axis=1)
                fm = dist <= radius_mesh
                if not fm.any():
                    fm = dist == dist.min()
                notes.append(f"load '{ld.name}': point force spread over {int(fm.sum())} boundary faces "
                             f"within {radius_mesh:.4g} {problem.units} of its point")
            if fm.any():
                tr = np.zeros((len(model.surface), 3))
                tr[fm] = total / areas[fm].sum()
                _face_load(f, model.surface_full, tr, P, dpn)
            else:
                nodes = np.flatnonzero(sel.vertices[:n_corner])
                f.reshape(-1, dpn)[nodes, :3] += total / len(nodes)
            continue
        if face_side is not None:
            fm = fm & face_side
        if not fm.any():
            raise SelectionError(f"{problem.path.name}: {where}.select: {ld.selector.text} selects no face; "
                                 f"a {ld.kind} acts on faces (use a force for points)")
        tr = np.zeros((len(model.surface), 3))
        if ld.kind == "traction":
            tr[fm] = np.asarray(ld.value, float)
        else:  # pressure: traction -p n
            tr[fm] = -float(ld.value) * normals[fm]
        _face_load(f, model.surface_full, tr, P, dpn)
        if totals is not None and ld.name in totals:
            _rescale_to_total(f, dpn, totals[ld.name])
    return out


def _rescale_to_total(f: np.ndarray, dpn: int, target: np.ndarray) -> None:
    """Scale ``f`` (in place) by one factor so its total force best matches ``target`` (3,).

    The solid's loaded face has slightly more or less area than the mid-surface (by about t times
    the mean curvature); one factor keeps the directions. A self-balanced load (a closed pressure
    vessel, total ~ 0) is left as it is.
    """
    fx = f.reshape(-1, dpn)[:, :3]
    now = fx.sum(axis=0)
    magnitude = np.abs(fx).sum()
    # a self-balanced load on the mid-surface (target ~ 0) stays as it is: the solid's discretized
    # total is then round-off, and scaling to it would erase the load
    if np.linalg.norm(target) > SELF_BALANCED_RTOL * magnitude and np.linalg.norm(now) > 1e-9 * magnitude:
        fx *= float(target @ now) / float(now @ now)


def load_vector(problem: Problem, model: Model, notes: list[str], **kwargs) -> np.ndarray:
    """Global load vector (ndof,): the sum of ``load_vectors`` (all load cases together)."""
    vecs = load_vectors(problem, model, notes, **kwargs)
    return np.sum(list(vecs.values()), axis=0) if vecs else np.zeros(model.ndof)


def load_cases(problem: Problem, model: Model, notes: list[str], **kwargs) -> dict[str, np.ndarray]:
    """Global load vector (ndof,) of each load case, by case name in ``problem.load_cases`` order:
    the sum of the ``load_vectors`` of the case's loads. Keyword arguments as ``load_vectors``.
    Empty when the problem has no loads."""
    return _cases_of(problem, load_vectors(problem, model, notes, **kwargs))


def _cases_of(problem: Problem, vecs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Load vectors by load name -> by case name (the sum of each case's loads)."""
    return {case: np.sum([vecs[ld.name] for ld in problem.loads if ld.case == case], axis=0)
            for case in problem.load_cases}


def supports_and_loads(problem: Problem, model: Model, notes: list[str], **kwargs
                       ) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``(constrained, owned, per_load, cases)``: ``support_dofs``, ``load_vectors`` (keyword
    arguments as there) and their sum per load case, checked so that every load acts on the part
    (:func:`check_loads`). Every analysis and every method's own model starts here."""
    constrained, owned = support_dofs(problem, model)
    per_load = load_vectors(problem, model, notes, **kwargs)
    cases = _cases_of(problem, per_load)
    check_loads(problem, model, per_load, cases, constrained, owned)
    return constrained, owned, per_load, cases


def _load_text(ld) -> str:
    unit = {"force": "N", "traction": "Pa", "pressure": "Pa", "gravity": "m/s^2"}[ld.kind]
    value = f"{ld.value:g}" if ld.kind == "pressure" else "[" + ", ".join(f"{v:g}" for v in ld.value) + "]"
    return f"{ld.kind} = {value} {unit}"


def check_loads(problem: Problem, model: Model, per_load: dict[str, np.ndarray], cases: dict[str, np.ndarray],
                constrained: np.ndarray, owned: dict[str, np.ndarray]) -> None:
    """InputError (exit 2) unless every load acts on the part: a problem without ``[[loads]]``; a
    load table whose load is zero in total (a zero force, traction or pressure) named with its value;
    a load that acts only on supported degrees of freedom (its work is zero and so is every result)
    named with the supports that hold its nodes; a load case whose loads cancel."""
    file = problem.path.name
    if not problem.loads:
        raise InputError(f"{file}: loads: the problem has no load (add a [[loads]] table)")
    names = {ld.name: i for i, ld in enumerate(problem.loads)}
    for ld in problem.loads:
        f, where = per_load[ld.name], f"{file}: loads[{names[ld.name]}] '{ld.name}'"
        if not np.any(f):
            raise InputError(f"{where}: zero total load ({_load_text(ld)}); give it a non-zero "
                             f"{ld.kind} or remove this [[loads]] table")
        if not np.any(f[~constrained]):
            held = [f"supports[{i}] '{s.name}'" for i, s in enumerate(problem.supports)
                    if np.any(f[owned.get(s.name, np.zeros(0, dtype=np.int64))])]
            raise InputError(f"{where}: acts only on nodes that {' and '.join(held) or 'the supports'} "
                             f"hold{'s' if len(held) == 1 else ''} in its directions, so every displacement "
                             "and stress would be zero; move the load (its select) or the support")
    for name, f in cases.items():
        if not np.any(f):
            raise InputError(f"{file}: loads: load case {name!r} has no load (its loads cancel); "
                             "give it a non-zero load or remove the case")


# ----------------------------------------------------------------------------------------------
# Solve
# ----------------------------------------------------------------------------------------------

@dataclass
class Analysis:
    """The solved state of a model, SI units. ``u (ndof,)``; stresses in Pa.

    ``cases`` holds every load case (``Problem.load_cases`` order; one entry, "default" unless the
    file names it, for a problem without ``case`` keys): per case ``"u"``, ``"f"`` (ndof,),
    ``"metrics"``, ``"reactions"``, ``"probes"``, ``"element_von_mises"`` (m,) and
    ``"vertex_von_mises"`` (n,). The top-level fields are the same with a single case. With several
    cases they are:

    - ``metrics``: the envelope -- ``max_von_mises`` and ``max_displacement`` the largest over the
      cases, ``compliance`` the sum of each case's f_c . u_c, ``volume`` and ``mass`` the part's,
      ``safety_factor`` yield strength over the envelope's ``max_von_mises``;
    - ``element_von_mises``, ``vertex_von_mises`` and every von Mises field in ``fields``
      (``von_mises``, shells' ``von_mises_top`` / ``von_mises_bottom``): the largest over the cases;
    - ``u``, ``f``, ``reactions``, ``probes`` and the other ``fields`` (displacement, rotation,
      stresses, principal directions): those of the first case, a state that really occurs (an
      envelope of vectors is not one); ``fields`` also holds ``displacement_<case>`` and
      ``von_mises_<case>`` (point) and ``von_mises_<case>`` (cell) for every case.
    """

    model: Model
    u: np.ndarray
    f: np.ndarray
    constrained: np.ndarray
    support_dofs: dict
    reactions: dict
    solver: dict
    metrics: dict
    probes: dict
    element_von_mises: np.ndarray      # (m,) shells: max of top/bottom; solids: max over qp
    vertex_von_mises: np.ndarray       # (n,)
    fields: dict                       # extra point / cell fields for the VTU
    timings: dict
    notes: list
    cases: dict = field(default_factory=dict)  # case name -> per-case results (see above)
    #: ``regular_stress.regular_maximum``'s dict (peak, regular and where, zone radius; SI).
    stress_zone: dict = field(default_factory=dict)


def stiffness(model: Model, problem: Problem) -> sp.csr_matrix:
    E, nu = problem.material.youngs_modulus, problem.material.poisson_ratio
    if model.kind == "shell":
        return shell_fem.shell_stiffness(model.points, model.elements, model.thickness, E, nu)
    return tet_fem.tet_stiffness(model.points, model.elements, E, nu)


def _checked_solution(K: sp.csr_matrix, f: np.ndarray, constrained: np.ndarray, U) -> tuple[np.ndarray, dict] | None:
    """``(U, solver report)`` if ``U`` (ndof, k) solves ``K u = f`` on the free DOFs with zero
    constrained DOFs to the solver's residual tolerance, else None."""
    from .linalg.solvers import MAX_RELATIVE_RESIDUAL

    U = np.asarray(U, dtype=np.float64).reshape(f.shape)
    free = np.flatnonzero(~constrained)
    if np.any(U[constrained]) or not np.all(np.isfinite(U)):
        return None
    R = (K @ U - f)[free]
    bnorm = np.linalg.norm(f[free], axis=0)
    residual = float(np.max(np.linalg.norm(R, axis=0) / np.where(bnorm > 0, bnorm, 1.0)))
    if not residual <= MAX_RELATIVE_RESIDUAL:
        return None
    return U, {"name": "given (checked against this stiffness)", "relative_residual": residual, "iterations": None}


def solve_static(K: sp.csr_matrix, f: np.ndarray, constrained: np.ndarray, model: Model,
                 solver: str) -> tuple[np.ndarray, dict]:
    """Displacements with zero prescribed DOFs, and the solver report.

    ``f`` is one load vector (ndof,) or several as columns (ndof, k): K is factorized once and
    ``u`` has the shape of ``f``; the reported residual is the largest over the columns.
    """
    free = np.flatnonzero(~constrained)
    Kff = K[free][:, free].tocsr()
    hint = "surface" if model.kind == "shell" or model.thin_walled else "volume"
    if p2_multigrid_applies(model, solver, free.size, hint):
        x, info = _solve_p2_multigrid(Kff, f[free], model, free)
    else:
        rbm = rigid_body_modes(model.points, model.dofs_per_node)[free]
        x, info = solve(Kff, f[free], kind=solver, near_null_space=rbm, dimension_hint=hint)
    u = np.zeros((model.ndof,) + f.shape[1:])
    u[free] = x
    return u, {"name": info.name, "relative_residual": float(info.relative_residual),
               "iterations": info.iterations}


def p2_multigrid_applies(model: Model, solver: str, n_free: int, hint: str = "volume") -> bool:
    """Whether :func:`solve_static` solves ``model`` with ``linalg.multigrid.P2MultigridCGSolver``:
    a P2 solid (volume) under ``solver = "auto"`` too large for the direct solver
    (``DIRECT_MAX_DOFS``), where AMG-CG on the whole P2 matrix was the choice before. Measured on
    the truss checks (issue 26 item 2, bench/results/truss_check.md): AMG's hierarchy of a 3.6M-DOF
    P2 matrix ran out of 23 GB, the P1-coarse multigrid needs little beyond the matrix."""
    from .linalg.solvers import DIRECT_MAX_DOFS

    return (solver == "auto" and model.kind == "solid" and hint == "volume" and model.elements.shape[1] == 10
            and n_free > DIRECT_MAX_DOFS["volume"])


def _solve_p2_multigrid(Kff: sp.csr_matrix, f: np.ndarray, model: Model, free: np.ndarray):
    """``solve``'s ``(x, info)`` by P2-over-P1 multigrid CG on the free DOFs ``free``."""
    from .fem.tet import p1_prolongation
    from .linalg.multigrid import P2MultigridCGSolver

    P = p1_prolongation(model.elements, len(model.points), model.dofs_per_node)
    coarse = free[free < P.shape[1]]                     # the free vertex DOFs (vertices come first)
    P = P[free][:, coarse].tocsr()
    n_vertices = int(model.elements[:, :4].max()) + 1
    modes = rigid_body_modes(model.points[:n_vertices], model.dofs_per_node)[coarse]
    solver = P2MultigridCGSolver(P, modes)
    solver.near_null_space = rigid_body_modes(model.points, model.dofs_per_node)[free]
    solver.factorize(Kff)
    x = solver.solve(f)
    return x, solver.info


def analyze_model(problem: Problem, model: Model, progress=None, load_options: dict | None = None,
                  known_displacements: np.ndarray | None = None, zone_radius: float | None = None,
                  wall: float | None = None) -> Analysis:
    """Assemble, check supports, solve and post-process ``model`` under ``problem``'s set-up.

    Every load case is solved with one factorization of K; with several cases the top-level
    results are an envelope (see Analysis). ``load_options`` are passed to ``load_vectors``
    (``face_side``, ``totals``: see there). ``known_displacements`` (ndof, n_cases): a solution
    computed elsewhere for this very model (an optimizer's last solve); it replaces the solve
    when its residual against this K is within the solver's tolerance, else it is solved anew.

    The metrics also carry the regular maximum of von Mises stress (``max_von_mises_regular``,
    outside ``regular_zone_radius`` [m] of supported nodes and point-like loads; see
    ``stressform.regular_stress``); ``zone_radius`` [m] fixes that radius (a refinement study keeps
    the coarse mesh's), else ``[verdict] zone_radius`` or max(``wall`` [m], 2 element sizes), where
    a shell's wall is its thickest element.
    """
    timings = dict(model.timings)
    notes: list[str] = []
    step = progress or (lambda msg: None)
    constrained, owned, per_load, loads = supports_and_loads(problem, model, notes, **(load_options or {}))
    check_supported(model.points, model.elements, model.dofs_per_node, constrained)
    several = len(loads) > 1
    if several and model.kind == "shell":
        clash = [c for c in loads if c in SHELL_SIDES]
        if clash:
            raise InputError(f"{problem.path.name}: loads.case: case name {clash[0]!r} clashes with the "
                             f"shell's von_mises_{clash[0]} field; rename the case")

    step(f"assembling {len(model.elements)} elements, {model.ndof} DOFs")
    t0 = time.perf_counter()
    K = stiffness(model, problem)
    timings["assemble"] = time.perf_counter() - t0

    step(f"solving {len(loads)} load cases" if several else "solving")
    t0 = time.perf_counter()
    Fmat = np.stack(list(loads.values()), axis=1)
    given = None if known_displacements is None else _checked_solution(K, Fmat, constrained, known_displacements)
    if given is not None:
        U, solver_info = given
    else:
        U, solver_info = solve_static(K, Fmat, constrained, model, problem.solver)
    timings["solve"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    cases: dict[str, dict] = {}
    case_fields: dict[str, dict] = {}
    for j, (name, f) in enumerate(loads.items()):
        cases[name], case_fields[name] = _case_state(problem, model, K, np.ascontiguousarray(U[:, j]),
                                                     f, owned)
    first, fields = next(iter(cases.values())), next(iter(case_fields.values()))
    elem_vm = np.max([c["element_von_mises"] for c in cases.values()], axis=0)
    vertex_vm = np.max([c["vertex_von_mises"] for c in cases.values()], axis=0)
    metrics = _metrics(problem, compliance=sum(c["metrics"]["compliance"] for c in cases.values()),
                       max_displacement=max(c["metrics"]["max_displacement"] for c in cases.values()),
                       max_von_mises=largest_von_mises(elem_vm, vertex_vm), volume=first["metrics"]["volume"])
    zone = stress_zone(problem, model, constrained, per_load, elem_vm, vertex_vm, zone_radius, wall)
    set_regular(metrics, zone, problem.material.yield_strength)
    if several:
        fields = {"point": dict(fields["point"]), "cell": dict(fields["cell"])}
        for kind in ("point", "cell"):
            for key in [k for k in fields[kind] if k.startswith("von_mises")]:
                fields[kind][key] = np.max([cf[kind][key] for cf in case_fields.values()], axis=0)
        for name, cf in case_fields.items():
            fields["point"][f"displacement_{name}"] = cf["point"]["displacement"]
            fields["point"][f"von_mises_{name}"] = cf["point"]["von_mises"]
            fields["cell"][f"von_mises_{name}"] = cf["cell"]["von_mises"]
    timings["postprocess"] = time.perf_counter() - t0
    return Analysis(model, first["u"], first["f"], constrained, owned, first["reactions"], solver_info,
                    metrics, first["probes"], elem_vm, vertex_vm, fields, timings, notes, cases, zone)


def stress_zone(problem: Problem, model: Model, constrained: np.ndarray, per_load: dict[str, np.ndarray],
                element_von_mises: np.ndarray, vertex_von_mises: np.ndarray, radius: float | None = None,
                wall: float | None = None) -> dict:
    """``regular_stress.regular_maximum`` of ``model`` (SI): a shell's element (face) stresses, a
    solid's nodal ones. Sources are the nodes with a constrained DOF and the nodes of point-like
    loads (``per_load``: load vector (ndof,) by name)."""
    dpn = model.dofs_per_node
    n = len(model.points)
    if radius is None and problem.verdict.zone_radius is not None:
        radius = problem.verdict.zone_radius * problem.length_to_si
    if radius is None:
        if wall is None and model.kind == "shell":
            wall = float(np.max(model.thickness))
        radius = default_zone_radius(model.points, model.elements, wall)
    supported = constrained.reshape(n, dpn).any(axis=1)
    loaded = [np.linalg.norm(f.reshape(n, dpn)[:, :3], axis=1) > 0 for f in per_load.values()]
    sources = singular_sources(model.points, supported, loaded, radius)
    solid = model.kind != "shell"
    zone = regular_maximum(model.points, model.elements, vertex_von_mises if solid else element_von_mises,
                           sources, radius, per_node=solid)
    if solid and len(element_von_mises) and element_von_mises.max() > zone["peak"]:
        # the peak is the largest stress found (metrics' max_von_mises), a quadrature point's here
        ie = int(np.argmax(element_von_mises))
        zone = {**zone, "peak": float(element_von_mises[ie]),
                "peak_at": model.points[model.elements[ie, :4]].mean(axis=0)}
    return zone


def largest_von_mises(element_von_mises: np.ndarray, vertex_von_mises: np.ndarray) -> float:
    """result.json's ``max_von_mises`` (Pa): the largest von Mises stress found, at the quadrature
    points (per element, (m,)) or at the nodes ((n,): a solid's averaged nodal stresses, which can
    exceed the quadrature points' at a surface) -- the verdict's peak."""
    return float(max(np.max(element_von_mises, initial=0.0), np.max(vertex_von_mises, initial=0.0)))


def set_regular(metrics: dict, zone: dict, yield_strength: float | None) -> None:
    """Record the regular maximum of ``zone`` (``stress_zone``) in ``metrics``: ``max_von_mises_regular``
    (Pa), ``regular_zone_radius`` (m) and ``safety_factor_regular`` (yield / the regular maximum,
    None without a yield strength): the figures the verdict judges, beside the peak's."""
    metrics["max_von_mises_regular"] = zone["regular"]
    metrics["regular_zone_radius"] = zone["radius"]
    metrics["safety_factor_regular"] = (float(yield_strength / zone["regular"])
                                        if yield_strength is not None and zone["regular"] > 0 else None)


def _metrics(problem: Problem, compliance: float, max_displacement: float, max_von_mises: float,
             volume: float) -> dict:
    """The metrics dict of result.json (SI) from its four measured figures."""
    ys = problem.material.yield_strength
    return {
        "compliance": compliance,
        "max_displacement": max_displacement,
        "max_von_mises": max_von_mises,
        "volume": volume,
        "mass": volume * problem.material.density,
        "safety_factor": (float(ys / max_von_mises) if ys is not None and max_von_mises > 0 else None),
    }


def _case_state(problem: Problem, model: Model, K: sp.csr_matrix, u: np.ndarray, f: np.ndarray,
                owned: dict) -> tuple[dict, dict]:
    """Post-processing of one load case: displacements ``u`` (ndof,) under loads ``f`` (ndof,).

    Returns the case's entry of ``Analysis.cases`` and its VTU fields ``{"point": .., "cell": ..}``.
    """
    r = K @ u - f
    reactions = {}
    dpn = model.dofs_per_node
    for name, dofs in owned.items():  # force components (x, y, z) each support carries
        trans = dofs[dofs % dpn < 3]
        reactions[name] = np.bincount(trans % dpn, weights=r[trans], minlength=3)
    E, nu = problem.material.youngs_modulus, problem.material.poisson_ratio
    fields: dict = {"point": {}, "cell": {}}
    n = len(model.points)
    disp = u.reshape(n, dpn)[:, :3]
    fields["point"]["displacement"] = disp
    if model.kind == "shell":
        st = shell_fem.shell_stresses(model.points, model.elements, model.thickness, u, E, nu)
        vm2 = st["von_mises"]
        elem_vm = vm2.max(axis=1)
        fields["point"]["rotation"] = u.reshape(n, 6)[:, 3:]
        for k, side in enumerate(SHELL_SIDES):
            fields["cell"][f"von_mises_{side}"] = vm2[:, k]
        fields["cell"]["von_mises"] = elem_vm
        fields["cell"]["thickness"] = model.thickness
        for side in SHELL_SIDES:
            w, vecs = principal_stresses(st[side])
            fields["cell"][f"principal_stress_{side}"] = w
            for k in range(3):
                fields["cell"][f"principal_direction_{k + 1}_{side}"] = vecs[:, :, k]
        weights = face_areas(model.points, model.elements)
        volume = float((weights * model.thickness).sum())
        fields["point"]["thickness"] = face_to_vertex_average(model.elements, model.thickness, weights, n)
        vertex_vm = face_to_vertex_average(model.elements, elem_vm, weights, n)
    else:
        sig_qp, _ = tet_fem.tet_stresses(model.points, model.elements, u, E, nu)
        elem_vm = von_mises(sig_qp).max(axis=1)
        nodal = tet_fem.nodal_stresses(model.points, model.elements, u, E, nu)
        fields["point"]["stress"] = nodal
        vertex_vm = von_mises(nodal)
        w, vecs = principal_stresses(nodal)
        fields["point"]["principal_stress"] = w
        for k in range(3):
            fields["point"][f"principal_direction_{k + 1}"] = vecs[:, :, k]
        fields["cell"]["von_mises"] = elem_vm
        volume = float(tet_fem.tet_volumes(model.points, model.elements).sum())
    fields["point"]["von_mises"] = vertex_vm
    metrics = _metrics(problem, compliance=float(f @ u),
                       max_displacement=float(np.linalg.norm(disp, axis=1).max()),
                       max_von_mises=largest_von_mises(elem_vm, vertex_vm), volume=volume)
    probes = {}
    cand = np.flatnonzero(model.domain.candidates)
    for p in problem.probes:  # nearest selectable node to the probe point (mesh units)
        node = int(cand[np.argmin(np.linalg.norm(model.domain.V[cand] - np.asarray(p.point), axis=1))])
        probes[p.name] = {"point": model.points[node].tolist(), "node": node,
                          "displacement": disp[node].tolist()}
    case = {"u": u, "f": f, "metrics": metrics, "reactions": reactions, "probes": probes,
            "element_von_mises": elem_vm, "vertex_von_mises": vertex_vm}
    return case, fields


def analyze(problem: Problem, progress=None) -> Analysis:
    """Build the model of ``problem`` and analyse it."""
    model = build_model(problem)
    return analyze_model(problem, model, progress)


class FrameAnalysis(FrameModel):
    """A :class:`stressform.fem.frame.FrameModel` that solves: the linear solver of its free DOFs is
    kept, so that a resize loop re-uses the solver's symbolic analysis (same pattern, new values)."""

    def __init__(self, nodes: np.ndarray, edges: np.ndarray, youngs_modulus: float, poisson_ratio: float,
                 units: str = "m"):
        super().__init__(nodes, edges, youngs_modulus, poisson_ratio, units)
        self._solver_key, self._free, self._solver = None, None, None

    def solve(self, radii: np.ndarray, fixed, loads: np.ndarray, solver: str = "auto") -> FrameSolution:
        """Displacements for member radii (e,), supports ``fixed`` and nodal loads (k, 6) (N, N m).

        Raises
        ------
        InputError
            For a load on a node that no member touches, or bad shapes.
        UnsolvableError
            If the supports leave a rigid-body motion free (named in the message).
        """
        loads = np.asarray(loads, dtype=np.float64)
        if loads.shape != (len(self.nodes), 6):
            raise InputError(f"frame loads must have shape ({len(self.nodes)}, 6), got {loads.shape}")
        return self.solve_cases(radii, fixed, loads[None], solver)[0]

    def solve_cases(self, radii: np.ndarray, fixed, loads: np.ndarray, solver: str = "auto") -> list[FrameSolution]:
        """One solution per load case of ``loads`` (c, k, 6) (N, N m), with one factorization of K;
        otherwise as :meth:`solve`."""
        k = len(self.nodes)
        loads = np.asarray(loads, dtype=np.float64)
        if loads.ndim != 3 or loads.shape[1:] != (k, 6) or len(loads) == 0:
            raise InputError(f"frame load cases must have shape (c, {k}, 6) with c >= 1, got {loads.shape}")
        if not np.all(np.isfinite(loads)):
            raise InputError("frame loads have non-finite entries")
        idle = ~self.used_nodes & np.any(loads != 0, axis=(0, 2))
        if idle.any():
            raise InputError(f"load on frame node {np.flatnonzero(idle)[0]}, which no member touches")
        fixed = self.fixed_mask(fixed)
        free, linear_solver = self._free_dofs_and_solver(fixed, solver)
        K = self.stiffness(radii)
        f = loads.reshape(len(loads), -1).T                        # (6k, c)
        u = np.zeros_like(f)
        if free.size:
            linear_solver.factorize(K[free][:, free])
            u[free] = linear_solver.solve(np.ascontiguousarray(f[free])).reshape(free.size, -1)
            name, residual = linear_solver.info.name, linear_solver.info.relative_residual
        else:
            name, residual = "none", 0.0
        out = []
        for c in range(len(loads)):
            reactions = (K @ u[:, c] - f[:, c]).reshape(k, 6)
            reactions[~fixed] = 0.0
            out.append(FrameSolution(u[:, c].reshape(k, 6), float(f[:, c] @ u[:, c]), reactions, name, residual))
        return out

    def _free_dofs_and_solver(self, fixed: np.ndarray, kind: str):
        """Free DOFs (unfixed DOFs of used nodes) and a linear solver kept for them, so that a
        resize loop re-uses the solver's symbolic analysis (same pattern, new values)."""
        constrained = (fixed | ~self.used_nodes[:, None]).ravel()
        key = (kind, constrained.tobytes())
        if self._solver_key != key:
            check_supported(self.nodes, self.edges, 6, constrained)
            free = np.flatnonzero(~constrained)
            solver = None
            if free.size:
                nnz = self.stiffness(np.ones(len(self.edges)))[free][:, free].nnz
                solver = make_solver(kind, free.size, nnz, rigid_body_modes(self.nodes, 6)[free])
            self._solver_key, self._free, self._solver = key, free, solver
        return self._free, self._solver


def solve_frame(nodes: np.ndarray, edges: np.ndarray, radii: np.ndarray, fixed, loads: np.ndarray,
                youngs_modulus: float, poisson_ratio: float, solver: str = "auto") -> FrameSolution:
    """Linear static solve of a frame.

    Parameters
    ----------
    nodes, edges, radii, youngs_modulus, poisson_ratio
        As in :func:`frame_stiffness`.
    fixed : (k, 6) bool, (k,) bool or (m,) int64
        Fixed DOFs, or clamped nodes (all 6 DOFs). Nodes no member touches are fixed implicitly.
    loads : (k, 6) float64
        Nodal forces and moments ``[fx, fy, fz, mx, my, mz]`` (N, N m).
    solver : str
        ``kind`` of :func:`stressform.linalg.solvers.solve`.

    Returns
    -------
    FrameSolution
    """
    check_frame(nodes, edges, radii, youngs_modulus, poisson_ratio)
    return FrameAnalysis(nodes, edges, youngs_modulus, poisson_ratio).solve(radii, fixed, loads, solver)
