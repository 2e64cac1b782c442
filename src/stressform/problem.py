"""Problem files (TOML, contract version 1 of DESIGN.md) -> one validated ``Problem``.

This is the only place that reads raw problem dictionaries: everything downstream receives typed,
defaulted objects (``[optimize]``: its method's model from ``stressform.options``, in
``Problem.options``). Unknown keys are errors. Every error is an ``InputError`` whose one-line
message names the file and the key path, e.g. ``roof.toml: supports[0].fix: unknown component 'q'``.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Optional, Union

from pydantic import BaseModel, ConfigDict, ValidationError, conlist, field_validator, model_validator

from .errors import InputError
from .materials import PRESETS, Material, preset
from .options import OPTION_MODELS, MethodOptions, parse_optimize
from .options.common import PRINTER_RESOLUTION_M, dotted, key_path
from .units import UNITS_TO_METRES

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SURFACE_EXTENSIONS = (".stl", ".obj", ".ply", ".off", ".3mf")
VOLUME_EXTENSIONS = (".msh", ".vtu", ".mesh")  # .mesh: MEDIT (paper 004's own cases)
DOF_NAMES = ("x", "y", "z", "rx", "ry", "rz")
METHODS = tuple(OPTION_MODELS)
#: The load case of a load without ``case``.
DEFAULT_CASE = "default"

Vec3 = tuple[float, float, float]


Vec3Field = conlist(float, min_length=3, max_length=3)


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


# ----------------------------------------------------------------------------------------------
# Selectors
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Selector:
    """A parsed selector. ``kind`` is one of SELECTOR_KINDS; ``params`` holds its validated values
    (positions and lengths in mesh units, or bounding-box fractions when ``relative``);
    ``children`` holds the operands of all_of / any_of / not. ``text`` is a short description used
    in error messages."""

    kind: str
    params: dict = field(default_factory=dict)
    relative: bool = False
    tol: Optional[float] = None
    children: tuple = ()
    text: str = ""


def _vec(value: Any, where: str, n: int = 3) -> tuple:
    if (not isinstance(value, (list, tuple)) or len(value) != n
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)):
        raise _SelErr(f"{where}: expected a list of {n} numbers, got {value!r}")
    out = tuple(float(x) for x in value)
    if not all(math.isfinite(x) for x in out):
        raise _SelErr(f"{where}: numbers must be finite, got {value!r}")
    return out


def _num(value: Any, where: str, positive: bool = False, nonneg: bool = False) -> float:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise _SelErr(f"{where}: expected a number, got {value!r}")
    if positive and value <= 0:
        raise _SelErr(f"{where}: must be > 0, got {value!r}")
    if nonneg and value < 0:
        raise _SelErr(f"{where}: must be >= 0, got {value!r}")
    return float(value)


def _table(value: Any, where: str, required: set, optional: set = frozenset()) -> dict:
    if not isinstance(value, dict):
        raise _SelErr(f"{where}: expected a table {{ {', '.join(sorted(required))} = ... }}, got {value!r}")
    unknown = set(value) - required - set(optional)
    if unknown:
        raise _SelErr(f"{where}: unknown key '{sorted(unknown)[0]}' (allowed: {', '.join(sorted(required | set(optional)))})")
    missing = required - set(value)
    if missing:
        raise _SelErr(f"{where}: missing key '{sorted(missing)[0]}'")
    return value


class _SelErr(ValueError):
    pass


SELECTOR_KINDS = ("all", "box", "plane", "sphere", "point", "vertices", "faces", "group", "facing",
                  "extreme", "all_of", "any_of", "not")


def parse_selector(raw: Any, where: str = "select") -> Selector:
    """Validate one selector of DESIGN.md into a ``Selector``. Raises ValueError naming ``where``."""
    if raw == "all":
        return Selector("all", text="all")
    if isinstance(raw, str):
        raise _SelErr(f"{where}: unknown selector {raw!r} (use \"all\" or a table such as {{ box = {{ min = [..], max = [..] }} }})")
    if not isinstance(raw, dict):
        raise _SelErr(f"{where}: expected \"all\" or a selector table, got {raw!r}")
    kinds = [k for k in raw if k in SELECTOR_KINDS]
    modifiers = {"relative", "tol"}
    unknown = set(raw) - set(SELECTOR_KINDS) - modifiers
    if unknown:
        raise _SelErr(f"{where}: unknown selector key '{sorted(unknown)[0]}' (selectors: {', '.join(SELECTOR_KINDS)})")
    if len(kinds) != 1:
        raise _SelErr(f"{where}: give exactly one selector kind, got {kinds or 'none'}")
    kind = kinds[0]
    value = raw[kind]
    w = f"{where}.{kind}"
    relative = raw.get("relative", False)
    if not isinstance(relative, bool):
        raise _SelErr(f"{where}.relative: expected true or false, got {relative!r}")
    tol = None
    if "tol" in raw:
        tol = _num(raw["tol"], f"{where}.tol", nonneg=True)
    params: dict = {}
    children: tuple = ()
    if kind == "all":
        if value is not True:
            raise _SelErr(f"{w}: write select = \"all\"")
    elif kind == "box":
        _table(value, w, {"min", "max"})
        lo, hi = _vec(value["min"], f"{w}.min"), _vec(value["max"], f"{w}.max")
        if any(a > b for a, b in zip(lo, hi)):
            raise _SelErr(f"{w}: min must not exceed max in any axis, got min={list(lo)} max={list(hi)}")
        params = {"min": lo, "max": hi}
    elif kind == "plane":
        _table(value, w, {"point", "normal"})
        params = {"point": _vec(value["point"], f"{w}.point"), "normal": _vec(value["normal"], f"{w}.normal")}
        if math.hypot(*params["normal"]) == 0:
            raise _SelErr(f"{w}.normal: must not be zero")
    elif kind == "sphere":
        _table(value, w, {"center", "radius"})
        params = {"center": _vec(value["center"], f"{w}.center"),
                  "radius": _num(value["radius"], f"{w}.radius", positive=True)}
    elif kind == "point":
        params = {"point": _vec(value, w)}
    elif kind in ("vertices", "faces"):
        if (not isinstance(value, list) or not value
                or not all(isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in value)):
            raise _SelErr(f"{w}: expected a non-empty list of non-negative integer ids, got {value!r}")
        params = {"ids": tuple(value)}
    elif kind == "group":
        if not isinstance(value, str) or not value:
            raise _SelErr(f"{w}: expected a group name (OBJ 'g' or 'o' line), got {value!r}")
        params = {"name": value}
    elif kind == "facing":
        _table(value, w, {"direction"}, {"angle"})
        params = {"direction": _vec(value["direction"], f"{w}.direction"),
                  "angle": _num(value.get("angle", 30.0), f"{w}.angle", nonneg=True)}
        if math.hypot(*params["direction"]) == 0:
            raise _SelErr(f"{w}.direction: must not be zero")
        if params["angle"] > 180:
            raise _SelErr(f"{w}.angle: must be in [0, 180] degrees, got {params['angle']}")
    elif kind == "extreme":
        _table(value, w, {"axis"}, {"side", "tol"})
        axis = value["axis"]
        if axis not in ("x", "y", "z"):
            raise _SelErr(f"{w}.axis: expected \"x\", \"y\" or \"z\", got {axis!r}")
        side = value.get("side", "min")
        if side not in ("min", "max"):
            raise _SelErr(f"{w}.side: expected \"min\" or \"max\", got {side!r}")
        params = {"axis": "xyz".index(axis), "side": side}
        if "tol" in value:
            tol = _num(value["tol"], f"{w}.tol", nonneg=True)
    elif kind in ("all_of", "any_of"):
        if not isinstance(value, list) or not value:
            raise _SelErr(f"{w}: expected a non-empty list of selectors")
        children = tuple(parse_selector(v, f"{w}[{i}]") for i, v in enumerate(value))
    elif kind == "not":
        children = (parse_selector(value, w),)
    text = _describe(kind, params, children)
    return Selector(kind, params, relative, tol, children, text)


def _describe(kind: str, params: dict, children: tuple) -> str:
    if kind in ("all_of", "any_of"):
        return f"{kind}[{', '.join(c.text for c in children)}]"
    if kind == "not":
        return f"not {children[0].text}"
    if kind == "point":
        return f"point {list(params['point'])}"
    if kind in ("vertices", "faces"):
        ids = list(params["ids"])
        return f"{kind} {ids[:5]}{'...' if len(ids) > 5 else ''}"
    if kind == "group":
        return f"group '{params['name']}'"
    if kind == "extreme":
        return f"extreme {params['side']} {'xyz'[params['axis']]}"
    return kind


# ----------------------------------------------------------------------------------------------
# Plausible ranges
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Plausible:
    """A physically generous range ``[low, high]`` of one kind of value, in ``unit`` (SI, or
    ``"x the part's size"`` for a relative one); ``hint`` is the way out printed after it."""

    low: float
    high: float
    unit: str
    hint: str


#: What a value of each kind can physically be (docs/problem-file.md "Plausible ranges" gives each
#: one's reason). Outside its range a value is a slip of units or a typo, and left alone it
#: overflows downstream (exit 1) or makes the stiffness matrix so ill-scaled that the solve fails
#: as if supports were missing (issue 23). Checked once: the values a problem file gives when it is
#: loaded (``plausible``), those that need the mesh when the model is built
#: (``analysis.check_plausible_mesh``). Loads are checked by their non-zero magnitude (a zero
#: load is the "no load" error's business).
PLAUSIBLE = {
    # the softest gels and foams ~1e3 Pa .. diamond 1.2e12 Pa, with a factor ~10 to spare
    "modulus": Plausible(1e3, 1e13, "Pa", "check the units (Pa)"),
    # massless (no gravity) .. osmium 2.26e4 kg/m^3, with a factor ~4 to spare
    "density": Plausible(0.0, 1e5, "kg/m^3", "check the units (kg/m^3)"),
    # foams ~1e4 Pa .. the ideal strength of graphene ~1.3e11 Pa, with a factor ~10 to spare
    "strength": Plausible(1e3, 1e12, "Pa", "check the units (Pa)"),
    # a micro-part's pico-newtons .. the weight of ~100 million tonnes
    "force": Plausible(1e-12, 1e12, "N", "check the units (N)"),
    # a breath of air (1e-6 Pa) .. three times the pressure at the centre of the earth
    "surface load": Plausible(1e-6, 1e12, "Pa", "check the units (Pa)"),
    # micro-gravity 1e-6 m/s^2 .. ultracentrifuges' ~1e7 m/s^2, with a factor 10 to spare
    "acceleration": Plausible(1e-6, 1e8, "m/s^2", "check the units (m/s^2)"),
    # unit conversions and model scale-ups are far inside; beyond, set geometry.units instead
    "scale": Plausible(1e-6, 1e6, "", "geometry.scale multiplies the mesh's coordinates; for a change of "
                       "units set geometry.units"),
    # the bounding-box diagonal: a micro-part of 1 micrometre .. a 10 km structure
    "part size": Plausible(1e-6, 1e4, "m", "check geometry.units and geometry.scale"),
    # a wall of a millionth of the part (a film) .. a wall as thick as the part is large
    "thickness": Plausible(1e-6, 1.0, "x the part's size", "check the value and geometry.units"),
}


#: The range of each kind of load's magnitude.
LOAD_RANGE = {"force": "force", "traction": "surface load", "pressure": "surface load", "gravity": "acceleration"}


def range_text(r: Plausible) -> str:
    """``"1e3..1e13 Pa"``: the range of ``r`` as messages and the docs print it."""
    def num(v: float) -> str:
        if v == 0 or not math.isfinite(v):
            return f"{v:g}"
        m, e = f"{v:.0e}".split("e")
        if float(f"{v:.0e}") != v or int(e) == 0:
            return f"{v:g}"
        return f"{m}e{int(e)}"
    return f"{num(r.low)}..{num(r.high)}" + (f" {r.unit}" if r.unit else "")


def plausible(value: float, kind: str | Plausible, where: str, shown: str | None = None) -> float:
    """``value`` if it lies in ``PLAUSIBLE[kind]``, else an InputError naming ``where`` (``file:
    key``) and the range: ``p.toml: material.E: 1e+300 Pa is outside the plausible range
    1e3..1e13 Pa; check the units (Pa)``. ``kind`` names an entry of PLAUSIBLE or is a
    range of its own; ``shown`` replaces the printed value (e.g. in mesh units)."""
    r = PLAUSIBLE[kind] if isinstance(kind, str) else kind
    if math.isfinite(value) and r.low <= value <= r.high:
        return value
    if not math.isfinite(value):
        raise InputError(f"{where}: must be finite, got {value!r}; give a number in the plausible range "
                         f"{range_text(r)}")
    text = shown if shown is not None else f"{value:.4g}" + (f" {r.unit}" if r.unit else "")
    raise InputError(f"{where}: {text} is outside the plausible range {range_text(r)}; {r.hint}")


# ----------------------------------------------------------------------------------------------
# Sections
# ----------------------------------------------------------------------------------------------

def _positive_finite(v, unit_hint: str = ""):
    """A validator's check: ``v`` itself when None or a positive finite number, else ValueError."""
    if v is not None and not (v > 0 and math.isfinite(v)):
        raise ValueError(f"must be a positive finite number{unit_hint}")
    return v


