"""Issue 23 class 6: the printed files hold the design's bodies only, and result.json's ``print``
block says what a slicer gets (bodies, watertightness, overhang beyond the printer's angle)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from conftest import thickness_plate_problem
from stressform.cli import main
from stressform.geometry.booleans import from_manifold
from stressform.geometry.intersect import is_watertight
from stressform.geometry.printability import bodies, body_counts, drop_stray_bodies, float32_printable, overhang


def _cube():
    c = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    return np.asarray(c.vertices), np.asarray(c.faces)


def test_overhang_of_a_sphere_is_its_lower_cap():
    """An icosphere of radius 1 (5 subdivisions, 20,480 faces) printed along +z: the faces whose
    normal is within 45 deg of -z form the cap of half-angle 45 deg about the south pole, area
    2 pi (1 - cos 45 deg) = 1.8403 (analytic; the polyhedron's faces lie inside the sphere, so its
    area is 0.2% short of 4 pi: tolerance 1%). A cube on its face has none (its bottom is on the bed,
    its sides are vertical)."""
    s = trimesh.creation.icosphere(subdivisions=5, radius=1.0)
    o = overhang(s.vertices, s.faces, [0, 0, 1], 45.0)
    assert o["area"] == pytest.approx(2 * np.pi * (1 - np.cos(np.pi / 4)), rel=0.01)
    assert o["fraction"] == pytest.approx((1 - np.cos(np.pi / 4)) / 2, rel=0.01)
    # a steeper printer (30 deg from vertical allowed) needs support on a larger cap
    assert overhang(s.vertices, s.faces, [0, 0, 1], 30.0)["area"] == pytest.approx(
        2 * np.pi * (1 - np.cos(np.pi / 3)), rel=0.01)
    V, F = _cube()
    assert overhang(V, F, [0, 0, 1])["area"] == 0.0
    # upside down the cube's top is its bed: still nothing to support; tipped 30 deg about x, the
    # lower of its now-leaning sides faces down at 60 deg from the vertical: one overhanging face pair
    assert overhang(V, F, [0, 0, -1])["area"] == 0.0
    R = trimesh.transformations.rotation_matrix(np.radians(30), [1, 0, 0])[:3, :3]
    assert overhang(V @ R.T, F, [0, 0, 1])["area"] == pytest.approx(1.0, rel=1e-9)


def test_stray_zero_volume_bodies_are_dropped_and_real_ones_kept():
    """A cube plus a flat (zero-volume) tetrahedron beside it, as the boolean once left in
    truss-bar-bending's truss.stl: the sliver goes, the cube stays; two real cubes both stay."""
    V, F = _cube()
    flat = np.array([[3.0, 0, 0], [4.0, 0, 0], [3.0, 1.0, 0], [3.5, 0.3, 0]])
    Vs = np.vstack([V, flat])
    k = len(V)
    Fs = np.vstack([F, k + np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])])
    assert bodies(Fs).max() + 1 == 2
    kept, dropped = drop_stray_bodies(Vs, Fs)
    assert dropped == 1 and np.array_equal(kept, F)
    V2, F2 = np.vstack([V, V + [3.0, 0, 0]]), np.vstack([F, F + len(V)])
    kept, dropped = drop_stray_bodies(V2, F2)
    assert dropped == 0 and len(kept) == len(F2)
    # a small inverted cube inside the cube is a cavity of the one body, not a second body
    Vc = np.vstack([V, 0.2 * V])
    Fc = np.vstack([F, F[:, ::-1] + len(V)])
    assert body_counts(Vc, Fc) == (1, 1) and body_counts(V2, F2) == (2, 0)
    # a 10-face sliver of 1e-14 volume touching the part at one vertex, as arora-holey-pillar's
    # union left (trimesh, which joins faces through edges, counted it as a second body): dropped
    sliver = 0.5 + np.array([[0.0, 0, 0], [1e-4, 0, 0], [0, 1e-4, 0], [0, 0, 1e-6]])
    corner = int(np.flatnonzero(np.all(V == 0.5, axis=1))[0])
    Vt = np.vstack([V, sliver[1:]])
    ids = np.array([corner, len(V), len(V) + 1, len(V) + 2])
    Ft = np.vstack([F, ids[np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])]])
    kept, dropped = drop_stray_bodies(Vt, Ft)
    assert dropped == 1 and np.array_equal(kept, F)


