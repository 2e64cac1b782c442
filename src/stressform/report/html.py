"""The HTML report: one self-contained file that opens offline in any browser.

Everything the page shows is inside the file: pictures are PNG ``data:`` URIs, the style sheet and
the scripts are inline -- the 3D view's too: the vendored three.js, the viewer and its scene's
JSON (``report.scene``) -- and a Content-Security-Policy forbids the page from loading anything
else (no CDN, web font, tracker or link to fetch). Every string that comes from the caller
(names, selectors, notes) is HTML-escaped; the scene's JSON cannot close its script element.

``write_report`` lays out given pieces; ``analysis_report`` builds them from an Analysis.
"""

from __future__ import annotations

import base64
import html
import io
import math
import time
from pathlib import Path

import numpy as np

from .. import __version__
from ..files import write_text_atomic
from ..options import option_quantity
from ..units import (PA_PER_STRESS_UNIT, STRESS_UNIT, UNITS_TO_METRES, fmt_length, fmt_stress, mass_unit, to_length,
                     volume_unit)
from .render import colorbar, png_bytes, render_mesh
from ..verdict import failed_checks
from .verdict import VERDICT_CSS, verdict_section

MISSING = "\u2013"  # en dash: a cell without a value

# Three-quarter view and view from above (azimuth, elevation in degrees; render.view_axes).
DEFAULT_VIEW = (-60.0, 30.0)
TOP_VIEW = (-90.0, 90.0)
PICTURE_SIZE = (800, 600)
LEGEND_SIZE = (440, 80)
STRESS_CMAP = "viridis"
THICKNESS_CMAP = "cividis"

# Metric rows: label and the display units to choose from (factor from SI, name). A row's unit is
# the largest one not above the row's largest magnitude, shared by all its columns. With the
# problem's units (``write_report(units=...)``) lengths are in those, stresses in MPa, volumes and
# masses in the unit ``stressform.units`` picks (``_unit_of``).
METRIC_ROWS: dict[str, tuple[str, tuple[tuple[float, str], ...]]] = {
    "compliance": ("Compliance f\u00b7u", ((1e-6, "\u00b5J"), (1e-3, "mJ"), (1.0, "J"), (1e3, "kJ"), (1e6, "MJ"))),
    "max_displacement": ("Max displacement", ((1e-6, "\u00b5m"), (1e-3, "mm"), (1.0, "m"))),
    "max_von_mises": ("Max von Mises stress", ((1.0, "Pa"), (1e3, "kPa"), (1e6, "MPa"), (1e9, "GPa"))),
    "max_von_mises_regular": ("Max von Mises, regular (outside the singular zones)",
                              ((1.0, "Pa"), (1e3, "kPa"), (1e6, "MPa"), (1e9, "GPa"))),
    "regular_zone_radius": ("Singular zone radius", ((1e-6, "\u00b5m"), (1e-3, "mm"), (1.0, "m"))),
    "step_zone_radius": ("Zone left out around sharp steps / joint creases",
                         ((1e-6, "\u00b5m"), (1e-3, "mm"), (1.0, "m"))),
    "volume": ("Volume", ((1e-9, "mm\u00b3"), (1e-6, "cm\u00b3"), (1.0, "m\u00b3"))),
    "mass": ("Mass", ((1e-3, "g"), (1.0, "kg"), (1e3, "t"))),
    "safety_factor": ("Safety factor (yield / max stress)", ((1.0, ""),)),
    "safety_factor_regular": ("Safety factor, regular (yield / regular max stress: the verdict's)", ((1.0, ""),)),
}
STRESS_UNITS = METRIC_ROWS["max_von_mises"][1]
LENGTH_UNITS = METRIC_ROWS["max_displacement"][1]

# History keys plotted first, with their axis labels (the unit in braces is filled by ``_unit_of``,
# SI without the problem's units); other numeric keys follow in their order.
HISTORY_LABELS = {
    "objective": "objective", "compliance": "compliance [J]", "volume": "volume [{}]",
    "mass": "mass [{}]", "max_von_mises": "max von Mises stress [{}]", "max_stress": "max stress [{}]",
}
#: The quantity of each history key with a unit (``_unit_of``).
HISTORY_KINDS = {"volume": "volume", "mass": "mass", "max_von_mises": "stress", "max_stress": "stress"}
#: The quantity of each metric row whose unit follows the problem's units.
METRIC_KINDS = {"max_displacement": "length", "max_von_mises": "stress", "max_von_mises_regular": "stress",
                "regular_zone_radius": "length", "step_zone_radius": "length", "volume": "volume", "mass": "mass"}
_SI_UNITS = {"length": "m", "stress": "Pa", "volume": "m\u00b3", "mass": "kg"}


def _unit_of(kind: str, values, units: str | None) -> tuple[float, str]:
    """(SI per display unit, name) of a ``length`` | ``stress`` | ``volume`` | ``mass`` quantity
    with ``values`` (SI) in a report of a problem in ``units`` (None: SI)."""
    if units is None:
        return 1.0, _SI_UNITS[kind]
    if kind == "length":
        return UNITS_TO_METRES[units], units
    if kind == "stress":
        return PA_PER_STRESS_UNIT, STRESS_UNIT
    return volume_unit(values, units) if kind == "volume" else mass_unit(values)
