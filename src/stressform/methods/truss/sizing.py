"""Member sizing of the truss on its 3D frame model (beyond paper 004 §5, which gives all members
one radius).

Three ways to choose the radii ``r`` (e,) of a truss layout, all on the rigid-jointed Euler-Bernoulli
frame of :mod:`stressform.fem.frame`:

- :func:`uniform_radius_for_volume` -- the paper's choice: one radius, here fixed by a volume budget;
- :func:`size_for_stress` -- fully stressed design: every member is resized so that its largest
  normal stress ``|N|/A + M r/I`` equals the limit under its current internal forces and, where it
  is compressed, its Euler load is the safety factor times its axial force, then the frame is
  solved again, until the radii stop changing (the least radii that meet both under the current
  forces; exact in one resize for statically determinate frames, whose forces do not depend on
  the radii). With several load cases each member takes the largest radius any case asks for
  (the envelope);
- :func:`size_for_compliance` -- minimum compliance ``f . u`` for a volume budget by the optimality
  criteria method (the KKT condition ``-dC/dr_i = lambda dV/dr_i`` for members between their bounds,
  fixed-point update with bisection on ``lambda``).

Volume convention, everywhere in this module: a member's volume is that of its cylinder between
the node centres, ``pi r^2 l``; the node spheres and the overlaps of the printed tubes
(:mod:`stressform.geometry.tubes`) are not counted. ``min_radius`` is the printable minimum.

Load cases: ``loads`` is (k, 6) for one case or (c, k, 6) for c cases. The compliance is then the
sum of the cases' ``f_c . u_c`` (as the solid analysis reports it), a member's stress the largest
over the cases, its axial force the one of largest magnitude.

Buckling (:func:`euler_load`): a compressed member of length ``l`` (between its end nodes) buckles
at ``P_cr = pi^2 E I / (K l)^2``, ``I = pi r^4 / 4``, with the effective length factor
``K = BUCKLING_LENGTH_FACTOR = 1``: the pinned-pinned column. The member's ends are the truss's
joints, held against moving sideways relative to each other by the members of the other
families that meet there, and their rotation is restrained by those members only as much as
they are stiff in bending, which the rigid joint does not guarantee (a joint where every member
is compressed gives none, and a node of the boundary family has few members); K = 0.5 (both
ends clamped) would need rigid neighbours and is not safe, K = 1 ignores their restraint and
is. Sway of the whole lattice (K > 1) is a global mode that the member check does not cover.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from stressform.errors import InputError, UnsolvableError
from stressform.units import fmt_length, fmt_stress, fmt_volume
from stressform.analysis import FrameAnalysis
from stressform.fem.frame import bending_moments, stress_from_forces

logger = logging.getLogger(__name__)

#: Fully stressed design stops when no radius changes by more than this fraction of its own value
#: between two iterations. Statically determinate frames reach ~1e-14 after the first resize;
#: indeterminate ones converge linearly (~0.75 per iteration near the end), so the stresses then
#: lie within ~1e-4 of the limit. (Relative to the largest radius, as before issue 26, the thin
#: members lagged: 1.0005 x the limit on the bending bar.)
STRESS_SIZING_TOL = 1e-5

#: A member at ``max_radius`` whose stress exceeds the limit by more than this fraction makes the
#: limit infeasible (the solve itself is accurate to ~1e-10).
STRESS_FEASIBILITY_TOL = 1e-6

#: Most frame solves of the finishing phase of a fully stressed design that did not converge: the
#: radii only grow (``max(r, required)``) until every member is within the limit and safe from
#: buckling, so the design handed on is feasible, a little heavier than the fixed point.
FINISH_ITERATIONS = 100

#: Effective length factor K of the Euler load of a compressed member (module docstring: its ends
#: held against relative sideways motion, their rotation not counted as restrained).
BUCKLING_LENGTH_FACTOR = 1.0

#: Optimality criteria: exponent of the radius update ``r <- r (B)^eta``. With a member compliance
#: ~ r^-p the fixed-point map contracts by ``|1 - eta (p + 2)|``: 0 for axial members (p = 2),
#: 1/2 for bending members (p = 4), so 0.25 converges for both without oscillation.
OC_EXPONENT = 0.25

#: Optimality criteria: largest relative change of a radius in one iteration.
OC_MOVE = 0.2

#: Optimality criteria stop when no radius changes by more than this fraction of the largest one
#: (3x3x3 lattice of tests/test_truss_sizing.py: 42 iterations; the KKT ratios then agree to 6e-6).
COMPLIANCE_SIZING_TOL = 1e-6

#: Relative accuracy of the volume reached by the bisection on the Lagrange multiplier.
VOLUME_RTOL = 1e-12


@dataclass
class SizingResult:
    """Radii chosen by a sizing method and the frame's response to them.

    Attributes
    ----------
    radii : (e,) float64
        Member radii (m).
    compliance : float
        ``f . u`` (J) at these radii.
    max_stress : float
        Largest member stress (Pa), see :meth:`stressform.fem.frame.FrameModel.stresses`.
    stresses : (e,) float64
        Largest normal stress of each member (Pa).
    axial_forces : (e,) float64
        Axial force of each member, tension positive (N); with several load cases the one of
        largest magnitude.
    volume : float
        ``sum pi r^2 l`` (m^3), node spheres not counted.
    displacements : (k, 6) float64
        Nodal displacements and rotations (m, rad) of the first load case.
    case_displacements : (c, k, 6) float64
        The same for every load case.
    case_compliance, case_max_stress : (c,) float64
        ``f_c . u_c`` (J) and the largest member stress (Pa) of each case.
    buckling_factor : (e,) float64
        ``P_cr / |N|`` of each member under its most compressive case (inf where no case
        compresses it); :func:`size_for_stress` keeps it at least its safety factor.
    history : list of dict
        One entry per iteration: ``iteration``, ``compliance``, ``max_stress``, ``volume`` (of the
        radii that were analysed) and ``change`` (largest radius change of the update, relative to
        that radius for the stress sizing, to the largest radius for the compliance sizing).
    converged : bool
        The change fell below the method's tolerance within ``iterations``.
    """

    radii: np.ndarray
    compliance: float
    max_stress: float
    stresses: np.ndarray
    axial_forces: np.ndarray
    volume: float
    displacements: np.ndarray
    history: list = field(default_factory=list)
    converged: bool = False
    case_displacements: np.ndarray | None = None
    case_compliance: np.ndarray | None = None
    case_max_stress: np.ndarray | None = None
    buckling_factor: np.ndarray | None = None

    @property
    def min_buckling_factor(self) -> float:
        """The least ``P_cr / |N|`` over the compressed members (inf when none is compressed)."""
        return float(self.buckling_factor.min(initial=np.inf)) if self.buckling_factor is not None else np.inf


def member_volume(lengths: np.ndarray, radii: np.ndarray) -> float:
    """``sum pi r^2 l`` (m^3) of cylinders of radii (e,) and lengths (e,); node spheres ignored."""
    return float(np.pi * np.sum(np.asarray(radii) ** 2 * np.asarray(lengths)))


def uniform_radius_for_volume(lengths: np.ndarray, volume: float) -> float:
    """The one radius (m) whose cylinders ``pi r^2 l`` (node spheres ignored) fill ``volume`` (m^3).

    Parameters
    ----------
    lengths : (e,) float64
        Member lengths (m).
    volume : float
        Material budget (m^3).
    """
    lengths = np.asarray(lengths, dtype=np.float64)
    total = float(np.sum(lengths))
    if not (np.all(np.isfinite(lengths)) and np.all(lengths >= 0) and total > 0):
        raise InputError("member lengths must be finite, non-negative and not all zero")
    if not (np.isfinite(volume) and volume > 0):
        raise InputError(f"the volume budget must be positive, got {volume!r}")
    return float(np.sqrt(volume / (np.pi * total)))


def fully_stressed_radius(axial: np.ndarray, moment: np.ndarray, stress_limit) -> np.ndarray:
    """Radius (e,) (m) at which ``|N| / (pi r^2) + 4 M / (pi r^3)`` equals ``stress_limit`` (one
    value or one per member).

    The positive root of ``pi s r^3 - |N| r - 4 M = 0`` (one sign change: exactly one), by Newton's
    method from ``sqrt(|N|/(pi s)) + cbrt(4 M/(pi s))``, which bounds it from above; the cubic is
    convex and increasing right of the root, so the iteration decreases monotonically onto it.
    Zero for a member without force.
    """
    b = np.abs(np.asarray(axial, dtype=np.float64))
    c = 4.0 * np.abs(np.asarray(moment, dtype=np.float64))
    a = np.broadcast_to(np.pi * np.asarray(stress_limit, dtype=np.float64), b.shape)
    r = np.sqrt(b / a) + np.cbrt(c / a)
    loaded = r > 0
    rl, bl, cl, al = r[loaded], b[loaded], c[loaded], a[loaded]
    for _ in range(100):
        step = (al * rl**3 - bl * rl - cl) / (3.0 * al * rl**2 - bl)
        rl = rl - step
        if np.all(np.abs(step) <= 1e-15 * rl):
            break
    r[loaded] = rl
    return r


def euler_load(lengths: np.ndarray, radii: np.ndarray, youngs_modulus: float,
               length_factor: float = BUCKLING_LENGTH_FACTOR) -> np.ndarray:
    """Euler buckling load ``pi^2 E I / (K l)^2`` (e,) (N) of solid round members, ``I = pi r^4 / 4``."""
    return np.pi**3 * youngs_modulus * np.asarray(radii) ** 4 / (4.0 * (length_factor * np.asarray(lengths)) ** 2)


def buckling_radius(axial: np.ndarray, lengths: np.ndarray, youngs_modulus: float, safety_factor: float,
                    length_factor: float = BUCKLING_LENGTH_FACTOR) -> np.ndarray:
    """Least radius (e,) (m) whose Euler load is ``safety_factor`` times the compression ``-N``
    (N, tension positive); zero for members in tension."""
    compression = np.maximum(-np.asarray(axial, dtype=np.float64), 0.0)
    return (4.0 * safety_factor * compression * (length_factor * np.asarray(lengths)) ** 2
            / (np.pi**3 * youngs_modulus)) ** 0.25


def _check_bounds(min_radius: float, max_radius: float) -> None:
    if not (np.isfinite(min_radius) and np.isfinite(max_radius) and 0 < min_radius <= max_radius):
        raise InputError(f"radius bounds must satisfy 0 < min_radius <= max_radius, got {min_radius!r}, {max_radius!r}")


def load_cases(loads: np.ndarray) -> np.ndarray:
    """``loads`` as (c, k, 6): one case (k, 6) gets a leading axis."""
    loads = np.asarray(loads, dtype=np.float64)
    return loads[None] if loads.ndim == 2 else loads


@dataclass
class _Response:
    """The frame's response at one set of radii over every load case (see module docstring)."""

    solutions: list
    axial: np.ndarray           # (c, e)
    moment: np.ndarray          # (c, e)
    stresses: np.ndarray        # (e,) envelope
    case_stresses: np.ndarray   # (c, e)

    @property
    def compliance(self) -> float:
        return float(sum(s.compliance for s in self.solutions))

    @property
    def envelope_axial(self) -> np.ndarray:
        """Per member the axial force of largest magnitude over the cases (e,)."""
        pick = np.argmax(np.abs(self.axial), axis=0)
        return self.axial[pick, np.arange(self.axial.shape[1])]


