"""Independent check of a part: tetrahedralize the solid that will be printed, analyse it with
quadratic (P2) tetrahedra under the problem's own supports and loads, and compare it with a
same-weight baseline.

The methods each have a simplified mechanical model (flat shells, beams, voxels); this check shares
only the problem file with them. Selectors are geometric, so the same supports and loads apply to
the solid's boundary. A shell problem's tractions and pressures act on one face of the wall (the
side the mid-surface normals point to) and keep the total they have on the mid-surface; forces keep
their total by construction; gravity acts on the solid's real volume.

Two meshers: an extruded shell (a closed mesh whose two sheets pair up with the problem's
mid-surface, as ``extrude_shell`` writes it) is filled exactly with layered prisms split into tets
(fast, conforming, ``layers`` quadratic elements through every wall); any other closed mesh goes to
fTetWild (repeatable: the same mesh each run), from a target edge length equal to the measured wall
thickness, refined until the compliance is within CONVERGENCE_TOLERANCE of one refinement finer.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .analysis import Analysis, analyze_model, build_model, load_vectors, set_regular, solid_model
from .errors import InputError
from .geometry.shell_tets import layered_prism_tets, valid_prism_columns
from .geometry.topology import edges, face_areas, face_normals, vertex_normals
from .problem import Problem
from .regular_stress import CREASE_TOL_SPACINGS, capsule_creases, sharp_steps, with_steps

log = logging.getLogger(__name__)

# Quadratic elements through the wall of an extruded shell. One P2 layer represents the linear
# bending strain through the thickness exactly; measured on a clamped plate (t/a = 1/50) a second
# layer changes the compliance by 0.7% while in-plane size matters far more (below).
DEFAULT_LAYERS = 1
# In-plane edge length of the check mesh per local wall thickness. Flat P2 tets stiffen in bending
# as they get wider than thick; measured on a clamped plate (t/a = 1/50, one layer), solid/shell
# compliance is 0.77 at h/t = 6.3, 0.95 at 3.1 and 0.987 at 1.6.
IN_PLANE_EDGE_PER_THICKNESS = 1.5
# The in-plane sizing uses this percentile of edge length / thickness over the mesh, so a handful of
# long edges do not refine the whole part.
SIZING_PERCENTILE = 95.0
# Accept edges up to this factor over the target before splitting all triangles once more (each
# split quadruples the mesh).
SIZING_SLACK = 1.25
#: Largest check mesh the automatic sizing builds (tetrahedra, before ``refine``): ~1.3M P2 DOFs,
#: a few GB with PARDISO. Thinner walls then get longer in-plane edges than the sizing rule asks
#: (reported as ``in_plane_edge_per_thickness`` and ``capped_by_size``).
MAX_CHECK_TETRAHEDRA = 250_000
# A solid boundary face is on the loaded side of a shell wall when its normal is within 60 degrees
# of the nearest mid-surface face's normal (walls at the shell's free edges are ~90 degrees off).
LOADED_SIDE_COS = 0.5
# Tolerances for pairing a solid's vertices with the mid-surface: relative to the wall thickness,
# plus relative to the coordinates' size for meshes stored in float32 (binary STL: ~6e-8 relative
# rounding per coordinate; 1e-6 allows for a few ulps after the offset).
EXTRUSION_MATCH_RTOL = 1e-6
FLOAT32_STORAGE_RTOL = 1e-6


@dataclass
class Verification:
    """The result of a solid check: its analysis, mesh statistics and convergence figures."""

    analysis: Analysis
    mesh: dict
    convergence: dict | None = None
    notes: list = field(default_factory=list)
    sampling: tuple | None = None   # (P (n, 3), F (m, 3)) mid-surface sampling of verify_height_field

    @property
    def metrics(self) -> dict:
        return self.analysis.metrics


def subdivide_sheets(F: np.ndarray, sheets: list[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray]]:
    """Split every triangle into four at its edge midpoints, on each sheet (n,3) alike.

    The new vertices are the midpoints of each sheet's own edges, so flat facets stay the same
    surface: the refined mesh describes exactly the same solid.
    """
    E, face_edge = edges(F)
    n = sheets[0].shape[0]
    mids = [np.vstack([S, 0.5 * (S[E[:, 0]] + S[E[:, 1]])]) for S in sheets]
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    ab, bc, ca = (n + face_edge[:, k] for k in range(3))
    F2 = np.concatenate([np.column_stack([a, ab, ca]), np.column_stack([ab, b, bc]),
                         np.column_stack([ca, bc, c]), np.column_stack([ab, bc, ca])])
    return F2, mids


def match_extrusion(V_solid: np.ndarray, F_solid: np.ndarray, V_mid: np.ndarray, F_mid: np.ndarray,
                    thickness_scale: float) -> tuple[np.ndarray, np.ndarray] | None:
    """If the closed mesh is an extrusion of the mid-surface, its (top, bottom) sheets (n,3) each.

    An extrusion has exactly two vertices per mid-surface vertex, placed symmetrically about it, and
    its faces include the mid-surface's triangles on each sheet. Returns None otherwise.
    """
    n = len(V_mid)
    if len(V_solid) != 2 * n:
        return None
    _, owner = cKDTree(V_mid).query(V_solid)
    counts = np.bincount(owner, minlength=n)
    if np.any(counts != 2):
        return None
    order = np.argsort(owner, kind="stable")
    first, second = order[0::2], order[1::2]
    tol = EXTRUSION_MATCH_RTOL * max(thickness_scale, 1e-300) + FLOAT32_STORAGE_RTOL * np.abs(V_mid).max()
    if np.any(np.linalg.norm(0.5 * (V_solid[first] + V_solid[second]) - V_mid, axis=1) > tol):
        return None
    # orient: "top" is the vertex on the side of the mid-surface vertex normal
    nrm = vertex_normals(V_mid, F_mid)
    swap = np.einsum("ij,ij->i", V_solid[first] - V_mid, nrm) < 0
    top_idx = np.where(swap, second, first)
    bot_idx = np.where(swap, first, second)
    # the solid's faces must contain the mid-surface triangles on each sheet
    mid_of = np.empty(2 * n, dtype=np.int64)
    mid_of[top_idx] = np.arange(n)
    mid_of[bot_idx] = np.arange(n)
    is_top = np.zeros(2 * n, dtype=bool)
    is_top[top_idx] = True
    sheet_faces = F_solid[is_top[F_solid].all(axis=1) | (~is_top[F_solid]).all(axis=1)]

    def code(T):
        T = np.sort(T, axis=1).astype(np.int64)
        return (T[:, 0] * n + T[:, 1]) * n + T[:, 2]

    if len(sheet_faces) != 2 * len(F_mid) or not np.all(np.isin(code(F_mid), code(mid_of[sheet_faces]))):
        return None
    return V_solid[top_idx], V_solid[bot_idx]


def _loaded_side(solid, V_mid: np.ndarray, F_mid: np.ndarray) -> np.ndarray:
    """(k,) bool: the solid's boundary faces on the side the mid-surface normals point to."""
    cent_mid = V_mid[F_mid].mean(axis=1)
    n_mid = face_normals(V_mid, F_mid)
    dom = solid.domain
    cent = dom.V[solid.surface].mean(axis=1)
    _, near = cKDTree(cent_mid).query(cent)
    n_solid = face_normals(dom.V, solid.surface)
    return np.einsum("ij,ij->i", n_solid, n_mid[near]) > LOADED_SIDE_COS