HISTORY_X_KEYS = ("iteration", "iter", "step")
HISTORY_MAX_PANELS = 6

_CSP = ("default-src 'none'; img-src data:; style-src 'unsafe-inline'; script-src 'unsafe-inline'; "
        "base-uri 'none'; form-action 'none'")

_CSS = """
:root { --ink: #1d2430; --muted: #5b6575; --line: #d9dee6; --band: #f4f6f9; --accent: #2a6f97; }
* { box-sizing: border-box; }
body { margin: 0; color: var(--ink); background: #fff;
       font: 15px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, "Helvetica Neue", Arial, sans-serif; }
main { max-width: 1180px; margin: 0 auto; padding: 24px 28px 48px; }
header { border-bottom: 3px solid var(--accent); margin-bottom: 18px; padding-bottom: 8px; }
h1 { font-size: 26px; margin: 0 0 4px; }
h2 { font-size: 19px; margin: 30px 0 10px; padding-bottom: 4px; border-bottom: 1px solid var(--line); }
h3 { font-size: 16px; margin: 0 0 8px; }
.sub { color: var(--muted); margin: 0; }
nav { font-size: 14px; color: var(--muted); }
nav a { color: var(--accent); text-decoration: none; margin-right: 14px; }
table { border-collapse: collapse; margin: 6px 0 10px; }
th, td { border: 1px solid var(--line); padding: 5px 10px; vertical-align: top; text-align: left; }
th { background: var(--band); font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td.unit { color: var(--muted); white-space: nowrap; }
table.summary th { width: 190px; }
table.summary ul, section ul { margin: 0; padding-left: 20px; }
.pictures { display: grid; grid-template-columns: repeat(auto-fit, minmax(480px, 1fr)); gap: 22px; }
figure { margin: 0; padding: 14px; border: 1px solid var(--line); border-radius: 6px; background: #fff; }
figure img { display: block; max-width: 100%; height: auto; }
figure img.legend { margin: 6px auto 0; }
figcaption { color: var(--muted); font-size: 14px; margin-top: 6px; }
img.plot { max-width: 100%; height: auto; border: 1px solid var(--line); border-radius: 6px; }
footer { margin-top: 36px; color: var(--muted); font-size: 13px; }
@media print { figure { break-inside: avoid; } nav { display: none; } }
.sf-viewer { border: 1px solid var(--line); border-radius: 6px; padding: 10px 14px; }
.sf-tabs { display: flex; flex-wrap: wrap; gap: 4px; margin-bottom: 8px; }
.sf-tabs button { border: 1px solid var(--line); background: var(--band); border-radius: 4px 4px 0 0;
                  padding: 4px 12px; cursor: pointer; font: inherit; }
.sf-tabs button[aria-selected="true"] { background: var(--accent); color: #fff; border-color: var(--accent); }
.sf-stage { position: relative; }
canvas.sf-canvas { display: block; width: 100%; height: 560px; border: 1px solid var(--line); border-radius: 4px;
                   touch-action: none; cursor: grab; }
.sf-legend { position: absolute; right: 10px; top: 10px; background: rgba(255,255,255,0.85); padding: 6px 8px;
             border-radius: 4px; font-size: 12px; }
.sf-legend-item + .sf-legend-item { margin-top: 6px; }
.sf-legend-bar { display: block; width: 256px; height: 14px; }
.sf-legend-ticks { display: flex; justify-content: space-between; width: 256px; }
.sf-controls { display: flex; flex-wrap: wrap; gap: 6px 24px; align-items: center; margin: 8px 0; font-size: 14px; }
.sf-layer { display: flex; gap: 6px; align-items: center; }
.sf-status { color: var(--muted); font-size: 14px; margin: 6px 0 0; }
"""

# Marks the page once every picture has decoded (used by the headless-browser test). It reads the
# page only; it fetches nothing.
_SCRIPT = """
window.addEventListener("load", function () {
  var imgs = Array.prototype.slice.call(document.images);
  var ok = imgs.every(function (im) { return im.complete && im.naturalWidth > 0; });
  document.body.dataset.imagesOk = ok ? "true" : "false";
  document.body.dataset.imagesCount = String(imgs.length);
});
"""


# ----------------------------------------------------------------------------------------------
# Small helpers
# ----------------------------------------------------------------------------------------------

def _esc(x) -> str:
    return html.escape(str(x), quote=True)


def _png(x) -> bytes:
    """PNG bytes of a picture given as PNG bytes or as an image array."""
    if isinstance(x, (bytes, bytearray)):
        if not bytes(x[:8]) == b"\x89PNG\r\n\x1a\n":
            raise ValueError("picture bytes are not a PNG file")
        return bytes(x)
    return png_bytes(np.asarray(x, dtype=np.uint8))


