"""Member sizing of the truss (stressform.methods.truss.sizing).

References: statically determinate structures, whose member forces follow from statics alone, so
the fully stressed radii are closed-form: a bar ``r = sqrt(N / (pi s))``, a bent member the root of
``N/(pi r^2) + 4 M/(pi r^3) = s`` (Timoshenko & Gere, Mechanics of Materials, ch. 2 and 9; the
classic fully-stressed-design result, e.g. Haftka & Guerdal, Elements of Structural Optimization,
§9.1). Buckling: Euler's column ``P_cr = pi^2 E I / (K l)^2`` (Timoshenko & Gere, Theory of Elastic
Stability, §2.1), ``K = 1`` for ends held against sideways motion and free to rotate. Compliance sizing: the KKT condition of min C s.t. V = V0 (equal ``-dC/dr / dV/dr`` on all
members between bounds) and the comparison with uniform radii at the same volume.
"""

from __future__ import annotations

import numpy as np
import pytest

from stressform.errors import InputError, UnsolvableError
from stressform.analysis import FrameAnalysis as FrameModel
from stressform.methods.truss.sizing import (
    BUCKLING_LENGTH_FACTOR,
    euler_load,
    fully_stressed_radius,
    member_volume,
    size_for_compliance,
    size_for_stress,
    uniform_radius_for_volume,
)

E, NU = 2.3e9, 0.35        # PLA-like, Pa
LIMIT = 20e6               # Pa
R_MIN, R_MAX = 1e-4, 0.05  # m

#: Statically determinate: the resize is exact and a second solve confirms it; 1e-6 as the brief
#: asks (measured ~1e-14).
DETERMINATE_RTOL = 1e-6


def _lattice(n, spacing):
    """Cubic lattice n x n x n: nodes (n^3, 3), axis-parallel members."""
    g = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3) * float(spacing)
    idx = np.arange(n**3).reshape(n, n, n)
    edges = np.concatenate([np.stack([idx[:-1].ravel(), idx[1:].ravel()], 1),
                            np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
                            np.stack([idx[:, :, :-1].ravel(), idx[:, :, 1:].ravel()], 1)])
    return g, edges


def test_fully_stressed_radius_solves_the_cubic():
    rng = np.random.default_rng(0)
    N, M = rng.random(50) * 1e4 * (rng.random(50) > 0.2), rng.random(50) * 50 * (rng.random(50) > 0.2)
    r = fully_stressed_radius(N, M, LIMIT)
    loaded = (N > 0) | (M > 0)
    stress = N[loaded] / (np.pi * r[loaded] ** 2) + 4 * M[loaded] / (np.pi * r[loaded] ** 3)
    np.testing.assert_allclose(stress, LIMIT, rtol=1e-12)
    assert np.all(r[~loaded] == 0)


def test_uniform_radius_fills_the_volume():
    lengths = np.array([1.0, 2.0, 0.5])
    r = uniform_radius_for_volume(lengths, 3e-3)
    np.testing.assert_allclose(member_volume(lengths, np.full(3, r)), 3e-3, rtol=1e-14)
    with pytest.raises(InputError):
        uniform_radius_for_volume(lengths, -1.0)


def test_axial_chain_gets_bar_radii():
    """Three collinear bars, axial loads P1..P3 at the free nodes: N = (P1+P2+P3, P2+P3, P3)."""
    nodes = np.array([[0, 0, 0], [0.3, 0.1, 0.2], [0.6, 0.2, 0.4], [0.9, 0.3, 0.6]])
    d = nodes[1] / np.linalg.norm(nodes[1])
    edges = np.array([[0, 1], [1, 2], [2, 3]])
    P = np.array([300.0, -200.0, 500.0])
    f = np.zeros((4, 6))
    f[1:, :3] = P[:, None] * d
    res = size_for_stress(nodes, edges, [0], f, E, NU, LIMIT, R_MIN, R_MAX)
    N = np.cumsum(P[::-1])[::-1]
    np.testing.assert_allclose(res.axial_forces, N, rtol=DETERMINATE_RTOL)
    np.testing.assert_allclose(res.radii, np.sqrt(np.abs(N) / (np.pi * LIMIT)), rtol=DETERMINATE_RTOL)
    np.testing.assert_allclose(res.stresses, LIMIT, rtol=DETERMINATE_RTOL)
    assert res.converged and len(res.history) == 2


