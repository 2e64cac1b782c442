"""Options of the ``engrave`` method (paper 000): ``[optimize]`` with ``method = "engrave"``.

Lengths in the mesh's units (after ``geometry.scale``). The shape checks of a custom outline
(self-intersection, area) need the pattern code and stay in ``methods.engrave.options``.
"""

from __future__ import annotations

from typing import Literal, Optional, get_args

from pydantic import Field, model_validator

from .common import PRINTER_RESOLUTION_M, AutoNumber, Flag, Integer, MethodOptions, Number, int_choice, length_field

#: The printer resolution used as the default least feature epsilon of eq. 11, in metres.
DEFAULT_MIN_FEATURE_M = PRINTER_RESOLUTION_M

#: Paper 000 §5.2.2: all its experiments converged within 120 iterations.
DEFAULT_MAX_ITERATIONS = 120

#: Default number of patterns N_p.
DEFAULT_CELLS = 40

#: Default super-ellipsoid of the regular patterns: one super-ellipsoid (n = 1), p = 4 (a rounded
#: square; the paper's p is even).
DEFAULT_SUPERELLIPSOID = (1, 4.0)

Pattern = Literal["regular", "irregular", "custom"]
Orientation = Literal["free", "field", "user"]
#: Super elements: trilinear bricks with Wilson's incompatible bending modes (default: a wall one
#: super element thick is then within 1% of beam theory; plain trilinear bricks lock, 0.65 of it),
#: or the paper's plain trilinear bricks.
Element = Literal["incompatible", "trilinear"]
PATTERNS = get_args(Pattern)
ORIENTATIONS = get_args(Orientation)
ELEMENTS = get_args(Element)
#: Background sub-cubes per super-element edge (the paper's 1:8, 1:27, 1:64).
RATIOS = (2, 3, 4)


class Superellipsoid(MethodOptions):
    """The regular pattern: ``n`` super-ellipsoids turned by k pi / n (eq. 2-3), shape factor ``p``."""

    n: Integer = Field(DEFAULT_SUPERELLIPSOID[0], ge=1, le=8,
                       description="number of super-ellipsoids, turned by k pi / n (eq. 2-3)")
    p: Number = Field(DEFAULT_SUPERELLIPSOID[1], gt=1, le=32,
                      description="shape factor p of eq. 1 (the paper's p is even)")


#: Default B-spline order xi of the irregular patterns (eq. 7): cubic-like, C1 outlines.
DEFAULT_BSPLINE_ORDER = 3

Vector3 = tuple[Number, Number, Number]


class MirrorPlane(MethodOptions):
    """A plane of mirror symmetry: through ``point`` with normal ``normal`` (mesh units)."""

    point: Vector3 = Field(json_schema_extra={"allowed": "[x, y, z]"}, description="a point of the plane")
    normal: Vector3 = Field(json_schema_extra={"allowed": "[x, y, z], not zero"}, description="the plane's normal")


