"""The Michell field of a large mesh, solved on a coarser mesh of the same surface (paper 001 §6.3).

The cone program of eq. 14 (:func:`stressform.fields.michell.michell_field`) costs about
triangles^1.7-2.0 (its KKT factorizations: 12 s at 10k triangles, 293 s at 50k, 1,041 s on the
69k-triangle bunny, bench/results/field.md), while the field it gives only has to steer a cell
layout whose cells span tens of triangles. :func:`michell_field_coarse` therefore

1. decimates the mesh to about ``max_triangles`` (``geometry.decimate.collapse_decimate``: every
   coarse vertex is a mesh vertex, unmoved; the triangles stay well shaped, the boundary and the
   support conditions are kept: a supported vertex is merged only into one with the same fixed
   components);
2. carries the problem over: the fixed components of the coarse vertices are those of the same
   mesh vertices (so the coarse supports are a subset of the fine ones, and a single supported
   vertex stays); each nodal force f_i moves to the closest point of the coarse surface, split over
   that triangle's corners by barycentric weights (the total force is kept exactly), and a
   least-norm self-equilibrated correction on the loaded coarse vertices, δF_j = λ + μ × X_j,
   restores the total moment Σ x_i × f_i that the move to the coarse surface changed; the shell
   thickness (a constant) is the same;
3. solves eq. 14 there, and
4. transfers the optimum back face by face: each fine face takes the membrane and bending strains
   and the beam-layer forces of the coarse face closest to its centroid (constant per coarse face,
   like the P1 strains themselves), turned from the coarse face's plane into its own (the coarse
   frame's e1 projected onto the fine plane, a rotation, so the principal values and the zones are
   the coarse ones); the sides swap where the two normals disagree. The principal directions, the
   cross-field average, zones, salience and densities are then derived per fine face with
   :func:`stressform.fields.michell.field_from_strains`, exactly as on a full solve; the virtual
   displacement u is interpolated at the fine vertices (zero on the fixed components).

``value`` and ``volume`` are the coarse optimum's (fᵀu of the carried loads): the discrete Michell
volume at the coarse resolution. Measured against the full solve in bench/bench_reinforce_field.py
("field times": volume, direction and zone differences) and bench/results/field.md.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import InputError, UnsolvableError
from ..geometry.decimate import collapse_decimate
from ..geometry.distance import locate_on_surface
from .michell import MichellField, _face_geometry, field_from_strains, michell_field

__all__ = ["carry_loads", "michell_field_coarse", "rotate_voigt", "transfer_field"]

#: First search radius for locating fine points on the coarse surface, in mean coarse edge
#: lengths (``locate_on_surface`` widens it for points beyond).
LOCATE_BAND_EDGES = 2.0


def rotate_voigt(voigt: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Components of symmetric 2x2 tensors in a frame turned by ``-angle``: the tensor itself
    turned by ``angle`` (rad) in its plane.

    With a = (A11 + A22)/2 and b + i c = ((A11 − A22)/2 + i A12) (appendix A), a turn by φ keeps a
    and multiplies b + i c by e^{2iφ}. ``voigt (..., 3)`` [A11, A22, A12] (tensor shear),
    ``angle (...)``; returns (..., 3).
    """
    voigt = np.asarray(voigt, dtype=np.float64)
    a = 0.5 * (voigt[..., 0] + voigt[..., 1])
    z = (0.5 * (voigt[..., 0] - voigt[..., 1]) + 1j * voigt[..., 2]) * np.exp(2j * np.asarray(angle))
    return np.stack([a + z.real, a - z.real, z.imag], axis=-1)


