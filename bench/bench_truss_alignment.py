"""Parametrization alignment on the four bars, and what it would cost to force it on the torsion bar.

Issue 7 asks for a mean angle between ∇φ_i and r_i under 15° on the shipped bars. Bending,
sliding and compression pass; torsion does not. This script measures, in one run:

1. per bar, the volume-weighted mean angle (param.volume.gradient_alignment_deg) at β = 0.1, 0.3,
   1 (default) and 3, and the angle of the member directions ∇φ_j × ∇φ_k to r_i (what the truss
   members actually follow);
2. the torsion bar on a finer structured mesh (48 × 8 × 8 cubes, 18,432 tets, the paper's bar
   size) at the default β;
3. an experiment that is *not* in the method: where σ₊ is degenerate (the two largest |σ| within
   SEPARATION of each other, the plane of pure shear's two helices) the frame is free to turn about
   the third eigenvector without changing the data term of eq. 2. Alternating φ ← eq. 11 and
   "turn each such frame towards ∇φ" (closed-form per tet, weight 1 - separation / 0.5) lowers
   the eq. 11 residual. It reports the alignment, the mean angle of r1 to the bar axis, and the
   frame-model ratio C_axis / C_truss (one radius, equal volume, best of 8 phases) per round.

Usage: .venv/bin/python bench/bench_truss_alignment.py [--rounds N] [--no-append]
(appends to bench/results/truss.md)
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
import types
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
EXAMPLES = ROOT / "src" / "stressform" / "examples"
sys.path.insert(0, str(ROOT / "src"))

BARS = ("bending", "sliding", "compression", "torsion")
BETAS = (0.1, 0.3, 1.0, 3.0)
#: σ₊ counts as degenerate below this relative gap of its two largest |eigenvalues| (weight 1 - gap / it).
SEPARATION = 0.5


def bar_problem(case: str, mesh: str | None = None):
    from stressform.problem import parse_problem, tomllib

    path = EXAMPLES / f"truss-bar-{case}.toml"
    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    data["geometry"]["mesh"] = mesh or str((EXAMPLES / data["geometry"]["mesh"]).resolve())
    data.pop("check", None)
    return parse_problem(data, path)


def solved(problem):
    """Mesh, model, stress, fitted frames and tet volumes of a bar problem."""
    from stressform.analysis import analyze_model
    from stressform.fem import tet as tet_fem
    from stressform.fields.frames3d import fit_frame_field
    from stressform.methods.truss import pipeline as P
    from stressform.methods.truss.options import parse_options

    opts = parse_options(problem.optimize, problem.path.name)
    pts, tets, _ = P.truss_tet_mesh(problem, opts)
    model = P.solid_model(pts, tets, problem.length_to_si, order=1)
    tets = model.elements
    stress = P.tet_stress(problem, model, analyze_model(problem, model))
    frames = fit_frame_field(pts, tets, stress, rounds=opts.frame_rounds).frames
    return types.SimpleNamespace(problem=problem, opts=opts, model=model, pts=pts, tets=tets, stress=stress,
                                 frames=frames, vol=tet_fem.tet_volumes(model.points, tets))


def member_alignment_deg(pts, tets, phi, frames, vol) -> float:
    """Volume-weighted mean angle (0..90°) between the iso-curve direction ∇φ_j × ∇φ_k and r_i."""
    from stressform.fields.frames3d import barycentric_gradients

    g, _ = barycentric_gradients(pts, tets)
    J = np.einsum("mai,mak->mki", g, phi[tets])
    out = []
    for i in range(3):
        j, k = (x for x in range(3) if x != i)
        t = np.cross(J[:, j], J[:, k])
        t /= np.linalg.norm(t, axis=1)[:, None]
        cos = np.abs(np.einsum("mi,mi->m", t, frames[:, :, i]))
        out.append(float(np.degrees(np.arccos(np.clip(cos, 0, 1))) @ vol / vol.sum()))
    return float(np.mean(out))


def relax_in_degenerate_plane(s, phi_raw, frames):
    """One round of the experiment: turn frames about σ₊'s third eigenvector towards ∇φ (closed form)."""
    from stressform.fields.frames3d import barycentric_gradients, cross_matrices, stress_tensors, _sorted_by_magnitude

    lam, Q = _sorted_by_magnitude(stress_tensors(s.stress, len(s.tets)))
    a = np.abs(lam)
    gap = (a[:, 0] - a[:, 1]) / np.maximum(a[:, 0], 1e-300)
    weight = np.clip(1.0 - gap / SEPARATION, 0.0, 1.0)
    n = Q[:, :, 2]
    g, _ = barycentric_gradients(s.pts, s.tets)
    J = np.einsum("mai,mak->mki", g, phi_raw[s.tets])                # rows ∇φ_k
    M = np.einsum("mij,mjk->mik", frames, J)
    K = cross_matrices(n)
    # maximise tr(J Rot(n, ψ) R) = tr(M Rot): cos ψ (tr M - nᵀMn) + sin ψ tr(M [n]×) + nᵀMn
    nMn = np.einsum("mi,mij,mj->m", n, M, n)
    psi = weight * np.arctan2(np.einsum("mij,mji->m", M, K), np.einsum("mii->m", M) - nMn)
    c, sn = np.cos(psi)[:, None, None], np.sin(psi)[:, None, None]
    rot = c * np.eye(3) + sn * K + (1 - c) * np.einsum("mi,mj->mij", n, n)
    return np.einsum("mij,mjk->mik", rot, frames)


