"""The verdict of a part (DESIGN.md "verdict"): does the printed part meet what it must?

Every analysed or optimized part gets ``{"status": "pass" | "fail" | "unverified", "checks": [...]}``
with one entry per check -- ``name``, ``value``, ``limit``, ``pass`` (None: not judged) and ``where``
(a point in metres, or None) -- in result.json's SI units:

- ``stress``: the regular maximum of von Mises stress (outside ``regular_zone_radius`` of supported
  nodes and point-like loads, where elastic stress is singular; ``stressform.regular_stress``)
  against the limit: ``[verdict] max_stress``, else the method's own limit (``optimize.max_stress``
  or yield / ``optimize.safety_factor``), else yield / ``[verdict] safety_factor``. The entry says
  which stress it judged (``measure``: ``"regular"``, or ``"peak"`` where a model has no zones) and
  carries the peak beside it. A value within STRESS_TOLERANCE over the limit passes (the
  correction loop's target, issue 22).
- ``displacement``: the largest displacement against the range where linear analysis holds
  (``[verdict] max_displacement``, default DISPLACEMENT_FRACTION of the part's bounding-box
  diagonal).
- ``connected``: the printed part is one piece.
- ``min_feature``: the thinnest wall, rib or member against ``[verdict] min_feature`` (default
  MIN_FEATURE_M, one extrusion line of a 0.4 mm nozzle), where the method knows it.
- the method's own promises (e.g. ``volume``: engrave's and the truss's volume budget).

``status`` is ``fail`` when a judged check fails, ``unverified`` when the part was not checked as a
solid (the figures are the method's model's) or a check could not be judged, else ``pass``.
"""

from __future__ import annotations

import numpy as np

from .options.common import PRINTER_RESOLUTION_M

#: A stress or budget within this fraction over its limit passes (FE discretization of the check).
STRESS_TOLERANCE = 0.02
#: A material budget holds within this fraction over its target (the method's volume bookkeeping).
BUDGET_TOLERANCE = 0.01
#: Linear analysis holds for displacements up to this fraction of the part's size (diagonal).
DISPLACEMENT_FRACTION = 0.05
#: Thinnest printable feature by default (m): one extrusion line of a 0.4 mm nozzle, the
#: methods' own default least wall (``options.common.PRINTER_RESOLUTION_M``).
MIN_FEATURE_M = PRINTER_RESOLUTION_M


def stress_limit(problem) -> tuple[float | None, str]:
    """The stress limit a part is judged against (Pa) and where it comes from (a key path)."""
    v = problem.verdict
    if v.max_stress is not None:
        return float(v.max_stress), "verdict.max_stress"
    ys = problem.material.yield_strength
    opts = problem.options
    if opts is not None and "max_stress" in type(opts).model_fields:
        if opts.max_stress is not None:
            return float(opts.max_stress), "optimize.max_stress"
        if ys is not None and "safety_factor" in type(opts).model_fields:
            return float(ys / opts.safety_factor), f"material.yield_strength / optimize.safety_factor ({opts.safety_factor:g})"
    if ys is None:
        return None, "no limit: the material has no yield_strength and [verdict] no max_stress"
    return float(ys / v.safety_factor), f"material.yield_strength / verdict.safety_factor ({v.safety_factor:g})"


def judged_stress(metrics: dict) -> tuple[float | None, str]:
    """The von Mises stress a verdict judges in ``metrics`` (SI) and which it is: the regular
    maximum where the analysis has singular zones, else the peak (a frame model)."""
    regular = metrics.get("max_von_mises_regular")
    return (regular, "regular") if regular is not None else (metrics.get("max_von_mises"), "peak")


def stress_passes(value: float, limit: float) -> bool:
    """The verdict's stress rule: ``value`` at most STRESS_TOLERANCE over ``limit`` (Pa)."""
    return bool(value <= limit * (1 + STRESS_TOLERANCE))


