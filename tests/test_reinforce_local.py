"""Block volume model (paper 001 eq. 1-2) and the local step of the cell optimization
(paper 001 eq. 15-18, Proposition 1) against independent references."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from stressform.methods.reinforce.cells import (
    block_constraints,
    block_feasible,
    block_volume,
    block_volume_gradient,
    narrow_beam_volume,
    normalized_block_volume,
    triangle_heights,
)
from stressform.methods.reinforce import local_step
from stressform.methods.reinforce.local_step import optimal_blocks

#: Relative slack on eq. 2 and on the stress bound (rounding of closed-form roots only).
FEAS_RTOL = 1e-9


def random_cells(rng, k):
    """k triangles with sides in [0.5, 1.5] (no sliver below ~1/20 of the perimeter)."""
    while True:
        l = rng.uniform(0.5, 1.5, (2 * k, 3))
        s = np.sort(l, axis=1)
        l = l[s[:, 0] + s[:, 1] > 1.1 * s[:, 2]]
        if len(l) >= k:
            return l[:k]


def random_forces(rng, k):
    """Block forces over several decades, each block membrane-, bending- or mixed-dominated."""
    gm = 10 ** rng.uniform(-3.5, -0.7, (k, 3))
    gb = 10 ** rng.uniform(-5.0, -1.9, (k, 3))
    mode = rng.integers(0, 4, (k, 3))                  # 0 mixed, 1 no bending, 2 no membrane, 3 zero
    gm = np.where((mode == 2) | (mode == 3) & (rng.random((k, 3)) < 0.5), 0.0, gm)
    gb = np.where(mode == 1, 0.0, gb)
    return gm, gb


def stress(gm, gb, w, h, sigma0):
    """Block stress sigma^m + h sigma^b with sigma^m = g^m / (w h), sigma^b = 6 g^b / (w h^3)
    (paper eq. 15 and the sentence after it); 0 for unloaded blocks."""
    with np.errstate(divide="ignore", invalid="ignore"):
        s = gm / (w * h) + 6.0 * gb / (w * h * h)
    return np.where((gm == 0) & (gb == 0), 0.0, s) / sigma0


def min_height_for_width(gm, gb, width, sigma0):
    """Smallest h with stress <= sigma0 at width ``width``: sigma0 W h^2 - g^m h - 6 g^b >= 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        q = sigma0 * width
        h = (gm + np.sqrt(gm * gm + 24.0 * q * gb)) / (2.0 * q)
    return np.where((gm == 0) & (gb == 0), 0.0, np.where(width > 0, h, np.inf))


def width_for_height(gm, gb, h, sigma0, min_width):
    with np.errstate(divide="ignore", invalid="ignore"):
        w = (gm / h + 6.0 * gb / (h * h)) / sigma0
    w = np.where((gm == 0) & (gb == 0), 0.0, w)
    return np.maximum(w, min_width)