def analyze_solid(problem: Problem, points_mesh: np.ndarray, tets: np.ndarray, shell_model=None,
                  progress=None, source: np.ndarray | None = None, totals_model=None,
                  zone_radius: float | None = None, wall: float | None = None) -> Analysis:
    """P2 analysis of a solid (tets in mesh units) under the problem's supports and loads.

    For a shell problem, ``shell_model`` (the analysed mid-surface model) sets the loaded side of
    the wall and the load totals; with ``source (n,)`` (the mid-surface vertex of each solid
    vertex, known for extruded shells) selectors act through the mid-surface. ``totals_model``
    (default ``shell_model``) is the mid-surface whose load totals the solid's loads keep.
    ``zone_radius`` and ``wall`` [m] set the singular zone of the regular stress (``analyze_model``).
    """
    step = progress or (lambda msg: None)
    t0 = time.perf_counter()
    if problem.kind == "shell" and shell_model is None:
        shell_model = build_model(problem)
    solid = solid_model(points_mesh, tets, problem.length_to_si, order=2,
                        source_domain=shell_model.domain if source is not None else None, source=source)
    solid.timings["mesh"] = time.perf_counter() - t0
    load_options = None
    if problem.kind == "shell":
        solid.thin_walled = True  # a shell's solid factorizes with 2-D-like fill
        totals = {name: v.reshape(-1, 6)[:, :3].sum(axis=0)
                  for name, v in load_vectors(problem, totals_model or shell_model, []).items()}
        side = _loaded_side(solid, shell_model.domain.V, shell_model.elements)
        load_options = {"face_side": side, "totals": totals}
    step(f"solid check: {len(tets)} P2 tetrahedra, {solid.ndof} DOFs")
    return analyze_model(problem, solid, progress, load_options=load_options, zone_radius=zone_radius, wall=wall)


def _through_thickness(points: np.ndarray, tets: np.ndarray, n: int, layers: int) -> int:
    """Fewest elements through the wall, read off a layered prism mesh: the number of distinct
    levels crossed by tets along every mid-surface vertex's line (1 tet level = 1 element)."""
    level = np.arange(len(points)) // n
    vert = np.arange(len(points)) % n
    # for each vertex line, the set of levels touched by tets containing that line's points
    lv = level[tets]
    spans = lv.max(axis=1) - lv.min(axis=1)
    if np.any(spans != 1):
        raise AssertionError("a prism tet spans more than one layer")
    touched = np.zeros((n, layers), dtype=bool)
    touched[vert[tets].ravel(), np.repeat(lv.min(axis=1), 4)] = True
    return int(touched.sum(axis=1).min())


def verify_extruded(problem: Problem, F_mid: np.ndarray, top: np.ndarray, bottom: np.ndarray,
                    shell_model=None, layers: int = DEFAULT_LAYERS, refine: int = 0,
                    convergence: bool = False, progress=None) -> Verification:
    """Solid check of an extruded shell given its two sheets (n,3) in mesh units over ``F_mid``.

    The mid-surface triangles are split in four until edges are at most
    IN_PLANE_EDGE_PER_THICKNESS local wall thicknesses long (the sizing from the measured wall);
    ``refine`` then doubles the layers and splits each triangle in four that many more times;
    ``convergence`` also solves one refinement finer and reports the relative changes.
    """
    def mesh_at(level: int, finer: int):
        F, sheets = F_mid, [top, bottom]
        ancestors = np.arange(len(top))[:, None]  # mid-surface vertices each sheet vertex comes from
        for _ in range(level):
            E, _ = edges(F)
            F, sheets = subdivide_sheets(F, sheets)
            ancestors = np.vstack([np.hstack([ancestors, ancestors]),
                                   np.hstack([ancestors[E[:, 0]], ancestors[E[:, 1]]])])
        L = layers * 2**finer
        pts, tets = layered_prism_tets(sheets[1], sheets[0], F, L)
        return pts, tets, L, len(sheets[0]), np.tile(ancestors, (L + 1, 1))

    shell_model = shell_model or build_model(problem)
    wall = np.linalg.norm(top - bottom, axis=1)
    E, _ = edges(F_mid)
    mid = 0.5 * (top + bottom)
    ratio = np.linalg.norm(mid[E[:, 0]] - mid[E[:, 1]], axis=1) / np.minimum(wall[E[:, 0]], wall[E[:, 1]])
    sizing = int(max(0, np.ceil(np.log2(np.percentile(ratio, SIZING_PERCENTILE)
                                                / (IN_PLANE_EDGE_PER_THICKNESS * SIZING_SLACK)))))
    # each level splits triangles in four; a part with very thin walls on coarse triangles would ask
    # for millions of tetrahedra: keep the check within MAX_CHECK_TETRAHEDRA (and say so)
    capped = False
    while sizing > 0 and 3 * layers * len(F_mid) * 4**sizing > MAX_CHECK_TETRAHEDRA:
        sizing -= 1
        capped = True
    level = sizing + refine
    pts, tets, L, n, source = mesh_at(level, refine)
    a = analyze_solid(problem, pts, tets, shell_model, progress, source=source,
                      wall=float(wall.max() * problem.length_to_si))
    mesh = {"mesher": "layered-prisms", "tetrahedra": int(len(tets)), "nodes": int(len(a.model.points)),
            "dofs": int(a.model.ndof), "order": 2, "layers": L,
            "elements_through_thickness": _through_thickness(pts, tets, n, L),
            "wall_thickness_min": float(wall.min() * problem.length_to_si),
            "in_plane_edge_per_thickness": float(np.percentile(ratio, SIZING_PERCENTILE) / 2**level),
            "subdivisions": level, "refine": refine, "capped_by_size": capped}
    ver = Verification(a, mesh)
    if convergence:
        pts2, tets2, L2, n2, source2 = mesh_at(level + 1, refine + 1)
        b = analyze_solid(problem, pts2, tets2, shell_model, progress, source=source2,
                          zone_radius=a.metrics["regular_zone_radius"])
        ver.convergence = _convergence(a, b, len(tets2), L2)
    return ver