def _record(model, radii, fixed, loads, solver) -> _Response:
    """Solve every load case at ``radii``; axial forces, end moments and stresses."""
    solutions = model.solve_cases(radii, fixed, load_cases(loads), solver)
    axial, moment, stresses = [], [], []
    for solution in solutions:
        forces = model.end_forces(radii, solution.displacements)
        axial.append(forces[:, 6])
        moment.append(bending_moments(forces))
        stresses.append(stress_from_forces(radii, axial[-1], moment[-1])[0])
    case_stresses = np.array(stresses)
    return _Response(solutions, np.array(axial), np.array(moment), case_stresses.max(axis=0), case_stresses)


def _result(model, radii, response: _Response, history, converged) -> SizingResult:
    most_compressive = response.axial.min(axis=0)
    pcr = euler_load(model.lengths, radii, model.youngs_modulus)
    compressed = most_compressive < 0
    buckling = np.full(len(radii), np.inf)
    buckling[compressed] = pcr[compressed] / -most_compressive[compressed]
    return SizingResult(radii=radii, compliance=response.compliance,
                        max_stress=float(response.stresses.max(initial=0.0)), stresses=response.stresses,
                        axial_forces=response.envelope_axial, volume=member_volume(model.lengths, radii),
                        displacements=response.solutions[0].displacements, history=history, converged=converged,
                        case_displacements=np.array([s.displacements for s in response.solutions]),
                        case_compliance=np.array([s.compliance for s in response.solutions]),
                        case_max_stress=response.case_stresses.max(axis=1, initial=0.0),
                        buckling_factor=buckling)


