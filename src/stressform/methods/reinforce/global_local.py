"""Local-global optimization of the block widths and heights of a triangulated cell mesh
(paper 001 §7.1, problem 7).

The mesh ``(V, F)`` is the cell layout already split into triangular sub-cells (the caller does
the splitting); every triangle is one cell with three *blocks*, block ``3 f + k`` on the side
from ``F[f, k]`` to ``F[f, (k + 1) % 3]`` (the numbering of :class:`.beams.BeamStiffness`).

Iteration (paper §7.1, "Optimization algorithm"):

* **Initialization** -- every cell *filled solid at* ``max_height``: ``y_i = w_i / a_i = 1/3``,
  ``h_i = h_max`` (eq. 1 gives exactly ``A h_max``, the most material eq. 2 allows; the paper's
  "sufficiently high values"). If a block of this design is overstressed the problem has no
  feasible design near it; the history records that stress (``history[0]``).
* **Global step** -- ``K = K^B(w, h) + K^S + K^void`` (eq. 5 and §4.2), restricted to the free
  DOFs, factorized once per iteration (one PARDISO symbolic analysis for the whole run), solved
  for every load case at once (the load cases are the columns).
* **Local step** -- block forces ``g^m, g^b`` of eq. 15 from the global solution (the
  *envelope* over load cases: the maximum of each over the cases, which bounds every case's
  stress ``g^m / (w h) + 6 g^b / (w h^2)``), then :func:`.local_step.optimal_blocks` for all
  cells at once (``volume_model="exact"``, eq. 16-18) or the closed-form narrow-beam optimum
  (``"convex"``, below).
* **Void blocks** -- after each local step (with ``min_width = 0``) widths below
  ``VOID_WIDTH_RTOL * a_i`` become 0 (the only place material is removed, at most 1e-4 of a
  cell's width per block).
* **Stopping** -- relative volume change between two iterations below ``tolerance``, or
  ``max_iterations`` local steps.
* **Repair** (§7.1 post-processing, factor 3) -- a final global solve of the last design; while
  a block with material is above the stress bound, the violating blocks get the width of the
  local formula at fixed block forces (eq. 17; since ``g^m = E w h |eps|`` and
  ``g^b = E w h^3 |kappa| / 12`` this is exactly ``w <- w * sigma / sigma_0``), times
  ``1 + REPAIR_OVERSHOOT``. Where that overfills the cell (``sum y > 1``, eq. 2) the violating
  blocks of the cell get ``h <- min(h_max, h sigma / sigma_0)`` instead (widths by eq. 17 at the
  new height, never below the old width); under-stressed blocks of the cell that are lower than
  the violators hand over width down to their own eq. 17 width (this moves material from a lower
  to a taller block and never decreases the cell's eq. 1 volume); what still overfills is
  scaled to the room left (the cell cannot carry its forces; the status says so).
  Heights never decrease, nor does any cell's volume. Then re-solve; at most
  ``REPAIR_LOCAL_ROUNDS`` such rounds, with an exponent on blocks that stay overstressed taken
  from how much their last move lowered their stress (a secant step), then at most
  ``REPAIR_GLOBAL_ROUNDS`` rounds that scale every block's width by the largest stress ratio (exact without base shell: every strain divides by the same factor),
  skipped when a cell is already at its limit (see :func:`_repair`). Once a cell is at its
  limit the design is infeasible, and the repair stops as soon as a round shrinks the violators'
  total excess ``sum (r - 1)`` by less than ``REPAIR_STALL_FRACTION``.

Convex (narrow-beam) model (``volume_model="convex"``, paper §3-§4.1, the low-volume truss
model of previous work): with ``V = sum w h l`` and eq. 17, a block's volume is
``l (g^m + 6 g^b / h) / sigma_0``, decreasing in ``h``: every block at ``h_max`` with the width of
eq. 17 (with ``min_width``: a block that needs less keeps ``w = min_width`` and the least height
whose stress fits, ``>= min_height``). Cells that eq. 17 overfills are filled in proportion
(eq. 2 holds; stress may not, the repair handles it).

Void stiffness. A block whose width reaches zero carries no force and would drop its edge's
stiffness; ``void_stiffness * K^B(solid at h_max)`` (a fixed matrix, an ersatz material as in
density methods) keeps ``K`` non-singular. Block forces and stresses are those of the real
blocks; blocks without material (``w = 0``) are not subject to the stress bound (there is no
material to fail) and are left out of the stress statistics.

Units: SI throughout (m, N, Pa); any consistent set works.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ...errors import InputError
from ...fem.shell import shell_stiffness, shell_stresses
from ...linalg import check_supported, make_solver, translational_supports
from .beams import BeamStiffness
from .cells import block_volume, narrow_beam_volume, triangle_heights
from .local_step import LocalStep, optimal_blocks

log = logging.getLogger(__name__)

#: Relative overshoot of the repair's width update (``w <- w r (1 + overshoot)``): a block whose
#: force barely changes lands just below the bound instead of asymptotically approaching it.
REPAIR_OVERSHOOT = 1e-3
#: Rounds of the repair (solve, widen the violators) before giving up.
REPAIR_GLOBAL_ROUNDS = 8
#: Widths below this fraction of the cell height ``a_i`` are set to 0 after every local step
#: (when ``min_width == 0``): blocks whose forces shrink them geometrically towards zero (they are
#: strained by compatibility, not needed) would otherwise stay as numerically present slivers
#: that no repair can relieve (their strain is set by the neighbours).
VOID_WIDTH_RTOL = 1e-4
#: Rounds that widen only the violating blocks before the uniform scaling rounds (``_repair``).
REPAIR_LOCAL_ROUNDS = 20
#: Largest exponent of the local rounds' update ``w <- w (r (1 + overshoot))^p`` (p = 1 / the
#: block's measured response to its last move), and the largest factor by which a round's
#: ``(r (1 + overshoot))^(p - 1)`` may exceed the eq. 17 step ``r (1 + overshoot)``.
REPAIR_MAX_POWER = 50.0
REPAIR_MAX_STEP = 1.25
#: Once a violating cell is at its limit (eq. 2 full at ``h_max``: the design is infeasible), the
#: repair stops when a round shrinks the total excess ``sum (r - 1)`` over the violating blocks by
#: less than this fraction (blocks held by a cell that cannot stiffen relax only slowly; on the
#: 10k-triangle bowl the 20 local rounds took the excess down 1-3 % each, the largest ratio from
#: 2.73 to 2.51, at a tenth of the optimization's time).
REPAIR_STALL_FRACTION = 0.05
#: Stress ratio accepted by the repair: ``sigma <= sigma_0 (1 + REPAIR_RTOL)``.
REPAIR_RTOL = 1e-12
#: Bins of the stress-ratio histogram (paper Fig. 20): 10 bins on [0, 1]; ratios above 1 are
#: counted in ``history[i]["overstressed"]`` (and not in the bins).
HISTOGRAM_EDGES = np.linspace(0.0, 1.0, 11)
VOLUME_MODELS = ("exact", "convex")
#: Block sections in the stiffness: "paper" (eq. 5, ``w h`` over the side) or "trapezoid"
#: (:func:`effective_widths`, the area eq. 1 gives the block).
BLOCK_STIFFNESS = ("paper", "trapezoid")
#: Runner-up candidates kept per cell in the local steps for the coherence post-processing.
COHERENCE_CANDIDATES = 4

#: Rounds of the skin repair (:func:`_skin_repair`): each thickens the walls of the sub-cells whose
#: base shell is over the bound, solves, and repairs the blocks.
SKIN_ROUNDS = 12

#: The skin repair ends when a round lowers the largest skin ratio by less than this fraction while
#: a sub-cell over the bound is already a full wall at ``max_height`` (it cannot get thicker).
SKIN_STALL_FRACTION = 0.01
#: The coherence post-processing picks among candidates within this volume fraction of the best.
COHERENCE_VOLUME_RTOL = 0.05


@dataclass
class CellResult:
    """Result of :func:`optimize_cells` (m cells = triangles, 3m blocks, block ``3 f + k``).

    widths, heights : (m, 3) float64 -- block width ``w`` and height ``h`` (m) per face side
    stress_ratio : (m, 3) float64 -- ``c max over load cases of E(|eps_m| + h/2 |kappa|) / sigma_0``
        in the final global solve (NaN for blocks without material, ``w = 0``), ``c`` the block's
        ``stress_factor`` (1 unless the correction loop set it)
    volume : float -- total volume (m^3) in the chosen ``volume_model`` (eq. 1 or ``sum w h l``)
    volume_exact, volume_convex : float -- both measures of the final design (m^3)
    cell_volume : (m,) float64 -- eq. 1 volume of every cell (m^3)
    fill : (m,) float64 -- ``sum_i y_i`` per cell (1 = filled, eq. 2)
    case : (m,) int64 -- :func:`optimal_blocks` case label of the last local step (0 for convex)
    u : (n, d) or (L, n, d) float64 -- displacements of the final global solve (m, rad)
    history : list of dict -- one per global solve: ``iteration``, ``volume`` (of the design that
        was solved, chosen model), ``volume_exact``, ``max_stress_ratio``, ``histogram`` (10
        counts on [0, 1], Fig. 20; blocks with material only), ``overstressed`` (count > 1),
        ``infeasible_cells`` (cells the last local step could not make feasible, case -1),
        ``time`` (s since start),
        ``phase`` (``"init"``, ``"optimize"`` or ``"repair"``)
    iterations : int -- local steps done
    repair_iterations : int -- repair rounds done
    volume_before_repair : float -- chosen-model volume of the last local step's design
    converged : bool -- relative volume change fell below ``tolerance``
    status : str -- ``"converged"``, ``"max_iterations"``, or ``"corrected"`` (``max_iterations = 0``
        from an ``initial`` design: a round of issue 22's correction loop, repair only); suffixed
        ``", repair failed"`` or ``", infeasible cells"`` when the final design still violates the
        (corrected) bound of the beam model
    """

    widths: np.ndarray
    heights: np.ndarray
    stress_ratio: np.ndarray
    volume: float
    volume_exact: float
    volume_convex: float
    cell_volume: np.ndarray
    fill: np.ndarray
    case: np.ndarray
    u: np.ndarray
    history: list = field(default_factory=list)
    iterations: int = 0
    repair_iterations: int = 0
    volume_before_repair: float = np.nan
    converged: bool = False
    status: str = ""
    #: (m, 3) the per-block stress factor ``c`` the design was optimized under (ones by default).
    stress_factor: np.ndarray | None = None
    #: (m,) the base shell's von Mises over sigma_0 in the final solve, envelope over load cases
    #: (the model's own, without ``skin_factor``); None without a base shell.
    skin_ratio: np.ndarray | None = None
    #: (m,) the per-sub-cell factor on the skin stress the design was bounded under (ones by default).
    skin_factor: np.ndarray | None = None
    #: skin repair rounds done (each thickens the walls over overstressed skin, then repairs blocks).
    skin_rounds: int = 0


def _as_loads(fixed, f, n):
    """(n, d) bool supports and (L, n, d) loads with d in (3, 6)."""
    fixed = np.asarray(fixed, dtype=bool)
    f = np.asarray(f, dtype=np.float64)
    single = f.ndim == 2
    if single:
        f = f[None]
    if fixed.ndim != 2 or fixed.shape[0] != n or fixed.shape[1] not in (3, 6):
        raise InputError(f"optimize_cells: fixed must be (n, 3) or (n, 6) with n = {n}, got {fixed.shape}")
    if f.ndim != 3 or f.shape[1:] != fixed.shape:
        raise InputError(f"optimize_cells: f must be (n, d) or (L, n, d) like fixed {fixed.shape}, got {f.shape}")
    if not np.all(np.isfinite(f)):
        raise InputError("optimize_cells: loads are not finite")
    return fixed, f, single


def _convex_blocks(a, gm, gb, sigma0, max_height, min_height, min_width):
    """Narrow-beam optimum per block (module docstring): widths, heights (k, 3) (m)."""
    h = np.full_like(gm, max_height)
    w = (gm / max_height + 6.0 * gb / max_height**2) / sigma0          # eq. 17 at h_max
    if min_width > 0:
        low = w < min_width
        t = sigma0 * min_width                                          # 6 gb z^2 + gm z = t
        with np.errstate(divide="ignore", invalid="ignore"):
            z = 2.0 * t / (gm + np.sqrt(gm * gm + 24.0 * gb * t))
            hz = np.where(np.isfinite(1.0 / z), 1.0 / z, 0.0)
        h = np.where(low, np.clip(hz, min_height, max_height), h)
        w = np.where(low, min_width, w)
    y = w / a
    s = y.sum(axis=1, keepdims=True)
    over = s > 1.0
    w = np.where(over, w / np.where(over, s, 1.0), w)
    return w, h


class _Global:
    """Assembly and solution of the global step for fixed supports and loads."""

    def __init__(self, V, F, fixed, loads, youngs_modulus, shell_thickness, poisson_ratio,
                 max_height, void_stiffness, solver, block_stiffness="paper"):
        n = len(V)
        d = 6 if shell_thickness > 0 else 3
        if fixed.shape[1] == 6 and d == 3:
            if np.any(loads[:, :, 3:] != 0):
                raise InputError("optimize_cells: moments need the base shell (shell_thickness > 0); "
                                 "the beams have translational DOFs only")
            # rotational fixes: held by the translations, a clamp on a line of nodes by the next row too
            fixed, loads = translational_supports(V, F, fixed), loads[:, :, :3]
        elif fixed.shape[1] == 3 and d == 6:                # rotations free and unloaded
            fixed = np.concatenate([fixed, np.zeros_like(fixed)], axis=1)
            loads = np.concatenate([loads, np.zeros_like(loads)], axis=2)
        self.d, self.n = d, n
        if block_stiffness not in BLOCK_STIFFNESS:
            raise InputError(f"optimize_cells: block_stiffness must be one of {BLOCK_STIFFNESS}, got {block_stiffness!r}")
        self.trapezoid = block_stiffness == "trapezoid"
        self.V, self.F = V, F
        self.shell_thickness, self.E, self.nu = shell_thickness, youngs_modulus, poisson_ratio
        self.skin_factor = np.ones(len(F))
        shell = None
        if shell_thickness > 0:
            shell = shell_stiffness(V, F, shell_thickness, youngs_modulus, poisson_ratio)
        beams = self.beams = BeamStiffness(V, F, youngs_modulus, dofs_per_node=d, base=shell)
        m = len(F)
        lengths = self.lengths = beams.lengths[beams.block_edge].reshape(m, 3)
        _, self.a = triangle_heights(lengths)
        self.void_sections = None
        if void_stiffness > 0:                               # ersatz stiffness, fixed
            A_v, I_v = beams.edge_sections((self.a / 3.0).ravel(), np.full(3 * m, float(max_height)), True)
            self.void_sections = (void_stiffness * A_v, void_stiffness * I_v)
        used = np.zeros(n, bool)
        used[np.unique(F)] = True
        constrained = fixed.copy()
        constrained[~used] = True                            # vertices in no cell
        check_supported(V, F, d, constrained.ravel())
        self.free = np.flatnonzero(~constrained.ravel())
        self.rhs = loads.reshape(len(loads), -1)[:, self.free].T.copy()     # (nfree, L)
        self.loads_shape = loads.shape
        # positions of the free-free block in K's data array, computed once
        b = self.beams
        marker = sp.csr_matrix((np.arange(b.nnz, dtype=np.float64) + 1.0, b.indices, b.indptr),
                               shape=(b.ndof, b.ndof))
        sub = marker[self.free][:, self.free].tocsr()
        sub.sort_indices()
        self.sub_pattern = (sub.indices.copy(), sub.indptr.copy())
        self.sub_take = sub.data.astype(np.int64) - 1
        nf = len(self.free)
        self.solver = make_solver(solver, nf, sub.nnz, dimension_hint="surface")
        self.stress_factor = np.ones(3 * m)

    def solve(self, w, h):
        """Displacements (L, ndof) of blocks w, h (3m,) (m)."""
        K = self.beams.update(effective_widths(w, self.a.ravel()) if self.trapezoid else w, h, blocks=True,
                              extra_sections=self.void_sections)
        nf = len(self.free)
        Kf = sp.csr_matrix((K.data[self.sub_take], *self.sub_pattern), shape=(nf, nf))
        self.solver.factorize(Kf)
        x = self.solver.solve(self.rhs)
        U = np.zeros((self.rhs.shape[1], self.beams.ndof))
        U[:, self.free] = x.T
        return U

    def forces_and_ratio(self, U, w, h, sigma0):
        """Envelope block forces g^m (N), g^b (N m) and stress ratios over load cases, (3m,) each,
        all times the block's stress factor ``c`` (``self.stress_factor``, ones by default).

        The constraint ``c (g^m / (w h) + 6 g^b / (w h^2)) <= sigma_0`` (eq. 6-7 with the correction
        loop's factor) is eq. 6-7 for the forces ``c g^m, c g^b``: the local step (eq. 16-18), the
        narrow-beam optimum and the repair (eq. 17) read these scaled forces and meet the bound
        ``c sigma <= sigma_0`` exactly, as ``ShellThicknessModel.stress_factor`` does for the
        thickness method's shell stress. The global solve (the stiffness) is unchanged.

        The ratio's extreme fibre is the printed rib's, ``(h + h_s) / 2``: the block stands on the
        base shell (the part is ``h + h_s`` thick where a block has material, ``pipeline.optimize``),
        and eq. 6's ``h / 2`` read the low ribs on shelf-small's 0.5 mm skin at a fraction of the P2
        solid's stress. The local step's forces keep eq. 15; the repair, which reads this ratio, adds
        what that misses."""
        gm = np.zeros_like(w)
        gb = np.zeros_like(w)
        r = np.zeros_like(w)
        for u in U:                                          # load cases (few)
            a, b = self.beams.block_forces(u, w, h, blocks=True)
            gm, gb = np.maximum(gm, a), np.maximum(gb, b)
            r = np.maximum(r, self.beams.max_block_stress(u, h + self.shell_thickness, blocks=True) / sigma0)
        c = self.stress_factor
        return gm * c, gb * c, r * c


def effective_widths(w, a):
    """(3m,) the widths whose rectangle ``w_eff l`` has the area of each block's trapezoid (eq. 1),
    ``w_eff = w (1 - y / 2)``, ``y = w / a`` (``a`` the altitude onto the block's side).

    Paper 001 eq. 5 gives a block the section ``w h`` over the whole side length ``l``, but eq. 1's
    block is a trapezoid of area ``w l (1 - y / 2)``: a wall (``y`` near 1) holds half the material
    the beam stiffness counts, and a uniform strain along the side stores ``E eps^2 / 2`` per unit
    of *material*. On the straight pipe the paper's sections made the model 1.34x stiffer than the
    P2 solid of the printed part and its hoop walls 1.3-1.4x over the bound in the solid. The
    stiffness uses these widths; the block forces of the local step keep eq. 15's ``w`` (its
    fully stressed update ``w <- w E eps / sigma_0`` then has ``E eps = sigma_0`` as fixed point).
    """
    y = np.clip(w / np.where(a > 0, a, 1.0), 0.0, 1.0)
    return w * (1.0 - 0.5 * y)


def _skin_ratio(g, U):
    """(m,) the base shell's larger face von Mises per sub-cell (``fem.shell.shell_stresses``),
    the envelope over the load cases of ``U`` (L, ndof), in Pa; zeros without a base shell."""
    vm = np.zeros(len(g.F))
    if g.shell_thickness <= 0:
        return vm
    for u in U:
        s = shell_stresses(g.V, g.F, g.shell_thickness, u, g.E, g.nu)["von_mises"]
        vm = np.maximum(vm, s.max(axis=1))
    return vm


def _skin_repair(g, w, h, U, r, sigma0, max_height, record_skin, record_repair, first):
    """Bound the base shell too (issue 22: paper 001 bounds the blocks only, and its optimum lets
    a thin skin carry what the blocks shed -- measured on the straight pipe: every block at the
    bound, the skin at up to 1.36 sigma_0, the P2 solid at 1.4 sigma_0 between the ribs).

    While a sub-cell's skin stress ``c_s sigma_skin`` (``g.skin_factor``, the correction loop's
    measured solid / model ratio, ones by default) exceeds sigma_0, the sub-cell becomes a wall:
    its blocks widen in proportion until they fill it (``sum y = 1``, eq. 2; a sub-cell without
    material gets three equal blocks) and rise to one height ``H`` with
    ``h_s + H = (h_s + sum y h) s^p``, ``s`` its skin ratio: the composite section grows as the
    membrane stress asks (``p = 1``); a sub-cell still over the bound after a move gets
    ``p = 1 / q`` from its measured response ``q = log(s' / s) / log(T / T')`` (a secant step, at
    most ``REPAIR_MAX_POWER``), as :func:`_repair` does for blocks. Heights never decrease. Then one
    global solve and the block repair (:func:`_repair`) for the new forces. At most SKIN_ROUNDS
    rounds; a full wall at ``max_height`` cannot grow (the status then says infeasible cells).
    Returns ``w, h, U, r, skin (m,) ratio, rounds, repair rounds, infeasible``.
    """
    m = w.shape[0]
    t_s = g.shell_thickness
    rounds = repair_rounds = 0
    infeasible = False
    it = first
    prev_s = prev_log = None
    best_before = np.inf
    skin = _skin_ratio(g, U) / sigma0
    while t_s > 0:
        s = skin * g.skin_factor
        bad = s > 1.0 + REPAIR_RTOL
        if not bad.any() or rounds >= SKIN_ROUNDS:
            break
        y = w / g.a
        fill = y.sum(axis=1)
        full = (fill >= 1.0 - 1e-9) & np.all(h >= max_height * (1 - 1e-12), axis=1)
        if (bad & full).any():
            infeasible = True
            if s.max() > (1.0 - SKIN_STALL_FRACTION) * best_before:
                break
        best_before = min(best_before, float(s.max()))
        rounds += 1
        T_old = t_s + (y * h).sum(axis=1)
        power = np.ones(m)
        if prev_s is not None:
            seen = bad & (prev_log > 0)
            with np.errstate(divide="ignore", invalid="ignore"):
                q = np.where(seen, (np.log(prev_s) - np.log(np.maximum(s, 1e-300))) / prev_log, 1.0)
            power = 1.0 / np.clip(np.where(np.isfinite(q), q, 1.0), 1.0 / REPAIR_MAX_POWER, 1.0)
        T_new = T_old * (s * (1.0 + REPAIR_OVERSHOOT)) ** power
        H = np.minimum(max_height, T_new - t_s)
        y_new = np.where(fill[:, None] > 0, y / np.where(fill > 0, fill, 1.0)[:, None], 1.0 / 3.0)
        y = np.where(bad[:, None], np.maximum(y, y_new), y)
        h = np.where(bad[:, None], np.maximum(h, H[:, None]), h)
        w = y * g.a
        T_now = t_s + (y * h).sum(axis=1)
        prev_s, prev_log = s, np.where(bad, np.log(np.maximum(T_now, 1e-300) / T_old), 0.0)
        U = g.solve(w.ravel(), h.ravel())
        gm, gb, r = g.forces_and_ratio(U, w.ravel(), h.ravel(), sigma0)
        it += 1
        record_skin(it, w, h, r)
        w, h, U, r, k, inf_blocks = _repair(g, w, h, U, gm, gb, r, sigma0, max_height, record_repair, it)
        it += k
        repair_rounds += k
        infeasible |= inf_blocks
        skin = _skin_ratio(g, U) / sigma0
    return w, h, U, r, skin, rounds, repair_rounds, infeasible


def _volumes(g, w, h):
    """(exact eq. 1 per cell (m,), convex total) of blocks w, h (m, 3)."""
    return block_volume(g.lengths, w, h), float(narrow_beam_volume(g.lengths, w, h).sum())


def _fit_cells(w, w_old, a, movable):
    """Scale the movable blocks' widths of overfilled cells (sum y > 1) down to the room the others
    leave, never below ``w_old``; returns widths and the mask of cells that could not be fitted."""
    y, y_old = w / a, w_old / a
    over = y.sum(axis=1) > 1.0
    keep = np.where(movable, 0.0, y).sum(axis=1)
    need = np.where(movable, y, 0.0).sum(axis=1)
    scale = np.where(over, np.maximum(1.0 - keep, 0.0) / np.where(need > 0, need, 1.0), 1.0)
    y = np.where(movable & over[:, None], np.maximum(y * scale[:, None], y_old), y)
    return y * a, y.sum(axis=1) > 1.0 + 1e-12


def _take_from_donors(w, a, h, need, movable):
    """Make room in overfilled cells from under-stressed, lower blocks (m, 3 arrays).

    A block that does not move, has material, is lower than every moved block of its cell and has
    ``need = r (1 + overshoot) < 1`` can narrow to ``w need`` (eq. 17 at fixed forces: it stays
    within the bound). Moving normalized width from a lower to a taller block of a filled cell
    never decreases eq. 1 (``dV/dy_1 - dV/dy_3 = 2 A (y_2 (h_1 - h_2) + y_3 (h_1 - h_3)) >= 0``).
    """
    y = w / a
    excess = y.sum(axis=1) - 1.0
    h_moved = np.where(movable, h, np.inf).min(axis=1, keepdims=True)
    donor = ~movable & (w > 0) & (h < h_moved) & (need < 1.0) & (excess > 0)[:, None]
    cap = np.where(donor, y * (1.0 - need), 0.0)
    total = cap.sum(axis=1)
    take = np.where(total > 0, np.minimum(np.maximum(excess, 0.0), total) / np.where(total > 0, total, 1.0), 0.0)
    return (y - cap * take[:, None]) * a


def _repair(g, w, h, U, gm, gb, r, sigma0, max_height, record, first):
    """Post-processing (3) of §7.1: add material until no block with material is overstressed.

    Rounds ``k = 1 .. REPAIR_LOCAL_ROUNDS``: the violating blocks only, ``w <- w s`` with
    ``s = (r (1 + overshoot))^p`` (``p = 1`` is eq. 17 at fixed block forces, the first move of
    every block). A block still violating after a move of factor ``f`` that took its ratio from
    ``r'`` to ``r`` responded with ``q = log(r' / r) / log f`` (1 where its forces stay, near 0
    where its neighbours hold its strain, e.g. beside a clamped edge); its next exponent is
    ``p = 1 / q``, at most ``REPAIR_MAX_POWER``, the extra factor over eq. 17 at most
    ``REPAIR_MAX_STEP`` (a secant step on ``log r`` against ``log w``). Later rounds: every block
    with material, ``s = r_max (1 + overshoot)`` (without base shell this scales ``K^B`` and divides
    every strain by ``s``). In the local rounds, in cells that widening would overfill (eq. 2),
    the moved blocks get ``h <- min(h_max, s h)`` instead and the eq. 17 width at the new height
    (at least the old one), then under-stressed lower blocks of the cell give up width
    (:func:`_take_from_donors`); in every round what still overfills is scaled to the room left
    (:func:`_fit_cells`; such a cell is at its limit and the status reports infeasible cells if
    the bound is still violated at the end; once such a cell exists, a round that shrinks the
    violators' total excess ``sum (r - 1)`` by less than ``REPAIR_STALL_FRACTION`` ends the
    repair). Heights never decrease; widths only in
    :func:`_take_from_donors`, which keeps every cell's volume from decreasing. Returns
    ``w, h, U, r, rounds, infeasible``.
    """
    m = w.shape[0]
    infeasible = False
    rounds = 0
    excess_before = np.inf
    moved_ratio = np.zeros((m, 3))                # ratio before, and log of the factor of, the last move
    moved_log = np.zeros((m, 3))
    while True:
        ratio = np.where(w.ravel() > 0, r, 0.0).reshape(m, 3)
        bad = ratio > 1.0 + REPAIR_RTOL
        if not bad.any() or rounds >= REPAIR_LOCAL_ROUNDS + REPAIR_GLOBAL_ROUNDS:
            break
        if rounds >= REPAIR_LOCAL_ROUNDS and infeasible:
            break                                # a cell at its limit: scaling all cannot help
        excess = float((ratio[bad] - 1.0).sum())
        if infeasible and excess > (1.0 - REPAIR_STALL_FRACTION) * excess_before:
            break                                # stalled behind cells at their limit
        excess_before = excess
        rounds += 1
        G_m, G_b = gm.reshape(m, 3), gb.reshape(m, 3)
        grow = 1.0 + REPAIR_OVERSHOOT
        if rounds <= REPAIR_LOCAL_ROUNDS:
            # the exponent from each block's response to its last move, log r' - log r =
            # q log f: q = 1 for a block whose forces stay (eq. 17), ~0 where the neighbours
            # hold its strain
            seen = bad & (moved_log > 0)
            with np.errstate(divide="ignore", invalid="ignore"):
                q = np.where(seen, (np.log(moved_ratio) - np.log(np.maximum(ratio, 1e-300))) / moved_log, 1.0)
            power = 1.0 / np.clip(q, 1.0 / REPAIR_MAX_POWER, 1.0)
            movable = bad
            step = ratio * grow                  # eq. 17 at fixed forces, then the extra factor
            factor = np.where(bad, step * np.minimum(step ** (power - 1.0), REPAIR_MAX_STEP), 1.0)
        else:
            movable, factor = w > 0, np.full_like(w, ratio.max() * grow)
        w_new = w * factor
        over = (w_new / g.a).sum(axis=1) > 1.0
        raise_h = movable & over[:, None] & (h < max_height) & (rounds <= REPAIR_LOCAL_ROUNDS)
        if raise_h.any():                       # no room to widen: thicker (eq. 17 width at new h)
            h = np.where(raise_h, np.minimum(max_height, h * factor), h)
            with np.errstate(divide="ignore", invalid="ignore"):
                w_req = (G_m / h + 6.0 * G_b / h**2) / sigma0 * grow
            w_new = np.where(raise_h, np.maximum(w, np.where(np.isfinite(w_req), w_req, w)), w_new)
        if rounds <= REPAIR_LOCAL_ROUNDS:
            w_new = _take_from_donors(w_new, g.a, h, ratio * grow, movable)
        w_new, stuck = _fit_cells(w_new, w, g.a, movable)
        infeasible |= bool(stuck.any())
        moved_ratio, moved_log = ratio, np.where(movable, np.log(factor), 0.0)
        w = w_new
        U = g.solve(w.ravel(), h.ravel())
        gm, gb, r = g.forces_and_ratio(U, w.ravel(), h.ravel(), sigma0)
        record(first + rounds, w, h, r)
    return w, h, U, r, rounds, infeasible


def coherent_candidates(ls, w, a, continuation, diagonal, volume_rtol=None):
    """Post-processing (2) of §7.1: per cell, the stored candidate closest in width to its edge lines.

    For every non-diagonal block the target width is the mean of the current widths of the
    previous and next blocks along its edge line, same side (``continuation (3m, 2)``, -1 none);
    each cell takes, among its best and runner-up candidates of the last local step ``ls`` whose
    volume is within ``volume_rtol`` of the best, the one with the least sum of
    ``|w - target| / a`` over those blocks (one Jacobi pass, all cells at once). Returns
    (widths, heights, changed (m,) bool); cells without targets keep the best.
    """
    volume_rtol = COHERENCE_VOLUME_RTOL if volume_rtol is None else volume_rtol
    m = len(w)
    flat = w.ravel()
    nb = np.where(continuation >= 0, flat[np.maximum(continuation, 0)], np.nan)
    cnt = np.sum(continuation >= 0, axis=1)
    target = np.where(cnt > 0, np.nansum(nb, axis=1) / np.maximum(cnt, 1), np.nan).reshape(m, 3)
    target = np.where(diagonal, np.nan, target)
    cw = np.concatenate([ls.widths[:, None], ls.runner_widths], axis=1)        # (m, 1 + r, 3)
    ch = np.concatenate([ls.heights[:, None], ls.runner_heights], axis=1)
    cv = np.concatenate([ls.volume[:, None], ls.runner_volumes], axis=1)
    ok = np.isfinite(cv) & (cv <= ls.volume[:, None] * (1.0 + volume_rtol)) & np.all(np.isfinite(cw), axis=2)
    ok[:, 0] = True
    err = np.abs(cw - target[:, None, :]) / a[:, None, :]
    score = np.where(ok, np.nansum(err, axis=2), np.inf)
    pick = np.argmin(score, axis=1)
    pick = np.where(np.all(np.isnan(target), axis=1) | (ls.case < 0), 0, pick)
    rows = np.arange(m)
    return cw[rows, pick], np.where(np.isfinite(ch[rows, pick]), ch[rows, pick], ls.heights), pick > 0


def consistent_diagonals(w, h, cell_of):
    """Post-processing (1) of §7.1: in every polygonal cell, each triangular sub-cell's lowest block
    (with material) is raised to the largest such lowest height over the cell, so the cell's wall
    has one thickness across its diagonals. Heights only grow (stress at fixed forces drops).
    Returns heights (m, 3)."""
    mat = w > 0
    low = np.where(mat, h, np.inf).min(axis=1)
    low_f = np.where(np.isfinite(low), low, 0.0)
    cell_max = np.zeros(int(cell_of.max()) + 1)
    np.maximum.at(cell_max, cell_of, low_f)
    lift = mat & (h <= low[:, None]) & (h < cell_max[cell_of][:, None])
    return np.where(lift, cell_max[cell_of][:, None], h)


def optimize_cells(V, F, fixed, f, *, youngs_modulus, stress_limit, max_height, min_height=0.0,
                   min_width=0.0, shell_thickness=0.0, poisson_ratio=0.3, volume_model="exact",
                   max_iterations=30, tolerance=1e-3, step_size=1.0, iterations=None,
                   void_stiffness=1e-6, solver="auto",
                   progress=None, cell_of=None, diagonal=None, continuation=None, checkpoint=None,
                   resume=None, stress_factor=None, initial=None, skin_factor=None,
                   block_stiffness="paper") -> CellResult:
    """Minimum-volume block widths and heights by the local-global iteration of paper 001 §7.1.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions (m).
    F : (m, 3) int64
        Triangular cells (the polygonal cells already split), consistently oriented.
    fixed : (n, d) bool
        Supported DOFs (zero displacement), ``d = 3`` (translations) or 6 (with rotations; only
        meaningful with a base shell).
    f : (n, d) or (L, n, d) float64
        Nodal forces (N) (moments N m on rotation DOFs), one or L load cases.
    youngs_modulus : float
        E (Pa) of blocks and base shell.
    stress_limit : float
        ``sigma_0`` (Pa), eq. 6-7.
    max_height, min_height, min_width : float
        Bounds on block heights and widths (m), eq. 2 (the lower bounds are optional, 0 = paper).
    shell_thickness : float
        Base shell thickness ``h_s`` (m); > 0 adds ``K^S`` (:func:`stressform.fem.shell.shell_stiffness`,
        6 DOFs per node) to ``K``. Its own stress is not bounded (the paper bounds the blocks).
    poisson_ratio : float
        Of the base shell.
    volume_model : {"exact", "convex"}
        Local step and reported ``volume``: eq. 1 (non-convex, Prop. 1) or ``sum w h l``.
    max_iterations : int
        Most local steps.
    tolerance : float
        Stop when ``|V_k - V_{k-1}| / V_k < tolerance``.
    step_size : float
        ``s`` of paper 001 Table 1, in (0, 1]: each local step moves the design this fraction of the
        way to the local optimum, ``x_{k+1} = x_k + s (x* - x_k)`` for widths and heights (1: the
        undamped local-global iteration of §7.1).
    iterations : int or None
        ``k`` of Table 1: exactly this many local steps in place of ``max_iterations``, the
        tolerance not consulted (None: stop at ``tolerance`` or ``max_iterations``; ignored when
        ``max_iterations = 0``, a preview or a correction round's re-optimization).
    void_stiffness : float
        Ersatz stiffness fraction (module docstring); 0 disables.
    solver : str
        :func:`stressform.linalg.make_solver` kind.
    progress : callable or None
        Called with every history record (dict).
    cell_of, diagonal, continuation : (m,) int, (m, 3) bool, (3m, 2) int or None
        The polygonal cell of every triangle, its diagonal sides and every block's neighbours
        along its edge line (:func:`.inflate.block_continuations`). Given, the post-processing
        (1) and (2) of §7.1 run before the repair (:func:`consistent_diagonals`,
        :func:`coherent_candidates`; exact volume model only for (2)), and the history gets a
        ``"postprocess"`` record.
    checkpoint : callable or None
        Called after every local step with the state (dict) that ``resume`` continues from: the
        iteration count, the design (widths, heights, case labels), the last local step with its
        runners-up (for the coherence post-processing), the volume the convergence test compares
        with, and the history.
    resume : dict or None
        A state given to ``checkpoint``: the iteration goes on from it (the global step of the
        design it holds first), exactly as the uninterrupted run; post-processing and repair
        follow as usual.
    stress_factor : (m, 3) float64 or None
        Per-block factor ``c >= 1`` on the block stress in the bound: every block meets
        ``c sigma <= sigma_0`` (eq. 6-7; the correction loop's measured solid / beam-model stress,
        issue 22; :meth:`_Global.forces_and_ratio`). None: ones (the paper's problem).
    block_stiffness : {"paper", "trapezoid"}
        A block's section in ``K``: eq. 5's ``w h`` (the paper), or the trapezoid's
        (:func:`effective_widths`; the method's default, measured against the P2 solid).
    skin_factor : (m,) float64 or None
        Per-sub-cell factor ``c_s >= 1`` on the base shell's stress in its bound
        (:func:`_skin_repair`; the correction loop's measured solid / model ratio). None: ones.
    initial : (widths, heights) of (m, 3) float64 or None
        Start the iteration from this design (m) instead of the filled cells at ``h_max`` (the
        correction loop's warm start from the previous round). Blocks without material in it
        (``w h = 0``) carry no force and stay empty.

    Returns
    -------
    CellResult
    """
    if volume_model not in VOLUME_MODELS:
        raise InputError(f"optimize_cells: volume_model must be one of {VOLUME_MODELS}, got {volume_model!r}")
    if not 0.0 < step_size <= 1.0:
        raise InputError(f"optimize_cells: step_size must be in (0, 1], got {step_size}")
    if iterations is not None and max_iterations > 0:
        max_iterations = int(iterations)
    else:
        iterations = None
    if not (stress_limit > 0 and max_height > min_height >= 0 and min_width >= 0 and youngs_modulus > 0):
        raise InputError("optimize_cells: need stress_limit > 0, max_height > min_height >= 0, "
                         "min_width >= 0, youngs_modulus > 0")
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    fixed, loads, single = _as_loads(fixed, f, len(V))
    t0 = time.perf_counter()
    g = _Global(V, F, fixed, loads, youngs_modulus, shell_thickness, poisson_ratio, max_height,
                void_stiffness, solver, block_stiffness)
    m = len(F)
    sigma0 = float(stress_limit)
    if stress_factor is not None:
        c = np.asarray(stress_factor, dtype=np.float64)
        if c.shape != (m, 3) or not np.all(np.isfinite(c) & (c > 0)):
            raise InputError(f"optimize_cells: stress_factor must be (m, 3) = ({m}, 3), finite and > 0, "
                             f"got shape {c.shape}")
        g.stress_factor = c.ravel().copy()
    if skin_factor is not None:
        c = np.asarray(skin_factor, dtype=np.float64)
        if c.shape != (m,) or not np.all(np.isfinite(c) & (c > 0)):
            raise InputError(f"optimize_cells: skin_factor must be (m,) = ({m},), finite and > 0, "
                             f"got shape {c.shape}")
        g.skin_factor = c.copy()
    history = []

    def record(phase, it, w, h, r, vol):
        cv, vc = _volumes(g, w, h)
        mat = w.ravel() > 0
        rr = r[mat]
        hist, _ = np.histogram(rr[rr <= 1.0], bins=HISTOGRAM_EDGES)
        rec = {"iteration": it, "phase": phase, "volume": vol(cv, vc), "volume_exact": float(cv.sum()),
               "volume_convex": vc, "max_stress_ratio": float(rr.max()) if rr.size else 0.0,
               "histogram": hist, "overstressed": int((rr > 1.0).sum()),
               "infeasible_cells": int((case == -1).sum()), "time": time.perf_counter() - t0}
        history.append(rec)
        if progress is not None:
            progress(rec)
        return rec

    def chosen(cv, vc):
        return float(cv.sum()) if volume_model == "exact" else vc

    # initialization: filled solid at h_max
    w = g.a / 3.0
    h = np.full((m, 3), float(max_height))
    case = np.zeros(m, np.int64)
    if initial is not None:
        w, h = (np.array(x, dtype=np.float64).reshape(m, 3) for x in initial)
    ls = None
    converged = False
    previous = None
    it = 0
    if resume is not None:
        w, h, case = (np.asarray(resume[k]) for k in ("widths", "heights", "case"))
        ls = None if resume["local_step"] is None else LocalStep(**resume["local_step"])
        previous, it = resume["previous"], int(resume["iteration"])
        history.extend(resume["history"])
        if history:                               # the history's times go on from the checkpoint's
            t0 -= float(history[-1]["time"])
    while True:
        U = g.solve(w.ravel(), h.ravel())
        gm, gb, r = g.forces_and_ratio(U, w.ravel(), h.ravel(), sigma0)
        rec = record("init" if it == 0 else "optimize", it, w, h, r, chosen)
        if (iterations is None and previous is not None
                and abs(rec["volume"] - previous) < tolerance * abs(rec["volume"])):
            converged = True
            break
        if it >= max_iterations:
            break
        previous = rec["volume"]
        w_prev, h_prev = w, h
        if volume_model == "exact":
            ls = optimal_blocks(g.lengths, gm.reshape(m, 3), gb.reshape(m, 3), max_height=max_height,
                                stress_bound=sigma0, min_height=min_height, min_width=min_width,
                                n_runners_up=COHERENCE_CANDIDATES if continuation is not None else 0)
            w, h, case = ls.widths, ls.heights, ls.case
            h = np.where(np.isfinite(h), h, max_height)
        else:
            w, h = _convex_blocks(g.a, gm.reshape(m, 3), gb.reshape(m, 3), sigma0, max_height,
                                  min_height, min_width)
        if step_size < 1.0:                      # Table 1's s: part of the way to the local optimum
            w = w_prev + step_size * (w - w_prev)
            h = h_prev + step_size * (h - h_prev)
        if min_width == 0:                       # vanishing blocks are void (module docstring)
            w = np.where(w < VOID_WIDTH_RTOL * g.a, 0.0, w)
        it += 1
        if checkpoint is not None:
            checkpoint({"iteration": it, "widths": w, "heights": h, "case": case, "previous": previous,
                        "local_step": None if ls is None else ls._asdict(), "history": history})
    iterations = it
    volume_before = rec["volume"]
    status = "converged" if converged else "corrected" if max_iterations == 0 and initial is not None \
        else "max_iterations"
    post = {}
    if cell_of is not None or continuation is not None:
        if continuation is not None and ls is not None:
            w_c, h_c, changed = coherent_candidates(ls, w, g.a, continuation,
                                                    np.zeros((m, 3), bool) if diagonal is None else diagonal)
            if min_width == 0:
                w_c = np.where(w_c < VOID_WIDTH_RTOL * g.a, 0.0, w_c)
            w, h = w_c, h_c
            post["coherence_cells_changed"] = int(changed.sum())
        if cell_of is not None:
            h_new = consistent_diagonals(w, h, np.asarray(cell_of, np.int64))
            post["diagonal_blocks_raised"] = int((h_new > h).sum())
            h = h_new
        U = g.solve(w.ravel(), h.ravel())
        gm, gb, r = g.forces_and_ratio(U, w.ravel(), h.ravel(), sigma0)
        record("postprocess", iterations, w, h, r, chosen)
        history[-1].update(post)

    # repair: only add material until every block with material satisfies the bound
    w, h, U, r, rounds, infeasible = _repair(g, w, h, U, gm, gb, r, sigma0, max_height,
                                             lambda it, w, h, r: record("repair", it, w, h, r, chosen),
                                             iterations)
    # the skin too (paper 001 bounds the blocks only): walls where the base shell is over the bound
    w, h, U, r, skin, skin_rounds, k, inf_skin = _skin_repair(
        g, w, h, U, r, sigma0, max_height, lambda it, w, h, r: record("skin", it, w, h, r, chosen),
        lambda it, w, h, r: record("repair", it, w, h, r, chosen), iterations + rounds)
    rounds += k
    infeasible |= inf_skin
    if history and shell_thickness > 0:
        history[-1]["skin_stress_ratio"] = float((skin * g.skin_factor).max(initial=0.0))
    ratio = np.where(w.ravel() > 0, r, np.nan).reshape(m, 3)
    skin_over = shell_thickness > 0 and float((skin * g.skin_factor).max(initial=0.0)) > 1.0 + REPAIR_RTOL
    if np.nanmax(ratio, initial=0.0) > 1.0 + REPAIR_RTOL or skin_over:
        status += ", infeasible cells" if infeasible else ", repair failed"
    cv, vc = _volumes(g, w, h)
    U = U.reshape(g.loads_shape[0], g.n, g.d)
    log.info("optimize_cells: %s after %d iterations + %d repair rounds, volume %.4g m^3",
             status, iterations, rounds, chosen(cv, vc))
    return CellResult(widths=w, heights=h, stress_ratio=ratio, volume=chosen(cv, vc),
                      volume_exact=float(cv.sum()), volume_convex=vc, cell_volume=cv,
                      fill=(w / g.a).sum(axis=1), case=case, u=U[0] if single else U,
                      history=history, iterations=iterations, repair_iterations=rounds,
                      volume_before_repair=volume_before, converged=converged, status=status,
                      stress_factor=g.stress_factor.reshape(m, 3).copy(),
                      skin_ratio=skin if shell_thickness > 0 else None, skin_factor=g.skin_factor.copy(),
                      skin_rounds=skin_rounds)
