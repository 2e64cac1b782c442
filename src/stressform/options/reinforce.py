"""Options of the ``reinforce`` method (paper 001): ``[optimize]`` with ``method = "reinforce"``.

Lengths in the mesh's units (after ``geometry.scale``), stresses in Pa. Part 1 (field and layout)
uses ``max_stress``, ``cell_size``, ``field`` and ``field_thickness``; the cell optimization
(part 2) the others.
"""

from __future__ import annotations

import typing
from typing import Annotated, Literal, get_args

from pydantic import Field, model_validator

from .common import (PRINTER_RESOLUTION_M, AutoInteger, AutoNumber, Flag, Integer, Keyword, MethodOptions, Number,
                     length_field, stress_field)

#: Default cell size H as a fraction of the bounding-box diagonal: about 20 cells across a part.
CELL_SIZE_DIAGONAL_FRACTION = 0.05

#: Default largest rib height as a multiple of the cell size (a rib as tall as half its cell).
MAX_HEIGHT_CELL_FRACTION = 0.5

#: Default size of the mesh the Michell cone program is solved on (``field_max_triangles``): about
#: 12 s of cone program on 2 cores (bench/results/field.md), 1.7-2.0 power of the triangles beyond.
FIELD_MAX_TRIANGLES = 10_000

#: An integer, or "full" / 0 (None: no limit).
FullInteger = Annotated[typing.Optional[Integer], Keyword("full", zero=True)]

FieldKind = Literal["optimal", "stress", "curvature", "rotated45"]
#: The direction fields the cells can follow (paper Fig. 17).
FIELDS = get_args(FieldKind)


class ReinforceOptions(MethodOptions):
    """Validated options of ``reinforce``; ``None`` means "auto" (resolved against the problem by
    ``methods.reinforce.options.resolved_lengths`` and the pipeline)."""

    method: Literal["reinforce"] = "reinforce"
    max_stress: AutoNumber = stress_field(
        None, gt=0, description="σ0, Pa; the Michell volume is the optimal value over σ0; `\"auto\"`: "
        "`material.yield_strength / safety_factor`")
    safety_factor: Number = Field(
        1.0, gt=0, description="divides the yield strength when `max_stress` is not given")
    cell_size: AutoNumber = length_field(
        None, gt=0, description=f"H, the target edge length of the cell layout; `\"auto\"`: "
        f"{CELL_SIZE_DIAGONAL_FRACTION:g} × bounding-box diagonal")
    field: FieldKind = Field(
        "optimal", description="the directions the cells follow: the Michell field (`optimal`), the "
        "un-optimized shell's principal stresses (`stress`), principal curvatures (`curvature`), or the "
        "optimal field turned by 45° (`rotated45`) — paper Fig. 17")
    field_thickness: AutoNumber = length_field(
        None, gt=0, description="shell thickness t of the field problem: fibres at ±t/2; `\"auto\"`: "
        "`max_height / 2` (paper §6.2 takes half the largest allowed thickness)")
    field_max_triangles: FullInteger = Field(
        FIELD_MAX_TRIANGLES, ge=100, description="the Michell cone program (paper 001 eq. 14) of a mesh with more "
        "triangles is solved on a coarsened mesh of about this many and transferred back (its cost grows as "
        "triangles^1.7-2: 12 s at 10k, 1,041 s on the 69k bunny); `\"full\"` or 0: solve on the full mesh")
    max_height: AutoNumber = length_field(
        None, gt=0, description=f"largest block height h_max (eq. 2); `\"auto\"`: "
        f"{MAX_HEIGHT_CELL_FRACTION:g} × `cell_size`")
    min_height: AutoNumber = length_field(
        None, ge=0, description="least block height (eq. 2 has none; > 0 forbids thin walls: ribs); "
        "`\"auto\"`: 0")
    min_width: AutoNumber = length_field(
        None, gt=0, description=f"least block width: narrower ribs cannot be printed (the paper has no "
        f"bound; its optimum gives ribs of 0.01 mm on the shelf); `\"auto\"`: the printer resolution, "
        f"{PRINTER_RESOLUTION_M * 1e3:g} mm")
    shell_thickness: AutoNumber = length_field(
        None, ge=0, description="base shell under the ribs (paper Table 1 h^s); `\"auto\"` or 0: ribs and "
        "walls only, open cells are holes")
    volume_model: Literal["exact", "convex"] = Field(
        "exact", description="`exact`: the non-convex block volume of eq. 1; `convex`: narrow beams Σ w h l "
        "(Fig. 24 comparison)")
    diagonal: Literal["short", "long"] = Field(
        "short", description="which diagonals split the polygonal cells (Fig. 18)")
    rib_side: Literal["both", "top", "bottom"] = Field(
        "both", description="where ribs and walls stand on the base shell: centred on the mid-surface "
        "(`both`), or on the side the surface normals point to (`top`) or the other (`bottom`), so the "
        "other face stays flat for the print bed (the paper's ribs stand on one side); the beam model is "
        "the same, the solid check measures the part as printed")
    max_iterations: Integer = Field(30, ge=1, description="local steps at most")
    tolerance: Number = Field(
        1e-3, gt=0, lt=1, description="stop at this relative volume change")
    step_size: Number = Field(
        1.0, gt=0, le=1, description="s of paper 001 Table 1: each local step moves widths and heights this "
        "fraction of the way to the local optimum (1: undamped)")
    iterations: AutoInteger = Field(
        None, ge=1, description="k of paper 001 Table 1: exactly this many local steps, in place of "
        "`max_iterations` and `tolerance`; `\"auto\"`: stop at `tolerance`")
    verify: Flag = Field(
        True, description="run the solid check and the uniform-shell baseline after `stressform run`")
    correction_rounds: Integer = Field(
        4, ge=0, description="rounds of the correction loop: where the verified regular stress exceeds the "
        "limit by more than 2%, the blocks (ribs) near it get a stress factor, the measured solid / beam-model "
        "ratio, and the cells are re-optimized from the current design, then checked again; 0: one pass")

    @model_validator(mode="after")
    def _height_bounds(self):
        if self.min_height is not None and self.max_height is not None and self.min_height >= self.max_height:
            raise ValueError(f"optimize.min_height ({self.min_height}) must be below "
                             f"optimize.max_height ({self.max_height})")
        return self