def carry_loads(V: np.ndarray, f: np.ndarray, Vc: np.ndarray, Fc: np.ndarray, fixed_c: np.ndarray,
                band: float) -> tuple[np.ndarray, dict]:
    """Nodal forces ``f (n, 3)`` at ``V (n, 3)`` carried to the coarse mesh ``(Vc, Fc)``.

    Each force moves to the closest point of the coarse surface and is split over its triangle by
    barycentric weights (Σ F = Σ f exactly). The move changes the moment by
    ΔM = Σ (x_i − p_i) × f_i; it is restored by the least-norm correction δF_j = λ + μ × X_j on
    the loaded coarse vertices with no fixed component (Σ δF = 0, Σ X_j × δF_j = ΔM: a 6x6 system,
    solvable when they are not all on one line; otherwise the moment is left as moved and the
    report says so). Moments are taken about the loads' centroid for conditioning.

    Returns ``Fc_force (nc, 3)`` (N) and a report: the relative moment change before the correction
    (``moment_moved``, |ΔM| / (|f| L)) and after it (``moment_error``), and the fraction of the load
    that lands on coarse components the supports hold (``on_supports``: the coarse problem ignores
    it, as the fine one ignores loads on fixed components).
    """
    loaded = np.flatnonzero(np.abs(f).sum(axis=1) > 0)
    out = np.zeros((len(Vc), 3))
    report = {"moment_moved": 0.0, "moment_error": 0.0, "on_supports": 0.0}
    if len(loaded) == 0:
        return out, report
    x, fl = V[loaded], f[loaded]
    face, bary, _ = locate_on_surface(Vc, Fc, x, band)
    p = np.einsum("qk,qkd->qd", bary, Vc[Fc[face]])
    for k in range(3):
        np.add.at(out, Fc[face, k], bary[:, k, None] * fl)
    o = x.mean(axis=0)
    scale = float(np.linalg.norm(fl, axis=1).sum() * max(np.linalg.norm(np.ptp(V, axis=0)), 1e-300))
    dM = np.cross(x - p, fl).sum(axis=0)
    report["moment_moved"] = float(np.linalg.norm(dM) / scale)
    J = np.flatnonzero((np.abs(out).sum(axis=1) > 0) & ~fixed_c.any(axis=1))
    r = Vc[J] - o
    c = r.mean(axis=0)
    s = r - c
    inertia = np.einsum("j,ab->ab", np.einsum("ja,ja->j", s, s), np.eye(3)) - s.T @ s
    if len(J) >= 3 and np.linalg.matrix_rank(inertia, tol=1e-9 * max(np.trace(inertia), 1e-300)) == 3:
        # δF_j = λ + μ × r_j with Σ δF = 0 -> λ = −μ × c; Σ r_j × δF_j = Σ s_j × (μ × s_j) = I μ = ΔM
        mu = np.linalg.solve(inertia, dM)
        out[J] += np.cross(mu, s)
    moment = np.cross(Vc - o, out).sum(axis=0) - np.cross(V[loaded] - o, fl).sum(axis=0)
    report["moment_error"] = float(np.linalg.norm(moment) / scale)
    held = fixed_c.ravel()
    report["on_supports"] = float(np.abs(out.ravel()[held]).sum() / max(np.abs(out).sum(), 1e-300))
    return out, report


def _support_classes(fixed: np.ndarray) -> np.ndarray:
    """Vertex class for the decimation: the bit mask of its fixed components (0 free)."""
    return fixed.astype(np.int64) @ np.array([1, 2, 4])


def michell_field_coarse(V: np.ndarray, F: np.ndarray, fixed: np.ndarray, f: np.ndarray, thickness: float,
                         max_triangles: int, strain_limit: float = 1.0, bending: bool = True,
                         stress_limit: float = 1.0, boundary_hinges: str = "free", progress=None) -> MichellField:
    """:func:`~stressform.fields.michell.michell_field` (paper 001 eq. 14) solved on a mesh of about
    ``max_triangles`` triangles and transferred to ``(V, F)`` (module doc).

    Parameters are those of ``michell_field`` (V (n, 3) m, F (m, 3), fixed (n, 3) bool, f (n, 3) N,
    thickness m, ε0, σ0 Pa), and ``max_triangles`` (int >= 1): the size of the coarse mesh. A mesh
    with no more triangles than that is solved as it is (``coarse`` None).

    Returns
    -------
    MichellField
        Per-face arrays on ``F``, ``u`` on ``V``; ``value``/``volume`` the coarse optimum's;
        ``coarse`` = {"triangles", "vertices", "decimate_s", "solve_s", "transfer_s",
        "load_moment_moved", "load_moment_error", "load_on_supports", "normals_flipped"} (times in s;
        the load entries are :func:`carry_loads`'s report, the last :func:`transfer_field`'s).

    Raises
    ------
    InputError, UnsolvableError
        As ``michell_field``; from the coarse solve they name the coarse mesh (the supports may hold
        the fine mesh and not the coarse one: solve the full mesh then).
    """
    step = progress or (lambda message: None)
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    fixed = np.asarray(fixed, dtype=bool)
    f = np.asarray(f, dtype=np.float64)
    if not (isinstance(max_triangles, (int, np.integer)) and max_triangles >= 1):
        raise InputError(f"michell_field_coarse: max_triangles must be a positive integer, not {max_triangles!r}")
    if len(F) <= max_triangles:
        return michell_field(V, F, fixed, f, thickness, strain_limit=strain_limit, bending=bending,
                             stress_limit=stress_limit, boundary_hinges=boundary_hinges, progress=progress)
    if fixed.shape != V.shape or f.shape != V.shape:
        raise InputError(f"michell_field: fixed and f must have the shape of V {V.shape}; "
                         f"got {fixed.shape}, {f.shape}")
    t0 = time.perf_counter()
    step(f"michell: coarsening {len(F)} triangles to about {max_triangles}")
    Vc, Fc, origin = collapse_decimate(V, F, max_triangles, _support_classes(fixed))
    fixed_c = fixed[origin]
    edge = float(np.mean(np.linalg.norm(Vc[Fc] - Vc[Fc[:, [1, 2, 0]]], axis=2)))
    band = LOCATE_BAND_EDGES * edge
    fc, load_report = carry_loads(V, np.where(fixed, 0.0, f), Vc, Fc, fixed_c, band)
    t_decimate = time.perf_counter() - t0
    step(f"michell: solving on the coarse mesh, {len(Fc)} triangles")
    t0 = time.perf_counter()
    try:
        mc = michell_field(Vc, Fc, fixed_c, fc, thickness, strain_limit=strain_limit, bending=bending,
                           stress_limit=stress_limit, boundary_hinges=boundary_hinges, progress=progress)
    except (InputError, UnsolvableError) as e:   # e.g. loads that all land on coarse supports
        raise type(e)(f"{e} (on the coarse mesh of {len(Fc)} triangles the field is solved on; "
                      "optimize.field_max_triangles = \"full\" solves the full mesh)") from None
    t_solve = time.perf_counter() - t0

    t0 = time.perf_counter()
    step(f"michell: transferring the field to {len(F)} triangles")
    out = transfer_field(mc, Vc, Fc, V, F, fixed, 0.5 * thickness, strain_limit, stress_limit, band)
    out.coarse = {"triangles": int(len(Fc)), "vertices": int(len(Vc)), "decimate_s": t_decimate, "solve_s": t_solve,
                  "transfer_s": time.perf_counter() - t0, "load_moment_moved": load_report["moment_moved"],
                  "load_moment_error": load_report["moment_error"], "load_on_supports": load_report["on_supports"],
                  "normals_flipped": out.coarse["normals_flipped"]}
    return out


