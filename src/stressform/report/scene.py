"""The report's interactive 3D scene: the data the page's WebGL viewer draws, as one JSON document.

A scene holds *layers* -- surfaces (a part, its initial design, the verified solid) and line sets
(a truss's members) -- each with the fields it can be coloured by, given per load case (and the
envelope), and the displacement of each case for the deformed shape; the supports and loads of the
problem as markers. Coordinates and lengths are in the problem's units, stresses in MPa, forces in
N (``Scene.field``'s ``unit``). Arrays travel as base64 of little-endian float32 / uint32, so a
report with a 100k-triangle part stays a few MB. Surfaces above ``MAX_VIEW_TRIANGLES`` are
decimated by vertex clustering (``cluster_decimate``) and the layer says so; colour ranges are those
of the full mesh.

``Scene`` collects layers; ``analysis_layer`` adds an :class:`stressform.analysis.Analysis`'s
surface with its stress, displacement and (shells) thickness fields; ``report.html`` embeds
``Scene.to_json()`` and ``viewer_script()`` (three.js, vendored, and the viewer).
"""

from __future__ import annotations

import base64
import json
import re
from importlib import resources

import numpy as np

#: Triangles a surface layer keeps in the view; more are decimated (``cluster_decimate``). With a
#: few fields and cases a layer at this size is about 4 MB of the page, so a report of three layers
#: stays under the issue's ~20 MB.
MAX_VIEW_TRIANGLES = 120_000
#: Bytes of the page one surface layer may take (base64 of its arrays): a layer with many fields
#: and cases is decimated further than ``MAX_VIEW_TRIANGLES`` (``view_triangles``), so three layers,
#: three.js and the pictures stay under the issue's ~20 MB.
MAX_LAYER_BYTES = 5_500_000
#: Members a line layer keeps (the most loaded first); more are left out of the view.
MAX_VIEW_MEMBERS = 60_000
#: Markers drawn per support or load (evenly thinned beyond).
MAX_MARKERS = 60
#: The load-case name of the envelope tab (largest value over the cases).
ENVELOPE = "envelope"
#: Stress colour ranges end at this percentile of the values where the peak (singular at supports
#: and point loads, see ``regular_stress``) is more than ``CLIP_RATIO`` times it.
CLIP_PERCENTILE = 99.0
CLIP_RATIO = 1.5
_LUT_ENTRIES = 64


def b64(a, dtype) -> str:
    """base64 of ``a`` as little-endian ``dtype`` (``"<f4"`` or ``"<u4"``), C order."""
    return base64.b64encode(np.ascontiguousarray(np.asarray(a), dtype=dtype).tobytes()).decode("ascii")


