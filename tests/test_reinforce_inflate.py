"""Inflation of optimized blocks into one printable solid (paper 001 §7.1, Fig. 14) and the edge
lines the coherence post-processing walks along.

Reference: on a regular grid of square cells with one width ``w`` and height ``h`` for every
block, each side of a grid line is one box-shaped tube, so that a line is ``2w`` wide inside and
``w + s`` along the boundary (where only the inner side has a cell; a one-sided tube reaches the
seam step ``s`` across its line), of height ``h`` rounded up to a multiple of ``s``, and the union's
volume is exact by inclusion-exclusion:
``h [sum_lines width L - sum_crossings overlap]`` with overlaps ``(2w)^2`` inside, ``2w x w`` where
an inner line meets the boundary and ``w^2`` at the corners.
"""

from __future__ import annotations

import numpy as np
import pytest

from stressform.geometry.intersect import is_watertight, self_intersections
from stressform.geometry.topology import signed_volume
from stressform.methods.reinforce.cell_mesh import triangulate_cells
from stressform.methods.reinforce import inflate as inflate_module
from stressform.methods.reinforce.inflate import block_continuations, inflate, seam_step, stream_solids

NX, NY, H = 6, 4, 10.0


def _quad_cells(V, nx, ny):
    """The nx x ny quad cells of a grid of (nx + 1) x (ny + 1) vertices (vertex i (ny + 1) + j),
    split into sub-cells (``triangulate_cells``)."""
    i, j = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij"))
    idx = lambda a, b: a * (ny + 1) + b  # noqa: E731
    cells = np.stack([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)], axis=1)
    return triangulate_cells(V, np.arange(len(cells) + 1) * 4, cells.ravel())


def _grid():
    xs, ys = np.meshgrid(np.arange(NX + 1) * H, np.arange(NY + 1) * H, indexing="ij")
    V = np.c_[xs.ravel(), ys.ravel(), np.zeros(xs.size)]
    return V, _quad_cells(V, NX, NY)


def _cylinder_cells(radius, length, half_angle_deg, nx, ny, k):
    """A cylindrical panel's skin, k x k triangle pairs per cell (Vm, Fm), and its nx x ny quad
    cells (corners Vc, a subset of Vm) split into sub-cells."""
    from stressform.geometry.primitives import cylinder_patch_mesh

    Vm, Fm = cylinder_patch_mesh(radius, length, half_angle_deg, k * nx, k * ny)
    Vc, _ = cylinder_patch_mesh(radius, length, half_angle_deg, nx, ny)
    return Vm, Fm, Vc, _quad_cells(Vc, nx, ny)


def _on_grid(h, step):
    """A section height as the tubes print it: rounded up to a multiple of the seam step."""
    return float(np.ceil(h / step) * step)


def _welded_watertight(V, F) -> bool:
    """Whether the mesh is closed as a slicer reads its STL: float32 positions welded by position
    (trimesh, process=True), every edge in two faces."""
    import trimesh

    return trimesh.Trimesh(np.asarray(V, np.float32).astype(np.float64), F, process=True).is_watertight


def test_uniform_grid_union_volume_is_exact_and_watertight():
    V, cm = _grid()
    w, h = 0.7, 3.0
    widths = np.where(cm.diagonal, 0.0, w)
    heights = np.full(widths.shape, h)
    inf = inflate(V, cm.triangles, cm.diagonal, widths, heights)
    # one tube per side of every grid line: two on inner lines, one on the boundary's
    assert inf.streams == 2 * ((NX - 1) + (NY - 1)) + 4
    assert is_watertight(inf.faces)
    assert len(self_intersections(inf.vertices, inf.faces)) == 0
    s = seam_step(V)
    lines = 2 * w * ((NX - 1) * NY * H + (NY - 1) * NX * H) + (w + s) * 2 * (NX * H + NY * H)
    overlaps = 4 * w * w * (NX - 1) * (NY - 1) + 2 * w * w * 2 * ((NX - 1) + (NY - 1)) + 4 * w * w
    assert signed_volume(inf.vertices, inf.faces) == pytest.approx(_on_grid(h, s) * (lines - overlaps), rel=1e-9)


