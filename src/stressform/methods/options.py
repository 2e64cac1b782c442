"""What the methods share about their options once the problem is loaded.

The ``[optimize]`` tables themselves are validated by ``stressform.options`` (one pydantic model
per method) when the problem file is read; this module resolves what needs the problem too.
"""

from __future__ import annotations

from typing import TypeVar

from ..errors import InputError
from ..options import PRINTER_RESOLUTION_M, MethodOptions

__all__ = ["PRINTER_RESOLUTION_M", "method_options", "stress_limit"]

M = TypeVar("M", bound=MethodOptions)


def method_options(problem, model: type[M]) -> M:
    """The problem's validated ``[optimize]`` options (``problem.options``) as ``model``; the
    model's defaults when the problem has no ``[optimize]``; InputError when ``[optimize]`` names
    another method."""
    opts = problem.options
    if opts is None:
        return model()
    if not isinstance(opts, model):
        wanted = model.model_fields["method"].default
        raise InputError(f"{problem.path.name}: optimize.method: this step runs method '{wanted}', but the "
                         f"problem's [optimize] is for '{opts.method}'")
    return opts


def stress_limit(problem, max_stress: float | None, safety_factor: float) -> float:
    """The von Mises limit σ0 (Pa): ``max_stress``, else the material's yield strength over the
    safety factor; InputError when neither is known."""
    if max_stress is not None:
        return float(max_stress)
    if problem.material.yield_strength is None:
        raise InputError(f"{problem.path.name}: optimize.max_stress: give the stress limit (Pa) or "
                         "material.yield_strength")
    return problem.material.yield_strength / safety_factor
