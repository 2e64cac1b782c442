"""Numbers for the console summaries."""

from __future__ import annotations


def fmt(v, unit: str = "") -> str:
    """``v`` with 4 significant digits and its unit; "-" for None."""
    if v is None:
        return "-"
    return f"{v:.4g}{(' ' + unit) if unit else ''}"


def verified_lines(result: dict) -> list[str]:
    """The summary line of a shell part's P2 check against its same-volume uniform shell (none when
    the part was not checked)."""
    if "verification" not in result:
        return []
    v, b = result["verification"]["metrics"], result["baseline"]
    return [f"  verified   solid max von Mises {fmt(v['max_von_mises'], 'Pa')}, compliance {fmt(v['compliance'], 'J')}; "
            f"uniform shell of the same volume: compliance ratio {b['compliance_ratio']:.3f}, max stress ratio "
            f"{b['max_stress_ratio']:.3f}"]

