"""Regenerate the meshes of the shipped examples (src/stressform/examples/*.obj).

Run: .venv/bin/python scripts/make_example_meshes.py
"""

from pathlib import Path

import numpy as np

from stressform.geometry.primitives import cylinder_patch_mesh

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
