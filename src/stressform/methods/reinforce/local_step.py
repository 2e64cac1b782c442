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
bracket, all cells and all families at once; the 2-D problem by a grid on the filled face plus
compass (pattern) refinement. Each candidate is re-evaluated with the exact volume of eq. 1 and
the feasibility of eq. 2, so a search that stops short can only lose volume, never feasibility.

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
#: Cells per vectorized batch (bounds the memory of the scans to a few tens of MB).
CHUNK_CELLS = 2048

_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0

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
        """Exact volume (eq. 1) of z (k, ..., 3), inf where infeasible (eq. 2 or the z range)."""
        shape = (z.shape[0],) + (1,) * (z.ndim - 2) + (3,)
        y = self.y(z)
        with np.errstate(divide="ignore"):
            h = 1.0 / z
        ok = np.all((z >= self.zlo.reshape(shape) * (1 - 1e-14)) & (z <= self.zmax) & np.isfinite(y),
                    axis=-1)
        ok &= np.sum(y, axis=-1) <= 1.0 + FILL_RTOL
        area = self.area.reshape(shape[:-1])
        with np.errstate(invalid="ignore"):
            v = normalized_block_volume(area, np.where(ok[..., None], y, 0.0), np.where(ok[..., None], h, 0.0))
        return np.where(ok, v, np.inf)


def _quadratic(qa, qb, s):
    """``qa s^2 + qb s`` with qa, qb >= 0 and s possibly inf (0 where both are 0)."""
    with np.errstate(invalid="ignore"):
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


def _family_points(c, z0, ma, mb, qa_a, qb_a, qa_b, qb_b, rest, lo_a, lo_b, u):
    """z (k, n, 3) on a 1-D family at filled shares u (k, n) of class A (class B gets the rest)."""
    z = np.repeat(z0[:, None, :], u.shape[1], axis=1)
    s = _inverse(qa_a[:, None], qb_a[:, None], u)
    t = _inverse(qa_b[:, None], qb_b[:, None], np.maximum(rest[:, None] - u, 0.0))
    z[:, :, ma] = np.clip(s, lo_a[:, None], c.zmax)[:, :, None]      # clip: rounding only
    z[:, :, mb] = np.clip(t, lo_b[:, None], c.zmax)[:, :, None]
    return z


def _structure_two_free(c, part, kinds):
    """Best z (k, 3) of a one-parametric family (two free classes) and its volume (k,)."""
    z0, rest = _pinned(c, part, kinds)
    ia, ib = [i for i, kind in enumerate(kinds) if kind == "F"]
    ma, mb = list(part[ia]), list(part[ib])
    lo_a, ok_a = _free_range(c, ma)
    lo_b, ok_b = _free_range(c, mb)
    qa_a, qb_a = _class_sums(c, ma)
    qa_b, qb_b = _class_sums(c, mb)
    ya_lo, ya_hi = _quadratic(qa_a, qb_a, lo_a), _quadratic(qa_a, qb_a, c.zmax)
    yb_lo, yb_hi = _quadratic(qa_b, qb_b, lo_b), _quadratic(qa_b, qb_b, c.zmax)
    u0 = np.maximum(ya_lo, rest - yb_hi)
    u1 = np.minimum(ya_hi, rest - yb_lo)
    ok = ok_a & ok_b & (u1 >= u0) & (rest >= 0)
    u0, u1 = np.where(ok, u0, 0.0), np.where(ok, u1, 0.0)
    args = (c, z0, ma, mb, qa_a, qb_a, qa_b, qb_b, rest, lo_a, lo_b)

    def evaluate(t):                                   # t (k, n) in [0, 1] along the family
        zz = _family_points(*args, u0[:, None] + (u1 - u0)[:, None] * t)
        return zz, c.volume(zz)

    grid = np.broadcast_to(np.linspace(0.0, 1.0, SCAN_POINTS_1D), (u0.shape[0], SCAN_POINTS_1D))
    zs, vs = evaluate(grid)
    j = np.argmin(vs, axis=1)
    rows = np.arange(u0.shape[0])
    best_z, best_v = zs[rows, j], vs[rows, j]
    step = 1.0 / (SCAN_POINTS_1D - 1)
    lo = np.maximum(grid[rows, j] - step, 0.0)
    hi = np.minimum(grid[rows, j] + step, 1.0)
    x1, x2 = hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo)
    z1, f1 = (r[:, 0] for r in evaluate(x1[:, None]))
    z2, f2 = (r[:, 0] for r in evaluate(x2[:, None]))
    for _ in range(GOLDEN_ITERATIONS):
        left = f1 <= f2                                 # minimum in [lo, x2]
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        xn = np.where(left, hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo))
        zn, fn = evaluate(xn[:, None])
        zn, fn = zn[:, 0], fn[:, 0]
        x1, x2 = np.where(left, xn, x2), np.where(left, x1, xn)
        z1, z2 = np.where(left[:, None], zn, z2), np.where(left[:, None], z1, zn)
        f1, f2 = np.where(left, fn, f2), np.where(left, f1, fn)
        better = fn < best_v
        best_v = np.where(better, fn, best_v)
        best_z = np.where(better[:, None], zn, best_z)
    best_z = np.where(ok[:, None], best_z, np.nan)
    return best_z


