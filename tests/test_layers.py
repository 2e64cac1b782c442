"""DESIGN.md's layers: data flows one way, down the list, so a module imports only from its own
layer or the layers above it (methods never import workflow, report or cli; fem never imports
methods). Walks every module's imports with ``ast`` -- including imports inside functions."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "stressform"

#: DESIGN.md's list, top to bottom. ``analysis`` (build a model from a problem and solve it: fem +
#: linalg glue) sits between linalg and fields; ``problem`` holds the problem file's validation and
#: what it needs (errors, materials, atomic files, the option models, the shipped examples, display units).
LAYERS = ["problem", "geometry", "fem", "linalg", "analysis", "fields", "param", "methods", "verification",
          "report", "workflow", "api", "cli"]

#: First component of a module path (relative to the package) -> its layer.
COMPONENT_LAYER = {"problem": "problem", "errors": "problem", "materials": "problem", "files": "problem",
                   "options": "problem", "examples": "problem", "units": "problem", "geometry": "geometry", "fem": "fem",
                   "linalg": "linalg", "analysis": "analysis", "regular_stress": "analysis", "fields": "fields",
                   "param": "param", "methods": "methods", "verification": "verification", "verdict": "verification",
                   "report": "report",
                   "workflow": "workflow", "api": "api", "cli": "cli", "__main__": "cli",
                   "web": "cli"}      # DESIGN.md's "cli, web": the two entry points, one layer


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(["stressform", *parts])


def layer_of(module: str) -> str | None:
    """The layer of ``stressform.x.y`` (None for the package root, which only re-exports lazily)."""
    parts = module.split(".")
    if parts[0] != "stressform" or len(parts) == 1:
        return None
    return COMPONENT_LAYER[parts[1]]


def _is_module(name: str) -> bool:
    return (PACKAGE / f"{name}.py").is_file() or (PACKAGE / name / "__init__.py").is_file()


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module) of every stressform import in ``path``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    here = module_name(path)
    package = here if path.name == "__init__.py" else here.rsplit(".", 1)[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.startswith("stressform")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("stressform"):
                continue
            if mod == "stressform":  # "from stressform import x": x is a module, or a name of the root
                found += [(node.lineno, f"stressform.{a.name}" if _is_module(a.name) else "stressform")
                          for a in node.names]
            else:
                found.append((node.lineno, mod))
    return found


def violations() -> list[str]:
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        here = module_name(path)
        mine = layer_of(here)
        if mine is None:
            continue
        for line, mod in imported_modules(path):
            theirs = layer_of(mod)
            if theirs is not None and LAYERS.index(theirs) > LAYERS.index(mine):
                bad.append(f"{path.relative_to(PACKAGE)}:{line}: {mine} imports {mod} ({theirs}, below it)")
    return bad


def test_every_module_has_a_layer():
    for path in PACKAGE.rglob("*.py"):
        module = module_name(path)
        if module != "stressform":
            assert module.split(".")[1] in COMPONENT_LAYER, f"{path}: no layer in DESIGN.md's list"


def test_no_module_imports_a_layer_below_it():
    assert violations() == []


def test_methods_import_neither_report_workflow_nor_cli():
    for path in (PACKAGE / "methods").rglob("*.py"):
        for line, mod in imported_modules(path):
            assert layer_of(mod) not in ("report", "workflow", "api", "cli"), f"{path}:{line} imports {mod}"


@pytest.mark.parametrize("source, expected", [
    ("from ...report.result import x\n", "stressform.report.result"),
    ("from . import pipeline\n", "stressform.methods.truss"),
    ("def f():\n    from stressform.cli import main\n", "stressform.cli"),
])
def test_the_walker_sees_relative_and_lazy_imports(tmp_path, monkeypatch, source, expected):
    """The checker itself: a relative import resolves against the module's package, an import
    inside a function is found (reference: Python's import system, PEP 328)."""
    fake = PACKAGE / "methods" / "truss" / "_layers_probe.py"
    monkeypatch.setattr(Path, "read_text", lambda self, *a, **k: source if self == fake else "")
    assert [m for _, m in imported_modules(fake)] == [expected]
