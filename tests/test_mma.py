"""MMA and GCMMA (methods/thickness/mma.py) on Svanberg's cantilever test problem.

Svanberg (1987), "The method of moving asymptotes", Int. J. Numer. Meth. Eng. 24, §7: a stepped
cantilever of five hollow square segments, min 0.0624 sum(x) s.t. 61/x1^3 + 37/x2^3 + 19/x3^3 +
7/x4^3 + 1/x5^3 <= 1; optimum f = 1.340 at x = (6.016, 5.309, 4.494, 3.502, 2.153).
"""

from __future__ import annotations

import numpy as np

from stressform.methods.thickness.mma import MMA

C = np.array([61.0, 37.0, 19.0, 7.0, 1.0])
X_OPT = np.array([6.016, 5.309, 4.494, 3.502, 2.153])


def _f(x):
    return 0.0624 * x.sum(), np.full(5, 0.0624)


def _g(x):
    return np.array([np.sum(C / x ** 3)]), (-3.0 * C / x ** 4)[None, :]


def test_gcmma_reaches_the_published_optimum_with_conservative_steps():
    """GCMMA from x = 5: f within 1e-3 of 1.340 and x within 1e-2 of the published optimum after
    25 outer iterations; each accepted approximation is conservative, so every feasible iterate
    after the first improves on the last (the objective of feasible iterates does not increase)."""
    mma = MMA(np.full(5, 1.0), np.full(5, 10.0))
    x = np.full(5, 5.0)
    f, df = _f(x)
    g, J = _g(x)
    feasible_f = []
    for _ in range(25):
        y, (fy, gy, payload), inner, conservative = mma.conservative_step(
            x, f, df, g, J, np.full(5, 10.0), lambda y: (*_f(y)[:1], _g(y)[0], None))
        assert conservative
        assert 1 <= inner <= 8
        x, f = y, fy
        df = _f(x)[1]
        g, J = _g(x)
        if g[0] <= 1 + 1e-9:
            feasible_f.append(f)
    assert abs(f - 1.340) < 1e-3 and g[0] <= 1 + 1e-4
    np.testing.assert_allclose(x, X_OPT, atol=1e-2)
    assert np.all(np.diff(feasible_f) <= 1e-8)          # measured: +5.7e-10 at most, at the optimum


def test_plain_mma_reaches_the_same_optimum():
    mma = MMA(np.full(5, 1.0), np.full(5, 10.0))
    x = np.full(5, 5.0)
    for _ in range(40):
        g, J = _g(x)
        x, _ = mma.step(x, _f(x)[1], g, J, np.full(5, 10.0))
    assert abs(_f(x)[0] - 1.340) < 2e-3 and _g(x)[0][0] <= 1 + 1e-3
