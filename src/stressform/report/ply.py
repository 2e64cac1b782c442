"""A part as a PLY mesh with vertex colours and its fields as extra vertex properties.

MeshLab, Blender, CloudCompare and trimesh show the colours directly; the fields (von Mises
stress, thickness, ...) stay available as named float properties for scalar colouring there.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..files import atomic_path
from ..units import STRESS_UNIT, UNITS_TO_METRES
from .render import map_colours, value_range
from .vtu import in_units

# PLY property names are single tokens; anything else in a field name becomes "_".
_NAME_RE = re.compile(r"[^A-Za-z0-9_]")
_RESERVED = {"x", "y", "z", "red", "green", "blue", "alpha", "nx", "ny", "nz"}
_AXES = ("x", "y", "z")


def _property_name(name: str, taken: set[str]) -> str:
    base = _NAME_RE.sub("_", str(name)) or "field"
    if base in _RESERVED:
        base = f"field_{base}"
    out, i = base, 2
    while out in taken:
        out, i = f"{base}_{i}", i + 1
    taken.add(out)
    return out


def _columns(point_fields: dict, n: int) -> list[tuple[str, np.ndarray]]:
    """Flatten ``point_fields`` into (property name, (n,) float32) columns: (n,) fields as they are,
    (n, 3) fields as ``name_x, name_y, name_z``, other (n, k) fields as ``name_0 .. name_k-1``."""
    taken: set[str] = set()
    cols = []
    for name, values in point_fields.items():
        a = np.asarray(values, dtype=np.float64)
        if a.shape[0] != n:
            raise ValueError(f"point field {name!r} has {a.shape[0]} rows; the mesh has {n} vertices")
        a = a.reshape(n, -1)
        if a.shape[1] == 1:
            cols.append((_property_name(name, taken), a[:, 0]))
            continue
        suffixes = _AXES if a.shape[1] == 3 else tuple(str(k) for k in range(a.shape[1]))
        for k, sfx in enumerate(suffixes):
            cols.append((_property_name(f"{name}_{sfx}", taken), a[:, k]))
    return cols


def write_part_ply(path: str | Path, V: np.ndarray, F: np.ndarray, point_fields: dict[str, np.ndarray],
                   color_field: str | None = None, cmap="viridis", vmin: float | None = None,
                   vmax: float | None = None, *, binary: bool = True, units: str | None = None) -> dict:
    """Write a triangle mesh with vertex colours and per-vertex fields to a PLY file, atomically.

    Parameters
    ----------
    path : str or Path
        Output file (``.ply``).
    V : (n, 3) float64
        Vertex positions (written as double precision ``x y z``).
    F : (m, 3) int64
        Triangles (written as ``vertex_indices`` lists).
    point_fields : dict of str to (n,) or (n, k) array
        Fields written as extra ``float`` vertex properties (names made PLY-safe; (n, 3) fields
        become ``name_x name_y name_z``).
    color_field : str, optional
        The field (a key of ``point_fields``, (n,)) that sets the ``red green blue`` uchar vertex
        colours through ``cmap`` over ``[vmin, vmax]`` (defaults: its finite extremes). ``None``
        writes no colours.
    cmap : str or matplotlib Colormap
    vmin, vmax : float, optional
    binary : bool
        Little-endian binary (default) or ASCII PLY.
    units : str, optional
        ``V`` (m) and the fields (SI) are written in these length units and MPa, as the VTU files
        are (``report.vtu.field_kind``; ``vmin``, ``vmax`` in those units too), and a header comment
        names them. None: written as given.

    Returns
    -------
    dict
        ``vmin``, ``vmax`` (the colour range used, or None) and ``properties`` (vertex property
        names in file order).
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    if units is not None:
        V = V / UNITS_TO_METRES[units]
        point_fields = in_units(point_fields, units)
    n, m = len(V), len(F)
    if m and (F.min() < 0 or F.max() >= n):
        raise ValueError("write_part_ply: face indices out of range")
    cols = _columns(point_fields, n)
    lo = hi = None
    rgb = None
    if color_field is not None:
        if color_field not in point_fields:
            raise ValueError(f"color_field {color_field!r} is not one of the point fields "
                             f"{sorted(point_fields)}")
        c = np.asarray(point_fields[color_field], dtype=np.float64)
        if c.shape != (n,):
            raise ValueError(f"color_field {color_field!r} must be a scalar per vertex, shape ({n},)")
        lo, hi = value_range(c, vmin, vmax)
        rgb = map_colours(c, cmap, lo, hi)

    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if rgb is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    fields += [(name, "<f4") for name, _ in cols]
    vert = np.empty(n, dtype=fields)
    vert["x"], vert["y"], vert["z"] = V[:, 0], V[:, 1], V[:, 2]
    if rgb is not None:
        vert["red"], vert["green"], vert["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    for name, a in cols:
        vert[name] = a
    ply_type = {"<f8": "double", "u1": "uchar", "<f4": "float"}
    header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0",
              "comment stressform part" + (f"; colours: {color_field} on {cmap} over [{lo:.6g}, {hi:.6g}]"
                                           if rgb is not None and isinstance(cmap, str) else ""),
              *([f"comment units: length {units}, stress {STRESS_UNIT}"] if units is not None else []),
              f"element vertex {n}"]
    header += [f"property {ply_type[t]} {name}" for name, t in fields]
    header += [f"element face {m}", "property list uchar int vertex_indices", "end_header"]
    head = ("\n".join(header) + "\n").encode("ascii")

    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(head)
        if binary:
            fh.write(vert.tobytes())
            faces = np.empty(m, dtype=[("k", "u1"), ("v", "<i4", (3,))])
            faces["k"] = 3
            faces["v"] = F
            fh.write(faces.tobytes())
        else:
            fmt = ["%.17g"] * 3 + (["%d"] * 3 if rgb is not None else []) + ["%.9g"] * len(cols)
            if n:
                table = np.column_stack([vert[name].astype(np.float64) for name, _ in fields])
                np.savetxt(fh, table, fmt=fmt)
            if m:
                np.savetxt(fh, np.column_stack([np.full(m, 3), F]), fmt="%d")
    return {"vmin": lo, "vmax": hi, "properties": [name for name, _ in fields]}
