"""Truss extraction from a volume parametrization (paper 004 §4.4, stressform.param.truss_extract).

References: for a linear map ``phi = rho * x + c`` on the unit cube the truss is the regular
lattice, whose node and member counts have the closed form of :func:`_lattice_counts` (derived
below, to the integer); for smooth non-linear maps the properties of paper 004 eqs. 12-13 are
checked node by node against an independent evaluation of ``phi`` at the node positions (point
location in the structured cube mesh, barycentric interpolation).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from stressform.errors import InputError
from stressform.geometry.primitives import box_tet_mesh
from stressform.param.truss_extract import (
    FAMILY_BOUNDARY,
    NODE_BOUNDARY,
    NODE_FEATURE,
    NODE_INTERIOR,
    _perturb,
    extract_truss,
)

DIV = 8                                    # cube mesh: DIV^3 cells of 6 tets (3072 tets)


@pytest.fixture(scope="module")
def cube():
    return box_tet_mesh((1.0, 1.0, 1.0), (DIV, DIV, DIV))


def _lattice_counts(K):
    """Nodes and members of the straightened lattice truss of ``phi = rho x + c`` on the unit cube
    with ``K_i`` integers of ``phi_i`` strictly inside the cube.

    Nodes: ``K1 K2 K3`` interior lattice nodes, ``2 (K1 K2 + K2 K3 + K1 K3)`` curve ends on the six
    faces, ``4 (K1 + K2 + K3)`` crossings of the iso-planes with the twelve cube edges, 8 corners.
    Members: each of the ``K_i K_j`` interior curves along ``x_m`` has ``K_m + 1`` members; on a face
    normal to ``x_m`` the lines ``phi_i = k`` carry ``K_j + 1`` members each (and symmetrically);
    each cube edge along ``x_i`` is cut into ``K_i + 1`` members.
    """
    K1, K2, K3 = (int(k) for k in K)
    nodes = K1 * K2 * K3 + 2 * (K1 * K2 + K2 * K3 + K1 * K3) + 4 * (K1 + K2 + K3) + 8
    interior = K1 * K2 * (K3 + 1) + K1 * K3 * (K2 + 1) + K2 * K3 * (K1 + 1)
    surface = 2 * sum(Ki * (Kj + 1) + Kj * (Ki + 1) for Ki, Kj in ((K1, K2), (K2, K3), (K1, K3)))
    feature = 4 * (K1 + K2 + K3 + 3)
    return nodes, interior + surface + feature


def _phi_at(points, tets, phi, x):
    """Independent evaluation of the piecewise-linear ``phi`` at ``x (k, 3)`` in the cube mesh:
    the grid cell by floor, then the best of its six Kuhn tets by barycentric coordinates."""
    ncell = DIV ** 3
    ijk = np.clip(np.floor(x * DIV).astype(np.int64), 0, DIV - 1)
    cell = (ijk[:, 0] * DIV + ijk[:, 1]) * DIV + ijk[:, 2]
    cand = cell[:, None] + ncell * np.arange(6)[None, :]           # box_tet_mesh stacks the paths
    X = points[tets[cand]]                                          # (k, 6, 4, 3)
    D = np.transpose(X[:, :, 1:] - X[:, :, :1], (0, 1, 3, 2))
    w = np.linalg.solve(D, (x[:, None, :] - X[:, :, 0])[..., None])[..., 0]
    bary = np.concatenate([1 - w.sum(axis=2, keepdims=True), w], axis=2)
    best = np.argmax(bary.min(axis=2), axis=1)
    b = bary[np.arange(len(x)), best]
    assert b.min() > -1e-9, "a node lies outside the mesh"
    return np.einsum("kc,kcd->kd", b, phi[tets[cand[np.arange(len(x)), best]]])


def _smooth_phi(points, seed, rho=3.2, amplitude=0.03):
    """``rho R (x + a s(x)) + c``: random rotation R, offset c and smooth sine field s with
    ``|grad (a s)| <= 2 pi * 1.5 * a < 0.3``, so the Jacobian stays positive definite."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    omega = rng.uniform(-1.5, 1.5, size=(3, 3)) / np.sqrt(3)
    theta = rng.uniform(0, 2 * np.pi, size=3)
    s = np.sin(2 * np.pi * points @ omega.T + theta)
    return rho * (points + amplitude * s) @ q.T + rng.uniform(0, 1, size=3)


