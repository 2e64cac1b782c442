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
    return [f"  verified   solid von Mises {_solid_stress(result)}, compliance "
            f"{fmt_energy(v['compliance'])}; uniform shell of the same volume{thickness}: compliance ratio "
            f"{b['compliance_ratio']:.3f}, max stress ratio {b['max_stress_ratio']:.3f}"]


def _solid_stress(result: dict) -> str:
    """The checked solid's stress as the verdict judged it: the regular maximum with the peak beside
    it (the verdict's peak, ``metrics``' ``max_von_mises``), or the maximum where the check has no
    singular zones."""
    v = result["verification"]["metrics"]
    stress = next((c for c in (result.get("verdict") or {}).get("checks", []) if c["name"] == "stress"), None)
    if v.get("max_von_mises_regular") is None or stress is None:
        return f"max {fmt_stress(v['max_von_mises'])}"
    return f"{fmt_stress(v['max_von_mises_regular'])} regular (peak {fmt_stress(stress.get('peak'))})"
