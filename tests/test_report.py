"""Pictures, PLY and HTML report: the z-buffer renderer's depth test and order independence, the
PNG and PLY writers, and the self-contained report of the shipped Scordelis-Lo analysis (checked in
headless Chromium when it is installed)."""

from __future__ import annotations

import base64
import io
import os
import json
import re
import shutil
import subprocess
import time
from pathlib import Path

import matplotlib.image as mpimg
import meshio
import numpy as np
import pytest
import trimesh

from stressform.analysis import analyze
from stressform.examples import EXAMPLES_DIR
from stressform.geometry.primitives import box_tet_mesh
from stressform.problem import load_problem
from stressform.report.html import MISSING, analysis_report, write_report
from stressform.report.ply import write_part_ply
from stressform.report.render import (AMBIENT, colorbar, colormap_lut, map_colours, png_bytes, rasterize,
                                      render_mesh, view_axes)
from stressform.report.result import analysis_result

WHITE = np.array([255, 255, 255], dtype=np.uint8)


def decode_png(data: bytes) -> np.ndarray:
    """(h, w, 3) uint8 pixels of PNG bytes, decoded by matplotlib (an independent decoder)."""
    img = mpimg.imread(io.BytesIO(data), format="png")
    if img.dtype != np.uint8:
        img = np.rint(img * 255).astype(np.uint8)
    return img[:, :, :3]


def distinct_colours(pixels: np.ndarray) -> np.ndarray:
    """The distinct RGB colours (k, 3) uint8 of an image or pixel list (packed to integers: fast)."""
    p = np.asarray(pixels, dtype=np.uint32).reshape(-1, 3)
    packed = np.unique((p[:, 0] << 16) | (p[:, 1] << 8) | p[:, 2])
    return np.column_stack([packed >> 16, (packed >> 8) & 255, packed & 255]).astype(np.uint8)


def lut_positions(pixels: np.ndarray, cmap: str, min_cos: float = 0.9995) -> np.ndarray:
    """Colour-map positions (0..255) of the distinct pixel colours that are a shaded (scaled) colour of
    ``cmap``: the LUT entry whose RGB direction matches, with brightness between the headlight's
    ambient level and 1. Other colours (markers, background) are left out."""
    lut = colormap_lut(cmap).astype(float)
    colours = distinct_colours(pixels).astype(float)
    cu = colours / np.maximum(np.linalg.norm(colours, axis=1, keepdims=True), 1e-9)
    lu = lut / np.linalg.norm(lut, axis=1, keepdims=True)
    cos = cu @ lu.T
    k = cos.argmax(axis=1)
    ratio = np.linalg.norm(colours, axis=1) / np.linalg.norm(lut[k], axis=1)
    ok = (cos.max(axis=1) >= min_cos) & (ratio >= AMBIENT - 0.03) & (ratio <= 1.01) & (colours.sum(axis=1) > 30)
    return k[ok]


