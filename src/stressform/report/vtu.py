"""ParaView output: meshes with their point and cell fields as VTU files, in the problem's units.

Points and length fields (displacements, thicknesses, radii, ...) are in the problem's length unit,
stress fields in MPa, areas and volumes in that unit squared and cubed; forces (N), energies (J),
angles and ratios stay as they are. Each file records its units as field data (``FieldData``):
``length_unit`` and ``stress_unit`` (the unit's name as ASCII codes, UInt8: ``bytes(a).decode()``)
and ``metres_per_length_unit`` (Float64).
"""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np

from ..files import atomic_path
from ..units import PA_PER_STRESS_UNIT, STRESS_UNIT, UNITS_TO_METRES

_CELL_TYPES = {2: "line", 3: "triangle", 4: "tetra", 8: "hexahedron", 10: "tetra10"}

#: Quantity of a field by its name: exact names, and prefixes followed by "_" (e.g.
#: ``displacement_<case>``, ``von_mises_top``). Fields not named here are written as they are.
FIELD_KINDS = {"displacement": "length", "michell_displacement": "length", "thickness": "length",
               "radius": "length", "length": "length", "width": "length", "height": "length",
               "von_mises": "stress", "principal_stress": "stress", "stress": "stress",
               "area": "area", "volume": "volume", "strain_bending": "curvature"}
#: Kinds whose prefix also names derived fields (``stress`` alone would catch ``stress_ratio``).
_PREFIX_KINDS = ("displacement", "michell_displacement", "thickness", "von_mises", "principal_stress")


def field_kind(name: str) -> str | None:
    """``length`` | ``stress`` | ``area`` | ``volume`` | ``curvature`` (1/length) of a field name, or
    None (written unscaled)."""
    if name in FIELD_KINDS:
        return FIELD_KINDS[name]
    return next((FIELD_KINDS[p] for p in _PREFIX_KINDS if name.startswith(p + "_")), None)


def in_units(fields: dict, units: str, kinds: dict | None = None) -> dict:
    """``fields`` (SI) converted by kind: m -> ``units``, Pa -> MPa, m² and m³ -> ``units``² and ³,
    1/m -> 1/``units``."""
    m = UNITS_TO_METRES[units]
    per_kind = {"length": m, "stress": PA_PER_STRESS_UNIT, "area": m * m, "volume": m ** 3, "curvature": 1.0 / m}
    out = {}
    for name, values in fields.items():
        kind = (kinds or {}).get(name, field_kind(name))
        out[name] = np.asarray(values, dtype=np.float64) / per_kind.get(kind, 1.0)
    return out


def unit_field_data(units: str) -> dict:
    """The VTU field data that records a file's units."""
    text = lambda s: np.frombuffer(s.encode("ascii"), dtype=np.uint8).copy()   # noqa: E731
    return {"length_unit": text(units), "stress_unit": text(STRESS_UNIT),
            "metres_per_length_unit": np.array([UNITS_TO_METRES[units]])}


def read_unit(field_data: dict, key: str = "length_unit") -> str | None:
    """The unit a VTU file written here records (``meshio.read(...).field_data``), or None."""
    a = field_data.get(key)
    return None if a is None else bytes(np.asarray(a, dtype=np.uint8).ravel()).decode("ascii")


def _field_data_xml(units: str) -> bytes:
    """``<FieldData>`` of ``unit_field_data`` (ASCII arrays; meshio writes no field data)."""
    rows = []
    for name, a in unit_field_data(units).items():
        kind, text = ("UInt8", " ".join(str(int(x)) for x in a)) if a.dtype == np.uint8 else (
            "Float64", " ".join(repr(float(x)) for x in a))
        rows.append(f'<DataArray type="{kind}" Name="{name}" NumberOfTuples="{len(a)}" format="ascii">{text}'
                    "</DataArray>")
    return ("<FieldData>\n" + "\n".join(rows) + "\n</FieldData>\n").encode("ascii")