def size_for_stress(nodes: np.ndarray, edges: np.ndarray, fixed, loads: np.ndarray, youngs_modulus: float,
                    poisson_ratio: float, stress_limit: float, min_radius: float, max_radius: float,
                    iterations: int = 100, initial_radii: np.ndarray | None = None,
                    solver: str = "auto", tol: float = STRESS_SIZING_TOL, units: str = "m",
                    buckling_safety: float | None = None,
                    length_factor: float = BUCKLING_LENGTH_FACTOR) -> SizingResult:
    """Fully stressed design of a frame: each member's largest stress at the limit, or at a bound,
    and every compressed member at least ``buckling_safety`` times its force from buckling.

    Each iteration solves every load case at the current radii and sets each member's radius to
    the largest of :func:`fully_stressed_radius` and :func:`buckling_radius` over the cases, within
    the bounds. That is the least radius meeting both under the current forces; a statically
    determinate frame reaches its least-volume design in one resize, an indeterminate one the
    fully stressed design, the classical approximation of it (its forces follow the stiffnesses).

    Parameters
    ----------
    nodes : (k, 3) float64
        Node positions (m).
    edges : (e, 2) int64
        Members.
    fixed : (k, 6) bool, (k,) bool or (m,) int64
        Supports, as in :func:`stressform.analysis.solve_frame`.
    loads : (k, 6) or (c, k, 6) float64
        Nodal forces and moments (N, N m) of one or c load cases.
    youngs_modulus, poisson_ratio : float
        E (Pa), nu.
    stress_limit : float or (e,) float64
        Allowable normal stress (Pa), e.g. yield strength / safety factor; per member for the
        correction loop (the limit over the solid / frame stress ratio measured near it).
    min_radius, max_radius : float
        Radius bounds (m); ``min_radius`` is the printable minimum.
    iterations : int
        Most frame solves of the resize loop.
    tol : float
        Stop when no radius changes by more than ``tol`` times itself.
    initial_radii : (e,) float64, optional
        Start; default ``max_radius`` everywhere (only indeterminate frames depend on it).
    solver : str
        Linear solver kind.
    buckling_safety : float, optional
        Safety factor against Euler buckling (``P_cr >= buckling_safety |N|``); None: no
        buckling constraint.
    length_factor : float
        Effective length factor K (module docstring).

    Returns
    -------
    SizingResult
        At the last radii (solved again there).

    Raises
    ------
    UnsolvableError
        If a member at ``max_radius`` is still above the limit, or buckles.
    """
    _check_bounds(min_radius, max_radius)
    if not (np.all(np.isfinite(stress_limit)) and np.all(np.asarray(stress_limit) > 0)):
        raise InputError(f"the stress limit must be positive, got {stress_limit!r}")
    stress_limit = np.broadcast_to(np.asarray(stress_limit, dtype=np.float64), (len(edges),))
    if buckling_safety is not None and not (np.isfinite(buckling_safety) and buckling_safety > 0):
        raise InputError(f"the buckling safety factor must be positive, got {buckling_safety!r}")
    model = FrameAnalysis(nodes, edges, youngs_modulus, poisson_ratio)
    e = len(model.edges)
    radii = np.full(e, float(max_radius)) if initial_radii is None else np.clip(
        np.asarray(initial_radii, dtype=np.float64), min_radius, max_radius)

    def required(response: _Response) -> np.ndarray:
        need = np.zeros(e)
        for axial, moment in zip(response.axial, response.moment):
            need = np.maximum(need, fully_stressed_radius(axial, moment, stress_limit))
            if buckling_safety is not None:
                need = np.maximum(need, buckling_radius(axial, model.lengths, youngs_modulus, buckling_safety,
                                                        length_factor))
        return need

    history, converged = [], False
    for iteration in range(max(int(iterations), 1)):
        response = _record(model, radii, fixed, loads, solver)
        resized = np.clip(required(response), min_radius, max_radius)
        change = float(np.max(np.abs(resized - radii) / radii, initial=0.0))
        history.append({"iteration": iteration, "compliance": response.compliance,
                        "max_stress": float(response.stresses.max(initial=0.0)),
                        "volume": member_volume(model.lengths, radii), "change": change})
        logger.debug("fully stressed design %d: max stress %.4g Pa, change %.3g", iteration,
                     history[-1]["max_stress"], change)
        radii = resized
        if change <= tol:
            converged = True
            break
    else:
        logger.info("fully stressed design did not converge in %d iterations (change %.3g); finishing with "
                    "growing radii only", iterations, change)
        # forces follow the stiffnesses, so the fixed-point iteration can creep for hundreds of
        # solves; growing only, each solve is a feasible step or a thickening of the members over
        for _ in range(FINISH_ITERATIONS):
            response = _record(model, radii, fixed, loads, solver)
            need = required(response)
            if np.all((need <= radii * (1 + tol)) | (radii >= max_radius)):
                break
            grown = np.clip(np.maximum(radii, need), min_radius, max_radius)
            history.append({"iteration": len(history), "compliance": response.compliance,
                            "max_stress": float(response.stresses.max(initial=0.0)),
                            "volume": member_volume(model.lengths, radii),
                            "change": float(np.max((grown - radii) / radii, initial=0.0)), "phase": "sizing-finish"})
            radii = grown
    response = _record(model, radii, fixed, loads, solver)
    result = _result(model, radii, response, history, converged)
    stresses = response.stresses
    at_max = radii >= max_radius
    over = np.flatnonzero((stresses > stress_limit * (1 + STRESS_FEASIBILITY_TOL)) & at_max)
    if over.size:
        worst = over[np.argmax(stresses[over])]
        raise UnsolvableError(f"stress limit {fmt_stress(stress_limit[worst])} infeasible: member {worst} reaches "
                              f"{fmt_stress(stresses[worst])} at max_radius {fmt_length(max_radius, units)}; "
                              "raise max_radius")
    if buckling_safety is not None:
        buckles = np.flatnonzero((result.buckling_factor < buckling_safety * (1 - STRESS_FEASIBILITY_TOL)) & at_max)
        if buckles.size:
            worst = buckles[np.argmin(result.buckling_factor[buckles])]
            raise UnsolvableError(f"buckling: member {worst} (length {fmt_length(model.lengths[worst], units)}) at "
                                  f"max_radius {fmt_length(max_radius, units)} buckles at "
                                  f"{result.buckling_factor[worst]:.3g} x its compression, below the safety factor "
                                  f"{buckling_safety:g}; raise max_radius")
    return result