def _check_graph_hygiene(g, diag):
    e = g.edges
    assert np.all(e[:, 0] != e[:, 1]), "self loop"
    key = np.sort(e, axis=1)
    assert len(np.unique(key, axis=0)) == len(e), "duplicate member"
    from scipy.spatial import cKDTree
    pairs = cKDTree(g.nodes).query_pairs(1e-9 * diag)
    assert len(pairs) == 0, "duplicate nodes"
    # every curve ends on the skin and every surface line closes: no dangling or isolated node
    assert np.all(np.bincount(e.ravel(), minlength=len(g.nodes)) >= 2), "dangling node"


def _chains(g):
    """Interior chains: maximal paths of interior members through non-lattice interior nodes.
    Returns a list of (terminal node ids (2,), member ids, inner node ids)."""
    fam = g.edge_family
    ie = np.flatnonzero(fam < FAMILY_BOUNDARY)
    through = (g.node_kind == NODE_INTERIOR) & ~g.node_is_lattice
    n = len(g.nodes)
    # split every terminal end into its own vertex so each component is one path
    ends = g.edges[ie].copy()
    term = ~through[ends]
    ids = ends.copy()
    ids[term] = n + np.arange(np.count_nonzero(term))
    tot = n + np.count_nonzero(term)
    a = coo_matrix((np.ones(len(ie)), (ids[:, 0], ids[:, 1])), shape=(tot, tot))
    _, comp = connected_components(a, directed=False)
    ecomp = comp[ids[:, 0]]
    out = []
    for c in np.unique(ecomp):
        sel = ecomp == c
        terms = ends[sel][term[sel]]
        inner = np.unique(ends[sel][~term[sel]])
        out.append((terms, ie[sel], inner))
    return out


def test_linear_map_gives_the_regular_lattice(cube):
    """phi = rho x + c (generic rho, c): straightened truss = closed-form lattice, to the integer;
    lattice nodes at the analytic points (k - c) / rho."""
    points, tets = cube
    rho = np.array([3.3, 2.7, 4.1])
    c = np.array([0.37, 0.21, 0.55])
    g = extract_truss(points, tets, points * rho + c, straighten=True)
    K = np.floor(rho + c) - np.floor(c)
    nodes, members = _lattice_counts(K)
    assert (len(g.nodes), len(g.edges)) == (nodes, members)
    assert g.stats["bad_tet_curves"] == 0
    assert int(g.node_is_lattice.sum()) == int(np.prod(K))
    assert int(np.sum(g.node_kind == NODE_FEATURE)) == 4 * int(K.sum()) + 8
    lat = g.nodes[g.node_is_lattice]
    q = np.rint(lat * rho + c)
    np.testing.assert_allclose(lat, (q - c) / rho, atol=1e-12)       # analytic lattice points
    # straight members join lattice neighbours: phi differs by e_family (eq. 13)
    both = g.node_is_lattice[g.edges].all(axis=1)
    d = np.abs(np.rint(g.node_param[g.edges[both, 1]]) - np.rint(g.node_param[g.edges[both, 0]]))
    np.testing.assert_array_equal(d, np.eye(3)[g.edge_family[both]])
    _check_graph_hygiene(g, np.sqrt(3))


@pytest.mark.parametrize("rho, shift", [((4, 4, 4), 0.0), ((2, 4, 8), 0.0), ((4, 2, 3), 0.5)])
def test_commensurate_linear_map_is_robust(cube, rho, shift):
    """Lattice commensurate with the mesh: vertex values on integers (perturbed, paper Fig. 8),
    iso-curves through mesh edges and lattice points on mesh vertices (symbolic perturbation).
    The closed-form count must still hold: levels at the cube faces vanish (1-ring min / max
    rule), so K_i = rho_i - 1 integers for shift 0 and rho_i for shift 0.5."""
    points, tets = cube
    rho = np.array(rho, dtype=float)
    g = extract_truss(points, tets, points * rho + shift, straighten=True)
    K = rho - 1 if shift == 0 else rho
    assert (len(g.nodes), len(g.edges)) == _lattice_counts(K)
    assert g.stats["bad_tet_curves"] == 0
    _check_graph_hygiene(g, np.sqrt(3))


