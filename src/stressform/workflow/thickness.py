"""Workflow of method ``thickness`` (paper 003): optimize the wall thickness, thicken, check the
printed solid with P2 prisms-as-tets (``verify_extruded``) against the uniform shell of its volume."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..methods.thickness.pipeline import CHECKPOINT_NAME, optimize
from ..report.html import analysis_report
from ..report.ply import write_part_ply
from ..report.result import METRIC_KEYS, analysis_result, run_result, write_result
from ..report.vtu import write_analysis_vtu
from ..verification import (baseline_entry, extruded_sheets, uniform_shell_thickness, verify_extruded,
                      verify_uniform_shell)
from ..options.thickness import ThicknessOptions
from .base import Baseline, Check, Workflow, over_limit_nodes, round_history, write_part
from ..units import fmt_length, fmt_stress, fmt_volume
from .format import verified_lines


class ThicknessWorkflow(Workflow):
    name = "thickness"
    options = ThicknessOptions
    resumable = True
    checkpoint_name = CHECKPOINT_NAME
    mesh_name = "thickened.stl"

    def optimize(self, problem, progress, checkpoint, resume):
        progress(f"problem {problem.path.name}: thickness optimization of {problem.mesh_path.name}")
        return optimize(problem, progress=progress, checkpoint=checkpoint, resume=resume)

    def verify(self, problem, res, progress):
        progress("verifying the thickened part (P2 solid)")
        top, bottom = extruded_sheets(res.solid_vertices, res.extrusion, len(res.t_vertex))
        ver = verify_extruded(problem, res.model.elements, top, bottom, shell_model=res.model, progress=progress)
        shell_vm = res.final.metrics["max_von_mises"]
        return Check(ver, {"shell_prediction_max_von_mises": shell_vm,
                           "solid_over_shell_max_von_mises": ver.metrics["max_von_mises"] / shell_vm})

    def baseline(self, problem, res, check, progress):
        if check is None:
            return None
        t_b = uniform_shell_thickness(check.part.metrics["volume"], res.model)
        progress(f"baseline: uniform shell of the same volume, t = {fmt_length(t_b, problem.units)}")
        base = verify_uniform_shell(problem, t_b / problem.length_to_si, res.model, progress=progress)
        return Baseline(baseline_entry("uniform-shell", t_b, base, check.part))

    def correction_rounds(self, problem) -> int:
        return problem.options.correction_rounds

    repairs = True

    def repair(self, problem, res, check, round_, progress):
        """:meth:`correct` with every thickness bounded below by ``res``'s (material only added)."""
        return self.correct(problem, res, check, round_, progress, only_thicken=True)

    def correct(self, problem, res, check, round_, progress, only_thicken: bool = False):
        """Where the solid's regular nodal stress exceeds the limit, make the shell model predict what
        the solid measured -- each triangle's stress factor becomes (solid stress near it) / (its shell
        stress), never less than before -- and re-optimize from the current design. "Near": the
        over-limit solid nodes within one singular-zone radius (about a wall thickness) of the
        triangle's centroid, or whose nearest centroid it is, so both sides of a thickness step are
        corrected. The factor is the measured solid / model ratio of issue 22, so a stable ratio is
        corrected in one round."""
        from scipy.spatial import cKDTree

        a = check.part.analysis
        limit = res.method["max_stress_limit"]
        hot, vm_over = over_limit_nodes(check, limit)
        if not len(hot):
            return None
        shell = res.model
        tree = cKDTree(shell.points[shell.elements].mean(axis=1))
        near = tree.query_ball_point(hot, a.stress_zone["radius"])
        _, nearest = tree.query(hot)
        counts = np.array([len(n) for n in near], dtype=np.int64)
        flat = np.concatenate([np.asarray(n, dtype=np.int64) for n in near]) if counts.sum() else np.zeros(0, np.int64)
        solid = np.zeros(len(shell.elements))
        np.maximum.at(solid, np.r_[flat, nearest], np.r_[np.repeat(vm_over, counts), vm_over])
        hit = solid > 0
        model_vm = np.maximum(res.final.element_von_mises, 1e-12 * limit)       # the shell's own (unscaled)
        factor = (res.stress_factor if res.stress_factor is not None else np.ones(len(solid))).copy()
        factor[hit] = np.maximum(factor[hit], solid[hit] / model_vm[hit])
        progress(f"correction round {round_}: {int(hit.sum())} triangles, solid / shell stress up to "
                 f"{factor[hit].max():.3f}")
        new = optimize(problem, progress=progress, correction=res, stress_factor=factor, only_thicken=only_thicken)
        new.history = round_history(res.history, new.history, round_)
        new.method = dict(new.method, stress_factor_max=float(factor.max()),
                          stress_factor_triangles=int((factor > 1).sum()))
        return new, {"corrected_triangles": int(hit.sum()), "stress_factor_max": float(factor[hit].max()),
                     **({"only_thicken": True} if only_thicken else {})}

    def facts(self, problem, res, check):
        facts = super().facts(problem, res, check)
        facts["min_feature"] = float(np.min(res.t_vertex))            # the thinnest wall (m)
        return facts

    def write(self, out: Path, problem, res, check: Check | None, baseline: Baseline | None, timings: dict,
              error: str | None = None, facts: dict | None = None) -> dict:
        """thickened.stl (and .3mf), thickness.vtu, part.ply, (verification.vtu), report.html, result.json."""
        final = res.final
        part, printed = write_part(out, self.mesh_name, res.solid_vertices, res.solid_faces, problem)
        facts = {**(facts or {}), "printed": printed}
        write_analysis_vtu(out / "thickness.vtu", final, problem.units)
        # the printed part, coloured by the shell model's stress, with thickness per vertex
        n = len(res.t_vertex)
        src = np.r_[np.arange(n), np.arange(n), np.zeros(len(res.solid_vertices) - 2 * n, dtype=int)]
        pf = final.fields["point"]
        write_part_ply(out / "part.ply", res.solid_vertices * problem.length_to_si, res.solid_faces,
                       {"von_mises": pf["von_mises"][src], "thickness": res.t_vertex[src]}, "von_mises",
                       units=problem.units)
        outputs = {**part, "vtu": "thickness.vtu", "ply": "part.ply", "report": "report.html"}
        verification = None
        if check is not None:
            write_analysis_vtu(out / "verification.vtu", check.part.analysis, problem.units)
            outputs["verification_vtu"] = "verification.vtu"
            verification = {"metrics": check.part.metrics, "mesh": check.part.mesh, "order": 2, **check.entry}
        final.timings.update({f"method_{k}": v for k, v in res.timings.items()})
        final.timings.update(timings)
        base = analysis_result("run", problem, final, outputs)
        extra = {k: base[k] for k in ("probes", "reactions", "loads_total", "cases", "solver") if k in base}
        if error:
            extra["error"] = error
        result = run_result(problem, model=base["model"], metrics=base["metrics"],
                            method=dict(res.method, name="thickness"), outputs=outputs, timings=final.timings,
                            initial={k: res.initial.metrics[k] for k in METRIC_KEYS},
                            final={k: final.metrics[k] for k in METRIC_KEYS}, history=res.history,
                            verification=verification, baseline=baseline.entry if baseline else None,
                            notes=base.get("notes", []) + list(res.notes), extra=extra, facts=facts)
        more = [("initial design (the problem's thickness)", res.initial, "model")]
        if check is not None:
            more.append(("verified solid (P2)", check.part.analysis, "verified"))
        analysis_report(out / "report.html", problem, final, result, history=res.history,
                        layer=("optimized shell (model)", "model"), more_layers=more)
        write_result(out / "result.json", result)
        return result

    def summary(self, result: dict, problem, out) -> list[str]:
        m0, m1, me, u = result["initial"], result["final"], result["method"], problem.units
        lines = [f"  thickness  {me['patches']} patches + {me['transitional_vertices']} own-thickness vertices, "
                 f"{me['iterations']} iterations ({me['status']})",
                 f"  volume     {fmt_volume(m0['volume'], u)} initial -> {fmt_volume(m1['volume'], u)} "
                 f"({100 * me['volume_saved_fraction']:.1f}% saved)",
                 f"  max von Mises {fmt_stress(m1['max_von_mises'])} (shell), limit {fmt_stress(me['max_stress_limit'])}"]
        lines += verified_lines(result)
        lines.append(f"  outputs    {out}/: thickened.stl (and .3mf), thickness.vtu, part.ply, report.html, result.json")
        return lines


WORKFLOW = ThicknessWorkflow()
