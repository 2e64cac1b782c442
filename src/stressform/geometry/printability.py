"""What a slicer will meet in a printed mesh: its bodies, stray slivers, and the overhang area.

Geometry layer: pure functions of a triangle surface (any consistent length unit). Used by every
method's output writer (``workflow.base.write_part``) so the STL and 3MF hold exactly the design's
bodies and result.json's ``print`` block says what they hold (issue 23, class 6).
"""

from __future__ import annotations

import numpy as np

from .topology import _signed_volumes6, connected_components_faces, face_areas, face_normals

#: A connected body whose enclosed volume is below this fraction of the whole mesh's is a stray
#: sliver of the boolean or the remeshing, not a part of the design: it is dropped from the printed
#: file. truss-bar-bending's truss.stl held a 4-face body of zero volume; a reinforced elbow's
#: union left eleven 2-28-face bodies of 0 to 0.007 mm3 (1.6e-7 of its 41 cm3), each smaller than
#: one nozzle line could print.
STRAY_VOLUME_RTOL = 1e-6

#: Rounds of :func:`float32_printable`: each moves the j-th of every group of vertices that float32
#: rounds onto one point by j steps, then looks again (a moved vertex may meet another; one round
#: has separated every shipped part, the beetle's groups of up to 15 included).
FLOAT32_SEPARATION_ROUNDS = 8

#: Faces whose lowest point is within this fraction of the part's height along the build direction
#: of its lowest point lie on the bed: they face down but need no support.
BED_RTOL = 1e-6


def bodies(F: np.ndarray) -> np.ndarray:
    """(m,) int64 body label of every face: faces joined through shared vertices (a slicer prints
    bodies that touch at a vertex as one)."""
    return connected_components_faces(F, connectivity="vertex")


def _body_volumes(V: np.ndarray, F: np.ndarray, connectivity: str = "vertex") -> tuple[np.ndarray, np.ndarray]:
    """(m,) body label of every face (faces joined by ``connectivity``, "vertex" or "edge") and
    (bodies,) each body's signed enclosed volume (the divergence theorem per face about the mesh's
    bounding-box centre, summed per body)."""
    label = connected_components_faces(F, connectivity=connectivity)
    if len(F) == 0:
        return label, np.zeros(0)
    V = np.asarray(V, dtype=np.float64)
    o = 0.5 * (V.min(axis=0) + V.max(axis=0))
    return label, np.bincount(label, weights=_signed_volumes6(V, F, o) / 6.0)


def body_counts(V: np.ndarray, F: np.ndarray) -> tuple[int, int]:
    """(bodies, cavities) of a closed outward-oriented mesh: its connected components of positive
    enclosed volume, and those of negative volume -- inner sheets facing a void inside a body (a
    bubble the union left in the bowl's walls: 16 faces, -0.14 mm3), which are not separate pieces."""
    _, vol = _body_volumes(V, np.asarray(F, dtype=np.int64))
    return int((vol > 0).sum()), int((vol < 0).sum())


def drop_stray_bodies(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, int]:
    """``F`` without its stray bodies (|enclosed volume| <= STRAY_VOLUME_RTOL x the mesh's) and how
    many were dropped. Bodies here are faces joined through edges, so a sliver that touches the
    part at one vertex (arora-holey-pillar's union left a 10-face one of 1e-14 m3) is still a stray. V (n, 3), F (m, 3); vertices are kept (unreferenced ones are harmless to
    STL and 3MF writers, which write faces)."""
    F = np.asarray(F, dtype=np.int64)
    if len(F) == 0:
        return F, 0
    label, vol = _body_volumes(V, F, connectivity="edge")
    if len(vol) == 1:
        return F, 0
    stray = np.abs(vol) <= STRAY_VOLUME_RTOL * max(abs(float(vol.sum())), float(np.abs(vol).max()))
    if stray.all():
        return F, 0
    return F[~stray[label]], int(stray.sum())


