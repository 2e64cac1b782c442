"""sweep.html: the variants of a ``stressform sweep`` on one self-contained page -- the Pareto front of
mass against verified compliance and against the regular maximum stress (inline SVG, each point a
link to its variant's report.html), coloured by verdict, shaped by method, and a table of every
variant sortable by any column (a few lines of inline script). Like report.html, the page loads
nothing: its Content-Security-Policy forbids it."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .. import __version__
from ..files import write_text_atomic
from ..units import PA_PER_STRESS_UNIT, STRESS_UNIT
from .html import METRIC_ROWS, MISSING, _choose_unit, _esc, _number, page_head

#: Point colours by verdict (an error: the variant did not run to the end).
VERDICT_COLOURS = {"pass": "#2e7d32", "fail": "#c62828", "unverified": "#d08700", "error": "#7a7a7a"}
#: Point shapes by method.
METHOD_SHAPES = {"thickness": "circle", "reinforce": "square", "engrave": "triangle", "truss": "diamond",
                 "analysis": "cross"}
PLOT_SIZE = (540, 380)          # pixels
PLOT_MARGINS = (78, 18, 16, 48)  # left, right, top, bottom
POINT_RADIUS = 6.0

_SWEEP_CSS = """
.plots { display: grid; grid-template-columns: repeat(auto-fit, minmax(520px, 1fr)); gap: 18px; }
svg.plot { border: 1px solid var(--line); border-radius: 6px; background: #fff; max-width: 100%; height: auto; }
svg.plot text { font: 12px system-ui, sans-serif; fill: var(--ink); }
svg.plot .grid { stroke: #eceff3; } svg.plot .axis { stroke: var(--muted); }
svg.plot .front { fill: none; stroke: var(--accent); stroke-width: 1.5; stroke-dasharray: 5 3; }
svg.plot .pt { stroke: #fff; stroke-width: 1; } svg.plot .pt.onfront { stroke: var(--ink); stroke-width: 2; }
svg.plot a:hover .pt { stroke: var(--ink); stroke-width: 2.5; }
.legend span { margin-right: 16px; white-space: nowrap; }
table.sortable th { cursor: pointer; user-select: none; }
table.sortable th[data-order="asc"]::after { content: " \\25b2"; }
table.sortable th[data-order="desc"]::after { content: " \\25bc"; }
.scroll { overflow-x: auto; }
table.sortable { font-size: 13px; }
td.err { color: #c62828; max-width: 320px; }
"""

# Sorts a table by the clicked column: numbers numerically, text alphabetically, empty cells last.
_SORT_SCRIPT = """
document.addEventListener("DOMContentLoaded", function () {
  Array.prototype.forEach.call(document.querySelectorAll("table.sortable"), function (table) {
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (th, col) {
      th.addEventListener("click", function () {
        var asc = th.dataset.order !== "asc";
        Array.prototype.forEach.call(table.tHead.rows[0].cells, function (h) { delete h.dataset.order; });
        th.dataset.order = asc ? "asc" : "desc";
        var body = table.tBodies[0], rows = Array.prototype.slice.call(body.rows);
        rows.sort(function (a, b) {
          var x = a.cells[col].dataset.v, y = b.cells[col].dataset.v;
          if (x === "" || y === "") { return (x === "") - (y === ""); }
          var nx = Number(x), ny = Number(y);
          var c = (isNaN(nx) || isNaN(ny)) ? x.localeCompare(y) : nx - ny;
          return asc ? c : -c;
        });
        rows.forEach(function (r) { body.appendChild(r); });
      });
    });
  });
});
"""


def pareto_front(x, y) -> np.ndarray:
    """Indices of the points not dominated when both ``x`` and ``y`` are minimized, by increasing x.
    x, y : (n,) float (NaN: left out)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    order = [i for i in np.lexsort((y, x)) if np.isfinite(x[i]) and np.isfinite(y[i])]
    front, best = [], math.inf
    for i in order:
        if y[i] < best:
            front.append(i)
            best = y[i]
    return np.array(front, dtype=np.int64)


def _ticks(lo: float, hi: float, count: int = 5) -> list[float]:
    """Round tick values covering [lo, hi]."""
    step = 10 ** math.floor(math.log10((hi - lo) / count))
    for factor in (1, 2, 2.5, 5, 10):
        if (hi - lo) / (step * factor) <= count:
            step *= factor
            break
    return [float(t) for t in np.arange(math.ceil(lo / step) * step, hi + 0.5 * step, step) if lo <= t <= hi + 1e-12 * step]


def _span(values: np.ndarray) -> tuple[float, float]:
    lo, hi = float(values.min()), float(values.max())
    pad = 0.06 * (hi - lo) if hi > lo else 0.1 * (abs(hi) or 1.0)
    return lo - pad, hi + pad


def _marker(shape: str, cx: float, cy: float, r: float) -> str:
    """SVG path data of a point marker centred on (cx, cy) (pixels)."""
    if shape == "square":
        s = 0.85 * r
        return f"M{cx - s:.1f},{cy - s:.1f}h{2 * s:.1f}v{2 * s:.1f}h{-2 * s:.1f}z"
    if shape == "triangle":
        return f"M{cx:.1f},{cy - 1.15 * r:.1f}L{cx + r:.1f},{cy + 0.75 * r:.1f}L{cx - r:.1f},{cy + 0.75 * r:.1f}z"
    if shape == "diamond":
        return f"M{cx:.1f},{cy - 1.2 * r:.1f}L{cx + r:.1f},{cy:.1f}L{cx:.1f},{cy + 1.2 * r:.1f}L{cx - r:.1f},{cy:.1f}z"
    if shape == "cross":
        w = 0.35 * r
        return (f"M{cx - w:.1f},{cy - r:.1f}h{2 * w:.1f}v{r - w:.1f}h{r - w:.1f}v{2 * w:.1f}h{w - r:.1f}v{r - w:.1f}"
                f"h{-2 * w:.1f}v{w - r:.1f}h{w - r:.1f}v{-2 * w:.1f}h{r - w:.1f}z")
    return f"M{cx - r:.1f},{cy:.1f}a{r:.1f},{r:.1f} 0 1,0 {2 * r:.1f},0a{r:.1f},{r:.1f} 0 1,0 {-2 * r:.1f},0z"


def scatter_svg(points: list[dict], x_label: str, y_label: str, front: list[int]) -> str:
    """An inline SVG scatter plot. ``points``: dicts with ``x``, ``y`` (display units), ``colour``,
    ``shape``, ``title`` (tooltip) and ``href`` (or None); ``front``: indices into ``points`` of the
    Pareto front, joined by a dashed staircase."""
    w, h = PLOT_SIZE
    left, right, top, bottom = PLOT_MARGINS
    shown = [i for i, p in enumerate(points) if math.isfinite(p["x"]) and math.isfinite(p["y"])]
    parts = [f'<svg class="plot" xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" '
             f'viewBox="0 0 {w} {h}" role="img" aria-label="{_esc(y_label)} against {_esc(x_label)}">']
    if not shown:
        parts.append(f'<text x="{w / 2}" y="{h / 2}" text-anchor="middle">no variant has both figures</text></svg>')
        return "".join(parts)
    xs = np.array([points[i]["x"] for i in shown])
    ys = np.array([points[i]["y"] for i in shown])
    (x0, x1), (y0, y1) = _span(xs), _span(ys)

    def px(v):
        return left + (v - x0) / (x1 - x0) * (w - left - right)

    def py(v):
        return h - bottom - (v - y0) / (y1 - y0) * (h - top - bottom)

    for t in _ticks(x0, x1):
        parts.append(f'<line class="grid" x1="{px(t):.1f}" x2="{px(t):.1f}" y1="{top}" y2="{h - bottom}"/>'
                     f'<text x="{px(t):.1f}" y="{h - bottom + 16}" text-anchor="middle">{_esc(_number(t, 3))}</text>')
    for t in _ticks(y0, y1):
        parts.append(f'<line class="grid" x1="{left}" x2="{w - right}" y1="{py(t):.1f}" y2="{py(t):.1f}"/>'
                     f'<text x="{left - 6}" y="{py(t) + 4:.1f}" text-anchor="end">{_esc(_number(t, 3))}</text>')
    parts.append(f'<rect class="axis" x="{left}" y="{top}" width="{w - left - right}" height="{h - top - bottom}" '
                 'fill="none"/>')
    parts.append(f'<text x="{(left + w - right) / 2}" y="{h - 10}" text-anchor="middle">{_esc(x_label)}</text>'
                 f'<text transform="translate(16 {(top + h - bottom) / 2}) rotate(-90)" text-anchor="middle">'
                 f'{_esc(y_label)}</text>')
    if len(front) > 1:
        steps = []
        for a, b in zip(front[:-1], front[1:]):
            pa, pb = points[a], points[b]
            steps += [f"{px(pa['x']):.1f},{py(pa['y']):.1f}", f"{px(pb['x']):.1f},{py(pa['y']):.1f}"]
        steps.append(f"{px(points[front[-1]]['x']):.1f},{py(points[front[-1]]['y']):.1f}")
        parts.append(f'<polyline class="front" points="{" ".join(steps)}"/>')
    on_front = set(front)
    for i in shown:
        p = points[i]
        mark = (f'<path class="pt{" onfront" if i in on_front else ""}" fill="{p["colour"]}" '
                f'd="{_marker(p["shape"], px(p["x"]), py(p["y"]), POINT_RADIUS)}"><title>{_esc(p["title"])}</title></path>')
        parts.append(f'<a href="{_esc(p["href"])}">{mark}</a>' if p["href"] else mark)
    parts.append("</svg>")
    return "".join(parts)


#: Characters of a variant's error the table shows (the whole message is its tooltip).
ERROR_SHOWN = 120


def _value(v) -> float:
    """A figure as a float (NaN when absent or not a number)."""
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan


def _shown(v) -> str:
    """A parameter value as the table and tooltips show it."""
    if isinstance(v, float):
        return f"{v:g}"
    return json.dumps(v) if isinstance(v, (list, dict)) else str(v)


def front_candidates(rows: list[dict]) -> tuple[np.ndarray, str]:
    """(indices of the rows the Pareto front is taken over, what they are): the passing variants,
    or, when none passes, every variant that ran to the end (e.g. a sweep without solid checks)."""
    passing = np.flatnonzero([r["verdict"] == "pass" for r in rows])
    if len(passing):
        return passing, "the passing variants"
    return np.flatnonzero([r["exit_code"] == 0 for r in rows]), "the variants that ran (none passes)"


def _legend(rows: list[dict], of: str) -> str:
    verdicts = dict.fromkeys(r["verdict"] or "unverified" for r in rows)
    methods = dict.fromkeys(r["method"] for r in rows)
    items = [f'<span><svg width="14" height="14"><path fill="{VERDICT_COLOURS.get(v, "#7a7a7a")}" '
             f'd="{_marker("circle", 7, 7, 6)}"/></svg> {_esc(v)}</span>' for v in verdicts]
    items += [f'<span><svg width="14" height="14"><path fill="#5b6575" '
              f'd="{_marker(METHOD_SHAPES.get(m, "circle"), 7, 7, 6)}"/></svg> {_esc(m)}</span>' for m in methods]
    return f'<p class="legend">{"".join(items)} <span>outlined, dashed: the Pareto front of {_esc(of)}</span></p>'


def _table(rows: list[dict], keys: list[str], mass_unit, energy_unit) -> str:
    """The sortable table of every variant (display units in the headers)."""
    columns = [("variant", "variant", None), *[(k, k, None) for k in keys], ("verdict", "verdict", None),
               ("method", "method", None), ("verified", "verified", None),
               ("mass", f"mass [{mass_unit[1]}]", mass_unit[0]),
               ("compliance", f"compliance [{energy_unit[1]}]", energy_unit[0]),
               ("max_von_mises_regular", f"regular max stress [{STRESS_UNIT}]", PA_PER_STRESS_UNIT),
               ("max_von_mises", f"peak stress [{STRESS_UNIT}]", PA_PER_STRESS_UNIT),
               ("stress_limit", f"limit [{STRESS_UNIT}]", PA_PER_STRESS_UNIT),
               ("compliance_ratio", "compliance ratio (baseline / part)", 1.0),
               ("max_stress_ratio", "stress ratio (baseline / part)", 1.0), ("baseline", "baseline", None),
               ("time_s", "time [s]", 1.0), ("exit_code", "exit code", None), ("error", "error", None)]
    head = "".join(f'<th title="click to sort">{_esc(label)}</th>' for _, label, _ in columns)
    body = []
    for r in rows:
        cells = []
        for key, _, scale in columns:
            v = r.get(key)
            if v is None:
                cells.append(f'<td data-v="">{MISSING}</td>')
            elif scale is not None and isinstance(v, (int, float)):
                cells.append(f'<td class="num" data-v="{float(v) / scale!r}">{_esc(_number(float(v) / scale))}</td>')
            elif key == "variant" and r.get("report"):
                cells.append(f'<td data-v="{_esc(v)}"><a href="{_esc(r["report"])}">{_esc(v)}</a></td>')
            else:
                text = "yes" if v is True else "no" if v is False else _shown(v)
                sortable = v if isinstance(v, (int, float)) and not isinstance(v, bool) else text
                if key == "error":
                    short = text if len(text) <= ERROR_SHOWN else text[:ERROR_SHOWN - 1] + "\u2026"
                    cells.append(f'<td class="err" data-v="{_esc(text)}" title="{_esc(text)}">{_esc(short)}</td>')
                else:
                    cells.append(f'<td data-v="{_esc(sortable)}">{_esc(text)}</td>')
        body.append("<tr>" + "".join(cells) + "</tr>")
    return (f'<div class="scroll"><table class="sortable"><thead><tr>{head}</tr></thead><tbody>{"".join(body)}'
            "</tbody></table></div>")


def sweep_html(rows: list[dict], keys: list[str], title: str, subtitle: str = "") -> str:
    """The page (see :func:`write_sweep_html`)."""
    mass_unit = _choose_unit([_value(r.get("mass")) for r in rows], METRIC_ROWS["mass"][1])
    energy_unit = _choose_unit([_value(r.get("compliance")) for r in rows], METRIC_ROWS["compliance"][1])
    mass = np.array([_value(r.get("mass")) for r in rows]) / mass_unit[0]
    front_of, of = front_candidates(rows)
    plots = []
    for key, label, scale in (("compliance", f"verified compliance [{energy_unit[1]}]", energy_unit[0]),
                              ("max_von_mises_regular", f"regular max von Mises [{STRESS_UNIT}]", PA_PER_STRESS_UNIT)):
        y = np.array([_value(r.get(key)) for r in rows]) / scale
        front = [int(front_of[i]) for i in pareto_front(mass[front_of], y[front_of])]
        points = [{"x": mass[i], "y": y[i], "colour": VERDICT_COLOURS.get(r["verdict"] or "unverified", "#7a7a7a"),
                   "shape": METHOD_SHAPES.get(r["method"], "circle"), "href": r.get("report"),
                   "title": f"{r['variant']} ({r['verdict']}, {r['method']}{'' if r.get('verified') else ', unverified'})"
                            f": mass {_number(mass[i])} {mass_unit[1]}, {label.split(' [')[0]} {_number(y[i])} "
                            + "; ".join(f"{k} = {_shown(r.get(k))}" for k in keys)}
                  for i, r in enumerate(rows)]
        names = ", ".join(rows[i]["variant"] for i in front) or "none"
        plots.append(f"<figure>{scatter_svg(points, f'mass [{mass_unit[1]}]', label, front)}"
                     f"<figcaption>{_esc(label.split(' [')[0])} against mass; Pareto front: {_esc(names)}</figcaption>"
                     "</figure>")
    counts = {}
    for r in rows:
        counts[r["verdict"] or "unverified"] = counts.get(r["verdict"] or "unverified", 0) + 1
    tally = ", ".join(f"{n} {v}" for v, n in counts.items())
    return (
        page_head(title, _SWEEP_CSS, _SORT_SCRIPT) + "<body>\n<main>\n"
        f'<header><h1>{_esc(title)}</h1><p class="sub">{_esc(subtitle)}; {_esc(tally)}</p>'
        '<nav><a href="#front">Pareto front</a><a href="#variants">Variants</a></nav></header>\n'
        f'<section id="front"><h2>Pareto front</h2>{_legend(rows, of)}<div class="plots">{"".join(plots)}</div>'
        "<p class=\"sub\">Each point links to its variant's report.html. Figures are the verified solid's where the "
        "part was checked, else the method model's.</p></section>\n"
        f'<section id="variants"><h2>Variants</h2><p class="sub">Click a column to sort by it.</p>'
        f"{_table(rows, keys, mass_unit, energy_unit)}</section>\n"
        f"<footer>Written by stressform {_esc(__version__)}. This file is self-contained and works offline."
        "</footer>\n</main>\n</body>\n</html>\n")


def write_sweep_html(path: str | Path, rows: list[dict], keys: list[str], title: str, subtitle: str = "") -> None:
    """Write sweep.html atomically from the sweep table's ``rows`` (SI; sweep.parquet's columns)
    and the axis ``keys`` (their column names)."""
    write_text_atomic(path, sweep_html(rows, keys, title, subtitle))
