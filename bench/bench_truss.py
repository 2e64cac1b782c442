"""Truss method benchmark (paper 004 Table 2): the paper's own cases and the shared solids.

Each case runs ``stressform run <problem> --no-verify --quiet`` in its own subprocess (so the peak
RSS is that case's; a timeout per case), then reads result.json and checks the problem file's
[check] table (tests/test_examples.py skips examples on shared meshes; this bench checks them).

Columns: tets; the paper's Table 2 steps Sim (tetrahedralization + FE; "mesh" is fTetWild's share),
Frames, Tex, Extract; then Sizing, Geometry, the axis baseline and the total (s); nodes / members;
the frame compliance of the printed (uniform) truss (J); C_axis / C_truss of the uniform designs at
equal volume; V_stress / V_uniform (the fully stressed design's volume over the budget) and
C_uniform / C_stress at the stress design's volume, from the run itself where the problem file
sizes for stress (the arora cases and the shared solids) and with ``--stress`` from a second run
with ``sizing = "stress"`` for the others; peak RSS; and the paper's Table 2 totals (2017 MacBook Pro, MATLAB) with the speed-up, also
without the tetrahedralization (the paper's Sim of 0.2-4 s cannot include one).

Cases ``paper-bar-*``: the paper's procedural bars (0.2 x 0.1 x 0.1 m held at x = min x, 4 N on the
free end: bending, torsion, compression and tension, which Table 2 does not list) at its 16,704 tets
(a structured 23 x 11 x 11 x 6 = 16,698-tet mesh written here), in ABS; ``antenna``: the authors'
antenna arm (arora-antenna.toml).

MEDIT ``.mesh`` problems: geometry/mesh_io.py reads them but problem.py (not this bench's file)
accepts only MSH/VTU volume meshes, so the bench converts the mesh to VTU in its temp folder and
points a copy of the problem file at it (the shipped problem files keep the shared .mesh path).

Usage: .venv/bin/python bench/bench_truss.py [--stress] [--timeout S] [case ...]
(appends to bench/results/truss.md)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

from stressform.problem import check_failures   # the [check] tables, as tests/test_examples.py reads them

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
EXAMPLES = ROOT / "src" / "stressform" / "examples"
PYTHON = sys.executable

#: case -> (problem file stem, paper Table 2 row, its tets, total, sim, frames, tex, extract (s)).
CASES: dict[str, tuple[str, str | None, tuple | None]] = {
    "bridge": ("arora-bridge", "Bridge", (18808, 648.5, 0.5, 89.8, 1.5, 556.6)),
    "curved-bridge": ("arora-curved-bridge", "Bridge (arch)", (31164, 621.2, 0.9, 73.7, 3.1, 543.5)),
    "holey-pillar": ("arora-holey-pillar", None, None),
    "quadcopter": ("arora-quadcopter", "Quadcopter", (32826, 671.2, 1.0, 45.9, 3.7, 620.7)),
    "top-pylon": ("arora-top-pylon", "Pylon (helicopter, top)", (35449, 831.9, 1.0, 44.4, 4.3, 782.3)),
    "engine-bracket": ("arora-engine-bracket", "Jet engine bracket", (135649, 3996.4, 4.0, 1501.2, 52.1, 2439.1)),
    "bar-100k": ("truss-bar-bending", "Bar (bending)", (16704, 618.0, 0.5, 20.8, 1.2, 595.4)),
    "antenna": ("arora-antenna", "Antenna arm", (13459, 1345.6, 0.3, 13.0, 0.7, 1331.6)),
    # the paper's procedural bars at its tet count (PAPER_BAR_CUBES: 16,698 tets against 16,704)
    "paper-bar-bending": (None, "Bar (bending)", (16704, 618.0, 0.5, 20.8, 1.2, 595.4)),
    "paper-bar-torsion": (None, "Bar (torsion)", (16704, 2239.2, 0.4, 17.3, 1.0, 2220.4)),
    "paper-bar-compression": (None, "Bar (compression)", (16704, 1411.4, 0.5, 15.5, 1.0, 1394.4)),
    "paper-bar-tension": (None, None, None),
    "cow": ("shared-cow", None, None),
    "fandisk": ("shared-fandisk", None, None),
    "rocker-arm": ("shared-rocker-arm", None, None),
}


#: The 100k-tet case: the bending bar of truss-bar-bending.toml (120 x 20 x 20 mm) on a structured
#: mesh of 84 x 14 x 14 cubes of 6 tets (98,784 tets), so that its time is the method's, not fTetWild's.
BAR_100K_CUBES = (84, 14, 14)
BAR_SIZE_MM = (120.0, 20.0, 20.0)


def structured_bar_vtu(path: Path, cubes=BAR_100K_CUBES, size=BAR_SIZE_MM) -> int:
    """Write a box [0, size] split into cubes x 6 tets (Kuhn split, conforming) as VTU; tet count."""
    import meshio
    import numpy as np

    n = np.asarray(cubes)
    axes = [np.linspace(0.0, size[k], n[k] + 1) for k in range(3)]
    P = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    idx = np.arange(P.shape[0]).reshape(tuple(n + 1))
    i, j, k = (a.ravel() for a in np.meshgrid(*[np.arange(m) for m in n], indexing="ij"))
    corner = np.stack([idx[i + (c >> 2 & 1), j + (c >> 1 & 1), k + (c & 1)] for c in range(8)], axis=1)
    # the six tets of a cube along its main diagonal 0 -> 7 (corner bit order x, y, z)
    kuhn = np.array([[0, 4, 6, 7], [0, 4, 5, 7], [0, 1, 5, 7], [0, 1, 3, 7], [0, 2, 3, 7], [0, 2, 6, 7]])
    T = corner[:, kuhn].reshape(-1, 4)
    x = P[T]
    vol = np.einsum("ij,ij->i", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), x[:, 3] - x[:, 0])
    T[vol < 0] = T[vol < 0][:, [0, 2, 1, 3]]
    meshio.write(path, meshio.Mesh(P, [("tetra", T)]))
    return len(T)


#: The paper's procedural bars (shared/meshes/arora/README.md): 0.2 x 0.1 x 0.1 m, held at x = min x,
#: 4 N on the free end; 23 x 11 x 11 cubes of 6 tets = 16,698 tets (Table 2: 16,704). The material is
#: not stated: ABS, as the shipped truss bars.
PAPER_BAR_SIZE_M = (0.2, 0.1, 0.1)
PAPER_BAR_CUBES = (23, 11, 11)
PAPER_BAR_LOADS = {
    "bending": '[[loads]]\nname = "end"\nselect = { extreme = { axis = "x", side = "max" } }\nforce = [0.0, 0.0, -4.0]\n',
    "tension": '[[loads]]\nname = "end"\nselect = { extreme = { axis = "x", side = "max" } }\nforce = [4.0, 0.0, 0.0]\n',
    "compression": '[[loads]]\nname = "end"\nselect = { extreme = { axis = "x", side = "max" } }\nforce = [-4.0, 0.0, 0.0]\n',
    # opposite forces on the free end's top and bottom edges: a torque of 0.4 N m about x
    "torsion": ('[[loads]]\nname = "top-edge"\nselect = { box = { min = [0.19999, -1.0, 0.09999], max = [1.0, 1.0, 1.0] } }\n'
                'force = [0.0, 4.0, 0.0]\n\n[[loads]]\nname = "bottom-edge"\n'
                'select = { box = { min = [0.19999, -1.0, -1.0], max = [1.0, 1.0, 0.00001] } }\nforce = [0.0, -4.0, 0.0]\n'),
}


def paper_bar_problem(kind: str, folder: Path) -> Path:
    """Write the paper's procedural bar (``kind`` of PAPER_BAR_LOADS) as a VTU and a problem file."""
    mesh = folder / "paper-bar.vtu"
    if not mesh.exists():
        structured_bar_vtu(mesh, cubes=PAPER_BAR_CUBES, size=PAPER_BAR_SIZE_M)
    text = (f'[geometry]\nmesh = "{mesh.as_posix()}"\nkind = "solid"\nunits = "m"\n\n[material]\npreset = "ABS"\n\n'
            '[[supports]]\nname = "wall"\nselect = { extreme = { axis = "x", side = "min" } }\nfix = "all"\n\n'
            f'{PAPER_BAR_LOADS[kind]}\n[optimize]\nmethod = "truss"\n')
    path = folder / f"paper-bar-{kind}.toml"
    path.write_text(text)
    return path


