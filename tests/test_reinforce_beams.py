"""Beam network of paper 001 §4.2 / appendix D (stressform.methods.reinforce.beams).

References: rigid-body invariance and patch tests (exact); a literal, fan-ordered implementation
of appendix D written here with loops (1e-12); Euler-Bernoulli cantilever deflection
``P L^3 / (3 EI)`` and the flexure formula ``sigma = M c / I`` (Timoshenko & Gere, Mechanics of
Materials, ch. 5 and 9).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from stressform.errors import InputError
from stressform.geometry.primitives import cylinder_patch_mesh, rectangle_mesh
from stressform.linalg.solvers import solve
from stressform.methods.reinforce.beams import (
    BeamStiffness,
    beam_strain_operators,
    block_forces,
    max_block_stress,
    section_properties,
)

#: Exactness checks: the operators are sums of a few dozen O(1) products, so round-off is ~1e-15
#: of the scale; 1e-12 leaves room for cancellation.
EXACT = 1e-12

E = 1e9          # Pa
W0 = H0 = 0.01   # m, block section of the strip tests


def _curved_mesh():
    """A small, generic, doubly curved patch with boundary and interior vertices."""
    V, F = cylinder_patch_mesh(2.0, 3.0, 50.0, 5, 4, "alternate")
    rng = np.random.default_rng(1)
    V = V + 0.03 * rng.standard_normal(V.shape)
    return V, F


def _rigid(V, dofs=3):
    """Six rigid motions (3 translations, 3 infinitesimal rotations about the centroid), (dofs n, 6)."""
    x = V - V.mean(axis=0)
    modes = []
    for k in range(3):
        t = np.zeros_like(V)
        t[:, k] = 1.0
        modes.append(t)
    for k in range(3):
        omega = np.zeros(3)
        omega[k] = 1.0
        modes.append(np.cross(omega, x))
    out = np.zeros((dofs * len(V), 6))
    for c, m in enumerate(modes):
        out.reshape(len(V), dofs, 6)[:, :3, c] = m
    return out


def _appendix_d_literal(V, F):
    """Appendix D with loops: fans, g_l with its boundary cases, M = P R(g) / |n|, eq. 3."""
    n = len(V)
    nxt, prv, nbr = [{} for _ in range(n)], [{} for _ in range(n)], [set() for _ in range(n)]
    for f in F:
        for k in range(3):
            i, l, m = f[k], f[(k + 1) % 3], f[(k + 2) % 3]     # CCW: l then m around i
            nxt[i][l], prv[i][m] = m, l
            nbr[i].update((l, m))
    dn = np.zeros((n, 3, 3 * n))
    for i in range(n):
        e = V - V[i]                                    # e[a] = e_ia
        normal = sum(np.cross(e[l], e[m]) for l, m in nxt[i].items())
        nh = normal / np.linalg.norm(normal)
        P = np.eye(3) - np.outer(nh, nh)
        for l in nbr[i]:
            if l in nxt[i] and l in prv[i]:
                g = e[prv[i][l]] - e[nxt[i][l]]
            elif l in prv[i]:                       # no next edge
                g = e[prv[i][l]]
            else:                                   # no previous edge
                g = -e[nxt[i][l]]
            R = np.array([[0, -g[2], g[1]], [g[2], 0, -g[0]], [-g[1], g[0], 0]])
            M = P @ R / np.linalg.norm(normal)
            dn[i][:, 3 * l:3 * l + 3] += M
            dn[i][:, 3 * i:3 * i + 3] -= M
    E2, _, _ = beam_strain_operators(V, F)
    Db = np.zeros((len(E2), 3 * n))
    for r, (i, j) in enumerate(E2):
        length = np.linalg.norm(V[j] - V[i])
        t = (V[j] - V[i]) / length
        Db[r] = t @ (dn[j] - dn[i]) / length
    return Db


def test_bending_operator_is_appendix_d():
    """The face-by-face operator equals appendix D's fan formula (incl. boundary g_l), 1e-12."""
    V, F = _curved_mesh()
    _, _, Db = beam_strain_operators(V, F, edge_rotation=False)
    ref = _appendix_d_literal(V, F)
    assert np.abs(Db.toarray() - ref).max() <= EXACT * np.abs(ref).max()


