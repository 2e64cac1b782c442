"""The ``engrave`` method end to end (paper 000): layout, implicit engraving, super-element analysis,
GCMMA on the pattern parameters, and the printable solid.

``optimize(problem)`` returns an :class:`EngraveResult`. Steps (paper sections in brackets):

1. Restricted centroidal Voronoi tessellation of the mid-surface (§4.2.1): pattern centers,
   frames R^z (eq. 9), size bounds (eq. 11); orientations free (optimized) or from a smooth cross
   field on the surface (eq. 10).
2. A regular grid of super elements over the shell's region: cells whose centre lies within
   t/2 + eta + half a cell diagonal of the mid-surface, then only those whose background nodes
   see some material, in one face-connected piece (§5.2.1, Fig. 7). The shell function phi_shell is evaluated once at the
   background nodes; patterns only where phi_shell > -eta (elsewhere H(Phi) = alpha whatever the
   patterns do).
3. Every iteration: Phi at the background nodes (eq. 12, or eq. 14-16 for the dual design), H
   (eq. 18), sub-cube densities Hbar (eq. 24-25), super-element stiffness (eq. 25-26), GMG-CG
   warm-started from the previous displacement, compliance and volume (eq. 22, 24), exact
   gradients by eq. 27-28 chained through the sub-cube averaging, H'(Phi) and dPhi/dtheta of
   the active pattern, then one GCMMA outer iteration (``MMA.conservative_step``,
   methods/thickness/mma.py, as the paper) under V <= volume_fraction x V_shell with the bounds of
   eq. 11 and a move limit: candidates, one analysis each, until the approximations are
   conservative. The best feasible iterate is kept.
4. The solid: Phi of the final design sampled on the background lattice (or one
   ``OUTPUT_REFINE`` times finer), marching cubes, the largest connected piece, checked watertight.

Units: geometry (Phi, pattern sizes) in mesh units; the finite elements in SI (grid in metres,
E in Pa, forces in N), so compliance is in J and volumes in m^3.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy import ndimage
from scipy.spatial import cKDTree

from ...analysis import build_model
from ...errors import InputError, UnsolvableError
from ...fem.superelement import (
    HEAVISIDE_FLOOR,
    HexGrid,
    SuperElementStiffness,
    background_nodes,
    face_loads,
    heaviside,
    heaviside_derivative,
    hex_grid,
    point_loads,
    subcube_density,
    subcube_density_adjoint,
    trilinear_weights,
)
from ...geometry.distance import TriangleGrid, shell_implicit
from ...geometry.selectors import SelectionError, select_in
from ...geometry.topology import edges as mesh_edges
from ...geometry.topology import face_areas, face_normals, signed_volume, vertex_normals
from ...linalg.multigrid import MAX_LEVELS, GridMultigrid
from ...units import fmt_energy, fmt_volume
from .. import checkpoint as ckpt
from ..thickness.mma import MMA
from . import patterns as pt
from .layout import (
    VoronoiLayout,
    mirror,
    mirror_partners,
    restricted_voronoi,
    symmetric_sites,
    rotation_from_directions,
    size_bounds,
)
from ..options import method_options
from .options import DEFAULT_MIN_FEATURE_M, EngraveOptions, check_outline, custom_contours

log = logging.getLogger(__name__)

CHECKPOINT_NAME = "engrave-checkpoint.npz"
#: What a checkpoint must hold (the GCMMA loop of ``optimize``) to be resumed from.
RESUME_KEYS = ("iteration", "x", "mma", "state", "best", "initial", "streak", "prev_c", "analyses", "inner",
               "history", "previous", "solver", "times")
#: The entries of an evaluated design (``evaluate`` in ``optimize``) a checkpoint keeps; Phi and H
#: are recomputed from ``x`` (no solve).
CHECKPOINT_STATE_KEYS = ("x", "compliance", "volume", "gC", "gV", "disp", "cg_iterations", "time_evaluate",
                         "time_assemble", "time_solve", "time_gradient")

#: Move limit of an MMA step, in units of each variable's range.
MOVE_LIMIT = 0.1

#: GCMMA also takes a non-conservative candidate that lowers the compliance without a worse volume
#: violation (``MMA.conservative_step``): the pattern minimum (eq. 12) and the Heaviside have
#: kinks that strict conservativity answers with ever smaller steps (the I-WP stopped at e/e0 1.535
#: after 14 iterations and 110 analyses, most of them rejected candidates).
ACCEPT_DESCENT = True

#: Relative slack on the volume constraint for an iterate to count as feasible.
VOLUME_SLACK = 2e-3

#: Consecutive iterations with a relative compliance change below ``tolerance`` that end a run.
CONVERGED_STREAK = 3

#: Relative tolerance of the GMG-CG solves.
SOLVE_RTOL = 1e-7

#: Bisection steps for the uniform initial pattern size (the size within 2^-14 of its range).
UNIFORM_STEPS = 14

#: Half-height of a customized pattern's prism in shell thicknesses: > 1/2 so the hole goes through.
CUSTOM_HALF_HEIGHT = 1.0

#: L3 (along the normal) of a regular pattern's super-ellipsoids, in shell thicknesses: at the
#: shell faces (|z| = t/2) its term (1/4)^p is negligible, so the hole is a prism through the wall.
REGULAR_L3 = 2.0

#: Relative strut width of the least strained strut of a dual design's start (the most strained: 1).
STRUT_WEIGHT_LOW = 0.5

#: Half-height L3 of a dual design's struts, in shell thicknesses (covers the wall, p = 8).
STRUT_L3 = 1.0

#: The Heaviside half-width may not reach half the wall: the shell's mid-surface must stay solid.
MAX_ETA_THICKNESS = 0.45

#: Support springs (``grid_supports``): the stiffest one is this many times the median diagonal
#: entry of the solid grid's stiffness. Summed over the points near a node they hold it well: the
#: 40 x 16 x 2 mm cantilever's compliance moved 0.1 % from 10 to 1e4, while GMG-CG needed 41-47
#: iterations at 10 and 99-500 at 1e2-1e4 (springs couple a cell's nodes, which the coarse grids miss).
SUPPORT_PENALTY = 10.0

#: Default super-element edge in shell thicknesses. On the 40 x 16 x 2 mm cantilever plate
#: (tests/test_engrave_acceptance.py) the 1:27 grid was 53 %, 19 % and 10 % stiffer than the P2
#: check of the same solid at t, t/2 and t/3 (2026-12-13): the background cubes (t/6 here) spread
#: the wall's faces over a cube each, which raises its bending stiffness by about (cube / t)^2.
#: t/2 keeps the chair example under a minute; the solid check reports the true figures anyway.
DEFAULT_RESOLUTION_THICKNESS = 0.5

#: A support holds its points on the mid-surface and copies this fraction of t / 2 along both
#: normals (inside the wall, where the Heaviside is 1).
SUPPORT_WALL_FRACTION = 0.8

#: The multigrid's coarsest cells stay within about this many wall thicknesses (2^k times the
#: super element: k = ceil(log2(this x t / cell))), unless its direct solve would grow too big
#: (``linalg.multigrid.COARSEST_DIRECT_MAX_DOFS``). Chair example at t/2: 2 levels, 39 CG
#: iterations, 1.3 s per solve; with a third level of 2 t cells 145 iterations, 4.7 s.
GMG_COARSEST_CELL_THICKNESS = 1.0

#: ``protect``: no pattern within this many thicknesses (plus one mesh edge) of a load or support.
PROTECT_MARGIN = 1.0

#: A cell takes a pattern when its largest allowed size is this many times its smallest.
USABLE_MARGIN = 1.25

#: Output lattice: the background spacing divided by this factor (1: the background lattice itself;
#: 2 gives 4x the triangles) while the lattice has at most
#: ``OUTPUT_MAX_NODES`` nodes.
OUTPUT_REFINE = 1
OUTPUT_MAX_NODES = 12_000_000

#: Levels (in wall thicknesses) tried in turn by ``engraved_solid`` until the surface is watertight.
SOLID_LEVEL_OFFSETS = (0.0, 1e-6, -1e-6, 1e-4)


@dataclass
class EngraveResult:
    """Outcome of the engraving optimization.

    layout : the Voronoi layout; design : the final pattern parameters by name ((c,) arrays,
    mesh units / radians); grid : the super-element grid (SI); density : (m,) mean sub-cube density
    of each super element; displacement : (n_nodes, 3) m of the final design (first load case);
    strain_energy : (m,) J per super element; solid_vertices, solid_faces : the engraved part (mesh
    units); initial / final / full_shell : metrics dicts (SI) of the uniform start, the optimized
    design and the un-engraved shell on the same grid (e0); history : one dict per iteration;
    method : the result.json "method" entry; shell_solid : callable returning (V, F, watertight) of
    the un-engraved shell made as the part is (marching cubes of phi_shell), for a solid check
    where the extruded shell self-intersects.
    """

    layout: VoronoiLayout
    design: dict
    grid: HexGrid
    density: np.ndarray
    displacement: np.ndarray
    strain_energy: np.ndarray
    solid_vertices: np.ndarray
    solid_faces: np.ndarray
    initial: dict
    final: dict
    full_shell: dict
    history: list
    method: dict
    model: object = None
    watertight: bool = False
    timings: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    shell_solid: object = None


# ------------------------------------------------------------------------------------------------
# the pattern design: parameters <-> implicit field


class PatternDesign:
    """Design variables of the patterns (and struts) and the implicit field they give.

    Variables are normalized to [0, 1] between the bounds ``lower``, ``upper`` (physical: mesh
    units or radians). ``field(x)`` evaluates Phi (eq. 12 or 14-16) at the ``points (q, 3)``
    (mesh units) whose shell function is ``phi_shell (q,)``; ``gradient(field, w)`` gives
    sum_q w_q dPhi_q / dx (n,).
    """

    def __init__(self, opts: EngraveOptions, layout: VoronoiLayout, thickness: float, min_feature: float,
                 points: np.ndarray, phi_shell: np.ndarray, alpha0: np.ndarray | None,
                 strut_weight: np.ndarray | None = None, contours: list | None = None):
        self.opts, self.layout, self.t = opts, layout, float(thickness)
        self.points, self.phi_shell = points, phi_shell
        c = len(layout.centers)
        self.c = c
        self.alpha0 = np.zeros(c) if alpha0 is None else np.asarray(alpha0, dtype=np.float64)
        self.free_angle = opts.orientation == "free" and opts.pattern != "irregular"
        #: custom patterns: -1 where a cell draws its outline mirrored (the mirror partner of a
        #: representative under ``symmetry``, set by ``mirror_tying``); None: none does
        self.flip = None
        self.phi_max = 0.5 * self.t
        l_min, l_max = size_bounds(layout.boundary_distance, self.t, min_feature)
        names, lo, hi = [], [], []
        if opts.pattern == "regular":
            # largest radial extent of a super-ellipse with equal semi-axes is 2^(1/2 - 1/p) L
            extent = max(1.0, 2.0 ** (0.5 - 1.0 / opts.p))
            top = l_max / extent
            if np.any(top <= l_min):
                raise InputError(f"engrave: {int((top <= l_min).sum())} cells are too small for p = {opts.p:g} "
                                 "patterns; use fewer cells")
            names += ["L1", "L2"]
            lo += [l_min, l_min]
            hi += [top, top]
        elif opts.pattern == "irregular":
            e_b = layout.boundary_distance
            s_max = 1.0 - 0.5 * min_feature / e_b
            s_min = np.minimum(0.5 * self.t / e_b, 0.5 * s_max)
            if np.any(s_max <= 0.05):
                raise InputError("engrave: cells are too small for irregular patterns with this min_feature; "
                                 "use fewer cells")
            names += ["s"]
            lo += [np.maximum(s_min, 0.02)]
            hi += [s_max]
            self.controls = pt.irregular_cells(layout.centers, layout.frames, layout.polygon_vertices,
                                               layout.polygon_offsets, order=opts.bspline_order)
        else:
            if contours is None:
                contours = [np.asarray(opts.outline, dtype=np.float64)]
            self.outline = pt.custom_outline(contours, seed=opts.seed)
            names += ["s_x"]
            lo += [l_min]
            hi += [l_max]
        if self.free_angle:
            half = 0.5 * np.pi / (opts.n_ellipsoids if opts.pattern == "regular" else 1)
            names += ["alpha"]
            lo += [self.alpha0 - half]
            hi += [self.alpha0 + half]
        self.pattern_names = list(names)
        self.n_pattern_vars = len(names)
        self.e = 0
        if opts.dual:
            a, b, n = layout.strut_segments()
            self.strut_centers, self.strut_frames, self.strut_half = pt.strut_frames(a, b, n)
            self.e = len(self.strut_half)
            ends = np.r_[layout.edges, np.column_stack([layout.boundary_cells, layout.boundary_cells])]
            w_hi = 0.5 * layout.boundary_distance[ends].min(axis=1)
            w_lo = np.minimum(np.maximum(0.5 * min_feature, 0.25 * self.t), 0.5 * w_hi)
            self.strut_lo, self.strut_hi = w_lo, w_hi
            self.strut_weight = np.ones(self.e) if strut_weight is None else strut_weight
            self.strut_L3 = np.full(self.e, STRUT_L3 * self.t)
        self.lower = np.concatenate([np.broadcast_to(v, (c,)) for v in lo] + ([self.strut_lo] if self.e else []))
        self.upper = np.concatenate([np.broadcast_to(v, (c,)) for v in hi] + ([self.strut_hi] if self.e else []))
        self.n = len(self.lower)
        # candidate pairs once, at the largest patterns the bounds allow (culling stays exact)
        self._pairs, self._strut_pairs = self._pairs_at(points, np.ones(self.n))

    # -- variables

    def physical(self, x: np.ndarray) -> np.ndarray:
        return self.lower + np.asarray(x) * (self.upper - self.lower)

    def unpack(self, x: np.ndarray) -> dict:
        """Parameters by name, each (c,) (struts: "strut_L1" (e,)), from normalized ``x``."""
        theta = self.physical(x)
        c = self.c
        out = {name: theta[k * c:(k + 1) * c] for k, name in enumerate(self.pattern_names)}
        if not self.free_angle and self.opts.pattern != "irregular":
            out["alpha"] = self.alpha0
        if self.e:
            out["strut_L1"] = theta[self.n_pattern_vars * c:]
        return out

    def uniform(self, lam: float) -> np.ndarray:
        """Normalized variables of the uniform layout: every pattern size at the fraction ``lam``
        of its range, angles at their reference; struts (dual) at ``lam`` times their relative
        strain-energy weight in [STRUT_WEIGHT_LOW, 1] (paper §4.2.3)."""
        x = np.empty(self.n)
        c = self.c
        for k, name in enumerate(self.pattern_names):
            x[k * c:(k + 1) * c] = 0.5 if name == "alpha" else lam
        if self.e:
            x[self.n_pattern_vars * c:] = lam * pt.strut_widths(self.strut_weight, STRUT_WEIGHT_LOW, 1.0)
        return x

    def _regular_L(self, p: dict) -> np.ndarray:
        return np.column_stack([p["L1"], p["L2"], np.full(self.c, REGULAR_L3 * self.t)])

    def _radius(self, x: np.ndarray) -> np.ndarray:
        """Culling radius (c,) of each pattern at normalized variables ``x`` (mesh units)."""
        p = self.unpack(x)
        if self.opts.pattern == "regular":
            return pt.regular_radius(self._regular_L(p), np.full(self.c, self.opts.p), self.phi_max)
        if self.opts.pattern == "irregular":
            return pt.irregular_radius(self.controls, p["s"], self.t, self.phi_max)
        return pt.custom_radius(self.outline, p["s_x"], CUSTOM_HALF_HEIGHT * self.t)

    def _pairs_at(self, points: np.ndarray, x: np.ndarray):
        """(point, pattern) and (point, strut) candidate pairs of ``points`` at sizes ``x``."""
        pairs = pt.candidate_pairs(points, self.layout.centers, self._radius(x))
        if not self.e:
            return pairs, None
        sr = pt.strut_radius(self.strut_half, self.unpack(x)["strut_L1"], self.strut_L3, self.phi_max)
        return pairs, pt.candidate_pairs(points, self.strut_centers, sr)

    # -- field and gradient

    def _pattern(self, p: dict, P: np.ndarray, ci: np.ndarray):
        """Pattern values (k,) and gradients (k, n_pattern_vars) in the design's variable order at
        the pair points ``P (k, 3)`` of patterns ``ci (k,)``."""
        L = self.layout
        if self.opts.pattern == "regular":
            v, g = pt.regular_pattern(P, ci, L.centers, L.frames, self._regular_L(p), p["alpha"],
                                      np.full(self.c, self.opts.p), self.opts.n_ellipsoids)
            cols = [0, 1] + ([3] if self.free_angle else [])
        elif self.opts.pattern == "irregular":
            v, g = pt.irregular_pattern(P, ci, L.centers, L.frames, self.controls, p["s"], self.t)
            cols = [0]
        else:
            v, g = pt.custom_pattern(P, ci, L.centers, L.frames, self.outline, p["s_x"], p["alpha"],
                                     CUSTOM_HALF_HEIGHT * self.t, flip=self.flip)
            cols = [0] + ([1] if self.free_angle else [])
        return v, np.ascontiguousarray(g[:, cols])

    def field(self, x: np.ndarray) -> pt.ImplicitField:
        """Phi at the design points (eq. 12, or eq. 14-16 for the dual design)."""
        return self._field(x, self.points, self.phi_shell, self._pairs, self._strut_pairs)

    def field_at(self, x: np.ndarray, points: np.ndarray, phi_shell: np.ndarray) -> pt.ImplicitField:
        """Phi of design ``x`` at other ``points (q, 3)`` with shell values ``phi_shell (q,)``."""
        return self._field(x, points, phi_shell, *self._pairs_at(points, x))

    def _field(self, x, points, phi_shell, pairs, strut_pairs) -> pt.ImplicitField:
        p = self.unpack(x)
        pi, ci = pairs
        v, g = self._pattern(p, points[pi], ci)
        if not self.e:
            return pt.engrave(phi_shell, pi, ci, v, g)
        si, ei = strut_pairs
        sv, sg = pt.strut_pattern(points[si], ei, self.strut_centers, self.strut_frames, self.strut_half,
                                  p["strut_L1"], self.strut_L3)
        return pt.dual_engrave(phi_shell, pi, ci, v, g, si, ei, sv, sg[:, :1], self.c,
                               far_value=-self.phi_max)

    def gradient(self, fld: pt.ImplicitField, weights: np.ndarray) -> np.ndarray:
        """sum_q weights_q dPhi_q / dx (n,) for normalized x (chain rule through the bounds)."""
        owners = self.c + self.e
        G = pt.parameter_gradient(fld, weights, owners)               # (owners, ncol)
        c = self.c
        parts = [G[:c, k] for k in range(self.n_pattern_vars)]
        if self.e:
            parts.append(G[c:, 0])
        return np.concatenate(parts) * (self.upper - self.lower)


def protected_region(problem, model, thickness: float):
    """A function ``(k, 3) points -> (k,)``: ``reach - d`` with ``d`` the distance of each point
    (mesh units) to the nearest mid-surface vertex that a load or support selects and ``reach =
    PROTECT_MARGIN x thickness`` plus the longest mesh edge (positive within reach; -reach
    beyond 2 reach); None when nothing is selected. ``min(phi_shell, this)`` is the protected
    wall, kept whatever the design: a load then acts on material in the optimized part, its
    un-engraved start and their solid checks alike (on a hole the check moves the force onto what
    remains, and e/e0 then compares different loads)."""
    V, F = model.domain.V, model.domain.F
    picked = np.zeros(len(V), dtype=bool)
    items = [(f"supports[{i}] '{s.name}'", s.selector) for i, s in enumerate(problem.supports)]
    items += [(f"loads[{i}] '{ld.name}'", ld.selector) for i, ld in enumerate(problem.loads) if ld.selector is not None]
    for where, selector in items:
        sel = _select(problem, model, selector, where)
        picked |= sel.vertices
        if sel.faces.any():
            picked[F[sel.faces].ravel()] = True
    if not picked.any():
        return None
    E = mesh_edges(F)[0]
    reach = PROTECT_MARGIN * float(thickness) + float(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1).max())
    tree = cKDTree(V[picked])

    def margin(points):
        d = tree.query(np.asarray(points, dtype=np.float64), distance_upper_bound=2.0 * reach)[0]
        return reach - np.minimum(d, 2.0 * reach)

    return margin


def protected_wall(guard, points: np.ndarray, phi_shell: np.ndarray) -> np.ndarray:
    """``min(phi_shell, guard(points))`` (k,): the wall ``protected_region`` keeps, cut off at the
    region's edge; ``max`` of it with a design's Phi keeps the wall whole near loads and supports."""
    return np.minimum(phi_shell, guard(points))


def layout_subset(layout: VoronoiLayout, keep: np.ndarray) -> VoronoiLayout:
    """The cells ``keep (c,) bool`` of a layout, renumbered; Delaunay edges and boundary struts of
    dropped cells go with them."""
    keep = np.asarray(keep, dtype=bool)
    new_id = np.full(len(keep), -1, dtype=np.int64)
    new_id[keep] = np.arange(int(keep.sum()))
    counts = np.diff(layout.polygon_offsets)
    owner = np.repeat(np.arange(len(keep)), counts)
    edges = layout.edges[keep[layout.edges].all(axis=1)]
    bkeep = keep[layout.boundary_cells]
    skeep = keep[layout.sample_cell]
    return VoronoiLayout(centers=layout.centers[keep], normals=layout.normals[keep], frames=layout.frames[keep],
                         areas=layout.areas[keep], polygon_vertices=layout.polygon_vertices[keep[owner]],
                         polygon_offsets=np.r_[0, np.cumsum(counts[keep])].astype(np.int64),
                         boundary_distance=layout.boundary_distance[keep], edges=new_id[edges],
                         boundary_cells=new_id[layout.boundary_cells[bkeep]],
                         boundary_points=layout.boundary_points[bkeep], samples=layout.samples[skeep],
                         sample_cell=new_id[layout.sample_cell[skeep]], iterations=layout.iterations)


def usable_cells(layout: VoronoiLayout, opts: EngraveOptions, thickness: float, min_feature: float) -> np.ndarray:
    """(c,) bool: cells whose largest allowed pattern (eq. 11, e_b - epsilon / 2) exceeds the
    smallest (half the thickness) by ``USABLE_MARGIN``, allowing for the corners of a regular
    pattern's super-ellipses. Slivers at an open boundary or a re-entrant corner fail this."""
    extent = max(1.0, 2.0 ** (0.5 - 1.0 / opts.p)) if opts.pattern == "regular" else 1.0
    l_max = layout.boundary_distance - 0.5 * min_feature
    return l_max > USABLE_MARGIN * extent * 0.5 * thickness


