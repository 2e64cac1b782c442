"""The examples of docs/api.md run as doctests (issue 21): the documented API is the one that works."""

from __future__ import annotations

import doctest
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_api_md_doctests(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)            # outputs the examples name relatively land here
    res = doctest.testfile(str(DOCS / "api.md"), module_relative=False, report=True,
                           optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert res.attempted >= 20 and res.failed == 0, res