def grid_reference(lengths, gm, gb, sigma0, hmax, hmin, wmin, n):
    """Least eq. 16 volume over an n x n grid of (h_1, h_2), geometric in h on each block's range.

    For each grid pair, h_3 is taken among the points where the volume can be least along h_3
    alone: its two range ends (h_max; the thinnest that still fits, from the fill constraint),
    the width-bound breakpoint, and h_3 = h_1, h_3 = h_2 (the kinks of eq. 1's ordering).
    Between these the volume is concave in z_3 = 1/h_3 (appendix C: no positive Hessian entry)
    or linear in h_3 at fixed width, so the least is at one of them. The widths follow from the
    stress directly (eq. 15), the volume from ``block_volume`` (checked in its own tests).
    """
    k = lengths.shape[0]
    _, a = triangle_heights(lengths)
    ymin = wmin / a
    # thinnest h_i that fits alone (others at their minimal width)
    room = a * (1.0 - (ymin.sum(axis=1, keepdims=True) - ymin))
    hlo = np.clip(np.maximum(min_height_for_width(gm, gb, room, sigma0), hmin), hmin, hmax)
    hlo = np.maximum(hlo, 1e-6 * hmax)                # unloaded blocks: any h, width 0
    t = np.linspace(0.0, 1.0, n)
    hs = hlo[:, :2, None] * (hmax / hlo[:, :2, None]) ** t                       # geometric
    h1 = hs[:, 0, :, None] * np.ones(n)                                          # (k, n, n)
    h2 = hs[:, 1, None, :] * np.ones((n, 1))
    w1 = width_for_height(gm[:, 0, None, None], gb[:, 0, None, None], h1, sigma0, wmin)
    w2 = width_for_height(gm[:, 1, None, None], gb[:, 1, None, None], h2, sigma0, wmin)
    left = a[:, 2, None, None] * (1.0 - w1 / a[:, 0, None, None] - w2 / a[:, 1, None, None])
    g3m, g3b = gm[:, 2, None, None], gb[:, 2, None, None]
    h3_fill = min_height_for_width(g3m, g3b, left, sigma0)
    h3_bp = min_height_for_width(g3m, g3b, np.full_like(left, wmin), sigma0)
    best = np.full(k, np.inf)
    for h3 in (np.full_like(h1, hmax), h3_fill, h3_bp, np.full_like(h1, hmin), h1, h2):
        h3 = np.clip(np.where(np.isfinite(h3), h3, hmax), hmin, hmax)
        w3 = width_for_height(g3m, g3b, h3, sigma0, wmin)
        W = np.stack([w1, w2, w3], axis=-1)
        H = np.stack([h1, h2, h3], axis=-1)
        v = block_volume(lengths[:, None, None, :], W, H)
        ok = np.sum(W / a[:, None, None, :], axis=-1) <= 1.0 + 1e-12
        best = np.minimum(best, np.where(ok, v, np.inf).reshape(k, -1).min(axis=1))
    return best


def brute_reference(lengths, gm, gb, sigma0, hmax, hmin, wmin, n):
    """Least eq. 16 volume over a plain n^3 grid of h (geometric on [h_lo, h_max]), no reasoning."""
    _, a = triangle_heights(lengths)
    ymin = wmin / a
    room = a * (1.0 - (ymin.sum(axis=1, keepdims=True) - ymin))
    hlo = np.clip(np.maximum(min_height_for_width(gm, gb, room, sigma0), hmin), hmin, hmax)
    hlo = np.maximum(hlo, 1e-6 * hmax)
    t = np.linspace(0.0, 1.0, n)
    hs = [hlo[:, i, None] * (hmax / hlo[:, i, None]) ** t for i in range(3)]
    H = np.stack(np.broadcast_arrays(hs[0][:, :, None, None], hs[1][:, None, :, None],
                                     hs[2][:, None, None, :]), axis=-1)
    W = width_for_height(gm[:, None, None, None, :], gb[:, None, None, None, :], H, sigma0, wmin)
    v = block_volume(lengths[:, None, None, None, :], W, H)
    ok = np.sum(W / a[:, None, None, None, :], axis=-1) <= 1.0 + 1e-12
    return np.where(ok, v, np.inf).reshape(len(lengths), -1).min(axis=1)


# ---------------------------------------------------------------- volume model (eq. 1-2)

def triangle_points(l):
    """Vertices P0, P1, P2 with side i opposite P_i: |P1P2| = l0, |P2P0| = l1, |P0P1| = l2."""
    x = (l[1] ** 2 + l[2] ** 2 - l[0] ** 2) / (2 * l[2])
    return np.array([[0.0, 0.0], [l[2], 0.0], [x, np.sqrt(l[1] ** 2 - x * x)]])


def clip(poly, n, c):
    """Sutherland-Hodgman: keep the part of polygon ``poly`` with n . p <= c."""
    out = []
    for p, q in zip(poly, np.roll(poly, -1, axis=0)):
        dp, dq = n @ p - c, n @ q - c
        if dp <= 0:
            out.append(p)
        if dp * dq < 0:
            out.append(p + (q - p) * dp / (dp - dq))
    return np.array(out)