def data_uri(png: bytes) -> str:
    """``data:image/png;base64,...`` URI of PNG bytes."""
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _img(png: bytes, alt: str, cls: str = "") -> str:
    w, h = _png_size(png)
    c = f' class="{cls}"' if cls else ""
    return f'<img{c} src="{data_uri(png)}" width="{w}" height="{h}" alt="{_esc(alt)}">'


def _png_size(png: bytes) -> tuple[int, int]:
    return int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _number(v: float, digits: int = 4) -> str:
    v = float(v)
    if not math.isfinite(v):
        return MISSING
    if v == 0:
        return "0"
    if 1e-3 <= abs(v) < 1e6:
        return f"{v:.{digits}g}"
    return f"{v:.{digits - 1}e}"


def _choose_unit(values: list[float], units: tuple[tuple[float, str], ...]) -> tuple[float, str]:
    big = max((abs(v) for v in values if math.isfinite(v) and v != 0), default=0.0)
    chosen = units[0]
    for factor, name in units:
        if big >= factor:
            chosen = (factor, name)
    return chosen


def _value_html(v) -> str:
    """A summary value: text, number, list (bullets) or dict (``key: value`` bullets)."""
    if v is None:
        return MISSING
    if isinstance(v, dict):
        return "<ul>" + "".join(f"<li>{_esc(k)}: {_value_html(x)}</li>" for k, x in v.items()) + "</ul>"
    if isinstance(v, (list, tuple)):
        if not v:
            return MISSING
        return "<ul>" + "".join(f"<li>{_value_html(x)}</li>" for x in v) + "</ul>"
    if _is_number(v):
        return _esc(_number(v, 6))
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    return _esc(v)


# ----------------------------------------------------------------------------------------------
# Sections
# ----------------------------------------------------------------------------------------------

def _summary_section(summary: dict) -> str:
    rows = "".join(f"<tr><th>{_esc(k)}</th><td>{_value_html(v)}</td></tr>" for k, v in summary.items())
    return f'<section id="summary"><h2>Problem</h2><table class="summary">{rows}</table></section>'


def metrics_rows(metrics_table: dict[str, dict],
                 units: str | None = None) -> tuple[list[str], list[tuple[str, str, list[str]]]]:
    """Columns and rows ``(label, unit, cells)`` of a metrics table given as column -> metrics (SI).

    Known metrics (``METRIC_ROWS``) come first in their order, with a display unit per row shared
    by its columns (with the problem's ``units``: lengths in them, stresses in MPa, volumes and
    masses as ``stressform.units`` picks); other keys follow as plain numbers. Missing or None cells
    are ``MISSING``.
    """
    columns = [str(c) for c in metrics_table]
    keys = [k for k in METRIC_ROWS if any(k in (col or {}) for col in metrics_table.values())]
    for col in metrics_table.values():
        keys += [k for k in (col or {}) if k not in keys]
    rows = []
    for key in keys:
        raw = [(col or {}).get(key) for col in metrics_table.values()]
        nums = [float(v) for v in raw if _is_number(v)]
        if key in METRIC_KINDS and units is not None:
            label = METRIC_ROWS[key][0]
            factor, unit = _unit_of(METRIC_KINDS[key], nums, units)
        elif key in METRIC_ROWS:
            label, choices = METRIC_ROWS[key]
            factor, unit = _choose_unit(nums, choices)
        else:
            label, factor, unit = key.replace("_", " ").capitalize(), 1.0, ""
        cells = []
        for v in raw:
            if v is None:
                cells.append(MISSING)
            elif _is_number(v):
                cells.append(_number(float(v) / factor))
            else:
                cells.append(str(v))
        rows.append((label, unit, cells))
    return columns, rows


def _metrics_section(metrics_table: dict[str, dict], units: str | None = None) -> str:
    columns, rows = metrics_rows(metrics_table, units)
    head = "<tr><th>metric</th><th>unit</th>" + "".join(f"<th>{_esc(c)}</th>" for c in columns) + "</tr>"
    body = "".join(
        f"<tr><th>{_esc(label)}</th><td class=\"unit\">{_esc(unit) or MISSING}</td>"
        + "".join(f'<td class="num">{_esc(c)}</td>' for c in cells) + "</tr>"
        for label, unit, cells in rows)
    return f'<section id="metrics"><h2>Metrics</h2><table class="metrics">{head}{body}</table></section>'


def _pictures_section(pictures: list[dict]) -> str:
    figs = []
    for p in pictures:
        title = str(p.get("title", ""))
        main = _png(p["png"] if "png" in p else p["image"])
        parts = [f"<figure><h3>{_esc(title)}</h3>", _img(main, p.get("alt", title))]
        legend = p.get("legend_png", p.get("legend"))
        if legend is not None:
            parts.append(_img(_png(legend), f"colour legend: {title}", "legend"))
        if p.get("caption"):
            parts.append(f"<figcaption>{_esc(p['caption'])}</figcaption>")
        parts.append("</figure>")
        figs.append("".join(parts))
    return f'<section id="pictures"><h2>Pictures</h2><div class="pictures">{"".join(figs)}</div></section>'


