"""Validation of ``[optimize]`` values shared by the methods: one-line InputErrors naming the key.

Every method's options module checks its table with these, so the messages read alike.
"""

from __future__ import annotations

import math

from ..errors import InputError

#: Smallest feature an FDM printer draws (nozzle width), metres: the default least wall of
#: ``thickness`` and least rib width of ``reinforce``.
PRINTER_RESOLUTION_M = 0.4e-3


def check_known_keys(raw: dict, known: set[str], method: str, file: str) -> None:
    """InputError naming the first key of ``raw`` that ``known`` (which includes "method") lacks."""
    unknown = sorted(set(raw) - known)
    if unknown:
        raise InputError(f"{file}: optimize.{unknown[0]}: unknown option of method '{method}' "
                         f"(known: {', '.join(sorted(known - {'method'}))})")


def number(raw: dict, key: str, file: str, positive: bool = True, auto: bool = False) -> float | None:
    """``raw[key]`` as a float (finite; > 0 when ``positive``); None when absent or "auto" (if allowed)."""
    v = raw.get(key)
    if v is None or (auto and v == "auto"):
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (positive and v <= 0):
        alt = ' or "auto"' if auto else ""
        raise InputError(f"{file}: optimize.{key}: expected a positive number{alt}, got {v!r}")
    return float(v)


def integer(raw: dict, key: str, file: str, default: int, low: int = 1) -> int:
    """``raw[key]`` as an int >= ``low`` (``default`` when absent)."""
    v = raw.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise InputError(f"{file}: optimize.{key}: expected an integer >= {low}, got {v!r}")
    return int(v)


def boolean(raw: dict, key: str, file: str, default: bool) -> bool:
    """``raw[key]`` as a bool (``default`` when absent)."""
    v = raw.get(key, default)
    if not isinstance(v, bool):
        raise InputError(f"{file}: optimize.{key}: expected true or false, got {v!r}")
    return v


def choice(raw: dict, key: str, file: str, allowed: tuple[str, ...]) -> str:
    """``raw[key]`` as one of ``allowed`` (the first when absent)."""
    v = raw.get(key, allowed[0])
    if v not in allowed:
        raise InputError(f"{file}: optimize.{key}: expected one of {', '.join(repr(a) for a in allowed)}, got {v!r}")
    return v


def stress_limit(problem, max_stress: float | None, safety_factor: float) -> float:
    """The von Mises limit σ0 (Pa): ``max_stress``, else the material's yield strength over the
    safety factor; InputError when neither is known."""
    if max_stress is not None:
        return float(max_stress)
    if problem.material.yield_strength is None:
        raise InputError(f"{problem.path.name}: optimize.max_stress: give the stress limit (Pa) or "
                         "material.yield_strength")
    return problem.material.yield_strength / safety_factor