@pytest.mark.parametrize("seed", [0, 1])
def test_smooth_parametrization_properties(cube, seed):
    """Random smooth, rotated parametrization: eqs. 12-13 node by node (tolerance 1e-6 =
    the perturbation), clean topology, curves closed at the skin."""
    points, tets = cube
    phi = _smooth_phi(points, seed)
    g = extract_truss(points, tets, phi)
    diag = np.sqrt(3)
    assert g.stats["bad_tet_curves"] == 0
    assert g.stats["lattice_nodes"] > 20
    _check_graph_hygiene(g, diag)
    # node_param is phi at the node position (independent point location), up to round-off
    np.testing.assert_allclose(_phi_at(points, tets, phi, g.nodes), g.node_param, atol=1e-9)
    frac = np.abs(g.node_param - np.rint(g.node_param))
    # lattice nodes: all three coordinates integer (eq. 12); each on three curves: degree 6
    assert np.all(frac[g.node_is_lattice] < 1e-6)
    deg = np.bincount(g.edges.ravel(), minlength=len(g.nodes))
    assert np.all(deg[g.node_is_lattice] == 6)
    # boundary / feature nodes on the skin, interior nodes inside
    skin = np.minimum(g.nodes, 1 - g.nodes).min(axis=1)
    assert np.all(skin[g.node_kind != NODE_INTERIOR] < 1e-12)
    assert np.all(skin[g.node_kind == NODE_INTERIOR] > 0)
    # boundary nodes have at least one integer coordinate (surface curves / curve ends)
    assert np.all(frac[g.node_kind == NODE_BOUNDARY].min(axis=1) < 1e-6)
    # interior chains: one family, inner face points on the curve, lattice neighbours e_k apart
    n_lattice_pairs = 0
    for terms, members, inner in _chains(g):
        assert len(terms) == 2
        fam = np.unique(g.edge_family[members])
        assert len(fam) == 1
        k = int(fam[0])
        fixed = [c for c in range(3) if c != k]
        # inner face points and lattice ends lie on the curve (boundary ends may have been
        # contracted into a nearby feature crossing, within min_length)
        on_curve = np.concatenate([inner, terms[g.node_is_lattice[terms]]])
        if len(on_curve) == 0:
            continue
        ref = np.rint(g.node_param[on_curve[0], fixed])
        assert np.all(np.abs(g.node_param[np.ix_(on_curve, fixed)] - ref) < 1e-6)
        if g.node_is_lattice[terms].all():
            d = np.abs(np.rint(g.node_param[terms[1]]) - np.rint(g.node_param[terms[0]]))
            np.testing.assert_array_equal(d, np.eye(3)[k])
            n_lattice_pairs += 1
    assert n_lattice_pairs > 0


def test_simplification_keeps_components_and_lattice(cube):
    """Contraction (default min_length) and straightening only remove pass-through or
    near-duplicate nodes: same connected components and lattice nodes as the unsimplified graph."""
    points, tets = cube
    phi = _smooth_phi(points, 2)
    raw = extract_truss(points, tets, phi, min_length=0.0)
    simple = extract_truss(points, tets, phi)
    straight = extract_truss(points, tets, phi, straighten=True)

    def ncomp(g):
        n = len(g.nodes)
        a = coo_matrix((np.ones(len(g.edges)), (g.edges[:, 0], g.edges[:, 1])), shape=(n, n))
        return connected_components(a, directed=False)[0]

    assert ncomp(raw) == ncomp(simple) == ncomp(straight)
    assert simple.stats["min_length"] == pytest.approx(0.05 * raw.stats["mean_member_length_raw"])
    assert raw.stats["lattice_nodes"] == simple.stats["lattice_nodes"] == straight.stats["lattice_nodes"]
    assert len(straight.edges) < len(simple.edges) <= len(raw.edges)
    # straightened: no interior pass-through points left
    assert np.all((straight.node_kind != NODE_INTERIOR) | straight.node_is_lattice)
    _check_graph_hygiene(straight, np.sqrt(3))


