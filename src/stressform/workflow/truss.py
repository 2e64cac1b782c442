"""Workflow of method ``truss`` (paper 004): truss.stl, truss.vtu, result.json and report.html
(atomic writes); the P2 solid checks of the truss and of its axis-aligned lattice of the same
volume (the baseline), each where its check mesh is small enough."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..methods.truss.pipeline import (TrussLayout, TrussResult, frame_metrics, optimize, resize_for_factors,
                                      resolved_sizing)
from ..methods.truss.sizing import BUCKLING_LENGTH_FACTOR
from ..report.html import (DEFAULT_VIEW, LEGEND_SIZE, PICTURE_SIZE, _number, problem_markers, setup_summary,
                           write_report)
from ..report.render import colorbar, render_mesh
from ..report.result import METRIC_KEYS, VERIFIED_KEYS, run_result, write_result
from ..report.vtu import write_vtu
from ..verification import verify_truss_result
from ..options.truss import TrussOptions
from .base import Check, Workflow, write_part
from ..units import fmt_energy, fmt_length, fmt_stress

#: Pictures of the truss solid are skipped above this many triangles (the software rasterizer
#: then takes seconds per view).
MAX_PICTURE_TRIANGLES = 600_000


def write_truss_vtu(path: Path, problem, layout: TrussLayout) -> None:
    """The truss graph as VTK lines, in the problem's units: per-member radius and length, axial
    force (N), largest normal stress (MPa) and family (0-2 interior, 3 boundary), and per-node
    displacement, support / load (N) markers."""
    to_si = problem.length_to_si
    s = layout.sized
    nodes = layout.graph.nodes * to_si
    lengths = np.linalg.norm(nodes[layout.edges[:, 1]] - nodes[layout.edges[:, 0]], axis=1)
    cell = {"radius": s.radii, "axial_force": s.axial_forces, "stress": s.stresses, "length": lengths,
            "family": layout.edge_family.astype(np.float64)}
    point = {"fixed": layout.fixed.any(axis=1).astype(np.float64), "load": layout.loads[:, :3],
             "displacement": s.displacements[:, :3], "kind": layout.graph.node_kind.astype(np.float64)}
    write_vtu(path, nodes, np.asarray(layout.edges, dtype=np.int64), point, cell, problem.units)


def truss_history(layout: TrussLayout) -> list[dict]:
    """result.json ``history`` of a truss: the rounds of the frame-field fit (paper 004 Algorithm 1:
    data term, smoothness term, alpha) then the sizing's iterations (none for uniform sizing)."""
    ff = layout.frame_field
    rounds = [] if ff is None else [
        {"iteration": i + 1, "phase": "frame-field", "data_energy": float(d), "smooth_energy": float(e),
         "alpha": float(a)} for i, (d, e, a) in enumerate(zip(ff.data_energy, ff.smooth_energy, ff.alphas))]
    n = len(rounds)
    sizing = [{**h, "iteration": n + int(h.get("iteration", i + 1)), "phase": h.get("phase", "sizing")}
              for i, h in enumerate(layout.sized.history)]
    return rounds + sizing


