"""Local step of the cell optimization: per-cell critically stressed blocks of least volume
(paper 001 §7.1, eq. 15-18, Proposition 1, appendix C).

With the block forces ``g^m``, ``g^b`` of eq. 15 held fixed, each triangular cell solves eq. 16
on its own. Writing ``z_i = 1 / h_i``, the critical-stress constraint gives the normalized width
of block ``i`` (eq. 17)::

    y_i = phi_i(z_i) = (g^m_i z_i + 6 g^b_i z_i^2) / (sigma_0 a_i)

(the paper's eq. 16 prints ``h^3``, step 5 prints ``6 g^b z``: both disagree with eq. 15 and with
the stress ``sigma^m + h sigma^b``; eq. 17 and the quadratic fill condition eq. 18 are the
consistent forms and are used here). The cell volume ``V(z)`` of eq. 1 is then a cubic in ``z``
whose Hessian has no positive entry (appendix C), so it is concave along every direction that
moves a group of equally thick blocks together.

Bounds. Besides ``h <= h_max`` (``z >= z_min``) this module takes the optional lower bounds
``h >= min_height`` (``z <= z_max``) and ``w >= min_width``. With the latter, a block's width is
``max(min_width, a phi(z))``: it is under-stressed where the stress needs less than
``min_width``, and since the volume only grows with the height at fixed width, such a block is
best made as thin as the bound allows. So each block's search range is ``[zlo_i, z_max]`` with
``zlo_i = max(z_min, phi_i^-1(min_width / a_i))`` (and ``zlo_i = z_max`` when even that is not
enough to reach the minimal width: the block is *fixed* at ``(min_width, min_height)``). On that
range ``y_i = phi_i(z_i)`` again. With no lower bounds this is exactly eq. 16. A cell where the
least widths alone overfill it (``sum min_width / a_i > 1``) gets least widths scaled to fill
it exactly.

Candidates (Proposition 1, generalized to the bounds). Group the blocks of a minimizer into
classes of equal ``z``. Moving one class together keeps the ordering and, by concavity, one
direction does not increase ``V``; a class can therefore be pushed until it meets a bound, or the
fill constraint ``sum y = 1`` (eq. 18) becomes active. The minimum is thus among these
*structures*: a partition of the three blocks into tie classes, each class *free* (F), *low*
(at ``max zlo`` of its members: thickest allowed) or *high* (at ``z_max``), with

* no free class: the point itself (case 1 when all blocks are at ``h_max``, case 6 otherwise);
* one free class: its ``z`` solves the quadratic fill equation (18) in closed form;
* two free classes: a one-parametric family on the filled face, solved by a bounded 1-D search;
* three free classes (case 2): the 2-D problem on the filled face.

The 1-D families are parametrized by ``u = Y_A(z_A)``, the filled share of the first free class,
over the interval where both classes stay in their ranges (the other class follows in closed form
from eq. 18). They are searched by a uniform scan plus a golden-section refinement of the best
bracket; the 2-D problem by a grid on the filled face plus compass (pattern) refinement. All
of it -- every structure's setup (pinned blocks, class sums, ranges), its search and the exact
volume of eq. 1 -- runs per cell in one numba kernel over the cells (``_candidate_search``), and
the choice among the candidates in another (``_select``). ``_candidates_numpy`` is the earlier
form, structure by structure with the setup vectorized over the cells and the searches in
per-family kernels (``_family_search``, ``_face_search``); the tests keep it as the reference,
and the kernel reproduces it bit for bit (a local step on 4,640 random cells: 0.10 s against
0.13-0.14 s). Each candidate is
re-evaluated with the exact volume of eq. 1 and the feasibility of eq. 2, so a search that stops
short can only lose volume, never feasibility.

Case labels of the chosen structure (sorting blocks by ``z``, the thickest first):

1. not filled, all blocks at ``h_max`` (Prop. 1 case 1);
2. filled, three free classes (Prop. 1 case 2);
3. filled, the thickest class has two or three blocks (``z_1 = z_2``, Prop. 1 case 3);
4. filled, the thinnest class has two blocks (``z_2 = z_3``, Prop. 1 case 4);
5. filled, the thickest block at ``h_max`` (``z_1 = z_min``, Prop. 1 case 5);
6. not filled, some block held by ``min_width`` / ``min_height`` (only with those bounds);
7. filled, a block held by ``min_width`` / ``min_height`` and none of 3-5 (only with bounds);

and -1: no feasible configuration (the cell cannot carry its block forces even filled solid at
``h_max``): the cell is then filled at ``h_max`` with widths in proportion to what the stress
would need, flagged ``feasible = False``. The vertices of the filled face belong to two of 3-5;
they get the first label that applies in the order 3, 4, 5. Candidates of equal volume (to
``EQUAL_VOLUME_RTOL``) are ranked fewest free classes first, so a case-2 search that lands on
an edge or vertex of the filled face is reported as that edge or vertex. (Observed, not
proved: on random and adversarially searched cells the case-2 interior never beat the other
candidates by more than rounding; it is still computed, and shows up among the runners-up.)
"""

from __future__ import annotations

import itertools
import logging
from typing import NamedTuple

import numba
import numpy as np

from .cells import normalized_block_volume, triangle_heights

log = logging.getLogger(__name__)

#: Relative slack on ``sum y <= 1`` when accepting a candidate: rounding of the closed-form roots.
FILL_RTOL = 1e-12
#: Points of the uniform scan of each 1-D family before the golden-section refinement.
SCAN_POINTS_1D = 32
#: Golden-section iterations: shrink the bracket (2 scan steps) by 0.618^40 ~ 4e-9.
GOLDEN_ITERATIONS = 40
#: Grid points per axis on the filled face for case 2, then compass-search iterations. With 48 / 60
#: / 24 / 80 (the earlier values) the 10k-triangle bowl's 25 local steps took 1.6x as long and gave
#: the same design to 1e-12 (274.004 mm^3); the grid-search tests hold either way.
SCAN_POINTS_2D = 12
COMPASS_ITERATIONS = 50
#: Candidates whose widths and heights agree to this (relative to a_i and h_max) are one.
DUPLICATE_RTOL = 1e-7
#: Cells per batch (bounds the memory of the candidate arrays, (cells, 57, 3), to some 20 MB).
CHUNK_CELLS = 16384