# ------------------------------------------------------------------------------------------------
# grid, supports and loads


def _select(problem, model, sel, where):
    return select_in(problem, sel, model.domain, where)


def shell_grid(V: np.ndarray, F: np.ndarray, thickness: float, cell: float, eta: float, n: int
               ) -> tuple[HexGrid, object, np.ndarray]:
    """Super-element grid (mesh units) over the shell of ``thickness`` around ``(V, F)``, its
    background nodes with ``n`` sub-cubes per edge and phi_shell at them.

    A cell is active when some background node of it lies within the smoothed shell
    (phi_shell > -eta), i.e. where H(phi_shell) > alpha.
    """
    margin = 0.5 * thickness + eta + 1.5 * cell
    lo = V.min(axis=0) - margin
    shape = np.maximum(np.ceil((V.max(axis=0) + margin - lo) / cell).astype(np.int64), 1)
    centres = lo + (np.stack(np.meshgrid(*[np.arange(s) for s in shape], indexing="ij"), axis=-1)
                    .reshape(-1, 3) + 0.5) * cell
    reach = 0.5 * thickness + eta + 0.5 * np.sqrt(3.0) * cell
    tri = TriangleGrid(V, F, band=reach + 1e-9 * cell)
    near = tri.query(centres)[2] >= 0
    grid = hex_grid(lo, cell, shape, near.reshape(tuple(shape)))
    bg = background_nodes(grid, n)
    band = 0.5 * thickness + eta + cell / n
    phi = shell_implicit(V, F, thickness, bg.points, band=band)
    keep = (phi[bg.cell_nodes] > -eta).any(axis=1)
    # cells joined to the rest by an edge or a corner only would hinge (a singular stiffness):
    # keep the largest face-connected piece
    mask = np.zeros(tuple(shape), dtype=bool)
    mask[tuple(grid.cells[keep].T)] = True
    label, count = ndimage.label(mask)
    if count > 1:
        biggest = np.argmax(np.bincount(label.ravel())[1:]) + 1
        keep &= label[tuple(grid.cells.T)] == biggest
    if not keep.all():
        active = np.zeros(tuple(shape), dtype=bool)
        active[tuple(grid.cells[keep].T)] = True
        grid = hex_grid(lo, cell, shape, active)
        old = bg
        bg = background_nodes(grid, n)
        # the fine lattice is the same: look the values up by lattice index
        phi = phi[np.searchsorted(old.lattice, bg.lattice)]
    return grid, bg, phi