def truss_result(problem, result: TrussResult, outputs: dict, verification=None, baseline_verification=None,
                 timings: dict | None = None, notes=(), facts: dict | None = None) -> dict:
    """The result.json dictionary of a truss run (contract of DESIGN.md; SI units). ``metrics`` and
    ``final`` are the frame model's; ``verification`` the P2 solid's where checked."""
    a = result.analysis
    model = result.model
    final = frame_metrics(problem, result.truss, result.method["printed_volume"])
    baseline = ver_entry = None
    if result.axis is not None:
        base = result.method["axis_baseline"]
        baseline = {"kind": "axis-lattice", "model": "frame",
                    "metrics": {"compliance": base["frame_compliance"], "max_von_mises": base["frame_max_stress"],
                                "volume": base["volume"]},
                    "compliance_ratio": base["compliance_ratio"], "max_stress_ratio": base["max_stress_ratio"]}
    if verification is not None:
        vm = verification.metrics
        keys = VERIFIED_KEYS + ("step_zone_radius", "step_zone_kind")    # the joints' crease zone
        ver_entry = {"metrics": {k: vm[k] for k in keys if k in vm}, "mesh": verification.mesh, "order": 2,
                     "frame_prediction_compliance": final["compliance"],
                     "solid_over_frame_compliance": vm["compliance"] / final["compliance"],
                     "notes": list(verification.notes)}
        if baseline_verification is not None and baseline is not None:
            bm = baseline_verification.metrics
            baseline["verified"] = {
                "metrics": {k: bm[k] for k in METRIC_KEYS}, "mesh": baseline_verification.mesh,
                "compliance_ratio": bm["compliance"] / vm["compliance"],
                "max_stress_ratio": bm["max_von_mises"] / vm["max_von_mises"]}
    return run_result(problem, model={"kind": "solid", "vertices": len(model.points), "elements": len(model.elements),
                                      "dofs": int(model.ndof), "order": model.order},
                      metrics=final, method=result.method, outputs=outputs,
                      timings={**result.timings, **(timings or {})},
                      initial={k: a.metrics[k] for k in METRIC_KEYS}, final=final,
                      history=truss_history(result.truss), verification=ver_entry, baseline=baseline,
                      notes=list(result.notes) + list(notes), extra={"reactions": dict(a.reactions),
                                                 "loads_total": a.f.reshape(-1, 3).sum(axis=0), "solver": a.solver},
                      facts=facts)


def _pictures(problem, result: TrussResult) -> list[dict]:
    """Three-quarter views of the solid's stress (the analysis) and of the printed truss."""
    to_si = problem.length_to_si
    pics = []
    markers = problem_markers(problem, result.model)
    a = result.analysis
    V = result.model.points
    img, meta = render_mesh(V, result.model.surface, a.vertex_von_mises / 1e6, view=DEFAULT_VIEW,
                            size=PICTURE_SIZE, markers=markers)
    pics.append({"title": "solid: von Mises stress (paper 004 §4.1)", "image": img,
                 "caption": f"Linear elasticity of the full solid on {len(result.model.elements)} tets; its stress "
                            "field guides the truss.",
                 "legend": colorbar(meta["vmin"], meta["vmax"], "viridis", "von Mises [MPa]", LEGEND_SIZE)})
    Vs, Fs = result.solid_vertices, result.solid_faces
    if 0 < len(Fs) <= MAX_PICTURE_TRIANGLES:
        img, _ = render_mesh(Vs * to_si, Fs, None, view=DEFAULT_VIEW, size=PICTURE_SIZE, markers=markers)
        c = result.method["counts"]
        r = result.method["radius"]
        pics.append({"title": "printed truss", "image": img,
                     "caption": f"{c['members']} members on {c['nodes']} nodes; radius {_number(r['min'] / to_si)}-"
                                f"{fmt_length(r['max'], problem.units)} ({result.method['sizing']} sizing)."})
    return pics


