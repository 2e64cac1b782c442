"""Local-global cell optimization (paper 001 §7.1) on small flat plates.

Set-up (SI): a 1 m x 1 m square, 12 x 12 quads split in two (288 triangular cells, cell height
a ~ 0.06-0.08 m), E = 2 GPa, sigma_0 = 30 MPa.

* Bending: the four edges simply supported (translations fixed), uniform pressure 10 kPa
  (nodal forces q x one third of the incident triangle areas). A solid Kirchhoff plate would
  need t = sqrt(6 M / sigma_0) ~ 1 cm (M = 0.048 q L^2); with h_max = 10 cm the blocks can be
  10x taller than that, with h_max = 1.6 cm only 1.6x (1.3 cm already drives the optimization
  into infeasible cells in this beam model).
* Membrane: uniaxial tension, left edge fixed in x (one vertex also in y), right edge pulled by
  30 kN/m, out-of-plane DOFs fixed (plane problem): a solid sheet would need T / sigma_0 = 1 mm.

Regime measures (paper §3, Figs. 22-23: ribs in bending with room to grow tall, solid walls in
bending with a low height bound, thin filled walls in membranes, ribs in membranes only when a
minimal height forbids thin walls):

* ``fill`` = mean over cells of ``sum_i y_i`` (eq. 2; 1 = filled solid cell);
* ``filled`` = fraction of cells with ``sum y = 1`` (to 1e-3: blocks below 1e-4 a are voided);
* ``h_rel`` = material-weighted mean of ``h / h_max`` (weights ``w h``).

Thresholds: in the §3 argument the single-beam bending optimum is at the largest height with
the width vanishing as ``1 / y``, and the filled-cell membrane optimum is ``Fl^2`` against the
narrow-beam ``2 Fl^2`` (a factor 2); the asserted margins are a factor 5-10 loose of the values
measured here (recorded in the assertions' comments).
"""

from __future__ import annotations

import numpy as np
import pytest

from stressform.geometry.primitives import rectangle_mesh
from stressform.methods.reinforce.cells import block_volume
from stressform.methods.reinforce.global_local import HISTOGRAM_EDGES, optimize_cells

E, SIGMA0 = 2e9, 30e6
NX = 12


def _plate():
    V, F = rectangle_mesh(1.0, 1.0, NX, NX)
    edge = (V[:, 0] < 1e-9) | (V[:, 0] > 1 - 1e-9) | (V[:, 1] < 1e-9) | (V[:, 1] > 1 - 1e-9)
    return V, F, edge


def _vertex_area(V, F):
    A = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    return np.bincount(F.ravel(), np.repeat(A / 3, 3), minlength=len(V))


def bending(max_height, q=1e4, **kw):
    V, F, edge = _plate()
    fixed = np.zeros((len(V), 3), bool)
    fixed[edge] = True
    f = np.zeros((len(V), 3))
    f[:, 2] = -q * _vertex_area(V, F)
    return optimize_cells(V, F, fixed, f, youngs_modulus=E, stress_limit=SIGMA0,
                          max_height=max_height, **kw)


def membrane(max_height=0.02, T=3e4, **kw):
    V, F, _ = _plate()
    fixed = np.zeros((len(V), 3), bool)
    fixed[:, 2] = True
    left, right = V[:, 0] < 1e-9, V[:, 0] > 1 - 1e-9
    fixed[left, 0] = True
    fixed[np.flatnonzero(left)[0], 1] = True
    idx = np.flatnonzero(right)[np.argsort(V[right, 1])]
    y = V[idx, 1]
    share = np.zeros(len(y))
    share[:-1] += np.diff(y) / 2
    share[1:] += np.diff(y) / 2
    f = np.zeros((len(V), 3))
    f[idx, 0] = T * share
    return optimize_cells(V, F, fixed, f, youngs_modulus=E, stress_limit=SIGMA0,
                          max_height=max_height, **kw)


