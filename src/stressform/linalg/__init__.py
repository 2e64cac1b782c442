"""Linear solvers for SPD stiffness systems, and rigid-body modes / support checks.

``solvers``: one interface (:class:`LinearSolver`: factorize once, solve many) over PARDISO,
AMG-preconditioned CG and SuperLU, chosen by size with :func:`make_solver`. ``rigid``: rigid-body
modes (AMG near-null-space) and the free rigid motions that the supports leave, named in words
before a solve would fail.
"""

from stressform.linalg.rigid import (
    FreeMotion,
    check_supported,
    connected_components,
    free_motions,
    free_rigid_motions,
    rigid_body_modes,
    translational_supports,
)
from stressform.linalg.solvers import (
    AMGCGSolver,
    LinearSolver,
    PardisoSolver,
    SolveInfo,
    SuperLUSolver,
    direct_memory_estimate,
    make_solver,
    solve,
)

__all__ = [
    "AMGCGSolver",
    "FreeMotion",
    "LinearSolver",
    "PardisoSolver",
    "SolveInfo",
    "SuperLUSolver",
    "check_supported",
    "connected_components",
    "direct_memory_estimate",
    "free_motions",
    "free_rigid_motions",
    "make_solver",
    "rigid_body_modes",
    "solve",
    "translational_supports",
]