def truss_scene(problem, result: TrussResult, verification=None, verdict: dict | None = None):
    """The report's 3D view of a truss: its members coloured by axial force (N, tension positive)
    and stress (MPa) of each load case, and radius, deformed per load case by the frame model; the printed truss; the full
    solid (the initial design, with its analysis) and the verified truss (P2), hidden at first."""
    from ..fem.frame import member_stresses
    from ..report.scene import ENVELOPE, analysis_layer, problem_scene
    from ..units import PA_PER_STRESS_UNIT, STRESS_UNIT

    scene = problem_scene(problem, result.model, verdict)
    lay, to_si = result.truss, problem.length_to_si
    s = lay.sized
    cases = problem.load_cases
    disp = (s.case_displacements[:, :, :3] if s.case_displacements is not None and len(s.case_displacements) == len(cases)
            else np.broadcast_to(s.displacements[:, :3], (len(cases), *s.displacements[:, :3].shape)))
    force, stress = {"all": s.axial_forces}, {"all": s.stresses}
    if s.case_displacements is not None and len(s.case_displacements) == len(cases) > 1:
        # each case's own members forces and stresses from its displacements; the envelope's force
        # is the sizing's (the largest magnitude, with its sign)
        mat = problem.material
        per_case = [member_stresses(lay.graph.nodes * to_si, lay.edges, s.radii, u, mat.youngs_modulus,
                                    mat.poisson_ratio) for u in s.case_displacements]
        force = {c: n for c, (_, n) in zip(cases, per_case)} | {ENVELOPE: s.axial_forces}
        stress = {c: sig for c, (sig, _) in zip(cases, per_case)}
    scene.add_lines("truss members (frame model)", lay.graph.nodes, lay.edges, [
        {"name": "member force (axial, + tension)", "unit": "N", "values": force, "cmap": "coolwarm",
         "symmetric": True},
        {"name": "member stress (model)", "unit": STRESS_UNIT,
         "values": {c: v / PA_PER_STRESS_UNIT for c, v in stress.items()}},
        {"name": "member radius", "unit": problem.units, "values": {"all": s.radii / to_si}, "cmap": "cividis"}],
        displacement={c: d / to_si for c, d in zip(cases, disp)})
    if len(result.solid_faces):
        scene.add_surface("printed truss (truss.stl)", result.solid_vertices, result.solid_faces, visible=False,
                          opacity=0.6)
    analysis_layer(scene, "solid (initial design)", result.analysis, problem, visible=False)
    if verification is not None:
        analysis_layer(scene, "verified truss (P2 solid)", verification.analysis, problem, source="verified",
                       visible=False)
    return scene