def measures(r, max_height):
    mat = r.widths > 0
    weight = (r.widths * r.heights)[mat]
    return {"fill": float(r.fill.mean()), "filled": float(np.mean(r.fill > 1 - 1e-3)),
                "h_rel": float(np.average(r.heights[mat], weights=weight) / max_height)}


@pytest.fixture(scope="module")
def runs():
    return {
        "ribs": bending(0.1),
        "solid": bending(0.016),
        "wall": membrane(),
        "ribs_min_h": membrane(min_height=0.01),
        "wall_convex": membrane(volume_model="convex"),
        "ribs_convex": bending(0.1, volume_model="convex"),
    }


def test_bending_tall_narrow_ribs_with_large_max_height(runs):
    r = runs["ribs"]
    m = measures(r, 0.1)
    # measured: fill 0.006, filled 0, h_rel 1.000 (every block at h_max)
    assert m["h_rel"] > 0.99
    assert m["fill"] < 0.05
    assert m["filled"] == 0.0


def test_bending_nearly_solid_with_small_max_height(runs):
    r, ribs = runs["solid"], runs["ribs"]
    m, mr = measures(r, 0.016), measures(ribs, 0.1)
    # measured: fill 0.323 (vs 0.006), 14 % of cells filled, h_rel 0.89; volume 39 % of the
    # solid A h_max (vs 1.2 % for the ribs)
    assert m["fill"] > 0.2 and m["fill"] > 20 * mr["fill"]
    assert m["filled"] > 0.05
    assert m["h_rel"] > 0.8
    assert r.volume / 0.016 > 10 * ribs.volume / 0.1


def test_membrane_thin_filled_walls(runs):
    r = runs["wall"]
    m = measures(r, 0.02)
    # measured: every cell filled, h = 0.5 mm = 0.025 h_max
    assert m["filled"] > 0.95 and m["fill"] > 0.99
    assert m["h_rel"] < 0.1
    assert np.all(r.case[r.fill > 1 - 1e-3] >= 2)


def test_membrane_min_height_forces_ribs(runs):
    r = runs["ribs_min_h"]
    m = measures(r, 0.02)
    # measured: fill 0.05, no filled cell, every block with material at h = min_height
    assert m["fill"] < 0.2 and m["filled"] == 0.0
    assert np.allclose(r.heights[r.widths > 0], 0.01)


@pytest.mark.parametrize("name", ["ribs", "solid", "wall", "ribs_min_h", "wall_convex", "ribs_convex"])
def test_final_stresses_within_bound(runs, name):
    r = runs[name]
    assert "infeasible" not in r.status and "failed" not in r.status
    mat = r.widths > 0
    assert np.nanmax(r.stress_ratio[mat]) <= 1.0 + 1e-9
    assert np.all(np.isnan(r.stress_ratio[~mat]))
    assert np.all(r.fill <= 1.0 + 1e-9)
    max_height = {"ribs": 0.1, "ribs_convex": 0.1, "solid": 0.016}.get(name, 0.02)
    assert np.all(r.heights[mat] <= max_height * (1 + 1e-12))
    # the repair only adds material
    assert r.volume >= r.volume_before_repair * (1 - 1e-12)


@pytest.mark.parametrize("name", ["ribs", "solid", "wall", "ribs_min_h", "wall_convex", "ribs_convex"])
def test_converges_and_volume_nearly_monotone(runs, name):
    r = runs[name]
    # measured iterations: ribs 10, solid 16, wall 8, ribs_min_h 7, convex 7 / 10
    assert r.converged and r.iterations <= 25
    opt = [h["volume"] for h in r.history if h["phase"] != "repair"]
    steps = np.diff(opt[1:])             # after the first local step (the solid start is far above)
    # nearly monotone: no increase above 1 % of the volume
    assert np.all(steps <= 0.01 * opt[-1])
    assert opt[0] > opt[-1]
    rep = [h["volume"] for h in r.history if h["phase"] == "repair"]
    assert np.all(np.diff([opt[-1]] + rep) >= -1e-12 * opt[-1])


