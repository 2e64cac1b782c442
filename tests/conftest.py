"""Shared test fixtures: paths to ../shared/meshes, small problem-file writers, and the
comparison of numba kernels with their numpy references."""

from __future__ import annotations

import os

# MKL's reproducible mode (CNR), before anything loads MKL: PARDISO's threaded factorization is then
# bitwise repeatable, so the shipped examples' figures can be compared with the values stored in
# tests/data/example_metrics.json to 1e-9 (README "Dependencies"). A user's runs keep MKL's default.
os.environ.setdefault("MKL_CBWR", "AUTO")
os.environ.setdefault("MKL_DYNAMIC", "FALSE")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED_MESHES = REPO.parent / "shared" / "meshes"


def shared_mesh(name: str) -> Path:
    """Path of a mesh in ../shared/meshes, or skip the test with the reason."""
    p = SHARED_MESHES / name
    if not p.is_file():
        pytest.skip(f"{p} not found: the shared test meshes live in ../shared/meshes beside the repository")
    return p


def write_obj(path: Path, V: np.ndarray, F: np.ndarray) -> Path:
    lines = [f"v {x:.12g} {y:.12g} {z:.12g}" for x, y, z in V]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    path.write_text("\n".join(lines) + "\n")
    return path


def ring_crease(slope=0.6, n=40):
    """A 2 x 2 plate (h = 2 / n) with a sharp circular valley of radius 0.5: z = slope |r - 0.5|;
    (V, F, r) with r each vertex's distance from the axis."""
    from stressform.geometry.primitives import rectangle_mesh

    V, F = rectangle_mesh(2.0, 2.0, n, n)
    V = np.c_[V, np.zeros(len(V))] if V.shape[1] == 2 else np.asarray(V, float)
    V[:, :2] -= 1.0
    r = np.linalg.norm(V[:, :2], axis=1)
    V[:, 2] = slope * np.abs(r - 0.5)
    return V, F, r


def plate_problem(tmp_path: Path, extra: str = "", force: float = -5.0, mesh=None,
                  load_select: str = '{ extreme = { axis = "x", side = "max", tol = 0.01 } }') -> Path:
    """``tmp_path/plate.toml``: a 100 x 20 mm ABS plate (20 x 4 cells, 2 mm wall), clamped at x = 0,
    ``force`` N down on its tip edge; ``extra`` is appended (further tables). ``mesh`` (V, F) in mm
    replaces the plate (clamped at its least x), ``load_select`` the tip edge as the load's faces."""
    from stressform.geometry.primitives import rectangle_mesh

    if mesh is None:
        V, F = rectangle_mesh(100.0, 20.0, 20, 4)
        V = np.c_[V, np.zeros(len(V))] if V.shape[1] == 2 else V
    else:
        V, F = mesh
    write_obj(tmp_path / "plate.obj", V, F)
    (tmp_path / "plate.toml").write_text(f"""
[geometry]
mesh = "plate.obj"
kind = "shell"
units = "mm"
thickness = 2.0
[material]
preset = "ABS"
[[supports]]
name = "root"
select = {{ extreme = {{ axis = "x", side = "min", tol = 0.01 }} }}
fix = "all"
[[loads]]
name = "tip"
select = {load_select}
force = [0, 0, {force}]
{extra}
""")
    return tmp_path / "plate.toml"


def thickness_plate_problem(tmp_path: Path, max_stress: float, extra: str = "") -> Path:
    """The plate of :func:`plate_problem` with ``[optimize]`` method thickness at ``max_stress``;
    ``extra`` lines are added to its [optimize] table."""
    return plate_problem(tmp_path, f"[optimize]\nmethod = \"thickness\"\nmax_stress = {max_stress}\n{extra}")


#: Numba kernels vs their numpy reference, relative to each element's largest entry.
KERNEL_RTOL = 1e-12


def assert_rel_close(actual, reference, rtol=KERNEL_RTOL):
    """Per element: max |actual - reference| <= rtol * max |reference|."""
    a = np.asarray(actual).reshape(len(reference), -1)
    r = np.asarray(reference).reshape(len(reference), -1)
    err = np.abs(a - r).max(axis=1) / np.abs(r).max(axis=1)
    assert err.max() <= rtol, f"relative error {err.max():.3g} at element {err.argmax()}"


def printed_output_problems(out: Path, result: dict, problem) -> list[str]:
    """What is wrong with a run's printed part files (issue 23 class 6 acceptance), empty if nothing:
    the STL and its 3MF twin both exist, are watertight and hold ``result["print"]["bodies"]`` bodies
    (one unless the example states otherwise), are 0644, the 3MF declares the problem's units, and
    both lie in the problem's units (their bounding-box diagonal within 0.5-2x the input mesh's,
    a 25.4x or 1000x unit mix-up is far outside). Read with trimesh, an independent reader."""
    import stat

    import trimesh

    from stressform.geometry.mesh_io import read_mesh
    from stressform.units import UNITS_3MF

    bad = []
    outputs = result.get("outputs", {})
    given = read_mesh(problem.mesh_path)
    size = float(np.linalg.norm(np.ptp(np.asarray(given.vertices) * problem.scale, axis=0)))
    for key in ("mesh", "mesh_3mf"):
        path = out / outputs.get(key, "")
        if key not in outputs or not path.is_file():
            bad.append(f"{key}: missing")
            continue
        mode = stat.S_IMODE(path.stat().st_mode)
        if mode != 0o644:
            bad.append(f"{key}: mode {oct(mode)}")
        mesh = trimesh.load(path, force="mesh", process=True)
        if not mesh.is_watertight:
            bad.append(f"{key}: not watertight")
        want = result.get("print", {}).get("bodies", 1)
        solid = sum(1 for piece in mesh.split(only_watertight=False) if piece.volume > 0)   # cavities aside
        if solid != want:
            bad.append(f"{key}: {solid} bodies, result.json says {want}")
        ratio = float(np.linalg.norm(mesh.extents)) / size
        if not 0.5 <= ratio <= 2.0:
            bad.append(f"{key}: bounding-box diagonal {ratio:.3g} x the input mesh's (units?)")
        if key == "mesh_3mf":
            declared = read_mesh(path).unit
            if declared != UNITS_3MF[problem.units]:
                bad.append(f"{key}: declares unit {declared!r}, the problem's is {UNITS_3MF[problem.units]!r}")
    return bad
