"""Atomic file output: write to a temporary name in the target folder, then rename.

A killed run never leaves a half-written file under the final name (DESIGN.md).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path beside ``path``; on success it is renamed to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        # mkstemp creates the file owner-only; outputs get the usual permissions (0666 & ~umask)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (UTF-8)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def output_folder(out: str | Path, what: str = "-o/--out") -> Path:
    """``out`` as a folder that exists and can be written, checked before any work starts.

    InputError (exit 2) naming ``what`` when ``out``, or a folder above it, is a file, or when it
    cannot be created or written.
    """
    from .errors import InputError

    out = Path(out)
    for p in (out, *out.parents):
        if p.exists():
            if not p.is_dir():
                where = "is a file" if p == out else f"lies under {p}, which is a file"
                raise InputError(f"{what} {out}: {where}; give a folder (it is created when missing)")
            break
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"{what} {out}: cannot create the folder ({e.strerror or e}); give another one") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise InputError(f"{what} {out}: the folder is not writable; give another one")
    return out