def test_final_solve_independently(runs):
    """u solves (K^B(w, h) + void * K^B(solid)) u = f on the free DOFs; the stress ratios are
    eq. 6 of that u (BeamStiffness, built here on its own)."""
    from stressform.methods.reinforce.beams import BeamStiffness
    from stressform.methods.reinforce.cells import triangle_heights

    r = runs["ribs"]
    V, F, edge = _plate()
    b = BeamStiffness(V, F, E)
    L = b.lengths[b.block_edge].reshape(-1, 3)
    _, a = triangle_heights(L)
    K = b.update(r.widths.ravel(), r.heights.ravel(), blocks=True)
    K = K + 1e-6 * b.update((a / 3).ravel(), np.full(a.size, 0.1), blocks=True)
    f = np.zeros((len(V), 3))
    f[:, 2] = -1e4 * _vertex_area(V, F)
    free = ~np.repeat(edge[:, None], 3, axis=1).ravel()
    res = (K @ r.u.ravel() - f.ravel())[free]
    assert np.linalg.norm(res) <= 1e-8 * np.linalg.norm(f)
    ratio = b.max_block_stress(r.u.ravel(), r.heights.ravel(), blocks=True).reshape(-1, 3) / SIGMA0
    mat = r.widths > 0
    np.testing.assert_allclose(r.stress_ratio[mat], ratio[mat], rtol=1e-12)


def test_exact_volume_model_not_above_convex(runs):
    wall, wall_c = runs["wall"], runs["wall_convex"]
    # §3: filled walls Fl^2 against narrow beams 2 Fl^2; measured 5.00e-4 vs 1.00e-3 m^3
    assert wall.volume <= 0.6 * wall_c.volume
    ribs, ribs_c = runs["ribs"], runs["ribs_convex"]
    # bending: both give ribs at h_max; the exact model still does not need more
    assert ribs.volume_exact <= ribs_c.volume_convex * (1 + 1e-9)
    assert ribs.volume_exact <= ribs_c.volume_exact * (1 + 1e-3)


def test_history_records(runs):
    r = runs["ribs"]
    h = r.history
    assert h[0]["phase"] == "init" and h[0]["volume"] == pytest.approx(1.0 * 0.1, rel=1e-9)
    assert len(HISTOGRAM_EDGES) == 11
    n_mat = int((r.widths > 0).sum())
    last = h[-1]
    assert last["histogram"].shape == (10,)
    assert last["histogram"].sum() + last["overstressed"] == n_mat
    assert np.all(np.diff([x["time"] for x in h]) >= 0)
    # reported volume is eq. 1 of the returned blocks
    V, F, _ = _plate()
    L = np.linalg.norm(V[F[:, [1, 2, 0]]] - V[F], axis=2)
    assert r.volume == pytest.approx(block_volume(L, r.widths, r.heights).sum(), rel=1e-12)
    assert r.u.shape == (len(V), 3)


def test_base_shell_and_load_cases():
    V, F = rectangle_mesh(1.0, 1.0, 6, 6)
    edge = (V[:, 0] < 1e-9) | (V[:, 0] > 1 - 1e-9) | (V[:, 1] < 1e-9) | (V[:, 1] > 1 - 1e-9)
    fixed = np.zeros((len(V), 6), bool)
    fixed[edge, :3] = True
    f = np.zeros((2, len(V), 6))
    f[0, :, 2] = -1e4 / len(V)
    f[1, :, 2] = np.where(V[:, 0] < 0.5, -2e4, 0.0) / len(V)
    seen = []
    r = optimize_cells(V, F, fixed, f, youngs_modulus=E, stress_limit=SIGMA0, max_height=0.05,
                       shell_thickness=0.001, max_iterations=10, progress=seen.append)
    assert seen == r.history
    assert r.u.shape == (2, len(V), 6)
    assert np.nanmax(r.stress_ratio) <= 1.0 + 1e-9
    assert "failed" not in r.status


