"""Options of the ``engrave`` method (``[optimize]`` with ``method = "engrave"``, paper 000).

The model, its defaults and ranges live in ``stressform.options.engrave`` (validated when the
problem is loaded; documented in docs/methods/engrave.md, generated from it). This module keeps
the names the pipeline imports and adds the shape checks of a custom outline, which need the
pattern code. Lengths are in the mesh's units (after ``geometry.scale``).
"""

from __future__ import annotations

import numpy as np

from ...errors import InputError
from ...options import validate_options
from ...options.engrave import (DEFAULT_CELLS, DEFAULT_MAX_ITERATIONS, DEFAULT_MIN_FEATURE_M, DEFAULT_SUPERELLIPSOID,
                                ELEMENTS, ORIENTATIONS, PATTERNS, RATIOS, EngraveOptions)

__all__ = ["DEFAULT_CELLS", "DEFAULT_MAX_ITERATIONS", "DEFAULT_MIN_FEATURE_M", "DEFAULT_SUPERELLIPSOID", "ELEMENTS",
           "ORIENTATIONS", "PATTERNS", "RATIOS", "EngraveOptions", "check_outline", "parse_options"]


def check_outline(opts: EngraveOptions, file: str) -> None:
    """InputError naming ``optimize.outline`` of ``file`` when the custom outline intersects
    itself or encloses no area (the shape checks of ``patterns.custom_outline``)."""
    if opts.outline is None:
        return
    from .patterns import custom_outline
    try:
        custom_outline(np.asarray(opts.outline), samples=64)
    except InputError as e:
        raise InputError(f"{file}: optimize.outline: {str(e).removeprefix('engrave: ')}") from None


def parse_options(raw: dict, file: str) -> EngraveOptions:
    """Validate the ``[optimize]`` table of an engrave problem; one-line InputError on bad keys,
    on a custom outline that intersects itself or encloses no area."""
    opts = validate_options(EngraveOptions, raw, file)
    check_outline(opts, file)
    return opts
