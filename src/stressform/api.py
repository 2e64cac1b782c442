"""The public Python API (``import stressform``): the same paths as the command line.

    >>> import stressform
    >>> problem = stressform.load_problem("bracket.toml")          # doctest: +SKIP
    >>> result = stressform.run(problem, out="out/bracket")         # doctest: +SKIP
    >>> result.metrics["compliance"], result.baseline["compliance_ratio"]   # doctest: +SKIP
    >>> table = stressform.sweep("bracket-sweep.toml", workers=2)   # doctest: +SKIP

Every function takes a problem as a validated :class:`~stressform.problem.Problem`, a path to a
problem file or a dictionary of the problem file's tables, and returns a
:class:`~stressform.workflow.base.RunResult` (``.metrics``, ``.verdict``, ``.baseline``,
``.outputs``, ``.to_json()``). Errors are :class:`~stressform.errors.InputError` (bad input) and
:class:`~stressform.errors.UnsolvableError` (cannot be solved as posed). See docs/api.md.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from . import problem as _problem
from .files import output_folder, output_lock
from . import workflow as _workflow
from .workflow.base import RunResult


def load_problem(source, base_dir: str | Path | None = None, name: str = "problem"):
    """A validated Problem from a problem file's path, or from a dict of its tables (``mesh`` paths
    then relative to ``base_dir``, default the working folder; ``name`` names its outputs)."""
    if isinstance(source, _problem.Problem):
        return source
    if isinstance(source, dict):
        folder = Path(base_dir) if base_dir is not None else Path.cwd()
        return _problem.parse_problem(source, folder / f"{name}.toml")
    return _problem.load_problem(source)


@contextlib.contextmanager
def _out(problem, out, progress=None, default=None, subfolders=()):
    """The output folder (default ``out/<problem-name>/``, or ``default(problem)``), checked and
    created before any work, and held for the call (``files.output_lock``: a second run into it
    is exit 2; temporary files a killed run left there, and in its ``subfolders``, are removed)."""
    folder = output_folder(Path(out) if out is not None else (default or _workflow.default_out)(problem))
    with output_lock(folder, subfolders=subfolders) as notes:
        for note in notes:
            (progress or (lambda msg: None))(note)
        yield folder


def analyze(problem, out: str | Path | None = None, progress=None) -> RunResult:
    """Static analysis; writes result.json, analysis.vtu, part.ply and report.html into ``out``
    (default ``out/<problem-name>/``)."""
    from .workflow.static import analyze as _analyze

    p = load_problem(problem)
    with _out(p, out, progress) as out:
        return _analyze(p, out, progress)


def run(problem, out: str | Path | None = None, verify: bool = True, resume: bool = False,
        progress=None, preview: bool = False) -> RunResult:
    """``stressform run``: analyse, or with ``[optimize]`` optimize, check and write the part
    (``preview``: the method's start only, ``max_iterations = 0``, unchecked)."""
    p = load_problem(problem)
    with _out(p, out, progress) as out:
        return _workflow.run(p, out, verify=verify, resume=resume, progress=progress, preview=preview)


def verify(problem, mesh_path: str | Path, out: str | Path | None = None, refine: int = 0,
           convergence: bool = False, baseline: str | None = None, progress=None) -> RunResult:
    """``stressform verify``: the P2 solid check of a part's closed mesh under the problem's
    supports and loads (``baseline="uniform-shell"``: also the same-volume uniform shell)."""
    from .workflow.static import verify as _verify

    p = load_problem(problem)
    with _out(p, out, progress) as out:
        return _verify(p, mesh_path, out, refine=refine, convergence=convergence, baseline=baseline,
                       progress=progress)


def field(problem, out: str | Path | None = None, progress=None) -> RunResult:
    """``stressform field``: reinforce's Michell field and quad cell layout (step 1 alone)."""
    from .workflow.reinforce import field as _field

    p = load_problem(problem)
    with _out(p, out, progress) as out:
        return RunResult(_field(p, out, progress), out)


def compare(problem, methods=None, out: str | Path | None = None, progress=None):
    """``stressform compare``: every method that applies, on the same supports, loads and limit,
    each checked by the same P2 analysis, ranked (see docs/compare.md)."""
    from .workflow.compare import compare as _compare
    from .workflow.compare import SHELL_ENTRIES, SOLID_ENTRIES, default_out

    p = load_problem(problem)
    with _out(p, out, progress, default_out, SHELL_ENTRIES + SOLID_ENTRIES) as out:   # a folder per entry
        return _compare(p, methods=methods, out=out, progress=progress)


def load_sweep(source, base_dir: str | Path | None = None):
    """A validated sweep (``.variants``: name, params, problem tables) from a sweep file's path, or
    from a dict of its tables (its ``problem`` then relative to ``base_dir``, default the working
    folder). InputError naming the variant and key when a variant is not a valid problem."""
    from .workflow.sweep_spec import Sweep, load_sweep as _load_sweep, parse_sweep

    if isinstance(source, Sweep):
        return source
    if isinstance(source, dict):
        return parse_sweep(source, (Path(base_dir) if base_dir is not None else Path.cwd()) / "sweep.toml")
    return _load_sweep(source)


def sweep(source, out: str | Path | None = None, scheduler: str | None = None, workers: int | None = None,
          resume: bool = False, progress=None, outputs_url: str | None = None):
    """``stressform sweep``: every variant of a sweep file (docs/sweep.md) run on Dask -- a local
    cluster of ``workers`` processes, or the running scheduler at ``scheduler`` -- into
    ``out/<variant>/`` (default ``out/<sweep-name>/``) with sweep.parquet, sweep.csv and sweep.html;
    ``resume`` runs only the variants without a finished row; ``outputs_url`` (fsspec: ``s3://...``)
    has the workers write the variants' folders there instead. Returns a
    :class:`~stressform.workflow.sweep.SweepResult` (``.rows``, ``.ran``, ``.skipped``, ``.failed``)."""
    from .workflow.sweep import default_out, sweep as _sweep

    s = load_sweep(source)
    with _out(s, out, progress, default_out, [v.name for v in s.variants]) as out:
        return _sweep(s, out, scheduler=scheduler, workers=workers, resume=resume, progress=progress,
                      outputs_url=outputs_url)


__all__ = ["load_problem", "analyze", "run", "verify", "field", "compare", "load_sweep", "sweep", "RunResult"]
