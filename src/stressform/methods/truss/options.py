"""Options of the ``truss`` method (``[optimize]`` with ``method = "truss"``, paper 004).

Documented for users in docs/methods/truss.md. Lengths are in the mesh's units (after
``geometry.scale``), stresses in Pa, angles in degrees.
"""

from __future__ import annotations

from dataclasses import dataclass

from ...errors import InputError
from ..options import boolean, check_known_keys, choice, integer, number

#: Default resolution ρ (paper 004 §4.4): the largest normalised parameter range, i.e. about this
#: many truss cells along the part's longest side.
DEFAULT_RESOLUTION = 8.0

#: Default regularity β of eq. 11 (paper Fig. 7(b): 1 prefers even spacing).
DEFAULT_REGULARITY = 1.0

#: Default material budget: this fraction of the solid's volume.
DEFAULT_VOLUME_FRACTION = 0.1

#: The printer resolution used as the default least member radius (m): a 0.4 mm FDM nozzle.
DEFAULT_MIN_RADIUS_M = 0.4e-3

#: Paper 004 §4.4.3: feature edges at dihedral angles above arccos(0.9) = 25.8 deg; 30 deg here.
DEFAULT_FEATURE_ANGLE = 30.0

#: Lattice translations tried (pipeline.lattice_shifts); the stiffest is kept. 1 = the paper's
#: normalisation alone.
DEFAULT_PHASE_SEARCH = 8

#: Facets around a member tube (geometry.tubes.truss_solid).
DEFAULT_SEGMENTS = 12


@dataclass(frozen=True)
class TrussOptions:
    """Validated options; ``None`` means "auto" (resolved against the problem)."""

    resolution: float = DEFAULT_RESOLUTION       # ρ: cells along the longest parameter range
    regularity: float = DEFAULT_REGULARITY       # β of eq. 11
    field: str = "stress"                        # "stress" (paper §4.2) | "axis" (identity frames)
    radius: float | None = None                  # mesh units; None = from volume_fraction
    sizing: str = "uniform"                      # "uniform" | "stress" | "compliance"
    volume_fraction: float = DEFAULT_VOLUME_FRACTION
    skin: float | None = None                    # skin thickness (mesh units); None = no skin
    min_radius: float | None = None              # mesh units; default 0.4 mm
    max_radius: float | None = None              # mesh units; default a quarter of the cell size
    feature_angle: float = DEFAULT_FEATURE_ANGLE
    edge_length: float | None = None             # tet edge length (mesh units); default from ρ
    max_volume: float | None = None              # largest tet volume (mesh units^3), alternative
    max_stress: float | None = None              # Pa; default yield_strength / safety_factor
    safety_factor: float = 1.0
    frame_rounds: int = 30                       # Algorithm 1 rounds
    segments: int = DEFAULT_SEGMENTS
    baseline: bool = True                        # also build the axis-aligned lattice
    phase_search: int = DEFAULT_PHASE_SEARCH     # lattice translations tried, the stiffest kept
    verify: bool = True                          # P2 solid check of the truss (and of the baseline)


_KEYS = {
    "method", "resolution", "regularity", "field", "radius", "sizing", "volume_fraction", "skin",
    "min_radius", "max_radius", "feature_angle", "edge_length", "max_volume", "max_stress",
    "safety_factor", "frame_rounds", "segments", "baseline", "phase_search", "verify",
}


def parse_options(raw: dict, file: str) -> TrussOptions:
    """Validate the ``[optimize]`` table of a truss problem; one-line InputError on bad keys."""
    check_known_keys(raw, _KEYS, "truss", file)
    radius = raw.get("radius", "auto")
    if radius != "auto":
        radius = number(raw, "radius", file, auto=True)
    fraction = number(raw, "volume_fraction", file)
    if fraction is not None and fraction >= 1:
        raise InputError(f"{file}: optimize.volume_fraction: expected a fraction of the solid's volume in "
                         f"(0, 1), got {fraction!r}")
    feature = number(raw, "feature_angle", file)
    if feature is not None and feature > 180:
        raise InputError(f"{file}: optimize.feature_angle: expected degrees in (0, 180], got {feature!r}")
    skin = raw.get("skin", "none")
    skin = None if skin in ("none", 0, 0.0) else number(raw, "skin", file)
    opts = TrussOptions(
        resolution=number(raw, "resolution", file) or DEFAULT_RESOLUTION,
        regularity=number(raw, "regularity", file) or DEFAULT_REGULARITY,
        field=choice(raw, "field", file, ("stress", "axis")),
        radius=None if radius == "auto" else radius,
        sizing=choice(raw, "sizing", file, ("uniform", "stress", "compliance")),
        volume_fraction=DEFAULT_VOLUME_FRACTION if fraction is None else fraction,
        skin=skin,
        min_radius=number(raw, "min_radius", file, auto=True),
        max_radius=number(raw, "max_radius", file, auto=True),
        feature_angle=DEFAULT_FEATURE_ANGLE if feature is None else feature,
        edge_length=number(raw, "edge_length", file, auto=True),
        max_volume=number(raw, "max_volume", file, auto=True),
        max_stress=number(raw, "max_stress", file, auto=True),
        safety_factor=number(raw, "safety_factor", file) or 1.0,
        frame_rounds=integer(raw, "frame_rounds", file, 30),
        segments=integer(raw, "segments", file, DEFAULT_SEGMENTS, low=3),
        baseline=boolean(raw, "baseline", file, True),
        phase_search=integer(raw, "phase_search", file, DEFAULT_PHASE_SEARCH, low=1),
        verify=boolean(raw, "verify", file, True),
    )
    if opts.edge_length is not None and opts.max_volume is not None:
        raise InputError(f"{file}: optimize.max_volume: give either edge_length or max_volume for the tet mesh, "
                         "not both")
    if opts.radius is not None and "volume_fraction" in raw:
        raise InputError(f"{file}: optimize.radius: a fixed radius sets the volume; remove volume_fraction "
                         "or use radius = \"auto\"")
    if opts.radius is not None and opts.sizing != "uniform":
        raise InputError(f"{file}: optimize.radius: a fixed radius needs sizing = \"uniform\" "
                         f"(got {opts.sizing!r}); use volume_fraction for the budget")
    if (opts.min_radius is not None and opts.max_radius is not None and opts.min_radius > opts.max_radius):
        raise InputError(f"{file}: optimize.min_radius ({opts.min_radius}) must not exceed "
                         f"optimize.max_radius ({opts.max_radius})")
    return opts
