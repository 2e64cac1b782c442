"""Display units: lengths in the problem's ``geometry.units``, stresses in MPa, forces in N, energy
in J, volumes and masses in a unit that fits (mm³ or cm³, g or kg). Every message, console summary,
report and mesh or field file goes through here; result.json alone stays SI (DESIGN.md)."""

from __future__ import annotations

import math

import numpy as np

#: Metres per unit of each ``geometry.units``.
UNITS_TO_METRES = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "in": 0.0254}
#: 3MF's ``<model unit=...>`` name of each unit (3MF core specification, 3.4.1).
UNITS_3MF = {"mm": "millimeter", "cm": "centimeter", "m": "meter", "in": "inch"}
#: Metres per unit of every 3MF unit name (those a 3MF file may declare).
METRES_3MF = {"micron": 1e-6, "millimeter": 1e-3, "centimeter": 1e-2, "inch": 0.0254, "foot": 0.3048,
              "meter": 1.0}
#: The stress unit of messages, reports and field files, and pascals per unit.
STRESS_UNIT = "MPa"
PA_PER_STRESS_UNIT = 1e6


def to_length(value_si, units: str):
    """Metres (number or array) -> ``units``."""
    return np.divide(value_si, UNITS_TO_METRES[units])


def to_stress(pa):
    """Pa (number or array) -> MPa."""
    return np.divide(pa, PA_PER_STRESS_UNIT)


def number(v, digits: int = 4) -> str:
    """``v`` with ``digits`` significant digits; "-" for None or a non-finite value."""
    if v is None or not math.isfinite(float(v)):
        return "-"
    return f"{float(v):.{digits}g}"


def _with(v, unit: str, digits: int) -> str:
    text = number(v, digits)
    return text if text == "-" else f"{text} {unit}"


def fmt_length(value_si, units: str, digits: int = 4) -> str:
    """A length given in metres, in ``units``: ``fmt_length(0.0123, "mm")`` -> "12.3 mm"."""
    return _with(None if value_si is None else value_si / UNITS_TO_METRES[units], units, digits)


def fmt_point(point_si, units: str, digits: int = 4) -> str:
    """A position or displacement (3,) in metres, in ``units``: "[1, 2.5, 0] mm"."""
    v = np.asarray(point_si, dtype=np.float64) / UNITS_TO_METRES[units]
    return "[" + ", ".join(number(x, digits) for x in v) + f"] {units}"


def fmt_stress(pa, digits: int = 4) -> str:
    """A stress in Pa, in MPa: ``fmt_stress(1.23e7)`` -> "12.3 MPa"."""
    return _with(None if pa is None else pa / PA_PER_STRESS_UNIT, STRESS_UNIT, digits)


def fmt_force(newtons, digits: int = 4) -> str:
    """A force in N."""
    return _with(newtons, "N", digits)


def fmt_energy(joules, digits: int = 4) -> str:
    """An energy (compliance f·u) in J."""
    return _with(joules, "J", digits)


def volume_unit(m3, units: str) -> tuple[float, str]:
    """(m³ per unit, name) to show volumes ``m3`` (a number or several) of a part drawn in ``units``:
    mm and cm parts in cm³ from 1 cm³ up, in mm³ below; m parts in m³; in parts in in³."""
    if units in ("mm", "cm"):
        big = max((abs(float(v)) for v in np.atleast_1d(m3) if v is not None and math.isfinite(v)), default=0.0)
        return (1e-6, "cm\u00b3") if big >= 1e-6 else (1e-9, "mm\u00b3")
    return UNITS_TO_METRES[units] ** 3, f"{units}\u00b3"


def fmt_volume(m3, units: str, digits: int = 4) -> str:
    """A volume in m³, in the unit ``volume_unit`` picks: "12.3 cm³"."""
    if m3 is None:
        return "-"
    factor, name = volume_unit(m3, units)
    return _with(m3 / factor, name, digits)


def mass_unit(kg) -> tuple[float, str]:
    """(kg per unit, name) to show masses ``kg`` (a number or several): g below 1 kg, else kg."""
    big = max((abs(float(v)) for v in np.atleast_1d(kg) if v is not None and math.isfinite(v)), default=0.0)
    return (1.0, "kg") if big >= 1.0 else (1e-3, "g")


def fmt_mass(kg, digits: int = 4) -> str:
    """A mass in kg, in g below 1 kg: "41.2 g"."""
    if kg is None:
        return "-"
    factor, name = mass_unit(kg)
    return _with(kg / factor, name, digits)
