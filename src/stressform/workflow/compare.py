"""``stressform compare``: every method that applies to a problem, on the same supports, loads,
material and stress limit, each part checked by the same P2 solid analysis, then ranked.

Shells: ``thickness``, ``reinforce``, ``engrave`` and the uniform shell; solids: ``truss`` and its
axis-aligned lattice of the same volume. Each method runs through :func:`stressform.workflow.run`
into its own folder; ``compare.json`` and ``compare.html`` sit beside them (docs/compare.md).

Fairness (issue 21): every entry reports its *verified* mass, compliance and largest von Mises
stress against the one limit, its compliance ratio against the same-weight reference of *its own*
weight (shells: the uniform shell; solids: the axis-aligned lattice), stiffness per weight and time.
A method with a volume budget (engrave) gets the volume of the lightest passing stress-constrained
design unless the problem sets its budget.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from ..errors import InputError, StressformError
from ..files import write_text_atomic
from ..methods.options import stress_limit
from ..options import parse_optimize
from ..verdict import judged_stress, stress_passes
from ..units import fmt_energy, fmt_length, fmt_mass, fmt_stress
from .base import quiet, write_part

#: The methods and references ``compare`` knows, by the geometry kind they apply to.
SHELL_ENTRIES = ("thickness", "reinforce", "engrave", "uniform")
SOLID_ENTRIES = ("truss", "lattice")
#: The same-weight references (each its own baseline: compliance ratio 1); a method tied with its
#: reference ranks before it.
REFERENCES = ("uniform", "lattice")
#: The stress-constrained shell methods whose lightest passing design sets engrave's budget.
STRESS_METHODS = ("thickness", "reinforce")

RANKING_RULE = (
    "Parts whose verdict passes (verified regular von Mises maximum <= the stress limit, within 2%) come first, then parts "
    "that fail it; within each group parts are ordered by compliance_ratio, the compliance of the "
    "same-weight reference of the part's own weight (shells: the uniform shell; solids: the axis-"
    "aligned lattice of the same volume) over the part's verified compliance (higher: stiffer for its "
    "weight; equal to 6 digits is a tie), ties by lighter verified mass, then a method before the "
    "reference it equals. Parts that were not checked, or could not run, are listed with rank null "
    "and the reason.")


@dataclasses.dataclass
class CompareResult:
    """What :func:`compare` returns: ``compare.json`` as a dict and the folder it was written to.
    ``entries`` one dict per method (rank order, then unranked); ``ranked`` the ranked ones;
    ``to_json()`` the text of compare.json."""

    result: dict
    out: Path

    @property
    def entries(self) -> list[dict]:
        return self.result["entries"]

    @property
    def ranked(self) -> list[dict]:
        return [e for e in self.entries if e["rank"] is not None]

    def to_json(self) -> str:
        return json.dumps(self.result, indent=2)


def default_out(problem) -> Path:
    """The default folder of a comparison: ``out/<problem-name>-compare/``."""
    return Path("out") / f"{problem.name}-compare"


def applicable(problem) -> tuple[str, ...]:
    """The entries ``compare`` runs by default for ``problem``'s geometry kind."""
    return SHELL_ENTRIES if problem.kind == "shell" else SOLID_ENTRIES


def _parse_methods(problem, methods) -> list[str]:
    known = SHELL_ENTRIES + SOLID_ENTRIES
    if methods is None:
        return list(applicable(problem))
    if isinstance(methods, str):
        methods = [m.strip() for m in methods.split(",") if m.strip()]
    bad = [m for m in methods if m not in known]
    if bad or not methods:
        raise InputError(f"--methods: unknown method {bad[0] if bad else ''!r} (known: {', '.join(known)})")
    # a reference needs its method: the lattice is the truss's baseline
    if "lattice" in methods and "truss" not in methods:
        methods = ["truss", *methods]
    return list(dict.fromkeys(methods))


def shared_limit(problem) -> float:
    """The one von Mises limit (Pa) every part is judged by: the problem's ``optimize.max_stress``,
    else ``material.yield_strength / optimize.safety_factor`` (default 1)."""
    return stress_limit(problem, getattr(problem.options, "max_stress", None),
                        getattr(problem.options, "safety_factor", 1.0))


def method_problem(problem, method: str, limit: float, extra: dict | None = None):
    """``problem`` with the ``[optimize]`` table of ``method``: the problem's own table when it names
    that method, otherwise the method's defaults; stress-limited methods get ``limit`` unless their
    table sets one; the solid check is always on."""
    own = problem.optimize or {}
    raw = dict(own) if own.get("method") == method else {"method": method}
    if method in ("thickness", "reinforce", "truss") and "max_stress" not in raw and "safety_factor" not in raw:
        raw["max_stress"] = limit
    raw.pop("verify", None)
    raw.update(extra or {})
    return dataclasses.replace(problem, optimize=raw, options=parse_optimize(raw, problem.path.name))