def test_float32_keeps_two_blocks_that_touch_along_an_edge_apart():
    """Two unit cubes sharing only the edge x = y = 1, the second moved by 1e-9 (sheets passing
    within float32 resolution, as near-tangent truss tubes and the verified bowl's ribs on its skin
    leave them): manifold3d's union keeps both copies of the edge, float32 rounds them onto one
    point and a position weld (trimesh's) makes an edge of four faces. float32_printable moves the
    second copy by one float32 step, towards where it lies: trimesh reads a watertight mesh of two
    bodies, faces and volume unchanged (reference: the float64 mesh, 1e-6)."""
    import manifold3d

    a = manifold3d.Manifold.cube((1.0, 1.0, 1.0))
    b = manifold3d.Manifold.cube((1.0, 1.0, 1.0)).translate((1.0 + 1e-9, 1.0 + 1e-9, 0.0))
    V, F = from_manifold(manifold3d.Manifold.batch_boolean([a, b], manifold3d.OpType.Add))
    assert is_watertight(F)
    naive = trimesh.Trimesh(V.astype(np.float32).astype(np.float64), F, process=True)
    assert not naive.is_watertight                            # what the STL gave before
    V2, F2, info = float32_printable(V, F)
    assert info["separated"] >= 2 and info["watertight"]
    assert np.array_equal(V2, V2.astype(np.float32).astype(np.float64))
    assert len(np.unique(V2, axis=0)) == len(V2)
    read = trimesh.Trimesh(V2, F2, process=True)
    assert read.is_watertight and len(read.split(only_watertight=False)) == 2
    from stressform.geometry.topology import signed_volume
    assert signed_volume(V2, F2) == pytest.approx(2.0, rel=1e-6)
    assert np.array_equal(F2, F)
    # the second cube's copy of the edge moved towards +x, +y (where it was): no overlap
    edge = np.flatnonzero(np.all(np.abs(V2[:, :2] - 1.0) < 1e-6, axis=1))
    assert len(np.unique(V2[edge], axis=0)) == len(edge)


def test_float32_separates_a_pinch_of_many_vertices_at_one_point():
    """A boolean's pinch (the beetle's ribs: up to 13 vertices of manifold3d's output at one float64
    point): 12 closed tetrahedra, each with its own copy of the apex P = (0.1, 0.2, 0.3), which
    float32 cannot hold. float32_printable keeps all 12 copies apart (the j-th moved j steps), so
    trimesh (a position weld) reads 12 watertight bodies with the float64 volume (1e-6); its
    `watertight` is that of the welded mesh, and is False when a weld would collapse faces."""
    P = np.array([0.1, 0.2, 0.3])
    V, F = [], []
    for k in range(12):
        a = 2 * np.pi * k / 12
        d = np.array([np.cos(a), np.sin(a), 0.3 * (-1) ** k])
        e1 = np.cross(d, [0.0, 0.0, 1.0]); e1 /= np.linalg.norm(e1)
        e2 = np.cross(d, e1)
        base = [P + d + 0.2 * (np.cos(t) * e1 + np.sin(t) * e2) for t in (0.0, 2.1, 4.2)]
        o = len(V)
        V += [P] + base
        tet = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]]) + o
        vol = np.dot(np.cross(base[0] - P, base[1] - P), base[2] - P)
        F += (tet if vol < 0 else tet[:, ::-1]).tolist()
    V, F = np.array(V), np.array(F)
    from stressform.geometry.topology import signed_volume
    assert signed_volume(V, F) > 0 and is_watertight(F)
    V2, F2, info = float32_printable(V, F)
    assert info["separated"] == 11 and info["watertight"]
    assert len(np.unique(V2, axis=0)) == len(V2)
    read = trimesh.Trimesh(V2, F2, process=True)
    assert read.is_watertight and len(read.split(only_watertight=False)) == 12
    assert read.volume == pytest.approx(signed_volume(V, F), rel=1e-6)
    assert float32_printable(V2, F2)[2] == {"separated": 0, "watertight": True}     # a second pass: nothing
    # (8 rounds of one step each, the previous scheme, left 4 of the 12 copies on one point)