def test_per_member_limits_scale_the_bar_radii():
    """The correction loop's per-member limits (limit / solid-over-frame factor): the chain's bars get
    sqrt(N / (pi s_i))."""
    nodes = np.array([[0.0, 0, 0], [0.3, 0, 0], [0.6, 0, 0]])
    edges = np.array([[0, 1], [1, 2]])
    f = np.zeros((3, 6))
    f[2, 0] = 400.0
    limits = LIMIT / np.array([1.0, 1.7])
    res = size_for_stress(nodes, edges, [0], f, E, NU, limits, R_MIN, R_MAX)
    np.testing.assert_allclose(res.radii, np.sqrt(400.0 / (np.pi * limits)), rtol=DETERMINATE_RTOL)
    np.testing.assert_allclose(res.stresses, limits, rtol=DETERMINATE_RTOL)


def test_l_frame_gets_combined_stress_radii():
    """Clamped L-frame, in-plane tip load P along -x: the arm (length b) carries M = P b at the
    corner; the post (length a) N = -P and M = P b along it. Radii: roots of the stress cubic."""
    a, b, P = 1.0, 0.5, 100.0
    nodes = np.array([[0, 0, 0], [a, 0, 0], [a, b, 0]])
    edges = np.array([[0, 1], [1, 2]])
    f = np.zeros((3, 6))
    f[2, 0] = -P
    res = size_for_stress(nodes, edges, [0], f, E, NU, LIMIT, R_MIN, R_MAX)

    def root(N, M):
        roots = np.roots([np.pi * LIMIT, 0.0, -abs(N), -4 * M])
        return roots[(np.abs(roots.imag) < 1e-12) & (roots.real > 0)].real.max()

    np.testing.assert_allclose(res.radii, [root(P, P * b), root(0.0, P * b)], rtol=DETERMINATE_RTOL)
    np.testing.assert_allclose(res.axial_forces, [-P, 0.0], rtol=DETERMINATE_RTOL, atol=1e-9 * P)
    np.testing.assert_allclose(res.max_stress, LIMIT, rtol=DETERMINATE_RTOL)


def test_two_bar_truss_close_to_pin_jointed_analytic():
    """Symmetric two-bar truss, apex load P, pinned supports: as a pin-jointed truss each bar
    carries N = P / (2 sin a). The frame's rigid apex adds bending of relative size ~3 r / l
    (~0.2% here), so the radii agree to 1% and every member is exactly at the limit."""
    half_span, height, P = 1.0, 0.8, 400.0
    nodes = np.array([[-half_span, 0, 0], [half_span, 0, 0], [0, height, 0]])
    edges = np.array([[0, 2], [1, 2]])
    fixed = np.zeros((3, 6), bool)
    fixed[:2, :3] = True
    fixed[2, [2, 3, 4]] = True       # plane frame: no out-of-plane motion
    f = np.zeros((3, 6))
    f[2, 1] = -P
    res = size_for_stress(nodes, edges, fixed, f, E, NU, LIMIT, R_MIN, R_MAX)
    N = P / (2 * height / np.hypot(half_span, height))
    np.testing.assert_allclose(res.radii, np.sqrt(N / (np.pi * LIMIT)), rtol=1e-2)
    np.testing.assert_allclose(res.axial_forces, -N, rtol=1e-2)
    np.testing.assert_allclose(res.stresses, LIMIT, rtol=1e-6)
    assert res.converged


def test_stress_sizing_infeasible_at_max_radius():
    nodes = np.array([[0, 0, 0], [1.0, 0, 0]])
    f = np.zeros((2, 6))
    f[1, 2] = -1e4
    with pytest.raises(UnsolvableError, match="max_radius"):
        size_for_stress(nodes, np.array([[0, 1]]), [0], f, E, NU, LIMIT, R_MIN, 0.005)