def polygon_area(p):
    if len(p) < 3:
        return 0.0
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def clipped_volume(l, w, h):
    """Volume of the union of the extruded strips by exact polygon clipping: split the triangle
    by the three lines at distance w_i from side i into the 8 regions of strip membership and
    add area x (tallest strip containing the region)."""
    P = triangle_points(l)
    lines = []                                        # inward unit normal of side i, offset
    for i in range(3):
        p, q, r = P[(i + 1) % 3], P[(i + 2) % 3], P[i]
        d = q - p
        nrm = np.array([-d[1], d[0]]) / np.linalg.norm(d)
        if nrm @ (r - p) < 0:
            nrm = -nrm
        lines.append((nrm, nrm @ p))                  # distance to side i: nrm . x - off
    vol = 0.0
    for inside in itertools.product((True, False), repeat=3):
        poly = P.copy()
        for (nrm, off), wi, ins in zip(lines, w, inside):
            # in strip: nrm.x - off <= wi ; outside: -(nrm.x) <= -(off + wi)
            poly = clip(poly, nrm, off + wi) if ins else clip(poly, -nrm, -(off + wi))
            if len(poly) == 0:
                break
        hh = max([h[i] for i in range(3) if inside[i]], default=0.0)
        vol += polygon_area(poly) * hh if len(poly) else 0.0
    return vol


def random_feasible_blocks(rng, k, hmax=1.0):
    l = random_cells(rng, k)
    _, a = triangle_heights(l)
    y = rng.dirichlet(np.ones(4), k)[:, :3] * rng.uniform(0.2, 1.0, (k, 1))
    return l, y * a, rng.uniform(0.0, hmax, (k, 3))


def test_triangle_heights_area():
    """A = a_i l_i / 2 for every side (paper §4.1); the 3-4-5 triangle has area 6."""
    area, a = triangle_heights(np.array([[3.0, 4.0, 5.0]]))
    assert area[0] == pytest.approx(6.0, rel=1e-15)
    np.testing.assert_allclose(a * np.array([3.0, 4.0, 5.0]) / 2, 6.0, rtol=1e-15)


def test_exact_volume_matches_polygon_clipping():
    """eq. 1 = union volume by exact clipping (independent geometry), to 1e-12 relative."""
    rng = np.random.default_rng(1)
    l, w, h = random_feasible_blocks(rng, 40)
    ref = np.array([clipped_volume(l[c], w[c], h[c]) for c in range(len(l))])
    np.testing.assert_allclose(block_volume(l, w, h), ref, rtol=1e-12, atol=0)


def test_exact_volume_is_max_over_permutations():
    """V = max over permutations (i, j, k) of V_ijk (paper §4.1, after eq. 1), to 1e-14."""
    rng = np.random.default_rng(2)
    l, w, h = random_feasible_blocks(rng, 1000)
    area, a = triangle_heights(l)
    y = w / a
    vals = []
    for i, j, m in itertools.permutations(range(3)):
        yi, yj, ym = y[:, i], y[:, j], y[:, m]
        vals.append(area * ((2 - yi) * yi * h[:, i] + (2 - 2 * yi - yj) * yj * h[:, j]
                            + (2 - 2 * yi - 2 * yj - ym) * ym * h[:, m]))
    np.testing.assert_allclose(block_volume(l, w, h), np.max(vals, axis=0), rtol=1e-14)


def test_block_volume_gradient_matches_finite_differences():
    """d eq. 1 / d(w, h) against central differences (step 1e-6, tolerance 1e-7 absolute on
    unit-size cells; distinct heights, so no ordering kink inside the stencil)."""
    rng = np.random.default_rng(4)
    l, w, h = random_feasible_blocks(rng, 200)
    gaps = np.abs(h[:, [0, 1, 2]] - h[:, [1, 2, 0]]).min(axis=1)
    l, w, h = l[gaps > 1e-3], w[gaps > 1e-3], h[gaps > 1e-3]
    dw, dh = block_volume_gradient(l, w, h)
    eps = 1e-6
    for i in range(3):
        e = np.zeros(3)
        e[i] = eps
        fd_w = (block_volume(l, w + e, h) - block_volume(l, w - e, h)) / (2 * eps)
        fd_h = (block_volume(l, w, h + e) - block_volume(l, w, h - e)) / (2 * eps)
        np.testing.assert_allclose(dw[:, i], fd_w, atol=1e-7)
        np.testing.assert_allclose(dh[:, i], fd_h, atol=1e-7)