class GeometrySpec(_Strict):
    mesh: str
    kind: Literal["shell", "solid"]
    units: Literal["m", "cm", "mm", "in"]
    thickness: Optional[float] = None
    scale: float = 1.0
    #: where the wall lies about the given surface: centred on it ("mid"), or on the side its normals
    #: point to ("outside") or away from them ("inside") -- the given surface is then a face of the
    #: part, flat on the bed for a flat sheet
    offset: Literal["mid", "inside", "outside"] = "mid"

    @field_validator("thickness")
    @classmethod
    def _positive_thickness(cls, v):
        return _positive_finite(v, " (in the mesh's units)")

    @field_validator("scale")
    @classmethod
    def _positive_scale(cls, v):
        return _positive_finite(v)


class MaterialSpec(_Strict):
    preset: Optional[str] = None
    E: Optional[float] = None
    nu: Optional[float] = None
    density: Optional[float] = None
    yield_strength: Optional[float] = None


class SupportSpec(_Strict):
    name: Optional[str] = None
    select: Any
    fix: Union[str, list[str]]


class LoadSpec(_Strict):
    name: Optional[str] = None
    select: Any = "all"
    force: Optional[Vec3Field] = None
    traction: Optional[Vec3Field] = None
    pressure: Optional[float] = None
    gravity: Optional[Vec3Field] = None
    case: Optional[str] = None

    @model_validator(mode="after")
    def _one_kind(self):
        given = [k for k in ("force", "traction", "pressure", "gravity") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of force, traction, pressure, gravity"
                             + (f" (got {', '.join(given)})" if given else ""))
        return self