def test_random_blocks_and_base_shell_give_one_closed_manifold():
    V, cm = _grid()
    rng = np.random.default_rng(3)
    widths = rng.uniform(0.2, 2.0, cm.triangles.shape) * (rng.random(cm.triangles.shape) > 0.2)
    heights = rng.uniform(1.0, 4.0, cm.triangles.shape)
    inf = inflate(V, cm.triangles, cm.diagonal, widths, heights, base=(V, cm.triangles, 0.5))
    assert is_watertight(inf.faces)
    assert len(self_intersections(inf.vertices, inf.faces)) == 0
    vol = signed_volume(inf.vertices, inf.faces)
    assert vol > NX * NY * H * H * 0.5                    # at least the base shell
    # each stream alone is closed and outward (positive volume)
    meshes, lengths, k, _ = stream_solids(V, cm.triangles, cm.diagonal, widths, heights)
    assert lengths.sum() == np.count_nonzero((widths > 0) & (heights > 0))   # each block in one tube
    assert k <= lengths.sum()                                                  # edges with material
    assert all(is_watertight(F) and signed_volume(P, F) > 0 for P, F in meshes)


def test_block_continuations_follow_the_grid_lines():
    V, cm = _grid()
    T = cm.triangles
    cont = block_continuations(V, T, cm.diagonal)
    a = T.ravel()
    b = np.roll(T, -1, axis=1).ravel()
    diag = cm.diagonal.ravel()
    d = V[b] - V[a]
    for blk in np.flatnonzero(~diag):
        prev, nxt = cont[blk]
        if nxt >= 0:                                       # next block starts where this one ends
            assert a[nxt] == b[blk]
            np.testing.assert_allclose(V[b[nxt]] - V[a[nxt]], d[blk], atol=1e-12)
        else:                                              # only at the boundary
            x, y = V[b[blk], :2]
            assert x in (0, NX * H) or y in (0, NY * H)
        if prev >= 0:
            assert b[prev] == a[blk]
    assert np.all(cont[diag] == -1)


def test_each_side_of_an_edge_keeps_its_own_width_and_height():
    """A tall narrow rib beside a wide thin wall: the union is the two blocks, not one tube of the
    summed width at the mean height (which would add (w1 + w2)(h1 + h2)/2 - w1 h1 - w2 h2 per length).

    Reference: the cross-section of the union is w1 h1 + w2 h2 plus the two overlaps across the
    centre line, where the lower tube's SIDE_OVERLAP strip sits inside the taller one's height
    (heights rounded up to the seam grid)."""
    from stressform.methods.reinforce.inflate import SIDE_OVERLAP

    V, cm = _grid()
    T = cm.triangles
    x0 = 3 * H
    a, b = T, np.roll(T, -1, axis=1)
    on_line = (V[a, 0] == x0) & (V[b, 0] == x0)
    west = (V[T, 0].mean(axis=1) < x0)[:, None] & on_line
    east = ~(V[T, 0].mean(axis=1) < x0)[:, None] & on_line
    w1, h1, w2, h2 = 0.4, 4.0, 4.5, 0.8
    widths = np.where(west, w1, np.where(east, w2, 0.0))
    heights = np.where(west, h1, np.where(east, h2, 0.0))
    inf = inflate(V, T, cm.diagonal, widths, heights)
    assert inf.streams == 2
    assert is_watertight(inf.faces)
    e1, e2 = SIDE_OVERLAP * w1, SIDE_OVERLAP * w2
    h1, h2 = _on_grid(h1, seam_step(V)), _on_grid(h2, seam_step(V))
    section = w1 * h1 + w2 * h2 + e2 * (max(h1, h2) - h1) + e1 * (max(h1, h2) - h2)
    assert signed_volume(inf.vertices, inf.faces) == pytest.approx(NY * H * section, rel=1e-9)


