"""Thicken a shell mid-surface into a watertight solid, and bound the thickness that allows it.

:func:`extrude_shell` offsets the mid-surface by half the thickness to each side along the
vertex normals, closes the boundary with side walls and refuses to return a solid that
intersects itself (:class:`ExtrusionError`). :func:`max_thickness` estimates, per vertex, the
largest thickness whose offset sheets stay clear of each other and of the rest of the part
(paper 003 section 4.2 computes this bound, ``t^p``, from an extended distance field; here it
comes from rays along the normals, the local curvature and the collapse of offset faces).

Plain arrays in, plain arrays out (``V (n, 3) float64``, ``F (m, 3) int64``), vectorized with
numpy; thicknesses are in the mesh's units.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import spsolve

from stressform.errors import InputError
from stressform.geometry.intersect import is_watertight, ray_hits, self_intersections
from stressform.geometry.repair import _fmt_point, split_non_manifold_vertices
from stressform.geometry.topology import (
    _bbox_diagonal,
    _boundary_half_edges,
    _face_cross,
    _repeated_half_edges,
    _used_vertices,
    edges,
    face_normals,
    half_edges,
    non_manifold_edges,
    non_manifold_vertices,
    signed_volume,
    vertex_normals,
)

log = logging.getLogger(__name__)

#: Smallest cosine between a vertex normal and its faces' normals used in the thickness-
#: preserving stretch ``1 / cos``: a crease of dihedral angle up to 120 degrees (cos 60 deg =
#: 0.5; a cube's corner has cos = 0.577) keeps its full wall thickness; sharper creases are
#: stretched at most twice rather than spiking towards infinity, and come out locally thinner.
OFFSET_COS_MIN = 0.5

#: An offset face may shrink to this fraction of its area, no further, before
#: :func:`max_thickness` calls the sheet collapsed (a sphere offset inwards by ``s`` keeps
#: ``(1 - s/R)**2`` of each face: the bound is ``t/2 <= 0.968 R``, just inside the fold at R).
FACE_COLLAPSE_RATIO = 1e-3

#: Rays that meet a wall more obliquely than this cosine are charged as if at this cosine: the
#: plane through a grazing hit is far from the face that was hit, and 0.5 (60 degrees) still
#: keeps a wall at least 2/3 of the distance seen along the ray.
GRAZING_COS = 0.5

#: Ray hits closer than this fraction of the bounding-box diagonal are ignored (a ray leaving
#: a vertex can graze the faces of its two-ring at round-off distance).
RAY_MIN_RTOL = 1e-9

#: A mid-surface face folds back over its neighbours when its normal turns more than 90 degrees
#: from the offset direction at one of its corners (cosine below this): the offset of such a
#: wedge is self-similar in the thickness, so its sheets cross at *every* thickness and only
#: moving the sheet vertices there (``relax_folds=True``) helps. Scanned meshes have a few (the
#: bunny: a few flipped slivers, ~1e-8 of its units squared).
FOLD_COS = 0.0

#: ``clamp=True`` limits the thickness to this fraction of :func:`max_thickness` (paper 003
#: retries at 0.9 of its bound when an offset still intersects).
CLAMP_SAFETY = 0.9

#: Each retry of ``clamp=True`` multiplies the thickness at the vertices of still-intersecting
#: faces by this factor ...
CLAMP_SHRINK = 0.7

#: ... at most this many times (0.7**4 = 0.24 of the first clamp) before giving up.
CLAMP_ROUNDS = 4

__all__ = [
    "OFFSET_COS_MIN",
    "FACE_COLLAPSE_RATIO",
    "GRAZING_COS",
    "RAY_MIN_RTOL",
    "FOLD_COS",
    "CLAMP_SAFETY",
    "CLAMP_SHRINK",
    "CLAMP_ROUNDS",
    "ExtrusionError",
    "ExtrusionInfo",
    "extrude_shell",
    "max_thickness",
    "prism_union_shell",
    "thicken_shell",
    "offset_stretch",
]


class ExtrusionError(InputError):
    """The thickened shell would intersect itself.

    Attributes
    ----------
    where : (k, 3) float64
        A point per intersecting face pair (mean of the two faces' vertices), mesh units.
    pairs : (k, 2) int64
        The intersecting faces: of the would-be solid, or of the mid-surface when
        ``mid_surface``.
    max_allowed : float
        :func:`max_thickness` near the first pair (mesh units); 0 when ``mid_surface``.
    mid_surface : bool
        The mid-surface itself intersects (or touches) itself, so no thickness can work.
    fold : bool
        The first pair lies where the mid-surface folds back on itself (:data:`FOLD_COS`): its
        sheets cross at every thickness unless ``relax_folds=True``.
    units : str or None
        The unit of the mesh, named after the position and the thickness in the message where given.
    """

    def __init__(self, where: np.ndarray, pairs: np.ndarray, max_allowed: float,
                 mid_surface: bool = False, fold: bool = False, units: str | None = None):
        self.where = np.asarray(where, dtype=np.float64).reshape(-1, 3)
        self.pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        self.max_allowed = float(max_allowed)
        self.mid_surface = bool(mid_surface)
        self.fold = bool(fold)
        self.units = units
        k = len(self.pairs)
        noun = "pair" if k == 1 else "pairs"
        first = _fmt_point(self.where[0], units)
        unit = f" {units}" if units else ""
        if self.mid_surface:
            text = (f"shell mid-surface itself intersects at {k} face {noun} (first near "
                    f"{first}), so no thickness gives a valid solid; separate or trim the "
                    "intersecting parts of the mesh")
        else:
            way_out = ("or smooth the mesh (it folds back on itself there: relax_folds moves "
                       "the walls off the fold)" if self.fold else "or smooth the mesh")
            text = (f"extruded solid self-intersects at {k} face {noun} (first near {first}); "
                    f"reduce the thickness there (max allowed ~ {self.max_allowed:.3g}{unit}) "
                    + way_out)
        super().__init__(text)


@dataclass
class ExtrusionInfo:
    """How the faces and vertices of an extruded solid relate to its mid-surface.

    Solid vertices ``0 .. k-1`` form the top sheet (mid-surface + t/2 along the normal) and
    ``k .. 2k-1`` the bottom sheet, where ``k`` is the number of mid-surface vertices after
    pinched vertices are split (``k == n`` unless ``n_split``). Solid faces are the top faces
    (in mid-surface order), then the bottom faces (same order, reversed), then the walls (two
    per boundary edge, in the order of ``boundary_edges``).

    Attributes
    ----------
    n_top, n_bottom, n_side : int
        Number of top, bottom and wall faces.
    face_source : (m_solid,) int64
        Mid-surface face of each top and bottom face; for a wall face, the row of
        ``boundary_edges`` it closes.
    side : (m_solid,) int8
        +1 top (the mid-surface's normal side), -1 bottom, 0 wall.
    vertex_source : (2k,) int64
        Mid-surface vertex (input numbering) of each solid vertex.
    boundary_edges : (b, 2) int64
        Directed boundary edges of the mid-surface (input vertex numbering), as in their face.
    boundary_faces : (b,) int64
        The mid-surface face of each boundary edge.
    thickness : (n,) float64
        Thickness used at each mid-surface vertex (after clamping), mesh units.
    n_clamped : int
        Vertices whose thickness ``clamp=True`` reduced.
    n_relaxed : int
        Vertices whose sheet positions ``relax_folds=True`` interpolated instead of offset.
    n_split : int
        Pinched (bowtie) mid-surface vertices given one copy per fan.
    volume : float
        Volume of the solid (mesh units cubed), positive.
    """

    n_top: int
    n_bottom: int
    n_side: int
    face_source: np.ndarray = field(repr=False)
    side: np.ndarray = field(repr=False)
    vertex_source: np.ndarray = field(repr=False)
    boundary_edges: np.ndarray = field(repr=False)
    boundary_faces: np.ndarray = field(repr=False)
    thickness: np.ndarray = field(repr=False)
    n_clamped: int = 0
    n_relaxed: int = 0
    n_split: int = 0
    volume: float = 0.0


# ----------------------------------------------------------------------------------------------
# Offsets
# ----------------------------------------------------------------------------------------------

def offset_stretch(V: np.ndarray, F: np.ndarray, normals: np.ndarray | None = None) -> np.ndarray:
    """Factor on the offset distance along each vertex normal that keeps the wall thickness.

    A face's offset plane at distance ``t/2`` cuts the vertex normal line at ``(t/2) / cos``,
    ``cos`` the cosine between the face normal and the vertex normal. Using the area-weighted
    mean cosine over the vertex's faces, the offset vertex lies on all incident offset planes
    where they agree (exactly on both planes of a symmetric crease, whose vertex normal is the
    bisector), so creases keep the thickness ``t`` measured normal to each face instead of
    thinning to ``t cos``. On smooth surfaces the factor is ``1 + O((h kappa)^2)``.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Consistently oriented triangles.
    normals : (n, 3) float64, optional
        Vertex normals (default :func:`~stressform.geometry.topology.vertex_normals`).

    Returns
    -------
    stretch : (n,) float64
        ``1 / max(mean cos, OFFSET_COS_MIN)``, between 1 and ``1 / OFFSET_COS_MIN``; 1 for
        vertices used by no face.
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    n = len(V)
    if normals is None:
        normals = vertex_normals(V, F)
    cross = _face_cross(V, F)                                          # 2 * area * n_f
    area = np.linalg.norm(cross, axis=1)
    cos_area = np.einsum("fi,fki->fk", cross, normals[F])              # area * cos per corner
    num = np.bincount(F.ravel(), weights=cos_area.ravel(), minlength=n)
    den = np.bincount(F.ravel(), weights=np.repeat(area, 3), minlength=n)
    mean_cos = np.ones(n)
    used = den > 0
    mean_cos[used] = num[used] / den[used]
    return 1.0 / np.maximum(mean_cos, OFFSET_COS_MIN)


def _curvature(V: np.ndarray, F: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Largest normal turning rate ``|n_i - n_j| / |x_i - x_j|`` on the edges of each vertex's
    one-ring (its own edges and its neighbours'): ``(n,)``.

    On a smooth surface this is ``|dn/ds|`` along the edge, at most the largest principal
    curvature and equal to it along its direction (1 / radius, mesh units^-1); at a crease of
    dihedral angle phi between edges of length h it is ``2 sin(phi / 2) / h``.
    """
    E, _ = edges(F)
    length = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    turn = np.linalg.norm(normals[E[:, 1]] - normals[E[:, 0]], axis=1)
    rate = np.zeros(len(E))
    ok = length > 0
    rate[ok] = turn[ok] / length[ok]
    kappa = np.zeros(len(V))
    np.maximum.at(kappa, E[:, 0], rate)
    np.maximum.at(kappa, E[:, 1], rate)
    # Over the one-ring: a boundary corner with one face sees only half the turning on its own
    # edges (its normal is that face's), its neighbours the full rate.
    ring = kappa.copy()
    np.maximum.at(ring, E[:, 0], kappa[E[:, 1]])
    np.maximum.at(ring, E[:, 1], kappa[E[:, 0]])
    return ring


def _collapse_offset(V: np.ndarray, F: np.ndarray, offset_dir: np.ndarray) -> np.ndarray:
    """Smallest half-thickness ``s`` at which an offset face collapses to FACE_COLLAPSE_RATIO.

    With vertices moved to ``x_i + s o_i`` (``o_i`` = ``offset_dir``, the stretched normal),
    the face's doubled area along its original normal is the quadratic
    ``q(s) = gamma + beta s + alpha s^2`` (``gamma = 2 A``). The smallest ``|s|`` with
    ``q(s) = FACE_COLLAPSE_RATIO * gamma``, of either sign (top sheet ``s > 0``, bottom
    ``s < 0``), is returned per face: ``(m,)``, ``inf`` when the face never collapses.
    """
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    e1, e2 = b - a, c - a
    g1 = offset_dir[F[:, 1]] - offset_dir[F[:, 0]]
    g2 = offset_dir[F[:, 2]] - offset_dir[F[:, 0]]
    nf = face_normals(V, F)
    gamma = np.einsum("fi,fi->f", nf, np.cross(e1, e2))
    beta = np.einsum("fi,fi->f", nf, np.cross(e1, g2) + np.cross(g1, e2))
    alpha = np.einsum("fi,fi->f", nf, np.cross(g1, g2))
    c0 = (1.0 - FACE_COLLAPSE_RATIO) * gamma
    disc = beta ** 2 - 4.0 * alpha * c0
    out = np.full(len(F), np.inf)
    real = (disc >= 0.0) & (gamma > 0.0)
    # Stable roots: q = -(beta + sign(beta) sqrt(disc)) / 2; roots q / alpha and c0 / q.
    with np.errstate(divide="ignore", invalid="ignore"):
        q = -0.5 * (beta + np.copysign(np.sqrt(np.where(real, disc, 0.0)), beta))
        r1 = np.where(alpha != 0.0, q / alpha, np.inf)
        r2 = np.where(q != 0.0, c0 / q, np.inf)
    root = np.minimum(np.abs(r1), np.abs(r2))
    out[real] = root[real]
    return out


def max_thickness(V: np.ndarray, F: np.ndarray, cap: float | None = None) -> np.ndarray:
    """Largest thickness per vertex whose two offset sheets neither fold nor meet other walls.

    A ray-cast (shape-diameter-like) bound, not the extended distance field of paper 003
    section 4.2: it looks along the normals only, so a wall that approaches from the side is
    seen late (obliquely) or not at all. The result is the minimum of

    * **walls across**: rays from each vertex along ``+n`` and ``-n`` (its own fan ignored). A
      wall hit at distance ``d`` thickens towards us by half *its* thickness while our sheet
      moves ``stretch * t/2`` along the ray; with equal thickness on both, they stay apart
      while ``(d - stretch t/2) cos >= t/2`` (``cos`` of the ray against the wall's normal,
      floored at :data:`GRAZING_COS`), i.e. ``t <= 2 d cos / (1 + stretch cos)`` -- ``t <= d``
      for two parallel facing walls. The same bound is applied to the vertices of the face hit,
      so both walls of a gap honour it and their half-thicknesses sum to at most ``d``;
    * **curvature**: an offset towards the centre of curvature folds beyond the radius, so
      ``t/2 <= 1 / kappa`` with kappa the largest normal turning rate on the edges of the
      vertex's one-ring (``t <= 2 R`` on a sphere of radius R);
    * **face collapse**: the smallest offset at which an incident face of either sheet shrinks
      to :data:`FACE_COLLAPSE_RATIO` of its area or inverts (the discrete form of the curvature
      bound, which also catches short edges at creases).

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Consistently oriented triangles (the mid-surface).
    cap : float, optional
        Upper limit of the result (mesh units), e.g. paper 003's ``t^d = 0.05 *`` bounding-box
        diagonal. Also shortens the rays to the distance that can still bind, which is faster.

    Returns
    -------
    t_max : (n,) float64
        Mesh units; ``inf`` where nothing bounds the thickness (a flat plate, vertices used by
        no face) unless ``cap`` is given. Boundary vertices get the same three bounds (their
        one-sided fan gives no special value).
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    n = len(V)
    normals = vertex_normals(V, F)
    stretch = offset_stretch(V, F, normals)
    t_max = np.full(n, np.inf)
    used = _used_vertices(F, n)
    if not np.any(used):
        return t_max if cap is None else np.minimum(t_max, float(cap))
    diag = _bbox_diagonal(V[used])
    # Walls across, both directions at once.
    src = np.flatnonzero(used & (np.linalg.norm(normals, axis=1) > 0))
    origins = np.vstack([V[src], V[src]])
    dirs = np.vstack([normals[src], -normals[src]])
    sig = np.r_[stretch[src], stretch[src]]
    # Farther hits cannot bind below the cap: 2 d cos / (1 + stretch cos) >= cap for all cos
    # in [GRAZING_COS, 1] once d >= cap (1 / (2 GRAZING_COS) + stretch / 2).
    reach = np.inf if cap is None else float(cap) * (0.5 / GRAZING_COS + 0.5 * sig)
    dist, face = ray_hits(V, F, origins, dirs, skip_vertex=np.r_[src, src],
                          max_distance=reach, min_distance=RAY_MIN_RTOL * diag)
    hit = face >= 0
    nf = face_normals(V, F)
    cos = np.maximum(np.abs(np.einsum("ri,ri->r", dirs[hit], nf[face[hit]])), GRAZING_COS)
    bound = 2.0 * dist[hit] * cos / (1.0 + sig[hit] * cos)
    np.minimum.at(t_max, np.r_[src, src][hit], bound)
    np.minimum.at(t_max, F[face[hit]].ravel(), np.repeat(bound, 3))
    # Curvature.
    kappa = _curvature(V, F, normals)
    curved = kappa > 0
    t_max[curved] = np.minimum(t_max[curved], 2.0 / kappa[curved])
    # Face collapse.
    collapse = 2.0 * _collapse_offset(V, F, stretch[:, None] * normals)
    np.minimum.at(t_max, F.ravel(), np.repeat(collapse, 3))
    if cap is not None:
        t_max = np.minimum(t_max, float(cap))
    return t_max


# ----------------------------------------------------------------------------------------------
# Extrusion
# ----------------------------------------------------------------------------------------------

def _check_mid_surface(V: np.ndarray, F: np.ndarray, units: str | None = None) -> None:
    """Raise InputError unless ``F`` is a non-empty, manifold, consistently oriented surface
    (positions in the message followed by ``units`` where given)."""
    if len(F) == 0:
        raise InputError("shell mid-surface has no faces; give a triangle mesh")
    if F.min() < 0 or F.max() >= len(V):
        raise InputError(f"shell mid-surface faces index vertices outside 0..{len(V) - 1}; "
                         "check the mesh")
    nm = non_manifold_edges(F)
    if len(nm):
        raise InputError(f"shell mid-surface has {len(nm)} non-manifold edges (first at "
                         f"{_fmt_point(V[nm[0]].mean(axis=0), units)}); split them with "
                         "repair_mesh(..., split_non_manifold=True) before extruding")
    bad = _repeated_half_edges(F)
    if len(bad):
        a, b = bad[0]
        raise InputError(f"shell mid-surface is inconsistently oriented at {len(bad)} edges "
                         f"(first at {_fmt_point(0.5 * (V[a] + V[b]), units)}); orient it with "
                         "repair_mesh before extruding")


def _thickness_array(thickness, n: int, used: np.ndarray) -> np.ndarray:
    """``thickness`` as ``(n,) float64``; InputError unless positive and finite where used."""
    try:
        t = np.asarray(thickness, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"thickness must be a number or one number per vertex, not "
                         f"{thickness!r}") from None
    if t.ndim == 0:
        t = np.full(n, float(t))
    elif t.shape != (n,):
        raise InputError(f"thickness must be a number or one value per vertex ({n}), "
                         f"not an array of shape {t.shape}")
    else:
        t = t.copy()
    bad = used & ~(np.isfinite(t) & (t > 0))
    if np.any(bad):
        v = int(np.flatnonzero(bad)[0])
        raise InputError(f"thickness must be positive and finite, but is {float(t[v])!r} at "
                         f"{np.count_nonzero(bad)} vertices (first: vertex {v}); give a "
                         "thickness > 0")
    return t


def _fold_region(F: np.ndarray, normals: np.ndarray, nf: np.ndarray) -> np.ndarray:
    """Vertices of faces that fold against the offset directions (:data:`FOLD_COS`) and their
    one-ring: ``(k,) bool`` mask."""
    cos = np.einsum("fi,fki->fk", nf, normals[F])
    bad = np.zeros(len(normals), dtype=bool)
    bad[F[np.any(cos < FOLD_COS, axis=1)].ravel()] = True
    ring = np.zeros_like(bad)
    ring[F[bad[F].any(axis=1)].ravel()] = True
    return ring


def _harmonic_fill(P: np.ndarray, F: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Replace the ``free`` vertices of ``P (k, 3)`` by the harmonic interpolation (uniform
    graph Laplacian over the edges of ``F``) of the fixed ones around them.

    Patches of free vertices with no fixed neighbour (a whole component) are left alone.
    Returns a new ``(k, 3)`` array.
    """
    E, _ = edges(F)
    k = len(P)
    A = sp.coo_matrix((np.ones(2 * len(E)), (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])),
                      shape=(k, k)).tocsr()
    idx = np.flatnonzero(free)
    out = P.copy()
    if idx.size == 0:
        return out
    A_f = A[idx]
    A_ff = A_f[:, idx]
    to_fixed = A_f[:, ~free]
    n_patch, patch = connected_components(A_ff, directed=False)
    anchored = np.bincount(patch, weights=np.asarray(to_fixed.sum(axis=1)).ravel(),
                           minlength=n_patch) > 0
    keep = anchored[patch]
    if not np.any(keep):
        return out
    idx, A_f, A_ff, to_fixed = idx[keep], A_f[keep], A_ff[keep][:, keep], to_fixed[keep]
    L = sp.diags(np.asarray(A_f.sum(axis=1)).ravel()) - A_ff
    out[idx] = np.asarray(spsolve(L.tocsc(), to_fixed @ P[~free])).reshape(-1, 3)
    return out


#: Share of the thickness on the side the normals point to, per ``geometry.offset``.
SIDE_SHARE = {"mid": 0.5, "outside": 1.0, "inside": 0.0}


def _build_solid(V: np.ndarray, F: np.ndarray, normals: np.ndarray, stretch: np.ndarray,
                 t: np.ndarray, bnd: np.ndarray, relax: np.ndarray | None = None, side: str = "mid"
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Top sheet, reversed bottom sheet, and two wall triangles per boundary half-edge.

    ``relax`` (``(k,) bool``): vertices whose sheet positions are harmonically interpolated
    from their neighbours' (both sheets separately) instead of offset. ``side``: the share
    ``SIDE_SHARE[side]`` of the thickness lies along +n, the rest along -n; or (k,) shares.
    """
    k = len(V)
    a = SIDE_SHARE[side] if isinstance(side, str) else np.asarray(side, dtype=np.float64)[:, None]
    off = (t * stretch)[:, None] * normals
    top, bottom = V + a * off, V - (1.0 - a) * off
    if relax is not None and np.any(relax):
        top, bottom = _harmonic_fill(top, F, relax), _harmonic_fill(bottom, F, relax)
    Vs = np.vstack([top, bottom])
    a, b = bnd[:, 0], bnd[:, 1]
    # Boundary edge a -> b runs with the surface on its left seen from +n; the top face uses
    # a_t -> b_t and the reversed bottom face b_b -> a_b, so the wall quad is
    # b_t -> a_t -> a_b -> b_b (outward, away from the surface).
    # Each wall quad is split along the diagonal from the lower-index vertex of the bottom sheet to
    # the higher-index vertex of the top sheet: the rule of geometry.shell_tets, so the check's
    # layered prisms have exactly these wall triangles on their boundary.
    lo_first = (a < b)[:, None]
    walls = np.vstack([np.where(lo_first, np.column_stack([b, a, a + k]), np.column_stack([b, a, b + k])),
                       np.where(lo_first, np.column_stack([b, a + k, b + k]), np.column_stack([a, a + k, b + k]))])
    walls = walls.reshape(2, -1, 3).transpose(1, 0, 2).reshape(-1, 3)   # an edge's two together
    Fs = np.vstack([F, F[:, ::-1] + k, walls])
    return Vs, Fs


def _pair_points(Vs: np.ndarray, Fs: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Mean of the six vertices of each face pair: ``(k, 3)``."""
    return 0.5 * (Vs[Fs[pairs[:, 0]]].mean(axis=1) + Vs[Fs[pairs[:, 1]]].mean(axis=1))


def _pair_vertices(faces: np.ndarray, F: np.ndarray, bnd: np.ndarray, m: int) -> np.ndarray:
    """Mid-surface vertices (split numbering) under solid faces ``faces``: sorted unique."""
    faces = np.asarray(faces, dtype=np.int64).ravel()
    sheet = faces < 2 * m
    wall = (faces[~sheet] - 2 * m) // 2
    return np.unique(np.r_[F[faces[sheet] % m].ravel(), bnd[wall].ravel()])


def _extrusion_error(Vk: np.ndarray, Fk: np.ndarray, Vs: np.ndarray, Fs: np.ndarray,
                     pairs: np.ndarray, bnd: np.ndarray, t: np.ndarray,
                     folds: np.ndarray, units: str | None = None) -> ExtrusionError:
    """The :class:`ExtrusionError` for the solid's intersecting face ``pairs``.

    Only on this failure path: whether the mid-surface itself intersects (then no thickness
    helps), else :func:`max_thickness` at the first pair, and whether it touches a fold.
    """
    mid = self_intersections(Vk, Fk)
    if len(mid):
        return ExtrusionError(_pair_points(Vk, Fk, mid), mid, 0.0, mid_surface=True, units=units)
    m = len(Fk)
    near = _pair_vertices(pairs[0], Fk, bnd, m)
    used = np.unique(Fk)
    t_cap = max_thickness(Vk, Fk, cap=float(t[used].max()))
    return ExtrusionError(_pair_points(Vs, Fs, pairs), pairs, float(np.min(t_cap[near])),
                          fold=bool(np.any(folds[near])), units=units)


def extrude_shell(V: np.ndarray, F: np.ndarray, thickness, clamp: bool = False,
                  relax_folds: bool = False, side: str = "mid", units: str | None = None
                  ) -> tuple[np.ndarray, np.ndarray, ExtrusionInfo]:
    """Thicken a shell mid-surface into a closed, outward-oriented, self-intersection-free solid.

    Each vertex is moved by ``+t/2`` and ``-t/2`` along its area-weighted normal, stretched by
    :func:`offset_stretch` so that creases keep their thickness. The ``+`` sheet keeps the
    mid-surface's faces, the ``-`` sheet gets them reversed, and every boundary edge is closed by
    a wall quad (two triangles), so the result is watertight. A closed mid-surface gives two
    nested closed sheets: a hollow solid whose inner sheet faces into the cavity. Pinched
    (bowtie) vertices first get one copy per fan (their fans' solids then meet at the pinch,
    which the self-intersection check reports).

    Parameters
    ----------
    V : (n, 3) float64
        Mid-surface vertices.
    F : (m, 3) int64
        Mid-surface triangles: manifold and consistently oriented, as
        :func:`~stressform.geometry.repair.repair_mesh` (``kind="shell"``) returns them.
    thickness : float or (n,) float64
        Wall thickness (mesh units), > 0: one value or one per vertex.
    clamp : bool
        Limit the thickness to :data:`CLAMP_SAFETY` times :func:`max_thickness` first; if the
        solid still self-intersects, shrink it by :data:`CLAMP_SHRINK` at the vertices of the
        intersecting faces and retry, at most :data:`CLAMP_ROUNDS` times. ``info.n_clamped``
        counts the vertices that got less than asked.
    relax_folds : bool
        Where the mid-surface folds back on itself (a face turned more than 90 degrees from the
        offset directions, :data:`FOLD_COS`; typically flipped slivers of a scan), place both
        sheets' vertices of the fold and its one-ring by harmonic interpolation of the
        surrounding offset vertices instead of offsetting them: such folds make the sheets
        cross at every thickness. The solid then departs from the exact offset there (by about
        the fold's size); ``info.n_relaxed`` counts those vertices.
    side : {"mid", "outside", "inside"} or (n,) float64
        ``geometry.offset``: the wall centred on the surface (``+-t/2``), or all of it along the
        normals (``outside``: the surface is the bottom sheet) or against them (``inside``: the
        surface is the top sheet); or per vertex the share of the thickness along the normal
        (0..1; reinforce's one-sided walls).
    units : str, optional
        The unit of ``V`` (the problem's ``geometry.units``), named after the positions and
        thicknesses the error messages give.

    Returns
    -------
    V_solid : (2k, 3) float64
        Top sheet (``k`` vertices, ``k = n`` plus one per extra fan of a pinched vertex), then
        bottom sheet.
    F_solid : (2m + 2b, 3) int64
        Top faces, bottom faces, walls (``b`` boundary edges); outward (signed volume > 0),
        each edge in exactly two faces.
    info : ExtrusionInfo
        Face and vertex maps to the mid-surface, the thickness used, the volume.

    Raises
    ------
    InputError
        Empty, non-manifold or inconsistently oriented mid-surface; a thickness that is not
        positive and finite, or has the wrong shape; a vertex whose normal is undefined.
    ExtrusionError
        The solid would intersect itself (an :class:`InputError`: exit code 2); its message
        names the first place and the thickness :func:`max_thickness` allows there.
    """
    if isinstance(side, str) and side not in SIDE_SHARE:
        raise InputError(f"extrude_shell: side must be one of {sorted(SIDE_SHARE)}, got {side!r}")
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    _check_mid_surface(V, F, units)
    n, m = len(V), len(F)
    used = _used_vertices(F, n)
    t_in = _thickness_array(thickness, n, used)

    # Pinched vertices: one copy per fan (copies are appended; faces keep their order).
    n_split = 0
    source = np.arange(n)
    Vk, Fk = V, F
    if len(non_manifold_vertices(F, n)):
        Vk, Fk = split_non_manifold_vertices(V, F)
        source = np.empty(len(Vk), dtype=np.int64)
        source[:n] = np.arange(n)
        source[Fk.ravel()] = F.ravel()
        n_split = len(Vk) - n
    normals = vertex_normals(Vk, Fk)
    usedk = _used_vertices(Fk, len(Vk))
    no_normal = usedk & (np.linalg.norm(normals, axis=1) == 0)
    if np.any(no_normal):
        v = int(np.flatnonzero(no_normal)[0])
        raise InputError(f"shell mid-surface has {np.count_nonzero(no_normal)} vertices whose "
                         f"faces' normals cancel (first at {_fmt_point(Vk[v], units)}); remove the "
                         "folded or zero-area faces there")
    stretch = offset_stretch(Vk, Fk, normals)
    share = SIDE_SHARE[side] if isinstance(side, str) else np.asarray(side, dtype=np.float64)[source]
    side_k = side if isinstance(side, str) else share    # per (split) vertex

    # Boundary half-edges (each closes one wall quad) and their faces.
    on_bnd = _boundary_half_edges(Fk)
    bnd = half_edges(Fk)[on_bnd]
    bnd_face = on_bnd // 3

    folds = _fold_region(Fk, normals, face_normals(Vk, Fk))
    relax = folds if relax_folds and np.any(folds) else None
    t = np.where(usedk, t_in[source], 0.0)              # unused vertices stay where they are
    t_cap = None
    if clamp:
        # Capped just above the largest thickness asked for, so that unbounded vertices keep it.
        t_cap = max_thickness(Vk, Fk, cap=float(t[usedk].max()) / CLAMP_SAFETY)
        # max_thickness offsets t / 2 each way; a one-sided wall reaches t on its side
        t_cap = t_cap * (0.5 / np.maximum(share, 1.0 - share))
        if relax is not None:                           # positions there ignore the thickness
            t_cap[relax] = np.inf
        t = np.minimum(t, CLAMP_SAFETY * t_cap)
    Vs, Fs = _build_solid(Vk, Fk, normals, stretch, t, bnd, relax, side_k)
    pairs = self_intersections(Vs, Fs)
    for _ in range(CLAMP_ROUNDS if clamp else 0):       # bounded retries, each vectorized
        if len(pairs) == 0:
            break
        moved = np.zeros(len(Vk), dtype=bool)
        moved[_pair_vertices(pairs, Fk, bnd, m)] = True
        t[moved] *= CLAMP_SHRINK
        Vs, Fs = _build_solid(Vk, Fk, normals, stretch, t, bnd, relax, side_k)
        # Only faces on moved vertices changed: pairs of unchanged faces were clear already.
        sheet = np.flatnonzero(moved[Fk].any(axis=1))
        wall = np.flatnonzero(moved[bnd].any(axis=1))
        changed = np.r_[sheet, sheet + m, 2 * m + 2 * wall, 2 * m + 2 * wall + 1]
        pairs = self_intersections(Vs, Fs, faces=changed)
    if len(pairs):
        raise _extrusion_error(Vk, Fk, Vs, Fs, pairs, bnd, t,
                               folds if relax is None else np.zeros_like(folds), units)
    if not is_watertight(Fs):                           # cannot happen for a checked input
        raise AssertionError("extruded solid is not watertight")
    volume = signed_volume(Vs, Fs)
    if not volume > 0:
        raise AssertionError(f"extruded solid has non-positive volume {volume!r}")

    def per_input_vertex(values: np.ndarray) -> np.ndarray:
        out = np.full(n, np.inf)
        np.minimum.at(out, source, values)             # copies of a split vertex: the thinner
        out[~used] = t_in[~used]
        return out

    n_clamped = 0
    if clamp:
        thinned = used & (per_input_vertex(t) < t_in)
        if relax is not None:                           # relaxed vertices ignore the thickness
            thinned[source[relax]] = False
        n_clamped = int(np.count_nonzero(thinned))
    k = len(Vk)
    if relax is not None:                               # report the sheets' actual separation
        t = t.copy()
        t[relax] = np.linalg.norm(Vs[:k][relax] - Vs[k:][relax], axis=1) / stretch[relax]
    t_used = per_input_vertex(t)
    n_relaxed = int(np.count_nonzero(relax)) if relax is not None else 0
    if n_clamped or n_relaxed:
        log.info("extrude: thinned %d and relaxed %d of %d vertices", n_clamped, n_relaxed,
                 int(np.count_nonzero(used)))
    b = len(bnd)
    info = ExtrusionInfo(
        n_top=m, n_bottom=m, n_side=2 * b,
        face_source=np.r_[np.arange(m), np.arange(m), np.repeat(np.arange(b), 2)].astype(np.int64),
        side=np.r_[np.ones(m), -np.ones(m), np.zeros(2 * b)].astype(np.int8),
        vertex_source=np.r_[source, source].astype(np.int64),
        boundary_edges=source[bnd], boundary_faces=bnd_face.astype(np.int64),
        thickness=t_used, n_clamped=n_clamped, n_relaxed=n_relaxed, n_split=n_split,
        volume=float(volume))
    return Vs, Fs, info


def prism_union_shell(V: np.ndarray, F: np.ndarray, thickness) -> tuple[np.ndarray, np.ndarray]:
    """Thicken a mid-surface that intersects itself: the union of one prism per triangle.

    Where :func:`extrude_shell` must refuse (the mid-surface crosses or touches itself, as a
    scanned surface does where the repair split its non-manifold edges or where it folds through
    itself: ``ExtrusionError.mid_surface``), the printable skin is still the set of points
    swept by the surface's normals over ``±t/2``. Coincident vertices are merged first (the
    surface need not be manifold), then each triangle becomes the prism between its
    vertices offset by ``±t/2`` along the vertex normals (stretched by :func:`offset_stretch`),
    and one manifold3d union merges them. Neighbouring prisms share their side faces exactly (each
    side quad is split along the diagonal from the lower-numbered vertex's bottom corner to the
    other's top corner, the same in both prisms), so the union glues them into one solid; where
    the sheets cross, the prisms overlap.

    Parameters
    ----------
    V : (n, 3) float64, F : (m, 3) int64
        The mid-surface (mesh units).
    thickness : float or (n,) float64
        Wall thickness (mesh units), > 0: one value or one per vertex (merged vertices take the
        largest of theirs).

    Returns
    -------
    V_solid (k, 3) float64, F_solid (l, 3) int64
        One closed, outward, manifold mesh.
    """
    from stressform.geometry.booleans import union_meshes
    from stressform.geometry.repair import merge_duplicate_vertices

    # the repair's copies along split edges are one point again: their prisms then share sides
    t_in = np.broadcast_to(np.asarray(thickness, dtype=np.float64), (len(V),))
    V, F, old_to_new = merge_duplicate_vertices(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64))
    t = np.zeros(len(V))
    np.maximum.at(t, old_to_new, t_in)
    m = len(F)
    normals = vertex_normals(V, F)
    offset = (0.5 * t * offset_stretch(V, F, normals))[:, None] * normals
    corners = np.concatenate([(V - offset)[F], (V + offset)[F]], axis=1)      # (m, 6, 3): bottom 0-2, top 3-5
    i = np.array([0, 1, 2])
    j = (i + 1) % 3
    low_first = F[:, i] < F[:, j]                                              # (m, 3) per side
    side_a = np.where(low_first[..., None], np.stack([i, j, j + 3], 1)[None], np.stack([i, j, i + 3], 1)[None])
    side_b = np.where(low_first[..., None], np.stack([i, j + 3, i + 3], 1)[None], np.stack([j, j + 3, i + 3], 1)[None])
    caps = np.broadcast_to(np.array([[0, 2, 1], [3, 4, 5]]), (m, 2, 3))
    faces = np.concatenate([caps, side_a, side_b], axis=1)                    # (m, 8, 3), outward
    # a face turned against its vertices' offsets (a fold of the scan) has its prism inside out
    n_face = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    inverted = np.einsum("ij,ij->i", n_face, offset[F].sum(axis=1)) < 0
    faces = np.where(inverted[:, None, None], faces[..., ::-1], faces)
    prisms = [(corners[k], faces[k]) for k in range(m)]      # manifold3d takes one object per solid
    return union_meshes(prisms, what="prism of the shell")


def thicken_shell(V: np.ndarray, F: np.ndarray, thickness, side: str = "mid", units: str | None = None
                  ) -> tuple[np.ndarray, np.ndarray, int]:
    """A closed solid of the mid-surface at a thickness (float or (n,) per vertex, mesh units) on
    ``side`` (:func:`extrude_shell`, which names ``units`` in its messages), or where the
    mid-surface itself intersects, :func:`prism_union_shell` (centred walls only).

    Returns (V_solid, F_solid, k): k the number of intersecting mid-surface face pairs that
    called for the prism union (0 for the plain extrusion). Other extrusion failures (a thickness
    too large for the surface's curvature) are raised.
    """
    try:
        Vs, Fs, _ = extrude_shell(V, F, thickness, side=side, units=units)
        return Vs, Fs, 0
    except ExtrusionError as e:
        if not e.mid_surface or not (isinstance(side, str) and side == "mid"):
            raise
        Vs, Fs = prism_union_shell(V, F, thickness)
        return Vs, Fs, len(e.pairs)
