"""Lines of the console summaries, in the problem's units (``result["units"]``) and MPa
(``stressform.units``)."""

from __future__ import annotations

from ..units import fmt_energy, fmt_length, fmt_stress


def units_of(result: dict) -> str:
    """The problem's length units a result.json records (metres for one written before they were)."""
    return result.get("units", "m")


def verified_lines(result: dict) -> list[str]:
    """The summary line of a shell part's P2 check against its same-volume uniform shell (none when
    the part was not checked)."""
    if "verification" not in result:
        return []
    v, b = result["verification"]["metrics"], result["baseline"]
    thickness = f" (t = {fmt_length(b['thickness'], units_of(result))})" if b.get("thickness") else ""
    return [f"  verified   solid max von Mises {fmt_stress(v['max_von_mises'])}, compliance "
            f"{fmt_energy(v['compliance'])}; uniform shell of the same volume{thickness}: compliance ratio "
            f"{b['compliance_ratio']:.3f}, max stress ratio {b['max_stress_ratio']:.3f}"]
