"""What a slicer will meet in a printed mesh: its bodies, stray slivers, and the overhang area.

Geometry layer: pure functions of a triangle surface (any consistent length unit). Used by every
method's output writer (``workflow.base.write_part``) so the STL and 3MF hold exactly the design's
bodies and result.json's ``print`` block says what they hold (issue 23, class 6).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .booleans import from_manifold, to_manifold
from .topology import _edges_with_counts, _repeated_half_edges, connected_components_faces, face_areas, face_normals

#: A connected body whose enclosed volume is below this fraction of the whole mesh's is a stray
#: sliver of the boolean or the remeshing, not a part of the design: it is dropped from the printed
#: file. truss-bar-bending's truss.stl held a 4-face body of zero volume; a reinforced elbow's
#: union left eleven 2-28-face bodies of 0 to 0.007 mm3 (1.6e-7 of its 41 cm3), each smaller than
#: one nozzle line could print.
STRAY_VOLUME_RTOL = 1e-6

#: Rounds of :func:`float32_printable`: a capsule filling one pinch rarely makes another; past this the mesh is returned as it is and its
#: ``watertight`` flag says so.
PINCH_ROUNDS = 3

#: Facets of a pinch capsule's balls along a great circle (manifold3d rounds up to a multiple of 4).
PINCH_BALL_SEGMENTS = 12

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
    a, b, c = V[F[:, 0]] - o, V[F[:, 1]] - o, V[F[:, 2]] - o
    per_face = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    return label, np.bincount(label, weights=per_face)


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


def _weld_float32(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """``V`` rounded to float32 (what an STL stores) with the vertices that then coincide welded,
    triangles left with two equal corners dropped, and pairs of triangles on the same three
    vertices in opposite orders (a wall of no thickness) dropped; unreferenced vertices removed.
    Returns ``(V (n', 3) float64, F (m', 3) int64, merged vertex count)``."""
    V32 = np.asarray(V, dtype=np.float32).astype(np.float64)
    unique, inverse = np.unique(V32, axis=0, return_inverse=True)
    merged = len(V32) - len(unique)
    G = inverse.ravel()[np.asarray(F, dtype=np.int64)]
    G = G[(G[:, 0] != G[:, 1]) & (G[:, 1] != G[:, 2]) & (G[:, 0] != G[:, 2])]
    if merged and len(G):
        key = np.sort(G, axis=1)
        _, group, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        G = G[counts[group.ravel()] == 1]
    used, G = np.unique(G, return_inverse=True)
    return unique[used], G.reshape(-1, 3), int(merged)


def _pinch_edges(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(p, 2, 3) end points of the edges a slicer cannot read: more or fewer than two faces, or
    two faces running the same way (``F`` welded)."""
    E, _, counts = _edges_with_counts(F)
    bad = E[counts != 2]
    rep = np.sort(_repeated_half_edges(F), axis=1)
    bad = np.unique(np.vstack([bad, rep]), axis=0) if len(rep) else bad
    return V[bad]


def float32_printable(V: np.ndarray, F: np.ndarray, ball_radius: float) -> tuple[np.ndarray, np.ndarray, dict]:
    """A closed mesh as an STL stores it: float32 coordinates, coincident vertices welded, and
    still a closed 2-manifold where the float64 mesh was one.

    Booleans of many pieces (a truss's tubes, ribs on a wall) leave places where two sheets of the
    surface touch: near-tangent tubes whose vertices lie ~1e-8 of the size apart, so that in
    float32 two distinct edges become one edge of four faces (a slicer's "non-manifold edge").
    Such a place is a contact of two parts of the solid along a line: each such edge is filled
    with a capsule of radius ``ball_radius`` (the mesh's units; half a nozzle width is what a
    printer fuses anyway) around it, united by manifold3d, and the result rounded again (up to
    :data:`PINCH_ROUNDS` rounds).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
        Closed, outward-oriented surface.
    ball_radius : float
        Radius of the capsules that fill pinches, in the units of ``V``.

    Returns
    -------
    V : (n', 3) float64, exactly representable in float32
    F : (m', 3) int64
    info : dict
        ``merged`` (vertices welded by the rounding, last round), ``pinches_filled`` (edges filled),
        ``watertight`` (every edge of two faces running oppositely after the last round).
    """
    import manifold3d

    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    filled = 0
    for round_ in range(PINCH_ROUNDS + 1):
        Vw, Fw, merged = _weld_float32(V, F)
        pinches = _pinch_edges(Vw, Fw) if len(Fw) else np.zeros((0, 2, 3))
        if len(pinches) == 0 or round_ == PINCH_ROUNDS:
            break
        try:
            solid = to_manifold(V, F, "printed mesh")
        except InputError:                # not a closed manifold before rounding: nothing to unite with
            break
        ball = manifold3d.Manifold.sphere(float(ball_radius), PINCH_BALL_SEGMENTS)
        capsules = [manifold3d.Manifold.batch_hull([ball.translate(tuple(map(float, p))),
                                                    ball.translate(tuple(map(float, q)))]) for p, q in pinches]
        V, F = from_manifold(manifold3d.Manifold.batch_boolean([solid] + capsules, manifold3d.OpType.Add))
        filled += len(pinches)
    watertight = bool(len(Fw)) and len(pinches) == 0
    return Vw, Fw, {"merged": merged, "pinches_filled": filled, "watertight": watertight}
