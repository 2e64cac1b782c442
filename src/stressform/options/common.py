"""What the method option models share: the value types, the base model, one-line messages and
the "allowed" text that both the messages and the docs tables use.

Problem layer: imports only pydantic, the standard library and ``stressform.errors``.
"""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, StrictBool, StrictInt, ValidationError
from pydantic.fields import FieldInfo
from pydantic_core import core_schema

from ..errors import InputError

#: Smallest feature an FDM printer draws (nozzle width), metres: the default least wall of
#: ``thickness``, least rib width of ``reinforce``, least gap of ``engrave`` and least member
#: radius of ``truss``.
PRINTER_RESOLUTION_M = 0.4e-3


def _finite_number(value: Any) -> float:
    """A TOML number (int or float, not a bool) that is finite, as a float."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError("expected a finite number")
    return float(value)


def _exact_int(value: Any) -> Any:
    """Let only true integers through (not bools, not 3.0) to a Literal of integers."""
    if type(value) is not int:
        raise ValueError("expected an integer")
    return value


@dataclass(frozen=True)
class Keyword:
    """Annotation: the word ``word`` (and 0 when ``zero``) stands for None, e.g. "auto" (resolved
    against the problem by the method) or "none" (absent)."""

    word: str
    zero: bool = False

    def __get_pydantic_core_schema__(self, source, handler):
        return core_schema.no_info_before_validator_function(self._to_none, handler(source))

    def _to_none(self, value: Any) -> Any:
        if isinstance(value, str) and value == self.word:
            return None
        if self.zero and not isinstance(value, bool) and isinstance(value, (int, float)) and value == 0:
            return None
        return value


#: A finite number; ints are taken as floats, bools and strings are refused.
Number = Annotated[float, BeforeValidator(_finite_number)]
#: An integer (not a bool, not a float such as 3.0).
Integer = StrictInt
#: true or false.
Flag = StrictBool
#: A number, or "auto" (None: the method resolves it against the problem).
AutoNumber = Annotated[typing.Optional[Number], Keyword("auto")]
#: An integer, or "auto" (None).
AutoInteger = Annotated[typing.Optional[Integer], Keyword("auto")]


def int_choice(*values: int):
    """A Literal of integers that refuses bools and floats (pydantic's Literal takes 3.0 for 3)."""
    return Annotated[Literal[values], BeforeValidator(_exact_int)]


class MethodOptions(BaseModel):
    """Base of the option models: unknown keys are errors, instances are immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def length_field(default: Any = None, **kwargs) -> Any:
    """``pydantic.Field`` of an option that is a length (mesh units, after ``geometry.scale``):
    :func:`quantity` says so (the report shows it in the problem's units)."""
    return Field(default, json_schema_extra={"quantity": "length"}, **kwargs)


def stress_field(default: Any = None, **kwargs) -> Any:
    """``pydantic.Field`` of an option that is a stress (Pa): :func:`quantity` says so (the report
    shows it in MPa)."""
    return Field(default, json_schema_extra={"quantity": "stress"}, **kwargs)


def quantity(info: FieldInfo) -> str | None:
    """What an option's number measures: "length" (:func:`length_field`), "stress"
    (:func:`stress_field`), or None (a count, a ratio, an angle ...)."""
    extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
    return extra.get("quantity")


# ----------------------------------------------------------------------------------------------
# The "allowed" text of a field (error messages and the docs tables)
# ----------------------------------------------------------------------------------------------

def _g(x: float) -> str:
    return f"{x:g}"


def _range(metadata: list) -> str:
    """" > 0", " in (0, 1)", " in [1, 8]" ... from the bounds (gt, ge, lt, le) of a field."""
    lo = hi = None
    for m in metadata:
        for attr, side, bracket in (("gt", 0, "("), ("ge", 0, "["), ("lt", 1, ")"), ("le", 1, "]")):
            if getattr(m, attr, None) is not None:
                if side == 0:
                    lo = (bracket, getattr(m, attr))
                else:
                    hi = (bracket, getattr(m, attr))
    if lo and hi:
        return f" in {lo[0]}{_g(lo[1])}, {_g(hi[1])}{hi[0]}"
    if lo:
        return f" {'>' if lo[0] == '(' else '>='} {_g(lo[1])}"
    if hi:
        return f" {'<' if hi[0] == ')' else '<='} {_g(hi[1])}"
    return ""


def _base_type(annotation: Any) -> Any:
    """The annotation without Optional and Annotated wrappers."""
    while True:
        origin = typing.get_origin(annotation)
        if origin is Annotated:
            annotation = typing.get_args(annotation)[0]
        elif origin is typing.Union:
            args = [a for a in typing.get_args(annotation) if a is not type(None)]
            if len(args) != 1:
                return annotation
            annotation = args[0]
        else:
            return annotation


def _code(text: str, markdown: bool) -> str:
    return f"`{text}`" if markdown else text


def allowed(info: FieldInfo, markdown: bool = False) -> str:
    """What a field accepts, in words: ``a number in (0, 1)``, ``an integer >= 1 or "auto"``,
    ``one of "short", "long"``. ``markdown`` puts literal values in backticks."""
    extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
    if "allowed" in extra:
        return str(extra["allowed"])
    base = _base_type(info.annotation)
    if typing.get_origin(base) is Literal:
        values = [f'"{v}"' if isinstance(v, str) else str(v) for v in typing.get_args(base)]
        text = "one of " + ", ".join(_code(v, markdown) for v in values)
    elif isinstance(base, type) and issubclass(base, BaseModel):
        text = "a table { " + ", ".join(f"{k} = ..." for k in base.model_fields) + " }"
    elif base is bool:
        text = f"{_code('true', markdown)} or {_code('false', markdown)}"
    elif base is int:
        text = "an integer" + _range(info.metadata)
    elif base is float:
        text = "a number" + _range(info.metadata)
    else:  # pragma: no cover - every option type is one of the above
        raise TypeError(f"no allowed text for {info.annotation!r}")
    for m in info.metadata:
        if isinstance(m, Keyword):
            text += " or " + _code(f'"{m.word}"', markdown) + (" or 0" if m.zero else "")
    return text


def default_text(info: FieldInfo, markdown: bool = False) -> str:
    """The default as a problem file writes it (``"auto"``, ``true``, ``1e-3`` ...); "—" for none."""
    value = info.get_default(call_default_factory=True)
    if value is None:
        word = next((m.word for m in info.metadata if isinstance(m, Keyword)), None)
        return "—" if word is None else _code(f'"{word}"', markdown)
    if isinstance(value, BaseModel):
        inner = ", ".join(f"{k} = {_toml(getattr(value, k))}" for k in type(value).model_fields)
        return _code(f"{{ {inner} }}", markdown)
    return _code(_toml(value), markdown)


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        return _g(value)
    return str(value)


# ----------------------------------------------------------------------------------------------
# Validation with one-line messages
# ----------------------------------------------------------------------------------------------

#: Union-member tags that pydantic puts into an error's location beside the keys (``('fix',
#: 'list[str]', 0)``): exact type names; every other tag has a character no key has (``[``, ``-``).
_TYPE_TAGS = frozenset({"str", "int", "float", "bool", "bytes", "list", "dict", "tuple", "set", "none", "any"})


def key_path(loc: tuple, keep_last: bool = False) -> tuple:
    """The keys and list indices of a pydantic error location ``loc``, without the union-member
    tags (``'float'``, ``"literal['auto']"``, ``'function-after[...]'``) that pydantic inserts.
    A key named like a type (``stress``, ``interval``) stays; ``keep_last`` keeps the last entry
    whatever it is (the unknown key of an ``extra_forbidden`` error, which a user may name
    ``int``).

    >>> key_path(("supports", 0, "fix", "list[str]", 0))
    ('supports', 0, 'fix', 0)
    >>> key_path(("max_stress", "float")), key_path(("stress", "interval"))
    (('max_stress',), ('stress', 'interval'))
    """
    out = []
    for i, p in enumerate(loc):
        last = keep_last and i == len(loc) - 1
        if isinstance(p, int) or last or (p.isidentifier() and p not in _TYPE_TAGS):
            out.append(p)
    return tuple(out)


def dotted(path: tuple) -> str:
    """``('loads', 0, 'force')`` -> ``loads[0].force``."""
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else ("." if out else "") + str(p)
    return out


def _lookup(raw: Any, path: tuple) -> Any:
    """The value at ``path`` in the raw table ``raw`` (KeyError, IndexError or TypeError if absent)."""
    for p in path:
        raw = raw[p]
    return raw


def _known(model: type[BaseModel]) -> str:
    return ", ".join(sorted(k for k in model.model_fields if k != "method"))


def _message(model: type[MethodOptions], err: ValidationError, raw: dict) -> str:
    """``optimize.<key>: <what is wrong, what is allowed>`` for the first error of ``err`` (an
    unknown key first): a nested table's key as ``optimize.table.key``, a list item as
    ``optimize.key[i]``."""
    errors = err.errors()
    e = next((x for x in errors if x["type"] == "extra_forbidden"), errors[0])
    path = key_path(e["loc"], keep_last=e["type"] == "extra_forbidden")
    if not path:                                   # a model validator: its message names the keys
        return e["msg"].removeprefix("Value error, ")
    # the deepest option field on the path, and where its value ends (a list item: one index in)
    owner, info, end = model, None, 0
    for i, p in enumerate(path):
        if isinstance(p, int):
            if info is not None and end == i:
                end = i + 1
            break
        if owner is None or p not in owner.model_fields:
            break
        info, end = owner.model_fields[p], i + 1
        sub = _base_type(info.annotation)
        owner = sub if isinstance(sub, type) and issubclass(sub, BaseModel) else None
    if e["type"] == "extra_forbidden":
        name = dotted(path)
        if len(path) == 1:
            method = model.model_fields["method"].default
            return f"optimize.{name}: unknown option of method '{method}' (known: {_known(model)})"
        parent = owner if owner is not None and end == len(path) - 1 else None
        known = f" (known: {', '.join(parent.model_fields)})" if parent is not None else ""
        return f"optimize.{name}: unknown key{known}"
    if info is None:                               # pragma: no cover - every error lies under a field
        return f"optimize.{dotted(path)}: {e['msg']}"
    where = path[:end]
    extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
    what = extra["item"] if isinstance(where[-1], int) and "item" in extra else allowed(info)
    try:
        got = _lookup(raw, where)
    except (KeyError, IndexError, TypeError):
        got = e.get("input")
    if e["type"] == "missing":
        return f"optimize.{dotted(where)}: missing; expected {what}"
    return f"optimize.{dotted(where)}: expected {what}, got {got!r}"


def validate_options(model: type[MethodOptions], raw: dict | None, file: str) -> MethodOptions:
    """``raw`` (an ``[optimize]`` table; None: all defaults) validated into ``model``; InputError
    ``"{file}: optimize.<key>: ..."`` (exit 2) on an unknown key, a wrong type or a value out of
    range."""
    raw = dict(raw or {})
    try:
        return model.model_validate(raw)
    except ValidationError as err:
        raise InputError(f"{file}: {_message(model, err, raw)}") from None
