"""The shipped example problems (``*.toml`` beside their meshes) and the demo's cases."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..files import output_folder, write_bytes_atomic

EXAMPLES_DIR = Path(__file__).parent
DEMO_EXAMPLE = "scordelis-lo"

#: ``stressform demo``: (output folder, example, what it shows), after the analysis benchmark
#: (DEMO_EXAMPLE): one small case per method.
DEMO_CASES = (
    ("bracelet", "bracelet", "method thickness on the bracelet of paper 003 (ABS at a safety factor of 25: 1.26 MPa)"),
    ("shelf", "shelf-small", "method reinforce (paper 001): ribs on a small shelf, verified against the uniform "
                             "plate of the same weight"),
    ("plate", "engrave-plate", "method engrave (paper 000): 8 holes in a cantilever plate at 80 % of its volume, "
                               "verified against the un-engraved plate"),
    ("truss", "truss-bar-coarse", "method truss (paper 004): a stress-aligned truss in a pinned bar, sized for "
                                  "yield / 1.5 and checked as a P2 solid against the axis-aligned lattice"),
)


def list_examples() -> list[str]:
    """The names of the shipped examples (their TOML file names without suffix), sorted."""
    return sorted(p.stem for p in EXAMPLES_DIR.glob("*.toml"))


def example_path(name: str) -> Path:
    """The shipped problem file ``name`` (InputError listing the examples when there is none)."""
    src = EXAMPLES_DIR / f"{name}.toml"
    if not src.is_file():
        raise InputError(f"no example named {name!r}; examples: {', '.join(list_examples())}")
    return src


def copy_example(name: str, dest: Path, force: bool = False) -> Path:
    """Copy the example problem ``name``, the mesh it names and the drawing of its
    ``optimize.pattern_file`` (engrave) into ``dest``; returns the TOML path.

    A file of the same name already in ``dest`` that differs from the shipped one (an edited copy)
    is not overwritten unless ``force``: InputError (exit 2) naming it and the way out. Identical
    files are left as they are."""
    from ..problem import tomllib

    src = example_path(name)
    dest = output_folder(dest, "examples NAME DIR:")
    with open(src, "rb") as fh:
        data = tomllib.load(fh)
    mesh = data["geometry"]["mesh"]
    drawing = (data.get("optimize") or {}).get("pattern_file")
    mesh_path = (EXAMPLES_DIR / mesh).resolve()
    if mesh_path.parent == EXAMPLES_DIR.resolve():
        files = {src.name: src.read_bytes(), mesh: mesh_path.read_bytes()}
    else:  # a shared test mesh outside the package (e.g. the Stanford bunny): point at it
        if not mesh_path.is_file():
            raise InputError(f"example {name!r} reads the shared mesh {mesh_path}, which is not here; "
                             "it needs the project's ../shared/meshes folder")
        files = {src.name: src.read_text().replace(f'mesh = "{mesh}"', f'mesh = "{mesh_path.as_posix()}"').encode()}
    if drawing:
        files[drawing] = (EXAMPLES_DIR / drawing).read_bytes()
    edited = [n for n, data in files.items() if (dest / n).is_file() and (dest / n).read_bytes() != data]
    if edited and not force:
        raise InputError(f"examples {name} {dest}: {dest / edited[0]} exists and differs from the shipped example "
                         "(edited?); it is not overwritten: pass --force to overwrite it, or give another folder")
    for n, data in files.items():
        if not ((dest / n).is_file() and (dest / n).read_bytes() == data):
            write_bytes_atomic(dest / n, data)
    return dest / src.name