_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0
#: Compass directions of the case-2 refinement, in the order tried: +p, -p, +q, -q.
_COMPASS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])

_PARTITIONS = (((0,), (1,), (2,)), ((0, 1), (2,)), ((0, 2), (1,)), ((1, 2), (0,)), ((0, 1, 2),))
#: (partition into tie classes, class kinds) for every structure: 57 in all, fewest free
#: classes first (on equal volumes the simpler configuration is reported).
STRUCTURES = tuple(sorted(((part, kinds) for part in _PARTITIONS
                           for kinds in itertools.product("FLH", repeat=len(part))),
                          key=lambda s: s[1].count("F")))
#: Volumes within this relative distance of a cell's least count as equal when ranking.
EQUAL_VOLUME_RTOL = 1e-12


class LocalStep(NamedTuple):
    """Per-cell result of ``optimal_blocks`` (k cells, r runners-up; lengths in the input unit).

    widths, heights : (k, 3) float64 — block width ``w_i`` and height ``h_i`` per side
    volume : (k,) float64 — exact cell volume, eq. 1 (unit³)
    case : (k,) int64 — structure label 1-7 (module docstring), -1 infeasible cell
    feasible : (k,) bool — eq. 2, the bounds and the stress bound all hold
    runner_widths, runner_heights : (k, r, 3) float64 — the next best distinct candidates,
        by increasing volume (NaN where a cell has fewer)
    runner_volumes : (k, r) float64 — their volumes (inf where none)
    runner_cases : (k, r) int64 — their labels (0 where none)
    """

    widths: np.ndarray
    heights: np.ndarray
    volume: np.ndarray
    case: np.ndarray
    feasible: np.ndarray
    runner_widths: np.ndarray
    runner_heights: np.ndarray
    runner_volumes: np.ndarray
    runner_cases: np.ndarray


class _Cells:
    """Per-cell data of one batch: area (k,), coefficients of phi, ranges of z (k, 3)."""

    def __init__(self, lengths, gm, gb, stress_bound, max_height, min_height, min_width):
        self.area, self.a = triangle_heights(lengths)
        self.cm = gm / (stress_bound * self.a)             # y = cm z + cb z^2   (eq. 17)
        self.cb = 6.0 * gb / (stress_bound * self.a)
        # a cell too narrow for min_width on every side (sum min_width / a_i > 1: a needle of the
        # layout) is filled by its least widths in the same proportion, as the narrow-beam model
        # does, rather than declared unable to carry its (often vanishing) forces
        ymin = min_width / self.a
        total = ymin.sum(axis=1, keepdims=True)
        self.ymin = np.where(total > 1.0, ymin / np.where(total > 1.0, total, 1.0), ymin)
        self.zmin = 1.0 / max_height
        self.zmax = 1.0 / min_height if min_height > 0 else np.inf
        zero = (self.cm == 0) & (self.cb == 0)
        zstar = np.where(zero, np.inf, _inverse(self.cb, self.cm, self.ymin))
        self.fixed = zstar >= self.zmax
        self.zlo = np.where(self.fixed, self.zmax, np.maximum(self.zmin, zstar))

    def phi(self, z):
        """Stress-critical normalized width (eq. 17) of z (k, ..., 3); 0 for unloaded blocks."""
        shape = (z.shape[0],) + (1,) * (z.ndim - 2) + (3,)
        return _quadratic(self.cb.reshape(shape), self.cm.reshape(shape), z)

    def y(self, z):
        shape = (z.shape[0],) + (1,) * (z.ndim - 2) + (3,)
        return np.maximum(self.ymin.reshape(shape), self.phi(z))

    def volume(self, z):
        """Exact volume (eq. 1) of z (k, ..., 3), inf where infeasible (eq. 2 or the z range) or
        NaN (``_point_volume`` per point)."""
        flat = np.ascontiguousarray(z, dtype=np.float64).reshape(z.shape[0], -1, 3)
        v = _volumes(self.area, self.cb, self.cm, self.ymin, self.zlo, self.zmax, flat)
        return v.reshape(z.shape[:-1])


def _quadratic(qa, qb, s):
    """``qa s^2 + qb s`` with qa, qb >= 0 and s possibly inf (0 where both are 0)."""
    with np.errstate(invalid="ignore", over="ignore"):
        return np.where(qb > 0, qb * s, 0.0) + np.where(qa > 0, qa * s * s, 0.0)


def _inverse(qa, qb, target):
    """Non-negative root s of ``qa s^2 + qb s = target`` (qa, qb >= 0), stable form; inf if none."""
    with np.errstate(divide="ignore", invalid="ignore"):
        s = 2.0 * target / (qb + np.sqrt(qb * qb + 4.0 * qa * target))
    s = np.where(target == 0, 0.0, s)
    s = np.where(np.isinf(target), np.inf, s)
    return np.where((target < 0) | np.isnan(s), np.nan, s)


def _class_sums(c, members):
    return sum(c.cb[:, i] for i in members), sum(c.cm[:, i] for i in members)