def test_narrow_beam_volume_bounds_exact():
    """sum w h l >= eq. 1 on the set of eq. 2 (each bracket of eq. 1 <= 2 y h; the narrow-beam
    model ignores overlaps, paper §3/§4.1) and the two agree to first order in the widths."""
    rng = np.random.default_rng(3)
    l, w, h = random_feasible_blocks(rng, 10000)
    assert np.all(narrow_beam_volume(l, w, h) >= block_volume(l, w, h) * (1 - 1e-14))
    eps = 1e-7
    np.testing.assert_allclose(block_volume(l, eps * w, h), narrow_beam_volume(l, eps * w, h), rtol=1e-6)


def test_two_beam_example_of_section_3():
    """A right isoceles cell with two full-width blocks on its legs fills the cell: V = A h,
    half the narrow-beam estimate's 2 A h (§3: the shared area counted twice)."""
    l = np.array([[1.0, 1.0, np.sqrt(2.0)]])
    w = np.array([[0.5, 0.5, 0.0]])                     # y = 0.5 each: filled
    h = np.array([[0.2, 0.2, 0.2]])
    area = 0.5
    assert block_volume(l, w, h)[0] == pytest.approx(area * 0.2, rel=1e-14)
    assert narrow_beam_volume(l, w, h)[0] == pytest.approx(2 * area * 0.2, rel=1e-14)
    assert block_constraints(l, w, h, 0.3)[0, 0] == pytest.approx(0.0, abs=1e-15)


# ---------------------------------------------------------------- local step (eq. 16)

K_CELLS = 10_000
SIGMA0 = 2.0
HMAX = 0.3


@pytest.fixture(scope="module")
def paper_case():
    """10^4 random cells, the paper's bounds (h <= h_max only)."""
    rng = np.random.default_rng(11)
    l = random_cells(rng, K_CELLS)
    gm, gb = random_forces(rng, K_CELLS)
    return l, gm, gb, optimal_blocks(l, gm, gb, max_height=HMAX, stress_bound=SIGMA0)


@pytest.fixture(scope="module")
def bounded_case():
    """2000 random cells with min_width and min_height as well."""
    rng = np.random.default_rng(12)
    l = random_cells(rng, 2000)
    gm, gb = random_forces(rng, 2000)
    return l, gm, gb, optimal_blocks(l, gm, gb, max_height=HMAX, stress_bound=SIGMA0,
                                     min_height=0.03, min_width=0.02)


def check_feasible(l, gm, gb, r, hmin, wmin):
    ok = r.feasible
    assert np.all(block_feasible(l[ok], r.widths[ok], r.heights[ok], HMAX, wmin, hmin, rtol=FEAS_RTOL))
    s = stress(gm[ok], gb[ok], r.widths[ok], r.heights[ok], SIGMA0)
    assert np.all(s <= 1.0 + FEAS_RTOL)
    np.testing.assert_allclose(block_volume(l, r.widths, r.heights), r.volume, rtol=1e-13)


def test_local_step_feasible(paper_case, bounded_case):
    """Chosen blocks satisfy eq. 2, the bounds and the stress bound of eq. 16 to 1e-9."""
    check_feasible(*paper_case, 0.0, 0.0)
    check_feasible(*bounded_case, 0.03, 0.02)


def test_local_step_infeasible_cells_are_overloaded(paper_case):
    """A cell flagged infeasible cannot carry its forces even at h_max: sum phi(z_min) > 1."""
    l, gm, gb, r = paper_case
    _, a = triangle_heights(l)
    need = np.sum(width_for_height(gm, gb, HMAX, SIGMA0, 0.0) / a, axis=1)
    np.testing.assert_array_equal(r.feasible, need <= 1.0)
    assert np.all(r.case[~r.feasible] == -1)


GRID_N = 24


def test_local_step_beats_grid_search(paper_case, bounded_case):
    """Enumerated volume <= a 24 x 24 grid search of eq. 16 (+1e-9 relative: rounding) on all
    feasible cells of the 10^4; the grid is an upper bound whose step in h is ~20 % near thin
    membrane blocks, so it is only asked to be close on the median (1 %) and everywhere (25 %)."""
    for (l, gm, gb, r), hmin, wmin in ((paper_case, 0.0, 0.0), (bounded_case, 0.03, 0.02)):
        ok = r.feasible
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            ref = grid_reference(l[ok], gm[ok], gb[ok], SIGMA0, HMAX, hmin, wmin, GRID_N)
        v = r.volume[ok]
        assert np.all(v <= ref * (1 + 1e-9))
        gap = (ref - v) / ref
        assert np.median(gap) < 0.01 and np.max(gap) < 0.25


