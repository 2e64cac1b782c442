"""The verdict in words: the console's PASS / FAIL line and report.html's banner (lengths in the
problem's units, stresses in MPa; the verdict itself is SI, ``stressform.verdict``)."""

from __future__ import annotations

from html import escape

from ..units import UNITS_TO_METRES, fmt_length, fmt_point, fmt_stress, number
from ..verdict import failed_checks

#: How each check's comparison reads when it passes / fails.
_RELATION = {"min_feature": (">=", "<"), "buckling": (">=", "<")}


def _value(name: str, v, units: str) -> str:
    if v is None:
        return "-"
    if name == "stress":
        return fmt_stress(v)
    if name in ("displacement", "min_feature"):
        return fmt_length(v, units)
    if name == "volume":
        return f"{number(100 * v)}%"
    return number(v) if isinstance(v, float) else str(v)


def where_text(check: dict, units: str) -> str:
    """``[x, y, z] mm`` of a check's ``where`` (metres), or ""."""
    p = check.get("where")
    return "" if p is None else fmt_point(p, units)


def check_text(check: dict, units: str) -> str:
    """One check in words, e.g. ``stress 18.2 MPa <= 20 MPa (regular, verified; peak 25.1 MPa)``."""
    name = check["name"]
    if name == "connected":
        return "one piece" if check["pass"] else f"{check['value']} separate pieces"
    ok, bad = _RELATION.get(name, ("<=", ">"))
    rel = {True: ok, False: bad, None: "vs"}[check["pass"]]
    text = f"{name} {_value(name, check['value'], units)} {rel} {_value(name, check['limit'], units)}"
    if name == "stress":
        text += f" ({check.get('measure', 'peak')}, {check.get('source', 'verified')}"
        if check.get("measure") == "regular" and check.get("zone_radius"):
            steps = (f" and {fmt_length(check['step_zone_radius'], units, 3)} of {check.get('step_zone_kind', 'sharp steps')}"
                     if check.get("step_zone_radius") else "")
            text += (f", outside {fmt_length(check['zone_radius'], units, 3)} of supports and point loads{steps}; peak "
                     f"{_value(name, check.get('peak'), units)}")
        text += ")"
    return text


def print_line(block: dict | None, units: str) -> str | None:
    """``print      one body, watertight; overhang 12 mm² (3.1%) beyond 45° of [0, 0, 1]`` for the
    console from result.json's ``print`` block (None without one)."""
    if not block:
        return None
    n = block.get("bodies")
    text = "one body" if n == 1 else f"{n} bodies"
    text += ", watertight" if block.get("watertight") else ", NOT watertight"
    if block.get("stray_bodies_dropped"):
        text += f" ({block['stray_bodies_dropped']} stray zero-volume bodies left out)"
    o = block.get("overhang")
    if o is not None:
        side = UNITS_TO_METRES[units] ** 2
        text += (f"; overhang {number(o['area'] / side)} {units}\u00b2 ({number(100 * o['fraction'], 3)}% of the "
                 f"surface) beyond {number(o['angle_deg'])}\u00b0 from the build direction "
                 f"[{', '.join(number(x) for x in block['build_direction'])}]")
    return f"  print      {text}"


def verdict_line(verdict: dict | None, units: str) -> str | None:
    """``verdict    PASS: ...`` / ``FAIL: ... at [x, y, z] mm`` for the console (None: no verdict)."""
    if not verdict:
        return None
    parts = []
    for c in verdict["checks"]:
        text = check_text(c, units)
        if c["pass"] is False:
            w = where_text(c, units)
            text += (f" at {w}" if w else "") + " (FAILED)"
        parts.append(text)
    return f"  verdict    {verdict['status'].upper()}: " + "; ".join(parts)


_HEADLINE = {"pass": "PASS: the part meets every check",
             "fail": "FAIL: the part does not meet {failed}",
             "unverified": "UNVERIFIED: the part was not checked as a solid (the figures are the method's model's)"}


def verdict_section(verdict: dict | None, units: str) -> str:
    """report.html's banner: green (pass), red (fail) or amber (unverified), with a table of the checks
    where failing rows are marked and say where on the part they fail. Empty without a verdict."""
    if not verdict:
        return ""
    status = verdict["status"]
    failed = [c["name"] for c in failed_checks(verdict)]
    head = _HEADLINE[status].format(failed=", ".join(failed) or "its checks")
    rows = []
    for c in verdict["checks"]:
        mark = {True: "pass", False: "FAIL", None: "not judged"}[c["pass"]]
        cls = {True: "ok", False: "failed", None: "open"}[c["pass"]]
        rows.append(f'<tr class="{cls}" data-check="{escape(c["name"])}"><th>{escape(c["name"])}</th>'
                    f"<td>{escape(check_text(c, units))}</td><td>{escape(where_text(c, units))}</td>"
                    f"<td>{mark}</td></tr>")
    return (f'<section id="verdict" class="verdict {status}" data-status="{status}"><h2>{escape(head)}</h2>'
            '<table class="checks"><tr><th>check</th><th>value and limit</th><th>where</th><th></th></tr>'
            + "".join(rows) + "</table></section>")


#: The banner's styles (added to report.html's CSS).
VERDICT_CSS = """
.verdict { border-radius: 6px; padding: 10px 16px; margin: 0 0 18px; border: 2px solid; }
.verdict.pass { background: #e8f6ec; border-color: #2e8b57; }
.verdict.fail { background: #fdecea; border-color: #c0392b; }
.verdict.unverified { background: #fff6e0; border-color: #d68910; }
.verdict h2 { margin: 4px 0 8px; font-size: 1.15em; }
.verdict table.checks { border-collapse: collapse; width: 100%; }
.verdict table.checks td, .verdict table.checks th { text-align: left; padding: 2px 8px; }
.verdict tr.failed { color: #a93226; font-weight: 600; }
"""