def _pinned(c, part, kinds):
    """z (k, 3) with pinned classes set (NaN for free ones) and the fill left, 1 - sum y_pinned."""
    k = c.area.shape[0]
    z = np.full((k, 3), np.nan)
    for members, kind in zip(part, kinds):
        if kind == "L":
            z[:, members] = np.max(c.zlo[:, members], axis=1, keepdims=True)
        elif kind == "H":
            z[:, members] = c.zmax
    pinned = ~np.isnan(z)
    y = np.where(pinned, c.y(np.where(pinned, z, c.zlo)), 0.0)
    return z, 1.0 - y.sum(axis=1)


def _free_range(c, members):
    """Lowest z of a free class (k,) and whether the class may be free (no fixed member)."""
    return np.max(c.zlo[:, members], axis=1), ~np.any(c.fixed[:, members], axis=1)


def _structure_one_free(c, part, kinds):
    """z (k, 3) of a structure with one free class (closed form of eq. 18), NaN if impossible."""
    z, rest = _pinned(c, part, kinds)
    members = part[kinds.index("F")]
    lo, ok = _free_range(c, members)
    qa, qb = _class_sums(c, members)
    t = _inverse(qa, qb, rest)
    t = np.where(ok & (t >= lo * (1 - 1e-14)) & (t <= c.zmax), np.maximum(t, lo), np.nan)
    z[:, members] = t[:, None]
    return z


def _family(c, part, kinds):
    """Setup of a one-parametric family (two free classes A and B, the rest pinned), per cell.

    Returns ``z0`` (k, 3) (pinned blocks set, NaN for free ones), ``cls`` (3,) int64 (0 for
    the members of A, 1 for B, -1 pinned), the class sums ``qa_a, qb_a, qa_b, qb_b`` (k,) of
    the coefficients of eq. 17, the fill left to A and B ``rest`` (k,) (eq. 18), their lowest
    ``z`` ``lo_a, lo_b`` (k,), the range ``[u0, u1]`` (k,) of ``u = Y_A(z_A)`` over which both
    classes stay in range and ``ok`` (k,) bool (the family exists; ``u0 = u1 = 0`` where not).
    """
    z0, rest = _pinned(c, part, kinds)
    ia, ib = [i for i, kind in enumerate(kinds) if kind == "F"]
    cls = np.full(3, -1, np.int64)
    cls[list(part[ia])], cls[list(part[ib])] = 0, 1
    lo_a, ok_a = _free_range(c, part[ia])
    lo_b, ok_b = _free_range(c, part[ib])
    qa_a, qb_a = _class_sums(c, part[ia])
    qa_b, qb_b = _class_sums(c, part[ib])
    ya_lo, ya_hi = _quadratic(qa_a, qb_a, lo_a), _quadratic(qa_a, qb_a, c.zmax)
    yb_lo, yb_hi = _quadratic(qa_b, qb_b, lo_b), _quadratic(qa_b, qb_b, c.zmax)
    u0 = np.maximum(ya_lo, rest - yb_hi)
    u1 = np.minimum(ya_hi, rest - yb_lo)
    ok = ok_a & ok_b & (u1 >= u0) & (rest >= 0)
    u0, u1 = np.where(ok, u0, 0.0), np.where(ok, u1, 0.0)
    return z0, cls, qa_a, qb_a, qa_b, qb_b, rest, lo_a, lo_b, u0, u1, ok


def _structure_two_free(c, part, kinds):
    """Best z (k, 3) of a one-parametric family (two free classes), NaN where there is none:
    a uniform scan of ``SCAN_POINTS_1D`` points of ``t`` in [0, 1] (``u = u0 + (u1 - u0) t``)
    plus ``GOLDEN_ITERATIONS`` golden-section steps on the best point's two neighbouring
    intervals, every point at its exact volume (eq. 1)."""
    return _family_search(c.area, c.cb, c.cm, c.ymin, c.zlo, c.zmax, *_family(c, part, kinds),
                          np.linspace(0.0, 1.0, SCAN_POINTS_1D), GOLDEN_ITERATIONS)


def _face(c):
    """Setup of case 2 (all three blocks free on the filled face): the normalized widths at the
    ends of the ranges ``ylo = y(zlo)``, ``yhi = phi(z_max)`` (k, 3) and ``ok`` (k,) bool (no
    block fixed and the face meets the box of the ranges)."""
    k = c.area.shape[0]
    ylo = c.y(c.zlo)
    yhi = c.phi(np.full((k, 3), c.zmax))
    ok = (~np.any(c.fixed, axis=1)
          & (np.maximum(ylo[:, 0], 1.0 - yhi[:, 1] - yhi[:, 2])
             <= np.minimum(yhi[:, 0], 1.0 - ylo[:, 1] - ylo[:, 2])))
    return ylo, yhi, ok


def _structure_three_free(c):
    """Best z (k, 3) of case 2 (filled, all blocks free and distinct), NaN where impossible: a
    ``SCAN_POINTS_2D``² grid on the filled face plus ``COMPASS_ITERATIONS`` compass steps."""
    return _face_search(c.area, c.cb, c.cm, c.ymin, c.zlo, c.zmax, *_face(c),
                        np.linspace(0.0, 1.0, SCAN_POINTS_2D), COMPASS_ITERATIONS)


# --------------------------------------- per-cell kernels (numba): searches, volumes, selection
# One cell per loop iteration, with scalar twins of ``_quadratic``, ``_inverse`` and of eq. 1
# (``cells.normalized_block_volume``): the same operations in the same order as the vectorized
# numpy searches they replaced (numpy's ``maximum`` / ``clip`` NaN rules, ``argmin``'s first
# minimum), which give the same results to the bit (tests/test_reinforce_local.py keeps them as
# the oracle). A cell's data travel as tuples of scalars, ``cell = (A, cb, cm, ymin, zlo, z_max)``
# with the per-block entries as 3-tuples (no array references in the inner loops).

_jit = numba.njit(cache=True, error_model="numpy")
_jit_parallel = numba.njit(cache=True, error_model="numpy", parallel=True)
#: for functions taking arrays inside the parallel loops: inlined, so no reference counting
_jit_inline = numba.njit(cache=True, error_model="numpy", inline="always")