def _si_grid(grid: HexGrid, to_si: float) -> HexGrid:
    return hex_grid(grid.origin * to_si, grid.spacing * to_si, grid.shape, grid.active)


def _support_points(V: np.ndarray, F: np.ndarray, vmask: np.ndarray, fmask: np.ndarray, step: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Points (mesh units) that stand for a selection, and the mid-surface normal at each: its
    vertices, points ``step`` apart along the mesh edges with both ends selected and the centroids
    of the selected faces, so a selected line or patch is held all along."""
    vn = vertex_normals(V, F)
    pts, nrm = [V[vmask]], [vn[vmask]]
    E = mesh_edges(F)[0]
    E = E[vmask[E].all(axis=1)]
    if len(E):
        length = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
        k = np.maximum(np.ceil(length / step).astype(np.int64), 1)
        e = np.repeat(np.arange(len(E)), k)
        t = (np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k) + 0.5) / k[e]
        pts.append(V[E[e, 0]] + t[:, None] * (V[E[e, 1]] - V[E[e, 0]]))
        nrm.append(vn[E[e, 0]] + t[:, None] * (vn[E[e, 1]] - vn[E[e, 0]]))
    if fmask.any():
        pts.append(V[F[fmask]].mean(axis=1))
        nrm.append(face_normals(V, F)[fmask])
    nrm = np.vstack(nrm)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    return np.vstack(pts), nrm


def grid_supports(problem, model, grid_si: HexGrid, step: float, notes: list) -> sp.csr_matrix:
    """Support springs (ndof, ndof), unit stiffness: ``sum_p sum_c w_p w_p^T`` over the translation
    components ``c`` each support fixes, ``w_p`` the trilinear weights (``trilinear_weights``) of
    point ``p``: the selection's points on the mid-surface (``_support_points``) and their copies
    ``SUPPORT_WALL_FRACTION x t / 2`` along both normals, so a support holds the wall through its
    thickness where it is, as the solid check does, whatever the grid's alignment.
    ``GridAnalysis`` scales them to a penalty ``SUPPORT_PENALTY`` times the solid's stiffness."""
    to_si = problem.length_to_si
    V, F = model.domain.V, model.domain.F
    half = 0.5 * SUPPORT_WALL_FRACTION * float(problem.thickness)
    rows, cols, vals = [], [], []
    for i, s in enumerate(problem.supports):
        sel = _select(problem, model, s.selector, f"supports[{i}] '{s.name}'")
        comps = [d for d in s.dofs if d < 3]
        if len(comps) < len(s.dofs):
            notes.append(f"support '{s.name}': the solid grid has no rotations; holding its translations through "
                         "the wall holds rotations too")
        if not comps:
            continue
        mid, normal = _support_points(V, F, sel.vertices, sel.faces, step)
        pts = np.vstack([mid, mid + half * normal, mid - half * normal])
        nodes, w = trilinear_weights(grid_si, pts * to_si)
        ww = w[:, :, None] * w[:, None, :]                                   # (k, 8, 8)
        for c in comps:
            dof = 3 * nodes + c
            rows.append(np.broadcast_to(dof[:, :, None], ww.shape).ravel())
            cols.append(np.broadcast_to(dof[:, None, :], ww.shape).ravel())
            vals.append(ww.ravel())
    if not rows:
        raise UnsolvableError(f"{problem.path.name}: supports: no support fixes a translation; the grid model "
                              "would be free to move (add [[supports]] with fix = \"pin\" or \"all\")")
    S = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(grid_si.ndof, grid_si.ndof))
    S.sum_duplicates()
    S.eliminate_zeros()
    return S