def connected_pieces(elements: np.ndarray, n_points: int) -> int:
    """Number of connected pieces of a mesh whose elements (m, k) share nodes."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    e = np.asarray(elements)
    rows = np.repeat(e[:, 0], e.shape[1] - 1)
    cols = e[:, 1:].ravel()
    g = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_points, n_points))
    used = np.zeros(n_points, dtype=bool)
    used[e.ravel()] = True
    _, label = connected_components(g, directed=False)
    return int(len(np.unique(label[used])))


def analysis_facts(analysis) -> dict:
    """What a verdict reads off an analysis (SI): ``size`` (bounding-box diagonal), ``pieces``, and
    where the regular maximum and the peak are (``stress_zone``)."""
    P = analysis.model.points
    facts = {"size": float(np.linalg.norm(P.max(axis=0) - P.min(axis=0))),
             "pieces": connected_pieces(analysis.model.elements, len(P))}
    z = analysis.stress_zone
    if z:
        facts.update({"stress_at": np.asarray(z["regular_at"]).tolist(), "peak": z["peak"],
                      "peak_at": np.asarray(z["peak_at"]).tolist()})
    return facts


def check(name: str, value, limit, passed, where=None, **extra) -> dict:
    """One entry of ``verdict.checks``."""
    return {"name": name, "value": value, "limit": limit, "pass": passed, "where": where, **extra}


def budget_check(fraction: float, target: float, of: str) -> dict:
    """The ``volume`` check of a method that promises a material budget: ``fraction`` of ``of``'s
    volume used against the ``target`` fraction (within BUDGET_TOLERANCE)."""
    return check("volume", float(fraction), float(target), bool(fraction <= target * (1 + BUDGET_TOLERANCE)),
                 limit_from=f"optimize.volume_fraction (of {of})", tolerance=BUDGET_TOLERANCE)


def build_verdict(problem, result: dict, facts: dict | None = None, checked: bool = True) -> dict:
    """The verdict block of ``result`` (result.json as a dict, SI) for ``problem``.

    ``facts``: ``analysis_facts`` of the checked part and what the method adds (``min_feature`` [m],
    ``checks``: further ready entries, ``size`` / ``pieces`` where no analysis gave them).
    ``checked``: the metrics are those of an independent analysis of the part (a solid check, or
    ``analyze`` of the part as given); False: the method's own model only.
    """
    facts = facts or {}
    # the verified figures where the part was checked (a truss's top-level metrics are its frame's)
    m = (result.get("verification") or {}).get("metrics") or result.get("metrics") or {}
    checks = []
    limit, basis = stress_limit(problem)
    value, measure = judged_stress(m)
    if value is not None:
        checks.append(check("stress", value, limit, None if limit is None else stress_passes(value, limit),
                            facts.get("stress_at"), measure=measure,
                            peak=facts.get("peak", m.get("max_von_mises")), peak_at=facts.get("peak_at"),
                            zone_radius=m.get("regular_zone_radius"), limit_from=basis,
                            **({"step_zone_radius": m["step_zone_radius"],
                                "step_zone_kind": m.get("step_zone_kind", "sharp steps")} if m.get("step_zone_radius") else {}),
                            tolerance=STRESS_TOLERANCE, source="verified" if checked else "model"))
    d = m.get("max_displacement")
    if d is not None:
        if problem.verdict.max_displacement is not None:
            dlim, dbasis = problem.verdict.max_displacement * problem.length_to_si, "verdict.max_displacement"
        elif facts.get("size"):
            dlim, dbasis = DISPLACEMENT_FRACTION * facts["size"], f"{100 * DISPLACEMENT_FRACTION:g}% of the part's size"
        else:
            dlim, dbasis = None, "the part's size is unknown"
        checks.append(check("displacement", d, dlim, None if dlim is None else bool(d <= dlim),
                            limit_from=dbasis))
    printed = facts.get("printed") or {}
    if printed.get("bodies") is not None:          # the printed file's bodies (what the slicer gets)
        checks.append(check("connected", int(printed["bodies"]), 1, printed["bodies"] == 1,
                            checked_pieces=facts.get("pieces"), of="the printed mesh"))
    elif facts.get("pieces") is not None:
        checks.append(check("connected", int(facts["pieces"]), 1, facts["pieces"] == 1))
    if facts.get("min_feature") is not None:
        if problem.verdict.min_feature is not None:
            flim = problem.verdict.min_feature * problem.length_to_si
        elif problem.printing.nozzle is not None:
            flim = problem.printing.nozzle * problem.length_to_si
        else:
            flim = MIN_FEATURE_M
        checks.append(check("min_feature", float(facts["min_feature"]), flim,
                            bool(facts["min_feature"] >= flim * (1 - 1e-9)), facts.get("min_feature_at")))
    checks += list(facts.get("checks", []))
    if any(c["pass"] is False for c in checks):
        status = "fail"
    elif not checked or any(c["pass"] is None for c in checks) or not checks:
        status = "unverified"
    else:
        status = "pass"
    return {"status": status, "checks": checks}


def failed_checks(verdict: dict | None) -> list[dict]:
    """The checks of ``verdict`` that failed."""
    return [c for c in (verdict or {}).get("checks", []) if c["pass"] is False]
