"""The web app's workspace: the one folder ``stressform serve`` reads and writes.

Every path a request names is resolved inside the workspace (``Workspace.path``): absolute paths,
``..`` and symbolic links that lead outside are refused (``WorkspaceError``, HTTP 403). Uploaded
names are sanitized (``safe_name``) and uploads size-limited (``Workspace.save_upload``); files are
written atomically (``stressform.files``), so a killed server leaves no half file.
"""

from __future__ import annotations

import re
from pathlib import Path

from ..files import atomic_path

#: Largest upload accepted (bytes): a 1M-triangle binary STL is about 50 MB.
MAX_UPLOAD_BYTES = 64 * 1024 * 1024
#: Mesh formats the app opens (surface meshes: the selection works on their triangles).
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".3mf")
#: Characters kept in a file or project name; every other one becomes "_".
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


class WorkspaceError(ValueError):
    """A request for a path outside the workspace, a bad name or an oversize upload (one line)."""

    def __init__(self, message: str, status: int = 403):
        super().__init__(message)
        self.status = status


def safe_name(name: str, suffixes: tuple[str, ...] | None = None) -> str:
    """A file or project name safe to join to a folder: the last path component of ``name``, other
    characters than letters, digits, ``.``, ``_``, ``-`` replaced by ``_``, no leading dot, at most
    100 characters; with ``suffixes`` the (lower-cased) suffix must be one of them."""
    base = re.split(r"[\\/]", str(name))[-1]
    clean = _UNSAFE.sub("_", base).lstrip(".")[:100]
    if not clean or clean in (".", ".."):
        raise WorkspaceError(f"name {name!r}: give a file name (letters, digits, . _ -)", 400)
    if suffixes is not None and Path(clean).suffix.lower() not in suffixes:
        raise WorkspaceError(f"name {name!r}: expected one of {' '.join(suffixes)}", 400)
    return clean


class Workspace:
    """The folder ``root`` (created if missing) and the paths inside it."""

    def __init__(self, root: str | Path):
        self.root = Path(root).expanduser().resolve()
        self.root.mkdir(parents=True, exist_ok=True)

    def path(self, relative: str, must_exist: bool = False) -> Path:
        """``relative`` (a ``/``-separated path from the workspace) as an absolute path inside it;
        WorkspaceError for anything that resolves outside (``..``, an absolute path, a link out)."""
        rel = str(relative).replace("\\", "/")
        if rel.startswith("/") or re.match(r"^[A-Za-z]:", rel) or "\x00" in rel:
            raise WorkspaceError(f"path {relative!r}: outside the workspace")
        p = (self.root / rel).resolve()
        if p != self.root and self.root not in p.parents:
            raise WorkspaceError(f"path {relative!r}: outside the workspace")
        if must_exist and not p.is_file():
            raise WorkspaceError(f"path {relative!r}: no such file in the workspace", 404)
        return p

    def relative(self, p: Path) -> str:
        """``p`` (inside the workspace) as the ``/``-separated path requests use."""
        try:
            return Path(p).resolve().relative_to(self.root).as_posix()
        except ValueError:
            raise WorkspaceError(f"path '{p}': outside the workspace") from None

    def meshes(self) -> list[str]:
        """The workspace's mesh files (relative paths), outputs and hidden folders left out."""
        found = []
        for p in sorted(self.root.rglob("*")):
            rel = p.relative_to(self.root)
            if (p.suffix.lower() in MESH_SUFFIXES and p.is_file() and not any(s.startswith(".") for s in rel.parts)
                    and "out" not in rel.parts[:-1]):
                found.append(rel.as_posix())
        return found

    async def save_upload(self, name: str, chunks, limit: int = MAX_UPLOAD_BYTES) -> Path:
        """Write an uploaded mesh (``chunks``: an async iterator of bytes) to ``uploads/<name>``,
        ``name`` sanitized; WorkspaceError (413) past ``limit`` bytes, nothing left behind."""
        target = self.path(f"uploads/{safe_name(name, MESH_SUFFIXES)}")
        size = 0
        with atomic_path(target) as tmp, open(tmp, "wb") as f:
            async for chunk in chunks:
                size += len(chunk)
                if size > limit:
                    raise WorkspaceError(f"upload {name!r}: larger than the limit of {limit // (1024 * 1024)} MB "
                                         "(start the server with a larger --max-upload-mb)", 413)
                f.write(chunk)
        return target
