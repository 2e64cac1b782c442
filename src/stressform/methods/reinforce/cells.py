"""Block volume model of a triangular sub-cell (paper 001 §4.1, eq. 1-2).

A triangular sub-cell with sides ``l_i`` carries one *block* per side: the strip of the triangle
within distance ``w_i`` of side ``i`` (a trapezoid), extruded along the normal by ``h_i``. Blocks
belong to one cell each (an interior edge has two blocks, one per incident cell, paper §4.2), so
nothing here is shared or halved between cells.

Notation (paper §4.1): ``a_i`` is the triangle height on side ``i``, ``A = a_i l_i / 2`` the area
and ``y_i = w_i / a_i`` the normalized width; the trapezoid of side ``i`` is the set of points
of the triangle whose distance to side ``i``, divided by ``a_i``, is at most ``y_i``.

All functions take arrays with the three sides on the last axis and broadcast over the leading
axes; lengths, widths and heights share one length unit, volumes are in that unit cubed.
"""

from __future__ import annotations

import numpy as np

#: Relative slack allowed on the constraints of eq. 2 by ``block_feasible`` (rounding only).
FEASIBILITY_RTOL = 1e-9


def triangle_heights(lengths):
    """Area and the three heights of triangles given by their side lengths.

    Parameters
    ----------
    lengths : (..., 3) float64
        Side lengths ``l_i`` (any length unit).

    Returns
    -------
    area : (...,) float64
        Triangle area ``A`` (unit²), from Heron's formula in Kahan's rounding-stable form.
    heights : (..., 3) float64
        ``a_i = 2 A / l_i``, the height onto side ``i`` (unit).
    """
    lengths = np.asarray(lengths, dtype=np.float64)
    s = np.sort(lengths, axis=-1)
    c, b, a = s[..., 0], s[..., 1], s[..., 2]          # a >= b >= c
    prod = (a + (b + c)) * (c - (a - b)) * (c + (a - b)) * (a + (b - c))
    area = 0.25 * np.sqrt(np.maximum(prod, 0.0))
    return area, 2.0 * area[..., None] / lengths


def _sort_by_height(y, h):
    """Reorder (y, h) on the last axis so that h is non-increasing (a 3-element sorting network)."""
    y = [y[..., 0], y[..., 1], y[..., 2]]
    h = [h[..., 0], h[..., 1], h[..., 2]]
    for i, j in ((0, 1), (1, 2), (0, 1)):
        swap = h[j] > h[i]
        h[i], h[j] = np.where(swap, h[j], h[i]), np.where(swap, h[i], h[j])
        y[i], y[j] = np.where(swap, y[j], y[i]), np.where(swap, y[i], y[j])
    return y, h


def normalized_block_volume(area, y, h):
    """Exact cell volume from normalized widths, paper 001 eq. 1.

    Parameters
    ----------
    area : (...,) float64
        Triangle area ``A`` (unit²).
    y : (..., 3) float64
        Normalized widths ``y_i = w_i / a_i`` (dimensionless), satisfying eq. 2
        (``y_i >= 0``, ``sum y_i <= 1``); outside that set the formula is not a volume.
    h : (..., 3) float64
        Block heights (unit), ``h_i >= 0``.

    Returns
    -------
    (...,) float64
        ``A ((2 - y_i) y_i h_i + (2 - 2 y_i - y_j) y_j h_j + (2 - 2 y_i - 2 y_j - y_k) y_k h_k)``
        for the permutation with ``h_i >= h_j >= h_k`` (unit³): the volume of the union of the
        three extruded trapezoids (overlaps at the corners counted once, at the taller height).
    """
    (y1, y2, y3), (h1, h2, h3) = _sort_by_height(np.asarray(y, float), np.asarray(h, float))
    return np.asarray(area) * ((2.0 - y1) * y1 * h1 + (2.0 - 2.0 * y1 - y2) * y2 * h2
                               + (2.0 - 2.0 * (y1 + y2) - y3) * y3 * h3)


def block_volume(lengths, widths, heights):
    """Exact (non-convex) volume of a triangular cell's three blocks, paper 001 eq. 1.

    Parameters
    ----------
    lengths : (..., 3) float64
        Side lengths ``l_i`` (unit).
    widths : (..., 3) float64
        Block widths ``w_i`` (unit), measured from side ``i`` into the triangle.
    heights : (..., 3) float64
        Block heights ``h_i`` (unit), along the normal.

    Returns
    -------
    (...,) float64
        Volume (unit³) of the union of the three extruded trapezoids, valid under eq. 2.
    """
    area, a = triangle_heights(lengths)
    return normalized_block_volume(area, np.asarray(widths, float) / a, heights)


