"""The weight-optimal strain field (paper 001 §6.1-6.3, eq. 10-14) and the alternative fields.

References: the Michell value of a planar cantilever is bracketed by the P1 dual (a lower bound: a
P1 displacement with |λ(ε)| <= ε0 on every triangle is admissible for the continuum dual, eq. 10)
and a ground-structure LP written here (an upper bound: any truss in equilibrium is admissible for
the primal, eq. 9); the other references are analytic and stated per test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import write_obj
from scipy.optimize import linprog

from stressform.analysis import analyze
from stressform.errors import InputError, UnsolvableError
from stressform.fem.shell import element_frames
from stressform.fields.alternatives import curvature_field, rotated_field, stress_field
from stressform.fields.michell import (
    bending_strain_operator,
    hinge_angle_operator,
    membrane_strain_operator,
    michell_field,
)
from stressform.geometry.primitives import cylinder_patch_mesh, rectangle_mesh
from stressform.geometry.topology import face_areas
from stressform.problem import parse_problem


# ------------------------------------------------------------------------------ helpers
def crisscross_mesh(nx: int, ny: int, width: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Rectangle split into nx x ny squares, each into 4 triangles by its diagonals (z = 0).

    Refining nx, ny by 2 gives a nested mesh (every coarse triangle is a union of fine ones), so
    the P1 spaces are nested and the discrete dual values increase monotonically.
    """
    x, y = np.meshgrid(np.linspace(0, width, nx + 1), np.linspace(0, height, ny + 1), indexing="ij")
    grid = np.column_stack([x.ravel(), y.ravel()])
    i, j = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij"))
    a = i * (ny + 1) + j
    b, c, d = a + ny + 1, a + ny + 2, a + 1
    centre = len(grid) + np.arange(len(a))
    V2 = np.vstack([grid, 0.25 * (grid[a] + grid[b] + grid[c] + grid[d])])
    F = np.concatenate([np.column_stack(q) for q in ((a, b, centre), (b, c, centre), (c, d, centre), (d, a, centre))])
    return np.column_stack([V2, np.zeros(len(V2))]), F


def nearest(V: np.ndarray, point) -> int:
    return int(np.argmin(np.linalg.norm(V - np.asarray(point, dtype=float), axis=1)))


def ground_structure_volume(nx: int, ny: int, width: float, height: float, reach: int,
                            load_point, load) -> float:
    """σ0 x minimum truss volume on a (nx+1) x (ny+1) grid, left edge pinned (plastic LP design).

    Members join every pair of nodes whose grid offset (dx, dy) has |dx|, |dy| <= reach and
    gcd(|dx|, |dy|) = 1 (no member overlaps a shorter collinear one). With member forces q = q+ − q−
    (q± >= 0) and σ0 = 1: minimize Σ l_i (q+_i + q−_i) subject to B q = f at the free nodes
    (Dorn, Gomory & Greenberg 1964; scipy's HiGHS interior point).
    """
    gx, gy = np.meshgrid(np.arange(nx + 1), np.arange(ny + 1), indexing="ij")
    node = np.column_stack([gx.ravel(), gy.ravel()])
    offsets = np.array([(dx, dy) for dx in range(reach + 1) for dy in range(-reach, reach + 1)
                        if (dx > 0 or dy > 0) and math.gcd(dx, abs(dy)) == 1])
    start = np.repeat(np.arange(len(node)), len(offsets))
    end_xy = node[start] + np.tile(offsets, (len(node), 1))
    inside = (end_xy[:, 0] <= nx) & (end_xy[:, 1] >= 0) & (end_xy[:, 1] <= ny)
    start, end = start[inside], end_xy[inside, 0] * (ny + 1) + end_xy[inside, 1]
    X = node * np.array([width / nx, height / ny])
    vec = X[end] - X[start]
    length = np.linalg.norm(vec, axis=1)
    c = vec / length[:, None]
    k = len(start)
    rows = np.concatenate([2 * start, 2 * start + 1, 2 * end, 2 * end + 1])
    vals = np.concatenate([c[:, 0], c[:, 1], -c[:, 0], -c[:, 1]])
    B = sp.csr_matrix((vals, (rows, np.tile(np.arange(k), 4))), shape=(2 * len(X), k))
    free = np.repeat(X[:, 0] > 1e-12, 2)
    f = np.zeros(2 * len(X))
    p = nearest(np.column_stack([X, np.zeros(len(X))]), load_point)
    f[2 * p:2 * p + 2] = load
    Bf = B[free]
    res = linprog(np.concatenate([length, length]), A_eq=sp.hstack([Bf, -Bf]).tocsr(), b_eq=f[free],
                  bounds=(0, None), method="highs-ipm")
    assert res.status == 0, res.message
    return float(res.fun)