@_jit
def _max1(a, b):
    """``np.maximum`` of two scalars (NaN propagates, ties give ``a``)."""
    return a if a >= b or np.isnan(a) else b


@_jit
def _min1(a, b):
    """``np.minimum`` of two scalars (NaN propagates, ties give ``a``)."""
    return a if a <= b or np.isnan(a) else b


@_jit
def _clip1(x, lo, hi):
    """``np.clip`` of a scalar (NaN stays NaN)."""
    if np.isnan(x):
        return x
    x = x if x > lo else lo
    return x if x < hi else hi


@_jit
def _quadratic1(qa, qb, s):
    """Scalar ``_quadratic``."""
    return (qb * s if qb > 0 else 0.0) + (qa * s * s if qa > 0 else 0.0)


@_jit
def _inverse1(qa, qb, target):
    """Scalar ``_inverse``: 0 at target 0, inf at target inf, NaN for negative or NaN targets."""
    if target < 0:
        return np.nan
    if target == 0:
        return 0.0
    if np.isinf(target):
        return np.inf
    return 2.0 * target / (qb + np.sqrt(qb * qb + 4.0 * qa * target))


@_jit
def _share1(ymin, cb, cm, z):
    """Scalar ``_Cells.y``: the normalized width max(ymin, phi(z)) of one block (eq. 17)."""
    return _max1(ymin, _quadratic1(cb, cm, z))


@_jit_inline
def _row(x, i):
    """Row i of a (k, 3) array as a 3-tuple."""
    return x[i, 0], x[i, 1], x[i, 2]


@_jit_inline
def _cell(i, area, cb, cm, ymin, zlo, zmax):
    """The scalar data of cell i (module comment above)."""
    return area[i], _row(cb, i), _row(cm, i), _row(ymin, i), _row(zlo, i), zmax


@_jit
def _point_volume(cell, z0, z1, z2):
    """Exact volume (eq. 1, as ``cells.normalized_block_volume``) of one cell at z = (z0, z1, z2),
    with y = max(ymin, phi(z)); inf where infeasible: a z outside [zlo (1 - 1e-14), z_max] (or
    NaN), a width not finite, or ``sum y > 1 + FILL_RTOL`` (eq. 2)."""
    area, cb, cm, ymin, zlo, zmax = cell
    y0 = _share1(ymin[0], cb[0], cm[0], z0)
    y1 = _share1(ymin[1], cb[1], cm[1], z1)
    y2 = _share1(ymin[2], cb[2], cm[2], z2)
    slack = 1 - 1e-14
    if not (z0 >= zlo[0] * slack and z1 >= zlo[1] * slack and z2 >= zlo[2] * slack
            and z0 <= zmax and z1 <= zmax and z2 <= zmax
            and np.isfinite(y0) and np.isfinite(y1) and np.isfinite(y2)
            and (y0 + y1) + y2 <= 1.0 + FILL_RTOL):
        return np.inf
    h0, h1, h2 = 1.0 / z0, 1.0 / z1, 1.0 / z2
    if h1 > h0:                              # cells._sort_by_height: non-increasing h
        h0, h1, y0, y1 = h1, h0, y1, y0
    if h2 > h1:
        h1, h2, y1, y2 = h2, h1, y2, y1
    if h1 > h0:
        h0, h1, y0, y1 = h1, h0, y1, y0
    return area * ((2.0 - y0) * y0 * h0 + (2.0 - 2.0 * y0 - y1) * y1 * h1
                   + (2.0 - 2.0 * (y0 + y1) - y2) * y2 * h2)


@_jit
def _argmin_step(v, best):
    """Whether ``v`` replaces ``best`` in ``np.argmin`` (strictly less, or the first NaN)."""
    return v < best or (np.isnan(v) and not np.isnan(best))


@_jit
def _family_point(fam, t):
    """z of one cell on its 1-D family ``fam`` (``_family``'s per-cell values from z0 to u1, and
    z_max) at ``t`` in [0, 1]: class A at ``u = u0 + (u1 - u0) t``, class B at the rest of the
    fill (clipped to the ranges: rounding only)."""
    z0, cls, qa_a, qb_a, qa_b, qb_b, rest, lo_a, lo_b, u0, u1, zmax = fam
    u = u0 + (u1 - u0) * t
    s = _clip1(_inverse1(qa_a, qb_a, u), lo_a, zmax)
    r = _clip1(_inverse1(qa_b, qb_b, _max1(rest - u, 0.0)), lo_b, zmax)
    return (s if cls[0] == 0 else r if cls[0] == 1 else z0[0],
            s if cls[1] == 0 else r if cls[1] == 1 else z0[1],
            s if cls[2] == 0 else r if cls[2] == 1 else z0[2])


@_jit_inline
def _family_cell(cell, fam, grid, iterations):
    """Best z of one cell on its 1-D family: the scan of ``grid`` (n,) points of t (the first
    least volume), then golden-section steps on the best point's two neighbouring intervals."""
    n = grid.shape[0]
    best_t, best_v = 0.0, 0.0
    for j in range(n):
        v = _point_volume(cell, *_family_point(fam, grid[j]))
        if j == 0 or _argmin_step(v, best_v):
            best_t, best_v = grid[j], v
    step = 1.0 / (n - 1)
    lo, hi = _max1(best_t - step, 0.0), _min1(best_t + step, 1.0)
    x1, x2 = hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo)
    f1 = _point_volume(cell, *_family_point(fam, x1))
    f2 = _point_volume(cell, *_family_point(fam, x2))
    for _ in range(iterations):
        left = f1 <= f2                              # minimum in [lo, x2]
        if left:
            hi = x2
            xn = hi - _GOLDEN * (hi - lo)
        else:
            lo = x1
            xn = lo + _GOLDEN * (hi - lo)
        fn = _point_volume(cell, *_family_point(fam, xn))
        if left:
            x1, x2, f1, f2 = xn, x1, fn, f1
        else:
            x1, x2, f1, f2 = x2, xn, f2, fn
        if fn < best_v:
            best_t, best_v = xn, fn
    return _family_point(fam, best_t)


