"""The printable solid of a truss: a cylinder per member, a sphere per node, one manifold union.

Paper 004 §5 replaces every segment of the truss graph with a triangulated cylinder and takes the
union with libigl's robust booleans; here the union is manifold3d's (exact predicates with symbolic
perturbation, so coincident and tangent pieces still give an oriented 2-manifold), each member has
its own radius, and a sphere at every node rounds the joints so that members of different radii
and directions meet without notches.

Facet convention: the polygonal pieces keep the volume of the round ones they stand for. A member
of radius ``r`` becomes a prism on a regular ``segments``-gon of the same area as the circle
(circumradius ``r sqrt(2 pi / (n sin(2 pi / n)))``, 1.3% above ``r`` at n = 16, inradius 0.6%
below), and a node sphere is scaled so that its geodesic polyhedron has the volume of the ball. The
printed volume therefore matches ``pi r^2 l`` of :mod:`stressform.methods.truss.sizing` up to the
joints.
"""

from __future__ import annotations

import logging

import numpy as np

from stressform.errors import InputError
from stressform.geometry.booleans import from_manifold, to_manifold

logger = logging.getLogger(__name__)

#: Members shorter than this fraction of the bounding-box diagonal of the nodes are dropped as
#: zero-length (a duplicate node pair, or one contracted by simplification): they add nothing to
#: the union that the node sphere does not.
ZERO_LENGTH_RTOL = 1e-9

#: Fewest facets around a member.
MIN_SEGMENTS = 3


def _manifold3d():
    try:
        import manifold3d
    except ImportError as exc:   # pragma: no cover - a core dependency
        raise ImportError("the truss solid needs manifold3d: pip install manifold3d") from exc
    return manifold3d


def _check_arrays(nodes, edges, radii, node_radius):
    nodes = np.asarray(nodes, dtype=np.float64)
    edges = np.asarray(edges)
    if nodes.ndim != 2 or nodes.shape[1] != 3:
        raise InputError(f"truss nodes must have shape (k, 3), got {nodes.shape}")
    if edges.ndim != 2 or edges.shape[1] != 2 or not (edges.size == 0 or np.issubdtype(edges.dtype, np.integer)):
        raise InputError(f"truss edges must be integers of shape (e, 2), got {edges.dtype} {edges.shape}")
    edges = edges.astype(np.int64)
    if edges.size and (edges.min() < 0 or edges.max() >= len(nodes)):
        raise InputError(f"truss edges refer to nodes outside 0..{len(nodes) - 1}")
    bad = np.flatnonzero(~np.isfinite(nodes).all(axis=1))
    if bad.size:
        raise InputError(f"truss node {bad[0]} has a non-finite position {nodes[bad[0]].tolist()}")
    radii = np.asarray(radii, dtype=np.float64)
    if radii.shape != (len(edges),):
        raise InputError(f"truss radii must have shape ({len(edges)},), got {radii.shape}")
    bad = np.flatnonzero(~(np.isfinite(radii) & (radii >= 0)))
    if bad.size:
        raise InputError(f"truss member {bad[0]} has radius {radii[bad[0]]!r}: radii must be finite and >= 0")
    if node_radius is not None:
        node_radius = np.asarray(node_radius, dtype=np.float64)
        if node_radius.shape != (len(nodes),):
            raise InputError(f"node_radius must have shape ({len(nodes)},), got {node_radius.shape}")
        bad = np.flatnonzero(~(np.isfinite(node_radius) & (node_radius >= 0)))
        if bad.size:
            raise InputError(f"node {bad[0]} has radius {node_radius[bad[0]]!r}: node radii must be finite and >= 0")
    return nodes, edges, radii, node_radius