def overhang(V: np.ndarray, F: np.ndarray, build_direction, angle_deg: float = 45.0) -> dict:
    """Area of the faces that lean more than ``angle_deg`` from the build direction over empty space.

    A face overhangs when its outward normal points down, within ``90 - angle_deg`` degrees of
    ``-build_direction`` (n . d < -sin(angle)), and it does not lie on the bed (its lowest point
    above the part's lowest point by more than BED_RTOL of the part's height). Returns
    ``{"area", "total_area", "fraction", "lowest_at"}`` in V's units (squared), ``lowest_at`` the
    height along d of the bed plane.
    """
    d = np.asarray(build_direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    V, F = np.asarray(V, np.float64), np.asarray(F, np.int64)
    area = face_areas(V, F)
    n = face_normals(V, F)
    height = V @ d
    low, span = float(height.min()), float(np.ptp(height)) or 1.0
    on_bed = height[F].max(axis=1) <= low + BED_RTOL * span
    down = n @ d < -np.sin(np.radians(angle_deg))
    hang = down & ~on_bed
    total = float(area.sum())
    return {"area": float(area[hang].sum()), "total_area": total,
            "fraction": float(area[hang].sum() / total) if total > 0 else 0.0, "lowest_at": low}


def float32_printable(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
    """A closed mesh as an STL stores it -- float32 coordinates -- with every vertex still at a
    point of its own, so that a reader welding vertices by position gets back this mesh's topology.

    Booleans of many pieces (a truss's tubes, ribs on a wall) leave places where two sheets of the
    surface pass within ~1e-6 of the part's size of each other (near-tangent tubes, a rib's face
    on the skin's). Rounded to float32 their vertices fall onto the same points, and a slicer (or
    trimesh) welds two distinct edges into one edge of four faces, "non-manifold", or collapses
    triangles. Here each vertex that rounding would put onto another's point is moved instead by
    float32 steps per coordinate, towards where it lies in float64 -- the j-th of a group by j
    steps, since a boolean's pinch leaves groups of vertices at one float64 point (the beetle's
    ribs: up to 13) -- so the sheets stay apart on the sides they were on, by a few 1e-6 of the size.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
        Surface (its faces unchanged).

    Returns
    -------
    V : (n, 3) float64, exactly representable in float32, rows distinct
    F : (m, 3) int64, the input faces
    info : dict
        ``separated`` (vertices moved off a shared float32 point), ``watertight`` (of the mesh a
        reader gets by welding the float32 points: no face collapsed, every edge of two faces
        running oppositely).
    """
    from .intersect import is_watertight

    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    V32 = V.astype(np.float32)
    toward = np.where(V >= V32.astype(np.float64), np.float32(np.inf), np.float32(-np.inf))
    moved = np.zeros(len(V), dtype=bool)
    for rounds in range(FLOAT32_SEPARATION_ROUNDS + 1):
        _, inverse, counts = np.unique(V32, axis=0, return_inverse=True, return_counts=True)
        inverse = inverse.ravel()                # the last one is the point of each vertex a reader welds
        if counts.max(initial=1) == 1 or rounds == FLOAT32_SEPARATION_ROUNDS:
            break
        # the j-th vertex (by index) of each group sharing a point moves j float32 steps: a
        # boolean's pinch leaves up to ~15 vertices at one float64 point, all moving the same way
        order = np.argsort(inverse, kind="stable")
        start = np.concatenate([[0], np.cumsum(counts)[:-1]])
        rank = np.empty(len(V), np.int64)
        rank[order] = np.arange(len(V)) - start[inverse[order]]
        for step in range(1, int(rank.max()) + 1):
            go = rank >= step
            V32[go] = np.nextafter(V32[go], toward[go])
        moved |= rank > 0
    welded = inverse[F]                          # the faces as a reader's weld gives them
    collapsed = (welded[:, 0] == welded[:, 1]) | (welded[:, 1] == welded[:, 2]) | (welded[:, 0] == welded[:, 2])
    return V32.astype(np.float64), F, {"separated": int(moved.sum()),
                                       "watertight": bool(not collapsed.any() and is_watertight(welded))}