@_jit_parallel
def _family_search(area, cb, cm, ymin, zlo, zmax, z0, cls, qa_a, qb_a, qa_b, qb_b, rest, lo_a, lo_b,
                   u0, u1, ok, grid, iterations):
    """Best z (k, 3) on each cell's 1-D family (see ``_family``, ``_family_cell``), NaN where
    not ok."""
    out = np.full((area.shape[0], 3), np.nan)
    members = (cls[0], cls[1], cls[2])
    for i in numba.prange(area.shape[0]):
        if ok[i]:
            fam = (_row(z0, i), members, qa_a[i], qb_a[i], qa_b[i], qb_b[i], rest[i], lo_a[i], lo_b[i],
                   u0[i], u1[i], zmax)
            za, zb, zc = _family_cell(_cell(i, area, cb, cm, ymin, zlo, zmax), fam, grid, iterations)
            out[i, 0], out[i, 1], out[i, 2] = za, zb, zc
    return out


@_jit
def _face_point(cell, ylo, yhi, p, q):
    """z of one cell on the filled face (all classes free) at (p, q) in [0, 1]²: y_0 over its
    range at p, y_1 over the range left at q, y_2 the rest (clipped to the ranges: rounding)."""
    _, cb, cm, _, zlo, zmax = cell
    a0 = _max1(ylo[0], 1.0 - yhi[1] - yhi[2])
    b0 = _min1(yhi[0], 1.0 - ylo[1] - ylo[2])
    y0 = a0 + (b0 - a0) * p
    a1 = _max1(ylo[1], 1.0 - y0 - yhi[2])
    b1 = _min1(yhi[1], 1.0 - y0 - ylo[2])
    y1 = a1 + (b1 - a1) * q
    y2 = _max1(1.0 - y0 - y1, 0.0)
    return (_clip1(_inverse1(cb[0], cm[0], y0), zlo[0], zmax),
            _clip1(_inverse1(cb[1], cm[1], y1), zlo[1], zmax),
            _clip1(_inverse1(cb[2], cm[2], y2), zlo[2], zmax))


@_jit_inline
def _face_cell(cell, ylo, yhi, grid, iterations):
    """Best z of case 2 in one cell: the ``grid`` (n,)² scan of (p, q) (p the slower index, the
    first least volume), then compass steps in the order +p, -p, +q, -q (the first best one is
    taken where it improves; the step halves where none does)."""
    n = grid.shape[0]
    p, q, best_v = 0.0, 0.0, 0.0
    for a in range(n):
        for b in range(n):
            v = _point_volume(cell, *_face_point(cell, ylo, yhi, grid[a], grid[b]))
            if (a == 0 and b == 0) or _argmin_step(v, best_v):
                p, q, best_v = grid[a], grid[b], v
    step = 1.0 / (n - 1)
    for _ in range(iterations):
        pb, qb, vb = 0.0, 0.0, 0.0
        for d in range(4):
            pn = _clip1(p + step * _COMPASS[d, 0], 0.0, 1.0)
            qn = _clip1(q + step * _COMPASS[d, 1], 0.0, 1.0)
            v = _point_volume(cell, *_face_point(cell, ylo, yhi, pn, qn))
            if d == 0 or _argmin_step(v, vb):
                pb, qb, vb = pn, qn, v
        if vb < best_v:
            p, q, best_v = pb, qb, vb
        else:
            step = 0.5 * step
    return _face_point(cell, ylo, yhi, p, q)


@_jit_parallel
def _face_search(area, cb, cm, ymin, zlo, zmax, ylo, yhi, ok, grid, iterations):
    """Best z (k, 3) of case 2 per cell (see ``_face``, ``_face_cell``), NaN where not ok."""
    out = np.full((area.shape[0], 3), np.nan)
    for i in numba.prange(area.shape[0]):
        if ok[i]:
            za, zb, zc = _face_cell(_cell(i, area, cb, cm, ymin, zlo, zmax), _row(ylo, i), _row(yhi, i),
                                    grid, iterations)
            out[i, 0], out[i, 1], out[i, 2] = za, zb, zc
    return out


@_jit_parallel
def _volumes(area, cb, cm, ymin, zlo, zmax, z):
    """``_point_volume`` of z (k, n, 3) per cell and point: (k, n), inf where infeasible."""
    out = np.empty(z.shape[:2])
    for i in numba.prange(z.shape[0]):
        cell = _cell(i, area, cb, cm, ymin, zlo, zmax)
        for j in range(z.shape[1]):
            out[i, j] = _point_volume(cell, z[i, j, 0], z[i, j, 1], z[i, j, 2])
    return out


