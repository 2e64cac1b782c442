"""Output files and folders: atomic writes, the output folder's check and its lock.

Atomic writes go to a temporary name in the target folder (``.name.xxxxxxxx.ext``), then are
renamed: a killed run never leaves a half-written file under the final name (DESIGN.md). The
temporary files in flight are known (:func:`remove_in_flight`, which the command line's signal
handlers call), and those an earlier, killed run left behind are removed when the next run takes
the folder (:func:`remove_stale_temporaries`). A run holds its output folder by an exclusive lock
(:func:`output_lock`), so two runs never write the same folder at once.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
import tempfile
import time
from pathlib import Path

from .errors import InputError

#: The temporary files of atomic writes not yet renamed (or removed), in this process.
_IN_FLIGHT: set[str] = set()

#: Name of a temporary file of :func:`atomic_path`: ``.<stem>.<8 characters of mkstemp><suffix>``
#: (every output has a suffix).
TEMPORARY_NAME = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.[A-Za-z0-9]+$")

#: The lock file of an output folder (holds the pid and start time of the run that writes it).
LOCK_NAME = ".stressform.lock"


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path beside ``path``; on success it is renamed to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    _IN_FLIGHT.add(tmp)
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
    finally:
        _IN_FLIGHT.discard(tmp)


def remove_in_flight() -> None:
    """Remove the temporary files of the atomic writes in progress (on a signal: the process is
    about to end, and a half-written temporary file must not stay behind)."""
    for tmp in list(_IN_FLIGHT):
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        _IN_FLIGHT.discard(tmp)


def remove_stale_temporaries(out: str | Path, subfolders=()) -> list[Path]:
    """Remove the temporary files of atomic writes that a killed run left in ``out`` and in its
    ``subfolders`` (names: compare's per-method folders), no deeper; call it holding ``out``'s
    lock, so that no other run's files are in flight there. Returns the files removed."""
    out = Path(out)
    removed = []
    for folder in [out, *(out / name for name in subfolders)]:
        if not folder.is_dir():
            continue
        for f in folder.iterdir():
            if f.name != LOCK_NAME and TEMPORARY_NAME.match(f.name) and f.is_file() and str(f) not in _IN_FLIGHT:
                with contextlib.suppress(OSError):
                    f.unlink()
                    removed.append(f)
    return removed


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (UTF-8)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def output_folder(out: str | Path, what: str = "-o/--out") -> Path:
    """``out`` as a folder that exists and can be written, checked before any work starts.

    InputError (exit 2) naming ``what`` when ``out``, or a folder above it, is a file, or when it
    cannot be created or written.
    """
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


def _holder(path: Path) -> str:
    """The holder of a lock file as its text says: "pid 123, started 2024-05-01 12:00:00"."""
    try:
        fields = dict(item.split("=", 1) for item in path.read_text().split())
        started = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(float(fields["started"])))
        return f"pid {int(fields['pid'])}, started {started}"
    except (OSError, ValueError, KeyError):
        return "a process whose pid is not recorded yet"


@contextlib.contextmanager
def output_lock(out: str | Path, what: str = "-o/--out", subfolders=()):
    """Hold ``out`` (a folder) for this run: an exclusive ``flock`` on ``out/.stressform.lock``,
    which records the holder's pid and start time. A folder another live run holds is an
    InputError (exit 2) naming that run; the lock of a run that died is released by the system
    and taken over. Yields the notes for the console (stale temporary files removed, the previous
    holder's lock taken over; ``subfolders`` are cleaned too, see :func:`remove_stale_temporaries`);
    the lock file is removed on release. Filesystems without locks (some network mounts) run
    unlocked."""
    out = Path(out)
    path = out / LOCK_NAME
    notes: list[str] = []
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise InputError(f"{what} {out}: cannot open the folder's lock file {LOCK_NAME} ({e.strerror or e}); "
                             "give another folder") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise InputError(f"{what} {out}: another stressform run ({_holder(path)}) is writing this folder; "
                             "wait for it to finish or give another folder") from None
        except OSError as e:
            os.close(fd)
            if e.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOTSUP):
                raise
            notes.append(f"{out}: the filesystem has no file locks; runs into this folder are not kept apart")
            fd = None
            break
        try:   # the file may have been removed by its last holder between our open and our lock
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        if fd is not None:
            before = os.read(fd, 200).decode(errors="replace")
            if before.strip():
                notes.append(f"took over the lock of an earlier run that ended without releasing it "
                             f"({_holder(path)})")
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"pid={os.getpid()} started={time.time():.3f}\n".encode(), 0)
        removed = remove_stale_temporaries(out, subfolders)
        if removed:
            notes.append(f"removed {len(removed)} temporary file{'s' if len(removed) > 1 else ''} that an "
                         f"interrupted run left in {out} ({', '.join(str(f.relative_to(out)) for f in removed[:3])}"
                         f"{', ...' if len(removed) > 3 else ''})")
        yield notes
    finally:
        if fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(path)
            os.close(fd)