@pytest.mark.parametrize("kind", ["flat", "curved"])
def test_rigid_motions_give_zero_strain(kind):
    """Translations and rotations: eps_m = kappa = 0 to 1e-12 of |u|/l and |u|/l^2; K r = 0."""
    V, F = rectangle_mesh(1.0, 0.6, 5, 3) if kind == "flat" else _curved_mesh()
    for dofs in (3, 6):
        net = BeamStiffness(V, F, E, dofs_per_node=dofs)
        modes = _rigid(V, dofs)
        lmin = net.lengths.min()
        scale = np.abs(modes).max()
        assert np.abs(net.Dm @ modes).max() <= EXACT * scale / lmin
        assert np.abs(net.Db @ modes).max() <= EXACT * scale / lmin**2
        K = net.update(np.full(net.n_edges, W0), np.full(net.n_edges, H0))
        assert abs(K - K.T).max() <= EXACT * abs(K).max()
        assert np.abs(K @ modes).max() <= EXACT * abs(K).max() * scale


def test_literal_eq3_resists_rotation_on_curved_meshes_only():
    """Why ``edge_rotation=True`` is the default: eq. 3 alone (no change of the edge direction)
    gives a rigid rotation a curvature of order |omega| |n_j - n_i| / l on a curved mesh; on a
    flat mesh both forms are the same operator (up to round-off in the unit normals)."""
    V, F = _curved_mesh()
    modes = _rigid(V)[:, 3:]
    _, _, literal = beam_strain_operators(V, F, edge_rotation=False)
    assert np.abs(literal @ modes).max() > 1e-2          # measured 0.26 (1/m per rad) on this patch
    Vf, Ff = rectangle_mesh(1.0, 0.6, 5, 3)
    a, b = beam_strain_operators(Vf, Ff)[2], beam_strain_operators(Vf, Ff, edge_rotation=False)[2]
    assert abs(a - b).max() <= EXACT * abs(b).max()      # n_j - n_i is round-off only


@pytest.mark.parametrize("scale", [1e-8, 1e8])
def test_operators_scale_with_the_mesh(scale):
    """Scaling the mesh by s scales D^m by 1/s and D^b by 1/s^2 (1e-12): no absolute tolerances."""
    V, F = _curved_mesh()
    _, Dm, Db = beam_strain_operators(V, F)
    _, Dm_s, Db_s = beam_strain_operators(scale * V, F)
    assert abs(Dm_s * scale - Dm).max() <= EXACT * abs(Dm).max()
    assert abs(Db_s * scale**2 - Db).max() <= EXACT * abs(Db).max()


def test_uniform_stretch_gives_analytic_axial_strain():
    """u = G x in the plane: eps_m = e^T G e on every edge, kappa = 0 (1e-12)."""
    V, F = rectangle_mesh(1.3, 0.7, 6, 4, "right")
    G = np.array([[2e-3, 5e-4, 0.0], [-3e-4, -1e-3, 0.0], [0.0, 0.0, 0.0]])
    net = BeamStiffness(V, F, E)
    eps_m, kappa = net.strains((V @ G.T).ravel())
    t = V[net.edges[:, 1]] - V[net.edges[:, 0]]
    t /= np.linalg.norm(t, axis=1)[:, None]
    assert np.abs(eps_m - np.einsum("ea,ab,eb->e", t, G, t)).max() <= EXACT * np.abs(G).max()
    assert np.abs(kappa).max() <= EXACT * np.abs(G).max()