def _convergence(a: Analysis, b: Analysis, tets_fine: int, layers_fine: int | None = None) -> dict:
    """Figures of the finer check ``b`` and their relative changes from ``a`` (``b`` analysed with
    ``a``'s singular-zone radius, so the regular maxima compare like for like)."""
    rel = lambda k: abs(b.metrics[k] - a.metrics[k]) / max(abs(b.metrics[k]), 1e-300)  # noqa: E731
    out = {"tetrahedra": tets_fine, "dofs": int(b.model.ndof),
           "compliance": b.metrics["compliance"], "max_von_mises": b.metrics["max_von_mises"],
           "max_von_mises_regular": b.metrics["max_von_mises_regular"],
           "compliance_change": rel("compliance"), "max_von_mises_change": rel("max_von_mises"),
           "max_von_mises_regular_change": rel("max_von_mises_regular")}
    if layers_fine is not None:
        out["layers"] = layers_fine
    return out


def verify_mesh(problem: Problem, V_solid: np.ndarray, F_solid: np.ndarray, refine: int = 0,
                convergence: bool = False, progress=None, shell_model=None) -> Verification:
    """Solid check of a closed triangle mesh (mesh units) under ``problem``; for a shell problem
    ``shell_model`` (its analysed mid-surface, built here when not given). ``convergence`` adds one
    refinement finer to an extruded shell's check; other meshes always have it (refined until the
    compliance converges)."""
    from .geometry.intersect import is_watertight, self_intersections

    if not is_watertight(F_solid):
        raise InputError("the mesh is not closed (some edges do not have exactly two faces); "
                         "verify needs a watertight solid")
    pairs = self_intersections(V_solid, F_solid)
    if len(pairs):
        p = V_solid[F_solid[pairs[0, 0]]].mean(axis=0)
        raise InputError(f"the mesh self-intersects at {len(pairs)} face pairs (first near "
                         f"({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g})); repair it before verifying")
    if problem.kind == "shell" and shell_model is None:
        shell_model = build_model(problem)
    if shell_model is not None:
        sheets = match_extrusion(V_solid, F_solid, shell_model.domain.V, shell_model.elements,
                                 problem.thickness or 1.0)
        if sheets is not None:
            return verify_extruded(problem, shell_model.elements, sheets[0], sheets[1], shell_model,
                                   refine=refine, convergence=convergence, progress=progress)
    return _verify_tetrahedralized(problem, V_solid, F_solid, refine, progress, shell_model)


#: A closed mesh's check mesh is refined until its compliance is within this fraction of the next
#: finer mesh's (edge / REFINEMENT_RATIO).
CONVERGENCE_TOLERANCE = 0.02
#: Ratio of successive target edge lengths of a closed mesh's check meshes; tets grow about as its
#: cube (2.8x), so a finer mesh is built only while that estimate stays under MAX_CHECK_TETRAHEDRA.
REFINEMENT_RATIO = 2.0**0.5


def _verify_tetrahedralized(problem: Problem, V_solid: np.ndarray, F_solid: np.ndarray, refine: int,
                            progress, shell_model) -> Verification:
    """Solid check on fTetWild meshes: from an edge of the measured wall / 2**refine, refined by
    REFINEMENT_RATIO until the compliance changes less than CONVERGENCE_TOLERANCE to the next finer
    mesh (or that mesh would pass MAX_CHECK_TETRAHEDRA). Reports the coarser mesh of the last pair;
    ``convergence`` holds the finer one's figures, ``converged`` and each level built."""
    from .geometry.tetrahedralize import measured_wall_thickness, tetrahedralize

    wall = measured_wall_thickness(V_solid, F_solid)
    step = progress or (lambda msg: None)
    si = problem.length_to_si

    def level(k: int):
        edge = wall / 2**refine / REFINEMENT_RATIO**k
        step(f"tetrahedralizing (fTetWild, edge length {edge:.4g} {problem.units} = measured wall "
             f"/ {2**refine * REFINEMENT_RATIO**k:.3g})")
        pts, tets = tetrahedralize(V_solid, F_solid, edge)
        # every level keeps the first one's singular zone, so their regular maxima compare
        zone = levels[0][2].metrics["regular_zone_radius"] if levels else None
        return edge, len(tets), analyze_solid(problem, pts, tets, shell_model, progress, zone_radius=zone,
                                              wall=wall * si)

    levels: list = []
    levels.append(level(0))
    capped = False
    while True:
        if levels[-1][1] * REFINEMENT_RATIO**3 > MAX_CHECK_TETRAHEDRA:
            capped = True
            break
        levels.append(level(len(levels)))
        c0, c1 = (lv[2].metrics["compliance"] for lv in levels[-2:])
        if abs(c1 - c0) < CONVERGENCE_TOLERANCE * abs(c1):
            break
    (edge, n, a), fine = (levels[-2], levels[-1]) if len(levels) > 1 else (levels[0], None)
    mesh = {"mesher": "ftetwild", "tetrahedra": n, "nodes": int(len(a.model.points)), "dofs": int(a.model.ndof),
            "order": 2, "edge_length": edge * si, "wall_thickness_min": wall * si, "refine": refine}
    conv = _convergence(a, fine[2], fine[1]) if fine else {"compliance_change": None}
    conv.update({"edge_length": fine[0] * si if fine else None, "converged": not capped,
                 "tolerance": CONVERGENCE_TOLERANCE, "capped_by_size": capped,
                 "levels": [{"edge_length": e * si, "tetrahedra": m, "compliance": x.metrics["compliance"]}
                            for e, m, x in levels]})
    ver = Verification(a, mesh, conv)
    if capped:
        ver.notes.append(f"the check mesh did not converge to {100 * CONVERGENCE_TOLERANCE:g}% in compliance "
                         f"within {MAX_CHECK_TETRAHEDRA:,} tetrahedra")
    return ver


#: A height-field check that holds less than this share of the solid's volume says so in its notes
#: (the dual catenoid's thin islands and struts: 0.77).
CHECKED_VOLUME_WARN = 0.9

#: Most triangles of the sampling mesh of :func:`verify_height_field` (each becomes a column of
#: layered P2 prisms; 3 tetrahedra per prism and layer).
HEIGHT_FIELD_MAX_TRIANGLES = MAX_CHECK_TETRAHEDRA // 3

#: A shell of wall thickness t checked as a height field: the rays along the normals reach this
#: many t from the mid-surface (past the faces at t / 2, short of a fold's other wall).
SHELL_SAMPLING_REACH = 0.75


