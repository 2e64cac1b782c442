"""Reading and writing meshes: triangle surfaces and tetrahedral solids.

``read_mesh`` returns a :class:`Mesh` whose arrays are exactly what the file holds, 0-based,
with polygons fan-triangulated: no vertex merging, no removal of unused vertices, no reorientation
(that is :func:`stressform.geometry.repair.repair_mesh`'s job). Every failure is an
:class:`~stressform.errors.InputError` whose one-line message names the file.

Formats
-------
Surfaces: OBJ (own parser, so that ``g``/``o`` groups become ``face_groups``), STL, PLY, OFF and
3MF (via trimesh). Tetrahedra: MSH (gmsh) and VTU, plus Medit ``.mesh`` (the format of the paper
004 test cases), via meshio; a file of these kinds with only triangles is read as a surface.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import zipfile
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stressform.errors import InputError
from stressform.units import METRES_3MF, UNITS_3MF, UNITS_TO_METRES

__all__ = ["Mesh", "read_mesh", "write_mesh", "SURFACE_FORMATS", "VOLUME_FORMATS", "WRITE_FORMATS"]

#: Extensions read as triangle surfaces.
SURFACE_FORMATS = (".stl", ".obj", ".ply", ".off", ".3mf")
#: Extensions read with meshio (tetrahedra, or triangles when the file holds no tetrahedra).
VOLUME_FORMATS = (".msh", ".vtu", ".mesh")
#: Extensions :func:`write_mesh` writes.
WRITE_FORMATS = (".stl", ".obj", ".ply", ".off", ".3mf")

#: Name of the group of OBJ faces that come before any ``g``/``o`` statement (the OBJ default).
OBJ_DEFAULT_GROUP = "default"


@dataclass
class Mesh:
    """A mesh as read from a file.

    Attributes
    ----------
    vertices : (n, 3) float64
        Point coordinates, in the file's units.
    faces : (m, 3) int64 or None
        Surface triangles (polygons fan-triangulated). ``None`` for a tetrahedral mesh that
        stores no boundary triangles.
    tets : (k, 4) or (k, 10) int64 or None
        Tetrahedra; 10-node ones in meshio/VTK node order (corners 0-3, then mid-edge nodes of
        edges 01, 12, 20, 03, 13, 23). ``None`` for a surface.
    face_groups : (m,) int64 or None
        Index into ``group_names`` for each face (OBJ ``g``/``o``, 3MF objects, gmsh physical
        groups); ``None`` when the file has no groups.
    group_names : list of str
        Names of the groups, in order of first appearance.
    source : Path
        The file read.
    unit : str or None
        The length unit the file declares (3MF ``<model unit=...>``: micron, millimeter,
        centimeter, inch, foot, meter); None for formats without one. Coordinates are as stored,
        not converted (see :func:`check_unit`).
    """

    vertices: np.ndarray
    faces: np.ndarray | None
    tets: np.ndarray | None = None
    face_groups: np.ndarray | None = None
    group_names: list[str] = field(default_factory=list)
    source: Path = Path()
    unit: str | None = None


def check_unit(mesh: Mesh, units: str, scale: float = 1.0) -> None:
    """InputError when ``mesh`` declares a length unit (3MF, or a VTU written by stressform) that
    its coordinates times ``scale`` do not turn into ``units`` (the problem's ``geometry.units``)."""
    if mesh.unit is None:
        return
    declared = METRES_3MF.get(mesh.unit)
    if declared is not None and math.isclose(declared, scale * UNITS_TO_METRES[units]):
        return
    fits = next((k for k, v in UNITS_3MF.items() if v == mesh.unit), None)
    hint = (f"set geometry.units = \"{fits}\"" + (" and drop geometry.scale" if scale != 1 else "") if fits
            else f"set geometry.scale = {declared / UNITS_TO_METRES[units]:.6g}" if declared
            else "re-export it in one of micron millimeter centimeter inch foot meter")
    raise InputError(f"mesh file '{mesh.source}' declares unit \"{mesh.unit}\" but geometry.units is "
                     f"\"{units}\"" + (f" with geometry.scale = {scale:g}" if scale != 1 else "") + f"; {hint}")


def _supported_list() -> str:
    return (" ".join(SURFACE_FORMATS) + " (surfaces), " + " ".join(VOLUME_FORMATS)
            + " (tetrahedra)")


def read_mesh(path: str | os.PathLike) -> Mesh:
    """Read a surface or tetrahedral mesh.

    Parameters
    ----------
    path : str or path-like
        File to read; the extension (case-insensitive) picks the reader.

    Returns
    -------
    mesh : Mesh
        With ``vertices (n, 3) float64`` and ``faces (m, 3) int64`` for a surface, or ``tets``
        (and ``faces`` only if the file also stores triangles) for a volume mesh.

    Raises
    ------
    InputError
        Missing file, unsupported extension, unreadable or corrupt content, non-finite
        coordinates, indices out of range, or no faces / tetrahedra at all.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"mesh file '{path}' not found (relative to the problem file)")
    if not path.is_file():
        raise InputError(f"mesh file '{path}' is not a file; give the path of a mesh file")
    ext = path.suffix.lower()
    if ext == ".obj":
        mesh = _read_obj(path)
    elif ext in SURFACE_FORMATS:
        mesh = _read_with_trimesh(path, ext)
    elif ext in VOLUME_FORMATS:
        mesh = _read_with_meshio(path, ext)
    else:
        raise InputError(f"mesh file '{path}' has unsupported extension '{path.suffix}'; "
                         f"supported: {_supported_list()}")
    _validate(mesh, path)
    return mesh


def _validate(mesh: Mesh, path: Path) -> None:
    """Common checks of every reader's result; raise InputError naming ``path``."""
    V = mesh.vertices
    if V.ndim != 2 or V.shape[1] != 3:
        raise InputError(f"mesh file '{path}' does not hold 3-D points (got shape {V.shape})")
    if not np.all(np.isfinite(V)):
        bad = int(np.count_nonzero(~np.isfinite(V).all(axis=1)))
        raise InputError(f"mesh file '{path}' has {bad} vertices with non-finite coordinates; "
                         "fix or re-export the mesh")
    n = len(V)
    nf = 0 if mesh.faces is None else len(mesh.faces)
    nt = 0 if mesh.tets is None else len(mesh.tets)
    if nf == 0 and nt == 0:
        raise InputError(f"mesh file '{path}' has no faces; check that it is a non-empty mesh")
    for name, cells in (("face", mesh.faces), ("tetrahedron", mesh.tets)):
        if cells is not None and len(cells) and (cells.min() < 0 or cells.max() >= n):
            raise InputError(f"mesh file '{path}': a {name} refers to vertex "
                             f"{int(cells.max()) if cells.max() >= n else int(cells.min())} "
                             f"but the file has {n} vertices (0-based); fix or re-export the mesh")


# ----------------------------------------------------------------------------------------------
# OBJ
# ----------------------------------------------------------------------------------------------

def _fan(polygons: np.ndarray, sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fan-triangulate polygons stored flat.

    ``polygons (sum(sizes),)`` vertex indices, ``sizes (p,)`` corners per polygon (>= 3).
    Returns ``F (sum(sizes - 2), 3)`` and ``owner (sum(sizes - 2),)`` (polygon of each triangle).
    Triangle ``j`` of a polygon ``(p0, ..., pk)`` is ``(p0, p_{j+1}, p_{j+2})``, which keeps the
    polygon's orientation; it is exact for convex polygons (all quads of a usual mesh).
    """
    start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    tri_count = sizes - 2
    owner = np.repeat(np.arange(len(sizes)), tri_count)
    j = np.arange(tri_count.sum()) - np.repeat(np.cumsum(tri_count) - tri_count, tri_count)
    s = start[owner]
    F = np.column_stack([polygons[s], polygons[s + j + 1], polygons[s + j + 2]])
    return F.astype(np.int64), owner


def _read_obj(path: Path) -> Mesh:
    """Parse ``v``, ``f``, ``g`` and ``o`` lines of a Wavefront OBJ file.

    Face corners may be ``v``, ``v/vt``, ``v//vn`` or ``v/vt/vn``; negative indices count back
    from the last vertex defined so far. Texture coordinates, normals, materials, lines and
    smoothing groups are ignored. A face's group is the name of the last ``g`` or ``o`` statement
    before it (``g`` with several names: the names joined by a space). The single pass over lines
    is Python (a text format); number conversion is done on whole arrays.
    """
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"mesh file '{path}' could not be read: {exc.strerror or exc}") from None
    if "\x00" in text:
        raise InputError(f"mesh file '{path}' is binary, not a text OBJ file; "
                         "re-export it as OBJ or use another extension")
    text = text.replace("\\\n", " ")                      # line continuations
    v_rows: list[list[str]] = []
    corners: list[str] = []
    sizes: list[int] = []
    face_vcount: list[int] = []                           # vertices defined before each face
    face_group: list[int] = []
    face_line: list[int] = []
    group_ids: dict[str, int] = {}
    current = -1                                          # no group statement seen yet
    for lineno, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        key = parts[0]
        if key == "v":
            if len(parts) < 4:
                raise InputError(f"mesh file '{path}' line {lineno}: vertex needs 3 coordinates; "
                                 "fix or re-export the mesh")
            v_rows.append(parts[1:4])
        elif key == "f":
            if len(parts) < 4:
                raise InputError(f"mesh file '{path}' line {lineno}: face needs at least 3 "
                                 "vertices; fix or re-export the mesh")
            corners.extend(p.split("/", 1)[0] for p in parts[1:])
            sizes.append(len(parts) - 1)
            face_vcount.append(len(v_rows))
            face_group.append(current)
            face_line.append(lineno)
        elif key in ("g", "o"):
            name = " ".join(parts[1:]) or OBJ_DEFAULT_GROUP
            current = group_ids.setdefault(name, len(group_ids))
    try:
        V = np.array(v_rows, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        raise InputError(f"mesh file '{path}' has a vertex with a non-numeric coordinate; "
                         "fix or re-export the mesh") from None
    if not sizes:
        raise InputError(f"mesh file '{path}' has no faces; check that it is a non-empty mesh")
    try:
        idx = np.array(corners, dtype=np.int64)
    except ValueError:
        raise InputError(f"mesh file '{path}' has a face with a non-integer vertex index; "
                         "fix or re-export the mesh") from None
    sizes_a = np.array(sizes, dtype=np.int64)
    vcount = np.repeat(np.array(face_vcount, dtype=np.int64), sizes_a)
    absolute = np.where(idx < 0, vcount + idx, idx - 1)
    bad = (idx == 0) | (absolute < 0) | (absolute >= len(V))
    if np.any(bad):
        first = int(np.flatnonzero(bad)[0])
        poly = int(np.searchsorted(np.cumsum(sizes_a), first, side="right"))
        raise InputError(f"mesh file '{path}' line {face_line[poly]}: face refers to vertex "
                         f"{int(idx[first])} but only {int(vcount[first])} vertices are defined "
                         "before it; fix or re-export the mesh")
    F, owner = _fan(absolute, sizes_a)
    groups = np.array(face_group, dtype=np.int64)[owner]
    if not group_ids:
        return Mesh(V, F, None, None, [], path)
    names = list(group_ids)
    if np.any(groups < 0):                                # faces before the first g/o
        if OBJ_DEFAULT_GROUP in group_ids:
            groups[groups < 0] = group_ids[OBJ_DEFAULT_GROUP]
        else:
            names.append(OBJ_DEFAULT_GROUP)
            groups[groups < 0] = len(names) - 1
    # Renumber groups in order of first appearance among the faces; drop groups with no face.
    used, first = np.unique(groups, return_index=True)
    order = used[np.argsort(first)]
    remap = np.full(len(names), -1, dtype=np.int64)
    remap[order] = np.arange(len(order))
    return Mesh(V, F, None, remap[groups], [names[g] for g in order], path)


# ----------------------------------------------------------------------------------------------
# trimesh formats
# ----------------------------------------------------------------------------------------------

def _read_with_trimesh(path: Path, ext: str) -> Mesh:
    """STL, PLY, OFF, 3MF via trimesh, unprocessed; a Scene becomes one mesh with one group per
    placed geometry (its node name)."""
    import trimesh

    try:
        loaded = trimesh.load(str(path), file_type=ext[1:], process=False)
    except ImportError as exc:  # trimesh imports optional packages on demand
        if ext == ".3mf":
            found = re.search(r"named '([\w.]+)'", str(exc))
            package = exc.name or (found.group(1) if found else "networkx")
            raise InputError(f"mesh file '{path}': reading 3MF needs the optional package "
                             f"'{package}' (pip install {package}); or export the part as STL "
                             "or OBJ") from None
        # e.g. charset detection of a file that is neither binary nor text STL/OFF
        raise InputError(f"mesh file '{path}' could not be read as {ext[1:].upper()}: "
                         "unrecognized content; fix or re-export the mesh") from None
    except Exception as exc:  # trimesh raises many types for corrupt files
        raise InputError(f"mesh file '{path}' could not be read as {ext[1:].upper()}: "
                         f"{_one_line(exc)}; fix or re-export the mesh") from None
    unit = None
    if ext == ".3mf":
        unit = str((getattr(loaded, "metadata", None) or {}).get("units") or "millimeter")  # the spec's default
        unit = {"millimeters": "millimeter"}.get(unit, unit)
    if isinstance(loaded, trimesh.Scene):
        parts_V, parts_F, names = [], [], []
        offset = 0
        for node in loaded.graph.nodes_geometry:
            transform, geom_name = loaded.graph[node]
            geom = loaded.geometry.get(geom_name)
            if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
                continue
            parts_V.append(trimesh.transform_points(np.asarray(geom.vertices, np.float64),
                                                    transform))
            parts_F.append(np.asarray(geom.faces, np.int64) + offset)
            names.append(str(node))
            offset += len(geom.vertices)
        if not parts_F:
            raise InputError(f"mesh file '{path}' has no faces; check that it is a non-empty mesh")
        sizes = [len(f) for f in parts_F]
        groups = np.repeat(np.arange(len(sizes), dtype=np.int64), sizes)
        return Mesh(np.vstack(parts_V), np.vstack(parts_F), None,
                    groups if len(names) > 1 else None, names if len(names) > 1 else [], path, unit)
    if not isinstance(loaded, trimesh.Trimesh):
        raise InputError(f"mesh file '{path}' holds no triangle surface "
                         f"(trimesh read a {type(loaded).__name__}); re-export it as a mesh")
    V = np.asarray(loaded.vertices, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(loaded.faces, dtype=np.int64).reshape(-1, 3)
    return Mesh(V.copy(), F.copy(), None, None, [], path, unit)


def _one_line(exc: BaseException) -> str:
    """The exception's message on one line, without a final full stop, at most 200 characters."""
    text = " ".join(str(exc).split()).rstrip(".") or type(exc).__name__
    return text if len(text) <= 200 else text[:197] + "..."


# ----------------------------------------------------------------------------------------------
# meshio formats
# ----------------------------------------------------------------------------------------------

#: meshio reader of each volume extension (given explicitly: meshio would also try ANSYS for .msh).
_MESHIO_FORMATS = {".msh": "gmsh", ".vtu": "vtu", ".mesh": "medit"}

#: Cell-data keys meshio uses for integer region tags, by format.
_TAG_KEYS = ("gmsh:physical", "medit:ref", "CellEntityIds")


def _read_with_meshio(path: Path, ext: str) -> Mesh:
    """MSH / VTU / Medit via meshio: tetra or tetra10 cells, plus triangles (and quads, split)."""
    import meshio

    # meshio prints its reasons and calls sys.exit(1) when a reader fails: capture both.
    captured = io.StringIO()
    try:
        with contextlib.redirect_stdout(captured), contextlib.redirect_stderr(captured):
            m = meshio.read(str(path), file_format=_MESHIO_FORMATS[ext])
    except (Exception, SystemExit) as exc:  # ReadError, ValueError, UnicodeDecodeError, exit
        lines = [ln.strip() for ln in captured.getvalue().splitlines()
                 if ln.strip() and not ln.strip().startswith("Error: Couldn't read")]
        reason = lines[0].rstrip(".") if isinstance(exc, SystemExit) and lines else _one_line(exc)
        if isinstance(exc, SystemExit) and not lines:
            reason = "unrecognized content"
        raise InputError(f"mesh file '{path}' could not be read as {ext[1:].upper()}: "
                         f"{reason}; fix or re-export the mesh") from None
    V = np.asarray(m.points, dtype=np.float64)
    if V.ndim == 2 and V.shape[1] == 2:
        V = np.column_stack([V, np.zeros(len(V))])
    tets: dict[str, list[np.ndarray]] = {"tetra": [], "tetra10": []}
    faces, tags = [], []
    tag_key = next((k for k in _TAG_KEYS if k in m.cell_data), None)
    for i, block in enumerate(m.cells):
        data = np.asarray(block.data, dtype=np.int64)
        if block.type in tets:
            tets[block.type].append(data)
        elif block.type in ("triangle", "quad"):
            tri = data if block.type == "triangle" else data[:, [0, 1, 2, 0, 2, 3]].reshape(-1, 3)
            faces.append(tri)
            if tag_key is not None:
                t = np.asarray(m.cell_data[tag_key][i], dtype=np.int64).ravel()
                tags.append(t if block.type == "triangle" else np.repeat(t, 2))
    if tets["tetra"] and tets["tetra10"]:
        raise InputError(f"mesh file '{path}' mixes 4-node and 10-node tetrahedra; "
                         "export one element order only")
    T = np.vstack(tets["tetra"] or tets["tetra10"]) if (tets["tetra"] or tets["tetra10"]) else None
    F = np.vstack(faces) if faces else None
    if F is not None and len(F) == 0:                  # e.g. Medit "Triangles 0"
        F, tags = None, []
    groups, names = None, []
    if F is not None and tag_key is not None and len(tags) == len(faces):
        raw = np.concatenate(tags)
        values, first, groups = np.unique(raw, return_index=True, return_inverse=True)
        order = np.argsort(first)                          # groups in order of first appearance
        rank = np.empty(len(values), dtype=np.int64)
        rank[order] = np.arange(len(values))
        groups = rank[groups.ravel()]
        tag_names = {int(v[0]): name for name, v in m.field_data.items()
                     if len(v) >= 2 and int(v[1]) == 2} if m.field_data else {}
        names = [tag_names.get(int(values[j]), str(int(values[j]))) for j in order]
    if T is None and F is None:
        raise InputError(f"mesh file '{path}' has no tetrahedra or triangles; "
                         "export tetra/tetra10 cells or a triangle surface")
    unit = None
    if "length_unit" in (m.field_data or {}):                # a VTU written by stressform (report.vtu)
        code = bytes(np.asarray(m.field_data["length_unit"], dtype=np.uint8).ravel()).decode("ascii", "replace")
        unit = UNITS_3MF.get(code, code)
    return Mesh(V, F, T, groups, names, path, unit)


# ----------------------------------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------------------------------

def write_mesh(path: str | os.PathLike, V: np.ndarray, F: np.ndarray, unit: str = "millimeter",
               **point_data: np.ndarray) -> Path:
    """Write a triangle surface atomically.

    The file is written to a temporary file in the same folder and moved over ``path`` with
    ``os.replace``, so a reader never sees a half-written file and a failed write leaves any
    previous file intact.

    Parameters
    ----------
    path : str or path-like
        Target; the extension picks the format: ``.stl`` (binary, float32 coordinates), ``.obj``
        (text, 17 significant digits, round-trips float64), ``.ply`` (binary, float64), ``.off``
        (text, 17 significant digits) or ``.3mf`` (3MF core: one object, 17 significant digits,
        triangles with a repeated corner left out as the specification requires).
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles.
    unit : str
        The length unit of ``V`` a 3MF file declares: a 3MF name (micron, millimeter, centimeter,
        inch, foot, meter) or a ``geometry.units`` name (mm, cm, m, in). Other formats store none.
    **point_data : (n,) or (n, k) arrays
        Per-vertex fields, stored as PLY vertex properties (``name`` or ``name_0 .. name_{k-1}``);
        only PLY can hold them.

    Returns
    -------
    path : Path
        The written file.

    Raises
    ------
    ValueError
        Unsupported extension or unit, bad array shapes, or point data for a format that cannot
        hold it.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in WRITE_FORMATS:
        raise ValueError(f"cannot write '{path}': extension must be one of "
                         f"{' '.join(WRITE_FORMATS)}")
    unit = UNITS_3MF.get(unit, unit)
    if unit not in METRES_3MF:
        raise ValueError(f"cannot write '{path}': unknown unit {unit!r} (3MF units: {' '.join(METRES_3MF)})")
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"write_mesh needs V (n, 3) and F (m, 3), got {V.shape} and {F.shape}")
    if point_data and ext != ".ply":
        raise ValueError(f"cannot write point data {sorted(point_data)} to '{path}': "
                         "only .ply holds per-vertex fields")
    for name, values in point_data.items():
        if len(values) != len(V):
            raise ValueError(f"point data '{name}' has {len(values)} rows for {len(V)} vertices")
    from ..files import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        if ext == ".obj":
            _write_obj(fh, V, F)
        elif ext == ".off":
            _write_off(fh, V, F)
        elif ext == ".stl":
            _write_stl(fh, V, F)
        elif ext == ".3mf":
            _write_3mf(fh, V, F, unit)
        else:
            _write_ply(fh, V, F, point_data)
    return path


def write_polygons_obj(path: str | os.PathLike, V: np.ndarray, offsets: np.ndarray, corners: np.ndarray,
                       comment: str = "") -> Path:
    """Write polygons of any size as an OBJ file, atomically.

    V (n, 3) float64; polygon i has the vertices ``corners[offsets[i]:offsets[i+1]]`` (CSR layout,
    offsets (k+1,) int). Coordinates with 17 significant digits (round-trip float64).
    """
    from ..files import atomic_path

    V = np.asarray(V, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.int64)
    corners = np.asarray(corners, dtype=np.int64) + 1
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(f"# {comment}\n# {len(V)} vertices, {len(offsets) - 1} polygons\n".encode())
        _write_text_rows(fh, "v ", V, "%.17g %.17g %.17g")
        text = corners.astype(str)
        lines = ["f " + " ".join(text[a:b]) for a, b in zip(offsets[:-1], offsets[1:])]
        fh.write(("\n".join(lines) + "\n").encode())
    return Path(path)


def _write_text_rows(fh, prefix: str, rows: np.ndarray, fmt: str) -> None:
    if len(rows):
        np.savetxt(fh, rows, fmt=prefix + fmt)


def _write_obj(fh, V: np.ndarray, F: np.ndarray) -> None:
    fh.write(f"# {len(V)} vertices, {len(F)} faces\n".encode())
    _write_text_rows(fh, "v ", V, "%.17g %.17g %.17g")
    _write_text_rows(fh, "f ", F + 1, "%d %d %d")


def _write_off(fh, V: np.ndarray, F: np.ndarray) -> None:
    fh.write(f"OFF\n{len(V)} {len(F)} 0\n".encode())
    _write_text_rows(fh, "", V, "%.17g %.17g %.17g")
    _write_text_rows(fh, "3 ", F, "%d %d %d")


def _write_stl(fh, V: np.ndarray, F: np.ndarray) -> None:
    """Binary STL: 80-byte header, uint32 count, then per face normal, 3 corners, uint16 0."""
    from stressform.geometry.topology import face_normals

    record = np.dtype([("normal", "<f4", 3), ("corners", "<f4", (3, 3)), ("attr", "<u2")])
    data = np.zeros(len(F), dtype=record)
    data["normal"] = face_normals(V, F)
    data["corners"] = V[F]
    fh.write(b"stressform binary STL".ljust(80, b" "))
    fh.write(np.uint32(len(F)).tobytes())
    fh.write(data.tobytes())


def _write_ply(fh, V: np.ndarray, F: np.ndarray, point_data: dict) -> None:
    """Binary little-endian PLY with float64 coordinates and optional vertex properties."""
    columns = [("x", V[:, 0]), ("y", V[:, 1]), ("z", V[:, 2])]
    for name, values in point_data.items():
        values = np.asarray(values, dtype=np.float64).reshape(len(V), -1)
        if values.shape[1] == 1:
            columns.append((name, values[:, 0]))
        else:
            columns.extend((f"{name}_{j}", values[:, j]) for j in range(values.shape[1]))
    header = ["ply", "format binary_little_endian 1.0", "comment written by stressform",
              f"element vertex {len(V)}"]
    header += [f"property double {name}" for name, _ in columns]
    header += [f"element face {len(F)}", "property list uchar int vertex_indices", "end_header"]
    fh.write(("\n".join(header) + "\n").encode())
    vert = np.zeros(len(V), dtype=[(name, "<f8") for name, _ in columns])
    for name, values in columns:
        vert[name] = values
    fh.write(vert.tobytes())
    face = np.zeros(len(F), dtype=[("n", "u1"), ("v", "<i4", 3)])
    face["n"] = 3
    face["v"] = F
    fh.write(face.tobytes())


_3MF_CONTENT_TYPES = """<?xml version="1.0" encoding="UTF-8"?>
<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">
 <Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>
 <Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>
</Types>
"""
_3MF_RELS = """<?xml version="1.0" encoding="UTF-8"?>
<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">
 <Relationship Target="/3D/3dmodel.model" Id="rel0" Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/>
</Relationships>
"""


def _write_3mf(fh, V: np.ndarray, F: np.ndarray, unit: str) -> None:
    """3MF package (3MF core specification 1.3): ``[Content_Types].xml``, ``_rels/.rels`` and
    ``3D/3dmodel.model`` with one mesh object in ``unit``, zip-deflated."""
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])]
    model = io.BytesIO()
    model.write(f'<?xml version="1.0" encoding="UTF-8"?>\n<model unit="{unit}" xml:lang="en-US" '
                'xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02">\n'
                ' <metadata name="Application">stressform</metadata>\n <resources>\n  <object id="1" type="model">\n'
                '   <mesh>\n    <vertices>\n'.encode())
    _write_text_rows(model, "     ", V, '<vertex x="%.17g" y="%.17g" z="%.17g"/>')
    model.write(b"    </vertices>\n    <triangles>\n")
    _write_text_rows(model, "     ", F, '<triangle v1="%d" v2="%d" v3="%d"/>')
    model.write(b'    </triangles>\n   </mesh>\n  </object>\n </resources>\n <build>\n  <item objectid="1"/>\n'
                b" </build>\n</model>\n")
    with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("[Content_Types].xml", _3MF_CONTENT_TYPES)
        z.writestr("_rels/.rels", _3MF_RELS)
        z.writestr("3D/3dmodel.model", model.getvalue())
