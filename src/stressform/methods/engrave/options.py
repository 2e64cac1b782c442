"""Options of the ``engrave`` method (``[optimize]`` with ``method = "engrave"``, paper 000).

Documented for users in docs/methods/engrave.md. Lengths are in the mesh's units (after
``geometry.scale``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ...errors import InputError
from ..options import boolean, check_known_keys, choice, integer, number

#: The printer resolution used as the default least feature epsilon of eq. 11, in metres.
DEFAULT_MIN_FEATURE_M = 0.4e-3

#: Paper 000 §5.2.2: all its experiments converged within 120 iterations.
DEFAULT_MAX_ITERATIONS = 120

#: Default number of patterns N_p.
DEFAULT_CELLS = 40

#: Default super-ellipsoid of the regular patterns: one super-ellipsoid (n = 1), p = 4 (a rounded
#: square; the paper's p is even).
DEFAULT_SUPERELLIPSOID = (1, 4.0)

PATTERNS = ("regular", "irregular", "custom")
ORIENTATIONS = ("free", "field")
#: Super elements: trilinear bricks with Wilson's incompatible bending modes (default: a wall one
#: super element thick is then within 1% of beam theory; plain trilinear bricks lock, 0.65 of it),
#: or the paper's plain trilinear bricks.
ELEMENTS = ("incompatible", "trilinear")
RATIOS = (2, 3, 4)

_KEYS = {"method", "pattern", "dual", "cells", "volume_fraction", "outline", "superellipsoid", "orientation",
         "ratio", "resolution", "element", "eta", "min_feature", "max_iterations", "tolerance", "seed", "verify", "protect",
         "initial_size"}


@dataclass(frozen=True)
class EngraveOptions:
    """Validated options; ``None`` means "auto" (resolved against the problem).

    ``ratio`` is the number of background sub-cubes per super-element edge (the paper's 1:8, 1:27,
    1:64 are ratios 2, 3, 4); ``resolution`` the super-element edge (mesh units, default half the shell
    thickness); ``element`` the super element (``ELEMENTS``); ``eta`` the Heaviside half-width of
    eq. 18 (mesh units, default one background cube); ``min_feature`` epsilon of eq. 11 (mesh units, default 0.4 mm); ``initial_size`` the
    start's pattern sizes as a fraction of their ranges (default: the uniform sizes that meet the
    volume budget; paper 000 Fig. 9 starts from several sizes); ``protect`` keeps the wall whole
    near loads and supports (``pipeline.protected_region``).
    """

    pattern: str = "regular"
    dual: bool = False
    cells: int = DEFAULT_CELLS
    volume_fraction: float = 0.8
    outline: tuple | None = None             # custom: ((x, y), ...)
    n_ellipsoids: int = DEFAULT_SUPERELLIPSOID[0]
    p: float = DEFAULT_SUPERELLIPSOID[1]
    orientation: str = "free"
    ratio: int = 3
    resolution: float | None = None
    element: str = "incompatible"
    eta: float | None = None
    min_feature: float | None = None
    max_iterations: int = DEFAULT_MAX_ITERATIONS
    tolerance: float = 1e-4                  # relative change of the compliance that ends the run
    seed: int = 0
    verify: bool = True
    protect: bool = True                     # keep the wall whole around loads and supports
    initial_size: float | None = None        # start at this fraction of each size range (None: at the budget)


def _outline(raw, file: str) -> tuple:
    """The custom outline as a tuple of (x, y) pairs; InputError when it is not a list of pairs."""
    where = f"{file}: optimize.outline"
    if not isinstance(raw, list) or len(raw) < 3:
        raise InputError(f"{where}: expected a list of at least 3 [x, y] points, got {raw!r}")
    out = []
    for i, p in enumerate(raw):
        if (not isinstance(p, list) or len(p) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in p)):
            raise InputError(f"{where}[{i}]: expected [x, y] (two finite numbers), got {p!r}")
        out.append((float(p[0]), float(p[1])))
    return tuple(out)


def _superellipsoid(raw, file: str) -> tuple[int, float]:
    where = f"{file}: optimize.superellipsoid"
    if raw is None:
        return DEFAULT_SUPERELLIPSOID
    if not isinstance(raw, dict):
        raise InputError(f"{where}: expected a table {{ n = 1, p = 4 }}, got {raw!r}")
    unknown = sorted(set(raw) - {"n", "p"})
    if unknown:
        raise InputError(f"{where}.{unknown[0]}: unknown key (known: n, p)")
    n = raw.get("n", DEFAULT_SUPERELLIPSOID[0])
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 8:
        raise InputError(f"{where}.n: expected an integer number of super-ellipsoids in 1..8, got {n!r}")
    p = raw.get("p", DEFAULT_SUPERELLIPSOID[1])
    if isinstance(p, bool) or not isinstance(p, (int, float)) or not math.isfinite(p) or not 1 < p <= 32:
        raise InputError(f"{where}.p: expected a shape factor in (1, 32] (the paper's p is even), got {p!r}")
    return int(n), float(p)


def parse_options(raw: dict, file: str) -> EngraveOptions:
    """Validate the ``[optimize]`` table of an engrave problem; one-line InputError on bad keys."""
    raw = dict(raw or {})
    check_known_keys(raw, _KEYS, "engrave", file)
    pattern = choice(raw, "pattern", file, PATTERNS)
    vf = number(raw, "volume_fraction", file)
    vf = 0.8 if vf is None else vf
    if not 0.0 < vf < 1.0:
        raise InputError(f"{file}: optimize.volume_fraction: expected a fraction in (0, 1), got {vf!r}")
    ratio = raw.get("ratio", 3)
    if isinstance(ratio, bool) or ratio not in RATIOS:
        raise InputError(f"{file}: optimize.ratio: expected background sub-cubes per super-element edge "
                         f"in {', '.join(map(str, RATIOS))} (1:8, 1:27, 1:64), got {ratio!r}")
    outline = None
    if pattern == "custom":
        if "outline" not in raw:
            raise InputError(f"{file}: optimize.outline: a custom pattern needs an outline, a list of [x, y] points")
        outline = _outline(raw["outline"], file)
        # the shape checks (self-intersection, area) of patterns.custom_outline, with this file's name
        from .patterns import custom_outline
        try:
            custom_outline(np.asarray(outline), samples=64)
        except InputError as e:
            raise InputError(f"{file}: optimize.outline: {str(e).removeprefix('engrave: ')}") from None
    elif "outline" in raw:
        raise InputError(f"{file}: optimize.outline: only a custom pattern (pattern = \"custom\") has an outline")
    if "superellipsoid" in raw and pattern != "regular":
        raise InputError(f"{file}: optimize.superellipsoid: only regular patterns are super-ellipsoids")
    n_ell, p = _superellipsoid(raw.get("superellipsoid"), file)
    orientation = choice(raw, "orientation", file, ORIENTATIONS)
    tol = number(raw, "tolerance", file)
    seed = integer(raw, "seed", file, 0, low=0)
    opts = EngraveOptions(
        pattern=pattern,
        dual=boolean(raw, "dual", file, False),
        cells=integer(raw, "cells", file, DEFAULT_CELLS, low=2),
        volume_fraction=vf,
        outline=outline,
        n_ellipsoids=n_ell,
        p=p,
        orientation=orientation,
        ratio=int(ratio),
        resolution=number(raw, "resolution", file, auto=True),
        element=choice(raw, "element", file, ELEMENTS),
        eta=number(raw, "eta", file, auto=True),
        min_feature=number(raw, "min_feature", file, positive=False, auto=True),
        max_iterations=integer(raw, "max_iterations", file, DEFAULT_MAX_ITERATIONS, low=0),
        tolerance=1e-4 if tol is None else tol,
        seed=seed,
        verify=boolean(raw, "verify", file, True),
        protect=boolean(raw, "protect", file, True),
    )
    init = number(raw, "initial_size", file, positive=False, auto=True)
    if init is not None:
        if not 0.0 <= init <= 1.0:
            raise InputError(f"{file}: optimize.initial_size: expected a fraction of the size range in [0, 1], "
                             f"got {init!r}")
        opts = replace(opts, initial_size=float(init))
    if opts.min_feature is not None and opts.min_feature < 0:
        raise InputError(f"{file}: optimize.min_feature: expected a length >= 0, got {opts.min_feature!r}")
    if opts.tolerance >= 1:
        raise InputError(f"{file}: optimize.tolerance: expected a relative change below 1, got {opts.tolerance!r}")
    if opts.orientation == "field" and opts.pattern == "irregular":
        raise InputError(f"{file}: optimize.orientation: irregular patterns follow their Voronoi cell and have "
                         "no rotation; remove orientation")
    return opts