@pytest.mark.parametrize("pattern", ["alternate", "right"])
def test_odd_even_modes_have_zero_interior_curvature(pattern):
    """Documents the limitation named in the module docstring: on a regular flat grid the
    checkerboard ``w = (-1)^(i+j)`` and the zigzag ``w = (-1)^i`` leave every interior vertex
    normal unchanged (interior kappa 0 to 1e-12 of the boundary values), while a smooth field is
    bent everywhere. If the bending strain is ever stabilized, this test should be inverted."""
    nx = 8
    V, F = rectangle_mesh(1.0, 1.0, nx, nx, pattern)
    net = BeamStiffness(V, F, E)
    ij = np.rint(V[:, :2] * nx).astype(int)
    inner = np.all((ij[net.edges].min(axis=1) >= 2) & (ij[net.edges].max(axis=1) <= nx - 2), axis=1)
    for w in ((-1.0) ** (ij[:, 0] + ij[:, 1]), (-1.0) ** ij[:, 0]):
        u = np.zeros(net.ndof)
        u[2::3] = w
        kappa = net.strains(u)[1]
        assert np.abs(kappa[inner]).max() <= EXACT * np.abs(kappa).max()
    u[2::3] = np.sin(np.pi * V[:, 0]) * np.sin(np.pi * V[:, 1])
    kappa = net.strains(u)[1]
    assert np.abs(kappa[inner]).min() > 0 and np.abs(kappa[inner]).max() > 1.0


def _strip(nx, length=1.0, width=0.1):
    """Strip of nx x 1 cells with alternating diagonals, plus one clamped ghost cell at x < 0."""
    dx = length / nx
    V, F = rectangle_mesh(length + dx, width, nx + 1, 1, "alternate")
    V[:, 0] -= dx
    return V, F, dx


def test_uniform_curvature_is_exact_on_the_strip():
    """w = -k x^2 / 2 bends every interior edge by its normal curvature k cos^2(theta) (1e-12):
    alternating diagonals give every vertex equal weights of its two cells, so the vertex normal
    slope is the mean of the cells' slopes; this is the reference EI of the cantilever tests."""
    V, F, dx = _strip(10)
    net = BeamStiffness(V, F, E)
    k = 0.7
    u = np.zeros(net.ndof)
    u[2::3] = -0.5 * k * V[:, 0] ** 2
    _, kappa = net.strains(u)
    a, b = V[net.edges[:, 0]], V[net.edges[:, 1]]
    cos2 = (b[:, 0] - a[:, 0]) ** 2 / np.sum((b - a) ** 2, axis=1)
    inner = (np.minimum(a[:, 0], b[:, 0]) > 0.5 * dx - dx) & (np.maximum(a[:, 0], b[:, 0]) < 1.0 - 0.5 * dx)
    assert np.abs(kappa[inner] - k * cos2[inner]).max() <= EXACT * k


def _cantilever(nx, load, section="rectangle"):
    """Strip cantilever (L = 1 m, b = 0.1 m), clamped by fixing the vertices at x <= 0, under a
    1 N tip force (``load="tip"``) or a couple of +-1/2 N per vertex on the last two columns."""
    V, F, dx = _strip(nx)
    net = BeamStiffness(V, F, E, section=section)
    w, h = np.full(net.n_edges, W0), np.full(net.n_edges, H0)
    fixed = np.flatnonzero(V[:, 0] < 1e-9)
    free = np.setdiff1d(np.arange(net.ndof), (3 * fixed[:, None] + np.arange(3)).ravel())
    tip = np.flatnonzero(np.abs(V[:, 0] - 1.0) < 1e-9)
    f = np.zeros(net.ndof)
    f[3 * tip + 2] = 0.5
    if load == "couple":
        f[3 * np.flatnonzero(np.abs(V[:, 0] - (1.0 - dx)) < 1e-9) + 2] = -0.5
    u = np.zeros(net.ndof)
    u[free] = solve(net.update(w, h)[free][:, free], f[free], kind="direct")[0]
    # bending stiffness of the strip: two chords + the diagonals at their normal curvature
    # k cos^2, energy E I l cos^4 k^2 / 2 per diagonal and dx: EI = E I (2 + cos^3)
    cos = dx / np.hypot(dx, 0.1)
    I_block = section_properties(W0, H0)[1]
    return V, net, u, h, tip, dx, E * I_block * (2 + cos**3), I_block


