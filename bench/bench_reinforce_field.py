"""`stressform field` end to end (reinforce step 1, paper 001 §6) on the shipped problems.

Cases: shelf (1,920 triangles), bowl (4,960), beetle (shared mesh, 2,053 triangles, 23 pieces) and
bunny (the shared 69k-triangle bunny of the bunny-ear example; its [optimize] is the thickness
method's, so the field uses the reinforce defaults: cell size 0.05 x diagonal). Each runs the
command in a subprocess (peak RSS is its own) and reports the Michell cone program (iterations,
time, status), the completion and layout times and the layout statistics of issue 4's acceptance.

Usage: .venv/bin/python bench/bench_reinforce_field.py [case ...]   (appends to bench/results/field.md)

Field times (``--times [case ...]``, issue 24 item 4): the Michell cone program solved on a coarsened
mesh (``optimize.field_max_triangles``, default 10,000; ``fields.michell_coarse``) against the full
solve, on meshes of 20k-280k triangles (TIME_CASES). Per case: the full solve's time and volume (cached
in ``--cache`` since it takes up to an hour; skipped above ``FULL_MAX_TRIANGLES`` unless cached),
the coarse path's times (decimation and load transfer, cone program, transfer back), its volume's
difference, the mean angle between the two fields' representative directions (line fields, mod 180,
area-weighted over the faces salient in the full solve; in zone 1 both families are critical and the
representative arm is either, so also over the faces in zone 3 in both), the same between the crosses
(mod 90: what the layout follows), and the area fraction of faces in the same zone (§6.3) and with the
same salience.
``--max-triangles N`` sets the coarse size. Each case runs in a subprocess (peak RSS is its own).
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_reinforce import publish   # the results section: stamp, table, append

HERE = Path(__file__).resolve().parent
EXAMPLES = HERE.parent / "src" / "stressform" / "examples"
CASES = {"shelf": "shelf", "bowl": "bowl", "beetle": "beetle", "bunny": "bunny-ear"}
CASE_TIMEOUT_S = 1500

#: Field-times cases: (example, how its mesh is made). "bunny-N": the bunny-ear problem (reinforce
#: defaults) on the shared bunny decimated to N triangles (``collapse_decimate``), "bunny-69k" as
#: shipped, "bunny-278k" subdivided once (``midpoint_subdivision``); "bowl-20k" the bowl example on
#: bowl_mesh(50, 1.25); "shelf-31k" the shelf on rectangle_mesh(600, 250, 192, 80).
TIME_CASES = ("shelf-31k", "bowl-20k", "bunny-20k", "bunny-50k", "bunny-69k", "bunny-278k")
#: The full solve runs only up to this many triangles (1,041 s at 69k on an idle machine) unless cached.
FULL_MAX_TRIANGLES = 70_000
TIMES_TIMEOUT_S = 5400


def run_case(example: str) -> dict:
    import stressform
    from stressform.errors import StressformError

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        try:
            stressform.field(EXAMPLES / f"{example}.toml", out=tmp)
            rc = 0
        except StressformError as e:
            rc = e.exit_code
        wall = time.perf_counter() - t0
        if rc:
            return {"rc": rc}
        r = json.loads((Path(tmp) / "result.json").read_text())
    me = r["method"]
    return {"rc": 0, "wall_s": wall, "triangles": r["model"]["elements"], "solver": me["michell_solver"],
            "timings": r["timings"], "layout": me["layout"], "singularities": len(me["singularities"]),
            "guide_dev": me["field_deviation_from_guide_deg"],
            "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6}


def _times_problem(case: str, tmp: Path):
    """The problem of a field-times case, its mesh written into ``tmp``."""
    import re

    import numpy as np

    import stressform
    from stressform.geometry.decimate import collapse_decimate
    from stressform.geometry.mesh_io import read_mesh, write_mesh
    from stressform.geometry.primitives import bowl_mesh, rectangle_mesh
    from stressform.geometry.topology import midpoint_subdivision

    example = {"shelf": "shelf", "bowl": "bowl", "bunny": "bunny-ear"}[case.split("-")[0]]
    src = (EXAMPLES / f"{example}.toml").read_text()
    if case == "shelf-31k":
        V, F = rectangle_mesh(600.0, 250.0, 192, 80)
    elif case == "bowl-20k":
        V, F = bowl_mesh(50.0, 1.25)
    else:
        bunny = read_mesh(HERE.parent.parent / "shared" / "meshes" / "stanford-bunny.obj")
        V, F = bunny.vertices, bunny.faces
        if case == "bunny-278k":
            V, F, _ = midpoint_subdivision(V, F)
        elif case != "bunny-69k":
            V, F, _ = collapse_decimate(V, F, int(case.split("-")[1].rstrip("k")) * 1000)
    write_mesh(tmp / "mesh.obj", np.asarray(V, float), F)
    src = re.sub(r'^mesh = ".*"$', 'mesh = "mesh.obj"', src, flags=re.M)
    (tmp / "problem.toml").write_text(src)
    return stressform.load_problem(tmp / "problem.toml")


def _compare(full, coarse, area) -> dict:
    """Losses of the coarse path against the full solve (module doc)."""
    import numpy as np

    w = area * full["salient"]
    line = np.degrees(np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", full["direction"], coarse["direction"])), 0, 1)))
    cross = np.minimum(line, 90.0 - line)
    w3 = w * (full["zones"] == 3) * (coarse["zones"] == 3)
    return {"volume_diff": coarse["volume"] / full["volume"] - 1.0,
            "line_deg": float(np.sum(w * line) / np.sum(w)), "cross_deg": float(np.sum(w * cross) / np.sum(w)),
            "line3_deg": float(np.sum(w3 * line) / max(np.sum(w3), 1e-300)),
            "zones_same": float(np.sum(area * (full["zones"] == coarse["zones"])) / np.sum(area)),
            "salient_same": float(np.sum(area * (full["salient"] == coarse["salient"])) / np.sum(area))}


def run_times_case(case: str, max_triangles: int, cache: Path) -> dict:
    import numpy as np

    from stressform.geometry.topology import face_areas
    from stressform.methods.reinforce.field_layout import field_problem, michell_of

    keep = ("direction", "zones", "salient")
    with tempfile.TemporaryDirectory() as tmp:
        problem = _times_problem(case, Path(tmp))
        fp = field_problem(problem)
        F = fp.model.elements
        area = face_areas(fp.model.points, F)
        t0 = time.perf_counter()
        mc = michell_of(fp, problem, max_triangles)
        coarse = {k: getattr(mc, k) for k in keep} | {"volume": mc.volume, "total_s": time.perf_counter() - t0,
                                                       "iterations": mc.iterations, **mc.coarse}
        ref = cache / f"michell-full-{case}.npz"
        full = None
        if ref.exists():
            z = np.load(ref)
            full = {k: z[k] for k in z.files}
            full = {k: (v.item() if v.ndim == 0 else v) for k, v in full.items()}
        elif len(F) <= FULL_MAX_TRIANGLES:
            t0 = time.perf_counter()
            mf = michell_of(fp, problem, None)
            full = {k: getattr(mf, k) for k in keep} | {"volume": mf.volume, "total_s": time.perf_counter() - t0,
                                                         "iterations": mf.iterations}
            cache.mkdir(parents=True, exist_ok=True)
            np.savez(ref, **full)
    out = {"rc": 0, "triangles": len(F), "coarse": {k: v for k, v in coarse.items() if k not in keep},
           "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6}
    if full is not None:
        out["full"] = {"volume": float(full["volume"]), "total_s": float(full["total_s"]),
                       "iterations": int(full["iterations"])}
        out["loss"] = _compare(full, coarse, area)
    return out


def times_main(argv: list[str]) -> None:
    max_triangles, cache = 10_000, Path(tempfile.gettempdir()) / "stressform-bench-cache"
    names = []
    it = iter(argv)
    for a in it:
        if a == "--max-triangles":
            max_triangles = int(next(it))
        elif a == "--cache":
            cache = Path(next(it))
        else:
            names.append(a)
    rows = []
    for name in names or TIME_CASES:
        cmd = [sys.executable, __file__, "--times-child", name, str(max_triangles), str(cache)]
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMES_TIMEOUT_S)
            line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
            res = json.loads(line[-1][7:]) if line else {"rc": p.returncode, "err": p.stderr.strip()[-300:]}
        except subprocess.TimeoutExpired:
            res = {"rc": "timeout"}
        if res.get("rc") != 0:
            rows.append(f"| {name} | failed ({res.get('rc')}: {res.get('err', '')}) |" + " |" * 17)
        else:
            c, fu, lo = res["coarse"], res.get("full"), res.get("loss")
            full_cols = (f"{fu['total_s']:.1f} | {fu['iterations']} | {fu['volume']:.5g}" if fu else "not run | | ")
            loss_cols = (f"{100 * lo['volume_diff']:+.2f}% | {lo['line_deg']:.1f} | {lo['line3_deg']:.1f} | "
                         f"{lo['cross_deg']:.1f} | "
                         f"{100 * lo['zones_same']:.1f}% | {100 * lo['salient_same']:.1f}%" if lo else " | | | | | ")
            rows.append(f"| {name} | {res['triangles']:,} | {full_cols} | {c['triangles']:,} | {c['decimate_s']:.1f} | "
                        f"{c['solve_s']:.1f} | {c['transfer_s']:.1f} | {c['total_s']:.1f} | {c['iterations']} | "
                        f"{c['volume']:.5g} | {loss_cols} | {res['peak_rss_gb']:.2f} |")
        print(rows[-1], flush=True)
    head = ("| case | triangles | full s | full iterations | full volume m³ | coarse triangles | decimate + loads s | "
            "coarse cone s | transfer s | coarse total s | coarse iterations | coarse volume m³ | volume diff | "
            "direction diff deg (line) | line diff, zone 3 deg | cross diff deg | same zone | same salience | "
            "peak RSS GB |\n" + "|---" * 19 + "|")
    publish("field.md", f"Field times: Michell field on a coarsened mesh ({max_triangles:,} triangles) vs the full "
            "solve", head, rows)


def main(argv: list[str]) -> None:
    if argv[:1] == ["--times-child"]:
        print("RESULT " + json.dumps(run_times_case(argv[1], int(argv[2]), Path(argv[3]))))
        return
    if argv[:1] == ["--times"]:
        times_main(argv[1:])
        return
    if argv[:1] == ["--child"]:
        print("RESULT " + json.dumps(run_case(argv[1])))
        return
    names = argv or list(CASES)
    rows = []
    for name in names:
        try:
            p = subprocess.run([sys.executable, __file__, "--child", CASES[name]], capture_output=True, text=True,
                               timeout=CASE_TIMEOUT_S)
            line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
            res = json.loads(line[-1][7:]) if line else {"rc": p.returncode, "err": p.stderr.strip()[-300:]}
        except subprocess.TimeoutExpired:
            res = {"rc": "timeout"}
        if res.get("rc") != 0:
            rows.append(f"| {name} | failed ({res.get('rc')}: {res.get('err', '')}) | | | | | | | | | | | |")
        else:
            s, t, st = res["solver"], res["timings"], res["layout"]
            rows.append(f"| {name} | {res['triangles']:,} | {s['iterations']} | {s['solve_time_s']:.2f} | {s['status']} | "
                        f"{t.get('completion', 0):.2f} | {t.get('layout', 0):.2f} | {res['wall_s']:.1f} | {st['cells']:,} | "
                        f"{100 * st['quad_fraction']:.1f}% | {st['mean_alignment_deg']:.2f} | {st['median_edge_over_H']:.3f} | "
                        f"{st['t_junctions']} | {st['area_error']:.1e} | {res['singularities']} | {res['guide_dev']:.1f} | "
                        f"{res['peak_rss_gb']:.2f} |")
        print(rows[-1], flush=True)
    head = ("| case | triangles | cone iterations | cone s | status | completion s | layout s | total s | cells | quads | "
            "mean dev. deg | median edge/H | T-junctions | area error | singular vertices | dev. from guide deg | "
            "peak RSS GB |\n" + "|---" * 17 + "|")
    publish("field.md", "`stressform field` end to end", head, rows)


if __name__ == "__main__":
    main(sys.argv[1:])
