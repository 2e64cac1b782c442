"""Options of the ``truss`` method (``[optimize]`` with ``method = "truss"``, paper 004).

The model, its defaults and ranges live in ``stressform.options.truss`` (validated when the
problem is loaded; documented in docs/methods/truss.md, generated from it). This module keeps the
names the pipeline imports. Lengths are in the mesh's units (after ``geometry.scale``), stresses
in Pa, angles in degrees.
"""

from __future__ import annotations

from ...options import validate_options
from ...options.truss import (DEFAULT_FEATURE_ANGLE, DEFAULT_MIN_RADIUS_M, DEFAULT_PHASE_SEARCH, DEFAULT_REGULARITY,
                              DEFAULT_RESOLUTION, DEFAULT_SEGMENTS, DEFAULT_VOLUME_FRACTION, TrussOptions)

__all__ = ["DEFAULT_FEATURE_ANGLE", "DEFAULT_MIN_RADIUS_M", "DEFAULT_PHASE_SEARCH", "DEFAULT_REGULARITY",
           "DEFAULT_RESOLUTION", "DEFAULT_SEGMENTS", "DEFAULT_VOLUME_FRACTION", "TrussOptions", "parse_options"]


def parse_options(raw: dict, file: str) -> TrussOptions:
    """Validate the ``[optimize]`` table of a truss problem; one-line InputError on bad keys."""
    return validate_options(TrussOptions, raw, file)