def problem_copy(stem: str, folder: Path, sizing: str | None = None, mesh_override: Path | None = None
                 ) -> tuple[Path, dict]:
    """A copy of the problem file in ``folder`` with an absolute mesh path (a MEDIT .mesh converted
    to VTU there, or ``mesh_override``), optionally with ``sizing`` set; returns its path and the
    [check] table (empty with ``mesh_override``: the shipped checks are for the shipped mesh)."""
    from stressform.problem import tomllib

    src = EXAMPLES / f"{stem}.toml"
    text = src.read_text()
    with open(src, "rb") as fh:
        data = tomllib.load(fh)
    rel = data["geometry"]["mesh"]
    mesh = (EXAMPLES / rel).resolve() if mesh_override is None else mesh_override
    if mesh.suffix.lower() == ".mesh":
        import meshio

        from stressform.geometry.mesh_io import read_mesh

        m = read_mesh(mesh)
        target = folder / f"{mesh.stem}.vtu"
        meshio.write(target, meshio.Mesh(m.vertices, [("tetra", m.tets[:, :4])]))
        mesh = target
    text = text.replace(f'mesh = "{rel}"', f'mesh = "{mesh.as_posix()}"')
    if sizing is not None:
        text = re.sub(r'(?m)^sizing = .*$\n', "", text)
        text = text.replace('method = "truss"', f'method = "truss"\nsizing = "{sizing}"')
    out = folder / f"{stem}{'' if mesh_override is None else '-' + mesh_override.stem}"
    out = out.with_name(out.name + ("" if sizing is None else "-" + sizing) + ".toml")
    out.write_text(text)
    return out, (data.get("check", {}) if mesh_override is None else {})


