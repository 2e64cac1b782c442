"""Options of the ``reinforce`` method (``[optimize]`` with ``method = "reinforce"``).

The model, its defaults and ranges live in ``stressform.options.reinforce`` (validated when the
problem is loaded; documented in docs/methods/reinforce.md, generated from it). This module keeps
the names the pipeline imports and resolves the "auto" lengths. Lengths are in the mesh's units
(after ``geometry.scale``), stresses in Pa.
"""

from __future__ import annotations

from ...options import validate_options
from ...options.reinforce import CELL_SIZE_DIAGONAL_FRACTION, FIELDS, MAX_HEIGHT_CELL_FRACTION, ReinforceOptions

__all__ = ["CELL_SIZE_DIAGONAL_FRACTION", "FIELDS", "MAX_HEIGHT_CELL_FRACTION", "ReinforceOptions", "parse_options",
           "resolved_lengths"]


def parse_options(raw: dict | None, file: str) -> ReinforceOptions:
    """Validate the ``[optimize]`` table of a reinforce problem (None: all defaults)."""
    return validate_options(ReinforceOptions, raw, file)


def resolved_lengths(opts: ReinforceOptions, diagonal: float) -> tuple[float, float, float]:
    """(cell_size H, max_height, field_thickness) in mesh units, defaults filled from the
    bounding-box ``diagonal`` (mesh units)."""
    H = opts.cell_size or CELL_SIZE_DIAGONAL_FRACTION * diagonal
    h_max = opts.max_height or MAX_HEIGHT_CELL_FRACTION * H
    t_field = opts.field_thickness or 0.5 * h_max
    return H, h_max, t_field
