"""Options of the ``thickness`` method (``[optimize]`` with ``method = "thickness"``).

Documented for users in docs/methods/thickness.md. Lengths are in the mesh's units (after
``geometry.scale``), stresses in Pa.
"""

from __future__ import annotations

from dataclasses import dataclass

from ...errors import InputError
from ..options import PRINTER_RESOLUTION_M, boolean, check_known_keys, choice, integer, number

#: The printer resolution used as the default least wall (paper 003 §4.2: "the minimal thickness
#: available for 3D printing"), in metres.
DEFAULT_MIN_THICKNESS_M = PRINTER_RESOLUTION_M

#: Paper 003 §4.2: t^d = 0.05 x the bounding-box diagonal caps every thickness.
MAX_THICKNESS_DIAGONAL_FRACTION = 0.05

#: Paper 003 §4.2: the optimization starts from 0.8 t_max (a feasible, conservative design).
START_FRACTION = 0.8


@dataclass(frozen=True)
class ThicknessOptions:
    """Validated options; ``None`` means "auto" (resolved against the problem)."""

    max_stress: float | None = None          # Pa; default yield_strength / safety_factor
    safety_factor: float = 1.0
    min_thickness: float | None = None       # mesh units; default 0.4 mm
    max_thickness: float | None = None       # mesh units; default min(0.05 diag, self-intersection bound)
    patches: int | None = None               # None = "auto"
    mode: str = "patches"                    # "patches" | "vertex"
    smoothness: float | None = None          # zeta, mesh units; default 0.02 x mean t_max
    alternate: bool = True
    max_iterations: int = 60
    tolerance: float = 1e-3                  # relative volume change that ends a phase
    transition_rings: int = 1
    crease_angle: float = 40.0               # degrees: concave creases sharper than this are transitional
    exact_constraints: int = 16              # stress points kept individually (adjoint method)
    aggregate_clusters: int = 16             # stress-level clusters of the others (p-norm)
    aggregation_p: float = 12.0
    direct_limit: int = 1500                 # more variables than this: aggregated measures + MMA
    verify: bool = True


_KEYS = {
    "method", "max_stress", "safety_factor", "min_thickness", "max_thickness", "patches", "mode",
    "smoothness", "alternate", "max_iterations", "tolerance", "transition_rings", "crease_angle", "exact_constraints",
    "aggregate_clusters", "aggregation_p", "direct_limit", "verify",
}


def parse_options(raw: dict, file: str) -> ThicknessOptions:
    """Validate the ``[optimize]`` table of a thickness problem; one-line InputError on bad keys."""
    check_known_keys(raw, _KEYS, "thickness", file)
    patches = raw.get("patches", "auto")
    if patches != "auto" and (isinstance(patches, bool) or not isinstance(patches, int) or patches < 1):
        raise InputError(f"{file}: optimize.patches: expected a number of patches >= 1 or \"auto\", got {patches!r}")
    mode = choice(raw, "mode", file, ("patches", "vertex"))
    tol = number(raw, "tolerance", file)
    opts = ThicknessOptions(
        max_stress=number(raw, "max_stress", file, auto=True),
        safety_factor=number(raw, "safety_factor", file) or 1.0,
        min_thickness=number(raw, "min_thickness", file, auto=True),
        max_thickness=number(raw, "max_thickness", file, auto=True),
        patches=None if patches == "auto" else int(patches),
        mode=mode,
        smoothness=number(raw, "smoothness", file, auto=True),
        alternate=boolean(raw, "alternate", file, True),
        max_iterations=integer(raw, "max_iterations", file, 60),
        tolerance=1e-3 if tol is None else tol,
        transition_rings=integer(raw, "transition_rings", file, 1),
        crease_angle=40.0 if raw.get("crease_angle") is None else number(raw, "crease_angle", file),
        exact_constraints=integer(raw, "exact_constraints", file, 16),
        aggregate_clusters=integer(raw, "aggregate_clusters", file, 16),
        aggregation_p=number(raw, "aggregation_p", file) or 12.0,
        direct_limit=integer(raw, "direct_limit", file, 1500),
        verify=boolean(raw, "verify", file, True),
    )
    if opts.tolerance >= 1:
        raise InputError(f"{file}: optimize.tolerance: expected a relative change below 1, got {opts.tolerance!r}")
    if (opts.min_thickness is not None and opts.max_thickness is not None
            and opts.min_thickness >= opts.max_thickness):
        raise InputError(f"{file}: optimize.min_thickness ({opts.min_thickness}) must be below "
                         f"optimize.max_thickness ({opts.max_thickness})")
    return opts
