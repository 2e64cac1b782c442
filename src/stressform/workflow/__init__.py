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

from ..errors import InputError, UnsolvableError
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


def run(problem, out: str | Path | None = None, verify: bool = True, resume: bool = False,
        progress=None) -> RunResult:
    """Analyse ``problem`` or, with ``[optimize]``, optimize it, check the printed part (unless
    ``verify`` is false or the problem sets ``optimize.verify = false``), build its baseline and
    write every output into ``out`` (default ``out/<problem-name>/``).

    ``resume`` continues an interrupted optimization from its checkpoint in ``out``; a method that
    cannot resume raises InputError (exit 2). A design that cannot meet its limit (UnsolvableError
    carrying a ``result``) is still written, without a check, before the error propagates (exit 3).
    """
    from .static import analyze

    progress = progress or quiet
    out = Path(out) if out is not None else default_out(problem)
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
        design = wf.optimize(problem, progress, checkpoint, resume)
    except UnsolvableError as e:
        partial = getattr(e, "result", None)
        if partial is not None:          # the best design found is still written, unchecked
            wf.write(out, problem, partial, None, None, {"total": time.perf_counter() - t_start}, error=str(e))
        raise
    timings: dict = {}
    check = baseline = None
    if verify and verify_requested(problem):
        t0 = time.perf_counter()
        check = wf.verify(problem, design, progress)
        if check is not None and check.part is not None:
            baseline = wf.baseline(problem, design, check, progress)
        timings["check"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start
    progress("writing the outputs and the report")
    result = wf.write(out, problem, design, check, baseline, timings)
    if checkpoint is not None and checkpoint.exists():
        checkpoint.unlink()
    return RunResult(result, out, check)


__all__ = ["WORKFLOWS", "METHODS", "Workflow", "Check", "Baseline", "RunResult", "run", "workflow_for",
           "default_out", "verify_requested"]