class ProbeSpec(_Strict):
    name: str
    point: Vec3Field


class AnalysisSpec(_Strict):
    solver: Literal["auto", "direct", "amg", "superlu"] = "auto"
    order: Literal[1, 2] = 1
    repair: bool = False


class VerdictSpec(_Strict):
    """``[verdict]``: what a part must meet to pass (DESIGN.md "verdict"). Lengths in mesh units,
    stresses in Pa; every key optional."""

    max_stress: Optional[float] = None        # Pa; default: the method's limit, else yield / safety_factor
    safety_factor: float = 1.0                # divides the yield strength when no limit is given
    max_displacement: Optional[float] = None  # mesh units; default 5% of the bounding-box diagonal
    zone_radius: Optional[float] = None       # mesh units; default max(wall thickness, 2 element sizes)
    min_feature: Optional[float] = None       # mesh units; default 0.4 mm (one line of a 0.4 mm nozzle)

    @field_validator("max_stress", "safety_factor", "max_displacement", "zone_radius", "min_feature")
    @classmethod
    def _positive(cls, v):
        return _positive_finite(v)


class PrintSpec(_Strict):
    """``[print]``: how the part will be printed (issue 23). Lengths in mesh units; every key optional."""

    nozzle: Optional[float] = None            # mesh units; the least wall, rib or member (default 0.4 mm)
    build_direction: Optional[Vec3Field] = None   # "up" on the printer; overhangs are reported
    overhang_angle: float = 45.0              # degrees from the build direction a face may lean unsupported

    @field_validator("nozzle")
    @classmethod
    def _nozzle_positive(cls, v):
        return _positive_finite(v)

    @field_validator("build_direction")
    @classmethod
    def _direction(cls, v):
        if v is not None and not (all(math.isfinite(x) for x in v) and math.fsum(x * x for x in v) > 0):
            raise ValueError("must be a finite, non-zero vector such as [0, 0, 1]")
        return v

    @field_validator("overhang_angle")
    @classmethod
    def _angle(cls, v):
        if not (0 < v < 90):
            raise ValueError("must be an angle in degrees between 0 and 90 (45 for most FDM printers)")
        return v