class EngraveOptions(MethodOptions):
    """Validated options of ``engrave``; ``None`` means "auto" (resolved against the problem).

    ``n_ellipsoids`` and ``p`` read the ``superellipsoid`` table; ``protect`` keeps the wall whole
    near loads and supports (``pipeline.protected_region``).
    """

    method: Literal["engrave"] = "engrave"
    pattern: Pattern = Field(
        "regular", description="`\"regular\"`: unions of super-ellipsoids (eq. 1-3); `\"irregular\"`: "
        "B-spline shapes following each Voronoi cell (eq. 4-7); `\"custom\"`: a user outline fitted by "
        "thin-plate splines (eq. 8)")
    dual: Flag = Field(
        False, description="keep the patterns solid and join them by struts along the Delaunay edges (and "
        "to an open boundary) instead of cutting them out (eq. 14-16)")
    cells: Integer = Field(DEFAULT_CELLS, ge=2, description="number of patterns N_p (Voronoi cells)")
    volume_fraction: Number = Field(
        0.8, gt=0, lt=1, description="volume budget: V <= fraction x the un-engraved shell's volume "
        "(eq. 19, 24)")
    outline: Optional[tuple[tuple[Number, Number], ...]] = Field(
        None, min_length=3, json_schema_extra={"allowed": "a list of at least 3 [x, y] points",
                                         "item": "[x, y] (two finite numbers)"},
        description="`custom` only (this or `pattern_file`): the outline (any scale: it is normalized by its "
        "minimum enclosing circle); a self-intersecting outline is an error")
    pattern_file: Optional[str] = Field(
        None, json_schema_extra={"allowed": "a file name, relative to the problem file"},
        description="`custom` only (this or `outline`): an `.svg` drawing (paths M L H V C S Q T A Z, "
        "polygons, polylines, rects, circles, ellipses, transforms) or a black-and-white `.png` (dark "
        "pixels, contours traced); every contour is fitted, and the pattern is their even-odd interior "
        "(a contour inside another is a hole)")
    bspline_order: Integer = Field(
        DEFAULT_BSPLINE_ORDER, ge=2, le=8,
        description="`irregular` only: the order xi of the closed B-spline through each cell's shifted "
        "vertices (eq. 7): 2 follows the cell's polygon, higher orders give rounder, smoother outlines")
    superellipsoid: Superellipsoid = Field(
        Superellipsoid(), description="`regular` only: n super-ellipsoids turned by k pi / n (eq. 2-3), "
        "shape factor p (eq. 1; the paper's p is even)")
    orientation: Orientation = Field(
        "free", description="`\"free\"`: the in-plane angle alpha of each pattern is a design variable "
        "(eq. 10); `\"field\"`: alpha follows the smoothest cross field of the surface (aligned with its "
        "boundary) and is not optimized (not with irregular patterns); `\"user\"`: alpha follows "
        "`direction` or `direction_file` and is not optimized")
    direction: Optional[Vector3] = Field(
        None, json_schema_extra={"allowed": "[x, y, z]"},
        description="`orientation = \"user\"`: one global direction; each pattern's x-axis is its "
        "projection on the pattern's tangent plane (a cell where it is normal to the surface keeps "
        "alpha = 0)")
    direction_file: Optional[str] = Field(
        None, json_schema_extra={"allowed": "a file name, relative to the problem file"},
        description="`orientation = \"user\"`: a text file of one direction `x y z` per mesh face "
        "(whitespace or commas; `#` comments), read at the face under each pattern centre")
    centers: Optional[tuple[Vector3, ...]] = Field(
        None, min_length=2, json_schema_extra={"allowed": "a list of at least 2 [x, y, z] points",
                                                "item": "[x, y, z] (three finite numbers)"},
        description="the pattern centres (projected onto the mid-surface): the Voronoi sites, kept "
        "where they are (no Lloyd relaxation); `cells` is then their number")
    symmetry: Optional[MirrorPlane] = Field(
        None, description="a plane of mirror symmetry { point = [..], normal = [..] }: the layout is "
        "mirrored across it and every pattern shares its variables with its mirror image (the "
        "mid-surface, supports and loads should be symmetric too)")
    ratio: int_choice(*RATIOS) = Field(
        3, description="background sub-cubes per super-element edge: 2, 3, 4 give the paper's 1:8, 1:27, 1:64")
    resolution: AutoNumber = length_field(
        None, gt=0, description="super-element edge length (see \"Validity\" for the accuracy it buys); "
        "`\"auto\"`: half the wall thickness")
    element: Element = Field(
        "incompatible", description="`\"incompatible\"`: trilinear bricks with Wilson's nine incompatible "
        "bending modes, condensed out per element; `\"trilinear\"`: the paper's plain bricks, which lock "
        "in bending")
    protect: Flag = Field(
        True, description="keep the wall whole within t plus one mesh edge of every load and support, so "
        "loads act on material in the optimized part, its un-engraved start and both solid checks")
    eta: AutoNumber = length_field(
        None, gt=0, description="half-width of the regularized Heaviside (eq. 18); must stay below 0.45 t; "
        "`\"auto\"`: one background cube, at most 0.4 t")
    min_feature: AutoNumber = length_field(
        None, ge=0, description=f"epsilon of eq. 11: the least gap between a pattern and its cell's boundary; "
        f"`\"auto\"`: {DEFAULT_MIN_FEATURE_M * 1e3:g} mm (printer resolution)")
    max_iterations: Integer = Field(
        DEFAULT_MAX_ITERATIONS, ge=0, description="GCMMA outer iterations (the paper's runs converged "
        "within 120; 0 evaluates the start only)")
    tolerance: Number = Field(
        1e-4, gt=0, lt=1, description="the run ends after 3 feasible iterations whose compliance changed "
        "by less than this (relative)")
    seed: Integer = Field(0, ge=0, description="seed of the Voronoi sampling")
    initial_size: AutoNumber = Field(
        None, ge=0, le=1, description="start with every pattern (and strut) at this fraction of its size "
        "range; GCMMA then brings the volume to the budget (paper Fig. 9); `\"auto\"`: the uniform sizes "
        "that meet the budget")
    verify: Flag = Field(True, description="run the independent solid check after optimizing (command line)")

    @property
    def n_ellipsoids(self) -> int:
        """Super-ellipsoids per regular pattern (``superellipsoid.n``)."""
        return self.superellipsoid.n

    @property
    def p(self) -> float:
        """Shape factor of the regular patterns (``superellipsoid.p``)."""
        return self.superellipsoid.p

    @model_validator(mode="after")
    def _pattern_keys(self):
        if self.pattern == "custom" and self.outline is None and self.pattern_file is None:
            raise ValueError("optimize.outline: a custom pattern needs an outline, a list of [x, y] points, "
                             "or a pattern_file (.svg or .png)")
        if self.outline is not None and self.pattern_file is not None:
            raise ValueError("optimize.pattern_file: give either outline or pattern_file, not both")
        if self.pattern != "custom" and self.outline is not None:
            raise ValueError("optimize.outline: only a custom pattern (pattern = \"custom\") has an outline")
        if self.pattern != "custom" and self.pattern_file is not None:
            raise ValueError("optimize.pattern_file: only a custom pattern (pattern = \"custom\") reads a drawing")
        if "bspline_order" in self.model_fields_set and self.pattern != "irregular":
            raise ValueError("optimize.bspline_order: only irregular patterns are B-splines")
        user = (self.direction is not None) + (self.direction_file is not None)
        if self.orientation == "user" and user != 1:
            raise ValueError("optimize.orientation: \"user\" needs exactly one of direction = [x, y, z] or "
                             "direction_file")
        if self.orientation != "user" and user:
            raise ValueError("optimize.direction: a user direction needs orientation = \"user\"")
        if self.direction is not None and sum(v * v for v in self.direction) <= 0:
            raise ValueError("optimize.direction: the direction is zero; give [x, y, z] not all 0")
        if self.symmetry is not None and sum(v * v for v in self.symmetry.normal) <= 0:
            raise ValueError("optimize.symmetry.normal: the plane's normal is zero; give a direction")
        if self.centers is not None and "cells" in self.model_fields_set and self.cells != len(self.centers):
            raise ValueError(f"optimize.cells: {self.cells} cells but {len(self.centers)} centers; remove cells "
                             "(the centers set it)")
        if "superellipsoid" in self.model_fields_set and self.pattern != "regular":
            raise ValueError("optimize.superellipsoid: only regular patterns are super-ellipsoids")
        if self.orientation in ("field", "user") and self.pattern == "irregular":
            raise ValueError("optimize.orientation: irregular patterns follow their Voronoi cell and have "
                             "no rotation; remove orientation")
        return self