def test_short_members_after_straightening_are_contracted(cube):
    """An iso-plane a hair inside a face (phi_0 = 1 at x = 0.01): its lattice nodes sit 0.01 from
    the face's curve ends and its members run 0.01 beside the face's (two tubes that would print as
    one). With min_member_length 0.05 the plane's nodes merge onto the face (the higher-rank end):
    exactly the closed-form lattice without that plane, no member under 0.05; without it, the
    closed-form lattice with it and 0.01-long members."""
    points, tets = cube
    rho = np.array([3.3, 2.7, 4.1])
    c = np.array([1.0 - 0.033, 0.21, 0.55])
    K = np.floor(rho + c) - np.floor(c)
    kept = extract_truss(points, tets, points * rho + c, straighten=True)
    merged = extract_truss(points, tets, points * rho + c, straighten=True, min_member_length=0.05)
    length = lambda g: np.linalg.norm(g.nodes[g.edges[:, 0]] - g.nodes[g.edges[:, 1]], axis=1)  # noqa: E731
    assert (len(kept.nodes), len(kept.edges)) == _lattice_counts(K)
    assert length(kept).min() == pytest.approx(0.01, abs=1e-9) and kept.stats["contracted_short"] == 0
    assert (len(merged.nodes), len(merged.edges)) == _lattice_counts(K - np.array([1, 0, 0]))
    assert length(merged).min() > 0.05 and merged.stats["contracted_short"] > 0
    _check_graph_hygiene(merged, np.sqrt(3))


def test_scale_invariance_and_features(cube):
    """Scaling the mesh by 1e3 changes nothing but positions; feature_angle_deg = 180 keeps no
    feature members (the cube's edges are 90 degrees)."""
    points, tets = cube
    phi = points * np.array([3.3, 2.7, 4.1]) + np.array([0.37, 0.21, 0.55])
    a = extract_truss(points, tets, phi, straighten=True)
    b = extract_truss(points * 1e3, tets, phi, straighten=True)
    assert (len(a.nodes), len(a.edges)) == (len(b.nodes), len(b.edges))
    np.testing.assert_allclose(np.sort(b.nodes, axis=0), 1e3 * np.sort(a.nodes, axis=0), atol=1e-9)
    c = extract_truss(points, tets, phi, feature_angle_deg=180.0)
    assert not np.any(c.node_kind == NODE_FEATURE)
    assert np.all(c.edge_family[(c.node_kind[c.edges] != NODE_INTERIOR).all(axis=1)] == FAMILY_BOUNDARY)


def test_perturbation_rule():
    """Values within eps of an integer go to distance eps on their side; exact integers to -eps,
    or +eps at a 1-ring minimum (paper 004 §4.4); phi moves by at most eps."""
    phi = np.array([[1.0, 0.3, 2.0000001],
                    [2.0, 0.5, 1.9999999],
                    [1.5, 0.7, 3.5]])
    edges = np.array([[0, 1], [1, 2], [0, 2]])
    out, moved = _perturb(phi, edges, 1e-6)
    assert moved == 4
    # vertex 0, coord 0: value 1 exact, neighbours 2 and 1.5 above -> minimum -> +eps
    assert out[0, 0] == pytest.approx(1 + 1e-6, abs=1e-15)
    # vertex 1, coord 0: value 2 exact, neighbour 1.5 below -> -eps
    assert out[1, 0] == pytest.approx(2 - 1e-6, abs=1e-15)
    assert out[0, 2] == pytest.approx(2 + 1e-6, abs=1e-15)
    assert out[1, 2] == pytest.approx(2 - 1e-6, abs=1e-15)
    assert np.all(np.abs(out - np.rint(out)) >= 1e-6 - 1e-15)
    assert np.abs(out - phi).max() <= 1e-6 + 1e-15


def test_bad_input(cube):
    points, tets = cube
    phi = points * 3.3
    with pytest.raises(InputError, match="phi must be"):
        extract_truss(points, tets, phi[:, :2])
    with pytest.raises(InputError, match="outside"):
        extract_truss(points, tets + len(points), phi)
    with pytest.raises(InputError, match="finite"):
        extract_truss(points, tets, np.where(phi > 1, np.nan, phi))
    with pytest.raises(InputError, match="not faces of the tets"):
        extract_truss(points, tets, phi, boundary_faces=np.array([[0, 1, 2]]))
    with pytest.raises(InputError, match="perturbation"):
        extract_truss(points, tets, phi, perturbation=0.0)