#: The child process of run_case: ``stressform.run`` without the solid check, exit code of its error.
RUN_CHILD = ("import sys, stressform\nfrom stressform.errors import StressformError\n"
             "try:\n    stressform.run(sys.argv[1], out=sys.argv[2], verify=False)\n"
             "except StressformError as e:\n    sys.exit(e.exit_code)")


def run_case(problem: Path, out: Path, timeout: float) -> tuple[int, float, float, str]:
    """Run one problem in a subprocess; exit code (-9 on timeout), wall s, peak RSS (GB), stderr tail."""
    cmd = [PYTHON, "-c", RUN_CHILD, str(problem), str(out)]
    err = out.parent / f"{out.name}.stderr"
    t0 = time.perf_counter()
    with open(err, "w") as fe:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=fe, cwd=ROOT)
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() - t0 > timeout:
                proc.kill()
                pid, status, usage = os.wait4(proc.pid, 0)
                status = -9
                break
            time.sleep(0.2)
    wall = time.perf_counter() - t0
    rc = status if status == -9 else os.waitstatus_to_exitcode(status)
    proc.returncode = rc
    return rc, wall, usage.ru_maxrss / 1024**2, err.read_text()[-300:].strip().replace("\n", " ")


def bench(case: str, folder: Path, timeout: float, stress: bool) -> dict:
    stem, paper_name, paper = CASES[case]
    row: dict = {"case": case, "paper_name": paper_name, "paper": paper}
    override = None
    if case == "bar-100k":
        override = folder / "bar-100k.vtu"
        structured_bar_vtu(override)
    if stem is None:
        problem, checks = paper_bar_problem(case.removeprefix("paper-bar-"), folder), {}
    else:
        problem, checks = problem_copy(stem, folder, mesh_override=override)
    rc, wall, rss, err = run_case(problem, folder / case, timeout)
    row.update(rc=rc, wall=wall, rss=rss, err=err)
    if rc != 0:
        return row
    res = json.loads((folder / case / "result.json").read_text())
    row["result"] = res
    row["check_failures"] = check_failures(res, checks)
    if "frame_sized" in res["method"]:             # shipped stress-sized: the run has both designs
        rs = res["method"]
        row["stress_volume_ratio"] = rs["frame_sized"]["volume"] / rs["frame_uniform"]["volume"]
        row["stress_compliance_ratio"] = rs["uniform_at_sized_volume"]["compliance"] / rs["frame_sized"]["compliance"]
    elif stress:
        problem_s, _ = problem_copy(stem, folder, sizing="stress", mesh_override=override)
        rc_s, _, rss_s, err_s = run_case(problem_s, folder / f"{case}-stress", timeout)
        row.update(rc_stress=rc_s, err_stress=err_s, rss=max(rss, rss_s))
        if rc_s == 0:
            rs = json.loads((folder / f"{case}-stress" / "result.json").read_text())["method"]
            row["stress_volume_ratio"] = rs["frame_sized"]["volume"] / rs["frame_uniform"]["volume"]
            row["stress_compliance_ratio"] = rs["uniform_at_sized_volume"]["compliance"] / rs["frame_sized"]["compliance"]
    return row