def plain_axes(ax) -> None:
    """Ticks a reader can take as they are: whole iterations on x, and y values without matplotlib's
    offset ("1e-9+1.296e-5"); a common power of ten, if any, is written as a plain multiplier."""
    from matplotlib.ticker import MaxNLocator, ScalarFormatter

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    fmt = ScalarFormatter(useOffset=False, useMathText=True)
    fmt.set_powerlimits((-3, 4))
    ax.yaxis.set_major_formatter(fmt)


def history_png(history: list[dict], size: tuple[int, int] = (1080, 330), units: str | None = None) -> bytes | None:
    """Convergence plots of an optimization history (one dict per iteration, SI), PNG bytes.

    One panel per numeric quantity (objective, volume, max stress first; at most
    ``HISTORY_MAX_PANELS``) against the iteration (``iteration`` key, else the list index);
    volumes, masses and stresses in the problem's ``units`` and MPa (None: SI).
    Returns None when the history holds nothing numeric. Drawn with matplotlib's Agg canvas.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not history:
        return None
    keys: list[str] = []
    for entry in history:
        keys += [k for k, v in entry.items()
                 if k not in keys and k not in HISTORY_X_KEYS and (_is_number(v) or v is None)]
    keys = [k for k in keys if any(_is_number(e.get(k)) for e in history)]
    keys = sorted(keys, key=lambda k: (list(HISTORY_LABELS).index(k) if k in HISTORY_LABELS else len(HISTORY_LABELS)))
    keys = keys[:HISTORY_MAX_PANELS]
    if not keys:
        return None
    xkey = next((k for k in HISTORY_X_KEYS if all(_is_number(e.get(k)) for e in history)), None)
    x = np.array([e[xkey] for e in history], float) if xkey else np.arange(len(history), dtype=float)
    ncol = min(3, len(keys))
    nrow = int(math.ceil(len(keys) / ncol))
    w, h = size[0], size[1] * nrow
    fig = Figure(figsize=(w / 100, h / 100), dpi=100, facecolor="white")
    FigureCanvasAgg(fig)
    for i, k in enumerate(keys):
        ax = fig.add_subplot(nrow, ncol, i + 1)
        y = np.array([float(e[k]) if _is_number(e.get(k)) else np.nan for e in history])
        factor, unit = _unit_of(HISTORY_KINDS[k], y[np.isfinite(y)], units) if k in HISTORY_KINDS else (1.0, "")
        ax.plot(x, y / factor, marker="o", markersize=3, linewidth=1.5, color="#2a6f97")
        ax.set_title(HISTORY_LABELS.get(k, k.replace("_", " ")).format(unit), fontsize=11)
        ax.set_xlabel(xkey or "iteration", fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(True, linewidth=0.4, alpha=0.6)
        plain_axes(ax)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})  # no URL, even in PNG text
    return buf.getvalue()


def _history_section(history: list[dict] | None, units: str | None = None) -> str:
    png = history_png(history, units=units) if history else None
    if png is None:
        return ""
    return (f'<section id="convergence"><h2>Convergence</h2>{_img(png, "convergence history", "plot")}'
            f"<p class=\"sub\">{len(history)} iterations.</p></section>")


def _timings_rows(timings: dict, prefix: str = "") -> list[tuple[str, str]]:
    rows = []
    for k, v in timings.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            rows += _timings_rows(v, f"{name} / ")
        elif _is_number(v):
            rows.append((name, f"{float(v):.3f}"))
        else:
            rows.append((name, MISSING if v is None else str(v)))
    return rows


def _timings_section(timings: dict | None) -> str:
    if not timings:
        return ""
    body = "".join(f'<tr><th>{_esc(k)}</th><td class="num">{_esc(v)}</td></tr>' for k, v in _timings_rows(timings))
    return (f'<section id="timings"><h2>Timings</h2><table class="timings"><tr><th>step</th><th>seconds</th>'
            f"</tr>{body}</table></section>")


def _viewer_section(scene) -> str:
    """The interactive 3D view (``report.scene``): controls, the WebGL canvas, the scene's JSON and
    the viewer script (three.js inlined). Without WebGL the page says so and the pictures remain."""
    from .scene import viewer_script

    notes = [f"{layer['name']}: shown decimated for the view, {layer['decimated']['from']} \u2192 "
             f"{layer['decimated']['to']} {'triangles' if layer['kind'] == 'surface' else 'members'} "
             "(colour ranges from the full mesh)" for layer in scene.layers if layer.get("decimated")]
    notes += scene.notes
    extra = "".join(f"<li>{_esc(n)}</li>" for n in notes)
    return (
        '<section id="view3d"><h2>3D view</h2>'
        '<div class="sf-viewer" id="sf-viewer" data-state="no-script">'
        '<div class="sf-tabs" role="tablist" aria-label="load case"></div>'
        '<div class="sf-controls"><div class="sf-layers"></div>'
        '<label>deformation <input class="sf-deform" type="range" min="0" max="30" step="1" value="0"></label>'
        '<span class="sf-deform-value"></span>'
        '<button type="button" class="sf-reset">reset view</button></div>'
        '<div class="sf-stage"><canvas class="sf-canvas" width="1100" height="560"></canvas>'
        '<div class="sf-legend"></div></div>'
        '<p class="sf-status">Drag to rotate, shift-drag or right-drag to pan, wheel to zoom. Lengths and '
        f'displacements in {_esc(scene.units)}, stresses in {STRESS_UNIT}; \u25a0 supports, red arrows: the '
        'loads of the case shown. <noscript>Scripts are off: the pictures below show the part.</noscript></p>'
        + (f'<ul class="sub">{extra}</ul>' if extra else "") +
        f'</div><script type="application/json" id="stressform-scene">{scene.to_json()}</script>'
        f'<script type="module">{viewer_script()}</script></section>')


def _notes_section(notes: list[str] | None) -> str:
    if not notes:
        return ""
    items = "".join(f"<li>{_esc(n)}</li>" for n in notes)
    return f'<section id="notes"><h2>Notes</h2><ul>{items}</ul></section>'


# ----------------------------------------------------------------------------------------------
# The report
# ----------------------------------------------------------------------------------------------

def page_head(title: str, css: str = "", script: str = "") -> str:
    """The start of a self-contained page, up to ``</head>``: its Content-Security-Policy (it loads
    nothing), the report's style sheet followed by ``css``, and the inline ``script``."""
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f'<meta http-equiv="Content-Security-Policy" content="{_CSP}">\n'
            '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            '<link rel="icon" href="data:,">\n'
            f"<title>{_esc(title)}</title>\n<style>{_CSS}{css}</style>\n<script>{script}</script>\n</head>\n")


