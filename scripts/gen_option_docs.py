"""Rewrite the option tables of docs/methods/<method>.md from the option models.

Each doc holds its table between ``<!-- options:begin -->`` and ``<!-- options:end -->``; the text
between the markers is ``stressform.options.options_markdown(method)``, the prose around them is
left alone. ``tests/test_options.py`` fails when a doc and its model drift apart.

Run: .venv/bin/python scripts/gen_option_docs.py           (rewrite the docs)
     .venv/bin/python scripts/gen_option_docs.py --check   (exit 1 when a doc is out of date)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from stressform.options import OPTION_MODELS, options_markdown

DOCS = Path(__file__).resolve().parents[1] / "docs" / "methods"
BEGIN, END = "<!-- options:begin -->", "<!-- options:end -->"


def render(text: str, method: str, name: str = "doc") -> str:
    """``text`` (a method's doc) with its option table replaced by the one generated for
    ``method``; ValueError when ``text`` lacks the markers (``name`` says which doc)."""
    start, stop = text.find(BEGIN), text.find(END)
    if start < 0 or stop < start:
        raise ValueError(f"{name}: no {BEGIN} ... {END} block")
    return text[:start + len(BEGIN)] + "\n" + options_markdown(method) + text[stop:]


def main(argv: list[str] | None = None, docs: Path = DOCS) -> int:
    """Rewrite (or with ``--check`` compare) every method's doc under ``docs``; 1 when a doc
    differs in check mode (it names them on stderr), else 0."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only report docs that differ; exit 1 if any")
    args = parser.parse_args(argv)
    stale = []
    for method in OPTION_MODELS:
        path = docs / f"{method}.md"
        text = path.read_text(encoding="utf-8")
        new = render(text, method, str(path))
        if new == text:
            continue
        stale.append(path)
        if not args.check:
            path.write_text(new, encoding="utf-8")
    for path in stale:
        print(f"{path}: option table {'out of date' if args.check else 'rewritten'}", file=sys.stderr)
    return 1 if args.check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
