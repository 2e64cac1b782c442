"""Options of the ``thickness`` method (paper 003): ``[optimize]`` with ``method = "thickness"``.

Lengths in the mesh's units (after ``geometry.scale``), stresses in Pa, angles in degrees.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from .common import (PRINTER_RESOLUTION_M, AutoInteger, AutoNumber, Flag, Integer, MethodOptions, Number,
                     length_field, stress_field)

#: The printer resolution used as the default least wall (paper 003 §4.2: "the minimal thickness
#: available for 3D printing"), in metres.
DEFAULT_MIN_THICKNESS_M = PRINTER_RESOLUTION_M

#: Paper 003 §4.2: t^d = 0.05 x the bounding-box diagonal caps every thickness.
MAX_THICKNESS_DIAGONAL_FRACTION = 0.05


class ThicknessOptions(MethodOptions):
    """Validated options of ``thickness``; ``None`` means "auto" (resolved against the problem)."""

    method: Literal["thickness"] = "thickness"
    max_stress: AutoNumber = stress_field(
        None, gt=0, description="von Mises limit σ_max (paper eq. 5), Pa; `\"auto\"`: "
        "`material.yield_strength / safety_factor`")
    safety_factor: Number = Field(
        1.0, gt=0, description="divides the yield strength when `max_stress` is not given")
    min_thickness: AutoNumber = length_field(
        None, gt=0, description=f"least wall t_min; `\"auto\"`: {PRINTER_RESOLUTION_M * 1e3:g} mm "
        "(a printer's resolution)")
    max_thickness: AutoNumber = length_field(
        None, gt=0, description=f"cap t^d of §4.2; `\"auto\"`: {MAX_THICKNESS_DIAGONAL_FRACTION:g} × "
        "bounding-box diagonal. The per-vertex maximum is also bounded by self-intersection (below)")
    patches: AutoInteger = Field(
        None, ge=1, description="number of patches of one thickness each; `\"auto\"`: Katz–Tal's criterion")
    mode: Literal["patches", "vertex"] = Field(
        "patches", description="`\"patches\"` (the paper) or `\"vertex\"` (every vertex its own thickness, "
        "no segmentation)")
    smoothness: AutoNumber = length_field(
        None, gt=0, description="slack ζ of the smoothness constraints (eq. 5); `\"auto\"`: 0.02 × mean t_max")
    smooth_mma: Flag = Field(
        True, description="hold the smoothness rows (eq. 13) in MMA phases too: each MMA step is followed by the "
        "least-volume LP that meets them and MMA's stress rows; `false`: MMA phases without them")
    alternate: Flag = Field(
        True, description="the alternating scheme of eqs. 12–13; `false` optimizes all variables at once")
    max_iterations: Integer = Field(60, ge=1, description="SLP iterations in all")
    tolerance: Number = Field(
        1e-3, gt=0, lt=1, description="relative volume change that ends a phase (with the limit met); an MMA "
        "phase 2 uses 1e-2 (item 5)")
    transition_rings: Integer = Field(
        1, ge=1, description="vertex rings grown around patch boundaries and concave creases into "
        "transitional regions")
    crease_angle: Number = Field(
        40.0, gt=0, le=180, description="degrees: triangles at concave creases sharper than this are "
        "transitional (scanned meshes are noisy below ~30°)")
    fair_creases: Flag = Field(
        False, description="smooth the mid-surface locally (Taubin, at most a few rings around each spot) "
        "where a sharp crease or spike allows no wall of `min_thickness` before the offset sheets meet; "
        "without it those walls are thinned below `min_thickness` (the verdict's `min_feature`)")
    relieve_bounds: Flag = Field(
        True, description="where the design at the largest thickness t_max still exceeds the limit because "
        "a sharp concavity caps t_max there, smooth the mid-surface locally until it allows the wall the load "
        "needs (paper 003 §6; result.json `method.thickness_bound`); `false`: exit 3 there")
    exact_constraints: Integer = Field(
        16, ge=1, description="stress points kept as individual rows when the variables are many (adjoint "
        "method: one solve each)")
    aggregate_clusters: Integer = Field(
        16, ge=1, description="spatial regions whose other stress points form one p-norm measure each")
    aggregation_p: Number = Field(12.0, gt=0, description="the p of those measures")
    direct_limit: Integer = Field(
        1500, ge=1, description="above this many variables a phase uses MMA instead of an LP")
    verify: Flag = Field(True, description="run the solid check and the baseline after optimizing")
    correction_rounds: Integer = Field(
        4, ge=0, description="rounds of the correction loop: where the verified regular stress exceeds the "
        "limit by more than 2%, the shell stress there is scaled by the measured solid / shell ratio and the "
        "design re-optimized from where it is, then checked again; 0: one pass")

    @model_validator(mode="after")
    def _thickness_bounds(self):
        if (self.min_thickness is not None and self.max_thickness is not None
                and self.min_thickness >= self.max_thickness):
            raise ValueError(f"optimize.min_thickness ({self.min_thickness}) must be below "
                             f"optimize.max_thickness ({self.max_thickness})")
        return self