def report_html(*, title: str, problem_summary: dict, metrics_table: dict[str, dict], pictures: list[dict],
                history: list[dict] | None = None, timings: dict | None = None,
                notes: list[str] | None = None, units: str | None = None, verdict: dict | None = None,
                scene=None) -> str:
    """The report page as a string (see ``write_report``)."""
    banner = verdict_section(verdict, units or "m")
    sections = [banner] if banner else []
    nav = [("verdict", "Verdict")] if banner else []
    if scene is not None and scene.layers:
        sections.append(_viewer_section(scene))
        nav.append(("view3d", "3D view"))
    sections += [_summary_section(problem_summary), _metrics_section(metrics_table, units)]
    nav += [("summary", "Problem"), ("metrics", "Metrics")]
    if pictures:
        sections.append(_pictures_section(pictures))
        nav.append(("pictures", "Pictures"))
    hist = _history_section(history, units)
    if hist:
        sections.append(hist)
        nav.append(("convergence", "Convergence"))
    for sec, anchor, label in ((_timings_section(timings), "timings", "Timings"),
                               (_notes_section(notes), "notes", "Notes")):
        if sec:
            sections.append(sec)
            nav.append((anchor, label))
    links = "".join(f'<a href="#{a}">{_esc(t)}</a>' for a, t in nav)
    return (
        page_head(title, VERDICT_CSS, _SCRIPT) + "<body>\n<main>\n"
        f'<header><h1>{_esc(title)}</h1><p class="sub">stressform {_esc(__version__)} report</p>'
        f"<nav>{links}</nav></header>\n"
        + "\n".join(sections)
        + f'\n<footer>Written by stressform {_esc(__version__)}. This file is self-contained and works '
          "offline.</footer>\n</main>\n</body>\n</html>\n")


def write_report(path: str | Path, *, title: str, problem_summary: dict, metrics_table: dict[str, dict],
                 pictures: list[dict], history: list[dict] | None = None, timings: dict | None = None,
                 notes: list[str] | None = None, units: str | None = None, verdict: dict | None = None,
                 scene=None) -> None:
    """Write a self-contained HTML report atomically.

    Parameters
    ----------
    path : str or Path
        Output ``.html`` file.
    title : str
    problem_summary : dict
        Label -> text, number, list (shown as bullets) or dict (``key: value`` bullets): the mesh,
        material, supports, loads, method options.
    metrics_table : dict of str to dict
        Column name (e.g. ``"initial"``, ``"final"``, ``"verified"``, ``"baseline"``) -> metrics
        in SI (the result.json ``metrics`` keys). Known metrics get display units; a metric
        missing from a column, or None, shows as an en dash.
    pictures : list of dict
        Each with ``title``, ``image`` ((h, w, 3) uint8) or ``png`` (bytes), optional ``legend``
        (array or PNG bytes, the colour legend with its value range), ``caption`` and ``alt``.
    history : list of dict, optional
        One entry per iteration (``iteration`` and numeric quantities): convergence plots.
    timings : dict, optional
        Step -> seconds (nested dicts allowed).
    notes : list of str, optional
    units : str, optional
        The problem's length units: metrics and history are shown in them and in MPa (lengths,
        stresses; volumes in mm³ or cm³ as fits, masses in g or kg). None: units chosen from SI.
    verdict : dict, optional
        result.json's ``verdict``: a green / red / amber banner opens the page, failing checks marked
        with where they fail (in ``units``).
    scene : stressform.report.scene.Scene, optional
        The interactive 3D view (WebGL, three.js inlined): its layers coloured by their fields per
        load case, deformed shape, supports and loads; the pictures stay as the fallback.

    Notes
    -----
    The page references no URL: pictures are ``data:image/png;base64`` URIs, CSS and the script
    are inline, and its Content-Security-Policy (``default-src 'none'; img-src data:``) blocks any
    load a browser might otherwise attempt. After loading, the script sets
    ``document.body.dataset.imagesOk`` to ``"true"`` when every picture decoded.
    """
    text = report_html(title=title, problem_summary=problem_summary, metrics_table=metrics_table,
                       pictures=pictures, history=history, timings=timings, notes=notes, units=units,
                       verdict=verdict, scene=scene)
    write_text_atomic(path, text)