@_jit_parallel
def _select(cb, cm, ymin, a, z, v, labels, order, tol_h, m):
    """The best ``m`` distinct candidates per cell, in ``order`` (k, C) (increasing volume): a
    candidate of finite volume v (k, C) is kept unless its widths and heights, from z (k, C, 3),
    are within ``DUPLICATE_RTOL a_i`` and ``tol_h`` of a kept one's. Returns volumes (k, m) (inf
    where fewer), widths and heights (k, m, 3) (NaN there) and labels (k, m) (0 there)."""
    k, n_cand = v.shape
    sel_v = np.full((k, m), np.inf)
    sel_w, sel_h = np.full((k, m, 3), np.nan), np.full((k, m, 3), np.nan)
    sel_c = np.zeros((k, m), np.int64)
    for i in numba.prange(k):
        count = 0
        for jj in range(n_cand):
            j = order[i, jj]
            if count == m:
                break
            if not np.isfinite(v[i, j]):
                continue
            w0 = _share1(ymin[i, 0], cb[i, 0], cm[i, 0], z[i, j, 0]) * a[i, 0]
            w1 = _share1(ymin[i, 1], cb[i, 1], cm[i, 1], z[i, j, 1]) * a[i, 1]
            w2 = _share1(ymin[i, 2], cb[i, 2], cm[i, 2], z[i, j, 2]) * a[i, 2]
            h0, h1, h2 = 1.0 / z[i, j, 0], 1.0 / z[i, j, 1], 1.0 / z[i, j, 2]
            seen = False
            for s in range(count):
                if (abs(sel_w[i, s, 0] - w0) <= DUPLICATE_RTOL * a[i, 0]
                        and abs(sel_w[i, s, 1] - w1) <= DUPLICATE_RTOL * a[i, 1]
                        and abs(sel_w[i, s, 2] - w2) <= DUPLICATE_RTOL * a[i, 2]
                        and abs(sel_h[i, s, 0] - h0) <= tol_h and abs(sel_h[i, s, 1] - h1) <= tol_h
                        and abs(sel_h[i, s, 2] - h2) <= tol_h):
                    seen = True
                    break
            if not seen:
                sel_v[i, count], sel_c[i, count] = v[i, j], labels[i, j]
                sel_w[i, count, 0], sel_w[i, count, 1], sel_w[i, count, 2] = w0, w1, w2
                sel_h[i, count, 0], sel_h[i, count, 1], sel_h[i, count, 2] = h0, h1, h2
                count += 1
    return sel_v, sel_w, sel_h, sel_c


#: The 1-D and 2-D searches as called (not inlined) functions for ``_cell_candidates``: inlined
#: there too, the module's cold compile took 14.9 s instead of 13.6 s and a local step on 4,640
#: cells was no faster (0.11-0.13 s against 0.10 s).
_family_cell_called = _jit(_family_cell.py_func)
_face_cell_called = _jit(_face_cell.py_func)


def _structure_tables():
    """STRUCTURES as arrays for ``_candidate_search``: class of each block (57, 3), kind of each
    class (57, 3: 0 free, 1 low, 2 high, -1 none), number of classes and of free classes (57,)."""
    n = len(STRUCTURES)
    block_class, class_kind = np.full((n, 3), -1, np.int64), np.full((n, 3), -1, np.int64)
    n_classes, n_free = np.zeros(n, np.int64), np.zeros(n, np.int64)
    for s, (part, kinds) in enumerate(STRUCTURES):
        for c, (members, kind) in enumerate(zip(part, kinds)):
            block_class[s, list(members)] = c
            class_kind[s, c] = "FLH".index(kind)
        n_classes[s], n_free[s] = len(part), kinds.count("F")
    return block_class, class_kind, n_classes, n_free


_TABLES = _structure_tables()


@_jit_inline
def _class_max(s, c, block_class, x):
    """``np.max`` of x (3-tuple) over the members of class c of structure s."""
    out, first = np.nan, True
    for j in range(3):
        if block_class[s, j] == c:
            out = x[j] if first else _max1(out, x[j])
            first = False
    return out


@_jit_inline
def _class_sum(s, c, block_class, x):
    """Sum of x (3-tuple) over the members of class c (in block order, as ``_class_sums``)."""
    out = 0.0
    for j in range(3):
        if block_class[s, j] == c:
            out = out + x[j]
    return out


@_jit_inline
def _class_fixed(s, c, block_class, fixed):
    """Whether a member of class c is fixed (``_free_range``'s second value, negated)."""
    for j in range(3):
        if block_class[s, j] == c and fixed[j]:
            return True
    return False


@_jit_inline
def _structure_label(s, z, zmin, block_class, class_kind, n_classes, n_free):
    """``_label`` of one cell's candidate z (3,) of structure s."""
    if n_free[s] == 0:
        return 1 if (z[0] == zmin and z[1] == zmin and z[2] == zmin) else 6
    if n_free[s] == 3:
        return 2
    thick, thin, low_at_zmin = -1, -1, False
    v_thick, v_thin, size_thick, size_thin = 0.0, 0.0, 0, 0
    for c in range(n_classes[s]):
        size, v = 0, np.nan
        for j in range(3):
            if block_class[s, j] == c:
                if size == 0:
                    v = z[j]
                size += 1
        # np.argmin / np.argmax: the first NaN, else the first extreme
        if thick < 0 or (not np.isnan(v_thick) and (np.isnan(v) or v < v_thick)):
            thick, v_thick, size_thick = c, v, size
        if thin < 0 or (not np.isnan(v_thin) and (np.isnan(v) or v > v_thin)):
            thin, v_thin, size_thin = c, v, size
        if class_kind[s, c] == 1 and v == zmin:
            low_at_zmin = True
    if size_thick >= 2:
        return 3
    if size_thin >= 2:
        return 4
    return 5 if low_at_zmin else 7


@_jit_parallel
def _candidate_search(area, cb, cm, ymin, zlo, zmax, zmin, fixed, block_class, class_kind, n_classes,
                      n_free, grid1, iterations1, grid2, iterations2):
    """Every structure's candidate of every cell (the per-cell form of ``_candidates_numpy``, the
    same operations in the same order): z (k, S, 3), exact volume (k, S) (inf where infeasible)
    and case label (k, S)."""
    k, n_struct = area.shape[0], block_class.shape[0]
    out_z = np.full((k, n_struct, 3), np.nan)
    out_v = np.empty((k, n_struct))
    out_label = np.zeros((k, n_struct), np.int64)
    for i in numba.prange(k):
        _cell_candidates(i, area, cb, cm, ymin, zlo, zmax, zmin, fixed, block_class, class_kind, n_classes,
                         n_free, grid1, iterations1, grid2, iterations2, out_z, out_v, out_label)
    return out_z, out_v, out_label


