"""Problem files the web app writes: a problem dictionary (the TOML's tables) to TOML text, its
validation by the same pydantic models the command line uses, with each error tied to its key,
and the faces each selector of a problem selects on the mesh (to show them on the model).

The app's set-up is a plain problem dictionary; ``problem_toml`` writes it so that ``tomllib``
reads back the same dictionary, and ``stressform run`` on that file runs the same problem.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from ..errors import InputError

#: Table order of a written problem file (DESIGN.md's contract); arrays of tables are marked.
TABLES = ("geometry", "material", "supports", "loads", "probes", "analysis", "verdict", "print", "optimize")
ARRAYS_OF_TABLES = ("supports", "loads", "probes")
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE_KEY.match(k) else _string(k)


def _string(s: str) -> str:
    out = s.replace("\\", "\\\\").replace('"', '\\"')
    out = "".join(c if c >= " " or c == "\t" else f"\\u{ord(c):04x}" for c in out)
    return f'"{out}"'


def toml_value(v) -> str:
    """One TOML value: a string, bool, int, float (``repr``, so it reads back exactly), list or inline table."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if not math.isfinite(v):
            raise InputError(f"value {v}: not a finite number")
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(str(k))} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise InputError(f"value {v!r}: not a TOML value")


def _table(name: str, table: dict, header: str) -> str:
    lines = [header.format(name)]
    lines += [f"{_key(str(k))} = {toml_value(v)}" for k, v in table.items() if v is not None]
    return "\n".join(lines)


def problem_toml(doc: dict, comment: str = "") -> str:
    """TOML text of a problem dictionary ``doc`` (tables in ``TABLES`` order, then any other);
    ``comment`` lines go on top."""
    parts = [f"# {line}" for line in comment.splitlines()] if comment else []
    names = [t for t in TABLES if t in doc] + [t for t in doc if t not in TABLES]
    for name in names:
        value = doc[name]
        if name in ARRAYS_OF_TABLES:
            for item in value:
                parts += ["", _table(name, item, "[[{}]]")]
        elif isinstance(value, dict):
            parts += ["", _table(name, value, "[{}]")]
        else:
            raise InputError(f"problem: {name}: expected a table")
    return "\n".join(parts).lstrip("\n") + "\n"


def field_errors(message: str, file: str) -> list[dict]:
    """``[{"key": "supports[0].fix", "message": ...}]`` of a one-line InputError from validating
    ``file`` (``"<file>: <key>: <message>"``); the key is "" where the message names none."""
    text = message[len(file) + 2:] if message.startswith(f"{file}: ") else message
    m = re.match(r"^([A-Za-z_][A-Za-z0-9_]*(?:\[\d+\])?(?:\.[A-Za-z_][A-Za-z0-9_]*(?:\[\d+\])?)*)(?::| =) ?(.*)$", text)
    if m and (m.group(1).split(".")[0].split("[")[0] in TABLES):
        return [{"key": m.group(1), "message": text}]
    return [{"key": "", "message": text}]


def validate(doc: dict, path: Path):
    """The validated :class:`stressform.problem.Problem` of ``doc`` as if read from ``path``
    (relative mesh paths resolve beside it), or InputError with the CLI's one-line message."""
    from ..problem import parse_problem

    problem = parse_problem(doc, path)
    if problem.options is None and doc.get("optimize"):
        raise InputError(f"{path.name}: optimize: not a method's options")
    return problem


def selection_faces(doc: dict, V: np.ndarray, F: np.ndarray, face_groups=None, group_names=()) -> dict:
    """The faces (sorted ids) each support and load of ``doc`` selects on the mesh ``V (n, 3)``
    (mesh units, as in the file), ``F (m, 3)``: ``{"supports": [[ids], ...], "loads": [...]}``;
    a selector that does not parse or selects nothing gives an empty list."""
    from ..geometry.selectors import SelectionDomain, select
    from ..problem import parse_selector

    dom = SelectionDomain(np.asarray(V, np.float64), np.asarray(F, np.int64),
                          face_groups=None if face_groups is None else np.asarray(face_groups),
                          group_names=tuple(group_names))
    out = {}
    for table in ("supports", "loads"):
        ids = []
        for item in doc.get(table, []):
            try:
                sel = select(parse_selector(item.get("select", "all")), dom, strict=False)
                ids.append(np.flatnonzero(sel.faces).tolist())
            except (ValueError, InputError):
                ids.append([])
        out[table] = ids
    return out
