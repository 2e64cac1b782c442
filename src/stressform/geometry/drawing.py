"""Closed planar contours read from a drawing: an SVG file or a black-and-white PNG image.

Used by the customized patterns of ``engrave`` (paper 000 §4.1.3): the pattern is the region the
contours enclose under the **even-odd rule** over all of a drawing's contours, whatever element
they come from (a point is inside when a ray from it crosses an odd number of contour edges), so a
contour inside another is a hole and the SVG ``fill-rule`` attribute is not read.

SVG (:func:`svg_contours`): ``path`` (M L H V C S Q T A Z, absolute and relative), ``polygon``,
``polyline`` (closed, as SVG fills it), ``rect`` (with ``rx`` / ``ry``), ``circle``, ``ellipse``;
``transform`` (matrix, translate, scale, rotate, skewX, skewY) on elements and groups, nested.
Curves and arcs are flattened to polylines; SVG's y axis points down, so y is flipped and the
contours read as the drawing looks. ``line`` encloses nothing and is skipped, as are ``defs``,
``clipPath``, ``mask``, ``symbol``, ``pattern``, ``marker`` and elements with ``display="none"``.
Lengths may carry absolute units (px, mm, ...): they are taken as numbers, the pattern being
normalized by its enclosing circle anyway; percentages are refused.

PNG (:func:`image_contours`): dark pixels (grey value below one half, transparent counts as
white) are the pattern; scikit-image's ``find_contours`` traces the half-grey level, in pixels,
y up.

Every contour is simplified by Douglas-Peucker (``skimage.measure.approximate_polygon``) to
DRAWING_TOLERANCE of the drawing's size and returned as a ``(k, 2) float64`` loop without a
repeated closing point. Errors are one-line InputErrors naming the file and the way out.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["DRAWING_TOLERANCE", "drawing_contours", "image_contours", "svg_contours"]

#: Douglas-Peucker tolerance of the contours, relative to the drawing's bounding-box diagonal:
#: 1e-3 keeps a circle within 0.1 % of its radius scale and its area within 0.1 % (test).
DRAWING_TOLERANCE = 1e-3

#: Segments per cubic / quadratic Bézier before simplification.
CURVE_SEGMENTS = 32

#: Largest angle (radians) per segment of a flattened arc, circle or ellipse.
ARC_STEP = math.pi / 64

#: PNG: contours enclosing fewer pixels than this are speckle and dropped.
MIN_IMAGE_AREA_PX = 4.0

_SKIPPED = {"defs", "clipPath", "mask", "symbol", "pattern", "marker", "metadata", "title", "desc", "style",
            "linearGradient", "radialGradient", "filter", "script"}
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_UNITS = {"", "px", "pt", "pc", "mm", "cm", "in", "em", "ex"}


def drawing_contours(path: str | Path, key: str = "optimize.pattern_file") -> list[np.ndarray]:
    """Contours ``[(k_i, 2) float64]`` of an ``.svg`` or ``.png`` drawing (see the module notes).

    InputError (one line, naming ``path`` and ``key``) when the file is missing, of another type,
    unreadable, or encloses no area.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{key}: {path}: no such file; give the path of an .svg or .png drawing, relative to "
                         "the problem file")
    suffix = path.suffix.lower()
    if suffix == ".svg":
        loops = svg_contours(path, key)
    elif suffix == ".png":
        loops = image_contours(path, key)
    else:
        raise InputError(f"{key}: {path.name}: a drawing is an .svg file or a black-and-white .png image, "
                         f"not '{path.suffix}'")
    return _simplified(loops, path, key)