# ----------------------------------------------------------------------------------------------
# From an analysis
# ----------------------------------------------------------------------------------------------

def setup_summary(problem, mesh: str, **method) -> dict:
    """A report's set-up block (``write_report``'s ``problem_summary``): the problem, ``mesh`` (a
    line about the mesh), the material, the method's own ``label=text`` entries, supports, loads."""
    return {"Problem": f"{problem.name} ({problem.path.name})", "Mesh": mesh, "Material": problem.material.name,
            **method, "Supports": [s.name for s in problem.supports], "Loads": [ld.name for ld in problem.loads]}


def failure_markers(verdict: dict | None) -> list[dict]:
    """``render_mesh`` "hotspot" markers (SI positions) at the places of a verdict's failed checks."""
    points = [c["where"] for c in failed_checks(verdict) if c.get("where")]
    return [{"points": np.asarray(points, dtype=np.float64), "kind": "hotspot", "name": "failed checks"}] if points else []


def problem_markers(problem, model) -> list[dict]:
    """Support and load markers (``render_mesh`` markers, SI positions) of a problem on its model.

    Supports mark the vertices their selector selects. Loads mark the centroids of the faces they
    act on (the selected vertices for a force on a selection without faces), pointing along the
    force or traction, along ``-normal`` times the sign of a pressure (traction ``-p n``), or along
    gravity (a solid's gravity marks its whole boundary).
    """
    from ..geometry.selectors import select
    from ..geometry.topology import face_normals

    n_corner = len(model.domain.V)
    P = np.asarray(model.points[:n_corner], dtype=np.float64)
    surface = np.asarray(model.surface)
    centroids = P[surface].mean(axis=1)
    markers: list[dict] = []
    for s in problem.supports:
        sel = select(s.selector, model.domain)
        markers.append({"points": P[sel.vertices], "kind": "support", "name": s.name})
    normals = None
    for ld in problem.loads:
        if ld.kind == "gravity" and model.kind == "solid":
            faces = np.ones(len(surface), dtype=bool)
            verts = np.zeros(n_corner, dtype=bool)
        else:
            sel = select(ld.selector, model.domain)
            faces, verts = sel.faces, sel.vertices
        if ld.kind == "pressure":
            if normals is None:
                normals = face_normals(P, surface)
            direction = -np.sign(float(ld.value)) * normals[faces]
            points = centroids[faces]
        else:
            direction = np.asarray(ld.value, dtype=np.float64)
            points = centroids[faces] if faces.any() else P[verts]
        if not np.any(direction):
            continue
        markers.append({"points": points, "kind": "load", "direction": direction, "name": ld.name})
    return markers


def material_text(mat) -> str:
    """A report's material line: E and yield strength in MPa, density in kg/m³."""
    parts = [f"E = {_number(mat.youngs_modulus / PA_PER_STRESS_UNIT)} {STRESS_UNIT}", f"\u03bd = {mat.poisson_ratio:g}",
             f"density = {_number(mat.density)} kg/m\u00b3"]
    if mat.yield_strength is not None:
        parts.append(f"yield strength = {_number(mat.yield_strength / PA_PER_STRESS_UNIT)} {STRESS_UNIT}")
    return f"{mat.name}: " + ", ".join(parts)


def _fmt_vec(v, unit: str = "") -> str:
    return "(" + ", ".join(_number(float(x), 4) for x in v) + ")" + (f" {unit}" if unit else "")


_LOAD_UNITS = {"force": "N", "traction": "Pa", "pressure": "Pa", "gravity": "m/s\u00b2"}


