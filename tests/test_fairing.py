"""Local fairing of thin spots (geometry.fairing, issue 22: bunny-ear's scan creases): a sharp ring
crease that allows no wall of the asked thickness is rounded until it does, moving less than an
edge, the boundary and the far vertices not at all."""

from __future__ import annotations

import numpy as np

from stressform.geometry.fairing import fair_thin_spots, wall_allowance

from conftest import ring_crease


def test_a_sharp_crease_is_rounded_until_it_allows_the_wall():
    V, F, r = ring_crease()
    t = 0.2
    before, _ = wall_allowance(V, F, t)
    assert before.min() < 0.6 * t                      # the crease folds the offset sheet (0.116 measured)
    Vf, rep = fair_thin_spots(V, F, t)
    assert rep.thin_before > 0 and rep.thin_after == 0 and rep.worst_at is None
    assert wall_allowance(Vf, F, t)[0].min() >= t * (1 - 1e-6)
    assert rep.max_move < 0.5 * 0.05                   # under half an edge (0.0155 measured)
    moved = np.linalg.norm(Vf - V, axis=1) > 0
    edge = (np.abs(V[:, 0]) > 1 - 1e-9) | (np.abs(V[:, 1]) > 1 - 1e-9)
    assert not moved[edge].any()
    far = r > 0.9                                      # eight edges off the crease (moved: r <= 0.81)
    assert not moved[far].any()


def test_a_smooth_surface_is_left_as_it_is():
    V, F, _ = ring_crease(slope=0.0)
    Vf, rep = fair_thin_spots(V, F, 0.2)
    assert rep.thin_before == 0 and rep.moved == 0 and np.array_equal(Vf, V)
