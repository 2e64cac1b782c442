"""Contours read from drawings (geometry/drawing.py): SVG shapes and paths against their analytic
areas, transforms, the even-odd rule's holes, PNG tracing of a known disk, and the one-line
errors of bad files (issue 25 item 3)."""

from __future__ import annotations

import numpy as np
import pytest

from stressform.errors import InputError
from stressform.geometry.drawing import DRAWING_TOLERANCE, drawing_contours


def _svg(tmp_path, body: str, name: str = "shape.svg"):
    path = tmp_path / name
    path.write_text(f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 100 100">{body}</svg>')
    return path


def _area(P):
    return 0.5 * np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1])


def _even_odd_area(loops):
    """Area of the even-odd interior of nested, non-crossing loops: each loop's area counted with
    the sign (-1)^depth, depth the number of loops that contain it."""
    total = 0.0
    for i, c in enumerate(loops):
        p = c.mean(axis=0) if i else c[0]
        depth = sum(_inside(p, d) for j, d in enumerate(loops) if j != i)
        total += (-1) ** depth * abs(_area(c))
    return total


def _inside(p, P):
    x, y = p
    A, B = P, np.roll(P, -1, axis=0)
    crosses = (A[:, 1] > y) != (B[:, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = A[:, 0] + (y - A[:, 1]) * (B[:, 0] - A[:, 0]) / (B[:, 1] - A[:, 1])
    return bool(np.sum(crosses & (x < xint)) % 2)


def test_svg_circle_area_and_y_flip(tmp_path):
    """<circle r=20> traced: the polygon's area is pi r^2 within 0.3% (the flattening and the
    Douglas-Peucker tolerance DRAWING_TOLERANCE of the diagonal bound the chord error: a sagitta
    of at most 1e-3 x 56.6 = 0.057 on r = 20 costs at most 2 x 0.057 / 20 = 0.57% of the area, and
    far less in practice); the centre reads with y up (SVG's y points down)."""
    loops = drawing_contours(_svg(tmp_path, '<circle cx="50" cy="30" r="20"/>'))
    assert len(loops) == 1
    assert abs(_area(loops[0])) == pytest.approx(np.pi * 400, rel=3e-3)
    assert np.allclose(loops[0].mean(axis=0), [50, -30], atol=0.2)
    assert DRAWING_TOLERANCE == 1e-3


def test_svg_path_commands_absolute_and_relative(tmp_path):
    """A stadium (a 40 x 20 rectangle with half-disk ends of radius 10) as a path in absolute
    commands (M H A V ... Z) and the same in relative ones (m h a v z): both have the analytic
    area 40 x 20 + pi 10^2 within 0.3%; a cubic and a quadratic Bezier square-ish path closes and
    keeps its control-polygon-bounded area; S and T reflect their control points."""
    exact = 40 * 20 + np.pi * 100
    absolute = '<path d="M 20 10 H 60 A 10 10 0 0 1 60 30 H 20 A 10 10 0 0 1 20 10 Z"/>'
    relative = '<path d="m 20 10 h 40 a 10 10 0 0 1 0 20 h -40 a 10 10 0 0 1 0 -20 z"/>'
    for body in (absolute, relative):
        (loop,) = drawing_contours(_svg(tmp_path, body))
        assert abs(_area(loop)) == pytest.approx(exact, rel=3e-3)
    # L, V and a compact arc flag notation (flags without separators)
    (tri,) = drawing_contours(_svg(tmp_path, '<path d="M0,0L10,0V10z"/>'))
    assert abs(_area(tri)) == pytest.approx(50, rel=1e-12)
    (half,) = drawing_contours(_svg(tmp_path, '<path d="M0 0a5 5 0 01 10 0z"/>'))
    assert abs(_area(half)) == pytest.approx(np.pi * 25 / 2, rel=3e-3)
    # S and T reflect the previous control point: the same curves as the explicit C and Q
    smooth = drawing_contours(_svg(tmp_path, '<path d="M0 0 C 0 -10 10 -10 10 0 S 30 -5 20 20 Z"/>'))[0]
    explicit = drawing_contours(_svg(tmp_path, '<path d="M0 0 C 0 -10 10 -10 10 0 C 10 10 30 -5 20 20 Z"/>'))[0]
    assert np.allclose(smooth, explicit, atol=1e-12)
    smooth = drawing_contours(_svg(tmp_path, '<path d="M0 0 Q 5 -10 10 0 t 10 10 Z"/>'))[0]
    explicit = drawing_contours(_svg(tmp_path, '<path d="M0 0 Q 5 -10 10 0 Q 15 10 20 10 Z"/>'))[0]
    assert np.allclose(smooth, explicit, atol=1e-12)
    # a cubic arch (0,0)-(0,h)-(w,h)-(w,0) closed by its chord encloses 18 w h int t^2 (1 - t)^2 dt = 3/5 w h; a quadratic arch
    # with apex control at height h, 2/3 w (h / 2)
    (arch,) = drawing_contours(_svg(tmp_path, '<path d="M0 0 C 0 -10 10 -10 10 0 Z"/>'))
    assert abs(_area(arch)) == pytest.approx(0.6 * 10 * 10, rel=3e-3)
    (qarch,) = drawing_contours(_svg(tmp_path, '<path d="M0 0 Q 5 -10 10 0 Z"/>'))
    assert abs(_area(qarch)) == pytest.approx(2 / 3 * 10 * 5, rel=3e-3)


def test_svg_shapes_transforms_and_holes(tmp_path):
    """rect (plain and rounded), ellipse, polygon and polyline; transforms on elements and nested
    groups (translate, scale, rotate about a point, matrix); a circle inside a circle is a hole
    under the even-odd rule (area pi (R^2 - r^2)); <line> and <defs> contribute nothing."""
    body = ('<rect x="0" y="0" width="10" height="4"/>'
            '<polygon points="200,0 210,0 210,10"/>'
            '<polyline points="300 0 310 0 310 10"/>'
            '<g transform="scale(2)"><g transform="rotate(90 50 50)"><rect x="40" y="40" width="4" height="2"/></g></g>'
            '<path transform="matrix(1 0 0 1 0 400)" d="M0 0 h 5 v 5 h -5 z"/>'
            '<line x1="0" y1="0" x2="50" y2="50"/>'
            '<defs><circle cx="0" cy="0" r="100"/></defs>')
    loops = drawing_contours(_svg(tmp_path, body))
    areas = sorted(abs(_area(c)) for c in loops)
    assert np.allclose(areas, [25.0, 32.0, 40.0, 50.0, 50.0], rtol=1e-12)
    # curved shapes alone (the simplification is relative to the drawing's size): a rounded rect
    # 100 - (4 - pi) rx^2 and an ellipse pi a b, within 0.3%
    (rr,) = drawing_contours(_svg(tmp_path, '<g transform="translate(100, 0)"><rect width="10" height="10" rx="2"/></g>'))
    assert abs(_area(rr)) == pytest.approx(100 - (4 - np.pi) * 4, rel=3e-3)
    assert rr[:, 0].min() == pytest.approx(100.0, abs=DRAWING_TOLERANCE * 15)
    (el,) = drawing_contours(_svg(tmp_path, '<ellipse cx="0" cy="50" rx="8" ry="3"/>'))
    # the area lost is at most perimeter x tolerance (36 x 0.017 = 0.6, 0.8%)
    assert abs(_area(el)) == pytest.approx(np.pi * 24, rel=8e-3)
    # rotate(90 50 50) maps (x, y) to (100 - y, x): the 4 x 2 rect at (40, 40) spans x in [58, 60];
    # scale(2) outside it: x in [116, 120]
    big = [c for c in loops if abs(abs(_area(c)) - 32.0) < 0.5][0]
    assert big[:, 0].min() == pytest.approx(116.0, abs=1e-9) and big[:, 0].max() == pytest.approx(120.0, abs=1e-9)
    ring = drawing_contours(_svg(tmp_path, '<circle cx="0" cy="0" r="20"/><circle cx="2" cy="0" r="8"/>'))
    assert _even_odd_area(ring) == pytest.approx(np.pi * (400 - 64), rel=3e-3)


def test_png_disk_traced(tmp_path):
    """A black disk of radius 40 px on white (and a transparent margin): find_contours at half
    grey traces it; the contour's area is the analytic pi 40^2 within 1% (the pixel staircase's
    half-grey contour cuts the corners) and its centre is the disk's (y up)."""
    from PIL import Image

    n = 120
    y, x = np.mgrid[0:n, 0:n] + 0.5
    disk = (x - 60) ** 2 + (y - 50) ** 2 <= 40 ** 2
    rgba = np.full((n, n, 4), 255, dtype=np.uint8)
    rgba[disk, :3] = 0
    rgba[:3, :, 3] = 0                  # a transparent strip counts as white
    Image.fromarray(rgba, mode="RGBA").save(tmp_path / "disk.png")
    (loop,) = drawing_contours(tmp_path / "disk.png")
    assert abs(_area(loop)) == pytest.approx(np.pi * 1600, rel=1e-2)
    assert np.allclose(loop.mean(axis=0), [60 - 0.5 + 1, -(50 - 0.5 + 1)], atol=0.6)


def test_shipped_pattern_drawings():
    """The example drawings: engrave-three-holes.svg has three congruent drops (the relative-command
    copy equals the absolute ones to round-off) 120 degrees apart; engrave-crescent.png traces to one
    contour whose area is the crescent's pixel area within 1%."""
    from stressform.examples import EXAMPLES_DIR
    from stressform.methods.engrave.shapes import crescent_image

    drops = drawing_contours(EXAMPLES_DIR / "engrave-three-holes.svg")
    assert len(drops) == 3
    a = [abs(_area(c)) for c in drops]
    assert np.ptp(a) < 1e-9 * a[0]
    centres = np.array([c.mean(axis=0) for c in drops])
    angles = np.sort(np.degrees(np.arctan2(centres[:, 1], centres[:, 0])) % 360)
    assert np.allclose(np.diff(angles), 120.0, atol=1e-6)
    (cres,) = drawing_contours(EXAMPLES_DIR / "engrave-crescent.png")
    assert abs(_area(cres)) == pytest.approx((crescent_image() < 128).sum(), rel=1e-2)


@pytest.mark.parametrize("name, content, words", [
    ("missing.svg", None, "no such file"),
    ("shape.dxf", "0\nSECTION", "an .svg file or a black-and-white .png"),
    ("bad.svg", "<svg><path d='M 0 0 L", "not a readable SVG"),
    ("html.svg", "<html></html>", "not <svg>"),
    ("empty.svg", '<svg xmlns="http://www.w3.org/2000/svg"><line x1="0" y1="0" x2="1" y2="1"/></svg>', "no closed shape"),
    ("cmd.svg", '<svg><path d="M 0 0 X 1 1"/></svg>', "path command 'X'"),
    ("pct.svg", '<svg><circle cx="50%" cy="0" r="3"/></svg>', "give a number"),
    ("tf.svg", '<svg><path transform="perspective(3)" d="M0 0 L1 0 L1 1 Z"/></svg>', "transform"),
    ("white.png", "white", "no dark pixels"),
    ("notpng.png", "not an image", "not a readable PNG"),
])
def test_bad_drawings_one_line_errors(tmp_path, name, content, words):
    """Bad drawings: an InputError (exit 2), one line, naming the file and the key, saying what to
    do."""
    path = tmp_path / name
    if content == "white":
        from PIL import Image
        Image.fromarray(np.full((20, 20), 255, dtype=np.uint8), mode="L").save(path)
    elif content is not None:
        path.write_text(content)
    with pytest.raises(InputError) as err:
        drawing_contours(path)
    msg = str(err.value)
    assert err.value.exit_code == 2 and "\n" not in msg
    assert words in msg and name in msg and "optimize.pattern_file" in msg
