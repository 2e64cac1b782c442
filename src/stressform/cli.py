"""Command line: ``stressform run|analyze|verify|field|demo|examples``. Thin: parse, call the layers, print.

Exit codes (DESIGN.md): 0 done; 2 bad input; 3 a problem that cannot be solved as posed; 1 a bug.
Errors are one line, ``error: ...``. Progress goes to stderr; ``--json`` prints result.json on stdout.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from . import __version__
from .errors import InputError, StressformError

EXAMPLES_DIR = Path(__file__).parent / "examples"
DEMO_EXAMPLE = "scordelis-lo"


class Console:
    """Progress and summary printing on stderr (silent with --quiet)."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.t0 = time.perf_counter()

    def step(self, msg: str) -> None:
        if not self.quiet:
            print(f"[{time.perf_counter() - self.t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    def out(self, msg: str = "") -> None:
        if not self.quiet:
            print(msg, file=sys.stderr, flush=True)


def _out_dir(args, problem_name: str) -> Path:
    return Path(args.out) if args.out else Path("out") / problem_name


def _fmt(v, unit: str = "") -> str:
    if v is None:
        return "-"
    return f"{v:.4g}{(' ' + unit) if unit else ''}"


def cmd_analyze(args, command: str = "analyze") -> int:
    from .analysis import analyze
    from .problem import load_problem
    from .report.html import analysis_report
    from .report.result import analysis_result, write_result
    from .report.vtu import write_analysis_vtu

    con = Console(args.quiet)
    t_start = time.perf_counter()
    problem = load_problem(args.problem)
    if problem.optimize is not None and command == "run":
        return cmd_optimize(args, problem, con, t_start)
    con.step(f"problem {problem.path.name}: {problem.kind}, mesh {problem.mesh_path.name}")
    analysis = analyze(problem, progress=con.step)
    out = _out_dir(args, problem.name)
    con.step(f"writing {out}/")
    t0 = time.perf_counter()
    write_analysis_vtu(out / "analysis.vtu", analysis)
    write_surface_ply(out / "part.ply", analysis)
    analysis.timings["write"] = time.perf_counter() - t0
    outputs = {"vtu": "analysis.vtu", "ply": "part.ply", "report": "report.html"}
    analysis.timings["total"] = time.perf_counter() - t_start
    result = analysis_result(command, problem.path, analysis, outputs)
    con.step("rendering the report")
    analysis_report(out / "report.html", problem, analysis, result)
    write_result(out / "result.json", result)
    m = result["metrics"]
    con.out(f"  model      {result['model']['kind']}, {result['model']['vertices']} nodes, "
            f"{result['model']['elements']} elements, {result['model']['dofs']} DOFs")
    con.out(f"  solver     {result['solver']['name']} (relative residual {result['solver']['relative_residual']:.1e})")
    con.out(f"  compliance {_fmt(m['compliance'], 'J')}   max displacement {_fmt(m['max_displacement'], 'm')}")
    con.out(f"  max von Mises {_fmt(m['max_von_mises'], 'Pa')}   safety factor {_fmt(m['safety_factor'])}")
    con.out(f"  volume {_fmt(m['volume'], 'm^3')}   mass {_fmt(m['mass'], 'kg')}")
    for name, p in result["probes"].items():
        d = p["displacement"]
        con.out(f"  probe {name}: displacement [{d[0]:.4g}, {d[1]:.4g}, {d[2]:.4g}] m")
    con.out(f"  outputs    {out}/: result.json, analysis.vtu (ParaView), report.html, part.ply")
    if args.json:
        print(json.dumps(result, indent=2))
    return 0


def write_surface_ply(path: Path, analysis) -> None:
    """The analysed surface (a shell's mid-surface, a solid's boundary) with von Mises stress as
    vertex colours and the vertex fields as PLY properties (SI units)."""
    from .report.ply import write_part_ply

    m = analysis.model
    pf = analysis.fields["point"]
    fields = {"von_mises": analysis.vertex_von_mises,
              "displacement_magnitude": np.linalg.norm(pf["displacement"], axis=1)}
    if "thickness" in pf:
        fields["thickness"] = pf["thickness"]
    n = int(m.surface.max()) + 1
    write_part_ply(path, m.points[:n], m.surface, {k: v[:n] for k, v in fields.items()}, "von_mises")


def _print_metrics(con: Console, label: str, m: dict) -> None:
    con.out(f"  {label:10s} compliance {_fmt(m['compliance'], 'J')}, max displacement "
            f"{_fmt(m['max_displacement'], 'm')}, max von Mises {_fmt(m['max_von_mises'], 'Pa')}, "
            f"volume {_fmt(m['volume'], 'm^3')}")


def cmd_verify(args) -> int:
    from .analysis import build_model
    from .geometry.mesh_io import read_mesh
    from .geometry.repair import repair_mesh
    from .problem import load_problem
    from .report.result import analysis_result, json_safe, write_result
    from .report.vtu import write_analysis_vtu
    from .verify import baseline_entry, uniform_shell_thickness, verify_mesh, verify_uniform_shell

    con = Console(args.quiet)
    t_start = time.perf_counter()
    problem = load_problem(args.problem)
    if args.baseline and problem.kind != "shell":
        raise InputError(f"{problem.path.name}: --baseline uniform-shell needs a shell problem (geometry.kind = \"shell\")")
    if not Path(args.mesh).is_file():
        raise InputError(f"mesh file '{args.mesh}' not found (give the part's closed mesh: STL OBJ PLY OFF 3MF)")
    mesh = read_mesh(args.mesh)
    name = Path(args.mesh).name
    if mesh.faces is None or len(mesh.faces) == 0:
        raise InputError(f"{name}: verify needs a closed triangle mesh of the part, got no surface triangles")
    shell = build_model(problem) if problem.kind == "shell" else None  # the problem's mid-surface
    try:
        V, F, _ = repair_mesh(mesh.vertices, mesh.faces, kind="solid", split_non_manifold=False, fill=False)
        con.step(f"verifying {name} ({len(F)} triangles) under {problem.path.name}")
        ver = verify_mesh(problem, V, F, refine=args.refine, convergence=args.convergence, progress=con.step,
                          shell_model=shell)
    except InputError as e:
        if str(e).startswith(name):
            raise
        raise InputError(f"{name}: {e}") from None
    out = _out_dir(args, problem.name)
    write_analysis_vtu(out / "verification.vtu", ver.analysis)
    ver.analysis.timings["total"] = time.perf_counter() - t_start
    result = analysis_result("verify", problem.path, ver.analysis, {"vtu": "verification.vtu"})
    result["verification"] = json_safe({"metrics": result["metrics"], "mesh": ver.mesh,
                                         "convergence": ver.convergence, "order": 2})
    _print_metrics(con, "solid", result["metrics"])
    if ver.convergence:
        c = ver.convergence
        con.out(f"  one refinement finer ({c['tetrahedra']} tets): compliance changes "
                f"{100 * c['compliance_change']:.2f}%, max von Mises {100 * c['max_von_mises_change']:.2f}%")
    if args.baseline:
        t_b = uniform_shell_thickness(ver.metrics["volume"], shell)
        con.step(f"baseline: uniform shell of the same volume, t = {t_b:.4g} m")
        base = verify_uniform_shell(problem, t_b / problem.length_to_si, shell, progress=con.step)
        result["baseline"] = json_safe(baseline_entry("uniform-shell", t_b, base, ver))
        _print_metrics(con, "baseline", result["baseline"]["metrics"])
        con.out(f"  compliance ratio baseline/part {result['baseline']['compliance_ratio']:.3f}, "
                f"max stress ratio {result['baseline']['max_stress_ratio']:.3f}")
    write_result(out / "result.json", result)
    con.out(f"  outputs    {out / 'result.json'}, {out / 'verification.vtu'}")
    if args.json:
        print(json.dumps(result, indent=2))
    return 0


def cmd_run(args) -> int:
    return cmd_analyze(args, command="run")


def _verify_wanted(problem, args) -> bool:
    """The method's ``verify`` option (true without ``[optimize]``), unless ``--no-verify``."""
    return (problem.options is None or problem.options.verify) and not getattr(args, "no_verify", False)


def cmd_optimize(args, problem, con: Console, t_start: float) -> int:
    """``run`` with ``[optimize]``: optimize, export, verify the part, build the baseline, report."""
    method = problem.options.method
    if method == "reinforce":
        return cmd_reinforce(args, problem, con, t_start)
    if method == "truss":
        return cmd_truss(args, problem, con, t_start)
    if method == "engrave":
        return cmd_engrave(args, problem, con, t_start)
    if method != "thickness":
        raise InputError(f"{problem.path.name}: optimize.method: unknown method '{method}' (available: thickness, "
                         "reinforce, engrave, truss); remove [optimize] to analyse only")
    from .methods.thickness.pipeline import CHECKPOINT_NAME, InfeasibleDesign, optimize

    out = _out_dir(args, problem.name)
    out.mkdir(parents=True, exist_ok=True)
    checkpoint = out / CHECKPOINT_NAME
    con.step(f"problem {problem.path.name}: thickness optimization of {problem.mesh_path.name}")
    try:
        res = optimize(problem, progress=con.step, checkpoint=checkpoint, resume=getattr(args, "resume", False))
    except InfeasibleDesign as e:
        _write_thickness_outputs(args, problem, e.result, out, con, t_start, verify=False, error=str(e))
        raise
    _write_thickness_outputs(args, problem, res, out, con, t_start,
                             verify=_verify_wanted(problem, args))
    if checkpoint.exists():
        checkpoint.unlink()
    return 0


def _write_thickness_outputs(args, problem, res, out: Path, con: Console, t_start: float, verify: bool,
                             error: str | None = None) -> dict:
    """thickened.stl, thickness.vtu, part.ply, (verification.vtu), result.json and report.html."""
    from .geometry.mesh_io import write_mesh
    from .report.html import analysis_report
    from .report.ply import write_part_ply
    from .report.result import METRIC_KEYS, analysis_result, json_safe, write_result
    from .report.vtu import write_analysis_vtu
    from .verify import (baseline_entry, extruded_sheets, uniform_shell_thickness, verify_extruded,
                         verify_uniform_shell)

    final = res.final
    write_mesh(out / "thickened.stl", res.solid_vertices, res.solid_faces)
    write_analysis_vtu(out / "thickness.vtu", final)
    # the printed part, coloured by the shell model's stress, with thickness per vertex
    n = len(res.t_vertex)
    src = np.r_[np.arange(n), np.arange(n), np.zeros(len(res.solid_vertices) - 2 * n, dtype=int)]
    pf = final.fields["point"]
    write_part_ply(out / "part.ply", res.solid_vertices * problem.length_to_si, res.solid_faces,
                   {"von_mises": pf["von_mises"][src], "thickness": res.t_vertex[src]}, "von_mises")
    outputs = {"mesh": "thickened.stl", "vtu": "thickness.vtu", "ply": "part.ply", "report": "report.html"}
    ver = None
    if verify:
        con.step("verifying the thickened part (P2 solid)")
        top, bottom = extruded_sheets(res.solid_vertices, res.extrusion, len(res.t_vertex))
        ver = verify_extruded(problem, res.model.elements, top, bottom, shell_model=res.model, progress=con.step)
        write_analysis_vtu(out / "verification.vtu", ver.analysis)
        outputs["verification_vtu"] = "verification.vtu"
    final.timings.update({f"method_{k}": v for k, v in res.timings.items()})
    final.timings["total"] = time.perf_counter() - t_start
    result = analysis_result("run", problem.path, final, outputs)
    result["initial"] = json_safe({k: res.initial.metrics[k] for k in METRIC_KEYS})
    result["final"] = json_safe({k: final.metrics[k] for k in METRIC_KEYS})
    result["history"] = json_safe(res.history)
    result["method"] = json_safe(dict(res.method, name="thickness"))
    if res.notes:
        result["notes"] = list(dict.fromkeys(result.get("notes", []) + res.notes))
    if error:
        result["error"] = error
    if ver is not None:
        vm = ver.metrics
        result["verification"] = json_safe({"metrics": vm, "mesh": ver.mesh, "order": 2,
                                             "shell_prediction_max_von_mises": final.metrics["max_von_mises"],
                                             "solid_over_shell_max_von_mises":
                                                 vm["max_von_mises"] / final.metrics["max_von_mises"]})
        t_b = uniform_shell_thickness(vm["volume"], res.model)
        con.step(f"baseline: uniform shell of the same volume, t = {t_b * 1e3:.4g} mm")
        base = verify_uniform_shell(problem, t_b / problem.length_to_si, res.model, progress=con.step)
        result["baseline"] = json_safe(baseline_entry("uniform-shell", t_b, base, ver))
    result["timings"]["total"] = time.perf_counter() - t_start
    con.step("rendering the report")
    analysis_report(out / "report.html", problem, final, result, history=res.history)
    write_result(out / "result.json", result)
    m0, m1, me = result["initial"], result["final"], result["method"]
    con.out(f"  thickness  {me['patches']} patches + {me['transitional_vertices']} own-thickness vertices, "
            f"{me['iterations']} iterations ({me['status']})")
    con.out(f"  volume     {_fmt(m0['volume'], 'm^3')} initial -> {_fmt(m1['volume'], 'm^3')} "
            f"({100 * me['volume_saved_fraction']:.1f}% saved)")
    con.out(f"  max von Mises {_fmt(m1['max_von_mises'], 'Pa')} (shell), limit {_fmt(me['max_stress_limit'], 'Pa')}")
    if ver is not None:
        con.out(f"  verified   solid max von Mises {_fmt(ver.metrics['max_von_mises'], 'Pa')}, compliance "
                f"{_fmt(ver.metrics['compliance'], 'J')}; uniform shell of the same volume: compliance ratio "
                f"{result['baseline']['compliance_ratio']:.3f}, max stress ratio {result['baseline']['max_stress_ratio']:.3f}")
    con.out(f"  outputs    {out}/: thickened.stl, thickness.vtu, part.ply, report.html, result.json")
    if args.json:
        print(json.dumps(result, indent=2))
    return result


def cmd_reinforce(args, problem, con: "Console", t_start: float) -> int:
    """``run`` on a reinforce problem: field, layout, cell optimization, inflation, verification
    of the printed part (height-field P2 check) and the uniform shell of the same volume."""
    from .methods.reinforce.inflate import sampling_reach
    from .methods.reinforce.outputs import run_result, write_run_files, write_run_report
    from .methods.reinforce.pipeline import optimize
    from .report.result import write_result
    from .verify import baseline_entry, uniform_shell_thickness, verify_height_field, verify_uniform_shell_sampled

    out = _out_dir(args, problem.name)
    con.step(f"problem {problem.path.name}: reinforce (paper 001) of {problem.mesh_path.name}")
    res = optimize(problem, progress=con.step)
    outputs = write_run_files(out, problem, res)
    timings = {f"method_{k}": v for k, v in res.timings.items()}
    verify = bool(res.layout.options.verify) and not getattr(args, "no_verify", False)
    ver = baseline = None
    if verify:
        con.step("verifying the printed part (P2 solid over the mid-surface)")
        t0 = time.perf_counter()
        h_max = (res.method["max_height"] + res.method["shell_thickness"]) / problem.length_to_si
        T = res.cell_mesh.triangles[res.active]
        widths = res.cells.widths[res.cells.widths > 0] / problem.length_to_si
        feature = float(np.percentile(widths, 10)) if widths.size else h_max
        surface = (res.layout.mesh_vertices, res.layout.mesh_faces)
        # 0.6 h alone missed the inner faces of ribs on chords of a 25 mm elbow with 10 mm cells:
        # 6.7% of the sampled part read as holes, its compliance 1.9x too high
        reach = sampling_reach(res.cell_mesh.vertices, T, *surface, h_max)
        ver = verify_height_field(problem, res.inflation.vertices, res.inflation.faces, res.cell_mesh.vertices,
                                  T, reach, feature, shell_model=res.layout.model, progress=con.step,
                                  surface=surface)
        t_b = uniform_shell_thickness(ver.metrics["volume"], res.layout.model)
        con.step(f"baseline: uniform shell of the same volume, t = {t_b * 1e3:.4g} mm")
        # on the part's own sampling mesh: the same vertices are held and loaded (box selectors pick
        # more vertices on finer meshes)
        base = verify_uniform_shell_sampled(problem, t_b / problem.length_to_si, res.layout.model, ver,
                                            progress=con.step)
        baseline = baseline_entry("uniform-shell", t_b, base, ver)
        timings["verify"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start
    result = run_result(problem, res, outputs, timings, ver, baseline)
    con.step("rendering the report")
    write_run_report(out / "report.html", problem, res, result)
    write_result(out / "result.json", result)
    me = result["method"]
    con.out(f"  cells      {me['layout']['cells']} cells, {me['sub_cells']} sub-cells, {me['iterations']} iterations "
            f"+ {me['repair_iterations']} repair ({me['status']})")
    con.out(f"  volume     blocks {_fmt(me['volume_blocks'], 'm^3')} (convex model {_fmt(me['volume_convex'], 'm^3')}), "
            f"printed part {_fmt(me['volume_printed'], 'm^3')}; Michell bound {_fmt(me['michell_volume'], 'm^3')}")
    con.out(f"  stress     largest block {me['max_stress_ratio']:.3f} x the limit {_fmt(me['stress_limit'], 'Pa')} (beam model)")
    if ver is not None:
        con.out(f"  verified   compliance {_fmt(ver.metrics['compliance'], 'J')}, max von Mises "
                f"{_fmt(ver.metrics['max_von_mises'], 'Pa')}; uniform shell of the same volume: c_eq/c = "
                f"{baseline['compliance_ratio']:.3f}, stress ratio {baseline['max_stress_ratio']:.3f}")
    con.out(f"  outputs    {out}/: reinforced.stl, cells.vtu, report.html, result.json")
    if args.json:
        print(json.dumps(result, indent=2))
    return 0


def cmd_truss(args, problem, con: "Console", t_start: float) -> int:
    """``run`` on a truss problem: stress, frames, parametrization, extraction, sizing, tubes; the
    frame model checks every truss and the axis-aligned lattice of the same volume is its baseline."""
    from .methods.truss.outputs import write_truss_outputs
    from .methods.truss.pipeline import optimize

    out = _out_dir(args, problem.name)
    con.step(f"problem {problem.path.name}: truss (paper 004) of {problem.mesh_path.name}")
    res = optimize(problem, progress=con.step)
    ver = base_ver = None
    if res.options.verify and not getattr(args, "no_verify", False):
        from .verify import verify_truss_result

        ver, base_ver = verify_truss_result(problem, res, progress=con.step)
    result = write_truss_outputs(out, problem, res, ver, base_ver)
    me = result["method"]
    counts = me.get("counts", {})
    con.out(f"  truss      {counts.get('nodes')} nodes, {counts.get('members')} members, {me.get('sizing')} sizing")
    if "axis_baseline" in me:
        con.out(f"  baseline   axis-aligned lattice of the same volume: compliance ratio "
                f"{me['axis_baseline']['compliance_ratio']:.3f} (frame model)")
    if ver is not None:
        v = result["verification"]
        con.out(f"  verified   compliance {_fmt(v['metrics']['compliance'], 'J')} (P2 solid, "
                f"{v['solid_over_frame_compliance']:.3f} x the frame model's), max von Mises "
                f"{_fmt(v['metrics']['max_von_mises'], 'Pa')}")
    if base_ver is not None:
        con.out(f"  baseline   axis-aligned lattice, P2 solid: compliance ratio "
                f"{result['baseline']['verified']['compliance_ratio']:.3f}")
    con.out(f"  outputs    {out}/: truss.stl, truss.vtu, report.html, result.json")
    if args.json:
        print(json.dumps(result, indent=2))
    return 0


def cmd_engrave(args, problem, con: "Console", t_start: float) -> int:
    """``run`` on an engrave problem: the super-element optimization, the engraved solid, and (unless
    --no-verify) the P2 solid check of the engraved part and of the un-engraved shell (e / e0)."""
    from .methods.engrave.outputs import write_engrave_outputs
    from .methods.engrave.pipeline import optimize
    from .verify import baseline_entry, uniform_shell_thickness, verify_height_field, verify_uniform_shell_sampled

    out = _out_dir(args, problem.name)
    con.step(f"problem {problem.path.name}: engrave (paper 000) of {problem.mesh_path.name}")
    res = optimize(problem, progress=con.step)
    extra = None
    verify = _verify_wanted(problem, args)
    if verify:
        t0 = time.perf_counter()
        con.step("verifying the engraved part (P2 solid over the mid-surface)")
        model = res.model
        V, F = model.domain.V, model.elements
        t = float(problem.thickness)
        min_feature = float(res.method.get("min_feature") or 0.1 * t)     # mesh units
        ver = verify_height_field(problem, res.solid_vertices, res.solid_faces, V, F, 0.75 * t, min_feature,
                                  shell_model=model, progress=con.step)
        con.step("verifying the un-engraved shell (e0)")
        try:
            full = verify_uniform_shell_sampled(problem, t, model, ver, progress=con.step)
        except InputError as e:                 # e.g. the shell self-intersects when extruded at t
            # the un-engraved shell as the part was made: marching cubes of phi_shell, where the
            # walls that would cross merge as they do in the engraved part
            Vf, Ff, _ = res.shell_solid()
            full = verify_height_field(problem, Vf, Ff, V, F, 0.75 * t, min_feature, shell_model=model,
                                       progress=con.step, sampling=ver.sampling)
            res.notes.append(f"the un-engraved shell's extrusion failed ({e}); e0 was checked on the marching-cubes "
                             "solid of phi_shell instead, made as the engraved part is")
        # the same-weight alternative: a uniform wall thinned to the engraved part's volume
        t_same = uniform_shell_thickness(res.method["solid"]["volume"], model) / problem.length_to_si
        con.step(f"verifying the uniform shell of the same weight (t = {t_same:.3g} {problem.units})")
        try:
            same = verify_uniform_shell_sampled(problem, t_same, model, ver, progress=con.step)
        except InputError as e:
            res.notes.append(f"the same-weight uniform shell could not be checked ({e})")
            same = None
    if verify and full is not None:
        e = ver.metrics["compliance"] / full.metrics["compliance"]
        extra = {"verification": {"metrics": dict(ver.metrics), "mesh": ver.mesh, "order": 2,
                                  "e_over_e0": e, "time_s": time.perf_counter() - t0},
                 "baseline": baseline_entry("full-shell", None, full, ver)}
        if ver.notes:
            res.notes.extend(ver.notes)
        if same is not None:
            # a ratio above 1: the engraved part is stiffer than thinning the whole wall to its weight
            res.method["same_weight_uniform"] = baseline_entry("uniform-shell", t_same * problem.length_to_si, same, ver)
    result = write_engrave_outputs(out, problem, res, verification=extra)
    me = result["method"]
    con.out(f"  engrave    pattern {me.get('pattern')}, {me.get('cells')} cells, predicted e/e0 "
            f"{me.get('e_over_e0', float('nan')):.3f}")
    if extra:
        con.out(f"  verified   e/e0 = {extra['verification']['e_over_e0']:.3f} (engraved / un-engraved shell, P2 solids)")
        sw = me.get("same_weight_uniform")
        if sw:
            con.out(f"  baseline   uniform wall of the same weight ({sw['thickness'] / problem.length_to_si:.3g} "
                    f"{problem.units}): "
                    f"{sw['compliance_ratio']:.3f}x the engraved part's compliance")
    con.out(f"  outputs    {out}/: engraved.stl, engrave-grid.vtu, report.html, result.json")
    if args.json:
        print(json.dumps(result, indent=2))
    return 0


def cmd_field(args) -> int:
    """``field``: the weight-optimal strain field, its cross field and the quad-dominant layout."""
    from .methods.reinforce.field_layout import field_and_layout
    from .methods.reinforce.outputs import write_field_outputs
    from .problem import load_problem

    con = Console(args.quiet)
    t_start = time.perf_counter()
    problem = load_problem(args.problem)
    con.step(f"problem {problem.path.name}: field and cell layout of {problem.mesh_path.name}")
    fl = field_and_layout(problem, progress=con.step)
    out = _out_dir(args, problem.name)
    result = write_field_outputs(out, problem, fl, t_start, progress=con.step)
    me, st = result["method"], result["method"]["layout"]
    z = me["zones"]
    con.out(f"  field      {me['field']}: Michell volume {_fmt(me['michell_volume'], 'm^3')} at "
            f"{_fmt(me['stress_limit'], 'Pa')} (Clarabel {me['michell_solver']['iterations']} iterations, "
            f"{me['michell_solver']['solve_time_s']:.1f} s)")
    con.out(f"  zones      two families {z['1']}, undefined {z['2']}, one family {z['3']}, no beams {z['4']} "
            f"triangles; {len(me['singularities'])} singular vertices")
    con.out(f"  layout     {st['cells']} cells, {100 * st['quad_fraction']:.1f}% quads, mean deviation "
            f"{st['mean_alignment_deg']:.2f} deg, median edge {st['median_edge_over_H']:.3f} H, "
            f"{st['t_junctions']} T-junctions, area error {st['area_error']:.1e}")
    con.out(f"  outputs    {out}/: field.vtu, layout.obj, layout.vtu, report.html, result.json")
    if args.json:
        print(json.dumps(result, indent=2))
    return 0


def list_examples() -> list[str]:
    return sorted(p.stem for p in EXAMPLES_DIR.glob("*.toml"))


def copy_example(name: str, dest: Path) -> Path:
    """Copy the example problem ``name`` and the mesh it names into ``dest``; returns the TOML path."""
    from .problem import tomllib

    src = EXAMPLES_DIR / f"{name}.toml"
    if not src.is_file():
        raise InputError(f"no example named {name!r}; examples: {', '.join(list_examples())}")
    dest.mkdir(parents=True, exist_ok=True)
    with open(src, "rb") as fh:
        mesh = tomllib.load(fh)["geometry"]["mesh"]
    mesh_path = (EXAMPLES_DIR / mesh).resolve()
    if mesh_path.parent == EXAMPLES_DIR.resolve():
        shutil.copy2(src, dest / src.name)
        shutil.copy2(mesh_path, dest / mesh)
    else:  # a shared test mesh outside the package (e.g. the Stanford bunny): point at it
        if not mesh_path.is_file():
            raise InputError(f"example {name!r} reads the shared mesh {mesh_path}, which is not here; "
                             "it needs the project's ../shared/meshes folder")
        text = src.read_text().replace(f'mesh = "{mesh}"', f'mesh = "{mesh_path.as_posix()}"')
        (dest / src.name).write_text(text)
    return dest / src.name


def cmd_examples(args) -> int:
    if not args.name:
        for name in list_examples():
            with open(EXAMPLES_DIR / f"{name}.toml", "rb") as fh:
                first = fh.readline().decode().lstrip("# ").strip()
            print(f"{name:24s} {first}")
        print("\ncopy one with: stressform examples NAME [DIR]")
        return 0
    path = copy_example(args.name, Path(args.dir or "."))
    from .problem import tomllib

    with open(path, "rb") as fh:
        method = (tomllib.load(fh).get("optimize") or {}).get("method")
    command = "field" if method == "reinforce" else "run"   # reinforce: step 1 only in this version
    print(f"copied {path} (run it with: stressform {command} {path})")
    return 0


#: ``stressform demo``: (output folder, example, what it shows), the analysis benchmark first, then
#: one small case per method.
DEMO_CASES = (
    ("bracelet", "bracelet", "method thickness on the bracelet of paper 003 (ABS, 31.5 MPa)"),
    ("shelf", "shelf-small", "method reinforce (paper 001): ribs on a small shelf, verified against the uniform "
                             "plate of the same weight"),
    ("plate", "engrave-plate", "method engrave (paper 000): 8 holes in a cantilever plate at 80 % of its volume, "
                               "verified against the un-engraved plate"),
    ("truss", "truss-bar-bending", "method truss (paper 004): a stress-aligned truss in a clamped bar, against the "
                                   "axis-aligned lattice of the same volume"),
)


def cmd_demo(args) -> int:
    """The embedded examples: the Scordelis-Lo roof (analysis) and, per method, one small case."""
    base = Path(args.out) if args.out else Path("out") / "demo"
    con = Console(args.quiet)
    total = 1 + len(DEMO_CASES)
    out = base / "scordelis-lo"
    problem = copy_example(DEMO_EXAMPLE, out / "problem")
    args.problem, args.out = str(problem), str(out)
    con.out(f"stressform demo 1/{total}: the Scordelis-Lo roof (MacNeal & Harder 1985 shell benchmark)")
    rc = cmd_analyze(args, command="run")
    with open(out / "result.json") as fh:
        result = json.load(fh)
    w = result["probes"]["free-edge-mid"]["displacement"][2]
    con.out(f"  free-edge midpoint deflection {abs(w):.4f} (reference 0.3024, ratio {abs(w) / 0.3024:.3f})")
    for k, (folder, example, what) in enumerate(DEMO_CASES, start=2):
        if rc:
            return rc
        out = base / folder
        args.problem, args.out = str(copy_example(example, out / "problem")), str(out)
        con.out(f"stressform demo {k}/{total}: {what}")
        rc = cmd_analyze(args, command="run")
    folders = ", ".join(f"{f}/" for f, _, _ in DEMO_CASES)
    print(f"demo outputs are in {base.resolve()}/: scordelis-lo/, {folders}, each with report.html (open it in a "
          "browser), result.json, VTU files (ParaView) and PLY/STL/OBJ meshes")
    return rc


def build_parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-o", "--out", help="output folder (default: out/<problem-name>/)")
    common.add_argument("--quiet", action="store_true", help="print nothing but errors")
    common.add_argument("--json", action="store_true", help="print result.json on stdout")
    p = argparse.ArgumentParser(prog="stressform", description="Lighter printable parts that still carry the load.")
    p.add_argument("--version", action="version", version=f"stressform {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    a = sub.add_parser("run", parents=[common], help="analyse (and, with [optimize], optimize) a problem")
    a.add_argument("problem", help="problem file (TOML)")
    a.add_argument("--resume", action="store_true",
                   help="continue an interrupted optimization from the checkpoint in the output folder")
    a.add_argument("--no-verify", action="store_true",
                   help="skip the solid check and the baseline after optimizing (faster; result.json has no "
                        "\"verification\" then)")
    a.set_defaults(func=cmd_run)
    a = sub.add_parser("analyze", parents=[common], help="static analysis of a problem")
    a.add_argument("problem", help="problem file (TOML)")
    a.set_defaults(func=cmd_analyze)
    a = sub.add_parser("verify", parents=[common], help="independent P2 solid check of a part's closed mesh")
    a.add_argument("problem", help="problem file (TOML) whose supports and loads apply")
    a.add_argument("mesh", help="closed triangle mesh of the part, in the problem's units (geometry.scale is not applied)")
    a.add_argument("--refine", type=int, default=0, metavar="N", help="refine the check mesh N times")
    a.add_argument("--convergence", action="store_true", help="also solve one refinement finer and report the change")
    a.add_argument("--baseline", choices=["uniform-shell"], help="also check a same-volume baseline")
    a.set_defaults(func=cmd_verify)
    a = sub.add_parser("field", parents=[common],
                       help="weight-optimal strain field and field-aligned cell layout of a shell (reinforce, step 1)")
    a.add_argument("problem", help="problem file (TOML); [optimize] with method = \"reinforce\" sets cell_size, field")
    a.set_defaults(func=cmd_field)
    a = sub.add_parser("demo", parents=[common], help="run an embedded example")
    a.set_defaults(func=cmd_demo)
    a = sub.add_parser("examples", help="list the shipped problems, or copy one")
    a.add_argument("name", nargs="?", help="example to copy")
    a.add_argument("dir", nargs="?", help="destination folder (default: here)")
    a.set_defaults(func=cmd_examples)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s: %(message)s")
    try:
        return args.func(args)
    except StressformError as e:
        print(f"error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # a bug: one line, the traceback only on request
        if os.environ.get("STRESSFORM_DEBUG"):
            raise
        print(f"error: internal error ({type(e).__name__}: {e}); this is a bug, please report it "
              "(set STRESSFORM_DEBUG=1 for the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