def test_local_step_beats_brute_force_grid():
    """On 150 cells, <= a plain 36^3 grid over (h_1, h_2, h_3) of eq. 16 (no reasoning), +1e-9."""
    rng = np.random.default_rng(13)
    l = random_cells(rng, 150)
    gm, gb = random_forces(rng, 150)
    for hmin, wmin in ((0.0, 0.0), (0.03, 0.02)):
        r = optimal_blocks(l, gm, gb, max_height=HMAX, stress_bound=SIGMA0, min_height=hmin, min_width=wmin)
        ok = r.feasible
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            ref = brute_reference(l[ok], gm[ok], gb[ok], SIGMA0, HMAX, hmin, wmin, 36)
        assert np.all(r.volume[ok] <= ref * (1 + 1e-9))


def test_every_case_of_proposition_1_occurs(paper_case, bounded_case):
    """Cases 1, 3, 4, 5 of Prop. 1 are chosen among 10^4 random cells; case 2 (filled, all free)
    is computed and distinct but, on these cells, never strictly best (ties go to the simpler
    structure), so it is checked among the runners-up. Without lower bounds the bound cases 6-7
    never occur, with them they do."""
    r = paper_case[3]
    counts = np.bincount(r.case + 1, minlength=9)               # index = case + 1
    assert np.all(counts[[2, 4, 5, 6]] > 0), counts
    assert counts[7] == 0 and counts[8] == 0, counts
    assert np.sum(r.runner_cases == 2) > 0
    counts_b = np.bincount(bounded_case[3].case + 1, minlength=9)
    assert counts_b[7] > 0 and counts_b[8] > 0, counts_b


def test_runners_up_are_sorted_feasible_and_distinct(paper_case):
    """Runners-up: volumes non-decreasing, each feasible (eq. 2, stress) with its own eq. 1
    volume (1e-13), pairwise distinct, and present for > 90 % of the feasible cells."""
    l, gm, gb, r = paper_case
    ok = r.feasible
    v = np.concatenate([r.volume[ok, None], r.runner_volumes[ok]], axis=1)
    assert np.all(np.diff(v, axis=1) >= -1e-12 * v[:, :1])
    has = np.isfinite(r.runner_volumes[ok])
    rw, rh = r.runner_widths[ok][has], r.runner_heights[ok][has]
    lr = np.repeat(l[ok][:, None], r.runner_volumes.shape[1], axis=1)[has]
    assert np.all(block_feasible(lr, rw, rh, HMAX, rtol=FEAS_RTOL))
    n_r = r.runner_volumes.shape[1]
    gmr, gbr = (np.repeat(g[ok][:, None], n_r, axis=1)[has] for g in (gm, gb))
    assert np.all(stress(gmr, gbr, rw, rh, SIGMA0) <= 1.0 + FEAS_RTOL)
    np.testing.assert_allclose(block_volume(lr, rw, rh), r.runner_volumes[ok][has], rtol=1e-13)
    assert np.mean(has[:, 0]) > 0.9
    W = np.concatenate([r.widths[ok, None], r.runner_widths[ok]], axis=1)
    H = np.concatenate([r.heights[ok, None], r.runner_heights[ok]], axis=1)
    for i, j in itertools.combinations(range(W.shape[1]), 2):
        both = np.isfinite(v[:, i]) & np.isfinite(v[:, j])
        diff = np.maximum(np.abs(W[both, i] - W[both, j]).max(-1), np.abs(H[both, i] - H[both, j]).max(-1))
        assert np.all(diff > 1e-8 * HMAX)


def test_zero_forces_give_minimum_material():
    """Unloaded cells: no material without lower bounds; (min_width, min_height) blocks with."""
    l = np.array([[1.0, 1.0, 1.0], [0.7, 1.1, 1.3]])
    z = np.zeros((2, 3))
    r = optimal_blocks(l, z, z, max_height=HMAX)
    np.testing.assert_array_equal(r.volume, 0.0)
    assert np.all(r.feasible)
    r = optimal_blocks(l, z, z, max_height=HMAX, min_width=0.05, min_height=0.01)
    np.testing.assert_allclose(r.widths, 0.05, rtol=1e-15)
    np.testing.assert_allclose(r.heights, 0.01, rtol=1e-15)
    np.testing.assert_allclose(r.volume, block_volume(l, r.widths, r.heights), rtol=1e-15)


