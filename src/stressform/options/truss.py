"""Options of the ``truss`` method (paper 004): ``[optimize]`` with ``method = "truss"``.

Lengths in the mesh's units (after ``geometry.scale``), stresses in Pa, angles in degrees.
"""

from __future__ import annotations

from typing import Annotated, Literal, Optional

from pydantic import Field, model_validator

from .common import (PRINTER_RESOLUTION_M, AutoNumber, Flag, Integer, Keyword, MethodOptions, Number, length_field,
                     stress_field)

#: Default resolution ρ (paper 004 §4.4): the largest normalised parameter range, i.e. about this
#: many truss cells along the part's longest side.
DEFAULT_RESOLUTION = 8.0

#: Default regularity β of eq. 11 (paper Fig. 7(b): 1 prefers even spacing).
DEFAULT_REGULARITY = 1.0

#: Default material budget: this fraction of the solid's volume.
DEFAULT_VOLUME_FRACTION = 0.1

#: The printer resolution used as the default least member radius (m): a 0.4 mm FDM nozzle.
DEFAULT_MIN_RADIUS_M = PRINTER_RESOLUTION_M

#: Paper 004 §4.4.3: feature edges at dihedral angles above arccos(0.9) = 25.8 deg; 30 deg here.
DEFAULT_FEATURE_ANGLE = 30.0

#: Lattice translations tried (pipeline.lattice_shifts); the stiffest is kept. 1 = the paper's
#: normalisation alone.
DEFAULT_PHASE_SEARCH = 8

#: Facets around a member tube (geometry.tubes.truss_solid).
DEFAULT_SEGMENTS = 12

#: Default safety factor on yield of the stress sizing (and against buckling), issue 26.
DEFAULT_SAFETY_FACTOR = 1.5

#: A sizing, or "auto" (None): ``"stress"`` when a stress limit is known, see ``sizing``.
Sizing = Annotated[Optional[Literal["uniform", "stress", "compliance"]], Keyword("auto")]

#: A skin thickness, or "none" (or 0): no skin.
SkinThickness = Annotated[Optional[Number], Keyword("none", zero=True)]