def _verdict(metrics: dict | None, limit: float, checked: bool) -> str:
    """The stress verdict of a compared part (``stressform.verdict``'s rule: the regular maximum
    where the check has one, within STRESS_TOLERANCE of the shared limit)."""
    stress, _ = judged_stress(metrics)
    if not checked or stress is None:
        return "unverified"
    return "pass" if stress_passes(stress, limit) else "fail"


def _entry(method: str, metrics: dict | None, ratio: float | None, limit: float, checked: bool,
           seconds: float, outputs: dict, reason: str | None) -> dict:
    m = {k: metrics.get(k) for k in ("mass", "volume", "compliance", "max_von_mises", "max_von_mises_regular",
                                     "max_displacement", "safety_factor")} if metrics else None
    spw = None
    if m and m.get("compliance") and m.get("mass"):
        spw = 1.0 / (m["compliance"] * m["mass"])
    stress = judged_stress(m)[0] if m else None
    return {"method": method, "rank": None,
            "verdict": _verdict(m, limit, checked) if m else "not run",
            "metrics": m, "stress_limit": limit,
            "stress_ratio": stress / limit if stress else None,
            "compliance_ratio": ratio, "stiffness_per_weight": spw, "time_s": seconds,
            "outputs": outputs, "reason": reason}


def _outputs(run, folder: str) -> dict:
    outs = {k: f"{folder}/{v}" for k, v in run.result.get("outputs", {}).items() if isinstance(v, str)}
    outs["result"] = f"{folder}/result.json"
    return outs


def _own_weight_ratio(result: dict) -> tuple[float | None, str | None]:
    """The part's compliance ratio against the uniform shell of its own weight (P2), from its
    result.json: the method's ``baseline`` when that is the same-volume uniform shell, else
    engrave's ``method.same_weight_uniform``."""
    base = result.get("baseline") or {}
    if base.get("kind") == "uniform-shell":
        return base.get("compliance_ratio"), None
    swu = (result.get("method") or {}).get("same_weight_uniform")
    if isinstance(swu, dict):
        return swu.get("compliance_ratio"), None
    return None, "no same-weight uniform shell was checked"


def _shell_entry(method: str, run, seconds: float, reason: str | None, limit: float, note: str | None = None):
    """(entry, the part's Verification or None) of a shell method's run (None: it did not run,
    ``reason`` says why); ``note`` is the entry's reason when the part was checked."""
    if run is None:
        return _entry(method, None, None, limit, False, seconds, {}, reason), None
    ver = run.result.get("verification")
    ratio, why = _own_weight_ratio(run.result)
    entry = _entry(method, ver["metrics"] if ver else run.metrics, ratio, limit, ver is not None, seconds,
                   _outputs(run, method), (note or why) if ver else "the part was not checked")
    # the ranking judges every entry by the same stress rule (the uniform shell and the lattice have no
    # run of their own); the method's own full verdict (displacement, one piece, ...) is kept beside it
    entry["run_verdict"] = (run.verdict or {}).get("status")
    return entry, (run.check.part if ver is not None and run.check else None)


def _run_method(problem, method: str, out: Path, limit: float, progress, extra=None):
    """Run one method through the workflow; (RunResult | None, seconds, reason)."""
    from . import run as run_workflow

    t0 = time.perf_counter()
    try:
        res = run_workflow(method_problem(problem, method, limit, extra), out / method, verify=True,
                           progress=lambda msg: progress(f"[{method}] {msg}"))
        return res, time.perf_counter() - t0, None
    except StressformError as e:
        return None, time.perf_counter() - t0, f"{type(e).__name__}: {e}"


def _full_shell_volume(problem, shell_model) -> float:
    """Volume (m^3) of the problem's shell at its own thickness."""
    from ..verification import uniform_shell_thickness

    return problem.thickness * problem.length_to_si / uniform_shell_thickness(1.0, shell_model)


def _engrave_budget(problem, runs: dict, shell_model) -> tuple[dict, str]:
    """engrave's ``volume_fraction``: the problem's own when it sets one, else the verified volume of
    the lightest passing stress-constrained design over the full shell's."""
    own = problem.optimize or {}
    if own.get("method") == "engrave" and "volume_fraction" in own:
        return {}, "volume budget set by the problem"
    full = _full_shell_volume(problem, shell_model)
    best = None
    for m in STRESS_METHODS:
        e = runs.get(m)
        if e and e["verdict"] == "pass" and (best is None or e["metrics"]["volume"] < best[1]):
            best = (m, e["metrics"]["volume"])
    if best is None:
        return {}, "no stress-constrained design passed its check: engrave keeps its default volume budget"
    fraction = best[1] / full
    if not 0.05 <= fraction < 1.0:
        return {}, (f"the lightest passing design ({best[0]}) is {fraction:.3g} of the full shell, outside "
                    "engrave's range: engrave keeps its default volume budget")
    return {"volume_fraction": float(fraction)}, (f"volume budget {fraction:.4g} of the full shell: the "
                                                   f"lightest passing stress-constrained design ({best[0]})")


