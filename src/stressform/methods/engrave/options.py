"""Options of the ``engrave`` method (``[optimize]`` with ``method = "engrave"``, paper 000).

The model, its defaults and ranges live in ``stressform.options.engrave`` (validated when the
problem is loaded; documented in docs/methods/engrave.md, generated from it). This module keeps
the names the pipeline imports and adds the shape checks of a custom outline, which need the
pattern code. Lengths are in the mesh's units (after ``geometry.scale``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...errors import InputError
from ...options import validate_options
from ...options.engrave import (DEFAULT_CELLS, DEFAULT_MAX_ITERATIONS, DEFAULT_MIN_FEATURE_M, DEFAULT_SUPERELLIPSOID,
                                ELEMENTS, ORIENTATIONS, PATTERNS, RATIOS, EngraveOptions)

__all__ = ["DEFAULT_CELLS", "DEFAULT_MAX_ITERATIONS", "DEFAULT_MIN_FEATURE_M", "DEFAULT_SUPERELLIPSOID", "ELEMENTS",
           "ORIENTATIONS", "PATTERNS", "RATIOS", "EngraveOptions", "check_outline", "custom_contours", "parse_options"]


def custom_contours(opts: EngraveOptions, problem_path: Path | None) -> list[np.ndarray] | None:
    """The contours ``[(k_i, 2)]`` of a custom pattern: the typed ``outline``, or the drawing of
    ``pattern_file`` (relative to the problem file at ``problem_path``; see
    ``geometry.drawing``); None for other patterns."""
    if opts.outline is not None:
        return [np.asarray(opts.outline, dtype=np.float64)]
    if opts.pattern_file is None:
        return None
    from ...geometry.drawing import drawing_contours

    base = Path(problem_path).parent if problem_path is not None else Path.cwd()
    name = problem_path.name if problem_path is not None else "the problem"
    try:
        return drawing_contours(base / opts.pattern_file)
    except InputError as e:
        raise InputError(f"{name}: {e}") from None


def check_outline(opts: EngraveOptions, file: str, problem_path: Path | None = None,
                  loops: list[np.ndarray] | None = None) -> None:
    """InputError naming ``optimize.outline`` (or ``optimize.pattern_file``) of ``file`` when the
    custom contours intersect themselves or each other, enclose no area, or the drawing cannot be
    read (the shape checks of ``patterns.normalized_outline``, without the fit). ``loops``: the
    contours when already read (``custom_contours``)."""
    if opts.pattern_file is not None and problem_path is None and loops is None:
        return                              # read when the problem's folder is known (optimize)
    if loops is None:
        loops = custom_contours(opts, problem_path)
    if loops is None:
        return
    from .patterns import normalized_outline
    key = "optimize.outline" if opts.outline is not None else f"optimize.pattern_file ({opts.pattern_file})"
    try:
        normalized_outline(loops if opts.outline is None else loops[0])
    except InputError as e:
        raise InputError(f"{file}: {key}: {str(e).removeprefix('engrave: ')}") from None


def parse_options(raw: dict, file: str) -> EngraveOptions:
    """Validate the ``[optimize]`` table of an engrave problem; one-line InputError on bad keys,
    on a custom outline that intersects itself or encloses no area."""
    opts = validate_options(EngraveOptions, raw, file)
    check_outline(opts, file)
    return opts