def test_unstructured_mesh_gives_the_same_lattice(cube):
    """Jittered mesh (every vertex moved along the cube's free directions, so the boundary stays
    the cube with straight edges): a linear map still gives the closed-form lattice, and passing
    the boundary faces explicitly changes nothing."""
    points, tets = cube
    rng = np.random.default_rng(7)
    free = (points > 1e-12) & (points < 1 - 1e-12)
    jittered = points + free * rng.uniform(-0.15, 0.15, size=points.shape) / DIV
    X = jittered[tets]
    vol = np.einsum("ij,ij->i", np.cross(X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]), X[:, 3] - X[:, 0])
    assert vol.min() > 0
    rho = np.array([2.6, 3.45, 3.9])
    c = np.array([0.62, 0.13, 0.48])
    phi = jittered * rho + c
    messages = []
    g = extract_truss(jittered, tets, phi, straighten=True, progress=messages.append)
    assert (len(g.nodes), len(g.edges)) == _lattice_counts(np.floor(rho + c) - np.floor(c))
    assert g.stats["bad_tet_curves"] == 0
    assert len(messages) >= 6
    from stressform.fem.tet import boundary_faces
    bf, _ = boundary_faces(tets)
    h = extract_truss(jittered, tets, phi, straighten=True, boundary_faces=bf[::-1])
    np.testing.assert_array_equal(h.edges, g.edges)
    np.testing.assert_array_equal(h.nodes, g.nodes)


def _arch(n_theta: int = 4):
    """Half ring r in [1, 1.5], theta in [0, pi], z in [0, 0.5] (tets of a box in (r, theta, z)
    mapped to Cartesian, orientation kept: the Jacobian is r > 0) and the polar parametrization
    with ``n_theta`` cells along the arch and 2 across and through: its family-0 iso-curves are
    arcs, whose chords on the inner face (r = 1) lie in the hole by 1 - cos(pi / (2 n_theta))."""
    P, T = box_tet_mesh((0.5, np.pi, 0.5), (4, 32, 4), origin=(1.0, 0.0, 0.0))
    r, th, z = P[:, 0], P[:, 1], P[:, 2]
    X = np.column_stack([r * np.cos(th), r * np.sin(th), z])
    phi = np.column_stack([th / (np.pi / n_theta), (r - 1.0) / 0.25, z / 0.25])
    return X, T, phi


def _outside_of_members(X, T, graph, samples=33):
    from stressform.fem.tet import boundary_faces
    from stressform.geometry.distance import TriangleGrid, outside_distance

    a, b = graph.nodes[graph.edges[:, 0]], graph.nodes[graph.edges[:, 1]]
    t = np.linspace(0.0, 1.0, samples)
    pts = (a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]).reshape(-1, 3)
    return outside_distance(X, T, TriangleGrid(X, boundary_faces(T)[0], 1.0), pts).max()


def test_members_follow_their_curve_where_a_chord_would_leave_a_concave_outline():
    """Issue 26 item 5 on an arch: straight members between the lattice and surface nodes of the
    inner face cut through the hole, by the sagitta 1 - cos(pi/8) = 0.0761 of a chord over a
    quarter of the half ring (reference: that closed form, 2% for the faceted mesh). With
    max_outside = 0.01 every member sample (33 per member) lies within 0.01 of the solid: the
    members that crossed the hole are split at the inner face and bend round it on its surface."""
    X, T, phi = _arch()
    straight = extract_truss(X, T, phi, straighten=True)
    assert _outside_of_members(X, T, straight) == pytest.approx(1.0 - np.cos(np.pi / 8), rel=0.02)
    inside = extract_truss(X, T, phi, straighten=True, max_outside=0.01)
    assert _outside_of_members(X, T, inside) <= 0.01
    assert inside.stats["split_inside"] > 0
    assert len(inside.edges) == len(straight.edges) + inside.stats["split_inside"]
    # a convex solid (the cube): its lattice is untouched
    P, Tc = box_tet_mesh((1.0, 1.0, 1.0), (4, 4, 4))
    g0 = extract_truss(P, Tc, 2.0 * P, straighten=True)
    g1 = extract_truss(P, Tc, 2.0 * P, straighten=True, max_outside=1e-6)
    assert g1.stats["split_inside"] == 0 and np.array_equal(g0.edges, g1.edges)