def cantilever(V: np.ndarray, bending: bool):
    """Left edge x = 0 fixed, unit downward in-plane load at (2, 0.5); z fixed without bending."""
    fixed = np.zeros_like(V, dtype=bool)
    fixed[V[:, 0] < 1e-12] = True
    if not bending:
        fixed[:, 2] = True
    f = np.zeros_like(V)
    f[nearest(V, [2.0, 0.5, 0.0]), 1] = -1.0
    return fixed, f


def to_global(R: np.ndarray, voigt: np.ndarray) -> np.ndarray:
    """Face-frame Voigt [E11, E22, E12] (m, 3) -> 2x2 tensors in global x, y (flat meshes)."""
    E = np.stack([np.stack([voigt[:, 0], voigt[:, 2]], 1), np.stack([voigt[:, 2], voigt[:, 1]], 1)], 1)
    return np.einsum("fai,fab,fbj->fij", R[:, :2, :2], E, R[:, :2, :2])


def interior(V: np.ndarray, F: np.ndarray, margin: float) -> np.ndarray:
    c = V[F].mean(axis=1)
    lo, hi = V.min(axis=0) + margin, V.max(axis=0) - margin
    return np.all((c[:, :2] > lo[:2]) & (c[:, :2] < hi[:2]), axis=1)


def twisted_plate(n: int, pattern: str = "right"):
    """Unit square, z fixed at corners (0,0), (1,0), (0,1) (x, y too: no in-plane rigid motion),
    unit load +z at (1,1)."""
    V, F = rectangle_mesh(1.0, 1.0, n, n, pattern)
    fixed = np.zeros_like(V, dtype=bool)
    for p in ([0, 0, 0], [1, 0, 0], [0, 1, 0]):
        fixed[nearest(V, p)] = True
    f = np.zeros_like(V)
    f[nearest(V, [1, 1, 0]), 2] = 1.0
    return V, F, fixed, f


# ------------------------------------------------------------------------------ operators
def test_membrane_strain_exact_for_linear_fields():
    """Eq. 12 on a curved (cylindrical) mesh: u = G x + c gives ε_T = R_T sym(G) R_Tᵀ (face frame)
    to 1e-12 relative (P1 interpolates linear fields exactly); infinitesimal rigid motions
    u = w x x + c give zero membrane and bending strain (1e-12 relative)."""
    V, F = cylinder_patch_mesh(2.0, 3.0, 50.0, 8, 6)
    rng = np.random.default_rng(1)
    G, c = rng.normal(size=(3, 3)), rng.normal(size=3)
    Bm, Bb = membrane_strain_operator(V, F), bending_strain_operator(V, F)
    R, _, _ = element_frames(V, F)
    T = np.einsum("fai,ij,fbj->fab", R[:, :2], 0.5 * (G + G.T), R[:, :2])
    expected = np.stack([T[:, 0, 0], T[:, 1, 1], T[:, 0, 1]], axis=1)
    assert np.abs((Bm @ (V @ G.T + c).ravel()).reshape(-1, 3) - expected).max() < 1e-12 * np.abs(G).max()
    w = rng.normal(size=3)
    rigid = (np.cross(w, V) + c).ravel()
    assert np.abs(Bm @ rigid).max() < 1e-12 * np.abs(w).max()
    assert np.abs(Bb @ rigid).max() < 1e-12 * np.abs(w).max() * np.abs(Bb).max()
    assert np.abs(hinge_angle_operator(V, F) @ rigid).max() < 1e-12 * np.abs(w).max() * 10