def claim_ratio(s, frames) -> float:
    from stressform.methods.truss import pipeline as P

    budget = s.opts.volume_fraction * float(s.vol.sum())          # model.points are in metres
    quiet = lambda msg: None  # noqa: E731
    truss = P.build_layout(s.problem, s.model, s.pts, s.tets, s.stress, s.opts, "stress", budget, [], quiet,
                           frame_field=types.SimpleNamespace(frames=frames))
    axis = P.build_layout(s.problem, s.model, s.pts, s.tets, s.stress, s.opts, "axis", truss.uniform.volume, [],
                          quiet)
    return axis.uniform.compliance / truss.uniform.compliance


def main() -> None:
    from stressform.geometry.primitives import box_tet_mesh
    from stressform.report.vtu import write_vtu
    from stressform.param.volume import fit_parametrization, gradient_alignment_deg

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=4, help="rounds of the degenerate-plane experiment")
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args()
    lines = [f"\n## Parametrization alignment on the bars (bench_truss_alignment.py), "
             f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC ({platform.node()}, Python {platform.python_version()})\n",
             "Volume-weighted mean angle (deg) between ∇φ_i and r_i at β; `members`: iso-curve direction "
             "∇φ_j × ∇φ_k to r_i, at β = 1.\n",
             "| bar | tets | " + " | ".join(f"β = {b:g}" for b in BETAS) + " | members |",
             "|---|---|" + "---|" * (len(BETAS) + 1)]
    print("\n".join(lines[1:]), flush=True)
    t0 = time.perf_counter()
    torsion = None
    for case in BARS:
        s = solved(bar_problem(case))
        cells = []
        for beta in BETAS:
            par = fit_parametrization(s.pts, s.tets, s.frames, regularity=beta, resolution=s.opts.resolution)
            cells.append(f"{gradient_alignment_deg(s.pts, s.tets, par.phi, s.frames, s.vol):.2f}")
            if beta == 1.0:
                members = member_alignment_deg(s.pts, s.tets, par.phi, s.frames, s.vol)
        row = f"| {case} | {len(s.tets):,} | " + " | ".join(cells) + f" | {members:.2f} |"
        lines.append(row)
        print(row, flush=True)
        if case == "torsion":
            torsion = s
    with tempfile.TemporaryDirectory() as tmp:
        V, T = box_tet_mesh((120.0, 20.0, 20.0), (48, 8, 8))[:2]
        mesh = str(Path(tmp) / "bar-48x8x8.vtu")
        write_vtu(Path(mesh), V * 1e-3, T, {}, {}, "mm")   # the bar in mm, as the example
        s = solved(bar_problem("torsion", mesh))
        par = fit_parametrization(s.pts, s.tets, s.frames, resolution=s.opts.resolution)
        row = (f"| torsion, 48 × 8 × 8 | {len(s.tets):,} | | | "
               f"{gradient_alignment_deg(s.pts, s.tets, par.phi, s.frames, s.vol):.2f} | | "
               f"{member_alignment_deg(s.pts, s.tets, par.phi, s.frames, s.vol):.2f} |")
        lines.append(row)
        print(row, flush=True)

    head = ["", "Torsion bar, the degenerate-plane experiment (not in the method): frames turned about σ₊'s "
            "third eigenvector towards ∇φ where its two largest |eigenvalues| are within "
            f"{SEPARATION:g} of each other, then eq. 11 again.\n",
            "| round | ∇φ_i to r_i (deg) | ∇φ_i to the fitted frames (deg) | eq. 11 residual | r1 to the bar axis (deg) "
            "| C_axis / C_truss |", "|---|---|---|---|---|---|"]
    lines += head
    print("\n".join(head), flush=True)
    s = torsion
    frames = s.frames
    for k in range(args.rounds + 1):
        par = fit_parametrization(s.pts, s.tets, frames, resolution=s.opts.resolution)
        axis_deg = float(np.degrees(np.arccos(np.clip(np.abs(frames[:, 0, 0]), 0, 1))) @ s.vol / s.vol.sum())
        row = (f"| {k} | {gradient_alignment_deg(s.pts, s.tets, par.phi, frames, s.vol):.2f} | "
               f"{gradient_alignment_deg(s.pts, s.tets, par.phi, s.frames, s.vol):.2f} | {par.residual:.4f} | "
               f"{axis_deg:.1f} | {claim_ratio(s, frames):.3f} |")
        lines.append(row)
        print(row, flush=True)
        frames = relax_in_degenerate_plane(s, par.raw, frames)
    lines.append(f"\n{time.perf_counter() - t0:.0f} s in all.")
    if not args.no_append:
        with open(HERE / "results" / "truss.md", "a") as fh:
            fh.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
