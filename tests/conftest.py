"""Shared test fixtures: paths to ../shared/meshes and small problem-file writers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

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
