"""Issue 23, acceptance: random malformed problem files end as the contract says (DESIGN.md).

Hypothesis (derandomized: the same 200 cases on every machine, no example database) mutates the
small plate problem of conftest (100 x 20 mm, 160 shell triangles) -- values of the wrong type,
missing and extra keys, huge, tiny, negative, NaN and infinite numbers, random selectors, broken
TOML, unicode garbage, a BOM, binary bytes -- and runs each through ``stressform.cli.main`` in
process (``analyze``, or ``run --no-verify``). Every case must end with exit 0, 2 or 3 -- never 1
(a bug) nor a traceback -- and a failing one with exactly one line on stderr, ``error: ...``.
"""

from __future__ import annotations

import contextlib
import copy
import io
import math
import shutil
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import plate_problem
from stressform.cli import main

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: The keys a mutation may address, as paths into the problem's tables.
PATHS = [
    ("geometry", "mesh"), ("geometry", "kind"), ("geometry", "units"), ("geometry", "thickness"),
    ("geometry", "scale"), ("material", "preset"), ("material", "E"), ("material", "nu"),
    ("material", "density"), ("material", "yield_strength"), ("supports", 0, "select"), ("supports", 0, "fix"),
    ("supports", 0, "name"), ("loads", 0, "select"), ("loads", 0, "force"), ("loads", 0, "name"),
    ("loads", 0, "case"), ("analysis", "solver"), ("analysis", "order"), ("analysis", "repair"),
    ("verdict", "max_stress"), ("verdict", "min_feature"), ("probes", 0, "point"), ("probes", 0, "name"),
]