def cluster_decimate(V: np.ndarray, F: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A coarser surface of at most ``max_faces`` triangles by vertex clustering on a uniform grid.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    max_faces : int

    Returns
    -------
    (Vd (k, 3) float64, Fd (md, 3) int64, cluster (n,) int64, kept (md,) int64)
        ``cluster[i]`` is the coarse vertex of vertex i (the mean of its cluster), ``kept`` the
        original face each coarse face stands for (for per-face fields). ``F`` itself (and
        ``cluster = arange``) when it has ``max_faces`` or fewer.
    """
    V, F = np.asarray(V, np.float64), np.asarray(F, np.int64)
    if len(F) <= max_faces:
        return V, F, np.arange(len(V)), np.arange(len(F))
    lo, hi = V.min(axis=0), V.max(axis=0)
    e = V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]
    area = 0.5 * np.linalg.norm(np.cross(*e), axis=1).sum()
    h = np.sqrt(2.0 * area / max_faces)          # a grid cell holds about two coarse triangles
    while True:
        key = np.floor((V - lo) / h).astype(np.int64)
        dims = key.max(axis=0) + 1
        flat = (key[:, 0] * dims[1] + key[:, 1]) * dims[2] + key[:, 2]
        _, cluster = np.unique(flat, return_inverse=True)
        C = cluster[F]
        ok = (C[:, 0] != C[:, 1]) & (C[:, 1] != C[:, 2]) & (C[:, 0] != C[:, 2])
        _, first = np.unique(np.sort(C[ok], axis=1), axis=0, return_index=True)
        kept = np.flatnonzero(ok)[np.sort(first)]
        if len(kept) <= max_faces or h > np.linalg.norm(hi - lo):
            break
        h *= 1.25
    counts = np.bincount(cluster)
    Vd = np.column_stack([np.bincount(cluster, weights=V[:, k]) for k in range(3)]) / counts[:, None]
    return Vd, cluster[F[kept]], cluster, kept


def view_triangles(fields, n_displacements: int, max_faces: int = MAX_VIEW_TRIANGLES,
                   max_bytes: int = MAX_LAYER_BYTES) -> int:
    """Triangles a surface layer keeps: at most ``max_faces``, and no more than fit ``max_bytes`` of
    base64 with its ``fields`` (``add_surface``'s) and ``n_displacements`` displacement arrays, at
    about half a vertex per triangle (a closed or large open mesh)."""
    per_vertex = 12 + 12 * n_displacements          # position, displacements (float32 x 3)
    per_face = 12.0                                 # three uint32 indices
    for f in fields:
        arrays = len(f["values"]) + (1 if "all" not in f["values"] and len(f["values"]) > 1 else 0)  # + envelope
        if f.get("per", "vertex") == "vertex":
            per_vertex += 4 * arrays
        else:
            per_face += 4 * arrays
    bytes_per_face = 4 / 3 * (per_face + 0.5 * per_vertex)
    return int(min(max_faces, max_bytes / bytes_per_face))


def _cluster_values(values: np.ndarray, cluster: np.ndarray, n: int) -> np.ndarray:
    """Per-coarse-vertex values (n,) or (n, 3): the largest magnitude of a scalar over its cluster
    (so peaks stay visible), the mean of a vector."""
    values = np.asarray(values, np.float64)
    if len(cluster) == n and np.array_equal(cluster, np.arange(n)):
        return values
    k = int(cluster.max()) + 1
    if values.ndim == 1:
        out = np.full(k, -np.inf)
        np.maximum.at(out, cluster, values)
        return out
    counts = np.bincount(cluster, minlength=k)[:, None]
    return np.column_stack([np.bincount(cluster, weights=values[:, j], minlength=k) for j in range(values.shape[1])]) / counts


def _clipped_top(arrays) -> float:
    """The top of a clipped colour range: the ``CLIP_PERCENTILE`` of the values, where the largest
    value is more than ``CLIP_RATIO`` times it (else the largest value)."""
    vals = np.concatenate([np.asarray(a, np.float64).ravel() for a in arrays])
    vals = vals[np.isfinite(vals)]
    if not len(vals):
        return 0.0
    top = float(np.percentile(vals, CLIP_PERCENTILE))
    return top if vals.max() > CLIP_RATIO * top > 0 else float(vals.max())


def _finite_range(arrays) -> tuple[float, float]:
    vals = np.concatenate([np.asarray(a, np.float64).ravel() for a in arrays]) if arrays else np.zeros(0)
    vals = vals[np.isfinite(vals)]
    return (float(vals.min()), float(vals.max())) if len(vals) else (0.0, 0.0)


class Scene:
    """The viewer's scene of a report (see the module docstring).

    Parameters
    ----------
    units : str
        The problem's length units (coordinates, displacements, thicknesses).
    cases : sequence of str
        The problem's load cases; with more than one an ``ENVELOPE`` tab is added.
    """

    def __init__(self, units: str, cases=("default",)):
        self.units = units
        self.cases = list(cases) + ([ENVELOPE] if len(cases) > 1 else [])
        self.layers: list[dict] = []
        self.markers: list[dict] = []
        self.notes: list[str] = []

    def _field(self, name: str, unit: str, per: str, values: dict, cmap: str, symmetric: bool, index=None,
               n=None, cluster=None, clip: bool = False, about: str | None = None) -> dict:
        """One field: ``values`` case -> (n,) array, or ``{"all": array}`` for every case; with
        ``clip`` the colour range ends at ``CLIP_PERCENTILE`` where the peak is far above it
        (the field's ``peak`` then gives the field's true maximum); ``about`` says what the values
        are, under the legend (a stress on the shown surface is not the verdict's element maximum)."""
        if "all" not in values and ENVELOPE in self.cases and ENVELOPE not in values:
            stack = np.array([np.abs(v) if symmetric else v for v in values.values()])
            values = {**values, ENVELOPE: stack.max(axis=0)}
        lo, hi = _finite_range(list(values.values()))
        peak = hi
        if clip:            # stress peaks at supports and point loads would leave the rest of the part dark
            hi = min(hi, _clipped_top(list(values.values())))
        if symmetric:
            lo, hi = -max(abs(lo), abs(hi)), max(abs(lo), abs(hi))
        packed = {}
        for case, v in values.items():
            v = np.asarray(v, np.float64)
            if per == "vertex" and cluster is not None:
                v = _cluster_values(v, cluster, n)
            elif index is not None:
                v = v[index]
            packed[case] = b64(v, "<f4")
        return {"name": name, "unit": unit, "per": per, "cmap": cmap, "min": lo, "max": hi,
                "peak": peak if peak > hi else None, "about": about, "values": packed}

    def add_surface(self, name: str, V, F, fields=(), displacement: dict | None = None, visible: bool = True,
                    opacity: float = 1.0, max_faces: int = MAX_VIEW_TRIANGLES) -> dict:
        """Add a surface layer.

        Parameters
        ----------
        V : (n, 3) float64, in the problem's units
        F : (m, 3) int64
        fields : iterable of dict
            Each ``name``, ``unit``, ``per`` ("vertex" or "face"), ``values`` (case -> (n,) / (m,)
            array, or ``{"all": array}``), optional ``cmap`` (a matplotlib colour map, default
            viridis; the page gets 64 entries of each one used) and ``symmetric``
            (a signed field, coloured symmetric about 0) and ``clip`` (a stress: the colour range
            ends below a far peak, ``CLIP_PERCENTILE``) and ``about`` (a line under the legend: what the
            values are).
        displacement : dict, optional
            Case -> (n, 3) displacement in the problem's units (the deformed shape).
        """
        V, F = np.asarray(V, np.float64), np.asarray(F, np.int64)
        used = np.unique(F)
        remap = np.full(len(V), -1, np.int64)
        remap[used] = np.arange(len(used))
        Vu, Fu = V[used], remap[F]
        fields = list(fields)
        Vd, Fd, cluster, kept = cluster_decimate(Vu, Fu, view_triangles(fields, len(displacement or {}), max_faces))
        decimated = len(Fd) < len(Fu)
        layer = {"name": name, "kind": "surface", "visible": visible, "opacity": opacity,
                 "V": b64(Vd, "<f4"), "F": b64(Fd, "<u4"), "vertices": len(Vd), "faces": len(Fd),
                 "decimated": {"from": len(Fu), "to": len(Fd)} if decimated else None, "fields": []}
        for f in fields:
            per = f.get("per", "vertex")
            vals = {c: (np.asarray(v)[used] if per == "vertex" else np.asarray(v)) for c, v in f["values"].items()}
            layer["fields"].append(self._field(f["name"], f.get("unit", ""), per, vals, f.get("cmap", "viridis"),
                                               bool(f.get("symmetric")), index=kept if per == "face" else None,
                                               n=len(Vu), cluster=cluster if decimated else None,
                                               clip=bool(f.get("clip")), about=f.get("about")))
        if displacement:
            layer["displacement"] = {c: b64(_cluster_values(np.asarray(u, np.float64)[used], cluster, len(Vu))
                                            if decimated else np.asarray(u)[used], "<f4")
                                     for c, u in displacement.items()}
            layer["max_displacement"] = float(max(np.linalg.norm(np.asarray(u), axis=1).max() for u in displacement.values()))
        self.layers.append(layer)
        return layer

    def add_lines(self, name: str, P, E, fields=(), visible: bool = True, displacement: dict | None = None) -> dict:
        """Add a line layer: nodes ``P (n, 3)`` (problem units), members ``E (e, 2)``; ``fields``
        as ``add_surface``'s with ``per = "edge"``. Beyond ``MAX_VIEW_MEMBERS`` members the ones
        with the largest first-field magnitude are kept."""
        P, E = np.asarray(P, np.float64), np.asarray(E, np.int64)
        fields = list(fields)
        keep = np.arange(len(E))
        if len(E) > MAX_VIEW_MEMBERS and fields:
            first = np.abs(np.asarray(next(iter(fields[0]["values"].values())), np.float64))
            keep = np.sort(np.argsort(-first)[:MAX_VIEW_MEMBERS])
        layer = {"name": name, "kind": "lines", "visible": visible, "V": b64(P, "<f4"), "E": b64(E[keep], "<u4"),
                 "vertices": len(P), "edges": len(keep),
                 "decimated": {"from": len(E), "to": len(keep)} if len(keep) < len(E) else None, "fields": []}
        for f in fields:
            layer["fields"].append(self._field(f["name"], f.get("unit", ""), "edge", f["values"], f.get("cmap", "viridis"),
                                               bool(f.get("symmetric")), index=keep))
        if displacement:
            layer["displacement"] = {c: b64(u, "<f4") for c, u in displacement.items()}
            layer["max_displacement"] = float(max(np.linalg.norm(np.asarray(u), axis=1).max() for u in displacement.values()))
        self.layers.append(layer)
        return layer

    def add_markers(self, markers: list[dict], to_units: float, cases: dict[str, str] | None = None) -> None:
        """Add ``html.problem_markers``-style markers (SI ``points``, ``kind`` support / load /
        hotspot, ``direction`` for loads); ``to_units`` divides SI lengths; ``cases`` gives each
        load name's case (a load's arrows show on its case's tab and the envelope's)."""
        for m in markers:
            P = np.asarray(m["points"], np.float64).reshape(-1, 3)
            if not len(P):
                continue
            pick = np.unique(np.linspace(0, len(P) - 1, min(len(P), MAX_MARKERS)).round().astype(int))
            entry = {"kind": m["kind"], "name": m.get("name", ""), "P": (P[pick] / to_units).round(9).ravel().tolist()}
            if m.get("direction") is not None:
                D = np.broadcast_to(np.asarray(m["direction"], np.float64), P.shape)[pick]
                D = D / np.maximum(np.linalg.norm(D, axis=1, keepdims=True), 1e-300)
                entry["D"] = D.round(6).ravel().tolist()
            if m["kind"] == "load" and cases:
                entry["case"] = cases.get(m.get("name"))
            self.markers.append(entry)

    def to_json(self) -> str:
        """The scene as JSON with every ``<`` escaped (``\\u003c``), so that no name in it can end or
        comment out the ``<script>`` element it sits in."""
        from .render import colormap_lut

        used = {f["cmap"] for layer in self.layers for f in layer["fields"]}
        doc = {"units": self.units, "cases": self.cases, "layers": self.layers, "markers": self.markers,
               "notes": self.notes,
               "cmaps": {c: colormap_lut(c, _LUT_ENTRIES).ravel().tolist() for c in sorted(used | {"viridis"})}}
        return json.dumps(doc, separators=(",", ":")).replace("<", "\\u003c")


def analysis_layer(scene: Scene, name: str, analysis, problem, source: str = "model", visible: bool = True,
                   fields: tuple[str, ...] = ("von_mises", "displacement", "thickness")) -> dict:
    """Add an analysis's surface (``model.surface``: a shell's mid-surface, a solid's boundary) to
    ``scene``: von Mises stress per case ("<source> stress", MPa), displacement magnitude per case
    and, for shells with a thickness, the wall thickness per face; the displacement of each case
    for the deformed shape. ``fields`` picks which of the three."""
    from ..units import PA_PER_STRESS_UNIT, STRESS_UNIT

    m = analysis.model
    to_units = problem.length_to_si
    point = analysis.fields["point"]
    cases = [c for c in scene.cases if c != ENVELOPE]
    several = len(cases) > 1

    def per_case(key):
        if several and all(f"{key}_{c}" in point for c in cases):
            return {c: point[f"{key}_{c}"] for c in cases}
        return {c: point[key] for c in cases}

    disp = {c: np.asarray(u, np.float64) / to_units for c, u in per_case("displacement").items()}
    out = []
    if "von_mises" in fields:
        vm = {c: np.asarray(v, np.float64) / PA_PER_STRESS_UNIT for c, v in per_case("von_mises").items()}
        if several:
            vm[ENVELOPE] = np.asarray(point["von_mises"], np.float64) / PA_PER_STRESS_UNIT
        out.append({"name": f"von Mises stress ({source})", "unit": STRESS_UNIT, "values": vm, "clip": True,
                    "about": "nodal averages on the surface shown; the verdict (banner) checks the "
                             "element stresses of the whole part"})
    if "displacement" in fields:
        out.append({"name": "displacement", "unit": problem.units, "cmap": "magma",
                    "values": {c: np.linalg.norm(u, axis=1) for c, u in disp.items()}})
    if "thickness" in fields and m.kind == "shell" and m.thickness is not None:   # per element = surface face
        out.append({"name": "wall thickness", "unit": problem.units, "per": "face", "cmap": "cividis",
                    "values": {"all": np.asarray(m.thickness, np.float64) / to_units}})
    return scene.add_surface(name, np.asarray(m.points, np.float64) / to_units, m.surface, out, disp, visible=visible)


def problem_scene(problem, model, verdict: dict | None = None) -> Scene:
    """An empty scene of ``problem`` with its supports and loads on ``model`` (and the places of
    the verdict's failed checks) as markers."""
    from .html import failure_markers, problem_markers

    scene = Scene(problem.units, problem.load_cases)
    scene.add_markers(problem_markers(problem, model) + failure_markers(verdict), problem.length_to_si,
                      {ld.name: ld.case for ld in problem.loads})
    return scene


_EXPORT = re.compile(r"export\s*\{([^}]*)\}\s*;?\s*$")


def three_source() -> str:
    """The vendored three.js module build (``vendor/three.module.min.js``, version in
    ``vendor/THREE-VERSION``) as a plain script that defines ``const THREE`` (its final
    ``export {a as B, ...}`` statement rewritten), so the page inlines it under its CSP with no
    import of any URL."""
    vendor = resources.files("stressform.report") / "vendor"
    src = (vendor / "three.module.min.js").read_text(encoding="utf-8")
    m = _EXPORT.search(src)
    if m is None or re.search(r"(^|[;\n])\s*import[\s{*]", src) or "</script" in src.lower():
        raise RuntimeError("vendor/three.module.min.js: not a single-file module build with one final export "
                           "(re-vendor it: scripts/vendor_three.sh)")
    pairs = []
    for item in m.group(1).split(","):
        local, _, exported = item.strip().partition(" as ")
        pairs.append(f"{(exported or local).strip()}:{local.strip()}")
    return src[:m.start()] + "const THREE={" + ",".join(pairs) + "};\n"


def viewer_script() -> str:
    """The page's module script: three.js, the pieces shared with the serve app (``viewkit.js``),
    then the viewer (``viewer.js``), which reads the scene
    from the ``<script type="application/json" id="stressform-scene">`` element."""
    here = resources.files("stressform.report")
    return three_source() + "".join((here / name).read_text(encoding="utf-8") for name in ("viewkit.js", "viewer.js"))
