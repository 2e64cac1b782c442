"""Sweep files (docs/sweep.md) -> the variants of one base problem, each validated as a problem.

A sweep file names a base problem and its axes: problem keys by their dotted path (a load, support
or probe by its ``name``: ``loads.tip.force``), each with a list or a range of values. ``grid``
takes every combination (the first axis varies slowest), ``zip`` the i-th value of every axis,
``sample`` a Latin-hypercube (or plain random) sample of ``samples`` points.

    >>> sweep = load_sweep("bracket-sweep.toml")            # doctest: +SKIP
    >>> [(v.name, v.params) for v in sweep.variants][:1]     # doctest: +SKIP
    [('v00', {'optimize.max_stress': 20000000.0, 'loads.tip.force': [0, 0, -200.0]})]

Every variant's problem dictionary is validated by the problem file's own models
(``problem.parse_problem``) before anything runs: a bad one is an InputError (exit 2) naming the
sweep file, the variant, its axis values and the problem key. Nothing here runs or writes.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from ..errors import InputError
from ..options.common import Integer, Number
from ..problem import _pydantic_message, parse_problem, tomllib

#: Arrays of tables whose items a key path may name by their ``name`` (singular for messages).
NAMED_ARRAYS = {"loads": "load", "supports": "support", "probes": "probe"}
MODES = ("grid", "zip", "sample")
#: The page of the sweep file's contract, named by messages about its keys.
SWEEP_DOCS = "docs/sweep.md"
#: How many failing variants a validation error lists by name before counting the rest.
LISTED_FAILURES = 3


class _SweepModel(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RangeSpec(_SweepModel):
    """``{ start, stop, num | step, scale }``: ``num`` evenly spaced values from ``start`` to ``stop``
    (both included; ``scale = "log"``: geometrically spaced), or ``start, start + step, ...`` up to
    ``stop``; in ``sample`` mode with neither, any value in [start, stop]. Integer ends give integers."""

    start: Number
    stop: Number
    num: Optional[Integer] = None
    step: Optional[Number] = None
    scale: Literal["linear", "log"] = "linear"


class SweepSpec(_SweepModel):
    """The ``[sweep]`` table."""

    problem: str
    mode: Literal["grid", "zip", "sample"] = "grid"
    samples: Optional[Integer] = None
    seed: Integer = 0
    sampling: Literal["latin-hypercube", "random"] = "latin-hypercube"
    axes: dict[str, Any]


class SweepFile(_SweepModel):
    sweep: SweepSpec


@dataclass(frozen=True)
class Axis:
    """One axis: its key path, its discrete ``values`` (None for a continuous range, sample mode
    only) and, for a continuous one, its range (``integer``: its ends are integers, so are its values)."""

    key: str
    values: Optional[tuple]
    range: Optional[RangeSpec] = None
    integer: bool = False


@dataclass(frozen=True)
class Variant:
    """One point of the sweep: ``name`` (its output folder), ``params`` (axis key path -> value),
    ``problem`` (the problem file's tables with the values set), ``mesh_path`` (its mesh, absolute)
    and ``sha`` (sha256 of the problem tables and the mesh bytes: what ``--resume`` matches)."""

    name: str
    params: dict
    problem: dict
    mesh_path: Path
    sha: str


@dataclass
class Sweep:
    """A validated sweep: the sweep file, its base problem and the variants in order."""

    path: Path
    problem_path: Path
    mode: str
    axes: tuple[Axis, ...]
    variants: list[Variant] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.path.stem

    @property
    def keys(self) -> list[str]:
        return [a.key for a in self.axes]


def _read_toml(path: Path, what: str) -> dict:
    """The tables of a TOML file (InputError naming ``what`` and the file when it cannot be read)."""
    if not path.is_file():
        raise InputError(f"{what} '{path}' not found")
    try:
        return tomllib.loads(path.read_bytes().decode("utf-8-sig"))
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path.name}: cannot be read as UTF-8 text ({e}); a {what} is TOML text") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path.name}: not valid TOML: {e}") from None


def _range_values(spec: RangeSpec, integer: bool, where: str, mode: str) -> Optional[tuple]:
    """The discrete values of a range (None: continuous, which only ``sample`` mode takes); rounded
    to integers when ``integer``."""
    if spec.num is not None and spec.step is not None:
        raise InputError(f"{where}: give num or step, not both")
    if spec.scale == "log" and (spec.start <= 0 or spec.stop <= 0):
        raise InputError(f"{where}: scale = \"log\" needs start and stop > 0, got {spec.start} and {spec.stop}")
    if spec.num is None and spec.step is None:
        if mode != "sample":
            raise InputError(f"{where}: a range needs num (how many values) or step in mode \"{mode}\"; only "
                             "mode \"sample\" draws from a continuous range")
        return None
    if spec.num is not None:
        if spec.num < 1:
            raise InputError(f"{where}.num: must be >= 1, got {spec.num}")
        space = np.geomspace if spec.scale == "log" else np.linspace
        values = space(spec.start, spec.stop, spec.num) if spec.num > 1 else np.array([spec.start], float)
    else:
        if spec.scale == "log":
            raise InputError(f"{where}: step is for scale = \"linear\"; give num for a log range")
        span = spec.stop - spec.start
        if spec.step == 0 or (span != 0 and math.copysign(1, spec.step) != math.copysign(1, span)):
            raise InputError(f"{where}.step: must be non-zero and lead from start to stop, got {spec.step}")
        count = int(math.floor(span / spec.step * (1 + 1e-12) + 1e-9)) + 1
        values = spec.start + spec.step * np.arange(count)
    return tuple(int(round(v)) if integer else float(v) for v in values)


def _axis(key: str, raw: Any, where: str, mode: str) -> Axis:
    if isinstance(raw, list):
        if not raw:
            raise InputError(f"{where}: an empty list; give at least one value")
        return Axis(key, tuple(raw))
    if isinstance(raw, dict):
        try:
            spec = RangeSpec.model_validate(raw)
        except ValidationError as err:
            raise InputError(f"{where}.{_pydantic_message(err, SWEEP_DOCS)}") from None
        integer = type(raw.get("start")) is int and type(raw.get("stop")) is int
        return Axis(key, _range_values(spec, integer, where, mode), spec, integer)
    raise InputError(f"{where}: expected a list of values or a range {{ start = .., stop = .., num = .. }}, "
                     f"got {raw!r}")


def _points(spec: SweepSpec, axes: tuple[Axis, ...], where: str) -> list[tuple]:
    """The axis values of each variant, in order."""
    if spec.mode != "sample" and (spec.samples is not None):
        raise InputError(f"{where}.samples: only mode = \"sample\" takes samples (mode is \"{spec.mode}\")")
    if spec.mode == "grid":
        return list(itertools.product(*(a.values for a in axes)))
    if spec.mode == "zip":
        lengths = {a.key: len(a.values) for a in axes}
        if len(set(lengths.values())) > 1:
            text = ", ".join(f'"{k}": {n}' for k, n in lengths.items())
            raise InputError(f"{where}.axes: mode = \"zip\" takes the i-th value of every axis, so every axis needs "
                             f"as many values; got {text}")
        return list(zip(*(a.values for a in axes)))
    if spec.samples is None or spec.samples < 1:
        raise InputError(f"{where}.samples: mode = \"sample\" needs samples = N (N >= 1 variants)")
    if spec.sampling == "latin-hypercube":
        from scipy.stats import qmc

        unit = qmc.LatinHypercube(d=len(axes), seed=spec.seed).random(spec.samples)
    else:
        unit = np.random.default_rng(spec.seed).random((spec.samples, len(axes)))
    return [tuple(_sampled(a, u) for a, u in zip(axes, row)) for row in unit]


def _sampled(axis: Axis, u: float):
    """The value of ``axis`` at the unit-interval coordinate ``u`` (a stratum of a discrete axis)."""
    if axis.values is not None:
        return axis.values[min(int(u * len(axis.values)), len(axis.values) - 1)]
    r = axis.range
    if r.scale == "log":
        value = math.exp(math.log(r.start) + u * (math.log(r.stop) - math.log(r.start)))
    else:
        value = r.start + u * (r.stop - r.start)
    return int(round(value)) if axis.integer else float(value)


def set_key(data: dict, key: str, value: Any, problem_name: str) -> None:
    """Set the dotted ``key`` of the problem tables ``data`` to ``value`` in place. Tables on the
    way are created; an item of ``loads`` / ``supports`` / ``probes`` is named by its ``name`` (or
    its index), an item of a list of numbers by its index. ValueError saying what does not resolve."""
    parts = key.split(".")
    if not all(parts):
        raise ValueError("an empty part in the key path; write keys as table.key, e.g. optimize.max_stress")
    node: Any = data
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        here = ".".join(parts[:depth])
        if isinstance(node, list):
            index = _list_index(node, part, parts[depth - 1], problem_name)
            if last:
                node[index] = value
                return
            node = node[index]
        elif isinstance(node, dict):
            if last:
                node[part] = value
                return
            if part not in node:
                node[part] = [] if part in NAMED_ARRAYS and depth == 0 else {}
            node = node[part]
        else:
            raise ValueError(f"{here} is a value ({node!r}), not a table: it has no key '{part}'")


def _list_index(items: list, part: str, array: str, problem_name: str) -> int:
    """The index of the item ``part`` names in ``items``: the table whose ``name`` it is, else an index."""
    named = [i for i, it in enumerate(items) if isinstance(it, dict) and it.get("name") == part]
    if named:
        return named[0]
    if part.lstrip("-").isdigit() and -len(items) <= int(part) < len(items):
        return int(part) % len(items)
    if array in NAMED_ARRAYS:
        names = [it.get("name") for it in items if isinstance(it, dict) and it.get("name")]
        what = NAMED_ARRAYS[array]
        listed = f"its {array}: {', '.join(names)}" if names else f"its {array} have no names"
        raise ValueError(f"{problem_name} has no {what} named '{part}' ({listed}); name the {what} by its name "
                         f"or its index 0..{len(items) - 1}")
    raise ValueError(f"'{part}' is not an index of {array} (a list of {len(items)}): give 0..{len(items) - 1}")


def _sha(problem: dict, mesh_sha: str) -> str:
    text = json.dumps(problem, sort_keys=True, default=str) + mesh_sha
    return hashlib.sha256(text.encode()).hexdigest()


def _shown(value: Any) -> str:
    """A value as a message shows it: TOML-like, floats to 6 digits (``2e+07``, ``[0, 0, -5]``)."""
    if isinstance(value, float):
        return format(value, ".6g")
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_shown(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_shown(v)}" for k, v in value.items()) + " }"
    return json.dumps(value)


def params_text(params: dict) -> str:
    """``optimize.max_stress = 2e+07, loads.tip.force = [0, 0, -5]``: a variant's axis values."""
    return ", ".join(f"{k} = {_shown(v)}" for k, v in params.items())


def variant_problems(spec: SweepSpec, base: dict, axes: tuple[Axis, ...], sweep_name: str, problem_name: str,
                     where: str) -> list[tuple[str, dict, dict]]:
    """(name, params, problem tables) of every variant: the base tables with its values set."""
    points = _points(spec, axes, where)
    width = max(2, len(str(len(points) - 1)))
    out = []
    for i, point in enumerate(points):
        data = copy.deepcopy(base)
        params = {}
        for axis, value in zip(axes, point):
            value = copy.deepcopy(value)
            try:
                set_key(data, axis.key, value, problem_name)
            except ValueError as e:
                raise InputError(f"{sweep_name}: sweep.axes.\"{axis.key}\": {e}") from None
            params[axis.key] = value
        out.append((f"v{i:0{width}d}", params, data))
    return out


def parse_sweep(data: dict, path: Path) -> Sweep:
    """Validate the tables of a sweep file read from ``path`` (the base problem relative to it) and
    every variant's problem; InputError (exit 2) naming the file, variant and key otherwise."""
    path = Path(path)
    file = path.name
    try:
        spec = SweepFile.model_validate(data).sweep
    except ValidationError as err:
        raise InputError(f"{file}: {_pydantic_message(err, SWEEP_DOCS)}") from None
    if not spec.axes:
        raise InputError(f"{file}: sweep.axes: no axes; give at least one problem key with its values, e.g. "
                         "\"optimize.max_stress\" = [20e6, 30e6]")
    axes = tuple(_axis(k, v, f"{file}: sweep.axes.\"{k}\"", spec.mode) for k, v in spec.axes.items())
    problem_path = (path.parent / spec.problem).resolve()
    base = _read_toml(problem_path, "problem file")
    base.pop("check", None)            # the base problem's expected figures (examples' [check]) are not a variant's
    sweep = Sweep(path=path.resolve(), problem_path=problem_path, mode=spec.mode, axes=axes)
    rows = variant_problems(spec, base, axes, file, problem_path.name, f"{file}: sweep")
    failures, mesh_shas = [], {}
    for name, params, problem in rows:
        try:
            mesh_path = parse_problem(problem, problem_path).mesh_path   # the problem file's own checks
        except InputError as e:
            failures.append(f"variant {name} ({params_text(params)}): {e}")
            continue
        if mesh_path not in mesh_shas:
            mesh_shas[mesh_path] = hashlib.sha256(mesh_path.read_bytes()).hexdigest()
        sweep.variants.append(Variant(name, params, problem, mesh_path, _sha(problem, mesh_shas[mesh_path])))
    if failures:
        more = len(failures) - LISTED_FAILURES
        rest = f"; {more} more variant{'s' if more > 1 else ''} fail too" if more > 0 else ""
        raise InputError(f"{file}: {'; '.join(failures[:LISTED_FAILURES])}{rest} ({len(failures)} of {len(rows)} "
                         "variants are not valid problems; change the axis values or the base problem; nothing "
                         "was run)")
    return sweep


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file (TOML) and every variant of its base problem."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"sweep file '{path}' is a folder; give the sweep's .toml file")
    return parse_sweep(_read_toml(path, "sweep file"), path)


__all__ = ["load_sweep", "parse_sweep", "Sweep", "Variant", "Axis", "set_key", "params_text", "MODES"]