def grid_loads(problem, model, grid_si: HexGrid) -> dict[str, np.ndarray]:
    """Load vector (ndof,) in N of each load case on the grid: each load's force per mid-surface
    face (traction x area, -p n x area, or a total force by area) spread by the trilinear shape
    functions at the face's quadrature points (fem.superelement.face_loads); a force on a selection
    without faces is split equally over its vertices (point_loads)."""
    file = problem.path.name
    to_si = problem.length_to_si
    V, F = model.domain.V, model.domain.F
    Vsi = V * to_si
    areas = face_areas(Vsi, F)
    normals = face_normals(Vsi, F)
    out: dict[str, np.ndarray] = {}
    for i, ld in enumerate(problem.loads):
        where = f"loads[{i}] '{ld.name}'"
        if ld.kind == "gravity":
            raise InputError(f"{file}: {where}: gravity depends on the engraved volume, which this version does "
                             "not differentiate; use a force or traction instead")
        sel = _select(problem, model, ld.selector, where)
        fm = sel.faces
        if ld.kind == "force":
            total = np.asarray(ld.value, dtype=np.float64)
            if fm.any():
                ff = total[None, :] * (areas[fm] / areas[fm].sum())[:, None]
                f = face_loads(grid_si, Vsi, F[fm], ff)
            else:
                verts = np.flatnonzero(sel.vertices)
                f = point_loads(grid_si, Vsi[verts], np.tile(total / len(verts), (len(verts), 1)))
        else:
            if not fm.any():
                raise SelectionError(f"{file}: {where}.select: {ld.selector.text} selects no face; a {ld.kind} "
                                     "acts on faces (use a force for points)")
            if ld.kind == "traction":
                ff = np.asarray(ld.value, dtype=np.float64)[None, :] * areas[fm, None]
            else:
                ff = -float(ld.value) * normals[fm] * areas[fm, None]
            f = face_loads(grid_si, Vsi, F[fm], ff)
        out[ld.case] = out.get(ld.case, 0.0) + f
    if not out or not any(np.any(f) for f in out.values()):
        raise InputError(f"{file}: loads: the problem has no load (add a [[loads]] table)")
    return out


def _orientation_field(V: np.ndarray, F: np.ndarray, layout: VoronoiLayout, band: float) -> np.ndarray:
    """Angles alpha (c,) of eq. 10 from the smoothest cross field on the mid-surface (aligned with
    the boundary where there is one), read at the face under each pattern center."""
    from ...fields.cross import boundary_aligned_constraints, complete_cross_field

    direction, fixed = boundary_aligned_constraints(V, F)
    field_dir = complete_cross_field(V, F, direction, fixed if fixed.any() else None)
    _, _, face = TriangleGrid(V, F, band=band).query(layout.centers)
    face = np.where(face >= 0, face, 0)
    return rotation_from_directions(layout.frames, field_dir[face])


#: Mirror partners farther apart than this fraction of the cell spacing (after the symmetric
#: layout) mean the mid-surface is not symmetric about the plane.
MIRROR_TOL = 0.25


def _layout(problem, opts: EngraveOptions, V: np.ndarray, F: np.ndarray, notes: list, step):
    """The Voronoi layout (§4.2.1): Lloyd's CVT of ``cells`` sites, or the user's ``centers`` kept
    where they are; with ``symmetry``, the sites on the plane's positive side mirrored (and those
    near it moved onto it). Returns the layout, the mirror partner of each cell (or None) and
    the mirror angles g (``mirror_angles``)."""
    file = problem.path.name
    if opts.centers is not None:
        step(f"layout: Voronoi cells of the {len(opts.centers)} given centres")
        layout = restricted_voronoi(V, F, len(opts.centers), seed=opts.seed, sites=np.asarray(opts.centers))
    else:
        step(f"layout: restricted centroidal Voronoi tessellation with {opts.cells} cells")
        layout = restricted_voronoi(V, F, opts.cells, seed=opts.seed)
    if opts.symmetry is None:
        return layout, None, None
    point, normal = np.asarray(opts.symmetry.point), np.asarray(opts.symmetry.normal)
    normal = normal / np.linalg.norm(normal)
    spacing = float(np.sqrt(face_areas(V, F).sum() / len(layout.centers)))
    sites = symmetric_sites(layout.centers, point, normal, MIRROR_TOL * spacing)
    if len(sites) < 2:
        raise InputError(f"{file}: optimize.symmetry: fewer than 2 pattern centres lie on the plane's positive "
                         "side; check the plane's point and normal")
    layout = restricted_voronoi(V, F, len(sites), seed=opts.seed, sites=sites)
    partner, dist = mirror_partners(layout.centers, point, normal)
    if np.any(partner[partner] != np.arange(len(partner))) or np.any(dist > MIRROR_TOL * spacing):
        raise InputError(f"{file}: optimize.symmetry: the mid-surface is not mirror-symmetric about this plane "
                         f"(a centre's mirror image is {dist.max():.3g} {problem.units} from the nearest centre); "
                         "fix the plane or remove symmetry")
    notes.append(f"symmetry: {len(sites)} pattern centres mirrored about the plane through "
                 f"{[round(float(v), 6) for v in point]} with normal {[round(float(v), 6) for v in normal]}")
    return layout, partner, mirror_angles(layout, partner, point, normal)


def _user_orientation(problem, opts: EngraveOptions, V: np.ndarray, F: np.ndarray, layout: VoronoiLayout,
                      band: float) -> np.ndarray:
    """Angles alpha (c,) of eq. 10 that turn each pattern's x axis onto the user's direction:
    ``direction`` (global) or ``direction_file`` (one ``x y z`` row per mesh face, read at the face
    under each centre), projected on the cell's tangent plane (``rotation_from_directions``)."""
    file = problem.path.name
    if opts.direction is not None:
        d = np.broadcast_to(np.asarray(opts.direction, dtype=np.float64), (len(layout.centers), 3))
    else:
        path = problem.path.parent / opts.direction_file
        try:
            rows = np.loadtxt(path, delimiter=None if "," not in path.read_text()[:4096] else ",", ndmin=2,
                              comments="#")
        except (OSError, ValueError) as e:
            raise InputError(f"{file}: optimize.direction_file: {opts.direction_file}: not a readable table of "
                             f"x y z rows ({e}); write one direction per mesh face") from None
        if rows.shape != (len(F), 3) or not np.all(np.isfinite(rows)):
            raise InputError(f"{file}: optimize.direction_file: {opts.direction_file} has {rows.shape[0]} rows of "
                             f"{rows.shape[1] if rows.ndim == 2 else 0} numbers; write {len(F)} rows x y z, one per "
                             "mesh face")
        _, _, face = TriangleGrid(V, F, band=band).query(layout.centers)
        d = rows[np.where(face >= 0, face, 0)]
    tangent = d - np.einsum("ck,ck->c", d, layout.normals)[:, None] * layout.normals
    alpha = rotation_from_directions(layout.frames, d)
    return np.where(np.linalg.norm(tangent, axis=1) > 1e-9 * np.linalg.norm(d, axis=1), alpha, 0.0)


