"""Local-global block optimization (paper 001 §7.1) against a general non-convex solver (SLSQP).

The paper (§7, Fig. 21) motivates its local-global method by a general solver getting stuck in
local minima as the problem grows. Here both solve problem (7) on the same small plates: the
exact cell volume of eq. 1 with the stress bound of eq. 6 on every block with material, eq. 2
(``sum_i y_i <= 1``, ``0 <= h_i <= h_max``). SLSQP (scipy) works on ``x = (y, h / h_max)`` with
the analytic gradient of eq. 1 (``cells.block_volume_gradient``), the stress constraints written
``y_i (1 - sigma_i / sigma_0) >= 0`` (vanishing with the block, as the local-global method lets
empty blocks go unbounded) and their Jacobian by forward differences (scipy's default: SLSQP is
the baseline here, not our method). Both start from the filled design at h_max.

Cases: a plate 0.3 m square, n x n quads split in two, simply supported on its edges, uniform
pressure (bending), E = 2 GPa, sigma_0 = 30 MPa, h_max = 3 cm.

Usage: .venv/bin/python bench/bench_reinforce_slsqp.py   (appends to bench/results/reinforce.md)
"""

from __future__ import annotations

import platform
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from stressform.geometry.primitives import rectangle_mesh
from stressform.methods.reinforce.cells import block_volume, block_volume_gradient
from stressform.methods.reinforce.global_local import _Global, optimize_cells

HERE = Path(__file__).resolve().parent
E, SIGMA0, HMAX, L, Q = 2e9, 30e6, 0.03, 0.3, 2e4


def plate(n):
    V, F = rectangle_mesh(L, L, n, n)
    edge = (V[:, 0] < 1e-9) | (V[:, 0] > L - 1e-9) | (V[:, 1] < 1e-9) | (V[:, 1] > L - 1e-9)
    fixed = np.zeros((len(V), 3), bool)
    fixed[edge] = True
    A = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    f = np.zeros((len(V), 3))
    f[:, 2] = -Q * np.bincount(F.ravel(), np.repeat(A / 3, 3), minlength=len(V))
    return V, F, fixed, f


def slsqp(V, F, fixed, f, max_iterations=300):
    g = _Global(V, F, fixed, f[None], E, 0.0, 0.3, HMAX, 1e-6, "auto")
    m = len(F)
    a, lengths = g.a, g.lengths

    def split(x):
        return x[:3 * m].reshape(m, 3), x[3 * m:].reshape(m, 3) * HMAX

    def volume(x):
        y, h = split(x)
        return float(block_volume(lengths, y * a, h).sum()) / scale

    def volume_grad(x):
        y, h = split(x)
        dw, dh = block_volume_gradient(lengths, y * a, h)
        return np.concatenate([(dw * a).ravel(), (dh * HMAX).ravel()]) / scale

    def stress(x):
        y, h = split(x)
        U = g.solve((y * a).ravel(), h.ravel())
        _, _, r = g.forces_and_ratio(U, (y * a).ravel(), h.ravel(), SIGMA0)
        return y.ravel() * (1.0 - r)

    cell_sum = {"type": "ineq", "fun": lambda x: 1.0 - split(x)[0].sum(axis=1)}
    x0 = np.concatenate([np.full(3 * m, 1 / 3), np.ones(3 * m)])
    scale = float(block_volume(lengths, a / 3, np.full((m, 3), HMAX)).sum())
    t0 = time.perf_counter()
    res = minimize(volume, x0, jac=volume_grad, method="SLSQP", bounds=[(0, 1)] * (6 * m),
                   constraints=[cell_sum, {"type": "ineq", "fun": stress}],
                   options={"maxiter": max_iterations, "ftol": 1e-9})
    y, h = split(res.x)
    # the design SLSQP ends at, checked as the local-global result is: worst stress of blocks with material
    U = g.solve((y * a).ravel(), h.ravel())
    _, _, r = g.forces_and_ratio(U, (y * a).ravel(), h.ravel(), SIGMA0)
    r = np.where((y * a).ravel() > 1e-4 * a.ravel(), r, 0.0)
    return {"volume": volume(res.x) * scale, "max_ratio": float(r.max()), "iterations": res.nit,
            "status": res.message, "time": time.perf_counter() - t0}


def main():
    rows = []
    for n in (3, 4, 6):
        V, F, fixed, f = plate(n)
        t0 = time.perf_counter()
        ours = optimize_cells(V, F, fixed, f, youngs_modulus=E, stress_limit=SIGMA0, max_height=HMAX)
        t_ours = time.perf_counter() - t0
        base = slsqp(V, F, fixed, f)
        rows.append(f"| {n}x{n} plate | {len(F)} | {3 * len(F) * 2} | {ours.volume * 1e6:.2f} | "
                    f"{np.nanmax(ours.stress_ratio):.4f} | {t_ours:.2f} | {base['volume'] * 1e6:.2f} | "
                    f"{base['max_ratio']:.4f} | {base['iterations']} | {base['time']:.1f} | "
                    f"{base['volume'] / ours.volume:.3f} | {base['status']} |")
        print(rows[-1], flush=True)
    head = ("| case | cells | variables | local-global volume cm³ | its max σ/σ0 | its time s | SLSQP volume cm³ | "
            "SLSQP max σ/σ0 | SLSQP iterations | SLSQP time s | SLSQP / local-global | SLSQP status |\n" + "|---" * 12 + "|")
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    text = (f"\n## Local-global vs SLSQP (problem 7, exact volume), {stamp} ({platform.node() or 'vm'}, "
            f"Python {platform.python_version()})\n\n{head}\n" + "\n".join(rows) + "\n")
    print(text)
    with open(HERE / "results" / "reinforce.md", "a") as fh:
        fh.write(text)


if __name__ == "__main__":
    main()