class ProblemFile(_Strict):
    geometry: GeometrySpec
    material: MaterialSpec = MaterialSpec()
    supports: list[SupportSpec] = []
    loads: list[LoadSpec] = []
    probes: list[ProbeSpec] = []
    analysis: AnalysisSpec = AnalysisSpec()
    verdict: VerdictSpec = VerdictSpec()
    print: PrintSpec = PrintSpec()
    optimize: Optional[dict] = None
    check: Optional[dict] = None  # expected values for the examples' regression tests


# ----------------------------------------------------------------------------------------------
# The validated problem
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Support:
    name: str
    selector: Selector
    dofs: tuple[int, ...]  # indices into DOF_NAMES (0..5)


@dataclass(frozen=True)
class Load:
    """One load. ``kind`` in force | traction | pressure | gravity; ``value`` a 3-vector (N, Pa,
    m/s^2) or a scalar (pressure, Pa). ``case`` names the load case it belongs to: loads of one
    case act together (DEFAULT_CASE when the file gives none)."""

    name: str
    selector: Selector
    kind: str
    value: Any
    case: str = DEFAULT_CASE


@dataclass(frozen=True)
class Probe:
    name: str
    point: Vec3  # mesh units


@dataclass(frozen=True)
class Problem:
    """A validated problem. Lengths in the mesh's own units unless named ``*_si``."""

    path: Path
    name: str
    mesh_path: Path
    kind: str
    units: str
    scale: float
    thickness: Optional[float]
    material: Material
    supports: tuple[Support, ...]
    loads: tuple[Load, ...]
    probes: tuple[Probe, ...]
    solver: str
    order: int
    repair: bool
    optimize: Optional[dict]
    check: Optional[dict]
    #: ``[optimize]`` validated into its method's model (``stressform.options``); None without it.
    options: Optional[MethodOptions] = None
    #: ``[verdict]``: the limits a part is judged against (defaults when the table is absent).
    verdict: VerdictSpec = VerdictSpec()
    #: ``[print]``: nozzle (least feature) and build direction (defaults when the table is absent).
    printing: PrintSpec = PrintSpec()
    #: ``geometry.offset``: the wall centred on the given surface ("mid") or on one side of it.
    offset: str = "mid"

    @property
    def length_to_si(self) -> float:
        """Factor from the mesh's coordinates (after ``scale``) to metres."""
        return UNITS_TO_METRES[self.units]

    @property
    def nozzle(self) -> float:
        """The least printable feature in mesh units: ``[print] nozzle``, else 0.4 mm."""
        return self.printing.nozzle if self.printing.nozzle is not None else PRINTER_RESOLUTION_M / self.length_to_si

    @property
    def thickness_si(self) -> Optional[float]:
        return None if self.thickness is None else self.thickness * self.length_to_si

    @property
    def load_cases(self) -> tuple[str, ...]:
        """The load cases' names, in the order of their first load (empty without loads)."""
        return tuple(dict.fromkeys(ld.case for ld in self.loads))