def _perpendicular_frames(directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (e, 3) ``a, b`` with ``(a, b, d)`` right-handed orthonormal for unit ``d`` (e, 3)."""
    axis = np.zeros_like(directions)
    axis[np.arange(len(directions)), np.argmin(np.abs(directions), axis=1)] = 1.0
    a = axis - np.sum(axis * directions, axis=1)[:, None] * directions
    a /= np.linalg.norm(a, axis=1)[:, None]
    return a, np.cross(directions, a)


def largest_member_radius(n_nodes: int, edges: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Largest radius (n_nodes,) of the members (edges (e, 2), radii (e,)) at each node; 0 at nodes
    without members: the default node-sphere radius of a truss solid."""
    out = np.zeros(n_nodes)
    np.maximum.at(out, np.asarray(edges).ravel(), np.repeat(np.asarray(radii, dtype=np.float64), 2))
    return out


def truss_members(nodes: np.ndarray, edges: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Indices (m,) of the members that :func:`truss_solid` builds: positive radius, nonzero length."""
    nodes, edges, radii, _ = _check_arrays(nodes, edges, radii, None)
    lengths = np.linalg.norm(nodes[edges[:, 1]] - nodes[edges[:, 0]], axis=1)
    diagonal = float(np.linalg.norm(np.ptp(nodes, axis=0))) if len(nodes) else 0.0
    return np.flatnonzero((radii > 0) & (lengths > ZERO_LENGTH_RTOL * diagonal))


def _mesh_arrays(manifold) -> tuple[np.ndarray, np.ndarray]:
    return from_manifold(manifold)


def _to_manifold(V, F, what: str):
    return to_manifold(V, F, what)


def truss_solid(nodes: np.ndarray, edges: np.ndarray, radii: np.ndarray, node_radius: np.ndarray | None = None,
                segments: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Watertight triangle mesh of the union of member cylinders and node spheres (paper 004 §5).

    Parameters
    ----------
    nodes : (k, 3) float64
        Node positions.
    edges : (e, 2) int64
        Members; those of zero length (below ``ZERO_LENGTH_RTOL`` of the bounding-box diagonal) or
        zero radius are dropped.
    radii : (e,) float64
        Member radii (same unit as ``nodes``), >= 0.
    node_radius : (k,) float64, optional
        Sphere radius per node; 0 gives no sphere. Default: the largest radius of the members kept
        at that node (no sphere at nodes without members).
    segments : int
        Facets around a member; the node spheres use the same count along a great circle
        (manifold3d rounds it up to a multiple of 4).

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64
        Closed, oriented 2-manifold, triangles counter-clockwise seen from outside (outward normals);
        empty arrays for a truss with no member and no sphere.

    Raises
    ------
    InputError
        For non-finite or negative input, bad shapes or ``segments < 3``.
    """
    nodes, edges, radii, node_radius = _check_arrays(nodes, edges, radii, node_radius)
    if int(segments) != segments or segments < MIN_SEGMENTS:
        raise InputError(f"segments must be an integer >= {MIN_SEGMENTS}, got {segments!r}")
    segments = int(segments)
    m3d = _manifold3d()
    kept = truss_members(nodes, edges, radii)
    if kept.size < len(edges):
        logger.info("truss solid: dropped %d zero-length or zero-radius members", len(edges) - kept.size)
    edges, radii = edges[kept], radii[kept]
    if node_radius is None:
        node_radius = largest_member_radius(len(nodes), edges, radii)
    start, end = nodes[edges[:, 0]], nodes[edges[:, 1]]
    delta = end - start
    lengths = np.linalg.norm(delta, axis=1)
    direction = delta / lengths[:, None]
    a, b = _perpendicular_frames(direction)
    # template prism: height 1 along z, circumradius chosen for the circle's area
    area_radius = np.sqrt(2.0 * np.pi / (segments * np.sin(2.0 * np.pi / segments)))
    prism = m3d.Manifold.cylinder(1.0, area_radius, area_radius, segments)
    ball = m3d.Manifold.sphere(1.0, segments)
    ball = ball.scale([(4.0 * np.pi / 3.0 / ball.volume()) ** (1.0 / 3.0)] * 3)
    # one 3 x 4 affine map per piece: columns = images of the template's x, y, z and the origin
    member_maps = np.stack([radii[:, None] * a, radii[:, None] * b, lengths[:, None] * direction, start], axis=2)
    with_sphere = np.flatnonzero(node_radius > 0)
    sphere_maps = np.zeros((with_sphere.size, 3, 4))
    sphere_maps[:, :, :3] = node_radius[with_sphere, None, None] * np.eye(3)
    sphere_maps[:, :, 3] = nodes[with_sphere]
    pieces = [prism.transform(M) for M in member_maps] + [ball.transform(M) for M in sphere_maps]
    if not pieces:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    solid = m3d.Manifold.batch_boolean(pieces, m3d.OpType.Add)
    status = solid.status()
    if status != m3d.Error.NoError:   # pragma: no cover - manifold3d guarantees a manifold result
        raise RuntimeError(f"manifold3d union of the truss failed: {status.name}")
    return _mesh_arrays(solid)


def shell_union(V_truss: np.ndarray, F_truss: np.ndarray, V_skin: np.ndarray, F_skin: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Union of a truss solid with a closed skin solid (e.g. the part's outer wall, offset inwards).

    Parameters
    ----------
    V_truss, F_truss : (n, 3) float64, (m, 3) int64
        Closed oriented mesh, e.g. from :func:`truss_solid`.
    V_skin, F_skin : (p, 3) float64, (q, 3) int64
        Closed oriented mesh of the skin (a shell solid with its inner and outer walls).

    Returns
    -------
    V, F : closed oriented 2-manifold, outward normals.

    Raises
    ------
    InputError
        If either mesh is not a closed oriented 2-manifold.
    """
    m3d = _manifold3d()
    truss = _to_manifold(V_truss, F_truss, "truss mesh")
    skin = _to_manifold(V_skin, F_skin, "skin mesh")
    return _mesh_arrays(m3d.Manifold.batch_boolean([truss, skin], m3d.OpType.Add))