def _uniform_entry(problem, out: Path, runs: dict, shell_model, limit: float, progress):
    """The uniform shell at the weight of the lightest passing stress-constrained design (else of
    the problem's own thickness), checked by the same P2 analysis."""
    from ..report.vtu import write_analysis_vtu
    from ..verification import uniform_shell_thickness, verify_uniform_shell

    t0 = time.perf_counter()
    target = [runs[m]["metrics"]["volume"] for m in STRESS_METHODS
              if runs.get(m) and runs[m]["verdict"] == "pass"]
    if target:
        t_si = uniform_shell_thickness(min(target), shell_model)
        why = "at the weight of the lightest passing stress-constrained design"
    else:
        t_si = problem.thickness * problem.length_to_si
        why = "at the problem's own thickness (no stress-constrained design passed)"
    progress(f"[uniform] uniform shell {why}: t = {fmt_length(t_si, problem.units)}")
    try:
        ver = verify_uniform_shell(problem, t_si / problem.length_to_si, shell_model,
                                   progress=lambda msg: progress(f"[uniform] {msg}"))
    except StressformError as e:
        return _entry("uniform", None, None, limit, False, time.perf_counter() - t0, {},
                      f"{type(e).__name__}: {e}"), None
    folder = out / "uniform"
    folder.mkdir(parents=True, exist_ok=True)
    model = ver.analysis.model
    part, _ = write_part(folder, "uniform-shell.stl", model.points / problem.length_to_si, model.surface, problem,
                         prefix="uniform/")
    write_analysis_vtu(folder / "verification.vtu", ver.analysis, problem.units)
    entry = _entry("uniform", ver.metrics, 1.0, limit, True, time.perf_counter() - t0,
                   {**part, "verification_vtu": "uniform/verification.vtu"},
                   f"uniform shell {why}, t = {fmt_length(t_si, problem.units)} (its own reference: compliance ratio 1)")
    entry["thickness"] = t_si
    return entry, ver


def _solid_entries(run, seconds: float, reason: str | None, limit: float, density: float) -> tuple[dict, dict, dict]:
    """The truss and its axis lattice from one truss run (the lattice is its baseline)."""
    if run is None:
        return (_entry("truss", None, None, limit, False, seconds, {}, reason),
                _entry("lattice", None, None, limit, False, 0.0, {}, "the truss did not run"), {})
    r = run.result
    base = r.get("baseline") or {}
    ver = r.get("verification")
    lat_ver = base.get("verified")
    checks = {}
    if ver is not None:
        truss = _entry("truss", ver["metrics"], lat_ver["compliance_ratio"] if lat_ver else None, limit, True,
                       seconds, _outputs(run, "truss"), None)
        checks["truss"] = run.check.part if run.check else None
    else:
        note = next((n for n in r.get("notes", []) if "P2 check" in n), "the truss was not checked")
        truss = _entry("truss", r["final"], base.get("compliance_ratio"), limit, False, seconds,
                       _outputs(run, "truss"), f"frame-model figures, unverified: {note}")
    if lat_ver is not None:
        lattice = _entry("lattice", lat_ver["metrics"], 1.0, limit, True, 0.0, {"result": "truss/result.json"},
                         "the truss run's baseline (result.json baseline.verified); its own reference")
        checks["lattice"] = run.check.extra.get("axis_lattice") if run.check else None
    elif base:
        frame = dict(base.get("metrics") or {})
        if frame.get("volume") is not None:
            frame.setdefault("mass", frame["volume"] * density)
        lattice = _entry("lattice", frame, 1.0, limit, False, 0.0, {"result": "truss/result.json"},
                         "frame-model figures of the truss run's baseline, unverified")
    else:
        lattice = _entry("lattice", None, None, limit, False, 0.0, {}, "the truss run built no axis lattice")
    return truss, lattice, checks


def rank(entries: list[dict]) -> list[dict]:
    """Set ``rank`` by RANKING_RULE and return the entries in rank order, unranked last."""
    def key(e):
        ratio = float(f"{e['compliance_ratio']:.6g}")       # equal to round-off: a tie
        return (e["verdict"] != "pass", -ratio, e["metrics"]["mass"] or np.inf, e["method"] in REFERENCES)

    rankable = [e for e in entries if e["verdict"] in ("pass", "fail") and e["compliance_ratio"] is not None]
    ordered = sorted(rankable, key=key)
    for i, e in enumerate(ordered, 1):
        e["rank"] = i
    return ordered + [e for e in entries if e not in rankable]