def _pydantic_message(err: ValidationError, docs: str = "docs/problem-file.md") -> str:
    """``key.path: what is wrong`` for the first error of ``err`` (an unknown key first); ``docs``
    names the page an unknown key's message points to."""
    errors = err.errors()
    # an unknown key explains the 'missing' error that often comes with it (a misspelt key)
    e = next((x for x in errors if x["type"] == "extra_forbidden"), errors[0])
    typ, msg = e["type"], e["msg"]
    loc = dotted(key_path(e["loc"], keep_last=typ == "extra_forbidden"))
    if typ == "extra_forbidden":
        return f"{loc}: unknown key (check the spelling; see {docs})"
    if typ == "missing":
        if loc == "geometry.units":             # no default: a file without units was silently metres
            return f"geometry.units is required: {' | '.join(UNITS_TO_METRES)}"
        return f"{loc}: missing required key"
    inp = e.get("input")
    if typ in ("too_short", "too_long"):
        return f"{loc}: expected a list of 3 numbers (got {inp!r})"
    if typ.endswith("_type") or typ == "literal_error":
        return f"{loc}: {msg.lower()} (got {inp!r})"
    return f"{loc}: {msg.replace('Value error, ', '')}"


def _parse_fix(fix: Union[str, list[str]], where: str) -> tuple[int, ...]:
    items = [fix] if isinstance(fix, str) else list(fix)
    if not items:
        raise InputError(f"{where}: empty list; name components among x y z rx ry rz, \"all\" or \"pin\"")
    dofs: set[int] = set()
    for it in items:
        if it == "all":
            dofs.update(range(6))
        elif it == "pin":
            dofs.update(range(3))
        elif it in DOF_NAMES:
            dofs.add(DOF_NAMES.index(it))
        else:
            raise InputError(f"{where}: unknown component {it!r}; use x y z rx ry rz, \"all\" or \"pin\"")
    return tuple(sorted(dofs))