def test_float32_printable_leaves_a_clean_mesh_as_it_is():
    """A closed box with float32-exact corners: nothing moved, the same vertices and faces."""
    import manifold3d

    V, F = from_manifold(manifold3d.Manifold.cube((2.0, 1.0, 0.5)))
    V2, F2, info = float32_printable(V, F)
    assert info == {"separated": 0, "watertight": True}
    assert np.array_equal(V2, V) and np.array_equal(F2, F)


def test_print_table_sets_nozzle_and_reports_overhang(tmp_path, capsys):
    """The mm plate of conftest at 25 MPa printed standing on its clamped end (build direction +x):
    result.json's ``print`` block has one watertight body and no overhang (its faces are vertical or
    on the bed); ``[print] nozzle = 3`` makes the thinnest wall (2.38 mm) fail ``min_feature`` against
    3 mm; the console prints the print line. A bad angle is exit 2 naming the key."""
    path = thickness_plate_problem(tmp_path, 25e6, extra="[print]\nnozzle = 3.0\nbuild_direction = [1, 0, 0]\n")
    assert main(["run", str(path), "-o", str(tmp_path / "out"), "--no-verify"]) == 0
    cap = capsys.readouterr()
    out = cap.out + cap.err
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    p = result["print"]
    assert p["bodies"] == 1 and p["watertight"] and p["nozzle"] == pytest.approx(0.003)
    assert p["build_direction"] == [1.0, 0.0, 0.0] and p["overhang"]["area"] == 0.0     # walls vertical, end on the bed
    check = {c["name"]: c for c in result["verdict"]["checks"]}
    assert check["min_feature"]["limit"] == pytest.approx(0.003) and check["min_feature"]["pass"] is False
    assert "  print      one body, watertight; overhang 0 mm" in out
    bad = thickness_plate_problem(tmp_path, 25e6, extra="[print]\noverhang_angle = 95\n")
    assert main(["run", str(bad), "-o", str(tmp_path / "bad"), "--no-verify"]) == 2
    err = capsys.readouterr().err
    assert "print.overhang_angle" in err and "between 0 and 90" in err


def test_one_sided_offset_keeps_the_given_surface_as_the_flat_bed_face(tmp_path):
    """``geometry.offset`` on the conftest plate (flat, normals +z) at 25 MPa, verified: "outside"
    puts the wall on z >= 0 and "inside" on z <= 0, the given surface z = 0 being the bottom / top
    face (every vertex on that side within 1e-6 mm of the plane; STL float32 of exact zeros). A flat
    wall's offset is a rigid shift of the part, so the verified compliance is the centred wall's
    (reference: translation invariance of linear elasticity; the meshes are the same up to the
    shift; measured 8e-6 apart, from the shifted coordinates' round-off: tolerance 1e-4)."""
    compliance = {}
    for offset in ("mid", "outside", "inside"):
        (tmp_path / offset).mkdir()
        path = thickness_plate_problem(tmp_path / offset, 25e6)
        path.write_text(path.read_text().replace("thickness = 2.0", f'thickness = 2.0\noffset = "{offset}"'))
        assert main(["run", str(path), "-o", str(tmp_path / offset / "out"), "--quiet"]) == 0
        result = json.loads((tmp_path / offset / "out" / "result.json").read_text())
        compliance[offset] = result["verification"]["metrics"]["compliance"]
        z = trimesh.load(tmp_path / offset / "out" / "thickened.stl").vertices[:, 2]
        t = float(np.ptp(z))
        if offset == "outside":
            assert z.min() == 0.0 and np.all((np.abs(z) <= 1e-6) | (z >= 0.5 * t))
        elif offset == "inside":
            assert z.max() == 0.0 and np.all((np.abs(z) <= 1e-6) | (z <= -0.5 * t))
        else:
            assert z.min() == pytest.approx(-z.max(), rel=1e-6)
    assert compliance["outside"] == pytest.approx(compliance["mid"], rel=1e-4)
    assert compliance["inside"] == pytest.approx(compliance["mid"], rel=1e-4)


