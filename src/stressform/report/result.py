"""result.json (public contract version 1 of DESIGN.md) from an analysis."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .. import __version__
from ..files import write_text_atomic

METRIC_KEYS = ("compliance", "max_displacement", "max_von_mises", "volume", "mass", "safety_factor")
#: A solid check's metrics: METRIC_KEYS and the regular maximum of von Mises stress with its zone
#: radius (``stressform.regular_stress``).
VERIFIED_KEYS = METRIC_KEYS + ("max_von_mises_regular", "safety_factor_regular", "regular_zone_radius")


def json_safe(x):
    """JSON-safe copy: numpy scalars and arrays to Python, non-finite floats to None."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _loads_total(f: np.ndarray, dofs_per_node: int) -> np.ndarray:
    """Total applied force (3,) of a load vector (ndof,)."""
    return f.reshape(-1, dofs_per_node)[:, :3].sum(axis=0)


def _cases(analysis) -> dict:
    """``{"cases": {name: {...}}}`` of an analysis with several load cases, else ``{}``."""
    if len(analysis.cases) < 2:
        return {}
    dpn = analysis.model.dofs_per_node
    return {"cases": {name: {"metrics": {k: c["metrics"][k] for k in METRIC_KEYS},
                             "reactions": dict(c["reactions"]), "probes": c["probes"],
                             "loads_total": _loads_total(c["f"], dpn)}
                      for name, c in analysis.cases.items()}}


def analysis_result(command: str, problem, analysis, outputs: dict) -> dict:
    """The result.json dictionary of an analysis of ``problem`` (SI units; ``units`` records the
    problem's, which its mesh and field files and messages use).

    With several load cases, ``metrics`` is their envelope and ``probes``, ``reactions`` and
    ``loads_total`` are the first case's (see ``Analysis``), and ``"cases"`` gives each case's own
    ``metrics``, ``reactions``, ``probes`` and ``loads_total``; with one case there is no ``"cases"``.
    """
    model = analysis.model
    loads_total = _loads_total(analysis.f, model.dofs_per_node)
    result = {
        "stressform_version": __version__,
        "command": command,
        "problem": problem.path.name,
        "units": problem.units,
        "model": {"kind": model.kind, "vertices": int(len(model.points)),
                  "elements": int(len(model.elements)), "dofs": int(model.ndof), "order": model.order},
        "metrics": {k: analysis.metrics[k] for k in VERIFIED_KEYS if k in analysis.metrics},
        "probes": analysis.probes,
        "reactions": {k: v for k, v in analysis.reactions.items()},
        "loads_total": loads_total,
        **_cases(analysis),
        "solver": analysis.solver,
        "timings": analysis.timings,
        "outputs": outputs,
    }
    if analysis.notes:
        result["notes"] = list(analysis.notes)
    return json_safe(result)


#: The entries every optimizing run's result.json carries (DESIGN.md), besides the analysis ones.
RUN_KEYS = ("initial", "final", "history", "outputs", "method")


def run_result(problem, *, model: dict, metrics: dict, method: dict, outputs: dict, timings: dict,
               initial: dict | None, final: dict | None, history: list, verification: dict | None = None,
               baseline: dict | None = None, notes=(), extra: dict | None = None,
               command: str = "run", facts: dict | None = None) -> dict:
    """The result.json dictionary of an optimizing run (contract version 1 of DESIGN.md, SI units;
    ``units`` records the problem's).

    Every method's workflow builds its result here, so the keys are the same for all four:
    ``metrics`` (the verified part's when it was checked, else the method's model's), ``initial`` and
    ``final`` (the part as given and as optimized, in the method's own model), ``history``,
    ``method`` (with its ``name``), ``outputs`` (``mesh`` the printed part), ``verification`` and
    ``baseline`` when checked, ``verdict`` (``stressform.verdict.build_verdict`` with the run's
    ``facts``: unverified when the part was not checked), ``notes`` (each once, in order). ``extra``
    holds further top-level entries (probes, reactions, solver, ...), placed after ``metrics``.
    """
    from ..verdict import build_verdict

    result = {"stressform_version": __version__, "command": command, "problem": problem.path.name,
              "units": problem.units, "model": model, "metrics": metrics}
    result.update(extra or {})
    result.update({"initial": initial, "final": final, "history": list(history), "method": method,
                   "timings": timings, "outputs": outputs})
    if verification is not None:
        result["verification"] = verification
    if baseline is not None:
        result["baseline"] = baseline
    if facts and facts.get("correction"):
        result["correction"] = facts["correction"]
    if facts and facts.get("printed"):
        result["print"] = facts["printed"]
    result["verdict"] = build_verdict(problem, json_safe(result), facts, checked=verification is not None)
    notes = list(dict.fromkeys(notes))
    if notes:
        result["notes"] = notes
    return json_safe(result)


def write_result(path: Path, result: dict) -> None:
    """Write result.json atomically, indented for people."""
    write_text_atomic(path, json.dumps(result, indent=2) + "\n")
