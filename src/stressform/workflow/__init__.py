"""The workflow layer: one module per method behind one interface (:class:`.base.Workflow`), a
registry, and :func:`run` -- the one path that analyse-only runs and the four methods take, shared
by the command line, the Python API and ``compare`` (DESIGN.md).

    optimize -> verify -> baseline -> write   (each method's module: thickness, reinforce, engrave, truss)
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..errors import InputError, UnsolvableError
from ..verdict import STRESS_TOLERANCE, judged_stress, stress_limit
from .base import Baseline, Check, RunResult, Workflow, quiet

#: Method name -> the module that holds its ``WORKFLOW`` (imported on first use: the CLI's --help
#: does not load numba kernels).
_MODULES = {"thickness": "thickness", "reinforce": "reinforce", "engrave": "engrave", "truss": "truss"}


class _Registry(Mapping):
    """``WORKFLOWS[name]`` -> that method's :class:`Workflow`, imported lazily."""

    def __getitem__(self, name: str) -> Workflow:
        if name not in _MODULES:
            raise KeyError(name)
        return importlib.import_module(f"{__name__}.{_MODULES[name]}").WORKFLOW

    def __iter__(self):
        return iter(_MODULES)

    def __len__(self) -> int:
        return len(_MODULES)


WORKFLOWS: Mapping[str, Workflow] = _Registry()
METHODS = tuple(_MODULES)


def default_out(problem) -> Path:
    """The default output folder of a problem: ``out/<problem-name>/``."""
    return Path("out") / problem.name


def workflow_for(problem) -> Workflow:
    """The workflow of ``problem``'s ``[optimize]`` method (InputError naming optimize.method)."""
    method = (problem.optimize or {}).get("method")
    if method not in WORKFLOWS:
        raise InputError(f"{problem.path.name}: optimize.method: unknown method {method!r} (available: "
                         f"{', '.join(METHODS)}); remove [optimize] to analyse only")
    return WORKFLOWS[method]


def verify_requested(problem) -> bool:
    """``optimize.verify`` of the problem (default true): whether runs check their part."""
    return problem.options is None or problem.options.verify


def preview_problem(problem):
    """``problem`` with ``optimize.max_iterations = 0`` (``stressform run --preview``): the method
    writes its start (layout, patterns, the report's pictures) without iterating. InputError when
    the problem has no [optimize] or its method has no iterations to skip."""
    import dataclasses

    file = problem.path.name
    if problem.options is None:
        raise InputError(f"{file}: --preview: the problem has no [optimize] table, so there is no start to "
                         "preview; run it without --preview")
    if "max_iterations" not in type(problem.options).model_fields:
        raise InputError(f"{file}: --preview: method '{problem.options.method}' has no max_iterations to set to 0; "
                         "run it without --preview")
    options = problem.options.model_copy(update={"max_iterations": 0})
    return dataclasses.replace(problem, options=options, optimize={**problem.optimize, "max_iterations": 0})


