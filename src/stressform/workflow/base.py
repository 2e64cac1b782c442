"""The interface every method's workflow implements, and the objects it passes along.

A workflow turns a validated problem into files in four steps (DESIGN.md, layer ``workflow``):
``optimize`` (the method computes a design and writes nothing), ``verify`` (the independent P2 solid
check of the part it prints), ``baseline`` (the same-weight alternative, checked the same way) and
``write`` (meshes, fields, report.html and result.json, built by ``report.result.run_result``).
``workflow.run`` is the one path through them that the command line, the Python API and
``compare`` share.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

Progress = Callable[[str], None]


def quiet(msg: str) -> None:
    """A progress callback that prints nothing."""


def write_part(out: Path, name: str, V, F, problem, prefix: str = "") -> tuple[dict, dict]:
    """The printed part as ``name`` (STL, the main mesh) and beside it as ``<stem>.3mf``, which
    declares the problem's units; ``V`` in those units. Stray bodies of no volume (slivers of the
    boolean, ``geometry.printability.drop_stray_bodies``) are left out of both files; the mesh is
    written as float32 rounds it, with vertices that would round onto one point kept one float32
    step apart (``geometry.printability.float32_printable``), so a reader's weld keeps its topology.

    Returns (result.json's ``outputs`` entries ``mesh`` and ``mesh_3mf``, with ``prefix`` -- e.g. a
    sub-folder -- before each name; the ``print`` block: ``bodies`` (of positive volume), ``cavities``
    (closed voids inside them), ``stray_bodies_dropped``,
    ``watertight`` (of the file as written), ``float32_separated`` (vertices kept apart), ``nozzle`` (m), and with ``[print] build_direction`` the ``overhang`` area (m^2)
    and fraction beyond ``overhang_angle``).
    """
    from ..geometry.mesh_io import write_mesh
    from ..geometry.printability import body_counts, drop_stray_bodies, float32_printable, overhang

    F, dropped = drop_stray_bodies(V, F)
    V, F, rounded = float32_printable(V, F)
    name_3mf = str(Path(name).with_suffix(".3mf"))
    write_mesh(out / name, V, F)
    write_mesh(out / name_3mf, V, F, unit=problem.units)
    spec, to_si = problem.printing, problem.length_to_si
    n_bodies, n_cavities = body_counts(V, F)
    printed = {"bodies": n_bodies, "cavities": n_cavities, "stray_bodies_dropped": dropped,
               "watertight": rounded["watertight"], "float32_separated": rounded["separated"],
               "nozzle": problem.nozzle * to_si,
               "nozzle_from": "print.nozzle" if spec.nozzle is not None else "default (0.4 mm)"}
    if spec.build_direction is not None:
        o = overhang(V, F, spec.build_direction, spec.overhang_angle)
        printed["build_direction"] = [float(x) for x in spec.build_direction]
        printed["overhang"] = {"area": o["area"] * to_si**2, "fraction": o["fraction"],
                               "angle_deg": float(spec.overhang_angle)}
    return {"mesh": prefix + name, "mesh_3mf": prefix + name_3mf}, printed


def round_history(previous: list[dict], new: list[dict], round_: int) -> list[dict]:
    """The history of a corrected design: the entries of the design it was corrected from, then its
    own (``round`` = ``round_ + 1``). The previous entries are tagged ``round`` = ``round_`` in place
    where not yet tagged, so that design's own history says its round if the loop keeps it."""
    for h in previous:
        h.setdefault("round", round_)
    return list(previous) + [dict(h, round=round_ + 1) for h in new]


def over_limit_nodes(check, limit: float):
    """The verified solid's nodes outside the singular zone whose regular nodal von Mises exceeds
    ``limit`` (Pa): (points (p, 3) m, von Mises (p,) Pa), empty arrays when none (the correction
    loop's input, issue 22)."""
    a = check.part.analysis
    outside = ~a.stress_zone["in_zone"]
    vm = a.vertex_von_mises[outside]
    over = vm > limit
    return a.model.points[outside][over], vm[over]


@dataclass
class Check:
    """The independent solid check of a part.

    part : the part's :class:`stressform.verification.Verification` (None when it could not be checked).
    entry : extra entries of result.json's ``"verification"`` block (method-specific figures such as
        engrave's ``e_over_e0``), merged over ``{"metrics", "mesh", "order": 2}``.
    extra : any further objects the method's baseline or writer needs (e.g. the un-engraved shell's
        check, the truss's axis-lattice check).
    notes : what the check found worth telling (result.json ``notes``).
    """

    part: Any
    entry: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    seconds: float = 0.0


@dataclass
class Baseline:
    """The same-weight alternative of a part: result.json's ``"baseline"`` entry (SI) and, where the
    method reports a second one, entries for its ``"method"`` block (``method_entries``)."""

    entry: dict | None
    method_entries: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)