def analysis_summary(problem, analysis, result: dict) -> dict:
    """The problem-summary dict of an analysis report (label -> text or list)."""
    from ..problem import DOF_NAMES

    model = analysis.model
    mat = problem.material
    info = result.get("model", {})
    elem = ("triangles (flat shell)" if model.kind == "shell"
            else f"tetrahedra (P{model.order})")
    summary: dict = {
        "Problem": f"{problem.name} ({problem.path.name})",
        "Mesh": (f"{problem.mesh_path.name}: {model.kind}, {info.get('vertices', len(model.points))} nodes, "
                 f"{info.get('elements', len(model.elements))} {elem}, {info.get('dofs', model.ndof)} DOFs; "
                 f"units {problem.units}" + (f", scale {problem.scale:g}" if problem.scale != 1 else "")),
    }
    if model.kind == "shell" and model.thickness is not None:
        t = np.asarray(model.thickness) / problem.length_to_si
        summary["Wall thickness"] = (f"{_number(t.min())} {problem.units}" if np.ptp(t) == 0
                                     else f"{_number(t.min())} to {_number(t.max())} {problem.units}")
    summary["Material"] = material_text(mat)
    reactions = result.get("reactions", {}) or {}
    supports = []
    for s in problem.supports:
        text = f"{s.name}: {s.selector.text}, fixed {' '.join(DOF_NAMES[d] for d in s.dofs)}"
        if reactions.get(s.name) is not None:
            text += f"; reaction {_fmt_vec(reactions[s.name], 'N')}"
        supports.append(text)
    summary["Supports (\u25b2)"] = supports
    loads = []
    for ld in problem.loads:
        val = _number(ld.value) if ld.kind == "pressure" else _fmt_vec(ld.value)
        loads.append(f"{ld.name}: {ld.kind} {val} {_LOAD_UNITS[ld.kind]} on {ld.selector.text}")
    if result.get("loads_total") is not None:
        loads.append(f"total applied force {_fmt_vec(result['loads_total'], 'N')}")
    summary["Loads (\u2192)"] = loads
    probes = result.get("probes", {}) or {}
    if probes:
        u = problem.units
        summary["Probes"] = [f"{k}: node {p.get('node')} at {_fmt_vec(to_length(p.get('point', ()), u), u)}, "
                             f"displacement {_fmt_vec(to_length(p.get('displacement', ()), u), u)}"
                             for k, p in probes.items()]
    solver = result.get("solver", {}) or {}
    opts = [f"solver {solver.get('name', MISSING)} (requested {problem.solver})"]
    if solver.get("relative_residual") is not None:
        opts.append(f"relative residual {_number(solver['relative_residual'], 3)}")
    if solver.get("iterations") is not None:
        opts.append(f"{solver['iterations']} iterations")
    if model.kind == "solid":
        opts.append(f"element order {problem.order}")
    opts.append(f"mesh repair {'on' if problem.repair else 'off'}")
    summary["Method options"] = ", ".join(opts)
    if problem.optimize:
        summary["Optimization"] = optimization_summary(problem)
    return summary


def optimization_summary(problem) -> dict:
    """The problem's ``[optimize]`` table as the report shows it: lengths in the problem's units and
    stresses in MPa (``options.option_quantity``), other values as the file gives them."""
    method = problem.optimize.get("method")
    out = {}
    for k, v in problem.optimize.items():
        kind = option_quantity(method, str(k)) if _is_number(v) else None
        if kind == "stress":
            out[str(k)] = fmt_stress(v, 6)
        elif kind == "length":
            out[str(k)] = fmt_length(v * problem.length_to_si, problem.units, 6)
        else:
            out[str(k)] = v if isinstance(v, (str, int, float, bool)) else str(v)
    return out


def _metric_columns(result: dict, extra_metrics: dict | None) -> dict[str, dict]:
    table: dict[str, dict] = {"analysis": dict(result.get("metrics", {}) or {})}
    for key, col in (("initial", "initial"), ("final", "final")):
        if isinstance(result.get(key), dict):
            table[col] = result[key]
    ver = result.get("verification")
    if isinstance(ver, dict):
        table["verified"] = ver.get("metrics", ver)
    base = result.get("baseline")
    if isinstance(base, dict) and isinstance(base.get("metrics"), dict):
        table["baseline" + (f" ({base['kind']})" if base.get("kind") else "")] = base["metrics"]
    for k, v in (extra_metrics or {}).items():
        table[str(k)] = dict(v or {})
    return table