def compare(problem, methods=None, out: str | Path | None = None, progress=None) -> CompareResult:
    """Run every method that applies to ``problem`` (or ``methods``: names or "a,b,..."), check each
    part by the same P2 analysis, rank them (RANKING_RULE) and write ``compare.json``,
    ``compare.html`` and each method's own folder into ``out`` (default ``out/<name>-compare``)."""
    from ..analysis import build_model

    progress = progress or quiet
    out = Path(out) if out is not None else default_out(problem)
    out.mkdir(parents=True, exist_ok=True)
    names = _parse_methods(problem, methods)
    kind_ok = applicable(problem)
    limit = shared_limit(problem)
    progress(f"compare on {problem.path.name} ({problem.kind}): {', '.join(names)}; stress limit {fmt_stress(limit)}")
    entries: dict[str, dict] = {}
    checks: dict[str, object] = {}          # entry -> its part's Verification (compare.html's pictures)
    for m in names:
        if m not in kind_ok:
            entries[m] = _entry(m, None, None, limit, False, 0.0, {},
                                f"applies to {'solid' if problem.kind == 'shell' else 'shell'} problems; this one is a "
                                f"{problem.kind}")
    shell_model = build_model(problem) if problem.kind == "shell" else None
    for m in [m for m in names if m in STRESS_METHODS and m not in entries]:
        entries[m], checks[m] = _shell_entry(m, *_run_method(problem, m, out, limit, progress), limit)
    if "engrave" in names and "engrave" not in entries:
        extra, budget_note = _engrave_budget(problem, entries, shell_model)
        progress(f"[engrave] {budget_note}")
        entries["engrave"], checks["engrave"] = _shell_entry(
            "engrave", *_run_method(problem, "engrave", out, limit, progress, extra), limit, budget_note)
    if "uniform" in names and "uniform" not in entries:
        entries["uniform"], checks["uniform"] = _uniform_entry(problem, out, entries, shell_model, limit, progress)
    if "truss" in names and "truss" not in entries:
        run, secs, reason = _run_method(problem, "truss", out, limit, progress)
        truss, lattice, truss_checks = _solid_entries(run, secs, reason, limit, problem.material.density)
        entries["truss"] = truss
        if "lattice" in names:
            entries["lattice"] = lattice
        checks.update({m: v for m, v in truss_checks.items() if m in names})
    ordered = rank([entries[m] for m in names])
    from .. import __version__
    from ..report.result import json_safe

    result = json_safe({"stressform_version": __version__, "command": "compare", "problem": problem.path.name,
                        "units": problem.units, "kind": problem.kind, "stress_limit": limit, "ranking_rule": RANKING_RULE,
                        "entries": ordered})
    write_text_atomic(out / "compare.json", json.dumps(result, indent=2) + "\n")
    from ..report.compare import write_compare_html

    progress("writing compare.html")
    write_compare_html(out / "compare.html", problem, result, {m: v for m, v in checks.items() if v is not None},
                       model=shell_model if shell_model is not None else build_model(problem))
    return CompareResult(result, out)


def compare_summary(res: CompareResult) -> list[str]:
    """The console table of a comparison."""
    lines = [f"  {'rank':>4}  {'method':<10} {'verdict':<10} {'mass':>10} {'compliance':>11} {'peak/limit':>10} "
             f"{'c_ratio':>8} {'time':>7}"]
    for e in res.entries:
        m = e["metrics"] or {}
        mass = fmt_mass(m["mass"]) if m.get("mass") else "-"
        comp = fmt_energy(m["compliance"]) if m.get("compliance") else "-"
        sr = f"{e['stress_ratio']:.3f}" if e["stress_ratio"] is not None else "-"
        cr = f"{e['compliance_ratio']:.3f}" if e["compliance_ratio"] is not None else "-"
        rk = str(e["rank"]) if e["rank"] is not None else "-"
        lines.append(f"  {rk:>4}  {e['method']:<10} {e['verdict']:<10} {mass:>10} {comp:>11} {sr:>10} {cr:>8} "
                     f"{e['time_s']:>6.1f}s")
        if e["reason"] and (e["rank"] is None or e["verdict"] != "pass"):
            lines.append(f"        {e['reason']}")
    lines.append(f"  outputs    {res.out}/: compare.json, compare.html, one folder per method")
    return lines


__all__ = ["compare", "compare_summary", "CompareResult", "RANKING_RULE", "applicable", "default_out", "rank",
           "shared_limit", "method_problem"]