def test_walls_on_a_curved_shell_print_the_volume_the_model_holds():
    """Wide blocks are thickness of the base shell, not flat tubes (inflate's walls).

    Reference: the model's own volume, base shell ``A t`` plus eq. 1 of the blocks (the printed
    heights are stacked on the shell). A wall of 0.3 mm on a 0.4 mm skin over cells of 20 degrees
    of a 25 mm cylinder (chords 8.7 mm, sagitta 0.38 mm): as flat tubes on the sub-cells (the
    former inflation) the part holds 1.20 times the model; as shell thickness 1.002 times.
    """
    from stressform.geometry.extrude import extrude_shell
    from stressform.geometry.topology import face_areas
    from stressform.methods.reinforce.cells import block_volume, triangle_heights

    Vm, Fm, Vc, cm = _cylinder_cells(25.0, 40.0, 60.0, 3, 5, 16)
    T = cm.triangles
    lengths = np.linalg.norm(Vc[np.roll(T, -1, axis=1)] - Vc[T], axis=2)
    _, a = triangle_heights(lengths)
    t, h = 0.4, 0.3
    widths = a / 3.0                                               # sum y = 1: filled cells
    heights = np.full(T.shape, h)
    model = face_areas(Vm, Fm).sum() * t + block_volume(lengths, widths, heights).sum()
    inf = inflate(Vc, T, cm.diagonal, widths, heights + t, base=(Vm, Fm, t))
    assert inf.walls == T.size and inf.streams == 0
    assert is_watertight(inf.faces)
    assert signed_volume(inf.vertices, inf.faces) == pytest.approx(model, rel=0.02)
    # the same blocks as tubes on the flat sub-cells, with the plain skin
    meshes, *_ = stream_solids(Vc, T, cm.diagonal, widths, heights + t, min_height=t)
    Vb, Fb, _ = extrude_shell(Vm, Fm, t)
    from stressform.geometry.booleans import union_meshes
    Vt, Ft = union_meshes(meshes + [(Vb, Fb)])
    assert signed_volume(Vt, Ft) > 1.1 * model