def transfer_field(mc: MichellField, Vc: np.ndarray, Fc: np.ndarray, V: np.ndarray, F: np.ndarray,
                   fixed: np.ndarray, half: float, strain_limit: float, stress_limit: float,
                   band: float) -> MichellField:
    """The field ``mc`` of the mesh ``(Vc, Fc)`` on the mesh ``(V, F)`` of the same surface.

    Each face of F takes the strains ε_m, ε_b and the forces τ of the coarse face closest to its
    centroid, turned into its own frame (:func:`rotate_voigt` by the angle of the coarse e1 projected
    on its plane; sides swapped and ε_b negated where the normals disagree, ``coarse
    ["normals_flipped"]`` counts those faces); the rest is derived with ``field_from_strains``. u is
    interpolated at V (barycentric, on the closest coarse point) and zero on ``fixed (n, 3)``.
    ``half`` = t/2 (m); ``band`` the first search radius (m). On its own mesh the transfer is the
    identity (tests/test_michell_coarse.py).
    """
    R, _, _ = _face_geometry(V, F)
    face, _, _ = locate_on_surface(Vc, Fc, V[F].mean(axis=1), band)
    Rc = mc.frames[face]
    flip = np.einsum("ij,ij->i", Rc[:, 2], R[:, 2]) < 0
    sign = np.where(flip, -1.0, 1.0)
    # the coarse e1 in the fine face's plane, and its angle there (a turn: eigenvalues kept)
    e1 = Rc[:, 0] - np.einsum("ij,ij->i", Rc[:, 0], R[:, 2])[:, None] * R[:, 2]
    angle = np.arctan2(np.einsum("ij,ij->i", e1, R[:, 1]), np.einsum("ij,ij->i", e1, R[:, 0]))
    # a flipped coarse frame (e1, -e2, -n): the shear changes sign, z and with it ε_b and the sides
    mirror = np.stack([np.ones_like(sign), np.ones_like(sign), sign], axis=-1)
    strain_m = rotate_voigt(mc.strain_membrane[face] * mirror, angle)
    strain_b = rotate_voigt(mc.strain_bending[face] * mirror * sign[:, None], angle)
    tau = mc.stress[face] * mirror[:, None, :]
    tau = np.where(flip[:, None, None], tau[:, ::-1], tau)
    tau = rotate_voigt(tau, angle[:, None])
    vface, vbary, _ = locate_on_surface(Vc, Fc, V, band)
    u = np.einsum("qk,qkd->qd", vbary, mc.u[Fc[vface]])
    u[fixed] = 0.0
    return field_from_strains(R, u, strain_m, strain_b, tau, half, strain_limit, stress_limit,
                              value=mc.value, status=mc.status, iterations=mc.iterations,
                              solve_time_s=mc.solve_time_s, build_time_s=mc.build_time_s, n_cones=mc.n_cones,
                              coarse={"normals_flipped": int(flip.sum())})