def test_repair_stops_when_stalled_behind_cells_at_their_limit(monkeypatch):
    """A plate whose height bound (8 mm; 1.3 cm already gives infeasible cells, module docstring)
    leaves cells that cannot carry their forces: the repair stops once a round shrinks the total excess sum(r - 1) of the violating
    blocks by less than REPAIR_STALL_FRACTION, instead of running all REPAIR_LOCAL_ROUNDS; the
    status says why, and the full run of rounds would not have made the design feasible."""
    import stressform.methods.reinforce.global_local as gl

    stopped = bending(0.008)
    monkeypatch.setattr(gl, "REPAIR_STALL_FRACTION", 0.0)
    full = bending(0.008)
    assert "infeasible cells" in stopped.status and "infeasible cells" in full.status
    assert stopped.repair_iterations < full.repair_iterations
    assert np.nanmax(full.stress_ratio) > 1.0                 # the extra rounds do not fix it
    # the stall rule only ends rounds that gain little: measured 2 rounds at 1.537 sigma_0 against
    # 20 at 1.515 (2026-12-22)
    assert np.nanmax(stopped.stress_ratio) <= 1.05 * np.nanmax(full.stress_ratio)


def test_trapezoid_sections_hold_the_material_eq1_counts():
    """global_local.effective_widths: a block alone in its cell, of normalized width y = w / a, holds
    eq. 1's volume (cells.block_volume) as a rectangle w_eff x h over its side: w_eff l h equals the
    trapezoid's volume A y (2 - y) h for y in (0, 1] on a scalene triangle (to 1e-12; reference:
    eq. 1 itself), so a wall (y = 1) counts half the w h l eq. 5 gives it. "trapezoid" is what the
    reinforce method assembles; optimize_cells' default stays the paper's eq. 5."""
    from stressform.methods.reinforce.cells import block_volume, triangle_heights
    from stressform.methods.reinforce.global_local import effective_widths

    lengths = np.array([[3.0, 4.0, 5.0]])
    area, a = triangle_heights(lengths)
    for k in range(3):
        for y in (0.1, 0.5, 1.0):
            w = np.zeros((1, 3))
            w[0, k] = y * a[0, k]
            h = np.full((1, 3), 0.2)
            eq1 = float(block_volume(lengths, w, h)[0])
            w_eff = effective_widths(w.ravel(), a.ravel())[k]
            assert w_eff * lengths[0, k] * 0.2 == pytest.approx(eq1, rel=1e-12)
            assert eq1 == pytest.approx(float(np.ravel(area)[0]) * y * (2 - y) * 0.2, rel=1e-12)


def test_step_size_moves_part_of_the_way_and_iterations_fix_the_count():
    """Paper 001 Table 1's step size s and iteration count k: from the same start (so the same
    global solution and local optimum x*), a damped first step lands at x0 + s (x* - x0), so for
    s = 1, 0.5, 0.25: x* - x_0.5 = 2 (x_0.5 - x_0.25) (to the void threshold, 1e-4 of a cell
    height ~ 1e-5 m); with k = 6 there are exactly 6 local steps, the tolerance not consulted; the
    damped design is repaired within the bound like the undamped one."""
    states = {}

    def keep(name):
        return lambda st: states.setdefault(name, []).append((st["widths"].copy(), st["heights"].copy()))

    undamped = bending(0.1, max_iterations=1, checkpoint=keep(1.0))
    bending(0.1, max_iterations=1, step_size=0.25, checkpoint=keep(0.25))
    damped = bending(0.1, step_size=0.5, iterations=6, checkpoint=keep(0.5))
    for x in (0, 1):                         # widths, heights
        one, half, quarter = (states[s][0][x] for s in (1.0, 0.5, 0.25))
        assert np.abs(one - half).max() > 1e-3                     # the step is not trivial
        assert np.allclose(one - half, 2.0 * (half - quarter), rtol=0, atol=2e-5)
    assert len(states[0.5]) == 6 and damped.iterations == 6 and not damped.converged
    assert [h["iteration"] for h in damped.history if h["phase"] in ("init", "optimize")] == list(range(7))
    assert np.nanmax(damped.stress_ratio) <= 1.0 + 1e-3
    assert undamped.iterations == 1
    with pytest.raises(Exception, match="step_size"):
        bending(0.1, step_size=1.5)