def _resolve_material(spec: MaterialSpec, file: str) -> Material:
    base = None
    if spec.preset is not None:
        base = preset(spec.preset)
        if base is None:
            raise InputError(f"{file}: material.preset: unknown preset {spec.preset!r}; presets: "
                             + ", ".join(PRESETS))
    E = spec.E if spec.E is not None else (base.youngs_modulus if base else None)
    nu = spec.nu if spec.nu is not None else (base.poisson_ratio if base else None)
    rho = spec.density if spec.density is not None else (base.density if base else None)
    ys = spec.yield_strength if spec.yield_strength is not None else (base.yield_strength if base else None)
    if E is None:
        raise InputError(f"{file}: material.E: missing; give E (Pa) or a preset ({', '.join(PRESETS)})")
    if nu is None:
        raise InputError(f"{file}: material.nu: missing; give nu or a preset")
    if math.isfinite(E) and not E > 0:           # a non-finite E: plausible() says "must be finite"
        raise InputError(f"{file}: material.E: Young's modulus must be positive (Pa), got {E!r}")
    plausible(E, "modulus", f"{file}: material.E")
    if not (-1.0 < nu < 0.5):
        raise InputError(f"{file}: material.nu: Poisson's ratio must lie in (-1, 0.5), got {nu!r}")
    if rho is None:
        rho = 0.0
    if rho < 0:
        raise InputError(f"{file}: material.density: must be >= 0 (kg/m^3), got {rho!r}")
    plausible(rho, "density", f"{file}: material.density")
    if ys is not None:
        if math.isfinite(ys) and not ys > 0:
            raise InputError(f"{file}: material.yield_strength: must be positive (Pa), got {ys!r}")
        plausible(ys, "strength", f"{file}: material.yield_strength")
    name = base.name if base and spec.E is None and spec.nu is None else (spec.preset or "custom")
    return Material(name, float(E), float(nu), float(rho), None if ys is None else float(ys))


def _names(items: list, what: str, file: str) -> list[str]:
    """Each support's or load's name (default ``what-N``); duplicates are an InputError."""
    names: list[str] = []
    for i, it in enumerate(items):
        name = it.name or f"{what}-{i + 1}"
        if name in names:
            raise InputError(f"{file}: {what}s[{i}].name: duplicate name {name!r}")
        names.append(name)
    return names


