"""``stressform sweep``: the variants of a sweep file (docs/sweep.md), each a ``workflow.run`` in a
Dask task, on a local cluster or any running Dask scheduler.

    sweep file -> validated variants (sweep_spec) -> one task per variant -> DIR/<variant>/ + sweep.parquet,
                                                                            sweep.csv, sweep.html

A task receives its problem as tables and its mesh as bytes (scattered to the workers once per
mesh), runs in a temporary folder on the worker and returns every output file as bytes, so the
workers need no shared filesystem, only stressform installed. A variant that fails is a row with
its error and exit code; a task whose worker died is rerun on another (the scheduler's
``allowed-failures``, then ``TASK_RETRIES`` retries). Rows are written as results arrive (whole
files, renamed into place), so an interrupted sweep continues with ``resume``.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import io
import json
import logging
import os
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError, StressformError
from ..files import atomic_path, write_bytes_atomic, write_text_atomic
from ..problem import problem_toml
from .base import quiet
from .sweep_spec import Sweep, Variant, params_text

#: Thread settings of every worker: one solver thread per worker process, so N workers use N cores
#: (MKL's PARDISO, OpenMP, OpenBLAS and numba's parallel kernels would otherwise each start one
#: thread per core in every worker).
THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "NUMBA_NUM_THREADS": "1"}
#: Retries of a task after the scheduler gave up on it (KilledWorker: its workers died running it).
TASK_RETRIES = 2
#: Seconds to wait for a scheduler given by address.
CONNECT_TIMEOUT_S = 20
TABLE_NAME, CSV_NAME, HTML_NAME = "sweep.parquet", "sweep.csv", "sweep.html"
#: Exit codes of a variant that ``resume`` counts as finished (0 done; 2, 3: its input or problem,
#: which a rerun repeats). Exit 1 (a bug, or a task the cluster lost) runs again.
FINISHED_EXIT_CODES = (0, 2, 3)
#: The figures of each row after the axis columns (docs/sweep.md "sweep.parquet").
FIGURE_COLUMNS = ("verdict", "method", "verified", "mass", "volume", "compliance", "max_von_mises_regular",
                  "max_von_mises", "max_displacement", "stress_limit", "baseline", "compliance_ratio",
                  "max_stress_ratio", "time_s", "exit_code", "error", "report", "worker", "sha")

log = logging.getLogger(__name__)


def default_out(sweep: Sweep) -> Path:
    """The default folder of a sweep: ``out/<sweep-file-name>/``."""
    return Path("out") / sweep.name


# ----------------------------------------------------------------------------------------------
# The task (runs on a worker)
# ----------------------------------------------------------------------------------------------

def pin_threads() -> None:
    """One solver thread in this process: THREAD_ENV for libraries not loaded yet, and numba's
    thread count when it is (a worker started without THREAD_ENV in its environment)."""
    for key, value in THREAD_ENV.items():
        os.environ[key] = value
    import sys

    if "numba" in sys.modules:
        sys.modules["numba"].set_num_threads(1)


def run_variant(name: str, problem: dict, problem_file: str, mesh_name: str, mesh: bytes,
                outputs_url: str | None = None) -> dict:
    """Run one variant: ``problem`` (the problem file's tables), its mesh file's bytes as
    ``mesh_name``, through ``workflow.run`` in a temporary folder. Returns a dict: ``exit_code``
    (DESIGN.md; 0 done), ``error`` (one line or None), ``time_s`` (s, the run alone), ``result``
    (result.json's dict or None), ``files`` (output path relative to the run's folder -> bytes; None
    for each file written to ``outputs_url``/<name>/ instead, by fsspec from this worker),
    ``worker`` (host and pid)."""
    import socket

    pin_threads()
    from ..problem import parse_problem
    from . import WORKFLOWS, run as run_workflow

    method = (problem.get("optimize") or {}).get("method")
    with contextlib.suppress(Exception):     # the method's modules imported before the clock starts; an
        WORKFLOWS[method]                    # import error is raised again by the run, into its row
    t0 = time.perf_counter()
    exit_code, error, result = 0, None, None
    with tempfile.TemporaryDirectory(prefix="stressform-sweep-") as tmp:
        tmp = Path(tmp)
        (tmp / mesh_name).write_bytes(mesh)
        data = copy.deepcopy(problem)
        data["geometry"]["mesh"] = mesh_name
        out = tmp / "out"
        try:
            result = run_workflow(parse_problem(data, tmp / problem_file), out).result
        except StressformError as e:
            exit_code, error = e.exit_code, str(e)
        except Exception as e:  # a bug in this variant: recorded, the sweep goes on
            log.exception("variant %s", name)
            exit_code, error = 1, f"internal error ({type(e).__name__}: {e}); this is a bug, please report it"
        seconds = time.perf_counter() - t0
        files = {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()} \
            if out.is_dir() else {}
    if result is None and "result.json" in files:      # an unsolvable design is written with its error
        result = json.loads(files["result.json"])
    if outputs_url is not None and files:
        try:
            upload(files, variant_url(outputs_url, name))
            files = dict.fromkeys(files)
        except Exception as e:  # fsspec's and its backends' errors (credentials, network) vary
            files = {}
            if exit_code == 0:
                exit_code, error = 2, (f"--outputs-url {outputs_url}: cannot write the outputs of variant {name} "
                                       f"({type(e).__name__}: {e}); check the URL and the workers' access to it")
    return {"name": name, "exit_code": exit_code, "error": error, "time_s": seconds, "result": result,
            "files": files, "worker": f"{socket.gethostname()}:{os.getpid()}"}


def variant_url(outputs_url: str, name: str) -> str:
    """Where a variant's outputs go under an fsspec URL: ``<outputs_url>/<name>``."""
    return f"{outputs_url.rstrip('/')}/{name}"


def upload(files: dict, url: str) -> None:
    """Write ``files`` (relative path -> bytes) under the fsspec ``url`` (each file one put: an object
    store never shows half of one)."""
    import fsspec

    fs, root = fsspec.core.url_to_fs(url)
    for rel, data in files.items():
        path = f"{root}/{rel}"
        fs.makedirs(path.rsplit("/", 1)[0], exist_ok=True)
        fs.pipe_file(path, data)


def check_outputs_url(url: str) -> None:
    """InputError (exit 2) for an fsspec URL the workers cannot write to: an unknown protocol, one
    whose package is missing here, or ``memory://`` (each worker's memory is its own)."""
    import fsspec

    try:
        fs, _ = fsspec.core.url_to_fs(url)
    except (ValueError, ImportError) as e:
        raise InputError(f"--outputs-url {url}: {e}; give a URL fsspec can write (file://, s3://, gcs://, ...) "
                         "with its package installed") from None
    if "memory" in ((fs.protocol,) if isinstance(fs.protocol, str) else fs.protocol):
        raise InputError(f"--outputs-url {url}: a memory filesystem lives in one process, the workers' outputs "
                         "would be lost; give a shared one (file:// on a shared disk, s3://, ...)")


# ----------------------------------------------------------------------------------------------
# Rows and tables
# ----------------------------------------------------------------------------------------------

def variant_row(sweep: Sweep, variant: Variant, outcome: dict) -> dict:
    """The table row of a finished variant: ``variant``, one column per axis (its key path), then
    FIGURE_COLUMNS (SI: kg, m^3, J, Pa, m, s). The figures are the verified solid's where the part
    was checked (``verified``), else the method model's."""
    r = outcome.get("result") or {}
    checked = r.get("verification")
    metrics = (checked or {}).get("metrics") or r.get("metrics") or {}
    base = r.get("baseline") or {}
    stress = next((c for c in (r.get("verdict") or {}).get("checks", []) if c.get("name") == "stress"), {})
    ok = outcome["exit_code"] == 0
    report = None
    if "report.html" in outcome.get("files", {}):
        uploaded = outcome.get("outputs_url")
        report = f"{variant_url(uploaded, variant.name)}/report.html" if uploaded else f"{variant.name}/report.html"
    row = {"variant": variant.name, **{k: variant.params[k] for k in sweep.keys}}
    row.update({
        "verdict": (r.get("verdict") or {}).get("status") if ok else "error",
        "method": (variant.problem.get("optimize") or {}).get("method", "analysis"),
        "verified": bool(checked),
        **{k: metrics.get(k) for k in ("mass", "volume", "compliance", "max_von_mises_regular", "max_von_mises",
                                       "max_displacement")},
        "stress_limit": stress.get("limit"),
        "baseline": base.get("kind"), "compliance_ratio": base.get("compliance_ratio"),
        "max_stress_ratio": base.get("max_stress_ratio"),
        "time_s": outcome.get("time_s"), "exit_code": outcome["exit_code"], "error": outcome.get("error"),
        "report": report, "worker": outcome.get("worker"), "sha": variant.sha})
    return row


def _column(values: list):
    """A pyarrow array of one column; values of mixed types (e.g. numbers and "auto") as JSON text."""
    import pyarrow as pa

    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return pa.array([None if v is None else json.dumps(v) for v in values], pa.string())


def _csv_cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return repr(value) if isinstance(value, float) else str(value)


def write_tables(out: Path, rows: list[dict]) -> None:
    """``sweep.parquet`` and ``sweep.csv`` of ``rows`` (one per variant, in order), each written whole
    to a temporary name and renamed."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = list(dict.fromkeys(k for row in rows for k in row))
    table = pa.table({c: _column([row.get(c) for row in rows]) for c in columns})
    with atomic_path(out / TABLE_NAME) as tmp:
        pq.write_table(table, tmp)
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows([_csv_cell(row.get(c)) for c in columns] for row in rows)
    write_text_atomic(out / CSV_NAME, text.getvalue())


def read_rows(out: Path) -> list[dict]:
    """The rows of ``out/sweep.parquet`` ([] when there is none; InputError when it cannot be read)."""
    path = out / TABLE_NAME
    if not path.is_file():
        return []
    import pyarrow.parquet as pq

    try:
        return pq.read_table(path).to_pylist()
    except Exception as e:  # pyarrow raises several kinds for a damaged file
        raise InputError(f"{path}: cannot be read ({type(e).__name__}: {e}); run the sweep without --resume, "
                         "or into another folder") from None


def finished_rows(out: Path, sweep: Sweep) -> dict[str, dict]:
    """Variant name -> its row in ``out``'s table, for the variants a resumed sweep skips: the same
    problem and mesh (``sha``) and an exit code in FINISHED_EXIT_CODES."""
    shas = {v.name: v.sha for v in sweep.variants}
    return {row["variant"]: row for row in read_rows(out)
            if shas.get(row.get("variant")) == row.get("sha") and row.get("exit_code") in FINISHED_EXIT_CODES}


def _write_variant(out: Path, sweep: Sweep, variant: Variant, outcome: dict) -> None:
    """The variant's outputs into ``out/<variant>/``, beside its problem file (the base problem's
    name, its mesh named relative to it: ``stressform run`` on it repeats the variant)."""
    folder = out / variant.name
    for rel, data in outcome["files"].items():
        if data is None:                          # written to --outputs-url by the worker
            continue
        if Path(rel).is_absolute() or ".." in Path(rel).parts:
            raise ValueError(f"variant {variant.name}: the worker returned an output outside its folder: {rel}")
        write_bytes_atomic(folder / rel, data)
    problem = copy.deepcopy(variant.problem)
    problem["geometry"]["mesh"] = Path(os.path.relpath(variant.mesh_path, folder.resolve())).as_posix()
    header = f"# variant {variant.name} of {sweep.path.name}: {params_text(variant.params)}\n"
    write_text_atomic(folder / sweep.problem_path.name, header + problem_toml(problem))


# ----------------------------------------------------------------------------------------------
# The sweep (runs where it is called)
# ----------------------------------------------------------------------------------------------

@dataclass
class SweepResult:
    """What :func:`sweep` returns: ``rows`` (one dict per variant, in order: sweep.parquet's),
    ``out`` (the folder), ``ran`` and ``skipped`` (variant names: run now, finished before and kept
    by ``resume``), ``dashboard`` (the Dask dashboard's address, or None)."""

    rows: list[dict]
    out: Path
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    dashboard: str | None = None

    @property
    def failed(self) -> list[str]:
        """The variants that did not run to the end (exit code not 0)."""
        return [r["variant"] for r in self.rows if r["exit_code"] != 0]

    def to_json(self) -> str:
        return json.dumps({"out": str(self.out), "ran": self.ran, "skipped": self.skipped, "rows": self.rows},
                          indent=2)


def _dashboard(client) -> str | None:
    """The address of the scheduler's dashboard (None when it serves none)."""
    if "dashboard" not in (client.scheduler_info().get("services") or {}):
        return None
    return client.dashboard_link


def _dashboard_line(address: str | None, local: bool) -> str:
    """The console line of the dashboard; a local one without bokeh says how to get its plots."""
    if address is None:
        return "dashboard: the scheduler serves none"
    import importlib.util

    plots = "" if not local or importlib.util.find_spec("bokeh") else " (its plots need bokeh: pip install bokeh)"
    return f"dashboard: {address}{plots}"


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int | None, progress):
    """A ``distributed.Client``: to the scheduler at ``scheduler``, else to a LocalCluster of
    ``workers`` processes (default: one per core) with one thread each and THREAD_ENV."""
    from distributed import Client, LocalCluster

    if scheduler:
        if workers is not None:
            raise InputError("--workers sets the size of the local cluster; a cluster given by --scheduler has its "
                             "own workers: leave one of them out")
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as e:
            raise InputError(f"--scheduler {scheduler}: no Dask scheduler answered within {CONNECT_TIMEOUT_S} s "
                             f"({type(e).__name__}: {e}); check the address (tcp://host:8786), or leave --scheduler "
                             "out to run on a local cluster") from None
        with client:
            n = len(client.nthreads())
            progress(f"connected to the Dask scheduler at {scheduler}: {n} worker{'s' if n != 1 else ''}"
                     + ("; waiting for a worker to join (Ctrl-C stops)" if n == 0 else ""))
            if n == 0:                           # the meshes are scattered to the workers first
                client.wait_for_workers(1)
            yield client
        return
    if workers is not None and workers < 1:
        raise InputError(f"--workers {workers}: give at least 1 worker process")
    n = workers or (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count())
    with _quiet_dask(), LocalCluster(n_workers=n, threads_per_worker=1, processes=True, env=dict(THREAD_ENV),
                                     silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        progress(f"local Dask cluster: {n} worker process{'es' if n != 1 else ''}, one thread each")
        yield client


@contextlib.contextmanager
def _quiet_dask():
    """Dask's own INFO and WARNING lines (cluster start, workers restarted) off the console while a
    local cluster runs: the sweep's progress lines say what happened to the variants."""
    logger = logging.getLogger("distributed")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def _lost(variant: Variant, future) -> dict:
    """The outcome of a task the cluster could not run to the end (its worker died too often, or it
    was cancelled)."""
    try:
        exc = future.exception()
    except Exception as e:  # a cancelled future raises instead of returning its exception
        exc = e
    way_out = ("install stressform (this version) on the workers" if isinstance(exc, ImportError) else
               "--resume runs it again")
    return {"name": variant.name, "exit_code": 1, "files": {}, "result": None, "time_s": None, "worker": None,
            "error": f"the Dask task of variant {variant.name} did not finish ({type(exc).__name__}: {exc}); {way_out}"}


def sweep(sweep: Sweep, out: str | Path | None = None, scheduler: str | None = None, workers: int | None = None,
          resume: bool = False, progress=None, outputs_url: str | None = None) -> SweepResult:
    """Run every variant of ``sweep`` (``resume``: those ``out`` has no finished row of) on Dask and
    write ``out/<variant>/``, ``sweep.parquet``, ``sweep.csv`` and ``sweep.html`` (default
    ``out/<sweep-name>/``). ``scheduler``: a running Dask scheduler's address; else a LocalCluster
    of ``workers`` processes. ``outputs_url``: the workers write each variant's outputs to
    ``<outputs_url>/<variant>/`` (fsspec) instead of sending them back (``out`` keeps the tables,
    sweep.html and each variant's problem file)."""
    progress = progress or quiet
    if outputs_url is not None:
        check_outputs_url(outputs_url)
    out = Path(out) if out is not None else default_out(sweep)
    out.mkdir(parents=True, exist_ok=True)
    kept = finished_rows(out, sweep) if resume else {}
    todo = [v for v in sweep.variants if v.name not in kept]
    rows = dict(kept)
    progress(f"sweep {sweep.path.name}: {len(sweep.variants)} variants of {sweep.problem_path.name} ({sweep.mode} "
             f"over {', '.join(sweep.keys)})" + (f"; {len(kept)} finished before, {len(todo)} to run" if resume else ""))
    result = SweepResult([], out, skipped=[v.name for v in sweep.variants if v.name in kept])
    try:
        if todo:
            with dask_client(scheduler, workers, progress) as client:
                result.dashboard = _dashboard(client)
                progress(_dashboard_line(result.dashboard, local=not scheduler))
                _run_all(client, sweep, todo, out, rows, result, progress, outputs_url)
    finally:
        result.rows = [rows[v.name] for v in sweep.variants if v.name in rows]
        if result.rows:
            write_tables(out, result.rows)
            from ..report.sweep import write_sweep_html

            write_sweep_html(out / HTML_NAME, result.rows, sweep.keys, title=f"stressform sweep: {sweep.name}",
                             subtitle=f"{len(sweep.variants)} variants of {sweep.problem_path.name} ({sweep.mode})")
    return result


def _run_all(client, sweep: Sweep, todo: list[Variant], out: Path, rows: dict, result: SweepResult, progress,
             outputs_url: str | None):
    """Submit one task per variant of ``todo`` and record each as it finishes."""
    from distributed import as_completed

    meshes = {}
    for path in dict.fromkeys(v.mesh_path for v in todo):
        meshes[path] = client.scatter(path.read_bytes(), broadcast=True, hash=True)
    token = uuid.uuid4().hex[:8]
    futures = {client.submit(run_variant, v.name, v.problem, sweep.problem_path.name, v.mesh_path.name,
                             meshes[v.mesh_path], outputs_url, key=f"stressform-variant-{v.name}-{token}",
                             retries=TASK_RETRIES, pure=False): v for v in todo}
    failed = 0
    for k, future in enumerate(as_completed(futures), 1):
        v = futures[future]
        outcome = future.result() if future.status == "finished" else _lost(v, future)
        outcome["outputs_url"] = outputs_url
        _write_variant(out, sweep, v, outcome)
        rows[v.name] = variant_row(sweep, v, outcome)
        write_tables(out, [rows[x.name] for x in sweep.variants if x.name in rows])
        result.ran.append(v.name)
        failed += outcome["exit_code"] != 0
        running = min(sum(len(keys) for keys in client.processing().values()), sum(client.nthreads().values()))
        what = rows[v.name]["verdict"] if outcome["exit_code"] == 0 else f"exit {outcome['exit_code']}: {outcome['error']}"
        took = f", {outcome['time_s']:.1f} s" if outcome.get("time_s") is not None else ""
        progress(f"{v.name} ({params_text(v.params)}): {what}{took} | {k - failed} done, {running} running, "
                 f"{failed} failed, {len(todo) - k} to go")
        future.release()


#: How many failed variants the console summary names.
SUMMARY_FAILURES = 5


def sweep_summary(res: SweepResult) -> list[str]:
    """The console lines after a sweep: the verdicts, the failed variants, where the outputs are."""
    counts: dict = {}
    for r in res.rows:
        counts[r["verdict"]] = counts.get(r["verdict"], 0) + 1
    lines = [f"  sweep      {len(res.rows)} variants: {', '.join(f'{n} {v}' for v, n in counts.items())} "
             f"(ran {len(res.ran)}, kept {len(res.skipped)} finished before)"]
    failed = [r for r in res.rows if r["exit_code"] != 0]
    lines += [f"  {r['variant']:<10} exit {r['exit_code']}: {r['error']}" for r in failed[:SUMMARY_FAILURES]]
    if len(failed) > SUMMARY_FAILURES:
        lines.append(f"  ... and {len(failed) - SUMMARY_FAILURES} more failed variants (sweep.csv, column error)")
    lines.append(f"  outputs    {res.out}/: {TABLE_NAME}, {CSV_NAME}, {HTML_NAME}, one folder per variant")
    return lines


__all__ = ["sweep", "sweep_summary", "SweepResult", "run_variant", "variant_row", "write_tables", "read_rows", "finished_rows",
           "dask_client", "default_out", "THREAD_ENV", "FIGURE_COLUMNS"]