def _g(x, digits=3) -> str:
    return "–" if x is None else f"{x:.{digits}g}"


def table(rows: list[dict]) -> str:
    head = ("| case | tets | sim s (mesh) | frames s | tex s | extract s | sizing s | geometry s | baseline s | "
            "total s | nodes / members | C_truss J | C_axis / C_truss | V_stress / V_unif | C_unif / C_stress | "
            "peak RSS GB | paper tets | paper total s (sim / frames / tex / extract) | speed-up (excl. mesh) | verdict | checks |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        p = r["paper"]
        paper_cols = (f"{p[0]:,} | {p[1]:.0f} ({p[2]:g} / {p[3]:g} / {p[4]:g} / {p[5]:g})" if p else "– | –")
        if r["rc"] != 0:
            why = "timeout" if r["rc"] == -9 else f"exit {r['rc']}"
            lines.append(f"| {r['case']} | failed ({why}, {r['wall']:.0f} s): {r['err'][-160:].replace('|', '/')} |" + " |" * 13
                         + f" {_g(r['rss'])} | {paper_cols} | – | – | – |")
            continue
        res = r["result"]
        t, m = res["timings"], res["method"]
        total = t["total"]
        speed = f"{p[1] / total:.1f}x ({p[1] / (total - t['mesh']):.1f}x)" if p else "–"
        ab = m.get("axis_baseline") or {}
        checks = "ok" if not r["check_failures"] else "; ".join(r["check_failures"])
        v = res.get("verdict") or {}
        failed = [c["name"] for c in v.get("checks", []) if c.get("pass") is False]
        verdict = v.get("status", "–") + (f" ({', '.join(failed)})" if failed else "")
        stress_v = _g(r.get("stress_volume_ratio")) if r.get("rc_stress", 0) == 0 else f"exit {r['rc_stress']}"
        lines.append(
            f"| {r['case']} | {m['tets']:,} | {t['sim']:.1f} ({t['mesh']:.1f}) | {t['frames']:.1f} | {t['tex']:.2f} | "
            f"{t['extract']:.2f} | {t['sizing']:.2f} | {t['geometry']:.1f} | {t.get('baseline', 0):.1f} | {total:.1f} | "
            f"{m['counts']['nodes']:,} / {m['counts']['members']:,} | {_g(m['frame_compliance'])} | "
            f"{_g(ab.get('compliance_ratio'))} | {stress_v} | {_g(r.get('stress_compliance_ratio'))} | "
            f"{_g(r['rss'])} | {paper_cols} | {speed} | {verdict} | {checks} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", default=list(CASES))
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per case run")
    ap.add_argument("--stress", action="store_true", help="also run each uniform-sized case with sizing = \"stress\"")
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args(argv)
    unknown = [c for c in args.cases if c not in CASES]
    if unknown:
        ap.error(f"unknown case {unknown[0]!r} (cases: {', '.join(CASES)})")
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_truss_") as tmp:
        for case in args.cases:
            row = bench(case, Path(tmp), args.timeout, args.stress)
            rows.append(row)
            print(f"{case}: rc {row['rc']}, {row['wall']:.1f} s wall, {row['rss']:.2f} GB", flush=True)
            if row["rc"] == 0:          # the figures a problem file's [check] table records
                m = row["result"]["method"]
                print(f"  volume_over_solid {m.get('volume_over_solid')}, frame_stress_over_limit "
                      f"{m.get('frame_stress_over_limit')}, buckling {m.get('buckling')}, "
                      f"verdict {row['result'].get('verdict', {}).get('status')}", flush=True)
    text = table(rows)
    print(text)
    if not args.no_append:
        stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        header = f"\n## {stamp} ({platform.node()}, {os.cpu_count()} cores, Python {platform.python_version()})\n\n"
        with open(HERE / "results" / "truss.md", "a") as fh:
            fh.write(header + text + "\n")
    return 0 if all(r["rc"] == 0 and not r.get("check_failures") for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