class Tying:
    """Design variables shared between mirror partners (``symmetry``): the full normalized vector
    is x = T x_r + b, ``T (n, n_r)`` sparse; gradients reduce as T^T g. The identity without a
    plane of symmetry. Sizes (and strut widths) of a partner equal its representative's; a free
    angle maps as alpha_m = g - alpha_r (a reflection reverses the sense of rotation), which in
    normalized variables is x_m = 1 - x_r once the partner's reference angle is g - alpha0_r;
    on-plane cells keep x = 1/2 (alpha = g / 2)."""

    def __init__(self, n: int, T: sp.csr_matrix | None = None, b: np.ndarray | None = None,
                 representatives: np.ndarray | None = None):
        self.T, self.b, self.representatives = T, b, representatives
        self.n = n if T is None else T.shape[1]

    def expand(self, x_r: np.ndarray) -> np.ndarray:
        return np.asarray(x_r) if self.T is None else self.T @ x_r + self.b

    def reduce(self, g: np.ndarray) -> np.ndarray:
        return g if self.T is None else self.T.T @ g

    def restrict(self, x: np.ndarray) -> np.ndarray:
        """The reduced variables of a full vector that already is symmetric (its representatives')."""
        return np.asarray(x) if self.T is None else np.asarray(x)[self.representatives]