def height_field_sheets(V_solid: np.ndarray, F_solid: np.ndarray, V_mid: np.ndarray, F_mid: np.ndarray,
                        max_height: float, min_wall: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The solid's two sheets over a mid-surface, by casting rays along the normals (mesh units).

    For every mid-surface vertex, rays along ``+n`` and ``-n`` (vertex normals) find the solid's
    surface within ``max_height``; the vertex is inside the solid when both first hits are exits
    (the face normal points along the ray) and the wall there is at least ``min_wall`` thick (a
    ray grazing a rib's side gives slivers). Returns top (n, 3), bottom (n, 3), inside (n,) bool.
    """
    from .geometry.intersect import ray_hits

    nrm = vertex_normals(V_mid, F_mid)
    fn = face_normals(V_solid, F_solid)
    out = []
    for sign in (1.0, -1.0):
        d, face = ray_hits(V_solid, F_solid, V_mid, sign * nrm, max_distance=max_height)
        exit_ = (face >= 0) & (np.einsum("ij,ij->i", fn[np.maximum(face, 0)], sign * nrm) > 0)
        out.append((np.where(exit_, d, 0.0), exit_))
    (up, ok_up), (down, ok_down) = out
    # a sample on the part's surface (a rib's side through it) has no wall: outside
    inside = (ok_up & ok_down & (up > 1e-6 * max_height) & (down > 1e-6 * max_height)
              & (up + down >= min_wall))
    return V_mid + up[:, None] * nrm, V_mid - down[:, None] * nrm, inside


def split_marked_edges(P: np.ndarray, F: np.ndarray, marked: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Conforming refinement: split the marked edges (of ``edges(F)``) at their midpoints.

    A triangle with one marked edge becomes 2, with two 3, with three 4 (red); neighbours agree
    because the decision is per edge. Returns (P2, F2) with the new vertices appended.
    """
    E, fe = edges(F)
    n = len(P)
    new_id = np.full(len(E), -1, dtype=np.int64)
    new_id[marked] = n + np.arange(int(marked.sum()))
    P2 = np.vstack([P, 0.5 * (P[E[marked, 0]] + P[E[marked, 1]])])
    mk = marked[fe]                                          # (m, 3): side k from corner k to k+1
    count = mk.sum(axis=1)
    out = [F[count == 0]]
    # rotate each face so that its pattern is canonical: one marked -> side 0; two -> side 2 unmarked
    first = np.where(count == 1, np.argmax(mk, axis=1), np.where(count == 2, (np.argmin(mk, axis=1) + 1) % 3, 0))
    r = (first[:, None] + np.arange(3)[None, :]) % 3
    Fr = np.take_along_axis(F, r, axis=1)
    M = np.take_along_axis(new_id[fe], r, axis=1)            # mid vertex of side k (rotated), -1 none
    a, b, c = Fr[:, 0], Fr[:, 1], Fr[:, 2]
    m0, m1, m2 = M[:, 0], M[:, 1], M[:, 2]
    one, two, three = count == 1, count == 2, count == 3
    out += [np.column_stack([a[one], m0[one], c[one]]), np.column_stack([m0[one], b[one], c[one]])]
    out += [np.column_stack([m0[two], b[two], m1[two]]), np.column_stack([a[two], m0[two], m1[two]]),
            np.column_stack([a[two], m1[two], c[two]])]
    out += [np.column_stack([a[three], m0[three], m2[three]]), np.column_stack([m0[three], b[three], m1[three]]),
            np.column_stack([m2[three], m1[three], c[three]]), np.column_stack([m0[three], m1[three], m2[three]])]
    return P2, np.concatenate(out)


#: A sampling edge is split while its two ends' wall thicknesses differ by more than this fraction
#: of the larger (it crosses a step of the part: a rib's side or a hole's rim).
HEIGHT_FIELD_STEP_RTOL = 0.05


#: The uniform subdivisions of the sampling mesh stop at 1 / this share of the budget; the rest goes
#: to the adaptive splits along the part's steps (rib sides, hole rims), where it is needed.
HEIGHT_FIELD_UNIFORM_SHARE = 32

#: Sampled walls thinner than this fraction of ``min_feature`` are holes (grazing rays at rims).
HEIGHT_FIELD_MIN_WALL = 0.1


def _leave_out_steps(a: Analysis, steps_si: np.ndarray, radius_si: float, yield_strength: float | None,
                     kind: str | None = None) -> None:
    """Leave the nodes within ``radius_si`` of the sharp re-entrant features ``steps_si (k, 3)`` (m)
    out of ``a``'s regular maximum (``regular_stress.with_steps``) and record the zone in its
    metrics (``step_zone_radius``; ``step_zone_kind`` when given, the verdict's words for it; the
    regular figures again, ``analysis.set_regular``, with the material's ``yield_strength`` (Pa))."""
    a.stress_zone = with_steps(a.stress_zone, a.model.points, a.vertex_von_mises, steps_si, radius_si)
    set_regular(a.metrics, a.stress_zone, yield_strength)
    a.metrics["step_zone_radius"] = radius_si
    if kind is not None:
        a.metrics["step_zone_kind"] = kind


def verify_height_field(problem: Problem, V_solid: np.ndarray, F_solid: np.ndarray, V_mid: np.ndarray,
                        F_mid: np.ndarray, max_height: float, min_feature: float, shell_model=None,
                        progress=None, max_triangles: int = HEIGHT_FIELD_MAX_TRIANGLES,
                        surface: tuple[np.ndarray, np.ndarray] | None = None,
                        sampling: tuple[np.ndarray, np.ndarray] | None = None,
                        ribbed: bool = False) -> Verification:
    """Solid check of a part that is a height field over a mid-surface (a ribbed or perforated shell).

    ``ribbed``: the part is ribs and walls on a base shell, whose feet are sharp steps left out of
    the regular stress (``regular_stress.sharp_steps``). A perforated uniform wall (engrave) has no
    steps: its grazing columns at hole rims must not be read as steps (on engrave-plate that hid the
    holes' real concentration, 25.7 -> 14.8 MPa).

    The mid-surface ``(V_mid, F_mid)`` (mesh units; for ``reinforce`` the sub-cells, whose edges
    are the ribs' centre lines) is first split in four while that keeps within
    ``1 / HEIGHT_FIELD_UNIFORM_SHARE`` of ``max_triangles``; then, adaptively, every edge that crosses a step of the part (its ends'
    sampled thicknesses differ by more than ``HEIGHT_FIELD_STEP_RTOL``) and is longer than
    ``min_feature / 2`` is split (:func:`split_marked_edges`), until no such edge is left or the
    budget is spent. The solid's sheets are sampled at the vertices along the normals
    (:func:`height_field_sheets`, ``max_height`` bounds the half thickness); triangles with a
    vertex outside the solid are holes; the rest is filled with layered P2 prisms. Steps become
    ramps one sampling edge wide: ``mesh["volume_over_solid"]`` (checked volume / the solid's
    volume) says how closely the check follows the part. Loads keep the totals they have on the
    problem's own mid-surface (``shell_model``). With ``surface = (V, F)`` (the mid-surface the
    part was built around, when ``(V_mid, F_mid)`` only approximates it, as a coarse cell mesh's
    chords do on a curved shell) every new sampling vertex is moved onto it. ``sampling = (P, F)``
    (a previous check's ``Verification.sampling``) reuses that sampling mesh as it is: a baseline
    checked on the part's sampling sees its supports and loads on the very same vertices (box
    selectors pick more vertices on a finer mesh: a coarser baseline would be held differently).
    """
    from .geometry.distance import surface_distance
    from .geometry.repair import split_non_manifold_edges
    from .geometry.topology import non_manifold_edges, signed_volume

    def on_surface(P):
        if surface is None:
            return P
        _, foot, _ = surface_distance(surface[0], surface[1], P, band=max_height)
        return np.where(np.isfinite(foot), foot, P)

    step = progress or (lambda msg: None)
    shell_model = shell_model or build_model(problem)
    F, P = np.asarray(F_mid, np.int64), np.asarray(V_mid, np.float64)
    if sampling is None and len(non_manifold_edges(F)):
        # columns over an edge of three or more triangles would share faces between more than two
        # tets: the sheets meeting there are sampled apart (they stay joined where they share faces)
        P, F = split_non_manifold_edges(P, F, pairing="flat")
    level = 0
    if sampling is not None:
        P, F = np.asarray(sampling[0], np.float64), np.asarray(sampling[1], np.int64)
        max_triangles = 0                       # no refinement: the loop below samples once
    while 4 * len(F) <= max_triangles // HEIGHT_FIELD_UNIFORM_SHARE:
        F, (P,) = subdivide_sheets(F, [P])
        level += 1
    if sampling is None:
        P = on_surface(P)
    adaptive = 0
    while True:
        top, bottom, inside = height_field_sheets(V_solid, F_solid, P, F, max_height,
                                                  HEIGHT_FIELD_MIN_WALL * min_feature)
        t = np.where(inside, np.linalg.norm(top - bottom, axis=1), 0.0)
        E, _ = edges(F)
        length = np.linalg.norm(P[E[:, 0]] - P[E[:, 1]], axis=1)
        ta, tb = t[E[:, 0]], t[E[:, 1]]
        marked = (np.abs(ta - tb) > HEIGHT_FIELD_STEP_RTOL * np.maximum(ta, tb)) & (length > 0.5 * min_feature)
        # longest-edge closure (Rivara): a triangle split anywhere is split across its longest edge
        # too, so repeated splits keep shapes instead of cutting slivers off short edges
        _, fe = edges(F)
        longest = fe[np.arange(len(F)), np.argmax(length[fe], axis=1)]
        while True:
            grow = np.zeros_like(marked)
            grow[longest[marked[fe].any(axis=1)]] = True
            if not (grow & ~marked).any():
                break
            marked |= grow
        if sampling is not None or not marked.any() or len(F) + 3 * int(marked.sum()) > max_triangles:
            break
        n_old = len(P)
        P, F = split_marked_edges(P, F, marked)
        P[n_old:] = on_surface(P[n_old:])
        adaptive += 1
    step(f"sampled the part over {len(F)} mid-surface triangles ({level} uniform + {adaptive} adaptive refinements)")
    keep = inside[F].all(axis=1)
    if not keep.any():
        raise InputError("the part does not cover its mid-surface anywhere (no sampled point is inside it)")
    # where the part overlaps itself (a mid-surface that crosses itself) the sampled sheets can touch
    # or cross within a column: such columns are left out, and said
    folded = keep & ~valid_prism_columns(bottom, top, F, DEFAULT_LAYERS)
    keep &= ~folded
    from .analysis import shell_model as make_shell_model
    from .analysis import support_dofs
    from .geometry.topology import connected_components_faces

    # pieces of the sampled part that no support holds (slivers of ribs narrower than the sampling
    # where it ran out of budget) would leave the check singular: they are left out, and said
    notes = []
    if folded.any():
        notes.append(f"the solid check left out {int(folded.sum())} sampled columns whose two sheets touch or cross "
                     "(the part overlaps itself there)")
    Fkeep = F[keep]
    piece = connected_components_faces(Fkeep)
    held = np.zeros(piece.max() + 1, dtype=bool)
    probe = make_shell_model(P, Fkeep, 1.0, problem.length_to_si)
    constrained, _ = support_dofs(problem, probe)
    fixed_vertex = constrained.reshape(-1, 6)[:, :3].any(axis=1)
    held[piece[fixed_vertex[Fkeep].any(axis=1)]] = True
    if not held.all():
        area = face_areas(P, Fkeep)
        share = float(area[~held[piece]].sum() / area.sum())
        notes.append(f"the solid check left out {int((~held).sum())} sampled pieces that no support holds "
                     f"({100 * share:.2f}% of the sampled area: ribs narrower than the sampling)")
        Fkeep = Fkeep[held[piece]]
    used, Fk = np.unique(Fkeep, return_inverse=True)
    Fk = Fk.reshape(-1, 3)
    mid = make_shell_model(P[used], Fk, 1.0, problem.length_to_si)
    pts, tets = layered_prism_tets(bottom[used], top[used], Fk, DEFAULT_LAYERS)
    source = np.tile(np.arange(len(used)), DEFAULT_LAYERS + 1)
    a = analyze_solid(problem, pts, tets, mid, progress, source=source, totals_model=shell_model,
                      wall=problem.thickness_si)
    if ribbed:   # a rib's foot is a re-entrant corner: singular, left out like supports
        steps, step_radius = sharp_steps(bottom[used], top[used], Fk)
        _leave_out_steps(a, steps * problem.length_to_si, step_radius * problem.length_to_si,
                         problem.material.yield_strength)
    checked = float(signed_volume(np.vstack([top[used], bottom[used]]), _column_boundary(Fk, len(used))))
    solid_volume = float(signed_volume(V_solid, F_solid))
    wall = np.linalg.norm(top[used] - bottom[used], axis=1)
    Ek, _ = edges(Fk)
    edge_len = np.linalg.norm(P[used][Ek[:, 0]] - P[used][Ek[:, 1]], axis=1)
    mesh = {"mesher": "height-field-prisms", "tetrahedra": int(len(tets)), "nodes": int(len(a.model.points)),
            "dofs": int(a.model.ndof), "order": 2, "layers": DEFAULT_LAYERS, "subdivisions": level,
            "adaptive_refinements": adaptive, "sampling_triangles": int(len(F)),
            "holes_fraction": float(1.0 - keep.mean()),
            "sampling_edge_min": float(edge_len.min() * problem.length_to_si),
            "sampling_edge_median": float(np.median(edge_len) * problem.length_to_si),
            "wall_thickness_min": float(wall.min() * problem.length_to_si),
            "volume_checked": checked * problem.length_to_si**3,
            "volume_solid": solid_volume * problem.length_to_si**3,
            "volume_over_solid": checked / solid_volume if solid_volume > 0 else None}
    share = mesh["volume_over_solid"]
    if share is not None and share < CHECKED_VOLUME_WARN:
        notes.append(f"the solid check holds only {share:.0%} of the part's volume (features finer than its "
                     "sampling): its compliance and stresses overstate the part's and are not reliable")
    return Verification(a, mesh, notes=notes, sampling=(P, F))


def _column_boundary(F: np.ndarray, n: int) -> np.ndarray:
    """Closed surface of prism columns over ``F`` with top vertices ``0..n-1`` and bottom ``n..2n-1``:
    the top, the reversed bottom and the side walls of the boundary edges (for the volume)."""
    from .geometry.topology import boundary_edges

    top = F
    bottom = F[:, ::-1] + n
    be = boundary_edges(F)
    if len(be):
        a, b = be[:, 0], be[:, 1]
        sides = np.concatenate([np.column_stack([b, a, a + n]), np.column_stack([b, a + n, b + n])])
    else:
        sides = np.zeros((0, 3), np.int64)
    return np.concatenate([top, bottom, sides])


def verify_uniform_shell_sampled(problem: Problem, thickness_mesh: float, shell_model, part: Verification,
                                 progress=None) -> Verification:
    """The uniform shell of ``thickness_mesh`` (mesh units) checked on the sampling mesh of a
    ``verify_height_field`` check (``part``), so both see the same supports and loads."""
    from .geometry.extrude import thicken_shell

    V, F = shell_model.domain.V, shell_model.elements
    # a self-intersecting scan: a prism union
    Vs, Fs, _ = thicken_shell(V, F, thickness_mesh, side=problem.offset, units=problem.units)
    return verify_height_field(problem, Vs, Fs, V, F, SHELL_SAMPLING_REACH * thickness_mesh, thickness_mesh,
                               shell_model=shell_model, progress=progress, sampling=part.sampling)


def uniform_shell_thickness(volume_si: float, shell_model) -> float:
    """Thickness (m) of the constant-thickness shell with the given volume: t = V / A_mid."""
    area = float(face_areas(shell_model.points, shell_model.elements).sum())
    return volume_si / area


def verify_uniform_shell(problem: Problem, thickness_mesh: float, shell_model=None, layers: int = DEFAULT_LAYERS,
                         refine: int = 0, progress=None) -> Verification:
    """Extrude the problem's mid-surface at a constant thickness (mesh units) and check it.

    Where the constant walls would intersect (a scan folding back on itself), they are thinned
    there and moved off the fold as the optimized parts' are (``clamp``, ``relax_folds``), so the
    baseline is the uniform shell that could actually be printed."""
    from .geometry.extrude import ExtrusionError, extrude_shell

    shell_model = shell_model or build_model(problem)
    V, F = shell_model.domain.V, shell_model.elements
    try:
        Vs, Fs, info = extrude_shell(V, F, thickness_mesh, side=problem.offset, units=problem.units)
    except ExtrusionError:
        Vs, Fs, info = extrude_shell(V, F, thickness_mesh, clamp=True, relax_folds=True, side=problem.offset,
                                     units=problem.units)
    top, bottom = extruded_sheets(Vs, info, len(V))
    return verify_extruded(problem, F, top, bottom, shell_model, layers=layers, refine=refine,
                           progress=progress)


def extruded_sheets(V_solid: np.ndarray, info, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The (top, bottom) sheets (n, 3) of an ``extrude_shell`` solid over its n-vertex mid-surface,
    read off its known layout (no geometric matching, which fails when the wall is thicker than
    the mid-surface's edges)."""
    k = len(V_solid) // 2
    if k != n:
        # a pinched mid-surface vertex got one copy per fan: use the first copy of each
        first = np.unique(info.vertex_source[:k], return_index=True)[1]
        return V_solid[:k][first], V_solid[k:][first]
    return V_solid[:k], V_solid[k:]


def baseline_entry(kind: str, thickness_si: float | None, base: Verification, part: Verification) -> dict:
    """The result.json "baseline" entry: its metrics and the ratios baseline / part."""
    bm, pm = base.metrics, part.metrics
    out = {"kind": kind, "metrics": dict(bm),
           "compliance_ratio": bm["compliance"] / pm["compliance"],
           "max_stress_ratio": bm["max_von_mises"] / pm["max_von_mises"],
           "mesh": base.mesh}
    if thickness_si is not None:
        out["thickness"] = thickness_si
    return out


# ----------------------------------------------------------------------------------------------
# trusses (paper 004): the union of member capsules, meshed from its distance field
# ----------------------------------------------------------------------------------------------

#: Largest truss check (P2 tetrahedra of the graded mesh, geometry.capsule_graded); a larger truss
#: is not checked (its note says why, its verdict is ``unverified``). Grounded in the checks of the
#: shipped trusses on the 2-core, 23 GB machine (issue 26 item 2, bench/results/truss_check.md;
#: P2-over-P1 multigrid CG): 440k tets (2.35M DOFs) 205 s wall / 131 s CPU and 6.6 GB peak; 642k
#: tets (3.15M DOFs) 277 s / 169 s and 9.5 GB peak, about 15 kB a tet. 800k then needs ~12 GB and
#: 4-6 minutes, half the machine's memory. The shells' MAX_CHECK_TETRAHEDRA (PARDISO) is apart.
MAX_TRUSS_CHECK_TETRAHEDRA = 800_000

#: Background grid cells per smallest member radius of the truss check mesh
#: (geometry.capsule_tets): two cells across the thinnest member, whose inscribed ball (radius
#: r = h) then still holds grid nodes (a cube's circumradius is 0.87 h). Issue 26 item 2, measured
#: on truss-bar-bending at resolution 12 with uniform sizing (r = 0.611 mm, 2 cores): 157,069
#: tets, 202 s, compliance 0.2472 J; at 1.25 cells per radius 334,564 tets, 546 s, 0.2576 J (the
#: coarser mesh 4.0 % stiffer); at 1.5 (the default before) about 530,000. The regular stress
#: at the joints does not converge as well: 168 MPa at 1.0, 226 MPa at 1.25.
TRUSS_CELLS_PER_RADIUS = 1.0
#: The zone around a truss joint's creases (``regular_stress.capsule_creases``), in thinnest member
#: radii: two check-element sizes at the default spacing (DESIGN.md's zone for singular points), and
#: a length of the part, not of the mesh, so that it stays put under refinement.
TRUSS_CREASE_ZONE_RADII = 2.0

#: Boundary vertices within this factor of a node's sphere radius carry that node's support or
#: load (the frame model's supports and loads act at its nodes; on the printed truss they act on
#: the joint's sphere).
TRUSS_NODE_PATCH = 1.15


def _member_volume(nodes_mesh: np.ndarray, edges_: np.ndarray, radii_mesh: np.ndarray) -> float:
    """Σ π r² l of the members (mesh units³)."""
    from .methods.truss.sizing import member_volume

    return member_volume(np.linalg.norm(nodes_mesh[edges_[:, 1]] - nodes_mesh[edges_[:, 0]], axis=1), radii_mesh)


def truss_check_tetrahedra(nodes_mesh: np.ndarray, edges_: np.ndarray, radii_mesh: np.ndarray,
                           spacing: float, graded: bool = False) -> int:
    """Estimated tetrahedra of :func:`verify_truss`'s mesh at grid ``spacing`` (mesh units, at the
    thinnest member). Uniform: the member volume Σ π r² l over the Kuhn tet volume h³/6, times 1.5
    for the clipped tets along the surface and the joints' spheres (measured 1.2-1.4 on lattices).
    ``graded``: ``capsule_graded.graded_tetrahedra_estimate``, each member at its own size."""
    if graded:
        from .geometry.capsule_graded import graded_tetrahedra_estimate

        lengths = np.linalg.norm(nodes_mesh[edges_[:, 1]] - nodes_mesh[edges_[:, 0]], axis=1)
        return graded_tetrahedra_estimate(lengths, radii_mesh, float(radii_mesh.min()) / spacing)
    return int(1.5 * _member_volume(nodes_mesh, edges_, radii_mesh) / (spacing**3 / 6.0))


def verify_truss(problem: Problem, nodes_mesh: np.ndarray, edges_: np.ndarray, radii_mesh: np.ndarray,
                 fixed: np.ndarray, loads: np.ndarray, spacing: float | None = None,
                 progress=None, cases: tuple = (), graded: bool = True,
                 max_tetrahedra: int | None = None) -> Verification:
    """P2 solid check of a truss: its union of capsules, with the frame model's supports and loads.

    Parameters
    ----------
    nodes_mesh : (k, 3) node positions (mesh units); edges_ (e, 2); radii_mesh (e,) (mesh units).
    fixed : (k, 6) bool, the frame's fixed DOFs; a node with fixed translations holds those
        components on the boundary vertices of its joint (within ``TRUSS_NODE_PATCH`` × its sphere
        radius, the largest radius of its members).
    loads : (k, 6) nodal forces (N), or (c, k, 6) for c load cases named ``cases``; each node's
        force is spread by area over its joint's boundary faces (moments: none in a truss problem).
    spacing : background grid spacing (mesh units); default the smallest radius /
        ``TRUSS_CELLS_PER_RADIUS``. ``graded`` (the default): the spacing at the thinnest member,
        every other member meshed at the same cells per radius (geometry.capsule_graded); else one
        uniform grid of that spacing (geometry.capsule_tets).
    max_tetrahedra : the graded mesh's limit: ``capsule_graded.TooManyTetrahedra`` is raised in
        the mesher, before any solve, when it is passed.

    The truss solid is meshed from its signed distance field (geometry.capsule_tets: the same union
    of member cylinders and node spheres as ``truss_solid`` writes to truss.stl, without facets),
    because fTetWild takes more than ten minutes on such unions. That mesh is inscribed in the round
    surface; it is made again with every radius scaled by sqrt(printed volume / mesh volume), so
    that it holds the printed volume (``mesh.inscribed_volume`` is the first one's). Raises
    InputError when the mesh would exceed the grid limit.
    """
    from dataclasses import replace

    from .geometry.capsule_graded import graded_capsule_tets
    from .geometry.capsule_tets import capsule_union_tets
    from .geometry.topology import signed_volume
    from .geometry.tubes import largest_member_radius, truss_solid
    from .problem import Load, Selector, Support

    step = progress or (lambda msg: None)
    t0 = time.perf_counter()
    radii_mesh = np.asarray(radii_mesh, dtype=np.float64)
    node_radius = largest_member_radius(len(nodes_mesh), edges_, radii_mesh)
    h = spacing if spacing is not None else float(radii_mesh.min()) / TRUSS_CELLS_PER_RADIUS
    step(f"solid check: meshing the truss's {len(edges_)} members from their distance field (spacing "
         f"{h:.3g} {problem.units}{', graded: the same cells per radius on every member' if graded else ''})")

    def mesh_at(scale: float):
        if graded:           # cells per radius such that the thinnest member gets spacing h
            return graded_capsule_tets(nodes_mesh, edges_, radii_mesh * scale, node_radius * scale,
                                       cells_per_radius=float(radii_mesh.min()) * scale / h,
                                       max_tets=max_tetrahedra)
        return capsule_union_tets(nodes_mesh, edges_, radii_mesh * scale, node_radius * scale, spacing=h)

    cm = mesh_at(1.0)
    # the mesh is inscribed in the round surface (its boundary vertices lie on it), so it holds 4-10 %
    # less volume and its members bend ~2x that much more; one re-mesh with the radii scaled to the
    # printed volume (truss_solid's union, whose facets keep the circle's area) removes that bias
    target = float(signed_volume(*truss_solid(nodes_mesh, edges_, radii_mesh, node_radius, segments=32)))
    inscribed_volume = cm.volume
    grow = 1.0
    if target > 0 and cm.volume > 0:
        grow = float(np.sqrt(target / cm.volume))
        cm = mesh_at(grow)
    boundary = np.unique(cm.boundary)
    tree = cKDTree(cm.points[boundary])

    def joint(i: int) -> np.ndarray:
        ids = boundary[tree.query_ball_point(nodes_mesh[i], TRUSS_NODE_PATCH * node_radius[i])]
        if ids.size == 0:                                           # pragma: no cover - a sphere has vertices
            ids = boundary[tree.query(nodes_mesh[i], k=4)[1]]
        return np.asarray(ids, dtype=np.int64)

    supports = []
    held = np.flatnonzero(fixed[:, :3].any(axis=1))
    for pattern in sorted({tuple(np.flatnonzero(fixed[i, :3])) for i in held}):
        nodes_here = [i for i in held if tuple(np.flatnonzero(fixed[i, :3])) == pattern]
        ids = np.unique(np.concatenate([joint(i) for i in nodes_here]))
        supports.append(Support(f"truss joints fixing {''.join('xyz'[d] for d in pattern)}",
                                Selector("vertices", {"ids": tuple(int(v) for v in ids)}, text="truss joints"),
                                tuple(int(d) for d in pattern)))
    truss_loads = []
    loads = np.asarray(loads, dtype=np.float64)
    loads = loads[None] if loads.ndim == 2 else loads
    names = tuple(cases) or tuple(f"case {c}" for c in range(len(loads)))
    for c, (case, f) in enumerate(zip(names, loads)):
        tag = "" if len(loads) == 1 else f" ({case})"
        for i in np.flatnonzero(np.any(f[:, :3] != 0, axis=1)):
            truss_loads.append(Load(f"truss node {i}{tag}",
                                    Selector("vertices", {"ids": tuple(int(v) for v in joint(i))},
                                             text=f"truss node {i}"),
                                    "force", tuple(float(v) for v in f[i, :3]),
                                    **({} if len(loads) == 1 else {"case": case})))
    derived = replace(problem, supports=tuple(supports), loads=tuple(truss_loads), probes=())
    mesh_time = time.perf_counter() - t0
    solid = solid_model(cm.points, cm.tets, problem.length_to_si, order=2)
    solid.timings["mesh"] = mesh_time
    step(f"solid check: {len(cm.tets)} P2 tetrahedra, {solid.ndof} DOFs")
    # the singular zone: one member diameter (the joints' load and support patches are point-like)
    a = analyze_model(derived, solid, progress, wall=2.0 * float(radii_mesh.max()) * problem.length_to_si)
    to_si = problem.length_to_si
    # a joint's creases (a member entering a larger sphere, two members meeting) are sharp re-entrant
    # edges, singular like a rib's foot: left out like supports (docs/verdict.md)
    spheres = np.flatnonzero(node_radius > 0)
    capsules = np.r_[np.column_stack([nodes_mesh[edges_[:, 0]], nodes_mesh[edges_[:, 1]], radii_mesh * grow]),
                     np.column_stack([nodes_mesh[spheres], nodes_mesh[spheres], node_radius[spheres] * grow])]
    creases = capsule_creases(cm.points[boundary], capsules, CREASE_TOL_SPACINGS * h)
    crease_radius = TRUSS_CREASE_ZONE_RADII * float(radii_mesh.min())
    _leave_out_steps(a, creases * to_si, crease_radius * to_si, problem.material.yield_strength,
                     kind="joint creases")
    mesh = {"mesher": "capsule-sdf-graded" if graded else "capsule-sdf", "tetrahedra": len(cm.tets),
            "nodes": len(a.model.points),
            "dofs": int(a.model.ndof), "order": 2, "spacing": h * to_si,
            "volume": cm.volume * to_si**3, "printed_volume": target * to_si**3,
            "inscribed_volume": inscribed_volume * to_si**3,
            "member_volume": _member_volume(nodes_mesh, edges_, radii_mesh) * to_si**3,
            "supported_joints": int(held.size), "loaded_joints": len(truss_loads),
            "crease_points": int(len(creases))}
    ver = Verification(a, mesh)
    ver.notes.append("the truss check holds and loads the joints' spheres where the frame model holds and "
                     "loads its nodes (the frame's boundary conditions, not the problem's selectors)")
    return ver


#: A graded check is skipped without meshing only when its estimate is this many times over
#: MAX_TRUSS_CHECK_TETRAHEDRA (the estimate is within a factor 2 of the meshes measured); nearer the limit
#: the mesher itself stops at the limit (``capsule_graded.TooManyTetrahedra``), in seconds.
TRUSS_ESTIMATE_SLACK = 3.0


def verify_truss_result(problem: Problem, res, progress=None, cells_per_radius: float = TRUSS_CELLS_PER_RADIUS,
                        notes: list | None = None, timings: dict | None = None, baseline: bool = True,
                        graded: bool | None = None) -> tuple[Verification | None, Verification | None]:
    """P2 solid checks of a truss run (``methods.truss.pipeline.TrussResult``): the truss and its
    axis-lattice baseline (its stress-sized design when the truss is stress-sized, else its uniform
    one), each when its mesh stays within its limit (a note in ``notes`` says why one is skipped; no
    baseline check without the truss's). ``graded`` None (the default): both on the uniform grid
    while its estimate stays within ``MAX_CHECK_TETRAHEDRA`` for each (the checks as they were
    before issue 26 item 2), else both on the graded mesh, within ``MAX_TRUSS_CHECK_TETRAHEDRA``;
    True / False force one. At one spacing the graded mesh is nowhere finer than the uniform grid
    and coarser in the thick members, where the regular stress of a joint is resolved: on
    truss-bar-bending the graded check read 1.319 x the limit where the uniform grid read 1.297,
    and its correction loop stalled at 1.319 x (fail) where the uniform grid's reached 0.989 x
    (2026-12-25). Its compliance converges better (+1.9 % to one refinement finer against +5.5 %:
    one factor of volume matching fattens the uniform grid's finely meshed thick members and
    leaves its thin ones short), but the finer mesh is kept where it is affordable. Both are meshed at one spacing at their thinnest member
    (the smaller of their smallest radii / ``cells_per_radius``), so that their ratio compares the
    layouts, not the meshes. Times go to ``timings``. ``notes`` and ``timings``
    default to ``res.notes`` and ``res.timings``."""
    from .geometry.capsule_graded import TooManyTetrahedra

    step = progress or (lambda msg: None)
    notes = res.notes if notes is None else notes
    timings = res.timings if timings is None else timings
    to_si = problem.length_to_si
    layouts = [("truss", res.truss, res.truss.sized.radii)]
    if res.axis is not None:              # (``baseline`` false: its mesh still sets the spacing, it is not solved)
        # stress sizing: the lattice sized the same way (the same limit; its own least volume), so
        # that both meshes share the printable least radius; else its uniform design of equal volume
        stress_sized = res.method.get("sizing") == "stress" and res.axis.sized is not res.axis.uniform
        layouts.append(("axis lattice", res.axis, (res.axis.sized if stress_sized else res.axis.uniform).radii))
    h = min(float(r.min()) for _, _, r in layouts) / to_si / cells_per_radius
    if graded is None:
        checked = layouts if baseline else layouts[:1]
        graded = max(truss_check_tetrahedra(lay.graph.nodes, lay.edges, radii / to_si, h)
                     for _, lay, radii in checked) > MAX_CHECK_TETRAHEDRA
    limit = MAX_TRUSS_CHECK_TETRAHEDRA if graded else MAX_CHECK_TETRAHEDRA
    out: list[Verification | None] = []
    for what, lay, radii in layouts:
        if out and (out[0] is None or not baseline):     # no baseline ratio without the truss's own check
            out.append(None)
            continue
        est = truss_check_tetrahedra(lay.graph.nodes, lay.edges, radii / to_si, h, graded=graded)
        skipped = (f"P2 check of the {what} skipped: about {{:,}} tetrahedra at spacing {h:.3g} {problem.units}"
                   f"{' (graded)' if graded else ''} (limit {limit:,}); its frame-model figures "
                   "stand. A lower optimize.resolution (fewer, thicker members) or a larger optimize.min_radius "
                   "can be checked")
        if est > (TRUSS_ESTIMATE_SLACK if graded else 1.0) * limit:
            notes.append(skipped.format(est))
            out.append(None)
            continue
        step(f"verifying the {what} (P2 solid of its members and joints)")
        t0 = time.perf_counter()
        try:
            out.append(verify_truss(problem, lay.graph.nodes, lay.edges, radii / to_si, lay.fixed,
                                    lay.loads if lay.case_loads is None else lay.case_loads,
                                    spacing=h, progress=step, cases=lay.cases, graded=graded,
                                    max_tetrahedra=limit if graded else None))
        except TooManyTetrahedra as e:                   # the graded mesher stops at the limit
            notes.append(skipped.format(e.count))
            out.append(None)
            continue
        timings["verify" if what == "truss" else "verify_baseline"] = time.perf_counter() - t0
    return out[0], (out[1] if len(out) > 1 else None)