def _simplified(loops, path, key) -> list[np.ndarray]:
    from skimage.measure import approximate_polygon

    loops = [np.asarray(c, dtype=np.float64) for c in loops if len(c) >= 3]
    if not loops:
        raise InputError(f"{key}: {path.name}: the drawing has no closed shape with an area; draw filled "
                         "paths, polygons, rects, circles or ellipses (or dark pixels in a PNG)")
    P = np.concatenate(loops)
    if not np.all(np.isfinite(P)):
        raise InputError(f"{key}: {path.name}: the drawing has coordinates that are not finite numbers")
    tol = DRAWING_TOLERANCE * float(np.linalg.norm(P.max(axis=0) - P.min(axis=0)))
    out = []
    for c in loops:
        closed = np.r_[c, c[:1]]
        s = approximate_polygon(closed, tolerance=tol)
        s = s[:-1] if len(s) > 1 and np.allclose(s[0], s[-1]) else s
        if len(s) >= 3 and abs(_area(s)) > tol * tol:
            out.append(np.ascontiguousarray(s))
    if not out:
        raise InputError(f"{key}: {path.name}: the drawing's shapes enclose no area; draw filled shapes")
    return out


def _area(P: np.ndarray) -> float:
    """Signed (shoelace) area of the closed polygon ``P (k, 2)``, positive counter-clockwise."""
    return 0.5 * float(np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1]))


# ---------------------------------------------------------------------------------------------
# PNG


def image_contours(path: Path, key: str = "optimize.pattern_file") -> list[np.ndarray]:
    """Contours (pixels, x right, y up) of the dark region of a PNG image: grey below 0.5 (after
    compositing transparency onto white) is the pattern; ``skimage.measure.find_contours`` at 0.5 on
    the image padded by one white pixel, so every contour closes. Speckles under MIN_IMAGE_AREA_PX
    are dropped."""
    from PIL import Image, UnidentifiedImageError
    from skimage.measure import find_contours

    try:
        with Image.open(path) as im:
            im.load()
            rgba = np.asarray(im.convert("RGBA"), dtype=np.float64) / 255.0
    except (UnidentifiedImageError, OSError, ValueError) as e:
        raise InputError(f"{key}: {path.name}: not a readable PNG image ({e}); save the drawing as PNG") from None
    grey = rgba[..., :3] @ np.array([0.299, 0.587, 0.114])
    grey = grey * rgba[..., 3] + (1.0 - rgba[..., 3])          # transparent -> white
    dark = np.pad((grey < 0.5).astype(np.float64), 1)
    if not dark.any():
        raise InputError(f"{key}: {path.name}: the image has no dark pixels; draw the pattern in black on white")
    if dark[1:-1, 1:-1].all():
        raise InputError(f"{key}: {path.name}: the image is dark everywhere; draw the pattern in black on white")
    loops = []
    for c in find_contours(dark, 0.5):
        xy = np.column_stack([c[:, 1], -c[:, 0]])
        if len(xy) > 1 and np.allclose(xy[0], xy[-1]):
            xy = xy[:-1]
        if len(xy) >= 3 and abs(_area(xy)) >= MIN_IMAGE_AREA_PX:
            loops.append(xy)
    if not loops:
        raise InputError(f"{key}: {path.name}: the image's dark regions are all smaller than "
                         f"{MIN_IMAGE_AREA_PX:g} pixels; draw a larger pattern")
    return loops


# ---------------------------------------------------------------------------------------------
# SVG


def _tag(el) -> str:
    return el.tag.rsplit("}", 1)[-1] if isinstance(el.tag, str) else ""


