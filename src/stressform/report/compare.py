"""compare.html: the ranked table of a ``stressform compare`` run and the checked parts side by side,
coloured by von Mises stress on one scale (0 to the shared stress limit), with the problem's
supports and loads marked, in pictures and in the 3D view (one layer per part)."""

from __future__ import annotations

from pathlib import Path

from .html import DEFAULT_VIEW, LEGEND_SIZE, problem_markers, setup_summary, write_report
from ..units import fmt_energy, fmt_mass, fmt_stress
from .render import colorbar, render_mesh

#: Each part's picture (pixels): smaller than a report's, there are several side by side.
COMPARE_PICTURE_SIZE = (560, 420)


def write_compare_html(path: Path, problem, result: dict, checks: dict, model=None) -> None:
    """Write compare.html from compare.json's dict ``result`` and ``checks`` (entry method ->
    its :class:`stressform.verification.Verification`, for the pictures). ``model``: the problem's
    own model, on which the support and load markers are found (every part shares its coordinates)."""
    limit = result["stress_limit"]
    table, notes, pictures = {}, [], []
    for e in result["entries"]:
        label = f"{e['rank']}. {e['method']}" if e["rank"] is not None else f"- {e['method']}"
        label += f" ({e['verdict']})"
        if e["metrics"]:
            table[label] = {**e["metrics"], "compliance_ratio": e["compliance_ratio"],
                            "stiffness_per_weight": e["stiffness_per_weight"], "time_s": e["time_s"]}
        if e["reason"]:
            notes.append(f"{e['method']}: {e['reason']}")
    markers = problem_markers(problem, model) if model is not None else None
    for e in result["entries"]:
        ver = checks.get(e["method"])
        if ver is None:
            continue
        a = ver.analysis
        part = a.model
        img, _ = render_mesh(part.points, part.surface, a.vertex_von_mises / 1e6, view=DEFAULT_VIEW,
                             size=COMPARE_PICTURE_SIZE, vmin=0.0, vmax=limit / 1e6, markers=markers)
        m = e["metrics"]
        pictures.append({"title": f"{e['method']}: verified von Mises ({e['verdict']})", "image": img,
                         "caption": f"mass {fmt_mass(m['mass'])}, compliance {fmt_energy(m['compliance'])}, peak "
                                    f"{fmt_stress(m['max_von_mises'])} = {e['stress_ratio']:.3f} x the limit"})
    if pictures:
        pictures[0]["legend"] = colorbar(0.0, limit / 1e6, "viridis", "von Mises [MPa] (top = the limit)",
                                         LEGEND_SIZE)
    summary = setup_summary(problem, f"{problem.mesh_path.name} ({problem.kind}), units {problem.units}",
                            **{"Stress limit": fmt_stress(limit), "Ranking rule": result["ranking_rule"]})
    write_report(path, title=f"stressform compare: {problem.name}", problem_summary=summary, metrics_table=table,
                 pictures=pictures, notes=notes, units=problem.units, scene=compare_scene(problem, result, checks, model))


def compare_scene(problem, result: dict, checks: dict, model=None):
    """The 3D view of compare.html: each checked part a layer (the best ranked shown first), its
    verified von Mises stress on the shared scale 0 to the stress limit, as the pictures."""
    from ..units import PA_PER_STRESS_UNIT
    from .scene import Scene, analysis_layer, problem_scene

    scene = problem_scene(problem, model) if model is not None else Scene(problem.units, problem.load_cases)
    for e in result["entries"]:
        ver = checks.get(e["method"])
        if ver is None:
            continue
        layer = analysis_layer(scene, f"{e['method']} ({e['verdict']})", ver.analysis, problem, source="verified",
                               visible=not scene.layers)
        stress = layer["fields"][0]
        stress.update(min=0.0, max=result["stress_limit"] / PA_PER_STRESS_UNIT, peak=None)
    return scene
