"""Checkpoints of the iterating methods: one file written after every iteration, read by ``resume``.

A checkpoint is an ``.npz`` archive (no pickle): every array of the state under its key path
(``best.alpha``, ``history.3.histogram``, ...) and one JSON string, ``__meta__``, holding the format,
the problem's :func:`fingerprint` and the state's tree with its scalars, strings, lists, tuples
and ``None`` (arrays appear there as ``{"__npz__": key}``). Floats round-trip exactly: JSON
writes Python floats by ``repr`` (including NaN and infinities), arrays keep their bytes.

:func:`save` writes atomically (a temporary file in the same folder, then ``os.replace``), so a run
killed while writing leaves the previous checkpoint whole. :func:`load` returns the state or, when
the file is missing, unreadable, of another format or of another problem, ``None`` and the note
the method adds to its result's ``notes`` before it starts over.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from ..files import atomic_path

#: The format tag in every checkpoint; a file with another tag is not read.
FORMAT = "stressform-checkpoint/1"
_META = "__meta__"
_ARRAY = "__npz__"
_TUPLE = "__tuple__"


# ------------------------------------------------------------------------------------------------
# the problem's fingerprint

def _plain(obj):
    """``obj`` as JSON-able data: dataclasses as dicts of their fields, tuples as lists, arrays
    and numpy scalars as Python numbers, paths as strings, anything else by its repr."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    return repr(obj)


def fingerprint(problem, exclude: Iterable[str] = ("max_iterations",)) -> str:
    """sha256 (hex) of what a checkpoint depends on: the mesh file's bytes and the problem's physics
    and options (kind, units, scale, thickness, material, supports, loads, analysis settings and
    the ``[optimize]`` table without the keys in ``exclude``, by default ``max_iterations``, so that
    an interrupted run can be resumed with more iterations) as canonical JSON (sorted keys)."""
    exclude = set(exclude)
    physics = {
        "kind": problem.kind, "units": problem.units, "scale": problem.scale, "thickness": problem.thickness,
        "material": problem.material, "supports": problem.supports, "loads": problem.loads,
        "solver": problem.solver, "order": problem.order, "repair": problem.repair,
        "optimize": {k: v for k, v in (problem.optimize or {}).items() if k not in exclude},
    }
    text = json.dumps(_plain(physics), sort_keys=True, separators=(",", ":"))
    h = hashlib.sha256(Path(problem.mesh_path).read_bytes())
    h.update(b"\0")
    h.update(text.encode())
    return h.hexdigest()


# ------------------------------------------------------------------------------------------------
# state <-> (JSON tree, arrays)

def _encode(obj, path: str, arrays: dict):
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise TypeError(f"checkpoint: {path or 'state'} is an object array (not storable without pickle)")
        key = path or "state"
        while key in arrays or key == _META:
            key += "'"
        arrays[key] = obj
        return {_ARRAY: key}
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise TypeError(f"checkpoint: {path or 'state'} has a key {k!r} that is not a string")
            out[k] = _encode(v, f"{path}.{k}" if path else k, arrays)
        return out
    if isinstance(obj, list):
        return [_encode(v, f"{path}.{i}", arrays) for i, v in enumerate(obj)]
    if isinstance(obj, tuple):
        return {_TUPLE: [_encode(v, f"{path}.{i}", arrays) for i, v in enumerate(obj)]}
    if isinstance(obj, np.generic):
        return obj.item()
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise TypeError(f"checkpoint: {path or 'state'} is a {type(obj).__name__}, not storable")


def _decode(obj, arrays):
    if isinstance(obj, dict):
        if len(obj) == 1 and _ARRAY in obj:
            return arrays[obj[_ARRAY]]
        if len(obj) == 1 and _TUPLE in obj:
            return tuple(_decode(v, arrays) for v in obj[_TUPLE])
        return {k: _decode(v, arrays) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_decode(v, arrays) for v in obj]
    return obj


# ------------------------------------------------------------------------------------------------
# files

def save(path: str | Path, state: dict, fingerprint: str) -> None:
    """Write ``state`` (nested dicts, lists and tuples of arrays, numbers, strings, booleans and
    ``None``; string keys) to ``path`` atomically, tagged with the problem's ``fingerprint``."""
    arrays: dict = {}
    tree = _encode(state, "", arrays)
    meta = json.dumps({"format": FORMAT, "fingerprint": fingerprint, "state": tree})
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **{_META: np.array(meta)}, **arrays)


def load(path: str | Path, fingerprint: str, required: Iterable[str] = ()) -> tuple[dict | None, str | None]:
    """The state saved in ``path`` for a problem of this ``fingerprint``, and ``None``; or ``None``
    and why not, as a note ("no checkpoint ...", "... written for another problem/mesh ...",
    "... unreadable (...) ..."). ``required``: top-level keys the state must have."""
    path = Path(path)
    if not path.is_file():
        return None, f"no checkpoint {path.name} to resume from; started from the beginning"
    try:
        with np.load(path, allow_pickle=False) as data:
            if _META not in data.files:
                raise ValueError("no metadata entry")
            meta = json.loads(str(data[_META][()]))
            if not isinstance(meta, dict) or meta.get("format") != FORMAT:
                raise ValueError(f"not a {FORMAT} file")
            if meta.get("fingerprint") != fingerprint:
                return None, f"checkpoint {path.name} was written for another problem/mesh; started over"
            arrays = {k: data[k] for k in data.files if k != _META}
        state = _decode(meta["state"], arrays)
        missing = [k for k in required if k not in state]
        if missing:
            raise ValueError(f"no {', '.join(missing)}")
    except Exception as exc:   # a truncated or damaged file fails in zipfile, numpy or json alike
        return None, f"checkpoint {path.name} unreadable ({type(exc).__name__}: {exc}); started over"
    return state, None


def resume_state(path: str | Path, fingerprint: str, notes: list, progress=None, required: Iterable[str] = (),
                 check: Callable[[dict], str | None] | None = None) -> dict | None:
    """:func:`load` for a method's ``resume``: the state, or None to start over. The note (why it
    starts over, or "resumed from checkpoint ... after iteration k", from the state's
    ``"iteration"``) is appended to ``notes`` and reported through ``progress``. ``check(state)``
    may refuse a state that does not fit the rebuilt problem (a reason, or None)."""
    path = Path(path)
    state, note = load(path, fingerprint, required)
    if state is not None and check is not None:
        reason = check(state)
        if reason:
            state, note = None, f"checkpoint {path.name} unreadable ({reason}); started over"
    if state is not None:
        note = f"resumed from checkpoint {path.name} after iteration {state['iteration']}"
    notes.append(note)
    if progress is not None:
        progress(note)
    return state
