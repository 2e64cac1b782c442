"""Options of the ``thickness`` method (``[optimize]`` with ``method = "thickness"``).

The model, its defaults and ranges live in ``stressform.options.thickness`` (validated when the
problem is loaded; documented in docs/methods/thickness.md, generated from it). This module keeps
the names the pipeline imports. Lengths are in the mesh's units (after ``geometry.scale``),
stresses in Pa.
"""

from __future__ import annotations

from ...options import validate_options
from ...options.thickness import DEFAULT_MIN_THICKNESS_M, MAX_THICKNESS_DIAGONAL_FRACTION, ThicknessOptions

__all__ = ["DEFAULT_MIN_THICKNESS_M", "MAX_THICKNESS_DIAGONAL_FRACTION", "START_FRACTION", "ThicknessOptions",
           "parse_options"]

#: Paper 003 §4.2: the optimization starts from 0.8 t_max (a feasible, conservative design).
START_FRACTION = 0.8


def parse_options(raw: dict, file: str) -> ThicknessOptions:
    """Validate the ``[optimize]`` table of a thickness problem; one-line InputError on bad keys."""
    return validate_options(ThicknessOptions, raw, file)