def test_two_load_cases_on_a_bar_are_sized_for_both():
    """A clamped bar of four members along x, case "pull": tip tension P (N = P everywhere), case
    "bend": tip load Q along z (M = Q (L - x) at each member's root end). Determinate, so each
    member's radius is the larger of the two single-case radii, and each case's stresses stay
    within the limit with the governing case at it."""
    L, n = 0.4, 4
    nodes = np.column_stack([np.linspace(0, L, n + 1), np.zeros(n + 1), np.zeros(n + 1)])
    edges = np.column_stack([np.arange(n), np.arange(1, n + 1)])
    P, Q = 2000.0, 10.0
    cases = np.zeros((2, n + 1, 6))
    cases[0, n, 0] = P
    cases[1, n, 2] = -Q
    res = size_for_stress(nodes, edges, [0], cases, E, NU, LIMIT, R_MIN, R_MAX)
    r_pull = np.sqrt(P / (np.pi * LIMIT)) * np.ones(n)
    r_bend = fully_stressed_radius(np.zeros(n), Q * (L - nodes[:-1, 0]), LIMIT)
    governs = r_bend > r_pull
    assert governs.any() and not governs.all()                   # each case governs some member
    np.testing.assert_allclose(res.radii, np.maximum(r_pull, r_bend), rtol=DETERMINATE_RTOL)
    # each case alone, at the envelope's radii: within the limit, at it where it governs
    model = FrameModel(nodes, edges, E, NU)
    for c, governed in ((0, ~governs), (1, governs)):
        u = model.solve(res.radii, [0], cases[c]).displacements
        stress, _ = model.stresses(res.radii, u)
        assert np.all(stress <= LIMIT * (1 + DETERMINATE_RTOL))
        np.testing.assert_allclose(stress[governed], LIMIT, rtol=DETERMINATE_RTOL)
    np.testing.assert_allclose(res.case_max_stress, LIMIT, rtol=DETERMINATE_RTOL)
    np.testing.assert_allclose(res.compliance, res.case_compliance.sum(), rtol=1e-14)
    assert res.stresses.max() == pytest.approx(LIMIT, rel=DETERMINATE_RTOL)


def test_slender_column_is_sized_by_euler_buckling():
    """Two collinear members of lengths 0.3 and 0.6 m under a compression P, their joints held
    sideways (K = 1): the stress alone would give sqrt(P / (pi s)); buckling asks for
    P_cr = pi^2 E (pi r^4 / 4) / l^2 = SF P, i.e. r = (4 SF P l^2 / (pi^3 E))^(1/4), larger."""
    nodes = np.array([[0.0, 0, 0], [0.3, 0, 0], [0.9, 0, 0]])
    edges = np.array([[0, 1], [1, 2]])
    lengths = np.array([0.3, 0.6])
    P, SF = 500.0, 1.5
    fixed = np.zeros((3, 6), dtype=bool)
    fixed[0] = True
    fixed[1:, 1:3] = True                                       # ends held sideways, free to rotate
    f = np.zeros((3, 6))
    f[2, 0] = -P
    plain = size_for_stress(nodes, edges, fixed, f, E, NU, LIMIT, R_MIN, R_MAX)
    res = size_for_stress(nodes, edges, fixed, f, E, NU, LIMIT, R_MIN, R_MAX, buckling_safety=SF)
    assert BUCKLING_LENGTH_FACTOR == 1.0
    r_euler = (4 * SF * P * lengths**2 / (np.pi**3 * E)) ** 0.25
    np.testing.assert_allclose(plain.radii, np.sqrt(P / (np.pi * LIMIT)), rtol=DETERMINATE_RTOL)
    assert np.all(r_euler > 2 * plain.radii)                    # slender: buckling governs
    np.testing.assert_allclose(res.radii, r_euler, rtol=DETERMINATE_RTOL)
    np.testing.assert_allclose(res.axial_forces, -P, rtol=DETERMINATE_RTOL)
    # the Euler formula itself, written out
    I = np.pi * res.radii**4 / 4
    np.testing.assert_allclose(np.pi**2 * E * I / lengths**2, SF * P, rtol=DETERMINATE_RTOL)
    np.testing.assert_allclose(euler_load(lengths, res.radii, E), SF * P, rtol=DETERMINATE_RTOL)
    np.testing.assert_allclose(res.buckling_factor, SF, rtol=DETERMINATE_RTOL)
    assert np.all(res.stresses < LIMIT)
    with pytest.raises(UnsolvableError, match="buckling"):
        size_for_stress(nodes, edges, fixed, f, E, NU, LIMIT, R_MIN, 0.9 * r_euler.max(), buckling_safety=SF)


