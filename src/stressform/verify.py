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
fTetWild with a target edge length equal to the measured wall thickness.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .analysis import Analysis, analyze_model, build_model, load_vectors, solid_model
from .errors import InputError
from .geometry.shell_tets import layered_prism_tets
from .geometry.topology import edges, face_areas, face_normals, vertex_normals
from .problem import Problem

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
                  progress=None, source: np.ndarray | None = None) -> Analysis:
    """P2 analysis of a solid (tets in mesh units) under the problem's supports and loads.

    For a shell problem, ``shell_model`` (the analysed mid-surface model) sets the loaded side of
    the wall and the load totals; with ``source (n,)`` (the mid-surface vertex of each solid
    vertex, known for extruded shells) selectors act through the mid-surface.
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
                  for name, v in load_vectors(problem, shell_model, []).items()}
        side = _loaded_side(solid, shell_model.domain.V, shell_model.elements)
        load_options = {"face_side": side, "totals": totals}
    step(f"solid check: {len(tets)} P2 tetrahedra, {solid.ndof} DOFs")
    return analyze_model(problem, solid, progress, load_options=load_options)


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
    a = analyze_solid(problem, pts, tets, shell_model, progress, source=source)
    mesh = {"mesher": "layered-prisms", "tetrahedra": int(len(tets)), "nodes": int(len(a.model.points)),
            "dofs": int(a.model.ndof), "order": 2, "layers": L,
            "elements_through_thickness": _through_thickness(pts, tets, n, L),
            "wall_thickness_min": float(wall.min() * problem.length_to_si),
            "in_plane_edge_per_thickness": float(np.percentile(ratio, SIZING_PERCENTILE) / 2**level),
            "subdivisions": level, "refine": refine, "capped_by_size": capped}
    ver = Verification(a, mesh)
    if convergence:
        pts2, tets2, L2, n2, source2 = mesh_at(level + 1, refine + 1)
        b = analyze_solid(problem, pts2, tets2, shell_model, progress, source=source2)
        ver.convergence = _convergence(a, b, len(tets2), L2)
    return ver


def _convergence(a: Analysis, b: Analysis, tets_fine: int, layers_fine: int | None = None) -> dict:
    rel = lambda k: abs(b.metrics[k] - a.metrics[k]) / max(abs(b.metrics[k]), 1e-300)  # noqa: E731
    out = {"tetrahedra": tets_fine, "dofs": int(b.model.ndof),
           "compliance": b.metrics["compliance"], "max_von_mises": b.metrics["max_von_mises"],
           "compliance_change": rel("compliance"), "max_von_mises_change": rel("max_von_mises")}
    if layers_fine is not None:
        out["layers"] = layers_fine
    return out


def verify_mesh(problem: Problem, V_solid: np.ndarray, F_solid: np.ndarray, refine: int = 0,
                convergence: bool = False, progress=None, shell_model=None) -> Verification:
    """Solid check of a closed triangle mesh (mesh units) under ``problem``; for a shell problem
    ``shell_model`` (its analysed mid-surface, built here when not given)."""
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
    from .geometry.tetrahedralize import measured_wall_thickness, tetrahedralize

    wall = measured_wall_thickness(V_solid, F_solid)

    def mesh_at(level: int):
        return tetrahedralize(V_solid, F_solid, wall / 2**level)

    step = progress or (lambda msg: None)
    step(f"tetrahedralizing (fTetWild, edge length {wall / 2**refine:.4g} {problem.units} = measured wall)")
    pts, tets = mesh_at(refine)
    a = analyze_solid(problem, pts, tets, shell_model, progress)
    mesh = {"mesher": "ftetwild", "tetrahedra": int(len(tets)), "nodes": int(len(a.model.points)),
            "dofs": int(a.model.ndof), "order": 2, "edge_length": wall / 2**refine * problem.length_to_si,
            "wall_thickness_min": wall * problem.length_to_si, "refine": refine}
    ver = Verification(a, mesh)
    if convergence:
        pts2, tets2 = mesh_at(refine + 1)
        ver.convergence = _convergence(a, analyze_solid(problem, pts2, tets2, shell_model, progress), len(tets2))
    return ver


def uniform_shell_thickness(volume_si: float, shell_model) -> float:
    """Thickness (m) of the constant-thickness shell with the given volume: t = V / A_mid."""
    area = float(face_areas(shell_model.points, shell_model.elements).sum())
    return volume_si / area


def verify_uniform_shell(problem: Problem, thickness_mesh: float, shell_model=None, layers: int = DEFAULT_LAYERS,
                         refine: int = 0, progress=None) -> Verification:
    """Extrude the problem's mid-surface at a constant thickness (mesh units) and check it."""
    from .geometry.extrude import extrude_shell

    shell_model = shell_model or build_model(problem)
    V, F = shell_model.domain.V, shell_model.elements
    Vs, Fs, info = extrude_shell(V, F, thickness_mesh)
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