def _oc_update(radii, benefit, lengths, volume, low, high):
    """Radii ``clip(r (benefit / lambda)^eta, low, high)`` with lambda bisected so that
    ``sum pi r^2 l = volume`` (volume monotone decreasing in lambda)."""
    def radii_for(lam):
        return np.clip(radii * (benefit / lam) ** OC_EXPONENT, low, high)

    positive = benefit[benefit > 0]
    if positive.size == 0:
        return radii.copy()
    # beyond these multipliers every member sits at its upper / lower move limit
    lo = np.log(positive.min()) - np.log(1.0 + OC_MOVE) / OC_EXPONENT - 1.0
    hi = np.log(positive.max()) - np.log(1.0 - OC_MOVE) / OC_EXPONENT + 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if member_volume(lengths, radii_for(np.exp(mid))) > volume:
            lo = mid
        else:
            hi = mid
        if hi - lo < VOLUME_RTOL:
            break
    return radii_for(np.exp(0.5 * (lo + hi)))


def size_for_compliance(nodes: np.ndarray, edges: np.ndarray, fixed, loads: np.ndarray, youngs_modulus: float,
                        poisson_ratio: float, volume: float, min_radius: float, max_radius: float,
                        iterations: int = 200, solver: str = "auto",
                        tol: float = COMPLIANCE_SIZING_TOL, units: str = "m") -> SizingResult:
    """Minimum-compliance radii for a volume budget by optimality criteria.

    Starts from the uniform radius of the budget; each iteration solves the frame, takes the exact
    gradient ``dC/dr`` (:meth:`stressform.fem.frame.FrameModel.compliance_gradient`) and sets
    ``r_i <- clip(r_i (B_i / lambda)^eta)`` with ``B_i = -dC/dr_i / (dV/dr_i)``,
    ``dV/dr_i = 2 pi r_i l_i``, the move limit ``OC_MOVE`` and the bounds, bisecting ``lambda`` so
    that the volume equals the budget. At convergence ``B_i = lambda`` for every member strictly
    between its bounds (the KKT condition of ``min C s.t. V <= volume``).

    Parameters
    ----------
    nodes, edges, fixed, loads, youngs_modulus, poisson_ratio, solver
        As in :func:`size_for_stress` (several load cases: the sum of their compliances).
    volume : float
        Material budget ``sum pi r^2 l`` (m^3), node spheres not counted.
    min_radius, max_radius : float
        Radius bounds (m).
    iterations : int
        Most OC iterations (frame solves).
    tol : float
        Stop when no radius changes by more than ``tol`` times the largest radius.

    Returns
    -------
    SizingResult

    Raises
    ------
    UnsolvableError
        If even ``min_radius`` everywhere exceeds the budget. A budget at or above ``max_radius``
        everywhere gives ``max_radius`` everywhere (compliance falls with every added material).
    """
    _check_bounds(min_radius, max_radius)
    model = FrameAnalysis(nodes, edges, youngs_modulus, poisson_ratio)
    lengths = model.lengths
    if not (np.isfinite(volume) and volume > 0):
        raise InputError(f"the volume budget must be positive, got {volume!r}")
    smallest, largest = member_volume(lengths, np.full(len(lengths), min_radius)), \
        member_volume(lengths, np.full(len(lengths), max_radius))
    if volume < smallest * (1 - VOLUME_RTOL):
        raise UnsolvableError(f"volume budget {fmt_volume(volume, units)} is below {fmt_volume(smallest, units)}, the "
                              f"volume of every member at min_radius {fmt_length(min_radius, units)}; raise the budget")
    history, converged = [], False
    if volume >= largest:
        radii = np.full(len(lengths), float(max_radius))
        return _result(model, radii, _record(model, radii, fixed, loads, solver), history, True)
    radii = np.full(len(lengths), np.clip(uniform_radius_for_volume(lengths, volume), min_radius, max_radius))
    for iteration in range(max(int(iterations), 1)):
        response = _record(model, radii, fixed, loads, solver)
        gradient = sum(model.compliance_gradient(radii, s.displacements) for s in response.solutions)
        benefit = np.maximum(-gradient, 0.0) / (2.0 * np.pi * radii * lengths)
        low = np.maximum(min_radius, radii * (1.0 - OC_MOVE))
        high = np.minimum(max_radius, radii * (1.0 + OC_MOVE))
        updated = _oc_update(radii, benefit, lengths, volume, low, high)
        change = float(np.max(np.abs(updated - radii)) / radii.max())
        history.append({"iteration": iteration, "compliance": response.compliance,
                        "max_stress": float(response.stresses.max(initial=0.0)),
                        "volume": member_volume(lengths, radii), "change": change})
        logger.debug("optimality criteria %d: compliance %.6g J, change %.3g", iteration, response.compliance, change)
        radii = updated
        if change <= tol:
            converged = True
            break
    else:
        logger.warning("optimality criteria did not converge in %d iterations (change %.3g)", iterations, change)
    return _result(model, radii, _record(model, radii, fixed, loads, solver), history, converged)


def frame_response(model: FrameAnalysis, radii: np.ndarray, fixed, loads: np.ndarray,
                   solver: str = "auto") -> SizingResult:
    """The frame ``model`` (a :class:`stressform.analysis.FrameAnalysis`) solved at ``radii`` (e,)
    for one (k, 6) or several (c, k, 6) load cases, as a :class:`SizingResult` without history."""
    radii = np.asarray(radii, dtype=np.float64)
    return _result(model, radii, _record(model, radii, fixed, loads, solver), [], True)