def test_cantilever_converges_to_euler_bernoulli():
    """Tip deflection vs P L^3 / (3 EI): first order in dx (the displacement-only clamp fixes the
    vertices at x <= 0, but the normal at x = 0 still averages the ghost and the first cell).
    Measured relative errors +7.7 %, +3.8 %, +1.9 % at nx = 40, 80, 160 (+32 % at nx = 10);
    Richardson extrapolation of nx = 80, 160 is within 0.1 %."""
    errors = []
    for nx in (40, 80, 160):
        _, _, u, _, tip, _, EI, _ = _cantilever(nx, "tip")
        errors.append(u[3 * tip + 2].mean() / (1.0 / (3 * EI)) - 1.0)
    errors = np.array(errors)
    assert np.all(errors > 0) and errors[-1] < 0.02
    assert np.all(np.abs(errors[:-1] / errors[1:] - 2.0) < 0.1)        # first order
    assert abs(2 * errors[-1] - errors[-2]) < 1e-3


def test_pure_bending_stress_is_Mc_over_I():
    """Eq. 6 under a uniform moment M = P dx: the chords carry M_c = M / (2 + cos^3) each (their
    share of EI), and their extreme-fibre stress is M_c c / I with c = h / 2. Mean of the four
    chord blocks of the two mid-span cells (their stresses alternate by about +-1 % cell to cell, the
    odd-even near-mechanism of the module docstring, which the mean cancels): measured 6e-6
    relative, asserted 1e-4. The ``"paper"`` section (I = w h^3 / 6,
    fibre at z = h) gives the same stresses and half the deflection (1e-9)."""
    V, net, u, h, _, dx, EI, I_block = _cantilever(40, "couple")
    M_chord = dx * E * I_block / EI
    a, b = V[net.edges[:, 0]], V[net.edges[:, 1]]
    mid = (np.abs(a[:, 1] - b[:, 1]) < 1e-12) & (np.abs(0.5 * (a[:, 0] + b[:, 0]) - 0.5) < 0.51 * dx)
    assert mid.sum() == 4
    sigma = net.max_block_stress(u, h)
    assert abs(sigma[mid].mean() / (M_chord * (H0 / 2) / I_block) - 1.0) < 1e-4
    _, net_p, u_p, _, _, _, _, _ = _cantilever(40, "couple", section="paper")
    assert np.abs(net_p.max_block_stress(u_p, h) - sigma).max() <= 1e-9 * sigma.max()
    assert np.abs(u_p - 0.5 * u).max() <= 1e-9 * np.abs(u).max()


def test_update_equals_fresh_assembly():
    """update(w, h) on the fixed pattern == D^mT diag(E l A) D^m + D^bT diag(E l I) D^b built
    from scratch, for edges, blocks and with a base matrix (1e-12)."""
    V, F = _curved_mesh()
    rng = np.random.default_rng(3)
    net = BeamStiffness(V, F, E)
    _, Dm, Db = beam_strain_operators(V, F)
    lengths = np.linalg.norm(V[net.edges[:, 1]] - V[net.edges[:, 0]], axis=1)

    def fresh(A, I):
        return (Dm.T @ sp.diags(E * lengths * A) @ Dm + Db.T @ sp.diags(E * lengths * I) @ Db).tocsr()

    for _ in range(2):
        w, h = rng.uniform(1e-3, 2e-2, (2, net.n_edges))
        K = net.update(w, h)
        ref = fresh(w * h, w * h**3 / 12)
        assert abs(K - ref).max() <= EXACT * abs(ref).max()
    wb, hb = rng.uniform(1e-3, 2e-2, (2, net.n_blocks))
    Kb = net.update(wb, hb, blocks=True)
    A = np.bincount(net.block_edge, wb * hb, net.n_edges)
    I = np.bincount(net.block_edge, wb * hb**3 / 12, net.n_edges)
    ref = fresh(A, I)
    assert abs(Kb - ref).max() <= EXACT * abs(ref).max()
    base = sp.random(net.ndof, net.ndof, density=0.02, random_state=4, format="csr")
    base = (base + base.T) * abs(ref).max()
    with_base = BeamStiffness(V, F, E, base=base).update(wb, hb, blocks=True)
    assert abs(with_base - (ref + base)).max() <= EXACT * abs(ref + base).max()