def test_pure_membrane_cell_is_filled():
    """Equal in-plane forces on an equilateral cell: a filled cell beats ribs (§3's second
    example: V' = F l (2l - w) is least at the widest w); volume below h_max ribs' volume."""
    l = np.ones((1, 3))
    gm = np.full((1, 3), 0.01)
    r = optimal_blocks(l, gm, np.zeros((1, 3)), max_height=HMAX)
    _, a = triangle_heights(l)
    assert np.sum(r.widths / a) == pytest.approx(1.0, rel=1e-9)
    ribs = block_volume(l, width_for_height(gm, 0 * gm, HMAX, 1.0, 0.0), np.full((1, 3), HMAX))
    assert r.volume[0] < ribs[0]


def test_scale_invariance():
    """Scaling lengths by s and forces as g^m s^2, g^b s^3 scales the volume by s^3 (1e-9)."""
    rng = np.random.default_rng(5)
    l = random_cells(rng, 200)
    gm, gb = random_forces(rng, 200)
    r = optimal_blocks(l, gm, gb, max_height=HMAX, stress_bound=SIGMA0)
    for s in (1e-4, 1e4):
        rs = optimal_blocks(s * l, s**2 * gm, s**3 * gb, max_height=s * HMAX, stress_bound=SIGMA0)
        np.testing.assert_allclose(rs.volume, s**3 * r.volume, rtol=1e-9)


def test_a_needle_cell_narrower_than_min_width_is_filled_by_its_least_widths():
    """A 3.4 x 3.4 x 0.37 sliver (heights over its sides about 0.37, 0.37, 3.4) with a 0.4 printer
    line: the least widths alone overfill it (0.4 / 0.37 twice > 1). With vanishing forces the
    least material is the cell filled by those widths scaled to fit (sum y = 1, proportions kept:
    every width 0.4 / sum(0.4 / a_i)) at no height, volume 0, not the solid cell at h_max that an
    infeasible cell gets."""
    lengths = np.array([[3.4, 3.4, 0.37]])
    ls = optimal_blocks(lengths, np.full((1, 3), 1e-30), np.zeros((1, 3)), max_height=1.85, stress_bound=20.0,
                        min_width=0.4, n_runners_up=0)
    _, heights = triangle_heights(lengths)
    assert (0.4 / heights[0]).sum() > 1.0
    assert ls.feasible[0] and ls.case[0] != -1
    assert ls.volume[0] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(ls.widths[0], 0.4 / (0.4 / heights[0]).sum(), rtol=1e-9)
    assert (ls.widths[0] / heights[0]).sum() == pytest.approx(1.0, rel=1e-9)


# ---------------------------------------------------------------- numba searches vs numpy
# The vectorized numpy code that ``local_step`` ran before its numba kernels (commit 7b6b834:
# ``_Cells.volume``, ``_structure_two_free`` / ``_family_points``, ``_structure_three_free`` /
# ``_face_points``), on the same setup (``_Cells``, ``_family``, ``_face``): the oracle.

def reference_volume(c, z):
    """Exact volume (eq. 1, ``normalized_block_volume``) of z (k, n, 3), inf where infeasible."""
    y = np.maximum(c.ymin[:, None], local_step._quadratic(c.cb[:, None], c.cm[:, None], z))
    with np.errstate(divide="ignore"):
        h = 1.0 / z
    ok = np.all((z >= c.zlo[:, None] * (1 - 1e-14)) & (z <= c.zmax) & np.isfinite(y), axis=-1)
    ok &= np.sum(y, axis=-1) <= 1.0 + local_step.FILL_RTOL
    with np.errstate(invalid="ignore"):
        v = normalized_block_volume(c.area[:, None], np.where(ok[..., None], y, 0.0),
                                    np.where(ok[..., None], h, 0.0))
    return np.where(ok, v, np.inf)