@dataclass
class RunResult:
    """What ``stressform.run`` / ``analyze`` / ``verify`` return: result.json as a dict plus the
    folder it was written to.

    ``metrics`` : the part's figures (SI; verified when the part was checked, see result.json);
    ``baseline`` : the same-weight baseline entry or None; ``verdict`` : the verdict block or None;
    ``outputs`` : file role -> absolute path; ``to_json()`` : result.json's text.
    """

    result: dict
    out: Path | None = None
    #: The solid check of the part (:class:`Check`; None when not checked). Not part of result.json:
    #: it holds the checked model and fields (``check.part.analysis``) for callers such as compare.
    check: Any = field(default=None, repr=False, compare=False)

    @property
    def metrics(self) -> dict:
        return self.result.get("metrics", {})

    @property
    def baseline(self) -> dict | None:
        return self.result.get("baseline")

    @property
    def verification(self) -> dict | None:
        return self.result.get("verification")

    @property
    def verdict(self) -> dict | None:
        return self.result.get("verdict")

    @property
    def method(self) -> dict:
        return self.result.get("method", {})

    @property
    def notes(self) -> list:
        return self.result.get("notes", [])

    @property
    def outputs(self) -> dict:
        outs = self.result.get("outputs", {})
        base = self.out if self.out is not None else Path(".")
        return {k: (base / v).resolve() for k, v in outs.items() if isinstance(v, str)}

    def to_json(self) -> str:
        return json.dumps(self.result, indent=2)

    def __repr__(self) -> str:
        m = self.metrics
        c = m.get("compliance")
        return (f"RunResult(command={self.result.get('command')!r}, problem={self.result.get('problem')!r}, "
                f"compliance={c!r}, out={str(self.out) if self.out else None!r})")


class Workflow:
    """One method's path from a problem to its files. Subclasses set ``name``, ``resumable`` (with
    ``checkpoint_name``) and implement the four steps and ``summary``."""

    name: str = ""
    #: The method's ``[optimize]`` model (stressform.options), validated when the problem loads.
    options: type | None = None
    #: Whether ``optimize`` checkpoints each iteration and continues with ``resume``.
    resumable: bool = False
    checkpoint_name: str | None = None
    #: The printed part's mesh file (result.json ``outputs.mesh``).
    mesh_name: str = ""
    #: Whether ``optimize`` takes ``preview=True`` (the start without any analysis); other methods
    #: preview with ``max_iterations = 0`` alone.
    previewable: bool = False

    def optimize(self, problem, progress: Progress, checkpoint: Path | None, resume: bool):
        """The method's design (its own result object); writes nothing."""
        raise NotImplementedError

    def verify(self, problem, design, progress: Progress) -> Check | None:
        """The P2 solid check of the printed part (None: the method has nothing to check)."""
        return None

    def baseline(self, problem, design, check: Check | None, progress: Progress) -> Baseline | None:
        """The same-weight baseline (None when there is none or the part was not checked)."""
        return None

    def write(self, out: Path, problem, design, check: Check | None, baseline: Baseline | None,
              timings: dict, facts: dict | None = None) -> dict:
        """Write the files into ``out``; returns result.json's dict (also written). ``facts`` go to
        the verdict (``report.result.run_result``)."""
        raise NotImplementedError

    def correction_rounds(self, problem) -> int:
        """Most rounds of the correction loop (``workflow.run``): 0 for a method without one."""
        return 0

    def correct(self, problem, design, check: Check, round_: int, progress: Progress):
        """The design re-optimized where its solid check exceeded the stress limit, and a dict of what
        was corrected (result.json ``correction.rounds``); None when there is nothing to correct, or
        (None, dict) when the excess is where the method's model cannot correct it (the dict says
        where and why, into the round's entry)."""
        return None

    #: Whether :meth:`repair` is implemented (the loop then tries it once after a stall).
    repairs = False

    def repair(self, problem, design, check: Check, round_: int, progress: Progress):
        """As :meth:`correct`, for the loop's one try after a stalled round: from the best design so
        far, correct where its check exceeded the limit while only adding material, so the excess
        cannot move elsewhere. None: the method has no such round (the loop stops at the stall)."""
        return None

    def facts(self, problem, design, check: Check | None) -> dict:
        """What the verdict needs beyond result.json's metrics (``stressform.verdict.build_verdict``):
        the checked solid's size, pieces and stress locations; methods add ``min_feature`` and their
        own ``checks``."""
        from ..verdict import analysis_facts

        if check is not None and check.part is not None:
            return analysis_facts(check.part.analysis)
        return {}

    def summary(self, result: dict, problem, out: Path) -> list[str]:
        """A few lines for the console after the run."""
        return []
