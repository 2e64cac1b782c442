"""Options of the ``reinforce`` method (``[optimize]`` with ``method = "reinforce"``).

Documented for users in docs/methods/reinforce.md. Lengths are in the mesh's units (after
``geometry.scale``), stresses in Pa. Part 1 (field and layout) uses ``max_stress``,
``cell_size``, ``field`` and ``field_thickness``; the other keys are validated now and used by the
cell optimization (part 2).
"""

from __future__ import annotations

from dataclasses import dataclass

from ...errors import InputError
from ..options import boolean, check_known_keys, choice, integer, number

#: Default cell size H as a fraction of the bounding-box diagonal: about 20 cells across a part.
CELL_SIZE_DIAGONAL_FRACTION = 0.05

#: Default largest rib height as a multiple of the cell size (a rib as tall as half its cell).
MAX_HEIGHT_CELL_FRACTION = 0.5

FIELDS = ("optimal", "stress", "curvature", "rotated45")


@dataclass(frozen=True)
class ReinforceOptions:
    """Validated options; ``None`` means "auto" (resolved against the problem by ``resolved``)."""

    max_stress: float | None = None        # Pa; default yield_strength / safety_factor
    safety_factor: float = 1.0
    cell_size: float | None = None         # H, mesh units; default 0.05 x bounding-box diagonal
    field: str = "optimal"                 # optimal | stress | curvature | rotated45 (paper Fig. 17)
    field_thickness: float | None = None   # shell thickness of the field problem; default max_height / 2 (paper §6.2)
    max_height: float | None = None        # mesh units; default 0.5 x cell_size
    min_height: float | None = None
    min_width: float | None = None
    shell_thickness: float | None = None
    volume_model: str = "exact"            # exact (paper eq. 1) | convex (narrow beams)
    diagonal: str = "short"                # short | long (paper Fig. 18)
    max_iterations: int = 30
    tolerance: float = 1e-3
    verify: bool = True


_KEYS = {
    "method", "max_stress", "safety_factor", "cell_size", "field", "field_thickness", "max_height",
    "min_height", "min_width", "shell_thickness", "volume_model", "diagonal", "max_iterations", "tolerance",
    "verify",
}


def parse_options(raw: dict | None, file: str) -> ReinforceOptions:
    """Validate the ``[optimize]`` table of a reinforce problem (None: all defaults)."""
    raw = dict(raw or {})
    check_known_keys(raw, _KEYS, "reinforce", file)
    tol = number(raw, "tolerance", file)
    opts = ReinforceOptions(
        max_stress=number(raw, "max_stress", file, auto=True),
        safety_factor=number(raw, "safety_factor", file) or 1.0,
        cell_size=number(raw, "cell_size", file, auto=True),
        field=choice(raw, "field", file, FIELDS),
        field_thickness=number(raw, "field_thickness", file, auto=True),
        max_height=number(raw, "max_height", file, auto=True),
        min_height=number(raw, "min_height", file, auto=True),
        min_width=number(raw, "min_width", file, auto=True),
        shell_thickness=number(raw, "shell_thickness", file, auto=True),
        volume_model=choice(raw, "volume_model", file, ("exact", "convex")),
        diagonal=choice(raw, "diagonal", file, ("short", "long")),
        max_iterations=integer(raw, "max_iterations", file, 30),
        tolerance=1e-3 if tol is None else tol,
        verify=boolean(raw, "verify", file, True),
    )
    if opts.tolerance >= 1:
        raise InputError(f"{file}: optimize.tolerance: expected a relative change below 1, got {opts.tolerance!r}")
    if opts.min_height is not None and opts.max_height is not None and opts.min_height >= opts.max_height:
        raise InputError(f"{file}: optimize.min_height ({opts.min_height}) must be below "
                         f"optimize.max_height ({opts.max_height})")
    return opts


def resolved_lengths(opts: ReinforceOptions, diagonal: float) -> tuple[float, float, float]:
    """(cell_size H, max_height, field_thickness) in mesh units, defaults filled from the
    bounding-box ``diagonal`` (mesh units)."""
    H = opts.cell_size or CELL_SIZE_DIAGONAL_FRACTION * diagonal
    h_max = opts.max_height or MAX_HEIGHT_CELL_FRACTION * H
    t_field = opts.field_thickness or 0.5 * h_max
    return H, h_max, t_field
