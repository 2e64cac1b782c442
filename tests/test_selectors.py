"""Selectors of DESIGN.md on a known mesh: each kind's vertex and face sets, relative positions,
combinations, and the errors for empty selections (counts follow from the grid's construction)."""

from __future__ import annotations

import numpy as np
import pytest

from stressform.geometry.primitives import rectangle_mesh
from stressform.geometry.selectors import SelectionDomain, SelectionError, select
from stressform.problem import parse_selector

# 4 x 2 quads on [0, 4] x [0, 2]: 15 vertices on a unit grid, 16 triangles, normals +z
V, F = rectangle_mesh(4.0, 2.0, 4, 2)
DOM = SelectionDomain(V, F, face_groups=np.r_[np.zeros(8, int), np.ones(8, int)], group_names=("a", "b"))


def sel(raw):
    return select(parse_selector(raw), DOM)


def test_all():
    s = sel("all")
    assert s.vertices.all() and s.faces.all()


def test_plane_selects_a_grid_line_and_no_faces():
    s = sel({"plane": {"point": [0, 0, 0], "normal": [1, 0, 0]}, "tol": 1e-9})
    assert s.vertices.sum() == 3 and np.allclose(V[s.vertices, 0], 0) and not s.faces.any()


def test_box_selects_vertices_and_whole_faces():
    s = sel({"box": {"min": [-0.1, -0.1, -1], "max": [1.1, 2.1, 1]}})
    assert s.vertices.sum() == 6 and s.faces.sum() == 4  # one column of 2 quads


def test_relative_box_equals_absolute():
    a = sel({"box": {"min": [0.0, 0.0, 0.0], "max": [0.26, 1.0, 1.0]}, "relative": True})
    b = sel({"box": {"min": [-0.1, -0.1, -1], "max": [1.1, 2.1, 1]}})
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)


def test_sphere_point_extreme():
    assert sel({"sphere": {"center": [2, 1, 0], "radius": 1.01}}).vertices.sum() == 5
    p = sel({"point": [3.9, 0.1, 0.3]})
    assert p.vertices.sum() == 1 and np.allclose(V[p.vertices][0], [4, 0, 0])
    e = sel({"extreme": {"axis": "y", "side": "max"}})
    assert e.vertices.sum() == 5 and np.allclose(V[e.vertices, 1], 2)


def test_ids_groups_facing():
    s = sel({"vertices": [0, 1]})
    assert s.vertices.sum() == 2 and not s.faces.any()
    s = sel({"faces": [0]})
    assert s.faces.sum() == 1 and s.vertices.sum() == 3
    assert sel({"group": "b"}).faces.sum() == 8
    assert sel({"facing": {"direction": [0, 0, 1], "angle": 10}}).faces.all()
    with pytest.raises(SelectionError, match="selects no face"):
        sel({"facing": {"direction": [0, 0, -1], "angle": 10}})


def test_combinations():
    left = {"extreme": {"axis": "x", "side": "min"}}
    bottom = {"extreme": {"axis": "y", "side": "min"}}
    assert sel({"all_of": [left, bottom]}).vertices.sum() == 1
    assert sel({"any_of": [left, bottom]}).vertices.sum() == 3 + 5 - 1
    n = sel({"not": left})
    assert n.vertices.sum() == 12 and n.faces.sum() == 16  # the line selected no face, so all remain


def test_errors_name_the_selector():
    with pytest.raises(SelectionError, match=r"vertex id 99 out of range \(the mesh has 15 vertices\)"):
        sel({"vertices": [99]})
    with pytest.raises(SelectionError, match=r"face id 16 out of range \(the mesh has 16 faces\)"):
        sel({"faces": [16]})
    with pytest.raises(SelectionError, match="the nearest vertex is 1 mesh units away"):
        sel({"plane": {"point": [5, 0, 0], "normal": [1, 0, 0]}, "tol": 0.0})
    with pytest.raises(SelectionError, match="selects no vertex"):
        sel({"all_of": [{"extreme": {"axis": "x", "side": "min"}}, {"extreme": {"axis": "x", "side": "max"}}]})
