"""Material presets: isotropic linear-elastic constants of common printing materials, SI units.

Every value is a typical datasheet or handbook figure; a printed part's real values depend on the
printer, the infill and the direction of the layers, so a problem file can override any key.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Material:
    """Isotropic material. youngs_modulus and yield_strength in Pa, density in kg/m^3."""

    name: str
    youngs_modulus: float
    poisson_ratio: float
    density: float
    yield_strength: float | None = None


PRESETS: dict[str, Material] = {
    # PLA, FDM: E 3.5 GPa, nu 0.36, 1240 kg/m^3, tensile yield ~50 MPa (typical filament data sheets,
    # e.g. Prusament PLA TDS: E 2.2-3.5 GPa, yield 50-60 MPa; density 1.24 g/cm^3).
    "PLA": Material("PLA", 3.5e9, 0.36, 1240.0, 50e6),
    # PETG, FDM: E 2.1 GPa, nu 0.38, 1270 kg/m^3, yield 50 MPa (Prusament PETG TDS: E 1.9-2.1 GPa,
    # yield 47-50 MPa, density 1.27 g/cm^3).
    "PETG": Material("PETG", 2.1e9, 0.38, 1270.0, 50e6),
    # ABS: E 3.0 GPa, nu 0.35, max stress 31.5 MPa (paper 003 Table 1); density 1040 kg/m^3 (typical
    # ABS resin data, 1.04 g/cm^3).
    "ABS": Material("ABS", 3.0e9, 0.35, 1040.0, 31.5e6),
    # Nylon PA12 (SLS): E 1.65 GPa, nu 0.35, max stress 42 MPa (paper 003 Table 1); density
    # 1010 kg/m^3 (PA12 bulk, 1.01 g/cm^3).
    "Nylon PA12": Material("Nylon PA12", 1.65e9, 0.35, 1010.0, 42e6),
    # SLA resin: E 2.5 GPa, nu 0.41, max stress 42 MPa (paper 003 Table 1); density 1180 kg/m^3
    # (typical cured standard resin, 1.18 g/cm^3).
    "SLA resin": Material("SLA resin", 2.5e9, 0.41, 1180.0, 42e6),
    # Aluminium 6061-T6: E 68.9 GPa, nu 0.33, 2700 kg/m^3, yield 276 MPa (ASM Aerospace
    # Specification Metals, Aluminum 6061-T6 data sheet).
    "aluminium 6061": Material("aluminium 6061", 68.9e9, 0.33, 2700.0, 276e6),
    # Structural steel (EN 10025 S235 / ASTM A36): E 200 GPa, nu 0.30, 7850 kg/m^3, yield 250 MPa
    # (ASTM A36 minimum yield 250 MPa; EN 1993-1-1 3.2.6 for E, nu and density).
    "steel": Material("steel", 200e9, 0.30, 7850.0, 250e6),
    # Titanium Ti-6Al-4V (grade 5, annealed; printed by laser powder-bed fusion for aerospace
    # brackets): E 113.8 GPa, nu 0.342, 4430 kg/m^3, tensile yield 880 MPa (ASM Aerospace
    # Specification Metals, Titanium Ti-6Al-4V (Grade 5), Annealed data sheet; ASTM F2924 asks at
    # least 825 MPa of powder-bed parts).
    "Ti-6Al-4V": Material("Ti-6Al-4V", 113.8e9, 0.342, 4430.0, 880e6),
}

# Accepted spellings, compared after lower-casing and dropping spaces, dashes and underscores.
_ALIASES = {"nylon": "Nylon PA12", "pa12": "Nylon PA12", "sla": "SLA resin", "resin": "SLA resin",
            "aluminium": "aluminium 6061", "aluminum": "aluminium 6061", "al6061": "aluminium 6061",
            "aluminum6061": "aluminium 6061", "6061": "aluminium 6061", "titanium": "Ti-6Al-4V",
            "ti64": "Ti-6Al-4V", "grade5": "Ti-6Al-4V"}


def _key(name: str) -> str:
    return name.lower().replace(" ", "").replace("-", "").replace("_", "")


def preset(name: str) -> Material | None:
    """The preset called ``name`` (case, spaces and dashes ignored), or None."""
    k = _key(name)
    for p in PRESETS.values():
        if _key(p.name) == k:
            return p
    return PRESETS.get(_ALIASES.get(k, ""))