def cube_mesh() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit cube [-1, 1]^3 as 12 outward triangles, and the index (0..5) of the side of each face:
    0 +x, 1 -x, 2 +y, 3 -y, 4 +z, 5 -z."""
    V = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    vid = {tuple(v): i for i, v in enumerate(V.astype(int))}
    F, side = [], []
    for axis in range(3):
        for s_i, s in enumerate((1, -1)):
            u, w = [a for a in range(3) if a != axis]
            quad = []
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = [0, 0, 0]
                p[axis], p[u], p[w] = s, a, b
                quad.append(vid[tuple(p)])
            tris = [[quad[0], quad[1], quad[2]], [quad[0], quad[2], quad[3]]]
            for t in tris:
                n = np.cross(V[t[1]] - V[t[0]], V[t[2]] - V[t[0]])
                if n[axis] * s < 0:
                    t = t[::-1]
                F.append(t)
                side.append(2 * axis + s_i)
    return V, np.array(F), np.array(side)


# ----------------------------------------------------------------------------------------------
# Renderer
# ----------------------------------------------------------------------------------------------

def test_view_axes_right_handed():
    for view in [(-60, 30), (0, 0), (-90, 90), (45, -90), (123, 10)]:
        r, u, t = view_axes(view)
        assert np.allclose(np.cross(r, u), t)
        assert np.allclose([r @ r, u @ u, t @ t], 1) and abs(r @ u) < 1e-12
    r, u, t = view_axes((-90, 90))  # from above: x to the right, y up
    assert np.allclose(r, [1, 0, 0]) and np.allclose(u, [0, 1, 0], atol=1e-12)


def test_cube_from_an_axis_shows_only_the_front_face():
    """Seen along -x the back face (x = -1) projects onto the front one (x = +1): the depth test must
    leave only the front colour, on the two front triangles, covering the fitted square."""
    V, F, side = cube_mesh()
    values = np.where(side == 0, 1.0, np.where(side == 1, 0.0, 0.5))
    for order in (np.arange(len(F)), np.argsort(-side, kind="stable")):  # back faces first, then last
        img, meta = render_mesh(V, F[order], values[order], view=(0, 0), size=(200, 160), vmin=0, vmax=1,
                                lighting=False)
        part = meta["face_index"] >= 0
        colours = distinct_colours(img[part])
        assert colours.tolist() == map_colours(np.array([1.0]), "viridis", 0, 1).tolist()
        assert set(side[order][np.unique(meta["face_index"][part])]) == {0}
        assert np.all(img[~part] == WHITE)
        # the square is fitted with 5 % margins on the limiting (vertical) side: 144 x 144 pixels
        assert abs(part.sum() - 144 * 144) <= 2 * 144


def test_nearer_triangle_wins_regardless_of_face_order():
    """Two overlapping triangles at z = 0 and z = 1 seen from above: the overlap shows the upper one
    whichever comes first in F, and the images are identical."""
    V = np.array([[0, 0, 0], [4, 0, 0], [0, 4, 0], [1, 1, 1], [5, 1, 1], [1, 5, 1]], float)
    F = np.array([[0, 1, 2], [3, 4, 5]])
    vals = np.array([0.0, 1.0])
    a, ma = render_mesh(V, F, vals, view=(-90, 90), size=(120, 120), lighting=False)
    b, mb = render_mesh(V, F[::-1], vals[::-1], view=(-90, 90), size=(120, 120), lighting=False)
    assert np.array_equal(a, b)
    # the point (1.5, 1.5) lies in both triangles: it must show the upper one (index 1 in F)
    cam = ma["camera"]
    x, y, _ = cam.project(np.array([[1.5, 1.5, 0.0]]))
    i, j = int(y[0]), int(x[0])
    assert ma["face_index"][i, j] == 1 and mb["face_index"][i, j] == 0
    assert a[i, j].tolist() == map_colours(np.array([1.0]), "viridis", 0, 1)[0].tolist()
    # and the lower triangle still shows where it is not covered
    x, y, _ = cam.project(np.array([[0.3, 0.3, 0.0]]))
    assert ma["face_index"][int(y[0]), int(x[0])] == 0


def test_shuffled_faces_give_the_same_image():
    """A true z-buffer does not depend on the face order (no painter's algorithm)."""
    s = trimesh.creation.icosphere(subdivisions=4)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    perm = np.random.default_rng(3).permutation(len(F))
    for shading, tol in (("flat", 0), ("smooth", 1)):
        a, _ = render_mesh(V, F, V[:, 2], size=(300, 240), shading=shading)
        b, _ = render_mesh(V, F[perm], V[:, 2], size=(300, 240), shading=shading)
        # smooth normals are sums in another order: at most one level of rounding apart
        assert np.abs(a.astype(int) - b.astype(int)).max() <= tol


def test_rasterize_covers_the_screen_area():
    """Pixel coverage of a triangle matches its screen area and shared edges leave no cracks."""
    sx = np.array([10.2, 90.7, 30.1, 95.0])
    sy = np.array([5.3, 20.9, 70.4, 75.0])
    sz = np.zeros(4)
    F = np.array([[0, 1, 2], [1, 3, 2]])
    face, depth = rasterize(sx, sy, sz, F, 100, 80)
    area = [0.5 * abs((sx[b] - sx[a]) * (sy[c] - sy[a]) - (sx[c] - sx[a]) * (sy[b] - sy[a])) for a, b, c in F]
    perim = 2 * 100
    for k in range(2):
        assert abs((face == k).sum() - area[k]) < perim
    # every pixel centre inside the quad's outline is covered by one of the two triangles
    from matplotlib.path import Path as MplPath
    jj, ii = np.meshgrid(np.arange(100) + 0.5, np.arange(80) + 0.5)
    quad = MplPath(np.column_stack([sx[[0, 1, 3, 2]], sy[[0, 1, 3, 2]]]))
    inside = quad.contains_points(np.column_stack([jj.ravel(), ii.ravel()]), radius=-1e-6).reshape(80, 100)
    assert np.all(face[inside] >= 0)


def test_batches_and_edges():
    """Resolving the fragments in many small batches gives the same z-buffer as one batch, and
    ``edges=True`` darkens only pixels on triangle edges."""
    s = trimesh.creation.icosphere(subdivisions=3)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    _, meta = render_mesh(V, F, None, size=(160, 120))
    cam = meta["camera"]
    sx, sy, sz = cam.project(V)
    one = rasterize(sx, sy, sz, F, 160, 120)
    many = rasterize(sx, sy, sz, F, 160, 120, batch=97)
    assert np.array_equal(one[0], many[0]) and np.array_equal(one[1], many[1])
    assert np.array_equal(one[0], meta["face_index"])
    plain, _ = render_mesh(V, F, None, size=(160, 120))
    edged, _ = render_mesh(V, F, None, size=(160, 120), edges=True)
    darker = edged.sum(axis=2) < plain.sum(axis=2)
    assert 0.05 < darker[meta["face_index"] >= 0].mean() < 0.9
    assert np.all(edged.astype(int) <= plain.astype(int))


def test_sphere_coloured_by_z_shows_the_full_range():
    s = trimesh.creation.icosphere(subdivisions=5)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    img, meta = render_mesh(V, F, V[:, 2], view=(30, 0), size=(400, 300), lighting=False)
    assert meta["vmin"] == pytest.approx(-1) and meta["vmax"] == pytest.approx(1)
    pos = lut_positions(img[meta["face_index"] >= 0], "viridis", min_cos=0.99999)
    assert pos.min() <= 6 and pos.max() >= 249
    # with the headlight the part stays within the map's colours, darkened at grazing angles
    lit, meta = render_mesh(V, F, V[:, 2], view=(30, 0), size=(400, 300))
    pos = lut_positions(lit[meta["face_index"] >= 0], "viridis")
    assert pos.min() <= 10 and pos.max() >= 245


def test_markers_are_depth_tested():
    """Supports on the far side of a sphere are hidden; those on the near side are drawn."""
    s = trimesh.creation.icosphere(subdivisions=4)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    near = V[V[:, 0] > 0.95]
    far = V[V[:, 0] < -0.95]
    _, m_near = render_mesh(V, F, V[:, 2], view=(0, 0), size=(300, 300), markers=[{"points": near, "kind": "support"}])
    _, m_far = render_mesh(V, F, V[:, 2], view=(0, 0), size=(300, 300), markers=[{"points": far, "kind": "support"}])
    assert m_near["markers_drawn"]["support"] > 0 and m_far["markers_drawn"]["support"] == 0
    img, meta = render_mesh(V, F, V[:, 2], view=(0, 0), size=(600, 600),
                            markers=[{"points": V[V[:, 2] > 0.9], "kind": "load", "direction": (0, 0, -1)}])
    red = np.all(np.abs(img.astype(int) - [215, 35, 45]) < 3, axis=2)
    assert meta["markers_drawn"]["load"] > 0 and red.sum() > 50
    # pushing arrows stand on the cap: a good part of them lies above the sphere's top row
    top = np.flatnonzero((meta["face_index"] >= 0).any(axis=1))[0]
    assert red[:top].sum() > 0.3 * red.sum()


def test_render_speed_100k_triangles(capsys):
    """Prints the time for ~100k triangles at 800x600 (DESIGN.md: no time assertions in tests)."""
    s = trimesh.creation.uv_sphere(count=[224, 112])
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    small = trimesh.creation.icosphere(subdivisions=1)
    render_mesh(small.vertices, small.faces, small.vertices[:, 0], size=(80, 60))  # imports, warm caches
    t = time.perf_counter()
    img, meta = render_mesh(V, F, V[:, 2], size=(800, 600))
    dt = time.perf_counter() - t
    with capsys.disabled():
        print(f"\nrender_mesh: {len(F)} triangles at 800x600 in {dt:.3f} s")
    assert 9e4 <= len(F) <= 1.1e5 and meta["coverage"] > 0.3


def test_png_round_trip_and_colorbar():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, size=(37, 53, 3), dtype=np.uint8)
    assert np.array_equal(decode_png(png_bytes(img)), img)
    rgba = rng.integers(0, 256, size=(5, 7, 4), dtype=np.uint8)
    back = mpimg.imread(io.BytesIO(png_bytes(rgba)), format="png")
    assert np.array_equal(np.rint(back * 255).astype(np.uint8), rgba)
    bar = colorbar(0.0, 2.5, "viridis", "stress [MPa]", size=(400, 80))
    assert bar.shape == (80, 400, 3) and bar.dtype == np.uint8
    pos = lut_positions(bar, "viridis", min_cos=0.99999)
    assert pos.min() <= 3 and pos.max() >= 252
    flat = colorbar(0.25, 0.25, "cividis", "thickness [m]")  # a uniform field still gets a legend
    assert flat.shape[2] == 3 and len(distinct_colours(flat)) > 10


