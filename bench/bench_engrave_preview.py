"""`stressform run --preview` against the full run of the same engrave problem (issue 25 item 4:
the preview in under 10 % of a full run's time).

Runs, interleaved so that both see the same load, ``--preview`` and the full ``stressform run``
(optimize, solid check, baseline, outputs) of an example as separate processes (MKL's CNR mode, as
the suite), ``--repeat`` times each (previews one more, before and after), and prints wall seconds
(the process: Python's start and imports included) and the ratio of the mean preview to the mean
full run. The table is appended to bench/results/engrave.md.

Usage: .venv/bin/python bench/bench_engrave_preview.py [example] [--repeat N]   (default: engrave-plate, 2)
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CNR_ENV = {"MKL_CBWR": "AUTO", "MKL_DYNAMIC": "FALSE"}


def _wall(args: list[str], out: Path) -> float:
    env = {**os.environ, **CNR_ENV, "PYTHONPATH": str(ROOT / "src")}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "stressform", "run", *args, "-o", str(out), "--quiet"], check=True, env=env)
    return time.perf_counter() - t0


def main(argv: list[str]) -> int:
    repeat = 2
    if "--repeat" in argv:
        k = argv.index("--repeat")
        repeat = int(argv[k + 1])
        argv = argv[:k] + argv[k + 2:]
    name = argv[0] if argv else "engrave-plate"
    sys.path.insert(0, str(ROOT / "src"))
    from stressform.examples import EXAMPLES_DIR

    problem = str(EXAMPLES_DIR / f"{name}.toml")
    previews, fulls = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(repeat):
            previews.append(_wall([problem, "--preview"], Path(tmp) / f"p{k}"))
            fulls.append(_wall([problem], Path(tmp) / f"f{k}"))
        previews.append(_wall([problem, "--preview"], Path(tmp) / "p-last"))
    mp, mf = sum(previews) / len(previews), sum(fulls) / len(fulls)
    table = ("| example | previews s | full runs s | mean preview / mean full |\n|---|---|---|---|\n"
             f"| {name} | {', '.join(f'{t:.2f}' for t in previews)} | {', '.join(f'{t:.1f}' for t in fulls)} | "
             f"{mp:.2f} / {mf:.1f} = {mp / mf:.1%} |")
    print(table)
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    with open(HERE / "results" / "engrave.md", "a") as fh:
        fh.write(f"\n## --preview against the full run ({stamp}, {platform.node()}, {os.cpu_count()} cores, "
                 f"load {os.getloadavg()[0]:.1f}; bench/bench_engrave_preview.py)\n\n{table}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