def parse_problem(data: dict, path: Path) -> Problem:
    """Validate a problem dictionary read from ``path`` into a ``Problem`` (raises InputError)."""
    file = path.name
    try:
        raw = ProblemFile.model_validate(data)
    except ValidationError as err:
        raise InputError(f"{file}: {_pydantic_message(err)}") from None

    g = raw.geometry
    mesh_path = (path.parent / g.mesh).resolve()
    ext = mesh_path.suffix.lower()
    if ext not in SURFACE_EXTENSIONS + VOLUME_EXTENSIONS:
        raise InputError(f"{file}: geometry.mesh: unsupported format '{ext or g.mesh}'; use one of "
                         + " ".join(e[1:].upper() for e in SURFACE_EXTENSIONS + VOLUME_EXTENSIONS))
    if not mesh_path.is_file():
        raise InputError(f"{file}: geometry.mesh: file '{g.mesh}' not found (paths are relative to the problem file)")
    if g.kind == "solid" and g.offset != "mid":
        raise InputError(f"{file}: geometry.offset = \"{g.offset}\" is for shells (kind = \"shell\"): a solid is "
                         "printed as it is drawn; remove the key")
    if g.kind == "shell" and g.thickness is None:
        raise InputError(f"{file}: geometry.thickness: a shell needs a wall thickness (in {g.units})")
    if g.kind == "shell" and ext in VOLUME_EXTENSIONS:
        raise InputError(f"{file}: geometry.kind: a shell needs a surface mesh (mid-surface), got a {ext[1:].upper()} file")

    if g.kind == "shell" and raw.analysis.order != 1:
        raise InputError(f"{file}: analysis.order: order = {raw.analysis.order} sets the tetrahedra of a solid (P2); "
                         "a shell is analysed by the flat shell element, which has no order: remove the key "
                         "(or give a solid mesh with kind = \"solid\")")
    plausible(g.scale, "scale", f"{file}: geometry.scale", f"{g.scale:.4g}")
    if g.thickness is not None:                 # against the part's size once the mesh is read
        size, rel = PLAUSIBLE["part size"], PLAUSIBLE["thickness"]
        wall = Plausible(size.low * rel.low, size.high * rel.high, "m",
                         f"a wall is {range_text(rel)}, parts are {range_text(size)}; {rel.hint}")
        plausible(g.thickness * UNITS_TO_METRES[g.units], wall, f"{file}: geometry.thickness",
                  f"{g.thickness:.4g} {g.units}")
    material = _resolve_material(raw.material, file)

    try:
        supports = []
        for i, (s, name) in enumerate(zip(raw.supports, _names(raw.supports, "support", file))):
            dofs = _parse_fix(s.fix, f"{file}: supports[{i}].fix")
            if g.kind == "solid" and any(d >= 3 for d in dofs) and not (
                    isinstance(s.fix, str) and s.fix == "all"):
                raise InputError(f"{file}: supports[{i}].fix: a solid has no rotational DOFs; use x y z, \"pin\" or \"all\"")
            supports.append(Support(name, parse_selector(s.select, f"supports[{i}].select"), dofs))
        loads = []
        for i, (ld, name) in enumerate(zip(raw.loads, _names(raw.loads, "load", file))):
            kind = next(k for k in ("force", "traction", "pressure", "gravity") if getattr(ld, k) is not None)
            value = getattr(ld, kind)
            value = float(value) if kind == "pressure" else tuple(float(v) for v in value)
            vals = [value] if kind == "pressure" else list(value)
            if not all(math.isfinite(v) for v in vals):
                raise InputError(f"{file}: loads[{i}].{kind}: values must be finite")
            magnitude = math.hypot(*vals)
            if magnitude > 0:
                plausible(magnitude, LOAD_RANGE[kind], f"{file}: loads[{i}].{kind}",
                          f"{'|' + kind + '|' if kind != 'pressure' else ''} {magnitude:.4g} "
                          f"{PLAUSIBLE[LOAD_RANGE[kind]].unit}".strip())
            if kind == "gravity" and material.density <= 0:
                raise InputError(f"{file}: loads[{i}].gravity: needs material.density > 0")
            if ld.case is not None and not ld.case.strip():
                raise InputError(f"{file}: loads[{i}].case: expected a non-empty case name, got {ld.case!r}")
            loads.append(Load(name, parse_selector(ld.select, f"loads[{i}].select"), kind, value,
                              DEFAULT_CASE if ld.case is None else ld.case))
        probes = []
        for i, p in enumerate(raw.probes):
            if not all(math.isfinite(v) for v in p.point):
                raise InputError(f"{file}: probes[{i}].point: values must be finite")
            probes.append(Probe(p.name, tuple(float(v) for v in p.point)))
    except _SelErr as e:
        raise InputError(f"{file}: {e}") from None

    optimize = raw.optimize
    options = None if optimize is None else parse_optimize(optimize, file)
    for key, value in (("optimize.max_stress", getattr(options, "max_stress", None)),
                       ("verdict.max_stress", raw.verdict.max_stress)):
        if isinstance(value, (int, float)):
            plausible(float(value), "strength", f"{file}: {key}")

    return Problem(path=path.resolve(), name=path.stem, mesh_path=mesh_path, kind=g.kind, units=g.units,
                   scale=g.scale, thickness=g.thickness, offset=g.offset, material=material, supports=tuple(supports),
                   loads=tuple(loads), probes=tuple(probes), solver=raw.analysis.solver,
                   order=raw.analysis.order, repair=raw.analysis.repair, optimize=optimize,
                   check=raw.check, options=options, verdict=raw.verdict, printing=raw.print)