def _legend_label(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit else name


def analysis_report(path: str | Path, problem, analysis, result: dict, extra_metrics: dict | None = None,
                    history: list[dict] | None = None, *, size: tuple[int, int] = PICTURE_SIZE,
                    views: tuple[tuple[str, tuple[float, float]], ...] | None = None,
                    layer: tuple[str, str] = ("part", "analysis"), more_layers=()) -> dict:
    """Write the HTML report of an analysis: the 3D view, pictures, metrics, set-up, timings.

    Pictures: the part (``model.surface``: a shell's mid-surface, a solid's boundary) coloured by
    von Mises stress (vertex values, interpolated per pixel) and, for shells, by wall thickness
    (per face), each from a three-quarter view and from above, with the supports (dark triangles)
    and loads (red arrows) of ``problem`` drawn where they act.

    Parameters
    ----------
    path : str or Path
        Output ``.html`` file (written atomically).
    problem : stressform.problem.Problem
    analysis : stressform.analysis.Analysis
    result : dict
        Its result.json dictionary (``metrics``, ``model``, ``solver``, ``timings``, ...); optimizing
        commands' ``initial``/``final``/``verification``/``baseline`` become further columns.
    extra_metrics : dict of str to dict, optional
        More metric columns (column name -> metrics dict, SI).
    history : list of dict, optional
        Per-iteration quantities for convergence plots.
    size : (width, height)
        Picture size in pixels.
    views : tuple of (name, (azimuth, elevation)), optional
        The views of each field; default a three-quarter view (``DEFAULT_VIEW``) and the view from
        above (``TOP_VIEW``). A uniform thickness is shown in the first view only.
    layer : (name, source)
        The 3D view's layer of ``analysis``: its name and the word for its stress ("analysis",
        "model", "verified").
    more_layers : iterable of (name, Analysis, source)
        Further analyses in the 3D view, hidden until ticked (the initial design, the verified solid).

    Returns
    -------
    dict
        ``path``, ``pictures`` (title, vmin, vmax and display unit of each picture) and
        ``render_seconds``.
    """
    from .scene import analysis_layer, problem_scene

    t0 = time.perf_counter()
    model = analysis.model
    V, F = np.asarray(model.points), np.asarray(model.surface)
    markers = problem_markers(problem, model) + failure_markers(result.get("verdict"))
    mark_text = "\u25b2 supports: " + (", ".join(s.name for s in problem.supports) or "none") \
        + "; \u2192 loads: " + (", ".join(ld.name for ld in problem.loads) or "none") + "." \
        + (" Red rings: where the verdict's failed checks fail." if failure_markers(result.get("verdict")) else "")
    views = tuple(views) if views else (("three-quarter view", DEFAULT_VIEW), ("from above", TOP_VIEW))
    pictures, info = [], []

    vm = np.asarray(analysis.fields["point"]["von_mises"], dtype=np.float64)
    factor, unit = PA_PER_STRESS_UNIT, STRESS_UNIT
    how = ("larger of the top and bottom faces per element, area-averaged to the nodes"
           if model.kind == "shell" else "recovered at the nodes")
    peak = result.get("metrics", {}).get("max_von_mises")
    for view_name, view in views:
        img, meta = render_mesh(V, F, vm / factor, view=view, size=size, cmap=STRESS_CMAP, markers=markers,
                                per_face=False)
        title = f"von Mises stress, {view_name}"
        caption = (f"von Mises stress ({how}), colour range {_number(meta['vmin'])} to {_number(meta['vmax'])} "
                   f"{unit}" + (f"; element maximum {_number(peak / factor)} {unit}" if peak else "")
                   + ". " + mark_text)
        pictures.append({"title": title, "image": img, "caption": caption,
                         "legend": colorbar(meta["vmin"], meta["vmax"], STRESS_CMAP,
                                            _legend_label("von Mises stress", unit), LEGEND_SIZE)})
        info.append({"title": title, "vmin": meta["vmin"], "vmax": meta["vmax"], "unit": unit,
                     "field": "von_mises"})
    if model.kind == "shell" and model.thickness is not None:
        t = np.asarray(model.thickness, dtype=np.float64) / problem.length_to_si  # per face, mesh units
        uniform = not np.ptp(t) > 0
        for view_name, view in views[:1] if uniform else views:
            img, meta = render_mesh(V, F, t, view=view, size=size, cmap=THICKNESS_CMAP, markers=markers,
                                    per_face=True)
            title = f"wall thickness, {view_name}"
            rng = (f"uniform {_number(meta['vmin'])} {problem.units}" if meta["vmax"] <= meta["vmin"]
                   else f"range {_number(meta['vmin'])} to {_number(meta['vmax'])} {problem.units}")
            pictures.append({"title": title, "image": img,
                             "caption": f"Wall thickness per element, {rng}. {mark_text}",
                             "legend": colorbar(meta["vmin"], meta["vmax"], THICKNESS_CMAP,
                                                _legend_label("wall thickness", problem.units), LEGEND_SIZE)})
            info.append({"title": title, "vmin": meta["vmin"], "vmax": meta["vmax"], "unit": problem.units,
                         "field": "thickness"})
    render_seconds = time.perf_counter() - t0

    timings = dict(result.get("timings", {}) or {})
    timings["report pictures"] = render_seconds
    notes = list(result.get("notes", []) or [])
    if model.repair_summary:
        notes.append(f"mesh repair: {model.repair_summary}")
    notes.append("Pictures: orthographic views of the part; hidden supports and loads are not drawn, and "
                 "crowded load arrows are thinned out.")
    scene = problem_scene(problem, model, result.get("verdict"))
    analysis_layer(scene, layer[0], analysis, problem, source=layer[1])
    for name, other, source in more_layers:
        analysis_layer(scene, name, other, problem, source=source, visible=False)
    write_report(path, title=f"stressform {result.get('command', 'analysis')}: {problem.name}",
                 problem_summary=analysis_summary(problem, analysis, result),
                 metrics_table=_metric_columns(result, extra_metrics), pictures=pictures, history=history,
                 timings=timings, notes=notes, units=problem.units, verdict=result.get("verdict"), scene=scene)
    return {"path": Path(path), "pictures": info, "render_seconds": render_seconds}