@pytest.mark.parametrize("pattern", ["right", "alternate"])
def test_bending_strain_of_quadratic_fields(pattern):
    """Eq. 13 with the normalization θ|e|/(2A) t tᵀ (bending_strain_operator): u_z = κ x²/2 on a
    flat plate (normals +z) gives ε_b = [[−κ, 0], [0, 0]] (S = ∇n convention: the + side shortens)
    on EVERY face with three hinges, to 1e-10 relative, on both grid patterns -- the P1 gradient
    jumps only across edges normal to x, by κ h. The twist u_z = κ x y gives [[0, −κ], [−κ, 0]]
    exactly per face on the "right" grid; on the alternating grid the off-diagonal is exact but the
    diagonal oscillates by ±κ from face to face (measured), and only its area-weighted mean over
    interior faces vanishes (1e-10): a pointwise inconsistency of eq. 13 on that grid."""
    V, F = rectangle_mesh(1.0, 1.0, 10, 10, pattern)
    R, _, _ = element_frames(V, F)
    Bb = bending_strain_operator(V, F)
    inner = interior(V, F, 0.15)
    A = face_areas(V, F)[inner]
    kappa = 0.7
    u = np.zeros_like(V)
    u[:, 2] = 0.5 * kappa * V[:, 0] ** 2
    E = to_global(R, (Bb @ u.ravel()).reshape(-1, 3))[inner]
    np.testing.assert_allclose(E, np.broadcast_to([[-kappa, 0], [0, 0]], E.shape), atol=1e-10 * kappa)
    u[:, 2] = kappa * V[:, 0] * V[:, 1]
    E = to_global(R, (Bb @ u.ravel()).reshape(-1, 3))[inner]
    np.testing.assert_allclose(E[:, 0, 1], -kappa, atol=1e-10 * kappa)
    if pattern == "right":
        np.testing.assert_allclose(E[:, [0, 1], [0, 1]], 0.0, atol=1e-10 * kappa)
    else:
        assert np.abs(E[:, 0, 0]).max() == pytest.approx(kappa, rel=1e-10)   # the oscillation
        assert abs(A @ E[:, 0, 0]) < 1e-10 * kappa * A.sum()
        assert abs(A @ E[:, 1, 1]) < 1e-10 * kappa * A.sum()