class TrussOptions(MethodOptions):
    """Validated options of ``truss``; ``None`` means "auto" (resolved against the problem), for
    ``skin`` no skin."""

    method: Literal["truss"] = "truss"
    resolution: Number = Field(
        DEFAULT_RESOLUTION, gt=0, description="ρ of §4.4: the parametrization is scaled so that its largest "
        "range is ρ, i.e. about ρ cells along the longest side")
    regularity: Number = Field(
        DEFAULT_REGULARITY, gt=0, description="β of eq. 11: 1 prefers even spacing, below 1 orthogonal "
        "lattice lines (Fig. 7)")
    field: Literal["stress", "axis"] = Field(
        "stress", description="`\"stress\"`: the frame field of §4.2; `\"axis\"`: identity frames, the naive "
        "axis-aligned lattice")
    volume_fraction: Number = Field(
        DEFAULT_VOLUME_FRACTION, gt=0, lt=1, description="member volume ∑ π r² l as a fraction of the "
        "solid's volume: the budget of uniform and compliance sizing; with stress sizing the volume at "
        "which the lattice phases are ranked and the axis baseline's uniform design is built")
    radius: AutoNumber = length_field(
        None, gt=0, description="one radius for every member instead of `volume_fraction` (sizing "
        "`\"uniform\"` only, and not together with `volume_fraction`); `\"auto\"`: from `volume_fraction`")
    sizing: Sizing = Field(
        None, description="`\"stress\"`: the least radii with every member's frame stress |N|/A + M r/I within "
        "the stress limit and every compressed member `safety_factor` from Euler buckling, over all load cases "
        "(fully stressed design); `\"uniform\"`: one radius for the budget (the paper, §5); `\"compliance\"`: "
        "minimum frame compliance for the budget (optimality criteria); `\"auto\"`: `\"stress\"` when a "
        "stress limit is known (`max_stress` or `material.yield_strength`) and the file names neither "
        "`volume_fraction` nor `radius`, else `\"uniform\"`")
    min_radius: AutoNumber = length_field(
        None, gt=0, description=f"least radius of the sized members; `\"auto\"`: "
        f"{DEFAULT_MIN_RADIUS_M * 1e3:g} mm (a nozzle)")
    max_radius: AutoNumber = length_field(
        None, gt=0, description="largest radius of the sized members; `\"auto\"`: cell / 4 (cell = longest "
        "side / ρ), cell / 2 with stress sizing, at least the least radius")
    max_stress: AutoNumber = stress_field(
        None, gt=0, description="limit of `sizing = \"stress\"` (largest normal stress |N|/A + M r/I), Pa; "
        "`\"auto\"`: `material.yield_strength / safety_factor`")
    safety_factor: Number = Field(
        DEFAULT_SAFETY_FACTOR, gt=0, description="divides the yield strength when `max_stress` is not given; "
        "the stress sizing also keeps every compressed member's Euler load this many times its force")
    skin: SkinThickness = length_field(
        None, gt=0, description="thickness of a solid skin (the part's surface offset inwards) united with "
        "the truss (Fig. 17 right); `\"none\"` or 0: no skin")
    feature_angle: Number = Field(
        DEFAULT_FEATURE_ANGLE, gt=0, le=180, description="degrees: boundary edges with a dihedral angle "
        "above this become members (§4.4.3; the paper: 25.8°)")
    edge_length: AutoNumber = length_field(
        None, gt=0, description="target tet edge of the analysis mesh; `\"auto\"`: cell / 3, at most 5 % of "
        "the diagonal")
    max_volume: AutoNumber = Field(
        None, gt=0, description="alternatively the largest tet volume (mesh units³; the edge of a regular "
        "tet of that volume), not together with `edge_length`; `\"auto\"`: `edge_length` decides")
    frame_rounds: Integer = Field(30, ge=1, description="rounds of Algorithm 1 (α ← 2α/3 after each)")
    segments: Integer = Field(DEFAULT_SEGMENTS, ge=3, description="facets around a tube")
    keep_inside: Flag = Field(
        False, description="split a member whose axis leaves the solid by more than half the least radius at "
        "the surface point closest to its farthest excursion, until it stays inside (issue 26 item 5); off by "
        "default: it fixes the top pylon (26.8 -> 0.54 radii, +10% members) but not yet the thin or holed "
        "arora solids (see docs); `method.members_outside` reports the largest excursion either way")
    baseline: Flag = Field(True, description="also build the axis-aligned lattice at equal volume")
    phase_search: Integer = Field(
        DEFAULT_PHASE_SEARCH, ge=1, description="lattice translations tried (step 4); the stiffest is kept, "
        "for the truss and the baseline alike; 1 = the paper's normalisation only")
    verify: Flag = Field(
        True, description="the P2 solid check of the truss and of the baseline, when their meshes are small "
        "enough (see *Verification*); `--no-verify` skips it too")
    correction_rounds: Integer = Field(
        4, ge=0, description="rounds of the correction loop (stress sizing): where the verified regular stress "
        "exceeds the limit by more than 2%, the frame stress of the members near it is scaled by the measured "
        "solid / frame ratio and the members sized again, then checked again; 0: one pass")

    @model_validator(mode="after")
    def _exclusive_keys(self):
        if self.edge_length is not None and self.max_volume is not None:
            raise ValueError("optimize.max_volume: give either edge_length or max_volume for the tet mesh, not both")
        if self.radius is not None and "volume_fraction" in self.model_fields_set:
            raise ValueError("optimize.radius: a fixed radius sets the volume; remove volume_fraction "
                             "or use radius = \"auto\"")
        if self.radius is not None and self.sizing not in (None, "uniform"):
            raise ValueError(f"optimize.radius: a fixed radius needs sizing = \"uniform\" (got {self.sizing!r}); "
                             "use volume_fraction for the budget")
        if self.min_radius is not None and self.max_radius is not None and self.min_radius > self.max_radius:
            raise ValueError(f"optimize.min_radius ({self.min_radius}) must not exceed "
                             f"optimize.max_radius ({self.max_radius})")
        return self