@_jit
def _cell_candidates(i, area, cb, cm, ymin, zlo, zmax, zmin, fixed, block_class, class_kind, n_classes,
                     n_free, grid1, iterations1, grid2, iterations2, out_z, out_v, out_label):
    """``_candidate_search`` for cell i, into row i of out_z, out_v, out_label (a function of its
    own: numba's parallel array analysis does not follow the cell tuples)."""
    n_struct = block_class.shape[0]
    cell = _cell(i, area, cb, cm, ymin, zlo, zmax)
    cbi, cmi, ymi, zli = cell[1], cell[2], cell[3], cell[4]
    fx = (fixed[i, 0], fixed[i, 1], fixed[i, 2])
    z = np.empty(3)
    for s in range(n_struct):
        # pinned classes (``_pinned``): low at their members' largest zlo, high at z_max
        for j in range(3):
            z[j] = np.nan
        for c in range(n_classes[s]):
            kind = class_kind[s, c]
            if kind != 0:
                val = zmax if kind == 2 else _class_max(s, c, block_class, zli)
                for j in range(3):
                    if block_class[s, j] == c:
                        z[j] = val
        y0 = 0.0 if np.isnan(z[0]) else _share1(ymi[0], cbi[0], cmi[0], z[0])
        y1 = 0.0 if np.isnan(z[1]) else _share1(ymi[1], cbi[1], cmi[1], z[1])
        y2 = 0.0 if np.isnan(z[2]) else _share1(ymi[2], cbi[2], cmi[2], z[2])
        rest = 1.0 - ((y0 + y1) + y2)
        nf = n_free[s]
        if nf == 0:
            if not rest >= -FILL_RTOL:
                z[0], z[1], z[2] = np.nan, np.nan, np.nan
        elif nf == 3:                                   # case 2 (``_face``)
            ylo = (_share1(ymi[0], cbi[0], cmi[0], zli[0]), _share1(ymi[1], cbi[1], cmi[1], zli[1]),
                   _share1(ymi[2], cbi[2], cmi[2], zli[2]))
            yhi = (_quadratic1(cbi[0], cmi[0], zmax), _quadratic1(cbi[1], cmi[1], zmax),
                   _quadratic1(cbi[2], cmi[2], zmax))
            ok = (not (fx[0] or fx[1] or fx[2])
                  and _max1(ylo[0], 1.0 - yhi[1] - yhi[2]) <= _min1(yhi[0], 1.0 - ylo[1] - ylo[2]))
            if ok:
                z[0], z[1], z[2] = _face_cell_called(cell, ylo, yhi, grid2, iterations2)
        else:
            ia, ib = -1, -1
            for c in range(n_classes[s]):
                if class_kind[s, c] == 0:
                    if ia < 0:
                        ia = c
                    else:
                        ib = c
            lo_a = _class_max(s, ia, block_class, zli)
            qa_a, qb_a = _class_sum(s, ia, block_class, cbi), _class_sum(s, ia, block_class, cmi)
            ok_a = not _class_fixed(s, ia, block_class, fx)
            if nf == 1:                                 # closed form of eq. 18
                t = _inverse1(qa_a, qb_a, rest)
                t = _max1(t, lo_a) if (ok_a and t >= lo_a * (1 - 1e-14) and t <= zmax) else np.nan
                for j in range(3):
                    if block_class[s, j] == ia:
                        z[j] = t
            else:                                       # 1-D family (``_family``)
                lo_b = _class_max(s, ib, block_class, zli)
                qa_b, qb_b = _class_sum(s, ib, block_class, cbi), _class_sum(s, ib, block_class, cmi)
                ok_b = not _class_fixed(s, ib, block_class, fx)
                u0 = _max1(_quadratic1(qa_a, qb_a, lo_a), rest - _quadratic1(qa_b, qb_b, zmax))
                u1 = _min1(_quadratic1(qa_a, qb_a, zmax), rest - _quadratic1(qa_b, qb_b, lo_b))
                if ok_a and ok_b and u1 >= u0 and rest >= 0:
                    members = (0 if block_class[s, 0] == ia else 1 if block_class[s, 0] == ib else -1,
                               0 if block_class[s, 1] == ia else 1 if block_class[s, 1] == ib else -1,
                               0 if block_class[s, 2] == ia else 1 if block_class[s, 2] == ib else -1)
                    fam = ((z[0], z[1], z[2]), members, qa_a, qb_a, qa_b, qb_b, rest, lo_a, lo_b, u0, u1,
                           zmax)
                    z[0], z[1], z[2] = _family_cell_called(cell, fam, grid1, iterations1)
                else:
                    z[0], z[1], z[2] = np.nan, np.nan, np.nan
        out_z[i, s, 0], out_z[i, s, 1], out_z[i, s, 2] = z[0], z[1], z[2]
        out_v[i, s] = _point_volume(cell, z[0], z[1], z[2])
        out_label[i, s] = _structure_label(s, z, zmin, block_class, class_kind, n_classes, n_free)


def _label(c, part, kinds, z):
    """Case label (k,) of a structure's candidate z (k, 3), see the module docstring."""
    n_free = kinds.count("F")
    if n_free == 0:
        at_max = np.all(z == c.zmin, axis=1)
        return np.where(at_max, 1, 6)
    if n_free == 3:
        return np.full(z.shape[0], 2)
    values = np.stack([z[:, m[0]] for m in part], axis=1)          # (k, classes)
    sizes = np.array([len(m) for m in part])
    thick, thin = np.argmin(values, axis=1), np.argmax(values, axis=1)
    kind_low = np.array([kd == "L" for kd in kinds])
    low_at_zmin = np.any(kind_low & (values == c.zmin), axis=1)     # then it is the thickest
    return np.select([sizes[thick] >= 2, sizes[thin] >= 2, low_at_zmin], [3, 4, 5], 7)