# ------------------------------------------------------------------------------ Michell values
def test_planar_cantilever_between_p1_and_ground_structure_bounds():
    """Issue acceptance. 2 x 1 cantilever, left edge fixed, unit load at mid-right edge, in-plane.
    Ground structure (upper bound, decreasing: the finer grid contains the coarse members as chains
    of collinear ones): 7.0816 (20 x 10, reach 4), 7.0589 (40 x 20, reach 4); a 60 x 30, reach 6
    run outside the test gave 7.0408. P1 dual on nested criss-cross meshes (lower bound,
    increasing): 6.7469 (512 faces), 6.8799 (2048), 6.9467 (8192). Asserted: monotone on both sides,
    continuum <= ground structure, and within 3 % at the finest meshes (measured 1.6 %)."""
    upper = [ground_structure_volume(n, n // 2, 2.0, 1.0, 4, [2.0, 0.5, 0.0], [0.0, -1.0]) for n in (20, 40)]
    lower = []
    for n in (16, 32, 64):
        V, F = crisscross_mesh(n, n // 2, 2.0, 1.0)
        lower.append(michell_field(V, F, *cantilever(V, False), thickness=0.05, bending=False).value)
    assert upper[1] < upper[0]
    assert lower[0] < lower[1] < lower[2] < upper[1]
    assert (upper[1] - lower[2]) / upper[1] < 0.03, (lower, upper)


def test_bending_on_and_off_agree_for_flat_in_plane_problems():
    """Flat plate, in-plane load: u_z = 0 is optimal and, by convexity of the spectral-norm ball, a
    pair ε_m ± (t/2) ε_b admissible implies ε_m admissible, so eq. 11 and eq. 10 have the same
    value (asserted 1e-6 relative, the solver tolerance is 1e-8)."""
    V, F = crisscross_mesh(16, 8, 2.0, 1.0)
    off = michell_field(V, F, *cantilever(V, False), thickness=0.05, bending=False)
    on = michell_field(V, F, *cantilever(V, True), thickness=0.05, bending=True)
    assert on.value == pytest.approx(off.value, rel=1e-6)
    assert on.n_cones == 2 * off.n_cones == 4 * len(F)


@pytest.mark.parametrize("bending", [False, True])
def test_strong_duality_and_units(bending):
    """ε0 σ0 Σ_T A_T (ρ1 + ρ2) (densities from the cone duals) equals fᵀu* to 1e-5 relative
    (strong duality of the cone program); value scales with ε0 (u* does) and volume is
    value / (ε0 σ0), which does not depend on ε0."""
    V, F = crisscross_mesh(8, 4, 2.0, 1.0)
    fixed, f = cantilever(V, bending)
    eps0, sigma0 = 2.0, 3.0
    messages = []
    r = michell_field(V, F, fixed, f, 0.05, strain_limit=eps0, bending=bending, stress_limit=sigma0,
                      progress=messages.append)
    assert len(messages) == 3 and all(msg.startswith("michell:") for msg in messages)
    base = michell_field(V, F, fixed, f, 0.05, bending=bending)
    A = face_areas(V, F)
    assert eps0 * sigma0 * A @ (r.rho1 + r.rho2) == pytest.approx(r.value, rel=1e-5)
    assert r.value == pytest.approx(eps0 * base.value, rel=1e-6)
    assert r.volume == pytest.approx(base.value / sigma0, rel=1e-6)   # independent of ε0
    assert r.status == "Solved" and r.iterations > 0


# ------------------------------------------------------------------------------ zones
def test_uniaxial_tension_is_zone_3_along_the_load():
    """Strip 2 x 1, left edge held in x (one node in y), uniform x traction (consistent P1 nodal
    forces) of total 3 at the right edge. Analytic: max ∫ ε11 dx with |λ(ε)| <= 1 forces ε11 = 1
    and ε12 = 0 everywhere, ε22 free: value = 3 x 2 = 6 (1e-7 relative), one critical family along
    x (zone 3 on every face, direction to 1 degree); the free ε22 stays near the centre of
    [−1, 1] in the interior-point solution."""
    V, F = rectangle_mesh(2.0, 1.0, 16, 8, "alternate")
    fixed = np.zeros_like(V, dtype=bool)
    left = V[:, 0] < 1e-12
    fixed[left, 0] = fixed[left, 2] = True
    fixed[nearest(V, [0, 0, 0]), 1] = True
    right = np.flatnonzero(V[:, 0] > 2 - 1e-12)
    weight = np.where((V[right, 1] < 1e-12) | (V[right, 1] > 1 - 1e-12), 0.5, 1.0) / 8
    f = np.zeros_like(V)
    f[right, 0] = 3.0 * weight
    r = michell_field(V, F, fixed, f, 0.05)
    assert r.value == pytest.approx(6.0, rel=1e-7)
    assert np.all(r.zones == 3)
    assert np.all(r.salient)
    assert np.degrees(np.arccos(np.abs(r.direction[:, 0]).min())) < 1.0
    assert np.degrees(np.arccos(np.abs(r.directions[..., 0]).min())) < 1.0


def test_twisted_plate_is_zone_1_at_45_degrees():
    """Square plate, corners (0,0), (1,0), (0,1) supported, unit load P at (1,1) out of plane. The
    pure twist w = k x y is optimal: the uniform twisting moment M_xy = m is in equilibrium with
    corner forces ±2m (Kirchhoff), carried by face layers τ = ±(m/t)[[0,1],[1,0]]; primal volume
    σ0 = 2 x 2 (2m/t) = 2P/t and dual P k with (t/2) k = 1 agree, so the optimum is 2P/t (= 100
    for t = 0.02), with principal strains ±ε0 at ±45 degrees on both sides: zone 1 everywhere.
    On the "right" grid eq. 13 reproduces the twist exactly, and with free boundary hinges the
    value is 2P/t to 1e-6; with boundary hinges fixed at zero (the paper's eq. 13 literally) the
    boundary faces miss a term, the twist is inadmissible there and the value drops (measured 77.9,
    asserted 0.7-0.85 of 2P/t)."""
    t = 0.02
    V, F, fixed, f = twisted_plate(16)
    r = michell_field(V, F, fixed, f, t)
    assert r.value == pytest.approx(2.0 / t, rel=1e-6)
    inner = interior(V, F, 0.1)
    assert np.mean(r.zones[inner] == 1) >= 0.99
    assert np.all(r.salient[inner])
    angle = np.degrees(np.arctan2(r.direction[inner, 1], r.direction[inner, 0])) % 90.0
    assert np.abs(angle - 45.0).max() < 1.0
    assert face_areas(V, F) @ (r.rho1 + r.rho2) == pytest.approx(r.value, rel=1e-5)
    literal = michell_field(V, F, fixed, f, t, boundary_hinges="zero")
    assert 0.7 < literal.value / (2.0 / t) < 0.85


# ------------------------------------------------------------------------------ errors
def test_insufficient_supports_exit_3():
    """One pinned vertex: the in-plane load does work on a rigid rotation without strain, so the
    dual is unbounded (Clarabel: dual infeasible) -> UnsolvableError (exit code 3). A load only on
    a DOF that no strain resists (u_z of a flat membrane) -> the same. No load -> InputError."""
    V, F = rectangle_mesh(2.0, 1.0, 4, 2)
    fixed = np.zeros_like(V, dtype=bool)
    fixed[nearest(V, [0, 0, 0])] = True
    fixed[:, 2] = True
    f = np.zeros_like(V)
    f[nearest(V, [2, 1, 0]), 1] = -1.0
    with pytest.raises(UnsolvableError, match="supports do not hold") as info:
        michell_field(V, F, fixed, f, 0.05, bending=False)
    assert info.value.exit_code == 3
    fixed[V[:, 0] < 1e-12] = True
    fixed[:, 2] = False
    f[nearest(V, [2, 1, 0]), 2] = 1.0
    with pytest.raises(UnsolvableError, match="supports do not hold"):
        michell_field(V, F, fixed, f, 0.05, bending=False)
    with pytest.raises(InputError):
        michell_field(V, F, fixed, np.zeros_like(V), 0.05)


# ------------------------------------------------------------------------------ alternatives
def test_curvature_field_on_a_cylinder():
    """Cylinder r = 2, axis y, outward normals: k1 = 1/r circumferential, k2 = 0 axial. Direction
    perpendicular to the axis to 0.5 degree on every face; weight 1/r to 2 % on faces away from
    the straight boundary lines (vertex normals there see one side only)."""
    V, F = cylinder_patch_mesh(2.0, 3.0, 60.0, 24, 12)
    d, w = curvature_field(V, F)
    assert np.degrees(np.arcsin(np.abs(d[:, 1]).max())) < 0.5
    ang = np.degrees(np.arctan2(V[F, 0].mean(axis=1), V[F, 2].mean(axis=1)))
    away = (ang > 6.0) & (ang < 54.0)
    np.testing.assert_allclose(w[away], 0.5, rtol=0.02)


def test_rotated_field_is_exact():
    """Rotation about the face normal by 45 degrees: unit length kept and angle 45 degrees to
    1e-12; four quarter turns give the identity."""
    V, F = cylinder_patch_mesh(2.0, 3.0, 60.0, 6, 4)
    d, _ = curvature_field(V, F)
    r = rotated_field(V, F, d, 45.0)
    np.testing.assert_allclose(np.einsum("ij,ij->i", r, d), np.cos(np.pi / 4), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), 1.0, atol=1e-12)
    R, _, _ = element_frames(V, F)
    np.testing.assert_allclose(np.einsum("ij,ij->i", r, R[:, 2]), 0.0, atol=1e-12)
    q = d
    for _ in range(4):
        q = rotated_field(V, F, q, 90.0)
    np.testing.assert_allclose(q, d, atol=1e-12)


def test_stress_field_of_a_plate_in_tension(tmp_path):
    """A shell strip in uniaxial tension (left edge held in x, total force 100 N in x on the right
    edge): the principal stresses are along x in the interior away from the loaded and held edges
    (Saint-Venant), so the stress field is along x to 1 degree there, with weight ≈ σ_xx
    = 100 / (1 x 0.01) Pa (5 %)."""
    V, F = rectangle_mesh(2.0, 1.0, 16, 8, "alternate")
    write_obj(tmp_path / "strip.obj", V, F)
    data = {
        "geometry": {"mesh": "strip.obj", "kind": "shell", "units": "m", "thickness": 0.01},
        "material": {"E": 1e9, "nu": 0.3},
        "supports": [
            {"name": "left", "select": {"plane": {"point": [0, 0, 0], "normal": [1, 0, 0]}, "tol": 1e-6},
             "fix": ["x"]},
            {"name": "corner", "select": {"point": [0, 0, 0]}, "fix": ["y"]},
            {"name": "flat", "select": "all", "fix": ["z", "rx", "ry", "rz"]},
        ],
        "loads": [{"name": "pull", "select": {"plane": {"point": [2, 0, 0], "normal": [1, 0, 0]}, "tol": 1e-6},
                   "force": [100.0, 0, 0]}],
    }
    a = analyze(parse_problem(data, tmp_path / "strip.toml"))
    d, w = stress_field(a)
    inner = interior(V, F, 0.45)
    assert np.degrees(np.arccos(np.abs(d[inner, 0]).min())) < 1.0
    np.testing.assert_allclose(w[inner], 100.0 / 0.01, rtol=0.05)