def _write(path: Path, points_si, cells: list, point_data: dict, cell_data: dict, units: str) -> None:
    mesh = meshio.Mesh(np.asarray(points_si, dtype=np.float64) / UNITS_TO_METRES[units], cells,
                       point_data=point_data, cell_data=cell_data)
    with atomic_path(path) as tmp:
        meshio.write(tmp, mesh, file_format="vtu")
        data = Path(tmp).read_bytes()
        head = b"<UnstructuredGrid>\n"
        at = data.index(head) + len(head)
        Path(tmp).write_bytes(data[:at] + _field_data_xml(units) + data[at:])


def write_vtu(path: Path, points: np.ndarray, elements: np.ndarray, point_data: dict, cell_data: dict,
              units: str, kinds: dict | None = None) -> None:
    """Write ``points (n,3)`` (m), ``elements (m,k)`` (k = 2 lines, 3, 4, 8 hexahedra, 10) and fields
    (SI) atomically to ``path``, in ``units`` and MPa (``field_kind``; ``kinds`` maps further field
    names to ``length`` | ``stress`` | ``area`` | ``volume``).

    ``point_data`` values are (n,) or (n, c) arrays; ``cell_data`` values (m,) or (m, c).
    """
    kinds = kinds or {}
    cell_type = _CELL_TYPES[elements.shape[1]]
    cells = {k: [v] for k, v in in_units(cell_data, units, kinds).items()}
    _write(path, points, [(cell_type, np.asarray(elements, dtype=np.int64))], in_units(point_data, units, kinds),
           cells, units)


def write_analysis_vtu(path: Path, analysis, units: str) -> None:
    """VTU of an Analysis: displacement, von Mises, principal stresses and directions, thickness.

    With several load cases the von Mises fields are the envelope (largest over the cases), the
    other fields the first case's, and ``displacement_<case>`` / ``von_mises_<case>`` (point) and
    ``von_mises_<case>`` (cell) give each case (``Analysis.fields`` holds them all). In ``units``
    and MPa.
    """
    m = analysis.model
    write_vtu(path, m.points, m.elements, analysis.fields["point"], analysis.fields["cell"], units)


def write_polygon_vtu(path: Path, points: np.ndarray, offsets: np.ndarray, corners: np.ndarray,
                      units: str, lines: np.ndarray | None = None, polygon_data: dict | None = None,
                      line_data: dict | None = None, point_data: dict | None = None) -> None:
    """Polygons of any size (CSR: polygon i is ``corners[offsets[i]:offsets[i+1]]``) and optional
    line segments ``lines (k, 2)`` in one VTU, written atomically (ParaView reads both). Points (m)
    and fields (SI) are written in ``units`` and MPa as by ``write_vtu``.

    ``polygon_data`` arrays have one row per polygon, ``line_data`` one per line; an array named in
    only one of them is NaN on the other kind of cell, so ParaView can colour and threshold each.
    """
    offsets = np.asarray(offsets, dtype=np.int64)
    corners = np.asarray(corners, dtype=np.int64)
    sizes = np.diff(offsets)
    blocks, block_rows = [], []
    for k in np.unique(sizes):                       # meshio blocks: one per polygon size
        rows = np.flatnonzero(sizes == k)
        cells = corners[offsets[rows][:, None] + np.arange(k)[None, :]]
        blocks.append(("triangle" if k == 3 else "quad" if k == 4 else "polygon", cells))
        block_rows.append(rows)
    polygon_data = in_units(polygon_data or {}, units, {})
    line_data = in_units(line_data or {}, units, {})
    n_lines = 0 if lines is None else len(lines)
    if n_lines:
        blocks.append(("line", np.asarray(lines, dtype=np.int64)))
    names = list(dict.fromkeys(list(polygon_data) + list(line_data)))
    cell_data = {}
    for name in names:
        per_block = []
        pv = polygon_data.get(name)
        for rows in block_rows:
            per_block.append(np.asarray(pv, dtype=np.float64)[rows] if pv is not None
                             else np.full(len(rows), np.nan))
        if n_lines:
            lv = line_data.get(name)
            per_block.append(np.asarray(lv, dtype=np.float64) if lv is not None else np.full(n_lines, np.nan))
        cell_data[name] = per_block
    _write(path, points, blocks, in_units(point_data or {}, units, {}), cell_data, units)