def _length(el, name: str, file: str, key: str, default: float | None = 0.0) -> float:
    raw = el.get(name)
    if raw is None:
        if default is None:
            raise InputError(f"{key}: {file}: <{_tag(el)}> has no '{name}'; give it")
        return default
    m = re.fullmatch(r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([a-z%]*)\s*", raw)
    if m is None or m.group(2) not in _UNITS:
        raise InputError(f"{key}: {file}: <{_tag(el)} {name}=\"{raw}\">: give a number (percentages and "
                         "other relative lengths are not read)")
    return float(m.group(1))


def _transform(text: str | None, file: str, key: str) -> np.ndarray:
    """The 3 x 3 affine matrix of an SVG ``transform`` list (applied right to left)."""
    M = np.eye(3)
    if not text:
        return M
    pos = 0
    for m in re.finditer(r"\s*,?\s*(matrix|translate|scale|rotate|skewX|skewY)\s*\(([^)]*)\)", text):
        if m.start() != pos:
            break
        pos = m.end()
        name, args = m.group(1), [float(v) for v in _NUMBER.findall(m.group(2))]
        T = np.eye(3)
        n = len(args)
        if name == "matrix" and n == 6:
            T[:2, :] = np.array(args).reshape(3, 2).T
        elif name == "translate" and n in (1, 2):
            T[0, 2], T[1, 2] = args[0], args[1] if n == 2 else 0.0
        elif name == "scale" and n in (1, 2):
            T[0, 0], T[1, 1] = args[0], args[1] if n == 2 else args[0]
        elif name == "rotate" and n in (1, 3):
            a = math.radians(args[0])
            R = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
            if n == 3:
                cx, cy = args[1], args[2]
                R = np.array([[1, 0, cx], [0, 1, cy], [0, 0, 1.0]]) @ R @ np.array([[1, 0, -cx], [0, 1, -cy], [0, 0, 1.0]])
            T = R
        elif name == "skewX" and n == 1:
            T[0, 1] = math.tan(math.radians(args[0]))
        elif name == "skewY" and n == 1:
            T[1, 0] = math.tan(math.radians(args[0]))
        else:
            raise InputError(f"{key}: {file}: transform \"{text.strip()}\": {name} takes other arguments; "
                             "fix the transform")
        M = M @ T
    if text[pos:].strip(" ,\t\n"):
        raise InputError(f"{key}: {file}: transform \"{text.strip()}\" is not read; use matrix, translate, scale, "
                         "rotate, skewX or skewY")
    return M


class _Scanner:
    """Reads the numbers and flags of a path's ``d`` (flags may be written without separators)."""

    def __init__(self, d: str, file: str, key: str):
        self.d, self.i, self.file, self.key = d, 0, file, key

    def _skip(self):
        while self.i < len(self.d) and self.d[self.i] in " \t\r\n,":
            self.i += 1

    def command(self) -> str | None:
        self._skip()
        if self.i < len(self.d) and self.d[self.i].isalpha():
            self.i += 1
            return self.d[self.i - 1]
        return None

    def at_number(self) -> bool:
        self._skip()
        return self.i < len(self.d) and (self.d[self.i] in "+-." or self.d[self.i].isdigit())

    def done(self) -> bool:
        self._skip()
        return self.i >= len(self.d)

    def number(self) -> float:
        self._skip()
        m = _NUMBER.match(self.d, self.i)
        if m is None:
            raise InputError(f"{self.key}: {self.file}: path data \"{self.d[max(0, self.i - 10):self.i + 10]}\": "
                             "expected a number; fix the path's d attribute")
        self.i = m.end()
        return float(m.group(0))

    def flag(self) -> bool:
        self._skip()
        if self.i < len(self.d) and self.d[self.i] in "01":
            self.i += 1
            return self.d[self.i - 1] == "1"
        raise InputError(f"{self.key}: {self.file}: path data: an arc flag must be 0 or 1; fix the path's d attribute")


def _cubic(p0, p1, p2, p3) -> np.ndarray:
    t = np.linspace(0.0, 1.0, CURVE_SEGMENTS + 1)[1:, None]
    s = 1.0 - t
    return s ** 3 * p0 + 3 * s * s * t * p1 + 3 * s * t * t * p2 + t ** 3 * p3


def _quadratic(p0, p1, p2) -> np.ndarray:
    t = np.linspace(0.0, 1.0, CURVE_SEGMENTS + 1)[1:, None]
    s = 1.0 - t
    return s * s * p0 + 2 * s * t * p1 + t * t * p2


def _arc(p0, rx, ry, phi_deg, large, sweep, p1) -> np.ndarray:
    """Points after ``p0`` of the elliptical arc to ``p1`` (SVG 1.1 implementation notes F.6.5:
    endpoint to centre parametrization, radii scaled up when too small)."""
    if np.allclose(p0, p1):
        return np.empty((0, 2))
    rx, ry = abs(rx), abs(ry)
    if rx == 0 or ry == 0:
        return p1[None]
    phi = math.radians(phi_deg)
    c, s = math.cos(phi), math.sin(phi)
    dx, dy = 0.5 * (p0 - p1)
    x1, y1 = c * dx + s * dy, -s * dx + c * dy
    lam = (x1 / rx) ** 2 + (y1 / ry) ** 2
    if lam > 1:
        rx, ry = rx * math.sqrt(lam), ry * math.sqrt(lam)
    num = rx * rx * ry * ry - rx * rx * y1 * y1 - ry * ry * x1 * x1
    den = rx * rx * y1 * y1 + ry * ry * x1 * x1
    k = math.sqrt(max(num, 0.0) / den) * (-1.0 if large == sweep else 1.0)
    cx1, cy1 = k * rx * y1 / ry, -k * ry * x1 / rx
    centre = np.array([c * cx1 - s * cy1, s * cx1 + c * cy1]) + 0.5 * (p0 + p1)
    th0 = math.atan2((y1 - cy1) / ry, (x1 - cx1) / rx)
    th1 = math.atan2((-y1 - cy1) / ry, (-x1 - cx1) / rx)
    dth = th1 - th0
    if sweep and dth < 0:
        dth += 2 * math.pi
    elif not sweep and dth > 0:
        dth -= 2 * math.pi
    n = max(2, int(math.ceil(abs(dth) / ARC_STEP)))
    th = th0 + dth * np.linspace(0.0, 1.0, n + 1)[1:]
    ex, ey = rx * np.cos(th), ry * np.sin(th)
    pts = np.column_stack([c * ex - s * ey, s * ex + c * ey]) + centre
    pts[-1] = p1
    return pts


def _path_loops(d: str, file: str, key: str) -> list[np.ndarray]:
    """Subpaths of a path's ``d`` as point arrays (each closed implicitly, as SVG fills it)."""
    sc = _Scanner(d, file, key)
    loops, cur = [], []
    pos = np.zeros(2)
    start = np.zeros(2)
    last_ctrl, last_cmd = None, ""
    cmd = None
    while not sc.done():
        c = sc.command()
        if c is not None:
            cmd = c
            if cmd not in "MmLlHhVvCcSsQqTtAaZz":
                raise InputError(f"{key}: {file}: path command '{cmd}' is not SVG; fix the path's d attribute")
        elif cmd is None:
            raise InputError(f"{key}: {file}: path data must start with a command (M); fix the path's d attribute")
        elif not sc.at_number():
            raise InputError(f"{key}: {file}: path data near \"{d[sc.i:sc.i + 10]}\" is not read; fix the "
                             "path's d attribute")
        rel = cmd.islower()
        C = cmd.upper()
        base = pos if rel else np.zeros(2)
        if C == "Z":
            if cur:
                loops.append(np.array(cur))
            cur, pos = [], start.copy()
            last_ctrl, last_cmd = None, "Z"
            continue
        if C == "M":
            if cur:
                loops.append(np.array(cur))
            pos = base + np.array([sc.number(), sc.number()])
            start = pos.copy()
            cur = [pos.copy()]
            cmd = "l" if rel else "L"            # later pairs are line-tos
            last_ctrl, last_cmd = None, "M"
            continue
        if not cur:
            cur = [pos.copy()]
        if C == "L":
            pts = (base + np.array([sc.number(), sc.number()]))[None]
        elif C == "H":
            x = sc.number() + (pos[0] if rel else 0.0)
            pts = np.array([[x, pos[1]]])
        elif C == "V":
            y = sc.number() + (pos[1] if rel else 0.0)
            pts = np.array([[pos[0], y]])
        elif C in "CS":
            if C == "C":
                p1 = base + np.array([sc.number(), sc.number()])
            else:
                p1 = 2 * pos - last_ctrl if last_cmd in "CS" and last_ctrl is not None else pos.copy()
            p2 = base + np.array([sc.number(), sc.number()])
            p3 = base + np.array([sc.number(), sc.number()])
            pts, last_ctrl = _cubic(pos, p1, p2, p3), p2
        elif C in "QT":
            if C == "Q":
                p1 = base + np.array([sc.number(), sc.number()])
            else:
                p1 = 2 * pos - last_ctrl if last_cmd in "QT" and last_ctrl is not None else pos.copy()
            p2 = base + np.array([sc.number(), sc.number()])
            pts, last_ctrl = _quadratic(pos, p1, p2), p1
        else:  # A
            rx, ry, rot = sc.number(), sc.number(), sc.number()
            large, sweep = sc.flag(), sc.flag()
            p1 = base + np.array([sc.number(), sc.number()])
            pts = _arc(pos, rx, ry, rot, large, sweep, p1)
        if C not in "CSQT":
            last_ctrl = None
        last_cmd = C
        if len(pts):
            cur.extend(pts)
            pos = pts[-1].copy()
    if cur:
        loops.append(np.array(cur))
    return loops


def _ellipse(cx, cy, rx, ry) -> np.ndarray:
    n = max(16, int(math.ceil(2 * math.pi / ARC_STEP)))
    th = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    return np.column_stack([cx + rx * np.cos(th), cy + ry * np.sin(th)])


def _rect(x, y, w, h, rx, ry) -> np.ndarray:
    if rx <= 0 and ry <= 0:
        return np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]])
    rx, ry = (rx if rx > 0 else ry), (ry if ry > 0 else rx)
    rx, ry = min(rx, 0.5 * w), min(ry, 0.5 * h)
    q = max(4, int(math.ceil(0.5 * math.pi / ARC_STEP)))
    th = np.linspace(0.0, 0.5 * math.pi, q + 1)
    corners = [(x + w - rx, y + h - ry, 0.0), (x + rx, y + h - ry, 0.5), (x + rx, y + ry, 1.0), (x + w - rx, y + ry, 1.5)]
    pts = [np.column_stack([cx + rx * np.cos(th + k * math.pi), cy + ry * np.sin(th + k * math.pi)])
           for cx, cy, k in corners]
    return np.concatenate(pts)