def reference_two_free(c, part, kinds):
    """Best z (k, 3) of a two-free-class family: scan + golden section, all cells at once."""
    z0, cls, qa_a, qb_a, qa_b, qb_b, rest, lo_a, lo_b, u0, u1, ok = local_step._family(c, part, kinds)
    ma, mb = np.flatnonzero(cls == 0), np.flatnonzero(cls == 1)

    def evaluate(t):                                   # t (k, n) in [0, 1] along the family
        u = u0[:, None] + (u1 - u0)[:, None] * t
        z = np.repeat(z0[:, None, :], u.shape[1], axis=1)
        s = local_step._inverse(qa_a[:, None], qb_a[:, None], u)
        r = local_step._inverse(qa_b[:, None], qb_b[:, None], np.maximum(rest[:, None] - u, 0.0))
        z[:, :, ma] = np.clip(s, lo_a[:, None], c.zmax)[:, :, None]
        z[:, :, mb] = np.clip(r, lo_b[:, None], c.zmax)[:, :, None]
        return z, reference_volume(c, z)

    n = local_step.SCAN_POINTS_1D
    grid = np.broadcast_to(np.linspace(0.0, 1.0, n), (u0.shape[0], n))
    zs, vs = evaluate(grid)
    j = np.argmin(vs, axis=1)
    rows = np.arange(u0.shape[0])
    best_z, best_v = zs[rows, j], vs[rows, j]
    lo = np.maximum(grid[rows, j] - 1.0 / (n - 1), 0.0)
    hi = np.minimum(grid[rows, j] + 1.0 / (n - 1), 1.0)
    g = local_step._GOLDEN
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = evaluate(x1[:, None])[1][:, 0], evaluate(x2[:, None])[1][:, 0]
    for _ in range(local_step.GOLDEN_ITERATIONS):
        left = f1 <= f2
        hi, lo = np.where(left, x2, hi), np.where(left, lo, x1)
        xn = np.where(left, hi - g * (hi - lo), lo + g * (hi - lo))
        zn, fn = (r[:, 0] for r in evaluate(xn[:, None]))
        x1, x2 = np.where(left, xn, x2), np.where(left, x1, xn)
        f1, f2 = np.where(left, fn, f2), np.where(left, f1, fn)
        better = fn < best_v
        best_v, best_z = np.where(better, fn, best_v), np.where(better[:, None], zn, best_z)
    return np.where(ok[:, None], best_z, np.nan)


def reference_three_free(c):
    """Best z (k, 3) of case 2: grid on the filled face + compass search, all cells at once."""
    ylo, yhi, ok = local_step._face(c)
    k = c.area.shape[0]

    def evaluate(p, q):
        a0 = np.maximum(ylo[:, 0], 1.0 - yhi[:, 1] - yhi[:, 2])[:, None]
        b0 = np.minimum(yhi[:, 0], 1.0 - ylo[:, 1] - ylo[:, 2])[:, None]
        y0 = a0 + (b0 - a0) * p
        a1 = np.maximum(ylo[:, 1, None], 1.0 - y0 - yhi[:, 2, None])
        b1 = np.minimum(yhi[:, 1, None], 1.0 - y0 - ylo[:, 2, None])
        y1 = a1 + (b1 - a1) * q
        y = np.stack([y0, y1, np.maximum(1.0 - y0 - y1, 0.0)], axis=-1)
        z = np.clip(local_step._inverse(c.cb[:, None, :], c.cm[:, None, :], y), c.zlo[:, None, :], c.zmax)
        return z, reference_volume(c, z)

    g = np.linspace(0.0, 1.0, local_step.SCAN_POINTS_2D)
    pp, qq = [np.broadcast_to(x.ravel(), (k, x.size)) for x in np.meshgrid(g, g, indexing="ij")]
    zs, vs = evaluate(pp, qq)
    j = np.argmin(vs, axis=1)
    rows = np.arange(k)
    p, q, best_v, best_z = pp[rows, j], qq[rows, j], vs[rows, j], zs[rows, j]
    step = np.full(k, 1.0 / (local_step.SCAN_POINTS_2D - 1))
    dirs = local_step._COMPASS
    for _ in range(local_step.COMPASS_ITERATIONS):
        pn = np.clip(p[:, None] + step[:, None] * dirs[:, 0], 0.0, 1.0)
        qn = np.clip(q[:, None] + step[:, None] * dirs[:, 1], 0.0, 1.0)
        zn, vn = evaluate(pn, qn)
        jn = np.argmin(vn, axis=1)
        vb = vn[rows, jn]
        better = vb < best_v
        p, q = np.where(better, pn[rows, jn], p), np.where(better, qn[rows, jn], q)
        best_z = np.where(better[:, None], zn[rows, jn], best_z)
        best_v = np.where(better, vb, best_v)
        step = np.where(better, step, 0.5 * step)
    return np.where(ok[:, None], best_z, np.nan)