def load_problem(path: str | Path) -> Problem:
    """Read and validate a problem file (TOML). Raises InputError (exit 2) on any bad input."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"problem file '{path}' is a folder; give the problem's .toml file")
    if not path.is_file():
        raise InputError(f"problem file '{path}' not found")
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise InputError(f"{path.name}: cannot be read: {e.strerror}") from None
    try:
        text = raw.decode("utf-8-sig")          # a byte-order mark, as some editors write, is not content
    except UnicodeDecodeError as e:
        raise InputError(f"{path.name}: not UTF-8 text (byte {e.start}: {raw[e.start:e.start + 1]!r}); a problem "
                         "file is TOML text") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path.name}: not valid TOML: {e}") from None
    return parse_problem(data, path)


def _toml_key(key: str) -> str:
    return key if key and all(c.isalnum() or c in "-_" for c in key) else json.dumps(key)


def _toml_value(value: Any) -> str:
    """One TOML value: strings, numbers, booleans, arrays and (inline) tables."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if math.isnan(value) else ("inf" if value > 0 else "-inf"))
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)     # a JSON string is a TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"no TOML value for {type(value).__name__}")


def problem_toml(data: dict) -> str:
    """The text of a problem file with the tables ``data`` (``tomllib.loads`` gives ``data`` back):
    each top-level table as ``[name]``, each array of tables as ``[[name]]`` items, nested tables
    inline."""
    lines = []
    for name, value in data.items():
        if isinstance(value, dict):
            lines += ["", f"[{_toml_key(name)}]"] + [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()]
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for item in value:
                lines += ["", f"[[{_toml_key(name)}]]"] + [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in item.items()]
        else:
            lines.insert(0, f"{_toml_key(name)} = {_toml_value(value)}")
    return "\n".join(lines).lstrip("\n") + "\n"


#: ``[check]`` entries under this prefix assert the verdict, which only a checked part has (a verified
#: run, or an analysis: its own analysis is the check); a ``--no-verify`` run's verdict is the model's.
VERDICT_CHECK_PREFIX = "verdict."


def split_checks(checks: dict) -> tuple[dict, dict]:
    """An example's ``[check]`` table as (the method's and analysis' entries, the ``verdict.*`` entries)."""
    verdict = {k: v for k, v in checks.items() if k.startswith(VERDICT_CHECK_PREFIX)}
    return {k: v for k, v in checks.items() if k not in verdict}, verdict


def _checked(result: dict) -> bool:
    """Whether ``result``'s verdict judges a checked part: a solid check ran, or it is an analysis
    (no method: the analysis of the part as given is the check)."""
    return bool(result.get("verification")) or "method" not in result


def check_failures(result: dict, checks: dict) -> list[str]:
    """The entries of an example's ``[check]`` table that ``result`` (result.json as a dict) misses.

    Every entry is ``"dotted.path" = {expected, rel_tol (default 1e-6), abs_tol (default 0), source}``;
    a value passes when ``|got - expected| <= max(rel_tol |expected|, abs_tol)`` (pytest.approx's
    rule). Integer parts of a path index lists. A ``verdict.*`` entry fails on the result of a method
    run without its solid check (the verdict is then the model's; an entry expecting
    ``"unverified"`` excepted): assert those on a verified run, and leave them out of an unverified
    one's table explicitly (:func:`split_checks`). Returns one line per failing, missing or
    unsourced entry (empty: all hold).
    """
    failures = []
    for key, spec in checks.items():
        if not spec.get("source"):
            failures.append(f"{key}: the check must name its source")
            continue
        if (key.startswith(VERDICT_CHECK_PREFIX) and spec.get("expected") != "unverified"
                and not _checked(result)):
            failures.append(f"{key}: the run was not verified (its verdict is the method model's); "
                            "a verified run asserts it")
            continue
        value = result
        try:
            for part in key.split("."):
                value = value[int(part)] if isinstance(value, list) else value[part]
        except (KeyError, IndexError, ValueError, TypeError):
            failures.append(f"{key}: not in result.json")
            continue
        expected = spec["expected"]
        if isinstance(expected, str):           # e.g. "verdict.status" = { expected = "pass" }
            if value != expected:
                failures.append(f"{key} = {value!r}, expected {expected!r}")
            continue
        tol = max(spec.get("rel_tol", 1e-6) * abs(expected), spec.get("abs_tol", 0.0))
        if not abs(value - expected) <= tol:
            failures.append(f"{key} = {value!r}, expected {expected!r} within {tol:.3g}")
    return failures