def test_one_sided_offset_refused_where_it_does_not_apply(tmp_path, capsys):
    """A solid with ``geometry.offset``, and reinforce with one (it has ``rib_side``), are exit 2
    naming the key and the way out."""
    from conftest import plate_problem

    path = plate_problem(tmp_path)
    path.write_text(path.read_text().replace('kind = "shell"', 'kind = "solid"').replace(
        "thickness = 2.0", 'offset = "outside"'))
    assert main(["analyze", str(path), "-o", str(tmp_path / "a")]) == 2
    assert "geometry.offset" in capsys.readouterr().err
    path = plate_problem(tmp_path, '[optimize]\nmethod = "reinforce"\ncell_size = 10.0\nshell_thickness = 0.5\n')
    path.write_text(path.read_text().replace("thickness = 2.0", 'thickness = 2.0\noffset = "inside"'))
    assert main(["run", str(path), "-o", str(tmp_path / "r"), "--no-verify"]) == 2
    err = capsys.readouterr().err
    assert "geometry.offset" in err and "optimize.rib_side" in err


def test_ribs_on_one_side_leave_the_other_face_flat(tmp_path):
    """shelf-small (shipped with ``rib_side = "bottom"``, normals +z) printed and verified: its top
    face z = +0.25 mm (the 0.5 mm base shell's) holds every vertex above the mid-surface, the ribs
    hang below; one watertight body. With ``rib_side = "top"`` the bottom face z = -0.25 mm is flat
    instead. The beam model is the same for both sides, so their method figures agree to 1e-12."""
    from stressform.examples import EXAMPLES_DIR

    text = (EXAMPLES_DIR / "shelf-small.toml").read_text()
    assert 'rib_side = "bottom"' in text
    text = text.replace('mesh = "shelf.obj"', f'mesh = "{(EXAMPLES_DIR / "shelf.obj").as_posix()}"')
    text = text.replace("[check]", "correction_rounds = 0\n[check]") if "correction_rounds" not in text else text
    volumes = {}
    for side, flat in (("bottom", 0.25), ("top", -0.25)):
        path = tmp_path / f"shelf-{side}.toml"
        path.write_text(text.replace('rib_side = "bottom"', f'rib_side = "{side}"'))
        assert main(["run", str(path), "-o", str(tmp_path / side), "--quiet"]) == 0
        result = json.loads((tmp_path / side / "result.json").read_text())
        assert result["print"]["bodies"] == 1 and result["print"]["watertight"] and "verification" in result
        volumes[side] = result["method"]["volume_blocks"]
        m = trimesh.load(tmp_path / side / "reinforced.stl")
        z = m.vertices[:, 2]
        assert m.is_watertight and m.body_count == 1
        beyond = z > 0 if flat > 0 else z < 0           # the flat face's side of the mid-surface
        assert np.abs(z[beyond] - flat).max() <= 1e-6
        assert (-z.min() if flat > 0 else z.max()) > 1.0                  # the ribs stand on the other side
    assert volumes["top"] == pytest.approx(volumes["bottom"], rel=1e-12)