def block_volume_gradient(lengths, widths, heights):
    """Derivatives of ``block_volume`` (eq. 1) with respect to the widths and heights.

    Parameters and units as in ``block_volume``. Eq. 1 is the maximum over the orderings of
    smooth functions (§4.1), so where two heights are equal it has a kink; there the derivative
    of the ordering ``numpy.argsort(-h, stable)`` picks is returned (one-sided).

    Returns
    -------
    d_widths : (..., 3) float64
        ``dV / dw_i`` (unit²).
    d_heights : (..., 3) float64
        ``dV / dh_i`` (unit²).
    """
    area, a = triangle_heights(lengths)
    y = np.asarray(widths, float) / a
    h = np.broadcast_to(np.asarray(heights, float), y.shape)
    order = np.argsort(-h, axis=-1, kind="stable")
    ys, hs = np.take_along_axis(y, order, -1), np.take_along_axis(h, order, -1)
    y1, y2, y3 = ys[..., 0], ys[..., 1], ys[..., 2]
    h1, h2, h3 = hs[..., 0], hs[..., 1], hs[..., 2]
    dy = np.stack([(2 - 2 * y1) * h1 - 2 * y2 * h2 - 2 * y3 * h3,
                   (2 - 2 * y1 - 2 * y2) * h2 - 2 * y3 * h3,
                   (2 - 2 * (y1 + y2 + y3)) * h3], axis=-1) * area[..., None]
    dh = np.stack([(2 - y1) * y1, (2 - 2 * y1 - y2) * y2, (2 - 2 * (y1 + y2) - y3) * y3],
                  axis=-1) * area[..., None]
    d_y, d_h = np.empty_like(dy), np.empty_like(dh)
    np.put_along_axis(d_y, order, dy, -1)
    np.put_along_axis(d_h, order, dh, -1)
    return d_y / a, d_h


def narrow_beam_volume(lengths, widths, heights):
    """Convex (narrow-beam) volume ``sum_i w_i h_i l_i``, paper 001 §4.1 (low-volume truss model).

    Each block counted as a full ``w_i x h_i x l_i`` box of its own cell (factor 1: the two
    blocks along an interior edge belong to two different cells, each counted there once). It
    ignores both the trapezoid's cut corners and the overlaps, so it is never below
    ``block_volume`` on the set of eq. 2 (each bracket of eq. 1 is at most ``2 y h``).

    Parameters and units as in ``block_volume``; returns (...,) float64, unit³.
    """
    return np.sum(np.asarray(widths, float) * np.asarray(heights, float) * np.asarray(lengths, float),
                  axis=-1)


def block_constraints(lengths, widths, heights, max_height, min_width=0.0, min_height=0.0):
    """Residuals of the block constraints, paper 001 eq. 2 plus lower bounds; ``<= 0`` holds.

    Parameters
    ----------
    lengths, widths, heights : (..., 3) float64
        As in ``block_volume`` (unit).
    max_height : float
        ``h_max`` (unit).
    min_width, min_height : float
        Lower bounds on ``w_i`` and ``h_i`` (unit); 0 gives eq. 2 as in the paper.

    Returns
    -------
    (..., 10) float64
        ``[sum_i y_i - 1, (min_width - w_i) / a_i (3), (h_i - h_max) / h_max (3),
        (min_height - h_i) / h_max (3)]``: every entry dimensionless (width terms relative to
        the cell height ``a_i``, height terms relative to ``h_max``).
    """
    _, a = triangle_heights(lengths)
    w = np.asarray(widths, float)
    h = np.asarray(heights, float)
    y = w / a
    return np.concatenate([
        (np.sum(y, axis=-1) - 1.0)[..., None],
        (min_width - w) / a,
        (h - max_height) / max_height,
        (min_height - h) / max_height,
    ], axis=-1)


def block_feasible(lengths, widths, heights, max_height, min_width=0.0, min_height=0.0,
                   rtol=FEASIBILITY_RTOL):
    """(...,) bool: eq. 2 and the bounds hold up to ``rtol`` (see ``block_constraints``)."""
    r = block_constraints(lengths, widths, heights, max_height, min_width, min_height)
    return np.all(r <= rtol, axis=-1)