def test_the_solid_check_reaches_the_inner_faces_of_ribs_on_chords_of_a_curved_skin():
    """``sampling_reach``: a rib's tube is centred on its sub-cell chord, which stands off a curved
    skin by the sagitta, so rays along the skin's normals must reach past half the rib's height.

    Reference (analytic): on a 25 mm cylinder with cells of 30 degrees, a chord's midpoint lies
    ``R (1 - cos 15 deg)`` = 0.852 mm inside the cylinder, and the tube of a hoop rib of height
    ``h`` is ``h`` thick along the radius through that midpoint. A reach of 0.6 h (the former
    one) misses the inner face there; ``sampling_reach`` finds the full height.
    """
    from stressform.geometry.topology import boundary_edges
    from stressform.methods.reinforce.inflate import chord_standoff, sampling_reach
    from stressform.verification import height_field_sheets

    R = 25.0
    Vm, Fm, Vc, cm = _cylinder_cells(R, 60.0, 60.0, 2, 3, 16)
    T = cm.triangles
    sagitta = R * (1.0 - np.cos(np.deg2rad(15.0)))
    standoff = chord_standoff(Vc, T, Vm, Fm, band=5.0)
    # the skin has a vertex on the cylinder above each chord's midpoint; its facets, 16 per cell,
    # come a little nearer than that vertex
    assert standoff == pytest.approx(sagitta, rel=1e-3) and standoff <= sagitta
    t, h = 0.4, 4.0
    E = np.sort(np.stack([T, np.roll(T, -1, axis=1)], axis=2), axis=2)       # (m, 3, 2) sides
    hoop = np.abs(Vc[E[..., 0], 1] - Vc[E[..., 1], 1]) < 1e-9                 # along the arc
    widths = np.where(hoop, 1.0, 0.0)                                         # 1 mm ribs
    inf = inflate(Vc, T, cm.diagonal, widths, np.full(T.shape, h + t), base=(Vm, Fm, t))
    assert is_watertight(inf.faces)
    # sample the skin's own vertices under the middle of the inner hoop chords (15 and 45 degrees
    # from the crown, y = 20 and 40): their normals are radial, through the chords' midpoints
    ang = np.rad2deg(np.arctan2(Vm[:, 0], Vm[:, 2]))
    under = (np.min(np.abs(ang[:, None] - [15.0, 45.0]), axis=1) < 1e-6) & (
        np.min(np.abs(Vm[:, 1, None] - [20.0, 40.0]), axis=1) < 1e-6)
    assert under.sum() == 4
    reach = sampling_reach(Vc, T, Vm, Fm, h + t)
    top, bottom, inside = height_field_sheets(inf.vertices, inf.faces, Vm, Fm, reach)
    rim = np.zeros(len(Vm), bool)
    rim[boundary_edges(Fm).ravel()] = True         # rays there run along the part's side walls
    assert inside[~rim].all()
    # a tube lofted between its end sections (normals 30 degrees apart) is h cos 15 deg to h thick there
    thick = np.linalg.norm(top - bottom, axis=1)[under]
    assert np.all((thick > 0.96 * (h + t)) & (thick < (1 + 1e-9) * (h + t)))
    _, _, inside_short = height_field_sheets(inf.vertices, inf.faces, Vm, Fm, 0.6 * (h + t))
    assert not inside_short[under].any()


@pytest.mark.parametrize("case", ["two sides 1e-9 apart", "one-sided ribs on a cylinder"])
def test_tubes_that_nearly_meet_print_watertight(case, monkeypatch):
    """Issue 23: faces of different tubes a few nanometres apart come out of the union as distinct
    vertices that close, and a slicer's weld by position finds edges of four faces there. The
    shelf's mirror-symmetric middle rib had the two sides' heights 2e-9 mm apart; pipe-straight's
    one-sided ribs all had their inner faces through the vertices' normal lines. Reference: the
    same blocks without the seam step (SEAM_RTOL = 0: the former tubes) are closed as the union
    made them but not once welded; with the step they are both."""
    if case == "two sides 1e-9 apart":
        V, cm = _grid()
        T = cm.triangles
        centre = V[T].mean(axis=1)
        widths = np.where(cm.diagonal, 0.0, 0.6)
        # mirror-symmetric about y = 20 but for 1e-9 mm: both sides of that line all but level
        heights = (3.0 + 0.5 * np.sin(centre[:, :1] / 7.0) + 1e-9 * (centre[:, 1:2] > 20)) * np.ones((1, 3))
        base = (V, T, 1.0)
    else:
        Vb, Fb, V, cm = _cylinder_cells(40.0, 150.0, 180.0, 8, 10, 1)
        T = cm.triangles
        rng = np.random.default_rng(2)
        widths = rng.uniform(0.3, 0.8, T.shape) * (rng.random(T.shape) < 0.35)   # mostly one-sided
        heights = np.full(T.shape, _on_grid(4.4, seam_step(V)))                  # on the grid already
        base = (Vb, Fb, 0.4)
    inf = inflate(V, T, cm.diagonal, widths, heights, base=base)
    assert is_watertight(inf.faces) and _welded_watertight(inf.vertices, inf.faces)
    monkeypatch.setattr(inflate_module, "SEAM_RTOL", 0.0)
    former = inflate(V, T, cm.diagonal, widths, heights, base=base)
    assert is_watertight(former.faces) and not _welded_watertight(former.vertices, former.faces)
