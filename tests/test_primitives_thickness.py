"""The shell meshes and example problems of paper 003's thickness optimization (bracelet, table,
bunny ear): the generated mid-surfaces are clean single manifolds of the paper's sizes, the shipped
meshes are what scripts/make_example_meshes.py writes, and the problems solve in equilibrium."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import shared_mesh
from stressform.analysis import analyze
from stressform.examples import EXAMPLES_DIR
from stressform.geometry.mesh_io import read_mesh
from stressform.geometry.primitives import bracelet_mesh, table_mesh
from stressform.geometry.repair import orient_consistently
from stressform.geometry.topology import (_repeated_half_edges, boundary_edges, boundary_loops,
                                          connected_components_faces, face_areas, face_normals,
                                          non_manifold_edges, non_manifold_vertices)
from stressform.problem import load_problem, tomllib
from stressform.verdict import stress_limit

BRACELET_SIZE = (123.0, 43.0, 116.0)   # paper 003, Table 2 (x, y = band axis, z)
TABLE_SIZE = (136.0, 88.0, 42.0)       # paper 003, Table 2 (top 136 x 88, height 42)


def assert_clean_surface(V, F):
    """One connected, manifold, consistently oriented open surface without degenerate faces."""
    assert len(non_manifold_edges(F)) == 0
    assert len(non_manifold_vertices(F, len(V))) == 0
    assert len(_repeated_half_edges(F)) == 0          # neighbours traverse shared edges oppositely
    assert not orient_consistently(F, V)[1].any()
    assert len(np.unique(connected_components_faces(F))) == 1
    assert face_areas(V, F).min() > 1e-3 * face_areas(V, F).mean()
    assert len(np.unique(F)) == len(V)                # no unused vertices


def assert_size(V, target, rel=0.02):
    extent = V.max(axis=0) - V.min(axis=0)
    np.testing.assert_allclose(extent, target, rtol=rel)


# ----------------------------------------------------------------------------------------------
# bracelet_mesh
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("n_around, n_across", [(159, 20), (60, 8)])
def test_bracelet_mesh_is_a_clean_band_of_the_paper_size(n_around, n_across):
    V, F = bracelet_mesh(n_around, n_across)
    assert_clean_surface(V, F)
    assert len(F) == 2 * n_around * n_across
    assert len(boundary_loops(F)) == 1                # a C-shaped band is a disk
    assert_size(V, BRACELET_SIZE)
    # outward normals: away from the band's axis (y)
    N = face_normals(V, F)
    radial = V[F].mean(axis=1) * [1.0, 0.0, 1.0]
    assert np.all(np.einsum("ij,ij->i", N, radial) > 0)


def test_bracelet_mesh_default_matches_paper_triangle_count():
    V, F = bracelet_mesh()
    assert len(F) == 6360                             # paper 003, Table 3
    # the gap: free end edges at z = +-14 (28 mm apart) on the +x side
    ends = V[np.abs(np.abs(V[:, 2]) - 14.0) < 1e-9]
    assert len(ends) == 2 * 21 and np.all(ends[:, 0] > 55.0)


# ----------------------------------------------------------------------------------------------
# table_mesh
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("n", [24, 48])
def test_table_mesh_is_one_clean_surface_of_the_paper_size(n):
    V, F = table_mesh(n)
    assert_clean_surface(V, F)
    assert len(boundary_loops(F)) == 1                # the panels' bottom edges and cut-outs
    assert_size(V, TABLE_SIZE)
    N = face_normals(V, F)
    c = V[F].mean(axis=1)
    top = np.isclose(c[:, 2], 42.0)
    assert np.all(N[top, 2] > 1 - 1e-12)              # up on the top
    assert np.all(np.abs(N[~top, 2]) < 1e-12)        # vertical panels ...
    out = np.einsum("ij,ij->i", N[~top, :2], c[~top, :2] - [68.0, 44.0])
    assert np.all(out > 0)                            # ... facing outward


def test_table_mesh_triangle_counts():
    assert abs(len(table_mesh(48)[1]) - 12768) < 0.05 * 12768   # paper 003, Table 3: 12,768
    n_shipped = len(table_mesh(24)[1])
    assert 2500 <= n_shipped <= 4000
    counts = [len(table_mesh(n)[1]) for n in (16, 32, 64)]
    assert counts[0] < counts[1] < counts[2]
    assert counts[2] / counts[1] == pytest.approx(4.0, rel=0.15)   # ~ n**2


def test_table_leg_bottoms_are_at_z0():
    V, F = table_mesh(24)
    assert V[:, 2].min() == 0.0
    bottom = V[:, 2] == 0.0
    # every z = 0 vertex is on the free boundary, within a leg width (14) of a corner in plan
    assert set(np.flatnonzero(bottom)) <= set(boundary_edges(F).ravel())
    P = V[bottom, :2]
    dx = np.minimum(P[:, 0], 136.0 - P[:, 0])
    dy = np.minimum(P[:, 1], 88.0 - P[:, 1])
    assert np.all(np.minimum(dx, dy) < 1e-9) and np.all(np.maximum(dx, dy) <= 14.0 + 1e-9)
    # the eight leg strips' bottom edges: total length 8 x 14 mm
    E = boundary_edges(F)
    on_floor = bottom[E].all(axis=1)
    length = np.linalg.norm(V[E[on_floor, 0]] - V[E[on_floor, 1]], axis=1).sum()
    assert length == pytest.approx(8 * 14.0, rel=1e-12)


# ----------------------------------------------------------------------------------------------
# Shipped meshes and example problems
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name, make", [("bracelet", lambda: bracelet_mesh(159, 20)),
                                        ("table", lambda: table_mesh(24))])
def test_shipped_mesh_is_the_generated_one(name, make):
    """src/stressform/examples/NAME.obj is what scripts/make_example_meshes.py writes."""
    V, F = make()
    mesh = read_mesh(EXAMPLES_DIR / f"{name}.obj")
    assert np.array_equal(mesh.faces, F)
    np.testing.assert_allclose(mesh.vertices, V, rtol=0, atol=1e-7)


def check_solved(name, lo, hi):
    """Solve example ``name``; reactions balance the loads; max von Mises in [lo, hi] x the method's
    limit, which keeps a safety factor of at least 1.5 on the yield strength (issue 22 item 5)."""
    problem = load_problem(EXAMPLES_DIR / f"{name}.toml")
    assert problem.kind == "shell"
    assert problem.optimize["method"] == "thickness"
    limit, _ = stress_limit(problem)
    assert limit <= problem.material.yield_strength / 1.5
    a = analyze(problem)
    f = a.f.reshape(-1, a.model.dofs_per_node)[:, :3]
    total = sum(a.reactions.values()) + f.sum(axis=0)
    scale = np.abs(f).sum()
    assert np.all(np.abs(total) <= 1e-8 * scale), (total, scale)
    vm = a.metrics["max_von_mises"]
    assert lo * limit <= vm <= hi * limit
    return problem, a


def test_bracelet_example_solves():
    # 0.052 N per end: at 2 mm the band is at ~0.19 x the limit (1.26 MPa; the optimizer thins it)
    problem, a = check_solved("bracelet", 0.1, 0.5)
    assert problem.material.yield_strength == 31.5e6 and problem.thickness == 2.0
    # equal and opposite pinch: the clamp carries (almost) nothing, the ends move towards each other
    assert np.all(np.abs(a.reactions["back"]) < 1e-6)
    # (symmetric about z = 0 up to the triangulation's diagonals)
    dz = [a.probes[name]["displacement"][2] for name in ("upper-end", "lower-end")]
    assert dz[0] < 0 < dz[1] and dz[0] == pytest.approx(-dz[1], rel=1e-3)


def test_table_example_solves():
    problem, a = check_solved("table", 0.2, 1.0)
    assert problem.material.yield_strength == 31.5e6 and problem.thickness == 2.0
    assert a.reactions["floor"] == pytest.approx([0.0, 0.0, 200.0], abs=1e-6)


def test_bunny_example_resolves_and_solves():
    bunny = shared_mesh("stanford-bunny.obj")
    with open(EXAMPLES_DIR / "bunny-ear.toml", "rb") as fh:
        mesh = tomllib.load(fh)["geometry"]["mesh"]
    assert (EXAMPLES_DIR / mesh).resolve() == bunny.resolve()
    problem, a = check_solved("bunny-ear", 0.1, 1.0)
    assert problem.material.yield_strength == 42e6
    assert a.reactions["base"] == pytest.approx([0.0, 0.0, 34.0], abs=1e-6)   # the example's 34 N (bunny-ear.toml)
    # the peak is at the loaded ear's root, not at the clamp's edge
    P = a.model.points * 1e3
    c = P[a.model.elements].mean(axis=1)
    assert c[np.argmax(a.element_von_mises), 1] > 80.0