@pytest.mark.parametrize("section", ["rectangle", "paper"])
def test_block_forces_match_local_step_constraint(section):
    """Eq. 15 forces and the eq. 6 stress obey eq. 16/17's ``sigma = g^m / (w h) + 6 g^b / (w h^2)``
    in both section conventions (1e-12); g^m = |N|, g^b = |M|."""
    V, F = _curved_mesh()
    rng = np.random.default_rng(5)
    net = BeamStiffness(V, F, E, section=section)
    u = 1e-3 * rng.standard_normal(net.ndof)
    w, h = rng.uniform(1e-3, 2e-2, (2, net.n_blocks))
    g_m, g_b = net.block_forces(u, w, h, blocks=True)
    sigma = net.max_block_stress(u, h, blocks=True)
    assert np.abs(sigma - (g_m / (w * h) + 6 * g_b / (w * h**2))).max() <= EXACT * sigma.max()
    top, bottom = net.block_stresses(u, h, blocks=True)
    assert np.allclose(np.maximum(np.abs(top), np.abs(bottom)), sigma, rtol=EXACT, atol=0)
    eps_m, kappa = net.strains(u)
    A, I = section_properties(w, h, section)
    g = block_forces(eps_m[net.block_edge], kappa[net.block_edge], w, h, E, section)
    assert np.allclose(g[0], E * A * np.abs(eps_m[net.block_edge]), rtol=EXACT, atol=0)
    assert np.allclose(g[1], E * I * np.abs(kappa[net.block_edge]), rtol=EXACT, atol=0)
    assert np.allclose(max_block_stress(eps_m, kappa, np.full(net.n_edges, 0.01), E, section),
                       net.max_block_stress(u, np.full(net.n_edges, 0.01)), rtol=EXACT, atol=0)


def test_compliance_gradient_matches_finite_differences():
    """dC/dw, dC/dh per block vs central differences of C = f.u on a supported patch (1e-6)."""
    V, F = _curved_mesh()
    net = BeamStiffness(V, F, E)
    rng = np.random.default_rng(6)
    w, h = rng.uniform(5e-3, 2e-2, (2, net.n_blocks))
    fixed = np.flatnonzero(V[:, 1] < 1e-6 + V[:, 1].min() + 0.05)
    free = np.setdiff1d(np.arange(net.ndof), (3 * fixed[:, None] + np.arange(3)).ravel())
    f = np.zeros(net.ndof)
    f[2::3] = -1.0

    def compliance(w, h):
        u = np.zeros(net.ndof)
        u[free] = solve(net.update(w, h, blocks=True)[free][:, free], f[free], kind="direct")[0]
        return f @ u, u

    _, u = compliance(w, h)
    dw, dh = net.compliance_gradient(u, w, h, blocks=True)
    for k in rng.choice(net.n_blocks, 4, replace=False):
        for x, grad in ((w, dw), (h, dh)):
            step = 1e-4 * x[k]
            xp, xm = x.copy(), x.copy()
            xp[k] += step
            xm[k] -= step
            args_p = (xp, h) if x is w else (w, xp)
            args_m = (xm, h) if x is w else (w, xm)
            fd = (compliance(*args_p)[0] - compliance(*args_m)[0]) / (2 * step)
            assert abs(fd - grad[k]) <= 1e-6 * np.abs(grad).max()


def test_bad_input_is_reported():
    V, F = rectangle_mesh(1.0, 1.0, 2, 2)
    F_bad = F.copy()
    F_bad[1::2] = F_bad[1::2, ::-1]        # every second face flipped: normals cancel somewhere
    with pytest.raises(InputError, match="orient"):
        beam_strain_operators(V, F_bad)
    net = BeamStiffness(V, F, E)
    with pytest.raises(InputError, match="shape"):
        net.update(np.ones(3), np.ones(3))
    with pytest.raises(InputError, match=">= 0"):
        net.update(-np.ones(net.n_edges), np.ones(net.n_edges))
    with pytest.raises(InputError, match="section"):
        BeamStiffness(V, F, E, section="square")
