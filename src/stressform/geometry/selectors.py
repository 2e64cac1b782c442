"""Evaluate the selectors of DESIGN.md on a surface: each yields a vertex set and a face set.

Geometric selectors (box, plane, sphere, point, vertices, extreme) select the vertices inside and
the faces whose vertices are all selected; face selectors (faces, group, facing) select faces and
their vertices; all_of / any_of / not combine both sets. Positions are in the mesh's units (after
``scale``), or bounding-box fractions when ``relative = true``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..problem import Selector
from .topology import face_normals

# Default plane / extreme tolerance when the file gives none, as a fraction of the bounding-box
# diagonal: well above float round-off of coordinates written with ~7 digits, far below any
# element size a FE mesh would have.
DEFAULT_TOL_FRACTION = 1e-6


@dataclass
class SelectionDomain:
    """What selectors act on. ``V (n,3)`` mesh-unit coordinates; ``F (m,3)`` surface triangles;
    ``candidates (n,) bool`` the vertices that may be selected (a solid's boundary vertices);
    ``face_groups (m,)`` group index per face or None; ``group_names`` their names.

    A solid made from a shell (an extrusion of a mid-surface) carries ``source_domain`` (the
    mid-surface's domain) and ``source (n,)`` or ``(n, k)``, the mid-surface vertices each of its
    vertices comes from (k > 1 after subdivision: an edge midpoint comes from the edge's ends):
    selectors are then evaluated on the mid-surface they were written for, and a solid vertex is
    selected when all its sources are. The wall of a selected free edge is selected whole even where
    the discrete offset tilts it off a symmetry plane.
    """

    V: np.ndarray
    F: np.ndarray
    candidates: np.ndarray | None = None
    face_groups: np.ndarray | None = None
    group_names: tuple[str, ...] = ()
    source_domain: "SelectionDomain | None" = None
    source: np.ndarray | None = None

    def __post_init__(self):
        if self.candidates is None:
            self.candidates = np.zeros(len(self.V), dtype=bool)
            self.candidates[np.unique(self.F)] = True
        used = self.V[self.candidates]
        self.bbox_min, self.bbox_max = used.min(axis=0), used.max(axis=0)
        self.diagonal = float(np.linalg.norm(self.bbox_max - self.bbox_min))
        self._normals = None

    @property
    def normals(self) -> np.ndarray:
        if self._normals is None:
            self._normals = face_normals(self.V, self.F)
        return self._normals


@dataclass
class Selection:
    """``vertices (n,) bool`` and ``faces (m,) bool`` of a domain."""

    vertices: np.ndarray
    faces: np.ndarray


def _position(sel: Selector, dom: SelectionDomain, p) -> np.ndarray:
    p = np.asarray(p, dtype=float)
    return dom.bbox_min + p * (dom.bbox_max - dom.bbox_min) if sel.relative else p


def _length(sel: Selector, dom: SelectionDomain, d: float) -> float:
    return d * dom.diagonal if sel.relative else d


def _tol(sel: Selector, dom: SelectionDomain) -> float:
    return _length(sel, dom, sel.tol) if sel.tol is not None else DEFAULT_TOL_FRACTION * dom.diagonal


def _faces_of(vmask: np.ndarray, F: np.ndarray) -> np.ndarray:
    return vmask[F].all(axis=1)


def _vertices_of(fmask: np.ndarray, F: np.ndarray, n: int) -> np.ndarray:
    v = np.zeros(n, dtype=bool)
    v[F[fmask].ravel()] = True
    return v


def _geometric_distance(sel: Selector, dom: SelectionDomain) -> np.ndarray:
    """Distance (mesh units) of each candidate vertex from the selected region, 0 inside."""
    V = dom.V
    k = sel.kind
    if k == "box":
        lo, hi = _position(sel, dom, sel.params["min"]), _position(sel, dom, sel.params["max"])
        return np.linalg.norm(np.maximum(0.0, np.maximum(lo - V, V - hi)), axis=1)
    if k == "plane":
        n = np.asarray(sel.params["normal"], float)
        n /= np.linalg.norm(n)
        d = np.abs((V - _position(sel, dom, sel.params["point"])) @ n)
        return np.maximum(0.0, d - _tol(sel, dom))
    if k == "sphere":
        c = _position(sel, dom, sel.params["center"])
        return np.maximum(0.0, np.linalg.norm(V - c, axis=1) - _length(sel, dom, sel.params["radius"]))
    if k == "extreme":
        ax = sel.params["axis"]
        x = V[:, ax]
        cand = x[dom.candidates]
        ref = cand.min() if sel.params["side"] == "min" else cand.max()
        return np.maximum(0.0, np.abs(x - ref) - _tol(sel, dom))
    raise AssertionError(k)


def _id_mask(sel: Selector, size: int, one: str, many: str) -> np.ndarray:
    """(size,) bool mask of the ids a vertices / faces selector lists; out-of-range ids are errors."""
    ids = np.asarray(sel.params["ids"])
    if ids.max() >= size:
        raise SelectionError(f"{sel.text}: {one} id {int(ids.max())} out of range (the mesh has {size} {many})")
    mask = np.zeros(size, dtype=bool)
    mask[ids] = True
    return mask


def _numbers(x) -> str:
    return f"{float(x):.4g}" if np.ndim(x) == 0 else "[" + ", ".join(f"{float(v):.4g}" for v in x) + "]"


def _fmt_coords(x, units: str | None) -> str:
    """A distance or position in the domain's coordinates, with the name of their unit."""
    return f"{_numbers(x)} {units or 'mesh units'}"


def select(sel: Selector, dom: SelectionDomain, strict: bool = True, units: str | None = None) -> Selection:
    """Evaluate ``sel`` on ``dom``. With ``strict`` an empty vertex set raises InputError
    whose message says how far the nearest vertex was, in ``units`` (the name of the domain's
    coordinates' unit: the problem's ``geometry.units``); the caller prefixes file and key
    (:func:`select_in` does both)."""
    n, m = len(dom.V), len(dom.F)
    if dom.source_domain is not None:
        src = select(sel, dom.source_domain, strict, units)
        v = src.vertices[dom.source].reshape(n, -1).all(axis=1) & dom.candidates
        return Selection(v, _faces_of(v, dom.F))
    k = sel.kind
    if k == "all":
        v = dom.candidates.copy()
        f = np.ones(m, dtype=bool)
    elif k in ("box", "plane", "sphere", "extreme"):
        dist = _geometric_distance(sel, dom)
        v = (dist <= 0.0) & dom.candidates
        f = _faces_of(v, dom.F)
        if strict and not v.any():
            near = float(dist[dom.candidates].min())
            raise SelectionError(f"{sel.text} selects no vertex (the nearest vertex is "
                                 f"{_fmt_coords(near, units)} away; move it or increase tol)")
    elif k == "point":
        p = _position(sel, dom, sel.params["point"])
        idx = np.flatnonzero(dom.candidates)
        i = idx[np.argmin(np.linalg.norm(dom.V[idx] - p, axis=1))]
        v = np.zeros(n, dtype=bool)
        v[i] = True
        f = np.zeros(m, dtype=bool)
    elif k == "vertices":
        v = _id_mask(sel, n, "vertex", "vertices") & dom.candidates
        f = _faces_of(v, dom.F)
    elif k == "faces":
        f = _id_mask(sel, m, "face", "faces")
        v = _vertices_of(f, dom.F, n)
    elif k == "group":
        name = sel.params["name"]
        if dom.face_groups is None or name not in dom.group_names:
            have = ", ".join(repr(g) for g in dom.group_names) or "none"
            raise SelectionError(f"{sel.text}: no such group in the mesh (groups: {have})")
        f = dom.face_groups == dom.group_names.index(name)
        v = _vertices_of(f, dom.F, n)
    elif k == "facing":
        d = np.asarray(sel.params["direction"], float)
        d /= np.linalg.norm(d)
        cosang = np.clip(dom.normals @ d, -1.0, 1.0)
        f = cosang >= np.cos(np.deg2rad(sel.params["angle"])) - 1e-12
        if strict and not f.any():
            best = float(np.rad2deg(np.arccos(cosang.max())))
            raise SelectionError(f"{sel.text} selects no face (the closest face normal is {best:.1f} deg "
                                 f"from the direction; increase angle)")
        v = _vertices_of(f, dom.F, n)
    elif k in ("all_of", "any_of"):
        parts = [select(c, dom, strict=False) for c in sel.children]
        op = np.logical_and if k == "all_of" else np.logical_or
        v = op.reduce([p.vertices for p in parts])
        f = op.reduce([p.faces for p in parts])
    elif k == "not":
        p = select(sel.children[0], dom, strict=False)
        v = ~p.vertices & dom.candidates
        f = ~p.faces
    else:  # pragma: no cover - parse_selector admits only the kinds above
        raise AssertionError(k)
    if strict and not v.any():
        raise SelectionError(f"{sel.text} selects no vertex; check the selector against the mesh's "
                             f"bounding box {_numbers(dom.bbox_min)} .. "
                             f"{_fmt_coords(dom.bbox_max, units)}")
    return Selection(v, f)


def select_in(problem, sel: Selector, dom: SelectionDomain, where: str) -> Selection:
    """``select`` for a problem's ``where`` (e.g. ``supports[0] 'root'``): its errors name the
    problem file and the key and give lengths in the problem's units."""
    try:
        return select(sel, dom, units=problem.units)
    except SelectionError as e:
        raise SelectionError(f"{problem.path.name}: {where}: {e}") from None


class SelectionError(InputError):
    """A selector that selects nothing or names what does not exist (exit code 2)."""