def test_fully_stressed_indeterminate_lattice():
    """Statically indeterminate 3x3x3 frame: the resize loop converges; every member above
    min_radius ends at the limit (to 1e-3; measured 1.4e-4 at the default tolerance), the others
    below it."""
    nodes, edges = _lattice(3, 0.01)
    fixed = nodes[:, 2] == 0
    f = np.zeros((len(nodes), 6))
    f[nodes[:, 2] == nodes[:, 2].max(), 0] = 1.0
    r_min = 2e-4
    res = size_for_stress(nodes, edges, fixed, f, E, NU, 5e6, r_min, R_MAX)
    assert res.converged
    sized = res.radii > r_min * (1 + 1e-9)
    assert sized.sum() >= 10
    np.testing.assert_allclose(res.stresses[sized], 5e6, rtol=1e-3)
    assert np.all(res.stresses[~sized] < 5e6)


def test_unconverged_resize_finishes_feasible():
    """The same frame with the resize loop cut at 3 solves (it converges in more): not converged,
    and the finishing phase (radii only grow) hands on a feasible design -- every member within the
    limit to the tolerance -- at a volume no less than the converged fixed point's."""
    nodes, edges = _lattice(3, 0.01)
    fixed = nodes[:, 2] == 0
    f = np.zeros((len(nodes), 6))
    f[nodes[:, 2] == nodes[:, 2].max(), 0] = 1.0
    full = size_for_stress(nodes, edges, fixed, f, E, NU, 5e6, 2e-4, R_MAX)
    cut = size_for_stress(nodes, edges, fixed, f, E, NU, 5e6, 2e-4, R_MAX, iterations=3,
                          initial_radii=np.full(len(edges), 2e-4))
    assert not cut.converged and full.converged
    assert cut.stresses.max() <= 5e6 * (1 + 1e-4)
    assert any(h.get("phase") == "sizing-finish" for h in cut.history)
    assert cut.volume >= full.volume * (1 - 1e-6)


def _lattice_problem():
    nodes, edges = _lattice(3, 0.1)
    fixed = nodes[:, 2] == 0
    f = np.zeros((len(nodes), 6))
    top = nodes[:, 2] == nodes[:, 2].max()
    f[top, 0] = 10.0
    f[top, 2] = -5.0
    return nodes, edges, fixed, f


def test_compliance_sizing_beats_uniform_and_meets_kkt():
    """3x3x3 lattice, clamped base, shear + compression on top: optimality criteria at the volume
    of r = 5 mm. Measured: compliance 0.19x the uniform one, KKT ratios equal to 6e-6."""
    nodes, edges, fixed, f = _lattice_problem()
    model = FrameModel(nodes, edges, E, NU)
    volume = member_volume(model.lengths, np.full(len(edges), 0.005))
    res = size_for_compliance(nodes, edges, fixed, f, E, NU, volume, R_MIN, 0.02)
    uniform = model.solve(np.full(len(edges), uniform_radius_for_volume(model.lengths, volume)), fixed, f)
    assert res.converged
    np.testing.assert_allclose(res.volume, volume, rtol=1e-9)
    assert res.compliance < 0.5 * uniform.compliance
    # KKT: -dC/dr / dV/dr equal on members strictly between the bounds
    gradient = model.compliance_gradient(res.radii, res.displacements)
    ratio = -gradient / (2 * np.pi * res.radii * model.lengths)
    free = (res.radii > R_MIN * (1 + 1e-6)) & (res.radii < 0.02 * (1 - 1e-6))
    assert free.sum() >= 10
    assert ratio[free].max() / ratio[free].min() - 1 < 1e-4
    # members at the lower bound would gain less than the multiplier
    assert np.all(ratio[~free & (res.radii <= R_MIN * (1 + 1e-6))] <= ratio[free].max() * (1 + 1e-4))
    assert res.history[-1]["compliance"] <= res.history[0]["compliance"]


def test_compliance_sizing_budget_bounds():
    nodes, edges, fixed, f = _lattice_problem()
    lengths = FrameModel(nodes, edges, E, NU).lengths
    with pytest.raises(UnsolvableError, match="below"):
        size_for_compliance(nodes, edges, fixed, f, E, NU, 0.5 * member_volume(lengths, np.full(len(edges), R_MIN)),
                            R_MIN, R_MAX)
    res = size_for_compliance(nodes, edges, fixed, f, E, NU, 2 * member_volume(lengths, np.full(len(edges), R_MAX)),
                              R_MIN, R_MAX)
    np.testing.assert_array_equal(res.radii, R_MAX)
