"""Rigid-body modes, and the rigid-body motions that the supports leave free, named in words.

A rigid motion of a connected body is ``u(p) = t + w x (p - c)`` (translation ``t``, infinitesimal
rotation ``w`` about a centre ``c``), and on shell nodes also the rotation DOFs ``theta = w``. The
supports stop it when every constrained DOF of the motion is zero. For each connected component of
the mesh the constrained rows of its six rigid-body modes form a matrix ``R`` (m, 6); the null space
of ``R`` is the set of motions the supports do not stop. Checking this before the solve turns a
singular stiffness matrix into a message that names the free translation or the rotation axis.

Internally the modes are written in scaled form so that all entries are dimensionless and O(1):
the rotation is ``omega = w L`` with ``L`` the RMS distance of the component's nodes from their
centroid, displacement rows read ``t - [(p - c) / L]_x omega`` and rotation-DOF rows (scaled by
``L``) read ``omega``. The rank decision is then independent of the units and size of the mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components as _graph_components

from stressform.errors import UnsolvableError

#: Relative tolerance on the singular values of the scaled constraint matrix ``R`` (entries O(1)):
#: singular values below ``RIGID_NULL_RTOL * s_max`` are null. Far above the round-off of a 6-column
#: SVD (~1e-15 sqrt(m)), far below what real supports give: two pins a distance ``d`` apart stop the
#: rotations across their line with singular values ~ d / L, so pins closer than ~1e-9 L count as
#: one point.
RIGID_NULL_RTOL = 1e-9

#: A direction counts as axis-aligned (printed "along x") when its largest component exceeds
#: ``1 - AXIS_TOL`` in absolute value; components below ``AXIS_TOL`` are printed as 0.
AXIS_TOL = 1e-9

#: A rotation whose translation along its own axis exceeds ``PITCH_RTOL * L`` per radian is reported
#: as a screw motion (the supports couple turning and sliding, e.g. skewed rollers).
PITCH_RTOL = 1e-6

#: A constrained node within ``ON_AXIS_RTOL * L`` of a computed rotation axis is taken to lie on it
#: and named as the axis point (the axis itself is computed to ~1e-12 L; a pinned node on a free
#: axis lies on it exactly).
ON_AXIS_RTOL = 1e-6

#: Most motions named in the message of :func:`check_supported`.
MAX_REPORTED_MOTIONS = 3

_AXIS_NAMES = "xyz"


@dataclass
class FreeMotion:
    """One rigid-body motion that the supports leave free.

    Attributes
    ----------
    component : int
        Label of the connected component (as in :func:`connected_components`).
    kind : str
        ``"translation"``, ``"rotation"`` or ``"screw"`` (rotation coupled with a slide along its axis).
    direction : (3,) float64
        Unit translation direction, or unit rotation axis direction (sign: largest component > 0).
    point : (3,) float64 or None
        A point of the rotation axis: a constrained node on the axis if there is one (the one
        nearest the component's centroid), else the axis point nearest the centroid. None for
        translations.
    pitch : float
        Slide along the axis per radian (length units); 0 for pure rotations and translations.
    """

    component: int
    kind: str
    direction: np.ndarray
    point: np.ndarray | None = None
    pitch: float = 0.0

    def describe(self, length: float = 1.0) -> str:
        """The motion in words, e.g. ``"free rotation about the axis through (0, 0, 0) along [0, 0, 1]"``.

        ``length`` is the size of the part: coordinates below ``AXIS_TOL * length`` print as 0.
        """
        if self.kind == "translation":
            return f"free translation along {_direction_words(self.direction)}"
        axis = f"the axis through {_coordinates(self.point, length)} along {_vector(self.direction)}"
        if self.kind == "screw":
            return f"free screw motion about {axis} (pitch {_number(self.pitch, length)} per radian)"
        return f"free rotation about {axis}"


def rigid_body_modes(points: np.ndarray, dofs_per_node: int) -> np.ndarray:
    """The six rigid-body modes of a set of nodes, for an AMG near-null-space.

    Parameters
    ----------
    points : (n, 3) float64
        Node coordinates.
    dofs_per_node : {3, 6}
        3: ``[ux, uy, uz]`` per node (solids); 6: ``[ux, uy, uz, rx, ry, rz]`` (shells).

    Returns
    -------
    modes : (n * dofs_per_node, 6) float64
        Node-major DOF order. Columns 0-2: unit translations along x, y, z. Columns 3-5:
        infinitesimal rotations about the x, y, z axes through the centroid of ``points``,
        ``u = e_k x (p - c)``, with rotation DOFs ``[rx, ry, rz] = e_k`` for 6 DOFs per node. Each
        column is scaled to unit 2-norm. Restrict the rows to the free DOFs before handing them to
        AMG.
    """
    points = _as_points(points)
    _check_dofs_per_node(dofs_per_node)
    n = len(points)
    r = points - points.mean(axis=0) if n else points
    modes = np.zeros((n, dofs_per_node, 6))
    modes[:, 0:3, 0:3] = np.eye(3)
    modes[:, 0:3, 3:6] = -cross_matrices(r)        # e_k x r = -[r]_x e_k
    if dofs_per_node == 6:
        modes[:, 3:6, 3:6] = np.eye(3)
    modes = modes.reshape(n * dofs_per_node, 6)
    norms = np.linalg.norm(modes, axis=0)
    return modes / np.where(norms > 0, norms, 1.0)


def connected_components(n_nodes: int, elements) -> tuple[np.ndarray, np.ndarray]:
    """Connected components of a mesh (nodes that share elements, transitively).

    Parameters
    ----------
    n_nodes : int
    elements : (m, k) int64, or a sequence of such arrays (mixed element types)
        Node indices of each element.

    Returns
    -------
    labels : (n_nodes,) int64
        Component of each node. Components with elements are labelled ``0 .. c-1`` in the order of
        their lowest node index; each node in no element gets a label of its own, ``>= c``, to be
        ignored by callers.
    used : (n_nodes,) bool
        True for nodes of at least one element.
    """
    blocks = _element_blocks(elements, n_nodes)
    used = np.zeros(n_nodes, dtype=bool)
    rows, cols = [], []
    for block in blocks:
        used[block.ravel()] = True
        if block.shape[1] > 1:   # a star from the first node of each element connects all its nodes
            rows.append(np.repeat(block[:, 0], block.shape[1] - 1))
            cols.append(block[:, 1:].ravel())
    rows = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
    cols = np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64)
    graph = sp.coo_matrix((np.ones(rows.size, dtype=np.int32), (rows, cols)), shape=(n_nodes, n_nodes)).tocsr()
    _, raw = _graph_components(graph, directed=False)
    raw_labels, first_node = np.unique(raw, return_index=True)
    # used components first, by lowest node; then the unused single nodes
    key = first_node + n_nodes * (~used[first_node])
    relabel = np.empty(raw_labels.size, dtype=np.int64)
    relabel[raw_labels[np.argsort(key, kind="stable")]] = np.arange(raw_labels.size)
    return relabel[raw], used


def free_motions(points: np.ndarray, elements, dofs_per_node: int,
                 constrained_dofs: np.ndarray) -> list[FreeMotion]:
    """Rigid-body motions of each connected component that the constrained DOFs do not stop.

    Parameters
    ----------
    points : (n, 3) float64
    elements : (m, k) int64 or a sequence of such arrays
    dofs_per_node : {3, 6}
    constrained_dofs : (n * dofs_per_node,) bool
        True for each DOF fixed by a support (node-major order, as :func:`rigid_body_modes`).

    Returns
    -------
    list of FreeMotion
        Per component (in label order): free translations (axis-aligned where possible), then free
        rotations. Empty when the supports stop every rigid motion. Nodes in no element are ignored.
    """
    return _free_motions(points, elements, dofs_per_node, constrained_dofs)[0]


def _free_motions(points, elements, dofs_per_node, constrained_dofs) -> tuple[list[FreeMotion], int, float]:
    """:func:`free_motions`, the number of components and the bounding-box diagonal of used nodes."""
    points = _as_points(points)
    _check_dofs_per_node(dofs_per_node)
    n = len(points)
    constrained = np.asarray(constrained_dofs, dtype=bool)
    if constrained.shape != (n * dofs_per_node,):
        raise ValueError(f"constrained_dofs must have shape ({n * dofs_per_node},), got {constrained.shape}")
    constrained = constrained.reshape(n, dofs_per_node)
    labels, used = connected_components(n, elements)
    n_components = int(labels[used].max()) + 1 if used.any() else 0
    order = np.argsort(labels, kind="stable")
    starts = np.searchsorted(labels[order], np.arange(n_components + 1))
    motions: list[FreeMotion] = []
    for label in range(n_components):
        nodes = order[starts[label]:starts[label + 1]]
        motions.extend(_component_motions(label, points[nodes], constrained[nodes]))
    return motions, n_components, (_size(points[used]) if used.any() else 1.0)


def free_rigid_motions(points: np.ndarray, elements, dofs_per_node: int,
                       constrained_dofs: np.ndarray) -> list[str]:
    """The free rigid-body motions in words (see :func:`free_motions` for the arguments).

    Returns
    -------
    list of str
        e.g. ``"free translation along x"``, ``"free rotation about the axis through (0, 0, 0)
        along [0, 0, 1]"``; prefixed ``"component k: "`` when the mesh has more than one connected
        component. Empty when the supports stop all motion.
    """
    motions, n_components, length = _free_motions(points, elements, dofs_per_node, constrained_dofs)
    several = n_components > 1
    return [(f"component {m.component}: " if several else "") + m.describe(length) for m in motions]


def check_supported(points: np.ndarray, elements, dofs_per_node: int, constrained_dofs: np.ndarray) -> None:
    """Raise if the supports leave any rigid-body motion free (arguments as :func:`free_motions`).

    Raises
    ------
    UnsolvableError
        ``"the supports leave the structure free to move: <up to MAX_REPORTED_MOTIONS motions>;
        add supports (fix more components or more vertices)"``.
    """
    words = free_rigid_motions(points, elements, dofs_per_node, constrained_dofs)
    if not words:
        return
    listed = "; ".join(words[:MAX_REPORTED_MOTIONS])
    if len(words) > MAX_REPORTED_MOTIONS:
        listed += f" (and {len(words) - MAX_REPORTED_MOTIONS} more)"
    raise UnsolvableError(f"the supports leave the structure free to move: {listed}; "
                          "add supports (fix more components or more vertices)")


def _component_motions(label: int, points: np.ndarray, constrained: np.ndarray) -> list[FreeMotion]:
    """Free motions of one connected component: ``points`` (p, 3), ``constrained`` (p, d) bool."""
    centre = points.mean(axis=0)
    length = float(np.sqrt(np.mean(np.sum((points - centre) ** 2, axis=1))))
    if length == 0.0:
        length = 1.0
    dofs_per_node = constrained.shape[1]
    has_support = constrained.any(axis=1)
    pinned = points[has_support]
    scaled = np.zeros((len(pinned), dofs_per_node, 6))   # scaled modes, supported nodes only
    scaled[:, 0:3, 0:3] = np.eye(3)
    scaled[:, 0:3, 3:6] = -cross_matrices((pinned - centre) / length)
    if dofs_per_node == 6:
        scaled[:, 3:6, 3:6] = np.eye(3)
    rows = scaled[constrained[has_support]]            # (m, 6) constrained rows
    null = _null_space(rows)                           # (6, r) orthonormal
    if null.shape[1] == 0:
        return []
    t_part, w_part = null[:3], null[3:]
    # Split the null space into pure translations (w = 0) and the rest.
    _, s, vt = np.linalg.svd(w_part, full_matrices=True)
    rank_w = int(np.sum(s > RIGID_NULL_RTOL))
    translation_coeffs = vt[rank_w:].T                 # (r, r - rank_w)
    rotation_coeffs = vt[:rank_w].T                    # (r, rank_w)
    translations = _canonical_basis(t_part @ translation_coeffs)   # (3, nt) orthonormal
    motions = [FreeMotion(label, "translation", d) for d in translations.T]
    if rank_w == 0:
        return motions
    rotation_vectors = null @ rotation_coeffs          # (6, rank_w)
    directions = _canonical_basis(w_part @ rotation_coeffs)
    for omega in directions.T:
        coeffs = np.linalg.lstsq(rotation_vectors[3:], omega, rcond=None)[0]
        t = rotation_vectors[:3] @ coeffs
        t = t - translations @ (translations.T @ t)    # drop free translations (keeps it in the null space)
        pitch = float(t @ omega)                       # slide per radian / L
        foot = centre + length * np.cross(omega, t)    # axis point nearest the centroid
        point = _support_on_axis(pinned, foot, omega, length)
        kind = "screw" if abs(pitch) > PITCH_RTOL else "rotation"
        motions.append(FreeMotion(label, kind, omega, point, pitch * length if kind == "screw" else 0.0))
    return motions


def _null_space(rows: np.ndarray) -> np.ndarray:
    """Orthonormal basis (6, r) of the null space of ``rows`` (m, 6), rank by RIGID_NULL_RTOL."""
    if rows.shape[0] == 0:
        return np.eye(6)
    if rows.shape[0] < 6:
        rows = np.vstack([rows, np.zeros((6 - rows.shape[0], 6))])
    _, s, vt = np.linalg.svd(rows, full_matrices=False)
    rank = int(np.sum(s > RIGID_NULL_RTOL * s[0]))
    return vt[rank:].T


def _canonical_basis(vectors: np.ndarray) -> np.ndarray:
    """Orthonormal basis (3, q) of span(``vectors`` (3, q)), axis-aligned where the span allows.

    Pivoted QR of the projector onto the span takes first the projection of the coordinate axis
    that lies most in the span; signs are chosen so that each vector's largest component is > 0.
    """
    q = vectors.shape[1]
    if q == 0:
        return np.zeros((3, 0))
    basis, _ = np.linalg.qr(vectors)
    projector = basis @ basis.T
    qr_q, _, _ = scipy.linalg.qr(projector, pivoting=True)
    out = qr_q[:, :q].copy()
    out[np.abs(out) < AXIS_TOL] = 0.0
    out /= np.linalg.norm(out, axis=0)
    signs = np.sign(out[np.argmax(np.abs(out), axis=0), np.arange(q)])
    out *= signs
    order = np.argsort(np.argmax(np.abs(out), axis=0), kind="stable")   # x-ish first, then y, z
    return out[:, order]


def _support_on_axis(pinned: np.ndarray, foot: np.ndarray, direction: np.ndarray, length: float) -> np.ndarray:
    """The constrained node on the axis (``foot``, ``direction``) nearest ``foot``, else ``foot``.

    ``pinned`` (p, 3) are the constrained nodes in node order; of equally near ones the first wins.
    """
    if len(pinned) == 0:
        return foot
    rel = pinned - foot
    off_axis = np.linalg.norm(rel - np.outer(rel @ direction, direction), axis=1)
    on_axis = np.flatnonzero(off_axis <= ON_AXIS_RTOL * length)
    if on_axis.size == 0:
        return foot
    along = np.abs(rel[on_axis] @ direction)
    best = on_axis[np.flatnonzero(along <= along.min() + ON_AXIS_RTOL * length)[0]]   # ties: lowest index
    return pinned[best].copy()


def cross_matrices(r: np.ndarray) -> np.ndarray:
    """Skew matrices (..., 3, 3) with ``[r]_x v = r x v`` for ``r`` (..., 3)."""
    r = np.asarray(r, dtype=np.float64)
    out = np.zeros(r.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -r[..., 2], r[..., 1]
    out[..., 1, 0], out[..., 1, 2] = r[..., 2], -r[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -r[..., 1], r[..., 0]
    return out


def _element_blocks(elements, n_nodes: int) -> list[np.ndarray]:
    if isinstance(elements, np.ndarray) or not isinstance(elements, (list, tuple)):
        elements = [elements]
    blocks = []
    for block in elements:
        block = np.asarray(block, dtype=np.int64)
        if block.ndim != 2:
            raise ValueError(f"elements must be (m, k) arrays, got shape {block.shape}")
        if block.size and (block.min() < 0 or block.max() >= n_nodes):
            raise ValueError(f"element node indices must lie in [0, {n_nodes}), got "
                             f"[{block.min()}, {block.max()}]")
        blocks.append(block)
    return blocks


def _as_points(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3), got {points.shape}")
    return points


def _check_dofs_per_node(dofs_per_node: int) -> None:
    if dofs_per_node not in (3, 6):
        raise ValueError(f"dofs_per_node must be 3 or 6, got {dofs_per_node}")


def _size(points: np.ndarray) -> float:
    """Bounding-box diagonal of ``points`` (1 if degenerate)."""
    diagonal = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))) if len(points) else 0.0
    return diagonal if diagonal > 0 else 1.0


def _number(value: float, length: float) -> str:
    if abs(value) < AXIS_TOL * length:
        value = 0.0
    return f"{value:.6g}"


def _coordinates(point: np.ndarray, length: float) -> str:
    return "(" + ", ".join(_number(v, length) for v in point) + ")"


def _vector(direction: np.ndarray) -> str:
    return "[" + ", ".join(_number(v, 1.0) for v in direction) + "]"


def _direction_words(direction: np.ndarray) -> str:
    k = int(np.argmax(np.abs(direction)))
    if abs(direction[k]) > 1.0 - AXIS_TOL:
        return _AXIS_NAMES[k]
    return _vector(direction)


def translational_supports(points: np.ndarray, elements: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """Fixed translations (n, 3) bool for a model with translational DOFs only, from fixed DOFs
    (n, 6) bool written for six DOFs per node (``[x, y, z, rx, ry, rz]``); ``points (n, 3)``,
    ``elements (m, k)`` the model's nodes and elements (triangles).

    The reinforce method's field problem (paper 001 eq. 14) and its rotation-free beam network
    (without base shell) have no rotational DOFs. Their rotation is a function of the nodes'
    translations, so a clamp over a band or patch of nodes is held by its translations alone; but a
    clamp on a single line of nodes (``fix = "all"`` on a plate's edge) becomes a hinge when its
    rotational fixes are dropped: the part turns freely about the line, a mechanism that the
    six-DOF shell of the same problem does not have (issue 23). So:

    - where the translations alone stop every rigid-body motion (:func:`free_motions` of the
      (n, 3) mask is empty), they are returned as they are -- the model is held, and the shipped
      examples' figures (a plate on two clamped bracket lines, a tube's clamped inlet ring) stay;
    - else the rotational fixes are emulated as rotation-free shells do: every node that fixes a
      rotation and a translation, and belongs to no element whose nodes all have their translations
      fixed, passes the translations it fixes to the nodes it shares an element with, so the first
      row of elements cannot turn about the line (the clamp reaches one element further than on the
      six-DOF shell, a little stiffer). A node that fixes rotations without translations has nothing
      to pass on. If the model still moves, :func:`check_supported` names the motion as usual.

    (n, 3) input is returned as a copy.
    """
    fixed = np.asarray(fixed, dtype=bool)
    out = fixed[:, :3].copy()
    if fixed.shape[1] <= 3:
        return out
    rotation = fixed[:, 3:].any(axis=1) & out.any(axis=1)
    if not rotation.any() or not free_motions(points, elements, 3, out.ravel()):
        return out
    elements = np.asarray(elements, dtype=np.int64)
    held = np.zeros(len(out), dtype=bool)                # nodes of an element with every node fixed
    full = out.all(axis=1)[elements].all(axis=1)
    held[elements[full].ravel()] = True
    source = rotation & ~held
    add = np.zeros_like(out)
    for k in range(elements.shape[1]):                   # every node of an element at a source node
        corner = elements[:, k]
        at = source[corner]
        for j in range(elements.shape[1]):
            np.logical_or.at(add, elements[at, j], out[corner[at]])
    return out | add
