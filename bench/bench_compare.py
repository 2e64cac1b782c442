"""``stressform compare`` on shipped examples: the ranked table of each, measured in one run.

Shells: ``compare-plate`` (the suite's case), ``bowl`` and ``shelf-small``; a solid: ``truss-bar-bending``
(its truss is too large for the P2 check at resolution 12, so the truss entry stays unverified and
unranked: that is what the table shows). Each comparison runs in this process through
``stressform.compare``; the tables are printed and appended to bench/results/compare.md.

Usage: .venv/bin/python bench/bench_compare.py [example ...]
"""

from __future__ import annotations

import platform
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEFAULT = ("compare-plate", "bowl", "shelf-small", "truss-bar-bending")


def table(name: str, res, wall: float) -> list[str]:
    lines = [f"### {name} ({res.result['kind']}, limit {res.result['stress_limit'] / 1e6:.4g} MPa, {wall:.0f} s)", "",
             "| rank | method | verdict | mass (g) | compliance (J) | peak / limit | compliance ratio | time (s) | reason |",
             "|---|---|---|---|---|---|---|---|---|"]
    for e in res.entries:
        m = e["metrics"] or {}

        def f(v, fmt):
            return format(v, fmt) if v is not None else "-"
        lines.append(f"| {e['rank'] if e['rank'] is not None else '-'} | {e['method']} | {e['verdict']} | "
                     f"{f(m.get('mass') and m['mass'] * 1e3, '.4g')} | {f(m.get('compliance'), '.4g')} | "
                     f"{f(e['stress_ratio'], '.3f')} | {f(e['compliance_ratio'], '.3f')} | {e['time_s']:.1f} | "
                     f"{(e['reason'] or '').replace('|', '/')[:160]} |")
    return lines + [""]


def main(names: list[str]) -> None:
    import stressform
    from stressform.examples import example_path

    out = [f"## {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.node()}, "
           f"{platform.processor() or platform.machine()}", ""]
    for name in names or DEFAULT:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            res = stressform.compare(example_path(name), out=Path(tmp) / "out")
            lines = table(name, res, time.perf_counter() - t0)
        print("\n".join(lines), flush=True)
        out += lines
    with open(HERE / "results" / "compare.md", "a") as fh:
        fh.write("\n".join(out) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
