"""Time the super-element analysis of ``engrave`` (paper 000 section 5.2) and its GMG-CG solver.

Part 1, ``compare``: a solid voxel cantilever (112 x 24 x 24 unit cubes, clamped at x = 0, a
uniform shear traction on the free end; 212k DOFs) solved to ``||r|| <= 1e-8 ||b||`` by

- ours: super-element assembly (pattern once + values) and GMG-CG (``stressform.linalg.multigrid``);
- pyamg smoothed-aggregation CG with the rigid-body modes (``AMGCGSolver``, setup included);
- pyMOTO's geometric multigrid (``pymoto.solvers.GeometricMultigrid``, its defaults: 5 damped
  Jacobi sweeps, nested to the same coarsest grid) inside ``pymoto.solvers.CG``, on the same
  matrix with the supports as identity rows (pyMOTO's convention), when pymoto is importable;

all in one process, so the ratios share the machine's state.

Part 2, ``big``: one analysis of an engraved cantilever at ~3M background elements (120 x 30 x 30
super elements, 1:27, 2.9M background cubes; 24 super-ellipsoid holes of paper 000 eq. 1, engraved
by eq. 12): evaluate ``Phi`` at the background nodes, Heaviside and sub-cube densities
(eq. 18, 25), assemble (eq. 25), GMG-CG solve, and the gradient ``dC/dPhi`` at the background
nodes (eq. 27) -- split into those times, with the peak resident memory (``ru_maxrss``) of a
child process that does only this.

Wall and CPU seconds are both reported: the 2-core machine is shared, and contention inflates
wall time but not CPU time. Prints a markdown table and appends it with machine info to
bench/results/superelement.md.

Usage: ``.venv/bin/python bench/bench_superelement.py [--part compare|big|all]``
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "superelement.md"

#: Part 1 grid (cells): even down to the coarsest level so that pyMOTO's nested GMG applies.
COMPARE_SHAPE = (112, 24, 24)
#: Part 2 grid (super elements) and background cubes per edge: 108k x 27 = 2.92M background cubes.
BIG_SHAPE = (120, 30, 30)
BIG_SUBDIVISIONS = 3
#: Super-ellipsoid holes (paper 000 eq. 1): 12 along x, 2 across z, through the y thickness.
HOLES = (12, 2)
RTOL = 1e-8
YOUNGS_MODULUS, POISSON_RATIO = 1.0, 0.3
TIP_FORCE = 1e-3


class Clock:
    """Wall and CPU seconds of named stages."""

    def __init__(self) -> None:
        self.wall: dict[str, float] = {}
        self.cpu: dict[str, float] = {}

    def __call__(self, name: str):
        clock = self

        class _Stage:
            def __enter__(self):
                self.w, self.c = time.perf_counter(), time.process_time()

            def __exit__(self, *exc):
                clock.wall[name] = clock.wall.get(name, 0.0) + time.perf_counter() - self.w
                clock.cpu[name] = clock.cpu.get(name, 0.0) + time.process_time() - self.c

        return _Stage()


def cantilever(shape, spacing=1.0):
    """Grid, free DOFs and end-face load of a cantilever of ``shape`` cells clamped at x = 0."""
    from stressform.fem.superelement import constrained_dofs, hex_grid, point_loads

    grid = hex_grid([0.0, 0.0, 0.0], spacing, shape)
    fixed = constrained_dofs(np.flatnonzero(grid.points[:, 0] == 0.0), "xyz")
    free = np.setdiff1d(np.arange(grid.ndof), fixed)
    end = np.flatnonzero(np.isclose(grid.points[:, 0], shape[0] * spacing))
    # a uniform traction on the end face by its consistent nodal loads: point loads at the face's
    # nodes with the tributary areas (corner 1/4, edge 1/2, interior 1 of a cell face)
    yz = grid.points[end][:, 1:]
    top = np.asarray(shape[1:]) * spacing
    weight = np.prod(np.where(np.isclose(yz, 0.0) | np.isclose(yz, top), 0.5, 1.0), axis=1)
    forces = np.zeros((end.size, 3))
    forces[:, 2] = -TIP_FORCE * weight / weight.sum()
    f = point_loads(grid, grid.points[end], forces)
    return grid, free, f


def part_compare() -> dict:
    import scipy.sparse as sp

    from stressform.fem.superelement import SuperElementStiffness
    from stressform.linalg import AMGCGSolver, rigid_body_modes
    from stressform.linalg.multigrid import GridMultigrid

    clock = Clock()
    grid, free, f = cantilever(COMPARE_SHAPE)
    b = f[free]
    # warm the compiled kernels on a small case so that compilation is not timed
    _warm_kernels()
    with clock("pattern"):
        se = SuperElementStiffness(grid, 1, YOUNGS_MODULUS, POISSON_RATIO)
        se.free_matrix(np.ones((grid.n_elements, 1)), free)
    with clock("assemble"):
        A = se.free_matrix(np.ones((grid.n_elements, 1)), free)
    with clock("gmg setup"):
        mg = GridMultigrid(A, grid.node_shape, grid.node_index, 3, free)
    with clock("gmg solve"):
        x_gmg, info = mg.solve(b, rtol=RTOL)
    rows = {"ours": {"setup": clock.wall["gmg setup"], "solve": clock.wall["gmg solve"],
                     "setup_cpu": clock.cpu["gmg setup"], "solve_cpu": clock.cpu["gmg solve"],
                     "iterations": info.iterations, "residual": info.relative_residual,
                     "levels": mg.level_dofs}}
    del mg

    modes = rigid_body_modes(grid.points, 3)[free]
    amg = AMGCGSolver(modes, rtol=RTOL)
    with clock("amg setup"):
        amg.factorize(A)
    with clock("amg solve"):
        x_amg = amg.solve(b)
    rows["pyamg SA-CG"] = {"setup": clock.wall["amg setup"], "solve": clock.wall["amg solve"],
                           "setup_cpu": clock.cpu["amg setup"], "solve_cpu": clock.cpu["amg solve"],
                           "iterations": amg.info.iterations, "residual": amg.info.relative_residual,
                           "levels": [lvl.A.shape[0] for lvl in amg.hierarchy.levels]}
    del amg

    try:
        import pymoto
        from pymoto.solvers import CG, GeometricMultigrid
    except ImportError as exc:  # pragma: no cover - optional
        rows["pyMOTO GMG-CG"] = {"skipped": f"pymoto not importable ({exc})"}
    else:
        K = se.matrix(np.ones((grid.n_elements, 1)))
        mask = np.zeros(grid.ndof)
        mask[free] = 1.0
        D = sp.diags(mask)
        K_bc = (D @ K @ D + sp.diags(1.0 - mask)).tocsr()
        # our nodes are C-ordered (x slowest); pyMOTO numbers x fastest
        nx, ny, nz = COMPARE_SHAPE
        domain = pymoto.VoxelDomain(nx, ny, nz)
        ijk = np.rint(grid.points).astype(np.int64)
        node_pm = domain.get_nodenumber(ijk[:, 0], ijk[:, 1], ijk[:, 2])
        dof_pm = (node_pm[:, None] * 3 + np.arange(3)).ravel()
        perm = np.empty_like(dof_pm)
        perm[dof_pm] = np.arange(dof_pm.size)          # pyMOTO DOF -> our DOF
        K_pm = K_bc[perm][:, perm].tocsr()
        f_pm = (f * mask)[perm]
        coarsest = len(rows["ours"]["levels"]) - 1     # same number of coarsenings as ours
        domains = [domain]
        for _ in range(coarsest - 1):
            d = domains[-1]
            domains.append(pymoto.VoxelDomain(d.nelx // 2, d.nely // 2, d.nelz // 2))
        with clock("pymoto setup"):
            inner = None
            for d in reversed(domains):
                inner = GeometricMultigrid(d, inner_level=inner)
            cg = CG(preconditioner=inner, tol=RTOL, maxit=500)
            cg.update(K_pm)
        count = [0]
        original = inner.solve

        def counted(rhs, x0=None, trans="N"):
            count[0] += 1
            return original(rhs, x0, trans)

        inner.solve = counted
        with clock("pymoto solve"):
            x_pm = cg.solve(f_pm)
        residual = float(np.linalg.norm(K_pm @ x_pm - f_pm) / np.linalg.norm(f_pm))
        x_pm_ours = np.empty_like(x_pm)
        x_pm_ours[perm] = x_pm
        rows["pyMOTO GMG-CG"] = {"setup": clock.wall["pymoto setup"], "solve": clock.wall["pymoto solve"],
                                 "setup_cpu": clock.cpu["pymoto setup"], "solve_cpu": clock.cpu["pymoto solve"],
                                 "iterations": count[0], "residual": residual,
                                 "levels": [3 * d.nnodes for d in domains] + [3 * inner_coarsest(domains[-1])],
                                 "difference": float(np.linalg.norm(x_pm_ours[free] - x_gmg)
                                                     / np.linalg.norm(x_gmg))}
    rows["pyamg SA-CG"]["difference"] = float(np.linalg.norm(x_amg - x_gmg) / np.linalg.norm(x_gmg))
    return {"dofs": int(free.size), "nnz": int(A.nnz), "elements": grid.n_elements,
            "pattern": clock.wall["pattern"], "assemble": clock.wall["assemble"],
            "pattern_cpu": clock.cpu["pattern"], "assemble_cpu": clock.cpu["assemble"], "rows": rows,
            "pymoto": _version("pymoto"), "pyamg": _version("pyamg")}


def inner_coarsest(domain) -> int:
    """Nodes of the grid below ``domain`` (pyMOTO's direct level)."""
    return (domain.nelx // 2 + 1) * (domain.nely // 2 + 1) * (domain.nelz // 2 + 1)


def engraved_phi(points: np.ndarray, box: np.ndarray, size: float = 0.32) -> np.ndarray:
    """Paper 000 eq. 12 on a box "shell": ``min(phi_box, E_1, ..., E_N)`` with super-ellipsoid
    holes ``E_i`` (eq. 1, p = 4, axes L1 = L3 along x and z, through the y thickness), positive
    inside the material. ``points`` (q, 3); ``box`` (3,) the box size from the origin."""
    phi = np.min(np.minimum(points, box - points), axis=1)                # inside-positive box
    nxh, nzh = HOLES
    pitch_x, pitch_z = box[0] / nxh, box[2] / nzh
    half_axis = size * min(pitch_x, pitch_z)
    angle = np.linspace(0.0, np.pi / 2, nxh * nzh)                          # varied orientation
    k = 0
    for i in range(nxh):
        for j in range(nzh):
            cx, cz = (i + 0.5) * pitch_x, (j + 0.5) * pitch_z
            near = (np.abs(points[:, 0] - cx) < 1.5 * half_axis) & (np.abs(points[:, 2] - cz) < 1.5 * half_axis)
            q = points[near]
            c, s = np.cos(angle[k]), np.sin(angle[k])
            xh = (c * (q[:, 0] - cx) + s * (q[:, 2] - cz)) / half_axis
            zh = (-s * (q[:, 0] - cx) + c * (q[:, 2] - cz)) / half_axis
            # eq. 1 with p = 4 (the y axis unbounded: a through-hole), scaled to a length
            value = (xh ** 4 + zh ** 4) ** 0.25 - 1.0
            phi[near] = np.minimum(phi[near], value * half_axis)
            k += 1
    return phi


def part_big() -> dict:
    from stressform.fem.superelement import (
        SuperElementStiffness,
        background_nodes,
        compliance_sensitivity_subcells,
        heaviside,
        heaviside_derivative,
        subcube_density,
        subcube_density_adjoint,
    )
    from stressform.linalg.multigrid import GridMultigrid

    _warm_kernels()
    clock = Clock()
    n = BIG_SUBDIVISIONS
    with clock("grid"):
        grid, free, f = cantilever(BIG_SHAPE)
        bg = background_nodes(grid, n)
    box = np.asarray(BIG_SHAPE, dtype=np.float64)
    eta = 0.5   # half a super element: the band resolves on the 1:27 background grid
    with clock("evaluate"):
        phi = engraved_phi(bg.points, box)
        H = heaviside(phi, eta)
        hbar = subcube_density(H, bg)
    with clock("pattern"):
        se = SuperElementStiffness(grid, n, YOUNGS_MODULUS, POISSON_RATIO)
        se.free_matrix(hbar, free)
    with clock("assemble"):
        A = se.free_matrix(hbar, free)
    with clock("setup"):
        mg = GridMultigrid(A, grid.node_shape, grid.node_index, 3, free)
    b = f[free]
    with clock("solve"):
        x, info = mg.solve(b, rtol=RTOL)
    with clock("gradient"):
        u = np.zeros(grid.ndof)
        u[free] = x
        dC_dhbar = compliance_sensitivity_subcells(u[grid.element_dofs], se.substiffness)
        dC_dphi = subcube_density_adjoint(dC_dhbar, bg) * heaviside_derivative(phi, eta)
    # a second analysis as in the next optimization iteration: larger holes, same pattern,
    # hierarchy updated (Galerkin products, smoother, coarse LU), warm start
    second = Clock()
    with second("evaluate"):
        phi2 = engraved_phi(bg.points, box, size=0.34)
        hbar2 = subcube_density(heaviside(phi2, eta), bg)
    with second("assemble"):
        A2 = se.free_matrix(hbar2, free)
    with second("setup"):
        mg.update(A2)
    with second("solve"):
        x2, info2 = mg.solve(b, rtol=RTOL)
    with second("gradient"):
        u[free] = x2
        dC2 = compliance_sensitivity_subcells(u[grid.element_dofs], se.substiffness)
        subcube_density_adjoint(dC2, bg) * heaviside_derivative(phi2, eta)
    compliance = float(b @ x)
    # the gradient is consistent: sum_ej dC/dHbar_ej Hbar_ej = -C (K is linear in Hbar)
    consistency = float(abs(np.sum(dC_dhbar * hbar) + compliance) / compliance)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {"super_elements": grid.n_elements, "background": grid.n_elements * n ** 3,
            "background_nodes": bg.n_points, "dofs": int(free.size), "nnz": int(A.nnz),
            "solid_fraction": float(hbar.mean()), "iterations": info.iterations,
            "residual": info.relative_residual, "levels": mg.level_dofs, "compliance": compliance,
            "gradient_consistency": consistency, "gradient_nonzero": int(np.count_nonzero(dC_dphi)),
            "wall": clock.wall, "cpu": clock.cpu, "peak_rss_mb": peak,
            "second": {"wall": second.wall, "cpu": second.cpu, "iterations": info2.iterations,
                       "residual": info2.relative_residual, "compliance": float(b @ x2)}}


def _warm_kernels() -> None:
    """Compile (or load from cache) the numba kernels on a tiny case."""
    from stressform.fem.superelement import (
        SuperElementStiffness,
        background_nodes,
        subcube_density,
    )
    from stressform.linalg.multigrid import GridMultigrid

    grid, free, f = cantilever((8, 2, 2))
    bg = background_nodes(grid, 2)
    hbar = subcube_density(np.ones(bg.n_points), bg)
    se = SuperElementStiffness(grid, 2, 1.0, 0.3)
    A = se.free_matrix(hbar, free)
    GridMultigrid(A, grid.node_shape, grid.node_index, 3, free, coarsest_dofs=50).solve(f[free])


def _version(name: str) -> str:
    try:
        from importlib.metadata import version

        return version(name)
    except ImportError:   # importlib.metadata.PackageNotFoundError is an ImportError
        return "absent"


def machine_info() -> str:
    import numba
    import scipy

    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (ValueError, OSError):
        memory = float("nan")
    return (f"{datetime.datetime.now().isoformat(timespec='seconds')} | {platform.platform()} | "
            f"{platform.machine()} | {os.cpu_count()} CPUs | {memory:.1f} GiB | Python "
            f"{platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, numba "
            f"{numba.__version__} ({numba.get_num_threads()} threads), pyamg {_version('pyamg')}, "
            f"pymoto {_version('pymoto')}")


def run_child(part: str) -> dict:
    """Run one part in a fresh interpreter (its own peak RSS) and return its JSON result."""
    out = subprocess.run([sys.executable, __file__, "--part", part, "--json"], check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def format_compare(r: dict) -> str:
    lines = [(f"### Solid voxel cantilever {COMPARE_SHAPE[0]} x {COMPARE_SHAPE[1]} x {COMPARE_SHAPE[2]} "
             f"cells, {r['dofs']} free DOFs, nnz(A) = {r['nnz']}, CG to {RTOL:g}"),
             "",
             (f"Assembly (super elements, n = 1): pattern once {r['pattern']:.2f} s "
             f"(CPU {r['pattern_cpu']:.2f}), values + restriction to free DOFs {r['assemble']:.2f} s "
             f"(CPU {r['assemble_cpu']:.2f}). Solver times exclude assembly."),
             "",
             ("| solver | setup s | solve s | total s | CPU s | ratio to ours (wall) | iterations | "
             "rel. residual | levels (DOFs) | diff. to ours |"),
             "|---|---:|---:|---:|---:|---:|---:|---:|---|---:|"]
    ours = r["rows"]["ours"]["setup"] + r["rows"]["ours"]["solve"]
    for name, row in r["rows"].items():
        if "skipped" in row:
            lines.append(f"| {name} | - | - | - | - | - | - | - | {row['skipped']} | - |")
            continue
        total = row["setup"] + row["solve"]
        cpu = row["setup_cpu"] + row["solve_cpu"]
        diff = f"{row['difference']:.1e}" if "difference" in row else "-"
        levels = ", ".join(str(v) for v in row["levels"])
        lines.append(f"| {name} | {row['setup']:.2f} | {row['solve']:.2f} | {total:.2f} | {cpu:.2f} | "
                     f"{total / ours:.2f} | {row['iterations']} | {row['residual']:.1e} | {levels} | {diff} |")
    return "\n".join(lines)


def format_big(r: dict) -> str:
    w, c = r["wall"], r["cpu"]
    stages = ["grid", "evaluate", "pattern", "assemble", "setup", "solve", "gradient"]
    per_analysis = ["evaluate", "assemble", "setup", "solve", "gradient"]
    total = sum(w[s] for s in stages)
    analysis = sum(w[s] for s in per_analysis)
    lines = [(f"### Engraved cantilever, {r['background']} background cubes (1:27, {r['super_elements']} "
             f"super elements, {r['background_nodes']} background nodes), {r['dofs']} free DOFs, "
             f"nnz(A) = {r['nnz']}"),
             "",
             "| stage | wall s | CPU s | next iteration: wall s | CPU s |", "|---|---:|---:|---:|---:|"]
    w2, c2 = r["second"]["wall"], r["second"]["cpu"]
    labels = {"grid": "grid + background nodes (once)", "evaluate": "evaluate Phi, H, Hbar (eq. 12, 18, 25)",
              "pattern": "stiffness pattern + K0 (once)", "assemble": "assemble K (eq. 25) + free DOFs",
              "setup": "GMG setup (Galerkin, smoother, coarse LU)", "solve": "GMG-CG solve",
              "gradient": "gradient dC/dPhi (eq. 27)"}
    for s in stages:
        nxt = f"{w2[s]:.2f} | {c2[s]:.2f}" if s in w2 else "- | -"
        lines.append(f"| {labels[s]} | {w[s]:.2f} | {c[s]:.2f} | {nxt} |")
    lines.append(f"| **per analysis** (evaluate + assemble + setup + solve + gradient) | **{analysis:.2f}** | "
                 f"{sum(c[s] for s in per_analysis):.2f} | **{sum(w2.values()):.2f}** | {sum(c2.values()):.2f} |")
    lines.append(f"| all, first analysis | {total:.2f} | {sum(c[s] for s in stages):.2f} | | |")
    lines += ["",
              (f"CG iterations {r['iterations']}, relative residual {r['residual']:.1e}, levels "
              f"{', '.join(str(v) for v in r['levels'])} DOFs; solid fraction {r['solid_fraction']:.3f}; "
              f"compliance {r['compliance']:.6g}; gradient check |sum dC/dHbar Hbar + C| / C = "
              f"{r['gradient_consistency']:.1e}; peak RSS {r['peak_rss_mb']:.0f} MB (child process). "
              f"Next iteration (holes 0.34 instead of 0.32 of the pitch, warm start from the last "
              f"solution): {r['second']['iterations']} CG iterations, residual {r['second']['residual']:.1e}, "
              f"compliance {r['second']['compliance']:.6g}.")]
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("compare", "big", "all"), default="all")
    parser.add_argument("--json", action="store_true", help="print the raw result as JSON (child mode)")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(HERE.parent / "src"))
    if args.json:
        result = part_compare() if args.part == "compare" else part_big()
        print(json.dumps(result))
        return
    load_before = os.getloadavg()
    sections = []
    if args.part in ("compare", "all"):
        sections.append(format_compare(run_child("compare")))
    if args.part in ("big", "all"):
        sections.append(format_big(run_child("big")))
    load_after = os.getloadavg()
    text = (f"## Super-element analysis and GMG-CG ({machine_info()})\n\n"
            f"Load average before / after: {' '.join(f'{v:.2f}' for v in load_before)} / "
            f"{' '.join(f'{v:.2f}' for v in load_after)} (2 cores, shared: CPU s is what contention "
            f"does not inflate).\n\n" + "\n\n".join(sections) + "\n")
    print(text)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    with RESULTS.open("a") as fh:
        fh.write("\n" + text)


if __name__ == "__main__":
    main()