NUMBERS = st.one_of(
    st.sampled_from([0, -1, 1, 0.0, -0.0, 1e308, -1e308, 1e-308, 5e-324, 1e300, 1e-300, 1e32, 1e-12,
                     math.inf, -math.inf, math.nan, 2**63 - 1, -(2**63)]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
)
TEXT = st.one_of(st.sampled_from(["", " ", "all", "shell", "solid", "mm", "x", "pin", "plate.obj", ".", "..",
                                  "/", "nonexistent.stl", "plate.toml", "\u00e9\u00e8\u4e2d\u6587", "\U0001f4a5",
                                  "a\nb", "\x7f", "str", "int", "list"]),
                 st.text(max_size=12))
SCALARS = st.one_of(NUMBERS, TEXT, st.booleans())
VECTORS = st.lists(st.one_of(NUMBERS, TEXT), min_size=0, max_size=5)
SELECTOR_KINDS = ["all", "box", "plane", "sphere", "point", "vertices", "faces", "group", "facing", "extreme",
                  "all_of", "any_of", "not", "bogus"]
SELECTOR_PARAMS = ["min", "max", "point", "normal", "center", "radius", "ids", "name", "direction", "angle",
                   "axis", "side", "tol"]


def _selectors():
    leaf = st.one_of(
        TEXT,
        st.builds(lambda kind, params: {kind: params}, st.sampled_from(SELECTOR_KINDS),
                  st.one_of(SCALARS, VECTORS,
                            st.dictionaries(st.sampled_from(SELECTOR_PARAMS), st.one_of(SCALARS, VECTORS),
                                            max_size=3))),
        st.builds(lambda sel, key, v: {**sel, key: v},
                  st.just({"extreme": {"axis": "x", "side": "max"}}), st.sampled_from(["tol", "relative", "extra"]),
                  SCALARS),
    )
    return st.recursive(leaf, lambda inner: st.builds(lambda k, kids: {k: kids}, st.sampled_from(
        ["all_of", "any_of", "not"]), st.one_of(st.lists(inner, max_size=3), inner)), max_leaves=4)


VALUES = st.one_of(SCALARS, VECTORS, _selectors(), st.dictionaries(TEXT, SCALARS, max_size=2), st.none())


def _set(data: dict, path: tuple, value) -> None:
    """``data[path] = value`` (``None``: delete), creating missing tables and rows."""
    node = data
    for key, nxt in zip(path[:-1], path[1:]):
        if isinstance(node, list):
            while len(node) <= key:
                node.append({})
            node = node[key]
            continue
        if not isinstance(node.get(key), (dict, list)):
            node[key] = [] if isinstance(nxt, int) else {}
        node = node[key]
    last = path[-1]
    if isinstance(node, dict):
        if value is None:
            node.pop(last, None)
        else:
            node[last] = value


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return '"' + "".join(c if c.isprintable() and c not in '"\\' else f"\\u{ord(c):04x}"
                             if ord(c) < 0x10000 else f"\\U{ord(c):08x}" for c in v) + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{ " + ", ".join(f"{_toml_value(str(k))} = {_toml_value(x)}" for k, x in v.items()) + " }"


def to_toml(data: dict) -> str:
    """A problem dictionary as TOML: top-level tables, arrays of tables, inline tables below."""
    lines = []
    for name, table in data.items():
        if isinstance(table, list) and all(isinstance(r, dict) for r in table):
            for row in table:
                lines.append(f"[[{_toml_value(name)}]]")
                lines += [f"{_toml_value(str(k))} = {_toml_value(v)}" for k, v in row.items()]
        elif isinstance(table, dict):
            lines.append(f"[{_toml_value(name)}]")
            lines += [f"{_toml_value(str(k))} = {_toml_value(v)}" for k, v in table.items()]
        else:
            lines.insert(0, f"{_toml_value(str(name))} = {_toml_value(table)}")
    return "\n".join(lines) + "\n"


def _text_edit(kind: str, text: str, at: float, junk: str) -> bytes:
    """A text-level corruption of the serialized problem."""
    i = int(at * len(text))
    if kind == "truncate":
        return text[:i].encode()
    if kind == "insert":
        return (text[:i] + junk + text[i:]).encode("utf-8", "surrogatepass")
    if kind == "bom":
        return b"\xef\xbb\xbf" + text.encode()
    if kind == "binary":
        return text[:i].encode() + bytes(range(256)) + text[i:].encode()
    if kind == "latin-1":
        return (text[:i] + "\u00e9\u00fc" + text[i:]).encode("latin-1", "replace")
    if kind == "duplicate line":
        lines = text.splitlines(keepends=True)
        k = min(int(at * len(lines)), len(lines) - 1)
        return "".join(lines[:k + 1] + lines[k:]).encode()
    raise AssertionError(kind)


#: Changes that keep the problem plausible (so that some cases reach the solver: exit 0, or 3 when
#: the supports leave a motion free), with the key each one sets.
_COORD = st.floats(min_value=-20.0, max_value=120.0)
TWEAKS = st.one_of(
    st.tuples(st.just(("geometry", "thickness")), st.floats(min_value=0.1, max_value=20.0)),
    st.tuples(st.just(("material", "E")), st.floats(min_value=1e8, max_value=1e12)),
    st.tuples(st.just(("material", "nu")), st.floats(min_value=-0.9, max_value=0.49)),
    st.tuples(st.just(("loads", 0, "force")), st.lists(st.floats(min_value=-1e3, max_value=1e3), min_size=3,
                                                      max_size=3)),
    st.tuples(st.just(("supports", 0, "fix")), st.sampled_from(["all", "pin", ["x", "y", "z"], ["z"], ["x", "rz"],
                                                                ["y", "z", "rx"]])),
    st.tuples(st.sampled_from([("loads", 0, "select"), ("supports", 0, "select")]),
              st.builds(lambda a, b: {"box": {"min": [min(a, b), -1, -1], "max": [max(a, b), 21, 1]}},
                        _COORD, _COORD)),
    st.tuples(st.just(("analysis", "solver")), st.sampled_from(["auto", "direct", "amg", "superlu"])),
)

MUTATION = st.one_of(
    st.tuples(st.just("set"), TWEAKS).map(lambda t: ("set", t[1][0], t[1][1])),
    st.tuples(st.just("set"), TWEAKS).map(lambda t: ("set", t[1][0], t[1][1])),
    st.tuples(st.just("set"), st.sampled_from(PATHS), VALUES),
    st.tuples(st.just("delete"), st.sampled_from(PATHS), st.none()),
    st.tuples(st.just("extra"), st.sampled_from([("geometry",), ("material",), ("supports", 0), ("loads", 0),
                                                 ("analysis",), ("optimize",), ("bogus",), ()]),
              st.tuples(TEXT.filter(bool), VALUES)),
    st.tuples(st.just("selector"), st.sampled_from([("supports", 0, "select"), ("loads", 0, "select")]),
              _selectors()),
)
TEXT_EDIT = st.one_of(st.none(), st.none(), st.tuples(
    st.sampled_from(["truncate", "insert", "bom", "binary", "latin-1", "duplicate line"]),
    st.floats(min_value=0.0, max_value=1.0), st.text(min_size=1, max_size=8)))


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """The plate problem's folder and its tables."""
    folder = tmp_path_factory.mktemp("fuzz")
    path = plate_problem(folder)
    with open(path, "rb") as fh:
        return folder, tomllib.load(fh)


def _mutated(data: dict, mutations) -> dict:
    data = copy.deepcopy(data)
    for op, path, value in mutations:
        if op == "extra":
            key, v = value
            v = 1 if v is None else v
            if path:
                _set(data, (*path, key), v)
            else:
                data.setdefault(key, v)
        elif op == "delete":
            _set(data, path, None)
        else:
            _set(data, path, value)
    return data


#: Exit codes seen by the property, for the check that it ran (and reached the solver) below.
CODES: list[int] = []


@settings(max_examples=200, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                 HealthCheck.data_too_large])
@given(mutations=st.lists(MUTATION, min_size=1, max_size=3), text_edit=TEXT_EDIT,
       command=st.sampled_from([["analyze"], ["run", "--no-verify"]]))
def test_malformed_problems_end_with_0_2_or_3_and_one_line(base, mutations, text_edit, command):
    folder, data = base
    text = to_toml(_mutated(data, mutations))
    raw = _text_edit(*text_edit[:1], text, *text_edit[1:]) if text_edit else text.encode()
    path = folder / "case.toml"
    path.write_bytes(raw)
    out = folder / "out"
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main([*command, str(path), "-o", str(out), "--quiet"])
    err = err.getvalue()
    CODES.append(code)
    assert code in (0, 2, 3), (code, err, raw[:2000])
    assert "Traceback" not in err, (err, raw[:2000])
    if code:
        lines = err.strip("\n").split("\n")
        assert len(lines) == 1 and lines[0].startswith("error: "), (code, err, raw[:2000])
    shutil.rmtree(out, ignore_errors=True)


def test_the_fuzzing_ran_200_cases():
    """The property above ran its 200 examples, and not all of them stopped at the parser: some
    were solved (exit 0) and some refused (exit 2)."""
    if not CODES:
        pytest.skip("the fuzzing test did not run in this session (deselected)")
    print("exit codes:", {c: CODES.count(c) for c in sorted(set(CODES))})
    assert len(CODES) >= 200
    assert CODES.count(0) >= 10 and CODES.count(2) >= 100, {c: CODES.count(c) for c in set(CODES)}