# ----------------------------------------------------------------------------------------------
# PLY
# ----------------------------------------------------------------------------------------------

_PLY_TYPES = {"double": "<f8", "float": "<f4", "uchar": "u1", "int": "<i4"}


def read_binary_ply(path: Path) -> tuple[dict, np.ndarray, np.ndarray]:
    """A minimal binary-little-endian PLY reader: vertex properties and triangle faces."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    lines = data[:end].decode("ascii").splitlines()
    assert lines[0] == "ply" and lines[1] == "format binary_little_endian 1.0"
    props, counts, elem = {}, {}, None
    for ln in lines:
        parts = ln.split()
        if parts[0] == "element":
            elem = parts[1]
            counts[elem] = int(parts[2])
            props[elem] = []
        elif parts[0] == "property" and parts[1] != "list":
            props[elem].append((parts[2], _PLY_TYPES[parts[1]]))
    vert = np.frombuffer(data, dtype=props["vertex"], count=counts["vertex"], offset=end)
    faces = np.frombuffer(data, dtype=[("k", "u1"), ("v", "<i4", (3,))], count=counts["face"],
                          offset=end + vert.nbytes)
    assert np.all(faces["k"] == 3) and end + vert.nbytes + faces.nbytes == len(data)
    return {n: vert[n] for n in vert.dtype.names}, faces["v"], np.array([n for n, _ in props["vertex"]])


def test_part_ply_colours_and_fields(tmp_path):
    s = trimesh.creation.icosphere(subdivisions=2)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    vm = 1e6 * (1 + V[:, 2])
    thick = 0.002 + 0.001 * V[:, 0]
    disp = 1e-3 * V
    path = tmp_path / "part.ply"
    info = write_part_ply(path, V, F, {"von_mises": vm, "thickness": thick, "displacement": disp},
                          "von_mises", "viridis", None, None)
    assert info["vmin"] == pytest.approx(vm.min()) and info["vmax"] == pytest.approx(vm.max())
    props, faces, names = read_binary_ply(path)
    assert list(names) == ["x", "y", "z", "red", "green", "blue", "von_mises", "thickness",
                           "displacement_x", "displacement_y", "displacement_z"]
    assert np.array_equal(faces, F)
    assert np.allclose(np.column_stack([props["x"], props["y"], props["z"]]), V, rtol=0, atol=0)
    rgb = np.column_stack([props["red"], props["green"], props["blue"]])
    assert np.array_equal(rgb, map_colours(vm, "viridis", vm.min(), vm.max()))
    assert np.allclose(props["von_mises"], vm, rtol=1e-6) and np.allclose(props["thickness"], thick, rtol=1e-6)
    assert np.allclose(props["displacement_y"], disp[:, 1], rtol=1e-6)
    # colour ends: the lowest value has the map's first colour, the highest its last
    lut = colormap_lut("viridis")
    assert rgb[vm.argmin()].tolist() == lut[0].tolist() and rgb[vm.argmax()].tolist() == lut[-1].tolist()
    # trimesh reads the same colours (binary and ASCII files), and a fixed range clips
    m = trimesh.load(path, process=False)
    assert np.array_equal(np.asarray(m.visual.vertex_colors)[:, :3], rgb)
    write_part_ply(tmp_path / "a.ply", V, F, {"von_mises": vm}, "von_mises", "viridis", 0.0, 1e6, binary=False)
    ma = trimesh.load(tmp_path / "a.ply", process=False)
    assert np.allclose(ma.vertices, V) and np.array_equal(ma.faces, F)
    assert np.array_equal(np.asarray(ma.visual.vertex_colors)[:, :3], map_colours(vm, "viridis", 0.0, 1e6))
    assert not list(tmp_path.glob(".*"))  # atomic writes leave no temporary files


# ----------------------------------------------------------------------------------------------
# HTML report
# ----------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def scordelis_report(tmp_path_factory):
    """The report of the shipped Scordelis-Lo analysis, written once for the tests below."""
    problem = load_problem(EXAMPLES_DIR / "scordelis-lo.toml")
    analysis = analyze(problem)
    result = analysis_result("analyze", problem, analysis, {"report": "report.html"})
    out = tmp_path_factory.mktemp("report") / "report.html"
    history = [{"iteration": i, "objective": 1.0 / (i + 1), "volume": 10.0 - i, "max_von_mises": 1e5 * (1 + i)}
               for i in range(6)]
    info = analysis_report(out, problem, analysis, result, extra_metrics={"baseline": {"compliance": 1.0}},
                           history=history)
    return out, info, result


@pytest.fixture(scope="module")
def demo_report(tmp_path_factory):
    """The report that `stressform demo` writes (the issue's acceptance: a demo run's report)."""
    from stressform.cli import main

    out = tmp_path_factory.mktemp("demo") / "bracelet"   # the method's report (thickness, history)
    assert main(["demo", "-o", str(out.parent), "--quiet"]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["outputs"]["report"] == "report.html"
    return out / "report.html", None, result


def _images(text: str) -> list[str]:
    return re.findall(r"<img\b[^>]*>", text)


@pytest.mark.parametrize("which,min_images", [("scordelis_report", 7), ("demo_report", 6)])
def test_report_is_self_contained(which, min_images, request):
    path, _, _ = request.getfixturevalue(which)
    text = path.read_text(encoding="utf-8")
    # the 3D view's script is the vendored three.js (its XML namespace strings and unused loaders
    # name URLs; the CSP and tests/test_report_viewer.py's browser check that nothing is fetched)
    # and its scene data: the page around them references nothing
    scripts = re.findall(r'<script type="(?:module|application/json)"[^>]*>.*?</script>', text, flags=re.S)
    assert len(scripts) == 2
    for s in scripts:
        text = text.replace(s, "")
    low = text.lower()
    for bad in ("http://", "https://", "//cdn", 'src="http', "src='http", "url(", "@import", "<link rel=\"stylesheet",
                "<script src", "<iframe", "ftp://"):
        assert bad not in low, bad
    imgs = _images(text)
    # 2 stress + 1 thickness pictures with legends (+ the convergence plot where a history is given)
    assert len(imgs) >= min_images
    for tag in imgs:
        src = re.search(r'\bsrc="([^"]*)"', tag).group(1)
        assert src.startswith("data:image/png;base64,"), src[:40]
    for attr in re.findall(r'\b(?:src|href|action|poster|data)="([^"]*)"', text):
        assert attr.startswith(("data:", "#")), attr[:40]
    assert "Content-Security-Policy" in text and "default-src 'none'" in text
    assert not list(path.parent.glob(".*"))  # atomic write left no temporary file


def test_report_contents(scordelis_report):
    path, info, result = scordelis_report
    text = path.read_text(encoding="utf-8")
    for needle in ("Problem", "Metrics", "Pictures", "Convergence", "Timings", "Notes", "crown-symmetry",
                   "diaphragm", "self-weight", "Max von Mises stress", "analysis", "baseline",
                   "free-edge-mid", "report pictures"):
        assert needle in text, needle
    # the baseline column has only a compliance: its other cells are dashes; lengths are in the
    # problem's units (the roof is drawn in m), stresses in MPa
    row = re.search(r"<tr><th>Max displacement</th>(.*?)</tr>", text).group(1)
    cells = re.findall(r'<td class="num">(.*?)</td>', row)
    assert '<td class="unit">m</td>' in row
    assert cells[1] == MISSING and float(cells[0]) == pytest.approx(result["metrics"]["max_displacement"], rel=1e-3)
    row = re.search(r"<tr><th>Max von Mises stress</th>(.*?)</tr>", text).group(1)
    assert '<td class="unit">MPa</td>' in row
    titles = [p["title"] for p in info["pictures"]]
    assert titles == ["von Mises stress, three-quarter view", "von Mises stress, from above",
                      "wall thickness, three-quarter view"]


def test_report_pictures_show_the_stress_range(scordelis_report):
    """Each picture decodes to a real image; the stress pictures contain colours near both ends of
    the colour map (so the picture spans the legend's range), the legend states that range."""
    path, info, _ = scordelis_report
    text = path.read_text(encoding="utf-8")
    figures = re.findall(r"<figure>(.*?)</figure>", text, flags=re.S)
    assert len(figures) == len(info["pictures"])
    for fig, pic in zip(figures, info["pictures"]):
        srcs = re.findall(r'src="data:image/png;base64,([^"]+)"', fig)
        assert len(srcs) == 2  # picture and legend
        img = decode_png(base64.b64decode(srcs[0]))
        assert img.shape == (600, 800, 3)
        background = np.all(img == WHITE, axis=2)
        assert 0.1 < 1 - background.mean() < 0.95
        # shaded stress colours vary a lot; a uniform wall thickness only through the headlight
        assert len(distinct_colours(img)) > (200 if pic["field"] == "von_mises" else 20)
        legend = decode_png(base64.b64decode(srcs[1]))
        assert legend.shape[1] > 300 and len(distinct_colours(legend)) > 10
        if pic["field"] == "von_mises":
            pos = lut_positions(img, "viridis")
            assert pos.min() <= 12 and pos.max() >= 243, (pos.min(), pos.max())
            assert pic["vmax"] > pic["vmin"] > 0
            assert f"{pic['vmax']:.4g}" in fig  # the caption states the range
            # red load arrows and dark support triangles are drawn
            assert np.all(np.abs(img.astype(int) - [215, 35, 45]) < 3, axis=2).sum() > 100
            assert np.all(img == [25, 25, 25], axis=2).sum() > 100


def test_demo_report_pictures_span_their_legends(demo_report):
    """The report `stressform demo` writes: every picture is non-blank, and each stress picture
    holds colours near both ends of the colour map, i.e. it shows its legend's full range."""
    path, _, _ = demo_report
    figures = re.findall(r"<figure>(.*?)</figure>", path.read_text(encoding="utf-8"), flags=re.S)
    assert len(figures) == 3
    for fig in figures:
        srcs = re.findall(r'src="data:image/png;base64,([^"]+)"', fig)
        img = decode_png(base64.b64decode(srcs[0]))
        assert 0.1 < 1 - np.all(img == WHITE, axis=2).mean() < 0.95
        if "von Mises" in fig:
            pos = lut_positions(img, "viridis")
            assert pos.min() <= 12 and pos.max() >= 243, (pos.min(), pos.max())


def test_write_report_escapes_strings(tmp_path):
    evil = '<script>alert("x")</script>'
    path = tmp_path / "r.html"
    write_report(path, title=evil, problem_summary={evil: [evil, {"k": evil}]},
                 metrics_table={evil: {"compliance": 1.5, "mass": None, evil: 2}},
                 pictures=[{"title": evil, "image": np.zeros((4, 4, 3), np.uint8), "caption": evil}],
                 history=None, timings={evil: 0.5}, notes=[evil])
    text = path.read_text(encoding="utf-8")
    assert "alert(" in text and '<script>alert' not in text
    assert text.count("&lt;script&gt;") >= 7
    assert "Convergence" not in text


def _chromium() -> str:
    for c in ("/usr/bin/chromium", shutil.which("chromium"), shutil.which("chromium-browser"),
              shutil.which("google-chrome")):
        if c and os.access(c, os.X_OK):
            return c
    pytest.skip("chromium not installed: apt-get install chromium (.ci/run installs it)")


CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--disable-extensions", "--disable-default-apps", "--mute-audio",
                  "--enable-logging=stderr", "--v=0"]