def write_truss_outputs(out_dir, problem, result: TrussResult, verification=None, baseline_verification=None,
                        timings: dict | None = None, notes=(), facts: dict | None = None) -> dict:
    """Write truss.stl, truss.vtu, result.json and report.html into ``out_dir``; return result.json's
    dict. ``verification`` (a :class:`stressform.verification.Verification` of the truss, verify_truss)
    adds its metrics; ``baseline_verification`` (the axis lattice's) the solid compliance ratio."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    part, printed = write_part(out, "truss.stl", result.solid_vertices, result.solid_faces, problem)
    facts = {**(facts or {}), "printed": printed}
    write_truss_vtu(out / "truss.vtu", problem, result.truss)
    outputs = {**part, "vtu": "truss.vtu", "report": "report.html"}
    res = truss_result(problem, result, outputs, verification, baseline_verification, timings, notes, facts)
    m = res["method"]
    summary = setup_summary(problem, f"{problem.mesh_path.name}: {m['vertices']} vertices, {m['tets']} tets, units "
                                     f"{problem.units}",
                            Truss=f"field {m['field']}, resolution {m['resolution']:g}, regularity "
                                  f"{m['regularity']:g}, {m['sizing']} sizing, volume fraction {m['volume_fraction']:g}")
    table = {"solid (initial)": res["initial"], "truss (frame)": res["final"]}
    if "baseline" in res:
        table["axis lattice (frame)"] = res["baseline"]["metrics"]
    if "verification" in res:
        table["truss (verified)"] = res["verification"]["metrics"]
    if "verified" in res.get("baseline", {}):
        table["axis lattice (verified)"] = res["baseline"]["verified"]["metrics"]
    write_report(out / "report.html", title=f"stressform truss: {problem.name}", problem_summary=summary,
                 metrics_table=table, pictures=_pictures(problem, result), history=res.get("history") or None,
                 timings=res["timings"], notes=res.get("notes"), units=problem.units, verdict=res.get("verdict"),
                 scene=truss_scene(problem, result, verification, res.get("verdict")))
    write_result(out / "result.json", res)
    return res


def buckling_check(sized, safety_factor: float) -> dict:
    """The verdict's ``buckling`` entry: the least Euler load over compression ``P_cr / |N|`` of
    the frame's compressed members (inf when none is compressed) against ``safety_factor``
    (``optimize.safety_factor``), passing within the stress rule's tolerance (the sizing stops at
    its tolerance, an indeterminate frame then sits ~1e-5 off). Always the frame model's (the
    solid check is linear, it cannot buckle)."""
    from ..verdict import STRESS_TOLERANCE, check

    value = sized.min_buckling_factor
    return check("buckling", value if np.isfinite(value) else None, float(safety_factor),
                 bool(value * (1 + STRESS_TOLERANCE) >= safety_factor), limit_from="optimize.safety_factor",
                 source="model", length_factor=BUCKLING_LENGTH_FACTOR, tolerance=STRESS_TOLERANCE)


class TrussWorkflow(Workflow):
    name = "truss"
    options = TrussOptions
    mesh_name = "truss.stl"

    def optimize(self, problem, progress, checkpoint, resume):
        progress(f"problem {problem.path.name}: truss (paper 004) of {problem.mesh_path.name}")
        return optimize(problem, progress=progress)

    def verify(self, problem, res, progress):
        """The truss and its axis lattice as P2 solids (both or neither measured at one spacing);
        ``part`` is None where the truss's check mesh is too large (a note says so). A corrected
        design keeps its baseline's check (the lattice did not change)."""
        notes, timings = [], {}
        ver, base_ver = verify_truss_result(problem, res, progress=progress, notes=notes, timings=timings,
                                            baseline=res.axis_check is None)
        if res.axis_check is not None:
            base_ver = res.axis_check if ver is not None else None
        res.axis_check = base_ver
        return Check(ver, extra={"axis_lattice": base_ver, "timings": timings}, notes=notes)

    def correction_rounds(self, problem) -> int:
        opts = problem.options
        return opts.correction_rounds if resolved_sizing(problem, opts) == "stress" else 0

    def correct(self, problem, res, check, round_, progress):
        """Where the solid's regular nodal stress exceeds the limit, make the frame predict what the
        solid measured and size the members again from their radii. Each such node is put on the
        member that carries the load there: of the members whose axis passes within the
        singular-zone radius (one member diameter) of the node, and the one whose axis is closest,
        the most stressed in the frame. That member's stress factor becomes (solid stress at the
        node) / (its frame stress), never less than before (a lightly loaded member beside a joint
        would otherwise get an unbounded ratio). Every other member near the node has its factor
        multiplied by the node's excess (solid stress / limit), as if it were fully stressed: at a
        joint the frame's most stressed member need not be the one the solid is hot in, and a
        member below the limit by more than the excess is not changed by it. Issue 22's loop, as
        the thickness method's.
        ``(None, {...})`` when the corrected limits cannot be met (a member at max_radius)."""
        from ..errors import UnsolvableError

        found = self._hot_members(problem, res, check)
        if found is None:
            return None
        frame, solid, excess, old = found
        factor = old * excess                   # every member at a hot joint: as if it were fully stressed
        hit = solid > 0
        factor[hit] = np.maximum(factor[hit], solid[hit] / frame[hit])
        hit |= excess > 1
        what = {"corrected_members": int(hit.sum()), "stress_factor_max": float(factor[hit].max())}
        progress(f"correction round {round_}: {int(hit.sum())} members, solid / frame stress up to "
                 f"{factor[hit].max():.3f}")
        try:
            new = resize_for_factors(problem, res, factor, progress)
        except UnsolvableError as e:
            return None, {**what, "infeasible": str(e)}
        return new, {**what, "volume_over_solid": new.method["volume_over_solid"]}

    @staticmethod
    def _hot_members(problem, res, check):
        """Where the check exceeded the limit, per member (e,): its unscaled frame stress (Pa),
        the largest solid stress it carries (Pa, 0 where none: one carrier per over-limit node, see
        :meth:`correct`), the largest excess (solid / limit, 1 where none) of the over-limit nodes
        near it, and the design's stress factors; None when no node is over the limit."""
        from scipy.spatial import cKDTree

        from ..verdict import stress_limit as verdict_limit
        from .base import over_limit_nodes

        limit, _ = verdict_limit(problem)
        hot, vm_over = over_limit_nodes(check, limit)
        if not len(hot):
            return None
        lay = res.truss
        nodes = lay.graph.nodes * problem.length_to_si
        a, b = nodes[lay.edges[:, 0]], nodes[lay.edges[:, 1]]
        radii = lay.sized.radii
        # points along every member axis, at most half its radius apart
        counts = np.maximum(2, np.ceil(np.linalg.norm(b - a, axis=1) / (0.5 * radii)).astype(np.int64) + 1)
        owner = np.repeat(np.arange(len(radii)), counts)
        t = np.concatenate([np.linspace(0.0, 1.0, c) for c in counts])
        tree = cKDTree(a[owner] + t[:, None] * (b - a)[owner])
        _, nearest = tree.query(hot)
        near = tree.query_ball_point(hot, check.part.analysis.stress_zone["radius"])
        frame = np.maximum(lay.sized.stresses, 1e-12 * limit)
        solid = np.zeros(len(radii))
        excess = np.ones(len(radii))
        for vm, closest, ids in zip(vm_over, owner[nearest], near):
            members = np.union1d(owner[np.asarray(ids, dtype=np.int64)], [closest])
            carrier = members[np.argmax(frame[members])]
            solid[carrier] = max(solid[carrier], vm)
            excess[members] = np.maximum(excess[members], vm / limit)
        old = res.stress_factor if res.stress_factor is not None else np.ones(len(radii))
        return frame, solid, excess, old

    repairs = True

    def repair(self, problem, res, check, round_, progress):
        """After a stalled correction (the sizing moved the load, not the excess): thicken the
        members near the over-limit nodes of ``res``'s check without sizing again -- each radius
        times sqrt(excess), which lowers an axial stress by the excess and a bending one by more --
        and raise their stress factors by the excess, so that a later correction keeps them."""
        from ..methods.truss.pipeline import thicken_members

        found = self._hot_members(problem, res, check)
        if found is None:
            return None
        _, _, excess, old = found
        hit = excess > 1
        new = thicken_members(problem, res, np.sqrt(excess), old * excess, progress)
        return new, {"repaired_members": int(hit.sum()), "radius_growth_max": float(np.sqrt(excess.max())),
                     "volume_over_solid": new.method["volume_over_solid"]}

    def facts(self, problem, res, check):
        from ..verdict import budget_check

        facts = super().facts(problem, res, check)
        me = res.method
        if "size" not in facts:                      # unchecked: the frame's extent judges its displacement
            nodes = res.truss.graph.nodes[np.unique(res.truss.edges)] * problem.length_to_si
            facts["size"] = float(np.linalg.norm(nodes.max(axis=0) - nodes.min(axis=0)))
        facts["min_feature"] = 2.0 * float(me["radius"]["min"])     # the thinnest member's diameter (m)
        checks = []
        if me.get("sizing") != "stress" and me.get("volume_fraction") and me.get("solid_volume"):
            checks.append(budget_check(me["volume"] / me["solid_volume"], me["volume_fraction"], "the solid"))
        checks.append(buckling_check(res.truss.sized, res.options.safety_factor))
        facts["checks"] = checks
        return facts

    def write(self, out, problem, res, check, baseline, timings, error=None, facts=None):
        ver = check.part if check is not None else None
        base_ver = check.extra.get("axis_lattice") if check is not None else None
        if check is not None:
            timings = {**check.extra["timings"], **timings}
        return write_truss_outputs(out, problem, res, ver, base_ver, timings,
                                   notes=check.notes if check is not None else (), facts=facts)

    def summary(self, result, problem, out):
        me = result["method"]
        counts = me.get("counts", {})
        lines = [f"  truss      {counts.get('nodes')} nodes, {counts.get('members')} members, {me.get('sizing')} sizing"]
        if "axis_baseline" in me:
            lines.append(f"  baseline   axis-aligned lattice of the same volume: compliance ratio "
                         f"{me['axis_baseline']['compliance_ratio']:.3f} (frame model)")
        if "verification" in result:
            v = result["verification"]
            lines.append(f"  verified   compliance {fmt_energy(v['metrics']['compliance'])} (P2 solid, "
                         f"{v['solid_over_frame_compliance']:.3f} x the frame model's), max von Mises "
                         f"{fmt_stress(v['metrics']['max_von_mises'])}")
        if "verified" in (result.get("baseline") or {}):
            lines.append(f"  baseline   axis-aligned lattice, P2 solid: compliance ratio "
                         f"{result['baseline']['verified']['compliance_ratio']:.3f}")
        lines.append(f"  outputs    {out}/: truss.stl (and .3mf), truss.vtu, report.html, result.json")
        return lines


WORKFLOW = TrussWorkflow()