@pytest.mark.parametrize("hmin, wmin", [(0.0, 0.0), (0.03, 0.02)])
def test_numba_searches_match_the_numpy_reference(monkeypatch, hmin, wmin):
    """On 2000 random cells the numba searches of the 1-D families and of case 2 give the z of
    the numpy reference above (1e-12, NaN where there is none) for every structure, and
    ``optimal_blocks`` the same widths, heights, volumes (1e-12 relative) and cases as with
    the reference searches patched in; the volume kernel agrees with the reference volume on
    random points in and around each cell's z range (and NaN)."""
    rng = np.random.default_rng(21)
    l = random_cells(rng, 2000)
    gm, gb = random_forces(rng, 2000)
    c = local_step._Cells(l, gm, gb, SIGMA0, HMAX, hmin, wmin)
    z = c.zlo[:, None] * rng.uniform(0.9, 30.0, (2000, 50, 3))
    z[:, :5] = np.nan
    z[:, 5:10] = c.zlo[:, None]
    np.testing.assert_allclose(c.volume(z), reference_volume(c, z), rtol=1e-12, atol=0)
    two_free = [(part, kinds) for part, kinds in local_step.STRUCTURES if kinds.count("F") == 2]
    for part, kinds in two_free:
        np.testing.assert_allclose(local_step._structure_two_free(c, part, kinds),
                                   reference_two_free(c, part, kinds), rtol=1e-12, atol=0)
    z3 = local_step._structure_three_free(c)
    assert np.sum(np.isfinite(z3[:, 0])) > 100
    np.testing.assert_allclose(z3, reference_three_free(c), rtol=1e-12, atol=0)

    kw = dict(max_height=HMAX, stress_bound=SIGMA0, min_height=hmin, min_width=wmin)
    r = optimal_blocks(l, gm, gb, **kw)
    with monkeypatch.context() as m:
        m.setattr(local_step, "_candidates", local_step._candidates_numpy)
        m.setattr(local_step, "_structure_two_free", reference_two_free)
        m.setattr(local_step, "_structure_three_free", reference_three_free)
        ref = optimal_blocks(l, gm, gb, **kw)
    np.testing.assert_allclose(r.volume, ref.volume, rtol=1e-12, atol=0)
    np.testing.assert_allclose(r.widths, ref.widths, rtol=1e-12, atol=1e-12 * l.max())
    np.testing.assert_allclose(r.heights, ref.heights, rtol=1e-12, atol=1e-12 * HMAX)
    np.testing.assert_allclose(r.runner_volumes, ref.runner_volumes, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(r.case, ref.case)


@pytest.mark.parametrize("hmin, wmin", [(0.0, 0.0), (0.03, 0.02), (0.0, 0.2)])
def test_per_cell_candidate_kernel_is_the_structure_by_structure_setup(hmin, wmin):
    """``_candidate_search`` (one numba kernel over cells, the 57 structures per cell) gives
    bit for bit the candidates, volumes and labels of ``_candidates_numpy`` (numpy setup per
    structure, the numba searches per family), on 3000 random cells, with and without bounds."""
    rng = np.random.default_rng(5)
    l = random_cells(rng, 3000)
    gm, gb = random_forces(rng, 3000)
    c = local_step._Cells(l, gm, gb, SIGMA0, HMAX, hmin, wmin)
    z, v, label = local_step._candidates(c)
    z_ref, v_ref, label_ref = local_step._candidates_numpy(c)
    np.testing.assert_array_equal(z, z_ref)
    np.testing.assert_array_equal(v, v_ref)
    np.testing.assert_array_equal(label, label_ref)
    assert np.isfinite(v).sum() > 5 * len(l)           # not an empty comparison