def _face_points(c, p, q, ylo, yhi):
    """z (k, n, 3) on the filled face with all classes free, from (p, q) (k, n) in [0, 1]²."""
    a0 = np.maximum(ylo[:, 0], 1.0 - yhi[:, 1] - yhi[:, 2])[:, None]
    b0 = np.minimum(yhi[:, 0], 1.0 - ylo[:, 1] - ylo[:, 2])[:, None]
    y0 = a0 + (b0 - a0) * p
    a1 = np.maximum(ylo[:, 1, None], 1.0 - y0 - yhi[:, 2, None])
    b1 = np.minimum(yhi[:, 1, None], 1.0 - y0 - ylo[:, 2, None])
    y1 = a1 + (b1 - a1) * q
    y = np.stack([y0, y1, np.maximum(1.0 - y0 - y1, 0.0)], axis=-1)
    z = _inverse(c.cb[:, None, :], c.cm[:, None, :], y)
    return np.clip(z, c.zlo[:, None, :], c.zmax)                     # clip: rounding only


def _structure_three_free(c):
    """Best z (k, 3) of case 2 (filled, all blocks free and distinct) by grid + compass search."""
    k = c.area.shape[0]
    ylo = c.y(c.zlo)
    yhi = c.phi(np.full((k, 3), c.zmax))
    ok = (~np.any(c.fixed, axis=1)
          & (np.maximum(ylo[:, 0], 1.0 - yhi[:, 1] - yhi[:, 2])
             <= np.minimum(yhi[:, 0], 1.0 - ylo[:, 1] - ylo[:, 2])))

    def evaluate(p, q):
        zz = _face_points(c, p, q, ylo, yhi)
        return zz, c.volume(zz)

    g = np.linspace(0.0, 1.0, SCAN_POINTS_2D)
    pp, qq = [np.broadcast_to(x.ravel(), (k, x.size)) for x in np.meshgrid(g, g, indexing="ij")]
    zs, vs = evaluate(pp, qq)
    j = np.argmin(vs, axis=1)
    rows = np.arange(k)
    p, q, best_v, best_z = pp[rows, j], qq[rows, j], vs[rows, j], zs[rows, j]
    step = np.full(k, 1.0 / (SCAN_POINTS_2D - 1))
    dirs = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    for _ in range(COMPASS_ITERATIONS):
        pn = np.clip(p[:, None] + step[:, None] * dirs[:, 0], 0.0, 1.0)
        qn = np.clip(q[:, None] + step[:, None] * dirs[:, 1], 0.0, 1.0)
        zn, vn = evaluate(pn, qn)
        jn = np.argmin(vn, axis=1)
        vb = vn[rows, jn]
        better = vb < best_v
        p = np.where(better, pn[rows, jn], p)
        q = np.where(better, qn[rows, jn], q)
        best_z = np.where(better[:, None], zn[rows, jn], best_z)
        best_v = np.where(better, vb, best_v)
        step = np.where(better, step, 0.5 * step)
    return np.where(ok[:, None], best_z, np.nan)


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
    """All structure candidates of a batch: z (k, C, 3), volume (k, C), label (k, C)."""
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
    with np.errstate(invalid="ignore"):
        v = c.volume(np.where(np.isnan(z), c.zmax, z))
    v = np.where(np.any(np.isnan(z), axis=-1), np.inf, v)
    return z, v, np.stack(labels, axis=1)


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
    k, n_cand = v.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        y = c.y(np.where(np.isnan(z), c.zmax, z))
        h = np.where(np.isnan(z), np.nan, 1.0 / z)
    w = y * c.a[:, None, :]
    # by increasing volume, keep the best 1 + r candidates that differ from all kept ones
    vmin = np.min(v, axis=1, keepdims=True)
    order = np.argsort(np.where(v <= vmin * (1 + EQUAL_VOLUME_RTOL), vmin, v), axis=1, kind="stable")
    v, w, h, labels = (np.take_along_axis(x, order[..., None] if x.ndim == 3 else order, axis=1)
                       for x in (v, w, h, labels))
    m = 1 + n_runners_up
    rows = np.arange(k)
    sel_v = np.full((k, m), np.inf)
    sel_w, sel_h = np.full((k, m, 3), np.nan), np.full((k, m, 3), np.nan)
    sel_c = np.zeros((k, m), np.int64)
    count = np.zeros(k, np.int64)
    tol_w, tol_h = DUPLICATE_RTOL * c.a[:, None, :], DUPLICATE_RTOL * max_height
    for j in range(n_cand):                   # over the 57 structures, all cells at once
        with np.errstate(invalid="ignore"):
            seen = np.any(np.all((np.abs(sel_w - w[:, j, None]) <= tol_w)
                                 & (np.abs(sel_h - h[:, j, None]) <= tol_h), axis=-1), axis=1)
        add = np.isfinite(v[:, j]) & ~seen & (count < m)
        r_add, slot = rows[add], count[add]
        sel_v[r_add, slot], sel_w[r_add, slot], sel_h[r_add, slot] = v[add, j], w[add, j], h[add, j]
        sel_c[r_add, slot] = labels[add, j]
        count += add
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
