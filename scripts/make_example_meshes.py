"""Regenerate the meshes of the shipped examples (src/stressform/examples/*.obj).

Run: .venv/bin/python scripts/make_example_meshes.py
"""

from pathlib import Path

import numpy as np

from stressform.geometry.primitives import bracelet_mesh, cylinder_patch_mesh, elbow_mesh, table_mesh

HERE = Path(__file__).resolve().parents[1] / "src" / "stressform" / "examples"


def write_obj(path: Path, V: np.ndarray, F: np.ndarray, header: str) -> None:
    lines = [f"# {header}"]
    lines += [f"v {x:.10g} {y:.10g} {z:.10g}" for x, y, z in V]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    path.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    # Scordelis-Lo roof quarter (R = 25, half-length 25, 40 deg), 32 x 32 quads split in two.
    V, F = cylinder_patch_mesh(25.0, 25.0, 40.0, 32, 32)
    write_obj(HERE / "scordelis-lo.obj", V, F, "Scordelis-Lo roof, quarter model, 32x32x2 triangles (stressform)")

    # Bracelet of paper 003 (Table 2: 123 x 43 x 116 mm, axis along y, gap of 28 mm at +x):
    # 159 x 20 quads split in two = 6,360 triangles, as in the paper's Table 3.
    V, F = bracelet_mesh(159, 20)
    write_obj(HERE / "bracelet.obj", V, F,
              f"Bracelet (paper 003), 123 x 43 x 116 mm, {len(F)} triangles (stressform)")

    # Table of paper 003 (Table 2: 136 x 88 x 42 mm): top and four side panels with filleted cut-outs
    # (14 mm legs and apron), 24 divisions across the top's short side: 3,392 triangles
    # (table_mesh(48) gives 13,288, near the paper's 12,768).
    V, F = table_mesh(24)
    write_obj(HERE / "table.obj", V, F,
              f"Table (paper 003), 136 x 88 x 42 mm, top and side panels with leg cut-outs, {len(F)} triangles (stressform)")

    # The pipe elbow of reinforce's pipe.toml (paper 001's pipe): radius 25 mm, bend radius 60 mm,
    # 30 mm straight runs, 52 points around x 51 rings along. (pipe-straight.obj is
    # pipe_mesh(40, 150, 48, 36), written at full precision.)
    V, F = elbow_mesh(25.0, 60.0, 30.0, 52, 51)
    write_obj(HERE / "pipe.obj", V, F, f"Pipe elbow (reinforce), r 25 mm, bend radius 60 mm, {len(F)} triangles (stressform)")