@pytest.mark.parametrize("which", ["scordelis_report", "demo_report"])
def test_report_in_headless_chromium(which, request, tmp_path):
    """The browser decodes every picture (the page's own check sets data-images-ok), renders a
    non-blank page, and logs no failed resource load; for the unit-test report and for the report
    a `stressform demo` run writes."""
    exe = _chromium()
    path, info, _ = request.getfixturevalue(which)
    url = path.resolve().as_uri()
    base = [exe, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run(base + ["--virtual-time-budget=5000", "--dump-dom", url], capture_output=True,
                         text=True, timeout=60)
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert 'data-images-ok="true"' in dom.stdout, dom.stdout[:500]
    n = int(re.search(r'data-images-count="(\d+)"', dom.stdout).group(1))
    assert n == len(_images(path.read_text(encoding="utf-8")))
    shot = tmp_path / "shot.png"
    # tall enough to reach the pictures below the verdict and the 3D view (whose WebGL canvas
    # tests/test_report_viewer.py checks)
    run = subprocess.run(base + [f"--screenshot={shot}", "--window-size=1200,4000", "--hide-scrollbars", url],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and shot.is_file(), run.stderr[-2000:]
    img = decode_png(shot.read_bytes())
    assert img.shape[:2] == (4000, 1200)
    assert len(distinct_colours(img)) > 500 and (img.sum(axis=2) < 600).mean() > 0.05
    for log in (dom.stderr, run.stderr):
        bad = [ln for ln in log.splitlines() if "Failed to load resource" in ln or "net::ERR" in ln
               or "Refused to" in ln]
        assert not bad, bad
    keep = os.environ.get("STRESSFORM_REPORT_SHOT")
    if keep:  # for a person to look at: STRESSFORM_REPORT_SHOT=/tmp/shot.png pytest ...
        shutil.copyfile(shot, keep)


# ----------------------------------------------------------------------------------------------
# Solid parts
# ----------------------------------------------------------------------------------------------

SOLID = """
[geometry]
mesh = "bar.vtu"
kind = "solid"
units = "mm"

[material]
preset = "PLA"

[[supports]]
name = "wall"
select = { extreme = { axis = "x", side = "min" } }
fix = "pin"

[[loads]]
name = "tip"
select = { extreme = { axis = "x", side = "max" } }
force = [0, 0, -50.0]

[analysis]
order = 2
"""


def test_solid_report_colours_the_boundary(tmp_path):
    """A P2 solid: the picture shows its boundary faces coloured by nodal von Mises stress, with
    supports and the load drawn; no thickness picture."""
    pts, tets = box_tet_mesh((60.0, 10.0, 10.0), (12, 2, 2))
    meshio.write(tmp_path / "bar.vtu", meshio.Mesh(pts, [("tetra", tets)]))
    (tmp_path / "bar.toml").write_text(SOLID)
    problem = load_problem(tmp_path / "bar.toml")
    analysis = analyze(problem)
    result = analysis_result("analyze", problem, analysis, {})
    info = analysis_report(tmp_path / "r.html", problem, analysis, result, size=(400, 300))
    assert [p["field"] for p in info["pictures"]] == ["von_mises", "von_mises"]
    text = (tmp_path / "r.html").read_text(encoding="utf-8")
    src = re.search(r'<figure>.*?src="data:image/png;base64,([^"]+)"', text, flags=re.S).group(1)
    img = decode_png(base64.b64decode(src))
    pos = lut_positions(img, "viridis")
    assert pos.min() <= 20 and pos.max() >= 235
    assert np.all(np.abs(img.astype(int) - [215, 35, 45]) < 3, axis=2).sum() > 20
    assert "tetrahedra (P2)" in text


def test_optimization_row_gives_stresses_in_mpa_and_lengths_in_the_problems_units(tmp_path):
    """The report's "Optimization" row (issue 23): the shelf's ``max_stress = 20e6`` (Pa) reads
    "20 MPa" (it read "2.00000e+07"), its lengths carry the problem's unit, other values stay as
    the file gives them; a plate drawn in inches gets inches."""
    from conftest import plate_problem
    from stressform.report.html import optimization_summary

    row = optimization_summary(load_problem(EXAMPLES_DIR / "shelf.toml"))
    assert row == {"method": "reinforce", "cell_size": "25 mm", "max_stress": "20 MPa", "shell_thickness": "1 mm"}
    path = tmp_path / "r.html"
    write_report(path, title="shelf", problem_summary={"Optimization": row}, metrics_table={}, pictures=[],
                 history=None, timings={}, notes=[])
    text = path.read_text(encoding="utf-8")
    assert "<li>max_stress: 20 MPa</li>" in text and "e+07" not in text
    toml = plate_problem(tmp_path, '[optimize]\nmethod = "truss"\nresolution = 12\nmin_radius = 0.02\n'
                                   'max_stress = 1.5e7\n')
    toml.write_text(toml.read_text().replace('units = "mm"', 'units = "in"'))
    row = optimization_summary(load_problem(toml))
    assert row == {"method": "truss", "resolution": 12, "min_radius": "0.02 in", "max_stress": "15 MPa"}


def test_zone_radii_rows_are_lengths_in_the_problems_units():
    """The metrics table gives the singular and step zones' radii (result.json: metres) in the
    problem's units: 1 mm, not "1.000e-03" without a unit (shelf-small's report before)."""
    from stressform.report.html import metrics_rows

    _, rows = metrics_rows({"verified part": {"regular_zone_radius": 1.964e-3, "step_zone_radius": 1e-3}}, "mm")
    assert [(label, unit, cells) for label, unit, cells in rows] == [
        ("Singular zone radius", "mm", ["1.964"]),
        ("Zone left out around sharp steps / joint creases", "mm", ["1"])]