def run(problem, out: str | Path | None = None, verify: bool = True, resume: bool = False,
        progress=None, preview: bool = False) -> RunResult:
    """Analyse ``problem`` or, with ``[optimize]``, optimize it, check the printed part (unless
    ``verify`` is false or the problem sets ``optimize.verify = false``), build its baseline and
    write every output into ``out`` (default ``out/<problem-name>/``).

    ``resume`` continues an interrupted optimization from its checkpoint in ``out``; a method that
    cannot resume raises InputError (exit 2). ``preview`` writes the method's start only
    (``max_iterations = 0``, :func:`preview_problem`) and skips the solid check and the baseline.
    A design that cannot meet its limit (UnsolvableError carrying a ``result``) is still written,
    without a check, before the error propagates (exit 3).
    """
    from .static import analyze

    progress = progress or quiet
    out = Path(out) if out is not None else default_out(problem)
    if preview:
        if resume:
            raise InputError(f"{problem.path.name}: --preview and --resume: a preview starts over; give one of them")
        problem, verify = preview_problem(problem), False
    if problem.optimize is None:
        if resume:
            raise InputError(f"{problem.path.name}: --resume: the problem has no [optimize] table, so there is no "
                             "optimization to resume; run it without --resume")
        return analyze(problem, out, progress, command="run")
    wf = workflow_for(problem)
    if resume and not wf.resumable:
        raise InputError(f"{problem.path.name}: --resume: method '{wf.name}' does not checkpoint its iterations and "
                         "cannot resume; run it again without --resume")
    t_start = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    checkpoint = out / wf.checkpoint_name if wf.resumable else None
    try:
        design = (wf.optimize(problem, progress, checkpoint, resume, preview=True) if preview and wf.previewable
                  else wf.optimize(problem, progress, checkpoint, resume))
    except UnsolvableError as e:
        _write_unsolvable(wf, out, problem, e, t_start)
        raise
    timings: dict = {}
    check = baseline = None
    rounds: list = []
    if verify and verify_requested(problem):
        t0 = time.perf_counter()
        check = wf.verify(problem, design, progress)
        timings["check"] = time.perf_counter() - t0
        try:
            design, check = _correction_loop(wf, problem, design, check, rounds, timings, progress)
        except UnsolvableError as e:
            _write_unsolvable(wf, out, problem, e, t_start)
            raise
        t0 = time.perf_counter()
        if check is not None and check.part is not None:
            baseline = wf.baseline(problem, design, check, progress)
        timings["baseline"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start
    progress("writing the outputs and the report")
    facts = wf.facts(problem, design, check)
    if rounds:
        facts["correction"] = {"rounds": rounds, "max_rounds": wf.correction_rounds(problem),
                               "tolerance": STRESS_TOLERANCE}
    result = wf.write(out, problem, design, check, baseline, timings, facts=facts)
    if checkpoint is not None and checkpoint.exists():
        checkpoint.unlink()
    return RunResult(result, out, check)


def _write_unsolvable(wf, out: Path, problem, error: UnsolvableError, t_start: float) -> None:
    """Write the best design an UnsolvableError carries (``result``), unchecked, with the error."""
    partial = getattr(error, "result", None)
    if partial is not None:
        wf.write(out, problem, partial, None, None, {"total": time.perf_counter() - t_start}, error=str(error))


#: The correction loop stops when a round lowers the stress ratio by less than this fraction.
STALL_FRACTION = 0.01


def _stress_ratio(problem, check) -> tuple[float | None, float | None]:
    """(verified regular von Mises, its ratio to the verdict's stress limit) of a check."""
    if check is None or check.part is None:
        return None, None
    limit, _ = stress_limit(problem)
    value, _ = judged_stress(check.part.metrics)
    return value, (None if limit is None or value is None else value / limit)


def _correction_loop(wf, problem, design, check, rounds: list, timings: dict, progress):
    """Issue 22's loop: while the verified regular stress exceeds the limit by more than
    STRESS_TOLERANCE, let the method correct its model where it was exceeded and re-optimize from
    its design, then check again; at most ``wf.correction_rounds(problem)`` corrections. After a round
    that lowered the excess by less than STALL_FRACTION, one repair round from the best design so far
    (``wf.repair``: material added only where the limit was exceeded), if the method has one, then
    none. Appends one entry per
    checked round to ``rounds``; returns the (design, check) of the round with the lowest stress
    (its entry says ``"kept": true``)."""
    most = wf.correction_rounds(problem)
    if most <= 0:
        return design, check
    t_loop = time.perf_counter()
    best, repaired = None, False
    for k in range(1, most + 2):
        value, ratio = _stress_ratio(problem, check)
        checked = check is not None and check.part is not None
        zone = check.part.analysis.stress_zone if checked else None
        entry = {"round": k, "max_von_mises_regular": value, "stress_ratio": ratio,
                 "stress_at": np.asarray(zone["regular_at"]).tolist() if zone else None,
                 "volume": check.part.metrics.get("volume") if checked else None}
        if not checked and k > 1:        # say why this round's design has no figure (e.g. its mesh too large)
            entry["unchecked"] = "; ".join(check.notes) if check is not None and check.notes else \
                "the solid check did not run"
            progress(f"correction round {k}: not checked ({entry['unchecked']})")
        rounds.append(entry)
        if ratio is not None and (best is None or ratio < best[2]["stress_ratio"]):
            best = (design, check, entry)
        if ratio is None or ratio <= 1 + STRESS_TOLERANCE or k > most:
            break
        fix = wf.correct
        if k > 1 and rounds[-2]["stress_ratio"] is not None and ratio > rounds[-2]["stress_ratio"] * (1 - STALL_FRACTION):
            entry["stalled"] = True       # the excess does not answer to the method's variables there
            progress(f"correction stalled: round {k} left the stress at {ratio:.3f} x the limit "
                     f"(round {k - 1}: {rounds[-2]['stress_ratio']:.3f})")
            if repaired or not wf.repairs:
                break
            # one repair from the best design so far: only thickening where it was exceeded
            repaired, fix = True, wf.repair
            design, check = best[0], best[1]
            ratio = best[2]["stress_ratio"]
            entry["repair_from_round"] = best[2]["round"]
            progress(f"correction round {k}: repairing round {best[2]['round']}'s design ({ratio:.3f} x the "
                     "limit), adding material only where it was exceeded")
        else:
            progress(f"correction round {k}: the verified regular stress is {ratio:.3f} x the limit; correcting "
                     "the model where it is exceeded and re-optimizing")
        t0 = time.perf_counter()
        corrected = fix(problem, design, check, k, progress)
        if corrected is None:
            break
        new, what = corrected
        entry.update(what)
        if new is None:                  # the method found nothing its model can correct (entry says why)
            break
        design = new
        check = wf.verify(problem, design, progress)
        entry["seconds"] = time.perf_counter() - t0
    if len(rounds) > 1:
        timings["correction"] = time.perf_counter() - t_loop
    if best is not None:
        design, check, kept = best
        kept["kept"] = True
        if kept is not rounds[-1]:
            progress(f"keeping round {kept['round']}'s design (stress {kept['stress_ratio']:.3f} x the limit)")
    return design, check


__all__ = ["WORKFLOWS", "METHODS", "Workflow", "Check", "Baseline", "RunResult", "run", "workflow_for",
           "default_out", "verify_requested"]
