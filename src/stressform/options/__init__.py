"""The ``[optimize]`` table of a problem file: one pydantic model per method, validated when the
problem is loaded, and the option tables of docs/methods/*.md generated from those models.

>>> from stressform.options import parse_optimize
>>> parse_optimize({"method": "truss", "resolution": 12}, "p.toml").resolution
12.0
>>> parse_optimize({"method": "truss", "resolutoin": 12}, "p.toml")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
stressform.errors.InputError: p.toml: optimize.resolutoin: unknown option of method 'truss' (known: ...)

Problem layer: nothing here imports geometry, fem or the methods.
"""

from __future__ import annotations

from ..errors import InputError
from .common import PRINTER_RESOLUTION_M, MethodOptions, allowed, default_text, quantity, validate_options
from .engrave import EngraveOptions
from .reinforce import ReinforceOptions
from .thickness import ThicknessOptions
from .truss import TrussOptions

#: Each method's option model, by the ``method`` key of ``[optimize]``.
OPTION_MODELS: dict[str, type[MethodOptions]] = {
    "thickness": ThicknessOptions,
    "reinforce": ReinforceOptions,
    "engrave": EngraveOptions,
    "truss": TrussOptions,
}

__all__ = ["OPTION_MODELS", "PRINTER_RESOLUTION_M", "MethodOptions", "EngraveOptions", "ReinforceOptions",
           "ThicknessOptions", "TrussOptions", "option_quantity", "options_markdown", "parse_optimize",
           "validate_options"]


def parse_optimize(raw: dict, file: str) -> MethodOptions:
    """The ``[optimize]`` table ``raw`` of problem file ``file`` validated into its method's model.

    Raises InputError (exit 2) ``"{file}: optimize.<key>: ..."`` for an unknown or missing method,
    an unknown key, a wrong type, a value out of range or a contradiction between keys.
    """
    method = raw.get("method")
    if not isinstance(method, str) or method not in OPTION_MODELS:
        raise InputError(f"{file}: optimize.method: expected one of {', '.join(OPTION_MODELS)}, got {method!r}")
    return validate_options(OPTION_MODELS[method], raw, file)


def option_quantity(method, key: str) -> str | None:
    """What the number of ``[optimize]`` key ``key`` of ``method`` measures: "length" (in the
    problem's units), "stress" (Pa), or None (another kind of value, or an unknown method or key).

    >>> option_quantity("reinforce", "cell_size"), option_quantity("truss", "max_stress")
    ('length', 'stress')
    >>> option_quantity("truss", "resolution") is None     # truss's rho: a count of cells
    True
    """
    info = OPTION_MODELS[method].model_fields.get(key) if method in OPTION_MODELS else None
    return None if info is None else quantity(info)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def options_markdown(method: str) -> str:
    """The option table of ``method`` (docs/methods/<method>.md): option, default, allowed values,
    meaning, one row per key of ``[optimize]`` (a nested table's keys as ``table.key``)."""
    rows = ["| option | default | allowed | meaning |", "|---|---|---|---|"]

    def add(name: str, info) -> None:
        rows.append(f"| `{name}` | {_cell(default_text(info, markdown=True))} | "
                    f"{_cell(allowed(info, markdown=True))} | {_cell(info.description or '')} |")

    for name, info in OPTION_MODELS[method].model_fields.items():
        if name == "method":
            continue
        add(name, info)
        sub = info.annotation
        if isinstance(sub, type) and issubclass(sub, MethodOptions):
            for key, sub_info in sub.model_fields.items():
                add(f"{name}.{key}", sub_info)
    return "\n".join(rows) + "\n"
