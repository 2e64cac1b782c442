"""``stressform sweep`` (issue 28): 16 small variants -- the shipped ``compare-plate`` (thickness, P2
check and baseline, a few seconds each) at 4 tip loads x 4 stress limits -- on a local Dask cluster
of 1 and of 2 workers, against the same 16 runs one after another in this process (no Dask).

Per cluster: wall time (the whole ``stressform.sweep`` call: cluster start, tasks, files), the
cluster's start, the sum of the variants' own run times (``time_s``, measured on the workers),
speed-up against the serial runs and against one worker, and the per-task overhead:
(workers x (wall - start) - sum time_s) / variants -- the seconds each task costs beyond its run
(scheduling, moving the problem, mesh and outputs, writing the files and the table). Prints a
table and appends it to bench/results/sweep.md.

Usage: .venv/bin/python bench/bench_sweep.py [--workers 1,2] [--scheduler ADDRESS] [--no-serial]
(``--scheduler``: the same sweep on a running Dask cluster, one more row).
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

HERE = Path(__file__).resolve().parent
FORCES = (-1.5, -2.0, -2.5, -3.0)           # N on the tip
LIMITS = (12.5e6, 15e6, 17.5e6, 20e6)       # Pa

SWEEP = f"""[sweep]
problem = "compare-plate.toml"
mode = "grid"
[sweep.axes]
"loads.tip.force.2" = [{", ".join(map(str, FORCES))}]
"optimize.max_stress" = [{", ".join(f"{s:g}" for s in LIMITS)}]
"""


def _setup(folder: Path) -> Path:
    from stressform.examples import EXAMPLES_DIR

    for name in ("compare-plate.toml", "engrave-plate.obj"):
        shutil.copy(EXAMPLES_DIR / name, folder / name)
    (folder / "sweep.toml").write_text(SWEEP)
    return folder / "sweep.toml"


def serial(sweep_path: Path, out: Path) -> float:
    """Seconds for the variants run one after another in this process (``stressform.run``)."""
    import stressform

    sweep = stressform.load_sweep(sweep_path)
    t0 = time.perf_counter()
    for v in sweep.variants:
        stressform.run(stressform.load_problem(v.problem, base_dir=sweep.problem_path.parent, name="variant"),
                       out=out / v.name)
    return time.perf_counter() - t0


def clustered(sweep_path: Path, out: Path, workers: int | None, scheduler: str | None) -> dict:
    """One sweep on a cluster: wall, start and the rows."""
    import stressform

    marks = {}
    t0 = time.perf_counter()

    def progress(msg):
        if "Dask" in msg and "start" not in marks:
            marks["start"] = time.perf_counter() - t0

    res = stressform.sweep(sweep_path, out=out, workers=workers, scheduler=scheduler, progress=progress)
    wall = time.perf_counter() - t0
    n_workers = workers or len({r["worker"] for r in res.rows})
    busy = sum(r["time_s"] or 0.0 for r in res.rows)
    start = marks.get("start", 0.0)
    return {"workers": n_workers, "wall": wall, "start": start, "busy": busy, "rows": res.rows,
            "overhead": (n_workers * (wall - start) - busy) / len(res.rows),
            "failed": len(res.failed), "label": scheduler or f"LocalCluster, {workers} worker(s)"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", default="1,2", help="local cluster sizes, comma-separated (default 1,2)")
    ap.add_argument("--scheduler", help="also run the sweep on this Dask scheduler")
    ap.add_argument("--no-serial", action="store_true", help="skip the serial in-process baseline")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sweep_path = _setup(tmp)
        base = None if args.no_serial else serial(sweep_path, tmp / "serial")
        runs = [clustered(sweep_path, tmp / f"w{n}", int(n), None) for n in args.workers.split(",")]
        if args.scheduler:
            runs.append(clustered(sweep_path, tmp / "cluster", None, args.scheduler))
    n = len(runs[0]["rows"])
    one = next((r["wall"] for r in runs if r["workers"] == 1), None)
    lines = [f"## {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.node()}, {os.cpu_count()} cores, "
             f"{platform.processor() or platform.machine()}", "",
             f"{n} variants of compare-plate (tip force {FORCES} N x max_stress {[s / 1e6 for s in LIMITS]} MPa; "
             "thickness, P2 check, baseline)" + (f"; serial in this process, no Dask: {base:.1f} s "
                                                  f"({base / n:.2f} s per variant)" if base else ""), "",
             "| cluster | workers | wall s | cluster start s | sum of runs s | mean run s | speed-up vs serial | "
             "speed-up vs 1 worker | overhead per task s | failed |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        vs_serial = f"{base / r['wall']:.2f}" if base else "-"
        vs_one = f"{one / r['wall']:.2f}" if one else "-"
        lines.append(f"| {r['label']} | {r['workers']} | {r['wall']:.1f} | {r['start']:.1f} | {r['busy']:.1f} | "
                     f"{r['busy'] / n:.2f} | {vs_serial} | {vs_one} | {r['overhead']:.2f} | {r['failed']} |")
    verdicts = {}
    for row in runs[0]["rows"]:
        verdicts[row["verdict"]] = verdicts.get(row["verdict"], 0) + 1
    lines += ["", f"verdicts: {verdicts}", ""]
    print("\n".join(lines), flush=True)
    with open(HERE / "results" / "sweep.md", "a") as fh:
        fh.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
