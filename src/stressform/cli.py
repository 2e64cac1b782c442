"""Command line: ``stressform run|analyze|verify|compare|sweep|field|serve|demo|examples``. Thin: parse the
arguments, call the API (``stressform.api``), print progress and the method's summary, map errors
to exit codes.

Exit codes (DESIGN.md): 0 done; 2 bad input; 3 a problem that cannot be solved as posed; 4 done, but
the verdict failed and ``--strict`` was given; 1 a bug.
Errors are one line, ``error: ...``. Progress goes to stderr; ``--json`` prints result.json on stdout.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
import sys
import threading
import time
from pathlib import Path

from . import __version__
from .errors import StressformError
from .files import remove_in_flight
from .examples import DEMO_CASES, DEMO_EXAMPLE, EXAMPLES_DIR, copy_example, list_examples


class Console:
    """Progress and summary printing on stderr (silent with --quiet)."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.t0 = time.perf_counter()

    def step(self, msg: str) -> None:
        if not self.quiet:
            print(f"[{time.perf_counter() - self.t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    def out(self, lines) -> None:
        if not self.quiet:
            for line in [lines] if isinstance(lines, str) else lines:
                print(line, file=sys.stderr, flush=True)


#: Exit code of a finished run whose verdict failed, under --strict (DESIGN.md).
EXIT_VERDICT_FAILED = 4


def _verdict_line(res, problem) -> list[str]:
    from .report.verdict import print_line, verdict_line

    verdict = getattr(res, "verdict", None)       # compare's result has one per method, in its summary
    if problem is None:
        return []
    block = (getattr(res, "result", None) or {}).get("print")
    return [line for line in (print_line(block, problem.units), verdict_line(verdict, problem.units)) if line]


def _finish(args, con: Console, res, lines, problem=None) -> int:
    """Print the summary and the verdict line; the exit code (4: the verdict failed under --strict)."""
    con.out(lines + _verdict_line(res, problem))
    if args.json:
        print(res.to_json())
    failed = (getattr(res, "verdict", None) or {}).get("status") == "fail"
    return EXIT_VERDICT_FAILED if failed and getattr(args, "strict", False) else 0


def _out(args, problem) -> Path:
    from .workflow import default_out

    return Path(args.out) if args.out else default_out(problem)


def _method_summary(res, problem, out) -> list[str]:
    from .workflow import WORKFLOWS
    from .workflow.static import analysis_summary

    method = (problem.optimize or {}).get("method")
    if method is None:
        return analysis_summary(res.result, out)
    return WORKFLOWS[method].summary(res.result, problem, out)


def _command(args, call, summary, **options) -> int:
    """A command on one problem: load it, ``call(problem, out, progress=..., **options)`` (an API
    function), print ``summary(res, problem, out)``."""
    from . import api

    con = Console(args.quiet)
    problem = api.load_problem(args.problem)
    out = _out(args, problem)
    res = call(problem, out, progress=con.step, **options)
    return _finish(args, con, res, summary(res, problem, out), problem)


def cmd_run(args) -> int:
    from . import api

    return _command(args, api.run, _method_summary, verify=not args.no_verify, resume=args.resume,
                    preview=args.preview)


def cmd_analyze(args) -> int:
    from . import api
    from .workflow.static import analysis_summary

    return _command(args, api.analyze, lambda res, problem, out: analysis_summary(res.result, out))


def cmd_verify(args) -> int:
    # MKL's reproducible mode (CNR) for the check, set before anything loads MKL: PARDISO's threaded
    # factorization then repeats to the bit, so the same part gives the same figures (README
    # "Dependencies"); values the user set stand
    os.environ.setdefault("MKL_CBWR", "AUTO")
    os.environ.setdefault("MKL_DYNAMIC", "FALSE")
    from . import api
    from .workflow.static import verify_summary

    return _command(args, lambda problem, out, **kw: api.verify(problem, args.mesh, out, **kw),
                    lambda res, problem, out: verify_summary(res.result, out),
                    refine=args.refine, convergence=args.convergence, baseline=args.baseline)


def cmd_field(args) -> int:
    from . import api
    from .workflow.reinforce import field_summary

    return _command(args, api.field, lambda res, problem, out: field_summary(res.result, out))


def cmd_compare(args) -> int:
    from . import api
    from .workflow.compare import compare_summary

    con = Console(args.quiet)
    res = api.compare(args.problem, methods=args.methods, out=args.out, progress=con.step)
    return _finish(args, con, res, compare_summary(res))


def cmd_sweep(args) -> int:
    from . import api
    from .workflow.sweep import sweep_summary

    con = Console(args.quiet)
    res = api.sweep(args.sweep, out=args.out, scheduler=args.scheduler, workers=args.workers, resume=args.resume,
                    progress=con.step, outputs_url=args.outputs_url)
    con.out(sweep_summary(res))
    if args.json:
        print(res.to_json())
    bad = [r for r in res.rows if r["verdict"] == "fail" or r["exit_code"] != 0]
    return EXIT_VERDICT_FAILED if bad and args.strict else 0


def cmd_examples(args) -> int:
    if not args.name:
        for name in list_examples():
            with open(EXAMPLES_DIR / f"{name}.toml", "rb") as fh:
                first = fh.readline().decode().lstrip("# ").strip()
            print(f"{name:24s} {first}")
        print("\ncopy one with: stressform examples NAME [DIR]")
        return 0
    path = copy_example(args.name, Path(args.dir or "."), force=args.force)
    print(f"copied {path} (run it with: stressform run {path})")
    return 0


def cmd_demo(args) -> int:
    """The embedded examples: the Scordelis-Lo roof (analysis) and, per method, one small case."""
    from . import api

    base = Path(args.out) if args.out else Path("out") / "demo"
    con = Console(args.quiet)
    total = 1 + len(DEMO_CASES)
    cases = (("scordelis-lo", DEMO_EXAMPLE, "the Scordelis-Lo roof (MacNeal & Harder 1985 shell benchmark)"),
             *DEMO_CASES)
    for k, (folder, example, what) in enumerate(cases, start=1):
        out = base / folder
        problem = api.load_problem(copy_example(example, out / "problem", force=True))  # the demo's own copy
        con.out(f"stressform demo {k}/{total}: {what}")
        res = api.run(problem, out, progress=con.step)
        con.out(_method_summary(res, problem, out) + _verdict_line(res, problem))
        if example == DEMO_EXAMPLE:
            w = res.result["probes"]["free-edge-mid"]["displacement"][2]
            con.out(f"  free-edge midpoint deflection {abs(w):.4f} (reference 0.3024, ratio {abs(w) / 0.3024:.3f})")
    folders = ", ".join(f"{f}/" for f, _, _ in cases)
    print(f"demo outputs are in {base.resolve()}/: {folders}, each with report.html (open it in a browser), "
          "result.json, VTU files (ParaView) and PLY/STL/OBJ meshes")
    return 0


def cmd_serve(args) -> int:
    """The local web app (``stressform.web``) until Ctrl-C."""
    from .errors import InputError

    try:
        from .web.app import serve
    except ImportError as e:            # a soft dependency: fails late and clearly
        raise InputError(f"serve needs the web extras ({e.name} is missing): pip install 'stressform[web]'") from None
    if not 0 <= args.port <= 65535:
        raise InputError(f"--port {args.port}: expected 0 (any free port) to 65535")
    if args.host not in ("127.0.0.1", "localhost", "::1") and not args.allow_remote:
        raise InputError(f"--host {args.host}: serving beyond this machine exposes its files to the network; "
                         "add --allow-remote if that is what you want")
    serve(Path(args.workspace), port=args.port, host=args.host, max_upload=int(args.max_upload_mb * 2**20),
          print_url=lambda line: print(line, flush=True))
    return 0


def build_parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-o", "--out", help="output folder (default: out/<problem-name>/)")
    common.add_argument("--quiet", action="store_true", help="print nothing but errors")
    common.add_argument("--json", action="store_true", help="print result.json on stdout")
    common.add_argument("--strict", action="store_true",
                        help="exit 4 when the part's verdict fails (default: report it and exit 0)")
    p = argparse.ArgumentParser(prog="stressform", description="Lighter printable parts that still carry the load.")
    p.add_argument("--version", action="version", version=f"stressform {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    a = sub.add_parser("run", parents=[common], help="analyse (and, with [optimize], optimize) a problem")
    a.add_argument("problem", help="problem file (TOML)")
    a.add_argument("--resume", action="store_true",
                   help="continue an interrupted optimization from the checkpoint in the output folder")
    a.add_argument("--preview", action="store_true",
                   help="write the start (layout, patterns, the report's pictures) without optimizing: "
                        "max_iterations = 0 and no solid check")
    a.add_argument("--no-verify", action="store_true",
                   help="skip the solid check and the baseline after optimizing (faster; result.json has no "
                        "\"verification\" then)")
    a.set_defaults(func=cmd_run)
    a = sub.add_parser("analyze", parents=[common], help="static analysis of a problem")
    a.add_argument("problem", help="problem file (TOML)")
    a.set_defaults(func=cmd_analyze)
    a = sub.add_parser("verify", parents=[common], help="independent P2 solid check of a part's closed mesh")
    a.add_argument("problem", help="problem file (TOML) whose supports and loads apply")
    a.add_argument("mesh", help="closed triangle mesh of the part, in the problem's units (geometry.scale is not applied)")
    a.add_argument("--refine", type=int, default=0, metavar="N", help="refine the check mesh N times")
    a.add_argument("--convergence", action="store_true",
                   help="also solve one refinement finer and report the change (extruded shells; other meshes are "
                   "refined until the compliance converges and always report it)")
    a.add_argument("--baseline", choices=["uniform-shell"], help="also check a same-volume baseline")
    a.set_defaults(func=cmd_verify)
    a = sub.add_parser("compare", parents=[common],
                       help="every method that applies to the problem, each part checked the same way, ranked")
    a.add_argument("problem", help="problem file (TOML)")
    a.add_argument("--methods", metavar="A,B,...", help="methods to compare (default: all that apply)")
    a.set_defaults(func=cmd_compare)
    a = sub.add_parser("sweep", parents=[common],
                       help="variants of a problem (a sweep file's axes) on Dask: a local cluster, or --scheduler",
                       description="Run every variant of a sweep file (docs/sweep.md) on Dask. --strict: exit 4 when "
                                   "a variant's verdict fails or a variant did not run to the end.")
    a.add_argument("sweep", help="sweep file (TOML): [sweep] problem, mode, [sweep.axes]")
    a.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler (tcp://host:8786); default: a local cluster on this machine")
    a.add_argument("--workers", type=int, metavar="N",
                   help="worker processes of the local cluster, one thread each (default: one per core)")
    a.add_argument("--resume", action="store_true",
                   help="run only the variants the output folder's sweep.parquet has no finished row of")
    a.add_argument("--outputs-url", metavar="URL",
                   help="the workers write each variant's folder to URL/<variant>/ (fsspec: s3://, gcs://, file://) "
                        "instead of sending it back; -o keeps the tables and sweep.html")
    a.set_defaults(func=cmd_sweep)
    a = sub.add_parser("field", parents=[common],
                       help="weight-optimal strain field and field-aligned cell layout of a shell (reinforce, step 1)")
    a.add_argument("problem", help="problem file (TOML); [optimize] with method = \"reinforce\" sets cell_size, field")
    a.set_defaults(func=cmd_field)
    a = sub.add_parser("serve", help="local web app: set up supports and loads on the 3D model, run, view the report")
    a.add_argument("--port", type=int, default=8765, help="port (default 8765; 0: any free port)")
    a.add_argument("--workspace", default=".", metavar="DIR",
                   help="the only folder the app reads and writes (default: here)")
    a.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    a.add_argument("--allow-remote", action="store_true", help="allow a --host other than this machine")
    a.add_argument("--max-upload-mb", type=float, default=64.0, help="largest mesh upload in MB (default 64)")
    a.set_defaults(func=cmd_serve)
    a = sub.add_parser("demo", parents=[common], help="run an embedded example")
    a.set_defaults(func=cmd_demo)
    a = sub.add_parser("examples", help="list the shipped problems, or copy one")
    a.add_argument("name", nargs="?", help="example to copy")
    a.add_argument("dir", nargs="?", help="destination folder (default: here)")
    a.add_argument("--force", action="store_true",
                   help="overwrite files in DIR that differ from the shipped example (default: refuse, exit 2)")
    a.set_defaults(func=cmd_examples)
    return p


def one_line(text: str) -> str:
    """``text`` as one printable line: a newline or other control character that a file's key or
    value brought in is written as its escape (``\\n``), so an error stays one line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class Interrupted(KeyboardInterrupt):
    """SIGTERM or SIGINT arrived: raised by the handler, so every atomic write in progress removes
    its temporary file on the way out (``files.atomic_path``)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _on_signal(signum, frame):
    remove_in_flight()                 # also those of other threads, which the exception does not reach
    raise Interrupted(signum)


@contextlib.contextmanager
def _signals_cleaned_up():
    """SIGTERM and SIGINT end the command through :class:`Interrupted` while it runs (main thread
    only: elsewhere the handlers cannot be installed); the previous handlers come back after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, _on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s: %(message)s")
    try:
        with _signals_cleaned_up():
            return args.func(args)
    except StressformError as e:
        print(f"error: {one_line(str(e))}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt as e:
        # the conventional 128 + signal number; no partial file stays (renamed only when complete)
        signum = e.signum if isinstance(e, Interrupted) else signal.SIGINT
        print(f"error: interrupted by {signal.Signals(signum).name}; no partial output was left (an "
              "optimization continues from its last iteration with --resume)", file=sys.stderr)
        return 128 + signum
    except Exception as e:  # a bug: one line, the traceback only on request
        if os.environ.get("STRESSFORM_DEBUG"):
            raise
        print(f"error: internal error ({type(e).__name__}: {one_line(str(e))}); this is a bug, please report it "
              "(set STRESSFORM_DEBUG=1 for the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