def _candidates(c):
    """All structure candidates of a batch: z (k, C, 3), volume (k, C), label (k, C), by the
    per-cell kernel ``_candidate_search`` (bit-identical to ``_candidates_numpy``)."""
    return _candidate_search(c.area, c.cb, c.cm, c.ymin, c.zlo, c.zmax, c.zmin, c.fixed, *_TABLES,
                             np.linspace(0.0, 1.0, SCAN_POINTS_1D), GOLDEN_ITERATIONS,
                             np.linspace(0.0, 1.0, SCAN_POINTS_2D), COMPASS_ITERATIONS)


def _candidates_numpy(c):
    """All structure candidates of a batch, structure by structure with numpy setup (the form
    ``_candidate_search`` replaced; kept as the tests' reference): z (k, C, 3), volume (k, C),
    label (k, C)."""
    zs, labels = [], []
    for part, kinds in STRUCTURES:
        n_free = kinds.count("F")
        if n_free == 0:
            z, rest = _pinned(c, part, kinds)
            z = np.where((rest >= -FILL_RTOL)[:, None], z, np.nan)
        elif n_free == 1:
            z = _structure_one_free(c, part, kinds)
        elif n_free == 2:
            z = _structure_two_free(c, part, kinds)
        else:
            z = _structure_three_free(c)
        zs.append(z)
        labels.append(_label(c, part, kinds, z))
    z = np.stack(zs, axis=1)
    return z, c.volume(z), np.stack(labels, axis=1)


def optimal_blocks(lengths, membrane_force, bending_force, *, max_height, stress_bound=1.0,
                   min_height=0.0, min_width=0.0, n_runners_up=4):
    """Least-volume critically stressed blocks of every triangular cell, paper 001 eq. 16.

    Parameters
    ----------
    lengths : (k, 3) float64
        Side lengths ``l_i`` of each triangular cell (unit L).
    membrane_force : (k, 3) float64
        ``g^m_i >= 0``, the membrane block force of eq. 15 (``w h sigma^m``, force).
    bending_force : (k, 3) float64
        ``g^b_i >= 0``, the bending block force of eq. 15 (``w h^3 sigma^b / 6``, force x L).
    max_height : float
        ``h_max`` (L), eq. 2.
    stress_bound : float
        ``sigma_0`` (force / L²); the block stress ``sigma^m + h sigma^b`` may not exceed it.
    min_height, min_width : float
        Optional lower bounds on ``h_i`` and ``w_i`` (L); 0 is the paper's eq. 2.
    n_runners_up : int
        How many next-best distinct candidates to return per cell (for the coherence
        post-processing of §7.1).

    Returns
    -------
    LocalStep
        Widths, heights, volumes, case labels, feasibility and the runners-up; see ``LocalStep``.
    """
    lengths = np.atleast_2d(np.asarray(lengths, dtype=np.float64))
    gm = np.broadcast_to(np.asarray(membrane_force, dtype=np.float64), lengths.shape)
    gb = np.broadcast_to(np.asarray(bending_force, dtype=np.float64), lengths.shape)
    if np.any(gm < 0) or np.any(gb < 0):
        raise ValueError("block forces g^m, g^b are magnitudes (eq. 15): expected >= 0")
    if not (max_height > 0 and stress_bound > 0 and 0 <= min_height < max_height and min_width >= 0):
        raise ValueError("expected max_height > min_height >= 0, stress_bound > 0, min_width >= 0")
    parts = [_solve_batch(lengths[s], gm[s], gb[s], stress_bound, max_height, min_height, min_width,
                          n_runners_up)
             for s in (slice(i, i + CHUNK_CELLS) for i in range(0, lengths.shape[0], CHUNK_CELLS))]
    return LocalStep(*(np.concatenate(x, axis=0) for x in zip(*parts)))


def _solve_batch(lengths, gm, gb, stress_bound, max_height, min_height, min_width, n_runners_up):
    c = _Cells(lengths, gm, gb, stress_bound, max_height, min_height, min_width)
    z, v, labels = _candidates(c)
    k = v.shape[0]
    # by increasing volume, keep the best 1 + r candidates that differ from all kept ones
    vmin = np.min(v, axis=1, keepdims=True)
    order = np.argsort(np.where(v <= vmin * (1 + EQUAL_VOLUME_RTOL), vmin, v), axis=1, kind="stable")
    sel_v, sel_w, sel_h, sel_c = _select(c.cb, c.cm, c.ymin, c.a, z, v, labels.astype(np.int64), order,
                                         DUPLICATE_RTOL * max_height, 1 + n_runners_up)
    sel_keep = np.isfinite(sel_v)

    feasible = sel_keep[:, 0]
    widths, heights, volume, case = sel_w[:, 0], sel_h[:, 0], sel_v[:, 0], sel_c[:, 0].astype(np.int64)
    if not np.all(feasible):                  # overloaded cells: fill solid at h_max
        bad = ~feasible
        need = c.y(np.full((k, 3), c.zmin))[bad]
        yfill = need / np.sum(need, axis=1, keepdims=True)
        widths[bad] = yfill * c.a[bad]
        heights[bad] = max_height
        volume[bad] = normalized_block_volume(c.area[bad], yfill, heights[bad])
        case[bad] = -1
        log.debug("%d of %d cells cannot carry their block forces at h_max", bad.sum(), k)
    return (widths, heights, volume, case, feasible, sel_w[:, 1:], sel_h[:, 1:], sel_v[:, 1:],
            sel_c[:, 1:].astype(np.int64))