def _shape_loops(el, file: str, key: str) -> list[np.ndarray]:
    tag = _tag(el)
    L = lambda name, default=0.0: _length(el, name, file, key, default)
    if tag == "path":
        return _path_loops(el.get("d", ""), file, key)
    if tag in ("polygon", "polyline"):
        vals = [float(v) for v in _NUMBER.findall(el.get("points", ""))]
        if len(vals) % 2:
            raise InputError(f"{key}: {file}: <{tag}> has an odd number of coordinates in 'points'; fix it")
        return [np.array(vals).reshape(-1, 2)]
    if tag == "rect":
        w, h = L("width", None), L("height", None)
        if w <= 0 or h <= 0:
            return []
        rx, ry = L("rx"), L("ry")
        return [_rect(L("x"), L("y"), w, h, rx, ry)]
    if tag == "circle":
        r = L("r", None)
        return [_ellipse(L("cx"), L("cy"), r, r)] if r > 0 else []
    if tag == "ellipse":
        rx, ry = L("rx", None), L("ry", None)
        return [_ellipse(L("cx"), L("cy"), rx, ry)] if rx > 0 and ry > 0 else []
    return []


def svg_contours(path: Path, key: str = "optimize.pattern_file") -> list[np.ndarray]:
    """Contours of the shapes of an SVG file, transforms applied, y flipped (y up), each a
    ``(k, 2)`` array in the drawing's user units (curves flattened, not yet simplified)."""
    file = path.name
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError, UnicodeDecodeError) as e:
        raise InputError(f"{key}: {file}: not a readable SVG (XML) file ({e}); save the drawing as plain SVG") from None
    if _tag(root) != "svg":
        raise InputError(f"{key}: {file}: the root element is <{_tag(root)}>, not <svg>; save the drawing as SVG")
    loops: list[np.ndarray] = []

    def walk(el, M):
        tag = _tag(el)
        if tag in _SKIPPED or el.get("display") == "none":
            return
        M = M @ _transform(el.get("transform"), file, key)
        for c in _shape_loops(el, file, key):
            c = np.asarray(c, dtype=np.float64)
            if len(c) > 1 and np.allclose(c[0], c[-1]):
                c = c[:-1]
            if len(c) >= 3:
                xy = c @ M[:2, :2].T + M[:2, 2]
                loops.append(np.column_stack([xy[:, 0], -xy[:, 1]]))
        for child in el:
            walk(child, M)

    walk(root, np.eye(3))
    return loops