def mirror_tying(design: "PatternDesign", layout: VoronoiLayout, partner: np.ndarray) -> Tying:
    """The :class:`Tying` of a mirror-symmetric layout: cell i's representative is min(i,
    partner[i]); struts (a, b) pair with (partner[a], partner[b]) where that edge exists."""
    c = design.c
    rep_cell = np.minimum(np.arange(c), partner)
    on_plane = partner == np.arange(c)
    if design.opts.pattern == "custom":
        # the partner draws the outline mirrored: its pattern is the reflection of its
        # representative's, whatever the drawing's own symmetry (alpha_m = g - alpha_r still holds)
        design.flip = np.where(rep_cell != np.arange(c), -1.0, 1.0)
    rows, cols, vals = [], [], []
    b = np.zeros(design.n)
    for k, name in enumerate(design.pattern_names):
        idx = k * c + np.arange(c)
        rep = k * c + rep_cell
        if name == "alpha":
            mirrored = idx != rep
            fixed = on_plane
            sign = np.where(mirrored, -1.0, 1.0)
            b[idx[mirrored]] = 1.0
            b[idx[fixed]] = 0.5
            keep = ~fixed
            rows.append(idx[keep]), cols.append(rep[keep]), vals.append(sign[keep])
        else:
            rows.append(idx), cols.append(rep), vals.append(np.ones(c))
    if design.e:
        ends = np.r_[layout.edges, np.column_stack([layout.boundary_cells, layout.boundary_cells])]
        key = {tuple(e): j for j, e in enumerate(np.sort(ends, axis=1).tolist())}
        mate = np.array([key.get(tuple(sorted((int(partner[a]), int(partner[q])))), j)
                         for j, (a, q) in enumerate(ends.tolist())], dtype=np.int64)
        base = design.n_pattern_vars * c
        idx = base + np.arange(design.e)
        rep = base + np.minimum(np.arange(design.e), mate)
        rows.append(idx), cols.append(rep), vals.append(np.ones(design.e))
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    used = np.unique(cols)
    remap = np.full(design.n, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    T = sp.csr_matrix((vals, (rows, remap[cols])), shape=(design.n, len(used)))
    return Tying(design.n, T, b, used)


def mirror_angles(layout: VoronoiLayout, partner: np.ndarray, point: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """g (c,) of each cell: the angle, in the partner's frame, of the reflected x axis of the
    cell's frame, so that a pattern turned by alpha mirrors onto its partner turned by g - alpha."""
    fx = mirror(layout.frames[:, 0], np.zeros(3), normal)
    fm = layout.frames[partner]
    return np.arctan2(np.einsum("ck,ck->c", fx, fm[:, 1]), np.einsum("ck,ck->c", fx, fm[:, 0]))


# ------------------------------------------------------------------------------------------------
# the analysis of one design


class GridVolume:
    """The volume of a design on the grid (eq. 24) without its stiffness: what a preview needs."""

    def __init__(self, grid_si: HexGrid, bg, n: int, eta: float):
        self.grid, self.bg, self.n, self.eta = grid_si, bg, n, float(eta)
        self.v_b = grid_si.cell_volume / n ** 3
        self.n_supported_nodes = None
        self.solver = {"name": "none", "iterations": 0, "relative_residual": None}

    def volume(self, phi: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """Volume (m^3, eq. 24), H (q,) and Hbar (m, n^3) of implicit values ``phi (q,)`` (mesh units
        scaled to the Heaviside's ``eta``)."""
        H = heaviside(phi, self.eta, HEAVISIDE_FLOOR)
        hbar = subcube_density(H, self.bg)
        return float(hbar.sum() * self.v_b), H, hbar


class GridAnalysis(GridVolume):
    """Compliance, volume and their gradients with respect to the implicit values at the
    background nodes, for one grid, supports and load set (paper 000 eq. 22-28)."""

    def __init__(self, grid_si: HexGrid, bg, n: int, youngs_modulus: float, poisson_ratio: float,
                 supports: sp.csr_matrix, loads: dict[str, np.ndarray], eta: float, incompatible: bool = True,
                 thickness_si: float | None = None):
        super().__init__(grid_si, bg, n, eta)
        # the coarsest multigrid cells no coarser than about the wall (GMG_COARSEST_CELL_THICKNESS)
        self.gmg_levels = MAX_LEVELS if thickness_si is None else 1 + max(1, int(np.ceil(
            np.log2(GMG_COARSEST_CELL_THICKNESS * thickness_si / float(grid_si.spacing.max())) - 1e-9)))
        self.stiffness = SuperElementStiffness(grid_si, n, youngs_modulus, poisson_ratio, incompatible=incompatible)
        self.loads = {k: np.asarray(v, dtype=np.float64) for k, v in loads.items()}
        # support springs in the stiffness' own pattern (they couple nodes of one cell only), scaled so
        # that the stiffest spring is SUPPORT_PENALTY times a solid node's diagonal
        full = self.stiffness.matrix(np.ones((grid_si.n_elements, n ** 3)))
        full.sort_indices()
        ndof = full.shape[0]
        keys = np.repeat(np.arange(ndof, dtype=np.int64), np.diff(full.indptr)) * ndof + full.indices
        S = sp.coo_matrix(supports)
        wanted = S.row.astype(np.int64) * ndof + S.col
        at = np.searchsorted(keys, wanted)
        if np.any(at >= keys.size) or np.any(keys[np.minimum(at, keys.size - 1)] != wanted):
            raise InputError("support springs reach outside the grid's stiffness pattern")
        diag = S.diagonal()
        scale = SUPPORT_PENALTY * float(np.median(full.diagonal())) / float(diag.max())
        self._springs = np.bincount(at, weights=S.data * scale, minlength=full.nnz)
        self.n_supported_nodes = int(np.count_nonzero(diag.reshape(-1, 3).any(axis=1)))
        # dV/dH at the background nodes (eq. 24, 28): constant
        self.dV_dH = subcube_density_adjoint(np.full((grid_si.n_elements, n ** 3), self.v_b), bg)
        self.mg: GridMultigrid | None = None
        self.previous: dict[str, np.ndarray] = {}
        self.solver = {"name": "gmg-cg", "iterations": 0, "relative_residual": 0.0}

    def solve(self, hbar: np.ndarray, times: dict) -> tuple[float, dict]:
        """Compliance (J, sum over the load cases) and the full displacement (ndof,) per case."""
        t0 = time.perf_counter()
        K = self._supported_matrix(hbar)
        if self.mg is None:
            self.mg = GridMultigrid(K, self.grid.node_shape, self.grid.node_index, 3, max_levels=self.gmg_levels)
        else:
            self.mg.update(K)
        t1 = time.perf_counter()
        times["assemble"] = times.get("assemble", 0.0) + t1 - t0
        total, disp = 0.0, {}
        worst, its = 0.0, 0
        for case, b in self.loads.items():
            x, info = self.mg.solve(b, x0=self.previous.get(case), rtol=SOLVE_RTOL)
            if not info.converged:
                raise UnsolvableError(f"the grid model did not converge (relative residual {info.relative_residual:.2e} "
                                      "after GMG-CG); check that the supports hold the part")
            self.previous[case] = x
            total += float(b @ x)
            disp[case] = x
            worst, its = max(worst, info.relative_residual), its + info.iterations
        self.solver = {"name": "gmg-cg", "iterations": its, "relative_residual": worst,
                       "levels": self.mg.level_dofs}
        times["solve"] = times.get("solve", 0.0) + time.perf_counter() - t1
        return total, disp

    def _supported_matrix(self, hbar: np.ndarray):
        """The stiffness (ndof, ndof) plus the support springs (``grid_supports``): a penalty, so
        supports sit where they are rather than on the nearest grid nodes, and the multigrid
        coarsens the whole active lattice (eliminating supported DOFs gave an exactly singular
        coarse level on the chair example)."""
        K = self.stiffness.matrix(hbar)
        K.sort_indices()
        K.data += self._springs
        return K

    def compliance_gradient_H(self, disp: dict, hbar: np.ndarray) -> np.ndarray:
        """dC/dH (q,) at the background nodes for the displacements ``disp`` that ``solve(hbar)``
        returned: eq. 27 per sub-cube, then the adjoint of the sub-cube averaging."""
        d_hbar = None
        dofs = self.grid.element_dofs
        for u in disp.values():
            g = self.stiffness.compliance_sensitivity(hbar, u[dofs])
            d_hbar = g if d_hbar is None else d_hbar + g
        return subcube_density_adjoint(d_hbar, self.bg)

    def element_energy(self, hbar: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Strain energy (m,) J per super element, 1/2 u_e^T K_e u_e."""
        ue = u[self.grid.element_dofs]
        Ke = self.stiffness.element_matrices(hbar)
        return 0.5 * np.einsum("ea,eab,eb->e", ue, Ke, ue)


# ------------------------------------------------------------------------------------------------
# output solid


def engraved_solid(design: PatternDesign, x: np.ndarray, grid_mesh: HexGrid, n: int, V: np.ndarray,
                   F: np.ndarray, thickness: float, eta: float, notes: list, guard=None, shell=None
                   ) -> tuple[np.ndarray, np.ndarray, bool]:
    """The engraved part (mesh units): Phi of design ``x`` on the background lattice refined
    ``OUTPUT_REFINE`` times (while it fits in ``OUTPUT_MAX_NODES``), marching cubes at 0,
    the largest connected piece, outward oriented. Returns V, F and whether it is watertight.
    ``design = None``: the un-engraved shell, phi_shell alone, on the same lattice. ``shell``:
    (background nodes, phi_shell) of ``shell_grid``, reused when the lattice is not refined."""
    from skimage.measure import marching_cubes

    from ...geometry.intersect import is_watertight
    from ...geometry.repair import merge_duplicate_vertices, remove_degenerate_faces
    from ...geometry.topology import connected_components_faces

    refine = OUTPUT_REFINE
    while refine > 1 and np.prod(grid_mesh.shape * n * refine + 1.0) > OUTPUT_MAX_NODES:
        refine -= 1
    m = n * refine
    if refine == 1 and shell is not None:
        bg, phi_s = shell          # the analysis' own lattice and phi_shell (shell_grid): the same values
    else:
        bg = background_nodes(grid_mesh, m)
        phi_s = shell_implicit(V, F, thickness, bg.points, band=0.5 * thickness + eta + grid_mesh.spacing[0] / m)
    near = phi_s > -eta
    phi = phi_s.copy()
    if design is not None:
        phi[near] = design.field_at(x, bg.points[near], phi_s[near]).phi
    if guard is not None and design is not None:
        phi[near] = np.maximum(phi[near], protected_wall(guard, bg.points[near], phi_s[near]))
    # exact zeros would put marching-cubes vertices on lattice nodes (degenerate triangles)
    phi[phi == 0.0] = -1e-12 * thickness
    fine_shape = tuple(int(s) for s in grid_mesh.shape * m + 1)
    vol = np.full(int(np.prod(fine_shape)), -0.5 * thickness)
    vol[bg.lattice] = phi
    vol = np.pad(vol.reshape(fine_shape), 1, constant_values=-0.5 * thickness)
    h = float(grid_mesh.spacing[0]) / m
    for offset in SOLID_LEVEL_OFFSETS:
        # two sheets meeting at a saddle of the trilinear interpolant share a lattice edge and give a
        # non-manifold edge (2 of 525k on the catenoid); a level nudged by 1e-6 t separates them
        verts, faces, _, _ = marching_cubes(vol, level=offset * thickness, spacing=(h, h, h))
        Vs = np.asarray(verts, dtype=np.float64) + grid_mesh.origin - h
        Fs = np.asarray(faces, dtype=np.int64)
        Vs, Fs, _ = merge_duplicate_vertices(Vs, Fs, tol=0.0)
        Fs = remove_degenerate_faces(Vs, Fs)[0]
        if len(Fs) == 0:
            raise UnsolvableError("engrave: the engraved design has no material left at the zero level")
        comp = connected_components_faces(Fs)
        sizes = np.bincount(comp)
        pieces = len(sizes)
        Fs = Fs[comp == np.argmax(sizes)]
        used = np.unique(Fs)
        remap = np.full(len(Vs), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        Vs, Fs = Vs[used], remap[Fs]
        tight = is_watertight(Fs)
        if tight:
            break
    if offset != 0.0:
        notes.append(f"marching cubes at level {offset:g} t instead of 0: the zero level had non-manifold edges")
    if pieces > 1:
        notes.append(f"the engraved solid had {pieces} pieces; kept the largest ({len(Fs)} of "
                     f"{int(sizes.sum())} triangles)")
    if signed_volume(Vs, Fs) < 0:
        Fs = Fs[:, ::-1].copy()
    if not tight:
        notes.append("the marching-cubes solid is not watertight (open or non-manifold edges)")
    return Vs, Fs, tight


# ------------------------------------------------------------------------------------------------
# the optimization


def _metrics(compliance: float, volume: float, density: float, disp: dict | None) -> dict:
    md = None
    if disp:
        md = max(float(np.linalg.norm(u.reshape(-1, 3), axis=1).max()) for u in disp.values())
    return {"compliance": compliance, "max_displacement": md, "max_von_mises": None, "volume": volume,
            "mass": volume * density, "safety_factor": None}


def uniform_fraction(volume, target: float, low: tuple[float, float], high: tuple[float, float],
                     tol: float) -> float:
    """The size fraction lam in [0, 1] whose uniform design has ``volume(lam)`` = ``target``
    (m^3), by Brent's method (``scipy.optimize.brentq``: superlinear on the smooth, monotone volume
    of eq. 24) between the brackets ``low`` = (lam, volume) below the target and ``high`` above
    it, to ``tol`` in lam. A bracket end whose volume already meets the target is returned."""
    from scipy.optimize import brentq

    if low[1] >= target:
        return low[0]
    return float(brentq(lambda lam: volume(lam) - target, min(low[0], high[0]), max(low[0], high[0]),
                        xtol=tol, rtol=4 * np.finfo(float).eps))


def optimize(problem, progress=None, checkpoint: Path | None = None, resume: bool = False,
             preview: bool = False) -> EngraveResult:
    """Stiffest engraving of the shell's patterns at a volume budget (paper 000).

    ``preview``: the layout and the uniform start only, with no analysis (no e0, no compliance:
    None in the metrics) and no iteration -- ``stressform run --preview``.

    ``checkpoint``: file written after every GCMMA outer iteration; with ``resume`` the run
    continues from it when it belongs to the same problem and mesh (the layout, grid and start are
    recomputed: they are deterministic), else starts over with a note in ``notes``.

    Returns an :class:`EngraveResult`; raises InputError (exit 2) on bad options or geometry and
    UnsolvableError (exit 3) when the supports do not hold the part.
    """
    step = progress or (lambda msg: None)
    t_start = time.perf_counter()
    file = problem.path.name
    if problem.offset != "mid":
        raise InputError(f"{file}: geometry.offset = \"{problem.offset}\": engrave cuts its patterns through a wall "
                         "centred on the mid-surface in this version; remove the key (a flat sheet's wall is "
                         "flat on both faces anyway)")
    if problem.kind != "shell":
        raise InputError(f"{file}: optimize.method: 'engrave' engraves shells; set geometry.kind = \"shell\"")
    opts = method_options(problem, EngraveOptions)
    contours = custom_contours(opts, problem.path) if opts.pattern == "custom" else None
    check_outline(opts, file, problem.path, loops=contours)
    notes: list[str] = []
    timings: dict = {}
    to_si = problem.length_to_si
    t = float(problem.thickness)
    mat = problem.material

    t0 = time.perf_counter()
    model = build_model(problem)
    V, F = model.domain.V, model.domain.F
    cell = opts.resolution if opts.resolution is not None else DEFAULT_RESOLUTION_THICKNESS * t
    n = opts.ratio
    spacing_bg = cell / n
    eta = opts.eta if opts.eta is not None else min(spacing_bg, 0.4 * t)
    if eta >= MAX_ETA_THICKNESS * t + 1e-12 and opts.eta is not None:
        raise InputError(f"{file}: optimize.eta: the Heaviside half-width {eta:g} must stay below "
                         f"{MAX_ETA_THICKNESS:g} x the thickness ({MAX_ETA_THICKNESS * t:g} {problem.units})")
    min_feature = opts.min_feature if opts.min_feature is not None else DEFAULT_MIN_FEATURE_M / to_si
    if cell > t * 1.5:
        notes.append(f"resolution {cell:g} {problem.units} is coarser than the wall ({t:g}): the grid resolves "
                     "the thickness with few background cubes")
    timings["mesh"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    layout, partner, g_mirror = _layout(problem, opts, V, F, notes, step)
    n_cells = len(layout.centers)
    usable = usable_cells(layout, opts, t, min_feature)
    if partner is not None:
        usable &= usable[partner]                 # a pattern and its mirror image go together
    if not usable.all():
        if usable.sum() < 2:
            raise InputError(f"{file}: optimize.cells: only {int(usable.sum())} of {n_cells} Voronoi cells are "
                             f"large enough for a pattern (min_feature {min_feature:g}, thickness {t:g}); use fewer cells")
        notes.append(f"{int((~usable).sum())} of {n_cells} Voronoi cells are too small for a pattern "
                     "(eq. 11: e_b - min_feature / 2 below the smallest size); they get no "
                     + ("island (void but for the struts of their neighbours)" if opts.dual else "hole"))
        if partner is not None:
            new = np.cumsum(usable) - 1
            partner, g_mirror = new[partner[usable]], g_mirror[usable]
        layout = layout_subset(layout, usable)
    band = float(np.sqrt(face_areas(V, F).sum() / n_cells))
    alpha0 = None
    if opts.orientation == "field":
        alpha0 = _orientation_field(V, F, layout, band=band)
    elif opts.orientation == "user":
        alpha0 = _user_orientation(problem, opts, V, F, layout, band)
    elif partner is not None and opts.pattern != "irregular":
        # free angles with a mirror: the partner's reference is the reflection of its representative's
        rep = np.minimum(np.arange(len(partner)), partner)
        alpha0 = np.where(partner == np.arange(len(partner)), 0.5 * g_mirror,
                          np.where(rep == np.arange(len(partner)), 0.0, g_mirror[rep]))
    timings["layout"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    step(f"grid: super elements of {cell:g} {problem.units}, 1:{n ** 3} background cubes")
    grid_mesh, bg, phi_shell = shell_grid(V, F, t, cell, eta, n)
    grid = _si_grid(grid_mesh, to_si)
    bg_points = bg.points              # mesh units (bg was built on grid_mesh)
    near = phi_shell > -eta
    if preview:                         # no analysis: no supports and loads on the grid either
        analysis = GridVolume(grid, bg, n, eta)
    else:
        springs = grid_supports(problem, model, grid, 0.5 * cell, notes)
        loads = grid_loads(problem, model, grid)
        analysis = GridAnalysis(grid, bg, n, mat.youngs_modulus, mat.poisson_ratio, springs, loads, eta,
                                incompatible=opts.element == "incompatible", thickness_si=t * to_si)
    timings["grid"] = time.perf_counter() - t0
    step(f"grid: {grid.n_elements} super elements, {grid.n_elements * n ** 3} background cubes, "
         f"{grid.ndof} DOFs")

    # the un-engraved shell on the same grid: e0 and the shell volume
    times: dict = {}
    t0 = time.perf_counter()
    v_shell, _, hbar_shell = analysis.volume(phi_shell)
    e0, disp0 = (None, None) if preview else analysis.solve(hbar_shell, times)
    full_shell = _metrics(e0, v_shell, mat.density, disp0)
    v_target = opts.volume_fraction * v_shell
    timings["full_shell"] = time.perf_counter() - t0
    step(f"un-engraved shell: " + ("" if preview else f"compliance e0 = {fmt_energy(e0)}, ")
         + f"volume {fmt_volume(v_shell, problem.units)}; target {opts.volume_fraction:.0%} = "
         f"{fmt_volume(v_target, problem.units)}")

    strut_weight = None
    if opts.dual and preview:
        notes.append("preview: the struts start at equal widths (the run weights them by the shell's strain energy)")
    elif opts.dual:
        # paper §4.2.3: strut widths follow the strain energy of the input shell along the edge
        energy = analysis.element_energy(hbar_shell, next(iter(disp0.values())))
        centres = grid_mesh.origin + (grid_mesh.cells + 0.5) * grid_mesh.spacing
        a, b, _ = layout.strut_segments()
        mids = np.r_[a, 0.5 * (a + b), b]
        near_e = cKDTree(centres).query(mids)[1]
        strut_weight = energy[near_e].reshape(3, -1).mean(axis=0)
    design = PatternDesign(opts, layout, t, min_feature, bg_points[near], phi_shell[near], alpha0, strut_weight,
                           contours=contours)
    tying = mirror_tying(design, layout, partner) if partner is not None else Tying(design.n)
    if partner is not None:
        notes.append(f"symmetry: {design.n} variables tied to {tying.n} by the mirror plane "
                     f"({int((partner == np.arange(len(partner))).sum())} patterns on it)")

    guard = protected_region(problem, model, t) if opts.protect else None
    # the protected wall: phi_shell cut off at the protected region's edge (continuous, so the
    # engraved surface has no seam there); max with the design keeps it wherever it is the larger
    kept = (protected_wall(guard, bg_points[near], phi_shell[near]) if guard is not None
            else np.full(int(near.sum()), -np.inf))
    if np.any(kept > 0):
        notes.append(f"protect: no pattern within {PROTECT_MARGIN:g} t + one mesh edge of the loads and supports "
                     f"({np.mean(kept > -eta):.1%} of the shell's grid points); set protect = false to engrave "
                     "there too")

    def implicit(x):
        fld = design.field(x)
        phi = phi_shell.copy()
        phi[near] = np.maximum(fld.phi, kept)
        return phi, fld

    # the uniform start: every pattern at the same fraction of its range, at the target volume
    t0 = time.perf_counter()
    increasing = opts.dual            # a dual design gains volume with its islands and struts
    vol_of = lambda lam: analysis.volume(implicit(design.uniform(lam))[0])[0]
    lo_l, hi_l = 0.0, 1.0
    v_least = vol_of(0.0 if increasing else 1.0)
    if opts.initial_size is not None:
        # a start at given sizes (paper 000 Fig. 9); MMA brings the volume to the budget
        lam = opts.initial_size
    elif v_least > v_target * (1 + VOLUME_SLACK):
        raise UnsolvableError(
            f"{file}: optimize.volume_fraction: {opts.volume_fraction:g} cannot be reached: the "
            f"{'smallest islands and struts' if increasing else 'largest patterns the cells allow (eq. 11)'} "
            f"leave {v_least / v_shell:.3f} of the shell's volume; raise volume_fraction"
            + ("" if increasing else " or use fewer, larger cells"))
    elif (v_most := vol_of(1.0 if increasing else 0.0)) <= v_target:
        lam = 1.0 if increasing else 0.0
        notes.append("the volume budget allows the " + ("largest islands and struts" if increasing else
                     "smallest patterns") + "; the uniform start is that design")
    elif preview:
        # the same start to the bisection's resolution, in fewer volume evaluations (Brent)
        lam = uniform_fraction(vol_of, v_target, (0.0, v_least) if increasing else (1.0, v_least),
                               (1.0, v_most) if increasing else (0.0, v_most), 2.0 ** -UNIFORM_STEPS)
    else:
        for _ in range(UNIFORM_STEPS):
            mid = 0.5 * (lo_l + hi_l)
            above = vol_of(mid) > v_target
            if above != increasing:
                lo_l = mid
            else:
                hi_l = mid
        lam = 0.5 * (lo_l + hi_l)
    x = tying.restrict(design.uniform(lam))
    timings["start"] = time.perf_counter() - t0
    step(f"uniform start: size fraction {lam:.3f} of each pattern's range"
         + (" (optimize.initial_size)" if opts.initial_size is not None else ""))

    it_times = {"evaluate": 0.0, "assemble": 0.0, "solve": 0.0, "gradient": 0.0, "mma": 0.0}

    def evaluate(x):
        """Compliance and volume at design x: one analysis (eq. 22-24); gradients in with_gradients."""
        t0 = time.perf_counter()
        phi, fld = implicit(tying.expand(x))
        vol, _, hbar = analysis.volume(phi)
        t1 = time.perf_counter()
        it_times["evaluate"] += t1 - t0
        times = {}
        comp, disp = analysis.solve(hbar, times)
        it_times["assemble"] += times["assemble"]
        it_times["solve"] += times["solve"]
        return {"x": x, "compliance": comp, "volume": vol, "phi": phi, "fld": fld, "hbar": hbar, "disp": disp,
                "cg_iterations": analysis.solver["iterations"], "time_evaluate": t1 - t0,
                "time_assemble": times["assemble"], "time_solve": times["solve"]}

    def with_gradients(state):
        """Adds dC/dx and dV/dx (eq. 27-28) to an evaluated state: only for accepted iterates."""
        t2 = time.perf_counter()
        phi, fld = state["phi"], state["fld"]
        dH = heaviside_derivative(phi[near], eta, HEAVISIDE_FLOOR)
        dH[kept > fld.phi] = 0.0             # where the protected wall is the larger, phi does not depend on x
        dC_dphi = analysis.compliance_gradient_H(state["disp"], state["hbar"])[near] * dH
        dV_dphi = analysis.dV_dH[near] * dH
        state["gC"] = tying.reduce(design.gradient(fld, dC_dphi))
        state["gV"] = tying.reduce(design.gradient(fld, dV_dphi))
        state["time_gradient"] = time.perf_counter() - t2
        it_times["gradient"] += state["time_gradient"]
        return state

    # GCMMA (paper 000 §5.2.2, Svanberg 2002): each outer iteration tries candidates until the
    # convex approximations of compliance and volume are conservative there; every candidate costs
    # one analysis (the history's "analyses"), the gradients only the accepted one
    mma = MMA(np.zeros(tying.n), np.ones(tying.n))
    history: list[dict] = []
    best = None
    initial = None
    streak, status = 0, "max_iterations"
    prev_c = None
    first = 0
    fingerprint = None if checkpoint is None else ckpt.fingerprint(problem)

    def fits(state):
        n = np.shape(state["x"])
        return None if n == (tying.n,) else f"its design has shape {n}, the problem {tying.n} variables"

    if preview:
        # the start alone, no analysis (stressform run --preview): its volume and its solid
        phi0 = implicit(tying.expand(x))[0]
        vol0, _, hbar0 = analysis.volume(phi0)
        initial = {"x": x.copy(), "metrics": _metrics(None, vol0, mat.density, None)}
        best, status, analyses = (None, vol0, x.copy(), hbar0, None), "preview", 0
        notes.append("preview: the layout and the uniform start, neither analysed nor optimized (stressform run "
                     "--preview; max_iterations = 0 in the file analyses the start)")
    else:
        # "iteration": the GCMMA steps done; the next history entry is that iteration's
        saved = (ckpt.resume_state(checkpoint, fingerprint, notes, step, RESUME_KEYS, fits)
                 if resume and checkpoint is not None else None)
        if saved is None:
            state = with_gradients(evaluate(x))
            analyses, inner = 1, 1
        else:
            # the loop's whole memory; the GMG-CG warm starts are the last solve's displacements
            first, x, mma = int(saved["iteration"]), np.asarray(saved["x"], float), MMA.from_state(saved["mma"])
            state = dict(saved["state"], hbar=analysis.volume(implicit(tying.expand(x))[0])[2])
            if saved["best"] is not None:
                b = saved["best"]
                best = (b["compliance"], b["volume"], np.asarray(b["x"], float),
                        analysis.volume(implicit(tying.expand(b["x"]))[0])[2], b["disp"])
            initial = saved["initial"]
            streak, prev_c = int(saved["streak"]), saved["prev_c"]
            analyses, inner = int(saved["analyses"]), int(saved["inner"])
            history = list(saved["history"])
            analysis.previous = dict(saved["previous"])
            analysis.solver = dict(saved["solver"])
            it_times.update(saved["times"])
        for it in range(first, opts.max_iterations + 1):
            comp, vol = state["compliance"], state["volume"]
            feasible = vol <= v_target * (1 + VOLUME_SLACK)
            entry = {"iteration": it, "compliance": comp, "e_over_e0": comp / e0, "volume": vol,
                     "volume_fraction": vol / v_shell, "feasible": bool(feasible), "analyses": inner,
                     **{k: state[k] for k in ("cg_iterations", "time_evaluate", "time_assemble", "time_solve",
                                              "time_gradient")}}
            history.append(entry)
            if initial is None:
                initial = {"x": x.copy(), "metrics": _metrics(comp, vol, mat.density, state["disp"])}
            if feasible and (best is None or comp < best[0]):
                best = (comp, vol, x.copy(), state["hbar"], state["disp"])
            step(f"iteration {it}: e/e0 {comp / e0:.4f}, volume {vol / v_shell:.4f} of the shell"
                 + (f" ({inner} analyses)" if inner > 1 else ""))
            if prev_c is not None and abs(prev_c - comp) <= opts.tolerance * comp and feasible:
                streak += 1
            else:
                streak = 0
            prev_c = comp
            if streak >= CONVERGED_STREAK:
                status = "converged"
                break
            if it == opts.max_iterations:
                break
            t3 = time.perf_counter()
            spent = sum(it_times[k] for k in ("evaluate", "assemble", "solve", "gradient"))

            def candidate(y):
                out = evaluate(np.clip(y, 0.0, 1.0))
                return out["compliance"], np.array([out["volume"] / v_target]), out

            _, (_, _, state), inner, _ = mma.conservative_step(
                x, comp, state["gC"], np.array([vol / v_target]), (state["gV"] / v_target)[None, :],
                np.full(tying.n, MOVE_LIMIT), candidate, accept_descent=ACCEPT_DESCENT)
            state = with_gradients(state)
            x = state["x"]
            analyses += inner
            spent = sum(it_times[k] for k in ("evaluate", "assemble", "solve", "gradient")) - spent
            it_times["mma"] += time.perf_counter() - t3 - spent
            if checkpoint is not None:
                ckpt.save(checkpoint, {
                    "iteration": it + 1, "x": x, "mma": mma.state(),
                    "state": {k: state[k] for k in CHECKPOINT_STATE_KEYS},
                    "best": None if best is None else {"compliance": best[0], "volume": best[1], "x": best[2],
                                                       "disp": best[4]},
                    "initial": initial, "streak": streak, "prev_c": prev_c, "analyses": analyses, "inner": inner,
                    "history": history, "previous": analysis.previous, "solver": analysis.solver,
                    "times": it_times}, fingerprint)
    timings["optimize"] = sum(it_times.values())
    timings["iterations"] = dict(it_times)

    if best is None:
        notes.append("no iterate met the volume budget; the outputs are the last design")
        best = (comp, vol, x.copy(), state["hbar"], state["disp"])
        status = "infeasible"
    comp_f, vol_f, x_f, hbar_f, disp_f = best
    x_f = tying.expand(x_f)
    final = _metrics(comp_f, vol_f, mat.density, disp_f)
    if disp_f is None:        # a preview: nothing analysed
        u_first, energy = np.zeros(grid.ndof), np.zeros(grid.n_elements)
    else:
        u_first = next(iter(disp_f.values()))
        energy = analysis.element_energy(hbar_f, u_first)

    t0 = time.perf_counter()
    step("output: marching cubes of the engraved shell")
    Vs, Fs, tight = engraved_solid(design, x_f, grid_mesh, n, V, F, t, eta, notes, guard, shell=(bg, phi_shell))
    timings["solid"] = time.perf_counter() - t0
    solid_volume = float(signed_volume(Vs, Fs)) * to_si ** 3
    timings["total"] = time.perf_counter() - t_start

    params = design.unpack(x_f)
    sizes = {k: [float(v.min()), float(v.max())] for k, v in params.items()}
    method = {
        "name": "engrave", "status": status, "iterations": max(len(history) - 1, 0),
        "pattern": opts.pattern, "dual": opts.dual, "cells": len(layout.centers),
        "orientation": opts.orientation, "variables": int(tying.n),
        "volume_fraction": opts.volume_fraction, "initial_size": float(lam), "volume_target": v_target, "volume_shell": v_shell,
        "e0": e0, "e_over_e0": None if e0 is None else comp_f / e0,
        "initial_e_over_e0": None if e0 is None else initial["metrics"]["compliance"] / e0,
        "initial_volume_fraction": initial["metrics"]["volume"] / v_shell,
        "final_volume_fraction": vol_f / v_shell,
        "grid": {"super_elements": int(grid.n_elements), "background_elements": int(grid.n_elements * n ** 3),
                 "ratio": f"1:{n ** 3}", "element": opts.element, "super_element_size": cell, "eta": eta, "dofs": int(grid.ndof),
                 "supported_nodes": analysis.n_supported_nodes, "support_penalty": SUPPORT_PENALTY, "units": problem.units},
        "min_feature": min_feature, "parameter_ranges": sizes,
        "solid": {"vertices": len(Vs), "triangles": len(Fs), "watertight": bool(tight),
                  "volume": solid_volume, "volume_over_predicted": solid_volume / vol_f},
        "analyses": analyses, "solver": analysis.solver, "lloyd_iterations": int(layout.iterations),
    }
    if opts.pattern == "regular":
        method["superellipsoid"] = {"n": opts.n_ellipsoids, "p": opts.p}
    if opts.pattern == "irregular":
        method["bspline_order"] = opts.bspline_order
    if opts.pattern == "custom":
        method["custom"] = {"source": opts.pattern_file or "outline", "contours": len(design.outline.offsets) - 1,
                            "vertices": int(len(design.outline.outline)), "tps_centers": int(len(design.outline.centers))}
    if opts.centers is not None:
        method["centers"] = "user"
    if opts.symmetry is not None:
        method["symmetry"] = {"point": list(opts.symmetry.point), "normal": list(opts.symmetry.normal),
                              "variables_full": int(design.n)}
    if opts.max_iterations == 0 and not preview:
        method["status"] = "start"
        notes.append("max_iterations = 0 (a preview): the uniform start, not optimized; e_over_e0 is the start's")
    notes.append("compliance and volume are the super-element grid's predictions (paper 000 eq. 22-24); "
                 "the solid check of the output mesh is independent")
    return EngraveResult(layout=layout, design={k: np.asarray(v) for k, v in params.items()}, grid=grid,
                         density=hbar_f.mean(axis=1), displacement=u_first.reshape(-1, 3),
                         strain_energy=energy, solid_vertices=Vs, solid_faces=Fs,
                         initial=initial["metrics"], final=final, full_shell=full_shell, history=history,
                         method=method, model=model, watertight=tight, timings=timings, notes=notes,
                         shell_solid=lambda: engraved_solid(None, None, grid_mesh, n, V, F, t, eta, []))
